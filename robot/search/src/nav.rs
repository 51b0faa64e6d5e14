//! Harmonic-function navigation (Connolly and Grupen, the dissertation's
//! ref. 33): a potential over free space with the agent's goal as sink (0)
//! and obstacles and walls as sources (1), solved by multigrid in f64 on a
//! navigation grid of about 5 cm. Harmonic functions have no local minima in
//! free space, so gradient descent from any reachable cell ends at the sink;
//! path lengths from every cell come from one pass over the cells in
//! increasing potential.
//!
//! Far from the sink (behind a door, say) the potential comes within 1e-12
//! of 1, where f64 cannot tell neighbours apart. The solver therefore works
//! on the complement `ψ = 1 − φ` (walls 0, sink 1), whose tiny values keep
//! their full relative precision, and iterates until the residual is small
//! relative to ψ itself in every free cell.

use crate::map::HomeMap;

/// The navigation grid: which base positions are free for a robot of a given radius.
#[derive(Debug, Clone)]
pub struct NavGrid {
    /// Cell size, metres.
    pub res_m: f64,
    /// Cells along x.
    pub nx: usize,
    /// Cells along y.
    pub ny: usize,
    free: Vec<bool>,
}

impl NavGrid {
    /// Free cells of `map` for a round base of `radius_m`, at `res_m`.
    pub fn new(map: &HomeMap, res_m: f64, radius_m: f64) -> Self {
        let nx = (map.room.width_m / res_m).ceil().max(1.0) as usize;
        let ny = (map.room.depth_m / res_m).ceil().max(1.0) as usize;
        let mut free = vec![false; nx * ny];
        for iy in 0..ny {
            for ix in 0..nx {
                let (x, y) = ((ix as f64 + 0.5) * res_m, (iy as f64 + 0.5) * res_m);
                free[iy * nx + ix] = !map.blocks_base(x, y, radius_m);
            }
        }
        Self {
            res_m,
            nx,
            ny,
            free,
        }
    }

    /// This grid with every cell whose centre lies within one of `discs`
    /// (x, y, radius, metres) taken, except cell `keep` (where the robot
    /// stands): other robots as obstacles.
    pub fn without(&self, discs: &[(f64, f64, f64)], keep: usize) -> NavGrid {
        let mut out = self.clone();
        for &(x, y, r) in discs {
            if !(x.is_finite() && y.is_finite() && r.is_finite() && r > 0.0) {
                continue;
            }
            let span = (r / self.res_m).ceil() as isize + 1;
            let (cx, cy) = (
                (x / self.res_m).floor() as isize,
                (y / self.res_m).floor() as isize,
            );
            for iy in (cy - span).max(0)..(cy + span + 1).min(self.ny as isize) {
                for ix in (cx - span).max(0)..(cx + span + 1).min(self.nx as isize) {
                    let i = iy as usize * self.nx + ix as usize;
                    let (px, py) = self.center(i);
                    if i != keep && (px - x).hypot(py - y) <= r {
                        out.free[i] = false;
                    }
                }
            }
        }
        out
    }

    /// This grid with every cell whose centre lies in the rectangle
    /// `[x0, x1] × [y0, y1]` (metres) grown by `margin_m` taken, except cell
    /// `keep`: an obstacle the map lacks, once the robot has met it.
    pub fn without_rect(&self, rect: [f64; 4], margin_m: f64, keep: usize) -> NavGrid {
        let mut out = self.clone();
        let [x0, y0, x1, y1] = rect;
        for i in 0..out.free.len() {
            let (px, py) = self.center(i);
            if i != keep
                && px >= x0 - margin_m
                && px <= x1 + margin_m
                && py >= y0 - margin_m
                && py <= y1 + margin_m
            {
                out.free[i] = false;
            }
        }
        out
    }

    /// Whether cell `i` is free.
    pub fn is_free(&self, i: usize) -> bool {
        self.free[i]
    }
    /// Cells in all.
    pub fn len(&self) -> usize {
        self.free.len()
    }
    /// Whether the grid is empty.
    pub fn is_empty(&self) -> bool {
        self.free.is_empty()
    }
    /// The cell holding a point (clamped).
    pub fn cell_of(&self, x: f64, y: f64) -> usize {
        let ix = ((x / self.res_m).floor().max(0.0) as usize).min(self.nx - 1);
        let iy = ((y / self.res_m).floor().max(0.0) as usize).min(self.ny - 1);
        iy * self.nx + ix
    }
    /// Centre of a cell, metres.
    pub fn center(&self, i: usize) -> (f64, f64) {
        (
            ((i % self.nx) as f64 + 0.5) * self.res_m,
            ((i / self.nx) as f64 + 0.5) * self.res_m,
        )
    }
    /// Free cells 4-connected to `from` (diagonal moves never cut corners,
    /// so this is also what 8-connected descent can reach).
    pub fn connected_to(&self, from: usize) -> Vec<bool> {
        let mut seen = vec![false; self.len()];
        if from >= self.len() || !self.free[from] {
            return seen;
        }
        let mut stack = vec![from];
        seen[from] = true;
        while let Some(i) = stack.pop() {
            let (x, y) = (i % self.nx, i / self.nx);
            let mut push = |j: usize| {
                if self.free[j] && !seen[j] {
                    seen[j] = true;
                    stack.push(j);
                }
            };
            if x > 0 {
                push(i - 1);
            }
            if x + 1 < self.nx {
                push(i + 1);
            }
            if y > 0 {
                push(i - self.nx);
            }
            if y + 1 < self.ny {
                push(i + self.nx);
            }
        }
        seen
    }

    /// For every cell, a nearby free cell (breadth-first from all free cells
    /// at once): where a robot stands to look at what lies there.
    pub fn nearest_free_table(&self) -> Vec<Option<usize>> {
        let mut out: Vec<Option<usize>> =
            (0..self.len()).map(|i| self.free[i].then_some(i)).collect();
        let mut frontier: std::collections::VecDeque<usize> =
            (0..self.len()).filter(|&i| self.free[i]).collect();
        while let Some(i) = frontier.pop_front() {
            let (x, y) = (i % self.nx, i / self.nx);
            let src = out[i];
            let mut visit = |j: usize| {
                if out[j].is_none() {
                    out[j] = src;
                    frontier.push_back(j);
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < self.nx {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - self.nx);
            }
            if y + 1 < self.ny {
                visit(i + self.nx);
            }
        }
        out
    }

    /// The free cell nearest to (x, y), within `max_m`.
    pub fn nearest_free(&self, x: f64, y: f64, max_m: f64) -> Option<usize> {
        let c = self.cell_of(x, y);
        if self.free[c] {
            return Some(c);
        }
        let r = (max_m / self.res_m).ceil() as i64;
        let (cx, cy) = ((c % self.nx) as i64, (c / self.nx) as i64);
        let mut best: Option<(f64, usize)> = None;
        for dy in -r..=r {
            for dx in -r..=r {
                let (ix, iy) = (cx + dx, cy + dy);
                if ix < 0 || iy < 0 || ix >= self.nx as i64 || iy >= self.ny as i64 {
                    continue;
                }
                let i = iy as usize * self.nx + ix as usize;
                if !self.free[i] {
                    continue;
                }
                let (px, py) = self.center(i);
                let d = ((px - x).powi(2) + (py - y).powi(2)).sqrt();
                if d <= max_m && best.is_none_or(|b| d < b.0) {
                    best = Some((d, i));
                }
            }
        }
        best.map(|b| b.1)
    }
}

struct Level {
    nx: usize,
    ny: usize,
    fixed: Vec<bool>,
    u: Vec<f64>,
    f: Vec<f64>,
    /// Value of neighbours beyond the edge: 1 on the finest level (walls), 0 for corrections.
    edge: f64,
}

impl Level {
    fn neighbours_sum(&self, ix: usize, iy: usize) -> f64 {
        let nx = self.nx;
        let at = |x: i64, y: i64| -> f64 {
            if x < 0 || y < 0 || x >= self.nx as i64 || y >= self.ny as i64 {
                self.edge
            } else {
                self.u[y as usize * nx + x as usize]
            }
        };
        let (x, y) = (ix as i64, iy as i64);
        at(x - 1, y) + at(x + 1, y) + at(x, y - 1) + at(x, y + 1)
    }

    fn smooth(&mut self, sweeps: usize) {
        for _ in 0..sweeps {
            for colour in 0..2 {
                for iy in 0..self.ny {
                    let start = (iy + colour) % 2;
                    for ix in (start..self.nx).step_by(2) {
                        let i = iy * self.nx + ix;
                        if !self.fixed[i] {
                            self.u[i] = (self.f[i] + self.neighbours_sum(ix, iy)) / 4.0;
                        }
                    }
                }
            }
        }
    }

    fn residual(&self) -> Vec<f64> {
        let mut r = vec![0.0; self.u.len()];
        for iy in 0..self.ny {
            for ix in 0..self.nx {
                let i = iy * self.nx + ix;
                if !self.fixed[i] {
                    r[i] = self.f[i] - (4.0 * self.u[i] - self.neighbours_sum(ix, iy));
                }
            }
        }
        r
    }

    fn coarser(&self) -> Option<Level> {
        if self.nx < 4 || self.ny < 4 {
            return None;
        }
        let (cx, cy) = (self.nx.div_ceil(2), self.ny.div_ceil(2));
        // A coarse cell is free only where all its fine cells are: the
        // coarse problem never sees through a wall the fine one has.
        let mut fixed = vec![false; cx * cy];
        for iy in 0..cy * 2 {
            for ix in 0..cx * 2 {
                let wall = ix >= self.nx || iy >= self.ny || self.fixed[iy * self.nx + ix];
                if wall {
                    fixed[(iy / 2) * cx + ix / 2] = true;
                }
            }
        }
        Some(Level {
            nx: cx,
            ny: cy,
            fixed,
            u: vec![0.0; cx * cy],
            f: vec![0.0; cx * cy],
            edge: 0.0,
        })
    }
}

fn v_cycle(levels: &mut [Level]) {
    let (fine, rest) = levels.split_first_mut().expect("at least one level");
    if rest.is_empty() {
        fine.smooth(60);
        return;
    }
    fine.smooth(3);
    let r = fine.residual();
    {
        let coarse = &mut rest[0];
        coarse.f.iter_mut().for_each(|x| *x = 0.0);
        coarse.u.iter_mut().for_each(|x| *x = 0.0);
        for iy in 0..fine.ny {
            for ix in 0..fine.nx {
                let c = (iy / 2) * coarse.nx + ix / 2;
                if !coarse.fixed[c] {
                    // h²-scaled operator: the coarse right-hand side is the
                    // sum of the four fine residuals.
                    coarse.f[c] += r[iy * fine.nx + ix];
                }
            }
        }
    }
    v_cycle(rest);
    let coarse = &rest[0];
    // Bilinear prolongation of the coarse correction (cell-centred: weights
    // 9/16, 3/16, 3/16, 1/16); fixed coarse cells carry no correction.
    let e = |x: i64, y: i64| -> f64 {
        if x < 0 || y < 0 || x >= coarse.nx as i64 || y >= coarse.ny as i64 {
            return 0.0;
        }
        let c = y as usize * coarse.nx + x as usize;
        if coarse.fixed[c] {
            0.0
        } else {
            coarse.u[c]
        }
    };
    for iy in 0..fine.ny {
        for ix in 0..fine.nx {
            let i = iy * fine.nx + ix;
            if fine.fixed[i] {
                continue;
            }
            let (cx, cy) = ((ix / 2) as i64, (iy / 2) as i64);
            let sx = if ix % 2 == 0 { -1 } else { 1 };
            let sy = if iy % 2 == 0 { -1 } else { 1 };
            fine.u[i] += (9.0 * e(cx, cy)
                + 3.0 * e(cx + sx, cy)
                + 3.0 * e(cx, cy + sy)
                + e(cx + sx, cy + sy))
                / 16.0;
        }
    }
    fine.smooth(3);
}

/// A solved harmonic potential with its sink.
#[derive(Debug, Clone)]
pub struct Harmonic {
    /// The complement of the potential, `1 − φ`: 1 at the sink, 0 at walls.
    psi: Vec<f64>,
    sink: usize,
    /// V-cycles the solve took.
    pub cycles: usize,
    /// Largest remaining residual, relative to the potential's complement.
    pub residual: f64,
}

impl Harmonic {
    /// Solves with the sink at free cell `sink`, warm-started from `warm`
    /// (a previous solution on the same grid), until the largest residual is
    /// below `tol` or 500 V-cycles have run.
    pub fn solve(nav: &NavGrid, sink: usize, warm: Option<&Harmonic>, tol: f64) -> Self {
        let n = nav.len();
        // Only the free cells connected to the sink take part; the rest stay
        // at ψ = 0 (unreachable), so no correction can leak into them.
        let connected = nav.connected_to(sink);
        let mut fixed: Vec<bool> = connected.iter().map(|c| !c).collect();
        fixed[sink] = true;
        let mut u = match warm {
            Some(w) if w.psi.len() == n => w.psi.clone(),
            _ => vec![0.0; n],
        };
        for (i, x) in u.iter_mut().enumerate() {
            if !connected[i] {
                *x = 0.0;
            }
        }
        u[sink] = 1.0;
        let mut levels = vec![Level {
            nx: nav.nx,
            ny: nav.ny,
            fixed,
            u,
            f: vec![0.0; n],
            edge: 0.0,
        }];
        while let Some(c) = levels.last().and_then(Level::coarser) {
            levels.push(c);
        }
        let mut cycles = 0;
        let mut residual = f64::INFINITY;
        while cycles < 500 {
            v_cycle(&mut levels);
            cycles += 1;
            let fine = &levels[0];
            residual = fine
                .residual()
                .iter()
                .zip(&fine.u)
                .zip(&fine.fixed)
                .filter(|(_, fixed)| !**fixed)
                .fold(0.0f64, |m, ((r, u), _)| {
                    m.max(r.abs() / (4.0 * u.abs()).max(f64::MIN_POSITIVE))
                });
            if residual < tol {
                break;
            }
        }
        let psi = std::mem::take(&mut levels[0].u);
        Self {
            psi,
            sink,
            cycles,
            residual,
        }
    }

    /// The potential's complement `1 − φ` (1 at the sink, 0 at walls and
    /// wherever the sink cannot be reached).
    pub fn complement(&self) -> &[f64] {
        &self.psi
    }

    fn reachable(&self, i: usize) -> bool {
        self.psi[i] > 0.0
    }

    fn lowest_neighbour(&self, nav: &NavGrid, i: usize) -> Option<(usize, f64)> {
        let (ix, iy) = ((i % nav.nx) as i64, (i / nav.nx) as i64);
        let mut best: Option<(usize, f64)> = None;
        for (dx, dy) in [
            (-1, 0),
            (1, 0),
            (0, -1),
            (0, 1),
            (-1, -1),
            (1, -1),
            (-1, 1),
            (1, 1),
        ] {
            let (x, y) = (ix + dx, iy + dy);
            if x < 0 || y < 0 || x >= nav.nx as i64 || y >= nav.ny as i64 {
                continue;
            }
            let j = y as usize * nav.nx + x as usize;
            if !nav.free[j] {
                continue;
            }
            // Diagonal moves must not cut an obstacle corner.
            if dx != 0 && dy != 0 {
                let a = iy as usize * nav.nx + x as usize;
                let b = y as usize * nav.nx + ix as usize;
                if !nav.free[a] || !nav.free[b] {
                    continue;
                }
            }
            // Descending φ is ascending ψ.
            if self.psi[j] > self.psi[i] && best.is_none_or(|b| self.psi[j] > b.1) {
                best = Some((j, self.psi[j]));
            }
        }
        best
    }

    /// Length of the descent path from every cell to the sink, metres
    /// (infinite where unreachable): one pass in increasing potential.
    pub fn path_lengths(&self, nav: &NavGrid) -> Vec<f64> {
        let mut order: Vec<usize> = (0..nav.len())
            .filter(|&i| nav.free[i] && self.reachable(i))
            .collect();
        order.sort_by(|a, b| self.psi[*b].total_cmp(&self.psi[*a]));
        let mut len = vec![f64::INFINITY; nav.len()];
        len[self.sink] = 0.0;
        for i in order {
            if i == self.sink {
                continue;
            }
            if let Some((j, _)) = self.lowest_neighbour(nav, i) {
                let diag = (i % nav.nx != j % nav.nx) && (i / nav.nx != j / nav.nx);
                let step = if diag { std::f64::consts::SQRT_2 } else { 1.0 } * nav.res_m;
                len[i] = len[j] + step;
            }
        }
        len
    }

    /// The descent path from `from` to the sink, as cell centres.
    pub fn path(&self, nav: &NavGrid, from: usize) -> Option<Vec<(f64, f64)>> {
        if !nav.free[from] || !self.reachable(from) {
            return None;
        }
        let mut out = vec![nav.center(from)];
        let mut i = from;
        while i != self.sink {
            let (j, _) = self.lowest_neighbour(nav, i)?;
            out.push(nav.center(j));
            i = j;
            if out.len() > nav.len() {
                return None;
            }
        }
        Some(out)
    }
}
