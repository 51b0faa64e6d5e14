//! Messages of active search (Tier 2), by direction:
//!
//! - `manager_to_agent`: [`SearchRequest`] (a `get` on `agents/<agent>/search`);
//! - `agent_to_manager`: [`AgentCaps`] (`agents/<agent>/caps`), [`SearchAccepted`]
//!   (the reply to a request), [`SearchProgress`] (`agents/<agent>/progress`);
//! - `agent_to_all`: [`TagReads`] (`agents/<agent>/rfid`);
//! - `person_to_agent`: [`EStop`] (`agents/<agent>/estop`, `estop`);
//! - `home_to_person`: [`Notice`] (`notify`, and the reply to `search/<tag>`).
//!
//! Every decoder validates ranges and sizes and names the field at fault.

use ciborium::value::Value;
use serde::{Deserialize, Serialize};

use crate::codec::{
    self, bad, messages, or_default, present, range, short, tag_or_unset, Checks, Wire,
};
use crate::error::WireError;
use crate::ids::{Id, Tag};
use crate::wire::Sighting;

/// Most history kernels a request may carry.
pub const MAX_HISTORY: usize = 64;
/// Most reads in one [`TagReads`].
pub const MAX_READS: usize = 256;
/// Most cells a capabilities visibility map may describe.
pub const MAX_CELLS: u64 = 64 * 1024 * 1024;
/// Longest search a request may ask for, seconds.
pub const MAX_SEARCH_S: f64 = 86_400.0;
/// Longest owner token key a request may name, bytes.
pub const MAX_OWNER_KEY: usize = 256;

messages!(
    AgentCaps,
    SearchRequest,
    SearchAccepted,
    SearchProgress,
    Notice,
    SearchCancel,
    TagReads,
    FamilyAuth,
    EStop,
);

/// What kind of agent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AgentKind {
    /// A ceiling PTZ camera.
    Ptz,
    /// A mobile robot.
    Robot,
    /// A fixed RFID reader.
    Rfid,
}

impl AgentKind {
    /// As on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            AgentKind::Ptz => "ptz",
            AgentKind::Robot => "robot",
            AgentKind::Rfid => "rfid",
        }
    }
}

/// `homeseek/<home>/agents/<agent>/caps`: what an agent is and can see.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AgentCaps {
    /// The agent (equals the key's `<agent>`).
    pub agent: Id,
    /// Its kind.
    pub kind: AgentKind,
    /// Its sensors: `camera`, `depth`, `rfid`.
    pub sensors: Vec<String>,
    /// The map it searches (its `name`).
    pub map: String,
    /// Its probability grid: cell size, metres, and shape.
    pub res_m: f64,
    /// Cells along x.
    pub nx: u64,
    /// Cells along y.
    pub ny: u64,
    /// Layers.
    pub layers: u64,
    /// Its visibility map `M_c`: one bit per cell, cell `i` at bit `i % 8` of byte `i / 8`.
    #[serde(with = "codec::bytes")]
    pub visible: Vec<u8>,
    /// Top speed, m/s (0 for a fixed camera).
    pub speed_m_s: f64,
    /// Widest horizontal field of view, degrees.
    pub hfov_deg: f64,
    /// Whether it is searching now.
    pub busy: bool,
    /// The search it is running, if any: its id and tag (for `homeseek
    /// search --cancel`). On the wire the two fields `search_id` and
    /// `search_tag`, both or neither.
    #[serde(skip)]
    pub running: Option<(u64, Tag)>,
    /// What it has learned of its team's limits on this map and grid, kept
    /// across searches (absent where it keeps no state, or learned nothing).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub learned: Option<LearnedLimits>,
}

/// The most agents a [`LearnedLimits`] names in each list.
pub const MAX_LEARNED_AGENTS: usize = 64;

/// What an agent has learned of its team (chapter 6's limits), for people
/// (`homeseek nodes`) and tools.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct LearnedLimits {
    /// Searches it has learned from.
    pub searches: u64,
    /// Agents whose reach (where they look) it has learned.
    pub reach_of: Vec<Id>,
    /// Agents it has seen look at the object and miss it.
    pub misses_of: Vec<Id>,
    /// Why what it stored is not used, where it is refused (the file and
    /// what is wrong with it); the file is kept as it is.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub refused: Option<String>,
}

impl AgentCaps {
    /// Cells of its grid.
    pub fn cells(&self) -> u64 {
        self.nx * self.ny * self.layers
    }
    /// Whether it sees cell `i`.
    pub fn sees(&self, i: usize) -> bool {
        self.visible
            .get(i / 8)
            .is_some_and(|b| b >> (i % 8) & 1 == 1)
    }
    /// Packs a visibility map into bits.
    pub fn pack(visible: &[bool]) -> Vec<u8> {
        let mut out = vec![0u8; visible.len().div_ceil(8)];
        for (i, v) in visible.iter().enumerate() {
            if *v {
                out[i / 8] |= 1 << (i % 8);
            }
        }
        out
    }
}

const SENSORS: [&str; 3] = ["camera", "depth", "rfid"];

impl Wire for AgentCaps {
    fn validate(&mut self, c: &mut Checks<'_>) -> Result<(), WireError> {
        for (i, s) in self.sensors.iter().enumerate() {
            if !SENSORS.contains(&s.as_str()) {
                let detail = format!("is `{s}`; expected one of {}", SENSORS.join(", "));
                return Err(bad(format!("sensors[{i}]"), detail));
            }
        }
        short("map", &self.map, 128)?;
        range("res_m", self.res_m, 0.005, 1.0)?;
        let (nx, ny, layers) = (self.nx, self.ny, self.layers);
        let cells = nx.checked_mul(ny).and_then(|c| c.checked_mul(layers));
        if !cells.is_some_and(|c| c > 0 && c <= MAX_CELLS) {
            let detail = format!("{nx} × {ny} × {layers} cells: give 1 to {MAX_CELLS}");
            return Err(bad("nx", detail));
        }
        let need = cells.unwrap_or(0).div_ceil(8) as usize;
        if self.visible.len() != need {
            let detail = format!(
                "has {} bytes; {need} are needed for the grid",
                self.visible.len()
            );
            return Err(bad("visible", detail));
        }
        range("speed_m_s", self.speed_m_s, 0.0, 1.0)?;
        range("hfov_deg", self.hfov_deg, 0.1, 60.0)?;
        if let Some(l) = &self.learned {
            codec::at_most("learned.reach_of", l.reach_of.len(), MAX_LEARNED_AGENTS)?;
            codec::at_most("learned.misses_of", l.misses_of.len(), MAX_LEARNED_AGENTS)?;
            if let Some(r) = &l.refused {
                short("learned.refused", r, 512)?;
            }
        }
        let id = c.take::<Option<u64>>("search_id")?;
        let tag = c.take::<Option<Tag>>("search_tag")?;
        self.running = match (id, tag) {
            (Some(id), Some(tag)) => Some((id, tag)),
            (None, None) => None,
            (Some(_), None) => return Err(bad("search_tag", "is required with search_id")),
            (None, Some(_)) => return Err(bad("search_id", "is required with search_tag")),
        };
        Ok(())
    }
    fn extra_fields(&self) -> Vec<(&'static str, Value)> {
        match &self.running {
            Some((id, tag)) => vec![
                ("search_id", Value::Integer((*id).into())),
                ("search_tag", Value::Text(tag.as_str().to_owned())),
            ],
            None => Vec::new(),
        }
    }
}

/// A past sighting of the tag, for the prior's history kernels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HistoryKernel {
    /// Where it was seen, metres.
    #[serde(deserialize_with = "present")]
    pub position_m: [f64; 3],
    /// How long ago, seconds.
    pub age_s: f64,
}

/// Which planner.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum StrategyName {
    /// Information gain only.
    S1,
    /// Information gain and travel cost (the default).
    #[default]
    S2,
}

impl StrategyName {
    /// As on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            StrategyName::S1 => "s1",
            StrategyName::S2 => "s2",
        }
    }
}

/// `get homeseek/<home>/agents/<agent>/search` with this payload: search
/// for a tag (or, with `dry_run`, only say how well it could).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SearchRequest {
    /// The requester's id of the search (progress carries it).
    pub search_id: u64,
    /// What to look for.
    pub tag: Tag,
    /// Its object class, for the map's placement prior (the tag itself by default).
    #[serde(deserialize_with = "tag_or_unset")]
    pub class: Tag,
    /// Past sightings (at most [`MAX_HISTORY`]).
    #[serde(deserialize_with = "or_default")]
    pub history: Vec<HistoryKernel>,
    /// Planner.
    #[serde(deserialize_with = "or_default")]
    pub strategy: StrategyName,
    /// Give up after this many simulated seconds (at most [`MAX_SEARCH_S`]).
    pub limit_s: f64,
    /// Only estimate; do not move.
    #[serde(deserialize_with = "or_default")]
    pub dry_run: bool,
    /// Plan without the teammates' limits the agent has learned (chapter
    /// 6's S2 rather than S3); it still learns from the search.
    #[serde(
        deserialize_with = "or_default",
        skip_serializing_if = "std::ops::Not::not"
    )]
    pub no_limits: bool,
    /// When asked, UNIX ns.
    pub stamp_ns: u64,
    /// The owner's liveliness token (`search/<search_id>/owner`, or the
    /// asking node's `nodes/<role>/<node>`): when it goes, the search stops.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub owner: Option<String>,
    /// The search stops this many real seconds after it started (for an
    /// owner that holds no token), at most [`MAX_SEARCH_S`].
    #[serde(skip_serializing_if = "Option::is_none")]
    pub wait_s: Option<f64>,
}

impl SearchRequest {
    /// A real request needs an owner token or a wait: a search nobody waits
    /// for must end by itself.
    pub fn is_owned(&self) -> bool {
        self.owner.is_some() || self.wait_s.is_some()
    }
}

/// Checks that `key` is a liveliness key a search owner may hold: a
/// concrete `homeseek/<home>/search/<search_id>/owner` or
/// `homeseek/<home>/nodes/<role>/<node>`.
pub fn check_owner_key(field: &str, key: &str) -> Result<(), WireError> {
    short(field, key, MAX_OWNER_KEY)?;
    let owner = crate::keys::SearchOwnerKey::parse(key).map(|_| ());
    let node = crate::keys::NodeAliveKey::parse(key).map(|_| ());
    if owner.is_ok() || node.is_ok() {
        return Ok(());
    }
    Err(bad(
        field,
        format!(
            "`{key}` is not an owner token: give homeseek/<home>/search/<search_id>/owner or homeseek/<home>/nodes/<role>/<node>"
        ),
    ))
}

/// A search of more than 0 and at most [`MAX_SEARCH_S`] seconds.
fn search_seconds(field: &str, s: f64) -> Result<(), WireError> {
    if !(s > 0.0 && s <= MAX_SEARCH_S) {
        let detail = format!("{s}: give more than 0 and at most {MAX_SEARCH_S} s");
        return Err(bad(field, detail));
    }
    Ok(())
}

impl Wire for SearchRequest {
    fn validate(&mut self, c: &mut Checks<'_>) -> Result<(), WireError> {
        if self.class.as_str().is_empty() {
            self.class = self.tag.clone();
        }
        codec::at_most("history", self.history.len(), MAX_HISTORY)?;
        for (i, h) in self.history.iter().enumerate() {
            let at = format!("history[{i}]");
            codec::position(&format!("{at}.position_m"), Some(&h.position_m))?;
            range(format!("{at}.age_s"), h.age_s, 0.0, 1e10)?;
        }
        search_seconds("limit_s", self.limit_s)?;
        c.stamp("stamp_ns", self.stamp_ns)?;
        if let Some(o) = &self.owner {
            check_owner_key("owner", o)?;
        }
        if let Some(w) = self.wait_s {
            search_seconds("wait_s", w)?;
        }
        if !self.dry_run && !self.is_owned() {
            return Err(bad(
                "owner",
                "a search needs an owner token or wait_s, so that it stops when nobody waits for it",
            ));
        }
        Ok(())
    }
}

/// The agent's reply to a [`SearchRequest`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SearchAccepted {
    /// The request's id.
    pub search_id: u64,
    /// The agent.
    pub agent: Id,
    /// Whether it started (false for a dry run).
    pub started: bool,
    /// Prior mass it can see, 0..1.
    pub visible_mass: f64,
    /// Its estimate of the time to look over what it sees, seconds.
    pub expected_time_s: f64,
    /// Expected detections per second of search: the selection score.
    pub utility_per_s: f64,
}

impl Wire for SearchAccepted {
    fn validate(&mut self, _c: &mut Checks<'_>) -> Result<(), WireError> {
        range("visible_mass", self.visible_mass, 0.0, 1.0 + 1e-9)?;
        range("expected_time_s", self.expected_time_s, 0.0, 1e12)?;
        range("utility_per_s", self.utility_per_s, 0.0, 1e12)
    }
}

/// Where a search stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum SearchState {
    /// Still looking.
    Running,
    /// Found, confirmed and localised.
    Found,
    /// Looked everywhere it can see.
    Exhausted,
    /// Ran out of time.
    TimedOut,
    /// Sees none of the prior's mass.
    NothingVisible,
    /// Could not go on (a driver failed).
    Failed,
    /// Stopped because its owner cancelled, went away, or its wait ran out.
    Cancelled,
}

impl SearchState {
    /// As on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            SearchState::Running => "running",
            SearchState::Found => "found",
            SearchState::Exhausted => "exhausted",
            SearchState::TimedOut => "timed_out",
            SearchState::NothingVisible => "nothing_visible",
            SearchState::Failed => "failed",
            SearchState::Cancelled => "cancelled",
        }
    }
    /// Whether the search is over.
    pub fn is_final(self) -> bool {
        self != SearchState::Running
    }
}

/// `homeseek/<home>/agents/<agent>/progress`: a search's state after a step, and its end.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SearchProgress {
    /// The request's id.
    pub search_id: u64,
    /// The agent.
    pub agent: Id,
    /// What it looks for.
    pub tag: Tag,
    /// When, UNIX ns.
    pub stamp_ns: u64,
    /// Where it stands.
    pub state: SearchState,
    /// Simulated (or real) seconds since it began.
    pub elapsed_s: f64,
    /// Probability the target is still unfound given every look so far, 0..1.
    pub residual: f64,
    /// Looks taken.
    pub looks: u64,
    /// Where it was found, metres.
    pub position_m: Option<[f64; 3]>,
    /// The sighting it reported to the store (its image is served under it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sighting: Option<Sighting>,
    /// For people: what happened.
    pub detail: String,
}

impl Wire for SearchProgress {
    fn validate(&mut self, c: &mut Checks<'_>) -> Result<(), WireError> {
        c.stamp("stamp_ns", self.stamp_ns)?;
        range("elapsed_s", self.elapsed_s, 0.0, 1e9)?;
        range("residual", self.residual, 0.0, 1.0 + 1e-9)?;
        codec::position("position_m", self.position_m.as_ref())?;
        short("detail", &self.detail, 1024)
    }
}

/// How a search ended, as the person is told.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Found: the store knew, or an agent found it.
    Found,
    /// Looked for and not found.
    NotFound,
    /// Nothing could look: no gateway, store or agent answered.
    Unreachable,
    /// Stopped by its owner, or its wait ran out.
    Cancelled,
}

impl Outcome {
    /// As on the wire.
    pub fn as_str(self) -> &'static str {
        match self {
            Outcome::Found => "found",
            Outcome::NotFound => "not_found",
            Outcome::Unreachable => "unreachable",
            Outcome::Cancelled => "cancelled",
        }
    }
}

/// Until [`Notice`]'s validation reads `outcome` (it depends on `found`).
fn not_found() -> Outcome {
    Outcome::NotFound
}

/// `homeseek/<home>/notify` (and the reply to `search/<tag>`): what the
/// home tells the person about a search.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Notice {
    /// When, UNIX ns.
    pub stamp_ns: u64,
    /// What was looked for.
    pub tag: Tag,
    /// Whether it was found (the same as `outcome == Found`).
    pub found: bool,
    /// How the search ended (older senders leave it out: then `found`
    /// says found or not found).
    #[serde(skip_deserializing, default = "not_found")]
    pub outcome: Outcome,
    /// The active search's id, where one ran.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub search_id: Option<u64>,
    /// The tier that answered: 1 the store, 2 an active search.
    pub tier: u8,
    /// Who answered: `store` or the agent's id; absent when nobody did.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub by: Option<String>,
    /// Where, metres.
    pub position_m: Option<[f64; 3]>,
    /// Where, in words (the piece of furniture).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub place: Option<String>,
    /// The sighting behind it (its crop and image are served under it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub sighting: Option<Sighting>,
    /// Residual probability it is somewhere unsearched, for a search that failed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub residual: Option<f64>,
    /// The message for the person.
    pub text: String,
}

impl Wire for Notice {
    fn validate(&mut self, c: &mut Checks<'_>) -> Result<(), WireError> {
        c.stamp("stamp_ns", self.stamp_ns)?;
        self.outcome = match c.take::<Option<Outcome>>("outcome")? {
            Some(o) => o,
            None if self.found => Outcome::Found,
            None => Outcome::NotFound,
        };
        if self.found != (self.outcome == Outcome::Found) {
            let detail = format!("is `{}` but found is {}", self.outcome.as_str(), self.found);
            return Err(bad("outcome", detail));
        }
        if !(1..=3).contains(&self.tier) {
            return Err(bad("tier", format!("{}: give 1, 2 or 3", self.tier)));
        }
        if let Some(by) = &self.by {
            short("by", by, 64)?;
        }
        codec::position("position_m", self.position_m.as_ref())?;
        if let Some(place) = &self.place {
            short("place", place, 256)?;
        }
        if let Some(r) = self.residual {
            range("residual", r, 0.0, 1.0 + 1e-9)?;
        }
        short("text", &self.text, 2048)
    }
}

/// `put homeseek/<home>/search/<search_id>/cancel`: stop every agent of
/// the search. Agents answer with a final SearchProgress in state
/// `cancelled`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SearchCancel {
    /// The search (equals the key's `<search_id>`).
    pub search_id: u64,
    /// Who stopped it, for people (`homeseek search on laptop (pid 4242)`).
    pub by: String,
    /// Why, for people (`Ctrl-C`, `its wait of 600 s ran out`).
    pub reason: String,
    /// When, UNIX ns. Informational only: a cancel from a host whose clock
    /// is off must still stop the search, so no future-stamp rule.
    pub stamp_ns: u64,
}

impl Wire for SearchCancel {
    fn validate(&mut self, _c: &mut Checks<'_>) -> Result<(), WireError> {
        short("by", &self.by, 128)?;
        short("reason", &self.reason, 256)
    }
}

/// The payload of a get on `homeseek/<home>/family/search/<tag>`: who asks
/// from outside the home, and proof that they hold the search token the
/// home issued them at enrolment (`homeseek deploy add-member`). The token
/// itself never crosses: `mac` is HMAC-SHA256 keyed with it over the home,
/// the tag, the member, `stamp_ns` and the get's parameters (see
/// `homeseek_manager::family::mac`), so the cloud, which relays the get and
/// sees it, can neither make one nor change one, and the gateway refuses a
/// stale or repeated one. The gateway sees every get from the cloud as the
/// cloud router's certificate; this is what tells a family member from a
/// cloud service.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct FamilyAuth {
    /// The member's name, as enrolled.
    pub member: Id,
    /// When the member asked, UNIX ns (the gateway allows a minute either way).
    pub stamp_ns: u64,
    /// The request's HMAC-SHA256, 64 lower-case hex digits.
    pub mac: String,
}

impl Wire for FamilyAuth {
    fn validate(&mut self, _c: &mut Checks<'_>) -> Result<(), WireError> {
        if self.mac.len() != 64
            || !self
                .mac
                .chars()
                .all(|c| c.is_ascii_digit() || ('a'..='f').contains(&c))
        {
            return Err(crate::codec::bad("mac", "give 64 lower-case hex digits"));
        }
        Ok(())
    }
}

/// One RFID tag read.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Read {
    /// The EPC, lower-case hex (8 to 62 digits, even).
    pub epc: String,
    /// Peak signal strength, dBm.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rssi_dbm: Option<i8>,
    /// The antenna that read it.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub antenna: Option<u16>,
}

/// `homeseek/<home>/agents/<agent>/rfid`: one inventory round's reads.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct TagReads {
    /// The reader.
    pub reader: Id,
    /// When, UNIX ns.
    pub stamp_ns: u64,
    /// Where the antenna was, metres, when the reader moves.
    pub reads: Vec<Read>,
}

impl Wire for TagReads {
    fn validate(&mut self, c: &mut Checks<'_>) -> Result<(), WireError> {
        c.stamp("stamp_ns", self.stamp_ns)?;
        codec::at_most("reads", self.reads.len(), MAX_READS)?;
        for (i, r) in self.reads.iter_mut().enumerate() {
            r.epc.make_ascii_lowercase();
            let epc = &r.epc;
            if !(8..=62).contains(&epc.len())
                || epc.len() % 2 != 0
                || !epc.bytes().all(|c| c.is_ascii_hexdigit())
            {
                let detail = format!("`{epc}` is not an EPC (8 to 62 hex digits, even)");
                return Err(bad(format!("reads[{i}].epc"), detail));
            }
        }
        Ok(())
    }
}

/// Longest `by` an [`EStop`] may carry, bytes.
pub const MAX_ESTOP_BY: usize = 128;

/// `homeseek/<home>/agents/<agent>/estop` (one robot) and
/// `homeseek/<home>/estop` (every robot of the home): stop now, or
/// release a stop. A robot agent obeys within 100 ms: zero velocity, its
/// goal cancelled, its search failed; it stays stopped until released.
/// A payload that does not decode on an e-stop key stops it too: an
/// e-stop is never ignored for being malformed.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct EStop {
    /// Stop (true) or release (false).
    pub engaged: bool,
    /// Who or what asked (a person, a console, a bumper), for the log.
    #[serde(default)]
    pub by: String,
    /// When, UNIX ns.
    pub stamp_ns: u64,
}

impl Wire for EStop {
    fn validate(&mut self, c: &mut Checks<'_>) -> Result<(), WireError> {
        c.stamp("stamp_ns", self.stamp_ns)?;
        short("by", &self.by, MAX_ESTOP_BY)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::{DecodeCtx, Message};

    // Builders of raw CBOR values, to break messages field by field.
    fn f(x: f64) -> Value {
        Value::Float(x)
    }
    fn t(s: &str) -> Value {
        Value::Text(s.into())
    }
    fn opt_pos(p: &Option<[f64; 3]>) -> Value {
        p.map_or(Value::Null, |p| Value::Array(p.map(f).to_vec()))
    }
    #[derive(Default)]
    struct MapBuilder(Vec<(Value, Value)>);
    impl MapBuilder {
        fn new() -> Self {
            Self::default()
        }
        fn put(mut self, key: &str, value: Value) -> Self {
            self.0.push((t(key), value));
            self
        }
        fn build(self) -> Value {
            Value::Map(self.0)
        }
    }
    trait ToValue {
        fn to_value(&self) -> Value;
    }
    impl<M: Message> ToValue for M {
        fn to_value(&self) -> Value {
            ciborium::from_reader(&self.encode()[..]).unwrap()
        }
    }
    mod cbor {
        pub fn encode(v: &ciborium::value::Value) -> Vec<u8> {
            let mut out = Vec::new();
            ciborium::into_writer(v, &mut out).unwrap();
            out
        }
    }

    fn id(s: &str) -> Id {
        Id::new(s).unwrap()
    }
    fn tag(s: &str) -> Tag {
        Tag::new(s).unwrap()
    }

    fn roundtrip<T: Message + PartialEq + std::fmt::Debug>(m: &T) {
        let back = T::decode(&m.encode(), &DecodeCtx::trusting()).unwrap();
        assert_eq!(&back.msg, m);
        assert!(back.unknown_fields.is_empty());
    }

    fn request() -> SearchRequest {
        SearchRequest {
            search_id: 7,
            tag: tag("book"),
            class: tag("book"),
            history: vec![HistoryKernel {
                position_m: [1.0, 2.0, 0.8],
                age_s: 3600.0,
            }],
            strategy: StrategyName::S2,
            limit_s: 600.0,
            dry_run: true,
            no_limits: false,
            stamp_ns: 1,
            owner: Some("homeseek/home/search/7/owner".into()),
            wait_s: Some(600.0),
        }
    }

    #[test]
    fn every_message_round_trips() {
        let visible = AgentCaps::pack(&[true, false, true, true, false, false, false, false, true]);
        let caps = AgentCaps {
            agent: id("robot-1"),
            kind: AgentKind::Robot,
            sensors: vec!["camera".into(), "depth".into(), "rfid".into()],
            map: "LPR-1".into(),
            res_m: 0.05,
            nx: 3,
            ny: 3,
            layers: 1,
            visible,
            speed_m_s: 0.4,
            hfov_deg: 58.0,
            busy: false,
            running: None,
            learned: None,
        };
        assert!(caps.sees(0) && !caps.sees(1) && caps.sees(8) && !caps.sees(9));
        roundtrip(&caps);
        roundtrip(&AgentCaps {
            busy: true,
            running: Some((7, tag("book"))),
            ..caps.clone()
        });
        roundtrip(&AgentCaps {
            learned: Some(LearnedLimits {
                searches: 12,
                reach_of: vec![id("ptz-se"), id("robot-1")],
                misses_of: vec![id("robot-1")],
                refused: None,
            }),
            ..caps.clone()
        });
        roundtrip(&AgentCaps {
            learned: Some(LearnedLimits {
                searches: 0,
                reach_of: Vec::new(),
                misses_of: Vec::new(),
                refused: Some("limits-robot-1-lpr-1-50mm.cbor: version 0".into()),
            }),
            ..caps.clone()
        });
        roundtrip(&request());
        roundtrip(&SearchRequest {
            no_limits: true,
            ..request()
        });
        roundtrip(&SearchCancel {
            search_id: 7,
            by: "homeseek search (pid 42)".into(),
            reason: "Ctrl-C".into(),
            stamp_ns: 3,
        });
        roundtrip(&SearchAccepted {
            search_id: 7,
            agent: id("ptz-1"),
            started: true,
            visible_mass: 0.6,
            expected_time_s: 120.0,
            utility_per_s: 0.004,
        });
        roundtrip(&SearchProgress {
            search_id: 7,
            agent: id("ptz-1"),
            tag: tag("book"),
            stamp_ns: 5,
            state: SearchState::Found,
            elapsed_s: 42.0,
            residual: 0.3,
            looks: 12,
            position_m: Some([1.0, 2.0, 0.8]),
            sighting: Some(Sighting {
                node: id("ptz-1"),
                local_id: 1,
            }),
            detail: "found on desk".into(),
        });
        roundtrip(&Notice {
            stamp_ns: 5,
            tag: tag("book"),
            found: true,
            outcome: Outcome::Found,
            search_id: Some(7),
            tier: 2,
            by: Some("ptz-1".into()),
            position_m: Some([1.0, 2.0, 0.8]),
            place: Some("on desk-1".into()),
            sighting: None,
            residual: None,
            text: "The book is on desk-1.".into(),
        });
        roundtrip(&TagReads {
            reader: id("robot-1"),
            stamp_ns: 9,
            reads: vec![Read {
                epc: "300833b2ddd9014000000001".into(),
                rssi_dbm: Some(-55),
                antenna: Some(1),
            }],
        });
    }

    fn with(m: &SearchRequest, key: &str, v: Value) -> Vec<u8> {
        let Value::Map(mut items) = m.to_value() else {
            unreachable!()
        };
        items.retain(|(k, _)| k.as_text() != Some(key));
        items.push((Value::Text(key.into()), v));
        cbor::encode(&Value::Map(items))
    }

    #[test]
    fn bad_requests_name_the_field() {
        let r = request();
        for (key, v, needle) in [
            ("limit_s", f(0.0), "limit_s"),
            ("limit_s", f(1e9), "limit_s"),
            ("strategy", t("s3"), "strategy"),
            ("tag", t("Book!"), "tag"),
            ("history", Value::Array(vec![t("x")]), "history[0]"),
            (
                "history",
                Value::Array(vec![MapBuilder::new().put("age_s", f(1.0)).build()]),
                "history[0].position_m",
            ),
            ("search_id", t("x"), "search_id"),
            ("owner", t("homeseek/home/objects/book"), "owner"),
            ("owner", t("homeseek/home/search/*/owner"), "owner"),
            ("wait_s", f(0.0), "wait_s"),
            ("wait_s", f(-3.0), "wait_s"),
        ] {
            let e = SearchRequest::decode(&with(&r, key, v), &DecodeCtx::trusting()).unwrap_err();
            assert!(e.to_string().contains(needle), "{key}: {e}");
        }
        let many = Value::Array(
            (0..=MAX_HISTORY)
                .map(|_| {
                    MapBuilder::new()
                        .put("position_m", opt_pos(&Some([0.0; 3])))
                        .put("age_s", f(1.0))
                        .build()
                })
                .collect(),
        );
        let e =
            SearchRequest::decode(&with(&r, "history", many), &DecodeCtx::trusting()).unwrap_err();
        assert!(e.to_string().contains("at most 64"), "{e}");
        // A request from the far future is refused.
        let e = SearchRequest::decode(
            &SearchRequest {
                stamp_ns: u64::MAX,
                ..request()
            }
            .encode(),
            &DecodeCtx::at(0),
        )
        .unwrap_err();
        assert!(e.to_string().contains("ahead"), "{e}");
    }

    #[test]
    fn a_real_search_without_owner_or_wait_is_refused() {
        let orphan = SearchRequest {
            dry_run: false,
            owner: None,
            wait_s: None,
            ..request()
        };
        let e = SearchRequest::decode(&orphan.encode(), &DecodeCtx::trusting()).unwrap_err();
        assert!(e.to_string().contains("owner token or wait_s"), "{e}");
        // A dry run needs neither; either one makes a real request owned.
        for ok in [
            SearchRequest {
                dry_run: true,
                ..orphan.clone()
            },
            SearchRequest {
                wait_s: Some(30.0),
                ..orphan.clone()
            },
            SearchRequest {
                owner: Some("homeseek/home/nodes/gateway/gateway".into()),
                ..orphan.clone()
            },
        ] {
            assert!(SearchRequest::decode(&ok.encode(), &DecodeCtx::trusting()).is_ok());
        }
    }

    #[test]
    fn a_notice_says_its_outcome_and_older_ones_get_it_from_found() {
        let n = Notice {
            stamp_ns: 5,
            tag: tag("book"),
            found: false,
            outcome: Outcome::Unreachable,
            search_id: None,
            tier: 2,
            by: None,
            position_m: None,
            place: None,
            sighting: None,
            residual: None,
            text: "No gateway answered.".into(),
        };
        roundtrip(&n);
        let Value::Map(mut items) = n.to_value() else {
            unreachable!()
        };
        items.retain(|(k, _)| k.as_text() != Some("outcome"));
        let old =
            Notice::decode(&cbor::encode(&Value::Map(items)), &DecodeCtx::trusting()).unwrap();
        assert_eq!(old.msg.outcome, Outcome::NotFound);
        let liar = Notice {
            found: true,
            ..n.clone()
        };
        let e = Notice::decode(&liar.encode(), &DecodeCtx::trusting()).unwrap_err();
        assert!(e.to_string().contains("outcome"), "{e}");
    }

    #[test]
    fn caps_with_a_visibility_map_of_the_wrong_size_are_refused() {
        let caps = AgentCaps {
            agent: id("ptz-1"),
            kind: AgentKind::Ptz,
            sensors: vec!["camera".into()],
            map: "m".into(),
            res_m: 0.05,
            nx: 100,
            ny: 100,
            layers: 2,
            visible: vec![0; 10],
            speed_m_s: 0.0,
            hfov_deg: 60.0,
            busy: false,
            running: None,
            learned: None,
        };
        let e = AgentCaps::decode(&caps.encode(), &DecodeCtx::trusting()).unwrap_err();
        assert!(e.to_string().contains("2500 are needed"), "{e}");
        let e = AgentCaps::decode(
            &AgentCaps {
                visible: vec![0; 2500],
                sensors: vec!["sonar".into()],
                ..caps.clone()
            }
            .encode(),
            &DecodeCtx::trusting(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("sensors[0]"), "{e}");
    }

    #[test]
    fn bad_reads_are_refused() {
        let reads = TagReads {
            reader: id("r"),
            stamp_ns: 1,
            reads: vec![Read {
                epc: "xyz".into(),
                rssi_dbm: None,
                antenna: None,
            }],
        };
        let e = TagReads::decode(&reads.encode(), &DecodeCtx::trusting()).unwrap_err();
        assert!(e.to_string().contains("reads[0].epc"), "{e}");
    }

    #[test]
    fn an_estop_roundtrips_and_an_overlong_by_is_refused_by_name() {
        let stop = EStop {
            engaged: true,
            by: "the kitchen button".into(),
            stamp_ns: 1,
        };
        roundtrip(&stop);
        let long = EStop {
            by: "x".repeat(MAX_ESTOP_BY + 1),
            ..stop
        };
        let e = EStop::decode(&long.encode(), &DecodeCtx::trusting()).unwrap_err();
        assert!(e.to_string().contains("by"), "{e}");
    }
}
