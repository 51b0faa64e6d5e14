//! JPEG as it crosses the home's boundary: what a crop's bytes are reduced
//! to before they leave (its image alone), and its frame size read from
//! its header without decoding, for the gateway that passes crops on and
//! the cloud that decodes them.

use crate::wire::{Roo, MAX_CROP_MARGIN_PX};

/// A JPEG reduced to its image: the start marker, the segments that make the
/// picture (JFIF, tables, frame and scan headers, the scans), the end
/// marker, and nothing else: no APP1–APP15 segment (EXIF and its thumbnail,
/// ICC, vendor data), no comment, nothing after the end. With the frame's
/// width × height, read from its header (no decoding). `None` when the bytes
/// are not such a JPEG (no frame header before the scan, a second frame
/// header, no end marker). What the scans carry is not checked here: a
/// sender that must be sure only pixels leave decodes and re-encodes.
pub fn jpeg_image(bytes: &[u8]) -> Option<(Vec<u8>, u32, u32)> {
    if !bytes.starts_with(&[0xFF, 0xD8]) {
        return None;
    }
    let mut out = Vec::with_capacity(bytes.len());
    out.extend_from_slice(&[0xFF, 0xD8]);
    let mut size = None;
    let mut at = 2;
    while at + 1 < bytes.len() {
        if bytes[at] != 0xFF {
            return None;
        }
        let marker = bytes[at + 1];
        match marker {
            // Fill byte.
            0xFF => at += 1,
            // End of image: everything after it is dropped.
            0xD9 => {
                out.extend_from_slice(&[0xFF, 0xD9]);
                let (w, h) = size?;
                return Some((out, w, h));
            }
            // Markers without a length.
            0x01 | 0xD0..=0xD7 => {
                out.extend_from_slice(&bytes[at..at + 2]);
                at += 2;
            }
            _ => {
                let len = u16::from_be_bytes([*bytes.get(at + 2)?, *bytes.get(at + 3)?]) as usize;
                if len < 2 {
                    return None;
                }
                let segment = bytes.get(at..at + 2 + len)?;
                // Start of frame (baseline, progressive, …; not DHT, JPG, DAC).
                if (0xC0..=0xCF).contains(&marker) && ![0xC4, 0xC8, 0xCC].contains(&marker) {
                    // One frame only: a second would say another size.
                    if size.is_some() {
                        return None;
                    }
                    let f = segment.get(4..9)?;
                    let h = u16::from_be_bytes([f[1], f[2]]) as u32;
                    let w = u16::from_be_bytes([f[3], f[4]]) as u32;
                    size = Some((w, h));
                }
                // A scan needs its frame header first.
                if marker == 0xDA && size.is_none() {
                    return None;
                }
                let dropped = (0xE1..=0xEF).contains(&marker) || marker == 0xFE;
                if !dropped {
                    out.extend_from_slice(segment);
                }
                at += 2 + len;
                if marker == 0xDA {
                    // The entropy-coded data: up to the next marker that is
                    // neither a stuffed 0xFF00 nor a restart.
                    let start = at;
                    while at + 1 < bytes.len()
                        && !(bytes[at] == 0xFF
                            && bytes[at + 1] != 0x00
                            && !(0xD0..=0xD7).contains(&bytes[at + 1]))
                    {
                        at += 1;
                    }
                    out.extend_from_slice(&bytes[start..at]);
                }
            }
        }
    }
    None
}

/// Whether a crop of `w` × `h` px may be the crop of a sighting whose
/// region is `roo`: not empty, and no larger than the region plus the
/// node's margin ([`MAX_CROP_MARGIN_PX`]) on each side (a node may scale a
/// crop down, never send more of its image).
pub fn fits_region(w: u32, h: u32, roo: &Roo) -> bool {
    let m = 2 * MAX_CROP_MARGIN_PX;
    w > 0 && h > 0 && w <= roo.w.saturating_add(m) && h <= roo.h.saturating_add(m)
}
