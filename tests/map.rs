//! `homeseek map …` as an installer runs it: a shipped map checked and
//! drawn, and a ROS map_server grid the test makes (walls, a door, a
//! pillar, unmapped space around) imported as a home map that the map
//! loader, the survey and the drawing take.

mod support;

use homeseek_search::map::HomeMap;
use support::*;

/// A 3 × 2 m flat at 5 cm a cell inside 0.5 m of unmapped space: outer
/// walls, a wall between two rooms with a 1 m door, a pillar.
fn write_grid(dir: &TempDir, door: bool) -> std::path::PathBuf {
    let (w, h) = (80usize, 60usize);
    let mut px = vec![205u8; w * h];
    let (x0, y0, x1, y1) = (10, 10, 70, 50);
    for r in y0..y1 {
        for c in x0..x1 {
            let edge = r < y0 + 2 || r >= y1 - 2 || c < x0 + 2 || c >= x1 - 2;
            let wall = (40..42).contains(&c) && !(door && (24..44).contains(&r));
            let pillar = (20..24).contains(&r) && (55..59).contains(&c);
            px[r * w + c] = if edge || wall || pillar { 0 } else { 254 };
        }
    }
    let mut pgm = format!("P5\n# made by tests/map.rs\n{w} {h}\n255\n").into_bytes();
    pgm.extend(&px);
    std::fs::write(dir.path("flat.pgm"), pgm).unwrap();
    let yaml = dir.path("flat.yaml");
    std::fs::write(
        &yaml,
        "image: flat.pgm\nmode: trinary\nresolution: 0.05\norigin: [-1.5, -0.5, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
    )
    .unwrap();
    yaml
}

/// `homeseek map import-ros YAML --out OUT`.
fn import(yaml: &std::path::Path, out: &std::path::Path) -> std::process::Output {
    let (yaml, out) = (yaml.to_str().unwrap(), out.to_str().unwrap());
    run(&["map", "import-ros", yaml, "--out", out], None)
}

#[test]
fn a_shipped_map_is_checked_and_drawn() {
    let dir = TempDir::new("map-check");
    let png = dir.path("lpr-1.png");
    let o = run(
        &["map", "check", "lpr-1", "--png", png.to_str().unwrap()],
        None,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = stdout(&o);
    assert!(out.contains("4 camera mounts"), "{out}");
    assert!(out.contains("every piece of furniture is seen"), "{out}");
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
    let o = run(&["map", "check", "lpr-1", "--robot", "ptz-evi-d100"], None);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("not a robot"));
}

#[test]
fn a_ros_occupancy_grid_becomes_a_home_map_the_installer_can_check() {
    let dir = TempDir::new("map-ros");
    let yaml = write_grid(&dir, true);
    let out = dir.path("flat.toml");
    let o = import(&yaml, &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let said = stdout(&o);
    assert!(said.contains("4.0 × 3.0 m from 80 × 60 cells"), "{said}");
    assert!(said.contains("(x + 1.5, y + 0.5) here"), "{said}");
    let map = HomeMap::load(&out).unwrap();
    // Cell (column c, row r from the top) is x = c·0.05, y = (59 − r)·0.05.
    let at = |c: f64, r: f64| map.blocks_floor(c * 0.05 + 0.025, (59.0 - r) * 0.05 + 0.025);
    assert!(at(5.0, 5.0), "unmapped space is an obstacle");
    assert!(
        at(10.0, 30.0) && at(41.0, 15.0) && at(56.0, 21.0),
        "walls and the pillar"
    );
    assert!(
        !at(20.0, 30.0) && !at(41.0, 30.0) && !at(60.0, 40.0),
        "the rooms and the door"
    );
    // The installer checks it: the robot passes the door to both rooms.
    let png = dir.path("flat.png");
    let o = run(
        &[
            "map",
            "check",
            out.to_str().unwrap(),
            "--png",
            png.to_str().unwrap(),
        ],
        None,
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let checked = stdout(&o);
    assert!(checked.contains("no camera mount"), "{checked}");
    assert!(!checked.contains("cut off"), "{checked}");
    assert!(png.is_file());
    // Without the door the east room is cut off.
    let shut = TempDir::new("map-ros-shut");
    let yaml = write_grid(&shut, false);
    let out = shut.path("shut.toml");
    let o = import(&yaml, &out);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = run(&["map", "check", out.to_str().unwrap()], None);
    assert!(stdout(&o).contains("cut off from it"), "{}", stdout(&o));
    // An existing file is kept unless --force; a rotated grid is refused by name.
    let o = import(&yaml, &out);
    assert!(String::from_utf8_lossy(&o.stderr).contains("--force"));
    std::fs::write(
        &yaml,
        "image: flat.pgm\nresolution: 0.05\norigin: [0.0, 0.0, 1.57]\n",
    )
    .unwrap();
    let o = import(&yaml, &shut.path("r.toml"));
    let e = String::from_utf8_lossy(&o.stderr);
    assert!(
        !o.status.success() && e.contains("`origin`") && e.contains("yaw"),
        "{e}"
    );
}
