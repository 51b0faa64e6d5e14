//! `homeseek sim`: the simulated home with its search agents as zenoh
//! nodes: objects placed by the map's prior with a seed, a robot and a PTZ
//! camera on every mount (or the agents named), simulated time running
//! `--speedup` times faster than real time.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::Args;
use homeseek_agent::{AgentConfig, AgentNode};
use homeseek_keyexprs::{Id, SystemClock};
use homeseek_search::agent::AgentSpec;
use homeseek_search::grid::HistoryKernelParams;
use homeseek_search::map::HomeMap;
use homeseek_sim::devices::ptz::SimVisca;
use homeseek_sim::fleet::{self, Fleet, FleetSpec, PlannedAgent};
use homeseek_vision::backend::Backend;
use zenoh::Session;

use crate::common::Common;

/// `homeseek sim`
#[derive(Debug, Clone, Args)]
pub struct SimArgs {
    /// The home map: a file, or a shipped map's name (lpr-1, flat-2room).
    #[arg(long, default_value = "lpr-1")]
    pub map: PathBuf,
    /// What objects look like: a catalogue file, or the shipped one.
    #[arg(long, default_value = "catalogue")]
    pub catalogue: PathBuf,
    /// An agent file, with where it starts: `FILE@X,Y` for a robot,
    /// `FILE@MOUNT` (a mount's index) for a PTZ camera (repeatable), and
    /// `=ID` to name it (`robot-ubot5@2,3=robot-a`: agents run in separate
    /// processes need names of their own). By default the shipped robot in
    /// a free spot and a PTZ camera on every mount.
    #[arg(long = "agent", value_name = "FILE[@POSE][=ID]")]
    pub agents: Vec<String>,
    /// Objects to place by the map's prior, comma-separated classes.
    #[arg(long, default_value = "book", value_delimiter = ',')]
    pub place: Vec<String>,
    /// Seed of the placement and the sensors' noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Simulated seconds per real second (0: as fast as it computes).
    #[arg(long, default_value_t = 20.0)]
    pub speedup: f64,
    /// Probability grid cell size, metres.
    #[arg(long, default_value_t = 0.05)]
    pub res_m: f64,
    /// Agents end a search as exhausted when the residual falls to this.
    #[arg(long, default_value_t = 0.01)]
    pub stop_below: f64,
    /// Drive each PTZ agent's head over VISCA-over-IP, each head a simulated
    /// EVI-D100 on a local UDP port (the real driver against a simulated device).
    #[arg(long)]
    pub visca: bool,
    /// Write where the objects were placed (the ground truth) here, as JSON.
    #[arg(long, value_name = "FILE.json")]
    pub truth_out: Option<PathBuf>,
    /// Write each agent's fused belief and every look it fused into this
    /// folder at the end of each search (`<agent>-<search id>.json`).
    #[arg(long, value_name = "DIR")]
    pub belief_out: Option<PathBuf>,
    /// Where the agents keep what they learn of their team across searches
    /// (teammates' viewpoint and reliability limits, section 6.2); without
    /// it they learn nothing.
    #[arg(long, value_name = "DIR")]
    pub state_dir: Option<PathBuf>,
}

/// The simulated home and its running agents.
pub struct Sim {
    /// Where the objects were put.
    pub truth: Vec<homeseek_sim::Truth>,
    /// The map.
    pub map: HomeMap,
    /// The agents.
    pub nodes: Vec<(Id, AgentNode)>,
    /// The simulated VISCA devices the PTZ agents drive (with `--visca`),
    /// kept running as long as the agents.
    _heads: Vec<SimVisca>,
}

/// Starts the simulated home's agents on `session`: the home is planned by
/// `homeseek_sim::fleet` (placements, ids, poses), and each planned agent
/// becomes a node here (with a simulated EVI-D100 over VISCA for a PTZ
/// camera with `--visca`).
pub async fn start(session: &Session, home: Id, a: &SimArgs) -> Result<Sim> {
    let Fleet {
        map,
        truth,
        agents,
        backend,
    } = fleet::plan(&FleetSpec {
        map: a.map.clone(),
        catalogue: a.catalogue.clone(),
        agents: a.agents.clone(),
        agents_dir: PathBuf::from(fleet::AGENTS_DIR),
        place: a.place.clone(),
        seed: a.seed,
        speedup: a.speedup,
        res_m: a.res_m,
        stop_below: a.stop_below,
    })?;
    for t in &truth {
        tracing::info!(
            class = t.class.as_str(),
            "placed at {:?} ({})",
            t.base_m,
            map.describe(t.base_m)
        );
    }
    let backend: Arc<dyn Backend> = Arc::new(backend);
    let mut nodes = Vec::new();
    let mut heads = Vec::new();
    for PlannedAgent {
        id: agent,
        spec,
        pose,
    } in agents
    {
        let cfg = AgentConfig {
            home: home.clone(),
            agent: agent.clone(),
            spec: spec.clone(),
            map: map.clone(),
            res_m: a.res_m,
            pose,
            speedup: a.speedup,
            stop_below: a.stop_below,
            history: HistoryKernelParams::default(),
            belief_out: a.belief_out.clone(),
            state_dir: a.state_dir.clone(),
        };
        let head: Option<Box<dyn homeseek_ptz::PtzHead + Send>> = match spec {
            AgentSpec::Ptz(_) if a.visca => {
                let device =
                    SimVisca::start("127.0.0.1:0").context("starting a simulated VISCA device")?;
                let link = homeseek_ptz::ip::ViscaIp::connect(
                    device.addr(),
                    std::time::Duration::from_secs(2),
                )
                .with_context(|| format!("VISCA over IP to {}", device.addr()))?;
                tracing::info!(%agent, "driving a simulated EVI-D100 at {}", device.addr());
                heads.push(device);
                Some(Box::new(homeseek_ptz::ViscaHead::new(link)))
            }
            _ => None,
        };
        let node =
            homeseek_agent::start(session, cfg, backend.clone(), Arc::new(SystemClock), head)
                .await
                .with_context(|| format!("starting agent {agent}"))?;
        nodes.push((agent, node));
    }
    Ok(Sim {
        truth,
        map,
        nodes,
        _heads: heads,
    })
}

/// `homeseek sim`: runs until Ctrl-C or SIGTERM.
pub async fn run(common: &Common, a: &SimArgs) -> Result<()> {
    let home = common.home()?;
    crate::common::make_dirs(&[
        ("--belief-out", &a.belief_out),
        ("--state-dir", &a.state_dir),
    ])?;
    let session = common.open_serving(false).await?;
    let sim = start(&session, home.clone(), a).await?;
    for t in &sim.truth {
        eprintln!(
            "simulated {}: {} placed {}",
            sim.map.name,
            t.class,
            sim.map.describe(t.base_m)
        );
    }
    if let Some(path) = &a.truth_out {
        let truth: Vec<serde_json::Value> = sim
            .truth
            .iter()
            .map(|t| {
                serde_json::json!({
                    "class": t.class,
                    "cell": t.cell,
                    "base_m": t.base_m,
                    "place": sim.map.describe(t.base_m),
                })
            })
            .collect();
        // Written beside it, then renamed: whoever waits for the file never
        // reads it half written.
        let part = path.with_extension("json.part");
        std::fs::write(&part, serde_json::to_string_pretty(&truth)?)
            .with_context(|| format!("writing {}", part.display()))?;
        std::fs::rename(&part, path).with_context(|| format!("writing {}", path.display()))?;
    }
    let names: Vec<&str> = sim.nodes.iter().map(|(id, _)| id.as_str()).collect();
    eprintln!(
        "agents up in home {home}: {}; Ctrl-C to stop",
        names.join(", ")
    );
    crate::common::wait_for_signal().await;
    drop(sim);
    session.close().await.ok();
    Ok(())
}
