//! The tier manager's decision during an active search, as a pure
//! function ([`decide`]) of what it knows: the offers, which agents it has
//! started and how each is doing, a cancel, and whether its wait ran out.
//! The zenoh adapter (`search` in the crate root) only gathers those and
//! carries out the decision, the way the store's `Core` sits under the
//! gateway.
//!
//! **Recruiting a team (Tier 3).** An offer's `utility_per_s` is the rate
//! at which that agent expects to find the object; searching together,
//! sharing intents and looks, the rates add. So a team of every agent that
//! offers a positive rate expects to take `1 / Σ u`, the best agent alone
//! `1 / max u`. The manager recruits the team when at least two agents
//! offer a positive rate and the team's expected time is below
//! [`TEAM_GAIN`] of the best single agent's (the others add at least 11 %
//! of its rate): a helper too slow to matter is not worth its messages.
//! Otherwise the best single agent searches (Tier 2), and when it has
//! looked everywhere it can, the agents not yet asked are recruited the
//! same way, starting from every look so far.
//!
//! **One grid a session.** A look names the cell it is centred on, so
//! teammates must share a grid: the same map, cell size and shape. The
//! first agent recruited fixes the session's grid ([`GridShape`], from its
//! AgentCaps); only agents on that grid join or take over, and an agent
//! whose grid is unknown searches alone or not at all.

use std::collections::BTreeMap;

use homeseek_keyexprs::agents::{AgentCaps, Outcome, SearchAccepted, SearchProgress, SearchState};
use homeseek_keyexprs::Id;

use crate::AgentSelector;

/// A team searches when its expected time is below this share of the best
/// single agent's.
pub const TEAM_GAIN: f64 = 0.9;

/// How a started agent is doing.
#[derive(Debug, Clone, PartialEq)]
pub enum Doing {
    /// It took the search and has not ended it.
    Searching,
    /// It ended its search in this state, saying this.
    Ended(SearchState, String),
    /// It went offline, or could not be reached, or refused: why.
    Lost(String),
}

/// An agent the manager asked to search.
#[derive(Debug, Clone)]
pub struct Member {
    /// The agent.
    pub agent: Id,
    /// How it is doing.
    pub doing: Doing,
    /// Its latest progress.
    pub last: Option<SearchProgress>,
}

/// The grid an agent searches on: looks are fused cell by cell, so
/// teammates need the same one.
#[derive(Debug, Clone, PartialEq)]
pub struct GridShape {
    /// The map's name.
    pub map: String,
    /// Cell size, metres.
    pub res_m: f64,
    /// Cells along x, along y, and layers.
    pub cells: [u64; 3],
}

impl GridShape {
    /// The grid of an agent's capabilities.
    pub fn of(c: &AgentCaps) -> Self {
        Self {
            map: c.map.clone(),
            res_m: c.res_m,
            cells: [c.nx, c.ny, c.layers],
        }
    }
}

/// What the manager knows of one search.
#[derive(Debug, Clone, Default)]
pub struct Session {
    /// Every offer, by agent name.
    pub offers: Vec<SearchAccepted>,
    /// The agents' grids, from their capabilities.
    pub grids: BTreeMap<String, GridShape>,
    /// The session's grid, once an agent was recruited.
    pub grid: Option<GridShape>,
    /// The agent whose look found it, as the session's log heard it.
    pub found_by: Option<Id>,
    /// Refusals of the dry run, each reason with the agents that gave it.
    pub refusals: Vec<(String, Vec<String>)>,
    /// The agents asked so far.
    pub members: Vec<Member>,
    /// A cancel heard, and why.
    pub cancelled: Option<String>,
    /// The manager's wait ran out.
    pub out_of_time: bool,
}

impl Session {
    /// Records that `agents` were asked to search: the first fixes the
    /// session's grid.
    pub fn recruited(&mut self, agents: &[Id]) {
        for agent in agents {
            if self.grid.is_none() {
                self.grid = self.grids.get(agent.as_str()).cloned();
            }
            self.members.push(Member {
                agent: agent.clone(),
                doing: Doing::Searching,
                last: None,
            });
        }
    }

    /// The member for `agent`, if it was asked.
    pub fn member_mut(&mut self, agent: &str) -> Option<&mut Member> {
        self.members.iter_mut().find(|m| m.agent.as_str() == agent)
    }

    /// Records a progress report of a member (a final one ends it).
    pub fn progress(&mut self, p: &SearchProgress) {
        if let Some(m) = self.member_mut(p.agent.as_str()) {
            if p.state.is_final() {
                m.doing = Doing::Ended(p.state, p.detail.clone());
            } else if matches!(m.doing, Doing::Lost(_)) {
                // Taken for lost (a slow token check), yet it reports: it searches.
                m.doing = Doing::Searching;
            }
            m.last = Some(p.clone());
        }
    }

    /// A member is lost (offline, unreachable): the others go on.
    pub fn lost(&mut self, agent: &str, why: impl Into<String>) {
        if let Some(m) = self.member_mut(agent) {
            if m.doing == Doing::Searching {
                m.doing = Doing::Lost(why.into());
            }
        }
    }
}

/// What people call the thing, for the sentences.
#[derive(Debug, Clone)]
pub struct Subject {
    /// The tag searched for.
    pub tag: String,
    /// Its name ("keys").
    pub name: String,
    /// Its verb ("were").
    pub was: &'static str,
}

/// What the manager does next.
#[derive(Debug, Clone, PartialEq)]
pub enum Decision {
    /// Ask these agents to search (together when more than one).
    Recruit {
        /// The agents.
        agents: Vec<Id>,
        /// 3 for a team, 2 for one agent.
        tier: u8,
        /// Why, for people.
        reason: String,
    },
    /// Wait for progress.
    Wait,
    /// An agent found it: its final progress.
    Found(SearchProgress),
    /// The search is over without a find.
    Stop {
        /// How it ended.
        outcome: Outcome,
        /// The agent it ended with, if one.
        by: Option<Id>,
        /// The residual last reported.
        residual: Option<f64>,
        /// The sentence for people.
        text: String,
    },
}

/// The team to recruit from `offers` (those not yet asked), or `None`:
/// on the session's grid when it has one, else on the best agent's.
pub fn recruit(
    offers: &[&SearchAccepted],
    grids: &BTreeMap<String, GridShape>,
    grid: Option<&GridShape>,
    selector: &dyn AgentSelector,
) -> Option<Decision> {
    let on = |o: &SearchAccepted, g: &GridShape| grids.get(o.agent.as_str()) == Some(g);
    let offers: Vec<&SearchAccepted> = offers
        .iter()
        .copied()
        .filter(|o| grid.is_none_or(|g| on(o, g)))
        .collect();
    let owned: Vec<SearchAccepted> = offers.iter().map(|o| (*o).clone()).collect();
    let best = &owned[selector.choose(&owned)?];
    let able = |o: &&SearchAccepted| o.visible_mass > 0.0 && o.utility_per_s > 0.0;
    // Teammates share the best agent's grid.
    let (team, apart): (Vec<&SearchAccepted>, Vec<&SearchAccepted>) = offers
        .iter()
        .copied()
        .filter(able)
        .partition(|o| grids.get(best.agent.as_str()).is_some_and(|g| on(o, g)));
    let single_s = 1.0 / best.utility_per_s;
    let sum: f64 = team.iter().map(|o| o.utility_per_s).sum();
    let team_s = 1.0 / sum;
    if team.len() >= 2 && team_s < TEAM_GAIN * single_s {
        let mut agents: Vec<Id> = team.iter().map(|o| o.agent.clone()).collect();
        agents.sort();
        let mut reason = format!(
            "{} agents together expect to find it in about {:.0} s, the best alone ({}) in {:.0} s",
            agents.len(),
            team_s,
            best.agent,
            single_s
        );
        if !apart.is_empty() {
            let names: Vec<&str> = apart.iter().map(|o| o.agent.as_str()).collect();
            reason += &format!(
                "; left out, on another grid or none known: {}",
                names.join(", ")
            );
        }
        return Some(Decision::Recruit {
            reason,
            agents,
            tier: 3,
        });
    }
    let able: Vec<&SearchAccepted> = offers.iter().copied().filter(able).collect();
    Some(Decision::Recruit {
        agents: vec![best.agent.clone()],
        tier: 2,
        reason: if able.len() >= 2 {
            format!(
                "{} alone expects {:.0} s; the others would add too little ({:.0} s together)",
                best.agent, single_s, team_s
            )
        } else {
            format!("{} is the only agent that can help", best.agent)
        },
    })
}

/// What to do next, given what is known.
pub fn decide(s: &Session, selector: &dyn AgentSelector, what: &Subject) -> Decision {
    let last = |m: &Member| m.last.as_ref().map(|p| p.residual);
    if let Some(m) = s
        .members
        .iter()
        .find(|m| matches!(m.doing, Doing::Ended(SearchState::Found, _)))
    {
        if let Some(p) = &m.last {
            return Decision::Found(p.clone());
        }
    }
    if let Some(why) = &s.cancelled {
        return Decision::Stop {
            outcome: Outcome::Cancelled,
            by: None,
            residual: None,
            text: format!("The search for the {} was stopped: {why}.", what.tag),
        };
    }
    if s.out_of_time {
        let by = s.members.iter().rev().find(|m| m.doing == Doing::Searching);
        return Decision::Stop {
            outcome: Outcome::Cancelled,
            by: by.map(|m| m.agent.clone()),
            residual: by.and_then(last),
            text: format!("The search for the {} was stopped", what.tag),
        };
    }
    // A cancel of the session was heard above. A member that stopped for a
    // reason of its own (its owner's token never seen), or because a
    // teammate found it (the log heard the `found` look; the finder's own
    // end decides), is done like any other: the others go on, and when
    // none is left the offers not yet used are recruited.
    if s.members.iter().any(|m| m.doing == Doing::Searching) {
        return Decision::Wait;
    }
    let asked = |o: &SearchAccepted| s.members.iter().any(|m| m.agent == o.agent);
    let fresh: Vec<&SearchAccepted> = s.offers.iter().filter(|o| !asked(o)).collect();
    if let Some(d) = recruit(&fresh, &s.grids, s.grid.as_ref(), selector) {
        return d;
    }
    // Nobody is searching and nobody is left to ask.
    let failures: Vec<String> = s
        .members
        .iter()
        .map(|m| match &m.doing {
            Doing::Ended(_, d) | Doing::Lost(d) => format!("{}: {d}", m.agent),
            Doing::Searching => format!("{}: searching", m.agent),
        })
        .collect();
    let by = s.members.last();
    let (outcome, text) = if s.offers.is_empty() {
        let reasons: Vec<String> = s
            .refusals
            .iter()
            .map(|(why, agents)| {
                let mut a = agents.clone();
                a.sort();
                format!("{} ({})", why, a.join(", "))
            })
            .collect();
        (
            Outcome::Unreachable,
            format!(
                "No online agent could take the search for the {}: {}.",
                what.tag,
                reasons.join("; ")
            ),
        )
    } else if s.offers.iter().all(|o| o.visible_mass <= 0.0) {
        (
            Outcome::NotFound,
            format!(
                "No online agent can see any place where the {} could be.",
                what.name
            ),
        )
    } else if !failures.is_empty() {
        (
            Outcome::NotFound,
            format!(
                "The {} {} not found. {}.",
                what.name,
                what.was,
                failures.join("; ")
            ),
        )
    } else {
        (
            Outcome::Unreachable,
            format!("No agent could take the search for the {}.", what.tag),
        )
    };
    Decision::Stop {
        outcome,
        by: by.map(|m| m.agent.clone()),
        residual: by.and_then(last),
        text,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::BestUtilityPerCost;
    use homeseek_keyexprs::Tag;

    fn offer(agent: &str, mass: f64, u: f64) -> SearchAccepted {
        SearchAccepted {
            search_id: 1,
            agent: agent.parse().unwrap(),
            started: false,
            visible_mass: mass,
            expected_time_s: if u > 0.0 { mass / u } else { 0.0 },
            utility_per_s: u,
        }
    }

    fn what() -> Subject {
        Subject {
            tag: "book".into(),
            name: "book".into(),
            was: "was",
        }
    }

    fn progress(agent: &str, state: SearchState, detail: &str) -> SearchProgress {
        SearchProgress {
            search_id: 1,
            agent: agent.parse().unwrap(),
            tag: "book".parse::<Tag>().unwrap(),
            stamp_ns: 1,
            state,
            elapsed_s: 10.0,
            residual: 0.4,
            looks: 3,
            position_m: None,
            sighting: None,
            detail: detail.into(),
        }
    }

    fn started(s: &mut Session, agents: &[&str]) {
        let ids: Vec<Id> = agents.iter().map(|a| a.parse().unwrap()).collect();
        s.recruited(&ids);
    }

    fn grid(res_m: f64) -> GridShape {
        GridShape {
            map: "lpr-1".into(),
            res_m,
            cells: [(14.0 / res_m) as u64, (8.0 / res_m) as u64, 4],
        }
    }

    fn session(offers: Vec<SearchAccepted>) -> Session {
        let grids = offers
            .iter()
            .map(|o| (o.agent.to_string(), grid(0.05)))
            .collect();
        Session {
            offers,
            grids,
            ..Session::default()
        }
    }

    #[test]
    fn only_agents_on_one_grid_search_together_and_take_over() {
        let mut s = session(vec![
            offer("ptz-1", 0.3, 0.01),
            offer("ptz-2", 0.3, 0.01),
            offer("robot", 0.8, 0.02),
            offer("unknown", 0.5, 0.01),
        ]);
        s.grids.insert("ptz-2".into(), grid(0.10));
        s.grids.remove("unknown");
        match decide(&s, &BestUtilityPerCost, &what()) {
            Decision::Recruit {
                agents,
                tier,
                reason,
            } => {
                assert_eq!(tier, 3);
                let names: Vec<&str> = agents.iter().map(Id::as_str).collect();
                assert_eq!(names, ["ptz-1", "robot"]);
                assert!(reason.contains("ptz-2, unknown"), "{reason}");
            }
            d => panic!("{d:?}"),
        }
        started(&mut s, &["ptz-1", "robot"]);
        assert_eq!(s.grid, Some(grid(0.05)));
        // Both done: ptz-2 (another grid) and unknown (no grid known)
        // cannot take over looks numbered on this grid.
        s.progress(&progress(
            "ptz-1",
            SearchState::Exhausted,
            "looked everywhere",
        ));
        s.progress(&progress(
            "robot",
            SearchState::Exhausted,
            "looked everywhere",
        ));
        assert!(matches!(
            decide(&s, &BestUtilityPerCost, &what()),
            Decision::Stop {
                outcome: Outcome::NotFound,
                ..
            }
        ));
    }

    #[test]
    fn agents_that_add_enough_search_as_a_team_and_a_blind_one_never_does() {
        let s = session(vec![
            offer("ptz-1", 0.3, 0.01),
            offer("robot", 0.8, 0.02),
            offer("blind", 0.0, 0.0),
        ]);
        match decide(&s, &BestUtilityPerCost, &what()) {
            Decision::Recruit {
                agents,
                tier,
                reason,
            } => {
                assert_eq!(tier, 3);
                assert_eq!(
                    agents,
                    vec!["ptz-1".parse::<Id>().unwrap(), "robot".parse().unwrap()]
                );
                assert!(reason.contains("robot"), "{reason}");
            }
            d => panic!("{d:?}"),
        }
        // A helper that adds 5 % is not worth a team.
        let s = session(vec![offer("ptz-1", 0.3, 0.001), offer("robot", 0.8, 0.02)]);
        assert!(matches!(
            decide(&s, &BestUtilityPerCost, &what()),
            Decision::Recruit { tier: 2, ref agents, .. } if agents[0].as_str() == "robot"
        ));
    }

    #[test]
    fn an_agent_that_goes_offline_does_not_end_the_search() {
        let mut s = session(vec![offer("a", 0.5, 0.02), offer("b", 0.5, 0.02)]);
        started(&mut s, &["a", "b"]);
        s.lost("a", "went offline");
        assert_eq!(decide(&s, &BestUtilityPerCost, &what()), Decision::Wait);
        // A slow token check took b for lost, yet b reports a step: it searches.
        s.lost("b", "went offline");
        s.progress(&progress("b", SearchState::Running, "looked at the desk"));
        assert_eq!(s.members[1].doing, Doing::Searching);
        let p = progress("b", SearchState::Found, "on the shelf");
        s.progress(&p);
        assert_eq!(decide(&s, &BestUtilityPerCost, &what()), Decision::Found(p));
    }

    #[test]
    fn a_lost_single_agent_hands_over_to_the_next_offer() {
        let mut s = session(vec![offer("a", 0.5, 0.02), offer("b", 0.4, 0.0005)]);
        started(&mut s, &["a"]);
        s.lost("a", "did not answer: no reply");
        match decide(&s, &BestUtilityPerCost, &what()) {
            Decision::Recruit { agents, .. } => assert_eq!(agents[0].as_str(), "b"),
            d => panic!("{d:?}"),
        }
        started(&mut s, &["b"]);
        s.progress(&progress("b", SearchState::Exhausted, "looked everywhere"));
        match decide(&s, &BestUtilityPerCost, &what()) {
            Decision::Stop { outcome, text, .. } => {
                assert_eq!(outcome, Outcome::NotFound);
                assert!(
                    text.contains("a: did not answer") && text.contains("b: looked everywhere"),
                    "{text}"
                );
            }
            d => panic!("{d:?}"),
        }
    }

    #[test]
    fn teammates_stopped_by_a_find_wait_for_the_finder_and_a_cancel_stops_all() {
        let mut s = session(vec![
            offer("a", 0.5, 0.02),
            offer("b", 0.5, 0.02),
            offer("c", 0.5, 0.02),
        ]);
        started(&mut s, &["a", "b", "c"]);
        s.found_by = Some("a".parse().unwrap());
        for mate in ["b", "c"] {
            s.progress(&progress(
                mate,
                SearchState::Cancelled,
                "stopped: a teammate's find",
            ));
        }
        assert_eq!(decide(&s, &BestUtilityPerCost, &what()), Decision::Wait);
        // The finder was lost before the store held its find: the
        // teammates' stops were not a cancel of the session.
        s.lost("a", "went offline");
        assert!(!matches!(
            decide(&s, &BestUtilityPerCost, &what()),
            Decision::Stop {
                outcome: Outcome::Cancelled,
                ..
            }
        ));
        s.cancelled = Some("cancelled by laptop: Ctrl-C".into());
        assert!(matches!(
            decide(&s, &BestUtilityPerCost, &what()),
            Decision::Stop {
                outcome: Outcome::Cancelled,
                ..
            }
        ));
    }

    #[test]
    fn an_agent_that_stopped_for_a_reason_of_its_own_hands_over_to_the_next_offer() {
        let mut s = session(vec![offer("a", 0.5, 0.02), offer("b", 0.4, 0.0005)]);
        started(&mut s, &["a"]);
        s.progress(&progress(
            "a",
            SearchState::Cancelled,
            "its owner's token homeseek/home/search/1/owner was never seen",
        ));
        match decide(&s, &BestUtilityPerCost, &what()) {
            Decision::Recruit { agents, .. } => assert_eq!(agents[0].as_str(), "b"),
            d => panic!("{d:?}"),
        }
        started(&mut s, &["b"]);
        s.progress(&progress("b", SearchState::Exhausted, "looked everywhere"));
        match decide(&s, &BestUtilityPerCost, &what()) {
            Decision::Stop { outcome, text, .. } => {
                assert_eq!(outcome, Outcome::NotFound);
                assert!(text.contains("a: its owner's token"), "{text}");
            }
            d => panic!("{d:?}"),
        }
    }

    #[test]
    fn no_offer_says_why_each_agent_refused() {
        let mut s = session(vec![]);
        s.refusals = vec![("busy".into(), vec!["r2".into(), "r1".into()])];
        match decide(&s, &BestUtilityPerCost, &what()) {
            Decision::Stop { outcome, text, .. } => {
                assert_eq!(outcome, Outcome::Unreachable);
                assert!(text.contains("busy (r1, r2)"), "{text}");
            }
            d => panic!("{d:?}"),
        }
    }
}
