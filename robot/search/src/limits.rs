//! Teammates' limits, learned (chapter 6, section 6.2): where a teammate
//! cannot look (viewpoint limits, eq. 6.1–6.3) and where it looks but
//! misses (reliability limits, eq. 6.4–6.7), learned from past searches'
//! looks and turned into a per-cell term of the planner's utility.
//!
//! The printed equations are corrected as the issue says:
//! - `c_reach` (eq. 6.1) is accumulated over **past** searches only (within
//!   one, "not yet looked at" is not "cannot reach"), each look spread over
//!   its field by a Gaussian of the field's size, normalised to a maximum
//!   of 1; `u_reach = 1 − α_reach · c_reach` (eq. 6.2).
//! - Eq. 6.3 is `γ₁·u_info + γ₂·u_cost + γ₃·u_reach` with the normalised
//!   information and the inverted cost of eq. 5.6, γ = 0.3/0.2/0.2.
//! - `l_obs` of agent *i* (eq. 6.4) is evaluated **at the found location**,
//!   from *i*'s looks that covered it and missed, each weighted by the
//!   look's `P_d` there, spread by a Gaussian and accumulated across
//!   searches, normalised to [0, 1]; the finder gains nothing.
//!   `c_obs` of agent *k* is the sum of its teammates' `l_obs` (eq. 6.5) and
//!   `u_obs = c_obs − α_obs · l_obs` (eq. 6.6).
//! - Eq. 6.7 is `α₁·u_info + α₂·u_cost + α₃·u_obs` (**plus**: an agent seeks
//!   its teammates' blind spots and avoids its own), α = 0.3/0.2/0.5.
//!
//! Both utilities are the chapter-5 S2 utility with weight 0.6 (0.3/0.2 and
//! 0.3/0.2 normalised) scaled by 0.5, plus the limit term: the planner takes
//! them as S2 with a [`LimitTerm`] of weight γ₃/0.5 or α₃/0.5. The planner
//! counts each look's term in proportion to the look's normalised
//! information: the text's term is fixed per cell, and a bonus that never
//! fades held an agent looking, again and again, at a place its own looks
//! had already drained (S3 then lost to S2 over the whole prior, and three
//! searches of fifty never ended, in Figure 6.11's first run).
//!
//! The text gives no value for the α of eq. 6.2, the α of eq. 6.6 or the
//! kernels' widths; [`LimitParams::default`] chooses them (documented
//! there) and the experiments sweep them.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::belief::Observation;
use crate::grid::Grid;
use crate::look::Scene;
use crate::team::Report;

/// Eq. 6.3's weights: information, cost, reach.
pub const GAMMA: [f64; 3] = [0.3, 0.2, 0.2];
/// Eq. 6.7's weights: information, cost, reliability.
pub const ALPHA: [f64; 3] = [0.3, 0.2, 0.5];

/// The parameters the text leaves open.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LimitParams {
    /// α of eq. 6.2: how much a cell teammates reach is worth less.
    pub reach_alpha: f64,
    /// α of eq. 6.6: how much an agent avoids its own blind spots, against
    /// how much it seeks its teammates'.
    pub obs_alpha: f64,
    /// The reach kernel's standard deviation, as a share of the look's
    /// field half-side.
    pub reach_sigma_of_field: f64,
    /// The reliability kernel's standard deviation, metres.
    pub obs_sigma_m: f64,
}

impl Default for LimitParams {
    /// α_reach = 1 (a cell every teammate covers gets no reach bonus),
    /// α_obs = 1 (one's own blind spot counts as much as a teammate's),
    /// the reach kernel half the field's half-side (most of a look's
    /// weight inside its field), the reliability kernel 0.3 m (a place:
    /// a shelf's end, a couch's corner).
    fn default() -> Self {
        Self {
            reach_alpha: 1.0,
            obs_alpha: 1.0,
            reach_sigma_of_field: 0.5,
            obs_sigma_m: 0.3,
        }
    }
}

/// Which learned limits an agent compensates.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LimitKinds {
    /// Where teammates cannot look (eq. 6.3).
    Viewpoint,
    /// Where agents look and miss (eq. 6.7).
    Reliability,
    /// Both.
    Both,
}

/// A per-cell term added to the planner's utility with its weight.
#[derive(Debug, Clone, PartialEq)]
pub struct LimitTerm {
    /// Weight against the S2 utility (whose terms sum to 1).
    pub weight: f64,
    /// The term for each cell a look may be centred on.
    pub per_cell: Vec<f64>,
}

impl LimitTerm {
    /// Eq. 6.3's reach term: `u_reach` of the teammates' reach maps.
    pub fn reach(teammates: &[&LearnedMap], p: &LimitParams, cells: usize) -> Self {
        let c = combined(teammates, cells);
        let max = c.iter().copied().fold(0.0, f64::max);
        let norm = if max > 0.0 { 1.0 / max } else { 0.0 };
        Self {
            weight: GAMMA[2] / (GAMMA[0] + GAMMA[1]),
            per_cell: c.iter().map(|x| 1.0 - p.reach_alpha * x * norm).collect(),
        }
    }

    /// Eq. 6.7's reliability term: `u_obs = c_obs − α·l_obs`, from the
    /// agent's own reliability map and its teammates'.
    pub fn reliability(
        own: Option<&LearnedMap>,
        teammates: &[&LearnedMap],
        p: &LimitParams,
        cells: usize,
    ) -> Self {
        let c_obs = combined(teammates, cells);
        let l_obs = own.map_or_else(|| vec![0.0; cells], |m| m.normalised(cells));
        Self {
            weight: ALPHA[2] / (ALPHA[0] + ALPHA[1]),
            per_cell: c_obs
                .iter()
                .zip(&l_obs)
                .map(|(c, l)| c - p.obs_alpha * l)
                .collect(),
        }
    }
}

/// The sum of the maps, each normalised to a maximum of 1.
fn combined(maps: &[&LearnedMap], cells: usize) -> Vec<f64> {
    let mut out = vec![0.0; cells];
    for m in maps {
        for (o, v) in out.iter_mut().zip(m.normalised(cells)) {
            *o += v;
        }
    }
    out
}

/// One agent's learned map over a grid: where it has looked (a reach map),
/// or where it looked and missed what was there (a reliability map), as
/// accumulated kernel weights; read normalised to a maximum of 1.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LearnedMap {
    /// The agent.
    pub agent: String,
    /// Accumulated weight per cell.
    pub sum: Vec<f64>,
}

impl LearnedMap {
    /// An empty map of `agent` over `cells` cells.
    #[must_use]
    pub fn new(agent: impl Into<String>, cells: usize) -> Self {
        Self {
            agent: agent.into(),
            sum: vec![0.0; cells],
        }
    }

    /// The map scaled to a maximum of 1 (zero where nothing was learned).
    pub fn normalised(&self, cells: usize) -> Vec<f64> {
        let max = self.sum.iter().copied().fold(0.0, f64::max);
        if max <= 0.0 || self.sum.len() != cells {
            return vec![0.0; cells];
        }
        self.sum.iter().map(|x| x / max).collect()
    }

    /// Eq. 6.1: adds one look of the agent, its field `field` (cells and
    /// `P_d`) centred on `centre`, each cell of the field weighted by a
    /// Gaussian of its distance in plan to the centre, of standard
    /// deviation `sigma_of_field` × the field's half-side.
    pub fn add_look(
        &mut self,
        grid: &Grid,
        centre: usize,
        half_cells: usize,
        field: &[(usize, f64)],
        sigma_of_field: f64,
    ) {
        let (_, cx, cy) = grid.coords(centre);
        let sigma = (half_cells.max(1) as f64 * sigma_of_field).max(0.5);
        for &(k, _) in field {
            let (_, x, y) = grid.coords(k);
            let d2 = (x as f64 - cx as f64).powi(2) + (y as f64 - cy as f64).powi(2);
            self.sum[k] += (-d2 / (2.0 * sigma * sigma)).exp();
        }
    }

    /// Eq. 6.4: the target was found at cell `found` by another agent; this
    /// agent's looks `missed` covered it and missed, each with its `P_d`
    /// there. Their sum spreads over the cells within three `sigma_m` of
    /// the place, by a Gaussian, on the found cell's layer.
    pub fn add_failures(&mut self, grid: &Grid, found: usize, missed: &[f64], sigma_m: f64) {
        let w: f64 = missed.iter().map(|p| p.clamp(0.0, 1.0)).sum();
        if w <= 0.0 {
            return;
        }
        let (l, fx, fy) = grid.coords(found);
        let sigma = (sigma_m / grid.res_m).max(0.5);
        let reach = (3.0 * sigma).ceil() as usize;
        for y in fy.saturating_sub(reach)..(fy + reach + 1).min(grid.ny) {
            for x in fx.saturating_sub(reach)..(fx + reach + 1).min(grid.nx) {
                let d2 = (x as f64 - fx as f64).powi(2) + (y as f64 - fy as f64).powi(2);
                let k = grid.index(l, x, y);
                self.sum[k] += w * (-d2 / (2.0 * sigma * sigma)).exp();
            }
        }
    }
}

/// The version of [`Learned`]'s stored form.
pub const LEARNED_VERSION: u32 = 1;

/// What an agent has learned of its team on one map and grid: every
/// agent's reach map and reliability map, from past searches (section
/// 6.2). Kept across searches by the agent's node; frozen during a search,
/// learned from after it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Learned {
    /// The stored form's version ([`LEARNED_VERSION`]).
    pub version: u32,
    /// The map's name.
    pub map: String,
    /// The grid's cell size, metres, and its cells (x, y, layers).
    pub res_m: f64,
    /// Cells along x, along y, and layers.
    pub shape: [usize; 3],
    /// Where each agent has looked.
    pub reach: BTreeMap<String, LearnedMap>,
    /// Where each agent looked at what was there and missed it.
    pub obs: BTreeMap<String, LearnedMap>,
    /// Searches learned from.
    pub searches: u64,
}

impl Learned {
    /// Nothing learned yet, on `grid` of the map `map`.
    #[must_use]
    pub fn new(map: &str, grid: &Grid) -> Self {
        Self {
            version: LEARNED_VERSION,
            map: map.to_owned(),
            res_m: grid.res_m,
            shape: [grid.nx, grid.ny, grid.layers],
            reach: BTreeMap::new(),
            obs: BTreeMap::new(),
            searches: 0,
        }
    }

    /// Checks a stored form against the map and grid it is used on, naming
    /// what is wrong.
    pub fn check(&self, map: &str, grid: &Grid) -> Result<(), String> {
        if self.version != LEARNED_VERSION {
            return Err(format!(
                "version {} (this build reads {LEARNED_VERSION})",
                self.version
            ));
        }
        if self.map != map {
            return Err(format!("learned on map {}, not {map}", self.map));
        }
        let shape = [grid.nx, grid.ny, grid.layers];
        if (self.res_m - grid.res_m).abs() > 1e-9 || self.shape != shape {
            return Err(format!(
                "learned on a {} m grid of {:?} cells, not {} m of {shape:?}",
                self.res_m, self.shape, grid.res_m
            ));
        }
        for (kind, maps) in [("reach", &self.reach), ("obs", &self.obs)] {
            for (name, m) in maps {
                if m.agent != *name {
                    return Err(format!("{kind}.{name}: names agent {}", m.agent));
                }
                if m.sum.len() != grid.len() {
                    return Err(format!(
                        "{kind}.{name}: {} cells, the grid has {}",
                        m.sum.len(),
                        grid.len()
                    ));
                }
                if let Some(k) = m.sum.iter().position(|x| !x.is_finite() || *x < 0.0) {
                    return Err(format!("{kind}.{name}: cell {k} holds {}", m.sum[k]));
                }
            }
        }
        Ok(())
    }

    /// Learns from a finished search: every look `looks` of the session (its
    /// own and its teammates'), and, when it was found, who found it and in
    /// which cell. Each look adds to its agent's reach map (eq. 6.1); each
    /// look of another agent than the finder that covered the found cell
    /// and missed adds its `P_d` there to that agent's reliability map
    /// (eq. 6.4).
    pub fn learn(
        &mut self,
        grid: &Grid,
        scene: &Scene,
        looks: &[Report],
        found: Option<(&str, usize)>,
        p: &LimitParams,
    ) {
        let mut field = Vec::new();
        let mut missed: BTreeMap<&str, Vec<f64>> = BTreeMap::new();
        // RFID rounds say nothing of where a camera can see, or how well.
        for r in looks.iter().filter(|r| r.rfid.is_none()) {
            scene.field(grid, &r.detection, &r.viewpoint, &mut field);
            self.reach
                .entry(r.agent.clone())
                .or_insert_with(|| LearnedMap::new(r.agent.clone(), grid.len()))
                .add_look(
                    grid,
                    r.viewpoint.centre,
                    r.viewpoint.half_cells,
                    &field,
                    p.reach_sigma_of_field,
                );
            if let Some((finder, cell)) = found {
                if r.agent != finder && r.outcome == Observation::Miss {
                    if let Some((_, pd)) = field.iter().find(|(k, _)| *k == cell) {
                        missed.entry(r.agent.as_str()).or_default().push(*pd);
                    }
                }
            }
        }
        if let Some((_, cell)) = found {
            for (agent, pds) in missed {
                self.obs
                    .entry(agent.to_owned())
                    .or_insert_with(|| LearnedMap::new(agent, grid.len()))
                    .add_failures(grid, cell, &pds, p.obs_sigma_m);
            }
        }
        self.searches += 1;
    }

    /// The utility term of agent `me` in a team of `teammates`: the reach
    /// term of eq. 6.3 plus the reliability term of eq. 6.7, each with its
    /// weight; `None` when nothing is learned of anyone involved.
    pub fn term(&self, me: &str, teammates: &[&str], p: &LimitParams) -> Option<LimitTerm> {
        self.term_of(me, teammates, p, LimitKinds::Both)
    }

    /// As [`Learned::term`], with only the limits `kinds` (chapter 6's
    /// experiments compensate one kind at a time).
    pub fn term_of(
        &self,
        me: &str,
        teammates: &[&str],
        p: &LimitParams,
        kinds: LimitKinds,
    ) -> Option<LimitTerm> {
        let cells = self.shape.iter().product();
        let (use_reach, use_obs) = match kinds {
            LimitKinds::Viewpoint => (true, false),
            LimitKinds::Reliability => (false, true),
            LimitKinds::Both => (true, true),
        };
        let reach: Vec<&LearnedMap> = teammates
            .iter()
            .filter(|_| use_reach)
            .filter_map(|t| self.reach.get(*t))
            .collect();
        let obs: Vec<&LearnedMap> = teammates
            .iter()
            .filter(|_| use_obs)
            .filter_map(|t| self.obs.get(*t))
            .collect();
        let own = self.obs.get(me).filter(|_| use_obs);
        if reach.is_empty() && obs.is_empty() && own.is_none() {
            return None;
        }
        let r = (!reach.is_empty()).then(|| LimitTerm::reach(&reach, p, cells));
        let o =
            (!obs.is_empty() || own.is_some()).then(|| LimitTerm::reliability(own, &obs, p, cells));
        let per_cell = (0..cells)
            .map(|k| {
                r.as_ref().map_or(0.0, |t| t.weight * t.per_cell[k])
                    + o.as_ref().map_or(0.0, |t| t.weight * t.per_cell[k])
            })
            .collect();
        Some(LimitTerm {
            weight: 1.0,
            per_cell,
        })
    }
}
