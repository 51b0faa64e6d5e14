//! A home's labelled sample history in the cloud: one SQLite file per home,
//! `<data>/<home>/history.sqlite`, that several workers on one host may
//! share (WAL). A sample is `(node, id)`; storing it again changes nothing.
//! Nodes forget their oldest samples; the cloud keeps them all.

use std::path::{Path, PathBuf};

use homeseek_keyexprs::cloud::CloudSample;
use homeseek_keyexprs::{Id, Tag};
use rusqlite::{params, Connection};

use crate::CloudError;

const SCHEMA: &str = "
    CREATE TABLE IF NOT EXISTS samples(
        seq INTEGER PRIMARY KEY,
        node TEXT NOT NULL,
        id INTEGER NOT NULL,
        tag TEXT NOT NULL,
        stamp_ns INTEGER NOT NULL,
        jpeg BLOB NOT NULL,
        UNIQUE(node, id));
    CREATE TABLE IF NOT EXISTS models(
        node TEXT NOT NULL,
        version INTEGER NOT NULL,
        trained_ns INTEGER NOT NULL,
        samples INTEGER NOT NULL,
        upto_seq INTEGER NOT NULL,
        model BLOB NOT NULL,
        PRIMARY KEY(node, version));
    CREATE TABLE IF NOT EXISTS nodes(
        node TEXT PRIMARY KEY,
        asked_ns INTEGER NOT NULL);";

/// One stored sample.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Stored {
    /// Its place in the history (increasing; what a reader has seen up to).
    pub seq: i64,
    /// The sender.
    pub node: Id,
    /// What it shows.
    pub tag: Tag,
    /// When it was taken, UNIX ns.
    pub stamp_ns: u64,
    /// The crop.
    pub jpeg: Vec<u8>,
}

/// A model the cloud trained for a node, as kept.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StoredModel {
    /// The node.
    pub node: Id,
    /// Its version for the node (1, 2, …).
    pub version: u64,
    /// When it was trained, UNIX ns.
    pub trained_ns: u64,
    /// Samples it was trained on.
    pub samples: u64,
    /// The history's newest sample then.
    pub upto_seq: i64,
    /// The model file.
    pub model: Vec<u8>,
}

/// The directory holding everything the cloud keeps for `home`.
pub fn home_dir(data: &Path, home: &Id) -> PathBuf {
    data.join(home.as_str())
}

/// One home's history.
pub struct History {
    conn: Connection,
    path: PathBuf,
}

impl std::fmt::Debug for History {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("History").field("path", &self.path).finish()
    }
}

fn db_error(path: &Path, e: rusqlite::Error) -> CloudError {
    CloudError::History {
        path: path.to_path_buf(),
        detail: e.to_string(),
    }
}

impl History {
    /// Opens (or creates) the history of `home` under `data`.
    pub fn open(data: &Path, home: &Id) -> Result<Self, CloudError> {
        let dir = home_dir(data, home);
        std::fs::create_dir_all(&dir).map_err(|e| CloudError::History {
            path: dir.clone(),
            detail: format!("cannot create the directory: {e}"),
        })?;
        let path = dir.join("history.sqlite");
        let conn = crate::open_sqlite(&path, SCHEMA)?;
        Ok(Self { conn, path })
    }

    /// Stores an upload in one transaction, durable on return; how many of
    /// its samples were new.
    pub fn store(&mut self, node: &Id, samples: &[CloudSample]) -> Result<u64, CloudError> {
        let path = self.path.clone();
        let fail = |e| db_error(&path, e);
        let tx = self.conn.transaction().map_err(fail)?;
        let mut new = 0u64;
        {
            let mut insert = tx
                .prepare_cached(
                    "INSERT OR IGNORE INTO samples(node, id, tag, stamp_ns, jpeg) VALUES(?1, ?2, ?3, ?4, ?5)",
                )
                .map_err(fail)?;
            for s in samples {
                new += insert
                    .execute(params![
                        node.as_str(),
                        s.id as i64,
                        s.tag.as_str(),
                        s.stamp_ns as i64,
                        s.jpeg
                    ])
                    .map_err(fail)? as u64;
            }
        }
        tx.commit().map_err(fail)?;
        Ok(new)
    }

    /// How many samples it holds.
    pub fn len(&self) -> Result<u64, CloudError> {
        self.conn
            .query_row("SELECT COUNT(*) FROM samples", [], |r| r.get::<_, i64>(0))
            .map(|n| n as u64)
            .map_err(|e| db_error(&self.path, e))
    }

    /// Whether it holds none.
    pub fn is_empty(&self) -> Result<bool, CloudError> {
        Ok(self.len()? == 0)
    }

    /// The newest sample's place in the history (0 when empty).
    pub fn last_seq(&self) -> Result<i64, CloudError> {
        self.conn
            .query_row("SELECT COALESCE(MAX(seq), 0) FROM samples", [], |r| {
                r.get(0)
            })
            .map_err(|e| db_error(&self.path, e))
    }

    /// Remembers that `node` asks for the cloud's models (at `now_ns`):
    /// the nodes a retraining of every node trains for.
    pub fn node_asked(&mut self, node: &Id, now_ns: u64) -> Result<(), CloudError> {
        self.conn
            .execute(
                "INSERT INTO nodes(node, asked_ns) VALUES(?1, ?2)
                 ON CONFLICT(node) DO UPDATE SET asked_ns = excluded.asked_ns",
                params![node.as_str(), now_ns as i64],
            )
            .map(|_| ())
            .map_err(|e| db_error(&self.path, e))
    }

    /// The nodes that have asked for models, by name.
    pub fn model_nodes(&self) -> Result<Vec<Id>, CloudError> {
        let fail = |e| db_error(&self.path, e);
        let mut q = self
            .conn
            .prepare_cached("SELECT node FROM nodes ORDER BY node")
            .map_err(fail)?;
        let names = q
            .query_map([], |r| r.get::<_, String>(0))
            .map_err(fail)?
            .collect::<Result<Vec<_>, _>>()
            .map_err(fail)?;
        names
            .iter()
            .map(|n| {
                Id::new(n).map_err(|e| CloudError::History {
                    path: self.path.clone(),
                    detail: format!("node `{n}`: {e}"),
                })
            })
            .collect()
    }

    /// Keeps the model `model(version)` makes as the next version of
    /// `node`'s model, unless (`force` false) a model as new (trained up to
    /// `upto_seq` or later) is already kept, which another worker on this
    /// history trained meanwhile: then `None`. The version is the next of
    /// the node's, decided in the same transaction; only the newest is kept.
    pub fn store_model(
        &mut self,
        node: &Id,
        trained_ns: u64,
        samples: u64,
        upto_seq: i64,
        force: bool,
        model: impl FnOnce(u64) -> Result<Vec<u8>, CloudError>,
    ) -> Result<Option<u64>, CloudError> {
        let path = self.path.clone();
        let fail = |e| db_error(&path, e);
        let tx = self
            .conn
            .transaction_with_behavior(rusqlite::TransactionBehavior::Immediate)
            .map_err(fail)?;
        let (last, upto): (i64, i64) = tx
            .query_row(
                "SELECT COALESCE(MAX(version), 0), COALESCE(MAX(upto_seq), -1) FROM models WHERE node = ?1",
                [node.as_str()],
                |r| Ok((r.get(0)?, r.get(1)?)),
            )
            .map_err(fail)?;
        if !force && upto >= upto_seq {
            return Ok(None);
        }
        let version = last as u64 + 1;
        let bytes = model(version)?;
        tx.execute(
            "INSERT INTO models(node, version, trained_ns, samples, upto_seq, model) VALUES(?1, ?2, ?3, ?4, ?5, ?6)",
            params![node.as_str(), version as i64, trained_ns as i64, samples as i64, upto_seq, bytes],
        )
        .map_err(fail)?;
        // Older versions are of no use to a node: only the newest is kept.
        tx.execute(
            "DELETE FROM models WHERE node = ?1 AND version < ?2",
            params![node.as_str(), version as i64],
        )
        .map_err(fail)?;
        tx.commit().map_err(fail)?;
        Ok(Some(version))
    }

    /// The newest model kept for `node`, if any.
    pub fn latest_model(&self, node: &Id) -> Result<Option<StoredModel>, CloudError> {
        self.model_after(node, 0)
    }

    /// The history's newest sample when `node`'s newest model was trained
    /// (its `upto_seq`), without reading the model; `None` with no model.
    pub fn model_upto(&self, node: &Id) -> Result<Option<i64>, CloudError> {
        self.conn
            .query_row(
                "SELECT MAX(upto_seq) FROM models WHERE node = ?1",
                [node.as_str()],
                |r| r.get::<_, Option<i64>>(0),
            )
            .map_err(|e| db_error(&self.path, e))
    }

    /// The newest model kept for `node` if its version is above `after`:
    /// the model's bytes are read only then (a node that holds the newest
    /// asks often, and a model is megabytes).
    pub fn model_after(&self, node: &Id, after: u64) -> Result<Option<StoredModel>, CloudError> {
        let fail = |e| db_error(&self.path, e);
        let after = i64::try_from(after).unwrap_or(i64::MAX);
        let row = self
            .conn
            .query_row(
                "SELECT version, trained_ns, samples, upto_seq, model FROM models
                 WHERE node = ?1 AND version > ?2 ORDER BY version DESC LIMIT 1",
                params![node.as_str(), after],
                |r| {
                    Ok((
                        r.get::<_, i64>(0)?,
                        r.get::<_, i64>(1)?,
                        r.get::<_, i64>(2)?,
                        r.get::<_, i64>(3)?,
                        r.get::<_, Vec<u8>>(4)?,
                    ))
                },
            )
            .map(Some)
            .or_else(|e| match e {
                rusqlite::Error::QueryReturnedNoRows => Ok(None),
                e => Err(e),
            })
            .map_err(fail)?;
        Ok(row.map(
            |(version, trained_ns, samples, upto_seq, model)| StoredModel {
                node: node.clone(),
                version: version.max(0) as u64,
                trained_ns: trained_ns.max(0) as u64,
                samples: samples.max(0) as u64,
                upto_seq,
                model,
            },
        ))
    }

    /// The samples stored after `seq` (0: all), oldest first. A row that
    /// is not what this build writes (a bad tag or node) is an error naming it.
    pub fn since(&self, seq: i64) -> Result<Vec<Stored>, CloudError> {
        let fail = |e| db_error(&self.path, e);
        let mut q = self
            .conn
            .prepare_cached(
                "SELECT seq, node, tag, stamp_ns, jpeg FROM samples WHERE seq > ?1 ORDER BY seq",
            )
            .map_err(fail)?;
        let rows = q
            .query_map([seq], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    r.get::<_, String>(1)?,
                    r.get::<_, String>(2)?,
                    r.get::<_, i64>(3)?,
                    r.get::<_, Vec<u8>>(4)?,
                ))
            })
            .map_err(fail)?;
        let mut out = Vec::new();
        for row in rows {
            let (seq, node, tag, stamp_ns, jpeg) = row.map_err(fail)?;
            let bad = |what: &str, detail: String| CloudError::History {
                path: self.path.clone(),
                detail: format!("sample {seq}: {what}: {detail}"),
            };
            out.push(Stored {
                seq,
                node: Id::new(&node).map_err(|e| bad("node", e.to_string()))?,
                tag: Tag::new(&tag).map_err(|e| bad("tag", e.to_string()))?,
                stamp_ns: u64::try_from(stamp_ns)
                    .map_err(|_| bad("stamp_ns", format!("{stamp_ns} is negative")))?,
                jpeg,
            });
        }
        Ok(out)
    }
}

/// What [`forget`] removed.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Forgotten {
    /// Files removed (the history, its journal, models, logs).
    pub files: u64,
    /// Their bytes.
    pub bytes: u64,
}

/// The lock every worker holds shared on its data directory while it
/// runs, and [`forget`] takes exclusively: a home's files are deleted only
/// when no worker has them open (its memory would keep the samples).
#[derive(Debug)]
pub struct DataLock {
    _file: std::fs::File,
}

const LOCK_FILE: &str = ".workers.lock";

impl DataLock {
    fn open(data: &Path) -> Result<std::fs::File, CloudError> {
        std::fs::create_dir_all(data).map_err(|e| CloudError::History {
            path: data.to_path_buf(),
            detail: format!("cannot create the directory: {e}"),
        })?;
        let path = data.join(LOCK_FILE);
        std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| CloudError::History {
                path,
                detail: e.to_string(),
            })
    }

    /// A worker's hold on `data` (shared with the other workers there).
    pub fn worker(data: &Path) -> Result<Self, CloudError> {
        let file = Self::open(data)?;
        file.try_lock_shared().map_err(|e| CloudError::History {
            path: data.join(LOCK_FILE),
            detail: format!("cannot take the workers' lock: {e}"),
        })?;
        Ok(Self { _file: file })
    }
}

/// Deletes everything the cloud holds for `home` under `data`: its
/// directory and all in it (today its samples and their journal). Refused
/// while a worker runs on `data`; a home with nothing held is not an error
/// (forgetting twice is harmless); a home path that is a link or a file is
/// refused rather than followed.
pub fn forget(data: &Path, home: &Id) -> Result<Forgotten, CloudError> {
    if !data.is_dir() {
        return Ok(Forgotten::default());
    }
    let lock = DataLock::open(data)?;
    match lock.try_lock() {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            return Err(CloudError::WorkersRunning(data.to_path_buf()))
        }
        Err(std::fs::TryLockError::Error(e)) => {
            return Err(CloudError::History {
                path: data.join(LOCK_FILE),
                detail: e.to_string(),
            })
        }
    }
    let dir = home_dir(data, home);
    let mut done = Forgotten::default();
    match std::fs::symlink_metadata(&dir) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(done),
        Err(e) => {
            return Err(CloudError::History {
                path: dir,
                detail: e.to_string(),
            })
        }
        Ok(m) if !m.is_dir() => {
            return Err(CloudError::History {
                path: dir,
                detail: "is not a directory (a link or a file); remove it by hand".into(),
            })
        }
        Ok(_) => {}
    }
    tally(&dir, &mut done)?;
    std::fs::remove_dir_all(&dir).map_err(|e| CloudError::History {
        path: dir.clone(),
        detail: format!("cannot remove: {e}"),
    })?;
    Ok(done)
}

fn tally(dir: &Path, done: &mut Forgotten) -> Result<(), CloudError> {
    let fail = |e: std::io::Error| CloudError::History {
        path: dir.to_path_buf(),
        detail: e.to_string(),
    };
    for entry in std::fs::read_dir(dir).map_err(fail)? {
        let entry = entry.map_err(fail)?;
        let m = std::fs::symlink_metadata(entry.path()).map_err(fail)?;
        if m.is_dir() {
            tally(&entry.path(), done)?;
        } else {
            done.files += 1;
            done.bytes += m.len();
        }
    }
    Ok(())
}
