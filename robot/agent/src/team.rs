//! The team session's messages for one search (section 6.1 over zenoh):
//! subscribers on the session's `poim/*`, `orm/*` and `leave/*` keys and on
//! the agents' tokens feed an inbox the search thread drains between steps;
//! what it sends (intents, looks, a leave, its pose, a belief snapshot);
//! the session's log fetched when the search starts (a hand-off or a late
//! join begins from every look so far); the conversions between the wire
//! messages and `homeseek_search::team`.

use std::collections::BTreeMap;
use std::sync::mpsc::{channel, Receiver};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use homeseek_keyexprs::keys::{
    AgentAliveKey, AgentsAll, TeamBeliefKey, TeamIntentKey, TeamIntentsAll, TeamLeaveKey,
    TeamLeavesAll, TeamLogKey, TeamLookKey, TeamLooksAll, TeamPoseKey, TeamPosesAll,
};
use homeseek_keyexprs::team::{
    AgentPose, BeliefSnapshot, Detection, LookOutcome, TeamIntent, TeamLeave, TeamLook, TeamLooks,
    View, MAX_SNAPSHOT_CELLS,
};
use homeseek_keyexprs::{Clock, Id, Message};
use homeseek_search::belief::{Belief, Observation};
use homeseek_search::grid::Grid;
use homeseek_search::look::Viewpoint;
use homeseek_search::sensor::DetectionModel;
use homeseek_search::team::{Intent, Report};
use homeseek_zenoh::{hlc_now_ns, publish_wait, query_one_wait, Received};
use tracing::{debug, warn};
use zenoh::pubsub::Subscriber;
use zenoh::sample::SampleKind;
use zenoh::{Session, Wait};

/// How long a starting search waits for the session's log.
const LOG_WAIT: Duration = Duration::from_secs(2);

/// A look of the session's log: the look, its outcome and, for a find,
/// where.
pub(crate) type Logged = (Report, LookOutcome, Option<[f64; 3]>);

/// What a teammate said.
pub(crate) enum Heard {
    Intent(Intent),
    Look(Report, LookOutcome, Option<[f64; 3]>),
    Left(String, String),
    /// A teammate's position and footprint radius.
    Pose(String, [f64; 3], f64),
}

/// The session's messages for the search thread, and what it drops.
pub(crate) struct Inbox {
    rx: Receiver<Heard>,
    _subs: Vec<Subscriber<()>>,
    /// Messages dropped, by (key pattern, reason), logged once each.
    dropped: Arc<Mutex<BTreeMap<(String, String), u64>>>,
}

fn drop_bad(dropped: &Mutex<BTreeMap<(String, String), u64>>, key: &str, why: String) {
    let pattern = key.rsplit_once('/').map_or(key, |(p, _)| p).to_owned();
    let mut d = dropped.lock().unwrap_or_else(|p| p.into_inner());
    let n = d.entry((pattern.clone(), why.clone())).or_default();
    if *n == 0 {
        warn!("team message on {key} dropped: {why}");
    } else {
        debug!("team message on {key} dropped: {why}");
    }
    *n += 1;
}

/// A wire view as the core's viewpoint, checked against this agent's grid.
pub(crate) fn viewpoint(v: &View, grid: &Grid) -> Result<Viewpoint, String> {
    let centre = usize::try_from(v.centre).unwrap_or(usize::MAX);
    if centre >= grid.len() {
        return Err(format!(
            "view.centre {} is outside the session's grid of {} cells",
            v.centre,
            grid.len()
        ));
    }
    Ok(Viewpoint {
        eye_m: v.eye_m,
        centre,
        half_cells: v.half_cells as usize,
        zoom01: v.zoom01,
        max_height_m: v.max_height_m.unwrap_or(f64::INFINITY),
    })
}

/// The core's viewpoint on the wire.
pub(crate) fn view(v: &Viewpoint) -> View {
    View {
        eye_m: v.eye_m,
        centre: v.centre as u64,
        half_cells: v.half_cells as u32,
        zoom01: v.zoom01,
        max_height_m: v.max_height_m.is_finite().then_some(v.max_height_m),
    }
}

pub(crate) fn detection(d: &DetectionModel) -> Detection {
    Detection {
        pd_max: d.pd_max,
        full_range_m: d.full_range_m,
        zero_range_m: d.zero_range_m,
        zoom_penalty: d.zoom_penalty,
        dark_factor: d.dark_factor,
        false_alarm: d.false_alarm,
    }
}

fn model(d: &Detection) -> DetectionModel {
    DetectionModel {
        pd_max: d.pd_max,
        full_range_m: d.full_range_m,
        zero_range_m: d.zero_range_m,
        zoom_penalty: d.zoom_penalty,
        dark_factor: d.dark_factor,
        false_alarm: d.false_alarm,
    }
}

/// A wire look as the core's report (a `found` fuses as a hit), its view
/// checked against the agent's grid.
pub fn report(l: &TeamLook, grid: &Grid) -> Result<Report, String> {
    Ok(Report {
        agent: l.agent.to_string(),
        seq: l.seq,
        stamp_ns: l.stamp_ns,
        viewpoint: viewpoint(&l.view, grid)?,
        detection: model(&l.detection),
        outcome: match l.outcome {
            LookOutcome::Miss => Observation::Miss,
            LookOutcome::Hit | LookOutcome::Found => Observation::Hit,
        },
        rfid: l.rfid.map(|a| homeseek_search::rfid::RfidAntenna {
            at_m: a.at_m,
            toward_m: a.toward_m,
            model: homeseek_search::rfid::RfidModel {
                range_m: a.range_m,
                half_beam_deg: a.half_beam_deg,
                p_read: a.p_read,
                false_read: a.false_read,
            },
        }),
    })
}

/// The core's report on the wire.
pub(crate) fn team_look(
    search_id: u64,
    r: &Report,
    outcome: LookOutcome,
    position_m: Option<[f64; 3]>,
) -> Result<TeamLook, String> {
    Ok(TeamLook {
        search_id,
        agent: r.agent.parse().map_err(|e| format!("agent: {e}"))?,
        seq: r.seq,
        stamp_ns: r.stamp_ns,
        view: view(&r.viewpoint),
        detection: detection(&r.detection),
        outcome,
        position_m,
        rfid: r.rfid.map(|a| homeseek_keyexprs::team::RfidAntenna {
            at_m: a.at_m,
            toward_m: a.toward_m,
            range_m: a.model.range_m,
            half_beam_deg: a.model.half_beam_deg,
            p_read: a.model.p_read,
            false_read: a.model.false_read,
        }),
    })
}

/// The session of one search, as one agent sees and speaks it.
pub(crate) struct TeamSession {
    pub(crate) session: Session,
    pub(crate) home: Id,
    pub(crate) search_id: u64,
    pub(crate) me: Id,
}

impl TeamSession {
    /// Subscribes to the session's messages (its own echoes are skipped)
    /// and to the agents' tokens (a teammate's token going is its leave).
    pub(crate) fn open(&self, grid: &Grid, clock: Arc<dyn Clock>) -> Result<Inbox, String> {
        let (tx, rx) = channel::<Heard>();
        let dropped: Arc<Mutex<BTreeMap<(String, String), u64>>> = Arc::default();
        let mut subs = Vec::new();
        let me = self.me.to_string();
        let grid = Arc::new(grid.clone());
        // Intents.
        {
            let (tx, drop_log, grid, me, sid) = (
                tx.clone(),
                dropped.clone(),
                grid.clone(),
                me.clone(),
                self.search_id,
            );
            let key = TeamIntentsAll::new(self.home.clone(), sid).to_string();
            subs.push(self.subscribe::<TeamIntent>(
                &key,
                clock.clone(),
                move |k, m: TeamIntent| {
                    if !key_names(k, &m.agent, m.search_id, sid) {
                        return drop_bad(&drop_log, k, "the key and the payload disagree".into());
                    }
                    if m.agent.as_str() == me {
                        return;
                    }
                    match viewpoint(&m.view, &grid) {
                        Ok(vp) => {
                            let _ = tx.send(Heard::Intent(Intent {
                                agent: m.agent.to_string(),
                                seq: m.seq,
                                stamp_ns: m.stamp_ns,
                                viewpoint: vp,
                                detection: model(&m.detection),
                                for_s: m.for_s,
                            }));
                        }
                        Err(why) => drop_bad(&drop_log, k, why),
                    }
                },
                dropped.clone(),
            )?);
        }
        // Looks.
        {
            let (tx, drop_log, grid, me, sid) = (
                tx.clone(),
                dropped.clone(),
                grid.clone(),
                me.clone(),
                self.search_id,
            );
            let key = TeamLooksAll::new(self.home.clone(), sid).to_string();
            subs.push(self.subscribe::<TeamLook>(
                &key,
                clock.clone(),
                move |k, m: TeamLook| {
                    if !key_names(k, &m.agent, m.search_id, sid) {
                        return drop_bad(&drop_log, k, "the key and the payload disagree".into());
                    }
                    if m.agent.as_str() == me {
                        return;
                    }
                    match report(&m, &grid) {
                        Ok(r) => {
                            let _ = tx.send(Heard::Look(r, m.outcome, m.position_m));
                        }
                        Err(why) => drop_bad(&drop_log, k, why),
                    }
                },
                dropped.clone(),
            )?);
        }
        // Leaves.
        {
            let (tx, drop_log, sid) = (tx.clone(), dropped.clone(), self.search_id);
            let key = TeamLeavesAll::new(self.home.clone(), sid).to_string();
            subs.push(self.subscribe::<TeamLeave>(
                &key,
                clock.clone(),
                move |k, m: TeamLeave| {
                    if !key_names(k, &m.agent, m.search_id, sid) {
                        return drop_bad(&drop_log, k, "the key and the payload disagree".into());
                    }
                    let _ = tx.send(Heard::Left(m.agent.to_string(), m.reason));
                },
                dropped.clone(),
            )?);
        }
        // Poses: robots keep clear of each other.
        {
            let (tx, drop_log, me, sid) = (tx.clone(), dropped.clone(), me.clone(), self.search_id);
            let key = TeamPosesAll::new(self.home.clone(), sid).to_string();
            subs.push(self.subscribe::<AgentPose>(
                &key,
                clock,
                move |k, m: AgentPose| {
                    if !key_names(k, &m.agent, m.search_id, sid) {
                        return drop_bad(&drop_log, k, "the key and the payload disagree".into());
                    }
                    if m.agent.as_str() != me {
                        let _ = tx.send(Heard::Pose(m.agent.to_string(), m.position_m, m.radius_m));
                    }
                },
                dropped.clone(),
            )?);
        }
        // Tokens: an agent whose token goes has left (its lease ran out).
        let tokens = self
            .session
            .liveliness()
            .declare_subscriber(AgentsAll::new(self.home.clone()).to_string())
            .callback(move |s| {
                if s.kind() == SampleKind::Delete {
                    if let Ok(k) = AgentAliveKey::parse(s.key_expr().as_str()) {
                        let _ = tx.send(Heard::Left(
                            k.agent.to_string(),
                            "its liveliness token went".into(),
                        ));
                    }
                }
            })
            .wait()
            .map_err(|e| format!("watching the agents' tokens: {e}"))?;
        subs.push(tokens);
        Ok(Inbox {
            rx,
            _subs: subs,
            dropped,
        })
    }

    fn subscribe<M: Message + Send + 'static>(
        &self,
        key: &str,
        clock: Arc<dyn Clock>,
        on: impl Fn(&str, M) + Send + Sync + 'static,
        dropped: Arc<Mutex<BTreeMap<(String, String), u64>>>,
    ) -> Result<Subscriber<()>, String> {
        let sub =
            homeseek_zenoh::subscribe_wait::<M, _>(&self.session, key, clock, move |r| match r {
                Received::Msg { key, msg, .. } => on(&key, msg),
                Received::Bad { key, error } => drop_bad(&dropped, &key, error.to_string()),
            });
        sub.map_err(|e| format!("subscribing to {key}: {e}"))
    }

    /// Every look of the session so far, from whoever serves its log.
    pub(crate) fn log(&self, grid: &Grid) -> Vec<Logged> {
        let key = TeamLogKey::new(self.home.clone(), self.search_id).to_string();
        match query_one_wait::<TeamLooks>(&self.session, &key, None, LOG_WAIT) {
            Ok(log) => log
                .looks
                .iter()
                .filter(|l| l.search_id == self.search_id)
                .filter_map(|l| match report(l, grid) {
                    Ok(r) => Some((r, l.outcome, l.position_m)),
                    Err(why) => {
                        warn!("a look of the session's log dropped: {why}");
                        None
                    }
                })
                .collect(),
            Err(e) => {
                debug!("no log of search {} ({e}): starting afresh", self.search_id);
                Vec::new()
            }
        }
    }

    pub(crate) fn intent(&self, i: &Intent) {
        let msg = TeamIntent {
            search_id: self.search_id,
            agent: self.me.clone(),
            seq: i.seq,
            stamp_ns: hlc_now_ns(&self.session),
            view: view(&i.viewpoint),
            detection: detection(&i.detection),
            for_s: i.for_s.clamp(0.0, homeseek_keyexprs::team::MAX_INTENT_S),
        };
        let key = TeamIntentKey::new(self.home.clone(), self.search_id, self.me.clone());
        self.put(&key.to_string(), &msg);
    }

    pub(crate) fn look(&self, r: &Report, outcome: LookOutcome, position_m: Option<[f64; 3]>) {
        match team_look(self.search_id, r, outcome, position_m) {
            Ok(msg) => {
                let key = TeamLookKey::new(self.home.clone(), self.search_id, self.me.clone());
                self.put(&key.to_string(), &msg);
            }
            Err(e) => warn!("look not sent: {e}"),
        }
    }

    pub(crate) fn leave(&self, reason: &str) {
        let msg = TeamLeave {
            search_id: self.search_id,
            agent: self.me.clone(),
            stamp_ns: hlc_now_ns(&self.session),
            reason: reason.chars().take(200).collect(),
        };
        let key = TeamLeaveKey::new(self.home.clone(), self.search_id, self.me.clone());
        self.put(&key.to_string(), &msg);
    }

    pub(crate) fn pose(&self, position_m: [f64; 3], radius_m: f64) {
        let msg = AgentPose {
            search_id: self.search_id,
            agent: self.me.clone(),
            stamp_ns: hlc_now_ns(&self.session),
            position_m,
            radius_m,
        };
        let key = TeamPoseKey::new(self.home.clone(), self.search_id, self.me.clone());
        self.put(&key.to_string(), &msg);
    }

    pub(crate) fn snapshot(&self, grid: &Grid, belief: &Belief) {
        let msg = snapshot(
            self.search_id,
            &self.me,
            hlc_now_ns(&self.session),
            grid,
            belief,
        );
        let key = TeamBeliefKey::new(self.home.clone(), self.search_id, self.me.clone());
        self.put(&key.to_string(), &msg);
    }

    fn put<M: Message>(&self, key: &str, msg: &M) {
        if let Err(e) = publish_wait(&self.session, key, msg) {
            warn!("{key}: {e}");
        }
    }
}

/// Whether the key's search and agent are the payload's.
fn key_names(key: &str, agent: &Id, search_id: u64, session: u64) -> bool {
    let mut parts = key.rsplitn(3, '/');
    let (Some(a), Some(_kind), Some(rest)) = (parts.next(), parts.next(), parts.next()) else {
        return false;
    };
    let id = rest.rsplit('/').next().and_then(|s| s.parse::<u64>().ok());
    a == agent.as_str() && id == Some(search_id) && search_id == session
}

/// The belief summed over layers into columns of a side that keeps the
/// picture within 64 KiB.
pub(crate) fn snapshot(
    search_id: u64,
    me: &Id,
    stamp_ns: u64,
    grid: &Grid,
    belief: &Belief,
) -> BeliefSnapshot {
    let mut step = 1usize;
    while grid.nx.div_ceil(step) * grid.ny.div_ceil(step) > MAX_SNAPSHOT_CELLS {
        step += 1;
    }
    let (nx, ny) = (grid.nx.div_ceil(step), grid.ny.div_ceil(step));
    let (q, total) = belief.weights();
    let norm = if total > 0.0 { 1.0 / total } else { 0.0 };
    let mut cols = vec![0.0f64; nx * ny];
    for (i, w) in q.iter().enumerate() {
        if *w > 0.0 {
            let (_, x, y) = grid.coords(i);
            cols[(y / step) * nx + x / step] += w * norm;
        }
    }
    let max = cols.iter().copied().fold(0.0, f64::max);
    let mass = cols
        .iter()
        .map(|c| {
            if max > 0.0 {
                (c / max * 255.0).round() as u8
            } else {
                0
            }
        })
        .collect();
    BeliefSnapshot {
        search_id,
        agent: me.clone(),
        stamp_ns,
        nx: nx as u32,
        ny: ny as u32,
        cell_m: grid.res_m * step as f64,
        max: max.clamp(0.0, 1.0),
        residual: belief.residual().clamp(0.0, 1.0),
        mass,
    }
}

impl Inbox {
    /// What has come since the last call.
    pub(crate) fn drain(&self) -> Vec<Heard> {
        self.rx.try_iter().collect()
    }

    /// Messages dropped so far.
    pub(crate) fn dropped(&self) -> u64 {
        self.dropped
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .values()
            .sum()
    }

    /// Messages dropped so far, by `<key pattern>: <reason>`.
    pub(crate) fn dropped_by(&self) -> BTreeMap<String, u64> {
        self.dropped
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .iter()
            .map(|((k, why), n)| (format!("{k}: {why}"), *n))
            .collect()
    }
}
