//! Messages of active search (Tier 2), by direction:
//!
//! - `manager_to_agent`: [`SearchRequest`] (a `get` on `agents/<agent>/search`);
//! - `agent_to_manager`: [`AgentCaps`] (`agents/<agent>/caps`), [`SearchAccepted`]
//!   (the reply to a request), [`SearchProgress`] (`agents/<agent>/progress`);
//! - `agent_to_all`: [`TagReads`] (`agents/<agent>/rfid`);
//! - `home_to_person`: [`Notice`] (`notify`, and the reply to `search/<tag>`).
//!
//! Every decoder validates ranges and sizes and names the field at fault.

use ciborium::value::Value;

use crate::cbor::{self, arr, b, f, opt_pos, t, u, Codec, MapBuilder, MapReader};
use crate::ids::{Id, Tag};
use crate::wire::{nested, DecodeCtx, Message, Sighting, WireError, WIRE_VERSION};

/// Most history kernels a request may carry.
pub const MAX_HISTORY: usize = 64;
/// Most reads in one [`TagReads`].
pub const MAX_READS: usize = 256;
/// Most cells a capabilities visibility map may describe.
pub const MAX_CELLS: u64 = 64 * 1024 * 1024;
/// Longest search a request may ask for, seconds.
pub const MAX_SEARCH_S: f64 = 86_400.0;

pub(crate) fn range(field: &str, x: f64, lo: f64, hi: f64) -> Result<f64, WireError> {
    if x < lo || x > hi {
        return Err(cbor::bad(field, format!("{x} is outside {lo} ..= {hi}")));
    }
    Ok(x)
}

pub(crate) fn short_text(m: &mut MapReader, name: &str, max: usize) -> Result<String, WireError> {
    let s = m.text(name)?;
    if s.len() > max {
        return Err(cbor::bad(
            &m.field(name),
            format!("is {} bytes, at most {max}", s.len()),
        ));
    }
    Ok(s)
}

pub(crate) fn opt_short_text(
    m: &mut MapReader,
    name: &str,
    max: usize,
) -> Result<Option<String>, WireError> {
    match m.opt_text(name)? {
        Some(s) if s.len() > max => Err(cbor::bad(
            &m.field(name),
            format!("is {} bytes, at most {max}", s.len()),
        )),
        other => Ok(other),
    }
}

fn opt_sighting(m: &mut MapReader, name: &str) -> Result<Option<Sighting>, WireError> {
    match m.take(name) {
        Some(v) => Ok(Some(Sighting::read(m, m.field(name), v)?)),
        None => Ok(None),
    }
}

/// What kind of agent.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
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
    fn parse(field: &str, s: &str) -> Result<Self, WireError> {
        match s {
            "ptz" => Ok(AgentKind::Ptz),
            "robot" => Ok(AgentKind::Robot),
            "rfid" => Ok(AgentKind::Rfid),
            other => Err(cbor::bad(
                field,
                format!("is `{other}`; expected `ptz`, `robot` or `rfid`"),
            )),
        }
    }
}

/// `homeseek/<home>/agents/<agent>/caps`: what an agent is and can see.
#[derive(Debug, Clone, PartialEq)]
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
    pub visible: Vec<u8>,
    /// Top speed, m/s (0 for a fixed camera).
    pub speed_m_s: f64,
    /// Widest horizontal field of view, degrees.
    pub hfov_deg: f64,
    /// Whether it is searching now.
    pub busy: bool,
    /// The search it is running, if any: its id and tag (for `homeseek search --cancel`).
    pub running: Option<(u64, Tag)>,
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

impl Message for AgentCaps {
    const NAME: &'static str = "AgentCaps";
}

const SENSORS: [&str; 3] = ["camera", "depth", "rfid"];

impl Codec for AgentCaps {
    fn to_value(&self) -> Value {
        MapBuilder::new()
            .put("v", u(WIRE_VERSION.into()))
            .put("agent", t(self.agent.as_str()))
            .put("kind", t(self.kind.as_str()))
            .put("sensors", arr(&self.sensors, |s| t(s)))
            .put("map", t(&self.map))
            .put("res_m", f(self.res_m))
            .put("nx", u(self.nx))
            .put("ny", u(self.ny))
            .put("layers", u(self.layers))
            .put("visible", Value::Bytes(self.visible.clone()))
            .put("speed_m_s", f(self.speed_m_s))
            .put("hfov_deg", f(self.hfov_deg))
            .put("busy", b(self.busy))
            .opt("search_id", self.running.as_ref().map(|r| u(r.0)))
            .opt("search_tag", self.running.as_ref().map(|r| t(r.1.as_str())))
            .build()
    }
    fn from_map(m: &mut MapReader, _ctx: &DecodeCtx) -> Result<Self, WireError> {
        let agent = m.id("agent")?;
        let kind_s = m.text("kind")?;
        let kind = AgentKind::parse(&m.field("kind"), &kind_s)?;
        let mut sensors = Vec::new();
        for (i, v) in m.array("sensors")?.into_iter().enumerate() {
            let field = format!("sensors[{i}]");
            let s = cbor::as_text(&field, v)?;
            if !SENSORS.contains(&s.as_str()) {
                return Err(cbor::bad(
                    &field,
                    format!("is `{s}`; expected one of {}", SENSORS.join(", ")),
                ));
            }
            sensors.push(s);
        }
        let map = short_text(m, "map", 128)?;
        let res_m = m.f64("res_m")?;
        range(&m.field("res_m"), res_m, 0.005, 1.0)?;
        let (nx, ny, layers) = (m.u64("nx")?, m.u64("ny")?, m.u64("layers")?);
        let cells = nx.checked_mul(ny).and_then(|c| c.checked_mul(layers));
        if !cells.is_some_and(|c| c > 0 && c <= MAX_CELLS) {
            return Err(cbor::bad(
                "nx",
                format!("{nx} × {ny} × {layers} cells: give 1 to {MAX_CELLS}"),
            ));
        }
        let visible = m.bytes("visible")?;
        let need = cells.unwrap_or(0).div_ceil(8) as usize;
        if visible.len() != need {
            return Err(cbor::bad(
                "visible",
                format!(
                    "has {} bytes; {need} are needed for the grid",
                    visible.len()
                ),
            ));
        }
        let speed_m_s = m.f64("speed_m_s")?;
        range(&m.field("speed_m_s"), speed_m_s, 0.0, 1.0)?;
        let hfov_deg = m.f64("hfov_deg")?;
        range(&m.field("hfov_deg"), hfov_deg, 0.1, 60.0)?;
        let busy = m.bool("busy")?;
        let running = match (m.opt_u64("search_id")?, m.opt_tag("search_tag")?) {
            (Some(id), Some(tag)) => Some((id, tag)),
            (None, None) => None,
            (Some(_), None) => return Err(cbor::bad("search_tag", "is required with search_id")),
            (None, Some(_)) => return Err(cbor::bad("search_id", "is required with search_tag")),
        };
        Ok(AgentCaps {
            agent,
            kind,
            sensors,
            map,
            res_m,
            nx,
            ny,
            layers,
            visible,
            speed_m_s,
            hfov_deg,
            busy,
            running,
        })
    }
}

/// A past sighting of the tag, for the prior's history kernels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HistoryKernel {
    /// Where it was seen, metres.
    pub position_m: [f64; 3],
    /// How long ago, seconds.
    pub age_s: f64,
}

/// Which planner.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StrategyName {
    /// Information gain only.
    S1,
    /// Information gain and travel cost.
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
#[derive(Debug, Clone, PartialEq)]
pub struct SearchRequest {
    /// The requester's id of the search (progress carries it).
    pub search_id: u64,
    /// What to look for.
    pub tag: Tag,
    /// Its object class, for the map's placement prior (the tag itself by default).
    pub class: Tag,
    /// Past sightings (at most [`MAX_HISTORY`]).
    pub history: Vec<HistoryKernel>,
    /// Planner.
    pub strategy: StrategyName,
    /// Give up after this many simulated seconds (at most [`MAX_SEARCH_S`]).
    pub limit_s: f64,
    /// Only estimate; do not move.
    pub dry_run: bool,
    /// When asked, UNIX ns.
    pub stamp_ns: u64,
    /// The owner's liveliness token (`search/<search_id>/owner`, or the
    /// asking node's `nodes/<role>/<node>`): when it goes, the search stops.
    pub owner: Option<String>,
    /// The search stops this many real seconds after it started (for an
    /// owner that holds no token), at most [`MAX_SEARCH_S`].
    pub wait_s: Option<f64>,
}

impl SearchRequest {
    /// A real request needs an owner token or a wait: a search nobody waits
    /// for must end by itself.
    pub fn is_owned(&self) -> bool {
        self.owner.is_some() || self.wait_s.is_some()
    }
}

/// Longest owner token key a request may name, bytes.
pub const MAX_OWNER_KEY: usize = 256;

/// Checks that `key` is a liveliness key a search owner may hold: a
/// concrete `homeseek/<home>/search/<search_id>/owner` or
/// `homeseek/<home>/nodes/<role>/<node>`.
pub fn check_owner_key(field: &str, key: &str) -> Result<(), WireError> {
    if key.len() > MAX_OWNER_KEY {
        return Err(cbor::bad(
            field,
            format!("is {} bytes, at most {MAX_OWNER_KEY}", key.len()),
        ));
    }
    let owner = crate::keys::SearchOwnerKey::parse(key).map(|_| ());
    let node = crate::keys::NodeAliveKey::parse(key).map(|_| ());
    if owner.is_ok() || node.is_ok() {
        return Ok(());
    }
    Err(cbor::bad(
        field,
        format!(
            "`{key}` is not an owner token: give homeseek/<home>/search/<search_id>/owner or homeseek/<home>/nodes/<role>/<node>"
        ),
    ))
}

impl Message for SearchRequest {
    const NAME: &'static str = "SearchRequest";
}

impl Codec for SearchRequest {
    fn to_value(&self) -> Value {
        MapBuilder::new()
            .put("v", u(WIRE_VERSION.into()))
            .put("search_id", u(self.search_id))
            .put("tag", t(self.tag.as_str()))
            .put("class", t(self.class.as_str()))
            .put(
                "history",
                arr(&self.history, |h| {
                    MapBuilder::new()
                        .put("position_m", opt_pos(&Some(h.position_m)))
                        .put("age_s", f(h.age_s))
                        .build()
                }),
            )
            .put("strategy", t(self.strategy.as_str()))
            .put("limit_s", f(self.limit_s))
            .put("dry_run", b(self.dry_run))
            .put("stamp_ns", u(self.stamp_ns))
            .opt("owner", self.owner.as_deref().map(t))
            .opt("wait_s", self.wait_s.map(f))
            .build()
    }
    fn from_map(m: &mut MapReader, ctx: &DecodeCtx) -> Result<Self, WireError> {
        let search_id = m.u64("search_id")?;
        let tag = m.tag("tag")?;
        let class = m.opt_tag("class")?.unwrap_or_else(|| tag.clone());
        let raw = m.opt_array("history")?;
        if raw.len() > MAX_HISTORY {
            return Err(cbor::bad(
                "history",
                format!("has {} entries, at most {MAX_HISTORY}", raw.len()),
            ));
        }
        let mut history = Vec::with_capacity(raw.len());
        for (i, v) in raw.into_iter().enumerate() {
            history.push(nested(m, format!("history[{i}]"), v, |h| {
                let field = h.field("position_m");
                let position_m = h
                    .opt_position("position_m")?
                    .ok_or_else(|| cbor::bad(&field, "is required"))?;
                let age_s = h.f64("age_s")?;
                range(&h.field("age_s"), age_s, 0.0, 1e10)?;
                Ok(HistoryKernel { position_m, age_s })
            })?);
        }
        let strategy = match m.opt_text("strategy")?.as_deref() {
            None | Some("s2") => StrategyName::S2,
            Some("s1") => StrategyName::S1,
            Some(other) => {
                return Err(cbor::bad(
                    &m.field("strategy"),
                    format!("is `{other}`; expected `s1` or `s2`"),
                ))
            }
        };
        let limit_s = m.f64("limit_s")?;
        if !(limit_s > 0.0 && limit_s <= MAX_SEARCH_S) {
            return Err(cbor::bad(
                "limit_s",
                format!("{limit_s}: give more than 0 and at most {MAX_SEARCH_S} s"),
            ));
        }
        let dry_run = m.opt_bool("dry_run")?.unwrap_or(false);
        let stamp_ns = m.u64("stamp_ns")?;
        ctx.check_stamp("stamp_ns", stamp_ns)?;
        let owner = m.opt_text("owner")?;
        if let Some(o) = &owner {
            check_owner_key("owner", o)?;
        }
        let wait_s = m.opt_f64("wait_s")?;
        if let Some(w) = wait_s {
            if !(w > 0.0 && w <= MAX_SEARCH_S) {
                return Err(cbor::bad(
                    "wait_s",
                    format!("{w}: give more than 0 and at most {MAX_SEARCH_S} s"),
                ));
            }
        }
        let req = SearchRequest {
            search_id,
            tag,
            class,
            history,
            strategy,
            limit_s,
            dry_run,
            stamp_ns,
            owner,
            wait_s,
        };
        if !req.dry_run && !req.is_owned() {
            return Err(cbor::bad(
                "owner",
                "a search needs an owner token or wait_s, so that it stops when nobody waits for it",
            ));
        }
        Ok(req)
    }
}

/// The agent's reply to a [`SearchRequest`].
#[derive(Debug, Clone, PartialEq)]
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

impl Message for SearchAccepted {
    const NAME: &'static str = "SearchAccepted";
}

impl Codec for SearchAccepted {
    fn to_value(&self) -> Value {
        MapBuilder::new()
            .put("v", u(WIRE_VERSION.into()))
            .put("search_id", u(self.search_id))
            .put("agent", t(self.agent.as_str()))
            .put("started", b(self.started))
            .put("visible_mass", f(self.visible_mass))
            .put("expected_time_s", f(self.expected_time_s))
            .put("utility_per_s", f(self.utility_per_s))
            .build()
    }
    fn from_map(m: &mut MapReader, _ctx: &DecodeCtx) -> Result<Self, WireError> {
        let search_id = m.u64("search_id")?;
        let agent = m.id("agent")?;
        let started = m.bool("started")?;
        let visible_mass = m.f64("visible_mass")?;
        range("visible_mass", visible_mass, 0.0, 1.0 + 1e-9)?;
        let expected_time_s = m.f64("expected_time_s")?;
        range("expected_time_s", expected_time_s, 0.0, 1e12)?;
        let utility_per_s = m.f64("utility_per_s")?;
        range("utility_per_s", utility_per_s, 0.0, 1e12)?;
        Ok(SearchAccepted {
            search_id,
            agent,
            started,
            visible_mass,
            expected_time_s,
            utility_per_s,
        })
    }
}

/// Where a search stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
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
    fn parse(field: &str, s: &str) -> Result<Self, WireError> {
        Ok(match s {
            "running" => SearchState::Running,
            "found" => SearchState::Found,
            "exhausted" => SearchState::Exhausted,
            "timed_out" => SearchState::TimedOut,
            "nothing_visible" => SearchState::NothingVisible,
            "failed" => SearchState::Failed,
            "cancelled" => SearchState::Cancelled,
            other => {
                return Err(cbor::bad(
                    field,
                    format!("is `{other}`: not a search state"),
                ))
            }
        })
    }
}

/// `homeseek/<home>/agents/<agent>/progress`: a search's state after a step, and its end.
#[derive(Debug, Clone, PartialEq)]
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
    pub sighting: Option<Sighting>,
    /// For people: what happened.
    pub detail: String,
}

impl Message for SearchProgress {
    const NAME: &'static str = "SearchProgress";
}

impl Codec for SearchProgress {
    fn to_value(&self) -> Value {
        MapBuilder::new()
            .put("v", u(WIRE_VERSION.into()))
            .put("search_id", u(self.search_id))
            .put("agent", t(self.agent.as_str()))
            .put("tag", t(self.tag.as_str()))
            .put("stamp_ns", u(self.stamp_ns))
            .put("state", t(self.state.as_str()))
            .put("elapsed_s", f(self.elapsed_s))
            .put("residual", f(self.residual))
            .put("looks", u(self.looks))
            .put("position_m", opt_pos(&self.position_m))
            .opt("sighting", self.sighting.as_ref().map(Sighting::to_value))
            .put("detail", t(&self.detail))
            .build()
    }
    fn from_map(m: &mut MapReader, ctx: &DecodeCtx) -> Result<Self, WireError> {
        let search_id = m.u64("search_id")?;
        let agent = m.id("agent")?;
        let tag = m.tag("tag")?;
        let stamp_ns = m.u64("stamp_ns")?;
        ctx.check_stamp("stamp_ns", stamp_ns)?;
        let state_s = m.text("state")?;
        let state = SearchState::parse(&m.field("state"), &state_s)?;
        let elapsed_s = m.f64("elapsed_s")?;
        range("elapsed_s", elapsed_s, 0.0, 1e9)?;
        let residual = m.f64("residual")?;
        range("residual", residual, 0.0, 1.0 + 1e-9)?;
        Ok(SearchProgress {
            search_id,
            agent,
            tag,
            stamp_ns,
            state,
            elapsed_s,
            residual,
            looks: m.u64("looks")?,
            position_m: m.opt_position("position_m")?,
            sighting: opt_sighting(m, "sighting")?,
            detail: short_text(m, "detail", 1024)?,
        })
    }
}

/// How a search ended, as the person is told.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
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
    fn parse(field: &str, s: &str) -> Result<Self, WireError> {
        Ok(match s {
            "found" => Outcome::Found,
            "not_found" => Outcome::NotFound,
            "unreachable" => Outcome::Unreachable,
            "cancelled" => Outcome::Cancelled,
            other => {
                return Err(cbor::bad(
                    field,
                    format!(
                        "is `{other}`; expected `found`, `not_found`, `unreachable` or `cancelled`"
                    ),
                ))
            }
        })
    }
}

/// `homeseek/<home>/notify` (and the reply to `search/<tag>`): what the
/// home tells the person about a search.
#[derive(Debug, Clone, PartialEq)]
pub struct Notice {
    /// When, UNIX ns.
    pub stamp_ns: u64,
    /// What was looked for.
    pub tag: Tag,
    /// Whether it was found (the same as `outcome == Found`).
    pub found: bool,
    /// How the search ended.
    pub outcome: Outcome,
    /// The active search's id, where one ran.
    pub search_id: Option<u64>,
    /// The tier that answered: 1 the store, 2 an active search.
    pub tier: u8,
    /// Who answered: `store` or the agent's id; absent when nobody did.
    pub by: Option<String>,
    /// Where, metres.
    pub position_m: Option<[f64; 3]>,
    /// Where, in words (the piece of furniture).
    pub place: Option<String>,
    /// The sighting behind it (its crop and image are served under it).
    pub sighting: Option<Sighting>,
    /// Residual probability it is somewhere unsearched, for a search that failed.
    pub residual: Option<f64>,
    /// The message for the person.
    pub text: String,
}

impl Message for Notice {
    const NAME: &'static str = "Notice";
}

impl Codec for Notice {
    fn to_value(&self) -> Value {
        MapBuilder::new()
            .put("v", u(WIRE_VERSION.into()))
            .put("stamp_ns", u(self.stamp_ns))
            .put("tag", t(self.tag.as_str()))
            .put("found", b(self.found))
            .put("outcome", t(self.outcome.as_str()))
            .opt("search_id", self.search_id.map(u))
            .put("tier", u(self.tier.into()))
            .opt("by", self.by.as_deref().map(t))
            .put("position_m", opt_pos(&self.position_m))
            .opt("place", self.place.as_deref().map(t))
            .opt("sighting", self.sighting.as_ref().map(Sighting::to_value))
            .opt("residual", self.residual.map(f))
            .put("text", t(&self.text))
            .build()
    }
    fn from_map(m: &mut MapReader, ctx: &DecodeCtx) -> Result<Self, WireError> {
        let stamp_ns = m.u64("stamp_ns")?;
        ctx.check_stamp("stamp_ns", stamp_ns)?;
        let tag = m.tag("tag")?;
        let found = m.bool("found")?;
        let outcome = match m.opt_text("outcome")? {
            Some(o) => Outcome::parse(&m.field("outcome"), &o)?,
            None if found => Outcome::Found,
            None => Outcome::NotFound,
        };
        if found != (outcome == Outcome::Found) {
            return Err(cbor::bad(
                "outcome",
                format!("is `{}` but found is {found}", outcome.as_str()),
            ));
        }
        let search_id = m.opt_u64("search_id")?;
        let tier = m.u64("tier")?;
        if !(1..=3).contains(&tier) {
            return Err(cbor::bad("tier", format!("{tier}: give 1, 2 or 3")));
        }
        let by = opt_short_text(m, "by", 64)?;
        let position_m = m.opt_position("position_m")?;
        let place = opt_short_text(m, "place", 256)?;
        let sighting = opt_sighting(m, "sighting")?;
        let residual = m.opt_f64("residual")?;
        if let Some(r) = residual {
            range("residual", r, 0.0, 1.0 + 1e-9)?;
        }
        Ok(Notice {
            stamp_ns,
            tag,
            found,
            outcome,
            search_id,
            tier: tier as u8,
            by,
            position_m,
            place,
            sighting,
            residual,
            text: short_text(m, "text", 2048)?,
        })
    }
}

/// `put homeseek/<home>/search/<search_id>/cancel`: stop every agent of
/// the search. Agents answer with a final SearchProgress in state
/// `cancelled`.
#[derive(Debug, Clone, PartialEq)]
pub struct SearchCancel {
    /// The search (equals the key's `<search_id>`).
    pub search_id: u64,
    /// Who stopped it, for people (`homeseek search on laptop (pid 4242)`).
    pub by: String,
    /// Why, for people (`Ctrl-C`, `its wait of 600 s ran out`).
    pub reason: String,
    /// When, UNIX ns.
    pub stamp_ns: u64,
}

impl Message for SearchCancel {
    const NAME: &'static str = "SearchCancel";
}

impl Codec for SearchCancel {
    fn to_value(&self) -> Value {
        MapBuilder::new()
            .put("v", u(WIRE_VERSION.into()))
            .put("search_id", u(self.search_id))
            .put("by", t(&self.by))
            .put("reason", t(&self.reason))
            .put("stamp_ns", u(self.stamp_ns))
            .build()
    }
    fn from_map(m: &mut MapReader, _ctx: &DecodeCtx) -> Result<Self, WireError> {
        let search_id = m.u64("search_id")?;
        let by = short_text(m, "by", 128)?;
        let reason = short_text(m, "reason", 256)?;
        // Informational only: a cancel from a host whose clock is off must
        // still stop the search.
        let stamp_ns = m.u64("stamp_ns")?;
        Ok(SearchCancel {
            search_id,
            by,
            reason,
            stamp_ns,
        })
    }
}

/// One RFID tag read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Read {
    /// The EPC, lower-case hex (8 to 62 digits, even).
    pub epc: String,
    /// Peak signal strength, dBm.
    pub rssi_dbm: Option<i8>,
    /// The antenna that read it.
    pub antenna: Option<u16>,
}

/// `homeseek/<home>/agents/<agent>/rfid`: one inventory round's reads.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TagReads {
    /// The reader.
    pub reader: Id,
    /// When, UNIX ns.
    pub stamp_ns: u64,
    /// Where the antenna was, metres, when the reader moves.
    pub reads: Vec<Read>,
}

impl Message for TagReads {
    const NAME: &'static str = "TagReads";
}

impl Codec for TagReads {
    fn to_value(&self) -> Value {
        MapBuilder::new()
            .put("v", u(WIRE_VERSION.into()))
            .put("reader", t(self.reader.as_str()))
            .put("stamp_ns", u(self.stamp_ns))
            .put(
                "reads",
                arr(&self.reads, |r| {
                    MapBuilder::new()
                        .put("epc", t(&r.epc))
                        .opt("rssi_dbm", r.rssi_dbm.map(|x| Value::Integer(x.into())))
                        .opt("antenna", r.antenna.map(|a| u(a.into())))
                        .build()
                }),
            )
            .build()
    }
    fn from_map(m: &mut MapReader, ctx: &DecodeCtx) -> Result<Self, WireError> {
        let reader = m.id("reader")?;
        let stamp_ns = m.u64("stamp_ns")?;
        ctx.check_stamp("stamp_ns", stamp_ns)?;
        let raw = m.array("reads")?;
        if raw.len() > MAX_READS {
            return Err(cbor::bad(
                "reads",
                format!("has {} entries, at most {MAX_READS}", raw.len()),
            ));
        }
        let mut reads = Vec::with_capacity(raw.len());
        for (i, v) in raw.into_iter().enumerate() {
            reads.push(nested(m, format!("reads[{i}]"), v, |r| {
                let epc = r.text("epc")?.to_ascii_lowercase();
                if !(8..=62).contains(&epc.len())
                    || epc.len() % 2 != 0
                    || !epc.bytes().all(|c| c.is_ascii_hexdigit())
                {
                    return Err(cbor::bad(
                        &r.field("epc"),
                        format!("`{epc}` is not an EPC (8 to 62 hex digits, even)"),
                    ));
                }
                let rssi_dbm = match r.take("rssi_dbm") {
                    None => None,
                    Some(Value::Integer(x)) => Some(i8::try_from(i128::from(x)).map_err(|_| {
                        cbor::bad(&r.field("rssi_dbm"), "is outside -128 ..= 127 dBm")
                    })?),
                    Some(_) => return Err(cbor::bad(&r.field("rssi_dbm"), "expected integer dBm")),
                };
                let antenna =
                    match r.opt_u64("antenna")? {
                        Some(a) => Some(u16::try_from(a).map_err(|_| {
                            cbor::bad(&r.field("antenna"), format!("{a} exceeds u16"))
                        })?),
                        None => None,
                    };
                Ok(Read {
                    epc,
                    rssi_dbm,
                    antenna,
                })
            })?);
        }
        Ok(TagReads {
            reader,
            stamp_ns,
            reads,
        })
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
        };
        assert!(caps.sees(0) && !caps.sees(1) && caps.sees(8) && !caps.sees(9));
        roundtrip(&caps);
        roundtrip(&AgentCaps {
            busy: true,
            running: Some((7, tag("book"))),
            ..caps.clone()
        });
        roundtrip(&request());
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
}
