//! Whether a request goes to a remote resource or stays local: the
//! "opportunistic escalation" the product is named for, as one pure policy
//! (no zenoh, no runtime, no clock of its own: every time is passed in).
//!
//! A request (today: a region the node's Algorithm 1 was unsure of, to be
//! recognised again by the cloud) goes remote only when all of these hold,
//! checked in this order so that the reason given is the first that fails:
//!
//! 1. the **expected gain** in the chance of a right answer, the remote's
//!    accuracy less the local recogniser's at this confidence
//!    ([`gain::Accuracy`], learnt from outcomes), is at least
//!    [`PolicyParams::min_gain`];
//! 2. the remote is **reachable** and its smoothed **round trip**
//!    ([`rtt::RoundTrip`], RFC 6298) is at most
//!    [`PolicyParams::max_rtt_ms`];
//! 3. the node's **radio energy** for the request's bytes is at most what
//!    that gain is worth ([`PolicyParams::max_radio_mj_per_gain`]);
//! 4. the home's **budget** of remote requests in the current window
//!    ([`budget::Budget`]) is not spent.
//!
//! The [`Decision`] says which, with its numbers, for logs and for
//! `homeseek nodes`. The same seam will choose among other remote
//! resources: nothing here knows what the request is.
//!
//! Where several remote workers can answer, [`rendezvous`] ranks them for
//! each request, the same way in every sender.

pub mod budget;
pub mod gain;
pub mod policy;
pub mod rendezvous;
pub mod rtt;

pub use policy::{Decision, Local, Policy, PolicyParams, Request};

use thiserror::Error;

/// A setting or an input out of its range, naming it.
#[derive(Debug, Clone, PartialEq, Error)]
#[error("{field}: {detail}")]
pub struct InvalidParam {
    /// The field or input at fault.
    pub field: String,
    /// What is wrong with it.
    pub detail: String,
}

pub(crate) fn invalid(field: impl Into<String>, detail: impl Into<String>) -> InvalidParam {
    InvalidParam {
        field: field.into(),
        detail: detail.into(),
    }
}

/// Refuses a value that is not finite or lies outside `lo..=hi`.
pub(crate) fn check_range(field: &str, v: f64, lo: f64, hi: f64) -> Result<(), InvalidParam> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(invalid(field, format!("{v} is not in [{lo}, {hi}]")))
    }
}
