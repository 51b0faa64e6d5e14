//! The store benchmark, run small: it must count back every published event
//! and produce its report. (Timings are reported, never asserted.)
//!
//! The store under test is the `homeseek` binary's `gateway` command: it is
//! taken from beside this crate's `homeseek-bare-queryable` (the same
//! target folder), where `cargo test --workspace` builds both.

use std::path::PathBuf;

use homeseek_experiments::store_bench::{self, Programs, StoreBenchArgs};

fn homeseek() -> PathBuf {
    let bare = PathBuf::from(env!("CARGO_BIN_EXE_homeseek-bare-queryable"));
    let exe = bare.with_file_name(format!("homeseek{}", std::env::consts::EXE_SUFFIX));
    assert!(
        exe.is_file(),
        "{} is not built: the benchmark measures its `gateway` command; run `cargo build -p homeseek` (or `cargo test --workspace`)",
        exe.display()
    );
    exe
}

#[test]
fn store_bench_runs_small_with_zero_loss() {
    let dir = std::env::temp_dir().join(format!("homeseek-bench-small-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("bench.json");
    let args = StoreBenchArgs {
        events: 3000,
        tags: 20,
        nodes: 7,
        queries: 200,
        clients: 4,
        seed: 7,
        db: None,
        out: Some(out.clone()),
        bare_queryable: None,
    };
    let programs = Programs {
        gateway: homeseek(),
        bare: PathBuf::from(env!("CARGO_BIN_EXE_homeseek-bare-queryable")),
    };
    let runtime = tokio::runtime::Runtime::new().unwrap();
    runtime
        .block_on(store_bench::run(&args, &programs))
        .unwrap();
    let j: serde_json::Value = serde_json::from_slice(&std::fs::read(&out).unwrap()).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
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

#[test]
fn programs_beside_names_the_build_command_when_the_bare_queryable_is_absent() {
    let dir = std::env::temp_dir().join(format!("homeseek-bench-absent-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let err = Programs::beside(dir.join("homeseek"), None)
        .unwrap_err()
        .to_string();
    let _ = std::fs::remove_dir_all(&dir);
    assert!(err.contains(store_bench::BUILD_BARE_QUERYABLE), "{err}");
}
