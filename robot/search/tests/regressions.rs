//! One regression test per bug found reading the search against chapter 5
//! (issue 12, section 1), each named after it.

use std::path::PathBuf;

use homeseek_search::agent::{AgentSpec, PtzAgent, RobotAgent, SearchAgent};
use homeseek_search::belief::{Belief, Observation};
use homeseek_search::grid::Grid;
use homeseek_search::limits::LimitTerm;
use homeseek_search::map::HomeMap;
use homeseek_search::planner::{field, ActionModel, Candidate, FieldSums, Planner, Strategy};
use homeseek_search::sensor::Occluders;
use homeseek_search::session::{Look, Observer, Search};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn lpr() -> HomeMap {
    HomeMap::load(&root().join("deploy/maps/lpr-1.toml")).unwrap()
}

fn robot(map: &HomeMap, grid: &Grid) -> RobotAgent {
    let AgentSpec::Robot(s) =
        AgentSpec::load(&root().join("deploy/agents/robot-ubot5.toml")).unwrap()
    else {
        panic!("a robot")
    };
    RobotAgent::new(s, map, grid, &vec![true; map.lights.len()], 6.0, 3.0).unwrap()
}

fn ptz(map: &HomeMap, grid: &Grid, mount: usize) -> PtzAgent {
    let AgentSpec::Ptz(s) =
        AgentSpec::load(&root().join("deploy/agents/ptz-evi-d100.toml")).unwrap()
    else {
        panic!("a PTZ head")
    };
    PtzAgent::new(
        s,
        &map.camera_mounts[mount],
        map,
        grid,
        &vec![true; map.lights.len()],
    )
}

/// The robot's field came from the global visibility map with the centre's
/// P_d everywhere: a miss took mass from places its standoff cannot see.
#[test]
fn regression_a_robot_look_observes_only_what_its_standoff_sees() {
    let map = lpr();
    let grid = Grid::new(&map, 0.05).unwrap();
    let robot = robot(&map, &grid);
    let occ = Occluders::new(&map);
    let prior = grid.prior(&map, "book").unwrap();
    let (mut hidden_somewhere, mut ranges_differ) = (0, 0);
    let candidates: Vec<usize> = robot
        .candidates()
        .unwrap()
        .iter()
        .map(|c| c.cell as usize)
        .collect();
    for &i in candidates.iter().step_by(7) {
        let vp = robot.viewpoint(i).expect("a listed cell has a viewpoint");
        let f = field(&grid, robot.light(), &robot, i);
        for &(k, pd) in &f {
            assert!(
                occ.visible(vp.eye_m, grid.point(k), grid.place(k)),
                "cell {k} in the field of {i} is hidden from its standoff"
            );
            assert!(
                pd > 0.0 && pd <= robot.pd_bound(i) * f64::from(robot.light()[k]) * (1.0 + 1e-6)
            );
        }
        let pds: Vec<f64> = f.iter().map(|(_, p)| *p).collect();
        if pds.iter().any(|p| (p - pds[0]).abs() > 1e-6) {
            ranges_differ += 1;
        }
        // A cell of the square the robot sees from elsewhere, but not from here.
        let in_field: std::collections::BTreeSet<usize> = f.iter().map(|(k, _)| *k).collect();
        let (_, ix, iy) = grid.coords(i);
        let h = robot.field_half_cells();
        let hidden = (0..grid.layers).find_map(|l| {
            (iy.saturating_sub(h)..(iy + h + 1).min(grid.ny)).find_map(|y| {
                (ix.saturating_sub(h)..(ix + h + 1).min(grid.nx)).find_map(|x| {
                    let k = grid.index(l, x, y);
                    (robot.sees(k) && prior[k] > 0.0 && !in_field.contains(&k)).then_some(k)
                })
            })
        });
        if let Some(k) = hidden {
            hidden_somewhere += 1;
            // A miss here leaves that cell's weight as it was (relative to
            // the cells outside the field).
            let mut b = Belief::new(&prior, robot.visibility()).unwrap();
            let far = (0..grid.len())
                .find(|j| {
                    robot.sees(*j) && !in_field.contains(j) && prior[*j] > 0.0 && {
                        let (_, x, y) = grid.coords(*j);
                        x.abs_diff(ix) > 2 * h || y.abs_diff(iy) > 2 * h
                    }
                })
                .unwrap();
            let ratio = |b: &Belief| b.pdf()[k] / b.pdf()[far];
            let before = ratio(&b);
            b.update(&f, Observation::Miss, robot.false_alarm());
            assert!((ratio(&b) - before).abs() <= 1e-9 * before);
        }
    }
    assert!(hidden_somewhere > 0, "no look hides part of its square");
    assert!(ranges_differ > 0, "every look gives all its cells one P_d");
}

/// A PTZ look gave every cell the centre's P_d; each has its own range.
#[test]
fn regression_a_ptz_look_gives_each_cell_its_own_range() {
    let map = lpr();
    let grid = Grid::new(&map, 0.05).unwrap();
    let cam = ptz(&map, &grid, 0);
    let list = cam.candidates().unwrap();
    let c = list[list.len() / 2].cell as usize;
    let f = field(&grid, cam.light(), &cam, c);
    assert!(f.len() > 10);
    let eye = cam.viewpoint(c).eye_m;
    let occ = Occluders::new(&map);
    let range = |k: usize| {
        let p = grid.point(k);
        ((p[0] - eye[0]).powi(2) + (p[1] - eye[1]).powi(2) + (p[2] - eye[2]).powi(2)).sqrt()
    };
    let (near, far) = f.iter().fold((f[0], f[0]), |(n, x), e| {
        (
            if range(e.0) < range(n.0) { *e } else { n },
            if range(e.0) > range(x.0) { *e } else { x },
        )
    });
    assert!(range(far.0) > range(near.0));
    for (k, pd) in &f {
        assert!(occ.visible(eye, grid.point(*k), grid.place(*k)));
        assert!(*pd <= cam.pd_bound(c) * f64::from(cam.light()[*k]) * (1.0 + 1e-6));
    }
    let pds: Vec<f64> = f.iter().map(|(_, p)| *p).collect();
    assert!(pds.iter().any(|p| (p - pds[0]).abs() > 1e-9));
}

/// Plans `steps` looks of the robot with `term` (a per-cell limit term of
/// weight 1) or none, and checks each choice against brute force over every
/// candidate's exact field: its gain is exact and its utility the best.
fn bounded_matches_brute_force(steps: usize, term: Option<Vec<f64>>) {
    let map = lpr();
    let grid = Grid::new(&map, 0.1).unwrap();
    let prior = grid.prior(&map, "book").unwrap();
    let mut robot = robot(&map, &grid);
    let mut b = Belief::new(&prior, robot.visibility()).unwrap();
    let mut planner = Planner::default();
    planner.set_limit(term.clone().map(|per_cell| LimitTerm {
        weight: 1.0,
        per_cell,
    }));
    for step in 0..steps {
        let choice = planner
            .plan(&grid, &b, robot.light(), &robot, Strategy::S2_PAPER)
            .unwrap();
        let (q, total) = b.weights();
        let list: Vec<Candidate> = robot.candidates().unwrap().to_vec();
        let infos: Vec<(usize, f64, f64)> = list
            .iter()
            .map(|c| {
                let i = c.cell as usize;
                let u: f64 = field(&grid, robot.light(), &robot, i)
                    .iter()
                    .map(|(k, pd)| q[*k] * pd)
                    .sum::<f64>()
                    / total;
                (i, u, robot.cost(i))
            })
            .filter(|(_, u, c)| *u > 1e-15 && c.is_finite())
            .collect();
        let max_u = infos.iter().map(|x| x.1).fold(0.0, f64::max);
        assert!(
            (choice.u_info - infos.iter().find(|x| x.0 == choice.cell).unwrap().1).abs() < 1e-12,
            "step {step}: the chosen cell's gain is exact"
        );
        // Its utility is the best any candidate has (max cost over the
        // candidates the bound keeps, which includes these); the limit
        // term counts in proportion to the normalised gain.
        let w = 0.6;
        let max_cost = choice
            .cost
            .max(infos.iter().map(|x| x.2).fold(0.0, f64::max));
        let near = |c: f64| {
            if max_cost > 0.0 {
                1.0 - c / max_cost
            } else {
                1.0
            }
        };
        let best = infos
            .iter()
            .map(|(i, u, c)| {
                let t = term.as_ref().map_or(0.0, |t| t[*i]);
                w * u / max_u + (1.0 - w) * near(*c) + t * u / max_u
            })
            .fold(f64::NEG_INFINITY, f64::max);
        assert!(
            choice.utility >= best - 1e-9,
            "step {step}: chose {} but {best} was on offer",
            choice.utility
        );
        let f = field(&grid, robot.light(), &robot, choice.cell);
        robot.visit(choice.cell);
        b.update(&f, Observation::Miss, robot.false_alarm());
    }
}

/// The bounded planner chooses what evaluating every candidate's exact
/// field would choose.
#[test]
fn the_bounded_planner_chooses_what_exact_fields_everywhere_choose() {
    bounded_matches_brute_force(12, None);
}

/// With a limit term (positive and negative per cell), the bounded
/// planner still chooses what brute force over every candidate chooses.
#[test]
fn the_bounded_planner_with_a_limit_term_chooses_what_brute_force_chooses() {
    let grid = Grid::new(&lpr(), 0.1).unwrap();
    // A fixed, rough term, bonuses and penalties in bands across the room.
    let per_cell: Vec<f64> = (0..grid.len())
        .map(|k| {
            let p = grid.point(k);
            ((p[0] * 1.7).sin() + (p[1] * 2.3).cos()) * 0.9
        })
        .collect();
    bounded_matches_brute_force(10, Some(per_cell));
}

/// Looks that see something at once, and whose confirming look fails.
struct FalseAlarms;

impl Observer for FalseAlarms {
    fn look(&mut self, _: &dyn SearchAgent, _: usize, p: [f64; 3], _: &[(usize, f64)]) -> Look {
        Look::Detected {
            position_m: Some(p),
        }
    }
    fn confirm(&mut self, _: &dyn SearchAgent, _: usize, _: [f64; 3]) -> Option<[f64; 3]> {
        None
    }
}

/// A hit whose confirming look failed was applied as a plain miss.
#[test]
fn regression_a_hit_whose_confirmation_fails_counts_as_a_hit_then_a_miss() {
    let map = lpr();
    let grid = Grid::new(&map, 0.1).unwrap();
    let prior = grid.prior(&map, "book").unwrap();
    let mut agent = robot(&map, &grid);
    let mut search = Search::new(&grid, &prior, &agent, Strategy::S2_PAPER, 600.0, 0.0);
    let step = search.step(&mut agent, &mut FalseAlarms).unwrap();
    assert!(step.detected);
    assert!(search.outcome().is_none(), "an unconfirmed hit is no find");
    let fresh = robot(&map, &grid);
    let f = field(&grid, fresh.light(), &fresh, step.choice.cell);
    let fa = fresh.false_alarm();
    let mut expected = Belief::new(&prior, fresh.visibility()).unwrap();
    expected.update(&f, Observation::Hit, fa);
    expected.update(&f, Observation::Miss, fa);
    let mut miss_only = Belief::new(&prior, fresh.visibility()).unwrap();
    miss_only.update(&f, Observation::Miss, fa);
    let got = search.belief().unwrap().pdf();
    let diff = |a: &[f64], b: &[f64]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max)
    };
    assert!(diff(&got, &expected.pdf()) < 1e-12);
    assert!(diff(&got, &miss_only.pdf()) > 1e-6, "the hit left no trace");
    // The residual is still what the miss alone leaves: a hit finds nothing.
    assert!((search.residual() - miss_only.residual()).abs() < 1e-12);
}

/// The planner keeps its column sums from step to step, summing again only
/// the columns an update touched: they stay what summing every cell gives,
/// through misses, renormalisations and a hit.
#[test]
fn column_sums_kept_up_to_date_equal_sums_taken_afresh() {
    let map = lpr();
    let grid = Grid::new(&map, 0.1).unwrap();
    let prior = grid.prior(&map, "book").unwrap();
    let robot = robot(&map, &grid);
    let mut b = Belief::new(&prior, robot.visibility()).unwrap();
    let cells: Vec<usize> = robot
        .candidates()
        .unwrap()
        .iter()
        .map(|c| c.cell as usize)
        .collect();
    let mut kept = FieldSums::default();
    let h = robot.field_half_cells();
    // More than 64 updates: the belief renormalises on the way.
    for step in 0..80 {
        let at = cells[(step * 37) % cells.len()];
        let z = if step == 50 {
            Observation::Hit
        } else {
            Observation::Miss
        };
        b.update(&field(&grid, robot.light(), &robot, at), z, 0.01);
        kept.rebuild(&grid, &b, robot.light());
        let mut afresh = FieldSums::default();
        afresh.rebuild(&grid, &b, robot.light());
        for &c in cells.iter().step_by(7) {
            let (_, x, y) = grid.coords(c);
            let (k, f) = (kept.window(x, y, h), afresh.window(x, y, h));
            // The table's entries are sums up to 1: a window is good to
            // their rounding, some 1e-16, whichever way its columns came.
            assert!(
                (k - f).abs() <= 1e-12 * f.abs() + 1e-15,
                "step {step}, cell {c}: kept {k}, afresh {f}"
            );
        }
    }
}
