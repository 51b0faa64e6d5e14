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

fn bench_small(mix: &str) -> serde_json::Value {
    let dir =
        std::env::temp_dir().join(format!("homeseek-bench-small-{mix}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("bench.json");
    let args = StoreBenchArgs {
        events: 3000,
        tags: 20,
        nodes: 7,
        queries: 200,
        clients: 4,
        seed: 7,
        // Its own store: the two mixes run at once in one test process.
        db: Some(dir.join("bench.db")),
        out: Some(out.clone()),
        bare_queryable: None,
        mix: mix.into(),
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
    j
}

#[test]
fn store_bench_runs_small_with_zero_loss() {
    let j = bench_small("simple");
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
    // The gateway's own memory, read from /proc.
    let peak = j["memory"]["peak_bytes"].as_u64().unwrap();
    assert!(peak > 1 << 20, "{}", j["memory"]);
    assert!(j["memory"]["peak_after_ingest_bytes"].as_u64().unwrap() <= peak);
}

#[test]
fn store_bench_realistic_mix_merges_and_counts_every_sighting() {
    let j = bench_small("realistic");
    assert_eq!(
        (j["ingest"]["stored"].as_u64(), j["ingest"]["lost"].as_u64()),
        (Some(3000), Some(0))
    );
    assert_eq!(j["mix"], "realistic");
    let merged = j["ingest"]["merges"].as_u64().unwrap();
    assert!(
        merged > 300,
        "a third of the sightings come in pairs: {merged} merges"
    );
    assert!(j["ingest"]["feedback"].as_u64().unwrap() > 0, "{j}");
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
