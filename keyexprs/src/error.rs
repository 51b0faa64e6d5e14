//! Why a message is refused, what a decoder knows of its receiver, and the
//! limits WIRE.md sets for every message. Below the codec and every message
//! module, so that none of them needs another for these.

use std::fmt;

use thiserror::Error;

/// The schema version every message carries in `v`.
pub const WIRE_VERSION: u32 = 1;
/// Largest input payload (events, feedback) a receiver accepts, in bytes.
pub const MAX_PAYLOAD_BYTES: usize = 64 * 1024;
/// Largest reply (a History of 1000 events, say) a client accepts, in bytes.
pub const MAX_REPLY_BYTES: usize = 16 * 1024 * 1024;
/// How far in the future a stamp may lie before it is rejected.
pub const FUTURE_TOLERANCE_NS: u64 = 300 * 1_000_000_000;
/// Most entries in one CBOR map of a message (its fields, known and
/// unknown); a larger map is rejected (`bad_field`) before it is read.
pub const MAX_MAP_ENTRIES: usize = 256;

/// Why an input was rejected; the store counts rejections by this reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Reject {
    /// Payload larger than [`MAX_PAYLOAD_BYTES`].
    Oversize,
    /// Not well-formed CBOR.
    Cbor,
    /// CBOR, but not a map.
    NotMap,
    /// `v` missing or not [`WIRE_VERSION`].
    Version,
    /// A required field is absent.
    MissingField,
    /// A field has the wrong type or an impossible value.
    BadField,
    /// A NaN or infinite number.
    NonFinite,
    /// A stamp more than [`FUTURE_TOLERANCE_NS`] ahead of the receiver's clock.
    FutureStamp,
    /// A tag that is not `[a-z0-9_-]{1,64}`.
    BadTag,
    /// An event with no tags.
    EmptyTags,
    /// The payload names another node than its key.
    NodeMismatch,
    /// The key itself is malformed.
    BadKey,
}

impl Reject {
    /// Every reason, in a stable order.
    pub const ALL: [Reject; 12] = [
        Reject::Oversize,
        Reject::Cbor,
        Reject::NotMap,
        Reject::Version,
        Reject::MissingField,
        Reject::BadField,
        Reject::NonFinite,
        Reject::FutureStamp,
        Reject::BadTag,
        Reject::EmptyTags,
        Reject::NodeMismatch,
        Reject::BadKey,
    ];

    /// The reason as it appears in `store/stats`.
    pub fn as_str(self) -> &'static str {
        match self {
            Reject::Oversize => "oversize",
            Reject::Cbor => "cbor",
            Reject::NotMap => "not_map",
            Reject::Version => "version",
            Reject::MissingField => "missing_field",
            Reject::BadField => "bad_field",
            Reject::NonFinite => "non_finite",
            Reject::FutureStamp => "future_stamp",
            Reject::BadTag => "bad_tag",
            Reject::EmptyTags => "empty_tags",
            Reject::NodeMismatch => "node_mismatch",
            Reject::BadKey => "bad_key",
        }
    }
}

impl fmt::Display for Reject {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A message that could not be decoded.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub struct WireError {
    /// Why, as counted.
    pub kind: Reject,
    /// The field that was wrong (dotted path), where one was.
    pub field: Option<String>,
    /// What was wrong, for people.
    pub detail: String,
}

impl fmt::Display for WireError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.field {
            Some(field) => write!(f, "{}: field `{field}` {}", self.kind, self.detail),
            None => write!(f, "{}: {}", self.kind, self.detail),
        }
    }
}

impl WireError {
    /// An error of the whole payload.
    pub(crate) fn new(kind: Reject, detail: impl Into<String>) -> Self {
        Self {
            kind,
            field: None,
            detail: detail.into(),
        }
    }
    /// An error of the field at `path` (the whole payload when `path` is empty).
    pub(crate) fn at(kind: Reject, path: &str, detail: impl Into<String>) -> Self {
        Self {
            kind,
            field: (!path.is_empty()).then(|| path.to_owned()),
            detail: detail.into(),
        }
    }
    /// Names `path` as the field at fault, unless a deeper one is named already.
    pub(crate) fn within(mut self, path: &str) -> Self {
        if self.field.is_none() && !path.is_empty() {
            self.field = Some(path.to_owned());
        }
        self
    }
}

/// What a decoder needs to know of the receiver.
#[derive(Debug, Clone, Copy)]
pub struct DecodeCtx {
    /// The receiver's clock (UNIX ns), for the future-stamp rule; `None` skips it.
    pub now_ns: Option<u64>,
}

impl DecodeCtx {
    /// Checks stamps against `now_ns`.
    pub fn at(now_ns: u64) -> Self {
        Self {
            now_ns: Some(now_ns),
        }
    }
    /// Trusts stamps (replies from the store, records already validated).
    pub fn trusting() -> Self {
        Self { now_ns: None }
    }
    /// The future-stamp rule: `stamp_ns` at most [`FUTURE_TOLERANCE_NS`]
    /// ahead of the receiver's clock.
    pub(crate) fn check_stamp(&self, field: &str, stamp_ns: u64) -> Result<(), WireError> {
        match self.now_ns {
            Some(now) if stamp_ns > now.saturating_add(FUTURE_TOLERANCE_NS) => Err(WireError::at(
                Reject::FutureStamp,
                field,
                format!(
                    "is {:.1} s ahead of the receiver's clock (at most {} s allowed)",
                    (stamp_ns - now) as f64 / 1e9,
                    FUTURE_TOLERANCE_NS / 1_000_000_000
                ),
            )),
            _ => Ok(()),
        }
    }
}
