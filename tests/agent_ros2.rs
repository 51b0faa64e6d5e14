//! Any ROS 2 mobile robot as a search agent (issue 17, section 3):
//! `homeseek agent ros2` drives a simulated ROS 2 robot written with
//! someone else's library — `tests/ros2/sim_robot.py`, a Python process
//! on `rosbags` (ROS 2 message definitions and CDR) and zenoh — over the
//! zenoh-bridge-ros2dds keys: Twist on `cmd_vel`, Odometry on `odom`, a
//! CompressedImage or Image of the simulated home on its camera topic.
//! The robot's frame is offset from the home map's, as a robot localising
//! in the map it was imported from would be. Its safety: every command
//! within the agent file's limits, an e-stop obeyed within 100 ms, and a
//! stop when odometry or the camera go silent.

mod support;

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use homeseek_agent::ros2_msgs::{self, Twist};
use homeseek_keyexprs::agents::{
    EStop, SearchAccepted, SearchCancel, SearchProgress, SearchRequest, SearchState, StrategyName,
};
use homeseek_keyexprs::keys::{
    AgentEstopKey, AgentProgressKey, AgentSearchKey, HomeEstopKey, SearchCancelKey,
};
use homeseek_keyexprs::Message;
use homeseek_search::drive::BaseCamera;
use homeseek_search::grid::Grid;
use homeseek_search::map::HomeMap;
use homeseek_search::objects::Catalogue;
use homeseek_sim::devices::render::{RenderScene, SimRender};
use homeseek_sim::SimHome;
use support::*;

const MAP: &str = "deploy/maps/flat-2room.toml";
const AGENT: &str = "deploy/agents/robot-ubot5.toml";
/// The home map's origin in the robot's frame: home = robot − origin.
const ORIGIN: [f64; 2] = [-0.5, -1.0];
/// Where the robot starts, in the home map.
const START: [f64; 2] = [1.5, 2.8];
/// The agent file's limits.
const SPEED_M_S: f64 = 0.4;
const TURN_RAD_S: f64 = std::f64::consts::FRAC_PI_2;
const PITCH_DEG: f64 = -30.0;

fn python() -> String {
    std::env::var("PYTHON").unwrap_or_else(|_| "python3".into())
}

/// Every Twist the robot was sent, and when the test saw it.
type Sent = Arc<Mutex<Vec<(Instant, Twist)>>>;

/// A gateway, the render server, the Python robot and `homeseek agent ros2`.
struct Rig {
    gw: GatewayProc,
    s: zenoh::Session,
    _render: SimRender,
    robot: Child,
    _agent: Proc,
    sent: Sent,
    _cmd: zenoh::pubsub::Subscriber<()>,
    book: [f64; 3],
}

impl Drop for Rig {
    fn drop(&mut self) {
        // Its stdin closing ends it cleanly; a kill if it does not.
        drop(self.robot.stdin.take());
        let until = Instant::now() + Duration::from_secs(5);
        while Instant::now() < until {
            if let Ok(Some(_)) = self.robot.try_wait() {
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
        let _ = self.robot.kill();
        let _ = self.robot.wait();
    }
}

impl Rig {
    async fn start(dir: &TempDir, image: &str) -> Rig {
        let map = HomeMap::load(Path::new(MAP)).unwrap();
        let grid = Grid::new(&map, 0.05).unwrap();
        let mut home = SimHome::new(
            map,
            Catalogue::load(Path::new("deploy/objects/catalogue.toml")).unwrap(),
        );
        let book = [1.3, 1.85, 0.45];
        home.place_at("book", grid.cell_at(book), book, false)
            .unwrap();
        let render = SimRender::start(
            "127.0.0.1:0",
            RenderScene {
                home: Arc::new(home),
                origin_m: ORIGIN,
                camera: BaseCamera {
                    height_m: 0.8,
                    pitch_rad: PITCH_DEG.to_radians(),
                    hfov_rad: 58f64.to_radians(),
                },
                size_px: (320, 240),
                seed: 11,
            },
        )
        .unwrap();
        let gw = GatewayProc::start(dir, "home", free_port(), &dir.path("g.db"));
        let s = session(&[gw.port]).await;
        wait_for_role(&s, "home", "gateway", Duration::from_secs(10)).await;

        // What the robot is sent, seen from outside the agent.
        let sent: Sent = Arc::default();
        let s2 = sent.clone();
        let cmd = s
            .declare_subscriber("cmd_vel")
            .callback(move |sample| {
                let t: Twist =
                    ros2_msgs::decode(&sample.payload().to_bytes(), "geometry_msgs/msg/Twist")
                        .unwrap();
                s2.lock().unwrap().push((Instant::now(), t));
            })
            .await
            .unwrap();

        // The robot, in its own frame: home START is START + ORIGIN there.
        let robot_log = dir.path("robot.log");
        let start = format!("{},{},0.0", START[0] + ORIGIN[0], START[1] + ORIGIN[1]);
        let robot = Command::new(python())
            .args([
                "tests/ros2/sim_robot.py",
                "--connect",
                &endpoint(gw.port),
                &format!("--start={start}"),
                "--render",
                &render.url(),
                "--camera",
                image,
                "--log",
                dir.path("robot.jsonl").to_str().unwrap(),
            ])
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(&robot_log).unwrap())
            .spawn()
            .expect("python3 with tests/interop/requirements.txt installed");
        wait_alive(&s, "sim/robot/alive", Duration::from_secs(60), || {
            format!(
                "the simulated robot did not come up: {}",
                std::fs::read_to_string(&robot_log).unwrap_or_default()
            )
        })
        .await;

        let mut args = gw.cli_flags();
        let camera = if image == "raw" {
            "camera/image_raw"
        } else {
            "camera/image_raw/compressed"
        };
        args.extend(
            [
                "agent",
                "ros2",
                "--agent",
                AGENT,
                "--map",
                MAP,
                "--ros-origin",
                &format!("{},{}", ORIGIN[0], ORIGIN[1]),
                "--camera",
                camera,
                "--image",
                image,
                "--camera-pitch-deg",
                &PITCH_DEG.to_string(),
                "--belief-out",
                dir.path("beliefs").to_str().unwrap(),
            ]
            .map(String::from),
        );
        let agent = spawn(
            &args.iter().map(String::as_str).collect::<Vec<_>>(),
            &dir.path("agent.log"),
        );
        wait_for_agents(&s, "home", 1).await;
        Rig {
            gw,
            s,
            _render: render,
            robot,
            _agent: agent,
            sent,
            _cmd: cmd,
            book,
        }
    }

    fn logs(&self, dir: &TempDir) -> String {
        format!(
            "--- agent\n{}\n--- robot\n{}",
            std::fs::read_to_string(dir.path("agent.log")).unwrap_or_default(),
            std::fs::read_to_string(dir.path("robot.log")).unwrap_or_default()
        )
    }

    /// `homeseek search book` in the background.
    fn search(&self, wait_s: u32) -> std::thread::JoinHandle<std::process::Output> {
        let mut args = self.gw.cli_flags();
        args.extend(
            ["search", "book", "--json", "--wait-s", &wait_s.to_string()].map(String::from),
        );
        std::thread::spawn(move || run(&args.iter().map(String::as_str).collect::<Vec<_>>(), None))
    }

    /// Waits until the robot has been sent a command that moves it.
    async fn wait_moving(&self, dir: &TempDir) {
        let until = Instant::now() + Duration::from_secs(120);
        while !self
            .sent
            .lock()
            .unwrap()
            .iter()
            .any(|(_, t)| t.linear.x > 0.05)
        {
            assert!(
                Instant::now() < until,
                "the robot never drove\n{}",
                self.logs(dir)
            );
            tokio::time::sleep(Duration::from_millis(10)).await;
        }
    }

    /// Every search progress the agent publishes.
    async fn progress(
        &self,
    ) -> (
        Arc<Mutex<Vec<SearchProgress>>>,
        zenoh::pubsub::Subscriber<()>,
    ) {
        let key = AgentProgressKey::new(id("home"), id("robot-ubot5")).to_string();
        let got = Arc::new(Mutex::new(Vec::new()));
        let g2 = got.clone();
        let sub = homeseek_zenoh::subscribe::<SearchProgress, _>(
            &self.s,
            &key,
            Arc::new(homeseek_keyexprs::SystemClock),
            move |r| {
                if let homeseek_zenoh::Received::Msg { msg, .. } = r {
                    g2.lock().unwrap().push(msg);
                }
            },
        )
        .await
        .unwrap();
        (got, sub)
    }

    /// The first zero command sent at or after `since`.
    fn zero_after(&self, since: Instant) -> Option<Instant> {
        let sent = self.sent.lock().unwrap();
        sent.iter()
            .find(|(at, t)| *at >= since && *t == Twist::default())
            .map(|(at, _)| *at)
    }

    /// Within `within` of `since` the robot was sent zero and nothing
    /// moved it after: stopped, and left so.
    fn assert_stopped_within(&self, since: Instant, within: Duration) {
        let sent = self.sent.lock().unwrap();
        let still = |t: &Twist| *t == Twist::default();
        let last_moving = sent
            .iter()
            .rev()
            .find(|(_, t)| !still(t))
            .map(|(at, _)| *at)
            .filter(|at| *at > since);
        let from = last_moving.unwrap_or(since);
        let zero = sent
            .iter()
            .find(|(at, t)| *at >= from && still(t))
            .map(|(at, _)| *at)
            .unwrap_or_else(|| panic!("never left still after {sent:?}"));
        let took = zero.duration_since(since);
        assert!(
            took <= within,
            "still only {took:?} after, not within {within:?}"
        );
        assert!(sent.last().is_some_and(|(_, t)| still(t)), "not left still");
    }

    /// Nothing moved the robot after `since`.
    fn assert_no_motion_since(&self, since: Instant) {
        let sent = self.sent.lock().unwrap();
        if let Some((at, t)) = sent
            .iter()
            .find(|(at, t)| *at >= since && *t != Twist::default())
        {
            panic!("{t:?} was sent {:?} after", at.duration_since(since));
        }
    }

    /// Waits until a zero command follows `since`.
    async fn wait_zero(&self, since: Instant, dir: &TempDir) -> Instant {
        let until = Instant::now() + Duration::from_secs(30);
        loop {
            if let Some(at) = self.zero_after(since) {
                return at;
            }
            assert!(
                Instant::now() < until,
                "the robot was never stopped\n{}",
                self.logs(dir)
            );
            tokio::time::sleep(Duration::from_millis(5)).await;
        }
    }
}

fn failed(steps: &Arc<Mutex<Vec<SearchProgress>>>) -> Option<SearchProgress> {
    steps
        .lock()
        .unwrap()
        .iter()
        .find(|p| p.state == SearchState::Failed)
        .cloned()
}

/// Waits until the agent's search has failed; its last progress.
async fn wait_failed(
    steps: &Arc<Mutex<Vec<SearchProgress>>>,
    rig: &Rig,
    dir: &TempDir,
) -> SearchProgress {
    let until = Instant::now() + Duration::from_secs(60);
    loop {
        if let Some(p) = failed(steps) {
            return p;
        }
        assert!(
            Instant::now() < until,
            "the search did not fail\n{}",
            rig.logs(dir)
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn homeseek_agent_ros2_finds_the_book_through_a_simulated_ros2_robot_within_its_limits() {
    let dir = TempDir::new("ros2-find");
    let rig = Rig::start(&dir, "compressed").await;
    // It announces the one sensor it has.
    let mut args = rig.gw.cli_flags();
    args.push("nodes".into());
    let nodes = stdout(&run(
        &args.iter().map(String::as_str).collect::<Vec<_>>(),
        None,
    ));
    assert!(
        nodes.contains("robot-ubot5 (robot, camera, map flat-2room"),
        "{nodes}"
    );
    let began = Instant::now();
    let out = rig.search(400).join().unwrap();
    let text = stdout(&out);
    assert!(
        out.status.success(),
        "{text}\n{}\n{}",
        String::from_utf8_lossy(&out.stderr),
        rig.logs(&dir)
    );
    let json_end = text.rfind('}').unwrap() + 1;
    let notice: serde_json::Value = serde_json::from_str(&text[..json_end]).unwrap();
    assert_eq!(notice["found"], true, "{notice}");
    let p = &notice["position_m"];
    let at: Vec<f64> = (0..3).map(|i| p[i].as_f64().unwrap()).collect();
    let book = rig.book;
    let d =
        ((at[0] - book[0]).powi(2) + (at[1] - book[1]).powi(2) + (at[2] - book[2]).powi(2)).sqrt();
    assert!(
        d < 0.35,
        "found at {at:?}, truly {book:?}\n{}",
        rig.logs(&dir)
    );

    // It drove, and never faster or sharper than its agent file allows.
    let sent = rig.sent.lock().unwrap().clone();
    assert!(sent.iter().any(|(_, t)| t.linear.x > 0.3), "it never drove");
    for (_, t) in &sent {
        assert!(
            (0.0..=SPEED_M_S + 1e-9).contains(&t.linear.x)
                && t.angular.z.abs() <= TURN_RAD_S + 1e-9
                && t.linear.y == 0.0
                && t.linear.z == 0.0,
            "{t:?} is beyond the limits"
        );
    }
    // And it was left standing still.
    assert_eq!(sent.last().map(|(_, t)| *t), Some(Twist::default()));
    let dump = belief_dump(&dir.path("beliefs"));
    eprintln!(
        "found in {:.1} s, {} looks, {} commands, {:.2} m from the truth",
        began.elapsed().as_secs_f64(),
        dump["looks"].as_array().map_or(0, Vec::len),
        sent.len(),
        d
    );
}

/// The camera sent as raw rgb8 Image frames serves as well as JPEG ones.
/// An e-stop on the home's key (every robot's) stops the robot within
/// 100 ms and for good: nothing moves it after, its search fails naming
/// the stop, and a search while it is held fails at once. Each key's hold
/// is lifted only by a release on that key; a malformed e-stop stops it too.
#[tokio::test(flavor = "multi_thread")]
async fn an_estop_stops_the_robot_within_100_ms_cancels_its_drive_and_holds_until_released() {
    let dir = TempDir::new("ros2-estop");
    let rig = Rig::start(&dir, "raw").await;
    let (steps, _sub) = rig.progress().await;
    let home_key = HomeEstopKey::new(id("home")).to_string();
    let own_key = AgentEstopKey::new(id("home"), id("robot-ubot5")).to_string();
    let estop = |engaged: bool, by: &str| EStop {
        engaged,
        by: by.into(),
        stamp_ns: now(),
    };
    let search = rig.search(120);
    rig.wait_moving(&dir).await;
    let pressed = Instant::now();
    homeseek_zenoh::publish(&rig.s, &home_key, &estop(true, "the test's button"))
        .await
        .unwrap();
    let stopped = rig.wait_zero(pressed, &dir).await;
    eprintln!(
        "e-stop to zero velocity: {:?}",
        stopped.duration_since(pressed)
    );
    let out = search.join().unwrap();
    assert!(!out.status.success(), "{}", stdout(&out));
    let f = wait_failed(&steps, &rig, &dir).await;
    assert!(
        f.detail.contains("e-stop engaged by the test's button"),
        "{f:?}"
    );
    rig.assert_stopped_within(pressed, Duration::from_millis(100));

    // Held by the robot's own key too, then released on the home's: the
    // robot's own hold stays, and a search fails at once without moving it.
    homeseek_zenoh::publish(&rig.s, &own_key, &estop(true, "the kitchen button"))
        .await
        .unwrap();
    homeseek_zenoh::publish(&rig.s, &home_key, &estop(false, "the test"))
        .await
        .unwrap();
    steps.lock().unwrap().clear();
    let before = Instant::now();
    let out = rig.search(60).join().unwrap();
    assert!(!out.status.success(), "{}", stdout(&out));
    let f = wait_failed(&steps, &rig, &dir).await;
    assert!(
        f.detail.contains("e-stop engaged by the kitchen button"),
        "{f:?}"
    );
    rig.assert_no_motion_since(before);

    // Released on its own key, it drives again; garbage on an e-stop key
    // stops it as an e-stop does.
    homeseek_zenoh::publish(&rig.s, &own_key, &estop(false, "the test"))
        .await
        .unwrap();
    rig.sent.lock().unwrap().clear();
    let search = rig.search(60);
    rig.wait_moving(&dir).await;
    let pressed = Instant::now();
    rig.s
        .put(own_key.clone(), b"not an e-stop".to_vec())
        .await
        .unwrap();
    rig.wait_zero(pressed, &dir).await;
    let _ = search.join();
    rig.assert_stopped_within(pressed, Duration::from_millis(100));
}

/// A search cancelled while the robot drives to its next look stops the
/// robot there and then, not at the end of that drive, and ends cancelled.
#[tokio::test(flavor = "multi_thread")]
async fn a_search_cancelled_mid_drive_stops_the_robot_at_once() {
    let dir = TempDir::new("ros2-cancel");
    let rig = Rig::start(&dir, "compressed").await;
    let (steps, _sub) = rig.progress().await;
    let search = rig.search(120);
    rig.wait_moving(&dir).await;
    // The search's id, from its owner's token.
    let owners = homeseek_zenoh::alive(
        &rig.s,
        "homeseek/home/search/*/owner",
        Duration::from_secs(2),
    )
    .await
    .unwrap();
    let search_id: u64 = owners
        .first()
        .and_then(|k| k.split('/').nth(3))
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no search owner among {owners:?}"));
    let cut = Instant::now();
    let cancel = SearchCancel {
        search_id,
        by: "the test".into(),
        reason: "changed its mind".into(),
        stamp_ns: now(),
    };
    homeseek_zenoh::publish(
        &rig.s,
        &SearchCancelKey::new(id("home"), search_id).to_string(),
        &cancel,
    )
    .await
    .unwrap();
    let stopped = rig.wait_zero(cut, &dir).await;
    eprintln!("cancel to zero velocity: {:?}", stopped.duration_since(cut));
    let _ = search.join();
    rig.assert_stopped_within(cut, Duration::from_millis(500));
    let until = Instant::now() + Duration::from_secs(30);
    loop {
        let last = steps.lock().unwrap().last().cloned();
        if let Some(p) = last.filter(|p| p.state != SearchState::Running) {
            assert_eq!(p.state, SearchState::Cancelled, "{p:?}");
            assert!(p.detail.contains("changed its mind"), "{p:?}");
            break;
        }
        assert!(
            Instant::now() < until,
            "the search never ended\n{}",
            rig.logs(&dir)
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Silence stops it: odometry that stops coming, then (released from
/// that) a camera that stops sending; each fails the search naming what
/// went silent, within its bound.
#[tokio::test(flavor = "multi_thread")]
async fn the_robot_stops_when_its_odometry_or_its_camera_go_silent() {
    let dir = TempDir::new("ros2-silent");
    let rig = Rig::start(&dir, "compressed").await;
    let (steps, _sub) = rig.progress().await;
    for (what, says, bound) in [
        (
            "silence-odom",
            "odometry on `odom` silent",
            Duration::from_millis(500),
        ),
        (
            "silence-camera",
            "camera on `camera/image_raw/compressed` silent",
            Duration::from_secs(2),
        ),
    ] {
        steps.lock().unwrap().clear();
        let search = rig.search(120);
        rig.wait_moving(&dir).await;
        let cut = Instant::now();
        rig.s.put("sim/robot/control", what).await.unwrap();
        let stopped = rig.wait_zero(cut, &dir).await;
        eprintln!("{what}: stopped {:?} after", stopped.duration_since(cut));
        let out = search.join().unwrap();
        assert!(!out.status.success(), "{what}: {}", stdout(&out));
        let f = wait_failed(&steps, &rig, &dir).await;
        assert!(f.detail.contains(says), "{what}: {f:?}");
        // A control tick past the bound, and leeway for a loaded machine.
        rig.assert_stopped_within(cut, bound + Duration::from_millis(500));
        rig.s.put("sim/robot/control", "resume").await.unwrap();
        rig.sent.lock().unwrap().clear();
    }
}

/// A dry run's offer from the robot as it stands.
async fn offer(rig: &Rig, search_id: u64) -> SearchAccepted {
    let req = SearchRequest {
        search_id,
        tag: tag("book"),
        class: tag("book"),
        history: Vec::new(),
        strategy: StrategyName::S2,
        limit_s: 600.0,
        dry_run: true,
        no_limits: false,
        stamp_ns: now(),
        owner: None,
        wait_s: Some(60.0),
    };
    let key = AgentSearchKey::new(id("home"), id("robot-ubot5")).to_string();
    homeseek_zenoh::query_one(&rig.s, &key, Some(req.encode()), Duration::from_secs(60))
        .await
        .unwrap()
}

/// Offers from the robot, each a new search's, until one differs from
/// `from` (`differ`) or matches it; that one.
async fn offer_until(rig: &Rig, dir: &TempDir, n: &mut u64, from: f64, differ: bool) -> f64 {
    let until = Instant::now() + Duration::from_secs(20);
    loop {
        *n += 1;
        let t = offer(rig, *n).await.expected_time_s;
        if ((t - from).abs() > 1e-9) == differ {
            return t;
        }
        assert!(
            Instant::now() < until,
            "its offer stayed {t} s (differ from {from}: {differ})\n{}",
            rig.logs(dir)
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

/// A robot carried to the bedroom between searches (a person moved it;
/// it docked there) is planned for from where its odometry says it is,
/// not from where its model last left it: its offer changes, and carried
/// back it is again what it was.
#[tokio::test(flavor = "multi_thread")]
async fn regression_a_robot_moved_between_searches_is_planned_for_from_where_it_is() {
    let dir = TempDir::new("ros2-moved");
    let rig = Rig::start(&dir, "compressed").await;
    let here = offer(&rig, 1).await.expected_time_s;
    assert!(here.is_finite() && here > 0.0, "{here}");
    let teleport = |x: f64, y: f64| format!("teleport {},{},0.0", x + ORIGIN[0], y + ORIGIN[1]);
    let mut n = 1;
    rig.s
        .put("sim/robot/control", teleport(5.6, 2.6))
        .await
        .unwrap();
    let there = offer_until(&rig, &dir, &mut n, here, true).await;
    let log = std::fs::read_to_string(dir.path("agent.log")).unwrap();
    assert!(log.contains("planning from there"), "{log}");
    rig.s
        .put("sim/robot/control", teleport(START[0], START[1]))
        .await
        .unwrap();
    let back = offer_until(&rig, &dir, &mut n, here, false).await;
    eprintln!(
        "offers: {here:.1} s from the start, {there:.1} s from the bedroom, {back:.1} s back"
    );
}

/// What an installer mistypes is refused naming the flag, before anything
/// moves: the origin, a topic, a PTZ camera's agent file, a robot that
/// sends no odometry.
#[test]
fn homeseek_agent_ros2_refuses_bad_flags_by_name() {
    let dir = TempDir::new("ros2-flags");
    let gw = GatewayProc::start(&dir, "home", free_port(), &dir.path("g.db"));
    let base = |extra: &[&str]| {
        let mut args = gw.cli_flags();
        args.extend(["agent", "ros2", "--map", MAP].map(String::from));
        args.extend(extra.iter().map(|s| s.to_string()));
        let out = run(&args.iter().map(String::as_str).collect::<Vec<_>>(), None);
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).to_string()
    };
    let e = base(&["--agent", AGENT, "--ros-origin", "1,x"]);
    assert!(e.contains("--ros-origin 1,x"), "{e}");
    let e = base(&["--agent", AGENT, "--odom", "od om"]);
    assert!(e.contains("odometry topic `od om`"), "{e}");
    let e = base(&["--agent", "deploy/agents/ptz-evi-d100.toml"]);
    assert!(e.contains("not a robot's"), "{e}");
    let e = base(&["--agent", AGENT, "--camera-pitch-deg", "-95"]);
    assert!(e.contains("--camera-pitch-deg"), "{e}");
    let e = base(&["--agent", AGENT, "--wait-odom", "1s"]);
    assert!(
        e.contains("--odom odom") && e.contains("no odometry on `odom`"),
        "{e}"
    );
}
