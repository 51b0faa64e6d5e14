use super::*;
use crate::features::SiftParams;
use opencv::imgproc;

/// A real photo as the high-power image, and the low-power image made
/// from it through the inverse of a known mapping.
fn pair(truth: &Affine) -> (Mat, Mat) {
    let photo = crate::image::read(&crate::testdata("home.jpg")).unwrap();
    let high = crate::image::resized(&photo, 640, 480).unwrap();
    // low → high is P' = A·P + t; warpAffine with WARP_INVERSE_MAP
    // samples high at A·P + t for every low pixel P.
    let (s, c) = truth.theta_rad.sin_cos();
    let m = Mat::from_slice_2d(&[
        [truth.sx * c, -truth.sx * s, truth.tx_px],
        [truth.sy * s, truth.sy * c, truth.ty_px],
    ])
    .unwrap();
    let mut blurred = Mat::default();
    imgproc::gaussian_blur_def(&high, &mut blurred, core::Size::new(0, 0), 1.5).unwrap();
    let mut low = Mat::default();
    imgproc::warp_affine(
        &blurred,
        &mut low,
        &m,
        core::Size::new(128, 128),
        imgproc::INTER_LINEAR | imgproc::WARP_INVERSE_MAP,
        core::BORDER_REPLICATE,
        core::Scalar::default(),
    )
    .unwrap();
    (low, high)
}

#[test]
fn calibration_recovers_a_known_affine_transform_of_a_real_image_within_2_px() {
    let truth = Affine {
        tx_px: 70.0,
        ty_px: 40.0,
        sx: 4.1,
        sy: 3.2,
        theta_rad: 0.05,
    };
    let (low, high) = pair(&truth);
    let mut sift = Sift::new(SiftParams {
        max_features: 0,
        ..SiftParams::default()
    })
    .unwrap();
    let (fit, q) = fit_affine(&low, &high, &mut sift).unwrap();
    assert!(q.inliers >= 20, "{q:?}");
    let mut worst: f64 = 0.0;
    for gy in 0..=8 {
        for gx in 0..=8 {
            let (x, y) = (f64::from(gx) * 16.0, f64::from(gy) * 16.0);
            let (a, b) = fit.map(x, y);
            let (u, v) = truth.map(x, y);
            worst = worst.max((a - u).hypot(b - v));
        }
    }
    assert!(
        worst <= 2.0,
        "worst error {worst:.2} px; fit {fit:?}, {q:?}"
    );
}

#[test]
fn unrelated_images_do_not_calibrate() {
    let a = crate::image::read(&crate::testdata("home.jpg")).unwrap();
    let b = crate::image::read(&crate::testdata("sudoku.png")).unwrap();
    let low = crate::image::resized(&a, 128, 128).unwrap();
    let mut sift = Sift::new(SiftParams::default()).unwrap();
    match fit_affine(&low, &b, &mut sift) {
        Err(DualcamError::Fit(_)) => {}
        Ok((fit, q)) => assert!(q.rms_px > 2.0 || q.inliers < 10, "{fit:?} {q:?}"),
        Err(e) => panic!("{e}"),
    }
}

#[test]
fn the_file_round_trips_and_bad_files_are_refused_by_field() {
    let mut c = Calibration::identity([640, 480]);
    c.low_px = [128, 128];
    c.affine = Affine::scaling((128, 128), (640, 480));
    let text = c.to_toml().unwrap();
    let back = Calibration::parse(&text, "c.toml").unwrap();
    assert_eq!(back.affine, c.affine);
    assert_eq!(back.low_px, [128, 128]);
    let bad = text.replace("version = 1", "version = 7");
    assert!(Calibration::parse(&bad, "c.toml")
        .unwrap_err()
        .to_string()
        .contains("version 7"));
    let bad = text.replace("sx = 5.0", "sx = -5.0");
    assert!(Calibration::parse(&bad, "c.toml")
        .unwrap_err()
        .to_string()
        .contains("affine"));
    assert!(Calibration::parse("format = 3", "c.toml")
        .unwrap_err()
        .to_string()
        .contains("c.toml"));
    let (x, y) = c.affine.map(64.0, 64.0);
    assert_eq!((x, y), (320.0, 240.0));
}
