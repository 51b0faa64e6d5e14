//! Figure 4.5: the crossovers between designs, found by bracketing and
//! bisection, and the curves of power against sampling and detection
//! interval.

use serde::{Deserialize, Serialize};

use crate::energy::model::{average_power_mw, Design, EnergyError, PowerProfile, Workload};

/// Number of log-spaced probes used to bracket a crossover before bisection.
const BRACKET_PROBES: usize = 256;
/// Bisection steps (the bracket shrinks by 2^-80: far below f64 resolution).
const BISECTION_STEPS: usize = 80;

/// Finds the smallest `x` in `[lo, hi]` where `f` changes sign: probes
/// log-spaced points (skipping those where `f` errors), then bisects the
/// first bracket found.
fn find_crossing<F>(lo: f64, hi: f64, f: F) -> Option<f64>
where
    F: Fn(f64) -> Result<f64, EnergyError>,
{
    if !(lo.is_finite() && hi.is_finite() && lo > 0.0 && hi > lo) {
        return None;
    }
    let ratio = (hi / lo).ln();
    let mut prev: Option<(f64, f64)> = None;
    for i in 0..=BRACKET_PROBES {
        // i and BRACKET_PROBES are small, exactly representable.
        let t = i as f64 / BRACKET_PROBES as f64;
        let x = if i == BRACKET_PROBES {
            hi
        } else {
            lo * (ratio * t).exp()
        };
        let Ok(y) = f(x) else {
            prev = None;
            continue;
        };
        if !y.is_finite() {
            prev = None;
            continue;
        }
        if y == 0.0 {
            return Some(x);
        }
        if let Some((px, py)) = prev {
            if (py < 0.0) != (y < 0.0) {
                return bisect(px, py, x, &f);
            }
        }
        prev = Some((x, y));
    }
    None
}

/// Bisection on a bracket `[a, b]` with `f(a) = fa` of opposite sign to
/// `f(b)`.
fn bisect<F>(mut a: f64, mut fa: f64, mut b: f64, f: &F) -> Option<f64>
where
    F: Fn(f64) -> Result<f64, EnergyError>,
{
    for _ in 0..BISECTION_STEPS {
        let m = 0.5 * (a + b);
        if m <= a || m >= b {
            break;
        }
        let fm = f(m).ok()?;
        if fm == 0.0 {
            return Some(m);
        }
        if (fm < 0.0) == (fa < 0.0) {
            a = m;
            fa = fm;
        } else {
            b = m;
        }
    }
    Some(0.5 * (a + b))
}

/// Sampling interval (s) in `[lo_s, hi_s]` at which the duty-cycled and the
/// always-on Cyclops cost the same, with `base`'s other fields (its sampling
/// interval is overridden). Below it always-on is cheaper (the wake
/// transitions dominate), above it duty-cycling is. `None` if there is no
/// crossing in the range, the range is invalid, or the inputs are invalid.
#[must_use]
pub fn crossover_sampling_s(
    profile: &PowerProfile,
    base: &Workload,
    lo_s: f64,
    hi_s: f64,
) -> Option<f64> {
    find_crossing(lo_s, hi_s, |ts| {
        let w = Workload {
            sampling_interval_s: ts,
            ..*base
        };
        Ok(average_power_mw(profile, Design::DutyCycled, &w)?
            - average_power_mw(profile, Design::AlwaysOn, &w)?)
    })
}

/// Mean time between detections (s) in `[lo_s, hi_s]` at which the dual
/// `design` and the single-part design cost the same, with `base`'s other
/// fields (its detection interval is overridden; Figure 4.5 (b) uses a 10 s
/// sampling interval, see [`Workload::FIGURE_4_5B_SAMPLING_S`]). Below it the
/// dual design costs more (iMote2 wake-up overhead), above it less. `None`
/// for [`Design::SingleCamera`], for no crossing in the range, or for invalid
/// inputs.
#[must_use]
pub fn crossover_detection_s(
    profile: &PowerProfile,
    design: Design,
    base: &Workload,
    lo_s: f64,
    hi_s: f64,
) -> Option<f64> {
    if !design.is_dual() {
        return None;
    }
    find_crossing(lo_s, hi_s, |td| {
        let w = Workload {
            detection_interval_s: Some(td),
            ..*base
        };
        Ok(average_power_mw(profile, design, &w)?
            - average_power_mw(profile, Design::SingleCamera, &w)?)
    })
}

/// One point of Figure 4.5: the average power of each design at `x_s`.
/// A power is `None` where that design's schedule is infeasible (or the
/// inputs invalid) at that point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// The swept interval, s (sampling interval for 4.5a, detection interval
    /// for 4.5b).
    pub x_s: f64,
    /// Dual design with duty-cycled Cyclops, mW.
    pub duty_mw: Option<f64>,
    /// Dual design with always-on Cyclops, mW.
    pub always_on_mw: Option<f64>,
    /// Single-part design, mW.
    pub single_mw: Option<f64>,
}

fn row(profile: &PowerProfile, x_s: f64, w: &Workload) -> Row {
    Row {
        x_s,
        duty_mw: average_power_mw(profile, Design::DutyCycled, w).ok(),
        always_on_mw: average_power_mw(profile, Design::AlwaysOn, w).ok(),
        single_mw: average_power_mw(profile, Design::SingleCamera, w).ok(),
    }
}

/// Figure 4.5 (a): power against sampling interval with no detections
/// ([`Workload::dissertation`] otherwise).
#[must_use]
pub fn figure_4_5a(profile: &PowerProfile, intervals_s: &[f64]) -> Vec<Row> {
    intervals_s
        .iter()
        .map(|&x| row(profile, x, &Workload::dissertation(x, None)))
        .collect()
}

/// Figure 4.5 (b): power against the mean detection interval with sampling
/// fixed at 10 s ([`Workload::dissertation`] otherwise).
#[must_use]
pub fn figure_4_5b(profile: &PowerProfile, intervals_s: &[f64]) -> Vec<Row> {
    intervals_s
        .iter()
        .map(|&x| {
            row(
                profile,
                x,
                &Workload::dissertation(Workload::FIGURE_4_5B_SAMPLING_S, Some(x)),
            )
        })
        .collect()
}
