//! The analytic power model: per-state powers of both parts and the radio
//! ([`PowerProfile`]), the three designs ([`Design`]), what a node is asked
//! to do ([`Workload`]), and the steady-state average power
//! ([`average_power_mw`]).

use serde::{Deserialize, Serialize};

#[cfg(doc)]
use crate::energy::figures::{crossover_detection_s, crossover_sampling_s};
#[cfg(doc)]
use crate::energy::meter::EnergyMeter;
use crate::energy::state::{State, Transition};

/// Errors of the energy model. No function of this module panics; every bad
/// input comes back as one of these.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EnergyError {
    /// A [`PowerProfile`] field is negative or not finite.
    #[error("power profile field `{field}` must be finite and non-negative, got {value}")]
    InvalidProfile {
        /// Name of the offending field.
        field: &'static str,
        /// The value that was refused.
        value: f64,
    },
    /// A [`Workload`] field is out of range.
    #[error("workload field `{field}` is invalid ({value}): {reason}")]
    InvalidWorkload {
        /// Name of the offending field.
        field: &'static str,
        /// The value that was refused (batch sizes are given as f64).
        value: f64,
        /// What the field must satisfy.
        reason: &'static str,
    },
    /// The workload does not fit in time: a part would have to be busy for
    /// longer than the period it has (e.g. recognition slower than detections
    /// arrive), so no steady state exists.
    #[error("{design:?}: {what} needs {busy_s} s of every {period_s} s period")]
    Infeasible {
        /// The design that cannot keep up.
        design: Design,
        /// Which part of the schedule overflows.
        what: &'static str,
        /// Busy time needed per period, seconds.
        busy_s: f64,
        /// Length of the period, seconds.
        period_s: f64,
    },
    /// A duration given to the [`EnergyMeter`] is negative or not finite.
    #[error("duration must be finite and non-negative, got {0} s")]
    InvalidDuration(f64),
    /// A battery budget is not finite and strictly positive.
    #[error("battery budget must be finite and > 0, got {0} mJ")]
    InvalidBudget(f64),
}

/// Supply voltage used to turn datasheet currents of the MICAz and CC2420
/// into power: 2×AA, 3.0 V nominal (MICAz datasheet, Crossbow 6020-0060-04).
pub const MICAZ_SUPPLY_V: f64 = 3.0;

/// Supply voltage used to turn iMote2 datasheet currents into power:
/// 3×AAA battery board (IBB2400), 4.5 V nominal (Crossbow iMote2 datasheet,
/// 6020-0117-02).
pub const IMOTE2_SUPPLY_V: f64 = 4.5;

/// Time on air of one byte at the 802.15.4 2.4 GHz rate of 250 kbit/s: 32 µs
/// (CC2420 datasheet, Chipcon SWRS041).
pub const CC2420_BYTE_S: f64 = 8.0 / 250_000.0;

/// Per-state powers (mW), transition energies (mJ) and durations (s) of both
/// parts of the node and of the radio.
///
/// Fields are flat so a profile serialises as one table. Each field documents
/// its source; values that no datasheet fixes say how they were chosen.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PowerProfile {
    /// MICAz MCU (ATmega128L at 7.37 MHz) active, mW. Source: MICAz datasheet
    /// (Crossbow) "processor current draw, full operation: 8 mA" × 3 V = 24 mW.
    pub micaz_active_mw: f64,
    /// MICAz sleep (ATmega128L power-save, radio off), mW. Source: MICAz
    /// datasheet "sleep < 15 µA" × 3 V = 0.045 mW.
    pub micaz_sleep_mw: f64,
    /// Cyclops board capturing a frame and running detection (imager +
    /// ATmega128L + CPLD + SRAM active; host mote excluded), mW. Source:
    /// Rahimi et al., "Cyclops: In Situ Image Sensing and Interpretation in
    /// Wireless Sensor Networks", SenSys 2005, active-power measurement
    /// (≈ 42 mW; value as recalled, re-check against the paper's power table).
    pub cyclops_active_mw: f64,
    /// Cyclops "always on" between samples: imager left powered in standby,
    /// ATmega128L in idle mode, mW. No datasheet gives this combination:
    /// estimate from the ATmega128L datasheet idle-current curves (≈ 1.5 mA
    /// at 3 V, 7.37 MHz ≈ 4.5 mW) plus ≈ 0.9 mW of imager/CPLD standby,
    /// = 5.4 mW; the value sits inside that plausible 4–8 mW range and was
    /// chosen, together with `cyclops_wake_mj`, so that the duty-cycled /
    /// always-on crossover lands at the dissertation's ~6 s.
    pub cyclops_idle_mw: f64,
    /// Cyclops sleep (imager powered down, MCU power-save), mW. Source: Rahimi
    /// et al. SenSys 2005, sleep-power figure (≈ 0.7 mW; value as recalled).
    pub cyclops_sleep_mw: f64,
    /// Energy of one Cyclops sleep→wake transition (imager power-up,
    /// register reload and auto-exposure settling before the frame is
    /// usable), mJ. Not given by the Cyclops paper or the ADCM-1700 data:
    /// 27 mJ over `cyclops_wake_s` = 0.6 s is ≈ 45 mW, i.e. the board at its
    /// active power while the imager settles, which is the plausible range;
    /// chosen so that the duty-cycled vs always-on crossover of
    /// [`crossover_sampling_s`] lands at ≈ 6 s (dissertation Figure 4.5a).
    pub cyclops_wake_mj: f64,
    /// Duration of one Cyclops sleep→wake transition, s. Chosen (0.6 s, a few
    /// imager frames of exposure settling) so that one transition plus one
    /// detection still fits in a 1 s sampling interval.
    pub cyclops_wake_s: f64,
    /// iMote2 deep sleep (PXA271 deep sleep, radio off, camera powered down),
    /// mW. Source: iMote2 datasheet (Crossbow) "deep sleep 390 µA" × 4.5 V
    /// = 1.755 mW.
    pub imote2_deep_sleep_mw: f64,
    /// iMote2 power while waking up from deep sleep (boot loader, kernel and
    /// camera driver start, PXA271 at full clock), mW. Estimate between the
    /// datasheet's 104 MHz active figure (66 mA × 4.5 V ≈ 297 mW) and the
    /// dissertation's 681 mW full-load recognition figure: 450 mW.
    pub imote2_wake_mw: f64,
    /// iMote2 wake-up latency from deep sleep to ready-to-capture, s. Not
    /// given by the datasheet (it depends on the software image booted):
    /// 21 s is in the range of an embedded-Linux boot on a PXA27x; chosen so
    /// that the dual-vs-single crossover of [`crossover_detection_s`] lands at
    /// ≈ 20 s between detections (dissertation Figure 4.5b).
    pub imote2_wake_s: f64,
    /// iMote2 + Enalab camera capturing a 640×480 frame (and, in the single
    /// part design, running the still-object detection on it), mW. Source:
    /// iMote2 datasheet 104 MHz active 66 mA × 4.5 V ≈ 297 mW plus the
    /// OV7649 datasheet (OmniVision) active power ≈ 40 mW = 337 mW.
    pub imote2_capture_mw: f64,
    /// Time for the woken Part-2 to capture the high-resolution frame that the
    /// batch is recognised on (camera power-up, exposure, readout), s.
    /// Estimate: 1 s (a few OV7649 frames at its low-light frame rate).
    pub imote2_capture_s: f64,
    /// iMote2 running object recognition, mW. Source: the dissertation
    /// (Xie 2015, chapter 4): recognition runs at 681 mW.
    pub imote2_recognise_mw: f64,
    /// iMote2 + Enalab left on and idle between samples (single-part design),
    /// mW. Source: iMote2 datasheet "active, low voltage (13 MHz) 31 mA" ×
    /// 4.5 V = 139.5 mW; OV7649 standby (≈ 30 µW, OV7649 datasheet) is
    /// negligible and folded in.
    pub imote2_idle_mw: f64,
    /// Radio transmit energy per byte, µJ. Source: CC2420 datasheet TX current
    /// at 0 dBm 17.4 mA × 3 V × 32 µs/byte (250 kbit/s) = 1.6704 µJ/byte.
    /// Payload bytes only: fold 802.15.4 framing overhead into the byte count.
    pub radio_tx_uj_per_byte: f64,
    /// Radio receive energy per byte, µJ. Source: CC2420 datasheet RX current
    /// 18.8 mA × 3 V × 32 µs/byte = 1.8048 µJ/byte.
    pub radio_rx_uj_per_byte: f64,
}

impl PowerProfile {
    /// The profile used to reproduce the dissertation's Figure 4.5 (see each
    /// field for its source or for why it was chosen).
    #[must_use]
    pub fn dissertation() -> Self {
        Self {
            micaz_active_mw: 8.0 * MICAZ_SUPPLY_V,
            micaz_sleep_mw: 0.015 * MICAZ_SUPPLY_V,
            cyclops_active_mw: 42.0,
            cyclops_idle_mw: 5.4,
            cyclops_sleep_mw: 0.7,
            cyclops_wake_mj: 27.0,
            cyclops_wake_s: 0.6,
            imote2_deep_sleep_mw: 0.39 * IMOTE2_SUPPLY_V,
            imote2_wake_mw: 450.0,
            imote2_wake_s: 21.0,
            imote2_capture_mw: 66.0 * IMOTE2_SUPPLY_V + 40.0,
            imote2_capture_s: 1.0,
            imote2_recognise_mw: 681.0,
            imote2_idle_mw: 31.0 * IMOTE2_SUPPLY_V,
            radio_tx_uj_per_byte: 17.4 * MICAZ_SUPPLY_V * CC2420_BYTE_S * 1000.0,
            radio_rx_uj_per_byte: 18.8 * MICAZ_SUPPLY_V * CC2420_BYTE_S * 1000.0,
        }
    }

    /// Every field with its name, in declaration order.
    #[must_use]
    pub fn fields(&self) -> [(&'static str, f64); 16] {
        [
            ("micaz_active_mw", self.micaz_active_mw),
            ("micaz_sleep_mw", self.micaz_sleep_mw),
            ("cyclops_active_mw", self.cyclops_active_mw),
            ("cyclops_idle_mw", self.cyclops_idle_mw),
            ("cyclops_sleep_mw", self.cyclops_sleep_mw),
            ("cyclops_wake_mj", self.cyclops_wake_mj),
            ("cyclops_wake_s", self.cyclops_wake_s),
            ("imote2_deep_sleep_mw", self.imote2_deep_sleep_mw),
            ("imote2_wake_mw", self.imote2_wake_mw),
            ("imote2_wake_s", self.imote2_wake_s),
            ("imote2_capture_mw", self.imote2_capture_mw),
            ("imote2_capture_s", self.imote2_capture_s),
            ("imote2_recognise_mw", self.imote2_recognise_mw),
            ("imote2_idle_mw", self.imote2_idle_mw),
            ("radio_tx_uj_per_byte", self.radio_tx_uj_per_byte),
            ("radio_rx_uj_per_byte", self.radio_rx_uj_per_byte),
        ]
    }

    /// Refuses a profile with any negative or non-finite field, naming the
    /// first such field.
    pub fn validate(&self) -> Result<(), EnergyError> {
        for (field, value) in self.fields() {
            if !value.is_finite() || value < 0.0 {
                return Err(EnergyError::InvalidProfile { field, value });
            }
        }
        Ok(())
    }

    /// Energy of one iMote2 wake-up, mJ.
    #[must_use]
    pub fn imote2_wake_mj(&self) -> f64 {
        self.imote2_wake_mw * self.imote2_wake_s
    }

    /// Energy and duration of one transition of the given kind.
    #[must_use]
    pub fn transition(&self, kind: Transition) -> (f64, f64) {
        match kind {
            Transition::CyclopsWake => (self.cyclops_wake_mj, self.cyclops_wake_s),
            Transition::Imote2Wake => (self.imote2_wake_mj(), self.imote2_wake_s),
        }
    }

    /// Power of a metered state, mW.
    #[must_use]
    pub fn state_mw(&self, state: State) -> f64 {
        match state {
            State::MicazActive => self.micaz_active_mw,
            State::MicazSleep => self.micaz_sleep_mw,
            State::CyclopsActive => self.cyclops_active_mw,
            State::CyclopsIdle => self.cyclops_idle_mw,
            State::CyclopsSleep => self.cyclops_sleep_mw,
            State::Imote2DeepSleep => self.imote2_deep_sleep_mw,
            State::Imote2Capture => self.imote2_capture_mw,
            State::Imote2Recognise => self.imote2_recognise_mw,
            State::Imote2Idle => self.imote2_idle_mw,
        }
    }
}

impl Default for PowerProfile {
    fn default() -> Self {
        Self::dissertation()
    }
}

/// The three node designs compared in Figure 4.5.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Design {
    /// Dual camera; the Cyclops sleeps between samples and pays a sleep→wake
    /// transition for every sample.
    DutyCycled,
    /// Dual camera; the Cyclops stays on (idle) between samples.
    AlwaysOn,
    /// Single part: iMote2 + Enalab always on, sampling and detecting itself.
    SingleCamera,
}

impl Design {
    /// Whether this is one of the two dual-camera designs.
    #[must_use]
    pub fn is_dual(self) -> bool {
        !matches!(self, Design::SingleCamera)
    }
}

/// What the node is asked to do, in steady state.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Workload {
    /// Time between two camera samples, s (> 0).
    pub sampling_interval_s: f64,
    /// Mean time between two still-object detections, s (> 0); `None` means
    /// no detections at all.
    pub detection_interval_s: Option<f64>,
    /// Detections that Part-1 collects before waking Part-2 (≥ 1); the
    /// wake-up and the high-resolution capture are amortised over them.
    pub batch: u32,
    /// Time one sample takes to capture and run detection, s (≥ 0). Used for
    /// the Cyclops in the dual designs and for the iMote2 in the single one.
    pub detect_s: f64,
    /// Recognition time per detection on the iMote2, s (≥ 0).
    pub recognise_s: f64,
    /// Bytes of the region-of-object result sent to the sink per detection
    /// (all designs).
    pub roo_bytes: u32,
    /// Bytes of the detection event that Part-1 hands to Part-2 over the
    /// radio per detection (dual designs only: TX on the MICAz, RX on the
    /// iMote2; the single part has the event locally).
    pub event_bytes: u32,
}

impl Workload {
    /// Detection time per sample in the dissertation-like workload, s.
    pub const DISSERTATION_DETECT_S: f64 = 0.3;
    /// Recognition time per detection in the dissertation-like workload, s.
    pub const DISSERTATION_RECOGNISE_S: f64 = 2.0;
    /// Sampling interval fixed for Figure 4.5 (b), s.
    pub const FIGURE_4_5B_SAMPLING_S: f64 = 10.0;

    /// A dissertation-like workload: batch of 4, 0.3 s detection per sample,
    /// 2 s recognition per detection, 4000-byte region-of-object result and a
    /// 24-byte event per detection.
    #[must_use]
    pub fn dissertation(sampling_interval_s: f64, detection_interval_s: Option<f64>) -> Self {
        Self {
            sampling_interval_s,
            detection_interval_s,
            batch: 4,
            detect_s: Self::DISSERTATION_DETECT_S,
            recognise_s: Self::DISSERTATION_RECOGNISE_S,
            roo_bytes: 4000,
            event_bytes: 24,
        }
    }

    /// Refuses out-of-range fields (non-finite, non-positive intervals,
    /// negative durations, batch 0).
    pub fn validate(&self) -> Result<(), EnergyError> {
        let positive = |field: &'static str, value: f64| {
            if value.is_finite() && value > 0.0 {
                Ok(())
            } else {
                Err(EnergyError::InvalidWorkload {
                    field,
                    value,
                    reason: "must be finite and > 0",
                })
            }
        };
        let non_negative = |field: &'static str, value: f64| {
            if value.is_finite() && value >= 0.0 {
                Ok(())
            } else {
                Err(EnergyError::InvalidWorkload {
                    field,
                    value,
                    reason: "must be finite and >= 0",
                })
            }
        };
        positive("sampling_interval_s", self.sampling_interval_s)?;
        if let Some(d) = self.detection_interval_s {
            positive("detection_interval_s", d)?;
        }
        if self.batch == 0 {
            return Err(EnergyError::InvalidWorkload {
                field: "batch",
                value: 0.0,
                reason: "must be >= 1",
            });
        }
        non_negative("detect_s", self.detect_s)?;
        non_negative("recognise_s", self.recognise_s)?;
        Ok(())
    }
}

/// Analytic steady-state average power of `design` under `workload`, mW.
///
/// Energy per period divided by the period, summed over the parts:
///
/// * **Part-1** (dual designs), per sampling period `T_s`: MICAz active for
///   `detect_s`, asleep otherwise; Cyclops active for `detect_s`, then either
///   one sleep→wake transition plus sleep for the rest (`DutyCycled`) or idle
///   for the rest (`AlwaysOn`).
/// * **Part-2** (dual designs), per batch period `batch × T_d`: one wake-up,
///   one high-resolution capture, `batch` recognitions, deep sleep for the
///   rest. With no detections it deep-sleeps throughout.
/// * **Single part**, per unit time: capture + detect for `detect_s` of every
///   `T_s`, recognition for `recognise_s` of every `T_d`, idle otherwise; no
///   wake-up.
/// * **Radio**, per detection: `roo_bytes` sent to the sink (all designs),
///   and `event_bytes` sent Part-1 → Part-2 (TX + RX, dual designs). Radio
///   time (32 µs/byte) is not taken out of the other states.
///
/// Errors: invalid profile or workload, or [`EnergyError::Infeasible`] when a
/// schedule does not fit in its period.
pub fn average_power_mw(
    profile: &PowerProfile,
    design: Design,
    workload: &Workload,
) -> Result<f64, EnergyError> {
    profile.validate()?;
    workload.validate()?;
    let p = profile;
    let w = workload;
    let ts = w.sampling_interval_s;
    let d = w.detect_s;
    let uj_to_mj = 1e-3;
    let detection_rate = w.detection_interval_s.map_or(0.0, |td| 1.0 / td);

    let power = match design {
        Design::DutyCycled | Design::AlwaysOn => {
            // Part-1: MICAz.
            if d > ts {
                return Err(EnergyError::Infeasible {
                    design,
                    what: "Part-1 detection",
                    busy_s: d,
                    period_s: ts,
                });
            }
            let micaz_mj = d * p.micaz_active_mw + (ts - d) * p.micaz_sleep_mw;
            // Part-1: Cyclops.
            let cyclops_mj = if design == Design::DutyCycled {
                let busy = d + p.cyclops_wake_s;
                if busy > ts {
                    return Err(EnergyError::Infeasible {
                        design,
                        what: "Cyclops wake transition + detection",
                        busy_s: busy,
                        period_s: ts,
                    });
                }
                d * p.cyclops_active_mw + p.cyclops_wake_mj + (ts - busy) * p.cyclops_sleep_mw
            } else {
                d * p.cyclops_active_mw + (ts - d) * p.cyclops_idle_mw
            };
            let part1_mw = (micaz_mj + cyclops_mj) / ts;

            // Part-2: iMote2 + Enalab.
            let part2_mw = match w.detection_interval_s {
                None => p.imote2_deep_sleep_mw,
                Some(td) => {
                    let b = f64::from(w.batch);
                    let period = b * td;
                    let busy = p.imote2_wake_s + p.imote2_capture_s + b * w.recognise_s;
                    if busy > period {
                        return Err(EnergyError::Infeasible {
                            design,
                            what: "Part-2 wake-up + capture + recognition of a batch",
                            busy_s: busy,
                            period_s: period,
                        });
                    }
                    let e = p.imote2_wake_mj()
                        + p.imote2_capture_s * p.imote2_capture_mw
                        + b * w.recognise_s * p.imote2_recognise_mw
                        + (period - busy) * p.imote2_deep_sleep_mw;
                    e / period
                }
            };
            let radio_mj_per_detection = uj_to_mj
                * (f64::from(w.roo_bytes) * p.radio_tx_uj_per_byte
                    + f64::from(w.event_bytes) * (p.radio_tx_uj_per_byte + p.radio_rx_uj_per_byte));
            part1_mw + part2_mw + detection_rate * radio_mj_per_detection
        }
        Design::SingleCamera => {
            let sample_fraction = d / ts;
            let recognise_fraction = w.recognise_s * detection_rate;
            let busy = sample_fraction + recognise_fraction;
            if busy > 1.0 {
                return Err(EnergyError::Infeasible {
                    design,
                    what: "single-part sampling + recognition",
                    busy_s: busy * ts,
                    period_s: ts,
                });
            }
            let radio_mj_per_detection = uj_to_mj * f64::from(w.roo_bytes) * p.radio_tx_uj_per_byte;
            sample_fraction * p.imote2_capture_mw
                + recognise_fraction * p.imote2_recognise_mw
                + (1.0 - busy) * p.imote2_idle_mw
                + detection_rate * radio_mj_per_detection
        }
    };
    Ok(power)
}
