//! End to end, over real `homeseek` processes: a damaged store is refused by
//! name and can be checked and salvaged; one gateway per database; a full
//! or read-only disk is said in words.

mod support;

use std::path::Path;
use std::time::Duration;

use homeseek_keyexprs::keys::{ObjectFeedbackKey, ObjectHistoryKey, ObjectsAll};
use homeseek_keyexprs::*;
use homeseek_zenoh::{query, query_one, QueryError};
use support::*;

const T: Duration = Duration::from_secs(10);

/// Starts a gateway that must refuse to start: its exit status and stderr.
fn refused_gateway(dir: &TempDir, home: &str, db: &Path) -> String {
    let mut gw = GatewayProc::start(dir, home, free_port(), db);
    let status = gw.proc.wait_exit(Duration::from_secs(60));
    let log = gw.proc.log_text();
    assert_eq!(status.code(), Some(1), "exit 1, not a panic; log:\n{log}");
    assert!(!log.contains("panicked"), "{log}");
    log
}

/// A gateway that stored `n` sightings `thing-0000`… (positions 177.025 m
/// on), stopped cleanly so the whole log is in the main file.
async fn store_with_sightings(dir: &TempDir, home: &str, db: &Path, n: u64) {
    let mut gw = GatewayProc::start(dir, home, free_port(), db);
    let s = session(&[gw.port]).await;
    wait_for_role(&s, home, "gateway", Duration::from_secs(30)).await;
    let t0 = now() - 3_600_000_000_000;
    for i in 0..n {
        let e = sighting(
            "cam-a",
            i + 1,
            t0 + i * 60_000_000_000,
            EventKind::Placed,
            &[&format!("thing-{i:04}")],
            Some([177.025 + i as f64, 2.5, 0.75]),
        );
        put(&s, home, &e).await;
    }
    wait_stats(&s, home, "every sighting stored", |st| st.events == n).await;
    let last = n - 1;
    assert_eq!(
        latest(&s, home, &format!("thing-{last:04}"))
            .await
            .unwrap()
            .position_m,
        Some([177.025 + last as f64, 2.5, 0.75])
    );
    s.close().await.unwrap();
    assert!(gw.proc.term().success(), "{}", gw.proc.log_text());
}

fn find(hay: &[u8], needle: &[u8]) -> usize {
    let at: Vec<usize> = hay
        .windows(needle.len())
        .enumerate()
        .filter(|(_, w)| *w == needle)
        .map(|(i, _)| i)
        .collect();
    assert_eq!(
        at.len(),
        1,
        "{:?} once in the file",
        String::from_utf8_lossy(needle)
    );
    at[0]
}

#[tokio::test(flavor = "multi_thread")]
async fn regression_a_bit_flip_in_a_gateway_written_store_is_refused_checked_and_salvaged() {
    let dir = TempDir::new("flip");
    let db = dir.path("store.db");
    store_with_sightings(&dir, "sf1", &db, 12).await;
    // Flip one bit inside the payload of thing-0007's sighting (its tag).
    let mut bytes = std::fs::read(&db).unwrap();
    let at = find(&bytes, b"thing-0007");
    bytes[at + 7] ^= 0x04;
    std::fs::write(&db, &bytes).unwrap();

    let log = refused_gateway(&dir, "sf1", &db);
    let name = db.display().to_string();
    assert!(log.contains(&format!("store {name} is damaged")), "{log}");
    assert!(log.contains("log record seq "), "{log}");
    assert!(log.contains("checksum"), "{log}");
    assert!(
        log.contains(&format!("homeseek store check --db {name}")),
        "{log}"
    );
    let seq = log
        .split("log record seq ")
        .nth(1)
        .and_then(|r| r.split(':').next())
        .unwrap()
        .to_owned();

    let check = run(&["store", "check", "--db", &name], None);
    let out = stdout(&check);
    assert_eq!(check.status.code(), Some(1), "{out}");
    assert!(
        out.contains(&format!("log record seq {seq}: it fails its checksum")),
        "{out}"
    );
    assert!(out.contains("11 good log records"), "{out}");
    assert_eq!(std::fs::read(&db).unwrap(), bytes, "check wrote nothing");

    let new = dir.path("salvaged.db");
    let new_name = new.display().to_string();
    let salvage = run(
        &["store", "salvage", "--db", &name, "--out", &new_name],
        None,
    );
    let out = stdout(&salvage);
    assert!(
        salvage.status.success(),
        "{out}{}",
        String::from_utf8_lossy(&salvage.stderr)
    );
    assert!(out.contains("11 log records"), "{out}");
    assert!(
        out.contains(&format!("log record seq {seq}: it fails its checksum")),
        "{out}"
    );
    let again = run(
        &["store", "salvage", "--db", &name, "--out", &new_name],
        None,
    );
    assert_eq!(again.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&again.stderr).contains("exists"));
    let clean = run(&["store", "check", "--db", &new_name], None);
    assert!(clean.status.success(), "{}", stdout(&clean));

    let gw = GatewayProc::start(&dir, "sf1", free_port(), &new);
    let s = session(&[gw.port]).await;
    wait_for_role(&s, "sf1", "gateway", Duration::from_secs(30)).await;
    for i in [0u64, 6, 8, 11] {
        let l = latest(&s, "sf1", &format!("thing-{i:04}")).await.unwrap();
        assert_eq!(l.position_m, Some([177.025 + i as f64, 2.5, 0.75]));
        assert_eq!(l.sightings.len(), 1);
    }
    match latest(&s, "sf1", "thing-0007").await {
        Err(QueryError::Remote(e)) => assert_eq!(e.error, "unknown_tag"),
        other => panic!("the damaged sighting answered: {other:?}"),
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn regression_an_existing_store_truncated_to_0_bytes_is_refused_not_started_empty() {
    let dir = TempDir::new("zero");
    let db = dir.path("store.db");
    store_with_sightings(&dir, "sf2", &db, 2).await;
    std::fs::File::create(&db).unwrap();
    let log = refused_gateway(&dir, "sf2", &db);
    assert!(
        log.contains(&format!("store {} is damaged", db.display())),
        "{log}"
    );
    assert!(log.contains("0 bytes"), "{log}");
    assert_eq!(std::fs::metadata(&db).unwrap().len(), 0);
}

#[tokio::test(flavor = "multi_thread")]
async fn regression_two_gateways_on_one_database_refuse_the_second_naming_the_holder() {
    let dir = TempDir::new("two");
    let db = dir.path("store.db");
    let mut first = GatewayProc::start(&dir, "sf3", free_port(), &db);
    let s = session(&[first.port]).await;
    wait_for_role(&s, "sf3", "gateway", Duration::from_secs(30)).await;
    let log = refused_gateway(&dir, "sf3", &db);
    assert!(
        log.contains(&format!(
            "store {} is in use by another process (pid {}",
            db.display(),
            first.proc.child.id()
        )),
        "{log}"
    );
    // One sighting, written once.
    let e = sighting(
        "cam-a",
        1,
        now() - 1_000_000_000,
        EventKind::Placed,
        &["keys"],
        None,
    );
    put(&s, "sf3", &e).await;
    wait_stats(&s, "sf3", "the sighting stored", |st| st.events == 1).await;
    // The lock goes with the process, kill -9 included.
    first.restart(&dir);
    wait_stats(&s, "sf3", "restarted on the same database", |st| {
        st.events == 1
    })
    .await;
    let h: History = query_one(
        &s,
        &ObjectHistoryKey::new(id("sf3"), tag("keys")).to_string(),
        None,
        T,
    )
    .await
    .unwrap();
    assert_eq!(h.events.len(), 1, "written once: {h:?}");
}

#[tokio::test(flavor = "multi_thread")]
async fn regression_starting_on_a_full_or_read_only_disk_says_which_file_and_what_to_do() {
    if !is_root() {
        // Permission bits do not stop root, and only root can mount a tmpfs.
        println!("skipped: mounting a full and a read-only tmpfs needs root");
        return;
    }
    let dir = TempDir::new("disk");

    // A full disk: a 64 KiB tmpfs filled by one file.
    let full = Tmpfs::mount(dir.path("full"), "64k").expect("root checked above");
    {
        use std::io::Write;
        let mut f = std::fs::File::create(full.0.join("filler")).unwrap();
        let chunk = [0u8; 4096];
        while f.write_all(&chunk).and_then(|()| f.sync_all()).is_ok() {}
    }
    let db = full.0.join("store.db");
    let log = refused_gateway(&dir, "sf4", &db);
    assert!(
        log.contains(&format!(
            "cannot open store {}: the disk holding {} is full",
            db.display(),
            full.0.display()
        )),
        "{log}"
    );
    assert!(!log.contains("disk I/O error"), "{log}");

    // A read-only disk holding a store.
    let ro = Tmpfs::mount(dir.path("ro"), "4m").expect("root checked above");
    let db = ro.0.join("store.db");
    store_with_sightings(&dir, "sf4", &db, 1).await;
    ro.remount_ro();
    let log = refused_gateway(&dir, "sf4", &db);
    assert!(
        log.contains(&format!(
            "cannot open store {}: {} is on a read-only file system",
            db.display(),
            ro.0.display()
        )),
        "{log}"
    );
    assert!(!log.contains("unable to open database file"), "{log}");
    // ... and a new store there.
    let log = refused_gateway(&dir, "sf4", &ro.0.join("new.db"));
    assert!(log.contains("is on a read-only file system"), "{log}");
    // The store on it can still be checked.
    let check = run(&["store", "check", "--db", db.to_str().unwrap()], None);
    assert!(check.status.success(), "{}", stdout(&check));
}

#[tokio::test(flavor = "multi_thread")]
async fn regression_label_feedback_on_one_event_is_bounded_with_a_reason() {
    let dir = TempDir::new("labels");
    let gw = GatewayProc::start(&dir, "sf5", free_port(), &dir.path("store.db"));
    let s = session(&[gw.port]).await;
    wait_for_role(&s, "sf5", "gateway", Duration::from_secs(30)).await;
    let e = sighting(
        "cam-a",
        1,
        now() - 1_000_000_000,
        EventKind::Placed,
        &["cup"],
        None,
    );
    put(&s, "sf5", &e).await;
    wait_stats(&s, "sf5", "the sighting stored", |st| st.events == 1).await;
    let l = latest(&s, "sf5", "cup").await.unwrap();
    let key = ObjectFeedbackKey::new(id("sf5"), tag("cup")).to_string();
    let extra = 6;
    let mut refused = Vec::new();
    for i in 0..wire::MAX_LABELS_PER_EVENT + extra {
        let fb = Feedback {
            label: Some(tag(&format!("label-{i:03}"))),
            stamp_ns: Some(now() - 1000 + i as u64),
            ..verdict_on(&l, Verdict::Label)
        };
        match query_one::<FeedbackAck>(&s, &key, Some(fb.encode()), T).await {
            Ok(ack) => assert!(!ack.duplicate),
            Err(QueryError::Remote(e)) => refused.push(e),
            Err(e) => panic!("{e}"),
        }
    }
    assert_eq!(refused.len(), extra);
    for e in &refused {
        assert_eq!(e.error, "too_many_labels");
        assert!(e.reason.contains("64 labels"), "{}", e.reason);
    }
    let st = stats(&s, "sf5").await;
    assert_eq!(st.rejected["too_many_labels"], extra as u64);
    // Every tag's answer lists the event's tags: bounded, not growing with
    // what was sent.
    let all = query::<Location>(&s, &ObjectsAll::new(id("sf5")).to_string(), None, T)
        .await
        .unwrap();
    assert_eq!(all.len(), 1 + wire::MAX_LABELS_PER_EVENT);
    let bytes: usize = all
        .iter()
        .map(|r| r.as_ref().unwrap().1.encode().len())
        .sum();
    assert!(bytes < 256 * 1024, "objects/* is {bytes} bytes");
}
