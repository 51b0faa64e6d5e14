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
