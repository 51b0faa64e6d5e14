//! A home's durable outbox of labelled samples for the cloud: what the
//! gateway has learnt (a sighting the person confirmed or labelled) is
//! *wanted* here, on disk, the moment the feedback is recorded and before
//! it is acknowledged; once the gateway has the sighting's crop the sample
//! waits here until the cloud acknowledges it. A partition only delays it;
//! a restart, or a kill, keeps it; sending it twice is harmless, since the
//! cloud keeps a sample once per `(node, id)`.

use std::path::{Path, PathBuf};

use homeseek_keyexprs::cloud::CloudSample;
use homeseek_keyexprs::{Id, Tag};
use rusqlite::{params, Connection};

use crate::CloudError;

const SCHEMA: &str = "
    CREATE TABLE IF NOT EXISTS pending(
        seq INTEGER PRIMARY KEY,
        node TEXT NOT NULL,
        id INTEGER NOT NULL,
        tag TEXT NOT NULL,
        stamp_ns INTEGER NOT NULL,
        jpeg BLOB NOT NULL,
        UNIQUE(node, id));
    CREATE TABLE IF NOT EXISTS wanted(
        node TEXT NOT NULL,
        local_id INTEGER NOT NULL,
        tag TEXT NOT NULL,
        stamp_ns INTEGER NOT NULL,
        PRIMARY KEY(node, local_id, tag));";

/// A labelled sighting whose crop the gateway has yet to take.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Wanted {
    /// The sighting's node.
    pub node: Id,
    /// Its id of the sighting.
    pub local_id: u64,
    /// What the person said it shows.
    pub tag: Tag,
    /// When the person said so, UNIX ns (the gateway's clock).
    pub stamp_ns: u64,
}

/// One node's waiting samples with their outbox seqs (no node: none wait).
pub type Batch = (Option<Id>, Vec<(i64, CloudSample)>);

/// The outbox.
pub struct Outbox {
    conn: Connection,
    path: PathBuf,
}

impl std::fmt::Debug for Outbox {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Outbox").field("path", &self.path).finish()
    }
}

fn fail(path: &Path) -> impl Fn(rusqlite::Error) -> CloudError + '_ {
    move |e| CloudError::History {
        path: path.to_path_buf(),
        detail: e.to_string(),
    }
}

impl Outbox {
    /// Opens (or creates) the outbox at `path`.
    pub fn open(path: &Path) -> Result<Self, CloudError> {
        let conn = crate::open_sqlite(path, SCHEMA)?;
        Ok(Self {
            conn,
            path: path.to_path_buf(),
        })
    }

    /// Keeps `sample` of `node` until acknowledged, durable on return;
    /// whether it was new (the same sample twice is kept once).
    pub fn add(&mut self, node: &Id, sample: &CloudSample) -> Result<bool, CloudError> {
        let n = self
            .conn
            .execute(
                "INSERT OR IGNORE INTO pending(node, id, tag, stamp_ns, jpeg) VALUES(?1, ?2, ?3, ?4, ?5)",
                params![
                    node.as_str(),
                    sample.id as i64,
                    sample.tag.as_str(),
                    sample.stamp_ns as i64,
                    sample.jpeg
                ],
            )
            .map_err(fail(&self.path))?;
        Ok(n == 1)
    }

    /// Wants the crop of `node`'s sighting `local_id` as a sample of
    /// `tag`, durable on return; whether it is new (wanted again, after a
    /// lost acknowledgement, it is kept once).
    pub fn want(
        &mut self,
        node: &Id,
        local_id: u64,
        tag: &Tag,
        stamp_ns: u64,
    ) -> Result<bool, CloudError> {
        let n = self
            .conn
            .execute(
                "INSERT OR IGNORE INTO wanted(node, local_id, tag, stamp_ns) VALUES(?1, ?2, ?3, ?4)",
                params![node.as_str(), local_id as i64, tag.as_str(), stamp_ns as i64],
            )
            .map_err(fail(&self.path))?;
        Ok(n == 1)
    }

    /// Up to `limit` wanted crops, oldest first.
    pub fn wanted(&self, limit: usize) -> Result<Vec<Wanted>, CloudError> {
        let f = fail(&self.path);
        let mut q = self
            .conn
            .prepare_cached(
                "SELECT node, local_id, tag, stamp_ns FROM wanted ORDER BY stamp_ns, node, local_id LIMIT ?1",
            )
            .map_err(&f)?;
        let rows = q
            .query_map([limit as i64], |r| {
                Ok((
                    r.get::<_, String>(0)?,
                    r.get::<_, i64>(1)?,
                    r.get::<_, String>(2)?,
                    r.get::<_, i64>(3)?,
                ))
            })
            .map_err(&f)?;
        let mut out = Vec::new();
        for row in rows {
            let (node, local_id, tag, stamp_ns) = row.map_err(&f)?;
            let bad = |what: String| CloudError::History {
                path: self.path.clone(),
                detail: format!("wanted crop {node}/{local_id}: {what}"),
            };
            out.push(Wanted {
                node: Id::new(&node).map_err(|e| bad(e.to_string()))?,
                local_id: local_id as u64,
                tag: Tag::new(&tag).map_err(|e| bad(e.to_string()))?,
                stamp_ns: stamp_ns as u64,
            });
        }
        Ok(out)
    }

    /// `w`'s crop taken as `sample` (of `w.node`): it waits for the cloud
    /// and is no longer wanted, both in one transaction.
    pub fn fulfil(&mut self, w: &Wanted, sample: &CloudSample) -> Result<(), CloudError> {
        let f = fail(&self.path);
        let tx = self.conn.transaction().map_err(&f)?;
        tx.execute(
            "INSERT OR IGNORE INTO pending(node, id, tag, stamp_ns, jpeg) VALUES(?1, ?2, ?3, ?4, ?5)",
            params![
                w.node.as_str(),
                sample.id as i64,
                sample.tag.as_str(),
                sample.stamp_ns as i64,
                sample.jpeg
            ],
        )
        .map_err(&f)?;
        Self::delete_wanted(&tx, w).map_err(&f)?;
        tx.commit().map_err(&f)
    }

    /// `w` is no longer wanted (its crop is gone for good).
    pub fn unwant(&mut self, w: &Wanted) -> Result<(), CloudError> {
        Self::delete_wanted(&self.conn, w).map_err(fail(&self.path))
    }

    fn delete_wanted(conn: &Connection, w: &Wanted) -> rusqlite::Result<()> {
        conn.execute(
            "DELETE FROM wanted WHERE node = ?1 AND local_id = ?2 AND tag = ?3",
            params![w.node.as_str(), w.local_id as i64, w.tag.as_str()],
        )
        .map(|_| ())
    }

    /// How many crops are wanted.
    pub fn wanted_len(&self) -> Result<u64, CloudError> {
        self.conn
            .query_row("SELECT COUNT(*) FROM wanted", [], |r| r.get::<_, i64>(0))
            .map(|n| n as u64)
            .map_err(fail(&self.path))
    }

    /// Up to `limit` waiting samples of one node, oldest first, with their
    /// outbox seqs (what [`Outbox::remove`] takes); empty when none wait.
    pub fn oldest(&self, limit: usize) -> Result<Batch, CloudError> {
        let f = fail(&self.path);
        let node: Option<String> = self
            .conn
            .query_row("SELECT node FROM pending ORDER BY seq LIMIT 1", [], |r| {
                r.get(0)
            })
            .map(Some)
            .or_else(|e| match e {
                rusqlite::Error::QueryReturnedNoRows => Ok(None),
                e => Err(e),
            })
            .map_err(&f)?;
        let Some(node) = node else {
            return Ok((None, Vec::new()));
        };
        let mut q = self
            .conn
            .prepare_cached(
                "SELECT seq, id, tag, stamp_ns, jpeg FROM pending WHERE node = ?1 ORDER BY seq LIMIT ?2",
            )
            .map_err(&f)?;
        let rows = q
            .query_map(params![node, limit as i64], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    r.get::<_, i64>(1)?,
                    r.get::<_, String>(2)?,
                    r.get::<_, i64>(3)?,
                    r.get::<_, Vec<u8>>(4)?,
                ))
            })
            .map_err(&f)?;
        let bad = |seq: i64, what: &str| CloudError::History {
            path: self.path.clone(),
            detail: format!("outbox entry {seq}: {what}"),
        };
        let mut out = Vec::new();
        for row in rows {
            let (seq, id, tag, stamp_ns, jpeg) = row.map_err(&f)?;
            out.push((
                seq,
                CloudSample {
                    id: id as u64,
                    tag: Tag::new(&tag).map_err(|e| bad(seq, &e.to_string()))?,
                    stamp_ns: stamp_ns as u64,
                    jpeg,
                },
            ));
        }
        let node = Id::new(&node).map_err(|e| bad(0, &e.to_string()))?;
        Ok((Some(node), out))
    }

    /// Forgets the entries `seqs` (acknowledged by the cloud).
    pub fn remove(&mut self, seqs: &[i64]) -> Result<(), CloudError> {
        let f = fail(&self.path);
        let tx = self.conn.transaction().map_err(&f)?;
        {
            let mut del = tx
                .prepare_cached("DELETE FROM pending WHERE seq = ?1")
                .map_err(&f)?;
            for s in seqs {
                del.execute([s]).map_err(&f)?;
            }
        }
        tx.commit().map_err(&f)
    }

    /// How many samples wait.
    pub fn len(&self) -> Result<u64, CloudError> {
        self.conn
            .query_row("SELECT COUNT(*) FROM pending", [], |r| r.get::<_, i64>(0))
            .map(|n| n as u64)
            .map_err(fail(&self.path))
    }

    /// Whether none waits.
    pub fn is_empty(&self) -> Result<bool, CloudError> {
        Ok(self.len()? == 0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(id: u64, tag: &str) -> CloudSample {
        CloudSample {
            id,
            tag: Tag::new(tag).unwrap(),
            stamp_ns: 10 + id,
            jpeg: vec![0xFF, 0xD8, id as u8, 0xFF, 0xD9],
        }
    }

    #[test]
    fn samples_wait_across_a_reopen_once_each_until_removed() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("outbox.sqlite");
        let desk = Id::new("desk").unwrap();
        let hall = Id::new("hall").unwrap();
        let mut o = Outbox::open(&p).unwrap();
        assert!(o.add(&desk, &sample(1, "box")).unwrap());
        assert!(!o.add(&desk, &sample(1, "box")).unwrap(), "kept once");
        // The cloud keeps one sample per id: so does the outbox (a second
        // label of one crop comes with an id of its own).
        assert!(!o.add(&desk, &sample(1, "carton")).unwrap());
        assert!(o.add(&desk, &sample(4, "carton")).unwrap());
        assert!(o.add(&hall, &sample(2, "cup")).unwrap());
        drop(o);
        let mut o = Outbox::open(&p).unwrap();
        assert_eq!(o.len().unwrap(), 3);
        let (node, batch) = o.oldest(64).unwrap();
        assert_eq!(node, Some(desk.clone()));
        assert_eq!(batch.len(), 2, "one node at a time");
        assert_eq!(batch[0].1, sample(1, "box"));
        o.remove(&batch.iter().map(|(s, _)| *s).collect::<Vec<_>>())
            .unwrap();
        let (node, batch) = o.oldest(64).unwrap();
        assert_eq!((node, batch.len()), (Some(hall), 1));
        o.remove(&[batch[0].0]).unwrap();
        assert!(o.is_empty().unwrap());
        assert_eq!(o.oldest(64).unwrap(), (None, Vec::new()));
    }

    #[test]
    fn a_wanted_crop_survives_a_reopen_once_and_moves_to_the_samples_whole() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("outbox.sqlite");
        let desk = Id::new("desk").unwrap();
        let book = Tag::new("book").unwrap();
        let mut o = Outbox::open(&p).unwrap();
        assert!(o.want(&desk, 7, &book, 100).unwrap());
        assert!(!o.want(&desk, 7, &book, 200).unwrap(), "wanted once");
        assert!(o.want(&desk, 8, &book, 150).unwrap());
        drop(o);
        let mut o = Outbox::open(&p).unwrap();
        let w = o.wanted(10).unwrap();
        assert_eq!(
            w.iter()
                .map(|w| (w.local_id, w.stamp_ns))
                .collect::<Vec<_>>(),
            [(7, 100), (8, 150)]
        );
        o.fulfil(&w[0], &sample(70, "book")).unwrap();
        assert_eq!((o.wanted_len().unwrap(), o.len().unwrap()), (1, 1));
        o.unwant(&w[1]).unwrap();
        assert_eq!((o.wanted_len().unwrap(), o.len().unwrap()), (0, 1));
        assert_eq!(o.oldest(8).unwrap().1[0].1, sample(70, "book"));
    }
}
