//! `homeseek experiments multi-agent`, run small: it writes its summary,
//! one row per placement and team size, the residual curves and the time
//! against team size.

mod support;

use support::*;

#[test]
fn the_multi_agent_experiment_runs_small() {
    let dir = TempDir::new("multi-agent");
    let o = run(
        &[
            "experiments",
            "multi-agent",
            "--trials",
            "2",
            "--kill-runs",
            "1",
            "--res-m",
            "0.25",
            "--limit-s",
            "600",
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
    assert_eq!(j["trials"], 2);
    assert_eq!(j["five"]["agents"].as_array().unwrap().len(), 5);
    assert_eq!(
        j["robot_and_two_ptz"]["agents"].as_array().unwrap().len(),
        3
    );
    assert_eq!(j["by_size"].as_array().unwrap().len(), 5);
    assert_eq!(j["kill"]["runs"], 1);
    for side in ["robot", "robot_and_two_ptz", "five"] {
        let found = j[side]["found"].as_u64().unwrap();
        let seen = j[side]["found_of_visible"].as_u64().unwrap();
        assert!(seen <= found && found <= 2, "{side}: {j}");
    }
    let trials = std::fs::read_to_string(dir.path("trials.csv")).unwrap();
    assert_eq!(trials.lines().count(), 1 + 2 * 5);
    let sizes = std::fs::read_to_string(dir.path("team_size.csv")).unwrap();
    assert!(sizes.starts_with("team_size,median_time_to_find_s"));
    for png in ["residual.png", "team_size.png"] {
        assert!(
            std::fs::metadata(dir.path(png)).unwrap().len() > 1000,
            "{png}"
        );
    }
}

#[test]
fn figure_6_8_runs_small_with_both_arms_on_the_same_placements() {
    let dir = TempDir::new("fig-6-8");
    let o = run(
        &[
            "experiments",
            "multi-agent",
            "--figure",
            "6.8",
            "--trials",
            "3",
            "--res-m",
            "0.25",
            "--limit-s",
            "600",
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
        serde_json::from_slice(&std::fs::read(dir.path("fig-6-8-summary.json")).unwrap()).unwrap();
    assert_eq!(j["figure"], "6.8");
    assert_eq!(j["cameras"].as_array().unwrap().len(), 4);
    assert_eq!(j["trials"], 3);
    let pairs = j["pairs"].as_u64().unwrap();
    for arm in ["independent", "sharing"] {
        let found = j[arm]["found"].as_u64().unwrap();
        assert!(pairs <= found && found <= 3, "{arm}: {j}");
    }
    let rows = std::fs::read_to_string(dir.path("fig-6-8.csv")).unwrap();
    assert_eq!(rows.lines().count(), 1 + 3, "{rows}");
    assert!(rows.starts_with("trial,target,visible,independent_found"));
    assert!(std::fs::metadata(dir.path("fig-6-8.png")).unwrap().len() > 1000);
    // Unknown figures are refused by clap, naming the flag.
    let bad = run(&["experiments", "multi-agent", "--figure", "6.99"], None);
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--figure"));
}
