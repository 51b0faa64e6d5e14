//! The TH_tag governor: raises the tag threshold as the battery runs down
//! (dissertation section 4.6.5.1).

use serde::{Deserialize, Serialize};

use crate::energy::model::EnergyError;

/// Chooses TH_tag, the tag threshold above which a crop is sent, from the
/// battery left: a higher TH_tag sends fewer crops (dissertation section
/// 4.6.5.1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TagThresholdGovernor {
    /// TH_tag while the battery is above `low_fraction` or unknown.
    pub base: f64,
    /// TH_tag when the battery is empty.
    pub max: f64,
    /// Remaining fraction below which TH_tag starts rising.
    pub low_fraction: f64,
}

impl Default for TagThresholdGovernor {
    fn default() -> Self {
        Self {
            base: 0.3,
            max: 0.6,
            low_fraction: 0.3,
        }
    }
}

impl TagThresholdGovernor {
    /// TH_tag for the given remaining battery fraction: `base` while it is at
    /// or above `low_fraction`, or unknown (`None` or NaN); rising linearly
    /// to `max` as it falls to 0. Fractions outside `[0, 1]` are clamped.
    /// Never panics, even for a governor that fails [`Self::validate`].
    #[must_use]
    pub fn th_tag(&self, remaining_fraction: Option<f64>) -> f64 {
        let Some(r) = remaining_fraction.filter(|r| !r.is_nan()) else {
            return self.base;
        };
        let r = r.clamp(0.0, 1.0);
        if self.low_fraction.is_nan() || self.low_fraction <= 0.0 || r >= self.low_fraction {
            return self.base;
        }
        let depth = (self.low_fraction - r) / self.low_fraction;
        self.base + (self.max - self.base) * depth
    }

    /// Checks that every field is finite in `[0, 1]` and `base <= max`.
    pub fn validate(&self) -> Result<(), EnergyError> {
        for (field, value) in [
            ("base", self.base),
            ("max", self.max),
            ("low_fraction", self.low_fraction),
        ] {
            if !(value.is_finite() && (0.0..=1.0).contains(&value)) {
                return Err(EnergyError::InvalidProfile { field, value });
            }
        }
        if self.base > self.max {
            return Err(EnergyError::InvalidProfile {
                field: "max",
                value: self.max,
            });
        }
        Ok(())
    }
}
