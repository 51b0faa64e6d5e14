use super::*;

/// Deterministic jitter in [-0.5, 0.5).
fn jitter(rng: &mut Xoshiro256PlusPlus) -> f32 {
    (rng.random::<f64>() - 0.5) as f32
}

fn blobs(centres: &[[f32; 2]], per: usize, spread: f32, seed: u64) -> Vec<Vec<f32>> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut out = Vec::new();
    for c in centres {
        for _ in 0..per {
            out.push(vec![
                c[0] + spread * jitter(&mut rng),
                c[1] + spread * jitter(&mut rng),
            ]);
        }
    }
    out
}

fn ids(n: usize) -> Vec<SampleId> {
    (0..n as u64).map(SampleId).collect()
}

#[test]
fn kmeans_separates_blobs() {
    let centres = [[0.0, 0.0], [10.0, 0.0], [0.0, 10.0]];
    let pts = blobs(&centres, 20, 1.0, 7);
    for seed in 0..10 {
        let c = kmeans(&pts, 3, seed, 100).expect("valid input");
        assert!(c.converged);
        for (blob, members) in c.assignment.chunks(20).enumerate() {
            let first = members[0];
            assert!(members.iter().all(|&j| j == first));
            let centre = &c.centroids[first];
            assert!(distance(centre, &centres[blob]) < 0.5, "seed {seed}");
        }
        let mut used: Vec<usize> = (0..3).map(|b| c.assignment[b * 20]).collect();
        used.sort_unstable();
        assert_eq!(used, vec![0, 1, 2]);
    }
}

#[test]
fn kmeans_same_seed_same_result() {
    let pts = blobs(&[[0.0, 0.0], [3.0, 0.0], [1.5, 2.0]], 15, 3.0, 3);
    let a = kmeans(&pts, 3, 42, 100).expect("valid");
    let b = kmeans(&pts, 3, 42, 100).expect("valid");
    assert_eq!(a, b);
}

#[test]
fn kmeans_errors() {
    let pts = vec![vec![0.0, 0.0], vec![1.0, 1.0]];
    assert_eq!(kmeans(&pts, 0, 1, 10), Err(ClusterError::ZeroClusters));
    assert_eq!(
        kmeans(&pts, 3, 1, 10),
        Err(ClusterError::TooManyClusters { k: 3, points: 2 })
    );
    let ragged = vec![vec![0.0, 0.0], vec![1.0]];
    assert!(matches!(
        kmeans(&ragged, 1, 1, 10),
        Err(ClusterError::Ragged { index: 1, .. })
    ));
    let nan = vec![vec![0.0, 0.0], vec![1.0, f32::NAN]];
    assert_eq!(
        kmeans(&nan, 1, 1, 10),
        Err(ClusterError::NonFinite { index: 1, dim: 1 })
    );
    assert!(kmeans(&[], 1, 1, 10).is_err());
}

#[test]
fn kmeans_duplicates_do_not_panic() {
    let pts = vec![vec![1.0, 1.0]; 5];
    let c = kmeans(&pts, 3, 9, 10).expect("valid");
    assert_eq!(c.centroids.len(), 3);
    assert!(c.assignment.iter().all(|&j| j < 3));
}

/// Two clusters at x = 0 and x = 10 and a boundary sample 0 at x = 5.2
/// (slightly closer to the right cluster). The boundary sample comes first
/// in processing order: with symmetric links, the sample processed first
/// is the one that follows its partner's current label.
fn boundary_setup() -> (Vec<Vec<f32>>, Vec<usize>, Vec<Vec<f32>>) {
    let pts = vec![
        vec![5.2, 0.5],
        vec![0.0, 0.0],
        vec![0.0, 1.0],
        vec![10.0, 0.0],
        vec![10.0, 1.0],
    ];
    let assignment = vec![1, 0, 0, 1, 1];
    let centroids = vec![vec![0.0, 0.5], vec![10.0, 0.5]];
    (pts, assignment, centroids)
}

fn run(pts: &[Vec<f32>], a: &[usize], c: &[Vec<f32>], cs: &ConstraintSet) -> Clustering {
    constrained_update(
        pts,
        &ids(pts.len()),
        None,
        a,
        c,
        cs,
        &ConstrainedParams::default(),
    )
    .expect("valid")
}

#[test]
fn boundary_sample_without_constraints_stays_right() {
    let (pts, a, c) = boundary_setup();
    let out = run(&pts, &a, &c, &ConstraintSet::new());
    assert_eq!(out.assignment, vec![1, 0, 0, 1, 1]);
    assert!(out.converged);
}

#[test]
fn must_link_pulls_boundary_sample() {
    let (pts, a, c) = boundary_setup();
    let mut cs = ConstraintSet::new();
    cs.must_link.push(Link {
        a: SampleId(0),
        b: SampleId(1),
    });
    let out = run(&pts, &a, &c, &cs);
    assert_eq!(out.assignment, vec![0, 0, 0, 1, 1]);
    assert_eq!(out.skipped_constraints, 0);
}

#[test]
fn must_link_is_symmetric_first_processed_follows() {
    // The same link, but the left sample is processed before the boundary
    // sample: it follows its partner's current (right) label, because
    // β·d² = 0.02·~27 < w_m = 10. Documented order dependence.
    let (mut pts, mut a, c) = boundary_setup();
    pts.swap(0, 1);
    a.swap(0, 1);
    let mut cs = ConstraintSet::new();
    cs.must_link.push(Link {
        a: SampleId(1),
        b: SampleId(0),
    });
    let out = run(&pts, &a, &c, &cs);
    assert_eq!(out.assignment[..2], [1, 1]);
}

#[test]
fn cannot_link_pushes_sample_out() {
    // Sample 0 at x = 4.8 is closer to the left cluster; a cannot-link
    // with sample 1 (left) pushes it to the right.
    let (mut pts, _, c) = boundary_setup();
    pts[0] = vec![4.8, 0.5];
    let a = vec![0, 0, 0, 1, 1];
    let out = run(&pts, &a, &c, &ConstraintSet::new());
    assert_eq!(out.assignment[0], 0);
    let mut cs = ConstraintSet::new();
    cs.cannot_link.push(Link {
        a: SampleId(1),
        b: SampleId(0),
    });
    let out = run(&pts, &a, &c, &cs);
    assert_eq!(out.assignment, vec![1, 0, 0, 1, 1]);
}

#[test]
fn soft_link_weight_scales_penalty() {
    // Distance cost difference for sample 0: 0.02*(5.2² - 4.8²) = 0.08.
    // w_s * r = 2 * 0.01 = 0.02 < 0.08: stays; 2 * 0.5 = 1.0 > 0.08: moves.
    let (pts, a, c) = boundary_setup();
    for (r, expect) in [(0.01, 1), (0.5, 0)] {
        let mut cs = ConstraintSet::new();
        cs.soft_link.push(SoftLink {
            a: SampleId(0),
            b: SampleId(1),
            r_sift: r,
        });
        let out = run(&pts, &a, &c, &cs);
        assert_eq!(out.assignment[0], expect, "r_sift {r}");
    }
}

#[test]
fn is_not_moves_to_next_closest_cluster() {
    let pts = vec![vec![0.0], vec![3.0], vec![10.0], vec![1.0]];
    let c = vec![vec![0.0], vec![3.0], vec![10.0]];
    let a = vec![0, 1, 2, 0];
    let mut cs = ConstraintSet::new();
    cs.hard.push(HardConstraint {
        sample: SampleId(3),
        label: HardLabel::IsNot(0),
    });
    let out = constrained_update(
        &pts,
        &ids(4),
        None,
        &a,
        &c,
        &cs,
        &ConstrainedParams::default(),
    )
    .expect("valid");
    assert_eq!(out.assignment[3], 1);
    // Excluding 0 and 1 leaves 2.
    cs.hard.push(HardConstraint {
        sample: SampleId(3),
        label: HardLabel::IsNot(1),
    });
    let out = constrained_update(
        &pts,
        &ids(4),
        None,
        &a,
        &c,
        &cs,
        &ConstrainedParams::default(),
    )
    .expect("valid");
    assert_eq!(out.assignment[3], 2);
}

#[test]
fn hard_weight_moves_centroid_toward_labelled_sample() {
    let pts = vec![vec![0.0], vec![2.0], vec![10.0]];
    let c = vec![vec![1.0], vec![10.0]];
    let a = vec![0, 0, 1];
    let mut cs = ConstraintSet::new();
    cs.hard.push(HardConstraint {
        sample: SampleId(1),
        label: HardLabel::Is(0),
    });
    let out = constrained_update(
        &pts,
        &ids(3),
        None,
        &a,
        &c,
        &cs,
        &ConstrainedParams::default(),
    )
    .expect("valid");
    // (0*1 + 2*2) / 3
    assert!((out.centroids[0][0] - 4.0 / 3.0).abs() < 1e-6);
    assert_eq!(out.assignment, vec![0, 0, 1]);
}

#[test]
fn no_constraints_equals_lloyd_from_same_start() {
    let pts = blobs(&[[0.0, 0.0], [4.0, 0.0], [2.0, 3.0]], 20, 4.0, 11);
    let start = vec![pts[0].clone(), pts[1].clone(), pts[2].clone()];
    let plain = lloyd(&pts, &start, 100).expect("valid");
    let start_assignment = assign_nearest(&pts, &start);
    let constrained = constrained_update(
        &pts,
        &ids(pts.len()),
        None,
        &start_assignment,
        &start,
        &ConstraintSet::new(),
        &ConstrainedParams {
            max_iter: 100,
            ..ConstrainedParams::default()
        },
    )
    .expect("valid");
    assert!(plain.converged && constrained.converged);
    assert_eq!(plain.assignment, constrained.assignment);
    assert_eq!(plain.centroids, constrained.centroids);
    assert!(plain.iterations > 1, "the example should need refinement");
}

#[test]
fn unknown_and_invalid_constraints_are_skipped_and_counted() {
    let (pts, a, c) = boundary_setup();
    let mut cs = ConstraintSet::new();
    cs.hard.push(HardConstraint {
        sample: SampleId(99),
        label: HardLabel::Is(0),
    });
    cs.hard.push(HardConstraint {
        sample: SampleId(1),
        label: HardLabel::Is(7),
    });
    cs.must_link.push(Link {
        a: SampleId(4),
        b: SampleId(4),
    });
    cs.cannot_link.push(Link {
        a: SampleId(4),
        b: SampleId(100),
    });
    cs.soft_link.push(SoftLink {
        a: SampleId(4),
        b: SampleId(0),
        r_sift: f64::NAN,
    });
    let out = constrained_update(
        &pts,
        &ids(5),
        None,
        &a,
        &c,
        &cs,
        &ConstrainedParams::default(),
    )
    .expect("valid");
    assert_eq!(out.skipped_constraints, 5);
    assert_eq!(out.assignment[0], 1);
}

#[test]
fn constrained_update_input_errors() {
    let (pts, a, c) = boundary_setup();
    let p = ConstrainedParams::default();
    let cs = ConstraintSet::new();
    assert!(matches!(
        constrained_update(&pts, &ids(4), None, &a, &c, &cs, &p),
        Err(ClusterError::LengthMismatch { what: "ids", .. })
    ));
    let dup = vec![
        SampleId(0),
        SampleId(1),
        SampleId(2),
        SampleId(3),
        SampleId(0),
    ];
    assert_eq!(
        constrained_update(&pts, &dup, None, &a, &c, &cs, &p),
        Err(ClusterError::DuplicateId(0))
    );
    let bad_a = vec![1, 0, 0, 1, 2];
    assert!(matches!(
        constrained_update(&pts, &ids(5), None, &bad_a, &c, &cs, &p),
        Err(ClusterError::AssignmentOutOfRange { index: 4, .. })
    ));
    let w = [1.0, 1.0, -1.0, 1.0, 1.0];
    assert_eq!(
        constrained_update(&pts, &ids(5), Some(&w), &a, &c, &cs, &p),
        Err(ClusterError::InvalidWeight { index: 2 })
    );
    assert_eq!(
        constrained_update(&pts, &ids(5), None, &a, &[], &cs, &p),
        Err(ClusterError::ZeroClusters)
    );
    let bad = ConstrainedParams {
        beta: f64::NAN,
        ..p
    };
    assert!(matches!(
        constrained_update(&pts, &ids(5), None, &a, &c, &cs, &bad),
        Err(ClusterError::InvalidParam { field: "beta", .. })
    ));
}

#[test]
fn params_validate_names_field() {
    let ok = ConstrainedParams::default();
    assert!(ok.validate().is_ok());
    let cases: [(ConstrainedParams, &str); 6] = [
        (ConstrainedParams { beta: 0.0, ..ok }, "beta"),
        (ConstrainedParams { w_m: -1.0, ..ok }, "w_m"),
        (
            ConstrainedParams {
                w_c: f64::INFINITY,
                ..ok
            },
            "w_c",
        ),
        (
            ConstrainedParams {
                w_s: f64::NAN,
                ..ok
            },
            "w_s",
        ),
        (
            ConstrainedParams {
                hard_weight: 0.0,
                ..ok
            },
            "hard_weight",
        ),
        (ConstrainedParams { max_iter: 0, ..ok }, "max_iter"),
    ];
    for (p, name) in cases {
        assert!(
            matches!(p.validate(), Err(ClusterError::InvalidParam { field, .. }) if field == name),
            "{name}"
        );
    }
}

/// Figure 4.4-like drift: after an illumination shift the new samples of
/// object A lie closer to B's cluster. Without constraints they are
/// absorbed by B; hard labels on a few of them drag A's (hard-weighted)
/// centroid along, so the remaining new A samples are recognised as A.
#[test]
fn illumination_shift_constraints_improve_recognition() {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(5);
    let mut pts = Vec::new();
    // Old A around (0,0), old B around (10,0), old C around (0,10).
    for c in [[0.0f32, 0.0], [10.0, 0.0], [0.0, 10.0]] {
        for _ in 0..4 {
            pts.push(vec![
                c[0] + 0.2 * jitter(&mut rng),
                c[1] + 0.2 * jitter(&mut rng),
            ]);
        }
    }
    let old = pts.len();
    // Shifted A samples around (5.6, 0): nearer B (4.4) than A (5.6).
    // Four of these eight get a hard label; ten more are held out.
    let shifted = 8;
    for _ in 0..shifted {
        pts.push(vec![5.6 + 0.1 * jitter(&mut rng), 0.1 * jitter(&mut rng)]);
    }
    let centroids = vec![vec![0.0, 0.0], vec![10.0, 0.0], vec![0.0, 10.0]];
    let mut assignment: Vec<usize> = (0..old).map(|i| i / 4).collect();
    // New samples join their best (nearest) cluster.
    for p in &pts[old..] {
        assignment.push(nearest(p, &centroids).map_or(0, |(j, _)| j));
    }
    assert!(assignment[old..].iter().all(|&j| j == 1));
    let params = ConstrainedParams::default();
    let held_out: Vec<Vec<f32>> = (0..10)
        .map(|_| vec![5.6 + 0.1 * jitter(&mut rng), 0.1 * jitter(&mut rng)])
        .collect();
    let accuracy = |c: &Clustering| -> usize {
        held_out
            .iter()
            .filter(|p| nearest(p, &c.centroids).map(|(j, _)| j) == Some(0))
            .count()
    };

    let plain = constrained_update(
        &pts,
        &ids(pts.len()),
        None,
        &assignment,
        &centroids,
        &ConstraintSet::new(),
        &params,
    )
    .expect("valid");
    let mut cs = ConstraintSet::new();
    for i in 0..4u64 {
        cs.hard.push(HardConstraint {
            sample: SampleId(old as u64 + i),
            label: HardLabel::Is(0),
        });
    }
    let guided = constrained_update(
        &pts,
        &ids(pts.len()),
        None,
        &assignment,
        &centroids,
        &cs,
        &params,
    )
    .expect("valid");
    let unlabelled = &guided.assignment[old + 4..];
    assert!(unlabelled.iter().all(|&j| j == 0), "{unlabelled:?}");
    assert!(plain.assignment[old..].iter().all(|&j| j == 1));
    assert_eq!(accuracy(&plain), 0);
    assert_eq!(accuracy(&guided), held_out.len());
}

#[test]
fn retain_samples_counts_dropped() {
    let mut cs = ConstraintSet::new();
    cs.hard.push(HardConstraint {
        sample: SampleId(1),
        label: HardLabel::Is(0),
    });
    cs.must_link.push(Link {
        a: SampleId(1),
        b: SampleId(2),
    });
    cs.cannot_link.push(Link {
        a: SampleId(3),
        b: SampleId(2),
    });
    assert!(cs.has_is_label(SampleId(1)));
    assert_eq!(cs.retain_samples(|id| id != SampleId(1)), 2);
    assert_eq!(cs.len(), 1);
}
