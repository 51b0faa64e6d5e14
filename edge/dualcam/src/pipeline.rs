//! One dual-camera node's sensing, from frames to reports, without any
//! middleware (section 4.1.2).
//!
//! The low-power part feeds every sample to the still-object detector and
//! queues what it confirms. When a batch has gathered (or the oldest has
//! waited too long, or a query asks for a picture) the high-power part
//! wakes, takes one high-resolution image, maps each queued region into it
//! through the calibration, recognises it (Algorithm 1) and produces a
//! [`Report`] with its crop and the scene. Feedback becomes constraints of
//! the cluster model, which Algorithm 2 applies once enough have gathered.
//! Every state the parts pass through is charged to the [`EnergyMeter`].

use std::collections::HashMap;
use std::time::Instant;

use opencv::core::Mat;
use opencv::prelude::*;
use serde::{Deserialize, Serialize};

use crate::calib::Calibration;
use crate::detect::{DetectParams, Detection, StillDetector};
use crate::energy::governor::TagThresholdGovernor;
use crate::energy::meter::{EnergyMeter, EnergyReport};
use crate::energy::model::{Design, PowerProfile, Workload};
use crate::energy::state::{State, Transition};
use crate::features::{
    Colour, Descriptors, HueMask, Sift, SiftParams, RECOGNITION_HUE_MASK, SURROUND_PX,
};
use crate::image::{crop, jpeg, resized, PxRect};
use crate::model::{Model, UpdateReport};
use crate::recognise::{Method, Outcome};
use crate::source::Frame;
use crate::wake::{Reason, WakeBatcher, WakeParams};
use crate::{bad_param, DualcamError, Result};

/// What recognition compares of the object in region `roo` of the high
/// image `high`: the hue histogram (with `mask`, in `colour`) and the SIFT
/// descriptors of the region's inner part, `inset` of its width and
/// height left out on each side (where the mapping's error and the surface
/// under the object lie). In [`Colour::LightAdapted`] the histogram is
/// adapted to the ring [`SURROUND_PX`] wide just outside `roo`: the surface
/// around the object, whatever the inset. The node's pipeline takes its
/// features with this, and so should anything that trains a model on what
/// a node sees.
pub fn region_features(
    sift: &mut Sift,
    high: &Mat,
    roo: &PxRect,
    inset: f64,
    colour: Colour,
    mask: HueMask,
) -> Result<(Vec<f32>, Descriptors)> {
    if !(inset.is_finite() && (0.0..0.5).contains(&inset)) {
        return Err(bad_param(
            "feature_inset",
            format!("{inset} is not in [0, 0.5)"),
        ));
    }
    let inner = PxRect {
        x: roo.x + roo.w * inset,
        y: roo.y + roo.h * inset,
        w: (roo.w * (1.0 - 2.0 * inset)).max(1.0),
        h: (roo.h * (1.0 - 2.0 * inset)).max(1.0),
    };
    let region = crop(high, &inner)?;
    let ring = f64::from(SURROUND_PX);
    let surround = match colour {
        Colour::Camera => Mat::default(),
        Colour::LightAdapted => crop(
            high,
            &PxRect {
                x: roo.x - ring,
                y: roo.y - ring,
                w: roo.w + 2.0 * ring,
                h: roo.h + 2.0 * ring,
            },
        )?,
    };
    let hist = colour.histogram(&region, &surround, mask)?;
    let desc = sift.describe(&region)?;
    Ok((hist, desc))
}

/// The tag of a placed object when the node has no model.
pub const UNKNOWN_TAG: &str = "unknown";

/// Settings of a node's sensing.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PipelineParams {
    /// Still-object detection.
    pub detect: DetectParams,
    /// Batching before the high-power part wakes.
    pub wake: WakeParams,
    /// Hue masking for histograms.
    pub hue_mask: HueMask,
    /// SIFT settings.
    pub sift: SiftParams,
    /// Recognition method (the cascade, Algorithm 1, by default).
    pub method: Method,
    /// Low-power design: `DutyCycled` or `AlwaysOn`.
    pub design: Design,
    /// Margin added around a mapped region before cropping, px.
    pub crop_margin_px: f64,
    /// JPEG quality of crops and scenes.
    pub jpeg_quality: u8,
    /// Fraction of the region's width and height left out on each side
    /// before features are taken: a mapped region's border is where its
    /// error and the surface under the object lie.
    pub feature_inset: f64,
    /// Constraints that must gather before Algorithm 2 runs.
    pub update_min_constraints: usize,
    /// TH_tag as the battery runs down.
    pub governor: TagThresholdGovernor,
    /// Optional battery budget, mJ.
    pub budget_mj: Option<f64>,
}

impl Default for PipelineParams {
    fn default() -> Self {
        Self {
            detect: DetectParams::default(),
            wake: WakeParams::default(),
            hue_mask: RECOGNITION_HUE_MASK,
            sift: SiftParams::default(),
            method: Method::Cascade,
            design: Design::DutyCycled,
            crop_margin_px: 4.0,
            jpeg_quality: 85,
            feature_inset: 0.15,
            update_min_constraints: 4,
            governor: TagThresholdGovernor::default(),
            budget_mj: None,
        }
    }
}

/// What a node reports of one object.
#[derive(Debug, Clone, PartialEq)]
pub struct Report {
    /// The node's id of this event.
    pub local_id: u64,
    /// Placed or taken.
    pub placed: bool,
    /// When the detection was confirmed, ns.
    pub stamp_ns: u64,
    /// Tags with scores, best first; at least one.
    pub tags: Vec<(String, f64)>,
    /// Region in the high-power image, px.
    pub roo: PxRect,
    /// Position in the home frame, when the region lies on a watched plane.
    pub position_m: Option<[f64; 3]>,
    /// For `taken`: the placement it undoes.
    pub placed_local_id: Option<u64>,
    /// JPEG of the region (placements only).
    pub crop_jpeg: Option<Vec<u8>>,
    /// JPEG of the whole high-power image (placements only).
    pub scene_jpeg: Option<Vec<u8>>,
    /// SIFT comparisons recognition made.
    pub sift_calls: usize,
    /// Time recognition took here, s.
    pub recognise_s: f64,
}

/// A user's word on a node's events, as constraints for Algorithm 2.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Feedback {
    /// Event `local_id` shows `tag`.
    Is {
        /// The node's event.
        local_id: u64,
        /// Its true tag.
        tag: String,
    },
    /// Event `local_id` does not show `tag`.
    IsNot {
        /// The node's event.
        local_id: u64,
        /// The wrong tag.
        tag: String,
    },
    /// Two events of this node show the same object.
    Same(u64, u64),
    /// Two events of this node show different objects.
    Different(u64, u64),
}

/// The high-power camera, woken on demand.
pub trait HighCamera {
    /// Takes one high-resolution image (8-bit BGR).
    fn capture(&mut self) -> Result<Frame>;
}

#[derive(Debug, Clone)]
struct Pending {
    det: Detection,
}

#[derive(Debug, Clone)]
struct Known {
    local_id: u64,
    tags: Vec<(String, f64)>,
    roo: PxRect,
    position_m: Option<[f64; 3]>,
}

/// A node's sensing.
pub struct Pipeline {
    params: PipelineParams,
    detector: StillDetector,
    batcher: WakeBatcher<Pending>,
    calib: Calibration,
    model: Option<Model>,
    sift: Sift,
    meter: EnergyMeter,
    next_local_id: u64,
    /// Detector id → what was reported of its placement.
    placed: HashMap<u64, Known>,
    /// Event → the model sample it added.
    samples: HashMap<u64, crate::cluster::SampleId>,
    last_low_ns: Option<u64>,
    wakes: u64,
    last_wake: Option<Reason>,
    low_px: Option<[u32; 2]>,
    /// Time the high-power part was awake that the next sampling intervals
    /// must not also charge as deep sleep, s.
    high_busy_s: f64,
}

impl std::fmt::Debug for Pipeline {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pipeline")
            .field("params", &self.params)
            .field("next_local_id", &self.next_local_id)
            .field("wakes", &self.wakes)
            .finish()
    }
}

impl Pipeline {
    /// A node's pipeline. `first_local_id` continues the node's numbering
    /// across restarts (local ids must never repeat).
    pub fn new(
        params: PipelineParams,
        calib: Calibration,
        model: Option<Model>,
        profile: PowerProfile,
        first_local_id: u64,
    ) -> Result<Self> {
        if !(1..=100).contains(&params.jpeg_quality) {
            return Err(bad_param(
                "jpeg_quality",
                format!("{} is not 1..100", params.jpeg_quality),
            ));
        }
        if !(params.feature_inset.is_finite() && (0.0..0.45).contains(&params.feature_inset)) {
            return Err(bad_param(
                "feature_inset",
                format!("{} is not in [0, 0.45)", params.feature_inset),
            ));
        }
        // WIRE.md: a crop is its region plus at most 32 px each side; the
        // gateway refuses to pass on anything larger (it could be a scene).
        if !(params.crop_margin_px.is_finite() && (0.0..=32.0).contains(&params.crop_margin_px)) {
            return Err(bad_param(
                "crop_margin_px",
                "must be from 0 to 32 px (WIRE.md: a crop's margin)",
            ));
        }
        if params.design == Design::SingleCamera {
            return Err(bad_param(
                "design",
                "a dual-camera node runs DutyCycled or AlwaysOn",
            ));
        }
        params
            .governor
            .validate()
            .map_err(|e| bad_param("governor", e.to_string()))?;
        let mut meter =
            EnergyMeter::new(profile).map_err(|e| bad_param("energy", e.to_string()))?;
        if let Some(b) = params.budget_mj {
            meter = meter
                .with_budget_mj(b)
                .map_err(|e| bad_param("budget_mj", e.to_string()))?;
        }
        Ok(Self {
            detector: StillDetector::new(params.detect, 1)?,
            batcher: WakeBatcher::new(params.wake).map_err(|e| bad_param("wake", e.to_string()))?,
            sift: Sift::new(params.sift)?,
            params,
            calib,
            model,
            meter,
            next_local_id: first_local_id.max(1),
            placed: HashMap::new(),
            samples: HashMap::new(),
            last_low_ns: None,
            wakes: 0,
            last_wake: None,
            low_px: None,
            high_busy_s: 0.0,
        })
    }

    /// Its settings.
    pub fn params(&self) -> &PipelineParams {
        &self.params
    }

    /// The calibration.
    pub fn calibration(&self) -> &Calibration {
        &self.calib
    }

    /// The cluster model, if the node recognises.
    pub fn model(&self) -> Option<&Model> {
        self.model.as_ref()
    }

    /// The detector's counters.
    pub fn detector(&self) -> &StillDetector {
        &self.detector
    }

    /// The next local id to be given.
    pub fn next_local_id(&self) -> u64 {
        self.next_local_id
    }

    /// Detections waiting for the high-power part.
    pub fn pending(&self) -> usize {
        self.batcher.pending()
    }

    /// Times the high-power part woke.
    pub fn wakes(&self) -> u64 {
        self.wakes
    }

    /// Why the high-power part last woke.
    pub fn last_wake(&self) -> Option<Reason> {
        self.last_wake
    }

    /// When the batcher's timeout next falls due, ns.
    pub fn next_deadline_ns(&self) -> Option<u64> {
        self.batcher.next_deadline_ns()
    }

    /// The energy spent so far.
    pub fn energy(&self) -> EnergyReport {
        self.meter.report()
    }

    /// TH_tag now: the model's, raised as the battery runs low.
    pub fn th_tag(&self) -> f64 {
        let base = self.model.as_ref().map_or(0.3, |m| m.params().th_tag);
        let governed = self.params.governor.th_tag(self.meter.remaining_fraction());
        base + (governed - self.params.governor.base).max(0.0)
    }

    /// Puts `model` (one the cloud trained, already checked) in place of
    /// the one it recognises with. The samples earlier events added belong
    /// to the old model: feedback on those events refines nothing now (it
    /// is refused, naming the event).
    pub fn replace_model(&mut self, model: Model) {
        self.model = Some(model);
        self.samples.clear();
    }

    /// Remembers that event `local_id` added model sample `sample` (after a
    /// restart, from the node's stored index).
    pub fn remember_sample(&mut self, local_id: u64, sample: crate::cluster::SampleId) {
        self.samples.insert(local_id, sample);
    }

    /// The model sample event `local_id` added, if any.
    pub fn sample_of(&self, local_id: u64) -> Option<crate::cluster::SampleId> {
        self.samples.get(&local_id).copied()
    }

    /// Charges one radio transmission of `bytes` (an event, a crop).
    pub fn charge_radio_tx(&mut self, bytes: usize) {
        self.meter.radio_tx(bytes as u64);
    }

    /// Feeds one low-power frame.
    pub fn feed_low(&mut self, low: &Mat, stamp_ns: u64) -> Result<()> {
        let dt_s = self
            .last_low_ns
            .map_or(0.0, |t| stamp_ns.saturating_sub(t) as f64 / 1e9);
        self.last_low_ns = Some(stamp_ns);
        if low.cols() > 0 && low.rows() > 0 {
            self.low_px = Some([low.cols() as u32, low.rows() as u32]);
        }
        self.charge_sampling(dt_s);
        for det in self.detector.feed(low, stamp_ns)? {
            self.batcher.push(Pending { det }, stamp_ns);
        }
        Ok(())
    }

    /// Counts a low-power frame that could not be used.
    pub fn skip_low(&mut self) {
        self.detector.skip();
    }

    fn charge_sampling(&mut self, dt_s: f64) {
        let p = *self.meter.profile();
        let detect_s = Workload::DISSERTATION_DETECT_S.min(dt_s);
        let rest = (dt_s - detect_s).max(0.0);
        let _ = self.meter.charge(State::MicazActive, detect_s);
        let _ = self.meter.charge(State::MicazSleep, rest);
        let _ = self.meter.charge(State::CyclopsActive, detect_s);
        match self.params.design {
            Design::AlwaysOn => {
                let _ = self.meter.charge(State::CyclopsIdle, rest);
            }
            _ => {
                if dt_s > 0.0 {
                    self.meter.transition(Transition::CyclopsWake);
                }
                let _ = self
                    .meter
                    .charge(State::CyclopsSleep, (rest - p.cyclops_wake_s).max(0.0));
            }
        }
        // The high-power part sleeps through the interval except while it
        // was awake (waking, capturing, recognising), charged when it woke.
        let asleep = (dt_s - self.high_busy_s).max(0.0);
        self.high_busy_s = (self.high_busy_s - dt_s).max(0.0);
        let _ = self.meter.charge(State::Imote2DeepSleep, asleep);
    }

    /// Wakes the high-power part if a batch is due at `now_ns`.
    pub fn poll(&mut self, now_ns: u64, cam: &mut dyn HighCamera) -> Result<Vec<Report>> {
        match self.batcher.poll(now_ns) {
            Some(w) => self.wake(w.items, w.reason, cam),
            None => Ok(Vec::new()),
        }
    }

    /// A query for a picture: wakes the high-power part at once and handles
    /// whatever is pending too.
    pub fn wake_for_query(&mut self, now_ns: u64, cam: &mut dyn HighCamera) -> Result<Vec<Report>> {
        let w = self.batcher.wake_for_query(now_ns);
        self.wake(w.items, w.reason, cam)
    }

    fn wake(
        &mut self,
        items: Vec<Pending>,
        reason: Reason,
        cam: &mut dyn HighCamera,
    ) -> Result<Vec<Report>> {
        self.wakes += 1;
        self.last_wake = Some(reason);
        let p = *self.meter.profile();
        self.meter.transition(Transition::Imote2Wake);
        let _ = self.meter.charge(State::Imote2Capture, p.imote2_capture_s);
        self.high_busy_s += p.imote2_wake_s + p.imote2_capture_s;
        if items.is_empty() {
            return Ok(Vec::new());
        }
        let needs_image = items
            .iter()
            .any(|i| matches!(i.det, Detection::Placed { .. }));
        let frame = if needs_image {
            Some(cam.capture()?)
        } else {
            None
        };
        let scene_jpeg = match &frame {
            Some(f) => Some(jpeg(&f.bgr, self.params.jpeg_quality)?),
            None => None,
        };
        let mut out = Vec::new();
        for item in items {
            match item.det {
                Detection::Placed {
                    id,
                    region,
                    stamp_ns,
                    ..
                } => {
                    let Some(frame) = &frame else { continue };
                    let r =
                        self.placed_report(id, &region, stamp_ns, &frame.bgr, scene_jpeg.clone())?;
                    out.push(r);
                }
                Detection::Taken { id, stamp_ns, .. } => {
                    let Some(known) = self.placed.remove(&id) else {
                        continue;
                    };
                    let local_id = self.take_local_id();
                    out.push(Report {
                        local_id,
                        placed: false,
                        stamp_ns,
                        tags: known.tags,
                        roo: known.roo,
                        position_m: known.position_m,
                        placed_local_id: Some(known.local_id),
                        crop_jpeg: None,
                        scene_jpeg: None,
                        sift_calls: 0,
                        recognise_s: 0.0,
                    });
                }
            }
        }
        Ok(out)
    }

    fn take_local_id(&mut self) -> u64 {
        let id = self.next_local_id;
        self.next_local_id += 1;
        id
    }

    /// Maps a low-power region into the high image, clipped to it.
    pub fn map_region(&self, low_region: &PxRect, high_w: i32, high_h: i32) -> Option<PxRect> {
        let m = self.calib.affine.map_rect(low_region);
        let r = m.to_cv_clipped(high_w, high_h)?;
        Some(PxRect {
            x: f64::from(r.x),
            y: f64::from(r.y),
            w: f64::from(r.width),
            h: f64::from(r.height),
        })
        .filter(|_| m.w > 0.0 && m.h > 0.0)
    }

    fn placed_report(
        &mut self,
        det_id: u64,
        low_region: &PxRect,
        stamp_ns: u64,
        high: &Mat,
        scene_jpeg: Option<Vec<u8>>,
    ) -> Result<Report> {
        if self.calib.high_px[0] == 0 {
            // No calibration file: the two parts are one camera (or two
            // aligned ones), mapped by the scaling between their sizes.
            let low = self
                .low_px
                .unwrap_or([high.cols() as u32, high.rows() as u32]);
            let hi = [high.cols() as u32, high.rows() as u32];
            self.calib.affine = crate::calib::Affine::scaling((low[0], low[1]), (hi[0], hi[1]));
            self.calib.low_px = low;
            self.calib.high_px = hi;
        }
        let roo = self
            .map_region(low_region, high.cols(), high.rows())
            .ok_or_else(|| {
                DualcamError::Fit(format!("region {low_region:?} maps outside the high image"))
            })?;
        let m = self.params.crop_margin_px;
        let with_margin = PxRect {
            x: roo.x - m,
            y: roo.y - m,
            w: roo.w + 2.0 * m,
            h: roo.h + 2.0 * m,
        };
        let crop_jpeg = jpeg(&crop(high, &with_margin)?, self.params.jpeg_quality)?;
        let started = Instant::now();
        let (tags, sift_calls, sample) = self.recognise(high, &roo, stamp_ns)?;
        let recognise_s = started.elapsed().as_secs_f64();
        // Charged as the iMote2 would take it, not as this host does.
        let _ = self
            .meter
            .charge(State::Imote2Recognise, Workload::DISSERTATION_RECOGNISE_S);
        let local_id = self.take_local_id();
        if let Some(s) = sample {
            self.samples.insert(local_id, s);
        }
        let position_m = self.calib.position_m(&roo);
        self.placed.insert(
            det_id,
            Known {
                local_id,
                tags: tags.clone(),
                roo,
                position_m,
            },
        );
        Ok(Report {
            local_id,
            placed: true,
            stamp_ns,
            tags,
            roo,
            position_m,
            placed_local_id: None,
            crop_jpeg: Some(crop_jpeg),
            scene_jpeg,
            sift_calls,
            recognise_s,
        })
    }

    /// Algorithm 1 on one region: its tags (at least one), the SIFT calls,
    /// and the sample it added to the model.
    #[allow(clippy::type_complexity)]
    fn recognise(
        &mut self,
        high: &Mat,
        roo: &PxRect,
        stamp_ns: u64,
    ) -> Result<(Vec<(String, f64)>, usize, Option<crate::cluster::SampleId>)> {
        let th_tag = self.th_tag();
        let Some(model) = self.model.as_mut() else {
            return Ok((vec![(UNKNOWN_TAG.to_string(), 1.0)], 0, None));
        };
        let (hist, desc) = region_features(
            &mut self.sift,
            high,
            roo,
            self.params.feature_inset,
            model.colour(),
            self.params.hue_mask,
        )?;
        let sift = &self.sift;
        let mut err = None;
        let rec = {
            let samples = model.samples();
            let mut matcher = |rep: crate::cluster::SampleId| -> u32 {
                let Some(s) = samples.iter().find(|s| s.id == rep) else {
                    return 0;
                };
                let Some(d) = &s.sift else { return 0 };
                match sift.match_count(&desc, d) {
                    Ok(n) => n,
                    Err(e) => {
                        err = Some(e);
                        0
                    }
                }
            };
            model
                .recognise(&hist, self.params.method, &mut matcher)
                .map_err(|e| bad_param("recognise", e.to_string()))?
        };
        if let Some(e) = err {
            return Err(e);
        }
        let (best, mut tags) = match &rec.outcome {
            Outcome::Recognised { best_cluster, tags } => (Some(*best_cluster), tags.clone()),
            _ => (None, Vec::new()),
        };
        // The battery governor may have raised TH_tag above the model's.
        tags.retain(|(_, s)| *s > th_tag);
        let sample = match best {
            Some(j) => {
                let id = model
                    .add_sample(hist, (desc.rows > 0).then_some(desc), stamp_ns, Some(j))
                    .map_err(|e| bad_param("model", e.to_string()))?;
                if let Some((rep, r)) = rec.soft_link {
                    let _ = model.add_soft(id, rep, r);
                }
                Some(id)
            }
            None => None,
        };
        if tags.is_empty() {
            tags.push((UNKNOWN_TAG.to_string(), 0.0));
        }
        Ok((tags, rec.sift_calls, sample))
    }

    /// Applies one piece of feedback; then Algorithm 2 if enough has
    /// gathered. Events the node does not know (forgotten, or from before
    /// it had a model) are an error naming them.
    pub fn apply_feedback(&mut self, fb: &Feedback) -> Result<Option<UpdateReport>> {
        let sample = |s: &Self, id: u64| {
            s.samples.get(&id).copied().ok_or_else(|| {
                bad_param(
                    "feedback",
                    format!("event {id} has no sample in this node's model"),
                )
            })
        };
        let min = self.params.update_min_constraints;
        let resolved = match fb {
            Feedback::Is { local_id, tag } | Feedback::IsNot { local_id, tag } => {
                (sample(self, *local_id)?, None, Some(tag.clone()))
            }
            Feedback::Same(a, b) | Feedback::Different(a, b) => {
                (sample(self, *a)?, Some(sample(self, *b)?), None)
            }
        };
        let Some(model) = self.model.as_mut() else {
            return Err(bad_param("feedback", "this node has no model to refine"));
        };
        let e = |e: crate::model::ModelError| bad_param("feedback", e.to_string());
        match (fb, resolved) {
            (Feedback::Is { .. }, (s, _, Some(tag))) => {
                model.add_label(s, &tag).map_err(e)?;
            }
            (Feedback::IsNot { .. }, (s, _, Some(tag))) => model.add_not(s, &tag).map_err(e)?,
            (Feedback::Same(..), (a, Some(b), _)) => model.add_must(a, b).map_err(e)?,
            (Feedback::Different(..), (a, Some(b), _)) => model.add_cannot(a, b).map_err(e)?,
            _ => return Err(bad_param("feedback", "inconsistent feedback")),
        }
        let report = model.update_if_due(min).map_err(e)?;
        if let Some(r) = &report {
            let gone: std::collections::HashSet<_> = r.forgotten.iter().copied().collect();
            self.samples.retain(|_, s| !gone.contains(s));
        }
        Ok(report)
    }

    /// The low-power frame for `high` when one source feeds both parts.
    pub fn downscale(high: &Mat, low_px: [u32; 2]) -> Result<Mat> {
        resized(high, low_px[0] as i32, low_px[1] as i32)
    }
}

#[cfg(test)]
mod tests;
