//! The link's round trip, measured continuously: the smoothed estimate and
//! variation of RFC 6298 (TCP's retransmission timer), fed by every reply
//! (requests and probes alike), and the misses that make a remote
//! unreachable.

use serde::{Deserialize, Serialize};

use crate::{check_range, invalid, InvalidParam};

/// Settings of [`RoundTrip`] (every field defaults; unknown fields are
/// refused).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RttParams {
    /// Gain of the smoothed round trip (RFC 6298's α, 1/8).
    pub alpha: f64,
    /// Gain of the round trip's variation (RFC 6298's β, 1/4).
    pub beta: f64,
    /// The timeout before any sample, ms (RFC 6298: 1 s).
    pub initial_timeout_ms: f64,
    /// The shortest timeout, ms.
    pub min_timeout_ms: f64,
    /// The longest timeout, ms.
    pub max_timeout_ms: f64,
    /// Misses in a row after which the remote is unreachable until it
    /// answers again.
    pub unreachable_after: u32,
}

impl Default for RttParams {
    fn default() -> Self {
        Self {
            alpha: 0.125,
            beta: 0.25,
            initial_timeout_ms: 1000.0,
            min_timeout_ms: 200.0,
            max_timeout_ms: 10_000.0,
            unreachable_after: 3,
        }
    }
}

impl RttParams {
    /// Refuses a value out of range, naming it.
    pub fn validate(&self) -> Result<(), InvalidParam> {
        check_range("rtt.alpha", self.alpha, f64::MIN_POSITIVE, 1.0)?;
        check_range("rtt.beta", self.beta, f64::MIN_POSITIVE, 1.0)?;
        check_range("rtt.min_timeout_ms", self.min_timeout_ms, 1.0, 600_000.0)?;
        check_range(
            "rtt.max_timeout_ms",
            self.max_timeout_ms,
            self.min_timeout_ms,
            600_000.0,
        )?;
        check_range(
            "rtt.initial_timeout_ms",
            self.initial_timeout_ms,
            self.min_timeout_ms,
            self.max_timeout_ms,
        )?;
        if self.unreachable_after == 0 {
            return Err(invalid("rtt.unreachable_after", "must be at least 1"));
        }
        Ok(())
    }
}

/// The round trip to one remote.
#[derive(Debug, Clone, PartialEq)]
pub struct RoundTrip {
    params: RttParams,
    srtt_ms: Option<f64>,
    rttvar_ms: f64,
    misses: u32,
    samples: u64,
}

impl RoundTrip {
    /// No sample yet: unreachable until the first reply.
    pub fn new(params: RttParams) -> Result<Self, InvalidParam> {
        params.validate()?;
        Ok(Self {
            params,
            srtt_ms: None,
            rttvar_ms: 0.0,
            misses: 0,
            samples: 0,
        })
    }

    /// A reply that took `rtt_ms` (finite, not negative); the remote is
    /// reachable again.
    pub fn sample(&mut self, rtt_ms: f64) -> Result<(), InvalidParam> {
        if !(rtt_ms.is_finite() && rtt_ms >= 0.0) {
            return Err(invalid("rtt_ms", format!("{rtt_ms} is not a round trip")));
        }
        let RttParams { alpha, beta, .. } = self.params;
        match self.srtt_ms {
            None => {
                self.srtt_ms = Some(rtt_ms);
                self.rttvar_ms = rtt_ms / 2.0;
            }
            Some(s) => {
                self.rttvar_ms = (1.0 - beta) * self.rttvar_ms + beta * (s - rtt_ms).abs();
                self.srtt_ms = Some((1.0 - alpha) * s + alpha * rtt_ms);
            }
        }
        self.misses = 0;
        self.samples += 1;
        Ok(())
    }

    /// A request or probe that got no reply within [`Self::timeout_ms`].
    pub fn miss(&mut self) {
        self.misses = self.misses.saturating_add(1);
    }

    /// The smoothed round trip, ms; none before the first reply.
    pub fn srtt_ms(&self) -> Option<f64> {
        self.srtt_ms
    }

    /// The round trip's smoothed variation, ms.
    pub fn rttvar_ms(&self) -> f64 {
        self.rttvar_ms
    }

    /// How long to wait for a reply before counting a miss, ms: the
    /// smoothed round trip and four variations (RFC 6298), within the
    /// settings' bounds; doubled for each miss in a row (back-off).
    pub fn timeout_ms(&self) -> f64 {
        let base = match self.srtt_ms {
            None => self.params.initial_timeout_ms,
            Some(s) => s + 4.0 * self.rttvar_ms,
        };
        let backed_off = base * 2f64.powi(self.misses.min(16) as i32);
        backed_off.clamp(self.params.min_timeout_ms, self.params.max_timeout_ms)
    }

    /// Whether the remote has answered and has not missed
    /// [`RttParams::unreachable_after`] times in a row since.
    pub fn reachable(&self) -> bool {
        self.srtt_ms.is_some() && self.misses < self.params.unreachable_after
    }

    /// Misses in a row.
    pub fn misses(&self) -> u32 {
        self.misses
    }

    /// Replies measured.
    pub fn samples(&self) -> u64 {
        self.samples
    }
}

#[cfg(test)]
mod tests;
