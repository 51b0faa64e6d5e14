//! Faults of the gateway and of what it delivers, over real processes: a
//! full disk, SIGTERM on it, a consumer that reads nothing, a gateway killed
//! while a node streams, and feedback forwarded to a node that vanished with
//! its connection open. One regression test per bug, named after it.

mod support;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use homeseek_keyexprs::edge::EdgeStatus;
use homeseek_keyexprs::keys::{
    EdgeEventKey, EdgeStatusKey, NodeAliveKey, ObjectFeedbackKey, ObjectsAll,
};
use homeseek_keyexprs::*;
use homeseek_sim::household::{household_objects, photo_crops, OPENCV_SAMPLES};
use homeseek_zenoh::{publish, query_one};
use support::*;

const T: Duration = Duration::from_secs(5);
const PHOTOS: &str = "/usr/share/doc/opencv-doc/examples/data";

fn placed(node: &str, local_id: u64, stamp_ns: u64, t: &str) -> ObjectEvent {
    sighting(node, local_id, stamp_ns, EventKind::Placed, &[t], None)
}

/// Waits (polling, with a deadline) until `f` gives a value.
async fn until<T, F, Fut>(what: &str, within: Duration, log: &dyn Fn() -> String, mut f: F) -> T
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Option<T>>,
{
    let deadline = Instant::now() + within;
    loop {
        if let Some(v) = f().await {
            return v;
        }
        assert!(
            Instant::now() < deadline,
            "timed out waiting for {what}; log:\n{}",
            log()
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Publishes `n` sightings of `node` (one tag, 10 s apart, so none merge)
/// starting at `first`, as fast as the link takes them.
async fn flood(s: &zenoh::Session, home: &str, node: &str, first: u64, n: u64) {
    let t0 = now() - 30 * 86_400_000_000_000;
    let key = EdgeEventKey::new(id(home), id(node)).to_string();
    for i in first..first + n {
        publish(s, &key, &placed(node, i, t0 + i * 10_000_000_000, "flood"))
            .await
            .unwrap();
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn a_full_disk_freezes_every_read() {
    let dir = TempDir::new("fulldisk");
    let Some(disk) = Tmpfs::mount(dir.path("disk"), "160m") else {
        return;
    };
    let gw = GatewayProc::start(&dir, "fd", free_port(), &disk.0.join("store.db"));
    let s = session(&[gw.port]).await;
    wait_for_role(&s, "fd", "gateway", Duration::from_secs(30)).await;
    let t0 = now() - 7_200_000_000_000;
    for i in 0..10u64 {
        put(&s, "fd", &placed("cam-a", i, t0 + i, &format!("t{i}"))).await;
    }
    wait_stats(&s, "fd", "10 sightings", |st| st.events == 10).await;

    let filler = disk.fill();
    // More than the ingest queue holds: the store cannot write any of it.
    const FLOOD: u64 = 80_000;
    let flooding = {
        let s = s.clone();
        tokio::spawn(async move { flood(&s, "fd", "cam-b", 1, FLOOD).await })
    };
    // Reads keep answering from memory while the flood goes on, and after.
    let log = || gw.proc.log_text();
    let mut answered = 0;
    while !flooding.is_finished() {
        let l = latest(&s, "fd", "t3").await;
        assert!(l.is_ok(), "a get failed during the flood: {l:?}\n{}", log());
        answered += 1;
    }
    flooding.await.unwrap();
    assert!(answered > 0);
    let st = until(
        "store/stats to say it sheds and why",
        Duration::from_secs(30),
        &log,
        || async {
            try_stats(&s, "fd").await.ok().filter(|st| {
                st.write_error.is_some() && st.shed.get("queue_full").copied().unwrap_or(0) > 0
            })
        },
    )
    .await;
    let why = st.write_error.clone().unwrap();
    assert!(why.contains("store.db"), "{why}");
    for t in ["t0", "t9"] {
        assert_eq!(latest(&s, "fd", t).await.unwrap().tag, tag(t), "{}", log());
    }
    assert!(log().contains("cannot write"), "{}", log());
    assert!(log().contains("new input is shed"), "{}", log());

    // Space returns: the store catches up by itself and takes new input.
    std::fs::remove_file(&filler).unwrap();
    let st = until(
        "the store to catch up",
        Duration::from_secs(120),
        &log,
        || async {
            let st = try_stats(&s, "fd").await.ok()?;
            let shed = st.shed.get("queue_full").copied().unwrap_or(0);
            (st.write_error.is_none() && st.events + shed >= 10 + FLOOD).then_some(st)
        },
    )
    .await;
    let shed = st.shed["queue_full"];
    assert_eq!(
        st.events,
        10 + FLOOD - shed,
        "every flooded sighting was stored or counted shed: {st:?}"
    );
    assert!(log().contains("written again"), "{}", log());
    put(
        &s,
        "fd",
        &placed("cam-c", 1, now() - 1_000_000_000, "after"),
    )
    .await;
    let after = until(
        "the event sent after recovery",
        Duration::from_secs(30),
        &log,
        || async { latest(&s, "fd", "after").await.ok() },
    )
    .await;
    assert_eq!(after.sightings[0].node, id("cam-c"));
    drop(gw);
}

/// SIGTERM, then how long the process took to exit.
fn term_within(p: &mut Proc, bound: Duration) -> (std::process::ExitStatus, Duration) {
    let pid = p.child.id().to_string();
    let t = Instant::now();
    Command::new("kill").args(["-TERM", &pid]).status().unwrap();
    loop {
        if let Some(s) = p.child.try_wait().unwrap() {
            return (s, t.elapsed());
        }
        assert!(
            t.elapsed() < bound,
            "the gateway was still running {bound:?} after SIGTERM; log:\n{}",
            p.log_text()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn sigterm_hangs_while_the_disk_is_full() {
    // The issue's safety requirement: shutdown finishes within 10 s in
    // every state. The bound is that requirement, not a speed target.
    const BOUND: Duration = Duration::from_secs(10);
    let dir = TempDir::new("termfull");

    // Normally: everything queued is written, the process exits cleanly.
    {
        let mut gw = GatewayProc::start(&dir, "tn", free_port(), &dir.path("store.db"));
        let s = session(&[gw.port]).await;
        wait_for_role(&s, "tn", "gateway", Duration::from_secs(30)).await;
        let acked = Arc::new(std::sync::Mutex::new(std::collections::BTreeSet::new()));
        let a = acked.clone();
        let _acks = homeseek_zenoh::subscribe::<StoreAck, _>(
            &s,
            &homeseek_keyexprs::keys::StoreAckKey::new(id("tn"), id("cam-a")).to_string(),
            Arc::new(SystemClock),
            move |r| {
                if let homeseek_zenoh::Received::Msg { msg, .. } = r {
                    a.lock().unwrap().extend(msg.local_ids);
                }
            },
        )
        .await
        .unwrap();
        flood(&s, "tn", "cam-a", 1, 2_000).await;
        let (st, _) = term_within(&mut gw.proc, BOUND);
        let text = gw.proc.log_text();
        assert!(st.success(), "{text}");
        assert!(text.contains("everything queued is written"), "{text}");
        let acked = acked.lock().unwrap().clone();
        assert!(!acked.is_empty(), "the store acknowledged what it wrote");
        // What it acknowledged before stopping is on disk.
        gw.restart(&dir);
        let st = wait_stats(&s, "tn", "the reopened store", |_| true).await;
        assert!(
            st.events >= acked.len() as u64,
            "{st:?}, {} acknowledged",
            acked.len()
        );
    }

    let Some(disk) = Tmpfs::mount(dir.path("disk"), "64m") else {
        return;
    };
    let mut gw = GatewayProc::start(&dir, "tf", free_port(), &disk.0.join("store.db"));
    let s = session(&[gw.port]).await;
    wait_for_role(&s, "tf", "gateway", Duration::from_secs(30)).await;
    flood(&s, "tf", "cam-a", 1, 100).await;
    wait_stats(&s, "tf", "100 sightings", |st| st.events == 100).await;
    let filler = disk.fill();
    flood(&s, "tf", "cam-a", 101, 10_000).await;
    let log = || gw.proc.log_text();
    until(
        "the write error in store/stats",
        Duration::from_secs(30),
        &log,
        || async {
            try_stats(&s, "tf")
                .await
                .ok()
                .filter(|st| st.write_error.is_some())
        },
    )
    .await;
    let (_, took) = term_within(&mut gw.proc, BOUND);
    let text = gw.proc.log_text();
    assert!(
        text.contains("queued inputs could not be written"),
        "it says what it could not write: {text}"
    );
    eprintln!("stopped {took:?} after SIGTERM on a full disk");
    // The database is still good: reopened with space, it has what it had.
    std::fs::remove_file(&filler).unwrap();
    gw.restart(&dir);
    let st = wait_stats(&s, "tf", "the reopened store", |_| true).await;
    assert!(st.events >= 100, "{st:?}");
}

#[tokio::test(flavor = "multi_thread")]
async fn one_slow_consumer_freezes_the_gateway_for_everyone() {
    let dir = TempDir::new("slow");
    let gw = GatewayProc::start(&dir, "sc", free_port(), &dir.path("store.db"));
    let s = session(&[gw.port]).await;
    wait_for_role(&s, "sc", "gateway", Duration::from_secs(30)).await;
    // Many tags, so that one objects/* answer is large.
    const TAGS: u64 = 3_000;
    let t0 = now() - 30 * 86_400_000_000_000;
    for i in 0..TAGS {
        put(
            &s,
            "sc",
            &placed("cam-a", i, t0 + i * 10_000_000_000, &format!("t{i:05}")),
        )
        .await;
    }
    wait_stats(&s, "sc", "every tag", |st| st.tags == TAGS).await;
    let log = || gw.proc.log_text();

    async fn get_ms(s: &zenoh::Session, n: usize) -> Vec<f64> {
        let mut v = Vec::new();
        for i in 0..n {
            let t = Instant::now();
            let l = latest(s, "sc", &format!("t{:05}", i * 7 % 3000)).await;
            assert!(l.is_ok(), "a get failed: {l:?}");
            v.push(t.elapsed().as_secs_f64() * 1e3);
        }
        v
    }
    fn median(mut v: Vec<f64>) -> f64 {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    }
    async fn answerable_ms(s: &zenoh::Session, local_id: u64, t: &str) -> f64 {
        let start = Instant::now();
        put(
            s,
            "sc",
            &placed("cam-b", local_id, now() - 1_000_000_000, t),
        )
        .await;
        let deadline = Instant::now() + Duration::from_secs(60);
        loop {
            if latest(s, "sc", t).await.is_ok() {
                return start.elapsed().as_secs_f64() * 1e3;
            }
            assert!(Instant::now() < deadline, "{t} never became answerable");
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    }
    /// Gets and events made answerable for `window`: the get latencies
    /// and the event latencies, ms.
    async fn measure(s: &zenoh::Session, window: Duration, first_id: u64) -> (Vec<f64>, Vec<f64>) {
        let (mut gets, mut events) = (Vec::new(), Vec::new());
        let start = Instant::now();
        let mut i = first_id;
        while start.elapsed() < window {
            gets.extend(get_ms(s, 5).await);
            events.push(answerable_ms(s, i, &format!("e{i:06}")).await);
            i += 1;
        }
        (gets, events)
    }
    fn max(v: &[f64]) -> f64 {
        v.iter().copied().fold(0.0, f64::max)
    }
    // zenoh gives up on a link it cannot push to after 5 s: a stall of the
    // kind this test is about lasts that long, so each window is longer.
    const WINDOW: Duration = Duration::from_secs(8);
    let (gets, events) = measure(&s, WINDOW, 1).await;
    let (normal, normal_max) = (median(gets.clone()), max(&gets));
    let normal_event = max(&events);

    // The slow consumer: a session of its own that nobody can connect to
    // (it hears only what the gateway itself sends), with a subscriber on
    // everything that blocks, and gets whose reply handler never returns.
    let release = Arc::new(AtomicBool::new(false));
    let mut cfg = homeseek_zenoh::SessionOptions::loopback(&[], &[endpoint(gw.port)])
        .config()
        .unwrap();
    cfg.insert_json5("listen/endpoints", "[]").unwrap();
    cfg.insert_json5("scouting/gossip/enabled", "false")
        .unwrap();
    let slow = zenoh::open(cfg).await.unwrap();
    // Until it has heard of the gateway's queryables, its gets reach nobody.
    until(
        "the slow session to reach the store",
        Duration::from_secs(30),
        &log,
        || async { try_stats(&slow, "sc").await.ok() },
    )
    .await;
    let blocked = Arc::new(std::sync::atomic::AtomicU64::new(0));
    let block = {
        let release = release.clone();
        let blocked = blocked.clone();
        move || {
            blocked.fetch_add(1, Ordering::SeqCst);
            while !release.load(Ordering::SeqCst) {
                std::thread::sleep(Duration::from_millis(20));
            }
        }
    };
    let b = block.clone();
    let _slow_sub = slow
        .declare_subscriber("homeseek/sc/**")
        .callback(move |_| b())
        .await
        .unwrap();
    // It keeps asking, whatever it has not read.
    let asking = {
        let slow = slow.clone();
        let block = block.clone();
        let release = release.clone();
        tokio::spawn(async move {
            while !release.load(Ordering::SeqCst) {
                let b = block.clone();
                let _ = slow
                    .get(ObjectsAll::new(id("sc")).to_string())
                    .callback(move |_| b())
                    .await;
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        })
    };
    // Feedback makes the gateway announce it (a put the slow subscriber
    // matches), and every batch is acknowledged to its node (another).
    let l = latest(&s, "sc", "t00010").await.unwrap();
    let fb = verdict_on(&l, Verdict::Valid);
    let key = ObjectFeedbackKey::new(id("sc"), tag("t00010")).to_string();
    let ack: FeedbackAck = query_one(&s, &key, Some(fb.encode()), T).await.unwrap();
    assert_eq!(ack.event_id, l.event_id);

    until(
        "the slow consumer to block",
        Duration::from_secs(30),
        &log,
        || async { (blocked.load(Ordering::SeqCst) > 0).then_some(()) },
    )
    .await;
    let (gets, events) = measure(&s, WINDOW, 100_000).await;
    let (with_slow, with_slow_max) = (median(gets.clone()), max(&gets));
    let slow_event = max(&events);
    eprintln!(
        "gets: median {normal:.1} ms, slowest {normal_max:.0} ms alone; median {with_slow:.1} ms, \
         slowest {with_slow_max:.0} ms with the slow consumer; an event answerable within \
         {normal_event:.0} ms alone, {slow_event:.0} ms with it"
    );
    // Margins for a loaded machine; the old gateway stalled 5 s (zenoh holds
    // a link it cannot push to that long before dropping it).
    assert!(
        with_slow <= 2.0 * normal + 50.0,
        "gets slowed from a median of {normal:.1} to {with_slow:.1} ms\n{}",
        log()
    );
    assert!(
        with_slow_max <= 2.0 * normal_max + 2_000.0,
        "a get took {with_slow_max:.0} ms (alone at most {normal_max:.0} ms)\n{}",
        log()
    );
    assert!(
        slow_event <= 2.0 * normal_event + 2_000.0,
        "an event took {slow_event:.0} ms to become answerable (alone at most {normal_event:.0} ms)\n{}",
        log()
    );
    assert!(latest(&s, "sc", "t00010").await.unwrap().confirmed);
    release.store(true, Ordering::SeqCst);
    asking.await.unwrap();
}

/// Labelled training crops cut from the photos the simulated objects wear.
fn train_model(dir: &TempDir) -> PathBuf {
    let samples = dir.path("samples");
    let kinds = household_objects(Path::new(OPENCV_SAMPLES)).unwrap();
    for (n, (t, m)) in photo_crops(&kinds, 10, 1).unwrap().into_iter().enumerate() {
        let d = samples.join(&t);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(
            d.join(format!("{n}.png")),
            homeseek_dualcam::image::png(&m).unwrap(),
        )
        .unwrap();
    }
    let model = dir.path("model.cbor");
    let out = run(
        &[
            "edge",
            "train",
            "--samples",
            samples.to_str().unwrap(),
            "--out",
            model.to_str().unwrap(),
        ],
        None,
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    model
}

/// A room where a book, then a key ring, are put down, and the book taken.
fn scenario(dir: &TempDir, duration_s: f64, speedup: f64) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = format!(
        r#"
map = "{map}"
catalogue = "{cat}"
seed = 3
sampling_s = 2.0
duration_s = {duration_s}
speedup = {speedup}

[rig]
eye_m = [1.75, 2.5, 1.75]
target_m = [1.75, 1.35, 0.75]
hfov_deg = 60.0

[[put]]
at_s = 10.0
class = "book"
base_m = [1.45, 1.3, 0.75]
yaw_deg = 15.0
texture = "{photos}/starry_night.jpg"

[[put]]
at_s = 100.0
class = "keyring"
base_m = [2.1, 1.45, 0.75]
yaw_deg = 30.0
texture = "{photos}/board.jpg"

[[take]]
at_s = 160.0
class = "book"
"#,
        map = root.join("deploy/maps/lpr-1.toml").display(),
        cat = root.join("deploy/objects/catalogue.toml").display(),
        photos = PHOTOS,
    );
    let p = dir.path("scenario.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn node_args(connect: &[u16], scen: &Path, model: &Path, state: &Path) -> Vec<String> {
    let mut args = vec!["--home".to_string(), "nd".into(), "--no-multicast".into()];
    for p in connect {
        args.extend(["--connect".into(), endpoint(*p)]);
    }
    args.extend(
        [
            "edge",
            "dualcam",
            "--name",
            "cam1",
            "--sim",
            scen.to_str().unwrap(),
            "--model",
            model.to_str().unwrap(),
            "--state-dir",
            state.to_str().unwrap(),
            "--batch",
            "1",
        ]
        .map(String::from),
    );
    args
}

async fn node_status(s: &zenoh::Session) -> Option<EdgeStatus> {
    query_one::<EdgeStatus>(
        s,
        &EdgeStatusKey::new(id("nd"), id("cam1")).to_string(),
        None,
        T,
    )
    .await
    .ok()
}

/// A log without its colours.
fn plain(log: &str) -> String {
    let mut out = String::with_capacity(log.len());
    let mut chars = log.chars();
    while let Some(c) = chars.next() {
        if c == '\u{1b}' {
            for c in chars.by_ref() {
                if c.is_ascii_alphabetic() {
                    break;
                }
            }
        } else {
            out.push(c);
        }
    }
    out
}

/// The `local_id`s a node's log says it published.
fn published(log: &str) -> Vec<u64> {
    let log = plain(log);
    let mut ids: Vec<u64> = log
        .lines()
        .filter(|l| l.contains(" placed ") || l.contains(" taken "))
        .filter_map(|l| {
            let rest = &l[l.find("local_id=")? + "local_id=".len()..];
            rest.split(|c: char| !c.is_ascii_digit())
                .next()?
                .parse()
                .ok()
        })
        .collect();
    ids.sort_unstable();
    ids.dedup();
    ids
}

#[tokio::test(flavor = "multi_thread")]
async fn what_a_node_publishes_reaches_the_store_even_across_a_gateway_restart() {
    let dir = TempDir::new("restart");
    let model = train_model(&dir);
    let mut gw = GatewayProc::start(&dir, "nd", free_port(), &dir.path("store.db"));
    // The test listens too, so it hears the node while the gateway is down.
    let own = free_port();
    let s = homeseek_zenoh::SessionOptions::loopback(&[endpoint(own)], &[endpoint(gw.port)])
        .open()
        .await
        .unwrap();
    wait_for_role(&s, "nd", "gateway", Duration::from_secs(30)).await;
    let scen = scenario(&dir, 250.0, 10.0);
    let state = dir.path("cam1");
    let args = node_args(&[gw.port, own], &scen, &model, &state);
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut node = spawn(&refs, &dir.path("node.log"));
    let node_log = node.log.clone();
    let nlog = || std::fs::read_to_string(&node_log).unwrap_or_default();

    // The first event is in the store; then the gateway dies at once.
    until(
        "the book in the store",
        Duration::from_secs(90),
        &nlog,
        || async { latest(&s, "nd", "book").await.ok() },
    )
    .await;
    gw.proc.kill9();
    // The node goes on and publishes while no store hears it.
    let before = until(
        "an event published while the store is down",
        Duration::from_secs(90),
        &nlog,
        || async { node_status(&s).await.filter(|st| st.placed + st.taken >= 2) },
    )
    .await;
    gw.restart(&dir);
    // The node plays its scenario out and waits for every acknowledgement.
    let deadline = Instant::now() + Duration::from_secs(120);
    let exit = loop {
        if let Some(st) = node.child.try_wait().unwrap() {
            break st;
        }
        assert!(
            Instant::now() < deadline,
            "the node never ended:\n{}",
            nlog()
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    };
    let text = node.log_text();
    assert!(exit.success(), "{text}");
    let ids = published(&text);
    assert!(
        ids.len() as u64 >= before.placed + before.taken && ids.len() >= 3,
        "{ids:?}\n{text}"
    );
    assert!(text.contains("sending again"), "the node re-sent: {text}");
    assert!(!text.contains("stay on disk"), "{text}");
    let st = wait_stats(&s, "nd", "every published event", |st| {
        st.events == ids.len() as u64
    })
    .await;
    assert_eq!(st.events, ids.len() as u64);
    // Nothing is left to send.
    let left = std::fs::read_dir(state.join("unacked")).unwrap().count();
    assert_eq!(left, 0, "unacknowledged events left on disk");
}

#[tokio::test(flavor = "multi_thread")]
async fn feedback_forwarded_to_a_node_that_died_with_its_connection_open_is_lost() {
    let dir = TempDir::new("vanish");
    let model = train_model(&dir);
    let gw = GatewayProc::start(&dir, "nd", free_port(), &dir.path("store.db"));
    let s = session(&[gw.port]).await;
    wait_for_role(&s, "nd", "gateway", Duration::from_secs(30)).await;
    let scen = scenario(&dir, 7200.0, 20.0);
    let state = dir.path("cam1");
    let args = node_args(&[gw.port], &scen, &model, &state);
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut node = spawn(&refs, &dir.path("node-1.log"));
    let book = until(
        "the book in the store",
        Duration::from_secs(90),
        &|| node.log_text(),
        || async { latest(&s, "nd", "book").await.ok() },
    )
    .await;
    assert_eq!(book.sightings[0].node, id("cam1"));

    // The node freezes: its connection stays open, its token lingers.
    let pid = node.child.id().to_string();
    assert!(Command::new("kill")
        .args(["-STOP", &pid])
        .status()
        .unwrap()
        .success());
    let alive_key = NodeAliveKey::new(id("nd"), id("edge"), id("cam1")).to_string();
    let key = ObjectFeedbackKey::new(id("nd"), tag("book")).to_string();
    const N: u64 = 5;
    let t0 = now() - 60_000_000_000;
    for i in 0..N {
        let fb = Feedback {
            stamp_ns: Some(t0 + i),
            ..verdict_on(&book, Verdict::Valid)
        };
        let ack: FeedbackAck = query_one(&s, &key, Some(fb.encode()), T).await.unwrap();
        assert!(!ack.duplicate);
    }
    let lingering = homeseek_zenoh::alive(&s, &alive_key, Duration::from_millis(500))
        .await
        .unwrap();
    assert!(
        !lingering.is_empty(),
        "the frozen node's token should still linger while the forwards go out"
    );
    // No forward counts as delivered.
    wait_stats(&s, "nd", "every forward pending", |st| {
        st.pending_feedback == N
    })
    .await;
    // It dies for good; a new process takes its place.
    node.kill9();
    let mut node = spawn(&refs, &dir.path("node-2.log"));
    let log = || node.log_text();
    let st = until(
        "every forward acknowledged",
        Duration::from_secs(90),
        &log,
        || async {
            try_stats(&s, "nd")
                .await
                .ok()
                .filter(|st| st.pending_feedback == 0)
        },
    )
    .await;
    assert_eq!(st.feedback, N);
    let text = plain(&node.log_text());
    let applied: std::collections::BTreeSet<&str> = text
        .lines()
        .filter(|l| l.contains("feedback applied"))
        .filter_map(|l| l.split("forward_id=").nth(1)?.split_whitespace().next())
        .collect();
    assert_eq!(
        applied.len() as u64,
        N,
        "the new node got every forward: {text}"
    );
    node.kill9();
}
