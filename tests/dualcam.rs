//! End to end, Tier 1 sensing: a `homeseek gateway` and a `homeseek edge
//! dualcam` node as separate processes on loopback. The node, fed simulated
//! frames (or real footage), reports placed objects to the gateway; `get`
//! and `find` return them with the node's crop; user feedback reaches the
//! node and refines its clusters; a camera that goes away leaves the node
//! alive and saying so. Waits are on replies and liveliness, never fixed
//! sleeps for propagation.

mod support;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use homeseek_dualcam::features::Colour;
use homeseek_dualcam::model::Model;
use homeseek_keyexprs::edge::EdgeStatus;
use homeseek_keyexprs::keys::{EdgeStatusKey, NodeAliveKey, ObjectKey, RooKey, StoreRooKey};
use homeseek_keyexprs::Location;
use homeseek_sim::household::{household_objects, photo_crops, OPENCV_SAMPLES};
use homeseek_zenoh::{query_one, query_raw};
use support::*;

const T: Duration = Duration::from_secs(5);
const PHOTOS: &str = "/usr/share/doc/opencv-doc/examples/data";

/// Labelled training crops cut from the photos the simulated objects wear
/// (`dir/<tag>/<n>.png`), as a user would sort a node's first crops.
fn write_samples(dir: &Path) {
    let kinds = household_objects(Path::new(OPENCV_SAMPLES)).unwrap();
    for (n, (tag, m)) in photo_crops(&kinds, 10, 1).unwrap().into_iter().enumerate() {
        let d = dir.join(&tag);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(
            d.join(format!("{n}.png")),
            homeseek_dualcam::image::png(&m).unwrap(),
        )
        .unwrap();
    }
}

fn scenario(dir: &TempDir, extra: &str) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let text = format!(
        r#"
map = "{map}"
catalogue = "{cat}"
seed = 3
sampling_s = 2.0
duration_s = 3600.0
speedup = 20.0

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
at_s = 30.0
class = "keyring"
base_m = [2.1, 1.45, 0.75]
yaw_deg = 30.0
texture = "{photos}/board.jpg"

[[walk]]
start_s = 14.0
waypoints_m = [[0.2, 2.3], [3.4, 2.3]]
{extra}
"#,
        map = root.join("deploy/maps/lpr-1.toml").display(),
        cat = root.join("deploy/objects/catalogue.toml").display(),
        photos = PHOTOS,
    );
    let p = dir.path("scenario.toml");
    std::fs::write(&p, text).unwrap();
    p
}

async fn wait_for<T, F, Fut>(log: &Proc, what: &str, within: Duration, mut f: F) -> T
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = Option<T>>,
{
    let until = Instant::now() + within;
    loop {
        if let Some(v) = f().await {
            return v;
        }
        assert!(
            Instant::now() < until,
            "timed out waiting for {what}; the node's log:\n{}",
            log.log_text()
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

async fn status(s: &zenoh::Session, home: &str, node: &str) -> Option<EdgeStatus> {
    query_one::<EdgeStatus>(
        s,
        &EdgeStatusKey::new(id(home), id(node)).to_string(),
        None,
        T,
    )
    .await
    .ok()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_dualcam_node_reports_to_the_gateway_serves_its_crop_and_learns_from_feedback() {
    let dir = TempDir::new("dualcam-e2e");
    let samples = dir.path("samples");
    write_samples(&samples);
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
    assert!(stdout(&out).contains("5 clusters"), "{}", stdout(&out));
    let trained = Model::from_bytes(&std::fs::read(&model).unwrap()).unwrap();

    let port = free_port();
    let gw = GatewayProc::start(&dir, "e2e", port, &dir.path("store.db"));
    let scen = scenario(&dir, "[[outage]]\nat_s = 120.0\nfor_s = 30.0\n");
    let state = dir.path("cam1");
    let mut args = gw.cli_flags();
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
            "--update-after",
            "1",
            "--retry-max-s",
            "0.2",
        ]
        .map(String::from),
    );
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut node = spawn(&refs, &dir.path("node.log"));
    let s = session(&[port]).await;

    // The book put down at 10 s is reported, recognised, and kept.
    let book_key = ObjectKey::new(id("e2e"), tag("book")).to_string();
    let loc: Location = wait_for(
        &node,
        "the book in the store",
        Duration::from_secs(60),
        || async { query_one::<Location>(&s, &book_key, None, T).await.ok() },
    )
    .await;
    assert_eq!(loc.sightings[0].node.as_str(), "cam1", "{loc:?}");
    let keys_key = ObjectKey::new(id("e2e"), tag("keyring")).to_string();
    let keys: Location = wait_for(
        &node,
        "the key ring in the store",
        Duration::from_secs(60),
        || async { query_one::<Location>(&s, &keys_key, None, T).await.ok() },
    )
    .await;
    assert_ne!(keys.event_id, loc.event_id);

    // Its crop comes from the node, as a JPEG of about the book.
    let roo = RooKey::new(id("e2e"), id("cam1"), loc.sightings[0].local_id).to_string();
    let replies = query_raw(&s, &roo, None, T).await.unwrap();
    let (_, jpeg) = replies.into_iter().next().unwrap().unwrap();
    let img = homeseek_dualcam::image::decode(&jpeg).unwrap();
    let [w, h] = homeseek_dualcam::image::size_px(&img);
    assert!(w >= 30 && h >= 15, "{w}x{h}");

    // `homeseek get` and `homeseek find` show it, with the crop.
    let flags = gw.cli_flags();
    let mut get: Vec<&str> = flags.iter().map(String::as_str).collect();
    get.extend(["get", "book"]);
    let out = run(&get, None);
    assert!(stdout(&out).contains("cam1"), "{}", stdout(&out));
    let found = dir.path("found");
    let mut find: Vec<&str> = flags.iter().map(String::as_str).collect();
    find.extend(["find", "book", "--out-dir", found.to_str().unwrap()]);
    // Mark the crop valid: the store fetches the full image and tells the node.
    let out = run(&find, Some("y\n"));
    let text = stdout(&out);
    assert!(text.contains("crop from"), "{text}");
    assert!(std::fs::read_dir(&found).unwrap().count() >= 2, "{text}");

    // The feedback reached the node: it labelled its sample and refined
    // its clusters (Algorithm 2), and kept the refined model.
    let refined_path = state.join("model.cbor");
    let refined = wait_for(
        &node,
        "the refined model",
        Duration::from_secs(30),
        || async {
            let b = std::fs::read(&refined_path).ok()?;
            Model::from_bytes(&b)
                .ok()
                .filter(|m| m.samples().len() > trained.samples().len())
        },
    )
    .await;
    let labelled_new = refined
        .samples()
        .iter()
        .filter(|x| !trained.samples().iter().any(|t| t.id == x.id))
        .filter(|x| x.label.as_deref() == Some("book"))
        .count();
    assert!(labelled_new >= 1, "the node did not take the user's label");
    let moved = refined
        .clusters()
        .iter()
        .zip(trained.clusters())
        .any(|(a, b)| a.centroid != b.centroid);
    assert!(moved, "the clusters did not change");

    // The camera goes away at 120 s (6 s in): the node stays, withdraws its
    // liveliness token and says why; then the camera comes back.
    let alive_key = NodeAliveKey::new(id("e2e"), id("edge"), id("cam1")).to_string();
    let down = wait_for(
        &node,
        "the camera to be reported unavailable",
        Duration::from_secs(60),
        || async { status(&s, "e2e", "cam1").await.filter(|st| !st.available) },
    )
    .await;
    assert!(
        down.reason
            .as_deref()
            .unwrap_or("")
            .contains("stopped delivering"),
        "{down:?}"
    );
    assert!(node.child.try_wait().unwrap().is_none(), "the node exited");
    wait_for(
        &node,
        "the token to go",
        Duration::from_secs(20),
        || async {
            homeseek_zenoh::alive(&s, &alive_key, Duration::from_millis(500))
                .await
                .ok()
                .filter(|a| a.is_empty())
        },
    )
    .await;
    let up = wait_for(
        &node,
        "the camera to come back",
        Duration::from_secs(60),
        || async {
            status(&s, "e2e", "cam1")
                .await
                .filter(|st| st.available && st.reopens > 0)
        },
    )
    .await;
    assert!(up.skipped > 0, "{up:?}");
    assert!(
        up.energy_mj > 0.0 && up.by_state.iter().any(|b| b.state == "cyclops_sleep"),
        "{up:?}"
    );

    // `homeseek nodes` shows it with its energy.
    let mut nodes: Vec<&str> = flags.iter().map(String::as_str).collect();
    nodes.push("nodes");
    let out = run(&nodes, None);
    assert!(
        stdout(&out).contains("edge-cam   cam1 (camera ok"),
        "{}",
        stdout(&out)
    );
    // The store kept the node's sightings and the user's word on the book.
    let st = stats(&s, "e2e").await;
    assert!(st.events >= 2 && st.feedback >= 1, "{st:?}");
    node.term();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_node_playing_real_footage_of_people_walking_reports_nothing_and_exits_0_at_its_end() {
    let dir = TempDir::new("dualcam-vtest");
    let port = free_port();
    let gw = GatewayProc::start(&dir, "vt", port, &dir.path("store.db"));
    let mut args = gw.cli_flags();
    let video = format!("{PHOTOS}/vtest.avi");
    let state = dir.path("cam");
    args.extend(
        [
            "edge",
            "dualcam",
            "--name",
            "hall",
            "--source",
            &video,
            "--sampling-s",
            "0.5",
            "--low-px",
            "320x240",
            "--state-dir",
            state.to_str().unwrap(),
        ]
        .map(String::from),
    );
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = run(&refs, None);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = session(&[port]).await;
    let st = stats(&s, "vt").await;
    assert_eq!(st.events, 0, "{st:?}");
}

#[test]
fn edge_calibrate_recovers_a_known_mapping_and_saves_a_file_the_node_reads() {
    let dir = TempDir::new("calibrate");
    // The high-power image is a real photo; the low-power one is made from
    // it through a known mapping: x' = 4.5 x + 30, y' = 3.5 y + 20.
    let photo = homeseek_dualcam::image::read(&Path::new(OPENCV_SAMPLES).join("home.jpg")).unwrap();
    let high = homeseek_dualcam::image::resized(&photo, 640, 480).unwrap();
    let crop = homeseek_dualcam::image::crop(
        &high,
        &homeseek_dualcam::image::PxRect {
            x: 30.0,
            y: 20.0,
            w: 576.0,
            h: 448.0,
        },
    )
    .unwrap();
    let low = homeseek_dualcam::image::resized(&crop, 128, 128).unwrap();
    let (lp, hp) = (dir.path("low.png"), dir.path("high.png"));
    std::fs::write(&lp, homeseek_dualcam::image::png(&low).unwrap()).unwrap();
    std::fs::write(&hp, homeseek_dualcam::image::png(&high).unwrap()).unwrap();
    let points = dir.path("points.toml");
    std::fs::write(
        &points,
        r#"
[[plane]]
name = "floor"
z_m = 0.0
marks = [
  { image_px = [100.0, 400.0], home_m = [1.0, 1.0] },
  { image_px = [540.0, 400.0], home_m = [3.0, 1.0] },
  { image_px = [460.0, 250.0], home_m = [3.0, 3.0] },
  { image_px = [180.0, 250.0], home_m = [1.0, 3.0] },
]
"#,
    )
    .unwrap();
    let out = dir.path("calib.toml");
    let o = run(
        &[
            "edge",
            "calibrate",
            "--low",
            lp.to_str().unwrap(),
            "--high",
            hp.to_str().unwrap(),
            "--points",
            points.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ],
        None,
    );
    let text = stdout(&o);
    assert!(
        o.status.success(),
        "{text}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        text.contains("RANSAC inliers") && text.contains("plane `floor`"),
        "{text}"
    );
    let c = homeseek_dualcam::calib::Calibration::load(&out).unwrap();
    for (x, y) in [(0.0, 0.0), (64.0, 64.0), (127.0, 127.0)] {
        let (u, v) = c.affine.map(x, y);
        // Pixel centres: low (x + ½) covers high 4.5 (x + ½) + 30 - ½.
        let (eu, ev) = (4.5 * (x + 0.5) + 30.0 - 0.5, 3.5 * (y + 0.5) + 20.0 - 0.5);
        assert!(
            (u - eu).hypot(v - ev) < 2.0,
            "({x}, {y}) -> ({u:.1}, {v:.1}), expected ({eu:.1}, {ev:.1})"
        );
    }
    assert_eq!(c.planes.len(), 1);
    // A bad file is refused by name.
    let o = run(
        &[
            "edge",
            "calibrate",
            "--low",
            lp.to_str().unwrap(),
            "--high",
            "/nonexistent.png",
        ],
        None,
    );
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent.png"));
}

#[test]
fn edge_train_saves_the_algorithm_1_parameters_it_is_given_and_refuses_bad_ones() {
    let dir = TempDir::new("train");
    let samples = dir.path("samples");
    write_samples(&samples);
    let model = dir.path("m.cbor");
    let m = model.to_str().unwrap();
    let s = samples.to_str().unwrap();
    let o = run(
        &[
            "edge",
            "train",
            "--samples",
            s,
            "--out",
            m,
            "--th-tag",
            "0.45",
            "--alpha",
            "1.5",
        ],
        None,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let trained = Model::from_bytes(&std::fs::read(&model).unwrap()).unwrap();
    assert_eq!(trained.params().th_tag, 0.45);
    assert_eq!(trained.params().alpha, 1.5);
    assert_eq!(trained.colour(), Colour::Camera);
    let o = run(
        &[
            "edge",
            "train",
            "--samples",
            s,
            "--out",
            m,
            "--colour",
            "light_adapted",
        ],
        None,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let adapted = Model::from_bytes(&std::fs::read(&model).unwrap()).unwrap();
    assert_eq!(adapted.colour(), Colour::LightAdapted);
    assert!(String::from_utf8_lossy(&o.stdout).contains("light_adapted colour"));
    for (flag, value, says) in [
        ("--colour", "sepia", "`sepia` is not a colour"),
        ("--t-r", "1.5", "t_r"),
    ] {
        refused(
            &["edge", "train", "--samples", s, "--out", m, flag, value],
            says,
        );
    }
    // A model file that is not one is refused by name when a node loads it.
    std::fs::write(&model, b"not a model").unwrap();
    refused(
        &[
            "edge",
            "dualcam",
            "--sim",
            "deploy/scenarios/desk-1.toml",
            "--model",
            m,
        ],
        "m.cbor",
    );
}

/// `homeseek ARGS` fails, saying `says` on stderr.
fn refused(args: &[&str], says: &str) {
    let o = run(args, None);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains(says), "{args:?}: {err}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_readme_recipe_a_simulated_desk_with_the_starter_model_answers_get_book() {
    let dir = TempDir::new("dualcam-readme");
    let port = free_port();
    let gw = GatewayProc::start_with(
        &dir,
        "readme",
        port,
        &dir.path("store.db"),
        &["--map", "lpr-1"],
    );
    let state = dir.path("desk");
    let mut args = gw.cli_flags();
    args.extend(
        [
            "edge",
            "dualcam",
            "--name",
            "desk",
            "--sim",
            "desk-1",
            "--model",
            "household",
            "--state-dir",
            state.to_str().unwrap(),
        ]
        .map(String::from),
    );
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut node = spawn(&refs, &dir.path("node.log"));
    let s = session(&[port]).await;
    let book_key = ObjectKey::new(id("readme"), tag("book")).to_string();
    let loc: Location = wait_for(
        &node,
        "the book in the store",
        Duration::from_secs(60),
        || async { query_one::<Location>(&s, &book_key, None, T).await.ok() },
    )
    .await;
    assert_eq!(loc.sightings[0].node.as_str(), "desk", "{loc:?}");
    // The gateway has the home's map: the answer says where in words.
    assert_eq!(
        loc.place.as_deref(),
        Some("on top of the desk-1"),
        "{loc:?}"
    );
    let flags = gw.cli_flags();
    let mut get: Vec<&str> = flags.iter().map(String::as_str).collect();
    get.extend(["get", "book"]);
    let o = run(&get, None);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        stdout(&o).contains("book: on top of the desk-1, ") && stdout(&o).contains("seen by desk"),
        "{}",
        stdout(&o)
    );
    let log = node.log_text();
    assert!(
        log.contains("starting: source")
            && log.contains("model 5 clusters over 50 samples from household"),
        "{log}"
    );

    // Crops outlive their node: the book's is copied when it is first asked
    // of the gateway (fetched once from the node)…
    let jpeg = |r: Vec<Result<(String, Vec<u8>), homeseek_zenoh::QueryError>>| {
        r.into_iter().find_map(Result::ok).map(|(_, b)| b)
    };
    let local_id = loc.sightings[0].local_id;
    let kept_key = |local_id| StoreRooKey::new(id("readme"), id("desk"), local_id).to_string();
    let via_gateway = jpeg(query_raw(&s, &kept_key(local_id), None, T).await.unwrap());
    let from_node = RooKey::new(id("readme"), id("desk"), local_id).to_string();
    let from_node = jpeg(query_raw(&s, &from_node, None, T).await.unwrap());
    assert!(via_gateway.is_some() && via_gateway == from_node);
    // …and the crops of its other answers, never asked for, when the node
    // shuts down cleanly.
    let all = homeseek_keyexprs::keys::ObjectsAll::new(id("readme")).to_string();
    let other: Location = wait_for(
        &node,
        "a second object",
        Duration::from_secs(60),
        || async {
            let replies = homeseek_zenoh::query::<Location>(&s, &all, None, T)
                .await
                .ok()?;
            replies.into_iter().flatten().map(|(_, l)| l).find(|l| {
                l.tag.as_str() != "book" && l.sightings.iter().any(|x| x.node.as_str() == "desk")
            })
        },
    )
    .await;
    let status = node.term();
    assert!(status.success(), "{status:?}: {}", node.log_text());
    assert!(
        node.log_text()
            .contains("the gateway keeps this node's answered crops"),
        "{}",
        node.log_text()
    );
    for local_id in [local_id, other.sightings[0].local_id] {
        let kept = jpeg(query_raw(&s, &kept_key(local_id), None, T).await.unwrap());
        assert!(
            kept.is_some_and(|b| b.starts_with(&[0xFF, 0xD8])),
            "no copy of crop {local_id} once the node is gone ({})",
            other.tag
        );
    }
}

#[test]
fn a_node_without_a_model_says_what_to_do_and_logs_its_start_and_end() {
    let dir = TempDir::new("dualcam-nomodel");
    let scen = desk_scenario(
        &dir,
        "short.toml",
        30.0,
        0.0,
        "\n[[put]]\nat_s = 4.0\nclass = \"book\"\nbase_m = [1.45, 1.3, 0.75]\nyaw_deg = 15.0\n",
    );
    let state = dir.path("state");
    let o = run(
        &[
            "--no-multicast",
            "edge",
            "dualcam",
            "--name",
            "lonely",
            "--sim",
            scen.to_str().unwrap(),
            "--state-dir",
            state.to_str().unwrap(),
        ],
        None,
    );
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    for said in [
        "starting: source",
        "model none",
        "no recogniser model: every object is reported as `unknown`",
        "--model household",
        "homeseek edge train --samples DIR",
        "placed unknown",
        "source ended: 1 placed and 0 taken reported",
    ] {
        assert!(err.contains(said), "missing `{said}` in:\n{err}");
    }
}
