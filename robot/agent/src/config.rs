//! How to run one agent node ([`AgentConfig`]) and why one could not
//! start ([`AgentNodeError`]).

use homeseek_keyexprs::Id;
use homeseek_search::agent::AgentSpec;
use homeseek_search::grid::HistoryKernelParams;
use homeseek_search::map::{HomeMap, MapError};
use thiserror::Error;

use crate::Pose;

/// Why an agent node could not start.
#[derive(Debug, Error)]
pub enum AgentNodeError {
    /// The map or the agent file does not fit.
    #[error(transparent)]
    Map(#[from] MapError),
    /// The agent could not be placed.
    #[error("agent {agent}: {reason}")]
    Setup {
        /// The agent.
        agent: String,
        /// Why.
        reason: String,
    },
    /// zenoh refused a declaration.
    #[error(transparent)]
    Zenoh(#[from] homeseek_zenoh::Error),
}

/// How to run one agent node.
#[derive(Debug, Clone)]
pub struct AgentConfig {
    /// The home.
    pub home: Id,
    /// The agent's id.
    pub agent: Id,
    /// Its parameters (`deploy/agents/*.toml`).
    pub spec: AgentSpec,
    /// The map it searches.
    pub map: HomeMap,
    /// Probability grid cell size, metres.
    pub res_m: f64,
    /// Where it starts.
    pub pose: Pose,
    /// Simulated seconds per wall-clock second (0: as fast as it computes).
    pub speedup: f64,
    /// The search ends as exhausted once the residual falls to this.
    pub stop_below: f64,
    /// How past sightings shape the prior.
    pub history: HistoryKernelParams,
    /// Where to write, at the end of each search, its fused belief and
    /// every look it fused ([`crate::BeliefDump`], one JSON file a
    /// search): for comparing agents' beliefs offline.
    pub belief_out: Option<std::path::PathBuf>,
    /// Where the agent keeps what it has learned of its team across
    /// searches (section 6.2's limits, one file a map and grid); none:
    /// it learns nothing and plans without teammates' limits.
    pub state_dir: Option<std::path::PathBuf>,
}
