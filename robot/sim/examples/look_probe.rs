//! Renders one look of an agent at the prior's likeliest visible cell and
//! writes it with the detection (if any) boxed: `look_probe MAP AGENT OUT.jpg`.
use homeseek_search::agent::{AgentSpec, PtzAgent, RobotAgent, SearchAgent};
use homeseek_search::grid::Grid;
use homeseek_search::map::HomeMap;
use homeseek_search::objects::Catalogue;
use homeseek_sim::{SimCamera, SimHome};
use homeseek_vision::observe::Camera;
use homeseek_vision::{
    jpeg_with_box, ColourModel, Detector, DetectorParams, Image, CAMSHIFT_HUE_MASK,
};
use std::path::Path;

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let map = HomeMap::load(Path::new(&args[1])).unwrap();
    let spec = AgentSpec::load(Path::new(&args[2])).unwrap();
    let cat = Catalogue::load(Path::new("deploy/objects/catalogue.toml")).unwrap();
    let grid = Grid::new(&map, 0.05).unwrap();
    let lights = vec![true; map.lights.len()];
    let mut agent: Box<dyn SearchAgent> = match spec {
        AgentSpec::Ptz(s) => Box::new(PtzAgent::new(
            s,
            &map.camera_mounts[0],
            &map,
            &grid,
            &lights,
        )),
        AgentSpec::Robot(s) => {
            Box::new(RobotAgent::new(s, &map, &grid, &lights, 6.0, 3.0).unwrap())
        }
    };
    let prior = grid.prior(&map, "book").unwrap();
    let cell = match std::env::var("BOOK_AT") {
        Ok(v) => {
            let xs: Vec<f64> = v.split(',').map(|x| x.parse().unwrap()).collect();
            let (ix, iy) = grid.column_of(xs[0], xs[1]);
            (0..grid.layers)
                .map(|l| grid.index(l, ix, iy))
                .find(|i| (grid.point(*i)[2] - xs[2]).abs() < 0.01)
                .unwrap()
        }
        Err(_) => (0..grid.len())
            .filter(|i| agent.visibility()[*i])
            .max_by(|a, b| prior[*a].total_cmp(&prior[*b]))
            .unwrap(),
    };
    println!("visible {}", agent.visibility()[cell]);
    let mut home = SimHome::new(map, cat);
    let p = grid.point(cell);
    home.place_at("book", cell, p, false).unwrap();
    agent.visit(cell);
    let look_at = std::env::var("LOOK_AT").ok().map(|v| {
        let xs: Vec<f64> = v.split(',').map(|x| x.parse().unwrap()).collect();
        [xs[0], xs[1], xs[2]]
    });
    let aim = agent.aim(look_at.unwrap_or(p));
    println!("cell {cell} point {p:?} aim {aim:?}");
    let mut cam = SimCamera::new(std::sync::Arc::new(home), 320, 240, 1);
    let f = cam
        .grab(&aim)
        .expect("a simulated camera always gives a frame");
    let det = Detector::new(
        ColourModel::from_colour([200, 30, 40], CAMSHIFT_HUE_MASK).unwrap(),
        DetectorParams::default(),
    );
    let img = Image {
        width: f.width,
        height: f.height,
        rgb: &f.rgb,
    };
    let d = det.detect(img).unwrap();
    println!("detection {d:?}");
    std::fs::write(&args[3], jpeg_with_box(img, d.map(|d| d.bbox), 90).unwrap()).unwrap();
}

#[allow(dead_code)]
fn unused() {}
