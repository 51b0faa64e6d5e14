//! One look's observation field, from where the look was taken (section
//! 5.2.1, the field `V_i` of eq. 5.4): every surface cell in the square
//! around the centre's column that a ray from the camera reaches, with the
//! detection probability of its own range, the look's zoom and the cell's
//! light. The agent that looks and every teammate that hears of the look
//! (chapter 6, the ORM) compute the same field from the same [`Viewpoint`]
//! and the shared map, so a look is sent as its geometry, never as a map.

use crate::grid::Grid;
use crate::map::HomeMap;
use crate::sensor::{light_levels, DetectionModel, Occluders};

/// Where a look was taken from and what it covered.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Viewpoint {
    /// The camera's optical centre, metres.
    pub eye_m: [f64; 3],
    /// The cell the look is centred on.
    pub centre: usize,
    /// Half the side of the square field, in cells.
    pub half_cells: usize,
    /// Zoom, 0 (widest) to 1 (tightest).
    pub zoom01: f64,
    /// Highest surface the camera sees, metres (a robot does not see the top shelf).
    pub max_height_m: f64,
}

/// What every agent shares of the home: the rays' occluders and the light
/// level (0..1) at every cell.
pub struct Scene {
    occ: Occluders,
    light01: Vec<f32>,
}

impl Scene {
    /// The scene of `map` on `grid` with the lights `lights_on` (missing: on).
    pub fn new(grid: &Grid, map: &HomeMap, lights_on: &[bool]) -> Self {
        Self {
            occ: Occluders::new(map),
            light01: light_levels(grid, map, lights_on),
        }
    }

    /// The occluders.
    pub fn occluders(&self) -> &Occluders {
        &self.occ
    }

    /// The light level at every cell.
    pub fn light01(&self) -> &[f32] {
        &self.light01
    }

    /// The field of the look at `vp` by a sensor with detection model `det`:
    /// `(cell, P_d)` for every cell it can detect the target in, appended to
    /// `out` (cleared first), layers outermost, then rows, then columns.
    pub fn field(
        &self,
        grid: &Grid,
        det: &DetectionModel,
        vp: &Viewpoint,
        out: &mut Vec<(usize, f64)>,
    ) {
        self.field_where(grid, det, vp, |_| true, out)
    }

    /// [`Scene::field`] over the cells `keep` holds only (a planner needs
    /// no ray to a cell with no probability left).
    pub fn field_where(
        &self,
        grid: &Grid,
        det: &DetectionModel,
        vp: &Viewpoint,
        keep: impl Fn(usize) -> bool,
        out: &mut Vec<(usize, f64)>,
    ) {
        out.clear();
        let (_, ix, iy) = grid.coords(vp.centre);
        let h = vp.half_cells;
        let e = vp.eye_m;
        // Only what stands between the eye and the square (in plan: every
        // ray stays in the rectangle around both) can hide a cell.
        let (x0, y0) = (ix.saturating_sub(h), iy.saturating_sub(h));
        let (x1, y1) = ((ix + h + 1).min(grid.nx), (iy + h + 1).min(grid.ny));
        let r = grid.res_m;
        let occ = self.occ.within(
            [
                e[0].min(x0 as f64 * r),
                e[1].min(y0 as f64 * r),
                f64::NEG_INFINITY,
            ],
            [
                e[0].max(x1 as f64 * r),
                e[1].max(y1 as f64 * r),
                f64::INFINITY,
            ],
        );
        for l in 0..grid.layers {
            for y in iy.saturating_sub(h)..(iy + h + 1).min(grid.ny) {
                let yc = (y as f64 + 0.5) * grid.res_m;
                for x in ix.saturating_sub(h)..(ix + h + 1).min(grid.nx) {
                    let k = grid.index(l, x, y);
                    if !grid.is_surface(k) || !keep(k) {
                        continue;
                    }
                    let p = [(x as f64 + 0.5) * grid.res_m, yc, grid.height(k)];
                    if p[2] > vp.max_height_m {
                        continue;
                    }
                    let range =
                        ((p[0] - e[0]).powi(2) + (p[1] - e[1]).powi(2) + (p[2] - e[2]).powi(2))
                            .sqrt();
                    let pd = det.pd(range, vp.zoom01, f64::from(self.light01[k]));
                    if pd <= 0.0 || !occ.visible(e, p, grid.place(k)) {
                        continue;
                    }
                    out.push((k, pd));
                }
            }
        }
    }
}
