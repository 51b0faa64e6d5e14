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

/// The low-to-high transform the image-pair tests plant and recover.
const KNOWN: Affine = Affine {
    tx_px: 70.0,
    ty_px: 40.0,
    sx: 4.1,
    sy: 3.2,
    theta_rad: 0.05,
};

#[test]
fn calibration_recovers_a_known_affine_transform_of_a_real_image_within_2_px() {
    let truth = KNOWN;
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

#[test]
fn a_pair_of_image_files_calibrates_as_the_images_do() {
    let truth = KNOWN;
    let (low, high) = pair(&truth);
    let dir = tempfile::TempDir::new().unwrap();
    let (low_path, high_path) = (dir.path().join("low.png"), dir.path().join("high.png"));
    std::fs::write(&low_path, crate::image::png(&low).unwrap()).unwrap();
    std::fs::write(&high_path, crate::image::png(&high).unwrap()).unwrap();
    let fit = ImagePairFit::from_files(&low_path, &high_path).unwrap();
    let mut sift = Sift::new(SiftParams {
        max_features: 0,
        ..SiftParams::default()
    })
    .unwrap();
    let (affine, quality) = fit_affine(&low, &high, &mut sift).unwrap();
    assert_eq!((fit.affine, fit.quality), (affine, quality));
    assert_eq!((fit.low_px, fit.high_px), ([128, 128], [640, 480]));
    let c = fit.with_planes(Vec::new());
    assert_eq!((c.affine, c.fit), (affine, Some(quality)));
    assert_eq!((c.low_px, c.high_px), ([128, 128], [640, 480]));

    let missing = dir.path().join("none.png");
    let e = ImagePairFit::from_files(&missing, &high_path).unwrap_err();
    assert!(
        e.to_string().starts_with(&missing.display().to_string()),
        "{e}"
    );
}

#[test]
fn a_pair_that_does_not_fit_names_both_images() {
    let dir = tempfile::TempDir::new().unwrap();
    let plain = Mat::new_rows_cols_with_default(
        128,
        128,
        core::CV_8UC3,
        core::Scalar::new(90.0, 90.0, 90.0, 0.0),
    )
    .unwrap();
    let (low, high) = (dir.path().join("low.png"), dir.path().join("high.png"));
    std::fs::write(&low, crate::image::png(&plain).unwrap()).unwrap();
    std::fs::write(&high, crate::image::png(&plain).unwrap()).unwrap();
    let e = ImagePairFit::from_files(&low, &high).unwrap_err();
    assert!(matches!(e, CalibrateError::Fit { .. }), "{e:?}");
    assert!(
        e.to_string().starts_with(&format!(
            "calibrating {} against {}: fit: ",
            low.display(),
            high.display()
        )),
        "{e}"
    );
}

#[test]
fn a_points_file_is_read_and_a_bad_one_is_named() {
    let dir = tempfile::TempDir::new().unwrap();
    let path = dir.path().join("points.toml");
    std::fs::write(
        &path,
        r#"
[[plane]]
name = "floor"
z_m = 0.0
marks = [
  { image_px = [0.0, 0.0], home_m = [0.0, 0.0] },
  { image_px = [100.0, 0.0], home_m = [1.0, 0.0] },
  { image_px = [100.0, 100.0], home_m = [1.0, 1.0] },
  { image_px = [0.0, 100.0], home_m = [0.0, 1.0] },
]
"#,
    )
    .unwrap();
    let points = PointsFile::load(&path).unwrap();
    assert_eq!(points.planes.len(), 1);
    assert_eq!(points.planes[0].name, "floor");
    assert_eq!(points.planes[0].marks.len(), 4);
    assert!(Plane::fit(points.planes[0].clone()).unwrap().rms_m() < 1e-6);

    std::fs::write(
        &path,
        "[[plane]]\nname = \"floor\"\nz_m = 0.0\nmarks = []\nsize = 3\n",
    )
    .unwrap();
    let e = PointsFile::load(&path).unwrap_err();
    assert!(matches!(e, CalibrateError::ParsePoints { .. }), "{e:?}");
    assert!(
        e.to_string().starts_with(&format!("{}: ", path.display())),
        "{e}"
    );
    assert!(e.to_string().contains("size"), "{e}");
    assert!(PointsFile::load(Path::new("/dev/null"))
        .unwrap()
        .planes
        .is_empty());

    let missing = dir.path().join("none.toml");
    let e = PointsFile::load(&missing).unwrap_err();
    assert!(matches!(e, CalibrateError::ReadPoints { .. }), "{e:?}");
    assert!(
        e.to_string()
            .starts_with(&format!("reading {}: ", missing.display())),
        "{e}"
    );
}
