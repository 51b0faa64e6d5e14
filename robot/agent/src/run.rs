//! A search run on the agent's own thread: PLAN, MOVE, OBSERVE, LOCALIZE
//! step by step, the PTZ head commanded to every look, progress published
//! after every step and at the end, and the watch over what keeps the
//! search alive (its owner's token, or the gateways).

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use homeseek_keyexprs::agents::{Read, SearchProgress, SearchRequest, SearchState, TagReads};
use homeseek_keyexprs::keys::{gateway_role, AgentRfidKey, NodesOfRole};
use homeseek_keyexprs::team::LookOutcome;
use homeseek_search::agent::{AgentSpec, SearchAgent};
use homeseek_search::belief::Observation;
use homeseek_search::grid::Grid;
use homeseek_search::limits::LimitParams;
use homeseek_search::look::Scene;
use homeseek_search::planner::field as planner_field;
use homeseek_search::session::{AgentModel, Look, SearchEnd};
use homeseek_search::team::{Idle, Member};
use homeseek_vision::backend::RfidSink;
use homeseek_vision::observe::RfidRead;
use homeseek_zenoh::{hlc_now_ns, publish_wait};
use tracing::{debug, info, warn};
use zenoh::pubsub::Subscriber;
use zenoh::sample::SampleKind;
use zenoh::Wait;

use crate::control::RunControl;
use crate::dump::BeliefDump;
use crate::node::Shared;
use crate::offer::strategy;
use crate::team::{team_look, Heard, Inbox, Logged, TeamSession};

/// Fuses looks of the session's log, noting a teammate's find among them;
/// its own looks of an earlier run of the session number its next after
/// them.
fn absorb(
    member: &mut Member,
    grid: &Grid,
    scene: &Scene,
    me: &str,
    looks: &[Logged],
    mate_found: &mut Option<(String, Option<[f64; 3]>)>,
) {
    for (r, outcome, at) in looks {
        member.team_mut().fuse(grid, scene, r);
        if r.agent == me {
            member.resume_after(r.seq);
        } else if *outcome == LookOutcome::Found {
            *mate_found = Some((r.agent.clone(), *at));
        }
    }
}

/// How often a search publishes a picture of its belief.
const SNAPSHOT_EVERY: Duration = Duration::from_secs(1);

/// How often, at most, a search with a gap in a teammate's looks asks the
/// session's log for them (each ask waits up to two seconds for it).
const LOG_REFETCH_EVERY: Duration = Duration::from_secs(2);

/// How long a robot whose teammates stand between it and everything left
/// waits for them to move before it ends its search.
const BLOCKED_WAIT: Duration = Duration::from_secs(30);

/// How long a search waits to see its owner's token before it takes the
/// owner for gone (zenoh's default lease, 10 s, plus margin).
const OWNER_GRACE: Duration = Duration::from_secs(12);

impl Shared {
    /// What its AgentCaps say of its learned limits from now on.
    fn show_learned(&self, loaded: Result<&homeseek_search::limits::Learned, &str>) {
        *self.learned.lock().unwrap_or_else(|p| p.into_inner()) = crate::learned::shown(loaded);
    }

    /// Watches what keeps a search alive: its owner's token, or, for a
    /// search without one, the gateways. Returns the subscriber to hold for
    /// the search's length and whether the watched token has been seen.
    fn watch_owner(
        &self,
        req: &SearchRequest,
        run: &Arc<RunControl>,
    ) -> (Option<Subscriber<()>>, Arc<AtomicBool>) {
        let seen = Arc::new(AtomicBool::new(false));
        let (key, gone) = match &req.owner {
            Some(owner) => (owner.clone(), format!("its owner went away ({owner})")),
            None => (
                NodesOfRole::new(self.cfg.home.clone(), gateway_role()).to_string(),
                "it lost its gateway, and the search has no owner token".to_string(),
            ),
        };
        let alive = Arc::new(Mutex::new(std::collections::BTreeSet::<String>::new()));
        let (run2, seen2, owned) = (run.clone(), seen.clone(), req.owner.is_some());
        let sub = self
            .session
            .liveliness()
            .declare_subscriber(key.as_str())
            .history(true)
            .callback(move |sample| {
                let mut alive = alive.lock().unwrap_or_else(|p| p.into_inner());
                let k = sample.key_expr().as_str().to_owned();
                match sample.kind() {
                    SampleKind::Put => {
                        alive.insert(k);
                        seen2.store(true, Ordering::SeqCst);
                    }
                    SampleKind::Delete => {
                        alive.remove(&k);
                        if alive.is_empty() {
                            run2.cancel(gone.clone());
                        }
                    }
                }
            })
            .wait();
        match sub {
            Ok(s) => (
                Some(s),
                if owned {
                    seen
                } else {
                    Arc::new(AtomicBool::new(true))
                },
            ),
            Err(e) => {
                warn!("watching {key}: {e}");
                if owned {
                    run.cancel(format!("could not watch its owner's token {key}: {e}"));
                }
                (None, Arc::new(AtomicBool::new(true)))
            }
        }
    }

    /// `visible_mass` turns the agent's local residual (over what it sees)
    /// into the probability the target is anywhere unfound.
    fn progress(
        &self,
        req: &SearchRequest,
        state: SearchState,
        elapsed_s: f64,
        member: Option<&Member>,
        looks: u64,
        visible_mass: f64,
    ) -> SearchProgress {
        SearchProgress {
            search_id: req.search_id,
            agent: self.cfg.agent.clone(),
            tag: req.tag.clone(),
            stamp_ns: hlc_now_ns(&self.session),
            state,
            elapsed_s,
            residual: member
                .map_or(1.0, |m| {
                    m.team().belief().residual() * visible_mass + (1.0 - visible_mass)
                })
                .clamp(0.0, 1.0),
            looks,
            position_m: None,
            sighting: None,
            detail: String::new(),
        }
    }

    fn publish(&self, p: &SearchProgress) {
        let key = homeseek_keyexprs::keys::AgentProgressKey::new(
            self.cfg.home.clone(),
            self.cfg.agent.clone(),
        )
        .to_string();
        if let Err(e) = publish_wait(&self.session, &key, p) {
            warn!("progress: {e}");
        }
    }

    pub(crate) fn run_search(
        &self,
        req: &SearchRequest,
        prior: &[f64],
        visible_mass: f64,
        run: &Arc<RunControl>,
    ) {
        let started = Instant::now();
        let deadline = req.wait_s.map(|w| started + Duration::from_secs_f64(w));
        let (_watch, owner_seen) = self.watch_owner(req, run);
        // Whether the search must stop now, and why (also checks the clock).
        let must_stop = || {
            if let Some(d) = deadline {
                if Instant::now() >= d {
                    run.cancel(format!(
                        "its wait of {:.0} s ran out",
                        req.wait_s.unwrap_or_default()
                    ));
                }
            }
            if !owner_seen.load(Ordering::SeqCst) && started.elapsed() > OWNER_GRACE {
                run.cancel(format!(
                    "its owner's token {} was never seen",
                    req.owner.as_deref().unwrap_or_default()
                ));
            }
            run.stopped().is_some()
        };
        let seed = self.seeds.fetch_add(1, Ordering::SeqCst) ^ req.search_id.rotate_left(17);
        let mut agent = match self.agent_here() {
            Ok(a) => a,
            Err(why) => {
                let mut p = self.progress(req, SearchState::Failed, 0.0, None, 0, 1.0);
                p.detail = format!("it cannot search from where it is: {why}");
                self.publish(&p);
                return;
            }
        };
        let (session, reader) = (self.session.clone(), self.cfg.agent.clone());
        let rfid_key = AgentRfidKey::new(self.cfg.home.clone(), reader.clone()).to_string();
        let sink: RfidSink = Arc::new(move |reads: &[RfidRead]| {
            let msg = TagReads {
                reader: reader.clone(),
                stamp_ns: hlc_now_ns(&session),
                reads: reads
                    .iter()
                    .map(|r| Read {
                        epc: r.epc.to_ascii_lowercase(),
                        rssi_dbm: Some(r.rssi_dbm),
                        antenna: Some(1),
                    })
                    .collect(),
            };
            if let Err(e) = publish_wait(&session, &rfid_key, &msg) {
                warn!("rfid reads: {e}");
            }
        });
        let mut observer =
            match self
                .backend
                .observer(req.class.as_str(), self.kind, &self.grid, seed, sink)
            {
                Ok(o) => o,
                Err(reason) => {
                    let mut p = self.progress(req, SearchState::Failed, 0.0, None, 0, 1.0);
                    p.detail = format!("no observer for class {}: {reason}", req.class);
                    self.publish(&p);
                    return;
                }
            };
        let strategy = strategy(req.strategy);
        let Some(mut member) =
            Member::new(self.cfg.agent.to_string(), prior, agent.as_ref(), strategy)
        else {
            let mut p = self.progress(req, SearchState::NothingVisible, 0.0, None, 0, visible_mass);
            p.detail = "sees none of the places the object could be".into();
            self.publish(&p);
            return;
        };
        let ts = TeamSession {
            session: self.session.clone(),
            home: self.cfg.home.clone(),
            search_id: req.search_id,
            me: self.cfg.agent.clone(),
        };
        let inbox = match ts.open(&self.grid, self.clock.clone()) {
            Ok(i) => Some(i),
            Err(e) => {
                warn!(agent = %self.cfg.agent, "searching without teammates: {e}");
                None
            }
        };
        let (grid, scene) = (&self.grid, &self.scene);
        // What it learned of its team in past searches shapes its plans
        // (frozen for this search; learned from after it).
        let me = self.cfg.agent.as_str();
        let params = LimitParams::default();
        let map_name = self.cfg.map.name.clone();
        let mut learned = match &self.cfg.state_dir {
            None => None,
            Some(dir) => {
                let loaded = crate::learned::load(dir, me, &map_name, &self.grid);
                self.show_learned(loaded.as_ref().map_err(String::as_str));
                match loaded {
                    Ok(l) => Some(l),
                    Err(e) => {
                        warn!(agent = %me, "what it learned of its team is not used, nor learned: {e}");
                        None
                    }
                }
            }
        };
        if let Some(l) = &learned {
            let mut others: Vec<&str> = l
                .reach
                .keys()
                .chain(l.obs.keys())
                .map(String::as_str)
                .filter(|a| *a != me)
                .collect();
            others.sort_unstable();
            others.dedup();
            let term = if req.no_limits {
                let searches = if l.searches == 1 {
                    "1 search".to_string()
                } else {
                    format!("{} searches", l.searches)
                };
                info!(agent = %me, "planning without its teammates' limits learned in {searches}, as asked");
                None
            } else {
                l.term(me, &others, &params)
            };
            if term.is_some() {
                info!(agent = %me, "planning with its teammates' limits learned in {} searches ({})", l.searches, others.join(", "));
            }
            member.set_limit(term);
        }
        let initial_pdf = self
            .cfg
            .belief_out
            .as_ref()
            .map(|_| member.team().belief().pdf());
        // A hand-off or a late join starts from every look of the session so far.
        let mut mate_found: Option<(String, Option<[f64; 3]>)> = None;
        let handed = ts.log(grid);
        absorb(&mut member, grid, scene, me, &handed, &mut mate_found);
        if !handed.is_empty() {
            info!(agent = %self.cfg.agent, "search {}: {} looks of the session so far fused", req.search_id, handed.len());
        }
        let (mut log_fetches, mut fetched) = (1u64, Instant::now());
        let radius_m = match &self.cfg.spec {
            AgentSpec::Robot(s) => s.radius_m,
            AgentSpec::Ptz(_) => 0.0,
        };
        let mut looks = 0u64;
        let mut elapsed_s = 0.0f64;
        let mut outcome: Option<SearchEnd> = None;
        let mut found_at: Option<[f64; 3]> = None;
        let mut last_snapshot: Option<Instant> = None;
        // Since when teammates' bodies have stood between it and what is left.
        let (mut blocked_since, mut boxed_in): (Option<Instant>, bool) = (None, false);
        // Teammates' latest poses.
        let mut others: std::collections::BTreeMap<String, ([f64; 3], f64)> =
            std::collections::BTreeMap::new();
        info!(agent = %self.cfg.agent, tag = %req.tag, "search {} started", req.search_id);
        while !self.stop.load(Ordering::SeqCst) && !must_stop() {
            self.take_in(inbox.as_ref(), &mut member, &mut mate_found, &mut others);
            // A teammate's look numbered past one not heard: the lost ones
            // (a partition, a dropped put) are in the session's log.
            let missing = member.team().missing();
            if missing > 0 && fetched.elapsed() >= LOG_REFETCH_EVERY {
                let log = ts.log(grid);
                absorb(&mut member, grid, scene, me, &log, &mut mate_found);
                log_fetches += 1;
                fetched = Instant::now();
                info!(agent = %self.cfg.agent, "search {}: {missing} teammates' looks missing; the log gave {}",
                    req.search_id, missing - member.team().missing());
            }
            // Robots drive around each other.
            let around: Vec<([f64; 3], f64)> = others.values().copied().collect();
            agent.avoid(&around);
            if mate_found.is_some() {
                break;
            }
            if elapsed_s >= req.limit_s {
                outcome = Some(SearchEnd::TimedOut);
                break;
            }
            if member.team().belief().residual() <= self.cfg.stop_below {
                outcome = Some(SearchEnd::Exhausted);
                break;
            }
            let Some(planned) = member.plan(grid, agent.as_ref(), self.clock.now_ns()) else {
                // Teammates' intents may hide what is left (wait for their
                // reports or their lapse), or their bodies the way to it
                // (wait for them to move, a while).
                let wait = match member.idle(grid, agent.as_mut(), &around) {
                    Idle::Claimed => true,
                    Idle::Blocked => {
                        let since = *blocked_since.get_or_insert_with(Instant::now);
                        boxed_in = since.elapsed() >= BLOCKED_WAIT;
                        !boxed_in
                    }
                    Idle::Done => false,
                };
                if wait {
                    if run.sleep(Duration::from_millis(200)) {
                        break;
                    }
                    continue;
                }
                outcome = Some(SearchEnd::Exhausted);
                break;
            };
            blocked_since = None;
            ts.intent(&planned.intent);
            let cell = planned.choice.cell;
            let point_m = grid.point(cell);
            let mut step_s = agent.visit(cell);
            looks += 1;
            let fail = |reason: String| {
                ts.leave(&reason);
                let mut p = self.progress(
                    req,
                    SearchState::Failed,
                    elapsed_s,
                    Some(&member),
                    looks,
                    visible_mass,
                );
                p.detail = reason;
                warn!(agent = %self.cfg.agent, "search {} failed: {}", req.search_id, p.detail);
                self.publish(&p);
            };
            let moved = match self.command_head(agent.as_ref(), cell) {
                Ok(m) => m,
                Err(reason) => return fail(reason),
            };
            let field = planner_field(grid, agent.light(), &AgentModel(agent.as_ref()), cell);
            let outcomes = match observer.look(agent.as_ref(), cell, point_m, &field) {
                Look::Miss => vec![Observation::Miss],
                // A look that saw nothing must not count as a miss.
                Look::Blind { reason } => {
                    // Stopped while it looked (its drive interrupted): it
                    // ends as cancelled, below, not failed.
                    if run.stopped().is_some() {
                        break;
                    }
                    return fail(format!("its camera gave no frame: {reason}"));
                }
                Look::Detected { position_m } => {
                    // A second look confirms before reporting.
                    step_s += agent.observe_time_s();
                    looks += 1;
                    match observer.confirm(agent.as_ref(), cell, position_m.unwrap_or(point_m)) {
                        Some(at) => {
                            found_at = Some(at);
                            vec![Observation::Hit]
                        }
                        None => vec![Observation::Hit, Observation::Miss],
                    }
                }
            };
            elapsed_s += step_s;
            let mut reports =
                member.looked(grid, scene, &planned, &outcomes, hlc_now_ns(&self.session));
            // The RFID round taken with the look is evidence of its own.
            if let Some(round) = observer.rfid() {
                let now = hlc_now_ns(&self.session);
                reports.push(member.sensed(grid, scene, &planned, &round, now));
            }
            for r in &reports {
                let o = match (r.outcome, found_at) {
                    (Observation::Hit, Some(_)) if r.rfid.is_none() => LookOutcome::Found,
                    (Observation::Hit, _) => LookOutcome::Hit,
                    (Observation::Miss, _) => LookOutcome::Miss,
                };
                ts.look(r, o, found_at.filter(|_| o == LookOutcome::Found));
            }
            ts.pose(agent.aim(point_m).eye_m, radius_m);
            if last_snapshot.is_none_or(|t| t.elapsed() >= SNAPSHOT_EVERY) {
                ts.snapshot(grid, member.team().belief());
                last_snapshot = Some(Instant::now());
            }
            if found_at.is_some() {
                outcome = Some(SearchEnd::Found);
                break;
            }
            if self.cfg.speedup > 0.0 {
                let mut pause = Duration::from_secs_f64((step_s / self.cfg.speedup).min(60.0));
                if let Some(d) = deadline {
                    pause = pause.min(d.saturating_duration_since(Instant::now()));
                }
                if run.sleep(pause) {
                    break;
                }
            }
            if must_stop() {
                break;
            }
            let mut p = self.progress(
                req,
                SearchState::Running,
                elapsed_s,
                Some(&member),
                looks,
                visible_mass,
            );
            p.detail = format!("looked at {}{moved}", self.cfg.map.describe(point_m));
            self.publish(&p);
        }
        // What teammates sent while its last step ran is evidence too: the
        // belief it ends with (and its dump) holds it.
        self.take_in(inbox.as_ref(), &mut member, &mut mate_found, &mut others);
        let cancelled = run.stopped().filter(|_| outcome.is_none());
        let mut p = self.progress(
            req,
            match outcome {
                Some(SearchEnd::Found) => SearchState::Found,
                Some(SearchEnd::Exhausted) => SearchState::Exhausted,
                Some(SearchEnd::TimedOut) => SearchState::TimedOut,
                Some(SearchEnd::NothingVisible) => SearchState::NothingVisible,
                None if cancelled.is_some() || mate_found.is_some() => SearchState::Cancelled,
                None => SearchState::Failed,
            },
            elapsed_s,
            Some(&member),
            looks,
            visible_mass,
        );
        match outcome {
            Some(SearchEnd::Found) => {
                p.position_m = found_at;
                p.detail = found_at.map_or_else(String::new, |x| self.cfg.map.describe(x));
                if let Some(ev) = observer.evidence() {
                    p.sighting = self.report(req, ev);
                }
            }
            Some(SearchEnd::Exhausted) if boxed_in => {
                p.detail = format!(
                    "teammates stood in its way for {:.0} s; {:.0} % of the probability is left where it could look",
                    BLOCKED_WAIT.as_secs_f64(),
                    p.residual * 100.0
                )
            }
            Some(SearchEnd::Exhausted) => {
                p.detail = format!(
                    "looked everywhere it can see ({:.0} % of where it could be); {:.0} % of the probability is left",
                    visible_mass * 100.0,
                    p.residual * 100.0
                )
            }
            Some(SearchEnd::NothingVisible) => p.detail = "sees none of the places the object could be".into(),
            Some(SearchEnd::TimedOut) => p.detail = format!("gave up after {:.0} s", req.limit_s),
            None => {}
        }
        if let Some((who, at)) = &mate_found {
            p.detail = match at {
                Some(at) => format!("{who} found it {}", self.cfg.map.describe(*at)),
                None => format!("{who} found it"),
            };
        } else if let Some(why) = cancelled {
            p.detail = why;
        } else if self.stop.load(Ordering::SeqCst) && outcome.is_none() {
            p.detail = "the agent shut down".into();
        }
        if outcome != Some(SearchEnd::Found) {
            // Its intents go at once, not after their lapse.
            ts.leave(&p.detail);
        }
        if let Some(inbox) = &inbox {
            if inbox.dropped() > 0 {
                info!(agent = %self.cfg.agent, "search {}: {} team messages dropped", req.search_id, inbox.dropped());
            }
        }
        info!(agent = %self.cfg.agent, tag = %req.tag, state = p.state.as_str(), "search {} ended: {}", req.search_id, p.detail);
        if let (Some(l), Some(dir)) = (&mut learned, &self.cfg.state_dir) {
            let found = match (&mate_found, found_at) {
                (_, Some(at)) if outcome == Some(SearchEnd::Found) => Some((me, grid.cell_at(at))),
                (Some((who, Some(at))), _) => Some((who.as_str(), grid.cell_at(*at))),
                _ => None,
            };
            l.learn(grid, scene, member.team().log(), found, &params);
            self.show_learned(Ok(l));
            match crate::learned::save(dir, me, l, grid) {
                Ok(path) => debug!(agent = %me, "learned limits saved to {}", path.display()),
                Err(e) => warn!(agent = %me, "learned limits not saved: {e}"),
            }
        }
        if let (Some(dir), Some(initial_pdf)) = (&self.cfg.belief_out, initial_pdf) {
            let team = member.team();
            let dump = BeliefDump {
                search_id: req.search_id,
                agent: me.to_owned(),
                state: p.state.as_str().to_owned(),
                res_m: grid.res_m,
                cells: grid.len(),
                initial_pdf,
                pdf: team.belief().pdf(),
                residual: team.belief().residual(),
                looks: team
                    .log()
                    .iter()
                    .filter_map(|r| {
                        let o = match r.outcome {
                            Observation::Hit => LookOutcome::Hit,
                            Observation::Miss => LookOutcome::Miss,
                        };
                        team_look(req.search_id, r, o, None).ok()
                    })
                    .collect(),
                duplicates: team.duplicates,
                stale: team.stale,
                lapsed: team.lapsed,
                log_fetches,
                missing: team.missing(),
                dropped: inbox.as_ref().map(Inbox::dropped_by).unwrap_or_default(),
            };
            match dump.write(dir) {
                Ok(path) => debug!(agent = %me, "belief written to {}", path.display()),
                Err(e) => warn!(agent = %me, "belief not written: {e}"),
            }
        }
        self.publish(&p);
    }

    /// Takes in what the team sent since the last time: intents held,
    /// looks fused (a teammate's find noted), leaves, poses.
    fn take_in(
        &self,
        inbox: Option<&Inbox>,
        member: &mut Member,
        mate_found: &mut Option<(String, Option<[f64; 3]>)>,
        others: &mut std::collections::BTreeMap<String, ([f64; 3], f64)>,
    ) {
        let (grid, scene) = (&self.grid, &self.scene);
        for heard in inbox.map(Inbox::drain).unwrap_or_default() {
            match heard {
                Heard::Intent(i) => {
                    member.team_mut().hear(grid, scene, &i, self.clock.now_ns());
                }
                Heard::Look(r, o, at) => {
                    member.team_mut().fuse(grid, scene, &r);
                    if o == LookOutcome::Found {
                        *mate_found = Some((r.agent.clone(), at));
                    }
                }
                Heard::Left(who, why) => {
                    debug!(agent = %self.cfg.agent, "{who} left the search: {why}");
                    // Its intents go; its body stays where it last was.
                    member.team_mut().leave(&who);
                }
                Heard::Pose(who, at, radius_m) => {
                    others.insert(who, (at, radius_m));
                }
            }
        }
    }

    /// Commands the PTZ head, if there is one, to centre on `cell`; says
    /// where the head reports it is.
    fn command_head(&self, agent: &dyn SearchAgent, cell: usize) -> Result<String, String> {
        let mut head = self.head.lock().unwrap_or_else(|p| p.into_inner());
        let (Some(head), Some((pan, tilt, zoom))) = (head.as_mut(), agent.ptz_for_cell(cell))
        else {
            return Ok(String::new());
        };
        let rate = match &self.cfg.spec {
            AgentSpec::Ptz(s) => s.pan_rate_deg_s,
            AgentSpec::Robot(_) => 0.0,
        };
        head.move_to(pan.to_degrees(), tilt.to_degrees(), zoom, rate)
            .map_err(|e| format!("the PTZ head refused the move: {e}"))?;
        let (p, t, z) = head
            .position()
            .map_err(|e| format!("the PTZ head did not report its position: {e}"))?;
        Ok(format!(" (head at pan {p:.1}°, tilt {t:.1}°, zoom {z:.2})"))
    }
}
