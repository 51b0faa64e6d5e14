//! The cloud tier's services as zenoh nodes, thin adapters over the pure
//! recogniser (`homeseek-cloud-recognise`) and escalation policy
//! (`homeseek-escalation`):
//!
//! - [`worker`]: a recogniser worker. It keeps each home's labelled sample
//!   history ([`history`], SQLite under its data directory), answers
//!   `cloud/recognise/<worker>` with a [`CloudAnswer`] for a crop matched
//!   against every sample of the home, and `cloud/samples/<node>` by
//!   storing an upload durably before it acknowledges it. It declares the
//!   token `cloud/workers/<worker>` for each home it serves, once it has
//!   loaded that home's history.
//! - [`client`]: how a home asks: the live workers ranked by rendezvous
//!   hashing for each crop, the first asked, the next after a timeout.
//! - a worker's trainer (a second thread): Algorithm 2 on the home's whole
//!   history, on `cloud/retrain/<worker>` and on a schedule when the history
//!   has grown; the model kept per node (versions 1, 2, …), announced on
//!   `cloud/model-ready/<node>` and served on `cloud/models/<node>`.
//! - [`history::forget`]: everything the cloud holds for a home, deleted.
//! - [`outbox`]: a home's labelled samples waiting, on disk, for the cloud
//!   to acknowledge them.
//!
//! Several workers may share one data directory (one host) or each have
//! their own (several hosts behind linked routers); see `cloud/README.md`.

#![warn(missing_docs)]

pub mod client;
pub mod history;
pub mod outbox;
mod trainer;
pub mod worker;

use std::path::PathBuf;

use homeseek_keyexprs::cloud::MAX_CROP_JPEG_BYTES;
use opencv::core::{Mat, Size, Vector};
use opencv::prelude::*;
use opencv::{imgcodecs, imgproc};

pub use client::{ClientConfig, CloudClient};
pub use homeseek_keyexprs::cloud::CloudAnswer;
pub use worker::{Worker, WorkerConfig};

fn cv(e: opencv::Error) -> CloudError {
    CloudError::Image(format!("OpenCV: {e}"))
}

/// `m` as a JPEG of at most `max_side` px a side and 60 KiB (the quality
/// lowered, then the size, until it fits).
pub fn fit_jpeg(m: &Mat, max_side: u32) -> Result<(Vec<u8>, u32, u32), CloudError> {
    let mut side = max_side.min(m.cols().max(m.rows()) as u32);
    loop {
        let f = f64::from(side) / f64::from(m.cols().max(m.rows()) as u32);
        let mut small = Mat::default();
        imgproc::resize(m, &mut small, Size::new(0, 0), f, f, imgproc::INTER_AREA).map_err(cv)?;
        for q in [90, 80, 70] {
            let mut buf = Vector::<u8>::new();
            let params = Vector::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, q]);
            imgcodecs::imencode(".jpg", &small, &mut buf, &params).map_err(cv)?;
            if buf.len() <= MAX_CROP_JPEG_BYTES {
                return Ok((buf.to_vec(), small.cols() as u32, small.rows() as u32));
            }
        }
        if side <= 32 {
            return Err(CloudError::Image(
                "the image does not fit a crop's 60 KiB even at 32 px".into(),
            ));
        }
        side = side * 3 / 4;
    }
}

/// What a home sends as a sighting's crop: `bytes` decoded, its frame
/// checked against the sighting's region `roo` (at most it and a node's
/// margin), and encoded again as a JPEG of at most 60 KiB, so that nothing
/// but the crop's pixels leaves (no segment, no trailing bytes, nothing
/// hidden in the scans), at the same size or smaller.
pub fn reencode_crop(
    bytes: &[u8],
    roo: &homeseek_keyexprs::Roo,
) -> Result<(Vec<u8>, u32, u32), CloudError> {
    let m = homeseek_dualcam::image::decode(bytes)
        .map_err(|e| CloudError::Image(format!("the crop does not decode: {e}")))?;
    let (w, h) = (m.cols() as u32, m.rows() as u32);
    if !homeseek_keyexprs::jpeg::fits_region(w, h, roo) {
        return Err(CloudError::Image(format!(
            "the crop is {w}×{h} px, larger than its region's {}×{} px and a node's margin",
            roo.w, roo.h
        )));
    }
    fit_jpeg(&m, w.max(h))
}

/// Opens (or creates) the SQLite file at `path` as the cloud's files are
/// kept: write-ahead log shared by the processes that open it, every
/// commit on disk before it returns, a 5 s wait for another writer, and
/// `schema` applied.
pub(crate) fn open_sqlite(
    path: &std::path::Path,
    schema: &str,
) -> Result<rusqlite::Connection, CloudError> {
    let fail = |e: rusqlite::Error| CloudError::History {
        path: path.to_path_buf(),
        detail: e.to_string(),
    };
    let conn = rusqlite::Connection::open(path).map_err(fail)?;
    conn.busy_timeout(std::time::Duration::from_secs(5))
        .map_err(fail)?;
    conn.pragma_update(None, "journal_mode", "WAL")
        .map_err(fail)?;
    conn.pragma_update(None, "synchronous", "FULL")
        .map_err(fail)?;
    conn.execute_batch(schema).map_err(fail)?;
    Ok(conn)
}

/// What went wrong in a cloud service.
#[derive(Debug, thiserror::Error)]
pub enum CloudError {
    /// A home's history could not be read or written.
    #[error("the cloud's history {path}: {detail}")]
    History {
        /// The file or directory.
        path: PathBuf,
        /// What was wrong.
        detail: String,
    },
    /// `forget` while a worker holds the data directory.
    #[error("a worker is running on {0}: stop the workers on this data directory before forgetting a home (their memory holds its samples too)")]
    WorkersRunning(PathBuf),
    /// The recogniser refused its settings or a sample.
    #[error(transparent)]
    Recognise(#[from] homeseek_cloud_recognise::RecogniseError),
    /// zenoh refused something.
    #[error(transparent)]
    Zenoh(#[from] homeseek_zenoh::Error),
    /// No worker answered (none alive, or every one timed out or failed).
    #[error("no cloud worker answered for home {home}: {detail}")]
    NoWorker {
        /// The home.
        home: String,
        /// What each try gave.
        detail: String,
    },
    /// A node's model could not be trained or kept.
    #[error("training a model: {0}")]
    Train(String),
    /// A worker had nothing to do it with (no sample, no node): what it said.
    #[error("{0}")]
    NotFound(String),
    /// An image could not be read, fitted or checked as a crop (what was
    /// wrong with it).
    #[error("image: {0}")]
    Image(String),
    /// A worker could not start (its settings, its thread).
    #[error("cloud worker: {0}")]
    Setup(String),
    /// A worker refused the request (what it said), or a request that no
    /// worker could take (an upload of no sample).
    #[error("cloud worker refused: {0}")]
    Refused(String),
}
