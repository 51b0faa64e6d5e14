//! The seam between an agent node and its sensors: a [`Backend`] gives the
//! node, for each search, an observer that OBSERVEs and LOCALIZEs through
//! the agent's cameras and RFID reader (the simulated home's, or real ones),
//! and keeps the evidence of what it confirmed ([`EvidenceObserver`]).

use std::sync::Arc;

use homeseek_keyexprs::agents::AgentKind;
use homeseek_search::grid::Grid;
use homeseek_search::map::MapError;
use homeseek_search::session::Observer;
use thiserror::Error;

use crate::observe::{Camera, CameraObserver, Evidence, RfidRead};
use crate::VisionError;

/// An observer whose confirmed detection the node reports.
pub trait EvidenceObserver: Observer + Send {
    /// The last confirmed detection.
    fn evidence(&self) -> Option<&Evidence>;
}

impl<C: Camera + Send> EvidenceObserver for CameraObserver<C> {
    fn evidence(&self) -> Option<&Evidence> {
        self.evidence.as_ref()
    }
}

/// Where an RFID reader's reads go (the node publishes them as TagReads).
pub type RfidSink = Arc<dyn Fn(&[RfidRead]) + Send + Sync>;

/// Why a backend could not give an observer.
#[derive(Debug, Error)]
pub enum BackendError {
    /// The target's class is unknown (not in the object catalogue).
    #[error(transparent)]
    Class(#[from] MapError),
    /// The vision pipeline refused (no colour model for the target).
    #[error(transparent)]
    Vision(#[from] VisionError),
}

/// Where an agent's observations come from: the simulated home, or real
/// cameras and readers.
pub trait Backend: Send + Sync + 'static {
    /// An observer for a target of `class`, for an agent of `kind`; its
    /// RFID reader's rounds, if it has one, also go to `reads`.
    fn observer(
        &self,
        class: &str,
        kind: AgentKind,
        grid: &Grid,
        seed: u64,
        reads: RfidSink,
    ) -> Result<Box<dyn EvidenceObserver>, BackendError>;

    /// Where a moving agent really is now, metres in the home frame (a
    /// real robot's odometry), so that its node moves its model there
    /// before it plans; none where the model's place is the truth (a
    /// simulated robot moves only as its model does, a camera not at all).
    fn position_m(&self) -> Option<(f64, f64)> {
        None
    }

    /// The running search was stopped (cancelled, its owner gone, the
    /// agent shutting down): end at once what its observer is doing (a
    /// robot's drive to its next look), so the stop does not wait for it.
    fn interrupt(&self) {}

    /// The sensors an agent of `kind` has through it, as its capabilities
    /// announce them: by default a PTZ camera's camera, and a robot's
    /// camera, depth image and RFID reader (the simulated uBot-5's), a
    /// fixed reader's reader.
    fn sensors(&self, kind: AgentKind) -> Vec<String> {
        match kind {
            AgentKind::Ptz => vec!["camera".into()],
            AgentKind::Robot => vec!["camera".into(), "depth".into(), "rfid".into()],
            AgentKind::Rfid => vec!["rfid".into()],
        }
    }
}
