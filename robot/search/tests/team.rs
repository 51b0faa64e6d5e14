//! Team search (section 6.1): fusion exactly once and in any order, intents
//! that inhibit planning only and lapse, and whole teams in simulation.

use std::path::PathBuf;

use homeseek_search::agent::{AgentSpec, PtzAgent, RobotAgent, SearchAgent};
use homeseek_search::belief::{Belief, Observation};
use homeseek_search::grid::Grid;
use homeseek_search::look::Scene;
use homeseek_search::map::HomeMap;
use homeseek_search::planner::{ActionModel, Strategy};
use homeseek_search::team::{
    simulate, Fused, Heard, Idle, Intent, Member, Report, Team, TeamOptions, INTENT_SLACK_S,
};
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

struct Home {
    map: HomeMap,
    grid: Grid,
    scene: Scene,
    prior: Vec<f64>,
}

fn home(res_m: f64) -> Home {
    let map = HomeMap::load(&root().join("deploy/maps/lpr-1.toml")).unwrap();
    let grid = Grid::new(&map, res_m).unwrap();
    let lights = vec![true; map.lights.len()];
    let scene = Scene::new(&grid, &map, &lights);
    let prior = grid.prior(&map, "book").unwrap();
    Home {
        map,
        grid,
        scene,
        prior,
    }
}

fn robot(h: &Home, x: f64, y: f64) -> RobotAgent {
    let AgentSpec::Robot(s) =
        AgentSpec::load(&root().join("deploy/agents/robot-ubot5.toml")).unwrap()
    else {
        panic!()
    };
    RobotAgent::new(s, &h.map, &h.grid, &vec![true; h.map.lights.len()], x, y).unwrap()
}

fn ptz(h: &Home, mount: usize) -> PtzAgent {
    let AgentSpec::Ptz(s) =
        AgentSpec::load(&root().join("deploy/agents/ptz-evi-d100.toml")).unwrap()
    else {
        panic!()
    };
    PtzAgent::new(
        s,
        &h.map.camera_mounts[mount],
        &h.map,
        &h.grid,
        &vec![true; h.map.lights.len()],
    )
}

/// Looks of two agents at cells along their candidate lists, one a hit.
fn reports(h: &Home) -> Vec<Report> {
    let r = robot(h, 6.0, 3.0);
    let p = ptz(h, 1);
    let mut out = Vec::new();
    for (name, agent) in [("robot", &r as &dyn SearchAgent), ("ptz", &p)] {
        let list = agent.candidates().unwrap();
        for (n, c) in list.iter().step_by(list.len() / 20).take(20).enumerate() {
            out.push(Report {
                agent: name.into(),
                seq: n as u64 + 1,
                stamp_ns: 1_000 + n as u64,
                viewpoint: agent.viewpoint_of(c.cell as usize).unwrap(),
                detection: agent.detection().clone(),
                outcome: if n == 7 {
                    Observation::Hit
                } else {
                    Observation::Miss
                },
                rfid: None,
            });
        }
    }
    out
}

#[test]
fn the_same_reports_duplicated_and_in_any_order_fuse_to_the_in_order_result() {
    let h = home(0.05);
    let looks = reports(&h);
    let me = robot(&h, 6.0, 3.0);
    let fresh = || Team::new("me", Belief::new(&h.prior, me.visibility()).unwrap());
    let mut in_order = fresh();
    for r in &looks {
        assert_eq!(in_order.fuse(&h.grid, &h.scene, r), Fused::Applied);
    }
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(7);
    for trial in 0..5 {
        // Every report once or twice, shuffled.
        let mut relayed: Vec<&Report> = looks
            .iter()
            .flat_map(|r| std::iter::repeat_n(r, 1 + rng.random_range(0..2usize)))
            .collect();
        for i in (1..relayed.len()).rev() {
            relayed.swap(i, rng.random_range(0..=i));
        }
        let mut t = fresh();
        let mut dup = 0;
        for r in &relayed {
            if t.fuse(&h.grid, &h.scene, r) == Fused::Duplicate {
                dup += 1;
            }
        }
        assert_eq!(dup, relayed.len() - looks.len(), "trial {trial}");
        let (a, b) = (in_order.belief().pdf(), t.belief().pdf());
        let worst = a
            .iter()
            .zip(&b)
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        assert!(worst < 1e-9, "trial {trial}: pdfs differ by {worst}");
        assert!((in_order.belief().residual() - t.belief().residual()).abs() < 1e-9);
        assert_eq!(t.log().len(), looks.len());
    }
}

#[test]
fn a_teammates_look_heard_past_one_not_heard_is_counted_missing_until_it_comes() {
    let h = home(0.05);
    let looks = reports(&h);
    let me = robot(&h, 6.0, 3.0);
    let mut t = Team::new("robot", Belief::new(&h.prior, me.visibility()).unwrap());
    let ptz: Vec<&Report> = looks.iter().filter(|r| r.agent == "ptz").collect();
    // Its own looks are never missing: it took them.
    for r in looks.iter().filter(|r| r.agent == "robot" && r.seq > 3) {
        t.fuse(&h.grid, &h.scene, r);
    }
    assert_eq!(t.missing(), 0);
    t.fuse(&h.grid, &h.scene, ptz[0]);
    assert_eq!(t.missing(), 0);
    // Numbers 2 to 4 lost: the fifth shows the gap.
    t.fuse(&h.grid, &h.scene, ptz[4]);
    assert_eq!(t.missing(), 3);
    t.fuse(&h.grid, &h.scene, ptz[2]);
    assert_eq!(t.missing(), 2);
    for r in &ptz[1..4] {
        t.fuse(&h.grid, &h.scene, r);
    }
    assert_eq!(t.missing(), 0);
}

#[test]
fn an_intent_inhibits_planning_only_and_its_lapse_brings_the_area_back() {
    let h = home(0.05);
    let me = robot(&h, 6.0, 3.0);
    let mut m = Member::new("me", &h.prior, &me, Strategy::S1).unwrap();
    let first = m.plan(&h.grid, &me, 0).unwrap();
    // A teammate that commits to the very look I would take.
    let mut m = Member::new("me", &h.prior, &me, Strategy::S1).unwrap();
    let before = m.team().belief().pdf();
    let theirs = Intent {
        agent: "mate".into(),
        seq: 1,
        stamp_ns: 0,
        viewpoint: first.intent.viewpoint,
        detection: first.intent.detection.clone(),
        for_s: 5.0,
    };
    assert_eq!(
        m.team_mut().hear(&h.grid, &h.scene, &theirs, 0),
        Heard::Held
    );
    assert_eq!(
        m.team().belief().pdf(),
        before,
        "an intent is no Bayes update"
    );
    let masked = m.plan(&h.grid, &me, 1_000_000_000).unwrap();
    assert_ne!(masked.choice.cell, first.choice.cell);
    // The same intent again, or an older one, is stale.
    assert_eq!(
        m.team_mut().hear(&h.grid, &h.scene, &theirs, 0),
        Heard::Stale
    );
    // No report came: after for_s + slack the area is free again.
    let lapse_ns = ((5.0 + INTENT_SLACK_S) * 1e9) as u64 + 1;
    let again = m.plan(&h.grid, &me, lapse_ns).unwrap();
    assert_eq!(again.choice.cell, first.choice.cell);
    assert_eq!(m.team().lapsed, 1);
}

#[test]
fn a_report_releases_its_intent_and_an_intent_older_than_a_report_is_dropped() {
    let h = home(0.05);
    let looks = reports(&h);
    let me = robot(&h, 6.0, 3.0);
    let mut t = Team::new("me", Belief::new(&h.prior, me.visibility()).unwrap());
    let ptz_look = looks.iter().find(|r| r.agent == "ptz").unwrap();
    let intent = Intent {
        agent: "ptz".into(),
        seq: ptz_look.seq,
        stamp_ns: 0,
        viewpoint: ptz_look.viewpoint,
        detection: ptz_look.detection.clone(),
        for_s: 100.0,
    };
    assert_eq!(t.hear(&h.grid, &h.scene, &intent, 0), Heard::Held);
    assert_eq!(t.claimants().collect::<Vec<_>>(), vec!["ptz"]);
    t.fuse(&h.grid, &h.scene, ptz_look);
    assert_eq!(t.claimants().count(), 0, "the report released the intent");
    // Relayed late, after its report: dropped.
    assert_eq!(t.hear(&h.grid, &h.scene, &intent, 0), Heard::Stale);
    // A leave drops its intent at once and its later messages.
    let next = Intent {
        seq: 99,
        ..intent.clone()
    };
    assert_eq!(t.hear(&h.grid, &h.scene, &next, 0), Heard::Held);
    t.leave("ptz");
    assert_eq!(t.claimants().count(), 0);
    assert_eq!(
        t.fuse(
            &h.grid,
            &h.scene,
            &Report {
                seq: 100,
                ..ptz_look.clone()
            }
        ),
        Fused::Applied,
        "its late looks still count: they are evidence"
    );
    assert_eq!(
        t.hear(&h.grid, &h.scene, &Intent { seq: 101, ..intent }, 0),
        Heard::Stale
    );
}

fn team(h: &Home, ptz_mounts: &[usize]) -> Vec<Box<dyn SearchAgent + Send>> {
    let mut v: Vec<Box<dyn SearchAgent + Send>> = vec![Box::new(robot(h, 6.0, 3.0))];
    for m in ptz_mounts {
        v.push(Box::new(ptz(h, *m)));
    }
    v
}

#[test]
fn a_team_finds_what_its_members_see_and_faster_than_the_robot_alone() {
    let h = home(0.1);
    let opts = |alone| TeamOptions {
        strategy: Strategy::S2_PAPER,
        limit_s: 900.0,
        kill: None,
        alone,
        stop_below: 1e-3,
        ..TeamOptions::default()
    };
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(3);
    let (mut t_team, mut t_robot, mut found_team, mut seen) = (0.0, 0.0, 0, 0);
    for trial in 0..8 {
        let target = Grid::sample(&h.prior, rng.random::<f64>());
        let mut five = team(&h, &[0, 1, 2, 3]);
        if !five.iter().any(|a| a.sees(target)) {
            continue;
        }
        seen += 1;
        let a = simulate(
            &h.grid,
            &h.scene,
            &h.prior,
            &mut five,
            Some(target),
            trial,
            &opts(false),
        );
        let mut alone = team(&h, &[]);
        let b = simulate(
            &h.grid,
            &h.scene,
            &h.prior,
            &mut alone,
            Some(target),
            trial,
            &opts(false),
        );
        if a.found_by.is_some() {
            found_team += 1;
        }
        t_team += a.elapsed_s;
        t_robot += b.elapsed_s;
        // The observer's residual never rises.
        assert!(a.residual_per_s.windows(2).all(|w| w[1] <= w[0] + 1e-12));
    }
    assert!(found_team * 10 >= seen * 8, "found {found_team} of {seen}");
    assert!(t_team < t_robot, "team {t_team:.0} s, robot {t_robot:.0} s");
}

#[test]
fn a_killed_members_claim_lapses_and_the_others_search_its_area() {
    let h = home(0.1);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(11);
    let mut found = 0;
    let mut seen = 0;
    let mut lapsed = 0;
    for trial in 0..12 {
        let target = Grid::sample(&h.prior, rng.random::<f64>());
        let mut three = team(&h, &[0, 2]);
        // Only what the survivors can see counts.
        if ![0, 2].iter().any(|&a| three[a].sees(target)) {
            continue;
        }
        seen += 1;
        let kill_s = 4.0 + 3.0 * trial as f64;
        let t = simulate(
            &h.grid,
            &h.scene,
            &h.prior,
            &mut three,
            Some(target),
            trial,
            &TeamOptions {
                strategy: Strategy::S2_PAPER,
                limit_s: 900.0,
                kill: Some((1, kill_s)),
                alone: false,
                stop_below: 1e-3,
                ..TeamOptions::default()
            },
        );
        lapsed += t.lapsed;
        if t.found_by.is_some() {
            found += 1;
            if t.found_by == Some(1) {
                assert!(
                    t.elapsed_s <= kill_s + 1e-9,
                    "the killed member found nothing after"
                );
            }
        }
    }
    assert!(lapsed > 0, "the killed member's intent never lapsed");
    assert!(found * 10 >= seen * 8, "found {found} of {seen}");
}

#[test]
fn a_robot_keeps_clear_of_a_teammate_standing_where_it_would_look_from() {
    let h = home(0.1);
    let mut r = robot(&h, 6.0, 3.0);
    let list: Vec<usize> = r
        .candidates()
        .unwrap()
        .iter()
        .map(|c| c.cell as usize)
        .collect();
    // A cell it can reach, looked at from a standoff away from where it is.
    let (cell, eye) = list
        .iter()
        .filter(|c| r.cost(**c).is_finite())
        .filter_map(|c| r.viewpoint_of(*c).map(|v| (*c, v.eye_m)))
        .find(|(_, e)| (e[0] - 6.0).hypot(e[1] - 3.0) > 1.5)
        .unwrap();
    let before = r.cost(cell);
    // Another robot stands on that standoff: it cannot drive there.
    r.avoid(&[([eye[0], eye[1], 0.0], 0.25)]);
    assert!(
        !r.cost(cell).is_finite(),
        "it would drive into its teammate"
    );
    // A fixed head has no footprint to avoid.
    r.avoid(&[([eye[0], eye[1], 2.4], 0.0)]);
    assert!((r.cost(cell) - before).abs() < 1e-9);
}

#[test]
fn regression_a_robot_boxed_in_by_teammates_waits_for_them_rather_than_ending_exhausted() {
    let h = home(0.1);
    let mut r = robot(&h, 6.0, 3.0);
    let mut m = Member::new("me", &h.prior, &r, Strategy::S1).unwrap();
    // Teammates stand all around it, shoulder to shoulder.
    let ring: Vec<([f64; 3], f64)> = (0..12)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / 12.0;
            ([6.0 + 0.7 * a.cos(), 3.0 + 0.7 * a.sin(), 0.0], 0.3)
        })
        .collect();
    r.avoid(&ring);
    // What it can look at from inside the ring, it looks at and misses.
    let mut n = 0;
    while let Some(p) = m.plan(&h.grid, &r, 0) {
        m.looked(&h.grid, &h.scene, &p, &[Observation::Miss], 0);
        n += 1;
        assert!(n < 500, "it plans on and on inside the ring");
    }
    assert_eq!(m.idle(&h.grid, &mut r, &ring), Idle::Blocked);
    // It still avoids them after the check.
    assert!(m.plan(&h.grid, &r, 0).is_none());
    // Once they move, it searches on.
    r.avoid(&[]);
    assert!(m.plan(&h.grid, &r, 0).is_some());
}

/// East of x = 8 m, behind a closed gate the robot's map lacks.
const GATE: [f64; 4] = [8.0, 0.0, 12.8, 8.5];

#[test]
fn a_robot_stopped_by_a_gate_its_map_lacks_takes_no_look_and_plans_around_it() {
    let h = home(0.1);
    let mut r = robot(&h, 3.0, 3.0).with_unmapped_obstacle(GATE).unwrap();
    // It believes it can reach the couch, east of the gate.
    let east = (0..h.grid.len())
        .find(|k| {
            r.can_visit(*k)
                && r.viewpoint_of(*k).is_some_and(|v| v.eye_m[0] > 9.0)
                && h.grid.point(*k)[0] > 9.0
        })
        .expect("a cell it looks at from east of the gate");
    let west = (0..h.grid.len())
        .find(|k| r.can_visit(*k) && r.viewpoint_of(*k).is_some_and(|v| v.eye_m[0] < 5.0))
        .unwrap();
    assert!(r.cost(east).is_finite());
    let driven_s = r.visit(east);
    assert!(!r.reached(), "it got through a closed gate");
    let (x, _) = r.position();
    assert!(x < GATE[0], "it stopped at x = {x} m, past the gate");
    assert!(x > 7.0, "it stopped at x = {x} m, short of the gate");
    assert!(driven_s > 0.0);
    // Now it knows: nothing east of the gate is reachable, the west is.
    assert!(!r.can_visit(east) && r.cost(east).is_infinite());
    assert!(r.can_visit(west) && r.cost(west).is_finite());
    r.visit(west);
    assert!(r.reached());
    // A robot cannot start inside it.
    let inside = robot(&h, 10.0, 3.0).with_unmapped_obstacle(GATE);
    assert!(inside.is_err());
}

#[test]
fn a_handicapped_detector_misses_where_its_model_says_it_sees() {
    // The robot alone, the book on the couch, its detector 0 there: it
    // never finds it; without the handicap it does.
    let h = home(0.1);
    let couch: Vec<bool> = (0..h.grid.len())
        .map(|k| {
            matches!(h.grid.place(k), homeseek_search::grid::Place::On(p)
                if h.map.furniture[p as usize].name == "couch")
        })
        .collect();
    let target = (0..h.grid.len())
        .find(|k| couch[*k] && h.prior[*k] > 0.0)
        .unwrap();
    let run = |handicap: Option<homeseek_search::team::Handicap>| {
        let mut team: Vec<Box<dyn SearchAgent + Send>> = vec![Box::new(robot(&h, 9.0, 3.0))];
        simulate(
            &h.grid,
            &h.scene,
            &h.prior,
            &mut team,
            Some(target),
            5,
            &TeamOptions {
                limit_s: 900.0,
                handicap,
                ..TeamOptions::default()
            },
        )
    };
    assert_eq!(run(None).found_by, Some(0));
    let blind = run(Some(homeseek_search::team::Handicap {
        member: 0,
        cells: couch,
        pd_factor: 0.0,
    }));
    assert_eq!(blind.found_by, None);
    // Its looks are all in the log, the observer's.
    assert_eq!(blind.log.len(), blind.looks[0]);
}
