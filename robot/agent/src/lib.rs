//! Search agents as zenoh nodes: a thin adapter that wires one agent of
//! `homeseek-search` (a PTZ camera or a mobile robot), an observer from a
//! [`Backend`] (`homeseek-vision`'s seam: the simulated home, or real
//! cameras) and the key space.
//!
//! An agent node declares its liveliness token `agents/<agent>` (and
//! `nodes/edge/<agent>`, since it reports sightings like an edge node),
//! answers `agents/<agent>/caps` with its [`AgentCaps`], and takes
//! [`SearchRequest`]s on `agents/<agent>/search`: a dry run is answered with
//! its estimate, a real one starts PLAN, MOVE, OBSERVE, LOCALIZE on a thread
//! of its own, publishing [`SearchProgress`] on `agents/<agent>/progress`
//! after every step and at the end. A found object becomes an
//! [`ObjectEvent`] with `source: search` on `edge/<agent>/event`, its
//! evidence (the frame with the bounding box, and the crop) served on
//! `edge/<agent>/image/<id>` and `edge/<agent>/roo/<id>`.
//!
//! A search is stopped — within a step's computation, since every wait
//! between steps wakes for it — when a [`SearchCancel`] for its id arrives
//! on `search/<search_id>/cancel`, when its owner's liveliness token goes,
//! when the request's `wait_s` runs out, or, for a search without an owner
//! token, when the agent loses every gateway. It then publishes a final
//! progress in state `cancelled` saying who stopped it.
//!
//! The crate's modules, by idea: how a node is configured (`config`), the
//! node and its start (`node`), search requests and cancels (`request`),
//! the offer a request is answered with (`offer`), a search's run on its
//! own thread (`run`) and stop switch (`control`), its team session
//! (`team`) and belief dump (`dump`), what it learns of its team across
//! searches (`learned`: section 6.2's limits in its state directory), and
//! found objects' reports and evidence (`evidence`); and a real PTZ
//! camera as a sensing backend (`ptz_camera`: its head over VISCA, its
//! picture from a stream), with a real RFID reader over LLRP if it has one
//! (`rfid_reader`); and any ROS 2 mobile robot as body and eyes
//! (`ros2_robot`: velocity commands, odometry and its camera over the
//! zenoh-bridge-ros2dds keys, with its e-stop and silence stops), its
//! messages CDR-encoded as ROS 2 does (`ros2_msgs`).
//!
//! [`Backend`]: homeseek_vision::backend::Backend
//! [`AgentCaps`]: homeseek_keyexprs::agents::AgentCaps
//! [`SearchRequest`]: homeseek_keyexprs::agents::SearchRequest
//! [`SearchProgress`]: homeseek_keyexprs::agents::SearchProgress
//! [`SearchCancel`]: homeseek_keyexprs::agents::SearchCancel
//! [`ObjectEvent`]: homeseek_keyexprs::ObjectEvent

#![warn(missing_docs)]

mod config;
mod control;
mod dump;
mod evidence;
pub mod learned;
mod node;
mod offer;
pub mod ptz_camera;
mod request;
pub mod rfid_reader;
pub mod ros2_msgs;
pub mod ros2_robot;
mod run;
mod team;

pub use config::{AgentConfig, AgentNodeError};
pub use dump::BeliefDump;
pub use evidence::EVIDENCE_RING;
pub use node::{start, AgentNode};
pub use team::report as look_report;

/// Where the agent is (defined in `homeseek-search`, beside the agent files).
pub use homeseek_search::agent::Pose;
