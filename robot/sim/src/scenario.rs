//! A simulated dual-camera node playing a scenario file: a room, a rig
//! and what happens when (objects put down and taken away, lights
//! switched, people walking through, camera outages), delivered to a node
//! through [`NodeSource`] as a real camera's frames would be.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use crate::render::{PlacedObject, Scene, Skin, Texture};
use homeseek_dualcam::image::bgr_from_rgb;
use homeseek_dualcam::node_source::NodeSource;
use homeseek_dualcam::source::{Frame, SourceError, SourceStats};
use homeseek_dualcam::DualcamError;
use homeseek_search::map::HomeMap;
use homeseek_search::objects::Catalogue;
use opencv::core::Mat;
use serde::Deserialize;
use thiserror::Error;

use crate::dualcam::{truth_box, DualCamRig, SimRoom};
use crate::household::{CALIBRATION_SHEET, OPENCV_SAMPLES};
use crate::people::Walker;
use crate::photo::{texture_from_file, PhotoError};

/// A simulated scenario: a room, a rig and what happens when.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// The home map, relative to the scenario file.
    pub map: PathBuf,
    /// The object catalogue, relative to the scenario file.
    pub catalogue: PathBuf,
    /// Noise seed.
    #[serde(default = "one")]
    pub seed: u64,
    /// Low-power sampling interval, s.
    #[serde(default = "two")]
    pub sampling_s: f64,
    /// How long it runs, s of simulated time.
    pub duration_s: f64,
    /// Simulated seconds per real second (0: as fast as possible).
    #[serde(default)]
    pub speedup: f64,
    /// The camera.
    pub rig: RigSpec,
    /// Objects put down.
    #[serde(default, rename = "put")]
    pub puts: Vec<PutSpec>,
    /// Objects taken away.
    #[serde(default, rename = "take")]
    pub takes: Vec<TakeSpec>,
    /// Lights switched.
    #[serde(default, rename = "light")]
    pub lights: Vec<LightSpec>,
    /// People walking through.
    #[serde(default, rename = "walk")]
    pub walks: Vec<WalkSpec>,
    /// Times the camera stops delivering (unplugged, crashed).
    #[serde(default, rename = "outage")]
    pub outages: Vec<OutageSpec>,
}

/// A time the simulated camera delivers nothing.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutageSpec {
    /// When it stops, s.
    pub at_s: f64,
    /// For how long, s.
    pub for_s: f64,
}

fn one() -> u64 {
    1
}
fn two() -> f64 {
    2.0
}

/// The rig of a scenario.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RigSpec {
    /// Camera position, metres.
    pub eye_m: [f64; 3],
    /// Where it looks, metres.
    pub target_m: [f64; 3],
    /// High-power horizontal field of view, degrees.
    pub hfov_deg: f64,
}

/// An object put down.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PutSpec {
    /// When, s.
    pub at_s: f64,
    /// Its class (from the catalogue).
    pub class: String,
    /// Centre of its bottom face, metres.
    pub base_m: [f64; 3],
    /// Turn about the vertical, degrees.
    #[serde(default)]
    pub yaw_deg: f64,
    /// A photo for its top face, relative to the scenario file.
    #[serde(default)]
    pub texture: Option<PathBuf>,
}

/// An object taken away: the earliest one of `class` still in the room.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TakeSpec {
    /// When, s.
    pub at_s: f64,
    /// Its class.
    pub class: String,
}

/// A light switched.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LightSpec {
    /// When, s.
    pub at_s: f64,
    /// Which light of the map (from 0).
    pub index: usize,
    /// On or off.
    pub on: bool,
}

/// A person walking through.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WalkSpec {
    /// When they enter, s.
    pub start_s: f64,
    /// Their path, metres.
    pub waypoints_m: Vec<[f64; 2]>,
    /// Pause at this waypoint...
    #[serde(default)]
    pub pause_at: Option<usize>,
    /// ... for this long, s.
    #[serde(default)]
    pub pause_s: f64,
}

/// Why a scenario was refused.
#[derive(Debug, thiserror::Error)]
#[error("scenario {what}: {detail}")]
pub struct ScenarioError {
    what: String,
    detail: String,
}

impl Scenario {
    /// Parses a scenario file's text.
    pub fn parse(text: &str, what: &str) -> Result<Self, ScenarioError> {
        toml::from_str(text).map_err(|e| ScenarioError {
            what: what.into(),
            detail: e.to_string(),
        })
    }

    /// Reads a scenario file, or a shipped scenario by name (`desk-1`; see
    /// `homeseek_assets`); a file's paths are taken relative to it, a
    /// shipped one's map and catalogue are the shipped ones they name.
    pub fn load(path: &Path) -> Result<Self, ScenarioError> {
        let asset_error = |e: homeseek_assets::AssetError| ScenarioError {
            what: path.display().to_string(),
            detail: e.to_string(),
        };
        let a =
            homeseek_assets::read(homeseek_assets::Kind::Scenarios, path).map_err(asset_error)?;
        let mut s = Self::parse(a.text().map_err(asset_error)?, &a.origin)?;
        let Some(base) = a
            .path
            .as_deref()
            .map(|p| p.parent().unwrap_or(Path::new(".")))
        else {
            return Ok(s);
        };
        s.map = base.join(&s.map);
        s.catalogue = base.join(&s.catalogue);
        for p in &mut s.puts {
            if let Some(t) = &mut p.texture {
                *t = base.join(&*t);
            }
        }
        Ok(s)
    }
}

#[derive(Debug, Clone)]
enum Happening {
    Put(Box<PlacedObject>),
    Take(String),
    Light(usize, bool),
}

/// A simulated dual-camera node playing a scenario.
pub struct SimNode {
    room: SimRoom,
    rig: DualCamRig,
    timeline: Vec<(f64, Happening)>,
    next: usize,
    in_room: Vec<(u64, String)>,
    t_s: f64,
    sampling_s: f64,
    duration_s: f64,
    speedup: f64,
    start_ns: u64,
    started: Option<Instant>,
    frames: u64,
    name: String,
    outages: Vec<(f64, f64)>,
    failures: u64,
    map: HomeMap,
}

impl std::fmt::Debug for SimNode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.name)
    }
}

/// Why a simulated node could not calibrate itself.
#[derive(Debug, Error)]
pub enum CalibrationError {
    /// The calibration sheet's photo did not make a texture.
    #[error(transparent)]
    Sheet(#[from] PhotoError),
    /// The pair of images could not be rendered.
    #[error(transparent)]
    Render(#[from] SourceError),
    /// The low-to-high mapping could not be fitted.
    #[error(transparent)]
    Fit(#[from] DualcamError),
}

impl SimNode {
    /// Builds the node from a scenario. `now_ns` is when it starts: the
    /// scenario's time runs up to it (its frames are stamped as the recent
    /// past, never the future, however fast it is played).
    pub fn new(name: &str, s: &Scenario, now_ns: u64) -> Result<Self, ScenarioError> {
        let err = |detail: String| ScenarioError {
            what: name.into(),
            detail,
        };
        for (field, v) in [("sampling_s", s.sampling_s), ("duration_s", s.duration_s)] {
            if !(v.is_finite() && v > 0.0) {
                return Err(err(format!("{field} {v} must be > 0")));
            }
        }
        if !(s.speedup.is_finite() && s.speedup >= 0.0) {
            return Err(err(format!("speedup {} must be ≥ 0", s.speedup)));
        }
        let map = HomeMap::load(&s.map).map_err(|e| err(e.to_string()))?;
        let catalogue = Catalogue::load(&s.catalogue).map_err(|e| err(e.to_string()))?;
        let r = &s.rig;
        if !(r.eye_m.iter().chain(&r.target_m).all(|v| v.is_finite())
            && r.hfov_deg > 1.0
            && r.hfov_deg < 170.0)
        {
            return Err(err(
                "rig: eye_m and target_m must be finite, hfov_deg in 1..170".into(),
            ));
        }
        let rig = DualCamRig::new(name, r.eye_m, r.target_m, r.hfov_deg.to_radians());
        let mut timeline = Vec::new();
        for (i, p) in s.puts.iter().enumerate() {
            let look = catalogue
                .get(&p.class)
                .map_err(|e| err(format!("put[{i}]: {e}")))?;
            if !(p.at_s.is_finite()
                && p.base_m.iter().all(|v| v.is_finite())
                && p.yaw_deg.is_finite())
            {
                return Err(err(format!(
                    "put[{i}]: at_s, base_m and yaw_deg must be finite"
                )));
            }
            let skin = match &p.texture {
                Some(path) => {
                    Skin::top(&texture_from_file(path).map_err(|e| err(format!("put[{i}]: {e}")))?)
                }
                None => Skin::none(),
            };
            timeline.push((
                p.at_s,
                Happening::Put(Box::new(PlacedObject {
                    class: p.class.clone(),
                    base_m: p.base_m,
                    size_m: look.size_m,
                    yaw_rad: p.yaw_deg.to_radians(),
                    rgb: look.rgb,
                    skin,
                })),
            ));
        }
        for (i, t) in s.takes.iter().enumerate() {
            catalogue
                .get(&t.class)
                .map_err(|e| err(format!("take[{i}]: {e}")))?;
            timeline.push((t.at_s, Happening::Take(t.class.clone())));
        }
        for (i, l) in s.lights.iter().enumerate() {
            if l.index >= map.lights.len() {
                return Err(err(format!(
                    "light[{i}]: the map has {} lights",
                    map.lights.len()
                )));
            }
            timeline.push((l.at_s, Happening::Light(l.index, l.on)));
        }
        timeline.sort_by(|a, b| a.0.total_cmp(&b.0));
        let mut outages = Vec::new();
        for (i, o) in s.outages.iter().enumerate() {
            if !(o.at_s.is_finite() && o.for_s.is_finite() && o.for_s > 0.0) {
                return Err(err(format!(
                    "outage[{i}]: at_s must be finite and for_s > 0"
                )));
            }
            outages.push((o.at_s, o.at_s + o.for_s));
        }
        let mut room = SimRoom::new(Scene::new(&map), s.seed);
        let map = map.clone();
        for (i, w) in s.walks.iter().enumerate() {
            let mut walker = Walker::new(w.waypoints_m.clone(), s.seed.wrapping_add(i as u64))
                .and_then(|w2| w2.with_start(w.start_s))
                .map_err(|e| err(format!("walk[{i}]: {e}")))?;
            if let Some(at) = w.pause_at {
                walker = walker
                    .with_pause(at, w.pause_s)
                    .map_err(|e| err(format!("walk[{i}]: {e}")))?;
            }
            room.walk(walker);
        }
        Ok(Self {
            room,
            rig,
            timeline,
            next: 0,
            in_room: Vec::new(),
            t_s: 0.0,
            sampling_s: s.sampling_s,
            duration_s: s.duration_s,
            speedup: s.speedup,
            start_ns: now_ns.saturating_sub((s.duration_s * 1e9) as u64),
            started: None,
            frames: 0,
            name: format!("simulated {name}"),
            outages,
            failures: 0,
            map,
        })
    }

    /// The rig.
    pub fn rig(&self) -> &DualCamRig {
        &self.rig
    }

    /// A simultaneous pair of images of the room as it is before anything
    /// happens (nobody about), with a calibration sheet showing `poster`
    /// laid where the camera looks (a plain room gives SIFT nothing to
    /// match; an installer lays a printed sheet), (low, high) as BGR.
    pub fn calibration_pair(
        &mut self,
        poster: std::sync::Arc<Texture>,
    ) -> Result<(Mat, Mat), SourceError> {
        let mut room = self.room.clone();
        for (id, _) in &self.in_room {
            room.take(*id);
        }
        room.put(PlacedObject {
            class: "calibration-sheet".into(),
            base_m: self.rig.target_m,
            size_m: [0.9, 0.6, 0.003],
            yaw_rad: 0.0,
            rgb: [200, 200, 200],
            skin: Skin::top(&poster),
        });
        // Before the first walker enters.
        let t = -1.0;
        let low = self.to_frame(room.render_view(&self.rig.low_view(), t))?;
        let high = self.to_frame(room.render_view(&self.rig.high_view(), t))?;
        Ok((low.bgr, high.bgr))
    }

    /// [`SimNode::deployment_calibration`] with the sheet printed from
    /// Debian's `opencv-doc` sample [`CALIBRATION_SHEET`].
    pub fn calibrate_with_sample_sheet(
        &mut self,
    ) -> Result<homeseek_dualcam::calib::Calibration, CalibrationError> {
        let photo = Path::new(OPENCV_SAMPLES).join(CALIBRATION_SHEET);
        let poster = std::sync::Arc::new(texture_from_file(&photo)?);
        self.deployment_calibration(poster)
    }

    /// Calibrates the node as an installer would at deployment: the
    /// low-to-high mapping fitted (SIFT + RANSAC) from a simultaneous pair
    /// of images with a printed sheet (`poster`) laid where the camera
    /// looks, and a plane for every furniture top and for the floor, from
    /// their corners marked in the high-power image (tops first: a region
    /// over a table top lies on it, not on the floor behind).
    pub fn deployment_calibration(
        &mut self,
        poster: std::sync::Arc<Texture>,
    ) -> Result<homeseek_dualcam::calib::Calibration, CalibrationError> {
        use homeseek_dualcam::plane::{Mark, Plane, PlanePoints};
        let (low, high) = self.calibration_pair(poster)?;
        let mut sift =
            homeseek_dualcam::features::Sift::new(homeseek_dualcam::features::SiftParams {
                max_features: 0,
                ..Default::default()
            })?;
        let (affine, fit) = homeseek_dualcam::calib::fit_affine(&low, &high, &mut sift)?;
        let view = self.rig.high_view();
        let (w, h) = (
            f64::from(self.rig.high_px[0]),
            f64::from(self.rig.high_px[1]),
        );
        let mut planes = Vec::new();
        let mut surfaces: Vec<(String, f64, [f64; 4])> = self
            .map
            .furniture
            .iter()
            .map(|f| (f.name.clone(), f.height_m, [f.x_m, f.y_m, f.w_m, f.d_m]))
            .collect();
        let room = &self.map.room;
        surfaces.push(("floor".into(), 0.0, [0.0, 0.0, room.width_m, room.depth_m]));
        for (name, z, [x, y, dx, dy]) in surfaces {
            let marks: Vec<Mark> = [(x, y), (x + dx, y), (x + dx, y + dy), (x, y + dy)]
                .into_iter()
                .filter_map(|(px, py)| {
                    let (u, v) = view.project([px, py, z])?;
                    ((-w..2.0 * w).contains(&u) && (-h..2.0 * h).contains(&v)).then_some(Mark {
                        image_px: [u, v],
                        home_m: [px, py],
                    })
                })
                .collect();
            if marks.len() == 4 {
                if let Ok(p) = Plane::fit(PlanePoints {
                    name,
                    z_m: z,
                    marks,
                }) {
                    planes.push(p);
                }
            }
        }
        Ok(homeseek_dualcam::calib::Calibration {
            low_px: self.rig.low_px,
            high_px: self.rig.high_px,
            affine,
            fit: Some(fit),
            planes,
        })
    }

    /// Where the objects in the room fall in the high-power image now, px.
    pub fn truth_high(&self) -> Vec<(String, [f64; 4])> {
        let v = self.rig.high_view();
        self.room
            .objects()
            .iter()
            .filter_map(|(_, o)| truth_box(&v, o).map(|b| (o.class.clone(), b)))
            .collect()
    }

    fn advance_to(&mut self, t_s: f64) {
        while self.next < self.timeline.len() && self.timeline[self.next].0 <= t_s {
            match self.timeline[self.next].1.clone() {
                Happening::Put(o) => {
                    let class = o.class.clone();
                    let id = self.room.put(*o);
                    self.in_room.push((id, class));
                }
                Happening::Take(class) => {
                    if let Some(pos) = self.in_room.iter().position(|(_, c)| *c == class) {
                        let (id, _) = self.in_room.remove(pos);
                        self.room.take(id);
                    }
                }
                Happening::Light(i, on) => {
                    self.room.set_light(i, on);
                }
            }
            self.next += 1;
        }
    }

    fn stamp(&self) -> u64 {
        self.start_ns + (self.t_s * 1e9) as u64
    }

    fn to_frame(&self, f: homeseek_search::camera::Frame) -> Result<Frame, SourceError> {
        let bgr = bgr_from_rgb(f.width, f.height, &f.rgb)
            .map_err(|e| SourceError::Spec(e.to_string()))?;
        Ok(Frame {
            bgr,
            stamp_ns: self.stamp(),
        })
    }
}

impl NodeSource for SimNode {
    fn next_low(&mut self) -> Result<Option<Frame>, SourceError> {
        let started = *self.started.get_or_insert_with(Instant::now);
        if self.frames > 0 {
            self.t_s += self.sampling_s;
        }
        if self.t_s > self.duration_s {
            return Ok(None);
        }
        if self.speedup > 0.0 {
            let due = started + Duration::from_secs_f64(self.t_s / self.speedup);
            let now = Instant::now();
            if due > now {
                std::thread::sleep(due - now);
            }
        }
        self.advance_to(self.t_s);
        if self
            .outages
            .iter()
            .any(|(a, b)| (*a..*b).contains(&self.t_s))
        {
            // Time goes on while the camera is away.
            self.frames += 1;
            self.failures += 1;
            return Err(SourceError::Lost(self.name.clone()));
        }
        self.frames += 1;
        let view = self.rig.low_view();
        let f = self.room.render_view(&view, self.t_s);
        self.to_frame(f).map(Some)
    }

    fn capture_high(&mut self) -> Result<Frame, SourceError> {
        let view = self.rig.high_view();
        let f = self.room.render_view(&view, self.t_s);
        self.to_frame(f)
    }

    fn reopen(&mut self) -> Result<(), SourceError> {
        Ok(())
    }

    fn stats(&self) -> SourceStats {
        SourceStats {
            frames: self.frames - self.failures,
            corrupt: self.failures,
            resized: 0,
            opens: 1,
        }
    }

    fn describe(&self) -> String {
        self.name.clone()
    }

    fn is_live(&self) -> bool {
        // A scenario with outages plays a camera that can fail and return.
        !self.outages.is_empty()
    }
}
