//! Real cameras through OpenCV as a node's frame source: one source
//! downscaled for the low-power part, or two sources.

use homeseek_dualcam::image::resized;
use homeseek_dualcam::node_source::NodeSource;
use homeseek_dualcam::source::{
    CaptureSource, Clock, Frame, FrameSource, SourceError, SourceSpec, SourceStats,
};
use opencv::prelude::*;

/// Real cameras through OpenCV.
pub struct CaptureNode {
    high: CaptureSource,
    low: Option<CaptureSource>,
    low_px: [u32; 2],
    sampling_ns: u64,
    last_sample_ns: Option<u64>,
    latest_high: Option<Frame>,
    describe: String,
    live: bool,
}

impl std::fmt::Debug for CaptureNode {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.describe)
    }
}

impl CaptureNode {
    /// The high-power part reads `high`; the low-power part reads `low`,
    /// or `high` downscaled to `low_px` when there is no `low`. A sample is
    /// taken every `sampling_s` of the source's time.
    pub fn open(
        high: SourceSpec,
        low: Option<SourceSpec>,
        low_px: [u32; 2],
        sampling_s: f64,
        clock: impl Fn() -> u64 + Send + Clone + 'static,
    ) -> Result<Self, SourceError> {
        if !(sampling_s.is_finite() && sampling_s >= 0.0) {
            return Err(SourceError::Spec(format!(
                "sampling interval {sampling_s} s is not ≥ 0"
            )));
        }
        let describe = match &low {
            Some(l) => format!("high {high}, low {l}"),
            None => format!(
                "{high} (low-power part downscaled to {}x{})",
                low_px[0], low_px[1]
            ),
        };
        let live = high.is_live();
        let c: Clock = Box::new(clock.clone());
        let high = CaptureSource::open(high, c)?;
        let low = match low {
            Some(l) => Some(CaptureSource::open(l, Box::new(clock))?),
            None => None,
        };
        Ok(Self {
            high,
            low,
            low_px,
            sampling_ns: (sampling_s * 1e9) as u64,
            last_sample_ns: None,
            latest_high: None,
            describe,
            live,
        })
    }

    fn due(&mut self, stamp_ns: u64) -> bool {
        match self.last_sample_ns {
            Some(t) if stamp_ns < t.saturating_add(self.sampling_ns) => false,
            _ => {
                self.last_sample_ns = Some(stamp_ns);
                true
            }
        }
    }
}

impl NodeSource for CaptureNode {
    fn next_low(&mut self) -> Result<Option<Frame>, SourceError> {
        loop {
            match &mut self.low {
                Some(low) => {
                    let Some(f) = low.next()? else {
                        return Ok(None);
                    };
                    if self.due(f.stamp_ns) {
                        let m = resized(&f.bgr, self.low_px[0] as i32, self.low_px[1] as i32)
                            .map_err(|e| SourceError::Spec(e.to_string()))?;
                        return Ok(Some(Frame {
                            bgr: m,
                            stamp_ns: f.stamp_ns,
                        }));
                    }
                }
                None => {
                    let Some(f) = self.high.next()? else {
                        return Ok(None);
                    };
                    if self.due(f.stamp_ns) {
                        let m = resized(&f.bgr, self.low_px[0] as i32, self.low_px[1] as i32)
                            .map_err(|e| SourceError::Spec(e.to_string()))?;
                        let stamp_ns = f.stamp_ns;
                        self.latest_high = Some(f);
                        return Ok(Some(Frame { bgr: m, stamp_ns }));
                    }
                }
            }
        }
    }

    fn capture_high(&mut self) -> Result<Frame, SourceError> {
        if self.low.is_none() {
            if let Some(f) = &self.latest_high {
                return Ok(Frame {
                    bgr: f.bgr.try_clone()?,
                    stamp_ns: f.stamp_ns,
                });
            }
        }
        self.high
            .next()?
            .ok_or_else(|| SourceError::Lost(self.high.describe()))
    }

    fn reopen(&mut self) -> Result<(), SourceError> {
        self.high.reopen()?;
        if let Some(l) = &mut self.low {
            l.reopen()?;
        }
        self.last_sample_ns = None;
        Ok(())
    }

    fn stats(&self) -> SourceStats {
        let mut s = self.high.stats();
        if let Some(l) = &self.low {
            let o = l.stats();
            s.frames += o.frames;
            s.corrupt += o.corrupt;
            s.resized += o.resized;
            s.opens += o.opens;
        }
        s
    }

    fn describe(&self) -> String {
        self.describe.clone()
    }

    fn is_live(&self) -> bool {
        self.live
    }
}
