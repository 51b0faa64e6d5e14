//! homeseek's lab: the experiments that regenerate the dissertation's
//! numbers in the simulated home (single-agent search, recognition,
//! detection, energy, retrieval), and the store benchmark against a bare
//! zenoh queryable. Each experiment takes its arguments (a clap `Args`
//! struct, flattened into `homeseek experiments`), writes its files and a
//! typed `summary.json` to its output folder, and prints its tables.

pub mod bare;
pub mod chapter6;
pub mod chapter6_limits;
pub mod cloud_workers;
mod csv_out;
pub mod detection;
pub mod energy;
pub mod error;
pub mod map_png;
pub mod multi_agent;
mod plot;
pub mod recognition;
pub mod retrieval;
pub mod single_agent;
pub mod store_bench;
mod summary;
