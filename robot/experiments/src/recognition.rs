//! `homeseek experiments recognition`: Tables 4.3 and 4.4 of Xie (2015),
//! section 4.6.3–4.6.4, on rendered data.
//!
//! The five objects of section 4.6.3 (book, cup, key ring, PDA, TV remote,
//! photo-textured on every face; cup and TV remote share an orange hue) are
//! put down on the table of LPR-1 in seeded places and turns, as the paper's
//! samples were, and shot by the 640 × 480 high-power cameras of the two
//! dual-camera nodes that watch that table ([`RIGS`]); the crop around each
//! object's true box, with a detector's error on each edge, is one sample.
//! The crops' sizes and keypoints are reported (`crops`), and so are the
//! sizes the five retrieval rigs of LPR-1 would crop from their own
//! distances (`deployed_rigs`): a crop too small for SIFT is a fact of a
//! rig, and the summary says how many there were. The three ceiling
//! lights carry different tints (warm, neutral, cool, as mixed bulbs do):
//! the training set (50) and FIXED-ILLUM (100) are lit by all three,
//! VARY-ILLUM and VARY-ILLUM-1 (100 each) with one of them off, which shifts
//! the hues the objects show.
//!
//! Table 4.3: rate and latency of colour only, SIFT only (the clusters'
//! representatives, as the cascade uses; every match verified by a RANSAC
//! homography) and the cascade (Algorithm 1). Colour comes two ways: as the
//! camera gave it (`colour`, `cascade_raw`: the paper's, and the baseline
//! the data is made as hard for as the paper's), and adapted to the light
//! by the surface around the object ([`light_adapted`](homeseek_dualcam::features::light_adapted): `colour_adapted`,
//! and `cascade`, the recogniser). Under VARY-ILLUM almost no camera colour
//! clears T_R, so the unadapted cascade consults SIFT on nearly every
//! sample; adapted, it consults it where colour is truly in doubt.
//! Latency is the wall time of feature extraction and recognition of one
//! region, single-threaded; the cascade extracts SIFT descriptors only when
//! it consults SIFT. A sample is correct only when its best tag is its own;
//! a discard is an error.
//!
//! Table 4.4: the VARY-ILLUM samples join each model (camera colour, adapted
//! colour) with its cascade's SIFT
//! soft links and at most 20 user labels (on the wrongly recognised samples
//! first, then the least confident), Algorithm 2 runs, and VARY-ILLUM-1 is
//! recognised with and without that refinement. Two rigs see every
//! VARY-ILLUM-1 object from different sides: their recognitions are fused
//! by summed similarity per tag and by the proxy's tag intersection.
//!
//! The cloud tier (`summary.json`'s `cloud`, [`offload`]): the cloud's
//! recogniser holds the home's labelled history (the training set and
//! FIXED-ILLUM) and may answer each VARY-ILLUM sample instead of the node's
//! cascade: never, always, or as the escalation policy decides.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::error::{refuse, During, Result};
use clap::Args;
use homeseek_dualcam::cluster::SampleId;
use homeseek_dualcam::features::{Colour, HueMask, Sift, SiftParams};

use homeseek_dualcam::image::{bgr_from_rgb, crop, PxRect};
use homeseek_dualcam::model::{Descriptors, LabelledSample, Model};
use homeseek_dualcam::recognise::{Method, Outcome, RecogniseParams, Recognition};
use homeseek_search::camera::View;
use homeseek_search::map::{Furniture, FurnitureKind, HomeMap};
use homeseek_sim::dualcam::truth_box;
use homeseek_sim::household::{household_objects, ObjectKind, OPENCV_SAMPLES};
use homeseek_sim::render::Scene;
use indicatif::{ProgressBar, ProgressStyle};
use opencv::core::Mat;
use rand::{Rng, RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::Serialize;

use crate::csv_out::CsvFile;

pub mod offload;

/// The region's hue histogram in `colour`; the region's outer ring is the
/// surface around the object that [`Colour::LightAdapted`] adapts to.
fn hist(colour: Colour, region: &Mat) -> Result<Vec<f32>> {
    Ok(colour.histogram(region, region, HUE_MASK)?)
}

/// A model trained on each colour.
#[derive(Clone)]
struct Models {
    raw: Model,
    adapted: Model,
}

impl Models {
    fn of(&self, c: Colour) -> &Model {
        match c {
            Colour::Camera => &self.raw,
            Colour::LightAdapted => &self.adapted,
        }
    }
}

/// `homeseek experiments recognition`
#[derive(Debug, Args)]
pub struct RecognitionArgs {
    /// Where to write samples.csv and summary.json.
    #[arg(long, default_value = "recognition-out")]
    pub out: PathBuf,
    /// A CI-sized run (fewer samples of every set).
    #[arg(long)]
    pub small: bool,
    /// Seed of places, poses, cameras and noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The folder of the objects' photos (Debian's opencv-doc sample data).
    #[arg(long, default_value = OPENCV_SAMPLES)]
    pub photos: PathBuf,
    /// Home map.
    #[arg(long, default_value = "deploy/maps/lpr-1.toml")]
    pub map: PathBuf,
}

/// Tints of the three ceiling lights of LPR-1 (west, middle, east): a warm
/// bulb, a neutral one and a cool one.
const LIGHT_TINTS: [[f64; 3]; 3] = [[1.0, 0.7, 0.45], [0.8, 0.8, 0.78], [0.5, 0.7, 1.0]];
/// The light switched off for VARY-ILLUM and VARY-ILLUM-1 (the warm one).
const LIGHT_OFF: usize = 0;
/// Sensor noise of the high-power camera, 0–255 levels.
const NOISE_SIGMA: f64 = 9.0;
/// Margin around an object's true box when cropping, px.
const CROP_MARGIN_PX: f64 = 8.0;
/// Most error of each edge of the cropped region, px either way.
const CROP_JITTER_PX: f64 = 14.0;
/// The two dual-camera nodes over LPR-1's table (on the shelf and the
/// wall beside it), as the paper's node watched its table: name, the
/// high-power camera's eye and what it looks at (metres), and its
/// horizontal field of view (degrees). Both see the whole table top.
pub const RIGS: [(&str, [f64; 3], [f64; 3], f64); 2] = [
    ("table-south", [5.4, 3.75, 1.95], [5.4, 4.45, 0.74], 50.0),
    ("table-east", [6.25, 4.45, 1.95], [5.4, 4.45, 0.74], 50.0),
];
/// Hue mask of the histograms.
const HUE_MASK: HueMask = HueMask {
    min_saturation: 70,
    min_value: 40,
};
/// SIFT as the node runs it.
const SIFT_PARAMS: SiftParams = SiftParams {
    max_features: 300,
    ratio: 0.75,
    min_side_px: 96,
    ransac_px: 4.0,
    min_inliers: 6,
};
/// The shorter side below which a crop is reported as too small for SIFT
/// (the keypoints on either side of it are reported beside it).
const SIFT_FLOOR_PX: f64 = 40.0;
/// Clusters of the model (one per object).
const K: usize = 5;
/// Most user labels for Table 4.4.
const MAX_USER_LABELS: usize = 20;

/// One top a thing can be put down on.
#[derive(Debug, Clone, Copy)]
struct Surface {
    lo: [f64; 2],
    hi: [f64; 2],
    z: f64,
}

impl Surface {
    /// The top of `f`, inset so objects stand well on it.
    fn of(f: &Furniture) -> Self {
        const INSET_M: f64 = 0.15;
        Self {
            lo: [f.x_m + INSET_M, f.y_m + INSET_M],
            hi: [f.x_m + f.w_m - INSET_M, f.y_m + f.d_m - INSET_M],
            z: f.height_m,
        }
    }
}

/// The tables of `map` (the paper's samples were all put down on one
/// table), inset so objects stand well on them.
fn surfaces(map: &HomeMap) -> Vec<Surface> {
    map.furniture
        .iter()
        .filter(|f| f.kind == FurnitureKind::Table)
        .map(Surface::of)
        .collect()
}

/// The scene of `map` with tinted lights, `off` switched off.
fn lit_scene(map: &HomeMap, off: Option<usize>) -> Scene {
    let mut s = Scene::new(map);
    for (i, t) in LIGHT_TINTS.iter().enumerate() {
        s.set_light_tint(i, *t);
    }
    if let Some(i) = off {
        s.set_light(i, false);
    }
    s.noise_sigma = NOISE_SIGMA;
    s
}

/// From `eye` to the nearest and the farthest corner of `tops`, m.
fn distances_m(eye: [f64; 3], tops: &[Surface]) -> [f64; 2] {
    let mut out = [f64::INFINITY, 0.0f64];
    for t in tops {
        for x in [t.lo[0], t.hi[0]] {
            for y in [t.lo[1], t.hi[1]] {
                let d =
                    ((eye[0] - x).powi(2) + (eye[1] - y).powi(2) + (eye[2] - t.z).powi(2)).sqrt();
                out = [out[0].min(d), out[1].max(d)];
            }
        }
    }
    out
}

fn between(rng: &mut Xoshiro256PlusPlus, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.random::<f64>()
}

/// One sample: which object, and its crop from each view.
struct Shot {
    truth: usize,
    crops: Vec<Mat>,
}

/// A set of samples under one lighting.
struct SampleSet {
    name: &'static str,
    shots: Vec<Shot>,
}

/// Renders one object somewhere on a surface and crops it from `views`
/// rigs ([`RIGS`], the first drawn at random); `None` when a drawn place
/// does not show it whole in each.
fn shoot(
    scene: &mut Scene,
    tops: &[Surface],
    kind: &ObjectKind,
    views: usize,
    rng: &mut Xoshiro256PlusPlus,
) -> Result<Option<Vec<Mat>>> {
    let top = tops[(rng.next_u64() % tops.len() as u64) as usize];
    let base = [
        between(rng, top.lo[0], top.hi[0]),
        between(rng, top.lo[1], top.hi[1]),
        top.z,
    ];
    let object = kind.placed(base, between(rng, 0.0, std::f64::consts::TAU));
    scene.clear_objects();
    scene.place(object.clone());
    let centre = [base[0], base[1], base[2] + kind.size_m[2]];
    let first = (rng.next_u64() % RIGS.len() as u64) as usize;
    let mut crops = Vec::with_capacity(views);
    for v in 0..views {
        let (_, eye, target, hfov_deg) = RIGS[(first + v) % RIGS.len()];
        let view = View::looking_at(eye, target, hfov_deg.to_radians(), 640, 480);
        let Some(b) = truth_box(&view, &object) else {
            return Ok(None);
        };
        // Whole in the frame, and big enough to be a region of object.
        let inside = b[0] > 1.0 && b[1] > 1.0 && b[0] + b[2] < 639.0 && b[1] + b[3] < 479.0;
        if !inside || b[2] < 16.0 || b[3] < 16.0 {
            return Ok(None);
        }
        let frame = scene.render(&view, rng);
        // Nothing in the way: the depth at the top's centre is the object's.
        let Some((u, px_v)) = view.project(centre) else {
            return Ok(None);
        };
        let (u, px_v) = (u as usize, px_v as usize);
        let d = frame.depth_m[px_v.min(479) * 640 + u.min(639)] as f64;
        let want = ((eye[0] - centre[0]).powi(2)
            + (eye[1] - centre[1]).powi(2)
            + (eye[2] - centre[2]).powi(2))
        .sqrt();
        if (d - want).abs() > 0.05 {
            return Ok(None);
        }
        let bgr = bgr_from_rgb(frame.width, frame.height, &frame.rgb)?;
        // A detector's region is never the true box: each edge is off by
        // up to CROP_JITTER_PX either way (cutting the object or taking in
        // more of the table).
        let mut e = [0.0; 4];
        for x in &mut e {
            *x = CROP_MARGIN_PX + between(rng, -CROP_JITTER_PX, CROP_JITTER_PX);
        }
        crops.push(crop(
            &bgr,
            &PxRect {
                x: b[0] - e[0],
                y: b[1] - e[1],
                w: (b[2] + e[0] + e[2]).max(8.0),
                h: (b[3] + e[1] + e[3]).max(8.0),
            },
        )?);
    }
    Ok(Some(crops))
}

/// `n` samples, the objects in turn in a seeded order, lit with `off` off.
#[allow(clippy::too_many_arguments)]
fn make_set(
    name: &'static str,
    map: &HomeMap,
    kinds: &[ObjectKind],
    n: usize,
    off: Option<usize>,
    views: usize,
    seed: u64,
    bar: &ProgressBar,
) -> Result<SampleSet> {
    let mut scene = lit_scene(map, off);
    let tops = surfaces(map);
    if tops.is_empty() {
        refuse!("{} has no desk or table to put objects on", map.name);
    }
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut order: Vec<usize> = (0..n).map(|i| i % kinds.len()).collect();
    for i in (1..order.len()).rev() {
        let j = (rng.next_u64() % (i as u64 + 1)) as usize;
        order.swap(i, j);
    }
    let mut shots = Vec::with_capacity(n);
    for truth in order {
        let mut tries = 0;
        let crops = loop {
            tries += 1;
            if tries > 200 {
                refuse!("could not find a view of {} in 200 tries", kinds[truth].tag);
            }
            if let Some(c) = shoot(&mut scene, &tops, &kinds[truth], views, &mut rng)? {
                break c;
            }
        };
        shots.push(Shot { truth, crops });
        bar.inc(1);
    }
    Ok(SampleSet { name, shots })
}

/// One recognition with its timing.
struct Timed {
    rec: Recognition,
    latency_s: f64,
    /// The region's descriptors, when the method extracted them.
    desc: Option<Descriptors>,
}

/// Feature extraction and recognition of one region, timed: the histogram
/// always, SIFT descriptors only once the recogniser first asks for a match.
fn recognise_timed(
    models: &Models,
    sift: &mut Sift,
    region: &Mat,
    method: Method,
    colour: Colour,
) -> Result<Timed> {
    let model = models.of(colour);
    let started = Instant::now();
    let hist = hist(colour, region)?;
    let mut desc: Option<Descriptors> = None;
    let mut err = None;
    let rec = {
        let mut matcher = |rep: SampleId| -> u32 {
            if desc.is_none() {
                match sift.describe(region) {
                    Ok(d) => desc = Some(d),
                    Err(e) => {
                        err = Some(e);
                        return 0;
                    }
                }
            }
            let (Some(d), Some(other)) = (
                desc.as_ref(),
                model.sample(rep).and_then(|s| s.sift.as_ref()),
            ) else {
                return 0;
            };
            match sift.match_count(d, other) {
                Ok(n) => n,
                Err(e) => {
                    err = Some(e);
                    0
                }
            }
        };
        model.recognise(&hist, method, &mut matcher)?
    };
    let latency_s = started.elapsed().as_secs_f64();
    if let Some(e) = err {
        return Err(e.into());
    }
    Ok(Timed {
        rec,
        latency_s,
        desc,
    })
}

/// Highest similarity per tag of one recognition (`R + α R_SIFT`); empty
/// for a discard.
fn tag_scores(model: &Model, rec: &Recognition) -> BTreeMap<String, f64> {
    let mut out = BTreeMap::new();
    if !matches!(rec.outcome, Outcome::Recognised { .. }) {
        return out;
    }
    let alpha = model.params().alpha;
    for (j, c) in model.clusters().iter().enumerate() {
        let s = rec.memberships.get(j).copied().unwrap_or(0.0)
            + alpha * rec.r_sift.get(j).copied().unwrap_or(0.0);
        let e = out.entry(c.tag.clone()).or_insert(f64::NEG_INFINITY);
        *e = e.max(s);
    }
    out
}

/// The tags a recognition reports (over TH_tag).
fn reported_tags(rec: &Recognition) -> Vec<String> {
    match &rec.outcome {
        Outcome::Recognised { tags, .. } => tags.iter().map(|(t, _)| t.clone()).collect(),
        _ => Vec::new(),
    }
}

/// `summary.json` of the recognition experiment.
#[derive(Debug, Serialize)]
pub struct Summary {
    pub seed: u64,
    pub small: bool,
    pub map: String,
    /// The objects' tags.
    pub objects: Vec<&'static str>,
    /// Samples per set.
    pub sets: Sets,
    pub setup: Setup,
    /// The sizes and keypoints of the crops recognised.
    pub crops: CropReport,
    /// What the five retrieval rigs of LPR-1 would crop from their mounts.
    pub deployed_rigs: Vec<DeployedRig>,
    pub table_4_3: Table43,
    pub table_4_4: Table44,
    pub two_views: TwoViewsBoth,
    /// The cloud tier's recognition offload on VARY-ILLUM: never, always,
    /// and as the escalation policy decides.
    pub cloud: offload::CloudReport,
    /// Whether each of the dissertation's claims holds in this run.
    pub targets: Targets,
    /// The dissertation's numbers.
    pub paper: Paper,
}

/// Samples per set.
#[derive(Debug, Serialize)]
pub struct Sets {
    pub train: usize,
    pub fixed_illum: usize,
    pub vary_illum: usize,
    pub vary_illum_1: usize,
}

/// How the samples were made and recognised.
#[derive(Debug, Serialize)]
pub struct Setup {
    pub light_tints: [[f64; 3]; 3],
    pub light_off: String,
    pub noise_sigma: f64,
    pub crop_margin_px: f64,
    pub crop_jitter_px: f64,
    /// The high-power cameras the samples were shot with.
    pub rigs: Vec<RigSetup>,
    pub sift: SiftParams,
    /// Light adaptation of `colour_adapted` and `cascade`: the level the
    /// surround is brought to, and the surround ring's width, px.
    pub adapted_level: f64,
    pub surround_px: i32,
    pub hue_mask: HueMaskSetup,
    pub k: usize,
    pub recognize: RecogniseParams,
    pub max_user_labels: usize,
}

/// Percentiles of one measure (linear between ranks).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct Spread {
    pub min: f64,
    pub p10: f64,
    pub p50: f64,
    pub p90: f64,
    pub max: f64,
}

impl Spread {
    fn of(mut v: Vec<f64>) -> Self {
        v.sort_by(f64::total_cmp);
        let at = |q: f64| -> f64 {
            if v.is_empty() {
                return f64::NAN;
            }
            let x = q * (v.len() - 1) as f64;
            let (lo, hi) = (x.floor() as usize, x.ceil() as usize);
            v[lo] + (v[hi] - v[lo]) * (x - lo as f64)
        };
        Self {
            min: at(0.0),
            p10: at(0.1),
            p50: at(0.5),
            p90: at(0.9),
            max: at(1.0),
        }
    }
}

/// The crops of every set and view, as the recogniser got them.
#[derive(Debug, Serialize)]
pub struct CropReport {
    pub crops: usize,
    pub short_side_px: Spread,
    pub long_side_px: Spread,
    /// SIFT keypoints found on a crop (after upscaling to `min_side_px`).
    pub keypoints: Spread,
    /// Crops with fewer keypoints than a verified match needs
    /// (`sift.min_inliers`): no representative can be matched to them.
    pub too_few_keypoints: usize,
    /// Crops whose shorter side is under [`SIFT_FLOOR_PX`], and the median
    /// keypoints of those and of the others.
    pub under_floor: usize,
    pub keypoints_under_floor_p50: f64,
    pub keypoints_over_floor_p50: f64,
    pub floor_px: f64,
    pub by_object: BTreeMap<&'static str, ObjectCrops>,
}

/// One object's crops.
#[derive(Debug, Serialize)]
pub struct ObjectCrops {
    pub crops: usize,
    pub short_side_px: Spread,
    pub keypoints: Spread,
    pub too_few_keypoints: usize,
}

/// What one retrieval rig crops of each object on the surface it watches:
/// its true boxes at a grid of places and three turns, whole in frame.
#[derive(Debug, Serialize)]
pub struct DeployedRig {
    pub name: &'static str,
    pub surface: String,
    pub distance_m: [f64; 2],
    /// Shorter side of each object's box, px.
    pub short_side_px: BTreeMap<&'static str, Spread>,
    /// Of the boxes, those under [`SIFT_FLOOR_PX`].
    pub under_floor: usize,
    pub boxes: usize,
}

/// A camera the samples were shot with.
#[derive(Debug, Serialize)]
pub struct RigSetup {
    pub name: &'static str,
    pub eye_m: [f64; 3],
    pub target_m: [f64; 3],
    pub hfov_deg: f64,
    /// From the eye to the table top's nearest and farthest corners, m.
    pub distance_m: [f64; 2],
}

/// The hue mask's thresholds.
#[derive(Debug, Serialize)]
pub struct HueMaskSetup {
    pub min_saturation: u8,
    pub min_value: u8,
}

/// One method's results on one set.
#[derive(Debug, Serialize)]
pub struct MethodScore {
    pub rate: f64,
    pub correct: usize,
    pub total: usize,
    pub latency_ms: f64,
    /// Of the samples, those the method ran SIFT on.
    pub sift_fraction: f64,
    pub discarded: usize,
}

/// Method name ([`METHODS`]: `colour`, `sift`, `cascade_raw`,
/// `colour_adapted`, `cascade`) → its score.
pub type Table = BTreeMap<&'static str, MethodScore>;

/// Table 4.3: every method under fixed and varying illumination.
#[derive(Debug, Serialize)]
pub struct Table43 {
    pub fixed_illum: Table,
    pub vary_illum: Table,
}

/// Table 4.4: colour and cascade on VARY-ILLUM-1 after refining.
#[derive(Debug, Serialize)]
pub struct Table44 {
    pub no_constraint: Table,
    pub samples_only: Table,
    pub using_constraint: Table,
    /// Labels and soft links given to the cascade's (light-adapted) model.
    pub user_labels: usize,
    pub soft_links: usize,
    /// Those given to the model on the camera's colour.
    pub user_labels_raw: usize,
    pub soft_links_raw: usize,
}

/// Fused recognition of two views.
#[derive(Debug, Serialize)]
pub struct TwoViews {
    pub view_a_rate: f64,
    pub view_b_rate: f64,
    pub two_views_sum_rate: f64,
    pub two_views_intersection_rate: f64,
}

/// Two views without and with the constraints.
#[derive(Debug, Serialize)]
pub struct TwoViewsBoth {
    pub no_constraint: TwoViews,
    pub using_constraint: TwoViews,
}

/// The dissertation's claims, checked on this run.
#[derive(Debug, Serialize)]
pub struct Targets {
    pub sift_fixed_ge_70: bool,
    pub sift_vary_ge_65: bool,
    /// With constraints (Table 4.4), the cascade at least colour and SIFT
    /// only, each refined the same way.
    pub cascade_best_with_constraints: bool,
    /// The paper's cascade, on the camera's colour: at least colour + 10
    /// points under VARY-ILLUM (the claim without light adaptation).
    pub cascade_raw_ge_colour_plus_10_vary: bool,
    pub colour_fixed_in_75_90: bool,
    pub colour_vary_drop_ge_15: bool,
    pub cascade_ge_sift_vary: bool,
    pub cascade_ge_colour_plus_10_vary: bool,
    pub cascade_latency_le_033_sift_fixed: bool,
    pub cascade_latency_le_033_sift_vary: bool,
    pub constraints_add_ge_6_cascade: bool,
    pub constraints_add_ge_6_colour: bool,
}

impl Targets {
    fn of(t43: &Table43, t44: &Table44) -> Self {
        // A method missing from a table reads as NaN: every claim on it fails.
        let get = |t: &Table, m: &str, f: fn(&MethodScore) -> f64| t.get(m).map_or(f64::NAN, f);
        let rate = |t: &Table, m: &str| get(t, m, |s| s.rate);
        let lat = |t: &Table, m: &str| get(t, m, |s| s.latency_ms);
        let (f, v) = (&t43.fixed_illum, &t43.vary_illum);
        let with = &t44.using_constraint;
        Self {
            sift_fixed_ge_70: rate(f, "sift") >= 0.70 - 1e-9,
            sift_vary_ge_65: rate(v, "sift") >= 0.65 - 1e-9,
            cascade_best_with_constraints: rate(with, "cascade") >= rate(with, "colour")
                && rate(with, "cascade") >= rate(with, "sift"),
            cascade_raw_ge_colour_plus_10_vary: rate(v, "cascade_raw")
                >= rate(v, "colour") + 0.10 - 1e-9,
            colour_fixed_in_75_90: (0.75..=0.90).contains(&rate(f, "colour")),
            colour_vary_drop_ge_15: rate(f, "colour") - rate(v, "colour") >= 0.15 - 1e-9,
            cascade_ge_sift_vary: rate(v, "cascade") >= rate(v, "sift"),
            cascade_ge_colour_plus_10_vary: rate(v, "cascade") >= rate(v, "colour") + 0.10 - 1e-9,
            cascade_latency_le_033_sift_fixed: lat(f, "cascade") <= 0.33 * lat(f, "sift"),
            cascade_latency_le_033_sift_vary: lat(v, "cascade") <= 0.33 * lat(v, "sift"),
            constraints_add_ge_6_cascade: rate(&t44.using_constraint, "cascade")
                - rate(&t44.no_constraint, "cascade")
                >= 0.06 - 1e-9,
            constraints_add_ge_6_colour: rate(&t44.using_constraint, "colour")
                - rate(&t44.no_constraint, "colour")
                >= 0.06 - 1e-9,
        }
    }
}

/// The dissertation's numbers (Tables 4.3, 4.4 and the two-view result).
#[derive(Debug, Serialize)]
pub struct Paper {
    pub table_4_3: PaperTable43,
    pub table_4_4: PaperTable44,
    pub two_views: PaperTwoViews,
}

#[derive(Debug, Serialize)]
pub struct PaperTable43 {
    pub fixed_illum: PaperMethods,
    pub vary_illum: PaperMethods,
}

#[derive(Debug, Serialize)]
pub struct PaperMethods {
    pub colour: PaperScore,
    pub sift: PaperScore,
    pub cascade: PaperScore,
}

#[derive(Debug, Serialize)]
pub struct PaperScore {
    pub rate: f64,
    pub latency_ms: f64,
}

#[derive(Debug, Serialize)]
pub struct PaperTable44 {
    pub no_constraint: PaperTable44Row,
    pub using_constraint: PaperTable44Row,
}

#[derive(Debug, Serialize)]
pub struct PaperTable44Row {
    pub colour: f64,
    pub cascade: f64,
    pub cascade_latency_ms: f64,
}

#[derive(Debug, Serialize)]
pub struct PaperTwoViews {
    pub single: f64,
    pub two: f64,
}

const PAPER: Paper = Paper {
    table_4_3: PaperTable43 {
        fixed_illum: PaperMethods {
            colour: PaperScore {
                rate: 0.84,
                latency_ms: 3.4,
            },
            sift: PaperScore {
                rate: 0.83,
                latency_ms: 6490.0,
            },
            cascade: PaperScore {
                rate: 0.91,
                latency_ms: 2070.0,
            },
        },
        vary_illum: PaperMethods {
            colour: PaperScore {
                rate: 0.63,
                latency_ms: 3.2,
            },
            sift: PaperScore {
                rate: 0.75,
                latency_ms: 6170.0,
            },
            cascade: PaperScore {
                rate: 0.80,
                latency_ms: 2960.0,
            },
        },
    },
    table_4_4: PaperTable44 {
        no_constraint: PaperTable44Row {
            colour: 0.68,
            cascade: 0.77,
            cascade_latency_ms: 2890.0,
        },
        using_constraint: PaperTable44Row {
            colour: 0.78,
            cascade: 0.83,
            cascade_latency_ms: 2240.0,
        },
    },
    two_views: PaperTwoViews {
        single: 0.82,
        two: 0.86,
    },
};

/// Rate and mean latency of one method on one set.
#[derive(Debug, Clone, Copy, Default)]
struct Score {
    correct: usize,
    total: usize,
    latency_s: f64,
    sift_used: usize,
    discarded: usize,
}

impl Score {
    fn add(&mut self, ok: bool, t: &Timed) {
        self.total += 1;
        self.correct += usize::from(ok);
        self.latency_s += t.latency_s;
        self.sift_used += usize::from(t.rec.sift_calls > 0);
        self.discarded += usize::from(matches!(t.rec.outcome, Outcome::Discarded { .. }));
    }
    fn rate(&self) -> f64 {
        self.correct as f64 / self.total.max(1) as f64
    }
    fn latency_ms(&self) -> f64 {
        1e3 * self.latency_s / self.total.max(1) as f64
    }
    fn summary(&self) -> MethodScore {
        MethodScore {
            rate: self.rate(),
            correct: self.correct,
            total: self.total,
            latency_ms: self.latency_ms(),
            sift_fraction: self.sift_used as f64 / self.total.max(1) as f64,
            discarded: self.discarded,
        }
    }
}

/// Table 4.3's methods: the paper's three on the camera's colour, and
/// colour and the cascade on light-adapted colour. `cascade` is the
/// recogniser (Algorithm 1 on light-adapted colour); `colour` is the
/// paper's baseline, so that the data stays as hard for it as the paper's.
const METHODS: [(Method, &str, Colour); 5] = [
    (Method::Colour, "colour", Colour::Camera),
    (Method::Sift, "sift", Colour::Camera),
    (Method::Cascade, "cascade_raw", Colour::Camera),
    (Method::Colour, "colour_adapted", Colour::LightAdapted),
    (Method::Cascade, "cascade", Colour::LightAdapted),
];

/// Every method on every sample of `set` (view 0): the scores and each
/// sample's cascade recognition. Methods alternate sample by sample so they
/// see the same machine.
fn evaluate(
    models: &Models,
    sift: &mut Sift,
    kinds: &[ObjectKind],
    set: &SampleSet,
    methods: &[(Method, &'static str, Colour)],
    label: &str,
    csv: &mut CsvFile,
) -> Result<(BTreeMap<&'static str, Score>, Cascades)> {
    let mut scores: BTreeMap<&'static str, Score> = BTreeMap::new();
    let mut cascades = Cascades {
        raw: Vec::with_capacity(set.shots.len()),
        adapted: Vec::with_capacity(set.shots.len()),
    };
    for (i, shot) in set.shots.iter().enumerate() {
        for &(method, name, colour) in methods {
            let t = recognise_timed(models, sift, &shot.crops[0], method, colour)?;
            let best = t.rec.best_tag().unwrap_or("");
            let ok = best == kinds[shot.truth].tag;
            scores.entry(name).or_default().add(ok, &t);
            csv.row([
                set.name.to_string(),
                label.to_string(),
                i.to_string(),
                kinds[shot.truth].tag.to_string(),
                name.to_string(),
                best.to_string(),
                ok.to_string(),
                format!("{:.4}", t.latency_s * 1e3),
                t.rec.sift_calls.to_string(),
            ])?;
            match (method, colour) {
                (Method::Cascade, Colour::Camera) => cascades.raw.push(t),
                (Method::Cascade, Colour::LightAdapted) => cascades.adapted.push(t),
                _ => {}
            }
        }
    }
    Ok((scores, cascades))
}

/// Each sample's cascade recognition, on each colour (empty where the
/// methods had no cascade on it).
struct Cascades {
    raw: Vec<Timed>,
    adapted: Vec<Timed>,
}

/// Fused recognition of the two views of every sample of `set` (cascade):
/// single-view rates of each, summed-similarity rate and tag-intersection
/// rate.
fn two_views(
    models: &Models,
    sift: &mut Sift,
    kinds: &[ObjectKind],
    set: &SampleSet,
) -> Result<TwoViews> {
    let model = &models.adapted;
    let (mut a, mut b, mut sum, mut inter) = (0usize, 0usize, 0usize, 0usize);
    for shot in &set.shots {
        let truth = kinds[shot.truth].tag;
        let recs: Vec<Recognition> = shot
            .crops
            .iter()
            .map(|c| {
                recognise_timed(models, sift, c, Method::Cascade, Colour::LightAdapted)
                    .map(|t| t.rec)
            })
            .collect::<Result<_>>()?;
        a += usize::from(recs[0].best_tag() == Some(truth));
        b += usize::from(recs.get(1).and_then(|r| r.best_tag()) == Some(truth));
        let mut summed: BTreeMap<String, f64> = BTreeMap::new();
        for r in &recs {
            for (t, s) in tag_scores(model, r) {
                *summed.entry(t).or_insert(0.0) += s;
            }
        }
        let best_of = |keep: &dyn Fn(&str) -> bool| {
            summed
                .iter()
                .filter(|(t, _)| keep(t))
                .max_by(|x, y| x.1.total_cmp(y.1).then_with(|| y.0.cmp(x.0)))
                .map(|(t, _)| t.clone())
        };
        sum += usize::from(best_of(&|_| true).as_deref() == Some(truth));
        // The proxy's merge: the tags every reporting view gave.
        let reports: Vec<Vec<String>> = recs
            .iter()
            .map(reported_tags)
            .filter(|t| !t.is_empty())
            .collect();
        let in_all =
            |t: &str| !reports.is_empty() && reports.iter().all(|r| r.iter().any(|x| x == t));
        inter += usize::from(best_of(&in_all).as_deref() == Some(truth));
    }
    let n = set.shots.len().max(1) as f64;
    Ok(TwoViews {
        view_a_rate: a as f64 / n,
        view_b_rate: b as f64 / n,
        two_views_sum_rate: sum as f64 / n,
        two_views_intersection_rate: inter as f64 / n,
    })
}

/// The model trained on `train` (histograms and descriptors of view 0).
fn train(
    sift: &mut Sift,
    kinds: &[ObjectKind],
    set: &SampleSet,
    colour: Colour,
    seed: u64,
) -> Result<Model> {
    let labelled = set
        .shots
        .iter()
        .enumerate()
        .map(|(i, s)| {
            Ok(LabelledSample {
                tag: kinds[s.truth].tag.to_string(),
                hist: hist(colour, &s.crops[0])?,
                sift: Some(sift.describe(&s.crops[0])?),
                stamp_ns: i as u64,
            })
        })
        .collect::<Result<Vec<_>>>()?;
    let (model, report) =
        Model::train_in(colour, labelled, Some(K), seed, RecogniseParams::default())?;
    if !report.missing_tags.is_empty() {
        println!(
            "  (k-means left tags without a cluster: {:?})",
            report.missing_tags
        );
    }
    Ok(model)
}

/// The VARY-ILLUM samples added to `model` as new observations (in their
/// recognised cluster, or the nearest when discarded); with `constraints`,
/// the cascade's soft links and up to [`MAX_USER_LABELS`] user labels.
/// Then Algorithm 2. Returns the number of labels and soft links given.
fn refine(
    model: &mut Model,
    colour: Colour,
    sift: &mut Sift,
    kinds: &[ObjectKind],
    set: &SampleSet,
    recs: &[Timed],
    constraints: bool,
) -> Result<(usize, usize)> {
    let stamp0 = 1_000_000u64;
    let mut added = Vec::with_capacity(set.shots.len());
    let mut soft = 0;
    for (i, (shot, t)) in set.shots.iter().zip(recs).enumerate() {
        let hist = hist(colour, &shot.crops[0])?;
        let desc = match &t.desc {
            Some(d) => d.clone(),
            None => sift.describe(&shot.crops[0])?,
        };
        let id = model.add_sample(
            hist,
            (desc.rows > 0).then_some(desc),
            stamp0 + i as u64,
            t.rec.best_cluster(),
        )?;
        if constraints {
            if let Some((rep, r)) = t.rec.soft_link {
                if model.add_soft(id, rep, r).is_ok() {
                    soft += 1;
                }
            }
        }
        added.push(id);
    }
    let mut labels = 0;
    if constraints {
        // The user corrects what came back wrong, as they meet it; then
        // confirms the least confident answers.
        let truth = |i: usize| kinds[set.shots[i].truth].tag;
        let wrong: Vec<usize> = (0..recs.len())
            .filter(|&i| recs[i].rec.best_tag() != Some(truth(i)))
            .collect();
        let mut unsure: Vec<(f64, usize)> = (0..recs.len())
            .filter(|&i| recs[i].rec.best_tag() == Some(truth(i)))
            .map(|i| {
                let best = tag_scores(model, &recs[i].rec)
                    .values()
                    .copied()
                    .fold(0.0, f64::max);
                (best, i)
            })
            .collect();
        unsure.sort_by(|a, b| a.0.total_cmp(&b.0));
        for i in wrong
            .into_iter()
            .chain(unsure.into_iter().map(|(_, i)| i))
            .take(MAX_USER_LABELS)
        {
            model.add_label(added[i], truth(i))?;
            labels += 1;
        }
    }
    model.update_if_due(0)?;
    Ok((labels, soft))
}

/// The sizes and keypoints of every crop of `sets`.
fn crop_report(sift: &mut Sift, kinds: &[ObjectKind], sets: &[&SampleSet]) -> Result<CropReport> {
    let min = SIFT_PARAMS.min_inliers as usize;
    let (mut short, mut long, mut kps) = (Vec::new(), Vec::new(), Vec::new());
    let mut per: BTreeMap<&'static str, (Vec<f64>, Vec<f64>, usize)> = BTreeMap::new();
    let (mut under, mut over) = (Vec::new(), Vec::new());
    let mut too_few = 0;
    for set in sets {
        for shot in &set.shots {
            for c in &shot.crops {
                let [w, h] = homeseek_dualcam::image::size_px(c).map(f64::from);
                let n = sift.describe(c)?.rows;
                short.push(w.min(h));
                long.push(w.max(h));
                kps.push(n as f64);
                too_few += usize::from(n < min);
                if w.min(h) < SIFT_FLOOR_PX {
                    under.push(n as f64);
                } else {
                    over.push(n as f64);
                }
                let e = per.entry(kinds[shot.truth].tag).or_default();
                e.0.push(w.min(h));
                e.1.push(n as f64);
                e.2 += usize::from(n < min);
            }
        }
    }
    Ok(CropReport {
        crops: short.len(),
        short_side_px: Spread::of(short),
        long_side_px: Spread::of(long),
        keypoints: Spread::of(kps),
        too_few_keypoints: too_few,
        under_floor: under.len(),
        keypoints_under_floor_p50: crate::summary::median(under).unwrap_or(f64::NAN),
        keypoints_over_floor_p50: crate::summary::median(over).unwrap_or(f64::NAN),
        floor_px: SIFT_FLOOR_PX,
        by_object: per
            .into_iter()
            .map(|(tag, (s, k, few))| {
                (
                    tag,
                    ObjectCrops {
                        crops: s.len(),
                        short_side_px: Spread::of(s),
                        keypoints: Spread::of(k),
                        too_few_keypoints: few,
                    },
                )
            })
            .collect(),
    })
}

/// What each retrieval rig of LPR-1 ([`crate::retrieval::RIGS`]) crops of
/// each object on the surface under its aim: true boxes on a 5 × 5 grid
/// of the surface (inset as samples are) at three turns.
fn deployed_rigs(map: &HomeMap, kinds: &[ObjectKind]) -> Vec<DeployedRig> {
    let mut out = Vec::new();
    for &(name, eye, target, hfov_deg) in &crate::retrieval::RIGS {
        let Some(f) = map.furniture.iter().find(|f| {
            (f.x_m..=f.x_m + f.w_m).contains(&target[0])
                && (f.y_m..=f.y_m + f.d_m).contains(&target[1])
        }) else {
            continue;
        };
        let top = Surface::of(f);
        let view = View::looking_at(eye, target, hfov_deg.to_radians(), 640, 480);
        let (mut boxes, mut under) = (0, 0);
        let mut short_side_px = BTreeMap::new();
        for k in kinds {
            let mut sides = Vec::new();
            for i in 0..5 {
                for j in 0..5 {
                    let x = top.lo[0] + (top.hi[0] - top.lo[0]) * f64::from(i) / 4.0;
                    let y = top.lo[1] + (top.hi[1] - top.lo[1]) * f64::from(j) / 4.0;
                    for yaw in [
                        0.0,
                        std::f64::consts::FRAC_PI_4,
                        std::f64::consts::FRAC_PI_2,
                    ] {
                        let o = k.placed([x, y, top.z], yaw);
                        let Some(b) = truth_box(&view, &o) else {
                            continue;
                        };
                        if b[0] > 1.0 && b[1] > 1.0 && b[0] + b[2] < 639.0 && b[1] + b[3] < 479.0 {
                            let s = b[2].min(b[3]);
                            sides.push(s);
                            boxes += 1;
                            under += usize::from(s < SIFT_FLOOR_PX);
                        }
                    }
                }
            }
            short_side_px.insert(k.tag, Spread::of(sides));
        }
        out.push(DeployedRig {
            name,
            surface: f.name.clone(),
            distance_m: distances_m(eye, &[top]),
            short_side_px,
            under_floor: under,
            boxes,
        });
    }
    out
}

fn pct(r: f64) -> String {
    format!("{:5.1} %", 100.0 * r)
}

/// Runs the experiment.
pub fn run(a: &RecognitionArgs) -> Result<()> {
    let kinds = household_objects(&a.photos)?;
    let map = HomeMap::load(&a.map).during(|| format!("loading {}", a.map.display()))?;
    if map.lights.len() < LIGHT_TINTS.len() {
        refuse!(
            "{} has {} lights; the experiment switches one of three off",
            map.name,
            map.lights.len()
        );
    }
    std::fs::create_dir_all(&a.out).during(|| format!("creating {}", a.out.display()))?;
    let (n_train, n_test) = if a.small { (25, 20) } else { (50, 100) };
    let bar = ProgressBar::new((n_train + 3 * n_test) as u64);
    bar.set_style(ProgressStyle::with_template(
        "rendering samples {bar:40} {pos}/{len} {elapsed}",
    )?);
    let s = a.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15);
    let training = make_set("train", &map, &kinds, n_train, None, 1, s ^ 1, &bar)?;
    let fixed = make_set("fixed_illum", &map, &kinds, n_test, None, 1, s ^ 2, &bar)?;
    let off = Some(LIGHT_OFF);
    let vary = make_set("vary_illum", &map, &kinds, n_test, off, 1, s ^ 3, &bar)?;
    let vary1 = make_set("vary_illum_1", &map, &kinds, n_test, off, 2, s ^ 4, &bar)?;
    bar.finish_and_clear();
    // A few crops of every set, to see what the recogniser sees.
    let examples = a.out.join("examples");
    std::fs::create_dir_all(&examples)?;
    for set in [&training, &fixed, &vary, &vary1] {
        for (i, shot) in set.shots.iter().take(10).enumerate() {
            for (v, c) in shot.crops.iter().enumerate() {
                let name = format!("{}-{i:02}-{}-view{v}.png", set.name, kinds[shot.truth].tag);
                std::fs::write(examples.join(name), homeseek_dualcam::image::png(c)?)?;
            }
        }
    }

    // Latency is single-threaded, as on the node's one core.
    opencv::core::set_num_threads(1)?;
    let mut sift = Sift::new(SIFT_PARAMS)?;
    let models0 = Models {
        raw: train(&mut sift, &kinds, &training, Colour::Camera, a.seed)?,
        adapted: train(&mut sift, &kinds, &training, Colour::LightAdapted, a.seed)?,
    };
    // Warm up OpenCV's buffers before timing anything.
    for shot in training.shots.iter().take(3) {
        let _ = recognise_timed(
            &models0,
            &mut sift,
            &shot.crops[0],
            Method::Sift,
            Colour::Camera,
        )?;
    }

    let mut csv = CsvFile::create(
        &a.out.join("samples.csv"),
        &[
            "set",
            "model",
            "sample",
            "truth",
            "method",
            "best_tag",
            "correct",
            "latency_ms",
            "sift_calls",
        ],
    )?;
    let (fixed_scores, _) = evaluate(
        &models0, &mut sift, &kinds, &fixed, &METHODS, "trained", &mut csv,
    )?;
    let (vary_scores, vary_recs) = evaluate(
        &models0, &mut sift, &kinds, &vary, &METHODS, "trained", &mut csv,
    )?;

    // Table 4.4: each model refined with what its own cascade said of
    // VARY-ILLUM; every method recognises VARY-ILLUM-1 (SIFT only with the
    // refined clusters' representatives).
    let t44 = METHODS;
    let (none_scores, _) = evaluate(
        &models0, &mut sift, &kinds, &vary1, &t44, "trained", &mut csv,
    )?;
    let mut refined = |constraints: bool| -> Result<(Models, [(usize, usize); 2])> {
        let mut m = models0.clone();
        let raw = refine(
            &mut m.raw,
            Colour::Camera,
            &mut sift,
            &kinds,
            &vary,
            &vary_recs.raw,
            constraints,
        )?;
        let adapted = refine(
            &mut m.adapted,
            Colour::LightAdapted,
            &mut sift,
            &kinds,
            &vary,
            &vary_recs.adapted,
            constraints,
        )?;
        Ok((m, [raw, adapted]))
    };
    let (models_s, _) = refined(false)?;
    let (models_c, [(labels_raw, soft_raw), (labels, soft)]) = refined(true)?;
    let (samples_scores, _) = evaluate(
        &models_s,
        &mut sift,
        &kinds,
        &vary1,
        &t44,
        "samples_only",
        &mut csv,
    )?;
    let (with_scores, _) = evaluate(
        &models_c,
        &mut sift,
        &kinds,
        &vary1,
        &t44,
        "constrained",
        &mut csv,
    )?;
    let crops = crop_report(&mut sift, &kinds, &[&training, &fixed, &vary, &vary1])?;
    let views_none = two_views(&models0, &mut sift, &kinds, &vary1)?;
    let views_with = two_views(&models_c, &mut sift, &kinds, &vary1)?;
    let cloud = offload::compare(&models0, &mut sift, &kinds, &[&training, &fixed], &vary)?;
    csv.finish()?;

    let table = |sc: &BTreeMap<&'static str, Score>| -> Table {
        sc.iter().map(|(k, v)| (*k, v.summary())).collect()
    };
    let table_4_3 = Table43 {
        fixed_illum: table(&fixed_scores),
        vary_illum: table(&vary_scores),
    };
    let table_4_4 = Table44 {
        no_constraint: table(&none_scores),
        samples_only: table(&samples_scores),
        using_constraint: table(&with_scores),
        user_labels: labels,
        soft_links: soft,
        user_labels_raw: labels_raw,
        soft_links_raw: soft_raw,
    };
    let targets = Targets::of(&table_4_3, &table_4_4);
    let summary = Summary {
        seed: a.seed,
        small: a.small,
        map: map.name.clone(),
        objects: kinds.iter().map(|k| k.tag).collect(),
        sets: Sets {
            train: n_train,
            fixed_illum: n_test,
            vary_illum: n_test,
            vary_illum_1: n_test,
        },
        setup: Setup {
            light_tints: LIGHT_TINTS,
            light_off: map.lights[LIGHT_OFF].name.clone(),
            noise_sigma: NOISE_SIGMA,
            crop_margin_px: CROP_MARGIN_PX,
            crop_jitter_px: CROP_JITTER_PX,
            rigs: RIGS
                .iter()
                .map(|&(name, eye_m, target_m, hfov_deg)| RigSetup {
                    name,
                    eye_m,
                    target_m,
                    hfov_deg,
                    distance_m: distances_m(eye_m, &surfaces(&map)),
                })
                .collect(),
            sift: SIFT_PARAMS,
            adapted_level: homeseek_dualcam::features::ADAPTED_LEVEL,
            surround_px: homeseek_dualcam::features::SURROUND_PX,
            hue_mask: HueMaskSetup {
                min_saturation: HUE_MASK.min_saturation,
                min_value: HUE_MASK.min_value,
            },
            k: K,
            recognize: *models0.raw.params(),
            max_user_labels: MAX_USER_LABELS,
        },
        crops,
        deployed_rigs: deployed_rigs(&map, &kinds),
        table_4_3,
        table_4_4,
        two_views: TwoViewsBoth {
            no_constraint: views_none,
            using_constraint: views_with,
        },
        cloud,
        targets,
        paper: PAPER,
    };
    crate::summary::write(&a.out.join("summary.json"), &summary)?;
    print_tables(&summary, &a.out);
    Ok(())
}

fn print_tables(s: &Summary, out: &Path) {
    println!(
        "recognition: {} objects, train {}, test sets of {}",
        s.objects.len(),
        s.sets.train,
        s.sets.fixed_illum
    );
    println!("  Table 4.3                FIXED-ILLUM              VARY-ILLUM");
    for m in ["colour", "sift", "cascade_raw", "colour_adapted", "cascade"] {
        let f = &s.table_4_3.fixed_illum[m];
        let v = &s.table_4_3.vary_illum[m];
        println!(
            "  {m:<14} rate {} {:8.3} ms   rate {} {:8.3} ms  (SIFT on {} / {})",
            pct(f.rate),
            f.latency_ms,
            pct(v.rate),
            v.latency_ms,
            pct(f.sift_fraction),
            pct(v.sift_fraction),
        );
    }
    println!("  Table 4.4 (VARY-ILLUM-1)   no constraint   samples only   using constraint");
    let t = &s.table_4_4;
    for m in ["colour", "sift", "cascade_raw", "colour_adapted", "cascade"] {
        println!(
            "  {m:<14} rate         {}         {}        {}",
            pct(t.no_constraint[m].rate),
            pct(t.samples_only[m].rate),
            pct(t.using_constraint[m].rate),
        );
    }
    println!(
        "  cascade latency            {:8.3} ms     {:8.3} ms    {:8.3} ms   ({} labels, {} soft links)",
        t.no_constraint["cascade"].latency_ms,
        t.samples_only["cascade"].latency_ms,
        t.using_constraint["cascade"].latency_ms,
        t.user_labels,
        t.soft_links,
    );
    for (m, v) in [
        ("no_constraint", &s.two_views.no_constraint),
        ("using_constraint", &s.two_views.using_constraint),
    ] {
        println!(
            "  two views ({m}): one view {}, other view {}, summed {}, intersection {}",
            pct(v.view_a_rate),
            pct(v.view_b_rate),
            pct(v.two_views_sum_rate),
            pct(v.two_views_intersection_rate),
        );
    }
    let c = &s.crops;
    println!(
        "  crops: shorter side {:.0} / {:.0} / {:.0} px (p10 / median / p90), keypoints {:.0} / {:.0} / {:.0}; \
         {} of {} under {:.0} px (median {:.0} keypoints, {:.0} above), {} with too few keypoints to verify",
        c.short_side_px.p10,
        c.short_side_px.p50,
        c.short_side_px.p90,
        c.keypoints.p10,
        c.keypoints.p50,
        c.keypoints.p90,
        c.under_floor,
        c.crops,
        c.floor_px,
        c.keypoints_under_floor_p50,
        c.keypoints_over_floor_p50,
        c.too_few_keypoints,
    );
    for r in &s.deployed_rigs {
        let sides: Vec<String> = r
            .short_side_px
            .iter()
            .map(|(t, sp)| format!("{t} {:.0}", sp.p50))
            .collect();
        println!(
            "  rig {} over {} at {:.1}–{:.1} m: median shorter side {} px; {} of {} boxes under {:.0} px",
            r.name,
            r.surface,
            r.distance_m[0],
            r.distance_m[1],
            sides.join(", "),
            r.under_floor,
            r.boxes,
            c.floor_px,
        );
    }
    let cl = &s.cloud;
    println!(
        "  cloud on {} ({} samples from {}, {:.0} ms round trip, {:.1} ms to recognise):",
        cl.test_set,
        cl.gallery_samples,
        cl.gallery_sets.join(" + "),
        cl.link_rtt_ms,
        cl.cloud_recognise_ms,
    );
    for l in &cl.locals {
        for (name, r) in [
            ("never", &l.never),
            ("always", &l.always),
            ("policy", &l.policy),
        ] {
            println!(
                "    {:<11} {name:<6} rate {}, {:>3} requests, {:>6.0} B and {:>5.1} ms added per query",
                l.local,
                pct(r.rate),
                r.requests,
                r.bytes_per_query,
                r.added_latency_ms_per_query,
            );
        }
    }
    println!("  targets: {}", crate::summary::js(&s.targets));
    println!("  wrote {}", out.display());
}
