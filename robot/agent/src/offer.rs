//! An agent's offer for a request: the prior it would search (the class's
//! prior shaped by past sightings), the mass of it that it sees, and the
//! expected finds per second of its first step.

use homeseek_keyexprs::agents::{SearchRequest, StrategyName};
use homeseek_keyexprs::ErrorReply;
use homeseek_search::agent::{AgentSpec, SearchAgent};
use homeseek_search::belief::Belief;
use homeseek_search::planner::{Planner, Strategy};
use homeseek_search::session::AgentModel;

use crate::node::Shared;
use crate::request::err;

/// An agent's estimate for a request: the prior it would search, the mass
/// of it that it sees, and its expected finds per second.
pub(crate) struct Estimate {
    pub(crate) prior: Vec<f64>,
    pub(crate) visible_mass: f64,
    pub(crate) utility: f64,
}

/// Whether two requests have the same estimate (the same search, class,
/// history and planner).
pub(crate) fn same_estimate(a: &SearchRequest, b: &SearchRequest) -> bool {
    a.search_id == b.search_id
        && a.class == b.class
        && a.history == b.history
        && a.strategy == b.strategy
}

/// The planner a request names.
pub(crate) fn strategy(name: StrategyName) -> Strategy {
    match name {
        StrategyName::S1 => Strategy::S1,
        StrategyName::S2 => Strategy::S2_PAPER,
    }
}

impl Shared {
    fn observe_and_speed(&self) -> (f64, f64) {
        match &self.cfg.spec {
            AgentSpec::Ptz(s) => (s.observe_time_s, 0.0),
            AgentSpec::Robot(s) => (s.observe_time_s, s.speed_m_s),
        }
    }

    /// The prior, the visible mass, and the first step's expected
    /// detection per second: the agent's offer.
    pub(crate) fn estimate(
        &self,
        agent: &dyn SearchAgent,
        req: &SearchRequest,
    ) -> Result<Estimate, ErrorReply> {
        let base = self
            .grid
            .prior(&self.cfg.map, req.class.as_str())
            .map_err(|e| err("unknown_class", Some("class"), e.to_string()))?;
        let history: Vec<([f64; 3], f64)> = req
            .history
            .iter()
            .map(|h| (h.position_m, h.age_s))
            .collect();
        let prior = self
            .grid
            .prior_with_history(&base, &history, self.cfg.history);
        let visible_mass: f64 = prior
            .iter()
            .zip(agent.visibility())
            .filter(|(_, v)| **v)
            .map(|(p, _)| p)
            .sum();
        let Some(belief) = Belief::new(&prior, agent.visibility()) else {
            return Ok(Estimate {
                prior,
                visible_mass: 0.0,
                utility: 0.0,
            });
        };
        let choice = Planner::default().plan(
            &self.grid,
            &belief,
            agent.light(),
            &AgentModel(agent),
            strategy(req.strategy),
        );
        let (observe_s, speed) = self.observe_and_speed();
        let utility = choice.map_or(0.0, |c| {
            let travel_s = if speed > 0.0 { c.cost / speed } else { c.cost };
            c.u_info * visible_mass / (travel_s + observe_s).max(1e-3)
        });
        Ok(Estimate {
            prior,
            visible_mass,
            utility,
        })
    }
}
