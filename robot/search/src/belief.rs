//! The agent's local PDF (eq. 5.3) and its Bayes update (eq. 5.1–5.2).

/// A local PDF over the grid's cells, and the residual probability that the
/// target is still unfound given every observation so far.
#[derive(Debug, Clone, PartialEq)]
pub struct Belief {
    p: Vec<f64>,
    residual: f64,
}

/// What a look reported.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Observation {
    /// The target was not seen.
    Miss,
    /// The target was reported (it may be a false alarm).
    Hit,
}

impl Belief {
    /// `p_c = N · p · M_c` (eq. 5.3): the prior restricted to what the agent
    /// can see, renormalised. `None` when the agent can see none of the mass.
    pub fn new(prior: &[f64], visible: &[bool]) -> Option<Self> {
        let mut p: Vec<f64> = prior
            .iter()
            .zip(visible)
            .map(|(p, v)| {
                if *v && p.is_finite() && *p > 0.0 {
                    *p
                } else {
                    0.0
                }
            })
            .collect();
        let total: f64 = p.iter().sum();
        if total <= 0.0 || !total.is_finite() {
            return None;
        }
        p.iter_mut().for_each(|x| *x /= total);
        Some(Self { p, residual: 1.0 })
    }

    /// The normalised PDF.
    pub fn pdf(&self) -> &[f64] {
        &self.p
    }

    /// Probability the target is still unfound (1 at the start).
    pub fn residual(&self) -> f64 {
        self.residual
    }

    /// Updates after a look at `field` (cells with their detection
    /// probability), `false_alarm` the sensor's false-alarm rate.
    pub fn update(&mut self, field: &[(usize, f64)], z: Observation, false_alarm: f64) {
        match z {
            Observation::Miss => {
                // p(miss | x_k) = 1 - P_d(k) inside the field; outside it
                // (1 - alpha) everywhere, which normalisation removes.
                let mut detected_mass = 0.0;
                for &(k, pd) in field {
                    let pd = pd.clamp(0.0, 1.0);
                    detected_mass += self.p[k] * pd;
                    self.p[k] *= 1.0 - pd;
                }
                let z_norm = 1.0 - detected_mass;
                self.residual *= z_norm.max(0.0);
                if z_norm > 0.0 {
                    self.p.iter_mut().for_each(|x| *x /= z_norm);
                }
            }
            Observation::Hit => {
                let alpha = false_alarm.clamp(0.0, 1.0);
                let mut likelihood_in: Vec<(usize, f64)> = Vec::with_capacity(field.len());
                for &(k, pd) in field {
                    let pd = pd.clamp(0.0, 1.0);
                    likelihood_in.push((k, pd + (1.0 - pd) * alpha));
                }
                // Outside the field a hit can only be a false alarm.
                let mut in_field = vec![false; self.p.len()];
                for &(k, _) in &likelihood_in {
                    in_field[k] = true;
                }
                for (k, x) in self.p.iter_mut().enumerate() {
                    if !in_field[k] {
                        *x *= alpha;
                    }
                }
                for (k, l) in likelihood_in {
                    self.p[k] *= l;
                }
                let total: f64 = self.p.iter().sum();
                if total > 0.0 {
                    self.p.iter_mut().for_each(|x| *x /= total);
                }
            }
        }
    }
}
