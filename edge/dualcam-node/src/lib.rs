//! A dual-camera sensor node on zenoh: the thin adapter that wires
//! `homeseek-dualcam`'s sensing to the home's key space. It reads any
//! [`homeseek_dualcam::node_source::NodeSource`]: real cameras
//! ([`capture::CaptureNode`]) or a source handed to it by whoever starts
//! it (the simulator's rooms, through the command line).
//!
//! - [`capture`]: OpenCV cameras, files and streams;
//! - [`config`]: a node's settings and its errors;
//! - [`node`]: the node (events out, crops and scenes served, feedback in,
//!   liveliness and status with energy), around its sensing thread; the
//!   models the cloud trains for it, fetched, checked and swapped in;
//! - [`ring`]: the bounded on-disk ring of crops and scenes;
//! - [`unacked`]: the events the store has not acknowledged yet, on disk.

pub mod capture;
mod cloud_model;
mod config;
pub mod node;
pub mod ring;
mod sensing;
mod shared;
pub mod unacked;

pub use config::{NodeConfig, NodeError};
pub use node::{start, DualcamNode, StopHandle};
pub use sensing::report_event;
