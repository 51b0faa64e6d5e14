//! The two features of section 4.3.1: the 32-bin hue histogram of a region
//! (global colour), and SIFT descriptors (local texture), with the match
//! count that scores two regions' similarity.
//!
//! The match count is geometrically verified, as Lowe's recogniser does:
//! descriptors are paired by the ratio test, then a RANSAC homography
//! between the keypoints' positions keeps only the pairs that agree on one
//! view of one surface. What two unrelated regions share by chance rarely
//! agrees on a homography, so it counts 0 rather than a few.

use homeseek_vision::ChannelOrder;
use opencv::calib3d;
use opencv::core::{self, DMatch, KeyPoint, Mat, Point2f, Vector};
use opencv::features2d::{BFMatcher, SIFT};
use opencv::imgproc;
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

use crate::image::check_bgr;
use crate::{bad_param, Result};

/// Bins of the hue histogram.
pub const HUE_BINS: usize = 32;
/// Columns of a SIFT descriptor.
pub const SIFT_DIM: usize = 128;

pub use homeseek_vision::HueMask;

/// The thresholds the recogniser's hue histograms are taken with: a pixel
/// counts when its saturation is at least 50 and its value at least 40.
pub const RECOGNITION_HUE_MASK: HueMask = HueMask {
    min_saturation: 50,
    min_value: 40,
};

/// The region's 32-bin hue histogram, L1-normalised, over the pixels the
/// mask keeps. All zeros when no pixel has a meaningful hue (a grey or
/// black region), which recognition then treats as far from every cluster.
pub fn hue_histogram(bgr: &Mat, mask: HueMask) -> Result<Vec<f32>> {
    check_bgr(bgr, "region")?;
    let hist = homeseek_vision::hue_histogram(bgr, ChannelOrder::Bgr, mask, HUE_BINS as i32)?;
    let mut out: Vec<f32> = (0..HUE_BINS as i32)
        .map(|b| hist.at_2d::<f32>(b, 0).copied())
        .collect::<std::result::Result<_, _>>()?;
    let total: f32 = out.iter().sum();
    if total > 0.0 {
        for v in &mut out {
            *v /= total;
        }
    }
    Ok(out)
}

/// The level [`light_adapted`] brings the surround's channels to.
pub const ADAPTED_LEVEL: f64 = 128.0;
/// The darkest surround [`light_adapted`] adapts to, in each channel.
pub const MIN_SURROUND_LEVEL: f64 = 16.0;
/// Width of the ring around a region's edge that [`light_adapted`] takes
/// for the surface the object lies on, px.
pub const SURROUND_PX: i32 = 4;

/// `bgr` as under one white light of one level: each channel scaled so
/// that the median of the region's outer ring ([`SURROUND_PX`] wide, the
/// surface around the object, which a detector's region takes in) is
/// [`ADAPTED_LEVEL`]. A tinted or dimmer light scales the channels of
/// everything it lights, the surface's and the object's alike, so this
/// undoes it wherever the light on the object is the light on its
/// surround: the colour constancy of a known surface, whose own colour is
/// learnt with the clusters when the model is trained on adapted regions
/// too ([`Colour::LightAdapted`]). A region whose surround is all but
/// black in a channel (below [`MIN_SURROUND_LEVEL`], where the gain would
/// be mostly noise) is returned as it is.
pub fn light_adapted(bgr: &Mat) -> Result<Mat> {
    match surround_gains(bgr)? {
        Some(g) => scaled(bgr, g),
        None => Ok(bgr.try_clone()?),
    }
}

/// The per-channel gains (B, G, R) that bring the median of `bgr`'s outer
/// ring ([`SURROUND_PX`] wide, narrower in a region under 16 px) to
/// [`ADAPTED_LEVEL`]; none when a channel's median is below
/// [`MIN_SURROUND_LEVEL`].
pub fn surround_gains(bgr: &Mat) -> Result<Option<[f64; 3]>> {
    check_bgr(bgr, "region")?;
    let (w, h) = (bgr.cols(), bgr.rows());
    let ring = SURROUND_PX.min(w / 4).min(h / 4).max(1);
    let mut channels: [Vec<u8>; 3] = Default::default();
    for y in 0..h {
        let row = bgr.at_row::<core::Vec3b>(y)?;
        for (x, p) in row.iter().enumerate() {
            let x = x as i32;
            if x < ring || y < ring || x >= w - ring || y >= h - ring {
                for (c, v) in channels.iter_mut().zip(p.0) {
                    c.push(v);
                }
            }
        }
    }
    let medians = channels.map(|mut c| {
        c.sort_unstable();
        c.get(c.len() / 2).map_or(0.0, |&v| f64::from(v))
    });
    if medians.iter().any(|&c| c < MIN_SURROUND_LEVEL) {
        return Ok(None);
    }
    Ok(Some(medians.map(|c| ADAPTED_LEVEL / c)))
}

/// `bgr` with its channels (B, G, R) multiplied by `gains`, saturating.
pub fn scaled(bgr: &Mat, gains: [f64; 3]) -> Result<Mat> {
    check_bgr(bgr, "region")?;
    let mut out = Mat::default();
    core::multiply(
        bgr,
        &core::Scalar::new(gains[0], gains[1], gains[2], 1.0),
        &mut out,
        1.0,
        -1,
    )?;
    Ok(out)
}

/// Which colour a model's hue histograms are taken in. A model records it
/// (its file's `colour`), and whatever recognises with the model takes a
/// region's histogram the same way.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Colour {
    /// The camera's colour, as it comes (the paper's feature). What a model
    /// trained on crops without the surface around them must use.
    #[default]
    Camera,
    /// Adapted to the light by the surface around the object
    /// ([`surround_gains`] of a ring just outside the region).
    LightAdapted,
}

impl Colour {
    /// Its name in files and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Colour::Camera => "camera",
            Colour::LightAdapted => "light_adapted",
        }
    }

    /// The hue histogram of `region` in this colour. `surround` is the
    /// region with the surface around it, whose outer ring
    /// ([`SURROUND_PX`]) [`Colour::LightAdapted`] adapts to; the camera's
    /// colour ignores it.
    pub fn histogram(self, region: &Mat, surround: &Mat, mask: HueMask) -> Result<Vec<f32>> {
        match self {
            Colour::Camera => hue_histogram(region, mask),
            Colour::LightAdapted => match surround_gains(surround)? {
                Some(g) => hue_histogram(&scaled(region, g)?, mask),
                None => hue_histogram(region, mask),
            },
        }
    }
}

impl std::str::FromStr for Colour {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        match s {
            "camera" => Ok(Colour::Camera),
            "light_adapted" | "adapted" => Ok(Colour::LightAdapted),
            other => Err(format!(
                "`{other}` is not a colour (camera or light_adapted)"
            )),
        }
    }
}

pub use crate::model::Descriptors;

/// Descriptors as an OpenCV matrix.
fn descriptors_mat(d: &Descriptors) -> Result<Mat> {
    let flat = Mat::from_slice(&d.data)?;
    Ok(flat.reshape(1, d.rows as i32)?.try_clone()?)
}

/// SIFT settings (every field defaults; unknown fields are refused).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SiftParams {
    /// Most keypoints kept per region (0: all).
    pub max_features: i32,
    /// Lowe's ratio test: a match counts when the best distance is below
    /// this fraction of the second best.
    pub ratio: f32,
    /// Regions are upscaled to at least this many pixels on the shorter side
    /// before SIFT (small crops have too few keypoints otherwise).
    pub min_side_px: i32,
    /// RANSAC's reprojection threshold: a pair is an inlier of a homography
    /// when it maps within this many pixels (of the region as described,
    /// after any upscaling).
    pub ransac_px: f64,
    /// Fewest inliers a verified match counts: fewer count as 0 (a
    /// homography fits any 4 pairs exactly, so a handful is chance).
    pub min_inliers: u32,
}

impl Default for SiftParams {
    fn default() -> Self {
        Self {
            max_features: 300,
            ratio: 0.75,
            min_side_px: 96,
            ransac_px: 4.0,
            min_inliers: 6,
        }
    }
}

/// A SIFT extractor and matcher.
pub struct Sift {
    params: SiftParams,
    sift: core::Ptr<SIFT>,
    matcher: core::Ptr<BFMatcher>,
}

impl std::fmt::Debug for Sift {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Sift")
            .field("params", &self.params)
            .finish()
    }
}

impl Sift {
    /// A SIFT extractor with `params`.
    pub fn new(params: SiftParams) -> Result<Self> {
        if !(params.ratio > 0.0 && params.ratio <= 1.0) {
            return Err(bad_param(
                "sift.ratio",
                format!("{} is not in (0, 1]", params.ratio),
            ));
        }
        if params.max_features < 0 {
            return Err(bad_param(
                "sift.max_features",
                format!("{} is below 0", params.max_features),
            ));
        }
        if params.min_side_px < 1 {
            return Err(bad_param(
                "sift.min_side_px",
                format!("{} is below 1", params.min_side_px),
            ));
        }
        if !(params.ransac_px.is_finite() && params.ransac_px > 0.0) {
            return Err(bad_param(
                "sift.ransac_px",
                format!("{} is not a positive number of pixels", params.ransac_px),
            ));
        }
        if params.min_inliers < 4 {
            return Err(bad_param(
                "sift.min_inliers",
                format!(
                    "{} is below 4, the pairs any homography fits",
                    params.min_inliers
                ),
            ));
        }
        if params.max_features > 0 && i64::from(params.min_inliers) > i64::from(params.max_features)
        {
            return Err(bad_param(
                "sift.min_inliers",
                format!(
                    "{} is more than the {} keypoints kept (max_features): nothing could match",
                    params.min_inliers, params.max_features
                ),
            ));
        }
        let sift = SIFT::create(params.max_features, 3, 0.04, 10.0, 1.6)?;
        let matcher = BFMatcher::create(core::NORM_L2, false)?;
        Ok(Self {
            params,
            sift,
            matcher,
        })
    }

    /// Keypoints and descriptors of a whole image (grey or BGR), as OpenCV
    /// returns them: for calibration.
    pub fn keypoints(&mut self, img: &Mat) -> Result<(Vector<KeyPoint>, Mat)> {
        let grey = grey(img)?;
        let mut kps = Vector::<KeyPoint>::new();
        let mut desc = Mat::default();
        self.sift
            .detect_and_compute(&grey, &core::no_array(), &mut kps, &mut desc, false)?;
        Ok((kps, desc))
    }

    /// The descriptors of a region (BGR), upscaled first when small; the
    /// keypoints' positions are those of the image described (upscaled).
    pub fn describe(&mut self, region: &Mat) -> Result<Descriptors> {
        check_bgr(region, "region")?;
        let short = region.rows().min(region.cols());
        let scaled;
        let img = if short < self.params.min_side_px {
            let f = f64::from(self.params.min_side_px) / f64::from(short.max(1));
            let mut up = Mat::default();
            imgproc::resize(
                region,
                &mut up,
                core::Size::default(),
                f,
                f,
                imgproc::INTER_LINEAR,
            )?;
            scaled = up;
            &scaled
        } else {
            region
        };
        let (kps, desc) = self.keypoints(img)?;
        if desc.empty() {
            return Ok(Descriptors::empty());
        }
        let rows = desc.rows() as usize;
        let data = desc.data_typed::<f32>()?.to_vec();
        let points_px = kps.iter().map(|k| [k.pt().x, k.pt().y]).collect::<Vec<_>>();
        if points_px.len() != rows {
            return Err(bad_param(
                "sift",
                format!("{} keypoints for {rows} descriptors", points_px.len()),
            ));
        }
        Ok(Descriptors {
            rows,
            data,
            points_px,
        })
    }

    /// Matches between two descriptor sets that pass the ratio test.
    pub fn ratio_matches(&self, a: &Mat, b: &Mat) -> Result<Vec<DMatch>> {
        if a.rows() < 1 || b.rows() < 2 {
            return Ok(Vec::new());
        }
        let mut knn = Vector::<Vector<DMatch>>::new();
        self.matcher
            .knn_train_match(a, b, &mut knn, 2, &core::no_array(), false)?;
        Ok(knn
            .iter()
            .filter_map(|pair| {
                let m0 = pair.get(0).ok()?;
                let m1 = pair.get(1).ok()?;
                (m0.distance < self.params.ratio * m1.distance).then_some(m0)
            })
            .collect())
    }

    /// How many verified SIFT matches two regions share (the `M_ij` of
    /// Algorithm 1): the ratio-test pairs that are inliers of a RANSAC
    /// homography from `a`'s keypoints to `b`'s, or 0 when fewer than
    /// [`SiftParams::min_inliers`] agree.
    pub fn match_count(&self, a: &Descriptors, b: &Descriptors) -> Result<u32> {
        Ok(self.verified_matches(a, b)?.len() as u32)
    }

    /// The ratio-test pairs of `a` and `b`, one per keypoint of `b` and per
    /// place in `a`, that a RANSAC homography keeps (as `match_count`
    /// counts them); empty when fewer than [`SiftParams::min_inliers`] agree.
    pub fn verified_matches(&self, a: &Descriptors, b: &Descriptors) -> Result<Vec<DMatch>> {
        let min = self.params.min_inliers as usize;
        if a.rows < min || b.rows < 2 {
            return Ok(Vec::new());
        }
        let (ma, mb) = (descriptors_mat(a)?, descriptors_mat(b)?);
        // One pair per keypoint of `b` and per place in `a` (SIFT gives a
        // place several keypoints when it has several orientations): the
        // closest. Otherwise one place matched thrice counts as three.
        let mut pairs = self.ratio_matches(&ma, &mb)?;
        pairs.sort_by(|x, y| x.distance.total_cmp(&y.distance));
        let mut trains = std::collections::HashSet::new();
        let mut places = std::collections::HashSet::new();
        pairs.retain(|m| {
            let place = usize::try_from(m.query_idx)
                .ok()
                .and_then(|i| a.points_px.get(i))
                .map(|p| ((p[0] * 2.0).round() as i64, (p[1] * 2.0).round() as i64));
            trains.insert(m.train_idx) && place.is_none_or(|p| places.insert(p))
        });
        if pairs.len() < min {
            return Ok(Vec::new());
        }
        let point = |d: &Descriptors, i: i32| -> Result<Point2f> {
            let p = usize::try_from(i)
                .ok()
                .and_then(|i| d.points_px.get(i))
                .ok_or_else(|| bad_param("sift", format!("keypoint {i} has no position")))?;
            Ok(Point2f::new(p[0], p[1]))
        };
        let mut src = Vector::<Point2f>::with_capacity(pairs.len());
        let mut dst = Vector::<Point2f>::with_capacity(pairs.len());
        for m in &pairs {
            src.push(point(a, m.query_idx)?);
            dst.push(point(b, m.train_idx)?);
        }
        let mut mask = Mat::default();
        let h = calib3d::find_homography(
            &src,
            &dst,
            &mut mask,
            calib3d::RANSAC,
            self.params.ransac_px,
        )?;
        if h.empty() || mask.total() != pairs.len() {
            return Ok(Vec::new());
        }
        let keep = mask.data_bytes()?;
        let inliers: Vec<DMatch> = pairs
            .into_iter()
            .zip(keep)
            .filter(|(_, k)| **k != 0)
            .map(|(m, _)| m)
            .collect();
        Ok(if inliers.len() >= min {
            inliers
        } else {
            Vec::new()
        })
    }
}

/// `img` as one-channel grey (a copy when it already is).
pub fn grey(img: &Mat) -> Result<Mat> {
    let mut g = Mat::default();
    if img.channels() == 1 {
        img.copy_to(&mut g)?;
    } else {
        imgproc::cvt_color_def(img, &mut g, imgproc::COLOR_BGR2GRAY)?;
    }
    Ok(g)
}

#[cfg(test)]
mod tests;
