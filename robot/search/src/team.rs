//! Team search (chapter 6, section 6.1): every agent keeps its own PDF,
//! plans on it alone, and shares two kinds of message.
//!
//! - An **intent** (the POIM) says which look an agent has committed to,
//!   after PLAN and before it moves. Its teammates inhibit that field at
//!   planning time only ([`Mask`]; never a Bayes update), so when the intent
//!   lapses without its report (the sender failed or was taken away) the
//!   mass comes back and the area is searched again.
//! - A **report** (the ORM) is the look itself, after OBSERVE: where it was
//!   taken from, the sensor's detection model and the outcome. Every
//!   teammate recomputes the field from the shared map ([`Scene::field`])
//!   and fuses it with eq. 5.1 as if it were its own, exactly once per
//!   (agent, sequence number). The updates multiply, so the same reports in
//!   any order, duplicated or late, give the same belief.
//!
//! [`Team`] is one agent's fused state; [`simulate`] runs a whole team in
//! simulated time against a known target with looks drawn from each
//! agent's detection model (the experiments and the pure tests).

use std::collections::{BTreeMap, BTreeSet};

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

use crate::agent::SearchAgent;
use crate::belief::{Belief, Observation};
use crate::grid::Grid;
use crate::limits::LimitTerm;
use crate::look::{Scene, Viewpoint};
use crate::planner::{Choice, Mask, Planner, Strategy};
use crate::rfid::{RfidAntenna, RfidRound};
use crate::sensor::DetectionModel;
use crate::session::{AgentModel, Look, ModelSensor, Observer};

/// What an intent's lapse adds to the sender's own estimate of its look's
/// length, seconds: an intent is held for `for_s` plus this, then its area
/// is free again. A killed agent's intent thus lapses about when its zenoh
/// token does (the lease, 10 s by default) for a PTZ look, and sooner than a
/// robot's long drive would; a token's loss drops its intents at once.
pub const INTENT_SLACK_S: f64 = 2.0;
/// Longest an intent may claim, seconds.
pub const MAX_INTENT_S: f64 = 120.0;

/// One look as the team hears of it (the ORM).
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// The agent that looked.
    pub agent: String,
    /// Its sequence number of the look (1, 2, … per agent and session).
    pub seq: u64,
    /// When it looked, the sender's clock (HLC, UNIX ns).
    pub stamp_ns: u64,
    /// Where it looked from and what the look covered.
    pub viewpoint: Viewpoint,
    /// The sensor's detection model.
    pub detection: DetectionModel,
    /// What it saw.
    pub outcome: Observation,
    /// For an RFID round taken with the look: its antenna. The report's
    /// field is then the antenna's (range and beam), and its outcome
    /// whether the target's tag was read; `viewpoint` and `detection` are
    /// the look's it came with.
    pub rfid: Option<RfidAntenna>,
}

/// A look an agent has committed to (the POIM).
#[derive(Debug, Clone, PartialEq)]
pub struct Intent {
    /// The agent.
    pub agent: String,
    /// The sequence number its report will carry.
    pub seq: u64,
    /// When it committed, the sender's clock (UNIX ns).
    pub stamp_ns: u64,
    /// The look it will take.
    pub viewpoint: Viewpoint,
    /// The sensor's detection model.
    pub detection: DetectionModel,
    /// How long it expects the move and the look to take, seconds.
    pub for_s: f64,
}

/// What fusing a report did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Fused {
    /// Applied to the belief.
    Applied,
    /// Already applied (the same agent and sequence number).
    Duplicate,
}

/// What hearing an intent did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Heard {
    /// Held until its report or its lapse.
    Held,
    /// Older than a report or an intent of the same agent already heard,
    /// or from an agent that has left: dropped.
    Stale,
}

#[derive(Debug, Clone)]
struct Claim {
    seq: u64,
    expires_ns: u64,
    cells: Vec<u32>,
}

/// One agent's team state: its own PDF with every look fused in, the
/// intents it holds, and the log of looks (what a joining agent is given).
#[derive(Debug)]
pub struct Team {
    me: String,
    belief: Belief,
    applied: BTreeMap<String, BTreeSet<u64>>,
    claims: BTreeMap<String, Claim>,
    left: BTreeSet<String>,
    log: Vec<Report>,
    field: Vec<(usize, f64)>,
    /// Reports heard twice.
    pub duplicates: u64,
    /// Intents dropped as stale.
    pub stale: u64,
    /// Intents that lapsed without their report.
    pub lapsed: u64,
}

impl Team {
    /// The team state of agent `me`, starting from `belief` (its local PDF).
    pub fn new(me: impl Into<String>, belief: Belief) -> Self {
        Self {
            me: me.into(),
            belief,
            applied: BTreeMap::new(),
            claims: BTreeMap::new(),
            left: BTreeSet::new(),
            log: Vec::new(),
            field: Vec::new(),
            duplicates: 0,
            stale: 0,
            lapsed: 0,
        }
    }

    /// Its fused belief.
    pub fn belief(&self) -> &Belief {
        &self.belief
    }

    /// Every look applied, in the order applied (own looks included).
    pub fn log(&self) -> &[Report] {
        &self.log
    }

    /// The agent whose state this is.
    pub fn me(&self) -> &str {
        &self.me
    }

    /// Fuses a look (its own or a teammate's), exactly once per agent and
    /// sequence number; it releases that agent's intent up to it.
    pub fn fuse(&mut self, grid: &Grid, scene: &Scene, r: &Report) -> Fused {
        // A look is evidence whoever took it, even an agent that has left
        // (its report may come late, or it may have rejoined).
        let seen = self.applied.entry(r.agent.clone()).or_default();
        if !seen.insert(r.seq) {
            self.duplicates += 1;
            return Fused::Duplicate;
        }
        let false_alarm = match &r.rfid {
            Some(antenna) => {
                antenna.field(grid, &mut self.field);
                antenna.model.false_read
            }
            None => {
                scene.field(grid, &r.detection, &r.viewpoint, &mut self.field);
                r.detection.false_alarm
            }
        };
        self.belief.update(&self.field, r.outcome, false_alarm);
        if self.claims.get(&r.agent).is_some_and(|c| c.seq <= r.seq) {
            self.claims.remove(&r.agent);
        }
        self.log.push(r.clone());
        Fused::Applied
    }

    /// Holds a teammate's intent (its own are not held: it does not inhibit
    /// itself) until `now_ns + for_s + INTENT_SLACK_S`.
    pub fn hear(&mut self, grid: &Grid, scene: &Scene, i: &Intent, now_ns: u64) -> Heard {
        let reported = self
            .applied
            .get(&i.agent)
            .and_then(|s| s.last())
            .is_some_and(|last| *last >= i.seq);
        let older = self.claims.get(&i.agent).is_some_and(|c| c.seq >= i.seq);
        if i.agent == self.me || self.left.contains(&i.agent) || reported || older {
            self.stale += 1;
            return Heard::Stale;
        }
        scene.field(grid, &i.detection, &i.viewpoint, &mut self.field);
        let hold_s = i.for_s.clamp(0.0, MAX_INTENT_S) + INTENT_SLACK_S;
        self.claims.insert(
            i.agent.clone(),
            Claim {
                seq: i.seq,
                expires_ns: now_ns.saturating_add((hold_s * 1e9) as u64),
                cells: self.field.iter().map(|(k, _)| *k as u32).collect(),
            },
        );
        Heard::Held
    }

    /// A teammate withdrew (or its token went): its intent goes at once and
    /// its later intents are dropped (its looks still count).
    pub fn leave(&mut self, agent: &str) {
        self.claims.remove(agent);
        if agent != self.me {
            self.left.insert(agent.to_owned());
        }
    }

    /// Drops the intents that have lapsed by `now_ns`; how many.
    pub fn expire(&mut self, now_ns: u64) -> usize {
        let before = self.claims.len();
        self.claims.retain(|_, c| c.expires_ns > now_ns);
        let gone = before - self.claims.len();
        self.lapsed += gone as u64;
        gone
    }

    /// Looks of teammates it knows were taken but has not fused: a
    /// teammate numbers its looks 1, 2, 3…, so a number heard past one not
    /// heard (lost in a partition, or still on its way) is a gap. The
    /// session's log fills it.
    pub fn missing(&self) -> u64 {
        self.applied
            .iter()
            .filter(|(a, _)| a.as_str() != self.me)
            .map(|(_, s)| s.last().map_or(0, |last| last - s.len() as u64))
            .sum()
    }

    /// The agents whose intents it holds.
    pub fn claimants(&self) -> impl Iterator<Item = &str> {
        self.claims.keys().map(String::as_str)
    }

    /// The planning mask of every intent held.
    pub fn mask_into(&self, grid: &Grid, mask: &mut Mask) {
        mask.clear(grid);
        for c in self.claims.values() {
            mask.add(grid, c.cells.iter().map(|k| *k as usize));
        }
    }
}

/// One agent searching in a team: its team state, planner and the
/// sequence of its looks.
pub struct Member {
    team: Team,
    planner: Planner,
    mask: Mask,
    strategy: Strategy,
    seq: u64,
}

/// Why PLAN found nothing to look at.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Idle {
    /// Teammates' intents hide what is left: their looks or their lapse
    /// will free it.
    Claimed,
    /// Teammates' bodies stand in the way to what is left: it may be free
    /// once they move.
    Blocked,
    /// Nothing it can look at has anything left to find.
    Done,
}

/// A planned look: what to do and the intent to announce.
#[derive(Debug, Clone)]
pub struct Planned {
    /// The planner's choice.
    pub choice: Choice,
    /// The intent (POIM) to send before moving.
    pub intent: Intent,
}

impl Member {
    /// A member named `name` for `agent`, from `prior`; `None` when the
    /// agent sees none of the prior's mass.
    pub fn new(
        name: impl Into<String>,
        prior: &[f64],
        agent: &dyn SearchAgent,
        strategy: Strategy,
    ) -> Option<Self> {
        let belief = Belief::new(prior, agent.visibility())?;
        Some(Self {
            team: Team::new(name, belief),
            planner: Planner::default(),
            mask: Mask::default(),
            strategy,
            seq: 0,
        })
    }

    /// Its team state.
    pub fn team(&self) -> &Team {
        &self.team
    }

    /// Its team state, to fuse and hear teammates' messages.
    pub fn team_mut(&mut self) -> &mut Team {
        &mut self.team
    }

    /// Plans with `limit` added to its utility (its teammates' learned
    /// limits, [`crate::limits`]), or without one.
    pub fn set_limit(&mut self, limit: Option<crate::limits::LimitTerm>) {
        self.planner.set_limit(limit);
    }

    /// Numbers its next look after `seq`: its own looks of an earlier run
    /// of the session (from the log) keep their numbers.
    pub fn resume_after(&mut self, seq: u64) {
        self.seq = self.seq.max(seq);
    }

    /// Whether anything is left to find where it can look, teammates'
    /// intents aside (when nothing is, waiting for them to lapse is futile).
    pub fn anything_left(&mut self, grid: &Grid, agent: &dyn SearchAgent) -> bool {
        self.planner
            .plan(
                grid,
                self.team.belief(),
                agent.light(),
                &AgentModel(agent),
                self.strategy,
            )
            .is_some()
    }

    /// Why [`Member::plan`] found nothing, `others` being the teammates'
    /// bodies the agent avoids (it is made to avoid them again after).
    pub fn idle(
        &mut self,
        grid: &Grid,
        agent: &mut dyn SearchAgent,
        others: &[([f64; 3], f64)],
    ) -> Idle {
        if self.team.claimants().next().is_some() && self.anything_left(grid, agent) {
            return Idle::Claimed;
        }
        if others.iter().all(|(_, r)| *r <= 0.0) {
            return Idle::Done;
        }
        agent.avoid(&[]);
        let free = self.anything_left(grid, agent);
        agent.avoid(others);
        if free {
            Idle::Blocked
        } else {
            Idle::Done
        }
    }

    /// PLAN on its own fused PDF with teammates' intents inhibited; `None`
    /// when nothing it can look at has anything left to find.
    pub fn plan(&mut self, grid: &Grid, agent: &dyn SearchAgent, now_ns: u64) -> Option<Planned> {
        self.team.expire(now_ns);
        self.team.mask_into(grid, &mut self.mask);
        let choice = self.planner.plan_masked(
            grid,
            self.team.belief(),
            agent.light(),
            &AgentModel(agent),
            self.strategy,
            Some(&self.mask),
        )?;
        let viewpoint = agent.viewpoint_of(choice.cell)?;
        let speed_cost_s = match self.strategy {
            Strategy::S1 => agent.cost(choice.cell),
            Strategy::S2 { .. } => choice.cost,
        };
        self.seq += 1;
        Some(Planned {
            choice,
            intent: Intent {
                agent: self.team.me().to_owned(),
                seq: self.seq,
                stamp_ns: now_ns,
                viewpoint,
                detection: agent.detection().clone(),
                for_s: agent.travel_s(speed_cost_s) + agent.observe_time_s(),
            },
        })
    }

    /// The reports of a look taken as `planned`: its outcome, and for a hit
    /// whose confirming look failed the hit and then the miss (two
    /// sequence numbers). Each is fused into its own state before it goes.
    pub fn looked(
        &mut self,
        grid: &Grid,
        scene: &Scene,
        planned: &Planned,
        outcomes: &[Observation],
        now_ns: u64,
    ) -> Vec<Report> {
        let mut out = Vec::new();
        for (n, z) in outcomes.iter().enumerate() {
            if n > 0 {
                self.seq += 1;
            }
            let r = Report {
                agent: self.team.me().to_owned(),
                seq: if n == 0 { planned.intent.seq } else { self.seq },
                stamp_ns: now_ns,
                viewpoint: planned.intent.viewpoint,
                detection: planned.intent.detection.clone(),
                outcome: *z,
                rfid: None,
            };
            self.team.fuse(grid, scene, &r);
            out.push(r);
        }
        out
    }

    /// Fuses and reports the RFID round taken with the look `planned`
    /// (its own sequence number, after the look's).
    pub fn sensed(
        &mut self,
        grid: &Grid,
        scene: &Scene,
        planned: &Planned,
        round: &RfidRound,
        now_ns: u64,
    ) -> Report {
        self.seq += 1;
        let r = Report {
            agent: self.team.me().to_owned(),
            seq: self.seq,
            stamp_ns: now_ns,
            viewpoint: planned.intent.viewpoint,
            detection: planned.intent.detection.clone(),
            outcome: if round.read {
                Observation::Hit
            } else {
                Observation::Miss
            },
            rfid: Some(round.antenna),
        };
        self.team.fuse(grid, scene, &r);
        r
    }
}

/// How a simulated team search ended.
#[derive(Debug, Clone, PartialEq)]
pub struct TeamTrial {
    /// Which member found it (its index), if one did.
    pub found_by: Option<usize>,
    /// Simulated seconds to the find (or to the end).
    pub elapsed_s: f64,
    /// The team's residual at each whole second: an observer that fuses
    /// every look over the whole prior.
    pub residual_per_s: Vec<f64>,
    /// Looks taken by each member (confirming looks included).
    pub looks: Vec<usize>,
    /// Intents that lapsed without their report, summed over the members.
    pub lapsed: u64,
    /// Every look reported, in the order taken (the members named by
    /// [`member_name`]): what the team learns its limits from.
    pub log: Vec<Report>,
    /// Moves that ended short of their viewpoint (an obstacle the member's
    /// map lacks), per member.
    pub blocked: Vec<usize>,
}

/// The name of member `i` of a simulated team.
#[must_use]
pub fn member_name(i: usize) -> String {
    format!("agent-{i}")
}

/// A member whose detector is worse in some cells than its own detection
/// model says (chapter 6's reliability limit): every look's `P_d` at those
/// cells is multiplied by `pd_factor` in the world, not in its model.
#[derive(Debug, Clone)]
pub struct Handicap {
    /// The member.
    pub member: usize,
    /// The cells where it is worse.
    pub cells: Vec<bool>,
    /// Its true `P_d` there over its model's.
    pub pd_factor: f64,
}

/// Options of a simulated team search.
#[derive(Debug, Clone)]
pub struct TeamOptions {
    /// The planner every member uses.
    pub strategy: Strategy,
    /// Simulated seconds before giving up.
    pub limit_s: f64,
    /// Member `i` stops dead (no report, no leave) at `t` seconds.
    pub kill: Option<(usize, f64)>,
    /// Members do not share messages (each searches alone, side by side).
    pub alone: bool,
    /// A member stops once this little of the probability it can see is
    /// left (its own looks and its teammates' fused): the object is not
    /// where it can look.
    pub stop_below: f64,
    /// Each member's learned-limits term (chapter 6's S3), by member; an
    /// empty list or `None` plans without one.
    pub limits: Vec<Option<LimitTerm>>,
    /// A member whose detector is worse in the world than in its model.
    pub handicap: Option<Handicap>,
}

impl Default for TeamOptions {
    /// The chapter-5 S2 utility, 30 simulated minutes, everyone sharing and
    /// well, a member stopping at 1e-3 left, no limits learned.
    fn default() -> Self {
        Self {
            strategy: Strategy::S2_PAPER,
            limit_s: 1800.0,
            kill: None,
            alone: false,
            stop_below: 1e-3,
            limits: Vec::new(),
            handicap: None,
        }
    }
}

/// Runs a team search in simulated time: each member plans, announces its
/// intent, moves and looks (the look drawn from its detection model
/// against `target`), reports, and plans again, the members interleaved by
/// their clocks; messages reach the others at once. The first confirmed
/// detection ends it.
pub fn simulate(
    grid: &Grid,
    scene: &Scene,
    prior: &[f64],
    agents: &mut [Box<dyn SearchAgent + Send>],
    target: Option<usize>,
    seed: u64,
    opts: &TeamOptions,
) -> TeamTrial {
    let n = agents.len();
    let names: Vec<String> = (0..n).map(member_name).collect();
    let mut members: Vec<Option<Member>> = agents
        .iter()
        .zip(&names)
        .map(|(a, name)| Member::new(name.clone(), prior, a.as_ref(), opts.strategy))
        .collect();
    for (m, limit) in members.iter_mut().zip(&opts.limits) {
        if let Some(m) = m {
            m.set_limit(limit.clone());
        }
    }
    let mut blocked = vec![0usize; n];
    let mut seen = Vec::new();
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut sensors: Vec<ModelSensor> = agents
        .iter()
        .map(|a| {
            ModelSensor::new(
                target.map(|c| (c, grid.point(c))),
                a.false_alarm(),
                Xoshiro256PlusPlus::seed_from_u64(rng.random::<u64>()),
            )
        })
        .collect();
    let everywhere = vec![true; grid.len()];
    let mut observer = Team::new(
        "observer",
        Belief::new(prior, &everywhere).expect("a prior"),
    );
    let mut curve = vec![1.0];
    let mut clock_s = vec![0.0f64; n];
    let mut pending: Vec<Option<Planned>> = vec![None; n];
    let mut done = vec![false; n];
    let mut looks = vec![0usize; n];
    let ns = |t: f64| (t * 1e9) as u64;
    let record = |curve: &mut Vec<f64>, t: f64, r: f64| {
        while (curve.len() as f64) <= t {
            curve.push(r);
        }
    };
    for (i, m) in members.iter().enumerate() {
        done[i] = m.is_none();
    }
    let end = |found_by,
               t: f64,
               curve: Vec<f64>,
               looks,
               members: &[Option<Member>],
               observer: &Team,
               blocked: &[usize]| TeamTrial {
        found_by,
        elapsed_s: t,
        residual_per_s: curve,
        looks,
        lapsed: members.iter().flatten().map(|m| m.team().lapsed).sum(),
        log: observer.log().to_vec(),
        blocked: blocked.to_vec(),
    };
    loop {
        // The member whose clock is earliest acts next.
        let Some(i) = (0..n)
            .filter(|i| !done[*i])
            .min_by(|a, b| clock_s[*a].total_cmp(&clock_s[*b]).then(a.cmp(b)))
        else {
            let t = clock_s
                .iter()
                .copied()
                .fold(0.0, f64::max)
                .min(opts.limit_s);
            record(&mut curve, t, observer.belief().residual());
            return end(None, t, curve, looks, &members, &observer, &blocked);
        };
        let t = clock_s[i];
        if t >= opts.limit_s {
            record(&mut curve, opts.limit_s, observer.belief().residual());
            return end(
                None,
                opts.limit_s,
                curve,
                looks,
                &members,
                &observer,
                &blocked,
            );
        }
        if opts.kill.is_some_and(|(k, at)| k == i && t >= at) {
            done[i] = true;
            continue;
        }
        let agent = agents[i].as_mut();
        let Some(member) = members[i].as_mut() else {
            done[i] = true;
            continue;
        };
        if pending[i].is_none() && member.team().belief().residual() <= opts.stop_below {
            done[i] = true;
            continue;
        }
        if let Some(planned) = pending[i].take() {
            // OBSERVE the look it moved for, then report it.
            if !agent.reached() {
                // Stopped short by an obstacle its map lacked: no look; it
                // plans again, and its next intent replaces this one.
                blocked[i] += 1;
                continue;
            }
            let cell = planned.choice.cell;
            let field = crate::planner::field(grid, agent.light(), &AgentModel(&*agent), cell);
            let point = grid.point(cell);
            looks[i] += 1;
            // The world's P_d: the model's, but where a handicap says less.
            let world = match &opts.handicap {
                Some(h) if h.member == i => {
                    seen.clear();
                    seen.extend(
                        field
                            .iter()
                            .map(|&(k, pd)| (k, if h.cells[k] { pd * h.pd_factor } else { pd })),
                    );
                    &seen
                }
                _ => &field,
            };
            let outcomes = match sensors[i].look(&*agent, cell, point, world) {
                Look::Miss => vec![Observation::Miss],
                Look::Blind { .. } => Vec::new(),
                Look::Detected { position_m } => {
                    looks[i] += 1;
                    clock_s[i] += agent.observe_time_s();
                    if sensors[i]
                        .confirm(&*agent, cell, position_m.unwrap_or(point))
                        .is_some()
                    {
                        record(&mut curve, clock_s[i], observer.belief().residual());
                        return end(
                            Some(i),
                            clock_s[i],
                            curve,
                            looks,
                            &members,
                            &observer,
                            &blocked,
                        );
                    }
                    vec![Observation::Hit, Observation::Miss]
                }
            };
            let mut reports = member.looked(grid, scene, &planned, &outcomes, ns(clock_s[i]));
            if let Some(round) = sensors[i].rfid() {
                reports.push(member.sensed(grid, scene, &planned, &round, ns(clock_s[i])));
            }
            record(&mut curve, clock_s[i], observer.belief().residual());
            for r in &reports {
                observer.fuse(grid, scene, r);
                if !opts.alone {
                    for (j, other) in members.iter_mut().enumerate() {
                        if j != i && !done[j] {
                            if let Some(o) = other {
                                o.team_mut().fuse(grid, scene, r);
                            }
                        }
                    }
                }
            }
            if let Some(last) = curve.last_mut() {
                *last = observer.belief().residual();
            }
            continue;
        }
        // PLAN, announce, and set off.
        let member = members[i].as_mut().expect("checked above");
        match member.plan(grid, &*agent, ns(t)) {
            Some(planned) => {
                if !opts.alone {
                    for (j, other) in members.iter_mut().enumerate() {
                        if j != i && !done[j] {
                            if let Some(o) = other {
                                o.team_mut().hear(grid, scene, &planned.intent, ns(t));
                            }
                        }
                    }
                }
                clock_s[i] = t + agent.visit(planned.choice.cell);
                pending[i] = Some(planned);
            }
            None => {
                // Nothing left for it unless a held intent lapses.
                let member = members[i].as_ref().expect("checked above");
                if member.team().claimants().next().is_some() {
                    clock_s[i] = t + 1.0;
                } else {
                    done[i] = true;
                }
            }
        }
    }
}
