//! Photographs as textures for the simulated objects' faces.

use std::path::{Path, PathBuf};

use homeseek_dualcam::DualcamError;
use opencv::core::Mat;
use opencv::prelude::*;
use thiserror::Error;

use crate::render::{Texture, TextureError};

/// Why an image did not make a texture.
#[derive(Debug, Error)]
pub enum MatTextureError {
    /// OpenCV refused to convert or read it.
    #[error(transparent)]
    OpenCv(#[from] opencv::Error),
    /// Its pixels do not make a texture (empty).
    #[error(transparent)]
    Pixels(#[from] TextureError),
}

/// Why a photo did not make a texture.
#[derive(Debug, Error)]
pub enum PhotoError {
    /// The photo could not be read.
    #[error(transparent)]
    Read(#[from] DualcamError),
    /// It was read but did not make a texture.
    #[error("{}: {source}", path.display())]
    Texture {
        /// The photo.
        path: PathBuf,
        /// Why.
        source: MatTextureError,
    },
}

/// Reads a photo as a texture (RGB).
pub fn texture_from_file(path: &Path) -> Result<Texture, PhotoError> {
    let bgr = homeseek_dualcam::image::read(path)?;
    texture_from_mat(&bgr).map_err(|source| PhotoError::Texture {
        path: path.to_path_buf(),
        source,
    })
}

/// A BGR image as a texture.
pub fn texture_from_mat(bgr: &Mat) -> Result<Texture, MatTextureError> {
    let mut rgb = Mat::default();
    opencv::imgproc::cvt_color_def(bgr, &mut rgb, opencv::imgproc::COLOR_BGR2RGB)?;
    let bytes = rgb.data_bytes()?.to_vec();
    Ok(Texture::new(rgb.cols() as u32, rgb.rows() as u32, bytes)?)
}
