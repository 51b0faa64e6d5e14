//! The persisted recognition model: samples, tagged clusters, constraints,
//! training, constraint intake, the periodic constrained update with
//! forgetting (Xie 2015, chapter 4, Algorithm 2 step 3) and a versioned CBOR
//! file format ([`Model::to_bytes`], [`Model::from_bytes`], [`Model::load`]).
//!
//! A [`Model`] keeps its invariants (equal histogram lengths, assignment in
//! range, unique ids, valid tags, constraints naming existing samples and
//! clusters) by keeping its fields private; [`Model::from_bytes`] checks every
//! one of them and names the offending field when one fails.
//!
//! Cluster tags are identities: once a cluster has a tag it keeps it, even
//! when its members change. Training labels and [`Model::add_label`] become
//! hard `Is` constraints; such samples are the last to be forgotten.

use std::collections::{BTreeMap, BTreeSet, HashSet};

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::cluster::{
    constrained_update, distance, kmeans, lloyd, nearest, squared_distance, ClusterError,
    ConstrainedParams, ConstraintSet, HardConstraint, HardLabel, Link, SampleId, SoftLink,
};
use crate::features::Colour;
use crate::recognise::{
    recognise, ClusterView, Method, RecogniseError, RecogniseParams, Recognition, SiftMatcher,
};

/// Number of hue-histogram bins every sample and centroid has.
pub const HIST_BINS: usize = 32;
/// Number of columns of a SIFT descriptor row.
pub const DESCRIPTOR_COLS: usize = 128;
/// The `format` string of the model file.
pub const FORMAT: &str = "homeseek-dualcam-model";
/// The file format version this build reads and writes.
pub const FORMAT_VERSION: u64 = 2;
/// Maximum number of samples a freshly trained model keeps (see
/// [`Model::set_max_samples`]).
pub const DEFAULT_MAX_SAMPLES: usize = 1000;
/// Lloyd iteration limit used by [`Model::train`].
pub const TRAIN_MAX_ITER: usize = 100;

/// Why a model operation or file was refused.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ModelError {
    /// The bytes are not a CBOR document of the expected shape.
    #[error("cannot decode model file: {0}")]
    Decode(String),
    /// The model could not be encoded.
    #[error("cannot encode model: {0}")]
    Encode(String),
    /// The `format` entry is missing or is not [`FORMAT`].
    #[error("not a homeseek-dualcam model file (format: {found})")]
    Format {
        /// What was found instead.
        found: String,
    },
    /// The file has a version this build does not read.
    #[error("{}", version_message(*found))]
    Version {
        /// Version found in the file.
        found: u64,
    },
    /// A field holds an invalid value; `field` is its path, e.g.
    /// `samples[3].hist[7]`.
    #[error("invalid {field}: {detail}")]
    Invalid {
        /// Path of the offending field.
        field: String,
        /// What is wrong with it.
        detail: String,
    },
    /// No sample has this id.
    #[error("unknown sample id {0}")]
    UnknownSample(u64),
    /// No cluster carries this tag.
    #[error("no cluster carries tag {0:?}")]
    UnknownTag(String),
    /// Clustering refused its input.
    #[error("clustering failed: {0}")]
    Cluster(#[from] ClusterError),
}

fn version_message(found: u64) -> String {
    let mut m =
        format!("unsupported model file: version {found}, this build reads {FORMAT_VERSION}");
    if found == 1 {
        m.push_str(" (version 1 kept no keypoint positions: train the model again)");
    }
    m
}

fn invalid(field: impl Into<String>, detail: impl Into<String>) -> ModelError {
    ModelError::Invalid {
        field: field.into(),
        detail: detail.into(),
    }
}

/// SIFT descriptors of one sample: `rows` rows of [`DESCRIPTOR_COLS`] values,
/// row-major, and where each keypoint lies in the region (for geometric
/// verification). Opaque here; only the caller's matcher reads them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Descriptors {
    /// Number of keypoints.
    pub rows: usize,
    /// `rows * 128` values, row-major.
    pub data: Vec<f32>,
    /// Each keypoint's position, pixels from the top-left corner (x, y) of
    /// the image described (the region, upscaled when it was small), one
    /// per row.
    pub points_px: Vec<[f32; 2]>,
}

impl Descriptors {
    /// No keypoints.
    pub fn empty() -> Self {
        Self {
            rows: 0,
            data: Vec::new(),
            points_px: Vec::new(),
        }
    }
}

/// One observation kept by the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ModelSample {
    /// Stable identity.
    pub id: SampleId,
    /// Capture time, nanoseconds (any monotone clock; used to forget the
    /// oldest samples).
    pub stamp_ns: u64,
    /// L1-normalised hue histogram, [`HIST_BINS`] bins.
    pub hist: Vec<f32>,
    /// SIFT descriptors, if the sample has them.
    pub sift: Option<Descriptors>,
    /// Tag given by training or by the user (a hard label).
    pub label: Option<String>,
}

/// One cluster of the model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Cluster {
    /// The object identity this cluster stands for.
    pub tag: String,
    /// Centroid histogram, [`HIST_BINS`] bins.
    pub centroid: Vec<f32>,
}

/// One labelled training sample.
#[derive(Debug, Clone, PartialEq)]
pub struct LabelledSample {
    /// Object tag; must satisfy [`is_valid_tag`].
    pub tag: String,
    /// Hue histogram, [`HIST_BINS`] bins, finite and >= 0.
    pub hist: Vec<f32>,
    /// SIFT descriptors, if any.
    pub sift: Option<Descriptors>,
    /// Capture time, nanoseconds.
    pub stamp_ns: u64,
}

/// Per-cluster summary of training.
#[derive(Debug, Clone, PartialEq)]
pub struct ClusterReport {
    /// Tag given to the cluster (majority label of its members).
    pub tag: String,
    /// Number of members.
    pub size: usize,
    /// Fraction of members carrying the cluster's tag (0 for an empty cluster).
    pub purity: f64,
}

/// Summary of [`Model::train`].
#[derive(Debug, Clone, PartialEq)]
pub struct TrainReport {
    /// One entry per cluster, in cluster order.
    pub clusters: Vec<ClusterReport>,
    /// Tags present in the training data that no cluster ended up carrying.
    pub missing_tags: Vec<String>,
    /// Lloyd iterations performed.
    pub iterations: usize,
    /// Whether k-means converged.
    pub converged: bool,
}

/// Summary of one constrained update ([`Model::update_if_due`]).
#[derive(Debug, Clone, PartialEq)]
pub struct UpdateReport {
    /// Assignment passes of Algorithm 2.
    pub iterations: usize,
    /// Whether Algorithm 2 converged before its iteration limit.
    pub converged: bool,
    /// Samples whose cluster changed.
    pub moved_samples: usize,
    /// Samples deleted by forgetting, in deletion order.
    pub forgotten: Vec<SampleId>,
    /// Constraints dropped because they referenced forgotten samples.
    pub dropped_constraints: usize,
    /// Constraints Algorithm 2 skipped as unusable.
    pub skipped_constraints: usize,
}

/// Whether `tag` matches `^[a-z0-9][a-z0-9_-]{0,63}$`.
pub fn is_valid_tag(tag: &str) -> bool {
    let bytes = tag.as_bytes();
    let Some((&first, rest)) = bytes.split_first() else {
        return false;
    };
    bytes.len() <= 64
        && (first.is_ascii_lowercase() || first.is_ascii_digit())
        && rest
            .iter()
            .all(|&b| b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-')
}

fn check_tag(field: &str, tag: &str) -> Result<(), ModelError> {
    if is_valid_tag(tag) {
        Ok(())
    } else {
        Err(invalid(
            field,
            format!("tag {tag:?} does not match ^[a-z0-9][a-z0-9_-]{{0,63}}$"),
        ))
    }
}

fn check_hist(field: &str, hist: &[f32]) -> Result<(), ModelError> {
    if hist.len() != HIST_BINS {
        return Err(invalid(
            field,
            format!("{} bins, expected {HIST_BINS}", hist.len()),
        ));
    }
    if let Some((bin, v)) = hist
        .iter()
        .enumerate()
        .find(|(_, v)| !(v.is_finite() && **v >= 0.0))
    {
        return Err(invalid(
            format!("{field}[{bin}]"),
            format!("{v} must be finite and >= 0"),
        ));
    }
    Ok(())
}

fn check_centroid(field: &str, centroid: &[f32]) -> Result<(), ModelError> {
    if centroid.len() != HIST_BINS {
        return Err(invalid(
            field,
            format!("{} values, expected {HIST_BINS}", centroid.len()),
        ));
    }
    if let Some(bin) = centroid.iter().position(|v| !v.is_finite()) {
        return Err(invalid(format!("{field}[{bin}]"), "not finite"));
    }
    Ok(())
}

fn check_descriptors(field: &str, d: &Descriptors) -> Result<(), ModelError> {
    let expected = d.rows.checked_mul(DESCRIPTOR_COLS);
    if expected != Some(d.data.len()) {
        return Err(invalid(
            format!("{field}.data"),
            format!(
                "{} values, expected rows * {DESCRIPTOR_COLS} = {} * {DESCRIPTOR_COLS}",
                d.data.len(),
                d.rows
            ),
        ));
    }
    if let Some(i) = d.data.iter().position(|v| !v.is_finite()) {
        return Err(invalid(format!("{field}.data[{i}]"), "not finite"));
    }
    if d.points_px.len() != d.rows {
        return Err(invalid(
            format!("{field}.points_px"),
            format!("{} points for {} keypoints", d.points_px.len(), d.rows),
        ));
    }
    if let Some(i) = d
        .points_px
        .iter()
        .position(|p| !(p[0].is_finite() && p[1].is_finite()))
    {
        return Err(invalid(format!("{field}.points_px[{i}]"), "not finite"));
    }
    Ok(())
}

fn recognise_param_error(prefix: &str, e: RecogniseError) -> ModelError {
    match e {
        RecogniseError::InvalidParam { field, detail } => {
            invalid(format!("{prefix}.{field}"), detail)
        }
        other => invalid(prefix, other.to_string()),
    }
}

fn cluster_param_error(prefix: &str, e: ClusterError) -> ModelError {
    match e {
        ClusterError::InvalidParam { field, detail } => {
            invalid(format!("{prefix}.{field}"), detail)
        }
        other => invalid(prefix, other.to_string()),
    }
}

/// The recognition model (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct Model {
    colour: Colour,
    params: RecogniseParams,
    update_params: ConstrainedParams,
    samples: Vec<ModelSample>,
    clusters: Vec<Cluster>,
    assignment: Vec<usize>,
    constraints: ConstraintSet,
    max_samples: usize,
    next_id: u64,
    pending_constraints: usize,
    cloud_version: Option<u64>,
}

impl Model {
    /// Trains a model on labelled samples: k-means (k-means++ from `seed`) on
    /// the histograms with `k` clusters (default: the number of distinct
    /// tags); each cluster's tag is the majority label of its members (ties:
    /// the lexicographically smallest; an empty cluster takes the tag of the
    /// training sample nearest its centroid). Every training sample becomes a
    /// hard `Is` constraint on the nearest cluster carrying its tag (its own
    /// cluster when that carries it), if any cluster does.
    ///
    /// The samples' histograms are in the camera's colour; a model of
    /// another colour is trained by [`Model::train_in`].
    pub fn train(
        labelled: Vec<LabelledSample>,
        k: Option<usize>,
        seed: u64,
        params: RecogniseParams,
    ) -> Result<(Model, TrainReport), ModelError> {
        Self::train_in(Colour::Camera, labelled, k, seed, params)
    }

    /// [`Model::train`] on samples whose histograms were taken in `colour`,
    /// which the model records: whatever recognises with it takes a
    /// region's histogram the same way ([`Colour::histogram`]).
    pub fn train_in(
        colour: Colour,
        labelled: Vec<LabelledSample>,
        k: Option<usize>,
        seed: u64,
        params: RecogniseParams,
    ) -> Result<(Model, TrainReport), ModelError> {
        params
            .validate()
            .map_err(|e| recognise_param_error("params", e))?;
        if labelled.is_empty() {
            return Err(invalid("labelled", "no training samples"));
        }
        for (i, s) in labelled.iter().enumerate() {
            check_tag(&format!("labelled[{i}].tag"), &s.tag)?;
            check_hist(&format!("labelled[{i}].hist"), &s.hist)?;
            if let Some(d) = &s.sift {
                check_descriptors(&format!("labelled[{i}].sift"), d)?;
            }
        }
        let distinct: BTreeSet<&str> = labelled.iter().map(|s| s.tag.as_str()).collect();
        let k = k.unwrap_or(distinct.len());
        let points: Vec<Vec<f32>> = labelled.iter().map(|s| s.hist.clone()).collect();
        // With one cluster per tag, the labels seed the clusters (seeded
        // k-means, Basu et al. 2002): each starts at its tag's mean, so the
        // result does not hang on a random start or the samples' order.
        let clustering = if k == distinct.len() {
            let dims = points.first().map_or(0, Vec::len);
            let seeds: Vec<Vec<f32>> = distinct
                .iter()
                .map(|t| {
                    let members: Vec<&Vec<f32>> = labelled
                        .iter()
                        .zip(&points)
                        .filter(|(s, _)| s.tag == *t)
                        .map(|(_, p)| p)
                        .collect();
                    let n = members.len().max(1) as f32;
                    (0..dims)
                        .map(|d| members.iter().map(|p| p[d]).sum::<f32>() / n)
                        .collect()
                })
                .collect();
            lloyd(&points, &seeds, TRAIN_MAX_ITER)?
        } else {
            kmeans(&points, k, seed, TRAIN_MAX_ITER)?
        };

        let mut clusters = Vec::with_capacity(k);
        let mut reports = Vec::with_capacity(k);
        for (j, centroid) in clustering.centroids.iter().enumerate() {
            let mut counts: BTreeMap<&str, usize> = BTreeMap::new();
            for (s, &a) in labelled.iter().zip(&clustering.assignment) {
                if a == j {
                    *counts.entry(s.tag.as_str()).or_insert(0) += 1;
                }
            }
            let size: usize = counts.values().sum();
            // BTreeMap iterates in tag order; keep the first maximum.
            let majority = counts
                .iter()
                .fold(None::<(&str, usize)>, |best, (&t, &c)| match best {
                    Some((_, bc)) if bc >= c => best,
                    _ => Some((t, c)),
                });
            let (tag, purity) = match majority {
                Some((t, c)) => (t.to_string(), c as f64 / size as f64),
                None => {
                    let nearest_sample = labelled
                        .iter()
                        .map(|s| (squared_distance(&s.hist, centroid), s.tag.as_str()))
                        .fold(None::<(f64, &str)>, |best, (d, t)| match best {
                            Some((bd, _)) if bd <= d => best,
                            _ => Some((d, t)),
                        });
                    (nearest_sample.map_or("", |(_, t)| t).to_string(), 0.0)
                }
            };
            reports.push(ClusterReport {
                tag: tag.clone(),
                size,
                purity,
            });
            clusters.push(Cluster {
                tag,
                centroid: centroid.clone(),
            });
        }
        let carried: BTreeSet<&str> = clusters.iter().map(|c| c.tag.as_str()).collect();
        let missing_tags: Vec<String> = distinct
            .iter()
            .filter(|t| !carried.contains(**t))
            .map(|t| t.to_string())
            .collect();

        let mut constraints = ConstraintSet::new();
        let mut samples = Vec::with_capacity(labelled.len());
        for (i, (s, &a)) in labelled.into_iter().zip(&clustering.assignment).enumerate() {
            let id = SampleId(i as u64);
            let target = if clusters.get(a).is_some_and(|c| c.tag == s.tag) {
                Some(a)
            } else {
                nearest_with_tag(&clusters, &s.hist, &s.tag)
            };
            if let Some(j) = target {
                constraints.hard.push(HardConstraint {
                    sample: id,
                    label: HardLabel::Is(j),
                });
            }
            samples.push(ModelSample {
                id,
                stamp_ns: s.stamp_ns,
                hist: s.hist,
                sift: s.sift,
                label: Some(s.tag),
            });
        }
        let next_id = samples.len() as u64;
        let model = Model {
            colour,
            params,
            update_params: ConstrainedParams::default(),
            samples,
            clusters,
            assignment: clustering.assignment,
            constraints,
            max_samples: DEFAULT_MAX_SAMPLES,
            next_id,
            pending_constraints: 0,
            cloud_version: None,
        };
        let report = TrainReport {
            clusters: reports,
            missing_tags,
            iterations: clustering.iterations,
            converged: clustering.converged,
        };
        Ok((model, report))
    }

    /// The colour its histograms are taken in.
    pub fn colour(&self) -> Colour {
        self.colour
    }

    /// Recognition thresholds.
    pub fn params(&self) -> &RecogniseParams {
        &self.params
    }

    /// Replaces the recognition thresholds after validating them.
    pub fn set_params(&mut self, params: RecogniseParams) -> Result<(), ModelError> {
        params
            .validate()
            .map_err(|e| recognise_param_error("params", e))?;
        self.params = params;
        Ok(())
    }

    /// Parameters of the constrained update (Algorithm 2).
    pub fn update_params(&self) -> &ConstrainedParams {
        &self.update_params
    }

    /// Replaces the constrained-update parameters after validating them.
    pub fn set_update_params(&mut self, params: ConstrainedParams) -> Result<(), ModelError> {
        params
            .validate()
            .map_err(|e| cluster_param_error("update_params", e))?;
        self.update_params = params;
        Ok(())
    }

    /// All samples, in storage order.
    pub fn samples(&self) -> &[ModelSample] {
        &self.samples
    }

    /// The sample with this id, if any.
    pub fn sample(&self, id: SampleId) -> Option<&ModelSample> {
        self.samples.iter().find(|s| s.id == id)
    }

    /// All clusters; indices are stable (clusters are only ever appended).
    pub fn clusters(&self) -> &[Cluster] {
        &self.clusters
    }

    /// Cluster index of every sample, parallel to [`Model::samples`].
    pub fn assignment(&self) -> &[usize] {
        &self.assignment
    }

    /// The cluster a sample belongs to, if the sample exists.
    pub fn cluster_of(&self, id: SampleId) -> Option<usize> {
        let i = self.index_of(id)?;
        self.assignment.get(i).copied()
    }

    /// All constraints.
    pub fn constraints(&self) -> &ConstraintSet {
        &self.constraints
    }

    /// Maximum number of samples kept after an update.
    pub fn max_samples(&self) -> usize {
        self.max_samples
    }

    /// Sets the maximum number of samples kept after an update (>= 1).
    pub fn set_max_samples(&mut self, max_samples: usize) -> Result<(), ModelError> {
        if max_samples == 0 {
            return Err(invalid("max_samples", "must be at least 1"));
        }
        self.max_samples = max_samples;
        Ok(())
    }

    /// The id the next added sample will get.
    pub fn next_id(&self) -> u64 {
        self.next_id
    }

    /// The version the cloud gave this model when it trained it (its
    /// node's feedback may have refined it since); `None` for a model
    /// trained or refined only at home.
    pub fn cloud_version(&self) -> Option<u64> {
        self.cloud_version
    }

    /// Records the cloud's version of this model (1, 2, …).
    pub fn set_cloud_version(&mut self, version: u64) -> Result<(), ModelError> {
        if version == 0 {
            return Err(invalid(
                "cloud_version",
                "is 0; the cloud's versions start at 1",
            ));
        }
        self.cloud_version = Some(version);
        Ok(())
    }

    /// Constraints added since the last update.
    pub fn pending_constraints(&self) -> usize {
        self.pending_constraints
    }

    fn index_of(&self, id: SampleId) -> Option<usize> {
        self.samples.iter().position(|s| s.id == id)
    }

    fn require(&self, id: SampleId) -> Result<usize, ModelError> {
        self.index_of(id).ok_or(ModelError::UnknownSample(id.0))
    }

    /// The model's maximum intra-cluster distance: the largest distance from
    /// a sample to its cluster's centroid (0 with no samples).
    pub fn max_intra_distance(&self) -> f64 {
        self.samples
            .iter()
            .zip(&self.assignment)
            .filter_map(|(s, &j)| self.clusters.get(j).map(|c| distance(&s.hist, &c.centroid)))
            .fold(0.0, f64::max)
    }

    /// The representative sample of `cluster`: among its members that have
    /// at least one SIFT descriptor row, the one closest to the centroid
    /// (earliest stored on ties).
    pub fn representative(&self, cluster: usize) -> Option<SampleId> {
        let centroid = &self.clusters.get(cluster)?.centroid;
        let mut best: Option<(SampleId, f64)> = None;
        for (s, &j) in self.samples.iter().zip(&self.assignment) {
            if j != cluster || s.sift.as_ref().is_none_or(|d| d.rows == 0) {
                continue;
            }
            let d2 = squared_distance(&s.hist, centroid);
            if best.is_none_or(|(_, b)| d2 < b) {
                best = Some((s.id, d2));
            }
        }
        best.map(|(id, _)| id)
    }

    /// Recognises an object by its histogram (see [`crate::recognise::recognise`]).
    pub fn recognise(
        &self,
        hist: &[f32],
        method: Method,
        matcher: &mut dyn SiftMatcher,
    ) -> Result<Recognition, RecogniseError> {
        let views: Vec<ClusterView<'_>> = self
            .clusters
            .iter()
            .enumerate()
            .map(|(j, c)| ClusterView {
                tag: &c.tag,
                centroid: &c.centroid,
                representative: self.representative(j),
            })
            .collect();
        recognise(
            &self.params,
            hist,
            &views,
            self.max_intra_distance(),
            method,
            matcher,
        )
    }

    /// Adds a new observation (a new sample `X_new` for Algorithm 2). It joins
    /// `cluster` (normally the recognised best cluster) or, when `None`, the
    /// nearest cluster. Returns its new id.
    pub fn add_sample(
        &mut self,
        hist: Vec<f32>,
        sift: Option<Descriptors>,
        stamp_ns: u64,
        cluster: Option<usize>,
    ) -> Result<SampleId, ModelError> {
        check_hist("hist", &hist)?;
        if let Some(d) = &sift {
            check_descriptors("sift", d)?;
        }
        let j = match cluster {
            Some(j) if j < self.clusters.len() => j,
            Some(j) => {
                return Err(invalid(
                    "cluster",
                    format!("{j} out of range ({} clusters)", self.clusters.len()),
                ))
            }
            None => {
                let centroids: Vec<Vec<f32>> =
                    self.clusters.iter().map(|c| c.centroid.clone()).collect();
                nearest(&hist, &centroids)
                    .map(|(j, _)| j)
                    .ok_or_else(|| invalid("clusters", "the model has no clusters"))?
            }
        };
        let id = SampleId(self.next_id);
        self.next_id = self
            .next_id
            .checked_add(1)
            .ok_or_else(|| invalid("next_id", "sample id space exhausted"))?;
        self.samples.push(ModelSample {
            id,
            stamp_ns,
            hist,
            sift,
            label: None,
        });
        self.assignment.push(j);
        Ok(id)
    }

    /// Hard label "`sample` is `tag`". The sample is bound to the nearest
    /// cluster carrying `tag`; if none does, a new cluster with that tag is
    /// created, centred on the sample. Replaces the sample's earlier `Is`
    /// labels and its `IsNot` labels for `tag`. Returns the cluster index.
    pub fn add_label(&mut self, sample: SampleId, tag: &str) -> Result<usize, ModelError> {
        check_tag("tag", tag)?;
        let i = self.require(sample)?;
        let hist = self.samples[i].hist.clone();
        let j = match nearest_with_tag(&self.clusters, &hist, tag) {
            Some(j) => j,
            None => {
                self.clusters.push(Cluster {
                    tag: tag.to_string(),
                    centroid: hist,
                });
                self.clusters.len() - 1
            }
        };
        let clusters = &self.clusters;
        self.constraints.hard.retain(|h| {
            h.sample != sample
                || match h.label {
                    HardLabel::Is(_) => false,
                    HardLabel::IsNot(c) => clusters.get(c).is_none_or(|c| c.tag != tag),
                }
        });
        self.constraints.hard.push(HardConstraint {
            sample,
            label: HardLabel::Is(j),
        });
        self.samples[i].label = Some(tag.to_string());
        self.pending_constraints += 1;
        Ok(j)
    }

    /// Hard label "`sample` is not `tag`": `IsNot` for every cluster with
    /// that tag. Removes the sample's `Is` labels on those clusters (and its
    /// label, if it was `tag`).
    pub fn add_not(&mut self, sample: SampleId, tag: &str) -> Result<(), ModelError> {
        check_tag("tag", tag)?;
        let i = self.require(sample)?;
        let targets: Vec<usize> = self
            .clusters
            .iter()
            .enumerate()
            .filter(|(_, c)| c.tag == tag)
            .map(|(j, _)| j)
            .collect();
        if targets.is_empty() {
            return Err(ModelError::UnknownTag(tag.to_string()));
        }
        self.constraints.hard.retain(|h| {
            !(h.sample == sample
                && matches!(h.label, HardLabel::Is(c) | HardLabel::IsNot(c) if targets.contains(&c)))
        });
        for &j in &targets {
            self.constraints.hard.push(HardConstraint {
                sample,
                label: HardLabel::IsNot(j),
            });
        }
        if self.samples[i].label.as_deref() == Some(tag) {
            self.samples[i].label = None;
        }
        self.pending_constraints += 1;
        Ok(())
    }

    fn require_pair(&self, a: SampleId, b: SampleId) -> Result<(), ModelError> {
        self.require(a)?;
        self.require(b)?;
        if a == b {
            return Err(invalid(
                "b",
                format!("sample {} cannot be linked to itself", a.0),
            ));
        }
        Ok(())
    }

    /// Must-link: `a` and `b` are the same object. Replaces a cannot-link on
    /// the same pair.
    pub fn add_must(&mut self, a: SampleId, b: SampleId) -> Result<(), ModelError> {
        self.require_pair(a, b)?;
        let same = |l: &Link| (l.a == a && l.b == b) || (l.a == b && l.b == a);
        self.constraints.cannot_link.retain(|l| !same(l));
        self.constraints.must_link.retain(|l| !same(l));
        self.constraints.must_link.push(Link { a, b });
        self.pending_constraints += 1;
        Ok(())
    }

    /// Cannot-link: `a` and `b` are different objects. Replaces a must-link
    /// on the same pair.
    pub fn add_cannot(&mut self, a: SampleId, b: SampleId) -> Result<(), ModelError> {
        self.require_pair(a, b)?;
        let same = |l: &Link| (l.a == a && l.b == b) || (l.a == b && l.b == a);
        self.constraints.must_link.retain(|l| !same(l));
        self.constraints.cannot_link.retain(|l| !same(l));
        self.constraints.cannot_link.push(Link { a, b });
        self.pending_constraints += 1;
        Ok(())
    }

    /// Soft link from SIFT matching with weight `r_sift` in `[0, 1]`
    /// (replaces an earlier soft link on the same pair).
    pub fn add_soft(&mut self, a: SampleId, b: SampleId, r_sift: f64) -> Result<(), ModelError> {
        if !(r_sift.is_finite() && (0.0..=1.0).contains(&r_sift)) {
            return Err(invalid("r_sift", format!("{r_sift} must be in [0, 1]")));
        }
        self.require_pair(a, b)?;
        self.constraints
            .soft_link
            .retain(|l| !((l.a == a && l.b == b) || (l.a == b && l.b == a)));
        self.constraints.soft_link.push(SoftLink { a, b, r_sift });
        self.pending_constraints += 1;
        Ok(())
    }

    /// Runs Algorithm 2 over all samples when at least `min_constraints` new
    /// constraints have gathered since the last update (`Ok(None)`
    /// otherwise), keeping cluster tags fixed; then forgets samples while
    /// there are more than `max_samples`: the oldest (by `stamp_ns`, then
    /// id) without a hard label first, then the oldest overall; constraints
    /// that reference forgotten samples are dropped. Cluster centroids are
    /// those computed by the update (forgetting does not move them).
    pub fn update_if_due(
        &mut self,
        min_constraints: usize,
    ) -> Result<Option<UpdateReport>, ModelError> {
        if self.pending_constraints < min_constraints {
            return Ok(None);
        }
        let points: Vec<Vec<f32>> = self.samples.iter().map(|s| s.hist.clone()).collect();
        let ids: Vec<SampleId> = self.samples.iter().map(|s| s.id).collect();
        let centroids: Vec<Vec<f32>> = self.clusters.iter().map(|c| c.centroid.clone()).collect();
        let result = constrained_update(
            &points,
            &ids,
            None,
            &self.assignment,
            &centroids,
            &self.constraints,
            &self.update_params,
        )?;
        let moved_samples = self
            .assignment
            .iter()
            .zip(&result.assignment)
            .filter(|(a, b)| a != b)
            .count();
        self.assignment = result.assignment;
        for (c, centroid) in self.clusters.iter_mut().zip(result.centroids) {
            c.centroid = centroid;
        }
        self.pending_constraints = 0;
        let (forgotten, dropped_constraints) = self.forget();
        Ok(Some(UpdateReport {
            iterations: result.iterations,
            converged: result.converged,
            moved_samples,
            forgotten,
            dropped_constraints,
            skipped_constraints: result.skipped_constraints,
        }))
    }

    /// Algorithm 2 step 3: forget the oldest samples beyond `max_samples`.
    fn forget(&mut self) -> (Vec<SampleId>, usize) {
        let excess = self.samples.len().saturating_sub(self.max_samples);
        if excess == 0 {
            return (Vec::new(), 0);
        }
        let is_labelled: HashSet<SampleId> = self
            .constraints
            .hard
            .iter()
            .filter(|h| matches!(h.label, HardLabel::Is(_)))
            .map(|h| h.sample)
            .collect();
        let mut order: Vec<(bool, u64, SampleId)> = self
            .samples
            .iter()
            .map(|s| {
                (
                    s.label.is_some() || is_labelled.contains(&s.id),
                    s.stamp_ns,
                    s.id,
                )
            })
            .collect();
        order.sort_unstable();
        let forgotten: Vec<SampleId> = order.iter().take(excess).map(|o| o.2).collect();
        let gone: HashSet<SampleId> = forgotten.iter().copied().collect();
        let mut kept_samples = Vec::with_capacity(self.samples.len() - excess);
        let mut kept_assignment = Vec::with_capacity(self.samples.len() - excess);
        for (s, &a) in self.samples.drain(..).zip(&self.assignment) {
            if !gone.contains(&s.id) {
                kept_samples.push(s);
                kept_assignment.push(a);
            }
        }
        self.samples = kept_samples;
        self.assignment = kept_assignment;
        let dropped = self.constraints.retain_samples(|id| !gone.contains(&id));
        (forgotten, dropped)
    }
}

/// Index of the cluster carrying `tag` whose centroid is nearest `hist`.
fn nearest_with_tag(clusters: &[Cluster], hist: &[f32], tag: &str) -> Option<usize> {
    let mut best: Option<(usize, f64)> = None;
    for (j, c) in clusters.iter().enumerate() {
        if c.tag != tag {
            continue;
        }
        let d2 = squared_distance(hist, &c.centroid);
        if best.is_none_or(|(_, b)| d2 < b) {
            best = Some((j, d2));
        }
    }
    best.map(|(j, _)| j)
}

mod file;

pub use file::ModelLoadError;

#[cfg(test)]
mod tests;
