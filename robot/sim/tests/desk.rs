//! The demo's simulated desk: a recogniser trained on the five household
//! objects, a scenario of three things put down and one taken away, and two
//! cameras that calibrate with the sample sheet.

use std::path::{Path, PathBuf};

use homeseek_sim::desk::{desk_scenario, DeskDemo, DeskError, CAMS, DESK_S};

fn deploy(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../deploy")
        .join(rel)
}

#[test]
fn the_desk_gives_two_cameras_that_calibrate() {
    let mut desk = DeskDemo::new(1).unwrap();
    assert_eq!(desk.kinds.len(), 5);
    assert_eq!(desk.model.samples().len(), 50);
    let s = &desk.scenario;
    assert_eq!(s.duration_s, DESK_S);
    let puts: Vec<&str> = s.puts.iter().map(|p| p.class.as_str()).collect();
    assert_eq!(puts, ["book", "keyring", "tv_remote"]);
    assert_eq!(s.takes.len(), 1);
    assert_eq!(s.map, Path::new("deploy/maps/lpr-1.toml"));
    // The command line runs from the workspace; this test from the crate.
    desk.scenario.map = deploy("maps/lpr-1.toml");
    desk.scenario.catalogue = deploy("objects/catalogue.toml");
    let cams: Vec<_> = desk
        .cams(1_000_000_000_000)
        .collect::<Result<_, _>>()
        .unwrap();
    assert_eq!(cams.len(), 2);
    for (cam, want) in cams.iter().zip(&CAMS) {
        assert_eq!(cam.name, want.name);
        let rig = cam.node.rig();
        assert_eq!(rig.eye_m, want.eye_m, "{}", cam.name);
        let fit = cam.calib.fit.expect("a fitted low → high mapping");
        assert!(fit.inliers >= 10, "{}: {} inliers", cam.name, fit.inliers);
        assert!(fit.rms_px < 3.0, "{}: residual {} px", cam.name, fit.rms_px);
        assert!(!cam.calib.planes.is_empty(), "{}", cam.name);
    }
}

#[test]
fn the_seed_draws_the_training_crops() {
    let hists = |d: &DeskDemo| -> Vec<(Option<String>, Vec<f32>)> {
        d.model
            .samples()
            .iter()
            .map(|s| (s.label.clone(), s.hist.clone()))
            .collect()
    };
    let a = DeskDemo::new(3).unwrap();
    let b = DeskDemo::new(3).unwrap();
    assert_eq!(hists(&a), hists(&b));
    assert_eq!(a.model.clusters(), b.model.clusters());
    assert_eq!(a.scenario.seed, 3);
    let c = DeskDemo::new(4).unwrap();
    assert_ne!(hists(&a), hists(&c));
}

#[test]
fn a_missing_photo_is_named() {
    let desk = DeskDemo::new(1).unwrap();
    let without_keys: Vec<_> = desk
        .kinds
        .iter()
        .filter(|k| k.tag != "keyring")
        .cloned()
        .collect();
    let e = desk_scenario(&without_keys, 1).err().unwrap();
    assert!(matches!(e, DeskError::NoPhoto(ref t) if t == "keyring"));
    assert_eq!(e.to_string(), "no photo for keyring");
    let e = DeskDemo::from_photos(Path::new("/nonexistent"), 1)
        .err()
        .unwrap();
    assert!(e.to_string().contains("opencv-doc"), "{e}");
}
