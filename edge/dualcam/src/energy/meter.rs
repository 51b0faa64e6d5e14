//! The runtime [`EnergyMeter`]: a per-node accumulator driven by a running
//! node, and its [`EnergyReport`].

use serde::Serialize;

use crate::energy::model::{EnergyError, PowerProfile};
use crate::energy::state::{Component, State, Transition};

/// Snapshot of an [`EnergyMeter`].
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct EnergyReport {
    /// Total energy spent, mJ (the sum of `by_state`).
    pub total_mj: f64,
    /// Energy per state, transition and radio direction, mJ, in a fixed
    /// order (states, then `cyclops_wake`, `imote2_wake`, `radio_tx`,
    /// `radio_rx`); entries with zero energy are kept.
    pub by_state: Vec<(&'static str, f64)>,
    /// Time covered, s: the longest time charged to any one component
    /// (components run concurrently).
    pub elapsed_s: f64,
    /// `total_mj / elapsed_s`, mW; 0 when no time has been charged.
    pub average_mw: f64,
    /// The battery budget, mJ, if one was set.
    pub budget_mj: Option<f64>,
    /// Fraction of the budget left, clamped to `[0, 1]`, if a budget was set.
    pub remaining_fraction: Option<f64>,
}

/// Per-node energy accumulator, driven by the node as it runs.
///
/// The node reports each span it spends in a [`State`] (`charge`), each
/// [`Transition`], and the bytes it sends and receives. Time is tracked per
/// [`Component`]; the node's elapsed time is the longest of them, so a node
/// should charge every component it has for the whole time it runs.
#[derive(Debug, Clone, PartialEq)]
pub struct EnergyMeter {
    profile: PowerProfile,
    state_mj: [f64; 9],
    transition_mj: [f64; 2],
    radio_tx_mj: f64,
    radio_rx_mj: f64,
    component_s: [f64; 3],
    budget_mj: Option<f64>,
}

impl EnergyMeter {
    /// A meter with no budget. Refuses an invalid profile.
    pub fn new(profile: PowerProfile) -> Result<Self, EnergyError> {
        profile.validate()?;
        Ok(Self {
            profile,
            state_mj: [0.0; 9],
            transition_mj: [0.0; 2],
            radio_tx_mj: 0.0,
            radio_rx_mj: 0.0,
            component_s: [0.0; 3],
            budget_mj: None,
        })
    }

    /// Sets a battery budget, mJ (finite, > 0).
    pub fn with_budget_mj(mut self, budget_mj: f64) -> Result<Self, EnergyError> {
        if !(budget_mj.is_finite() && budget_mj > 0.0) {
            return Err(EnergyError::InvalidBudget(budget_mj));
        }
        self.budget_mj = Some(budget_mj);
        Ok(self)
    }

    /// The profile this meter charges by.
    #[must_use]
    pub fn profile(&self) -> &PowerProfile {
        &self.profile
    }

    /// Charges `duration_s` spent in `state`. Refuses a negative or
    /// non-finite duration (nothing is charged then).
    pub fn charge(&mut self, state: State, duration_s: f64) -> Result<(), EnergyError> {
        if !(duration_s.is_finite() && duration_s >= 0.0) {
            return Err(EnergyError::InvalidDuration(duration_s));
        }
        self.state_mj[state.index()] += self.profile.state_mw(state) * duration_s;
        self.component_s[state.component().index()] += duration_s;
        Ok(())
    }

    /// Charges one transition (its energy, and its duration to its
    /// component).
    pub fn transition(&mut self, kind: Transition) {
        let (mj, s) = self.profile.transition(kind);
        let i = match kind {
            Transition::CyclopsWake => 0,
            Transition::Imote2Wake => 1,
        };
        self.transition_mj[i] += mj;
        self.component_s[kind.component().index()] += s;
    }

    /// Charges `bytes` transmitted by the radio.
    pub fn radio_tx(&mut self, bytes: u64) {
        // u64 → f64 rounds above 2^53 bytes, which is harmless here.
        self.radio_tx_mj += bytes as f64 * self.profile.radio_tx_uj_per_byte * 1e-3;
    }

    /// Charges `bytes` received by the radio.
    pub fn radio_rx(&mut self, bytes: u64) {
        self.radio_rx_mj += bytes as f64 * self.profile.radio_rx_uj_per_byte * 1e-3;
    }

    /// Time charged to one component so far, s.
    #[must_use]
    pub fn component_s(&self, component: Component) -> f64 {
        self.component_s[component.index()]
    }

    /// Total energy so far, mJ.
    #[must_use]
    pub fn total_mj(&self) -> f64 {
        self.by_state().iter().map(|(_, mj)| mj).sum()
    }

    /// Fraction of the budget left in `[0, 1]`, or `None` without a budget.
    #[must_use]
    pub fn remaining_fraction(&self) -> Option<f64> {
        let budget = self.budget_mj?;
        Some(((budget - self.total_mj()) / budget).clamp(0.0, 1.0))
    }

    fn by_state(&self) -> Vec<(&'static str, f64)> {
        let mut v: Vec<(&'static str, f64)> = State::ALL
            .iter()
            .map(|s| (s.name(), self.state_mj[s.index()]))
            .collect();
        v.push((Transition::CyclopsWake.name(), self.transition_mj[0]));
        v.push((Transition::Imote2Wake.name(), self.transition_mj[1]));
        v.push(("radio_tx", self.radio_tx_mj));
        v.push(("radio_rx", self.radio_rx_mj));
        v
    }

    /// A snapshot of the accumulated energy.
    #[must_use]
    pub fn report(&self) -> EnergyReport {
        let by_state = self.by_state();
        let total_mj: f64 = by_state.iter().map(|(_, mj)| mj).sum();
        let elapsed_s = Component::ALL
            .iter()
            .map(|c| self.component_s[c.index()])
            .fold(0.0, f64::max);
        let average_mw = if elapsed_s > 0.0 {
            total_mj / elapsed_s
        } else {
            0.0
        };
        EnergyReport {
            total_mj,
            by_state,
            elapsed_s,
            average_mw,
            budget_mj: self.budget_mj,
            remaining_fraction: self.budget_mj.map(|b| ((b - total_mj) / b).clamp(0.0, 1.0)),
        }
    }
}
