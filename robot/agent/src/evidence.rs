//! A found object reported to the store as an `ObjectEvent` with
//! `source: search`, and its evidence (the frame with the bounding box, and
//! the crop) kept in a ring and served on `edge/<agent>/image/<id>` and
//! `edge/<agent>/roo/<id>`.

use homeseek_keyexprs::agents::SearchRequest;
use homeseek_keyexprs::keys::{EdgeEventKey, ImageKey, RooKey, StoreEventKey};
use homeseek_keyexprs::{
    EventKind, Message, ObjectEvent, Roo, Sighting, Source, StoreAck, TagScore,
};
use homeseek_vision::observe::Evidence;
use homeseek_vision::{jpeg_crop, jpeg_with_box, Image};
use homeseek_zenoh::{hlc_now_ns, publish_wait, query_one_wait, reply_error};
use tracing::warn;
use zenoh::query::Query;
use zenoh::Wait;

use crate::node::Shared;
use crate::request::err;

/// Evidence images kept for `image` and `roo` queries (the oldest go first).
pub const EVIDENCE_RING: usize = 32;
/// JPEG quality of evidence.
const JPEG_QUALITY: u8 = 85;
/// How long a find waits for the store's acknowledgement.
const STORE_ACK_WAIT: std::time::Duration = std::time::Duration::from_secs(5);

/// One found object's evidence, kept for `image` and `roo` queries.
pub(crate) struct Stored {
    local_id: u64,
    image_jpeg: Vec<u8>,
    crop_jpeg: Vec<u8>,
}

impl Shared {
    /// Reports a found object to the store and keeps its evidence.
    pub(crate) fn report(&self, req: &SearchRequest, ev: &Evidence) -> Option<Sighting> {
        let stamp_ns = hlc_now_ns(&self.session);
        let local_id = stamp_ns;
        let image = Image {
            width: ev.frame.width,
            height: ev.frame.height,
            rgb: &ev.frame.rgb,
        };
        let b = ev.detection.bbox;
        let (image_jpeg, crop_jpeg) = match (
            jpeg_with_box(image, Some(b), JPEG_QUALITY),
            jpeg_crop(image, b, JPEG_QUALITY),
        ) {
            (Ok(i), Ok(c)) => (i, c),
            (Err(e), _) | (_, Err(e)) => {
                warn!("evidence JPEG: {e}");
                return None;
            }
        };
        {
            let mut ring = self.evidence.lock().unwrap_or_else(|p| p.into_inner());
            ring.push_back(Stored {
                local_id,
                image_jpeg,
                crop_jpeg,
            });
            while ring.len() > EVIDENCE_RING {
                ring.pop_front();
            }
        }
        let event = ObjectEvent {
            node: self.cfg.agent.clone(),
            local_id,
            kind: EventKind::Placed,
            stamp_ns,
            tags: vec![TagScore {
                tag: req.tag.clone(),
                score: ev.detection.score,
            }],
            roo: Roo {
                x: b.x,
                y: b.y,
                w: b.w.max(1),
                h: b.h.max(1),
            },
            position_m: Some(ev.position_m),
            source: Source::Search,
            placed_local_id: None,
        };
        // Sent by get, so that the find is announced only once the store
        // holds it (the next request for the tag is answered from Tier 1);
        // with no store to answer, published for whoever records it.
        let acked = StoreEventKey::new(self.cfg.home.clone(), self.cfg.agent.clone()).to_string();
        match query_one_wait::<StoreAck>(
            &self.session,
            &acked,
            Some(event.encode()),
            STORE_ACK_WAIT,
        ) {
            Ok(ack) if ack.local_ids.contains(&local_id) => {
                return Some(Sighting {
                    node: self.cfg.agent.clone(),
                    local_id,
                })
            }
            Ok(ack) => warn!(
                "the store acknowledged {:?}, not the find {local_id}: publishing it",
                ack.local_ids
            ),
            Err(e) => warn!("the store did not take the find ({e}): publishing it"),
        }
        let key = EdgeEventKey::new(self.cfg.home.clone(), self.cfg.agent.clone()).to_string();
        match publish_wait(&self.session, &key, &event) {
            Ok(()) => Some(Sighting {
                node: self.cfg.agent.clone(),
                local_id,
            }),
            Err(e) => {
                warn!("reporting the sighting: {e}");
                None
            }
        }
    }

    pub(crate) fn on_evidence(&self, q: &Query) {
        let key = q.key_expr().as_str().to_owned();
        let (local_id, crop) = if let Ok(k) = ImageKey::parse(&key) {
            (k.local_id, false)
        } else if let Ok(k) = RooKey::parse(&key) {
            (k.local_id, true)
        } else {
            let _ = reply_error(
                q,
                &err(
                    "bad_key",
                    None,
                    format!("`{key}`: ask for edge/<agent>/image/<local_id> or roo/<local_id>"),
                ),
            );
            return;
        };
        let ring = self.evidence.lock().unwrap_or_else(|p| p.into_inner());
        match ring.iter().find(|s| s.local_id == local_id) {
            Some(s) => {
                let bytes = if crop { &s.crop_jpeg } else { &s.image_jpeg };
                let _ = q
                    .reply(q.key_expr().clone(), bytes.clone())
                    .encoding(zenoh::bytes::Encoding::IMAGE_JPEG)
                    .wait();
            }
            None => {
                let _ = reply_error(
                    q,
                    &err(
                        "unknown_event",
                        None,
                        format!(
                            "{} keeps no evidence {local_id} (it keeps the last {EVIDENCE_RING})",
                            self.cfg.agent
                        ),
                    ),
                );
            }
        }
    }
}
