//! Times one planning step on LPR-1 (a development probe; the criterion
//! benchmark is `cargo bench -p homeseek-search`).
use std::path::PathBuf;
use std::time::Instant;

use homeseek_search::agent::{AgentSpec, RobotAgent, SearchAgent};
use homeseek_search::belief::{Belief, Observation};
use homeseek_search::grid::Grid;
use homeseek_search::map::HomeMap;
use homeseek_search::planner::{field, plan, Strategy};

fn main() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let map = HomeMap::load(&root.join("deploy/maps/lpr-1.toml")).unwrap();
    let AgentSpec::Robot(spec) =
        AgentSpec::load(&root.join("deploy/agents/robot-ubot5.toml")).unwrap()
    else {
        panic!()
    };
    for res in [0.02, 0.01] {
        let t = Instant::now();
        let grid = Grid::new(&map, res).unwrap();
        let prior = grid.prior(&map, "book").unwrap();
        let robot = RobotAgent::new(spec.clone(), &map, &grid, &[true; 3], 6.0, 3.0).unwrap();
        let mut b = Belief::new(&prior, robot.visibility()).unwrap();
        println!(
            "res {res}: {} cells ({}×{}×{}), setup {:?}",
            grid.len(),
            grid.nx,
            grid.ny,
            grid.layers,
            t.elapsed()
        );
        for _ in 0..3 {
            let t = Instant::now();
            let c = plan(&grid, &b, robot.light(), &robot, Strategy::S2_PAPER).unwrap();
            let obs = field(&grid, robot.light(), &robot, c.cell);
            b.update(&obs, Observation::Miss, 0.01);
            println!("  plan + update {:?}", t.elapsed());
        }
    }
}
