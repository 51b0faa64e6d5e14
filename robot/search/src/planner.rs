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
    /// Every cell it can visit, ascending, where it knows them up front:
    /// the planner then evaluates only these instead of every cell.
    fn candidates(&self) -> Option<&[Candidate]> {
        None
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
    pub fn list(grid: &Grid, half_cells: usize, keep: impl Fn(usize) -> bool) -> Vec<Candidate> {
        (0..grid.len())
            .filter(|i| keep(*i))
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

/// A summed-area table of the column sums `Σ_layers p · M_c · light`: the
/// observation field spans every layer of its square, so one 2-D table
/// answers every candidate's field sum with four lookups.
#[derive(Debug, Default)]
pub struct FieldSums {
    nx: usize,
    ny: usize,
    sat: Vec<f64>,
}

impl FieldSums {
    /// Rebuilds the table in one pass over the grid, reusing its memory.
    pub fn rebuild(
        &mut self,
        grid: &Grid,
        belief: &Belief,
        light: &[f32],
        model: &impl ActionModel,
    ) {
        let (nx, ny) = (grid.nx, grid.ny);
        let w = nx + 1;
        self.nx = nx;
        self.ny = ny;
        self.sat.clear();
        self.sat.resize(w * (ny + 1), 0.0);
        let (q, total) = belief.weights();
        let norm = if total > 0.0 { 1.0 / total } else { 0.0 };
        let per = nx * ny;
        for iy in 0..ny {
            let mut row = 0.0;
            for ix in 0..nx {
                let col = iy * nx + ix;
                for l in 0..grid.layers {
                    let k = l * per + col;
                    let qk = q[k];
                    if qk > 0.0 && model.sees(k) {
                        row += qk * norm * f64::from(light[k]);
                    }
                }
                self.sat[(iy + 1) * w + ix + 1] = self.sat[iy * w + ix + 1] + row;
            }
        }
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

/// A planner that keeps its working memory between steps.
#[derive(Debug, Default)]
pub struct Planner {
    sums: FieldSums,
    /// Candidates with something to find: (cell, u_info, cost).
    scratch: Vec<(u32, f64, f64)>,
}

impl Planner {
    /// Chooses the next cell to visit; `None` when no visitable cell has
    /// any probability left to find (the action space is exhausted).
    pub fn plan(
        &mut self,
        grid: &Grid,
        belief: &Belief,
        light: &[f32],
        model: &impl ActionModel,
        strategy: Strategy,
    ) -> Option<Choice> {
        self.sums.rebuild(grid, belief, light, model);
        let h = model.field_half_cells();
        let sums = &self.sums;
        let eval = |i: usize, sum: f64| -> Option<(f64, f64)> {
            let u_info = model.pd_factor(i) * sum;
            if u_info <= 1e-15 {
                return None;
            }
            let cost = match strategy {
                Strategy::S1 => 0.0,
                Strategy::S2 { .. } => model.cost(i),
            };
            cost.is_finite().then_some((u_info, cost))
        };
        // One pass collects what each candidate would find and cost, and the
        // maxima that normalise S2; the second picks the best utility.
        let (mut max_info, mut max_cost) = (0.0f64, 0.0f64);
        let scratch = &mut self.scratch;
        scratch.clear();
        each_candidate(grid, model, sums, h, |i, sum| {
            if let Some((u, c)) = eval(i, sum) {
                max_info = max_info.max(u);
                max_cost = max_cost.max(c);
                scratch.push((i as u32, u, c));
            }
        });
        let mut best: Option<Choice> = None;
        for &(i, u_info, cost) in scratch.iter() {
            let i = i as usize;
            let utility = match strategy {
                Strategy::S1 => u_info,
                Strategy::S2 { w } => {
                    let info = u_info / max_info;
                    let near = if max_cost > 0.0 {
                        1.0 - cost / max_cost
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
                    utility > b.utility + 1e-15
                        || ((utility - b.utility).abs() <= 1e-15
                            && (cost < b.cost || (cost == b.cost && i < b.cell)))
                }
            };
            if better {
                best = Some(Choice {
                    cell: i,
                    u_info,
                    cost,
                    utility,
                });
            }
        }
        best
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
    for iy in 0..grid.ny {
        for ix in 0..grid.nx {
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
