//! VISCA over IP (UDP, port 52381 by default): an 8-byte header — payload
//! type (0100h command, 0110h inquiry, 0111h reply, 0200h control), payload
//! length, sequence number, all big-endian — then the VISCA packet.

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use thiserror::Error;

use crate::visca::{error_meaning, Command, Inquiry, Reply, ViscaError, ADDRESS};

/// Payload type of a VISCA command.
pub const TYPE_COMMAND: u16 = 0x0100;
/// Payload type of a VISCA inquiry.
pub const TYPE_INQUIRY: u16 = 0x0110;
/// Payload type of a VISCA reply.
pub const TYPE_REPLY: u16 = 0x0111;
/// Payload type of a control command (`01h`: reset the sequence number).
pub const TYPE_CONTROL: u16 = 0x0200;
/// Payload type of a control reply.
pub const TYPE_CONTROL_REPLY: u16 = 0x0201;

/// A transport failure (VISCA over IP or serial).
#[derive(Debug, Error)]
pub enum LinkError {
    /// Socket or port I/O.
    #[error("VISCA {peer}: {source}")]
    Io {
        /// The camera (address or device path).
        peer: String,
        /// Cause.
        source: std::io::Error,
    },
    /// No (complete) answer in time.
    #[error("VISCA {peer}: no {what} within {timeout:?}")]
    Timeout {
        /// The camera.
        peer: String,
        /// What was awaited.
        what: &'static str,
        /// How long.
        timeout: Duration,
    },
    /// A VISCA-level problem.
    #[error(transparent)]
    Visca(#[from] ViscaError),
}

/// A VISCA link. A transport sends packets and receives replies; the
/// command and inquiry exchanges are the same over every transport.
pub trait Link {
    /// Sends one VISCA packet (`inquiry` tells the IP transport's header).
    fn send_packet(&mut self, packet: &[u8], inquiry: bool) -> Result<(), LinkError>;
    /// Receives the next reply packet.
    fn receive_reply(&mut self, what: &'static str) -> Result<Vec<u8>, LinkError>;

    /// The next reply; a camera error becomes [`ViscaError::Camera`].
    fn reply(&mut self, what: &'static str) -> Result<Reply, LinkError> {
        let p = self.receive_reply(what)?;
        match Reply::parse(&p)? {
            Reply::Error { socket, code } => Err(ViscaError::Camera {
                code,
                meaning: error_meaning(code),
                socket,
            }
            .into()),
            r => Ok(r),
        }
    }

    /// Sends a command and waits for its acknowledgement and completion.
    fn command(&mut self, c: &Command) -> Result<(), LinkError> {
        let p = c.encode(ADDRESS)?;
        self.send_packet(&p, false)?;
        // An acknowledgement first, then the completion.
        while let Reply::Ack(_) = self.reply("command reply")? {}
        Ok(())
    }

    /// Sends an inquiry and returns its data.
    fn inquire(&mut self, q: Inquiry) -> Result<Vec<u8>, LinkError> {
        self.send_packet(&q.encode(ADDRESS), true)?;
        match self.reply("inquiry reply")? {
            Reply::Completion { data, .. } => Ok(data),
            other => Err(ViscaError::Malformed(other.encode(ADDRESS)).into()),
        }
    }
}

/// Frames a payload.
pub fn frame(kind: u16, seq: u32, payload: &[u8]) -> Vec<u8> {
    let mut v = Vec::with_capacity(8 + payload.len());
    v.extend(kind.to_be_bytes());
    v.extend((payload.len() as u16).to_be_bytes());
    v.extend(seq.to_be_bytes());
    v.extend(payload);
    v
}

/// Splits a datagram into (type, sequence, payload); `None` if malformed.
pub fn unframe(d: &[u8]) -> Option<(u16, u32, &[u8])> {
    if d.len() < 8 {
        return None;
    }
    let kind = u16::from_be_bytes([d[0], d[1]]);
    let len = usize::from(u16::from_be_bytes([d[2], d[3]]));
    let seq = u32::from_be_bytes([d[4], d[5], d[6], d[7]]);
    (d.len() == 8 + len && (1..=16).contains(&len)).then_some((kind, seq, &d[8..]))
}

/// A camera reached over VISCA/IP.
pub struct ViscaIp {
    socket: UdpSocket,
    peer: SocketAddr,
    seq: u32,
    /// How long to wait for each answer.
    pub timeout: Duration,
}

impl ViscaIp {
    /// Binds a local socket and resets the camera's sequence counter.
    pub fn connect(peer: SocketAddr, timeout: Duration) -> Result<Self, LinkError> {
        let bind: SocketAddr = if peer.is_ipv4() {
            "0.0.0.0:0"
        } else {
            "[::]:0"
        }
        .parse()
        .map_err(|_| LinkError::Timeout {
            peer: peer.to_string(),
            what: "bind",
            timeout,
        })?;
        let socket = UdpSocket::bind(bind).map_err(|source| LinkError::Io {
            peer: peer.to_string(),
            source,
        })?;
        let mut me = Self {
            socket,
            peer,
            seq: 0,
            timeout,
        };
        me.send(TYPE_CONTROL, &[0x01])?;
        me.await_reply("sequence reset", |k, _| k == TYPE_CONTROL_REPLY)?;
        Ok(me)
    }

    fn send(&mut self, kind: u16, payload: &[u8]) -> Result<(), LinkError> {
        self.seq = self.seq.wrapping_add(1);
        self.socket
            .send_to(&frame(kind, self.seq, payload), self.peer)
            .map(|_| ())
            .map_err(|source| LinkError::Io {
                peer: self.peer.to_string(),
                source,
            })
    }

    /// Waits for a datagram from the camera that `accept`s; others are skipped.
    fn await_reply(
        &self,
        what: &'static str,
        mut accept: impl FnMut(u16, &[u8]) -> bool,
    ) -> Result<Vec<u8>, LinkError> {
        let until = Instant::now() + self.timeout;
        let mut buf = [0u8; 64];
        loop {
            let left = until.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(LinkError::Timeout {
                    peer: self.peer.to_string(),
                    what,
                    timeout: self.timeout,
                });
            }
            self.socket
                .set_read_timeout(Some(left))
                .map_err(|source| LinkError::Io {
                    peer: self.peer.to_string(),
                    source,
                })?;
            match self.socket.recv_from(&mut buf) {
                Ok((n, from)) if from == self.peer => {
                    if let Some((kind, _, payload)) = unframe(&buf[..n]) {
                        if accept(kind, payload) {
                            return Ok(payload.to_vec());
                        }
                    }
                }
                Ok(_) => {}
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                    ) => {}
                Err(source) => {
                    return Err(LinkError::Io {
                        peer: self.peer.to_string(),
                        source,
                    })
                }
            }
        }
    }
}

impl Link for ViscaIp {
    fn send_packet(&mut self, packet: &[u8], inquiry: bool) -> Result<(), LinkError> {
        self.send(if inquiry { TYPE_INQUIRY } else { TYPE_COMMAND }, packet)
    }

    fn receive_reply(&mut self, what: &'static str) -> Result<Vec<u8>, LinkError> {
        self.await_reply(what, |k, _| k == TYPE_REPLY)
    }
}
