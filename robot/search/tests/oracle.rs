//! Oracle tests of the planner: with zero travel cost and single-cell
//! observation fields, on problems of up to six cells, the look order the
//! planner produces has the optimal expected time to find (exhaustive search
//! over look orders) and matches Blackwell's rule; information gain without
//! the detection probability is not optimal.

use homeseek_search::belief::{Belief, Observation};
use homeseek_search::grid::Grid;
use homeseek_search::map::HomeMap;
use homeseek_search::planner::{field, plan, ActionModel, Strategy};

fn line_grid() -> Grid {
    let map = HomeMap::parse(
        "name = \"line\"\n[room]\nwidth_m = 0.55\ndepth_m = 0.05\nheight_m = 1.0\n[prior.x]\nfloor = 1.0\n",
        "line",
    )
    .unwrap();
    let g = Grid::new(&map, 0.1).unwrap();
    assert_eq!((g.nx, g.ny), (6, 1));
    g
}

struct Boxes {
    pd: Vec<f64>,
    plan_with_pd: bool,
    cost: Vec<f64>,
}

impl ActionModel for Boxes {
    fn can_visit(&self, i: usize) -> bool {
        i < self.pd.len()
    }
    fn field_half_cells(&self) -> usize {
        0
    }
    fn pd_bound(&self, i: usize) -> f64 {
        if self.plan_with_pd {
            self.pd[i]
        } else {
            1.0
        }
    }
    fn cost(&self, i: usize) -> f64 {
        self.cost.get(i).copied().unwrap_or(0.0)
    }
    fn sees(&self, k: usize) -> bool {
        k < self.pd.len()
    }
}

/// Expected looks until found, truncated at the sequence's length.
fn expected_time(prior: &[f64], pd: &[f64], seq: &[usize]) -> f64 {
    let mut unfound: Vec<f64> = prior.to_vec();
    let mut e = 0.0;
    for &s in seq {
        e += unfound.iter().sum::<f64>();
        unfound[s] *= 1.0 - pd[s];
    }
    e
}

fn planner_sequence(grid: &Grid, prior: &[f64], model: &Boxes, looks: usize) -> Vec<usize> {
    let n = grid.len();
    let mut full = vec![0.0; n];
    full[..prior.len()].copy_from_slice(prior);
    let visible: Vec<bool> = (0..n).map(|k| k < prior.len()).collect();
    let mut b = Belief::new(&full, &visible).unwrap();
    let light = vec![1.0f32; n];
    let truth = Boxes {
        pd: model.pd.clone(),
        plan_with_pd: true,
        cost: vec![],
    };
    let mut seq = Vec::new();
    for _ in 0..looks {
        let c = plan(grid, &b, &light, model, Strategy::S1).unwrap();
        seq.push(c.cell);
        // The update always uses the real detection model.
        b.update(&field(grid, &light, &truth, c.cell), Observation::Miss, 0.0);
    }
    seq
}

fn blackwell_sequence(prior: &[f64], pd: &[f64], looks: usize) -> Vec<usize> {
    let mut p = prior.to_vec();
    let mut seq = Vec::new();
    for _ in 0..looks {
        let (best, _) =
            p.iter()
                .zip(pd)
                .map(|(p, d)| p * d)
                .enumerate()
                .fold(
                    (0, f64::MIN),
                    |acc, (i, v)| if v > acc.1 + 1e-15 { (i, v) } else { acc },
                );
        seq.push(best);
        p[best] *= 1.0 - pd[best];
    }
    seq
}

fn optimum(prior: &[f64], pd: &[f64], looks: usize) -> f64 {
    let n = prior.len();
    let mut best = f64::INFINITY;
    let mut seq = vec![0usize; looks];
    let total = n.pow(looks as u32);
    for code in 0..total {
        let mut c = code;
        for s in seq.iter_mut() {
            *s = c % n;
            c /= n;
        }
        best = best.min(expected_time(prior, pd, &seq));
    }
    best
}

#[test]
fn the_planner_looks_in_the_optimal_order() {
    let grid = line_grid();
    let cases: Vec<(Vec<f64>, Vec<f64>)> = vec![
        (vec![0.5, 0.5], vec![0.9, 0.3]),
        (vec![0.2, 0.3, 0.5], vec![0.5, 0.9, 0.2]),
        (vec![0.1, 0.2, 0.3, 0.4], vec![0.95, 0.6, 0.4, 0.2]),
        (
            vec![0.3, 0.05, 0.25, 0.15, 0.25],
            vec![0.3, 0.9, 0.5, 0.8, 0.6],
        ),
        (
            vec![0.1, 0.15, 0.2, 0.25, 0.2, 0.1],
            vec![0.9, 0.7, 0.5, 0.3, 0.6, 0.8],
        ),
    ];
    for (prior, pd) in cases {
        let looks = if prior.len() <= 4 { 7 } else { 6 };
        let model = Boxes {
            pd: pd.clone(),
            plan_with_pd: true,
            cost: vec![],
        };
        let seq = planner_sequence(&grid, &prior, &model, looks);
        let opt = optimum(&prior, &pd, looks);
        let got = expected_time(&prior, &pd, &seq);
        assert!(
            (got - opt).abs() < 1e-9,
            "{prior:?}/{pd:?}: planner {got} vs optimum {opt} ({seq:?})"
        );
        let bw = blackwell_sequence(&prior, &pd, looks);
        assert!((expected_time(&prior, &pd, &bw) - opt).abs() < 1e-9);
        assert_eq!(
            seq, bw,
            "{prior:?}/{pd:?}: the planner follows Blackwell's rule"
        );
    }
}

#[test]
fn information_gain_without_detection_probability_is_not_optimal() {
    let grid = line_grid();
    let prior = vec![0.6, 0.4];
    let pd = vec![0.1, 0.9];
    let blind = Boxes {
        pd: pd.clone(),
        plan_with_pd: false,
        cost: vec![],
    };
    let seq = planner_sequence(&grid, &prior, &blind, 6);
    let opt = optimum(&prior, &pd, 6);
    let got = expected_time(&prior, &pd, &seq);
    assert!(
        got > opt + 0.1,
        "P_d-blind order {seq:?} costs {got}, the optimum {opt}"
    );
}

#[test]
fn with_travel_cost_a_nearer_cell_of_equal_gain_wins() {
    let grid = line_grid();
    let prior = vec![0.25, 0.25, 0.25, 0.25, 0.0, 0.0];
    let pd = vec![0.5; 6];
    let n = grid.len();
    let mut full = vec![0.0; n];
    full[..6].copy_from_slice(&prior);
    let visible: Vec<bool> = (0..n).map(|k| k < 6).collect();
    let b = Belief::new(&full, &visible).unwrap();
    let light = vec![1.0f32; n];
    let model = Boxes {
        pd,
        plan_with_pd: true,
        cost: vec![5.0, 4.0, 1.0, 3.0, 0.5, 0.2],
    };
    let c = plan(&grid, &b, &light, &model, Strategy::S2_PAPER).unwrap();
    assert_eq!(
        c.cell, 2,
        "equal gain: the nearest cell with anything to find"
    );
    let s1 = plan(&grid, &b, &light, &model, Strategy::S1).unwrap();
    assert!(prior[s1.cell] > 0.0);
}
