//! LLRP 1.0.1 messages and parameters, the subset a search agent needs:
//! connect (READER_EVENT_NOTIFICATION), DELETE/ADD/ENABLE/START_ROSPEC and
//! their responses, RO_ACCESS_REPORT with tag reports, KEEPALIVE, and
//! CLOSE_CONNECTION. Pure: bytes in, values out.
//!
//! A message is `Rsvd(3) Ver(3) Type(10)`, `Length u32` (whole message),
//! `ID u32`, then parameters: TLV (`Rsvd(6) Type(10)`, `Length u16`) or TV
//! (`1 Type(7)` and a value of fixed size).

use thiserror::Error;

/// LLRP version 1.
pub const VERSION: u16 = 1;
/// The reader's well-known TCP port.
pub const PORT: u16 = 5084;
/// Largest message accepted.
pub const MAX_MESSAGE: usize = 1 << 20;

/// Message types.
pub mod msg {
    #![allow(missing_docs)]
    pub const CLOSE_CONNECTION_RESPONSE: u16 = 4;
    pub const CLOSE_CONNECTION: u16 = 14;
    pub const ADD_ROSPEC: u16 = 20;
    pub const DELETE_ROSPEC: u16 = 21;
    pub const START_ROSPEC: u16 = 22;
    pub const STOP_ROSPEC: u16 = 23;
    pub const ENABLE_ROSPEC: u16 = 24;
    pub const ADD_ROSPEC_RESPONSE: u16 = 30;
    pub const DELETE_ROSPEC_RESPONSE: u16 = 31;
    pub const START_ROSPEC_RESPONSE: u16 = 32;
    pub const STOP_ROSPEC_RESPONSE: u16 = 33;
    pub const ENABLE_ROSPEC_RESPONSE: u16 = 34;
    pub const RO_ACCESS_REPORT: u16 = 61;
    pub const KEEPALIVE: u16 = 62;
    pub const READER_EVENT_NOTIFICATION: u16 = 63;
    pub const KEEPALIVE_ACK: u16 = 72;
    pub const ERROR_MESSAGE: u16 = 100;
}

/// Parameter types.
pub mod param {
    #![allow(missing_docs)]
    // TV
    pub const ANTENNA_ID: u16 = 1;
    pub const FIRST_SEEN_UTC: u16 = 2;
    pub const PEAK_RSSI: u16 = 6;
    pub const EPC_96: u16 = 13;
    // TLV
    pub const UTC_TIMESTAMP: u16 = 128;
    pub const ROSPEC: u16 = 177;
    pub const RO_BOUNDARY_SPEC: u16 = 178;
    pub const ROSPEC_START_TRIGGER: u16 = 179;
    pub const ROSPEC_STOP_TRIGGER: u16 = 182;
    pub const AI_SPEC: u16 = 183;
    pub const AI_SPEC_STOP_TRIGGER: u16 = 184;
    pub const INVENTORY_PARAMETER_SPEC: u16 = 186;
    pub const RO_REPORT_SPEC: u16 = 237;
    pub const TAG_REPORT_CONTENT_SELECTOR: u16 = 238;
    pub const TAG_REPORT_DATA: u16 = 240;
    pub const EPC_DATA: u16 = 241;
    pub const READER_EVENT_NOTIFICATION_DATA: u16 = 246;
    pub const CONNECTION_ATTEMPT_EVENT: u16 = 256;
    pub const LLRP_STATUS: u16 = 287;
}

/// Size of a TV parameter's value, by type.
fn tv_len(t: u16) -> Option<usize> {
    match t {
        param::ANTENNA_ID => Some(2),
        param::FIRST_SEEN_UTC => Some(8),
        3..=5 => Some(8), // first/last seen uptime, last seen UTC
        param::PEAK_RSSI => Some(1),
        7 => Some(2),  // ChannelIndex
        8 => Some(2),  // TagSeenCount
        9 => Some(4),  // ROSpecID
        10 => Some(2), // InventoryParameterSpecID
        11 => Some(2), // C1G2 CRC
        12 => Some(2), // C1G2 PC
        param::EPC_96 => Some(12),
        14 => Some(2), // SpecIndex
        15 => Some(2), // ClientRequestOpSpecResult
        16 => Some(4), // AccessSpecID
        _ => None,
    }
}

/// A refused LLRP message.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum LlrpError {
    /// Too short, a bad length, or a parameter running past its parent.
    #[error("malformed LLRP {what}: {detail}")]
    Malformed {
        /// What was being read.
        what: &'static str,
        /// What was wrong.
        detail: String,
    },
    /// The reader refused a request.
    #[error("reader refused {request}: status {code} ({description})")]
    Status {
        /// The request.
        request: &'static str,
        /// LLRP status code.
        code: u16,
        /// Its description.
        description: String,
    },
}

fn bad(what: &'static str, detail: impl Into<String>) -> LlrpError {
    LlrpError::Malformed {
        what,
        detail: detail.into(),
    }
}

/// A message.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Message {
    /// Type.
    pub kind: u16,
    /// ID (responses echo the request's).
    pub id: u32,
    /// The parameters' bytes.
    pub body: Vec<u8>,
}

impl Message {
    /// Encodes with the header.
    pub fn encode(&self) -> Vec<u8> {
        let mut v = Vec::with_capacity(10 + self.body.len());
        v.extend(((VERSION << 10) | (self.kind & 0x3FF)).to_be_bytes());
        v.extend(((10 + self.body.len()) as u32).to_be_bytes());
        v.extend(self.id.to_be_bytes());
        v.extend(&self.body);
        v
    }

    /// Reads the header: (type, total length, id). `Err` when it cannot be a
    /// message.
    pub fn header(h: &[u8; 10]) -> Result<(u16, usize, u32), LlrpError> {
        let tv = u16::from_be_bytes([h[0], h[1]]);
        if (tv >> 10) & 0x7 != VERSION {
            return Err(bad(
                "header",
                format!("version {} (expected {VERSION})", (tv >> 10) & 0x7),
            ));
        }
        let len = u32::from_be_bytes([h[2], h[3], h[4], h[5]]) as usize;
        if !(10..=MAX_MESSAGE).contains(&len) {
            return Err(bad("header", format!("length {len}")));
        }
        Ok((
            tv & 0x3FF,
            len,
            u32::from_be_bytes([h[6], h[7], h[8], h[9]]),
        ))
    }
}

/// A parameter, TLV or TV.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Param {
    /// Type.
    pub kind: u16,
    /// Value bytes (for a TLV, its fields and sub-parameters).
    pub value: Vec<u8>,
}

/// Encodes a TLV parameter.
pub fn tlv(kind: u16, value: &[u8]) -> Vec<u8> {
    let mut v = Vec::with_capacity(4 + value.len());
    v.extend((kind & 0x3FF).to_be_bytes());
    v.extend(((4 + value.len()) as u16).to_be_bytes());
    v.extend(value);
    v
}

/// Encodes a TV parameter.
pub fn tv(kind: u16, value: &[u8]) -> Vec<u8> {
    let mut v = vec![0x80 | (kind as u8 & 0x7F)];
    v.extend(value);
    v
}

/// Splits a sequence of parameters.
pub fn params(mut b: &[u8]) -> Result<Vec<Param>, LlrpError> {
    let mut out = Vec::new();
    while !b.is_empty() {
        if b[0] & 0x80 != 0 {
            let kind = u16::from(b[0] & 0x7F);
            let n =
                tv_len(kind).ok_or_else(|| bad("TV parameter", format!("unknown type {kind}")))?;
            if b.len() < 1 + n {
                return Err(bad("TV parameter", format!("type {kind} truncated")));
            }
            out.push(Param {
                kind,
                value: b[1..1 + n].to_vec(),
            });
            b = &b[1 + n..];
        } else {
            if b.len() < 4 {
                return Err(bad("TLV parameter", "truncated header"));
            }
            let kind = u16::from_be_bytes([b[0], b[1]]) & 0x3FF;
            let len = usize::from(u16::from_be_bytes([b[2], b[3]]));
            if len < 4 || len > b.len() {
                return Err(bad(
                    "TLV parameter",
                    format!("type {kind} length {len} with {} bytes left", b.len()),
                ));
            }
            out.push(Param {
                kind,
                value: b[4..len].to_vec(),
            });
            b = &b[len..];
        }
    }
    Ok(out)
}

/// LLRPStatus: (code, description) of a response body.
pub fn status(body: &[u8]) -> Result<(u16, String), LlrpError> {
    let p = params(body)?
        .into_iter()
        .find(|p| p.kind == param::LLRP_STATUS)
        .ok_or_else(|| bad("response", "no LLRPStatus"))?;
    if p.value.len() < 4 {
        return Err(bad("LLRPStatus", "truncated"));
    }
    let code = u16::from_be_bytes([p.value[0], p.value[1]]);
    let n = usize::from(u16::from_be_bytes([p.value[2], p.value[3]]));
    let text = p
        .value
        .get(4..4 + n)
        .ok_or_else(|| bad("LLRPStatus", "description runs past the parameter"))?;
    Ok((code, String::from_utf8_lossy(text).into_owned()))
}

/// Encodes an LLRPStatus parameter.
pub fn status_param(code: u16, description: &str) -> Vec<u8> {
    let mut v = code.to_be_bytes().to_vec();
    v.extend((description.len() as u16).to_be_bytes());
    v.extend(description.as_bytes());
    tlv(param::LLRP_STATUS, &v)
}

/// The ROSpec a search agent uses: start and stop on command, every
/// antenna (ID 0), EPC Class-1 Gen-2, a report at the end of each inventory
/// round (every `round_ms`), with antenna, RSSI and first-seen time.
pub fn rospec(id: u32, round_ms: u32) -> Vec<u8> {
    let start = tlv(param::ROSPEC_START_TRIGGER, &[0]); // null: START_ROSPEC starts it
    let mut stop = vec![0u8]; // null: STOP_ROSPEC stops it
    stop.extend(0u32.to_be_bytes());
    let boundary = [start, tlv(param::ROSPEC_STOP_TRIGGER, &stop)].concat();
    let mut ai_stop = vec![1u8]; // duration
    ai_stop.extend(round_ms.to_be_bytes());
    let mut inv = 1u16.to_be_bytes().to_vec();
    inv.push(1); // EPCGlobal Class1 Gen2
    let mut ai = 1u16.to_be_bytes().to_vec(); // one antenna ID ...
    ai.extend(0u16.to_be_bytes()); // ... 0: all antennas
    ai.extend(tlv(param::AI_SPEC_STOP_TRIGGER, &ai_stop));
    ai.extend(tlv(param::INVENTORY_PARAMETER_SPEC, &inv));
    // ROReportTrigger 1: upon N tags or the end of the AISpec (N = 0: the
    // end of each round). Content selector: EnableAntennaID (bit 12),
    // EnablePeakRSSI (bit 10), EnableFirstSeenTimestamp (bit 9).
    let mut report = vec![1u8];
    report.extend(0u16.to_be_bytes());
    let selector: u16 = (1 << 12) | (1 << 10) | (1 << 9);
    report.extend(tlv(
        param::TAG_REPORT_CONTENT_SELECTOR,
        &selector.to_be_bytes(),
    ));
    let mut spec = id.to_be_bytes().to_vec();
    spec.push(0); // priority
    spec.push(0); // current state: disabled
    spec.extend(tlv(param::RO_BOUNDARY_SPEC, &boundary));
    spec.extend(tlv(param::AI_SPEC, &ai));
    spec.extend(tlv(param::RO_REPORT_SPEC, &report));
    tlv(param::ROSPEC, &spec)
}

/// One tag read from an RO_ACCESS_REPORT.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TagRead {
    /// The EPC.
    pub epc: Vec<u8>,
    /// Antenna that saw it.
    pub antenna: Option<u16>,
    /// Peak RSSI, dBm.
    pub rssi_dbm: Option<i8>,
    /// First seen, UNIX µs.
    pub first_seen_us: Option<u64>,
}

/// Encodes a TagReportData parameter.
pub fn tag_report(t: &TagRead) -> Vec<u8> {
    let mut v = if t.epc.len() == 12 {
        tv(param::EPC_96, &t.epc)
    } else {
        let mut e = ((t.epc.len() * 8) as u16).to_be_bytes().to_vec();
        e.extend(&t.epc);
        tlv(param::EPC_DATA, &e)
    };
    if let Some(a) = t.antenna {
        v.extend(tv(param::ANTENNA_ID, &a.to_be_bytes()));
    }
    if let Some(r) = t.rssi_dbm {
        v.extend(tv(param::PEAK_RSSI, &r.to_be_bytes()));
    }
    if let Some(s) = t.first_seen_us {
        v.extend(tv(param::FIRST_SEEN_UTC, &s.to_be_bytes()));
    }
    tlv(param::TAG_REPORT_DATA, &v)
}

/// Reads the tags of an RO_ACCESS_REPORT body.
pub fn tag_reads(body: &[u8]) -> Result<Vec<TagRead>, LlrpError> {
    let mut out = Vec::new();
    for p in params(body)?
        .into_iter()
        .filter(|p| p.kind == param::TAG_REPORT_DATA)
    {
        let mut t = TagRead {
            epc: Vec::new(),
            antenna: None,
            rssi_dbm: None,
            first_seen_us: None,
        };
        for f in params(&p.value)? {
            match f.kind {
                param::EPC_96 => t.epc = f.value,
                param::EPC_DATA => {
                    if f.value.len() < 2 {
                        return Err(bad("EPCData", "truncated"));
                    }
                    let bits = usize::from(u16::from_be_bytes([f.value[0], f.value[1]]));
                    let bytes = bits.div_ceil(8);
                    t.epc = f
                        .value
                        .get(2..2 + bytes)
                        .ok_or_else(|| bad("EPCData", "EPC runs past the parameter"))?
                        .to_vec();
                }
                param::ANTENNA_ID => t.antenna = Some(u16::from_be_bytes([f.value[0], f.value[1]])),
                param::PEAK_RSSI => t.rssi_dbm = Some(f.value[0] as i8),
                param::FIRST_SEEN_UTC => {
                    let mut b = [0u8; 8];
                    b.copy_from_slice(&f.value);
                    t.first_seen_us = Some(u64::from_be_bytes(b));
                }
                _ => {}
            }
        }
        if t.epc.is_empty() {
            return Err(bad("TagReportData", "no EPC"));
        }
        out.push(t);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn headers_and_parameters_round_trip() {
        let m = Message {
            kind: msg::ADD_ROSPEC,
            id: 7,
            body: rospec(1, 200),
        };
        let b = m.encode();
        assert_eq!(&b[..2], &[0x04, 0x14], "version 1, type 20");
        let mut h = [0u8; 10];
        h.copy_from_slice(&b[..10]);
        assert_eq!(Message::header(&h).unwrap(), (msg::ADD_ROSPEC, b.len(), 7));
        let ps = params(&m.body).unwrap();
        assert_eq!(ps[0].kind, param::ROSPEC);
        let t = TagRead {
            epc: vec![0xE2; 12],
            antenna: Some(1),
            rssi_dbm: Some(-55),
            first_seen_us: Some(123),
        };
        let short = TagRead {
            epc: vec![0x30, 0x08],
            antenna: None,
            rssi_dbm: None,
            first_seen_us: None,
        };
        let body = [tag_report(&t), tag_report(&short)].concat();
        assert_eq!(tag_reads(&body).unwrap(), vec![t, short]);
        assert_eq!(status(&status_param(0, "ok")).unwrap(), (0, "ok".into()));
    }

    #[test]
    fn malformed_input_is_refused_not_panicking() {
        assert!(
            params(&[0x00, 0xF0, 0x00, 0x40]).is_err(),
            "length past the end"
        );
        assert!(params(&[0x8D, 1, 2]).is_err(), "truncated EPC-96");
        assert!(params(&[0xFF]).is_err(), "unknown TV type");
        assert!(
            Message::header(&[0x1C, 0x14, 0, 0, 0, 2, 0, 0, 0, 0]).is_err(),
            "wrong version"
        );
        assert!(status(&[]).is_err());
        for n in 0..64u8 {
            let junk: Vec<u8> = (0..n).map(|i| i.wrapping_mul(37).wrapping_add(n)).collect();
            let _ = params(&junk);
            let _ = tag_reads(&junk);
            let _ = status(&junk);
        }
    }
}
