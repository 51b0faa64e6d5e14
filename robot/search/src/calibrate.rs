//! An installer's calibration of a PTZ head's mount: from marks whose place
//! in the home is known (a table corner, a tape cross on the floor) and how
//! the head saw each one — centred on it at a read-back pan and tilt, or at
//! a pixel of a frame taken at a known pan, tilt and zoom — solve the
//! mount's position, heading and pitch ([`MountPose`]) by least squares on
//! the angle between each mark's seen ray and the ray to where it is
//! (Levenberg–Marquardt over the five unknowns, from several headings so
//! that a poor first guess does not trap it).
//!
//! A fit is refused, naming why, when there are too few marks, when they do
//! not pin the pose down (all on one line through the head, say), when its
//! root-mean-square error passes the installer's bound (a mark mistyped or
//! mis-centred), or when it moves the camera implausibly far from the map's
//! mount.

use nalgebra::{SMatrix, SVector};
use thiserror::Error;

use crate::ptz::{MountPose, PtzGeometry, ZoomTable};
use crate::vec3::{dot, norm, sub, unit};

/// How the head saw one mark.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Seen {
    /// The head centred on it, at this pan and tilt (radians).
    Centred {
        /// Pan, radians.
        pan_rad: f64,
        /// Tilt, radians.
        tilt_rad: f64,
    },
    /// At pixel (`u_px`, `v_px`) of a `width_px` × `height_px` frame taken
    /// at this pan, tilt and zoom.
    Pixel {
        /// Pan, radians.
        pan_rad: f64,
        /// Tilt, radians.
        tilt_rad: f64,
        /// Zoom, 0..1.
        zoom01: f64,
        /// Column, px.
        u_px: f64,
        /// Row, px.
        v_px: f64,
        /// Frame width, px.
        width_px: u32,
        /// Frame height, px.
        height_px: u32,
    },
}

/// One mark: where it is in the home and how the head saw it.
#[derive(Debug, Clone, PartialEq)]
pub struct Mark {
    /// Its name, for the installer.
    pub name: String,
    /// Where it is, metres.
    pub at_m: [f64; 3],
    /// How the head saw it.
    pub seen: Seen,
}

/// A mark's error under a fit.
#[derive(Debug, Clone, PartialEq)]
pub struct MarkError {
    /// The mark.
    pub name: String,
    /// Angle between its seen ray and the ray to it, degrees.
    pub error_deg: f64,
    /// That angle as a distance at the mark, metres.
    pub error_m: f64,
}

/// A solved mount.
#[derive(Debug, Clone, PartialEq)]
pub struct Fit {
    /// The pose, with its residual and marks recorded.
    pub pose: MountPose,
    /// Root-mean-square pointing error, degrees.
    pub rms_deg: f64,
    /// Each mark's error.
    pub marks: Vec<MarkError>,
}

/// Why a calibration was refused.
#[derive(Debug, Error, PartialEq)]
pub enum CalibrateError {
    /// Too few marks to solve five unknowns.
    #[error("{got} marks: a mount's pose needs at least {need}, spread across the room")]
    TooFew {
        /// Marks given.
        got: usize,
        /// Marks needed.
        need: usize,
    },
    /// A mark is not usable.
    #[error("mark {name}: {reason}")]
    Mark {
        /// The mark.
        name: String,
        /// Why.
        reason: String,
    },
    /// The marks do not determine the pose.
    #[error("the marks do not pin the mount down ({0}): use marks at different distances and directions from the camera")]
    Degenerate(String),
    /// The best fit is too poor.
    #[error("a bad fit: the marks disagree by {rms_deg:.2}° (root mean square; at most {max_deg}° accepted); worst is {worst} at {worst_deg:.2}° ({worst_m:.2} m): check its position and how the head saw it")]
    BadFit {
        /// Root-mean-square error, degrees.
        rms_deg: f64,
        /// The bound, degrees.
        max_deg: f64,
        /// The mark fitting worst.
        worst: String,
        /// Its error, degrees.
        worst_deg: f64,
        /// Its error at the mark, metres.
        worst_m: f64,
    },
    /// The fit moves the camera implausibly far from the map's mount.
    #[error("the fit puts the camera {shift_m:.2} m from the map's mount (at most {max_m} m accepted): check the mount and the marks")]
    Moved {
        /// How far, metres.
        shift_m: f64,
        /// The bound, metres.
        max_m: f64,
    },
}

/// What a calibration accepts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bounds {
    /// Largest root-mean-square pointing error accepted, degrees.
    pub max_rms_deg: f64,
    /// Farthest the solved camera may be from the map's mount, metres.
    pub max_shift_m: f64,
}

impl Default for Bounds {
    fn default() -> Self {
        Self {
            max_rms_deg: 1.0,
            max_shift_m: 1.0,
        }
    }
}

/// Fewest marks accepted (two angles each; five unknowns, and a spare).
pub const MIN_MARKS: usize = 3;

type P = SVector<f64, 5>;

fn geometry(p: &P, zoom: &ZoomTable) -> PtzGeometry {
    PtzGeometry {
        eye_m: [p[0], p[1], p[2]],
        yaw_rad: p[3],
        pitch_rad: p[4],
        zoom: zoom.clone(),
    }
}

/// The seen ray of `m` from the head at `g`.
fn seen_ray(g: &PtzGeometry, m: &Mark) -> [f64; 3] {
    match m.seen {
        Seen::Centred { pan_rad, tilt_rad } => g.axis(pan_rad, tilt_rad),
        Seen::Pixel {
            pan_rad,
            tilt_rad,
            zoom01,
            u_px,
            v_px,
            width_px,
            height_px,
        } => g
            .view(pan_rad, tilt_rad, zoom01, width_px, height_px)
            .ray(u_px, v_px),
    }
}

fn residuals(p: &P, zoom: &ZoomTable, marks: &[Mark], out: &mut Vec<f64>) {
    out.clear();
    let g = geometry(p, zoom);
    for m in marks {
        let r = seen_ray(&g, m);
        let q = unit(sub(m.at_m, g.eye_m));
        out.extend([r[0] - q[0], r[1] - q[1], r[2] - q[2]]);
    }
}

fn cost(r: &[f64]) -> f64 {
    r.iter().map(|v| v * v).sum()
}

/// Levenberg–Marquardt from `start`; the solution, its cost and JᵀJ there.
fn solve_from(start: P, zoom: &ZoomTable, marks: &[Mark]) -> (P, f64, SMatrix<f64, 5, 5>) {
    let n = marks.len() * 3;
    let (mut p, mut r, mut rp) = (start, Vec::with_capacity(n), Vec::with_capacity(n));
    residuals(&p, zoom, marks, &mut r);
    let mut c = cost(&r);
    let mut lambda = 1e-3;
    let mut jtj = SMatrix::<f64, 5, 5>::zeros();
    for _ in 0..200 {
        // The Jacobian by central differences.
        let mut j = vec![[0.0; 5]; n];
        for k in 0..5 {
            let h = 1e-6;
            let (mut a, mut b) = (p, p);
            a[k] += h;
            b[k] -= h;
            let (mut ra, mut rb) = (Vec::with_capacity(n), Vec::with_capacity(n));
            residuals(&a, zoom, marks, &mut ra);
            residuals(&b, zoom, marks, &mut rb);
            for i in 0..n {
                j[i][k] = (ra[i] - rb[i]) / (2.0 * h);
            }
        }
        jtj = SMatrix::zeros();
        let mut jtr = P::zeros();
        for i in 0..n {
            for a in 0..5 {
                jtr[a] += j[i][a] * r[i];
                for b in 0..5 {
                    jtj[(a, b)] += j[i][a] * j[i][b];
                }
            }
        }
        let mut improved = false;
        for _ in 0..20 {
            let mut m = jtj;
            for d in 0..5 {
                m[(d, d)] += lambda * jtj[(d, d)].max(1e-12);
            }
            let Some(step) = m.cholesky().map(|ch| ch.solve(&(-jtr))) else {
                lambda *= 10.0;
                continue;
            };
            let q = p + step;
            residuals(&q, zoom, marks, &mut rp);
            let cq = cost(&rp);
            if cq < c {
                let done = (c - cq) < 1e-15 * c.max(1e-30) || step.norm() < 1e-12;
                (p, c) = (q, cq);
                std::mem::swap(&mut r, &mut rp);
                lambda = (lambda / 10.0).max(1e-12);
                improved = !done;
                break;
            }
            lambda *= 10.0;
        }
        if !improved {
            break;
        }
    }
    (p, c, jtj)
}

/// Solves the mount's pose from `marks` seen through a lens of `zoom`,
/// starting from `start` (the map's mount and a rough heading and pitch),
/// refused beyond `bounds`.
pub fn solve(
    marks: &[Mark],
    zoom: &ZoomTable,
    start: &MountPose,
    bounds: Bounds,
) -> Result<Fit, CalibrateError> {
    if marks.len() < MIN_MARKS {
        return Err(CalibrateError::TooFew {
            got: marks.len(),
            need: MIN_MARKS,
        });
    }
    for m in marks {
        let bad = |reason: &str| CalibrateError::Mark {
            name: m.name.clone(),
            reason: reason.into(),
        };
        if m.at_m.iter().any(|v| !v.is_finite()) {
            return Err(bad("its position is not finite"));
        }
        if norm(sub(m.at_m, start.eye_m())) < 0.2 {
            return Err(bad("it is at the camera itself"));
        }
        if let Seen::Pixel {
            u_px,
            v_px,
            width_px,
            height_px,
            zoom01,
            ..
        } = m.seen
        {
            if width_px == 0
                || height_px == 0
                || !(0.0..=f64::from(width_px)).contains(&u_px)
                || !(0.0..=f64::from(height_px)).contains(&v_px)
            {
                return Err(bad("its pixel is outside its frame"));
            }
            if !(0.0..=1.0).contains(&zoom01) {
                return Err(bad("its frame's zoom is outside 0..1"));
            }
        }
    }
    let s = P::from([
        start.x_m,
        start.y_m,
        start.z_m,
        start.yaw_deg.to_radians(),
        start.pitch_deg.to_radians(),
    ]);
    let mut best: Option<(P, f64, SMatrix<f64, 5, 5>)> = None;
    for k in 0..8 {
        let mut p = s;
        p[3] += f64::from(k) * std::f64::consts::FRAC_PI_4;
        let found = solve_from(p, zoom, marks);
        if best.as_ref().is_none_or(|b| found.1 < b.1) {
            best = Some(found);
        }
    }
    let (p, _, jtj) = best.expect("eight starts");
    let eig = jtj.symmetric_eigen().eigenvalues;
    let (lo, hi) = (eig.min(), eig.max());
    if hi.is_nan() || hi <= 0.0 || lo / hi < 1e-10 {
        return Err(CalibrateError::Degenerate(format!(
            "conditioning {:.1e}",
            if hi > 0.0 { lo / hi } else { 0.0 }
        )));
    }
    let g = geometry(&p, zoom);
    let errors: Vec<MarkError> = marks
        .iter()
        .map(|m| {
            let r = seen_ray(&g, m);
            let to = sub(m.at_m, g.eye_m);
            let ang = dot(r, unit(to)).clamp(-1.0, 1.0).acos();
            MarkError {
                name: m.name.clone(),
                error_deg: ang.to_degrees(),
                error_m: ang.tan().abs().min(1e3) * norm(to),
            }
        })
        .collect();
    let rms_deg =
        (errors.iter().map(|e| e.error_deg.powi(2)).sum::<f64>() / errors.len() as f64).sqrt();
    let worst = errors
        .iter()
        .max_by(|a, b| a.error_deg.total_cmp(&b.error_deg))
        .expect("at least three marks");
    if rms_deg.is_nan() || rms_deg > bounds.max_rms_deg {
        return Err(CalibrateError::BadFit {
            rms_deg,
            max_deg: bounds.max_rms_deg,
            worst: worst.name.clone(),
            worst_deg: worst.error_deg,
            worst_m: worst.error_m,
        });
    }
    let shift_m = norm(sub(g.eye_m, start.eye_m()));
    if shift_m > bounds.max_shift_m {
        return Err(CalibrateError::Moved {
            shift_m,
            max_m: bounds.max_shift_m,
        });
    }
    let mut pose = g.pose();
    pose.yaw_deg = (pose.yaw_deg + 180.0).rem_euclid(360.0) - 180.0;
    pose.residual_deg = Some((rms_deg * 1e4).round() / 1e4);
    pose.marks = Some(marks.len() as u32);
    Ok(Fit {
        pose,
        rms_deg,
        marks: errors,
    })
}

/// One mark as an installer writes it (`[[mark]]` of a marks file).
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MarkEntry {
    /// Its name ("desk, front left corner").
    pub name: String,
    /// Where it is in the home map, metres.
    pub at_m: [f64; 3],
    /// The head's pan when centred on it, or when the frame was taken, degrees.
    pub pan_deg: Option<f64>,
    /// ... and its tilt, degrees.
    pub tilt_deg: Option<f64>,
    /// The frame's zoom, 0..1 (with `pixel`).
    pub zoom: Option<f64>,
    /// Where the mark is in the frame, px (column, row); none: the head
    /// was centred on it.
    pub pixel: Option<[f64; 2]>,
    /// The frame's size, px (with `pixel`).
    pub frame_px: Option<[u32; 2]>,
}

/// A marks file: the marks an installer measured.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MarksFile {
    /// The marks.
    #[serde(rename = "mark", default)]
    pub marks: Vec<MarkEntry>,
}

impl MarkEntry {
    /// How the head saw it, if the file says (pan and tilt given); none:
    /// the head is still to be centred on it and read.
    pub fn seen(&self) -> Result<Option<Seen>, String> {
        let (pan, tilt) = match (self.pan_deg, self.tilt_deg) {
            (Some(p), Some(t)) => (p, t),
            (None, None) => {
                if self.pixel.is_some() || self.zoom.is_some() || self.frame_px.is_some() {
                    return Err(
                        "`pixel`, `zoom` and `frame_px` need `pan_deg` and `tilt_deg`".into(),
                    );
                }
                return Ok(None);
            }
            _ => return Err("give both `pan_deg` and `tilt_deg`, or neither".into()),
        };
        if !pan.is_finite() || pan.abs() > 180.0 {
            return Err(format!("pan_deg: {pan} is outside [-180, 180]"));
        }
        if !tilt.is_finite() || tilt.abs() > 90.0 {
            return Err(format!("tilt_deg: {tilt} is outside [-90, 90]"));
        }
        let (pan_rad, tilt_rad) = (pan.to_radians(), tilt.to_radians());
        Ok(Some(match (self.pixel, self.frame_px) {
            (None, None) => Seen::Centred { pan_rad, tilt_rad },
            (Some([u, v]), Some([w, h])) => Seen::Pixel {
                pan_rad,
                tilt_rad,
                zoom01: self.zoom.ok_or("`pixel` needs the frame's `zoom`")?,
                u_px: u,
                v_px: v,
                width_px: w,
                height_px: h,
            },
            _ => return Err("`pixel` and `frame_px` go together".into()),
        }))
    }
}

/// Parses a marks file; `origin` names it in errors, with the mark at fault.
pub fn parse_marks(text: &str, origin: &str) -> Result<Vec<MarkEntry>, String> {
    let f: MarksFile = toml::from_str(text).map_err(|e| format!("{origin}: {e}"))?;
    if f.marks.is_empty() {
        return Err(format!("{origin}: no [[mark]] in it"));
    }
    for (i, m) in f.marks.iter().enumerate() {
        if m.name.trim().is_empty() {
            return Err(format!("{origin}: mark {}: `name` is empty", i + 1));
        }
        if f.marks[..i].iter().any(|o| o.name == m.name) {
            return Err(format!(
                "{origin}: mark {}: the name `{}` is used twice",
                i + 1,
                m.name
            ));
        }
        if m.at_m.iter().any(|v| !v.is_finite() || v.abs() > 1000.0) {
            return Err(format!(
                "{origin}: mark `{}`: at_m is not a position in metres",
                m.name
            ));
        }
        m.seen()
            .map_err(|e| format!("{origin}: mark `{}`: {e}", m.name))?;
    }
    Ok(f.marks)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn truth() -> PtzGeometry {
        PtzGeometry::new(
            &MountPose::new([0.35, 0.2, 2.35], 0.9, -0.75),
            ZoomTable::new(&[[0.0, 60.0], [0.4, 30.0], [1.0, 6.6]]).unwrap(),
        )
    }

    const POINTS: [[f64; 3]; 5] = [
        [3.0, 3.5, 0.0],
        [1.2, 2.8, 0.75],
        [3.8, 1.0, 0.45],
        [2.5, 2.0, 0.0],
        [0.9, 3.9, 1.6],
    ];

    fn nominal() -> MountPose {
        MountPose::new([0.3, 0.3, 2.4], 0.6, -0.785)
    }

    #[test]
    fn a_marks_file_names_the_mark_at_fault() {
        let ok = "[[mark]]\nname = \"a\"\nat_m = [1.0, 2.0, 0.0]\n[[mark]]\nname = \"b\"\nat_m = [1.0, 2.0, 0.0]\npan_deg = 3.0\ntilt_deg = -4.0\n";
        let m = parse_marks(ok, "m.toml").unwrap();
        assert_eq!(m[0].seen(), Ok(None));
        assert!(matches!(m[1].seen(), Ok(Some(Seen::Centred { .. }))));
        let bad = ok.replace("tilt_deg = -4.0\n", "");
        assert!(parse_marks(&bad, "m.toml")
            .unwrap_err()
            .contains("mark `b`"));
        let twice = ok.replace("\"b\"", "\"a\"");
        assert!(parse_marks(&twice, "m.toml").unwrap_err().contains("twice"));
    }

    #[test]
    fn centred_marks_recover_a_known_mount() {
        let g = truth();
        let marks: Vec<Mark> = POINTS
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let (pan, tilt, _) = g.angles(*p);
                Mark {
                    name: format!("m{i}"),
                    at_m: *p,
                    seen: Seen::Centred {
                        pan_rad: pan,
                        tilt_rad: tilt,
                    },
                }
            })
            .collect();
        let fit = solve(&marks, &g.zoom, &nominal(), Bounds::default()).unwrap();
        assert!(fit.rms_deg < 1e-4, "{fit:?}");
        assert!(norm(sub(fit.pose.eye_m(), g.eye_m)) < 1e-3, "{fit:?}");
        assert!((fit.pose.yaw_deg.to_radians() - 0.9).abs() < 1e-4);
        assert!((fit.pose.pitch_deg.to_radians() + 0.75).abs() < 1e-4);
    }

    #[test]
    fn pixel_marks_recover_a_known_mount_and_a_wrong_mark_is_refused_by_name() {
        let g = truth();
        let (pan, tilt, zoom) = (0.1, 0.05, 0.2);
        let mut marks: Vec<Mark> = POINTS
            .iter()
            .enumerate()
            .filter_map(|(i, p)| {
                // Each mark from a frame aimed a little off it.
                let (pp, tt, _) = g.angles(*p);
                let (pan, tilt) = (pp + pan * 0.3, tt - tilt * 0.2);
                let v = g.view(pan, tilt, zoom, 640, 480);
                let (u, w) = v.project(*p)?;
                Some(Mark {
                    name: format!("m{i}"),
                    at_m: *p,
                    seen: Seen::Pixel {
                        pan_rad: pan,
                        tilt_rad: tilt,
                        zoom01: zoom,
                        u_px: u,
                        v_px: w,
                        width_px: 640,
                        height_px: 480,
                    },
                })
            })
            .collect();
        assert_eq!(marks.len(), POINTS.len());
        let fit = solve(&marks, &g.zoom, &nominal(), Bounds::default()).unwrap();
        assert!(norm(sub(fit.pose.eye_m(), g.eye_m)) < 1e-3, "{fit:?}");
        // A mark typed 60 cm off spoils the fit; the refusal names it.
        marks[2].at_m[0] += 0.6;
        let e = solve(&marks, &g.zoom, &nominal(), Bounds::default()).unwrap_err();
        assert!(
            matches!(&e, CalibrateError::BadFit { worst, .. } if worst == "m2"),
            "{e}"
        );
        assert!(matches!(
            solve(&marks[..2], &g.zoom, &nominal(), Bounds::default()),
            Err(CalibrateError::TooFew { got: 2, .. })
        ));
    }
}
