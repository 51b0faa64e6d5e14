//! The simulated home: a home map with objects placed by each class's
//! prior with a seed ([`SimHome`]), cameras that render what they see of it
//! ([`SimCamera`], through the renderer in [`render`]), RFID readers that
//! read the tags in their field ([`SimRfid`]), the agents' simulated backend
//! ([`backend::SimBackend`]), simulated devices on real protocols
//! ([`devices`]: a VISCA PTZ head, an LLRP reader), people ([`people`]) and
//! dual-camera rigs ([`dualcam`]). Two set-ups are planned here for the
//! command line: the demo's desk watched by two calibrated dual-camera
//! nodes ([`desk`]), and `homeseek sim`'s home with its placed objects and
//! its agents, each with an id and a pose ([`fleet`]).
//!
//! Ground truth is used only to render frames and to answer RFID reads: the
//! simulated camera and reader implement `homeseek-vision`'s [`Camera`] and
//! [`RfidReader`] seams, and its `CameraObserver` decides a detection from
//! the pixels alone, exactly as it would through real sensors.

#![warn(missing_docs)]

pub mod backend;
pub mod desk;
pub mod devices;
pub mod dualcam;
pub mod fleet;
pub mod household;
pub mod people;
pub mod photo;
pub mod render;
pub mod scenario;

use std::sync::Arc;

use homeseek_search::agent::Aim;
use homeseek_search::camera::{Frame, View};
use homeseek_search::grid::{Grid, Place};
use homeseek_search::map::{HomeMap, MapError};
use homeseek_search::objects::Catalogue;
use homeseek_search::vec3::{dot, norm, sub};
use homeseek_vision::observe::{Camera, CameraFault, RfidFault, RfidRead, RfidReader};
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use thiserror::Error;

use crate::render::{PlacedObject, Scene, Skin};

/// Why the simulation could not be set up.
#[derive(Debug, Error)]
pub enum SimError {
    /// The map or the catalogue refused.
    #[error(transparent)]
    Map(#[from] MapError),
}

/// Where the simulation put an object.
#[derive(Debug, Clone, PartialEq)]
pub struct Truth {
    /// Its class.
    pub class: String,
    /// The grid cell it lies in.
    pub cell: usize,
    /// Centre of its bottom face, metres.
    pub base_m: [f64; 3],
}

/// A simulated home: the map, what objects look like, the scene and where
/// everything really is.
pub struct SimHome {
    /// The map.
    pub map: HomeMap,
    /// What objects look like.
    pub catalogue: Catalogue,
    /// What the cameras render.
    pub scene: Scene,
    truth: Vec<Truth>,
}

impl SimHome {
    /// An empty home.
    pub fn new(map: HomeMap, catalogue: Catalogue) -> Self {
        let scene = Scene::new(&map);
        Self {
            map,
            catalogue,
            scene,
            truth: Vec::new(),
        }
    }

    /// Places one object of `class` by the map's prior for it, at a random
    /// spot of the drawn cell and turned by a quarter turn or not.
    pub fn place_by_prior(
        &mut self,
        grid: &Grid,
        class: &str,
        rng: &mut Xoshiro256PlusPlus,
    ) -> Result<Truth, SimError> {
        let prior = grid.prior(&self.map, class)?;
        let cell = Grid::sample(&prior, rng.random::<f64>());
        let p = grid.point(cell);
        let jitter = grid.res_m * 0.4;
        let mut base = [
            p[0] + (rng.random::<f64>() - 0.5) * jitter,
            p[1] + (rng.random::<f64>() - 0.5) * jitter,
            p[2],
        ];
        let turned = rng.random::<f64>() < 0.5;
        // Wholly on the piece of furniture it lies on, inside its panels.
        if let Place::On(fi) = grid.place(cell) {
            let f = &self.map.furniture[usize::from(fi)];
            let mut size = self.catalogue.get(class)?.size_m;
            if turned {
                size.swap(0, 1);
            }
            let inset = 0.025;
            for (k, (lo, extent)) in [(f.x_m, f.w_m), (f.y_m, f.d_m)].into_iter().enumerate() {
                let half = size[k] / 2.0 + inset;
                base[k] = if extent > 2.0 * half {
                    base[k].clamp(lo + half, lo + extent - half)
                } else {
                    lo + extent / 2.0
                };
            }
        }
        self.place_at(class, cell, base, turned)
    }

    /// Places one object of `class` at `base_m` (in grid cell `cell`).
    pub fn place_at(
        &mut self,
        class: &str,
        cell: usize,
        base_m: [f64; 3],
        turned: bool,
    ) -> Result<Truth, SimError> {
        let look = self.catalogue.get(class)?.clone();
        let mut size = look.size_m;
        if turned {
            size.swap(0, 1);
        }
        self.scene.place(PlacedObject {
            class: class.into(),
            base_m,
            size_m: size,
            yaw_rad: 0.0,
            rgb: look.rgb,
            skin: Skin::none(),
        });
        let t = Truth {
            class: class.into(),
            cell,
            base_m,
        };
        self.truth.push(t.clone());
        Ok(t)
    }

    /// Where everything is (for scoring runs, never for detecting).
    pub fn truth(&self) -> &[Truth] {
        &self.truth
    }

    /// Takes every object away.
    pub fn clear(&mut self) {
        self.truth.clear();
        self.scene.clear_objects();
    }

    /// Switches one of the map's lights.
    pub fn set_light(&mut self, i: usize, on: bool) -> bool {
        self.scene.set_light(i, on)
    }
}

/// A simulated camera: renders the home's scene.
pub struct SimCamera {
    home: Arc<SimHome>,
    rng: Xoshiro256PlusPlus,
    /// Frame width, px.
    pub width: u32,
    /// Frame height, px.
    pub height: u32,
}

impl SimCamera {
    /// A camera of `width` × `height` px in `home`, with seeded noise.
    pub fn new(home: Arc<SimHome>, width: u32, height: u32, seed: u64) -> Self {
        Self {
            home,
            rng: Xoshiro256PlusPlus::seed_from_u64(seed),
            width,
            height,
        }
    }
}

impl Camera for SimCamera {
    fn grab(&mut self, aim: &Aim) -> Result<Frame, CameraFault> {
        let view = self.view(aim);
        Ok(self.home.scene.render(&view, &mut self.rng))
    }
    fn view(&self, aim: &Aim) -> View {
        View::looking_at(
            aim.eye_m,
            aim.target_m,
            aim.hfov_rad,
            self.width,
            self.height,
        )
    }
}

/// A UHF RFID reader's field (section 5.3.4): range, a directional antenna's
/// beam, and the chance a tag in the field is missed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RfidField {
    /// Read range, metres.
    pub range_m: f64,
    /// Half the antenna's beam width, radians.
    pub half_beam_rad: f64,
    /// Probability of missing a tag in the field in one round.
    pub miss_probability: f64,
}

impl RfidField {
    /// The field as the search's read model (what an agent with this
    /// reader fuses each round with).
    pub fn model(&self) -> homeseek_search::rfid::RfidModel {
        homeseek_search::rfid::RfidModel {
            range_m: self.range_m,
            half_beam_deg: self.half_beam_rad.to_degrees(),
            p_read: (1.0 - self.miss_probability).clamp(0.01, 0.99),
            ..homeseek_search::rfid::RfidModel::default()
        }
    }
}

impl Default for RfidField {
    fn default() -> Self {
        Self {
            range_m: 1.2,
            half_beam_rad: 35f64.to_radians(),
            miss_probability: 0.3,
        }
    }
}

/// A simulated RFID reader: answers each round from where the tags are.
pub struct SimRfid {
    home: Arc<SimHome>,
    field: RfidField,
    rng: Xoshiro256PlusPlus,
}

impl SimRfid {
    /// A reader in `home` with the given field and seed.
    pub fn new(home: Arc<SimHome>, field: RfidField, seed: u64) -> Self {
        Self {
            home,
            field,
            rng: Xoshiro256PlusPlus::seed_from_u64(seed),
        }
    }

    /// One inventory round with the antenna at `at_m` pointing at `toward_m`.
    pub fn round(&mut self, at_m: [f64; 3], toward_m: [f64; 3]) -> Vec<RfidRead> {
        let axis = sub(toward_m, at_m);
        let mut out = Vec::new();
        for t in &self.home.truth {
            let Ok(look) = self.home.catalogue.get(&t.class) else {
                continue;
            };
            let d = sub(t.base_m, at_m);
            let range = norm(d);
            if range > self.field.range_m || range < 1e-9 {
                continue;
            }
            let cos = dot(d, axis) / (range * norm(axis).max(1e-9));
            if cos < self.field.half_beam_rad.cos()
                || self.rng.random::<f64>() < self.field.miss_probability
            {
                continue;
            }
            out.push(RfidRead {
                epc: look.epc.clone(),
                rssi_dbm: (-40.0 - 20.0 * range.max(0.1).log10() * 2.0) as i8,
            });
        }
        out
    }
}

impl RfidReader for SimRfid {
    fn round(&mut self, at_m: [f64; 3], toward_m: [f64; 3]) -> Result<Vec<RfidRead>, RfidFault> {
        Ok(SimRfid::round(self, at_m, toward_m))
    }
}
