//! Learning in the cloud (Xie 2015, chapter 4, Algorithm 2 on everything):
//! a node forgets its oldest samples, the cloud keeps a home's whole
//! labelled history, and from it trains a model a node can use in place of
//! its own. Every sample is described as a node describes a region (its
//! hue histogram in the model's colour, SIFT as a node runs it), clustered
//! with the labels seeding the clusters, then Algorithm 2 runs over all of
//! them with every label a hard constraint, and the model keeps the newest
//! samples a node may hold. Nothing here knows the network or the history's
//! storage.

use homeseek_dualcam::features::{Colour, Sift, SiftParams};
use homeseek_dualcam::model::{Model, DEFAULT_MAX_SAMPLES};
use homeseek_dualcam::recognise::RecogniseParams;
use homeseek_dualcam::training::labelled_sample_in;
use opencv::core::Mat;
use serde::{Deserialize, Serialize};

use crate::{invalid, RecogniseError};

/// Settings of a retraining (every field defaults; unknown fields are
/// refused).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RetrainParams {
    /// The colour the model takes histograms in (a node's crops keep a
    /// ring of surround, which light-adapted colour reads).
    pub colour: Colour,
    /// Seed of k-means when a tag's samples split into several clusters.
    pub seed: u64,
    /// Most samples the model keeps: a node holds no more (the newest).
    pub max_samples: usize,
    /// Most bytes of the model file; a larger model keeps fewer samples.
    pub max_bytes: usize,
}

impl Default for RetrainParams {
    fn default() -> Self {
        Self {
            colour: Colour::LightAdapted,
            seed: 1,
            max_samples: DEFAULT_MAX_SAMPLES,
            max_bytes: 15 * 1024 * 1024,
        }
    }
}

/// One labelled crop of the history.
#[derive(Debug)]
pub struct LabelledCrop {
    /// What it shows.
    pub tag: String,
    /// When it was taken, ns.
    pub stamp_ns: u64,
    /// The crop, 8-bit BGR, as the node saved it (its region and margin).
    pub image: Mat,
}

/// What a retraining made.
#[derive(Debug, Clone)]
pub struct Retrained {
    /// The model (the caller stamps it with its version,
    /// [`Model::set_cloud_version`]).
    pub model: Model,
    /// Its file's size, bytes (unstamped).
    pub bytes: usize,
    /// Crops it was trained on.
    pub samples: usize,
    /// Crops left out: no tag matched, or the crop could not be described
    /// (each with why).
    pub skipped: Vec<String>,
    /// Assignment passes of Algorithm 2.
    pub iterations: usize,
}

/// Trains a node's model on `crops` (in any order:
/// the newest are kept; each is described and dropped in turn), with recognition thresholds
/// `params` (a node's, unchanged). A history with no usable crop is an
/// error.
pub fn retrain(
    crops: impl IntoIterator<Item = LabelledCrop>,
    params: RecogniseParams,
    settings: &RetrainParams,
) -> Result<Retrained, RecogniseError> {
    if settings.max_samples == 0 {
        return Err(invalid("max_samples", "must be at least 1"));
    }
    let mut sift = Sift::new(SiftParams::default())?;
    let mut samples = Vec::new();
    let mut skipped = Vec::new();
    // One crop decoded at a time: only its features are kept.
    for (i, c) in crops.into_iter().enumerate() {
        match labelled_sample_in(settings.colour, &mut sift, &c.tag, &c.image, c.stamp_ns) {
            Ok(s) => samples.push(s),
            Err(e) => skipped.push(format!("crop {i} ({}): {e}", c.tag)),
        }
    }
    if samples.is_empty() {
        return Err(invalid("crops", "no usable labelled crop in the history"));
    }
    let n = samples.len();
    let model_err = |e: homeseek_dualcam::model::ModelError| invalid("model", e.to_string());
    let (mut model, _) = Model::train_in(settings.colour, samples, None, settings.seed, params)
        .map_err(model_err)?;
    let mut keep = settings.max_samples;
    let mut iterations = 0;
    loop {
        model.set_max_samples(keep).map_err(model_err)?;
        if let Some(r) = model.update_if_due(0).map_err(model_err)? {
            iterations += r.iterations;
        }
        let bytes = model.to_bytes().map_err(model_err)?;
        if bytes.len() <= settings.max_bytes {
            return Ok(Retrained {
                model,
                bytes: bytes.len(),
                samples: n,
                skipped,
                iterations,
            });
        }
        if keep <= 1 {
            return Err(invalid(
                "max_bytes",
                format!(
                    "even one sample makes a model of {} bytes, over {}",
                    bytes.len(),
                    settings.max_bytes
                ),
            ));
        }
        keep = (model.samples().len() * 3 / 4).max(1);
    }
}
