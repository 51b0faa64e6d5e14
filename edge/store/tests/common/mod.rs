//! Helpers shared by the store's integration tests.

#![allow(dead_code)]

use std::path::{Path, PathBuf};

use homeseek_keyexprs::*;
use homeseek_store::*;

/// One second, ns.
pub const S: u64 = 1_000_000_000;

pub fn tag(s: &str) -> Tag {
    Tag::new(s).unwrap()
}

pub fn id(s: &str) -> Id {
    Id::new(s).unwrap()
}

pub fn ev(
    node: &str,
    local_id: u64,
    stamp_s: f64,
    tags: &[&str],
    pos: Option<[f64; 3]>,
) -> Incoming {
    Incoming {
        event: ObjectEvent {
            node: id(node),
            local_id,
            kind: EventKind::Placed,
            stamp_ns: (stamp_s * 1e9) as u64,
            tags: tags
                .iter()
                .map(|t| TagScore {
                    tag: tag(t),
                    score: 0.8,
                })
                .collect(),
            roo: Roo {
                x: 0,
                y: 0,
                w: 10,
                h: 10,
            },
            position_m: pos,
            source: Source::Tracking,
            placed_local_id: None,
        },
        received_ns: (stamp_s * 1e9) as u64 + 1,
    }
}

pub fn latest(store: &Store, t: &str) -> Result<Location, Miss> {
    let core = store.core();
    let core = read_core(&core);
    core.latest(&tag(t), TimeWindow::default())
        .map(|g| g.location(&tag(t)))
}

/// A directory of its own, removed on drop (a `tempfile` directory; `.0` is its path).
pub struct Dir(pub PathBuf, tempfile::TempDir);
impl Dir {
    pub fn new(name: &str) -> Self {
        let d = tempfile::Builder::new()
            .prefix(&format!("homeseek-store-{name}-"))
            .tempdir()
            .unwrap();
        Self(d.path().to_owned(), d)
    }
    pub fn path(&self, f: &str) -> PathBuf {
        self.0.join(f)
    }
}

/// Opens (or creates) the store at `p` with the default merge rules.
pub fn open(p: &Path) -> Store {
    Store::open(p, MergeConfig::default()).unwrap()
}
