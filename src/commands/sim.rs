//! `homeseek sim`: the simulated home with its search agents as zenoh
//! nodes: objects placed by the map's prior with a seed, a robot and a PTZ
//! camera on every mount (or the agents named), simulated time running
//! `--speedup` times faster than real time.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use clap::Args;
use homeseek_agent::{AgentConfig, AgentNode, Pose};
use homeseek_keyexprs::{Id, SystemClock};
use homeseek_search::agent::AgentSpec;
use homeseek_search::grid::{Grid, HistoryKernelParams};
use homeseek_search::map::HomeMap;
use homeseek_search::objects::Catalogue;
use homeseek_sim::backend::SimBackend;
use homeseek_sim::devices::ptz::SimVisca;
use homeseek_sim::{RfidField, SimHome};
use homeseek_vision::backend::Backend;
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use zenoh::Session;

use crate::common::Common;

/// `homeseek sim`
#[derive(Debug, Clone, Args)]
pub struct SimArgs {
    /// The home map.
    #[arg(long, default_value = "deploy/maps/lpr-1.toml")]
    pub map: PathBuf,
    /// What objects look like.
    #[arg(long, default_value = "deploy/objects/catalogue.toml")]
    pub catalogue: PathBuf,
    /// An agent file, with where it starts: `FILE@X,Y` for a robot,
    /// `FILE@MOUNT` (a mount's index) for a PTZ camera (repeatable). By
    /// default the shipped robot in a free spot and a PTZ camera on every mount.
    #[arg(long = "agent", value_name = "FILE[@POSE]")]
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

fn agent_id(name: &str, i: usize, n: usize) -> Result<Id> {
    let id = if n > 1 {
        format!("{name}-{i}")
    } else {
        name.to_string()
    };
    Id::new(&id).with_context(|| format!("agent id `{id}`"))
}

/// Starts the simulated home's agents on `session`.
pub async fn start(session: &Session, home: Id, a: &SimArgs) -> Result<Sim> {
    if !(a.speedup.is_finite() && (0.0..=10_000.0).contains(&a.speedup)) {
        bail!("--speedup {}: give 0 (flat out) to 10000", a.speedup);
    }
    if !(a.stop_below.is_finite() && (0.0..1.0).contains(&a.stop_below)) {
        bail!("--stop-below {}: give 0 to below 1", a.stop_below);
    }
    let map = HomeMap::load(&a.map)?;
    let catalogue = Catalogue::load(&a.catalogue)?;
    let grid = Grid::new(&map, a.res_m)?;
    let mut sim_home = SimHome::new(map.clone(), catalogue);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(a.seed);
    let mut truth = Vec::new();
    for class in &a.place {
        let t = sim_home
            .place_by_prior(&grid, class, &mut rng)
            .with_context(|| format!("--place {class}"))?;
        tracing::info!(
            class,
            "placed at {:?} ({})",
            t.base_m,
            map.describe(t.base_m)
        );
        truth.push(t);
    }
    let backend: Arc<dyn Backend> = Arc::new(SimBackend {
        home: Arc::new(sim_home),
        frame_px: (320, 240),
        rfid: Some(RfidField::default()),
    });
    let deploy = Path::new("deploy/agents");
    let mut wanted: Vec<(PathBuf, Option<String>)> = a
        .agents
        .iter()
        .map(|s| match s.split_once('@') {
            Some((f, pose)) => (PathBuf::from(f), Some(pose.to_string())),
            None => (PathBuf::from(s), None),
        })
        .collect();
    if wanted.is_empty() {
        wanted.push((deploy.join("robot-ubot5.toml"), None));
        for m in 0..map.camera_mounts.len() {
            wanted.push((deploy.join("ptz-evi-d100.toml"), Some(m.to_string())));
        }
    }
    let specs: Vec<(AgentSpec, Option<String>)> = wanted
        .into_iter()
        .map(|(f, pose)| Ok((AgentSpec::load(&f)?, pose)))
        .collect::<Result<_>>()?;
    let mut nodes = Vec::new();
    let mut heads = Vec::new();
    let mut ptz_seen = 0;
    for (i, (spec, pose)) in specs.iter().enumerate() {
        // Agents of the same file are numbered: ptz-evi-d100-0, -1, …
        let name = spec.name();
        let same = specs.iter().filter(|(x, _)| x.name() == name).count();
        let index_of_kind = specs[..i].iter().filter(|(x, _)| x.name() == name).count();
        let pose = match (spec, pose) {
            (AgentSpec::Ptz(_), Some(p)) => Pose::Mount(
                p.parse()
                    .with_context(|| format!("agent pose `{p}`: give a mount index"))?,
            ),
            (AgentSpec::Ptz(_), None) => {
                ptz_seen += 1;
                Pose::Mount(ptz_seen - 1)
            }
            (AgentSpec::Robot(_), Some(p)) => {
                let xy: Vec<f64> = p
                    .split(',')
                    .map(|v| v.trim().parse::<f64>())
                    .collect::<Result<_, _>>()
                    .with_context(|| format!("agent pose `{p}`: give X,Y in metres"))?;
                if xy.len() != 2 {
                    bail!("agent pose `{p}`: give X,Y in metres");
                }
                Pose::At(xy[0], xy[1])
            }
            (AgentSpec::Robot(s), None) => {
                let (x, y) = map
                    .free_spot(
                        s.radius_m + 0.1,
                        &mut Xoshiro256PlusPlus::seed_from_u64(a.seed ^ 0xB0B),
                    )
                    .with_context(|| format!("{} has no free place for the robot", map.name))?;
                Pose::At(x, y)
            }
        };
        let agent = agent_id(name, index_of_kind, same)?;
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
                    "base_m": t.base_m,
                    "place": sim.map.describe(t.base_m),
                })
            })
            .collect();
        std::fs::write(path, serde_json::to_string_pretty(&truth)?)
            .with_context(|| format!("writing {}", path.display()))?;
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
