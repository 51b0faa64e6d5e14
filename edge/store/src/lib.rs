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

pub mod core;
mod db;
pub mod params;

use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, RwLock, RwLockReadGuard, RwLockWriteGuard};

use homeseek_keyexprs::{EdgeFeedback, Feedback, Id, ObjectEvent, Reject, StoreStats, Tag};
use thiserror::Error;

pub use crate::core::{
    Applied, Core, FeedbackError, Frame, Global, MergeConfig, Miss, ResolvedFeedback,
};
use crate::db::{Db, LogRecord};

/// A store failure (not a bad input: those are [`FeedbackError`]s or wire errors).
#[derive(Debug, Error)]
pub enum StoreError {
    /// SQLite failed.
    #[error("database: {0}")]
    Db(#[from] rusqlite::Error),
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
}

impl Store {
    /// Opens (or creates) the store at `path` and replays its log.
    pub fn open(path: &Path, cfg: MergeConfig) -> Result<Self, StoreError> {
        let db = Db::open(path, &cfg)?;
        let mut core = Core::new(cfg);
        let mut failed = None;
        db.replay(|rec| match rec {
            LogRecord::Event(e, received_ns) => {
                core.apply_event(&e, received_ns);
            }
            LogRecord::Feedback(seq, tag, fb, received_ns) => {
                match core.resolve_feedback(&tag, fb, received_ns) {
                    Ok(r) => core.apply_feedback(&r),
                    Err(e) => {
                        if failed.is_none() {
                            failed = Some((seq, e));
                        }
                    }
                }
            }
        })?;
        core.refresh();
        if let Some((seq, e)) = failed {
            return Err(StoreError::Corrupt {
                seq,
                detail: format!("logged feedback no longer resolves: {e}"),
            });
        }
        Ok(Self {
            db,
            core: Arc::new(RwLock::new(core)),
            counters: Arc::default(),
        })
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
                self.counters.feedback_refused();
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

    /// Marks outbox entries delivered.
    pub fn mark_delivered(&mut self, ids: &[i64]) -> Result<(), StoreError> {
        if ids.is_empty() {
            return Ok(());
        }
        self.db.mark_delivered(ids)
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
    }
}
