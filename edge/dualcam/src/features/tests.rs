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
fn sift_finds_the_box_in_the_scene_and_not_in_other_photos() {
    // The matcher the cascade uses (ratio test, then a RANSAC homography),
    // on real photographs: the box is in box_in_scene.png, and in none of
    // three other photos of opencv-doc.
    let mut sift = Sift::new(SiftParams {
        max_features: 0,
        ..SiftParams::default()
    })
    .unwrap();
    let b = sift.describe(&read(&testdata("box.png")).unwrap()).unwrap();
    let s = sift
        .describe(&read(&testdata("box_in_scene.png")).unwrap())
        .unwrap();
    let inliers = sift.verified_matches(&b, &s).unwrap();
    assert!(inliers.len() >= 20, "{} inliers", inliers.len());
    assert_eq!(sift.match_count(&b, &s).unwrap() as usize, inliers.len());
    // Every inlier is a ratio-test pair, so there are no more of them.
    let ratio = sift
        .ratio_matches(&descriptors_mat(&b).unwrap(), &descriptors_mat(&s).unwrap())
        .unwrap();
    assert!(inliers.len() <= ratio.len());
    for other in ["graf1.png", "building.jpg", "home.jpg"] {
        let o = sift.describe(&read(&testdata(other)).unwrap()).unwrap();
        assert!(o.rows > 100, "{other}: {} keypoints", o.rows);
        let chance = sift
            .ratio_matches(&descriptors_mat(&b).unwrap(), &descriptors_mat(&o).unwrap())
            .unwrap();
        assert_eq!(
            sift.match_count(&b, &o).unwrap(),
            0,
            "{other}: {} ratio pairs",
            chance.len()
        );
    }
    assert_eq!(sift.match_count(&b, &Descriptors::empty()).unwrap(), 0);
}

#[test]
fn keypoint_positions_are_those_of_the_region_described() {
    let boxed = read(&testdata("box.png")).unwrap();
    let mut sift = Sift::new(SiftParams::default()).unwrap();
    let d = sift.describe(&boxed).unwrap();
    assert_eq!(d.points_px.len(), d.rows);
    let [w, h] = [boxed.cols() as f32, boxed.rows() as f32];
    assert!(d
        .points_px
        .iter()
        .all(|p| (0.0..w).contains(&p[0]) && (0.0..h).contains(&p[1])));
}

#[test]
fn sift_parameters_out_of_range_are_refused_by_name() {
    for (params, field) in [
        (
            SiftParams {
                ransac_px: 0.0,
                ..SiftParams::default()
            },
            "sift.ransac_px",
        ),
        (
            SiftParams {
                min_inliers: 3,
                ..SiftParams::default()
            },
            "sift.min_inliers",
        ),
    ] {
        let e = Sift::new(params).unwrap_err().to_string();
        assert!(e.contains(field), "{e}");
    }
}
