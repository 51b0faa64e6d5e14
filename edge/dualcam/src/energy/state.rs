//! The hardware components of a node, the steady power states they spend
//! time in, and the transitions that cost a fixed energy.

use serde::{Deserialize, Serialize};

#[cfg(doc)]
use crate::energy::{meter::EnergyMeter, model::PowerProfile};

/// A hardware component whose time the [`EnergyMeter`] tracks separately
/// (components run concurrently, so the node's elapsed time is the longest
/// of theirs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Component {
    /// The MICAz mote's MCU (Part-1).
    Micaz,
    /// The Cyclops camera board (Part-1).
    Cyclops,
    /// The iMote2 with the Enalab camera (Part-2, or the single part).
    Imote2,
}

impl Component {
    pub(super) const ALL: [Component; 3] =
        [Component::Micaz, Component::Cyclops, Component::Imote2];

    pub(super) fn index(self) -> usize {
        match self {
            Component::Micaz => 0,
            Component::Cyclops => 1,
            Component::Imote2 => 2,
        }
    }
}

/// A steady power state that the node spends time in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum State {
    /// MICAz MCU active.
    MicazActive,
    /// MICAz asleep.
    MicazSleep,
    /// Cyclops capturing and detecting.
    CyclopsActive,
    /// Cyclops on and idle between samples (always-on mode).
    CyclopsIdle,
    /// Cyclops asleep (duty-cycle mode).
    CyclopsSleep,
    /// iMote2 in deep sleep.
    Imote2DeepSleep,
    /// iMote2 + Enalab capturing (and detecting, single part).
    Imote2Capture,
    /// iMote2 running recognition.
    Imote2Recognise,
    /// iMote2 + Enalab on and idle.
    Imote2Idle,
}

impl State {
    /// Every state, in report order.
    pub const ALL: [State; 9] = [
        State::MicazActive,
        State::MicazSleep,
        State::CyclopsActive,
        State::CyclopsIdle,
        State::CyclopsSleep,
        State::Imote2DeepSleep,
        State::Imote2Capture,
        State::Imote2Recognise,
        State::Imote2Idle,
    ];

    /// Stable snake-case name used in reports.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            State::MicazActive => "micaz_active",
            State::MicazSleep => "micaz_sleep",
            State::CyclopsActive => "cyclops_active",
            State::CyclopsIdle => "cyclops_idle",
            State::CyclopsSleep => "cyclops_sleep",
            State::Imote2DeepSleep => "imote2_deep_sleep",
            State::Imote2Capture => "imote2_capture",
            State::Imote2Recognise => "imote2_recognise",
            State::Imote2Idle => "imote2_idle",
        }
    }

    /// The component this state belongs to.
    #[must_use]
    pub fn component(self) -> Component {
        match self {
            State::MicazActive | State::MicazSleep => Component::Micaz,
            State::CyclopsActive | State::CyclopsIdle | State::CyclopsSleep => Component::Cyclops,
            State::Imote2DeepSleep
            | State::Imote2Capture
            | State::Imote2Recognise
            | State::Imote2Idle => Component::Imote2,
        }
    }

    pub(super) fn index(self) -> usize {
        match self {
            State::MicazActive => 0,
            State::MicazSleep => 1,
            State::CyclopsActive => 2,
            State::CyclopsIdle => 3,
            State::CyclopsSleep => 4,
            State::Imote2DeepSleep => 5,
            State::Imote2Capture => 6,
            State::Imote2Recognise => 7,
            State::Imote2Idle => 8,
        }
    }
}

/// A state change that costs a fixed energy and takes a fixed time.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Transition {
    /// Cyclops sleep→wake ([`PowerProfile::cyclops_wake_mj`],
    /// [`PowerProfile::cyclops_wake_s`]).
    CyclopsWake,
    /// iMote2 deep sleep→ready ([`PowerProfile::imote2_wake_mw`] ×
    /// [`PowerProfile::imote2_wake_s`]).
    Imote2Wake,
}

impl Transition {
    /// Stable snake-case name used in reports.
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Transition::CyclopsWake => "cyclops_wake",
            Transition::Imote2Wake => "imote2_wake",
        }
    }

    /// The component that is busy during the transition.
    #[must_use]
    pub fn component(self) -> Component {
        match self {
            Transition::CyclopsWake => Component::Cyclops,
            Transition::Imote2Wake => Component::Imote2,
        }
    }
}
