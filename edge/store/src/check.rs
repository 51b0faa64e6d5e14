//! Checking and salvaging a store file, for `homeseek store check|salvage`.
//!
//! [`check`] reads a store without writing to it (SQLite read-only) and
//! lists every problem: SQLite's `integrity_check`, the settings' checksum,
//! and each log record and outbox entry (checksum, decoding, gaps, feedback
//! that no longer resolves). [`salvage`] writes a new store from the good
//! records, in order, and says what it skipped.

use std::path::{Path, PathBuf};

use crate::core::{Core, MergeConfig};
use crate::db::{self, Db, LogRecord, OutboxRow, Place, Problem, RecordFault, Scanned};
use crate::lock::DbLock;
use crate::{replay_record, StoreError};

/// What [`check`] found.
#[derive(Debug, Clone, Default)]
pub struct CheckReport {
    /// The store's schema version.
    pub schema: i64,
    /// Log records that passed every check.
    pub good_records: u64,
    /// Sightings among them.
    pub sightings: u64,
    /// Feedback among them.
    pub feedback: u64,
    /// Tag edits (forget, rename, merge) among them.
    pub tag_edits: u64,
    /// Cloud answers (CloudSighting) among them.
    pub cloud_answers: u64,
    /// Outbox entries that passed.
    pub good_outbox: u64,
    /// Damage, in order (the store is refused while there is any).
    pub problems: Vec<Problem>,
    /// Harmless findings (records the store ignores on replay).
    pub notes: Vec<Problem>,
}

impl CheckReport {
    /// Whether nothing is damaged.
    pub fn clean(&self) -> bool {
        self.problems.is_empty()
    }
}

/// Counts a checked record into the report and replays it into `core`.
fn tally(
    report: &mut CheckReport,
    core: &mut Core,
    seq: i64,
    rec: &LogRecord,
) -> Result<(), RecordFault> {
    let outcome = replay_record(core, rec)?;
    match rec {
        LogRecord::Event(..) => report.sightings += 1,
        LogRecord::Feedback(..) => report.feedback += 1,
        LogRecord::Edit(..) => report.tag_edits += 1,
        LogRecord::Cloud(..) => report.cloud_answers += 1,
    }
    report.good_records += 1;
    if let Some(why) = outcome {
        report.notes.push(Problem::new(Place::Log(seq), why));
    }
    Ok(())
}

/// Checks the store at `path` without modifying it. `Err` when it cannot
/// be read as a store at all (missing, empty, not SQLite, not a store).
pub fn check(path: &Path) -> Result<CheckReport, StoreError> {
    let ro = db::open_read_only(path, true)?;
    let merge = ro.settings.merge.unwrap_or_default();
    let checked = ro.settings.schema >= db::SCHEMA_CHECKED;
    let mut report = CheckReport {
        schema: ro.settings.schema,
        problems: ro.problems,
        ..CheckReport::default()
    };
    if !checked {
        report.notes.push(Problem::new(
            Place::File,
            format!(
                "schema {}: records carry no checksums yet (the gateway adds them when it opens the store)",
                ro.settings.schema
            ),
        ));
    }
    let mut core = Core::new(merge);
    let mut scratch = CheckReport::default();
    let log = db::scan_log(&ro.conn, checked, |item| match item {
        Scanned::Record(seq, rec) => tally(&mut scratch, &mut core, seq, &rec),
        Scanned::Bad => Ok(()),
    });
    report.problems.extend(log);
    report.good_records = scratch.good_records;
    report.sightings = scratch.sightings;
    report.feedback = scratch.feedback;
    report.tag_edits = scratch.tag_edits;
    report.cloud_answers = scratch.cloud_answers;
    report.notes.extend(scratch.notes);
    let mut good_outbox = 0;
    let outbox = db::scan_outbox(&ro.conn, checked, |_, _| good_outbox += 1);
    report.problems.extend(outbox);
    report.good_outbox = good_outbox;
    Ok(report)
}

/// What [`salvage`] wrote and skipped.
#[derive(Debug, Clone, Default)]
pub struct SalvageReport {
    /// The new store.
    pub out: PathBuf,
    /// Log records written.
    pub records: u64,
    /// Outbox entries written.
    pub outbox: u64,
    /// What was skipped, and why, in order.
    pub skipped: Vec<Problem>,
}

const SALVAGE_BATCH: usize = 4096;

/// Writes a new store at `out` from the good records of the store at `src`,
/// in order; `src` is only read. Refuses an `out` that exists. Feedback that
/// no longer resolves once damaged records are left out is skipped too, so
/// the new store opens cleanly.
pub fn salvage(src: &Path, out: &Path) -> Result<SalvageReport, StoreError> {
    if std::fs::symlink_metadata(out).is_ok() {
        return Err(StoreError::Config(format!(
            "{} exists; salvage writes a new store and never overwrites a file: give --out a path that does not exist",
            out.display()
        )));
    }
    let ro = db::open_read_only(src, false)?;
    let mut skipped = ro.problems;
    let checked = ro.settings.schema >= db::SCHEMA_CHECKED;
    let merge = match ro.settings.merge {
        Some(m) => m,
        None => {
            let m = MergeConfig::default();
            skipped.push(Problem::new(
                Place::Settings,
                format!(
                    "the merge settings cannot be read; the new store uses the defaults ({} s, {} m)",
                    m.window_ns as f64 / 1e9,
                    m.radius_m
                ),
            ));
            m
        }
    };
    let _lock = DbLock::acquire(out)?;
    // A salvage that fails part way (a full disk, say) leaves no store that
    // opens cleanly with only part of the records: it removes what it wrote.
    let mut partial = Partial(Some(out.to_owned()));
    let mut db = Db::open(out, &merge)?;
    let mut core = Core::new(merge);
    let mut batch: Vec<LogRecord> = Vec::new();
    let mut written = 0u64;
    let mut write_error: Option<StoreError> = None;
    // Once a sighting is lost, event ids after it may differ from the
    // original store's: a pair naming its other event only by id is then
    // ambiguous and is skipped.
    let mut lost_sighting = false;
    let mut lost: Vec<Problem> = Vec::new();
    let problems = db::scan_log(&ro.conn, checked, |item| {
        let (seq, rec) = match item {
            Scanned::Record(seq, rec) => (seq, rec),
            Scanned::Bad => {
                lost_sighting = true;
                return Ok(());
            }
        };
        if let LogRecord::Feedback(_, fb, _) = &rec {
            if lost_sighting && fb.verdict.is_pair() && fb.other_sighting.is_none() {
                return Err(RecordFault::AmbiguousPair);
            }
        }
        match replay_record(&mut core, &rec)? {
            Some(why) => lost.push(Problem::new(Place::Log(seq), why)),
            None => batch.push(rec),
        }
        if batch.len() >= SALVAGE_BATCH && write_error.is_none() {
            match db.append_raw(&batch) {
                Ok(()) => written += batch.len() as u64,
                Err(e) => write_error = Some(e),
            }
            batch.clear();
        }
        Ok(())
    });
    if let Some(e) = write_error {
        return Err(e);
    }
    db.append_raw(&batch)?;
    written += batch.len() as u64;
    skipped.extend(problems);
    skipped.extend(lost);
    let mut entries: Vec<OutboxRow> = Vec::new();
    skipped.extend(db::scan_outbox(&ro.conn, checked, |_, row| {
        entries.push(row)
    }));
    db.append_outbox(&entries)?;
    skipped.sort_by_key(|p| match p.place {
        Place::File => (0, 0),
        Place::Settings => (1, 0),
        Place::Log(s) => (2, s),
        Place::Outbox(i) => (3, i),
    });
    partial.0 = None;
    Ok(SalvageReport {
        out: out.to_owned(),
        records: written,
        outbox: entries.len() as u64,
        skipped,
    })
}

/// The store a salvage is writing, removed (with its WAL, shared-memory
/// and lock files) if the salvage does not finish.
struct Partial(Option<std::path::PathBuf>);

impl Drop for Partial {
    fn drop(&mut self) {
        if let Some(out) = self.0.take() {
            crate::remove_store_files(&out);
        }
    }
}
