//! Flags shared by every subcommand, and small formatting helpers.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use homeseek_keyexprs::{Clock, Id, SystemClock};
use homeseek_zenoh::endpoint::check_endpoint;
use homeseek_zenoh::{Mode, SessionOptions};

/// zenoh mode, as a flag.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum ModeArg {
    /// Peer (default): talks to other peers and routers directly.
    Peer,
    /// Client of a router.
    Client,
    /// Router.
    Router,
}

/// Flags every subcommand takes.
#[derive(Debug, Clone, Args)]
pub struct Common {
    /// The home's name: the key chunk after `homeseek/`.
    #[arg(long, global = true, env = "HOMESEEK_HOME", default_value = "home")]
    pub home: String,
    /// zenoh mode.
    #[arg(long, global = true, value_enum)]
    pub mode: Option<ModeArg>,
    /// Endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable).
    #[arg(long, global = true)]
    pub listen: Vec<String>,
    /// Endpoint to connect to, e.g. tcp/192.168.1.2:7447 (repeatable).
    #[arg(long, global = true)]
    pub connect: Vec<String>,
    /// A zenoh JSON5 configuration file, applied before the flags above.
    #[arg(long, global = true, value_name = "FILE.json5")]
    pub config: Option<PathBuf>,
    /// Turn multicast scouting off (only --connect endpoints are used).
    #[arg(long, global = true)]
    pub no_multicast: bool,
    /// How long to wait for answers, in seconds.
    #[arg(long, global = true, default_value_t = 5.0)]
    pub timeout: f64,
}

/// Where a process that must listen (a gateway, a router) listens when
/// `--listen` says nothing: this machine only.
pub const DEFAULT_LISTEN: &str = "tcp/127.0.0.1:7447";

/// Exit codes, the same for every command (README, `--help`).
pub const EXIT_UNREACHABLE: u8 = 2;
/// Looked for, not found (or a search stopped before it found anything).
pub const EXIT_NOT_FOUND: u8 = 3;
/// Stopped by Ctrl-C (128 + SIGINT).
pub const EXIT_INTERRUPTED: u8 = 130;

/// How a command ended when it did not succeed: its exit code and the one
/// sentence to print (none when the command already said everything).
#[derive(Debug)]
pub struct Exit {
    pub code: u8,
    pub message: String,
}

impl Exit {
    pub fn not_found(message: impl Into<String>) -> Self {
        Self {
            code: EXIT_NOT_FOUND,
            message: message.into(),
        }
    }
    pub fn unreachable(message: impl Into<String>) -> Self {
        Self {
            code: EXIT_UNREACHABLE,
            message: message.into(),
        }
    }
    pub fn interrupted(message: impl Into<String>) -> Self {
        Self {
            code: EXIT_INTERRUPTED,
            message: message.into(),
        }
    }
}

impl std::fmt::Display for Exit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for Exit {}

impl Common {
    pub fn home(&self) -> Result<Id> {
        Id::new(&self.home).with_context(|| format!("--home `{}`", self.home))
    }

    /// Session options for a process that only talks (connects out): it
    /// listens only where `--listen` says.
    pub fn session_options(&self) -> Result<SessionOptions> {
        self.options(false)
    }

    /// Session options; a process others connect to (`serves`: the gateway)
    /// listens where `--listen` says, or on [`DEFAULT_LISTEN`] (this machine
    /// only) when nothing says.
    fn options(&self, serves: bool) -> Result<SessionOptions> {
        if let Some(p) = &self.config {
            if !p.is_file() {
                bail!("--config {}: no such file", p.display());
            }
        }
        for e in &self.listen {
            check_endpoint("--listen", e)?;
        }
        for e in &self.connect {
            check_endpoint("--connect", e)?;
        }
        let mode = self.mode.map(|m| match m {
            ModeArg::Peer => Mode::Peer,
            ModeArg::Client => Mode::Client,
            ModeArg::Router => Mode::Router,
        });
        let mut listen = self.listen.clone();
        if listen.is_empty() && self.config.is_none() && (serves || mode == Some(Mode::Router)) {
            check_endpoint("--listen", DEFAULT_LISTEN).with_context(|| {
                format!("listening on {DEFAULT_LISTEN}, the default (give --listen to choose)")
            })?;
            listen.push(DEFAULT_LISTEN.into());
        }
        Ok(SessionOptions {
            config_file: self.config.clone(),
            mode,
            listen,
            connect: self.connect.clone(),
            no_multicast: self.no_multicast,
        })
    }

    /// Where this process looks for the home: the `--connect` endpoints,
    /// or multicast scouting.
    pub fn where_(&self) -> String {
        if let (true, Some(c)) = (self.connect.is_empty(), &self.config) {
            return format!("where {} says to connect", c.display());
        }
        if self.connect.is_empty() {
            if self.no_multicast {
                "(no --connect endpoint given, and multicast scouting is off)".into()
            } else {
                "on this network (multicast scouting; give --connect to name the gateway)".into()
            }
        } else {
            format!("at {}", self.connect.join(", "))
        }
    }

    /// The error of a command that reached nobody.
    pub fn no_gateway(&self) -> Exit {
        Exit::unreachable(format!(
            "no gateway answered {}: is `homeseek gateway` running and reachable there?",
            self.where_()
        ))
    }

    /// Opens a session that talks to the home; a session that reaches no
    /// other zenoh node is refused with [`Exit`] code 2.
    pub async fn open(&self) -> Result<zenoh::Session> {
        let session = self.open_session(self.session_options()?).await?;
        if !homeseek_zenoh::connected(&session).await {
            // Multicast scouting may take a moment to find the gateway.
            if self.connect.is_empty() && !self.no_multicast {
                tokio::time::sleep(Duration::from_millis(1_500)).await;
            }
            if !homeseek_zenoh::connected(&session).await {
                session.close().await.ok();
                return Err(self.no_gateway().into());
            }
        }
        Ok(session)
    }

    /// Opens a session whether or not anything is there yet (servers, agents,
    /// recorders), saying where it listens.
    pub async fn open_serving(&self, serves: bool) -> Result<zenoh::Session> {
        let opts = self.options(serves)?;
        let session = self.open_session(opts.clone()).await?;
        if opts.listen.is_empty() {
            match &self.config {
                Some(p) => tracing::info!("listening where {} says", p.display()),
                None if opts.mode == Some(Mode::Client) => tracing::info!("not listening (a client)"),
                None => tracing::info!(
                    "listening on this machine only (tcp/127.0.0.1, any free port, for local peers); give --listen to be reachable from elsewhere"
                ),
            }
        } else {
            tracing::info!("listening on {}", opts.listen.join(", "));
        }
        Ok(session)
    }

    async fn open_session(&self, opts: SessionOptions) -> Result<zenoh::Session> {
        match opts.open().await {
            Ok(s) => Ok(s),
            Err(e) => {
                tracing::debug!("zenoh: {e}");
                let text = e.to_string();
                if text.contains("Address already in use") {
                    bail!(
                        "--listen {}: the port is already in use (another gateway or router?); stop it or give another port",
                        opts.listen.join(", ")
                    );
                }
                if (!opts.connect.is_empty() || opts.config_file.is_some())
                    && text.contains("Unable to connect")
                {
                    return Err(self.no_gateway().into());
                }
                bail!(
                    "could not open the zenoh session (run with -v for zenoh's own words): {}",
                    text.lines().next().unwrap_or(&text)
                )
            }
        }
    }

    pub fn timeout(&self) -> Result<Duration> {
        if !(self.timeout.is_finite() && self.timeout > 0.0 && self.timeout <= 3600.0) {
            bail!(
                "--timeout {}: give seconds between 0 and 3600",
                self.timeout
            );
        }
        Ok(Duration::from_secs_f64(self.timeout))
    }
}

/// Resolves on Ctrl-C or SIGTERM, saying which came (`"Ctrl-C"`,
/// `"SIGTERM"`). The handlers are installed when this is called, not when
/// the future is first polled, so a signal that arrives in between is not
/// lost (and does not kill the process unfinished).
pub fn wait_for_signal() -> impl std::future::Future<Output = &'static str> {
    #[cfg(unix)]
    let handlers = {
        use tokio::signal::unix::{signal, SignalKind};
        signal(SignalKind::terminate())
            .ok()
            .zip(signal(SignalKind::interrupt()).ok())
    };
    async move {
        #[cfg(unix)]
        if let Some((mut term, mut int)) = handlers {
            return tokio::select! {
                _ = term.recv() => "SIGTERM",
                _ = int.recv() => "Ctrl-C",
            };
        }
        let _ = tokio::signal::ctrl_c().await;
        "Ctrl-C"
    }
}

/// Makes each folder a flag names (`("--state-dir", &dir)`), saying which
/// flag's folder could not be made.
pub fn make_dirs(dirs: &[(&str, &Option<std::path::PathBuf>)]) -> Result<()> {
    for (flag, dir) in dirs {
        if let Some(dir) = dir {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("{flag} {}: cannot make the folder", dir.display()))?;
        }
    }
    Ok(())
}

pub fn now_ns() -> u64 {
    SystemClock.now_ns()
}

/// Says positions in words from the home map at `map` (a file or a shipped
/// map's name), for the store's answers.
pub fn placer(flag: &str, map: &std::path::Path) -> Result<(String, homeseek_store::Placer)> {
    let map = homeseek_search::map::HomeMap::load(map).with_context(|| flag.to_owned())?;
    let name = map.name.clone();
    let placer = std::sync::Arc::new(move |p| map.describe(p));
    Ok((name, homeseek_store::Placer(placer)))
}
