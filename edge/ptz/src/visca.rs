//! The VISCA protocol: command and inquiry packets, replies, and the
//! EVI-D100's parameter ranges, after Sony's EVI-D100/D100P Technical
//! Manual (command list): pan FA60h (−100°) … 05A0h (+100°), tilt FE98h
//! (−25°) … 0168h (+25°), zoom 0000h (wide) … 4000h (tele), pan speed
//! 01h…18h, tilt speed 01h…14h. Pure: no I/O.

use thiserror::Error;

/// A refused VISCA packet or parameter.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum ViscaError {
    /// A parameter outside the head's range.
    #[error("{field} = {value}: outside {min} .. {max}")]
    Range {
        /// The parameter.
        field: &'static str,
        /// What was asked.
        value: String,
        /// Lowest allowed.
        min: String,
        /// Highest allowed.
        max: String,
    },
    /// A reply that is not VISCA.
    #[error("malformed VISCA reply {0:02x?}")]
    Malformed(Vec<u8>),
    /// The camera answered with an error.
    #[error("camera error {code:#04x} ({meaning}) on socket {socket}")]
    Camera {
        /// Error code (02 syntax, 03 buffer full, 04 cancelled, 05 no socket, 41 not executable).
        code: u8,
        /// Its meaning.
        meaning: &'static str,
        /// The command socket.
        socket: u8,
    },
}

/// Camera address 1 (the only one over IP).
pub const ADDRESS: u8 = 1;

/// EVI-D100 pan limit, degrees either side.
pub const PAN_LIMIT_DEG: f64 = 100.0;
/// EVI-D100 tilt limit, degrees either side.
pub const TILT_LIMIT_DEG: f64 = 25.0;
/// Position counts per degree (05A0h = 1440 for 100°; 0168h = 360 for 25°).
pub const COUNTS_PER_DEG: f64 = 14.4;
/// Widest zoom position.
pub const ZOOM_WIDE: u16 = 0x0000;
/// Tightest (optical) zoom position.
pub const ZOOM_TELE: u16 = 0x4000;
/// Pan speeds 01h..18h and their degrees per second.
pub const PAN_SPEEDS_DEG_S: [f64; 24] = [
    2.0, 2.4, 3.0, 3.7, 4.7, 6.1, 7.4, 9.1, 11.0, 14.0, 18.0, 22.0, 27.0, 34.0, 42.0, 52.0, 65.0,
    81.0, 100.0, 125.0, 155.0, 190.0, 240.0, 300.0,
];
/// Tilt speeds 01h..14h and their degrees per second.
pub const TILT_SPEEDS_DEG_S: [f64; 20] = [
    2.0, 2.4, 3.0, 3.7, 4.7, 6.1, 7.4, 9.1, 11.0, 14.0, 18.0, 22.0, 27.0, 34.0, 42.0, 52.0, 65.0,
    81.0, 100.0, 125.0,
];

fn range<T: std::fmt::Display + PartialOrd>(
    field: &'static str,
    v: T,
    min: T,
    max: T,
) -> Result<T, ViscaError> {
    // Written so that NaN is refused too.
    if !(v >= min && v <= max) {
        return Err(ViscaError::Range {
            field,
            value: v.to_string(),
            min: min.to_string(),
            max: max.to_string(),
        });
    }
    Ok(v)
}

/// Degrees to pan counts.
pub fn pan_counts(deg: f64) -> Result<i16, ViscaError> {
    let deg = range("pan_deg", deg, -PAN_LIMIT_DEG, PAN_LIMIT_DEG)?;
    Ok((deg * COUNTS_PER_DEG).round() as i16)
}
/// Degrees to tilt counts.
pub fn tilt_counts(deg: f64) -> Result<i16, ViscaError> {
    let deg = range("tilt_deg", deg, -TILT_LIMIT_DEG, TILT_LIMIT_DEG)?;
    Ok((deg * COUNTS_PER_DEG).round() as i16)
}
/// Counts to degrees.
pub fn counts_deg(c: i16) -> f64 {
    f64::from(c) / COUNTS_PER_DEG
}
/// The slowest speed code at or above `deg_s` (or the fastest).
pub fn speed_code(table: &[f64], deg_s: f64) -> u8 {
    let i = table
        .iter()
        .position(|s| *s >= deg_s)
        .unwrap_or(table.len() - 1);
    (i + 1) as u8
}

fn nibbles(v: u16) -> [u8; 4] {
    [
        ((v >> 12) & 0xF) as u8,
        ((v >> 8) & 0xF) as u8,
        ((v >> 4) & 0xF) as u8,
        (v & 0xF) as u8,
    ]
}

fn from_nibbles(b: &[u8]) -> Option<u16> {
    if b.len() != 4 || b.iter().any(|x| *x > 0x0F) {
        return None;
    }
    Some(b.iter().fold(0u16, |acc, x| (acc << 4) | u16::from(*x)))
}

/// A VISCA command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Command {
    /// `8x 01 06 02 VV WW 0Y0Y0Y0Y 0Z0Z0Z0Z FF`
    PanTiltAbsolute {
        /// Speed code 01h..18h.
        pan_speed: u8,
        /// Speed code 01h..14h.
        tilt_speed: u8,
        /// Pan counts.
        pan: i16,
        /// Tilt counts.
        tilt: i16,
    },
    /// `8x 01 06 04 FF`
    PanTiltHome,
    /// `8x 01 04 47 0p0q0r0s FF`
    ZoomDirect {
        /// Position 0000h..4000h.
        position: u16,
    },
}

impl Command {
    /// The packet for camera `address`.
    pub fn encode(&self, address: u8) -> Result<Vec<u8>, ViscaError> {
        let head = 0x80 | (address & 0x07);
        Ok(match *self {
            Command::PanTiltAbsolute {
                pan_speed,
                tilt_speed,
                pan,
                tilt,
            } => {
                range("pan_speed", pan_speed, 0x01, 0x18)?;
                range("tilt_speed", tilt_speed, 0x01, 0x14)?;
                range("pan", pan, -0x05A0, 0x05A0)?;
                range("tilt", tilt, -0x0168, 0x0168)?;
                let mut p = vec![head, 0x01, 0x06, 0x02, pan_speed, tilt_speed];
                p.extend(nibbles(pan as u16));
                p.extend(nibbles(tilt as u16));
                p.push(0xFF);
                p
            }
            Command::PanTiltHome => vec![head, 0x01, 0x06, 0x04, 0xFF],
            Command::ZoomDirect { position } => {
                range("zoom", position, ZOOM_WIDE, ZOOM_TELE)?;
                let mut p = vec![head, 0x01, 0x04, 0x47];
                p.extend(nibbles(position));
                p.push(0xFF);
                p
            }
        })
    }
}

/// A VISCA inquiry.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Inquiry {
    /// `8x 09 06 12 FF` → `y0 50 0w0w0w0w 0z0z0z0z FF`
    PanTiltPosition,
    /// `8x 09 04 47 FF` → `y0 50 0p0q0r0s FF`
    ZoomPosition,
}

impl Inquiry {
    /// The packet for camera `address`.
    pub fn encode(&self, address: u8) -> Vec<u8> {
        let head = 0x80 | (address & 0x07);
        match self {
            Inquiry::PanTiltPosition => vec![head, 0x09, 0x06, 0x12, 0xFF],
            Inquiry::ZoomPosition => vec![head, 0x09, 0x04, 0x47, 0xFF],
        }
    }
}

/// A reply from the camera.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Reply {
    /// `z0 4y FF`: accepted into socket y.
    Ack(u8),
    /// `z0 5y FF` (or with data, `z0 50 … FF` for inquiries).
    Completion {
        /// Socket.
        socket: u8,
        /// Inquiry data between the header and FF.
        data: Vec<u8>,
    },
    /// `z0 6y pp FF`
    Error {
        /// Socket.
        socket: u8,
        /// Code.
        code: u8,
    },
}

/// What a VISCA error code means.
pub fn error_meaning(code: u8) -> &'static str {
    match code {
        0x01 => "message length error",
        0x02 => "syntax error",
        0x03 => "command buffer full",
        0x04 => "command cancelled",
        0x05 => "no socket",
        0x41 => "command not executable",
        _ => "unknown error",
    }
}

impl Reply {
    /// Parses one reply packet.
    pub fn parse(b: &[u8]) -> Result<Reply, ViscaError> {
        let bad = || ViscaError::Malformed(b.to_vec());
        if b.len() < 3 || b[0] & 0x8F != 0x80 || b.last() != Some(&0xFF) {
            return Err(bad());
        }
        let socket = b[1] & 0x0F;
        match b[1] & 0xF0 {
            0x40 if b.len() == 3 => Ok(Reply::Ack(socket)),
            0x50 => Ok(Reply::Completion {
                socket,
                data: b[2..b.len() - 1].to_vec(),
            }),
            0x60 if b.len() == 4 => Ok(Reply::Error { socket, code: b[2] }),
            _ => Err(bad()),
        }
    }

    /// The reply as bytes, from camera `address`.
    pub fn encode(&self, address: u8) -> Vec<u8> {
        let head = 0x80 | ((address & 0x07) << 4);
        match self {
            Reply::Ack(s) => vec![head, 0x40 | s, 0xFF],
            Reply::Completion { socket, data } => {
                let mut v = vec![head, 0x50 | socket];
                v.extend(data);
                v.push(0xFF);
                v
            }
            Reply::Error { socket, code } => vec![head, 0x60 | socket, *code, 0xFF],
        }
    }
}

/// Decodes `0w0w0w0w 0z0z0z0z` (pan, tilt counts) from an inquiry's data.
pub fn decode_pan_tilt(data: &[u8]) -> Result<(i16, i16), ViscaError> {
    if data.len() != 8 {
        return Err(ViscaError::Malformed(data.to_vec()));
    }
    let p = from_nibbles(&data[..4]).ok_or_else(|| ViscaError::Malformed(data.to_vec()))?;
    let t = from_nibbles(&data[4..]).ok_or_else(|| ViscaError::Malformed(data.to_vec()))?;
    Ok((p as i16, t as i16))
}

/// Decodes `0p0q0r0s` (zoom position) from an inquiry's data.
pub fn decode_zoom(data: &[u8]) -> Result<u16, ViscaError> {
    from_nibbles(data).ok_or_else(|| ViscaError::Malformed(data.to_vec()))
}

/// Encodes pan/tilt counts as inquiry data.
pub fn encode_pan_tilt(pan: i16, tilt: i16) -> Vec<u8> {
    let mut v = nibbles(pan as u16).to_vec();
    v.extend(nibbles(tilt as u16));
    v
}

/// Encodes a zoom position as inquiry data.
pub fn encode_zoom(z: u16) -> Vec<u8> {
    nibbles(z).to_vec()
}

/// A decoded incoming packet (what a device sees).
#[derive(Debug, Clone, PartialEq)]
pub enum Incoming {
    /// A command.
    Command(Command),
    /// An inquiry.
    Inquiry(Inquiry),
}

/// Parses a packet sent to a camera (used by the simulated device).
pub fn parse_incoming(b: &[u8]) -> Option<Incoming> {
    if b.len() < 4 || b[0] & 0xF8 != 0x80 || b.last() != Some(&0xFF) {
        return None;
    }
    match &b[1..b.len() - 1] {
        [0x01, 0x06, 0x02, vv, ww, rest @ ..] if rest.len() == 8 => {
            let (pan, tilt) = decode_pan_tilt(rest).ok()?;
            Some(Incoming::Command(Command::PanTiltAbsolute {
                pan_speed: *vv,
                tilt_speed: *ww,
                pan,
                tilt,
            }))
        }
        [0x01, 0x06, 0x04] => Some(Incoming::Command(Command::PanTiltHome)),
        [0x01, 0x04, 0x47, rest @ ..] if rest.len() == 4 => {
            Some(Incoming::Command(Command::ZoomDirect {
                position: decode_zoom(rest).ok()?,
            }))
        }
        [0x09, 0x06, 0x12] => Some(Incoming::Inquiry(Inquiry::PanTiltPosition)),
        [0x09, 0x04, 0x47] => Some(Incoming::Inquiry(Inquiry::ZoomPosition)),
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn packets_match_the_command_list() {
        let c = Command::PanTiltAbsolute {
            pan_speed: 0x18,
            tilt_speed: 0x14,
            pan: pan_counts(100.0).unwrap(),
            tilt: tilt_counts(-25.0).unwrap(),
        };
        assert_eq!(
            c.encode(1).unwrap(),
            vec![0x81, 0x01, 0x06, 0x02, 0x18, 0x14, 0x0, 0x5, 0xA, 0x0, 0xF, 0xE, 0x9, 0x8, 0xFF]
        );
        assert_eq!(
            Command::ZoomDirect { position: 0x4000 }.encode(1).unwrap(),
            vec![0x81, 0x01, 0x04, 0x47, 0x4, 0x0, 0x0, 0x0, 0xFF]
        );
        assert_eq!(
            Inquiry::PanTiltPosition.encode(1),
            vec![0x81, 0x09, 0x06, 0x12, 0xFF]
        );
        assert_eq!(pan_counts(-100.0).unwrap() as u16, 0xFA60);
        assert_eq!(tilt_counts(25.0).unwrap(), 0x0168);
        assert_eq!(Reply::parse(&[0x90, 0x41, 0xFF]).unwrap(), Reply::Ack(1));
        assert_eq!(
            Reply::parse(&[0x90, 0x61, 0x41, 0xFF]).unwrap(),
            Reply::Error {
                socket: 1,
                code: 0x41
            }
        );
        assert!(Reply::parse(&[0x12, 0x34]).is_err());
        assert_eq!(speed_code(&PAN_SPEEDS_DEG_S, 300.0), 0x18);
        assert_eq!(speed_code(&TILT_SPEEDS_DEG_S, 10.0), 0x09);
    }

    #[test]
    fn out_of_range_parameters_are_refused_by_name() {
        assert!(matches!(
            pan_counts(120.0),
            Err(ViscaError::Range {
                field: "pan_deg",
                ..
            })
        ));
        assert!(matches!(
            tilt_counts(f64::NAN),
            Err(ViscaError::Range {
                field: "tilt_deg",
                ..
            })
        ));
        assert!(matches!(
            Command::ZoomDirect { position: 0x5000 }.encode(1),
            Err(ViscaError::Range { field: "zoom", .. })
        ));
    }
}
