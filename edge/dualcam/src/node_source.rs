//! The seam between a dual-camera node and where its frames come from: a
//! node takes any [`NodeSource`] (real cameras through OpenCV, or a
//! simulated room), so the simulator can feed a node without either
//! knowing the other.

use crate::source::{Frame, SourceError, SourceStats};

/// A node's frames: low-power samples, and the high-power image on demand.
pub trait NodeSource: Send {
    /// The next low-power sample (paced as the source is); `None` at the
    /// end of a file or scenario.
    fn next_low(&mut self) -> Result<Option<Frame>, SourceError>;
    /// The high-power image now.
    fn capture_high(&mut self) -> Result<Frame, SourceError>;
    /// Reopens a live source after it was lost.
    fn reopen(&mut self) -> Result<(), SourceError>;
    /// Counters of the underlying sources.
    fn stats(&self) -> SourceStats;
    /// What it is.
    fn describe(&self) -> String;
    /// Whether it is live (a camera that may fail and come back).
    fn is_live(&self) -> bool;
}
