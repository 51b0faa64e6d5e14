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
