//! A simulated EVI-D100 answering VISCA over IP on a UDP socket: the
//! device the driver is tested against, and the backend of simulated PTZ
//! agents. It keeps pan, tilt and zoom, acknowledges and completes commands,
//! answers inquiries, and refuses malformed or impossible packets with the
//! camera's own error replies.

use std::net::{SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::Duration;

use homeseek_ptz::ip::{
    frame, unframe, TYPE_COMMAND, TYPE_CONTROL, TYPE_CONTROL_REPLY, TYPE_INQUIRY, TYPE_REPLY,
};
use homeseek_ptz::visca::{
    encode_pan_tilt, encode_zoom, parse_incoming, Command, Incoming, Inquiry, Reply, ADDRESS,
    ZOOM_TELE,
};

/// The simulated head's state, in VISCA counts.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct HeadState {
    /// Pan counts.
    pub pan: i16,
    /// Tilt counts.
    pub tilt: i16,
    /// Zoom position.
    pub zoom: u16,
    /// Commands completed.
    pub commands: u64,
    /// Packets refused.
    pub errors: u64,
}

/// Where a simulated head is, readable from other threads (the simulated
/// stream renders through it).
#[derive(Clone)]
pub struct HeadWatch(Arc<Mutex<HeadState>>);

impl HeadWatch {
    /// Pan and tilt, degrees, and zoom, 0..1.
    pub fn position(&self) -> (f64, f64, f64) {
        let st = *self.0.lock().unwrap_or_else(|p| p.into_inner());
        (
            homeseek_ptz::visca::counts_deg(st.pan),
            homeseek_ptz::visca::counts_deg(st.tilt),
            f64::from(st.zoom) / f64::from(ZOOM_TELE),
        )
    }
}

/// A running simulated camera.
pub struct SimVisca {
    addr: SocketAddr,
    state: Arc<Mutex<HeadState>>,
    /// Its position after every command it completed.
    trail: Arc<Mutex<Vec<(i16, i16, u16)>>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl SimVisca {
    /// Listens on `bind` (use port 0 for a free one).
    pub fn start(bind: &str) -> std::io::Result<Self> {
        let socket = UdpSocket::bind(bind)?;
        socket.set_read_timeout(Some(Duration::from_millis(50)))?;
        let addr = socket.local_addr()?;
        let state = Arc::new(Mutex::new(HeadState::default()));
        let trail = Arc::new(Mutex::new(Vec::new()));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (state, stop, trail) = (Arc::clone(&state), Arc::clone(&stop), Arc::clone(&trail));
            std::thread::Builder::new()
                .name("sim-visca".into())
                .spawn(move || serve(&socket, &state, &stop, &trail))?
        };
        Ok(Self {
            addr,
            state,
            trail,
            stop,
            thread: Some(thread),
        })
    }

    /// Where it listens.
    pub fn addr(&self) -> SocketAddr {
        self.addr
    }

    /// Its state now.
    pub fn state(&self) -> HeadState {
        *self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Where it is, for other threads.
    pub fn watch(&self) -> HeadWatch {
        HeadWatch(self.state.clone())
    }

    /// Its position (pan, tilt, zoom counts) after each command it completed.
    pub fn trail(&self) -> Vec<(i16, i16, u16)> {
        self.trail.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// Moves it as its remote control would (an installer centring it on
    /// a mark): pan and tilt in degrees, zoom 0..1, clamped to its range.
    pub fn set(&self, pan_deg: f64, tilt_deg: f64, zoom01: f64) {
        let mut st = self.state.lock().unwrap_or_else(|p| p.into_inner());
        let counts = |deg: f64, max: i16| {
            ((deg / homeseek_ptz::visca::counts_deg(1)).round() as i64)
                .clamp(-i64::from(max), i64::from(max)) as i16
        };
        st.pan = counts(pan_deg, 0x05A0);
        st.tilt = counts(tilt_deg, 0x0168);
        st.zoom = (zoom01.clamp(0.0, 1.0) * f64::from(ZOOM_TELE)).round() as u16;
    }
}

impl Drop for SimVisca {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// What the simulated head answers to one VISCA packet.
fn handle(st: &mut HeadState, payload: &[u8], is_inquiry: bool) -> Vec<Reply> {
    match (is_inquiry, parse_incoming(payload)) {
        (false, Some(Incoming::Command(c))) => {
            let ok = match c {
                Command::PanTiltAbsolute {
                    pan_speed,
                    tilt_speed,
                    pan,
                    tilt,
                } => {
                    let fine = (1..=0x18).contains(&pan_speed)
                        && (1..=0x14).contains(&tilt_speed)
                        && (-0x05A0..=0x05A0).contains(&pan)
                        && (-0x0168..=0x0168).contains(&tilt);
                    if fine {
                        (st.pan, st.tilt) = (pan, tilt);
                    }
                    fine
                }
                Command::PanTiltHome => {
                    (st.pan, st.tilt) = (0, 0);
                    true
                }
                Command::ZoomDirect { position } => {
                    let fine = position <= ZOOM_TELE;
                    if fine {
                        st.zoom = position;
                    }
                    fine
                }
            };
            if ok {
                st.commands += 1;
                vec![
                    Reply::Ack(1),
                    Reply::Completion {
                        socket: 1,
                        data: vec![],
                    },
                ]
            } else {
                st.errors += 1;
                vec![Reply::Error {
                    socket: 1,
                    code: 0x41,
                }]
            }
        }
        (true, Some(Incoming::Inquiry(q))) => {
            let data = match q {
                Inquiry::PanTiltPosition => encode_pan_tilt(st.pan, st.tilt),
                Inquiry::ZoomPosition => encode_zoom(st.zoom),
            };
            vec![Reply::Completion { socket: 0, data }]
        }
        _ => {
            st.errors += 1;
            vec![Reply::Error {
                socket: 0,
                code: 0x02,
            }]
        }
    }
}

fn serve(
    socket: &UdpSocket,
    state: &Mutex<HeadState>,
    stop: &AtomicBool,
    trail: &Mutex<Vec<(i16, i16, u16)>>,
) {
    let mut buf = [0u8; 128];
    while !stop.load(Ordering::Relaxed) {
        let Ok((n, from)) = socket.recv_from(&mut buf) else {
            continue;
        };
        let Some((kind, seq, payload)) = unframe(&buf[..n]) else {
            state.lock().unwrap_or_else(|p| p.into_inner()).errors += 1;
            continue;
        };
        let send = |kind: u16, p: &[u8]| {
            let _ = socket.send_to(&frame(kind, seq, p), from);
        };
        if kind == TYPE_CONTROL && payload == [0x01] {
            send(TYPE_CONTROL_REPLY, &[0x01]);
            continue;
        }
        let mut st = state.lock().unwrap_or_else(|p| p.into_inner());
        let done = st.commands;
        let replies = match kind {
            TYPE_COMMAND | TYPE_INQUIRY => handle(&mut st, payload, kind == TYPE_INQUIRY),
            _ => {
                st.errors += 1;
                vec![Reply::Error {
                    socket: 0,
                    code: 0x02,
                }]
            }
        };
        if st.commands > done {
            trail
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .push((st.pan, st.tilt, st.zoom));
        }
        drop(st);
        for r in replies {
            send(TYPE_REPLY, &r.encode(ADDRESS));
        }
    }
}

/// A simulated EVI-D100 on the device side of a serial port (a
/// pseudo-terminal in tests): same behaviour as the UDP device.
pub struct SimViscaSerial {
    state: Arc<Mutex<HeadState>>,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

impl SimViscaSerial {
    /// Serves on `port` until dropped.
    pub fn start(mut port: Box<dyn serialport::SerialPort>) -> std::io::Result<Self> {
        let state = Arc::new(Mutex::new(HeadState::default()));
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (state, stop) = (Arc::clone(&state), Arc::clone(&stop));
            std::thread::Builder::new()
                .name("sim-visca-serial".into())
                .spawn(move || {
                    while !stop.load(Ordering::Relaxed) {
                        let Ok(p) = homeseek_ptz::serial::read_packet(
                            &mut port,
                            "sim",
                            "command",
                            Duration::from_millis(100),
                        ) else {
                            continue;
                        };
                        // Serial carries no type header: 8x 09 … is an inquiry.
                        let is_inquiry = p.get(1) == Some(&0x09);
                        let replies = handle(
                            &mut state.lock().unwrap_or_else(|e| e.into_inner()),
                            &p,
                            is_inquiry,
                        );
                        for r in replies {
                            let _ = std::io::Write::write_all(&mut port, &r.encode(ADDRESS));
                        }
                    }
                })?
        };
        Ok(Self {
            state,
            stop,
            thread: Some(thread),
        })
    }

    /// Its state now.
    pub fn state(&self) -> HeadState {
        *self.state.lock().unwrap_or_else(|p| p.into_inner())
    }
}

impl Drop for SimViscaSerial {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
