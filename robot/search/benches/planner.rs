//! Planner benchmarks: one planning step (Bayes update, utilities
//! over all candidates, choice) on LPR-1 at 2 cm and 1 cm, the harmonic
//! solve excluded; the harmonic potential on the 5 cm navigation grid, cold
//! and warm-started; a whole warm S2 step with the robot's re-solve; and
//! fusing one teammate's look.

use std::path::PathBuf;

use criterion::{criterion_group, criterion_main, Criterion};
use homeseek_search::agent::{AgentSpec, RobotAgent, SearchAgent};
use homeseek_search::belief::{Belief, Observation};
use homeseek_search::grid::Grid;
use homeseek_search::look::Scene;
use homeseek_search::map::HomeMap;
use homeseek_search::nav::{Harmonic, NavGrid};
use homeseek_search::planner::{field, ActionModel, Planner, Strategy};
use homeseek_search::team::{Report, Team};

fn setup(res_m: f64) -> (HomeMap, Grid, Vec<f64>, RobotAgent) {
    setup_layers(res_m, true)
}

/// LPR-1 at `res_m`; without `shelf_levels` its shelves have only their
/// tops, so the grid has two layers: the 1280 × 853 × 2 case at 1 cm.
fn setup_layers(res_m: f64, shelf_levels: bool) -> (HomeMap, Grid, Vec<f64>, RobotAgent) {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut map = HomeMap::load(&root.join("deploy/maps/lpr-1.toml")).expect("map");
    if !shelf_levels {
        for f in &mut map.furniture {
            f.levels_m.clear();
        }
    }
    let AgentSpec::Robot(spec) =
        AgentSpec::load(&root.join("deploy/agents/robot-ubot5.toml")).expect("agent")
    else {
        panic!("robot-ubot5.toml is a robot");
    };
    let grid = Grid::new(&map, res_m).expect("grid");
    let prior = grid.prior(&map, "book").expect("prior");
    let lights = vec![true; map.lights.len()];
    let robot = RobotAgent::new(spec, &map, &grid, &lights, 6.0, 3.0).expect("robot");
    (map, grid, prior, robot)
}

fn planning_step(c: &mut Criterion) {
    let mut g = c.benchmark_group("planning step (update + utilities + choice)");
    g.sample_size(10);
    for (name, res, levels) in [
        ("lpr-1 2 cm", 0.02, true),
        ("lpr-1 1 cm", 0.01, true),
        ("lpr-1 1 cm, 2 layers", 0.01, false),
    ] {
        let (_, grid, prior, robot) = setup_layers(res, levels);
        let mut belief = Belief::new(&prior, robot.visibility()).expect("belief");
        let mut planner = Planner::default();
        g.bench_function(name, |b| {
            b.iter(|| {
                let choice = planner
                    .plan(&grid, &belief, robot.light(), &robot, Strategy::S2_PAPER)
                    .expect("a choice");
                let obs = field(&grid, robot.light(), &robot, choice.cell);
                belief.update(&obs, Observation::Miss, 0.01);
            })
        });
    }
    g.finish();
}

fn harmonic(c: &mut Criterion) {
    let (map, ..) = setup(0.1);
    let nav = NavGrid::new(&map, 0.05, 0.25);
    let a = nav.nearest_free(6.0, 3.0, 1.0).expect("free");
    let b = nav.nearest_free(7.0, 3.5, 1.0).expect("free");
    let warm = Harmonic::solve(&nav, a, None, 1e-6);
    let mut g = c.benchmark_group("harmonic potential, 5 cm");
    g.sample_size(10);
    g.bench_function("cold", |bch| {
        bch.iter(|| Harmonic::solve(&nav, b, None, 1e-6))
    });
    g.bench_function("warm", |bch| {
        bch.iter(|| Harmonic::solve(&nav, b, Some(&warm), 1e-6))
    });
    g.bench_function("path lengths", |bch| bch.iter(|| warm.path_lengths(&nav)));
    g.finish();
}

fn warm_s2_step(c: &mut Criterion) {
    let (_, grid, prior, mut robot) = setup(0.02);
    let mut belief = Belief::new(&prior, robot.visibility()).expect("belief");
    let mut planner = Planner::default();
    let mut g = c.benchmark_group("whole S2 step, robot, 2 cm");
    g.sample_size(10);
    g.bench_function("plan + move (warm harmonic) + update", |b| {
        b.iter(|| {
            let choice = planner
                .plan(&grid, &belief, robot.light(), &robot, Strategy::S2_PAPER)
                .expect("a choice");
            let obs = field(&grid, robot.light(), &robot, choice.cell);
            robot.visit(choice.cell);
            belief.update(&obs, Observation::Miss, 0.01);
        })
    });
    g.finish();
}

/// Fusing one teammate's look (section 6.1): its field recomputed from the
/// viewpoint with the shared map, then the Bayes update, at 2 cm.
fn fuse_one_look(c: &mut Criterion) {
    let (map, grid, prior, robot) = setup(0.02);
    let scene = Scene::new(&grid, &map, &vec![true; map.lights.len()]);
    let belief = Belief::new(&prior, robot.visibility()).expect("belief");
    let mut team = Team::new("me", belief);
    let list: Vec<usize> = robot
        .candidates()
        .expect("a list")
        .iter()
        .map(|c| c.cell as usize)
        .collect();
    let mut seq = 0u64;
    let mut g = c.benchmark_group("team, robot, 2 cm");
    g.sample_size(20);
    g.bench_function("fuse one look (field + update)", |b| {
        b.iter(|| {
            seq += 1;
            let cell = list[(seq as usize * 7919) % list.len()];
            let r = Report {
                agent: "mate".into(),
                seq,
                stamp_ns: seq,
                viewpoint: robot.viewpoint_of(cell).expect("a viewpoint"),
                detection: robot.detection().clone(),
                outcome: Observation::Miss,
                rfid: None,
            };
            team.fuse(&grid, &scene, &r)
        })
    });
    g.finish();
}

criterion_group!(
    benches,
    planning_step,
    harmonic,
    warm_s2_step,
    fuse_one_look
);
criterion_main!(benches);
