//! `homeseek agent …`: search agents on real hardware. `ptz` runs a PTZ
//! camera as a search agent (its head over VISCA, its picture from a
//! stream); `calibrate-ptz` solves a PTZ mount's pose from marks of the
//! map and writes it to the agent file; `ros2` runs a ROS 2 mobile robot
//! (its velocity commands, odometry and camera over zenoh) as one.

use std::io::{BufRead, Write};
use std::net::ToSocketAddrs;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use homeseek_agent::ptz_camera::{FrameFeed, PtzBackend, SharedHead};
use homeseek_agent::rfid_reader::LlrpReader;
use homeseek_agent::AgentConfig;
use homeseek_dualcam::source::SourceSpec;
use homeseek_keyexprs::{Id, SystemClock};
use homeseek_ptz::PtzHead;
use homeseek_search::agent::{AgentSpec, Pose, PtzSpec};
use homeseek_search::calibrate::{self, Bounds, Mark, MarkEntry, Seen};
use homeseek_search::grid::HistoryKernelParams;
use homeseek_search::map::HomeMap;
use homeseek_search::objects::Catalogue;
use homeseek_search::ptz::MountPose;
use homeseek_search::rfid::RfidModel;

use crate::common::Common;

#[derive(Debug, clap::Subcommand)]
pub enum AgentCmd {
    /// Run a real PTZ camera as a search agent: its head over VISCA, its
    /// picture from a stream, device or file.
    Ptz(PtzArgs),
    /// Solve a PTZ mount's pose from marks of the map the head was
    /// pointed at, and write it to the agent file's [mount].
    CalibratePtz(CalibrateArgs),
    /// Run a ROS 2 mobile robot as a search agent over zenoh (the
    /// zenoh-bridge-ros2dds keys): Twist on cmd_vel, Odometry for its
    /// pose, its camera for OBSERVE; stopped by an e-stop or silence.
    Ros2(Ros2Args),
}

/// The VISCA over IP port cameras listen on.
const VISCA_IP_PORT: u16 = 52381;

#[derive(Debug, Clone, clap::Args)]
pub struct HeadArgs {
    /// The head's VISCA link: `HOST[:PORT]` or `udp://HOST[:PORT]` (VISCA
    /// over IP, port 52381 by default), or `serial:/dev/ttyUSB0[@BAUD]`
    /// (RS-232, 9600 baud by default).
    #[arg(long, value_name = "ADDR")]
    pub visca: Option<String>,
    /// How long the head may take to answer, e.g. `2s`.
    #[arg(long, default_value = "2s", value_parser = |t: &str| homeseek_words::parse_span("--visca-timeout", t), value_name = "SPAN")]
    pub visca_timeout: Duration,
}

impl HeadArgs {
    fn open(&self) -> Result<Option<Box<dyn PtzHead + Send>>> {
        let Some(addr) = self.visca.as_deref() else {
            return Ok(None);
        };
        let t = self.visca_timeout;
        if let Some(rest) = addr.strip_prefix("serial:") {
            let (path, baud) = match rest.rsplit_once('@') {
                Some((p, b)) => (
                    p,
                    b.parse::<u32>()
                        .ok()
                        .filter(|b| [9600, 19200, 38400].contains(b))
                        .with_context(|| {
                            format!("--visca {addr}: baud `{b}` is not 9600, 19200 or 38400")
                        })?,
                ),
                None => (rest, 9600),
            };
            let link = homeseek_ptz::serial::ViscaSerial::open(path, baud, t)
                .with_context(|| format!("--visca {addr}"))?;
            return Ok(Some(Box::new(homeseek_ptz::ViscaHead::new(link))));
        }
        let host = addr.strip_prefix("udp://").unwrap_or(addr);
        if host.contains("://") {
            bail!("--visca {addr}: expected HOST[:PORT], udp://HOST[:PORT] or serial:DEVICE");
        }
        let peer = socket_addr("--visca", host, VISCA_IP_PORT)?;
        let link = homeseek_ptz::ip::ViscaIp::connect(peer, t).with_context(|| {
            format!("--visca {addr}: no camera answered VISCA over IP at {peer}")
        })?;
        Ok(Some(Box::new(homeseek_ptz::ViscaHead::new(link))))
    }
}

/// `HOST[:PORT]` as the flag `flag` gave it, `default_port` when it names none.
fn socket_addr(flag: &str, host: &str, default_port: u16) -> Result<std::net::SocketAddr> {
    let with_port = if host
        .rsplit_once(':')
        .is_some_and(|(_, p)| p.parse::<u16>().is_ok())
    {
        host.to_string()
    } else {
        format!("{host}:{default_port}")
    };
    with_port
        .to_socket_addrs()
        .with_context(|| format!("{flag} {host}: not an address"))?
        .next()
        .with_context(|| format!("{flag} {host}: the name has no address"))
}

/// The agent file, the map and the mount a PTZ agent stands on.
#[derive(Debug, Clone, clap::Args)]
pub struct MountArgs {
    /// The home map: a file, or a shipped map's name.
    #[arg(long, default_value = "lpr-1")]
    pub map: PathBuf,
    /// The camera mount it stands on: its name in the map, or its index.
    #[arg(long)]
    pub mount: String,
}

impl MountArgs {
    fn load(&self) -> Result<(HomeMap, usize)> {
        let map = HomeMap::load(&self.map)?;
        let i = map
            .camera_mounts
            .iter()
            .position(|m| m.name == self.mount)
            .or_else(|| {
                self.mount
                    .parse::<usize>()
                    .ok()
                    .filter(|i| *i < map.camera_mounts.len())
            })
            .with_context(|| {
                format!(
                    "--mount {}: map {} has no such mount (it has {})",
                    self.mount,
                    map.name,
                    homeseek_words::listed(
                        &map.camera_mounts
                            .iter()
                            .map(|m| m.name.clone())
                            .collect::<Vec<_>>()
                    )
                )
            })?;
        Ok((map, i))
    }
}

fn ptz_spec(path: &std::path::Path) -> Result<PtzSpec> {
    match AgentSpec::load(path)? {
        AgentSpec::Ptz(s) => Ok(s),
        AgentSpec::Robot(_) => bail!(
            "{}: a robot's agent file, not a PTZ camera's",
            path.display()
        ),
    }
}

/// What every agent node on real hardware is run with.
#[derive(Debug, Clone, clap::Args)]
pub struct NodeArgs {
    /// The agent's id in the home (default: the agent file's name).
    #[arg(long)]
    pub id: Option<String>,
    /// What objects look like: a catalogue file, or the shipped one.
    #[arg(long, default_value = "catalogue")]
    pub catalogue: PathBuf,
    /// Probability grid cell size, metres.
    #[arg(long, default_value_t = 0.05)]
    pub res_m: f64,
    /// A search ends as exhausted when the residual falls to this.
    #[arg(long, default_value_t = 0.01)]
    pub stop_below: f64,
    /// Write each search's fused belief and every look into this folder.
    #[arg(long, value_name = "DIR")]
    pub belief_out: Option<PathBuf>,
    /// Where it keeps what it learns of its team across searches.
    #[arg(long, value_name = "DIR")]
    pub state_dir: Option<PathBuf>,
}

impl NodeArgs {
    /// Its id (the agent file's `name` by default) and catalogue, its
    /// folders made; what is wrong named by flag.
    fn check(&self, name: &str) -> Result<(Id, Catalogue)> {
        if !(self.res_m > 0.0 && self.res_m <= 0.5) {
            bail!("--res-m {}: give (0, 0.5] m", self.res_m);
        }
        if !(0.0..1.0).contains(&self.stop_below) {
            bail!("--stop-below {}: give [0, 1)", self.stop_below);
        }
        let catalogue = Catalogue::load(&self.catalogue)?;
        let name = self.id.as_deref().unwrap_or(name);
        let id = Id::new(name).with_context(|| format!("--id {name}"))?;
        crate::common::make_dirs(&[
            ("--belief-out", &self.belief_out),
            ("--state-dir", &self.state_dir),
        ])?;
        Ok((id, catalogue))
    }

    /// The node's configuration: agent `id` of `home`, `spec` at `pose` in `map`.
    fn config(&self, home: Id, id: Id, spec: AgentSpec, map: HomeMap, pose: Pose) -> AgentConfig {
        AgentConfig {
            home,
            agent: id,
            spec,
            map,
            res_m: self.res_m,
            pose,
            // Real time: a head's moves, a robot's drives and the frames
            // take what they take.
            speedup: 0.0,
            stop_below: self.stop_below,
            history: HistoryKernelParams::default(),
            belief_out: self.belief_out.clone(),
            state_dir: self.state_dir.clone(),
        }
    }
}

/// `homeseek agent ptz`
#[derive(Debug, clap::Args)]
pub struct PtzArgs {
    /// The PTZ agent file (its [mount] as `calibrate-ptz` wrote it), or a
    /// shipped agent's name.
    #[arg(long)]
    pub agent: PathBuf,
    #[command(flatten)]
    pub mount: MountArgs,
    #[command(flatten)]
    pub head: HeadArgs,
    /// Its picture: `rtsp://…`, `http://…` (MJPEG), `/dev/videoN`, or a video file.
    #[arg(long, value_name = "SOURCE")]
    pub source: String,
    #[command(flatten)]
    pub node: NodeArgs,
    #[command(flatten)]
    pub rfid: RfidArgs,
}

/// The LLRP port readers listen on.
const LLRP_PORT: u16 = 5084;

/// A fixed RFID reader beside the camera (a shelf, a doorway).
#[derive(Debug, Clone, clap::Args)]
pub struct RfidArgs {
    /// A fixed UHF reader over LLRP whose rounds, one with each look, narrow
    /// the search (`HOST[:PORT]`, port 5084 by default); give its antenna.
    #[arg(long, value_name = "ADDR", requires = "rfid_antenna")]
    pub rfid: Option<String>,
    /// Where the reader's antenna is in the map and a point on its axis,
    /// metres: `X,Y,Z:TX,TY,TZ`.
    #[arg(long, value_name = "X,Y,Z:TX,TY,TZ", requires = "rfid")]
    pub rfid_antenna: Option<String>,
    /// Its read range, metres.
    #[arg(long, default_value_t = 1.2)]
    pub rfid_range_m: f64,
    /// Half its beam's width, degrees.
    #[arg(long, default_value_t = 35.0)]
    pub rfid_half_beam_deg: f64,
    /// The chance it reads a tag in its field in one round.
    #[arg(long, default_value_t = 0.7)]
    pub rfid_p_read: f64,
    /// One round's length, milliseconds.
    #[arg(long, default_value_t = 200)]
    pub rfid_round_ms: u32,
}

impl RfidArgs {
    /// The reader (connected) and its model, if one is given.
    fn open(&self, map: &HomeMap) -> Result<Option<(LlrpReader, RfidModel)>> {
        let (Some(addr), Some(antenna)) = (&self.rfid, &self.rfid_antenna) else {
            return Ok(None);
        };
        let point = |s: &str| -> Result<[f64; 3]> {
            let v: Vec<f64> = s
                .split(',')
                .map(|x| x.trim().parse::<f64>())
                .collect::<Result<_, _>>()
                .ok()
                .filter(|v: &Vec<f64>| v.len() == 3 && v.iter().all(|x| x.is_finite()))
                .with_context(|| {
                    format!("--rfid-antenna {antenna}: `{s}` is not X,Y,Z in metres")
                })?;
            Ok([v[0], v[1], v[2]])
        };
        let (at, toward) = antenna
            .split_once(':')
            .with_context(|| format!("--rfid-antenna {antenna}: give X,Y,Z:TX,TY,TZ"))?;
        let (at, toward) = (point(at)?, point(toward)?);
        let r = &map.room;
        if !(0.0..=r.width_m).contains(&at[0])
            || !(0.0..=r.depth_m).contains(&at[1])
            || !(0.0..=r.height_m).contains(&at[2])
        {
            bail!(
                "--rfid-antenna {antenna}: the antenna is outside map {} ({} × {} × {} m)",
                map.name,
                r.width_m,
                r.depth_m,
                r.height_m
            );
        }
        if at == toward {
            bail!("--rfid-antenna {antenna}: the axis point is the antenna itself");
        }
        let model = RfidModel {
            range_m: self.rfid_range_m,
            half_beam_deg: self.rfid_half_beam_deg,
            p_read: self.rfid_p_read,
            ..RfidModel::default()
        };
        model.check().map_err(|(field, why)| match field {
            // Not a flag of its own: the default bounds what --rfid-p-read may be.
            "false_read" => anyhow::anyhow!(
                "--rfid-p-read {}: give more than the false-read chance {}",
                self.rfid_p_read,
                model.false_read
            ),
            _ => anyhow::anyhow!("--rfid-{}: {why}", field.replace('_', "-")),
        })?;
        if !(20..=10_000).contains(&self.rfid_round_ms) {
            bail!("--rfid-round-ms {}: give 20 to 10000", self.rfid_round_ms);
        }
        let peer = socket_addr("--rfid", addr, LLRP_PORT)?;
        let reader = LlrpReader::connect(
            peer,
            Duration::from_secs(3),
            self.rfid_round_ms,
            Some((at, toward)),
        )
        .with_context(|| format!("--rfid {addr}: no LLRP reader answered at {peer}"))?;
        Ok(Some((reader, model)))
    }
}

/// `homeseek agent ptz`: runs until Ctrl-C or SIGTERM.
pub async fn run_ptz(common: &Common, a: &PtzArgs) -> Result<()> {
    let home = common.home()?;
    let spec = ptz_spec(&a.agent)?;
    let (map, mount) = a.mount.load()?;
    let (id, catalogue) = a.node.check(&spec.name)?;
    let Some(mut head) = a.head.open()? else {
        bail!("--visca: a PTZ agent needs its head's VISCA link");
    };
    let (p, t, z) = head
        .position()
        .context("the head did not report its position over VISCA")?;
    tracing::info!("head at pan {p:.1}°, tilt {t:.1}°, zoom {z:.2}");
    let source = SourceSpec::parse(&a.source).with_context(|| format!("--source {}", a.source))?;
    let feed = FrameFeed::start(source).with_context(|| format!("--source {}", a.source))?;
    let geometry = spec.geometry(&map.camera_mounts[mount], &map);
    match &spec.mount {
        Some(m) => tracing::info!(
            "mount as calibrated: at ({:.2}, {:.2}, {:.2}) m, heading {:.1}°, pitch {:.1}°",
            m.x_m,
            m.y_m,
            m.z_m,
            m.yaw_deg,
            m.pitch_deg
        ),
        None => tracing::warn!(
            "{} has no calibrated [mount]: the head is taken to face the room's centre at base_pitch_deg; run homeseek agent calibrate-ptz",
            a.agent.display()
        ),
    }
    let rfid = a.rfid.open(&map)?;
    let head = SharedHead::new(head);
    let mut backend = PtzBackend::new(
        head.clone(),
        feed,
        geometry,
        spec.clone(),
        map.clone(),
        catalogue,
    );
    if let Some((reader, model)) = rfid {
        tracing::info!(
            "RFID reader at {} ({} m, ±{}°, reads {:.0}% a round)",
            a.rfid.rfid.as_deref().unwrap_or_default(),
            model.range_m,
            model.half_beam_deg,
            model.p_read * 100.0
        );
        backend = backend.with_rfid(reader, model);
    }
    let cfg = a.node.config(
        home.clone(),
        id.clone(),
        AgentSpec::Ptz(spec),
        map,
        Pose::Mount(mount),
    );
    let session = common.open_serving(false).await?;
    let node = homeseek_agent::start(
        &session,
        cfg,
        Arc::new(backend),
        Arc::new(SystemClock),
        Some(Box::new(head)),
    )
    .await
    .with_context(|| format!("starting agent {id}"))?;
    eprintln!(
        "agent {id} up in home {home} (PTZ over VISCA, picture from {}); Ctrl-C to stop",
        a.source
    );
    crate::common::wait_for_signal().await;
    drop(node);
    session.close().await.ok();
    Ok(())
}

/// `homeseek agent calibrate-ptz`
#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// The PTZ agent file to calibrate (its [mount] is written).
    pub agent: PathBuf,
    #[command(flatten)]
    pub mount: MountArgs,
    /// The marks: a TOML file of `[[mark]]`s, each `name` and `at_m` (where
    /// it is in the map), with `pan_deg` and `tilt_deg` read when the head
    /// was centred on it, or `pixel`, `frame_px`, `zoom` and the frame's
    /// `pan_deg`/`tilt_deg`; a mark with neither is read from the head now
    /// (with --visca: centre the head on it, then press Enter).
    #[arg(long, value_name = "FILE")]
    pub marks: PathBuf,
    #[command(flatten)]
    pub head: HeadArgs,
    /// Refuse a fit whose root-mean-square pointing error passes this, degrees.
    #[arg(long, default_value_t = 1.0)]
    pub max_residual_deg: f64,
    /// Refuse a fit that moves the camera farther than this from the map's mount, metres.
    #[arg(long, default_value_t = 1.0)]
    pub max_shift_m: f64,
    /// Print the fit without writing the agent file.
    #[arg(long)]
    pub dry_run: bool,
}

/// `homeseek agent calibrate-ptz`
pub fn run_calibrate(a: &CalibrateArgs) -> Result<()> {
    if !a.agent.is_file() {
        bail!(
            "{}: not a file (calibration writes the agent file, so give its path)",
            a.agent.display()
        );
    }
    if !(a.max_residual_deg > 0.0 && a.max_residual_deg <= 10.0) {
        bail!("--max-residual-deg {}: give (0, 10]", a.max_residual_deg);
    }
    if !(a.max_shift_m > 0.0 && a.max_shift_m <= 10.0) {
        bail!("--max-shift-m {}: give (0, 10]", a.max_shift_m);
    }
    let spec = ptz_spec(&a.agent)?;
    let (map, mount) = a.mount.load()?;
    let text = std::fs::read_to_string(&a.marks)
        .with_context(|| format!("--marks {}", a.marks.display()))?;
    let entries = calibrate::parse_marks(&text, &a.marks.display().to_string())
        .map_err(anyhow::Error::msg)?;
    let to_read = entries
        .iter()
        .filter(|e| matches!(e.seen(), Ok(None)))
        .count();
    let mut head = a.head.open()?;
    if to_read > 0 && head.is_none() {
        bail!(
            "{to_read} of the marks have no pan_deg/tilt_deg: give --visca to read them from the head"
        );
    }
    let marks = read_marks(&entries, &mut head)?;
    let m = &map.camera_mounts[mount];
    // Start from the map's mount facing the room's centre at the bracket's pitch.
    let nominal = {
        let mut s = spec.clone();
        s.mount = None;
        s.geometry(m, &map).pose()
    };
    let fit = calibrate::solve(
        &marks,
        &spec.zoom_table(),
        &nominal,
        Bounds {
            max_rms_deg: a.max_residual_deg,
            max_shift_m: a.max_shift_m,
        },
    );
    let fit = match fit {
        Ok(f) => f,
        Err(e) => bail!(
            "calibration refused: {e}; {} not changed",
            a.agent.display()
        ),
    };
    println!("pointing error at each mark:");
    for e in &fit.marks {
        println!(
            "  {:<32} {:>5.2}°  {:>5.3} m",
            e.name, e.error_deg, e.error_m
        );
    }
    let p = &fit.pose;
    println!(
        "mount {}: at ({:.3}, {:.3}, {:.3}) m, heading {:.2}°, pitch {:.2}°; residual {:.3}° rms over {} marks",
        m.name,
        p.x_m,
        p.y_m,
        p.z_m,
        p.yaw_deg,
        p.pitch_deg,
        fit.rms_deg,
        fit.marks.len()
    );
    if a.dry_run {
        println!("dry run: {} not changed", a.agent.display());
        return Ok(());
    }
    write_mount(&a.agent, p)?;
    println!("written to {} [mount]", a.agent.display());
    Ok(())
}

/// The marks, those without a reading read from the head as the installer
/// centres it on each.
fn read_marks(
    entries: &[MarkEntry],
    head: &mut Option<Box<dyn PtzHead + Send>>,
) -> Result<Vec<Mark>> {
    let stdin = std::io::stdin();
    let mut lines = stdin.lock().lines();
    let mut out = Vec::new();
    for (i, e) in entries.iter().enumerate() {
        let seen = match e.seen().map_err(anyhow::Error::msg)? {
            Some(s) => s,
            None => {
                let head = head.as_mut().context("no --visca head to read")?;
                println!(
                    "mark {}/{} `{}` at ({:.2}, {:.2}, {:.2}) m: centre the head on it, then press Enter",
                    i + 1,
                    entries.len(),
                    e.name,
                    e.at_m[0],
                    e.at_m[1],
                    e.at_m[2]
                );
                std::io::stdout().flush().ok();
                match lines.next() {
                    Some(Ok(_)) => {}
                    _ => bail!("stdin ended before mark `{}` was read", e.name),
                }
                let (p, t, _) = head
                    .position()
                    .with_context(|| format!("reading the head for mark `{}`", e.name))?;
                println!("  read pan {p:.2}°, tilt {t:.2}°");
                Seen::Centred {
                    pan_rad: p.to_radians(),
                    tilt_rad: t.to_radians(),
                }
            }
        };
        out.push(Mark {
            name: e.name.clone(),
            at_m: e.at_m,
            seen,
        });
    }
    Ok(out)
}

/// Writes `pose` as the agent file's `[mount]`, keeping the rest of the
/// file (its comments too) as it was; written beside it, then renamed.
fn write_mount(path: &std::path::Path, pose: &MountPose) -> Result<()> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let mut doc: toml_edit::DocumentMut = text
        .parse()
        .with_context(|| format!("{}: not TOML", path.display()))?;
    let round = |v: f64, places: i32| {
        let k = 10f64.powi(places);
        (v * k).round() / k
    };
    let mut t = toml_edit::Table::new();
    t.decor_mut().set_prefix(
        "\n# The mount's pose, solved by `homeseek agent calibrate-ptz` from the\n# installer's marks (replaces the map mount's position, the heading to the\n# room's centre and base_pitch_deg).\n",
    );
    t["x_m"] = toml_edit::value(round(pose.x_m, 4));
    t["y_m"] = toml_edit::value(round(pose.y_m, 4));
    t["z_m"] = toml_edit::value(round(pose.z_m, 4));
    t["yaw_deg"] = toml_edit::value(round(pose.yaw_deg, 3));
    t["pitch_deg"] = toml_edit::value(round(pose.pitch_deg, 3));
    if let Some(r) = pose.residual_deg {
        t["residual_deg"] = toml_edit::value(round(r, 4));
    }
    if let Some(n) = pose.marks {
        t["marks"] = toml_edit::value(i64::from(n));
    }
    doc["mount"] = toml_edit::Item::Table(t);
    let out = doc.to_string();
    // What is written must load as it did, with the new pose.
    AgentSpec::parse(&out, &path.display().to_string())
        .context("the calibrated agent file would not load")?;
    let part = path.with_extension("toml.part");
    std::fs::write(&part, &out).with_context(|| format!("writing {}", part.display()))?;
    std::fs::rename(&part, path).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}

/// How a ROS 2 robot's picture is sent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ImageArg {
    /// sensor_msgs/msg/CompressedImage (JPEG or PNG).
    Compressed,
    /// sensor_msgs/msg/Image (rgb8, bgr8 or mono8).
    Raw,
}

fn span_arg(flag: &'static str) -> impl Fn(&str) -> Result<Duration, String> + Clone {
    move |t: &str| homeseek_words::parse_span(flag, t).map_err(|e| e.to_string())
}

/// `homeseek agent ros2`
#[derive(Debug, clap::Args)]
pub struct Ros2Args {
    /// The robot's agent file (kind = "robot": its speed and turn rate are
    /// the limits of every command), or a shipped agent's name.
    #[arg(long)]
    pub agent: PathBuf,
    /// The home map: a file, or a shipped map's name.
    #[arg(long, default_value = "lpr-1")]
    pub map: PathBuf,
    /// The zenoh-bridge-ros2dds namespace its topics are under (none by default).
    #[arg(long, default_value = "")]
    pub namespace: String,
    /// Its velocity command topic (geometry_msgs/msg/Twist).
    #[arg(long, default_value = "cmd_vel")]
    pub cmd_vel: String,
    /// Its odometry topic (nav_msgs/msg/Odometry).
    #[arg(long, default_value = "odom")]
    pub odom: String,
    /// Its camera topic.
    #[arg(long, default_value = "camera/image_raw/compressed")]
    pub camera: String,
    /// How the camera topic's picture is sent.
    #[arg(long, value_enum, default_value = "compressed")]
    pub image: ImageArg,
    /// The home map's origin in the odometry's frame, metres (the `origin`
    /// of the map_server YAML the home map was imported from): a point
    /// (x, y) of the robot's frame is (x − X, y − Y) in the home.
    #[arg(
        long,
        default_value = "0,0",
        value_name = "X,Y",
        allow_hyphen_values = true
    )]
    pub ros_origin: String,
    /// The camera's pitch on the base, degrees (below the horizon negative).
    #[arg(long, default_value_t = -20.0, allow_negative_numbers = true)]
    pub camera_pitch_deg: f64,
    /// The robot stops when odometry is older than this.
    #[arg(long, default_value = "500ms", value_parser = span_arg("--odom-silence"), value_name = "SPAN")]
    pub odom_silence: Duration,
    /// The robot stops when its newest frame is older than this.
    #[arg(long, default_value = "2s", value_parser = span_arg("--camera-silence"), value_name = "SPAN")]
    pub camera_silence: Duration,
    /// How long after it stops a frame is taken.
    #[arg(long, default_value = "300ms", value_parser = span_arg("--settle"), value_name = "SPAN")]
    pub settle: Duration,
    /// How long to wait for its first odometry before giving up.
    #[arg(long, default_value = "10s", value_parser = span_arg("--wait-odom"), value_name = "SPAN")]
    pub wait_odom: Duration,
    #[command(flatten)]
    pub node: NodeArgs,
}

/// `homeseek agent ros2`: runs until Ctrl-C or SIGTERM, then stops the robot.
pub async fn run_ros2(common: &Common, a: &Ros2Args) -> Result<()> {
    use homeseek_agent::ros2_robot::{
        ImageKind, RosBackend, RosBase, RosFrame, RosRobotConfig, RosTopics,
    };
    use homeseek_keyexprs::keys::{AgentEstopKey, HomeEstopKey};
    use homeseek_search::drive::{BaseCamera, DriveLimits};

    let home = common.home()?;
    let spec = match AgentSpec::load(&a.agent)? {
        AgentSpec::Robot(s) => s,
        AgentSpec::Ptz(_) => bail!(
            "{}: a PTZ camera's agent file, not a robot's",
            a.agent.display()
        ),
    };
    let map = HomeMap::load(&a.map)?;
    let (id, catalogue) = a.node.check(&spec.name)?;
    let max_pitch = homeseek_agent::ros2_robot::MAX_PITCH_DEG;
    if !(a.camera_pitch_deg.is_finite() && a.camera_pitch_deg.abs() <= max_pitch) {
        bail!(
            "--camera-pitch-deg {}: give -{max_pitch} to {max_pitch}",
            a.camera_pitch_deg
        );
    }
    // A robot that may drive on for longer than these without seeing is
    // not stopped by silence at all.
    for (flag, span, most_s) in [
        ("--odom-silence", a.odom_silence, 5),
        ("--camera-silence", a.camera_silence, 30),
        ("--settle", a.settle, 10),
    ] {
        if span > Duration::from_secs(most_s) {
            bail!(
                "{flag} {:.1} s: give at most {most_s} s",
                span.as_secs_f64()
            );
        }
    }
    let origin: Vec<f64> = a
        .ros_origin
        .split(',')
        .map(|v| v.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .ok()
        .filter(|v: &Vec<f64>| v.len() == 2 && v.iter().all(|x| x.is_finite()))
        .with_context(|| format!("--ros-origin {}: give X,Y in metres", a.ros_origin))?;
    let topics = RosTopics {
        namespace: a.namespace.clone(),
        cmd_vel: a.cmd_vel.clone(),
        odom: a.odom.clone(),
        camera: a.camera.clone(),
        image: match a.image {
            ImageArg::Compressed => ImageKind::Compressed,
            ImageArg::Raw => ImageKind::Raw,
        },
    };
    let cfg = RosRobotConfig {
        topics: topics.clone(),
        frame: RosFrame {
            origin_m: [origin[0], origin[1]],
        },
        limits: DriveLimits {
            speed_m_s: spec.speed_m_s,
            turn_rate_rad_s: spec.turn_rate_deg_s.to_radians(),
        },
        odom_silence: a.odom_silence,
        camera_silence: a.camera_silence,
        camera: BaseCamera {
            height_m: spec.camera_height_m,
            pitch_rad: a.camera_pitch_deg.to_radians(),
            hfov_rad: spec.hfov_deg.to_radians(),
        },
        settle: a.settle,
        radius_m: spec.radius_m,
        estop_keys: vec![
            AgentEstopKey::new(home.clone(), id.clone()).to_string(),
            HomeEstopKey::new(home.clone()).to_string(),
        ],
    };
    let session = common.open_serving(false).await?;
    let base = RosBase::start(&session, cfg, Arc::new(SystemClock))
        .await
        .context("the ROS 2 robot")?;
    let base = Arc::new(base);
    let b2 = base.clone();
    let wait = a.wait_odom;
    let start = tokio::task::spawn_blocking(move || b2.wait_for_pose(wait))
        .await
        .context("waiting for odometry")?
        .with_context(|| format!("--odom {}", a.odom))?;
    tracing::info!(
        "robot at ({:.2}, {:.2}) m, heading {:.0}° in map {}",
        start.x_m,
        start.y_m,
        start.yaw_rad.to_degrees(),
        map.name
    );
    let backend = RosBackend::new(base.clone(), map.clone(), catalogue);
    let agent_cfg = a.node.config(
        home.clone(),
        id.clone(),
        AgentSpec::Robot(spec),
        map,
        Pose::At(start.x_m, start.y_m),
    );
    let node = homeseek_agent::start(
        &session,
        agent_cfg,
        Arc::new(backend),
        Arc::new(SystemClock),
        None,
    )
    .await
    .with_context(|| format!("starting agent {id}"))?;
    eprintln!(
        "agent {id} up in home {home} (ROS 2 robot: {} → {}, {} and {}); Ctrl-C to stop",
        topics.key(&topics.cmd_vel),
        topics.key(&topics.odom),
        topics.key(&topics.camera),
        HomeEstopKey::new(home.clone())
    );
    crate::common::wait_for_signal().await;
    // Stop the base before anything else goes: a drive under way ends now.
    base.engage("the agent stopping");
    drop(node);
    drop(base);
    session.close().await.ok();
    Ok(())
}
