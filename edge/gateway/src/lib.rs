//! The homeseek gateway: the object-location store as a zenoh node.
//!
//! A thin adapter around `homeseek-store`: it subscribes to every edge node's
//! events and to feedback puts, answers the `objects/**` and `store/stats`
//! queryables from the shared state, forwards feedback to the nodes that
//! reported an event (holding it in a durable outbox while a node is away,
//! delivering when its liveliness token reappears), and declares its own
//! liveliness token. All writes go through one ingest thread, which drains
//! its queue into batches: one SQLite transaction per batch (group commit),
//! applied only once committed, then acknowledged to each node (StoreAck).
//!
//! Reads never wait on ingest: a full queue (as while the database cannot be
//! written) sheds new input, counted in `store/stats`; replies are built
//! under the index's read lock and sent after it is released; what the
//! gateway publishes itself (acks, forwards, announcements) is droppable, as
//! each is repeated until acknowledged or only observers read it, so no slow
//! consumer can stall the ingest thread. Forwards stay in the outbox until
//! the node acknowledges them.

#![warn(missing_docs)]

pub mod cloud;
pub mod crops;

use std::collections::{BTreeMap, HashSet};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::{Arc, Mutex, RwLock};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::crops::CropCache;
use homeseek_keyexprs::keys::{
    edge_role, gateway_role, EdgeEventKey, EdgeEventsAll, EdgeFeedbackAckAll, EdgeFeedbackAckKey,
    EdgeFeedbackKey, NodeAliveKey, NodesOfRole, ObjectFeedbackAll, ObjectFeedbackKey, ObjectKey,
    ObjectsRequest, ObjectsTree, StoreAckKey, StoreEventKey, StoreEventsAll, StoreStatsKey,
    StoreTagsKey,
};
use homeseek_keyexprs::wire::MAX_ACK_IDS;
use homeseek_keyexprs::{
    Clock, DecodeCtx, EdgeFeedback, EdgeFeedbackAck, ErrorReply, Feedback, FeedbackAck, History,
    Id, Message, ObjectEvent, Reject, StoreAck, Tag, TagEdit, TagEdited,
};
use homeseek_store::params::{HistoryParams, LatestParams, ParamError};
use homeseek_store::{
    read_core, stats_of, Core, Counters, FeedbackError, Incoming, MergeConfig, Miss, Placer, Store,
    StoreError, TagEditError, TimeWindow,
};
use homeseek_zenoh::{cbor_encoding, hlc_now_ns, reply, reply_error, Received};
use thiserror::Error;
use tracing::{debug, error, info, warn};
use zenoh::key_expr::KeyExpr;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::qos::{CongestionControl, Priority};
use zenoh::query::{Query, Queryable};
use zenoh::sample::SampleKind;
use zenoh::{Session, Wait};

/// Largest number of sightings written in one transaction.
pub const DEFAULT_BATCH_MAX: usize = 4096;
const QUEUE_DEPTH: usize = 65_536;
/// How often forwards a node has not acknowledged are sent again.
const RESEND_PERIOD: Duration = Duration::from_secs(2);
/// Most forwards sent to one node per round.
const RESEND_MAX: usize = 256;
/// Longest wait between two attempts to write a batch.
const RETRY_MAX: Duration = Duration::from_secs(2);
/// How long shutdown keeps writing what is queued before it gives up on it.
const DRAIN_LIMIT: Duration = Duration::from_secs(4);
/// How long [`Gateway::stop`] waits for the ingest thread in all.
const STOP_LIMIT: Duration = Duration::from_secs(7);
/// Feedback acknowledgements waiting for the reply thread.
const REPLY_DEPTH: usize = 1024;
/// Droppable puts waiting for the publishing thread.
const PUT_DEPTH: usize = 4096;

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
    /// Says where positions are in words (from the home's map), so that
    /// every Location carries its `place`; `None` answers in metres only.
    pub placer: Option<Placer>,
    /// The name of the home's map the placer says places with (reported in
    /// `store/stats`, so that `homeseek doctor` compares it with the agents').
    pub map: Option<String>,
    /// Most bytes of crop copies kept beside the database (`<db>.crops/`);
    /// 0 keeps none.
    pub crop_cache_bytes: u64,
    /// Escalation to the cloud's recogniser (needs the crop copies'
    /// fetching, so works with any `crop_cache_bytes`); `None`: never.
    pub cloud: Option<cloud::CloudOptions>,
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
    /// The crop copies' folder cannot be used.
    #[error("crop copies: {0}")]
    Crops(String),
    /// The ingest or reply thread could not start.
    #[error("ingest thread: {0}")]
    Thread(std::io::Error),
    /// The escalation to the cloud could not start (its client, its outbox).
    #[error("cloud escalation: {0}")]
    Cloud(#[from] homeseek_cloud::CloudError),
    /// The escalation policy refused its settings.
    #[error("cloud escalation policy: {0}")]
    CloudPolicy(#[from] homeseek_escalation::InvalidParam),
}

/// Why valid input was not taken (the `shed` counts of `store/stats`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Shed {
    /// The ingest queue was full (the database cannot keep up or cannot be written).
    QueueFull,
    /// The gateway is shutting down.
    Stopping,
}

impl Shed {
    const ALL: [Shed; 2] = [Shed::QueueFull, Shed::Stopping];
    fn as_str(self) -> &'static str {
        match self {
            Shed::QueueFull => "queue_full",
            Shed::Stopping => "stopping",
        }
    }
}

fn zerr(e: impl std::fmt::Display) -> homeseek_zenoh::Error {
    homeseek_zenoh::Error::Zenoh(e.to_string())
}

enum Input {
    Event(Incoming),
    /// An event sent by get: answered with its StoreAck once committed.
    AckedEvent(Incoming, Query),
    Feedback {
        tag: Tag,
        fb: Feedback,
        received_ns: u64,
        query: Option<Query>,
    },
    /// An installer's tag edit, answered on its query.
    TagEdit {
        edit: TagEdit,
        received_ns: u64,
        query: Query,
    },
    NodeUp(Id),
    /// The cloud's answer for a sighting's crop, received at the stamp.
    Cloud(homeseek_keyexprs::CloudSighting, u64),
    FeedbackAcked {
        node: Id,
        forward_id: i64,
    },
    Flush(mpsc::Sender<()>),
    Stop,
}

/// A reply the ingest thread leaves to the reply thread, so that an asker
/// who does not read its replies cannot stall ingest.
enum Outgoing {
    Ack(Query, String, FeedbackAck),
    Stored(Query, String, StoreAck),
    Edited(Query, String, TagEdited),
    Error(Query, ErrorReply),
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
    /// The gateway's copies of crops (`crop_cache_bytes` > 0).
    crops: Option<Arc<CropCache>>,
    db: PathBuf,
    map: Option<String>,
    session: Session,
    core: Arc<RwLock<Core>>,
    counters: Arc<Counters>,
    rejects: RejectLog,
    pending_feedback: AtomicU64,
    online: Mutex<HashSet<Id>>,
    tx: SyncSender<Input>,
    replies: SyncSender<Outgoing>,
    puts: SyncSender<(String, Vec<u8>)>,
    shed: [AtomicU64; Shed::ALL.len()],
    /// Whether shedding has been logged since the queue last had room.
    shed_logged: AtomicBool,
    /// Why the database cannot be written now.
    write_error: Mutex<Option<String>>,
    stopping: AtomicBool,
    /// Committed sightings the node was unsure of go here (with the
    /// score below which it is), when the gateway escalates.
    escalation: Option<(cloud::Escalation, f64)>,
    /// What the escalation knows of the cloud (`store/stats`' `cloud`).
    cloud_status: Mutex<Option<homeseek_keyexprs::cloud::CloudStatus>>,
}

impl Shared {
    /// Queues input for the ingest thread without ever waiting: a full
    /// queue sheds it (counted, logged once per episode) and hands it back.
    #[must_use = "shed input is handed back"]
    fn send(&self, input: Input) -> Option<Input> {
        if self.stopping.load(Ordering::SeqCst) {
            self.count_shed(Shed::Stopping);
            return Some(input);
        }
        match self.tx.try_send(input) {
            Ok(()) => None,
            Err(TrySendError::Full(input)) => {
                self.count_shed(Shed::QueueFull);
                if !self.shed_logged.swap(true, Ordering::SeqCst) {
                    let why = self
                        .write_error
                        .lock()
                        .unwrap_or_else(|p| p.into_inner())
                        .clone()
                        .unwrap_or_else(|| "the database is not keeping up".into());
                    warn!(
                        "the ingest queue is full ({QUEUE_DEPTH} inputs): new input is shed \
                         (counted in store/stats) until it has room; {why}"
                    );
                }
                Some(input)
            }
            Err(TrySendError::Disconnected(input)) => {
                self.count_shed(Shed::Stopping);
                debug!("ingest thread has stopped; input dropped");
                Some(input)
            }
        }
    }

    fn count_shed(&self, why: Shed) {
        let i = Shed::ALL.iter().position(|s| *s == why).unwrap_or(0);
        self.shed[i].fetch_add(1, Ordering::Relaxed);
    }

    fn set_write_error(&self, e: Option<String>) -> Option<String> {
        let mut w = self.write_error.lock().unwrap_or_else(|p| p.into_inner());
        std::mem::replace(&mut *w, e)
    }

    fn stats(&self) -> homeseek_keyexprs::StoreStats {
        let core = read_core(&self.core);
        let pending = self.pending_feedback.load(Ordering::Relaxed);
        let mut s = stats_of(&core, &self.counters, pending);
        drop(core);
        s.shed = Shed::ALL
            .iter()
            .enumerate()
            .map(|(i, r)| (r.as_str().to_owned(), self.shed[i].load(Ordering::Relaxed)))
            .collect();
        s.write_error = self
            .write_error
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone();
        s.sent_ns = Some(hlc_now_ns(&self.session));
        s.map = self.map.clone();
        s.disk_free_bytes = homeseek_zenoh::disk_free_bytes(&self.db);
        s.cloud = self
            .cloud_status
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone();
        s
    }

    /// Puts what is repeated until acknowledged, or read only by observers,
    /// from the publishing thread: the caller never waits (zenoh may hold a
    /// congested link's queue while a blocking reply waits on it), and a
    /// full hand-over queue drops the put.
    fn put_droppable<M: Message>(&self, key: &str, msg: &M) -> Result<(), homeseek_zenoh::Error> {
        self.puts
            .try_send((key.to_owned(), msg.encode()))
            .map_err(|_| homeseek_zenoh::Error::Zenoh("the publishing queue is full".into()))
    }

    fn reply_later(&self, out: Outgoing) {
        if let Err(TrySendError::Full(_) | TrySendError::Disconnected(_)) =
            self.replies.try_send(out)
        {
            warn!("too many feedback replies waiting: one is dropped (its asker times out and may ask again)");
        }
    }
}

/// A running gateway. Dropping it (or [`Gateway::stop`]) undeclares everything.
pub struct Gateway {
    shared: Arc<Shared>,
    ingest: Option<JoinHandle<()>>,
    escalation: Option<JoinHandle<()>>,
    _replier: JoinHandle<()>,
    _publisher: JoinHandle<()>,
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
        if let Some(p) = cfg.placer.clone() {
            store.set_placer(p);
        }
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
        let (reply_tx, reply_rx) = mpsc::sync_channel(REPLY_DEPTH);
        let (put_tx, put_rx) = mpsc::sync_channel(PUT_DEPTH);
        let (esc_tx, esc_rx) = mpsc::sync_channel::<cloud::Job>(cloud::CANDIDATES);
        let crop_cache = if cfg.crop_cache_bytes > 0 {
            let mut dir = cfg.db.as_os_str().to_owned();
            dir.push(".crops");
            let cache = CropCache::open(std::path::Path::new(&dir), cfg.crop_cache_bytes)
                .map_err(|e| GatewayError::Crops(e.to_string()))?;
            Some(Arc::new(cache))
        } else {
            None
        };
        let shared = Arc::new(Shared {
            home: cfg.home.clone(),
            crops: crop_cache,
            db: cfg.db.clone(),
            map: cfg.map.clone(),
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
            replies: reply_tx,
            puts: put_tx,
            shed: Default::default(),
            shed_logged: AtomicBool::new(false),
            write_error: Mutex::new(None),
            stopping: AtomicBool::new(false),
            escalation: match &cfg.cloud {
                Some(c) => Some((
                    cloud::Escalation {
                        tx: esc_tx,
                        wanted: Mutex::new(homeseek_cloud::outbox::Outbox::open(
                            &cloud::outbox_path(&cfg.db),
                        )?),
                    },
                    c.escalate_below,
                )),
                None => None,
            },
            cloud_status: Mutex::new(cfg.cloud.as_ref().map(|_| Default::default())),
        });
        let escalation = match &cfg.cloud {
            Some(c) => Some(cloud::start(Arc::clone(&shared), c.clone(), esc_rx).await?),
            None => None,
        };
        let replier = std::thread::Builder::new()
            .name("homeseek-replies".into())
            .spawn(move || reply_loop(reply_rx))
            .map_err(GatewayError::Thread)?;
        let publisher = {
            let session = session.clone();
            std::thread::Builder::new()
                .name(PUBLISH_THREAD.into())
                .spawn(move || publish_loop(&session, put_rx))
                .map_err(GatewayError::Thread)?
        };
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
        let acked_events = {
            let shared = Arc::clone(&shared);
            let clock = Arc::clone(&clock);
            session
                .declare_queryable(StoreEventsAll::new(cfg.home.clone()).to_string())
                .callback(move |q| on_event_query(&shared, clock.as_ref(), q))
                .await
                .map_err(zerr)?
        };
        let tags = {
            let shared = Arc::clone(&shared);
            let clock = Arc::clone(&clock);
            session
                .declare_queryable(StoreTagsKey::new(cfg.home.clone()).to_string())
                .callback(move |q| on_tags_query(&shared, clock.as_ref(), q))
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
                    let s = shared.stats();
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
                            // Shed, it is repeated by the periodic resend.
                            let _ = shared.send(Input::NodeUp(k.node));
                        }
                        SampleKind::Delete => {
                            online.remove(&k.node);
                        }
                    }
                })
                .await
                .map_err(zerr)?
        };
        let feedback_acks = {
            let shared = Arc::clone(&shared);
            homeseek_zenoh::subscribe::<EdgeFeedbackAck, _>(
                &session,
                &EdgeFeedbackAckAll::new(cfg.home.clone()).to_string(),
                Arc::clone(&clock),
                move |r| on_feedback_ack(&shared, r),
            )
            .await?
        };
        let token = homeseek_zenoh::declare_alive(
            &session,
            &NodeAliveKey::new(cfg.home.clone(), gateway_role(), cfg.node.clone()).to_string(),
        )
        .await?;
        let mut queryables = vec![objects, acked_events, tags, stats];
        if let Some(cache) = &shared.crops {
            queryables.extend(crops::serve(&session, &shared, cache.clone()).await?);
        }
        Ok(Self {
            shared,
            ingest: Some(ingest),
            escalation,
            _replier: replier,
            _publisher: publisher,
            _subscribers: vec![events, feedback, feedback_acks],
            _queryables: queryables,
            _liveliness: liveliness,
            _token: token,
        })
    }

    /// Waits until every input received so far is durably written and
    /// applied (or shed, where the queue was full).
    pub fn flush(&self) {
        let (done_tx, done_rx) = mpsc::channel::<()>();
        // This caller may wait; zenoh's callbacks never do.
        if self.shared.tx.send(Input::Flush(done_tx)).is_ok() {
            let _ = done_rx.recv();
        }
    }

    /// Stops the ingest thread after it has written what it can of what is
    /// queued: within a few seconds in every state (a database that cannot
    /// be written included), logging how many queued inputs it could not.
    pub fn stop(mut self) {
        self.shutdown();
    }

    fn shutdown(&mut self) {
        if let Some(h) = self.ingest.take() {
            self.shared.stopping.store(true, Ordering::SeqCst);
            // With a full queue the ingest thread sees `stopping` instead.
            let _ = self.shared.tx.try_send(Input::Stop);
            if let Some((esc, _)) = &self.shared.escalation {
                let _ = esc.tx.try_send(cloud::Job::Stop);
            }
            join_within(h, "the ingest thread");
        }
        if let Some(h) = self.escalation.take() {
            join_within(h, "the cloud's escalation thread");
        }
    }
}

/// Joins `h` if it ends within [`STOP_LIMIT`]; says so and leaves it otherwise.
fn join_within(h: JoinHandle<()>, what: &str) {
    let until = Instant::now() + STOP_LIMIT;
    while !h.is_finished() && Instant::now() < until {
        std::thread::sleep(Duration::from_millis(10));
    }
    if h.is_finished() {
        let _ = h.join();
    } else {
        error!(
            "{what} did not stop within {} s; leaving it",
            STOP_LIMIT.as_secs()
        );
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
            if !same_node(shared, &key, &k.node, &msg.node) {
                return;
            }
            if !unknown_fields.is_empty() {
                shared.counters.unknown_fields();
                debug!(key, ?unknown_fields, "ignored unknown fields");
            }
            let received_ns = hlc_now_ns(&shared.session);
            // Shed (and counted) when the queue is full: the node re-sends
            // what the store has not acknowledged.
            let _ = shared.send(Input::Event(Incoming {
                event: msg,
                received_ns,
            }));
        }
        Received::Bad { key, error } => shared.rejects.reject(&key, error.kind, &error),
    }
}

/// An event sent by get on `store/events/<node>`: queued like a put, and
/// answered with its StoreAck once committed (or an error reply naming what
/// was wrong).
fn on_event_query(shared: &Shared, clock: &dyn Clock, q: Query) {
    let key = q.key_expr().as_str().to_owned();
    let k = match StoreEventKey::parse(&key) {
        Ok(k) => k,
        Err(e) => {
            shared.rejects.reject(&key, Reject::BadKey, &e);
            return send_error(&q, &err_reply("bad_key", None, e.to_string()));
        }
    };
    let bytes = q
        .payload()
        .map(|p| p.to_bytes().into_owned())
        .unwrap_or_default();
    let event = match ObjectEvent::decode(&bytes, &DecodeCtx::at(clock.now_ns())) {
        Ok(d) => d.msg,
        Err(e) => {
            shared.rejects.reject(&key, e.kind, &e);
            return send_error(
                &q,
                &err_reply("bad_payload", None, format!("ObjectEvent: {e}")),
            );
        }
    };
    if event.node != k.node {
        shared
            .rejects
            .reject(&key, Reject::NodeMismatch, &"the event names another node");
        return send_error(
            &q,
            &err_reply(
                "bad_payload",
                Some("node"),
                format!(
                    "the event is from {}, sent on the key of {}",
                    event.node, k.node
                ),
            ),
        );
    }
    let received_ns = hlc_now_ns(&shared.session);
    if let Some(Input::AckedEvent(_, q)) =
        shared.send(Input::AckedEvent(Incoming { event, received_ns }, q))
    {
        send_error(&q, &unavailable(shared, "the event"));
    }
}

/// The error reply for input the store sheds (`what`: "feedback", "the
/// event"): why it cannot take it now, and to send it again.
fn unavailable(shared: &Shared, what: &str) -> ErrorReply {
    let why = shared
        .write_error
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .clone()
        .unwrap_or_else(|| "its queue is full".into());
    err_reply(
        "unavailable",
        None,
        format!("the store cannot take {what} now ({why}); send it again later"),
    )
}

/// The ingest thread's name.
const INGEST_THREAD: &str = "homeseek-ingest";
/// The publishing thread's name: puts it makes (the announcement of
/// acknowledged feedback) come back to this process's subscriber on it.
const PUBLISH_THREAD: &str = "homeseek-publish";

fn on_feedback_put(shared: &Shared, r: Received<Feedback>) {
    // Our own announcement, delivered inline on the publishing thread: it
    // is already applied.
    if std::thread::current().name() == Some(PUBLISH_THREAD) {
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
            let _ = shared.send(Input::Feedback {
                tag,
                fb: msg,
                received_ns,
                query: None,
            });
        }
        Received::Bad { key, error } => shared.rejects.reject(&key, error.kind, &error),
    }
}

/// Whether the payload names the node its key names; a mismatch is
/// rejected (counted and logged once) as `node_mismatch`.
fn same_node(shared: &Shared, key: &str, key_node: &Id, payload_node: &Id) -> bool {
    if key_node == payload_node {
        return true;
    }
    shared.rejects.reject(
        key,
        Reject::NodeMismatch,
        &format!("payload names node `{payload_node}` but the key names `{key_node}`"),
    );
    false
}

fn on_feedback_ack(shared: &Shared, r: Received<EdgeFeedbackAck>) {
    match r {
        Received::Msg { key, msg, .. } => {
            let k = match EdgeFeedbackAckKey::parse(&key) {
                Ok(k) => k,
                Err(e) => return shared.rejects.reject(&key, Reject::BadKey, &e),
            };
            if !same_node(shared, &key, &k.node, &msg.node) {
                return;
            }
            let Ok(forward_id) = i64::try_from(msg.forward_id) else {
                return shared.rejects.reject(
                    &key,
                    Reject::BadField,
                    &format!("forward_id {} is no outbox id", msg.forward_id),
                );
            };
            // Shed when full: the forward is sent again and acknowledged again.
            let _ = shared.send(Input::FeedbackAcked {
                node: msg.node,
                forward_id,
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
            format!("`{tag}` was not seen in the requested time window"),
        ),
        Miss::NoLocation { taken_ns, invalid } => err_reply(
            "no_location",
            None,
            match (taken_ns, invalid) {
                (Some(t), 0) => format!(
                    "`{tag}` was taken away at {} and not seen since",
                    homeseek_words::utc(t)
                ),
                (Some(t), n) => format!(
                    "`{tag}` was taken away at {} and not seen since; {} marked invalid",
                    homeseek_words::utc(t),
                    homeseek_words::counted(n as u64, "sighting")
                ),
                (None, n) => format!("every sighting of `{tag}` ({n}) was marked invalid"),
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
        // Built under the read lock, sent after it is released: an asker
        // that does not read its replies must not hold up ingest.
        let mut out = Vec::new();
        {
            let core = read_core(&shared.core);
            for tag in core.tags() {
                let reply_key = ObjectKey::new(shared.home.clone(), tag.clone()).to_string();
                let Ok(ke) = KeyExpr::try_from(reply_key.as_str()) else {
                    continue;
                };
                if !ke.intersects(q.key_expr()) {
                    continue;
                }
                if let Ok(loc) = core.answer(tag, p.window) {
                    out.push((reply_key, loc));
                }
            }
        }
        for (reply_key, loc) in &out {
            send_reply(&q, reply_key, loc);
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
            if p.window == TimeWindow::default() {
                if let Some(Some(encoded)) = core.latest_encoded(&tag) {
                    let encoded = encoded.to_vec();
                    drop(core);
                    if let Err(e) = homeseek_zenoh::reply_encoded(&q, encoded) {
                        warn!(key, "reply failed: {e}");
                    }
                    return;
                }
            }
            match core.answer(&tag, p.window) {
                Ok(loc) => {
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
            match core.history(&tag, p.window, p.limit, p.include_invalid) {
                Ok((events, more)) => {
                    let h = History {
                        tag: tag.clone(),
                        events: events.iter().map(|g| core.location_of(g, &tag)).collect(),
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
                    if let Some(Input::Feedback { query: Some(q), .. }) =
                        shared.send(Input::Feedback {
                            tag,
                            fb: d.msg,
                            received_ns,
                            query: Some(q),
                        })
                    {
                        send_error(&q, &unavailable(shared, "feedback"));
                    }
                }
                Err(e) => {
                    shared.rejects.reject(&key, e.kind, &e);
                    send_error(&q, &err_reply("bad_payload", None, e.to_string()));
                }
            }
        }
    }
}

fn publish_loop(session: &Session, rx: Receiver<(String, Vec<u8>)>) {
    while let Ok((key, payload)) = rx.recv() {
        // Low priority, droppable: its own queue in zenoh, apart from the
        // replies (which take their query's blocking congestion control).
        if let Err(e) = session
            .put(&key, payload)
            .encoding(cbor_encoding())
            .congestion_control(CongestionControl::Drop)
            .priority(Priority::DataLow)
            .wait()
        {
            debug!(key, "put failed (it is repeated or only observed): {e}");
        }
    }
}

fn reply_loop(rx: Receiver<Outgoing>) {
    while let Ok(out) = rx.recv() {
        match out {
            Outgoing::Ack(q, key, ack) => send_reply(&q, &key, &ack),
            Outgoing::Stored(q, key, ack) => send_reply(&q, &key, &ack),
            Outgoing::Edited(q, key, done) => send_reply(&q, &key, &done),
            Outgoing::Error(q, e) => send_error(&q, &e),
        }
    }
}

/// Whether shutdown, begun at `since`, has run out of time to write.
fn overdue(since: Option<Instant>) -> bool {
    since.is_some_and(|t| t.elapsed() >= DRAIN_LIMIT)
}

fn ingest_loop(mut store: Store, rx: Receiver<Input>, shared: &Shared, batch_max: usize) {
    let mut batch: Vec<Incoming> = Vec::with_capacity(batch_max);
    let mut next: Option<Input> = None;
    let mut last_resend = Instant::now();
    // When shutdown began, as this thread saw it.
    let mut stopping: Option<Instant> = None;
    loop {
        if stopping.is_none() && shared.stopping.load(Ordering::SeqCst) {
            stopping = Some(Instant::now());
        }
        if overdue(stopping) {
            return give_up(shared, &rx, batch.len() + usize::from(holds_input(&next)));
        }
        let input = match next.take() {
            Some(i) => i,
            None if stopping.is_some() => match rx.try_recv() {
                Ok(i) => i,
                Err(_) => {
                    info!("stopped: everything queued is written");
                    return;
                }
            },
            None => match rx.recv_timeout(RESEND_PERIOD) {
                Ok(i) => i,
                Err(RecvTimeoutError::Timeout) => {
                    resend_unacknowledged(&mut store, shared);
                    last_resend = Instant::now();
                    continue;
                }
                Err(RecvTimeoutError::Disconnected) => return,
            },
        };
        match input {
            first @ (Input::Event(_) | Input::AckedEvent(..)) => {
                // Events sent by get, to answer once their batch is committed.
                let mut waiting: Vec<(Query, Id, u64)> = Vec::new();
                let mut take = |i: Input, batch: &mut Vec<Incoming>| match i {
                    Input::Event(e) => {
                        batch.push(e);
                        None
                    }
                    Input::AckedEvent(e, q) => {
                        waiting.push((q, e.event.node.clone(), e.event.local_id));
                        batch.push(e);
                        None
                    }
                    other => Some(other),
                };
                take(first, &mut batch);
                while batch.len() < batch_max {
                    match rx.try_recv() {
                        Ok(i) => {
                            if let Some(other) = take(i, &mut batch) {
                                next = Some(other);
                                break;
                            }
                        }
                        Err(_) => break,
                    }
                }
                if !write_batch(&mut store, &mut batch, shared, &mut stopping) {
                    // Shutdown came while the database could not be written.
                    return give_up(shared, &rx, batch.len() + usize::from(holds_input(&next)));
                }
                let stamp_ns = hlc_now_ns(&shared.session);
                for (q, node, local_id) in waiting {
                    let key = StoreEventKey::new(shared.home.clone(), node.clone()).to_string();
                    shared.reply_later(Outgoing::Stored(
                        q,
                        key,
                        StoreAck {
                            node,
                            local_ids: vec![local_id],
                            stamp_ns,
                        },
                    ));
                }
            }
            Input::Feedback {
                tag,
                fb,
                received_ns,
                query,
            } => handle_feedback(&mut store, shared, tag, fb, received_ns, query),
            Input::TagEdit {
                edit,
                received_ns,
                query,
            } => handle_tag_edit(&mut store, shared, edit, received_ns, query),
            Input::NodeUp(node) => deliver_pending(&mut store, shared, &node),
            Input::Cloud(s, received_ns) => match store.cloud(&s, received_ns) {
                Ok(applied) => {
                    info!(node = %s.node, local_id = s.local_id, worker = %s.worker, ?applied, "the cloud's answer is stored")
                }
                Err(e) => {
                    error!(node = %s.node, local_id = s.local_id, "the cloud's answer could not be stored: {e}")
                }
            },
            Input::FeedbackAcked { node, forward_id } => {
                let mut ids = vec![forward_id];
                while ids.len() < 4096 {
                    match rx.try_recv() {
                        Ok(Input::FeedbackAcked {
                            node: n,
                            forward_id,
                        }) if n == node => ids.push(forward_id),
                        Ok(other) => {
                            next = Some(other);
                            break;
                        }
                        Err(_) => break,
                    }
                }
                match store.acknowledge(&node, &ids) {
                    Ok(n) => debug!(node = %node, acknowledged = n, "feedback acknowledged"),
                    Err(e) => warn!(
                        node = %node,
                        "recording feedback acknowledgements failed (the forwards are sent again): {e}"
                    ),
                }
                refresh_pending(&store, shared);
            }
            Input::Flush(done) => {
                let _ = done.send(());
            }
            Input::Stop => {
                stopping.get_or_insert_with(Instant::now);
            }
        }
        if stopping.is_none() && last_resend.elapsed() >= RESEND_PERIOD {
            resend_unacknowledged(&mut store, shared);
            last_resend = Instant::now();
        }
    }
}

/// Whether `next` is input to write (not a control message).
fn holds_input(next: &Option<Input>) -> bool {
    matches!(
        next,
        Some(
            Input::Event(_)
                | Input::AckedEvent(..)
                | Input::Feedback { .. }
                | Input::TagEdit { .. }
                | Input::Cloud(..)
        )
    )
}

/// Shutdown could not write everything in time: says how much is lost.
fn give_up(shared: &Shared, rx: &Receiver<Input>, held: usize) {
    let mut lost = held;
    while let Ok(i) = rx.try_recv() {
        if matches!(
            i,
            Input::Event(_)
                | Input::AckedEvent(..)
                | Input::Feedback { .. }
                | Input::TagEdit { .. }
                | Input::Cloud(..)
        ) {
            lost += 1;
        }
    }
    let why = shared
        .write_error
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .clone()
        .unwrap_or_else(|| "time ran out".into());
    error!(
        "stopping: {lost} queued inputs could not be written ({why}); \
         nodes send again what the store has not acknowledged"
    );
}

/// Writes a batch, retrying with backoff while the database cannot be
/// written (reads go on meanwhile; new input is shed once the queue is
/// full). Once shutdown has begun (`stopping`) it keeps trying only until
/// [`DRAIN_LIMIT`]; then it returns false, with the batch kept.
fn write_batch(
    store: &mut Store,
    batch: &mut Vec<Incoming>,
    shared: &Shared,
    stopping: &mut Option<Instant>,
) -> bool {
    let mut delay = Duration::from_millis(50);
    loop {
        match store.ingest(batch) {
            Ok(r) => {
                debug!(
                    created = r.created,
                    merged = r.merged,
                    duplicates = r.duplicates,
                    "batch committed"
                );
                if shared.set_write_error(None).is_some() {
                    shared.shed_logged.store(false, Ordering::SeqCst);
                    info!(db = %shared.db.display(), "the database can be written again; catching up");
                }
                acknowledge_events(shared, batch);
                if let Some((esc, below)) = &shared.escalation {
                    for inc in batch.iter() {
                        esc.offer(&inc.event, *below);
                    }
                }
                batch.clear();
                return true;
            }
            Err(e) => {
                let why = format!(
                    "cannot write {}: {e}; free space on its file system (or fix its permissions): the store retries by itself",
                    shared.db.display()
                );
                if shared.set_write_error(Some(why.clone())).as_deref() != Some(why.as_str()) {
                    error!(
                        held = batch.len(),
                        "{why}; reads go on, new input is shed once {QUEUE_DEPTH} inputs wait"
                    );
                }
                if shared.stopping.load(Ordering::SeqCst) {
                    // Shutdown: retry every 100 ms, for a bounded time.
                    stopping.get_or_insert_with(Instant::now);
                    if overdue(*stopping) {
                        return false;
                    }
                    std::thread::sleep(Duration::from_millis(100));
                    continue;
                }
                let until = Instant::now() + delay;
                while Instant::now() < until && !shared.stopping.load(Ordering::SeqCst) {
                    std::thread::sleep(Duration::from_millis(10));
                }
                delay = (delay * 2).min(RETRY_MAX);
            }
        }
    }
}

/// Tells each node which of its events are now durably committed.
fn acknowledge_events(shared: &Shared, batch: &[Incoming]) {
    let mut by_node: BTreeMap<&Id, Vec<u64>> = BTreeMap::new();
    for inc in batch {
        by_node
            .entry(&inc.event.node)
            .or_default()
            .push(inc.event.local_id);
    }
    let stamp_ns = hlc_now_ns(&shared.session);
    for (node, mut ids) in by_node {
        ids.sort_unstable();
        ids.dedup();
        let key = StoreAckKey::new(shared.home.clone(), node.clone()).to_string();
        for chunk in ids.chunks(MAX_ACK_IDS) {
            let ack = StoreAck {
                node: node.clone(),
                local_ids: chunk.to_vec(),
                stamp_ns,
            };
            if let Err(e) = shared.put_droppable(&key, &ack) {
                debug!(
                    key,
                    "acknowledging events failed (the node sends them again): {e}"
                );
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
            // A sighting the person confirmed, or labelled: its crop is a
            // labelled sample for the cloud's history of the home, wanted
            // on disk before the feedback is acknowledged (feedback sent
            // again after a lost acknowledgement wants it again: kept once).
            if let Some((esc, _)) = &shared.escalation {
                let learnt = match r.feedback.verdict {
                    homeseek_keyexprs::Verdict::Valid => Some(&tag),
                    homeseek_keyexprs::Verdict::Label => r.feedback.label.as_ref(),
                    _ => None,
                };
                if let Some(t) = learnt {
                    let s = &r.feedback.sighting;
                    esc.learn(&s.node, s.local_id, t, received_ns);
                }
            }
            if let Some(q) = query {
                shared.reply_later(Outgoing::Ack(
                    q,
                    key.clone(),
                    FeedbackAck {
                        tag: tag.clone(),
                        event_id: r.event_id,
                        verdict: r.feedback.verdict,
                        stamp_ns: r.feedback.stamp_ns.unwrap_or(received_ns),
                        duplicate: r.duplicate,
                    },
                ));
                if !r.duplicate {
                    // Announce acknowledged feedback as a put too, so recorders
                    // capture it; this store sees it again as a duplicate.
                    if let Err(e) = shared.put_droppable(&key, &r.feedback) {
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
                // What the verdict says of each recogniser's answer.
                if let Some((esc, _)) = &shared.escalation {
                    let s = &r.feedback.sighting;
                    let judged = read_core(&shared.core)
                        .member_of(&s.node, s.local_id)
                        .and_then(|m| {
                            cloud::outcome(m, r.feedback.verdict, &tag, r.feedback.label.as_ref())
                        });
                    if let Some(o) = judged {
                        esc.outcome(o);
                    }
                }
                for ((node, msg), id) in r.forwards.iter().zip(&outcome.outbox_ids) {
                    if online.contains(node) {
                        forward(shared, node, *id, msg);
                    }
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
            match query {
                Some(q) => {
                    shared.reply_later(Outgoing::Error(q, err_reply(code, None, e.to_string())))
                }
                None if shared.rejects.first(&key, Reject::BadField) => {
                    warn!(key, "feedback refused: {e}")
                }
                None => debug!(key, "feedback refused: {e}"),
            }
        }
        Err(e) => {
            error!(key, "feedback could not be written: {e}");
            if let Some(q) = query {
                shared.reply_later(Outgoing::Error(
                    q,
                    err_reply("internal", None, format!("feedback not recorded: {e}")),
                ));
            }
        }
    }
}

/// Records and applies a tag edit, answering its query.
fn handle_tag_edit(store: &mut Store, shared: &Shared, edit: TagEdit, received_ns: u64, q: Query) {
    let key = StoreTagsKey::new(shared.home.clone()).to_string();
    let out = match store.edit_tags(&edit, received_ns) {
        Ok(Ok(events)) => {
            info!(
                op = edit.op.as_str(),
                tag = %edit.tag,
                into = edit.into.as_ref().map(|t| t.to_string()),
                events,
                "tag edit recorded"
            );
            Outgoing::Edited(q, key, TagEdited { edit, events })
        }
        Ok(Err(e)) => {
            let code = match e {
                TagEditError::UnknownTag(..) => "unknown_tag",
                TagEditError::IntoKnown(_) | TagEditError::IntoUnknown(_) => "bad_payload",
            };
            Outgoing::Error(
                q,
                err_reply(
                    code,
                    Some("into").filter(|_| code != "unknown_tag"),
                    e.to_string(),
                ),
            )
        }
        Err(e) => {
            error!(key, "tag edit could not be written: {e}");
            Outgoing::Error(
                q,
                err_reply("internal", None, format!("tag edit not recorded: {e}")),
            )
        }
    };
    shared.reply_later(out);
}

/// Answers `store/tags`: decodes the TagEdit and queues it for the ingest
/// thread, which writes it in order with the sightings.
fn on_tags_query(shared: &Shared, clock: &dyn Clock, q: Query) {
    let Some(payload) = q.payload() else {
        return send_error(
            &q,
            &err_reply(
                "bad_payload",
                None,
                "a tag edit must carry the TagEdit message as its payload",
            ),
        );
    };
    let key = q.key_expr().as_str().to_owned();
    match TagEdit::decode(&payload.to_bytes(), &DecodeCtx::at(clock.now_ns())) {
        Ok(d) => {
            let received_ns = hlc_now_ns(&shared.session);
            if let Some(Input::TagEdit { query, .. }) = shared.send(Input::TagEdit {
                edit: d.msg,
                received_ns,
                query: q,
            }) {
                send_error(
                    &query,
                    &err_reply(
                        "unavailable",
                        None,
                        "the store cannot take the edit now; send it again later",
                    ),
                );
            }
        }
        Err(e) => {
            shared.rejects.reject(&key, e.kind, &e);
            send_error(
                &q,
                &err_reply("bad_payload", e.field.as_deref(), e.to_string()),
            );
        }
    }
}

/// Sends one forward; it stays in the outbox until the node acknowledges it.
fn forward(shared: &Shared, node: &Id, outbox_id: i64, msg: &EdgeFeedback) -> bool {
    let k = EdgeFeedbackKey::new(shared.home.clone(), node.clone()).to_string();
    let mut msg = msg.clone();
    msg.forward_id = u64::try_from(outbox_id).ok();
    match shared.put_droppable(&k, &msg) {
        Ok(()) => true,
        Err(e) => {
            warn!(
                key = k,
                "forwarding feedback failed (it is sent again): {e}"
            );
            false
        }
    }
}

fn refresh_pending(store: &Store, shared: &Shared) {
    if let Ok(n) = store.pending_count() {
        shared.pending_feedback.store(n, Ordering::Relaxed);
    }
}

/// Sends again what online nodes have not acknowledged.
fn resend_unacknowledged(store: &mut Store, shared: &Shared) {
    if shared.pending_feedback.load(Ordering::Relaxed) == 0 {
        return;
    }
    let online: Vec<Id> = shared
        .online
        .lock()
        .unwrap_or_else(|p| p.into_inner())
        .iter()
        .cloned()
        .collect();
    for node in online {
        deliver_pending(store, shared, &node);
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
    let mut sent = 0;
    for (id, msg) in pending.iter().take(RESEND_MAX) {
        if !forward(shared, node, *id, msg) {
            break;
        }
        sent += 1;
    }
    debug!(node = %node, sent, "sent the feedback the node has not acknowledged");
    refresh_pending(store, shared);
}

/// The key of the gateway's stats queryable.
pub fn stats_key(home: &Id) -> String {
    StoreStatsKey::new(home.clone()).to_string()
}
