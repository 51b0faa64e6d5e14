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
    // zenoh's own words on links, for a failure's message.
    let p = Proc {
        child: std::process::Command::new(BIN)
            .args(["router", "--config", config.to_str().unwrap()])
            .env("HOMESEEK_LOG", "info,zenoh=info")
            .stdin(std::process::Stdio::null())
            .stdout(std::fs::File::create(&out).unwrap())
            .stderr(std::fs::File::create(log).unwrap())
            .spawn()
            .unwrap(),
        log: log.to_owned(),
    };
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

/// [`answered`], or the routers' logs when nobody does.
async fn answered_or_logs(
    s: &zenoh::Session,
    key: &str,
    within: Duration,
    logs: &[PathBuf],
) -> Vec<Result<(String, Vec<u8>), QueryError>> {
    let until = Instant::now() + within;
    loop {
        let r = replies(s, key, None, SHORT).await;
        if !r.is_empty() {
            return r;
        }
        if Instant::now() > until {
            let text: Vec<String> = logs
                .iter()
                .map(|l| {
                    let t = std::fs::read_to_string(l).unwrap_or_default();
                    let tail: Vec<&str> = t.lines().rev().take(40).collect();
                    format!(
                        "== {}\n{}",
                        l.display(),
                        tail.into_iter().rev().collect::<Vec<_>>().join("\n")
                    )
                })
                .collect();
            panic!(
                "nobody answered {key} within {within:?}\n{}",
                text.join("\n")
            );
        }
    }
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

/// The store's answer for `t` once it has one.
async fn stored(s: &zenoh::Session, home: &str, t: &str) -> Location {
    let until = Instant::now() + Duration::from_secs(30);
    loop {
        if let Ok(l) = latest(s, home, t).await {
            return l;
        }
        assert!(Instant::now() < until, "the store never had the {t}");
    }
}

/// The household's `valid` for the location's first sighting, acknowledged.
async fn valid_feedback(s: &zenoh::Session, key: &str, loc: &Location) {
    homeseek_zenoh::query_one::<FeedbackAck>(
        s,
        key,
        Some(verdict_on(loc, Verdict::Valid).encode()),
        Duration::from_secs(10),
    )
    .await
    .expect("the household's feedback is acknowledged");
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
    // One scan: its header, then `filler` bytes of entropy-coded data.
    b.extend_from_slice(&[0xFF, 0xDA, 0x00, 0x08, 0x01, 0x01, 0x00, 0x00, 0x3F, 0x00]);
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
    b_port: u16,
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
            b_port,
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
    stored(&laptop, a, "book").await;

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
    let r = answered(&ann, &store_roo, Duration::from_secs(10)).await;
    assert_eq!(
        r[0].as_ref().unwrap().1,
        crop,
        "the family member gets the crop too"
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
    stored(&laptop, a, "cup").await;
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
    valid_feedback(&laptop, &fb, &loc).await;
    // Denied: the cloud commands an agent, or puts on a search session's
    // keys. The allowed counterpart goes first each time, so the agent's
    // declarations have reached the routers when the denied one is tried.
    let agent = must_open(&d.device(a, "sim")).await;
    let search_key = format!("homeseek/{a}/agents/robot-a/search");
    let (_search_q, search_asked) = serve(&agent, &search_key, b"accepted".to_vec()).await;
    let gw_dev = must_open(&d.device(a, "gateway")).await;
    let until = Instant::now() + Duration::from_secs(10);
    while replies(&gw_dev, &search_key, Some(vec![1, 2, 3]), SHORT)
        .await
        .is_empty()
    {
        assert!(
            Instant::now() < until,
            "the gateway (the tier manager's identity) never reached the agent"
        );
    }
    let n = search_asked.load(Ordering::SeqCst);
    no_reply(
        &replies(&svc, &search_key, Some(vec![1, 2, 3]), SHORT).await,
        "the cloud's search request to an agent",
    );
    assert_eq!(search_asked.load(Ordering::SeqCst), n);
    let (_cancel_sub, cancels) = recorder(&agent, &format!("homeseek/{a}/search/*/cancel")).await;
    let (_poim_sub, poims) = recorder(&agent, &format!("homeseek/{a}/search/*/poim/*")).await;
    let cancel_key = format!("homeseek/{a}/search/1/cancel");
    let poim_key = format!("homeseek/{a}/search/1/poim/robot-a");
    until_recorded(&laptop, &cancel_key, &cancels).await;
    until_recorded(&gw_dev, &poim_key, &poims).await;
    svc.put(&cancel_key, b"from the cloud".to_vec())
        .await
        .unwrap();
    svc.put(
        format!("homeseek/{a}/search/1/poim/robot-a"),
        b"from the cloud".to_vec(),
    )
    .await
    .unwrap();
    answered(&svc, &book, Duration::from_secs(10)).await; // the cloud's link has carried the puts
    until_recorded(&laptop, &cancel_key, &cancels).await;
    until_recorded(&gw_dev, &poim_key, &poims).await;
    assert!(
        !poims.lock().unwrap().iter().any(|p| p == "from the cloud"),
        "the cloud's intent reached the agent"
    );
    assert!(
        !cancels
            .lock()
            .unwrap()
            .iter()
            .any(|p| p == "from the cloud"),
        "the cloud's cancel reached the agent"
    );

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
    // Ann's request has come through: the cloud's services cannot reach
    // it at all (the cloud router), nor the home's own search key, which
    // the household reaches.
    no_reply(
        &replies(&svc, &fam, Some(signed(&token, now(), "")), SHORT).await,
        "a cloud service's family search",
    );
    let home_search = format!("homeseek/{a}/search/book?wait_s=20");
    let r = replies(&laptop, &home_search, None, Duration::from_secs(30)).await;
    assert!(
        r.len() == 1 && r[0].is_ok(),
        "the household's search/<tag>: {r:?}"
    );
    no_reply(
        &replies(&svc, &home_search, None, SHORT).await,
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
    // The cloud's own keys cross: a marker the cloud's service puts after
    // its fake reaches the gateway's session over the same links (service →
    // cloud router → home router → gateway session), so the fake, had it
    // been let through, would have come first.
    let (_cloud_tap, cloud_heard) = recorder(&gw_dev, &format!("homeseek/{a}/cloud/**")).await;
    until_recorded(&svc, &format!("homeseek/{a}/cloud/marker"), &cloud_heard).await;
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
    // Each home's devices trust their home's CA alone: home B's router
    // cannot pass for home A's, nor B's phone get into A's router.
    let to_b = d.dir.path("laptop-to-b.json5");
    std::fs::write(
        &to_b,
        std::fs::read_to_string(d.device(a, "laptop"))
            .unwrap()
            .replace(
                &format!("localhost:{}", d.a_port),
                &format!("localhost:{}", d.b_port),
            ),
    )
    .unwrap();
    assert!(
        open_as(&to_b).await.is_err(),
        "home A's laptop accepted home B's router"
    );
    // (B's phone's certificate, presented with A's laptop's trust in A's router.)
    let to_a = d.with_cert_of(
        &d.device(a, "laptop"),
        &d.plan().join(format!("homes/{b}/devices/phone")),
        "phone-to-a.json5",
    );
    assert!(
        open_as(&to_a).await.is_err(),
        "home A's router accepted home B's phone"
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
    stored(&laptop, a, "phone").await;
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
    // Her name is never given again: her certificate still chains to the CA.
    let o = run(
        &[
            "deploy",
            "add-member",
            "--dir",
            d.plan().to_str().unwrap(),
            "--home",
            a,
            "--name",
            "ann",
        ],
        None,
    );
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("was revoked"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        out.contains("family.json"),
        "the gateway's copy is named: {out}"
    );
    // The member's bundle is gone from the plan; she keeps her copy.
    assert!(!d.member(a, "ann").exists());
    drop(ann);
    cloud.term();
    let _cloud = router(&d.cloud_router(), &d.dir.path("cloud-3.log"));
    let svc = must_open(&d.service()).await;
    answered_or_logs(
        &svc,
        &book,
        Duration::from_secs(60),
        &[d.dir.path("router-a.log"), d.dir.path("cloud-3.log")],
    )
    .await;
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

/// Every key a tap session of the gateway's identity hears under the home.
async fn tap(
    s: &zenoh::Session,
    home: &str,
) -> (
    zenoh::pubsub::Subscriber<()>,
    Arc<std::sync::Mutex<Vec<String>>>,
) {
    let seen = Arc::new(std::sync::Mutex::new(Vec::<String>::new()));
    let t = seen.clone();
    let sub = s
        .declare_subscriber(format!("homeseek/{home}/**"))
        .callback(move |s| t.lock().unwrap().push(s.key_expr().to_string()))
        .await
        .unwrap();
    (sub, seen)
}

/// Puts `key` from `s` until the tap hears it (the tap's subscription has
/// reached the router); returns how many keys the tap holds then.
async fn until_heard(
    s: &zenoh::Session,
    key: &str,
    seen: &Arc<std::sync::Mutex<Vec<String>>>,
) -> usize {
    let until = Instant::now() + Duration::from_secs(20);
    loop {
        s.put(key, b"ping".to_vec()).await.unwrap();
        let round = Instant::now() + Duration::from_millis(500);
        while Instant::now() < round {
            if seen.lock().unwrap().iter().any(|k| k == key) {
                return seen.lock().unwrap().len();
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        assert!(Instant::now() < until, "the tap never heard {key}");
    }
}

/// The home network as the intruder probed it, now with every device
/// authenticated by its own certificate: each probe fails for the device that
/// may not do it, beside the device that may.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_home_network_lets_each_device_do_only_its_own_part() {
    let dir = TempDir::new("deploy-home");
    let plan = dir.path("plan");
    let ps = plan.to_str().unwrap();
    let lan = free_port();
    deploy(&[
        "init",
        "--dir",
        ps,
        "--cloud-host",
        "localhost",
        "--tls-port",
        &free_port().to_string(),
        "--services-port",
        &free_port().to_string(),
        "--in-place",
    ]);
    // The home's key is made where it lives (here, its router's bundle) and
    // only its certificate request goes to the installer.
    let a = "h-5eca1ed0";
    let key_dir = plan.join(format!("homes/{a}/router"));
    let out = deploy(&["request", "--cn", a, "--out", key_dir.to_str().unwrap()]);
    assert!(out.contains("request.pem"), "{out}");
    let key_before = std::fs::read_to_string(key_dir.join("key.pem")).unwrap();
    let csr = key_dir.join("request.pem");
    // A request for another name is refused.
    let o = run(
        &[
            "deploy",
            "add-home",
            "--dir",
            ps,
            "--id",
            "h-0ther000",
            "--csr",
            csr.to_str().unwrap(),
        ],
        None,
    );
    assert!(!o.status.success());
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("must be `h-0ther000`"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    deploy(&[
        "add-home",
        "--dir",
        ps,
        "--id",
        a,
        "--csr",
        csr.to_str().unwrap(),
        "--gateway-host",
        "localhost",
        "--lan-bind",
        "127.0.0.1",
        "--lan-port",
        &lan.to_string(),
    ]);
    assert_eq!(home_ids(&plan), vec![a.to_string()]);
    assert_eq!(
        std::fs::read_to_string(key_dir.join("key.pem")).unwrap(),
        key_before,
        "the home's own key is kept"
    );
    for (role, name, agents) in [
        ("household", "laptop", None),
        ("edge", "desk", None),
        ("edge", "kitchen", None),
        (
            "agent",
            "sim",
            Some("ptz-evi-d100-0,ptz-evi-d100-1,robot-ubot5"),
        ),
    ] {
        let mut args = vec![
            "add-device",
            "--dir",
            ps,
            "--home",
            a,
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
    let dev = |n: &str| plan.join(format!("homes/{a}/devices/{n}/client.json5"));
    let home_router = router(
        &plan.join(format!("homes/{a}/router/router.json5")),
        &dir.path("router.log"),
    );
    let gw_bundle = plan.join(format!("homes/{a}/devices/gateway"));
    let _gw = spawn(
        &[
            "--home",
            a,
            "--config",
            gw_bundle.join("client.json5").to_str().unwrap(),
            "gateway",
            "--db",
            dir.path("a.db").to_str().unwrap(),
        ],
        &dir.path("gateway.log"),
    );
    let laptop = must_open(&dev("laptop")).await;
    let desk = must_open(&dev("desk")).await;
    let kitchen = must_open(&dev("kitchen")).await;
    let agent = must_open(&dev("sim")).await;
    let gw_dev = must_open(&dev("gateway")).await;
    wait_for_role(&laptop, a, "gateway", Duration::from_secs(30)).await;
    let k = |rest: &str| format!("homeseek/{a}/{rest}");
    let (_tap, heard) = tap(&gw_dev, a).await;
    until_heard(&desk, &k("edge/desk/status"), &heard).await;

    // A fake sighting: the kitchen publishes as the desk. Its own, after it,
    // arrives; the fake never does.
    let fake = sighting("desk", 77, now(), EventKind::Placed, &["keys"], None);
    put(&kitchen, a, &fake).await;
    homeseek_zenoh::publish(&kitchen, &k("edge/desk/event"), &fake)
        .await
        .unwrap();
    sight(&kitchen, a, "kitchen", 1, &["keys"]).await;
    let keys = stored(&laptop, a, "keys").await;
    assert_eq!(keys.sightings.len(), 1);
    assert_eq!(
        keys.sightings[0].node.as_str(),
        "kitchen",
        "not by desk #77"
    );
    // The tap (its own session) has heard the kitchen's own sighting, put
    // after the fakes on the same link: had a fake been let through, the
    // tap would hold it.
    let until = Instant::now() + Duration::from_secs(10);
    while !heard
        .lock()
        .unwrap()
        .iter()
        .any(|x| x.ends_with("/edge/kitchen/event"))
    {
        assert!(Instant::now() < until, "the tap never heard the kitchen");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(!heard
        .lock()
        .unwrap()
        .iter()
        .any(|k| k.ends_with("/edge/desk/event")));

    // The desk's book, its crop and its scene.
    let (_roo, _) = serve(&desk, &k("edge/desk/roo/*"), jpeg(20, 30, 100)).await;
    let (_img, img_asked) = serve(&desk, &k("edge/desk/image/*"), jpeg(640, 480, 30_000)).await;
    sight(&desk, a, "desk", 1, &["book"]).await;
    let book = stored(&laptop, a, "book").await;
    // Scenes and crops: another camera and an agent get nothing; the
    // household does.
    for (who, s) in [("the kitchen", &kitchen), ("an agent", &agent)] {
        no_reply(
            &replies(s, &k("edge/desk/image/1"), None, SHORT).await,
            &format!("{who}'s get of the desk's scene"),
        );
        no_reply(
            &replies(s, &k("edge/desk/roo/1"), None, SHORT).await,
            &format!("{who}'s get of the desk's crop"),
        );
    }
    assert_eq!(img_asked.load(Ordering::SeqCst), 0);
    assert_eq!(
        replies(&laptop, &k("edge/desk/image/1"), None, SHORT)
            .await
            .len(),
        1
    );
    assert_eq!(img_asked.load(Ordering::SeqCst), 1);

    // An `invalid` from a camera (get or put) changes nothing; the
    // household's is acknowledged.
    let invalid = verdict_on(&book, Verdict::Invalid).encode();
    let fb = k("objects/book/feedback");
    no_reply(
        &replies(&kitchen, &fb, Some(invalid.clone()), SHORT).await,
        "a camera's feedback get",
    );
    kitchen.put(&fb, invalid.clone()).await.unwrap();
    let n = until_heard(&kitchen, &k("edge/kitchen/status"), &heard).await;
    assert!(
        !heard.lock().unwrap()[..n].iter().any(|x| x == &fb),
        "a camera's feedback put reached the store"
    );
    assert_eq!(
        latest(&laptop, a, "book").await.unwrap().event_id,
        book.event_id,
        "the book is not hidden"
    );
    valid_feedback(&laptop, &fb, &book).await;

    // Agents take requests from a tier manager only: the gateway's, or the
    // one `homeseek search` runs on a household device; not from a camera.
    let robot_search = k("agents/robot-ubot5/search");
    let (_search, asked) = serve(&agent, &robot_search, b"accepted".to_vec()).await;
    let until = Instant::now() + Duration::from_secs(10);
    while replies(&gw_dev, &robot_search, Some(vec![1]), SHORT)
        .await
        .is_empty()
    {
        assert!(
            Instant::now() < until,
            "the gateway never reached the agent"
        );
    }
    assert_eq!(
        replies(&laptop, &robot_search, Some(vec![1]), SHORT)
            .await
            .len(),
        1
    );
    let n = asked.load(Ordering::SeqCst);
    for (who, s) in [("the kitchen camera", &kitchen), ("the desk camera", &desk)] {
        no_reply(
            &replies(s, &robot_search, Some(vec![1]), SHORT).await,
            &format!("{who}'s request to the robot"),
        );
    }
    assert_eq!(asked.load(Ordering::SeqCst), n);
    drop(_search);

    // A queryable posing as the store: refused, so only the store answers.
    // Each spoofer then declares one it may; once that one answers, the
    // router has dealt with the spoof before it.
    let (_spoof, spoofed) = serve(&kitchen, &k("objects/**"), b"spoof".to_vec()).await;
    let (_spoof2, spoofed2) = serve(&laptop, &k("objects/**"), b"spoof".to_vec()).await;
    let (_spoof3, spoofed3) = serve(&agent, &k("cloud/**"), jpeg(640, 480, 30_000)).await;
    let (_ok1, _) = serve(&kitchen, &k("edge/kitchen/status"), b"ok".to_vec()).await;
    let (_ok2, _) = serve(&laptop, &k("search/1/looks"), b"ok".to_vec()).await;
    let (_ok3, _) = serve(&agent, &k("agents/robot-ubot5/caps"), b"ok".to_vec()).await;
    for key in [
        k("edge/kitchen/status"),
        k("search/1/looks"),
        k("agents/robot-ubot5/caps"),
    ] {
        answered(&gw_dev, &key, Duration::from_secs(10)).await;
    }
    // (A session's own queryable answers its own gets in the process: ask
    // from another device.)
    let r = replies(&gw_dev, &k("objects/book"), None, SHORT).await;
    assert_eq!(location(&r).event_id, book.event_id);
    assert!(
        r.iter()
            .all(|x| x.as_ref().map_or(true, |(_, b)| b != b"spoof")),
        "{r:?}"
    );
    assert_eq!(
        spoofed.load(Ordering::SeqCst),
        0,
        "the kitchen's spoof was asked"
    );
    assert_eq!(
        spoofed2.load(Ordering::SeqCst),
        0,
        "the laptop's spoof was asked"
    );
    // Nor may anyone but the gateway serve a key that crosses to the cloud.
    no_reply(
        &replies(&gw_dev, &k("cloud/x"), None, SHORT).await,
        "a device's queryable on cloud/**",
    );
    assert_eq!(spoofed3.load(Ordering::SeqCst), 0);
    drop((_ok1, _ok2, _ok3));

    // Tokens: a camera may declare only its own; nobody but the gateway a
    // gateway's; only an agent device its agents'. Each device declares the
    // token it may after the ones it may not: once that one shows, the
    // router has dealt with the others.
    let _fake_desk = homeseek_zenoh::declare_alive(&kitchen, &k("nodes/edge/desk"))
        .await
        .unwrap();
    let _fake_agent = homeseek_zenoh::declare_alive(&kitchen, &k("agents/fake"))
        .await
        .unwrap();
    let _own = homeseek_zenoh::declare_alive(&kitchen, &k("nodes/edge/kitchen"))
        .await
        .unwrap();
    let _fake_gw = homeseek_zenoh::declare_alive(&laptop, &k("nodes/gateway/fake"))
        .await
        .unwrap();
    let _owner = homeseek_zenoh::declare_alive(&laptop, &k("search/1/owner"))
        .await
        .unwrap();
    let _real_agent = homeseek_zenoh::declare_alive(&agent, &k("agents/robot-ubot5"))
        .await
        .unwrap();
    let until = Instant::now() + Duration::from_secs(10);
    loop {
        // Asked by another device: a session sees its own tokens locally.
        let alive = homeseek_zenoh::alive(&gw_dev, &k("**"), SHORT)
            .await
            .unwrap();
        let want = [
            k("nodes/edge/kitchen"),
            k("agents/robot-ubot5"),
            k("search/1/owner"),
        ];
        if want.iter().all(|w| alive.contains(w)) {
            for bad in ["nodes/edge/desk", "nodes/gateway/fake", "agents/fake"] {
                assert!(!alive.contains(&k(bad)), "{bad} is alive: {alive:?}");
            }
            break;
        }
        assert!(
            Instant::now() < until,
            "the devices' own tokens never showed: {alive:?}"
        );
    }
    let o = run(
        &[
            "--home",
            a,
            "--config",
            dev("laptop").to_str().unwrap(),
            "nodes",
        ],
        None,
    );
    let text = stdout(&o);
    assert!(
        text.contains("kitchen") && text.contains("robot-ubot5") && !text.contains("fake"),
        "{text}"
    );
    drop((_own, _fake_desk, _fake_gw, _fake_agent, _real_agent, _owner));

    // One put on edge/*/feedback from a camera reaches no node; the
    // gateway's to the desk does.
    let (_fb_sub, got) = recorder(&desk, &k("edge/desk/feedback")).await;
    until_recorded(&gw_dev, &k("edge/desk/feedback"), &got).await;
    kitchen
        .put(k("edge/*/feedback"), b"from the kitchen".to_vec())
        .await
        .unwrap();
    kitchen
        .put(k("edge/desk/feedback"), b"from the kitchen".to_vec())
        .await
        .unwrap();
    until_heard(&kitchen, &k("edge/kitchen/status"), &heard).await;
    // What the gateway sends after it arrives, so what came before has.
    until_recorded(&gw_dev, &k("edge/desk/feedback"), &got).await;
    assert!(
        !got.lock().unwrap().iter().any(|p| p == "from the kitchen"),
        "a camera's feedback reached the desk"
    );

    // Only the gateway publishes what crosses to the cloud: a household
    // device's `notify` never reaches the router's subscribers.
    laptop
        .put(k("notify"), b"from the laptop".to_vec())
        .await
        .unwrap();
    until_heard(&laptop, &k("search/9/cancel"), &heard).await;
    assert!(
        !heard.lock().unwrap().iter().any(|x| x == &k("notify")),
        "a household device's notify"
    );

    // A robot is stopped by the household (a person's phone, a console),
    // on its own key or the home's; not by a camera.
    for key in [k("estop"), k("agents/robot-ubot5/estop")] {
        let (_stop_sub, stops) = recorder(&agent, &key).await;
        until_recorded(&laptop, &key, &stops).await;
        kitchen
            .put(&key, b"from the kitchen".to_vec())
            .await
            .unwrap();
        until_heard(&kitchen, &k("edge/kitchen/status"), &heard).await;
        until_recorded(&laptop, &key, &stops).await;
        assert!(
            !stops
                .lock()
                .unwrap()
                .iter()
                .any(|p| p == "from the kitchen"),
            "a camera's e-stop on {key} reached the robot"
        );
    }

    // An agent may publish only its own agents' keys.
    agent
        .put(k("agents/ptz-x/progress"), b"x".to_vec())
        .await
        .unwrap();
    until_heard(&agent, &k("agents/robot-ubot5/progress"), &heard).await;
    assert!(!heard.lock().unwrap().iter().any(|x| x.contains("ptz-x")));
    drop(agent);

    // Revoking the laptop: the home router restarts with the new rules; the
    // laptop's certificate still connects and its link carries nothing; the
    // gateway reconnects by itself and the other devices still work.
    let laptop_copy = copy_bundle(
        &plan.join(format!("homes/{a}/devices/laptop")),
        &dir.path("laptop-copy"),
    );
    let out = deploy(&["revoke", "--dir", ps, "--home", a, "--device", "laptop"]);
    assert!(out.contains(&format!("{a}.household.laptop")), "{out}");
    drop(laptop);
    let mut home_router = home_router;
    home_router.term();
    let _router = router(
        &plan.join(format!("homes/{a}/router/router.json5")),
        &dir.path("router-2.log"),
    );
    let gw_dev = must_open(&dev("gateway")).await;
    location(&answered(&gw_dev, &k("objects/book"), Duration::from_secs(60)).await);
    let revoked = must_open(&laptop_copy).await;
    no_reply(
        &replies(&revoked, &k("objects/book"), None, SHORT).await,
        "a revoked laptop's get",
    );
    assert!(homeseek_zenoh::alive(&revoked, &k("nodes/**"), SHORT)
        .await
        .unwrap()
        .is_empty());
}

/// Every payload a subscription of `s` gets, as text.
async fn recorder(
    s: &zenoh::Session,
    key: &str,
) -> (
    zenoh::pubsub::Subscriber<()>,
    Arc<std::sync::Mutex<Vec<String>>>,
) {
    let got = Arc::new(std::sync::Mutex::new(Vec::<String>::new()));
    let g = got.clone();
    let sub = s
        .declare_subscriber(key)
        .callback(move |x| {
            g.lock()
                .unwrap()
                .push(String::from_utf8_lossy(&x.payload().to_bytes()).into_owned())
        })
        .await
        .unwrap();
    (sub, got)
}

/// Puts numbered markers on `key` from `s` until the recorder holds the
/// last one sent: everything `s` put there before has then arrived, or
/// never will.
async fn until_recorded(s: &zenoh::Session, key: &str, got: &Arc<std::sync::Mutex<Vec<String>>>) {
    static N: AtomicUsize = AtomicUsize::new(0);
    let until = Instant::now() + Duration::from_secs(20);
    loop {
        let marker = format!("marker {}", N.fetch_add(1, Ordering::SeqCst));
        s.put(key, marker.clone().into_bytes()).await.unwrap();
        let round = Instant::now() + Duration::from_millis(500);
        while Instant::now() < round {
            if got.lock().unwrap().contains(&marker) {
                return;
            }
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        assert!(
            Instant::now() < until,
            "nothing put on {key} was ever heard"
        );
    }
}

/// The whole product under the home's rules: `homeseek sim`, as the agent
/// device, finds the book for the household's `homeseek search`, every
/// process on its own certificate through the home router (a home of its
/// own, so nothing another test left bears on it).
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_search_under_the_home_rules_finds_the_book() {
    let dir = TempDir::new("deploy-search");
    let plan = dir.path("plan");
    let ps = plan.to_str().unwrap();
    let lan = free_port().to_string();
    let (tls, services) = (free_port().to_string(), free_port().to_string());
    deploy(&[
        "init",
        "--dir",
        ps,
        "--cloud-host",
        "localhost",
        "--tls-port",
        &tls,
        "--services-port",
        &services,
        "--in-place",
    ]);
    deploy(&[
        "add-home",
        "--dir",
        ps,
        "--gateway-host",
        "localhost",
        "--lan-bind",
        "127.0.0.1",
        "--lan-port",
        &lan,
    ]);
    let a = home_ids(&plan)[0].clone();
    let a = a.as_str();
    deploy(&[
        "add-device",
        "--dir",
        ps,
        "--home",
        a,
        "--role",
        "household",
        "--name",
        "laptop",
    ]);
    deploy(&[
        "add-device",
        "--dir",
        ps,
        "--home",
        a,
        "--role",
        "agent",
        "--name",
        "sim",
        "--agents",
        "ptz-evi-d100-0,ptz-evi-d100-1,robot-ubot5",
    ]);
    let dev = |n: &str| plan.join(format!("homes/{a}/devices/{n}/client.json5"));
    let _router = router(
        &plan.join(format!("homes/{a}/router/router.json5")),
        &dir.path("router.log"),
    );
    let gw_bundle = plan.join(format!("homes/{a}/devices/gateway"));
    let _gw = spawn(
        &[
            "--home",
            a,
            "--config",
            gw_bundle.join("client.json5").to_str().unwrap(),
            "gateway",
            "--db",
            dir.path("a.db").to_str().unwrap(),
        ],
        &dir.path("gateway.log"),
    );
    let laptop = must_open(&dev("laptop")).await;
    wait_for_role(&laptop, a, "gateway", Duration::from_secs(30)).await;
    let sim = spawn(
        &[
            "--home",
            a,
            "--config",
            dev("sim").to_str().unwrap(),
            "sim",
            "--map",
            "deploy/maps/flat-2room.toml",
            "--speedup",
            "0",
            "--seed",
            "3",
        ],
        &dir.path("sim.log"),
    );
    wait_for_agents(&laptop, a, 3).await;
    let o = run(
        &[
            "--home",
            a,
            "--config",
            dev("laptop").to_str().unwrap(),
            "search",
            "book",
            "--wait-s",
            "300",
            "--json",
        ],
        None,
    );
    let text = stdout(&o);
    let tail = |p: &Path| {
        let t = std::fs::read_to_string(p).unwrap_or_default();
        let lines: Vec<&str> = t.lines().collect();
        lines[lines.len().saturating_sub(40)..].join("\n")
    };
    assert!(
        o.status.success(),
        "{text}\n{}\n== sim\n{}\n== gateway\n{}",
        String::from_utf8_lossy(&o.stderr),
        tail(&sim.log),
        tail(&dir.path("gateway.log"))
    );
    let end = text.rfind('}').unwrap() + 1;
    let notice: serde_json::Value = serde_json::from_str(&text[..end]).unwrap();
    assert_eq!(notice["found"], true, "{notice}");
    assert!(notice["tier"].as_u64().unwrap() >= 2, "{notice}");
}
