//! The decision for one request (see the crate's docs for the rule).

use std::fmt;

use serde::{Deserialize, Serialize};

use crate::budget::{Budget, BudgetParams};
use crate::gain::{Accuracy, AccuracyParams};
use crate::rtt::{RoundTrip, RttParams};
use crate::{check_range, InvalidParam};

/// Settings of the policy (every field defaults; unknown fields are
/// refused), as a node's or the gateway's config file gives them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PolicyParams {
    /// The least expected gain in the chance of a right answer a remote
    /// request must bring, [0, 1].
    pub min_gain: f64,
    /// The longest smoothed round trip a request may go over, ms.
    pub max_rtt_ms: f64,
    /// The most of the node's radio energy a whole certain gain (1.0) is
    /// worth, mJ: a request expected to gain 0.2 may cost a fifth of it.
    pub max_radio_mj_per_gain: f64,
    /// The node's radio energy per byte sent, µJ (its energy model's
    /// `radio_tx_uj_per_byte`; 0 for a node on mains power).
    pub radio_uj_per_byte: f64,
    /// The home's budget of remote requests.
    pub budget: BudgetParams,
    /// The round trip's estimator.
    pub rtt: RttParams,
    /// The recognisers' accuracies.
    pub accuracy: AccuracyParams,
}

impl Default for PolicyParams {
    fn default() -> Self {
        Self {
            min_gain: 0.1,
            max_rtt_ms: 2000.0,
            max_radio_mj_per_gain: 500.0,
            radio_uj_per_byte: 0.0,
            budget: BudgetParams::default(),
            rtt: RttParams::default(),
            accuracy: AccuracyParams::default(),
        }
    }
}

impl PolicyParams {
    /// Refuses a value out of range, naming it.
    pub fn validate(&self) -> Result<(), InvalidParam> {
        check_range("min_gain", self.min_gain, 0.0, 1.0)?;
        check_range("max_rtt_ms", self.max_rtt_ms, 0.0, 600_000.0)?;
        check_range(
            "max_radio_mj_per_gain",
            self.max_radio_mj_per_gain,
            0.0,
            1e9,
        )?;
        check_range("radio_uj_per_byte", self.radio_uj_per_byte, 0.0, 1e6)?;
        self.budget.validate()?;
        self.rtt.validate()?;
        self.accuracy.validate()
    }
}

/// One request to decide.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Request<'a> {
    /// The home it is for (its budget).
    pub home: &'a str,
    /// Now, on the caller's clock, ns.
    pub now_ns: u64,
    /// The local recogniser's best score in [0, 1]; none when it discarded
    /// the region.
    pub confidence: Option<f64>,
    /// What the request would send, bytes.
    pub bytes: usize,
}

/// Why a request stays local.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Local {
    /// The remote would not add enough.
    SmallGain {
        /// Expected gain.
        gain: f64,
        /// The least worth a request.
        min_gain: f64,
    },
    /// The remote has not answered, or missed too often.
    Unreachable {
        /// Misses in a row.
        misses: u32,
    },
    /// The link is too slow.
    SlowLink {
        /// Smoothed round trip, ms.
        rtt_ms: f64,
        /// The longest allowed.
        max_rtt_ms: f64,
    },
    /// The radio would cost more than the gain is worth.
    Energy {
        /// What sending would cost, mJ.
        radio_mj: f64,
        /// What the gain is worth, mJ.
        worth_mj: f64,
    },
    /// The home's budget for the window is spent.
    Budget {
        /// Requests per window.
        requests: u32,
        /// The window, s.
        window_s: f64,
    },
}

/// What to do with one request, and why.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Decision {
    /// Send it to the remote (one request of the home's budget is spent).
    Remote {
        /// Expected gain in the chance of a right answer.
        gain: f64,
        /// Smoothed round trip, ms.
        rtt_ms: f64,
        /// The node's radio energy for it, mJ.
        radio_mj: f64,
    },
    /// Answer locally.
    Local(Local),
}

impl Decision {
    /// Whether the request goes remote.
    pub fn is_remote(&self) -> bool {
        matches!(self, Decision::Remote { .. })
    }

    /// The reason in one word, for counters and logs.
    pub fn reason(&self) -> &'static str {
        match self {
            Decision::Remote { .. } => "pays",
            Decision::Local(Local::SmallGain { .. }) => "small_gain",
            Decision::Local(Local::Unreachable { .. }) => "unreachable",
            Decision::Local(Local::SlowLink { .. }) => "slow_link",
            Decision::Local(Local::Energy { .. }) => "energy",
            Decision::Local(Local::Budget { .. }) => "budget",
        }
    }
}

impl fmt::Display for Decision {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            Decision::Remote {
                gain,
                rtt_ms,
                radio_mj,
            } => write!(
                f,
                "remote: expected gain {gain:.2}, round trip {rtt_ms:.0} ms, radio {radio_mj:.2} mJ"
            ),
            Decision::Local(Local::SmallGain { gain, min_gain }) => {
                write!(f, "local: expected gain {gain:.2} is under {min_gain:.2}")
            }
            Decision::Local(Local::Unreachable { misses }) => {
                write!(
                    f,
                    "local: the remote is unreachable ({misses} misses in a row)"
                )
            }
            Decision::Local(Local::SlowLink { rtt_ms, max_rtt_ms }) => write!(
                f,
                "local: round trip {rtt_ms:.0} ms is over {max_rtt_ms:.0} ms"
            ),
            Decision::Local(Local::Energy { radio_mj, worth_mj }) => write!(
                f,
                "local: the radio would cost {radio_mj:.2} mJ, the gain is worth {worth_mj:.2} mJ"
            ),
            Decision::Local(Local::Budget { requests, window_s }) => write!(
                f,
                "local: the home's {requests} remote requests per {window_s:.0} s are spent"
            ),
        }
    }
}

/// The policy with what it has learnt: the link's round trip, the
/// recognisers' accuracies and each home's spent budget.
#[derive(Debug, Clone, PartialEq)]
pub struct Policy {
    params: PolicyParams,
    rtt: RoundTrip,
    accuracy: Accuracy,
    budget: Budget,
}

impl Policy {
    /// A policy with nothing learnt yet (so the remote is unreachable until
    /// its first reply).
    pub fn new(params: PolicyParams) -> Result<Self, InvalidParam> {
        params.validate()?;
        Ok(Self {
            params,
            rtt: RoundTrip::new(params.rtt)?,
            accuracy: Accuracy::new(params.accuracy)?,
            budget: Budget::new(params.budget)?,
        })
    }

    /// Its settings.
    pub fn params(&self) -> &PolicyParams {
        &self.params
    }

    /// The link's round trip.
    pub fn rtt(&self) -> &RoundTrip {
        &self.rtt
    }

    /// The link's round trip, to feed replies and misses.
    pub fn rtt_mut(&mut self) -> &mut RoundTrip {
        &mut self.rtt
    }

    /// The recognisers' accuracies.
    pub fn accuracy(&self) -> &Accuracy {
        &self.accuracy
    }

    /// The recognisers' accuracies, to feed outcomes.
    pub fn accuracy_mut(&mut self) -> &mut Accuracy {
        &mut self.accuracy
    }

    /// Requests `home` may still make at `now_ns`.
    pub fn remaining(&mut self, home: &str, now_ns: u64) -> u32 {
        self.budget.remaining(home, now_ns)
    }

    /// Decides `req`; a remote decision spends one of its home's requests.
    /// A confidence outside [0, 1] is refused by name.
    pub fn decide(&mut self, req: &Request<'_>) -> Result<Decision, InvalidParam> {
        let p = self.params;
        let gain = self.accuracy.expected_gain(req.confidence)?;
        if gain < p.min_gain || gain <= 0.0 {
            return Ok(Decision::Local(Local::SmallGain {
                gain,
                min_gain: p.min_gain,
            }));
        }
        let rtt_ms = match self.rtt.srtt_ms() {
            Some(r) if self.rtt.reachable() => r,
            _ => {
                return Ok(Decision::Local(Local::Unreachable {
                    misses: self.rtt.misses(),
                }))
            }
        };
        if rtt_ms > p.max_rtt_ms {
            return Ok(Decision::Local(Local::SlowLink {
                rtt_ms,
                max_rtt_ms: p.max_rtt_ms,
            }));
        }
        let radio_mj = req.bytes as f64 * p.radio_uj_per_byte / 1000.0;
        let worth_mj = gain * p.max_radio_mj_per_gain;
        if radio_mj > worth_mj {
            return Ok(Decision::Local(Local::Energy { radio_mj, worth_mj }));
        }
        if !self.budget.try_spend(req.home, req.now_ns) {
            return Ok(Decision::Local(Local::Budget {
                requests: p.budget.requests,
                window_s: p.budget.window_s,
            }));
        }
        Ok(Decision::Remote {
            gain,
            rtt_ms,
            radio_mj,
        })
    }
}

#[cfg(test)]
mod tests;
