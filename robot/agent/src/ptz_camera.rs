//! A real PTZ camera as an agent's sensing backend ([`PtzBackend`]): its
//! head over any [`PtzHead`] (VISCA over IP or serial), its picture from an
//! OpenCV `VideoCapture` source (RTSP or HTTP stream, V4L2 device, or a
//! file) read on a thread of its own so that a look always takes a fresh
//! frame ([`FrameFeed`]), and the mount's geometry from the agent file
//! ([`homeseek_search::ptz::PtzGeometry`]).
//!
//! A look commands the head to the pan, tilt and zoom that centre it on the
//! look's target, reads its position back, waits the agent file's
//! `settle_s`, and takes the first frame that arrived after that. The frame
//! is read through the head's *read-back* position, so a detection is
//! localised along the ray the head really points. A head that refuses or
//! does not answer, or a stream that delivers nothing, makes the look
//! blind ([`CameraFault`]) and the search fails saying so; nothing unseen
//! is counted as searched.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use homeseek_dualcam::source::{CaptureSource, FrameSource, SourceError, SourceSpec};
use homeseek_keyexprs::agents::AgentKind;
use homeseek_ptz::ip::LinkError;
use homeseek_ptz::PtzHead;
use homeseek_search::agent::{Aim, PtzSpec};
use homeseek_search::camera::{Frame, View};
use homeseek_search::grid::Grid;
use homeseek_search::map::HomeMap;
use homeseek_search::objects::Catalogue;
use homeseek_search::ptz::PtzGeometry;
use homeseek_search::rfid::RfidModel;
use homeseek_vision::backend::{Backend, BackendError, EvidenceObserver, RfidSink};
use homeseek_vision::observe::{Camera, CameraFault, CameraObserver, Ranging};
use opencv::core::Mat;
use opencv::prelude::*;
use tracing::{info, warn};

use crate::rfid_reader::{LlrpReader, SharedReader};

/// A head shared by the node (which commands it to each cell the planner
/// chose, and reports where it is) and the camera (which commands it to
/// each look's aim, confirming looks included).
#[derive(Clone)]
pub struct SharedHead(Arc<Mutex<Box<dyn PtzHead + Send>>>);

impl SharedHead {
    /// Shares `head`.
    pub fn new(head: Box<dyn PtzHead + Send>) -> Self {
        Self(Arc::new(Mutex::new(head)))
    }
}

impl PtzHead for SharedHead {
    fn move_to(
        &mut self,
        pan_deg: f64,
        tilt_deg: f64,
        zoom01: f64,
        rate_deg_s: f64,
    ) -> Result<(), LinkError> {
        self.0
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .move_to(pan_deg, tilt_deg, zoom01, rate_deg_s)
    }
    fn position(&mut self) -> Result<(f64, f64, f64), LinkError> {
        self.0.lock().unwrap_or_else(|p| p.into_inner()).position()
    }
}

#[derive(Default)]
struct Latest {
    /// The newest frame and when it arrived.
    frame: Option<(Arc<Frame>, Instant)>,
    /// Why the stream is down, while it is.
    down: Option<String>,
    /// Frames read.
    frames: u64,
}

/// A camera stream read on its own thread, keeping only its newest frame
/// (a live stream must be drained, or a look would see the past).
pub struct FrameFeed {
    latest: Arc<(Mutex<Latest>, Condvar)>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    name: String,
}

/// RGB rows from an 8-bit BGR frame.
pub(crate) fn rgb_frame(bgr: &Mat) -> opencv::Result<Frame> {
    let mut rgb = Mat::default();
    opencv::imgproc::cvt_color_def(bgr, &mut rgb, opencv::imgproc::COLOR_BGR2RGB)?;
    let size = rgb.size()?;
    let bytes = if rgb.is_continuous() {
        rgb.data_bytes()?.to_vec()
    } else {
        rgb.try_clone()?.data_bytes()?.to_vec()
    };
    Ok(Frame {
        width: size.width as u32,
        height: size.height as u32,
        rgb: bytes,
        depth_m: Vec::new(),
    })
}

/// How long a lost stream waits before it is opened again, at most.
const REOPEN_MAX: Duration = Duration::from_secs(5);

impl FrameFeed {
    /// Opens `spec` (failing now if it cannot) and starts reading it.
    pub fn start(spec: SourceSpec) -> Result<Self, SourceError> {
        let name = spec.to_string();
        let live = spec.is_live();
        let clock: homeseek_dualcam::source::Clock = Box::new(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos() as u64)
        });
        let mut source = CaptureSource::open(spec, clock)?;
        let latest = Arc::new((Mutex::new(Latest::default()), Condvar::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let (l2, s2, n2) = (latest.clone(), stop.clone(), name.clone());
        let thread = std::thread::Builder::new()
            .name("ptz-frames".into())
            .spawn(move || {
                let mut backoff = Duration::from_millis(200);
                let set_down = |why: Option<String>| {
                    let (m, cv) = &*l2;
                    m.lock().unwrap_or_else(|p| p.into_inner()).down = why;
                    cv.notify_all();
                };
                while !s2.load(Ordering::Relaxed) {
                    match source.next() {
                        Ok(Some(f)) => match rgb_frame(&f.bgr) {
                            Ok(frame) => {
                                backoff = Duration::from_millis(200);
                                let (m, cv) = &*l2;
                                let mut l = m.lock().unwrap_or_else(|p| p.into_inner());
                                l.frame = Some((Arc::new(frame), Instant::now()));
                                l.down = None;
                                l.frames += 1;
                                cv.notify_all();
                                drop(l);
                                if !live {
                                    // A file plays at a camera's pace.
                                    std::thread::sleep(Duration::from_millis(40));
                                }
                            }
                            Err(e) => warn!("{n2}: a frame did not convert: {e}"),
                        },
                        Ok(None) => {
                            // A file ended: play it again, as a camera would go on.
                            if let Err(e) = source.reopen() {
                                set_down(Some(format!("it ended and cannot be opened again: {e}")));
                                std::thread::sleep(REOPEN_MAX);
                            }
                        }
                        Err(e) => {
                            set_down(Some(e.to_string()));
                            std::thread::sleep(backoff);
                            backoff = (backoff * 2).min(REOPEN_MAX);
                            match source.reopen() {
                                Ok(()) => info!("{n2}: opened again"),
                                Err(e) => set_down(Some(e.to_string())),
                            }
                        }
                    }
                }
            })
            .map_err(|e| SourceError::Open {
                source_name: name.clone(),
                detail: format!("cannot start its reader thread: {e}"),
            })?;
        Ok(Self {
            latest,
            stop,
            thread: Some(thread),
            name,
        })
    }

    /// The first frame that arrived at or after `since`, waiting up to
    /// `within` for it.
    pub fn frame_after(&self, since: Instant, within: Duration) -> Result<Arc<Frame>, CameraFault> {
        let until = Instant::now() + within;
        let (m, cv) = &*self.latest;
        let mut l = m.lock().unwrap_or_else(|p| p.into_inner());
        loop {
            if let Some((f, at)) = &l.frame {
                if *at >= since {
                    return Ok(f.clone());
                }
            }
            let now = Instant::now();
            if now >= until {
                return Err(CameraFault(format!(
                    "{}: no new frame within {:.1} s ({} read so far){}",
                    self.name,
                    within.as_secs_f64(),
                    l.frames,
                    l.down
                        .as_deref()
                        .map(|d| format!("; the stream is down: {d}"))
                        .unwrap_or_default()
                )));
            }
            l = cv
                .wait_timeout(l, until - now)
                .unwrap_or_else(|p| p.into_inner())
                .0;
        }
    }
}

impl Drop for FrameFeed {
    fn drop(&mut self) {
        // The reader stops at its next frame, or when a stalled stream's
        // read times out (OpenCV's FFmpeg backend gives up after 30 s); it
        // is not waited for, so that a stalled camera cannot hold up the
        // agent's shutdown.
        self.stop.store(true, Ordering::Relaxed);
        drop(self.thread.take());
    }
}

/// How long a look waits for a fresh frame before it is blind.
const FRAME_WAIT: Duration = Duration::from_secs(5);

/// The head and its stream as a [`Camera`].
pub struct PtzCamera {
    head: SharedHead,
    feed: Arc<FrameFeed>,
    geom: PtzGeometry,
    rate_deg_s: f64,
    settle: Duration,
    /// The last grab.
    last: Option<Grabbed>,
}

/// A grab's aim, the head's read-back (pan, tilt in radians, zoom) and the
/// frame's size.
type Grabbed = (Aim, (f64, f64, f64), (u32, u32));

impl Camera for PtzCamera {
    fn grab(&mut self, aim: &Aim) -> Result<Frame, CameraFault> {
        let (pan, tilt, _) = self.geom.angles(aim.target_m);
        let zoom = self.geom.zoom.zoom_for_hfov(aim.hfov_rad);
        let fault = |what: &str, e: LinkError| CameraFault(format!("the head {what}: {e}"));
        self.head
            .move_to(pan.to_degrees(), tilt.to_degrees(), zoom, self.rate_deg_s)
            .map_err(|e| fault("refused the move", e))?;
        let (p, t, z) = self
            .head
            .position()
            .map_err(|e| fault("did not report its position", e))?;
        let since = Instant::now() + self.settle;
        let frame = self.feed.frame_after(since, self.settle + FRAME_WAIT)?;
        self.last = Some((
            *aim,
            (p.to_radians(), t.to_radians(), z),
            (frame.width, frame.height),
        ));
        Ok(Frame::clone(&frame))
    }

    fn view(&self, aim: &Aim) -> View {
        match &self.last {
            Some((a, (p, t, z), (w, h))) if a == aim => self.geom.view(*p, *t, *z, *w, *h),
            last => {
                let (w, h) = last.map_or((640, 480), |l| l.2);
                let (p, t, _) = self.geom.angles(aim.target_m);
                self.geom
                    .view(p, t, self.geom.zoom.zoom_for_hfov(aim.hfov_rad), w, h)
            }
        }
    }
}

/// A real PTZ camera as a [`Backend`]: observers that look through its
/// head and stream, localising on the map's surfaces.
pub struct PtzBackend {
    head: SharedHead,
    feed: Arc<FrameFeed>,
    geom: PtzGeometry,
    spec: PtzSpec,
    map: HomeMap,
    catalogue: Catalogue,
    /// A reader whose rounds go with each look, and its read model.
    rfid: Option<(Arc<Mutex<LlrpReader>>, RfidModel)>,
}

impl PtzBackend {
    /// The camera `spec` with `geom` (its mount), driving `head` and
    /// reading `feed`, finding objects of `catalogue` in `map`.
    pub fn new(
        head: SharedHead,
        feed: FrameFeed,
        geom: PtzGeometry,
        spec: PtzSpec,
        map: HomeMap,
        catalogue: Catalogue,
    ) -> Self {
        Self {
            head,
            feed: Arc::new(feed),
            geom,
            spec,
            map,
            catalogue,
            rfid: None,
        }
    }

    /// Adds an RFID reader of `model` (a fixed one at a doorway or shelf):
    /// a round with each look, fused as a likelihood over its field.
    pub fn with_rfid(mut self, reader: LlrpReader, model: RfidModel) -> Self {
        self.rfid = Some((Arc::new(Mutex::new(reader)), model));
        self
    }
}

impl Backend for PtzBackend {
    fn observer(
        &self,
        class: &str,
        _kind: AgentKind,
        grid: &Grid,
        _seed: u64,
        reads: RfidSink,
    ) -> Result<Box<dyn EvidenceObserver>, BackendError> {
        let look = self.catalogue.get(class)?.clone();
        let camera = PtzCamera {
            head: self.head.clone(),
            feed: self.feed.clone(),
            geom: self.geom.clone(),
            rate_deg_s: self.spec.pan_rate_deg_s,
            settle: Duration::from_secs_f64(self.spec.settle_s),
            last: None,
        };
        let mut obs = CameraObserver::new(camera, &look, self.map.clone(), Ranging::Surface)?
            .with_grid(grid.clone());
        if let Some((reader, model)) = &self.rfid {
            obs = obs.with_rfid(
                SharedReader::new(reader.clone(), reads),
                look.epc.clone(),
                *model,
            );
        }
        Ok(Box::new(obs))
    }

    fn sensors(&self, _kind: AgentKind) -> Vec<String> {
        let mut s = vec!["camera".to_string()];
        if self.rfid.is_some() {
            s.push("rfid".into());
        }
        s
    }
}
