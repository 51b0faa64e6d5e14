//! `homeseek experiments cloud-workers`: the cloud's recogniser as 1…N
//! worker processes (`homeseek cloud serve`, sharing one data directory)
//! behind one zenoh peer, three homes sending crops at once through their
//! clients (rendezvous hashing over the workers' tokens, the next worker
//! after a timeout). For each number of workers: throughput and the p50 /
//! p99 latency of a crop, end to end. Then, with every worker up, one is
//! killed (SIGKILL) a third of the way through the load: every request
//! must still be answered (by the next worker), none lost.
//!
//! The samples and the crops are Debian's `opencv-doc` photos; each home
//! holds the same history (a recognition costs the same whichever home
//! asks). What the numbers say about scaling is bounded by this machine's
//! cores: the workers' SIFT is CPU-bound.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use clap::Args;
use homeseek_cloud::{ClientConfig, CloudClient, CloudError};
use homeseek_keyexprs::cloud::{CloudCrop, CloudSample, CloudSamples};
use homeseek_keyexprs::{Id, Roo, Tag};
use homeseek_zenoh::SessionOptions;
use serde::Serialize;

use crate::error::{refuse, During, Result};
use crate::store_bench::{free_port, pct, spawn, Proc};

const PHOTOS: &str = "/usr/share/doc/opencv-doc/examples/data";
/// The history every home holds: (tag, photo).
const SAMPLES: [(&str, &str); 8] = [
    ("box", "box.png"),
    ("house", "building.jpg"),
    ("graffiti", "graf1.png"),
    ("fish", "HappyFish.jpg"),
    ("fruits", "fruits.jpg"),
    ("baboon", "baboon.jpg"),
    ("butterfly", "butterfly.jpg"),
    ("street", "leuvenA.jpg"),
];
/// The crops the homes send, in turn: (true tag, photo).
const CROPS: [(&str, &str); 4] = [
    ("box", "box_in_scene.png"),
    ("graffiti", "graf3.png"),
    ("street", "leuvenB.jpg"),
    ("fish", "HappyFish.jpg"),
];
const HOMES: [&str; 3] = ["h1", "h2", "h3"];

/// `homeseek experiments cloud-workers`
#[derive(Debug, Args)]
pub struct CloudWorkersArgs {
    /// Output folder (summary.json, workers.csv).
    #[arg(long, default_value = "out/cloud-workers")]
    pub out: PathBuf,
    /// Crops each home sends for each number of workers.
    #[arg(long, default_value_t = 40)]
    pub requests: u64,
    /// Crops each home has in flight at once.
    #[arg(long, default_value_t = 4)]
    pub in_flight: usize,
    /// Most workers (the runs are 1 to this).
    #[arg(long, default_value_t = 4)]
    pub max_workers: usize,
    /// How long one worker has to answer before the next is asked, s.
    #[arg(long, default_value_t = 5.0)]
    pub try_timeout_s: f64,
}

/// What one number of workers gave.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// Worker processes.
    pub workers: usize,
    /// Crops answered (all homes).
    pub answered: u64,
    /// Crops with no answer.
    pub lost: u64,
    /// Crops answered by a worker other than the first one tried.
    pub retried: u64,
    /// Answers naming the crop's true tag.
    pub right: u64,
    /// Crops per second, all homes.
    pub throughput_per_s: f64,
    /// Median latency, ms.
    pub p50_ms: f64,
    /// 99th percentile latency, ms.
    pub p99_ms: f64,
    /// How many crops each worker answered, in worker order.
    pub per_worker: Vec<u64>,
}

/// `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Summary {
    /// Homes sending.
    pub homes: usize,
    /// Samples each home's history holds.
    pub samples_per_home: usize,
    /// Crops per home per run.
    pub requests_per_home: u64,
    /// Crops each home has in flight.
    pub in_flight: usize,
    /// Cores this machine has.
    pub cores: usize,
    /// One row per number of workers, 1 first.
    pub runs: Vec<Row>,
    /// The run with every worker, one killed a third of the way through.
    pub kill: Row,
    /// The worker killed.
    pub killed: String,
    /// Throughput with the most workers over that with one.
    pub speedup: f64,
}

fn spawn_worker(homeseek: &Path, name: &str, data: &Path, hub: &str) -> Result<Proc> {
    let mut args: Vec<String> = [
        "--home",
        "h1",
        "--connect",
        hub,
        "--no-multicast",
        "cloud",
        "serve",
        "--worker",
        name,
        "--homes",
    ]
    .iter()
    .map(|a| a.to_string())
    .collect();
    args.push(HOMES.join(","));
    args.push("--data".into());
    args.push(data.to_string_lossy().into_owned());
    spawn(homeseek, &args)
}

fn jpeg_of(photo: &str) -> Result<(Vec<u8>, u32, u32)> {
    let m = homeseek_dualcam::image::read(&Path::new(PHOTOS).join(photo))?;
    homeseek_cloud::fit_jpeg(&m, 400).map_err(|e| crate::error::Error::Library(Box::new(e)))
}

fn lib(e: CloudError) -> crate::error::Error {
    crate::error::Error::Library(Box::new(e))
}

async fn wait_workers(clients: &[Arc<CloudClient>], n: usize) -> Result<()> {
    let until = Instant::now() + Duration::from_secs(120);
    while clients.iter().any(|c| c.workers().len() != n) {
        if Instant::now() > until {
            refuse!("{n} workers did not all come up within 120 s");
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    Ok(())
}

struct Load {
    latencies_ms: Vec<f64>,
    lost: u64,
    retried: u64,
    right: u64,
    per_worker: std::collections::BTreeMap<String, u64>,
    elapsed: Duration,
}

/// Every home sends `requests` crops, `in_flight` at a time; `at_third`
/// runs once a third of all are answered.
async fn load(
    clients: &[Arc<CloudClient>],
    crops: &Arc<Vec<(String, CloudCrop)>>,
    requests: u64,
    in_flight: usize,
    first_id: u64,
    at_third: Option<Box<dyn FnOnce() + Send>>,
) -> Result<Load> {
    let done = Arc::new(AtomicU64::new(0));
    let third = requests * clients.len() as u64 / 3;
    let hook = Arc::new(std::sync::Mutex::new(at_third));
    let started = Instant::now();
    let mut tasks = Vec::new();
    for c in clients {
        let next = Arc::new(AtomicU64::new(0));
        for _ in 0..in_flight.max(1) {
            let (c, next, done, hook, crops) = (
                c.clone(),
                next.clone(),
                done.clone(),
                hook.clone(),
                crops.clone(),
            );
            tasks.push(tokio::spawn(async move {
                let mut out = Vec::new();
                loop {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    if i >= requests {
                        return out;
                    }
                    let (truth, crop) = &crops[(i as usize) % crops.len()];
                    let mut crop = crop.clone();
                    crop.local_id = first_id + i;
                    let t = Instant::now();
                    let r = c.recognise(&crop).await;
                    out.push((t.elapsed(), truth.clone(), r));
                    if done.fetch_add(1, Ordering::SeqCst) + 1 == third {
                        let h = hook.lock().unwrap_or_else(|p| p.into_inner()).take();
                        if let Some(h) = h {
                            h();
                        }
                    }
                }
            }));
        }
    }
    let mut l = Load {
        latencies_ms: Vec::new(),
        lost: 0,
        retried: 0,
        right: 0,
        per_worker: Default::default(),
        elapsed: Duration::ZERO,
    };
    for t in tasks {
        for (took, truth, r) in t.await? {
            match r {
                Ok(a) => {
                    l.latencies_ms.push(took.as_secs_f64() * 1e3);
                    if a.tries > 1 {
                        l.retried += 1;
                    }
                    if a.answer.tag.as_ref().map(|t| t.as_str()) == Some(truth.as_str()) {
                        l.right += 1;
                    }
                    *l.per_worker.entry(a.worker.to_string()).or_default() += 1;
                }
                Err(e) => {
                    tracing::warn!("a crop got no answer: {e}");
                    l.lost += 1;
                }
            }
        }
    }
    l.elapsed = started.elapsed();
    Ok(l)
}

fn row(workers: usize, names: &[String], mut l: Load) -> Row {
    l.latencies_ms.sort_by(f64::total_cmp);
    let answered = l.latencies_ms.len() as u64;
    Row {
        workers,
        answered,
        lost: l.lost,
        retried: l.retried,
        right: l.right,
        throughput_per_s: answered as f64 / l.elapsed.as_secs_f64().max(1e-9),
        p50_ms: pct(&l.latencies_ms, 0.5),
        p99_ms: pct(&l.latencies_ms, 0.99),
        per_worker: names
            .iter()
            .map(|n| l.per_worker.get(n).copied().unwrap_or(0))
            .collect(),
    }
}

/// Runs the benchmark with `homeseek` as the workers' binary.
pub async fn run(a: &CloudWorkersArgs, homeseek: &Path) -> Result<Summary> {
    if a.max_workers == 0 || a.max_workers > 16 {
        refuse!("--max-workers {}: give 1 to 16", a.max_workers);
    }
    if a.requests == 0 {
        refuse!("--requests 0: give at least 1");
    }
    if !(a.try_timeout_s.is_finite() && a.try_timeout_s > 0.0 && a.try_timeout_s <= 60.0) {
        refuse!(
            "--try-timeout-s {}: give more than 0 and at most 60 s",
            a.try_timeout_s
        );
    }
    std::fs::create_dir_all(&a.out).during(|| format!("creating {}", a.out.display()))?;
    let data = a.out.join("data");
    if data.exists() {
        std::fs::remove_dir_all(&data).during(|| format!("removing {}", data.display()))?;
    }
    let port = free_port()?;
    let hub_ep = format!("tcp/127.0.0.1:{port}");
    let hub = SessionOptions::loopback(std::slice::from_ref(&hub_ep), &[])
        .open()
        .await?;
    let mut clients = Vec::new();
    let mut sessions = Vec::new();
    for h in HOMES {
        let s = SessionOptions::loopback(&[], std::slice::from_ref(&hub_ep))
            .open()
            .await?;
        let mut cfg = ClientConfig::new(Id::new(h)?);
        cfg.try_timeout = Duration::from_secs_f64(a.try_timeout_s);
        clients.push(Arc::new(CloudClient::new(&s, cfg).await.map_err(lib)?));
        sessions.push(s);
    }
    let mut workers = Vec::new();
    let mut names = Vec::new();
    let name = |i: usize| format!("w{}", i + 1);
    workers.push(spawn_worker(homeseek, &name(0), &data, &hub_ep)?);
    names.push(name(0));
    wait_workers(&clients, 1).await?;
    // Every home's history.
    let mut samples = Vec::new();
    for (i, (tag, photo)) in SAMPLES.iter().enumerate() {
        samples.push(CloudSample {
            id: i as u64 + 1,
            tag: Tag::new(tag)?,
            stamp_ns: homeseek_zenoh::hlc_now_ns(&hub),
            jpeg: jpeg_of(photo)?.0,
        });
    }
    for c in &clients {
        let up = CloudSamples {
            node: Id::new("installer")?,
            samples: samples.clone(),
        };
        c.upload(&up).await.map_err(lib)?;
    }
    let mut crops = Vec::new();
    for (truth, photo) in CROPS {
        let (jpeg, w, h) = jpeg_of(photo)?;
        crops.push((
            truth.to_string(),
            CloudCrop {
                node: Id::new("desk")?,
                local_id: 0,
                roo: Roo { x: 0, y: 0, w, h },
                jpeg,
            },
        ));
    }
    let crops = Arc::new(crops);
    let mut runs = Vec::new();
    let mut first_id = 1u64;
    for n in 1..=a.max_workers {
        while workers.len() < n {
            let i = workers.len();
            workers.push(spawn_worker(homeseek, &name(i), &data, &hub_ep)?);
            names.push(name(i));
        }
        wait_workers(&clients, n).await?;
        // Warm each worker's history before timing.
        load(&clients, &crops, n as u64, 1, first_id, None).await?;
        first_id += 1_000_000;
        let l = load(&clients, &crops, a.requests, a.in_flight, first_id, None).await?;
        first_id += 1_000_000;
        let r = row(n, &names, l);
        println!(
            "{} worker{}: {:.1} crops/s, p50 {:.0} ms, p99 {:.0} ms, {} answered ({} right), {} lost, {} retried, per worker {:?}",
            n,
            if n == 1 { "" } else { "s" },
            r.throughput_per_s,
            r.p50_ms,
            r.p99_ms,
            r.answered,
            r.right,
            r.lost,
            r.retried,
            r.per_worker
        );
        runs.push(r);
    }
    // A worker killed under load.
    let victim = workers.remove(0);
    let killed = names[0].clone();
    let victim = Arc::new(std::sync::Mutex::new(Some(victim)));
    let v = victim.clone();
    let kill_hook: Box<dyn FnOnce() + Send> = Box::new(move || {
        if let Some(mut w) = v.lock().unwrap_or_else(|p| p.into_inner()).take() {
            let _ = w.0.kill();
            let _ = w.0.wait();
        }
    });
    let l = load(
        &clients,
        &crops,
        a.requests,
        a.in_flight,
        first_id,
        Some(kill_hook),
    )
    .await?;
    let kill = row(a.max_workers, &names, l);
    println!(
        "{} workers, {killed} killed a third of the way: {} answered, {} lost, {} retried on the next worker, p99 {:.0} ms",
        a.max_workers, kill.answered, kill.lost, kill.retried, kill.p99_ms
    );
    let speedup = runs.last().map_or(1.0, |r| r.throughput_per_s)
        / runs.first().map_or(1.0, |r| r.throughput_per_s).max(1e-9);
    let summary = Summary {
        homes: HOMES.len(),
        samples_per_home: SAMPLES.len(),
        requests_per_home: a.requests,
        in_flight: a.in_flight,
        cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
        runs,
        kill,
        killed,
        speedup,
    };
    let mut w = csv::Writer::from_path(a.out.join("workers.csv"))?;
    w.write_record([
        "workers",
        "throughput_per_s",
        "p50_ms",
        "p99_ms",
        "answered",
        "lost",
        "retried",
    ])?;
    for r in &summary.runs {
        w.write_record([
            r.workers.to_string(),
            format!("{:.3}", r.throughput_per_s),
            format!("{:.1}", r.p50_ms),
            format!("{:.1}", r.p99_ms),
            r.answered.to_string(),
            r.lost.to_string(),
            r.retried.to_string(),
        ])?;
    }
    w.flush()?;
    crate::summary::write(&a.out.join("summary.json"), &summary)?;
    drop(workers);
    drop(victim);
    for s in sessions {
        let _ = s.close().await;
    }
    let _ = hub.close().await;
    std::fs::remove_dir_all(&data).during(|| format!("removing {}", data.display()))?;
    println!(
        "{} with {} workers against 1 on {} cores; written to {}",
        format_args!("{:.2}x", summary.speedup),
        a.max_workers,
        summary.cores,
        a.out.display()
    );
    Ok(summary)
}
