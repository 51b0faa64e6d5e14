//! What an installer does once at deployment, from files: fit the
//! low-to-high mapping from a simultaneous pair of image files
//! ([`ImagePairFit::from_files`]) and read the watched planes' marked
//! points ([`PointsFile::load`]); each plane is then fitted with
//! [`Plane::fit`] and the whole saved as a [`Calibration`].

use std::path::{Path, PathBuf};

use serde::Deserialize;
use thiserror::Error;

use super::{fit_affine, Affine, Calibration, FitQuality};
use crate::features::{Sift, SiftParams};
use crate::plane::{Plane, PlanePoints};
use crate::DualcamError;

/// Why a calibration could not be made from files; each names the file at
/// fault.
#[derive(Debug, Error)]
pub enum CalibrateError {
    /// An image could not be read (the error names it), or SIFT could not
    /// be set up.
    #[error(transparent)]
    Image(#[from] DualcamError),
    /// The mapping could not be fitted from the two images.
    #[error("calibrating {} against {}: {source}", .low.display(), .high.display())]
    Fit {
        /// The low-power camera's image.
        low: PathBuf,
        /// The high-power camera's image.
        high: PathBuf,
        /// Why.
        #[source]
        source: DualcamError,
    },
    /// The points file could not be read.
    #[error("reading {}: {source}", .path.display())]
    ReadPoints {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The points file is not valid TOML of the expected shape.
    #[error("{}: {source}", .path.display())]
    ParsePoints {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        #[source]
        source: toml::de::Error,
    },
}

/// The low-to-high mapping fitted from a pair of image files, before the
/// planes are added.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImagePairFit {
    /// Low-power image size, px.
    pub low_px: [u32; 2],
    /// High-power image size, px.
    pub high_px: [u32; 2],
    /// Low → high.
    pub affine: Affine,
    /// How well it fits.
    pub quality: FitQuality,
}

impl ImagePairFit {
    /// Reads the low-power and the high-power camera's images, taken at the
    /// same time, and fits the mapping between them ([`fit_affine`], with
    /// every SIFT keypoint kept).
    pub fn from_files(low: &Path, high: &Path) -> Result<Self, CalibrateError> {
        let low_img = crate::image::read(low)?;
        let high_img = crate::image::read(high)?;
        let mut sift = Sift::new(SiftParams {
            max_features: 0,
            ..SiftParams::default()
        })?;
        let (affine, quality) =
            fit_affine(&low_img, &high_img, &mut sift).map_err(|source| CalibrateError::Fit {
                low: low.to_path_buf(),
                high: high.to_path_buf(),
                source,
            })?;
        Ok(Self {
            low_px: crate::image::size_px(&low_img),
            high_px: crate::image::size_px(&high_img),
            affine,
            quality,
        })
    }

    /// The calibration of this mapping with the watched `planes`.
    pub fn with_planes(self, planes: Vec<Plane>) -> Calibration {
        Calibration {
            low_px: self.low_px,
            high_px: self.high_px,
            affine: self.affine,
            fit: Some(self.quality),
            planes,
        }
    }
}

/// The marked points of the watched planes, as an installer writes them
/// (TOML: `[[plane]]` with `name`, `z_m` and
/// `marks = [{ image_px = [u, v], home_m = [x, y] }, …]`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PointsFile {
    /// The planes, in file order.
    #[serde(default, rename = "plane")]
    pub planes: Vec<PlanePoints>,
}

impl PointsFile {
    /// Reads a points file.
    pub fn load(path: &Path) -> Result<Self, CalibrateError> {
        let text = std::fs::read_to_string(path).map_err(|source| CalibrateError::ReadPoints {
            path: path.to_path_buf(),
            source,
        })?;
        toml::from_str(&text).map_err(|source| CalibrateError::ParsePoints {
            path: path.to_path_buf(),
            source,
        })
    }
}
