//! A pan-tilt-zoom head's geometry in the home frame: where its mount is and
//! which way it faces ([`MountPose`]), how its zoom maps to a field of view
//! ([`ZoomTable`]), and the two together ([`PtzGeometry`]): the pan and tilt
//! that centre it on a point, the optical axis and the camera [`View`] of a
//! head position. The planner, a real head's camera and the installer's
//! calibration (`calibrate`) share it, so that what the planner chose is what
//! the head is told and what a frame's pixels are read back through.
//!
//! Conventions: the pan axis is vertical (a level mount); pan 0 faces the
//! mount's `yaw_deg`, counter-clockwise from the home's +x; tilt 0 looks
//! along its `pitch_deg` (negative looks down); a positive pan turns left,
//! a positive tilt looks up; the image's horizon is level.

use std::f64::consts::PI;

use serde::{Deserialize, Serialize};

use crate::camera::View;

/// Where a PTZ head's mount is and which way its pan and tilt zeros face,
/// as an installer's calibration solved it (`[mount]` of an agent file).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MountPose {
    /// Optical centre, metres.
    pub x_m: f64,
    /// Optical centre, metres.
    pub y_m: f64,
    /// Optical centre, metres.
    pub z_m: f64,
    /// Heading of pan 0, degrees counter-clockwise from the home's +x.
    pub yaw_deg: f64,
    /// Elevation of tilt 0, degrees (negative looks down).
    pub pitch_deg: f64,
    /// The calibration's root-mean-square pointing error, degrees (written
    /// by `homeseek agent calibrate-ptz`; for the record).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub residual_deg: Option<f64>,
    /// How many marks the calibration used (for the record).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub marks: Option<u32>,
}

impl MountPose {
    /// The pose from its parts (no calibration record).
    pub fn new(eye_m: [f64; 3], yaw_rad: f64, pitch_rad: f64) -> Self {
        Self {
            x_m: eye_m[0],
            y_m: eye_m[1],
            z_m: eye_m[2],
            yaw_deg: yaw_rad.to_degrees(),
            pitch_deg: pitch_rad.to_degrees(),
            residual_deg: None,
            marks: None,
        }
    }

    /// The optical centre, metres.
    pub fn eye_m(&self) -> [f64; 3] {
        [self.x_m, self.y_m, self.z_m]
    }

    /// The first field that is not a sane value, and why.
    pub fn check(&self) -> Result<(), (&'static str, String)> {
        for (field, v) in [("x_m", self.x_m), ("y_m", self.y_m), ("z_m", self.z_m)] {
            if !v.is_finite() || v.abs() > 1000.0 {
                return Err((field, format!("{v} is not a position in metres")));
            }
        }
        if !self.yaw_deg.is_finite() || self.yaw_deg.abs() > 360.0 {
            return Err((
                "yaw_deg",
                format!("{} is outside [-360, 360]", self.yaw_deg),
            ));
        }
        if !self.pitch_deg.is_finite() || self.pitch_deg.abs() > 90.0 {
            return Err((
                "pitch_deg",
                format!("{} is outside [-90, 90]", self.pitch_deg),
            ));
        }
        Ok(())
    }
}

/// How a head's zoom (0 widest … 1 tightest, as commanded) maps to its
/// horizontal field of view: straight lines between measured points.
#[derive(Debug, Clone, PartialEq)]
pub struct ZoomTable {
    /// (zoom, horizontal field of view in degrees), zoom rising from 0 to 1,
    /// the field narrowing.
    points: Vec<(f64, f64)>,
}

impl ZoomTable {
    /// A field of view falling linearly with zoom from `wide_deg` to `tele_deg`.
    pub fn linear(wide_deg: f64, tele_deg: f64) -> Self {
        Self {
            points: vec![(0.0, wide_deg), (1.0, tele_deg)],
        }
    }

    /// A table from measured `[zoom, hfov_deg]` points, checked: at least
    /// two, from zoom 0 to zoom 1, zoom rising and the field narrowing.
    pub fn new(points: &[[f64; 2]]) -> Result<Self, String> {
        if points.len() < 2 {
            return Err(format!(
                "give at least two [zoom, hfov_deg] points, not {}",
                points.len()
            ));
        }
        if points.iter().flatten().any(|v| !v.is_finite()) {
            return Err("every value must be a finite number".into());
        }
        if points[0][0] != 0.0 || points[points.len() - 1][0] != 1.0 {
            return Err("the first point's zoom must be 0 and the last one's 1".into());
        }
        for (i, w) in points.windows(2).enumerate() {
            if w[1][0] <= w[0][0] {
                return Err(format!(
                    "point {}: zoom {} does not rise from {}",
                    i + 2,
                    w[1][0],
                    w[0][0]
                ));
            }
            if w[1][1] >= w[0][1] {
                return Err(format!(
                    "point {}: field of view {}° does not narrow from {}°",
                    i + 2,
                    w[1][1],
                    w[0][1]
                ));
            }
        }
        if points[points.len() - 1][1] <= 0.0 {
            return Err("the tightest field of view must be positive".into());
        }
        Ok(Self {
            points: points.iter().map(|p| (p[0], p[1])).collect(),
        })
    }

    /// The widest field of view, degrees.
    pub fn wide_deg(&self) -> f64 {
        self.points[0].1
    }

    /// The tightest field of view, degrees.
    pub fn tele_deg(&self) -> f64 {
        self.points[self.points.len() - 1].1
    }

    /// The horizontal field of view at `zoom01` (clamped to 0..1), radians.
    pub fn hfov_rad(&self, zoom01: f64) -> f64 {
        let z = zoom01.clamp(0.0, 1.0);
        let seg = self
            .points
            .windows(2)
            .find(|w| z <= w[1].0)
            .unwrap_or(&self.points[self.points.len() - 2..]);
        let ((z0, h0), (z1, h1)) = (seg[0], seg[1]);
        let deg = if seg.len() == 2 && z0 == 0.0 && z1 == 1.0 {
            // One straight line: as the planner has always computed it.
            h0 - z * (h0 - h1)
        } else {
            h0 + (z - z0) / (z1 - z0) * (h1 - h0)
        };
        deg.to_radians()
    }

    /// The zoom (0..1) whose field of view is `hfov_rad`, clamped to the
    /// lens's range.
    pub fn zoom_for_hfov(&self, hfov_rad: f64) -> f64 {
        let (wide, tele) = (self.wide_deg().to_radians(), self.tele_deg().to_radians());
        if wide <= tele {
            return 0.0;
        }
        let need = hfov_rad.clamp(tele, wide);
        if self.points.len() == 2 {
            return ((wide - need) / (wide - tele)).clamp(0.0, 1.0);
        }
        for w in self.points.windows(2) {
            let ((z0, h0), (z1, h1)) = (w[0], w[1]);
            let (h0, h1) = (h0.to_radians(), h1.to_radians());
            if need >= h1 {
                return (z0 + (h0 - need) / (h0 - h1) * (z1 - z0)).clamp(0.0, 1.0);
            }
        }
        1.0
    }
}

fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(2.0 * PI) - PI
}

/// A head on its mount with its lens: pan, tilt and zoom to and from rays
/// and views in the home frame.
#[derive(Debug, Clone, PartialEq)]
pub struct PtzGeometry {
    /// Optical centre, metres.
    pub eye_m: [f64; 3],
    /// Heading of pan 0, radians.
    pub yaw_rad: f64,
    /// Elevation of tilt 0, radians.
    pub pitch_rad: f64,
    /// Its lens.
    pub zoom: ZoomTable,
}

impl PtzGeometry {
    /// The head at `pose` with `zoom`.
    pub fn new(pose: &MountPose, zoom: ZoomTable) -> Self {
        Self {
            eye_m: pose.eye_m(),
            yaw_rad: pose.yaw_deg.to_radians(),
            pitch_rad: pose.pitch_deg.to_radians(),
            zoom,
        }
    }

    /// Its mount's pose (no calibration record).
    pub fn pose(&self) -> MountPose {
        MountPose::new(self.eye_m, self.yaw_rad, self.pitch_rad)
    }

    /// Pan and tilt (radians, relative to the mount) that centre the head
    /// on `p_m`, and the distance to it, metres.
    pub fn angles(&self, p_m: [f64; 3]) -> (f64, f64, f64) {
        let e = self.eye_m;
        let (dx, dy, dz) = (p_m[0] - e[0], p_m[1] - e[1], p_m[2] - e[2]);
        let horiz = (dx * dx + dy * dy).sqrt();
        let pan = wrap(dy.atan2(dx) - self.yaw_rad);
        let tilt = dz.atan2(horiz) - self.pitch_rad;
        (pan, tilt, (horiz * horiz + dz * dz).sqrt())
    }

    /// The unit optical axis at `pan_rad`, `tilt_rad`.
    pub fn axis(&self, pan_rad: f64, tilt_rad: f64) -> [f64; 3] {
        let (az, el) = (self.yaw_rad + pan_rad, self.pitch_rad + tilt_rad);
        [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()]
    }

    /// The camera's view at a head position, for `width` × `height` frames.
    pub fn view(&self, pan_rad: f64, tilt_rad: f64, zoom01: f64, width: u32, height: u32) -> View {
        let a = self.axis(pan_rad, tilt_rad);
        let e = self.eye_m;
        View::looking_at(
            e,
            [e[0] + a[0], e[1] + a[1], e[2] + a[2]],
            self.zoom.hfov_rad(zoom01),
            width,
            height,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::vec3::{dot, sub, unit};

    #[test]
    fn angles_and_axis_agree() {
        let g = PtzGeometry::new(
            &MountPose::new([0.2, 0.3, 2.4], 0.7, -0.6),
            ZoomTable::linear(60.0, 6.6),
        );
        let p = [3.1, 2.2, 0.75];
        let (pan, tilt, _) = g.angles(p);
        let a = g.axis(pan, tilt);
        assert!(dot(a, unit(sub(p, g.eye_m))) > 1.0 - 1e-12);
        let v = g.view(pan, tilt, 0.3, 320, 240);
        let (u, w) = v.project(p).unwrap();
        assert!((u - 160.0).abs() < 1e-6 && (w - 120.0).abs() < 1e-6);
    }

    #[test]
    fn a_zoom_table_maps_both_ways_and_refuses_a_bad_one() {
        let t = ZoomTable::new(&[[0.0, 60.0], [0.5, 20.0], [1.0, 6.6]]).unwrap();
        for z in [0.0, 0.1, 0.5, 0.77, 1.0] {
            assert!((t.zoom_for_hfov(t.hfov_rad(z)) - z).abs() < 1e-9, "{z}");
        }
        assert!((t.hfov_rad(0.25).to_degrees() - 40.0).abs() < 1e-9);
        assert!(ZoomTable::new(&[[0.0, 60.0]]).is_err());
        assert!(ZoomTable::new(&[[0.0, 60.0], [0.5, 70.0], [1.0, 6.0]])
            .unwrap_err()
            .contains("narrow"));
        assert!(ZoomTable::new(&[[0.1, 60.0], [1.0, 6.0]]).is_err());
        let lin = ZoomTable::linear(60.0, 6.6);
        assert_eq!(
            lin.hfov_rad(0.4),
            (60.0 - 0.4 * (60.0f64 - 6.6)).to_radians()
        );
    }
}
