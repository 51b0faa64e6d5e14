use super::*;
use crate::features::hue_histogram;
use crate::image::{crop, png, read, resized, PxRect};
use opencv::core::{Scalar, CV_8UC3};
use tempfile::TempDir;

/// Three 96-px crops of a real photo.
fn crops_of(photo: &str) -> Vec<Mat> {
    let p = resized(&read(&crate::testdata(photo)).unwrap(), 320, 240).unwrap();
    (0..3)
        .map(|n| {
            let r = PxRect {
                x: 30.0 + 80.0 * f64::from(n),
                y: 70.0,
                w: 96.0,
                h: 96.0,
            };
            crop(&p, &r).unwrap()
        })
        .collect()
}

/// `dir/<tag>/<n>.png` for each (tag, photo).
fn write_crops(dir: &Path, tags: &[(&str, &str)]) {
    for (tag, photo) in tags {
        let d = dir.join(tag);
        std::fs::create_dir_all(&d).unwrap();
        for (n, m) in crops_of(photo).iter().enumerate() {
            std::fs::write(d.join(format!("{n}.png")), png(m).unwrap()).unwrap();
        }
    }
}

#[test]
fn crops_are_listed_by_tag_then_file_and_other_files_are_ignored() {
    let dir = TempDir::new().unwrap();
    for (tag, file) in [
        ("wallet", "b.PNG"),
        ("keys", "2.jpeg"),
        ("keys", "1.jpg"),
        ("keys", "notes.txt"),
        ("wallet", "a.png"),
    ] {
        std::fs::create_dir_all(dir.path().join(tag)).unwrap();
        std::fs::write(dir.path().join(tag).join(file), b"").unwrap();
    }
    std::fs::write(dir.path().join("README.jpg"), b"").unwrap();
    let got: Vec<(String, String)> = labelled_crops(dir.path())
        .unwrap()
        .into_iter()
        .map(|(t, p)| (t, p.file_name().unwrap().to_string_lossy().to_string()))
        .collect();
    let want = [
        ("keys", "1.jpg"),
        ("keys", "2.jpeg"),
        ("wallet", "a.png"),
        ("wallet", "b.PNG"),
    ]
    .map(|(t, f)| (t.to_string(), f.to_string()));
    assert_eq!(got, want);
}

#[test]
fn a_folder_not_named_as_a_tag_is_refused_by_its_path() {
    let dir = TempDir::new().unwrap();
    std::fs::create_dir_all(dir.path().join("keys")).unwrap();
    std::fs::create_dir_all(dir.path().join("Red Cup")).unwrap();
    let e = labelled_crops(dir.path()).unwrap_err();
    assert!(
        matches!(&e, TrainError::BadTag { tag, .. } if tag == "Red Cup"),
        "{e:?}"
    );
    assert_eq!(
        e.to_string(),
        format!(
            "{}: `Red Cup` is not a tag (lower-case letters, digits, _ and -)",
            dir.path().join("Red Cup").display()
        )
    );
}

#[test]
fn a_missing_folder_is_named() {
    let dir = TempDir::new().unwrap();
    let missing = dir.path().join("nowhere");
    let e = labelled_crops(&missing).unwrap_err();
    assert!(matches!(e, TrainError::ReadDir { .. }), "{e:?}");
    assert!(
        e.to_string()
            .starts_with(&format!("reading {}: ", missing.display())),
        "{e}"
    );
}

/// Why training on `dir` fails.
fn refusal(dir: &Path) -> TrainError {
    train_from_dir(dir, Colour::Camera, None, 1, RecogniseParams::default()).unwrap_err()
}

#[test]
fn an_empty_folder_is_refused() {
    let dir = TempDir::new().unwrap();
    std::fs::create_dir_all(dir.path().join("keys")).unwrap();
    let e = refusal(dir.path());
    assert_eq!(
        e.to_string(),
        format!(
            "{}: no labelled crops (expected <tag>/<image>.jpg|png)",
            dir.path().display()
        )
    );
}

#[test]
fn a_crop_that_is_not_an_image_is_named() {
    let dir = TempDir::new().unwrap();
    std::fs::create_dir_all(dir.path().join("keys")).unwrap();
    let bad = dir.path().join("keys").join("0.jpg");
    std::fs::write(&bad, b"not an image").unwrap();
    let e = refusal(dir.path());
    assert!(matches!(e, TrainError::Features(_)), "{e:?}");
    assert!(e.to_string().starts_with(&bad.display().to_string()), "{e}");
}

#[test]
fn a_sample_has_the_recognition_histogram_and_sift_only_when_it_has_keypoints() {
    let mut sift = Sift::new(SiftParams::default()).unwrap();
    let textured = &crops_of("baboon.jpg")[1];
    let s = labelled_sample(&mut sift, "baboon", textured, 7).unwrap();
    assert_eq!(s.tag, "baboon");
    assert_eq!(s.stamp_ns, 7);
    assert_eq!(
        s.hist,
        hue_histogram(textured, RECOGNITION_HUE_MASK).unwrap()
    );
    assert!(s.sift.as_ref().is_some_and(|d| d.rows > 0), "{s:?}");
    let plain =
        Mat::new_rows_cols_with_default(64, 64, CV_8UC3, Scalar::new(30.0, 90.0, 200.0, 0.0))
            .unwrap();
    let s = labelled_sample(&mut sift, "cup", &plain, 0).unwrap();
    assert_eq!(s.sift, None);
    assert!((s.hist.iter().sum::<f32>() - 1.0).abs() < 1e-5, "{s:?}");
}

/// A model trained in `colour` on a folder of orange and baboon crops.
fn trained_on_a_folder(colour: Colour) -> (TempDir, Model, TrainReport) {
    let dir = TempDir::new().unwrap();
    write_crops(
        dir.path(),
        &[("orange", "orange.jpg"), ("baboon", "baboon.jpg")],
    );
    let (model, report) =
        train_from_dir(dir.path(), colour, None, 1, RecogniseParams::default()).unwrap();
    (dir, model, report)
}

#[test]
fn training_on_a_folder_clusters_its_tags_in_crop_order() {
    let (dir, model, report) = trained_on_a_folder(Colour::Camera);
    assert_eq!(model.samples().len(), 6);
    assert_eq!(model.clusters().len(), 2);
    let stamps: Vec<u64> = model.samples().iter().map(|s| s.stamp_ns).collect();
    assert_eq!(stamps, [0, 1, 2, 3, 4, 5]);
    let labels: Vec<&str> = model
        .samples()
        .iter()
        .filter_map(|s| s.label.as_deref())
        .collect();
    assert_eq!(
        labels,
        ["baboon", "baboon", "baboon", "orange", "orange", "orange"]
    );
    assert_eq!(report.clusters.len(), 2);

    let bad = RecogniseParams {
        t_r: 1.5,
        ..RecogniseParams::default()
    };
    let e = train_from_dir(dir.path(), Colour::Camera, None, 1, bad).unwrap_err();
    assert!(matches!(e, TrainError::Train { .. }), "{e:?}");
    assert!(
        e.to_string()
            .starts_with(&format!("training on {}: ", dir.path().display())),
        "{e}"
    );
}

#[test]
fn a_light_adapted_sample_of_a_tinted_crop_is_the_untinted_ones_and_the_model_says_so() {
    let (_dir, model, _) = trained_on_a_folder(Colour::LightAdapted);
    assert_eq!(model.colour(), Colour::LightAdapted);
    let mut sift = Sift::new(SiftParams::default()).unwrap();
    let crop = &crops_of("baboon.jpg")[0];
    let mut tinted = Mat::default();
    opencv::core::multiply(crop, &Scalar::new(0.8, 0.6, 0.9, 0.0), &mut tinted, 1.0, -1).unwrap();
    let mut sample = |c, m: &Mat| {
        labelled_sample_in(c, &mut sift, "baboon", m, 0)
            .unwrap()
            .hist
    };
    let (a, b) = (
        sample(Colour::LightAdapted, crop),
        sample(Colour::LightAdapted, &tinted),
    );
    let l1: f32 = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).sum();
    let camera_l1: f32 = sample(Colour::Camera, crop)
        .iter()
        .zip(&sample(Colour::Camera, &tinted))
        .map(|(x, y)| (x - y).abs())
        .sum();
    // Rounding to 8 bits leaves a little; the tint itself moves far more.
    assert!(
        l1 < 0.1 && camera_l1 > 3.0 * l1,
        "adapted {l1}, camera {camera_l1}"
    );
}
