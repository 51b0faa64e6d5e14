use opencv::core::Scalar;

use super::*;
use crate::image::read;

use crate::testdata;

fn solid(b: f64, g: f64, r: f64) -> Mat {
    Mat::new_rows_cols_with_default(20, 30, core::CV_8UC3, Scalar::new(b, g, r, 0.0)).unwrap()
}

#[test]
fn hue_histograms_put_colours_in_their_bins_and_ignore_grey() {
    let red = hue_histogram(&solid(20.0, 20.0, 220.0), RECOGNITION_HUE_MASK).unwrap();
    assert_eq!(red.len(), HUE_BINS);
    assert!((red[0] - 1.0).abs() < 1e-6, "{red:?}");
    let blue = hue_histogram(&solid(220.0, 20.0, 20.0), RECOGNITION_HUE_MASK).unwrap();
    // OpenCV hue of blue is 120 of 180: bin 120 / (180 / 32) = 21.
    assert!((blue[21] - 1.0).abs() < 1e-6, "{blue:?}");
    let grey = hue_histogram(&solid(128.0, 128.0, 128.0), RECOGNITION_HUE_MASK).unwrap();
    assert!(grey.iter().all(|v| *v == 0.0));
}

#[test]
fn sift_finds_the_box_in_the_scene() {
    let boxed = read(&testdata("box.png")).unwrap();
    let scene = read(&testdata("box_in_scene.png")).unwrap();
    let other = read(&testdata("graf1.png")).unwrap();
    let mut sift = Sift::new(SiftParams {
        max_features: 0,
        ..SiftParams::default()
    })
    .unwrap();
    let b = sift.describe(&boxed).unwrap();
    let s = sift.describe(&scene).unwrap();
    let o = sift.describe(&other).unwrap();
    let with_scene = sift.match_count(&b, &s).unwrap();
    let with_other = sift.match_count(&b, &o).unwrap();
    assert!(with_scene >= 40, "{with_scene}");
    assert!(
        with_scene > 4 * with_other.max(1),
        "{with_scene} vs {with_other}"
    );
    assert_eq!(
        sift.match_count(
            &b,
            &Descriptors {
                rows: 0,
                data: Vec::new()
            }
        )
        .unwrap(),
        0
    );
}
