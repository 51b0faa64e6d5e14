//! Typed zenoh access to the homeseek key space.
//!
//! Nodes publish, subscribe to and query wire messages through these helpers
//! and never touch raw bytes: payloads are encoded and decoded with the
//! message's own codec (`homeseek-keyexprs`), rejected payloads come back as
//! [`Received::Bad`] with the reason, and queryable errors come back as
//! [`QueryError::Remote`] carrying the store's [`ErrorReply`].

#![warn(missing_docs)]

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use homeseek_keyexprs::{Clock, DecodeCtx, ErrorReply, Message, WireError};
use thiserror::Error;
use zenoh::bytes::Encoding;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::qos::CongestionControl;
use zenoh::query::{ConsolidationMode, Query, QueryTarget};
use zenoh::sample::SampleKind;
use zenoh::{Config, Session, Wait};

pub use zenoh;

pub mod client;
pub mod endpoint;

/// The zenoh encoding of every homeseek payload.
pub fn cbor_encoding() -> Encoding {
    Encoding::APPLICATION_CBOR
}

/// A zenoh failure.
#[derive(Debug, Error)]
pub enum Error {
    /// The configuration was refused.
    #[error("zenoh configuration: {0}")]
    Config(String),
    /// A zenoh operation failed.
    #[error("zenoh: {0}")]
    Zenoh(String),
}

/// Free space for an unprivileged writer on the disk holding `path` (or its
/// folder, while the file does not exist yet), bytes; `None` when the
/// system cannot say.
pub fn disk_free_bytes(path: &std::path::Path) -> Option<u64> {
    let at = if path.exists() {
        path
    } else {
        path.parent().filter(|p| !p.as_os_str().is_empty())?
    };
    let st = rustix::fs::statvfs(at).ok()?;
    Some(st.f_bavail.saturating_mul(st.f_frsize))
}

/// Wraps any zenoh failure.
pub fn zerr(e: impl std::fmt::Display) -> Error {
    Error::Zenoh(e.to_string())
}

/// Where a peer listens when nothing says: this machine only, any free port.
const LOOPBACK_ANY_PORT: &str = r#"["tcp/127.0.0.1:0"]"#;

/// The zenoh mode of a session.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Mode {
    /// A peer (the default; no router needed).
    #[default]
    Peer,
    /// A client of a router.
    Client,
    /// A router.
    Router,
}

impl Mode {
    fn as_str(self) -> &'static str {
        match self {
            Mode::Peer => "peer",
            Mode::Client => "client",
            Mode::Router => "router",
        }
    }
}

/// How to open a session.
#[derive(Debug, Clone, Default)]
pub struct SessionOptions {
    /// A zenoh JSON5 config file, applied first.
    pub config_file: Option<PathBuf>,
    /// Mode; `None` keeps the file's (or zenoh's default, peer).
    pub mode: Option<Mode>,
    /// Endpoints to listen on (`tcp/127.0.0.1:7447`); none, without a
    /// config file, means loopback only for a peer (any free port) and
    /// nowhere for a client.
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
    /// Disable multicast scouting (always in tests).
    pub no_multicast: bool,
}

impl SessionOptions {
    /// A loopback peer: listens on `listen`, connects to `connect`, no multicast.
    pub fn loopback(listen: &[String], connect: &[String]) -> Self {
        Self {
            config_file: None,
            mode: Some(Mode::Peer),
            listen: listen.to_vec(),
            connect: connect.to_vec(),
            no_multicast: true,
        }
    }

    /// Builds the zenoh configuration. Timestamping is always on: the store
    /// and the recorder use HLC stamps.
    pub fn config(&self) -> Result<Config, Error> {
        let mut c = match &self.config_file {
            Some(p) => {
                Config::from_file(p).map_err(|e| Error::Config(format!("{}: {e}", p.display())))?
            }
            None => Config::default(),
        };
        let mut set = |k: &str, v: String| {
            c.insert_json5(k, &v)
                .map_err(|e| Error::Config(format!("{k} = {v}: {e}")))
        };
        if let Some(m) = self.mode {
            set("mode", format!("\"{}\"", m.as_str()))?;
        }
        let list = |v: &[String]| -> Result<String, Error> {
            let quoted: Vec<String> = v
                .iter()
                .map(|e| {
                    if e.contains('"') || e.contains('\\') {
                        Err(Error::Config(format!(
                            "endpoint `{e}` has a quote or backslash"
                        )))
                    } else {
                        Ok(format!("\"{e}\""))
                    }
                })
                .collect::<Result<_, _>>()?;
            Ok(format!("[{}]", quoted.join(",")))
        };
        if !self.listen.is_empty() {
            set("listen/endpoints", list(&self.listen)?)?;
        } else if self.config_file.is_none() {
            // zenoh's own default listens on every interface (`tcp/[::]:0`
            // for a peer). A homeseek peer must listen for its neighbours'
            // mesh links, but only on this machine unless asked; a client
            // listens nowhere.
            let local = match self.mode {
                Some(Mode::Client) => "[]",
                _ => LOOPBACK_ANY_PORT,
            };
            set("listen/endpoints", local.into())?;
        }
        if !self.connect.is_empty() {
            set("connect/endpoints", list(&self.connect)?)?;
        }
        if self.no_multicast {
            set("scouting/multicast/enabled", "false".into())?;
        }
        set("timestamping/enabled", "true".into())?;
        Ok(c)
    }

    /// Opens the session.
    pub async fn open(&self) -> Result<Session, Error> {
        zenoh::open(self.config()?).await.map_err(zerr)
    }

    /// Opens the session from synchronous code.
    pub fn open_wait(&self) -> Result<Session, Error> {
        zenoh::open(self.config()?).wait().map_err(zerr)
    }
}

/// The session's HLC time, UNIX ns.
pub fn hlc_now_ns(session: &Session) -> u64 {
    session.new_timestamp().get_time().as_nanos()
}

/// Publishes a message with blocking congestion control (never dropped).
pub async fn publish<M: Message>(session: &Session, key: &str, msg: &M) -> Result<(), Error> {
    session
        .put(key, msg.encode())
        .encoding(cbor_encoding())
        .congestion_control(CongestionControl::Block)
        .await
        .map_err(zerr)
}

/// Publishes from synchronous code.
pub fn publish_wait<M: Message>(session: &Session, key: &str, msg: &M) -> Result<(), Error> {
    session
        .put(key, msg.encode())
        .encoding(cbor_encoding())
        .congestion_control(CongestionControl::Block)
        .wait()
        .map_err(zerr)
}

/// A sample received by [`subscribe`].
#[derive(Debug)]
pub enum Received<M> {
    /// A valid message.
    Msg {
        /// The sample's key.
        key: String,
        /// The message.
        msg: M,
        /// Fields this version does not know.
        unknown_fields: Vec<String>,
        /// The sample's HLC timestamp, UNIX ns, where it carried one.
        stamp_ns: Option<u64>,
    },
    /// A payload that failed validation.
    Bad {
        /// The sample's key.
        key: String,
        /// Why.
        error: WireError,
    },
}

/// The callback that decodes each put as `M` against `clock` for `on`.
fn decoding<M, F>(clock: Arc<dyn Clock>, on: F) -> impl Fn(zenoh::sample::Sample) + Send + Sync
where
    M: Message + Send + 'static,
    F: Fn(Received<M>) + Send + Sync + 'static,
{
    move |sample| {
        if sample.kind() != SampleKind::Put {
            return;
        }
        let key = sample.key_expr().as_str().to_owned();
        let bytes = sample.payload().to_bytes();
        let stamp_ns = sample.timestamp().map(|t| t.get_time().as_nanos());
        on(match M::decode(&bytes, &DecodeCtx::at(clock.now_ns())) {
            Ok(d) => Received::Msg {
                key,
                msg: d.msg,
                unknown_fields: d.unknown_fields,
                stamp_ns,
            },
            Err(error) => Received::Bad { key, error },
        })
    }
}

/// Subscribes to `key`, decoding each put as `M` against `clock`.
pub async fn subscribe<M, F>(
    session: &Session,
    key: &str,
    clock: Arc<dyn Clock>,
    on: F,
) -> Result<Subscriber<()>, Error>
where
    M: Message + Send + 'static,
    F: Fn(Received<M>) + Send + Sync + 'static,
{
    session
        .declare_subscriber(key.to_owned())
        .callback(decoding(clock, on))
        .await
        .map_err(zerr)
}

/// [`subscribe`] for a thread outside the async runtime.
pub fn subscribe_wait<M, F>(
    session: &Session,
    key: &str,
    clock: Arc<dyn Clock>,
    on: F,
) -> Result<Subscriber<()>, Error>
where
    M: Message + Send + 'static,
    F: Fn(Received<M>) + Send + Sync + 'static,
{
    session
        .declare_subscriber(key.to_owned())
        .callback(decoding(clock, on))
        .wait()
        .map_err(zerr)
}

/// Why a query got no usable answer.
#[derive(Debug, Error)]
pub enum QueryError {
    /// zenoh failed.
    #[error(transparent)]
    Zenoh(#[from] Error),
    /// The queryable answered with an error.
    #[error("{0}")]
    Remote(ErrorReply),
    /// The answer did not decode.
    #[error("bad reply on {key}: {error}")]
    BadReply {
        /// Reply key.
        key: String,
        /// Why.
        error: WireError,
    },
    /// Nobody answered in time.
    #[error("no reply to {0} (is a homeseek gateway running and reachable?)")]
    NoReply(String),
}

/// Every reply of a get, each its key and message or why it is not one.
pub type Replies<M> = Vec<Result<(String, M), QueryError>>;

/// An error reply to a get on `selector`, as the queryable said it.
fn remote_error(selector: &str, payload: &[u8]) -> QueryError {
    match ErrorReply::decode_reply(payload, &DecodeCtx::trusting()) {
        Ok(d) => QueryError::Remote(d.msg),
        Err(error) => QueryError::BadReply {
            key: selector.to_owned(),
            error,
        },
    }
}

/// Sends a get (with an optional payload) and returns every reply's raw payload.
pub async fn query_raw(
    session: &Session,
    selector: &str,
    payload: Option<Vec<u8>>,
    timeout: Duration,
) -> Result<Vec<Result<(String, Vec<u8>), QueryError>>, Error> {
    let mut get = session
        .get(selector)
        .target(QueryTarget::BestMatching)
        .consolidation(ConsolidationMode::None)
        .timeout(timeout);
    if let Some(p) = payload {
        get = get.payload(p).encoding(cbor_encoding());
    }
    let replies = get.await.map_err(zerr)?;
    let mut out = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        out.push(match reply.result() {
            Ok(sample) => Ok((
                sample.key_expr().as_str().to_owned(),
                sample.payload().to_bytes().into_owned(),
            )),
            Err(err) => Err(remote_error(selector, &err.payload().to_bytes())),
        });
    }
    Ok(out)
}

/// Sends a get (with an optional message as payload) and decodes every reply as `M`.
pub async fn query<M: Message>(
    session: &Session,
    selector: &str,
    payload: Option<Vec<u8>>,
    timeout: Duration,
) -> Result<Replies<M>, Error> {
    Ok(query_raw(session, selector, payload, timeout)
        .await?
        .into_iter()
        .map(|r| {
            r.and_then(|(key, bytes)| {
                M::decode_reply(&bytes, &DecodeCtx::trusting())
                    .map(|d| (key.clone(), d.msg))
                    .map_err(|error| QueryError::BadReply { key, error })
            })
        })
        .collect())
}

/// Sends a get from synchronous code (with an optional payload); its replies.
fn get_wait(
    session: &Session,
    selector: &str,
    payload: Option<Vec<u8>>,
    timeout: Duration,
) -> Result<zenoh::handlers::FifoChannelHandler<zenoh::query::Reply>, Error> {
    let mut get = session
        .get(selector)
        .target(QueryTarget::BestMatching)
        .consolidation(ConsolidationMode::None)
        .timeout(timeout);
    if let Some(p) = payload {
        get = get.payload(p).encoding(cbor_encoding());
    }
    get.wait().map_err(zerr)
}

/// One reply to a get on `selector`, decoded as `M` with its key, or why not.
fn decoded<M: Message>(
    selector: &str,
    reply: &zenoh::query::Reply,
) -> Result<(String, M), QueryError> {
    match reply.result() {
        Ok(sample) => {
            let key = sample.key_expr().as_str().to_owned();
            M::decode_reply(&sample.payload().to_bytes(), &DecodeCtx::trusting())
                .map(|d| (key.clone(), d.msg))
                .map_err(|error| QueryError::BadReply { key, error })
        }
        Err(err) => Err(remote_error(selector, &err.payload().to_bytes())),
    }
}

/// [`query`] for a thread outside the async runtime: blocks until every
/// queryable has answered or the timeout, and decodes each reply as `M`.
pub fn query_wait<M: Message>(
    session: &Session,
    selector: &str,
    payload: Option<Vec<u8>>,
    timeout: Duration,
) -> Result<Replies<M>, Error> {
    let replies = get_wait(session, selector, payload, timeout)?;
    let mut out = Vec::new();
    while let Ok(reply) = replies.recv() {
        out.push(decoded(selector, &reply));
    }
    Ok(out)
}

/// [`query_one`] for a thread outside the async runtime: blocks until the
/// reply or the timeout.
pub fn query_one_wait<M: Message>(
    session: &Session,
    selector: &str,
    payload: Option<Vec<u8>>,
    timeout: Duration,
) -> Result<M, QueryError> {
    let replies = get_wait(session, selector, payload, timeout)?;
    let reply = replies
        .recv()
        .map_err(|_| QueryError::NoReply(selector.to_owned()))?;
    decoded(selector, &reply).map(|(_, m)| m)
}

/// A query expecting exactly one answer.
pub async fn query_one<M: Message>(
    session: &Session,
    selector: &str,
    payload: Option<Vec<u8>>,
    timeout: Duration,
) -> Result<M, QueryError> {
    let mut replies = query::<M>(session, selector, payload, timeout).await?;
    if replies.is_empty() {
        return Err(QueryError::NoReply(selector.to_owned()));
    }
    replies.swap_remove(0).map(|(_, m)| m)
}

/// Replies to a query with a message on `key`.
pub fn reply<M: Message>(query: &Query, key: &str, msg: &M) -> Result<(), Error> {
    query
        .reply(key.to_owned(), msg.encode())
        .encoding(cbor_encoding())
        .wait()
        .map_err(zerr)
}

/// Replies on the query's own (concrete) key with an already encoded message.
pub fn reply_encoded(query: &Query, encoded: Vec<u8>) -> Result<(), Error> {
    query
        .reply(query.key_expr().clone(), encoded)
        .encoding(cbor_encoding())
        .wait()
        .map_err(zerr)
}

/// Replies to a query with an error.
pub fn reply_error(query: &Query, err: &ErrorReply) -> Result<(), Error> {
    query
        .reply_err(err.encode())
        .encoding(cbor_encoding())
        .wait()
        .map_err(zerr)
}

/// Declares this process's liveliness token.
pub async fn declare_alive(session: &Session, key: &str) -> Result<LivelinessToken, Error> {
    session
        .liveliness()
        .declare_token(key.to_owned())
        .await
        .map_err(zerr)
}

/// Keys of the liveliness tokens alive under `key_expr` now.
pub async fn alive(
    session: &Session,
    key_expr: &str,
    timeout: Duration,
) -> Result<Vec<String>, Error> {
    let replies = session
        .liveliness()
        .get(key_expr)
        .timeout(timeout)
        .await
        .map_err(zerr)?;
    let mut out = Vec::new();
    while let Ok(reply) = replies.recv_async().await {
        if let Ok(sample) = reply.result() {
            out.push(sample.key_expr().as_str().to_owned());
        }
    }
    out.sort();
    out.dedup();
    Ok(out)
}

/// Like [`alive`], for a session that may have just opened and not yet
/// heard of every remote token: asks again every 200 ms until the answer is
/// not empty and has stopped growing, or `timeout` has passed.
pub async fn alive_settled(
    session: &Session,
    key_expr: &str,
    timeout: Duration,
) -> Result<Vec<String>, Error> {
    let until = tokio::time::Instant::now() + timeout;
    let mut last = alive(session, key_expr, timeout).await?;
    loop {
        if tokio::time::Instant::now() >= until {
            return Ok(last);
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
        let now = alive(session, key_expr, timeout).await?;
        if !now.is_empty() && now == last {
            return Ok(now);
        }
        last = now;
    }
}

/// Waits until some liveliness token matches `key_expr` (asking every
/// 100 ms or so); `false` when none has within `within`.
pub async fn wait_alive(
    session: &Session,
    key_expr: &str,
    within: Duration,
) -> Result<bool, Error> {
    let until = tokio::time::Instant::now() + within;
    loop {
        let left = until.saturating_duration_since(tokio::time::Instant::now());
        let ask = left
            .min(Duration::from_millis(500))
            .max(Duration::from_millis(50));
        if !alive(session, key_expr, ask).await?.is_empty() {
            return Ok(true);
        }
        if tokio::time::Instant::now() >= until {
            return Ok(false);
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Whether the session has a link to any other zenoh node.
pub async fn connected(session: &Session) -> bool {
    let info = session.info();
    info.routers_zid().await.next().is_some() || info.peers_zid().await.next().is_some()
}
