//! `homeseek experiments single-agent`, run small: it writes its summary,
//! its residual curve and one row per trial and strategy.

mod support;

use support::*;

#[test]
fn the_single_agent_experiment_runs_small() {
    let dir = TempDir::new("single-agent");
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let o = run(
        &[
            "experiments",
            "single-agent",
            "--map",
            root.join("deploy/maps/lpr-1.toml").to_str().unwrap(),
            "--agent",
            root.join("deploy/agents/robot-ubot5.toml")
                .to_str()
                .unwrap(),
            "--object",
            "book",
            "--trials",
            "3",
            "--res-m",
            "0.2",
            "--limit-s",
            "900",
            "--out",
            dir.0.to_str().unwrap(),
        ],
        None,
    );
    assert!(
        o.status.success(),
        "{}\n{}",
        stdout(&o),
        String::from_utf8_lossy(&o.stderr)
    );
    let j: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path("summary.json")).unwrap()).unwrap();
    assert_eq!(j["map"], "lpr-1");
    assert_eq!(j["trials"], 3);
    assert_eq!(j["sensor"], "vision");
    for s in ["S1", "S2"] {
        assert!(j[s]["found"].as_u64().is_some(), "{s}: {j}");
        assert!(j[s]["false_finds"].as_u64().is_some(), "{s}: {j}");
    }
    let csv = std::fs::read_to_string(dir.path("residual.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows[0], "step_s,s1_mean_residual,s2_mean_residual");
    assert!(rows[1].starts_with("0,1.000000,1.000000"), "{}", rows[1]);
    assert_eq!(
        std::fs::read_to_string(dir.path("trials.csv"))
            .unwrap()
            .lines()
            .count(),
        1 + 3 * 2
    );
}
