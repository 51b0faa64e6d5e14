//! Tier 1 sensing of a dual-camera node (dissertation chapter 4), free of
//! zenoh and tokio: what a node adapter wires to the middleware.
//!
//! - [`detect`]: still-object detection on the low-power frames
//!   (section 4.2.1): a running-average background, subtraction, clean-up,
//!   blobs tracked frame to frame; a blob still for long enough is a placed
//!   object, and an object whose place shows the old background again is
//!   taken.
//! - [`calib`]: the low-to-high camera mapping `P' = D·S·R·P`
//!   (section 4.2.2), fitted from SIFT matches with RANSAC, and the
//!   calibration file, made from an installer's images and marked points.
//! - [`plane`]: homographies from image to the home frame, one per watched
//!   plane, for `position_m`.
//! - [`features`]: the 32-bin hue histogram and SIFT descriptors
//!   (section 4.3.1).
//! - [`recognise`]: Algorithm 1, colour first and SIFT for the ambiguous.
//! - [`cluster`]: k-means and Algorithm 2, the constrained k-means.
//! - [`model`]: a node's clusters and samples, and its versioned file.
//! - [`training`]: a model trained from a folder of labelled crops.
//! - [`node_source`]: the seam a node reads its frames through (real
//!   cameras or a simulated room).
//! - [`pipeline`]: one node's sensing from frames to reports.
//! - [`source`]: frame sources (OpenCV `VideoCapture`: V4L2, files, RTSP).
//! - [`image`]: conversions, crops and JPEG.
//! - [`energy`]: the per-state energy model of a node (section 4.6.1,
//!   Figure 4.5) and the TH_tag governor of section 4.6.5.1.
//! - [`wake`]: batching detections before the high-power part wakes.

pub mod calib;
pub mod cluster;
pub mod detect;
pub mod energy;
pub mod features;
pub mod image;
pub mod model;
pub mod node_source;
pub mod pipeline;
pub mod plane;
pub mod recognise;
pub mod source;
pub mod training;
pub mod wake;

use thiserror::Error;

/// Why a dual-camera operation failed.
#[derive(Debug, Error)]
pub enum DualcamError {
    /// A frame or image was unusable (empty, wrong size or type).
    #[error("bad frame: {0}")]
    BadFrame(String),
    /// A parameter was out of range.
    #[error("parameter `{field}`: {detail}")]
    BadParam {
        /// The parameter.
        field: &'static str,
        /// What was wrong.
        detail: String,
    },
    /// A fit could not be made (too few matches or points).
    #[error("fit: {0}")]
    Fit(String),
    /// A file (calibration, model) could not be read or was invalid.
    #[error("{path}: {detail}")]
    File {
        /// The file.
        path: String,
        /// What was wrong.
        detail: String,
    },
    /// OpenCV refused.
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}

/// Result of this crate.
pub type Result<T> = std::result::Result<T, DualcamError>;

pub(crate) fn bad_param(field: &'static str, detail: impl Into<String>) -> DualcamError {
    DualcamError::BadParam {
        field,
        detail: detail.into(),
    }
}

/// A file of Debian's `opencv-doc` sample data (real footage and photos).
#[cfg(test)]
pub(crate) fn testdata(name: &str) -> std::path::PathBuf {
    std::path::Path::new("/usr/share/doc/opencv-doc/examples/data").join(name)
}
