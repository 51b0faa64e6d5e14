//! The events a node has published that the store has not yet acknowledged
//! (StoreAck), one small CBOR file each beside the ring, so that neither a
//! gateway restart nor a node restart loses one: the node sends them again
//! when the store's liveliness returns and periodically until acknowledged.

use std::collections::BTreeMap;
use std::fs;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use homeseek_keyexprs::{DecodeCtx, Message, ObjectEvent};

use crate::ring::RingError;

/// Most unacknowledged events kept; beyond it the oldest are forgotten.
pub const MAX_UNACKED: usize = 100_000;

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RingError + '_ {
    move |source| RingError::Io {
        path: path.display().to_string(),
        source,
    }
}

#[derive(Debug)]
struct Pending {
    event: ObjectEvent,
    last_sent: Option<Instant>,
}

/// The unacknowledged events, by `local_id`.
#[derive(Debug)]
pub struct Unacked {
    dir: PathBuf,
    entries: BTreeMap<u64, Pending>,
    /// Files found unreadable when opened (removed).
    pub damaged: u64,
}

impl Unacked {
    /// Opens (or creates) the directory and reads back what it holds.
    pub fn open(dir: &Path) -> Result<Self, RingError> {
        fs::create_dir_all(dir).map_err(io(dir))?;
        let mut u = Self {
            dir: dir.to_path_buf(),
            entries: BTreeMap::new(),
            damaged: 0,
        };
        for e in fs::read_dir(dir).map_err(io(dir))? {
            let e = e.map_err(io(dir))?;
            let path = e.path();
            let name = e.file_name().to_string_lossy().to_string();
            let Some(id) = name
                .strip_suffix(".cbor")
                .and_then(|s| s.parse::<u64>().ok())
            else {
                // Half-written (`.tmp`) or foreign: not an event of ours.
                let _ = fs::remove_file(&path);
                continue;
            };
            let event = fs::read(&path)
                .ok()
                .and_then(|b| ObjectEvent::decode(&b, &DecodeCtx::trusting()).ok())
                .map(|d| d.msg)
                .filter(|ev| ev.local_id == id);
            match event {
                Some(event) => {
                    u.entries.insert(
                        id,
                        Pending {
                            event,
                            last_sent: None,
                        },
                    );
                }
                None => {
                    u.damaged += 1;
                    let _ = fs::remove_file(&path);
                }
            }
        }
        Ok(u)
    }

    fn path(&self, id: u64) -> PathBuf {
        self.dir.join(format!("{id}.cbor"))
    }

    /// Keeps `event` until acknowledged (on disk before it is sent); returns
    /// how many of the oldest were forgotten to stay within [`MAX_UNACKED`].
    pub fn keep(&mut self, event: &ObjectEvent) -> Result<usize, RingError> {
        let path = self.path(event.local_id);
        let tmp = path.with_extension("tmp");
        fs::write(&tmp, event.encode()).map_err(io(&tmp))?;
        fs::rename(&tmp, &path).map_err(io(&path))?;
        self.entries.insert(
            event.local_id,
            Pending {
                event: event.clone(),
                last_sent: None,
            },
        );
        let mut forgotten = 0;
        while self.entries.len() > MAX_UNACKED {
            if let Some((id, _)) = self.entries.pop_first() {
                let _ = fs::remove_file(self.path(id));
                forgotten += 1;
            }
        }
        Ok(forgotten)
    }

    /// Notes that `local_id` was just sent.
    pub fn sent(&mut self, local_id: u64) {
        if let Some(p) = self.entries.get_mut(&local_id) {
            p.last_sent = Some(Instant::now());
        }
    }

    /// Forgets the events the store has acknowledged; returns how many.
    pub fn acknowledge(&mut self, local_ids: &[u64]) -> usize {
        let mut n = 0;
        for id in local_ids {
            if self.entries.remove(id).is_some() {
                let _ = fs::remove_file(self.path(*id));
                n += 1;
            }
        }
        n
    }

    /// Up to `max` events to send again, oldest first: every one when
    /// `all`, else those last sent at least `after` ago (or never). They are
    /// noted as sent now.
    pub fn due(&mut self, all: bool, after: Duration, max: usize) -> Vec<ObjectEvent> {
        let now = Instant::now();
        let mut out = Vec::new();
        for p in self.entries.values_mut() {
            if out.len() >= max {
                break;
            }
            let due = all || p.last_sent.is_none_or(|t| now.duration_since(t) >= after);
            if due {
                p.last_sent = Some(now);
                out.push(p.event.clone());
            }
        }
        out
    }

    /// The newest `local_id` kept.
    pub fn last_id(&self) -> Option<u64> {
        self.entries.keys().next_back().copied()
    }

    /// How many events wait for acknowledgement.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether none waits.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use homeseek_keyexprs::{EventKind, Id, Roo, Source, Tag, TagScore};

    fn ev(local_id: u64) -> ObjectEvent {
        ObjectEvent {
            node: Id::new("cam").unwrap(),
            local_id,
            kind: EventKind::Placed,
            stamp_ns: 1_000 + local_id,
            tags: vec![TagScore {
                tag: Tag::new("cup").unwrap(),
                score: 0.5,
            }],
            roo: Roo {
                x: 1,
                y: 2,
                w: 3,
                h: 4,
            },
            position_m: None,
            source: Source::Tracking,
            placed_local_id: None,
        }
    }

    #[test]
    fn unacknowledged_events_survive_reopen_and_acknowledged_ones_go() {
        let dir = std::env::temp_dir().join(format!("homeseek-unacked-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        {
            let mut u = Unacked::open(&dir).unwrap();
            for i in 1..=4 {
                u.keep(&ev(i)).unwrap();
                u.sent(i);
            }
            assert_eq!(u.acknowledge(&[2, 3, 99]), 2);
            assert!(
                u.due(false, Duration::from_secs(60), 10).is_empty(),
                "just sent"
            );
            assert_eq!(u.due(true, Duration::from_secs(60), 10).len(), 2);
            fs::write(dir.join("7.cbor"), b"not cbor").unwrap();
            fs::write(dir.join("8.tmp"), b"half").unwrap();
        }
        let mut u = Unacked::open(&dir).unwrap();
        assert_eq!(u.damaged, 1);
        let due = u.due(false, Duration::from_secs(60), 10);
        assert_eq!(
            due.iter().map(|e| e.local_id).collect::<Vec<_>>(),
            vec![1, 4]
        );
        assert_eq!(due[0], ev(1));
        assert_eq!(u.acknowledge(&[1, 4]), 2);
        assert!(u.is_empty());
        assert_eq!(fs::read_dir(&dir).unwrap().count(), 0);
        let _ = fs::remove_dir_all(&dir);
    }
}
