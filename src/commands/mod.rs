//! One module per subcommand: each parses its own flags and wires the
//! library crates together.

pub mod agent;
pub mod cloud;
pub mod demo;
pub mod deploy;
pub mod doctor;
pub mod edge;
pub mod experiments;
pub mod gateway;
pub mod keep;
pub mod map;
pub mod nodes;
pub mod query;
pub mod record;
pub mod router;
pub mod search;
pub mod sim;
pub mod store;
pub mod things;
