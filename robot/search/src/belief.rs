//! The agent's local PDF (eq. 5.3) and its Bayes update (eq. 5.1–5.2).
//!
//! The weights are kept unnormalised with their running total, so a miss
//! costs a pass over the observed field only, not over the whole grid: the
//! normalisation of eq. 5.2 is applied when the PDF is read.

use std::collections::VecDeque;
use std::sync::atomic::{AtomicU64, Ordering};

/// How many updates a belief remembers the cells of ([`Belief::changes_since`]).
const CHANGES_KEPT: usize = 32;

static NEXT_ID: AtomicU64 = AtomicU64::new(1);

/// What one update changed.
#[derive(Debug, Clone, PartialEq)]
pub enum Change {
    /// The weights of these cells.
    Cells(Vec<u32>),
    /// Every weight, divided by this (a renormalisation).
    Scaled(f64),
    /// Any weight.
    All,
}

/// A local PDF over the grid's cells, and the residual probability that the
/// target is still unfound given every observation so far.
///
/// It remembers what its last updates changed, so that a planner can keep
/// what it computed of cells no update touched ([`Belief::changes_since`]).
#[derive(Debug)]
pub struct Belief {
    q: Vec<f64>,
    total: f64,
    residual: f64,
    updates: u32,
    /// Which belief this is (a clone is another one).
    id: u64,
    /// Updates so far, and the changes of the last [`CHANGES_KEPT`].
    generation: u64,
    changes: VecDeque<Change>,
    /// After the first hit: the weights with the misses alone, and their
    /// total. A hit says where to look again, not that the target was
    /// found, so the residual (the probability it is still unfound) stays
    /// the product of the misses over the prior.
    misses: Option<(Vec<f64>, f64)>,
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
        let mut q: Vec<f64> = prior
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
        let total: f64 = q.iter().sum();
        if total <= 0.0 || !total.is_finite() {
            return None;
        }
        q.iter_mut().for_each(|x| *x /= total);
        Some(Self {
            q,
            total: 1.0,
            residual: 1.0,
            updates: 0,
            id: NEXT_ID.fetch_add(1, Ordering::Relaxed),
            generation: 0,
            changes: VecDeque::new(),
            misses: None,
        })
    }

    /// Which belief this is, and how many updates it has had.
    pub fn version(&self) -> (u64, u64) {
        (self.id, self.generation)
    }

    /// What changed after update `generation`, oldest first; `None` when
    /// that is further back than the belief remembers.
    pub fn changes_since(&self, generation: u64) -> Option<impl Iterator<Item = &Change>> {
        let back = self.generation.checked_sub(generation)?;
        let back = usize::try_from(back).ok()?;
        (back <= self.changes.len()).then(|| self.changes.iter().skip(self.changes.len() - back))
    }

    fn changed(&mut self, c: Change) {
        self.generation += 1;
        self.changes.push_back(c);
        while self.changes.len() > CHANGES_KEPT {
            self.changes.pop_front();
        }
    }

    /// The normalised PDF (a copy).
    pub fn pdf(&self) -> Vec<f64> {
        self.q.iter().map(|x| x / self.total).collect()
    }

    /// The unnormalised weights (proportional to the PDF) and their total.
    pub fn weights(&self) -> (&[f64], f64) {
        (&self.q, self.total)
    }

    /// Probability the target is still unfound (1 at the start).
    pub fn residual(&self) -> f64 {
        self.residual
    }

    fn settle(&mut self) {
        // Keep the running total honest and the weights away from underflow.
        self.updates += 1;
        if self.updates % 64 == 0 || self.total < 1e-200 {
            let exact: f64 = self.q.iter().sum();
            if exact > 0.0 {
                self.q.iter_mut().for_each(|x| *x /= exact);
                self.total = 1.0;
                self.changed(Change::Scaled(exact));
            } else {
                self.total = 0.0;
            }
            if let Some((m, total)) = &mut self.misses {
                let exact: f64 = m.iter().sum();
                if exact > 0.0 {
                    m.iter_mut().for_each(|x| *x /= exact);
                    *total = 1.0;
                } else {
                    *total = 0.0;
                }
            }
        }
    }

    /// Updates after a look at `field` (cells with their detection
    /// probability), `false_alarm` the sensor's false-alarm rate.
    pub fn update(&mut self, field: &[(usize, f64)], z: Observation, false_alarm: f64) {
        match z {
            Observation::Miss => {
                // p(miss | x_k) = 1 - P_d(k) inside the field; outside it
                // (1 - alpha) everywhere, which normalisation removes.
                let before = self.total;
                let mut detected = 0.0;
                for &(k, pd) in field {
                    let d = self.q[k] * pd.clamp(0.0, 1.0);
                    detected += d;
                    self.q[k] -= d;
                }
                self.total = (before - detected).max(0.0);
                match &mut self.misses {
                    Some((m, total)) => {
                        let before = *total;
                        for &(k, pd) in field {
                            let d = m[k] * pd.clamp(0.0, 1.0);
                            m[k] -= d;
                            *total -= d;
                        }
                        *total = total.max(0.0);
                        if before > 0.0 {
                            self.residual *= *total / before;
                        }
                    }
                    None if before > 0.0 => self.residual *= self.total / before,
                    None => {}
                }
                self.changed(Change::Cells(
                    field.iter().map(|(k, _)| *k as u32).collect(),
                ));
            }
            Observation::Hit => {
                if self.misses.is_none() {
                    self.misses = Some((self.q.clone(), self.total));
                }
                let alpha = false_alarm.clamp(0.0, 1.0);
                let mut in_field = vec![false; self.q.len()];
                for &(k, _) in field {
                    in_field[k] = true;
                }
                // Outside the field a hit can only be a false alarm.
                for (k, x) in self.q.iter_mut().enumerate() {
                    if !in_field[k] {
                        *x *= alpha;
                    }
                }
                for &(k, pd) in field {
                    let pd = pd.clamp(0.0, 1.0);
                    self.q[k] *= pd + (1.0 - pd) * alpha;
                }
                self.total = self.q.iter().sum();
                self.changed(Change::All);
            }
        }
        self.settle();
    }
}

impl Clone for Belief {
    fn clone(&self) -> Self {
        Self {
            q: self.q.clone(),
            total: self.total,
            residual: self.residual,
            updates: self.updates,
            id: NEXT_ID.fetch_add(1, Ordering::Relaxed),
            generation: 0,
            changes: VecDeque::new(),
            misses: self.misses.clone(),
        }
    }
}

/// Beliefs are equal when their weights, totals and residuals are: which
/// belief it is and what it remembers of its changes do not count.
impl PartialEq for Belief {
    fn eq(&self, other: &Self) -> bool {
        self.q == other.q
            && self.total == other.total
            && self.residual == other.residual
            && self.updates == other.updates
            && self.misses == other.misses
    }
}
