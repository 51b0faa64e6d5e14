//! Part-1 side of the wake protocol: batch still-object detections and decide
//! when to wake the high-power Part-2 (iMote2 + Enalab).
//!
//! Part-1 pushes each detection into a [`WakeBatcher`] and polls it. Part-2 is
//! woken when `batch` detections are pending ([`Reason::Batch`]), when the
//! oldest pending detection has waited `timeout_s` ([`Reason::Timeout`]), or
//! at once when a query for a crop or image arrives ([`Reason::Query`]).
//! [`WakeBatcher::next_deadline_ns`] tells the node how long it may sleep.
//!
//! Time is passed in as `now_ns` (nanoseconds on any monotonic base). A clock
//! that goes backwards is treated as no time having passed.

use std::collections::VecDeque;

use serde::{Deserialize, Serialize};

/// Errors of the wake batcher.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum WakeError {
    /// `batch` was 0.
    #[error("wake batch must be >= 1")]
    ZeroBatch,
    /// `timeout_s` was not finite and strictly positive.
    #[error("wake timeout must be finite and > 0 s, got {0}")]
    InvalidTimeout(f64),
}

/// Parameters of a [`WakeBatcher`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WakeParams {
    /// Pending detections that trigger a wake-up (≥ 1). Dissertation: 4.
    pub batch: u32,
    /// Longest time the oldest pending detection may wait, s (finite, > 0).
    pub timeout_s: f64,
}

impl Default for WakeParams {
    fn default() -> Self {
        Self {
            batch: 4,
            timeout_s: 120.0,
        }
    }
}

impl WakeParams {
    /// Checks `batch >= 1` and a finite, positive `timeout_s`.
    pub fn validate(&self) -> Result<(), WakeError> {
        if self.batch == 0 {
            return Err(WakeError::ZeroBatch);
        }
        if !(self.timeout_s.is_finite() && self.timeout_s > 0.0) {
            return Err(WakeError::InvalidTimeout(self.timeout_s));
        }
        Ok(())
    }

    /// The timeout in whole nanoseconds (at least 1; saturating for huge
    /// values).
    #[must_use]
    pub fn timeout_ns(&self) -> u64 {
        // Float-to-int `as` saturates (and maps NaN to 0), so this cannot
        // panic; validated timeouts are finite and > 0.
        let ns = (self.timeout_s * 1e9).ceil() as u64;
        ns.max(1)
    }
}

/// Why Part-2 is being woken.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Reason {
    /// `batch` detections were pending.
    Batch,
    /// The oldest pending detection waited `timeout_s` (fewer than `batch`
    /// items).
    Timeout,
    /// A query for a crop or image arrived; whatever was pending comes along.
    Query,
}

/// A wake-up of Part-2 with the detections it should process.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Wake<T> {
    /// The pending detections handed over, oldest first.
    pub items: Vec<T>,
    /// Why the wake-up happens.
    pub reason: Reason,
    /// The (monotonised) time of the wake-up, ns.
    pub at_ns: u64,
}

/// Collects detections on Part-1 and decides when to wake Part-2.
#[derive(Debug, Clone)]
pub struct WakeBatcher<T> {
    params: WakeParams,
    timeout_ns: u64,
    pending: VecDeque<(T, u64)>,
    last_ns: u64,
}

impl<T> WakeBatcher<T> {
    /// A batcher with the given parameters (refused if they fail
    /// [`WakeParams::validate`]).
    pub fn new(params: WakeParams) -> Result<Self, WakeError> {
        params.validate()?;
        Ok(Self {
            params,
            timeout_ns: params.timeout_ns(),
            pending: VecDeque::new(),
            last_ns: 0,
        })
    }

    /// The parameters in force.
    #[must_use]
    pub fn params(&self) -> WakeParams {
        self.params
    }

    /// Monotonises the clock: a time earlier than one already seen counts
    /// as that earlier-seen time.
    fn observe(&mut self, now_ns: u64) -> u64 {
        self.last_ns = self.last_ns.max(now_ns);
        self.last_ns
    }

    fn batch_len(&self) -> usize {
        usize::try_from(self.params.batch).unwrap_or(usize::MAX)
    }

    /// Adds a detection seen at `now_ns`.
    pub fn push(&mut self, item: T, now_ns: u64) {
        let t = self.observe(now_ns);
        self.pending.push_back((item, t));
    }

    /// Returns a wake-up if one is due at `now_ns`: [`Reason::Batch`] when at
    /// least `batch` detections are pending (all pending ones are handed
    /// over), else [`Reason::Timeout`] when the oldest has waited at least
    /// `timeout_s`; otherwise `None`.
    pub fn poll(&mut self, now_ns: u64) -> Option<Wake<T>> {
        let now = self.observe(now_ns);
        let reason = if self.pending.len() >= self.batch_len() {
            Reason::Batch
        } else {
            let (_, oldest) = self.pending.front()?;
            if now.saturating_sub(*oldest) >= self.timeout_ns {
                Reason::Timeout
            } else {
                return None;
            }
        };
        Some(self.drain(reason, now))
    }

    /// Wakes Part-2 at once for a query, handing over whatever is pending
    /// (possibly nothing).
    pub fn wake_for_query(&mut self, now_ns: u64) -> Wake<T> {
        let now = self.observe(now_ns);
        self.drain(Reason::Query, now)
    }

    fn drain(&mut self, reason: Reason, at_ns: u64) -> Wake<T> {
        Wake {
            items: self.pending.drain(..).map(|(item, _)| item).collect(),
            reason,
            at_ns,
        }
    }

    /// Number of detections waiting.
    #[must_use]
    pub fn pending(&self) -> usize {
        self.pending.len()
    }

    /// The pending detections, oldest first.
    pub fn pending_items(&self) -> impl Iterator<Item = &T> {
        self.pending.iter().map(|(item, _)| item)
    }

    /// When the next wake-up falls due, ns, so the node can sleep until then:
    /// `None` with nothing pending; the latest time seen (i.e. now) when a
    /// full batch is already pending; else the oldest detection's time plus
    /// the timeout (saturating: within `timeout_s` of `u64::MAX` the
    /// returned `u64::MAX` may come before the timeout has really passed, so
    /// a node should still poll after waking).
    #[must_use]
    pub fn next_deadline_ns(&self) -> Option<u64> {
        let (_, oldest) = self.pending.front()?;
        if self.pending.len() >= self.batch_len() {
            Some(self.last_ns)
        } else {
            Some(oldest.saturating_add(self.timeout_ns))
        }
    }
}

#[cfg(test)]
mod tests;
