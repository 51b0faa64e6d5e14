//! The wire messages of the store: CBOR maps with text keys, schema version `v`.
//!
//! Every decoder validates every field and rejects with a [`WireError`] that
//! names the field and says what was wrong; unknown fields are ignored and
//! reported in [`Decoded::unknown_fields`] so the receiver can count them.
//! See `WIRE.md` beside this crate for the contract in language-neutral terms.

use std::collections::BTreeMap;
use std::fmt;

use serde::{Deserialize, Serialize};

use crate::codec::{self, bad, messages, or_default, present, Checks, Wire};
pub use crate::codec::{Decoded, Message};
pub use crate::error::{
    DecodeCtx, Reject, WireError, FUTURE_TOLERANCE_NS, MAX_MAP_ENTRIES, MAX_PAYLOAD_BYTES,
    MAX_REPLY_BYTES, WIRE_VERSION,
};
use crate::ids::{Id, Tag};

/// Most sightings merged into one event; further reports start a new event.
pub const MAX_SIGHTINGS_PER_EVENT: usize = 32;
/// Largest number of tags one event may carry.
pub const MAX_TAGS: usize = 32;
/// Most distinct hard labels (`label` feedback) one global event keeps; a
/// further label is refused (`too_many_labels`), the ones it has are kept.
pub const MAX_LABELS_PER_EVENT: usize = 64;
/// Most `local_id`s one StoreAck carries (one ingest batch).
pub const MAX_ACK_IDS: usize = 4096;

messages!(
    ObjectEvent,
    Location,
    History,
    Feedback,
    FeedbackAck,
    EdgeFeedback,
    ErrorReply,
    StoreStats,
    StoreAck,
    EdgeFeedbackAck,
    TagEdit,
    TagEdited,
    CropsKept,
    CloudSighting,
);

/// Placed or taken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// An object was put down and left (the default).
    #[default]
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
}

/// Where a location came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// Passive tracking by sensor edges (Tier 1; the default).
    #[default]
    Tracking,
    /// An active search (Tier 2 and up).
    Search,
    /// The cloud's recogniser named the tag from the sighting's crop: on a
    /// Location, the tag answered is the cloud's alone (no node's sightings
    /// of the event agree on it). Never the source of an ObjectEvent.
    Cloud,
}

impl Source {
    /// As on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            Source::Tracking => "tracking",
            Source::Search => "search",
            Source::Cloud => "cloud",
        }
    }
}

/// A tag with the recogniser's score.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TagScore {
    /// The class.
    pub tag: Tag,
    /// Similarity score (Algorithm 1), finite and not negative.
    #[serde(deserialize_with = "present")]
    pub score: f64,
}

/// Most pixels a crop may add around its region on each side (the node's
/// margin): a crop served for a sighting is at most `roo.w + 2 ×` this wide
/// and `roo.h + 2 ×` this high, and the gateway passes on nothing larger.
pub const MAX_CROP_MARGIN_PX: u32 = 32;

/// A region of object, in pixels of the node's high-resolution image.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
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
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Sighting {
    /// The reporting node.
    pub node: Id,
    /// The node's id of the event.
    pub local_id: u64,
}

/// `homeseek/<home>/edge/<node>/event`: an edge node saw an object placed or taken.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObjectEvent {
    /// The reporting node (must equal the key's `<node>`).
    pub node: Id,
    /// Unique per node.
    pub local_id: u64,
    /// Placed (default) or taken.
    #[serde(deserialize_with = "or_default")]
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
    #[serde(deserialize_with = "or_default")]
    pub source: Source,
    /// For a `taken` event: the `local_id` of this node's placement it undoes.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub placed_local_id: Option<u64>,
}

impl Wire for ObjectEvent {
    fn validate(&mut self, c: &mut Checks<'_>) -> Result<(), WireError> {
        c.stamp("stamp_ns", self.stamp_ns)?;
        tag_scores(&self.tags, "an event needs at least one tag")?;
        if self.roo.w == 0 || self.roo.h == 0 {
            return Err(bad("roo", "has zero width or height"));
        }
        if self.source == Source::Cloud {
            return Err(bad(
                "source",
                "is `cloud`; the cloud amends a node's sighting (CloudSighting), it reports none",
            ));
        }
        codec::position("position_m", self.position_m.as_ref())
    }
}

/// The store's record of a cloud answer: the cloud's recogniser named
/// `tags` from the crop of the sighting `(node, local_id)`. The store adds
/// them to the event holding that sighting (the merge rule in WIRE.md: a
/// cloud tag is unioned with the intersection of the nodes' tags, never
/// intersected away). Logged as the store logs sightings; a repeat for the
/// same sighting and worker changes nothing.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CloudSighting {
    /// The node whose sighting the cloud recognised.
    pub node: Id,
    /// Its id of the sighting.
    pub local_id: u64,
    /// The cloud worker that answered.
    pub worker: Id,
    /// The tags the cloud is sure of, with its score (verified SIFT
    /// matches); 1 to 32, distinct.
    pub tags: Vec<TagScore>,
    /// When the answer came, UNIX ns (the gateway's clock).
    pub stamp_ns: u64,
}

impl Wire for CloudSighting {
    fn validate(&mut self, c: &mut Checks<'_>) -> Result<(), WireError> {
        c.stamp("stamp_ns", self.stamp_ns)?;
        tag_scores(&self.tags, "the cloud amends a sighting only with a tag")
    }
}

/// The rules of a message's `tags`: 1 to [`MAX_TAGS`] distinct tags, no
/// score negative; `why` says why an empty list is refused.
fn tag_scores(tags: &[TagScore], why: &str) -> Result<(), WireError> {
    if tags.is_empty() {
        return Err(WireError::at(
            Reject::EmptyTags,
            "tags",
            format!("is empty; {why}"),
        ));
    }
    codec::at_most("tags", tags.len(), MAX_TAGS)?;
    for (i, ts) in tags.iter().enumerate() {
        if ts.score < 0.0 {
            let detail = format!("{} is negative", ts.score);
            return Err(bad(format!("tags[{i}].score"), detail));
        }
        if tags[..i].iter().any(|other| other.tag == ts.tag) {
            let detail = format!("repeats tag `{}`", ts.tag);
            return Err(bad(format!("tags[{i}]"), detail));
        }
    }
    Ok(())
}

/// `homeseek/<home>/objects/<tag>`: where the store last knew the tag to be.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    #[serde(deserialize_with = "or_default")]
    pub kind: EventKind,
    /// The store's HLC reception time of the first sighting, UNIX ns.
    #[serde(deserialize_with = "or_default")]
    pub received_ns: u64,
    /// The user confirmed this sighting for this tag.
    #[serde(deserialize_with = "or_default")]
    pub confirmed: bool,
    /// The user marked this sighting invalid for this tag (history with `include_invalid`).
    #[serde(deserialize_with = "or_default")]
    pub invalid: bool,
    /// When a `taken` event retired this location, its stamp.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub retired_ns: Option<u64>,
    /// Where `position_m` is, in words, from the home's map ("on top of the
    /// desk desk-2"), when the store has the map.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub place: Option<String>,
    /// On the answer of `objects/<tag>`: the newest `taken` sighting of this
    /// tag after this location, when there is one. The object may have
    /// moved since, so the answer is an old one, not a fact about now.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub taken_since: Option<TakenSince>,
}

/// A `taken` sighting newer than the answer it is attached to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TakenSince {
    /// The store's global event id of the take.
    pub event_id: u64,
    /// Its stamp, UNIX ns.
    pub stamp_ns: u64,
    /// The nodes that saw it taken.
    pub nodes: Vec<Id>,
    /// Where it was taken from, in words, when the store has the map.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub place: Option<String>,
}

/// Longest `place` of a Location, bytes.
pub const MAX_PLACE_BYTES: usize = 256;

impl Location {
    /// The checks of a Location whose fields are at `at` (a path prefix).
    fn check(&self, at: &str) -> Result<(), WireError> {
        codec::position(&format!("{at}position_m"), self.position_m.as_ref())?;
        if let Some(p) = &self.place {
            codec::short(&format!("{at}place"), p, MAX_PLACE_BYTES)?;
        }
        if let Some(t) = &self.taken_since {
            codec::at_most(
                &format!("{at}taken_since.nodes"),
                t.nodes.len(),
                MAX_SIGHTINGS_PER_EVENT,
            )?;
            if let Some(p) = &t.place {
                codec::short(&format!("{at}taken_since.place"), p, MAX_PLACE_BYTES)?;
            }
        }
        Ok(())
    }
}

impl Wire for Location {
    fn validate(&mut self, _c: &mut Checks<'_>) -> Result<(), WireError> {
        self.check("")
    }
}

/// `homeseek/<home>/objects/<tag>/history`: past sightings, newest first, in one reply.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct History {
    /// The tag asked for.
    pub tag: Tag,
    /// Newest first.
    #[serde(with = "codec::versioned")]
    pub events: Vec<Location>,
    /// More matched than `limit` allowed.
    #[serde(deserialize_with = "or_default")]
    pub more: bool,
}

impl Wire for History {
    fn validate(&mut self, _c: &mut Checks<'_>) -> Result<(), WireError> {
        let mut events = self.events.iter().enumerate();
        events.try_for_each(|(i, e)| e.check(&format!("events[{i}].")))
    }
}

/// What the user says of a sighting.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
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
    /// Whether it relates two events.
    pub fn is_pair(self) -> bool {
        matches!(self, Verdict::Same | Verdict::Different)
    }
}

/// `homeseek/<home>/objects/<tag>/feedback`: the user's verdict on a sighting.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Feedback {
    /// The store's id of the event (as the user was shown it).
    pub event_id: u64,
    /// One `(node, local_id)` of that event; resolves the event in any store.
    pub sighting: Sighting,
    /// The verdict.
    pub verdict: Verdict,
    /// With `label`: the hard label.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub label: Option<Tag>,
    /// With `same` / `different`: the other event.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub other_event_id: Option<u64>,
    /// With `same` / `different`: one sighting of the other event.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub other_sighting: Option<Sighting>,
    /// When the user said it, UNIX ns; the store fills it in when absent.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stamp_ns: Option<u64>,
}

impl Wire for Feedback {
    fn validate(&mut self, c: &mut Checks<'_>) -> Result<(), WireError> {
        if let Some(s) = self.stamp_ns {
            c.stamp("stamp_ns", s)?;
        }
        let label = self.verdict == Verdict::Label;
        if label && self.label.is_none() {
            return Err(WireError::at(
                Reject::MissingField,
                "label",
                "is required with verdict `label`",
            ));
        }
        if !label && self.label.is_some() {
            return Err(bad("label", "is only allowed with verdict `label`"));
        }
        let other = self.other_event_id.is_some() || self.other_sighting.is_some();
        if self.verdict.is_pair() && !other {
            return Err(WireError::at(
                Reject::MissingField,
                "other_event_id",
                "is required with verdicts `same` and `different`",
            ));
        }
        if !self.verdict.is_pair() && other {
            let detail = "is only allowed with verdicts `same` and `different`";
            return Err(bad("other_event_id", detail));
        }
        Ok(())
    }
}

/// The reply to feedback sent as a `get`: it is durably written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    #[serde(deserialize_with = "or_default")]
    pub duplicate: bool,
}

impl Wire for FeedbackAck {}

/// `homeseek/<home>/store/crops/<node>`: the gateway's reply to a node
/// shutting down cleanly, once it holds copies of the crops it answers with.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CropsKept {
    /// The node.
    pub node: Id,
    /// The `local_id`s whose crops the gateway now keeps (newly or already).
    pub local_ids: Vec<u64>,
}

impl Wire for CropsKept {
    fn validate(&mut self, _c: &mut Checks<'_>) -> Result<(), WireError> {
        codec::at_most("local_ids", self.local_ids.len(), MAX_ACK_IDS)
    }
}

/// What a [`TagEdit`] does to the store's tags.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TagEditOp {
    /// The store forgets the tag: no event answers for it any more (its
    /// sightings' other tags are kept); a later sighting of it is new.
    Forget,
    /// The tag is called `into` from now on, which the store does not know
    /// yet: every event, label and verdict moves, and later sightings
    /// reported with the old name are stored under the new one.
    Rename,
    /// As rename, into a tag the store already knows: both answer as one.
    Merge,
}

impl TagEditOp {
    /// As on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            TagEditOp::Forget => "forget",
            TagEditOp::Rename => "rename",
            TagEditOp::Merge => "merge",
        }
    }
}

/// `homeseek/<home>/store/tags` (get with payload): an installer's edit of
/// the store's tags, answered with [`TagEdited`] once durably written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TagEdit {
    /// What to do.
    pub op: TagEditOp,
    /// The tag edited.
    pub tag: Tag,
    /// The tag it becomes (rename and merge only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub into: Option<Tag>,
}

impl Wire for TagEdit {
    fn validate(&mut self, _c: &mut Checks<'_>) -> Result<(), WireError> {
        match (self.op, &self.into) {
            (TagEditOp::Forget, Some(_)) => {
                Err(bad("into", "is only allowed with `rename` and `merge`"))
            }
            (TagEditOp::Rename | TagEditOp::Merge, None) => Err(WireError::at(
                Reject::MissingField,
                "into",
                "is required with `rename` and `merge`",
            )),
            (_, Some(into)) if *into == self.tag => Err(bad("into", "names the tag itself")),
            _ => Ok(()),
        }
    }
}

/// The reply to a [`TagEdit`]: durably written and applied.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TagEdited {
    /// The edit, as applied.
    pub edit: TagEdit,
    /// Global events that answered for `tag` before the edit.
    pub events: u64,
}

impl Wire for TagEdited {
    fn validate(&mut self, c: &mut Checks<'_>) -> Result<(), WireError> {
        self.edit.validate(c)
    }
}

/// `homeseek/<home>/edge/<node>/feedback`: the store forwards a user's verdict
/// to a node that reported the event, so it can refine its recogniser.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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
    #[serde(skip_serializing_if = "Option::is_none")]
    pub label: Option<Tag>,
    /// With `same` / `different`: the other event.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub other_event_id: Option<u64>,
    /// With `same` / `different`: every sighting of the other event.
    #[serde(deserialize_with = "or_default")]
    pub other_sightings: Vec<Sighting>,
    /// When the user said it, UNIX ns.
    pub stamp_ns: u64,
    /// The store's outbox id of this forward: the node acknowledges it
    /// with an EdgeFeedbackAck (absent from stores that predate acks).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub forward_id: Option<u64>,
}

impl Wire for EdgeFeedback {}

/// The payload of every `reply_err`.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ErrorReply {
    /// A stable code: `unknown_tag`, `no_location`, `bad_parameter`, `bad_payload`,
    /// `unknown_event`, `tag_not_on_event`, `bad_key`, `internal`, `unavailable`.
    pub error: String,
    /// The query parameter that was wrong, where one was.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub param: Option<String>,
    /// What was wrong, for people.
    pub reason: String,
}

impl Wire for ErrorReply {}

impl ErrorReply {
    /// Whether it says the thing asked for is not there (`unknown_tag`,
    /// `no_location`) rather than that the question was wrong.
    pub fn is_miss(&self) -> bool {
        matches!(self.error.as_str(), "unknown_tag" | "no_location")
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
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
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
    #[serde(skip_serializing_if = "Option::is_none")]
    pub write_error: Option<String>,
    /// The gateway's clock when it answered, UNIX ns (for clock skew).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sent_ns: Option<u64>,
    /// The home's map the gateway says places with (`gateway --map`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub map: Option<String>,
    /// Free space on the disk holding the database, bytes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub disk_free_bytes: Option<u64>,
    /// What the gateway knows of the cloud, when it escalates (`--cloud`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cloud: Option<crate::cloud::CloudStatus>,
}

impl Wire for StoreStats {
    fn validate(&mut self, _c: &mut Checks<'_>) -> Result<(), WireError> {
        match &self.cloud {
            Some(c) => c.check("cloud."),
            None => Ok(()),
        }
    }
}

/// `homeseek/<home>/store/ack/<node>`: the store has durably committed these
/// events of `node` (new or already known), so the node may forget them.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct StoreAck {
    /// The node whose events these are.
    pub node: Id,
    /// Its `local_id`s, committed; 1 to [`MAX_ACK_IDS`].
    pub local_ids: Vec<u64>,
    /// When the store committed them, UNIX ns (its HLC). Informational
    /// only: an acknowledgement from a host whose clock is off must still
    /// count (refusing it would re-send forever), so no future-stamp rule.
    pub stamp_ns: u64,
}

impl Wire for StoreAck {
    fn validate(&mut self, _c: &mut Checks<'_>) -> Result<(), WireError> {
        let n = self.local_ids.len();
        if n == 0 || n > MAX_ACK_IDS {
            return Err(bad(
                "local_ids",
                format!("{n} entries; give 1 to {MAX_ACK_IDS}"),
            ));
        }
        Ok(())
    }
}

/// `homeseek/<home>/edge/<node>/feedback/ack`: a node has applied the
/// EdgeFeedback the store forwarded as `forward_id`; until this arrives the
/// store keeps the forward in its outbox and sends it again.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct EdgeFeedbackAck {
    /// The node acknowledging (must equal the key's `<node>`).
    pub node: Id,
    /// The forwarded EdgeFeedback's `forward_id`.
    pub forward_id: u64,
    /// When the node applied it, UNIX ns. Informational only, like
    /// [`StoreAck::stamp_ns`]: no future-stamp rule.
    pub stamp_ns: u64,
}

impl Wire for EdgeFeedbackAck {}
