//! `homeseek experiments cloud-workers`, small: two worker processes, three
//! homes; every crop answered, the right tag for the photos the history
//! holds, none lost when a worker is killed under load.

mod support;

use support::*;

#[test]
fn the_worker_benchmark_answers_every_crop_and_loses_none_to_a_killed_worker() {
    let dir = TempDir::new("exp-cloud-workers");
    let out = dir.path("out");
    let o = run(
        &[
            "experiments",
            "cloud-workers",
            "--out",
            out.to_str().unwrap(),
            "--requests",
            "6",
            "--in-flight",
            "2",
            "--max-workers",
            "2",
            "--try-timeout-s",
            "30",
        ],
        None,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = std::fs::read_to_string(out.join("summary.json")).unwrap();
    let s: serde_json::Value = serde_json::from_str(&text).unwrap();
    let runs = s["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 2);
    for r in runs {
        assert_eq!(r["answered"], 18, "{r}");
        assert_eq!(r["lost"], 0, "{r}");
        // Four crop photos in turn; the history holds all four objects.
        assert!(r["right"].as_u64().unwrap() >= 14, "{r}");
        assert!(r["p99_ms"].as_f64().unwrap() >= r["p50_ms"].as_f64().unwrap());
    }
    // With two workers, both take crops (rendezvous hashing spreads them).
    let per = runs[1]["per_worker"].as_array().unwrap();
    assert!(per.iter().all(|n| n.as_u64().unwrap() > 0), "{per:?}");
    let k = &s["kill"];
    assert_eq!(
        (k["answered"].as_u64(), k["lost"].as_u64()),
        (Some(18), Some(0)),
        "{k}"
    );
    assert_eq!(s["killed"], "w1");
    assert!(
        !out.join("data").exists(),
        "the benchmark's history is removed"
    );
    let csv = std::fs::read_to_string(out.join("workers.csv")).unwrap();
    assert_eq!(csv.lines().count(), 3);
}
