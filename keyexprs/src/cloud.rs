//! The wire messages of the cloud tier's services (`homeseek/<home>/cloud/…`):
//! a crop sent for recognition and the answer, and labelled samples sent up
//! for the cloud's history of the home, with their acknowledgement.
//!
//! What crosses to the cloud is a crop, never a scene: a [`CloudCrop`]
//! carries its sighting's region, and its JPEG may be no larger than that
//! region plus a node's margin ([`crate::wire::MAX_CROP_MARGIN_PX`]); the
//! gateway re-encodes what it sends so, and the recogniser checks it again
//! when it decodes.

use serde::{Deserialize, Serialize};

use crate::codec::{self, bad, messages, Checks, Wire};
use crate::error::WireError;
use crate::ids::{Id, Tag};
use crate::jpeg::{fits_region, jpeg_image};
use crate::wire::Roo;

messages!(
    CloudCrop,
    CloudAnswer,
    CloudSamples,
    CloudSamplesAck,
    CloudModel,
    CloudModelReady,
    CloudRetrain,
    CloudRetrained
);

/// Most bytes of one crop's JPEG (a payload is at most 64 KiB in all).
pub const MAX_CROP_JPEG_BYTES: usize = 60 * 1024;
/// Most samples of one [`CloudSamples`] (their JPEGs share the payload's 64 KiB).
pub const MAX_SAMPLES_PER_UPLOAD: usize = 64;

/// Longest side of a sample's JPEG, px (a crop, or a photo of the object).
pub const MAX_SAMPLE_SIDE_PX: u32 = 1024;

/// The rules of a crop's bytes: 1 B to 60 KiB, a whole JPEG (its frame
/// header read, nothing decoded); its frame's width and height.
fn jpeg(field: &str, b: &[u8]) -> Result<(u32, u32), WireError> {
    if b.is_empty() {
        return Err(bad(field, "is empty"));
    }
    codec::at_most(field, b.len(), MAX_CROP_JPEG_BYTES)?;
    if !b.starts_with(&[0xFF, 0xD8]) {
        return Err(bad(field, "is not a JPEG (no start-of-image marker)"));
    }
    match jpeg_image(b) {
        Some((_, w, h)) if w > 0 && h > 0 => Ok((w, h)),
        _ => Err(bad(
            field,
            "is not a whole JPEG (its frame header or its end is missing or damaged)",
        )),
    }
}

/// The payload of a get on `cloud/recognise/<worker>`: one sighting's crop.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CloudCrop {
    /// The node that saw it.
    pub node: Id,
    /// The node's id of the sighting.
    pub local_id: u64,
    /// The sighting's region in the node's image, px: the crop's frame is
    /// at most this plus the node's margin on each side.
    pub roo: Roo,
    /// The crop (JPEG, start-of-image first, at most 60 KiB).
    #[serde(with = "codec::bytes")]
    pub jpeg: Vec<u8>,
}

impl Wire for CloudCrop {
    fn validate(&mut self, _c: &mut Checks<'_>) -> Result<(), WireError> {
        if self.roo.w == 0 || self.roo.h == 0 {
            return Err(bad("roo", "has zero width or height"));
        }
        let (w, h) = jpeg("jpeg", &self.jpeg)?;
        if !fits_region(w, h, &self.roo) {
            return Err(bad(
                "jpeg",
                format!(
                    "is {w}×{h} px, larger than the region's {}×{} px and a node's margin: a scene, not a crop",
                    self.roo.w, self.roo.h
                ),
            ));
        }
        Ok(())
    }
}

/// The recogniser's reply to a [`CloudCrop`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CloudAnswer {
    /// The worker that answered.
    pub worker: Id,
    /// The tag it is sure of; absent when it is not (too few inliers, or
    /// too small a margin over the runner-up).
    pub tag: Option<Tag>,
    /// Verified SIFT matches (RANSAC inliers) of the best sample.
    pub inliers: u64,
    /// The best count of a sample of any other tag.
    pub runner_up: u64,
    /// Samples the crop was compared with.
    pub compared: u64,
    /// SIFT keypoints found in the crop.
    pub keypoints: u64,
}

impl Wire for CloudAnswer {
    fn validate(&mut self, _c: &mut Checks<'_>) -> Result<(), WireError> {
        if self.tag.is_some() && self.inliers == 0 {
            return Err(bad(
                "inliers",
                "is 0 with a tag; a tag needs verified matches",
            ));
        }
        if self.runner_up > self.inliers && self.tag.is_some() {
            return Err(bad("runner_up", "beats the tag's own inliers"));
        }
        Ok(())
    }
}

/// One labelled sample of a [`CloudSamples`].
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CloudSample {
    /// The sender's id of the sample: with the message's `node`, what
    /// makes a repeated upload a duplicate.
    pub id: u64,
    /// What it shows.
    pub tag: Tag,
    /// When it was taken, UNIX ns.
    pub stamp_ns: u64,
    /// The crop (JPEG).
    #[serde(with = "codec::bytes")]
    pub jpeg: Vec<u8>,
}

/// The payload of a get on `cloud/samples/<node>`: labelled crops for the
/// cloud's history of the home, answered with [`CloudSamplesAck`] once they
/// are durably stored.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CloudSamples {
    /// The node (or tool) they come from; must equal the key's `<node>`.
    pub node: Id,
    /// 1 to 64 samples, distinct ids.
    pub samples: Vec<CloudSample>,
}

/// Bytes a sample adds to a CloudSamples besides its JPEG (its map, keys,
/// id, tag and stamp), at most.
const SAMPLE_OVERHEAD_BYTES: usize = 128;

impl CloudSamples {
    /// `samples` of `node` in uploads that each fit one payload (64 KiB,
    /// 64 samples), in order. A sample too large for any is in one alone,
    /// to be refused by name.
    pub fn batches(node: Id, samples: Vec<CloudSample>) -> Vec<CloudSamples> {
        let budget = crate::error::MAX_PAYLOAD_BYTES - 1024;
        let mut out: Vec<CloudSamples> = Vec::new();
        let mut size = usize::MAX;
        for s in samples {
            let cost = s.jpeg.len() + s.tag.as_str().len() + SAMPLE_OVERHEAD_BYTES;
            let full = out
                .last()
                .is_none_or(|b| b.samples.len() >= MAX_SAMPLES_PER_UPLOAD || size + cost > budget);
            if full {
                out.push(CloudSamples {
                    node: node.clone(),
                    samples: Vec::new(),
                });
                size = 0;
            }
            size += cost;
            if let Some(b) = out.last_mut() {
                b.samples.push(s);
            }
        }
        out
    }
}

impl Wire for CloudSamples {
    fn validate(&mut self, c: &mut Checks<'_>) -> Result<(), WireError> {
        if self.samples.is_empty() {
            return Err(bad("samples", "is empty"));
        }
        codec::at_most("samples", self.samples.len(), MAX_SAMPLES_PER_UPLOAD)?;
        for (i, s) in self.samples.iter().enumerate() {
            if self.samples[..i].iter().any(|o| o.id == s.id) {
                return Err(bad(format!("samples[{i}].id"), format!("repeats {}", s.id)));
            }
            c.stamp(&format!("samples[{i}].stamp_ns"), s.stamp_ns)?;
            let field = format!("samples[{i}].jpeg");
            let (w, h) = jpeg(&field, &s.jpeg)?;
            if w.max(h) > MAX_SAMPLE_SIDE_PX {
                let detail =
                    format!("is {w}×{h} px; a sample is at most {MAX_SAMPLE_SIDE_PX} px a side");
                return Err(bad(field, detail));
            }
        }
        Ok(())
    }
}

/// The cloud's reply to [`CloudSamples`]: every sample is stored (new or
/// already held), so the sender may forget them.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CloudSamplesAck {
    /// The node.
    pub node: Id,
    /// The worker that stored them.
    pub worker: Id,
    /// The ids now held (all the upload's).
    pub ids: Vec<u64>,
    /// Of those, the ones new to the cloud (the others were duplicates).
    pub new: u64,
    /// Samples the cloud holds for the home after this upload.
    pub held: u64,
}

impl Wire for CloudSamplesAck {
    fn validate(&mut self, _c: &mut Checks<'_>) -> Result<(), WireError> {
        codec::at_most("ids", self.ids.len(), MAX_SAMPLES_PER_UPLOAD)?;
        if self.new > self.ids.len() as u64 {
            return Err(bad("new", "exceeds the ids acknowledged"));
        }
        Ok(())
    }
}

/// Most bytes of a [`CloudModel`]'s model file: it travels as a reply
/// (at most [`crate::error::MAX_REPLY_BYTES`]), with room for the message.
pub const MAX_MODEL_BYTES: usize = 15 * 1024 * 1024;
/// Most models one [`CloudRetrained`] lists.
pub const MAX_RETRAINED_MODELS: usize = 256;

/// The reply to a get on `cloud/models/<node>`: a model the cloud trained
/// for the node with Algorithm 2 on the home's whole labelled history. The
/// node checks it (the file's own validation, which names the field at
/// fault), and only then puts it in place of its own.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CloudModel {
    /// The node it is for.
    pub node: Id,
    /// Its version for that node: 1, 2, …, higher is newer; the model file
    /// records it too, and the two must agree.
    pub version: u64,
    /// When it was trained, UNIX ns (the cloud's clock).
    pub trained_ns: u64,
    /// Labelled samples of the history it was trained on.
    pub samples: u64,
    /// The model file (`homeseek-dualcam-model`, CBOR), at most 15 MiB.
    #[serde(with = "codec::bytes")]
    pub model: Vec<u8>,
}

impl Wire for CloudModel {
    fn validate(&mut self, c: &mut Checks<'_>) -> Result<(), WireError> {
        if self.version == 0 {
            return Err(bad("version", "is 0; the cloud's versions start at 1"));
        }
        c.stamp("trained_ns", self.trained_ns)?;
        if self.model.is_empty() {
            return Err(bad("model", "is empty"));
        }
        codec::at_most("model", self.model.len(), MAX_MODEL_BYTES)
    }
}

/// Put on `cloud/model-ready/<node>` when the cloud has a new model for the
/// node: the node gets it from `cloud/models/<node>` if it is newer than
/// its own.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CloudModelReady {
    /// The node.
    pub node: Id,
    /// The new model's version.
    pub version: u64,
    /// Its size, bytes.
    pub bytes: u64,
}

impl Wire for CloudModelReady {
    fn validate(&mut self, _c: &mut Checks<'_>) -> Result<(), WireError> {
        if self.version == 0 {
            return Err(bad("version", "is 0; the cloud's versions start at 1"));
        }
        if self.bytes > MAX_MODEL_BYTES as u64 {
            return Err(bad("bytes", format!("exceeds {MAX_MODEL_BYTES}")));
        }
        Ok(())
    }
}

/// The payload of a get on `cloud/retrain/<worker>`: train the home's
/// models now (every node that has sent samples, or one).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct CloudRetrain {
    /// Only this node's model; absent: every node's.
    #[serde(default)]
    pub node: Option<Id>,
}

impl Wire for CloudRetrain {}

/// One model a retraining made.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RetrainedModel {
    /// The node.
    pub node: Id,
    /// Its new version.
    pub version: u64,
    /// Labelled samples of the history it was trained on.
    pub samples: u64,
    /// Samples the model keeps (a node holds at most so many).
    pub kept: u64,
    /// Clusters (one per object the history knows).
    pub clusters: u64,
    /// Size of the model file, bytes.
    pub bytes: u64,
}

/// The reply to a [`CloudRetrain`]: the models trained, stored and
/// announced.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CloudRetrained {
    /// The worker that trained them.
    pub worker: Id,
    /// One per node, by node.
    pub models: Vec<RetrainedModel>,
}

impl Wire for CloudRetrained {
    fn validate(&mut self, _c: &mut Checks<'_>) -> Result<(), WireError> {
        codec::at_most("models", self.models.len(), MAX_RETRAINED_MODELS)?;
        for (i, m) in self.models.iter().enumerate() {
            if m.version == 0 {
                return Err(bad(format!("models[{i}].version"), "is 0"));
            }
        }
        Ok(())
    }
}

/// Most workers a [`CloudStatus`] names.
pub const MAX_STATUS_WORKERS: usize = 64;
/// Most recent decisions a [`CloudStatus`] carries.
pub const MAX_STATUS_DECISIONS: usize = 16;
/// Longest reason of a decision, bytes.
pub const MAX_REASON_BYTES: usize = 32;
/// Longest text of a decision, bytes.
pub const MAX_DECISION_BYTES: usize = 256;

/// One escalation decision, for people (`homeseek nodes`).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CloudDecision {
    /// When it was made, UNIX ns (the gateway's clock).
    pub stamp_ns: u64,
    /// The sighting's node.
    pub node: Id,
    /// Its id of the sighting.
    pub local_id: u64,
    /// Whether the crop went to the cloud.
    pub remote: bool,
    /// The reason in one word (`pays`, `small_gain`, `unreachable`,
    /// `slow_link`, `energy`, `budget`).
    pub reason: String,
    /// The decision with its numbers, and what came of it.
    pub detail: String,
}

/// What the gateway knows of the cloud (`store/stats`' `cloud`, present
/// when it escalates).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, Default)]
pub struct CloudStatus {
    /// Whether the cloud answers (its last probe or request did, and it has
    /// not missed too often in a row).
    pub reachable: bool,
    /// The smoothed round trip (RFC 6298), whole ms; absent before the first.
    pub rtt_ms: Option<u64>,
    /// The workers alive now, by name (at most 64).
    pub workers: Vec<Id>,
    /// Crops sent since the gateway started.
    pub sent: u64,
    /// Sightings kept local (the node's answer stands) since it started.
    pub kept_local: u64,
    /// Answers that named a tag.
    pub named: u64,
    /// Requests left of the home's budget in its window.
    pub budget_left: u64,
    /// Labelled samples (sightings the person confirmed or labelled)
    /// waiting in the gateway's outbox for the cloud to store them.
    #[serde(default)]
    pub samples_waiting: u64,
    /// The newest decisions, newest first (at most 16).
    pub recent: Vec<CloudDecision>,
}

impl CloudStatus {
    /// The checks of a status whose fields are at `at` (a path prefix).
    pub(crate) fn check(&self, at: &str) -> Result<(), WireError> {
        codec::at_most(
            &format!("{at}workers"),
            self.workers.len(),
            MAX_STATUS_WORKERS,
        )?;
        codec::at_most(
            &format!("{at}recent"),
            self.recent.len(),
            MAX_STATUS_DECISIONS,
        )?;
        for (i, d) in self.recent.iter().enumerate() {
            codec::short(
                &format!("{at}recent[{i}].reason"),
                &d.reason,
                MAX_REASON_BYTES,
            )?;
            codec::short(
                &format!("{at}recent[{i}].detail"),
                &d.detail,
                MAX_DECISION_BYTES,
            )?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::Message;
    use crate::error::DecodeCtx;

    /// The structure of a baseline JPEG of `w` × `h` px (markers, frame
    /// and scan headers, two bytes of scan, the end): what the wire checks
    /// read, nothing a decoder would draw.
    fn jpeg_of(w: u16, h: u16) -> Vec<u8> {
        let mut b = vec![0xFF, 0xD8, 0xFF, 0xC0, 0x00, 0x11, 8];
        b.extend_from_slice(&h.to_be_bytes());
        b.extend_from_slice(&w.to_be_bytes());
        b.extend_from_slice(&[3, 1, 0x22, 0, 2, 0x11, 1, 3, 0x11, 1]);
        b.extend_from_slice(&[0xFF, 0xDA, 0x00, 0x0C, 3, 1, 0, 2, 0x11, 3, 0x11, 0, 63, 0]);
        b.extend_from_slice(&[0x12, 0x34, 0xFF, 0xD9]);
        b
    }

    fn id(s: &str) -> Id {
        Id::new(s).unwrap()
    }

    fn ctx() -> DecodeCtx {
        DecodeCtx { now_ns: None }
    }

    fn crop() -> CloudCrop {
        CloudCrop {
            node: id("desk"),
            local_id: 7,
            roo: Roo {
                x: 10,
                y: 20,
                w: 40,
                h: 30,
            },
            jpeg: jpeg_of(60, 40),
        }
    }

    #[test]
    fn a_crop_and_an_answer_round_trip() {
        let c = crop();
        assert_eq!(CloudCrop::decode(&c.encode(), &ctx()).unwrap().msg, c);
        let a = CloudAnswer {
            worker: id("w1"),
            tag: Some(Tag::new("keys").unwrap()),
            inliers: 30,
            runner_up: 4,
            compared: 150,
            keypoints: 80,
        };
        assert_eq!(CloudAnswer::decode(&a.encode(), &ctx()).unwrap().msg, a);
        let unsure = CloudAnswer { tag: None, ..a };
        assert_eq!(
            CloudAnswer::decode(&unsure.encode(), &ctx()).unwrap().msg,
            unsure
        );
    }

    #[test]
    fn a_crop_that_is_no_jpeg_or_too_large_is_refused_by_field() {
        let mut c = crop();
        c.jpeg = b"GIF89a".to_vec();
        let e = CloudCrop::decode(&c.encode(), &ctx()).unwrap_err();
        assert!(e.to_string().contains("jpeg"), "{e}");
        c.jpeg = Vec::new();
        let e = CloudCrop::decode(&c.encode(), &ctx()).unwrap_err();
        assert!(e.to_string().contains("jpeg"), "{e}");
        c = crop();
        c.roo.w = 0;
        let e = CloudCrop::decode(&c.encode(), &ctx()).unwrap_err();
        assert!(e.to_string().contains("roo"), "{e}");
        c = crop();
        c.jpeg.resize(MAX_CROP_JPEG_BYTES + 1, 0);
        let e = CloudCrop::decode(&c.encode(), &ctx()).unwrap_err();
        assert!(e.to_string().contains("jpeg"), "{e}");
        // A scene sent as a crop: larger than the region and the margin.
        c = crop();
        c.jpeg = jpeg_of(640, 480);
        let e = CloudCrop::decode(&c.encode(), &ctx()).unwrap_err();
        assert!(e.to_string().contains("a scene, not a crop"), "{e}");
        // Up to the margin is a crop (40 + 64 wide, 30 + 64 high).
        c.jpeg = jpeg_of(104, 94);
        assert!(CloudCrop::decode(&c.encode(), &ctx()).is_ok());
        c.jpeg = jpeg_of(105, 94);
        assert!(CloudCrop::decode(&c.encode(), &ctx()).is_err());
        // Cut short: no end marker.
        c.jpeg = jpeg_of(60, 40);
        c.jpeg.truncate(c.jpeg.len() - 2);
        let e = CloudCrop::decode(&c.encode(), &ctx()).unwrap_err();
        assert!(e.to_string().contains("not a whole JPEG"), "{e}");
    }

    #[test]
    fn an_answer_with_a_tag_and_no_inliers_is_refused() {
        let a = CloudAnswer {
            worker: id("w1"),
            tag: Some(Tag::new("keys").unwrap()),
            inliers: 0,
            runner_up: 0,
            compared: 3,
            keypoints: 5,
        };
        let e = CloudAnswer::decode(&a.encode(), &ctx()).unwrap_err();
        assert!(e.to_string().contains("inliers"), "{e}");
    }

    #[test]
    fn batches_fit_a_payload_each_and_keep_the_order() {
        let big = |i: u64| {
            let mut jpeg = jpeg_of(300, 200);
            // Scan bytes (no marker inside): about 20 KB each.
            let end = jpeg.split_off(jpeg.len() - 2);
            jpeg.extend(std::iter::repeat_n(0x11, 20_000));
            jpeg.extend(end);
            CloudSample {
                id: i,
                tag: Tag::new("book").unwrap(),
                stamp_ns: 5,
                jpeg,
            }
        };
        let b = CloudSamples::batches(id("installer"), (0..7).map(big).collect());
        assert_eq!(
            b.iter().map(|u| u.samples.len()).collect::<Vec<_>>(),
            vec![3, 3, 1]
        );
        let ids: Vec<u64> = b
            .iter()
            .flat_map(|u| u.samples.iter().map(|s| s.id))
            .collect();
        assert_eq!(ids, (0..7).collect::<Vec<_>>());
        for u in &b {
            let bytes = u.encode();
            assert!(
                bytes.len() <= crate::error::MAX_PAYLOAD_BYTES,
                "{}",
                bytes.len()
            );
            assert!(CloudSamples::decode(&bytes, &ctx()).is_ok());
        }
        let small = CloudSamples::batches(
            id("installer"),
            (0..100)
                .map(|i| CloudSample {
                    jpeg: jpeg_of(10, 10),
                    ..big(i)
                })
                .collect(),
        );
        assert_eq!(
            small.iter().map(|u| u.samples.len()).collect::<Vec<_>>(),
            vec![64, 36]
        );
        assert!(CloudSamples::batches(id("installer"), Vec::new()).is_empty());
    }

    #[test]
    fn samples_need_distinct_ids_jpegs_and_past_stamps() {
        let s = |i: u64| CloudSample {
            id: i,
            tag: Tag::new("book").unwrap(),
            stamp_ns: 1_000,
            jpeg: jpeg_of(60, 40),
        };
        let up = CloudSamples {
            node: id("installer"),
            samples: vec![s(1), s(2)],
        };
        assert_eq!(CloudSamples::decode(&up.encode(), &ctx()).unwrap().msg, up);
        let twice = CloudSamples {
            samples: vec![s(1), s(1)],
            ..up.clone()
        };
        let e = CloudSamples::decode(&twice.encode(), &ctx()).unwrap_err();
        assert!(e.to_string().contains("samples[1].id"), "{e}");
        let none = CloudSamples {
            samples: Vec::new(),
            ..up.clone()
        };
        assert!(CloudSamples::decode(&none.encode(), &ctx()).is_err());
        let mut future = up.clone();
        future.samples[1].stamp_ns = u64::MAX / 2;
        let e = CloudSamples::decode(
            &future.encode(),
            &DecodeCtx {
                now_ns: Some(2_000),
            },
        )
        .unwrap_err();
        assert!(e.to_string().contains("samples[1].stamp_ns"), "{e}");
        let mut huge = up.clone();
        huge.samples[0].jpeg = jpeg_of(4000, 3000);
        let e = CloudSamples::decode(&huge.encode(), &ctx()).unwrap_err();
        assert!(e.to_string().contains("samples[0].jpeg"), "{e}");
    }

    #[test]
    fn a_model_needs_a_version_bytes_and_a_past_stamp() {
        let m = CloudModel {
            node: id("desk"),
            version: 3,
            trained_ns: 1_000,
            samples: 40,
            model: vec![0xA0],
        };
        let c = DecodeCtx {
            now_ns: Some(2_000),
        };
        assert_eq!(CloudModel::decode_reply(&m.encode(), &c).unwrap().msg, m);
        let zero = CloudModel {
            version: 0,
            ..m.clone()
        };
        let e = CloudModel::decode_reply(&zero.encode(), &c).unwrap_err();
        assert!(e.to_string().contains("version"), "{e}");
        let empty = CloudModel {
            model: Vec::new(),
            ..m.clone()
        };
        let e = CloudModel::decode_reply(&empty.encode(), &c).unwrap_err();
        assert!(e.to_string().contains("model"), "{e}");
        let future = CloudModel {
            trained_ns: u64::MAX / 2,
            ..m.clone()
        };
        let e = CloudModel::decode_reply(&future.encode(), &c).unwrap_err();
        assert!(e.to_string().contains("trained_ns"), "{e}");
        // A model is larger than a put's 64 KiB: it comes as a reply.
        let big = CloudModel {
            model: vec![7; 100_000],
            ..m.clone()
        };
        assert!(CloudModel::decode(&big.encode(), &c).is_err());
        assert!(CloudModel::decode_reply(&big.encode(), &c).is_ok());
        let ready = CloudModelReady {
            node: id("desk"),
            version: 0,
            bytes: 10,
        };
        let e = CloudModelReady::decode(&ready.encode(), &c).unwrap_err();
        assert!(e.to_string().contains("version"), "{e}");
        let r = CloudRetrained {
            worker: id("w1"),
            models: vec![RetrainedModel {
                node: id("desk"),
                version: 0,
                samples: 1,
                kept: 1,
                clusters: 1,
                bytes: 1,
            }],
        };
        let e = CloudRetrained::decode(&r.encode(), &c).unwrap_err();
        assert!(e.to_string().contains("models[0].version"), "{e}");
        let all = CloudRetrain::default();
        assert_eq!(CloudRetrain::decode(&all.encode(), &c).unwrap().msg, all);
    }
}
