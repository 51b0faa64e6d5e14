//! Teammates' limits (section 6.2): what is learned from past searches,
//! and the Figure 6.6 case, where a blind spot of agent A is covered by B.

use homeseek_search::belief::{Belief, Observation};
use homeseek_search::grid::Grid;
use homeseek_search::limits::{Learned, LearnedMap, LimitParams, LimitTerm};
use homeseek_search::map::HomeMap;
use homeseek_search::planner::{field, ActionModel, Planner, Strategy};

/// A corridor of four places in a row, half a metre apart (one cell each).
fn corridor() -> Grid {
    let map = HomeMap::parse(
        "name = \"corridor\"\n[room]\nwidth_m = 2.0\ndepth_m = 0.5\nheight_m = 2.5\n",
        "corridor",
    )
    .unwrap();
    let g = Grid::new(&map, 0.5).unwrap();
    assert_eq!((g.nx, g.ny), (4, 1));
    assert!((0..4).all(|k| g.is_surface(k)));
    g
}

/// An agent in the corridor that looks at one place at a time, believing
/// it detects with `pd` everywhere.
struct Walker {
    at: usize,
    pd: f64,
}

impl ActionModel for Walker {
    fn can_visit(&self, i: usize) -> bool {
        i < 4
    }
    fn field_half_cells(&self) -> usize {
        0
    }
    fn pd_bound(&self, _i: usize) -> f64 {
        self.pd
    }
    fn cost(&self, i: usize) -> f64 {
        (i as f64 - self.at as f64).abs()
    }
    fn sees(&self, _k: usize) -> bool {
        true
    }
}

const TARGET: usize = 2;

/// A and B take turns on one shared belief (every look shared), A first,
/// for at most 12 looks or until one detects the target. A is blind at the
/// target's place (its detector never fires there), which its own model
/// does not know. Returns who looked where, in order, and whether it was
/// found.
fn search(grid: &Grid, limits: Option<(LimitTerm, LimitTerm)>) -> (Vec<(char, usize)>, bool) {
    let light = vec![1.0f32; grid.len()];
    let prior: Vec<f64> = (0..grid.len())
        .map(|k| if k < 4 { 0.25 } else { 0.0 })
        .collect();
    let mut belief = Belief::new(&prior, &vec![true; grid.len()]).unwrap();
    let mut agents = [
        ('A', Walker { at: 3, pd: 0.9 }),
        ('B', Walker { at: 0, pd: 0.9 }),
    ];
    let mut planners = [Planner::default(), Planner::default()];
    if let Some((a, b)) = limits {
        planners[0].set_limit(Some(a));
        planners[1].set_limit(Some(b));
    }
    let mut looks = Vec::new();
    for step in 0..12 {
        let n = step % 2;
        let (name, agent) = &mut agents[n];
        let c = planners[n]
            .plan(grid, &belief, &light, agent, Strategy::S2_PAPER)
            .unwrap();
        agent.at = c.cell;
        looks.push((*name, c.cell));
        if c.cell == TARGET && *name == 'B' {
            return (looks, true);
        }
        belief.update(&field(grid, &light, agent, c.cell), Observation::Miss, 0.0);
    }
    (looks, false)
}

#[test]
fn an_agent_skips_its_blind_spot_and_its_teammate_looks_there_first() {
    let grid = corridor();
    let p = LimitParams::default();
    // Not knowing A's blind spot, the team never finds it: A looks there
    // and misses, and its miss keeps B away.
    let (before, found) = search(&grid, None);
    assert!(!found, "{before:?}");
    assert!(before.contains(&('A', TARGET)), "{before:?}");
    // What a past search taught: A looked there and missed, B found it
    // there (`Learned::learn` is tested below).
    let mut a_obs = LearnedMap::new("A", grid.len());
    let b_obs = LearnedMap::new("B", grid.len());
    a_obs.add_failures(&grid, TARGET, &[0.9], p.obs_sigma_m);
    let (after, found) = search(
        &grid,
        Some((
            LimitTerm::reliability(Some(&a_obs), &[&b_obs], &p, grid.len()),
            LimitTerm::reliability(Some(&b_obs), &[&a_obs], &p, grid.len()),
        )),
    );
    assert!(found, "{after:?}");
    assert!(
        !after.contains(&('A', TARGET)),
        "A looked at its blind spot again: {after:?}"
    );
    // B goes there at its first look: the second of the team.
    assert_eq!(after, [('A', 3), ('B', TARGET)]);
}

#[test]
fn a_failure_is_learned_only_where_the_object_was_found_and_never_of_the_finder() {
    let grid = corridor();
    let mut m = LearnedMap::new("A", grid.len());
    m.add_failures(&grid, 1, &[0.8, 0.5], 0.3);
    let n = m.normalised(grid.len());
    assert_eq!(n[1], 1.0);
    // 0.3 m of spread: the next cells, half a metre away, get a quarter.
    assert!(n[0] < 0.3 && n[2] < 0.3 && n[0] > 0.2, "{n:?}");
    assert!(n[3] < 1e-2, "two cells out: {n:?}");
    // No looks that missed, nothing learned.
    let mut f = LearnedMap::new("B", grid.len());
    f.add_failures(&grid, 1, &[], 0.3);
    assert!(f.normalised(grid.len()).iter().all(|x| *x == 0.0));
}

#[test]
fn a_place_teammates_reach_is_worth_less_and_one_they_never_reach_the_most() {
    let grid = corridor();
    let walker = Walker { at: 0, pd: 0.9 };
    let light = vec![1.0f32; grid.len()];
    let mut reach = LearnedMap::new("mate", grid.len());
    for at in [0, 0, 1] {
        reach.add_look(&grid, at, 0, &field(&grid, &light, &walker, at), 0.5);
    }
    let t = LimitTerm::reach(&[&reach], &LimitParams::default(), grid.len());
    assert_eq!(t.per_cell[0], 0.0, "{:?}", t.per_cell);
    assert!((t.per_cell[1] - 0.5).abs() < 1e-12, "{:?}", t.per_cell);
    assert_eq!(&t.per_cell[2..4], &[1.0, 1.0]);
    assert!((t.weight - 0.4).abs() < 1e-12);
}

fn camera() -> homeseek_search::sensor::DetectionModel {
    homeseek_search::sensor::DetectionModel {
        pd_max: 0.9,
        full_range_m: 3.0,
        zero_range_m: 10.0,
        zoom_penalty: 0.0,
        dark_factor: 1.0,
        false_alarm: 0.01,
    }
}

fn look(agent: &str, seq: u64, at: usize, outcome: Observation) -> homeseek_search::team::Report {
    homeseek_search::team::Report {
        agent: agent.into(),
        seq,
        stamp_ns: seq,
        viewpoint: homeseek_search::look::Viewpoint {
            eye_m: [at as f64 * 0.5 + 0.25, 0.25, 2.0],
            centre: at,
            half_cells: 0,
            zoom01: 0.0,
            max_height_m: f64::INFINITY,
        },
        detection: camera(),
        outcome,
        rfid: None,
    }
}

#[test]
fn a_finished_search_teaches_where_each_looked_and_who_missed_what_was_there() {
    let map = HomeMap::parse(
        "name = \"corridor\"\n[room]\nwidth_m = 2.0\ndepth_m = 0.5\nheight_m = 2.5\n",
        "corridor",
    )
    .unwrap();
    let grid = corridor();
    let scene = homeseek_search::look::Scene::new(&grid, &map, &[]);
    let p = LimitParams::default();
    let mut l = Learned::new("corridor", &grid);
    let looks = [
        look("A", 1, 3, Observation::Miss),
        look("A", 2, 2, Observation::Miss),
        look("B", 1, 0, Observation::Miss),
        look("B", 2, 2, Observation::Hit),
    ];
    l.learn(&grid, &scene, &looks, Some(("B", 2)), &p);
    assert_eq!(l.searches, 1);
    let a = l.reach["A"].normalised(grid.len());
    assert_eq!(a[..4], [0.0, 0.0, 1.0, 1.0]);
    // A missed what was at 2; B found it there and missed nothing there.
    assert_eq!(l.obs["A"].normalised(grid.len())[2], 1.0);
    assert!(!l.obs.contains_key("B"));
    // A's term: its own blind spot is worth less; B's: A's blind spot more.
    let ta = l.term("A", &["B"], &p).unwrap();
    let tb = l.term("B", &["A"], &p).unwrap();
    assert!(ta.per_cell[2] < ta.per_cell[1], "{:?}", ta.per_cell);
    assert!(tb.per_cell[2] > tb.per_cell[1], "{:?}", tb.per_cell);
    // Where A never looked (0 and 1) is worth more to B than where it did.
    assert!(tb.per_cell[0] > tb.per_cell[3], "{:?}", tb.per_cell);
    assert!(l.check("corridor", &grid).is_ok());
}

#[test]
fn learned_limits_that_do_not_fit_are_refused_by_name() {
    let grid = corridor();
    let good = Learned::new("corridor", &grid);
    let mut v = good.clone();
    v.version = 9;
    assert!(v
        .check("corridor", &grid)
        .unwrap_err()
        .contains("version 9"));
    assert!(good
        .check("lpr-1", &grid)
        .unwrap_err()
        .contains("map corridor"));
    let mut cells = good.clone();
    cells.reach.insert("A".into(), LearnedMap::new("A", 3));
    assert!(cells
        .check("corridor", &grid)
        .unwrap_err()
        .contains("reach.A: 3 cells"));
    let mut named = good.clone();
    named
        .obs
        .insert("A".into(), LearnedMap::new("B", grid.len()));
    assert!(named
        .check("corridor", &grid)
        .unwrap_err()
        .contains("obs.A: names agent B"));
    let mut bad = good.clone();
    let mut m = LearnedMap::new("A", grid.len());
    m.sum[1] = f64::NAN;
    bad.obs.insert("A".into(), m);
    assert!(bad
        .check("corridor", &grid)
        .unwrap_err()
        .contains("obs.A: cell 1"));
}

/// A limit bonus fixed per cell kept an agent looking, again and again, at
/// a place its own looks had drained (Figure 6.11's first run: searches of
/// 1356 looks that never ended).
#[test]
fn regression_a_limit_bonus_does_not_hold_an_agent_looking_at_a_place_it_has_drained() {
    let grid = corridor();
    let light = vec![1.0f32; grid.len()];
    let prior: Vec<f64> = (0..grid.len())
        .map(|k| if k < 4 { 0.25 } else { 0.0 })
        .collect();
    let mut belief = Belief::new(&prior, &vec![true; grid.len()]).unwrap();
    let mut walker = Walker { at: 0, pd: 0.9 };
    let mut planner = Planner::default();
    // A teammate is blind at place 0 (the largest bonus the term gives).
    let mut mate = LearnedMap::new("mate", grid.len());
    mate.add_failures(&grid, 0, &[0.9], 0.05);
    let t = LimitTerm::reliability(None, &[&mate], &LimitParams::default(), grid.len());
    assert!(
        t.per_cell[0] > 0.99 && t.per_cell[1] < 0.2,
        "{:?}",
        t.per_cell
    );
    planner.set_limit(Some(t));
    let mut looked = Vec::new();
    for _ in 0..4 {
        let c = planner
            .plan(&grid, &belief, &light, &walker, Strategy::S2_PAPER)
            .unwrap();
        walker.at = c.cell;
        looked.push(c.cell);
        belief.update(
            &field(&grid, &light, &walker, c.cell),
            Observation::Miss,
            0.0,
        );
    }
    // It looks there first, then moves on: four looks, four places.
    assert_eq!(looked[0], 0, "{looked:?}");
    looked.sort_unstable();
    assert_eq!(looked, [0, 1, 2, 3]);
}
