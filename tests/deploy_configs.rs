//! `deploy/check-configs.py` on the shipped router configs, and on a
//! gateway config that misses what the cloud link needs.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

fn check(files: &[&Path]) -> Output {
    Command::new("python3")
        .arg(root().join("deploy/check-configs.py"))
        .args(files)
        .output()
        .expect("python3 runs deploy/check-configs.py")
}

/// The shipped gateway config set no `enable_mtls`: zenoh's TLS client then
/// sends no certificate, and the cloud router drops the link ("peer sent
/// no certificates"), while the check passed it.
#[test]
fn regression_a_gateway_config_without_client_mtls_is_refused() {
    let shipped = root().join("deploy/zenohd/gateway.json5");
    let ok = check(&[&shipped, &root().join("deploy/zenohd/cloud.json5")]);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let text = std::fs::read_to_string(&shipped).unwrap();
    let line = "        enable_mtls: true,\n";
    assert_eq!(
        text.matches(line).count(),
        1,
        "the shipped file sets it once"
    );
    let dir = tempfile::tempdir().unwrap();
    let without = dir.path().join("gateway.json5");
    std::fs::write(&without, text.replace(line, "")).unwrap();
    let bad = check(&[&without]);
    assert_eq!(bad.status.code(), Some(1));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("transport/link/tls/enable_mtls must be true")
            && err.contains("peer sent no certificates"),
        "{err}"
    );
    // Nor may the client certificate be left out.
    std::fs::write(
        &without,
        text.replace(
            "connect_certificate: \"/etc/homeseek/tls/gateway.pem\",",
            "",
        ),
    )
    .unwrap();
    let bad = check(&[&without]);
    assert!(
        String::from_utf8_lossy(&bad.stderr)
            .contains("transport/link/tls/connect_certificate is not set"),
        "{}",
        String::from_utf8_lossy(&bad.stderr)
    );
}
