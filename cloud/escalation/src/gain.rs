//! How likely each recogniser is to be right, learnt from outcomes (the
//! user's verdicts on crops): the local recogniser by its confidence, the
//! remote one as a whole. What a remote request is expected to gain is the
//! difference.

use serde::{Deserialize, Serialize};

use crate::{check_range, invalid, InvalidParam};

/// Settings of [`Accuracy`] (every field defaults; unknown fields are
/// refused).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AccuracyParams {
    /// Bins over the local confidence, [0, 1].
    pub bins: usize,
    /// Weight, in outcomes, of the prior that the local recogniser is right
    /// as often as its confidence says.
    pub local_prior_weight: f64,
    /// The remote's accuracy before any outcome.
    pub remote_prior: f64,
    /// Weight of that prior, in outcomes.
    pub remote_prior_weight: f64,
}

impl Default for AccuracyParams {
    fn default() -> Self {
        Self {
            bins: 10,
            local_prior_weight: 4.0,
            remote_prior: 0.9,
            remote_prior_weight: 10.0,
        }
    }
}

impl AccuracyParams {
    /// Refuses a value out of range, naming it.
    pub fn validate(&self) -> Result<(), InvalidParam> {
        if !(1..=1000).contains(&self.bins) {
            return Err(invalid(
                "accuracy.bins",
                format!("{} is not from 1 to 1000", self.bins),
            ));
        }
        check_range(
            "accuracy.local_prior_weight",
            self.local_prior_weight,
            f64::MIN_POSITIVE,
            1e6,
        )?;
        check_range("accuracy.remote_prior", self.remote_prior, 0.0, 1.0)?;
        check_range(
            "accuracy.remote_prior_weight",
            self.remote_prior_weight,
            f64::MIN_POSITIVE,
            1e6,
        )
    }
}

/// Right and total outcomes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
struct Tally {
    right: u64,
    total: u64,
}

impl Tally {
    fn add(&mut self, right: bool) {
        self.right += u64::from(right);
        self.total += 1;
    }

    /// The posterior mean under a Beta prior of mean `prior`, weight `w`.
    fn mean(self, prior: f64, w: f64) -> f64 {
        (self.right as f64 + prior * w) / (self.total as f64 + w)
    }
}

/// The two recognisers' accuracies.
#[derive(Debug, Clone, PartialEq)]
pub struct Accuracy {
    params: AccuracyParams,
    local: Vec<Tally>,
    remote: Tally,
}

impl Accuracy {
    /// No outcome yet: the priors.
    pub fn new(params: AccuracyParams) -> Result<Self, InvalidParam> {
        params.validate()?;
        Ok(Self {
            params,
            local: vec![Tally::default(); params.bins],
            remote: Tally::default(),
        })
    }

    fn bin(&self, confidence: f64) -> usize {
        let n = self.params.bins;
        ((confidence * n as f64) as usize).min(n - 1)
    }

    fn check(confidence: f64) -> Result<(), InvalidParam> {
        check_range("confidence", confidence, 0.0, 1.0)
    }

    /// The chance the local recogniser is right at `confidence` (its best
    /// score, in [0, 1]); 0 for a region it discarded (`None`). The prior
    /// of a bin is the middle of its confidences.
    pub fn local(&self, confidence: Option<f64>) -> Result<f64, InvalidParam> {
        let Some(c) = confidence else { return Ok(0.0) };
        Self::check(c)?;
        let b = self.bin(c);
        let mid = (b as f64 + 0.5) / self.params.bins as f64;
        Ok(self.local[b].mean(mid, self.params.local_prior_weight))
    }

    /// The chance the remote recogniser is right.
    pub fn remote(&self) -> f64 {
        self.remote
            .mean(self.params.remote_prior, self.params.remote_prior_weight)
    }

    /// What a remote request is expected to add to the chance of a right
    /// answer: the remote's accuracy less the local one's, at least 0.
    pub fn expected_gain(&self, confidence: Option<f64>) -> Result<f64, InvalidParam> {
        Ok((self.remote() - self.local(confidence)?).max(0.0))
    }

    /// An outcome of the local recogniser at `confidence`. A discarded
    /// region has no local answer to be right or wrong.
    pub fn record_local(&mut self, confidence: f64, right: bool) -> Result<(), InvalidParam> {
        Self::check(confidence)?;
        let b = self.bin(confidence);
        self.local[b].add(right);
        Ok(())
    }

    /// An outcome of the remote recogniser.
    pub fn record_remote(&mut self, right: bool) {
        self.remote.add(right);
    }
}
