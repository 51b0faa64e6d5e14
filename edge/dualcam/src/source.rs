//! Frame sources: OpenCV `VideoCapture` on a V4L2 device, a video file or
//! a network stream (RTSP, HTTP).
//!
//! A file plays by its own timestamps and ends; a live source is stamped by
//! the injected clock and may fail, in which case [`FrameSource::next`]
//! returns [`SourceError::Lost`] and the caller reopens it with backoff.
//! Frames that decode empty, have another pixel type, or suddenly another
//! size than the stream's first are skipped and counted, never fed on.

use std::path::PathBuf;

use opencv::core::{self, Mat, Size};
use opencv::prelude::*;
use opencv::videoio::{self, VideoCapture};
use serde::Serialize;
use thiserror::Error;

/// Where frames come from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum SourceSpec {
    /// A V4L2 camera by index (`/dev/video<N>`, or `v4l2:<N>`).
    Device(i32),
    /// A video file, played by its own timestamps as fast as possible.
    File(PathBuf),
    /// A network stream (`rtsp://`, `rtsps://`, `http://`, `https://`).
    Url(String),
}

impl SourceSpec {
    /// Parses a `--source` argument.
    pub fn parse(s: &str) -> Result<Self, SourceError> {
        let s = s.trim();
        if s.is_empty() {
            return Err(SourceError::Spec("is empty".into()));
        }
        let index = |n: &str| {
            n.parse::<i32>()
                .ok()
                .filter(|i| (0..=63).contains(i))
                .ok_or_else(|| {
                    SourceError::Spec(format!("`{s}`: `{n}` is not a device number 0..63"))
                })
        };
        if let Some(n) = s.strip_prefix("/dev/video") {
            return index(n).map(SourceSpec::Device);
        }
        if let Some(n) = s.strip_prefix("v4l2:") {
            return index(n).map(SourceSpec::Device);
        }
        let lower = s.to_ascii_lowercase();
        if ["rtsp://", "rtsps://", "http://", "https://"]
            .iter()
            .any(|p| lower.starts_with(p))
        {
            return Ok(SourceSpec::Url(s.to_string()));
        }
        if lower.contains("://") {
            return Err(SourceError::Spec(format!(
                "`{s}`: unknown scheme; expected rtsp://, http(s)://, /dev/videoN, v4l2:N or a file"
            )));
        }
        Ok(SourceSpec::File(PathBuf::from(s)))
    }

    /// Whether it is live (may fail and come back) rather than a file.
    pub fn is_live(&self) -> bool {
        !matches!(self, SourceSpec::File(_))
    }
}

impl std::fmt::Display for SourceSpec {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SourceSpec::Device(i) => write!(f, "/dev/video{i}"),
            SourceSpec::File(p) => write!(f, "{}", p.display()),
            SourceSpec::Url(u) => f.write_str(u),
        }
    }
}

/// Why a source gave no frame.
#[derive(Debug, Error)]
pub enum SourceError {
    /// The `--source` argument is malformed.
    #[error("source {0}")]
    Spec(String),
    /// The source could not be opened.
    #[error("cannot open {source_name}: {detail}")]
    Open {
        /// The source.
        source_name: String,
        /// Why.
        detail: String,
    },
    /// A live source stopped delivering frames.
    #[error("{0} stopped delivering frames")]
    Lost(String),
    /// OpenCV refused.
    #[error("OpenCV: {0}")]
    OpenCv(#[from] opencv::Error),
}

/// One frame and when it was taken.
#[derive(Debug)]
pub struct Frame {
    /// 8-bit BGR.
    pub bgr: Mat,
    /// UNIX time, ns: the file's own timestamp offset from its start
    /// stamp, or the clock's for a live source.
    pub stamp_ns: u64,
}

/// Counters of a source.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct SourceStats {
    /// Frames delivered.
    pub frames: u64,
    /// Frames skipped: empty or of another pixel type.
    pub corrupt: u64,
    /// Frames skipped: of another size than the stream's first.
    pub resized: u64,
    /// Times the source was (re)opened.
    pub opens: u64,
}

/// Anything that yields frames: a camera, a file, the simulator.
pub trait FrameSource {
    /// The next frame; `Ok(None)` at the end of a file.
    fn next(&mut self) -> Result<Option<Frame>, SourceError>;
    /// Its counters.
    fn stats(&self) -> SourceStats;
    /// Reopens a live source after [`SourceError::Lost`].
    fn reopen(&mut self) -> Result<(), SourceError>;
    /// What it is, for logs and status.
    fn describe(&self) -> String;
}

/// A clock giving UNIX time in ns.
pub type Clock = Box<dyn Fn() -> u64 + Send>;

/// An OpenCV `VideoCapture` source.
pub struct CaptureSource {
    spec: SourceSpec,
    cap: VideoCapture,
    size: Option<Size>,
    stats: SourceStats,
    clock: Clock,
    start_ns: u64,
    last_file_ns: u64,
    /// Consecutive failed reads of a live source before it counts as lost.
    lost_after: u32,
    failures: u32,
}

impl std::fmt::Debug for CaptureSource {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CaptureSource")
            .field("spec", &self.spec)
            .field("stats", &self.stats)
            .finish()
    }
}

impl CaptureSource {
    /// Opens `spec`. A file's frames are stamped by its own offsets from a
    /// start set so that its last frame falls at `clock()` when opened.
    pub fn open(spec: SourceSpec, clock: Clock) -> Result<Self, SourceError> {
        let start_ns = clock();
        let mut s = Self {
            spec,
            cap: VideoCapture::default()?,
            size: None,
            stats: SourceStats::default(),
            clock,
            start_ns,
            last_file_ns: 0,
            lost_after: 3,
            failures: 0,
        };
        s.open_capture()?;
        Ok(s)
    }

    fn open_capture(&mut self) -> Result<(), SourceError> {
        let name = self.spec.to_string();
        let ok = match &self.spec {
            SourceSpec::Device(i) => self.cap.open(*i, videoio::CAP_V4L2)?,
            SourceSpec::File(p) => {
                if !p.is_file() {
                    return Err(SourceError::Open {
                        source_name: name,
                        detail: "no such file".into(),
                    });
                }
                self.cap
                    .open_file(&*p.to_string_lossy(), videoio::CAP_ANY)?
            }
            SourceSpec::Url(u) => self.cap.open_file(u, videoio::CAP_FFMPEG)?,
        };
        if !ok || !self.cap.is_opened()? {
            return Err(SourceError::Open {
                source_name: name,
                detail:
                    "OpenCV could not open it (no such device, unsupported format, or unreachable)"
                        .into(),
            });
        }
        self.stats.opens += 1;
        self.failures = 0;
        if let SourceSpec::File(_) = self.spec {
            // A file is played as the recent past: its last frame is now.
            let frames = self.cap.get(videoio::CAP_PROP_FRAME_COUNT).unwrap_or(0.0);
            let fps = self.cap.get(videoio::CAP_PROP_FPS).unwrap_or(0.0);
            if frames > 0.0 && fps > 0.0 && (frames / fps).is_finite() {
                self.start_ns = (self.clock)().saturating_sub((frames / fps * 1e9) as u64);
            }
        }
        Ok(())
    }
}

impl FrameSource for CaptureSource {
    fn next(&mut self) -> Result<Option<Frame>, SourceError> {
        loop {
            let mut m = Mat::default();
            let got = self.cap.read(&mut m).unwrap_or(false);
            if !got {
                if !self.spec.is_live() {
                    // A file ends when it no longer reads; a corrupt frame
                    // in the middle still advances the position.
                    let pos = self.cap.get(videoio::CAP_PROP_POS_FRAMES).unwrap_or(0.0);
                    let count = self.cap.get(videoio::CAP_PROP_FRAME_COUNT).unwrap_or(0.0);
                    if count > 0.0 && pos + 1.0 < count {
                        self.stats.corrupt += 1;
                        self.failures += 1;
                        if self.failures > 50 {
                            return Ok(None);
                        }
                        continue;
                    }
                    return Ok(None);
                }
                self.failures += 1;
                self.stats.corrupt += 1;
                if self.failures >= self.lost_after {
                    return Err(SourceError::Lost(self.spec.to_string()));
                }
                continue;
            }
            if m.empty() || m.typ() != core::CV_8UC3 {
                self.stats.corrupt += 1;
                self.failures += 1;
                if self.spec.is_live() && self.failures >= self.lost_after {
                    return Err(SourceError::Lost(self.spec.to_string()));
                }
                continue;
            }
            self.failures = 0;
            let size = m.size()?;
            match self.size {
                None => self.size = Some(size),
                Some(s) if s != size => {
                    self.stats.resized += 1;
                    continue;
                }
                Some(_) => {}
            }
            let stamp_ns = if self.spec.is_live() {
                (self.clock)()
            } else {
                let ms = self.cap.get(videoio::CAP_PROP_POS_MSEC).unwrap_or(0.0);
                let off = if ms.is_finite() && ms >= 0.0 {
                    (ms * 1e6) as u64
                } else {
                    0
                };
                // Timestamps never run backwards, whatever the container says.
                self.last_file_ns = self.last_file_ns.max(off);
                self.start_ns + self.last_file_ns
            };
            self.stats.frames += 1;
            return Ok(Some(Frame { bgr: m, stamp_ns }));
        }
    }

    fn stats(&self) -> SourceStats {
        self.stats
    }

    fn reopen(&mut self) -> Result<(), SourceError> {
        let _ = self.cap.release();
        self.size = None;
        self.open_capture()
    }

    fn describe(&self) -> String {
        self.spec.to_string()
    }
}

#[cfg(test)]
mod tests;
