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
    // No keypoint of the scene is counted twice.
    let mut trains: Vec<i32> = inliers.iter().map(|m| m.train_idx).collect();
    trains.sort_unstable();
    trains.dedup();
    assert_eq!(trains.len(), inliers.len());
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
fn a_small_region_is_described_upscaled_and_its_positions_are_the_upscaled_ones() {
    let boxed = read(&testdata("box.png")).unwrap();
    let small = crate::image::resized(&boxed, 80, 60).unwrap();
    let mut sift = Sift::new(SiftParams::default()).unwrap();
    let d = sift.describe(&small).unwrap();
    assert!(d.rows > 10, "{} keypoints", d.rows);
    // Upscaled to 96 px on the shorter side: 128 × 96.
    let xs = d.points_px.iter().map(|p| p[0]).fold(0.0f32, f32::max);
    let ys = d.points_px.iter().map(|p| p[1]).fold(0.0f32, f32::max);
    assert!(xs < 128.0 && ys < 96.0, "{xs} {ys}");
    assert!(xs > 80.0 || ys > 60.0, "{xs} {ys}: not upscaled");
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
        (
            SiftParams {
                max_features: 5,
                ..SiftParams::default()
            },
            "sift.min_inliers",
        ),
        (
            SiftParams {
                max_features: -1,
                ..SiftParams::default()
            },
            "sift.max_features",
        ),
        (
            SiftParams {
                min_side_px: 0,
                ..SiftParams::default()
            },
            "sift.min_side_px",
        ),
    ] {
        let e = Sift::new(params).unwrap_err().to_string();
        assert!(e.contains(field), "{e}");
    }
}

#[test]
fn light_adaptation_undoes_a_tint_over_the_object_and_its_surround() {
    // A brown table around an orange object, under white light and under a
    // bluish, dimmer one (the same scale on every pixel of a channel).
    let scene = |gain: [f64; 3]| -> Mat {
        let table = [96.0, 124.0, 150.0];
        let object = [30.0, 120.0, 230.0];
        let mut m = Mat::new_rows_cols_with_default(
            40,
            60,
            core::CV_8UC3,
            Scalar::new(
                table[0] * gain[0],
                table[1] * gain[1],
                table[2] * gain[2],
                0.0,
            ),
        )
        .unwrap();
        let mut inner = Mat::roi_mut(&mut m, core::Rect::new(15, 10, 30, 20)).unwrap();
        inner
            .set_to_def(&Scalar::new(
                object[0] * gain[0],
                object[1] * gain[1],
                object[2] * gain[2],
                0.0,
            ))
            .unwrap();
        m
    };
    let white = scene([1.0, 1.0, 1.0]);
    let tinted = scene([0.9, 0.7, 0.5]);
    let h = |m: &Mat| hue_histogram(m, RECOGNITION_HUE_MASK).unwrap();
    // The camera's hues move with the light; adapted, they stay.
    assert_ne!(h(&white), h(&tinted));
    let (a, b) = (
        light_adapted(&white).unwrap(),
        light_adapted(&tinted).unwrap(),
    );
    assert_eq!(h(&a), h(&b));
    // The surround is brought to the one level.
    let corner = *a.at_2d::<core::Vec3b>(0, 0).unwrap();
    assert!(
        corner
            .0
            .iter()
            .all(|&c| c.abs_diff(ADAPTED_LEVEL as u8) <= 1),
        "{corner:?}"
    );
    // An all-but-black surround is left as it is; a grey image is refused.
    let black = Mat::new_rows_cols_with_default(8, 8, core::CV_8UC3, Scalar::all(0.0)).unwrap();
    assert_eq!(
        light_adapted(&black).unwrap().data_bytes().unwrap(),
        black.data_bytes().unwrap()
    );
    let grey = Mat::new_rows_cols_with_default(8, 8, core::CV_8UC1, Scalar::all(9.0)).unwrap();
    assert!(light_adapted(&grey).is_err());
}

#[test]
fn sift_settings_from_a_file_default_what_they_leave_out_and_refuse_a_misspelt_one() {
    let partial: SiftParams = toml::from_str("ratio = 0.7").unwrap();
    assert_eq!(
        partial,
        SiftParams {
            ratio: 0.7,
            ..SiftParams::default()
        }
    );
    let e = toml::from_str::<SiftParams>("min_inlier = 8")
        .unwrap_err()
        .to_string();
    assert!(e.contains("min_inlier"), "{e}");
}
