//! The wire messages: CBOR maps with text keys, schema version `v`.
//!
//! Every decoder validates every field and rejects with a [`WireError`] that
//! names the field and says what was wrong; unknown fields are ignored and
//! reported in [`Decoded::unknown_fields`] so the receiver can count them.
//! See `WIRE.md` beside this crate for the contract in language-neutral terms.

use std::collections::BTreeMap;
use std::fmt;

use ciborium::value::Value;
use thiserror::Error;

use crate::cbor::{self, arr, b, f, opt_pos, t, u, Codec, MapBuilder, MapReader};
use crate::ids::{Id, Tag};

/// The schema version every message carries in `v`.
pub const WIRE_VERSION: u32 = 1;
/// Largest input payload (events, feedback) a receiver accepts, in bytes.
pub const MAX_PAYLOAD_BYTES: usize = 64 * 1024;
/// Largest reply (a History of 1000 events, say) a client accepts, in bytes.
pub const MAX_REPLY_BYTES: usize = 16 * 1024 * 1024;
/// Most sightings merged into one event; further reports start a new event.
pub const MAX_SIGHTINGS_PER_EVENT: usize = 32;
/// How far in the future a stamp may lie before it is rejected.
pub const FUTURE_TOLERANCE_NS: u64 = 300 * 1_000_000_000;
/// Largest number of tags one event may carry.
pub const MAX_TAGS: usize = 32;
/// Most entries in one CBOR map of a message (its fields, known and
/// unknown); a larger map is rejected (`bad_field`) before it is read.
pub const MAX_MAP_ENTRIES: usize = 256;
/// Most distinct hard labels (`label` feedback) one global event keeps; a
/// further label is refused (`too_many_labels`), the ones it has are kept.
pub const MAX_LABELS_PER_EVENT: usize = 64;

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
    fn new(kind: Reject, detail: impl Into<String>) -> Self {
        Self {
            kind,
            field: None,
            detail: detail.into(),
        }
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
    pub(crate) fn check_stamp(&self, field: &str, stamp_ns: u64) -> Result<(), WireError> {
        if let Some(now) = self.now_ns {
            if stamp_ns > now.saturating_add(FUTURE_TOLERANCE_NS) {
                return Err(WireError {
                    kind: Reject::FutureStamp,
                    field: Some(field.to_owned()),
                    detail: format!(
                        "is {:.1} s ahead of the receiver's clock (at most {} s allowed)",
                        (stamp_ns - now) as f64 / 1e9,
                        FUTURE_TOLERANCE_NS / 1_000_000_000
                    ),
                });
            }
        }
        Ok(())
    }
}

/// A decoded message and the unknown fields it carried.
#[derive(Debug, Clone, PartialEq)]
pub struct Decoded<T> {
    /// The message.
    pub msg: T,
    /// Dotted paths of fields this version does not know (ignored).
    pub unknown_fields: Vec<String>,
}

/// A wire message (sealed: the messages are the ones of this crate).
pub trait Message: Codec {
    /// The message's name in the contract.
    const NAME: &'static str;
    /// Encodes to CBOR.
    fn encode(&self) -> Vec<u8> {
        cbor::encode(&self.to_value())
    }
    /// Decodes and validates an input (at most [`MAX_PAYLOAD_BYTES`]).
    fn decode(bytes: &[u8], ctx: &DecodeCtx) -> Result<Decoded<Self>, WireError> {
        Self::decode_limited(bytes, ctx, MAX_PAYLOAD_BYTES)
    }
    /// Decodes and validates a reply (at most [`MAX_REPLY_BYTES`]).
    fn decode_reply(bytes: &[u8], ctx: &DecodeCtx) -> Result<Decoded<Self>, WireError> {
        Self::decode_limited(bytes, ctx, MAX_REPLY_BYTES)
    }
    /// Decodes and validates a payload of at most `max_bytes`.
    fn decode_limited(
        bytes: &[u8],
        ctx: &DecodeCtx,
        max_bytes: usize,
    ) -> Result<Decoded<Self>, WireError> {
        if bytes.len() > max_bytes {
            return Err(WireError::new(
                Reject::Oversize,
                format!("{} bytes, at most {max_bytes}", bytes.len()),
            ));
        }
        let value: Value = ciborium::from_reader(bytes)
            .map_err(|e| WireError::new(Reject::Cbor, format!("not CBOR: {e}")))?;
        let mut map = MapReader::new("", value)?;
        check_version(&mut map)?;
        let msg = Self::from_map(&mut map, ctx)?;
        Ok(Decoded {
            msg,
            unknown_fields: map.finish(),
        })
    }
}

fn check_version(map: &mut MapReader) -> Result<(), WireError> {
    let v = map.take("v").ok_or(WireError {
        kind: Reject::Version,
        field: Some("v".into()),
        detail: "is required".into(),
    })?;
    let v = cbor::as_u32("v", v).map_err(|e| WireError {
        kind: Reject::Version,
        ..e
    })?;
    if v != WIRE_VERSION {
        return Err(WireError {
            kind: Reject::Version,
            field: Some("v".into()),
            detail: format!("is {v}; this receiver speaks version {WIRE_VERSION}"),
        });
    }
    Ok(())
}

pub(crate) fn nested<T>(
    parent: &mut MapReader,
    path: String,
    v: Value,
    read: impl FnOnce(&mut MapReader) -> Result<T, WireError>,
) -> Result<T, WireError> {
    let mut m = MapReader::new(&path, v)?;
    let out = read(&mut m)?;
    parent.absorb(m);
    Ok(out)
}

/// Placed or taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EventKind {
    /// An object was put down and left (the default).
    Placed,
    /// An object was taken away.
    Taken,
}

impl EventKind {
    /// As on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            EventKind::Placed => "placed",
            EventKind::Taken => "taken",
        }
    }
    fn read(map: &mut MapReader, name: &str) -> Result<Self, WireError> {
        match map.opt_text(name)?.as_deref() {
            None | Some("placed") => Ok(EventKind::Placed),
            Some("taken") => Ok(EventKind::Taken),
            Some(other) => Err(cbor::bad(
                &map.field(name),
                format!("is `{other}`; expected `placed` or `taken`"),
            )),
        }
    }
}

/// Where a location came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Source {
    /// Passive tracking by sensor edges (Tier 1).
    Tracking,
    /// An active search (Tier 2 and up).
    Search,
}

impl Source {
    /// As on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            Source::Tracking => "tracking",
            Source::Search => "search",
        }
    }
    fn read(map: &mut MapReader, name: &str, required: bool) -> Result<Self, WireError> {
        let s = if required {
            Some(map.text(name)?)
        } else {
            map.opt_text(name)?
        };
        match s.as_deref() {
            None | Some("tracking") => Ok(Source::Tracking),
            Some("search") => Ok(Source::Search),
            Some(other) => Err(cbor::bad(
                &map.field(name),
                format!("is `{other}`; expected `tracking` or `search`"),
            )),
        }
    }
}

/// A tag with the recogniser's score.
#[derive(Debug, Clone, PartialEq)]
pub struct TagScore {
    /// The class.
    pub tag: Tag,
    /// Similarity score (Algorithm 1), finite and not negative.
    pub score: f64,
}

/// A region of object, in pixels of the node's high-resolution image.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Roo {
    /// Left, px.
    pub x: u32,
    /// Top, px.
    pub y: u32,
    /// Width, px (at least 1).
    pub w: u32,
    /// Height, px (at least 1).
    pub h: u32,
}

/// One node's report of an event: `(node, local_id)`.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Sighting {
    /// The reporting node.
    pub node: Id,
    /// The node's id of the event.
    pub local_id: u64,
}

impl Sighting {
    pub(crate) fn to_value(&self) -> Value {
        MapBuilder::new()
            .put("node", t(self.node.as_str()))
            .put("local_id", u(self.local_id))
            .build()
    }
    pub(crate) fn read(parent: &mut MapReader, path: String, v: Value) -> Result<Self, WireError> {
        nested(parent, path, v, |m| {
            Ok(Sighting {
                node: m.id("node")?,
                local_id: m.u64("local_id")?,
            })
        })
    }
}

/// `homeseek/<home>/edge/<node>/event`: an edge node saw an object placed or taken.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectEvent {
    /// The reporting node (must equal the key's `<node>`).
    pub node: Id,
    /// Unique per node.
    pub local_id: u64,
    /// Placed (default) or taken.
    pub kind: EventKind,
    /// UNIX time in ns, the node's clock.
    pub stamp_ns: u64,
    /// Recognised tags with scores; at least one.
    pub tags: Vec<TagScore>,
    /// Region in the node's high-resolution image.
    pub roo: Roo,
    /// Position in the home frame, metres.
    pub position_m: Option<[f64; 3]>,
    /// Tracking (default) or search.
    pub source: Source,
    /// For a `taken` event: the `local_id` of this node's placement it undoes.
    pub placed_local_id: Option<u64>,
}

impl Message for ObjectEvent {
    const NAME: &'static str = "ObjectEvent";
}

impl Codec for ObjectEvent {
    fn to_value(&self) -> Value {
        MapBuilder::new()
            .put("v", u(WIRE_VERSION.into()))
            .put("node", t(self.node.as_str()))
            .put("local_id", u(self.local_id))
            .put("kind", t(self.kind.as_str()))
            .put("stamp_ns", u(self.stamp_ns))
            .put(
                "tags",
                arr(&self.tags, |ts| {
                    MapBuilder::new()
                        .put("tag", t(ts.tag.as_str()))
                        .put("score", f(ts.score))
                        .build()
                }),
            )
            .put(
                "roo",
                MapBuilder::new()
                    .put("x", u(self.roo.x.into()))
                    .put("y", u(self.roo.y.into()))
                    .put("w", u(self.roo.w.into()))
                    .put("h", u(self.roo.h.into()))
                    .build(),
            )
            .put("position_m", opt_pos(&self.position_m))
            .put("source", t(self.source.as_str()))
            .opt("placed_local_id", self.placed_local_id.map(u))
            .build()
    }

    fn from_map(m: &mut MapReader, ctx: &DecodeCtx) -> Result<Self, WireError> {
        let node = m.id("node")?;
        let local_id = m.u64("local_id")?;
        let kind = EventKind::read(m, "kind")?;
        let stamp_ns = m.u64("stamp_ns")?;
        ctx.check_stamp("stamp_ns", stamp_ns)?;
        let raw_tags = m.array("tags")?;
        if raw_tags.is_empty() {
            return Err(WireError {
                kind: Reject::EmptyTags,
                field: Some("tags".into()),
                detail: "is empty; an event needs at least one tag".into(),
            });
        }
        if raw_tags.len() > MAX_TAGS {
            return Err(cbor::bad(
                "tags",
                format!("has {} entries, at most {MAX_TAGS}", raw_tags.len()),
            ));
        }
        let mut tags: Vec<TagScore> = Vec::with_capacity(raw_tags.len());
        for (i, v) in raw_tags.into_iter().enumerate() {
            let path = format!("tags[{i}]");
            let ts = nested(m, path.clone(), v, |tm| {
                let tag = tm.tag("tag")?;
                let score = match tm.take("score") {
                    Some(v) => cbor::as_f64(&tm.field("score"), v)?,
                    None => return Err(cbor::bad(&tm.field("score"), "is required")),
                };
                if score < 0.0 {
                    return Err(cbor::bad(
                        &tm.field("score"),
                        format!("{score} is negative"),
                    ));
                }
                Ok(TagScore { tag, score })
            })?;
            if tags.iter().any(|other| other.tag == ts.tag) {
                return Err(cbor::bad(&path, format!("repeats tag `{}`", ts.tag)));
            }
            tags.push(ts);
        }
        let roo_v = m.req("roo")?;
        let roo = nested(m, "roo".into(), roo_v, |r| {
            let mut px = |name: &str| {
                let field = r.field(name);
                r.req(name).and_then(|v| cbor::as_u32(&field, v))
            };
            let roo = Roo {
                x: px("x")?,
                y: px("y")?,
                w: px("w")?,
                h: px("h")?,
            };
            if roo.w == 0 || roo.h == 0 {
                return Err(cbor::bad("roo", "has zero width or height"));
            }
            Ok(roo)
        })?;
        let position_m = m.opt_position("position_m")?;
        let source = Source::read(m, "source", false)?;
        let placed_local_id = m.opt_u64("placed_local_id")?;
        Ok(ObjectEvent {
            node,
            local_id,
            kind,
            stamp_ns,
            tags,
            roo,
            position_m,
            source,
            placed_local_id,
        })
    }
}

/// `homeseek/<home>/objects/<tag>`: where the store last knew the tag to be.
#[derive(Debug, Clone, PartialEq)]
pub struct Location {
    /// The tag asked for.
    pub tag: Tag,
    /// The store's global event id.
    pub event_id: u64,
    /// Mean of the sightings' stamps, UNIX ns.
    pub stamp_ns: u64,
    /// Mean of the sightings' positions, home frame, metres.
    pub position_m: Option<[f64; 3]>,
    /// Tags of the event: the intersection of its sightings' tags, plus user labels.
    pub tags: Vec<Tag>,
    /// Every `(node, local_id)` merged into the event.
    pub sightings: Vec<Sighting>,
    /// Tracking or search.
    pub source: Source,
    /// Placed or taken (history only holds `taken`).
    pub kind: EventKind,
    /// The store's HLC reception time of the first sighting, UNIX ns.
    pub received_ns: u64,
    /// The user confirmed this sighting for this tag.
    pub confirmed: bool,
    /// The user marked this sighting invalid for this tag (history with `include_invalid`).
    pub invalid: bool,
    /// When a `taken` event retired this location, its stamp.
    pub retired_ns: Option<u64>,
}

impl Message for Location {
    const NAME: &'static str = "Location";
}

impl Codec for Location {
    fn to_value(&self) -> Value {
        MapBuilder::new()
            .put("v", u(WIRE_VERSION.into()))
            .put("tag", t(self.tag.as_str()))
            .put("event_id", u(self.event_id))
            .put("stamp_ns", u(self.stamp_ns))
            .put("position_m", opt_pos(&self.position_m))
            .put("tags", arr(&self.tags, |x| t(x.as_str())))
            .put("sightings", arr(&self.sightings, Sighting::to_value))
            .put("source", t(self.source.as_str()))
            .put("kind", t(self.kind.as_str()))
            .put("received_ns", u(self.received_ns))
            .put("confirmed", b(self.confirmed))
            .put("invalid", b(self.invalid))
            .opt("retired_ns", self.retired_ns.map(u))
            .build()
    }
    fn from_map(m: &mut MapReader, _ctx: &DecodeCtx) -> Result<Self, WireError> {
        let tag = m.tag("tag")?;
        let event_id = m.u64("event_id")?;
        let stamp_ns = m.u64("stamp_ns")?;
        let position_m = m.opt_position("position_m")?;
        let mut tags = Vec::new();
        for (i, v) in m.array("tags")?.into_iter().enumerate() {
            let field = format!("tags[{i}]");
            tags.push(cbor::as_tag(&field, &cbor::as_text(&field, v)?)?);
        }
        let mut sightings = Vec::new();
        for (i, v) in m.array("sightings")?.into_iter().enumerate() {
            sightings.push(Sighting::read(m, format!("sightings[{i}]"), v)?);
        }
        let source = Source::read(m, "source", true)?;
        let kind = EventKind::read(m, "kind")?;
        Ok(Location {
            tag,
            event_id,
            stamp_ns,
            position_m,
            tags,
            sightings,
            source,
            kind,
            received_ns: m.opt_u64("received_ns")?.unwrap_or(0),
            confirmed: m.opt_bool("confirmed")?.unwrap_or(false),
            invalid: m.opt_bool("invalid")?.unwrap_or(false),
            retired_ns: m.opt_u64("retired_ns")?,
        })
    }
}

/// `homeseek/<home>/objects/<tag>/history`: past sightings, newest first, in one reply.
#[derive(Debug, Clone, PartialEq)]
pub struct History {
    /// The tag asked for.
    pub tag: Tag,
    /// Newest first.
    pub events: Vec<Location>,
    /// More matched than `limit` allowed.
    pub more: bool,
}

impl Message for History {
    const NAME: &'static str = "History";
}

impl Codec for History {
    fn to_value(&self) -> Value {
        MapBuilder::new()
            .put("v", u(WIRE_VERSION.into()))
            .put("tag", t(self.tag.as_str()))
            .put(
                "events",
                Value::Array(self.events.iter().map(Location::to_value).collect()),
            )
            .put("more", b(self.more))
            .build()
    }
    fn from_map(m: &mut MapReader, ctx: &DecodeCtx) -> Result<Self, WireError> {
        let tag = m.tag("tag")?;
        let mut events = Vec::new();
        for (i, v) in m.array("events")?.into_iter().enumerate() {
            let loc = nested(m, format!("events[{i}]"), v, |em| {
                check_version(em)?;
                Location::from_map(em, ctx)
            })?;
            events.push(loc);
        }
        let more = m.opt_bool("more")?.unwrap_or(false);
        Ok(History { tag, events, more })
    }
}

/// What the user says of a sighting.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Verdict {
    /// The crop shows the tagged object.
    Valid,
    /// It does not: hide it for this tag.
    Invalid,
    /// A hard label (`label` field).
    Label,
    /// Two crops show the same object (must-link).
    Same,
    /// Two crops show different objects (cannot-link).
    Different,
}

impl Verdict {
    /// As on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            Verdict::Valid => "valid",
            Verdict::Invalid => "invalid",
            Verdict::Label => "label",
            Verdict::Same => "same",
            Verdict::Different => "different",
        }
    }
    fn read(m: &mut MapReader) -> Result<Self, WireError> {
        match m.text("verdict")?.as_str() {
            "valid" => Ok(Verdict::Valid),
            "invalid" => Ok(Verdict::Invalid),
            "label" => Ok(Verdict::Label),
            "same" => Ok(Verdict::Same),
            "different" => Ok(Verdict::Different),
            other => Err(cbor::bad(
                "verdict",
                format!("is `{other}`; expected valid, invalid, label, same or different"),
            )),
        }
    }
    /// Whether it relates two events.
    pub fn is_pair(self) -> bool {
        matches!(self, Verdict::Same | Verdict::Different)
    }
}

/// `homeseek/<home>/objects/<tag>/feedback`: the user's verdict on a sighting.
#[derive(Debug, Clone, PartialEq)]
pub struct Feedback {
    /// The store's id of the event (as the user was shown it).
    pub event_id: u64,
    /// One `(node, local_id)` of that event; resolves the event in any store.
    pub sighting: Sighting,
    /// The verdict.
    pub verdict: Verdict,
    /// With `label`: the hard label.
    pub label: Option<Tag>,
    /// With `same` / `different`: the other event.
    pub other_event_id: Option<u64>,
    /// With `same` / `different`: one sighting of the other event.
    pub other_sighting: Option<Sighting>,
    /// When the user said it, UNIX ns; the store fills it in when absent.
    pub stamp_ns: Option<u64>,
}

impl Message for Feedback {
    const NAME: &'static str = "Feedback";
}

impl Codec for Feedback {
    fn to_value(&self) -> Value {
        MapBuilder::new()
            .put("v", u(WIRE_VERSION.into()))
            .put("event_id", u(self.event_id))
            .put("sighting", self.sighting.to_value())
            .put("verdict", t(self.verdict.as_str()))
            .opt("label", self.label.as_ref().map(|l| t(l.as_str())))
            .opt("other_event_id", self.other_event_id.map(u))
            .opt(
                "other_sighting",
                self.other_sighting.as_ref().map(Sighting::to_value),
            )
            .opt("stamp_ns", self.stamp_ns.map(u))
            .build()
    }
    fn from_map(m: &mut MapReader, ctx: &DecodeCtx) -> Result<Self, WireError> {
        let event_id = m.u64("event_id")?;
        let sv = m.req("sighting")?;
        let sighting = Sighting::read(m, "sighting".into(), sv)?;
        let verdict = Verdict::read(m)?;
        let label = m.opt_tag("label")?;
        let other_event_id = m.opt_u64("other_event_id")?;
        let other_sighting = match m.take("other_sighting") {
            Some(v) => Some(Sighting::read(m, "other_sighting".into(), v)?),
            None => None,
        };
        let stamp_ns = m.opt_u64("stamp_ns")?;
        if let Some(s) = stamp_ns {
            ctx.check_stamp("stamp_ns", s)?;
        }
        match (verdict, &label) {
            (Verdict::Label, None) => {
                return Err(WireError {
                    kind: Reject::MissingField,
                    field: Some("label".into()),
                    detail: "is required with verdict `label`".into(),
                })
            }
            (v, Some(_)) if v != Verdict::Label => {
                return Err(cbor::bad("label", "is only allowed with verdict `label`"))
            }
            _ => {}
        }
        if verdict.is_pair() && other_event_id.is_none() && other_sighting.is_none() {
            return Err(WireError {
                kind: Reject::MissingField,
                field: Some("other_event_id".into()),
                detail: "is required with verdicts `same` and `different`".into(),
            });
        }
        if !verdict.is_pair() && (other_event_id.is_some() || other_sighting.is_some()) {
            return Err(cbor::bad(
                "other_event_id",
                "is only allowed with verdicts `same` and `different`",
            ));
        }
        Ok(Feedback {
            event_id,
            sighting,
            verdict,
            label,
            other_event_id,
            other_sighting,
            stamp_ns,
        })
    }
}

/// The reply to feedback sent as a `get`: it is durably written.
#[derive(Debug, Clone, PartialEq)]
pub struct FeedbackAck {
    /// The tag of the key.
    pub tag: Tag,
    /// The event the feedback resolved to in this store.
    pub event_id: u64,
    /// The verdict recorded.
    pub verdict: Verdict,
    /// The stamp recorded (the sender's or the store's).
    pub stamp_ns: u64,
    /// This exact feedback was already recorded; nothing changed.
    pub duplicate: bool,
}

impl Message for FeedbackAck {
    const NAME: &'static str = "FeedbackAck";
}

impl Codec for FeedbackAck {
    fn to_value(&self) -> Value {
        MapBuilder::new()
            .put("v", u(WIRE_VERSION.into()))
            .put("tag", t(self.tag.as_str()))
            .put("event_id", u(self.event_id))
            .put("verdict", t(self.verdict.as_str()))
            .put("stamp_ns", u(self.stamp_ns))
            .put("duplicate", b(self.duplicate))
            .build()
    }
    fn from_map(m: &mut MapReader, _ctx: &DecodeCtx) -> Result<Self, WireError> {
        Ok(FeedbackAck {
            tag: m.tag("tag")?,
            event_id: m.u64("event_id")?,
            verdict: Verdict::read(m)?,
            stamp_ns: m.u64("stamp_ns")?,
            duplicate: m.opt_bool("duplicate")?.unwrap_or(false),
        })
    }
}

/// `homeseek/<home>/edge/<node>/feedback`: the store forwards a user's verdict
/// to a node that reported the event, so it can refine its recogniser.
#[derive(Debug, Clone, PartialEq)]
pub struct EdgeFeedback {
    /// The tag the user was asked about.
    pub tag: Tag,
    /// The store's event id.
    pub event_id: u64,
    /// This node's `local_id`s of the event.
    pub local_ids: Vec<u64>,
    /// The verdict.
    pub verdict: Verdict,
    /// With `label`.
    pub label: Option<Tag>,
    /// With `same` / `different`: the other event.
    pub other_event_id: Option<u64>,
    /// With `same` / `different`: every sighting of the other event.
    pub other_sightings: Vec<Sighting>,
    /// When the user said it, UNIX ns.
    pub stamp_ns: u64,
    /// The store's outbox id of this forward: the node acknowledges it
    /// with an EdgeFeedbackAck (absent from stores that predate acks).
    pub forward_id: Option<u64>,
}

impl Message for EdgeFeedback {
    const NAME: &'static str = "EdgeFeedback";
}

impl Codec for EdgeFeedback {
    fn to_value(&self) -> Value {
        MapBuilder::new()
            .put("v", u(WIRE_VERSION.into()))
            .put("tag", t(self.tag.as_str()))
            .put("event_id", u(self.event_id))
            .put("local_ids", arr(&self.local_ids, |x| u(*x)))
            .put("verdict", t(self.verdict.as_str()))
            .opt("label", self.label.as_ref().map(|l| t(l.as_str())))
            .opt("other_event_id", self.other_event_id.map(u))
            .put(
                "other_sightings",
                arr(&self.other_sightings, Sighting::to_value),
            )
            .put("stamp_ns", u(self.stamp_ns))
            .opt("forward_id", self.forward_id.map(u))
            .build()
    }
    fn from_map(m: &mut MapReader, _ctx: &DecodeCtx) -> Result<Self, WireError> {
        let tag = m.tag("tag")?;
        let event_id = m.u64("event_id")?;
        let mut local_ids = Vec::new();
        for (i, v) in m.array("local_ids")?.into_iter().enumerate() {
            local_ids.push(cbor::as_u64(&format!("local_ids[{i}]"), v)?);
        }
        let verdict = Verdict::read(m)?;
        let label = m.opt_tag("label")?;
        let other_event_id = m.opt_u64("other_event_id")?;
        let mut other_sightings = Vec::new();
        for (i, v) in m.opt_array("other_sightings")?.into_iter().enumerate() {
            other_sightings.push(Sighting::read(m, format!("other_sightings[{i}]"), v)?);
        }
        Ok(EdgeFeedback {
            tag,
            event_id,
            local_ids,
            verdict,
            label,
            other_event_id,
            other_sightings,
            stamp_ns: m.u64("stamp_ns")?,
            forward_id: m.opt_u64("forward_id")?,
        })
    }
}

/// The payload of every `reply_err`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ErrorReply {
    /// A stable code: `unknown_tag`, `no_location`, `bad_parameter`, `bad_payload`,
    /// `unknown_event`, `tag_not_on_event`, `bad_key`, `internal`, `unavailable`.
    pub error: String,
    /// The query parameter that was wrong, where one was.
    pub param: Option<String>,
    /// What was wrong, for people.
    pub reason: String,
}

impl Message for ErrorReply {
    const NAME: &'static str = "ErrorReply";
}

impl Codec for ErrorReply {
    fn to_value(&self) -> Value {
        MapBuilder::new()
            .put("v", u(WIRE_VERSION.into()))
            .put("error", t(&self.error))
            .opt("param", self.param.as_deref().map(t))
            .put("reason", t(&self.reason))
            .build()
    }
    fn from_map(m: &mut MapReader, _ctx: &DecodeCtx) -> Result<Self, WireError> {
        Ok(ErrorReply {
            error: m.text("error")?,
            param: m.opt_text("param")?,
            reason: m.text("reason")?,
        })
    }
}

impl fmt::Display for ErrorReply {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.param {
            Some(p) => write!(f, "{} (parameter `{p}`): {}", self.error, self.reason),
            None => write!(f, "{}: {}", self.error, self.reason),
        }
    }
}

/// `homeseek/<home>/store/stats`: the store's counters.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct StoreStats {
    /// Sightings stored (every accepted `(node, local_id)`).
    pub events: u64,
    /// Global events after merging.
    pub global_events: u64,
    /// Distinct tags.
    pub tags: u64,
    /// Sightings that joined an existing global event.
    pub merges: u64,
    /// Repeated `(node, local_id)` or repeated feedback, ignored.
    pub duplicates: u64,
    /// Feedback records stored.
    pub feedback: u64,
    /// Forwarded feedback waiting for its node to come back.
    pub pending_feedback: u64,
    /// Inputs whose unknown fields were ignored.
    pub unknown_fields: u64,
    /// Rejected inputs by reason.
    pub rejected: BTreeMap<String, u64>,
    /// Valid inputs the store could not take, by reason (`queue_full`: its
    /// ingest queue was full, as while it cannot write). A node re-sends
    /// the events it has no StoreAck for.
    pub shed: BTreeMap<String, u64>,
    /// Why the store cannot write its database now (`None` while it can).
    pub write_error: Option<String>,
}

impl Message for StoreStats {
    const NAME: &'static str = "StoreStats";
}

impl Codec for StoreStats {
    fn to_value(&self) -> Value {
        MapBuilder::new()
            .put("v", u(WIRE_VERSION.into()))
            .put("events", u(self.events))
            .put("global_events", u(self.global_events))
            .put("tags", u(self.tags))
            .put("merges", u(self.merges))
            .put("duplicates", u(self.duplicates))
            .put("feedback", u(self.feedback))
            .put("pending_feedback", u(self.pending_feedback))
            .put("unknown_fields", u(self.unknown_fields))
            .put(
                "rejected",
                Value::Map(self.rejected.iter().map(|(k, v)| (t(k), u(*v))).collect()),
            )
            .put(
                "shed",
                Value::Map(self.shed.iter().map(|(k, v)| (t(k), u(*v))).collect()),
            )
            .opt("write_error", self.write_error.as_deref().map(t))
            .build()
    }
    fn from_map(m: &mut MapReader, _ctx: &DecodeCtx) -> Result<Self, WireError> {
        let mut s = StoreStats {
            events: m.u64("events")?,
            global_events: m.u64("global_events")?,
            tags: m.u64("tags")?,
            merges: m.u64("merges")?,
            duplicates: m.u64("duplicates")?,
            feedback: m.u64("feedback")?,
            pending_feedback: m.u64("pending_feedback")?,
            unknown_fields: m.u64("unknown_fields")?,
            rejected: BTreeMap::new(),
            shed: BTreeMap::new(),
            write_error: None,
        };
        if let Some(Value::Map(items)) = m.take("rejected") {
            for (k, v) in items {
                let k = cbor::as_text("rejected", k)?;
                let n = cbor::as_u64(&format!("rejected.{k}"), v)?;
                s.rejected.insert(k, n);
            }
        }
        if let Some(Value::Map(items)) = m.take("shed") {
            for (k, v) in items {
                let k = cbor::as_text("shed", k)?;
                let n = cbor::as_u64(&format!("shed.{k}"), v)?;
                s.shed.insert(k, n);
            }
        }
        s.write_error = m.opt_text("write_error")?;
        Ok(s)
    }
}

/// Most `local_id`s one StoreAck carries (one ingest batch).
pub const MAX_ACK_IDS: usize = 4096;

/// `homeseek/<home>/store/ack/<node>`: the store has durably committed these
/// events of `node` (new or already known), so the node may forget them.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StoreAck {
    /// The node whose events these are.
    pub node: Id,
    /// Its `local_id`s, committed; 1 to [`MAX_ACK_IDS`].
    pub local_ids: Vec<u64>,
    /// When the store committed them, UNIX ns (its HLC).
    pub stamp_ns: u64,
}

impl Message for StoreAck {
    const NAME: &'static str = "StoreAck";
}

impl Codec for StoreAck {
    fn to_value(&self) -> Value {
        MapBuilder::new()
            .put("v", u(WIRE_VERSION.into()))
            .put("node", t(self.node.as_str()))
            .put("local_ids", arr(&self.local_ids, |x| u(*x)))
            .put("stamp_ns", u(self.stamp_ns))
            .build()
    }
    fn from_map(m: &mut MapReader, _ctx: &DecodeCtx) -> Result<Self, WireError> {
        let node = m.id("node")?;
        let items = m.array("local_ids")?;
        if items.is_empty() || items.len() > MAX_ACK_IDS {
            return Err(WireError {
                kind: Reject::BadField,
                field: Some(m.field("local_ids")),
                detail: format!("{} entries; give 1 to {MAX_ACK_IDS}", items.len()),
            });
        }
        let mut local_ids = Vec::with_capacity(items.len());
        for (i, v) in items.into_iter().enumerate() {
            local_ids.push(cbor::as_u64(&format!("local_ids[{i}]"), v)?);
        }
        // Informational only: an acknowledgement from a host whose clock
        // is off must still count (refusing it would re-send forever).
        let stamp_ns = m.u64("stamp_ns")?;
        Ok(StoreAck {
            node,
            local_ids,
            stamp_ns,
        })
    }
}

/// `homeseek/<home>/edge/<node>/feedback/ack`: a node has applied the
/// EdgeFeedback the store forwarded as `forward_id`; until this arrives the
/// store keeps the forward in its outbox and sends it again.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EdgeFeedbackAck {
    /// The node acknowledging (must equal the key's `<node>`).
    pub node: Id,
    /// The forwarded EdgeFeedback's `forward_id`.
    pub forward_id: u64,
    /// When the node applied it, UNIX ns.
    pub stamp_ns: u64,
}

impl Message for EdgeFeedbackAck {
    const NAME: &'static str = "EdgeFeedbackAck";
}

impl Codec for EdgeFeedbackAck {
    fn to_value(&self) -> Value {
        MapBuilder::new()
            .put("v", u(WIRE_VERSION.into()))
            .put("node", t(self.node.as_str()))
            .put("forward_id", u(self.forward_id))
            .put("stamp_ns", u(self.stamp_ns))
            .build()
    }
    fn from_map(m: &mut MapReader, _ctx: &DecodeCtx) -> Result<Self, WireError> {
        let node = m.id("node")?;
        let forward_id = m.u64("forward_id")?;
        // Informational only: an acknowledgement from a host whose clock
        // is off must still count (refusing it would re-send forever).
        let stamp_ns = m.u64("stamp_ns")?;
        Ok(EdgeFeedbackAck {
            node,
            forward_id,
            stamp_ns,
        })
    }
}
