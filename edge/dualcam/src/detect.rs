//! Still-object detection on the low-power camera (section 4.2.1).
//!
//! The background is a running average `B ← (1−a)·B + a·I` of the frames.
//! Pixels that differ from it by more than a threshold are foreground;
//! morphological opening and closing clean the mask, and its connected
//! components are the blobs. Blobs are associated frame to frame by centre
//! and size. A blob whose centre, size and content stay put for longer than
//! `still_s` is a placed object: it is reported and taken into the
//! background. A person passing moves between frames, and a person pausing
//! still sways, so neither stays still for that long.
//!
//! The dissertation reports placements only; users also need to know when
//! an object went away. The detector keeps, for each placed object, the
//! picture of its place from before it came. When that place turns
//! foreground, looks like the old picture again rather than the object, and
//! stays so for `taken_s`, the object is reported taken.
//!
//! Two refinements of the plain running average, both documented in
//! [`DetectParams`]: pixels under a tracked blob learn `foreground_alpha`
//! instead of `alpha` (so an object put down is not absorbed before it is
//! confirmed), and a frame whose foreground covers most of the image (a
//! light switched on or off) restarts the background instead of reporting
//! everything.

use opencv::core::{self, Mat, Point, Rect, Scalar, Size};
use opencv::imgproc;
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

use crate::image::{check_bgr, PxRect};
use crate::{bad_param, Result};

/// Parameters of the still-object detector.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DetectParams {
    /// `a` of the running average, per frame (0 < a ≤ 1).
    pub alpha: f64,
    /// Learning rate under foreground and tracked blobs (0 ≤ it ≤ alpha).
    pub foreground_alpha: f64,
    /// Least difference from the background (largest over B, G, R, in
    /// 0–255 levels) for a pixel to be foreground.
    pub diff_threshold: f64,
    /// Size of the clean-up kernel, px (odd, ≥ 1).
    pub morph_px: i32,
    /// Smallest blob, px².
    pub min_area_px: f64,
    /// Largest blob, as a fraction of the frame.
    pub max_area_fraction: f64,
    /// Blobs taller or wider than this fraction of the frame are not objects
    /// of interest (a person close to the camera), px / px.
    pub max_side_fraction: f64,
    /// Blobs more than this many times taller than wide are upright people
    /// standing about, not objects put down.
    pub max_upright: f64,
    /// Foreground over this fraction of the frame restarts the background.
    pub relight_fraction: f64,
    /// Two blobs in successive frames are one when their centres are this
    /// close, px, plus a quarter of the blob's size.
    pub match_centre_px: f64,
    /// ... and their widths and heights differ by at most this factor.
    pub match_size_ratio: f64,
    /// A blob counts as still while its centre moves less than this, px,
    /// between frames.
    pub still_centre_px: f64,
    /// ... and its content changes by less than this mean level.
    pub still_content: f64,
    /// How long a blob must stay still to be a placed object, s.
    pub still_s: f64,
    /// How long an object's place must show the old background before the
    /// object is reported taken, s.
    pub taken_s: f64,
    /// Frames a track may go unseen and live on.
    pub max_missed: u32,
    /// How long a still blob that went unseen (someone in front of it) is
    /// remembered, to resume when it shows again, s.
    pub occlusion_s: f64,
    /// Frames of warm-up after a (re)start before anything is reported.
    pub warmup_frames: u32,
}

impl Default for DetectParams {
    fn default() -> Self {
        Self {
            alpha: 0.05,
            foreground_alpha: 0.0,
            diff_threshold: 30.0,
            morph_px: 3,
            min_area_px: 12.0,
            max_area_fraction: 0.25,
            max_side_fraction: 0.4,
            max_upright: 2.2,
            relight_fraction: 0.6,
            match_centre_px: 2.0,
            match_size_ratio: 1.6,
            still_centre_px: 1.5,
            still_content: 6.0,
            still_s: 10.0,
            taken_s: 6.0,
            max_missed: 1,
            occlusion_s: 60.0,
            warmup_frames: 3,
        }
    }
}

impl DetectParams {
    /// Refuses values out of range, naming the parameter.
    pub fn validate(&self) -> Result<()> {
        let unit = |field, v: f64| {
            if v.is_finite() && v > 0.0 && v <= 1.0 {
                Ok(())
            } else {
                Err(bad_param(field, format!("{v} is not in (0, 1]")))
            }
        };
        let pos = |field, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(bad_param(field, format!("{v} is not a finite value ≥ 0")))
            }
        };
        unit("detect.alpha", self.alpha)?;
        if !(self.foreground_alpha.is_finite()
            && (0.0..=self.alpha).contains(&self.foreground_alpha))
        {
            return Err(bad_param(
                "detect.foreground_alpha",
                format!("{} is not in [0, alpha]", self.foreground_alpha),
            ));
        }
        pos("detect.diff_threshold", self.diff_threshold)?;
        if self.morph_px < 1 || self.morph_px % 2 == 0 || self.morph_px > 31 {
            return Err(bad_param(
                "detect.morph_px",
                format!("{} is not an odd size from 1 to 31", self.morph_px),
            ));
        }
        pos("detect.min_area_px", self.min_area_px)?;
        unit("detect.max_area_fraction", self.max_area_fraction)?;
        unit("detect.max_side_fraction", self.max_side_fraction)?;
        if !(self.max_upright.is_finite() && self.max_upright >= 1.0) {
            return Err(bad_param(
                "detect.max_upright",
                format!("{} is below 1", self.max_upright),
            ));
        }
        unit("detect.relight_fraction", self.relight_fraction)?;
        pos("detect.match_centre_px", self.match_centre_px)?;
        if !(self.match_size_ratio.is_finite() && self.match_size_ratio >= 1.0) {
            return Err(bad_param(
                "detect.match_size_ratio",
                format!("{} is below 1", self.match_size_ratio),
            ));
        }
        pos("detect.still_centre_px", self.still_centre_px)?;
        pos("detect.still_content", self.still_content)?;
        pos("detect.still_s", self.still_s)?;
        pos("detect.taken_s", self.taken_s)?;
        pos("detect.occlusion_s", self.occlusion_s)?;
        Ok(())
    }
}

/// What the detector saw happen.
#[derive(Debug, Clone, PartialEq)]
pub enum Detection {
    /// An object was put down and left.
    Placed {
        /// The detector's id of the object (unique per detector).
        id: u64,
        /// Its region in this detector's frames.
        region: PxRect,
        /// When it was first seen, ns.
        since_ns: u64,
        /// The frame that confirmed it, ns.
        stamp_ns: u64,
    },
    /// A placed object went away.
    Taken {
        /// The id its placement was reported with.
        id: u64,
        /// Its region.
        region: PxRect,
        /// The frame that confirmed it, ns.
        stamp_ns: u64,
    },
}

/// Counters of what the detector did with its frames.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct DetectStats {
    /// Frames processed.
    pub frames: u64,
    /// Background restarts (first frame, size change, relighting).
    pub restarts: u64,
    /// Frames skipped as unusable.
    pub skipped: u64,
    /// Blobs that lived and died without becoming objects (people, noise).
    pub transient_tracks: u64,
    /// Placements reported.
    pub placed: u64,
    /// Removals reported.
    pub taken: u64,
}

#[derive(Debug, Clone)]
struct Track {
    rect: Rect,
    centre: (f64, f64),
    origin: (f64, f64),
    /// It walked in (moved since it appeared, or was born where a blob of
    /// its size vanished): a person, never an object.
    moved: bool,
    /// Where it was when it last started to be still.
    still_rect: Rect,
    first_ns: u64,
    still_since_ns: u64,
    missed: u32,
    last_patch: Mat,
}

#[derive(Debug, Clone)]
struct Placed {
    id: u64,
    rect: Rect,
    object_patch: Mat,
    empty_patch: Mat,
    taken_since_ns: Option<u64>,
    last_patch: Option<Mat>,
}

/// The still-object detector of one camera.
#[derive(Debug)]
pub struct StillDetector {
    params: DetectParams,
    background: Mat,
    size: Option<Size>,
    warmup_left: u32,
    tracks: Vec<Track>,
    /// Still tracks that stopped showing, and when.
    lost: Vec<(Track, u64)>,
    placed: Vec<Placed>,
    next_id: u64,
    stats: DetectStats,
    kernel: Mat,
}

impl StillDetector {
    /// A detector with `params` (validated); ids start at `first_id`.
    pub fn new(params: DetectParams, first_id: u64) -> Result<Self> {
        params.validate()?;
        let kernel = imgproc::get_structuring_element(
            imgproc::MORPH_ELLIPSE,
            Size::new(params.morph_px, params.morph_px),
            Point::new(-1, -1),
        )?;
        Ok(Self {
            params,
            background: Mat::default(),
            size: None,
            warmup_left: params.warmup_frames,
            tracks: Vec::new(),
            lost: Vec::new(),
            placed: Vec::new(),
            next_id: first_id,
            stats: DetectStats::default(),
            kernel,
        })
    }

    /// Its parameters.
    pub fn params(&self) -> &DetectParams {
        &self.params
    }

    /// Its counters.
    pub fn stats(&self) -> DetectStats {
        self.stats
    }

    /// Objects currently believed in place: (id, region).
    pub fn placed(&self) -> Vec<(u64, PxRect)> {
        self.placed.iter().map(|p| (p.id, px(p.rect))).collect()
    }

    /// The background model as an 8-bit BGR image.
    pub fn background(&self) -> Result<Mat> {
        let mut out = Mat::default();
        if !self.background.empty() {
            self.background
                .convert_to(&mut out, core::CV_8UC3, 1.0, 0.0)?;
        }
        Ok(out)
    }

    /// Counts a frame the caller could not use (corrupt, wrong size).
    pub fn skip(&mut self) {
        self.stats.skipped += 1;
    }

    /// Feeds one low-power frame (8-bit BGR) taken at `stamp_ns`; returns
    /// what it confirmed. A frame of another size restarts the background
    /// (the caller decides whether a size change is an error).
    pub fn feed(&mut self, frame: &Mat, stamp_ns: u64) -> Result<Vec<Detection>> {
        check_bgr(frame, "frame")?;
        self.stats.frames += 1;
        let mut f32f = Mat::default();
        frame.convert_to(&mut f32f, core::CV_32FC3, 1.0, 0.0)?;
        let size = frame.size()?;
        if self.size != Some(size) {
            self.restart(f32f, size, true);
            return Ok(Vec::new());
        }

        // Foreground: the largest channel difference over the threshold.
        let mut bg8 = Mat::default();
        self.background
            .convert_to(&mut bg8, core::CV_8UC3, 1.0, 0.0)?;
        let mut diff = Mat::default();
        core::absdiff(frame, &bg8, &mut diff)?;
        let mut ch = core::Vector::<Mat>::new();
        core::split(&diff, &mut ch)?;
        let mut dmax = Mat::default();
        core::max(&ch.get(0)?, &ch.get(1)?, &mut dmax)?;
        let mut dmax2 = Mat::default();
        core::max(&dmax, &ch.get(2)?, &mut dmax2)?;
        let mut mask = Mat::default();
        imgproc::threshold(
            &dmax2,
            &mut mask,
            self.params.diff_threshold,
            255.0,
            imgproc::THRESH_BINARY,
        )?;
        let mut opened = Mat::default();
        let border = imgproc::morphology_default_border_value()?;
        imgproc::morphology_ex(
            &mask,
            &mut opened,
            imgproc::MORPH_OPEN,
            &self.kernel,
            Point::new(-1, -1),
            1,
            core::BORDER_CONSTANT,
            border,
        )?;
        let mut clean = Mat::default();
        imgproc::morphology_ex(
            &opened,
            &mut clean,
            imgproc::MORPH_CLOSE,
            &self.kernel,
            Point::new(-1, -1),
            1,
            core::BORDER_CONSTANT,
            border,
        )?;

        let total = f64::from(size.width) * f64::from(size.height);
        let fg = f64::from(core::count_non_zero(&clean)?);
        if fg > self.params.relight_fraction * total {
            // A light went on or off: everything differs. Start over, but
            // keep the placed objects (their places are compared by shape,
            // not by level).
            self.restart(f32f, size, false);
            return Ok(Vec::new());
        }
        if self.warmup_left > 0 {
            self.warmup_left -= 1;
            imgproc::accumulate_weighted(
                &f32f,
                &mut self.background,
                self.params.alpha,
                &core::no_array(),
            )?;
            return Ok(Vec::new());
        }

        let grey = crate::features::grey(frame)?;
        let blobs = self.blobs(&clean, total)?;
        let mut out = Vec::new();
        let claimed = self.check_taken(&blobs, frame, stamp_ns, &mut out)?;
        // A freed place is background again: learn it at once.
        for d in &out {
            if let Detection::Taken { region, .. } = d {
                if let Some(r) = region.to_cv_clipped(size.width, size.height) {
                    let mut bg_roi = Mat::roi_mut(&mut self.background, r)?;
                    Mat::roi(&f32f, r)?.copy_to(&mut bg_roi)?;
                }
            }
        }
        self.associate(&blobs, &claimed, &grey, stamp_ns)?;

        // Confirm still blobs as placed objects.
        let mut i = 0;
        while i < self.tracks.len() {
            let t = &self.tracks[i];
            let still_ns = stamp_ns.saturating_sub(t.still_since_ns);
            let upright =
                f64::from(t.rect.height) > self.params.max_upright * f64::from(t.rect.width);
            if t.missed == 0 && !t.moved && !upright && still_ns as f64 >= self.params.still_s * 1e9
            {
                let t = self.tracks.swap_remove(i);
                let id = self.next_id;
                self.next_id += 1;
                let empty_patch = Mat::roi(&bg8, t.rect)?.try_clone()?;
                let object_patch = Mat::roi(frame, t.rect)?.try_clone()?;
                // Take the object into the background at once.
                let mut bg_roi = Mat::roi_mut(&mut self.background, t.rect)?;
                let src = Mat::roi(&f32f, t.rect)?;
                src.copy_to(&mut bg_roi)?;
                self.placed.push(Placed {
                    id,
                    rect: t.rect,
                    object_patch,
                    empty_patch,
                    taken_since_ns: None,
                    last_patch: None,
                });
                self.stats.placed += 1;
                out.push(Detection::Placed {
                    id,
                    region: px(t.rect),
                    since_ns: t.first_ns,
                    stamp_ns,
                });
            } else {
                i += 1;
            }
        }

        // Learn the background: slowly (or not) under tracked blobs and
        // wherever the frame is foreground, so that someone standing about
        // is never learnt (and leaves no ghost behind when they go).
        let mut tracked = Mat::default();
        imgproc::dilate(
            &clean,
            &mut tracked,
            &self.kernel,
            Point::new(-1, -1),
            1,
            core::BORDER_CONSTANT,
            border,
        )?;
        for t in &self.tracks {
            let mut roi = Mat::roi_mut(&mut tracked, t.rect)?;
            roi.set_to(&Scalar::all(255.0), &core::no_array())?;
        }
        let mut free = Mat::default();
        core::bitwise_not(&tracked, &mut free, &core::no_array())?;
        imgproc::accumulate_weighted(&f32f, &mut self.background, self.params.alpha, &free)?;
        if self.params.foreground_alpha > 0.0 {
            imgproc::accumulate_weighted(
                &f32f,
                &mut self.background,
                self.params.foreground_alpha,
                &tracked,
            )?;
        }
        Ok(out)
    }

    fn restart(&mut self, f32f: Mat, size: Size, forget_placed: bool) {
        self.stats.restarts += 1;
        self.stats.transient_tracks += self.tracks.len() as u64;
        self.background = f32f;
        self.size = Some(size);
        self.warmup_left = self.params.warmup_frames;
        self.tracks.clear();
        self.lost.clear();
        if forget_placed {
            self.placed.clear();
        } else {
            for p in &mut self.placed {
                p.taken_since_ns = None;
                p.last_patch = None;
            }
        }
    }

    fn blobs(&self, clean: &Mat, total: f64) -> Result<Vec<Rect>> {
        let mut labels = Mat::default();
        let mut stats = Mat::default();
        let mut centroids = Mat::default();
        let n = imgproc::connected_components_with_stats(
            clean,
            &mut labels,
            &mut stats,
            &mut centroids,
            8,
            core::CV_32S,
        )?;
        let mut out = Vec::new();
        for l in 1..n {
            let area = f64::from(*stats.at_2d::<i32>(l, imgproc::CC_STAT_AREA)?);
            if area < self.params.min_area_px || area > self.params.max_area_fraction * total {
                continue;
            }
            let r = Rect::new(
                *stats.at_2d::<i32>(l, imgproc::CC_STAT_LEFT)?,
                *stats.at_2d::<i32>(l, imgproc::CC_STAT_TOP)?,
                *stats.at_2d::<i32>(l, imgproc::CC_STAT_WIDTH)?,
                *stats.at_2d::<i32>(l, imgproc::CC_STAT_HEIGHT)?,
            );
            let f = self.params.max_side_fraction;
            if f64::from(r.width) > f * f64::from(clean.cols())
                || f64::from(r.height) > f * f64::from(clean.rows())
            {
                continue;
            }
            out.push(r);
        }
        Ok(out)
    }

    /// Checks each placed object against the blobs over its place; returns
    /// which blobs it claimed (they are its absence, not new objects).
    fn check_taken(
        &mut self,
        blobs: &[Rect],
        frame: &Mat,
        stamp_ns: u64,
        out: &mut Vec<Detection>,
    ) -> Result<Vec<bool>> {
        let mut claimed = vec![false; blobs.len()];
        let mut gone = Vec::new();
        for (pi, p) in self.placed.iter_mut().enumerate() {
            let pr = px(p.rect);
            let over: Vec<usize> = (0..blobs.len())
                .filter(|&b| pr.iou(&px(blobs[b])) > 0.3)
                .collect();
            if over.is_empty() {
                p.taken_since_ns = None;
                p.last_patch = None;
                continue;
            }
            let now = Mat::roi(frame, p.rect)?.try_clone()?;
            let to_empty = level_free_diff(&now, &p.empty_patch)?;
            let to_object = level_free_diff(&now, &p.object_patch)?;
            let steady = match &p.last_patch {
                Some(last) => mean_abs(&now, last)? < self.params.still_content,
                None => true,
            };
            p.last_patch = Some(now);
            if to_empty < 0.5 * to_object && steady {
                for b in over {
                    claimed[b] = true;
                }
                let since = *p.taken_since_ns.get_or_insert(stamp_ns);
                if stamp_ns.saturating_sub(since) as f64 >= self.params.taken_s * 1e9 {
                    gone.push(pi);
                }
            } else {
                p.taken_since_ns = None;
            }
        }
        for pi in gone.into_iter().rev() {
            let p = self.placed.remove(pi);
            self.stats.taken += 1;
            out.push(Detection::Taken {
                id: p.id,
                region: px(p.rect),
                stamp_ns,
            });
        }
        Ok(claimed)
    }

    fn associate(
        &mut self,
        blobs: &[Rect],
        claimed: &[bool],
        grey: &Mat,
        stamp_ns: u64,
    ) -> Result<()> {
        let p = self.params;
        let mut used = claimed.to_vec();
        let mut kept = Vec::with_capacity(self.tracks.len());
        let mut vanished: Vec<Rect> = Vec::new();
        for mut t in std::mem::take(&mut self.tracks) {
            let mut best: Option<(usize, f64)> = None;
            for (b, r) in blobs.iter().enumerate() {
                if used[b] {
                    continue;
                }
                let c = centre(*r);
                let d = ((c.0 - t.centre.0).powi(2) + (c.1 - t.centre.1).powi(2)).sqrt();
                let size = f64::from(t.rect.width.max(t.rect.height));
                let wr = ratio(r.width, t.rect.width);
                let hr = ratio(r.height, t.rect.height);
                if d <= p.match_centre_px + 0.25 * size
                    && wr <= p.match_size_ratio
                    && hr <= p.match_size_ratio
                    && best.is_none_or(|(_, bd)| d < bd)
                {
                    best = Some((b, d));
                }
            }
            match best {
                Some((b, d)) => {
                    used[b] = true;
                    Self::update(&p, &mut t, blobs[b], d, grey, stamp_ns)?;
                    kept.push(t);
                }
                None => {
                    vanished.push(t.rect);
                    if t.missed < p.max_missed {
                        t.missed += 1;
                        kept.push(t);
                    } else if !t.moved {
                        // Perhaps hidden (someone in front): remembered for a
                        // while, so it resumes where it was when it shows again.
                        self.lost.push((t, stamp_ns));
                    } else {
                        self.stats.transient_tracks += 1;
                    }
                }
            }
        }
        let keep_ns = (p.occlusion_s * 1e9) as u64;
        let before = self.lost.len();
        self.lost
            .retain(|(_, at)| stamp_ns.saturating_sub(*at) <= keep_ns);
        self.stats.transient_tracks += (before - self.lost.len()) as u64;
        for (b, r) in blobs.iter().enumerate() {
            if used[b] {
                continue;
            }
            // A still blob that was hidden and shows again where it was.
            let c = centre(*r);
            let again = self.lost.iter().position(|(t, _)| {
                let size = f64::from(t.rect.width.max(t.rect.height));
                (c.0 - t.centre.0).hypot(c.1 - t.centre.1) <= p.match_centre_px + 0.25 * size
                    && ratio(r.width, t.rect.width) <= p.match_size_ratio
                    && ratio(r.height, t.rect.height) <= p.match_size_ratio
            });
            if let Some(i) = again {
                let (mut t, lost_at) = self.lost.swap_remove(i);
                let d = (c.0 - t.centre.0).hypot(c.1 - t.centre.1);
                t.missed = 0;
                // Only seen stillness counts: the time it was hidden does not.
                let hidden = stamp_ns.saturating_sub(lost_at);
                t.still_since_ns = t.still_since_ns.saturating_add(hidden).min(stamp_ns);
                Self::update(&p, &mut t, *r, d, grey, stamp_ns)?;
                used[b] = true;
                kept.push(t);
            }
        }
        for (b, r) in blobs.iter().enumerate() {
            if !used[b] {
                // A blob of about the size of one that just vanished is that
                // one having moved on (someone walking, sampled seconds apart).
                let c = centre(*r);
                let heir = vanished.iter().position(|v| {
                    let vc = centre(*v);
                    let reach = 3.0 * f64::from(v.width.max(v.height));
                    ratio(r.width, v.width) <= p.match_size_ratio
                        && ratio(r.height, v.height) <= p.match_size_ratio
                        && (c.0 - vc.0).hypot(c.1 - vc.1) <= reach
                });
                let moved = heir.map(|i| vanished.swap_remove(i)).is_some();
                kept.push(Track {
                    rect: *r,
                    centre: centre(*r),
                    origin: centre(*r),
                    moved,
                    still_rect: *r,
                    first_ns: stamp_ns,
                    still_since_ns: stamp_ns,
                    missed: 0,
                    last_patch: patch_at(grey, *r)?,
                });
            }
        }
        self.tracks = kept;
        Ok(())
    }

    /// Updates track `t` with its blob `r` this frame (`d` px from where it
    /// was).
    fn update(
        p: &DetectParams,
        t: &mut Track,
        r: Rect,
        d: f64,
        grey: &Mat,
        stamp_ns: u64,
    ) -> Result<()> {
        // Still means still since it came to rest, not only since the last
        // frame: a slow drift or turn counts. Content is compared over the
        // place it came to rest in, so a pixel more or less of blob edge
        // does not count as movement.
        let s0 = centre(t.still_rect);
        let c = centre(r);
        let same_shape = d <= p.still_centre_px
            && (c.0 - s0.0).hypot(c.1 - s0.1) <= 2.0 * p.still_centre_px
            && (r.width - t.still_rect.width).abs() <= 2
            && (r.height - t.still_rect.height).abs() <= 2;
        let here = patch_at(grey, t.still_rect)?;
        let same_content = t.missed == 0 && mean_abs(&here, &t.last_patch)? < p.still_content;
        if same_shape && same_content {
            t.last_patch = here;
        } else {
            t.still_since_ns = stamp_ns;
            t.still_rect = r;
            t.last_patch = patch_at(grey, r)?;
        }
        t.rect = r;
        t.centre = c;
        let size = f64::from(r.width.min(r.height));
        let from_origin = (t.centre.0 - t.origin.0).hypot(t.centre.1 - t.origin.1);
        if from_origin > p.match_centre_px + 0.25 * size {
            t.moved = true;
        }
        t.missed = 0;
        Ok(())
    }
}

fn px(r: Rect) -> PxRect {
    PxRect {
        x: f64::from(r.x),
        y: f64::from(r.y),
        w: f64::from(r.width),
        h: f64::from(r.height),
    }
}

fn centre(r: Rect) -> (f64, f64) {
    (
        f64::from(r.x) + f64::from(r.width) / 2.0,
        f64::from(r.y) + f64::from(r.height) / 2.0,
    )
}

fn ratio(a: i32, b: i32) -> f64 {
    let (a, b) = (f64::from(a.max(1)), f64::from(b.max(1)));
    (a / b).max(b / a)
}

fn patch_at(grey: &Mat, r: Rect) -> Result<Mat> {
    Ok(Mat::roi(grey, r)?.try_clone()?)
}

/// Mean absolute difference of two same-sized patches (grey or BGR),
/// levels, averaged over the channels.
fn mean_abs(a: &Mat, b: &Mat) -> Result<f64> {
    let mut d = Mat::default();
    core::absdiff(a, b, &mut d)?;
    let m = core::mean(&d, &core::no_array())?;
    let n = a.channels().clamp(1, 4) as usize;
    Ok((0..n).map(|c| m[c]).sum::<f64>() / n as f64)
}

/// [`mean_abs`] after matching the patches' overall brightness with one
/// gain (so a dimmer light does not make the old background look
/// different, while a change of colour still does).
fn level_free_diff(a: &Mat, b: &Mat) -> Result<f64> {
    let level = |m: &Mat| -> Result<f64> {
        let s = core::mean(m, &core::no_array())?;
        let n = m.channels().clamp(1, 4) as usize;
        Ok((0..n).map(|c| s[c]).sum::<f64>() / n as f64)
    };
    let (la, lb) = (level(a)?, level(b)?);
    let gain = if la > 1.0 {
        (lb / la).clamp(0.25, 4.0)
    } else {
        1.0
    };
    let mut af = Mat::default();
    a.convert_to(&mut af, core::CV_32F, gain, 0.0)?;
    let mut bf = Mat::default();
    b.convert_to(&mut bf, core::CV_32F, 1.0, 0.0)?;
    mean_abs(&af, &bf)
}

#[cfg(test)]
mod tests;
