//! One process per database: an advisory lock (`flock`) on a sidecar
//! `FILE.lock` that holds the holder's pid. The kernel releases it when the
//! process ends, however it ends (kill -9 included), so a stale lock file
//! never blocks a restart. The file itself is left in place: removing it
//! would let two processes lock two different files of the same name.
//!
//! Also here: telling a user *why* the disk refused a file (full, read-only,
//! missing or unwritable directory), which SQLite's own codes do not say.

use std::fs::{File, OpenOptions, TryLockError};
use std::io::{ErrorKind, Read, Write};
use std::path::{Path, PathBuf};

use crate::StoreError;

/// `FILE.lock` beside the database `FILE`.
pub fn lock_path(db: &Path) -> PathBuf {
    let mut p = db.as_os_str().to_owned();
    p.push(".lock");
    PathBuf::from(p)
}

/// Deletes a database that is no longer wanted, with its WAL,
/// shared-memory and lock files, whichever exist (a throwaway store, or a
/// partial salvage). Never call it on a store a process may still hold.
pub fn remove_store_files(db: &Path) {
    for suffix in ["", "-wal", "-shm", ".lock"] {
        let mut p = db.as_os_str().to_owned();
        p.push(suffix);
        let _ = std::fs::remove_file(PathBuf::from(p));
    }
}

/// The held lock; released when dropped (or when the process ends).
#[derive(Debug)]
pub(crate) struct DbLock {
    _file: File,
}

impl DbLock {
    /// Takes the lock of the database `db`, or says who holds it.
    pub fn acquire(db: &Path) -> Result<Self, StoreError> {
        let path = lock_path(db);
        let mut file = OpenOptions::new()
            .read(true)
            .write(true)
            .create(true)
            .truncate(false)
            .open(&path)
            .map_err(|e| disk_error(db, &path, &e))?;
        match file.try_lock() {
            Ok(()) => {}
            Err(TryLockError::WouldBlock) => {
                let mut text = String::new();
                // The holder writes its pid just after locking; a holder
                // caught in between is reported without one.
                let _ = file.read_to_string(&mut text);
                return Err(StoreError::Locked {
                    path: db.to_owned(),
                    pid: text.trim().parse().ok(),
                });
            }
            Err(TryLockError::Error(e)) => return Err(disk_error(db, &path, &e)),
        }
        let pid = format!("{}\n", std::process::id());
        file.set_len(0)
            .and_then(|()| file.write_all(pid.as_bytes()))
            .and_then(|()| file.sync_all())
            .map_err(|e| disk_error(db, &path, &e))?;
        Ok(Self { _file: file })
    }
}

/// The directory holding `file` (`.` for a bare name).
pub(crate) fn dir_of(file: &Path) -> PathBuf {
    match file.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_owned(),
        _ => PathBuf::from("."),
    }
}

/// What is wrong with the disk under `dir`, as a clause with its fix, when
/// the operating system says so: an I/O error kind of full, read-only,
/// missing or permission.
pub(crate) fn explain_io(dir: &Path, e: &std::io::Error) -> Option<String> {
    let exists = dir.is_dir();
    let dir = dir.display();
    Some(match e.kind() {
        // A directory that is there but takes no files (`/proc`).
        ErrorKind::NotFound if exists => format!(
            "files cannot be created in {dir}; give --db a path on a writable disk"
        ),
        ErrorKind::StorageFull | ErrorKind::QuotaExceeded => format!(
            "the disk holding {dir} is full; free space there, or start with --db on another disk"
        ),
        ErrorKind::ReadOnlyFilesystem => format!(
            "{dir} is on a read-only file system; remount it read-write, or start with --db on a writable disk"
        ),
        ErrorKind::NotFound => format!(
            "the directory {dir} does not exist; create it, or give --db a path in an existing directory"
        ),
        ErrorKind::NotADirectory => {
            format!("{dir} is not a directory; give --db a path in a directory")
        }
        ErrorKind::PermissionDenied => format!(
            "{dir} is not writable by this user; fix its permissions, or give --db a writable path"
        ),
        _ => return None,
    })
}

/// Probes the directory of `db` to tell why SQLite could not use it: writes
/// and syncs a small file there (as much as SQLite needs to start: its shared
/// memory index is 32 KiB), then removes it. `None` when the probe succeeds.
pub(crate) fn probe_dir(db: &Path) -> Option<String> {
    let dir = dir_of(db);
    if !dir.is_dir() {
        let e = std::io::Error::from(if dir.exists() {
            ErrorKind::NotADirectory
        } else {
            ErrorKind::NotFound
        });
        return explain_io(&dir, &e);
    }
    let probe = dir.join(format!(".homeseek-probe-{}", std::process::id()));
    let result = OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&probe)
        .and_then(|mut f| {
            f.write_all(&[0u8; 64 * 1024])?;
            f.sync_all()
        });
    let _ = std::fs::remove_file(&probe);
    result.err().and_then(|e| explain_io(&dir, &e))
}

/// A failure to create, open or write one of the store's files (`file`),
/// said as "cannot open store DB: why; fix".
pub(crate) fn disk_error(db: &Path, file: &Path, e: &std::io::Error) -> StoreError {
    let problem = explain_io(&dir_of(file), e)
        .or_else(|| probe_dir(db))
        .unwrap_or_else(|| format!("{}: {e}", file.display()));
    StoreError::Disk {
        path: db.to_owned(),
        problem,
    }
}
