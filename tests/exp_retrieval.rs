//! `homeseek experiments retrieval --small`: the retrieval experiment runs
//! end to end (rendered frames → detector → recogniser → store → the
//! interactive retrieval) and writes its CSV files, plots and summary.json
//! with consistent counts. (Timings are reported, never asserted.)

use std::path::Path;
use std::process::Command;

mod support;
use support::TempDir;

fn csv_rows(path: &Path) -> Vec<Vec<String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let rows: Vec<Vec<String>> = lines
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    for r in &rows {
        assert_eq!(r.len(), header.len(), "{}: {r:?}", path.display());
    }
    rows
}

#[test]
fn retrieval_small_writes_consistent_results() {
    let dir = TempDir::new("exp-retrieval");
    let map = Path::new(env!("CARGO_MANIFEST_DIR")).join("deploy/maps/lpr-1.toml");
    let o = Command::new(env!("CARGO_BIN_EXE_homeseek"))
        .args([
            "experiments",
            "retrieval",
            "--small",
            "--seed",
            "3",
            "--out",
        ])
        .arg(&dir.0)
        .arg("--map")
        .arg(&map)
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "{}\n{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
    for f in [
        "queries.csv",
        "sweep.csv",
        "table_4_5.csv",
        "sweep_rate.png",
        "sweep_crops.png",
        "running_rate.png",
        "summary.json",
    ] {
        let p = dir.0.join(f);
        assert!(p.exists(), "{f} missing");
        if f.ends_with(".png") {
            let b = std::fs::read(&p).unwrap();
            assert_eq!(&b[..8], b"\x89PNG\r\n\x1a\n", "{f} is not a PNG");
        }
    }
    let s: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.0.join("summary.json")).unwrap()).unwrap();
    let queries = s["queries"].as_u64().unwrap();
    assert!(queries >= 10, "{queries} queries");
    assert!(s["placements"].as_u64().unwrap() >= 20);
    for mode in ["without_feedback", "with_feedback"] {
        let m = &s[mode];
        assert_eq!(m["queries"].as_u64(), Some(queries), "{mode}");
        let correct = m["correct"].as_u64().unwrap();
        assert!(correct <= queries);
        let rate = m["rate"].as_f64().unwrap();
        assert!((rate - correct as f64 / queries as f64).abs() < 1e-9);
        let crops = m["crops_per_query"].as_f64().unwrap();
        assert!(crops.is_finite() && crops >= 0.0);
        // Nodes really reported events to the store.
        assert!(m["events"].as_u64().unwrap() > 0, "{mode}: no events");
        // A correct retrieval sends at least one crop.
        if correct > 0 {
            assert!(crops > 0.0);
        }
    }
    // The user's verdicts flowed only where feedback is on.
    assert_eq!(s["without_feedback"]["feedback_sent"].as_u64(), Some(0));
    assert!(s["with_feedback"]["feedback_sent"].as_u64().unwrap() > 0);
    assert!(s["targets"]["rate_met"].is_boolean());
    assert!(s["targets"]["crops_met"].is_boolean());
    // The nodes' settings the run used are said.
    assert_eq!(s["colour"], "light_adapted");
    assert_eq!(s["morph_px"], 1);

    // Every query of every configuration is in queries.csv, and sweep.csv
    // has one row per (TH_tag, feedback) agreeing with it.
    let sweep = csv_rows(&dir.0.join("sweep.csv"));
    assert_eq!(
        sweep.len(),
        6,
        "three TH_tag values, without and with feedback"
    );
    let q = csv_rows(&dir.0.join("queries.csv"));
    assert_eq!(q.len() as u64, 6 * queries);
    for row in &sweep {
        let mine: Vec<&Vec<String>> = q
            .iter()
            .filter(|r| r[0] == row[0] && r[1] == row[1])
            .collect();
        assert_eq!(mine.len().to_string(), row[2]);
        let ok = mine.iter().filter(|r| r[10] == "true").count();
        assert_eq!(ok.to_string(), row[3], "{row:?}");
        let crops: u64 = mine.iter().map(|r| r[7].parse::<u64>().unwrap()).sum();
        let per: f64 = row[5].parse().unwrap();
        assert!(
            (per - crops as f64 / queries as f64).abs() < 1e-3,
            "{row:?}"
        );
    }
    let table = csv_rows(&dir.0.join("table_4_5.csv"));
    assert_eq!(table.len(), 2);
    assert_eq!(table[0][0], "without_feedback");
    assert_eq!(table[1][0], "with_feedback");
}

#[test]
fn retrieval_refuses_a_detector_kernel_that_is_not_one() {
    let o = Command::new(env!("CARGO_BIN_EXE_homeseek"))
        .args(["experiments", "retrieval", "--small", "--morph-px", "2"])
        .output()
        .unwrap();
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--morph-px 2") && err.contains("morph_px"),
        "{err}"
    );
}
