//! Single-agent active search (the dissertation's chapter 5), as a pure
//! library: home maps ([`map`]), the layered probability grid ([`grid`]),
//! sensor and visibility models ([`sensor`]), the Bayes update ([`belief`]),
//! harmonic-function navigation ([`nav`]), camera geometry and frames
//! ([`camera`]), the object catalogue ([`objects`]), localisation
//! ([`localize`]), driving a base by velocity commands ([`drive`]) and the
//! search loop ([`session`]), which draws from the
//! project's one seeded generator (`rand_xoshiro::Xoshiro256PlusPlus`);
//! team search (chapter 6: [`team`], and teammates' learned limits,
//! [`limits`]). No zenoh and no async runtime: agents and the simulator
//! wire these in their own crates.

#![warn(missing_docs)]

pub mod agent;
pub mod belief;
pub mod calibrate;
pub mod camera;
pub mod drive;
pub mod grid;
pub mod limits;
pub mod localize;
pub mod look;
pub mod map;
pub mod nav;
pub mod objects;
pub mod planner;
pub mod ptz;
pub mod rfid;
pub mod ros_map;
pub mod sensor;
pub mod session;
pub mod survey;
pub mod team;
pub mod vec3;
