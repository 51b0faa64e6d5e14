//! The gateway's copies of crops: so that a sighting's crop outlives the
//! node that took it (a battery node that is off, a node replaced).
//!
//! A crop is copied when it is first asked for through the gateway
//! (`store/roo/<node>/<local_id>`, fetched once from its node) and when its
//! node shuts down cleanly (`store/crops/<node>`) — never by fetching every
//! crop ahead, which would drain battery nodes and make every crop look
//! asked for. On disk under `<db>.crops/<node>/<local_id>.jpg`, bounded in
//! bytes: the least recently used copies go first, across restarts (a
//! copy's file time is when it was last used).

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::SystemTime;

use homeseek_keyexprs::Id;

/// Largest crop kept, bytes (a crop is a region of one frame).
pub const MAX_CROP_BYTES: usize = 2 << 20;

/// Why a crop is not kept.
#[derive(Debug, thiserror::Error)]
pub enum CropError {
    /// Not a JPEG, or too large.
    #[error("not a crop: {0}")]
    NotACrop(String),
    /// The disk refused it.
    #[error("the crop copies under {dir}: {error}")]
    Disk {
        /// The cache's folder.
        dir: PathBuf,
        /// What the system said.
        error: std::io::Error,
    },
}

type Key = (String, u64);

#[derive(Default)]
struct Inner {
    /// Each copy's size and use number.
    entries: HashMap<Key, (u64, u64)>,
    /// Use number → copy, least recent first.
    order: BTreeMap<u64, Key>,
    total: u64,
    next: u64,
}

impl Inner {
    fn touch(&mut self, key: &Key) {
        if let Some((_, seq)) = self.entries.get_mut(key) {
            self.order.remove(seq);
            *seq = self.next;
            self.order.insert(self.next, key.clone());
            self.next += 1;
        }
    }
}

/// Bounded copies of crops on disk.
pub struct CropCache {
    dir: PathBuf,
    max_bytes: u64,
    inner: Mutex<Inner>,
}

fn disk(dir: &Path) -> impl Fn(std::io::Error) -> CropError + '_ {
    move |error| CropError::Disk {
        dir: dir.to_owned(),
        error,
    }
}

/// Whether `bytes` may be kept as a crop.
pub fn check_crop(bytes: &[u8]) -> Result<(), CropError> {
    if bytes.len() > MAX_CROP_BYTES {
        return Err(CropError::NotACrop(format!(
            "{} bytes, more than the {MAX_CROP_BYTES} a crop may have",
            bytes.len()
        )));
    }
    if !bytes.starts_with(&[0xFF, 0xD8, 0xFF]) {
        return Err(CropError::NotACrop(
            "it does not start as a JPEG does".into(),
        ));
    }
    Ok(())
}

pub use homeseek_keyexprs::jpeg::jpeg_image;

/// The bytes to pass on as the crop of a sighting whose region is `roo`: a
/// JPEG ([`check_crop`]) reduced to its image ([`jpeg_image`]), no larger
/// than the region and the node's margin
/// ([`MAX_CROP_MARGIN_PX`](homeseek_keyexprs::wire::MAX_CROP_MARGIN_PX) each
/// side) in either side: a node may scale a crop down, never send more of
/// its image. This keeps a scene a node answers in place of a crop, and
/// whatever rides in a JPEG's other segments or after its end, from
/// leaving the home through the gateway's copies. It trusts the region the
/// node reported: a node that lies about its own region is not stopped here.
pub fn check_crop_of(bytes: &[u8], roo: &homeseek_keyexprs::Roo) -> Result<Vec<u8>, CropError> {
    check_crop(bytes)?;
    let Some((image, w, h)) = jpeg_image(bytes) else {
        return Err(CropError::NotACrop(
            "not a whole JPEG (its frame header or its end is missing or damaged)".into(),
        ));
    };
    if !homeseek_keyexprs::jpeg::fits_region(w, h, roo) {
        return Err(CropError::NotACrop(format!(
            "{w}×{h} px, larger than the sighting's region of {}×{} px and its margin (a scene, not a crop?)",
            roo.w, roo.h
        )));
    }
    Ok(image)
}

impl CropCache {
    /// Opens (or creates) the copies under `dir`, keeping at most
    /// `max_bytes`; copies found there beyond the bound, oldest used first,
    /// are removed, and files that are not copies are left alone.
    pub fn open(dir: &Path, max_bytes: u64) -> Result<Self, CropError> {
        std::fs::create_dir_all(dir).map_err(disk(dir))?;
        let mut found: Vec<(SystemTime, Key, u64)> = Vec::new();
        for node in std::fs::read_dir(dir).map_err(disk(dir))?.flatten() {
            let Some(name) = node.file_name().to_str().map(str::to_owned) else {
                continue;
            };
            if Id::new(&name).is_err() || !node.path().is_dir() {
                continue;
            }
            for f in std::fs::read_dir(node.path()).map_err(disk(dir))?.flatten() {
                let path = f.path();
                let id = path
                    .file_name()
                    .and_then(|n| n.to_str())
                    .and_then(|n| n.strip_suffix(".jpg"))
                    .and_then(|n| n.parse::<u64>().ok());
                let (Some(id), Ok(meta)) = (id, f.metadata()) else {
                    continue;
                };
                let used = meta.modified().unwrap_or(SystemTime::UNIX_EPOCH);
                found.push((used, (name.clone(), id), meta.len()));
            }
        }
        found.sort();
        let cache = Self {
            dir: dir.to_owned(),
            max_bytes,
            inner: Mutex::new(Inner::default()),
        };
        {
            let mut inner = cache.lock();
            for (_, key, size) in found {
                let seq = inner.next;
                inner.next += 1;
                inner.entries.insert(key.clone(), (size, seq));
                inner.order.insert(seq, key);
                inner.total += size;
            }
            cache.evict(&mut inner, 0);
        }
        Ok(cache)
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(|p| p.into_inner())
    }

    fn path(&self, key: &Key) -> PathBuf {
        self.dir.join(&key.0).join(format!("{}.jpg", key.1))
    }

    /// Removes the least recently used copies until `incoming` more bytes fit.
    fn evict(&self, inner: &mut Inner, incoming: u64) {
        while inner.total + incoming > self.max_bytes {
            let Some((_, key)) = inner.order.pop_first() else {
                break;
            };
            if let Some((size, _)) = inner.entries.remove(&key) {
                inner.total -= size;
            }
            let _ = std::fs::remove_file(self.path(&key));
        }
    }

    /// The copy of `node`'s crop `local_id`, when the gateway keeps one.
    pub fn get(&self, node: &Id, local_id: u64) -> Option<Vec<u8>> {
        let key = (node.to_string(), local_id);
        let mut inner = self.lock();
        inner.entries.get(&key)?;
        let path = self.path(&key);
        let bytes = std::fs::read(&path).ok()?;
        inner.touch(&key);
        // The file's time is when it was last used, for the next start.
        if let Ok(f) = std::fs::File::options().write(true).open(&path) {
            let _ = f.set_modified(SystemTime::now());
        }
        Some(bytes)
    }

    /// Whether a copy is kept.
    pub fn has(&self, node: &Id, local_id: u64) -> bool {
        self.lock()
            .entries
            .contains_key(&(node.to_string(), local_id))
    }

    /// Keeps a copy of `node`'s crop `local_id` (written whole, then renamed).
    pub fn put(&self, node: &Id, local_id: u64, bytes: &[u8]) -> Result<(), CropError> {
        check_crop(bytes)?;
        let size = bytes.len() as u64;
        if size > self.max_bytes {
            return Err(CropError::NotACrop(format!(
                "{size} bytes, more than the whole cache's {} bytes",
                self.max_bytes
            )));
        }
        let key = (node.to_string(), local_id);
        let mut inner = self.lock();
        if inner.entries.contains_key(&key) {
            inner.touch(&key);
            return Ok(());
        }
        self.evict(&mut inner, size);
        let path = self.path(&key);
        let folder = self.dir.join(&key.0);
        let tmp = folder.join(format!(".{local_id}.partial"));
        std::fs::create_dir_all(&folder)
            .and_then(|()| std::fs::write(&tmp, bytes))
            .and_then(|()| std::fs::rename(&tmp, &path))
            .map_err(|e| {
                let _ = std::fs::remove_file(&tmp);
                disk(&self.dir)(e)
            })?;
        let seq = inner.next;
        inner.next += 1;
        inner.entries.insert(key.clone(), (size, seq));
        inner.order.insert(seq, key);
        inner.total += size;
        Ok(())
    }

    /// Copies kept, and their bytes.
    pub fn usage(&self) -> (usize, u64) {
        let inner = self.lock();
        (inner.entries.len(), inner.total)
    }
}

/// Longest wait for a node's crop, when the gateway has no copy yet.
pub const FETCH_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(5);
/// Crop requests waiting for the crop thread; more are answered `unavailable`.
const JOBS: usize = 64;

enum Job {
    /// A crop the gateway has no copy of: fetched from its node, kept, sent.
    Serve(zenoh::query::Query, Id, u64),
    /// A node shutting down cleanly: copy the crops the store answers with.
    HandOver(zenoh::query::Query, Id),
}

fn fetch(session: &zenoh::Session, home: &Id, node: &Id, local_id: u64) -> Option<Vec<u8>> {
    use zenoh::Wait;
    let key = homeseek_keyexprs::keys::RooKey::new(home.clone(), node.clone(), local_id);
    let replies = session
        .get(key.to_string())
        .timeout(FETCH_TIMEOUT)
        .wait()
        .ok()?;
    while let Ok(r) = replies.recv() {
        if let Ok(sample) = r.result() {
            return Some(sample.payload().to_bytes().into_owned());
        }
    }
    None
}

fn send_jpeg(q: &zenoh::query::Query, bytes: Vec<u8>) {
    use zenoh::Wait;
    let _ = q
        .reply(q.key_expr().clone(), bytes)
        .encoding(zenoh::bytes::Encoding::IMAGE_JPEG)
        .wait();
}

/// The crops of `node`'s sightings the store answers with now.
fn answered(shared: &super::Shared, node: &Id) -> Vec<u64> {
    let core = homeseek_store::read_core(&shared.core);
    let mut ids: Vec<u64> = Vec::new();
    for tag in core.tags() {
        // The answering event itself: no Location (nor its place) is built.
        if let Ok(g) = core.latest(tag, homeseek_store::TimeWindow::default()) {
            ids.extend(
                g.members
                    .iter()
                    .filter(|m| &m.node == node)
                    .map(|m| m.local_id),
            );
        }
    }
    ids.sort_unstable();
    ids.dedup();
    ids.truncate(homeseek_keyexprs::wire::MAX_ACK_IDS);
    ids
}

/// The sighting's crop from its node, when the store knows the sighting and
/// what the node sends is its crop ([`check_crop_of`]); nothing else is
/// ever kept or passed on.
pub(crate) fn fetch_crop(shared: &super::Shared, node: &Id, local_id: u64) -> Option<Vec<u8>> {
    let roo = homeseek_store::read_core(&shared.core).roo_of(node, local_id)?;
    let bytes = fetch(&shared.session, &shared.home, node, local_id)?;
    match check_crop_of(&bytes, &roo) {
        Ok(image) => Some(image),
        Err(e) => {
            tracing::warn!(node = %node, local_id, "refused what the node sent as a crop: {e}");
            None
        }
    }
}

/// The gateway's copy of a sighting's crop, checked again against the
/// sighting's region as it is passed on (a copy an older gateway kept, or a
/// file put there by hand, goes through the same check as a fetched one).
fn cached_crop(
    shared: &super::Shared,
    cache: &CropCache,
    node: &Id,
    local_id: u64,
) -> Option<Vec<u8>> {
    let bytes = cache.get(node, local_id)?;
    let roo = homeseek_store::read_core(&shared.core).roo_of(node, local_id)?;
    match check_crop_of(&bytes, &roo) {
        Ok(image) => Some(image),
        Err(e) => {
            tracing::warn!(node = %node, local_id, "a kept copy is not that sighting's crop, not passed on: {e}");
            None
        }
    }
}

/// A sighting's crop as the gateway passes it on: its copy when it keeps
/// one, else fetched from the node (and kept, with a cache); each checked
/// against the sighting's region. The one way a crop leaves the gateway,
/// to the household or to the cloud.
pub(crate) fn crop_of_sighting(
    shared: &super::Shared,
    node: &Id,
    local_id: u64,
) -> Option<Vec<u8>> {
    let cache = shared.crops.as_deref();
    if let Some(bytes) = cache.and_then(|c| cached_crop(shared, c, node, local_id)) {
        return Some(bytes);
    }
    let bytes = fetch_crop(shared, node, local_id)?;
    if let Some(c) = cache {
        if let Err(e) = c.put(node, local_id, &bytes) {
            tracing::warn!(node = %node, local_id, "crop not kept: {e}");
        }
    }
    Some(bytes)
}

fn work(shared: &super::Shared, cache: &CropCache, rx: std::sync::mpsc::Receiver<Job>) {
    let keep = |node: &Id, local_id: u64| -> bool {
        if cache.has(node, local_id) {
            return true;
        }
        let Some(bytes) = fetch_crop(shared, node, local_id) else {
            return false;
        };
        match cache.put(node, local_id, &bytes) {
            Ok(()) => true,
            Err(e) => {
                tracing::warn!(node = %node, local_id, "crop not kept: {e}");
                false
            }
        }
    };
    while let Ok(job) = rx.recv() {
        match job {
            Job::Serve(q, node, local_id) => {
                match crop_of_sighting(shared, &node, local_id) {
                    Some(b) => send_jpeg(&q, b),
                    None => super::send_error(
                        &q,
                        &super::err_reply(
                            "unknown_event",
                            None,
                            format!(
                                "the gateway keeps no copy of crop {local_id} of {node}, and {node} does not serve it (or sent something that is not that sighting's crop)"
                            ),
                        ),
                    ),
                }
            }
            Job::HandOver(q, node) => {
                let wanted = answered(shared, &node);
                let local_ids: Vec<u64> = wanted.into_iter().filter(|&i| keep(&node, i)).collect();
                let (n, bytes) = cache.usage();
                tracing::info!(node = %node, kept = local_ids.len(), copies = n, bytes, "crops kept for a node shutting down");
                let key = q.key_expr().as_str().to_owned();
                super::send_reply(&q, &key, &homeseek_keyexprs::CropsKept { node, local_ids });
            }
        }
    }
}

/// Declares the gateway's crop queryables (`store/roo/*/*`, `store/crops/*`)
/// and starts the thread that fetches and keeps crops.
pub(crate) async fn serve(
    session: &zenoh::Session,
    shared: &std::sync::Arc<super::Shared>,
    cache: std::sync::Arc<CropCache>,
) -> Result<Vec<zenoh::query::Queryable<()>>, super::GatewayError> {
    use homeseek_keyexprs::keys::{StoreCropsAll, StoreCropsKey, StoreRooAll, StoreRooKey};
    let (tx, rx) = std::sync::mpsc::sync_channel::<Job>(JOBS);
    {
        let (shared, cache) = (shared.clone(), cache.clone());
        std::thread::Builder::new()
            .name("homeseek-crops".into())
            .spawn(move || work(&shared, &cache, rx))
            .map_err(super::GatewayError::Thread)?;
    }
    let busy = |q: &zenoh::query::Query| {
        super::send_error(
            q,
            &super::err_reply(
                "unavailable",
                None,
                "too many crops asked for at once; ask again",
            ),
        )
    };
    let roo = {
        let (tx, cache, shared) = (tx.clone(), cache.clone(), shared.clone());
        session
            .declare_queryable(StoreRooAll::new(shared.home.clone()).to_string())
            .callback(move |q| {
                let k = match StoreRooKey::parse(q.key_expr().as_str()) {
                    Ok(k) => k,
                    Err(e) => {
                        return super::send_error(
                            &q,
                            &super::err_reply("bad_key", None, e.to_string()),
                        )
                    }
                };
                match cached_crop(&shared, &cache, &k.node, k.local_id) {
                    Some(bytes) => send_jpeg(&q, bytes),
                    None => {
                        if let Err(std::sync::mpsc::TrySendError::Full(Job::Serve(q, ..))) =
                            tx.try_send(Job::Serve(q, k.node, k.local_id))
                        {
                            busy(&q);
                        }
                    }
                }
            })
            .await
            .map_err(super::zerr)?
    };
    let hand_over = session
        .declare_queryable(StoreCropsAll::new(shared.home.clone()).to_string())
        .callback(move |q| {
            let k = match StoreCropsKey::parse(q.key_expr().as_str()) {
                Ok(k) => k,
                Err(e) => {
                    return super::send_error(&q, &super::err_reply("bad_key", None, e.to_string()))
                }
            };
            if let Err(std::sync::mpsc::TrySendError::Full(Job::HandOver(q, _))) =
                tx.try_send(Job::HandOver(q, k.node))
            {
                busy(&q);
            }
        })
        .await
        .map_err(super::zerr)?;
    Ok(vec![roo, hand_over])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A JPEG header of `w` × `h` px, as an encoder writes it (JFIF, then
    /// the frame header), padded to `n` bytes.
    fn sized(w: u16, h: u16) -> Vec<u8> {
        let mut b = vec![0xFF, 0xD8, 0xFF, 0xE0, 0x00, 0x10];
        b.extend_from_slice(b"JFIF\0\x01\x01\0\0\x01\0\x01\0\0");
        b.extend_from_slice(&[0xFF, 0xC0, 0x00, 0x11, 0x08]);
        b.extend_from_slice(&h.to_be_bytes());
        b.extend_from_slice(&w.to_be_bytes());
        b.extend_from_slice(&[3, 1, 0x22, 0, 2, 0x11, 1, 3, 0x11, 1, 0xFF, 0xD9]);
        b
    }

    #[test]
    fn a_scene_served_as_a_crop_is_refused() {
        let roo = homeseek_keyexprs::Roo {
            x: 10,
            y: 10,
            w: 150,
            h: 70,
        };
        assert_eq!(
            jpeg_image(&sized(150, 70)).map(|(_, w, h)| (w, h)),
            Some((150, 70))
        );
        assert_eq!(
            check_crop_of(&sized(150, 70), &roo).unwrap(),
            sized(150, 70)
        );
        check_crop_of(&sized(158, 78), &roo).unwrap(); // a margin of 4 px
        check_crop_of(&sized(75, 35), &roo).unwrap(); // scaled down
        let e = check_crop_of(&sized(640, 480), &roo).unwrap_err();
        assert!(e.to_string().contains("640×480"), "{e}");
        // No frame header before the scan: refused.
        let e = check_crop_of(&[0xFF, 0xD8, 0xFF, 0xDA, 0, 2, 1, 2, 0xFF, 0xD9], &roo).unwrap_err();
        assert!(e.to_string().contains("not a whole JPEG"), "{e}");
        assert_eq!(jpeg_image(b"GIF89a"), None);
        assert_eq!(jpeg_image(&[0xFF, 0xD8, 0xFF, 0xE0, 0xFF]), None);
        // No end marker: refused.
        let mut cut = sized(150, 70);
        cut.truncate(cut.len() - 2);
        assert!(check_crop_of(&cut, &roo).is_err());
    }

    #[test]
    fn what_rides_beside_the_image_stays_home() {
        let roo = homeseek_keyexprs::Roo {
            x: 10,
            y: 10,
            w: 150,
            h: 70,
        };
        let clean = sized(150, 70);
        // An EXIF segment (a thumbnail of the scene), a comment, and a whole
        // scene after the end marker.
        let mut loaded = clean[..2].to_vec();
        loaded.extend_from_slice(&[0xFF, 0xE1, 0x00, 0x08]);
        loaded.extend_from_slice(b"Exif\0\0");
        loaded.extend_from_slice(&[0xFF, 0xFE, 0x00, 0x05]);
        loaded.extend_from_slice(b"hi!");
        loaded.extend_from_slice(&clean[2..]);
        loaded.extend_from_slice(&sized(640, 480));
        assert_eq!(check_crop_of(&loaded, &roo).unwrap(), clean);
        // Scan data with stuffed bytes and a restart marker is kept whole.
        let mut scan = clean[..clean.len() - 2].to_vec();
        scan.extend_from_slice(&[
            0xFF, 0xDA, 0x00, 0x04, 0x01, 0x02, 0x12, 0xFF, 0x00, 0x34, 0xFF, 0xD0, 0x56,
        ]);
        scan.extend_from_slice(&[0xFF, 0xD9]);
        assert_eq!(check_crop_of(&scan, &roo).unwrap(), scan);
    }

    fn jpeg(n: usize) -> Vec<u8> {
        let mut b = vec![0xFF, 0xD8, 0xFF, 0xE0];
        b.resize(n, 7);
        b
    }

    #[test]
    fn copies_are_bounded_least_recently_used_first_and_survive_a_restart() {
        let d = tempfile::tempdir().unwrap();
        let dir = d.path().join("g.db.crops");
        let node = Id::new("cam-1").unwrap();
        let c = CropCache::open(&dir, 300).unwrap();
        c.put(&node, 1, &jpeg(100)).unwrap();
        c.put(&node, 2, &jpeg(100)).unwrap();
        c.put(&node, 3, &jpeg(100)).unwrap();
        // 1 is used again: 2 is now the least recent and goes for 4.
        assert_eq!(c.get(&node, 1).unwrap().len(), 100);
        c.put(&node, 4, &jpeg(100)).unwrap();
        assert!(c.has(&node, 1) && !c.has(&node, 2) && c.has(&node, 3) && c.has(&node, 4));
        assert_eq!(c.usage(), (3, 300));
        drop(c);
        let c = CropCache::open(&dir, 200).unwrap();
        assert_eq!(c.usage(), (2, 200), "a smaller bound keeps the most recent");
        assert!(c.get(&node, 4).is_some());
        // What is not a crop is refused by name.
        let e = c.put(&node, 9, b"GIF89a...").unwrap_err();
        assert!(e.to_string().contains("JPEG"), "{e}");
        let e = c.put(&node, 9, &jpeg(MAX_CROP_BYTES + 1)).unwrap_err();
        assert!(e.to_string().contains("more than"), "{e}");
        assert!(!c.has(&node, 9));
    }
}
