//! The low-to-high camera mapping of section 4.2.2, and the node's
//! calibration file.
//!
//! The two cameras of a node see nearly the same scene; a pixel
//! `P = [u_x, u_y, 1]ᵀ` of the low-power image maps to `P' = D·S·R·P` of
//! the high-power one: a rotation `R_θ`, a scale `S_(s_x, s_y)` and a
//! translation `D_(x_0, y_0)`. [`fit_affine`] fits it once at deployment:
//! SIFT keypoints in both images, Lowe-ratio matches, a RANSAC affine fit
//! (OpenCV `estimateAffine2D`) to find the inliers, and a Gauss–Newton
//! refinement of the five parameters on them.
//!
//! The calibration file (TOML) holds that mapping and the watched planes
//! ([`crate::plane`]) with their marked points; it is versioned and checked
//! on load. [`ImagePairFit`] and [`PointsFile`] make one from an
//! installer's files: a pair of images and the planes' marked points.

use std::path::Path;

use nalgebra::{SMatrix, SVector};
use opencv::calib3d;
use opencv::core::{self, Mat, Point2f, Vector};
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

use crate::features::Sift;
use crate::image::PxRect;
use crate::plane::{Plane, PlanePoints};
use crate::{DualcamError, Result};

mod install;

pub use install::{CalibrateError, ImagePairFit, PointsFile};

/// `P' = D·S·R·P`: rotate by `theta_rad`, scale by `sx`, `sy`, translate by
/// `tx_px`, `ty_px`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Affine {
    /// Translation along x, px of the high-power image.
    pub tx_px: f64,
    /// Translation along y, px.
    pub ty_px: f64,
    /// Scale along x.
    pub sx: f64,
    /// Scale along y.
    pub sy: f64,
    /// Rotation, rad.
    pub theta_rad: f64,
}

impl Affine {
    /// The identity (one camera for both parts, or no calibration).
    pub fn identity() -> Self {
        Self {
            tx_px: 0.0,
            ty_px: 0.0,
            sx: 1.0,
            sy: 1.0,
            theta_rad: 0.0,
        }
    }

    /// The pure scaling from a `from` resolution to a `to` resolution (one
    /// source downscaled for the low-power part).
    pub fn scaling(from: (u32, u32), to: (u32, u32)) -> Self {
        Self {
            sx: f64::from(to.0) / f64::from(from.0.max(1)),
            sy: f64::from(to.1) / f64::from(from.1.max(1)),
            ..Self::identity()
        }
    }

    /// Maps a low-power pixel to the high-power image.
    pub fn map(&self, x: f64, y: f64) -> (f64, f64) {
        let (s, c) = self.theta_rad.sin_cos();
        let (rx, ry) = (c * x - s * y, s * x + c * y);
        (self.sx * rx + self.tx_px, self.sy * ry + self.ty_px)
    }

    /// Maps a region: the box around its four mapped corners.
    pub fn map_rect(&self, r: &PxRect) -> PxRect {
        let corners = [
            self.map(r.x, r.y),
            self.map(r.x + r.w, r.y),
            self.map(r.x, r.y + r.h),
            self.map(r.x + r.w, r.y + r.h),
        ];
        let x0 = corners.iter().map(|c| c.0).fold(f64::INFINITY, f64::min);
        let x1 = corners
            .iter()
            .map(|c| c.0)
            .fold(f64::NEG_INFINITY, f64::max);
        let y0 = corners.iter().map(|c| c.1).fold(f64::INFINITY, f64::min);
        let y1 = corners
            .iter()
            .map(|c| c.1)
            .fold(f64::NEG_INFINITY, f64::max);
        PxRect {
            x: x0,
            y: y0,
            w: x1 - x0,
            h: y1 - y0,
        }
    }

    fn check(&self) -> Result<()> {
        let ok = [self.tx_px, self.ty_px, self.sx, self.sy, self.theta_rad]
            .iter()
            .all(|v| v.is_finite())
            && self.sx > 0.0
            && self.sy > 0.0;
        if ok {
            Ok(())
        } else {
            Err(DualcamError::Fit(format!(
                "affine {self:?} is not finite with positive scales"
            )))
        }
    }
}

/// What a fit found.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FitQuality {
    /// Ratio-test matches between the images.
    pub matches: u32,
    /// Of them, RANSAC inliers the model was refined on.
    pub inliers: u32,
    /// RMS reprojection error over the inliers, px of the high image.
    pub rms_px: f64,
}

/// Fits the low-to-high mapping from a simultaneous pair of images.
/// The low image is upscaled for keypoint detection when it is much
/// smaller (a 128 × 128 image has few SIFT keypoints otherwise).
pub fn fit_affine(low: &Mat, high: &Mat, sift: &mut Sift) -> Result<(Affine, FitQuality)> {
    crate::image::check_bgr(low, "low image")?;
    crate::image::check_bgr(high, "high image")?;
    let up = (f64::from(high.cols()) / f64::from(low.cols())).clamp(1.0, 4.0);
    let low_big = if up > 1.2 {
        let mut m = Mat::default();
        opencv::imgproc::resize(
            low,
            &mut m,
            core::Size::default(),
            up,
            up,
            opencv::imgproc::INTER_CUBIC,
        )?;
        m
    } else {
        low.clone()
    };
    let up = if up > 1.2 { up } else { 1.0 };
    let (kl, dl) = sift.keypoints(&low_big)?;
    let (kh, dh) = sift.keypoints(high)?;
    let matches = sift.ratio_matches(&dl, &dh)?;
    if matches.len() < 6 {
        return Err(DualcamError::Fit(format!(
            "only {} SIFT matches between the images (need 6): do they show the same scene?",
            matches.len()
        )));
    }
    let mut src = Vector::<Point2f>::new();
    let mut dst = Vector::<Point2f>::new();
    for m in &matches {
        let a = kl.get(m.query_idx as usize)?.pt();
        let b = kh.get(m.train_idx as usize)?.pt();
        // Pixel centres: x_big + ½ = (x + ½)·up.
        let back = |v: f32| (f64::from(v) + 0.5) / up - 0.5;
        src.push(Point2f::new(back(a.x) as f32, back(a.y) as f32));
        dst.push(b);
    }
    let mut inlier_mask = Mat::default();
    let m = calib3d::estimate_affine_2d(
        &src,
        &dst,
        &mut inlier_mask,
        calib3d::RANSAC,
        3.0,
        2000,
        0.995,
        10,
    )?;
    if m.empty() {
        return Err(DualcamError::Fit(
            "RANSAC found no consistent affine model".into(),
        ));
    }
    let a = |r, c| m.at_2d::<f64>(r, c).copied();
    let (m00, m01, m02, m10, m11, m12) =
        (a(0, 0)?, a(0, 1)?, a(0, 2)?, a(1, 0)?, a(1, 1)?, a(1, 2)?);
    let mut pts = Vec::new();
    for i in 0..src.len() {
        if *inlier_mask.at::<u8>(i as i32)? != 0 {
            let (s, d) = (src.get(i)?, dst.get(i)?);
            pts.push((
                (f64::from(s.x), f64::from(s.y)),
                (f64::from(d.x), f64::from(d.y)),
            ));
        }
    }
    if pts.len() < 4 {
        return Err(DualcamError::Fit(format!(
            "only {} RANSAC inliers (need 4)",
            pts.len()
        )));
    }
    // Start from the free affine: row 1 is sx·(cos, −sin), row 2 sy·(sin, cos).
    let th1 = (-m01).atan2(m00);
    let th2 = m10.atan2(m11);
    let theta = (th1.sin() + th2.sin()).atan2(th1.cos() + th2.cos());
    let mut p = SVector::<f64, 5>::new(m02, m12, m00.hypot(m01), m10.hypot(m11), theta);
    for _ in 0..20 {
        let mut jtj = SMatrix::<f64, 5, 5>::zeros();
        let mut jtr = SVector::<f64, 5>::zeros();
        let (s, c) = p[4].sin_cos();
        for &((x, y), (u, v)) in &pts {
            let (rx, ry) = (c * x - s * y, s * x + c * y);
            let ru = p[2] * rx + p[0] - u;
            let rv = p[3] * ry + p[1] - v;
            // d/dθ of (rx, ry) is (−ry, rx).
            let ju = SVector::<f64, 5>::new(1.0, 0.0, rx, 0.0, -p[2] * ry);
            let jv = SVector::<f64, 5>::new(0.0, 1.0, 0.0, ry, p[3] * rx);
            jtj += ju * ju.transpose() + jv * jv.transpose();
            jtr += ju * ru + jv * rv;
        }
        let Some(step) = jtj.cholesky().map(|ch| ch.solve(&jtr)) else {
            return Err(DualcamError::Fit(
                "degenerate point set (all inliers collinear?)".into(),
            ));
        };
        p -= step;
        if step.norm() < 1e-10 {
            break;
        }
    }
    let affine = Affine {
        tx_px: p[0],
        ty_px: p[1],
        sx: p[2],
        sy: p[3],
        theta_rad: p[4],
    };
    affine.check()?;
    let sq: f64 = pts
        .iter()
        .map(|&((x, y), (u, v))| {
            let (mu, mv) = affine.map(x, y);
            (mu - u).powi(2) + (mv - v).powi(2)
        })
        .sum();
    let quality = FitQuality {
        matches: matches.len() as u32,
        inliers: pts.len() as u32,
        rms_px: (sq / pts.len() as f64).sqrt(),
    };
    Ok((affine, quality))
}

/// The file's `format`.
pub const CALIBRATION_FORMAT: &str = "homeseek-dualcam-calibration";
/// The file version this build reads and writes.
pub const CALIBRATION_VERSION: u32 = 1;

#[derive(Debug, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct CalibrationFile {
    format: String,
    version: u32,
    low_px: [u32; 2],
    high_px: [u32; 2],
    affine: Affine,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    fit: Option<FitQuality>,
    #[serde(default, rename = "plane")]
    planes: Vec<PlanePoints>,
}

/// A node's calibration: the low-to-high mapping and the watched planes.
#[derive(Debug, Clone)]
pub struct Calibration {
    /// Low-power image size, px.
    pub low_px: [u32; 2],
    /// High-power image size, px.
    pub high_px: [u32; 2],
    /// Low → high.
    pub affine: Affine,
    /// How the mapping was fitted, when it was.
    pub fit: Option<FitQuality>,
    /// Planes of the home the camera watches, with their homographies.
    pub planes: Vec<Plane>,
}

impl Calibration {
    /// No calibration: identity between equal sizes, no planes.
    pub fn identity(px: [u32; 2]) -> Self {
        Self {
            low_px: px,
            high_px: px,
            affine: Affine::identity(),
            fit: None,
            planes: Vec::new(),
        }
    }

    /// Where a high-image region lies in the home, metres: through the
    /// plane under its centre; `None` off every plane.
    pub fn position_m(&self, high_region: &PxRect) -> Option<[f64; 3]> {
        let (u, v) = high_region.centre();
        self.planes.iter().find_map(|p| p.to_home(u, v))
    }

    /// As TOML (an affine or mark that is not finite cannot be written).
    pub fn to_toml(&self) -> Result<String> {
        let file = CalibrationFile {
            format: CALIBRATION_FORMAT.into(),
            version: CALIBRATION_VERSION,
            low_px: self.low_px,
            high_px: self.high_px,
            affine: self.affine,
            fit: self.fit,
            planes: self.planes.iter().map(|p| p.points().clone()).collect(),
        };
        toml::to_string_pretty(&file)
            .map_err(|e| DualcamError::Fit(format!("calibration as TOML: {e}")))
    }

    /// Parses and checks a calibration file's text (`what` names it in
    /// errors); each plane's homography is fitted from its points.
    pub fn parse(text: &str, what: &str) -> Result<Self> {
        let err = |detail: String| DualcamError::File {
            path: what.to_string(),
            detail,
        };
        let file: CalibrationFile = toml::from_str(text).map_err(|e| err(e.to_string()))?;
        if file.format != CALIBRATION_FORMAT {
            return Err(err(format!(
                "format is `{}`, expected `{CALIBRATION_FORMAT}`",
                file.format
            )));
        }
        if file.version != CALIBRATION_VERSION {
            return Err(err(format!(
                "version {}, this build reads {CALIBRATION_VERSION}",
                file.version
            )));
        }
        for (name, px) in [("low_px", file.low_px), ("high_px", file.high_px)] {
            if px[0] == 0 || px[1] == 0 || px[0] > 16384 || px[1] > 16384 {
                return Err(err(format!("{name} {px:?} is not an image size")));
            }
        }
        file.affine
            .check()
            .map_err(|e| err(format!("affine: {e}")))?;
        let mut planes = Vec::new();
        for (i, pp) in file.planes.into_iter().enumerate() {
            let plane = Plane::fit(pp).map_err(|e| err(format!("plane[{i}]: {e}")))?;
            if planes
                .iter()
                .any(|p: &Plane| p.points().name == plane.points().name)
            {
                return Err(err(format!(
                    "plane[{i}]: name `{}` repeats",
                    plane.points().name
                )));
            }
            planes.push(plane);
        }
        Ok(Self {
            low_px: file.low_px,
            high_px: file.high_px,
            affine: file.affine,
            fit: file.fit,
            planes,
        })
    }

    /// Reads a calibration file.
    pub fn load(path: &Path) -> Result<Self> {
        let text = std::fs::read_to_string(path).map_err(|e| DualcamError::File {
            path: path.display().to_string(),
            detail: e.to_string(),
        })?;
        Self::parse(&text, &path.display().to_string())
    }

    /// Writes the calibration file.
    pub fn save(&self, path: &Path) -> Result<()> {
        std::fs::write(path, self.to_toml()?).map_err(|e| DualcamError::File {
            path: path.display().to_string(),
            detail: e.to_string(),
        })
    }
}

#[cfg(test)]
mod tests;
