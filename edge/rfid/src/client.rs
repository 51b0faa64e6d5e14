//! An LLRP client over TCP: connects, sets up one inventory ROSpec, and
//! reads tag reports. Keepalives are answered; reports that arrive while a
//! request is pending are kept for [`LlrpClient::next_report`].

use std::collections::VecDeque;
use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use thiserror::Error;

use crate::llrp::{msg, param, params, rospec, status, tag_reads, LlrpError, Message, TagRead};

/// A reader connection failure.
#[derive(Debug, Error)]
pub enum RfidError {
    /// Socket I/O.
    #[error("LLRP {peer}: {source}")]
    Io {
        /// The reader.
        peer: String,
        /// Cause.
        source: std::io::Error,
    },
    /// Nothing in time.
    #[error("LLRP {peer}: no {what} within {timeout:?}")]
    Timeout {
        /// The reader.
        peer: String,
        /// What was awaited.
        what: &'static str,
        /// How long.
        timeout: Duration,
    },
    /// A protocol-level problem.
    #[error(transparent)]
    Llrp(#[from] LlrpError),
}

/// A connected reader.
pub struct LlrpClient {
    stream: TcpStream,
    peer: String,
    next_id: u32,
    /// How long to wait for each answer.
    pub timeout: Duration,
    reports: VecDeque<Vec<TagRead>>,
}

impl LlrpClient {
    /// Connects and waits for the reader's connection-attempt event.
    pub fn connect(addr: SocketAddr, timeout: Duration) -> Result<Self, RfidError> {
        let peer = addr.to_string();
        let stream =
            TcpStream::connect_timeout(&addr, timeout).map_err(|source| RfidError::Io {
                peer: peer.clone(),
                source,
            })?;
        let _ = stream.set_nodelay(true);
        let mut c = Self {
            stream,
            peer,
            next_id: 1,
            timeout,
            reports: VecDeque::new(),
        };
        let until = Instant::now() + timeout;
        loop {
            let m = c.read_message(until, "connection event")?;
            if m.kind != msg::READER_EVENT_NOTIFICATION {
                continue;
            }
            for data in params(&m.body)?
                .into_iter()
                .filter(|p| p.kind == param::READER_EVENT_NOTIFICATION_DATA)
            {
                for ev in params(&data.value)? {
                    if ev.kind == param::CONNECTION_ATTEMPT_EVENT {
                        let code = ev.value.get(..2).map(|b| u16::from_be_bytes([b[0], b[1]]));
                        return match code {
                            Some(0) => Ok(c),
                            Some(code) => Err(LlrpError::Status {
                                request: "connection",
                                code,
                                description: "the reader refused the connection".into(),
                            }
                            .into()),
                            None => Err(LlrpError::Malformed {
                                what: "ConnectionAttemptEvent",
                                detail: "truncated".into(),
                            }
                            .into()),
                        };
                    }
                }
            }
        }
    }

    fn io(&self, source: std::io::Error) -> RfidError {
        RfidError::Io {
            peer: self.peer.clone(),
            source,
        }
    }

    fn read_exact_by(
        &mut self,
        buf: &mut [u8],
        until: Instant,
        what: &'static str,
    ) -> Result<(), RfidError> {
        let mut got = 0;
        while got < buf.len() {
            let left = until.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Err(RfidError::Timeout {
                    peer: self.peer.clone(),
                    what,
                    timeout: self.timeout,
                });
            }
            self.stream
                .set_read_timeout(Some(left))
                .map_err(|e| self.io(e))?;
            match self.stream.read(&mut buf[got..]) {
                Ok(0) => return Err(self.io(std::io::ErrorKind::UnexpectedEof.into())),
                Ok(n) => got += n,
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock
                            | std::io::ErrorKind::TimedOut
                            | std::io::ErrorKind::Interrupted
                    ) => {}
                Err(e) => return Err(self.io(e)),
            }
        }
        Ok(())
    }

    fn read_message(&mut self, until: Instant, what: &'static str) -> Result<Message, RfidError> {
        let mut h = [0u8; 10];
        self.read_exact_by(&mut h, until, what)?;
        let (kind, len, id) = Message::header(&h)?;
        let mut body = vec![0u8; len - 10];
        self.read_exact_by(&mut body, until, what)?;
        Ok(Message { kind, id, body })
    }

    fn send(&mut self, kind: u16, body: Vec<u8>) -> Result<u32, RfidError> {
        let id = self.next_id;
        self.next_id = self.next_id.wrapping_add(1);
        let bytes = Message { kind, id, body }.encode();
        self.stream.write_all(&bytes).map_err(|e| self.io(e))?;
        Ok(id)
    }

    /// Handles what may arrive at any time; `true` if it was consumed.
    fn background(&mut self, m: &Message) -> Result<bool, RfidError> {
        match m.kind {
            msg::RO_ACCESS_REPORT => {
                self.reports.push_back(tag_reads(&m.body)?);
                Ok(true)
            }
            msg::KEEPALIVE => {
                let ack = Message {
                    kind: msg::KEEPALIVE_ACK,
                    id: m.id,
                    body: Vec::new(),
                }
                .encode();
                self.stream.write_all(&ack).map_err(|e| self.io(e))?;
                Ok(true)
            }
            msg::READER_EVENT_NOTIFICATION => Ok(true),
            _ => Ok(false),
        }
    }

    fn request(
        &mut self,
        kind: u16,
        body: Vec<u8>,
        response: u16,
        name: &'static str,
    ) -> Result<(), RfidError> {
        let id = self.send(kind, body)?;
        let until = Instant::now() + self.timeout;
        loop {
            let m = self.read_message(until, name)?;
            if self.background(&m)? {
                continue;
            }
            if (m.kind == response || m.kind == msg::ERROR_MESSAGE) && m.id == id {
                let (code, description) = status(&m.body)?;
                if code != 0 {
                    return Err(LlrpError::Status {
                        request: name,
                        code,
                        description,
                    }
                    .into());
                }
                return Ok(());
            }
        }
    }

    /// Deletes every ROSpec, then adds, enables and starts one inventory
    /// ROSpec reporting every `round_ms`.
    pub fn start_inventory(&mut self, rospec_id: u32, round_ms: u32) -> Result<(), RfidError> {
        if rospec_id == 0 {
            return Err(LlrpError::Malformed {
                what: "ROSpecID",
                detail: "0 means all ROSpecs; give 1 or more".into(),
            }
            .into());
        }
        self.request(
            msg::DELETE_ROSPEC,
            0u32.to_be_bytes().to_vec(),
            msg::DELETE_ROSPEC_RESPONSE,
            "DELETE_ROSPEC",
        )?;
        self.request(
            msg::ADD_ROSPEC,
            rospec(rospec_id, round_ms),
            msg::ADD_ROSPEC_RESPONSE,
            "ADD_ROSPEC",
        )?;
        self.request(
            msg::ENABLE_ROSPEC,
            rospec_id.to_be_bytes().to_vec(),
            msg::ENABLE_ROSPEC_RESPONSE,
            "ENABLE_ROSPEC",
        )?;
        self.request(
            msg::START_ROSPEC,
            rospec_id.to_be_bytes().to_vec(),
            msg::START_ROSPEC_RESPONSE,
            "START_ROSPEC",
        )
    }

    /// Stops a running ROSpec.
    pub fn stop_inventory(&mut self, rospec_id: u32) -> Result<(), RfidError> {
        self.request(
            msg::STOP_ROSPEC,
            rospec_id.to_be_bytes().to_vec(),
            msg::STOP_ROSPEC_RESPONSE,
            "STOP_ROSPEC",
        )
    }

    /// One inventory round of `round_ms`: starts the ROSpec, takes its first
    /// report, stops it, and drops any report that came after, so that the
    /// next round reads only what is in range then.
    pub fn inventory_round(
        &mut self,
        rospec_id: u32,
        round_ms: u32,
    ) -> Result<Vec<TagRead>, RfidError> {
        self.start_inventory(rospec_id, round_ms)?;
        let reads = self.next_report(self.timeout + Duration::from_millis(u64::from(round_ms)));
        let stopped = self.stop_inventory(rospec_id);
        self.reports.clear();
        let reads = reads?;
        stopped?;
        Ok(reads)
    }

    /// The next tag report (possibly empty: nothing in range this round).
    pub fn next_report(&mut self, timeout: Duration) -> Result<Vec<TagRead>, RfidError> {
        if let Some(r) = self.reports.pop_front() {
            return Ok(r);
        }
        let until = Instant::now() + timeout;
        loop {
            let m = self.read_message(until, "tag report")?;
            self.background(&m)?;
            if let Some(r) = self.reports.pop_front() {
                return Ok(r);
            }
        }
    }

    /// Closes the connection politely.
    pub fn close(mut self) -> Result<(), RfidError> {
        self.request(
            msg::CLOSE_CONNECTION,
            Vec::new(),
            msg::CLOSE_CONNECTION_RESPONSE,
            "CLOSE_CONNECTION",
        )
    }
}
