//! The shipped example deployment (`deploy/example/`) is exactly what
//! `homeseek deploy` generates from its plan, so the configurations that
//! `tests/deploy_routers.rs` starts in real routers are the shipped ones'
//! kind, rule for rule.

use std::path::PathBuf;

use homeseek_deploy::render::bundle_files;
use homeseek_deploy::Deployment;

fn example() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("deploy/example")
}

#[test]
fn the_shipped_example_is_what_homeseek_deploy_generates() {
    let dir = example();
    let plan =
        Deployment::from_json(&std::fs::read_to_string(dir.join("deployment.json")).unwrap())
            .unwrap();
    let files = bundle_files(&plan, &dir.display().to_string());
    assert!(files.iter().any(|f| f.path == "cloud/router/router.json5"));
    for f in files {
        let shipped = std::fs::read_to_string(dir.join(&f.path))
            .unwrap_or_else(|e| panic!("deploy/example/{}: {e}", f.path));
        assert!(
            shipped == f.text,
            "deploy/example/{} is not what the plan generates: run `homeseek deploy render --dir deploy/example`",
            f.path
        );
    }
}

/// The shipped gateway config set no `enable_mtls`: zenoh's TLS client then
/// sent no certificate, and the cloud router dropped the link ("peer sent
/// no certificates"), while a syntax check passed it. Every generated
/// configuration that dials with a certificate sets it.
#[test]
fn regression_a_gateway_config_without_client_mtls_is_refused() {
    let dir = example();
    let plan =
        Deployment::from_json(&std::fs::read_to_string(dir.join("deployment.json")).unwrap())
            .unwrap();
    for f in bundle_files(&plan, "/x")
        .iter()
        .filter(|f| f.path.ends_with(".json5"))
    {
        let v: serde_json::Value = serde_json::from_str(
            &f.text
                .lines()
                .filter(|l| !l.starts_with("//"))
                .collect::<Vec<_>>()
                .join("\n"),
        )
        .unwrap();
        let tls = &v["transport"]["link"]["tls"];
        if tls.get("connect_certificate").is_some() || tls.get("listen_certificate").is_some() {
            assert_eq!(tls["enable_mtls"], true, "{}", f.path);
        }
        assert_eq!(
            v["scouting"]["multicast"]["enabled"], false,
            "{}: no multicast scouting",
            f.path
        );
    }
}

/// The shipped example's own router configurations, run in real routers:
/// only what names this machine changes (the certificate files, issued
/// here for the example's CNs, and loopback endpoints); the link must come
/// up and carry what crosses, and not a scene.
#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn the_shipped_example_links_up_on_real_routers() {
    use homeseek_deploy::{Ca, Usage};
    use std::time::{Duration, Instant};

    let tmp = tempfile::tempdir().unwrap();
    let now_s = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_secs();
    let ca = Ca::generate("test CA", now_s).unwrap();
    let home_ca = Ca::generate("test home CA", now_s).unwrap();
    let issue = |ca: &Ca, name: &str, cn: &str, sans: &[&str], usage: Usage| {
        let d = tmp.path().join(name);
        std::fs::create_dir_all(&d).unwrap();
        let sans: Vec<String> = sans.iter().map(|s| s.to_string()).collect();
        let i = ca.issue(cn, &sans, usage, now_s).unwrap();
        std::fs::write(d.join("ca.pem"), ca.cert_pem()).unwrap();
        std::fs::write(d.join("cert.pem"), &i.cert_pem).unwrap();
        std::fs::write(d.join("key.pem"), &i.key_pem).unwrap();
        d
    };
    let cloud_tls = issue(
        &ca,
        "cloud",
        "homeseek-cloud",
        &["localhost"],
        Usage::Server,
    );
    let gw_tls = issue(
        &home_ca,
        "gateway",
        "h-0example.gateway.gateway",
        &[],
        Usage::Client,
    );
    // The home router: one key, a certificate from each CA, trusting both.
    let home_tls = tmp.path().join("home");
    std::fs::create_dir_all(&home_tls).unwrap();
    let (csr, key) = homeseek_deploy::pki::request("h-0example").unwrap();
    let to_cloud = ca
        .sign_request(&csr, "h-0example", &[], Usage::Client, now_s)
        .unwrap();
    let to_home = home_ca
        .sign_request(
            &csr,
            "h-0example",
            &["localhost".into()],
            Usage::Server,
            now_s,
        )
        .unwrap();
    std::fs::write(
        home_tls.join("ca.pem"),
        format!("{}{}", home_ca.cert_pem(), ca.cert_pem()),
    )
    .unwrap();
    std::fs::write(home_tls.join("cert.pem"), to_cloud).unwrap();
    std::fs::write(home_tls.join("listen-cert.pem"), to_home).unwrap();
    std::fs::write(home_tls.join("key.pem"), key).unwrap();
    let free = || {
        std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port()
    };
    let (cloud_port, services_port, lan_port) = (free(), free(), free());
    let load = |rel: &str, tls: &std::path::Path, listen: &str, connect: &str| {
        let mut c = zenoh::Config::from_file(example().join(rel)).unwrap();
        // Each file the configuration names, from this test's folder.
        for k in [
            "root_ca_certificate",
            "listen_certificate",
            "listen_private_key",
            "connect_certificate",
            "connect_private_key",
        ] {
            let key = format!("transport/link/tls/{k}");
            let Ok(v) = c.get_json(&key) else { continue };
            let Ok(serde_json::Value::String(path)) = serde_json::from_str(&v) else {
                continue;
            };
            let name = std::path::Path::new(&path).file_name().unwrap().to_owned();
            c.insert_json5(&key, &format!("\"{}\"", tls.join(name).display()))
                .unwrap();
        }
        c.insert_json5("listen/endpoints", listen).unwrap();
        c.insert_json5("connect/endpoints", connect).unwrap();
        c
    };
    let cloud = zenoh::open(load(
        "cloud/router/router.json5",
        &cloud_tls,
        &format!("[\"tls/127.0.0.1:{cloud_port}\", \"tcp/127.0.0.1:{services_port}\"]"),
        "[]",
    ))
    .await
    .unwrap();
    let home = zenoh::open(load(
        "homes/h-0example/router/router.json5",
        &home_tls,
        &format!("[\"tls/127.0.0.1:{lan_port}\"]"),
        &format!("[\"tls/localhost:{cloud_port}\"]"),
    ))
    .await
    .unwrap();
    let gateway = zenoh::open(load(
        "homes/h-0example/devices/gateway/client.json5",
        &gw_tls,
        "[]",
        &format!("[\"tls/localhost:{lan_port}\"]"),
    ))
    .await
    .unwrap();
    let service = zenoh::open(load(
        "cloud/service/client.json5",
        &cloud_tls,
        "[]",
        &format!("[\"tcp/127.0.0.1:{services_port}\"]"),
    ))
    .await
    .unwrap();
    let _book = gateway
        .declare_queryable("homeseek/h-0example/objects/book")
        .callback(|q| {
            let _ = zenoh::Wait::wait(q.reply(q.key_expr().clone(), b"here".to_vec()));
        })
        .await
        .unwrap();
    let _scene = gateway
        .declare_queryable("homeseek/h-0example/edge/desk/image/1")
        .callback(|q| {
            let _ = zenoh::Wait::wait(q.reply(q.key_expr().clone(), b"scene".to_vec()));
        })
        .await
        .unwrap();
    let ask = |key: &'static str| {
        let service = service.clone();
        async move {
            let r = service
                .get(key)
                .timeout(Duration::from_millis(1500))
                .await
                .unwrap();
            let mut got = Vec::new();
            while let Ok(x) = r.recv_async().await {
                if let Ok(s) = x.result() {
                    got.push(s.payload().to_bytes().into_owned());
                }
            }
            got
        }
    };
    let until = Instant::now() + Duration::from_secs(30);
    while ask("homeseek/h-0example/objects/book").await != vec![b"here".to_vec()] {
        assert!(
            Instant::now() < until,
            "the shipped routers' link never carried a get to the home"
        );
    }
    assert!(
        ask("homeseek/h-0example/edge/desk/image/1")
            .await
            .is_empty(),
        "a scene crossed"
    );
    for s in [service, gateway, home, cloud] {
        s.close().await.unwrap();
    }
}
