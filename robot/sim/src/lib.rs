//! The simulated home (issue 3, section 1): a home map with objects placed
//! by each class's prior with a seed, cameras that render what they see of
//! it, and RFID readers that read the tags in their field; and the camera
//! observer that OBSERVEs and LOCALIZEs through those sensors exactly as it
//! would through real ones.
//!
//! Ground truth is used only to render frames ([`SimCamera`]) and to answer
//! RFID reads ([`SimRfid`]). [`CameraObserver`] decides a detection from the
//! pixels alone (`homeseek-vision`), confirms it with a second look, and
//! localises it from the image: the depth image (the robot's range sensor)
//! or the known height of the surface the camera's ray meets.

#![warn(missing_docs)]

pub mod dualcam;
pub mod people;

use std::sync::Arc;

use homeseek_search::agent::{Aim, SearchAgent};
use homeseek_search::grid::{Grid, Place};
use homeseek_search::localize::{along_ray, ray_to_surface};
use homeseek_search::map::{HomeMap, MapError};
use homeseek_search::objects::{Appearance, Catalogue};
use homeseek_search::render::{Frame, PlacedObject, Scene, View};
use homeseek_search::trial::{Look, Observer, Rng};
use homeseek_vision::{
    ColourModel, Detection, Detector, DetectorParams, Image, VisionError, CAMSHIFT_HUE_MASK,
};
use thiserror::Error;

/// Why the simulation could not be set up.
#[derive(Debug, Error)]
pub enum SimError {
    /// The map or the catalogue refused.
    #[error(transparent)]
    Map(#[from] MapError),
    /// The vision pipeline refused.
    #[error(transparent)]
    Vision(#[from] VisionError),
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
        rng: &mut Rng,
    ) -> Result<Truth, SimError> {
        let prior = grid.prior(&self.map, class)?;
        let cell = Grid::sample(&prior, rng.unit());
        let p = grid.point(cell);
        let jitter = grid.res_m * 0.4;
        let mut base = [
            p[0] + (rng.unit() - 0.5) * jitter,
            p[1] + (rng.unit() - 0.5) * jitter,
            p[2],
        ];
        let turned = rng.unit() < 0.5;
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
            texture: None,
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

/// A camera that can be aimed and grabs frames.
pub trait Camera {
    /// Aims (pan, tilt, zoom, or turns the robot's head) and grabs a frame.
    fn grab(&mut self, aim: &Aim) -> Frame;
    /// The view a frame of `aim` was taken with (pixel to ray).
    fn view(&self, aim: &Aim) -> View;
}

/// A simulated camera: renders the home's scene.
pub struct SimCamera {
    home: Arc<SimHome>,
    rng: Rng,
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
            rng: Rng::new(seed),
            width,
            height,
        }
    }
}

impl Camera for SimCamera {
    fn grab(&mut self, aim: &Aim) -> Frame {
        let view = self.view(aim);
        self.home.scene.render(&view, &mut self.rng)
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

impl Default for RfidField {
    fn default() -> Self {
        Self {
            range_m: 1.2,
            half_beam_rad: 35f64.to_radians(),
            miss_probability: 0.3,
        }
    }
}

/// One tag read.
#[derive(Debug, Clone, PartialEq)]
pub struct SimRead {
    /// The EPC, 24 hex digits.
    pub epc: String,
    /// Signal strength, dBm (falls with range).
    pub rssi_dbm: i8,
}

/// A simulated RFID reader: answers each round from where the tags are.
pub struct SimRfid {
    home: Arc<SimHome>,
    field: RfidField,
    rng: Rng,
}

impl SimRfid {
    /// A reader in `home` with the given field and seed.
    pub fn new(home: Arc<SimHome>, field: RfidField, seed: u64) -> Self {
        Self {
            home,
            field,
            rng: Rng::new(seed),
        }
    }

    /// One inventory round with the antenna at `at_m` pointing at `toward_m`.
    pub fn round(&mut self, at_m: [f64; 3], toward_m: [f64; 3]) -> Vec<SimRead> {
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
            if cos < self.field.half_beam_rad.cos() || self.rng.unit() < self.field.miss_probability
            {
                continue;
            }
            out.push(SimRead {
                epc: look.epc.clone(),
                rssi_dbm: (-40.0 - 20.0 * range.max(0.1).log10() * 2.0) as i8,
            });
        }
        out
    }
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}

/// One RFID inventory round with the antenna at a point, pointing at another.
pub type RfidRound = Box<dyn FnMut([f64; 3], [f64; 3]) -> Vec<SimRead> + Send + 'static>;

/// Heights closer than this are taken in by one frame of a tilting head, metres.
const TILT_BAND_M: f64 = 0.3;

/// The evidence of a detection: the frame, where in it, and where in the home.
#[derive(Debug, Clone)]
pub struct Evidence {
    /// The frame of the confirming look.
    pub frame: Frame,
    /// The detection in it.
    pub detection: Detection,
    /// The camera pose it was taken from.
    pub aim: Aim,
    /// The localised position, metres.
    pub position_m: [f64; 3],
}

/// How a camera localises what it detects.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Ranging {
    /// From the depth image (the robot's range sensor).
    Depth,
    /// The camera's ray meeting the known surface height (one PTZ camera).
    Surface,
}

/// OBSERVE and LOCALIZE through a camera (and optionally an RFID reader):
/// colour detection with CamShift, a confirming second look, and the
/// position from the image.
pub struct CameraObserver<C: Camera> {
    camera: C,
    detector: Detector,
    map: HomeMap,
    ranging: Ranging,
    /// Half the target's height: the detected point's lift above its surface.
    lift_m: f64,
    /// Field of view of the confirming look, metres across at the target.
    confirm_width_m: f64,
    /// Two looks agree when their positions are this close, metres.
    agree_m: f64,
    rfid: Option<(RfidRound, String)>,
    /// The grid the planner's fields index (for the heights a look spans).
    grid: Option<Grid>,
    /// The last confirmed detection.
    pub evidence: Option<Evidence>,
    /// The first look's detection, until it is confirmed or refuted.
    first: Option<Detection>,
    /// Looks taken and detections made (for reports).
    pub counts: ObserveCounts,
}

/// What the observer has done.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ObserveCounts {
    /// Frames grabbed.
    pub frames: u64,
    /// First looks that detected something.
    pub detections: u64,
    /// Second looks that confirmed.
    pub confirmed: u64,
    /// RFID reads of the target.
    pub rfid_hits: u64,
}

impl<C: Camera> CameraObserver<C> {
    /// An observer for a target that looks like `target` (its colour model
    /// and height), through `camera`, localising by `ranging` in `map`.
    pub fn new(
        camera: C,
        target: &Appearance,
        map: HomeMap,
        ranging: Ranging,
    ) -> Result<Self, SimError> {
        let model = ColourModel::from_colour(target.rgb, CAMSHIFT_HUE_MASK)?;
        Ok(Self {
            camera,
            detector: Detector::new(model, DetectorParams::default()),
            map,
            ranging,
            lift_m: target.size_m[2] / 2.0,
            confirm_width_m: 0.6,
            agree_m: 0.3,
            rfid: None,
            grid: None,
            evidence: None,
            first: None,
            counts: ObserveCounts::default(),
        })
    }

    /// Gives the grid the planner's fields index, so that a robot's look
    /// tilts over every height its field spans.
    pub fn with_grid(mut self, grid: Grid) -> Self {
        self.grid = Some(grid);
        self
    }

    /// Adds an RFID reader: `read(at, toward)` runs one round; a read of
    /// `epc` counts as a detection that the camera must then confirm.
    pub fn with_rfid(
        mut self,
        read: impl FnMut([f64; 3], [f64; 3]) -> Vec<SimRead> + Send + 'static,
        epc: String,
    ) -> Self {
        self.rfid = Some((Box::new(read), epc));
        self
    }

    fn localise(&self, aim: &Aim, frame: &Frame, d: &Detection) -> Option<[f64; 3]> {
        let view = self.camera.view(aim);
        let ray = view.ray(d.centre_px.0, d.centre_px.1);
        match self.ranging {
            Ranging::Depth => {
                let (u, v) = (d.centre_px.0 as u32, d.centre_px.1 as u32);
                let range = frame
                    .depth_m
                    .get((v.min(frame.height - 1) * frame.width + u.min(frame.width - 1)) as usize)
                    .copied()
                    .map(f64::from)?;
                along_ray(aim.eye_m, ray, range)
            }
            Ranging::Surface => ray_to_surface(&self.map, aim.eye_m, ray, self.lift_m),
        }
    }

    fn detect(&mut self, aim: &Aim) -> Option<(Frame, Detection, [f64; 3])> {
        let frame = self.camera.grab(aim);
        self.counts.frames += 1;
        let image = Image {
            width: frame.width,
            height: frame.height,
            rgb: &frame.rgb,
        };
        let d = self.detector.detect(image).ok()??;
        let p = self.localise(aim, &frame, &d)?;
        Some((frame, d, p))
    }
}

impl<C: Camera> Observer for CameraObserver<C> {
    fn look(
        &mut self,
        agent: &dyn SearchAgent,
        _: usize,
        point_m: [f64; 3],
        field: &[(usize, f64)],
    ) -> Look {
        // A camera from above takes in the field in one frame; the robot's
        // head tilts over the heights the field spans (floor, shelf levels).
        let mut heights = vec![point_m[2]];
        if self.ranging == Ranging::Depth {
            if let Some(grid) = &self.grid {
                let mut zs: Vec<f64> = field.iter().map(|(k, _)| grid.point(*k)[2]).collect();
                zs.sort_by(f64::total_cmp);
                heights.clear();
                for z in zs {
                    if heights.last().is_none_or(|h| z - h > TILT_BAND_M) {
                        heights.push(z);
                    }
                }
            }
        }
        let mut aim = agent.aim(point_m);
        for h in heights {
            aim = agent.aim([point_m[0], point_m[1], h]);
            if let Some((_, d, p)) = self.detect(&aim) {
                self.counts.detections += 1;
                self.first = Some(d);
                return Look::Detected {
                    position_m: Some(p),
                };
            }
        }
        if let Some((read, epc)) = self.rfid.as_mut() {
            if read(aim.eye_m, point_m)
                .iter()
                .any(|r| r.epc.eq_ignore_ascii_case(epc))
            {
                self.counts.rfid_hits += 1;
                return Look::Detected { position_m: None };
            }
        }
        Look::Miss
    }

    fn confirm(&mut self, agent: &dyn SearchAgent, _: usize, at_m: [f64; 3]) -> Option<[f64; 3]> {
        // The second look centres on the detection, zoomed in where the
        // camera can (a PTZ head narrows its view; the robot's stays).
        let mut aim = agent.aim(at_m);
        let dist = norm(sub(at_m, aim.eye_m)).max(0.1);
        let tight = 2.0 * (self.confirm_width_m / 2.0 / dist).atan();
        if self.ranging == Ranging::Surface {
            aim.hfov_rad = aim.hfov_rad.min(tight).max(3f64.to_radians());
        }
        let first = self.first.take();
        let (frame, d, p) = self.detect(&aim)?;
        if first.is_some() && norm(sub(p, at_m)) > self.agree_m {
            return None;
        }
        self.counts.confirmed += 1;
        self.evidence = Some(Evidence {
            frame,
            detection: d,
            aim,
            position_m: p,
        });
        Some(p)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use homeseek_search::agent::{AgentSpec, PtzAgent, RobotAgent};
    use homeseek_search::planner::Strategy;
    use homeseek_search::trial::{Outcome, Search};
    use std::path::Path;

    fn deploy(rel: &str) -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../deploy")
            .join(rel)
    }

    fn home(map: &str) -> SimHome {
        SimHome::new(
            HomeMap::load(&deploy(&format!("maps/{map}"))).unwrap(),
            Catalogue::load(&deploy("objects/catalogue.toml")).unwrap(),
        )
    }

    #[test]
    fn a_robot_finds_the_book_by_colour_and_localises_it() {
        let h0 = home("lpr-1.toml");
        let grid = Grid::new(&h0.map, 0.1).unwrap();
        let AgentSpec::Robot(spec) = AgentSpec::load(&deploy("agents/robot-ubot5.toml")).unwrap()
        else {
            panic!()
        };
        let lights = vec![true; h0.map.lights.len()];
        let mut found = 0;
        for seed in 0..4u64 {
            let mut h = home("lpr-1.toml");
            let mut rng = Rng::new(seed);
            let mut robot =
                RobotAgent::new(spec.clone(), &h.map, &grid, &lights, 6.0, 3.0).unwrap();
            // A book the robot can see (not on a top shelf).
            let truth = loop {
                h.clear();
                let t = h.place_by_prior(&grid, "book", &mut rng).unwrap();
                if robot.visibility()[t.cell] {
                    break t;
                }
            };
            let look = h.catalogue.get("book").unwrap().clone();
            let map = h.map.clone();
            let prior = grid.prior(&map, "book").unwrap();
            let camera = SimCamera::new(Arc::new(h), 160, 120, seed);
            let mut obs = CameraObserver::new(camera, &look, map, Ranging::Depth)
                .unwrap()
                .with_grid(grid.clone());
            let r = Search::new(&grid, &prior, &robot, Strategy::S2_PAPER, 3000.0, 1e-3)
                .run_to_end(&mut robot, &mut obs);
            if r.outcome == Outcome::Found {
                let p = r.found_at_m.unwrap();
                let err = norm(sub(p, truth.base_m));
                assert!(err < 0.3, "localised {p:?}, truth {:?}", truth.base_m);
                let ev = obs.evidence.as_ref().unwrap();
                assert!(ev.detection.area_px >= 12);
                found += 1;
            }
        }
        assert!(found >= 3, "found {found} of 4");
    }

    #[test]
    fn nothing_is_found_in_an_empty_home_and_nothing_is_claimed() {
        let h = home("flat-2room.toml");
        let grid = Grid::new(&h.map, 0.1).unwrap();
        let AgentSpec::Ptz(spec) = AgentSpec::load(&deploy("agents/ptz-evi-d100.toml")).unwrap()
        else {
            panic!()
        };
        let lights = vec![true; h.map.lights.len()];
        let mut ptz = PtzAgent::new(spec, &h.map.camera_mounts[0], &h.map, &grid, &lights);
        let prior = grid.prior(&h.map, "book").unwrap();
        let look = h.catalogue.get("book").unwrap().clone();
        let map = h.map.clone();
        let camera = SimCamera::new(Arc::new(h), 160, 120, 5);
        let mut obs = CameraObserver::new(camera, &look, map, Ranging::Surface).unwrap();
        let r = Search::new(&grid, &prior, &ptz, Strategy::S2_PAPER, 600.0, 0.05)
            .run_to_end(&mut ptz, &mut obs);
        assert_ne!(r.outcome, Outcome::Found);
        assert_eq!(obs.counts.confirmed, 0);
        assert!(obs.counts.frames > 5);
    }

    #[test]
    fn a_ptz_camera_finds_a_book_on_a_desk_it_sees() {
        let mut h = home("flat-2room.toml");
        let grid = Grid::new(&h.map, 0.05).unwrap();
        let AgentSpec::Ptz(spec) = AgentSpec::load(&deploy("agents/ptz-evi-d100.toml")).unwrap()
        else {
            panic!()
        };
        let lights = vec![true; h.map.lights.len()];
        let mut ptz = PtzAgent::new(spec, &h.map.camera_mounts[0], &h.map, &grid, &lights);
        let prior = grid.prior(&h.map, "book").unwrap();
        // The most likely cell the camera can see.
        let cell = (0..grid.len())
            .filter(|i| ptz.visibility()[*i])
            .max_by(|a, b| prior[*a].total_cmp(&prior[*b]))
            .unwrap();
        let base = grid.point(cell);
        let truth = h.place_at("book", cell, base, false).unwrap();
        let look = h.catalogue.get("book").unwrap().clone();
        let map = h.map.clone();
        let camera = SimCamera::new(Arc::new(h), 320, 240, 1);
        let mut obs = CameraObserver::new(camera, &look, map, Ranging::Surface).unwrap();
        let r = Search::new(&grid, &prior, &ptz, Strategy::S2_PAPER, 3000.0, 1e-3)
            .run_to_end(&mut ptz, &mut obs);
        assert_eq!(r.outcome, Outcome::Found, "{:?}", obs.counts);
        let p = r.found_at_m.unwrap();
        assert!(
            norm(sub(p, truth.base_m)) < 0.3,
            "{p:?} vs {:?}",
            truth.base_m
        );
    }

    #[test]
    fn rfid_reads_only_tags_in_its_beam() {
        let mut h = home("flat-2room.toml");
        let grid = Grid::new(&h.map, 0.1).unwrap();
        let t = h.place_at("keys", 0, [1.0, 1.0, 0.0], false).unwrap();
        let field = RfidField {
            miss_probability: 0.0,
            ..RfidField::default()
        };
        let epc = h.catalogue.get("keys").unwrap().epc.clone();
        let mut r = SimRfid::new(Arc::new(h), field, 1);
        assert_eq!(r.round([1.5, 1.0, 0.3], [1.0, 1.0, 0.0])[0].epc, epc);
        // Pointing away, or out of range: nothing.
        assert!(r.round([1.5, 1.0, 0.3], [3.0, 1.0, 0.0]).is_empty());
        assert!(r.round([4.0, 1.0, 0.3], [1.0, 1.0, 0.0]).is_empty());
        let _ = (grid, t);
    }
}
