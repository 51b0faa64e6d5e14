//! The demo's simulated desk: desk-1 of LPR-1 watched by two dual-camera
//! nodes from two sides ([`CAMS`]), with four minutes ([`DESK_S`]) of
//! things put down and taken away and people passing ([`desk_scenario`]),
//! and the recogniser the nodes share, trained from labelled crops of the
//! household objects' photos ([`DeskDemo`]). Each camera is a [`SimNode`]
//! playing the scenario from its own rig, calibrated with the sample sheet
//! as at deployment ([`DeskDemo::cams`]); the command line hands them to
//! real dual-camera nodes.

use std::path::{Path, PathBuf};

use homeseek_dualcam::calib::Calibration;
use homeseek_dualcam::model::Model;
use thiserror::Error;

use crate::household::{
    household_objects, model_from_photos, HouseholdError, ObjectKind, PhotoModelError,
    HOUSEHOLD_CROPS, OPENCV_SAMPLES,
};
use crate::scenario::{
    CalibrationError, PutSpec, RigSpec, Scenario, ScenarioError, SimNode, TakeSpec, WalkSpec,
};

/// Why the simulated desk could not be set up.
#[derive(Debug, Error)]
pub enum DeskError {
    /// The household objects' photos are missing or unreadable.
    #[error(transparent)]
    Household(#[from] HouseholdError),
    /// The recogniser could not be trained from the photos.
    #[error(transparent)]
    Model(#[from] PhotoModelError),
    /// The scenario puts down an object with no photo.
    #[error("no photo for {0}")]
    NoPhoto(String),
    /// A camera's node refused the scenario.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// A camera's node could not calibrate itself.
    #[error(transparent)]
    Calibration(#[from] CalibrationError),
}

/// A simulated dual-camera node watching desk-1 of LPR-1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cam {
    /// The node's name.
    pub name: &'static str,
    /// Where its cameras are, metres.
    pub eye_m: [f64; 3],
    /// What they look at, metres.
    pub target_m: [f64; 3],
}

/// Two nodes see the desk from two sides: their views overlap.
pub const CAMS: [Cam; 2] = [
    Cam {
        name: "cam-desk-a",
        eye_m: [1.75, 2.5, 1.75],
        target_m: [1.75, 1.35, 0.75],
    },
    Cam {
        name: "cam-desk-b",
        eye_m: [3.0, 2.3, 1.8],
        target_m: [1.8, 1.4, 0.75],
    },
];

/// Simulated seconds the desk is watched.
pub const DESK_S: f64 = 240.0;

/// What happens on the desk, in seconds of simulated time: things put
/// down, people passing (one stops to chat), the key ring taken away again.
/// Its map and catalogue are `deploy/` paths relative to the working
/// directory; its rig is set per camera by [`DeskDemo::cams`].
pub fn desk_scenario(kinds: &[ObjectKind], seed: u64) -> Result<Scenario, DeskError> {
    let photo = |tag: &str| -> Result<PathBuf, DeskError> {
        kinds
            .iter()
            .find(|k| k.tag == tag)
            .map(|k| k.photo.clone())
            .ok_or_else(|| DeskError::NoPhoto(tag.to_string()))
    };
    let put = |at_s: f64, class: &str, base_m: [f64; 3], yaw_deg: f64, texture: PathBuf| PutSpec {
        at_s,
        class: class.into(),
        base_m,
        yaw_deg,
        texture: Some(texture),
    };
    Ok(Scenario {
        map: "deploy/maps/lpr-1.toml".into(),
        catalogue: "deploy/objects/catalogue.toml".into(),
        seed,
        sampling_s: 2.0,
        duration_s: DESK_S,
        speedup: 40.0,
        rig: RigSpec {
            eye_m: [0.0; 3],
            target_m: [1.0; 3],
            hfov_deg: 60.0,
        },
        puts: vec![
            put(10.0, "book", [1.45, 1.3, 0.75], 15.0, photo("book")?),
            put(30.0, "keyring", [2.1, 1.45, 0.75], 30.0, photo("keyring")?),
            put(
                170.0,
                "tv_remote",
                [1.85, 1.2, 0.75],
                -20.0,
                photo("tv_remote")?,
            ),
        ],
        takes: vec![TakeSpec {
            at_s: 140.0,
            class: "keyring".into(),
        }],
        lights: Vec::new(),
        walks: vec![
            WalkSpec {
                start_s: 20.0,
                waypoints_m: vec![[0.2, 2.3], [3.4, 2.3]],
                pause_at: None,
                pause_s: 0.0,
            },
            WalkSpec {
                start_s: 70.0,
                waypoints_m: vec![[3.4, 2.1], [1.9, 2.1], [0.2, 2.4]],
                pause_at: Some(1),
                pause_s: 40.0,
            },
        ],
        outages: Vec::new(),
    })
}

/// The demo's desk: the household objects, the recogniser the nodes share
/// and the desk's scenario.
pub struct DeskDemo {
    /// The household objects, textured from their photos.
    pub kinds: Vec<ObjectKind>,
    /// The recogniser, trained on 10 labelled crops of each object's photo.
    pub model: Model,
    /// What happens on the desk.
    pub scenario: Scenario,
}

/// One of the desk's cameras, made and calibrated.
pub struct DeskCam {
    /// The node's name.
    pub name: &'static str,
    /// Its frames: the scenario played from its rig.
    pub node: SimNode,
    /// Its calibration, made with the sample sheet.
    pub calib: Calibration,
}

impl DeskDemo {
    /// Reads the household objects' photos from Debian's `opencv-doc`
    /// samples, trains the recogniser on crops of them drawn with `seed`,
    /// and writes the desk's scenario with `seed`.
    pub fn new(seed: u64) -> Result<Self, DeskError> {
        Self::from_photos(Path::new(OPENCV_SAMPLES), seed)
    }

    /// [`DeskDemo::new`] with the photos read from `dir`.
    pub fn from_photos(dir: &Path, seed: u64) -> Result<Self, DeskError> {
        let kinds = household_objects(dir)?;
        let model = model_from_photos(&kinds, HOUSEHOLD_CROPS, seed)?;
        let scenario = desk_scenario(&kinds, seed)?;
        Ok(Self {
            kinds,
            model,
            scenario,
        })
    }

    /// The cameras of [`CAMS`] in turn, each made when asked for: the
    /// scenario played from its rig, starting at `now_ns` (its time runs up
    /// to then), and calibrated with the sample sheet.
    pub fn cams(&self, now_ns: u64) -> impl Iterator<Item = Result<DeskCam, DeskError>> + '_ {
        CAMS.iter().map(move |cam| {
            let mut sc = self.scenario.clone();
            sc.rig = RigSpec {
                eye_m: cam.eye_m,
                target_m: cam.target_m,
                hfov_deg: 60.0,
            };
            let mut node = SimNode::new(cam.name, &sc, now_ns)?;
            let calib = node.calibrate_with_sample_sheet()?;
            Ok(DeskCam {
                name: cam.name,
                node,
                calib,
            })
        })
    }
}
