//! End to end, the command line's safety: where
//! processes listen, "unreachable" told apart from "not found" by exit code
//! and `--json`, and errors a person can read. Real `homeseek` processes on
//! loopback; waits are on log lines, liveliness and replies.

mod support;

use std::collections::HashSet;
use std::io::{BufRead, BufReader};
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use homeseek_keyexprs::keys::EdgeEventKey;
use homeseek_keyexprs::{Clock, EventKind, SystemClock};
use homeseek_zenoh::publish;
use support::*;

const T: Duration = Duration::from_secs(30);

/// Runs `homeseek ARGS` to completion with the environment a person has:
/// no log filter set, no colour wish either way.
fn run_plain(args: &[&str]) -> Output {
    Command::new(BIN)
        .args(args)
        .env_remove("HOMESEEK_LOG")
        .env_remove("RUST_LOG")
        .env_remove("NO_COLOR")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The non-empty lines of `text`.
fn lines(text: &str) -> Vec<&str> {
    text.lines().filter(|l| !l.trim().is_empty()).collect()
}

/// No library internals: no source paths, no cargo registry.
fn assert_no_internals(text: &str) {
    for bad in [
        ".cargo/registry",
        "src/",
        ".rs:",
        "panicked",
        "RUST_BACKTRACE",
    ] {
        assert!(
            !text.contains(bad),
            "`{bad}` in what the user sees:\n{text}"
        );
    }
}

/// Waits until `path` holds `needle`, or the process ends (then fails).
fn wait_for_log(p: &mut Proc, needle: &str, within: Duration) -> String {
    let until = Instant::now() + within;
    loop {
        let text = p.log_text();
        if text.contains(needle) {
            return text;
        }
        if let Some(status) = p.child.try_wait().unwrap() {
            panic!("process ended ({status}) before logging `{needle}`:\n{text}");
        }
        assert!(
            Instant::now() < until,
            "no `{needle}` in the log within {within:?}:\n{text}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// One address of `/proc/net/tcp{,6}`: `0100007F:1D17`, or 32 hex digits
/// (four 32-bit words in host order) and the port.
fn parse_proc_addr(text: &str) -> Option<SocketAddr> {
    let (ip, port) = text.split_once(':')?;
    let port = u16::from_str_radix(port, 16).ok()?;
    let ip = match ip.len() {
        8 => IpAddr::from(u32::from_str_radix(ip, 16).ok()?.to_ne_bytes()),
        32 => {
            let mut bytes = [0u8; 16];
            for (i, chunk) in bytes.chunks_mut(4).enumerate() {
                let word = u32::from_str_radix(&ip[i * 8..i * 8 + 8], 16).ok()?;
                chunk.copy_from_slice(&word.to_ne_bytes());
            }
            let v6 = std::net::Ipv6Addr::from(bytes);
            // An IPv4-mapped address is the IPv4 address.
            v6.to_ipv4_mapped().map_or(IpAddr::V6(v6), IpAddr::V4)
        }
        _ => return None,
    };
    Some(SocketAddr::new(ip, port))
}

/// The TCP sockets `pid` listens on: its descriptors' socket inodes matched
/// against the kernel's tables, state 0A (LISTEN).
fn listening(pid: u32) -> HashSet<SocketAddr> {
    let mut inodes = HashSet::new();
    for fd in std::fs::read_dir(format!("/proc/{pid}/fd")).unwrap() {
        let Ok(link) = std::fs::read_link(fd.unwrap().path()) else {
            continue;
        };
        let link = link.to_string_lossy().into_owned();
        if let Some(inode) = link
            .strip_prefix("socket:[")
            .and_then(|s| s.strip_suffix(']'))
        {
            inodes.insert(inode.to_string());
        }
    }
    let mut out = HashSet::new();
    for table in ["/proc/net/tcp", "/proc/net/tcp6"] {
        let Ok(text) = std::fs::read_to_string(table) else {
            continue;
        };
        for line in text.lines().skip(1) {
            let f: Vec<&str> = line.split_whitespace().collect();
            if f.len() < 10 || f[3] != "0A" || !inodes.contains(f[9]) {
                continue;
            }
            out.insert(parse_proc_addr(f[1]).unwrap_or_else(|| panic!("{table}: {line}")));
        }
    }
    out
}

#[test]
fn proc_net_addresses_parse() {
    assert_eq!(
        parse_proc_addr("0100007F:1D17"),
        Some(SocketAddr::from(([127, 0, 0, 1], 7447)))
    );
    assert_eq!(
        parse_proc_addr("00000000:0050"),
        Some(SocketAddr::from(([0, 0, 0, 0], 80)))
    );
    let any6 = parse_proc_addr("00000000000000000000000000000000:1D17").unwrap();
    assert!(any6.ip().is_unspecified() && any6.port() == 7447);
    let lo6 = parse_proc_addr("00000000000000000000000001000000:1D17").unwrap();
    assert_eq!(lo6.ip(), "::1".parse::<IpAddr>().unwrap());
}

/// A loopback peer the test holds, listening on `port`, with no homeseek
/// node on it: something to connect to that is not a gateway.
async fn bare_peer(port: u16) -> zenoh::Session {
    homeseek_zenoh::SessionOptions::loopback(&[endpoint(port)], &[])
        .open()
        .await
        .unwrap()
}

// ---------------------------------------------------------------------------
// 4. Nothing listens where it was not asked.

#[tokio::test(flavor = "multi_thread")]
async fn a_sim_given_only_connect_listened_on_every_interface() {
    let dir = TempDir::new("listen-sim");
    let gw = GatewayProc::start(&dir, "home", free_port(), &dir.path("g.db"));
    let s = session(&[gw.port]).await;
    wait_for_role(&s, "home", "gateway", T).await;
    let mut sim = spawn_sim(
        &dir,
        &gw,
        &[
            "--map",
            "deploy/maps/flat-2room.toml",
            "--agent",
            "deploy/agents/ptz-evi-d100.toml@0",
            "--speedup",
            "0",
        ],
    );
    let log = wait_for_log(&mut sim, "agents up", T);
    let addrs = listening(sim.child.id());
    assert!(
        !addrs.is_empty(),
        "a peer listens for its neighbours, on this machine"
    );
    assert!(
        addrs
            .iter()
            .all(|a| a.ip() == IpAddr::V4(Ipv4Addr::LOCALHOST)),
        "a sim given only --connect listens on 127.0.0.1 only, not {addrs:?}"
    );
    assert!(
        log.contains("listening on this machine only (tcp/127.0.0.1"),
        "the start-up log says where it listens:\n{log}"
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn a_gateway_given_listen_listened_elsewhere_too() {
    let dir = TempDir::new("listen-gw");
    let port = free_port();
    let mut gw = GatewayProc::start(&dir, "home", port, &dir.path("g.db"));
    let log = wait_for_log(&mut gw.proc, "gateway running", T);
    let addrs = listening(gw.proc.child.id());
    assert_eq!(
        addrs,
        HashSet::from([SocketAddr::from(([127, 0, 0, 1], port))]),
        "a gateway listens only where --listen says"
    );
    assert!(
        log.contains(&format!("listening on {}", endpoint(port))),
        "the start-up log says where it listens:\n{log}"
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn a_gateway_given_no_listen_listened_on_every_interface() {
    // The default port is fixed: skip (saying why) when something has it.
    if std::net::TcpListener::bind(("127.0.0.1", 7447)).is_err()
        || std::net::TcpListener::bind(("0.0.0.0", 7447)).is_err()
    {
        eprintln!("skipped: port 7447 is taken on this machine, the default cannot be tried");
        return;
    }
    let dir = TempDir::new("listen-default");
    let db = dir.path("g.db");
    let mut gw = spawn(
        &["--no-multicast", "gateway", "--db", db.to_str().unwrap()],
        &dir.path("gw.log"),
    );
    let until = Instant::now() + T;
    let log = loop {
        let text = gw.log_text();
        if text.contains("gateway running") {
            break text;
        }
        if gw.child.try_wait().unwrap().is_some() {
            if text.contains("already in use") {
                eprintln!("skipped: port 7447 was taken meanwhile: {text}");
                return;
            }
            panic!("the gateway ended:\n{text}");
        }
        assert!(Instant::now() < until, "no start-up line:\n{text}");
        std::thread::sleep(Duration::from_millis(50));
    };
    let addrs = listening(gw.child.id());
    assert_eq!(
        addrs,
        HashSet::from([SocketAddr::from(([127, 0, 0, 1], 7447))]),
        "a gateway given no --listen listens on this machine only"
    );
    assert!(
        log.contains("listening on tcp/127.0.0.1:7447"),
        "the start-up log says where it listens:\n{log}"
    );
}

// ---------------------------------------------------------------------------
// 5. "Unreachable" is not "not found".

/// A recording with one sighting in it, made by `homeseek record`.
async fn recording(dir: &TempDir) -> std::path::PathBuf {
    let port = free_port();
    let s = bare_peer(port).await;
    let rec = dir.path("one.mcap");
    let mut recorder = spawn(
        &[
            "--home",
            "rec",
            "--connect",
            &endpoint(port),
            "--no-multicast",
            "record",
            "--out",
            rec.to_str().unwrap(),
        ],
        &dir.path("record.log"),
    );
    wait_for_role(&s, "rec", "tool", T).await;
    let key = EdgeEventKey::new(id("rec"), id("cam-a")).to_string();
    // The file is readable while it is written: publish (again, each second)
    // until a sighting is in it.
    let until = Instant::now() + T;
    let mut n = 0;
    while !homeseek_recorder::read_recording(&rec)
        .unwrap_or_default()
        .iter()
        .any(|r| r.key == key)
    {
        assert!(Instant::now() < until, "the sighting never reached {rec:?}");
        if n % 10 == 0 {
            let e = sighting(
                "cam-a",
                1 + n / 10,
                SystemClock.now_ns(),
                EventKind::Placed,
                &["book"],
                Some([1.0, 1.0, 1.0]),
            );
            publish(&s, &key, &e).await.unwrap();
        }
        n += 1;
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert!(recorder.term().success(), "{}", recorder.log_text());
    rec
}

/// `--home h --connect tcp/127.0.0.1:PORT --no-multicast`, then `args`.
fn at(port: u16, args: &[&str]) -> Output {
    let ep = endpoint(port);
    let mut all = vec!["--home", "h", "--connect", &ep, "--no-multicast"];
    all.extend_from_slice(args);
    run_plain(&all)
}

#[tokio::test(flavor = "multi_thread")]
async fn with_no_gateway_commands_said_not_found_or_succeeded() {
    let dir = TempDir::new("unreachable");
    let rec = recording(&dir).await;
    // Nothing listens on this port.
    let port = free_port();
    let ep = endpoint(port);
    for args in [
        vec!["search", "book"],
        vec!["search", "book", "--json"],
        vec!["get", "book"],
        vec!["get", "book", "--json"],
        vec!["find", "book", "--answers", "q"],
        vec!["replay", rec.to_str().unwrap(), "--wait-s", "1"],
    ] {
        let out = at(port, &args);
        let err = stderr(&out);
        assert_eq!(
            out.status.code(),
            Some(2),
            "{args:?} with no gateway is exit 2 (nothing reachable):\n{err}"
        );
        assert!(
            err.contains("no gateway answered") && err.contains(&ep),
            "{args:?} says that no gateway answered, at which endpoint:\n{err}"
        );
        assert!(
            !stdout(&out).contains("nobody"),
            "{args:?}: {}",
            stdout(&out)
        );
        assert_no_internals(&err);
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn nodes_with_no_gateway_waited_for_its_timeout_and_exited_0() {
    let port = free_port();
    let ep = endpoint(port);
    // With a 600 s timeout, a `nodes` that waits for it instead of seeing
    // that nothing is connected is caught by the 120 s bound below (a bound
    // with a wide margin, not a speed target).
    let mut child = Command::new(BIN)
        .args([
            "--home",
            "h",
            "--connect",
            &ep,
            "--no-multicast",
            "--timeout",
            "600",
            "nodes",
        ])
        .env_remove("HOMESEEK_LOG")
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let until = Instant::now() + Duration::from_secs(120);
    while child.try_wait().unwrap().is_none() {
        if Instant::now() >= until {
            child.kill().ok();
            panic!("`nodes` with nothing connected waited for its --timeout");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = child.wait_with_output().unwrap();
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(2), "nothing reachable:\n{err}");
    assert!(
        err.contains("no gateway answered") && err.contains(&ep),
        "{err}"
    );
    assert!(!stdout(&out).contains("no live homeseek nodes"));
}

#[tokio::test(flavor = "multi_thread")]
async fn get_of_an_unknown_tag_was_not_told_from_an_error() {
    let dir = TempDir::new("get-unknown");
    let gw = GatewayProc::start(&dir, "home", free_port(), &dir.path("g.db"));
    let s = session(&[gw.port]).await;
    wait_for_role(&s, "home", "gateway", T).await;
    let mut flags = gw.cli_flags();
    flags.extend(["get".into(), "never-seen".into()]);
    let refs: Vec<&str> = flags.iter().map(String::as_str).collect();
    let out = run_plain(&refs);
    assert_eq!(out.status.code(), Some(3), "not found:\n{}", stderr(&out));
    assert!(stderr(&out).contains("never-seen"), "{}", stderr(&out));
    assert_no_internals(&stderr(&out));
    let mut flags = gw.cli_flags();
    flags.extend([
        "find".into(),
        "never-seen".into(),
        "--answers".into(),
        "q".into(),
    ]);
    let refs: Vec<&str> = flags.iter().map(String::as_str).collect();
    let out = run_plain(&refs);
    assert_eq!(out.status.code(), Some(3), "not found:\n{}", stderr(&out));
}

/// `homeseek search ARGS --json` against `gw`: the exit code and the notice.
fn search_json(gw: &GatewayProc, args: &[&str]) -> (Option<i32>, serde_json::Value, String) {
    let mut flags = gw.cli_flags();
    flags.push("search".into());
    flags.extend(args.iter().map(|a| a.to_string()));
    flags.push("--json".into());
    let refs: Vec<&str> = flags.iter().map(String::as_str).collect();
    let out = run_plain(&refs);
    let notice: serde_json::Value = serde_json::from_str(&stdout(&out))
        .unwrap_or_else(|e| panic!("{e}: {}\n{}", stdout(&out), stderr(&out)));
    (out.status.code(), notice, stderr(&out))
}

#[tokio::test(flavor = "multi_thread")]
async fn search_with_no_agent_said_found_by_nobody() {
    let dir = TempDir::new("search-no-agent");
    let gw = GatewayProc::start(&dir, "home", free_port(), &dir.path("g.db"));
    let s = session(&[gw.port]).await;
    wait_for_role(&s, "home", "gateway", T).await;
    let (code, notice, err) = search_json(&gw, &["book"]);
    assert_eq!(
        code,
        Some(2),
        "no agent is nothing reachable:\n{notice}\n{err}"
    );
    assert_eq!(notice["outcome"], "unreachable", "{notice}");
    assert!(
        notice.get("by").is_none(),
        "nobody answered: no `by`: {notice}"
    );
    assert!(
        notice["text"].as_str().unwrap().contains("No search agent"),
        "{notice}"
    );
}

/// A map whose one camera mount is inside a pillar: its agent sees nothing.
const BLIND_MAP: &str = "tests/data/blind-map.toml";

/// A gateway and a sim of the blind map with its one PTZ agent, up.
async fn blind_home(name: &str) -> (TempDir, GatewayProc, zenoh::Session, Proc) {
    gateway_and_sim(
        name,
        &[
            "--map",
            BLIND_MAP,
            "--agent",
            "deploy/agents/ptz-evi-d100.toml@0",
            "--speedup",
            "0",
        ],
        1,
    )
    .await
}

#[tokio::test(flavor = "multi_thread")]
async fn a_search_nobody_could_see_for_said_by_nobody() {
    let (_dir, gw, _s, _sim) = blind_home("search-blind").await;
    let (code, notice, err) = search_json(&gw, &["book"]);
    assert_eq!(code, Some(3), "not found:\n{notice}\n{err}");
    assert_eq!(notice["outcome"], "not_found", "{notice}");
    assert!(
        notice.get("by").is_none(),
        "nobody found it: no `by`: {notice}"
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn replay_into_nothing_published_anyway_and_exited_0() {
    let dir = TempDir::new("replay-nothing");
    let rec = recording(&dir).await;
    // Connected, but to no homeseek node.
    let port = free_port();
    let _peer = bare_peer(port).await;
    let file = rec.to_str().unwrap();
    let out = at(port, &["replay", file, "--wait-s", "2"]);
    let err = stderr(&out);
    assert_eq!(
        out.status.code(),
        Some(2),
        "refused without --force:\n{err}"
    );
    assert!(
        err.contains("no homeseek node answered")
            && err.contains(&endpoint(port))
            && err.contains("--force"),
        "{err}"
    );
    assert!(!err.contains("replayed"), "nothing published:\n{err}");
    // With --force it publishes, also with nothing there at all.
    for p in [port, free_port()] {
        let out = at(p, &["replay", file, "--wait-s", "1", "--force"]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(0), "--force publishes:\n{err}");
        let replayed: u64 = err
            .split("replayed ")
            .nth(1)
            .and_then(|t| t.split(' ').next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no `replayed N messages`:\n{err}"));
        assert!(replayed >= 1, "{err}");
    }
}

#[test]
fn exit_codes_were_not_documented() {
    let out = run_plain(&["--help"]);
    let help = stdout(&out);
    for code in [
        "0 success",
        "3 not found",
        "2 nothing reachable",
        "1 any other error",
    ] {
        assert!(help.contains(code), "--help lacks `{code}`:\n{help}");
    }
    let readme =
        std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("README.md")).unwrap();
    let section = readme
        .split("### Exit codes")
        .nth(1)
        .expect("README has an Exit codes section");
    for row in ["| 0 |", "| 1 |", "| 2 |", "| 3 |", "| 130 |"] {
        assert!(section.contains(row), "README's exit codes lack `{row}`");
    }
}

// ---------------------------------------------------------------------------
// 6. Errors a person can read.

#[test]
fn an_endpoint_without_tcp_printed_zenoh_internals() {
    let out = run_plain(&[
        "--connect",
        "127.0.0.1:17447",
        "--no-multicast",
        "get",
        "book",
    ]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert_eq!(lines(&err).len(), 1, "one line:\n{err}");
    assert!(
        err.contains("--connect 127.0.0.1:17447") && err.contains("tcp/127.0.0.1:17447"),
        "names the flag and the fix:\n{err}"
    );
    assert_no_internals(&err);
    let out = run_plain(&["--listen", "127.0.0.1:0", "--no-multicast", "sim"]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("--listen 127.0.0.1:0"), "{err}");
    assert_no_internals(&err);
}

#[test]
fn a_gateway_on_a_port_in_use_printed_zenoh_internals() {
    let dir = TempDir::new("port-in-use");
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port();
    let db = dir.path("g.db");
    let out = run_plain(&[
        "--listen",
        &endpoint(port),
        "--no-multicast",
        "gateway",
        "--db",
        db.to_str().unwrap(),
    ]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    let said = lines(&err);
    assert_eq!(said.len(), 1, "one sentence:\n{err}");
    assert!(
        said[0].contains("already in use") && said[0].contains(&port.to_string()),
        "{err}"
    );
    assert_no_internals(&err);
    // A host name is not tried before zenoh: zenoh's failure is translated,
    // and its own words are kept for -vv.
    let by_name = format!("tcp/localhost:{port}");
    // `localhost` may also name ::1: hold the port there too, where there is one.
    let taken6 = std::net::TcpListener::bind(("::1", port)).ok();
    let gateway = ["--no-multicast", "gateway", "--db", db.to_str().unwrap()];
    let mut args = vec!["--listen", &by_name];
    args.extend_from_slice(&gateway);
    let out = run_plain(&args);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    let said = lines(&err);
    assert_eq!(said.len(), 1, "one sentence:\n{err}");
    assert!(
        said[0].contains("already in use") && said[0].contains(&by_name),
        "{err}"
    );
    assert_no_internals(&err);
    args.insert(0, "-vv");
    let out = run_plain(&args);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("zenoh: ") && lines(&err).len() > 1,
        "-vv keeps zenoh's own words:\n{err}"
    );
    drop((taken, taken6));
}

#[test]
fn a_gateway_logging_to_a_file_wrote_colour_codes() {
    let dir = TempDir::new("no-colour");
    // With the tests' HOMESEEK_LOG, and with the default filter.
    for with_filter in [true, false] {
        let port = free_port();
        let log = dir.path(&format!("gw-{with_filter}.log"));
        let db = dir.path(&format!("g-{with_filter}.db"));
        let mut c = Command::new(BIN);
        c.args([
            "--listen",
            &endpoint(port),
            "--no-multicast",
            "gateway",
            "--db",
            db.to_str().unwrap(),
        ])
        .env_remove("NO_COLOR")
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(std::fs::File::create(&log).unwrap());
        if with_filter {
            c.env("HOMESEEK_LOG", "info,zenoh=warn");
        } else {
            c.env_remove("HOMESEEK_LOG");
        }
        let mut gw = Proc {
            child: c.spawn().unwrap(),
            log: log.clone(),
        };
        wait_for_log(&mut gw, "gateway running", T);
        gw.term();
        let bytes = std::fs::read(&log).unwrap();
        assert!(!bytes.is_empty());
        assert!(
            !bytes.contains(&0x1b),
            "ESC in a log file (filter set: {with_filter}):\n{}",
            String::from_utf8_lossy(&bytes)
        );
    }
}

/// A pseudo-terminal: (master, slave).
fn pty() -> (std::fs::File, std::fs::File) {
    use std::os::fd::FromRawFd;
    let (mut master, mut slave) = (-1, -1);
    // SAFETY: openpty writes two descriptors it opened; nothing else is passed.
    let rc = unsafe {
        libc::openpty(
            &mut master,
            &mut slave,
            std::ptr::null_mut(),
            std::ptr::null(),
            std::ptr::null(),
        )
    };
    assert_eq!(rc, 0, "openpty: {}", std::io::Error::last_os_error());
    // SAFETY: both descriptors are open and owned by nothing else.
    unsafe {
        (
            std::fs::File::from_raw_fd(master),
            std::fs::File::from_raw_fd(slave),
        )
    }
}

/// What a gateway writes on a terminal until it runs, with `NO_COLOR` set or not.
fn gateway_on_a_terminal(no_colour: bool) -> Vec<u8> {
    use std::io::Read;
    let dir = TempDir::new("tty");
    let db = dir.path("g.db");
    let (mut master, slave) = pty();
    let mut c = Command::new(BIN);
    c.args([
        "--listen",
        &endpoint(free_port()),
        "--no-multicast",
        "gateway",
        "--db",
        db.to_str().unwrap(),
    ])
    .env("HOMESEEK_LOG", "info,zenoh=warn")
    .env_remove("RUST_LOG")
    .stdin(Stdio::null())
    .stdout(Stdio::null())
    .stderr(slave);
    if no_colour {
        c.env("NO_COLOR", "1");
    } else {
        c.env_remove("NO_COLOR");
    }
    let mut gw = Proc {
        child: c.spawn().unwrap(),
        log: dir.path("unused.log"),
    };
    // The slave end was moved into `c`: drop it, so that the master reads
    // end (EIO) when the gateway has gone.
    drop(c);
    let got = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let g2 = got.clone();
    let reader = std::thread::spawn(move || {
        let mut buf = [0u8; 4096];
        while let Ok(n) = master.read(&mut buf) {
            if n == 0 {
                break;
            }
            g2.lock().unwrap().extend_from_slice(&buf[..n]);
        }
    });
    let until = Instant::now() + T;
    while !String::from_utf8_lossy(&got.lock().unwrap()).contains("gateway running") {
        assert!(
            gw.child.try_wait().unwrap().is_none(),
            "the gateway ended: {}",
            String::from_utf8_lossy(&got.lock().unwrap())
        );
        assert!(Instant::now() < until, "no start-up line on the terminal");
        std::thread::sleep(Duration::from_millis(50));
    }
    gw.term();
    reader.join().unwrap();
    let out = got.lock().unwrap().clone();
    out
}

#[test]
fn colour_on_a_terminal_ignored_no_color() {
    let coloured = gateway_on_a_terminal(false);
    assert!(
        coloured.contains(&0x1b),
        "colour on a terminal: {}",
        String::from_utf8_lossy(&coloured)
    );
    let plain = gateway_on_a_terminal(true);
    assert!(
        !plain.contains(&0x1b),
        "NO_COLOR: no colour codes: {}",
        String::from_utf8_lossy(&plain)
    );
}

/// A gateway and a sim of `lpr-1` with its robot and a PTZ camera on every
/// mount: enough nodes for `homeseek nodes` to print many lines.
async fn busy_home(name: &str) -> (TempDir, GatewayProc, zenoh::Session, Proc, usize) {
    let dir = TempDir::new(name);
    let gw = GatewayProc::start(&dir, "home", free_port(), &dir.path("g.db"));
    let s = session(&[gw.port]).await;
    wait_for_role(&s, "home", "gateway", T).await;
    let mut sim = spawn_sim(
        &dir,
        &gw,
        &["--map", "deploy/maps/lpr-1.toml", "--speedup", "0"],
    );
    let log = wait_for_log(&mut sim, "agents up", Duration::from_secs(120));
    let n = log
        .lines()
        .find(|l| l.contains("agents up"))
        .and_then(|l| l.split_once(": "))
        .map_or(0, |(_, names)| names.split(", ").count());
    assert!(n >= 2, "several agents:\n{log}");
    wait_for_agents(&s, "home", n).await;
    (dir, gw, s, sim, n)
}

#[tokio::test(flavor = "multi_thread")]
async fn nodes_into_a_closed_pipe_panicked() {
    let (_dir, gw, _s, _sim, agents) = busy_home("closed-pipe").await;
    let mut flags = gw.cli_flags();
    flags.push("nodes".into());
    // Every line it would print, when nothing closes the pipe.
    let full = run_plain(&flags.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(full.status.success(), "{}", stderr(&full));
    assert!(
        lines(&stdout(&full)).len() > agents + 1,
        "{}",
        stdout(&full)
    );
    // Read one line, then close the pipe, as `| head -1` does.
    let mut child = Command::new(BIN)
        .args(&flags)
        .env_remove("HOMESEEK_LOG")
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut first = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut first)
        .unwrap();
    assert!(!first.is_empty(), "a first line");
    let out = child.wait_with_output().unwrap();
    let err = stderr(&out);
    assert_ne!(out.status.code(), Some(101), "panicked:\n{err}");
    assert!(!err.contains("panicked"), "{err}");
    assert!(
        lines(&err).is_empty(),
        "a closed pipe ends the command quietly:\n{err}"
    );
    // Ended by the closed pipe (SIGPIPE), as Unix tools do, or done.
    use std::os::unix::process::ExitStatusExt;
    assert!(
        out.status.success() || out.status.signal() == Some(13),
        "{:?}",
        out.status
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn a_piped_search_was_silent_for_minutes() {
    let (dir, gw, _s, _sim) = blind_home("piped-search").await;
    let mut flags = gw.cli_flags();
    flags.extend(["search".into(), "book".into()]);
    let refs: Vec<&str> = flags.iter().map(String::as_str).collect();
    // Its stderr to a file, its stdout to a pipe.
    let err_path = dir.path("search.err");
    let out = Command::new(BIN)
        .args(&refs)
        .env_remove("HOMESEEK_LOG")
        .env_remove("RUST_LOG")
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(std::fs::File::create(&err_path).unwrap())
        .output()
        .unwrap();
    let err = std::fs::read_to_string(&err_path).unwrap();
    assert_eq!(out.status.code(), Some(3), "{err}");
    let progress = lines(&err);
    assert!(
        progress.iter().any(|l| l.starts_with("tier 1:"))
            && progress.iter().any(|l| l.starts_with("tier 2:")),
        "plain progress lines when stderr is not a terminal:\n{err}"
    );
    assert!(!err.contains('\u{1b}'), "no spinner codes:\n{err}");
    assert!(!err.contains('\r'), "no spinner redraws:\n{err}");
}

#[tokio::test(flavor = "multi_thread")]
async fn scouting_delay_warnings_reached_normal_output() {
    // With nothing to reach (where zenoh warns that scouting gave up) and
    // with a gateway.
    let port = free_port();
    let out = at(port, &["get", "book"]);
    assert!(!stderr(&out).contains("Scouting delay"), "{}", stderr(&out));
    let dir = TempDir::new("scouting");
    let gw = GatewayProc::start(&dir, "home", free_port(), &dir.path("g.db"));
    let s = session(&[gw.port]).await;
    wait_for_role(&s, "home", "gateway", T).await;
    for args in [vec!["nodes"], vec!["get", "book"]] {
        let mut flags = gw.cli_flags();
        flags.extend(args.iter().map(|a| a.to_string()));
        let out = run_plain(&flags.iter().map(String::as_str).collect::<Vec<_>>());
        let err = stderr(&out);
        assert!(!err.contains("Scouting delay"), "{args:?}:\n{err}");
        assert!(!err.contains("zenoh"), "{args:?}:\n{err}");
    }
}

#[test]
fn a_corrupt_database_repeated_sqlite_errors() {
    let dir = TempDir::new("corrupt-db");
    // Bytes of no format, longer than a header.
    let noise: Vec<u8> = (0u32..8192)
        .map(|i| (i.wrapping_mul(2_654_435_761) >> 13) as u8)
        .collect();
    // Not an SQLite file at all; and SQLite's header with noise after it,
    // which SQLite itself refuses (the error once repeated three times).
    let mut headed = b"SQLite format 3\0".to_vec();
    headed.extend_from_slice(&noise[16..]);
    for (name, bytes) in [("noise.db", noise.clone()), ("headed.db", headed)] {
        let db = dir.path(name);
        std::fs::write(&db, &bytes).unwrap();
        let out = run_plain(&[
            "--listen",
            &endpoint(free_port()),
            "--no-multicast",
            "gateway",
            "--db",
            db.to_str().unwrap(),
        ]);
        let err = stderr(&out);
        assert_eq!(out.status.code(), Some(1), "{name}: {err}");
        let said: Vec<&str> = lines(&err)
            .into_iter()
            .filter(|l| l.starts_with("homeseek:"))
            .collect();
        assert_eq!(said.len(), 1, "{name}: one sentence:\n{err}");
        assert!(
            said[0].contains(db.to_str().unwrap()) && said[0].contains("salvage"),
            "{name}: names the file and the fix:\n{err}"
        );
        // No part of it said twice (libraries repeat their source's text).
        let parts: Vec<&str> = said[0]
            .trim_start_matches("homeseek:")
            .split(": ")
            .map(str::trim)
            .filter(|p| p.len() > 8)
            .collect();
        for (i, p) in parts.iter().enumerate() {
            assert!(
                !parts[i + 1..]
                    .iter()
                    .any(|q| q.contains(p) || p.contains(q)),
                "{name}: `{p}` said twice:\n{err}"
            );
        }
        assert!(
            err.matches("not a database").count() <= 1,
            "{name}: SQLite's text once:\n{err}"
        );
        assert_no_internals(&err);
        assert_eq!(
            std::fs::read(&db).unwrap(),
            bytes,
            "{name}: the file was not changed"
        );
    }
}

#[test]
fn a_directory_given_as_db_was_called_damaged() {
    let dir = TempDir::new("db-dir");
    let out = run_plain(&[
        "--listen",
        &endpoint(free_port()),
        "--no-multicast",
        "gateway",
        "--db",
        dir.0.to_str().unwrap(),
    ]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    let said = lines(&err);
    assert_eq!(
        said.len(),
        1,
        "one sentence, before any start-up line:\n{err}"
    );
    assert!(
        said[0].contains("is a directory") && !said[0].contains("damaged"),
        "{err}"
    );
    assert_no_internals(&err);
}

/// Regression: a --db in a directory that exists but takes no files
/// (`/proc`) was said to be in a directory that "does not exist".
#[test]
fn a_db_in_proc_was_called_a_missing_directory() {
    let out = run_plain(&[
        "--listen",
        &endpoint(free_port()),
        "--no-multicast",
        "gateway",
        "--db",
        "/proc/homeseek-test.db",
    ]);
    let err = stderr(&out);
    assert_eq!(out.status.code(), Some(1), "{err}");
    let said: Vec<&str> = err.lines().filter(|l| l.starts_with("homeseek:")).collect();
    assert_eq!(said.len(), 1, "one sentence:\n{err}");
    assert!(
        said[0].contains("files cannot be created in /proc") && !said[0].contains("does not exist"),
        "{err}"
    );
    assert_no_internals(&err);
}
