//! PLAN (section 5.2.1): one-step lookahead over every cell the agent can
//! visit. S1 ranks by expected information gain with the detection model,
//! `u_info(i) = Σ_{k∈V_i} p(x_k)·P_d(k)` (eq. 5.4); S2 adds travel cost in
//! the normalised form `u = w·u_info/max u_info + (1−w)·(1 − f/max f)`
//! (eq. 5.6, read so that a nearer cell of equal gain wins). `V_i` is what
//! the look sees from where it is taken (ray-cast, [`crate::look`]), each
//! cell with its own `P_d`. A summed-area table bounds every candidate's
//! gain in O(1) (one pass over the grid); exact fields are computed best
//! bound first, only while a bound can still win.

use crate::belief::{Belief, Change};
use crate::grid::Grid;
use crate::limits::LimitTerm;

/// The planning strategy.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Strategy {
    /// Expected information gain only.
    S1,
    /// Information gain and travel cost, weighted by `w` (0.6 in the paper).
    S2 {
        /// Weight of the information term.
        w: f64,
    },
}

impl Strategy {
    /// S2 with the dissertation's weight.
    pub const S2_PAPER: Strategy = Strategy::S2 { w: 0.6 };
}

/// What the planner needs to know of an agent's actions.
pub trait ActionModel {
    /// Whether the agent can centre its view on cell `i`.
    fn can_visit(&self, i: usize) -> bool;
    /// Half the side of the square observation field, in grid cells.
    fn field_half_cells(&self) -> usize;
    /// An upper bound on the detection probability, before the light, of
    /// any cell in the field of visiting `i`: `P_d(k) ≤ pd_bound(i) · light(k)`
    /// for every `k` of [`ActionModel::field`]. The planner ranks candidates
    /// by it and computes exact fields only while a bound can still win.
    fn pd_bound(&self, i: usize) -> f64;
    /// Cost of visiting `i` from the agent's current state (path length or slew time).
    fn cost(&self, i: usize) -> f64;
    /// Whether the agent sees cell `k` at all (its visibility map `M_c`).
    fn sees(&self, k: usize) -> bool;
    /// Every cell it can visit, ascending, where it knows them up front:
    /// the planner then evaluates only these instead of every cell.
    fn candidates(&self) -> Option<&[Candidate]> {
        None
    }
    /// [`ActionModel::field`] over the cells of positive `weights` only
    /// (what a planner sums); the agents skip the others' rays.
    fn field_weighted(
        &self,
        grid: &Grid,
        light: &[f32],
        i: usize,
        weights: &[f64],
        out: &mut Vec<(usize, f64)>,
    ) {
        self.field(grid, light, i, out);
        out.retain(|(k, _)| weights[*k] > 0.0);
    }
    /// The observed field of visiting `i` (appended to `out`, cleared
    /// first): each cell the look detects the target in, with its `P_d`,
    /// light included. The default is the whole square of cells the agent
    /// sees, each at `pd_bound(i) · light(k)`: right for a sensor whose view
    /// of a cell does not depend on where it looks from; the agents compute
    /// theirs from the viewpoint ([`crate::look`]).
    fn field(&self, grid: &Grid, light: &[f32], i: usize, out: &mut Vec<(usize, f64)>) {
        out.clear();
        let h = self.field_half_cells();
        let (_, ix, iy) = grid.coords(i);
        let pd = self.pd_bound(i);
        for l in 0..grid.layers {
            for y in iy.saturating_sub(h)..(iy + h + 1).min(grid.ny) {
                for x in ix.saturating_sub(h)..(ix + h + 1).min(grid.nx) {
                    let k = grid.index(l, x, y);
                    if grid.is_surface(k) && self.sees(k) {
                        out.push((k, pd * f64::from(light[k])));
                    }
                }
            }
        }
    }
}

/// A cell the planner may choose, with the four summed-area-table entries
/// of its observation field (so that its field sum is four loads).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Candidate {
    /// The cell.
    pub cell: u32,
    corners: [u32; 4],
}

impl Candidate {
    /// The cells of `grid` for which `keep` holds, ascending, for an agent
    /// whose square field has half-side `half_cells`.
    /// Only cells on the look-centre lattice ([`lattice_step`]) are listed.
    pub fn list(grid: &Grid, half_cells: usize, keep: impl Fn(usize) -> bool) -> Vec<Candidate> {
        let step = lattice_step(half_cells);
        (0..grid.len())
            .filter(|i| {
                let (_, ix, iy) = grid.coords(*i);
                ix % step == 0 && iy % step == 0 && keep(*i)
            })
            .map(|i| {
                let (_, ix, iy) = grid.coords(i);
                Candidate {
                    cell: i as u32,
                    corners: FieldSums::corners(grid.nx, grid.ny, ix, iy, half_cells),
                }
            })
            .collect()
    }
}

/// Spacing of the cells a look may be centred on, in cells, for a field of
/// half-side `half_cells`: a tenth of the field's side. Centres closer than
/// that see nearly the same field, and at 1–2 cm a lattice of every cell
/// would be hundreds of thousands of candidates to ray-cast; every cell
/// still lies in the fields of several centres.
pub fn lattice_step(half_cells: usize) -> usize {
    (half_cells / 5).max(1)
}

/// A planned action.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Choice {
    /// The cell to visit.
    pub cell: usize,
    /// Its expected information gain.
    pub u_info: f64,
    /// Its cost.
    pub cost: f64,
    /// Its utility under the strategy.
    pub utility: f64,
}

/// A summed-area table of the column sums `Σ_layers p · light`: the
/// observation field spans every layer of its square, so one 2-D table
/// answers every candidate's field sum with four lookups.
///
/// The column sums are kept between steps and brought up to date from what
/// the belief's updates changed (only the observed field's columns, or a
/// renormalisation), so a step costs one pass over the columns for the
/// table, not one over every cell.
#[derive(Debug, Default)]
pub struct FieldSums {
    nx: usize,
    ny: usize,
    sat: Vec<f64>,
    /// Unnormalised column sums `Σ_layers q · light` of the belief `col_for`
    /// names at that version.
    col: Vec<f64>,
    col_for: Option<(u64, u64)>,
    /// The column sums without the masked cells.
    masked: Vec<f64>,
    touched: Vec<u32>,
}

impl FieldSums {
    /// Brings the table up to date with `belief`, reusing its memory.
    pub fn rebuild(&mut self, grid: &Grid, belief: &Belief, light: &[f32]) {
        self.rebuild_masked(grid, belief, light, None)
    }

    /// [`FieldSums::rebuild`] without the cells `mask` inhibits.
    pub fn rebuild_masked(
        &mut self,
        grid: &Grid,
        belief: &Belief,
        light: &[f32],
        mask: Option<&Mask>,
    ) {
        let (nx, ny) = (grid.nx, grid.ny);
        let w = nx + 1;
        let per = nx * ny;
        let (q, total) = belief.weights();
        let norm = if total > 0.0 { 1.0 / total } else { 0.0 };
        self.update_columns(grid, belief, light);
        self.nx = nx;
        self.ny = ny;
        // Cells the agent does not see hold no weight of its own belief; a
        // teammate's look never adds any, so no visibility test is needed
        // for the sums to bound every field.
        let col = match mask {
            None => &self.col,
            Some(m) => {
                self.masked.clone_from(&self.col);
                for r in &m.rects {
                    for y in r[1]..=r[3] {
                        for x in r[0]..=r[2] {
                            let c = y * nx + x;
                            self.masked[c] = (0..grid.layers)
                                .map(|l| l * per + c)
                                .filter(|k| !m.cells[*k])
                                .map(|k| q[k] * f64::from(light[k]))
                                .sum();
                        }
                    }
                }
                &self.masked
            }
        };
        self.sat.clear();
        self.sat.resize(w * (ny + 1), 0.0);
        for iy in 0..ny {
            let mut row = 0.0;
            for ix in 0..nx {
                row += col[iy * nx + ix] * norm;
                self.sat[(iy + 1) * w + ix + 1] = self.sat[iy * w + ix + 1] + row;
            }
        }
    }

    /// Brings the column sums up to `belief`'s version: the columns its
    /// updates touched are summed again, a renormalisation divides them
    /// all, and anything else (another belief, updates too far back)
    /// sums every column again.
    fn update_columns(&mut self, grid: &Grid, belief: &Belief, light: &[f32]) {
        let (q, _) = belief.weights();
        let per = grid.nx * grid.ny;
        let version = belief.version();
        let column = |c: usize| -> f64 {
            (0..grid.layers)
                .map(|l| q[l * per + c] * f64::from(light[l * per + c]))
                .sum()
        };
        let mut full = self.col.len() != per || self.nx != grid.nx;
        self.touched.clear();
        match self.col_for {
            Some((id, generation)) if !full && id == version.0 => {
                match belief.changes_since(generation) {
                    None => full = true,
                    Some(changes) => {
                        for ch in changes {
                            match ch {
                                Change::All => full = true,
                                Change::Scaled(f) if !full => {
                                    self.col.iter_mut().for_each(|c| *c /= f)
                                }
                                Change::Cells(cells) if !full => self.touched.extend(cells),
                                _ => {}
                            }
                        }
                    }
                }
            }
            _ => full = true,
        }
        if full {
            self.col.clear();
            self.col.resize(per, 0.0);
            // Layer by layer: contiguous.
            for l in 0..grid.layers {
                let (ql, ll) = (&q[l * per..(l + 1) * per], &light[l * per..(l + 1) * per]);
                for ((c, qk), lk) in self.col.iter_mut().zip(ql).zip(ll) {
                    *c += qk * f64::from(*lk);
                }
            }
        } else {
            for &k in &self.touched {
                let c = k as usize % per;
                self.col[c] = column(c);
            }
        }
        self.col_for = Some(version);
    }

    /// Sum over the square of half-side `h` around column `(ix, iy)`.
    #[inline]
    pub fn window(&self, ix: usize, iy: usize, h: usize) -> f64 {
        self.at_corners(&Self::corners(self.nx, self.ny, ix, iy, h))
    }

    /// The table entries whose combination is that window's sum.
    fn corners(nx: usize, ny: usize, ix: usize, iy: usize, h: usize) -> [u32; 4] {
        let (x0, y0) = (ix.saturating_sub(h), iy.saturating_sub(h));
        let (x1, y1) = ((ix + h + 1).min(nx), (iy + h + 1).min(ny));
        let w = nx + 1;
        [y1 * w + x1, y0 * w + x1, y1 * w + x0, y0 * w + x0].map(|k| k as u32)
    }

    #[inline]
    fn at_corners(&self, c: &[u32; 4]) -> f64 {
        let s = &self.sat;
        s[c[0] as usize] - s[c[1] as usize] - s[c[2] as usize] + s[c[3] as usize]
    }
}

/// Cells inhibited at planning time only (chapter 6's POIM): the planner
/// counts nothing to find in them, and the belief is left as it is, so the
/// mass comes back when the mask goes.
#[derive(Debug, Clone, Default)]
pub struct Mask {
    cells: Vec<bool>,
    /// The column rectangles (x0, y0, x1, y1, inclusive) the cells lie in.
    rects: Vec<[usize; 4]>,
}

impl Mask {
    /// Empties the mask for `grid`, keeping its memory.
    pub fn clear(&mut self, grid: &Grid) {
        if self.cells.len() == grid.len() {
            for r in &self.rects {
                for l in 0..grid.layers {
                    for y in r[1]..=r[3] {
                        let row = grid.index(l, r[0], y);
                        self.cells[row..=row + (r[2] - r[0])].fill(false);
                    }
                }
            }
        } else {
            self.cells = vec![false; grid.len()];
        }
        self.rects.clear();
    }

    /// Inhibits `cells`.
    pub fn add(&mut self, grid: &Grid, cells: impl IntoIterator<Item = usize>) {
        let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
        for k in cells {
            self.cells[k] = true;
            let (_, x, y) = grid.coords(k);
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
        }
        if x0 != usize::MAX {
            self.rects.push([x0, y0, x1, y1]);
        }
    }

    /// Whether nothing is inhibited.
    pub fn is_empty(&self) -> bool {
        self.rects.is_empty()
    }

    /// Whether cell `k` is inhibited.
    pub fn holds(&self, k: usize) -> bool {
        self.cells.get(k).copied().unwrap_or(false)
    }

    /// Whether the square of half-side `h` around column (ix, iy) meets it.
    fn meets(&self, ix: usize, iy: usize, h: usize) -> bool {
        self.rects
            .iter()
            .any(|r| ix + h >= r[0] && ix <= r[2] + h && iy + h >= r[1] && iy <= r[3] + h)
    }
}

/// A planner that keeps its working memory between steps.
#[derive(Debug, Default)]
pub struct Planner {
    sums: FieldSums,
    /// Candidates with something to find: (cell, bound on u_info, cost).
    scratch: Vec<(u32, f64, f64)>,
    /// Each candidate's exact u_info this step (NaN: not computed).
    exact: Vec<f64>,
    /// Per cell, the unnormalised `Σ q·P_d` of its field where no update has
    /// touched that field since it was computed (NaN: unknown), for the
    /// belief `cached_for` names at that version.
    cache: Vec<f64>,
    /// Whether no update has touched that field since its sum was
    /// computed. A sum an update touched is still a bound: an update only
    /// ever multiplies weights by factors of at most 1 (a renormalisation,
    /// which divides them, is applied to the sums too).
    fresh: Vec<bool>,
    cached_for: (u64, u64),
    field: Vec<(usize, f64)>,
    /// The fields ray-cast so far.
    fields: FieldStore,
    order: Vec<u32>,
    /// Exact field sums computed in the last step (for benchmarks and tests).
    pub exact_fields: usize,
    /// Of those, the fields ray-cast anew (the others were kept).
    pub cast_fields: usize,
    /// A per-cell term added to the utility: teammates' limits (section 6.2).
    limit: Option<LimitTerm>,
}

/// Fields ray-cast so far, by the cell looked at: each its cells and their
/// `P_d`. A planner serves one agent, whose viewpoint of a cell never
/// changes, and a cell its belief holds nothing in never gains any (the
/// updates multiply), so a field stays right for the belief it was cast
/// for; the oldest go once they hold more entries than
/// [`FIELD_STORE_PER_CELL`] per cell of the grid.
#[derive(Debug, Default)]
struct FieldStore {
    of: std::collections::HashMap<u32, (Vec<u32>, Vec<f64>)>,
    order: std::collections::VecDeque<u32>,
    entries: usize,
}

impl FieldStore {
    fn clear(&mut self) {
        self.of.clear();
        self.order.clear();
        self.entries = 0;
    }

    fn put(&mut self, i: usize, field: &[(usize, f64)], cap: usize) {
        while self.entries + field.len() > cap {
            let Some(old) = self.order.pop_front() else {
                return;
            };
            if let Some((c, _)) = self.of.remove(&old) {
                self.entries -= c.len();
            }
        }
        let cells = field.iter().map(|(k, _)| *k as u32).collect();
        let pds = field.iter().map(|(_, p)| *p).collect();
        if let Some((c, _)) = self.of.insert(i as u32, (cells, pds)) {
            self.entries -= c.len();
        } else {
            self.order.push_back(i as u32);
        }
        self.entries += field.len();
    }
}

/// The fields a planner keeps hold at most this many entries (a cell and
/// its `P_d`, 12 bytes) per cell of the grid: three times the memory of the
/// belief's weights, some 800 of the robot's fields at 1 or 2 cm (a field
/// of 14 000 cells at 1 cm). Fewer are cast again and again.
const FIELD_STORE_PER_CELL: usize = 2;

/// Bounds closer than this count as equal (utilities are ratios near 1).
const TIE: f64 = 1e-15;

impl Planner {
    /// Adds `limit` to every candidate's utility from now on (teammates'
    /// learned limits, [`crate::limits`]), or stops adding one.
    pub fn set_limit(&mut self, limit: Option<LimitTerm>) {
        self.limit = limit;
    }

    /// Forgets what the belief's updates since the last step changed: the
    /// cached field sums of every candidate whose square holds a changed cell.
    fn refresh_cache(&mut self, grid: &Grid, belief: &Belief, h: usize) {
        let (id, generation) = belief.version();
        if self.cache.len() != grid.len() {
            self.cache = vec![f64::NAN; grid.len()];
            self.fresh = vec![false; grid.len()];
            self.fields.clear();
        } else if self.cached_for.0 != id {
            self.cache.fill(f64::NAN);
            self.fresh.fill(false);
            self.fields.clear();
        } else {
            let forget_all = match belief.changes_since(self.cached_for.1) {
                None => true,
                Some(changes) => {
                    let mut all = false;
                    for c in changes {
                        match c {
                            Change::All => all = true,
                            Change::Scaled(f) => self.cache.iter_mut().for_each(|u| *u /= f),
                            Change::Cells(cells) if !all => {
                                forget_around(&mut self.fresh, grid, cells, h)
                            }
                            Change::Cells(_) => {}
                        }
                    }
                    all
                }
            };
            if forget_all {
                self.cache.fill(f64::NAN);
                self.fresh.fill(false);
            }
        }
        self.cached_for = (id, generation);
    }

    /// Chooses the next cell to visit; `None` when no visitable cell has
    /// any probability left to find (the action space is exhausted).
    ///
    /// The summed-area table gives every candidate an upper bound on what
    /// its look can find (`pd_bound · Σ p·light` over the square). Exact
    /// fields, ray-cast from the viewpoint, are computed best bound first
    /// and only while a bound can still beat the best exact value: once for
    /// the largest `u_info` (which normalises S2), once for the utility.
    /// A field's sum is kept until an update of the belief touches it.
    pub fn plan(
        &mut self,
        grid: &Grid,
        belief: &Belief,
        light: &[f32],
        model: &impl ActionModel,
        strategy: Strategy,
    ) -> Option<Choice> {
        self.plan_masked(grid, belief, light, model, strategy, None)
    }

    /// [`Planner::plan`] counting nothing to find in the cells `mask`
    /// inhibits (teammates' announced looks).
    pub fn plan_masked(
        &mut self,
        grid: &Grid,
        belief: &Belief,
        light: &[f32],
        model: &impl ActionModel,
        strategy: Strategy,
        mask: Option<&Mask>,
    ) -> Option<Choice> {
        let mask = mask.filter(|m| !m.is_empty());
        let h = model.field_half_cells();
        self.refresh_cache(grid, belief, h);
        self.sums.rebuild_masked(grid, belief, light, mask);
        let (q, total) = belief.weights();
        let norm = if total > 0.0 { 1.0 / total } else { 0.0 };
        let mut max_cost = 0.0f64;
        let (scratch, exact) = (&mut self.scratch, &mut self.exact);
        let (cache, fresh) = (&self.cache, &self.fresh);
        scratch.clear();
        exact.clear();
        each_candidate(grid, model, &self.sums, h, |i, sum| {
            // The light factors are f32: a field's exact P_d may exceed its
            // bound by one f32 rounding, so the bound gets that much slack.
            let mut bound = model.pd_bound(i) * sum * (1.0 + 1e-6);
            // A sum computed before later updates bounds it more tightly
            // (the slack covers the rounding of renormalisations).
            if !cache[i].is_nan() {
                bound = bound.min(cache[i] * norm * (1.0 + 1e-9));
            }
            if bound <= TIE {
                return;
            }
            let cost = match strategy {
                Strategy::S1 => 0.0,
                Strategy::S2 { .. } => model.cost(i),
            };
            if cost.is_finite() {
                max_cost = max_cost.max(cost);
                scratch.push((i as u32, bound, cost));
                // A cached sum does not know the mask: fields it meets are recomputed.
                let (_, ix, iy) = grid.coords(i);
                let masked = mask.is_some_and(|m| m.meets(ix, iy, h));
                exact.push(if masked || !fresh[i] {
                    f64::NAN
                } else {
                    cache[i] * norm
                });
            }
        });
        let mut ex = Exact {
            grid,
            light,
            model,
            q,
            norm,
            mask,
            h,
            scratch: &self.scratch,
            exact: &mut self.exact,
            cache: &mut self.cache,
            fresh: &mut self.fresh,
            buf: &mut self.field,
            store: &mut self.fields,
            fields: 0,
            cast: 0,
        };
        let scratch = &self.scratch;
        let order = &mut self.order;
        // The largest exact u_info: what is known, then the unknown ones
        // whose bound beats it, best bound first.
        let mut max_info = ex
            .exact
            .iter()
            .filter(|u| !u.is_nan())
            .fold(0.0f64, |m, u| m.max(*u));
        pending(order, scratch.len(), |j| {
            let b = scratch[j].1;
            (b > max_info - TIE && b > TIE).then_some(b)
        });
        for &j in order.iter() {
            if scratch[j as usize].1 < max_info - TIE {
                break;
            }
            max_info = max_info.max(ex.get(j as usize));
        }
        if max_info <= TIE {
            (self.exact_fields, self.cast_fields) = (ex.fields, ex.cast);
            return None;
        }
        let near = |cost: f64| {
            if max_cost > 0.0 {
                1.0 - cost / max_cost
            } else {
                1.0
            }
        };
        let limit = self.limit.as_ref();
        // The limit term counts in proportion to what the look can still
        // find (its normalised information): a place a teammate cannot
        // reach, or misses at, is worth looking at while something may be
        // there, not once one's own looks have drained it (else a bonus
        // that never fades holds an agent looking at nothing).
        let utility_of = |u_info: f64, cost: f64, i: u32| {
            let base = match strategy {
                Strategy::S1 => u_info,
                Strategy::S2 { w } => w * u_info / max_info + (1.0 - w) * near(cost),
            };
            base + limit.map_or(0.0, |l| {
                l.weight * l.per_cell.get(i as usize).copied().unwrap_or(0.0) * u_info / max_info
            })
        };
        // A bound on the utility of a look whose u_info is at most `b`: the
        // utility is linear in u_info (and falls with it where the limit
        // term is negative enough), so it is greatest at 0 or at `b`.
        let bound_of = |b: f64, cost: f64, i: u32| {
            let at_b = utility_of(b, cost, i);
            if limit.is_some() {
                at_b.max(utility_of(0.0, cost, i))
            } else {
                at_b
            }
        };
        let mut best: Option<Choice> = None;
        let consider = |j: usize, u_info: f64, best: &mut Option<Choice>| {
            if u_info <= TIE {
                return;
            }
            let (i, cost) = (scratch[j].0 as usize, scratch[j].2);
            let utility = utility_of(u_info, cost, scratch[j].0);
            // Ties go to the lower cost, then the lower index: deterministic.
            let better = match best {
                None => true,
                Some(c) => {
                    utility > c.utility + TIE
                        || ((utility - c.utility).abs() <= TIE
                            && (cost < c.cost || (cost == c.cost && i < c.cell)))
                }
            };
            if better {
                *best = Some(Choice {
                    cell: i,
                    u_info,
                    cost,
                    utility,
                });
            }
        };
        // The best utility: every candidate whose sum is known, then the
        // unknown ones whose bound on utility can still win, best first.
        for (j, u) in ex.exact.iter().enumerate() {
            if !u.is_nan() {
                consider(j, *u, &mut best);
            }
        }
        let floor = best.map_or(f64::NEG_INFINITY, |c| c.utility - TIE);
        let known = &*ex.exact;
        pending(order, scratch.len(), |j| {
            let u = bound_of(scratch[j].1, scratch[j].2, scratch[j].0);
            (known[j].is_nan() && u >= floor).then_some(u)
        });
        for &j in order.iter() {
            let j = j as usize;
            let bound = bound_of(scratch[j].1, scratch[j].2, scratch[j].0);
            if best.is_some_and(|c| bound < c.utility - TIE) {
                break;
            }
            let u = ex.get(j);
            consider(j, u, &mut best);
        }
        (self.exact_fields, self.cast_fields) = (ex.fields, ex.cast);
        best
    }
}

/// The candidates' exact gains, computed on demand and kept.
struct Exact<'a, M> {
    grid: &'a Grid,
    light: &'a [f32],
    model: &'a M,
    q: &'a [f64],
    norm: f64,
    mask: Option<&'a Mask>,
    h: usize,
    scratch: &'a [(u32, f64, f64)],
    exact: &'a mut Vec<f64>,
    cache: &'a mut Vec<f64>,
    fresh: &'a mut Vec<bool>,
    buf: &'a mut Vec<(usize, f64)>,
    store: &'a mut FieldStore,
    fields: usize,
    cast: usize,
}

impl<M: ActionModel> Exact<'_, M> {
    /// Candidate `j`'s exact (normalised) u_info.
    fn get(&mut self, j: usize) -> f64 {
        if self.exact[j].is_nan() {
            let i = self.scratch[j].0 as usize;
            if !self.store.of.contains_key(&(i as u32)) {
                self.model
                    .field_weighted(self.grid, self.light, i, self.q, self.buf);
                self.store
                    .put(i, self.buf, FIELD_STORE_PER_CELL * self.grid.len());
                self.cast += 1;
            }
            self.fields += 1;
            let (cells, pds) = &self.store.of[&(i as u32)];
            let q = self.q;
            let terms = cells.iter().zip(pds).map(|(k, pd)| (*k as usize, *pd));
            let (_, ix, iy) = self.grid.coords(i);
            let u: f64 = match self.mask.filter(|m| m.meets(ix, iy, self.h)) {
                Some(m) => terms
                    .filter(|(k, _)| !m.holds(*k))
                    .map(|(k, pd)| q[k] * pd)
                    .sum(),
                None => {
                    let u = terms.map(|(k, pd)| q[k] * pd).sum();
                    self.cache[i] = u;
                    self.fresh[i] = true;
                    u
                }
            };
            self.exact[j] = u * self.norm;
        }
        self.exact[j]
    }
}

/// Fills `order` with the candidates `key` keeps, by key, largest first
/// (ties: the earlier candidate).
fn pending(order: &mut Vec<u32>, n: usize, key: impl Fn(usize) -> Option<f64>) {
    let mut keyed: Vec<(f64, u32)> = (0..n)
        .filter_map(|j| key(j).map(|k| (k, j as u32)))
        .collect();
    keyed.sort_unstable_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    order.clear();
    order.extend(keyed.into_iter().map(|(_, j)| j));
}

/// Marks stale the cached sums of every cell whose square of half-side `h`
/// holds one of `cells`.
fn forget_around(fresh: &mut [bool], grid: &Grid, cells: &[u32], h: usize) {
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for &k in cells {
        let (_, x, y) = grid.coords(k as usize);
        (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
    }
    if x0 == usize::MAX {
        return;
    }
    let (x0, y0) = (x0.saturating_sub(h), y0.saturating_sub(h));
    let (x1, y1) = ((x1 + h).min(grid.nx - 1), (y1 + h).min(grid.ny - 1));
    for l in 0..grid.layers {
        for y in y0..=y1 {
            let row = grid.index(l, x0, y);
            fresh[row..=row + (x1 - x0)].fill(false);
        }
    }
}

/// Calls `f` with every candidate and its field sum: the agent's list, or a
/// scan over every cell.
fn each_candidate(
    grid: &Grid,
    model: &impl ActionModel,
    sums: &FieldSums,
    h: usize,
    mut f: impl FnMut(usize, f64),
) {
    if let Some(list) = model.candidates() {
        for c in list {
            let sum = sums.at_corners(&c.corners);
            if sum > 1e-15 {
                f(c.cell as usize, sum);
            }
        }
        return;
    }
    let per = grid.nx * grid.ny;
    let step = lattice_step(h);
    for iy in (0..grid.ny).step_by(step) {
        for ix in (0..grid.nx).step_by(step) {
            let col = iy * grid.nx + ix;
            let mut window = None;
            for l in 0..grid.layers {
                let i = l * per + col;
                if !grid.is_surface(i) || !model.can_visit(i) {
                    continue;
                }
                let sum = *window.get_or_insert_with(|| sums.window(ix, iy, h));
                if sum <= 1e-15 {
                    break;
                }
                f(i, sum);
            }
        }
    }
}

/// One planning step with fresh working memory (see [`Planner`] to reuse it).
pub fn plan(
    grid: &Grid,
    belief: &Belief,
    light: &[f32],
    model: &impl ActionModel,
    strategy: Strategy,
) -> Option<Choice> {
    Planner::default().plan(grid, belief, light, model, strategy)
}

/// The observed field of visiting `i` ([`ActionModel::field`]), in a new vector.
pub fn field(grid: &Grid, light: &[f32], model: &impl ActionModel, i: usize) -> Vec<(usize, f64)> {
    let mut out = Vec::new();
    model.field(grid, light, i, &mut out);
    out
}
