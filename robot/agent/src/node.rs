//! The agent node: its state shared with the zenoh callbacks and the
//! search thread, its start (the agent placed, capabilities, queryables,
//! subscribers and liveliness tokens declared), and its capabilities as
//! `caps` answers them.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use homeseek_keyexprs::agents::{AgentCaps, AgentKind, LearnedLimits, SearchCancel, SearchRequest};
use homeseek_keyexprs::keys::{
    edge_role, AgentAliveKey, AgentCapsKey, AgentSearchKey, EdgeFeedbackKey, ImageAllOfNode,
    NodeAliveKey, RooAllOfNode, SearchCancelAll,
};
use homeseek_keyexprs::{Clock, EdgeFeedback};
use homeseek_ptz::PtzHead;
use homeseek_search::agent::{AgentSpec, PtzAgent, RobotAgent, SearchAgent};
use homeseek_search::grid::Grid;
use homeseek_search::look::Scene;
use homeseek_vision::backend::Backend;
use homeseek_zenoh::{reply, Received};
use tracing::{info, warn};
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::query::Queryable;
use zenoh::Session;

use crate::control::RunControl;
use crate::evidence::Stored;
use crate::offer::Estimate;
use crate::{AgentConfig, AgentNodeError, Pose};

/// What the node's callbacks and its search thread share.
pub(crate) struct Shared {
    pub(crate) cfg: AgentConfig,
    pub(crate) kind: AgentKind,
    pub(crate) grid: Grid,
    /// The shared map's occluders and light, to recompute teammates' looks.
    pub(crate) scene: Scene,
    pub(crate) agent: Mutex<Box<dyn SearchAgent + Send>>,
    pub(crate) backend: Arc<dyn Backend>,
    pub(crate) busy: AtomicBool,
    pub(crate) stop: AtomicBool,
    /// The running search's stop switch.
    pub(crate) running: Mutex<Option<Arc<RunControl>>>,
    /// Searches cancelled lately (a cancel may come between two agents of
    /// a search): a later request for one is refused.
    pub(crate) cancelled: Mutex<VecDeque<u64>>,
    pub(crate) evidence: Mutex<VecDeque<Stored>>,
    pub(crate) session: Session,
    pub(crate) clock: Arc<dyn Clock>,
    pub(crate) seeds: AtomicU64,
    /// A pan-tilt-zoom head the searches command (real, or a simulated device).
    pub(crate) head: Mutex<Option<Box<dyn PtzHead + Send>>>,
    /// What `caps` answers but `busy`: the agent's visibility map never changes.
    pub(crate) caps: AgentCaps,
    /// The last dry run's request and estimate, until a request takes it.
    pub(crate) offer: Mutex<Option<(SearchRequest, Estimate)>>,
    /// What `caps` says of its learned limits (updated after each search).
    pub(crate) learned: Mutex<Option<LearnedLimits>>,
}

/// A model further than this from where its robot really is is moved
/// there, metres (two navigation cells).
const MOVED_M: f64 = 0.1;

impl Shared {
    /// The agent, its model first moved to where its backend says it
    /// really is (a real robot pushed aside, docked, or stopped on its way
    /// since its model last moved); why not, if it cannot search from there.
    pub(crate) fn agent_here(
        &self,
    ) -> Result<std::sync::MutexGuard<'_, Box<dyn SearchAgent + Send>>, String> {
        let mut agent = self.agent.lock().unwrap_or_else(|p| p.into_inner());
        if let (Some(real), Some(model)) = (self.backend.position_m(), agent.base_m()) {
            if (real.0 - model.0).hypot(real.1 - model.1) > MOVED_M {
                let mut cfg = self.cfg.clone();
                cfg.pose = Pose::At(real.0, real.1);
                *agent = make_agent(&cfg, &self.grid)
                    .map_err(|e| format!("it is at ({:.2}, {:.2}) m: {e}", real.0, real.1))?;
                info!(
                    agent = %self.cfg.agent,
                    "it is at ({:.2}, {:.2}) m, not where it last went ({:.2}, {:.2}) m: planning from there",
                    real.0, real.1, model.0, model.1
                );
            }
        }
        Ok(agent)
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
    let (speed_m_s, hfov_deg) = match &cfg.spec {
        AgentSpec::Ptz(s) => (0.0, s.hfov_wide_deg),
        AgentSpec::Robot(s) => (s.speed_m_s, s.hfov_deg),
    };
    let sensors = backend.sensors(kind);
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
        learned: None,
    };
    let shared = Arc::new(Shared {
        caps,
        offer: Mutex::new(None),
        learned: Mutex::new(cfg.state_dir.as_ref().and_then(|dir| {
            let loaded = crate::learned::load(dir, cfg.agent.as_str(), &cfg.map.name, &grid);
            crate::learned::shown(loaded.as_ref().map_err(String::as_str))
        })),
        kind,
        scene: Scene::new(&grid, &cfg.map, &vec![true; cfg.map.lights.len()]),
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
            learned: self
                .learned
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .clone(),
            ..self.caps.clone()
        }
    }

    pub(crate) fn running(&self) -> Option<Arc<RunControl>> {
        self.running
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }
}
