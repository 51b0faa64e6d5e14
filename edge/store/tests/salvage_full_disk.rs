//! A salvage onto a full disk. Its own test binary (its own process):
//! it runs `mount`, and a child forked while another test thread holds a
//! store's lock file would hold that lock until it execs, so the other
//! test would see its own store "in use".

use std::path::PathBuf;

use homeseek_store::check::salvage;
use homeseek_store::*;

mod common;

use common::*;

/// Regression: a salvage that failed part way (a full disk)
/// left at `--out` a store that opened cleanly with only part of the
/// records. It now removes what it wrote.
#[test]
fn a_salvage_that_fails_part_way_leaves_no_partial_store() {
    let root = std::process::Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false);
    if !root {
        eprintln!("skipped: mounting a small tmpfs needs root");
        return;
    }
    let dir = Dir::new("salvage-full");
    let src = dir.path("big.db");
    {
        let mut s = open(&src);
        let batch: Vec<Incoming> = (0..3000u64)
            .map(|i| {
                let t = format!("thing-{i:05}");
                ev("cam-a", i + 1, 100.0 + 10.0 * i as f64, &[t.as_str()], None)
            })
            .collect();
        s.ingest(&batch).unwrap();
    }
    let disk = dir.path("disk");
    std::fs::create_dir_all(&disk).unwrap();
    let mounted = std::process::Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=256k", "tmpfs"])
        .arg(&disk)
        .status()
        .unwrap()
        .success();
    assert!(mounted, "mount tmpfs");
    struct Unmount(PathBuf);
    impl Drop for Unmount {
        fn drop(&mut self) {
            let _ = std::process::Command::new("umount")
                .arg("-l")
                .arg(&self.0)
                .status();
        }
    }
    let _unmount = Unmount(disk.clone());
    let out = disk.join("new.db");
    let Err(e) = salvage(&src, &out) else {
        panic!("a full disk must fail the salvage");
    };
    eprintln!("salvage onto a full disk: {e}");
    assert!(
        !out.exists(),
        "no partial store is left at {}",
        out.display()
    );
}
