//! Energy model of the dual-camera sensor node (Xie 2015, chapter 4).
//!
//! A dual-camera node is made of
//!
//! * **Part-1**: a MICAz mote (ATmega128L + CC2420) hosting a Cyclops
//!   low-resolution camera (128×128) that samples a frame every few seconds
//!   and runs still-object detection, and
//! * **Part-2**: an Intel iMote2 (PXA271 + CC2420) with an Enalab 640×480
//!   camera (OmniVision OV7649) that deep-sleeps and is woken by Part-1 after
//!   a batch of still-object detections to run recognition.
//!
//! The single-part baseline keeps the iMote2 + Enalab on all the time and
//! runs the detection itself.
//!
//! This module offers
//!
//! * [`model`]: [`PowerProfile`], per-state powers, transition energies and
//!   durations, with [`PowerProfile::dissertation`] and
//!   [`PowerProfile::validate`]; and [`average_power_mw`], the analytic
//!   steady-state average power of a [`Design`] under a [`Workload`];
//! * [`figures`]: [`crossover_sampling_s`] and [`crossover_detection_s`], the
//!   crossovers of Figure 4.5 (a) and (b), found by bracketing and
//!   bisection, and [`figure_4_5a`] and [`figure_4_5b`], its curves;
//! * [`state`]: the components, power states and transitions a node is
//!   metered by;
//! * [`meter`]: [`meter::EnergyMeter`], a per-node accumulator driven by a
//!   running node;
//! * [`governor`]: [`governor::TagThresholdGovernor`], which raises TH_tag as
//!   the battery runs down (dissertation section 4.6.5.1).
//!
//! Units: power in mW, energy in mJ (radio per-byte energies in µJ), time in
//! seconds (`_s`). 1 mW × 1 s = 1 mJ. Nothing here reads a clock or does I/O.

pub mod figures;
pub mod governor;
pub mod meter;
pub mod model;
pub mod state;

#[cfg(test)]
mod tests;

pub use figures::{crossover_detection_s, crossover_sampling_s, figure_4_5a, figure_4_5b, Row};
pub use meter::EnergyReport;
pub use model::{average_power_mw, Design, PowerProfile, Workload};
