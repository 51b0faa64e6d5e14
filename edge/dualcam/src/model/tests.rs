use super::*;
use crate::recognise::Outcome;
use proptest::prelude::*;
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

/// Deterministic noise source for test data.
struct Noise(Xoshiro256PlusPlus);

impl Noise {
    fn new(seed: u64) -> Self {
        Self(Xoshiro256PlusPlus::seed_from_u64(seed))
    }
    fn next(&mut self) -> f32 {
        self.0.random::<f32>()
    }
}

/// L1-normalised hue histogram: a circular Gaussian bump at `centre_bin`
/// (width 2 bins) plus a little noise.
fn hist(centre_bin: f32, noise: &mut Noise) -> Vec<f32> {
    let mut h: Vec<f32> = (0..HIST_BINS)
        .map(|i| {
            let raw = (i as f32 - centre_bin).abs();
            let d = raw.min(HIST_BINS as f32 - raw);
            (-(d * d) / 8.0).exp() + 0.02 * noise.next()
        })
        .collect();
    let total: f32 = h.iter().sum();
    for v in &mut h {
        *v /= total;
    }
    h
}

fn descriptors(rows: usize) -> Descriptors {
    Descriptors {
        rows,
        data: vec![0.5; rows * DESCRIPTOR_COLS],
        points_px: (0..rows).map(|i| [i as f32, 1.0]).collect(),
    }
}

const OBJECTS: [(&str, f32); 3] = [("keys", 4.0), ("wallet", 14.0), ("phone", 24.0)];

fn training_set(per: usize, noise: &mut Noise) -> Vec<LabelledSample> {
    let mut out = Vec::new();
    let mut stamp = 1_000;
    for (tag, bin) in OBJECTS {
        for n in 0..per {
            out.push(LabelledSample {
                tag: tag.to_string(),
                hist: hist(bin, noise),
                sift: (n % 2 == 0).then(|| descriptors(2)),
                stamp_ns: stamp,
            });
            stamp += 1;
        }
    }
    out
}

fn trained() -> Model {
    let mut noise = Noise::new(1);
    let (model, _) = Model::train(
        training_set(6, &mut noise),
        None,
        3,
        RecogniseParams::default(),
    )
    .expect("valid training set");
    model
}

fn cluster_with_tag(model: &Model, tag: &str) -> usize {
    model
        .clusters()
        .iter()
        .position(|c| c.tag == tag)
        .expect("tag present")
}

fn no_sift() -> impl FnMut(SampleId) -> u32 {
    |_| 0
}

#[test]
fn train_tags_clusters_by_majority() {
    let mut noise = Noise::new(1);
    let (model, report) = Model::train(
        training_set(6, &mut noise),
        None,
        3,
        RecogniseParams::default(),
    )
    .expect("valid");
    assert_eq!(model.clusters().len(), 3);
    let mut tags: Vec<&str> = model.clusters().iter().map(|c| c.tag.as_str()).collect();
    tags.sort_unstable();
    assert_eq!(tags, vec!["keys", "phone", "wallet"]);
    assert!(report.missing_tags.is_empty());
    assert!(report
        .clusters
        .iter()
        .all(|c| c.size == 6 && c.purity == 1.0));
    assert_eq!(model.samples().len(), 18);
    assert_eq!(model.next_id(), 18);
    assert_eq!(model.constraints().hard.len(), 18);
    assert_eq!(model.pending_constraints(), 0);
    for (s, &j) in model.samples().iter().zip(model.assignment()) {
        assert_eq!(s.label.as_deref(), Some(model.clusters()[j].tag.as_str()));
    }
}

#[test]
fn train_reports_missing_tags_and_breaks_ties_lexicographically() {
    let mut noise = Noise::new(2);
    // Two objects with identical colour share one cluster when k = 2;
    // "apple" and "zebra" tie 3-3 → "apple".
    let mut set = Vec::new();
    for (tag, bin) in [("zebra", 4.0), ("apple", 4.0), ("phone", 20.0)] {
        for _ in 0..3 {
            set.push(LabelledSample {
                tag: tag.to_string(),
                hist: hist(bin, &mut noise),
                sift: None,
                stamp_ns: 0,
            });
        }
    }
    let (model, report) = Model::train(set, Some(2), 1, RecogniseParams::default()).expect("valid");
    let mut tags: Vec<&str> = model.clusters().iter().map(|c| c.tag.as_str()).collect();
    tags.sort_unstable();
    assert_eq!(tags, vec!["apple", "phone"]);
    assert_eq!(report.missing_tags, vec!["zebra".to_string()]);
    let mixed = report
        .clusters
        .iter()
        .find(|c| c.tag == "apple")
        .expect("apple cluster");
    assert_eq!(mixed.size, 6);
    assert!((mixed.purity - 0.5).abs() < 1e-12);
    // zebra samples have no cluster with their tag → no Is constraint.
    assert_eq!(model.constraints().hard.len(), 6);
}

#[test]
fn train_errors() {
    let mut noise = Noise::new(3);
    let p = RecogniseParams::default();
    assert!(matches!(
        Model::train(Vec::new(), None, 1, p),
        Err(ModelError::Invalid { field, .. }) if field == "labelled"
    ));
    let mut set = training_set(2, &mut noise);
    set[1].tag = "Keys".to_string();
    assert!(matches!(
        Model::train(set, None, 1, p),
        Err(ModelError::Invalid { field, .. }) if field == "labelled[1].tag"
    ));
    let mut set = training_set(2, &mut noise);
    set[2].hist.pop();
    assert!(matches!(
        Model::train(set, None, 1, p),
        Err(ModelError::Invalid { field, .. }) if field == "labelled[2].hist"
    ));
    let set = training_set(2, &mut noise);
    assert_eq!(
        Model::train(set.clone(), Some(0), 1, p),
        Err(ModelError::Cluster(ClusterError::ZeroClusters))
    );
    assert!(matches!(
        Model::train(set.clone(), Some(7), 1, p),
        Err(ModelError::Cluster(ClusterError::TooManyClusters { .. }))
    ));
    let bad = RecogniseParams { q: -1.0, ..p };
    assert!(matches!(
        Model::train(set, None, 1, bad),
        Err(ModelError::Invalid { field, .. }) if field == "params.q"
    ));
}

#[test]
fn tag_rule() {
    for ok in ["a", "keys", "0", "car-keys_2", &"a".repeat(64)] {
        assert!(is_valid_tag(ok), "{ok}");
    }
    for bad in ["", "Keys", "-a", "_a", "a b", "ké", &"a".repeat(65)] {
        assert!(!is_valid_tag(bad), "{bad}");
    }
}

#[test]
fn recognise_through_model() {
    let model = trained();
    let mut noise = Noise::new(9);
    let mut calls = 0;
    let mut matcher = |_: SampleId| {
        calls += 1;
        0
    };
    let rec = model
        .recognise(&hist(14.0, &mut noise), Method::Cascade, &mut matcher)
        .expect("valid");
    assert_eq!(rec.best_tag(), Some("wallet"));
    assert_eq!(calls, 0);
    // A flat histogram is far from every peaked cluster → discarded.
    let flat = vec![1.0 / HIST_BINS as f32; HIST_BINS];
    let rec = model
        .recognise(&flat, Method::Cascade, &mut no_sift())
        .expect("valid");
    assert!(matches!(rec.outcome, Outcome::Discarded { .. }));
    assert!(matches!(
        model.recognise(&[0.0; 5], Method::Colour, &mut no_sift()),
        Err(RecogniseError::HistogramLength { .. })
    ));
}

#[test]
fn representative_is_closest_member_with_descriptors() {
    let model = trained();
    let j = cluster_with_tag(&model, "keys");
    let rep = model.representative(j).expect("keys has descriptors");
    let rep_sample = model.sample(rep).expect("exists");
    assert!(rep_sample.sift.is_some());
    let centroid = &model.clusters()[j].centroid;
    let d_rep = squared_distance(&rep_sample.hist, centroid);
    for (s, &a) in model.samples().iter().zip(model.assignment()) {
        if a == j && s.sift.is_some() {
            assert!(d_rep <= squared_distance(&s.hist, centroid));
        }
    }
    // A cluster with no descriptors has no representative.
    let mut noise = Noise::new(4);
    let set: Vec<LabelledSample> = (0..3)
        .map(|_| LabelledSample {
            tag: "keys".to_string(),
            hist: hist(4.0, &mut noise),
            sift: None,
            stamp_ns: 0,
        })
        .collect();
    let (m2, _) = Model::train(set, None, 1, RecogniseParams::default()).expect("valid");
    assert_eq!(m2.representative(0), None);
    assert_eq!(m2.representative(5), None);
}

#[test]
fn add_sample_and_constraint_intake() {
    let mut model = trained();
    let mut noise = Noise::new(5);
    let wallet = cluster_with_tag(&model, "wallet");
    let id = model
        .add_sample(hist(14.0, &mut noise), None, 5_000, None)
        .expect("valid");
    assert_eq!(id, SampleId(18));
    assert_eq!(model.cluster_of(id), Some(wallet));
    assert!(matches!(
        model.add_sample(vec![0.0; 3], None, 0, None),
        Err(ModelError::Invalid { field, .. }) if field == "hist"
    ));
    assert!(matches!(
        model.add_sample(hist(1.0, &mut noise), Some(Descriptors { rows: 2, data: vec![0.0; 5], points_px: vec![[0.0; 2]; 2] }), 0, None),
        Err(ModelError::Invalid { field, .. }) if field == "sift.data"
    ));
    assert!(matches!(
        model.add_sample(hist(1.0, &mut noise), None, 0, Some(9)),
        Err(ModelError::Invalid { field, .. }) if field == "cluster"
    ));
    let err = model.add_must(id, SampleId(99)).expect_err("unknown");
    assert_eq!(err, ModelError::UnknownSample(99));
    assert!(err.to_string().contains("99"));
    assert_eq!(
        model.add_label(SampleId(77), "keys"),
        Err(ModelError::UnknownSample(77))
    );
    assert_eq!(
        model.add_not(SampleId(78), "keys"),
        Err(ModelError::UnknownSample(78))
    );
    assert_eq!(
        model.add_cannot(SampleId(79), id),
        Err(ModelError::UnknownSample(79))
    );
    assert_eq!(
        model.add_soft(id, SampleId(80), 0.5),
        Err(ModelError::UnknownSample(80))
    );
    assert_eq!(
        model.add_not(id, "nothing"),
        Err(ModelError::UnknownTag("nothing".into()))
    );
    assert!(model.add_soft(id, SampleId(0), 1.5).is_err());
    assert!(model.add_must(id, id).is_err());
    assert!(model.add_label(id, "Bad Tag").is_err());
    assert_eq!(model.pending_constraints(), 0);

    model.add_must(id, SampleId(0)).expect("valid");
    model.add_cannot(SampleId(0), id).expect("valid");
    assert!(
        model.constraints().must_link.is_empty(),
        "cannot replaces must"
    );
    assert_eq!(model.constraints().cannot_link.len(), 1);
    model.add_soft(id, SampleId(1), 0.4).expect("valid");
    model.add_soft(SampleId(1), id, 0.6).expect("valid");
    assert_eq!(model.constraints().soft_link.len(), 1);
    assert_eq!(model.pending_constraints(), 4);
}

#[test]
fn add_label_with_new_tag_creates_cluster() {
    let mut model = trained();
    let mut noise = Noise::new(6);
    let id = model
        .add_sample(hist(9.0, &mut noise), None, 9_000, None)
        .expect("valid");
    let j = model.add_label(id, "glasses").expect("valid");
    assert_eq!(j, 3);
    assert_eq!(model.clusters()[3].tag, "glasses");
    assert_eq!(
        model.clusters()[3].centroid,
        model.sample(id).expect("exists").hist
    );
    let report = model.update_if_due(1).expect("valid").expect("due");
    assert_eq!(model.cluster_of(id), Some(3));
    assert!(report.moved_samples >= 1);
    // Relabelling to an existing tag replaces the Is label.
    let keys = cluster_with_tag(&model, "keys");
    model.add_label(id, "keys").expect("valid");
    let is_labels: Vec<_> = model
        .constraints()
        .hard
        .iter()
        .filter(|h| h.sample == id)
        .collect();
    assert_eq!(is_labels.len(), 1);
    assert_eq!(is_labels[0].label, HardLabel::Is(keys));
}

#[test]
fn add_not_moves_sample_to_next_closest() {
    let mut model = trained();
    let mut noise = Noise::new(7);
    // Between keys (4) and wallet (14), nearer keys.
    let id = model
        .add_sample(hist(8.0, &mut noise), None, 9_000, None)
        .expect("valid");
    let keys = cluster_with_tag(&model, "keys");
    let wallet = cluster_with_tag(&model, "wallet");
    assert_eq!(model.cluster_of(id), Some(keys));
    model.add_not(id, "keys").expect("valid");
    assert_eq!(model.update_if_due(2).expect("valid"), None, "not due yet");
    assert_eq!(model.cluster_of(id), Some(keys));
    model.update_if_due(1).expect("valid").expect("due");
    assert_eq!(model.cluster_of(id), Some(wallet));
    assert_eq!(model.pending_constraints(), 0);
}

#[test]
fn forgetting_keeps_hard_labelled_and_drops_dangling_constraints() {
    let mut model = trained();
    let mut noise = Noise::new(8);
    let a = model
        .add_sample(hist(14.0, &mut noise), None, 10, None)
        .expect("valid");
    let b = model
        .add_sample(hist(14.0, &mut noise), None, 20, None)
        .expect("valid");
    let c = model
        .add_sample(hist(14.0, &mut noise), None, 5, None)
        .expect("valid");
    // c is the oldest of all (stamp 5), but hard-labelled.
    model.add_label(c, "wallet").expect("valid");
    model.add_must(a, b).expect("valid");
    model.add_cannot(c, a).expect("valid");
    model.add_soft(c, SampleId(0), 0.5).expect("valid");
    model.set_max_samples(19).expect("valid");
    let report = model.update_if_due(1).expect("valid").expect("due");
    assert_eq!(report.forgotten, vec![a, b]);
    assert_eq!(report.dropped_constraints, 2);
    assert_eq!(model.samples().len(), 19);
    assert!(model.sample(c).is_some());
    assert_eq!(model.assignment().len(), 19);
    assert!(model.constraints().must_link.is_empty());
    assert!(model.constraints().cannot_link.is_empty());
    assert_eq!(model.constraints().soft_link.len(), 1);
    assert!(model.constraints().has_is_label(c));
    // Only hard-labelled samples left: the oldest overall go next (c at
    // stamp 5 is older than every training sample).
    model.set_max_samples(17).expect("valid");
    let report = model.update_if_due(0).expect("valid").expect("due");
    assert_eq!(report.forgotten, vec![c, SampleId(0)]);
    assert!(model.constraints().soft_link.is_empty());
    assert_eq!(model.constraints().hard.len(), 17);
    // The model still round-trips after forgetting.
    let bytes = model.to_bytes().expect("encode");
    assert_eq!(Model::from_bytes(&bytes).expect("decode"), model);
    assert!(model.set_max_samples(0).is_err());
}

/// Figure 4.4-like: an illumination shift moves new "keys" observations
/// towards the "wallet" colour. Labelling a few of them and updating
/// makes the model recognise the remaining shifted keys correctly.
#[test]
fn illumination_shift_end_to_end() {
    let run = |with_labels: bool| -> usize {
        let mut model = trained();
        let mut noise = Noise::new(21);
        let mut new_ids = Vec::new();
        for n in 0..8 {
            let h = hist(9.8, &mut noise);
            let rec = model
                .recognise(&h, Method::Colour, &mut no_sift())
                .expect("valid");
            let id = model
                .add_sample(h, None, 100_000 + n, rec.best_cluster())
                .expect("valid");
            new_ids.push(id);
        }
        if with_labels {
            for &id in &new_ids[..4] {
                model.add_label(id, "keys").expect("valid");
            }
        }
        model.update_if_due(0).expect("valid").expect("due");
        (0..10)
            .filter(|_| {
                let h = hist(9.8, &mut noise);
                model
                    .recognise(&h, Method::Colour, &mut no_sift())
                    .expect("valid")
                    .best_tag()
                    == Some("keys")
            })
            .count()
    };
    let without = run(false);
    let with = run(true);
    assert_eq!(without, 0);
    assert!(with > without, "with {with}, without {without}");
    assert_eq!(with, 10);
}

#[test]
fn round_trip_bytes() {
    let mut model = trained();
    let mut noise = Noise::new(10);
    let id = model
        .add_sample(hist(3.0, &mut noise), Some(descriptors(1)), 77, None)
        .expect("valid");
    model.add_soft(id, SampleId(2), 0.25).expect("valid");
    model.add_not(id, "phone").expect("valid");
    let bytes = model.to_bytes().expect("encode");
    let back = Model::from_bytes(&bytes).expect("decode");
    assert_eq!(back, model);
    assert_eq!(back.to_bytes().expect("encode"), bytes);
}

/// Decodes valid bytes into a CBOR map, lets `edit` change it, re-encodes.
fn edit_value(
    model: &Model,
    edit: impl FnOnce(&mut Vec<(ciborium::Value, ciborium::Value)>),
) -> Vec<u8> {
    let bytes = model.to_bytes().expect("encode");
    let mut value: ciborium::Value = ciborium::from_reader(bytes.as_slice()).expect("decode");
    if let ciborium::Value::Map(entries) = &mut value {
        edit(entries);
    }
    let mut out = Vec::new();
    ciborium::into_writer(&value, &mut out).expect("encode");
    out
}

fn set_entry(entries: &mut [(ciborium::Value, ciborium::Value)], key: &str, v: ciborium::Value) {
    for (k, old) in entries.iter_mut() {
        if k.as_text() == Some(key) {
            *old = v;
            return;
        }
    }
}

#[test]
fn a_model_file_loads_and_a_bad_one_is_named() {
    let dir = tempfile::TempDir::new().expect("temp dir");
    let model = trained();
    let path = dir.path().join("model.cbor");
    std::fs::write(&path, model.to_bytes().expect("encode")).expect("write");
    assert_eq!(Model::load(&path).expect("load"), model);

    let garbage = dir.path().join("garbage.cbor");
    std::fs::write(&garbage, b"\xffnot a model").expect("write");
    let err = Model::load(&garbage).expect_err("garbage");
    assert!(
        matches!(&err, ModelLoadError::Invalid { path, source: ModelError::Decode(_) } if path == &garbage),
        "{err:?}"
    );
    assert!(
        err.to_string().starts_with(&format!(
            "{}: cannot decode model file: ",
            garbage.display()
        )),
        "{err}"
    );

    // A file that is not there, and no shipped model of its name: both said.
    let missing = dir.path().join("none.cbor");
    let err = Model::load(&missing).expect_err("missing");
    assert!(matches!(err, ModelLoadError::Missing(_)), "{err:?}");
    assert!(
        err.to_string().starts_with(&format!(
            "{}: no such file, and no model named `none`",
            missing.display()
        )),
        "{err}"
    );
}

#[test]
fn from_bytes_checks_format_and_version() {
    let model = trained();
    let wrong = edit_value(&model, |e| set_entry(e, "format", "other-model".into()));
    assert!(
        matches!(Model::from_bytes(&wrong), Err(ModelError::Format { found }) if found.contains("other-model"))
    );
    let missing = edit_value(&model, |e| e.retain(|(k, _)| k.as_text() != Some("format")));
    assert!(matches!(
        Model::from_bytes(&missing),
        Err(ModelError::Format { .. })
    ));
    let v3 = edit_value(&model, |e| set_entry(e, "version", 3.into()));
    let err = Model::from_bytes(&v3).expect_err("version 3");
    assert_eq!(err, ModelError::Version { found: 3 });
    assert!(err.to_string().contains("version 3, this build reads 2"));
    // A version 1 file kept no keypoint positions: it is refused, saying so.
    let v1 = edit_value(&model, |e| set_entry(e, "version", 1.into()));
    let err = Model::from_bytes(&v1).expect_err("version 1").to_string();
    assert!(err.contains("train the model again"), "{err}");
    let text_version = edit_value(&model, |e| set_entry(e, "version", "1".into()));
    assert!(
        matches!(Model::from_bytes(&text_version), Err(ModelError::Invalid { field, .. }) if field == "version")
    );
    let no_field = edit_value(&model, |e| {
        e.retain(|(k, _)| k.as_text() != Some("samples"))
    });
    assert!(matches!(
        Model::from_bytes(&no_field),
        Err(ModelError::Decode(_))
    ));
    let mut not_map = Vec::new();
    ciborium::into_writer(&42u8, &mut not_map).expect("encode");
    assert!(matches!(
        Model::from_bytes(&not_map),
        Err(ModelError::Format { .. })
    ));
    assert!(matches!(Model::from_bytes(&[]), Err(ModelError::Decode(_))));
    let mut trailing = model.to_bytes().expect("encode");
    trailing.push(0);
    assert!(matches!(
        Model::from_bytes(&trailing),
        Err(ModelError::Decode(_))
    ));
    // An array header claiming 2^63 elements must fail, not allocate.
    let huge = [0x9b, 0x80, 0, 0, 0, 0, 0, 0, 0];
    assert!(Model::from_bytes(&huge).is_err());
    for header in [0x5b, 0x7b, 0xbb] {
        // Byte string, text string and map headers claiming 2^63 entries.
        let huge = [header, 0x80, 0, 0, 0, 0, 0, 0, 0];
        assert!(Model::from_bytes(&huge).is_err());
    }
    // Deep nesting hits the decoder's recursion limit, not the stack.
    let deep = vec![0x81u8; 100_000];
    assert!(Model::from_bytes(&deep).is_err());
}

/// Mutates a valid model's fields (bypassing intake checks), encodes it
/// and expects `from_bytes` to name `field`.
fn expect_invalid(mutate: impl FnOnce(&mut Model), field: &str) {
    let mut model = trained();
    mutate(&mut model);
    let bytes = model.to_bytes().expect("encode");
    match Model::from_bytes(&bytes) {
        Err(ModelError::Invalid { field: f, .. }) => assert_eq!(f, field),
        other => panic!("expected Invalid {{ field: {field} }}, got {other:?}"),
    }
}

#[test]
fn from_bytes_validation_rules() {
    expect_invalid(
        |m| {
            m.samples[2].hist.push(0.0);
        },
        "samples[2].hist",
    );
    expect_invalid(|m| m.samples[3].hist[5] = f32::NAN, "samples[3].hist[5]");
    expect_invalid(|m| m.samples[3].hist[6] = -0.1, "samples[3].hist[6]");
    expect_invalid(
        |m| m.samples[3].hist[7] = f32::INFINITY,
        "samples[3].hist[7]",
    );
    expect_invalid(
        |m| {
            m.clusters[1].centroid.pop();
        },
        "clusters[1].centroid",
    );
    expect_invalid(
        |m| m.clusters[1].centroid[0] = f32::NAN,
        "clusters[1].centroid[0]",
    );
    expect_invalid(|m| m.clusters[0].tag = "Not OK".into(), "clusters[0].tag");
    expect_invalid(|m| m.clusters.clear(), "clusters");
    expect_invalid(
        |m| m.samples[4].label = Some(String::new()),
        "samples[4].label",
    );
    expect_invalid(
        |m| {
            m.assignment.pop();
        },
        "assignment",
    );
    expect_invalid(|m| m.assignment[5] = 3, "assignment[5]");
    expect_invalid(|m| m.samples[6].id = SampleId(2), "samples[6].id");
    expect_invalid(|m| m.next_id = 17, "next_id");
    expect_invalid(
        |m| {
            m.samples[0].sift = Some(Descriptors {
                rows: 2,
                data: vec![0.0; 255],
                points_px: vec![[0.0; 2]; 2],
            })
        },
        "samples[0].sift.data",
    );
    expect_invalid(
        |m| {
            m.samples[0].sift = Some(Descriptors {
                rows: usize::MAX,
                data: vec![],
                points_px: vec![],
            })
        },
        "samples[0].sift.data",
    );
    expect_invalid(
        |m| {
            let mut d = descriptors(1);
            d.data[3] = f32::NAN;
            m.samples[1].sift = Some(d);
        },
        "samples[1].sift.data[3]",
    );
    expect_invalid(
        |m| {
            let mut d = descriptors(2);
            d.points_px.pop();
            m.samples[1].sift = Some(d);
        },
        "samples[1].sift.points_px",
    );
    expect_invalid(
        |m| {
            let mut d = descriptors(2);
            d.points_px[1][0] = f32::INFINITY;
            m.samples[1].sift = Some(d);
        },
        "samples[1].sift.points_px[1]",
    );
    expect_invalid(|m| m.params.t_r = 2.0, "params.t_r");
    expect_invalid(|m| m.params.alpha = f64::NAN, "params.alpha");
    expect_invalid(|m| m.update_params.max_iter = 0, "update_params.max_iter");
    expect_invalid(|m| m.max_samples = 0, "max_samples");
    expect_invalid(
        |m| m.constraints.hard[0].sample = SampleId(500),
        "constraints.hard[0].sample",
    );
    expect_invalid(
        |m| m.constraints.hard[1].label = HardLabel::IsNot(3),
        "constraints.hard[1].label",
    );
    expect_invalid(
        |m| {
            m.constraints.must_link.push(Link {
                a: SampleId(0),
                b: SampleId(500),
            })
        },
        "constraints.must_link[0].b",
    );
    expect_invalid(
        |m| {
            m.constraints.cannot_link.push(Link {
                a: SampleId(501),
                b: SampleId(0),
            })
        },
        "constraints.cannot_link[0].a",
    );
    expect_invalid(
        |m| {
            m.constraints.must_link.push(Link {
                a: SampleId(1),
                b: SampleId(1),
            })
        },
        "constraints.must_link[0]",
    );
    expect_invalid(
        |m| {
            m.constraints.soft_link.push(SoftLink {
                a: SampleId(1),
                b: SampleId(2),
                r_sift: 1.5,
            })
        },
        "constraints.soft_link[0].r_sift",
    );
}

proptest! {
    #[test]
    fn from_bytes_never_panics_on_arbitrary_bytes(bytes in prop::collection::vec(any::<u8>(), 0..512)) {
        let _ = Model::from_bytes(&bytes);
    }

    #[test]
    fn from_bytes_never_panics_on_mutated_bytes(
        flips in prop::collection::vec((any::<prop::sample::Index>(), any::<u8>()), 1..8),
        cut in any::<prop::sample::Index>(),
        truncate in any::<bool>(),
    ) {
        let mut bytes = small_model_bytes();
        for (at, value) in flips {
            let i = at.index(bytes.len());
            bytes[i] = value;
        }
        if truncate {
            bytes.truncate(cut.index(bytes.len()));
        }
        if let Ok(model) = Model::from_bytes(&bytes) {
            // Whatever decodes must be fully usable.
            let h = vec![1.0 / HIST_BINS as f32; HIST_BINS];
            let _ = model.recognise(&h, Method::Cascade, &mut |_: SampleId| 1);
            prop_assert!(model.to_bytes().is_ok());
        }
    }

    #[test]
    fn model_recognise_never_panics(
        hist in prop::collection::vec(0.0f32..1e30, HIST_BINS),
        m in any::<u32>(),
        method in prop_oneof![Just(Method::Colour), Just(Method::Sift), Just(Method::Cascade)],
    ) {
        let model = small_model();
        let rec = model.recognise(&hist, method, &mut |_: SampleId| m);
        prop_assert!(rec.is_ok());
    }
}

fn small_model() -> Model {
    let mut noise = Noise::new(11);
    let (mut model, _) = Model::train(
        training_set(2, &mut noise),
        None,
        1,
        RecogniseParams::default(),
    )
    .expect("valid");
    let id = model
        .add_sample(hist(10.0, &mut noise), Some(descriptors(1)), 9, None)
        .expect("valid");
    model.add_soft(id, SampleId(0), 0.5).expect("valid");
    model.add_must(id, SampleId(1)).expect("valid");
    model.add_not(id, "phone").expect("valid");
    model
}

fn small_model_bytes() -> Vec<u8> {
    small_model().to_bytes().expect("encode")
}

#[test]
fn a_model_keeps_the_colour_it_was_trained_in_and_an_older_file_is_the_cameras() {
    let mut noise = Noise::new(5);
    let (adapted, _) = Model::train_in(
        Colour::LightAdapted,
        training_set(4, &mut noise),
        None,
        3,
        RecogniseParams::default(),
    )
    .expect("valid training set");
    assert_eq!(adapted.colour(), Colour::LightAdapted);
    assert_eq!(trained().colour(), Colour::Camera);
    let back = Model::from_bytes(&adapted.to_bytes().expect("encode")).expect("decode");
    assert_eq!(back.colour(), Colour::LightAdapted);
    // Files from before models recorded their colour were all trained on
    // the camera's.
    let older = edit_value(&adapted, |e| {
        e.retain(|(k, _)| k.as_text() != Some("colour"))
    });
    assert_eq!(
        Model::from_bytes(&older).expect("decode").colour(),
        Colour::Camera
    );
    let sepia = edit_value(&adapted, |e| set_entry(e, "colour", "sepia".into()));
    let err = Model::from_bytes(&sepia)
        .expect_err("unknown colour")
        .to_string();
    assert!(err.contains("sepia"), "{err}");
}
