//! Training a recogniser from labelled crops: a folder holding one folder
//! per tag (`DIR/<tag>/*.jpg|png`), each crop described by its hue
//! histogram and SIFT descriptors (section 4.3.1), the samples clustered by
//! [`Model::train`].

use std::path::{Path, PathBuf};

use opencv::core::Mat;
use thiserror::Error;

use crate::features::{Colour, Sift, SiftParams, RECOGNITION_HUE_MASK};
use crate::model::{is_valid_tag, LabelledSample, Model, ModelError, TrainReport};
use crate::recognise::RecogniseParams;
use crate::DualcamError;

/// Why a model could not be trained from a folder of crops; each names the
/// folder or file at fault.
#[derive(Debug, Error)]
pub enum TrainError {
    /// A folder could not be read.
    #[error("reading {}: {source}", .path.display())]
    ReadDir {
        /// The folder.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A tag folder's name is not a tag.
    #[error("{}: `{tag}` is not a tag (lower-case letters, digits, _ and -)", .path.display())]
    BadTag {
        /// The tag folder.
        path: PathBuf,
        /// Its name.
        tag: String,
    },
    /// The folder holds no labelled crops.
    #[error("{}: no labelled crops (expected <tag>/<image>.jpg|png)", .path.display())]
    NoCrops {
        /// The folder.
        path: PathBuf,
    },
    /// A crop could not be read or described (the error names the file
    /// when it could not be read).
    #[error(transparent)]
    Features(#[from] DualcamError),
    /// Training refused the samples.
    #[error("training on {}: {source}", .path.display())]
    Train {
        /// The folder of crops.
        path: PathBuf,
        /// Why.
        #[source]
        source: ModelError,
    },
}

/// Whether `path` names an image a crop may be (`.jpg`, `.jpeg`, `.png`,
/// any case).
fn is_crop_image(path: &Path) -> bool {
    matches!(
        path.extension()
            .and_then(|x| x.to_str())
            .map(str::to_ascii_lowercase)
            .as_deref(),
        Some("jpg" | "jpeg" | "png")
    )
}

/// The labelled crops of `dir` (`dir/<tag>/<image>`) as (tag, file), sorted
/// by tag and then file for reproducible training. Every folder in `dir` is
/// a tag and must be named as one ([`is_valid_tag`]); other files are
/// ignored.
pub fn labelled_crops(dir: &Path) -> Result<Vec<(String, PathBuf)>, TrainError> {
    let read_dir = |path: &Path| {
        std::fs::read_dir(path).map_err(|source| TrainError::ReadDir {
            path: path.to_path_buf(),
            source,
        })
    };
    let mut out = Vec::new();
    let mut tags: Vec<_> = read_dir(dir)?
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_dir())
        .collect();
    tags.sort_by_key(|e| e.file_name());
    for t in tags {
        let tag = t.file_name().to_string_lossy().to_string();
        if !is_valid_tag(&tag) {
            return Err(TrainError::BadTag {
                path: t.path(),
                tag,
            });
        }
        let mut files: Vec<_> = read_dir(&t.path())?
            .filter_map(|e| e.ok())
            .map(|e| e.path())
            .filter(|p| is_crop_image(p))
            .collect();
        files.sort();
        out.extend(files.into_iter().map(|f| (tag.clone(), f)));
    }
    Ok(out)
}

/// A training sample of the crop `img` (BGR) tagged `tag`: its hue
/// histogram (with [`RECOGNITION_HUE_MASK`]) in the camera's colour and its
/// SIFT descriptors, none when SIFT finds no keypoint.
pub fn labelled_sample(
    sift: &mut Sift,
    tag: impl Into<String>,
    img: &Mat,
    stamp_ns: u64,
) -> Result<LabelledSample, DualcamError> {
    labelled_sample_in(Colour::Camera, sift, tag, img, stamp_ns)
}

/// [`labelled_sample`] with the histogram in `colour`. In
/// [`Colour::LightAdapted`] the crop's outer ring ([`SURROUND_PX`](crate::features::SURROUND_PX) wide) is
/// taken for the surface around the object, as in the crops a node saves
/// (its region with `crop_margin_px` of surround, 4 px by default).
pub fn labelled_sample_in(
    colour: Colour,
    sift: &mut Sift,
    tag: impl Into<String>,
    img: &Mat,
    stamp_ns: u64,
) -> Result<LabelledSample, DualcamError> {
    let hist = colour.histogram(img, img, RECOGNITION_HUE_MASK)?;
    let desc = sift.describe(img)?;
    Ok(LabelledSample {
        tag: tag.into(),
        hist,
        sift: (desc.rows > 0).then_some(desc),
        stamp_ns,
    })
}

/// Trains a model on the labelled crops of `dir` ([`labelled_crops`]):
/// histograms in `colour` ([`labelled_sample_in`]), `k` clusters (`None`:
/// one per tag), k-means seeded with `seed`, recognition by `params`. The
/// crops' stamps are their order, 0, 1, …; a folder with no crops is
/// refused.
pub fn train_from_dir(
    dir: &Path,
    colour: Colour,
    k: Option<usize>,
    seed: u64,
    params: RecogniseParams,
) -> Result<(Model, TrainReport), TrainError> {
    let crops = labelled_crops(dir)?;
    if crops.is_empty() {
        return Err(TrainError::NoCrops {
            path: dir.to_path_buf(),
        });
    }
    let mut sift = Sift::new(SiftParams::default())?;
    let mut samples = Vec::with_capacity(crops.len());
    for (i, (tag, path)) in crops.into_iter().enumerate() {
        let img = crate::image::read(&path)?;
        samples.push(labelled_sample_in(colour, &mut sift, tag, &img, i as u64)?);
    }
    Model::train_in(colour, samples, k, seed, params).map_err(|source| TrainError::Train {
        path: dir.to_path_buf(),
        source,
    })
}

#[cfg(test)]
mod tests;
