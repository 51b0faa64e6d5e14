//! `homeseek cloud …` as processes: a worker serving a home, a folder of
//! labelled crops uploaded to it, an image recognised, and the home
//! forgotten once the worker has stopped (refused while it runs).

mod support;

use std::time::Duration;

use homeseek_keyexprs::keys::CloudWorkersAll;
use support::*;

fn photo(name: &str) -> std::path::PathBuf {
    std::path::Path::new("/usr/share/doc/opencv-doc/examples/data").join(name)
}

/// A photo as a crop's JPEG (at most 400 px a side) and its size.
fn crop_of(name: &str) -> (Vec<u8>, u32, u32) {
    let m = homeseek_dualcam::image::read(&photo(name)).unwrap();
    homeseek_cloud::fit_jpeg(&m, 400).unwrap()
}

/// An installer's folder, `DIR/crops/<tag>/<photo>` for each pair.
fn crops_folder(dir: &TempDir, of: &[(&str, &str)]) -> std::path::PathBuf {
    let crops = dir.path("crops");
    for (tag, file) in of {
        std::fs::create_dir_all(crops.join(tag)).unwrap();
        std::fs::copy(photo(file), crops.join(tag).join(file)).unwrap();
    }
    crops
}

/// `homeseek ARGS`, talking to the gateway.
fn cli_of(gw: &GatewayProc, args: &[&str]) -> std::process::Output {
    let mut all = gw.cli_flags();
    all.extend(args.iter().map(|a| a.to_string()));
    let all: Vec<&str> = all.iter().map(String::as_str).collect();
    run(&all, None)
}

/// The arguments of worker `w1` of home h1, connected to `ep`, its history in `data`.
fn worker_args(ep: &str, data: &std::path::Path) -> Vec<String> {
    [
        "--home",
        "h1",
        "--connect",
        ep,
        "--no-multicast",
        "cloud",
        "serve",
        "--worker",
        "w1",
        "--data",
    ]
    .iter()
    .map(|a| a.to_string())
    .chain([data.to_str().unwrap().to_owned()])
    .collect()
}

/// Worker `w1` (see [`worker_args`]), its log `DIR/<log>`.
fn worker_proc(dir: &TempDir, ep: &str, data: &std::path::Path, log: &str) -> Proc {
    let args = worker_args(ep, data);
    spawn(
        &args.iter().map(String::as_str).collect::<Vec<_>>(),
        &dir.path(log),
    )
}

/// Worker `w1` of homes h1 and h2 listening on `ep` (the only peer the
/// others connect to), its history in `data`, with `extra` flags.
fn serving_worker(dir: &TempDir, data: &std::path::Path, ep: &str, extra: &[&str]) -> Proc {
    let data = data.to_str().unwrap();
    let mut args = vec![
        "cloud",
        "serve",
        "--worker",
        "w1",
        "--homes",
        "h1,h2",
        "--data",
        data,
        "--listen",
        ep,
        "--no-multicast",
    ];
    args.extend_from_slice(extra);
    spawn(&args, &dir.path("worker.log"))
}

/// Waits for a worker's token of home h1.
async fn wait_worker(s: &zenoh::Session) {
    let key = CloudWorkersAll::new(id("h1")).to_string();
    assert!(homeseek_zenoh::wait_alive(s, &key, Duration::from_secs(60))
        .await
        .unwrap());
}

/// desk's placement `local_id` tagged `t` at `score`, its region `w` × `h`.
fn placement(
    local_id: u64,
    t: &str,
    score: f64,
    (w, h): (u32, u32),
) -> homeseek_keyexprs::ObjectEvent {
    let mut e = sighting(
        "desk",
        local_id,
        now(),
        homeseek_keyexprs::EventKind::Placed,
        &[t],
        None,
    );
    e.tags[0].score = score;
    e.roo = homeseek_keyexprs::Roo { x: 0, y: 0, w, h };
    e
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_home_uploads_its_crops_the_cloud_recognises_and_then_forgets_them() {
    let dir = TempDir::new("cloud");
    let data = dir.path("cloud-data");
    let port = free_port();
    let ep = endpoint(port);
    let mut worker = serving_worker(&dir, &data, &ep, &[]);
    let s = session(&[port]).await;
    let key = CloudWorkersAll::new(id("h1")).to_string();
    assert!(
        homeseek_zenoh::wait_alive(&s, &key, Duration::from_secs(60))
            .await
            .unwrap(),
        "no worker token; log:\n{}",
        worker.log_text()
    );
    // The installer's folder: one sub-folder per tag.
    let crops = crops_folder(
        &dir,
        &[
            ("box", "box.png"),
            ("house", "building.jpg"),
            ("graffiti", "graf1.png"),
        ],
    );
    let net = ["--home", "h1", "--connect", &ep, "--no-multicast"];
    let cli = |args: &[&str]| {
        let mut all: Vec<&str> = net.to_vec();
        all.extend_from_slice(args);
        run(&all, None)
    };
    let o = cli(&["cloud", "upload", crops.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        stdout(&o).contains("3 samples sent: 3 new"),
        "{}",
        stdout(&o)
    );
    let o = cli(&["cloud", "upload", crops.to_str().unwrap()]);
    assert!(
        stdout(&o).contains("0 new, 3 already held"),
        "{}",
        stdout(&o)
    );
    let o = cli(&[
        "cloud",
        "recognise",
        photo("box_in_scene.png").to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout(&o).starts_with("box: "), "{}", stdout(&o));
    // Nothing the home holds: not found (exit 3), said so.
    let o = cli(&["cloud", "recognise", photo("home.jpg").to_str().unwrap()]);
    assert_eq!(
        o.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("not sure"));
    // The other home served by the same worker holds nothing of h1's.
    let o = run(
        &[
            "--home",
            "h2",
            "--connect",
            &ep,
            "--no-multicast",
            "cloud",
            "recognise",
            photo("box_in_scene.png").to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(
        o.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // Forgetting is refused while the worker runs.
    let forget = [
        "--home",
        "h1",
        "cloud",
        "forget",
        "--data",
        data.to_str().unwrap(),
    ];
    let o = run(&forget, None);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("stop the workers"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(data.join("h1").exists());
    assert!(worker.term().success(), "{}", worker.log_text());
    let o = run(&forget, None);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout(&o).starts_with("forgot home h1: "), "{}", stdout(&o));
    assert!(!data.join("h1").exists());
    assert!(data.join("h2").exists(), "another home is kept");
    // No worker now: unreachable (exit 2).
    let o = cli(&[
        "--timeout",
        "1",
        "cloud",
        "recognise",
        photo("box.png").to_str().unwrap(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// Serves `jpeg` as the crop of `node`'s sighting `local_id`, as a node
/// does, counting the gets.
async fn serve_crop(
    s: &zenoh::Session,
    home: &str,
    node: &str,
    local_id: u64,
    jpeg: Vec<u8>,
) -> (
    zenoh::query::Queryable<()>,
    std::sync::Arc<std::sync::atomic::AtomicU64>,
) {
    let asked = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
    let count = asked.clone();
    let key = homeseek_keyexprs::keys::RooKey::new(id(home), id(node), local_id).to_string();
    let q = s
        .declare_queryable(key)
        .callback(move |q| {
            use zenoh::Wait;
            count.fetch_add(1, std::sync::atomic::Ordering::SeqCst);
            let _ = q.reply(q.key_expr().clone(), jpeg.clone()).wait();
        })
        .await
        .unwrap();
    (q, asked)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_gateway_asks_the_cloud_about_a_crop_its_node_did_not_know_and_stores_the_answer() {
    let dir = TempDir::new("gw-cloud");
    let port = free_port();
    let gw = GatewayProc::start_with(&dir, "h1", port, &dir.path("h1.db"), &["--cloud"]);
    let ep = endpoint(port);
    let data = dir.path("cloud-data");
    let _worker = worker_proc(&dir, &ep, &data, "worker.log");
    let s = session(&[port]).await;
    wait_for_role(&s, "h1", "gateway", Duration::from_secs(60)).await;
    wait_worker(&s).await;
    // The home's history: the box, the house, the graffiti.
    let crops = crops_folder(
        &dir,
        &[
            ("box", "box.png"),
            ("house", "building.jpg"),
            ("graffiti", "graf1.png"),
        ],
    );
    let o = cli_of(&gw, &["cloud", "upload", crops.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // A node that saw the box but did not know it (Algorithm 1 discarded
    // the region), and a node sure of a cup: only the first is asked about.
    let (jpeg, w, h) = crop_of("box_in_scene.png");
    let (_q7, asked7) = serve_crop(&s, "h1", "desk", 7, jpeg.clone()).await;
    let (_q6, asked6) = serve_crop(&s, "h1", "desk", 6, jpeg).await;
    put(&s, "h1", &placement(6, "cup", 0.9, (w, h))).await;
    put(&s, "h1", &placement(7, "unknown", 0.0, (w, h))).await;
    let loc = answer_of(&s, &gw, "box", 7).await;
    assert_eq!(loc.source, homeseek_keyexprs::Source::Cloud, "{loc:?}");
    assert_eq!(loc.tags, vec![tag("box"), tag("unknown")]);
    assert_eq!(loc.sightings.len(), 1);
    assert_eq!(
        (loc.sightings[0].node.as_str(), loc.sightings[0].local_id),
        ("desk", 7)
    );
    assert!(asked7.load(std::sync::atomic::Ordering::SeqCst) >= 1);
    // The sure sighting was committed before the unsure one and decided
    // in order: never asked about.
    assert_eq!(asked6.load(std::sync::atomic::Ordering::SeqCst), 0);
    assert_eq!(
        latest(&s, "h1", "cup").await.unwrap().source,
        homeseek_keyexprs::Source::Tracking
    );
    let log = gw.proc.log_text();
    assert!(log.contains("cloud answered"), "{log}");
    // `homeseek nodes` shows what the gateway knows of the cloud.
    let text = stdout(&cli_of(&gw, &["nodes"]));
    let cloud = text
        .lines()
        .find(|l| l.starts_with("cloud "))
        .unwrap_or_else(|| panic!("{text}"));
    assert!(cloud.contains("reachable, round trip"), "{cloud}");
    assert!(cloud.contains("1 worker (w1); 1 crops sent"), "{cloud}");
    assert!(cloud.contains("1 named by the cloud"), "{cloud}");
    assert!(
        text.lines().any(|l| l.trim_start().starts_with("desk/7 ")
            && l.contains("remote: expected gain")
            && l.contains("named it box")),
        "{text}"
    );
    // The answer is the store's: it outlives the gateway.
    let mut gw = gw;
    gw.restart(&dir);
    wait_for_role(&s, "h1", "gateway", Duration::from_secs(60)).await;
    let again = answer_of(&s, &gw, "box", 7).await;
    assert_eq!(
        (again.event_id, again.source),
        (loc.event_id, homeseek_keyexprs::Source::Cloud)
    );
}

/// A TCP relay that can stop forwarding (holding what it has, the
/// connections left open): a stalled link.
struct StallRelay {
    port: u16,
    stalled: std::sync::Arc<std::sync::atomic::AtomicBool>,
}

impl StallRelay {
    fn start(to: u16) -> Self {
        use std::io::{Read, Write};
        use std::sync::atomic::Ordering;
        let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
        let port = l.local_addr().unwrap().port();
        let stalled = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let flag = stalled.clone();
        std::thread::spawn(move || {
            for conn in l.incoming() {
                let Ok(down) = conn else { return };
                let Ok(up) = std::net::TcpStream::connect(("127.0.0.1", to)) else {
                    continue;
                };
                for (mut from, mut into) in [
                    (down.try_clone().unwrap(), up.try_clone().unwrap()),
                    (up, down),
                ] {
                    let flag = flag.clone();
                    std::thread::spawn(move || {
                        let mut buf = [0u8; 16 * 1024];
                        loop {
                            while flag.load(Ordering::SeqCst) {
                                std::thread::sleep(Duration::from_millis(5));
                            }
                            let n = match from.read(&mut buf) {
                                Ok(0) | Err(_) => break,
                                Ok(n) => n,
                            };
                            while flag.load(Ordering::SeqCst) {
                                std::thread::sleep(Duration::from_millis(5));
                            }
                            if into.write_all(&buf[..n]).is_err() {
                                break;
                            }
                        }
                        let _ = into.shutdown(std::net::Shutdown::Both);
                    });
                }
            }
        });
        Self { port, stalled }
    }
    fn stall(&self, on: bool) {
        self.stalled.store(on, std::sync::atomic::Ordering::SeqCst);
    }
}

/// Waits for the gateway's log line about sighting `desk/<local_id>` that
/// says one of `what`.
async fn logged(gw: &GatewayProc, local_id: u64, what: &[&str], within: Duration) {
    let until = std::time::Instant::now() + within;
    let id = format!("local_id={local_id}");
    loop {
        let log = gw.proc.log_text();
        if log
            .lines()
            .any(|l| l.contains(&id) && what.iter().any(|w| l.contains(w)))
        {
            return;
        }
        assert!(
            std::time::Instant::now() < until,
            "no {what:?} for {local_id}:\n{log}"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// Puts unsure sightings of the box from `first` on, one at a time, its
/// crop served, until the cloud names one (each is asked about once, and
/// the gateway holds the cloud unreachable until a probe, every 5 s,
/// answers again); the one named.
async fn until_named(
    s: &zenoh::Session,
    gw: &GatewayProc,
    first: u64,
    served: &mut Vec<(
        zenoh::query::Queryable<()>,
        std::sync::Arc<std::sync::atomic::AtomicU64>,
    )>,
) -> u64 {
    let (jpeg, w, h) = crop_of("box_in_scene.png");
    let until = std::time::Instant::now() + Duration::from_secs(90);
    let mut local_id = first;
    loop {
        served.push(serve_crop(s, "h1", "desk", local_id, jpeg.clone()).await);
        put(s, "h1", &placement(local_id, "unknown", 0.0, (w, h))).await;
        answer_of(s, gw, "unknown", local_id).await;
        // The decision is logged once made: named, or not.
        logged(
            gw,
            local_id,
            &["cloud answered", "cloud: local", "no cloud worker answered"],
            Duration::from_secs(60),
        )
        .await;
        let t = std::time::Instant::now() + Duration::from_secs(10);
        while std::time::Instant::now() < t {
            if let Ok(b) = latest(s, "h1", "box").await {
                if b.sightings.iter().any(|x| x.local_id == local_id) {
                    return local_id;
                }
            }
            if !gw.proc.log_text().lines().any(|l| {
                l.contains(&format!("local_id={local_id}")) && l.contains("cloud answered")
            }) {
                break;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        assert!(
            std::time::Instant::now() < until,
            "the cloud is never asked again:\n{}",
            gw.proc.log_text()
        );
        local_id += 1;
    }
}

/// The answer for `t` once it is the one of sighting `desk/<local_id>`.
async fn answer_of(
    s: &zenoh::Session,
    gw: &GatewayProc,
    t: &str,
    local_id: u64,
) -> homeseek_keyexprs::Location {
    let until = std::time::Instant::now() + Duration::from_secs(60);
    loop {
        if let Ok(l) = latest(s, "h1", t).await {
            if l.sightings.iter().any(|x| x.local_id == local_id) {
                return l;
            }
        }
        assert!(
            std::time::Instant::now() < until,
            "{t} never answered with {local_id}:\n{}",
            gw.proc.log_text()
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_home_answers_alone_when_the_cloud_stalls_or_dies_and_asks_again_once_it_is_back() {
    let dir = TempDir::new("gw-cloud-gone");
    let port = free_port();
    let gw = GatewayProc::start_with(&dir, "h1", port, &dir.path("h1.db"), &["--cloud"]);
    let relay = StallRelay::start(port);
    let data = dir.path("cloud-data");
    let relay_ep = endpoint(relay.port);
    let mut worker = worker_proc(&dir, &relay_ep, &data, "worker-1.log");
    let s = session(&[port]).await;
    wait_for_role(&s, "h1", "gateway", Duration::from_secs(60)).await;
    wait_worker(&s).await;
    let crops = crops_folder(&dir, &[("box", "box.png")]);
    assert!(cli_of(&gw, &["cloud", "upload", crops.to_str().unwrap()])
        .status
        .success());
    let (jpeg, w, h) = crop_of("box_in_scene.png");
    let key = CloudWorkersAll::new(id("h1")).to_string();
    let mut crops_served = Vec::new();
    let unsure = |local_id: u64| placement(local_id, "unknown", 0.0, (w, h));
    for i in 1..=2 {
        crops_served.push(serve_crop(&s, "h1", "desk", i, jpeg.clone()).await);
    }
    // The link works: the cloud names the box.
    put(&s, "h1", &unsure(1)).await;
    assert_eq!(
        answer_of(&s, &gw, "box", 1).await.source,
        homeseek_keyexprs::Source::Cloud
    );
    // The link stalls (the relay holds everything, the connection open):
    // the sighting is the store's at once, as the node said it, and the
    // cloud's try ends within its bound (one worker, 2 s), locally.
    relay.stall(true);
    let sent = std::time::Instant::now();
    put(&s, "h1", &unsure(2)).await;
    let local = answer_of(&s, &gw, "unknown", 2).await;
    assert_eq!(local.source, homeseek_keyexprs::Source::Tracking);
    logged(
        &gw,
        2,
        &["no cloud worker answered"],
        Duration::from_secs(30),
    )
    .await;
    let bound = sent.elapsed();
    relay.stall(false);
    // The bound: one worker, one try of 2 s (`cloud/README.md`), with room
    // for a loaded machine. What it checks is that the try ends, locally.
    assert!(bound < Duration::from_secs(15), "{bound:?}");
    // Healed before zenoh's lease ran out: unsure sightings go up again.
    let named = until_named(&s, &gw, 3, &mut crops_served).await;
    assert_eq!(
        answer_of(&s, &gw, "box", named).await.source,
        homeseek_keyexprs::Source::Cloud
    );
    // The worker dies: its token goes, and the home does not wait on it.
    worker.kill9();
    let until = std::time::Instant::now() + Duration::from_secs(60);
    while !homeseek_zenoh::alive(&s, &key, Duration::from_secs(1))
        .await
        .unwrap()
        .is_empty()
    {
        assert!(
            std::time::Instant::now() < until,
            "the dead worker's token stays"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let dead = named + 1;
    crops_served.push(serve_crop(&s, "h1", "desk", dead, jpeg.clone()).await);
    put(&s, "h1", &unsure(dead)).await;
    assert_eq!(
        answer_of(&s, &gw, "unknown", dead).await.source,
        homeseek_keyexprs::Source::Tracking
    );
    logged(
        &gw,
        dead,
        &["no cloud worker answered", "cloud: local"],
        Duration::from_secs(30),
    )
    .await;
    // Back: the history it kept is used for the next sighting.
    let _worker = worker_proc(&dir, &relay_ep, &data, "worker-2.log");
    assert!(
        homeseek_zenoh::wait_alive(&s, &key, Duration::from_secs(60))
            .await
            .unwrap()
    );
    // The gateway may have counted it unreachable while it was gone (a
    // request, then its probes, missed); a probe finds it again, and then
    // an unsure sighting goes up.
    until_named(&s, &gw, dead + 1, &mut crops_served).await;
    eprintln!(
        "a stalled link's request ended locally {:.1} s after the sighting",
        bound.as_secs_f64()
    );
}

/// `ExecStart` of the shipped worker unit, for worker `name` and `homes`,
/// with its configuration and data paths moved to `config` and `data`.
fn unit_command(
    name: &str,
    homes: &str,
    config: &std::path::Path,
    data: &std::path::Path,
) -> Vec<String> {
    let unit = std::fs::read_to_string(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("deploy/systemd/homeseek-cloud@.service"),
    )
    .unwrap();
    let exec = unit
        .lines()
        .find_map(|l| l.strip_prefix("ExecStart="))
        .expect("the unit has an ExecStart");
    let exec = exec
        .replace("%i", name)
        .replace("${HOMESEEK_CLOUD_HOMES}", homes)
        .replace("/etc/homeseek/cloud/client.json5", config.to_str().unwrap())
        .replace("/var/lib/homeseek-cloud", data.to_str().unwrap());
    let mut words = exec.split_whitespace().map(str::to_owned);
    assert_eq!(words.next().as_deref(), Some("/usr/local/bin/homeseek"));
    words.collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn workers_on_two_linked_cloud_routers_both_answer_a_home_as_their_units_run_them() {
    let dir = TempDir::new("cloud-two-hosts");
    let (pa, pb) = (free_port(), free_port());
    let write = |name: &str, text: String| {
        let p = dir.path(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let router = |listen: u16, connect: Option<u16>| {
        let connect = connect.map_or(String::new(), |p| {
            format!(r#"connect: {{ endpoints: ["tcp/127.0.0.1:{p}"] }},"#)
        });
        format!(
            r#"{{ mode: "router", listen: {{ endpoints: ["tcp/127.0.0.1:{listen}"] }}, {connect}
                scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }} }}"#
        )
    };
    // Two cloud hosts: B's router links to A's, as deploy/README.md says.
    let ra = write("router-a.json5", router(pa, None));
    let rb = write("router-b.json5", router(pb, Some(pa)));
    let _router_a = spawn(
        &["--config", ra.to_str().unwrap(), "router"],
        &dir.path("router-a.log"),
    );
    let _router_b = spawn(
        &["--config", rb.to_str().unwrap(), "router"],
        &dir.path("router-b.log"),
    );
    let client_of = |p: u16| {
        format!(
            r#"{{ mode: "client", connect: {{ endpoints: ["tcp/127.0.0.1:{p}"], timeout_ms: 10000, exit_on_failure: false }},
                scouting: {{ multicast: {{ enabled: false }}, gossip: {{ enabled: false }} }} }}"#
        )
    };
    let ca = write("client-a.json5", client_of(pa));
    let cb = write("client-b.json5", client_of(pb));
    // One worker on each host, each with its own data, run as its unit says.
    let wa = unit_command("w1", "h1", &ca, &dir.path("data-a"));
    let wb = unit_command("w2", "h1", &cb, &dir.path("data-b"));
    let _w1 = spawn(
        &wa.iter().map(String::as_str).collect::<Vec<_>>(),
        &dir.path("w1.log"),
    );
    let _w2 = spawn(
        &wb.iter().map(String::as_str).collect::<Vec<_>>(),
        &dir.path("w2.log"),
    );
    // The home reaches host A only.
    let s = homeseek_zenoh::SessionOptions {
        config_file: Some(ca.clone()),
        ..Default::default()
    }
    .open()
    .await
    .unwrap();
    let mut cfg = homeseek_cloud::ClientConfig::new(id("h1"));
    cfg.try_timeout = Duration::from_secs(5);
    let c = homeseek_cloud::CloudClient::new(&s, cfg).await.unwrap();
    let until = std::time::Instant::now() + Duration::from_secs(60);
    while c.workers().len() < 2 {
        assert!(
            std::time::Instant::now() < until,
            "workers seen: {:?}",
            c.workers()
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    // An upload reaches every worker of the home: each host keeps a copy.
    let up = homeseek_keyexprs::cloud::CloudSamples {
        node: id("installer"),
        samples: vec![homeseek_keyexprs::cloud::CloudSample {
            id: 1,
            tag: tag("box"),
            stamp_ns: now(),
            jpeg: crop_of("box.png").0,
        }],
    };
    c.upload(&up).await.unwrap();
    let (jpeg, w, h) = crop_of("box_in_scene.png");
    let mut by = std::collections::BTreeSet::new();
    for local_id in 0..40u64 {
        let crop = homeseek_keyexprs::cloud::CloudCrop {
            node: id("desk"),
            local_id,
            roo: homeseek_keyexprs::Roo { x: 0, y: 0, w, h },
            jpeg: jpeg.clone(),
        };
        let a = c.recognise(&crop).await.unwrap().answer;
        if a.tag.as_ref().map(|t| t.as_str()) == Some("box") {
            by.insert(a.worker.to_string());
        }
        if by.len() == 2 {
            break;
        }
    }
    assert_eq!(by.len(), 2, "both hosts' workers name the box: {by:?}");
}

/// The gateway's view of the cloud, once `ok` holds of it.
async fn cloud_status_when(
    s: &zenoh::Session,
    gw: &GatewayProc,
    what: &str,
    ok: impl Fn(&homeseek_keyexprs::cloud::CloudStatus) -> bool,
) -> homeseek_keyexprs::cloud::CloudStatus {
    let until = std::time::Instant::now() + Duration::from_secs(60);
    loop {
        if let Ok(st) = try_stats(s, "h1").await {
            if let Some(c) = st.cloud.filter(|c| ok(c)) {
                return c;
            }
        }
        assert!(
            std::time::Instant::now() < until,
            "never {what}:\n{}",
            gw.proc.log_text()
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// desk's placement `local_id` of a box (its region `w` × `h`), stored by
/// the gateway and confirmed by the person; its answer.
async fn confirm_box(
    s: &zenoh::Session,
    gw: &GatewayProc,
    local_id: u64,
    (w, h): (u32, u32),
) -> homeseek_keyexprs::Location {
    put(s, "h1", &placement(local_id, "box", 0.9, (w, h))).await;
    let loc = answer_of(s, gw, "box", local_id).await;
    homeseek_zenoh::client::give_feedback(
        s,
        &id("h1"),
        &loc,
        homeseek_keyexprs::Verdict::Valid,
        now(),
        Duration::from_secs(10),
    )
    .await
    .unwrap();
    loc
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_confirmed_sighting_reaches_the_clouds_history_once_through_a_partition_and_a_restart() {
    let dir = TempDir::new("gw-cloud-learn");
    let port = free_port();
    let db = dir.path("h1.db");
    let mut gw = GatewayProc::start_with(&dir, "h1", port, &db, &["--cloud"]);
    let s = session(&[port]).await;
    wait_for_role(&s, "h1", "gateway", Duration::from_secs(60)).await;
    // A node sure of a box; the person confirms it. No cloud yet.
    let (jpeg, w, h) = crop_of("box.png");
    let (_q, _) = serve_crop(&s, "h1", "desk", 3, jpeg).await;
    let loc = confirm_box(&s, &gw, 3, (w, h)).await;
    // The labelled crop waits in the gateway's outbox, on disk.
    cloud_status_when(&s, &gw, "a sample waiting", |c| c.samples_waiting == 1).await;
    // The gateway dies with it waiting, and comes back.
    gw.proc.kill9();
    let gw = GatewayProc::start_with(&dir, "h1", port, &db, &["--cloud"]);
    wait_for_role(&s, "h1", "gateway", Duration::from_secs(60)).await;
    cloud_status_when(&s, &gw, "the sample still waiting", |c| {
        c.samples_waiting == 1
    })
    .await;
    // The cloud comes up: the gateway's next probe finds it and the sample goes up.
    let data = dir.path("cloud-data");
    let ep = endpoint(port);
    let _worker = worker_proc(&dir, &ep, &data, "worker.log");
    cloud_status_when(&s, &gw, "the outbox emptied", |c| {
        c.samples_waiting == 0 && c.reachable
    })
    .await;
    // Once in the cloud's history: the box in the scene is named from it.
    let scene = photo("box_in_scene.png");
    let ask = ["cloud", "recognise", scene.to_str().unwrap()];
    let o = cli_of(&gw, &ask);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = stdout(&o);
    assert!(
        text.starts_with("box: ") && text.contains(" 1 samples compared"),
        "{text}"
    );
    // Confirmed again (the same verdict, sent anew): still one sample.
    homeseek_zenoh::client::give_feedback(
        &s,
        &id("h1"),
        &loc,
        homeseek_keyexprs::Verdict::Valid,
        now(),
        Duration::from_secs(10),
    )
    .await
    .unwrap();
    let until = std::time::Instant::now() + Duration::from_secs(30);
    loop {
        let log = gw.proc.log_text();
        if log.matches("labelled samples stored in the cloud").count() >= 2 {
            assert!(log.contains("new=0"), "{log}");
            break;
        }
        assert!(std::time::Instant::now() < until, "{log}");
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let o = cli_of(&gw, &ask);
    assert!(stdout(&o).contains(" 1 samples compared"), "{}", stdout(&o));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sighting_confirmed_before_its_crop_can_be_had_reaches_the_cloud_though_the_gateway_is_killed_at_once(
) {
    let dir = TempDir::new("gw-cloud-wanted");
    let port = free_port();
    let db = dir.path("h1.db");
    let mut gw = GatewayProc::start_with(&dir, "h1", port, &db, &["--cloud"]);
    let s = session(&[port]).await;
    wait_for_role(&s, "h1", "gateway", Duration::from_secs(60)).await;
    // A node sure of a box, not serving its crop (asleep); the person confirms it.
    let (jpeg, w, h) = crop_of("box.png");
    confirm_box(&s, &gw, 5, (w, h)).await;
    // Killed the moment the feedback is acknowledged: the sample was on
    // disk before the acknowledgement.
    gw.proc.kill9();
    let (_q, _) = serve_crop(&s, "h1", "desk", 5, jpeg).await;
    let gw = GatewayProc::start_with(&dir, "h1", port, &db, &["--cloud"]);
    wait_for_role(&s, "h1", "gateway", Duration::from_secs(60)).await;
    let data = dir.path("cloud-data");
    let _worker = worker_proc(&dir, &endpoint(port), &data, "worker.log");
    cloud_status_when(&s, &gw, "the outbox emptied", |c| {
        c.samples_waiting == 0 && c.reachable
    })
    .await;
    let scene = photo("box_in_scene.png");
    let o = cli_of(&gw, &["cloud", "recognise", scene.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = stdout(&o);
    assert!(
        text.starts_with("box: ") && text.contains(" 1 samples compared"),
        "{text}"
    );
}

/// A node's status in `home`, once `ok` holds of it.
async fn edge_status_when(
    s: &zenoh::Session,
    home: &str,
    node: &Proc,
    what: &str,
    ok: impl Fn(&homeseek_keyexprs::edge::EdgeStatus) -> bool,
) -> homeseek_keyexprs::edge::EdgeStatus {
    let key = homeseek_keyexprs::keys::EdgeStatusKey::new(id(home), id("cam1")).to_string();
    let until = std::time::Instant::now() + Duration::from_secs(90);
    loop {
        if let Ok(st) = homeseek_zenoh::query_one::<homeseek_keyexprs::edge::EdgeStatus>(
            s,
            &key,
            None,
            Duration::from_secs(2),
        )
        .await
        {
            if ok(&st) {
                return st;
            }
        }
        assert!(
            std::time::Instant::now() < until,
            "{home}'s node never {what}:\n{}",
            node.log_text()
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_homes_nodes_take_the_models_the_cloud_trains_on_their_own_history_and_refuse_a_bad_one(
) {
    let dir = TempDir::new("cloud-models");
    let data = dir.path("cloud-data");
    let port = free_port();
    let ep = endpoint(port);
    let mut worker = serving_worker(&dir, &data, &ep, &["--retrain-every", "off"]);
    let s = session(&[port]).await;
    for h in ["h1", "h2"] {
        let key = CloudWorkersAll::new(id(h)).to_string();
        assert!(
            homeseek_zenoh::wait_alive(&s, &key, Duration::from_secs(60))
                .await
                .unwrap(),
            "no worker token; log:\n{}",
            worker.log_text()
        );
    }
    // Each home's history: its own objects.
    let of = |home: &str, objects: &[(&str, &str)]| {
        let root = dir.path(&format!("crops-{home}"));
        for (tag, file) in objects {
            std::fs::create_dir_all(root.join(tag)).unwrap();
            std::fs::copy(photo(file), root.join(tag).join(file)).unwrap();
        }
        root
    };
    let homes = [
        (
            "h1",
            of("h1", &[("box", "box.png"), ("house", "building.jpg")]),
        ),
        (
            "h2",
            of("h2", &[("graffiti", "graf1.png"), ("fruit", "fruits.jpg")]),
        ),
    ];
    let cli = |home: &str, args: &[&str]| {
        let mut all = vec!["--home", home, "--connect", &ep, "--no-multicast"];
        all.extend_from_slice(args);
        run(&all, None)
    };
    // A node in each home, both named cam1, each with the starter model.
    let scen = desk_scenario(&dir, "idle.toml", 7200.0, 20.0, "");
    let node = |home: &str| {
        let state = dir.path(&format!("state-{home}"));
        spawn(
            &[
                "--home",
                home,
                "--connect",
                &ep,
                "--no-multicast",
                "edge",
                "dualcam",
                "--name",
                "cam1",
                "--sim",
                scen.to_str().unwrap(),
                "--model",
                "household",
                "--state-dir",
                state.to_str().unwrap(),
            ],
            &dir.path(&format!("node-{home}.log")),
        )
    };
    let nodes = [node("h1"), node("h2")];
    for ((home, crops), n) in homes.iter().zip(&nodes) {
        let st = edge_status_when(&s, home, n, "reported", |_| true).await;
        assert_eq!(st.model_version, None, "{st:?}");
        let out = cli(
            home,
            &["cloud", "upload", crops.to_str().unwrap(), "--node", "cam1"],
        );
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
    // Every node that has asked: each home's cam1 (it asked when it started
    // or when the worker's token appeared).
    for (home, _) in &homes {
        let until = std::time::Instant::now() + Duration::from_secs(60);
        let done = loop {
            let out = cli(home, &["cloud", "retrain"]);
            if out.status.success() {
                break stdout(&out);
            }
            assert!(
                std::time::Instant::now() < until,
                "{}\n{}",
                String::from_utf8_lossy(&out.stderr),
                worker.log_text()
            );
            tokio::time::sleep(Duration::from_millis(200)).await;
        };
        assert!(
            done.contains("cam1: model version 1 trained on 2 samples"),
            "{done}"
        );
    }
    for ((home, crops), n) in homes.iter().zip(&nodes) {
        let st = edge_status_when(&s, home, n, "took model 1", |st| {
            st.model_version == Some(1)
        })
        .await;
        assert_eq!(st.clusters, 2, "{st:?}");
        assert_eq!(st.model_refused, None);
        // Its model is its own home's objects, kept in its state directory.
        let kept = homeseek_dualcam::model::Model::from_bytes(
            &std::fs::read(dir.path(&format!("state-{home}")).join("model.cbor")).unwrap(),
        )
        .unwrap();
        let mut tags: Vec<String> = kept.clusters().iter().map(|c| c.tag.clone()).collect();
        tags.sort();
        let mut want: Vec<String> = std::fs::read_dir(crops)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        want.sort();
        assert_eq!(tags, want, "{home}");
        assert_eq!(kept.cloud_version(), Some(1));
    }
    // A model that does not read, offered as version 5: refused by name,
    // and h1's node goes on with version 1.
    let bad = homeseek_keyexprs::cloud::CloudModel {
        node: id("cam1"),
        version: 5,
        trained_ns: now(),
        samples: 2,
        model: b"not a model".to_vec(),
    };
    let served = bad.clone();
    let _fake = s
        .declare_queryable("homeseek/h1/cloud/models/cam1")
        .callback(move |q| {
            let _ = homeseek_zenoh::reply(&q, q.key_expr().as_str(), &served);
        })
        .await
        .unwrap();
    homeseek_zenoh::publish(
        &s,
        "homeseek/h1/cloud/model-ready/cam1",
        &homeseek_keyexprs::cloud::CloudModelReady {
            node: id("cam1"),
            version: 5,
            bytes: 11,
        },
    )
    .await
    .unwrap();
    let st = edge_status_when(&s, "h1", &nodes[0], "refused model 5", |st| {
        st.model_refused.is_some()
    })
    .await;
    let why = st.model_refused.clone().unwrap();
    assert!(why.starts_with("version 5: model:"), "{why}");
    assert_eq!(st.model_version, Some(1), "{st:?}");
    // The home is forgotten once its worker stops: samples and models gone,
    // the other home's kept.
    drop(_fake);
    worker.term();
    let out = cli("h1", &["cloud", "forget", "--data", data.to_str().unwrap()]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!data.join("h1").exists());
    let h2 = homeseek_cloud::history::History::open(&data, &id("h2")).unwrap();
    assert_eq!(h2.latest_model(&id("cam1")).unwrap().unwrap().version, 1);
    s.close().await.unwrap();
}
