//! The versioned CBOR file of a [`Model`]: writing it, and reading it back
//! (from bytes or from a file) with every invariant checked.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::cluster::{ConstrainedParams, ConstraintSet, HardLabel, SampleId};
use crate::features::Colour;
use crate::model::{
    check_centroid, check_descriptors, check_hist, check_tag, cluster_param_error, invalid,
    recognise_param_error, Cluster, Model, ModelError, ModelSample, FORMAT, FORMAT_VERSION,
};
use crate::recognise::RecogniseParams;

/// Why a model file could not be loaded; each names the file.
#[derive(Debug, Error)]
pub enum ModelLoadError {
    /// The file could not be read.
    #[error("reading {}: {source}", .path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// No such file, and no shipped model of that name.
    #[error(transparent)]
    Missing(homeseek_assets::AssetError),
    /// The file is not a valid model ([`Model::from_bytes`] refused it).
    #[error("{}: {source}", .path.display())]
    Invalid {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        #[source]
        source: ModelError,
    },
}

/// On-disk layout (borrowed, for writing).
#[derive(Serialize)]
struct ModelFileRef<'a> {
    format: &'a str,
    version: u64,
    colour: Colour,
    params: &'a RecogniseParams,
    update_params: &'a ConstrainedParams,
    max_samples: usize,
    next_id: u64,
    pending_constraints: usize,
    samples: &'a [ModelSample],
    clusters: &'a [Cluster],
    assignment: &'a [usize],
    constraints: &'a ConstraintSet,
    #[serde(skip_serializing_if = "Option::is_none")]
    cloud_version: Option<u64>,
}

/// On-disk layout (owned, for reading).
#[derive(Deserialize)]
struct ModelFile {
    /// Absent from files written before models recorded it, all of which
    /// were trained on the camera's colour.
    #[serde(default)]
    colour: Colour,
    params: RecogniseParams,
    update_params: ConstrainedParams,
    max_samples: usize,
    next_id: u64,
    pending_constraints: usize,
    samples: Vec<ModelSample>,
    clusters: Vec<Cluster>,
    assignment: Vec<usize>,
    constraints: ConstraintSet,
    /// Absent from a model trained at home, and from files written before
    /// the cloud trained models.
    #[serde(default)]
    cloud_version: Option<u64>,
}

impl Model {
    /// Encodes the model as CBOR: a map with `format`
    /// (`"homeseek-dualcam-model"`), `version` ([`FORMAT_VERSION`]) and the
    /// model's fields.
    pub fn to_bytes(&self) -> Result<Vec<u8>, ModelError> {
        let file = ModelFileRef {
            format: FORMAT,
            version: FORMAT_VERSION,
            colour: self.colour,
            params: &self.params,
            update_params: &self.update_params,
            max_samples: self.max_samples,
            next_id: self.next_id,
            pending_constraints: self.pending_constraints,
            samples: &self.samples,
            clusters: &self.clusters,
            assignment: &self.assignment,
            constraints: &self.constraints,
            cloud_version: self.cloud_version,
        };
        let mut out = Vec::new();
        ciborium::into_writer(&file, &mut out).map_err(|e| ModelError::Encode(e.to_string()))?;
        Ok(out)
    }

    /// Decodes and fully validates a model written by [`Model::to_bytes`].
    /// The error names the offending field.
    pub fn from_bytes(bytes: &[u8]) -> Result<Model, ModelError> {
        let mut reader = bytes;
        let value: ciborium::Value =
            ciborium::from_reader(&mut reader).map_err(|e| ModelError::Decode(e.to_string()))?;
        if !reader.is_empty() {
            return Err(ModelError::Decode(format!(
                "{} trailing bytes after the model",
                reader.len()
            )));
        }
        let Some(map) = value.as_map() else {
            return Err(ModelError::Format {
                found: "not a map".to_string(),
            });
        };
        let entry = |key: &str| {
            map.iter()
                .find(|(k, _)| k.as_text() == Some(key))
                .map(|(_, v)| v)
        };
        match entry("format") {
            Some(v) if v.as_text() == Some(FORMAT) => {}
            Some(v) => {
                return Err(ModelError::Format {
                    found: v
                        .as_text()
                        .map_or_else(|| "a non-string".to_string(), |s| format!("{s:?}")),
                })
            }
            None => {
                return Err(ModelError::Format {
                    found: "missing".to_string(),
                })
            }
        }
        let version = entry("version")
            .ok_or_else(|| invalid("version", "missing"))?
            .as_integer()
            .and_then(|i| u64::try_from(i).ok())
            .ok_or_else(|| invalid("version", "not a non-negative integer"))?;
        if version != FORMAT_VERSION {
            return Err(ModelError::Version { found: version });
        }
        let file: ModelFile = value
            .deserialized()
            .map_err(|e| ModelError::Decode(e.to_string()))?;
        Self::validate_file(file)
    }

    /// Reads and fully validates a model file written from
    /// [`Model::to_bytes`], or a shipped model by name (`household`, the
    /// starter model for the five household objects; see
    /// `homeseek_assets`); the error names the file.
    pub fn load(path: &Path) -> Result<Model, ModelLoadError> {
        let a =
            homeseek_assets::read(homeseek_assets::Kind::Models, path).map_err(|e| match e {
                homeseek_assets::AssetError::Read { source, .. } => ModelLoadError::Read {
                    path: path.to_path_buf(),
                    source,
                },
                other => ModelLoadError::Missing(other),
            })?;
        Model::from_bytes(&a.bytes).map_err(|source| ModelLoadError::Invalid {
            path: a.path.unwrap_or_else(|| a.origin.into()),
            source,
        })
    }

    fn validate_file(file: ModelFile) -> Result<Model, ModelError> {
        file.params
            .validate()
            .map_err(|e| recognise_param_error("params", e))?;
        file.update_params
            .validate()
            .map_err(|e| cluster_param_error("update_params", e))?;
        if file.cloud_version == Some(0) {
            return Err(invalid(
                "cloud_version",
                "is 0; the cloud's versions start at 1",
            ));
        }
        if file.max_samples == 0 {
            return Err(invalid("max_samples", "must be at least 1"));
        }
        if file.clusters.is_empty() {
            return Err(invalid("clusters", "a model needs at least one cluster"));
        }
        for (j, c) in file.clusters.iter().enumerate() {
            check_tag(&format!("clusters[{j}].tag"), &c.tag)?;
            check_centroid(&format!("clusters[{j}].centroid"), &c.centroid)?;
        }
        let mut ids: HashSet<SampleId> = HashSet::with_capacity(file.samples.len());
        for (i, s) in file.samples.iter().enumerate() {
            if !ids.insert(s.id) {
                return Err(invalid(
                    format!("samples[{i}].id"),
                    format!("duplicate sample id {}", s.id.0),
                ));
            }
            if s.id.0 >= file.next_id {
                return Err(invalid(
                    "next_id",
                    format!("{} is not greater than sample id {}", file.next_id, s.id.0),
                ));
            }
            check_hist(&format!("samples[{i}].hist"), &s.hist)?;
            if let Some(d) = &s.sift {
                check_descriptors(&format!("samples[{i}].sift"), d)?;
            }
            if let Some(l) = &s.label {
                check_tag(&format!("samples[{i}].label"), l)?;
            }
        }
        if file.assignment.len() != file.samples.len() {
            return Err(invalid(
                "assignment",
                format!(
                    "{} entries for {} samples",
                    file.assignment.len(),
                    file.samples.len()
                ),
            ));
        }
        let k = file.clusters.len();
        if let Some((i, j)) = file.assignment.iter().enumerate().find(|(_, &j)| j >= k) {
            return Err(invalid(
                format!("assignment[{i}]"),
                format!("cluster {j} out of range ({k} clusters)"),
            ));
        }
        let known = |field: String, id: SampleId| -> Result<(), ModelError> {
            if ids.contains(&id) {
                Ok(())
            } else {
                Err(invalid(field, format!("unknown sample id {}", id.0)))
            }
        };
        let cs = &file.constraints;
        for (n, h) in cs.hard.iter().enumerate() {
            known(format!("constraints.hard[{n}].sample"), h.sample)?;
            let (HardLabel::Is(j) | HardLabel::IsNot(j)) = h.label;
            if j >= k {
                return Err(invalid(
                    format!("constraints.hard[{n}].label"),
                    format!("cluster {j} out of range ({k} clusters)"),
                ));
            }
        }
        let pairs = cs
            .must_link
            .iter()
            .map(|l| ("must_link", l.a, l.b))
            .chain(cs.cannot_link.iter().map(|l| ("cannot_link", l.a, l.b)))
            .chain(cs.soft_link.iter().map(|l| ("soft_link", l.a, l.b)));
        let mut counters: HashMap<&str, usize> = HashMap::new();
        for (kind, a, b) in pairs {
            let counter = counters.entry(kind).or_insert(0);
            let n = *counter;
            *counter += 1;
            known(format!("constraints.{kind}[{n}].a"), a)?;
            known(format!("constraints.{kind}[{n}].b"), b)?;
            if a == b {
                return Err(invalid(
                    format!("constraints.{kind}[{n}]"),
                    format!("links sample {} to itself", a.0),
                ));
            }
        }
        for (n, l) in cs.soft_link.iter().enumerate() {
            if !(l.r_sift.is_finite() && (0.0..=1.0).contains(&l.r_sift)) {
                return Err(invalid(
                    format!("constraints.soft_link[{n}].r_sift"),
                    format!("{} must be in [0, 1]", l.r_sift),
                ));
            }
        }
        Ok(Model {
            colour: file.colour,
            params: file.params,
            update_params: file.update_params,
            samples: file.samples,
            clusters: file.clusters,
            assignment: file.assignment,
            constraints: file.constraints,
            max_samples: file.max_samples,
            next_id: file.next_id,
            pending_constraints: file.pending_constraints,
            cloud_version: file.cloud_version,
        })
    }
}
