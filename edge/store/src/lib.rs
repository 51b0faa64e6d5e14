//! The homeseek object-location store: the proxy node of the dissertation's
//! section 4.4, without the network.
//!
//! Sightings from edge nodes merge into global events ([`core`]); every
//! accepted input is appended to a durable SQLite log before it becomes
//! answerable ([`Store::ingest`], [`Store::feedback`]); on open the log is
//! replayed, so a restarted store answers exactly as before. Queries read the
//! shared [`Core`] under a read lock. Query parameters are parsed by
//! [`params`]. No zenoh and no async runtime here: the node adapter is
//! `homeseek-gateway`.

#![warn(missing_docs)]

pub mod backup;
pub mod check;
pub mod core;
mod db;
mod lock;
pub mod params;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, RwLock, RwLockReadGuard, RwLockWriteGuard};

use homeseek_keyexprs::{
    CloudSighting, EdgeFeedback, Feedback, Id, ObjectEvent, Reject, Sighting, StoreStats, Tag,
    TagEdit,
};
use thiserror::Error;

pub use crate::core::{
    Applied, CloudApplied, Core, FeedbackError, Global, MergeConfig, Miss, Placer,
    ResolvedFeedback, TagEditError, TimeWindow,
};
use crate::db::{Db, LogRecord, RecordFault, Scanned};
pub use crate::db::{Place, Problem};
use crate::lock::DbLock;
pub use crate::lock::{lock_path, remove_store_files};

/// A store failure (not a bad input: those are [`FeedbackError`]s or wire errors).
///
/// The errors of opening a store are whole sentences that name the file
/// and say what to do.
#[derive(Debug, Error)]
pub enum StoreError {
    /// SQLite failed.
    #[error("database: {0}")]
    Db(#[from] rusqlite::Error),
    /// The store's file is damaged, empty or not SQLite: refused, never
    /// answered from.
    #[error(
        "store {} is damaged ({problem}); run `homeseek store check --db {0}`, then \
         `homeseek store salvage --db {0} --out NEW` and start the gateway on NEW",
        .path.display()
    )]
    Damaged {
        /// The database file.
        path: PathBuf,
        /// The first problem found.
        problem: Problem,
    },
    /// Another process holds the store's lock.
    #[error(
        "store {} is in use by another process ({}, holding {}); stop that one, or start this one with another --db",
        .path.display(),
        .pid.map_or_else(|| "pid unknown".to_owned(), |p| format!("pid {p}")),
        lock_path(.path).display()
    )]
    Locked {
        /// The database file.
        path: PathBuf,
        /// The holder's pid, as its lock file says.
        pid: Option<u32>,
    },
    /// The disk refused the store's files (full, read-only, missing or
    /// unwritable directory).
    #[error("cannot open store {}: {problem}", .path.display())]
    Disk {
        /// The database file.
        path: PathBuf,
        /// Why, and the fix.
        problem: String,
    },
    /// SQLite refused to open the store for another reason.
    #[error("cannot open store {}: {source}", .path.display())]
    Open {
        /// The database file.
        path: PathBuf,
        /// SQLite's error.
        source: rusqlite::Error,
    },
    /// A log record could not be read back.
    #[error("database record {seq} is corrupt: {detail}")]
    Corrupt {
        /// Row id.
        seq: i64,
        /// What failed.
        detail: String,
    },
    /// The database cannot be used as configured.
    #[error("{0}")]
    Config(String),
}

/// Counters of rejected inputs, by reason, shared with the node adapter.
#[derive(Debug, Default)]
pub struct Counters {
    rejected: [AtomicU64; Reject::ALL.len()],
    duplicates: AtomicU64,
    unknown_fields: AtomicU64,
    feedback_refused: AtomicU64,
    too_many_labels: AtomicU64,
}

impl Counters {
    /// Counts one rejected input.
    pub fn reject(&self, why: Reject) {
        let i = Reject::ALL.iter().position(|r| *r == why).unwrap_or(0);
        self.rejected[i].fetch_add(1, Ordering::Relaxed);
    }
    /// Counts one input that carried unknown fields.
    pub fn unknown_fields(&self) {
        self.unknown_fields.fetch_add(1, Ordering::Relaxed);
    }
    /// Counts one feedback refused by the store (unknown event, wrong tag).
    pub fn feedback_refused(&self) {
        self.feedback_refused.fetch_add(1, Ordering::Relaxed);
    }
    /// Counts one label refused because its event has the most it keeps.
    pub fn too_many_labels(&self) {
        self.too_many_labels.fetch_add(1, Ordering::Relaxed);
    }
    fn duplicate(&self, n: u64) {
        self.duplicates.fetch_add(n, Ordering::Relaxed);
    }
}

/// A sighting as received, with the store's HLC reception time.
#[derive(Debug, Clone)]
pub struct Incoming {
    /// The validated event.
    pub event: ObjectEvent,
    /// UNIX ns.
    pub received_ns: u64,
}

/// What a batch did.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct IngestReport {
    /// New global events.
    pub created: u64,
    /// Sightings merged into existing events.
    pub merged: u64,
    /// Repeated sightings ignored.
    pub duplicates: u64,
}

/// Feedback durably recorded.
#[derive(Debug, Clone)]
pub struct FeedbackOutcome {
    /// What was recorded.
    pub resolved: ResolvedFeedback,
    /// Outbox ids of the forwards, parallel to `resolved.forwards`.
    pub outbox_ids: Vec<i64>,
}

/// The store: the durable log and the shared in-memory state.
pub struct Store {
    db: Db,
    core: Arc<RwLock<Core>>,
    counters: Arc<Counters>,
    _lock: DbLock,
}

/// Applies one checked log record to `core`: `Err` says why it cannot be
/// (feedback that no longer resolves), `Ok(Some(_))` why it was ignored.
fn replay_record(core: &mut Core, rec: &LogRecord) -> Result<Option<String>, RecordFault> {
    match rec {
        LogRecord::Event(e, received_ns) => Ok(match core.apply_event(e, *received_ns) {
            Applied::Duplicate => Some(format!(
                "repeats sighting ({}, {}) of an earlier record; ignored",
                e.node, e.local_id
            )),
            _ => None,
        }),
        LogRecord::Feedback(tag, fb, received_ns) => {
            match core.resolve_feedback(tag, fb.clone(), *received_ns) {
                Ok(r) => {
                    core.apply_feedback(&r);
                    Ok(None)
                }
                // Logged before labels were bounded: kept in the log, not applied.
                Err(e @ FeedbackError::TooManyLabels { .. }) => Ok(Some(format!("{e}; ignored"))),
                Err(e) => Err(RecordFault::Unresolved(e)),
            }
        }
        LogRecord::Cloud(c, _) => Ok(match core.apply_cloud(c) {
            CloudApplied::Amended(_) => None,
            CloudApplied::Unchanged(_) => Some(format!(
                "repeats the cloud's answer for sighting ({}, {}); ignored",
                c.node, c.local_id
            )),
            CloudApplied::UnknownSighting => Some(format!(
                "a cloud answer for sighting ({}, {}), which the store does not hold; ignored",
                c.node, c.local_id
            )),
        }),
        LogRecord::Edit(edit, _) => match core.check_edit(edit) {
            Ok(_) => {
                core.apply_edit(edit);
                Ok(None)
            }
            Err(e) => Ok(Some(format!(
                "tag edit `{}` of `{}`: {e}; ignored",
                edit.op.as_str(),
                edit.tag
            ))),
        },
    }
}

impl Store {
    /// Opens (or creates) the store at `path` and replays its log.
    ///
    /// Takes the store's lock first (one process per database), then checks
    /// the file, SQLite's structure, the settings and every record (its
    /// checksum, its decoding, no gaps); any damage refuses the store
    /// ([`StoreError::Damaged`]) rather than answering from it. A schema-1
    /// store (no checksums) that replays cleanly is migrated.
    pub fn open(path: &Path, cfg: MergeConfig) -> Result<Self, StoreError> {
        let lock = DbLock::acquire(path)?;
        let mut db = Db::open(path, &cfg)?;
        let mut core = Core::new(cfg);
        let mut ignored = 0u64;
        let mut problems = db::scan_log(db.conn(), db.checked(), |item| match item {
            Scanned::Record(_, rec) => match replay_record(&mut core, &rec) {
                Ok(None) => Ok(()),
                Ok(Some(_)) => {
                    ignored += 1;
                    Ok(())
                }
                Err(why) => Err(why),
            },
            Scanned::Bad => Ok(()),
        });
        if problems.is_empty() {
            problems = db::scan_outbox(db.conn(), db.checked(), |_, _| {});
        }
        if let Some(problem) = problems.into_iter().next() {
            return Err(StoreError::Damaged {
                path: path.to_owned(),
                problem,
            });
        }
        if ignored > 0 {
            tracing::warn!(
                db = %path.display(),
                ignored,
                "log records ignored on replay (labels beyond an event's {} or repeated sightings); `homeseek store check` lists them",
                homeseek_keyexprs::wire::MAX_LABELS_PER_EVENT
            );
        }
        if db.schema < db::SCHEMA_VERSION {
            let from = db.schema;
            let n = db.migrate(&cfg)?;
            tracing::info!(db = %path.display(), from, records_checksummed = n, "store migrated to schema {}", db::SCHEMA_VERSION);
        }
        core.refresh();
        Ok(Self {
            db,
            core: Arc::new(RwLock::new(core)),
            counters: Arc::default(),
            _lock: lock,
        })
    }

    /// Goes away as a killed process would, for tests of crash recovery:
    /// the database is left unclosed (no checkpoint, the WAL stays), and only
    /// the lock is released, as the kernel releases it when a process dies.
    #[doc(hidden)]
    pub fn abandon(self) {
        let Store { db, _lock, .. } = self;
        std::mem::forget(db);
        drop(_lock);
    }

    /// The shared state, for queries.
    pub fn core(&self) -> Arc<RwLock<Core>> {
        Arc::clone(&self.core)
    }

    /// The shared counters.
    pub fn counters(&self) -> Arc<Counters> {
        Arc::clone(&self.counters)
    }

    fn read(&self) -> RwLockReadGuard<'_, Core> {
        read_core(&self.core)
    }
    /// Says every answer's place in words with `placer` (see
    /// [`Core::set_placer`]).
    pub fn set_placer(&self, placer: Placer) {
        self.write().set_placer(placer);
    }
    fn write(&self) -> RwLockWriteGuard<'_, Core> {
        self.core.write().unwrap_or_else(|p| p.into_inner())
    }

    /// Writes a batch of sightings durably (one transaction), then applies
    /// them. Repeated `(node, local_id)`s are dropped before writing.
    pub fn ingest(&mut self, batch: &[Incoming]) -> Result<IngestReport, StoreError> {
        let mut fresh: Vec<(&ObjectEvent, u64)> = Vec::with_capacity(batch.len());
        {
            let core = self.read();
            let mut in_batch = std::collections::HashSet::new();
            for inc in batch {
                let key = (&inc.event.node, inc.event.local_id);
                if core.knows(key.0, key.1) || !in_batch.insert(key) {
                    continue;
                }
                fresh.push((&inc.event, inc.received_ns));
            }
        }
        let mut report = IngestReport {
            duplicates: (batch.len() - fresh.len()) as u64,
            ..IngestReport::default()
        };
        if !fresh.is_empty() {
            self.db.append_events(&fresh)?;
            let mut core = self.write();
            for (e, received_ns) in &fresh {
                match core.apply_event(e, *received_ns) {
                    Applied::New(_) => report.created += 1,
                    Applied::Merged(_) => report.merged += 1,
                    Applied::Duplicate => report.duplicates += 1,
                }
            }
            core.refresh();
        }
        self.counters.duplicate(report.duplicates);
        Ok(report)
    }

    /// Resolves, durably records and applies one feedback.
    pub fn feedback(
        &mut self,
        tag: &Tag,
        fb: Feedback,
        received_ns: u64,
    ) -> Result<Result<FeedbackOutcome, FeedbackError>, StoreError> {
        let resolved = match self.read().resolve_feedback(tag, fb, received_ns) {
            Ok(r) => r,
            Err(e) => {
                match e {
                    FeedbackError::TooManyLabels { .. } => self.counters.too_many_labels(),
                    _ => self.counters.feedback_refused(),
                }
                return Ok(Err(e));
            }
        };
        if resolved.duplicate {
            self.counters.duplicate(1);
            return Ok(Ok(FeedbackOutcome {
                resolved,
                outbox_ids: Vec::new(),
            }));
        }
        // Logged as sent: replaying the log re-derives the same stamp from
        // the logged reception time.
        let mut logged = resolved.feedback.clone();
        if !resolved.stamped {
            logged.stamp_ns = None;
        }
        // A pair names its other event by a sighting too, so the log
        // resolves it in a store whose event ids differ (a salvaged one).
        if logged.other_sighting.is_none() {
            logged.other_sighting = resolved.other_event_id.and_then(|id| {
                self.read().event(id)?.members.first().map(|m| Sighting {
                    node: m.node.clone(),
                    local_id: m.local_id,
                })
            });
        }
        let outbox_ids = self
            .db
            .append_feedback(tag, &logged, received_ns, &resolved.forwards)?;
        {
            let mut core = self.write();
            core.apply_feedback(&resolved);
            core.refresh();
        }
        Ok(Ok(FeedbackOutcome {
            resolved,
            outbox_ids,
        }))
    }

    /// Checks, durably records and applies one tag edit (forget, rename,
    /// merge): the inner `Err` says why it was refused, nothing changed.
    /// Returns how many events answered for the tag before it.
    pub fn edit_tags(
        &mut self,
        edit: &TagEdit,
        received_ns: u64,
    ) -> Result<Result<u64, TagEditError>, StoreError> {
        if let Err(e) = self.read().check_edit(edit) {
            return Ok(Err(e));
        }
        self.db.append_edit(edit, received_ns)?;
        let mut core = self.write();
        let n = core.apply_edit(edit);
        core.refresh();
        Ok(Ok(n))
    }

    /// Durably records and applies a cloud answer (CloudSighting) for one
    /// of the store's sightings, when it changes anything: an answer for a
    /// sighting the store does not hold, or a repeat, is not logged.
    pub fn cloud(
        &mut self,
        c: &CloudSighting,
        received_ns: u64,
    ) -> Result<CloudApplied, StoreError> {
        let would = self.read().check_cloud(c);
        if !matches!(would, CloudApplied::Amended(_)) {
            return Ok(would);
        }
        self.db.append_cloud(c, received_ns)?;
        let mut core = self.write();
        let applied = core.apply_cloud(c);
        core.refresh();
        Ok(applied)
    }

    /// Forwarded feedback not yet delivered to `node`, oldest first.
    pub fn pending_for(&self, node: &Id) -> Result<Vec<(i64, EdgeFeedback)>, StoreError> {
        self.db.pending_for(node)
    }

    /// Marks outbox entries `node` has acknowledged as delivered; ids that
    /// are not that node's, or already acknowledged, are ignored. Returns
    /// how many were newly marked.
    pub fn acknowledge(&mut self, node: &Id, ids: &[i64]) -> Result<u64, StoreError> {
        if ids.is_empty() {
            return Ok(0);
        }
        self.db.acknowledge(node, ids)
    }

    /// Forwarded feedback not yet delivered, to every node.
    pub fn pending_count(&self) -> Result<u64, StoreError> {
        self.db.pending_count()
    }

    /// The counters, as the `store/stats` message.
    pub fn stats(&self) -> Result<StoreStats, StoreError> {
        Ok(stats_of(
            &self.read(),
            &self.counters,
            self.pending_count()?,
        ))
    }
}

/// Reads the shared state, recovering from a poisoned lock (a panic elsewhere
/// must not stop queries).
pub fn read_core(core: &RwLock<Core>) -> RwLockReadGuard<'_, Core> {
    core.read().unwrap_or_else(|p| p.into_inner())
}

/// Builds the stats message from the state and the counters.
pub fn stats_of(core: &Core, counters: &Counters, pending_feedback: u64) -> StoreStats {
    let mut rejected = std::collections::BTreeMap::new();
    for (i, r) in Reject::ALL.iter().enumerate() {
        rejected.insert(
            r.as_str().to_owned(),
            counters.rejected[i].load(Ordering::Relaxed),
        );
    }
    rejected.insert(
        "feedback_refused".to_owned(),
        counters.feedback_refused.load(Ordering::Relaxed),
    );
    rejected.insert(
        "too_many_labels".to_owned(),
        counters.too_many_labels.load(Ordering::Relaxed),
    );
    StoreStats {
        events: core.sighting_count() as u64,
        global_events: core.event_count() as u64,
        tags: core.tag_count() as u64,
        merges: core.merge_count(),
        duplicates: counters.duplicates.load(Ordering::Relaxed),
        feedback: core.feedback_count() as u64,
        pending_feedback,
        unknown_fields: counters.unknown_fields.load(Ordering::Relaxed),
        rejected,
        shed: std::collections::BTreeMap::new(),
        write_error: None,
        sent_ns: None,
        map: None,
        disk_free_bytes: None,
        cloud: None,
    }
}
