//! Times planning steps on LPR-1 and counts the exact fields each computes
//! (a development probe; the criterion benchmark is `cargo bench -p
//! homeseek-search`).
use std::path::PathBuf;
use std::time::Instant;

use homeseek_search::agent::{AgentSpec, RobotAgent, SearchAgent};
use homeseek_search::belief::{Belief, Observation};
use homeseek_search::grid::Grid;
use homeseek_search::map::HomeMap;
use homeseek_search::planner::{field, Planner, Strategy};

fn main() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let map = HomeMap::load(&root.join("deploy/maps/lpr-1.toml")).unwrap();
    let AgentSpec::Robot(spec) =
        AgentSpec::load(&root.join("deploy/agents/robot-ubot5.toml")).unwrap()
    else {
        panic!()
    };
    let res: f64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(0.02);
    let t = Instant::now();
    let grid = Grid::new(&map, res).unwrap();
    let prior = grid.prior(&map, "book").unwrap();
    let robot = RobotAgent::new(spec.clone(), &map, &grid, &[true; 3], 6.0, 3.0).unwrap();
    let mut b = Belief::new(&prior, robot.visibility()).unwrap();
    println!(
        "res {res}: {} cells ({}×{}×{}), {} candidates, setup {:?}",
        grid.len(),
        grid.nx,
        grid.ny,
        grid.layers,
        homeseek_search::planner::ActionModel::candidates(&robot).map_or(0, |c| c.len()),
        t.elapsed()
    );
    let mut planner = Planner::default();
    let steps: usize = std::env::args()
        .nth(2)
        .and_then(|a| a.parse().ok())
        .unwrap_or(5);
    for _ in 0..steps {
        let t = Instant::now();
        let c = planner
            .plan(&grid, &b, robot.light(), &robot, Strategy::S2_PAPER)
            .unwrap();
        let planned = t.elapsed();
        let obs = field(&grid, robot.light(), &robot, c.cell);
        b.update(&obs, Observation::Miss, 0.01);
        println!(
            "  plan {planned:?} ({} exact fields, {} ray-cast, field {} cells), + update {:?}",
            planner.exact_fields,
            planner.cast_fields,
            obs.len(),
            t.elapsed()
        );
    }
}
