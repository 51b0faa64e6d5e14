//! A simulated PTZ camera's picture: an MJPEG stream over HTTP (the
//! `multipart/x-mixed-replace` stream many IP cameras serve, which OpenCV's
//! `VideoCapture` opens like an RTSP URL), each frame rendered from the
//! simulated home through the head's position *now* — read from the
//! simulated VISCA device — and the head's true mount. A real agent points
//! its stream URL here and its VISCA link at the device, and sees what a
//! camera on that mount would.

use std::io::Write;
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use homeseek_search::ptz::PtzGeometry;
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

use super::ptz::HeadWatch;
use crate::SimHome;

/// What the stream shows.
#[derive(Clone)]
pub struct StreamScene {
    /// The home.
    pub home: Arc<SimHome>,
    /// The head's true mount and lens.
    pub geometry: PtzGeometry,
    /// Where the head is.
    pub head: HeadWatch,
    /// Frame size, px.
    pub size_px: (u32, u32),
    /// Frames a second.
    pub fps: f64,
    /// Seed of the sensor noise.
    pub seed: u64,
}

/// A running stream server.
pub struct SimStream {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
}

const BOUNDARY: &str = "homeseekframe";

impl SimStream {
    /// Serves `scene` on `bind` (port 0 for a free one) until dropped.
    pub fn start(bind: &str, scene: StreamScene) -> std::io::Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let s2 = stop.clone();
        let (addr, thread) = super::serve_tcp(bind, "sim-stream", stop.clone(), move |conn, n| {
            let _ = serve(conn, &scene, &s2, n);
        })?;
        Ok(Self {
            addr,
            stop,
            thread: Some(thread),
        })
    }

    /// Its URL.
    pub fn url(&self) -> String {
        format!("http://{}/stream.mjpg", self.addr)
    }
}

impl Drop for SimStream {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// One frame of the scene as JPEG, through the head as it is now.
pub fn render_jpeg(scene: &StreamScene, rng: &mut Xoshiro256PlusPlus) -> Option<Vec<u8>> {
    let (pan, tilt, zoom) = scene.head.position();
    let view = scene.geometry.view(
        pan.to_radians(),
        tilt.to_radians(),
        zoom,
        scene.size_px.0,
        scene.size_px.1,
    );
    super::frame_jpeg(&scene.home.scene.render(&view, rng)).ok()
}

fn serve(conn: TcpStream, scene: &StreamScene, stop: &AtomicBool, n: u64) -> std::io::Result<()> {
    // The request: its line and headers, up to the blank line.
    let (_, mut out) = super::read_request(conn)?;
    write!(
        out,
        "HTTP/1.0 200 OK\r\nContent-Type: multipart/x-mixed-replace; boundary={BOUNDARY}\r\nCache-Control: no-cache\r\nConnection: close\r\n\r\n"
    )?;
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(scene.seed ^ n);
    let period = Duration::from_secs_f64(1.0 / scene.fps.clamp(0.5, 60.0));
    while !stop.load(Ordering::Relaxed) {
        let started = std::time::Instant::now();
        if let Some(jpeg) = render_jpeg(scene, &mut rng) {
            write!(
                out,
                "--{BOUNDARY}\r\nContent-Type: image/jpeg\r\nContent-Length: {}\r\n\r\n",
                jpeg.len()
            )?;
            out.write_all(&jpeg)?;
            out.write_all(b"\r\n")?;
            out.flush()?;
        }
        std::thread::sleep(period.saturating_sub(started.elapsed()));
    }
    Ok(())
}
