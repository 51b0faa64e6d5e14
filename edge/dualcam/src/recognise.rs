//! Object recognition, Xie (2015), chapter 4, Algorithm 1: a colour-histogram
//! membership test first, SIFT matching only for ambiguous objects.
//!
//! The recogniser works on a read-only view of a model ([`ClusterView`] per
//! cluster plus the model's maximum intra-cluster distance) and never computes
//! SIFT itself: matching goes through the [`SiftMatcher`] seam, which already
//! holds the object's descriptors and is asked for the number of matches
//! against one representative sample at a time. The number of calls is
//! returned because it dominates latency.

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::cluster::{distance, SampleId};

/// Thresholds of Algorithm 1.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RecogniseParams {
    /// Discard factor `q`: an object farther than `q` times the model's
    /// maximum intra-cluster distance from every centroid is irrelevant.
    pub q: f64,
    /// Colour-confidence threshold `T_R`: above it, no SIFT is consulted.
    pub t_r: f64,
    /// Lower membership threshold `T_R^L`: clusters above it are SIFT-checked.
    pub t_r_low: f64,
    /// Weight `α` of the SIFT membership in the combined similarity.
    pub alpha: f64,
    /// Tag threshold `TH_tag`: every cluster whose score exceeds it reports
    /// its tag.
    pub th_tag: f64,
}

impl Default for RecogniseParams {
    fn default() -> Self {
        Self {
            q: 2.0,
            t_r: 0.7,
            t_r_low: 0.2,
            alpha: 1.2,
            th_tag: 0.3,
        }
    }
}

impl RecogniseParams {
    /// Refuses non-finite or out-of-range values, naming the field:
    /// `q > 0`, `0 < t_r <= 1`, `0 <= t_r_low <= t_r`, `alpha >= 0`,
    /// `th_tag >= 0`.
    pub fn validate(&self) -> Result<(), RecogniseError> {
        let bad = |field: &'static str, value: f64, rule: &str| RecogniseError::InvalidParam {
            field,
            detail: format!("{value} must be finite and {rule}"),
        };
        if !(self.q.is_finite() && self.q > 0.0) {
            return Err(bad("q", self.q, "> 0"));
        }
        if !(self.t_r.is_finite() && self.t_r > 0.0 && self.t_r <= 1.0) {
            return Err(bad("t_r", self.t_r, "in (0, 1]"));
        }
        if !(self.t_r_low.is_finite() && self.t_r_low >= 0.0 && self.t_r_low <= self.t_r) {
            return Err(bad("t_r_low", self.t_r_low, "in [0, t_r]"));
        }
        if !(self.alpha.is_finite() && self.alpha >= 0.0) {
            return Err(bad("alpha", self.alpha, ">= 0"));
        }
        if !(self.th_tag.is_finite() && self.th_tag >= 0.0) {
            return Err(bad("th_tag", self.th_tag, ">= 0"));
        }
        Ok(())
    }
}

/// Why recognition refused its input.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum RecogniseError {
    /// A parameter is out of range; `field` names it.
    #[error("invalid parameter {field}: {detail}")]
    InvalidParam {
        /// Parameter name.
        field: &'static str,
        /// What is wrong with it.
        detail: String,
    },
    /// The model has no clusters to recognise against.
    #[error("the model has no clusters")]
    NoClusters,
    /// The object's histogram length differs from the centroids'.
    #[error("histogram has {found} bins, the model's centroids have {expected}")]
    HistogramLength {
        /// Centroid length.
        expected: usize,
        /// Histogram length.
        found: usize,
    },
    /// The object's histogram holds a NaN or an infinity.
    #[error("histogram bin {bin} is not finite")]
    NonFiniteHistogram {
        /// Offending bin.
        bin: usize,
    },
    /// A centroid's length differs from the first centroid's, or is not finite.
    #[error("centroid of cluster {cluster} is malformed: {detail}")]
    BadCentroid {
        /// Offending cluster.
        cluster: usize,
        /// What is wrong with it.
        detail: String,
    },
    /// The model's maximum intra-cluster distance is negative or not finite.
    #[error("max intra-cluster distance {0} must be finite and >= 0")]
    BadMaxIntraDistance(f64),
}

/// Seam to the caller's SIFT matcher, which already holds the object's
/// descriptors.
pub trait SiftMatcher {
    /// Number of SIFT matches between the object and sample `representative`.
    fn matches(&mut self, representative: SampleId) -> u32;
}

impl<F: FnMut(SampleId) -> u32> SiftMatcher for F {
    fn matches(&mut self, representative: SampleId) -> u32 {
        self(representative)
    }
}

/// Which recogniser to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Method {
    /// Colour only: steps 1–3, best = argmax membership, no SIFT.
    Colour,
    /// SIFT-only baseline: match every cluster's representative.
    Sift,
    /// Algorithm 1: colour first, SIFT for ambiguous objects.
    Cascade,
}

/// Read-only view of one cluster for recognition.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClusterView<'a> {
    /// The cluster's tag (object identity).
    pub tag: &'a str,
    /// The cluster's centroid histogram.
    pub centroid: &'a [f32],
    /// The cluster's representative sample for SIFT matching (the member with
    /// descriptors closest to the centroid), if any.
    pub representative: Option<SampleId>,
}

/// What recognition decided.
#[derive(Debug, Clone, PartialEq)]
pub enum Outcome {
    /// Step 3: the object is too far from every cluster to be one of them.
    Discarded {
        /// Distance to the nearest centroid.
        min_distance: f64,
        /// `q` times the model's maximum intra-cluster distance.
        limit: f64,
    },
    /// SIFT-only: no representative matched at all.
    NoMatch,
    /// The object belongs to `best_cluster`.
    Recognised {
        /// Index of the cluster with the highest score.
        best_cluster: usize,
        /// Tags of the clusters whose score exceeds `TH_tag` (highest score
        /// per tag), by score descending, then tag ascending.
        tags: Vec<(String, f64)>,
    },
}

/// Full result of one recognition.
#[derive(Debug, Clone, PartialEq)]
pub struct Recognition {
    /// The decision.
    pub outcome: Outcome,
    /// Colour memberships `R_ij`, one per cluster (they sum to 1).
    pub memberships: Vec<f64>,
    /// SIFT memberships `R_SIFT`, one per cluster; empty when SIFT was not used.
    pub r_sift: Vec<f64>,
    /// How many times the matcher was called.
    pub sift_calls: usize,
    /// Cascade only: the representative that matched best and its `R_SIFT`,
    /// to be recorded as a soft-link constraint with the object.
    pub soft_link: Option<(SampleId, f64)>,
}

impl Recognition {
    /// The highest-scoring tag, if the object was recognised and some cluster
    /// cleared `TH_tag`.
    pub fn best_tag(&self) -> Option<&str> {
        match &self.outcome {
            Outcome::Recognised { tags, .. } => tags.first().map(|(t, _)| t.as_str()),
            _ => None,
        }
    }

    /// The best cluster, if the object was recognised.
    pub fn best_cluster(&self) -> Option<usize> {
        match self.outcome {
            Outcome::Recognised { best_cluster, .. } => Some(best_cluster),
            _ => None,
        }
    }
}

/// Fuzzy memberships `R_j = 1 / (d_j² Σ_l 1/d_l²)` from distances. If some
/// distances are zero, membership 1 is split evenly among those clusters and
/// the others get 0. Empty input gives an empty vector.
pub fn memberships(distances: &[f64]) -> Vec<f64> {
    let zeros = distances.iter().filter(|&&d| d == 0.0).count();
    if zeros > 0 {
        let share = 1.0 / zeros as f64;
        return distances
            .iter()
            .map(|&d| if d == 0.0 { share } else { 0.0 })
            .collect();
    }
    let inverse: Vec<f64> = distances.iter().map(|&d| 1.0 / (d * d)).collect();
    let total: f64 = inverse.iter().sum();
    if !(total.is_finite() && total > 0.0) {
        // Only reachable with distances below ~1e-154 or infinite ones; fall
        // back to the nearest cluster(s).
        let min = distances.iter().copied().fold(f64::INFINITY, f64::min);
        let nearest = distances.iter().filter(|&&d| d == min).count().max(1);
        return distances
            .iter()
            .map(|&d| if d == min { 1.0 / nearest as f64 } else { 0.0 })
            .collect();
    }
    inverse.iter().map(|v| v / total).collect()
}

/// Index of the largest value (lowest index on ties); `None` when empty.
fn argmax(values: &[f64]) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (i, &v) in values.iter().enumerate() {
        if best.is_none_or(|(_, b)| v > b) {
            best = Some((i, v));
        }
    }
    best.map(|(i, _)| i)
}

/// Tags of clusters whose score exceeds `threshold`, highest score per tag,
/// sorted by score descending then tag ascending.
fn tags_over(clusters: &[ClusterView<'_>], scores: &[f64], threshold: f64) -> Vec<(String, f64)> {
    let mut tags: Vec<(String, f64)> = Vec::new();
    for (c, &s) in clusters.iter().zip(scores) {
        if s <= threshold {
            continue;
        }
        match tags.iter_mut().find(|(t, _)| t == c.tag) {
            Some(entry) => entry.1 = entry.1.max(s),
            None => tags.push((c.tag.to_string(), s)),
        }
    }
    tags.sort_by(|a, b| b.1.total_cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
    tags
}

/// SIFT memberships from match counts: `M_j / Σ M` (all 0 if the sum is 0).
fn sift_memberships(counts: &[u32]) -> Vec<f64> {
    let total: u64 = counts.iter().map(|&m| u64::from(m)).sum();
    if total == 0 {
        return vec![0.0; counts.len()];
    }
    counts
        .iter()
        .map(|&m| f64::from(m) / total as f64)
        .collect()
}

/// Recognises the object with colour histogram `hist` against `clusters`
/// (Algorithm 1 for [`Method::Cascade`]; see [`Method`] for the baselines).
///
/// `max_intra_distance` is the model's largest distance between a sample and
/// its cluster's centroid. The SIFT-only baseline does not apply the colour
/// discard step. Errors only for invalid parameters or malformed input
/// (wrong histogram length, non-finite values, no clusters).
pub fn recognise(
    params: &RecogniseParams,
    hist: &[f32],
    clusters: &[ClusterView<'_>],
    max_intra_distance: f64,
    method: Method,
    matcher: &mut dyn SiftMatcher,
) -> Result<Recognition, RecogniseError> {
    params.validate()?;
    let Some(first) = clusters.first() else {
        return Err(RecogniseError::NoClusters);
    };
    let dims = first.centroid.len();
    for (cluster, c) in clusters.iter().enumerate() {
        if c.centroid.len() != dims {
            return Err(RecogniseError::BadCentroid {
                cluster,
                detail: format!("{} values, expected {dims}", c.centroid.len()),
            });
        }
        if c.centroid.iter().any(|v| !v.is_finite()) {
            return Err(RecogniseError::BadCentroid {
                cluster,
                detail: "non-finite value".to_string(),
            });
        }
    }
    if hist.len() != dims {
        return Err(RecogniseError::HistogramLength {
            expected: dims,
            found: hist.len(),
        });
    }
    if let Some(bin) = hist.iter().position(|v| !v.is_finite()) {
        return Err(RecogniseError::NonFiniteHistogram { bin });
    }
    if !(max_intra_distance.is_finite() && max_intra_distance >= 0.0) {
        return Err(RecogniseError::BadMaxIntraDistance(max_intra_distance));
    }

    // Steps 1–2: distances and memberships.
    let distances: Vec<f64> = clusters
        .iter()
        .map(|c| distance(hist, c.centroid))
        .collect();
    let r = memberships(&distances);
    let mut result = Recognition {
        outcome: Outcome::NoMatch,
        memberships: r.clone(),
        r_sift: Vec::new(),
        sift_calls: 0,
        soft_link: None,
    };

    if method == Method::Sift {
        let mut counts = vec![0u32; clusters.len()];
        for (m, c) in counts.iter_mut().zip(clusters) {
            if let Some(rep) = c.representative {
                *m = matcher.matches(rep);
                result.sift_calls += 1;
            }
        }
        let r_sift = sift_memberships(&counts);
        if counts.iter().any(|&m| m > 0) {
            let best_cluster = argmax(&r_sift).unwrap_or(0);
            result.outcome = Outcome::Recognised {
                best_cluster,
                tags: tags_over(clusters, &r_sift, params.th_tag),
            };
        }
        result.r_sift = r_sift;
        return Ok(result);
    }

    // Step 3: discard irrelevant objects.
    let min_distance = distances.iter().copied().fold(f64::INFINITY, f64::min);
    let limit = params.q * max_intra_distance;
    if min_distance > limit {
        result.outcome = Outcome::Discarded {
            min_distance,
            limit,
        };
        return Ok(result);
    }

    let max_r = r.iter().copied().fold(0.0, f64::max);
    let similarity = if method == Method::Colour || max_r > params.t_r {
        // Step 4 (or the colour-only baseline).
        r.clone()
    } else {
        // Step 5: consult SIFT for the plausible clusters only.
        let mut counts = vec![0u32; clusters.len()];
        for ((m, c), &rj) in counts.iter_mut().zip(clusters).zip(&r) {
            if rj > params.t_r_low {
                if let Some(rep) = c.representative {
                    *m = matcher.matches(rep);
                    result.sift_calls += 1;
                }
            }
        }
        let r_sift = sift_memberships(&counts);
        if counts.iter().any(|&m| m > 0) {
            if let Some(l) = argmax(&r_sift) {
                result.soft_link = clusters[l].representative.map(|rep| (rep, r_sift[l]));
            }
        }
        let combined = r
            .iter()
            .zip(&r_sift)
            .map(|(rj, sj)| rj + params.alpha * sj)
            .collect();
        result.r_sift = r_sift;
        combined
    };

    // Steps 6–7.
    let best_cluster = argmax(&similarity).unwrap_or(0);
    result.outcome = Outcome::Recognised {
        best_cluster,
        tags: tags_over(clusters, &similarity, params.th_tag),
    };
    Ok(result)
}

#[cfg(test)]
mod tests;
