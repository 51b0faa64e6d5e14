//! `homeseek experiments detection`: Table 4.2 of Xie (2015), section 4.6.2,
//! on rendered data: how far the region of a newly placed object is from
//! its true box in the 640 × 480 high-power image, for
//!
//! - (a) a single-part system: the still-object detector run on the
//!   high-power frames themselves (EnalabCam always on), and
//! - (b) the dual-camera system: the detector on the 128 × 128 low-power
//!   frames, its region mapped into the high-power image through the
//!   calibration (the affine map fitted with SIFT + RANSAC from one
//!   simultaneous empty-scene pair of the rig).
//!
//! Objects (the five of section 4.6.3) are put down one after another on
//! the desks and the table of LPR-1, watched by rigs in several poses,
//! while people walk by. The true box is where the object's corners
//! project in the high-power view. Errors: centre (distance between box
//! centres), width and height (absolute differences), px.

use std::path::{Path, PathBuf};

use crate::error::{refuse, During, Result};
use clap::Args;
use homeseek_dualcam::calib::{fit_affine, Affine};
use homeseek_dualcam::detect::{DetectParams, Detection, StillDetector};
use homeseek_dualcam::features::{Sift, SiftParams};
use homeseek_dualcam::image::{bgr_from_rgb, PxRect};
use homeseek_search::camera::Frame;
use homeseek_search::map::HomeMap;
use homeseek_sim::dualcam::{truth_box, DualCamRig, SimRoom};
use homeseek_sim::household::{household_objects, ObjectKind, OPENCV_SAMPLES};
use homeseek_sim::people::Walker;
use homeseek_sim::photo::texture_from_file;
use homeseek_sim::render::{PlacedObject, Scene, Skin};
use indicatif::{ProgressBar, ProgressStyle};
use opencv::core::Mat;
use rand::{Rng, RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::Serialize;

use crate::csv_out::CsvFile;

/// `homeseek experiments detection`
#[derive(Debug, Args)]
pub struct DetectionArgs {
    /// Where to write detections.csv and summary.json.
    #[arg(long, default_value = "detection-out")]
    pub out: PathBuf,
    /// A CI-sized run (two rigs, one round each).
    #[arg(long)]
    pub small: bool,
    /// Seed of places, turns, people and noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// The folder of the objects' photos (Debian's opencv-doc sample data).
    #[arg(long, default_value = OPENCV_SAMPLES)]
    pub photos: PathBuf,
    /// Home map.
    #[arg(long, default_value = "deploy/maps/lpr-1.toml")]
    pub map: PathBuf,
}

/// A watched top: the rig's pose and the part of the top objects go on.
struct Watch {
    name: &'static str,
    eye_m: [f64; 3],
    target_m: [f64; 3],
    hfov_deg: f64,
    lo: [f64; 2],
    hi: [f64; 2],
    z_m: f64,
}

/// Rigs over the desks and the table of LPR-1.
const WATCHES: [Watch; 5] = [
    Watch {
        name: "desk-1",
        eye_m: [1.75, 3.0, 2.2],
        target_m: [1.75, 1.35, 0.75],
        hfov_deg: 60.0,
        lo: [1.15, 1.12],
        hi: [2.35, 1.63],
        z_m: 0.75,
    },
    Watch {
        name: "desk-2",
        eye_m: [4.6, 2.7, 2.0],
        target_m: [4.8, 1.35, 0.75],
        hfov_deg: 55.0,
        lo: [4.15, 1.12],
        hi: [5.35, 1.63],
        z_m: 0.75,
    },
    Watch {
        name: "desk-4",
        eye_m: [7.35, 4.9, 2.3],
        target_m: [7.35, 6.58, 0.75],
        hfov_deg: 60.0,
        lo: [6.75, 6.32],
        hi: [7.95, 6.83],
        z_m: 0.75,
    },
    Watch {
        name: "table",
        eye_m: [4.2, 2.9, 2.1],
        target_m: [5.4, 4.45, 0.74],
        hfov_deg: 55.0,
        lo: [4.95, 4.15],
        hi: [5.85, 4.75],
        z_m: 0.74,
    },
    Watch {
        name: "desk-3",
        eye_m: [10.9, 5.0, 2.3],
        target_m: [11.35, 6.95, 0.75],
        hfov_deg: 55.0,
        lo: [10.75, 6.72],
        hi: [11.95, 7.23],
        z_m: 0.75,
    },
];

/// Seconds between frames.
const SAMPLING_S: f64 = 2.0;
/// Objects put down per round, and the time between them, s.
const OBJECTS_PER_ROUND: usize = 4;
const BETWEEN_S: f64 = 30.0;
/// Least distance between two objects on a top, metres (so their blobs
/// stay apart).
const APART_M: f64 = 0.3;
/// The photo on the calibration sheet laid on each watched top (real homes
/// have texture for the calibration's SIFT to match; the renderer's walls and
/// furniture are flat colours).
const RUG_PHOTO: &str = "graf1.png";
/// The class of the calibration sheet (never an object of interest).
const RUG: &str = "rug";

/// Least IoU with a true box for a region to count as that object's.
const MIN_IOU: f64 = 0.3;

/// The detector for frames `scale` times the low-power size (linear):
/// pixel lengths scale with it, areas with its square.
fn detect_params(scale: f64) -> DetectParams {
    let d = DetectParams::default();
    DetectParams {
        min_area_px: d.min_area_px * scale * scale,
        match_centre_px: d.match_centre_px * scale,
        still_centre_px: d.still_centre_px * scale,
        ..d
    }
}

fn bgr(f: &Frame) -> Result<Mat> {
    Ok(bgr_from_rgb(f.width, f.height, &f.rgb)?)
}

/// One measured region against its truth.
struct Measured {
    rig: String,
    round: usize,
    system: &'static str,
    object: String,
    truth: [f64; 4],
    region: PxRect,
}

impl Measured {
    fn errors(&self) -> [f64; 3] {
        let t = self.truth;
        let (cx, cy) = (t[0] + t[2] / 2.0, t[1] + t[3] / 2.0);
        let (rx, ry) = self.region.centre();
        [
            (rx - cx).hypot(ry - cy),
            (self.region.w - t[2]).abs(),
            (self.region.h - t[3]).abs(),
        ]
    }
}

/// The placed object whose true box (in the high view) best overlaps
/// `region`, if it overlaps enough.
fn best_truth(
    rig: &DualCamRig,
    objects: &[(u64, PlacedObject)],
    region: &PxRect,
) -> Option<(String, [f64; 4])> {
    let view = rig.high_view();
    objects
        .iter()
        .filter(|(_, o)| o.class != RUG)
        .filter_map(|(_, o)| {
            let b = truth_box(&view, o)?;
            let t = PxRect {
                x: b[0],
                y: b[1],
                w: b[2],
                h: b[3],
            };
            Some((region.iou(&t), o.class.clone(), b))
        })
        .filter(|(iou, _, _)| *iou >= MIN_IOU)
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, c, b)| (c, b))
}

/// Counters of one system.
#[derive(Default, Clone, Copy)]
struct Counts {
    placed: usize,
    detected: usize,
    false_regions: usize,
}

fn mean_var(v: &[f64]) -> (f64, f64) {
    if v.is_empty() {
        return (f64::NAN, f64::NAN);
    }
    let n = v.len() as f64;
    let m = v.iter().sum::<f64>() / n;
    (m, v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / n)
}

/// `summary.json` of the detection experiment.
#[derive(Debug, Serialize)]
pub struct Summary {
    pub seed: u64,
    pub small: bool,
    pub map: String,
    pub rigs: Vec<&'static str>,
    pub rounds: usize,
    pub sampling_s: f64,
    /// The single-part system (the detector on the high-power frames).
    pub enalabcam: SystemErrors,
    /// The dual-camera system (low-power regions mapped into the high view).
    pub dualcam: SystemErrors,
    pub calibrations: Vec<CalibrationRecord>,
    pub calibration_failures: Vec<String>,
    /// Table 4.2 of the dissertation: (mean, variance) per error.
    pub paper: Paper,
}

/// One system's errors and counts.
#[derive(Debug, Serialize)]
pub struct SystemErrors {
    pub centre_error: MeanVar,
    pub width_error: MeanVar,
    pub height_error: MeanVar,
    pub placed: usize,
    pub detected: usize,
    pub false_regions: usize,
}

/// Mean and variance of an error, px and px².
#[derive(Debug, Serialize)]
pub struct MeanVar {
    pub mean_px: f64,
    pub var_px2: f64,
}

/// A rig pose's calibration.
#[derive(Debug, Serialize)]
pub struct CalibrationRecord {
    pub rig: &'static str,
    pub round: usize,
    pub eye_m: [f64; 3],
    pub target_m: [f64; 3],
    pub affine: Affine,
    pub matches: u32,
    pub inliers: u32,
    pub rms_px: f64,
}

/// The dissertation's Table 4.2.
#[derive(Debug, Serialize)]
pub struct Paper {
    pub enalabcam: PaperErrors,
    pub dualcam: PaperErrors,
}

/// (mean, variance) of each error, px and px².
#[derive(Debug, Serialize)]
pub struct PaperErrors {
    pub centre_error: [f64; 2],
    pub width_error: [f64; 2],
    pub height_error: [f64; 2],
}

const PAPER: Paper = Paper {
    enalabcam: PaperErrors {
        centre_error: [1.04, 0.88],
        width_error: [1.70, 4.90],
        height_error: [1.30, 4.46],
    },
    dualcam: PaperErrors {
        centre_error: [2.47, 2.08],
        width_error: [2.84, 4.13],
        height_error: [2.91, 6.07],
    },
};

/// What the rounds gathered.
#[derive(Default)]
struct Tally {
    measured: Vec<Measured>,
    /// EnalabCam, DualCam.
    counts: [Counts; 2],
    calibrations: Vec<CalibrationRecord>,
    calibration_failures: Vec<String>,
}

/// What every round shares.
struct Bench<'a> {
    a: &'a DetectionArgs,
    kinds: &'a [ObjectKind],
    map: &'a HomeMap,
    rug_skin: Skin,
    sift: Sift,
    frames_per_round: u64,
    bar: ProgressBar,
}

/// Runs the experiment.
pub fn run(a: &DetectionArgs) -> Result<()> {
    let kinds = household_objects(&a.photos)?;
    let map = HomeMap::load(&a.map).during(|| format!("loading {}", a.map.display()))?;
    std::fs::create_dir_all(&a.out).during(|| format!("creating {}", a.out.display()))?;
    let (watches, rounds) = if a.small {
        (&WATCHES[..2], 1)
    } else {
        (&WATCHES[..], 3)
    };
    let frames_per_round =
        ((OBJECTS_PER_ROUND as f64 * BETWEEN_S + 20.0) / SAMPLING_S).ceil() as u64 + 1;
    let bar = ProgressBar::new(watches.len() as u64 * rounds as u64 * frames_per_round);
    bar.set_style(ProgressStyle::with_template(
        "rendering frames {bar:40} {pos}/{len} {elapsed}",
    )?);
    let sift = Sift::new(SiftParams {
        max_features: 0,
        ..SiftParams::default()
    })?;
    let rug_skin = Skin::top(&texture_from_file(&a.photos.join(RUG_PHOTO))?);
    let mut bench = Bench {
        a,
        kinds: &kinds,
        map: &map,
        rug_skin,
        sift,
        frames_per_round,
        bar,
    };
    let mut tally = Tally::default();
    let mut rng =
        Xoshiro256PlusPlus::seed_from_u64(a.seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0xD7);
    for w in watches {
        for round in 0..rounds {
            bench.round(w, round, &mut rng, &mut tally)?;
        }
    }
    bench.bar.finish_and_clear();

    write_detections(&a.out.join("detections.csv"), &tally.measured)?;
    let summary = Summary {
        seed: a.seed,
        small: a.small,
        map: map.name.clone(),
        rigs: watches.iter().map(|w| w.name).collect(),
        rounds,
        sampling_s: SAMPLING_S,
        enalabcam: system_errors(&tally.measured, "enalabcam", &tally.counts[0]),
        dualcam: system_errors(&tally.measured, "dualcam", &tally.counts[1]),
        calibrations: tally.calibrations,
        calibration_failures: tally.calibration_failures,
        paper: PAPER,
    };
    crate::summary::write(&a.out.join("summary.json"), &summary)?;
    if tally.counts.iter().all(|c| c.detected == 0) {
        refuse!("no placement was detected at all");
    }
    print_table(&summary, watches.len(), tally.counts[0].placed);
    println!("  wrote {}", a.out.display());
    Ok(())
}

impl Bench<'_> {
    /// One round of one watched top: a fresh pose of the rig, its
    /// calibration, objects put down one after another while people walk by,
    /// every frame fed to both systems.
    fn round(
        &mut self,
        w: &Watch,
        round: usize,
        rng: &mut Xoshiro256PlusPlus,
        tally: &mut Tally,
    ) -> Result<()> {
        let (rig, eye, target) = pose(w, rng);
        let mut room = SimRoom::new(Scene::new(self.map), rng.next_u64());
        let Some(affine) = self.calibrate(w, round, &rig, &mut room, eye, target, tally)? else {
            self.bar.inc(self.frames_per_round);
            return Ok(());
        };
        let scale = f64::from(rig.high_px[1]) / f64::from(rig.low_px[1]);
        let mut low_det = StillDetector::new(detect_params(1.0), 1)?;
        let mut high_det = StillDetector::new(detect_params(scale), 1)?;
        let puts = self.puts(w, rng);
        walk_by(w, eye, rng, &mut room)?;
        let mut next_put = 0;
        for f in 0..self.frames_per_round {
            let t = f as f64 * SAMPLING_S;
            while next_put < puts.len() && puts[next_put].0 <= t {
                room.put(puts[next_put].1.clone());
                tally.counts[0].placed += 1;
                tally.counts[1].placed += 1;
                next_put += 1;
            }
            let (low, high) = room.render(&rig, t);
            let stamp = (t * 1e9) as u64;
            let dets = [
                ("enalabcam", high_det.feed(&bgr(&high)?, stamp)?, None),
                ("dualcam", low_det.feed(&bgr(&low)?, stamp)?, Some(affine)),
            ];
            for (s, (system, found, map_with)) in dets.into_iter().enumerate() {
                for d in found {
                    let Detection::Placed { region, .. } = d else {
                        continue;
                    };
                    let region = match map_with {
                        Some(m) => Affine::map_rect(&m, &region),
                        None => region,
                    };
                    match best_truth(&rig, room.objects(), &region) {
                        Some((object, truth)) => {
                            tally.counts[s].detected += 1;
                            tally.measured.push(Measured {
                                rig: w.name.to_string(),
                                round,
                                system,
                                object,
                                truth,
                                region,
                            });
                        }
                        None => tally.counts[s].false_regions += 1,
                    }
                }
            }
            self.bar.inc(1);
        }
        Ok(())
    }

    /// Calibration as an installer does it: a printed sheet laid on the
    /// watched top, one simultaneous pair, the sheet taken away. `None` when
    /// no mapping could be fitted (no dual-camera measurement for the pose).
    #[allow(clippy::too_many_arguments)]
    fn calibrate(
        &mut self,
        w: &Watch,
        round: usize,
        rig: &DualCamRig,
        room: &mut SimRoom,
        eye: [f64; 3],
        target: [f64; 3],
        tally: &mut Tally,
    ) -> Result<Option<Affine>> {
        let sheet = room.put(PlacedObject {
            class: RUG.into(),
            base_m: target,
            size_m: [0.9, 0.6, 0.003],
            yaw_rad: 0.0,
            rgb: [128, 128, 128],
            skin: self.rug_skin.clone(),
        });
        let (low0, high0) = room.render(rig, 0.0);
        room.take(sheet);
        if round == 0 {
            let name = |part: &str| {
                self.a
                    .out
                    .join(format!("calibration-{}-{part}.png", w.name))
            };
            std::fs::write(name("low"), homeseek_dualcam::image::png(&bgr(&low0)?)?)?;
            std::fs::write(name("high"), homeseek_dualcam::image::png(&bgr(&high0)?)?)?;
        }
        let (affine, q) = match fit_affine(&bgr(&low0)?, &bgr(&high0)?, &mut self.sift) {
            Ok(fit) => fit,
            Err(e) => {
                tally
                    .calibration_failures
                    .push(format!("{} round {round}: {e}", w.name));
                return Ok(None);
            }
        };
        tally.calibrations.push(CalibrationRecord {
            rig: w.name,
            round,
            eye_m: eye,
            target_m: target,
            affine,
            matches: q.matches,
            inliers: q.inliers,
            rms_px: q.rms_px,
        });
        Ok(Some(affine))
    }

    /// What goes down where and when: objects at least [`APART_M`] apart
    /// on the top, one every [`BETWEEN_S`] or so.
    fn puts(&self, w: &Watch, rng: &mut Xoshiro256PlusPlus) -> Vec<(f64, PlacedObject)> {
        let kinds = self.kinds;
        let mut puts: Vec<(f64, PlacedObject)> = Vec::new();
        let mut spots: Vec<[f64; 2]> = Vec::new();
        for i in 0..OBJECTS_PER_ROUND {
            let kind = &kinds[(rng.next_u64() % kinds.len() as u64) as usize];
            let mut spot = [0.0; 2];
            for _ in 0..100 {
                spot = [
                    w.lo[0] + (w.hi[0] - w.lo[0]) * rng.random::<f64>(),
                    w.lo[1] + (w.hi[1] - w.lo[1]) * rng.random::<f64>(),
                ];
                if spots
                    .iter()
                    .all(|s| (s[0] - spot[0]).hypot(s[1] - spot[1]) >= APART_M)
                {
                    break;
                }
            }
            spots.push(spot);
            let yaw = rng.random::<f64>() * std::f64::consts::TAU;
            puts.push((
                10.0 + BETWEEN_S * i as f64 + 3.0 * rng.random::<f64>(),
                kind.placed([spot[0], spot[1], w.z_m], yaw),
            ));
        }
        puts
    }
}

/// A fresh pose of the rig each round: the mount shifted a little, and a
/// slightly different offset and field of view for the low-power part
/// (real mounts are not exact). The rig, its eye and its target.
fn pose(w: &Watch, rng: &mut Xoshiro256PlusPlus) -> (DualCamRig, [f64; 3], [f64; 3]) {
    let jitter = |rng: &mut Xoshiro256PlusPlus, s: f64| (rng.random::<f64>() - 0.5) * 2.0 * s;
    let eye = [
        w.eye_m[0] + jitter(rng, 0.25),
        w.eye_m[1] + jitter(rng, 0.15),
        w.eye_m[2] + jitter(rng, 0.1),
    ];
    let target = [
        w.target_m[0] + jitter(rng, 0.1),
        w.target_m[1] + jitter(rng, 0.1),
        w.target_m[2],
    ];
    let mut rig = DualCamRig::new(w.name, eye, target, w.hfov_deg.to_radians());
    rig.low_offset_m = [
        0.03 + jitter(rng, 0.01),
        jitter(rng, 0.01),
        -0.02 + jitter(rng, 0.01),
    ];
    rig.low_fov_ratio = 1.0 + jitter(rng, 0.05);
    (rig, eye, target)
}

/// People walk along the top, on the camera's side, between puts.
fn walk_by(
    w: &Watch,
    eye: [f64; 3],
    rng: &mut Xoshiro256PlusPlus,
    room: &mut SimRoom,
) -> Result<()> {
    let side = if eye[1] > w.hi[1] {
        w.hi[1] + 0.55
    } else {
        w.lo[1] - 0.55
    };
    for i in 0..OBJECTS_PER_ROUND {
        let (x0, x1) = (w.lo[0] - 1.5, w.hi[0] + 1.5);
        let (from, to) = if i % 2 == 0 { (x0, x1) } else { (x1, x0) };
        let mut walker = Walker::new(
            vec![[from, side], [(x0 + x1) / 2.0, side], [to, side]],
            rng.next_u64(),
        )?
        .with_start(18.0 + BETWEEN_S * i as f64 + 4.0 * rng.random::<f64>())?;
        if i == 1 {
            walker = walker.with_pause(1, 12.0)?;
        }
        room.walk(walker);
    }
    Ok(())
}

/// `detections.csv`: every measured region against its truth.
fn write_detections(path: &Path, measured: &[Measured]) -> Result<()> {
    let mut csv = CsvFile::create(
        path,
        &[
            "rig",
            "round",
            "system",
            "object",
            "truth_x",
            "truth_y",
            "truth_w",
            "truth_h",
            "x",
            "y",
            "w",
            "h",
            "centre_err_px",
            "width_err_px",
            "height_err_px",
        ],
    )?;
    for m in measured {
        let e = m.errors();
        let t = m.truth;
        let r = &m.region;
        let mut fields = vec![
            m.rig.clone(),
            m.round.to_string(),
            m.system.to_string(),
            m.object.clone(),
        ];
        fields.extend(
            [t[0], t[1], t[2], t[3], r.x, r.y, r.w, r.h]
                .iter()
                .map(|v| format!("{v:.2}")),
        );
        fields.extend(e.iter().map(|v| format!("{v:.3}")));
        csv.row(&fields)?;
    }
    csv.finish()
}

fn system_errors(measured: &[Measured], name: &str, c: &Counts) -> SystemErrors {
    let errs: Vec<[f64; 3]> = measured
        .iter()
        .filter(|m| m.system == name)
        .map(Measured::errors)
        .collect();
    let col = |i: usize| {
        let (mean_px, var_px2) = mean_var(&errs.iter().map(|e| e[i]).collect::<Vec<_>>());
        MeanVar { mean_px, var_px2 }
    };
    SystemErrors {
        centre_error: col(0),
        width_error: col(1),
        height_error: col(2),
        placed: c.placed,
        detected: c.detected,
        false_regions: c.false_regions,
    }
}

/// Table 4.2 on standard output.
fn print_table(summary: &Summary, rigs: usize, placed: usize) {
    println!(
        "detection: {} rigs × {} rounds, {} objects put down",
        rigs, summary.rounds, placed
    );
    println!("  Table 4.2 (px)   centre avg (var)   width avg (var)   height avg (var)   detected / placed, false");
    for (name, s) in [
        ("enalabcam", &summary.enalabcam),
        ("dualcam", &summary.dualcam),
    ] {
        let f = |e: &MeanVar| format!("{:5.2} ({:5.2})", e.mean_px, e.var_px2);
        println!(
            "  {name:<10}       {}      {}     {}      {} / {}, {}",
            f(&s.centre_error),
            f(&s.width_error),
            f(&s.height_error),
            s.detected,
            s.placed,
            s.false_regions
        );
    }
    println!("  (paper: EnalabCam 1.04 (0.88) 1.70 (4.90) 1.30 (4.46); DualCam 2.47 (2.08) 2.84 (4.13) 2.91 (6.07))");
}
