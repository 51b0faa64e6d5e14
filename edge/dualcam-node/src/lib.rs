//! A dual-camera sensor node on zenoh: the thin adapter that wires
//! `homeseek-dualcam`'s sensing to the home's key space, with real and
//! simulated frame sources.
//!
//! - [`node`]: the node (events out, crops and scenes served, feedback in,
//!   liveliness and status with energy);
//! - [`objects`]: the five textured household objects of the experiments;
//! - [`ring`]: the bounded on-disk ring of crops and scenes;
//! - [`sources`]: OpenCV cameras, files and streams, and simulated rooms
//!   played from a scenario;
//! - [`unacked`]: the events the store has not acknowledged yet, on disk.

pub mod node;
pub mod objects;
pub mod ring;
pub mod sources;
pub mod unacked;

pub use node::{report_event, start, DualcamNode, NodeConfig, NodeError, StopHandle};
