//! Record homeseek zenoh traffic to MCAP, and replay it.
//!
//! One MCAP channel per key expression, message encoding `cbor`, log time
//! from the sample's zenoh (HLC) timestamp where it carries one; a metadata
//! record and every channel name the wire schema version. Chunks are closed
//! at least every second, so a file cut short by a crash is readable up to
//! its last second; [`Recorder::finish`] writes the summary and index.
//! Replay publishes every message back on its key, in recorded order, with
//! the recorded timing scaled, and blocking congestion control.

#![warn(missing_docs)]

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use homeseek_keyexprs::{Clock, WIRE_VERSION};
use homeseek_zenoh::cbor_encoding;
use thiserror::Error;
use tracing::{debug, warn};
use zenoh::pubsub::Subscriber;
use zenoh::qos::CongestionControl;
use zenoh::sample::SampleKind;
use zenoh::{Session, Wait};

/// The message encoding of every channel.
pub const MESSAGE_ENCODING: &str = "cbor";
/// The MCAP profile name written in the header.
pub const PROFILE: &str = "homeseek";
/// Chunks are closed at least this often.
pub const FLUSH_EVERY: Duration = Duration::from_secs(1);

/// A recording or replay failure.
#[derive(Debug, Error)]
pub enum RecordError {
    /// File I/O.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Cause.
        source: std::io::Error,
    },
    /// The MCAP library refused.
    #[error("{path}: MCAP: {source}")]
    Mcap {
        /// The file.
        path: PathBuf,
        /// Cause.
        source: mcap::McapError,
    },
    /// zenoh failed.
    #[error("zenoh: {0}")]
    Zenoh(String),
    /// The recording holds no messages at all.
    #[error("{0}: not an MCAP file, or it holds no readable message")]
    Empty(PathBuf),
    /// The writer thread stopped unexpectedly.
    #[error("recorder thread stopped: {0}")]
    Thread(String),
}

/// Writes samples into an MCAP file, a channel per key.
pub struct McapSink {
    path: PathBuf,
    writer: mcap::Writer<BufWriter<File>>,
    channels: HashMap<String, u16>,
    sequence: u32,
}

impl McapSink {
    /// Creates `path`, with a metadata record naming the schema version.
    pub fn create(path: &Path, home: &str) -> Result<Self, RecordError> {
        let file = File::create(path).map_err(|source| RecordError::Io {
            path: path.to_owned(),
            source,
        })?;
        let mcap_err = |source| RecordError::Mcap {
            path: path.to_owned(),
            source,
        };
        let mut writer = mcap::WriteOptions::new()
            .profile(PROFILE)
            .library(concat!("homeseek ", env!("CARGO_PKG_VERSION")))
            .compression(None)
            .create(BufWriter::new(file))
            .map_err(mcap_err)?;
        let mut metadata = BTreeMap::new();
        metadata.insert("wire_version".to_owned(), WIRE_VERSION.to_string());
        metadata.insert("message_encoding".to_owned(), MESSAGE_ENCODING.to_owned());
        metadata.insert("home".to_owned(), home.to_owned());
        writer
            .write_metadata(&mcap::records::Metadata {
                name: "homeseek".to_owned(),
                metadata,
            })
            .map_err(mcap_err)?;
        Ok(Self {
            path: path.to_owned(),
            writer,
            channels: HashMap::new(),
            sequence: 0,
        })
    }

    fn err(&self, source: mcap::McapError) -> RecordError {
        RecordError::Mcap {
            path: self.path.clone(),
            source,
        }
    }

    /// Appends one message on `key`'s channel.
    pub fn write(&mut self, key: &str, data: &[u8], log_time_ns: u64) -> Result<(), RecordError> {
        let channel_id = match self.channels.get(key) {
            Some(id) => *id,
            None => {
                let mut meta = BTreeMap::new();
                meta.insert("wire_version".to_owned(), WIRE_VERSION.to_string());
                let id = self
                    .writer
                    .add_channel(0, key, MESSAGE_ENCODING, &meta)
                    .map_err(|e| self.err(e))?;
                self.channels.insert(key.to_owned(), id);
                id
            }
        };
        self.sequence = self.sequence.wrapping_add(1);
        self.writer
            .write_to_known_channel(
                &mcap::records::MessageHeader {
                    channel_id,
                    sequence: self.sequence,
                    log_time: log_time_ns,
                    publish_time: log_time_ns,
                },
                data,
            )
            .map_err(|e| self.err(e))
    }

    /// Closes the current chunk and flushes it to the file.
    pub fn flush(&mut self) -> Result<(), RecordError> {
        self.writer.flush().map_err(|e| self.err(e))
    }

    /// Writes the summary and index, and closes the file.
    pub fn finish(mut self) -> Result<(), RecordError> {
        self.writer.finish().map_err(|e| self.err(e))?;
        let path = self.path.clone();
        let mut inner = self.writer.into_inner();
        std::io::Write::flush(&mut inner).map_err(|source| RecordError::Io {
            path: path.clone(),
            source,
        })?;
        inner
            .get_ref()
            .sync_all()
            .map_err(|source| RecordError::Io { path, source })
    }
}

struct Sample {
    key: String,
    data: Vec<u8>,
    log_time_ns: u64,
}

/// A running recorder.
pub struct Recorder {
    tx: Option<mpsc::SyncSender<Sample>>,
    thread: Option<JoinHandle<Result<(), RecordError>>>,
    _subscribers: Vec<Subscriber<()>>,
    count: Arc<AtomicU64>,
    bytes: Arc<AtomicU64>,
}

impl Recorder {
    /// Subscribes to every key expression and writes what arrives into `path`.
    pub fn start(
        session: &Session,
        key_exprs: &[String],
        path: &Path,
        home: &str,
        clock: Arc<dyn Clock>,
    ) -> Result<Self, RecordError> {
        let mut sink = McapSink::create(path, home)?;
        // Bounded: a writer that falls behind slows the subscribers (zenoh
        // backpressure) instead of growing memory without limit.
        let (tx, rx) = mpsc::sync_channel::<Sample>(65_536);
        let count = Arc::new(AtomicU64::new(0));
        let bytes = Arc::new(AtomicU64::new(0));
        let thread = std::thread::Builder::new()
            .name("homeseek-record".into())
            .spawn(move || {
                let mut last_flush = Instant::now();
                loop {
                    let wait = FLUSH_EVERY.saturating_sub(last_flush.elapsed());
                    match rx.recv_timeout(wait) {
                        Ok(s) => sink.write(&s.key, &s.data, s.log_time_ns)?,
                        Err(RecvTimeoutError::Timeout) => {}
                        Err(RecvTimeoutError::Disconnected) => break,
                    }
                    if last_flush.elapsed() >= FLUSH_EVERY {
                        sink.flush()?;
                        last_flush = Instant::now();
                    }
                }
                sink.finish()
            })
            .map_err(|e| RecordError::Thread(e.to_string()))?;
        let mut subscribers = Vec::new();
        for ke in key_exprs {
            let tx = tx.clone();
            let clock = Arc::clone(&clock);
            let (count, bytes) = (Arc::clone(&count), Arc::clone(&bytes));
            let sub = session
                .declare_subscriber(ke.clone())
                .callback(move |sample| {
                    if sample.kind() != SampleKind::Put {
                        return;
                    }
                    let data = sample.payload().to_bytes().into_owned();
                    let log_time_ns = sample
                        .timestamp()
                        .map(|t| t.get_time().as_nanos())
                        .unwrap_or_else(|| clock.now_ns());
                    count.fetch_add(1, Ordering::Relaxed);
                    bytes.fetch_add(data.len() as u64, Ordering::Relaxed);
                    let _ = tx.send(Sample {
                        key: sample.key_expr().as_str().to_owned(),
                        data,
                        log_time_ns,
                    });
                })
                .wait()
                .map_err(|e| RecordError::Zenoh(format!("subscribing to {ke}: {e}")))?;
            subscribers.push(sub);
        }
        Ok(Self {
            tx: Some(tx),
            thread: Some(thread),
            _subscribers: subscribers,
            count,
            bytes,
        })
    }

    /// Messages and payload bytes recorded so far.
    pub fn progress(&self) -> (u64, u64) {
        (
            self.count.load(Ordering::Relaxed),
            self.bytes.load(Ordering::Relaxed),
        )
    }

    /// Stops subscribing, writes what is queued, the summary and the index.
    pub fn finish(mut self) -> Result<(u64, u64), RecordError> {
        self._subscribers.clear();
        self.tx.take();
        let result = match self.thread.take() {
            Some(t) => t
                .join()
                .map_err(|_| RecordError::Thread("panicked".into()))?,
            None => Ok(()),
        };
        result.map(|()| self.progress())
    }
}

/// One recorded message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Recorded {
    /// The key it was published on.
    pub key: String,
    /// Log time, UNIX ns.
    pub log_time_ns: u64,
    /// The payload.
    pub data: Vec<u8>,
}

/// Reads every message of a recording in file order. A file cut short (no
/// summary, a torn last record) yields what was written before the cut.
pub fn read_recording(path: &Path) -> Result<Vec<Recorded>, RecordError> {
    let buf = std::fs::read(path).map_err(|source| RecordError::Io {
        path: path.to_owned(),
        source,
    })?;
    let stream =
        mcap::MessageStream::new_with_options(&buf, mcap::read::Options::IgnoreEndMagic.into())
            .map_err(|source| RecordError::Mcap {
                path: path.to_owned(),
                source,
            })?;
    let mut out = Vec::new();
    for m in stream {
        match m {
            Ok(m) => out.push(Recorded {
                key: m.channel.topic.clone(),
                log_time_ns: m.log_time,
                data: m.data.into_owned(),
            }),
            Err(e) => {
                if out.is_empty() {
                    return Err(RecordError::Mcap {
                        path: path.to_owned(),
                        source: e,
                    });
                }
                warn!(
                    file = %path.display(),
                    "recording ends in an unreadable record after {} messages ({e}); replaying those",
                    out.len()
                );
                break;
            }
        }
    }
    Ok(out)
}

/// Replay options.
#[derive(Debug, Clone, Copy)]
pub struct ReplayOptions {
    /// Timing scale: 2.0 twice as fast; 0 as fast as possible.
    pub speed: f64,
    /// Repeat until `stop` is set.
    pub repeat: bool,
}

/// Publishes a recording back on its keys. Returns the messages published.
pub fn replay(
    session: &Session,
    messages: &[Recorded],
    opts: ReplayOptions,
    stop: &AtomicBool,
    mut on_progress: impl FnMut(u64),
) -> Result<u64, RecordError> {
    let mut published = 0u64;
    loop {
        let start = Instant::now();
        let first = messages.first().map(|m| m.log_time_ns).unwrap_or(0);
        let mut offset_ns = 0u64;
        for m in messages {
            if stop.load(Ordering::Relaxed) {
                return Ok(published);
            }
            if opts.speed > 0.0 {
                offset_ns = offset_ns.max(m.log_time_ns.saturating_sub(first));
                let due = Duration::try_from_secs_f64(offset_ns as f64 / 1e9 / opts.speed)
                    .unwrap_or(Duration::MAX);
                while let Some(left) = due.checked_sub(start.elapsed()) {
                    if stop.load(Ordering::Relaxed) {
                        return Ok(published);
                    }
                    std::thread::sleep(left.min(Duration::from_millis(100)));
                }
            }
            session
                .put(m.key.clone(), m.data.clone())
                .encoding(cbor_encoding())
                .congestion_control(CongestionControl::Block)
                .wait()
                .map_err(|e| RecordError::Zenoh(format!("publishing on {}: {e}", m.key)))?;
            published += 1;
            on_progress(published);
        }
        debug!(published, "replay pass done");
        if !opts.repeat || messages.is_empty() {
            return Ok(published);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        std::env::temp_dir().join(format!("homeseek-rec-{}-{name}.mcap", std::process::id()))
    }

    #[test]
    fn sink_round_trips_through_the_reader() {
        let p = tmp("roundtrip");
        let mut s = McapSink::create(&p, "home").unwrap();
        s.write("homeseek/home/edge/a/event", b"\xa0", 10).unwrap();
        s.write("homeseek/home/edge/b/event", b"\xa1\x61v\x01", 20)
            .unwrap();
        s.write("homeseek/home/edge/a/event", b"\xa0", 30).unwrap();
        s.finish().unwrap();
        let got = read_recording(&p).unwrap();
        assert_eq!(got.len(), 3);
        assert_eq!(got[1].key, "homeseek/home/edge/b/event");
        assert_eq!(got[1].data, b"\xa1\x61v\x01");
        assert_eq!(got[2].log_time_ns, 30);
        let _ = std::fs::remove_file(p);
    }

    #[test]
    fn a_file_cut_short_reads_up_to_its_last_flushed_chunk() {
        let p = tmp("cut");
        let mut s = McapSink::create(&p, "home").unwrap();
        for i in 0..5u64 {
            s.write("k/a", &[i as u8], i).unwrap();
        }
        s.flush().unwrap();
        s.write("k/a", &[99], 99).unwrap();
        // Simulate a crash: no finish, the unflushed chunk never reaches the file.
        std::mem::forget(s);
        let got = read_recording(&p).unwrap();
        assert_eq!(got.len(), 5);
        assert_eq!(got[4].data, vec![4]);
        // And a torn tail (half a record) is tolerated too.
        let mut bytes = std::fs::read(&p).unwrap();
        bytes.extend_from_slice(&[0x05, 0xff, 0x00]);
        std::fs::write(&p, bytes).unwrap();
        assert_eq!(read_recording(&p).unwrap().len(), 5);
        let _ = std::fs::remove_file(p);
    }

    #[test]
    fn garbage_is_refused_with_the_path() {
        let p = tmp("garbage");
        std::fs::write(&p, b"not an mcap file").unwrap();
        let e = read_recording(&p).unwrap_err().to_string();
        assert!(e.contains("homeseek-rec"), "{e}");
        let _ = std::fs::remove_file(p);
    }
}
