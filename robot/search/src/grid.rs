//! The probability grid: a layered occupancy grid over the home's horizontal
//! surfaces (section 5.2.1: "a two-layer occupancy grid"), where layer 0 is
//! the floor, layer 1 the tops of furniture, and layers 2.. the shelf levels
//! below the tops. Cell centres are the candidate positions to observe.

use crate::map::{FurnitureKind, HomeMap, MapError};

/// Where a cell lies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Place {
    /// No surface here.
    None,
    /// The open floor.
    Floor,
    /// The floor under a piece of furniture that is open below (index into the map's furniture).
    Under(u16),
    /// A surface of a piece of furniture: its top or a shelf level.
    On(u16),
}

/// The uniform share mixed into every prior (priors never fall below it).
pub const UNIFORM_FLOOR: f64 = 0.05;

/// How past sightings shape the prior ([`Grid::prior_with_history`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HistoryKernelParams {
    /// Kernel width, metres.
    pub sigma_m: f64,
    /// Age at which a sighting's weight falls to 1/e, seconds.
    pub tau_s: f64,
}

impl Default for HistoryKernelParams {
    fn default() -> Self {
        Self {
            sigma_m: 0.3,
            tau_s: 86_400.0,
        }
    }
}

/// A layered grid over a home map.
#[derive(Debug, Clone)]
pub struct Grid {
    /// Cell size, metres.
    pub res_m: f64,
    /// Cells along x.
    pub nx: usize,
    /// Cells along y.
    pub ny: usize,
    /// Layers (floor, tops, shelf levels).
    pub layers: usize,
    place: Vec<Place>,
    height_m: Vec<f32>,
}

impl Grid {
    /// Tessellates `map` at `res_m` (0.01 to 0.5 m).
    pub fn new(map: &HomeMap, res_m: f64) -> Result<Self, MapError> {
        if !(res_m.is_finite() && (0.01 - 1e-12..=0.5).contains(&res_m)) {
            return Err(MapError::Invalid {
                map: map.name.clone(),
                item: "grid".into(),
                reason: format!("resolution {res_m} m: give 0.01 to 0.5 m"),
            });
        }
        let nx = (map.room.width_m / res_m).ceil() as usize;
        let ny = (map.room.depth_m / res_m).ceil() as usize;
        let extra = map
            .furniture
            .iter()
            .map(|f| f.levels_m.len())
            .max()
            .unwrap_or(0);
        let layers = 2 + extra;
        let n = nx * ny * layers;
        let mut g = Grid {
            res_m,
            nx,
            ny,
            layers,
            place: vec![Place::None; n],
            height_m: vec![f32::NAN; n],
        };
        for iy in 0..ny {
            for ix in 0..nx {
                let (x, y) = g.center(ix, iy);
                if x > map.room.width_m || y > map.room.depth_m {
                    continue;
                }
                let over = map.furniture.iter().position(|f| f.contains(x, y));
                let blocked_floor = map.blocks_floor(x, y);
                if !blocked_floor {
                    let i = g.index(0, ix, iy);
                    g.place[i] = match over {
                        Some(fi) => Place::Under(fi as u16),
                        None => Place::Floor,
                    };
                    g.height_m[i] = 0.0;
                }
                if let Some(fi) = over {
                    let f = &map.furniture[fi];
                    let i = g.index(1, ix, iy);
                    g.place[i] = Place::On(fi as u16);
                    g.height_m[i] = f.height_m as f32;
                    let mut levels = f.levels_m.clone();
                    levels.sort_by(f64::total_cmp);
                    for (j, h) in levels.iter().enumerate() {
                        let i = g.index(2 + j, ix, iy);
                        g.place[i] = Place::On(fi as u16);
                        g.height_m[i] = *h as f32;
                    }
                }
            }
        }
        Ok(g)
    }

    /// Cells in all.
    pub fn len(&self) -> usize {
        self.place.len()
    }
    /// Whether the grid has no cells.
    pub fn is_empty(&self) -> bool {
        self.place.is_empty()
    }
    /// Index of a cell.
    pub fn index(&self, layer: usize, ix: usize, iy: usize) -> usize {
        (layer * self.ny + iy) * self.nx + ix
    }
    /// `(layer, ix, iy)` of an index.
    pub fn coords(&self, i: usize) -> (usize, usize, usize) {
        let per = self.nx * self.ny;
        (i / per, i % per % self.nx, i % per / self.nx)
    }
    /// Centre of column `(ix, iy)`, metres.
    pub fn center(&self, ix: usize, iy: usize) -> (f64, f64) {
        (
            (ix as f64 + 0.5) * self.res_m,
            (iy as f64 + 0.5) * self.res_m,
        )
    }
    /// The cell's place.
    pub fn place(&self, i: usize) -> Place {
        self.place[i]
    }
    /// Whether an object can lie in the cell.
    pub fn is_surface(&self, i: usize) -> bool {
        self.place[i] != Place::None
    }
    /// 3-D centre of a surface cell (on the surface), metres.
    pub fn point(&self, i: usize) -> [f64; 3] {
        let (_, ix, iy) = self.coords(i);
        let (x, y) = self.center(ix, iy);
        [x, y, f64::from(self.height_m[i])]
    }
    /// The surface height of cell `i`, metres (0 where there is no surface).
    pub fn height(&self, i: usize) -> f64 {
        f64::from(self.height_m[i])
    }
    /// The column of a point, clamped into the grid.
    pub fn column_of(&self, x: f64, y: f64) -> (usize, usize) {
        let ix = ((x / self.res_m).floor().max(0.0) as usize).min(self.nx - 1);
        let iy = ((y / self.res_m).floor().max(0.0) as usize).min(self.ny - 1);
        (ix, iy)
    }

    /// The surface cell nearest a point: in its column, the layer whose
    /// surface height is closest to the point's.
    pub fn cell_at(&self, p_m: [f64; 3]) -> usize {
        let (ix, iy) = self.column_of(p_m[0], p_m[1]);
        (0..self.layers)
            .map(|l| self.index(l, ix, iy))
            .filter(|k| self.is_surface(*k))
            .min_by(|a, b| {
                (self.height(*a) - p_m[2])
                    .abs()
                    .total_cmp(&(self.height(*b) - p_m[2]).abs())
            })
            .unwrap_or_else(|| self.index(0, ix, iy))
    }

    /// The prior PDF of `class`: the map's placement weights per place,
    /// normalised, mixed with a [`UNIFORM_FLOOR`] share spread uniformly over
    /// every surface cell.
    pub fn prior(&self, map: &HomeMap, class: &str) -> Result<Vec<f64>, MapError> {
        let p = map.prior(class)?;
        let weight_of = |kind: FurnitureKind| p.on.get(kind.as_str()).copied().unwrap_or(0.0);
        let mut w: Vec<f64> = self
            .place
            .iter()
            .map(|pl| match pl {
                Place::None => 0.0,
                Place::Floor | Place::Under(_) => p.floor,
                Place::On(fi) => weight_of(map.furniture[usize::from(*fi)].kind),
            })
            .collect();
        let surfaces = self.place.iter().filter(|p| **p != Place::None).count() as f64;
        let total: f64 = w.iter().sum();
        for (wi, pl) in w.iter_mut().zip(&self.place) {
            if *pl == Place::None {
                continue;
            }
            let class_share = if total > 0.0 { *wi / total } else { 0.0 };
            let floor_share = 1.0 / surfaces;
            *wi = (1.0 - UNIFORM_FLOOR) * class_share + UNIFORM_FLOOR * floor_share;
            if total <= 0.0 {
                *wi = floor_share;
            }
        }
        Ok(w)
    }

    /// The prior with the tag's detection history (section 1.2): a
    /// Gaussian kernel of `params.sigma_m` at each past sighting, weighted
    /// `exp(−age/τ)`, mixed with the class prior `base` by the history's
    /// total weight `W` as `W/(1+W)`, and the [`UNIFORM_FLOOR`] kept under
    /// every surface cell. Sightings off every surface add nothing.
    pub fn prior_with_history(
        &self,
        base: &[f64],
        history: &[([f64; 3], f64)],
        params: HistoryKernelParams,
    ) -> Vec<f64> {
        let surfaces = self
            .place
            .iter()
            .filter(|p| **p != Place::None)
            .count()
            .max(1) as f64;
        let mut kernels = vec![0.0f64; self.len()];
        let mut weight_total = 0.0;
        let reach = (3.0 * params.sigma_m / self.res_m).ceil() as isize;
        for (pos, age_s) in history {
            let w = (-age_s.max(0.0) / params.tau_s).exp();
            if w.is_nan() || w <= 0.0 {
                continue;
            }
            let (cx, cy) = self.column_of(pos[0], pos[1]);
            let mut mass = Vec::new();
            for l in 0..self.layers {
                for dy in -reach..=reach {
                    for dx in -reach..=reach {
                        let (x, y) = (cx as isize + dx, cy as isize + dy);
                        if x < 0 || y < 0 || x >= self.nx as isize || y >= self.ny as isize {
                            continue;
                        }
                        let i = self.index(l, x as usize, y as usize);
                        if !self.is_surface(i) {
                            continue;
                        }
                        let p = self.point(i);
                        let d2 = (p[0] - pos[0]).powi(2)
                            + (p[1] - pos[1]).powi(2)
                            + (p[2] - pos[2]).powi(2);
                        mass.push((i, (-d2 / (2.0 * params.sigma_m.powi(2))).exp()));
                    }
                }
            }
            let sum: f64 = mass.iter().map(|(_, m)| m).sum();
            if sum <= 0.0 {
                continue;
            }
            for (i, m) in mass {
                kernels[i] += w * m / sum;
            }
            weight_total += w;
        }
        let base_total: f64 = base.iter().sum::<f64>().max(f64::MIN_POSITIVE);
        let h = weight_total / (1.0 + weight_total);
        self.place
            .iter()
            .enumerate()
            .map(|(i, pl)| {
                if *pl == Place::None {
                    return 0.0;
                }
                let k = if weight_total > 0.0 {
                    kernels[i] / weight_total
                } else {
                    0.0
                };
                let mixed = (1.0 - h) * base[i] / base_total + h * k;
                (1.0 - UNIFORM_FLOOR) * mixed + UNIFORM_FLOOR / surfaces
            })
            .collect()
    }

    /// Samples a surface cell from `pdf` with a uniform number `u` in [0, 1).
    pub fn sample(pdf: &[f64], u: f64) -> usize {
        let total: f64 = pdf.iter().sum();
        let mut acc = 0.0;
        let target = u.clamp(0.0, 1.0) * total;
        for (i, p) in pdf.iter().enumerate() {
            acc += p;
            if acc > target && *p > 0.0 {
                return i;
            }
        }
        pdf.iter().rposition(|p| *p > 0.0).unwrap_or(0)
    }
}
