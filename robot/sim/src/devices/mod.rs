//! Simulated devices that speak the real protocols, so the real drivers
//! are tested against them and simulated agents drive them through the same
//! code path: an EVI-D100 PTZ head answering VISCA ([`ptz`]), the picture
//! of a camera on that head as an MJPEG stream over HTTP ([`stream`]), a
//! UHF reader answering LLRP ([`rfid`]), and a robot's camera rendered on
//! request for a robot simulated in another process ([`render`]).

use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

pub mod ptz;
pub mod render;
pub mod rfid;
pub mod stream;

/// Listens on `bind` (port 0 for a free one) on a thread named `name`
/// until `stop`, handing each connection, with its number from 1, to
/// `serve` on a thread of its own; where it listens, and its thread.
pub(crate) fn serve_tcp<F>(
    bind: &str,
    name: &str,
    stop: Arc<AtomicBool>,
    serve: F,
) -> std::io::Result<(SocketAddr, JoinHandle<()>)>
where
    F: Fn(TcpStream, u64) + Clone + Send + 'static,
{
    let listener = TcpListener::bind(bind)?;
    listener.set_nonblocking(true)?;
    let addr = listener.local_addr()?;
    let client = format!("{name}-client");
    let thread = std::thread::Builder::new()
        .name(name.into())
        .spawn(move || {
            let mut n = 0u64;
            while !stop.load(Ordering::Relaxed) {
                match listener.accept() {
                    Ok((conn, _)) => {
                        n += 1;
                        let serve = serve.clone();
                        let _ = std::thread::Builder::new()
                            .name(client.clone())
                            .spawn(move || serve(conn, n));
                    }
                    Err(_) => std::thread::sleep(Duration::from_millis(5)),
                }
            }
        })?;
    Ok((addr, thread))
}
