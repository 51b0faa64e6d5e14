//! homeseek's deployment plan, pure: the homes of one cloud host, each
//! home's devices and family members ([`model`]), the private CA and the
//! certificates it signs ([`pki`]), and the router and device
//! configurations generated from the plan ([`render`]), so that each home's
//! access control names that home (zenoh matches certificate CNs exactly and
//! reads its rules only when a router starts).
//!
//! No I/O: `homeseek deploy` reads and writes the files, and restarts
//! nothing itself; it prints what to copy where.

pub mod model;
pub mod pki;
pub mod render;

pub use model::{
    device_cn, member_cn, Cloud, Deployment, Device, Home, Member, PlanError, Revoked, Role,
    TlsPaths, CLOUD_CN, VERSION,
};
pub use pki::{Ca, Issued, PkiError, Usage};
