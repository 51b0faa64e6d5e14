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

/// Runs `--figure <fig>` small and returns its summary.
fn limits_figure(fig: &str, extra: &[&str]) -> (TempDir, serde_json::Value) {
    let dir = TempDir::new(&format!("fig-{fig}"));
    let mut args = vec![
        "experiments",
        "multi-agent",
        "--figure",
        fig,
        "--res-m",
        "0.25",
        "--limit-s",
        "600",
        "--out",
        dir.0.to_str().unwrap(),
    ];
    args.extend_from_slice(extra);
    let o = run(&args, None);
    assert!(
        o.status.success(),
        "{}\n{}",
        stdout(&o),
        String::from_utf8_lossy(&o.stderr)
    );
    let stem = fig.replace('.', "-");
    let j: serde_json::Value = serde_json::from_slice(
        &std::fs::read(dir.path(&format!("fig-{stem}-summary.json"))).unwrap(),
    )
    .unwrap();
    (dir, j)
}

#[test]
fn figure_6_9_runs_small_with_the_three_strategies_a_gate_and_a_sweep() {
    let (dir, j) = limits_figure("6.9", &["--trials", "2", "--sweep"]);
    assert_eq!(j["figure"], "6.9");
    assert_eq!(j["object"], "phone");
    assert_eq!(j["learned"]["searches"], 10);
    // Both robots' reach was learned; nobody's reliability was asked for.
    assert_eq!(j["learned"]["reach_of"].as_array().unwrap().len(), 2);
    let names: Vec<&str> = j["strategies"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| s["strategy"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["S1", "S2", "S3"]);
    for s in j["strategies"].as_array().unwrap() {
        assert!(s["reached"].as_u64().unwrap() <= 2, "{s}");
    }
    let rows = std::fs::read_to_string(dir.path("fig-6-9.csv")).unwrap();
    assert_eq!(rows.lines().count(), 1 + 3 * 2, "{rows}");
    assert_eq!(j["sweep"].as_array().unwrap().len(), 6, "{j}");
    let curves = std::fs::read_to_string(dir.path("fig-6-9-residual.csv")).unwrap();
    assert!(curves.starts_with("t_s,S1_mean,S1_sd"));
    assert_eq!(curves.lines().count(), 1 + 601);
    for png in ["fig-6-9.png", "fig-6-10.png"] {
        assert!(
            std::fs::metadata(dir.path(png)).unwrap().len() > 1000,
            "{png}"
        );
    }
}

#[test]
fn figure_6_11_runs_small_in_the_region_and_over_the_whole_prior() {
    let (dir, j) = limits_figure("6.11", &["--trials", "2"]);
    assert_eq!(j["figure"], "6.11");
    let mass = j["region_prior_mass"].as_f64().unwrap();
    assert!(mass > 0.0 && mass <= 0.15, "{mass}");
    assert_eq!(j["strategies"].as_array().unwrap().len(), 3);
    assert_eq!(j["overall"].as_array().unwrap().len(), 3);
    let rows = std::fs::read_to_string(dir.path("fig-6-11.csv")).unwrap();
    // Two sets of 2 placements, 3 strategies each; the region's all in it.
    assert_eq!(rows.lines().count(), 1 + 2 * 3 * 2, "{rows}");
    assert_eq!(
        rows.lines()
            .filter(|l| l.starts_with("region,") && l.contains(",true,"))
            .count(),
        6,
        "{rows}"
    );
    for png in ["fig-6-11.png", "fig-6-12.png"] {
        assert!(
            std::fs::metadata(dir.path(png)).unwrap().len() > 1000,
            "{png}"
        );
    }
    // --sweep needs a figure with learned limits.
    let bad = run(
        &["experiments", "multi-agent", "--figure", "6.8", "--sweep"],
        None,
    );
    assert!(!bad.status.success());
    assert!(String::from_utf8_lossy(&bad.stderr).contains("--sweep"));
}
