//! The node: a sensing thread owning the frame source and the pipeline, and
//! the zenoh side around it.
//!
//! - publishes each `ObjectEvent` (placed and taken) on `edge/<node>/event`
//!   after its crop and scene are safely in the ring, and keeps it on disk
//!   until the store acknowledges it (`store/ack/<node>`), sending it again
//!   when the store's liveliness token returns and every few seconds;
//! - serves `edge/<node>/roo/<local_id>` and `edge/<node>/image/<local_id>`
//!   as JPEG from the ring (a query wakes the high-power part, which the
//!   energy meter charges, with the radio bytes);
//! - applies feedback from `edge/<node>/feedback` to its clusters, keeps
//!   the refined model in its state directory, and acknowledges each
//!   forward (`edge/<node>/feedback/ack`);
//! - declares its liveliness token `nodes/edge/<node>` while its camera
//!   delivers, and withdraws it when the camera fails; `edge/<node>/status`
//!   (put on change and served) says which, with the energy spent.

use std::collections::{HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use homeseek_dualcam::calib::Calibration;
use homeseek_dualcam::cluster::SampleId;
use homeseek_dualcam::energy::PowerProfile;
use homeseek_dualcam::model::{Model, ModelError};
use homeseek_dualcam::node_source::NodeSource;
use homeseek_dualcam::pipeline::{Feedback, HighCamera, Pipeline, PipelineParams, Report};
use homeseek_dualcam::source::Frame;
use homeseek_dualcam::DualcamError;
use homeseek_keyexprs::edge::{EdgeStatus, StateEnergy};
use homeseek_keyexprs::keys::{
    edge_role, gateway_role, EdgeEventKey, EdgeFeedbackAckKey, EdgeFeedbackKey, EdgeStatusKey,
    ImageAllOfNode, ImageKey, NodeAliveKey, NodesOfRole, RooAllOfNode, RooKey, StoreAckKey,
};
use homeseek_keyexprs::{
    Clock, EdgeFeedback, EdgeFeedbackAck, ErrorReply, EventKind, Id, ObjectEvent, Roo, Source,
    StoreAck, Tag, TagScore, Verdict,
};
use homeseek_zenoh::{publish_wait, reply, reply_error, Received};
use tracing::{info, warn};
use zenoh::liveliness::LivelinessToken;
use zenoh::query::Query;
use zenoh::sample::SampleKind;
use zenoh::Session;
use zenoh::Wait;

use crate::ring::{EntryMeta, Ring, RingError};
use crate::unacked::Unacked;

/// An unacknowledged event is sent again after this long.
const RESEND_AFTER: Duration = Duration::from_secs(3);
/// Most events sent again per round.
const RESEND_MAX: usize = 1024;
/// When the source ends, how long the node waits for the store to
/// acknowledge what it sent (while a store is alive); the rest stays on
/// disk and is sent at the next start.
const ACK_WAIT: Duration = Duration::from_secs(30);
/// Forward ids remembered to apply each forward once.
const FORWARDS_REMEMBERED: usize = 4096;

/// Why a node could not start or stopped.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// zenoh failed.
    #[error(transparent)]
    Zenoh(#[from] homeseek_zenoh::Error),
    /// The ring or state directory failed.
    #[error(transparent)]
    Ring(#[from] RingError),
    /// The sensing failed.
    #[error(transparent)]
    Dualcam(#[from] DualcamError),
    /// The state directory's model was unreadable.
    #[error("{path}: {detail}")]
    State {
        /// The file.
        path: String,
        /// Why.
        detail: String,
    },
    /// A file source failed for good.
    #[error("source: {0}")]
    Source(String),
}

/// A node's settings.
#[derive(Debug, Clone)]
pub struct NodeConfig {
    /// The home.
    pub home: Id,
    /// The node.
    pub node: Id,
    /// Sensing settings.
    pub params: PipelineParams,
    /// Calibration (identity when none).
    pub calib: Calibration,
    /// The recogniser's model, if any (`--model`).
    pub model: Option<Model>,
    /// Where the model file came from, to tell whether the refined one in
    /// the state directory is newer.
    pub model_path: Option<PathBuf>,
    /// Where the ring and the refined model live.
    pub state_dir: PathBuf,
    /// Ring size, bytes.
    pub ring_bytes: u64,
    /// Per-state power of the parts.
    pub profile: PowerProfile,
    /// Longest wait between reopening attempts of a failed camera, s.
    pub retry_max_s: f64,
    /// When the file or scenario ends, keep serving (crops, status,
    /// feedback) until stopped instead of ending.
    pub linger: bool,
}

enum Cmd {
    Feedback(EdgeFeedback),
    QueryWake { bytes: usize },
}

struct Shared {
    ring: Mutex<Ring>,
    status: Mutex<EdgeStatus>,
    cmds: Mutex<mpsc::Sender<Cmd>>,
    stop: AtomicBool,
    ended: AtomicBool,
    unacked: Mutex<Unacked>,
    /// Live store (gateway) tokens.
    /// The gateway tokens alive now (a set: the history reply and the live
    /// declaration may both deliver one token).
    gateways: Mutex<std::collections::BTreeSet<String>>,
    /// A store's token (re)appeared: send everything unacknowledged.
    gateway_back: AtomicBool,
    /// The node is being dropped: the resend thread ends.
    closing: AtomicBool,
}

impl Shared {
    /// Whether any gateway's token is alive.
    fn gateway_alive(&self) -> bool {
        !self
            .gateways
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .is_empty()
    }

    fn unacked(&self) -> std::sync::MutexGuard<'_, Unacked> {
        self.unacked.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn send(&self, c: Cmd) {
        let tx = self.cmds.lock().unwrap_or_else(|p| p.into_inner());
        let _ = tx.send(c);
    }
}

/// A running node.
pub struct DualcamNode {
    shared: Arc<Shared>,
    thread: Option<std::thread::JoinHandle<Result<(), NodeError>>>,
    _queryables: Vec<zenoh::query::Queryable<()>>,
    _feedback: zenoh::pubsub::Subscriber<()>,
    _acks: zenoh::pubsub::Subscriber<()>,
    _gateways: zenoh::pubsub::Subscriber<()>,
}

impl Drop for DualcamNode {
    fn drop(&mut self) {
        self.shared.closing.store(true, Ordering::SeqCst);
    }
}

/// Stops a node from elsewhere (a signal handler).
#[derive(Clone)]
pub struct StopHandle(Arc<Shared>);

impl StopHandle {
    /// Asks the node to stop.
    pub fn stop(&self) {
        self.0.stop.store(true, Ordering::SeqCst);
    }
}

impl DualcamNode {
    /// A handle that stops the node.
    pub fn stop_handle(&self) -> StopHandle {
        StopHandle(self.shared.clone())
    }

    /// Asks the node to stop.
    pub fn stop(&self) {
        self.shared.stop.store(true, Ordering::SeqCst);
    }

    /// How many published events the store has not acknowledged yet.
    pub fn unacknowledged(&self) -> usize {
        self.shared.unacked().len()
    }

    /// Whether its file or scenario has played out.
    pub fn source_ended(&self) -> bool {
        self.shared.ended.load(Ordering::SeqCst)
    }

    /// The node's status now.
    pub fn status(&self) -> EdgeStatus {
        self.shared
            .status
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// Waits for the node's sensing to end (its file or scenario played
    /// out, or [`DualcamNode::stop`]). Its crops and status stay served
    /// until it is dropped.
    pub async fn wait(&mut self) -> Result<(), NodeError> {
        let Some(t) = self.thread.take() else {
            return Ok(());
        };
        tokio::task::spawn_blocking(move || t.join())
            .await
            .map_err(|e| NodeError::Source(e.to_string()))?
            .map_err(|_| NodeError::Source("the sensing thread panicked".into()))?
    }
}

fn model_file(state_dir: &Path) -> PathBuf {
    state_dir.join("model.cbor")
}

fn err(code: &str, reason: impl Into<String>) -> ErrorReply {
    ErrorReply {
        error: code.into(),
        param: None,
        reason: reason.into(),
    }
}

/// Starts a node on `session` reading `source`.
pub async fn start(
    session: &Session,
    mut cfg: NodeConfig,
    source: Box<dyn NodeSource>,
    clock: Arc<dyn Clock>,
) -> Result<DualcamNode, NodeError> {
    let ring = Ring::open(&cfg.state_dir.join("ring"), cfg.ring_bytes)?;
    if ring.damaged > 0 {
        warn!(node = %cfg.node, "removed {} half-written entries from the ring", ring.damaged);
    }
    let unacked = Unacked::open(&cfg.state_dir.join("unacked"))?;
    if unacked.damaged > 0 {
        warn!(node = %cfg.node, "removed {} unreadable unacknowledged events", unacked.damaged);
    }
    if !unacked.is_empty() {
        info!(node = %cfg.node, "{} events the store has not acknowledged are sent again", unacked.len());
    }
    // The refined model in the state directory wins over an older --model.
    let refined = model_file(&cfg.state_dir);
    if refined.is_file() {
        let newer = match (
            &cfg.model_path,
            std::fs::metadata(&refined).and_then(|m| m.modified()),
        ) {
            (Some(p), Ok(t)) => std::fs::metadata(p)
                .and_then(|m| m.modified())
                .map(|m| t >= m)
                .unwrap_or(true),
            (None, _) => cfg.model.is_some(),
            _ => true,
        };
        if newer {
            let bytes = std::fs::read(&refined).map_err(|e| NodeError::State {
                path: refined.display().to_string(),
                detail: e.to_string(),
            })?;
            match Model::from_bytes(&bytes) {
                Ok(m) => {
                    info!(node = %cfg.node, "using the refined model {}", refined.display());
                    cfg.model = Some(m);
                }
                Err(e) => {
                    warn!(node = %cfg.node, "ignoring the refined model {}: {e}", refined.display())
                }
            }
        }
    }
    // Unacknowledged events may outlive their ring entries: never reuse their ids.
    let first_id = ring
        .last_id()
        .into_iter()
        .chain(unacked.last_id())
        .max()
        .map_or(1, |i| i + 1);
    let mut pipeline = Pipeline::new(
        cfg.params,
        cfg.calib.clone(),
        cfg.model.clone(),
        cfg.profile,
        first_id,
    )?;
    for m in ring.metas() {
        if let Some(s) = m.sample {
            pipeline.remember_sample(m.local_id, SampleId(s));
        }
    }
    let (tx, rx) = mpsc::channel();
    let status = EdgeStatus {
        node: cfg.node.clone(),
        stamp_ns: clock.now_ns(),
        available: false,
        source: source.describe(),
        reason: Some("starting".into()),
        frames: 0,
        skipped: 0,
        reopens: 0,
        placed: 0,
        taken: 0,
        pending: 0,
        wakes: 0,
        stored: ring.len() as u64,
        clusters: cfg.model.as_ref().map_or(0, |m| m.clusters().len() as u64),
        th_tag: pipeline.th_tag(),
        energy_mj: 0.0,
        average_mw: 0.0,
        remaining: None,
        by_state: Vec::new(),
    };
    let shared = Arc::new(Shared {
        ring: Mutex::new(ring),
        status: Mutex::new(status),
        cmds: Mutex::new(tx),
        stop: AtomicBool::new(false),
        ended: AtomicBool::new(false),
        unacked: Mutex::new(unacked),
        gateways: Mutex::new(std::collections::BTreeSet::new()),
        gateway_back: AtomicBool::new(false),
        closing: AtomicBool::new(false),
    });
    let (home, node) = (cfg.home.clone(), cfg.node.clone());
    let mut queryables = Vec::new();
    for pattern in [
        RooAllOfNode::new(home.clone(), node.clone()).to_string(),
        ImageAllOfNode::new(home.clone(), node.clone()).to_string(),
    ] {
        let s = shared.clone();
        let name = node.clone();
        queryables.push(
            session
                .declare_queryable(pattern)
                .callback(move |q| on_picture(&s, &name, &q))
                .await
                .map_err(homeseek_zenoh::zerr)?,
        );
    }
    let s = shared.clone();
    let status_key = EdgeStatusKey::new(home.clone(), node.clone()).to_string();
    queryables.push(
        session
            .declare_queryable(status_key.clone())
            .callback(move |q| {
                let st = s.status.lock().unwrap_or_else(|p| p.into_inner()).clone();
                if let Err(e) = reply(&q, q.key_expr().as_str(), &st) {
                    warn!("status reply: {e}");
                }
            })
            .await
            .map_err(homeseek_zenoh::zerr)?,
    );
    let s = shared.clone();
    let fb_node = node.clone();
    let feedback = homeseek_zenoh::subscribe::<EdgeFeedback, _>(
        session,
        &EdgeFeedbackKey::new(home.clone(), node.clone()).to_string(),
        clock.clone(),
        move |r| match r {
            Received::Msg { msg, .. } => s.send(Cmd::Feedback(msg)),
            Received::Bad { key, error } => {
                warn!(node = %fb_node, "bad feedback on {key}: {error}")
            }
        },
    )
    .await?;
    let s = shared.clone();
    let ack_node = node.clone();
    let acks = homeseek_zenoh::subscribe::<StoreAck, _>(
        session,
        &StoreAckKey::new(home.clone(), node.clone()).to_string(),
        clock.clone(),
        move |r| match r {
            Received::Msg { msg, .. } if msg.node == ack_node => {
                s.unacked().acknowledge(&msg.local_ids);
            }
            Received::Msg { key, msg, .. } => {
                warn!(node = %ack_node, "ignoring a StoreAck on {key} naming node {}", msg.node)
            }
            Received::Bad { key, error } => {
                warn!(node = %ack_node, "bad StoreAck on {key}: {error}")
            }
        },
    )
    .await?;
    let s = shared.clone();
    let gateways = session
        .liveliness()
        .declare_subscriber(NodesOfRole::new(home.clone(), gateway_role()).to_string())
        .history(true)
        .callback(move |sample| {
            let key = sample.key_expr().as_str().to_owned();
            let mut alive = s.gateways.lock().unwrap_or_else(|p| p.into_inner());
            match sample.kind() {
                SampleKind::Put => {
                    alive.insert(key);
                    s.gateway_back.store(true, Ordering::SeqCst);
                }
                SampleKind::Delete => {
                    alive.remove(&key);
                }
            }
        })
        .await
        .map_err(homeseek_zenoh::zerr)?;
    {
        let s = shared.clone();
        let session = session.clone();
        let key = EdgeEventKey::new(home.clone(), node.clone()).to_string();
        std::thread::Builder::new()
            .name("dualcam-resend".into())
            .spawn(move || resend_loop(&s, &session, &key))
            .map_err(|e| NodeError::Source(e.to_string()))?;
    }
    let sensing = Sensing {
        session: session.clone(),
        cfg,
        shared: shared.clone(),
        pipeline,
        source,
        clock,
        rx,
        token: None,
        reopens: 0,
        status_key,
        placed: 0,
        taken: 0,
        applied_forwards: HashMap::new(),
        forward_order: VecDeque::new(),
    };
    let thread = std::thread::Builder::new()
        .name("dualcam-sensing".into())
        .spawn(move || sensing.run())
        .map_err(|e| NodeError::Source(e.to_string()))?;
    Ok(DualcamNode {
        shared,
        thread: Some(thread),
        _queryables: queryables,
        _feedback: feedback,
        _acks: acks,
        _gateways: gateways,
    })
}

/// Sends again what the store has not acknowledged: everything when a
/// store's token (re)appears, else what has waited [`RESEND_AFTER`], while
/// a store is alive.
fn resend_loop(s: &Shared, session: &Session, key: &str) {
    while !s.closing.load(Ordering::SeqCst) {
        std::thread::sleep(Duration::from_millis(200));
        let all = s.gateway_back.swap(false, Ordering::SeqCst);
        if !all && !s.gateway_alive() {
            continue;
        }
        let due = s.unacked().due(all, RESEND_AFTER, RESEND_MAX);
        if due.is_empty() {
            continue;
        }
        info!(
            key,
            events = due.len(),
            "sending again what the store has not acknowledged"
        );
        for e in &due {
            if let Err(err) = publish_wait(session, key, e) {
                warn!(key, "sending event {} again: {err}", e.local_id);
                break;
            }
        }
    }
}

fn on_picture(s: &Shared, node: &Id, q: &Query) {
    let key = q.key_expr().as_str().to_owned();
    let (local_id, crop) = if let Ok(k) = RooKey::parse(&key) {
        (k.local_id, true)
    } else if let Ok(k) = ImageKey::parse(&key) {
        (k.local_id, false)
    } else {
        let _ = reply_error(
            q,
            &err(
                "bad_key",
                format!("`{key}`: ask for edge/{node}/roo/<local_id> or image/<local_id>"),
            ),
        );
        return;
    };
    let bytes = {
        let ring = s.ring.lock().unwrap_or_else(|p| p.into_inner());
        if crop {
            ring.crop(local_id)
        } else {
            ring.scene(local_id)
        }
    };
    match bytes {
        Some(b) => {
            s.send(Cmd::QueryWake { bytes: b.len() });
            let _ = q
                .reply(q.key_expr().clone(), b)
                .encoding(zenoh::bytes::Encoding::IMAGE_JPEG)
                .wait();
        }
        None => {
            let ring = s.ring.lock().unwrap_or_else(|p| p.into_inner());
            let kept = match (ring.first_id(), ring.last_id()) {
                (Some(a), Some(b)) => format!("it keeps events {a} to {b}"),
                _ => "it keeps none".into(),
            };
            let _ = reply_error(
                q,
                &err(
                    "unknown_event",
                    format!("{node} has no picture of event {local_id}: {kept}"),
                ),
            );
        }
    }
}

struct Sensing {
    session: Session,
    cfg: NodeConfig,
    shared: Arc<Shared>,
    pipeline: Pipeline,
    source: Box<dyn NodeSource>,
    clock: Arc<dyn Clock>,
    rx: mpsc::Receiver<Cmd>,
    token: Option<LivelinessToken>,
    reopens: u64,
    status_key: String,
    placed: u64,
    taken: u64,
    /// Forwards already applied (a forward is sent until acknowledged, so
    /// it may come twice).
    /// Forwards applied, by id, with what they said: a store restarted on
    /// a new or salvaged database numbers its forwards anew, so an id seen
    /// before with other content is new feedback.
    applied_forwards: HashMap<u64, EdgeFeedback>,
    forward_order: VecDeque<u64>,
}

struct Cam<'a>(&'a mut dyn NodeSource);

impl HighCamera for Cam<'_> {
    fn capture(&mut self) -> homeseek_dualcam::Result<Frame> {
        self.0
            .capture_high()
            .map_err(|e| DualcamError::BadFrame(format!("high-power camera: {e}")))
    }
}

impl Sensing {
    fn run(mut self) -> Result<(), NodeError> {
        let first_backoff_s = self.cfg.retry_max_s.clamp(0.05, 1.0);
        let mut backoff_s = first_backoff_s;
        let mut frames_since_status = 0u32;
        loop {
            if self.shared.stop.load(Ordering::SeqCst) {
                self.publish_status(None);
                return Ok(());
            }
            self.drain_commands();
            match self.source.next_low() {
                Ok(Some(f)) => {
                    backoff_s = first_backoff_s;
                    if self.token.is_none() {
                        let key = NodeAliveKey::new(
                            self.cfg.home.clone(),
                            edge_role(),
                            self.cfg.node.clone(),
                        )
                        .to_string();
                        match self.session.liveliness().declare_token(key).wait() {
                            Ok(t) => self.token = Some(t),
                            Err(e) => warn!("liveliness: {e}"),
                        }
                        info!(node = %self.cfg.node, "camera delivering: {}", self.source.describe());
                        self.publish_status(None);
                    }
                    if let Err(e) = self.pipeline.feed_low(&f.bgr, f.stamp_ns) {
                        self.pipeline.skip_low();
                        warn!(node = %self.cfg.node, "frame skipped: {e}");
                        continue;
                    }
                    let reports = {
                        let mut cam = Cam(self.source.as_mut());
                        self.pipeline.poll(f.stamp_ns, &mut cam)
                    };
                    match reports {
                        Ok(r) => {
                            let any = !r.is_empty();
                            self.handle(r);
                            frames_since_status += 1;
                            if any || frames_since_status >= 30 {
                                frames_since_status = 0;
                                self.publish_status(None);
                            }
                        }
                        Err(e) => warn!(node = %self.cfg.node, "high-power part: {e}"),
                    }
                }
                Ok(None) => {
                    // The file or scenario ended: what is pending is handled
                    // before the node goes (nothing seen is lost).
                    let now = self.clock.now_ns();
                    let reports = {
                        let mut cam = Cam(self.source.as_mut());
                        self.pipeline.wake_for_query(now, &mut cam)
                    };
                    if let Ok(r) = reports {
                        self.handle(r);
                    }
                    self.drain_commands();
                    self.wait_for_acks();
                    self.token = None;
                    self.shared.ended.store(true, Ordering::SeqCst);
                    self.publish_status(Some("the source ended".into()));
                    info!(node = %self.cfg.node, "source ended");
                    while self.cfg.linger && !self.shared.stop.load(Ordering::SeqCst) {
                        self.drain_commands();
                        std::thread::sleep(Duration::from_millis(20));
                    }
                    return Ok(());
                }
                Err(e) if self.source.is_live() => {
                    self.token = None;
                    warn!(node = %self.cfg.node, "camera unavailable: {e}; retrying in {backoff_s:.1} s");
                    self.publish_status(Some(e.to_string()));
                    let until = std::time::Instant::now() + Duration::from_secs_f64(backoff_s);
                    while std::time::Instant::now() < until
                        && !self.shared.stop.load(Ordering::SeqCst)
                    {
                        self.drain_commands();
                        std::thread::sleep(Duration::from_millis(100));
                    }
                    backoff_s = (backoff_s * 2.0).min(self.cfg.retry_max_s.max(0.05));
                    self.reopens += 1;
                    if let Err(e) = self.source.reopen() {
                        self.publish_status(Some(e.to_string()));
                    }
                }
                Err(e) => {
                    self.publish_status(Some(e.to_string()));
                    return Err(NodeError::Source(e.to_string()));
                }
            }
        }
    }

    fn drain_commands(&mut self) {
        while let Ok(c) = self.rx.try_recv() {
            match c {
                Cmd::Feedback(fb) => self.apply(fb),
                Cmd::QueryWake { bytes } => {
                    let now = self.clock.now_ns();
                    let reports = {
                        let mut cam = Cam(self.source.as_mut());
                        self.pipeline.wake_for_query(now, &mut cam)
                    };
                    self.pipeline.charge_radio_tx(bytes);
                    if let Ok(r) = reports {
                        self.handle(r);
                    }
                }
            }
        }
    }

    /// Waits (bounded, while a store is alive) until the store has
    /// acknowledged every event sent; what is left stays on disk.
    fn wait_for_acks(&mut self) {
        let until = std::time::Instant::now() + ACK_WAIT;
        loop {
            let left = self.shared.unacked().len();
            if left == 0 {
                return;
            }
            let alive = self.shared.gateway_alive();
            if !alive
                || std::time::Instant::now() >= until
                || self.shared.stop.load(Ordering::SeqCst)
            {
                warn!(node = %self.cfg.node, "{left} events the store has not acknowledged stay on disk; they are sent again at the next start");
                return;
            }
            self.drain_commands();
            std::thread::sleep(Duration::from_millis(50));
        }
    }

    fn acknowledge_forward(&self, forward_id: u64) {
        let key = EdgeFeedbackAckKey::new(self.cfg.home.clone(), self.cfg.node.clone()).to_string();
        let ack = EdgeFeedbackAck {
            node: self.cfg.node.clone(),
            forward_id,
            stamp_ns: self.clock.now_ns(),
        };
        if let Err(e) = publish_wait(&self.session, &key, &ack) {
            warn!(node = %self.cfg.node, "acknowledging feedback {forward_id}: {e} (the store sends it again)");
        }
    }

    fn apply(&mut self, fb: EdgeFeedback) {
        if let Some(f) = fb.forward_id {
            if self.applied_forwards.get(&f) == Some(&fb) {
                return self.acknowledge_forward(f);
            }
        }
        self.apply_once(&fb);
        if let Some(f) = fb.forward_id {
            info!(node = %self.cfg.node, forward_id = f, event_id = fb.event_id, "feedback applied");
            if self.applied_forwards.insert(f, fb.clone()).is_none() {
                self.forward_order.push_back(f);
            }
            while self.forward_order.len() > FORWARDS_REMEMBERED {
                if let Some(old) = self.forward_order.pop_front() {
                    self.applied_forwards.remove(&old);
                }
            }
            self.acknowledge_forward(f);
        }
    }

    fn apply_once(&mut self, fb: &EdgeFeedback) {
        let mut items = Vec::new();
        for &l in &fb.local_ids {
            match fb.verdict {
                Verdict::Valid => items.push(Feedback::Is {
                    local_id: l,
                    tag: fb.tag.as_str().into(),
                }),
                Verdict::Invalid => items.push(Feedback::IsNot {
                    local_id: l,
                    tag: fb.tag.as_str().into(),
                }),
                Verdict::Label => {
                    if let Some(lab) = &fb.label {
                        items.push(Feedback::Is {
                            local_id: l,
                            tag: lab.as_str().into(),
                        });
                    }
                }
                Verdict::Same | Verdict::Different => {
                    for o in fb
                        .other_sightings
                        .iter()
                        .filter(|o| o.node == self.cfg.node)
                    {
                        items.push(if fb.verdict == Verdict::Same {
                            Feedback::Same(l, o.local_id)
                        } else {
                            Feedback::Different(l, o.local_id)
                        });
                    }
                }
            }
        }
        let mut changed = false;
        for it in items {
            match self.pipeline.apply_feedback(&it) {
                Ok(Some(r)) => {
                    info!(node = %self.cfg.node, "clusters refined (Algorithm 2): {} moved, {} forgotten", r.moved_samples, r.forgotten.len());
                    changed = true;
                }
                Ok(None) => changed = true,
                Err(e) => warn!(node = %self.cfg.node, "feedback on event {}: {e}", fb.event_id),
            }
        }
        if changed {
            if let Some(m) = self.pipeline.model() {
                if let Err(e) = save_model(&self.cfg.state_dir, m) {
                    warn!(node = %self.cfg.node, "keeping the refined model: {e}");
                }
            }
            self.publish_status(None);
        }
    }

    fn handle(&mut self, reports: Vec<Report>) {
        for r in reports {
            if let (Some(crop), Some(scene)) = (&r.crop_jpeg, &r.scene_jpeg) {
                let meta = EntryMeta {
                    local_id: r.local_id,
                    stamp_ns: r.stamp_ns,
                    sample: self.pipeline.sample_of(r.local_id).map(|s| s.0),
                    tags: r.tags.iter().map(|t| t.0.clone()).collect(),
                };
                let mut ring = self.shared.ring.lock().unwrap_or_else(|p| p.into_inner());
                if let Err(e) = ring.insert(meta, crop, scene) {
                    warn!(node = %self.cfg.node, "ring: {e}");
                }
            }
            let Some(event) = self.event(&r) else {
                continue;
            };
            // On disk before it is sent: kept until the store acknowledges it.
            match self.shared.unacked().keep(&event) {
                Ok(0) => {}
                Ok(n) => {
                    warn!(node = %self.cfg.node, "{n} of the oldest unacknowledged events forgotten (the store has been away long)")
                }
                Err(e) => {
                    warn!(node = %self.cfg.node, "keeping event {} until acknowledged: {e}", r.local_id)
                }
            }
            let key = EdgeEventKey::new(self.cfg.home.clone(), self.cfg.node.clone()).to_string();
            match publish_wait(&self.session, &key, &event) {
                Ok(()) => {
                    self.shared.unacked().sent(event.local_id);
                    self.pipeline
                        .charge_radio_tx(homeseek_keyexprs::Message::encode(&event).len());
                    if r.placed {
                        self.placed += 1;
                    } else {
                        self.taken += 1;
                    }
                    info!(
                        node = %self.cfg.node,
                        local_id = r.local_id,
                        "{} {} at {:?}",
                        if r.placed { "placed" } else { "taken" },
                        r.tags.iter().map(|t| format!("{} {:.2}", t.0, t.1)).collect::<Vec<_>>().join(", "),
                        r.roo
                    );
                }
                Err(e) => warn!(node = %self.cfg.node, "publishing event {}: {e}", r.local_id),
            }
        }
    }

    fn event(&self, r: &Report) -> Option<ObjectEvent> {
        let (event, refused) = report_event(&self.cfg.node, r);
        for t in refused {
            warn!(node = %self.cfg.node, "tag `{t}` is not a valid tag; left out");
        }
        event
    }

    fn publish_status(&mut self, reason: Option<String>) {
        let energy = self.pipeline.energy();
        let src = self.source.stats();
        let det = self.pipeline.detector().stats();
        let st = {
            let mut st = self.shared.status.lock().unwrap_or_else(|p| p.into_inner());
            st.stamp_ns = self.clock.now_ns();
            st.available = self.token.is_some();
            st.reason = if st.available {
                None
            } else {
                reason.or(st.reason.take())
            };
            st.frames = det.frames;
            st.skipped = det.skipped + src.corrupt + src.resized;
            st.reopens = self.reopens;
            st.placed = self.placed;
            st.taken = self.taken;
            st.pending = self.pipeline.pending() as u64;
            st.wakes = self.pipeline.wakes();
            st.stored = self.shared.ring.lock().map(|r| r.len() as u64).unwrap_or(0);
            st.clusters = self
                .pipeline
                .model()
                .map_or(0, |m| m.clusters().len() as u64);
            st.th_tag = self.pipeline.th_tag();
            st.energy_mj = energy.total_mj.max(0.0);
            st.average_mw = energy.average_mw.max(0.0);
            st.remaining = energy.remaining_fraction.map(|f| f.clamp(0.0, 1.0));
            st.by_state = energy
                .by_state
                .iter()
                .map(|(s, mj)| StateEnergy {
                    state: (*s).to_string(),
                    mj: mj.max(0.0),
                })
                .collect();
            st.clone()
        };
        if let Err(e) = publish_wait(&self.session, &self.status_key, &st) {
            warn!("status: {e}");
        }
    }
}

/// A node's report as the `ObjectEvent` it publishes, and the tags left out
/// as invalid; `None` when no valid tag is left.
pub fn report_event(node: &Id, r: &Report) -> (Option<ObjectEvent>, Vec<String>) {
    let mut tags = Vec::new();
    let mut refused = Vec::new();
    for (t, s) in &r.tags {
        match Tag::new(t) {
            Ok(tag) if s.is_finite() && *s >= 0.0 => tags.push(TagScore { tag, score: *s }),
            _ => refused.push(t.clone()),
        }
    }
    if tags.is_empty() {
        return (None, refused);
    }
    let px = |v: f64| v.max(0.0).round() as u32;
    let event = ObjectEvent {
        node: node.clone(),
        local_id: r.local_id,
        kind: if r.placed {
            EventKind::Placed
        } else {
            EventKind::Taken
        },
        stamp_ns: r.stamp_ns,
        tags,
        roo: Roo {
            x: px(r.roo.x),
            y: px(r.roo.y),
            w: px(r.roo.w).max(1),
            h: px(r.roo.h).max(1),
        },
        position_m: r.position_m,
        source: Source::Tracking,
        placed_local_id: r.placed_local_id,
    };
    (Some(event), refused)
}

/// Why the refined model could not be kept in the state directory.
#[derive(Debug, thiserror::Error)]
enum SaveModelError {
    /// The model could not be encoded.
    #[error(transparent)]
    Encode(#[from] ModelError),
    /// The state directory could not be made.
    #[error(transparent)]
    Dir(std::io::Error),
    /// A file could not be written or put in place.
    #[error("{}: {source}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

fn save_model(state_dir: &Path, m: &Model) -> Result<(), SaveModelError> {
    let bytes = m.to_bytes()?;
    std::fs::create_dir_all(state_dir).map_err(SaveModelError::Dir)?;
    let path = model_file(state_dir);
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).map_err(|source| SaveModelError::File {
        path: tmp.clone(),
        source,
    })?;
    std::fs::rename(&tmp, &path).map_err(|source| SaveModelError::File { path, source })
}
