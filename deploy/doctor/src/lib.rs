//! `homeseek doctor`: checks a home end to end and says what to fix.
//!
//! Two halves, as everywhere in homeseek: [`gather`] asks the home over
//! zenoh what it can see (the gateway's liveliness and `store/stats`, every
//! sensor edge's status, every agent's capabilities) and reads the
//! certificates a TLS configuration names; [`judge`] is pure and turns what
//! was seen into findings, each with what to fix, so that every rule is
//! tested without a network.

use std::path::{Path, PathBuf};
use std::time::Duration;

use homeseek_keyexprs::agents::AgentCaps;
use homeseek_keyexprs::edge::EdgeStatus;
use homeseek_keyexprs::keys::{
    edge_role, gateway_role, AgentAliveKey, AgentCapsAll, AgentsAll, EdgeStatusKey, NodeAliveKey,
    NodesOfRole, StoreStatsKey,
};
use homeseek_keyexprs::{Id, StoreStats};
use zenoh::Session;

/// Free space below this fails, bytes.
pub const DISK_FAIL_BYTES: u64 = 100 << 20;
/// Free space below this warns, bytes.
pub const DISK_WARN_BYTES: u64 = 1 << 30;
/// Clock skew above this warns, ns.
pub const SKEW_WARN_NS: u64 = 1_000_000_000;
/// Clock skew above this fails: half the store's default merge window, so
/// that two nodes' sightings of one placement may no longer merge.
pub const SKEW_FAIL_NS: u64 = 2_500_000_000;
/// A certificate that expires sooner than this warns, ns.
pub const CERT_WARN_NS: u64 = 30 * 86_400 * 1_000_000_000;

/// How bad a finding is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Level {
    /// As it should be.
    Ok,
    /// Works, but will not for long, or not as well as it could.
    Warn,
    /// Broken: fix it.
    Fail,
}

impl Level {
    /// As printed.
    pub fn as_str(self) -> &'static str {
        match self {
            Level::Ok => "ok",
            Level::Warn => "WARN",
            Level::Fail => "FAIL",
        }
    }
}

/// One finding: what was checked, how it is, and what to do.
#[derive(Debug, Clone, PartialEq)]
pub struct Finding {
    /// Its level.
    pub level: Level,
    /// What it is about (`gateway`, `camera cam-desk-a`, …).
    pub about: String,
    /// What was found.
    pub said: String,
    /// What to do, when it is not ok.
    pub fix: Option<String>,
}

impl Finding {
    fn ok(about: impl Into<String>, said: impl Into<String>) -> Self {
        Self {
            level: Level::Ok,
            about: about.into(),
            said: said.into(),
            fix: None,
        }
    }
    fn bad(
        level: Level,
        about: impl Into<String>,
        said: impl Into<String>,
        fix: impl Into<String>,
    ) -> Self {
        Self {
            level,
            about: about.into(),
            said: said.into(),
            fix: Some(fix.into()),
        }
    }
}

impl std::fmt::Display for Finding {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{:<5} {}: {}",
            self.level.as_str(),
            self.about,
            self.said
        )?;
        if let Some(fix) = &self.fix {
            write!(f, "\n      fix: {fix}")?;
        }
        Ok(())
    }
}

/// An answer with the local clock around it, for skew.
#[derive(Debug, Clone)]
pub struct Timed<T> {
    /// The answer.
    pub value: T,
    /// Local clock when the question went, UNIX ns.
    pub asked_ns: u64,
    /// Local clock when the answer came, UNIX ns.
    pub answered_ns: u64,
}

/// A certificate file and what it says, or why it could not be read.
#[derive(Debug, Clone, PartialEq)]
pub struct Cert {
    /// The file.
    pub path: PathBuf,
    /// Each certificate's subject and notAfter (UNIX ns), or why not.
    pub certs: Result<Vec<(String, u64)>, String>,
}

/// What [`gather`] saw of the home.
#[derive(Debug, Clone, Default)]
pub struct Seen {
    /// The home.
    pub home: String,
    /// Gateway processes alive (their node names).
    pub gateways: Vec<String>,
    /// The store's stats, or why none came.
    pub stats: Option<Result<Timed<StoreStats>, String>>,
    /// Sensor edges alive (node names; agents excluded).
    pub edges: Vec<String>,
    /// Status replies.
    pub statuses: Vec<Timed<EdgeStatus>>,
    /// Agents alive.
    pub agents: Vec<String>,
    /// Capabilities replies.
    pub caps: Vec<AgentCaps>,
    /// Certificates of the TLS configurations given.
    pub certs: Vec<Cert>,
    /// TLS configurations given that name no certificate.
    pub no_tls: Vec<PathBuf>,
}

fn gib(bytes: u64) -> String {
    format!("{:.1} GiB", bytes as f64 / (1u64 << 30) as f64)
}

fn disk(about: String, free: Option<u64>, what: &str) -> Finding {
    match free {
        Some(b) if b < DISK_FAIL_BYTES => Finding::bad(
            Level::Fail,
            about,
            format!("{} free where {what} is", gib(b)),
            "free space on that disk now: writes will fail",
        ),
        Some(b) if b < DISK_WARN_BYTES => Finding::bad(
            Level::Warn,
            about,
            format!("only {} free where {what} is", gib(b)),
            "free space on that disk, or move it to a larger one",
        ),
        Some(b) => Finding::ok(about, format!("{} free where {what} is", gib(b))),
        None => Finding::bad(
            Level::Warn,
            about,
            format!("it does not say how much space is free where {what} is"),
            "update it to a homeseek that reports free space",
        ),
    }
}

/// The skew of a clock that said `sent_ns` between `asked_ns` and
/// `answered_ns` of ours: how far outside that interval it is, ns.
pub fn skew_ns(sent_ns: u64, asked_ns: u64, answered_ns: u64) -> u64 {
    if sent_ns < asked_ns {
        asked_ns - sent_ns
    } else {
        sent_ns.saturating_sub(answered_ns)
    }
}

fn clock(about: String, sent_ns: Option<u64>, asked_ns: u64, answered_ns: u64) -> Option<Finding> {
    let skew = skew_ns(sent_ns?, asked_ns, answered_ns);
    let said = format!("its clock is {:.1} s off this one", skew as f64 / 1e9);
    let fix = "keep its clock synchronised (NTP: systemd-timesyncd or chrony)";
    Some(if skew > SKEW_FAIL_NS {
        Finding::bad(
            Level::Fail,
            about,
            format!("{said}: sightings of one placement may not merge"),
            fix,
        )
    } else if skew > SKEW_WARN_NS {
        Finding::bad(Level::Warn, about, said, fix)
    } else {
        Finding::ok(about, "its clock agrees with this one")
    })
}

/// Turns what was seen into findings, worst first within each part.
pub fn judge(seen: &Seen, now_ns: u64) -> Vec<Finding> {
    let mut out = Vec::new();
    let home = &seen.home;
    // The gateway: exactly one, answering, writable.
    match seen.gateways.len() {
        0 => out.push(Finding::bad(
            Level::Fail,
            "gateway",
            format!("no gateway of home `{home}` is alive"),
            format!(
                "start `homeseek --home {home} gateway` (or its systemd unit), and check --connect"
            ),
        )),
        1 => out.push(Finding::ok(
            "gateway",
            format!(
                "one gateway of home `{home}` is alive ({})",
                seen.gateways[0]
            ),
        )),
        n => out.push(Finding::bad(
            Level::Fail,
            "gateway",
            format!(
                "{n} gateways of home `{home}` are alive ({}): each keeps its own store",
                seen.gateways.join(", ")
            ),
            "run one gateway per home; stop the others",
        )),
    }
    let mut gateway_map = None;
    match &seen.stats {
        None => {}
        Some(Err(why)) => out.push(Finding::bad(
            Level::Fail,
            "store",
            format!("store/stats did not answer: {why}"),
            "look at the gateway's log; a store it refuses is named there",
        )),
        Some(Ok(t)) => {
            let st = &t.value;
            match &st.write_error {
                Some(e) => out.push(Finding::bad(
                    Level::Fail,
                    "store",
                    format!("it cannot write its database: {e}"),
                    "fix what the reason says; the gateway keeps answering and writes again once it can",
                )),
                None => out.push(Finding::ok(
                    "store",
                    format!("answers and writes ({} sightings, {} tags)", st.events, st.tags),
                )),
            }
            let shed: u64 = st.shed.values().sum();
            if shed > 0 {
                out.push(Finding::bad(
                    Level::Warn,
                    "store",
                    format!("it has shed {shed} input(s) since it started (its queue was full)"),
                    "the disk is too slow or was unwritable; nodes re-send unacknowledged events",
                ));
            }
            out.push(disk(
                "store disk".into(),
                st.disk_free_bytes,
                "its database",
            ));
            out.extend(clock(
                "gateway clock".into(),
                st.sent_ns,
                t.asked_ns,
                t.answered_ns,
            ));
            gateway_map = Some(st.map.clone());
        }
    }
    // Each sensor edge: a status, a camera delivering, room for its ring.
    for node in &seen.edges {
        let about = format!("camera {node}");
        let Some(t) = seen.statuses.iter().find(|t| t.value.node.as_str() == node) else {
            out.push(Finding::bad(
                Level::Warn,
                about,
                "alive, but it did not answer for its status",
                "look at the node's log; it may be busy or of an older homeseek",
            ));
            continue;
        };
        let st = &t.value;
        if st.available {
            out.push(Finding::ok(
                about.clone(),
                format!("delivering ({} frames, source {})", st.frames, st.source),
            ));
        } else {
            out.push(Finding::bad(
                Level::Fail,
                about.clone(),
                format!(
                    "not delivering: {}",
                    st.reason.as_deref().unwrap_or("no reason given")
                ),
                format!(
                    "check its camera and source `{}` (cable, power, path)",
                    st.source
                ),
            ));
        }
        out.push(disk(
            format!("{about} disk"),
            st.disk_free_bytes,
            "its ring of crops",
        ));
        out.extend(clock(
            format!("{about} clock"),
            st.sent_ns,
            t.asked_ns,
            t.answered_ns,
        ));
    }
    if seen.edges.is_empty() {
        out.push(Finding::bad(
            Level::Warn,
            "cameras",
            "no camera node is alive: nothing tells the store where things are put down",
            "start the home's dual-camera nodes (`homeseek edge dualcam`)",
        ));
    }
    // Agents: their maps the gateway's.
    for agent in &seen.agents {
        let about = format!("agent {agent}");
        let Some(c) = seen.caps.iter().find(|c| c.agent.as_str() == agent) else {
            out.push(Finding::bad(
                Level::Warn,
                about,
                "alive, but it did not answer for its capabilities",
                "look at the agent's log",
            ));
            continue;
        };
        match &gateway_map {
            Some(Some(m)) if *m == c.map => out.push(Finding::ok(
                about,
                format!("searches map {m}, as the gateway says places with"),
            )),
            Some(Some(m)) => out.push(Finding::bad(
                Level::Fail,
                about,
                format!(
                    "searches map {}, but the gateway says places with map {m}",
                    c.map
                ),
                "give the agent and `homeseek gateway --map` the same map of this home",
            )),
            Some(None) => out.push(Finding::bad(
                Level::Warn,
                about,
                format!(
                    "searches map {}; the gateway has no map, so answers say metres, not places",
                    c.map
                ),
                format!("start the gateway with --map {}", c.map),
            )),
            None => {}
        }
    }
    if seen.agents.is_empty() {
        out.push(Finding::bad(
            Level::Warn,
            "agents",
            "no search agent is alive: `homeseek search` can only ask the store",
            "start the home's agents (PTZ cameras, the robot) if it has any",
        ));
    }
    // Certificates.
    for c in &seen.certs {
        let about = format!("certificate {}", c.path.display());
        match &c.certs {
            Err(why) => out.push(Finding::bad(Level::Fail, about, format!("cannot be read: {why}"), "put the PEM file there (deploy/README.md says how to make one), or correct the path in the configuration")),
            Ok(certs) => {
                for (subject, not_after_ns) in certs {
                    let days = (*not_after_ns as i128 - now_ns as i128) as f64 / 86_400e9;
                    let said = format!("{subject}: expires in {days:.0} days");
                    out.push(if *not_after_ns <= now_ns {
                        Finding::bad(Level::Fail, about.clone(), format!("{subject}: expired {:.0} days ago", -days), "issue a new certificate (deploy/tls) and restart the router")
                    } else if not_after_ns - now_ns < CERT_WARN_NS {
                        Finding::bad(Level::Warn, about.clone(), said, "renew it before it expires")
                    } else {
                        Finding::ok(about.clone(), said)
                    });
                }
            }
        }
    }
    for p in &seen.no_tls {
        out.push(Finding::ok(
            format!("config {}", p.display()),
            "names no TLS certificate",
        ));
    }
    out
}

fn now_ns() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos() as u64)
}

/// The certificate files a zenoh configuration (JSON5) names under
/// `transport/link/tls`; `Err` when it cannot be read as one.
pub fn tls_files(config: &Path) -> Result<Vec<PathBuf>, String> {
    let cfg = zenoh::Config::from_file(config).map_err(|e| e.to_string())?;
    let mut out = Vec::new();
    for key in [
        "root_ca_certificate",
        "listen_certificate",
        "connect_certificate",
    ] {
        let json = cfg
            .get_json(&format!("transport/link/tls/{key}"))
            .map_err(|e| e.to_string())?;
        if let Ok(serde_json::Value::String(p)) = serde_json::from_str(&json) {
            let p = PathBuf::from(p);
            let p = match (p.is_relative(), config.parent()) {
                (true, Some(dir)) if !p.exists() => dir.join(p),
                _ => p,
            };
            if !out.contains(&p) {
                out.push(p);
            }
        }
    }
    Ok(out)
}

/// Each certificate of a PEM file: its subject and notAfter, UNIX ns.
pub fn read_certs(path: &Path) -> Result<Vec<(String, u64)>, String> {
    let bytes = std::fs::read(path).map_err(|e| e.to_string())?;
    let mut out = Vec::new();
    for pem in x509_parser::pem::Pem::iter_from_buffer(&bytes) {
        let pem = pem.map_err(|e| format!("not PEM: {e}"))?;
        if pem.label != "CERTIFICATE" {
            continue;
        }
        let cert = pem
            .parse_x509()
            .map_err(|e| format!("not an X.509 certificate: {e}"))?;
        let secs = cert.validity().not_after.timestamp().max(0) as u64;
        out.push((
            cert.subject().to_string(),
            secs.saturating_mul(1_000_000_000),
        ));
    }
    if out.is_empty() {
        return Err("holds no certificate".into());
    }
    Ok(out)
}

async fn timed<T>(f: impl std::future::Future<Output = T>) -> (T, u64, u64) {
    let asked = now_ns();
    let v = f.await;
    (v, asked, now_ns())
}

fn names(keys: Vec<String>, parse: impl Fn(&str) -> Option<String>) -> Vec<String> {
    let mut v: Vec<String> = keys.iter().filter_map(|k| parse(k)).collect();
    v.sort();
    v.dedup();
    v
}

/// Asks the home what it can see, waiting `timeout` for each answer, and
/// reads the certificates of `tls_configs`.
pub async fn gather(
    session: &Session,
    home: &Id,
    timeout: Duration,
    tls_configs: &[PathBuf],
) -> Result<Seen, homeseek_zenoh::Error> {
    let mut seen = Seen {
        home: home.to_string(),
        ..Seen::default()
    };
    let node_of = |k: &str| NodeAliveKey::parse(k).ok().map(|n| n.node.to_string());
    let gw_key = NodesOfRole::new(home.clone(), gateway_role()).to_string();
    seen.gateways = names(
        homeseek_zenoh::alive_settled(session, &gw_key, timeout).await?,
        node_of,
    );
    let agent_key = AgentsAll::new(home.clone()).to_string();
    seen.agents = names(
        homeseek_zenoh::alive(session, &agent_key, timeout).await?,
        |k| AgentAliveKey::parse(k).ok().map(|a| a.agent.to_string()),
    );
    let edge_key = NodesOfRole::new(home.clone(), edge_role()).to_string();
    seen.edges = names(
        homeseek_zenoh::alive(session, &edge_key, timeout).await?,
        node_of,
    )
    .into_iter()
    .filter(|n| !seen.agents.contains(n))
    .collect();
    if !seen.gateways.is_empty() {
        let key = StoreStatsKey::new(home.clone()).to_string();
        let (r, asked_ns, answered_ns) = timed(homeseek_zenoh::query_one::<StoreStats>(
            session, &key, None, timeout,
        ))
        .await;
        seen.stats = Some(
            r.map(|value| Timed {
                value,
                asked_ns,
                answered_ns,
            })
            .map_err(|e| e.to_string()),
        );
    }
    // Each edge on its own, so that the interval around its answer is its own.
    for node in &seen.edges {
        let Ok(node) = Id::new(node) else { continue };
        let key = EdgeStatusKey::new(home.clone(), node).to_string();
        let (r, asked_ns, answered_ns) = timed(homeseek_zenoh::query_one::<EdgeStatus>(
            session, &key, None, timeout,
        ))
        .await;
        if let Ok(value) = r {
            seen.statuses.push(Timed {
                value,
                asked_ns,
                answered_ns,
            });
        }
    }
    let key = AgentCapsAll::new(home.clone()).to_string();
    for (_, c) in homeseek_zenoh::query::<AgentCaps>(session, &key, None, timeout)
        .await?
        .into_iter()
        .flatten()
    {
        seen.caps.push(c);
    }
    for config in tls_configs {
        match tls_files(config) {
            Ok(files) if files.is_empty() => seen.no_tls.push(config.clone()),
            Ok(files) => {
                for path in files {
                    let certs = read_certs(&path);
                    seen.certs.push(Cert { path, certs });
                }
            }
            Err(why) => seen.certs.push(Cert {
                path: config.clone(),
                certs: Err(format!("not a zenoh configuration: {why}")),
            }),
        }
    }
    Ok(seen)
}
