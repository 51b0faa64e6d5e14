//! Key expressions: each key of the homeseek space is declared once here, and
//! that one declaration both formats and parses it.
//!
//! A declaration is a pattern such as `homeseek/{home}/objects/{tag}` plus a
//! typed field per `{slot}`. `Display` writes the key; `parse` reads a
//! concrete key back into its fields, validating each. Nothing outside this
//! module assembles key strings by hand.

use std::fmt;

use thiserror::Error;

use crate::ids::{Id, IdError, Tag};

/// A key that did not match its declaration.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum KeyError {
    /// The key does not have the declared shape.
    #[error("key `{key}` does not match `{pattern}`")]
    Shape {
        /// The key that was given.
        key: String,
        /// The declared pattern.
        pattern: &'static str,
    },
    /// A chunk had the right place but an invalid value.
    #[error("key `{key}`: {field}: {source}")]
    Chunk {
        /// The key that was given.
        key: String,
        /// The slot name.
        field: &'static str,
        /// What was wrong with it.
        source: IdError,
    },
}

/// A value that can stand in one chunk of a key.
pub trait KeyChunk: Sized {
    /// Parses the chunk.
    fn from_chunk(chunk: &str) -> Result<Self, IdError>;
    /// Writes the chunk.
    fn write_chunk(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result;
}

impl KeyChunk for Id {
    fn from_chunk(chunk: &str) -> Result<Self, IdError> {
        Id::new(chunk)
    }
    fn write_chunk(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl KeyChunk for Tag {
    fn from_chunk(chunk: &str) -> Result<Self, IdError> {
        Tag::new(chunk)
    }
    fn write_chunk(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl KeyChunk for u64 {
    fn from_chunk(chunk: &str) -> Result<Self, IdError> {
        if chunk.is_empty() || !chunk.bytes().all(|b| b.is_ascii_digit()) {
            return Err(IdError::NotNumber(chunk.to_owned()));
        }
        chunk
            .parse()
            .map_err(|_| IdError::NotNumber(chunk.to_owned()))
    }
    fn write_chunk(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{self}")
    }
}

/// Splits `key` along `pattern`, returning the chunks that stand where the
/// pattern has `{slots}`, in order.
#[doc(hidden)]
pub fn capture<'k>(pattern: &'static str, key: &'k str) -> Result<Vec<&'k str>, KeyError> {
    let shape = || KeyError::Shape {
        key: key.to_owned(),
        pattern,
    };
    let mut out = Vec::new();
    let mut key_chunks = key.split('/');
    for pat in pattern.split('/') {
        let chunk = key_chunks.next().ok_or_else(shape)?;
        if pat.starts_with('{') {
            out.push(chunk);
        } else if pat != chunk {
            return Err(shape());
        }
    }
    if key_chunks.next().is_some() {
        return Err(shape());
    }
    Ok(out)
}

/// Writes `pattern` with its slots replaced by `values`, in order.
#[doc(hidden)]
pub fn write_pattern(
    f: &mut fmt::Formatter<'_>,
    pattern: &'static str,
    values: &[&dyn Fn(&mut fmt::Formatter<'_>) -> fmt::Result],
) -> fmt::Result {
    let mut values = values.iter();
    for (i, pat) in pattern.split('/').enumerate() {
        if i > 0 {
            f.write_str("/")?;
        }
        if pat.starts_with('{') {
            match values.next() {
                Some(write) => write(f)?,
                None => return Err(fmt::Error),
            }
        } else {
            f.write_str(pat)?;
        }
    }
    Ok(())
}

macro_rules! declare_key {
    ($(#[$meta:meta])* $name:ident = $pattern:literal { $($field:ident : $ty:ty),* $(,)? }) => {
        $(#[$meta])*
        #[derive(Debug, Clone, PartialEq, Eq, Hash)]
        pub struct $name {
            $(
                #[allow(missing_docs)]
                pub $field: $ty,
            )*
        }

        impl $name {
            /// The declared pattern; `{name}` marks a field.
            pub const PATTERN: &'static str = $pattern;

            /// Builds the key from its fields.
            pub fn new($($field: $ty),*) -> Self {
                Self { $($field),* }
            }

            /// Parses a concrete key of this shape, validating every field.
            #[allow(unused_variables, unused_mut)]
            pub fn parse(key: &str) -> Result<Self, KeyError> {
                let chunks = capture(Self::PATTERN, key)?;
                let mut chunks = chunks.into_iter();
                $(
                    let $field = {
                        let chunk = chunks.next().ok_or_else(|| KeyError::Shape {
                            key: key.to_owned(),
                            pattern: Self::PATTERN,
                        })?;
                        <$ty as KeyChunk>::from_chunk(chunk).map_err(|source| KeyError::Chunk {
                            key: key.to_owned(),
                            field: stringify!($field),
                            source,
                        })?
                    };
                )*
                Ok(Self { $($field),* })
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                write_pattern(f, Self::PATTERN, &[$(&|f: &mut fmt::Formatter<'_>| self.$field.write_chunk(f)),*])
            }
        }
    };
}

declare_key! {
    /// `pub` ObjectEvent: an edge node's still-object detection.
    EdgeEventKey = "homeseek/{home}/edge/{node}/event" { home: Id, node: Id }
}
declare_key! {
    /// Subscription expression for every edge node's events.
    EdgeEventsAll = "homeseek/{home}/edge/*/event" { home: Id }
}
declare_key! {
    /// `qbl` JPEG crop of a region of object, by the node's `local_id`.
    RooKey = "homeseek/{home}/edge/{node}/roo/{local_id}" { home: Id, node: Id, local_id: u64 }
}
declare_key! {
    /// `qbl` full JPEG scene of a detection, by the node's `local_id`. Never routed to the cloud.
    ImageKey = "homeseek/{home}/edge/{node}/image/{local_id}" { home: Id, node: Id, local_id: u64 }
}
declare_key! {
    /// `qbl` expression: every crop a node serves.
    RooAllOfNode = "homeseek/{home}/edge/{node}/roo/*" { home: Id, node: Id }
}
declare_key! {
    /// `qbl` expression: every full scene a node serves.
    ImageAllOfNode = "homeseek/{home}/edge/{node}/image/*" { home: Id, node: Id }
}
declare_key! {
    /// `sub` on the node: feedback the store forwards (EdgeFeedback).
    EdgeFeedbackKey = "homeseek/{home}/edge/{node}/feedback" { home: Id, node: Id }
}
declare_key! {
    /// `pub` + `qbl` EdgeStatus: a sensor edge's health and energy.
    EdgeStatusKey = "homeseek/{home}/edge/{node}/status" { home: Id, node: Id }
}
declare_key! {
    /// Expression for every sensor edge's status.
    EdgeStatusAll = "homeseek/{home}/edge/*/status" { home: Id }
}
declare_key! {
    /// `qbl` the store: the latest known Location of a tag.
    ObjectKey = "homeseek/{home}/objects/{tag}" { home: Id, tag: Tag }
}
declare_key! {
    /// Expression for one Location per known tag.
    ObjectsAll = "homeseek/{home}/objects/*" { home: Id }
}
declare_key! {
    /// The store's queryable: everything under `objects/`.
    ObjectsTree = "homeseek/{home}/objects/**" { home: Id }
}
declare_key! {
    /// `qbl` the store: one History reply, newest first.
    ObjectHistoryKey = "homeseek/{home}/objects/{tag}/history" { home: Id, tag: Tag }
}
declare_key! {
    /// `put` or acknowledged `get`: user feedback on a sighting.
    ObjectFeedbackKey = "homeseek/{home}/objects/{tag}/feedback" { home: Id, tag: Tag }
}
declare_key! {
    /// Subscription expression for feedback on every tag.
    ObjectFeedbackAll = "homeseek/{home}/objects/*/feedback" { home: Id }
}
declare_key! {
    /// `qbl` the store's counters (StoreStats).
    StoreStatsKey = "homeseek/{home}/store/stats" { home: Id }
}
declare_key! {
    /// `qbl` the gateway: a sighting's crop (JPEG) from the gateway's own
    /// copy, made when the crop is first asked for here (fetched once from
    /// its node) or when its node shuts down cleanly; it outlives the node.
    StoreRooKey = "homeseek/{home}/store/roo/{node}/{local_id}" { home: Id, node: Id, local_id: u64 }
}
declare_key! {
    /// The gateway's queryable for every kept crop.
    StoreRooAll = "homeseek/{home}/store/roo/*/*" { home: Id }
}
declare_key! {
    /// `get` by a node shutting down cleanly: the gateway copies the crops
    /// of that node's sightings it answers with, then replies CropsKept.
    StoreCropsKey = "homeseek/{home}/store/crops/{node}" { home: Id, node: Id }
}
declare_key! {
    /// The gateway's queryable for every node's hand-over.
    StoreCropsAll = "homeseek/{home}/store/crops/*" { home: Id }
}
declare_key! {
    /// `get` with a TagEdit payload, answered by the store with TagEdited:
    /// forget, rename or merge a tag (the installer's tool only).
    StoreTagsKey = "homeseek/{home}/store/tags" { home: Id }
}
declare_key! {
    /// `get` with an ObjectEvent as payload (node → store), answered with a
    /// StoreAck once the event is durably committed: the acknowledged path
    /// for an event whose sender must know the store holds it before it
    /// says so (a search agent's find).
    StoreEventKey = "homeseek/{home}/store/events/{node}" { home: Id, node: Id }
}
declare_key! {
    /// Expression for every node's acknowledged events (the store's queryable).
    StoreEventsAll = "homeseek/{home}/store/events/*" { home: Id }
}
declare_key! {
    /// `pub` by the store: StoreAck, the `local_id`s of one node's events it
    /// has durably committed (the node re-sends the others).
    StoreAckKey = "homeseek/{home}/store/ack/{node}" { home: Id, node: Id }
}
declare_key! {
    /// `pub` by a node: EdgeFeedbackAck, it has applied a forwarded EdgeFeedback.
    EdgeFeedbackAckKey = "homeseek/{home}/edge/{node}/feedback/ack" { home: Id, node: Id }
}
declare_key! {
    /// Expression for every node's EdgeFeedbackAck (the store's subscriber).
    EdgeFeedbackAckAll = "homeseek/{home}/edge/*/feedback/ack" { home: Id }
}
declare_key! {
    /// Liveliness token every homeseek node process declares: its role and name.
    NodeAliveKey = "homeseek/{home}/nodes/{role}/{node}" { home: Id, role: Id, node: Id }
}
declare_key! {
    /// Liveliness expression for every node of one role.
    NodesOfRole = "homeseek/{home}/nodes/{role}/*" { home: Id, role: Id }
}
declare_key! {
    /// Liveliness expression for every node of a home.
    NodesAll = "homeseek/{home}/nodes/**" { home: Id }
}
declare_key! {
    /// Liveliness token of a search agent.
    AgentAliveKey = "homeseek/{home}/agents/{agent}" { home: Id, agent: Id }
}
declare_key! {
    /// Liveliness expression for every search agent of a home.
    AgentsAll = "homeseek/{home}/agents/*" { home: Id }
}
declare_key! {
    /// `qbl` the agent: its AgentCaps.
    AgentCapsKey = "homeseek/{home}/agents/{agent}/caps" { home: Id, agent: Id }
}
declare_key! {
    /// `qbl` the agent: `get` with a SearchRequest, replied with SearchAccepted.
    AgentSearchKey = "homeseek/{home}/agents/{agent}/search" { home: Id, agent: Id }
}
declare_key! {
    /// `pub` the agent: SearchProgress after each step and at the end.
    AgentProgressKey = "homeseek/{home}/agents/{agent}/progress" { home: Id, agent: Id }
}
declare_key! {
    /// `pub` an RFID reader: TagReads of one inventory round.
    AgentRfidKey = "homeseek/{home}/agents/{agent}/rfid" { home: Id, agent: Id }
}
declare_key! {
    /// `put` EStop: stop (or release) one robot agent, obeyed within 100 ms.
    AgentEstopKey = "homeseek/{home}/agents/{agent}/estop" { home: Id, agent: Id }
}
declare_key! {
    /// `put` EStop: stop (or release) every robot agent of the home.
    HomeEstopKey = "homeseek/{home}/estop" { home: Id }
}
declare_key! {
    /// `qbl` the tier manager: find a tag (Tier 1, then Tier 2); the final reply is a Notice.
    SearchTagKey = "homeseek/{home}/search/{tag}" { home: Id, tag: Tag }
}
declare_key! {
    /// `qbl` expression the tier manager serves.
    SearchAll = "homeseek/{home}/search/*" { home: Id }
}
declare_key! {
    /// `pub` the tier manager: SearchProgress of one search, by its id (two
    /// searches for one tag never mix).
    SearchProgressKey = "homeseek/{home}/search/{search_id}/progress" { home: Id, search_id: u64 }
}
declare_key! {
    /// Liveliness token of a search's owner (the `homeseek search` that asked):
    /// when it goes, every agent of the search stops.
    SearchOwnerKey = "homeseek/{home}/search/{search_id}/owner" { home: Id, search_id: u64 }
}
declare_key! {
    /// `put` SearchCancel: stop every agent of this search.
    SearchCancelKey = "homeseek/{home}/search/{search_id}/cancel" { home: Id, search_id: u64 }
}
declare_key! {
    /// `put` TeamIntent (POIM): the look an agent of the session has committed to.
    TeamIntentKey = "homeseek/{home}/search/{search_id}/poim/{agent}" { home: Id, search_id: u64, agent: Id }
}
declare_key! {
    /// Every agent's TeamIntent in one session (what its agents subscribe to).
    TeamIntentsAll = "homeseek/{home}/search/{search_id}/poim/*" { home: Id, search_id: u64 }
}
declare_key! {
    /// `put` TeamLook (ORM): a look an agent of the session took.
    TeamLookKey = "homeseek/{home}/search/{search_id}/orm/{agent}" { home: Id, search_id: u64, agent: Id }
}
declare_key! {
    /// Every agent's TeamLook in one session.
    TeamLooksAll = "homeseek/{home}/search/{search_id}/orm/*" { home: Id, search_id: u64 }
}
declare_key! {
    /// `put` TeamLeave: the agent withdraws from the session.
    TeamLeaveKey = "homeseek/{home}/search/{search_id}/leave/{agent}" { home: Id, search_id: u64, agent: Id }
}
declare_key! {
    /// Every agent's TeamLeave in one session.
    TeamLeavesAll = "homeseek/{home}/search/{search_id}/leave/*" { home: Id, search_id: u64 }
}
declare_key! {
    /// `put` AgentPose: where an agent of the session is.
    TeamPoseKey = "homeseek/{home}/search/{search_id}/pose/{agent}" { home: Id, search_id: u64, agent: Id }
}
declare_key! {
    /// Every agent's AgentPose in one session.
    TeamPosesAll = "homeseek/{home}/search/{search_id}/pose/*" { home: Id, search_id: u64 }
}
declare_key! {
    /// `put` BeliefSnapshot: a coarse picture of an agent's belief, at most once a second.
    TeamBeliefKey = "homeseek/{home}/search/{search_id}/belief/{agent}" { home: Id, search_id: u64, agent: Id }
}
declare_key! {
    /// `qbl` the tier manager: the session's log of looks (TeamLooks), for
    /// an agent that joins or takes over.
    TeamLogKey = "homeseek/{home}/search/{search_id}/looks" { home: Id, search_id: u64 }
}
declare_key! {
    /// `qbl` the tier manager: a search asked from outside the home by a
    /// family member (get with payload FamilyAuth), answered with its
    /// Notice. Crosses to the cloud; `search/<tag>` does not.
    FamilySearchKey = "homeseek/{home}/family/search/{tag}" { home: Id, tag: Tag }
}
declare_key! {
    /// The tier manager's queryable for every family search.
    FamilySearchAll = "homeseek/{home}/family/search/*" { home: Id }
}
declare_key! {
    /// Subscription expression agents watch for cancels of any search.
    SearchCancelAll = "homeseek/{home}/search/*/cancel" { home: Id }
}
declare_key! {
    /// Subscription expression for every agent's SearchProgress.
    AgentProgressAll = "homeseek/{home}/agents/*/progress" { home: Id }
}
declare_key! {
    /// Expression for every agent's AgentCaps.
    AgentCapsAll = "homeseek/{home}/agents/*/caps" { home: Id }
}
declare_key! {
    /// `pub` Notice for the person: what was found, where, by whom.
    NotifyKey = "homeseek/{home}/notify" { home: Id }
}
declare_key! {
    /// Liveliness token of a cloud recogniser worker, one per home it
    /// serves: the workers a gateway spreads its crops over.
    CloudWorkerKey = "homeseek/{home}/cloud/workers/{worker}" { home: Id, worker: Id }
}
declare_key! {
    /// Liveliness expression for every cloud worker serving a home.
    CloudWorkersAll = "homeseek/{home}/cloud/workers/*" { home: Id }
}
declare_key! {
    /// `qbl` a cloud worker: `get` with a CloudCrop, replied with CloudAnswer.
    /// One key per worker: the sender picks the worker (rendezvous hashing
    /// over the live tokens), since a get cannot be load-balanced.
    CloudRecogniseKey = "homeseek/{home}/cloud/recognise/{worker}" { home: Id, worker: Id }
}
declare_key! {
    /// `qbl` the cloud: `get` with CloudSamples (labelled crops for the
    /// home's history), replied with CloudSamplesAck once stored.
    CloudSamplesKey = "homeseek/{home}/cloud/samples/{node}" { home: Id, node: Id }
}
declare_key! {
    /// The cloud's queryable for every sender's samples.
    CloudSamplesAll = "homeseek/{home}/cloud/samples/*" { home: Id }
}
declare_key! {
    /// `qbl` the cloud: `get` the newest model it trained for a node,
    /// replied with CloudModel (a reply: up to 16 MiB). With the parameter
    /// `after=<version>` only a worker holding a newer one replies.
    CloudModelKey = "homeseek/{home}/cloud/models/{node}" { home: Id, node: Id }
}
declare_key! {
    /// The cloud's queryable for every node's model.
    CloudModelsAll = "homeseek/{home}/cloud/models/*" { home: Id }
}
declare_key! {
    /// `pub` CloudModelReady: the cloud has trained a new model for a node,
    /// which fetches it from `cloud/models/<node>`.
    CloudModelReadyKey = "homeseek/{home}/cloud/model-ready/{node}" { home: Id, node: Id }
}
declare_key! {
    /// `qbl` a cloud worker: `get` with CloudRetrain, replied with
    /// CloudRetrained once the models are trained, stored and announced.
    CloudRetrainKey = "homeseek/{home}/cloud/retrain/{worker}" { home: Id, worker: Id }
}
declare_key! {
    /// Everything of one home (the recorder's default).
    HomeAll = "homeseek/{home}/**" { home: Id }
}

/// Every homeseek key of every home (`homeseek record`'s default).
pub const EVERYTHING: &str = "homeseek/**";

/// The role under which edge (sensor) nodes declare their liveliness token.
pub const ROLE_EDGE: &str = "edge";
/// The role of the gateway (store) process.
pub const ROLE_GATEWAY: &str = "gateway";

/// The role id of edge nodes.
pub fn edge_role() -> Id {
    Id::from_trusted(ROLE_EDGE)
}

/// The role id of the gateway.
pub fn gateway_role() -> Id {
    Id::from_trusted(ROLE_GATEWAY)
}

/// The role id of other command-line processes (recorder, replay, demo).
pub fn tool_role() -> Id {
    Id::from_trusted(ROLE_TOOL)
}

/// The role of search agent processes (`homeseek sim`, real agents).
pub const ROLE_AGENT: &str = "agent";

/// The role id of search agent processes.
pub fn agent_role() -> Id {
    Id::from_trusted(ROLE_AGENT)
}

/// The role of other homeseek processes (recorder, replay, demo).
pub const ROLE_TOOL: &str = "tool";

/// What a key under `homeseek/<home>/objects/` asks for.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ObjectsRequest {
    /// `objects/<tag>`
    Latest(Tag),
    /// `objects/<tag>/history`
    History(Tag),
    /// `objects/<tag>/feedback`
    Feedback(Tag),
}

impl ObjectsRequest {
    /// Parses a concrete (wildcard-free) key below `objects/`.
    /// When no shape fits, the error names a bad chunk if a shape fitted
    /// but for that chunk, and otherwise the shape of `objects/<tag>`.
    pub fn parse(key: &str) -> Result<Self, KeyError> {
        let attempts = [
            ObjectKey::parse(key).map(|k| Self::Latest(k.tag)),
            ObjectHistoryKey::parse(key).map(|k| Self::History(k.tag)),
            ObjectFeedbackKey::parse(key).map(|k| Self::Feedback(k.tag)),
        ];
        let mut first_err = None;
        for a in attempts {
            match a {
                Ok(r) => return Ok(r),
                Err(e @ KeyError::Chunk { .. }) => return Err(e),
                Err(e) => {
                    first_err.get_or_insert(e);
                }
            }
        }
        Err(first_err.unwrap_or(KeyError::Shape {
            key: key.to_owned(),
            pattern: ObjectKey::PATTERN,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn id(s: &str) -> Id {
        Id::new(s).unwrap()
    }
    fn tag(s: &str) -> Tag {
        Tag::new(s).unwrap()
    }

    #[test]
    fn formats_and_parses_back() {
        let k = RooKey::new(id("home"), id("cam-1"), 42);
        assert_eq!(k.to_string(), "homeseek/home/edge/cam-1/roo/42");
        assert_eq!(RooKey::parse(&k.to_string()).unwrap(), k);
        let k = ObjectHistoryKey::new(id("h"), tag("book"));
        assert_eq!(k.to_string(), "homeseek/h/objects/book/history");
        assert_eq!(
            EdgeEventsAll::new(id("h")).to_string(),
            "homeseek/h/edge/*/event"
        );
        let k = CloudRecogniseKey::new(id("h"), id("w2"));
        assert_eq!(k.to_string(), "homeseek/h/cloud/recognise/w2");
        assert_eq!(CloudRecogniseKey::parse(&k.to_string()).unwrap(), k);
        let w = CloudWorkerKey::parse("homeseek/h/cloud/workers/w2").unwrap();
        assert_eq!(w.worker, id("w2"));
    }

    #[test]
    fn rejects_wrong_shapes_and_chunks() {
        assert!(matches!(
            ObjectKey::parse("homeseek/h/objects/book/history"),
            Err(KeyError::Shape { .. })
        ));
        assert!(matches!(
            ObjectKey::parse("homeseek/h/objects/Book"),
            Err(KeyError::Chunk { field: "tag", .. })
        ));
        assert!(RooKey::parse("homeseek/h/edge/n/roo/-1").is_err());
        assert!(RooKey::parse("homeseek/h/edge/n/roo/99999999999999999999999").is_err());
    }

    #[test]
    fn role_constants_are_valid_ids() {
        for r in [ROLE_EDGE, ROLE_GATEWAY, ROLE_TOOL] {
            assert!(Id::new(r).is_ok());
        }
        assert_eq!(edge_role().as_str(), ROLE_EDGE);
    }

    #[test]
    fn objects_request_dispatch() {
        assert_eq!(
            ObjectsRequest::parse("homeseek/h/objects/cup").unwrap(),
            ObjectsRequest::Latest(tag("cup"))
        );
        assert_eq!(
            ObjectsRequest::parse("homeseek/h/objects/cup/history").unwrap(),
            ObjectsRequest::History(tag("cup"))
        );
        assert_eq!(
            ObjectsRequest::parse("homeseek/h/objects/cup/feedback").unwrap(),
            ObjectsRequest::Feedback(tag("cup"))
        );
        assert!(ObjectsRequest::parse("homeseek/h/objects/cup/other").is_err());
    }
}
