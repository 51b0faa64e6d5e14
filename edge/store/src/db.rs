//! The durable log: every accepted sighting and feedback, in arrival order,
//! and the outbox of feedback to forward to nodes. SQLite in WAL mode with
//! `synchronous=FULL`; a batch is one transaction (group commit).

use std::path::Path;

use homeseek_keyexprs::{
    DecodeCtx, EdgeFeedback, Feedback, Id, Message, ObjectEvent, Tag, WireError,
};
use rusqlite::{params, Connection, OptionalExtension};

use crate::StoreError;

const SCHEMA_VERSION: i64 = 1;
const KIND_EVENT: i64 = 1;
const KIND_FEEDBACK: i64 = 2;

/// One record of the log, decoded.
pub(crate) enum LogRecord {
    Event(ObjectEvent, u64),
    Feedback(i64, Tag, Feedback, u64),
}

pub(crate) struct Db {
    conn: Connection,
}

fn ns(v: u64) -> i64 {
    i64::try_from(v).unwrap_or(i64::MAX)
}

impl Db {
    pub fn open(path: &Path, merge: &crate::MergeConfig) -> Result<Self, StoreError> {
        let conn = Connection::open(path)?;
        conn.busy_timeout(std::time::Duration::from_secs(5))?;
        let mode: String = conn.query_row("PRAGMA journal_mode=WAL", [], |r| r.get(0))?;
        if !mode.eq_ignore_ascii_case("wal") {
            return Err(StoreError::Config(format!(
                "{} does not support WAL (journal_mode is {mode})",
                path.display()
            )));
        }
        conn.execute_batch(
            "PRAGMA synchronous=FULL;
             PRAGMA foreign_keys=ON;
             CREATE TABLE IF NOT EXISTS meta(key TEXT PRIMARY KEY, value INTEGER NOT NULL);
             CREATE TABLE IF NOT EXISTS log(
                 seq INTEGER PRIMARY KEY,
                 kind INTEGER NOT NULL,
                 tag TEXT,
                 received_ns INTEGER NOT NULL,
                 payload BLOB NOT NULL);
             CREATE TABLE IF NOT EXISTS outbox(
                 id INTEGER PRIMARY KEY,
                 node TEXT NOT NULL,
                 payload BLOB NOT NULL,
                 delivered INTEGER NOT NULL DEFAULT 0);
             CREATE INDEX IF NOT EXISTS outbox_pending ON outbox(node) WHERE delivered = 0;",
        )?;
        let version: Option<i64> = conn
            .query_row("SELECT value FROM meta WHERE key='schema'", [], |r| {
                r.get(0)
            })
            .optional()?;
        match version {
            None => {
                conn.execute(
                    "INSERT INTO meta(key, value) VALUES('schema', ?1)",
                    [SCHEMA_VERSION],
                )?;
            }
            Some(SCHEMA_VERSION) => {}
            Some(v) => {
                return Err(StoreError::Config(format!(
                    "{} has store schema {v}; this build reads {SCHEMA_VERSION}",
                    path.display()
                )))
            }
        }
        // The log is replayed through the merge rules: they are part of the
        // store's state and must not change under it.
        let window = i64::try_from(merge.window_ns).unwrap_or(i64::MAX);
        let radius_um = (merge.radius_m * 1e6).round() as i64;
        for (key, value, unit) in [
            ("merge_window_ns", window, "ns"),
            ("merge_radius_um", radius_um, "µm"),
        ] {
            let stored: Option<i64> = conn
                .query_row("SELECT value FROM meta WHERE key = ?1", [key], |r| r.get(0))
                .optional()?;
            match stored {
                None => {
                    conn.execute(
                        "INSERT INTO meta(key, value) VALUES(?1, ?2)",
                        params![key, value],
                    )?;
                }
                Some(v) if v == value => {}
                Some(v) => {
                    return Err(StoreError::Config(format!(
                    "{} was built with {key} = {v} {unit}; this gateway asks for {value} {unit}. \
                         Start it with the database's settings, or use a new database",
                    path.display()
                )))
                }
            }
        }
        Ok(Self { conn })
    }

    /// Reads the whole log, in order.
    pub fn replay(&self, mut each: impl FnMut(LogRecord)) -> Result<u64, StoreError> {
        let mut stmt = self
            .conn
            .prepare("SELECT seq, kind, tag, received_ns, payload FROM log ORDER BY seq")?;
        let mut rows = stmt.query([])?;
        let mut n = 0;
        let ctx = DecodeCtx::trusting();
        while let Some(row) = rows.next()? {
            let seq: i64 = row.get(0)?;
            let kind: i64 = row.get(1)?;
            let tag: Option<String> = row.get(2)?;
            let received_ns = u64::try_from(row.get::<_, i64>(3)?).unwrap_or(0);
            let payload: Vec<u8> = row.get(4)?;
            let corrupt = |e: String| StoreError::Corrupt { seq, detail: e };
            let record = match kind {
                KIND_EVENT => LogRecord::Event(
                    ObjectEvent::decode(&payload, &ctx)
                        .map_err(|e: WireError| corrupt(e.to_string()))?
                        .msg,
                    received_ns,
                ),
                KIND_FEEDBACK => {
                    let tag = tag
                        .as_deref()
                        .map(Tag::new)
                        .transpose()
                        .map_err(|e| corrupt(format!("tag {e}")))?
                        .ok_or_else(|| corrupt("feedback without tag".into()))?;
                    LogRecord::Feedback(
                        seq,
                        tag,
                        Feedback::decode(&payload, &ctx)
                            .map_err(|e| corrupt(e.to_string()))?
                            .msg,
                        received_ns,
                    )
                }
                other => return Err(corrupt(format!("unknown record kind {other}"))),
            };
            each(record);
            n += 1;
        }
        Ok(n)
    }

    /// Appends sightings in one transaction, durable on return.
    pub fn append_events(&mut self, events: &[(&ObjectEvent, u64)]) -> Result<(), StoreError> {
        let tx = self.conn.transaction()?;
        {
            let mut stmt = tx.prepare_cached(
                "INSERT INTO log(kind, tag, received_ns, payload) VALUES(?1, NULL, ?2, ?3)",
            )?;
            for (e, received_ns) in events {
                stmt.execute(params![KIND_EVENT, ns(*received_ns), e.encode()])?;
            }
        }
        tx.commit()?;
        Ok(())
    }

    /// Appends one feedback and its forwards in one transaction; returns the
    /// outbox ids of the forwards, in order.
    pub fn append_feedback(
        &mut self,
        tag: &Tag,
        fb: &Feedback,
        received_ns: u64,
        forwards: &[(Id, EdgeFeedback)],
    ) -> Result<Vec<i64>, StoreError> {
        let tx = self.conn.transaction()?;
        tx.execute(
            "INSERT INTO log(kind, tag, received_ns, payload) VALUES(?1, ?2, ?3, ?4)",
            params![KIND_FEEDBACK, tag.as_str(), ns(received_ns), fb.encode()],
        )?;
        let mut ids = Vec::with_capacity(forwards.len());
        for (node, msg) in forwards {
            tx.execute(
                "INSERT INTO outbox(node, payload) VALUES(?1, ?2)",
                params![node.as_str(), msg.encode()],
            )?;
            ids.push(tx.last_insert_rowid());
        }
        tx.commit()?;
        Ok(ids)
    }

    pub fn pending_for(&self, node: &Id) -> Result<Vec<(i64, EdgeFeedback)>, StoreError> {
        let mut stmt = self.conn.prepare_cached(
            "SELECT id, payload FROM outbox WHERE node = ?1 AND delivered = 0 ORDER BY id",
        )?;
        let rows = stmt.query_map([node.as_str()], |r| {
            Ok((r.get::<_, i64>(0)?, r.get::<_, Vec<u8>>(1)?))
        })?;
        let mut out = Vec::new();
        for row in rows {
            let (id, payload) = row?;
            let msg = EdgeFeedback::decode_reply(&payload, &DecodeCtx::trusting())
                .map_err(|e| StoreError::Corrupt {
                    seq: id,
                    detail: format!("outbox: {e}"),
                })?
                .msg;
            out.push((id, msg));
        }
        Ok(out)
    }

    pub fn pending_count(&self) -> Result<u64, StoreError> {
        let n: i64 =
            self.conn
                .query_row("SELECT COUNT(*) FROM outbox WHERE delivered = 0", [], |r| {
                    r.get(0)
                })?;
        Ok(u64::try_from(n).unwrap_or(0))
    }

    pub fn mark_delivered(&mut self, ids: &[i64]) -> Result<(), StoreError> {
        let tx = self.conn.transaction()?;
        {
            let mut stmt = tx.prepare_cached("UPDATE outbox SET delivered = 1 WHERE id = ?1")?;
            for id in ids {
                stmt.execute([id])?;
            }
        }
        tx.commit()?;
        Ok(())
    }

    /// Marks `node`'s outbox entries among `ids` delivered (acknowledged).
    pub fn acknowledge(&mut self, node: &Id, ids: &[i64]) -> Result<u64, StoreError> {
        let tx = self.conn.transaction()?;
        let mut n = 0;
        {
            let mut stmt = tx.prepare_cached(
                "UPDATE outbox SET delivered = 1 WHERE id = ?1 AND node = ?2 AND delivered = 0",
            )?;
            for id in ids {
                n += stmt.execute(params![id, node.as_str()])? as u64;
            }
        }
        tx.commit()?;
        Ok(n)
    }
}
