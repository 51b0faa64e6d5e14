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
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use homeseek_dualcam::cluster::SampleId;
use homeseek_dualcam::model::Model;
use homeseek_dualcam::node_source::NodeSource;
use homeseek_dualcam::pipeline::Pipeline;
use homeseek_keyexprs::cloud::CloudModelReady;
use homeseek_keyexprs::edge::EdgeStatus;
use homeseek_keyexprs::keys::{
    gateway_role, CloudModelKey, CloudModelReadyKey, CloudWorkersAll, EdgeEventKey,
    EdgeFeedbackKey, EdgeStatusKey, ImageAllOfNode, ImageKey, NodesOfRole, RooAllOfNode, RooKey,
    StoreAckKey,
};
use homeseek_keyexprs::{Clock, EdgeFeedback, ErrorReply, Id, StoreAck};
use homeseek_zenoh::{publish_wait, reply, reply_error, Received};
use tracing::{info, warn};
use zenoh::query::Query;
use zenoh::sample::SampleKind;
use zenoh::Session;
use zenoh::Wait;

use crate::config::{NodeConfig, NodeError};
use crate::ring::Ring;
use crate::sensing::{model_file, Sensing};
use crate::shared::{Cmd, Shared};
use crate::unacked::Unacked;

/// An unacknowledged event is sent again after this long.
const RESEND_AFTER: Duration = Duration::from_secs(3);
/// Most events sent again per round.
const RESEND_MAX: usize = 1024;

/// A running node.
pub struct DualcamNode {
    home: Id,
    node: Id,
    shared: Arc<Shared>,
    thread: Option<std::thread::JoinHandle<Result<(), NodeError>>>,
    _queryables: Vec<zenoh::query::Queryable<()>>,
    _feedback: zenoh::pubsub::Subscriber<()>,
    _acks: zenoh::pubsub::Subscriber<()>,
    _gateways: zenoh::pubsub::Subscriber<()>,
    _cloud: (zenoh::pubsub::Subscriber<()>, zenoh::pubsub::Subscriber<()>),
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

    /// Before a clean shutdown, while its crops are still served: asks the
    /// gateway to keep copies of the crops of this node's sightings it
    /// answers with, so that they outlive the node; returns their
    /// `local_id`s. Waits at most `timeout`.
    pub async fn hand_over_crops(
        &self,
        session: &Session,
        timeout: Duration,
    ) -> Result<Vec<u64>, homeseek_zenoh::QueryError> {
        let key = homeseek_keyexprs::keys::StoreCropsKey::new(self.home.clone(), self.node.clone());
        let kept: homeseek_keyexprs::CropsKept =
            homeseek_zenoh::query_one(session, &key.to_string(), None, timeout).await?;
        Ok(kept.local_ids)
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
    say_start(&cfg, source.as_ref());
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
    // Events before the cloud's model came added their samples to an older one.
    let since = crate::cloud_model::model_since(&cfg.state_dir);
    for m in ring.metas().filter(|m| m.local_id >= since) {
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
        sent_ns: None,
        disk_free_bytes: None,
        model_version: cfg.model.as_ref().and_then(Model::cloud_version),
        model_refused: None,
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
        model_after: std::sync::atomic::AtomicU64::new(
            cfg.model
                .as_ref()
                .and_then(Model::cloud_version)
                .unwrap_or(0),
        ),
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
    let (status_clock, ring_dir) = (clock.clone(), cfg.state_dir.join("ring"));
    let status_key = EdgeStatusKey::new(home.clone(), node.clone()).to_string();
    queryables.push(
        session
            .declare_queryable(status_key.clone())
            .callback(move |q| {
                let mut st = s.status.lock().unwrap_or_else(|p| p.into_inner()).clone();
                st.sent_ns = Some(status_clock.now_ns());
                st.disk_free_bytes = homeseek_zenoh::disk_free_bytes(&ring_dir);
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
    // The cloud's models: asked for now, when announced, when a worker
    // appears, and every few minutes.
    let (fetch_tx, fetch_rx) = mpsc::channel::<()>();
    let _ = fetch_tx.send(());
    let s = shared.clone();
    let (ready_node, ready_tx) = (node.clone(), fetch_tx.clone());
    let model_ready = homeseek_zenoh::subscribe::<CloudModelReady, _>(
        session,
        &CloudModelReadyKey::new(home.clone(), node.clone()).to_string(),
        clock.clone(),
        move |r| match r {
            Received::Msg { msg, .. } if msg.node == ready_node => {
                if msg.version > s.model_after.load(Ordering::SeqCst) {
                    let _ = ready_tx.send(());
                }
            }
            Received::Msg { key, msg, .. } => {
                warn!(node = %ready_node, "ignoring a CloudModelReady on {key} naming node {}", msg.node)
            }
            Received::Bad { key, error } => {
                warn!(node = %ready_node, "bad CloudModelReady on {key}: {error}")
            }
        },
    )
    .await?;
    let workers_tx = std::sync::Mutex::new(fetch_tx);
    let cloud_workers = session
        .liveliness()
        .declare_subscriber(CloudWorkersAll::new(home.clone()).to_string())
        .callback(move |sample| {
            if sample.kind() == SampleKind::Put {
                let _ = workers_tx
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .send(());
            }
        })
        .await
        .map_err(homeseek_zenoh::zerr)?;
    {
        let s = shared.clone();
        let session = session.clone();
        let key = CloudModelKey::new(home.clone(), node.clone()).to_string();
        std::thread::Builder::new()
            .name("dualcam-models".into())
            .spawn(move || crate::cloud_model::fetch_loop(&s, &session, &key, &fetch_rx))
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
        home,
        node,
        shared,
        thread: Some(thread),
        _queryables: queryables,
        _feedback: feedback,
        _acks: acks,
        _gateways: gateways,
        _cloud: (model_ready, cloud_workers),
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

/// What the node starts with, at info level, and what to do when it has no
/// model (every object would be `unknown`).
fn say_start(cfg: &NodeConfig, source: &dyn NodeSource) {
    let c = &cfg.calib;
    let calibration = match c.fit {
        Some(f) => format!(
            "low {}x{} -> high {}x{} px from {} SIFT inliers ({:.2} px), {} planes",
            c.low_px[0],
            c.low_px[1],
            c.high_px[0],
            c.high_px[1],
            f.inliers,
            f.rms_px,
            c.planes.len()
        ),
        None => format!(
            "none fitted (scaled between the two cameras), {} planes",
            c.planes.len()
        ),
    };
    let model = match (&cfg.model, &cfg.model_path) {
        (Some(m), p) => format!(
            "{} clusters over {} samples{}",
            m.clusters().len(),
            m.samples().len(),
            p.as_ref()
                .map(|p| format!(" from {}", p.display()))
                .unwrap_or_default()
        ),
        (None, _) => "none".into(),
    };
    info!(node = %cfg.node, "starting: source {}; calibration {calibration}; model {model}", source.describe());
    if cfg.model.is_none() {
        warn!(
            node = %cfg.node,
            "no recogniser model: every object is reported as `unknown`. Give --model household (the starter model for the demo's five household objects), or train this home's own: save crops with `homeseek find TAG --out-dir DIR/TAG`, then `homeseek edge train --samples DIR --out model.cbor` and give --model model.cbor"
        );
    }
}
