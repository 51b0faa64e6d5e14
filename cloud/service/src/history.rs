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
        UNIQUE(node, id));";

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
