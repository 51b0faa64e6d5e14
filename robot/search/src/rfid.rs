//! RFID as search evidence (chapter 5's RFID observer): a UHF antenna's
//! read model ([`RfidModel`]: range, beam, the chance of reading a tag in
//! its field in one round, and of a read from outside it) and one
//! inventory round as the belief takes it ([`RfidRound`]): whether the
//! target's tag was read, as a likelihood over the antenna's field. A read
//! the camera has not confirmed still draws the belief into the field; a
//! round without the tag draws it out.
//!
//! Radio passes through furniture, so the field is range and beam only, no
//! line of sight: every grid cell whose point lies within `range_m` of the
//! antenna and `half_beam_deg` of its axis.

use serde::{Deserialize, Serialize};

use crate::grid::Grid;
use crate::vec3::{dot, norm, sub};

/// A UHF RFID antenna's read model.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RfidModel {
    /// Read range, metres.
    pub range_m: f64,
    /// Half the beam's width around the antenna's axis, degrees.
    pub half_beam_deg: f64,
    /// Chance a tag in the field is read in one round.
    pub p_read: f64,
    /// Chance of a read of a tag that is not in the field (a reflection).
    #[serde(default = "default_false_read")]
    pub false_read: f64,
}

fn default_false_read() -> f64 {
    0.02
}

impl Default for RfidModel {
    /// A shelf or robot UHF antenna at 1 W (section 5.3.4): 1.2 m, ±35°,
    /// read seven rounds in ten.
    fn default() -> Self {
        Self {
            range_m: 1.2,
            half_beam_deg: 35.0,
            p_read: 0.7,
            false_read: default_false_read(),
        }
    }
}

impl RfidModel {
    /// The first parameter out of range, with what to give.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        let within = |field: &'static str, v: f64, lo: f64, hi: f64| {
            if v.is_finite() && v > lo && v <= hi {
                Ok(())
            } else {
                Err((field, format!("{v}: give ({lo}, {hi}]")))
            }
        };
        within("range_m", self.range_m, 0.0, 20.0)?;
        within("half_beam_deg", self.half_beam_deg, 0.0, 180.0)?;
        within("p_read", self.p_read, 0.0, 0.99)?;
        if !(self.false_read.is_finite() && self.false_read > 0.0 && self.false_read < self.p_read)
        {
            return Err((
                "false_read",
                format!(
                    "{}: give (0, p_read); 0 would let one read rule out everywhere else",
                    self.false_read
                ),
            ));
        }
        Ok(())
    }

    /// The cells an antenna at `at_m` pointing at `toward_m` reads, each with
    /// its read probability, into `out`.
    pub fn field(
        &self,
        grid: &Grid,
        at_m: [f64; 3],
        toward_m: [f64; 3],
        out: &mut Vec<(usize, f64)>,
    ) {
        out.clear();
        let axis = sub(toward_m, at_m);
        let axis_len = norm(axis);
        let cos_beam = self.half_beam_deg.to_radians().cos();
        // Only the columns within range of the antenna, in index order (as
        // a scan of the whole grid would give them, at a fraction of it).
        let r = self.range_m;
        let (x0, y0) = grid.column_of(at_m[0] - r, at_m[1] - r);
        let (x1, y1) = grid.column_of(at_m[0] + r, at_m[1] + r);
        let cells = (0..grid.layers).flat_map(|layer| {
            (y0..=y1).flat_map(move |iy| (x0..=x1).map(move |ix| (layer, ix, iy)))
        });
        for (layer, ix, iy) in cells {
            let k = grid.index(layer, ix, iy);
            let d = sub(grid.point(k), at_m);
            let r = norm(d);
            if r > self.range_m {
                continue;
            }
            let inside = r < 1e-9 || axis_len < 1e-9 || dot(d, axis) / (r * axis_len) >= cos_beam;
            if inside {
                out.push((k, self.p_read));
            }
        }
    }
}

/// An antenna as one round saw it: where it was, where it pointed, and its
/// read model. A teammate recomputes the round's field from it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RfidAntenna {
    /// The antenna, metres.
    pub at_m: [f64; 3],
    /// A point on its axis, metres.
    pub toward_m: [f64; 3],
    /// Its read model.
    pub model: RfidModel,
}

impl RfidAntenna {
    /// The cells it reads, each with its read probability, into `out`.
    pub fn field(&self, grid: &Grid, out: &mut Vec<(usize, f64)>) {
        self.model.field(grid, self.at_m, self.toward_m, out);
    }
}

/// One inventory round as evidence: the antenna, and whether the target's
/// tag was read.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RfidRound {
    /// The antenna.
    pub antenna: RfidAntenna,
    /// Whether the target's tag was read.
    pub read: bool,
}

impl RfidRound {
    /// Whether `other` is this round again: the same antenna pose, within
    /// a centimetre, and the same outcome. A fixed reader's rounds repeat
    /// while nothing moves; they are one piece of evidence, not many.
    pub fn repeats(&self, other: &RfidRound) -> bool {
        let (a, b) = (&self.antenna, &other.antenna);
        self.read == other.read
            && a.model == b.model
            && norm(sub(a.at_m, b.at_m)) < 0.01
            && norm(sub(a.toward_m, b.toward_m)) < 0.01
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::belief::{Belief, Observation};
    use crate::map::HomeMap;

    fn grid() -> (HomeMap, Grid) {
        let map = HomeMap::load(std::path::Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../deploy/maps/flat-2room.toml"
        )))
        .unwrap();
        let g = Grid::new(&map, 0.1).unwrap();
        (map, g)
    }

    #[test]
    fn a_read_draws_the_belief_into_the_field_and_a_round_without_it_out() {
        let (map, g) = grid();
        let prior = g.prior(&map, "book").unwrap();
        let m = RfidModel::default();
        let (at, toward) = ([1.25, 1.0, 0.5], [1.25, 2.0, 0.45]);
        let mut field = Vec::new();
        m.field(&g, at, toward, &mut field);
        assert!(!field.is_empty());
        let mass = |b: &Belief| {
            let pdf = b.pdf();
            field.iter().map(|(k, _)| pdf[*k]).sum::<f64>()
        };
        let before = Belief::new(&prior, &vec![true; prior.len()]).unwrap();
        let mut hit = before.clone();
        hit.update(&field, Observation::Hit, m.false_read);
        assert!(
            mass(&hit) > 0.5 && mass(&hit) > 5.0 * mass(&before),
            "{} {}",
            mass(&hit),
            mass(&before)
        );
        let mut miss = before.clone();
        miss.update(&field, Observation::Miss, m.false_read);
        assert!(mass(&miss) < mass(&before));
        // Outside the beam or the range: not in the field.
        assert!(field
            .iter()
            .all(|(k, _)| norm(sub(g.point(*k), at)) <= m.range_m));
        let behind = field.iter().any(|(k, _)| g.point(*k)[1] < at[1] - 0.3);
        assert!(!behind, "the beam points north");
    }

    #[test]
    fn a_bad_model_is_refused_by_field_and_a_round_repeats_only_itself() {
        let bad = RfidModel {
            false_read: 0.0,
            ..RfidModel::default()
        };
        assert_eq!(bad.check().unwrap_err().0, "false_read");
        let bad = RfidModel {
            range_m: -1.0,
            ..RfidModel::default()
        };
        assert_eq!(bad.check().unwrap_err().0, "range_m");
        let r = RfidRound {
            antenna: RfidAntenna {
                at_m: [1.0, 1.0, 0.5],
                toward_m: [1.0, 2.0, 0.5],
                model: RfidModel::default(),
            },
            read: true,
        };
        assert!(r.repeats(&r));
        assert!(!r.repeats(&RfidRound { read: false, ..r }));
        let mut moved = r;
        moved.antenna.at_m[0] += 0.5;
        assert!(!r.repeats(&moved));
    }
}
