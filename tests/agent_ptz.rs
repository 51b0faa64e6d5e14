//! A real PTZ camera agent end to end (issue 17, section 1): `homeseek agent
//! calibrate-ptz` and `homeseek agent ptz` as separate processes, driving a
//! simulated EVI-D100 over VISCA over IP and reading an MJPEG stream
//! rendered from the simulated home through that head, on a mount whose
//! true pose differs from the map's.

mod support;

use std::io::{BufRead, BufReader, Write};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::sync::Arc;
use std::time::Duration;

use homeseek_ptz::visca::{pan_counts, tilt_counts, ZOOM_TELE};
use homeseek_search::agent::{AgentSpec, PtzAgent, PtzSpec};
use homeseek_search::grid::Grid;
use homeseek_search::map::HomeMap;
use homeseek_search::objects::Catalogue;
use homeseek_search::ptz::PtzGeometry;
use homeseek_sim::devices::ptz::SimVisca;
use homeseek_sim::devices::stream::{SimStream, StreamScene};
use homeseek_sim::SimHome;
use support::*;

const MAP: &str = "deploy/maps/flat-2room.toml";
const MOUNT: &str = "ptz-living";

/// The shipped EVI-D100 with a measured, non-linear zoom table.
fn agent_file(dir: &TempDir) -> PathBuf {
    let text = std::fs::read_to_string("deploy/agents/ptz-evi-d100.toml").unwrap();
    let at = text.find("\n[detection]").unwrap();
    let text = format!(
        "{}\nzoom_fov = [[0.0, 60.0], [0.25, 36.0], [0.6, 15.0], [1.0, 6.6]]\n{}",
        &text[..at],
        &text[at..]
    );
    let path = dir.path("ptz.toml");
    std::fs::write(&path, text).unwrap();
    path
}

fn ptz(path: &Path) -> PtzSpec {
    match AgentSpec::load(path).unwrap() {
        AgentSpec::Ptz(s) => s,
        AgentSpec::Robot(_) => unreachable!("a PTZ agent file"),
    }
}

fn map() -> HomeMap {
    HomeMap::load(Path::new(MAP)).unwrap()
}

/// Where the head really is: a few centimetres and degrees off the map's
/// mount and the heading to the room's centre.
fn true_mount(spec: &PtzSpec) -> PtzGeometry {
    let map = map();
    let m = map.camera_mounts.iter().find(|m| m.name == MOUNT).unwrap();
    let mut g = spec.geometry(m, &map);
    g.eye_m = [g.eye_m[0] + 0.07, g.eye_m[1] - 0.05, g.eye_m[2] + 0.03];
    g.yaw_rad += 2.5f64.to_radians();
    g.pitch_rad -= 1.5f64.to_radians();
    g
}

/// Marks an installer would use: table corners, the floor, the bookcase.
const MARKS: [(&str, [f64; 3]); 5] = [
    ("coffee table, far left corner", [0.8, 1.6, 0.45]),
    ("coffee table, near right corner", [1.7, 2.2, 0.45]),
    ("floor tape by the door", [2.6, 3.2, 0.0]),
    ("floor tape by the bookcase", [3.3, 1.0, 0.0]),
    ("sofa arm", [0.35, 0.5, 0.45]),
];

fn degrees(g: &PtzGeometry, p: [f64; 3]) -> (f64, f64) {
    let (pan, tilt, _) = g.angles(p);
    let (pan, tilt) = (pan.to_degrees(), tilt.to_degrees());
    assert!(
        pan.abs() < 100.0 && tilt.abs() < 25.0,
        "{p:?} at pan {pan}, tilt {tilt}"
    );
    (pan, tilt)
}

fn marks_file(
    dir: &TempDir,
    name: &str,
    with_angles: Option<&PtzGeometry>,
    moved: Option<usize>,
) -> PathBuf {
    let mut text = String::new();
    for (i, (n, p)) in MARKS.iter().enumerate() {
        let mut at = *p;
        if moved == Some(i) {
            at[0] += 0.5;
        }
        text.push_str(&format!("[[mark]]\nname = \"{n}\"\nat_m = {at:?}\n"));
        if let Some(g) = with_angles {
            let (pan, tilt) = degrees(g, *p);
            text.push_str(&format!("pan_deg = {pan:.3}\ntilt_deg = {tilt:.3}\n"));
        }
        text.push('\n');
    }
    let path = dir.path(name);
    std::fs::write(&path, text).unwrap();
    path
}

fn calibrate_args(agent: &Path, marks: &Path) -> Vec<String> {
    [
        "agent",
        "calibrate-ptz",
        agent.to_str().unwrap(),
        "--map",
        MAP,
        "--mount",
        MOUNT,
        "--marks",
        marks.to_str().unwrap(),
    ]
    .map(String::from)
    .to_vec()
}

/// Runs `homeseek agent calibrate-ptz` on `agent` with `marks`, no head.
fn calibrate(agent: &Path, marks: &Path) -> std::process::Output {
    let args = calibrate_args(agent, marks);
    run(&args.iter().map(String::as_str).collect::<Vec<_>>(), None)
}

/// The calibrated pose is the true one.
fn assert_recovered(agent: &Path, truth: &PtzGeometry) {
    let spec = ptz(agent);
    let m = spec.mount.expect("a [mount] written");
    let e = m.eye_m();
    let shift = ((e[0] - truth.eye_m[0]).powi(2)
        + (e[1] - truth.eye_m[1]).powi(2)
        + (e[2] - truth.eye_m[2]).powi(2))
    .sqrt();
    assert!(shift < 0.05, "mount at {e:?}, truly {:?}", truth.eye_m);
    let dyaw = (m.yaw_deg - truth.yaw_rad.to_degrees() + 180.0).rem_euclid(360.0) - 180.0;
    assert!(
        dyaw.abs() < 0.5,
        "yaw {} vs {}",
        m.yaw_deg,
        truth.yaw_rad.to_degrees()
    );
    assert!(
        (m.pitch_deg - truth.pitch_rad.to_degrees()).abs() < 0.5,
        "pitch {} vs {}",
        m.pitch_deg,
        truth.pitch_rad.to_degrees()
    );
    assert!(m.residual_deg.unwrap() < 0.2, "{m:?}");
}

/// The simulated camera (its VISCA head and its stream, on the true mount),
/// a gateway, and `homeseek agent ptz` driving the camera.
struct Rig {
    gw: GatewayProc,
    s: zenoh::Session,
    sim: SimVisca,
    stream: Option<SimStream>,
    _agent: Proc,
    grid: Grid,
    book: [f64; 3],
}

impl Rig {
    async fn start(dir: &TempDir, agent: &Path, truth: &PtzGeometry) -> Self {
        Self::start_with(dir, agent, truth, &[]).await
    }

    /// With `extra` flags for `homeseek agent ptz`.
    async fn start_with(
        dir: &TempDir,
        agent: &Path,
        truth: &PtzGeometry,
        extra: &[String],
    ) -> Self {
        // The home: the book on the coffee table, seen by a camera on the true mount.
        let map = map();
        let grid = Grid::new(&map, 0.05).unwrap();
        let mut home = SimHome::new(
            map.clone(),
            Catalogue::load(Path::new("deploy/objects/catalogue.toml")).unwrap(),
        );
        let book = [1.3, 1.85, 0.45];
        home.place_at("book", grid.cell_at(book), book, false)
            .unwrap();
        let sim = SimVisca::start("127.0.0.1:0").unwrap();
        let stream = SimStream::start(
            "127.0.0.1:0",
            StreamScene {
                home: Arc::new(home),
                geometry: truth.clone(),
                head: sim.watch(),
                size_px: (320, 240),
                fps: 15.0,
                seed: 7,
            },
        )
        .unwrap();
        let gw = GatewayProc::start(dir, "home", free_port(), &dir.path("g.db"));
        let s = session(&[gw.port]).await;
        wait_for_role(&s, "home", "gateway", Duration::from_secs(10)).await;
        let beliefs = dir.path("beliefs");
        let mut args = gw.cli_flags();
        args.extend(
            [
                "agent",
                "ptz",
                "--agent",
                agent.to_str().unwrap(),
                "--map",
                MAP,
                "--mount",
                MOUNT,
                "--visca",
                &sim.addr().to_string(),
                "--source",
                &stream.url(),
                "--belief-out",
                beliefs.to_str().unwrap(),
            ]
            .map(String::from),
        );
        args.extend(extra.iter().cloned());
        let agent = spawn(
            &args.iter().map(String::as_str).collect::<Vec<_>>(),
            &dir.path("agent.log"),
        );
        wait_for_agents(&s, "home", 1).await;
        Rig {
            gw,
            s,
            sim,
            stream: Some(stream),
            _agent: agent,
            grid,
            book,
        }
    }
}

#[test]
fn calibrate_ptz_recovers_a_known_mount_from_the_head_centred_on_marks_and_refuses_a_bad_fit() {
    let dir = TempDir::new("ptz-calibrate");
    let agent = agent_file(&dir);
    let truth = true_mount(&ptz(&agent));
    let sim = SimVisca::start("127.0.0.1:0").unwrap();
    // The installer centres the head on each mark with its remote and
    // presses Enter; the command reads the head over VISCA.
    let marks = marks_file(&dir, "marks.toml", None, None);
    let mut args = calibrate_args(&agent, &marks);
    args.extend(["--visca".into(), sim.addr().to_string()]);
    let mut child = Command::new(BIN)
        .args(&args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let out = child.stdout.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(out).lines() {
            if tx.send(line.unwrap()).is_err() {
                break;
            }
        }
    });
    let mut stdin = child.stdin.take().unwrap();
    let mut said = Vec::new();
    let mut prompted = 0;
    while let Ok(line) = rx.recv_timeout(Duration::from_secs(60)) {
        if let Some(rest) = line
            .strip_prefix("mark ")
            .filter(|r| r.starts_with(|c: char| c.is_ascii_digit()))
        {
            let i: usize = rest.split('/').next().unwrap().parse().unwrap();
            let (pan, tilt) = degrees(&truth, MARKS[i - 1].1);
            sim.set(pan, tilt, 0.0);
            stdin.write_all(b"\n").unwrap();
            stdin.flush().unwrap();
            prompted += 1;
        }
        said.push(line);
    }
    let status = child.wait().unwrap();
    let mut err = String::new();
    std::io::Read::read_to_string(&mut child.stderr.take().unwrap(), &mut err).unwrap();
    assert!(status.success(), "{}\n{err}", said.join("\n"));
    assert_eq!(prompted, MARKS.len(), "{said:?}");
    assert!(
        said.iter().any(|l| l.contains("rms over 5 marks")),
        "{said:?}"
    );
    assert_recovered(&agent, &truth);
    // The installer's file keeps its comments.
    let text = std::fs::read_to_string(&agent).unwrap();
    assert!(text.contains("# A ceiling PTZ camera agent"), "{text}");
    assert!(text.contains("[mount]"), "{text}");

    // A mark typed half a metre off is named and the file left as it was.
    let bad = marks_file(&dir, "bad.toml", Some(&truth), Some(3));
    let out = calibrate(&agent, &bad);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("calibration refused") && err.contains(MARKS[3].0),
        "{err}"
    );
    assert_eq!(std::fs::read_to_string(&agent).unwrap(), text);

    // Too few marks, or marks without readings and no head, are refused by name.
    let three = dir.path("two.toml");
    let all = std::fs::read_to_string(marks_file(&dir, "m2.toml", Some(&truth), None)).unwrap();
    std::fs::write(
        &three,
        all.split("\n\n").take(2).collect::<Vec<_>>().join("\n\n"),
    )
    .unwrap();
    let out = calibrate(&agent, &three);
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("at least 3"),
        "{out:?}"
    );
    let out = calibrate(&agent, &marks);
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("--visca"),
        "{out:?}"
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn homeseek_agent_ptz_finds_the_book_over_visca_and_a_stream_pointing_where_the_planner_chose(
) {
    let dir = TempDir::new("ptz-agent");
    let agent = agent_file(&dir);
    let truth = true_mount(&ptz(&agent));
    // Calibrated from marks whose readings the installer wrote down.
    let marks = marks_file(&dir, "marks.toml", Some(&truth), None);
    let out = calibrate(&agent, &marks);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_recovered(&agent, &truth);

    let rig = Rig::start(&dir, &agent, &truth).await;
    let (map, grid, book) = (map(), rig.grid.clone(), rig.book);
    let (gw, sim, beliefs) = (&rig.gw, &rig.sim, dir.path("beliefs"));
    let mut args = gw.cli_flags();
    args.extend(["search", "book", "--json", "--wait-s", "300"].map(String::from));
    let out = run(&args.iter().map(String::as_str).collect::<Vec<_>>(), None);
    let text = stdout(&out);
    assert!(
        out.status.success(),
        "{text}\n{}\n{}",
        String::from_utf8_lossy(&out.stderr),
        std::fs::read_to_string(dir.path("agent.log")).unwrap_or_default()
    );
    let json_end = text.rfind('}').unwrap() + 1;
    let notice: serde_json::Value = serde_json::from_str(&text[..json_end]).unwrap();
    assert_eq!(notice["found"], true, "{notice}");
    let p = &notice["position_m"];
    let at: Vec<f64> = (0..3).map(|i| p[i].as_f64().unwrap()).collect();
    let d =
        ((at[0] - book[0]).powi(2) + (at[1] - book[1]).powi(2) + (at[2] - book[2]).powi(2)).sqrt();
    assert!(d < 0.35, "found at {at:?}, truly {book:?}");

    // Every look's cell: the head was commanded there, and read back there.
    let planner = PtzAgent::new(
        ptz(&agent),
        map.camera_mounts.iter().find(|m| m.name == MOUNT).unwrap(),
        &map,
        &grid,
        &vec![true; map.lights.len()],
    );
    let dump = belief_dump(&beliefs);
    let looks = dump["looks"].as_array().unwrap();
    assert!(!looks.is_empty());
    let trail = sim.trail();
    for l in looks {
        let cell = l["view"]["centre"].as_u64().unwrap() as usize;
        let (pan, tilt, zoom) = planner.ptz_for(cell);
        let want = (
            pan_counts(pan.to_degrees()).unwrap(),
            tilt_counts(tilt.to_degrees()).unwrap(),
            (zoom * f64::from(ZOOM_TELE)).round() as u16,
        );
        assert!(
            trail.contains(&want),
            "cell {cell}: the head never went to {want:?} (it went to {trail:?})"
        );
    }
}

/// A camera whose picture is lost mid-service: its next search fails
/// saying why, counts nothing unseen as searched, and the agent stays up.
#[tokio::test(flavor = "multi_thread")]
async fn regression_a_ptz_agent_whose_stream_is_lost_fails_its_search_saying_so_and_stays_up() {
    let dir = TempDir::new("ptz-lost");
    let agent = agent_file(&dir);
    let truth = true_mount(&ptz(&agent));
    let mut rig = Rig::start(&dir, &agent, &truth).await;
    let key =
        homeseek_keyexprs::keys::AgentProgressKey::new(id("home"), id("ptz-evi-d100")).to_string();
    let got = Arc::new(std::sync::Mutex::new(Vec::new()));
    let g2 = got.clone();
    let _sub = homeseek_zenoh::subscribe::<homeseek_keyexprs::agents::SearchProgress, _>(
        &rig.s,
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
    drop(rig.stream.take());
    let mut args = rig.gw.cli_flags();
    args.extend(["search", "book", "--json", "--wait-s", "120"].map(String::from));
    let out = run(&args.iter().map(String::as_str).collect::<Vec<_>>(), None);
    let text = stdout(&out);
    assert!(!out.status.success(), "{text}");
    let steps = got.lock().unwrap().clone();
    let failed = steps
        .iter()
        .find(|p| p.state == homeseek_keyexprs::agents::SearchState::Failed)
        .unwrap_or_else(|| panic!("no failed progress: {steps:?}"));
    assert!(failed.detail.contains("gave no frame"), "{failed:?}");
    // Its first look saw nothing, so nothing counts as searched.
    assert!(failed.residual > 0.999, "{failed:?}");
    // The agent is still up, for when its camera comes back.
    assert_eq!(wait_for_agents(&rig.s, "home", 1).await.len(), 1);
}

/// What an installer mistypes is refused naming the flag, before anything
/// starts: the mount, the VISCA address, a head that does not answer, the
/// picture's source.
#[test]
fn homeseek_agent_ptz_refuses_bad_flags_by_name() {
    let dir = TempDir::new("ptz-flags");
    let agent = agent_file(&dir);
    let sim = SimVisca::start("127.0.0.1:0").unwrap();
    let silent = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let head = sim.addr().to_string();
    let quiet = silent.local_addr().unwrap().to_string();
    let a = agent.to_str().unwrap();
    for (args, want) in [
        (
            vec!["--mount", "attic", "--visca", &head, "--source", "x.mp4"],
            "ptz-living and ptz-bedroom",
        ),
        (
            vec![
                "--mount",
                MOUNT,
                "--visca",
                "ftp://cam",
                "--source",
                "x.mp4",
            ],
            "--visca ftp://cam",
        ),
        (
            vec![
                "--mount",
                MOUNT,
                "--visca",
                "serial:/dev/ttyUSB9@1234",
                "--source",
                "x.mp4",
            ],
            "baud `1234`",
        ),
        (
            vec![
                "--mount",
                MOUNT,
                "--visca",
                &quiet,
                "--visca-timeout",
                "1s",
                "--source",
                "x.mp4",
            ],
            "no camera answered VISCA over IP",
        ),
        (
            vec![
                "--mount",
                MOUNT,
                "--visca",
                &head,
                "--source",
                "gopher://cam",
            ],
            "--source gopher://cam",
        ),
        (
            vec![
                "--mount",
                MOUNT,
                "--visca",
                &head,
                "--source",
                "/nonexistent.mp4",
            ],
            "no such file",
        ),
    ] {
        let mut all = vec!["agent", "ptz", "--agent", a, "--map", MAP];
        all.extend(args);
        let out = run(&all, None);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(1), "{all:?}: {err}");
        assert!(err.contains(want), "{all:?}: {err}");
    }
}

/// The camera's looks of its own in a search (its belief dump), and how
/// many of its reports were RFID rounds that read the tag.
fn own_looks(beliefs: &Path) -> (usize, usize) {
    let dump = belief_dump(beliefs);
    let looks = dump["looks"].as_array().unwrap();
    let camera = looks.iter().filter(|l| l["rfid"].is_null()).count();
    let reads = looks
        .iter()
        .filter(|l| !l["rfid"].is_null() && l["outcome"] == "hit")
        .count();
    (camera, reads)
}

/// Runs `homeseek search book` on the rig; where it was found.
fn search_book(rig: &Rig) -> [f64; 3] {
    let mut args = rig.gw.cli_flags();
    args.extend(["search", "book", "--json", "--wait-s", "300"].map(String::from));
    let out = run(&args.iter().map(String::as_str).collect::<Vec<_>>(), None);
    let text = stdout(&out);
    assert!(out.status.success(), "{text}");
    let json_end = text.rfind('}').unwrap() + 1;
    let notice: serde_json::Value = serde_json::from_str(&text[..json_end]).unwrap();
    assert_eq!(notice["found"], true, "{notice}");
    let p = &notice["position_m"];
    [0, 1, 2].map(|i| p[i].as_f64().unwrap())
}

/// Section 2: a fixed UHF reader under the coffee table, over LLRP (the
/// simulated reader), reads the book's tag; the read, fused as a
/// likelihood over the antenna's field before any camera sees the book,
/// draws the PTZ camera's search there: it finds the book in fewer looks
/// than without the reader.
#[tokio::test(flavor = "multi_thread")]
async fn an_rfid_read_over_llrp_draws_the_ptz_search_to_the_antennas_field() {
    use homeseek_search::rfid::RfidModel;
    use homeseek_sim::devices::rfid::{SimReader, SimTag};
    let dir = TempDir::new("ptz-rfid");
    let agent = agent_file(&dir);
    let truth = true_mount(&ptz(&agent));
    let marks = marks_file(&dir, "marks.toml", Some(&truth), None);
    assert!(calibrate(&agent, &marks).status.success());
    // Without a reader.
    let (without, _) = {
        let rig = Rig::start(&dir, &agent, &truth).await;
        let at = search_book(&rig);
        assert!(dist(at, rig.book) < 0.35, "{at:?}");
        own_looks(&dir.path("beliefs"))
    };
    // A fresh home (its store has not heard of the find), same camera file.
    let dir = TempDir::new("ptz-rfid-reader");
    // With a reader whose field takes in the coffee table (and the book).
    let (at, toward) = ([1.25, 1.2, 0.3], [1.3, 2.0, 0.45]);
    let model = RfidModel::default();
    let grid = Grid::new(&map(), 0.05).unwrap();
    let mut field = Vec::new();
    model.field(&grid, at, toward, &mut field);
    let book_cell = grid.cell_at([1.3, 1.85, 0.45]);
    assert!(
        field.iter().any(|(k, _)| *k == book_cell),
        "the book is in the field"
    );
    let epc = Catalogue::load(Path::new("deploy/objects/catalogue.toml"))
        .unwrap()
        .get("book")
        .unwrap()
        .epc
        .clone();
    let reader = SimReader::start("127.0.0.1:0", 0.0, 5).unwrap();
    reader.set_in_range(vec![SimTag {
        epc: (0..epc.len())
            .step_by(2)
            .map(|i| u8::from_str_radix(&epc[i..i + 2], 16).unwrap())
            .collect(),
        rssi_dbm: -55,
    }]);
    let extra = [
        "--rfid".to_string(),
        reader.addr().to_string(),
        "--rfid-antenna".into(),
        format!(
            "{},{},{}:{},{},{}",
            at[0], at[1], at[2], toward[0], toward[1], toward[2]
        ),
    ];
    let rig = Rig::start_with(&dir, &agent, &truth, &extra).await;
    let found = search_book(&rig);
    assert!(dist(found, rig.book) < 0.35, "{found:?}");
    let (with, reads) = own_looks(&dir.path("beliefs"));
    eprintln!(
        "camera looks: {without} without the reader, {with} with it ({reads} RFID reads fused)"
    );
    assert!(reads >= 1, "no RFID read was fused");
    assert!(
        with < without,
        "with the reader {with} looks, without it {without}"
    );
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}
