//! Shared helpers of the end-to-end tests: real `homeseek` processes on free
//! loopback ports (multicast scouting off), and a test-side zenoh session.
//! Waits are on liveliness tokens and replies, never fixed sleeps.

#![allow(dead_code)]

pub mod relay;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

use homeseek_keyexprs::keys::{EdgeEventKey, NodesOfRole, ObjectKey, StoreStatsKey};
use homeseek_keyexprs::{
    Clock, EventKind, Id, Location, ObjectEvent, Roo, Source, StoreStats, SystemClock, Tag,
    TagScore,
};
use homeseek_zenoh::SessionOptions;

pub const BIN: &str = env!("CARGO_BIN_EXE_homeseek");

pub fn free_port() -> u16 {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    l.local_addr().unwrap().port()
}

pub fn endpoint(port: u16) -> String {
    format!("tcp/127.0.0.1:{port}")
}

/// A temporary directory removed on drop (a `tempfile` directory; `.0` is its path).
pub struct TempDir(pub PathBuf, tempfile::TempDir);
impl TempDir {
    pub fn new(name: &str) -> Self {
        let d = tempfile::Builder::new()
            .prefix(&format!("homeseek-e2e-{name}-"))
            .tempdir()
            .unwrap();
        Self(d.path().to_owned(), d)
    }
    pub fn path(&self, f: &str) -> PathBuf {
        self.0.join(f)
    }
}

/// A scenario file `DIR/<file>` of a desk rig in LPR-1 (seed 1, a frame
/// each 2 s) playing `duration_s` at `speedup` (0: as fast as it renders),
/// with `extra` TOML (puts, walks) after its rig.
pub fn desk_scenario(
    dir: &TempDir,
    file: &str,
    duration_s: f64,
    speedup: f64,
    extra: &str,
) -> PathBuf {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let path = dir.path(file);
    std::fs::write(
        &path,
        format!(
            "map = \"{}\"\ncatalogue = \"{}\"\nseed = 1\nsampling_s = 2.0\nduration_s = {duration_s:.1}\nspeedup = {speedup:.1}\n\n[rig]\neye_m = [1.75, 2.5, 1.75]\ntarget_m = [1.75, 1.35, 0.75]\nhfov_deg = 60.0\n{extra}",
            root.join("deploy/maps/lpr-1.toml").display(),
            root.join("deploy/objects/catalogue.toml").display()
        ),
    )
    .unwrap();
    path
}

/// A child process killed (SIGKILL) on drop.
pub struct Proc {
    pub child: Child,
    pub log: PathBuf,
}
impl Proc {
    pub fn kill9(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
    pub fn term(&mut self) -> std::process::ExitStatus {
        let pid = self.child.id().to_string();
        let _ = Command::new("kill").args(["-TERM", &pid]).status();
        let until = Instant::now() + Duration::from_secs(30);
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                return s;
            }
            assert!(
                Instant::now() < until,
                "process {pid} ignored SIGTERM; log:\n{}",
                self.log_text()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }
}
impl Drop for Proc {
    fn drop(&mut self) {
        self.kill9();
    }
}

/// Starts `homeseek ARGS`, its stderr into `log`.
pub fn spawn(args: &[&str], log: &Path) -> Proc {
    let err = std::fs::File::create(log).unwrap();
    let child = Command::new(BIN)
        .args(args)
        .env("HOMESEEK_LOG", "info,zenoh=warn")
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(err)
        .spawn()
        .unwrap();
    Proc {
        child,
        log: log.to_owned(),
    }
}

/// Runs `homeseek ARGS` to completion.
pub fn run(args: &[&str], stdin: Option<&str>) -> Output {
    let mut c = Command::new(BIN);
    c.args(args).stdout(Stdio::piped()).stderr(Stdio::piped());
    c.stdin(if stdin.is_some() {
        Stdio::piped()
    } else {
        Stdio::null()
    });
    let mut child = c.spawn().unwrap();
    if let Some(input) = stdin {
        use std::io::Write;
        child
            .stdin
            .take()
            .unwrap()
            .write_all(input.as_bytes())
            .unwrap();
    }
    child.wait_with_output().unwrap()
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// A gateway process on its own port and database.
pub struct GatewayProc {
    pub proc: Proc,
    pub port: u16,
    pub db: PathBuf,
    pub home: String,
}

impl GatewayProc {
    pub fn start(dir: &TempDir, home: &str, port: u16, db: &Path) -> Self {
        Self::start_with(dir, home, port, db, &[])
    }
    /// [`GatewayProc::start`] with more `gateway` flags (`--map M`).
    pub fn start_with(dir: &TempDir, home: &str, port: u16, db: &Path, extra: &[&str]) -> Self {
        let ep = endpoint(port);
        static N: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        let n = N.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let log = dir.path(&format!("gateway-{port}-{n}.log"));
        let mut args = vec![
            "--home",
            home,
            "--listen",
            &ep,
            "--no-multicast",
            "gateway",
            "--db",
            db.to_str().unwrap(),
        ];
        args.extend_from_slice(extra);
        let proc = spawn(&args, &log);
        Self {
            proc,
            port,
            db: db.to_owned(),
            home: home.to_owned(),
        }
    }
    pub fn restart(&mut self, dir: &TempDir) {
        self.proc.kill9();
        let port = self.port;
        let db = self.db.clone();
        let home = self.home.clone();
        *self = Self::start(dir, &home, port, &db);
    }
    /// Common flags for a CLI process talking to this gateway.
    pub fn cli_flags(&self) -> Vec<String> {
        vec![
            "--home".into(),
            self.home.clone(),
            "--connect".into(),
            endpoint(self.port),
            "--no-multicast".into(),
        ]
    }
}

/// A test-side peer connected to `ports`.
pub async fn session(ports: &[u16]) -> zenoh::Session {
    let eps: Vec<String> = ports.iter().map(|p| endpoint(*p)).collect();
    SessionOptions::loopback(&[], &eps).open().await.unwrap()
}

/// Waits until a liveliness token of `role` is visible under `home`.
pub async fn wait_for_role(s: &zenoh::Session, home: &str, role: &str, within: Duration) {
    let key = NodesOfRole::new(Id::new(home).unwrap(), Id::new(role).unwrap()).to_string();
    wait_alive(s, &key, within, || {
        format!("no {role} token under {home} within {within:?}")
    })
    .await;
}

/// Waits until a liveliness token matching `key` is visible; `why` says
/// what failed if none comes within `within`.
pub async fn wait_alive(s: &zenoh::Session, key: &str, within: Duration, why: impl Fn() -> String) {
    let until = Instant::now() + within;
    loop {
        let alive = homeseek_zenoh::alive(s, key, Duration::from_millis(300))
            .await
            .unwrap();
        if !alive.is_empty() {
            return;
        }
        assert!(Instant::now() < until, "{}", why());
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
}

pub async fn stats(s: &zenoh::Session, home: &str) -> StoreStats {
    try_stats(s, home).await.unwrap()
}

pub async fn try_stats(
    s: &zenoh::Session,
    home: &str,
) -> Result<StoreStats, homeseek_zenoh::QueryError> {
    homeseek_zenoh::query_one(
        s,
        &StoreStatsKey::new(Id::new(home).unwrap()).to_string(),
        None,
        Duration::from_secs(5),
    )
    .await
}

/// Waits until the store's stats satisfy `ok`.
pub async fn wait_stats(
    s: &zenoh::Session,
    home: &str,
    what: &str,
    ok: impl Fn(&StoreStats) -> bool,
) -> StoreStats {
    let until = Instant::now() + Duration::from_secs(30);
    loop {
        // A store that is (re)starting may not answer yet: keep asking.
        let st = try_stats(s, home).await;
        if let Ok(st) = &st {
            if ok(st) {
                return st.clone();
            }
        }
        assert!(
            Instant::now() < until,
            "store never reached: {what}; last stats {st:?}"
        );
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

pub fn id(s: &str) -> Id {
    Id::new(s).unwrap()
}

pub fn tag(s: &str) -> Tag {
    Tag::new(s).unwrap()
}

/// An edge node's report, as the tests publish it.
pub fn sighting(
    node: &str,
    local_id: u64,
    stamp_ns: u64,
    kind: EventKind,
    tags: &[&str],
    pos: Option<[f64; 3]>,
) -> ObjectEvent {
    ObjectEvent {
        node: id(node),
        local_id,
        kind,
        stamp_ns,
        tags: tags
            .iter()
            .map(|t| TagScore {
                tag: tag(t),
                score: 0.8,
            })
            .collect(),
        roo: Roo {
            x: 5,
            y: 6,
            w: 20,
            h: 30,
        },
        position_m: pos,
        source: Source::Tracking,
        placed_local_id: None,
    }
}

/// Starts `homeseek ARGS`, its stdout into `out` and its stderr into `log`.
pub fn spawn_with_stdout(args: &[&str], log: &Path, out: &Path) -> Proc {
    let err = std::fs::File::create(log).unwrap();
    let so = std::fs::File::create(out).unwrap();
    let child = Command::new(BIN)
        .args(args)
        .env("HOMESEEK_LOG", "info,zenoh=warn")
        .stdin(Stdio::null())
        .stdout(so)
        .stderr(err)
        .spawn()
        .unwrap();
    Proc {
        child,
        log: log.to_owned(),
    }
}

impl Proc {
    /// Sends `signal` (`INT`, `TERM`, `STOP`, `CONT`) to the process.
    pub fn signal(&self, signal: &str) {
        let pid = self.child.id().to_string();
        let ok = Command::new("kill")
            .args([&format!("-{signal}"), &pid])
            .status()
            .unwrap();
        assert!(ok.success(), "kill -{signal} {pid}");
    }
    /// Waits up to `within` for the process to end.
    pub fn wait_exit(&mut self, within: Duration) -> std::process::ExitStatus {
        let until = Instant::now() + within;
        loop {
            if let Some(s) = self.child.try_wait().unwrap() {
                return s;
            }
            assert!(
                Instant::now() < until,
                "process {} still running after {within:?}; log:\n{}",
                self.child.id(),
                self.log_text()
            );
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// Now, UNIX ns.
pub fn now() -> u64 {
    SystemClock.now_ns()
}

/// Publishes a sighting on its node's event key, as a node does.
pub async fn put(s: &zenoh::Session, home: &str, e: &ObjectEvent) {
    homeseek_zenoh::publish(
        s,
        &EdgeEventKey::new(id(home), e.node.clone()).to_string(),
        e,
    )
    .await
    .unwrap();
}

/// The store's answer for `t`.
pub async fn latest(
    s: &zenoh::Session,
    home: &str,
    t: &str,
) -> Result<Location, homeseek_zenoh::QueryError> {
    homeseek_zenoh::query_one(
        s,
        &ObjectKey::new(id(home), tag(t)).to_string(),
        None,
        Duration::from_secs(10),
    )
    .await
}

/// Whether the tests run as root (they may mount a tmpfs).
pub fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false)
}

/// A small tmpfs mounted for one test (a disk to fill or make read-only),
/// unmounted on drop.
pub struct Tmpfs(pub PathBuf);

impl Tmpfs {
    /// Mounts a tmpfs of `size` (`64k`, `160m`) at `at`; `None`, with the
    /// reason printed, where this process may not mount.
    pub fn mount(at: PathBuf, size: &str) -> Option<Self> {
        if !is_root() {
            eprintln!("skipped: mounting a tmpfs needs root");
            return None;
        }
        std::fs::create_dir_all(&at).unwrap();
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(&at)
            .status()
            .unwrap()
            .success();
        assert!(ok, "mount -t tmpfs at {}", at.display());
        Some(Self(at))
    }

    /// Fills the file system with one file until not a byte fits; its path.
    pub fn fill(&self) -> PathBuf {
        use std::io::Write;
        let p = self.0.join("filler");
        let mut f = std::fs::File::create(&p).unwrap();
        let chunk = vec![0u8; 64 * 1024];
        loop {
            match f.write(&chunk) {
                Ok(0) => break,
                Ok(_) => {}
                Err(e) => {
                    assert_eq!(e.raw_os_error(), Some(28), "filling: {e}");
                    break;
                }
            }
        }
        while f.write(&[0u8; 512]).map(|n| n > 0).unwrap_or(false) {}
        let _ = f.sync_all();
        p
    }

    /// Makes it read-only.
    pub fn remount_ro(&self) {
        let ok = Command::new("mount")
            .args(["-o", "remount,ro"])
            .arg(&self.0)
            .status()
            .unwrap()
            .success();
        assert!(ok, "remount {} read-only", self.0.display());
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg("-l").arg(&self.0).status();
    }
}

/// Waits (up to 2 minutes) until at least `n` search agents' tokens are
/// alive under `home`; their keys.
pub async fn wait_for_agents(s: &zenoh::Session, home: &str, n: usize) -> Vec<String> {
    let key = homeseek_keyexprs::keys::AgentsAll::new(id(home)).to_string();
    let until = Instant::now() + Duration::from_secs(120);
    loop {
        let alive = homeseek_zenoh::alive(s, &key, Duration::from_millis(500))
            .await
            .unwrap();
        if alive.len() >= n {
            return alive;
        }
        assert!(
            Instant::now() < until,
            "only {} of {n} agents came up",
            alive.len()
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
}

/// Starts `homeseek sim ARGS` talking to `gw`, its log in `dir/sim.log`.
pub fn spawn_sim(dir: &TempDir, gw: &GatewayProc, args: &[&str]) -> Proc {
    let mut all = gw.cli_flags();
    all.push("sim".into());
    all.extend(args.iter().map(|a| a.to_string()));
    let refs: Vec<&str> = all.iter().map(String::as_str).collect();
    spawn(&refs, &dir.path("sim.log"))
}

/// A gateway, a test session on it, and `homeseek sim ARGS` with at least
/// `agents` agents up.
pub async fn gateway_and_sim(
    name: &str,
    sim_args: &[&str],
    agents: usize,
) -> (TempDir, GatewayProc, zenoh::Session, Proc) {
    let dir = TempDir::new(name);
    let gw = GatewayProc::start(&dir, "home", free_port(), &dir.path("g.db"));
    let s = session(&[gw.port]).await;
    wait_for_role(&s, "home", "gateway", Duration::from_secs(10)).await;
    let sim = spawn_sim(&dir, &gw, sim_args);
    wait_for_agents(&s, "home", agents).await;
    (dir, gw, s, sim)
}

/// A user's verdict on the location's first sighting, unstamped.
pub fn verdict_on(
    loc: &Location,
    verdict: homeseek_keyexprs::Verdict,
) -> homeseek_keyexprs::Feedback {
    homeseek_keyexprs::Feedback {
        event_id: loc.event_id,
        sighting: loc.sightings[0].clone(),
        verdict,
        label: None,
        other_event_id: None,
        other_sighting: None,
        stamp_ns: None,
    }
}

/// The agent's belief dump of its search, once it has written it (the
/// search's answer may come before the agent's end of it).
pub fn belief_dump(beliefs: &Path) -> serde_json::Value {
    let until = std::time::Instant::now() + Duration::from_secs(60);
    loop {
        let file = std::fs::read_dir(beliefs).ok().and_then(|mut d| {
            d.find_map(|e| {
                let p = e.ok()?.path();
                (p.extension()? == "json").then_some(p)
            })
        });
        if let Some(v) = file
            .and_then(|f| std::fs::read_to_string(f).ok())
            .and_then(|t| serde_json::from_str(&t).ok())
        {
            return v;
        }
        assert!(
            std::time::Instant::now() < until,
            "no belief dump in {}",
            beliefs.display()
        );
        std::thread::sleep(Duration::from_millis(100));
    }
}
