//! The homeseek gateway: the object-location store as a zenoh node.
//!
//! A thin adapter around `homeseek-store`: it subscribes to every edge node's
//! events and to feedback puts, answers the `objects/**` and `store/stats`
//! queryables from the shared state, forwards feedback to the nodes that
//! reported an event (holding it in a durable outbox while a node is away,
//! delivering when its liveliness token reappears), and declares its own
//! liveliness token. All writes go through one ingest thread, which drains
//! its queue into batches: one SQLite transaction per batch (group commit),
//! applied only once committed.

#![warn(missing_docs)]

use std::collections::HashSet;
use std::path::PathBuf;
use std::sync::mpsc::{self, Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex, RwLock};
use std::thread::JoinHandle;

use homeseek_keyexprs::keys::{
    edge_role, gateway_role, EdgeEventKey, EdgeEventsAll, EdgeFeedbackKey, NodeAliveKey,
    NodesOfRole, ObjectFeedbackAll, ObjectFeedbackKey, ObjectKey, ObjectsRequest, ObjectsTree,
    StoreStatsKey,
};
use homeseek_keyexprs::{
    Clock, DecodeCtx, ErrorReply, Feedback, FeedbackAck, History, Id, Message, ObjectEvent, Reject,
    Tag,
};
use homeseek_store::params::{HistoryParams, LatestParams, ParamError};
use homeseek_store::{
    read_core, stats_of, Core, Counters, FeedbackError, Frame, Incoming, MergeConfig, Miss, Store,
    StoreError,
};
use homeseek_zenoh::{hlc_now_ns, publish_wait, reply, reply_error, Received};
use thiserror::Error;
use tracing::{debug, error, info, warn};
use zenoh::key_expr::KeyExpr;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::query::{Query, Queryable};
use zenoh::sample::SampleKind;
use zenoh::Session;

/// Largest number of sightings written in one transaction.
pub const DEFAULT_BATCH_MAX: usize = 4096;
const QUEUE_DEPTH: usize = 65_536;

/// How to run the gateway.
#[derive(Debug, Clone)]
pub struct GatewayConfig {
    /// The home's name (first key chunk after `homeseek/`).
    pub home: Id,
    /// This gateway's node name (its liveliness token).
    pub node: Id,
    /// The SQLite database file.
    pub db: PathBuf,
    /// Merge parameters.
    pub merge: MergeConfig,
    /// Largest group-commit batch.
    pub batch_max: usize,
}

/// Why the gateway could not start.
#[derive(Debug, Error)]
pub enum GatewayError {
    /// The store could not be opened (its error names the file and the fix).
    #[error(transparent)]
    Store(StoreError),
    /// zenoh refused a declaration.
    #[error(transparent)]
    Zenoh(#[from] homeseek_zenoh::Error),
    /// The ingest thread could not start.
    #[error("ingest thread: {0}")]
    Thread(std::io::Error),
}

fn zerr(e: impl std::fmt::Display) -> homeseek_zenoh::Error {
    homeseek_zenoh::Error::Zenoh(e.to_string())
}

enum Input {
    Event(Incoming),
    Feedback {
        tag: Tag,
        fb: Feedback,
        received_ns: u64,
        query: Option<Query>,
    },
    NodeUp(Id),
    Flush(mpsc::Sender<()>),
    Stop,
}

/// Logs each (key, reason) of rejected input once at warn, later ones at debug.
struct RejectLog {
    seen: Mutex<HashSet<(String, Reject)>>,
    counters: Arc<Counters>,
}

impl RejectLog {
    fn reject(&self, key: &str, why: Reject, detail: &dyn std::fmt::Display) {
        self.counters.reject(why);
        if self.first(key, why) {
            warn!(key, reason = why.as_str(), "dropped input: {detail}");
        } else {
            debug!(key, reason = why.as_str(), "dropped input: {detail}");
        }
    }

    /// Whether this (key, reason) is new; keys are remembered shortened and
    /// at most 10 000 of them, so a flood of distinct keys costs bounded memory.
    fn first(&self, key: &str, why: Reject) -> bool {
        let short: String = key.chars().take(160).collect();
        let mut seen = self.seen.lock().unwrap_or_else(|p| p.into_inner());
        seen.len() < 10_000 && seen.insert((short, why))
    }
}

struct Shared {
    home: Id,
    session: Session,
    core: Arc<RwLock<Core>>,
    counters: Arc<Counters>,
    rejects: RejectLog,
    pending_feedback: std::sync::atomic::AtomicU64,
    online: Mutex<HashSet<Id>>,
    tx: SyncSender<Input>,
}

impl Shared {
    fn send(&self, input: Input) {
        match self.tx.try_send(input) {
            Ok(()) => {}
            // A full queue blocks the sender (backpressure onto zenoh), never drops.
            Err(TrySendError::Full(input)) => {
                if self.tx.send(input).is_err() {
                    error!("ingest thread has stopped; input dropped");
                }
            }
            Err(TrySendError::Disconnected(_)) => {
                error!("ingest thread has stopped; input dropped")
            }
        }
    }
}

/// A running gateway. Dropping it (or [`Gateway::stop`]) undeclares everything.
pub struct Gateway {
    shared: Arc<Shared>,
    ingest: Option<JoinHandle<()>>,
    _subscribers: Vec<Subscriber<()>>,
    _queryables: Vec<Queryable<()>>,
    _liveliness: Subscriber<()>,
    _token: LivelinessToken,
}

impl Gateway {
    /// Opens the store and declares the gateway's subscribers, queryables and token.
    pub async fn start(
        session: Session,
        cfg: GatewayConfig,
        clock: Arc<dyn Clock>,
    ) -> Result<Self, GatewayError> {
        let store = Store::open(&cfg.db, cfg.merge).map_err(GatewayError::Store)?;
        {
            let core = store.core();
            let core = read_core(&core);
            info!(
                db = %cfg.db.display(),
                sightings = core.sighting_count(),
                events = core.event_count(),
                tags = core.tag_count(),
                "store opened"
            );
        }
        let (tx, rx) = mpsc::sync_channel(QUEUE_DEPTH);
        let shared = Arc::new(Shared {
            home: cfg.home.clone(),
            session: session.clone(),
            core: store.core(),
            counters: store.counters(),
            rejects: RejectLog {
                seen: Mutex::default(),
                counters: store.counters(),
            },
            pending_feedback: store.pending_count().unwrap_or(0).into(),
            online: Mutex::default(),
            tx,
        });
        let ingest = {
            let shared = Arc::clone(&shared);
            let batch_max = cfg.batch_max.max(1);
            std::thread::Builder::new()
                .name(INGEST_THREAD.into())
                .spawn(move || ingest_loop(store, rx, &shared, batch_max))
                .map_err(GatewayError::Thread)?
        };

        let events = {
            let shared = Arc::clone(&shared);
            homeseek_zenoh::subscribe::<ObjectEvent, _>(
                &session,
                &EdgeEventsAll::new(cfg.home.clone()).to_string(),
                Arc::clone(&clock),
                move |r| on_event(&shared, r),
            )
            .await?
        };
        let feedback = {
            let shared = Arc::clone(&shared);
            homeseek_zenoh::subscribe::<Feedback, _>(
                &session,
                &ObjectFeedbackAll::new(cfg.home.clone()).to_string(),
                Arc::clone(&clock),
                move |r| on_feedback_put(&shared, r),
            )
            .await?
        };
        let objects = {
            let shared = Arc::clone(&shared);
            let clock = Arc::clone(&clock);
            session
                .declare_queryable(ObjectsTree::new(cfg.home.clone()).to_string())
                .callback(move |q| on_objects_query(&shared, clock.as_ref(), q))
                .await
                .map_err(zerr)?
        };
        let stats = {
            let shared = Arc::clone(&shared);
            let key = StoreStatsKey::new(cfg.home.clone()).to_string();
            let reply_key = key.clone();
            session
                .declare_queryable(key)
                .callback(move |q| {
                    let core = read_core(&shared.core);
                    let pending = shared
                        .pending_feedback
                        .load(std::sync::atomic::Ordering::Relaxed);
                    let s = stats_of(&core, &shared.counters, pending);
                    drop(core);
                    if let Err(e) = reply(&q, &reply_key, &s) {
                        warn!("stats reply failed: {e}");
                    }
                })
                .await
                .map_err(zerr)?
        };
        let liveliness = {
            let shared = Arc::clone(&shared);
            session
                .liveliness()
                .declare_subscriber(NodesOfRole::new(cfg.home.clone(), edge_role()).to_string())
                .history(true)
                .callback(move |sample| {
                    let key = sample.key_expr().as_str();
                    let Ok(k) = NodeAliveKey::parse(key) else {
                        debug!(key, "ignoring liveliness token of unexpected shape");
                        return;
                    };
                    let mut online = shared.online.lock().unwrap_or_else(|p| p.into_inner());
                    match sample.kind() {
                        SampleKind::Put => {
                            online.insert(k.node.clone());
                            drop(online);
                            shared.send(Input::NodeUp(k.node));
                        }
                        SampleKind::Delete => {
                            online.remove(&k.node);
                        }
                    }
                })
                .await
                .map_err(zerr)?
        };
        let token = homeseek_zenoh::declare_alive(
            &session,
            &NodeAliveKey::new(cfg.home.clone(), gateway_role(), cfg.node.clone()).to_string(),
        )
        .await?;
        Ok(Self {
            shared,
            ingest: Some(ingest),
            _subscribers: vec![events, feedback],
            _queryables: vec![objects, stats],
            _liveliness: liveliness,
            _token: token,
        })
    }

    /// Waits until every input received so far is durably written and applied.
    pub fn flush(&self) {
        let (done_tx, done_rx) = mpsc::channel::<()>();
        self.shared.send(Input::Flush(done_tx));
        let _ = done_rx.recv();
    }

    /// Stops the ingest thread after it has written everything queued.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        if let Some(h) = self.ingest.take() {
            self.shared.send(Input::Stop);
            let _ = h.join();
        }
    }
}

impl Drop for Gateway {
    fn drop(&mut self) {
        self.shutdown();
    }
}

fn on_event(shared: &Shared, r: Received<ObjectEvent>) {
    match r {
        Received::Msg {
            key,
            msg,
            unknown_fields,
            ..
        } => {
            let k = match EdgeEventKey::parse(&key) {
                Ok(k) => k,
                Err(e) => return shared.rejects.reject(&key, Reject::BadKey, &e),
            };
            if k.node != msg.node {
                return shared.rejects.reject(
                    &key,
                    Reject::NodeMismatch,
                    &format!(
                        "payload names node `{}` but the key names `{}`",
                        msg.node, k.node
                    ),
                );
            }
            if !unknown_fields.is_empty() {
                shared.counters.unknown_fields();
                debug!(key, ?unknown_fields, "ignored unknown fields");
            }
            let received_ns = hlc_now_ns(&shared.session);
            shared.send(Input::Event(Incoming {
                event: msg,
                received_ns,
            }));
        }
        Received::Bad { key, error } => shared.rejects.reject(&key, error.kind, &error),
    }
}

/// The ingest thread's name: puts it makes itself (the announcement of
/// acknowledged feedback) come back to this process's subscriber on it.
const INGEST_THREAD: &str = "homeseek-ingest";

fn on_feedback_put(shared: &Shared, r: Received<Feedback>) {
    // Our own announcement, delivered inline on the ingest thread: it is
    // already applied, and queueing it from there could block the only
    // thread that drains the queue.
    if std::thread::current().name() == Some(INGEST_THREAD) {
        return;
    }
    match r {
        Received::Msg {
            key,
            msg,
            unknown_fields,
            ..
        } => {
            let tag = match ObjectFeedbackKey::parse(&key) {
                Ok(k) => k.tag,
                Err(e) => return shared.rejects.reject(&key, Reject::BadKey, &e),
            };
            if !unknown_fields.is_empty() {
                shared.counters.unknown_fields();
            }
            let received_ns = hlc_now_ns(&shared.session);
            shared.send(Input::Feedback {
                tag,
                fb: msg,
                received_ns,
                query: None,
            });
        }
        Received::Bad { key, error } => shared.rejects.reject(&key, error.kind, &error),
    }
}

fn err_reply(error: &str, param: Option<&str>, reason: impl Into<String>) -> ErrorReply {
    ErrorReply {
        error: error.to_owned(),
        param: param.map(str::to_owned),
        reason: reason.into(),
    }
}

fn param_reply(e: ParamError) -> ErrorReply {
    err_reply("bad_parameter", Some(&e.param), e.reason)
}

fn miss_reply(tag: &Tag, miss: Miss) -> ErrorReply {
    match miss {
        Miss::UnknownTag => err_reply(
            "unknown_tag",
            None,
            format!("no sighting of `{tag}` was ever reported"),
        ),
        Miss::NoneInFrame => err_reply(
            "no_location",
            None,
            format!("`{tag}` was not seen in the requested time frame"),
        ),
        Miss::NoLocation { taken_ns, invalid } => err_reply(
            "no_location",
            None,
            match taken_ns {
                Some(t) => format!(
                    "`{tag}` was taken away (stamp {t} ns) and not seen since; {invalid} sighting(s) marked invalid"
                ),
                None => format!("every sighting of `{tag}` ({invalid}) was marked invalid"),
            },
        ),
    }
}

fn send_reply<M: Message>(q: &Query, key: &str, msg: &M) {
    if let Err(e) = reply(q, key, msg) {
        warn!(key, "reply failed: {e}");
    }
}

fn send_error(q: &Query, e: &ErrorReply) {
    if let Err(err) = reply_error(q, e) {
        warn!(key = q.key_expr().as_str(), "error reply failed: {err}");
    }
}

fn on_objects_query(shared: &Shared, clock: &dyn Clock, q: Query) {
    let key = q.key_expr().as_str().to_owned();
    let params: Vec<(String, String)> = q
        .parameters()
        .iter()
        .map(|(k, v)| (k.to_owned(), v.to_owned()))
        .collect();
    let params = params.iter().map(|(k, v)| (k.as_str(), v.as_str()));
    if q.key_expr().is_wild() {
        if key.ends_with("/history") || key.ends_with("/feedback") {
            return send_error(
                &q,
                &err_reply(
                    "bad_key",
                    None,
                    "history and feedback take one tag, not a wildcard; ask objects/* for every latest location",
                ),
            );
        }
        let p = match LatestParams::parse(params) {
            Ok(p) => p,
            Err(e) => return send_error(&q, &param_reply(e)),
        };
        let core = read_core(&shared.core);
        for tag in core.tags() {
            let reply_key = ObjectKey::new(shared.home.clone(), tag.clone()).to_string();
            let Ok(ke) = KeyExpr::try_from(reply_key.as_str()) else {
                continue;
            };
            if !ke.intersects(q.key_expr()) {
                continue;
            }
            if let Ok(g) = core.latest(tag, p.frame) {
                send_reply(&q, &reply_key, &g.location(tag));
            }
        }
        return;
    }
    let request = match ObjectsRequest::parse(&key) {
        Ok(r) => r,
        Err(e) => {
            shared.counters.reject(Reject::BadKey);
            return send_error(&q, &err_reply("bad_key", None, e.to_string()));
        }
    };
    match request {
        ObjectsRequest::Latest(tag) => {
            let p = match LatestParams::parse(params) {
                Ok(p) => p,
                Err(e) => return send_error(&q, &param_reply(e)),
            };
            let core = read_core(&shared.core);
            if p.frame == Frame::default() {
                if let Some(Some(encoded)) = core.latest_encoded(&tag) {
                    let encoded = encoded.to_vec();
                    drop(core);
                    if let Err(e) = homeseek_zenoh::reply_encoded(&q, encoded) {
                        warn!(key, "reply failed: {e}");
                    }
                    return;
                }
            }
            match core.latest(&tag, p.frame) {
                Ok(g) => {
                    let loc = g.location(&tag);
                    drop(core);
                    send_reply(&q, &key, &loc)
                }
                Err(miss) => {
                    drop(core);
                    send_error(&q, &miss_reply(&tag, miss))
                }
            }
        }
        ObjectsRequest::History(tag) => {
            let p = match HistoryParams::parse(params) {
                Ok(p) => p,
                Err(e) => return send_error(&q, &param_reply(e)),
            };
            let core = read_core(&shared.core);
            match core.history(&tag, p.frame, p.limit, p.include_invalid) {
                Ok((events, more)) => {
                    let h = History {
                        tag: tag.clone(),
                        events: events.iter().map(|g| g.location(&tag)).collect(),
                        more,
                    };
                    drop(core);
                    send_reply(&q, &key, &h)
                }
                Err(miss) => {
                    drop(core);
                    send_error(&q, &miss_reply(&tag, miss))
                }
            }
        }
        ObjectsRequest::Feedback(tag) => {
            let Some(payload) = q.payload() else {
                return send_error(
                    &q,
                    &err_reply(
                        "bad_payload",
                        None,
                        "a feedback get must carry the Feedback message as its payload",
                    ),
                );
            };
            match Feedback::decode(&payload.to_bytes(), &DecodeCtx::at(clock.now_ns())) {
                Ok(d) => {
                    if !d.unknown_fields.is_empty() {
                        shared.counters.unknown_fields();
                    }
                    let received_ns = hlc_now_ns(&shared.session);
                    shared.send(Input::Feedback {
                        tag,
                        fb: d.msg,
                        received_ns,
                        query: Some(q),
                    });
                }
                Err(e) => {
                    shared.rejects.reject(&key, e.kind, &e);
                    send_error(&q, &err_reply("bad_payload", None, e.to_string()));
                }
            }
        }
    }
}

fn ingest_loop(mut store: Store, rx: Receiver<Input>, shared: &Shared, batch_max: usize) {
    let mut batch: Vec<Incoming> = Vec::with_capacity(batch_max);
    let mut next: Option<Input> = None;
    loop {
        let input = match next.take() {
            Some(i) => i,
            None => match rx.recv() {
                Ok(i) => i,
                Err(_) => return,
            },
        };
        match input {
            Input::Event(e) => {
                batch.push(e);
                while batch.len() < batch_max {
                    match rx.try_recv() {
                        Ok(Input::Event(e)) => batch.push(e),
                        Ok(other) => {
                            next = Some(other);
                            break;
                        }
                        Err(_) => break,
                    }
                }
                write_batch(&mut store, &mut batch);
            }
            Input::Feedback {
                tag,
                fb,
                received_ns,
                query,
            } => handle_feedback(&mut store, shared, tag, fb, received_ns, query),
            Input::NodeUp(node) => deliver_pending(&mut store, shared, &node),
            Input::Flush(done) => {
                let _ = done.send(());
            }
            Input::Stop => return,
        }
    }
}

fn write_batch(store: &mut Store, batch: &mut Vec<Incoming>) {
    // A failed write keeps the batch and retries: nothing received is dropped
    // while the disk is briefly unavailable.
    let mut delay = std::time::Duration::from_millis(50);
    loop {
        match store.ingest(batch) {
            Ok(r) => {
                debug!(
                    created = r.created,
                    merged = r.merged,
                    duplicates = r.duplicates,
                    "batch committed"
                );
                batch.clear();
                return;
            }
            Err(e) => {
                error!("writing {} sightings failed, retrying: {e}", batch.len());
                std::thread::sleep(delay);
                delay = (delay * 2).min(std::time::Duration::from_secs(5));
            }
        }
    }
}

fn handle_feedback(
    store: &mut Store,
    shared: &Shared,
    tag: Tag,
    fb: Feedback,
    received_ns: u64,
    query: Option<Query>,
) {
    let key = ObjectFeedbackKey::new(shared.home.clone(), tag.clone()).to_string();
    match store.feedback(&tag, fb, received_ns) {
        Ok(Ok(outcome)) => {
            let r = &outcome.resolved;
            if let Some(q) = &query {
                send_reply(
                    q,
                    &key,
                    &FeedbackAck {
                        tag: tag.clone(),
                        event_id: r.event_id,
                        verdict: r.feedback.verdict,
                        stamp_ns: r.feedback.stamp_ns.unwrap_or(received_ns),
                        duplicate: r.duplicate,
                    },
                );
                if !r.duplicate {
                    // Announce acknowledged feedback as a put too, so recorders
                    // capture it; this store sees it again as a duplicate.
                    if let Err(e) = publish_wait(&shared.session, &key, &r.feedback) {
                        warn!(key, "announcing feedback failed: {e}");
                    }
                }
            }
            if !r.duplicate {
                info!(
                    tag = %tag,
                    event_id = r.event_id,
                    verdict = r.feedback.verdict.as_str(),
                    "feedback recorded"
                );
                let online = shared
                    .online
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .clone();
                let mut delivered = Vec::new();
                for ((node, msg), id) in r.forwards.iter().zip(&outcome.outbox_ids) {
                    if online.contains(node) {
                        let k = EdgeFeedbackKey::new(shared.home.clone(), node.clone()).to_string();
                        match publish_wait(&shared.session, &k, msg) {
                            Ok(()) => delivered.push(*id),
                            Err(e) => warn!(key = k, "forwarding feedback failed: {e}"),
                        }
                    }
                }
                if let Err(e) = store.mark_delivered(&delivered) {
                    warn!("marking feedback delivered failed (it will be sent again): {e}");
                }
                refresh_pending(store, shared);
            }
        }
        Ok(Err(e)) => {
            let code = match e {
                FeedbackError::TagNotOnEvent { .. } => "tag_not_on_event",
                FeedbackError::SameEvent(_) => "bad_payload",
                FeedbackError::TooManyLabels { .. } => "too_many_labels",
                _ => "unknown_event",
            };
            match &query {
                Some(q) => send_error(q, &err_reply(code, None, e.to_string())),
                None if shared.rejects.first(&key, Reject::BadField) => {
                    warn!(key, "feedback refused: {e}")
                }
                None => debug!(key, "feedback refused: {e}"),
            }
        }
        Err(e) => {
            error!(key, "feedback could not be written: {e}");
            if let Some(q) = &query {
                send_error(
                    q,
                    &err_reply("internal", None, format!("feedback not recorded: {e}")),
                );
            }
        }
    }
}

fn refresh_pending(store: &Store, shared: &Shared) {
    if let Ok(n) = store.pending_count() {
        shared
            .pending_feedback
            .store(n, std::sync::atomic::Ordering::Relaxed);
    }
}

fn deliver_pending(store: &mut Store, shared: &Shared, node: &Id) {
    let pending = match store.pending_for(node) {
        Ok(p) => p,
        Err(e) => return warn!(node = %node, "reading pending feedback failed: {e}"),
    };
    if pending.is_empty() {
        return;
    }
    let k = EdgeFeedbackKey::new(shared.home.clone(), node.clone()).to_string();
    let mut delivered = Vec::new();
    for (id, msg) in &pending {
        match publish_wait(&shared.session, &k, msg) {
            Ok(()) => delivered.push(*id),
            Err(e) => {
                warn!(key = k, "delivering pending feedback failed: {e}");
                break;
            }
        }
    }
    info!(node = %node, delivered = delivered.len(), "delivered feedback held while the node was away");
    if let Err(e) = store.mark_delivered(&delivered) {
        warn!("marking feedback delivered failed (it will be sent again): {e}");
    }
    refresh_pending(store, shared);
}

/// The key of the gateway's stats queryable.
pub fn stats_key(home: &Id) -> String {
    StoreStatsKey::new(home.clone()).to_string()
}
