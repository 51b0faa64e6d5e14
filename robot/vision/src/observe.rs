//! OBSERVE and LOCALIZE through a camera, and optionally an RFID reader:
//! the [`Camera`] and [`RfidReader`] seams a real or a simulated sensor
//! implements, and the [`CameraObserver`] that serves the search loop
//! (`homeseek_search::session::Observer`) through them. A detection is
//! decided from the pixels alone, confirmed by a second look, and localised
//! from the image: the depth image (the robot's range sensor) or the known
//! height of the surface the camera's ray meets ([`Ranging`]). An RFID
//! reader takes a round with each look; whether it read the target's tag is
//! evidence of its own, fused by the search as a likelihood over the
//! antenna's field (`Observer::rfid`), not a detection to confirm.

use homeseek_search::agent::{Aim, SearchAgent};
use homeseek_search::camera::{Frame, View};
use homeseek_search::grid::Grid;
use homeseek_search::localize::{along_ray, ray_to_surface};
use homeseek_search::map::HomeMap;
use homeseek_search::objects::Appearance;
use homeseek_search::rfid::{RfidAntenna, RfidModel, RfidRound};
use homeseek_search::session::{Look, Observer};
use homeseek_search::vec3::{norm, sub};

use crate::{
    ColourModel, Detection, Detector, DetectorParams, Image, VisionError, CAMSHIFT_HUE_MASK,
};

/// Why a camera gave no frame (its stream lost, its head not answering).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct CameraFault(pub String);

/// A camera that can be aimed and grabs frames.
pub trait Camera {
    /// Aims (pan, tilt, zoom, or turns the robot's head) and grabs a frame
    /// taken once it got there.
    fn grab(&mut self, aim: &Aim) -> Result<Frame, CameraFault>;
    /// The view a frame of `aim` was taken with (pixel to ray).
    fn view(&self, aim: &Aim) -> View;
}

/// One tag read by an RFID reader.
#[derive(Debug, Clone, PartialEq)]
pub struct RfidRead {
    /// The EPC, 24 hex digits.
    pub epc: String,
    /// Signal strength, dBm (falls with range).
    pub rssi_dbm: i8,
}

/// An RFID reader: one inventory round with the antenna at a point,
/// pointing at another. A reader on the agent is pointed where it looks; a
/// fixed one (at a doorway, on a shelf) has its own antenna pose.
pub trait RfidReader {
    /// The tags read in one round with the antenna at `at_m` pointing at
    /// `toward_m` (a fixed reader reads from its own pose).
    fn round(&mut self, at_m: [f64; 3], toward_m: [f64; 3]) -> Result<Vec<RfidRead>, RfidFault>;
    /// A fixed reader's antenna (where it is, a point on its axis, metres);
    /// none for one that rides on the agent.
    fn fixed_antenna(&self) -> Option<([f64; 3], [f64; 3])> {
        None
    }
}

impl<F: FnMut([f64; 3], [f64; 3]) -> Vec<RfidRead>> RfidReader for F {
    fn round(&mut self, at_m: [f64; 3], toward_m: [f64; 3]) -> Result<Vec<RfidRead>, RfidFault> {
        Ok(self(at_m, toward_m))
    }
}

/// Why a reader's round read nothing at all (the reader unreachable): no
/// evidence either way, unlike a round that read no tag.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct RfidFault(pub String);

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
    rfid: Option<RfidSensor>,
    /// The grid the planner's fields index (for the heights a look spans).
    grid: Option<Grid>,
    /// The last confirmed detection.
    pub evidence: Option<Evidence>,
    /// The first look's detection, until it is confirmed or refuted.
    first: Option<Detection>,
    /// Looks taken and detections made (for reports).
    pub counts: ObserveCounts,
}

/// An RFID reader with the target's tag and the reader's model.
struct RfidSensor {
    reader: Box<dyn RfidReader + Send>,
    epc: String,
    model: RfidModel,
    /// The last round fused (a repeat of it is not fused again).
    last: Option<RfidRound>,
    /// The last look's round, until the search loop takes it.
    pending: Option<RfidRound>,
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
    /// RFID rounds that failed (the reader unreachable).
    pub rfid_faults: u64,
}

impl<C: Camera> CameraObserver<C> {
    /// An observer for a target that looks like `target` (its colour model
    /// and height), through `camera`, localising by `ranging` in `map`.
    pub fn new(
        camera: C,
        target: &Appearance,
        map: HomeMap,
        ranging: Ranging,
    ) -> Result<Self, VisionError> {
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

    /// Adds an RFID reader of `model` looking for the tag `epc`: with
    /// each look it takes one round ([`RfidReader::round`]), whose outcome
    /// (read or not) the search fuses as a likelihood over the antenna's
    /// field ([`Observer::rfid`]); a read the camera does not confirm still
    /// draws the belief there.
    pub fn with_rfid(
        mut self,
        reader: impl RfidReader + Send + 'static,
        epc: String,
        model: RfidModel,
    ) -> Self {
        self.rfid = Some(RfidSensor {
            reader: Box::new(reader),
            epc,
            model,
            last: None,
            pending: None,
        });
        self
    }

    /// One RFID round for a look from `eye_m` at `point_m`, kept for the
    /// search loop when it is new evidence.
    fn rfid_round(&mut self, eye_m: [f64; 3], point_m: [f64; 3]) {
        let Some(s) = self.rfid.as_mut() else {
            return;
        };
        let (at_m, toward_m) = s.reader.fixed_antenna().unwrap_or((eye_m, point_m));
        let Ok(reads) = s.reader.round(at_m, toward_m) else {
            // An unreachable reader tells nothing, either way.
            self.counts.rfid_faults += 1;
            return;
        };
        let read = reads.iter().any(|r| r.epc.eq_ignore_ascii_case(&s.epc));
        if read {
            self.counts.rfid_hits += 1;
        }
        let round = RfidRound {
            antenna: RfidAntenna {
                at_m,
                toward_m,
                model: s.model,
            },
            read,
        };
        if s.last.is_none_or(|l| !l.repeats(&round)) {
            s.last = Some(round);
            s.pending = Some(round);
        }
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

    fn detect(&mut self, aim: &Aim) -> Result<Option<(Frame, Detection, [f64; 3])>, CameraFault> {
        let frame = self.camera.grab(aim)?;
        self.counts.frames += 1;
        let image = Image {
            width: frame.width,
            height: frame.height,
            rgb: &frame.rgb,
        };
        let Some(d) = self.detector.detect(image).ok().flatten() else {
            return Ok(None);
        };
        Ok(self.localise(aim, &frame, &d).map(|p| (frame, d, p)))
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
        self.rfid_round(aim.eye_m, point_m);
        for h in heights {
            aim = agent.aim([point_m[0], point_m[1], h]);
            match self.detect(&aim) {
                Ok(Some((_, d, p))) => {
                    self.counts.detections += 1;
                    self.first = Some(d);
                    return Look::Detected {
                        position_m: Some(p),
                    };
                }
                Ok(None) => {}
                Err(CameraFault(reason)) => return Look::Blind { reason },
            }
        }
        Look::Miss
    }

    fn rfid(&mut self) -> Option<RfidRound> {
        self.rfid.as_mut().and_then(|s| s.pending.take())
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
        // A camera lost on the second look confirms nothing; the next look
        // finds it lost and stops the search.
        let (frame, d, p) = self.detect(&aim).ok()??;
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
