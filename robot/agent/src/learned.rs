//! What an agent has learned of its team, kept across searches in its
//! state directory (section 6.2's limits, `homeseek_search::limits`): one
//! CBOR file an agent, map and grid, `limits-<agent>-<map>-<res mm>mm.cbor`
//! (agents simulated in one process may share a directory), versioned and
//! checked on load. A file that does not load or does not fit is refused by
//! name and left as it is (nothing stored is lost): the agent then plans
//! without limits and learns nothing until it is fixed or moved away.

use std::path::{Path, PathBuf};

use homeseek_keyexprs::agents::{LearnedLimits, MAX_LEARNED_AGENTS};
use homeseek_keyexprs::Id;
use homeseek_search::grid::Grid;
use homeseek_search::limits::Learned;

/// Where agent `agent`'s learned limits of map `map` on `grid` live in `dir`.
pub fn path(dir: &Path, agent: &str, map: &str, grid: &Grid) -> PathBuf {
    dir.join(format!(
        "limits-{agent}-{map}-{:.0}mm.cbor",
        (grid.res_m * 1000.0).round()
    ))
}

/// Loads them (nothing learned yet where there is no file); an error names
/// the file and what is wrong with it.
pub fn load(dir: &Path, agent: &str, map: &str, grid: &Grid) -> Result<Learned, String> {
    let path = path(dir, agent, map, grid);
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Learned::new(map, grid)),
        Err(e) => return Err(format!("{}: {e}", path.display())),
    };
    let learned: Learned = ciborium::from_reader(bytes.as_slice())
        .map_err(|e| format!("{}: not learned limits: {e}", path.display()))?;
    learned
        .check(map, grid)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    Ok(learned)
}

/// Saves them beside their file, then renames it: a crash mid-write
/// leaves the last good file.
pub fn save(dir: &Path, agent: &str, learned: &Learned, grid: &Grid) -> Result<PathBuf, String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let path = path(dir, agent, &learned.map, grid);
    let mut bytes = Vec::new();
    ciborium::into_writer(learned, &mut bytes).map_err(|e| format!("encoding: {e}"))?;
    crate::dump::write_whole(&path, &bytes)?;
    Ok(path)
}

/// What its AgentCaps say of it: what was learned, or why the stored file
/// is refused; `None` where nothing was learned yet.
pub fn shown(loaded: Result<&Learned, &str>) -> Option<LearnedLimits> {
    let ids = |names: &mut dyn Iterator<Item = &String>| -> Vec<Id> {
        names
            .filter_map(|n| Id::new(n).ok())
            .take(MAX_LEARNED_AGENTS)
            .collect()
    };
    match loaded {
        Ok(l) if l.searches == 0 => None,
        Ok(l) => Some(LearnedLimits {
            searches: l.searches,
            reach_of: ids(&mut l.reach.keys()),
            misses_of: ids(&mut l.obs.keys()),
            refused: None,
        }),
        Err(e) => Some(LearnedLimits {
            searches: 0,
            reach_of: Vec::new(),
            misses_of: Vec::new(),
            refused: Some(e.chars().take(500).collect()),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use homeseek_search::limits::LearnedMap;
    use homeseek_search::map::HomeMap;

    fn grid() -> Grid {
        let map = HomeMap::parse(
            "name = \"hall\"\n[room]\nwidth_m = 2.0\ndepth_m = 1.0\nheight_m = 2.5\n",
            "hall",
        )
        .unwrap();
        Grid::new(&map, 0.5).unwrap()
    }

    #[test]
    fn learned_limits_come_back_as_saved_and_a_bad_file_is_refused_by_name_and_kept() {
        let dir = tempfile::tempdir().unwrap();
        let g = grid();
        // Nothing yet: nothing learned.
        let fresh = load(dir.path(), "me", "hall", &g).unwrap();
        assert_eq!(fresh.searches, 0);
        let mut l = fresh;
        let mut m = LearnedMap::new("ptz-a", g.len());
        m.sum[3] = 2.5;
        l.reach.insert("ptz-a".into(), m);
        l.searches = 4;
        let saved = save(dir.path(), "me", &l, &g).unwrap();
        assert_eq!(saved, path(dir.path(), "me", "hall", &g));
        assert_eq!(load(dir.path(), "me", "hall", &g).unwrap(), l);
        // Another grid of the same map is another file.
        let coarse = Grid::new(
            &HomeMap::parse(
                "name = \"hall\"\n[room]\nwidth_m = 2.0\ndepth_m = 1.0\nheight_m = 2.5\n",
                "hall",
            )
            .unwrap(),
            0.25,
        )
        .unwrap();
        assert_eq!(load(dir.path(), "me", "hall", &coarse).unwrap().searches, 0);
        // A damaged file: refused, naming it, and left as it was.
        std::fs::write(&saved, b"\xff\x00 not cbor").unwrap();
        let e = load(dir.path(), "me", "hall", &g).unwrap_err();
        assert!(
            e.contains("limits-me-hall-500mm.cbor") && e.contains("not learned limits"),
            "{e}"
        );
        assert_eq!(std::fs::read(&saved).unwrap(), b"\xff\x00 not cbor");
        // A file of another version: refused by its version.
        let mut old = l.clone();
        old.version = 0;
        save(dir.path(), "me", &old, &g).unwrap();
        let e = load(dir.path(), "me", "hall", &g).unwrap_err();
        assert!(e.contains("version 0"), "{e}");
    }
}
