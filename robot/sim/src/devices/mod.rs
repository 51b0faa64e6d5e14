//! Simulated devices that speak the real protocols, so the real drivers
//! are tested against them and simulated agents drive them through the same
//! code path: an EVI-D100 PTZ head answering VISCA ([`ptz`]), the picture
//! of a camera on that head as an MJPEG stream over HTTP ([`stream`]), a
//! UHF reader answering LLRP ([`rfid`]), and a robot's camera rendered on
//! request for a robot simulated in another process ([`render`]).

use std::io::{BufRead, BufReader, Read};
use std::net::{SocketAddr, TcpListener, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

pub mod ptz;
pub mod render;
pub mod rfid;
pub mod stream;

/// The longest request line or header a simulated device reads, bytes.
const MAX_LINE: u64 = 8 * 1024;

/// Reads an HTTP request on `conn` (blocking, 5 s timeouts) up to its
/// blank line; its first line, and the connection to answer on.
pub(crate) fn read_request(conn: TcpStream) -> std::io::Result<(String, TcpStream)> {
    conn.set_nonblocking(false)?;
    conn.set_write_timeout(Some(Duration::from_secs(5)))?;
    conn.set_read_timeout(Some(Duration::from_secs(5)))?;
    let mut reader = BufReader::new(conn.try_clone()?);
    let mut line = |buf: &mut String| {
        buf.clear();
        (&mut reader).take(MAX_LINE).read_line(buf)
    };
    let mut first = String::new();
    line(&mut first)?;
    let mut header = String::new();
    while line(&mut header)? != 0 && header != "\r\n" && header != "\n" {}
    Ok((first, conn))
}

/// A rendered frame as JPEG (quality 90).
pub(crate) fn frame_jpeg(frame: &homeseek_search::camera::Frame) -> std::io::Result<Vec<u8>> {
    homeseek_dualcam::image::bgr_from_rgb(frame.width, frame.height, &frame.rgb)
        .and_then(|bgr| homeseek_dualcam::image::jpeg(&bgr, 90))
        .map_err(|e| std::io::Error::other(e.to_string()))
}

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
