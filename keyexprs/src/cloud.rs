//! The wire messages of the cloud tier's services (`homeseek/<home>/cloud/…`):
//! a crop sent for recognition and the answer, and labelled samples sent up
//! for the cloud's history of the home, with their acknowledgement.
//!
//! What crosses to the cloud is a crop, never a scene: a [`CloudCrop`]
//! carries its sighting's region, and its JPEG may be no larger than that
//! region plus a node's margin ([`crate::wire::MAX_CROP_MARGIN_PX`]); the
//! sender checks it before it sends, the recogniser again when it decodes.

use serde::{Deserialize, Serialize};

use crate::codec::{self, bad, messages, Checks, Wire};
use crate::error::WireError;
use crate::ids::{Id, Tag};
use crate::wire::Roo;

messages!(CloudCrop, CloudAnswer, CloudSamples, CloudSamplesAck);

/// Most bytes of one crop's JPEG (a payload is at most 64 KiB in all).
pub const MAX_CROP_JPEG_BYTES: usize = 60 * 1024;
/// Most samples of one [`CloudSamples`] (their JPEGs share the payload's 64 KiB).
pub const MAX_SAMPLES_PER_UPLOAD: usize = 64;

fn jpeg(field: &str, b: &[u8]) -> Result<(), WireError> {
    if b.is_empty() {
        return Err(bad(field, "is empty"));
    }
    codec::at_most(field, b.len(), MAX_CROP_JPEG_BYTES)?;
    if !b.starts_with(&[0xFF, 0xD8]) {
        return Err(bad(field, "is not a JPEG (no start-of-image marker)"));
    }
    Ok(())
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
        jpeg("jpeg", &self.jpeg)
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
            jpeg(&format!("samples[{i}].jpeg"), &s.jpeg)?;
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::codec::Message;
    use crate::error::DecodeCtx;

    const JPEG: &[u8] = &[0xFF, 0xD8, 0xFF, 0xE0, 0, 0, 0xFF, 0xD9];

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
            jpeg: JPEG.to_vec(),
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
    fn samples_need_distinct_ids_jpegs_and_past_stamps() {
        let s = |i: u64| CloudSample {
            id: i,
            tag: Tag::new("book").unwrap(),
            stamp_ns: 1_000,
            jpeg: JPEG.to_vec(),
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
    }
}
