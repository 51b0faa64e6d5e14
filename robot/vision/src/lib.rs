//! OBSERVE for camera agents (sections 6.3.1 and 7.6.1 of the dissertation):
//! the target is found in a frame by its colour. A hue histogram of the
//! target ([`ColourModel`]) is back-projected onto the frame, pixels too
//! dark or too grey for hue to mean anything are masked out, the strongest
//! blob seeds a window and CamShift (mean shift with an adapting window)
//! settles it on the object ([`Detector::detect`]). The evidence for the
//! person is a JPEG of the frame with the bounding box drawn in
//! ([`jpeg_with_box`]). [`hue_histogram`] is the one masked hue histogram
//! of the project: the dual-camera recogniser's colour feature is taken
//! with it too.
//!
//! The crate knows frames as RGB pixels only: a simulated camera's and a
//! real one's are handled alike. OpenCV does the image work; no zenoh, no
//! async runtime.

#![warn(missing_docs)]

pub mod backend;
pub mod observe;

use opencv::core::{self, Mat, Rect, Scalar, TermCriteria, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc, video};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Hue bins of a colour model (OpenCV hue runs 0..180).
pub const HUE_BINS: i32 = 32;

/// Why a frame could not be handled.
#[derive(Debug, Error)]
pub enum VisionError {
    /// The frame's buffer does not match its size.
    #[error("frame of {width}x{height} px needs {need} RGB bytes, got {got}")]
    BadFrame {
        /// Width, px.
        width: u32,
        /// Height, px.
        height: u32,
        /// Bytes needed.
        need: usize,
        /// Bytes given.
        got: usize,
    },
    /// A colour model could not be built (no pixel had a meaningful hue).
    #[error("colour model: {0}")]
    Model(String),
    /// OpenCV refused.
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}

/// A borrowed RGB frame.
#[derive(Debug, Clone, Copy)]
pub struct Image<'a> {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Row-major RGB, 3 bytes a pixel.
    pub rgb: &'a [u8],
}

impl Image<'_> {
    fn to_mat(self) -> Result<Mat, VisionError> {
        let need = self.width as usize * self.height as usize * 3;
        if self.rgb.len() != need || self.width == 0 || self.height == 0 {
            return Err(VisionError::BadFrame {
                width: self.width,
                height: self.height,
                need,
                got: self.rgb.len(),
            });
        }
        let flat = Mat::from_slice(self.rgb)?;
        let shaped = flat.reshape(3, self.height as i32)?;
        Ok(shaped.try_clone()?)
    }
}

/// The masking thresholds: below these, a pixel's hue is noise (too grey or
/// too dark). There is no default: each caller names its own thresholds
/// (camera agents use [`CAMSHIFT_HUE_MASK`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HueMask {
    /// Least saturation, 0..255.
    pub min_saturation: u8,
    /// Least value (brightness), 0..255.
    pub min_value: u8,
}

/// The thresholds a camera agent's target is tracked with (CamShift on
/// frames a robot's or a room's camera sees).
pub const CAMSHIFT_HUE_MASK: HueMask = HueMask {
    min_saturation: 80,
    min_value: 45,
};

/// How the channels of a colour image are ordered.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChannelOrder {
    /// Red, green, blue (this crate's frames).
    Rgb,
    /// Blue, green, red (OpenCV's own order).
    Bgr,
}

/// The image in OpenCV HSV (hue 0..180), and the mask of its pixels whose
/// hue means something: saturation and value at least `mask`'s thresholds
/// (inclusive), any hue.
pub fn hsv_and_mask(
    image: &Mat,
    order: ChannelOrder,
    mask: HueMask,
) -> Result<(Mat, Mat), opencv::Error> {
    let code = match order {
        ChannelOrder::Rgb => imgproc::COLOR_RGB2HSV,
        ChannelOrder::Bgr => imgproc::COLOR_BGR2HSV,
    };
    let mut hsv = Mat::default();
    imgproc::cvt_color_def(image, &mut hsv, code)?;
    let mut valid = Mat::default();
    core::in_range(
        &hsv,
        &Scalar::new(
            0.0,
            f64::from(mask.min_saturation),
            f64::from(mask.min_value),
            0.0,
        ),
        &Scalar::new(180.0, 255.0, 255.0, 0.0),
        &mut valid,
    )?;
    Ok((hsv, valid))
}

/// The hue histogram of the pixels of `image` whose hue means something
/// (see [`hsv_and_mask`]): `bins` equal bins over OpenCV's hue range
/// 0..180, as a `bins`×1 `CV_32F` matrix of pixel counts, not normalised
/// (each caller normalises as it needs). Every pixel the mask keeps falls
/// in one bin, so the counts total the pixels kept.
pub fn hue_histogram(
    image: &Mat,
    order: ChannelOrder,
    mask: HueMask,
    bins: i32,
) -> Result<Mat, opencv::Error> {
    let (hsv, valid) = hsv_and_mask(image, order, mask)?;
    let mut hist = Mat::default();
    let images: Vector<Mat> = Vector::from_iter([hsv]);
    imgproc::calc_hist(
        &images,
        &Vector::from_slice(&[0]),
        &valid,
        &mut hist,
        &Vector::from_slice(&[bins]),
        &Vector::from_slice(&[0.0f32, 180.0]),
        false,
    )?;
    Ok(hist)
}

/// A target's hue histogram.
#[derive(Debug, Clone)]
pub struct ColourModel {
    hist: Mat,
    mask: HueMask,
}

impl ColourModel {
    /// The hue histogram of the meaningful pixels of a sample image of the
    /// target (a crop of it, or a rendered patch).
    pub fn from_sample(sample: Image<'_>, mask: HueMask) -> Result<Self, VisionError> {
        let hist = hue_histogram(&sample.to_mat()?, ChannelOrder::Rgb, mask, HUE_BINS)?;
        if core::sum_elems(&hist)?[0] == 0.0 {
            return Err(VisionError::Model(
                "no pixel of the sample is bright and saturated enough to have a hue".into(),
            ));
        }
        let mut norm = Mat::default();
        core::normalize(
            &hist,
            &mut norm,
            0.0,
            255.0,
            core::NORM_MINMAX,
            -1,
            &core::no_array(),
        )?;
        Ok(Self { hist: norm, mask })
    }

    /// The model of an object of one colour, from a patch of it under
    /// shading from dim to full light, as a camera would see it.
    pub fn from_colour(rgb: [u8; 3], mask: HueMask) -> Result<Self, VisionError> {
        const SIDE: usize = 16;
        let mut patch = Vec::with_capacity(SIDE * SIDE * 3);
        for y in 0..SIDE {
            for x in 0..SIDE {
                let shade = 0.45 + 0.55 * (y as f64 / (SIDE - 1) as f64);
                let jitter = ((x * 7 + y * 13) % 9) as f64 - 4.0;
                for c in rgb {
                    patch.push((f64::from(c) * shade + jitter).round().clamp(0.0, 255.0) as u8);
                }
            }
        }
        Self::from_sample(
            Image {
                width: SIDE as u32,
                height: SIDE as u32,
                rgb: &patch,
            },
            mask,
        )
    }

    /// The histogram's bin values, 0..255 (for inspection and tests).
    pub fn bins(&self) -> Vec<f32> {
        (0..HUE_BINS)
            .map(|i| *self.hist.at_2d::<f32>(i, 0).unwrap_or(&0.0))
            .collect()
    }
}

/// A rectangle in pixels.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BoxPx {
    /// Left, px.
    pub x: u32,
    /// Top, px.
    pub y: u32,
    /// Width, px.
    pub w: u32,
    /// Height, px.
    pub h: u32,
}

/// The target found in a frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// CamShift's settled window.
    pub bbox: BoxPx,
    /// Centroid of the target's pixels in the window, px.
    pub centre_px: (f64, f64),
    /// Target pixels in the window (back projection over the threshold).
    pub area_px: u32,
    /// Mean back projection over those pixels, 0..1: how well they match.
    pub score: f64,
}

/// Detection thresholds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectorParams {
    /// Back projection (0..255) a pixel needs to count as the target's.
    pub pixel_threshold: f64,
    /// Least target pixels for a detection.
    pub min_area_px: u32,
    /// Least mean back projection of those pixels, 0..1.
    pub min_score: f64,
    /// CamShift iterations.
    pub max_iterations: i32,
}

impl Default for DetectorParams {
    fn default() -> Self {
        Self {
            pixel_threshold: 96.0,
            min_area_px: 12,
            min_score: 0.55,
            max_iterations: 10,
        }
    }
}

/// Finds one target in frames by its colour model.
#[derive(Debug, Clone)]
pub struct Detector {
    model: ColourModel,
    /// Thresholds.
    pub params: DetectorParams,
}

impl Detector {
    /// A detector for the target `model` describes.
    pub fn new(model: ColourModel, params: DetectorParams) -> Self {
        Self { model, params }
    }

    /// Back projection of the model onto the frame, masked (0..255 per pixel).
    fn back_projection(&self, frame: Image<'_>) -> Result<Mat, VisionError> {
        let (hsv, valid) = hsv_and_mask(&frame.to_mat()?, ChannelOrder::Rgb, self.model.mask)?;
        let images: Vector<Mat> = Vector::from_iter([hsv]);
        let mut bp = Mat::default();
        imgproc::calc_back_project(
            &images,
            &Vector::from_slice(&[0]),
            &self.model.hist,
            &mut bp,
            &Vector::from_slice(&[0.0f32, 180.0]),
            1.0,
        )?;
        let mut masked = Mat::default();
        core::bitwise_and(&bp, &bp, &mut masked, &valid)?;
        Ok(masked)
    }

    /// The target in `frame`, if it is there.
    pub fn detect(&self, frame: Image<'_>) -> Result<Option<Detection>, VisionError> {
        let bp = self.back_projection(frame)?;
        let mut binary = Mat::default();
        imgproc::threshold(
            &bp,
            &mut binary,
            self.params.pixel_threshold,
            255.0,
            imgproc::THRESH_BINARY,
        )?;
        let (mut labels, mut stats, mut centroids) =
            (Mat::default(), Mat::default(), Mat::default());
        let n = imgproc::connected_components_with_stats(
            &binary,
            &mut labels,
            &mut stats,
            &mut centroids,
            8,
            core::CV_32S,
        )?;
        // The largest blob seeds CamShift.
        let mut seed: Option<(Rect, i32)> = None;
        for label in 1..n {
            let area = *stats.at_2d::<i32>(label, imgproc::CC_STAT_AREA)?;
            if seed.is_none_or(|(_, a)| area > a) {
                let r = Rect::new(
                    *stats.at_2d::<i32>(label, imgproc::CC_STAT_LEFT)?,
                    *stats.at_2d::<i32>(label, imgproc::CC_STAT_TOP)?,
                    *stats.at_2d::<i32>(label, imgproc::CC_STAT_WIDTH)?,
                    *stats.at_2d::<i32>(label, imgproc::CC_STAT_HEIGHT)?,
                );
                seed = Some((r, area));
            }
        }
        let Some((mut window, area)) = seed else {
            return Ok(None);
        };
        if area < self.params.min_area_px as i32 {
            return Ok(None);
        }
        let criteria = TermCriteria::new(
            core::TermCriteria_COUNT + core::TermCriteria_EPS,
            self.params.max_iterations,
            1.0,
        )?;
        video::cam_shift(&bp, &mut window, criteria)?;
        let full = Rect::new(0, 0, frame.width as i32, frame.height as i32);
        let window = window & full;
        if window.width <= 0 || window.height <= 0 {
            return Ok(None);
        }
        // What the settled window holds.
        let roi_bp = Mat::roi(&bp, window)?;
        let roi_bin = Mat::roi(&binary, window)?;
        let area_px = core::count_non_zero(&roi_bin)?;
        if area_px < self.params.min_area_px as i32 {
            return Ok(None);
        }
        let score = core::mean(&roi_bp, &roi_bin)?[0] / 255.0;
        if score < self.params.min_score {
            return Ok(None);
        }
        let m = imgproc::moments(&roi_bin, true)?;
        let centre_px = if m.m00 > 0.0 {
            (
                f64::from(window.x) + m.m10 / m.m00 + 0.5,
                f64::from(window.y) + m.m01 / m.m00 + 0.5,
            )
        } else {
            (
                f64::from(window.x) + f64::from(window.width) / 2.0,
                f64::from(window.y) + f64::from(window.height) / 2.0,
            )
        };
        Ok(Some(Detection {
            bbox: BoxPx {
                x: window.x as u32,
                y: window.y as u32,
                w: window.width as u32,
                h: window.height as u32,
            },
            centre_px,
            area_px: area_px as u32,
            score,
        }))
    }
}

/// The frame as a JPEG (quality 1–100) with `bbox` drawn in green: the
/// evidence a found object is reported with (section 5.2.4).
pub fn jpeg_with_box(
    frame: Image<'_>,
    bbox: Option<BoxPx>,
    quality: u8,
) -> Result<Vec<u8>, VisionError> {
    let rgb = frame.to_mat()?;
    let mut bgr = Mat::default();
    imgproc::cvt_color_def(&rgb, &mut bgr, imgproc::COLOR_RGB2BGR)?;
    if let Some(b) = bbox {
        imgproc::rectangle(
            &mut bgr,
            Rect::new(b.x as i32, b.y as i32, b.w as i32, b.h as i32),
            Scalar::new(0.0, 255.0, 0.0, 0.0),
            2,
            imgproc::LINE_8,
            0,
        )?;
    }
    jpeg(&bgr, quality)
}

/// A crop of the frame (the region of object) as a JPEG.
pub fn jpeg_crop(frame: Image<'_>, bbox: BoxPx, quality: u8) -> Result<Vec<u8>, VisionError> {
    let rgb = frame.to_mat()?;
    let full = Rect::new(0, 0, frame.width as i32, frame.height as i32);
    let r = Rect::new(bbox.x as i32, bbox.y as i32, bbox.w as i32, bbox.h as i32) & full;
    if r.width <= 0 || r.height <= 0 {
        return Err(VisionError::Model(format!(
            "crop {bbox:?} lies outside the frame"
        )));
    }
    let crop = Mat::roi(&rgb, r)?.try_clone()?;
    let mut bgr = Mat::default();
    imgproc::cvt_color_def(&crop, &mut bgr, imgproc::COLOR_RGB2BGR)?;
    jpeg(&bgr, quality)
}

fn jpeg(bgr: &Mat, quality: u8) -> Result<Vec<u8>, VisionError> {
    let mut buf: Vector<u8> = Vector::new();
    let params = Vector::from_slice(&[
        imgcodecs::IMWRITE_JPEG_QUALITY,
        i32::from(quality.clamp(1, 100)),
    ]);
    imgcodecs::imencode(".jpg", bgr, &mut buf, &params)?;
    Ok(buf.to_vec())
}

/// Decodes a JPEG to RGB (width, height, pixels): for checking evidence.
pub fn decode_jpeg(bytes: &[u8]) -> Result<(u32, u32, Vec<u8>), VisionError> {
    let data = Mat::from_slice(bytes)?;
    let bgr = imgcodecs::imdecode(&data, imgcodecs::IMREAD_COLOR)?;
    if bgr.empty() {
        return Err(VisionError::Model("not a decodable image".into()));
    }
    let mut rgb = Mat::default();
    imgproc::cvt_color_def(&bgr, &mut rgb, imgproc::COLOR_BGR2RGB)?;
    let (w, h) = (rgb.cols() as u32, rgb.rows() as u32);
    Ok((w, h, rgb.data_bytes()?.to_vec()))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A grey noisy frame with a coloured rectangle.
    fn frame(w: u32, h: u32, rect: Option<(u32, u32, u32, u32)>, colour: [u8; 3]) -> Vec<u8> {
        let mut out = Vec::with_capacity((w * h * 3) as usize);
        for y in 0..h {
            for x in 0..w {
                let inside = rect.is_some_and(|(rx, ry, rw, rh)| {
                    x >= rx && x < rx + rw && y >= ry && y < ry + rh
                });
                let n = ((x * 31 + y * 17) % 11) as i32 - 5;
                let px = if inside { colour } else { [140, 138, 132] };
                out.extend(px.map(|c| (i32::from(c) + n).clamp(0, 255) as u8));
            }
        }
        out
    }

    fn red() -> Detector {
        Detector::new(
            ColourModel::from_colour([200, 30, 40], CAMSHIFT_HUE_MASK).unwrap(),
            DetectorParams::default(),
        )
    }

    #[test]
    fn finds_the_red_book_and_boxes_it() {
        let rgb = frame(160, 120, Some((70, 40, 24, 16)), [200, 30, 40]);
        let d = red()
            .detect(Image {
                width: 160,
                height: 120,
                rgb: &rgb,
            })
            .unwrap()
            .unwrap();
        assert!(
            (d.centre_px.0 - 82.0).abs() < 1.5 && (d.centre_px.1 - 48.0).abs() < 1.5,
            "{d:?}"
        );
        assert!(d.bbox.x <= 70 && d.bbox.x + d.bbox.w >= 94, "{d:?}");
        assert!(d.area_px >= 300 && d.score > 0.8, "{d:?}");
    }

    #[test]
    fn a_grey_scene_and_a_blue_object_are_not_the_book() {
        let det = red();
        let grey = frame(160, 120, None, [0, 0, 0]);
        assert!(det
            .detect(Image {
                width: 160,
                height: 120,
                rgb: &grey
            })
            .unwrap()
            .is_none());
        let blue = frame(160, 120, Some((70, 40, 24, 16)), [30, 110, 220]);
        assert!(det
            .detect(Image {
                width: 160,
                height: 120,
                rgb: &blue
            })
            .unwrap()
            .is_none());
    }

    #[test]
    fn in_the_dark_the_hue_is_masked_out() {
        let dark = frame(160, 120, Some((70, 40, 24, 16)), [20, 3, 4]);
        assert!(red()
            .detect(Image {
                width: 160,
                height: 120,
                rgb: &dark
            })
            .unwrap()
            .is_none());
    }

    #[test]
    fn too_small_to_tell_is_no_detection() {
        let rgb = frame(160, 120, Some((70, 40, 3, 3)), [200, 30, 40]);
        assert!(red()
            .detect(Image {
                width: 160,
                height: 120,
                rgb: &rgb
            })
            .unwrap()
            .is_none());
    }

    #[test]
    fn a_short_buffer_is_refused_by_name() {
        let e = red()
            .detect(Image {
                width: 10,
                height: 10,
                rgb: &[0; 10],
            })
            .unwrap_err();
        assert!(e.to_string().contains("needs 300 RGB bytes, got 10"), "{e}");
        let e = ColourModel::from_colour([128, 128, 128], CAMSHIFT_HUE_MASK).unwrap_err();
        assert!(e.to_string().contains("hue"), "{e}");
    }

    #[test]
    fn the_hue_histogram_counts_the_kept_pixels_in_either_channel_order() {
        let rgb = frame(40, 30, Some((10, 10, 20, 10)), [200, 30, 40]);
        let img = Image {
            width: 40,
            height: 30,
            rgb: &rgb,
        }
        .to_mat()
        .unwrap();
        let hist = hue_histogram(&img, ChannelOrder::Rgb, CAMSHIFT_HUE_MASK, HUE_BINS).unwrap();
        assert_eq!((hist.rows(), hist.cols()), (HUE_BINS, 1));
        // The red rectangle's 200 pixels; the grey around it has no hue.
        assert_eq!(core::sum_elems(&hist).unwrap()[0], 200.0);
        let mut bgr = Mat::default();
        imgproc::cvt_color_def(&img, &mut bgr, imgproc::COLOR_RGB2BGR).unwrap();
        let same = hue_histogram(&bgr, ChannelOrder::Bgr, CAMSHIFT_HUE_MASK, HUE_BINS).unwrap();
        let bins = |m: &Mat| m.data_typed::<f32>().unwrap().to_vec();
        assert_eq!(bins(&hist), bins(&same));
    }

    #[test]
    fn evidence_jpeg_decodes_with_the_box_drawn() {
        let rgb = frame(160, 120, Some((70, 40, 24, 16)), [200, 30, 40]);
        let img = Image {
            width: 160,
            height: 120,
            rgb: &rgb,
        };
        let b = BoxPx {
            x: 60,
            y: 30,
            w: 44,
            h: 36,
        };
        let jpeg = jpeg_with_box(img, Some(b), 90).unwrap();
        assert_eq!(&jpeg[..2], &[0xFF, 0xD8]);
        let (w, h, px) = decode_jpeg(&jpeg).unwrap();
        assert_eq!((w, h), (160, 120));
        // The box's top edge is green.
        let o = ((30 * 160 + 80) * 3) as usize;
        assert!(px[o + 1] > 180 && px[o] < 90, "{:?}", &px[o..o + 3]);
        let crop = jpeg_crop(
            img,
            BoxPx {
                x: 70,
                y: 40,
                w: 24,
                h: 16,
            },
            90,
        )
        .unwrap();
        let (w, h, _) = decode_jpeg(&crop).unwrap();
        assert_eq!((w, h), (24, 16));
        assert!(decode_jpeg(b"not a jpeg").is_err());
    }
}
