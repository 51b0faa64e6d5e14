//! Home and cloud on real routers (issue 14): `homeseek deploy` makes a CA,
//! two homes, their devices and a family member; `homeseek router` runs the
//! cloud router and both home routers with the generated configurations
//! (mutual TLS, access control); `homeseek gateway` serves each home's
//! store. Every denial is a real attempt from the denied side, beside the
//! allowed counterpart, so a rule that denies everything cannot pass.

mod support;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use homeseek_keyexprs::agents::{FamilyAuth, Notice};
use homeseek_keyexprs::{EventKind, FeedbackAck, Location, Message, Verdict};
use homeseek_zenoh::{query_raw, QueryError, SessionOptions};
use support::*;

const SHORT: Duration = Duration::from_millis(1500);

fn deploy(args: &[&str]) -> String {
    let mut all = vec!["deploy"];
    all.extend_from_slice(args);
    let o = run(&all, None);
    assert!(
        o.status.success(),
        "homeseek {}: {}",
        all.join(" "),
        String::from_utf8_lossy(&o.stderr)
    );
    stdout(&o)
}

/// The ids of the plan's homes, in order.
fn home_ids(dir: &Path) -> Vec<String> {
    let plan: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("deployment.json")).unwrap())
            .unwrap();
    plan["homes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|h| h["id"].as_str().unwrap().to_owned())
        .collect()
}

/// A router from a generated configuration, up once it says so.
fn router(config: &Path, log: &Path) -> Proc {
    let out = log.with_extension("out");
    let p = spawn_with_stdout(&["router", "--config", config.to_str().unwrap()], log, &out);
    let until = Instant::now() + Duration::from_secs(30);
    while !std::fs::read_to_string(&out)
        .unwrap_or_default()
        .contains("running")
    {
        assert!(
            Instant::now() < until,
            "router {} never came up:\n{}",
            config.display(),
            std::fs::read_to_string(log).unwrap_or_default()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    p
}

/// A session from a generated client configuration (connect timeout cut
/// short for the sessions that must fail).
async fn open_as(config: &Path) -> zenoh::Result<zenoh::Session> {
    let mut c = SessionOptions {
        config_file: Some(config.to_owned()),
        mode: None,
        listen: vec![],
        connect: vec![],
        no_multicast: true,
    }
    .config()
    .unwrap();
    c.insert_json5("connect/timeout_ms", "3000").unwrap();
    zenoh::open(c).await
}

async fn must_open(config: &Path) -> zenoh::Session {
    open_as(config)
        .await
        .unwrap_or_else(|e| panic!("{} cannot connect: {e}", config.display()))
}

/// Every reply to a get (an error reply counts: someone answered).
async fn replies(
    s: &zenoh::Session,
    key: &str,
    payload: Option<Vec<u8>>,
    within: Duration,
) -> Vec<Result<(String, Vec<u8>), QueryError>> {
    query_raw(s, key, payload, within).await.unwrap()
}

/// Asks until someone answers (a router link may still be coming up).
async fn answered(
    s: &zenoh::Session,
    key: &str,
    within: Duration,
) -> Vec<Result<(String, Vec<u8>), QueryError>> {
    let until = Instant::now() + within;
    loop {
        let r = replies(s, key, None, SHORT).await;
        if !r.is_empty() {
            return r;
        }
        assert!(
            Instant::now() < until,
            "nobody answered {key} within {within:?}"
        );
    }
}

fn location(r: &[Result<(String, Vec<u8>), QueryError>]) -> Location {
    let (_, bytes) = r
        .iter()
        .find_map(|x| x.as_ref().ok())
        .unwrap_or_else(|| panic!("no location in {r:?}"));
    Location::decode_reply(bytes, &homeseek_keyexprs::DecodeCtx::trusting())
        .unwrap()
        .msg
}

/// A minimal baseline JPEG header of `w` × `h` pixels (the gateway reads a
/// crop's size from its frame header).
fn jpeg(w: u16, h: u16, filler: usize) -> Vec<u8> {
    let mut b = vec![0xFF, 0xD8, 0xFF, 0xE0, 0x00, 0x10];
    b.extend_from_slice(b"JFIF\0\x01\x01\0\0\x01\0\x01\0\0");
    b.extend_from_slice(&[0xFF, 0xC0, 0x00, 0x11, 0x08]);
    b.extend_from_slice(&h.to_be_bytes());
    b.extend_from_slice(&w.to_be_bytes());
    b.extend_from_slice(&[3, 1, 0x22, 0, 2, 0x11, 1, 3, 0x11, 1]);
    b.extend(std::iter::repeat_n(0x55, filler));
    b.extend_from_slice(&[0xFF, 0xD9]);
    b
}

struct Deployment {
    dir: TempDir,
    a: String,
    b: String,
    cloud_port: u16,
    a_port: u16,
}

impl Deployment {
    fn new(name: &str) -> Self {
        let dir = TempDir::new(name);
        let (cloud_port, services_port, a_port, b_port) =
            (free_port(), free_port(), free_port(), free_port());
        let d = dir.path("plan");
        let ds = d.to_str().unwrap();
        deploy(&[
            "init",
            "--dir",
            ds,
            "--cloud-host",
            "localhost",
            "--tls-port",
            &cloud_port.to_string(),
            "--services-port",
            &services_port.to_string(),
            "--in-place",
        ]);
        for port in [a_port, b_port] {
            let out = deploy(&[
                "add-home",
                "--dir",
                ds,
                "--gateway-host",
                "localhost",
                "--lan-bind",
                "127.0.0.1",
                "--lan-port",
                &port.to_string(),
            ]);
            assert!(out.contains("restart"), "{out}");
        }
        let ids = home_ids(&d);
        for id in &ids {
            assert!(
                id.len() == 10 && id.starts_with("h-"),
                "a generated home id: {id}"
            );
        }
        assert_ne!(ids[0], ids[1]);
        let (a, b) = (ids[0].clone(), ids[1].clone());
        for (home, role, name, agents) in [
            (&a, "household", "laptop", None),
            (&a, "edge", "desk", None),
            (&a, "edge", "kitchen", None),
            (&a, "agent", "sim", Some("robot-a,ptz-se")),
            (&b, "household", "phone", None),
        ] {
            let mut args = vec![
                "add-device",
                "--dir",
                ds,
                "--home",
                home,
                "--role",
                role,
                "--name",
                name,
            ];
            if let Some(ag) = agents {
                args.extend(["--agents", ag]);
            }
            deploy(&args);
        }
        let out = deploy(&["add-member", "--dir", ds, "--home", &a, "--name", "ann"]);
        assert!(out.contains("family.json"), "{out}");
        Self {
            dir,
            a,
            b,
            cloud_port,
            a_port,
        }
    }

    fn plan(&self) -> PathBuf {
        self.dir.path("plan")
    }
    fn cloud_router(&self) -> PathBuf {
        self.plan().join("cloud/router/router.json5")
    }
    fn home_router(&self, home: &str) -> PathBuf {
        self.plan()
            .join(format!("homes/{home}/router/router.json5"))
    }
    fn device(&self, home: &str, name: &str) -> PathBuf {
        self.plan()
            .join(format!("homes/{home}/devices/{name}/client.json5"))
    }
    fn member(&self, home: &str, name: &str) -> PathBuf {
        self.plan()
            .join(format!("homes/{home}/family/{name}/client.json5"))
    }
    fn service(&self) -> PathBuf {
        self.plan().join("cloud/service/client.json5")
    }

    fn gateway(&self, home: &str) -> Proc {
        let bundle = self.plan().join(format!("homes/{home}/devices/gateway"));
        spawn(
            &[
                "--home",
                home,
                "--config",
                bundle.join("client.json5").to_str().unwrap(),
                "gateway",
                "--db",
                self.dir.path(&format!("{home}.db")).to_str().unwrap(),
                "--family",
                bundle.join("family.json").to_str().unwrap(),
            ],
            &self.dir.path(&format!("gateway-{home}.log")),
        )
    }

    /// A client configuration like `like`'s, with another bundle's
    /// certificate (to present one certificate where another belongs).
    fn with_cert_of(&self, like: &Path, bundle: &Path, name: &str) -> PathBuf {
        let mut v: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(like)
                .unwrap()
                .lines()
                .filter(|l| !l.starts_with("//"))
                .collect::<Vec<_>>()
                .join("\n"),
        )
        .unwrap();
        let tls = &mut v["transport"]["link"]["tls"];
        tls["connect_certificate"] = bundle.join("cert.pem").display().to_string().into();
        tls["connect_private_key"] = bundle.join("key.pem").display().to_string().into();
        let out = self.dir.path(name);
        std::fs::write(&out, v.to_string()).unwrap();
        out
    }
}

/// A sighting of `tags` by `node` of `home`, published by `s`.
async fn sight(s: &zenoh::Session, home: &str, node: &str, local_id: u64, tags: &[&str]) {
    put(
        s,
        home,
        &sighting(node, local_id, now(), EventKind::Placed, tags, None),
    )
    .await;
}

/// A queryable answering `bytes` on `key`, counting the queries it gets.
async fn serve(
    s: &zenoh::Session,
    key: &str,
    bytes: Vec<u8>,
) -> (zenoh::query::Queryable<()>, Arc<AtomicUsize>) {
    let n = Arc::new(AtomicUsize::new(0));
    let m = n.clone();
    let q = s
        .declare_queryable(key)
        .callback(move |q| {
            m.fetch_add(1, Ordering::SeqCst);
            let _ = zenoh::Wait::wait(q.reply(q.key_expr().clone(), bytes.clone()));
        })
        .await
        .unwrap();
    (q, n)
}

fn no_reply(r: &[Result<(String, Vec<u8>), QueryError>], what: &str) {
    assert!(r.is_empty(), "{what} was answered: {r:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn two_homes_one_cloud_and_a_family_member_on_real_routers() {
    let d = Deployment::new("deploy-cloud");
    let (a, b) = (d.a.as_str(), d.b.as_str());
    let mut cloud = router(&d.cloud_router(), &d.dir.path("cloud.log"));
    let _ra = router(&d.home_router(a), &d.dir.path("router-a.log"));
    let _rb = router(&d.home_router(b), &d.dir.path("router-b.log"));
    let _ga = d.gateway(a);
    let _gb = d.gateway(b);

    let laptop = must_open(&d.device(a, "laptop")).await;
    let desk = must_open(&d.device(a, "desk")).await;
    let phone = must_open(&d.device(b, "phone")).await;
    let svc = must_open(&d.service()).await;
    let ann = must_open(&d.member(a, "ann")).await;
    wait_for_role(&laptop, a, "gateway", Duration::from_secs(30)).await;
    wait_for_role(&phone, b, "gateway", Duration::from_secs(30)).await;

    // The desk reports the book; its crop is 20 × 30 px, its scene 640 × 480.
    let crop = jpeg(20, 30, 200);
    let scene = jpeg(640, 480, 30_000);
    let (_roo, _) = serve(
        &desk,
        &format!("homeseek/{a}/edge/desk/roo/*"),
        crop.clone(),
    )
    .await;
    let (_img, img_asked) = serve(
        &desk,
        &format!("homeseek/{a}/edge/desk/image/*"),
        scene.clone(),
    )
    .await;
    sight(&desk, a, "desk", 1, &["book"]).await;
    let book = format!("homeseek/{a}/objects/book");
    let until = Instant::now() + Duration::from_secs(30);
    while latest(&laptop, a, "book").await.is_err() {
        assert!(Instant::now() < until, "the store never had the book");
    }

    // ---- Through the cloud: what crosses, and what does not.
    // Allowed: the cloud's services and the family member get the book.
    let via_svc = location(&answered(&svc, &book, Duration::from_secs(30)).await);
    assert_eq!(via_svc.sightings[0].node.as_str(), "desk");
    let via_ann = location(&answered(&ann, &book, Duration::from_secs(30)).await);
    assert_eq!(via_ann.event_id, via_svc.event_id);
    // Allowed: the gateway's copy of the crop.
    let store_roo = format!("homeseek/{a}/store/roo/desk/1");
    let r = answered(&svc, &store_roo, Duration::from_secs(10)).await;
    assert_eq!(
        r[0].as_ref().unwrap().1,
        crop,
        "the crop crosses, as the gateway's copy"
    );
    // The gateway's code passes on crops only: a node that answers a scene
    // for its crop gets nothing out, though the household at home sees it.
    let kitchen = must_open(&d.device(a, "kitchen")).await;
    let (_k_roo, _) = serve(
        &kitchen,
        &format!("homeseek/{a}/edge/kitchen/roo/*"),
        scene.clone(),
    )
    .await;
    sight(&kitchen, a, "kitchen", 5, &["cup"]).await;
    let until = Instant::now() + Duration::from_secs(30);
    while latest(&laptop, a, "cup").await.is_err() {
        assert!(Instant::now() < until, "the store never had the cup");
    }
    let r = answered(
        &svc,
        &format!("homeseek/{a}/store/roo/kitchen/5"),
        Duration::from_secs(10),
    )
    .await;
    assert!(
        r.iter().all(|x| x
            .as_ref()
            .is_err_and(|e| matches!(e, QueryError::Remote(e) if e.error == "unknown_event"))),
        "a scene left through the gateway's crop copies: {:?}",
        r.iter()
            .map(|x| x.as_ref().map(|(_, b)| b.len()))
            .collect::<Vec<_>>()
    );
    let r = replies(
        &laptop,
        &format!("homeseek/{a}/edge/kitchen/roo/5"),
        None,
        SHORT,
    )
    .await;
    assert_eq!(r[0].as_ref().unwrap().1.len(), scene.len());
    // Denied: full scenes, from the cloud and from the family member; the
    // household at home gets it.
    let image = format!("homeseek/{a}/edge/desk/image/1");
    no_reply(
        &replies(&svc, &image, None, SHORT).await,
        "the cloud's get of a scene",
    );
    no_reply(
        &replies(&ann, &image, None, SHORT).await,
        "the family's get of a scene",
    );
    assert_eq!(
        img_asked.load(Ordering::SeqCst),
        0,
        "no scene query reached the desk"
    );
    let r = replies(&laptop, &image, None, SHORT).await;
    assert_eq!(r.len(), 1, "the household at home sees the scene");
    // Denied: the node's own crop key (only the gateway's checked copies cross).
    let edge_roo = format!("homeseek/{a}/edge/desk/roo/1");
    no_reply(
        &replies(&svc, &edge_roo, None, SHORT).await,
        "the cloud's get of a node's crop",
    );
    assert_eq!(replies(&laptop, &edge_roo, None, SHORT).await.len(), 1);

    // Denied: the cloud writes the store with the acknowledged feedback get.
    let loc = latest(&laptop, a, "book").await.unwrap();
    let invalid = verdict_on(&loc, Verdict::Invalid).encode();
    let fb = format!("homeseek/{a}/objects/book/feedback");
    no_reply(
        &replies(&svc, &fb, Some(invalid.clone()), SHORT).await,
        "the cloud's feedback get",
    );
    no_reply(
        &replies(&ann, &fb, Some(invalid.clone()), SHORT).await,
        "the family's feedback get",
    );
    assert_eq!(
        latest(&laptop, a, "book").await.unwrap().event_id,
        loc.event_id,
        "the book is still where it was"
    );
    // Allowed: the household's feedback get is acknowledged.
    homeseek_zenoh::query_one::<FeedbackAck>(
        &laptop,
        &fb,
        Some(verdict_on(&loc, Verdict::Valid).encode()),
        Duration::from_secs(10),
    )
    .await
    .expect("the household's feedback is acknowledged");
    // Denied: the cloud commands an agent, or puts on a search session's keys.
    let agent = must_open(&d.device(a, "sim")).await;
    let (_search_q, search_asked) = serve(
        &agent,
        &format!("homeseek/{a}/agents/robot-a/search"),
        b"accepted".to_vec(),
    )
    .await;
    let search_key = format!("homeseek/{a}/agents/robot-a/search");
    no_reply(
        &replies(&svc, &search_key, Some(vec![1, 2, 3]), SHORT).await,
        "the cloud's search request to an agent",
    );
    assert_eq!(search_asked.load(Ordering::SeqCst), 0);
    let gw_dev = must_open(&d.device(a, "gateway")).await;
    assert_eq!(
        replies(&gw_dev, &search_key, Some(vec![1, 2, 3]), SHORT)
            .await
            .len(),
        1,
        "the gateway (the tier manager's identity) commands the agent"
    );
    assert_eq!(search_asked.load(Ordering::SeqCst), 1);

    // ---- Family search: only signed with the member's search token.
    let token_file = d.plan().join(format!("homes/{a}/family/ann/token"));
    let token = std::fs::read_to_string(&token_file)
        .unwrap()
        .trim()
        .to_owned();
    let notices = Arc::new(std::sync::Mutex::new(Vec::<Notice>::new()));
    let seen = notices.clone();
    let _notify = ann
        .declare_subscriber(format!("homeseek/{a}/notify"))
        .callback(move |s| {
            if let Ok(n) = Notice::decode(
                &s.payload().to_bytes(),
                &homeseek_keyexprs::DecodeCtx::trusting(),
            ) {
                seen.lock().unwrap().push(n.msg);
            }
        })
        .await
        .unwrap();
    let fam = format!("homeseek/{a}/family/search/book");
    let signed = |token: &str, stamp_ns: u64, params: &str| {
        FamilyAuth {
            member: id("ann"),
            stamp_ns,
            mac: homeseek_manager::family::mac(
                token,
                &id(a),
                &tag("book"),
                &id("ann"),
                stamp_ns,
                params,
            )
            .unwrap(),
        }
        .encode()
    };
    // The cloud's services cannot reach it at all (the cloud router).
    no_reply(
        &replies(&svc, &fam, Some(signed(&token, now(), "")), SHORT).await,
        "a cloud service's family search",
    );
    // Through Ann's link: a made-up token, none, or a request the cloud
    // replays, are refused by the tier manager.
    let refused = |r: Vec<Result<(String, Vec<u8>), QueryError>>, what: &str| match r.as_slice() {
        [Err(QueryError::Remote(e))] => assert_eq!(e.error, "unauthorised", "{what}: {e:?}"),
        other => panic!("{what}: {other:?}"),
    };
    refused(
        replies(
            &ann,
            &fam,
            Some(signed(&"0".repeat(64), now(), "")),
            Duration::from_secs(5),
        )
        .await,
        "a made-up token",
    );
    refused(
        replies(&ann, &fam, None, Duration::from_secs(5)).await,
        "no FamilyAuth",
    );
    let once = signed(&token, now(), "wait_s=30");
    let sel = format!("{fam}?wait_s=30");
    let r = replies(&ann, &sel, Some(once.clone()), Duration::from_secs(20)).await;
    assert!(r.len() == 1 && r[0].is_ok(), "a signed request: {r:?}");
    refused(
        replies(&ann, &sel, Some(once), Duration::from_secs(5)).await,
        "the same request again",
    );
    // The cloud's services cannot reach the home's own search key either.
    no_reply(
        &replies(&svc, &format!("homeseek/{a}/search/book"), None, SHORT).await,
        "the cloud's search/<tag> get",
    );
    // Ann's own command: `homeseek search --as-member`, the Notice, and the
    // notify that crosses to her.
    let ann_cfg = d.member(a, "ann");
    let o = run(
        &[
            "--home",
            a,
            "--config",
            ann_cfg.to_str().unwrap(),
            "search",
            "book",
            "--as-member",
            "ann",
            "--token-file",
            token_file.to_str().unwrap(),
            "--wait-s",
            "20",
            "--json",
        ],
        None,
    );
    assert!(
        o.status.success(),
        "{}\n{}",
        stdout(&o),
        String::from_utf8_lossy(&o.stderr)
    );
    let n: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(n["found"], true, "{n}");
    assert_eq!(n["tier"], 1, "{n}");
    let o = run(
        &[
            "--home",
            a,
            "--config",
            ann_cfg.to_str().unwrap(),
            "search",
            "book",
            "--as-member",
            "bob",
            "--token-file",
            token_file.to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(o.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("refused"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let until = Instant::now() + Duration::from_secs(10);
    while notices.lock().unwrap().is_empty() {
        assert!(
            Instant::now() < until,
            "no notify reached the family member"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }

    // ---- Home B cannot reach home A: not from its own router, not through
    // the cloud with its home certificate.
    answered(
        &phone,
        &format!("homeseek/{b}/objects/book"),
        Duration::from_secs(10),
    )
    .await;
    no_reply(
        &replies(&phone, &book, None, SHORT).await,
        "home B's get of home A's book",
    );
    let b_on_cloud = d.with_cert_of(
        &d.member(a, "ann"),
        &d.plan().join(format!("homes/{b}/router")),
        "b-on-cloud.json5",
    );
    let b_cloud = must_open(&b_on_cloud).await;
    answered(
        &b_cloud,
        &format!("homeseek/{b}/objects/book"),
        Duration::from_secs(10),
    )
    .await;
    no_reply(
        &replies(&b_cloud, &book, None, SHORT).await,
        "home B's certificate asking the cloud for A's book",
    );
    no_reply(
        &replies(&ann, &format!("homeseek/{b}/objects/book"), None, SHORT).await,
        "A's family member asking for B's book",
    );

    // Writes across: home B's certificate and the cloud publish a sighting
    // into home A; a tap in home A hears neither, and hears A's own.
    let tap_seen = Arc::new(std::sync::Mutex::new(Vec::<String>::new()));
    let t = tap_seen.clone();
    let _tap = gw_dev
        .declare_subscriber(format!("homeseek/{a}/edge/*/event"))
        .callback(move |s| t.lock().unwrap().push(s.key_expr().to_string()))
        .await
        .unwrap();
    // The tap is live once it hears the desk.
    let heard = |n: usize| {
        let tap_seen = tap_seen.clone();
        async move {
            let until = Instant::now() + Duration::from_secs(2);
            while tap_seen.lock().unwrap().len() < n && Instant::now() < until {
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
            tap_seen.lock().unwrap().len() >= n
        }
    };
    let mut local_id = 10;
    loop {
        sight(&desk, a, "desk", local_id, &["keys"]).await;
        local_id += 1;
        if heard(1).await {
            break;
        }
        assert!(local_id < 30, "the tap never heard the desk");
    }
    let fake = sighting("kitchen", 77, now(), EventKind::Placed, &["keys"], None);
    put(&b_cloud, a, &fake).await;
    put(&svc, a, &fake).await;
    put(&phone, a, &fake).await;
    // Both paths have carried what was sent before: the desk's next sighting
    // reached the tap, and the cloud's next get reached home A.
    let before = tap_seen.lock().unwrap().len();
    sight(&desk, a, "desk", local_id, &["keys"]).await;
    assert!(
        heard(before + 1).await,
        "the desk's sighting never reached the tap"
    );
    answered(&svc, &book, Duration::from_secs(10)).await;
    answered(
        &b_cloud,
        &format!("homeseek/{b}/objects/book"),
        Duration::from_secs(10),
    )
    .await;
    let taps = tap_seen.lock().unwrap().clone();
    assert!(
        taps.iter().all(|k| k.ends_with("/edge/desk/event")),
        "the tap heard a write from outside: {taps:?}"
    );
    let keys = location(
        &answered(
            &laptop,
            &format!("homeseek/{a}/objects/keys"),
            Duration::from_secs(10),
        )
        .await,
    );
    assert!(
        keys.sightings.iter().all(|s| s.node.as_str() == "desk"),
        "a fake kitchen sighting: {:?}",
        keys.sightings
    );

    // ---- Who may connect at all.
    // A second deployment's CA: its member certificate is refused by both
    // routers; so are no certificate and plain TCP.
    let other = d.dir.path("other-plan");
    deploy(&[
        "init",
        "--dir",
        other.to_str().unwrap(),
        "--cloud-host",
        "localhost",
        "--in-place",
    ]);
    let other_home = {
        deploy(&["add-home", "--dir", other.to_str().unwrap()]);
        home_ids(&other)[0].clone()
    };
    deploy(&[
        "add-member",
        "--dir",
        other.to_str().unwrap(),
        "--home",
        &other_home,
        "--name",
        "eve",
    ]);
    let eve_bundle = other.join(format!("homes/{other_home}/family/eve"));
    let eve = d.with_cert_of(&d.member(a, "ann"), &eve_bundle, "eve.json5");
    assert!(
        open_as(&eve).await.is_err(),
        "a certificate of another CA reached the cloud router"
    );
    let eve_home = d.with_cert_of(&d.device(a, "laptop"), &eve_bundle, "eve-home.json5");
    assert!(
        open_as(&eve_home).await.is_err(),
        "a certificate of another CA reached the home router"
    );
    for (port, what) in [(d.cloud_port, "cloud"), (d.a_port, "home")] {
        // No certificate at all.
        let mut c = SessionOptions {
            config_file: Some(d.member(a, "ann")),
            mode: None,
            listen: vec![],
            connect: vec![],
            no_multicast: true,
        }
        .config()
        .unwrap();
        c.insert_json5("connect/endpoints", &format!("[\"tls/localhost:{port}\"]"))
            .unwrap();
        c.insert_json5("connect/timeout_ms", "3000").unwrap();
        c.insert_json5("transport/link/tls/enable_mtls", "false")
            .unwrap();
        assert!(
            zenoh::open(c).await.is_err(),
            "no certificate reached the {what} router"
        );
        // Plain TCP on the TLS port.
        let tcp = SessionOptions {
            config_file: None,
            mode: Some(homeseek_zenoh::Mode::Client),
            listen: vec![],
            connect: vec![format!("tcp/127.0.0.1:{port}")],
            no_multicast: true,
        };
        let mut c = tcp.config().unwrap();
        c.insert_json5("connect/timeout_ms", "3000").unwrap();
        assert!(
            zenoh::open(c).await.is_err(),
            "plain TCP reached the {what} router"
        );
    }

    // ---- A new home restarts the cloud router: the others reconnect by
    // themselves, and what home A did meanwhile is all there.
    let out = deploy(&[
        "add-home",
        "--dir",
        d.plan().to_str().unwrap(),
        "--gateway-host",
        "localhost",
    ]);
    assert!(out.contains("restart"), "{out}");
    cloud.term();
    sight(&desk, a, "desk", 3, &["phone"]).await; // the home is whole without the cloud
    let until = Instant::now() + Duration::from_secs(30);
    while latest(&laptop, a, "phone").await.is_err() {
        assert!(Instant::now() < until, "home A's store never had the phone");
    }
    cloud = router(&d.cloud_router(), &d.dir.path("cloud-2.log"));
    let svc = must_open(&d.service()).await;
    let phone_loc = location(
        &answered(
            &svc,
            &format!("homeseek/{a}/objects/phone"),
            Duration::from_secs(60),
        )
        .await,
    );
    assert_eq!(
        phone_loc.sightings[0].local_id, 3,
        "home A's link came back by itself"
    );
    answered(
        &svc,
        &format!("homeseek/{b}/objects/book"),
        Duration::from_secs(60),
    )
    .await;
    // Ann's session reconnects too.
    location(&answered(&ann, &book, Duration::from_secs(60)).await);

    // ---- Revoking the family member: her certificate still connects, and
    // her link then carries nothing; the services still get through.
    let token_file_copy = d.dir.path("ann-token");
    std::fs::copy(&token_file, &token_file_copy).unwrap();
    let ann_copy = copy_bundle(
        &d.plan().join(format!("homes/{a}/family/ann")),
        &d.dir.path("ann-copy"),
    );
    let out = deploy(&[
        "revoke",
        "--dir",
        d.plan().to_str().unwrap(),
        "--home",
        a,
        "--member",
        "ann",
    ]);
    assert!(
        out.contains("revoked: ") && out.contains(".family.ann"),
        "{out}"
    );
    // The member's bundle is gone from the plan; she keeps her copy.
    assert!(!d.member(a, "ann").exists());
    drop(ann);
    cloud.term();
    let _cloud = router(&d.cloud_router(), &d.dir.path("cloud-3.log"));
    let svc = must_open(&d.service()).await;
    answered(&svc, &book, Duration::from_secs(60)).await;
    let ann_again = must_open(&ann_copy).await;
    no_reply(
        &replies(&ann_again, &book, None, SHORT).await,
        "a revoked member's get",
    );
    let r = replies(&ann_again, &fam, Some(signed(&token, now(), "")), SHORT).await;
    no_reply(&r, "a revoked member's family search");
    // Her command says so.
    let o = run(
        &[
            "--home",
            a,
            "--config",
            ann_copy.to_str().unwrap(),
            "search",
            "book",
            "--as-member",
            "ann",
            "--token-file",
            token_file_copy.to_str().unwrap(),
            "--timeout",
            "2",
        ],
        None,
    );
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}

/// A copy of a client bundle in `to`, its configuration naming the copy's
/// files: what a member keeps after the installer's plan forgets her.
fn copy_bundle(from: &Path, to: &Path) -> PathBuf {
    std::fs::create_dir_all(to).unwrap();
    for f in ["ca.pem", "cert.pem", "key.pem"] {
        std::fs::copy(from.join(f), to.join(f)).unwrap();
    }
    let text = std::fs::read_to_string(from.join("client.json5"))
        .unwrap()
        .replace(from.to_str().unwrap(), to.to_str().unwrap());
    std::fs::write(to.join("client.json5"), text).unwrap();
    to.join("client.json5")
}
