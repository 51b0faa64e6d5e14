use super::*;
use opencv::imgcodecs;
use opencv::prelude::*;

fn photo(name: &str) -> Mat {
    let p = std::path::Path::new("/usr/share/doc/opencv-doc/examples/data").join(name);
    let m = imgcodecs::imread(p.to_str().unwrap(), imgcodecs::IMREAD_COLOR).unwrap();
    assert!(
        !m.empty(),
        "{} is missing (Debian's opencv-doc)",
        p.display()
    );
    m
}

/// A 64 px square of one grey, of OpenCV type `typ`.
fn uniform(typ: i32) -> Mat {
    Mat::new_rows_cols_with_default(64, 64, typ, opencv::core::Scalar::all(90.0)).unwrap()
}

fn gallery_of(samples: &[(&str, &str, &str)]) -> Gallery {
    let mut g = Gallery::new(GalleryParams::default()).unwrap();
    for (i, (tag, node, file)) in samples.iter().enumerate() {
        assert!(g.add(tag, node, i as u64, &photo(file)).unwrap() > 100);
    }
    g
}

#[test]
fn the_cloud_finds_the_box_in_the_scene_among_every_sample_of_the_home() {
    let mut g = gallery_of(&[
        ("graffiti", "hall", "graf1.png"),
        ("box", "desk", "box.png"),
        ("house", "hall", "building.jpg"),
    ]);
    let a = g.recognise(&photo("box_in_scene.png")).unwrap();
    assert_eq!(a.tag.as_deref(), Some("box"), "{a:?}");
    let best = a.best.unwrap();
    assert!(best.inliers >= 20, "{best:?}");
    assert_eq!(best.node, "desk");
    assert_eq!(a.compared, 3);
    assert!(
        a.runner_up.is_none_or(|r| r.inliers == 0),
        "nothing else matches"
    );
    // A photo of none of them: the cloud is not sure either.
    let a = g.recognise(&photo("home.jpg")).unwrap();
    assert_eq!(a.tag, None, "{a:?}");
}

#[test]
fn two_tags_on_one_object_leave_the_cloud_unsure() {
    let mut g = gallery_of(&[("box", "desk", "box.png"), ("carton", "hall", "box.png")]);
    let a = g.recognise(&photo("box_in_scene.png")).unwrap();
    assert_eq!(a.tag, None, "{a:?}");
    let (b, r) = (a.best.unwrap(), a.runner_up.unwrap());
    assert_eq!(b.inliers, r.inliers);
    assert_eq!(
        (b.tag.as_str(), r.tag.as_str()),
        ("box", "carton"),
        "ties by tag"
    );
}

#[test]
fn the_oldest_sample_goes_first_and_bad_input_is_refused_by_name() {
    let mut g = Gallery::new(GalleryParams {
        max_samples: 2,
        ..GalleryParams::default()
    })
    .unwrap();
    g.add("box", "desk", 5, &photo("box.png")).unwrap();
    g.add("graffiti", "hall", 1, &photo("graf1.png")).unwrap();
    g.add("house", "hall", 9, &photo("building.jpg")).unwrap();
    let tags: Vec<&str> = g.samples().iter().map(|s| s.tag.as_str()).collect();
    assert_eq!(tags, ["box", "house"]);
    let e = g.add("Box!", "desk", 0, &photo("box.png")).unwrap_err();
    assert!(e.to_string().starts_with("tag: "), "{e}");
    // A flat crop has no keypoint: kept out, never an error.
    let flat = uniform(opencv::core::CV_8UC3);
    assert_eq!(g.add("cup", "desk", 0, &flat).unwrap(), 0);
    assert_eq!(g.samples().len(), 2);
    let grey = uniform(opencv::core::CV_8UC1);
    assert!(matches!(
        g.recognise(&grey),
        Err(RecogniseError::Features(_))
    ));
}

#[test]
fn settings_default_one_by_one_and_bad_ones_are_refused_by_name() {
    let p: GalleryParams = toml::from_str("min_margin = 2.0").unwrap();
    assert_eq!(p.min_margin, 2.0);
    assert_eq!(p.min_inliers, GalleryParams::default().min_inliers);
    assert!(toml::from_str::<GalleryParams>("min_margn = 2.0").is_err());
    for (p, field) in [
        (
            GalleryParams {
                min_margin: 0.5,
                ..GalleryParams::default()
            },
            "min_margin",
        ),
        (
            GalleryParams {
                min_inliers: 2,
                ..GalleryParams::default()
            },
            "min_inliers",
        ),
        (
            GalleryParams {
                max_samples: 0,
                ..GalleryParams::default()
            },
            "max_samples",
        ),
    ] {
        let e = Gallery::new(p).unwrap_err().to_string();
        assert!(e.starts_with(&format!("{field}: ")), "{e}");
    }
}

mod retraining {
    use super::photo;
    use crate::retrain::{retrain, LabelledCrop, RetrainParams};
    use homeseek_dualcam::model::Model;
    use homeseek_dualcam::recognise::RecogniseParams;
    use opencv::core::{Mat, Rect};
    use opencv::prelude::*;

    /// `n` crops of `file`, each a 120 px window a few px further along.
    fn crops(tag: &str, file: &str, n: usize, first_stamp: u64) -> Vec<LabelledCrop> {
        let m = photo(file);
        (0..n)
            .map(|i| {
                let r = Rect::new(20 + 6 * i as i32, 20 + 4 * i as i32, 120, 120);
                LabelledCrop {
                    tag: tag.into(),
                    stamp_ns: first_stamp + i as u64,
                    image: Mat::roi(&m, r).unwrap().try_clone().unwrap(),
                }
            })
            .collect()
    }

    fn clone(c: &LabelledCrop) -> LabelledCrop {
        LabelledCrop {
            tag: c.tag.clone(),
            stamp_ns: c.stamp_ns,
            image: c.image.try_clone().unwrap(),
        }
    }

    fn history() -> Vec<LabelledCrop> {
        let mut h = crops("book", "starry_night.jpg", 4, 0);
        h.extend(crops("cup", "HappyFish.jpg", 4, 100));
        h.extend(crops("keys", "board.jpg", 4, 200));
        h
    }

    #[test]
    fn the_cloud_trains_a_cluster_per_object_stamped_with_its_version() {
        let h = history();
        let r = retrain(
            h.iter().map(clone),
            RecogniseParams::default(),
            &RetrainParams::default(),
        )
        .unwrap();
        assert_eq!(r.samples, 12);
        assert!(r.skipped.is_empty(), "{:?}", r.skipped);
        let mut tags: Vec<&str> = r.model.clusters().iter().map(|c| c.tag.as_str()).collect();
        tags.sort_unstable();
        assert_eq!(tags, ["book", "cup", "keys"]);
        assert_eq!(r.model.cloud_version(), None);
        let mut model = r.model.clone();
        model.set_cloud_version(3).unwrap();
        // Every labelled crop sits in its own object's cluster.
        for (s, &j) in r.model.samples().iter().zip(r.model.assignment()) {
            assert_eq!(s.label.as_deref(), Some(r.model.clusters()[j].tag.as_str()));
        }
        // What travels is the file a node reads back whole.
        let back = Model::from_bytes(&model.to_bytes().unwrap()).unwrap();
        assert_eq!(back.cloud_version(), Some(3));
        assert_eq!(back, model);
        assert!(model.set_cloud_version(0).is_err());
    }

    #[test]
    fn a_node_keeps_the_newest_samples_and_a_model_fits_its_bytes() {
        let h = history();
        let few = RetrainParams {
            max_samples: 6,
            ..RetrainParams::default()
        };
        let r = retrain(h.iter().map(clone), RecogniseParams::default(), &few).unwrap();
        let mut stamps: Vec<u64> = r.model.samples().iter().map(|s| s.stamp_ns).collect();
        stamps.sort_unstable();
        assert_eq!(stamps, [102, 103, 200, 201, 202, 203]);
        let full = retrain(
            h.iter().map(clone),
            RecogniseParams::default(),
            &RetrainParams::default(),
        )
        .unwrap();
        let small = RetrainParams {
            max_bytes: full.bytes / 2,
            ..RetrainParams::default()
        };
        let r = retrain(h.iter().map(clone), RecogniseParams::default(), &small).unwrap();
        assert!(r.bytes <= small.max_bytes, "{}", r.bytes);
        assert!(r.model.samples().len() < 12);
        let tiny = RetrainParams {
            max_bytes: 10,
            ..RetrainParams::default()
        };
        let e = retrain(h.iter().map(clone), RecogniseParams::default(), &tiny).unwrap_err();
        assert!(e.to_string().contains("max_bytes"), "{e}");
    }

    #[test]
    fn a_history_with_no_usable_crop_is_refused() {
        let e = retrain(
            Vec::new(),
            RecogniseParams::default(),
            &RetrainParams::default(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("crops"), "{e}");
    }
}
