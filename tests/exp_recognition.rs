//! CI-sized runs of `homeseek experiments recognition` (Tables 4.3, 4.4)
//! and `homeseek experiments detection` (Table 4.2): every field of their
//! summary.json is present with a sane value. No wall-clock assertions.

use std::path::Path;

mod support;
use support::TempDir;

fn run(args: &[&str]) {
    let out = support::run(args, None);
    assert!(
        out.status.success(),
        "homeseek {args:?} failed:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

fn summary(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    serde_json::from_str(&text).expect("summary.json is JSON")
}

fn rate(v: &serde_json::Value, what: &str) -> f64 {
    let r = v["rate"]
        .as_f64()
        .unwrap_or_else(|| panic!("{what}: no rate in {v}"));
    assert!((0.0..=1.0).contains(&r), "{what}: rate {r}");
    r
}

fn latency(v: &serde_json::Value, what: &str) -> f64 {
    let l = v["latency_ms"]
        .as_f64()
        .unwrap_or_else(|| panic!("{what}: no latency in {v}"));
    assert!(l.is_finite() && l > 0.0, "{what}: latency {l}");
    l
}

#[test]
fn recognition_small_writes_every_rate_and_latency() {
    let tmp = TempDir::new("exp-recognition");
    let dir = tmp.path("out");
    run(&[
        "experiments",
        "recognition",
        "--small",
        "--out",
        dir.to_str().unwrap(),
    ]);
    let s = summary(&dir);
    for set in ["fixed_illum", "vary_illum"] {
        for m in ["colour", "sift", "cascade"] {
            let v = &s["table_4_3"][set][m];
            let what = format!("{set}/{m}");
            rate(v, &what);
            latency(v, &what);
            let f = v["sift_fraction"].as_f64().unwrap();
            assert!((0.0..=1.0).contains(&f), "{what}: sift fraction {f}");
        }
        let t = &s["table_4_3"][set];
        assert_eq!(t["colour"]["sift_fraction"].as_f64(), Some(0.0));
        assert_eq!(t["sift"]["sift_fraction"].as_f64(), Some(1.0));
        assert_eq!(t["colour"]["total"].as_u64(), Some(20));
    }
    for model in ["no_constraint", "samples_only", "using_constraint"] {
        for m in ["colour", "cascade"] {
            let v = &s["table_4_4"][model][m];
            rate(v, &format!("{model}/{m}"));
            latency(v, &format!("{model}/{m}"));
        }
    }
    let labels = s["table_4_4"]["user_labels"].as_u64().unwrap();
    assert!((1..=20).contains(&labels), "{labels} user labels");
    assert!(s["table_4_4"]["soft_links"].as_u64().is_some());
    for model in ["no_constraint", "using_constraint"] {
        let v = &s["two_views"][model];
        for k in [
            "view_a_rate",
            "view_b_rate",
            "two_views_sum_rate",
            "two_views_intersection_rate",
        ] {
            let r = v[k].as_f64().unwrap_or_else(|| panic!("{model}/{k}"));
            assert!((0.0..=1.0).contains(&r), "{model}/{k}: {r}");
        }
        // View A of the two-view run is the single-view cascade.
        let single = s["table_4_4"][model]["cascade"]["rate"].as_f64().unwrap();
        assert_eq!(v["view_a_rate"].as_f64(), Some(single), "{model}");
    }
    // The crops' sizes and keypoints, every crop of every set and view.
    let c = &s["crops"];
    assert_eq!(c["crops"].as_u64(), Some(25 + 20 + 20 + 2 * 20));
    let short = &c["short_side_px"];
    let (lo, mid, hi) = (
        short["min"].as_f64().unwrap(),
        short["p50"].as_f64().unwrap(),
        short["max"].as_f64().unwrap(),
    );
    assert!(
        8.0 <= lo && lo <= mid && mid <= hi && hi <= 480.0,
        "{short}"
    );
    let objects = c["by_object"].as_object().unwrap();
    assert_eq!(objects.len(), 5);
    let per: u64 = objects.values().map(|o| o["crops"].as_u64().unwrap()).sum();
    assert_eq!(per, 105);
    // The retrieval rigs, each over the surface it watches, farther off:
    // their boxes are smaller than the table rigs' median crop.
    let rigs = s["deployed_rigs"].as_array().unwrap();
    assert_eq!(rigs.len(), 5);
    for r in rigs {
        assert!(r["boxes"].as_u64().unwrap() > 0, "{r}");
        let [near, far] = [0, 1].map(|i| r["distance_m"][i].as_f64().unwrap());
        assert!(1.0 < near && near <= far && far < 4.0, "{r}");
        let book = r["short_side_px"]["book"]["p50"].as_f64().unwrap();
        assert!(book > 10.0 && book < mid + 30.0, "{r}");
    }
    // The cloud: its samples are the training set and FIXED-ILLUM (never
    // the VARY-ILLUM crops it is tested on); never sends nothing, always
    // sends every crop, the policy at most as many.
    let cl = &s["cloud"];
    assert_eq!(cl["test_set"], "vary_illum");
    assert_eq!(
        cl["gallery_sets"],
        serde_json::json!(["train", "fixed_illum"])
    );
    let g = cl["gallery_samples"].as_u64().unwrap();
    assert!(g > 0 && g <= 45, "{g} samples");
    let locals = cl["locals"].as_array().unwrap();
    let names: Vec<&str> = locals
        .iter()
        .map(|l| l["local"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["cascade_raw", "cascade"]);
    for l in locals {
        let [never, always, policy] = ["never", "always", "policy"].map(|k| &l[k]);
        for r in [never, always, policy] {
            rate(r, "cloud");
            assert_eq!(r["total"].as_u64(), Some(20), "{r}");
        }
        assert_eq!(never["requests"].as_u64(), Some(0));
        assert_eq!(never["bytes"].as_u64(), Some(0));
        assert_eq!(always["requests"].as_u64(), Some(20));
        assert!(
            always["bytes_per_query"].as_f64().unwrap() > 100.0,
            "{always}"
        );
        assert!(always["added_latency_ms_per_query"].as_f64().unwrap() >= 60.0);
        let sent = policy["requests"].as_u64().unwrap();
        assert!(sent <= 20);
        let reasons: u64 = policy["reasons"]
            .as_object()
            .unwrap()
            .values()
            .map(|v| v.as_u64().unwrap())
            .sum();
        assert_eq!(reasons, 20, "one decision per query: {policy}");
        assert_eq!(
            policy["reasons"]["pays"].as_u64().unwrap_or(0),
            sent,
            "{policy}"
        );
        for t in [
            "always_gain_ge_10",
            "policy_gain_ge_80pct",
            "policy_requests_le_50pct",
        ] {
            assert!(l[t].is_boolean(), "{t}");
        }
    }
    let targets = s["targets"].as_object().expect("targets");
    assert_eq!(targets.len(), 12);
    assert!(targets.values().all(|v| v.is_boolean()));
    assert!(dir.join("samples.csv").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn detection_small_writes_both_systems_errors() {
    let tmp = TempDir::new("exp-detection");
    let dir = tmp.path("out");
    run(&[
        "experiments",
        "detection",
        "--small",
        "--out",
        dir.to_str().unwrap(),
    ]);
    let s = summary(&dir);
    for system in ["enalabcam", "dualcam"] {
        let v = &s[system];
        let placed = v["placed"].as_u64().unwrap();
        let detected = v["detected"].as_u64().unwrap();
        assert!(placed > 0, "{system}: nothing placed");
        assert!(detected > 0, "{system}: nothing detected");
        assert!(v["false_regions"].as_u64().is_some());
        for e in ["centre_error", "width_error", "height_error"] {
            let m = v[e]["mean_px"].as_f64().unwrap();
            let var = v[e]["var_px2"].as_f64().unwrap();
            // Errors are pixels of a 640 × 480 image: non-negative, and
            // well under an object's size for a matched region.
            assert!(
                (0.0..40.0).contains(&m) && var >= 0.0,
                "{system} {e}: {m} ({var})"
            );
        }
    }
    let calibs = s["calibrations"].as_array().unwrap();
    assert_eq!(calibs.len(), 2);
    for c in calibs {
        assert!(c["inliers"].as_u64().unwrap() >= 4);
        let sx = c["affine"]["sx"].as_f64().unwrap();
        // 128 px low-power sensor against 480 px of high-power height.
        assert!((3.0..5.0).contains(&sx), "scale {sx}");
    }
    assert!(dir.join("detections.csv").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
