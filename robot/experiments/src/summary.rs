//! Writing an experiment's typed summary, and printing its values as the
//! summary writes them.

use std::path::Path;

use crate::error::{During, Result};
use serde::Serialize;

/// Writes `summary` as pretty JSON to `path`, keys in alphabetical order at
/// every level (the order the experiments' summaries have always had), so
/// that one run's `summary.json` compares line by line with another's.
pub fn write(path: &Path, summary: &impl Serialize) -> Result<()> {
    let value = serde_json::to_value(summary)?;
    std::fs::write(path, serde_json::to_string_pretty(&value)?)
        .during(|| format!("writing {}", path.display()))
}

/// A value as `summary.json` writes it (`12.0`, `null`, `true`), for the
/// tables the experiments print.
pub fn js(v: &impl Serialize) -> String {
    serde_json::to_value(v).map_or_else(|e| format!("({e})"), |v| v.to_string())
}

/// The median of `v` (the mean of the middle two for an even count), or
/// `None` for no values.
pub fn median(mut v: Vec<f64>) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    })
}
