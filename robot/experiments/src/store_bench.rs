//! `homeseek experiments store-bench` measures the store against the transport floor: it starts a
//! `homeseek gateway` and a bare zenoh queryable (`homeseek-bare-queryable`) (answering from memory with a
//! reply of the same size) as separate processes on loopback, ingests events
//! with blocking congestion control and counts every one back, then measures
//! `get` latency and throughput, sequential and with concurrent clients,
//! interleaving store and bare queries so both see the same machine noise.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crate::error::{refuse, During, Error, Result};
use clap::Args;
use homeseek_keyexprs::keys::{
    gateway_role, EdgeEventKey, NodesOfRole, ObjectFeedbackKey, ObjectKey, StoreStatsKey,
};
use homeseek_keyexprs::{Clock, SystemClock};
use homeseek_keyexprs::{
    EventKind, Feedback, FeedbackAck, Id, Message, ObjectEvent, Roo, Sighting, Source, StoreStats,
    Tag, TagScore, Verdict,
};
use homeseek_zenoh::{query_one, query_raw, SessionOptions};
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::Serialize;
use zenoh::qos::CongestionControl;

/// The two programs the benchmark starts: the store under test (a binary
/// with the `homeseek gateway` command) and the transport floor (the
/// `homeseek-bare-queryable` binary of this crate).
#[derive(Debug, Clone)]
pub struct Programs {
    /// A binary that runs `gateway --db PATH` (the `homeseek` command line).
    pub gateway: PathBuf,
    /// The bare queryable, [`BARE_QUERYABLE`].
    pub bare: PathBuf,
}

/// The name of the transport floor's binary.
pub const BARE_QUERYABLE: &str = "homeseek-bare-queryable";

/// The command that builds the bare queryable, for error messages.
pub const BUILD_BARE_QUERYABLE: &str =
    "cargo build -p homeseek-experiments --bin homeseek-bare-queryable";

impl Programs {
    /// The store under test is `gateway`; the bare queryable is `bare` when
    /// given, else the binary of that name next to `gateway`. Refused, with
    /// the command that builds it, when it is not there.
    pub fn beside(gateway: PathBuf, bare: Option<PathBuf>) -> Result<Self> {
        let bare = match bare {
            Some(p) => p,
            None => gateway
                .parent()
                .map(|d| d.join(format!("{BARE_QUERYABLE}{}", std::env::consts::EXE_SUFFIX)))
                .during(|| format!("{} has no directory", gateway.display()))?,
        };
        if !bare.is_file() {
            refuse!(
                "store-bench needs the bare queryable {}, which is not there: build it with `{BUILD_BARE_QUERYABLE}` (or give its path with --bare-queryable)",
                bare.display()
            );
        }
        Ok(Self { gateway, bare })
    }
}

/// `homeseek experiments store-bench`
#[derive(Debug, Args)]
pub struct StoreBenchArgs {
    /// Events to ingest.
    #[arg(long, default_value_t = 1_000_000)]
    pub events: u64,
    /// Distinct tags.
    #[arg(long, default_value_t = 1000)]
    pub tags: u64,
    /// Edge nodes publishing.
    #[arg(long, default_value_t = 50)]
    pub nodes: u64,
    /// Gets per measurement (sequential; the concurrent run makes the same number).
    #[arg(long, default_value_t = 20_000)]
    pub queries: u64,
    /// Concurrent clients.
    #[arg(long, default_value_t = 16)]
    pub clients: u64,
    /// Seed of the event positions and query order.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Keep the store here (default: a temporary file, removed after).
    #[arg(long)]
    pub db: Option<PathBuf>,
    /// Write the results as JSON here.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The bare queryable to measure against (default: `homeseek-bare-queryable`
    /// next to this executable).
    #[arg(long, value_name = "PATH")]
    pub bare_queryable: Option<PathBuf>,
    /// The events: `simple` (one tag each, one node each) or `realistic`
    /// (1–3 tags, a third seen by two nodes at once and merged, one in 20
    /// a take, feedback on one in 1000).
    #[arg(long, default_value = "simple", value_parser = ["simple", "realistic"])]
    pub mix: String,
}

/// The gateway's memory, read from `/proc/<pid>/status` (Linux).
#[derive(Debug, Serialize, Clone, Copy, Default)]
pub struct Memory {
    /// Peak resident set (VmHWM) after ingest, bytes.
    pub peak_after_ingest_bytes: u64,
    /// Peak resident set (VmHWM) at the end (after the gets), bytes.
    pub peak_bytes: u64,
    /// Resident set (VmRSS) at the end, bytes.
    pub rss_bytes: u64,
    /// `peak_bytes` over the sightings stored.
    pub peak_per_sighting_bytes: f64,
}

/// A field of `/proc/<pid>/status` in bytes (`VmHWM:  123 kB`).
fn proc_status_bytes(pid: u32, field: &str) -> Option<u64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = text.lines().find(|l| l.starts_with(field))?;
    let kb: u64 = line[field.len()..]
        .trim()
        .trim_end_matches("kB")
        .trim()
        .parse()
        .ok()?;
    Some(kb * 1024)
}

/// A free loopback TCP port (the cloud-workers benchmark's hub too).
pub(crate) fn free_port() -> Result<u16> {
    let l = std::net::TcpListener::bind("127.0.0.1:0")?;
    Ok(l.local_addr()?.port())
}

/// A child process, killed and reaped when dropped.
pub(crate) struct Proc(pub(crate) Child);
impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Starts `program args`, its log level `warn`, its stderr this one's.
pub(crate) fn spawn(program: &Path, args: &[String]) -> Result<Proc> {
    let child = Command::new(program)
        .args(args)
        .env("HOMESEEK_LOG", "warn")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::inherit())
        .spawn()
        .during(|| format!("starting {}", program.display()))?;
    Ok(Proc(child))
}

async fn wait_alive(session: &zenoh::Session, home: &Id, within: Duration) -> Result<()> {
    let key = NodesOfRole::new(home.clone(), gateway_role()).to_string();
    let until = Instant::now() + within;
    while Instant::now() < until {
        if !homeseek_zenoh::alive(session, &key, Duration::from_millis(300))
            .await?
            .is_empty()
        {
            return Ok(());
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    refuse!("no gateway for home `{home}` came up within {within:?}")
}

/// The `p` quantile of `sorted` (nearest rank); NaN for none.
pub(crate) fn pct(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

async fn one_get(session: &zenoh::Session, key: &str) -> Result<usize> {
    let replies = query_raw(session, key, None, Duration::from_secs(10)).await?;
    match replies.into_iter().next() {
        Some(Ok((_, b))) => Ok(b.len()),
        Some(Err(e)) => refuse!("{key}: {e}"),
        None => refuse!("{key}: no reply"),
    }
}

async fn concurrent(
    session: &zenoh::Session,
    keys: Arc<Vec<String>>,
    clients: u64,
    total: u64,
) -> Result<f64> {
    let per = (total / clients).max(1);
    let start = Instant::now();
    let mut tasks = Vec::new();
    for c in 0..clients {
        let s = session.clone();
        let keys = Arc::clone(&keys);
        tasks.push(tokio::spawn(async move {
            for i in 0..per {
                let k = &keys[((c * per + i) as usize) % keys.len()];
                one_get(&s, k).await?;
            }
            Ok::<(), Error>(())
        }));
    }
    for t in tasks {
        t.await??;
    }
    Ok((per * clients) as f64 / start.elapsed().as_secs_f64())
}

/// The benchmark's results, as `--out` writes them.
#[derive(Debug, Serialize)]
pub struct BenchResult {
    pub events: u64,
    pub tags: u64,
    pub nodes: u64,
    pub queries: u64,
    pub clients: u64,
    pub seed: u64,
    /// The event mix (`simple` or `realistic`).
    pub mix: String,
    pub ingest: Ingest,
    /// The gateway's memory (zero where `/proc` cannot say).
    pub memory: Memory,
    /// Size of the bare queryable's replies (the store's mean), bytes.
    pub reply_bytes: usize,
    pub store: Side,
    pub bare: Side,
    /// Store over bare.
    pub ratios: Ratios,
}

/// How ingest went.
#[derive(Debug, Serialize)]
pub struct Ingest {
    pub published: u64,
    pub stored: u64,
    pub lost: u64,
    pub seconds: f64,
    pub events_per_s: f64,
    pub publish_seconds: f64,
    /// Sightings merged into another's event, as the store counts them.
    pub merges: u64,
    /// Feedback the store recorded.
    pub feedback: u64,
}

/// Get latency and throughput of one side.
#[derive(Debug, Serialize)]
pub struct Side {
    pub p50_us: f64,
    pub p99_us: f64,
    pub seq_per_s: f64,
    pub concurrent_per_s: f64,
}

/// The store's numbers over the bare queryable's.
#[derive(Debug, Serialize)]
pub struct Ratios {
    pub p50: f64,
    pub p99: f64,
    pub seq_throughput: f64,
    pub concurrent_throughput: f64,
}

/// Sorted latencies (µs) and sequential throughput (gets/s) of one side.
struct Sequential {
    lat_us: Vec<f64>,
    per_s: f64,
}

impl Sequential {
    fn side(&self, concurrent_per_s: f64) -> Side {
        Side {
            p50_us: pct(&self.lat_us, 0.5),
            p99_us: pct(&self.lat_us, 0.99),
            seq_per_s: self.per_s,
            concurrent_per_s,
        }
    }
}

/// Runs the benchmark: prints its table, and writes its JSON where `--out` says.
pub async fn run(a: &StoreBenchArgs, programs: &Programs) -> Result<()> {
    if a.events == 0 || a.tags == 0 || a.nodes == 0 || a.queries == 0 || a.clients == 0 {
        refuse!("--events, --tags, --nodes, --queries and --clients must be positive");
    }
    let store_home = Id::new("bench")?;
    let bare_home = Id::new("bare")?;
    let (p_store, p_bare) = (free_port()?, free_port()?);
    // One name per run, also for two runs in one process.
    static RUN: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let run = RUN.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let temp = std::env::temp_dir().join(format!("homeseek-bench-{}-{run}.db", std::process::id()));
    let db = a.db.clone().unwrap_or_else(|| temp.clone());
    homeseek_store::remove_store_files(&db);
    let gw = spawn(
        &programs.gateway,
        &[
            "--home".into(),
            store_home.to_string(),
            "--listen".into(),
            endpoint(p_store),
            "--no-multicast".into(),
            "gateway".into(),
            "--db".into(),
            db.display().to_string(),
        ],
    )?;
    let session = SessionOptions::loopback(&[], &[endpoint(p_store), endpoint(p_bare)])
        .open()
        .await?;
    wait_alive(&session, &store_home, Duration::from_secs(30)).await?;

    let mut rng = Xoshiro256PlusPlus::seed_from_u64(a.seed);
    let tags: Vec<Tag> = (0..a.tags)
        .map(|i| Tag::new(&format!("tag{i:05}")))
        .collect::<Result<_, _>>()?;
    let ingest = ingest(a, &session, &store_home, &tags, &mut rng).await?;
    let stored = ingest.stored;
    let gw_pid = gw.0.id();
    let peak_after_ingest_bytes = proc_status_bytes(gw_pid, "VmHWM:").unwrap_or(0);

    // The bare queryable answers with a reply the size of the store's.
    let store_keys: Vec<String> = tags
        .iter()
        .map(|t| ObjectKey::new(store_home.clone(), t.clone()).to_string())
        .collect();
    let mut sizes = Vec::new();
    for k in store_keys.iter().take(50) {
        sizes.push(one_get(&session, k).await?);
    }
    let reply_bytes = (sizes.iter().sum::<usize>() / sizes.len().max(1)).max(1);
    let _bare = spawn(
        &programs.bare,
        &[
            "--home".into(),
            bare_home.to_string(),
            "--listen".into(),
            endpoint(p_bare),
            "--reply-bytes".into(),
            reply_bytes.to_string(),
        ],
    )?;
    wait_alive(&session, &bare_home, Duration::from_secs(30)).await?;
    let bare_keys: Vec<String> = tags
        .iter()
        .map(|t| ObjectKey::new(bare_home.clone(), t.clone()).to_string())
        .collect();

    let order: Vec<usize> = (0..a.queries)
        .map(|_| (rng.next_u64() % a.tags) as usize)
        .collect();
    let (seq_store, seq_bare) = sequential(a, &session, &order, &store_keys, &bare_keys).await?;
    let (cs, cb) = concurrent_best(a, &session, &order, &store_keys, &bare_keys).await?;

    let (store, bare) = (seq_store.side(cs), seq_bare.side(cb));
    let peak_bytes = proc_status_bytes(gw_pid, "VmHWM:").unwrap_or(0);
    let memory = Memory {
        peak_after_ingest_bytes,
        peak_bytes,
        rss_bytes: proc_status_bytes(gw_pid, "VmRSS:").unwrap_or(0),
        peak_per_sighting_bytes: peak_bytes as f64 / stored.max(1) as f64,
    };
    let result = BenchResult {
        events: a.events,
        tags: a.tags,
        nodes: a.nodes,
        queries: a.queries,
        clients: a.clients,
        seed: a.seed,
        mix: a.mix.clone(),
        memory,
        reply_bytes,
        ratios: Ratios {
            p50: store.p50_us / bare.p50_us,
            p99: store.p99_us / bare.p99_us,
            seq_throughput: store.seq_per_s / bare.seq_per_s,
            concurrent_throughput: cs / cb,
        },
        ingest,
        store,
        bare,
    };
    print_report(&result);
    if let Some(p) = &a.out {
        std::fs::write(
            p,
            serde_json::to_string_pretty(&serde_json::to_value(&result)?)?,
        )
        .during(|| format!("writing {}", p.display()))?;
    }
    session.close().await.ok();
    drop(gw); // stop the gateway before removing its database
    if a.db.is_none() {
        homeseek_store::remove_store_files(&temp);
    }
    if stored < a.events {
        refuse!(
            "{} of {} published events were not counted back",
            a.events - stored,
            a.events
        );
    }
    Ok(())
}

fn endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// Publishes `--events` events from `--nodes` edge nodes with blocking
/// congestion control, then counts them back in the store's statistics
/// (giving up once the count has not moved for 20 s).
async fn ingest(
    a: &StoreBenchArgs,
    session: &zenoh::Session,
    home: &Id,
    tags: &[Tag],
    rng: &mut Xoshiro256PlusPlus,
) -> Result<Ingest> {
    let nodes: Vec<Id> = (0..a.nodes)
        .map(|i| Id::new(&format!("cam{i:03}")))
        .collect::<Result<_, _>>()?;
    let mut pubs = Vec::new();
    for n in &nodes {
        pubs.push(
            session
                .declare_publisher(EdgeEventKey::new(home.clone(), n.clone()).to_string())
                .congestion_control(CongestionControl::Block)
                .encoding(homeseek_zenoh::cbor_encoding())
                .await
                .map_err(Error::Library)?,
        );
    }
    let bar = ProgressBar::new(a.events);
    bar.set_style(ProgressStyle::with_template(
        "ingest {bar:40} {pos}/{len} {per_sec} {elapsed}",
    )?);
    let base = SystemClock.now_ns() - 30 * 86400 * 1_000_000_000;
    let stats_key = StoreStatsKey::new(home.clone()).to_string();
    let t0 = Instant::now();
    let realistic = a.mix == "realistic";
    let mut next_local = vec![0u64; nodes.len()];
    let mut feedback: Vec<(Tag, Feedback)> = Vec::new();
    let mut placed = 0u64;
    let mut i = 0;
    while i < a.events {
        let n = (i % a.nodes) as usize;
        let ntags = if realistic { 1 + rng.next_u64() % 3 } else { 1 };
        let mut e = ObjectEvent {
            node: nodes[n].clone(),
            local_id: 0,
            kind: if realistic && rng.next_u64() % 20 == 0 {
                EventKind::Taken
            } else {
                EventKind::Placed
            },
            stamp_ns: base + i * 2_000_000,
            tags: (0..ntags)
                .map(|_| TagScore {
                    tag: tags[(rng.next_u64() % a.tags) as usize].clone(),
                    score: 0.5 + rng.random::<f64>() / 2.0,
                })
                .collect(),
            roo: Roo {
                x: 10,
                y: 20,
                w: 30,
                h: 40,
            },
            position_m: Some([rng.random::<f64>() * 12.8, rng.random::<f64>() * 8.5, 0.8]),
            source: Source::Tracking,
            placed_local_id: None,
        };
        let mut seen = std::collections::HashSet::new();
        e.tags.retain(|t| seen.insert(t.tag.clone()));
        // A third of the realistic sightings are seen by a second node at
        // once (0.1 s later, 5 cm away): the store merges the two.
        let pair = realistic && i + 1 < a.events && rng.next_u64() % 3 == 0;
        for k in 0..if pair { 2 } else { 1 } {
            let m = (n + k) % nodes.len();
            let mut ek = e.clone();
            ek.node = nodes[m].clone();
            ek.local_id = next_local[m];
            next_local[m] += 1;
            if k == 1 {
                ek.stamp_ns += 100_000_000;
                ek.position_m = e.position_m.map(|p| [p[0] + 0.05, p[1], p[2]]);
            }
            if realistic && ek.kind == EventKind::Placed && placed % 1000 == 0 {
                feedback.push((
                    ek.tags[0].tag.clone(),
                    Feedback {
                        event_id: 0,
                        sighting: Sighting {
                            node: ek.node.clone(),
                            local_id: ek.local_id,
                        },
                        verdict: Verdict::Valid,
                        label: None,
                        other_event_id: None,
                        other_sighting: None,
                        stamp_ns: Some(ek.stamp_ns + 1),
                    },
                ));
            }
            placed += u64::from(ek.kind == EventKind::Placed);
            pubs[m].put(ek.encode()).await.map_err(Error::Library)?;
            i += 1;
        }
        if i % 1000 < 2 {
            bar.set_position(i);
        }
        // As a node holds what is not acknowledged, the bench holds back
        // while the store is far behind, so that its queue never sheds.
        if i % 10_000 < 2 {
            loop {
                let st: StoreStats =
                    query_one(session, &stats_key, None, Duration::from_secs(10)).await?;
                if i.saturating_sub(st.events) < 30_000 {
                    break;
                }
                tokio::time::sleep(Duration::from_millis(10)).await;
            }
        }
    }
    let published_s = t0.elapsed().as_secs_f64();
    bar.finish_and_clear();
    // Feedback once its sightings are stored, acknowledged one by one.
    if !feedback.is_empty() {
        let until = Instant::now() + Duration::from_secs(120);
        loop {
            let s: StoreStats =
                query_one(session, &stats_key, None, Duration::from_secs(10)).await?;
            if s.events >= a.events || Instant::now() > until {
                break;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
    // A verdict on a tag its merged event no longer carries is refused,
    // as it would be for a person: counted, not fatal.
    let mut refused = 0usize;
    for (tag, fb) in &feedback {
        let key = ObjectFeedbackKey::new(home.clone(), tag.clone()).to_string();
        let ack =
            query_one::<FeedbackAck>(session, &key, Some(fb.encode()), Duration::from_secs(10));
        match ack.await {
            Ok(_) => {}
            Err(homeseek_zenoh::QueryError::Remote(_)) => refused += 1,
            Err(e) => return Err(e.into()),
        }
    }
    let feedback_sent = feedback.len() - refused;
    let mut last = 0;
    let mut last_change = Instant::now();
    let stored = loop {
        let s: StoreStats = query_one(session, &stats_key, None, Duration::from_secs(10)).await?;
        if s.events >= a.events && s.feedback >= feedback_sent as u64 {
            break s;
        }
        if s.events != last {
            last = s.events;
            last_change = Instant::now();
        } else if last_change.elapsed() > Duration::from_secs(20) {
            break s;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    let (merges, recorded) = (stored.merges, stored.feedback);
    let stored = stored.events;
    let ingest_s = t0.elapsed().as_secs_f64();
    let ingest_rate = stored as f64 / ingest_s;
    eprintln!(
        "ingest: {stored}/{} events stored in {ingest_s:.2} s ({ingest_rate:.0} events/s; publishing took {published_s:.2} s)",
        a.events
    );
    Ok(Ingest {
        published: a.events,
        stored,
        lost: a.events.saturating_sub(stored),
        seconds: ingest_s,
        events_per_s: ingest_rate,
        publish_seconds: published_s,
        merges,
        feedback: recorded,
    })
}

/// Sequential get latency, store and bare interleaved (after 200 warm-up
/// pairs), so that both see the same machine noise.
async fn sequential(
    a: &StoreBenchArgs,
    session: &zenoh::Session,
    order: &[usize],
    store_keys: &[String],
    bare_keys: &[String],
) -> Result<(Sequential, Sequential)> {
    for &i in order.iter().take(200) {
        one_get(session, &store_keys[i]).await?;
        one_get(session, &bare_keys[i]).await?;
    }
    let bar = ProgressBar::new(a.queries);
    bar.set_style(ProgressStyle::with_template(
        "sequential gets {bar:40} {pos}/{len} {elapsed}",
    )?);
    let (mut lat_store, mut lat_bare) = (Vec::new(), Vec::new());
    let (mut t_store, mut t_bare) = (0.0, 0.0);
    for (n, &i) in order.iter().enumerate() {
        let s = Instant::now();
        one_get(session, &store_keys[i]).await?;
        let d = s.elapsed().as_secs_f64();
        lat_store.push(d * 1e6);
        t_store += d;
        let s = Instant::now();
        one_get(session, &bare_keys[i]).await?;
        let d = s.elapsed().as_secs_f64();
        lat_bare.push(d * 1e6);
        t_bare += d;
        if n % 100 == 0 {
            bar.set_position(n as u64);
        }
    }
    bar.finish_and_clear();
    lat_store.sort_by(f64::total_cmp);
    lat_bare.sort_by(f64::total_cmp);
    Ok((
        Sequential {
            lat_us: lat_store,
            per_s: a.queries as f64 / t_store,
        },
        Sequential {
            lat_us: lat_bare,
            per_s: a.queries as f64 / t_bare,
        },
    ))
}

/// Concurrent throughput, bare and store alternating, best of two runs
/// each: (store, bare) gets/s.
async fn concurrent_best(
    a: &StoreBenchArgs,
    session: &zenoh::Session,
    order: &[usize],
    store_keys: &[String],
    bare_keys: &[String],
) -> Result<(f64, f64)> {
    let sk = Arc::new(
        order
            .iter()
            .map(|&i| store_keys[i].clone())
            .collect::<Vec<_>>(),
    );
    let bk = Arc::new(
        order
            .iter()
            .map(|&i| bare_keys[i].clone())
            .collect::<Vec<_>>(),
    );
    let mut conc_store = Vec::new();
    let mut conc_bare = Vec::new();
    for _ in 0..2 {
        conc_bare.push(concurrent(session, Arc::clone(&bk), a.clients, a.queries).await?);
        conc_store.push(concurrent(session, Arc::clone(&sk), a.clients, a.queries).await?);
    }
    let best = |v: &[f64]| v.iter().copied().fold(0.0, f64::max);
    Ok((best(&conc_store), best(&conc_bare)))
}

/// The benchmark's table on standard output.
fn print_report(r: &BenchResult) {
    println!(
        "store-bench: {} events over {} tags, {} queries, {} clients (reply {} B)",
        r.events, r.tags, r.queries, r.clients, r.reply_bytes
    );
    println!(
        "  ingest      {}/{} stored, lost {}, {:.0} events/s ({} mix)",
        r.ingest.stored, r.events, r.ingest.lost, r.ingest.events_per_s, r.mix
    );
    println!(
        "  memory      gateway peak {:.0} MB ({:.0} MB after ingest), {:.0} B per sighting; {:.0} MB resident at the end",
        r.memory.peak_bytes as f64 / 1e6,
        r.memory.peak_after_ingest_bytes as f64 / 1e6,
        r.memory.peak_per_sighting_bytes,
        r.memory.rss_bytes as f64 / 1e6
    );
    println!(
        "              {:>10} {:>10} {:>12} {:>14}",
        "p50 µs",
        "p99 µs",
        "seq get/s",
        &format!("{}× get/s", r.clients)
    );
    for (name, s) in [("store", &r.store), ("bare", &r.bare)] {
        println!(
            "  {name:<10}  {:>10.1} {:>10.1} {:>12.0} {:>14.0}",
            s.p50_us, s.p99_us, s.seq_per_s, s.concurrent_per_s
        );
    }
    println!(
        "  store/bare  {:>10.2} {:>10.2} {:>12.2} {:>14.2}",
        r.ratios.p50, r.ratios.p99, r.ratios.seq_throughput, r.ratios.concurrent_throughput
    );
}
