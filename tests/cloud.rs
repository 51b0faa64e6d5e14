//! `homeseek cloud …` as processes: a worker serving a home, a folder of
//! labelled crops uploaded to it, an image recognised, and the home
//! forgotten once the worker has stopped (refused while it runs).

mod support;

use std::time::Duration;

use homeseek_keyexprs::keys::CloudWorkersAll;
use support::*;

fn photo(name: &str) -> std::path::PathBuf {
    std::path::Path::new("/usr/share/doc/opencv-doc/examples/data").join(name)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_home_uploads_its_crops_the_cloud_recognises_and_then_forgets_them() {
    let dir = TempDir::new("cloud");
    let data = dir.path("cloud-data");
    let port = free_port();
    let ep = endpoint(port);
    let mut worker = spawn(
        &[
            "cloud",
            "serve",
            "--worker",
            "w1",
            "--homes",
            "h1,h2",
            "--data",
            data.to_str().unwrap(),
            "--listen",
            &ep,
            "--no-multicast",
        ],
        &dir.path("worker.log"),
    );
    let s = session(&[port]).await;
    let key = CloudWorkersAll::new(id("h1")).to_string();
    assert!(
        homeseek_zenoh::wait_alive(&s, &key, Duration::from_secs(60))
            .await
            .unwrap(),
        "no worker token; log:\n{}",
        worker.log_text()
    );
    // The installer's folder: one sub-folder per tag.
    let crops = dir.path("crops");
    for (tag, file) in [
        ("box", "box.png"),
        ("house", "building.jpg"),
        ("graffiti", "graf1.png"),
    ] {
        std::fs::create_dir_all(crops.join(tag)).unwrap();
        std::fs::copy(photo(file), crops.join(tag).join(file)).unwrap();
    }
    let net = ["--home", "h1", "--connect", &ep, "--no-multicast"];
    let cli = |args: &[&str]| {
        let mut all: Vec<&str> = net.to_vec();
        all.extend_from_slice(args);
        run(&all, None)
    };
    let o = cli(&["cloud", "upload", crops.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        stdout(&o).contains("3 samples sent: 3 new"),
        "{}",
        stdout(&o)
    );
    let o = cli(&["cloud", "upload", crops.to_str().unwrap()]);
    assert!(
        stdout(&o).contains("0 new, 3 already held"),
        "{}",
        stdout(&o)
    );
    let o = cli(&[
        "cloud",
        "recognise",
        photo("box_in_scene.png").to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout(&o).starts_with("box: "), "{}", stdout(&o));
    // Nothing the home holds: not found (exit 3), said so.
    let o = cli(&["cloud", "recognise", photo("home.jpg").to_str().unwrap()]);
    assert_eq!(
        o.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(String::from_utf8_lossy(&o.stderr).contains("not sure"));
    // The other home served by the same worker holds nothing of h1's.
    let o = run(
        &[
            "--home",
            "h2",
            "--connect",
            &ep,
            "--no-multicast",
            "cloud",
            "recognise",
            photo("box_in_scene.png").to_str().unwrap(),
        ],
        None,
    );
    assert_eq!(
        o.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    // Forgetting is refused while the worker runs.
    let forget = [
        "--home",
        "h1",
        "cloud",
        "forget",
        "--data",
        data.to_str().unwrap(),
    ];
    let o = run(&forget, None);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("stop the workers"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(data.join("h1").exists());
    assert!(worker.term().success(), "{}", worker.log_text());
    let o = run(&forget, None);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(stdout(&o).starts_with("forgot home h1: "), "{}", stdout(&o));
    assert!(!data.join("h1").exists());
    assert!(data.join("h2").exists(), "another home is kept");
    // No worker now: unreachable (exit 2).
    let o = cli(&[
        "--timeout",
        "1",
        "cloud",
        "recognise",
        photo("box.png").to_str().unwrap(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
}
