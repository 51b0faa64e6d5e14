//! A real UHF reader over LLRP as an agent's RFID sensor
//! ([`homeseek_vision::observe::RfidReader`], the seam the simulated field
//! implements too): one inventory round per look, through
//! `homeseek_rfid::LlrpClient`. A reader on a robot is pointed where the
//! robot looks; a fixed one (a doorway, a shelf) says its own antenna pose.
//! A lost connection is opened again at the next round; a round that could
//! not be taken is a fault (no evidence), never an empty read.

use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use homeseek_rfid::client::{LlrpClient, RfidError};
use homeseek_vision::backend::RfidSink;
use homeseek_vision::observe::{RfidFault, RfidRead, RfidReader};
use tracing::{info, warn};

/// The ROSpec this reader runs (any other is deleted when a round starts).
const ROSPEC_ID: u32 = 1;

/// A reader over LLRP.
pub struct LlrpReader {
    addr: SocketAddr,
    timeout: Duration,
    round_ms: u32,
    fixed: Option<([f64; 3], [f64; 3])>,
    client: Option<LlrpClient>,
}

impl LlrpReader {
    /// Connects to the reader at `addr` now (so a wrong address fails at
    /// start), to take rounds of `round_ms`; `fixed` is a fixed reader's
    /// antenna (where it is, a point on its axis).
    pub fn connect(
        addr: SocketAddr,
        timeout: Duration,
        round_ms: u32,
        fixed: Option<([f64; 3], [f64; 3])>,
    ) -> Result<Self, RfidError> {
        let client = LlrpClient::connect(addr, timeout)?;
        Ok(Self {
            addr,
            timeout,
            round_ms,
            fixed,
            client: Some(client),
        })
    }

    fn take_round(&mut self) -> Result<Vec<RfidRead>, RfidError> {
        let client = match &mut self.client {
            Some(c) => c,
            empty => {
                let c = LlrpClient::connect(self.addr, self.timeout)?;
                info!("LLRP {}: connected again", self.addr);
                empty.insert(c)
            }
        };
        let reads = client.inventory_round(ROSPEC_ID, self.round_ms)?;
        Ok(reads
            .into_iter()
            .map(|t| RfidRead {
                epc: t.epc.iter().map(|b| format!("{b:02x}")).collect(),
                rssi_dbm: t.rssi_dbm.unwrap_or(-80),
            })
            .collect())
    }
}

impl RfidReader for LlrpReader {
    fn round(&mut self, _at_m: [f64; 3], _toward_m: [f64; 3]) -> Result<Vec<RfidRead>, RfidFault> {
        self.take_round().map_err(|e| {
            // Opened again at the next round.
            self.client = None;
            warn!("RFID round not taken: {e}");
            RfidFault(e.to_string())
        })
    }

    fn fixed_antenna(&self) -> Option<([f64; 3], [f64; 3])> {
        self.fixed
    }
}

/// One reader shared by the observers of successive searches, its reads
/// also published (as TagReads) through the search's sink.
pub struct SharedReader {
    reader: Arc<Mutex<LlrpReader>>,
    sink: RfidSink,
}

impl SharedReader {
    /// `reader`, its reads also going to `sink`.
    pub fn new(reader: Arc<Mutex<LlrpReader>>, sink: RfidSink) -> Self {
        Self { reader, sink }
    }
}

impl RfidReader for SharedReader {
    fn round(&mut self, at_m: [f64; 3], toward_m: [f64; 3]) -> Result<Vec<RfidRead>, RfidFault> {
        let reads = self
            .reader
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .round(at_m, toward_m)?;
        (self.sink)(&reads);
        Ok(reads)
    }

    fn fixed_antenna(&self) -> Option<([f64; 3], [f64; 3])> {
        self.reader
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .fixed_antenna()
    }
}
