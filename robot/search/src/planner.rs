//! PLAN (section 5.2.1): one-step lookahead over every cell the agent can
//! visit. S1 ranks by expected information gain with the detection model,
//! `u_info(i) = Σ_{k∈V_i} p(x_k)·P_d(k)` (eq. 5.4); S2 adds travel cost in
//! the normalised form `u = w·u_info/max u_info + (1−w)·(1 − f/max f)`
//! (eq. 5.6, read so that a nearer cell of equal gain wins). Summed-area
//! tables make every candidate's field sum O(1): one pass over the grid.

use crate::belief::Belief;
use crate::grid::Grid;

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
    /// Detection probability when visiting `i`, before the light at each
    /// observed cell: `P_d(k) = pd_factor(i) · light(k)`.
    fn pd_factor(&self, i: usize) -> f64;
    /// Cost of visiting `i` from the agent's current state (path length or slew time).
    fn cost(&self, i: usize) -> f64;
    /// Whether the agent sees cell `k` at all (its visibility map `M_c`).
    fn sees(&self, k: usize) -> bool;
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

/// Summed-area tables of `p · M_c · light` per layer.
pub struct FieldSums {
    nx: usize,
    ny: usize,
    sat: Vec<f64>,
}

impl FieldSums {
    /// One pass over the grid.
    pub fn new(grid: &Grid, belief: &Belief, light: &[f32], model: &impl ActionModel) -> Self {
        let (nx, ny) = (grid.nx, grid.ny);
        let stride = (nx + 1) * (ny + 1);
        let mut sat = vec![0.0; stride * grid.layers];
        let p = belief.pdf();
        for l in 0..grid.layers {
            let base = l * stride;
            for iy in 0..ny {
                let mut row = 0.0;
                for ix in 0..nx {
                    let k = grid.index(l, ix, iy);
                    if p[k] > 0.0 && model.sees(k) {
                        row += p[k] * f64::from(light[k]);
                    }
                    let above = sat[base + iy * (nx + 1) + ix + 1];
                    sat[base + (iy + 1) * (nx + 1) + ix + 1] = above + row;
                }
            }
        }
        Self { nx, ny, sat }
    }

    /// Sum over the square of half-side `h` around column `(ix, iy)` on every layer.
    pub fn window(&self, ix: usize, iy: usize, h: usize) -> f64 {
        let (x0, y0) = (ix.saturating_sub(h), iy.saturating_sub(h));
        let (x1, y1) = ((ix + h + 1).min(self.nx), (iy + h + 1).min(self.ny));
        let stride = (self.nx + 1) * (self.ny + 1);
        let w = self.nx + 1;
        let mut total = 0.0;
        for base in (0..self.sat.len()).step_by(stride) {
            let s = &self.sat[base..base + stride];
            total += s[y1 * w + x1] - s[y0 * w + x1] - s[y1 * w + x0] + s[y0 * w + x0];
        }
        total
    }
}

/// Chooses the next cell to visit; `None` when no visitable cell has any
/// probability left to find (the action space is exhausted).
pub fn plan(
    grid: &Grid,
    belief: &Belief,
    light: &[f32],
    model: &impl ActionModel,
    strategy: Strategy,
) -> Option<Choice> {
    let sums = FieldSums::new(grid, belief, light, model);
    let h = model.field_half_cells();
    let mut cands: Vec<Choice> = Vec::new();
    let mut max_info = 0.0f64;
    let mut max_cost = 0.0f64;
    let per_layer = grid.nx * grid.ny;
    for i in 0..grid.len() {
        if !grid.is_surface(i) || !model.can_visit(i) {
            continue;
        }
        let col = i % per_layer;
        let (ix, iy) = (col % grid.nx, col / grid.nx);
        let u_info = model.pd_factor(i) * sums.window(ix, iy, h);
        if u_info <= 1e-15 {
            continue;
        }
        let cost = match strategy {
            Strategy::S1 => 0.0,
            Strategy::S2 { .. } => model.cost(i),
        };
        if !cost.is_finite() {
            continue;
        }
        max_info = max_info.max(u_info);
        max_cost = max_cost.max(cost);
        cands.push(Choice {
            cell: i,
            u_info,
            cost,
            utility: 0.0,
        });
    }
    let mut best: Option<Choice> = None;
    for mut c in cands {
        c.utility = match strategy {
            Strategy::S1 => c.u_info,
            Strategy::S2 { w } => {
                let info = c.u_info / max_info;
                let near = if max_cost > 0.0 {
                    1.0 - c.cost / max_cost
                } else {
                    1.0
                };
                w * info + (1.0 - w) * near
            }
        };
        // Ties go to the lower cost, then the lower index: deterministic.
        let better = match &best {
            None => true,
            Some(b) => {
                c.utility > b.utility + 1e-15
                    || ((c.utility - b.utility).abs() <= 1e-15 && c.cost < b.cost)
            }
        };
        if better {
            best = Some(c);
        }
    }
    best
}

/// The observed field of visiting `i`: every cell the agent sees in the
/// square around `i`'s column, on every layer, with its detection probability.
pub fn field(grid: &Grid, light: &[f32], model: &impl ActionModel, i: usize) -> Vec<(usize, f64)> {
    let h = model.field_half_cells();
    let (_, ix, iy) = grid.coords(i);
    let pd = model.pd_factor(i);
    let mut out = Vec::new();
    for l in 0..grid.layers {
        for y in iy.saturating_sub(h)..(iy + h + 1).min(grid.ny) {
            for x in ix.saturating_sub(h)..(ix + h + 1).min(grid.nx) {
                let k = grid.index(l, x, y);
                if grid.is_surface(k) && model.sees(k) {
                    out.push((k, pd * f64::from(light[k])));
                }
            }
        }
    }
    out
}
