//! Throughput of the dual-camera node's vision on one core (OpenCV is held
//! to one thread): the low-power still-object detector's frames per second
//! at the Cyclops' 128 × 128 and at 640 × 480, and recognition latency per
//! region for each method (colour only, SIFT only, the cascade of
//! Algorithm 1) with a small model trained on photo crops.
//!
//! A recognition here is what the node does with one region: its hue
//! histogram, Algorithm 1, and the region's SIFT descriptors plus the
//! matches against cluster representatives when, and only when, the method
//! asks for a SIFT comparison (as on the iMote2: colour-only recognition
//! never pays for SIFT).

use std::cell::RefCell;
use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use homeseek_dualcam::cluster::SampleId;
use homeseek_dualcam::detect::{DetectParams, StillDetector};
use homeseek_dualcam::features::{hue_histogram, Sift, SiftParams, RECOGNITION_HUE_MASK};
use homeseek_dualcam::image::{bgr_from_rgb, crop, read, resized, PxRect};
use homeseek_dualcam::model::{Descriptors, LabelledSample, Model};
use homeseek_dualcam::recognise::{Method, RecogniseParams};
use opencv::core::Mat;
use rand::{Rng, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// Debian's `opencv-doc` sample photos.
const PHOTOS: &str = "/usr/share/doc/opencv-doc/examples/data";

/// Frames cycled through by the detector benchmark.
const FRAMES: usize = 16;

fn one_core() {
    opencv::core::set_num_threads(1).expect("set_num_threads");
}

/// `FRAMES` frames of `w × h`: a smooth texture with ±3 levels of noise and
/// a blob (a tenth of the width) crossing the scene.
fn scene_frames(w: usize, h: usize) -> Vec<Mat> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(w as u64 * 31 + h as u64);
    let side = (w / 10).max(4);
    (0..FRAMES)
        .map(|k| {
            let bx = (k * (w - side)) / FRAMES;
            let by = h / 3 + (k % 4) * side / 4;
            let mut rgb = vec![0u8; w * h * 3];
            for y in 0..h {
                for x in 0..w {
                    let (fx, fy) = (x as f64 * 128.0 / w as f64, y as f64 * 128.0 / h as f64);
                    let t = (fx / 7.0).sin() * (fy / 11.0).cos();
                    let u = ((fx + fy) / 13.0).sin();
                    let i = (y * w + x) * 3;
                    let mut px = [110.0 + 30.0 * t, 100.0 + 25.0 * u, 95.0 + 20.0 * t * u];
                    if (bx..bx + side).contains(&x) && (by..by + side).contains(&y) {
                        px = [220.0, 60.0, 40.0];
                    }
                    for c in 0..3 {
                        let noise = (rng.next_u64() % 7) as f64 - 3.0;
                        rgb[i + c] = (px[c] + noise).clamp(0.0, 255.0) as u8;
                    }
                }
            }
            bgr_from_rgb(w as u32, h as u32, &rgb).expect("frame")
        })
        .collect()
}

fn bench_detector(c: &mut Criterion) {
    one_core();
    let mut g = c.benchmark_group("still_detector_feed");
    g.throughput(Throughput::Elements(1));
    for (w, h) in [(128usize, 128usize), (640, 480)] {
        let frames = scene_frames(w, h);
        let mut det = StillDetector::new(DetectParams::default(), 1).expect("detector");
        let mut stamp_ns = 0u64;
        let mut k = 0usize;
        // Past the first frame (background start) and the warm-up.
        for f in &frames[..5] {
            stamp_ns += 1_000_000_000;
            det.feed(f, stamp_ns).expect("feed");
        }
        g.bench_function(format!("{w}x{h}"), |b| {
            b.iter(|| {
                stamp_ns += 1_000_000_000;
                k = (k + 1) % FRAMES;
                det.feed(&frames[k], stamp_ns).expect("feed")
            })
        });
        let s = det.stats();
        eprintln!(
            "detector {w}x{h}: {} frames, {} restarts, {} placed, {} transient tracks",
            s.frames, s.restarts, s.placed, s.transient_tracks
        );
    }
    g.finish();
}

/// Photos standing for objects: tag, file.
const OBJECTS: [(&str, &str); 6] = [
    ("fruits", "fruits.jpg"),
    ("baboon", "baboon.jpg"),
    ("butterfly", "butterfly.jpg"),
    ("fish", "HappyFish.jpg"),
    ("smarties", "smarties.png"),
    ("starry", "starry_night.jpg"),
];

/// Side of a region, px (an object in a 640 × 480 high-power image).
const REGION_PX: f64 = 120.0;

/// Regions cut from each photo (resized to 640 × 480): the first
/// `TRAIN_PER_OBJECT` train the model, the rest are recognised.
fn regions(photo: &Mat) -> Vec<Mat> {
    let offsets = [
        (100.0, 80.0),
        (260.0, 180.0),
        (400.0, 120.0),
        (180.0, 300.0),
        (140.0, 110.0),
        (300.0, 220.0),
        (430.0, 300.0),
    ];
    offsets
        .iter()
        .map(|&(x, y)| {
            crop(
                photo,
                &PxRect {
                    x,
                    y,
                    w: REGION_PX,
                    h: REGION_PX,
                },
            )
            .expect("crop")
        })
        .collect()
}

/// Training regions per object (the others are queries).
const TRAIN_PER_OBJECT: usize = 4;

/// A query region, ready for recognition.
struct Query {
    region: Mat,
    tag: &'static str,
}

/// Trains a model on photo crops; returns it and the held-out regions.
fn trained(sift: &mut Sift) -> (Model, Vec<Query>) {
    let mut labelled = Vec::new();
    let mut queries = Vec::new();
    let mut stamp_ns = 1;
    for (tag, file) in OBJECTS {
        let photo = read(&Path::new(PHOTOS).join(file)).expect("photo");
        let photo = resized(&photo, 640, 480).expect("resize");
        for (i, region) in regions(&photo).into_iter().enumerate() {
            if i < TRAIN_PER_OBJECT {
                labelled.push(LabelledSample {
                    tag: tag.to_string(),
                    hist: hue_histogram(&region, RECOGNITION_HUE_MASK).expect("hist"),
                    sift: Some(sift.describe(&region).expect("sift")),
                    stamp_ns,
                });
                stamp_ns += 1;
            } else {
                queries.push(Query { region, tag });
            }
        }
    }
    let (model, _) = Model::train(labelled, None, 7, RecogniseParams::default()).expect("training");
    (model, queries)
}

/// What one recognition did: its best tag and the SIFT comparisons made.
fn recognise_region(
    model: &Model,
    sift: &RefCell<Sift>,
    method: Method,
    region: &Mat,
) -> (Option<String>, usize) {
    let hist = hue_histogram(region, RECOGNITION_HUE_MASK).expect("hist");
    // The region's descriptors, computed on the first SIFT comparison.
    let mut desc: Option<Descriptors> = None;
    let samples = model.samples();
    let mut matcher = |rep: SampleId| -> u32 {
        let Some(s) = samples.iter().find(|s| s.id == rep) else {
            return 0;
        };
        let Some(d) = &s.sift else { return 0 };
        let mine = desc.get_or_insert_with(|| sift.borrow_mut().describe(region).expect("sift"));
        sift.borrow().match_count(mine, d).expect("match")
    };
    let rec = model
        .recognise(&hist, method, &mut matcher)
        .expect("recognise");
    (rec.best_tag().map(str::to_string), rec.sift_calls)
}

fn bench_recognition(c: &mut Criterion) {
    one_core();
    let mut sift = Sift::new(SiftParams::default()).expect("sift");
    let (model, queries) = trained(&mut sift);
    let sift = RefCell::new(sift);
    let mut g = c.benchmark_group("recognise_per_region");
    g.throughput(Throughput::Elements(1));
    for (name, method) in [
        ("colour", Method::Colour),
        ("sift", Method::Sift),
        ("cascade", Method::Cascade),
    ] {
        let mut correct = 0;
        let mut sift_calls = 0;
        for q in &queries {
            let (best, calls) = recognise_region(&model, &sift, method, &q.region);
            correct += usize::from(best.as_deref() == Some(q.tag));
            sift_calls += calls;
        }
        eprintln!(
            "{name}: {correct}/{} held-out regions recognised, {:.2} SIFT comparisons per region",
            queries.len(),
            sift_calls as f64 / queries.len() as f64
        );
        let mut k = 0usize;
        g.bench_function(name, |b| {
            b.iter(|| {
                k = (k + 1) % queries.len();
                recognise_region(&model, &sift, method, &queries[k].region)
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench_detector, bench_recognition);
criterion_main!(benches);
