//! Each home's budget of remote requests: at most so many in any window of
//! so long (a sliding window over the requests' stamps, on the clock the
//! caller passes in).

use std::collections::{BTreeMap, VecDeque};

use serde::{Deserialize, Serialize};

use crate::{check_range, invalid, InvalidParam};

/// Settings of [`Budget`] (every field defaults; unknown fields are
/// refused).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BudgetParams {
    /// Remote requests a home may make in any window.
    pub requests: u32,
    /// The window, s.
    pub window_s: f64,
}

impl Default for BudgetParams {
    fn default() -> Self {
        Self {
            requests: 200,
            window_s: 3600.0,
        }
    }
}

impl BudgetParams {
    /// Refuses a value out of range, naming it.
    pub fn validate(&self) -> Result<(), InvalidParam> {
        check_range("budget.window_s", self.window_s, 1.0, 31.0 * 86_400.0)?;
        if self.requests > 1_000_000 {
            return Err(invalid(
                "budget.requests",
                format!("{} is more than 1000000", self.requests),
            ));
        }
        Ok(())
    }
}

/// The requests each home made in the current window.
#[derive(Debug, Clone, PartialEq)]
pub struct Budget {
    params: BudgetParams,
    window_ns: u64,
    spent: BTreeMap<String, VecDeque<u64>>,
}

impl Budget {
    /// Nothing spent yet.
    pub fn new(params: BudgetParams) -> Result<Self, InvalidParam> {
        params.validate()?;
        Ok(Self {
            params,
            window_ns: (params.window_s * 1e9) as u64,
            spent: BTreeMap::new(),
        })
    }

    /// Its settings.
    pub fn params(&self) -> &BudgetParams {
        &self.params
    }

    fn expire(&mut self, home: &str, now_ns: u64) -> &mut VecDeque<u64> {
        let w = self.window_ns;
        let q = self.spent.entry(home.to_string()).or_default();
        while q.front().is_some_and(|&t| now_ns.saturating_sub(t) >= w) {
            q.pop_front();
        }
        q
    }

    /// Requests `home` may still make at `now_ns`.
    pub fn remaining(&mut self, home: &str, now_ns: u64) -> u32 {
        let limit = self.params.requests;
        let used = self.expire(home, now_ns).len() as u32;
        limit.saturating_sub(used)
    }

    /// Spends one request of `home` at `now_ns`, if any is left; whether it
    /// was. A stamp older than the home's last one counts as that one (a
    /// clock stepped back never frees the budget).
    pub fn try_spend(&mut self, home: &str, now_ns: u64) -> bool {
        let limit = self.params.requests as usize;
        let q = self.expire(home, now_ns);
        if q.len() >= limit {
            return false;
        }
        let t = q.back().map_or(now_ns, |&last| last.max(now_ns));
        q.push_back(t);
        true
    }
}
