//! A worker's trainer: the thread that trains the nodes' models of its
//! homes (Algorithm 2 on each home's whole labelled history,
//! `homeseek_cloud_recognise::retrain`) when asked on
//! `cloud/retrain/<worker>` and, with a schedule, whenever the history has
//! grown since a node's model. It keeps its own connections to the
//! histories, so that recognition goes on while it trains. A model is kept
//! before it is announced (`cloud/model-ready/<node>`); the nodes fetch it
//! from `cloud/models/<node>`, which the worker's thread serves.

use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::thread::JoinHandle;
use std::time::Instant;

use homeseek_cloud_recognise::retrain::{retrain, LabelledCrop, RetrainParams};
use homeseek_dualcam::recognise::RecogniseParams;
use homeseek_keyexprs::cloud::{CloudModelReady, CloudRetrain, CloudRetrained, RetrainedModel};
use homeseek_keyexprs::keys::CloudModelReadyKey;
use homeseek_keyexprs::{DecodeCtx, ErrorReply, Id, Message};
use homeseek_zenoh::{hlc_now_ns, publish_wait, reply, reply_error, zerr};
use tracing::{debug, info, warn};
use zenoh::query::{Query, Queryable};
use zenoh::{Session, Wait};

use crate::history::History;
use crate::worker::{decode_jpeg, err, wire_refusal, WorkerConfig};
use crate::CloudError;

/// Retrainings asked for and waiting; beyond this the ask is refused.
const QUEUE_DEPTH: usize = 4;

pub(crate) struct Trainer {
    tx: Option<SyncSender<(usize, Query)>>,
    thread: Option<JoinHandle<()>>,
}

impl Trainer {
    pub(crate) fn start(session: &Session, cfg: &WorkerConfig) -> Result<Self, CloudError> {
        let histories = cfg
            .homes
            .iter()
            .map(|h| History::open(&cfg.data, h))
            .collect::<Result<Vec<_>, _>>()?;
        let (tx, rx) = mpsc::sync_channel(QUEUE_DEPTH);
        let (session, cfg) = (session.clone(), cfg.clone());
        let thread = std::thread::Builder::new()
            .name(format!("train-{}", cfg.worker))
            .spawn(move || run(&session, &cfg, histories, rx))
            .map_err(|e| CloudError::Setup(format!("cannot start the trainer's thread: {e}")))?;
        Ok(Self {
            tx: Some(tx),
            thread: Some(thread),
        })
    }

    /// The queryable `cloud/retrain/<worker>` of home `i`.
    pub(crate) fn declare(
        &self,
        session: &Session,
        key: &str,
        i: usize,
    ) -> Result<Queryable<()>, CloudError> {
        let tx = self.tx.clone();
        session
            .declare_queryable(key.to_owned())
            .callback(move |q| {
                let Some(tx) = &tx else { return };
                if let Err(TrySendError::Full((_, q)) | TrySendError::Disconnected((_, q))) =
                    tx.try_send((i, q))
                {
                    let why = "this worker is already training; ask again when it is done";
                    let _ = reply_error(&q, &err("unavailable", why));
                }
            })
            .wait()
            .map_err(|e| CloudError::Zenoh(zerr(e)))
    }

    /// Answers what is asked, then ends the thread.
    pub(crate) fn stop(mut self) {
        self.tx.take();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn run(
    session: &Session,
    cfg: &WorkerConfig,
    mut histories: Vec<History>,
    rx: Receiver<(usize, Query)>,
) {
    let mut next = cfg.retrain_every.map(|every| Instant::now() + every);
    loop {
        let got = match next {
            Some(at) => rx.recv_timeout(at.saturating_duration_since(Instant::now())),
            None => rx.recv().map_err(|_| RecvTimeoutError::Disconnected),
        };
        match got {
            Ok((i, q)) => {
                if let Err(e) = asked(session, cfg, &cfg.homes[i], &mut histories[i], &q) {
                    debug!(home = %cfg.homes[i], "retrain refused: {}", e.reason);
                    let _ = reply_error(&q, &e);
                }
            }
            Err(RecvTimeoutError::Timeout) => {
                for (home, history) in cfg.homes.iter().zip(histories.iter_mut()) {
                    scheduled(session, cfg, home, history);
                }
                next = cfg.retrain_every.map(|every| Instant::now() + every);
            }
            Err(RecvTimeoutError::Disconnected) => return,
        }
    }
}

fn scheduled(session: &Session, cfg: &WorkerConfig, home: &Id, history: &mut History) {
    let nodes = match history.model_nodes() {
        Ok(n) if n.is_empty() => return,
        Ok(n) => n,
        Err(e) => return warn!(home = %home, "the scheduled retraining: {e}"),
    };
    match train(session, &cfg.retrain, home, history, nodes, false) {
        Ok(made) if made.is_empty() => {
            debug!(home = %home, "no model to train: the history has not grown")
        }
        Ok(_) => {}
        Err(CloudError::Train(why)) => debug!(home = %home, "no model trained: {why}"),
        Err(e) => warn!(home = %home, "the scheduled retraining: {e}"),
    }
}

fn asked(
    session: &Session,
    cfg: &WorkerConfig,
    home: &Id,
    history: &mut History,
    q: &Query,
) -> Result<(), ErrorReply> {
    let now = hlc_now_ns(session);
    let req = match q.payload() {
        None => CloudRetrain::default(),
        Some(p) => {
            CloudRetrain::decode(&p.to_bytes(), &DecodeCtx::at(now))
                .map_err(|e| wire_refusal("CloudRetrain", &e))?
                .msg
        }
    };
    let nodes = match req.node {
        Some(n) => vec![n],
        None => history
            .model_nodes()
            .map_err(|e| err("internal", e.to_string()))?,
    };
    if nodes.is_empty() {
        return Err(err(
            "not_found",
            format!("no node of home {home} has asked for a model yet; name one"),
        ));
    }
    let models = train(session, &cfg.retrain, home, history, nodes, true).map_err(|e| match e {
        CloudError::Train(why) => err("not_found", why),
        e => err("internal", e.to_string()),
    })?;
    let answer = CloudRetrained {
        worker: cfg.worker.clone(),
        models,
    };
    reply(q, q.key_expr().as_str(), &answer).map_err(|e| err("internal", e.to_string()))
}

/// Trains one model on the home's whole history and keeps it as each
/// node's next version (`force` false: only for a node whose model is
/// older than the history's newest sample, and not at all when every
/// node's is current), then announces each. What it made, by node.
fn train(
    session: &Session,
    settings: &RetrainParams,
    home: &Id,
    history: &mut History,
    nodes: Vec<Id>,
    force: bool,
) -> Result<Vec<RetrainedModel>, CloudError> {
    let upto = history.last_seq()?;
    if upto == 0 {
        return Err(CloudError::Train(format!(
            "the cloud holds no labelled sample of home {home} yet"
        )));
    }
    let mut due = Vec::new();
    for n in nodes {
        let current = history.model_upto(&n)?.is_some_and(|u| u >= upto);
        if force || !current {
            due.push(n);
        }
    }
    if due.is_empty() {
        return Ok(Vec::new());
    }
    let started = Instant::now();
    let crops = history
        .since(0)?
        .into_iter()
        .filter_map(|s| match decode_jpeg(&s.jpeg) {
            Ok(image) => Some(LabelledCrop {
                tag: s.tag.as_str().to_owned(),
                stamp_ns: s.stamp_ns,
                image,
            }),
            Err(e) => {
                warn!(
                    seq = s.seq,
                    "a stored sample does not decode; left out: {e}"
                );
                None
            }
        });
    // The nodes' recognition thresholds are kept as they are.
    let r = retrain(crops, RecogniseParams::default(), settings)
        .map_err(|e| CloudError::Train(e.to_string()))?;
    for why in &r.skipped {
        warn!(home = %home, "left out of training: {why}");
    }
    let trained_ns = hlc_now_ns(session);
    let mut made = Vec::new();
    for node in due {
        let mut model = r.model.clone();
        let mut bytes = 0u64;
        let kept = model.samples().len() as u64;
        let version =
            history.store_model(&node, trained_ns, r.samples as u64, upto, force, |v| {
                model
                    .set_cloud_version(v)
                    .map_err(|e| CloudError::Train(e.to_string()))?;
                let b = model
                    .to_bytes()
                    .map_err(|e| CloudError::Train(e.to_string()))?;
                bytes = b.len() as u64;
                Ok(b)
            })?;
        let Some(version) = version else { continue };
        info!(home = %home, node = %node, version, samples = r.samples, kept, bytes, took_ms = started.elapsed().as_millis() as u64, "model trained");
        let ready = CloudModelReady {
            node: node.clone(),
            version,
            bytes,
        };
        let key = CloudModelReadyKey::new(home.clone(), node.clone()).to_string();
        if let Err(e) = publish_wait(session, &key, &ready) {
            warn!(node = %node, "announcing model {version}: {e}; the node finds it when it next asks");
        }
        made.push(RetrainedModel {
            node,
            version,
            samples: r.samples as u64,
            kept,
            clusters: model.clusters().len() as u64,
            bytes,
        });
    }
    Ok(made)
}
