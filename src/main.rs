//! `homeseek`: find misplaced things at home.
//!
//! The one command-line binary of the project. It parses arguments and wires
//! nodes together; the work is done by the library crates (`homeseek-store`,
//! `homeseek-gateway`, `homeseek-recorder`, …).

mod commands;
mod common;

use clap::{Parser, Subcommand};
use homeseek_keyexprs::TagEditOp;
use tracing_subscriber::EnvFilter;

use crate::commands::{
    agent, cloud, demo, deploy, doctor, edge, experiments, gateway, keep, map, nodes, query,
    record, router, search, sim, store, things,
};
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
    Gateway(gateway::GatewayArgs),
    /// Ask where an object was last seen (a zenoh get on its key).
    Get(query::GetArgs),
    /// Interactive retrieval: show candidates newest first, mark them valid or invalid.
    Find(query::FindArgs),
    /// List the live homeseek nodes (from their liveliness tokens).
    Nodes,
    /// What this home knows and can search for, by the names people use.
    Things,
    /// Record zenoh traffic to an MCAP file until Ctrl-C or SIGTERM.
    Record(record::RecordArgs),
    /// Publish a recording back on its keys.
    Replay(record::ReplayArgs),
    /// Find an object: the store first, then active search by the best live agent.
    Search(search::SearchArgs),
    /// Run the simulated home with its search agents (PTZ cameras, a robot).
    Sim(sim::SimArgs),
    /// Search agents on real hardware: a PTZ camera, and its installer's calibration.
    #[command(subcommand)]
    Agent(agent::AgentCmd),
    /// The whole system in one process on an embedded zenoh peer, with a scripted home session.
    Demo(demo::DemoArgs),
    /// Sensor edges: the dual-camera node, its calibration and its training.
    #[command(subcommand)]
    Edge(edge::Edge),
    /// Benchmarks and experiments.
    #[command(subcommand)]
    Experiments(experiments::Experiments),
    /// Check the home end to end (gateway, store, cameras, agents' maps,
    /// clocks, disks, certificates) and say what to fix.
    Doctor(doctor::DoctorArgs),
    /// A zenoh router from a configuration (`--config`), e.g. one `homeseek deploy` wrote.
    Router,
    /// The installer's tool: a private CA, homes, devices, family members,
    /// and the routers' configurations generated for them.
    #[command(subcommand)]
    Deploy(deploy::DeployCmd),
    /// Make the store forget a tag (through the running gateway).
    Forget(keep::TagArgs),
    /// Rename a tag the store knows to one it does not (later sightings follow).
    Rename(keep::TagArgs),
    /// Merge a tag into another the store knows, so both answer as one.
    Merge(keep::TagArgs),
    /// Copy the store's file consistently, even while the gateway writes it.
    Backup(keep::CopyArgs),
    /// Put a backup in place of the store's file (with the gateway stopped).
    Restore(keep::CopyArgs),
    /// The store's file: check it for damage, salvage a damaged one.
    #[command(subcommand)]
    Store(store::StoreCmd),
    /// The cloud tier: recogniser workers, a home's labelled history, forgetting a home.
    #[command(subcommand)]
    Cloud(cloud::CloudCmd),
    /// The installer's map: check and draw it, import a ROS occupancy grid.
    #[command(subcommand)]
    Map(map::MapCmd),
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
        Command::Gateway(_)
            | Command::Sim(_)
            | Command::Agent(agent::AgentCmd::Ptz(_))
            | Command::Agent(agent::AgentCmd::Ros2(_))
            | Command::Record(_)
            | Command::Edge(_)
            | Command::Router
            | Command::Cloud(cloud::CloudCmd::Serve(_))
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
        Command::Gateway(_)
        | Command::Router
        | Command::Record(_)
        | Command::Replay(_)
        | Command::Sim(_)
        | Command::Agent(agent::AgentCmd::Ptz(_))
        | Command::Agent(agent::AgentCmd::Ros2(_))
        | Command::Edge(edge::Edge::Dualcam(_))
        | Command::Cloud(cloud::CloudCmd::Serve(_)) => "info",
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
        Command::Gateway(a) => gateway::run(&cli.common, a).await,
        Command::Get(a) => query::get(&cli.common, a).await,
        Command::Find(a) => query::find(&cli.common, a).await,
        Command::Nodes => nodes::run(&cli.common).await,
        Command::Things => things::run(&cli.common).await,
        Command::Record(a) => record::record(&cli.common, a).await,
        Command::Replay(a) => record::replay(&cli.common, a).await,
        Command::Demo(a) => demo::run(&cli.common, a).await,
        Command::Edge(e) => edge::run(&cli.common, e).await,
        Command::Search(a) => search::run(&cli.common, a).await,
        Command::Sim(a) => sim::run(&cli.common, a).await,
        Command::Agent(agent::AgentCmd::Ptz(a)) => agent::run_ptz(&cli.common, a).await,
        Command::Agent(agent::AgentCmd::CalibratePtz(a)) => agent::run_calibrate(a),
        Command::Agent(agent::AgentCmd::Ros2(a)) => agent::run_ros2(&cli.common, a).await,
        Command::Experiments(e) => experiments::run(e).await,
        Command::Store(c) => store::run(c),
        Command::Map(c) => map::run(c),
        Command::Doctor(a) => doctor::run(&cli.common, a).await,
        Command::Forget(a) => keep::edit(&cli.common, TagEditOp::Forget, a).await,
        Command::Rename(a) => keep::edit(&cli.common, TagEditOp::Rename, a).await,
        Command::Merge(a) => keep::edit(&cli.common, TagEditOp::Merge, a).await,
        Command::Router => router::run(&cli.common).await,
        Command::Deploy(c) => deploy::run(c),
        Command::Backup(a) => keep::run_backup(a),
        Command::Restore(a) => keep::run_restore(a),
        Command::Cloud(c) => cloud::run(&cli.common, c).await,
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
