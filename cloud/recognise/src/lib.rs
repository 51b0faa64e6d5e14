//! The cloud's recogniser: what a low-power node cannot afford. A crop is
//! matched with SIFT (Lowe's ratio test, then a RANSAC homography: the
//! matcher the nodes' cascade uses, [`homeseek_dualcam::features::Sift`])
//! against **every** labelled sample of the home, from every node's view,
//! where a node compares only its clusters' representatives. The best tag
//! is the one whose best sample keeps the most verified matches; it is
//! given only when it clears [`GalleryParams::min_inliers`] and beats the
//! next tag by [`GalleryParams::min_margin`], and otherwise the answer is
//! that the cloud is not sure either (the node's answer stands).
//!
//! [`retrain`] trains a node's model on the home's whole history
//! (Algorithm 2 on every labelled sample), for the node to use in place of
//! its own.
//!
//! A [`Gallery`] is one home's samples. Nothing here knows the network:
//! the cloud service feeds it the crops the home uploads and asks it about
//! the crops the home sends.

pub mod retrain;

use homeseek_dualcam::features::{Descriptors, Sift, SiftParams};
use homeseek_dualcam::model::is_valid_tag;
use opencv::core::Mat;
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Why the recogniser refused a setting or an input.
#[derive(Debug, Error)]
pub enum RecogniseError {
    /// A setting or an input out of range, naming it.
    #[error("{field}: {detail}")]
    Invalid {
        /// The field or input at fault.
        field: String,
        /// What is wrong.
        detail: String,
    },
    /// SIFT refused the crop (not an 8-bit BGR image, …).
    #[error(transparent)]
    Features(#[from] homeseek_dualcam::DualcamError),
}

fn invalid(field: impl Into<String>, detail: impl Into<String>) -> RecogniseError {
    RecogniseError::Invalid {
        field: field.into(),
        detail: detail.into(),
    }
}

/// Settings of a [`Gallery`] (every field defaults; unknown fields are
/// refused).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct GalleryParams {
    /// SIFT as the cloud runs it: every keypoint (a node keeps 300).
    pub sift: SiftParams,
    /// The fewest verified matches a tag's best sample must keep.
    pub min_inliers: u32,
    /// How many times the runner-up tag's matches the best must keep.
    pub min_margin: f64,
    /// Most samples a gallery holds; the oldest go first.
    pub max_samples: usize,
}

impl Default for GalleryParams {
    fn default() -> Self {
        Self {
            sift: SiftParams {
                max_features: 0,
                ..SiftParams::default()
            },
            min_inliers: 8,
            min_margin: 1.5,
            max_samples: 20_000,
        }
    }
}

impl GalleryParams {
    /// Refuses a value out of range, naming it (SIFT's own settings are
    /// checked by [`Sift::new`]).
    pub fn validate(&self) -> Result<(), RecogniseError> {
        if self.min_inliers < self.sift.min_inliers {
            return Err(invalid(
                "min_inliers",
                format!(
                    "{} is below sift.min_inliers ({}), which already counts 0 below it",
                    self.min_inliers, self.sift.min_inliers
                ),
            ));
        }
        if !(self.min_margin.is_finite() && self.min_margin >= 1.0) {
            return Err(invalid(
                "min_margin",
                format!("{} is not a ratio of at least 1", self.min_margin),
            ));
        }
        if self.max_samples == 0 {
            return Err(invalid("max_samples", "must be at least 1"));
        }
        Ok(())
    }
}

/// One labelled sample: a crop's descriptors and where it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// What it shows.
    pub tag: String,
    /// The node whose view it is.
    pub node: String,
    /// When it was seen, ns.
    pub stamp_ns: u64,
    /// Its SIFT descriptors, as the cloud takes them.
    pub descriptors: Descriptors,
}

/// A tag and the verified matches of its best sample.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Scored {
    /// The tag.
    pub tag: String,
    /// Verified matches of its best sample.
    pub inliers: u32,
    /// The node whose sample that was.
    pub node: String,
}

/// The cloud's answer about one crop.
#[derive(Debug, Clone, PartialEq)]
pub struct Answer {
    /// The tag, when the cloud is sure of it.
    pub tag: Option<String>,
    /// The best tag and the runner-up, as scored.
    pub best: Option<Scored>,
    /// The runner-up tag.
    pub runner_up: Option<Scored>,
    /// Samples compared.
    pub compared: usize,
    /// Keypoints of the crop.
    pub keypoints: usize,
}

/// One home's labelled samples, from all its nodes' views.
pub struct Gallery {
    params: GalleryParams,
    sift: Sift,
    samples: Vec<Sample>,
}

impl std::fmt::Debug for Gallery {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Gallery")
            .field("params", &self.params)
            .field("samples", &self.samples.len())
            .finish()
    }
}

impl Gallery {
    /// An empty gallery.
    pub fn new(params: GalleryParams) -> Result<Self, RecogniseError> {
        params.validate()?;
        Ok(Self {
            sift: Sift::new(params.sift)?,
            params,
            samples: Vec::new(),
        })
    }

    /// Its settings.
    pub fn params(&self) -> &GalleryParams {
        &self.params
    }

    /// Its samples, oldest first.
    pub fn samples(&self) -> &[Sample] {
        &self.samples
    }

    /// Adds a labelled crop (8-bit BGR) of `node`'s view; the keypoints it
    /// has. A crop without any keypoint is kept out (it could never
    /// match), and a bad tag is refused by name. Beyond
    /// [`GalleryParams::max_samples`] the oldest sample goes.
    pub fn add(
        &mut self,
        tag: &str,
        node: &str,
        stamp_ns: u64,
        crop: &Mat,
    ) -> Result<usize, RecogniseError> {
        if !is_valid_tag(tag) {
            return Err(invalid("tag", format!("`{tag}` is not a tag")));
        }
        let descriptors = self.sift.describe(crop)?;
        let n = descriptors.rows;
        if n == 0 {
            return Ok(0);
        }
        self.samples.push(Sample {
            tag: tag.to_string(),
            node: node.to_string(),
            stamp_ns,
            descriptors,
        });
        if self.samples.len() > self.params.max_samples {
            let oldest = self
                .samples
                .iter()
                .enumerate()
                .min_by_key(|(_, s)| s.stamp_ns)
                .map(|(i, _)| i)
                .unwrap_or(0);
            self.samples.remove(oldest);
        }
        Ok(n)
    }

    /// Recognises a crop (8-bit BGR) against every sample.
    pub fn recognise(&mut self, crop: &Mat) -> Result<Answer, RecogniseError> {
        let d = self.sift.describe(crop)?;
        let mut best_per_tag: Vec<Scored> = Vec::new();
        for s in &self.samples {
            let n = self.sift.match_count(&d, &s.descriptors)?;
            match best_per_tag.iter_mut().find(|b| b.tag == s.tag) {
                Some(b) if b.inliers >= n => {}
                Some(b) => {
                    b.inliers = n;
                    b.node.clone_from(&s.node);
                }
                None => best_per_tag.push(Scored {
                    tag: s.tag.clone(),
                    inliers: n,
                    node: s.node.clone(),
                }),
            }
        }
        best_per_tag.sort_by(|a, b| b.inliers.cmp(&a.inliers).then(a.tag.cmp(&b.tag)));
        let mut ranked = best_per_tag.into_iter().filter(|s| s.inliers > 0);
        let best = ranked.next();
        let runner_up = ranked.next();
        let sure = best.as_ref().is_some_and(|b| {
            b.inliers >= self.params.min_inliers
                && runner_up.as_ref().is_none_or(|r| {
                    f64::from(b.inliers) >= self.params.min_margin * f64::from(r.inliers)
                })
        });
        Ok(Answer {
            tag: if sure {
                best.as_ref().map(|b| b.tag.clone())
            } else {
                None
            },
            best,
            runner_up,
            compared: self.samples.len(),
            keypoints: d.rows,
        })
    }
}

#[cfg(test)]
mod tests;
