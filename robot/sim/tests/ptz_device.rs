//! The VISCA/IP driver against the simulated EVI-D100 on a UDP socket.

use std::net::UdpSocket;
use std::time::Duration;

use homeseek_ptz::ip::{frame, unframe, LinkError, ViscaIp, TYPE_COMMAND, TYPE_REPLY};
use homeseek_ptz::visca::ViscaError;
use homeseek_ptz::{PtzHead, ViscaHead};
use homeseek_sim::devices::ptz::SimVisca;

fn head(sim: &SimVisca) -> ViscaHead<ViscaIp> {
    ViscaHead::new(ViscaIp::connect(sim.addr(), Duration::from_secs(2)).unwrap())
}

#[test]
fn the_driver_moves_and_reads_back_the_head() {
    let sim = SimVisca::start("127.0.0.1:0").unwrap();
    let mut h = head(&sim);
    h.move_to(42.5, -12.0, 0.5, 300.0).unwrap();
    let (p, t, z) = h.position().unwrap();
    assert!((p - 42.5).abs() < 0.1 && (t + 12.0).abs() < 0.1, "{p} {t}");
    assert!((z - 0.5).abs() < 1e-3);
    let st = sim.state();
    assert_eq!((st.pan, st.tilt, st.zoom), (612, -173, 0x2000));
    assert_eq!(st.commands, 2);
}

#[test]
fn out_of_range_moves_are_refused_before_sending() {
    let sim = SimVisca::start("127.0.0.1:0").unwrap();
    let mut h = head(&sim);
    match h.move_to(140.0, 0.0, 0.0, 100.0) {
        Err(LinkError::Visca(ViscaError::Range { field, .. })) => assert_eq!(field, "pan_deg"),
        other => panic!("{other:?}"),
    }
    assert!(h.move_to(0.0, 0.0, 1.5, 100.0).is_err());
    assert_eq!(sim.state().commands, 0);
}

#[test]
fn the_device_answers_garbage_with_camera_errors() {
    let sim = SimVisca::start("127.0.0.1:0").unwrap();
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    s.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    // A well-framed packet that is not a VISCA command it knows: syntax error.
    s.send_to(
        &frame(TYPE_COMMAND, 7, &[0x81, 0x01, 0x7E, 0x01, 0xFF]),
        sim.addr(),
    )
    .unwrap();
    let mut buf = [0u8; 64];
    let (n, _) = s.recv_from(&mut buf).unwrap();
    let (kind, seq, payload) = unframe(&buf[..n]).unwrap();
    assert_eq!((kind, seq), (TYPE_REPLY, 7));
    assert_eq!(payload, &[0x90, 0x60, 0x02, 0xFF]);
    // An absolute move beyond the head's limits (pan 0x0700): not executable.
    let p = [
        0x81, 0x01, 0x06, 0x02, 0x18, 0x14, 0x0, 0x7, 0x0, 0x0, 0x0, 0x0, 0x0, 0x0, 0xFF,
    ];
    s.send_to(&frame(TYPE_COMMAND, 8, &p), sim.addr()).unwrap();
    let (n, _) = s.recv_from(&mut buf).unwrap();
    assert_eq!(unframe(&buf[..n]).unwrap().2, &[0x90, 0x61, 0x41, 0xFF]);
    // Truncated datagrams are dropped and counted; the device keeps serving.
    s.send_to(&[0x01, 0x00, 0x00], sim.addr()).unwrap();
    let mut h = head(&sim);
    h.move_to(-100.0, 25.0, 0.0, 50.0).unwrap();
    assert_eq!(h.position().unwrap().0, -100.0);
    assert!(sim.state().errors >= 3);
}

#[test]
fn a_silent_camera_times_out_with_a_clear_error() {
    let mute = UdpSocket::bind("127.0.0.1:0").unwrap();
    match ViscaIp::connect(mute.local_addr().unwrap(), Duration::from_millis(200)) {
        Err(LinkError::Timeout { what, .. }) => assert_eq!(what, "sequence reset"),
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("connected to nothing"),
    }
}

#[test]
fn the_driver_works_over_a_serial_line_too() {
    use homeseek_ptz::serial::ViscaSerial;
    use homeseek_sim::devices::ptz::SimViscaSerial;
    let (host, device) = serialport::TTYPort::pair().expect("a pseudo-terminal pair");
    let sim = SimViscaSerial::start(Box::new(device)).unwrap();
    let mut h = ViscaHead::new(ViscaSerial::from_port(
        Box::new(host),
        "pty",
        Duration::from_secs(2),
    ));
    h.move_to(-30.0, 10.0, 0.25, 100.0).unwrap();
    let (p, t, z) = h.position().unwrap();
    assert!(
        (p + 30.0).abs() < 0.1 && (t - 10.0).abs() < 0.1 && (z - 0.25).abs() < 1e-3,
        "{p} {t} {z}"
    );
    assert_eq!(sim.state().commands, 2);
    assert!(matches!(
        h.move_to(0.0, 40.0, 0.0, 100.0),
        Err(LinkError::Visca(_))
    ));
}

/// The simulated camera's picture: an MJPEG stream over HTTP that OpenCV's
/// `VideoCapture` opens as it would an IP camera's, showing where the head
/// points now.
#[test]
fn the_stream_opens_in_opencv_and_follows_the_head() {
    use homeseek_dualcam::source::{CaptureSource, FrameSource, SourceSpec};
    use homeseek_search::map::HomeMap;
    use homeseek_search::objects::Catalogue;
    use homeseek_search::ptz::{MountPose, PtzGeometry, ZoomTable};
    use homeseek_sim::devices::stream::{SimStream, StreamScene};
    use homeseek_sim::SimHome;
    use opencv::prelude::*;

    let deploy = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy");
    let map = HomeMap::load(&deploy.join("maps/lpr-1.toml")).unwrap();
    let cat = Catalogue::load(&deploy.join("objects/catalogue.toml")).unwrap();
    let m = map.camera_mounts[0].clone();
    let sim = SimVisca::start("127.0.0.1:0").unwrap();
    let stream = SimStream::start(
        "127.0.0.1:0",
        StreamScene {
            home: std::sync::Arc::new(SimHome::new(map, cat)),
            geometry: PtzGeometry::new(
                &MountPose::new([m.x_m, m.y_m, m.z_m], 0.8, -0.8),
                ZoomTable::linear(60.0, 6.6),
            ),
            head: sim.watch(),
            size_px: (160, 120),
            fps: 10.0,
            seed: 1,
        },
    )
    .unwrap();
    let mut src =
        CaptureSource::open(SourceSpec::parse(&stream.url()).unwrap(), Box::new(|| 1)).unwrap();
    let first = src.next().unwrap().unwrap();
    assert_eq!(homeseek_dualcam::image::size_px(&first.bgr), [160, 120]);
    let bytes = |m: &opencv::core::Mat| m.data_bytes().unwrap().to_vec();
    let before = bytes(&first.bgr);
    sim.set(60.0, 20.0, 0.0);
    let mut changed = false;
    for _ in 0..100 {
        let f = src.next().unwrap().unwrap();
        let now = bytes(&f.bgr);
        let mean_diff = now
            .iter()
            .zip(&before)
            .map(|(a, b)| (i32::from(*a) - i32::from(*b)).abs() as f64)
            .sum::<f64>()
            / now.len() as f64;
        if mean_diff > 6.0 {
            changed = true;
            break;
        }
    }
    assert!(changed, "the stream did not follow the head");
}
