//! The five household objects of the dissertation's experiments
//! (section 4.6.3: book, cup, key ring, PDA, TV remote), their top faces
//! textured from real photographs in Debian's `opencv-doc` samples. The cup
//! and the TV remote share a dominant hue (orange), so colour alone confuses
//! them and SIFT has to tell them apart.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use homeseek_dualcam::features::{Sift, SiftParams};
use homeseek_dualcam::image::{crop, read, resized, scaled_levels, size_px, PxRect};
use homeseek_dualcam::model::{Model, ModelError, TrainReport};
use homeseek_dualcam::recognise::RecogniseParams;
use homeseek_dualcam::training::labelled_sample;
use homeseek_dualcam::DualcamError;
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

use crate::render::{PlacedObject, Texture};
use opencv::core::Mat;
use thiserror::Error;

use crate::photo::{texture_from_file, PhotoError};

/// Where Debian's `opencv-doc` puts its sample photos and videos.
pub const OPENCV_SAMPLES: &str = "/usr/share/doc/opencv-doc/examples/data";

/// The sample photo a simulated installer prints as the calibration sheet
/// (a plain simulated room gives SIFT nothing to match).
pub const CALIBRATION_SHEET: &str = "graf1.png";

/// Why the household objects could not be made: a photo is missing or
/// unreadable.
#[derive(Debug, Error)]
#[error("{source} (install Debian's opencv-doc, or give the folder of its sample data)")]
pub struct HouseholdError {
    /// The photo's failure.
    #[from]
    source: PhotoError,
}

/// Why a model could not be trained from the photos.
#[derive(Debug, Error)]
pub enum PhotoModelError {
    /// A crop or its features could not be made.
    #[error(transparent)]
    Features(#[from] DualcamError),
    /// Training refused the samples.
    #[error(transparent)]
    Train(#[from] ModelError),
}

/// One kind of object.
#[derive(Debug, Clone)]
pub struct ObjectKind {
    /// Its tag.
    pub tag: &'static str,
    /// Size along x, along y, height, metres.
    pub size_m: [f64; 3],
    /// The photo its top face shows.
    pub photo: PathBuf,
    /// That photo.
    pub texture: Arc<Texture>,
}

impl ObjectKind {
    /// The object put down at `base_m`, turned `yaw_rad`.
    pub fn placed(&self, base_m: [f64; 3], yaw_rad: f64) -> PlacedObject {
        let m = self.texture.mean_rgb();
        PlacedObject {
            class: self.tag.to_string(),
            base_m,
            size_m: self.size_m,
            yaw_rad,
            rgb: m.map(|c| c.round().clamp(0.0, 255.0) as u8),
            texture: Some(self.texture.clone()),
        }
    }
}

const KINDS: [(&str, [f64; 3], &str); 5] = [
    ("book", [0.22, 0.16, 0.04], "starry_night.jpg"),
    ("cup", [0.09, 0.09, 0.10], "orange.jpg"),
    ("keyring", [0.08, 0.06, 0.02], "board.jpg"),
    ("pda", [0.12, 0.075, 0.015], "chicky_512.png"),
    ("tv_remote", [0.20, 0.06, 0.025], "fruits.jpg"),
];

/// The five objects, their photos read from `dir` (normally
/// [`OPENCV_SAMPLES`]); an error names a missing photo.
pub fn household_objects(dir: &Path) -> Result<Vec<ObjectKind>, HouseholdError> {
    KINDS
        .iter()
        .map(|(tag, size_m, file)| {
            let photo = dir.join(file);
            let texture = texture_from_file(&photo)?;
            Ok(ObjectKind {
                tag,
                size_m: *size_m,
                photo,
                texture: Arc::new(texture),
            })
        })
        .collect()
}

/// Labelled crops cut from each object's photo at `per_kind` seeded
/// places, sizes and brightnesses: what a user would label from the node's
/// first crops, standing in for them where there are none yet.
pub fn photo_crops(
    kinds: &[ObjectKind],
    per_kind: usize,
    seed: u64,
) -> Result<Vec<(String, Mat)>, DualcamError> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut out = Vec::new();
    for k in kinds {
        let img = read(&k.photo)?;
        let [w, h] = size_px(&img);
        for _ in 0..per_kind {
            let f = 0.5 + 0.4 * rng.random::<f64>();
            let r = PxRect {
                x: f64::from(w) * (1.0 - f) * rng.random::<f64>(),
                y: f64::from(h) * (1.0 - f) * rng.random::<f64>(),
                w: f64::from(w) * f,
                h: f64::from(h) * f,
            };
            let c = crop(&img, &r)?;
            let side = 48 + (rng.random::<f64>() * 64.0) as i32;
            let small = resized(
                &c,
                side,
                (f64::from(side) * r.h / r.w).round().max(8.0) as i32,
            )?;
            let lit = scaled_levels(&small, 0.55 + 0.5 * rng.random::<f64>())?;
            out.push((k.tag.to_string(), lit));
        }
    }
    Ok(out)
}

/// Labelled crops per object the demo's recogniser, and the starter model
/// shipped as `household`, are trained on.
pub const HOUSEHOLD_CROPS: usize = 10;

/// A recogniser model trained (k-means, one cluster per object) on
/// [`photo_crops`] with the default parameters of Algorithm 1.
pub fn model_from_photos(
    kinds: &[ObjectKind],
    per_kind: usize,
    seed: u64,
) -> Result<Model, PhotoModelError> {
    train_on_photos(kinds, per_kind, seed, RecogniseParams::default()).map(|(m, _)| m)
}

/// [`model_from_photos`] with Algorithm 1's parameters `params`, and the
/// training's report.
pub fn train_on_photos(
    kinds: &[ObjectKind],
    per_kind: usize,
    seed: u64,
    params: RecogniseParams,
) -> Result<(Model, TrainReport), PhotoModelError> {
    let mut sift = Sift::new(SiftParams::default())?;
    let mut samples = Vec::new();
    for (i, (tag, m)) in photo_crops(kinds, per_kind, seed)?.into_iter().enumerate() {
        samples.push(labelled_sample(&mut sift, tag, &m, i as u64)?);
    }
    Ok(Model::train(samples, None, seed, params)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_five_objects_load_with_their_photos() {
        let kinds = household_objects(Path::new(OPENCV_SAMPLES)).unwrap();
        assert_eq!(kinds.len(), 5);
        assert!(kinds.iter().all(|k| k.texture.width > 100));
        let e = household_objects(Path::new("/nonexistent"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("opencv-doc"), "{e}");
    }
}
