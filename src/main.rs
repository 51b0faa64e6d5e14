//! `homeseek`: find misplaced things at home.
//!
//! The one command-line binary of the project. It parses arguments and wires
//! nodes together; the work is done by the library crates (`homeseek-store`,
//! `homeseek-gateway`, `homeseek-recorder`, …).

mod bench;
mod common;
mod demo;
mod edge;
mod exp_detection;
mod exp_energy;
mod exp_recognition;
mod exp_retrieval;
mod plot;
mod query;
mod record;
mod search;
mod sim;
mod single_agent;
mod store;

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use homeseek_gateway::{Gateway, GatewayConfig, DEFAULT_BATCH_MAX};
use homeseek_keyexprs::{Id, SystemClock};
use homeseek_store::MergeConfig;
use tracing_subscriber::EnvFilter;

use crate::common::Common;

/// Find misplaced things at home, with whatever sensing the home has.
#[derive(Debug, Parser)]
#[command(
    name = "homeseek",
    version,
    about,
    long_about = None,
    after_help = "Exit codes (every command): 0 success (found), 3 not found, 2 nothing reachable \
(no gateway, no agent), 1 any other error; 130 when Ctrl-C stopped it.\n\
Logs go to standard error: -v shows more (zenoh's own words with -vv), HOMESEEK_LOG or RUST_LOG \
take an EnvFilter; colour only on a terminal, never with NO_COLOR."
)]
struct Cli {
    #[command(flatten)]
    common: Common,
    /// Say more on standard error (-v: progress and info, -vv: debug and zenoh's own words).
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    verbose: u8,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run the object-location store on a zenoh session that others connect to.
    Gateway(GatewayArgs),
    /// Ask where an object was last seen (a zenoh get on its key).
    Get(query::GetArgs),
    /// Interactive retrieval: show candidates newest first, mark them valid or invalid.
    Find(query::FindArgs),
    /// List the live homeseek nodes (from their liveliness tokens).
    Nodes,
    /// Record zenoh traffic to an MCAP file until Ctrl-C or SIGTERM.
    Record(record::RecordArgs),
    /// Publish a recording back on its keys.
    Replay(record::ReplayArgs),
    /// Find an object: the store first, then active search by the best live agent.
    Search(search::SearchArgs),
    /// Run the simulated home with its search agents (PTZ cameras, a robot).
    Sim(sim::SimArgs),
    /// The whole system in one process on an embedded zenoh peer, with a scripted home session.
    Demo(demo::DemoArgs),
    /// Sensor edges: the dual-camera node, its calibration and its training.
    #[command(subcommand)]
    Edge(edge::Edge),
    /// Benchmarks and experiments.
    #[command(subcommand)]
    Experiments(bench::Experiments),
    /// The store's file: check it for damage, salvage a damaged one.
    #[command(subcommand)]
    Store(store::StoreCmd),
}

/// One line about a sensor edge for `homeseek nodes`.
fn edge_status_line(st: &homeseek_keyexprs::edge::EdgeStatus) -> String {
    let state = if st.available {
        "camera ok".to_string()
    } else {
        format!(
            "CAMERA UNAVAILABLE ({})",
            st.reason.as_deref().unwrap_or("no reason given")
        )
    };
    let battery = st
        .remaining
        .map(|r| format!(", battery {:.0} %", r * 100.0))
        .unwrap_or_default();
    format!(
        "{:<10} {} ({state}; {} frames, {} skipped, {} placed, {} taken, {} waiting, {} wakes; {} clusters, TH_tag {:.2}; {:.1} J, {:.2} mW average{battery})",
        "edge-cam",
        st.node,
        st.frames,
        st.skipped,
        st.placed,
        st.taken,
        st.pending,
        st.wakes,
        st.clusters,
        st.th_tag,
        st.energy_mj / 1000.0,
        st.average_mw,
    )
}

#[derive(Debug, clap::Args)]
struct GatewayArgs {
    /// The SQLite database file (created if absent).
    #[arg(long, value_name = "PATH")]
    db: Option<PathBuf>,
    /// This gateway's node name.
    #[arg(long, default_value = "gateway")]
    name: String,
    /// Sightings from different nodes merge within this many seconds.
    #[arg(long, default_value_t = 5.0)]
    merge_window_s: f64,
    /// ... and within this many metres, where both positions are known.
    #[arg(long, default_value_t = 0.3)]
    merge_radius_m: f64,
}

fn default_db(home: &str) -> PathBuf {
    let base = std::env::var_os("XDG_DATA_HOME")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".local/share")))
        .unwrap_or_else(|| PathBuf::from("."));
    base.join("homeseek").join(format!("{home}.db"))
}

async fn gateway(common: &Common, args: &GatewayArgs) -> Result<()> {
    let home = common.home()?;
    let node = Id::new(&args.name).with_context(|| format!("--name `{}`", args.name))?;
    if !(args.merge_window_s.is_finite() && (0.0..=3600.0).contains(&args.merge_window_s)) {
        anyhow::bail!(
            "--merge-window-s {}: give 0 to 3600 seconds",
            args.merge_window_s
        );
    }
    if !(args.merge_radius_m.is_finite() && (0.0..=100.0).contains(&args.merge_radius_m)) {
        anyhow::bail!(
            "--merge-radius-m {}: give 0 to 100 metres",
            args.merge_radius_m
        );
    }
    let db = args.db.clone().unwrap_or_else(|| default_db(home.as_str()));
    if db.is_dir() {
        anyhow::bail!(
            "--db {} is a directory; give the database file's path, e.g. {}",
            db.display(),
            db.join(format!("{home}.db")).display()
        );
    }
    if let Some(dir) = db.parent().filter(|d| !d.as_os_str().is_empty()) {
        if let Err(e) = std::fs::create_dir_all(dir) {
            anyhow::bail!(
                "cannot open store {}: its directory {} cannot be created ({e}); create it, or give --db a path in a writable directory",
                db.display(),
                dir.display()
            );
        }
    }
    let session = common.open_serving(true).await?;
    let gw = Gateway::start(
        session.clone(),
        GatewayConfig {
            home: home.clone(),
            node,
            db: db.clone(),
            merge: MergeConfig {
                window_ns: (args.merge_window_s * 1e9) as u64,
                radius_m: args.merge_radius_m,
            },
            batch_max: DEFAULT_BATCH_MAX,
        },
        Arc::new(SystemClock),
    )
    .await?;
    let mut tiers = homeseek_manager::TierConfig::new(home.clone());
    tiers.query_timeout = common.timeout()?;
    // A search asked of the gateway is owned by the gateway: its agents stop
    // when it goes (and when the get's wait_s runs out).
    tiers.owner = Some(
        homeseek_keyexprs::keys::NodeAliveKey::new(
            home.clone(),
            homeseek_keyexprs::keys::gateway_role(),
            Id::new(&args.name)?,
        )
        .to_string(),
    );
    tiers.owner_name = format!("gateway {}", args.name);
    let _search = homeseek_manager::serve(&session, tiers).await?;
    tracing::info!(home = %home, db = %db.display(), zid = %session.zid(), "gateway running (store, and the tier manager on search/*); Ctrl-C to stop");
    record::wait_for_signal().await;
    tracing::info!("stopping: writing what is queued");
    // Bounded in every state (a full disk, a consumer that reads nothing):
    // the gateway gives up on what it cannot write within a few seconds.
    tokio::task::spawn_blocking(move || gw.stop()).await.ok();
    drop(_search);
    if tokio::time::timeout(std::time::Duration::from_secs(2), session.close())
        .await
        .is_err()
    {
        tracing::warn!("closing the zenoh session took over 2 s; exiting anyway");
    }
    Ok(())
}

async fn nodes(common: &Common) -> Result<()> {
    let home = common.home()?;
    let session = common.open().await?;
    let keys = homeseek_zenoh::alive_settled(
        &session,
        &homeseek_keyexprs::keys::NodesAll::new(home.clone()).to_string(),
        common.timeout()?,
    )
    .await?;
    // The session has settled on the nodes: the agents are known by now
    // (an agent also holds a node token).
    let agents = homeseek_zenoh::alive(
        &session,
        &homeseek_keyexprs::keys::AgentsAll::new(home.clone()).to_string(),
        common.timeout()?,
    )
    .await?;
    if keys.is_empty() && agents.is_empty() {
        println!("no live homeseek nodes");
    }
    for k in keys {
        match homeseek_keyexprs::keys::NodeAliveKey::parse(&k) {
            Ok(n) => println!("{:<10} {}", n.role.as_str(), n.node),
            Err(_) => println!("{k}"),
        }
    }
    // Sensor edges, with what their status says.
    let statuses = homeseek_zenoh::query::<homeseek_keyexprs::edge::EdgeStatus>(
        &session,
        &homeseek_keyexprs::keys::EdgeStatusAll::new(home.clone()).to_string(),
        None,
        common.timeout()?,
    )
    .await?;
    for r in statuses {
        match r {
            Ok((_, st)) => println!("{}", edge_status_line(&st)),
            Err(e) => println!("{:<10} (bad status: {e})", "edge"),
        }
    }
    // Search agents, with what their capabilities say.
    for k in agents {
        let Ok(a) = homeseek_keyexprs::keys::AgentAliveKey::parse(&k) else {
            println!("{k}");
            continue;
        };
        let caps_key =
            homeseek_keyexprs::keys::AgentCapsKey::new(home.clone(), a.agent.clone()).to_string();
        match homeseek_zenoh::query_one::<homeseek_keyexprs::agents::AgentCaps>(
            &session,
            &caps_key,
            None,
            common.timeout()?,
        )
        .await
        {
            Ok(c) => println!(
                "{:<10} {} ({}, {}, map {}, {})",
                "agent",
                a.agent,
                c.kind.as_str(),
                c.sensors.join("+"),
                c.map,
                if c.busy { "searching" } else { "idle" }
            ),
            Err(e) => println!("{:<10} {} (no capabilities: {e})", "agent", a.agent),
        }
    }
    session.close().await.ok();
    Ok(())
}

fn init_tracing(default: &str) {
    use std::io::IsTerminal;
    let filter = EnvFilter::try_from_env("HOMESEEK_LOG")
        .or_else(|_| EnvFilter::try_from_env("RUST_LOG"))
        .unwrap_or_else(|_| EnvFilter::new(default));
    let colour = std::io::stderr().is_terminal() && std::env::var_os("NO_COLOR").is_none();
    let _ = tracing_subscriber::fmt()
        .with_env_filter(filter)
        .with_ansi(colour)
        .with_writer(std::io::stderr)
        .try_init();
}

/// The error's sentence and its causes, each said once (libraries often
/// repeat their source's text in their own).
fn error_text(e: &anyhow::Error) -> String {
    let mut out = String::new();
    for cause in e.chain() {
        let text = cause.to_string();
        if text.is_empty() || out.contains(&text) {
            continue;
        }
        if !out.is_empty() {
            out.push_str(": ");
        }
        out.push_str(&text);
    }
    out
}

/// A command whose output goes to a pipe ends quietly when the reader
/// closes it (`homeseek nodes | head -2`), as Unix tools do, instead of
/// panicking in `println!`.
fn end_quietly_on_closed_pipe() {
    // SAFETY: restoring the default disposition of SIGPIPE before any
    // thread is started; nothing else in the process handles it.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    // Services keep their sockets' SIGPIPE ignored; commands that print for
    // a person or a pipe end quietly when the pipe closes.
    if !matches!(
        cli.command,
        Command::Gateway(_) | Command::Sim(_) | Command::Record(_) | Command::Edge(_)
    ) {
        end_quietly_on_closed_pipe();
    }
    let runtime = match tokio::runtime::Runtime::new() {
        Ok(r) => r,
        Err(e) => {
            eprintln!("homeseek: cannot start: {e}");
            return std::process::ExitCode::FAILURE;
        }
    };
    runtime.block_on(run(cli))
}

async fn run(cli: Cli) -> std::process::ExitCode {
    let level = match cli.command {
        Command::Gateway(_) | Command::Record(_) | Command::Replay(_) | Command::Sim(_) => "info",
        _ => "warn",
    };
    let filter = match cli.verbose {
        0 if level == "info" => "info,zenoh=error".to_string(),
        0 => "warn,zenoh=error".to_string(),
        1 => "info,zenoh=warn".to_string(),
        _ => "debug,zenoh=info".to_string(),
    };
    init_tracing(&filter);
    let result = match &cli.command {
        Command::Gateway(a) => gateway(&cli.common, a).await,
        Command::Get(a) => query::get(&cli.common, a).await,
        Command::Find(a) => query::find(&cli.common, a).await,
        Command::Nodes => nodes(&cli.common).await,
        Command::Record(a) => record::record(&cli.common, a).await,
        Command::Replay(a) => record::replay(&cli.common, a).await,
        Command::Demo(a) => demo::run(&cli.common, a).await,
        Command::Edge(e) => edge::run(&cli.common, e).await,
        Command::Search(a) => search::run(&cli.common, a).await,
        Command::Sim(a) => sim::run(&cli.common, a).await,
        Command::Experiments(e) => bench::run(&cli.common, e).await,
        Command::Store(c) => store::run(c),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => match e.downcast_ref::<common::Exit>() {
            Some(exit) => {
                if !exit.message.is_empty() {
                    eprintln!("homeseek: {}", exit.message);
                }
                std::process::ExitCode::from(exit.code)
            }
            None => {
                eprintln!("homeseek: {}", error_text(&e));
                std::process::ExitCode::FAILURE
            }
        },
    }
}
