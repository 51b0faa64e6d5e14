//! A node's settings, and why it could not start or stopped.

use std::path::PathBuf;

use homeseek_dualcam::calib::Calibration;
use homeseek_dualcam::energy::PowerProfile;
use homeseek_dualcam::model::Model;
use homeseek_dualcam::pipeline::PipelineParams;
use homeseek_dualcam::DualcamError;
use homeseek_keyexprs::Id;

use crate::ring::RingError;

/// Why a node could not start or stopped.
#[derive(Debug, thiserror::Error)]
pub enum NodeError {
    /// zenoh failed.
    #[error(transparent)]
    Zenoh(#[from] homeseek_zenoh::Error),
    /// The ring or state directory failed.
    #[error(transparent)]
    Ring(#[from] RingError),
    /// The sensing failed.
    #[error(transparent)]
    Dualcam(#[from] DualcamError),
    /// The state directory's model was unreadable.
    #[error("{path}: {detail}")]
    State {
        /// The file.
        path: String,
        /// Why.
        detail: String,
    },
    /// A file source failed for good.
    #[error("source: {0}")]
    Source(String),
}

/// A node's settings.
#[derive(Debug, Clone)]
pub struct NodeConfig {
    /// The home.
    pub home: Id,
    /// The node.
    pub node: Id,
    /// Sensing settings.
    pub params: PipelineParams,
    /// Calibration (identity when none).
    pub calib: Calibration,
    /// The recogniser's model, if any (`--model`).
    pub model: Option<Model>,
    /// Where the model file came from, to tell whether the refined one in
    /// the state directory is newer.
    pub model_path: Option<PathBuf>,
    /// Where the ring and the refined model live.
    pub state_dir: PathBuf,
    /// Ring size, bytes.
    pub ring_bytes: u64,
    /// Per-state power of the parts.
    pub profile: PowerProfile,
    /// Longest wait between reopening attempts of a failed camera, s.
    pub retry_max_s: f64,
    /// When the file or scenario ends, keep serving (crops, status,
    /// feedback) until stopped instead of ending.
    pub linger: bool,
}
