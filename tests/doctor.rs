//! `homeseek doctor` on a real home: a gateway with its map, a simulated
//! robot on another map, and a camera node whose camera is not delivering.

mod support;

use std::time::Duration;

use homeseek_keyexprs::edge::EdgeStatus;
use homeseek_keyexprs::keys::{edge_role, EdgeStatusKey, NodeAliveKey};
use support::*;

const T: Duration = Duration::from_secs(10);

#[tokio::test(flavor = "multi_thread")]
async fn doctor_names_what_to_fix_in_a_running_home() {
    let dir = TempDir::new("doctor");
    let gw = GatewayProc::start_with(
        &dir,
        "home",
        free_port(),
        &dir.path("g.db"),
        &["--map", "deploy/maps/lpr-1.toml"],
    );
    let s = session(&[gw.port]).await;
    wait_for_role(&s, "home", "gateway", T).await;
    // The robot searches another home's map.
    let _sim = spawn_sim(
        &dir,
        &gw,
        &[
            "--map",
            "deploy/maps/flat-2room.toml",
            "--agent",
            "deploy/agents/robot-ubot5.toml@1.5,2.8",
        ],
    );
    wait_for_agents(&s, "home", 1).await;
    // A camera node that is alive but whose camera delivers nothing.
    let node = id("cam-hall");
    let _token = s
        .liveliness()
        .declare_token(NodeAliveKey::new(id("home"), edge_role(), node.clone()).to_string())
        .await
        .unwrap();
    let key = EdgeStatusKey::new(id("home"), node.clone()).to_string();
    let status = EdgeStatus {
        node,
        stamp_ns: now(),
        available: false,
        source: "/dev/video2".into(),
        reason: Some("the camera gave no frame for 30 s".into()),
        frames: 0,
        skipped: 0,
        reopens: 3,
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
        sent_ns: Some(now()),
        disk_free_bytes: Some(20 << 30),
        model_version: None,
        model_refused: None,
    };
    let reply_key = key.clone();
    let _status = s
        .declare_queryable(&key)
        .callback(move |q| {
            homeseek_zenoh::reply(&q, &reply_key, &status).unwrap();
        })
        .await
        .unwrap();
    let mut args = gw.cli_flags();
    args.extend(
        [
            "doctor",
            "--tls-config",
            "deploy/example/homes/h-0example/router/router.json5",
        ]
        .map(String::from),
    );
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = run(&refs, None);
    let text = stdout(&out);
    assert_eq!(out.status.code(), Some(1), "{text}");
    for line in [
        "ok    store: answers and writes",
        "ok    store disk: ",
        "ok    gateway clock: its clock agrees",
        "FAIL  camera cam-hall: not delivering: the camera gave no frame for 30 s",
        "fix: check its camera and source `/dev/video2`",
        "ok    camera cam-hall clock",
        "FAIL  agent robot-ubot5: searches map flat-2room, but the gateway says places with map lpr-1",
        "FAIL  certificate /etc/homeseek/tls/router/ca.pem: cannot be read",
    ] {
        assert!(text.contains(line), "no `{line}` in:\n{text}");
    }
    assert!(!text.contains("gateways of home"), "one gateway: {text}");
}
