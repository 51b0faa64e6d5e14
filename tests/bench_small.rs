//! The store benchmark, run small: it must count back every published event
//! and produce its report. (Timings are reported, never asserted.)

mod support;

use support::*;

#[test]
fn store_bench_runs_small_with_zero_loss() {
    let dir = TempDir::new("bench");
    let out = dir.path("bench.json");
    let o = run(
        &[
            "experiments",
            "store-bench",
            "--events",
            "3000",
            "--tags",
            "20",
            "--nodes",
            "7",
            "--queries",
            "200",
            "--clients",
            "4",
            "--out",
            out.to_str().unwrap(),
        ],
        None,
    );
    assert!(
        o.status.success(),
        "{}\n{}",
        stdout(&o),
        String::from_utf8_lossy(&o.stderr)
    );
    let j: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    assert_eq!(j["ingest"]["stored"], 3000);
    assert_eq!(j["ingest"]["lost"], 0);
    for side in ["store", "bare"] {
        for k in ["p50_us", "p99_us", "seq_per_s", "concurrent_per_s"] {
            let v = j[side][k].as_f64().unwrap();
            assert!(v.is_finite() && v > 0.0, "{side}.{k} = {v}");
        }
    }
    assert!(
        j["reply_bytes"].as_u64().unwrap() > 100,
        "the bare reply matches a real Location's size"
    );
}
