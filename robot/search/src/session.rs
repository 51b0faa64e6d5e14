//! The search loop of one agent (section 5.2): PLAN, MOVE, OBSERVE,
//! LOCALIZE, until the target is localised or the agent's action space is
//! exhausted, recording the residual uncertainty once per simulated second
//! ("a step is one second", Figure 5.6).
//!
//! OBSERVE goes through the [`Observer`] seam: a camera agent's observer
//! grabs a frame (rendered by `homeseek-sim`, or a real camera's) and
//! detects the target in it (`homeseek-vision`); [`ModelSensor`] draws looks from the agent's own
//! detection model instead, for the pure crate's tests and for quick
//! statistical runs. A hit is confirmed by a second look before it counts.

use crate::agent::SearchAgent;
use crate::belief::{Belief, Observation};
use crate::grid::Grid;
use crate::planner::{field, Planner, Strategy};
use crate::planner::{Candidate, Choice};
use crate::rfid::RfidRound;
use rand::{Rng, RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// How a search ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SearchEnd {
    /// Found, confirmed by a second look, and localised.
    Found,
    /// Every visitable cell has nothing left to find.
    Exhausted,
    /// The time limit ran out.
    TimedOut,
    /// The agent sees none of the prior's mass.
    NothingVisible,
}

impl SearchEnd {
    /// As in reports.
    pub fn as_str(self) -> &'static str {
        match self {
            SearchEnd::Found => "found",
            SearchEnd::Exhausted => "exhausted",
            SearchEnd::TimedOut => "timed_out",
            SearchEnd::NothingVisible => "nothing_visible",
        }
    }
}

/// What one look saw.
#[derive(Debug, Clone, PartialEq)]
pub enum Look {
    /// Not the target.
    Miss,
    /// Something that matches the target, and where it seems to be.
    Detected {
        /// Where the look places it (LOCALIZE), if it could.
        position_m: Option<[f64; 3]>,
    },
    /// The sensor gave nothing to look at (a camera's stream lost, its
    /// head unanswering): nothing may be concluded, and a real agent stops.
    Blind {
        /// Why.
        reason: String,
    },
}

/// OBSERVE and LOCALIZE for one agent.
pub trait Observer {
    /// One look centred on `cell` (its centre `point_m`), after the agent
    /// moved there; `field` is what the planner expects it to observe, with
    /// each cell's detection probability.
    fn look(
        &mut self,
        agent: &dyn SearchAgent,
        cell: usize,
        point_m: [f64; 3],
        field: &[(usize, f64)],
    ) -> Look;
    /// The confirming second look, centred on `at_m` (where the first look
    /// placed the target). The localised position if the detection holds.
    fn confirm(&mut self, agent: &dyn SearchAgent, cell: usize, at_m: [f64; 3])
        -> Option<[f64; 3]>;
    /// The RFID round taken with the last look, once, when it is new
    /// evidence (not a repeat of the round before: a fixed reader's rounds
    /// repeat while nothing moves); none for a sensor without a reader.
    fn rfid(&mut self) -> Option<RfidRound> {
        None
    }
}

/// Looks drawn from the agent's detection model against a known target
/// cell (statistical simulation; no pixels).
#[derive(Debug, Clone)]
pub struct ModelSensor {
    target: Option<(usize, [f64; 3])>,
    pd_at_target: f64,
    false_alarm: f64,
    rng: Xoshiro256PlusPlus,
}

impl ModelSensor {
    /// A sensor for a target at `target` (cell and its point), or nowhere.
    pub fn new(
        target: Option<(usize, [f64; 3])>,
        false_alarm: f64,
        rng: Xoshiro256PlusPlus,
    ) -> Self {
        Self {
            target,
            pd_at_target: 0.0,
            false_alarm,
            rng,
        }
    }
}

impl Observer for ModelSensor {
    fn look(
        &mut self,
        _: &dyn SearchAgent,
        _: usize,
        point_m: [f64; 3],
        field: &[(usize, f64)],
    ) -> Look {
        self.pd_at_target = self.target.map_or(0.0, |(t, _)| {
            field
                .iter()
                .find(|(k, _)| *k == t)
                .map_or(0.0, |(_, pd)| *pd)
        });
        if self.rng.random::<f64>() < self.pd_at_target {
            return Look::Detected {
                position_m: self.target.map(|(_, p)| p),
            };
        }
        if self.rng.random::<f64>() < self.false_alarm {
            return Look::Detected {
                position_m: Some(point_m),
            };
        }
        Look::Miss
    }
    fn confirm(&mut self, _: &dyn SearchAgent, _: usize, at_m: [f64; 3]) -> Option<[f64; 3]> {
        (self.rng.random::<f64>() < self.pd_at_target).then_some(at_m)
    }
}

/// The record of one search.
#[derive(Debug, Clone)]
pub struct TrialResult {
    /// Residual uncertainty at each whole second (index = seconds).
    pub residual_per_s: Vec<f64>,
    /// Simulated seconds until found (or until the end).
    pub elapsed_s: f64,
    /// How it ended.
    pub outcome: SearchEnd,
    /// Looks taken (confirming looks included).
    pub looks: usize,
    /// Where the target was localised, for [`SearchEnd::Found`].
    pub found_at_m: Option<[f64; 3]>,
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

/// One step of a running search, as progress reports show it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// The planned action.
    pub choice: Choice,
    /// The cell's centre.
    pub point_m: [f64; 3],
    /// Simulated seconds the step took (move, look, any second look).
    pub duration_s: f64,
    /// Seconds since the search began.
    pub elapsed_s: f64,
    /// Residual uncertainty after the step.
    pub residual: f64,
    /// Whether the first look detected something.
    pub detected: bool,
}

/// A search in progress: the belief, the planner's memory and the clock.
pub struct Search<'g> {
    grid: &'g Grid,
    belief: Option<Belief>,
    planner: Planner,
    strategy: Strategy,
    curve: Vec<f64>,
    t: f64,
    looks: usize,
    stop_below: f64,
    limit_s: f64,
    ended: Option<(SearchEnd, Option<[f64; 3]>)>,
}

impl<'g> Search<'g> {
    /// Starts a search with `prior` for `agent`; it ends when the residual
    /// falls to `stop_below`, or after `limit_s` simulated seconds.
    pub fn new(
        grid: &'g Grid,
        prior: &[f64],
        agent: &dyn SearchAgent,
        strategy: Strategy,
        limit_s: f64,
        stop_below: f64,
    ) -> Self {
        let belief = Belief::new(prior, agent.visibility());
        let ended = belief
            .is_none()
            .then_some((SearchEnd::NothingVisible, None));
        Self {
            grid,
            belief,
            planner: Planner::default(),
            strategy,
            curve: vec![1.0],
            t: 0.0,
            looks: 0,
            stop_below,
            limit_s,
            ended,
        }
    }

    /// The belief now (`None` when the agent sees none of the prior).
    pub fn belief(&self) -> Option<&Belief> {
        self.belief.as_ref()
    }

    /// The residual uncertainty now.
    pub fn residual(&self) -> f64 {
        self.belief.as_ref().map_or(1.0, Belief::residual)
    }

    /// Simulated seconds so far.
    pub fn elapsed_s(&self) -> f64 {
        self.t
    }

    /// How it ended, once it has.
    pub fn outcome(&self) -> Option<SearchEnd> {
        self.ended.map(|(o, _)| o)
    }

    /// Runs one PLAN, MOVE, OBSERVE (and LOCALIZE) step; `None` once ended.
    pub fn step(
        &mut self,
        agent: &mut dyn SearchAgent,
        observer: &mut dyn Observer,
    ) -> Option<Step> {
        if self.ended.is_some() {
            return None;
        }
        let belief = self.belief.as_mut()?;
        if self.t >= self.limit_s {
            self.ended = Some((SearchEnd::TimedOut, None));
            return None;
        }
        if belief.residual() <= self.stop_below {
            self.ended = Some((SearchEnd::Exhausted, None));
            return None;
        }
        let Some(choice) = self.planner.plan(
            self.grid,
            belief,
            agent.light(),
            &AgentModel(agent),
            self.strategy,
        ) else {
            self.ended = Some((SearchEnd::Exhausted, None));
            return None;
        };
        let obs = field(self.grid, agent.light(), &AgentModel(agent), choice.cell);
        let before = belief.residual();
        let start = self.t;
        self.t += agent.visit(choice.cell);
        self.looks += 1;
        record(&mut self.curve, self.t.min(self.limit_s), before);
        let point_m = self.grid.point(choice.cell);
        let look = observer.look(agent, choice.cell, point_m, &obs);
        // Nothing seen is nothing learned: a blind look leaves the belief.
        let blind = matches!(look, Look::Blind { .. });
        let detected = matches!(look, Look::Detected { .. });
        if let Look::Detected { position_m } = look {
            // A second look confirms before reporting (OBSERVE, then LOCALIZE).
            self.t += agent.observe_time_s();
            self.looks += 1;
            if let Some(at) = observer.confirm(agent, choice.cell, position_m.unwrap_or(point_m)) {
                record(&mut self.curve, self.t.min(self.limit_s), belief.residual());
                self.ended = Some((SearchEnd::Found, Some(at)));
                return Some(Step {
                    choice,
                    point_m,
                    duration_s: self.t - start,
                    elapsed_s: self.t,
                    residual: belief.residual(),
                    detected,
                });
            }
            // The first look's hit stands; the second, from the same
            // viewpoint, missed: both are evidence.
            belief.update(&obs, Observation::Hit, agent.false_alarm());
        }
        if !blind {
            belief.update(&obs, Observation::Miss, agent.false_alarm());
        }
        if let Some(round) = observer.rfid() {
            let mut field = Vec::new();
            round.antenna.field(self.grid, &mut field);
            let z = if round.read {
                Observation::Hit
            } else {
                Observation::Miss
            };
            belief.update(&field, z, round.antenna.model.false_read);
        }
        if let Some(last) = self.curve.last_mut() {
            *last = belief.residual();
        }
        Some(Step {
            choice,
            point_m,
            duration_s: self.t - start,
            elapsed_s: self.t,
            residual: belief.residual(),
            detected,
        })
    }

    /// Steps until the search ends.
    pub fn run_to_end(
        mut self,
        agent: &mut dyn SearchAgent,
        observer: &mut dyn Observer,
    ) -> TrialResult {
        while self.step(agent, observer).is_some() {}
        self.finish()
    }

    /// The record of the search so far (ending it).
    pub fn finish(mut self) -> TrialResult {
        let (outcome, found_at_m) = self.ended.unwrap_or((SearchEnd::TimedOut, None));
        let residual = self.residual();
        record(&mut self.curve, self.t.min(self.limit_s), residual);
        TrialResult {
            residual_per_s: self.curve,
            elapsed_s: self.t,
            outcome,
            looks: self.looks,
            found_at_m,
        }
    }
}

#[allow(clippy::too_many_arguments)]
/// Runs one statistical trial with the target in `target`, every look drawn
/// by [`ModelSensor`]; with `None` the target is nowhere (a coverage run,
/// for the residual curve), and the run stops once the residual falls to
/// `stop_below`.
pub fn run(
    grid: &Grid,
    prior: &[f64],
    agent: &mut dyn SearchAgent,
    strategy: Strategy,
    target: Option<usize>,
    rng: &mut Xoshiro256PlusPlus,
    limit_s: f64,
    stop_below: f64,
) -> TrialResult {
    let mut sensor = ModelSensor::new(
        target.map(|c| (c, grid.point(c))),
        agent.false_alarm(),
        Xoshiro256PlusPlus::seed_from_u64(rng.next_u64()),
    );
    Search::new(grid, prior, agent, strategy, limit_s, stop_below).run_to_end(agent, &mut sensor)
}

/// Lets a `&dyn SearchAgent` serve as the planner's action model.
pub struct AgentModel<'a>(pub &'a dyn SearchAgent);

impl crate::planner::ActionModel for AgentModel<'_> {
    fn can_visit(&self, i: usize) -> bool {
        self.0.can_visit(i)
    }
    fn field_half_cells(&self) -> usize {
        self.0.field_half_cells()
    }
    fn pd_bound(&self, i: usize) -> f64 {
        self.0.pd_bound(i)
    }
    fn field(&self, grid: &Grid, light: &[f32], i: usize, out: &mut Vec<(usize, f64)>) {
        self.0.field(grid, light, i, out)
    }
    fn field_weighted(
        &self,
        grid: &Grid,
        light: &[f32],
        i: usize,
        weights: &[f64],
        out: &mut Vec<(usize, f64)>,
    ) {
        self.0.field_weighted(grid, light, i, weights, out)
    }
    fn cost(&self, i: usize) -> f64 {
        self.0.cost(i)
    }
    fn sees(&self, k: usize) -> bool {
        self.0.sees(k)
    }
    fn candidates(&self) -> Option<&[Candidate]> {
        self.0.candidates()
    }
}
