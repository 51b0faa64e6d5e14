//! The sensing thread: it owns the frame source and the pipeline, keeps
//! each event on disk until the store acknowledges it and publishes it,
//! applies feedback and keeps the refined model in the state directory, and
//! publishes the node's status.

use std::collections::{HashMap, VecDeque};
use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::mpsc;
use std::sync::Arc;
use std::time::Duration;

use homeseek_dualcam::model::{Model, ModelError};
use homeseek_dualcam::node_source::NodeSource;
use homeseek_dualcam::pipeline::{Feedback, HighCamera, Pipeline, Report};
use homeseek_dualcam::source::Frame;
use homeseek_dualcam::DualcamError;
use homeseek_keyexprs::cloud::CloudModel;
use homeseek_keyexprs::edge::StateEnergy;
use homeseek_keyexprs::keys::{edge_role, EdgeEventKey, EdgeFeedbackAckKey, NodeAliveKey};
use homeseek_keyexprs::{
    Clock, EdgeFeedback, EdgeFeedbackAck, EventKind, Id, ObjectEvent, Roo, Source, Tag, TagScore,
    Verdict,
};
use homeseek_zenoh::publish_wait;
use tracing::{info, warn};
use zenoh::liveliness::LivelinessToken;
use zenoh::Session;
use zenoh::Wait;

use crate::config::{NodeConfig, NodeError};
use crate::ring::EntryMeta;
use crate::shared::{Cmd, Shared};

/// When the source ends, how long the node waits for the store to
/// acknowledge what it sent (while a store is alive); the rest stays on
/// disk and is sent at the next start.
const ACK_WAIT: Duration = Duration::from_secs(30);
/// Forward ids remembered to apply each forward once.
const FORWARDS_REMEMBERED: usize = 4096;

/// Where the refined model is kept in the state directory.
pub(crate) fn model_file(state_dir: &Path) -> PathBuf {
    state_dir.join("model.cbor")
}

pub(crate) struct Sensing {
    pub(crate) session: Session,
    pub(crate) cfg: NodeConfig,
    pub(crate) shared: Arc<Shared>,
    pub(crate) pipeline: Pipeline,
    pub(crate) source: Box<dyn NodeSource>,
    pub(crate) clock: Arc<dyn Clock>,
    pub(crate) rx: mpsc::Receiver<Cmd>,
    pub(crate) token: Option<LivelinessToken>,
    pub(crate) reopens: u64,
    pub(crate) status_key: String,
    pub(crate) placed: u64,
    pub(crate) taken: u64,
    /// Forwards applied (a forward is sent until acknowledged, so it may
    /// come twice), by id, with what they said: a store restarted on
    /// a new or salvaged database numbers its forwards anew, so an id seen
    /// before with other content is new feedback.
    pub(crate) applied_forwards: HashMap<u64, EdgeFeedback>,
    pub(crate) forward_order: VecDeque<u64>,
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
    pub(crate) fn run(mut self) -> Result<(), NodeError> {
        let first_backoff_s = self.cfg.retry_max_s.clamp(0.05, 1.0);
        let mut backoff_s = first_backoff_s;
        let mut frames_since_status = 0u32;
        loop {
            if self.shared.stop.load(Ordering::SeqCst) {
                self.publish_status(None);
                info!(node = %self.cfg.node, "stopped: {} placed and {} taken reported", self.placed, self.taken);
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
                    info!(node = %self.cfg.node, "source ended: {} placed and {} taken reported", self.placed, self.taken);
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
                Cmd::Model(m) => self.take_model(m),
                Cmd::ModelRefused(why) => {
                    self.shared
                        .status
                        .lock()
                        .unwrap_or_else(|p| p.into_inner())
                        .model_refused = Some(why);
                    self.publish_status(None);
                }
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
                if let Err(e) = save_model(&self.cfg.state_dir, m, None) {
                    warn!(node = %self.cfg.node, "keeping the refined model: {e}");
                }
            }
            self.publish_status(None);
        }
    }

    /// Puts a model the cloud trained in place of the node's own, once
    /// checked whole and kept in the state directory; a refused one leaves
    /// the node's model as it was, and the status says why.
    fn take_model(&mut self, m: CloudModel) {
        let after = self
            .shared
            .model_after
            .fetch_max(m.version, Ordering::SeqCst);
        if m.version <= after {
            return;
        }
        let taken = crate::cloud_model::accept(&self.cfg.node, &m).and_then(|model| {
            save_model(
                &self.cfg.state_dir,
                &model,
                Some(self.pipeline.next_local_id()),
            )
            .map_err(|e| format!("cannot keep it: {e}"))?;
            Ok(model)
        });
        let refused = match taken {
            Ok(model) => {
                info!(node = %self.cfg.node, version = m.version, samples = m.samples, clusters = model.clusters().len(), colour = ?model.colour(), "recognising with the cloud's model");
                self.pipeline.replace_model(model);
                None
            }
            Err(why) => {
                warn!(node = %self.cfg.node, "the cloud's model version {} refused, keeping the one in use: {why}", m.version);
                Some(format!("version {}: {why}", m.version))
            }
        };
        self.shared
            .status
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .model_refused = refused;
        self.publish_status(None);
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
            st.model_version = self.pipeline.model().and_then(Model::cloud_version);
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

/// Keeps `m` in the state directory (written whole, then put in place);
/// with `since`, a model from the cloud that events from that local id on
/// add their samples to (kept first: a crash between the two leaves the
/// older model with fewer events it can refine, never the wrong ones).
fn save_model(state_dir: &Path, m: &Model, since: Option<u64>) -> Result<(), SaveModelError> {
    let bytes = m.to_bytes()?;
    std::fs::create_dir_all(state_dir).map_err(SaveModelError::Dir)?;
    if let Some(first) = since {
        let path = crate::cloud_model::since_file(state_dir);
        let tmp = path.with_extension("since-tmp");
        std::fs::write(&tmp, first.to_string()).map_err(|source| SaveModelError::File {
            path: tmp.clone(),
            source,
        })?;
        std::fs::rename(&tmp, &path).map_err(|source| SaveModelError::File { path, source })?;
    }
    let path = model_file(state_dir);
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, bytes).map_err(|source| SaveModelError::File {
        path: tmp.clone(),
        source,
    })?;
    std::fs::rename(&tmp, &path).map_err(|source| SaveModelError::File { path, source })
}
