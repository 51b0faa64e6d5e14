use super::*;
use proptest::prelude::*;

/// Records every call and answers from a table.
struct Recorder {
    answers: Vec<(SampleId, u32)>,
    calls: Vec<SampleId>,
}

impl SiftMatcher for Recorder {
    fn matches(&mut self, representative: SampleId) -> u32 {
        self.calls.push(representative);
        self.answers
            .iter()
            .find(|(id, _)| *id == representative)
            .map_or(0, |(_, m)| *m)
    }
}

fn recorder(answers: &[(u64, u32)]) -> Recorder {
    Recorder {
        answers: answers.iter().map(|&(i, m)| (SampleId(i), m)).collect(),
        calls: Vec::new(),
    }
}

/// Three 2-D clusters; representatives are samples 10, 11, 12.
const CENTROIDS: [[f32; 2]; 3] = [[0.0, 0.0], [4.0, 0.0], [0.0, 3.0]];

fn views<'a>(tags: [&'a str; 3]) -> Vec<ClusterView<'a>> {
    CENTROIDS
        .iter()
        .zip(tags)
        .enumerate()
        .map(|(i, (c, tag))| ClusterView {
            tag,
            centroid: c.as_slice(),
            representative: Some(SampleId(10 + i as u64)),
        })
        .collect()
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-9
}

#[test]
fn membership_formula_three_clusters() {
    // Object at (1, 0): d = 1, 3, sqrt(10); 1/d² = 1, 1/9, 1/10.
    let clusters = views(["keys", "wallet", "phone"]);
    let rec = recognise(
        &RecogniseParams::default(),
        &[1.0, 0.0],
        &clusters,
        2.0,
        Method::Colour,
        &mut recorder(&[]),
    )
    .expect("valid");
    let s = 1.0 + 1.0 / 9.0 + 1.0 / 10.0;
    let expect = [1.0 / s, (1.0 / 9.0) / s, (1.0 / 10.0) / s];
    for (got, want) in rec.memberships.iter().zip(expect) {
        assert!(close(*got, want), "{got} vs {want}");
    }
    assert!(close(rec.memberships.iter().sum::<f64>(), 1.0));
    assert_eq!(rec.best_cluster(), Some(0));
    assert_eq!(rec.best_tag(), Some("keys"));
}

#[test]
fn discards_far_object() {
    let clusters = views(["keys", "wallet", "phone"]);
    let mut m = recorder(&[(10, 5)]);
    // Nearest centroid to (20, 20) is (4, 0): sqrt(656) ≈ 25.6 > 2 * 1.0.
    let rec = recognise(
        &RecogniseParams::default(),
        &[20.0, 20.0],
        &clusters,
        1.0,
        Method::Cascade,
        &mut m,
    )
    .expect("valid");
    match rec.outcome {
        Outcome::Discarded {
            min_distance,
            limit,
        } => {
            assert!(close(min_distance, 656f64.sqrt()));
            assert!(close(limit, 2.0));
        }
        other => panic!("expected discard, got {other:?}"),
    }
    assert_eq!(rec.sift_calls, 0);
    assert!(m.calls.is_empty());
    assert_eq!(rec.best_tag(), None);
    // Just outside the limit (2.1 > 2 * 1.0): discarded.
    let rec = recognise(
        &RecogniseParams::default(),
        &[0.0, -2.1],
        &clusters,
        1.0,
        Method::Colour,
        &mut m,
    )
    .expect("valid");
    assert!(matches!(rec.outcome, Outcome::Discarded { .. }));
    // Just inside the limit: not discarded.
    let rec = recognise(
        &RecogniseParams::default(),
        &[0.0, -1.9],
        &clusters,
        1.0,
        Method::Colour,
        &mut m,
    )
    .expect("valid");
    assert!(matches!(rec.outcome, Outcome::Recognised { .. }));
}

#[test]
fn colour_clear_case_never_calls_matcher() {
    let clusters = views(["keys", "wallet", "phone"]);
    let mut m = recorder(&[(10, 50), (11, 50), (12, 50)]);
    // Object at (0.5, 0): R_0 = 4 / (4 + 1/12.25 + 1/9.25) ≈ 0.955 > 0.7.
    let rec = recognise(
        &RecogniseParams::default(),
        &[0.5, 0.0],
        &clusters,
        2.0,
        Method::Cascade,
        &mut m,
    )
    .expect("valid");
    assert_eq!(rec.sift_calls, 0);
    assert!(m.calls.is_empty());
    assert!(rec.r_sift.is_empty());
    assert_eq!(rec.soft_link, None);
    assert_eq!(rec.best_tag(), Some("keys"));
}

#[test]
fn ambiguous_case_consults_only_plausible_clusters() {
    let clusters = views(["keys", "wallet", "phone"]);
    // Object at (2, 0): d = 2, 2, sqrt(13); 1/d² = 1/4, 1/4, 1/13.
    let s = 0.25 + 0.25 + 1.0 / 13.0;
    let r = [0.25 / s, 0.25 / s, (1.0 / 13.0) / s]; // ≈ 0.433, 0.433, 0.133
    assert!(r[2] < 0.2 && r[0] > 0.2 && r[0] < 0.7);
    // Cluster 2 would match a lot, but must not be asked.
    let mut m = recorder(&[(10, 10), (11, 30), (12, 1000)]);
    let rec = recognise(
        &RecogniseParams::default(),
        &[2.0, 0.0],
        &clusters,
        2.0,
        Method::Cascade,
        &mut m,
    )
    .expect("valid");
    assert_eq!(m.calls, vec![SampleId(10), SampleId(11)]);
    assert_eq!(rec.sift_calls, 2);
    let r_sift = [0.25, 0.75, 0.0];
    for (got, want) in rec.r_sift.iter().zip(r_sift) {
        assert!(close(*got, want));
    }
    assert_eq!(rec.soft_link, Some((SampleId(11), 0.75)));
    // similarity = R + 1.2 R_SIFT: 0.433+0.3, 0.433+0.9, 0.133.
    let Outcome::Recognised { best_cluster, tags } = &rec.outcome else {
        panic!("expected recognition");
    };
    assert_eq!(*best_cluster, 1);
    assert_eq!(tags.len(), 2);
    assert_eq!(tags[0].0, "wallet");
    assert!(close(tags[0].1, r[1] + 1.2 * 0.75));
    assert_eq!(tags[1].0, "keys");
    assert!(close(tags[1].1, r[0] + 1.2 * 0.25));
}

#[test]
fn ambiguous_case_without_any_match_uses_colour() {
    let clusters = views(["keys", "wallet", "phone"]);
    let mut m = recorder(&[]);
    let rec = recognise(
        &RecogniseParams::default(),
        &[2.0, 0.0],
        &clusters,
        2.0,
        Method::Cascade,
        &mut m,
    )
    .expect("valid");
    assert_eq!(rec.sift_calls, 2);
    assert_eq!(rec.soft_link, None);
    assert_eq!(rec.r_sift, vec![0.0, 0.0, 0.0]);
    // Tie between clusters 0 and 1 goes to the lower index.
    assert_eq!(rec.best_cluster(), Some(0));
}

#[test]
fn several_tags_and_shared_tags_keep_highest_score() {
    // Clusters 0 and 1 share "keys". Object at (2.1, 0), colour only:
    // 1/d² = 1/4.41, 1/3.61, 1/13.41 → R ≈ 0.392, 0.479, 0.129; "keys"
    // is reported once, with cluster 1's (higher) score.
    let clusters = views(["keys", "keys", "phone"]);
    let rec = recognise(
        &RecogniseParams::default(),
        &[2.1, 0.0],
        &clusters,
        2.0,
        Method::Colour,
        &mut recorder(&[]),
    )
    .expect("valid");
    let Outcome::Recognised { tags, .. } = &rec.outcome else {
        panic!("expected recognition");
    };
    let s = 1.0 / 4.41 + 1.0 / 3.61 + 1.0 / 13.41;
    assert_eq!(tags.len(), 1);
    assert_eq!(tags[0].0, "keys");
    assert!((tags[0].1 - (1.0 / 3.61) / s).abs() < 1e-6, "{}", tags[0].1);
    // With distinct tags and a lower threshold, all three are reported in
    // score order.
    let clusters = views(["keys", "wallet", "phone"]);
    let params = RecogniseParams {
        th_tag: 0.1,
        ..RecogniseParams::default()
    };
    let rec = recognise(
        &params,
        &[2.1, 0.0],
        &clusters,
        2.0,
        Method::Colour,
        &mut recorder(&[]),
    )
    .expect("valid");
    let Outcome::Recognised { tags, .. } = &rec.outcome else {
        panic!("expected recognition");
    };
    let names: Vec<&str> = tags.iter().map(|(t, _)| t.as_str()).collect();
    assert_eq!(names, vec!["wallet", "keys", "phone"]);
    assert!(tags.windows(2).all(|w| w[0].1 >= w[1].1));
}

#[test]
fn sift_only_calls_every_cluster() {
    let mut clusters = views(["keys", "wallet", "phone"]);
    let mut m = recorder(&[(10, 1), (11, 2), (12, 7)]);
    // Even an object colour-identical to cluster 0 is matched everywhere.
    let rec = recognise(
        &RecogniseParams::default(),
        &[0.0, 0.0],
        &clusters,
        2.0,
        Method::Sift,
        &mut m,
    )
    .expect("valid");
    assert_eq!(m.calls, vec![SampleId(10), SampleId(11), SampleId(12)]);
    assert_eq!(rec.sift_calls, 3);
    assert_eq!(rec.best_cluster(), Some(2));
    assert_eq!(rec.best_tag(), Some("phone"));
    assert!(close(rec.r_sift[2], 0.7));
    assert_eq!(rec.soft_link, None);
    // No matches at all → NoMatch; a cluster without representative is
    // not called.
    clusters[1].representative = None;
    let mut m = recorder(&[]);
    let rec = recognise(
        &RecogniseParams::default(),
        &[0.0, 0.0],
        &clusters,
        2.0,
        Method::Sift,
        &mut m,
    )
    .expect("valid");
    assert_eq!(rec.outcome, Outcome::NoMatch);
    assert_eq!(rec.sift_calls, 2);
}

#[test]
fn zero_distance_splits_membership() {
    let centroids = [[1.0f32, 1.0], [1.0, 1.0], [5.0, 5.0]];
    let clusters: Vec<ClusterView<'_>> = centroids
        .iter()
        .map(|c| ClusterView {
            tag: "keys",
            centroid: c.as_slice(),
            representative: None,
        })
        .collect();
    let rec = recognise(
        &RecogniseParams::default(),
        &[1.0, 1.0],
        &clusters,
        0.0,
        Method::Cascade,
        &mut recorder(&[]),
    )
    .expect("valid");
    assert_eq!(rec.memberships, vec![0.5, 0.5, 0.0]);
    // max R = 0.5 ≤ 0.7 → SIFT step, but no representatives → no calls.
    assert_eq!(rec.sift_calls, 0);
    assert_eq!(rec.best_cluster(), Some(0));
    assert_eq!(memberships(&[0.0, 2.0]), vec![1.0, 0.0]);
    assert!(memberships(&[]).is_empty());
}

#[test]
fn input_errors() {
    let clusters = views(["keys", "wallet", "phone"]);
    let p = RecogniseParams::default();
    let mut m = recorder(&[]);
    assert_eq!(
        recognise(&p, &[1.0], &clusters, 1.0, Method::Colour, &mut m),
        Err(RecogniseError::HistogramLength {
            expected: 2,
            found: 1
        })
    );
    assert_eq!(
        recognise(&p, &[1.0, f32::NAN], &clusters, 1.0, Method::Colour, &mut m),
        Err(RecogniseError::NonFiniteHistogram { bin: 1 })
    );
    assert_eq!(
        recognise(&p, &[1.0, 0.0], &[], 1.0, Method::Colour, &mut m),
        Err(RecogniseError::NoClusters)
    );
    assert!(matches!(
        recognise(&p, &[1.0, 0.0], &clusters, -1.0, Method::Colour, &mut m),
        Err(RecogniseError::BadMaxIntraDistance(_))
    ));
}

#[test]
fn params_validate_names_field() {
    let ok = RecogniseParams::default();
    assert!(ok.validate().is_ok());
    let cases = [
        (RecogniseParams { q: 0.0, ..ok }, "q"),
        (RecogniseParams { t_r: 1.5, ..ok }, "t_r"),
        (RecogniseParams { t_r_low: 0.8, ..ok }, "t_r_low"),
        (
            RecogniseParams {
                alpha: f64::NAN,
                ..ok
            },
            "alpha",
        ),
        (RecogniseParams { th_tag: -0.1, ..ok }, "th_tag"),
    ];
    for (p, name) in cases {
        assert!(
            matches!(p.validate(), Err(RecogniseError::InvalidParam { field, .. }) if field == name),
            "{name}"
        );
    }
}

fn method() -> impl Strategy<Value = Method> {
    prop_oneof![
        Just(Method::Colour),
        Just(Method::Sift),
        Just(Method::Cascade)
    ]
}

proptest! {
    #[test]
    fn recognise_never_panics(
        hist in prop::collection::vec(prop::num::f32::NORMAL | prop::num::f32::ZERO | prop::num::f32::SUBNORMAL, 2),
        centroids in prop::collection::vec(prop::collection::vec(-1e30f32..1e30, 2), 1..5),
        intra in 0.0f64..1e6,
        counts in prop::collection::vec(any::<u32>(), 5),
        method in method(),
    ) {
        let clusters: Vec<ClusterView<'_>> = centroids
            .iter()
            .enumerate()
            .map(|(i, c)| ClusterView {
                tag: if i % 2 == 0 { "a" } else { "b" },
                centroid: c.as_slice(),
                representative: Some(SampleId(i as u64)),
            })
            .collect();
        let mut matcher = |id: SampleId| counts[(id.0 as usize) % counts.len()];
        let rec = recognise(&RecogniseParams::default(), &hist, &clusters, intra, method, &mut matcher)
            .expect("valid input");
        prop_assert_eq!(rec.memberships.len(), clusters.len());
        prop_assert!(rec.memberships.iter().all(|r| r.is_finite() && *r >= 0.0));
        if let Outcome::Recognised { best_cluster, .. } = rec.outcome {
            prop_assert!(best_cluster < clusters.len());
        }
    }
}
