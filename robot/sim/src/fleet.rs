//! The simulated home's plan for `homeseek sim`: objects placed by the
//! map's prior with a seed, the agents it runs (the ones asked for as
//! `FILE[@POSE]`, or by default the shipped robot and a PTZ camera on every
//! camera mount), each with its id and where it starts, and the backend
//! they sense through. Starting them as nodes is the command line's part.
//!
//! The draws replay from the seed: the placements in turn from one
//! generator seeded with it, then each robot without a pose its free spot
//! from a fresh generator seeded with `seed ^ 0xB0B`.

use std::num::{ParseFloatError, ParseIntError};
use std::path::{Path, PathBuf};
use std::sync::Arc;

use homeseek_keyexprs::{Id, IdError};
use homeseek_search::agent::{AgentError, AgentSpec, Pose};
use homeseek_search::grid::Grid;
use homeseek_search::map::{HomeMap, MapError};
use homeseek_search::objects::Catalogue;
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;
use thiserror::Error;

use crate::backend::SimBackend;
use crate::{RfidField, SimError, SimHome, Truth};

/// Where the shipped agent files are, relative to the working directory.
pub const AGENTS_DIR: &str = "deploy/agents";

/// The shipped robot's file, in [`AGENTS_DIR`].
pub const ROBOT_FILE: &str = "robot-ubot5.toml";

/// The shipped PTZ camera's file, in [`AGENTS_DIR`].
pub const PTZ_FILE: &str = "ptz-evi-d100.toml";

/// Why the simulated home could not be planned; each says which argument
/// to change.
#[derive(Debug, Error)]
pub enum FleetError {
    /// The speed-up is out of range.
    #[error("--speedup {0}: give 0 (flat out) to 10000")]
    Speedup(f64),
    /// The residual that ends a search is out of range.
    #[error("--stop-below {0}: give 0 to below 1")]
    StopBelow(f64),
    /// The map, the catalogue or the grid refused.
    #[error(transparent)]
    Map(#[from] MapError),
    /// An object could not be placed.
    #[error("--place {class}")]
    Place {
        /// Its class.
        class: String,
        /// Why.
        #[source]
        source: SimError,
    },
    /// An agent file was refused.
    #[error(transparent)]
    Agent(#[from] AgentError),
    /// A PTZ camera's pose is not a mount index.
    #[error("agent pose `{pose}`: give a mount index")]
    MountPose {
        /// The pose given.
        pose: String,
        /// Why it did not parse.
        #[source]
        source: ParseIntError,
    },
    /// A robot's pose is not `X,Y`.
    #[error("agent pose `{pose}`: give X,Y in metres")]
    RobotPose {
        /// The pose given.
        pose: String,
        /// The number that did not parse, if one did not.
        #[source]
        source: Option<ParseFloatError>,
    },
    /// No spot of the map is free for a robot.
    #[error("{map} has no free place for the robot")]
    NoFreePlace {
        /// The map's name.
        map: String,
    },
    /// An agent's id is not a valid id.
    #[error("agent id `{id}`")]
    AgentId {
        /// The id.
        id: String,
        /// Why it is not valid.
        #[source]
        source: IdError,
    },
}

/// What to simulate.
#[derive(Debug, Clone, PartialEq)]
pub struct FleetSpec {
    /// The home map.
    pub map: PathBuf,
    /// What objects look like.
    pub catalogue: PathBuf,
    /// The agents, `FILE[@POSE]` each: `FILE@X,Y` for a robot, `FILE@MOUNT`
    /// (a mount's index) for a PTZ camera. None: the shipped robot in a
    /// free spot and a PTZ camera on every mount.
    pub agents: Vec<String>,
    /// Where the shipped agent files are (normally [`AGENTS_DIR`]).
    pub agents_dir: PathBuf,
    /// Objects to place by the map's prior, by class.
    pub place: Vec<String>,
    /// Seed of the placement and the robots' free spots.
    pub seed: u64,
    /// Simulated seconds per real second (0: as fast as it computes).
    pub speedup: f64,
    /// Probability grid cell size, metres.
    pub res_m: f64,
    /// Agents end a search as exhausted when the residual falls to this.
    pub stop_below: f64,
}

/// One agent to start: its id, its file and where it starts.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedAgent {
    /// Its id: the file's name, numbered `name-0`, `name-1`, … when the
    /// same file is used more than once.
    pub id: Id,
    /// Its parameters.
    pub spec: AgentSpec,
    /// Where it starts.
    pub pose: Pose,
}

/// The planned home: the map, where the objects were put, the agents to
/// start and the backend they sense through.
pub struct Fleet {
    /// The map.
    pub map: HomeMap,
    /// Where the objects were put, in the order asked for.
    pub truth: Vec<Truth>,
    /// The agents, in the order asked for.
    pub agents: Vec<PlannedAgent>,
    /// The home with its objects as the agents' backend: 320 × 240 frames,
    /// and the default RFID field for the robot.
    pub backend: SimBackend,
}

/// An agent argument `FILE[@POSE]` split into the file and the pose's text.
pub fn parse_agent_arg(arg: &str) -> (PathBuf, Option<String>) {
    match arg.split_once('@') {
        Some((f, pose)) => (PathBuf::from(f), Some(pose.to_string())),
        // `FILE=ID`: an id and no pose.
        None => match arg.split_once('=') {
            Some((f, id)) => (PathBuf::from(f), Some(format!("={id}"))),
            None => (PathBuf::from(arg), None),
        },
    }
}

/// The agents asked for (as [`parse_agent_arg`] splits them), or by
/// default the shipped robot with no pose and a PTZ camera on each of the
/// map's `mounts` camera mounts.
pub fn wanted_agents(
    args: &[String],
    agents_dir: &Path,
    mounts: usize,
) -> Vec<(PathBuf, Option<String>)> {
    let mut wanted: Vec<_> = args.iter().map(|s| parse_agent_arg(s)).collect();
    if wanted.is_empty() {
        wanted.push((agents_dir.join(ROBOT_FILE), None));
        for m in 0..mounts {
            wanted.push((agents_dir.join(PTZ_FILE), Some(m.to_string())));
        }
    }
    wanted
}

/// The id of the `i`-th of `n` agents named `name`: `name` alone, or
/// `name-i` when there are several.
pub fn agent_id(name: &str, i: usize, n: usize) -> Result<Id, FleetError> {
    let id = if n > 1 {
        format!("{name}-{i}")
    } else {
        name.to_string()
    };
    Id::new(&id).map_err(|source| FleetError::AgentId { id, source })
}

/// Plans the simulated home: checks the pace, loads the map and the
/// catalogue, places the objects, loads the agents' files and gives each
/// agent its id and pose.
pub fn plan(spec: &FleetSpec) -> Result<Fleet, FleetError> {
    if !(spec.speedup.is_finite() && (0.0..=10_000.0).contains(&spec.speedup)) {
        return Err(FleetError::Speedup(spec.speedup));
    }
    if !(spec.stop_below.is_finite() && (0.0..1.0).contains(&spec.stop_below)) {
        return Err(FleetError::StopBelow(spec.stop_below));
    }
    let map = HomeMap::load(&spec.map)?;
    let catalogue = Catalogue::load(&spec.catalogue)?;
    let grid = Grid::new(&map, spec.res_m)?;
    let mut home = SimHome::new(map.clone(), catalogue);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(spec.seed);
    let mut truth = Vec::new();
    for class in &spec.place {
        let t = home
            .place_by_prior(&grid, class, &mut rng)
            .map_err(|source| FleetError::Place {
                class: class.clone(),
                source,
            })?;
        truth.push(t);
    }
    let specs: Vec<(AgentSpec, Option<String>)> =
        wanted_agents(&spec.agents, &spec.agents_dir, map.camera_mounts.len())
            .into_iter()
            .map(|(f, pose)| Ok((AgentSpec::load(&f)?, pose)))
            .collect::<Result<_, FleetError>>()?;
    let agents = place_agents(&map, &specs, spec.seed)?;
    Ok(Fleet {
        truth,
        agents,
        backend: SimBackend {
            home: Arc::new(home),
            frame_px: (320, 240),
            rfid: Some(RfidField::default()),
        },
        map,
    })
}

/// Gives each agent its id and its pose: a PTZ camera the mount its pose
/// names, or else the next mount not yet given to a PTZ camera without a
/// pose; a robot the point its pose names, or else a free spot of `map`
/// drawn from a fresh generator seeded with `seed ^ 0xB0B`.
pub fn place_agents(
    map: &HomeMap,
    specs: &[(AgentSpec, Option<String>)],
    seed: u64,
) -> Result<Vec<PlannedAgent>, FleetError> {
    let mut agents = Vec::new();
    let mut ptz_seen = 0;
    for (i, (spec, pose)) in specs.iter().enumerate() {
        // A pose may end in `=ID`, the agent's id (for agents in separate
        // processes, whose numbering would otherwise collide).
        let (pose, given_id) = match pose.as_deref().map(|p| p.split_once('=')) {
            Some(Some((p, id))) => ((!p.is_empty()).then(|| p.to_owned()), Some(id.to_owned())),
            _ => (pose.clone(), None),
        };
        let pose = &pose;
        // Agents of the same file are numbered: ptz-evi-d100-0, -1, …
        let name = spec.name();
        let same = specs.iter().filter(|(x, _)| x.name() == name).count();
        let index_of_kind = specs[..i].iter().filter(|(x, _)| x.name() == name).count();
        let pose = match (spec, pose) {
            (AgentSpec::Ptz(_), Some(p)) => {
                Pose::Mount(p.parse().map_err(|source| FleetError::MountPose {
                    pose: p.clone(),
                    source,
                })?)
            }
            (AgentSpec::Ptz(_), None) => {
                ptz_seen += 1;
                Pose::Mount(ptz_seen - 1)
            }
            (AgentSpec::Robot(_), Some(p)) => {
                let bad = |source| FleetError::RobotPose {
                    pose: p.clone(),
                    source,
                };
                let xy: Vec<f64> = p
                    .split(',')
                    .map(|v| v.trim().parse::<f64>())
                    .collect::<Result<_, _>>()
                    .map_err(|e| bad(Some(e)))?;
                if xy.len() != 2 {
                    return Err(bad(None));
                }
                Pose::At(xy[0], xy[1])
            }
            (AgentSpec::Robot(s), None) => {
                let (x, y) = map
                    .free_spot(
                        s.radius_m + 0.1,
                        &mut Xoshiro256PlusPlus::seed_from_u64(seed ^ 0xB0B),
                    )
                    .ok_or_else(|| FleetError::NoFreePlace {
                        map: map.name.clone(),
                    })?;
                Pose::At(x, y)
            }
        };
        let id = match given_id {
            Some(id) => Id::new(&id).map_err(|source| FleetError::AgentId { id, source })?,
            None => agent_id(name, index_of_kind, same)?,
        };
        agents.push(PlannedAgent {
            id,
            spec: spec.clone(),
            pose,
        });
    }
    Ok(agents)
}
