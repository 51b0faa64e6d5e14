use super::*;
use crate::source::{CaptureSource, FrameSource, SourceSpec};

/// A static textured scene with per-frame sensor noise.
struct Synth {
    base: Mat,
    seed: u64,
}

impl Synth {
    fn new(w: i32, h: i32) -> Self {
        let mut base =
            Mat::new_rows_cols_with_default(h, w, core::CV_8UC3, Scalar::all(0.0)).unwrap();
        core::randu(&mut base, &Scalar::all(60.0), &Scalar::all(140.0)).unwrap();
        let mut blurred = Mat::default();
        imgproc::gaussian_blur_def(&base, &mut blurred, Size::new(7, 7), 2.0).unwrap();
        Self {
            base: blurred,
            seed: 1,
        }
    }
    fn frame(&mut self, boxes: &[(Rect, [f64; 3])]) -> Mat {
        let mut f = self.base.clone();
        for (r, c) in boxes {
            imgproc::rectangle(
                &mut f,
                *r,
                Scalar::new(c[0], c[1], c[2], 0.0),
                -1,
                imgproc::LINE_8,
                0,
            )
            .unwrap();
        }
        self.seed += 1;
        core::set_rng_seed(self.seed as i32).unwrap();
        let mut noise =
            Mat::new_rows_cols_with_default(f.rows(), f.cols(), core::CV_16SC3, Scalar::all(0.0))
                .unwrap();
        core::randn(&mut noise, &Scalar::all(0.0), &Scalar::all(3.0)).unwrap();
        let mut f16 = Mat::default();
        f.convert_to(&mut f16, core::CV_16SC3, 1.0, 0.0).unwrap();
        let mut sum = Mat::default();
        core::add(&f16, &noise, &mut sum, &core::no_array(), -1).unwrap();
        let mut out = Mat::default();
        sum.convert_to(&mut out, core::CV_8UC3, 1.0, 0.0).unwrap();
        out
    }
}

const S: u64 = 1_000_000_000;

fn run(
    det: &mut StillDetector,
    synth: &mut Synth,
    frames: impl Iterator<Item = (u64, Vec<(Rect, [f64; 3])>)>,
) -> Vec<Detection> {
    let mut out = Vec::new();
    for (t, boxes) in frames {
        out.extend(det.feed(&synth.frame(&boxes), t * S).unwrap());
    }
    out
}

#[test]
fn an_object_left_is_placed_with_its_region_then_taken() {
    let mut det = StillDetector::new(DetectParams::default(), 1).unwrap();
    let mut synth = Synth::new(128, 128);
    let cup = (Rect::new(40, 50, 12, 10), [30.0, 40.0, 200.0]);
    // Sampled every 2 s: empty for 20 s, the cup from 20 s to 80 s.
    let events = run(
        &mut det,
        &mut synth,
        (0..60).map(|i| {
            let t = i * 2;
            (
                t,
                if (20..80).contains(&t) {
                    vec![cup]
                } else {
                    vec![]
                },
            )
        }),
    );
    assert_eq!(events.len(), 2, "{events:?}");
    match &events[0] {
        Detection::Placed {
            id,
            region,
            since_ns,
            stamp_ns,
        } => {
            assert_eq!(*id, 1);
            assert_eq!(
                *region,
                PxRect {
                    x: 40.0,
                    y: 50.0,
                    w: 12.0,
                    h: 10.0
                }
            );
            assert_eq!(*since_ns, 20 * S);
            assert!(*stamp_ns >= 30 * S && *stamp_ns <= 34 * S, "{stamp_ns}");
        }
        e => panic!("{e:?}"),
    }
    match &events[1] {
        Detection::Taken { id, stamp_ns, .. } => {
            assert_eq!(*id, 1);
            assert!(*stamp_ns >= 86 * S && *stamp_ns <= 90 * S, "{stamp_ns}");
        }
        e => panic!("{e:?}"),
    }
    assert!(det.placed().is_empty());
    assert_eq!(det.stats().placed, 1);
    assert_eq!(det.stats().taken, 1);
}

#[test]
fn people_walking_or_pausing_are_not_objects() {
    let mut det = StillDetector::new(DetectParams::default(), 1).unwrap();
    let mut synth = Synth::new(128, 128);
    let coat = [120.0, 40.0, 40.0];
    let events = run(
        &mut det,
        &mut synth,
        (0..80).map(|i| {
            let t = i * 2;
            let boxes = match t {
                // Walks across, 9 px a sample.
                10..=36 => vec![(Rect::new(((t - 10) * 9 / 2) as i32, 30, 14, 40), coat)],
                // Stands for 60 s, swaying a pixel or two.
                40..=100 => {
                    let sway = [0, 1, 2, 1, 0, -1][(i % 6) as usize];
                    vec![(Rect::new(60 + sway, 30, 14, 40 + sway.abs()), coat)]
                }
                _ => vec![],
            };
            (t, boxes)
        }),
    );
    assert!(events.is_empty(), "{events:?}");
    assert!(det.stats().transient_tracks > 0);
}

#[test]
fn switching_a_light_restarts_the_background_and_reports_nothing() {
    let mut det = StillDetector::new(DetectParams::default(), 1).unwrap();
    let mut synth = Synth::new(64, 64);
    for i in 0..10 {
        det.feed(&synth.frame(&[]), i * 2 * S).unwrap();
    }
    let dark = synth.frame(&[]);
    let mut dimmer = Mat::default();
    dark.convert_to(&mut dimmer, core::CV_8UC3, 0.5, 0.0)
        .unwrap();
    let restarts = det.stats().restarts;
    for i in 10..30 {
        let f = synth.frame(&[]);
        let mut d = Mat::default();
        f.convert_to(&mut d, core::CV_8UC3, 0.5, 0.0).unwrap();
        assert!(det.feed(&d, i * 2 * S).unwrap().is_empty());
    }
    assert_eq!(det.stats().restarts, restarts + 1);
}

#[test]
fn bad_frames_and_parameters_are_refused_by_name() {
    let mut det = StillDetector::new(DetectParams::default(), 1).unwrap();
    let grey = Mat::new_rows_cols_with_default(8, 8, core::CV_8UC1, Scalar::all(0.0)).unwrap();
    assert!(det
        .feed(&grey, 0)
        .unwrap_err()
        .to_string()
        .contains("CV_8UC3"));
    assert!(det.feed(&Mat::default(), 0).is_err());
    let p = DetectParams {
        alpha: 0.0,
        ..DetectParams::default()
    };
    assert!(StillDetector::new(p, 1)
        .unwrap_err()
        .to_string()
        .contains("detect.alpha"));
    let p = DetectParams {
        morph_px: 4,
        ..DetectParams::default()
    };
    assert!(StillDetector::new(p, 1)
        .unwrap_err()
        .to_string()
        .contains("morph_px"));
}

/// Real footage: Debian's `vtest.avi` (people walking in a hall, 10 frames
/// a second), sampled every fifth frame.
fn vtest(mut paste: impl FnMut(f64, &mut Mat)) -> Vec<(f64, Detection)> {
    let path = crate::testdata("vtest.avi");
    let mut src = CaptureSource::open(SourceSpec::File(path), Box::new(|| 0)).unwrap();
    let mut det = StillDetector::new(DetectParams::default(), 1).unwrap();
    let mut out = Vec::new();
    let mut n = 0;
    while let Some(mut f) = src.next().unwrap() {
        n += 1;
        if n % 5 != 0 {
            continue;
        }
        let t_s = f.stamp_ns as f64 / 1e9;
        paste(t_s, &mut f.bgr);
        for d in det.feed(&f.bgr, f.stamp_ns).unwrap() {
            out.push((t_s, d));
        }
    }
    out
}

#[test]
fn people_walking_in_real_footage_are_not_objects() {
    let events = vtest(|_, _| {});
    assert!(events.is_empty(), "{events:?}");
}

#[test]
fn an_object_pasted_into_real_footage_and_left_for_30_s_is_reported_within_3_px() {
    let photo = crate::image::read(&crate::testdata("baboon.jpg")).unwrap();
    let object = crate::image::resized(&photo, 44, 30).unwrap();
    let at = Rect::new(600, 420, 44, 30);
    let events = vtest(|t, frame| {
        if (20.0..50.0).contains(&t) {
            let mut roi = Mat::roi_mut(frame, at).unwrap();
            object.copy_to(&mut roi).unwrap();
        }
    });
    let placed: Vec<_> = events
        .iter()
        .filter(|(_, d)| matches!(d, Detection::Placed { .. }))
        .collect();
    assert_eq!(placed.len(), 1, "{events:?}");
    let (t, Detection::Placed { region, .. }) = placed[0] else {
        unreachable!()
    };
    assert!(*t < 50.0);
    let (cx, cy) = region.centre();
    assert!(
        (cx - 622.0).abs() <= 3.0 && (cy - 435.0).abs() <= 3.0,
        "{region:?}"
    );
    assert!(
        (region.w - 44.0).abs() <= 3.0 && (region.h - 30.0).abs() <= 3.0,
        "{region:?}"
    );
    assert!(
        events
            .iter()
            .any(|(t, d)| matches!(d, Detection::Taken { id: 1, .. }) && *t > 50.0),
        "{events:?}"
    );
}
