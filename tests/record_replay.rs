//! End to end: record a live session to MCAP, replay it into a fresh store,
//! and get the same answers (compared without store-local ids and times).

mod support;

use std::time::Duration;

use homeseek_keyexprs::keys::{EdgeEventKey, ObjectFeedbackKey, ObjectHistoryKey, ObjectKey};
use homeseek_keyexprs::*;
use homeseek_zenoh::{publish, query_one};
use support::{sighting as event, *};

const T: Duration = Duration::from_secs(5);

fn strip(mut l: Location) -> Location {
    l.event_id = 0;
    l.received_ns = 0;
    l
}

async fn answers(s: &zenoh::Session, home: &str) -> Vec<(Option<Location>, Vec<Location>)> {
    let mut out = Vec::new();
    for t in ["book", "cup", "keys", "phone"] {
        let latest =
            query_one::<Location>(s, &ObjectKey::new(id(home), tag(t)).to_string(), None, T)
                .await
                .ok()
                .map(strip);
        let h: History = query_one(
            s,
            &format!(
                "{}?limit=1000;include_invalid=true",
                ObjectHistoryKey::new(id(home), tag(t))
            ),
            None,
            T,
        )
        .await
        .unwrap();
        out.push((latest, h.events.into_iter().map(strip).collect()));
    }
    out
}

#[tokio::test(flavor = "multi_thread")]
async fn a_recording_replays_into_a_fresh_store_to_the_same_answers() {
    let dir = TempDir::new("replay");
    let a = GatewayProc::start(&dir, "hr", free_port(), &dir.path("a.db"));
    let s = session(&[a.port]).await;
    wait_for_role(&s, "hr", "gateway", Duration::from_secs(30)).await;
    let rec = dir.path("session.mcap");
    let mut flags = a.cli_flags();
    flags.extend(["record".into(), "--out".into(), rec.display().to_string()]);
    let args: Vec<&str> = flags.iter().map(String::as_str).collect();
    let mut recorder = spawn(&args, &dir.path("record.log"));
    wait_for_role(&s, "hr", "tool", Duration::from_secs(30)).await;

    let t0 = SystemClock.now_ns() - 7_200_000_000_000;
    let m = 60_000_000_000u64;
    let script = [
        event(
            "cam-a",
            1,
            t0,
            EventKind::Placed,
            &["book", "cup"],
            Some([1.0, 1.0, 1.2]),
        ),
        event(
            "cam-b",
            1,
            t0 + 1_000_000_000,
            EventKind::Placed,
            &["book"],
            Some([1.1, 1.0, 1.2]),
        ),
        event(
            "cam-a",
            2,
            t0 + 10 * m,
            EventKind::Placed,
            &["keys"],
            Some([3.0, 2.0, 0.7]),
        ),
        event(
            "cam-c",
            1,
            t0 + 20 * m,
            EventKind::Placed,
            &["cup"],
            Some([6.0, 1.0, 0.9]),
        ),
        event(
            "cam-c",
            2,
            t0 + 40 * m,
            EventKind::Taken,
            &["cup"],
            Some([6.0, 1.0, 0.9]),
        ),
        event(
            "cam-a",
            3,
            t0 + 42 * m,
            EventKind::Placed,
            &["cup"],
            Some([2.0, 3.0, 0.7]),
        ),
        event(
            "cam-c",
            3,
            t0 + 60 * m,
            EventKind::Placed,
            &["keys", "phone"],
            None,
        ),
    ];
    for e in &script {
        publish(
            &s,
            &EdgeEventKey::new(id("hr"), e.node.clone()).to_string(),
            e,
        )
        .await
        .unwrap();
    }
    wait_stats(&s, "hr", "all sightings", |st| {
        st.events == script.len() as u64
    })
    .await;
    // The user rejects the newest keys sighting through the acknowledged path.
    let keys: Location = query_one(
        &s,
        &ObjectKey::new(id("hr"), tag("keys")).to_string(),
        None,
        T,
    )
    .await
    .unwrap();
    let fb = verdict_on(&keys, Verdict::Invalid);
    let _: FeedbackAck = query_one(
        &s,
        &ObjectFeedbackKey::new(id("hr"), tag("keys")).to_string(),
        Some(fb.encode()),
        T,
    )
    .await
    .unwrap();
    let live = answers(&s, "hr").await;
    assert_eq!(
        live[2].0.as_ref().unwrap().position_m,
        Some([3.0, 2.0, 0.7]),
        "feedback took effect"
    );
    // The file is readable while it is written (chunks close every second):
    // wait until it holds the store's announcement of the feedback.
    let until = std::time::Instant::now() + Duration::from_secs(20);
    loop {
        let so_far = homeseek_recorder::read_recording(&rec).unwrap_or_default();
        if so_far
            .iter()
            .any(|r| r.key == "homeseek/hr/objects/keys/feedback")
        {
            break;
        }
        assert!(
            std::time::Instant::now() < until,
            "the feedback never reached the recording"
        );
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let status = recorder.term();
    assert!(status.success(), "recorder failed: {}", recorder.log_text());

    let recorded = homeseek_recorder::read_recording(&rec).unwrap();
    let events = recorded
        .iter()
        .filter(|r| r.key.ends_with("/event"))
        .count();
    assert_eq!(events, script.len(), "every event recorded once");
    assert!(recorded
        .iter()
        .any(|r| r.key == "homeseek/hr/objects/keys/feedback"));
    assert!(
        recorded.iter().all(|r| r.log_time_ns > t0),
        "log times from zenoh timestamps"
    );

    // A fresh store on another port, fed by `homeseek replay` at full speed.
    // Stop the live store first so nothing reaches the fresh one but the replay.
    drop(s);
    drop(a);
    let b = GatewayProc::start(&dir, "hr", free_port(), &dir.path("b.db"));
    let s2 = session(&[b.port]).await;
    wait_for_role(&s2, "hr", "gateway", Duration::from_secs(30)).await;
    let mut flags = b.cli_flags();
    flags.extend([
        "replay".into(),
        rec.display().to_string(),
        "--speed".into(),
        "0".into(),
    ]);
    let args: Vec<&str> = flags.iter().map(String::as_str).collect();
    for pass in 0..2 {
        let o = run(&args, None);
        assert!(
            o.status.success(),
            "replay {pass}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        wait_stats(&s2, "hr", "replayed", |st| {
            st.events == script.len() as u64 && st.feedback == 1
        })
        .await;
        assert_eq!(
            answers(&s2, "hr").await,
            live,
            "pass {pass}: same answers as the live store"
        );
    }
}

/// `homeseek ARGS` as an installed binary runs far from the source tree:
/// in `cwd`, with empty data folders, so only what is embedded in it is found.
fn installed(cwd: &std::path::Path, args: &[&str]) -> std::process::Command {
    let mut c = std::process::Command::new(BIN);
    c.args(args)
        .current_dir(cwd)
        .env("HOMESEEK_DATA", cwd.join("no-data"))
        .env("XDG_DATA_HOME", cwd.join("no-xdg"))
        .stdin(std::process::Stdio::null());
    c
}

/// The folder of the store the demo says it uses (its scratch folder).
fn demo_scratch(text: &str) -> std::path::PathBuf {
    let line = text
        .lines()
        .find_map(|l| l.strip_prefix("store: "))
        .unwrap_or_else(|| panic!("no store line in:\n{text}"));
    let db = line.split(" (SQLite").next().unwrap();
    std::path::Path::new(db).parent().unwrap().to_owned()
}

#[test]
fn the_demo_runs_and_records_its_session() {
    let dir = TempDir::new("demo");
    let rec = dir.path("demo.mcap");
    // Run from a folder that is not the source tree: the maps, agents,
    // objects and scenario it needs are the binary's own.
    let elsewhere = dir.path("elsewhere");
    std::fs::create_dir_all(&elsewhere).unwrap();
    let o = installed(
        &elsewhere,
        &[
            "--home",
            "demohome",
            "demo",
            "--record",
            rec.to_str().unwrap(),
        ],
    )
    .output()
    .unwrap();
    let text = stdout(&o);
    let scratch = demo_scratch(&text);
    assert!(
        !scratch.exists(),
        "the demo left {} behind",
        scratch.display()
    );
    assert!(
        o.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    for q in [
        "calibrated low → high",
        "Where is my book?",
        "Where are my keys?",
        "Where is my TV remote?",
        // Both nodes' sightings of the book, merged into one event, and
        // where it is in words (the demo's store has the home's map).
        "seen by cam-desk-a and cam-desk-b",
        "-> book: on top of the desk-1, ",
        "crop: a ",
        "edge-cam   cam-desk-a",
        "escalating to tier 2",
        "Found the screwdriver",
        "search together",
        "is switched off mid-search; the others go on",
        "No online agent could take the search for the wallet",
    ] {
        assert!(text.contains(q), "missing `{q}` in:\n{text}");
    }
    let recorded = homeseek_recorder::read_recording(&rec).unwrap();
    let events = |node: &str| {
        recorded
            .iter()
            .filter(|r| r.key == format!("homeseek/demohome/edge/{node}/event"))
            .count()
    };
    // Each node saw the book and the remote put down, and the keys put down
    // and taken away again.
    for node in ["cam-desk-a", "cam-desk-b"] {
        assert!(events(node) >= 3, "{node}: {} events", events(node));
    }
    assert!(recorded
        .iter()
        .any(|r| r.key.ends_with("/status") && r.key.contains("cam-desk-a")));
    // The demo's notices (tests/fixtures/demo-notices.txt): tag, found,
    // tier, by, place. Recorded before the restructure into layers, kept by
    // every move of it, and recorded anew when the simulator's generator
    // became xoshiro256++ (the screwdriver now lies on desk-4, where a PTZ
    // camera finds it; before, the robot found it on desk-2). Since the
    // agents search as a team (tier 3), which of them confirms first is a
    // race between their threads: the fixture names the finder `<agent>`,
    // and the notice must name one of the home's agents.
    let agent = |by: &str| {
        if by == "robot-ubot5"
            || by
                .strip_prefix("ptz-evi-d100-")
                .is_some_and(|m| m.parse::<u8>().is_ok())
        {
            "<agent>".to_string()
        } else {
            by.to_string()
        }
    };
    let notices: Vec<String> = recorded
        .iter()
        .filter(|r| r.key == "homeseek/demohome/notify")
        .map(|r| {
            let n = homeseek_keyexprs::agents::Notice::decode(&r.data, &DecodeCtx::trusting())
                .unwrap()
                .msg;
            format!(
                "{} found={} tier={} by={} place={}",
                n.tag,
                n.found,
                n.tier,
                agent(n.by.as_deref().unwrap_or("-")),
                n.place.as_deref().unwrap_or("-")
            )
        })
        .collect();
    let want = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/demo-notices.txt"
    ))
    .unwrap();
    assert_eq!(
        want.lines().collect::<Vec<_>>(),
        notices,
        "the demo's notices changed"
    );
    assert!(recorded
        .iter()
        .any(|r| r.key.starts_with("homeseek/demohome/agents/") && r.key.ends_with("/progress")));
}

#[test]
fn a_demo_with_a_map_it_cannot_have_says_so_before_it_starts() {
    let dir = TempDir::new("demo-map");
    let o = installed(&dir.0, &["demo", "--map", "castle"])
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--map: castle: no such file, and no map named `castle`")
            && err.contains("(shipped: lpr-1, flat-2room)"),
        "{err}"
    );
    assert!(stdout(&o).is_empty(), "{}", stdout(&o));
}

#[test]
fn a_demo_stopped_by_sigterm_leaves_no_temporary_store_behind() {
    use std::io::BufRead;
    let dir = TempDir::new("demo-term");
    let mut child = installed(&dir.0, &["demo"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let out = child.stdout.take().unwrap();
    let mut seen = String::new();
    // Read until the demo's nodes report (its store and nodes are up).
    let mut lines = std::io::BufReader::new(out).lines();
    for line in lines.by_ref() {
        let line = line.unwrap();
        seen.push_str(&line);
        seen.push('\n');
        if line.contains("cam-desk-") && line.contains(" placed ") {
            break;
        }
    }
    // Keep reading what it prints until it ends: a closed pipe would end
    // the demo by SIGPIPE if it printed again before SIGTERM came
    // (regression: under load the demo's next report won that race).
    let drain = std::thread::spawn(move || lines.map_while(Result::ok).count());
    let scratch = demo_scratch(&seen);
    assert!(scratch.join("store.db").exists(), "{seen}");
    let pid = child.id().to_string();
    std::process::Command::new("kill")
        .args(["-TERM", &pid])
        .status()
        .unwrap();
    let status = child.wait().unwrap();
    drain.join().unwrap();
    assert_eq!(status.code(), Some(130), "{seen}");
    assert!(
        !scratch.exists(),
        "SIGTERM left {} behind",
        scratch.display()
    );
}
