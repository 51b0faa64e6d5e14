//! `homeseek experiments retrieval`: tracking-based object retrieval with
//! five dual-camera nodes in LPR-1 (Xie 2015, section 4.6.5, Table 4.5 and
//! Figure 4.7).
//!
//! Five simulated dual-camera rigs watch the desks and the table of LPR-1,
//! two pairs of them with overlapping views. The five household objects are
//! picked up and put down at random; after every 20–25 placements the user
//! asks for each object resting in the room. Every node runs the real
//! sensing pipeline (still-object detection on the 128 × 128 low-power
//! frames, batched wakes, ROO mapping, Algorithm 1 on the 640 × 480 image)
//! and its events go to the real store core (merging, tag intersection,
//! retirement by `taken`). A query walks the store's answerable placements
//! carrying the tag newest first, sending one crop per candidate, until the
//! user accepts one (section 4.4.2). With feedback, the user's verdicts (and
//! now and then a label) go through the store to the reporting nodes as
//! constraints, and the nodes refine their clusters with Algorithm 2.
//!
//! The nodes' model is trained on 50 renders of the objects alone on the
//! surfaces, each described as a node describes a region
//! ([`region_features`]), in the colour `--colour` names: by default adapted
//! to the light by the surface around the object (in the camera's colour
//! the metal key ring's greys take the hue of whatever lights it, and it
//! goes untagged in most queries); `--colour camera` is the paper's
//! feature. The nodes' detector cleans its mask with a 1 px kernel
//! (`--morph-px`): mounted 1.8–2.7 m from their surfaces, the rigs see the
//! PDA's top a few px deep in their 128 × 128 frames, and the node's default
//! 3 px kernel erases it in about one query for it in five.
//!
//! The ground truth plays the user (does this crop show the queried object?)
//! and scores (is the accepted event the object's current placement?); it is
//! never shown to the pipelines or the store. Every configuration (TH_tag ×
//! feedback) runs its own pipelines and store on the same rendered frames.

use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;
use std::time::Instant;

use crate::error::{refuse, During, Error, Result};
use clap::Args;
use homeseek_dualcam::calib::{Affine, Calibration};
use homeseek_dualcam::energy::PowerProfile;
use homeseek_dualcam::features::{Colour, Sift, SiftParams};
use homeseek_dualcam::image::{bgr_from_rgb, PxRect};
use homeseek_dualcam::model::{LabelledSample, Model};
use homeseek_dualcam::pipeline::{
    region_features, Feedback as NodeFeedback, HighCamera, Pipeline, PipelineParams, Report,
};
use homeseek_dualcam::plane::{Mark, Plane, PlanePoints};
use homeseek_dualcam::recognise::RecogniseParams;
use homeseek_dualcam::source;
use homeseek_keyexprs::{EventKind, Feedback, Id, ObjectEvent, Sighting, Tag, Verdict};
use homeseek_search::camera::{self, View};
use homeseek_search::map::HomeMap;
use homeseek_sim::dualcam::{truth_box, DualCamRig, SimRoom};
use homeseek_sim::household::{household_objects, ObjectKind, OPENCV_SAMPLES};
use homeseek_sim::people::Walker;
use homeseek_sim::render::Scene;
use homeseek_store::{Core, MergeConfig, TimeWindow};
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::Serialize;

use crate::csv_out::CsvFile;

/// `homeseek experiments retrieval`
#[derive(Debug, Args)]
pub struct RetrievalArgs {
    /// Where to write the CSV files, the plots and summary.json.
    #[arg(long, default_value = "retrieval-out")]
    pub out: PathBuf,
    /// CI size: few queries and three TH_tag values.
    #[arg(long)]
    pub small: bool,
    /// Seed of the placements, the renders' noise and the user's labels.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Queries to make at least (default 200; 10 with --small).
    #[arg(long)]
    pub queries: Option<u32>,
    /// Home map.
    #[arg(long, default_value = "deploy/maps/lpr-1.toml")]
    pub map: PathBuf,
    /// Folder of the objects' photos (Debian's opencv-doc samples).
    #[arg(long, default_value = OPENCV_SAMPLES)]
    pub samples: PathBuf,
    /// TH_tag of Table 4.5.
    #[arg(long, default_value_t = 0.3)]
    pub th_tag: f64,
    /// Probability that the user, marking a crop invalid, also labels it
    /// with what it shows (with feedback only).
    #[arg(long, default_value_t = 0.3)]
    pub label_prob: f64,
    /// The colour the nodes' model is trained in and recognises with:
    /// `light_adapted` (to the surface around each object) or `camera`.
    #[arg(long, default_value = "light_adapted")]
    pub colour: Colour,
    /// The nodes' detector clean-up kernel, px (odd). These rigs see the
    /// PDA's top 2–3 px deep in their 128 × 128 frames, which the node's
    /// default of 3 px erases: an installer sets the kernel to the mount.
    #[arg(long, default_value_t = 1)]
    pub morph_px: i32,
}

/// Low-power sampling interval, s.
const SAMPLING_S: f64 = 2.0;
/// An object rests at least this long before it is picked up again, s.
const MIN_DWELL_S: f64 = 40.0;
/// No moves this long before a query round, s (the detector confirms the last
/// placements meanwhile).
const QUIET_S: f64 = 40.0;
/// Surfaces objects are put on (furniture names of the map).
const SURFACES: [&str; 3] = ["desk-1", "desk-2", "table"];
/// Objects stay this far apart, m (so their blobs never merge).
const MIN_GAP_M: f64 = 0.3;
/// Labelled training crops.
const TRAINING_CROPS: usize = 50;
/// UNIX time of simulated time 0, ns.
const EPOCH_NS: u64 = 1_700_000_000_000_000_000;
/// Table 4.5 of the dissertation.
const PAPER: [(&str, u32, u32, f64, f64); 2] = [
    ("without_feedback", 18, 20, 3.6, 22.5),
    ("with_feedback", 19, 20, 2.5, 15.6),
];

/// The five rigs: (name, eye, target, horizontal field of view in degrees).
/// n1 and n2 both watch desk-1, n4 and n5 both watch the table.
pub(crate) const RIGS: [(&str, [f64; 3], [f64; 3], f64); 5] = [
    ("n1", [1.75, 0.15, 2.2], [1.75, 1.375, 0.75], 60.0),
    ("n2", [0.15, 1.9, 2.2], [1.75, 1.375, 0.75], 58.0),
    ("n3", [4.75, 0.15, 2.2], [4.75, 1.375, 0.75], 60.0),
    ("n4", [5.4, 2.9, 2.3], [5.4, 4.45, 0.74], 60.0),
    ("n5", [6.7, 5.5, 2.2], [5.4, 4.45, 0.74], 60.0),
];

/// `summary.json` of the retrieval experiment.
#[derive(Debug, Serialize)]
pub struct Summary {
    pub experiment: &'static str,
    pub seed: u64,
    pub small: bool,
    pub map: String,
    pub th_tag: f64,
    pub label_prob: f64,
    /// The colour the nodes' model was trained in (`--colour`).
    pub colour: &'static str,
    /// The nodes' detector clean-up kernel (`--morph-px`), px.
    pub morph_px: i32,
    pub queries: usize,
    pub rounds: u32,
    pub placements: u64,
    pub simulated_s: f64,
    pub nodes: Vec<NodeSetup>,
    pub calibration_rms_px: Vec<f64>,
    pub surfaces: [&'static str; 3],
    /// The main configuration (`--th-tag`) without the user's marks.
    pub without_feedback: ConfigSummary,
    /// ... and with them.
    pub with_feedback: ConfigSummary,
    pub paper_table_4_5: PaperTable45,
    pub targets: Targets,
    /// Every configuration: the TH_tag sweep of Figure 4.7.
    pub sweep: Vec<ConfigSummary>,
    pub sensing: Sensing,
    pub wall_s: f64,
    pub timing: Timing,
    pub files: [&'static str; 6],
}

/// A rig: its node's name and pose.
#[derive(Debug, Serialize)]
pub struct NodeSetup {
    pub name: &'static str,
    pub eye_m: [f64; 3],
    pub target_m: [f64; 3],
    pub hfov_deg: f64,
}

/// One configuration's retrievals.
#[derive(Debug, Serialize)]
pub struct ConfigSummary {
    pub th_tag: f64,
    pub feedback: bool,
    pub queries: usize,
    pub correct: usize,
    pub rate: f64,
    pub accepted: usize,
    pub no_candidate_accepted: usize,
    pub accepted_an_older_placement: usize,
    /// Why the failed retrievals failed, and how often.
    pub failures: BTreeMap<&'static str, u32>,
    pub crops_per_query: f64,
    pub crops_per_correct_query: f64,
    pub crop_kb_per_query: f64,
    pub events: u64,
    pub store_events: usize,
    pub store_merges: u64,
    pub feedback_sent: u64,
    pub feedback_refused: u64,
    pub constraints_applied: u64,
    pub algorithm2_updates: u64,
}

/// Table 4.5 of the dissertation.
#[derive(Debug, Serialize)]
pub struct PaperTable45 {
    pub without_feedback: PaperRow,
    pub with_feedback: PaperRow,
}

/// One row of Table 4.5.
#[derive(Debug, Serialize)]
pub struct PaperRow {
    pub correct: u32,
    pub total: u32,
    pub crops_per_query: f64,
    pub kb: f64,
}

/// The dissertation's targets for retrieval with feedback, checked.
#[derive(Debug, Serialize)]
pub struct Targets {
    pub with_feedback_rate_min: f64,
    pub with_feedback_crops_per_query_max: f64,
    pub rate_met: bool,
    pub crops_met: bool,
}

/// What the sensing did.
#[derive(Debug, Serialize)]
pub struct Sensing {
    pub low_renders: u64,
    pub high_renders: u64,
    pub walkers: u64,
    pub unplaceable_puts: u64,
    /// The first configuration's detectors, one per node.
    pub detector_per_node: Vec<DetectorSummary>,
}

/// One node's detector counters.
#[derive(Debug, Clone, Serialize)]
pub struct DetectorSummary {
    pub frames: u64,
    pub placed: u64,
    pub taken: u64,
    pub transient_tracks: u64,
    pub wakes: u64,
}

/// Where the wall time went, s (measured on the machine).
#[derive(Debug, Clone, Serialize)]
pub struct Timing {
    pub setup_and_training_s: f64,
    pub low_render_s: f64,
    pub sensing_s: f64,
}

fn stamp_ns(t_s: f64) -> u64 {
    EPOCH_NS + (t_s * 1e9).round() as u64
}

/// Where an object can rest: a surface's top.
#[derive(Debug, Clone)]
struct Surface {
    name: String,
    lo: [f64; 2],
    hi: [f64; 2],
    z_m: f64,
}

/// One object's state in the simulation.
#[derive(Debug, Clone, Copy)]
enum Held {
    /// On a surface: its room id (one per placement), since when, where.
    Resting {
        pid: u64,
        since_s: f64,
        at: [f64; 2],
    },
    /// Carried; put down at this time.
    InHand { put_at_s: f64 },
}

/// What the ground truth says a node's crop shows.
#[derive(Debug, Clone)]
struct CropTruth {
    bytes: usize,
    /// The placement (room id) and tag of the object the crop shows.
    shows: Option<(u64, usize)>,
}

/// One configuration: its TH_tag, whether feedback flows, its nodes' pipelines and its store.
struct Config {
    th_tag: f64,
    feedback: bool,
    pipelines: Vec<Pipeline>,
    core: Core,
    crops: HashMap<(usize, u64), CropTruth>,
    results: Vec<QueryResult>,
    feedback_sent: u64,
    feedback_refused: u64,
    constraints_applied: u64,
    updates: u64,
    events: u64,
}

#[derive(Debug, Clone)]
struct QueryResult {
    round: u32,
    t_s: f64,
    kind: usize,
    candidates: usize,
    crops: u32,
    crop_bytes: usize,
    accepted: bool,
    correct: bool,
    /// Why a retrieval failed, or "" when it did not.
    failure: &'static str,
}

/// The high-power camera of one node at one instant: renders on the first
/// capture and shares that frame with every configuration's pipeline.
struct LazyCam<'a> {
    room: &'a mut SimRoom,
    view: View,
    t_s: f64,
    cache: &'a mut Option<camera::Frame>,
}

impl HighCamera for LazyCam<'_> {
    fn capture(&mut self) -> homeseek_dualcam::Result<source::Frame> {
        let (room, view, t_s) = (&mut *self.room, &self.view, self.t_s);
        let f = self
            .cache
            .get_or_insert_with(|| room.render_view(view, t_s));
        Ok(source::Frame {
            bgr: bgr_from_rgb(f.width, f.height, &f.rgb)?,
            stamp_ns: stamp_ns(self.t_s),
        })
    }
}

fn rect(b: [f64; 4]) -> PxRect {
    PxRect {
        x: b[0],
        y: b[1],
        w: b[2],
        h: b[3],
    }
}

/// Whether `b` lies inside a `w × h` image with `m` px to spare.
fn inside(b: [f64; 4], w: u32, h: u32, m: f64) -> bool {
    b[0] > m && b[1] > m && b[0] + b[2] < f64::from(w) - m && b[1] + b[3] < f64::from(h) - m
}

/// A point seen by both cameras: (low px, high px).
type PxPair = ((f64, f64), (f64, f64));

/// The low → high mapping of a rig, fitted (least squares, per axis) from
/// points of its watched surfaces projected into both cameras: the
/// simulator's stand-in for the deployment-time SIFT calibration.
fn fit_rig_affine(rig: &DualCamRig, surfaces: &[Surface]) -> Result<(Affine, f64)> {
    let (lv, hv) = (rig.low_view(), rig.high_view());
    let mut pairs = Vec::new();
    for s in surfaces {
        for i in 0..=8 {
            for j in 0..=8 {
                let x = s.lo[0] + (s.hi[0] - s.lo[0]) * f64::from(i) / 8.0;
                let y = s.lo[1] + (s.hi[1] - s.lo[1]) * f64::from(j) / 8.0;
                let p = [x, y, s.z_m + 0.03];
                if let (Some(l), Some(h)) = (lv.project(p), hv.project(p)) {
                    let in_low = l.0 >= 0.0
                        && l.1 >= 0.0
                        && l.0 < f64::from(rig.low_px[0])
                        && l.1 < f64::from(rig.low_px[1]);
                    if in_low {
                        pairs.push((l, h));
                    }
                }
            }
        }
    }
    if pairs.len() < 6 {
        refuse!(
            "rig {} sees too little of the surfaces to calibrate",
            rig.name
        );
    }
    let fit = |get: &dyn Fn(&PxPair) -> (f64, f64)| {
        let n = pairs.len() as f64;
        let (mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0);
        for p in &pairs {
            let (a, b) = get(p);
            sx += a;
            sy += b;
            sxx += a * a;
            sxy += a * b;
        }
        let k = (n * sxy - sx * sy) / (n * sxx - sx * sx);
        (k, (sy - k * sx) / n)
    };
    let (kx, tx) = fit(&|p| (p.0 .0, p.1 .0));
    let (ky, ty) = fit(&|p| (p.0 .1, p.1 .1));
    let affine = Affine {
        tx_px: tx,
        ty_px: ty,
        sx: kx,
        sy: ky,
        theta_rad: 0.0,
    };
    let rms = (pairs
        .iter()
        .map(|(l, h)| {
            let m = affine.map(l.0, l.1);
            (m.0 - h.0).powi(2) + (m.1 - h.1).powi(2)
        })
        .sum::<f64>()
        / pairs.len() as f64)
        .sqrt();
    Ok((affine, rms))
}

/// A rig's calibration: the fitted mapping and a plane for each surface it
/// sees (marked at the surface's corners).
fn calibrate(rig: &DualCamRig, surfaces: &[Surface]) -> Result<(Calibration, f64)> {
    let (affine, rms) = fit_rig_affine(rig, surfaces)?;
    let hv = rig.high_view();
    let mut planes = Vec::new();
    for s in surfaces {
        let corners = [
            [s.lo[0], s.lo[1]],
            [s.hi[0], s.lo[1]],
            [s.hi[0], s.hi[1]],
            [s.lo[0], s.hi[1]],
        ];
        let marks: Option<Vec<Mark>> = corners
            .iter()
            .map(|c| {
                hv.project([c[0], c[1], s.z_m]).map(|(u, v)| Mark {
                    image_px: [u, v],
                    home_m: *c,
                })
            })
            .collect();
        let Some(marks) = marks else { continue };
        let seen = marks.iter().any(|m| {
            m.image_px[0] >= 0.0
                && m.image_px[1] >= 0.0
                && m.image_px[0] < f64::from(rig.high_px[0])
                && m.image_px[1] < f64::from(rig.high_px[1])
        });
        if !seen {
            continue;
        }
        if let Ok(p) = Plane::fit(PlanePoints {
            name: s.name.clone(),
            z_m: s.z_m,
            marks,
        }) {
            planes.push(p);
        }
    }
    Ok((
        Calibration {
            low_px: rig.low_px,
            high_px: rig.high_px,
            affine,
            fit: None,
            planes,
        },
        rms,
    ))
}

/// Picks a free spot for `kind` on a surface, seen whole by at least one
/// rig's low-power camera.
fn pick_spot(
    rng: &mut Xoshiro256PlusPlus,
    kind: &ObjectKind,
    surfaces: &[Surface],
    rigs: &[DualCamRig],
    taken: &[[f64; 2]],
) -> Option<([f64; 3], f64)> {
    for _ in 0..200 {
        let s = &surfaces[(rng.next_u64() % surfaces.len() as u64) as usize];
        let m = 0.14;
        let x = s.lo[0] + m + rng.random::<f64>() * (s.hi[0] - s.lo[0] - 2.0 * m);
        let y = s.lo[1] + m + rng.random::<f64>() * (s.hi[1] - s.lo[1] - 2.0 * m);
        if taken
            .iter()
            .any(|t| ((t[0] - x).powi(2) + (t[1] - y).powi(2)).sqrt() < MIN_GAP_M)
        {
            continue;
        }
        let yaw = rng.random::<f64>() * std::f64::consts::PI;
        let o = kind.placed([x, y, s.z_m], yaw);
        let seen = rigs.iter().any(|r| {
            let (lv, hv) = (r.low_view(), r.high_view());
            truth_box(&lv, &o).is_some_and(|b| inside(b, r.low_px[0], r.low_px[1], 3.0))
                && truth_box(&hv, &o).is_some_and(|b| inside(b, r.high_px[0], r.high_px[1], 8.0))
        });
        if seen {
            return Some(([x, y, s.z_m], yaw));
        }
    }
    None
}

/// The nodes' settings: the defaults, with the detector's kernel of
/// `--morph-px` (refused by name when it is not one).
fn node_params(a: &RetrievalArgs) -> Result<PipelineParams> {
    let mut node = PipelineParams::default();
    node.detect.morph_px = a.morph_px;
    if let Err(e) = node.detect.validate() {
        refuse!("--morph-px {}: {e}", a.morph_px);
    }
    Ok(node)
}

/// Trains the recognition model from labelled crops rendered as the nodes
/// see them: each object alone on a surface, in varied poses.
fn train_model(
    a: &RetrievalArgs,
    map: &HomeMap,
    kinds: &[ObjectKind],
    surfaces: &[Surface],
    rigs: &[DualCamRig],
    node: &PipelineParams,
) -> Result<Model> {
    let (seed, th_tag, colour) = (a.seed, a.th_tag, a.colour);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x7EA1);
    let mut room = SimRoom::new(Scene::new(map), seed ^ 0x51);
    let mut sift = Sift::new(SiftParams::default())?;
    let mut labelled = Vec::new();
    let mut tries = 0;
    while labelled.len() < TRAINING_CROPS {
        tries += 1;
        if tries > TRAINING_CROPS * 20 {
            refuse!("could not render {TRAINING_CROPS} training crops");
        }
        let k = labelled.len() % kinds.len();
        let Some((base, yaw)) = pick_spot(&mut rng, &kinds[k], surfaces, rigs, &[]) else {
            continue;
        };
        let o = kinds[k].placed(base, yaw);
        // A rig that sees it whole.
        let Some((rig, b)) = rigs.iter().find_map(|r| {
            truth_box(&r.high_view(), &o)
                .filter(|b| inside(*b, r.high_px[0], r.high_px[1], 8.0))
                .map(|b| (r, b))
        }) else {
            continue;
        };
        let id = room.put(o.clone());
        let f = room.render_view(&rig.high_view(), 0.0);
        room.take(id);
        let bgr = bgr_from_rgb(f.width, f.height, &f.rgb)?;
        // The features a node takes of that region.
        let (hist, desc) = region_features(
            &mut sift,
            &bgr,
            &rect(b),
            node.feature_inset,
            colour,
            node.hue_mask,
        )?;
        labelled.push(LabelledSample {
            tag: kinds[k].tag.to_string(),
            hist,
            sift: (desc.rows > 0).then_some(desc),
            stamp_ns: 0,
        });
    }
    let (model, report) = Model::train_in(
        colour,
        labelled,
        None,
        seed,
        RecogniseParams {
            th_tag,
            ..RecogniseParams::default()
        },
    )
    .during(|| "training".into())?;
    if !report.missing_tags.is_empty() {
        eprintln!(
            "retrieval: the trained clusters carry no tag for {:?}",
            report.missing_tags
        );
    }
    Ok(model)
}

fn event_of(node: &Id, r: &Report) -> Option<ObjectEvent> {
    homeseek_dualcam_node::report_event(node, r).0
}

/// Which object (placement id, kind) a region of node `n`'s high image shows.
fn shows(truth: &[(u64, usize, [f64; 4])], roo: &PxRect) -> Option<(u64, usize)> {
    let (cx, cy) = roo.centre();
    let mut best: Option<(f64, u64, usize)> = None;
    for &(pid, k, b) in truth {
        let r = rect(b);
        let centre_in = cx >= r.x && cx <= r.x + r.w && cy >= r.y && cy <= r.y + r.h;
        let score = r.iou(roo) + if centre_in { 1.0 } else { 0.0 };
        if (centre_in || r.iou(roo) > 0.1) && best.is_none_or(|bb| score > bb.0) {
            best = Some((score, pid, k));
        }
    }
    best.map(|(_, p, k)| (p, k))
}

impl Config {
    fn handle(
        &mut self,
        n: usize,
        node: &Id,
        reports: Vec<Report>,
        truth: &[(u64, usize, [f64; 4])],
    ) {
        for r in reports {
            if r.placed {
                self.crops.insert(
                    (n, r.local_id),
                    CropTruth {
                        bytes: r.crop_jpeg.as_ref().map_or(0, Vec::len),
                        shows: shows(truth, &r.roo),
                    },
                );
            }
            if let Some(e) = event_of(node, &r) {
                self.core.apply_event(&e, r.stamp_ns);
                self.events += 1;
            }
        }
    }

    /// The user's word on one event, through the store to its nodes.
    #[allow(clippy::too_many_arguments)]
    fn feedback(
        &mut self,
        node_ids: &[Id],
        tag: &Tag,
        event_id: u64,
        sighting: Sighting,
        verdict: Verdict,
        label: Option<Tag>,
        stamp: u64,
    ) {
        let fb = Feedback {
            event_id,
            sighting,
            verdict,
            label: label.clone(),
            other_event_id: None,
            other_sighting: None,
            stamp_ns: Some(stamp),
        };
        let resolved = match self.core.resolve_feedback(tag, fb, stamp) {
            Ok(r) => r,
            Err(_) => {
                self.feedback_refused += 1;
                return;
            }
        };
        self.feedback_sent += 1;
        self.core.apply_feedback(&resolved);
        for (node, ef) in &resolved.forwards {
            let Some(n) = node_ids.iter().position(|i| i == node) else {
                continue;
            };
            for &l in &ef.local_ids {
                let item = match (ef.verdict, &ef.label) {
                    (Verdict::Valid, _) => NodeFeedback::Is {
                        local_id: l,
                        tag: ef.tag.as_str().into(),
                    },
                    (Verdict::Invalid, _) => NodeFeedback::IsNot {
                        local_id: l,
                        tag: ef.tag.as_str().into(),
                    },
                    (Verdict::Label, Some(lab)) => NodeFeedback::Is {
                        local_id: l,
                        tag: lab.as_str().into(),
                    },
                    _ => continue,
                };
                match self.pipelines[n].apply_feedback(&item) {
                    Ok(Some(_)) => {
                        self.constraints_applied += 1;
                        self.updates += 1;
                    }
                    Ok(None) => self.constraints_applied += 1,
                    // The node forgot the sample (or never had one).
                    Err(_) => self.feedback_refused += 1,
                }
            }
        }
    }

    /// Section 4.4.2: newest answerable placement carrying the tag first, one
    /// crop each, until the user accepts one or none are left.
    #[allow(clippy::too_many_arguments)]
    fn retrieve(
        &mut self,
        node_ids: &[Id],
        kinds: &[ObjectKind],
        k: usize,
        current_pid: u64,
        t_s: f64,
        round: u32,
        label_prob: f64,
        rng_seed: u64,
    ) -> Result<()> {
        let tag = Tag::new(kinds[k].tag)?;
        let candidates: Vec<(u64, Sighting)> =
            match self
                .core
                .history(&tag, TimeWindow::default(), usize::MAX, false)
            {
                Ok((gs, _)) => gs
                    .into_iter()
                    .filter(|g| g.kind == EventKind::Placed && g.retired_ns.is_none())
                    .filter_map(|g| {
                        g.members.first().map(|m| {
                            (
                                g.id,
                                Sighting {
                                    node: m.node.clone(),
                                    local_id: m.local_id,
                                },
                            )
                        })
                    })
                    .collect(),
                Err(_) => Vec::new(),
            };
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(rng_seed);
        let mut res = QueryResult {
            round,
            t_s,
            kind: k,
            candidates: candidates.len(),
            crops: 0,
            crop_bytes: 0,
            accepted: false,
            correct: false,
            failure: "",
        };
        let stamp = stamp_ns(t_s);
        for (event_id, sighting) in candidates {
            let n = node_ids
                .iter()
                .position(|i| *i == sighting.node)
                .during(|| "a sighting from an unknown node".into())?;
            let truth = self.crops.get(&(n, sighting.local_id)).cloned();
            res.crops += 1;
            res.crop_bytes += truth.as_ref().map_or(0, |c| c.bytes);
            let shown = truth.and_then(|c| c.shows);
            let label_draw = rng.random::<f64>();
            if shown.is_some_and(|(_, kk)| kk == k) {
                res.accepted = true;
                res.correct = shown.is_some_and(|(pid, _)| pid == current_pid);
                if self.feedback {
                    self.feedback(
                        node_ids,
                        &tag,
                        event_id,
                        sighting,
                        Verdict::Valid,
                        None,
                        stamp,
                    );
                }
                break;
            }
            if self.feedback {
                self.feedback(
                    node_ids,
                    &tag,
                    event_id,
                    sighting.clone(),
                    Verdict::Invalid,
                    None,
                    stamp,
                );
                if let Some((_, kk)) = shown {
                    if label_draw < label_prob {
                        let label = Tag::new(kinds[kk].tag)?;
                        self.feedback(
                            node_ids,
                            &tag,
                            event_id,
                            sighting,
                            Verdict::Label,
                            Some(label),
                            stamp,
                        );
                    }
                }
            }
        }
        if !res.correct {
            res.failure = self.diagnose(node_ids, &tag, current_pid);
        }
        self.results.push(res);
        Ok(())
    }

    /// Why the object's current placement was not retrieved: never
    /// detected by any node, detected but not tagged with its tag, tagged
    /// but retired (a wrong `taken`), or offered after an older placement
    /// the user accepted.
    fn diagnose(&self, node_ids: &[Id], tag: &Tag, pid: u64) -> &'static str {
        let sightings: Vec<(usize, u64)> = self
            .crops
            .iter()
            .filter(|(_, c)| c.shows.is_some_and(|(p, _)| p == pid))
            .map(|(k, _)| *k)
            .collect();
        if sightings.is_empty() {
            return "not_detected";
        }
        let events: Vec<&homeseek_store::Global> = sightings
            .iter()
            .filter_map(|(n, l)| {
                let s = Sighting {
                    node: node_ids[*n].clone(),
                    local_id: *l,
                };
                self.core.event_of(&s).and_then(|id| self.core.event(id))
            })
            .collect();
        if events.is_empty() {
            return "not_reported";
        }
        if !events.iter().any(|g| g.answer_tags().any(|t| t == tag)) {
            return "not_tagged";
        }
        if events
            .iter()
            .all(|g| g.retired_ns.is_some() || g.invalid().contains(tag))
        {
            return "retired_or_invalid";
        }
        "older_accepted_first"
    }

    fn correct(&self) -> usize {
        self.results.iter().filter(|r| r.correct).count()
    }

    fn crops_per_query(&self) -> f64 {
        let n = self.results.len().max(1) as f64;
        self.results.iter().map(|r| f64::from(r.crops)).sum::<f64>() / n
    }

    fn kb_per_query(&self) -> f64 {
        let n = self.results.len().max(1) as f64;
        self.results
            .iter()
            .map(|r| r.crop_bytes as f64)
            .sum::<f64>()
            / n
            / 1024.0
    }

    fn summary(&self) -> ConfigSummary {
        let total = self.results.len();
        let crops_correct: Vec<f64> = self
            .results
            .iter()
            .filter(|r| r.correct)
            .map(|r| f64::from(r.crops))
            .collect();
        let mut failures = BTreeMap::new();
        for r in self.results.iter().filter(|r| !r.correct) {
            *failures.entry(r.failure).or_insert(0u32) += 1;
        }
        ConfigSummary {
            th_tag: self.th_tag,
            feedback: self.feedback,
            queries: total,
            correct: self.correct(),
            rate: self.correct() as f64 / total.max(1) as f64,
            accepted: self.results.iter().filter(|r| r.accepted).count(),
            no_candidate_accepted: self.results.iter().filter(|r| !r.accepted).count(),
            accepted_an_older_placement: self
                .results
                .iter()
                .filter(|r| r.accepted && !r.correct)
                .count(),
            failures,
            crops_per_query: self.crops_per_query(),
            crops_per_correct_query: crops_correct.iter().sum::<f64>()
                / crops_correct.len().max(1) as f64,
            crop_kb_per_query: self.kb_per_query(),
            events: self.events,
            store_events: self.core.event_count(),
            store_merges: self.core.merge_count(),
            feedback_sent: self.feedback_sent,
            feedback_refused: self.feedback_refused,
            constraints_applied: self.constraints_applied,
            algorithm2_updates: self.updates,
        }
    }
}

/// Runs the experiment.
pub fn run(a: &RetrievalArgs) -> Result<()> {
    let started = Instant::now();
    let want_queries = a.queries.unwrap_or(if a.small { 10 } else { 200 });
    if want_queries == 0 {
        refuse!("--queries must be at least 1");
    }
    if !(a.th_tag.is_finite() && a.th_tag >= 0.0) {
        refuse!("--th-tag {} must be finite and ≥ 0", a.th_tag);
    }
    if !(0.0..=1.0).contains(&a.label_prob) {
        refuse!("--label-prob {} must be in 0..1", a.label_prob);
    }
    let node = node_params(a)?;
    std::fs::create_dir_all(&a.out).during(|| format!("creating {}", a.out.display()))?;
    let map = HomeMap::load(&a.map).during(|| format!("map {}", a.map.display()))?;
    let kinds = household_objects(&a.samples)?;
    let surfaces = surfaces_of(&map)?;
    let rigs: Vec<DualCamRig> = RIGS
        .iter()
        .map(|(n, e, t, fov)| DualCamRig::new(n, *e, *t, fov.to_radians()))
        .collect();
    let node_ids: Vec<Id> = rigs
        .iter()
        .map(|r| Id::new(&r.name))
        .collect::<Result<_, _>>()?;
    let mut calibs = Vec::new();
    let mut calib_rms = Vec::new();
    for r in &rigs {
        let (c, rms) = calibrate(r, &surfaces)?;
        calibs.push(c);
        calib_rms.push(rms);
    }
    let ths = th_tags(a);
    let base_model = train_model(a, &map, &kinds, &surfaces, &rigs, &node)?;
    let mut configs = configs(&base_model, &ths, &calibs, &node)?;

    let mut sim = Sim::new(&map, kinds.len(), a.seed);
    let bar = ProgressBar::new(u64::from(want_queries));
    bar.set_style(
        ProgressStyle::with_template("{bar:40} {pos}/{len} queries {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    let training_s = started.elapsed().as_secs_f64();
    let world = World {
        kinds: &kinds,
        surfaces: &surfaces,
        rigs: &rigs,
        node_ids: &node_ids,
    };
    while sim.queries < want_queries {
        sim.happenings(&world);
        let query_now = sim.quiet_from.is_some_and(|q| sim.t_s - q >= QUIET_S);
        sim.sense(&world, &mut configs, query_now)?;
        if query_now {
            sim.query_round(a, &world, &mut configs, &bar)?;
        }
        sim.t_s += SAMPLING_S;
    }
    bar.finish_and_clear();
    let detector = configs
        .first()
        .map(|c| {
            c.pipelines
                .iter()
                .map(|p| {
                    let s = p.detector().stats();
                    DetectorSummary {
                        frames: s.frames,
                        placed: s.placed,
                        taken: s.taken,
                        transient_tracks: s.transient_tracks,
                        wakes: p.wakes(),
                    }
                })
                .collect()
        })
        .unwrap_or_default();
    write_outputs(
        a,
        &configs,
        &kinds,
        &Stats {
            sim_s: sim.t_s,
            placements: sim.placements,
            rounds: sim.round,
            low_renders: sim.low_renders,
            high_renders: sim.high_renders,
            walkers: sim.walkers,
            unplaceable: sim.unplaceable,
            calib_rms,
            wall_s: started.elapsed().as_secs_f64(),
            timing: Timing {
                setup_and_training_s: training_s,
                low_render_s: sim.render_s,
                sensing_s: sim.sense_s,
            },
            detector,
        },
    )
}

/// The surfaces objects are put on, from the map's furniture.
fn surfaces_of(map: &HomeMap) -> Result<Vec<Surface>> {
    SURFACES
        .iter()
        .map(|name| {
            map.furniture
                .iter()
                .find(|f| f.name == *name)
                .map(|f| Surface {
                    name: f.name.clone(),
                    lo: [f.x_m, f.y_m],
                    hi: [f.x_m + f.w_m, f.y_m + f.d_m],
                    z_m: f.height_m,
                })
                .during(|| format!("the map has no `{name}`"))
        })
        .collect()
}

/// The TH_tag values swept, with `--th-tag` among them.
fn th_tags(a: &RetrievalArgs) -> Vec<f64> {
    let mut ths: Vec<f64> = if a.small {
        vec![0.1, 0.3, 0.5]
    } else {
        (1..=7).map(|i| f64::from(i) / 10.0).collect()
    };
    if !ths.iter().any(|t| (t - a.th_tag).abs() < 1e-9) {
        ths.push(a.th_tag);
        ths.sort_by(f64::total_cmp);
    }
    ths
}

/// One configuration per feedback mode (without, then with) and TH_tag:
/// every node's pipeline with the trained model at that TH_tag, and a store.
fn configs(
    base_model: &Model,
    ths: &[f64],
    calibs: &[Calibration],
    node: &PipelineParams,
) -> Result<Vec<Config>> {
    let mut configs = Vec::new();
    for feedback in [false, true] {
        for &th in ths {
            let mut model = base_model.clone();
            model
                .set_params(RecogniseParams {
                    th_tag: th,
                    ..*base_model.params()
                })
                .map_err(|e| Error::Library(Box::new(e)))?;
            let pipelines = calibs
                .iter()
                .map(|c| {
                    Pipeline::new(
                        *node,
                        c.clone(),
                        Some(model.clone()),
                        PowerProfile::dissertation(),
                        1,
                    )
                })
                .collect::<homeseek_dualcam::Result<Vec<_>>>()?;
            configs.push(Config {
                th_tag: th,
                feedback,
                pipelines,
                core: Core::new(MergeConfig::default()),
                crops: HashMap::new(),
                results: Vec::new(),
                feedback_sent: 0,
                feedback_refused: 0,
                constraints_applied: 0,
                updates: 0,
                events: 0,
            });
        }
    }
    Ok(configs)
}

/// What the simulation does not change: the objects, where they go, the
/// rigs and their nodes' names.
struct World<'a> {
    kinds: &'a [ObjectKind],
    surfaces: &'a [Surface],
    rigs: &'a [DualCamRig],
    node_ids: &'a [Id],
}

/// The simulated room, its people and its schedule, and what was counted.
struct Sim {
    room: SimRoom,
    rng: Xoshiro256PlusPlus,
    held: Vec<Held>,
    t_s: f64,
    next_move_s: f64,
    next_walker_s: f64,
    placements: u64,
    since_query: u32,
    query_after: u32,
    quiet_from: Option<f64>,
    round: u32,
    queries: u32,
    low_renders: u64,
    high_renders: u64,
    walkers: u64,
    unplaceable: u64,
    render_s: f64,
    sense_s: f64,
}

impl Sim {
    fn new(map: &HomeMap, objects: usize, seed: u64) -> Self {
        let room = SimRoom::new(Scene::new(map), seed);
        let mut rng =
            Xoshiro256PlusPlus::seed_from_u64(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0x5EED);
        let held: Vec<Held> = (0..objects)
            .map(|i| Held::InHand {
                put_at_s: 10.0 + 6.0 * i as f64,
            })
            .collect();
        let next_walker_s = 60.0 + rng.random::<f64>() * 120.0;
        let query_after = 20 + (rng.next_u64() % 6) as u32;
        Self {
            room,
            rng,
            held,
            t_s: 0.0,
            next_move_s: 40.0,
            next_walker_s,
            placements: 0,
            since_query: 0,
            query_after,
            quiet_from: None,
            round: 0,
            queries: 0,
            low_renders: 0,
            high_renders: 0,
            walkers: 0,
            unplaceable: 0,
            render_s: 0.0,
            sense_s: 0.0,
        }
    }

    /// Scheduled happenings: objects put down when due, one picked up now
    /// and then (until a query is due), people walking through.
    fn happenings(&mut self, w: &World) {
        let (kinds, t_s) = (w.kinds, self.t_s);
        for (k, kind) in kinds.iter().enumerate() {
            if let Held::InHand { put_at_s } = self.held[k] {
                if put_at_s <= t_s {
                    let taken: Vec<[f64; 2]> = self
                        .held
                        .iter()
                        .filter_map(|h| match h {
                            Held::Resting { at, .. } => Some(*at),
                            Held::InHand { .. } => None,
                        })
                        .collect();
                    match pick_spot(&mut self.rng, kind, w.surfaces, w.rigs, &taken) {
                        Some((base, yaw)) => {
                            let pid = self.room.put(kind.placed(base, yaw));
                            self.held[k] = Held::Resting {
                                pid,
                                since_s: t_s,
                                at: [base[0], base[1]],
                            };
                            self.placements += 1;
                            self.since_query += 1;
                        }
                        None => {
                            self.unplaceable += 1;
                            self.held[k] = Held::InHand {
                                put_at_s: t_s + SAMPLING_S,
                            };
                        }
                    }
                }
            }
        }
        let all_resting = self.held.iter().all(|h| matches!(h, Held::Resting { .. }));
        if self.since_query >= self.query_after && self.quiet_from.is_none() && all_resting {
            self.quiet_from = Some(t_s);
        }
        if self.quiet_from.is_none()
            && self.since_query < self.query_after
            && t_s >= self.next_move_s
        {
            let movable: Vec<usize> = (0..kinds.len())
                .filter(|&k| {
                    matches!(self.held[k], Held::Resting { since_s, .. } if t_s - since_s >= MIN_DWELL_S)
                })
                .collect();
            if !movable.is_empty() {
                let k = movable[(self.rng.next_u64() % movable.len() as u64) as usize];
                if let Held::Resting { pid, .. } = self.held[k] {
                    self.room.take(pid);
                }
                self.held[k] = Held::InHand {
                    put_at_s: t_s + 4.0 + 8.0 * self.rng.random::<f64>(),
                };
                self.next_move_s = t_s + 6.0 + 8.0 * self.rng.random::<f64>();
            }
        }
        if t_s >= self.next_walker_s {
            let y = [2.3, 3.4, 5.3][(self.rng.next_u64() % 3) as usize];
            let (x0, x1) = if self.rng.random::<f64>() < 0.5 {
                (0.8, 8.0)
            } else {
                (8.0, 0.8)
            };
            if let Ok(walker) = Walker::new(vec![[x0, y], [x1, y]], self.rng.next_u64())
                .and_then(|w| w.with_start(t_s))
            {
                self.room.walk(walker);
                self.walkers += 1;
            }
            self.next_walker_s = t_s + 120.0 + self.rng.random::<f64>() * 240.0;
        }
    }

    /// Sensing: every node's low-power frame, to every configuration (a
    /// query round wakes every node first: what is pending is recognised
    /// and reported before the store is asked).
    fn sense(&mut self, w: &World, configs: &mut [Config], query_now: bool) -> Result<()> {
        let t_s = self.t_s;
        let stamp = stamp_ns(t_s);
        for (n, rig) in w.rigs.iter().enumerate() {
            let t0 = Instant::now();
            let low = self.room.render_view(&rig.low_view(), t_s);
            self.low_renders += 1;
            self.render_s += t0.elapsed().as_secs_f64();
            let low = bgr_from_rgb(low.width, low.height, &low.rgb)?;
            let mut cache: Option<camera::Frame> = None;
            let mut per_config = Vec::with_capacity(configs.len());
            for c in configs.iter_mut() {
                let p = &mut c.pipelines[n];
                if p.feed_low(&low, stamp).is_err() {
                    p.skip_low();
                }
                let mut cam = LazyCam {
                    room: &mut self.room,
                    view: rig.high_view(),
                    t_s,
                    cache: &mut cache,
                };
                let reports = if query_now {
                    p.wake_for_query(stamp, &mut cam)
                } else {
                    p.poll(stamp, &mut cam)
                };
                per_config.push(reports.unwrap_or_default());
            }
            if cache.is_some() {
                self.high_renders += 1;
            }
            self.sense_s += t0.elapsed().as_secs_f64();
            let hv = rig.high_view();
            let truth: Vec<(u64, usize, [f64; 4])> = self
                .room
                .objects()
                .iter()
                .filter_map(|(pid, o)| {
                    let k = w.kinds.iter().position(|kk| kk.tag == o.class)?;
                    truth_box(&hv, o).map(|b| (*pid, k, b))
                })
                .collect();
            for (c, reports) in configs.iter_mut().zip(per_config) {
                c.handle(n, &w.node_ids[n], reports, &truth);
            }
        }
        Ok(())
    }

    /// A query round: every resting object looked for in every
    /// configuration, then a fresh quiet period is awaited.
    fn query_round(
        &mut self,
        a: &RetrievalArgs,
        w: &World,
        configs: &mut [Config],
        bar: &ProgressBar,
    ) -> Result<()> {
        let t_s = self.t_s;
        self.round += 1;
        for (k, h) in self.held.iter().enumerate() {
            let Held::Resting { pid, .. } = *h else {
                continue;
            };
            let seed = a.seed ^ (u64::from(self.queries) << 8) ^ 0xFEED;
            for c in configs.iter_mut() {
                c.retrieve(
                    w.node_ids,
                    w.kinds,
                    k,
                    pid,
                    t_s,
                    self.round,
                    a.label_prob,
                    seed,
                )?;
            }
            self.queries += 1;
            bar.inc(1);
        }
        let main = configs
            .iter()
            .filter(|c| (c.th_tag - a.th_tag).abs() < 1e-9)
            .map(|c| format!("{}/{}", c.correct(), c.results.len()))
            .collect::<Vec<_>>()
            .join(" vs ");
        bar.set_message(format!("t {:.0} s, at TH_tag {}: {main}", t_s, a.th_tag));
        self.quiet_from = None;
        self.since_query = 0;
        self.query_after = 20 + (self.rng.next_u64() % 6) as u32;
        self.next_move_s = t_s + SAMPLING_S;
        Ok(())
    }
}

struct Stats {
    sim_s: f64,
    placements: u64,
    rounds: u32,
    low_renders: u64,
    high_renders: u64,
    walkers: u64,
    unplaceable: u64,
    calib_rms: Vec<f64>,
    wall_s: f64,
    timing: Timing,
    detector: Vec<DetectorSummary>,
}

fn write_outputs(
    a: &RetrievalArgs,
    configs: &[Config],
    kinds: &[ObjectKind],
    s: &Stats,
) -> Result<()> {
    let out = &a.out;
    // Every query of every configuration.
    let mut q = CsvFile::create(
        &out.join("queries.csv"),
        &[
            "th_tag",
            "feedback",
            "round",
            "query",
            "t_s",
            "tag",
            "candidates",
            "crops",
            "crop_bytes",
            "accepted",
            "correct",
            "failure",
        ],
    )?;
    for c in configs {
        for (i, r) in c.results.iter().enumerate() {
            q.row([
                format!("{:.2}", c.th_tag),
                c.feedback.to_string(),
                r.round.to_string(),
                (i + 1).to_string(),
                format!("{:.0}", r.t_s),
                kinds[r.kind].tag.to_string(),
                r.candidates.to_string(),
                r.crops.to_string(),
                r.crop_bytes.to_string(),
                r.accepted.to_string(),
                r.correct.to_string(),
                r.failure.to_string(),
            ])?;
        }
    }
    q.finish()?;
    // The sweep (Figure 4.7) and Table 4.5.
    let mut sweep = CsvFile::create(
        &out.join("sweep.csv"),
        &[
            "th_tag",
            "feedback",
            "queries",
            "correct",
            "rate",
            "crops_per_query",
            "crop_kb_per_query",
        ],
    )?;
    for c in configs {
        sweep.row([
            format!("{:.2}", c.th_tag),
            c.feedback.to_string(),
            c.results.len().to_string(),
            c.correct().to_string(),
            format!("{:.4}", c.correct() as f64 / c.results.len().max(1) as f64),
            format!("{:.3}", c.crops_per_query()),
            format!("{:.2}", c.kb_per_query()),
        ])?;
    }
    sweep.finish()?;
    let main = |fb: bool| {
        configs
            .iter()
            .find(|c| c.feedback == fb && (c.th_tag - a.th_tag).abs() < 1e-9)
            .during(|| "the main configuration is missing".into())
    };
    let (without, with) = (main(false)?, main(true)?);
    let mut table = CsvFile::create(
        &out.join("table_4_5.csv"),
        &[
            "mode",
            "correct",
            "total",
            "rate",
            "crops_per_query",
            "crop_kb_per_query",
            "paper_correct",
            "paper_total",
            "paper_crops_per_query",
            "paper_kb",
        ],
    )?;
    for ((name, pc, pt, pr, pkb), c) in PAPER.iter().zip([without, with]) {
        table.row([
            name.to_string(),
            c.correct().to_string(),
            c.results.len().to_string(),
            format!("{:.4}", c.correct() as f64 / c.results.len().max(1) as f64),
            format!("{:.3}", c.crops_per_query()),
            format!("{:.2}", c.kb_per_query()),
            pc.to_string(),
            pt.to_string(),
            pr.to_string(),
            pkb.to_string(),
        ])?;
    }
    table.finish()?;

    // Plots: Figure 4.7 (a) and (b), and the running rate.
    let series = |fb: bool, f: &dyn Fn(&Config) -> f64| -> Vec<(f64, f64)> {
        configs
            .iter()
            .filter(|c| c.feedback == fb)
            .map(|c| (c.th_tag, f(c)))
            .collect()
    };
    let rate = |c: &Config| c.correct() as f64 / c.results.len().max(1) as f64;
    crate::plot::line_plot_range(
        &out.join("sweep_rate.png"),
        "Figure 4.7a: retrieval rate against TH_tag",
        "TH_tag",
        "rate",
        &[
            crate::plot::Series {
                name: "no user marks",
                rgb: [200, 40, 40],
                points: series(false, &rate),
            },
            crate::plot::Series {
                name: "user marks",
                rgb: [30, 80, 200],
                points: series(true, &rate),
            },
        ],
        1.0,
        Some(0.95),
    )?;
    let crops = |c: &Config| c.crops_per_query();
    let y_max = configs
        .iter()
        .map(Config::crops_per_query)
        .fold(1.0f64, f64::max)
        .mul_add(1.2, 0.0)
        .max(3.0);
    crate::plot::line_plot_range(
        &out.join("sweep_crops.png"),
        "Figure 4.7b: crops shown per query against TH_tag",
        "TH_tag",
        "crops",
        &[
            crate::plot::Series {
                name: "no user marks",
                rgb: [200, 40, 40],
                points: series(false, &crops),
            },
            crate::plot::Series {
                name: "user marks",
                rgb: [30, 80, 200],
                points: series(true, &crops),
            },
        ],
        y_max,
        Some(2.5),
    )?;
    // Running retrieval rate over the queries at the main TH_tag.
    let running = |c: &Config| -> Vec<(f64, f64)> {
        let mut ok = 0usize;
        c.results
            .iter()
            .enumerate()
            .map(|(i, r)| {
                ok += usize::from(r.correct);
                ((i + 1) as f64, ok as f64 / (i + 1) as f64)
            })
            .collect()
    };
    crate::plot::line_plot_range(
        &out.join("running_rate.png"),
        &format!("Running retrieval rate at TH_tag {}", a.th_tag),
        "lookups",
        "rate so far",
        &[
            crate::plot::Series {
                name: "no user marks",
                rgb: [200, 40, 40],
                points: running(without),
            },
            crate::plot::Series {
                name: "user marks",
                rgb: [30, 80, 200],
                points: running(with),
            },
        ],
        1.0,
        Some(0.95),
    )?;

    let with_rate = rate(with);
    let paper_row =
        |(_, correct, total, crops_per_query, kb): (&str, u32, u32, f64, f64)| PaperRow {
            correct,
            total,
            crops_per_query,
            kb,
        };
    let summary = Summary {
        experiment: "retrieval",
        seed: a.seed,
        small: a.small,
        map: a.map.display().to_string(),
        th_tag: a.th_tag,
        label_prob: a.label_prob,
        colour: a.colour.name(),
        morph_px: a.morph_px,
        queries: with.results.len(),
        rounds: s.rounds,
        placements: s.placements,
        simulated_s: s.sim_s,
        nodes: RIGS
            .iter()
            .map(|&(name, eye_m, target_m, hfov_deg)| NodeSetup {
                name,
                eye_m,
                target_m,
                hfov_deg,
            })
            .collect(),
        calibration_rms_px: s.calib_rms.clone(),
        surfaces: SURFACES,
        without_feedback: without.summary(),
        with_feedback: with.summary(),
        paper_table_4_5: PaperTable45 {
            without_feedback: paper_row(PAPER[0]),
            with_feedback: paper_row(PAPER[1]),
        },
        targets: Targets {
            with_feedback_rate_min: 0.95,
            with_feedback_crops_per_query_max: 2.5,
            rate_met: with_rate >= 0.95,
            crops_met: with.crops_per_query() <= 2.5,
        },
        sweep: configs.iter().map(Config::summary).collect(),
        sensing: Sensing {
            low_renders: s.low_renders,
            high_renders: s.high_renders,
            walkers: s.walkers,
            unplaceable_puts: s.unplaceable,
            detector_per_node: s.detector.clone(),
        },
        wall_s: s.wall_s,
        timing: s.timing.clone(),
        files: [
            "queries.csv",
            "sweep.csv",
            "table_4_5.csv",
            "sweep_rate.png",
            "sweep_crops.png",
            "running_rate.png",
        ],
    };
    crate::summary::write(&out.join("summary.json"), &summary)?;
    println!(
        "retrieval: {} queries in {} rounds over {} placements ({:.0} s simulated, {:.0} s wall)",
        with.results.len(),
        s.rounds,
        s.placements,
        s.sim_s,
        s.wall_s
    );
    for ((name, pc, pt, pr, pkb), c) in PAPER.iter().zip([without, with]) {
        println!(
            "  {name} at TH_tag {}: {}/{} correct ({:.1} %), {:.2} crops ({:.1} KB) per query   [paper {pc}/{pt}, {pr} ({pkb} KB)]",
            a.th_tag,
            c.correct(),
            c.results.len(),
            100.0 * rate(c),
            c.crops_per_query(),
            c.kb_per_query()
        );
    }
    println!("  TH_tag sweep (Figure 4.7): th, rate/crops without | with feedback");
    for c in configs.iter().filter(|c| !c.feedback) {
        if let Some(w) = configs
            .iter()
            .find(|d| d.feedback && (d.th_tag - c.th_tag).abs() < 1e-9)
        {
            println!(
                "    {:.1}: {:.3} / {:.2} | {:.3} / {:.2}",
                c.th_tag,
                rate(c),
                c.crops_per_query(),
                rate(w),
                w.crops_per_query()
            );
        }
    }
    println!("  wrote {}", out.display());
    Ok(())
}
