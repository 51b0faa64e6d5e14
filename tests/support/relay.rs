//! A relay between zenoh namespaces, the faulty link of the team tests.
//!
//! A process run with zenoh's `namespace` set to `na` speaks every key
//! under `na/`: it hears only what is put there, and nobody else hears it.
//! The relay is one test-side session that joins such namespaces to the
//! home's main key space (and to each other): it forwards puts and
//! deletes, answers queries by asking the other sides, and mirrors
//! liveliness tokens, so each namespaced process works as if it were in
//! the home — but every put between two sides goes through a [`Policy`]
//! that may drop it, copy it, or delay each copy (delays reorder). Queries
//! and tokens always pass: a partition made with it is one of the session's
//! messages, with both sides still talking to the rest of the home.

use std::collections::{BTreeMap, BTreeSet};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use zenoh::bytes::{Encoding, ZBytes};
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::Subscriber;
use zenoh::qos::CongestionControl;
use zenoh::query::{ConsolidationMode, Queryable};
use zenoh::sample::{Locality, SampleKind};
use zenoh::Session;

/// The key space every homeseek key lies in.
const ROOT: &str = "homeseek";

/// A side of the relay: the home's own key space, or a namespace.
#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
pub enum Side {
    /// Keys as they are.
    Main,
    /// Keys under `<namespace>/`.
    Ns(String),
}

impl Side {
    fn full(&self, key: &str) -> String {
        match self {
            Side::Main => key.to_owned(),
            Side::Ns(n) => format!("{n}/{key}"),
        }
    }

    fn strip<'k>(&self, key: &'k str) -> &'k str {
        match self {
            Side::Main => key,
            Side::Ns(n) => key
                .strip_prefix(n.as_str())
                .and_then(|k| k.strip_prefix('/'))
                .unwrap_or(key),
        }
    }
}

/// One put crossing the relay (its key as the home names it).
pub struct Hop<'a> {
    pub from: &'a Side,
    pub to: &'a Side,
    pub key: &'a str,
}

/// What becomes of a put: the delay of each copy delivered (none: dropped).
pub type Policy = Box<dyn FnMut(&Hop) -> Vec<Duration> + Send>;

/// Every put passes once, at once.
pub fn pass() -> Policy {
    Box::new(|_| vec![Duration::ZERO])
}

/// What the relay did to the puts between two namespaces.
#[derive(Debug, Clone, Default)]
pub struct RelayStats {
    /// Copies delivered.
    pub delivered: u64,
    /// Puts dropped.
    pub dropped: u64,
    /// Copies beyond the first.
    pub duplicated: u64,
    /// Copies delivered after one sent later on the same hop.
    pub reordered: u64,
}

struct Job {
    to: Side,
    from: Side,
    key: String,
    payload: ZBytes,
    encoding: Encoding,
    kind: SampleKind,
    delay: Duration,
    /// Its order among the puts of its hop.
    index: u64,
}

type Hops = BTreeMap<(Side, Side), (u64, u64)>;

/// The running relay; dropping it stops it.
pub struct Relay {
    policy: Arc<Mutex<Policy>>,
    stats: Arc<Mutex<RelayStats>>,
    _subs: Vec<Subscriber<()>>,
    _queryables: Vec<Queryable<()>>,
    _tokens: Arc<Mutex<BTreeMap<String, LivelinessToken>>>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

impl Drop for Relay {
    fn drop(&mut self) {
        for t in &self.tasks {
            t.abort();
        }
    }
}

impl Relay {
    /// A relay on `session` joining the main key space and `namespaces`.
    pub async fn start(session: &Session, namespaces: &[&str], policy: Policy) -> Relay {
        // zenoh's callbacks run on its own threads: work goes to the test's runtime.
        let rt = tokio::runtime::Handle::current();
        let mut sides = vec![Side::Main];
        sides.extend(namespaces.iter().map(|n| Side::Ns((*n).to_owned())));
        let policy = Arc::new(Mutex::new(policy));
        let stats = Arc::new(Mutex::new(RelayStats::default()));
        let hops: Arc<Mutex<Hops>> = Arc::default();
        let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<Job>();
        let mut tasks = Vec::new();
        // Puts, in order unless delayed.
        {
            let (s, stats, hops) = (session.clone(), stats.clone(), hops.clone());
            tasks.push(tokio::spawn(async move {
                while let Some(job) = rx.recv().await {
                    if job.delay.is_zero() {
                        deliver(&s, job, &stats, &hops).await;
                    } else {
                        let (s, stats, hops) = (s.clone(), stats.clone(), hops.clone());
                        tokio::spawn(async move {
                            tokio::time::sleep(job.delay).await;
                            deliver(&s, job, &stats, &hops).await;
                        });
                    }
                }
            }));
        }
        let mut subs = Vec::new();
        for from in &sides {
            let (tx, sides, from2) = (tx.clone(), sides.clone(), from.clone());
            let (policy, stats, hops) = (policy.clone(), stats.clone(), hops.clone());
            let sub = session
                .declare_subscriber(from.full(&format!("{ROOT}/**")))
                .allowed_origin(Locality::Remote)
                .callback(move |sample| {
                    let key = from2.strip(sample.key_expr().as_str()).to_owned();
                    for to in sides.iter().filter(|t| **t != from2) {
                        let delays = if from2 == Side::Main || *to == Side::Main {
                            vec![Duration::ZERO]
                        } else {
                            let mut p = policy.lock().unwrap();
                            (p)(&Hop {
                                from: &from2,
                                to,
                                key: &key,
                            })
                        };
                        let index = {
                            let mut h = hops.lock().unwrap();
                            let e = h.entry((from2.clone(), to.clone())).or_default();
                            e.0 += 1;
                            e.0
                        };
                        if delays.is_empty() && *to != Side::Main && from2 != Side::Main {
                            stats.lock().unwrap().dropped += 1;
                        }
                        if delays.len() > 1 {
                            stats.lock().unwrap().duplicated += delays.len() as u64 - 1;
                        }
                        for delay in delays {
                            let _ = tx.send(Job {
                                to: to.clone(),
                                from: from2.clone(),
                                key: key.clone(),
                                payload: sample.payload().clone(),
                                encoding: sample.encoding().clone(),
                                kind: sample.kind(),
                                delay,
                                index,
                            });
                        }
                    }
                })
                .await
                .unwrap();
            subs.push(sub);
        }
        // Queries: asked of every other side, their replies passed back.
        let mut queryables = Vec::new();
        for from in &sides {
            let (s, sides, from2, rt) = (session.clone(), sides.clone(), from.clone(), rt.clone());
            let q = session
                .declare_queryable(from.full(&format!("{ROOT}/**")))
                .allowed_origin(Locality::Remote)
                .callback(move |query| {
                    let (s, sides, from) = (s.clone(), sides.clone(), from2.clone());
                    rt.spawn(async move {
                        let key = from.strip(query.key_expr().as_str()).to_owned();
                        let params = query.parameters().to_string();
                        for to in sides.iter().filter(|t| **t != from) {
                            let mut selector = to.full(&key);
                            if !params.is_empty() {
                                selector = format!("{selector}?{params}");
                            }
                            let mut get = s
                                .get(selector)
                                .allowed_destination(Locality::Remote)
                                .consolidation(ConsolidationMode::None)
                                .timeout(Duration::from_secs(10));
                            if let Some(p) = query.payload() {
                                get = get.payload(p.clone());
                            }
                            if let Some(e) = query.encoding() {
                                get = get.encoding(e.clone());
                            }
                            let Ok(replies) = get.await else { continue };
                            while let Ok(reply) = replies.recv_async().await {
                                match reply.result() {
                                    Ok(sample) => {
                                        let k = from.full(to.strip(sample.key_expr().as_str()));
                                        let _ = query
                                            .reply(k, sample.payload().clone())
                                            .encoding(sample.encoding().clone())
                                            .await;
                                    }
                                    Err(e) => {
                                        let _ = query
                                            .reply_err(e.payload().clone())
                                            .encoding(e.encoding().clone())
                                            .await;
                                    }
                                }
                            }
                        }
                    });
                })
                .await
                .unwrap();
            queryables.push(q);
        }
        // Tokens, mirrored on every other side (its own mirrors skipped).
        let tokens: Arc<Mutex<BTreeMap<String, LivelinessToken>>> = Arc::default();
        let mine: Arc<Mutex<BTreeSet<String>>> = Arc::default();
        let (ltx, mut lrx) = tokio::sync::mpsc::unbounded_channel::<(Side, String, SampleKind)>();
        {
            let (s, sides, tokens, mine) =
                (session.clone(), sides.clone(), tokens.clone(), mine.clone());
            tasks.push(tokio::spawn(async move {
                while let Some((from, key, kind)) = lrx.recv().await {
                    for to in sides.iter().filter(|t| **t != from) {
                        let full = to.full(&key);
                        match kind {
                            SampleKind::Put => {
                                if tokens.lock().unwrap().contains_key(&full) {
                                    continue;
                                }
                                mine.lock().unwrap().insert(full.clone());
                                if let Ok(t) = s.liveliness().declare_token(full.clone()).await {
                                    tokens.lock().unwrap().insert(full, t);
                                }
                            }
                            SampleKind::Delete => {
                                tokens.lock().unwrap().remove(&full);
                                mine.lock().unwrap().remove(&full);
                            }
                        }
                    }
                }
            }));
        }
        for from in &sides {
            let (ltx, from2, mine) = (ltx.clone(), from.clone(), mine.clone());
            let sub = session
                .liveliness()
                .declare_subscriber(from.full(&format!("{ROOT}/**")))
                .history(true)
                .callback(move |sample| {
                    let full = sample.key_expr().as_str();
                    if mine.lock().unwrap().contains(full) {
                        return;
                    }
                    let _ = ltx.send((from2.clone(), from2.strip(full).to_owned(), sample.kind()));
                })
                .await
                .unwrap();
            subs.push(sub);
        }
        Relay {
            policy,
            stats,
            _subs: subs,
            _queryables: queryables,
            _tokens: tokens,
            tasks,
        }
    }

    /// From now on, puts between namespaces go by `policy`.
    pub fn set_policy(&self, policy: Policy) {
        *self.policy.lock().unwrap() = policy;
    }

    /// What it did so far.
    pub fn stats(&self) -> RelayStats {
        self.stats.lock().unwrap().clone()
    }
}

async fn deliver(s: &Session, job: Job, stats: &Mutex<RelayStats>, hops: &Mutex<Hops>) {
    let key = job.to.full(&job.key);
    let _ = match job.kind {
        SampleKind::Put => {
            s.put(key, job.payload)
                .encoding(job.encoding)
                .congestion_control(CongestionControl::Block)
                .await
        }
        SampleKind::Delete => s.delete(key).await,
    };
    if job.from != Side::Main && job.to != Side::Main {
        let mut st = stats.lock().unwrap();
        st.delivered += 1;
        let mut h = hops.lock().unwrap();
        let e = h.entry((job.from, job.to)).or_default();
        if job.index < e.1 {
            st.reordered += 1;
        }
        e.1 = e.1.max(job.index);
    }
}
