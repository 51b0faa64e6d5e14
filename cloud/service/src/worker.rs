//! A recogniser worker: one thread that answers, in turn, the crops and
//! uploads of the homes it serves. A request waits in a bounded queue; when
//! the queue is full the worker answers `unavailable` at once, so that the
//! sender asks its next worker instead of timing out.
//!
//! Before each request it reads the rows of the home's history it has not
//! seen yet, so that workers sharing one data directory all match against
//! every sample any of them stored.

use std::path::PathBuf;
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::thread::JoinHandle;

use homeseek_cloud_recognise::retrain::RetrainParams;
use homeseek_cloud_recognise::{Gallery, GalleryParams};
use homeseek_keyexprs::cloud::{CloudAnswer, CloudCrop, CloudModel, CloudSamples, CloudSamplesAck};
use homeseek_keyexprs::keys::{
    CloudModelKey, CloudModelsAll, CloudRecogniseKey, CloudRetrainKey, CloudSamplesAll,
    CloudSamplesKey, CloudWorkerKey,
};
use homeseek_keyexprs::{DecodeCtx, ErrorReply, Id, Message, Tag};
use homeseek_zenoh::{hlc_now_ns, reply, reply_error, zerr};
use opencv::core::Mat;
use tracing::{debug, info, warn};
use zenoh::liveliness::LivelinessToken;
use zenoh::query::{Query, Queryable};
use zenoh::{Session, Wait};

use crate::history::{DataLock, History, Stored};
use crate::CloudError;

/// Requests waiting for the worker; beyond this it answers `unavailable`.
pub const QUEUE_DEPTH: usize = 64;
/// A request that waited longer than this is answered `unavailable`
/// unread: its sender (2 s a try by default) has asked the next worker.
pub const STALE_AFTER: std::time::Duration = std::time::Duration::from_secs(5);

/// How to run a worker.
#[derive(Debug, Clone)]
pub struct WorkerConfig {
    /// Its name: its key `cloud/recognise/<worker>` and its tokens.
    pub worker: Id,
    /// The homes it serves.
    pub homes: Vec<Id>,
    /// Where the homes' histories are (`<data>/<home>/`).
    pub data: PathBuf,
    /// The recogniser's settings.
    pub gallery: GalleryParams,
    /// How the nodes' models are trained.
    pub retrain: RetrainParams,
    /// How often the nodes' models are trained again when the history has
    /// grown since; `None`: only when asked (`cloud/retrain/<worker>`).
    pub retrain_every: Option<std::time::Duration>,
}

/// What a worker holds of one home.
struct HomeState {
    history: History,
    gallery: Gallery,
    seen_seq: i64,
}

impl HomeState {
    fn open(cfg: &WorkerConfig, home: &Id) -> Result<Self, CloudError> {
        let history = History::open(&cfg.data, home)?;
        let mut s = Self {
            history,
            gallery: Gallery::new(cfg.gallery)?,
            seen_seq: 0,
        };
        s.catch_up()?;
        Ok(s)
    }

    /// Adds the history's rows this worker has not seen to its gallery. A
    /// stored crop that no longer decodes is skipped (and said), never fatal.
    fn catch_up(&mut self) -> Result<(), CloudError> {
        for Stored {
            seq,
            node,
            tag,
            stamp_ns,
            jpeg,
        } in self.history.since(self.seen_seq)?
        {
            self.seen_seq = seq;
            match decode_jpeg(&jpeg) {
                Ok(m) => {
                    if let Err(e) = self.gallery.add(tag.as_str(), node.as_str(), stamp_ns, &m) {
                        warn!(seq, "a stored sample is not usable: {e}");
                    }
                }
                Err(e) => warn!(seq, "a stored sample does not decode: {e}"),
            }
        }
        Ok(())
    }
}

pub(crate) fn decode_jpeg(jpeg: &[u8]) -> Result<Mat, String> {
    homeseek_dualcam::image::decode(jpeg).map_err(|e| e.to_string())
}

enum Job {
    Recognise(usize, Query, std::time::Instant),
    Samples(usize, Query, std::time::Instant),
    Model(usize, Query, std::time::Instant),
}

impl Job {
    fn query(self) -> Query {
        match self {
            Job::Recognise(_, q, _) | Job::Samples(_, q, _) | Job::Model(_, q, _) => q,
        }
    }
}

/// A running worker; stops when dropped or with [`Worker::stop`].
pub struct Worker {
    _tokens: Vec<LivelinessToken>,
    _queryables: Vec<Queryable<()>>,
    thread: Option<JoinHandle<()>>,
    tx: Option<SyncSender<Job>>,
    trainer: Option<crate::trainer::Trainer>,
    _lock: DataLock,
}

impl std::fmt::Debug for Worker {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Worker").finish_non_exhaustive()
    }
}

pub(crate) fn err(error: &str, reason: impl Into<String>) -> ErrorReply {
    ErrorReply {
        error: error.to_owned(),
        param: None,
        reason: reason.into(),
    }
}

impl Worker {
    /// Loads every home's history, then declares the queryables and, last,
    /// the tokens: a live token means the worker can answer.
    /// A home given twice is served once.
    pub fn start(session: &Session, mut cfg: WorkerConfig) -> Result<Self, CloudError> {
        let mut seen = std::collections::HashSet::new();
        cfg.homes.retain(|h| seen.insert(h.clone()));
        if cfg.homes.is_empty() {
            return Err(CloudError::Setup("a worker needs at least one home".into()));
        }
        let lock = DataLock::worker(&cfg.data)?;
        let (tx, rx) = mpsc::sync_channel::<Job>(QUEUE_DEPTH);
        let (ready_tx, ready_rx) = mpsc::channel::<Result<(), CloudError>>();
        let thread_cfg = cfg.clone();
        let thread_session = session.clone();
        let thread = std::thread::Builder::new()
            .name(format!("cloud-{}", cfg.worker))
            .spawn(move || {
                let mut homes = Vec::new();
                for h in &thread_cfg.homes {
                    match HomeState::open(&thread_cfg, h) {
                        Ok(s) => homes.push(s),
                        Err(e) => {
                            let _ = ready_tx.send(Err(e));
                            return;
                        }
                    }
                }
                for (h, s) in thread_cfg.homes.iter().zip(&homes) {
                    info!(home = %h, samples = s.gallery.samples().len(), "history loaded");
                }
                let _ = ready_tx.send(Ok(()));
                serve(&thread_session, &thread_cfg, &mut homes, rx);
            })
            .map_err(|e| CloudError::Setup(format!("cannot start the worker's thread: {e}")))?;
        match ready_rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => {
                let _ = thread.join();
                return Err(e);
            }
            Err(_) => {
                let _ = thread.join();
                return Err(CloudError::Setup(
                    "the worker's thread ended while loading".into(),
                ));
            }
        }
        let trainer = crate::trainer::Trainer::start(session, &cfg)?;
        let mut queryables = Vec::new();
        for (i, home) in cfg.homes.iter().enumerate() {
            let key = CloudModelsAll::new(home.clone()).to_string();
            queryables.push(declare(session, &key, tx.clone(), move |q| {
                Job::Model(i, q, std::time::Instant::now())
            })?);
            let key = CloudRetrainKey::new(home.clone(), cfg.worker.clone()).to_string();
            queryables.push(trainer.declare(session, &key, i)?);
            let key = CloudRecogniseKey::new(home.clone(), cfg.worker.clone()).to_string();
            queryables.push(declare(session, &key, tx.clone(), move |q| {
                Job::Recognise(i, q, std::time::Instant::now())
            })?);
            let key = CloudSamplesAll::new(home.clone()).to_string();
            queryables.push(declare(session, &key, tx.clone(), move |q| {
                Job::Samples(i, q, std::time::Instant::now())
            })?);
        }
        let mut tokens = Vec::new();
        for home in &cfg.homes {
            let key = CloudWorkerKey::new(home.clone(), cfg.worker.clone()).to_string();
            tokens.push(
                session
                    .liveliness()
                    .declare_token(key)
                    .wait()
                    .map_err(zerr)?,
            );
        }
        info!(worker = %cfg.worker, homes = cfg.homes.len(), "cloud worker serving");
        Ok(Self {
            _tokens: tokens,
            _queryables: queryables,
            thread: Some(thread),
            tx: Some(tx),
            trainer: Some(trainer),
            _lock: lock,
        })
    }

    /// Withdraws the tokens and queryables, answers what is queued, and
    /// waits for the thread.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        self._tokens.clear();
        self._queryables.clear();
        self.tx.take();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
        if let Some(t) = self.trainer.take() {
            t.stop();
        }
    }
}

impl Drop for Worker {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn declare(
    session: &Session,
    key: &str,
    tx: SyncSender<Job>,
    job: impl Fn(Query) -> Job + Send + Sync + 'static,
) -> Result<Queryable<()>, CloudError> {
    let q = session
        .declare_queryable(key.to_owned())
        .callback(move |q| match tx.try_send(job(q)) {
            Ok(()) => {}
            Err(TrySendError::Full(j) | TrySendError::Disconnected(j)) => {
                let q = j.query();
                let _ = reply_error(&q, &err("unavailable", "the worker is busy; ask the next"));
            }
        })
        .wait()
        .map_err(zerr)?;
    Ok(q)
}

fn serve(session: &Session, cfg: &WorkerConfig, homes: &mut [HomeState], rx: Receiver<Job>) {
    while let Ok(job) = rx.recv() {
        let (i, q, kind, queued) = match job {
            Job::Recognise(i, q, t) => (i, q, Kind::Recognise, t),
            Job::Samples(i, q, t) => (i, q, Kind::Samples, t),
            Job::Model(i, q, t) => (i, q, Kind::Model, t),
        };
        if queued.elapsed() > STALE_AFTER {
            let why = "the request waited too long; ask the next worker";
            let _ = reply_error(&q, &err("unavailable", why));
            continue;
        }
        let home = &cfg.homes[i];
        let state = &mut homes[i];
        let now = hlc_now_ns(session);
        let out = match kind {
            Kind::Recognise => recognise_one(cfg, state, &q, now),
            Kind::Samples => store_samples(&cfg.worker, state, home, &q, now),
            Kind::Model => send_model(state, &q, now),
        };
        if let Err(e) = out {
            debug!(home = %home, key = %q.key_expr(), "refused: {}", e.reason);
            let _ = reply_error(&q, &e);
        }
    }
}

#[derive(Clone, Copy)]
enum Kind {
    Recognise,
    Samples,
    Model,
}

/// Answers a get on `cloud/models/<node>` with the newest model kept for
/// the node; with `after=<version>`, only when it is newer (no reply
/// otherwise). The node is remembered as one that takes models.
fn send_model(state: &mut HomeState, q: &Query, now_ns: u64) -> Result<(), ErrorReply> {
    let key = CloudModelKey::parse(q.key_expr().as_str()).map_err(|e| {
        err(
            "bad_key",
            format!("{e}: give one node, cloud/models/<node>"),
        )
    })?;
    let mut after = None;
    let bad = |param: &str, reason: String| ErrorReply {
        error: "bad_parameter".into(),
        param: Some(param.to_owned()),
        reason,
    };
    for (k, v) in q.parameters().iter() {
        match k {
            // zenoh's own.
            k if k.starts_with('_') => {}
            "after" if after.is_some() => {
                return Err(bad("after", "`after` is given twice".into()));
            }
            "after" => {
                after = Some(v.parse::<u64>().map_err(|_| {
                    bad(
                        "after",
                        format!("after `{v}` is not a version (0, 1, 2, …)"),
                    )
                })?)
            }
            other => {
                return Err(bad(
                    other,
                    format!("cloud/models takes only `after`, not `{other}`"),
                ))
            }
        }
    }
    let after = after.unwrap_or(0);
    state
        .history
        .node_asked(&key.node, now_ns)
        .map_err(|e| err("internal", e.to_string()))?;
    let Some(m) = state
        .history
        .model_after(&key.node, after)
        .map_err(|e| err("internal", e.to_string()))?
    else {
        return Ok(());
    };
    let msg = CloudModel {
        node: m.node,
        version: m.version,
        trained_ns: m.trained_ns,
        samples: m.samples,
        model: m.model,
    };
    debug!(node = %msg.node, version = msg.version, bytes = msg.model.len(), "model sent");
    reply(q, q.key_expr().as_str(), &msg).map_err(|e| err("internal", e.to_string()))
}

/// `bad_payload` naming the field at fault.
pub(crate) fn bad_field(field: &str, reason: String) -> ErrorReply {
    ErrorReply {
        error: "bad_payload".into(),
        param: Some(field.to_owned()),
        reason,
    }
}

/// `bad_payload` for a message that did not decode, naming its field.
pub(crate) fn wire_refusal(what: &str, e: &homeseek_keyexprs::WireError) -> ErrorReply {
    ErrorReply {
        error: "bad_payload".into(),
        param: e.field.clone(),
        reason: format!("{what}: {e}"),
    }
}

pub(crate) fn payload(q: &Query) -> Result<Vec<u8>, ErrorReply> {
    q.payload()
        .map(|p| p.to_bytes().into_owned())
        .ok_or_else(|| err("bad_payload", "the get carries no payload"))
}

fn recognise_one(
    cfg: &WorkerConfig,
    state: &mut HomeState,
    q: &Query,
    now_ns: u64,
) -> Result<(), ErrorReply> {
    let bytes = payload(q)?;
    let crop = CloudCrop::decode(&bytes, &DecodeCtx::at(now_ns))
        .map_err(|e| wire_refusal("CloudCrop", &e))?
        .msg;
    let m =
        decode_jpeg(&crop.jpeg).map_err(|e| bad_field("jpeg", format!("CloudCrop: jpeg: {e}")))?;
    state
        .catch_up()
        .map_err(|e| err("internal", e.to_string()))?;
    let a = state.gallery.recognise(&m).map_err(|e| match e {
        homeseek_cloud_recognise::RecogniseError::Features(_) => {
            bad_field("jpeg", format!("CloudCrop: jpeg: {e}"))
        }
        e => err("internal", e.to_string()),
    })?;
    let answer = CloudAnswer {
        worker: cfg.worker.clone(),
        tag: a.tag.as_deref().and_then(|t| Tag::new(t).ok()),
        inliers: a.best.as_ref().map_or(0, |b| u64::from(b.inliers)),
        runner_up: a.runner_up.as_ref().map_or(0, |r| u64::from(r.inliers)),
        compared: a.compared as u64,
        keypoints: a.keypoints as u64,
    };
    debug!(node = %crop.node, local_id = crop.local_id, tag = ?answer.tag, inliers = answer.inliers, "recognised");
    reply(q, q.key_expr().as_str(), &answer).map_err(|e| err("internal", e.to_string()))
}

fn store_samples(
    worker: &Id,
    state: &mut HomeState,
    home: &Id,
    q: &Query,
    now_ns: u64,
) -> Result<(), ErrorReply> {
    let key = CloudSamplesKey::parse(q.key_expr().as_str()).map_err(|e| {
        err(
            "bad_key",
            format!("{e}: give one sender, cloud/samples/<node>"),
        )
    })?;
    let bytes = payload(q)?;
    let up = CloudSamples::decode(&bytes, &DecodeCtx::at(now_ns))
        .map_err(|e| wire_refusal("CloudSamples", &e))?
        .msg;
    if up.node != key.node {
        return Err(ErrorReply {
            error: "bad_payload".into(),
            param: Some("node".into()),
            reason: format!(
                "CloudSamples: node `{}` is not the key's `{}`",
                up.node, key.node
            ),
        });
    }
    // Every crop must decode before any is stored: one upload, one answer.
    for (i, s) in up.samples.iter().enumerate() {
        let field = format!("samples[{i}].jpeg");
        decode_jpeg(&s.jpeg)
            .map_err(|e| bad_field(&field, format!("CloudSamples: {field}: {e}")))?;
    }
    let new = state
        .history
        .store(&up.node, &up.samples)
        .map_err(|e| err("internal", e.to_string()))?;
    let held = state
        .history
        .len()
        .map_err(|e| err("internal", e.to_string()))?;
    state
        .catch_up()
        .map_err(|e| err("internal", e.to_string()))?;
    info!(home = %home, node = %up.node, new, held, "samples stored");
    let ack = CloudSamplesAck {
        node: up.node.clone(),
        worker: worker.clone(),
        ids: up.samples.iter().map(|s| s.id).collect(),
        new,
        held,
    };
    reply(q, q.key_expr().as_str(), &ack).map_err(|e| err("internal", e.to_string()))
}
