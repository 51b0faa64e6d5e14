//! The in-memory model of the store: global events merged from sightings
//! (Table 4.1 of the dissertation), their tag index, and the queries.
//!
//! Pure and deterministic: the same inputs in the same order give the same
//! state, which is how the store rebuilds itself from its durable log.

use std::collections::{BTreeSet, HashMap, HashSet};
use std::ops::Bound;

use homeseek_keyexprs::wire::{MAX_LABELS_PER_EVENT, MAX_SIGHTINGS_PER_EVENT};

/// Most same-tag events a new sighting is compared with for merging,
/// nearest in time first: bounded work per sighting however many a node
/// reports within the merge window.
pub const MAX_MERGE_CANDIDATES: usize = 64;
use homeseek_keyexprs::{
    CloudSighting, EdgeFeedback, EventKind, Feedback, Id, Location, Message, ObjectEvent, Roo,
    Sighting, Source, Tag, TagEdit, TagEditOp, TagScore, TakenSince, Verdict,
};

/// Merge parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MergeConfig {
    /// Sightings from different nodes merge when their stamps differ by at most this.
    pub window_ns: u64,
    /// ... and their positions, where both are given, lie within this distance.
    pub radius_m: f64,
}

impl Default for MergeConfig {
    fn default() -> Self {
        Self {
            window_ns: 5_000_000_000,
            radius_m: 0.3,
        }
    }
}

/// One node's sighting, as merged into a global event.
#[derive(Debug, Clone, PartialEq)]
pub struct Member {
    /// Reporting node.
    pub node: Id,
    /// The node's id.
    pub local_id: u64,
    /// Node clock, UNIX ns.
    pub stamp_ns: u64,
    /// Home frame, metres.
    pub position_m: Option<[f64; 3]>,
    /// Recognised tags.
    pub tags: Vec<TagScore>,
    /// The store's HLC reception time, UNIX ns.
    pub received_ns: u64,
    /// For a taken event: the placement it undoes.
    pub placed_local_id: Option<u64>,
    /// The region of the node's image the object was in: what its crop may
    /// show, and nothing more (the gateway checks a crop against it before
    /// it lets one out).
    pub roo: Roo,
    /// Tags the cloud's recogniser named from this sighting's crop, with
    /// its score (verified matches); empty unless a CloudSighting amended it.
    pub cloud: Vec<TagScore>,
}

/// A global event: one or more sightings of the same thing happening.
#[derive(Debug, Clone, PartialEq)]
pub struct Global {
    /// The store's id, from 1, never reused.
    pub id: u64,
    /// Placed or taken.
    pub kind: EventKind,
    /// Tracking or search (of the first sighting).
    pub source: Source,
    /// The sightings.
    pub members: Vec<Member>,
    /// Mean of the members' stamps.
    pub stamp_ns: u64,
    /// Mean of the members' known positions.
    pub position_m: Option<[f64; 3]>,
    /// Intersection of the members' tags, united with the tags the cloud
    /// named from any member's crop (never intersected away).
    pub tags: TagSet,
    /// The user's word on it, once there is any (most events have none,
    /// and then hold no memory for it).
    pub verdicts: Option<Box<Verdicts>>,
    /// Stamp of the `taken` event that retired this placement.
    pub retired_ns: Option<u64>,
}

/// The few tags of one event, sorted, in a vector: a `BTreeSet`'s smallest
/// node holds eleven, which for a million events of one or two tags each
/// is most of the store's memory.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct TagSet(Vec<Tag>);

impl TagSet {
    /// Whether `t` is in the set.
    pub fn contains(&self, t: &Tag) -> bool {
        self.0.binary_search(t).is_ok()
    }
    /// Adds `t`; whether it was not there.
    pub fn insert(&mut self, t: Tag) -> bool {
        match self.0.binary_search(&t) {
            Ok(_) => false,
            Err(i) => {
                self.0.insert(i, t);
                true
            }
        }
    }
    /// Removes `t`; whether it was there.
    pub fn remove(&mut self, t: &Tag) -> bool {
        match self.0.binary_search(t) {
            Ok(i) => {
                self.0.remove(i);
                true
            }
            Err(_) => false,
        }
    }
    /// The tags, sorted.
    pub fn iter(&self) -> std::slice::Iter<'_, Tag> {
        self.0.iter()
    }
    /// How many.
    pub fn len(&self) -> usize {
        self.0.len()
    }
    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

impl FromIterator<Tag> for TagSet {
    fn from_iter<I: IntoIterator<Item = Tag>>(iter: I) -> Self {
        let mut v: Vec<Tag> = iter.into_iter().collect();
        v.sort();
        v.dedup();
        v.shrink_to_fit();
        Self(v)
    }
}

impl<'a> IntoIterator for &'a TagSet {
    type Item = &'a Tag;
    type IntoIter = std::slice::Iter<'a, Tag>;
    fn into_iter(self) -> Self::IntoIter {
        self.0.iter()
    }
}

/// What the user said of one event.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Verdicts {
    /// Hard labels from the user.
    pub labels: TagSet,
    /// Tags for which the user marked this event invalid.
    pub invalid: TagSet,
    /// Tags for which the user confirmed this event.
    pub confirmed: TagSet,
}

static NO_TAGS: TagSet = TagSet(Vec::new());

impl Global {
    /// Hard labels from the user.
    pub fn labels(&self) -> &TagSet {
        self.verdicts.as_ref().map_or(&NO_TAGS, |v| &v.labels)
    }
    /// Tags for which the user marked this event invalid.
    pub fn invalid(&self) -> &TagSet {
        self.verdicts.as_ref().map_or(&NO_TAGS, |v| &v.invalid)
    }
    /// Tags for which the user confirmed this event.
    pub fn confirmed(&self) -> &TagSet {
        self.verdicts.as_ref().map_or(&NO_TAGS, |v| &v.confirmed)
    }
    fn verdicts_mut(&mut self) -> &mut Verdicts {
        self.verdicts.get_or_insert_with(Box::default)
    }

    /// The tags this event answers for: its merged tags and the user's labels.
    pub fn answer_tags(&self) -> impl Iterator<Item = &Tag> {
        let labels = self.labels().iter().filter(|l| !self.tags.contains(l));
        self.tags.iter().chain(labels)
    }

    fn carries(&self, tag: &Tag) -> bool {
        self.tags.contains(tag) || self.labels().contains(tag)
    }

    /// Builds the Location message of this event for `tag`.
    pub fn location(&self, tag: &Tag) -> Location {
        let mut tags: Vec<Tag> = self.answer_tags().cloned().collect();
        tags.sort();
        Location {
            tag: tag.clone(),
            event_id: self.id,
            stamp_ns: self.stamp_ns,
            position_m: self.position_m,
            tags,
            sightings: self
                .members
                .iter()
                .map(|m| Sighting {
                    node: m.node.clone(),
                    local_id: m.local_id,
                })
                .collect(),
            source: if self.cloud_only(tag) {
                Source::Cloud
            } else {
                self.source
            },
            kind: self.kind,
            received_ns: self
                .members
                .iter()
                .map(|m| m.received_ns)
                .min()
                .unwrap_or(0),
            confirmed: self.confirmed().contains(tag),
            invalid: self.invalid().contains(tag),
            retired_ns: self.retired_ns,
            place: None,
            taken_since: None,
        }
    }

    /// Whether `tag` is the cloud's word alone: some member's crop was
    /// named it by the cloud, not every member's node recognised it, and
    /// the user did not label it so.
    fn cloud_only(&self, tag: &Tag) -> bool {
        self.members
            .iter()
            .any(|m| m.cloud.iter().any(|t| t.tag == *tag))
            && !self
                .members
                .iter()
                .all(|m| m.tags.iter().any(|t| t.tag == *tag))
            && !self.labels().contains(tag)
    }

    fn answerable(&self, tag: &Tag) -> bool {
        self.kind == EventKind::Placed && self.retired_ns.is_none() && !self.invalid().contains(tag)
    }

    fn recompute(&mut self) {
        let n = self.members.len() as u128;
        let sum: u128 = self.members.iter().map(|m| u128::from(m.stamp_ns)).sum();
        self.stamp_ns = u64::try_from(sum / n.max(1)).unwrap_or(u64::MAX);
        let known: Vec<[f64; 3]> = self.members.iter().filter_map(|m| m.position_m).collect();
        self.position_m = if known.is_empty() {
            None
        } else {
            let k = known.len() as f64;
            let mut p = [0.0; 3];
            for q in &known {
                for i in 0..3 {
                    p[i] += q[i] / k;
                }
            }
            Some(p)
        };
        let mut tags: Option<TagSet> = None;
        for m in &self.members {
            let mine: TagSet = m.tags.iter().map(|t| t.tag.clone()).collect();
            tags = Some(match tags {
                None => mine,
                Some(acc) => acc.iter().filter(|t| mine.contains(t)).cloned().collect(),
            });
        }
        let mut tags = tags.unwrap_or_default();
        // The cloud's tags join the intersection; a node that missed the
        // object (or took it for another) cannot drop what the cloud verified.
        for m in &self.members {
            for t in &m.cloud {
                tags.insert(t.tag.clone());
            }
        }
        self.tags = tags;
    }
}

/// What applying a sighting did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Applied {
    /// `(node, local_id)` was already known: nothing changed.
    Duplicate,
    /// A new global event with this id.
    New(u64),
    /// Joined the existing global event with this id.
    Merged(u64),
}

/// What applying a cloud answer did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CloudApplied {
    /// The store holds no such sighting (forgotten, or never received):
    /// nothing changed.
    UnknownSighting,
    /// The sighting already carried every tag of the answer: nothing changed.
    Unchanged(u64),
    /// The event with this id now carries the cloud's tags.
    Amended(u64),
}

/// Why a query found nothing.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Miss {
    /// The tag was never seen.
    UnknownTag,
    /// Nothing carrying the tag in the time window.
    NoneInFrame,
    /// Every candidate is invalid or retired.
    NoLocation {
        /// The stamp of the newest retirement, if the object was taken away.
        taken_ns: Option<u64>,
        /// How many candidates the user marked invalid.
        invalid: usize,
    },
}

/// Bounds on the `(stamp_ns, event_id)` index.
type StampRange = (Bound<(u64, u64)>, Bound<(u64, u64)>);

/// A half-open time window on event stamps: `after` inclusive, `before` exclusive.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct TimeWindow {
    /// Inclusive lower bound, UNIX ns.
    pub after_ns: Option<u64>,
    /// Exclusive upper bound, UNIX ns.
    pub before_ns: Option<u64>,
}

impl TimeWindow {
    fn range(&self) -> StampRange {
        let lo = match self.after_ns {
            Some(a) => Bound::Included((a, 0)),
            None => Bound::Unbounded,
        };
        let hi = match self.before_ns {
            Some(b) => Bound::Excluded((b, 0)),
            None => Bound::Unbounded,
        };
        (lo, hi)
    }
}

/// Why feedback was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FeedbackError {
    /// The sighting is not known here.
    #[error("no event has sighting ({node}, {local_id}) (event {event_id} where it was shown)")]
    UnknownEvent {
        /// Sighting node.
        node: Id,
        /// Sighting local id.
        local_id: u64,
        /// Event id given.
        event_id: u64,
    },
    /// The other event of a pair is not known.
    #[error("the other event ({0}) is not known")]
    UnknownOther(String),
    /// A pair names one event twice.
    #[error("`same`/`different` needs two distinct events; both resolve to event {0}")]
    SameEvent(u64),
    /// The event does not carry the tag of the key.
    #[error("event {event_id} does not carry tag `{tag}`")]
    TagNotOnEvent {
        /// The event.
        event_id: u64,
        /// The tag of the key.
        tag: Tag,
    },
    /// The event already has the most labels it keeps.
    #[error(
        "event {event_id} already has {MAX_LABELS_PER_EVENT} labels, the most one event keeps; \
         label `{label}` is refused (the event's labels are kept as they are)"
    )]
    TooManyLabels {
        /// The event.
        event_id: u64,
        /// The label refused.
        label: Tag,
    },
}

/// Feedback resolved against this store, ready to apply.
#[derive(Debug, Clone, PartialEq)]
pub struct ResolvedFeedback {
    /// The tag of the key.
    pub tag: Tag,
    /// The feedback, with `stamp_ns` filled in.
    pub feedback: Feedback,
    /// Whether the sender stamped it (else `stamp_ns` is its reception time).
    pub stamped: bool,
    /// The event it is about.
    pub event_id: u64,
    /// The other event of a pair.
    pub other_event_id: Option<u64>,
    /// Exactly this feedback was already applied.
    pub duplicate: bool,
    /// What to forward to which node.
    pub forwards: Vec<(Id, EdgeFeedback)>,
}

/// What makes two feedbacks identical: sighting, tag, verdict, label, other
/// event, and the stamp (`None`: sent unstamped; `Some(0)` is a stamp).
type FeedbackKey = (
    Id,
    u64,
    Tag,
    &'static str,
    Option<Tag>,
    Option<u64>,
    Option<u64>,
);

/// Says where a position of the home frame is, in words (from the home's
/// map, which the store itself does not know).
#[derive(Clone)]
pub struct Placer(pub std::sync::Arc<dyn Fn([f64; 3]) -> String + Send + Sync>);

impl std::fmt::Debug for Placer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Placer")
    }
}

/// The store's state.
#[derive(Debug, Default)]
pub struct Core {
    cfg: MergeConfig,
    globals: Vec<Global>,
    by_sighting: HashMap<(Id, u64), u64>,
    by_tag: HashMap<Tag, BTreeSet<(u64, u64)>>,
    merges: u64,
    feedback_seen: HashSet<FeedbackKey>,
    feedback_applied: usize,
    pairs: Vec<(u64, u64, bool)>,
    /// The encoded Location of each tag's latest answer (no time window), or
    /// `None` for a miss: gets answer from here, as cheaply as from memory.
    encoded_latest: HashMap<Tag, Option<Vec<u8>>>,
    /// Tags whose latest answer may have changed since the last refresh.
    dirty: HashSet<Tag>,
    /// Where positions are in words, when the store has the home's map.
    placer: Option<Placer>,
    /// Renamed and merged tags: a sighting or feedback with the key's name
    /// is stored under the value's.
    renamed: HashMap<Tag, Tag>,
    /// One shared copy of each node name and tag the store holds.
    names: Names,
}

/// The store's node names and tags, each held once and shared by every
/// sighting that carries it.
#[derive(Debug, Default)]
struct Names {
    ids: HashSet<Id>,
    tags: HashSet<Tag>,
}

impl Names {
    fn id(&mut self, id: &Id) -> Id {
        if let Some(shared) = self.ids.get(id) {
            return shared.clone();
        }
        self.ids.insert(id.clone());
        id.clone()
    }
    fn tag(&mut self, tag: &Tag) -> Tag {
        if let Some(shared) = self.tags.get(tag) {
            return shared.clone();
        }
        self.tags.insert(tag.clone());
        tag.clone()
    }
}

/// Why a tag edit was refused (nothing changed).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TagEditError {
    /// The tag edited is not one the store knows.
    #[error("the store knows no `{0}`: nothing to {1}")]
    UnknownTag(Tag, &'static str),
    /// A rename into a tag the store knows.
    #[error("the store already knows `{0}`: merge into it instead of renaming")]
    IntoKnown(Tag),
    /// A merge into a tag the store does not know.
    #[error("the store knows no `{0}` to merge into: rename instead")]
    IntoUnknown(Tag),
}

impl Core {
    /// Says every answer's place in words with `placer` from now on.
    pub fn set_placer(&mut self, placer: Placer) {
        self.placer = Some(placer);
        self.dirty.extend(self.by_tag.keys().cloned());
        self.refresh();
    }

    /// The Location message of `g` for `tag`, its place in words when the
    /// store has a placer.
    pub fn location_of(&self, g: &Global, tag: &Tag) -> Location {
        let mut loc = g.location(tag);
        loc.place = self.place_of(loc.position_m);
        loc
    }

    /// Where `position_m` is in words, when the store has a placer.
    fn place_of(&self, position_m: Option<[f64; 3]>) -> Option<String> {
        Some((self.placer.as_ref()?.0)(position_m?))
    }

    /// An empty store.
    pub fn new(cfg: MergeConfig) -> Self {
        Self {
            cfg,
            ..Self::default()
        }
    }

    /// Sightings stored.
    pub fn sighting_count(&self) -> usize {
        self.by_sighting.len()
    }
    /// Global events.
    pub fn event_count(&self) -> usize {
        self.globals.len()
    }
    /// Distinct tags.
    pub fn tag_count(&self) -> usize {
        self.by_tag.len()
    }
    /// Sightings that joined an existing event.
    pub fn merge_count(&self) -> u64 {
        self.merges
    }
    /// Feedback applied.
    pub fn feedback_count(&self) -> usize {
        self.feedback_applied
    }
    /// User pairs `(a, b, same)`.
    pub fn pairs(&self) -> &[(u64, u64, bool)] {
        &self.pairs
    }
    /// A global event by id.
    pub fn event(&self, id: u64) -> Option<&Global> {
        id.checked_sub(1)
            .and_then(|i| self.globals.get(usize::try_from(i).ok()?))
    }
    fn event_mut(&mut self, id: u64) -> Option<&mut Global> {
        let i = usize::try_from(id.checked_sub(1)?).ok()?;
        self.globals.get_mut(i)
    }
    /// Whether `(node, local_id)` is stored.
    pub fn knows(&self, node: &Id, local_id: u64) -> bool {
        self.by_sighting.contains_key(&(node.clone(), local_id))
    }
    /// The region of a sighting's crop, when the store knows the sighting.
    pub fn roo_of(&self, node: &Id, local_id: u64) -> Option<Roo> {
        self.member_of(node, local_id).map(|m| m.roo)
    }
    /// A sighting as the store holds it (its node's tags, the cloud's).
    pub fn member_of(&self, node: &Id, local_id: u64) -> Option<&Member> {
        let g = self.event(*self.by_sighting.get(&(node.clone(), local_id))?)?;
        g.members
            .iter()
            .find(|m| &m.node == node && m.local_id == local_id)
    }
    /// The event holding a sighting.
    pub fn event_of(&self, s: &Sighting) -> Option<u64> {
        self.by_sighting.get(&(s.node.clone(), s.local_id)).copied()
    }
    /// Every known tag, sorted.
    pub fn tags(&self) -> Vec<&Tag> {
        let mut v: Vec<&Tag> = self.by_tag.keys().collect();
        v.sort();
        v
    }

    fn index(&mut self, id: u64) {
        let Some(g) = self.event(id) else { return };
        let stamp = g.stamp_ns;
        let tags: Vec<Tag> = g.answer_tags().cloned().collect();
        for t in tags {
            self.by_tag
                .entry(t.clone())
                .or_default()
                .insert((stamp, id));
            self.dirty.insert(t);
        }
    }

    fn touch(&mut self, id: u64) {
        let Some(g) = self.event(id) else { return };
        let tags: Vec<Tag> = g.answer_tags().cloned().collect();
        self.dirty.extend(tags);
    }

    /// Re-encodes the latest answer of every tag touched since the last call.
    /// The store calls it after each batch, under the same write lock.
    pub fn refresh(&mut self) {
        let dirty: Vec<Tag> = self.dirty.drain().collect();
        for t in dirty {
            let encoded = match self.answer(&t, TimeWindow::default()) {
                Ok(loc) => Some(loc.encode()),
                Err(Miss::UnknownTag) => {
                    self.encoded_latest.remove(&t);
                    continue;
                }
                Err(_) => None,
            };
            self.encoded_latest.insert(t, encoded);
        }
    }

    /// The encoded Location answering `tag` with no time window: `Some(None)`
    /// when the tag is known but has no location, `None` when it is unknown
    /// or not refreshed yet (then ask [`Core::latest`]).
    pub fn latest_encoded(&self, tag: &Tag) -> Option<Option<&[u8]>> {
        if self.dirty.contains(tag) {
            return None;
        }
        self.encoded_latest.get(tag).map(|e| e.as_deref())
    }

    fn unindex(&mut self, id: u64) {
        let Some(g) = self.event(id) else { return };
        let stamp = g.stamp_ns;
        let tags: Vec<Tag> = g.answer_tags().cloned().collect();
        for t in tags {
            self.dirty.insert(t.clone());
            if let Some(set) = self.by_tag.get_mut(&t) {
                set.remove(&(stamp, id));
                if set.is_empty() {
                    self.by_tag.remove(&t);
                }
            }
        }
    }

    fn compatible(&self, g: &Global, e: &ObjectEvent) -> bool {
        if g.kind != e.kind || g.members.len() >= MAX_SIGHTINGS_PER_EVENT {
            return false;
        }
        if !e.tags.iter().any(|t| g.tags.contains(&t.tag)) {
            return false;
        }
        g.members.iter().all(|m| {
            m.node != e.node
                && m.stamp_ns.abs_diff(e.stamp_ns) <= self.cfg.window_ns
                && match (m.position_m, e.position_m) {
                    (Some(a), Some(b)) => distance(a, b) <= self.cfg.radius_m,
                    _ => true,
                }
        })
    }

    /// The name the store keeps `tag` under (itself unless renamed or merged).
    pub fn current_name<'a>(&'a self, tag: &'a Tag) -> &'a Tag {
        self.renamed.get(tag).unwrap_or(tag)
    }

    /// The sighting with its tags under their current names (renamed and
    /// merged ones moved, a tag scored twice kept at its best score).
    fn renamed_event<'a>(&self, e: &'a ObjectEvent) -> std::borrow::Cow<'a, ObjectEvent> {
        if !e.tags.iter().any(|t| self.renamed.contains_key(&t.tag)) {
            return std::borrow::Cow::Borrowed(e);
        }
        let mut e = e.clone();
        for t in &mut e.tags {
            t.tag = self.current_name(&t.tag).clone();
        }
        dedup_scores(&mut e.tags);
        std::borrow::Cow::Owned(e)
    }

    /// Checks a tag edit against the store, changing nothing.
    pub fn check_edit(&self, edit: &TagEdit) -> Result<u64, TagEditError> {
        let Some(set) = self.by_tag.get(&edit.tag) else {
            return Err(TagEditError::UnknownTag(edit.tag.clone(), edit.op.as_str()));
        };
        match (edit.op, &edit.into) {
            (TagEditOp::Rename, Some(into)) if self.by_tag.contains_key(into) => {
                Err(TagEditError::IntoKnown(into.clone()))
            }
            (TagEditOp::Merge, Some(into)) if !self.by_tag.contains_key(into) => {
                Err(TagEditError::IntoUnknown(into.clone()))
            }
            _ => Ok(set.len() as u64),
        }
    }

    /// Applies a tag edit [`Core::check_edit`] accepted (as on replay of
    /// the log); returns how many events answered for the tag before it.
    pub fn apply_edit(&mut self, edit: &TagEdit) -> u64 {
        let from = edit.tag.clone();
        let Some(set) = self.by_tag.remove(&from) else {
            return 0;
        };
        self.dirty.insert(from.clone());
        let n = set.len() as u64;
        let into = match (edit.op, &edit.into) {
            (TagEditOp::Rename | TagEditOp::Merge, Some(into)) => Some(into.clone()),
            _ => None,
        };
        for &(_, id) in &set {
            let Some(g) = self.event_mut(id) else {
                continue;
            };
            let mut sets = vec![&mut g.tags];
            if let Some(v) = g.verdicts.as_deref_mut() {
                sets.extend([&mut v.labels, &mut v.confirmed, &mut v.invalid]);
            }
            for names in sets {
                if names.remove(&from) {
                    if let Some(into) = &into {
                        names.insert(into.clone());
                    }
                }
            }
            for m in &mut g.members {
                match &into {
                    Some(into) => {
                        for t in &mut m.tags {
                            if t.tag == from {
                                t.tag = into.clone();
                            }
                        }
                        dedup_scores(&mut m.tags);
                    }
                    None => m.tags.retain(|t| t.tag != from),
                }
                match &into {
                    Some(into) => {
                        for t in &mut m.cloud {
                            if t.tag == from {
                                t.tag = into.clone();
                            }
                        }
                        dedup_scores(&mut m.cloud);
                    }
                    None => m.cloud.retain(|t| t.tag != from),
                }
            }
            // The event's other tags list this one in their answers.
            self.touch(id);
        }
        if let Some(into) = into {
            self.by_tag.entry(into.clone()).or_default().extend(set);
            self.dirty.insert(into.clone());
            self.renamed.remove(&into);
            for v in self.renamed.values_mut() {
                if *v == from {
                    *v = into.clone();
                }
            }
            self.renamed.insert(from.clone(), into.clone());
            // A verdict sent again under either name is still a repeat.
            self.feedback_seen = std::mem::take(&mut self.feedback_seen)
                .into_iter()
                .map(|mut k| {
                    if k.2 == from {
                        k.2 = into.clone();
                    }
                    k
                })
                .collect();
        }
        n
    }

    /// Applies one validated sighting received at `received_ns`.
    pub fn apply_event(&mut self, e: &ObjectEvent, received_ns: u64) -> Applied {
        if self.knows(&e.node, e.local_id) {
            return Applied::Duplicate;
        }
        let e = self.renamed_event(e);
        let e = e.as_ref();
        let lo = e.stamp_ns.saturating_sub(self.cfg.window_ns);
        let hi = e.stamp_ns.saturating_add(self.cfg.window_ns);
        let mut best: Option<(u64, u64)> = None;
        for ts in &e.tags {
            let Some(set) = self.by_tag.get(&ts.tag) else {
                continue;
            };
            // Nearest in time first, outwards both ways, so that the first
            // compatible event is this tag's best and the scan stops there;
            // at most MAX_MERGE_CANDIDATES are looked at, so a node flooding
            // one tag costs bounded work per sighting, not a pass
            // over every sighting in the window.
            let mut before = set.range((lo, 0)..(e.stamp_ns, 0)).rev().peekable();
            let mut after = set.range((e.stamp_ns, 0)..=(hi, u64::MAX)).peekable();
            for _ in 0..MAX_MERGE_CANDIDATES {
                let next = match (before.peek(), after.peek()) {
                    (Some(&&(b, bi)), Some(&&(a, ai))) => {
                        if (e.stamp_ns - b, bi) <= (a - e.stamp_ns, ai) {
                            before.next()
                        } else {
                            after.next()
                        }
                    }
                    (Some(_), None) => before.next(),
                    (None, Some(_)) => after.next(),
                    (None, None) => None,
                };
                let Some(&(stamp, id)) = next else { break };
                let key = (stamp.abs_diff(e.stamp_ns), id);
                match best {
                    // Farther than the best: nothing after it is nearer.
                    Some(b) if key.0 > b.0 => break,
                    // As near, but the best has the smaller id (ties go to
                    // the oldest event, as they always have).
                    Some(b) if key >= b => continue,
                    _ => {}
                }
                let Some(g) = self.event(id) else { continue };
                if self.compatible(g, e) {
                    best = Some(key);
                }
            }
        }
        let member = Member {
            node: self.names.id(&e.node),
            local_id: e.local_id,
            stamp_ns: e.stamp_ns,
            position_m: e.position_m,
            tags: e
                .tags
                .iter()
                .map(|t| TagScore {
                    tag: self.names.tag(&t.tag),
                    score: t.score,
                })
                .collect(),
            received_ns,
            placed_local_id: e.placed_local_id,
            roo: e.roo,
            cloud: Vec::new(),
        };
        let applied = if let Some((_, id)) = best {
            self.unindex(id);
            if let Some(g) = self.event_mut(id) {
                g.members.push(member);
                g.recompute();
            }
            self.index(id);
            self.merges += 1;
            Applied::Merged(id)
        } else {
            let id = self.globals.len() as u64 + 1;
            let mut g = Global {
                id,
                kind: e.kind,
                source: e.source,
                members: vec![member],
                stamp_ns: e.stamp_ns,
                position_m: e.position_m,
                tags: TagSet::default(),
                verdicts: None,
                retired_ns: None,
            };
            g.recompute();
            self.globals.push(g);
            self.index(id);
            Applied::New(id)
        };
        let node = self.names.id(&e.node);
        self.by_sighting
            .insert((node, e.local_id), applied_id(applied));
        // A further sighting of the same take (merged) retires nothing more.
        if e.kind == EventKind::Taken && matches!(applied, Applied::New(_)) {
            self.retire_for(e);
        }
        applied
    }

    /// The event holding the answer's sighting and the answer's tags (under
    /// their current names) that sighting lacks from the cloud; `Err` when
    /// applying it would change nothing.
    fn cloud_news(&self, c: &CloudSighting) -> Result<(u64, Vec<TagScore>), CloudApplied> {
        let member = self
            .by_sighting
            .get(&(c.node.clone(), c.local_id))
            .and_then(|&id| {
                let g = self.event(id)?;
                let m = g
                    .members
                    .iter()
                    .find(|m| m.node == c.node && m.local_id == c.local_id)?;
                Some((id, m))
            });
        let Some((id, m)) = member else {
            return Err(CloudApplied::UnknownSighting);
        };
        let mut news: Vec<TagScore> = c
            .tags
            .iter()
            .map(|t| TagScore {
                tag: self.current_name(&t.tag).clone(),
                score: t.score,
            })
            .filter(|t| !m.cloud.iter().any(|o| o.tag == t.tag))
            .collect();
        dedup_scores(&mut news);
        if news.is_empty() {
            return Err(CloudApplied::Unchanged(id));
        }
        Ok((id, news))
    }

    /// What [`Core::apply_cloud`] would do, changing nothing.
    pub fn check_cloud(&self, c: &CloudSighting) -> CloudApplied {
        match self.cloud_news(c) {
            Ok((id, _)) => CloudApplied::Amended(id),
            Err(outcome) => outcome,
        }
    }

    /// Applies a cloud answer for one sighting: its tags (under their
    /// current names) are united with the sighting's cloud tags and so with
    /// its event's (WIRE.md, the merge rule). Idempotent: a repeat, or an
    /// answer naming only tags the sighting has from the cloud already,
    /// changes nothing.
    pub fn apply_cloud(&mut self, c: &CloudSighting) -> CloudApplied {
        let (id, news) = match self.cloud_news(c) {
            Ok(n) => n,
            Err(outcome) => return outcome,
        };
        let news: Vec<TagScore> = news
            .into_iter()
            .map(|t| TagScore {
                tag: self.names.tag(&t.tag),
                score: t.score,
            })
            .collect();
        self.unindex(id);
        if let Some(g) = self.event_mut(id) {
            if let Some(m) = g
                .members
                .iter_mut()
                .find(|m| m.node == c.node && m.local_id == c.local_id)
            {
                m.cloud.extend(news);
            }
            g.recompute();
        }
        self.index(id);
        // The event's other tags list the new ones in their answers.
        self.touch(id);
        CloudApplied::Amended(id)
    }

    /// A `taken` sighting retires the object's current location: the
    /// placement it names, or else the newest answerable placement at or
    /// before it that carries one of its tags (at the same place where both
    /// positions are known), preferring the tag it scored highest. One take
    /// retires one object.
    fn retire_for(&mut self, e: &ObjectEvent) {
        let named = e
            .placed_local_id
            .and_then(|placed| self.by_sighting.get(&(e.node.clone(), placed)).copied());
        let target = named.or_else(|| {
            let mut tags: Vec<&TagScore> = e.tags.iter().collect();
            tags.sort_by(|a, b| b.score.total_cmp(&a.score));
            tags.into_iter().find_map(|ts| {
                let set = self.by_tag.get(&ts.tag)?;
                set.range(..=(e.stamp_ns, u64::MAX))
                    .rev()
                    .find_map(|&(_, id)| {
                        let g = self.event(id)?;
                        let here = match (g.position_m, e.position_m) {
                            (Some(a), Some(b)) => distance(a, b) <= self.cfg.radius_m,
                            _ => true,
                        };
                        (g.answerable(&ts.tag) && here).then_some(id)
                    })
            })
        });
        if let Some(id) = target {
            if let Some(g) = self.event_mut(id) {
                if g.kind == EventKind::Placed && g.retired_ns.is_none() {
                    g.retired_ns = Some(e.stamp_ns);
                }
            }
            self.touch(id);
        }
    }

    /// The newest answerable event carrying `tag` in `window`.
    pub fn latest(&self, tag: &Tag, window: TimeWindow) -> Result<&Global, Miss> {
        self.latest_since(tag, window).map(|(g, _)| g)
    }

    /// The answer to `objects/<tag>` in `window`: the newest answerable
    /// event as a Location, its place in words, and the newest `taken`
    /// sighting of the tag after it (in the window), which says the object
    /// may have moved since.
    pub fn answer(&self, tag: &Tag, window: TimeWindow) -> Result<Location, Miss> {
        let (g, take) = self.latest_since(tag, window)?;
        let mut loc = self.location_of(g, tag);
        loc.taken_since = take.map(|t| {
            let mut nodes: Vec<Id> = Vec::new();
            for m in &t.members {
                if !nodes.contains(&m.node) {
                    nodes.push(m.node.clone());
                }
            }
            TakenSince {
                event_id: t.id,
                stamp_ns: t.stamp_ns,
                nodes,
                place: self.place_of(t.position_m),
            }
        });
        Ok(loc)
    }

    /// The newest answerable event carrying `tag` in `window`, and the
    /// newest `taken` event of the tag newer than it.
    fn latest_since(
        &self,
        tag: &Tag,
        window: TimeWindow,
    ) -> Result<(&Global, Option<&Global>), Miss> {
        let set = self.by_tag.get(tag).ok_or(Miss::UnknownTag)?;
        let mut seen = false;
        let mut taken: Option<&Global> = None;
        let mut invalid = 0;
        for &(_, id) in set.range(window.range()).rev() {
            let Some(g) = self.event(id) else { continue };
            seen = true;
            if g.answerable(tag) {
                return Ok((g, taken));
            }
            if g.invalid().contains(tag) {
                invalid += 1;
            } else if g.kind == EventKind::Taken && taken.is_none() {
                taken = Some(g);
            }
        }
        let taken_ns = taken.map(|g| g.stamp_ns);
        if seen {
            Err(Miss::NoLocation { taken_ns, invalid })
        } else {
            Err(Miss::NoneInFrame)
        }
    }

    /// Events carrying `tag` in `window`, newest first, at most `limit`; and
    /// whether more matched.
    pub fn history(
        &self,
        tag: &Tag,
        window: TimeWindow,
        limit: usize,
        include_invalid: bool,
    ) -> Result<(Vec<&Global>, bool), Miss> {
        let set = self.by_tag.get(tag).ok_or(Miss::UnknownTag)?;
        let mut out = Vec::new();
        let mut more = false;
        for &(_, id) in set.range(window.range()).rev() {
            let Some(g) = self.event(id) else { continue };
            if !include_invalid && g.invalid().contains(tag) {
                continue;
            }
            if out.len() == limit {
                more = true;
                break;
            }
            out.push(g);
        }
        Ok((out, more))
    }

    /// Checks feedback against this store and works out what to forward.
    pub fn resolve_feedback(
        &self,
        tag: &Tag,
        mut fb: Feedback,
        received_ns: u64,
    ) -> Result<ResolvedFeedback, FeedbackError> {
        // Under the names the store keeps now (a renamed tag's old name
        // still reaches its events).
        let tag = &self.current_name(tag).clone();
        if let Some(label) = &mut fb.label {
            *label = self.current_name(label).clone();
        }
        // Unstamped feedback is stamped with its reception for the nodes, but
        // deduplicated without a stamp: the same unstamped verdict sent again
        // (a replayed recording) is applied once.
        let stamped = fb.stamp_ns.is_some();
        let stamp_ns = *fb.stamp_ns.get_or_insert(received_ns);
        let key_stamp = stamped.then_some(stamp_ns);
        // The sighting decides: `event_id` is the id in the store the user
        // was shown, which need not be this one.
        let event_id = self
            .event_of(&fb.sighting)
            .ok_or_else(|| FeedbackError::UnknownEvent {
                node: fb.sighting.node.clone(),
                local_id: fb.sighting.local_id,
                event_id: fb.event_id,
            })?;
        let Some(g) = self.event(event_id) else {
            return Err(FeedbackError::UnknownOther(event_id.to_string()));
        };
        if !g.carries(tag) && fb.verdict != Verdict::Label {
            return Err(FeedbackError::TagNotOnEvent {
                event_id,
                tag: tag.clone(),
            });
        }
        let other_event_id = if fb.verdict.is_pair() {
            let other = fb
                .other_sighting
                .as_ref()
                .and_then(|s| self.event_of(s))
                .or_else(|| {
                    fb.other_event_id
                        .and_then(|id| self.event(id).map(|g| g.id))
                })
                .ok_or_else(|| {
                    FeedbackError::UnknownOther(match (&fb.other_sighting, fb.other_event_id) {
                        (Some(s), _) => format!("sighting ({}, {})", s.node, s.local_id),
                        (None, Some(id)) => format!("event id {id}"),
                        (None, None) => "none given".into(),
                    })
                })?;
            if other == event_id {
                return Err(FeedbackError::SameEvent(event_id));
            }
            Some(other)
        } else {
            None
        };
        let key: FeedbackKey = (
            fb.sighting.node.clone(),
            fb.sighting.local_id,
            tag.clone(),
            fb.verdict.as_str(),
            fb.label.clone(),
            other_event_id,
            key_stamp,
        );
        let duplicate = self.feedback_seen.contains(&key);
        if let (false, Verdict::Label, Some(label)) = (duplicate, fb.verdict, &fb.label) {
            if !g.labels().contains(label) && g.labels().len() >= MAX_LABELS_PER_EVENT {
                return Err(FeedbackError::TooManyLabels {
                    event_id,
                    label: label.clone(),
                });
            }
        }
        let other_sightings: Vec<Sighting> = other_event_id
            .and_then(|id| self.event(id))
            .map(|o| o.location(tag).sightings)
            .unwrap_or_default();
        let mut forwards: Vec<(Id, EdgeFeedback)> = Vec::new();
        if !duplicate {
            let mut nodes: Vec<&Id> = g.members.iter().map(|m| &m.node).collect();
            if let Some(o) = other_event_id.and_then(|id| self.event(id)) {
                // A must-link or cannot-link concerns the other event's nodes too.
                nodes.extend(o.members.iter().map(|m| &m.node));
            }
            nodes.sort();
            nodes.dedup();
            for node in nodes {
                forwards.push((
                    node.clone(),
                    EdgeFeedback {
                        tag: tag.clone(),
                        event_id,
                        local_ids: g
                            .members
                            .iter()
                            .filter(|m| &m.node == node)
                            .map(|m| m.local_id)
                            .collect(),
                        verdict: fb.verdict,
                        label: fb.label.clone(),
                        other_event_id,
                        other_sightings: other_sightings.clone(),
                        stamp_ns,
                        forward_id: None,
                    },
                ));
            }
        }
        fb.event_id = event_id;
        if let Some(o) = other_event_id {
            fb.other_event_id = Some(o);
        }
        Ok(ResolvedFeedback {
            tag: tag.clone(),
            stamped,
            feedback: fb,
            event_id,
            other_event_id,
            duplicate,
            forwards,
        })
    }

    /// Applies resolved feedback (a duplicate changes nothing).
    pub fn apply_feedback(&mut self, r: &ResolvedFeedback) {
        if r.duplicate {
            return;
        }
        let fb = &r.feedback;
        let key = |stamp: Option<u64>| {
            (
                fb.sighting.node.clone(),
                fb.sighting.local_id,
                r.tag.clone(),
                fb.verdict.as_str(),
                fb.label.clone(),
                r.other_event_id,
                stamp,
            )
        };
        // Seen with the stamp it was recorded under, and, when the sender
        // left it out, also as "unstamped".
        self.feedback_applied += 1;
        self.feedback_seen.insert(key(fb.stamp_ns));
        if !r.stamped {
            self.feedback_seen.insert(key(None));
        }
        let id = r.event_id;
        self.touch(id);
        match fb.verdict {
            Verdict::Invalid => {
                if let Some(g) = self.event_mut(id) {
                    let v = g.verdicts_mut();
                    v.invalid.insert(r.tag.clone());
                    v.confirmed.remove(&r.tag);
                }
            }
            Verdict::Valid => {
                if let Some(g) = self.event_mut(id) {
                    let v = g.verdicts_mut();
                    v.confirmed.insert(r.tag.clone());
                    v.invalid.remove(&r.tag);
                }
            }
            Verdict::Label => {
                if let Some(label) = &fb.label {
                    // Incremental: only the label joins the tag index (the
                    // event's stamp and its other tags are unchanged); the
                    // event's other tags were marked for refresh above, as
                    // their answers list the labels. At most
                    // MAX_LABELS_PER_EVENT labels (resolve_feedback refuses
                    // more), so this work is bounded per input.
                    let Some(g) = self.event_mut(id) else { return };
                    let stamp = g.stamp_ns;
                    let new = !g.carries(label);
                    let v = g.verdicts_mut();
                    v.labels.insert(label.clone());
                    v.confirmed.insert(label.clone());
                    v.invalid.remove(label);
                    if new {
                        self.by_tag
                            .entry(label.clone())
                            .or_default()
                            .insert((stamp, id));
                    }
                    self.dirty.insert(label.clone());
                }
            }
            Verdict::Same | Verdict::Different => {
                if let Some(other) = r.other_event_id {
                    self.pairs.push((id, other, fb.verdict == Verdict::Same));
                }
            }
        }
    }
}

/// Keeps one score per tag, the best, in first-seen order.
fn dedup_scores(tags: &mut Vec<TagScore>) {
    let mut out: Vec<TagScore> = Vec::with_capacity(tags.len());
    for t in tags.drain(..) {
        match out.iter_mut().find(|o| o.tag == t.tag) {
            Some(o) => o.score = o.score.max(t.score),
            None => out.push(t),
        }
    }
    *tags = out;
}

fn applied_id(a: Applied) -> u64 {
    match a {
        Applied::New(id) | Applied::Merged(id) => id,
        Applied::Duplicate => 0,
    }
}

fn distance(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}
