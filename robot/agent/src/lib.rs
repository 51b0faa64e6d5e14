//! Search agents as zenoh nodes: a thin adapter that wires one agent of
//! `homeseek-search` (a PTZ camera or a mobile robot), an observer from a
//! [`Backend`] (`homeseek-vision`'s seam: the simulated home, or real
//! cameras) and the key space.
//!
//! An agent node declares its liveliness token `agents/<agent>` (and
//! `nodes/edge/<agent>`, since it reports sightings like an edge node),
//! answers `agents/<agent>/caps` with its [`AgentCaps`], and takes
//! [`SearchRequest`]s on `agents/<agent>/search`: a dry run is answered with
//! its estimate, a real one starts PLAN, MOVE, OBSERVE, LOCALIZE on a thread
//! of its own, publishing [`SearchProgress`] on `agents/<agent>/progress`
//! after every step and at the end. A found object becomes an
//! [`ObjectEvent`] with `source: search` on `edge/<agent>/event`, its
//! evidence (the frame with the bounding box, and the crop) served on
//! `edge/<agent>/image/<id>` and `edge/<agent>/roo/<id>`.
//!
//! A search is stopped — within a step's computation, since every wait
//! between steps wakes for it — when a [`SearchCancel`] for its id arrives
//! on `search/<search_id>/cancel`, when its owner's liveliness token goes,
//! when the request's `wait_s` runs out, or, for a search without an owner
//! token, when the agent loses every gateway. It then publishes a final
//! progress in state `cancelled` saying who stopped it.

#![warn(missing_docs)]

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

use homeseek_keyexprs::agents::{
    AgentCaps, AgentKind, Read, SearchAccepted, SearchCancel, SearchProgress, SearchRequest,
    SearchState, StrategyName, TagReads,
};
use homeseek_keyexprs::keys::{
    edge_role, gateway_role, AgentAliveKey, AgentCapsKey, AgentRfidKey, AgentSearchKey,
    EdgeEventKey, EdgeFeedbackKey, ImageAllOfNode, ImageKey, NodeAliveKey, NodesOfRole,
    RooAllOfNode, RooKey, SearchCancelAll, SearchCancelKey,
};
use homeseek_keyexprs::{
    Clock, DecodeCtx, EdgeFeedback, ErrorReply, EventKind, Id, Message, ObjectEvent, Roo, Sighting,
    Source, TagScore,
};
use homeseek_ptz::PtzHead;
use homeseek_search::agent::{AgentSpec, PtzAgent, RobotAgent, SearchAgent};
use homeseek_search::belief::Belief;
use homeseek_search::grid::{Grid, HistoryKernelParams};
use homeseek_search::map::{HomeMap, MapError};
use homeseek_search::planner::{Planner, Strategy};
use homeseek_search::session::{AgentModel, Search, SearchEnd};
use homeseek_vision::backend::{Backend, RfidSink};
use homeseek_vision::observe::{Evidence, RfidRead};
use homeseek_vision::{jpeg_crop, jpeg_with_box, Image};
use homeseek_zenoh::{hlc_now_ns, publish_wait, reply, reply_error, Received};
use thiserror::Error;
use tracing::{info, warn};
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::query::{Query, Queryable};
use zenoh::sample::SampleKind;
use zenoh::{Session, Wait};

/// Evidence images kept for `image` and `roo` queries (the oldest go first).
pub const EVIDENCE_RING: usize = 32;
/// JPEG quality of evidence.
const JPEG_QUALITY: u8 = 85;
/// How long a search waits to see its owner's token before it takes the
/// owner for gone (zenoh's default lease, 10 s, plus margin).
const OWNER_GRACE: Duration = Duration::from_secs(12);
/// How many cancelled search ids an agent remembers.
const CANCELS_REMEMBERED: usize = 256;

/// The stop switch of one running search: whoever notices first that the
/// search must end (a cancel, the owner gone, the wait run out, the node
/// shutting down) says why, and every wait of the search thread wakes.
struct RunControl {
    search_id: u64,
    tag: homeseek_keyexprs::Tag,
    why: Mutex<Option<String>>,
    wake: Condvar,
}

impl RunControl {
    fn new(req: &SearchRequest) -> Self {
        Self {
            search_id: req.search_id,
            tag: req.tag.clone(),
            why: Mutex::new(None),
            wake: Condvar::new(),
        }
    }

    /// Stops the search for `why`; the first reason given stays.
    fn cancel(&self, why: impl Into<String>) {
        let mut g = self.why.lock().unwrap_or_else(|p| p.into_inner());
        if g.is_none() {
            *g = Some(why.into());
        }
        self.wake.notify_all();
    }

    /// Why the search must stop, once it must.
    fn stopped(&self) -> Option<String> {
        self.why.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// Waits `d`, or less when the search is stopped meanwhile; says whether it was.
    fn sleep(&self, d: Duration) -> bool {
        let g = self.why.lock().unwrap_or_else(|p| p.into_inner());
        let (g, _) = self
            .wake
            .wait_timeout_while(g, d, |why| why.is_none())
            .unwrap_or_else(|p| p.into_inner());
        g.is_some()
    }
}

/// Why an agent node could not start.
#[derive(Debug, Error)]
pub enum AgentNodeError {
    /// The map or the agent file does not fit.
    #[error(transparent)]
    Map(#[from] MapError),
    /// The agent could not be placed.
    #[error("agent {agent}: {reason}")]
    Setup {
        /// The agent.
        agent: String,
        /// Why.
        reason: String,
    },
    /// zenoh refused a declaration.
    #[error(transparent)]
    Zenoh(#[from] homeseek_zenoh::Error),
}

/// Where the agent is (defined in `homeseek-search`, beside the agent files).
pub use homeseek_search::agent::Pose;

/// How to run one agent node.
#[derive(Debug, Clone)]
pub struct AgentConfig {
    /// The home.
    pub home: Id,
    /// The agent's id.
    pub agent: Id,
    /// Its parameters (`deploy/agents/*.toml`).
    pub spec: AgentSpec,
    /// The map it searches.
    pub map: HomeMap,
    /// Probability grid cell size, metres.
    pub res_m: f64,
    /// Where it starts.
    pub pose: Pose,
    /// Simulated seconds per wall-clock second (0: as fast as it computes).
    pub speedup: f64,
    /// The search ends as exhausted once the residual falls to this.
    pub stop_below: f64,
    /// How past sightings shape the prior.
    pub history: HistoryKernelParams,
}

struct Stored {
    local_id: u64,
    image_jpeg: Vec<u8>,
    crop_jpeg: Vec<u8>,
}

struct Shared {
    cfg: AgentConfig,
    kind: AgentKind,
    grid: Grid,
    agent: Mutex<Box<dyn SearchAgent + Send>>,
    backend: Arc<dyn Backend>,
    busy: AtomicBool,
    stop: AtomicBool,
    /// The running search's stop switch.
    running: Mutex<Option<Arc<RunControl>>>,
    /// Searches cancelled lately (a cancel may come between two agents of
    /// a search): a later request for one is refused.
    cancelled: Mutex<VecDeque<u64>>,
    evidence: Mutex<VecDeque<Stored>>,
    session: Session,
    clock: Arc<dyn Clock>,
    seeds: AtomicU64,
    /// A pan-tilt-zoom head the searches command (real, or a simulated device).
    head: Mutex<Option<Box<dyn PtzHead + Send>>>,
    /// What `caps` answers but `busy`: the agent's visibility map never changes.
    caps: AgentCaps,
    /// The last dry run's request and estimate, until a request takes it.
    offer: Mutex<Option<(SearchRequest, Estimate)>>,
}

/// An agent's estimate for a request: the prior it would search, the mass
/// of it that it sees, and its expected finds per second.
struct Estimate {
    prior: Vec<f64>,
    visible_mass: f64,
    utility: f64,
}

/// Whether two requests have the same estimate (the same search, class,
/// history and planner).
fn same_estimate(a: &SearchRequest, b: &SearchRequest) -> bool {
    a.search_id == b.search_id
        && a.class == b.class
        && a.history == b.history
        && a.strategy == b.strategy
}

fn strategy(name: StrategyName) -> Strategy {
    match name {
        StrategyName::S1 => Strategy::S1,
        StrategyName::S2 => Strategy::S2_PAPER,
    }
}

/// A running agent node; dropping it stops its search and undeclares it.
pub struct AgentNode {
    shared: Arc<Shared>,
    _alive: LivelinessToken,
    _edge_alive: LivelinessToken,
    _queryables: Vec<Queryable<()>>,
    _feedback: Subscriber<()>,
    _cancels: Subscriber<()>,
}

impl Drop for AgentNode {
    fn drop(&mut self) {
        self.shared.stop.store(true, Ordering::SeqCst);
        if let Some(run) = self.shared.running() {
            run.cancel("the agent shut down");
        }
    }
}

impl AgentNode {
    /// Whether a search is running.
    pub fn busy(&self) -> bool {
        self.shared.busy.load(Ordering::SeqCst)
    }
}

fn make_agent(
    cfg: &AgentConfig,
    grid: &Grid,
) -> Result<Box<dyn SearchAgent + Send>, AgentNodeError> {
    let lights = vec![true; cfg.map.lights.len()];
    let setup = |reason: String| AgentNodeError::Setup {
        agent: cfg.agent.to_string(),
        reason,
    };
    Ok(match (&cfg.spec, cfg.pose) {
        (AgentSpec::Ptz(s), Pose::Mount(m)) => {
            let mount = cfg.map.camera_mounts.get(m).ok_or_else(|| {
                setup(format!(
                    "map {} has {} camera mounts; there is no mount {m}",
                    cfg.map.name,
                    cfg.map.camera_mounts.len()
                ))
            })?;
            Box::new(PtzAgent::new(s.clone(), mount, &cfg.map, grid, &lights))
        }
        (AgentSpec::Robot(s), Pose::At(x, y)) => Box::new(
            RobotAgent::new(s.clone(), &cfg.map, grid, &lights, x, y)
                .map_err(|e| setup(e.to_string()))?,
        ),
        (AgentSpec::Ptz(_), Pose::At(..)) => {
            return Err(setup(
                "a PTZ camera stands on a camera mount, not at a point".into(),
            ))
        }
        (AgentSpec::Robot(_), Pose::Mount(_)) => {
            return Err(setup(
                "a robot starts at a point, not on a camera mount".into(),
            ))
        }
    })
}

fn err(code: &str, param: Option<&str>, reason: impl Into<String>) -> ErrorReply {
    ErrorReply {
        error: code.into(),
        param: param.map(Into::into),
        reason: reason.into(),
    }
}

/// Starts an agent node on `session`. A PTZ agent given a `head` commands
/// it to every look's pan, tilt and zoom (over VISCA, say).
pub async fn start(
    session: &Session,
    cfg: AgentConfig,
    backend: Arc<dyn Backend>,
    clock: Arc<dyn Clock>,
    head: Option<Box<dyn PtzHead + Send>>,
) -> Result<AgentNode, AgentNodeError> {
    let grid = Grid::new(&cfg.map, cfg.res_m)?;
    let agent = make_agent(&cfg, &grid)?;
    let kind = match cfg.spec {
        AgentSpec::Ptz(_) => AgentKind::Ptz,
        AgentSpec::Robot(_) => AgentKind::Robot,
    };
    let (home, id) = (cfg.home.clone(), cfg.agent.clone());
    let (speed_m_s, hfov_deg, sensors) = match &cfg.spec {
        AgentSpec::Ptz(s) => (0.0, s.hfov_wide_deg, vec!["camera".to_string()]),
        AgentSpec::Robot(s) => (
            s.speed_m_s,
            s.hfov_deg,
            vec!["camera".into(), "depth".into(), "rfid".into()],
        ),
    };
    let caps = AgentCaps {
        agent: id.clone(),
        kind,
        sensors,
        map: cfg.map.name.clone(),
        res_m: grid.res_m,
        nx: grid.nx as u64,
        ny: grid.ny as u64,
        layers: grid.layers as u64,
        visible: AgentCaps::pack(agent.visibility()),
        speed_m_s,
        hfov_deg,
        busy: false,
        running: None,
    };
    let shared = Arc::new(Shared {
        caps,
        offer: Mutex::new(None),
        kind,
        grid,
        agent: Mutex::new(agent),
        backend,
        busy: AtomicBool::new(false),
        stop: AtomicBool::new(false),
        running: Mutex::new(None),
        cancelled: Mutex::new(VecDeque::new()),
        evidence: Mutex::new(VecDeque::new()),
        session: session.clone(),
        clock: clock.clone(),
        seeds: AtomicU64::new(1),
        head: Mutex::new(head),
        cfg,
    });
    let mut queryables = Vec::new();
    let s = shared.clone();
    queryables.push(
        session
            .declare_queryable(AgentCapsKey::new(home.clone(), id.clone()).to_string())
            .callback(move |q| {
                let caps = s.caps();
                if let Err(e) = reply(&q, q.key_expr().as_str(), &caps) {
                    warn!("caps reply: {e}");
                }
            })
            .await
            .map_err(homeseek_zenoh::zerr)?,
    );
    let s = shared.clone();
    queryables.push(
        session
            .declare_queryable(AgentSearchKey::new(home.clone(), id.clone()).to_string())
            .callback(move |q| Shared::on_search(&s, q))
            .await
            .map_err(homeseek_zenoh::zerr)?,
    );
    for pattern in [
        ImageAllOfNode::new(home.clone(), id.clone()).to_string(),
        RooAllOfNode::new(home.clone(), id.clone()).to_string(),
    ] {
        let s = shared.clone();
        queryables.push(
            session
                .declare_queryable(pattern)
                .callback(move |q| s.on_evidence(&q))
                .await
                .map_err(homeseek_zenoh::zerr)?,
        );
    }
    let fb_agent = id.clone();
    let feedback = homeseek_zenoh::subscribe::<EdgeFeedback, _>(
        session,
        &EdgeFeedbackKey::new(home.clone(), id.clone()).to_string(),
        clock,
        move |r| match r {
            Received::Msg { msg, .. } => info!(
                agent = %fb_agent,
                "feedback on its sightings {:?}: {:?}",
                msg.local_ids,
                msg.verdict
            ),
            Received::Bad { key, error } => warn!("bad feedback on {key}: {error}"),
        },
    )
    .await?;
    let s = shared.clone();
    let cancels = homeseek_zenoh::subscribe::<SearchCancel, _>(
        session,
        &SearchCancelAll::new(home.clone()).to_string(),
        shared.clock.clone(),
        move |r| match r {
            Received::Msg { key, msg, .. } => s.on_cancel(&key, &msg),
            Received::Bad { key, error } => warn!("bad cancel on {key}: {error}"),
        },
    )
    .await?;
    let edge_alive = homeseek_zenoh::declare_alive(
        session,
        &NodeAliveKey::new(home.clone(), edge_role(), id.clone()).to_string(),
    )
    .await?;
    let alive =
        homeseek_zenoh::declare_alive(session, &AgentAliveKey::new(home, id).to_string()).await?;
    info!(agent = %shared.cfg.agent, kind = kind.as_str(), "agent up");
    Ok(AgentNode {
        shared,
        _alive: alive,
        _edge_alive: edge_alive,
        _queryables: queryables,
        _feedback: feedback,
        _cancels: cancels,
    })
}

impl Shared {
    /// Its capabilities now: the fixed part built at start, and whether it
    /// is searching (never waiting on the agent a search holds).
    fn caps(&self) -> AgentCaps {
        AgentCaps {
            busy: self.busy.load(Ordering::SeqCst),
            running: self.running().map(|r| (r.search_id, r.tag.clone())),
            ..self.caps.clone()
        }
    }

    fn running(&self) -> Option<Arc<RunControl>> {
        self.running
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// A SearchCancel: stops the running search if it is the one named.
    fn on_cancel(&self, key: &str, msg: &SearchCancel) {
        match SearchCancelKey::parse(key) {
            Ok(k) if k.search_id == msg.search_id => {}
            _ => {
                warn!("cancel on {key} names search {}: ignored", msg.search_id);
                return;
            }
        }
        {
            let mut gone = self.cancelled.lock().unwrap_or_else(|p| p.into_inner());
            if !gone.contains(&msg.search_id) {
                gone.push_back(msg.search_id);
                while gone.len() > CANCELS_REMEMBERED {
                    gone.pop_front();
                }
            }
        }
        match self.running() {
            Some(run) if run.search_id == msg.search_id => {
                info!(agent = %self.cfg.agent, "search {} cancelled by {}: {}", msg.search_id, msg.by, msg.reason);
                run.cancel(format!("cancelled by {}: {}", msg.by, msg.reason));
            }
            _ => {}
        }
    }

    fn observe_and_speed(&self) -> (f64, f64) {
        match &self.cfg.spec {
            AgentSpec::Ptz(s) => (s.observe_time_s, 0.0),
            AgentSpec::Robot(s) => (s.observe_time_s, s.speed_m_s),
        }
    }

    /// The prior, the visible mass, and the first step's expected
    /// detection per second: the agent's offer.
    fn estimate(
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

    fn on_search(this: &Arc<Self>, q: Query) {
        let bytes = q
            .payload()
            .map(|p| p.to_bytes().into_owned())
            .unwrap_or_default();
        let req = match SearchRequest::decode(&bytes, &DecodeCtx::at(this.clock.now_ns())) {
            Ok(d) => d.msg,
            Err(e) => {
                let _ = reply_error(&q, &err("bad_payload", None, format!("SearchRequest: {e}")));
                return;
            }
        };
        if let Some(owner) = &req.owner {
            let home_prefix = format!("homeseek/{}/", this.cfg.home);
            if !owner.starts_with(&home_prefix) {
                let _ = reply_error(
                    &q,
                    &err(
                        "bad_payload",
                        Some("owner"),
                        format!("`{owner}` is not a token of home {}", this.cfg.home),
                    ),
                );
                return;
            }
        }
        if !req.dry_run
            && this
                .cancelled
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .contains(&req.search_id)
        {
            let _ = reply_error(
                &q,
                &err(
                    "cancelled",
                    None,
                    format!("search {} was cancelled", req.search_id),
                ),
            );
            return;
        }
        if this.busy.load(Ordering::SeqCst) {
            let _ = reply_error(
                &q,
                &err(
                    "busy",
                    None,
                    format!("{} is already searching", this.cfg.agent),
                ),
            );
            return;
        }
        // The manager's dry run and then its real request for the same
        // search share one estimate: the real one takes what the dry run left.
        let cached = this
            .offer
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .take()
            .filter(|(asked, _)| same_estimate(asked, &req));
        let estimate = match cached {
            Some((_, e)) => e,
            None => {
                let agent = this.agent.lock().unwrap_or_else(|p| p.into_inner());
                match this.estimate(agent.as_ref(), &req) {
                    Ok(e) => e,
                    Err(e) => {
                        let _ = reply_error(&q, &e);
                        return;
                    }
                }
            }
        };
        let (visible_mass, utility) = (estimate.visible_mass, estimate.utility);
        let offer = SearchAccepted {
            search_id: req.search_id,
            agent: this.cfg.agent.clone(),
            started: !req.dry_run && visible_mass > 0.0,
            visible_mass: visible_mass.clamp(0.0, 1.0),
            expected_time_s: if utility > 0.0 {
                visible_mass / utility
            } else {
                0.0
            },
            utility_per_s: utility,
        };
        if !req.dry_run && this.busy.swap(true, Ordering::SeqCst) {
            let _ = reply_error(&q, &err("busy", None, "another search started first"));
            return;
        }
        let run = (!req.dry_run && offer.started).then(|| Arc::new(RunControl::new(&req)));
        if !req.dry_run && run.is_none() {
            // It sees nothing of the prior: the offer says so, and it stays free.
            this.busy.store(false, Ordering::SeqCst);
        }
        if let Some(run) = &run {
            *this.running.lock().unwrap_or_else(|p| p.into_inner()) = Some(run.clone());
        }
        if let Err(e) = reply(&q, q.key_expr().as_str(), &offer) {
            warn!("search reply: {e}");
        }
        drop(q);
        if req.dry_run {
            *this.offer.lock().unwrap_or_else(|p| p.into_inner()) = Some((req, estimate));
            return;
        }
        let Some(run) = run else {
            return;
        };
        let s = this.clone();
        let spawned = std::thread::Builder::new()
            .name(format!("search-{}", this.cfg.agent))
            .spawn(move || {
                s.run_search(&req, &estimate.prior, visible_mass, &run);
                *s.running.lock().unwrap_or_else(|p| p.into_inner()) = None;
                s.busy.store(false, Ordering::SeqCst);
            });
        if let Err(e) = spawned {
            *this.running.lock().unwrap_or_else(|p| p.into_inner()) = None;
            this.busy.store(false, Ordering::SeqCst);
            warn!("could not start the search thread: {e}");
        }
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
        search: Option<&Search<'_>>,
        looks: u64,
        visible_mass: f64,
    ) -> SearchProgress {
        SearchProgress {
            search_id: req.search_id,
            agent: self.cfg.agent.clone(),
            tag: req.tag.clone(),
            stamp_ns: hlc_now_ns(&self.session),
            state,
            elapsed_s: search.map_or(0.0, |s| s.elapsed_s()),
            residual: search
                .map_or(1.0, |s| s.residual() * visible_mass + (1.0 - visible_mass))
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

    fn run_search(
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
        let mut agent = self.agent.lock().unwrap_or_else(|p| p.into_inner());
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
                    let mut p = self.progress(req, SearchState::Failed, None, 0, 1.0);
                    p.detail = format!("no observer for class {}: {reason}", req.class);
                    self.publish(&p);
                    return;
                }
            };
        let strategy = strategy(req.strategy);
        let mut search = Search::new(
            &self.grid,
            prior,
            agent.as_ref(),
            strategy,
            req.limit_s,
            self.cfg.stop_below,
        );
        let mut looks = 0u64;
        info!(agent = %self.cfg.agent, tag = %req.tag, "search {} started", req.search_id);
        while !self.stop.load(Ordering::SeqCst) && !must_stop() {
            let Some(step) = search.step(agent.as_mut(), observer.as_mut()) else {
                break;
            };
            looks += 1;
            let moved = match self.command_head(agent.as_ref(), step.choice.cell) {
                Ok(m) => m,
                Err(reason) => {
                    let mut p =
                        self.progress(req, SearchState::Failed, Some(&search), looks, visible_mass);
                    p.detail = reason;
                    warn!(agent = %self.cfg.agent, "search {} failed: {}", req.search_id, p.detail);
                    self.publish(&p);
                    return;
                }
            };
            if self.cfg.speedup > 0.0 {
                let mut pause =
                    Duration::from_secs_f64((step.duration_s / self.cfg.speedup).min(60.0));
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
            if search.outcome().is_none() {
                let mut p = self.progress(
                    req,
                    SearchState::Running,
                    Some(&search),
                    looks,
                    visible_mass,
                );
                p.detail = format!("looked at {}{moved}", self.cfg.map.describe(step.point_m));
                self.publish(&p);
            }
        }
        let outcome = search.outcome();
        let cancelled = run.stopped().filter(|_| outcome.is_none());
        let mut p = self.progress(
            req,
            match outcome {
                Some(SearchEnd::Found) => SearchState::Found,
                Some(SearchEnd::Exhausted) => SearchState::Exhausted,
                Some(SearchEnd::TimedOut) => SearchState::TimedOut,
                Some(SearchEnd::NothingVisible) => SearchState::NothingVisible,
                None if cancelled.is_some() => SearchState::Cancelled,
                None => SearchState::Failed,
            },
            Some(&search),
            looks,
            visible_mass,
        );
        let result = search.finish();
        match result.outcome {
            SearchEnd::Found => {
                let position = result.found_at_m;
                p.position_m = position;
                p.detail = position.map_or_else(String::new, |x| self.cfg.map.describe(x));
                if let Some(ev) = observer.evidence() {
                    p.sighting = self.report(req, ev);
                }
            }
            SearchEnd::Exhausted => {
                p.detail = format!(
                    "looked everywhere it can see ({:.0} % of where it could be); {:.0} % of the probability is left",
                    visible_mass * 100.0,
                    p.residual * 100.0
                )
            }
            SearchEnd::NothingVisible => p.detail = "sees none of the places the object could be".into(),
            SearchEnd::TimedOut => p.detail = format!("gave up after {:.0} s", req.limit_s),
        }
        if let Some(why) = cancelled {
            p.detail = why;
        } else if self.stop.load(Ordering::SeqCst) && outcome.is_none() {
            p.detail = "the agent shut down".into();
        }
        info!(agent = %self.cfg.agent, tag = %req.tag, state = p.state.as_str(), "search {} ended: {}", req.search_id, p.detail);
        self.publish(&p);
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

    /// Reports a found object to the store and keeps its evidence.
    fn report(&self, req: &SearchRequest, ev: &Evidence) -> Option<Sighting> {
        let stamp_ns = hlc_now_ns(&self.session);
        let local_id = stamp_ns;
        let image = Image {
            width: ev.frame.width,
            height: ev.frame.height,
            rgb: &ev.frame.rgb,
        };
        let b = ev.detection.bbox;
        let (image_jpeg, crop_jpeg) = match (
            jpeg_with_box(image, Some(b), JPEG_QUALITY),
            jpeg_crop(image, b, JPEG_QUALITY),
        ) {
            (Ok(i), Ok(c)) => (i, c),
            (Err(e), _) | (_, Err(e)) => {
                warn!("evidence JPEG: {e}");
                return None;
            }
        };
        {
            let mut ring = self.evidence.lock().unwrap_or_else(|p| p.into_inner());
            ring.push_back(Stored {
                local_id,
                image_jpeg,
                crop_jpeg,
            });
            while ring.len() > EVIDENCE_RING {
                ring.pop_front();
            }
        }
        let event = ObjectEvent {
            node: self.cfg.agent.clone(),
            local_id,
            kind: EventKind::Placed,
            stamp_ns,
            tags: vec![TagScore {
                tag: req.tag.clone(),
                score: ev.detection.score,
            }],
            roo: Roo {
                x: b.x,
                y: b.y,
                w: b.w.max(1),
                h: b.h.max(1),
            },
            position_m: Some(ev.position_m),
            source: Source::Search,
            placed_local_id: None,
        };
        let key = EdgeEventKey::new(self.cfg.home.clone(), self.cfg.agent.clone()).to_string();
        match publish_wait(&self.session, &key, &event) {
            Ok(()) => Some(Sighting {
                node: self.cfg.agent.clone(),
                local_id,
            }),
            Err(e) => {
                warn!("reporting the sighting: {e}");
                None
            }
        }
    }

    fn on_evidence(&self, q: &Query) {
        let key = q.key_expr().as_str().to_owned();
        let (local_id, crop) = if let Ok(k) = ImageKey::parse(&key) {
            (k.local_id, false)
        } else if let Ok(k) = RooKey::parse(&key) {
            (k.local_id, true)
        } else {
            let _ = reply_error(
                q,
                &err(
                    "bad_key",
                    None,
                    format!("`{key}`: ask for edge/<agent>/image/<local_id> or roo/<local_id>"),
                ),
            );
            return;
        };
        let ring = self.evidence.lock().unwrap_or_else(|p| p.into_inner());
        match ring.iter().find(|s| s.local_id == local_id) {
            Some(s) => {
                let bytes = if crop { &s.crop_jpeg } else { &s.image_jpeg };
                let _ = q
                    .reply(q.key_expr().clone(), bytes.clone())
                    .encoding(zenoh::bytes::Encoding::IMAGE_JPEG)
                    .wait();
            }
            None => {
                let _ = reply_error(
                    q,
                    &err(
                        "unknown_event",
                        None,
                        format!(
                            "{} keeps no evidence {local_id} (it keeps the last {EVIDENCE_RING})",
                            self.cfg.agent
                        ),
                    ),
                );
            }
        }
    }
}
