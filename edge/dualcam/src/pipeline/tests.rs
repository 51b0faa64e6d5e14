use super::*;
use crate::calib::Affine;
use opencv::core::{self, Rect, Scalar, Size};
use opencv::imgproc;

const S: u64 = 1_000_000_000;

fn scene(boxes: &[Rect], seed: i32) -> Mat {
    core::set_rng_seed(7).unwrap();
    let mut base =
        Mat::new_rows_cols_with_default(96, 128, core::CV_8UC3, Scalar::all(0.0)).unwrap();
    core::randu(&mut base, &Scalar::all(60.0), &Scalar::all(140.0)).unwrap();
    let mut f = Mat::default();
    imgproc::gaussian_blur_def(&base, &mut f, Size::new(7, 7), 2.0).unwrap();
    for r in boxes {
        imgproc::rectangle(
            &mut f,
            *r,
            Scalar::new(30.0, 40.0, 210.0, 0.0),
            -1,
            imgproc::LINE_8,
            0,
        )
        .unwrap();
    }
    core::set_rng_seed(seed).unwrap();
    let mut noise =
        Mat::new_rows_cols_with_default(96, 128, core::CV_16SC3, Scalar::all(0.0)).unwrap();
    core::randn(&mut noise, &Scalar::all(0.0), &Scalar::all(2.0)).unwrap();
    let mut f16 = Mat::default();
    f.convert_to(&mut f16, core::CV_16SC3, 1.0, 0.0).unwrap();
    let mut sum = Mat::default();
    core::add(&f16, &noise, &mut sum, &core::no_array(), -1).unwrap();
    let mut out = Mat::default();
    sum.convert_to(&mut out, core::CV_8UC3, 1.0, 0.0).unwrap();
    out
}

/// The high-power camera: the same scene at 5× (what the calibration
/// maps to).
struct Big(Vec<Rect>);
impl HighCamera for Big {
    fn capture(&mut self) -> Result<Frame> {
        let low = scene(&self.0, 99);
        Ok(Frame {
            bgr: resized(&low, 640, 480)?,
            stamp_ns: 0,
        })
    }
}

/// The calibration of [`Big`]: the low image scaled 5×.
fn five_times() -> Calibration {
    Calibration {
        low_px: [128, 96],
        high_px: [640, 480],
        affine: Affine::scaling((128, 96), (640, 480)),
        fit: None,
        planes: Vec::new(),
    }
}

fn pipeline(batch: u32, budget_mj: Option<f64>) -> Pipeline {
    let mut p = PipelineParams::default();
    p.wake.batch = batch;
    p.budget_mj = budget_mj;
    Pipeline::new(p, five_times(), None, PowerProfile::dissertation(), 7).unwrap()
}

/// Plays `boxes_at(t)` every 2 s for `secs`, returning every report.
fn play(p: &mut Pipeline, secs: u64, boxes_at: impl Fn(u64) -> Vec<Rect>) -> Vec<Report> {
    let mut out = Vec::new();
    for t in (0..secs).step_by(2) {
        let boxes = boxes_at(t);
        p.feed_low(&scene(&boxes, t as i32 + 1), t * S).unwrap();
        out.extend(p.poll(t * S, &mut Big(boxes)).unwrap());
    }
    out
}

#[test]
fn without_a_model_a_placement_is_reported_unknown_with_its_crop_mapped_into_the_high_image() {
    let mut p = pipeline(1, None);
    let cup = Rect::new(40, 30, 12, 10);
    let r = play(&mut p, 40, |t| if t >= 10 { vec![cup] } else { vec![] });
    assert_eq!(r.len(), 1, "{r:?}");
    assert!(r[0].placed);
    assert_eq!(
        r[0].local_id, 7,
        "local ids continue from where the node was"
    );
    assert_eq!(r[0].tags, vec![(UNKNOWN_TAG.to_string(), 1.0)]);
    assert_eq!(
        r[0].roo,
        PxRect {
            x: 200.0,
            y: 150.0,
            w: 60.0,
            h: 50.0
        }
    );
    let crop = crate::image::decode(r[0].crop_jpeg.as_ref().unwrap()).unwrap();
    assert_eq!(
        crate::image::size_px(&crop),
        [68, 58],
        "the region and a 4 px margin"
    );
    assert!(r[0].scene_jpeg.is_some());
    assert_eq!(p.wakes(), 1);
}

#[test]
fn detections_wait_for_a_batch_and_a_taken_object_names_its_placement() {
    let mut p = pipeline(2, None);
    let a = Rect::new(20, 20, 12, 10);
    let b = Rect::new(80, 50, 10, 12);
    let r = play(&mut p, 100, |t| {
        let mut v = Vec::new();
        if (10..70).contains(&t) {
            v.push(a);
        }
        if t >= 30 {
            v.push(b);
        }
        v
    });
    // a is confirmed at 20 s but waits for b (confirmed at 40 s): one
    // wake for both; a's removal then waits for the timeout or a query.
    assert_eq!(r.len(), 2, "{r:?}");
    assert_eq!(p.wakes(), 1);
    assert_eq!(p.pending(), 1, "the removal waits for a batch");
    let q = p.wake_for_query(200 * S, &mut Big(vec![b])).unwrap();
    assert_eq!(q.len(), 1);
    assert!(!q[0].placed);
    let placed_a = r.iter().find(|x| x.roo.x < 150.0).unwrap();
    assert_eq!(q[0].placed_local_id, Some(placed_a.local_id));
    assert_eq!(p.last_wake(), Some(Reason::Query));
    let e = p.energy();
    let sum: f64 = e.by_state.iter().map(|s| s.1).sum();
    assert!((sum - e.total_mj).abs() < 1e-6 * e.total_mj.max(1.0));
    assert!(e
        .by_state
        .iter()
        .any(|(s, mj)| *s == "imote2_recognise" && *mj > 0.0));
}

#[test]
fn tag_threshold_rises_as_the_battery_runs_low() {
    let mut p = pipeline(1, Some(2_000.0));
    assert!((p.th_tag() - 0.3).abs() < 1e-12);
    play(&mut p, 200, |_| vec![]);
    let left = p.energy().remaining_fraction.unwrap();
    assert!(left < 0.3, "{left}");
    assert!(p.th_tag() > 0.3, "{}", p.th_tag());
}

#[test]
fn feedback_without_a_model_or_on_an_unknown_event_is_refused_by_name() {
    let mut p = pipeline(1, None);
    let e = p
        .apply_feedback(&Feedback::Is {
            local_id: 3,
            tag: "cup".into(),
        })
        .unwrap_err();
    assert!(e.to_string().contains("event 3"), "{e}");
    let bad = PipelineParams {
        jpeg_quality: 0,
        ..PipelineParams::default()
    };
    assert!(Pipeline::new(
        bad,
        Calibration::identity([0, 0]),
        None,
        PowerProfile::dissertation(),
        1
    )
    .is_err());
}

/// The high image of `low_box` painted `bgr` on the test's surface (as
/// [`Big`] sees it), under a light scaling the channels by `light`.
fn lit(low_box: Rect, bgr: [f64; 3], light: [f64; 3]) -> Mat {
    let mut high = resized(&scene(&[], 99), 640, 480).unwrap();
    let r = Rect::new(
        low_box.x * 5,
        low_box.y * 5,
        low_box.width * 5,
        low_box.height * 5,
    );
    imgproc::rectangle(
        &mut high,
        r,
        Scalar::new(bgr[0], bgr[1], bgr[2], 0.0),
        -1,
        imgproc::LINE_8,
        0,
    )
    .unwrap();
    let mut out = Mat::default();
    core::multiply(
        &high,
        &Scalar::new(light[0], light[1], light[2], 0.0),
        &mut out,
        1.0,
        -1,
    )
    .unwrap();
    out
}

/// A high-power camera showing one object under one light.
struct Lit(Rect, [f64; 3], [f64; 3]);
impl HighCamera for Lit {
    fn capture(&mut self) -> Result<Frame> {
        Ok(Frame {
            bgr: lit(self.0, self.1, self.2),
            stamp_ns: 0,
        })
    }
}

const WHITE: [f64; 3] = [1.0, 1.0, 1.0];
/// A light with little green: an orange object looks coral under it.
const MAGENTA_LIGHT: [f64; 3] = [1.0, 0.6, 1.0];
const ORANGE: [f64; 3] = [30.0, 120.0, 220.0];

fn roo_of(low_box: Rect) -> PxRect {
    PxRect {
        x: f64::from(low_box.x * 5),
        y: f64::from(low_box.y * 5),
        w: f64::from(low_box.width * 5),
        h: f64::from(low_box.height * 5),
    }
}

#[test]
fn light_adapted_features_take_the_ring_just_outside_the_region() {
    let cup = Rect::new(40, 30, 12, 10);
    let mut sift = Sift::new(SiftParams::default()).unwrap();
    let mut features = |light, colour| {
        region_features(
            &mut sift,
            &lit(cup, ORANGE, light),
            &roo_of(cup),
            0.15,
            colour,
            RECOGNITION_HUE_MASK,
        )
        .unwrap()
        .0
    };
    let white = features(WHITE, Colour::LightAdapted);
    // The object fills its region: adapting to a ring inside it would grey
    // the object out; the ring outside is the surface.
    assert!((white.iter().sum::<f32>() - 1.0).abs() < 1e-5, "{white:?}");
    assert_eq!(features(MAGENTA_LIGHT, Colour::LightAdapted), white);
    assert_ne!(
        features(MAGENTA_LIGHT, Colour::Camera),
        features(WHITE, Colour::Camera)
    );
    let e = region_features(
        &mut sift,
        &lit(cup, ORANGE, WHITE),
        &roo_of(cup),
        0.5,
        Colour::Camera,
        RECOGNITION_HUE_MASK,
    )
    .unwrap_err();
    assert!(e.to_string().contains("feature_inset"), "{e}");
}

/// A node whose model, trained in `colour` under white light on orange
/// and coral objects, sees an orange cup under [`MAGENTA_LIGHT`]: the
/// best tag it reports.
fn best_tag_under_magenta_light(colour: Colour) -> String {
    let cup = Rect::new(40, 30, 12, 10);
    let mut sift = Sift::new(SiftParams::default()).unwrap();
    let mut labelled = Vec::new();
    for (tag, greens) in [
        ("orange", [100.0, 120.0, 140.0]),
        ("coral", [64.0, 74.0, 84.0]),
    ] {
        for g in greens {
            let (hist, _) = region_features(
                &mut sift,
                &lit(cup, [30.0, g, 220.0], WHITE),
                &roo_of(cup),
                0.15,
                colour,
                RECOGNITION_HUE_MASK,
            )
            .unwrap();
            labelled.push(crate::model::LabelledSample {
                tag: tag.to_string(),
                hist,
                sift: None,
                stamp_ns: 0,
            });
        }
    }
    let (model, _) = Model::train_in(
        colour,
        labelled,
        None,
        1,
        crate::recognise::RecogniseParams::default(),
    )
    .unwrap();
    let mut params = PipelineParams::default();
    params.wake.batch = 1;
    params.method = Method::Colour;
    let mut p = Pipeline::new(
        params,
        five_times(),
        Some(model),
        PowerProfile::dissertation(),
        1,
    )
    .unwrap();
    let mut reports = Vec::new();
    for t in (0..40).step_by(2) {
        let boxes = if t >= 10 { vec![cup] } else { vec![] };
        p.feed_low(&scene(&boxes, t as i32 + 1), t * S).unwrap();
        reports.extend(p.poll(t * S, &mut Lit(cup, ORANGE, MAGENTA_LIGHT)).unwrap());
    }
    assert_eq!(reports.len(), 1, "{reports:?}");
    reports[0].tags[0].0.clone()
}

#[test]
fn a_node_recognises_in_the_colour_its_model_was_trained_in() {
    // In the camera's colour the light turns the orange cup coral …
    assert_eq!(best_tag_under_magenta_light(Colour::Camera), "coral");
    // … adapted to the surface around it, it stays orange.
    assert_eq!(best_tag_under_magenta_light(Colour::LightAdapted), "orange");
}
