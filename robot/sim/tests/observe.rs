//! The camera observer through the simulated home: a robot and a PTZ camera
//! find a book by its colour and localise it, nothing is claimed in an empty
//! home, and the simulated RFID reader reads only the tags in its beam.

use std::path::Path;
use std::sync::Arc;

use homeseek_search::agent::{AgentSpec, PtzAgent, RobotAgent, SearchAgent};
use homeseek_search::grid::Grid;
use homeseek_search::map::HomeMap;
use homeseek_search::objects::Catalogue;
use homeseek_search::planner::Strategy;
use homeseek_search::session::{Search, SearchEnd};
use homeseek_search::vec3::{norm, sub};
use homeseek_sim::{RfidField, SimCamera, SimHome, SimRfid};
use homeseek_vision::observe::{CameraObserver, Ranging};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

fn deploy(rel: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../deploy")
        .join(rel)
}

fn home(map: &str) -> SimHome {
    SimHome::new(
        HomeMap::load(&deploy(&format!("maps/{map}"))).unwrap(),
        Catalogue::load(&deploy("objects/catalogue.toml")).unwrap(),
    )
}

#[test]
fn a_robot_finds_the_book_by_colour_and_localises_it() {
    let h0 = home("lpr-1.toml");
    let grid = Grid::new(&h0.map, 0.1).unwrap();
    let AgentSpec::Robot(spec) = AgentSpec::load(&deploy("agents/robot-ubot5.toml")).unwrap()
    else {
        panic!()
    };
    let lights = vec![true; h0.map.lights.len()];
    let mut found = 0;
    for seed in 0..4u64 {
        let mut h = home("lpr-1.toml");
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let mut robot = RobotAgent::new(spec.clone(), &h.map, &grid, &lights, 6.0, 3.0).unwrap();
        // A book the robot can see (not on a top shelf).
        let truth = loop {
            h.clear();
            let t = h.place_by_prior(&grid, "book", &mut rng).unwrap();
            if robot.visibility()[t.cell] {
                break t;
            }
        };
        let look = h.catalogue.get("book").unwrap().clone();
        let map = h.map.clone();
        let prior = grid.prior(&map, "book").unwrap();
        let camera = SimCamera::new(Arc::new(h), 160, 120, seed);
        let mut obs = CameraObserver::new(camera, &look, map, Ranging::Depth)
            .unwrap()
            .with_grid(grid.clone());
        let r = Search::new(&grid, &prior, &robot, Strategy::S2_PAPER, 3000.0, 1e-3)
            .run_to_end(&mut robot, &mut obs);
        if r.outcome == SearchEnd::Found {
            let p = r.found_at_m.unwrap();
            let err = norm(sub(p, truth.base_m));
            assert!(err < 0.3, "localised {p:?}, truth {:?}", truth.base_m);
            let ev = obs.evidence.as_ref().unwrap();
            assert!(ev.detection.area_px >= 12);
            found += 1;
        }
    }
    assert!(found >= 3, "found {found} of 4");
}

#[test]
fn nothing_is_found_in_an_empty_home_and_nothing_is_claimed() {
    let h = home("flat-2room.toml");
    let grid = Grid::new(&h.map, 0.1).unwrap();
    let AgentSpec::Ptz(spec) = AgentSpec::load(&deploy("agents/ptz-evi-d100.toml")).unwrap() else {
        panic!()
    };
    let lights = vec![true; h.map.lights.len()];
    let mut ptz = PtzAgent::new(spec, &h.map.camera_mounts[0], &h.map, &grid, &lights);
    let prior = grid.prior(&h.map, "book").unwrap();
    let look = h.catalogue.get("book").unwrap().clone();
    let map = h.map.clone();
    let camera = SimCamera::new(Arc::new(h), 160, 120, 5);
    let mut obs = CameraObserver::new(camera, &look, map, Ranging::Surface).unwrap();
    let r = Search::new(&grid, &prior, &ptz, Strategy::S2_PAPER, 600.0, 0.05)
        .run_to_end(&mut ptz, &mut obs);
    assert_ne!(r.outcome, SearchEnd::Found);
    assert_eq!(obs.counts.confirmed, 0);
    assert!(obs.counts.frames > 5);
}

#[test]
fn a_ptz_camera_finds_a_book_on_a_desk_it_sees() {
    let mut h = home("flat-2room.toml");
    let grid = Grid::new(&h.map, 0.05).unwrap();
    let AgentSpec::Ptz(spec) = AgentSpec::load(&deploy("agents/ptz-evi-d100.toml")).unwrap() else {
        panic!()
    };
    let lights = vec![true; h.map.lights.len()];
    let mut ptz = PtzAgent::new(spec, &h.map.camera_mounts[0], &h.map, &grid, &lights);
    let prior = grid.prior(&h.map, "book").unwrap();
    // The most likely cell the camera can see.
    let cell = (0..grid.len())
        .filter(|i| ptz.visibility()[*i])
        .max_by(|a, b| prior[*a].total_cmp(&prior[*b]))
        .unwrap();
    let base = grid.point(cell);
    let truth = h.place_at("book", cell, base, false).unwrap();
    let look = h.catalogue.get("book").unwrap().clone();
    let map = h.map.clone();
    let camera = SimCamera::new(Arc::new(h), 320, 240, 1);
    let mut obs = CameraObserver::new(camera, &look, map, Ranging::Surface).unwrap();
    let r = Search::new(&grid, &prior, &ptz, Strategy::S2_PAPER, 3000.0, 1e-3)
        .run_to_end(&mut ptz, &mut obs);
    assert_eq!(r.outcome, SearchEnd::Found, "{:?}", obs.counts);
    let p = r.found_at_m.unwrap();
    assert!(
        norm(sub(p, truth.base_m)) < 0.3,
        "{p:?} vs {:?}",
        truth.base_m
    );
}

#[test]
fn rfid_reads_only_tags_in_its_beam() {
    let mut h = home("flat-2room.toml");
    let grid = Grid::new(&h.map, 0.1).unwrap();
    let t = h.place_at("keys", 0, [1.0, 1.0, 0.0], false).unwrap();
    let field = RfidField {
        miss_probability: 0.0,
        ..RfidField::default()
    };
    let epc = h.catalogue.get("keys").unwrap().epc.clone();
    let mut r = SimRfid::new(Arc::new(h), field, 1);
    assert_eq!(r.round([1.5, 1.0, 0.3], [1.0, 1.0, 0.0])[0].epc, epc);
    // Pointing away, or out of range: nothing.
    assert!(r.round([1.5, 1.0, 0.3], [3.0, 1.0, 0.0]).is_empty());
    assert!(r.round([4.0, 1.0, 0.3], [1.0, 1.0, 0.0]).is_empty());
    let _ = (grid, t);
}
