//! The durable log: every accepted sighting and feedback, in arrival order,
//! and the outbox of feedback to forward to nodes. SQLite in WAL mode with
//! `synchronous=FULL`; a batch is one transaction (group commit).
//!
//! Schema 2: every log record and outbox entry carries a CRC-32 over its
//! fields (seq or id included, so a record moved or renumbered fails too),
//! and the settings in `meta` carry one over all of them. A record whose
//! checksum fails, that does not decode, or a gap in the seqs, is damage:
//! the store refuses to start on it rather than answer from it
//! ([`scan_log`], [`scan_outbox`]). Schema 1 (no checksums) is migrated on
//! open once its log has replayed cleanly. Schema 3 adds a third kind of
//! record, the installer's tag edits (forget, rename, merge); a schema-2
//! store is brought to 3 on open by its settings alone, so that an older
//! build refuses it by its schema rather than by a record it cannot read.
//! Schema 4 adds a fourth, the cloud's answers (CloudSighting), and older
//! stores are brought to it the same way.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

use homeseek_keyexprs::{
    CloudSighting, DecodeCtx, EdgeFeedback, Feedback, Id, Message, ObjectEvent, Tag, TagEdit,
};
use rusqlite::types::ValueRef;
use rusqlite::{params, Connection, ErrorCode, OpenFlags, OptionalExtension};

use crate::lock::{dir_of, disk_error, probe_dir};
use crate::{MergeConfig, StoreError};

/// The schema this build writes: 4, which adds the cloud's answers
/// (CloudSighting) to the log; 3 added tag edits.
pub(crate) const SCHEMA_VERSION: i64 = 4;
/// The schema before cloud answers were logged (same tables; a build that
/// reads only schema 3 would not know a cloud record, so the version says so).
const SCHEMA_BEFORE_CLOUD: i64 = 3;
/// The first schema whose records carry checksums.
pub(crate) const SCHEMA_CHECKED: i64 = 2;
/// The schema before checksums, migrated on open.
const SCHEMA_UNCHECKED: i64 = 1;
const KIND_EVENT: i64 = 1;
const KIND_FEEDBACK: i64 = 2;
const KIND_EDIT: i64 = 3;
const KIND_CLOUD: i64 = 4;
const SQLITE_MAGIC: &[u8; 16] = b"SQLite format 3\0";

const TABLES: &str = "
    CREATE TABLE meta(key TEXT PRIMARY KEY, value INTEGER NOT NULL);
    CREATE TABLE log(
        seq INTEGER PRIMARY KEY,
        kind INTEGER NOT NULL,
        tag TEXT,
        received_ns INTEGER NOT NULL,
        payload BLOB NOT NULL,
        crc INTEGER NOT NULL);
    CREATE TABLE outbox(
        id INTEGER PRIMARY KEY,
        node TEXT NOT NULL,
        payload BLOB NOT NULL,
        delivered INTEGER NOT NULL DEFAULT 0,
        crc INTEGER NOT NULL);
    CREATE INDEX outbox_pending ON outbox(node) WHERE delivered = 0;";

/// One record of the log, decoded.
pub(crate) enum LogRecord {
    Event(ObjectEvent, u64),
    Feedback(Tag, Feedback, u64),
    Edit(TagEdit, u64),
    Cloud(CloudSighting, u64),
}

/// Where in a store a problem is.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Place {
    /// The file or SQLite's own structure.
    File,
    /// The store's settings (`meta`).
    Settings,
    /// A log record, by seq.
    Log(i64),
    /// An outbox entry (feedback to forward), by id.
    Outbox(i64),
}

/// Something wrong in a store, or worth knowing about it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Problem {
    /// Where.
    pub place: Place,
    /// What, in words.
    pub why: String,
}

impl Problem {
    pub(crate) fn new(place: Place, why: impl Into<String>) -> Self {
        Self {
            place,
            why: why.into(),
        }
    }
    /// The log seq it concerns, if it concerns one.
    pub fn seq(&self) -> Option<i64> {
        match self.place {
            Place::Log(s) => Some(s),
            _ => None,
        }
    }
}

impl std::fmt::Display for Problem {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self.place {
            Place::File => write!(f, "{}", self.why),
            Place::Settings => write!(f, "its settings (table meta): {}", self.why),
            Place::Log(seq) => write!(f, "log record seq {seq}: {}", self.why),
            Place::Outbox(id) => write!(f, "outbox entry {id}: {}", self.why),
        }
    }
}

fn ns(v: u64) -> i64 {
    i64::try_from(v).unwrap_or(i64::MAX)
}

fn crc_text(h: &mut crc32fast::Hasher, t: Option<&str>) {
    match t {
        None => h.update(&[0]),
        Some(t) => {
            h.update(&[1]);
            h.update(&(t.len() as u64).to_le_bytes());
            h.update(t.as_bytes());
        }
    }
}

/// The checksum of one log record: seq, kind, tag, received_ns, payload.
pub(crate) fn log_crc(
    seq: i64,
    kind: i64,
    tag: Option<&str>,
    received_ns: i64,
    payload: &[u8],
) -> i64 {
    let mut h = crc32fast::Hasher::new();
    h.update(b"log");
    h.update(&seq.to_le_bytes());
    h.update(&kind.to_le_bytes());
    crc_text(&mut h, tag);
    h.update(&received_ns.to_le_bytes());
    h.update(&(payload.len() as u64).to_le_bytes());
    h.update(payload);
    i64::from(h.finalize())
}

/// The checksum of one outbox entry: id, node, payload, delivered.
fn outbox_crc(id: i64, node: &str, payload: &[u8], delivered: i64) -> i64 {
    let mut h = crc32fast::Hasher::new();
    h.update(b"outbox");
    h.update(&id.to_le_bytes());
    crc_text(&mut h, Some(node));
    h.update(&(payload.len() as u64).to_le_bytes());
    h.update(payload);
    h.update(&delivered.to_le_bytes());
    i64::from(h.finalize())
}

/// The checksum of the settings: every `meta` row but `meta_crc`, by key.
fn meta_crc(rows: &BTreeMap<String, i64>) -> i64 {
    let mut h = crc32fast::Hasher::new();
    h.update(b"meta");
    for (k, v) in rows.iter().filter(|(k, _)| k.as_str() != "meta_crc") {
        crc_text(&mut h, Some(k));
        h.update(&v.to_le_bytes());
    }
    i64::from(h.finalize())
}

/// The settings rows of a store's `meta`, as written at creation.
fn settings_rows(merge: &MergeConfig) -> BTreeMap<String, i64> {
    let mut rows = BTreeMap::new();
    rows.insert("schema".to_owned(), SCHEMA_VERSION);
    rows.insert(
        "merge_window_ns".to_owned(),
        i64::try_from(merge.window_ns).unwrap_or(i64::MAX),
    );
    rows.insert(
        "merge_radius_um".to_owned(),
        (merge.radius_m * 1e6).round() as i64,
    );
    let crc = meta_crc(&rows);
    rows.insert("meta_crc".to_owned(), crc);
    rows
}

fn type_of(v: ValueRef<'_>) -> &'static str {
    match v {
        ValueRef::Null => "null",
        ValueRef::Integer(_) => "an integer",
        ValueRef::Real(_) => "a real",
        ValueRef::Text(_) => "text",
        ValueRef::Blob(_) => "a blob",
    }
}

/// What is wrong with one log record or outbox entry (the sentence of its
/// [`Problem`], said of the record: "its seq ...", "it fails ...").
#[derive(Debug, thiserror::Error)]
pub(crate) enum RecordFault {
    /// A column holds another SQLite type than the schema's.
    #[error("its {column} is {found}, not {want}")]
    ColumnType {
        column: &'static str,
        found: &'static str,
        want: &'static str,
    },
    /// A text column holds bytes that are not UTF-8.
    #[error("its {0} is not UTF-8 text")]
    NotUtf8(&'static str),
    /// A required column is null.
    #[error("its {0} is null")]
    Null(&'static str),
    /// A feedback record whose tag column is null.
    #[error("it is feedback without a tag")]
    FeedbackWithoutTag,
    /// SQLite could not read a column.
    #[error("{0}")]
    Sqlite(#[from] rusqlite::Error),
    /// The stored checksum does not match the fields.
    #[error("it fails its checksum")]
    Checksum,
    /// A reception time before 1970.
    #[error("its received_ns {0} is negative")]
    NegativeReceived(i64),
    /// A record of a kind this version does not know.
    #[error("its kind {0} is unknown")]
    UnknownKind(i64),
    /// An outbox entry's delivered flag is neither 0 nor 1.
    #[error("its delivered flag is {0}")]
    DeliveredFlag(i64),
    /// A payload that does not decode.
    #[error("its {what} does not decode: {error}")]
    Undecodable {
        what: &'static str,
        error: homeseek_keyexprs::WireError,
    },
    /// An id or tag column that is not a valid id or tag.
    #[error("its {column} {error}")]
    BadId {
        column: &'static str,
        error: homeseek_keyexprs::IdError,
    },
    /// Feedback in the log that no longer resolves against the replayed events.
    #[error("its feedback no longer resolves: {0}")]
    Unresolved(crate::FeedbackError),
    /// A pair feedback whose other event is known only by an id that the
    /// skipped records may have changed (salvage).
    #[error(
        "its pair names the other event only by id, which the skipped records may have changed"
    )]
    AmbiguousPair,
}

fn int_col(v: ValueRef<'_>, column: &'static str) -> Result<i64, RecordFault> {
    match v {
        ValueRef::Integer(i) => Ok(i),
        other => Err(RecordFault::ColumnType {
            column,
            found: type_of(other),
            want: "an integer",
        }),
    }
}

fn text_col<'a>(v: ValueRef<'a>, column: &'static str) -> Result<Option<&'a str>, RecordFault> {
    match v {
        ValueRef::Null => Ok(None),
        ValueRef::Text(t) => std::str::from_utf8(t)
            .map(Some)
            .map_err(|_| RecordFault::NotUtf8(column)),
        other => Err(RecordFault::ColumnType {
            column,
            found: type_of(other),
            want: "text",
        }),
    }
}

fn blob_col<'a>(v: ValueRef<'a>, column: &'static str) -> Result<&'a [u8], RecordFault> {
    match v {
        ValueRef::Blob(b) => Ok(b),
        other => Err(RecordFault::ColumnType {
            column,
            found: type_of(other),
            want: "a blob",
        }),
    }
}

/// What the opening checks found about an existing file, before SQLite.
enum FileState {
    Absent,
    Present,
}

/// Checks that `path` looks like an SQLite file: an existing store that
/// turns up empty, or is not SQLite, is damage, never a new empty store.
fn inspect_file(path: &Path) -> Result<FileState, Problem> {
    let meta = match std::fs::metadata(path) {
        Ok(m) => m,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(FileState::Absent),
        Err(e) => return Err(Problem::new(Place::File, format!("it cannot be read: {e}"))),
    };
    if !meta.is_file() {
        return Err(Problem::new(Place::File, "it is not a regular file"));
    }
    if meta.len() == 0 {
        return Err(Problem::new(
            Place::File,
            "the file is empty, 0 bytes, where a store was",
        ));
    }
    let mut head = [0u8; 16];
    let read = std::fs::File::open(path).and_then(|mut f| f.read_exact(&mut head));
    if read.is_err() || &head != SQLITE_MAGIC {
        return Err(Problem::new(
            Place::File,
            format!(
                "it is not an SQLite database: its {} bytes do not start with `SQLite format 3`",
                meta.len()
            ),
        ));
    }
    Ok(FileState::Present)
}

/// A SQLite error at open, said for a user: damage, the disk, or as SQLite says.
pub(crate) fn open_error(path: &Path, e: rusqlite::Error) -> StoreError {
    match e.sqlite_error_code() {
        Some(ErrorCode::DatabaseCorrupt | ErrorCode::NotADatabase) => StoreError::Damaged {
            path: path.to_owned(),
            problem: Problem::new(Place::File, format!("SQLite reports: {e}")),
        },
        Some(
            ErrorCode::DiskFull
            | ErrorCode::SystemIoFailure
            | ErrorCode::CannotOpen
            | ErrorCode::ReadOnly
            | ErrorCode::PermissionDenied,
        ) => StoreError::Disk {
            path: path.to_owned(),
            problem: probe_dir(path).unwrap_or_else(|| format!("SQLite reports: {e}")),
        },
        _ => StoreError::Open {
            path: path.to_owned(),
            source: e,
        },
    }
}

/// Reads the `meta` table; `None` when the file has none of the store's tables.
fn read_meta(conn: &Connection) -> Result<Option<BTreeMap<String, i64>>, rusqlite::Error> {
    let tables: Vec<String> = conn
        .prepare("SELECT name FROM sqlite_master WHERE type = 'table'")?
        .query_map([], |r| r.get(0))?
        .collect::<Result<_, _>>()?;
    let has = |t: &str| tables.iter().any(|n| n == t);
    if !has("meta") && !has("log") && !has("outbox") {
        return Ok(None);
    }
    let mut rows = BTreeMap::new();
    if has("meta") {
        let mut stmt = conn.prepare("SELECT key, value FROM meta")?;
        let mut q = stmt.query([])?;
        while let Some(r) = q.next()? {
            if let (ValueRef::Text(k), ValueRef::Integer(v)) = (r.get_ref(0)?, r.get_ref(1)?) {
                rows.insert(String::from_utf8_lossy(k).into_owned(), v);
            }
        }
    }
    Ok(Some(rows))
}

/// The store's settings as read, checked.
pub(crate) struct Settings {
    pub schema: i64,
    pub merge: Option<MergeConfig>,
    pub problems: Vec<Problem>,
}

fn check_settings(rows: &BTreeMap<String, i64>) -> Settings {
    let mut problems = Vec::new();
    let schema = rows.get("schema").copied().unwrap_or(0);
    if schema == 0 {
        problems.push(Problem::new(
            Place::Settings,
            "the schema version is missing",
        ));
    }
    if schema >= SCHEMA_CHECKED && rows.get("meta_crc") != Some(&meta_crc(rows)) {
        problems.push(Problem::new(Place::Settings, "they fail their checksum"));
    }
    let merge = match (rows.get("merge_window_ns"), rows.get("merge_radius_um")) {
        (Some(&w), Some(&r)) if w >= 0 && r >= 0 => Some(MergeConfig {
            window_ns: w as u64,
            radius_m: r as f64 / 1e6,
        }),
        _ => {
            problems.push(Problem::new(
                Place::Settings,
                "the merge settings are missing or negative",
            ));
            None
        }
    };
    Settings {
        schema,
        merge,
        problems,
    }
}

/// SQLite's own check of the file's structure (`quick_check`, or the full
/// `integrity_check`): each line it reports is a problem.
fn sqlite_check(conn: &Connection, full: bool) -> Result<Vec<Problem>, rusqlite::Error> {
    let sql = if full {
        "PRAGMA integrity_check(100)"
    } else {
        "PRAGMA quick_check(100)"
    };
    let lines: Vec<String> = conn
        .prepare(sql)?
        .query_map([], |r| r.get::<_, String>(0))?
        .collect::<Result<_, _>>()?;
    Ok(lines
        .into_iter()
        .filter(|l| l != "ok")
        .map(|l| {
            Problem::new(
                Place::File,
                format!("SQLite's integrity check reports: {l}"),
            )
        })
        .collect())
}

/// What a scan hands its caller: a record that passed its checks, or one
/// that did not.
pub(crate) enum Scanned {
    Record(i64, LogRecord),
    /// A record was lost here (the problem is in the returned list).
    Bad,
}

/// Reads the whole log in order, checking each record (checksum when
/// `checked`, types, decoding, seqs without gaps from 1). Calls `each` with
/// every record; its `Err` is a problem of that record (feedback that no
/// longer resolves, say). Returns every problem, in order.
pub(crate) fn scan_log(
    conn: &Connection,
    checked: bool,
    mut each: impl FnMut(Scanned) -> Result<(), RecordFault>,
) -> Vec<Problem> {
    let mut problems = Vec::new();
    let sql = if checked {
        "SELECT seq, kind, tag, received_ns, payload, crc FROM log ORDER BY seq"
    } else {
        "SELECT seq, kind, tag, received_ns, payload, 0 FROM log ORDER BY seq"
    };
    let mut stmt = match conn.prepare(sql) {
        Ok(s) => s,
        Err(e) => {
            problems.push(Problem::new(
                Place::File,
                format!("the log cannot be read: {e}"),
            ));
            return problems;
        }
    };
    let mut rows = match stmt.query([]) {
        Ok(r) => r,
        Err(e) => {
            problems.push(Problem::new(
                Place::File,
                format!("the log cannot be read: {e}"),
            ));
            return problems;
        }
    };
    let mut expected: i64 = 1;
    let ctx = DecodeCtx::trusting();
    loop {
        let row = match rows.next() {
            Ok(Some(r)) => r,
            Ok(None) => break,
            Err(e) => {
                problems.push(Problem::new(
                    Place::File,
                    format!(
                        "the log cannot be read past seq {}: {e}",
                        expected.saturating_sub(1)
                    ),
                ));
                break;
            }
        };
        let seq = match row.get_ref(0).map(|v| int_col(v, "seq")) {
            Ok(Ok(s)) => s,
            _ => {
                problems.push(Problem::new(Place::Log(expected), "its seq cannot be read"));
                continue;
            }
        };
        if seq != expected {
            let why = if seq > expected {
                if seq == expected + 1 {
                    format!("record {expected} is missing")
                } else {
                    format!("records {expected} to {} are missing", seq - 1)
                }
            } else {
                format!("seq {seq} is out of order after {}", expected - 1)
            };
            let p = Problem::new(Place::Log(expected), why);
            let _ = each(Scanned::Bad);
            problems.push(p);
        }
        expected = seq.max(expected - 1).saturating_add(1);
        let decoded = (|| -> Result<LogRecord, RecordFault> {
            let v = |i: usize| row.get_ref(i);
            let kind = int_col(v(1)?, "kind")?;
            let tag = text_col(v(2)?, "tag")?;
            let received_ns = int_col(v(3)?, "received_ns")?;
            let payload = blob_col(v(4)?, "payload")?;
            if checked {
                let crc = int_col(v(5)?, "checksum")?;
                if crc != log_crc(seq, kind, tag, received_ns, payload) {
                    return Err(RecordFault::Checksum);
                }
            }
            let received_ns = u64::try_from(received_ns)
                .map_err(|_| RecordFault::NegativeReceived(received_ns))?;
            match kind {
                KIND_EVENT => Ok(LogRecord::Event(
                    ObjectEvent::decode(payload, &ctx)
                        .map_err(|error| RecordFault::Undecodable {
                            what: "sighting",
                            error,
                        })?
                        .msg,
                    received_ns,
                )),
                KIND_FEEDBACK => {
                    let tag = tag.ok_or(RecordFault::FeedbackWithoutTag)?;
                    let tag = Tag::new(tag).map_err(|error| RecordFault::BadId {
                        column: "tag",
                        error,
                    })?;
                    Ok(LogRecord::Feedback(
                        tag,
                        Feedback::decode(payload, &ctx)
                            .map_err(|error| RecordFault::Undecodable {
                                what: "feedback",
                                error,
                            })?
                            .msg,
                        received_ns,
                    ))
                }
                KIND_EDIT => Ok(LogRecord::Edit(
                    TagEdit::decode(payload, &ctx)
                        .map_err(|error| RecordFault::Undecodable {
                            what: "tag edit",
                            error,
                        })?
                        .msg,
                    received_ns,
                )),
                KIND_CLOUD => Ok(LogRecord::Cloud(
                    CloudSighting::decode(payload, &ctx)
                        .map_err(|error| RecordFault::Undecodable {
                            what: "cloud answer",
                            error,
                        })?
                        .msg,
                    received_ns,
                )),
                other => Err(RecordFault::UnknownKind(other)),
            }
        })();
        let outcome = match decoded {
            Ok(rec) => each(Scanned::Record(seq, rec)),
            Err(why) => {
                let p = Problem::new(Place::Log(seq), why.to_string());
                let _ = each(Scanned::Bad);
                problems.push(p);
                continue;
            }
        };
        if let Err(why) = outcome {
            problems.push(Problem::new(Place::Log(seq), why.to_string()));
        }
    }
    problems
}

/// One outbox entry as read.
pub(crate) struct OutboxRow {
    pub node: String,
    pub payload: Vec<u8>,
    pub delivered: bool,
}

/// Reads the whole outbox, checking each entry; calls `each` with the good ones.
pub(crate) fn scan_outbox(
    conn: &Connection,
    checked: bool,
    mut each: impl FnMut(i64, OutboxRow),
) -> Vec<Problem> {
    let mut problems = Vec::new();
    let sql = if checked {
        "SELECT id, node, payload, delivered, crc FROM outbox ORDER BY id"
    } else {
        "SELECT id, node, payload, delivered, 0 FROM outbox ORDER BY id"
    };
    let result = (|| -> Result<(), rusqlite::Error> {
        let mut stmt = conn.prepare(sql)?;
        let mut rows = stmt.query([])?;
        let mut expected: i64 = 1;
        while let Some(row) = rows.next()? {
            let id = match int_col(row.get_ref(0)?, "id") {
                Ok(id) => id,
                Err(why) => {
                    problems.push(Problem::new(Place::Outbox(expected), why.to_string()));
                    continue;
                }
            };
            if id != expected {
                problems.push(Problem::new(
                    Place::Outbox(expected),
                    format!("entries {expected} to {} are missing", id - 1),
                ));
            }
            expected = id.max(expected - 1).saturating_add(1);
            let checked_row = (|| -> Result<OutboxRow, RecordFault> {
                let v = |i: usize| row.get_ref(i);
                let node = text_col(v(1)?, "node")?.ok_or(RecordFault::Null("node"))?;
                let payload = blob_col(v(2)?, "payload")?;
                let delivered = int_col(v(3)?, "delivered")?;
                if checked
                    && int_col(v(4)?, "checksum")? != outbox_crc(id, node, payload, delivered)
                {
                    return Err(RecordFault::Checksum);
                }
                if delivered != 0 && delivered != 1 {
                    return Err(RecordFault::DeliveredFlag(delivered));
                }
                Id::new(node).map_err(|error| RecordFault::BadId {
                    column: "node",
                    error,
                })?;
                EdgeFeedback::decode_reply(payload, &DecodeCtx::trusting()).map_err(|error| {
                    RecordFault::Undecodable {
                        what: "feedback",
                        error,
                    }
                })?;
                Ok(OutboxRow {
                    node: node.to_owned(),
                    payload: payload.to_vec(),
                    delivered: delivered == 1,
                })
            })();
            match checked_row {
                Ok(r) => each(id, r),
                Err(why) => problems.push(Problem::new(Place::Outbox(id), why.to_string())),
            }
        }
        Ok(())
    })();
    if let Err(e) = result {
        problems.push(Problem::new(
            Place::File,
            format!("the outbox cannot be read: {e}"),
        ));
    }
    problems
}

/// Creates a new, empty store at `path` with its whole schema, atomically:
/// built beside it and renamed into place, so a store the gateway created
/// always has its schema (a crash leaves no half-made file under `path`).
fn create(path: &Path, merge: &MergeConfig) -> Result<(), StoreError> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".creating");
    let tmp = PathBuf::from(tmp);
    for suffix in ["", "-journal"] {
        let mut p = tmp.as_os_str().to_owned();
        p.push(suffix);
        let _ = std::fs::remove_file(PathBuf::from(p));
    }
    let build = || -> Result<(), rusqlite::Error> {
        let mut conn = Connection::open_with_flags(
            &tmp,
            OpenFlags::SQLITE_OPEN_READ_WRITE
                | OpenFlags::SQLITE_OPEN_CREATE
                | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )?;
        conn.execute_batch("PRAGMA journal_mode=DELETE; PRAGMA synchronous=FULL;")?;
        let tx = conn.transaction()?;
        tx.execute_batch(TABLES)?;
        for (k, v) in settings_rows(merge) {
            tx.execute("INSERT INTO meta(key, value) VALUES(?1, ?2)", params![k, v])?;
        }
        tx.commit()?;
        conn.close().map_err(|(_, e)| e)
    };
    if let Err(e) = build() {
        let _ = std::fs::remove_file(&tmp);
        return Err(open_error(path, e));
    }
    let renamed = std::fs::rename(&tmp, path).and_then(|()| {
        // The rename is durable once the directory is synced.
        std::fs::File::open(dir_of(path)).and_then(|d| d.sync_all())
    });
    if let Err(e) = renamed {
        let _ = std::fs::remove_file(&tmp);
        return Err(disk_error(path, path, &e));
    }
    Ok(())
}

/// Opens an existing store file for reading only (check, salvage): its
/// settings and SQLite's verdict on its structure.
pub(crate) struct ReadOnly {
    pub conn: Connection,
    pub settings: Settings,
    pub problems: Vec<Problem>,
}

/// Opens `path` read-only, never writing to it. `Err` when it cannot be
/// read as SQLite at all (with the problem); otherwise the problems found.
pub(crate) fn open_read_only(path: &Path, full_check: bool) -> Result<ReadOnly, StoreError> {
    match inspect_file(path) {
        Ok(FileState::Present) => {}
        Ok(FileState::Absent) => {
            return Err(StoreError::Config(format!(
                "{} does not exist; give --db the path of a store",
                path.display()
            )))
        }
        Err(problem) => {
            return Err(StoreError::Damaged {
                path: path.to_owned(),
                problem,
            })
        }
    }
    let flags = OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX;
    let first = Connection::open_with_flags(path, flags)
        .and_then(|conn| sqlite_check(&conn, full_check).map(|p| (conn, p)));
    let (conn, mut problems) = match first {
        Ok(found) => found,
        // A WAL database needs its shared-memory index, which a read-only
        // disk cannot hold: with no write-ahead log left to read (the last
        // writer closed cleanly), the file alone is the whole store.
        Err(e) if e.sqlite_error_code() == Some(ErrorCode::CannotOpen) && !has_wal(path) => {
            Connection::open_with_flags(immutable_uri(path), flags | OpenFlags::SQLITE_OPEN_URI)
                .and_then(|conn| sqlite_check(&conn, full_check).map(|p| (conn, p)))
                .map_err(|e| open_error(path, e))?
        }
        Err(e) => return Err(open_error(path, e)),
    };
    let rows = match read_meta(&conn) {
        Ok(Some(rows)) => rows,
        Ok(None) => return Err(not_a_store(path)),
        Err(e) => return Err(open_error(path, e)),
    };
    let settings = check_settings(&rows);
    problems.extend(settings.problems.iter().cloned());
    Ok(ReadOnly {
        conn,
        settings,
        problems,
    })
}

/// Whether `path` has a write-ahead log with something in it.
fn has_wal(path: &Path) -> bool {
    let mut wal = path.as_os_str().to_owned();
    wal.push("-wal");
    std::fs::metadata(PathBuf::from(wal)).is_ok_and(|m| m.len() > 0)
}

/// `file:PATH?immutable=1`: SQLite reads the file without locks or a
/// shared-memory index (nothing else may write it meanwhile).
fn immutable_uri(path: &Path) -> String {
    let mut uri = String::from("file:");
    for c in path.to_string_lossy().chars() {
        match c {
            '?' => uri.push_str("%3f"),
            '#' => uri.push_str("%23"),
            '%' => uri.push_str("%25"),
            c => uri.push(c),
        }
    }
    uri.push_str("?immutable=1");
    uri
}

fn not_a_store(path: &Path) -> StoreError {
    StoreError::Config(format!(
        "{} is an SQLite database but not a homeseek store (it has none of the tables meta, log, outbox); give --db a new path or a homeseek store",
        path.display()
    ))
}

pub(crate) struct Db {
    conn: Connection,
    path: PathBuf,
    /// The schema as found; [`Db::migrate`] brings it to [`SCHEMA_VERSION`].
    pub schema: i64,
    next_seq: i64,
    next_outbox: i64,
}

impl Db {
    /// Opens the store at `path` (the caller holds its lock), creating it
    /// when nothing is there. Checks the file, SQLite's structure and the
    /// settings; the records are checked by replaying them ([`scan_log`]).
    pub fn open(path: &Path, merge: &MergeConfig) -> Result<Self, StoreError> {
        let damaged = |problem: Problem| StoreError::Damaged {
            path: path.to_owned(),
            problem,
        };
        if let Err(e) = std::fs::metadata(path) {
            if e.kind() != std::io::ErrorKind::NotFound {
                return Err(disk_error(path, path, &e));
            }
        }
        match inspect_file(path).map_err(damaged)? {
            FileState::Absent => create(path, merge)?,
            FileState::Present => {}
        }
        let conn = Connection::open_with_flags(
            path,
            OpenFlags::SQLITE_OPEN_READ_WRITE | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
        .map_err(|e| open_error(path, e))?;
        let fail = |e: rusqlite::Error| open_error(path, e);
        conn.busy_timeout(std::time::Duration::from_secs(5))
            .map_err(fail)?;
        if let Some(p) = sqlite_check(&conn, false).map_err(fail)?.into_iter().next() {
            return Err(damaged(p));
        }
        let mode: String = conn
            .query_row("PRAGMA journal_mode=WAL", [], |r| r.get(0))
            .map_err(fail)?;
        if !mode.eq_ignore_ascii_case("wal") {
            return Err(StoreError::Config(format!(
                "{} does not support WAL (journal_mode is {mode})",
                path.display()
            )));
        }
        conn.execute_batch(
            "PRAGMA synchronous=FULL; PRAGMA foreign_keys=ON; PRAGMA cell_size_check=ON;",
        )
        .map_err(fail)?;
        let rows = read_meta(&conn)
            .map_err(fail)?
            .ok_or_else(|| not_a_store(path))?;
        let settings = check_settings(&rows);
        match settings.schema {
            SCHEMA_VERSION | SCHEMA_BEFORE_CLOUD | SCHEMA_CHECKED | SCHEMA_UNCHECKED => {}
            0 => {}
            v => {
                return Err(StoreError::Config(format!(
                    "{} has store schema {v}; this build reads {SCHEMA_UNCHECKED} to {SCHEMA_VERSION}: \
                     use the homeseek that wrote it",
                    path.display()
                )))
            }
        }
        if let Some(p) = settings.problems.into_iter().next() {
            return Err(damaged(p));
        }
        // The log is replayed through the merge rules: they are part of the
        // store's state and must not change under it.
        let wanted = settings_rows(merge);
        for (key, unit) in [("merge_window_ns", "ns"), ("merge_radius_um", "µm")] {
            let (Some(v), Some(value)) = (rows.get(key), wanted.get(key)) else {
                continue;
            };
            if v != value {
                return Err(StoreError::Config(format!(
                    "{} was built with {key} = {v} {unit}; this gateway asks for {value} {unit}. \
                     Start it with the database's settings, or use a new database",
                    path.display()
                )));
            }
        }
        let next = |sql: &str| -> Result<i64, StoreError> {
            let max: Option<i64> = conn.query_row(sql, [], |r| r.get(0)).map_err(fail)?;
            Ok(max.unwrap_or(0).saturating_add(1))
        };
        let next_seq = next("SELECT MAX(seq) FROM log")?;
        let next_outbox = next("SELECT MAX(id) FROM outbox")?;
        Ok(Self {
            conn,
            path: path.to_owned(),
            schema: settings.schema,
            next_seq,
            next_outbox,
        })
    }

    /// The connection, for scans.
    pub fn conn(&self) -> &Connection {
        &self.conn
    }

    /// Whether records carry checksums (schema 2 on).
    pub fn checked(&self) -> bool {
        self.schema >= SCHEMA_CHECKED
    }

    /// Brings the store to [`SCHEMA_VERSION`] in one transaction: a
    /// schema-1 store gets a checksum for every record and entry as it
    /// stands (the caller has replayed them cleanly); every older store gets
    /// this schema's settings. Returns how many records were given checksums.
    pub fn migrate(&mut self, merge: &MergeConfig) -> Result<u64, StoreError> {
        let path = self.path.clone();
        let fail = |e: rusqlite::Error| open_error(&path, e);
        let unchecked = !self.checked();
        let tx = self.conn.transaction().map_err(fail)?;
        let mut n = 0u64;
        if unchecked {
            tx.execute_batch(
                "ALTER TABLE log ADD COLUMN crc INTEGER NOT NULL DEFAULT 0;
             ALTER TABLE outbox ADD COLUMN crc INTEGER NOT NULL DEFAULT 0;",
            )
            .map_err(fail)?;
            {
                let mut read = tx
                    .prepare("SELECT seq, kind, tag, received_ns, payload FROM log")
                    .map_err(fail)?;
                let mut write = tx
                    .prepare("UPDATE log SET crc = ?1 WHERE seq = ?2")
                    .map_err(fail)?;
                let mut rows = read.query([]).map_err(fail)?;
                while let Some(r) = rows.next().map_err(fail)? {
                    let seq: i64 = r.get(0).map_err(fail)?;
                    let tag: Option<String> = r.get(2).map_err(fail)?;
                    let payload: Vec<u8> = r.get(4).map_err(fail)?;
                    let crc = log_crc(
                        seq,
                        r.get(1).map_err(fail)?,
                        tag.as_deref(),
                        r.get(3).map_err(fail)?,
                        &payload,
                    );
                    write.execute(params![crc, seq]).map_err(fail)?;
                    n += 1;
                }
                let mut read = tx
                    .prepare("SELECT id, node, payload, delivered FROM outbox")
                    .map_err(fail)?;
                let mut write = tx
                    .prepare("UPDATE outbox SET crc = ?1 WHERE id = ?2")
                    .map_err(fail)?;
                let mut rows = read.query([]).map_err(fail)?;
                while let Some(r) = rows.next().map_err(fail)? {
                    let id: i64 = r.get(0).map_err(fail)?;
                    let node: String = r.get(1).map_err(fail)?;
                    let payload: Vec<u8> = r.get(2).map_err(fail)?;
                    let crc = outbox_crc(id, &node, &payload, r.get(3).map_err(fail)?);
                    write.execute(params![crc, id]).map_err(fail)?;
                }
            }
        }
        tx.execute("DELETE FROM meta", []).map_err(fail)?;
        for (k, v) in settings_rows(merge) {
            tx.execute("INSERT INTO meta(key, value) VALUES(?1, ?2)", params![k, v])
                .map_err(fail)?;
        }
        tx.commit().map_err(fail)?;
        self.schema = SCHEMA_VERSION;
        Ok(n)
    }

    /// Appends log records (kind, tag, received_ns, payload) in one
    /// transaction, durable on return.
    fn append(&mut self, records: &[(i64, Option<&str>, u64, Vec<u8>)]) -> Result<(), StoreError> {
        self.append_with_outbox(records, &[]).map(|_| ())
    }

    /// Appends sightings in one transaction, durable on return.
    pub fn append_events(&mut self, events: &[(&ObjectEvent, u64)]) -> Result<(), StoreError> {
        let records: Vec<_> = events
            .iter()
            .map(|(e, received_ns)| (KIND_EVENT, None, *received_ns, e.encode()))
            .collect();
        self.append(&records)
    }

    /// Appends one tag edit, durable on return.
    pub fn append_edit(&mut self, edit: &TagEdit, received_ns: u64) -> Result<(), StoreError> {
        self.append(&[(
            KIND_EDIT,
            Some(edit.tag.as_str()),
            received_ns,
            edit.encode(),
        )])
    }

    /// Appends one cloud answer, durable on return.
    pub fn append_cloud(&mut self, c: &CloudSighting, received_ns: u64) -> Result<(), StoreError> {
        self.append(&[(KIND_CLOUD, None, received_ns, c.encode())])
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
        let entries: Vec<(String, Vec<u8>, bool)> = forwards
            .iter()
            .map(|(node, msg)| (node.as_str().to_owned(), msg.encode(), false))
            .collect();
        self.append_with_outbox(
            &[(KIND_FEEDBACK, Some(tag.as_str()), received_ns, fb.encode())],
            &entries,
        )
    }

    /// Appends log records and outbox entries `(node, payload, delivered)`
    /// in one transaction; returns the entries' ids.
    fn append_with_outbox(
        &mut self,
        records: &[(i64, Option<&str>, u64, Vec<u8>)],
        entries: &[(String, Vec<u8>, bool)],
    ) -> Result<Vec<i64>, StoreError> {
        let tx = self.conn.transaction()?;
        {
            let mut stmt = tx.prepare_cached(
                "INSERT INTO log(seq, kind, tag, received_ns, payload, crc) VALUES(?1, ?2, ?3, ?4, ?5, ?6)",
            )?;
            for (i, (kind, tag, received_ns, payload)) in records.iter().enumerate() {
                let seq = self.next_seq + i as i64;
                let received_ns = ns(*received_ns);
                let crc = log_crc(seq, *kind, *tag, received_ns, payload);
                stmt.execute(params![seq, kind, tag, received_ns, payload, crc])?;
            }
        }
        let mut ids = Vec::with_capacity(entries.len());
        {
            let mut stmt = tx.prepare_cached(
                "INSERT INTO outbox(id, node, payload, delivered, crc) VALUES(?1, ?2, ?3, ?4, ?5)",
            )?;
            for (i, (node, payload, delivered)) in entries.iter().enumerate() {
                let id = self.next_outbox + i as i64;
                let delivered = i64::from(*delivered);
                let crc = outbox_crc(id, node, payload, delivered);
                stmt.execute(params![id, node, payload, delivered, crc])?;
                ids.push(id);
            }
        }
        tx.commit()?;
        self.next_seq += records.len() as i64;
        self.next_outbox += entries.len() as i64;
        Ok(ids)
    }

    /// Appends log records as read from another store (salvage).
    pub fn append_raw(&mut self, records: &[LogRecord]) -> Result<(), StoreError> {
        let rows: Vec<_> = records
            .iter()
            .map(|r| match r {
                LogRecord::Event(e, received_ns) => (KIND_EVENT, None, *received_ns, e.encode()),
                LogRecord::Feedback(tag, fb, received_ns) => {
                    (KIND_FEEDBACK, Some(tag.as_str()), *received_ns, fb.encode())
                }
                LogRecord::Edit(edit, received_ns) => (
                    KIND_EDIT,
                    Some(edit.tag.as_str()),
                    *received_ns,
                    edit.encode(),
                ),
                LogRecord::Cloud(c, received_ns) => (KIND_CLOUD, None, *received_ns, c.encode()),
            })
            .collect();
        self.append(&rows)
    }

    /// Appends outbox entries as read from another store (salvage).
    pub fn append_outbox(&mut self, entries: &[OutboxRow]) -> Result<(), StoreError> {
        let entries: Vec<_> = entries
            .iter()
            .map(|r| (r.node.clone(), r.payload.clone(), r.delivered))
            .collect();
        self.append_with_outbox(&[], &entries).map(|_| ())
    }

    pub fn pending_for(&self, node: &Id) -> Result<Vec<(i64, EdgeFeedback)>, StoreError> {
        let mut stmt = self.conn.prepare_cached(
            "SELECT id, payload, crc FROM outbox WHERE node = ?1 AND delivered = 0 ORDER BY id",
        )?;
        let rows = stmt.query_map([node.as_str()], |r| {
            Ok((
                r.get::<_, i64>(0)?,
                r.get::<_, Vec<u8>>(1)?,
                r.get::<_, i64>(2)?,
            ))
        })?;
        let mut out = Vec::new();
        for row in rows {
            let (id, payload, crc) = row?;
            if crc != outbox_crc(id, node.as_str(), &payload, 0) {
                return Err(StoreError::Corrupt {
                    seq: id,
                    detail: "outbox entry fails its checksum".into(),
                });
            }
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

    /// Marks `node`'s outbox entries among `ids` delivered (acknowledged),
    /// keeping each entry's checksum true; ids that are not that node's, or
    /// already delivered, are ignored. Returns how many were newly marked.
    pub fn acknowledge(&mut self, node: &Id, ids: &[i64]) -> Result<u64, StoreError> {
        let tx = self.conn.transaction()?;
        let mut n = 0;
        {
            let mut read = tx.prepare_cached(
                "SELECT payload, crc FROM outbox WHERE id = ?1 AND node = ?2 AND delivered = 0",
            )?;
            let mut write =
                tx.prepare_cached("UPDATE outbox SET delivered = 1, crc = ?1 WHERE id = ?2")?;
            for &id in ids {
                let row: Option<(Vec<u8>, i64)> = read
                    .query_row(params![id, node.as_str()], |r| Ok((r.get(0)?, r.get(1)?)))
                    .optional()?;
                let Some((payload, crc)) = row else {
                    continue;
                };
                if crc != outbox_crc(id, node.as_str(), &payload, 0) {
                    return Err(StoreError::Corrupt {
                        seq: id,
                        detail: "outbox entry fails its checksum".into(),
                    });
                }
                write.execute(params![outbox_crc(id, node.as_str(), &payload, 1), id])?;
                n += 1;
            }
        }
        tx.commit()?;
        Ok(n)
    }
}
