//! The cloud worker over zenoh, on loopback peers: uploads stored durably
//! and acknowledged, crops recognised against every sample, scenes refused,
//! a stalled worker passed over, and a forgotten home gone.

use std::path::Path;
use std::time::{Duration, Instant};

use homeseek_cloud::history::{forget, home_dir, History};
use homeseek_cloud::{ClientConfig, CloudClient, CloudError, Worker, WorkerConfig};
use homeseek_cloud_recognise::retrain::RetrainParams;
use homeseek_cloud_recognise::GalleryParams;
use homeseek_dualcam::model::Model;
use homeseek_escalation::rendezvous;
use homeseek_keyexprs::cloud::{
    CloudCrop, CloudModel, CloudModelReady, CloudRetrain, CloudSample, CloudSamples,
};
use homeseek_keyexprs::keys::{CloudRecogniseKey, CloudWorkerKey};
use homeseek_keyexprs::{Id, Roo, Tag};
use homeseek_zenoh::SessionOptions;
use opencv::core::{Mat, Size, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};

fn id(s: &str) -> Id {
    Id::new(s).unwrap()
}

fn photo(name: &str) -> Mat {
    let p = Path::new("/usr/share/doc/opencv-doc/examples/data").join(name);
    let m = imgcodecs::imread(p.to_str().unwrap(), imgcodecs::IMREAD_COLOR).unwrap();
    assert!(
        !m.empty(),
        "{} is missing (Debian's opencv-doc)",
        p.display()
    );
    m
}

/// `m` as a JPEG at most 400 px a side (what a crop or a sample is).
fn jpeg(m: &Mat) -> (Vec<u8>, u32, u32) {
    let side = m.cols().max(m.rows()) as f64;
    let mut small = Mat::default();
    let f = (400.0 / side).min(1.0);
    imgproc::resize(m, &mut small, Size::new(0, 0), f, f, imgproc::INTER_AREA).unwrap();
    let mut buf = Vector::<u8>::new();
    let params = Vector::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, 85]);
    imgcodecs::imencode(".jpg", &small, &mut buf, &params).unwrap();
    (buf.to_vec(), small.cols() as u32, small.rows() as u32)
}

fn samples(node: &str, of: &[(u64, &str, &str)]) -> CloudSamples {
    CloudSamples {
        node: id(node),
        samples: of
            .iter()
            .map(|(i, tag, file)| CloudSample {
                id: *i,
                tag: Tag::new(tag).unwrap(),
                stamp_ns: 1_000 + i,
                jpeg: jpeg(&photo(file)).0,
            })
            .collect(),
    }
}

fn crop_of(file: &str, node: &str, local_id: u64) -> CloudCrop {
    let (jpeg, w, h) = jpeg(&photo(file));
    CloudCrop {
        node: id(node),
        local_id,
        roo: Roo { x: 0, y: 0, w, h },
        jpeg,
    }
}

fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    l.local_addr().unwrap().port()
}

fn endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// The workers' peer, listening on a free loopback port.
async fn listening() -> (u16, zenoh::Session) {
    let port = free_port();
    let s = SessionOptions::loopback(&[endpoint(port)], &[])
        .open()
        .await
        .unwrap();
    (port, s)
}

fn worker(session: &zenoh::Session, name: &str, data: &Path) -> Worker {
    Worker::start(
        session,
        WorkerConfig {
            worker: id(name),
            homes: vec![id("h1")],
            data: data.to_path_buf(),
            gallery: GalleryParams::default(),
            retrain: RetrainParams::default(),
            retrain_every: None,
        },
    )
    .unwrap()
}

/// A client on its own peer, once it sees `n` workers' tokens.
async fn client(port: u16, n: usize) -> (zenoh::Session, CloudClient) {
    let s = SessionOptions::loopback(&[], &[endpoint(port)])
        .open()
        .await
        .unwrap();
    let mut cfg = ClientConfig::new(id("h1"));
    cfg.try_timeout = Duration::from_millis(1500);
    let c = CloudClient::new(&s, cfg).await.unwrap();
    wait_workers(&c, n).await;
    (s, c)
}

async fn wait_workers(c: &CloudClient, n: usize) {
    let until = Instant::now() + Duration::from_secs(20);
    while c.workers().len() != n {
        assert!(Instant::now() < until, "workers seen: {:?}", c.workers());
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_recognises_from_the_history_it_keeps_and_refuses_a_scene() {
    let data = tempfile::tempdir().unwrap();
    let (port, ws) = listening().await;
    let w = worker(&ws, "w1", data.path());
    let (cs, c) = client(port, 1).await;
    let up = samples(
        "installer",
        &[
            (1, "box", "box.png"),
            (2, "graffiti", "graf1.png"),
            (3, "house", "building.jpg"),
        ],
    );
    let ack = c.upload(&up).await.unwrap().answer;
    assert_eq!((ack.ids.clone(), ack.new, ack.held), (vec![1, 2, 3], 3, 3));
    // Sent again (an ack lost on the way): stored once.
    let again = c.upload(&up).await.unwrap().answer;
    assert_eq!((again.new, again.held), (0, 3));
    let asked = c
        .recognise(&crop_of("box_in_scene.png", "desk", 7))
        .await
        .unwrap();
    let a = &asked.answer;
    assert_eq!(a.tag.as_ref().map(|t| t.as_str()), Some("box"), "{a:?}");
    assert!(a.inliers >= 20, "{a:?}");
    assert_eq!((a.compared, asked.tries), (3, 1));
    assert_eq!(a.worker, id("w1"));
    // A photo of nothing the home holds: the cloud is not sure.
    let a = c
        .recognise(&crop_of("home.jpg", "desk", 8))
        .await
        .unwrap()
        .answer;
    assert_eq!(a.tag, None, "{a:?}");
    // A scene sent as a crop of a small region is refused by the worker,
    // by name, and not retried elsewhere.
    let mut scene = crop_of("box_in_scene.png", "desk", 9);
    scene.roo = Roo {
        x: 10,
        y: 10,
        w: 40,
        h: 30,
    };
    match c.recognise(&scene).await {
        Err(CloudError::Refused(why)) => assert!(why.contains("a scene, not a crop"), "{why}"),
        other => panic!("{other:?}"),
    }
    // An upload whose key names another sender is refused by field.
    let mut wrong = samples("installer", &[(4, "box", "box.png")]);
    wrong.node = id("desk");
    let key = homeseek_keyexprs::keys::CloudSamplesKey::new(id("h1"), id("installer")).to_string();
    let r = homeseek_zenoh::query_one::<homeseek_keyexprs::cloud::CloudSamplesAck>(
        &cs,
        &key,
        Some(homeseek_keyexprs::Message::encode(&wrong)),
        Duration::from_secs(5),
    )
    .await;
    match r {
        Err(homeseek_zenoh::QueryError::Remote(e)) => {
            assert_eq!(
                (e.error.as_str(), e.param.as_deref()),
                ("bad_payload", Some("node"))
            )
        }
        other => panic!("{other:?}"),
    }
    // What was stored outlives the worker.
    w.stop();
    wait_workers(&c, 0).await;
    let w = worker(&ws, "w1", data.path());
    wait_workers(&c, 1).await;
    let a = c
        .recognise(&crop_of("box_in_scene.png", "desk", 10))
        .await
        .unwrap()
        .answer;
    assert_eq!(a.tag.as_ref().map(|t| t.as_str()), Some("box"), "{a:?}");
    drop(w);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stalled_worker_is_passed_over_and_workers_sharing_data_see_every_sample() {
    let data = tempfile::tempdir().unwrap();
    let (port, ws) = listening().await;
    let _a = worker(&ws, "wa", data.path());
    let _b = worker(&ws, "wb", data.path());
    // A third "worker" whose token is alive but which never answers: a
    // host whose process hangs, or whose link stalls.
    let stalled = ws
        .declare_queryable(CloudRecogniseKey::new(id("h1"), id("wz")).to_string())
        .callback(std::mem::forget)
        .await
        .unwrap();
    let _token = ws
        .liveliness()
        .declare_token(CloudWorkerKey::new(id("h1"), id("wz")).to_string())
        .await
        .unwrap();
    let (_cs, c) = client(port, 3).await;
    let up = samples(
        "installer",
        &[(1, "box", "box.png"), (2, "house", "building.jpg")],
    );
    assert_eq!(c.upload(&up).await.unwrap().answer.held, 2);
    // Crops ranked to each worker first: every one is answered, with the
    // box found whichever worker took it (wa and wb share the history).
    let mut first = std::collections::BTreeMap::new();
    for local_id in 0..60u64 {
        let r = rendezvous::rank(&["wa", "wb", "wz"], &rendezvous::sighting("desk", local_id));
        first.entry(r[0].to_string()).or_insert(local_id);
    }
    assert_eq!(first.len(), 3, "{first:?}");
    for (w, local_id) in &first {
        let asked = c
            .recognise(&crop_of("box_in_scene.png", "desk", *local_id))
            .await
            .unwrap();
        let a = &asked.answer;
        assert_eq!(
            a.tag.as_ref().map(|t| t.as_str()),
            Some("box"),
            "{w}: {a:?}"
        );
        assert_eq!(a.compared, 2);
        if w == "wz" {
            assert_eq!(asked.tries, 2, "the stalled worker first, then the next");
            assert_ne!(a.worker, id("wz"));
            assert!(asked.elapsed >= Duration::from_millis(1500));
        } else {
            assert_eq!((asked.tries, a.worker.as_str()), (1, w.as_str()));
        }
    }
    drop(stalled);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn forgetting_a_home_leaves_nothing_of_it_and_waits_for_its_workers() {
    let data = tempfile::tempdir().unwrap();
    let (port, ws) = listening().await;
    let w = worker(&ws, "w1", data.path());
    let (_cs, c) = client(port, 1).await;
    c.upload(&samples("installer", &[(1, "box", "box.png")]))
        .await
        .unwrap();
    // Another home's history is not touched.
    let mut other = History::open(data.path(), &id("h2")).unwrap();
    other
        .store(
            &id("installer"),
            &samples("installer", &[(1, "box", "box.png")]).samples,
        )
        .unwrap();
    drop(other);
    match forget(data.path(), &id("h1")) {
        Err(CloudError::WorkersRunning(_)) => {}
        other => panic!("forget with a worker running: {other:?}"),
    }
    w.stop();
    wait_workers(&c, 0).await;
    let gone = forget(data.path(), &id("h1")).unwrap();
    assert!(gone.files >= 1 && gone.bytes > 0, "{gone:?}");
    assert!(!home_dir(data.path(), &id("h1")).exists());
    let named: Vec<String> = walk(data.path())
        .into_iter()
        .filter(|p| p.contains("h1"))
        .collect();
    assert!(named.is_empty(), "left behind: {named:?}");
    assert_eq!(
        forget(data.path(), &id("h1")).unwrap().files,
        0,
        "twice is harmless"
    );
    assert_eq!(
        History::open(data.path(), &id("h2"))
            .unwrap()
            .len()
            .unwrap(),
        1
    );
    // A worker started again holds nothing of the home.
    let _w = worker(&ws, "w1", data.path());
    wait_workers(&c, 1).await;
    let a = c
        .recognise(&crop_of("box_in_scene.png", "desk", 1))
        .await
        .unwrap()
        .answer;
    assert_eq!((a.tag, a.compared), (None, 0));
}

fn walk(dir: &Path) -> Vec<String> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        out.push(p.display().to_string());
        if p.is_dir() {
            out.extend(walk(&p));
        }
    }
    out
}

/// Every reply to a get on a node's models key, decoded.
async fn models(s: &zenoh::Session, node: &str, after: u64) -> Vec<CloudModel> {
    let key = homeseek_keyexprs::keys::CloudModelKey::new(id("h1"), id(node));
    homeseek_zenoh::query::<CloudModel>(
        s,
        &format!("{key}?after={after}"),
        None,
        Duration::from_secs(5),
    )
    .await
    .unwrap()
    .into_iter()
    .map(|r| r.unwrap().1)
    .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_cloud_trains_each_nodes_model_on_the_whole_history_and_serves_the_newest() {
    let data = tempfile::tempdir().unwrap();
    let (port, ws) = listening().await;
    let w = worker(&ws, "w1", data.path());
    let (cs, c) = client(port, 1).await;
    let within = Duration::from_secs(60);
    // Nothing to train on yet: said as such, by name.
    match c
        .retrain(
            &CloudRetrain {
                node: Some(id("desk")),
            },
            within,
        )
        .await
    {
        Err(CloudError::NotFound(why)) => assert!(why.contains("no labelled sample"), "{why}"),
        other => panic!("{other:?}"),
    }
    // No node has asked for a model: a retraining of every node has none.
    c.upload(&samples(
        "desk",
        &[(1, "box", "box.png"), (2, "graffiti", "graf1.png")],
    ))
    .await
    .unwrap();
    match c.retrain(&CloudRetrain::default(), within).await {
        Err(CloudError::NotFound(why)) => assert!(why.contains("asked"), "{why}"),
        other => panic!("{other:?}"),
    }
    // Two nodes ask (nothing is held for them yet: no reply at all).
    assert!(models(&cs, "desk", 0).await.is_empty());
    assert!(models(&cs, "hall", 0).await.is_empty());
    let ready: std::sync::Arc<std::sync::Mutex<Vec<CloudModelReady>>> = Default::default();
    let got = ready.clone();
    let _sub = homeseek_zenoh::subscribe::<CloudModelReady, _>(
        &cs,
        "homeseek/h1/cloud/model-ready/*",
        std::sync::Arc::new(homeseek_keyexprs::SystemClock),
        move |r| {
            if let homeseek_zenoh::Received::Msg { msg, .. } = r {
                got.lock().unwrap().push(msg);
            }
        },
    )
    .await
    .unwrap();
    // The hall's view is in the history too: each node's model learns from all.
    c.upload(&samples("hall", &[(1, "house", "building.jpg")]))
        .await
        .unwrap();
    let done = c
        .retrain(&CloudRetrain::default(), within)
        .await
        .unwrap()
        .answer;
    let by_node: Vec<(&str, u64, u64, u64)> = done
        .models
        .iter()
        .map(|m| (m.node.as_str(), m.version, m.samples, m.clusters))
        .collect();
    assert_eq!(by_node, [("desk", 1, 3, 3), ("hall", 1, 3, 3)]);
    let m = models(&cs, "desk", 0).await;
    assert_eq!(m.len(), 1);
    let model = Model::from_bytes(&m[0].model).unwrap();
    assert_eq!(model.cloud_version(), Some(1));
    let mut tags: Vec<&str> = model.clusters().iter().map(|c| c.tag.as_str()).collect();
    tags.sort_unstable();
    assert_eq!(tags, ["box", "graffiti", "house"]);
    // A node holding version 1 is sent nothing until a newer one exists.
    assert!(models(&cs, "desk", 1).await.is_empty());
    let again = c
        .retrain(
            &CloudRetrain {
                node: Some(id("desk")),
            },
            within,
        )
        .await
        .unwrap()
        .answer;
    assert_eq!(again.models.len(), 1);
    assert_eq!(
        (again.models[0].node.as_str(), again.models[0].version),
        ("desk", 2)
    );
    assert_eq!(models(&cs, "desk", 1).await[0].version, 2);
    // Each model is announced once it is kept.
    let until = Instant::now() + Duration::from_secs(10);
    while ready.lock().unwrap().len() < 3 {
        assert!(Instant::now() < until, "{:?}", ready.lock().unwrap());
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let mut seen: Vec<(String, u64)> = ready
        .lock()
        .unwrap()
        .iter()
        .map(|r| (r.node.to_string(), r.version))
        .collect();
    seen.sort();
    assert_eq!(
        seen,
        [("desk".into(), 1), ("desk".into(), 2), ("hall".into(), 1)]
    );
    // Only the newest is kept; a bad parameter is refused by name.
    let h = History::open(data.path(), &id("h1")).unwrap();
    assert_eq!(h.latest_model(&id("desk")).unwrap().unwrap().version, 2);
    let key = homeseek_keyexprs::keys::CloudModelKey::new(id("h1"), id("desk"));
    let bad = homeseek_zenoh::query::<CloudModel>(
        &cs,
        &format!("{key}?after=soon"),
        None,
        Duration::from_secs(5),
    )
    .await
    .unwrap();
    match &bad[..] {
        [Err(homeseek_zenoh::QueryError::Remote(e))] => {
            assert_eq!(e.param.as_deref(), Some("after"), "{e:?}")
        }
        other => panic!("{other:?}"),
    }
    drop(w);
    cs.close().await.unwrap();
    ws.close().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn on_a_schedule_a_model_is_trained_only_when_the_history_has_grown() {
    let data = tempfile::tempdir().unwrap();
    let (port, ws) = listening().await;
    let w = Worker::start(
        &ws,
        WorkerConfig {
            worker: id("w1"),
            homes: vec![id("h1")],
            data: data.path().to_path_buf(),
            gallery: GalleryParams::default(),
            retrain: RetrainParams::default(),
            retrain_every: Some(Duration::from_millis(200)),
        },
    )
    .unwrap();
    let (cs, c) = client(port, 1).await;
    assert!(models(&cs, "desk", 0).await.is_empty());
    c.upload(&samples(
        "desk",
        &[(1, "box", "box.png"), (2, "house", "building.jpg")],
    ))
    .await
    .unwrap();
    let wait_for = |version: u64| {
        let cs = cs.clone();
        async move {
            let until = Instant::now() + Duration::from_secs(30);
            loop {
                let m = models(&cs, "desk", version - 1).await;
                if let Some(m) = m.into_iter().find(|m| m.version == version) {
                    return m;
                }
                assert!(Instant::now() < until, "no model version {version}");
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
        }
    };
    assert_eq!(wait_for(1).await.samples, 2);
    // Rounds of the schedule with nothing new train nothing: the next
    // version is the one the grown history makes, and the last.
    let h = History::open(data.path(), &id("h1")).unwrap();
    c.upload(&samples("desk", &[(3, "graffiti", "graf1.png")]))
        .await
        .unwrap();
    let v2 = wait_for(2).await;
    assert_eq!(v2.samples, 3);
    assert_eq!(h.latest_model(&id("desk")).unwrap().unwrap().version, 2);
    drop(w);
    cs.close().await.unwrap();
    ws.close().await.unwrap();
}
