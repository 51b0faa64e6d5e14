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

use crate::ip::{
    frame, unframe, TYPE_COMMAND, TYPE_CONTROL, TYPE_CONTROL_REPLY, TYPE_INQUIRY, TYPE_REPLY,
};
use crate::visca::{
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

/// A running simulated camera.
pub struct SimVisca {
    addr: SocketAddr,
    state: Arc<Mutex<HeadState>>,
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
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (state, stop) = (Arc::clone(&state), Arc::clone(&stop));
            std::thread::Builder::new()
                .name("sim-visca".into())
                .spawn(move || serve(&socket, &state, &stop))?
        };
        Ok(Self {
            addr,
            state,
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
}

impl Drop for SimVisca {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn serve(socket: &UdpSocket, state: &Mutex<HeadState>, stop: &AtomicBool) {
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
        let reply = |r: Reply| send(TYPE_REPLY, &r.encode(ADDRESS));
        let mut st = state.lock().unwrap_or_else(|p| p.into_inner());
        match (kind, parse_incoming(payload)) {
            (TYPE_CONTROL, _) if payload == [0x01] => send(TYPE_CONTROL_REPLY, &[0x01]),
            (TYPE_COMMAND, Some(Incoming::Command(c))) => {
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
                    reply(Reply::Ack(1));
                    st.commands += 1;
                    reply(Reply::Completion {
                        socket: 1,
                        data: vec![],
                    });
                } else {
                    st.errors += 1;
                    reply(Reply::Error {
                        socket: 1,
                        code: 0x41,
                    });
                }
            }
            (TYPE_INQUIRY, Some(Incoming::Inquiry(q))) => {
                let data = match q {
                    Inquiry::PanTiltPosition => encode_pan_tilt(st.pan, st.tilt),
                    Inquiry::ZoomPosition => encode_zoom(st.zoom),
                };
                reply(Reply::Completion { socket: 0, data });
            }
            _ => {
                st.errors += 1;
                reply(Reply::Error {
                    socket: 0,
                    code: 0x02,
                });
            }
        }
    }
}
