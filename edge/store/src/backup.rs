//! Backup and restore of a store: a consistent copy of the database while a
//! gateway writes it, checked record by record before it is kept; and a
//! restore that refuses while a process holds the store, keeps what it
//! replaces, and puts the copy in place atomically.

use std::path::{Path, PathBuf};

use rusqlite::{Connection, OpenFlags};

use crate::check::{check, CheckReport};
use crate::db::open_error;
use crate::lock::{dir_of, disk_error, DbLock};
use crate::StoreError;

/// What a backup or a restore wrote.
#[derive(Debug, Clone)]
pub struct Copied {
    /// The file written.
    pub path: PathBuf,
    /// Its check: every record read back and replayed.
    pub report: CheckReport,
    /// Bytes.
    pub bytes: u64,
    /// On restore: where the store it replaced was moved (with its `-wal`
    /// and `-shm`), or `None` when there was none.
    pub kept: Option<PathBuf>,
}

fn partial_of(path: &Path) -> PathBuf {
    let mut p = path.as_os_str().to_owned();
    p.push(".partial");
    PathBuf::from(p)
}

fn with_suffix(path: &Path, suffix: &str) -> PathBuf {
    let mut p = path.as_os_str().to_owned();
    p.push(suffix);
    PathBuf::from(p)
}

fn sync_dir(path: &Path) -> std::io::Result<()> {
    std::fs::File::open(dir_of(path)).and_then(|d| d.sync_all())
}

/// A store that fails its check is not a copy to keep.
fn damaged(path: &Path, report: &CheckReport) -> StoreError {
    StoreError::Config(format!(
        "{} fails its check ({} problem(s), the first: {}); nothing was kept",
        path.display(),
        report.problems.len(),
        report
            .problems
            .first()
            .map(|p| p.to_string())
            .unwrap_or_default()
    ))
}

/// Copies the store `db` to `out` (which must not exist) as one consistent
/// snapshot (SQLite's `VACUUM INTO` inside a read transaction), while a
/// gateway may be writing it: the copy holds every record committed when
/// it began and none after. The copy is checked before it takes its name.
pub fn backup(db: &Path, out: &Path) -> Result<Copied, StoreError> {
    if out.exists() {
        return Err(StoreError::Config(format!(
            "{} already exists; give --out a new file",
            out.display()
        )));
    }
    // Refuse anything that is not a store before copying it.
    let source = check(db)?;
    if !source.clean() {
        return Err(damaged(db, &source));
    }
    let partial = partial_of(out);
    let _ = std::fs::remove_file(&partial);
    let copy = || -> Result<(), rusqlite::Error> {
        let conn = Connection::open_with_flags(
            db,
            OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )?;
        conn.busy_timeout(std::time::Duration::from_secs(5))?;
        conn.execute("VACUUM INTO ?1", [partial.to_string_lossy()])?;
        Ok(())
    };
    if let Err(e) = copy() {
        let _ = std::fs::remove_file(&partial);
        return Err(match e.sqlite_error_code() {
            Some(rusqlite::ErrorCode::CannotOpen | rusqlite::ErrorCode::DiskFull) => {
                disk_error(out, &partial, &std::io::Error::other(e.to_string()))
            }
            _ => open_error(db, e),
        });
    }
    let kept = (|| {
        std::fs::File::open(&partial)?.sync_all()?;
        std::fs::rename(&partial, out)?;
        sync_dir(out)
    })();
    if let Err(e) = kept {
        let _ = std::fs::remove_file(&partial);
        return Err(disk_error(out, out, &e));
    }
    let report = check(out)?;
    if !report.clean() {
        let _ = std::fs::remove_file(out);
        return Err(damaged(out, &report));
    }
    Ok(Copied {
        bytes: std::fs::metadata(out).map(|m| m.len()).unwrap_or(0),
        path: out.to_owned(),
        report,
        kept: None,
    })
}

/// Puts the backup `from` in place of the store `db`. Refused while any
/// process holds `db` (stop its gateway first) and when `from` fails its
/// check. A store already at `db` is moved aside, never deleted, to
/// `DB.before-restore-<UTC stamp>` (with its `-wal` and `-shm`), and the
/// copy takes the name `db` in one rename.
pub fn restore(from: &Path, db: &Path, stamp: &str) -> Result<Copied, StoreError> {
    let report = check(from)?;
    if !report.clean() {
        return Err(damaged(from, &report));
    }
    let lock = DbLock::acquire(db)?;
    let partial = partial_of(db);
    let _ = std::fs::remove_file(&partial);
    if let Err(e) =
        std::fs::copy(from, &partial).and_then(|_| std::fs::File::open(&partial)?.sync_all())
    {
        let _ = std::fs::remove_file(&partial);
        return Err(disk_error(db, &partial, &e));
    }
    let mut kept = None;
    if db.exists() {
        let aside = with_suffix(db, &format!(".before-restore-{stamp}"));
        if aside.exists() {
            let _ = std::fs::remove_file(&partial);
            return Err(StoreError::Config(format!(
                "{} already exists; move it away and restore again",
                aside.display()
            )));
        }
        for suffix in ["-wal", "-shm", ""] {
            let f = with_suffix(db, suffix);
            if f.exists() {
                if let Err(e) = std::fs::rename(&f, with_suffix(&aside, suffix)) {
                    let _ = std::fs::remove_file(&partial);
                    return Err(disk_error(db, &f, &e));
                }
            }
        }
        kept = Some(aside);
    }
    if let Err(e) = std::fs::rename(&partial, db).and_then(|()| sync_dir(db)) {
        return Err(disk_error(db, db, &e));
    }
    drop(lock);
    let report = check(db)?;
    Ok(Copied {
        bytes: std::fs::metadata(db).map(|m| m.len()).unwrap_or(0),
        path: db.to_owned(),
        report,
        kept,
    })
}
