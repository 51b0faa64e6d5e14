//! The five household objects of the dissertation's experiments
//! (section 4.6.3: book, cup, key ring, PDA, TV remote), every face
//! textured from real photographs in Debian's `opencv-doc` samples, as the
//! real objects are: a book's cover, back, spine and page edges, a cup's
//! print all around, a remote's and a PDA's casing, a key ring's metal. The
//! cup (a fish printed in orange and yellow) and the TV remote (fruit,
//! mostly oranges) share a dominant hue, so colour alone confuses them and
//! SIFT has to tell them apart.
//!
//! Each face's picture is cut from its photo at the face's own proportions
//! and scaled alike on both axes ([`TEXELS_PER_M`]), so nothing is
//! stretched; a side's picture may be a band of the photo wrapped around
//! all four sides, as a print around a cup is.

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

use crate::render::{Face, PlacedObject, Skin, Texture};
use opencv::core::Mat;
use thiserror::Error;

use crate::photo::{texture_from_file, texture_from_mat, PhotoError};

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
    /// The photo its top face shows (the one a user's first labelled
    /// crops come from: [`photo_crops`]).
    pub photo: PathBuf,
    /// That photo.
    pub texture: Arc<Texture>,
    /// What it wears on every face.
    pub skin: Skin,
}

impl ObjectKind {
    /// The object put down at `base_m`, turned `yaw_rad`.
    pub fn placed(&self, base_m: [f64; 3], yaw_rad: f64) -> PlacedObject {
        let m = self
            .skin
            .mean_rgb()
            .unwrap_or_else(|| self.texture.mean_rgb());
        PlacedObject {
            class: self.tag.to_string(),
            base_m,
            size_m: self.size_m,
            yaw_rad,
            rgb: m.map(|c| c.round().clamp(0.0, 255.0) as u8),
            skin: self.skin.clone(),
        }
    }
}

/// Texels of a face's picture per metre of the face, on both axes (a
/// 22 cm cover is 660 texels across: finer than any view of it).
pub const TEXELS_PER_M: f64 = 3000.0;

/// Where a face's picture is cut from its photo: the largest region of
/// the face's proportions, shrunk by `zoom` (0..1], centred as near
/// (`cx`, `cy`) (fractions of the photo's width and height) as the photo
/// allows; its colours kept in proportion `saturation` (1: as
/// photographed, 0: grey).
#[derive(Debug, Clone, Copy)]
struct Cut {
    photo: &'static str,
    cx: f64,
    cy: f64,
    zoom: f64,
    saturation: f64,
}

const fn cut(photo: &'static str, cx: f64, cy: f64, zoom: f64) -> Cut {
    Cut {
        photo,
        cx,
        cy,
        zoom,
        saturation: 1.0,
    }
}

/// [`cut`], its colours faded to `saturation`: metal, which shows the
/// photo's structure in greys.
const fn metal(photo: &'static str, cx: f64, cy: f64, zoom: f64, saturation: f64) -> Cut {
    Cut {
        photo,
        cx,
        cy,
        zoom,
        saturation,
    }
}

/// How much of its photo's colour the key ring's metal keeps.
const KEY_METAL: f64 = 0.15;

/// What the four sides wear.
#[derive(Debug, Clone, Copy)]
enum Sides {
    /// One band of the photo, as long as the four sides together, wrapped
    /// around them counter-clockwise from the −y side.
    Wrap(Cut),
    /// A picture each: −y, +x, +y, −x.
    Each([Cut; 4]),
}

/// One object's look.
struct Look {
    tag: &'static str,
    size_m: [f64; 3],
    top: Cut,
    bottom: Cut,
    sides: Sides,
}

const LOOKS: [Look; 5] = [
    Look {
        // Cover and back from the painting, the spine (−y, the long side)
        // a strip of it, page edges (fine lines of print) on the others.
        tag: "book",
        size_m: [0.22, 0.16, 0.04],
        top: cut("starry_night.jpg", 0.5, 0.5, 1.0),
        bottom: cut("starry_night.jpg", 0.75, 0.7, 0.45),
        sides: Sides::Each([
            cut("starry_night.jpg", 0.5, 0.1, 1.0),
            cut("notes.png", 0.2, 0.5, 0.9),
            cut("notes.png", 0.5, 0.5, 1.0),
            cut("notes.png", 0.8, 0.5, 0.9),
        ]),
    },
    Look {
        // A child's cup: the same fish printed on each side and on its lid.
        tag: "cup",
        size_m: [0.09, 0.09, 0.10],
        top: cut("HappyFish.jpg", 0.3, 0.45, 0.6),
        bottom: cut("HappyFish.jpg", 0.75, 0.5, 0.5),
        sides: Sides::Each([cut("HappyFish.jpg", 0.5, 0.5, 1.0); 4]),
    },
    Look {
        // Keys and a fob: metal, the board's fine structure in greys.
        tag: "keyring",
        size_m: [0.08, 0.06, 0.02],
        top: metal("board.jpg", 0.5, 0.5, 0.6, KEY_METAL),
        bottom: metal("board.jpg", 0.25, 0.3, 0.5, KEY_METAL),
        sides: Sides::Wrap(metal("board.jpg", 0.5, 0.8, 1.0, KEY_METAL)),
    },
    Look {
        tag: "pda",
        size_m: [0.12, 0.075, 0.015],
        top: cut("chicky_512.png", 0.5, 0.5, 1.0),
        bottom: cut("chicky_512.png", 0.3, 0.7, 0.5),
        sides: Sides::Wrap(cut("chicky_512.png", 0.5, 0.85, 1.0)),
    },
    Look {
        tag: "tv_remote",
        size_m: [0.20, 0.06, 0.025],
        top: cut("fruits.jpg", 0.37, 0.5, 0.55),
        bottom: cut("fruits.jpg", 0.4, 0.6, 0.6),
        sides: Sides::Wrap(cut("fruits.jpg", 0.5, 0.3, 1.0)),
    },
];

/// The picture of a face `size_m` (width, height) cut from `photo` at the
/// face's proportions ([`Cut`]) and scaled to [`TEXELS_PER_M`].
fn face_picture(photo: &Mat, c: &Cut, size_m: [f64; 2]) -> Result<Mat, DualcamError> {
    let [w, h] = size_px(photo).map(f64::from);
    let aspect = size_m[0] / size_m[1];
    let (mut cw, mut ch) = if w / h > aspect {
        (h * aspect, h)
    } else {
        (w, w / aspect)
    };
    cw *= c.zoom;
    ch *= c.zoom;
    let x = (c.cx * w - cw / 2.0).clamp(0.0, w - cw);
    let y = (c.cy * h - ch / 2.0).clamp(0.0, h - ch);
    let region = crop(photo, &PxRect { x, y, w: cw, h: ch })?;
    let px = size_m.map(|m| (m * TEXELS_PER_M).round().max(2.0) as i32);
    let out = resized(&region, px[0], px[1])?;
    if c.saturation >= 1.0 {
        return Ok(out);
    }
    faded(&out, c.saturation)
}

/// `bgr` with its colours kept in proportion `saturation` (0: grey).
fn faded(bgr: &Mat, saturation: f64) -> Result<Mat, DualcamError> {
    let mut grey = Mat::default();
    opencv::imgproc::cvt_color_def(bgr, &mut grey, opencv::imgproc::COLOR_BGR2GRAY)?;
    let mut grey3 = Mat::default();
    opencv::imgproc::cvt_color_def(&grey, &mut grey3, opencv::imgproc::COLOR_GRAY2BGR)?;
    let mut out = Mat::default();
    let s = saturation.clamp(0.0, 1.0);
    opencv::core::add_weighted_def(bgr, s, &grey3, 1.0 - s, 0.0, &mut out)?;
    Ok(out)
}

/// One object's skin, its photos read from `dir`.
fn skin_of(look: &Look, dir: &Path) -> Result<Skin, HouseholdError> {
    let mut photos: Vec<(&str, Mat)> = Vec::new();
    let mut photo = |name: &'static str| -> Result<Mat, HouseholdError> {
        if let Some((_, m)) = photos.iter().find(|(n, _)| *n == name) {
            return Ok(m.clone());
        }
        let m = read(&dir.join(name)).map_err(PhotoError::from)?;
        photos.push((name, m.clone()));
        Ok(m)
    };
    let picture = |m: &Mat, name: &str| -> Result<Texture, HouseholdError> {
        texture_from_mat(m).map_err(|source| {
            HouseholdError::from(PhotoError::Texture {
                path: dir.join(name),
                source,
            })
        })
    };
    let [sx, sy, sz] = look.size_m;
    let face = |photo: &mut dyn FnMut(&'static str) -> Result<Mat, HouseholdError>,
                c: &Cut,
                size: [f64; 2]|
     -> Result<Texture, HouseholdError> {
        let m = face_picture(&photo(c.photo)?, c, size).map_err(PhotoError::from)?;
        picture(&m, c.photo)
    };
    let mut skin = Skin::none()
        .with(Face::Top, &face(&mut photo, &look.top, [sx, sy])?)
        .with(Face::Bottom, &face(&mut photo, &look.bottom, [sx, sy])?);
    // Counter-clockwise seen from above, as the renderer lays them out.
    let sides = [
        (Face::MinusY, sx),
        (Face::PlusX, sy),
        (Face::PlusY, sx),
        (Face::MinusX, sy),
    ];
    match look.sides {
        Sides::Each(cuts) => {
            for ((f, width), c) in sides.iter().zip(&cuts) {
                skin = skin.with(*f, &face(&mut photo, c, [*width, sz])?);
            }
        }
        Sides::Wrap(c) => {
            let band = face_picture(&photo(c.photo)?, &c, [2.0 * (sx + sy), sz])
                .map_err(PhotoError::from)?;
            // Whole texels each, the boundaries rounded from the running
            // length, so no texel is shown on two sides.
            let mut along_m = 0.0;
            for (f, width) in sides {
                let x0 = (along_m * TEXELS_PER_M).round();
                along_m += width;
                let x1 = (along_m * TEXELS_PER_M).round();
                let part = crop(
                    &band,
                    &PxRect {
                        x: x0,
                        y: 0.0,
                        w: (x1 - x0).max(1.0),
                        h: f64::from(size_px(&band)[1]),
                    },
                )
                .map_err(PhotoError::from)?;
                skin = skin.with(f, &picture(&part, c.photo)?);
            }
        }
    }
    Ok(skin)
}

/// The five objects, their photos read from `dir` (normally
/// [`OPENCV_SAMPLES`]); an error names a missing photo.
pub fn household_objects(dir: &Path) -> Result<Vec<ObjectKind>, HouseholdError> {
    LOOKS
        .iter()
        .map(|look| {
            let photo = dir.join(look.top.photo);
            let texture = texture_from_file(&photo)?;
            Ok(ObjectKind {
                tag: look.tag,
                size_m: look.size_m,
                photo,
                texture: Arc::new(texture),
                skin: skin_of(look, dir)?,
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
        for k in &kinds {
            let [sx, sy, sz] = k.size_m;
            for f in Face::ALL {
                let t = k
                    .skin
                    .face(f)
                    .unwrap_or_else(|| panic!("{} has no picture on {f:?}", k.tag));
                // Cut at the face's proportions, scaled alike on both axes.
                let [w, h] = match f {
                    Face::Top | Face::Bottom => [sx, sy],
                    Face::MinusY | Face::PlusY => [sx, sz],
                    Face::PlusX | Face::MinusX => [sy, sz],
                };
                let (tw, th) = (f64::from(t.width), f64::from(t.height));
                assert!(
                    (tw - w * TEXELS_PER_M).abs() <= 1.0,
                    "{} {f:?}: {tw}",
                    k.tag
                );
                assert!(
                    (th - h * TEXELS_PER_M).abs() <= 1.0,
                    "{} {f:?}: {th}",
                    k.tag
                );
                // A picture, not a flat colour.
                let m = t.mean_rgb();
                let spread = t
                    .rgb
                    .chunks_exact(3)
                    .map(|p| (f64::from(p[1]) - m[1]).abs())
                    .sum::<f64>()
                    / (t.rgb.len() / 3) as f64;
                assert!(spread > 4.0, "{} {f:?} is nearly flat ({spread:.1})", k.tag);
            }
        }
        // The cup and the remote share their dominant hue over all their
        // faces (so does the PDA's yellow chick, nearly); the book's is blue.
        let dominant = |tag: &str| -> usize {
            let k = kinds.iter().find(|k| k.tag == tag).unwrap();
            let mut sum = [0.0f32; homeseek_dualcam::features::HUE_BINS];
            for f in Face::ALL {
                let t = k.skin.face(f).unwrap();
                let bgr = homeseek_dualcam::image::bgr_from_rgb(t.width, t.height, &t.rgb).unwrap();
                let h = homeseek_dualcam::features::hue_histogram(
                    &bgr,
                    homeseek_dualcam::features::RECOGNITION_HUE_MASK,
                )
                .unwrap();
                for (s, v) in sum.iter_mut().zip(h) {
                    *s += v;
                }
            }
            (0..sum.len())
                .max_by(|&a, &b| sum[a].total_cmp(&sum[b]))
                .unwrap()
        };
        // Orange: OpenCV hues 5.6–22.5 of 180 (11–45°), bins 1 to 3.
        let orange = 1..=3;
        let got: Vec<(&str, usize)> = ["cup", "tv_remote", "book"]
            .iter()
            .map(|t| (*t, dominant(t)))
            .collect();
        assert!(
            orange.contains(&got[0].1) && orange.contains(&got[1].1),
            "{got:?}"
        );
        assert!(got[0].1.abs_diff(got[1].1) <= 1, "{got:?}");
        assert!(!orange.contains(&got[2].1), "{got:?}");
        let e = household_objects(Path::new("/nonexistent"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("opencv-doc"), "{e}");
    }
}
