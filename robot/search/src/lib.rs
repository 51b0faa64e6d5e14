//! Single-agent active search (the dissertation's chapter 5), as a pure
//! library: home maps ([`map`]), the layered probability grid ([`grid`]),
//! sensor and visibility models ([`sensor`]), the Bayes update ([`belief`]),
//! harmonic-function navigation ([`nav`]), the simulated home's cameras
//! ([`render`]) and objects ([`objects`]), localisation ([`localize`]). No zenoh and no async runtime:
//! agents and the simulator wire these in their own crates.

#![warn(missing_docs)]

pub mod agent;
pub mod belief;
pub mod grid;
pub mod localize;
pub mod map;
pub mod nav;
pub mod objects;
pub mod planner;
pub mod render;
pub mod sensor;
pub mod trial;
