//! What an agent fused in one search, written at its end when asked
//! (`AgentConfig::belief_out`): the belief it started from and ended
//! with, every look it fused in the order it fused them, and what it
//! dropped. Fusion is exactly once per (agent, sequence number) and
//! commutes, so fusing `looks` in any order into `initial_pdf` gives `pdf`
//! back; the team tests check that over real processes.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use homeseek_keyexprs::team::TeamLook;
use serde::{Deserialize, Serialize};

/// One agent's fused state at the end of one search.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BeliefDump {
    /// The search.
    pub search_id: u64,
    /// The agent.
    pub agent: String,
    /// How its search ended (`SearchState` in words).
    pub state: String,
    /// The grid's cell size, metres, and its number of cells.
    pub res_m: f64,
    /// Cells of the grid.
    pub cells: usize,
    /// Its PDF before any look: the prior over what it can see.
    pub initial_pdf: Vec<f64>,
    /// Its PDF at the end.
    pub pdf: Vec<f64>,
    /// The probability, over what it sees, that the object is unfound.
    pub residual: f64,
    /// Every look fused (its own and its teammates'), in the order fused.
    pub looks: Vec<TeamLook>,
    /// Looks heard again after they were fused.
    pub duplicates: u64,
    /// Intents dropped as stale.
    pub stale: u64,
    /// Intents that lapsed without their look.
    pub lapsed: u64,
    /// Times it fetched the session's log (at the start, and on a gap).
    pub log_fetches: u64,
    /// Teammates' looks it knew of but never fused (gaps left at the end).
    pub missing: u64,
    /// Team messages dropped, by `<key pattern>: <reason>`.
    pub dropped: BTreeMap<String, u64>,
}

impl BeliefDump {
    /// Where an agent's dump of a search goes in `dir`.
    pub fn path(dir: &Path, agent: &str, search_id: u64) -> PathBuf {
        dir.join(format!("{agent}-{search_id}.json"))
    }

    /// Writes it into `dir` beside its name, then renames it, so that a
    /// reader waiting for the file never reads it half written.
    pub fn write(&self, dir: &Path) -> Result<PathBuf, String> {
        let path = Self::path(dir, &self.agent, self.search_id);
        let text = serde_json::to_vec(self).map_err(|e| format!("encoding: {e}"))?;
        write_whole(&path, &text)?;
        Ok(path)
    }
}

/// Writes `bytes` to a file beside `path` (`<path>.part`), then renames it
/// over `path`: a reader never sees it half written, and a crash mid-write
/// leaves the last good file.
pub(crate) fn write_whole(path: &Path, bytes: &[u8]) -> Result<(), String> {
    let mut part = path.as_os_str().to_owned();
    part.push(".part");
    let part = PathBuf::from(part);
    std::fs::write(&part, bytes).map_err(|e| format!("{}: {e}", part.display()))?;
    std::fs::rename(&part, path).map_err(|e| format!("{}: {e}", path.display()))
}
