//! Messages of a sensor edge about itself, by direction:
//!
//! - `edge_to_all`: [`EdgeStatus`] (`edge/<node>/status`, put on every
//!   change and served as a queryable): whether its camera is delivering,
//!   what it has seen, and the energy its parts have spent (section 4.6.1).
//!
//! Every decoder validates ranges and sizes and names the field at fault.

use serde::{Deserialize, Serialize};

use crate::codec::{self, messages, range, short, Checks, Wire};
use crate::error::WireError;
use crate::ids::Id;

/// Most energy states an [`EdgeStatus`] may list.
pub const MAX_ENERGY_STATES: usize = 32;

messages!(EdgeStatus);

/// Energy one state of a node's parts has used.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StateEnergy {
    /// The state (`cyclops_sleep`, `imote2_recognise`, ...).
    pub state: String,
    /// Energy, mJ.
    pub mj: f64,
}

/// `homeseek/<home>/edge/<node>/status`: a sensor edge's health and energy.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EdgeStatus {
    /// The node (must equal the key's `<node>`).
    pub node: Id,
    /// When, UNIX ns.
    pub stamp_ns: u64,
    /// Whether its camera is delivering frames.
    pub available: bool,
    /// Its frame source, as configured.
    pub source: String,
    /// Why it is unavailable, when it is.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<String>,
    /// Low-power frames processed.
    pub frames: u64,
    /// Frames skipped: corrupt, empty or suddenly of another size.
    pub skipped: u64,
    /// Times the source was reopened after failing.
    pub reopens: u64,
    /// Placements reported.
    pub placed: u64,
    /// Removals reported.
    pub taken: u64,
    /// Detections waiting for the high-power part.
    pub pending: u64,
    /// Times the high-power part woke.
    pub wakes: u64,
    /// Crops and scenes it keeps.
    pub stored: u64,
    /// Clusters of its recogniser (0: it only detects).
    pub clusters: u64,
    /// TH_tag in force.
    pub th_tag: f64,
    /// Energy spent since start, mJ.
    pub energy_mj: f64,
    /// Average power since start, mW.
    pub average_mw: f64,
    /// Battery left, 0..1, when a budget is set.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub remaining: Option<f64>,
    /// Energy by state.
    pub by_state: Vec<StateEnergy>,
    /// The node's clock when it sent this, UNIX ns (`stamp_ns` is when the
    /// status last changed): for clock skew.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sent_ns: Option<u64>,
    /// Free space on the disk holding its ring of crops and scenes, bytes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub disk_free_bytes: Option<u64>,
    /// The version of the cloud's model the node recognises with (its
    /// feedback may have refined it since); absent for a model of its own.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model_version: Option<u64>,
    /// Why the last model the cloud offered was refused (the node kept its
    /// own), naming the version and the field at fault.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub model_refused: Option<String>,
}

impl Wire for EdgeStatus {
    fn validate(&mut self, c: &mut Checks<'_>) -> Result<(), WireError> {
        c.stamp("stamp_ns", self.stamp_ns)?;
        short("source", &self.source, 512)?;
        if let Some(reason) = &self.reason {
            short("reason", reason, 1024)?;
        }
        range("th_tag", self.th_tag, 0.0, 10.0)?;
        range("energy_mj", self.energy_mj, 0.0, f64::MAX)?;
        range("average_mw", self.average_mw, 0.0, f64::MAX)?;
        if let Some(r) = self.remaining {
            range("remaining", r, 0.0, 1.0)?;
        }
        if let Some(r) = &self.model_refused {
            short("model_refused", r, 1024)?;
        }
        if self.model_version == Some(0) {
            return Err(codec::bad(
                "model_version",
                "is 0; the cloud's versions start at 1",
            ));
        }
        codec::at_most("by_state", self.by_state.len(), MAX_ENERGY_STATES)?;
        for (i, s) in self.by_state.iter().enumerate() {
            short(&format!("by_state[{i}].state"), &s.state, 64)?;
            range(format!("by_state[{i}].mj"), s.mj, 0.0, f64::MAX)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::{DecodeCtx, Message};

    fn status() -> EdgeStatus {
        EdgeStatus {
            node: Id::new("cam1").unwrap(),
            stamp_ns: 1_700_000_000_000_000_000,
            available: false,
            source: "/dev/video0".into(),
            reason: Some("/dev/video0 stopped delivering frames".into()),
            frames: 10,
            skipped: 1,
            reopens: 2,
            placed: 3,
            taken: 1,
            pending: 0,
            wakes: 2,
            stored: 3,
            clusters: 5,
            th_tag: 0.3,
            energy_mj: 1234.5,
            average_mw: 4.2,
            remaining: Some(0.9),
            by_state: vec![StateEnergy {
                state: "cyclops_sleep".into(),
                mj: 10.0,
            }],
            sent_ns: Some(1),
            disk_free_bytes: Some(1 << 30),
            model_version: Some(2),
            model_refused: None,
        }
    }

    #[test]
    fn status_round_trips_and_bad_values_are_named() {
        let s = status();
        let back = EdgeStatus::decode(&s.encode(), &DecodeCtx::trusting()).unwrap();
        assert_eq!(back.msg, s);
        let mut bad = status();
        bad.remaining = Some(1.5);
        let e = EdgeStatus::decode(&bad.encode(), &DecodeCtx::trusting()).unwrap_err();
        assert!(e.to_string().contains("remaining"), "{e}");
        let mut bad = status();
        bad.by_state[0].mj = -1.0;
        let e = EdgeStatus::decode(&bad.encode(), &DecodeCtx::trusting()).unwrap_err();
        assert!(e.to_string().contains("by_state[0].mj"), "{e}");
        let mut bad = status();
        bad.model_version = Some(0);
        let e = EdgeStatus::decode(&bad.encode(), &DecodeCtx::trusting()).unwrap_err();
        assert!(e.to_string().contains("model_version"), "{e}");
    }
}
