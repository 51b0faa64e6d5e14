//! From image to home: a homography to each plane the camera watches (a
//! table top, the floor), fitted from a few marked points, gives an
//! object's `position_m`.
//!
//! A plane applies inside the convex hull of its marked image points; a
//! region whose centre lies on no plane has no position (better none than
//! a wrong one).

use opencv::calib3d;
use opencv::core::{Mat, Point2f, Vector};
use opencv::imgproc;
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

use crate::{DualcamError, Result};

/// One marked point: where it is in the high-power image and in the home.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mark {
    /// Image position, px of the high-power image.
    pub image_px: [f64; 2],
    /// Home-frame position on the plane, metres (x, y).
    pub home_m: [f64; 2],
}

/// A watched plane as the calibration file gives it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlanePoints {
    /// Its name (`desk`, `floor`).
    pub name: String,
    /// Its height in the home frame, metres.
    pub z_m: f64,
    /// At least four marked points, no three on a line.
    pub marks: Vec<Mark>,
}

/// A plane with its fitted homography.
#[derive(Debug, Clone)]
pub struct Plane {
    points: PlanePoints,
    h: [[f64; 3]; 3],
    hull: Vector<Point2f>,
    rms_m: f64,
}

impl Plane {
    /// Fits the plane's homography (least squares over all marks).
    pub fn fit(points: PlanePoints) -> Result<Self> {
        let name = points.name.clone();
        let fit = |d: String| DualcamError::Fit(format!("plane `{name}`: {d}"));
        if points.name.is_empty() || points.name.len() > 64 {
            return Err(fit("needs a name of 1 to 64 characters".into()));
        }
        if !points.z_m.is_finite() {
            return Err(fit(format!("z_m {} is not finite", points.z_m)));
        }
        if points.marks.len() < 4 {
            return Err(fit(format!(
                "has {} marks, needs at least 4",
                points.marks.len()
            )));
        }
        if points
            .marks
            .iter()
            .any(|m| !m.image_px.iter().chain(&m.home_m).all(|v| v.is_finite()))
        {
            return Err(fit("a mark is not finite".into()));
        }
        let src: Vector<Point2f> = points
            .marks
            .iter()
            .map(|m| Point2f::new(m.image_px[0] as f32, m.image_px[1] as f32))
            .collect();
        let dst: Vector<Point2f> = points
            .marks
            .iter()
            .map(|m| Point2f::new(m.home_m[0] as f32, m.home_m[1] as f32))
            .collect();
        let hm = calib3d::find_homography(&src, &dst, &mut Mat::default(), 0, 3.0)?;
        if hm.empty() {
            return Err(fit(
                "the marks are degenerate (three or more on a line?)".into()
            ));
        }
        let mut h = [[0.0; 3]; 3];
        for (r, row) in h.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = *hm.at_2d::<f64>(r as i32, c as i32)?;
            }
        }
        if !h.iter().flatten().all(|v| v.is_finite()) {
            return Err(fit("the homography is not finite".into()));
        }
        let mut hull = Vector::<Point2f>::new();
        imgproc::convex_hull(&src, &mut hull, false, true)?;
        let area = imgproc::contour_area(&hull, false)?;
        if area < 100.0 {
            return Err(fit(format!(
                "the marks span {area:.0} px² of the image; they must not lie on one line"
            )));
        }
        let mut plane = Self {
            points,
            h,
            hull,
            rms_m: 0.0,
        };
        let sq: f64 = plane
            .points
            .marks
            .iter()
            .map(|m| {
                plane
                    .project(m.image_px[0], m.image_px[1])
                    .map(|(x, y)| (x - m.home_m[0]).powi(2) + (y - m.home_m[1]).powi(2))
                    .unwrap_or(f64::INFINITY)
            })
            .sum();
        plane.rms_m = (sq / plane.points.marks.len() as f64).sqrt();
        if !plane.rms_m.is_finite() {
            return Err(fit("a mark maps to infinity".into()));
        }
        Ok(plane)
    }

    /// The marks it was fitted from.
    pub fn points(&self) -> &PlanePoints {
        &self.points
    }

    /// RMS error over the marks, metres.
    pub fn rms_m(&self) -> f64 {
        self.rms_m
    }

    fn project(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        let h = &self.h;
        let w = h[2][0] * u + h[2][1] * v + h[2][2];
        if w.abs() < 1e-12 {
            return None;
        }
        let x = (h[0][0] * u + h[0][1] * v + h[0][2]) / w;
        let y = (h[1][0] * u + h[1][1] * v + h[1][2]) / w;
        (x.is_finite() && y.is_finite()).then_some((x, y))
    }

    /// The home position of image point `(u, v)`, when it lies on the plane
    /// (inside the hull of its marks).
    pub fn to_home(&self, u: f64, v: f64) -> Option<[f64; 3]> {
        let inside =
            imgproc::point_polygon_test(&self.hull, Point2f::new(u as f32, v as f32), false)
                .ok()?;
        if inside < 0.0 {
            return None;
        }
        self.project(u, v).map(|(x, y)| [x, y, self.points.z_m])
    }
}

#[cfg(test)]
mod tests;
