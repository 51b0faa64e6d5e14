//! Clustering of colour histograms: seeded k-means (k-means++ initialisation
//! followed by Lloyd iterations) and the constrained cluster update of
//! Xie (2015), chapter 4, Algorithm 2.
//!
//! Points are `f32` vectors of equal length (32-bin hue histograms in this
//! crate, but any dimension works). All distance and mean arithmetic is done in
//! `f64`, so finite `f32` inputs can never overflow to infinity or NaN.
//!
//! Constraints name samples by [`SampleId`], never by position, so that they
//! stay meaningful when the model forgets old samples. Constraints that name an
//! unknown sample, an out-of-range cluster, link a sample to itself, or carry a
//! soft-link weight outside `[0, 1]` are skipped and counted, never a panic.

use std::collections::HashMap;

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Stable identity of one sample (observation) of the model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
pub struct SampleId(pub u64);

/// Why a clustering call refused its input.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ClusterError {
    /// `k` (the number of clusters, or of centroids given) was zero.
    #[error("the number of clusters must be at least 1")]
    ZeroClusters,
    /// `k` was larger than the number of points.
    #[error("k = {k} exceeds the number of points ({points})")]
    TooManyClusters {
        /// Requested number of clusters.
        k: usize,
        /// Number of points given.
        points: usize,
    },
    /// A point's length differs from the first point's (or the centroids').
    #[error("point {index} has {found} dimensions, expected {expected}")]
    Ragged {
        /// Position of the offending point.
        index: usize,
        /// Expected number of dimensions.
        expected: usize,
        /// Number of dimensions found.
        found: usize,
    },
    /// A point holds a NaN or an infinity.
    #[error("point {index} has a non-finite value in dimension {dim}")]
    NonFinite {
        /// Position of the offending point.
        index: usize,
        /// Offending dimension.
        dim: usize,
    },
    /// A centroid's length differs from the first centroid's.
    #[error("centroid {index} has {found} dimensions, expected {expected}")]
    CentroidDims {
        /// Position of the offending centroid.
        index: usize,
        /// Expected number of dimensions.
        expected: usize,
        /// Number of dimensions found.
        found: usize,
    },
    /// A centroid holds a NaN or an infinity.
    #[error("centroid {index} has a non-finite value")]
    NonFiniteCentroid {
        /// Position of the offending centroid.
        index: usize,
    },
    /// A per-sample slice (ids, weights, assignment) has the wrong length.
    #[error("{what} has length {found}, expected {expected} (one per point)")]
    LengthMismatch {
        /// Which argument.
        what: &'static str,
        /// Number of points.
        expected: usize,
        /// Length found.
        found: usize,
    },
    /// The current assignment names a cluster that does not exist.
    #[error("sample {index} is assigned to cluster {cluster}, but there are only {clusters}")]
    AssignmentOutOfRange {
        /// Position of the sample.
        index: usize,
        /// Cluster named.
        cluster: usize,
        /// Number of clusters.
        clusters: usize,
    },
    /// Two points carry the same [`SampleId`].
    #[error("duplicate sample id {0}")]
    DuplicateId(u64),
    /// A sample weight is negative or not finite.
    #[error("weight of sample {index} must be finite and >= 0")]
    InvalidWeight {
        /// Position of the sample.
        index: usize,
    },
    /// A parameter is out of range; `field` names it.
    #[error("invalid parameter {field}: {detail}")]
    InvalidParam {
        /// Parameter name.
        field: &'static str,
        /// What is wrong with it.
        detail: String,
    },
}

/// Result of a clustering run.
#[derive(Debug, Clone, PartialEq)]
pub struct Clustering {
    /// Cluster index of every point, in input order.
    pub assignment: Vec<usize>,
    /// One centroid per cluster.
    pub centroids: Vec<Vec<f32>>,
    /// Number of assignment passes performed.
    pub iterations: usize,
    /// Whether the run stopped because no assignment changed (rather than
    /// because it reached `max_iter`).
    pub converged: bool,
    /// Constraints ignored because they named unknown samples or clusters,
    /// linked a sample to itself, or had an invalid weight (always 0 for
    /// [`kmeans`] and [`lloyd`]).
    pub skipped_constraints: usize,
}

/// A hard label on one sample (a user statement).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum HardLabel {
    /// "This sample is cluster `j`."
    Is(usize),
    /// "This sample is not cluster `j`."
    IsNot(usize),
}

/// A hard label attached to a sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct HardConstraint {
    /// The labelled sample.
    pub sample: SampleId,
    /// The label.
    pub label: HardLabel,
}

/// A symmetric pairwise link between two samples (must-link or cannot-link).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Link {
    /// One sample.
    pub a: SampleId,
    /// The other sample.
    pub b: SampleId,
}

/// A symmetric soft link produced by SIFT matching, weighted by `r_sift`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct SoftLink {
    /// One sample.
    pub a: SampleId,
    /// The other sample.
    pub b: SampleId,
    /// SIFT membership `R_SIFT` in `[0, 1]`; scales the soft-link penalty.
    pub r_sift: f64,
}

/// All constraints known to Algorithm 2.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct ConstraintSet {
    /// Hard labels (`Is` / `IsNot`).
    pub hard: Vec<HardConstraint>,
    /// Must-links: both samples should share a cluster.
    pub must_link: Vec<Link>,
    /// Cannot-links: the samples should be in different clusters.
    pub cannot_link: Vec<Link>,
    /// Soft links from SIFT matching.
    pub soft_link: Vec<SoftLink>,
}

impl ConstraintSet {
    /// An empty set.
    pub fn new() -> Self {
        Self::default()
    }

    /// Total number of constraints of all kinds.
    pub fn len(&self) -> usize {
        self.hard.len() + self.must_link.len() + self.cannot_link.len() + self.soft_link.len()
    }

    /// Whether there are no constraints at all.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Whether `sample` carries an `Is` hard label.
    pub fn has_is_label(&self, sample: SampleId) -> bool {
        self.hard
            .iter()
            .any(|h| h.sample == sample && matches!(h.label, HardLabel::Is(_)))
    }

    /// Keeps only the constraints whose samples all satisfy `keep`; returns how
    /// many constraints were dropped.
    pub fn retain_samples(&mut self, keep: impl Fn(SampleId) -> bool) -> usize {
        let before = self.len();
        self.hard.retain(|h| keep(h.sample));
        self.must_link.retain(|l| keep(l.a) && keep(l.b));
        self.cannot_link.retain(|l| keep(l.a) && keep(l.b));
        self.soft_link.retain(|l| keep(l.a) && keep(l.b));
        before - self.len()
    }
}

/// Parameters of Algorithm 2 (constrained cluster updating).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ConstrainedParams {
    /// Weight `β` of the squared colour distance term.
    pub beta: f64,
    /// Penalty `w_m` for breaking a must-link.
    pub w_m: f64,
    /// Penalty `w_c` for breaking a cannot-link.
    pub w_c: f64,
    /// Penalty `w_s` for breaking a soft link (scaled by its `r_sift`).
    pub w_s: f64,
    /// Weight of an `Is`-labelled sample in its cluster's centroid (others 1).
    pub hard_weight: f64,
    /// Maximum number of assignment passes.
    pub max_iter: usize,
}

impl Default for ConstrainedParams {
    fn default() -> Self {
        Self {
            beta: 0.02,
            w_m: 10.0,
            w_c: 10.0,
            w_s: 2.0,
            hard_weight: 2.0,
            max_iter: 50,
        }
    }
}

impl ConstrainedParams {
    /// Refuses non-finite or out-of-range values, naming the field:
    /// `beta > 0`, `w_m, w_c, w_s >= 0`, `hard_weight > 0`, `max_iter >= 1`.
    pub fn validate(&self) -> Result<(), ClusterError> {
        positive("beta", self.beta)?;
        non_negative("w_m", self.w_m)?;
        non_negative("w_c", self.w_c)?;
        non_negative("w_s", self.w_s)?;
        positive("hard_weight", self.hard_weight)?;
        if self.max_iter == 0 {
            return Err(ClusterError::InvalidParam {
                field: "max_iter",
                detail: "must be at least 1".to_string(),
            });
        }
        Ok(())
    }
}

fn positive(field: &'static str, value: f64) -> Result<(), ClusterError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(ClusterError::InvalidParam {
            field,
            detail: format!("{value} must be finite and > 0"),
        })
    }
}

fn non_negative(field: &'static str, value: f64) -> Result<(), ClusterError> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(ClusterError::InvalidParam {
            field,
            detail: format!("{value} must be finite and >= 0"),
        })
    }
}

/// Squared Euclidean distance, computed in `f64`. Extra trailing elements of
/// the longer slice are ignored (callers check lengths).
pub fn squared_distance(a: &[f32], b: &[f32]) -> f64 {
    a.iter()
        .zip(b)
        .map(|(x, y)| {
            let d = f64::from(*x) - f64::from(*y);
            d * d
        })
        .sum()
}

/// Euclidean distance, computed in `f64`.
pub fn distance(a: &[f32], b: &[f32]) -> f64 {
    squared_distance(a, b).sqrt()
}

/// Index of the centroid closest to `point` and the squared distance to it
/// (lowest index on ties); `None` when there are no centroids.
pub fn nearest(point: &[f32], centroids: &[Vec<f32>]) -> Option<(usize, f64)> {
    let mut best: Option<(usize, f64)> = None;
    for (j, c) in centroids.iter().enumerate() {
        let d2 = squared_distance(point, c);
        if best.is_none_or(|(_, b)| d2 < b) {
            best = Some((j, d2));
        }
    }
    best
}

/// Checks that all points have the same length and finite values; returns the
/// common dimension (`None` for no points).
fn check_points(points: &[Vec<f32>]) -> Result<Option<usize>, ClusterError> {
    let Some(first) = points.first() else {
        return Ok(None);
    };
    let dims = first.len();
    for (index, p) in points.iter().enumerate() {
        if p.len() != dims {
            return Err(ClusterError::Ragged {
                index,
                expected: dims,
                found: p.len(),
            });
        }
        if let Some(dim) = p.iter().position(|v| !v.is_finite()) {
            return Err(ClusterError::NonFinite { index, dim });
        }
    }
    Ok(Some(dims))
}

/// Checks centroids (non-empty, equal lengths, finite) and that points match
/// their dimension.
fn check_centroids(points: &[Vec<f32>], centroids: &[Vec<f32>]) -> Result<(), ClusterError> {
    let Some(first) = centroids.first() else {
        return Err(ClusterError::ZeroClusters);
    };
    let dims = first.len();
    for (index, c) in centroids.iter().enumerate() {
        if c.len() != dims {
            return Err(ClusterError::CentroidDims {
                index,
                expected: dims,
                found: c.len(),
            });
        }
        if c.iter().any(|v| !v.is_finite()) {
            return Err(ClusterError::NonFiniteCentroid { index });
        }
    }
    check_points(points)?;
    if let Some((index, p)) = points.iter().enumerate().find(|(_, p)| p.len() != dims) {
        return Err(ClusterError::Ragged {
            index,
            expected: dims,
            found: p.len(),
        });
    }
    Ok(())
}

/// Weighted mean of each cluster's members; a cluster with no members (or zero
/// total weight) keeps its previous centroid.
fn weighted_means(
    points: &[Vec<f32>],
    assignment: &[usize],
    weights: &[f64],
    previous: &[Vec<f32>],
) -> Vec<Vec<f32>> {
    let dims = previous.first().map_or(0, Vec::len);
    let mut sums = vec![vec![0.0f64; dims]; previous.len()];
    let mut totals = vec![0.0f64; previous.len()];
    for ((p, &j), &w) in points.iter().zip(assignment).zip(weights) {
        if let (Some(sum), Some(total)) = (sums.get_mut(j), totals.get_mut(j)) {
            for (s, v) in sum.iter_mut().zip(p) {
                *s += w * f64::from(*v);
            }
            *total += w;
        }
    }
    previous
        .iter()
        .zip(sums.iter().zip(&totals))
        .map(|(prev, (sum, &total))| {
            if total > 0.0 {
                sum.iter().map(|s| (s / total) as f32).collect()
            } else {
                prev.clone()
            }
        })
        .collect()
}

fn assign_nearest(points: &[Vec<f32>], centroids: &[Vec<f32>]) -> Vec<usize> {
    points
        .iter()
        .map(|p| nearest(p, centroids).map_or(0, |(j, _)| j))
        .collect()
}

/// k-means++ seeding: first centre uniform, then each next centre drawn with
/// probability proportional to the squared distance to the nearest chosen one.
fn kmeans_pp(points: &[Vec<f32>], k: usize, rng: &mut Xoshiro256PlusPlus) -> Vec<Vec<f32>> {
    let n = points.len();
    let mut centroids: Vec<Vec<f32>> = Vec::with_capacity(k);
    if n == 0 {
        return centroids;
    }
    centroids.push(points[rng.random_range(0..n.max(1))].clone());
    let mut d2: Vec<f64> = points
        .iter()
        .map(|p| squared_distance(p, &centroids[0]))
        .collect();
    while centroids.len() < k {
        let total: f64 = d2.iter().sum();
        let pick = if total > 0.0 && total.is_finite() {
            let target = rng.random::<f64>() * total;
            let mut acc = 0.0;
            let mut chosen = None;
            for (i, &d) in d2.iter().enumerate() {
                acc += d;
                if d > 0.0 && acc > target {
                    chosen = Some(i);
                    break;
                }
            }
            // Rounding can leave `acc` just below `target`: take the last
            // point with positive weight.
            chosen
                .or_else(|| d2.iter().rposition(|&d| d > 0.0))
                .unwrap_or(0)
        } else {
            // All points coincide with chosen centres (duplicates).
            rng.random_range(0..n.max(1))
        };
        let centre = points[pick].clone();
        for (d, p) in d2.iter_mut().zip(points) {
            *d = d.min(squared_distance(p, &centre));
        }
        centroids.push(centre);
    }
    centroids
}

/// Standard k-means: k-means++ initialisation from `seed`, then up to
/// `max_iter` Lloyd iterations. Deterministic for a given seed.
///
/// Errors for `k == 0`, ragged or non-finite points, and `k > points.len()`.
pub fn kmeans(
    points: &[Vec<f32>],
    k: usize,
    seed: u64,
    max_iter: usize,
) -> Result<Clustering, ClusterError> {
    if k == 0 {
        return Err(ClusterError::ZeroClusters);
    }
    check_points(points)?;
    if k > points.len() {
        return Err(ClusterError::TooManyClusters {
            k,
            points: points.len(),
        });
    }
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let init = kmeans_pp(points, k, &mut rng);
    lloyd(points, &init, max_iter)
}

/// Lloyd iterations from the given initial centroids: assign every point to
/// its nearest centroid, recompute centroids as means (an empty cluster keeps
/// its previous centroid), repeat until no assignment changes or `max_iter`
/// centroid updates were made. With `max_iter == 0` the result is just the
/// nearest-centroid assignment.
pub fn lloyd(
    points: &[Vec<f32>],
    initial_centroids: &[Vec<f32>],
    max_iter: usize,
) -> Result<Clustering, ClusterError> {
    check_centroids(points, initial_centroids)?;
    let weights = vec![1.0f64; points.len()];
    let mut centroids = initial_centroids.to_vec();
    let mut assignment = assign_nearest(points, &centroids);
    let mut iterations = 0;
    let mut converged = false;
    while iterations < max_iter {
        centroids = weighted_means(points, &assignment, &weights, &centroids);
        let next = assign_nearest(points, &centroids);
        iterations += 1;
        if next == assignment {
            converged = true;
            break;
        }
        assignment = next;
    }
    Ok(Clustering {
        assignment,
        centroids,
        iterations,
        converged,
        skipped_constraints: 0,
    })
}

/// A link as seen from one of its samples.
#[derive(Debug, Clone, Copy)]
enum Partner {
    /// Penalty `weight` if the partner's cluster differs from ours.
    Together { other: usize, weight: f64 },
    /// Penalty `weight` if the partner's cluster equals ours.
    Apart { other: usize, weight: f64 },
}

/// Algorithm 2 of Xie (2015): constrained cluster updating.
///
/// Starts from the current `assignment` and `centroids` and repeats, until no
/// assignment changes (with centroids already equal to the weighted member
/// means) or `params.max_iter` passes:
///
/// 1. a sample with hard label `Is(j)` goes to `j` (the last `Is` wins and
///    overrides any `IsNot`); a sample with one or more `IsNot` labels goes to
///    the closest cluster not excluded (if all are excluded, it is treated as
///    an ordinary sample);
/// 2. every other sample, in order, goes to the `h` minimising
///    `β‖x − μ_h‖² + Σ_soft w_s·r·[h ≠ l_j] + Σ_must w_m·[h ≠ l_j] + Σ_cannot w_c·[h = l_j]`
///    using the partners' current labels (links are symmetric; ties go to the
///    lowest cluster index);
/// 3. centroids become weighted means of their members: base weight
///    (`weights`, default 1) times `hard_weight` for `Is`-labelled samples;
///    an empty cluster keeps its centroid.
///
/// Without constraints this equals [`lloyd`] started from `centroids`.
pub fn constrained_update(
    points: &[Vec<f32>],
    ids: &[SampleId],
    weights: Option<&[f32]>,
    assignment: &[usize],
    centroids: &[Vec<f32>],
    constraints: &ConstraintSet,
    params: &ConstrainedParams,
) -> Result<Clustering, ClusterError> {
    params.validate()?;
    check_centroids(points, centroids)?;
    let n = points.len();
    let k = centroids.len();
    for (what, len) in [("ids", ids.len()), ("assignment", assignment.len())] {
        if len != n {
            return Err(ClusterError::LengthMismatch {
                what,
                expected: n,
                found: len,
            });
        }
    }
    if let Some((index, &cluster)) = assignment.iter().enumerate().find(|(_, &j)| j >= k) {
        return Err(ClusterError::AssignmentOutOfRange {
            index,
            cluster,
            clusters: k,
        });
    }
    let mut base_weights = vec![1.0f64; n];
    if let Some(w) = weights {
        if w.len() != n {
            return Err(ClusterError::LengthMismatch {
                what: "weights",
                expected: n,
                found: w.len(),
            });
        }
        for (index, (b, &v)) in base_weights.iter_mut().zip(w).enumerate() {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ClusterError::InvalidWeight { index });
            }
            *b = f64::from(v);
        }
    }
    let mut index_of: HashMap<SampleId, usize> = HashMap::with_capacity(n);
    for (i, id) in ids.iter().enumerate() {
        if index_of.insert(*id, i).is_some() {
            return Err(ClusterError::DuplicateId(id.0));
        }
    }

    // Resolve constraints into per-sample structures.
    let mut skipped = 0usize;
    let mut is_label: Vec<Option<usize>> = vec![None; n];
    let mut excluded: Vec<Option<Vec<bool>>> = vec![None; n];
    for hc in &constraints.hard {
        let Some(&i) = index_of.get(&hc.sample) else {
            skipped += 1;
            continue;
        };
        match hc.label {
            HardLabel::Is(j) if j < k => is_label[i] = Some(j),
            HardLabel::IsNot(j) if j < k => {
                excluded[i].get_or_insert_with(|| vec![false; k])[j] = true;
            }
            _ => skipped += 1,
        }
    }
    let mut partners: Vec<Vec<Partner>> = vec![Vec::new(); n];
    let mut add_link = |a: SampleId, b: SampleId, make: &dyn Fn(usize) -> Partner| -> bool {
        match (index_of.get(&a), index_of.get(&b)) {
            (Some(&i), Some(&j)) if i != j => {
                partners[i].push(make(j));
                partners[j].push(make(i));
                true
            }
            _ => false,
        }
    };
    for l in &constraints.must_link {
        let weight = params.w_m;
        if !add_link(l.a, l.b, &|other| Partner::Together { other, weight }) {
            skipped += 1;
        }
    }
    for l in &constraints.cannot_link {
        let weight = params.w_c;
        if !add_link(l.a, l.b, &|other| Partner::Apart { other, weight }) {
            skipped += 1;
        }
    }
    for l in &constraints.soft_link {
        if !(l.r_sift.is_finite() && (0.0..=1.0).contains(&l.r_sift)) {
            skipped += 1;
            continue;
        }
        let weight = params.w_s * l.r_sift;
        if !add_link(l.a, l.b, &|other| Partner::Together { other, weight }) {
            skipped += 1;
        }
    }
    // A sample whose IsNot labels exclude every cluster is treated as ordinary.
    for ex in excluded.iter_mut() {
        if ex.as_ref().is_some_and(|e| e.iter().all(|&x| x)) {
            *ex = None;
        }
    }
    let effective_weights: Vec<f64> = base_weights
        .iter()
        .zip(&is_label)
        .map(|(&w, l)| {
            if l.is_some() {
                w * params.hard_weight
            } else {
                w
            }
        })
        .collect();

    let mut labels = assignment.to_vec();
    let mut centroids = centroids.to_vec();
    let mut centroids_are_means = false;
    let mut iterations = 0;
    let mut converged = false;
    while iterations < params.max_iter {
        let mut changed = false;
        // Step 1: hard-labelled samples.
        for i in 0..n {
            let target = if let Some(j) = is_label[i] {
                Some(j)
            } else if let Some(ex) = &excluded[i] {
                let mut best: Option<(usize, f64)> = None;
                for (h, c) in centroids.iter().enumerate() {
                    if ex[h] {
                        continue;
                    }
                    let d2 = squared_distance(&points[i], c);
                    if best.is_none_or(|(_, b)| d2 < b) {
                        best = Some((h, d2));
                    }
                }
                best.map(|(h, _)| h)
            } else {
                None
            };
            if let Some(j) = target {
                if labels[i] != j {
                    labels[i] = j;
                    changed = true;
                }
            }
        }
        // Step 2: every other sample, in order, with the partners' current labels.
        for i in 0..n {
            if is_label[i].is_some() || excluded[i].is_some() {
                continue;
            }
            let mut best: Option<(usize, f64)> = None;
            for (h, c) in centroids.iter().enumerate() {
                let mut cost = params.beta * squared_distance(&points[i], c);
                for p in &partners[i] {
                    match *p {
                        Partner::Together { other, weight } if labels[other] != h => {
                            cost += weight;
                        }
                        Partner::Apart { other, weight } if labels[other] == h => {
                            cost += weight;
                        }
                        _ => {}
                    }
                }
                if best.is_none_or(|(_, b)| cost < b) {
                    best = Some((h, cost));
                }
            }
            if let Some((h, _)) = best {
                if labels[i] != h {
                    labels[i] = h;
                    changed = true;
                }
            }
        }
        iterations += 1;
        if !changed && centroids_are_means {
            converged = true;
            break;
        }
        // Step 3: weighted centroids.
        centroids = weighted_means(points, &labels, &effective_weights, &centroids);
        centroids_are_means = true;
    }
    Ok(Clustering {
        assignment: labels,
        centroids,
        iterations,
        converged,
        skipped_constraints: skipped,
    })
}

#[cfg(test)]
mod tests;
