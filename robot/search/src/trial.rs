//! One simulated search trial: PLAN, MOVE, OBSERVE, LOCALIZE against a
//! target placed by the map's prior, with every look answered by the
//! agent's own detection model (and false alarms), a hit confirmed by a
//! second look, and the residual uncertainty recorded once per simulated
//! second ("a step is one second", Figure 5.6).

use crate::agent::SearchAgent;
use crate::belief::{Belief, Observation};
use crate::grid::Grid;
use crate::planner::{field, Planner, Strategy};

/// A small deterministic generator (SplitMix64): seeds replay runs exactly.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// Seeded.
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }
    /// Next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// How a trial ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Found and confirmed.
    Found,
    /// Every visitable cell has nothing left to find.
    Exhausted,
    /// The time limit ran out.
    TimedOut,
    /// The agent sees none of the prior's mass.
    NothingVisible,
}

/// The record of one trial.
#[derive(Debug, Clone)]
pub struct TrialResult {
    /// Residual uncertainty at each whole second (index = seconds).
    pub residual_per_s: Vec<f64>,
    /// Simulated seconds until found (or until the end).
    pub elapsed_s: f64,
    /// How it ended.
    pub outcome: Outcome,
    /// Looks taken.
    pub looks: usize,
    /// The target's cell (`usize::MAX` in a coverage run).
    pub target: usize,
}

impl TrialResult {
    /// First second at which the residual is at or below `level`.
    pub fn seconds_to(&self, level: f64) -> Option<usize> {
        self.residual_per_s.iter().position(|r| *r <= level)
    }
}

fn record(curve: &mut Vec<f64>, until_s: f64, residual: f64) {
    while (curve.len() as f64) <= until_s {
        curve.push(residual);
    }
}

#[allow(clippy::too_many_arguments)]
/// Runs one trial with the target in `target`; with `None` the target is
/// nowhere (a coverage run, for the residual curve), and the run stops once
/// the residual falls to `stop_below`.
pub fn run(
    grid: &Grid,
    prior: &[f64],
    agent: &mut dyn SearchAgent,
    strategy: Strategy,
    target: Option<usize>,
    rng: &mut Rng,
    limit_s: f64,
    stop_below: f64,
) -> TrialResult {
    let target_cell = target.unwrap_or(usize::MAX);
    let Some(mut belief) = Belief::new(prior, agent.visibility()) else {
        return TrialResult {
            residual_per_s: vec![1.0],
            elapsed_s: 0.0,
            outcome: Outcome::NothingVisible,
            looks: 0,
            target: target_cell,
        };
    };
    let mut curve = vec![1.0];
    let mut t = 0.0;
    let mut looks = 0;
    let alpha = agent.false_alarm();
    let mut planner = Planner::default();
    let outcome = loop {
        if t >= limit_s {
            break Outcome::TimedOut;
        }
        if belief.residual() <= stop_below {
            break Outcome::Exhausted;
        }
        let Some(choice) = planner.plan(grid, &belief, agent.light(), &Model(agent), strategy)
        else {
            break Outcome::Exhausted;
        };
        let obs = field(grid, agent.light(), &Model(agent), choice.cell);
        let before = belief.residual();
        t += agent.visit(choice.cell);
        looks += 1;
        record(&mut curve, t.min(limit_s), before);
        let pd_at_target = obs
            .iter()
            .find(|(k, _)| *k == target_cell)
            .map_or(0.0, |(_, pd)| *pd);
        let look = |rng: &mut Rng| rng.unit() < pd_at_target || rng.unit() < alpha;
        if look(rng) {
            // A second look confirms before reporting (OBSERVE, then LOCALIZE).
            t += agent.observe_time_s();
            looks += 1;
            if rng.unit() < pd_at_target {
                record(&mut curve, t.min(limit_s), belief.residual());
                break Outcome::Found;
            }
        }
        belief.update(&obs, Observation::Miss, alpha);
        if let Some(last) = curve.last_mut() {
            *last = belief.residual();
        }
    };
    record(&mut curve, t.min(limit_s), belief.residual());
    TrialResult {
        residual_per_s: curve,
        elapsed_s: t,
        outcome,
        looks,
        target: target_cell,
    }
}

/// Lets a `&mut dyn SearchAgent` serve as the planner's action model.
struct Model<'a>(&'a dyn SearchAgent);

impl crate::planner::ActionModel for Model<'_> {
    fn can_visit(&self, i: usize) -> bool {
        self.0.can_visit(i)
    }
    fn field_half_cells(&self) -> usize {
        self.0.field_half_cells()
    }
    fn pd_factor(&self, i: usize) -> f64 {
        self.0.pd_factor(i)
    }
    fn cost(&self, i: usize) -> f64 {
        self.0.cost(i)
    }
    fn sees(&self, k: usize) -> bool {
        self.0.sees(k)
    }
}
