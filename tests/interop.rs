//! Interoperability: a Python client written from `keyexprs/WIRE.md` alone
//! (`tests/interop/client.py`, with the zenoh Python client and cbor2) drives
//! a real gateway, and the official `mcap` Python reader opens a recording.
//! Needs `pip install -r tests/interop/requirements.txt` (`.ci/run` does it).

mod support;

use std::process::Command;

use support::*;

fn python() -> String {
    std::env::var("PYTHON").unwrap_or_else(|_| "python3".into())
}

fn require_python_packages() {
    let o = Command::new(python())
        .args(["-c", "import zenoh, cbor2, mcap"])
        .output()
        .expect("python3 must be installed for the interoperability tests");
    assert!(
        o.status.success(),
        "the interoperability tests need the Python packages of tests/interop/requirements.txt \
         (pip install -r tests/interop/requirements.txt): {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

fn root() -> std::path::PathBuf {
    std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn a_python_client_speaks_the_documented_contract() {
    require_python_packages();
    let o = Command::new(python())
        .arg(root().join("tests/interop/client.py"))
        .args(["--homeseek", BIN])
        .output()
        .unwrap();
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{out}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(out.contains(" passed, 0 failed"), "{out}");
}

#[test]
fn the_official_mcap_reader_opens_a_recording() {
    require_python_packages();
    let dir = TempDir::new("mcap-py");
    let rec = dir.path("demo.mcap");
    let o = run(
        &[
            "--home",
            "mcaphome",
            "demo",
            "--record",
            rec.to_str().unwrap(),
        ],
        None,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = Command::new(python())
        .arg(root().join("tests/interop/read_mcap.py"))
        .arg(&rec)
        .args(["--expect-min", "11"])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}
