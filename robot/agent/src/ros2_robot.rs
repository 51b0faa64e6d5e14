//! Any ROS 2 mobile robot as a search agent's body and eyes
//! ([`RosBackend`]), driven over zenoh.
//!
//! **Keys.** The zenoh-bridge-ros2dds mapping: a ROS 2 topic `/name` is the
//! zenoh key `name`, under the bridge's `namespace` if it has one
//! ([`RosTopics::key`]), and each payload is the message's CDR bytes with
//! their encapsulation header (`crate::ros2_msgs`). A robot whose own RMW is
//! DDS (the default of every ROS 2 distribution) is reached by running the
//! bridge beside it; rmw_zenoh's keys (`<domain>/<topic>/<type>/<hash>`)
//! carry each type's RIHS01 hash, which differs between distributions,
//! and are not followed.
//!
//! **Topics.** It commands `geometry_msgs/msg/Twist` on `cmd_vel`, reads
//! its pose from `nav_msgs/msg/Odometry` on `odom`, and its picture from
//! `sensor_msgs/msg/CompressedImage` (`jpeg`/`png`) or
//! `sensor_msgs/msg/Image` (`rgb8`, `bgr8`, `mono8`); each topic's name is
//! the installer's to give.
//!
//! **Frames.** The odometry's frame is aligned to the home map as
//! `homeseek map import-ros` aligns a `map_server` grid: a point (x, y) of
//! the robot's frame is (x − origin_x, y − origin_y) in the home frame,
//! headings unchanged ([`RosFrame`]). For a robot that localises in the
//! map it was imported from, `origin` is that map's YAML `origin`.
//!
//! **A look.** It plans a path on the map's navigation grid from where the
//! odometry says the base is to the look's viewpoint, drives it by
//! velocity commands (`homeseek_search::drive::Follower`, within the agent
//! file's speed and turn rate), turns to face the look's target, stops,
//! waits `settle`, and takes the first frame that arrived after. The frame
//! is read through the pose odometry gave when it arrived.
//!
//! **Safety.** Every command is clamped to the agent file's limits. An
//! e-stop (`EStop` on `agents/<agent>/estop` or the home's `estop`)
//! sends zero velocity from the subscriber itself, ends the drive (its goal
//! cancelled) and fails the search; the robot stays stopped until each
//! key that stopped it is released on that key (a release on the home's
//! key does not lift a stop put on the robot's own). A stop is flagged
//! before it is sent, and commands are sent under one lock that checks
//! the flag, so no command computed before a stop can follow it; motion
//! commands are dropped under congestion rather than queued, stops never.
//! Odometry or the camera silent for longer than their bounds, or the
//! search stopped (cancelled, its owner gone), stop the drive the same
//! way and fail or end the search; the next search drives again once they
//! are back. Holds are not remembered across a restart of the agent, and
//! an agent that dies leaves the base its last command: the base's own
//! `cmd_vel` timeout (every ROS 2 base controller has one) must stop it,
//! as the agent sends a command at least every 50 ms while it drives.

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use homeseek_keyexprs::agents::{AgentKind, EStop};
use homeseek_keyexprs::Clock;
use homeseek_search::agent::Aim;
use homeseek_search::camera::{Frame, View};
use homeseek_search::drive::{BaseCamera, DriveLimits, Follower, Pose2, Step, Twist2, ARRIVE_M};
use homeseek_search::grid::Grid;
use homeseek_search::map::HomeMap;
use homeseek_search::nav::{Harmonic, NavGrid};
use homeseek_search::objects::Catalogue;
use homeseek_vision::backend::{Backend, BackendError, EvidenceObserver, RfidSink};
use homeseek_vision::observe::{Camera, CameraFault, CameraObserver, Ranging};
use homeseek_zenoh::Received;
use tracing::{error, info, warn};
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::{Session, Wait};

use crate::ros2_msgs::{self, CompressedImage, Image, Odometry, Twist};

/// Why the robot could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum RosError {
    /// A topic name or setting is wrong.
    #[error("{0}")]
    Config(String),
    /// zenoh refused a declaration.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// The robot said nothing in time.
    #[error("{0}")]
    Silent(String),
}

/// How the robot's picture is sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageKind {
    /// `sensor_msgs/msg/CompressedImage`.
    Compressed,
    /// `sensor_msgs/msg/Image`.
    Raw,
}

/// The robot's topics and how they map to zenoh keys.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct RosTopics {
    /// The bridge's namespace (empty for none).
    pub namespace: String,
    /// Velocity commands.
    pub cmd_vel: String,
    /// Odometry.
    pub odom: String,
    /// The camera.
    pub camera: String,
    /// How the camera's picture is sent.
    pub image: ImageKind,
}

impl Default for RosTopics {
    fn default() -> Self {
        Self {
            namespace: String::new(),
            cmd_vel: "cmd_vel".into(),
            odom: "odom".into(),
            camera: "camera/image_raw/compressed".into(),
            image: ImageKind::Compressed,
        }
    }
}

/// Refuses a topic (or namespace) that is not a ROS 2 name.
fn check_name(what: &str, name: &str, may_be_empty: bool) -> Result<(), RosError> {
    let trimmed = name.trim_matches('/');
    if trimmed.is_empty() {
        return if may_be_empty {
            Ok(())
        } else {
            Err(RosError::Config(format!("{what}: give a topic name")))
        };
    }
    let ok = trimmed.split('/').all(|part| {
        !part.is_empty()
            && !part.starts_with(|c: char| c.is_ascii_digit())
            && part.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
    });
    if ok {
        Ok(())
    } else {
        Err(RosError::Config(format!(
            "{what} `{name}`: not a ROS 2 name (letters, digits and _, in parts split by /, none starting with a digit)"
        )))
    }
}

impl RosTopics {
    /// Refuses a name that is not a ROS 2 name, naming it.
    pub fn check(&self) -> Result<(), RosError> {
        check_name("namespace", &self.namespace, true)?;
        check_name("cmd_vel topic", &self.cmd_vel, false)?;
        check_name("odometry topic", &self.odom, false)?;
        check_name("camera topic", &self.camera, false)
    }

    /// The zenoh key of `topic` (the bridge's mapping: no leading slash,
    /// under its namespace).
    pub fn key(&self, topic: &str) -> String {
        let topic = topic.trim_matches('/');
        match self.namespace.trim_matches('/') {
            "" => topic.to_string(),
            ns => format!("{ns}/{topic}"),
        }
    }
}

/// The robot's frame in the home map: home = robot − origin.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct RosFrame {
    /// The home frame's origin in the robot's frame, metres (a
    /// `map_server` YAML's `origin`).
    pub origin_m: [f64; 2],
}

impl RosFrame {
    /// A robot-frame pose in the home frame.
    pub fn to_home(&self, p: Pose2) -> Pose2 {
        Pose2 {
            x_m: p.x_m - self.origin_m[0],
            y_m: p.y_m - self.origin_m[1],
            yaw_rad: p.yaw_rad,
        }
    }
}

/// The steepest camera pitch taken, degrees either way.
pub const MAX_PITCH_DEG: f64 = 80.0;
/// The widest camera taken, degrees.
pub const MAX_HFOV_DEG: f64 = 170.0;

/// How a ROS 2 robot is driven and watched.
#[derive(Debug, Clone)]
pub struct RosRobotConfig {
    /// Its topics.
    pub topics: RosTopics,
    /// Its frame in the home map.
    pub frame: RosFrame,
    /// What it may be commanded (the agent file's speed and turn rate).
    pub limits: DriveLimits,
    /// It stops when odometry is older than this.
    pub odom_silence: Duration,
    /// It stops when the newest frame is older than this.
    pub camera_silence: Duration,
    /// Its camera.
    pub camera: BaseCamera,
    /// How long after it stops a frame is taken, for the picture to settle.
    pub settle: Duration,
    /// Its base's radius, metres (for its navigation grid).
    pub radius_m: f64,
    /// The e-stop keys it obeys.
    pub estop_keys: Vec<String>,
}

/// The fastest control tick.
const TICK: Duration = Duration::from_millis(50);

/// The hold the agent itself puts on the base (it is stopping): no e-stop
/// key can release it.
const OWN_HOLD: &str = "the agent";

/// The newest frame as it arrived: still encoded, with the base's pose then.
struct RawFrame {
    bytes: Vec<u8>,
    at: Instant,
    pose: Option<Pose2>,
}

#[derive(Default)]
struct State {
    /// The newest odometry pose (home frame) and when it arrived.
    odom: Option<(Pose2, Instant)>,
    frame: Option<RawFrame>,
    /// Messages refused.
    refused: u64,
    odoms: u64,
    frames: u64,
}

struct Shared {
    cfg: RosRobotConfig,
    /// Motion commands: dropped under congestion rather than queued (a
    /// late one is worse than none; the base's own timeout stops it).
    moving: Publisher<'static>,
    /// Zero velocity: never dropped.
    stopping: Publisher<'static>,
    /// Held while a command is sent: a stop is never overtaken by a
    /// command computed before it.
    send: Mutex<()>,
    /// Whether any hold is in place; set before the stop is sent.
    held: AtomicBool,
    /// The holds in place, by where they came from (an e-stop key, or the
    /// agent's own), with who asked.
    holds: Mutex<BTreeMap<String, String>>,
    /// Bumped when the running search is stopped: a drive of an earlier
    /// epoch ends.
    epoch: AtomicU64,
    state: Mutex<State>,
    changed: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, State> {
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Sends `t` clamped to the limits, or zero while a hold is in place.
    /// A motion command that could not be sent is an error (the caller
    /// stops); a stop that could not be sent is logged loudly.
    fn send(&self, t: Twist2) -> Result<(), String> {
        let _sending = self.send.lock().unwrap_or_else(|p| p.into_inner());
        let t = self.cfg.limits.clamp(t);
        let stop = t == Twist2::ZERO || self.held.load(Ordering::SeqCst);
        let (publisher, t) = if stop {
            (&self.stopping, Twist2::ZERO)
        } else {
            (&self.moving, t)
        };
        let bytes = ros2_msgs::encode(&Twist::planar(t.v_m_s, t.w_rad_s));
        publisher.put(bytes).wait().map_err(|e| {
            let why = format!("cmd_vel could not be sent: {e}");
            if stop {
                error!("zero velocity: {why}");
            }
            why
        })
    }

    fn stop(&self) {
        let _ = self.send(Twist2::ZERO);
    }

    /// The first hold in place: who asked.
    fn hold(&self) -> Option<String> {
        if !self.held.load(Ordering::SeqCst) {
            return None;
        }
        let holds = self.holds.lock().unwrap_or_else(|p| p.into_inner());
        holds.values().next().cloned()
    }

    /// Holds the base still for `source` (an e-stop key, or [`OWN_HOLD`]).
    fn engage(&self, source: &str, by: String) {
        {
            let mut holds = self.holds.lock().unwrap_or_else(|p| p.into_inner());
            if holds.is_empty() {
                warn!("e-stop engaged by {by}: stopping");
            }
            holds.insert(source.to_string(), by);
            self.held.store(true, Ordering::SeqCst);
        }
        self.stop();
        self.changed.notify_all();
    }

    /// Releases the hold of `source` alone; the base may move once no
    /// hold is left.
    fn release(&self, source: &str, by: &str) {
        let mut holds = self.holds.lock().unwrap_or_else(|p| p.into_inner());
        if holds.remove(source).is_some() {
            info!("e-stop on {source} released by {by}");
        }
        if holds.is_empty() {
            self.held.store(false, Ordering::SeqCst);
        } else {
            info!("still held by {}", listed(holds.values()));
        }
    }

    fn refuse(&self, what: &str, e: impl std::fmt::Display) {
        let mut s = self.lock();
        s.refused += 1;
        // Loud at first, then once in a hundred.
        if s.refused <= 5 || s.refused % 100 == 0 {
            warn!("{what}: refused ({} so far): {e}", s.refused);
        }
    }

    /// The key a topic is on, for messages.
    fn key(&self, topic: &str) -> String {
        self.cfg.topics.key(topic)
    }

    /// Why the camera counts as silent, if it does.
    fn camera_silent(&self, st: &State) -> Option<String> {
        let cfg = &self.cfg;
        let age = st.frame.as_ref().map(|f| f.at.elapsed());
        age.is_none_or(|a| a > cfg.camera_silence).then(|| {
            format!(
                "the camera on `{}` silent for {} (the bound is {:.2} s)",
                self.key(&cfg.topics.camera),
                age.map_or("ever".to_string(), |a| format!("{:.2} s", a.as_secs_f64())),
                cfg.camera_silence.as_secs_f64()
            )
        })
    }

    /// What a look may not go on through: a hold, the search stopped,
    /// silent odometry or camera. The pose while all is well.
    fn check(&self, st: &State, epoch: u64) -> Result<Pose2, String> {
        if let Some(by) = self.hold() {
            return Err(format!("e-stop engaged by {by}"));
        }
        if self.epoch.load(Ordering::SeqCst) != epoch {
            return Err("its search was stopped".into());
        }
        let cfg = &self.cfg;
        let odom = self.key(&cfg.topics.odom);
        let Some((pose, at)) = st.odom else {
            return Err(format!("no odometry on `{odom}`"));
        };
        let age = at.elapsed();
        if age > cfg.odom_silence {
            return Err(format!(
                "odometry on `{odom}` silent for {:.2} s (the bound is {:.2} s)",
                age.as_secs_f64(),
                cfg.odom_silence.as_secs_f64()
            ));
        }
        if let Some(why) = self.camera_silent(st) {
            return Err(why);
        }
        Ok(pose)
    }
}

fn listed<'a>(v: impl Iterator<Item = &'a String>) -> String {
    v.map(String::as_str).collect::<Vec<_>>().join(", ")
}

/// A ROS 2 robot's base and camera over zenoh; dropping it stops the base.
pub struct RosBase {
    shared: Arc<Shared>,
    _subs: Vec<Subscriber<()>>,
}

impl Drop for RosBase {
    fn drop(&mut self) {
        self.shared.stop();
    }
}

/// Why a drive or a grab ended without its frame.
fn fault(what: String) -> CameraFault {
    CameraFault(what)
}

/// The most a look's drive may take, however slow the base.
const MAX_DRIVE: Duration = Duration::from_secs(600);

impl RosBase {
    /// Declares its command publishers and its subscribers on `session`;
    /// refuses a config that does not make sense, naming what.
    pub async fn start(
        session: &Session,
        cfg: RosRobotConfig,
        clock: Arc<dyn Clock>,
    ) -> Result<Self, RosError> {
        cfg.topics.check()?;
        cfg.limits
            .check()
            .map_err(|e| RosError::Config(e.to_string()))?;
        let positive = |what: &str, d: Duration| {
            if d.is_zero() {
                Err(RosError::Config(format!("{what}: give more than 0 s")))
            } else {
                Ok(())
            }
        };
        positive("odometry silence", cfg.odom_silence)?;
        positive("camera silence", cfg.camera_silence)?;
        let c = cfg.camera;
        let fits = c.height_m.is_finite()
            && c.height_m > 0.0
            && c.pitch_rad.abs() <= MAX_PITCH_DEG.to_radians()
            && c.hfov_rad > 0.0
            && c.hfov_rad < MAX_HFOV_DEG.to_radians();
        if !fits {
            return Err(RosError::Config(format!(
                "camera at {} m, pitch {:.1}°, field of view {:.1}°: give a height above 0, a pitch within ±{MAX_PITCH_DEG}° and a field of view in (0, {MAX_HFOV_DEG}°)",
                c.height_m,
                c.pitch_rad.to_degrees(),
                c.hfov_rad.to_degrees()
            )));
        }
        let topics = cfg.topics.clone();
        let z = |e: zenoh::Error| RosError::Zenoh(e.to_string());
        let cmd_key = topics.key(&topics.cmd_vel);
        let moving = session
            .declare_publisher(cmd_key.clone())
            .congestion_control(CongestionControl::Drop)
            .express(true)
            .await
            .map_err(z)?;
        let stopping = session
            .declare_publisher(cmd_key)
            .congestion_control(CongestionControl::Block)
            .express(true)
            .await
            .map_err(z)?;
        let shared = Arc::new(Shared {
            cfg,
            moving,
            stopping,
            send: Mutex::new(()),
            held: AtomicBool::new(false),
            holds: Mutex::new(BTreeMap::new()),
            epoch: AtomicU64::new(0),
            state: Mutex::new(State::default()),
            changed: Condvar::new(),
        });
        let mut subs = Vec::new();
        let s = shared.clone();
        let odom_key = topics.key(&topics.odom);
        subs.push(
            session
                .declare_subscriber(odom_key.clone())
                .callback(move |sample| {
                    let bytes = sample.payload().to_bytes();
                    let odom = ros2_msgs::decode::<Odometry>(&bytes, "nav_msgs/msg/Odometry");
                    match odom.and_then(|o| o.planar().map(|p| (o, p))) {
                        Ok((o, p)) => {
                            let home = s.cfg.frame.to_home(p);
                            let mut st = s.lock();
                            if st.odoms == 0 {
                                info!(
                                    "odometry on `{odom_key}`: frame `{}`, base `{}`, at ({:.2}, {:.2}) m in the home map",
                                    o.header.frame_id, o.child_frame_id, home.x_m, home.y_m
                                );
                            }
                            st.odom = Some((home, Instant::now()));
                            st.odoms += 1;
                            drop(st);
                            s.changed.notify_all();
                        }
                        Err(e) => s.refuse(&odom_key, e),
                    }
                })
                .await
                .map_err(z)?,
        );
        let s = shared.clone();
        subs.push(
            session
                .declare_subscriber(topics.key(&topics.camera))
                .callback(move |sample| {
                    let bytes = sample.payload().to_bytes().into_owned();
                    let mut st = s.lock();
                    let pose = st.odom.map(|o| o.0);
                    st.frame = Some(RawFrame {
                        bytes,
                        at: Instant::now(),
                        pose,
                    });
                    st.frames += 1;
                    drop(st);
                    s.changed.notify_all();
                })
                .await
                .map_err(z)?,
        );
        for key in shared.cfg.estop_keys.clone() {
            let s = shared.clone();
            subs.push(
                homeseek_zenoh::subscribe::<EStop, _>(session, &key, clock.clone(), move |r| {
                    match r {
                        Received::Msg { msg, key, .. } => {
                            let by = if msg.by.is_empty() {
                                key.clone()
                            } else {
                                format!("{} (on {key})", msg.by)
                            };
                            if msg.engaged {
                                s.engage(&key, by);
                            } else {
                                s.release(&key, &by);
                            }
                        }
                        // A stop is never ignored for being malformed.
                        Received::Bad { key, error } => s.engage(
                            &key,
                            format!("an e-stop on {key} that did not decode ({error})"),
                        ),
                    }
                })
                .await
                .map_err(|e| RosError::Zenoh(e.to_string()))?,
            );
        }
        Ok(Self {
            shared,
            _subs: subs,
        })
    }

    /// The base's pose (home frame) once odometry has come, waiting up to `within`.
    pub fn wait_for_pose(&self, within: Duration) -> Result<Pose2, RosError> {
        let until = Instant::now() + within;
        let mut st = self.shared.lock();
        loop {
            if let Some((p, _)) = st.odom {
                return Ok(p);
            }
            let now = Instant::now();
            if now >= until {
                let t = &self.shared.cfg.topics;
                return Err(RosError::Silent(format!(
                    "no odometry on `{}` within {:.0} s ({} refused)",
                    t.key(&t.odom),
                    within.as_secs_f64(),
                    st.refused
                )));
            }
            st = self
                .shared
                .changed
                .wait_timeout(st, until - now)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }

    /// The base's pose (home frame) while odometry is fresh.
    pub fn pose(&self) -> Option<Pose2> {
        let st = self.shared.lock();
        st.odom
            .filter(|(_, at)| at.elapsed() <= self.shared.cfg.odom_silence)
            .map(|(p, _)| p)
    }

    /// Holds the base still for good (the agent stopping): no e-stop
    /// release lifts it.
    pub fn engage(&self, by: &str) {
        self.shared.engage(OWN_HOLD, by.to_string());
    }

    /// Ends the drive under way (its search was stopped) and stops the base.
    pub fn interrupt(&self) {
        self.shared.epoch.fetch_add(1, Ordering::SeqCst);
        self.shared.stop();
        self.shared.changed.notify_all();
    }

    /// The current epoch: a drive begun in it ends at the next [`RosBase::interrupt`].
    fn epoch(&self) -> u64 {
        self.shared.epoch.load(Ordering::SeqCst)
    }

    /// Drives `follower` until it arrives, ticking on each odometry (at
    /// most every [`TICK`] apart, and at once on a stop). Any fault sends
    /// zero and ends the drive.
    pub fn drive(
        &self,
        mut follower: Follower,
        within: Duration,
        epoch: u64,
    ) -> Result<Pose2, CameraFault> {
        let sh = &self.shared;
        let until = Instant::now() + within.min(MAX_DRIVE);
        let stopped = |why: String| {
            sh.stop();
            Err(fault(format!("the robot stopped: {why}")))
        };
        loop {
            let (pose, odoms) = {
                let st = sh.lock();
                (sh.check(&st, epoch), st.odoms)
            };
            let pose = match pose {
                Ok(p) => p,
                Err(why) => return stopped(why),
            };
            if Instant::now() >= until {
                let g = follower.goal();
                return stopped(format!(
                    "it did not reach ({:.2}, {:.2}) m within {:.0} s (it is at ({:.2}, {:.2}) m)",
                    g.0,
                    g.1,
                    within.as_secs_f64(),
                    pose.x_m,
                    pose.y_m
                ));
            }
            match follower.step(pose) {
                Step::Arrived => {
                    sh.stop();
                    return Ok(pose);
                }
                Step::Drive(t) => {
                    if let Err(why) = sh.send(t) {
                        return stopped(why);
                    }
                }
            }
            // The next odometry, or the tick, or a stop: whichever is first.
            let next = Instant::now() + TICK;
            let mut st = sh.lock();
            while st.odoms == odoms
                && !sh.held.load(Ordering::SeqCst)
                && sh.epoch.load(Ordering::SeqCst) == epoch
            {
                let now = Instant::now();
                if now >= next {
                    break;
                }
                st = sh
                    .changed
                    .wait_timeout(st, next - now)
                    .unwrap_or_else(|p| p.into_inner())
                    .0;
            }
        }
    }

    /// The first frame that arrived at or after `since`, decoded, with the
    /// base's pose when it arrived; waiting up to `within`, or less when
    /// the base is held, its search stopped or its camera silent.
    fn frame_after(
        &self,
        since: Instant,
        within: Duration,
        epoch: u64,
    ) -> Result<(Frame, Pose2), CameraFault> {
        let sh = &self.shared;
        let until = Instant::now() + within;
        let t = &sh.cfg.topics;
        let mut st = sh.lock();
        loop {
            if let Some(by) = sh.hold() {
                return Err(fault(format!("the robot stopped: e-stop engaged by {by}")));
            }
            if sh.epoch.load(Ordering::SeqCst) != epoch {
                return Err(fault("the robot stopped: its search was stopped".into()));
            }
            if let Some(f) = st.frame.as_ref().filter(|f| f.at >= since) {
                let pose = f
                    .pose
                    .ok_or_else(|| fault("a frame came before any odometry".into()))?;
                let bytes = f.bytes.clone();
                drop(st);
                let frame = match t.image {
                    ImageKind::Raw => ros2_msgs::decode::<Image>(&bytes, "sensor_msgs/msg/Image")
                        .and_then(|m| m.to_frame())
                        .map_err(|e| e.to_string()),
                    ImageKind::Compressed => ros2_msgs::decode::<CompressedImage>(
                        &bytes,
                        "sensor_msgs/msg/CompressedImage",
                    )
                    .map_err(|e| e.to_string())
                    .and_then(|m| decode_compressed(&m)),
                };
                return match frame {
                    Ok(f) => Ok((f, pose)),
                    Err(e) => {
                        sh.refuse(&t.key(&t.camera), &e);
                        Err(fault(format!("its camera's frame was refused: {e}")))
                    }
                };
            }
            // Waiting for the frame after `since`, the camera may go silent.
            if Instant::now() >= since {
                if let Some(why) = sh.camera_silent(&st) {
                    return Err(fault(format!("the robot stopped: {why}")));
                }
            }
            let now = Instant::now();
            if now >= until {
                return Err(fault(format!(
                    "the camera on `{}` gave no new frame within {:.1} s ({} so far)",
                    t.key(&t.camera),
                    within.as_secs_f64(),
                    st.frames
                )));
            }
            st = sh
                .changed
                .wait_timeout(st, (until - now).min(TICK))
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }
}

/// The largest compressed frame it decodes, pixels (4K is 8.3 million).
const MAX_COMPRESSED_PX: u64 = 40_000_000;

/// The frame size a JPEG or PNG declares, read from its header.
fn declared_size(data: &[u8]) -> Option<(u32, u32)> {
    if data.starts_with(&[0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A]) && data.len() >= 24 {
        let be =
            |at: usize| u32::from_be_bytes([data[at], data[at + 1], data[at + 2], data[at + 3]]);
        return Some((be(16), be(20)));
    }
    homeseek_keyexprs::jpeg::jpeg_image(data).map(|(_, w, h)| (w, h))
}

/// A `CompressedImage` (JPEG or PNG) as an RGB frame.
fn decode_compressed(m: &CompressedImage) -> Result<Frame, String> {
    let what = "sensor_msgs/msg/CompressedImage data";
    let (w, h) = declared_size(&m.data).ok_or_else(|| {
        format!(
            "{what} ({} bytes, format `{}`): not a JPEG or PNG",
            m.data.len(),
            m.format
        )
    })?;
    if w == 0 || h == 0 || u64::from(w) * u64::from(h) > MAX_COMPRESSED_PX {
        return Err(format!(
            "{what}: a {w} × {h} px frame (at most {MAX_COMPRESSED_PX} px are decoded)"
        ));
    }
    let bgr = homeseek_dualcam::image::decode(&m.data).map_err(|e| {
        format!(
            "sensor_msgs/msg/CompressedImage data ({} bytes, format `{}`): {e}",
            m.data.len(),
            m.format
        )
    })?;
    crate::ptz_camera::rgb_frame(&bgr).map_err(|e| format!("sensor_msgs/msg/CompressedImage: {e}"))
}

/// The robot as a [`Camera`]: each grab drives it to the aim's viewpoint
/// and faces the aim's target.
pub struct RosCamera {
    base: Arc<RosBase>,
    nav: Arc<NavGrid>,
    /// The epoch of its search: when the search is stopped, its drive ends.
    epoch: u64,
    /// The last grab: its aim, the base's pose for its frame, its size.
    last: Option<(Aim, Pose2, (u32, u32))>,
}

/// Navigation grid cells are this size, metres.
const NAV_RES_M: f64 = 0.05;
/// A drive gets this long beyond its path at top speed.
const DRIVE_SLACK: Duration = Duration::from_secs(20);

impl RosCamera {
    /// The path from `pose` to `goal` on the navigation grid, ending at `goal`.
    fn path(&self, pose: Pose2, goal: (f64, f64)) -> Result<Vec<(f64, f64)>, CameraFault> {
        let nav = &self.nav;
        let from = nav.nearest_free(pose.x_m, pose.y_m, 0.5).ok_or_else(|| {
            fault(format!(
                "the robot at ({:.2}, {:.2}) m is not near the map's free floor",
                pose.x_m, pose.y_m
            ))
        })?;
        let to = nav.nearest_free(goal.0, goal.1, 0.5).ok_or_else(|| {
            fault(format!(
                "the viewpoint ({:.2}, {:.2}) m is not near the map's free floor",
                goal.0, goal.1
            ))
        })?;
        let field = Harmonic::solve(nav, to, None, 1e-6);
        let mut path = field.path(nav, from).ok_or_else(|| {
            fault(format!(
                "no path on the map from ({:.2}, {:.2}) m to ({:.2}, {:.2}) m",
                pose.x_m, pose.y_m, goal.0, goal.1
            ))
        })?;
        path.push(goal);
        Ok(path)
    }
}

impl Camera for RosCamera {
    fn grab(&mut self, aim: &Aim) -> Result<Frame, CameraFault> {
        let cfg = &self.base.shared.cfg;
        let pose = {
            let sh = &self.base.shared;
            let st = sh.lock();
            sh.check(&st, self.epoch)
                .map_err(|why| fault(format!("the robot cannot move: {why}")))?
        };
        let goal = (aim.eye_m[0], aim.eye_m[1]);
        let face = (aim.target_m[0], aim.target_m[1]);
        let path = if (goal.0 - pose.x_m).hypot(goal.1 - pose.y_m) <= ARRIVE_M {
            vec![goal]
        } else {
            self.path(pose, goal)?
        };
        let length_m: f64 = path
            .windows(2)
            .map(|w| (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1))
            .sum();
        let within = Duration::try_from_secs_f64(
            3.0 * (length_m / cfg.limits.speed_m_s
                + std::f64::consts::TAU / cfg.limits.turn_rate_rad_s),
        )
        .unwrap_or(MAX_DRIVE)
        .saturating_add(DRIVE_SLACK);
        let follower = Follower::new(path, Some(face), cfg.limits)
            .map_err(|e| fault(format!("no drive to the viewpoint: {e}")))?;
        self.base.drive(follower, within, self.epoch)?;
        let since = Instant::now() + cfg.settle;
        let (frame, at) = self.base.frame_after(
            since,
            cfg.settle + cfg.camera_silence + Duration::from_secs(2),
            self.epoch,
        )?;
        self.last = Some((*aim, at, (frame.width, frame.height)));
        Ok(frame)
    }

    fn view(&self, aim: &Aim) -> View {
        let cam = self.base.shared.cfg.camera;
        match &self.last {
            Some((a, pose, (w, h))) if a == aim => cam.view(*pose, *w, *h),
            last => {
                let (w, h) = last.map_or((640, 480), |l| l.2);
                let yaw = (aim.target_m[1] - aim.eye_m[1]).atan2(aim.target_m[0] - aim.eye_m[0]);
                let pose = Pose2 {
                    x_m: aim.eye_m[0],
                    y_m: aim.eye_m[1],
                    yaw_rad: yaw,
                };
                cam.view(pose, w, h)
            }
        }
    }
}

/// A ROS 2 robot as a [`Backend`]: observers that drive it to each look
/// and read its camera, localising on the map's surfaces.
pub struct RosBackend {
    base: Arc<RosBase>,
    nav: Arc<NavGrid>,
    map: HomeMap,
    catalogue: Catalogue,
}

impl RosBackend {
    /// The robot `base` searching `map` for objects of `catalogue`.
    pub fn new(base: Arc<RosBase>, map: HomeMap, catalogue: Catalogue) -> Self {
        let nav = Arc::new(NavGrid::new(&map, NAV_RES_M, base.shared.cfg.radius_m));
        Self {
            base,
            nav,
            map,
            catalogue,
        }
    }
}

impl Backend for RosBackend {
    fn observer(
        &self,
        class: &str,
        _kind: AgentKind,
        grid: &Grid,
        _seed: u64,
        _reads: RfidSink,
    ) -> Result<Box<dyn EvidenceObserver>, BackendError> {
        let look = self.catalogue.get(class)?.clone();
        let camera = RosCamera {
            base: self.base.clone(),
            nav: self.nav.clone(),
            epoch: self.base.epoch(),
            last: None,
        };
        let obs = CameraObserver::new(camera, &look, self.map.clone(), Ranging::Surface)?
            .with_grid(grid.clone());
        Ok(Box::new(obs))
    }

    fn sensors(&self, _kind: AgentKind) -> Vec<String> {
        vec!["camera".into()]
    }

    fn position_m(&self) -> Option<(f64, f64)> {
        self.base.pose().map(|p| (p.x_m, p.y_m))
    }

    fn interrupt(&self) {
        self.base.interrupt();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn topics_map_to_the_bridges_keys_and_bad_names_are_refused_by_what() {
        let mut t = RosTopics::default();
        assert_eq!(t.key(&t.cmd_vel), "cmd_vel");
        assert_eq!(t.key("/odom"), "odom");
        t.namespace = "/robot1/".into();
        assert_eq!(t.key(&t.camera), "robot1/camera/image_raw/compressed");
        t.check().unwrap();
        t.odom = "odo m".into();
        assert!(t
            .check()
            .unwrap_err()
            .to_string()
            .contains("odometry topic"));
        t.odom = "odom/**".into();
        assert!(t.check().is_err());
        t.odom = "2odom".into();
        assert!(t.check().is_err());
        t.odom = String::new();
        assert!(t.check().unwrap_err().to_string().contains("give a topic"));
    }

    /// A few bytes of PNG that declare a 100 000 px square are refused
    /// from their header, not decoded.
    #[test]
    fn regression_a_compressed_frame_declaring_gigapixels_is_refused_unread() {
        let mut png = vec![0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A, 0, 0, 0, 13];
        png.extend_from_slice(b"IHDR");
        png.extend_from_slice(&100_000u32.to_be_bytes());
        png.extend_from_slice(&100_000u32.to_be_bytes());
        png.extend_from_slice(&[8, 2, 0, 0, 0]);
        let m = CompressedImage {
            format: "png".into(),
            data: png,
            ..CompressedImage::default()
        };
        let e = decode_compressed(&m).unwrap_err();
        assert!(e.contains("100000 × 100000 px"), "{e}");
        let m = CompressedImage {
            format: "jpeg".into(),
            data: b"not an image".to_vec(),
            ..CompressedImage::default()
        };
        assert!(decode_compressed(&m)
            .unwrap_err()
            .contains("not a JPEG or PNG"));
    }

    #[test]
    fn the_robots_frame_is_the_home_frame_shifted_by_the_origin() {
        let f = RosFrame {
            origin_m: [-2.0, -1.5],
        };
        let p = f.to_home(Pose2 {
            x_m: 0.0,
            y_m: 0.0,
            yaw_rad: 1.0,
        });
        assert_eq!((p.x_m, p.y_m, p.yaw_rad), (2.0, 1.5, 1.0));
    }
}
