//! Frames as OpenCV matrices: conversions, rectangles, crops and JPEG.
//!
//! Frames inside this crate are 8-bit, 3-channel BGR `Mat`s, as OpenCV's
//! `VideoCapture` delivers them.

use opencv::core::{self, Mat, Rect, Size, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};
use serde::{Deserialize, Serialize};

use crate::{DualcamError, Result};

/// A rectangle in pixels of one image.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PxRect {
    /// Left, px.
    pub x: f64,
    /// Top, px.
    pub y: f64,
    /// Width, px.
    pub w: f64,
    /// Height, px.
    pub h: f64,
}

impl PxRect {
    /// Centre, px.
    pub fn centre(&self) -> (f64, f64) {
        (self.x + self.w / 2.0, self.y + self.h / 2.0)
    }
    /// Area, px².
    pub fn area(&self) -> f64 {
        self.w * self.h
    }
    /// The rectangle scaled by `sx`, `sy` (from one resolution to another).
    pub fn scaled(&self, sx: f64, sy: f64) -> PxRect {
        PxRect {
            x: self.x * sx,
            y: self.y * sy,
            w: self.w * sx,
            h: self.h * sy,
        }
    }
    /// Intersection over union with another rectangle.
    pub fn iou(&self, o: &PxRect) -> f64 {
        let x0 = self.x.max(o.x);
        let y0 = self.y.max(o.y);
        let x1 = (self.x + self.w).min(o.x + o.w);
        let y1 = (self.y + self.h).min(o.y + o.h);
        let inter = (x1 - x0).max(0.0) * (y1 - y0).max(0.0);
        let union = self.area() + o.area() - inter;
        if union <= 0.0 {
            0.0
        } else {
            inter / union
        }
    }
    /// The integer rectangle covering this one, clipped to `width × height`;
    /// `None` when nothing of it lies inside.
    pub fn to_cv_clipped(&self, width: i32, height: i32) -> Option<Rect> {
        if !(self.x.is_finite() && self.y.is_finite() && self.w.is_finite() && self.h.is_finite()) {
            return None;
        }
        let x0 = self.x.floor().max(0.0) as i64;
        let y0 = self.y.floor().max(0.0) as i64;
        let x1 = ((self.x + self.w).ceil() as i64).min(i64::from(width));
        let y1 = ((self.y + self.h).ceil() as i64).min(i64::from(height));
        (x1 > x0 && y1 > y0)
            .then(|| Rect::new(x0 as i32, y0 as i32, (x1 - x0) as i32, (y1 - y0) as i32))
    }
}

/// Parses an image size given as `WxH` (16 to 4096 px a side), as a
/// node's `--low-px` takes it; the error says what to give.
pub fn parse_size_px(s: &str) -> std::result::Result<[u32; 2], String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("`{s}`: give WxH, e.g. 128x128"))?;
    let side = |v: &str| {
        v.trim()
            .parse::<u32>()
            .ok()
            .filter(|n| (16..=4096).contains(n))
            .ok_or_else(|| format!("`{s}`: each side must be 16 to 4096 px"))
    };
    Ok([side(w)?, side(h)?])
}

/// Width and height of an image, px.
pub fn size_px(m: &Mat) -> [u32; 2] {
    [m.cols().max(0) as u32, m.rows().max(0) as u32]
}

/// Checks that `m` is a non-empty 8-bit 3-channel image.
pub fn check_bgr(m: &Mat, what: &str) -> Result<()> {
    if m.empty() || m.rows() <= 0 || m.cols() <= 0 {
        return Err(DualcamError::BadFrame(format!("{what} is empty")));
    }
    if m.typ() != core::CV_8UC3 {
        return Err(DualcamError::BadFrame(format!(
            "{what} has OpenCV type {}, expected 8-bit BGR (CV_8UC3)",
            m.typ()
        )));
    }
    Ok(())
}

/// A BGR `Mat` from row-major RGB bytes (the simulator's frames).
pub fn bgr_from_rgb(width: u32, height: u32, rgb: &[u8]) -> Result<Mat> {
    let need = width as usize * height as usize * 3;
    if width == 0 || height == 0 || rgb.len() != need {
        return Err(DualcamError::BadFrame(format!(
            "{width}x{height} RGB frame needs {need} bytes, got {}",
            rgb.len()
        )));
    }
    let flat = Mat::from_slice(rgb)?;
    let shaped = flat.reshape(3, height as i32)?;
    let mut bgr = Mat::default();
    imgproc::cvt_color_def(&shaped, &mut bgr, imgproc::COLOR_RGB2BGR)?;
    Ok(bgr)
}

/// `m` resized to `width × height` with area averaging (what a low-power
/// sensor binning its pixels gives).
pub fn resized(m: &Mat, width: i32, height: i32) -> Result<Mat> {
    let mut out = Mat::default();
    imgproc::resize(
        m,
        &mut out,
        Size::new(width, height),
        0.0,
        0.0,
        imgproc::INTER_AREA,
    )?;
    Ok(out)
}

/// `m` with every level multiplied by `gain` (brighter or dimmer light).
pub fn scaled_levels(m: &Mat, gain: f64) -> Result<Mat> {
    let mut out = Mat::default();
    m.convert_to(&mut out, m.typ(), gain, 0.0)?;
    Ok(out)
}

/// An owned copy of the part of `m` under `r` (clipped); an error when the
/// rectangle lies outside the image.
pub fn crop(m: &Mat, r: &PxRect) -> Result<Mat> {
    let rect = r
        .to_cv_clipped(m.cols(), m.rows())
        .ok_or_else(|| DualcamError::BadFrame(format!("region {r:?} lies outside the image")))?;
    Ok(Mat::roi(m, rect)?.try_clone()?)
}

/// `m` (BGR) as a JPEG of quality 1–100.
pub fn jpeg(m: &Mat, quality: u8) -> Result<Vec<u8>> {
    let mut buf: Vector<u8> = Vector::new();
    let params = Vector::from_slice(&[
        imgcodecs::IMWRITE_JPEG_QUALITY,
        i32::from(quality.clamp(1, 100)),
    ]);
    imgcodecs::imencode(".jpg", m, &mut buf, &params)?;
    Ok(buf.to_vec())
}

/// `m` (BGR) as PNG.
pub fn png(m: &Mat) -> Result<Vec<u8>> {
    let mut buf: Vector<u8> = Vector::new();
    imgcodecs::imencode(".png", m, &mut buf, &Vector::new())?;
    Ok(buf.to_vec())
}

/// Decodes an encoded image (JPEG, PNG, ...) to BGR.
pub fn decode(bytes: &[u8]) -> Result<Mat> {
    let data = Mat::from_slice(bytes)?;
    let m = imgcodecs::imdecode(&data, imgcodecs::IMREAD_COLOR)?;
    if m.empty() {
        return Err(DualcamError::BadFrame("not a decodable image".into()));
    }
    Ok(m)
}

/// Reads an image file to BGR, naming the file when it cannot.
pub fn read(path: &std::path::Path) -> Result<Mat> {
    let bytes = std::fs::read(path).map_err(|e| DualcamError::File {
        path: path.display().to_string(),
        detail: e.to_string(),
    })?;
    decode(&bytes).map_err(|e| DualcamError::File {
        path: path.display().to_string(),
        detail: e.to_string(),
    })
}

#[cfg(test)]
mod tests;
