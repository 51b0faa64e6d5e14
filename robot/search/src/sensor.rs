//! Sensor models: detection probability, lighting, and the per-agent
//! visibility map `M_c` (section 5.2.1) by ray casting against the map's
//! furniture and obstacles.

use serde::Deserialize;
use thiserror::Error;

use crate::grid::{Grid, Place};
use crate::map::{HomeMap, Side};

/// Largest detection probability any sensor file may claim.
pub const MAX_PD: f64 = 0.95;

/// How likely a look detects the target, by range, zoom and light.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DetectionModel {
    /// Detection probability at close range, full zoom-free view, full light (≤ 0.95).
    pub pd_max: f64,
    /// Up to this range the range factor is 1, metres.
    pub full_range_m: f64,
    /// At this range the range factor reaches 0, metres.
    pub zero_range_m: f64,
    /// Fraction of `pd_max` lost at the highest zoom (image noise and blur).
    #[serde(default)]
    pub zoom_penalty: f64,
    /// Range factor in darkness (0..1): what is left when no light reaches a cell.
    pub dark_factor: f64,
    /// Probability that a look reports the target where it is not.
    pub false_alarm: f64,
}

/// A detection model parameter out of range, and what to give.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("{0}")]
pub struct DetectionModelError(String);

impl DetectionModel {
    /// Checks the parameters.
    pub fn validate(&self) -> Result<(), DetectionModelError> {
        self.check().map_err(DetectionModelError)
    }

    fn check(&self) -> Result<(), String> {
        if !(self.pd_max > 0.0 && self.pd_max <= MAX_PD) {
            return Err(format!("pd_max = {}: give (0, {MAX_PD}]", self.pd_max));
        }
        if !(self.full_range_m >= 0.0
            && self.zero_range_m > self.full_range_m
            && self.zero_range_m.is_finite())
        {
            return Err(format!(
                "ranges {} .. {} m: need 0 <= full_range_m < zero_range_m",
                self.full_range_m, self.zero_range_m
            ));
        }
        for (n, v) in [
            ("zoom_penalty", self.zoom_penalty),
            ("dark_factor", self.dark_factor),
            ("false_alarm", self.false_alarm),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("{n} = {v}: give 0 to 1"));
            }
        }
        if self.false_alarm >= self.pd_max {
            return Err("false_alarm must be below pd_max".into());
        }
        Ok(())
    }

    /// The range factor at `range_m`.
    pub fn range_factor(&self, range_m: f64) -> f64 {
        if range_m <= self.full_range_m {
            1.0
        } else if range_m >= self.zero_range_m {
            0.0
        } else {
            1.0 - (range_m - self.full_range_m) / (self.zero_range_m - self.full_range_m)
        }
    }

    /// Detection probability for a cell at `range_m`, zoom fraction `zoom01`
    /// (0 widest … 1 tightest) and light level `light01`.
    pub fn pd(&self, range_m: f64, zoom01: f64, light01: f64) -> f64 {
        let light = self.dark_factor + (1.0 - self.dark_factor) * light01.clamp(0.0, 1.0);
        self.pd_max
            * self.range_factor(range_m)
            * (1.0 - self.zoom_penalty * zoom01.clamp(0.0, 1.0))
            * light
    }
}

/// Light level (0..1) at every cell with the map's lights, `on[i]` telling
/// which are switched on.
pub fn light_levels(grid: &Grid, map: &HomeMap, on: &[bool]) -> Vec<f32> {
    let mut out = vec![0.0f32; grid.len()];
    for (i, o) in out.iter_mut().enumerate() {
        if !grid.is_surface(i) {
            continue;
        }
        let p = grid.point(i);
        let mut level = 0.0;
        for (l, light) in map.lights.iter().enumerate() {
            if !on.get(l).copied().unwrap_or(true) {
                continue;
            }
            let d2 = (p[0] - light.x_m).powi(2)
                + (p[1] - light.y_m).powi(2)
                + (p[2] - light.z_m).powi(2);
            level += 1.0 / (1.0 + d2 / light.radius_m.powi(2));
        }
        *o = level.min(1.0) as f32;
    }
    out
}

/// An axis-aligned box the rays test against.
#[derive(Debug, Clone)]
struct Aabb {
    /// Shelf boards (levels and top), ascending.
    boards: Vec<f64>,
    lo: [f64; 3],
    hi: [f64; 3],
    /// For a shelf: the open face, through which its levels are seen.
    open: Option<Side>,
    furniture: Option<usize>,
}

/// Where a segment first enters a box: parameter t in [0, 1] and the face axis/sign.
fn entry(b: &Aabb, a: [f64; 3], d: [f64; 3]) -> Option<(f64, usize, bool)> {
    let (mut t0, mut t1) = (0.0f64, 1.0f64);
    let mut face = (usize::MAX, false);
    for k in 0..3 {
        if d[k].abs() < 1e-12 {
            if a[k] <= b.lo[k] || a[k] >= b.hi[k] {
                return None;
            }
            continue;
        }
        let (mut ta, mut tb) = ((b.lo[k] - a[k]) / d[k], (b.hi[k] - a[k]) / d[k]);
        let mut entering_hi = false;
        if ta > tb {
            std::mem::swap(&mut ta, &mut tb);
            entering_hi = true;
        }
        if ta > t0 {
            t0 = ta;
            face = (k, entering_hi);
        }
        t1 = t1.min(tb);
        if t0 >= t1 {
            return None;
        }
    }
    Some((t0, face.0, face.1))
}

fn side_matches(side: Side, axis: usize, hi: bool) -> bool {
    matches!(
        (side, axis, hi),
        (Side::PlusX, 0, true)
            | (Side::MinusX, 0, false)
            | (Side::PlusY, 1, true)
            | (Side::MinusY, 1, false)
    )
}

/// Ray caster over a map's furniture and obstacles.
pub struct Occluders {
    boxes: Vec<Aabb>,
}

impl Occluders {
    /// Builds the occluders of `map`: obstacles and closed furniture as solid
    /// boxes, tables and desks as their top slab (5 cm), shelves as boxes open
    /// on one side.
    pub fn new(map: &HomeMap) -> Self {
        let mut boxes = Vec::new();
        for o in &map.obstacles {
            boxes.push(Aabb {
                boards: Vec::new(),
                lo: [o.x_m, o.y_m, 0.0],
                hi: [o.x_m + o.w_m, o.y_m + o.d_m, o.height_m],
                open: None,
                furniture: None,
            });
        }
        for (fi, f) in map.furniture.iter().enumerate() {
            let bottom = if f.is_open_below() {
                (f.height_m - 0.05).max(0.0)
            } else {
                0.0
            };
            let mut boards = f.levels_m.clone();
            boards.push(f.height_m);
            boards.sort_by(f64::total_cmp);
            boxes.push(Aabb {
                boards,
                lo: [f.x_m, f.y_m, bottom],
                hi: [f.x_m + f.w_m, f.y_m + f.d_m, f.height_m],
                open: if f.levels_m.is_empty() {
                    None
                } else {
                    f.open_side
                },
                furniture: Some(fi),
            });
        }
        Self { boxes }
    }

    /// Whether the surface point `p` of cell `place` is seen from `eye`.
    pub fn visible(&self, eye: [f64; 3], p: [f64; 3], place: Place) -> bool {
        Self::visible_among(self.boxes.iter(), eye, p, place)
    }

    /// The occluders that can stand between a point of the box `lo..hi`
    /// and a point of the same box: every ray between two of its points
    /// stays inside it, so no other box can block one.
    pub fn within(&self, lo: [f64; 3], hi: [f64; 3]) -> Near<'_> {
        Near(
            self.boxes
                .iter()
                .filter(|b| (0..3).all(|k| b.lo[k] <= hi[k] && b.hi[k] >= lo[k]))
                .collect(),
        )
    }

    fn visible_among<'a>(
        boxes: impl Iterator<Item = &'a Aabb>,
        eye: [f64; 3],
        p: [f64; 3],
        place: Place,
    ) -> bool {
        // Aim a centimetre above the surface.
        let target = [p[0], p[1], p[2] + 0.01];
        let d = [target[0] - eye[0], target[1] - eye[1], target[2] - eye[2]];
        for b in boxes {
            let own = matches!(place, Place::On(fi) if b.furniture == Some(usize::from(fi)));
            let Some((t, axis, hi)) = entry(b, eye, d) else {
                continue;
            };
            if t >= 1.0 - 1e-9 {
                continue;
            }
            if own {
                // Inside its own shelf: seen only through the open face.
                match b.open {
                    Some(side) if side_matches(side, axis, hi) => {
                        // Between this level and the board above it.
                        let z_in = eye[2] + t * d[2];
                        let above = b
                            .boards
                            .iter()
                            .copied()
                            .find(|h| *h > p[2] + 1e-9)
                            .unwrap_or(b.hi[2]);
                        if z_in >= p[2] - 1e-9 && z_in <= above + 1e-9 {
                            continue;
                        }
                        return false;
                    }
                    _ if target[2] >= b.hi[2] - 1e-9 => continue,
                    _ => return false,
                }
            }
            return false;
        }
        true
    }
}

/// The occluders near one look ([`Occluders::within`]).
pub struct Near<'a>(Vec<&'a Aabb>);

impl Near<'_> {
    /// Whether the surface point `p` of cell `place` is seen from `eye`; both
    /// must lie in the box the occluders were chosen for.
    pub fn visible(&self, eye: [f64; 3], p: [f64; 3], place: Place) -> bool {
        Occluders::visible_among(self.0.iter().copied(), eye, p, place)
    }
}
