//! The doctor's rules, on what a home could show it.

use homeseek_doctor::*;
use homeseek_keyexprs::agents::{AgentCaps, AgentKind};
use homeseek_keyexprs::edge::EdgeStatus;
use homeseek_keyexprs::{Id, StoreStats};

const NOW: u64 = 1_800_000_000_000_000_000;
const S: u64 = 1_000_000_000;

fn status(node: &str, available: bool, sent_ns: u64, free: u64) -> Timed<EdgeStatus> {
    let value = EdgeStatus {
        node: Id::new(node).unwrap(),
        stamp_ns: NOW - 60 * S,
        available,
        source: "/dev/video0".into(),
        reason: (!available).then(|| "no frames for 30 s".into()),
        frames: 10,
        skipped: 0,
        reopens: 0,
        placed: 0,
        taken: 0,
        pending: 0,
        wakes: 0,
        stored: 0,
        clusters: 0,
        th_tag: 0.3,
        energy_mj: 0.0,
        average_mw: 0.0,
        remaining: None,
        by_state: Vec::new(),
        sent_ns: Some(sent_ns),
        disk_free_bytes: Some(free),
        model_version: None,
        model_refused: None,
    };
    Timed {
        value,
        asked_ns: NOW,
        answered_ns: NOW + S / 100,
    }
}

fn caps(agent: &str, map: &str) -> AgentCaps {
    AgentCaps {
        agent: Id::new(agent).unwrap(),
        kind: AgentKind::Robot,
        sensors: vec!["camera".into()],
        map: map.into(),
        res_m: 0.1,
        nx: 0,
        ny: 0,
        layers: 0,
        visible: Vec::new(),
        speed_m_s: 0.5,
        hfov_deg: 60.0,
        busy: false,
        running: None,
        learned: None,
    }
}

fn healthy() -> Seen {
    Seen {
        home: "home".into(),
        gateways: vec!["gateway".into()],
        stats: Some(Ok(Timed {
            value: StoreStats {
                events: 3,
                tags: 2,
                sent_ns: Some(NOW),
                map: Some("lpr-1".into()),
                disk_free_bytes: Some(50 << 30),
                ..StoreStats::default()
            },
            asked_ns: NOW,
            answered_ns: NOW + S / 100,
        })),
        edges: vec!["cam-desk-a".into()],
        statuses: vec![status("cam-desk-a", true, NOW, 8 << 30)],
        agents: vec!["robot-ubot5".into()],
        caps: vec![caps("robot-ubot5", "lpr-1")],
        ..Seen::default()
    }
}

fn worst(f: &[Finding], about: &str) -> Level {
    f.iter()
        .filter(|f| f.about == about)
        .map(|f| f.level)
        .max()
        .unwrap_or_else(|| panic!("nothing about {about}: {f:#?}"))
}

#[test]
fn a_healthy_home_has_nothing_to_fix() {
    let f = judge(&healthy(), NOW);
    assert!(f.iter().all(|f| f.level == Level::Ok), "{f:#?}");
}

#[test]
fn each_problem_is_named_with_its_fix() {
    let mut seen = healthy();
    seen.gateways.push("gateway-2".into());
    seen.statuses = vec![status("cam-desk-a", false, NOW + 4 * S, 50 << 20)];
    seen.edges.push("cam-hall".into());
    seen.caps = vec![caps("robot-ubot5", "flat-2room")];
    let f = judge(&seen, NOW);
    assert_eq!(worst(&f, "gateway"), Level::Fail);
    assert_eq!(worst(&f, "camera cam-desk-a"), Level::Fail);
    assert_eq!(worst(&f, "camera cam-desk-a disk"), Level::Fail);
    assert_eq!(worst(&f, "camera cam-desk-a clock"), Level::Fail);
    assert_eq!(worst(&f, "camera cam-hall"), Level::Warn);
    assert_eq!(worst(&f, "agent robot-ubot5"), Level::Fail);
    assert!(f
        .iter()
        .filter(|f| f.level != Level::Ok)
        .all(|f| f.fix.is_some()));
    let text: Vec<String> = f.iter().map(|f| f.to_string()).collect();
    assert!(
        text.iter()
            .any(|t| t.contains("not delivering: no frames for 30 s")),
        "{text:#?}"
    );
}

#[test]
fn a_store_that_cannot_write_or_has_little_room_says_so() {
    let mut seen = healthy();
    if let Some(Ok(t)) = &mut seen.stats {
        t.value.write_error = Some("the disk is full".into());
        t.value.disk_free_bytes = Some(500 << 20);
        t.value.map = None;
        t.value.sent_ns = Some(NOW - 2 * S);
    }
    let f = judge(&seen, NOW);
    assert_eq!(worst(&f, "store"), Level::Fail);
    assert_eq!(worst(&f, "store disk"), Level::Warn);
    assert_eq!(worst(&f, "gateway clock"), Level::Warn);
    assert_eq!(worst(&f, "agent robot-ubot5"), Level::Warn);
    seen.gateways.clear();
    seen.stats = None;
    assert_eq!(worst(&judge(&seen, NOW), "gateway"), Level::Fail);
}

#[test]
fn skew_is_how_far_outside_the_question_and_answer_a_clock_is() {
    assert_eq!(skew_ns(5, 4, 6), 0);
    assert_eq!(skew_ns(1, 4, 6), 3);
    assert_eq!(skew_ns(10, 4, 6), 4);
}

#[test]
fn certificates_expired_or_close_to_it_are_found() {
    let mut seen = healthy();
    seen.certs = vec![
        Cert {
            path: "a.pem".into(),
            certs: Ok(vec![("CN=gateway".into(), NOW - 86_400 * S)]),
        },
        Cert {
            path: "b.pem".into(),
            certs: Ok(vec![("CN=cloud".into(), NOW + 10 * 86_400 * S)]),
        },
        Cert {
            path: "c.pem".into(),
            certs: Ok(vec![("CN=router".into(), NOW + 365 * 86_400 * S)]),
        },
        Cert {
            path: "d.pem".into(),
            certs: Err("No such file or directory".into()),
        },
    ];
    let f = judge(&seen, NOW);
    assert_eq!(worst(&f, "certificate a.pem"), Level::Fail);
    assert_eq!(worst(&f, "certificate b.pem"), Level::Warn);
    assert_eq!(worst(&f, "certificate c.pem"), Level::Ok);
    assert_eq!(worst(&f, "certificate d.pem"), Level::Fail);
}

#[test]
fn a_pem_certificate_gives_its_subject_and_expiry() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures");
    let certs = read_certs(&dir.join("homeseek-cloud.pem")).unwrap();
    // `openssl x509 -enddate`: notAfter=Dec 17 14:57:05 2036 GMT
    assert_eq!(
        certs,
        vec![("CN=homeseek-cloud".to_string(), 2_113_138_625 * S)]
    );
    assert!(read_certs(&dir.join("missing.pem")).is_err());
    assert!(
        read_certs(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("Cargo.toml")).is_err()
    );
}

#[test]
fn the_shipped_gateway_config_names_its_tls_files() {
    let cfg = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../example/homes/h-0example/router/router.json5");
    let files = tls_files(&cfg).unwrap();
    assert!(
        files.contains(&std::path::PathBuf::from("/etc/homeseek/tls/router/ca.pem")),
        "{files:?}"
    );
}
