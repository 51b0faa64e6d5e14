//! The homeseek key-expression space and wire contract.
//!
//! This crate has no I/O and no runtime: it declares every key expression once
//! ([`keys`]), the validated names that appear in them ([`ids`]), and the CBOR
//! wire messages ([`wire`], [`agents`] for active search, [`edge`] for a
//! sensor edge's status, [`cloud`] for the cloud tier's services): serde-derived structs with a validation pass each,
//! read and written by one codec. The contract for clients in other
//! languages is in `WIRE.md` beside this crate. The typed zenoh layer
//! lives in `homeseek-zenoh`, so that depending on the messages never drags in
//! a runtime.

#![warn(missing_docs)]

pub mod agents;
pub mod clock;
pub mod cloud;
mod codec;
pub mod edge;
mod error;
pub mod ids;
pub mod jpeg;
pub mod keys;
pub mod params;
pub mod team;
pub mod wire;

pub use clock::{Clock, ManualClock, SystemClock};
pub use ids::{Id, IdError, Tag};
pub use keys::KeyError;
pub use wire::{
    CloudSighting, CropsKept, DecodeCtx, Decoded, EdgeFeedback, EdgeFeedbackAck, ErrorReply,
    EventKind, Feedback, FeedbackAck, History, Location, Message, ObjectEvent, Reject, Roo,
    Sighting, Source, StoreAck, StoreStats, TagEdit, TagEditOp, TagEdited, TagScore, TakenSince,
    Verdict, WireError, MAX_PLACE_BYTES, WIRE_VERSION,
};
