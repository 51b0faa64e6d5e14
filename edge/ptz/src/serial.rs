//! VISCA over RS-232 (9600 8N1 by default): bare packets, each ending in FFh.

use std::io::{Read, Write};
use std::time::{Duration, Instant};

use crate::ip::{Link, LinkError};

/// Longest VISCA packet.
const MAX_PACKET: usize = 16;

/// Reads one FFh-terminated packet within `deadline`.
pub fn read_packet(
    r: &mut dyn Read,
    peer: &str,
    what: &'static str,
    timeout: Duration,
) -> Result<Vec<u8>, LinkError> {
    let until = Instant::now() + timeout;
    let mut packet = Vec::with_capacity(MAX_PACKET);
    let mut byte = [0u8; 1];
    loop {
        if Instant::now() >= until {
            return Err(LinkError::Timeout {
                peer: peer.into(),
                what,
                timeout,
            });
        }
        match r.read(&mut byte) {
            Ok(0) => std::thread::sleep(Duration::from_millis(1)),
            Ok(_) => {
                packet.push(byte[0]);
                if byte[0] == 0xFF {
                    return Ok(packet);
                }
                if packet.len() >= MAX_PACKET {
                    // Not VISCA: drop what came so far and resynchronise on FFh.
                    packet.clear();
                }
            }
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::TimedOut
                        | std::io::ErrorKind::WouldBlock
                        | std::io::ErrorKind::Interrupted
                ) => {}
            Err(source) => {
                return Err(LinkError::Io {
                    peer: peer.into(),
                    source,
                })
            }
        }
    }
}

/// A camera on a serial port.
pub struct ViscaSerial {
    port: Box<dyn serialport::SerialPort>,
    name: String,
    /// How long to wait for each answer.
    pub timeout: Duration,
}

impl ViscaSerial {
    /// Opens `path` at `baud` (the EVI-D100 speaks 9600 or 38400).
    pub fn open(path: &str, baud: u32, timeout: Duration) -> Result<Self, LinkError> {
        let port = serialport::new(path, baud)
            .timeout(Duration::from_millis(20))
            .open()
            .map_err(|e| LinkError::Io {
                peer: path.into(),
                source: e.into(),
            })?;
        Ok(Self::from_port(port, path, timeout))
    }

    /// Uses an already open port.
    pub fn from_port(port: Box<dyn serialport::SerialPort>, name: &str, timeout: Duration) -> Self {
        Self {
            port,
            name: name.into(),
            timeout,
        }
    }

    fn send(&mut self, p: &[u8]) -> Result<(), LinkError> {
        self.port.write_all(p).map_err(|source| LinkError::Io {
            peer: self.name.clone(),
            source,
        })
    }
}

impl Link for ViscaSerial {
    fn send_packet(&mut self, packet: &[u8], _inquiry: bool) -> Result<(), LinkError> {
        self.send(packet)
    }

    fn receive_reply(&mut self, what: &'static str) -> Result<Vec<u8>, LinkError> {
        read_packet(&mut self.port, &self.name, what, self.timeout)
    }
}
