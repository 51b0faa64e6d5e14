//! A simulated LLRP reader on a TCP socket. The simulation decides which
//! tags are in range ([`SimReader::set_in_range`]); each inventory round
//! reads each of them unless a seeded draw below the miss probability says
//! the read was missed. Malformed or unsupported messages are answered with
//! LLRP error statuses; the reader keeps serving.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;

use homeseek_rfid::llrp::{msg, param, params, status_param, tag_report, tlv, Message, TagRead};

/// A tag the simulation has put in the reader's field.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SimTag {
    /// EPC.
    pub epc: Vec<u8>,
    /// Signal strength, dBm.
    pub rssi_dbm: i8,
}

struct World {
    in_range: Vec<SimTag>,
    miss_probability: f64,
    rng: Xoshiro256PlusPlus,
    errors: u64,
}

/// A running simulated reader.
pub struct SimReader {
    addr: SocketAddr,
    world: Arc<Mutex<World>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

fn now_us() -> u64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_micros() as u64)
        .unwrap_or(0)
}

impl SimReader {
    /// Listens on `bind` with a miss probability and a seed.
    pub fn start(bind: &str, miss_probability: f64, seed: u64) -> std::io::Result<Self> {
        let listener = TcpListener::bind(bind)?;
        listener.set_nonblocking(true)?;
        let addr = listener.local_addr()?;
        let world = Arc::new(Mutex::new(World {
            miss_probability: miss_probability.clamp(0.0, 1.0),
            rng: Xoshiro256PlusPlus::seed_from_u64(seed),
            in_range: Vec::new(),
            errors: 0,
        }));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (world, stop) = (Arc::clone(&world), Arc::clone(&stop));
            std::thread::Builder::new()
                .name("sim-llrp".into())
                .spawn(move || {
                    while !stop.load(Ordering::Relaxed) {
                        match listener.accept() {
                            Ok((s, _)) => serve(s, &world, &stop),
                            Err(_) => std::thread::sleep(Duration::from_millis(10)),
                        }
                    }
                })?
        };
        Ok(Self {
            addr,
            world,
            stop,
            thread: Some(thread),
        })
    }

    /// Where it listens.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Puts exactly these tags in range.
    pub fn set_in_range(&self, tags: Vec<SimTag>) {
        self.world
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .in_range = tags;
    }

    /// Malformed or refused messages so far.
    pub fn errors(&self) -> u64 {
        self.world.lock().unwrap_or_else(|p| p.into_inner()).errors
    }
}

impl Drop for SimReader {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn send(s: &mut TcpStream, kind: u16, id: u32, body: Vec<u8>) -> bool {
    s.write_all(&Message { kind, id, body }.encode()).is_ok()
}

fn serve(mut s: TcpStream, world: &Mutex<World>, stop: &AtomicBool) {
    let _ = s.set_nonblocking(false);
    let _ = s.set_read_timeout(Some(Duration::from_millis(20)));
    let mut event = tlv(param::UTC_TIMESTAMP, &now_us().to_be_bytes());
    event.extend(tlv(param::CONNECTION_ATTEMPT_EVENT, &0u16.to_be_bytes()));
    if !send(
        &mut s,
        msg::READER_EVENT_NOTIFICATION,
        0,
        tlv(param::READER_EVENT_NOTIFICATION_DATA, &event),
    ) {
        return;
    }
    let mut rospec: Option<(u32, bool, u32)> = None; // (id, enabled, round ms)
    let mut running = false;
    let mut next_round = Instant::now();
    let mut buf: Vec<u8> = Vec::new();
    let mut chunk = [0u8; 4096];
    while !stop.load(Ordering::Relaxed) {
        match s.read(&mut chunk) {
            Ok(0) => return,
            Ok(n) => buf.extend_from_slice(&chunk[..n]),
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(_) => return,
        }
        while buf.len() >= 10 {
            let mut h = [0u8; 10];
            h.copy_from_slice(&buf[..10]);
            let (kind, len, id) = match Message::header(&h) {
                Ok(x) => x,
                Err(e) => {
                    world.lock().unwrap_or_else(|p| p.into_inner()).errors += 1;
                    let _ = send(
                        &mut s,
                        msg::ERROR_MESSAGE,
                        0,
                        status_param(110, &e.to_string()),
                    );
                    return; // framing is lost: close, as a reader would
                }
            };
            if buf.len() < len {
                break;
            }
            let body: Vec<u8> = buf[10..len].to_vec();
            buf.drain(..len);
            let spec_id = || {
                body.get(..4)
                    .map(|b| u32::from_be_bytes([b[0], b[1], b[2], b[3]]))
            };
            let reply = |s: &mut TcpStream, kind: u16, code: u16, text: &str| {
                send(s, kind, id, status_param(code, text))
            };
            let ok = match kind {
                msg::DELETE_ROSPEC => {
                    if spec_id() == Some(0) || spec_id() == rospec.map(|r| r.0) {
                        rospec = None;
                        running = false;
                        reply(&mut s, msg::DELETE_ROSPEC_RESPONSE, 0, "")
                    } else {
                        reply(&mut s, msg::DELETE_ROSPEC_RESPONSE, 101, "no such ROSpec")
                    }
                }
                msg::ADD_ROSPEC => match parse_rospec(&body) {
                    Some((sid, round)) if rospec.is_none() => {
                        rospec = Some((sid, false, round));
                        reply(&mut s, msg::ADD_ROSPEC_RESPONSE, 0, "")
                    }
                    Some(_) => reply(
                        &mut s,
                        msg::ADD_ROSPEC_RESPONSE,
                        101,
                        "a ROSpec is already defined",
                    ),
                    None => reply(&mut s, msg::ADD_ROSPEC_RESPONSE, 100, "malformed ROSpec"),
                },
                msg::ENABLE_ROSPEC => match (spec_id(), rospec.as_mut()) {
                    (Some(x), Some(r)) if x == r.0 => {
                        r.1 = true;
                        reply(&mut s, msg::ENABLE_ROSPEC_RESPONSE, 0, "")
                    }
                    _ => reply(&mut s, msg::ENABLE_ROSPEC_RESPONSE, 101, "no such ROSpec"),
                },
                msg::START_ROSPEC => match (spec_id(), rospec) {
                    (Some(x), Some((sid, true, _))) if x == sid => {
                        running = true;
                        next_round = Instant::now();
                        reply(&mut s, msg::START_ROSPEC_RESPONSE, 0, "")
                    }
                    _ => reply(
                        &mut s,
                        msg::START_ROSPEC_RESPONSE,
                        101,
                        "no such enabled ROSpec",
                    ),
                },
                msg::STOP_ROSPEC => {
                    running = false;
                    reply(&mut s, msg::STOP_ROSPEC_RESPONSE, 0, "")
                }
                msg::KEEPALIVE_ACK => true,
                msg::CLOSE_CONNECTION => {
                    let _ = reply(&mut s, msg::CLOSE_CONNECTION_RESPONSE, 0, "");
                    return;
                }
                _ => {
                    world.lock().unwrap_or_else(|p| p.into_inner()).errors += 1;
                    reply(&mut s, msg::ERROR_MESSAGE, 109, "unsupported message")
                }
            };
            if !ok {
                return;
            }
        }
        if let (true, Some((_, _, round))) = (running, rospec) {
            if Instant::now() >= next_round {
                next_round = Instant::now() + Duration::from_millis(u64::from(round.max(10)));
                let body: Vec<u8> = {
                    let mut w = world.lock().unwrap_or_else(|p| p.into_inner());
                    let tags = w.in_range.clone();
                    let miss = w.miss_probability;
                    let mut out = Vec::new();
                    for t in tags {
                        if w.rng.random::<f64>() >= miss {
                            out.extend(tag_report(&TagRead {
                                epc: t.epc,
                                antenna: Some(1),
                                rssi_dbm: Some(t.rssi_dbm),
                                first_seen_us: Some(now_us()),
                            }));
                        }
                    }
                    out
                };
                if !send(&mut s, msg::RO_ACCESS_REPORT, 0, body) {
                    return;
                }
            }
        }
    }
}

/// The ROSpec's ID and inventory round (its AISpec duration), if well formed.
fn parse_rospec(body: &[u8]) -> Option<(u32, u32)> {
    let spec = params(body)
        .ok()?
        .into_iter()
        .find(|p| p.kind == param::ROSPEC)?;
    let id = u32::from_be_bytes(spec.value.get(..4)?.try_into().ok()?);
    if id == 0 {
        return None;
    }
    let subs = params(spec.value.get(6..)?).ok()?;
    let ai = subs.iter().find(|p| p.kind == param::AI_SPEC)?;
    let n = usize::from(u16::from_be_bytes(ai.value.get(..2)?.try_into().ok()?));
    let ai_params = params(ai.value.get(2 + 2 * n..)?).ok()?;
    let stop = ai_params
        .iter()
        .find(|p| p.kind == param::AI_SPEC_STOP_TRIGGER)?;
    let round = u32::from_be_bytes(stop.value.get(1..5)?.try_into().ok()?);
    Some((id, round))
}
