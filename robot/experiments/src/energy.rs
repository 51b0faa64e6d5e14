//! `homeseek experiments energy`: Figure 4.5 of the dissertation (section
//! 4.6.1), power against the sampling interval (a) and against the mean time
//! between still-object detections (b), for the dual-camera node with a
//! duty-cycled or an always-on low-power camera and for the single-camera
//! design.
//!
//! The curves come from the analytic model
//! ([`homeseek_dualcam::energy::average_power_mw`]). As a cross-check the
//! real node pipeline ([`homeseek_dualcam::pipeline::Pipeline`]) is driven
//! with synthetic 128 × 128 frames (a static textured scene with a little
//! sensor noise, and a new object put down every detection interval) for one
//! simulated hour at a few points of each curve, and the energy its meter
//! charged is written next to the analytic value.
//!
//! The window of (b) runs from one wake-up of the high-power part to the one
//! an hour later, so it holds whole batches only (the analytic model is a
//! steady state); the batcher's timeout is set beyond the window so that
//! every wake is a full batch, as the model assumes. Every placed report is
//! charged its result and event bytes on the radio, as the node does when it
//! publishes. The meter cannot charge the 24-byte event's reception on the
//! high-power part (the pipeline has no such call): a few µW at most.
//!
//! Two meter columns are written per design: `*_mw` is the meter's own
//! average (energy over its elapsed time, the longest time charged to any one
//! component), `*_wall_mw` is the same energy over the simulated wall time.
//! They differ where the pipeline charges the high-power part's wake-up,
//! capture and recognition on top of the deep sleep it charges for every
//! low-power sample interval: that part's charged time then exceeds the wall
//! time, so the meter's own average is too low (and the deep sleep during
//! the busy time is charged twice, which costs ≈ 1.8 mW × the busy time).

use std::path::{Path, PathBuf};

use crate::error::{refuse, During, Result};
use clap::Args;
use homeseek_dualcam::calib::Calibration;
use homeseek_dualcam::energy::{
    average_power_mw, crossover_detection_s, crossover_sampling_s, figure_4_5a, figure_4_5b,
    Design, EnergyReport, PowerProfile, Row, Workload,
};
use homeseek_dualcam::image::{bgr_from_rgb, resized};
use homeseek_dualcam::pipeline::{HighCamera, Pipeline, PipelineParams};
use homeseek_dualcam::source::Frame;
use homeseek_dualcam::wake::WakeParams;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

use serde::Serialize;

use crate::csv_out::CsvFile;
use crate::plot::{line_plot_range, Series};
use crate::summary::js;

/// `summary.json` of the energy experiment.
#[derive(Debug, Serialize)]
pub struct Summary {
    /// The power profile the model and the meter use.
    pub profile: PowerProfile,
    /// Figure 4.5's three crossovers.
    pub crossovers: Vec<Crossover>,
    pub all_crossovers_within_tolerance: bool,
    /// The node pipeline's meter against the analytic model.
    pub meter: Meter,
    pub small: bool,
    pub seed: u64,
}

/// Where two designs draw the same power.
#[derive(Debug, Serialize)]
pub struct Crossover {
    pub name: String,
    /// The analytic model's crossing, seconds (none: they do not cross).
    pub value_s: Option<f64>,
    /// The dissertation's, seconds.
    pub target_s: f64,
    pub relative_error: Option<f64>,
    pub tolerance: f64,
    pub within_tolerance: bool,
    /// The same crossing read off the meter's points.
    pub meter_points_value_s: Option<f64>,
}

/// The meter's cross-check over its simulated window.
#[derive(Debug, Serialize)]
pub struct Meter {
    pub window_s: f64,
    pub worst_relative_error_wall: f64,
    pub worst_relative_error_meter: f64,
    pub points: Vec<MeterRow>,
}

/// One design at one check point: the meter against the analytic model.
#[derive(Debug, Serialize)]
pub struct MeterRow {
    /// `sampling` (Figure 4.5a) or `detection` (4.5b).
    pub figure: &'static str,
    pub x_s: f64,
    pub design: String,
    pub analytic_mw: f64,
    pub meter_mw: f64,
    pub meter_wall_mw: f64,
    pub meter_elapsed_s: f64,
    /// Simulated wall time of the window, s.
    pub wall_s: f64,
    pub wakes: u64,
    pub placed: u64,
    pub relative_error_meter: f64,
    pub relative_error_wall: f64,
}

/// `homeseek experiments energy`
#[derive(Debug, Args)]
pub struct EnergyArgs {
    /// Where to write energy_sampling.csv, energy_detection.csv, their PNGs
    /// and summary.json.
    #[arg(long, default_value = "energy-out")]
    pub out: PathBuf,
    /// Fewer meter cross-check points (for CI); the analytic curves and the
    /// crossovers are the same.
    #[arg(long)]
    pub small: bool,
    /// Seed of the synthetic frames' noise.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
}

/// The dissertation's crossover of Figure 4.5 (a): duty-cycling pays off
/// above about this sampling interval, s.
const TARGET_SAMPLING_S: f64 = 6.0;
/// The dissertation's crossover of Figure 4.5 (b): the dual design costs
/// more than the single one below about this detection interval, s.
const TARGET_DETECTION_S: f64 = 20.0;
/// How close a reproduced crossover must be to its target, relative.
const TOLERANCE: f64 = 0.30;

/// Length of the meter's window, simulated seconds.
const HOUR_S: f64 = 3600.0;
/// Side of the low-power frames, px (the Cyclops' 128 × 128).
const LOW_PX: u32 = 128;
/// Size of the high-power frames, px (the Enalab's 640 × 480).
const HIGH_PX: (i32, i32) = (640, 480);
/// Side of a synthetic object in the low-power frames, px.
const OBJECT_PX: usize = 5;
/// Pitch of the grid of places where objects are put down, px.
const SLOT_PITCH_PX: usize = 7;
/// Objects are put down on every `SLOT_STRIDE`-th place (modulo the number
/// of places, which it is prime to), so that two objects put down one after
/// the other are never neighbours: two neighbours 2 px apart would merge into
/// one blob while both are foreground.
const SLOT_STRIDE: usize = 7;
/// Distinct noise fields cycled through, frame by frame.
const NOISE_FIELDS: usize = 7;
/// Amplitude of the sensor noise, ± levels.
const NOISE_LEVELS: u64 = 3;
/// Low-power samples before the first object is put down: one to start the
/// background, the detector's warm-up, and some margin.
const LEAD_IN_SAMPLES: f64 = 6.0;

/// Sampling intervals of Figure 4.5 (a), s: every half second from 1 to 60.
fn sampling_grid() -> Vec<f64> {
    (2..=120).map(|i| f64::from(i) * 0.5).collect()
}

/// Detection intervals of Figure 4.5 (b), 8 to 300 s: finer near the
/// crossover.
fn detection_grid() -> Vec<f64> {
    let mut v: Vec<f64> = (8..=40).map(f64::from).collect();
    v.extend((21..=50).map(|i| f64::from(i) * 2.0));
    v.extend((21..=60).map(|i| f64::from(i) * 5.0));
    v
}

/// Sampling intervals checked with the pipeline's meter, s (each divides an
/// hour).
fn sampling_checks(small: bool) -> Vec<f64> {
    if small {
        vec![4.0, 8.0, 20.0]
    } else {
        vec![
            1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0, 15.0, 20.0, 30.0, 60.0,
        ]
    }
}

/// Detection intervals checked with the pipeline's meter, s (multiples of
/// the 10 s sampling interval whose batch period divides an hour).
fn detection_checks(small: bool) -> Vec<f64> {
    if small {
        vec![15.0, 30.0]
    } else {
        vec![15.0, 20.0, 30.0, 45.0, 60.0, 90.0, 150.0, 300.0]
    }
}

/// The synthetic low-power scene: a smooth texture, objects put down on a
/// grid of places, and a few noise fields.
struct Scene {
    now: Vec<u8>,
    noise: Vec<Vec<i8>>,
    objects: usize,
}

impl Scene {
    fn new(seed: u64) -> Self {
        let n = LOW_PX as usize;
        let mut base = vec![0u8; n * n * 3];
        for y in 0..n {
            for x in 0..n {
                let (fx, fy) = (x as f64, y as f64);
                let t = (fx / 7.0).sin() * (fy / 11.0).cos();
                let u = ((fx + fy) / 13.0).sin();
                let i = (y * n + x) * 3;
                base[i] = (110.0 + 30.0 * t) as u8;
                base[i + 1] = (100.0 + 25.0 * u) as u8;
                base[i + 2] = (95.0 + 20.0 * t * u) as u8;
            }
        }
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let span = 2 * NOISE_LEVELS + 1;
        let noise = (0..NOISE_FIELDS)
            .map(|_| {
                (0..n * n * 3)
                    .map(|_| (rng.next_u64() % span) as i8 - NOISE_LEVELS as i8)
                    .collect()
            })
            .collect();
        Self {
            now: base,
            noise,
            objects: 0,
        }
    }

    /// Places there are for objects.
    fn slots() -> usize {
        let per_row = (LOW_PX as usize - OBJECT_PX) / SLOT_PITCH_PX;
        per_row * per_row
    }

    /// Puts the next object down on the next free place.
    fn put_object(&mut self) -> Result<()> {
        let per_row = (LOW_PX as usize - OBJECT_PX) / SLOT_PITCH_PX;
        if self.objects >= Self::slots() {
            refuse!(
                "the synthetic scene has room for {} objects only",
                Self::slots()
            );
        }
        let k = (self.objects * SLOT_STRIDE) % Self::slots();
        self.objects += 1;
        let (sx, sy) = (
            4 + (k % per_row) * SLOT_PITCH_PX,
            4 + (k / per_row) * SLOT_PITCH_PX,
        );
        const PALETTE: [[u8; 3]; 6] = [
            [230, 40, 40],
            [40, 220, 50],
            [40, 60, 230],
            [230, 220, 40],
            [220, 40, 220],
            [20, 20, 20],
        ];
        let c = PALETTE[k % PALETTE.len()];
        let n = LOW_PX as usize;
        for y in sy..sy + OBJECT_PX {
            for x in sx..sx + OBJECT_PX {
                let i = (y * n + x) * 3;
                self.now[i..i + 3].copy_from_slice(&c);
            }
        }
        Ok(())
    }

    /// Frame `i`: the scene with noise field `i mod NOISE_FIELDS`, RGB.
    fn frame(&self, i: u64) -> Vec<u8> {
        let noise = &self.noise[(i % NOISE_FIELDS as u64) as usize];
        self.now
            .iter()
            .zip(noise)
            .map(|(&v, &e)| (i16::from(v) + i16::from(e)).clamp(0, 255) as u8)
            .collect()
    }
}

/// The high-power camera of the simulated node: the current scene, upscaled.
struct SceneCamera {
    rgb: Vec<u8>,
    stamp_ns: u64,
}

impl HighCamera for SceneCamera {
    fn capture(&mut self) -> homeseek_dualcam::Result<Frame> {
        let low = bgr_from_rgb(LOW_PX, LOW_PX, &self.rgb)?;
        Ok(Frame {
            bgr: resized(&low, HIGH_PX.0, HIGH_PX.1)?,
            stamp_ns: self.stamp_ns,
        })
    }
}

/// What the meter saw over one window.
#[derive(Debug, Clone, Copy)]
struct MeterPoint {
    /// Energy charged over the window, mJ.
    total_mj: f64,
    /// Time the meter counted over the window, s.
    elapsed_s: f64,
    /// Simulated wall time of the window, s.
    wall_s: f64,
    /// High-power wake-ups in the window.
    wakes: u64,
    /// Placements reported in the window.
    placed: u64,
}

impl MeterPoint {
    /// The meter's own average over the window, mW.
    fn meter_mw(&self) -> f64 {
        self.total_mj / self.elapsed_s
    }

    /// The window's energy over its wall time, mW.
    fn wall_mw(&self) -> f64 {
        self.total_mj / self.wall_s
    }
}

fn ns(t_s: f64) -> u64 {
    (t_s * 1e9).round() as u64
}

/// Drives a pipeline of `design` for one simulated hour of `workload`:
/// from the start with no detections, else from its first wake-up to the
/// one an hour later.
fn meter_run(design: Design, workload: &Workload, seed: u64) -> Result<MeterPoint> {
    let ts = workload.sampling_interval_s;
    let params = PipelineParams {
        design,
        wake: WakeParams {
            batch: workload.batch,
            // Never within the window: every wake is a full batch.
            timeout_s: 100.0 * HOUR_S,
        },
        ..PipelineParams::default()
    };
    // No calibration: the pipeline maps low to high by their sizes.
    let calib = Calibration::identity([0, 0]);
    let mut pipeline = Pipeline::new(params, calib, None, PowerProfile::dissertation(), 1)?;
    let mut scene = Scene::new(seed);
    let mut cam = SceneCamera {
        rgb: Vec::new(),
        stamp_ns: 0,
    };
    let first_object_s = LEAD_IN_SAMPLES * ts;
    let mut next_object_s = workload.detection_interval_s.map(|_| first_object_s);
    let report_bytes = (workload.roo_bytes + workload.event_bytes) as usize;
    // (meter, time, wakes, placed) at the start of the window.
    let mut start: Option<(EnergyReport, f64, u64, u64)> = match workload.detection_interval_s {
        None => Some((pipeline.energy(), 0.0, 0, 0)),
        Some(_) => None,
    };
    let mut placed = 0u64;
    // Give up if the first wake-up never comes.
    let limit_s = first_object_s
        + 4.0 * HOUR_S
        + workload.detection_interval_s.unwrap_or(0.0) * f64::from(workload.batch);
    for i in 0u64.. {
        let t = i as f64 * ts;
        if t > limit_s {
            refuse!("{design:?} {workload:?}: no wake-up within {limit_s} s");
        }
        if let (Some(next), Some(td)) = (next_object_s.as_mut(), workload.detection_interval_s) {
            while *next <= t + 1e-9 {
                scene.put_object()?;
                *next += td;
            }
        }
        let rgb = scene.frame(i);
        let frame = bgr_from_rgb(LOW_PX, LOW_PX, &rgb)?;
        let stamp = ns(t);
        pipeline.feed_low(&frame, stamp)?;
        cam.rgb = rgb;
        cam.stamp_ns = stamp;
        let reports = pipeline.poll(stamp, &mut cam)?;
        for r in &reports {
            if r.placed {
                placed += 1;
                pipeline.charge_radio_tx(report_bytes);
            }
        }
        match &start {
            None if !reports.is_empty() => {
                start = Some((pipeline.energy(), t, pipeline.wakes(), placed));
            }
            Some((e0, t0, w0, p0)) if t - t0 >= HOUR_S - 1e-9 => {
                let e1 = pipeline.energy();
                return Ok(MeterPoint {
                    total_mj: e1.total_mj - e0.total_mj,
                    elapsed_s: e1.elapsed_s - e0.elapsed_s,
                    wall_s: t - t0,
                    wakes: pipeline.wakes() - w0,
                    placed: placed - p0,
                });
            }
            _ => {}
        }
    }
    unreachable!("the loop only ends by returning")
}

/// Relative difference of `a` from `b`.
fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}

fn cell(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.6}")).unwrap_or_default()
}

/// Meter results at one x of a figure, per dual design.
#[derive(Debug, Clone, Copy)]
struct Checked {
    duty: MeterPoint,
    always_on: MeterPoint,
}

fn write_csv(path: &Path, rows: &[Row], checks: &[(f64, Checked)]) -> Result<()> {
    let mut csv = CsvFile::create(
        path,
        &[
            "x_s",
            "duty_mw",
            "always_on_mw",
            "single_mw",
            "meter_duty_mw",
            "meter_duty_wall_mw",
            "meter_duty_elapsed_s",
            "meter_always_on_mw",
            "meter_always_on_wall_mw",
            "meter_always_on_elapsed_s",
            "meter_wall_s",
            "meter_wakes",
            "meter_placed",
        ],
    )?;
    for r in rows {
        let c = checks.iter().find(|(x, _)| (x - r.x_s).abs() < 1e-9);
        let mut fields = vec![
            r.x_s.to_string(),
            cell(r.duty_mw),
            cell(r.always_on_mw),
            cell(r.single_mw),
        ];
        match c {
            Some((_, c)) => fields.extend([
                format!("{:.6}", c.duty.meter_mw()),
                format!("{:.6}", c.duty.wall_mw()),
                format!("{:.3}", c.duty.elapsed_s),
                format!("{:.6}", c.always_on.meter_mw()),
                format!("{:.6}", c.always_on.wall_mw()),
                format!("{:.3}", c.always_on.elapsed_s),
                format!("{:.3}", c.duty.wall_s),
                c.duty.wakes.to_string(),
                c.duty.placed.to_string(),
            ]),
            None => fields.extend(std::iter::repeat_n(String::new(), 9)),
        }
        csv.row(&fields)?;
    }
    csv.finish()
}

fn series(rows: &[Row], f: impl Fn(&Row) -> Option<f64>) -> Vec<(f64, f64)> {
    rows.iter()
        .filter_map(|r| f(r).map(|y| (r.x_s, y)))
        .collect()
}

fn plot(
    path: &Path,
    title: &str,
    x_label: &str,
    rows: &[Row],
    checks: &[(f64, Checked)],
    with_single: bool,
) -> Result<()> {
    let mut all = vec![
        Series {
            name: "duty",
            rgb: [200, 30, 30],
            points: series(rows, |r| r.duty_mw),
        },
        Series {
            name: "always-on",
            rgb: [30, 90, 200],
            points: series(rows, |r| r.always_on_mw),
        },
    ];
    if with_single {
        all.push(Series {
            name: "single",
            rgb: [40, 150, 40],
            points: series(rows, |r| r.single_mw),
        });
    }
    all.push(Series {
        name: "meter duty",
        rgb: [240, 150, 40],
        points: checks.iter().map(|(x, c)| (*x, c.duty.wall_mw())).collect(),
    });
    all.push(Series {
        name: "meter on",
        rgb: [120, 40, 160],
        points: checks
            .iter()
            .map(|(x, c)| (*x, c.always_on.wall_mw()))
            .collect(),
    });
    let y_max = all
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.1))
        .fold(0.0f64, f64::max)
        * 1.05;
    line_plot_range(path, title, x_label, "mW", &all, y_max, None)
}

/// Where the sign of `f` changes first along `points`, by linear
/// interpolation.
fn interpolated_crossing(points: &[(f64, f64)]) -> Option<f64> {
    points.windows(2).find_map(|w| {
        let ((x0, y0), (x1, y1)) = (w[0], w[1]);
        ((y0 < 0.0) != (y1 < 0.0)).then(|| x0 + (x1 - x0) * y0 / (y0 - y1))
    })
}

/// Runs the experiment.
pub fn run(a: &EnergyArgs) -> Result<()> {
    std::fs::create_dir_all(&a.out).during(|| format!("creating {}", a.out.display()))?;
    let p = PowerProfile::dissertation();

    // (a) Sampling interval, no detections.
    let rows_a = figure_4_5a(&p, &sampling_grid());
    let mut checks_a = Vec::new();
    for ts in sampling_checks(a.small) {
        let w = Workload::dissertation(ts, None);
        checks_a.push((
            ts,
            Checked {
                duty: meter_run(Design::DutyCycled, &w, a.seed)?,
                always_on: meter_run(Design::AlwaysOn, &w, a.seed)?,
            },
        ));
    }
    // (b) Detection interval, sampling every 10 s.
    let ts_b = Workload::FIGURE_4_5B_SAMPLING_S;
    let rows_b = figure_4_5b(&p, &detection_grid());
    let mut checks_b = Vec::new();
    for td in detection_checks(a.small) {
        let w = Workload::dissertation(ts_b, Some(td));
        let objects = (HOUR_S / td).ceil() as usize + 2 * w.batch as usize;
        if objects > Scene::slots() {
            refuse!(
                "{td} s between detections needs {objects} places, the scene has {}",
                Scene::slots()
            );
        }
        checks_b.push((
            td,
            Checked {
                duty: meter_run(Design::DutyCycled, &w, a.seed)?,
                always_on: meter_run(Design::AlwaysOn, &w, a.seed)?,
            },
        ));
    }

    write_csv(&a.out.join("energy_sampling.csv"), &rows_a, &checks_a)?;
    write_csv(&a.out.join("energy_detection.csv"), &rows_b, &checks_b)?;
    plot(
        &a.out.join("energy_sampling.png"),
        "Fig 4.5a: power vs sampling interval, no detections",
        "sampling interval (s)",
        &rows_a,
        &checks_a,
        true,
    )?;
    plot(
        &a.out.join("energy_sampling_dual.png"),
        "Fig 4.5a: dual-camera designs only",
        "sampling interval (s)",
        &rows_a,
        &checks_a,
        false,
    )?;
    plot(
        &a.out.join("energy_detection.png"),
        "Fig 4.5b: power vs detection interval, 10 s sampling",
        "mean time between detections (s)",
        &rows_b,
        &checks_b,
        true,
    )?;

    // Crossovers of the analytic model.
    let lo_hi_a = (1.0, 60.0);
    let lo_hi_b = (1.0, 600.0);
    let cross_a = crossover_sampling_s(
        &p,
        &Workload::dissertation(10.0, None),
        lo_hi_a.0,
        lo_hi_a.1,
    );
    let base_b = Workload::dissertation(ts_b, Some(60.0));
    let cross_b_duty = crossover_detection_s(&p, Design::DutyCycled, &base_b, lo_hi_b.0, lo_hi_b.1);
    let cross_b_on = crossover_detection_s(&p, Design::AlwaysOn, &base_b, lo_hi_b.0, lo_hi_b.1);
    // The same crossovers read off the meter's points (against the analytic
    // single-camera design in (b): the pipeline is a dual-camera node).
    let meter_a = interpolated_crossing(
        &checks_a
            .iter()
            .map(|(x, c)| (*x, c.duty.wall_mw() - c.always_on.wall_mw()))
            .collect::<Vec<_>>(),
    );
    let single_b = |td: f64| {
        average_power_mw(
            &p,
            Design::SingleCamera,
            &Workload::dissertation(ts_b, Some(td)),
        )
    };
    let mut meter_b_duty_pts = Vec::new();
    let mut meter_b_on_pts = Vec::new();
    for (td, c) in &checks_b {
        let s = single_b(*td)?;
        meter_b_duty_pts.push((*td, c.duty.wall_mw() - s));
        meter_b_on_pts.push((*td, c.always_on.wall_mw() - s));
    }
    let crossover = |name: &str, value: Option<f64>, target: f64, meter: Option<f64>| {
        let err = value.map(|v| rel(v, target));
        Crossover {
            name: name.to_string(),
            value_s: value,
            target_s: target,
            relative_error: err,
            tolerance: TOLERANCE,
            within_tolerance: err.is_some_and(|e| e <= TOLERANCE),
            meter_points_value_s: meter,
        }
    };
    let crossovers = vec![
        crossover(
            "sampling: duty-cycled = always-on",
            cross_a,
            TARGET_SAMPLING_S,
            meter_a,
        ),
        crossover(
            "detection: duty-cycled dual = single camera",
            cross_b_duty,
            TARGET_DETECTION_S,
            interpolated_crossing(&meter_b_duty_pts),
        ),
        crossover(
            "detection: always-on dual = single camera",
            cross_b_on,
            TARGET_DETECTION_S,
            interpolated_crossing(&meter_b_on_pts),
        ),
    ];

    // Meter against analytic at every check point.
    let mut meter_rows = Vec::new();
    let mut worst_wall = 0.0f64;
    let mut worst_meter = 0.0f64;
    for (fig, checks, workload) in [
        (
            "sampling",
            &checks_a,
            &(|x: f64| Workload::dissertation(x, None)) as &dyn Fn(f64) -> Workload,
        ),
        ("detection", &checks_b, &|x: f64| {
            Workload::dissertation(ts_b, Some(x))
        }),
    ] {
        for (x, c) in checks.iter() {
            for (design, m) in [
                (Design::DutyCycled, c.duty),
                (Design::AlwaysOn, c.always_on),
            ] {
                let analytic = average_power_mw(&p, design, &workload(*x))?;
                let (e_wall, e_meter) = (rel(m.wall_mw(), analytic), rel(m.meter_mw(), analytic));
                worst_wall = worst_wall.max(e_wall);
                worst_meter = worst_meter.max(e_meter);
                meter_rows.push(MeterRow {
                    figure: fig,
                    x_s: *x,
                    design: format!("{design:?}"),
                    analytic_mw: analytic,
                    meter_mw: m.meter_mw(),
                    meter_wall_mw: m.wall_mw(),
                    meter_elapsed_s: m.elapsed_s,
                    wall_s: m.wall_s,
                    wakes: m.wakes,
                    placed: m.placed,
                    relative_error_meter: e_meter,
                    relative_error_wall: e_wall,
                });
            }
        }
    }
    let all_within = crossovers.iter().all(|c| c.within_tolerance);
    let summary = Summary {
        profile: p,
        all_crossovers_within_tolerance: all_within,
        meter: Meter {
            window_s: HOUR_S,
            worst_relative_error_wall: worst_wall,
            worst_relative_error_meter: worst_meter,
            points: meter_rows,
        },
        crossovers,
        small: a.small,
        seed: a.seed,
    };
    crate::summary::write(&a.out.join("summary.json"), &summary)?;

    println!("energy (Figure 4.5), output in {}", a.out.display());
    for c in &summary.crossovers {
        println!(
            "  {}: {} (target {} s, within {:.0} %: {}; from the meter's points: {})",
            c.name,
            c.value_s.map_or("none".into(), |v| format!("{v:.2} s")),
            js(&c.target_s),
            TOLERANCE * 100.0,
            c.within_tolerance,
            c.meter_points_value_s
                .map_or("none".into(), |v| format!("{v:.2} s")),
        );
    }
    println!(
        "  meter vs analytic over {} points: worst {:.3} % (energy over wall time), {:.3} % (meter's own average)",
        summary.meter.points.len(),
        worst_wall * 100.0,
        worst_meter * 100.0
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn objects_stand_out_and_noise_does_not() {
        let mut s = Scene::new(3);
        let base = s.now.clone();
        let f0 = s.frame(0);
        let worst = f0
            .iter()
            .zip(&base)
            .map(|(&a, &b)| (i16::from(a) - i16::from(b)).abs())
            .max()
            .unwrap();
        assert!(worst <= NOISE_LEVELS as i16);
        s.put_object().unwrap();
        let f1 = s.frame(0);
        let changed = f0
            .chunks(3)
            .zip(f1.chunks(3))
            .filter(|(a, b)| a != b)
            .count();
        assert_eq!(changed, OBJECT_PX * OBJECT_PX);
    }

    #[test]
    fn every_place_is_used_once() {
        let mut s = Scene::new(1);
        for _ in 0..Scene::slots() {
            s.put_object().unwrap();
        }
        assert!(s.put_object().is_err());
        let per_row = (LOW_PX as usize - OBJECT_PX) / SLOT_PITCH_PX;
        let base = Scene::new(1).now;
        let n = LOW_PX as usize;
        for k in 0..Scene::slots() {
            let (x, y) = (
                4 + (k % per_row) * SLOT_PITCH_PX,
                4 + (k / per_row) * SLOT_PITCH_PX,
            );
            let i = (y * n + x) * 3;
            assert_ne!(s.now[i..i + 3], base[i..i + 3], "place {k} unused");
        }
    }

    #[test]
    fn crossing_is_interpolated() {
        assert_eq!(interpolated_crossing(&[(0.0, -1.0), (2.0, 1.0)]), Some(1.0));
        assert_eq!(interpolated_crossing(&[(0.0, 1.0), (2.0, 1.0)]), None);
    }
}
