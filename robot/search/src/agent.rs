//! The two kinds of search agent as action models (section 5.2): a PTZ
//! camera on a fixed mount, and a mobile robot driven by harmonic-function
//! navigation. Their parameters come from one documented file per kind in
//! `deploy/agents/`, with realistic limits enforced on load; where an agent
//! stands is its [`Pose`].

use std::f64::consts::PI;
use std::path::Path;

use serde::Deserialize;
use thiserror::Error;

use crate::grid::Grid;
use crate::look::{Scene, Viewpoint};
use crate::map::{CameraMount, HomeMap};
use crate::nav::{Harmonic, NavGrid};
use crate::planner::ActionModel;
use crate::planner::Candidate;
use crate::ptz::{MountPose, PtzGeometry, ZoomTable};
use crate::sensor::DetectionModel;

/// Fastest robot accepted, m/s.
pub const MAX_SPEED_M_S: f64 = 1.0;
/// Widest horizontal field of view accepted, degrees.
pub const MAX_HFOV_DEG: f64 = 60.0;

/// A refused agent file.
#[derive(Debug, Error)]
pub enum AgentError {
    /// No such file or shipped name, or it cannot be read.
    #[error(transparent)]
    File(#[from] homeseek_assets::AssetError),
    /// Not valid TOML for an agent.
    #[error("{path}: {detail}")]
    Syntax {
        /// The file.
        path: String,
        /// Parser message.
        detail: String,
    },
    /// A parameter outside its limits.
    #[error("{path}: {field}: {reason}")]
    Limit {
        /// The file.
        path: String,
        /// The parameter.
        field: String,
        /// Why.
        reason: String,
    },
    /// The agent cannot work in this home.
    #[error("{0}")]
    Unusable(String),
}

/// A PTZ head (Sony EVI-D100 class).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PtzSpec {
    /// Name.
    pub name: String,
    /// Pan range either side of the mount's heading, degrees.
    pub pan_limit_deg: f64,
    /// Tilt range around the bracket's pitch, degrees.
    pub tilt_limits_deg: [f64; 2],
    /// The bracket's downward pitch, degrees (negative looks down).
    pub base_pitch_deg: f64,
    /// Pan speed, degrees per second.
    pub pan_rate_deg_s: f64,
    /// Tilt speed, degrees per second.
    pub tilt_rate_deg_s: f64,
    /// Seconds from widest to tightest zoom.
    pub zoom_time_s: f64,
    /// Horizontal field of view at the widest zoom, degrees (≤ 60).
    pub hfov_wide_deg: f64,
    /// ... and at the tightest.
    pub hfov_tele_deg: f64,
    /// Width of floor the zoom keeps in view at any distance, metres (section 5.2.2).
    pub footprint_m: f64,
    /// Seconds one look takes.
    pub observe_time_s: f64,
    /// Detection model.
    pub detection: DetectionModel,
    /// The lens's measured zoom to horizontal field of view, `[zoom,
    /// hfov_deg]` points from `[0, hfov_wide_deg]` to `[1, hfov_tele_deg]`
    /// (straight lines between them); none: the field narrows linearly.
    #[serde(default)]
    pub zoom_fov: Option<Vec<[f64; 2]>>,
    /// Seconds a real head's picture lags its report of having arrived:
    /// frames from sooner after a move are not looked at.
    #[serde(default = "default_settle_s")]
    pub settle_s: f64,
    /// The mount's calibrated pose (`homeseek agent calibrate-ptz` writes
    /// it): it replaces the map mount's position, the heading towards the
    /// room's centre and `base_pitch_deg`.
    #[serde(default)]
    pub mount: Option<MountPose>,
}

fn default_settle_s() -> f64 {
    0.25
}

impl PtzSpec {
    /// Its lens's zoom to field of view (checked on load).
    pub fn zoom_table(&self) -> ZoomTable {
        self.zoom_fov
            .as_deref()
            .and_then(|p| ZoomTable::new(p).ok())
            .unwrap_or_else(|| ZoomTable::linear(self.hfov_wide_deg, self.hfov_tele_deg))
    }

    /// The head's geometry on `mount` of `map`: the calibrated pose if the
    /// file has one, else the map mount's position facing the room's
    /// centre at `base_pitch_deg`.
    pub fn geometry(&self, mount: &CameraMount, map: &HomeMap) -> PtzGeometry {
        match &self.mount {
            Some(pose) => PtzGeometry::new(pose, self.zoom_table()),
            None => PtzGeometry {
                eye_m: [mount.x_m, mount.y_m, mount.z_m],
                yaw_rad: (map.room.depth_m / 2.0 - mount.y_m)
                    .atan2(map.room.width_m / 2.0 - mount.x_m),
                pitch_rad: self.base_pitch_deg.to_radians(),
                zoom: self.zoom_table(),
            },
        }
    }
}

/// A mobile robot (uBot-5 like).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// Name.
    pub name: String,
    /// Top speed, m/s (≤ 1).
    pub speed_m_s: f64,
    /// Turn rate, degrees per second.
    pub turn_rate_deg_s: f64,
    /// Base radius, metres.
    pub radius_m: f64,
    /// Camera height, metres (on a tilting head: it sees under tables).
    pub camera_height_m: f64,
    /// Horizontal field of view, degrees (≤ 60).
    pub hfov_deg: f64,
    /// Highest surface it can see, metres (not the top shelf).
    pub max_reach_height_m: f64,
    /// Farthest it looks at a cell from, metres.
    pub view_range_m: f64,
    /// Width of the square it observes in one look, metres.
    pub field_m: f64,
    /// Seconds one look takes.
    pub observe_time_s: f64,
    /// Detection model.
    pub detection: DetectionModel,
}

/// An agent file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum AgentSpec {
    /// A PTZ camera.
    Ptz(PtzSpec),
    /// A mobile robot.
    Robot(RobotSpec),
}

/// Where an agent is: a PTZ head on a mount, a robot at a point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Pose {
    /// A PTZ head on the map's camera mount with this index.
    Mount(usize),
    /// A robot at (x, y), metres.
    At(f64, f64),
}

fn limit(path: &str, field: &str, ok: bool, reason: impl Into<String>) -> Result<(), AgentError> {
    if ok {
        Ok(())
    } else {
        Err(AgentError::Limit {
            path: path.into(),
            field: field.into(),
            reason: reason.into(),
        })
    }
}

impl AgentSpec {
    /// The agent file's `name`.
    pub fn name(&self) -> &str {
        match self {
            AgentSpec::Ptz(s) => &s.name,
            AgentSpec::Robot(s) => &s.name,
        }
    }

    /// Reads and validates an agent file, or a shipped agent by name
    /// (`robot-ubot5`; see `homeseek_assets`).
    pub fn load(path: &Path) -> Result<Self, AgentError> {
        let a = homeseek_assets::read(homeseek_assets::Kind::Agents, path)?;
        Self::parse(a.text()?, &a.origin)
    }

    /// Parses and validates agent text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, AgentError> {
        let spec: AgentSpec = toml::from_str(text).map_err(|e| AgentError::Syntax {
            path: origin.into(),
            detail: e.to_string(),
        })?;
        let pos = |v: f64| v.is_finite() && v > 0.0;
        let positive = |fields: &[(&str, f64)]| -> Result<(), AgentError> {
            for (field, v) in fields {
                limit(origin, field, pos(*v), "must be positive")?;
            }
            Ok(())
        };
        let detection = |d: &DetectionModel| {
            d.validate().map_err(|e| AgentError::Limit {
                path: origin.into(),
                field: "detection".into(),
                reason: e.to_string(),
            })
        };
        match &spec {
            AgentSpec::Ptz(s) => {
                limit(
                    origin,
                    "pan_limit_deg",
                    s.pan_limit_deg > 0.0 && s.pan_limit_deg <= 180.0,
                    "give (0, 180]",
                )?;
                limit(
                    origin,
                    "tilt_limits_deg",
                    s.tilt_limits_deg[0] < s.tilt_limits_deg[1],
                    "the first must be below the second",
                )?;
                limit(
                    origin,
                    "zoom_time_s",
                    s.zoom_time_s.is_finite() && s.zoom_time_s >= 0.0,
                    "must not be negative",
                )?;
                limit(
                    origin,
                    "hfov_wide_deg",
                    pos(s.hfov_wide_deg) && s.hfov_wide_deg <= MAX_HFOV_DEG,
                    format!("give (0, {MAX_HFOV_DEG}]"),
                )?;
                limit(
                    origin,
                    "hfov_tele_deg",
                    pos(s.hfov_tele_deg) && s.hfov_tele_deg <= s.hfov_wide_deg,
                    "give (0, hfov_wide_deg]",
                )?;
                if let Some(points) = &s.zoom_fov {
                    let t = ZoomTable::new(points).map_err(|reason| AgentError::Limit {
                        path: origin.into(),
                        field: "zoom_fov".into(),
                        reason,
                    })?;
                    limit(
                        origin,
                        "zoom_fov",
                        (t.wide_deg() - s.hfov_wide_deg).abs() < 1e-9
                            && (t.tele_deg() - s.hfov_tele_deg).abs() < 1e-9,
                        "must run from hfov_wide_deg at zoom 0 to hfov_tele_deg at zoom 1",
                    )?;
                }
                limit(
                    origin,
                    "settle_s",
                    s.settle_s.is_finite() && (0.0..=10.0).contains(&s.settle_s),
                    "give [0, 10] s",
                )?;
                if let Some(m) = &s.mount {
                    m.check().map_err(|(field, reason)| AgentError::Limit {
                        path: origin.into(),
                        field: format!("mount.{field}"),
                        reason,
                    })?;
                }
                positive(&[
                    ("pan_rate_deg_s", s.pan_rate_deg_s),
                    ("tilt_rate_deg_s", s.tilt_rate_deg_s),
                    ("footprint_m", s.footprint_m),
                    ("observe_time_s", s.observe_time_s),
                ])?;
                detection(&s.detection)?;
            }
            AgentSpec::Robot(s) => {
                limit(
                    origin,
                    "speed_m_s",
                    pos(s.speed_m_s) && s.speed_m_s <= MAX_SPEED_M_S,
                    format!("give (0, {MAX_SPEED_M_S}] m/s"),
                )?;
                limit(
                    origin,
                    "radius_m",
                    pos(s.radius_m) && s.radius_m < 1.0,
                    "give (0, 1) m",
                )?;
                limit(
                    origin,
                    "hfov_deg",
                    pos(s.hfov_deg) && s.hfov_deg <= MAX_HFOV_DEG,
                    format!("give (0, {MAX_HFOV_DEG}]"),
                )?;
                positive(&[
                    ("turn_rate_deg_s", s.turn_rate_deg_s),
                    ("camera_height_m", s.camera_height_m),
                    ("max_reach_height_m", s.max_reach_height_m),
                    ("view_range_m", s.view_range_m),
                    ("field_m", s.field_m),
                    ("observe_time_s", s.observe_time_s),
                ])?;
                detection(&s.detection)?;
            }
        }
        Ok(spec)
    }
}

/// A search agent as the planner and the simulated trials use it.
pub trait SearchAgent: ActionModel {
    /// Moves to look at `cell`; returns the seconds that took (travel and the look).
    fn visit(&mut self, cell: usize) -> f64;
    /// The per-cell light factor of its detection model.
    fn light(&self) -> &[f32];
    /// The false-alarm rate.
    fn false_alarm(&self) -> f64;
    /// Seconds one look takes (a confirming second look costs this).
    fn observe_time_s(&self) -> f64;
    /// Its visibility map `M_c`.
    fn visibility(&self) -> &[bool];
    /// Where its camera is and how wide it sees when centred on `target_m`
    /// from its current state (after [`SearchAgent::visit`]).
    fn aim(&self, target_m: [f64; 3]) -> Aim;
    /// The viewpoint of a look centred on `cell` (where it is taken from),
    /// from which anyone with the map recomputes its field; `None` where
    /// the agent cannot look at `cell`.
    fn viewpoint_of(&self, cell: usize) -> Option<Viewpoint>;
    /// Its detection model.
    fn detection(&self) -> &DetectionModel;
    /// Seconds a move of planner cost `cost` takes (a PTZ head's cost is
    /// already its slew time; a robot's is its path length).
    fn travel_s(&self, cost: f64) -> f64;
    /// Other agents to keep clear of, each its position and footprint
    /// radius (metres): a robot treats them as obstacles of its navigation
    /// grid until the next call; a fixed head ignores them.
    fn avoid(&mut self, _others: &[([f64; 3], f64)]) {}
    /// For a pan-tilt-zoom head: the pan and tilt (radians, relative to its
    /// mount) and zoom (0 wide … 1 tele) that centre it on `cell`, to
    /// command a real head with.
    fn ptz_for_cell(&self, _cell: usize) -> Option<(f64, f64, f64)> {
        None
    }
    /// Whether the last [`SearchAgent::visit`] got to where it looks from:
    /// a robot stopped by an obstacle its map lacks did not, and takes no
    /// look (it plans again, the obstacle now known to it).
    fn reached(&self) -> bool {
        true
    }
    /// Where a mobile agent's base is in its model, metres; none for one
    /// that does not move.
    fn base_m(&self) -> Option<(f64, f64)> {
        None
    }
}

/// A camera pose for one look: the eye, the point it centres on and the
/// horizontal field of view.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Aim {
    /// Optical centre, metres.
    pub eye_m: [f64; 3],
    /// The point in the centre of the image, metres.
    pub target_m: [f64; 3],
    /// Horizontal field of view, radians.
    pub hfov_rad: f64,
}

fn light_factor(scene: &Scene, d: &DetectionModel) -> Vec<f32> {
    scene
        .light01()
        .iter()
        .map(|l| (d.dark_factor + (1.0 - d.dark_factor) * f64::from(*l)) as f32)
        .collect()
}

fn wrap(a: f64) -> f64 {
    (a + PI).rem_euclid(2.0 * PI) - PI
}

/// A PTZ camera agent on one mount.
pub struct PtzAgent {
    spec: PtzSpec,
    geom: PtzGeometry,
    /// Per surface cell: pan, tilt (rad) and zoom to centre on it.
    aim: Vec<[f64; 3]>,
    visible: Vec<bool>,
    /// The cells it can centre on, ascending (the planner's candidates).
    visitable: Vec<Candidate>,
    light: Vec<f32>,
    scene: Scene,
    half_cells: usize,
    pan: f64,
    tilt: f64,
    zoom01: f64,
}

impl PtzAgent {
    /// Places the head on `mount` ([`PtzSpec::geometry`]: as calibrated,
    /// or facing the room's centre).
    pub fn new(
        spec: PtzSpec,
        mount: &CameraMount,
        map: &HomeMap,
        grid: &Grid,
        lights_on: &[bool],
    ) -> Self {
        let geom = spec.geometry(mount, map);
        let eye = geom.eye_m;
        let scene = Scene::new(grid, map, lights_on);
        let mut agent = Self {
            half_cells: ((spec.footprint_m / 2.0) / grid.res_m).round() as usize,
            light: light_factor(&scene, &spec.detection),
            spec,
            geom,
            visible: vec![false; grid.len()],
            visitable: Vec::new(),
            aim: vec![[0.0; 3]; grid.len()],
            scene,
            pan: 0.0,
            tilt: 0.0,
            zoom01: 0.0,
        };
        for i in 0..grid.len() {
            if !grid.is_surface(i) {
                continue;
            }
            let p = grid.point(i);
            let (pan, tilt, dist) = agent.angles(p);
            let in_limits = pan.abs() <= agent.spec.pan_limit_deg.to_radians()
                && tilt >= agent.spec.tilt_limits_deg[0].to_radians()
                && tilt <= agent.spec.tilt_limits_deg[1].to_radians()
                && dist < agent.spec.detection.zero_range_m;
            agent.visible[i] = in_limits && agent.scene.occluders().visible(eye, p, grid.place(i));
            agent.aim[i] = [pan, tilt, agent.zoom_for(dist)];
        }
        agent.visitable = Candidate::list(grid, agent.half_cells, |i| agent.visible[i]);
        agent
    }

    fn angles(&self, p: [f64; 3]) -> (f64, f64, f64) {
        self.geom.angles(p)
    }

    /// Its head's geometry: mount pose and lens.
    pub fn geometry(&self) -> &PtzGeometry {
        &self.geom
    }

    /// Pan, tilt (relative to the bracket) and zoom (0 wide … 1 tele) to centre on cell `i` (section 5.2.2).
    pub fn ptz_for(&self, i: usize) -> (f64, f64, f64) {
        let [pan, tilt, zoom] = self.aim[i];
        (pan, tilt, zoom)
    }

    /// The viewpoint of a look centred on cell `i`.
    pub fn viewpoint(&self, i: usize) -> Viewpoint {
        Viewpoint {
            eye_m: self.geom.eye_m,
            centre: i,
            half_cells: self.half_cells,
            zoom01: self.aim[i][2],
            max_height_m: f64::INFINITY,
        }
    }

    fn zoom_for(&self, dist: f64) -> f64 {
        // Zoom proportional to distance: keep `footprint_m` in view.
        let need = 2.0 * (self.spec.footprint_m / 2.0 / dist.max(1e-6)).atan();
        self.geom.zoom.zoom_for_hfov(need)
    }
}

impl ActionModel for PtzAgent {
    fn can_visit(&self, i: usize) -> bool {
        self.visible[i]
    }
    fn candidates(&self) -> Option<&[Candidate]> {
        Some(&self.visitable)
    }
    fn field_half_cells(&self) -> usize {
        self.half_cells
    }
    fn pd_bound(&self, i: usize) -> f64 {
        // Range only lowers P_d below its zoom's: no cell of the field does better.
        if self.visible[i] {
            let d = &self.spec.detection;
            d.pd_max * (1.0 - d.zoom_penalty * self.aim[i][2].clamp(0.0, 1.0))
        } else {
            0.0
        }
    }
    fn field(&self, grid: &Grid, _light: &[f32], i: usize, out: &mut Vec<(usize, f64)>) {
        self.scene
            .field(grid, &self.spec.detection, &self.viewpoint(i), out);
    }
    fn field_weighted(
        &self,
        grid: &Grid,
        _light: &[f32],
        i: usize,
        weights: &[f64],
        out: &mut Vec<(usize, f64)>,
    ) {
        let vp = self.viewpoint(i);
        self.scene
            .field_where(grid, &self.spec.detection, &vp, |k| weights[k] > 0.0, out);
    }
    fn cost(&self, i: usize) -> f64 {
        let [pan, tilt, zoom] = self.aim[i];
        ((pan - self.pan).abs().to_degrees() / self.spec.pan_rate_deg_s)
            .max((tilt - self.tilt).abs().to_degrees() / self.spec.tilt_rate_deg_s)
            .max((zoom - self.zoom01).abs() * self.spec.zoom_time_s)
    }
    fn sees(&self, k: usize) -> bool {
        self.visible[k]
    }
}

impl SearchAgent for PtzAgent {
    fn viewpoint_of(&self, cell: usize) -> Option<Viewpoint> {
        self.visible[cell].then(|| self.viewpoint(cell))
    }
    fn detection(&self) -> &DetectionModel {
        &self.spec.detection
    }
    fn travel_s(&self, cost: f64) -> f64 {
        cost
    }
    fn visit(&mut self, cell: usize) -> f64 {
        let t = self.cost(cell);
        (self.pan, self.tilt, self.zoom01) = self.ptz_for(cell);
        t + self.spec.observe_time_s
    }
    fn light(&self) -> &[f32] {
        &self.light
    }
    fn false_alarm(&self) -> f64 {
        self.spec.detection.false_alarm
    }
    fn observe_time_s(&self) -> f64 {
        self.spec.observe_time_s
    }
    fn visibility(&self) -> &[bool] {
        &self.visible
    }
    fn ptz_for_cell(&self, cell: usize) -> Option<(f64, f64, f64)> {
        Some(self.ptz_for(cell))
    }
    fn aim(&self, target_m: [f64; 3]) -> Aim {
        let (_, _, dist) = self.angles(target_m);
        let zoom = self.zoom_for(dist);
        Aim {
            eye_m: self.geom.eye_m,
            target_m,
            hfov_rad: self.geom.zoom.hfov_rad(zoom),
        }
    }
}

/// No place to look at a cell from.
const NO_STANDOFF: u32 = u32::MAX;

/// Spacing of the path points whose headings count as turns, metres.
const TURN_STEP_M: f64 = 0.25;

/// A mobile robot agent.
pub struct RobotAgent {
    spec: RobotSpec,
    /// Its navigation grid with other robots as obstacles ([`SearchAgent::avoid`]).
    nav: NavGrid,
    /// ... and without them.
    free_nav: NavGrid,
    /// The discs (x, y, radius, metres) it keeps clear of now.
    avoiding: Vec<(f64, f64, f64)>,
    /// Per grid cell: the nav cell it is looked at from.
    standoff: Vec<u32>,
    /// The cells it can look at, ascending (the planner's candidates).
    visitable: Vec<Candidate>,
    visible: Vec<bool>,
    light: Vec<f32>,
    scene: Scene,
    /// The grid's columns along x and y, and its cell size (metres).
    cells: (usize, usize, f64),
    half_cells: usize,
    at: usize,
    field_potential: Harmonic,
    lengths: Vec<f64>,
    /// Heading of the base, radians from +x.
    heading_rad: f64,
    /// Harmonic solve tolerance (relative).
    pub tol: f64,
    /// Obstacles of the world its map lacks (a closed gate), each
    /// `[x0, y0, x1, y1]` metres, not yet met: its planner does not know
    /// them until it drives into one.
    unmapped: Vec<[f64; 4]>,
    /// Whether the last visit got to its standoff.
    reached: bool,
}

impl RobotAgent {
    /// Puts the robot at (x, y) in `map`.
    pub fn new(
        spec: RobotSpec,
        map: &HomeMap,
        grid: &Grid,
        lights_on: &[bool],
        x: f64,
        y: f64,
    ) -> Result<Self, AgentError> {
        let inside = |v: f64, extent: f64| v.is_finite() && (0.0..=extent).contains(&v);
        if !(inside(x, map.room.width_m) && inside(y, map.room.depth_m)) {
            return Err(AgentError::Unusable(format!(
                "start ({x}, {y}) m is not inside the {} × {} m room",
                map.room.width_m, map.room.depth_m
            )));
        }
        let nav = NavGrid::new(map, 0.05, spec.radius_m);
        let at = nav.nearest_free(x, y, 1.0).ok_or_else(|| {
            AgentError::Unusable(format!(
                "no free place for the robot near ({x:.2}, {y:.2}) m"
            ))
        })?;
        let nearest = nav.nearest_free_table();
        let reachable = nav.connected_to(at);
        let scene = Scene::new(grid, map, lights_on);
        let occ = scene.occluders();
        let mut standoff = vec![NO_STANDOFF; grid.len()];
        let mut visible = vec![false; grid.len()];
        let eye_h = spec.camera_height_m;
        // Where the robot can stand to see point `p`: the nearest free cell
        // if it has a line of sight, else the nearest of a ring of places
        // around `p` that has (a shelf's levels are seen from its open side).
        let sees_from = |s: usize, p: [f64; 3], place| {
            let (sx, sy) = nav.center(s);
            let d = ((sx - p[0]).powi(2) + (sy - p[1]).powi(2) + (eye_h - p[2]).powi(2)).sqrt();
            (d <= spec.view_range_m && reachable[s] && occ.visible([sx, sy, eye_h], p, place))
                .then_some(d)
        };
        for i in 0..grid.len() {
            if !grid.is_surface(i) {
                continue;
            }
            let p = grid.point(i);
            if p[2] > spec.max_reach_height_m {
                continue;
            }
            let place = grid.place(i);
            let mut best = nearest[nav.cell_of(p[0], p[1])]
                .and_then(|s| sees_from(s, p, place).map(|d| (s, d)));
            if best.is_none() {
                'ring: for step in 1..=((spec.view_range_m / 0.25) as usize) {
                    let r = step as f64 * 0.25;
                    for a in 0..16 {
                        let th = f64::from(a) * std::f64::consts::PI / 8.0;
                        let (x, y) = (p[0] + r * th.cos(), p[1] + r * th.sin());
                        if x < 0.0 || y < 0.0 || x >= map.room.width_m || y >= map.room.depth_m {
                            continue;
                        }
                        let s = nav.cell_of(x, y);
                        if !nav.is_free(s) {
                            continue;
                        }
                        if let Some(d) = sees_from(s, p, place) {
                            best = Some((s, d));
                            break 'ring;
                        }
                    }
                }
            }
            if let Some((s, d)) = best {
                if spec.detection.pd(d, 0.0, 1.0) > 0.0 {
                    standoff[i] = s as u32;
                    visible[i] = true;
                }
            }
        }
        let tol = 1e-6;
        let field_potential = Harmonic::solve(&nav, at, None, tol);
        let lengths = field_potential.path_lengths(&nav);
        let mut robot = Self {
            half_cells: ((spec.field_m / 2.0) / grid.res_m).round() as usize,
            light: light_factor(&scene, &spec.detection),
            scene,
            cells: (grid.nx, grid.ny, grid.res_m),
            spec,
            free_nav: nav.clone(),
            avoiding: Vec::new(),
            nav,
            visitable: Vec::new(),
            standoff,
            visible,
            at,
            field_potential,
            lengths,
            heading_rad: 0.0,
            tol,
            unmapped: Vec::new(),
            reached: true,
        };
        // Reachability does not change as it moves: one list serves every step.
        robot.visitable = Candidate::list(grid, robot.half_cells, |i| robot.can_visit(i));
        Ok(robot)
    }

    /// Puts an obstacle its map lacks in its world, `[x0, y0, x1, y1]`
    /// metres (a closed gate, a door kept shut): it plans as if the place
    /// were open until it drives into the obstacle, then stops short of it
    /// and navigates around it from then on. Refused where the robot
    /// already stands in it.
    pub fn with_unmapped_obstacle(mut self, rect: [f64; 4]) -> Result<Self, AgentError> {
        let [x0, y0, x1, y1] = rect;
        if !(rect.iter().all(|v| v.is_finite()) && x0 < x1 && y0 < y1) {
            return Err(AgentError::Unusable(format!(
                "obstacle {rect:?}: give x0 < x1 and y0 < y1, metres"
            )));
        }
        let (x, y) = self.position();
        if self.touches(rect, x, y) {
            return Err(AgentError::Unusable(format!(
                "the robot at ({x:.2}, {y:.2}) m stands in the obstacle {rect:?}"
            )));
        }
        self.unmapped.push(rect);
        Ok(self)
    }

    /// Whether its base at (x, y) touches `rect`.
    fn touches(&self, rect: [f64; 4], x: f64, y: f64) -> bool {
        let r = self.spec.radius_m;
        x >= rect[0] - r && x <= rect[2] + r && y >= rect[1] - r && y <= rect[3] + r
    }

    /// Drives along `path` (robot first) until its base would touch an
    /// obstacle its map lacks: then it stops before it, the obstacle joins
    /// its navigation grid, and the seconds driven are returned.
    fn drive_into_unmapped(&mut self, path: &[(f64, f64)]) -> Option<f64> {
        let (hit, rect) = path.iter().enumerate().find_map(|(k, p)| {
            self.unmapped
                .iter()
                .find(|r| self.touches(**r, p.0, p.1))
                .map(|r| (k, *r))
        })?;
        let driven = &path[..hit.max(1)];
        let length_m: f64 = driven
            .windows(2)
            .map(|w| (w[1].0 - w[0].0).hypot(w[1].1 - w[0].1))
            .sum();
        let turn_rad = self.turning(driven.iter().copied());
        let stop = driven[driven.len() - 1];
        self.at = self.nav.cell_of(stop.0, stop.1);
        self.unmapped.retain(|r| *r != rect);
        self.free_nav = self
            .free_nav
            .without_rect(rect, self.spec.radius_m, self.at);
        self.nav = self.free_nav.without(&self.avoiding, self.at);
        self.field_potential = Harmonic::solve(&self.nav, self.at, None, self.tol);
        self.lengths = self.field_potential.path_lengths(&self.nav);
        Some(length_m / self.spec.speed_m_s + turn_rad.to_degrees() / self.spec.turn_rate_deg_s)
    }

    /// Total turning, radians, to drive `path` from the current heading, its
    /// points taken every [`TURN_STEP_M`] so grid staircases do not count;
    /// the heading ends along the path's last leg.
    fn turning(&mut self, path: impl Iterator<Item = (f64, f64)>) -> f64 {
        let mut total = 0.0;
        let mut last: Option<(f64, f64)> = None;
        for p in path {
            let Some(q) = last else {
                last = Some(p);
                continue;
            };
            let (dx, dy) = (p.0 - q.0, p.1 - q.1);
            if dx.hypot(dy) < TURN_STEP_M {
                continue;
            }
            let heading = dy.atan2(dx);
            total += wrap(heading - self.heading_rad).abs();
            self.heading_rad = heading;
            last = Some(p);
        }
        total
    }

    fn standoff(&self, i: usize) -> Option<usize> {
        let s = self.standoff[i];
        (s != NO_STANDOFF).then_some(s as usize)
    }

    /// The viewpoint of a look at cell `i`: from its standoff, at the
    /// camera's height; `None` where it cannot look at `i`.
    pub fn viewpoint(&self, i: usize) -> Option<Viewpoint> {
        let (x, y) = self.nav.center(self.standoff(i)?);
        Some(Viewpoint {
            eye_m: [x, y, self.spec.camera_height_m],
            centre: i,
            half_cells: self.half_cells,
            zoom01: 0.0,
            max_height_m: self.spec.max_reach_height_m,
        })
    }

    /// Where the robot is, metres.
    pub fn position(&self) -> (f64, f64) {
        self.nav.center(self.at)
    }

    /// Its navigation grid.
    pub fn nav(&self) -> &NavGrid {
        &self.nav
    }
}

impl ActionModel for RobotAgent {
    fn can_visit(&self, i: usize) -> bool {
        self.visible[i]
            && self
                .standoff(i)
                .is_some_and(|s| self.lengths[s].is_finite())
    }
    fn field_half_cells(&self) -> usize {
        self.half_cells
    }
    fn pd_bound(&self, i: usize) -> f64 {
        if !self.can_visit(i) {
            return 0.0;
        }
        // No cell of the square is nearer the standoff than the square's
        // nearest point in plan: the range factor there bounds them all.
        let Some(vp) = self.viewpoint(i) else {
            return 0.0;
        };
        let (nx, ny, res) = self.cells;
        let col = i % (nx * ny);
        let h = (vp.half_cells as f64 + 0.5) * res;
        let (cx, cy) = (
            ((col % nx) as f64 + 0.5) * res,
            ((col / nx) as f64 + 0.5) * res,
        );
        let dx = ((vp.eye_m[0] - cx).abs() - h).max(0.0);
        let dy = ((vp.eye_m[1] - cy).abs() - h).max(0.0);
        let d = &self.spec.detection;
        d.pd_max * d.range_factor(dx.hypot(dy))
    }
    fn field(&self, grid: &Grid, _light: &[f32], i: usize, out: &mut Vec<(usize, f64)>) {
        match self.viewpoint(i) {
            Some(vp) => self.scene.field(grid, &self.spec.detection, &vp, out),
            None => out.clear(),
        }
    }
    fn field_weighted(
        &self,
        grid: &Grid,
        _light: &[f32],
        i: usize,
        weights: &[f64],
        out: &mut Vec<(usize, f64)>,
    ) {
        match self.viewpoint(i) {
            Some(vp) => {
                self.scene
                    .field_where(grid, &self.spec.detection, &vp, |k| weights[k] > 0.0, out)
            }
            None => out.clear(),
        }
    }
    fn cost(&self, i: usize) -> f64 {
        self.standoff(i).map_or(f64::INFINITY, |s| self.lengths[s])
    }
    fn candidates(&self) -> Option<&[Candidate]> {
        Some(&self.visitable)
    }
    fn sees(&self, k: usize) -> bool {
        self.visible[k]
    }
}

impl SearchAgent for RobotAgent {
    fn viewpoint_of(&self, cell: usize) -> Option<Viewpoint> {
        self.viewpoint(cell)
    }
    fn detection(&self) -> &DetectionModel {
        &self.spec.detection
    }
    fn travel_s(&self, cost: f64) -> f64 {
        if cost.is_finite() {
            cost / self.spec.speed_m_s
        } else {
            0.0
        }
    }
    fn avoid(&mut self, others: &[([f64; 3], f64)]) {
        let discs: Vec<(f64, f64, f64)> = others
            .iter()
            .filter(|(_, r)| *r > 0.0)
            .map(|(p, r)| (p[0], p[1], r + self.spec.radius_m))
            .collect();
        if discs == self.avoiding {
            return;
        }
        self.nav = self.free_nav.without(&discs, self.at);
        self.avoiding = discs;
        self.field_potential =
            Harmonic::solve(&self.nav, self.at, Some(&self.field_potential), self.tol);
        self.lengths = self.field_potential.path_lengths(&self.nav);
    }
    fn visit(&mut self, cell: usize) -> f64 {
        let Some(s) = self.standoff(cell) else {
            return self.spec.observe_time_s;
        };
        let travel = self.lengths[s];
        if !travel.is_finite() {
            return self.spec.observe_time_s;
        }
        // The harmonic path runs downhill from the standoff to the robot;
        // driven the other way, every change of heading costs turning time.
        let path: Vec<(f64, f64)> = self
            .field_potential
            .path(&self.nav, s)
            .map(|p| p.into_iter().rev().collect())
            .unwrap_or_default();
        if !self.unmapped.is_empty() {
            if let Some(seconds) = self.drive_into_unmapped(&path) {
                self.reached = false;
                return seconds;
            }
        }
        self.reached = true;
        let turn_rad = self.turning(path.into_iter());
        self.at = s;
        self.field_potential = Harmonic::solve(&self.nav, s, Some(&self.field_potential), self.tol);
        self.lengths = self.field_potential.path_lengths(&self.nav);
        travel / self.spec.speed_m_s
            + turn_rad.to_degrees() / self.spec.turn_rate_deg_s
            + self.spec.observe_time_s
    }
    fn light(&self) -> &[f32] {
        &self.light
    }
    fn false_alarm(&self) -> f64 {
        self.spec.detection.false_alarm
    }
    fn observe_time_s(&self) -> f64 {
        self.spec.observe_time_s
    }
    fn visibility(&self) -> &[bool] {
        &self.visible
    }
    fn reached(&self) -> bool {
        self.reached
    }
    fn base_m(&self) -> Option<(f64, f64)> {
        Some(self.position())
    }
    fn aim(&self, target_m: [f64; 3]) -> Aim {
        let (x, y) = self.nav.center(self.at);
        Aim {
            eye_m: [x, y, self.spec.camera_height_m],
            target_m,
            hfov_rad: self.spec.hfov_deg.to_radians(),
        }
    }
}
