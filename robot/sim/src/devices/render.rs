//! A simulated robot camera's picture on request: an HTTP server that
//! renders one frame of the simulated home for a base pose given in the
//! *robot's* frame, so that a robot simulated outside this process (the
//! ROS 2 robot test's Python robot) publishes what its camera would see.
//!
//! `GET /frame?x=X&y=Y&yaw=YAW[&format=jpeg|rgb8]`: X and Y in metres and
//! YAW in radians in the robot's frame, which lies in the home frame as
//! [`RenderScene::origin_m`] says (home = robot − origin, the convention
//! of `homeseek map import-ros`). The reply is a JPEG, or `rgb8` rows with
//! their size in `X-Width` and `X-Height`. A request that names no pose,
//! or one that is not a number, is answered 400 saying which.

use std::io::Write;
use std::net::{SocketAddr, TcpStream};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;

use homeseek_search::drive::{BaseCamera, Pose2};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

use crate::SimHome;

/// What the renderer shows, and from where.
#[derive(Clone)]
pub struct RenderScene {
    /// The home.
    pub home: Arc<SimHome>,
    /// The home frame's origin in the robot's frame, metres: a robot-frame
    /// point (x, y) is (x − origin_x, y − origin_y) in the home.
    pub origin_m: [f64; 2],
    /// The camera on the robot's base.
    pub camera: BaseCamera,
    /// Frame size, px.
    pub size_px: (u32, u32),
    /// Seed of the sensor noise.
    pub seed: u64,
}

/// A running render server.
pub struct SimRender {
    addr: SocketAddr,
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    served: Arc<AtomicU64>,
}

impl SimRender {
    /// Serves `scene` on `bind` (port 0 for a free one) until dropped.
    pub fn start(bind: &str, scene: RenderScene) -> std::io::Result<Self> {
        let stop = Arc::new(AtomicBool::new(false));
        let served = Arc::new(AtomicU64::new(0));
        let counted = served.clone();
        let (addr, thread) = super::serve_tcp(bind, "sim-render", stop.clone(), move |conn, n| {
            if serve(conn, &scene, n).is_ok() {
                counted.fetch_add(1, Ordering::Relaxed);
            }
        })?;
        Ok(Self {
            addr,
            stop,
            thread: Some(thread),
            served,
        })
    }

    /// Its frame URL (add the query).
    pub fn url(&self) -> String {
        format!("http://{}/frame", self.addr)
    }

    /// Requests answered.
    pub fn served(&self) -> u64 {
        self.served.load(Ordering::Relaxed)
    }
}

impl Drop for SimRender {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// What a request asked for.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Request {
    pose: Pose2,
    rgb8: bool,
}

/// The request line's query, or what is wrong with it.
fn parse(line: &str) -> Result<Request, String> {
    let mut parts = line.split_whitespace();
    let (Some("GET"), Some(target)) = (parts.next(), parts.next()) else {
        return Err(format!("`{}`: only GET /frame?… is served", line.trim()));
    };
    let (path, query) = target.split_once('?').unwrap_or((target, ""));
    if path != "/frame" {
        return Err(format!("{path}: only /frame is served"));
    }
    let mut v = [None; 3];
    let mut rgb8 = false;
    for pair in query.split('&').filter(|p| !p.is_empty()) {
        let (k, val) = pair.split_once('=').unwrap_or((pair, ""));
        let slot = match k {
            "x" => 0,
            "y" => 1,
            "yaw" => 2,
            "format" => {
                rgb8 = match val {
                    "jpeg" => false,
                    "rgb8" => true,
                    other => return Err(format!("format `{other}`: give jpeg or rgb8")),
                };
                continue;
            }
            other => return Err(format!("`{other}` is not x, y, yaw or format")),
        };
        let n = val
            .parse::<f64>()
            .ok()
            .filter(|n| n.is_finite())
            .ok_or_else(|| format!("{k} `{val}` is not a number"))?;
        v[slot] = Some(n);
    }
    let [Some(x_m), Some(y_m), Some(yaw_rad)] = v else {
        return Err("give x, y and yaw".into());
    };
    Ok(Request {
        pose: Pose2 { x_m, y_m, yaw_rad },
        rgb8,
    })
}

fn serve(conn: TcpStream, scene: &RenderScene, n: u64) -> std::io::Result<()> {
    let (first, mut out) = super::read_request(conn)?;
    let req = match parse(&first) {
        Ok(r) => r,
        Err(why) => {
            write!(
                out,
                "HTTP/1.0 400 Bad Request\r\nContent-Type: text/plain\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{why}",
                why.len()
            )?;
            return out.flush();
        }
    };
    let home = Pose2 {
        x_m: req.pose.x_m - scene.origin_m[0],
        y_m: req.pose.y_m - scene.origin_m[1],
        yaw_rad: req.pose.yaw_rad,
    };
    let (w, h) = scene.size_px;
    let view = scene.camera.view(home, w, h);
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(scene.seed ^ n);
    let frame = scene.home.scene.render(&view, &mut rng);
    let (kind, body) = if req.rgb8 {
        ("application/octet-stream", frame.rgb)
    } else {
        ("image/jpeg", super::frame_jpeg(&frame)?)
    };
    write!(
        out,
        "HTTP/1.0 200 OK\r\nContent-Type: {kind}\r\nContent-Length: {}\r\nX-Width: {}\r\nX-Height: {}\r\nConnection: close\r\n\r\n",
        body.len(),
        frame.width,
        frame.height
    )?;
    out.write_all(&body)?;
    out.flush()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_request_names_its_pose_and_format_or_is_refused_saying_what() {
        let r = parse("GET /frame?x=1.5&y=-2&yaw=0.25&format=rgb8 HTTP/1.0\r\n").unwrap();
        assert_eq!(
            (r.pose.x_m, r.pose.y_m, r.pose.yaw_rad, r.rgb8),
            (1.5, -2.0, 0.25, true)
        );
        assert!(!parse("GET /frame?x=0&y=0&yaw=0 HTTP/1.1").unwrap().rgb8);
        assert!(parse("GET /frame?x=0&y=0 HTTP/1.1")
            .unwrap_err()
            .contains("yaw"));
        assert!(parse("GET /frame?x=a&y=0&yaw=0 HTTP/1.1")
            .unwrap_err()
            .contains("x `a`"));
        assert!(parse("GET /frame?x=0&y=0&yaw=0&format=png HTTP/1.1")
            .unwrap_err()
            .contains("png"));
        assert!(parse("GET /stream HTTP/1.1")
            .unwrap_err()
            .contains("/stream"));
        assert!(parse("POST /frame HTTP/1.1").is_err());
    }
}
