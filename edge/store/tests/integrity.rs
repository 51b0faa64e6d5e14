//! The store's safety: damage is detected and refused by name, never
//! answered from; one process per database; label feedback is bounded;
//! stamp 0 is a stamp; schema-1 stores are migrated.

use std::path::Path;

use homeseek_keyexprs::*;
use homeseek_store::check::{check, salvage};
use homeseek_store::*;

mod common;

use common::*;

fn fb(loc: &Location, verdict: Verdict, stamp_ns: Option<u64>) -> Feedback {
    Feedback {
        event_id: loc.event_id,
        sighting: loc.sightings[0].clone(),
        verdict,
        label: None,
        other_event_id: None,
        other_sighting: None,
        stamp_ns,
    }
}

/// Everything the store answers: each tag's latest and whole history, and the stats.
fn answers(s: &Store) -> Vec<u8> {
    let core = s.core();
    let core = read_core(&core);
    let mut out = Vec::new();
    for t in core.tags() {
        match core.latest(t, TimeWindow::default()) {
            Ok(g) => out.extend(g.location(t).encode()),
            Err(m) => out.extend(format!("{m:?}").into_bytes()),
        }
        let (h, _) = core
            .history(t, TimeWindow::default(), 10_000, true)
            .unwrap();
        for g in h {
            out.extend(g.location(t).encode());
        }
    }
    out.extend(format!("{:?}", core.pairs()).into_bytes());
    drop(core);
    let mut st = s.stats().unwrap();
    st.rejected.clear();
    out.extend(st.encode());
    out
}

/// A store of 12 sightings (two of them merged), feedback of every kind and
/// forwards in the outbox; closed cleanly (everything in the main file).
fn build(p: &Path) -> Vec<u8> {
    let mut s = open(p);
    let mut batch = Vec::new();
    for i in 0..10u64 {
        let t = format!("thing-{i}");
        batch.push(ev(
            "cam-a",
            i + 1,
            100.0 + 10.0 * i as f64,
            &[t.as_str(), "common"],
            Some([177.025 + i as f64, 2.5, 0.75]),
        ));
    }
    // Merges with cam-a's first sighting: one event of two.
    batch.push(ev(
        "cam-b",
        1,
        101.0,
        &["thing-0", "common"],
        Some([177.05, 2.5, 0.75]),
    ));
    batch.push(ev("cam-b", 2, 400.0, &["cup"], None));
    s.ingest(&batch).unwrap();
    let l0 = latest(&s, "thing-0").unwrap();
    let l3 = latest(&s, "thing-3").unwrap();
    s.feedback(
        &tag("thing-0"),
        fb(&l0, Verdict::Valid, Some(150 * S)),
        160 * S,
    )
    .unwrap()
    .unwrap();
    s.feedback(&tag("thing-3"), fb(&l3, Verdict::Invalid, None), 170 * S)
        .unwrap()
        .unwrap();
    let mut label = fb(&l0, Verdict::Label, Some(180 * S));
    label.label = Some(tag("book"));
    s.feedback(&tag("thing-0"), label, 181 * S)
        .unwrap()
        .unwrap();
    let mut pair = fb(&l0, Verdict::Different, Some(190 * S));
    pair.other_event_id = Some(latest(&s, "thing-1").unwrap().event_id);
    s.feedback(&tag("common"), pair, 191 * S).unwrap().unwrap();
    let a = answers(&s);
    drop(s);
    a
}

fn flip(p: &Path, byte: usize, bit: u8) {
    let mut b = std::fs::read(p).unwrap();
    b[byte] ^= 1 << bit;
    std::fs::write(p, b).unwrap();
}

/// Where each log record's payload lies in the file, by seq.
fn payload_offsets(p: &Path) -> Vec<(i64, usize, usize)> {
    let file = std::fs::read(p).unwrap();
    let conn = rusqlite::Connection::open_with_flags(p, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
        .unwrap();
    let mut stmt = conn
        .prepare("SELECT seq, payload FROM log ORDER BY seq")
        .unwrap();
    let rows: Vec<(i64, Vec<u8>)> = stmt
        .query_map([], |r| Ok((r.get(0)?, r.get(1)?)))
        .unwrap()
        .map(Result::unwrap)
        .collect();
    rows.into_iter()
        .map(|(seq, payload)| {
            let at = file
                .windows(payload.len())
                .position(|w| w == payload.as_slice())
                .expect("payload is in the main file");
            (seq, at, payload.len())
        })
        .collect()
}

fn damaged_seq(r: Result<Store, StoreError>) -> Option<i64> {
    match r {
        Err(StoreError::Damaged { problem, .. }) => problem.seq(),
        Err(e) => panic!("refused, but not as damage: {e}"),
        Ok(_) => panic!("opened a damaged store"),
    }
}

#[test]
fn regression_a_store_truncated_to_0_bytes_is_refused_not_started_empty() {
    let d = Dir::new("zero");
    let p = d.path("s.db");
    build(&p);
    std::fs::File::create(&p).unwrap(); // truncates to 0 bytes
    let e = Store::open(&p, MergeConfig::default())
        .err()
        .expect("refused");
    let msg = e.to_string();
    assert!(matches!(e, StoreError::Damaged { .. }), "{msg}");
    assert!(msg.contains(&p.display().to_string()), "{msg}");
    assert!(msg.contains("0 bytes"), "{msg}");
    assert!(msg.contains("homeseek store check --db"), "{msg}");
    assert_eq!(std::fs::metadata(&p).unwrap().len(), 0, "nothing written");
    // A file that is not SQLite, and a damaged header, are refused too.
    std::fs::write(&p, b"not a database at all, just some text").unwrap();
    let msg = Store::open(&p, MergeConfig::default())
        .err()
        .unwrap()
        .to_string();
    assert!(msg.contains("not an SQLite database"), "{msg}");
    let q = d.path("t.db");
    build(&q);
    flip(&q, 3, 0); // inside "SQLite format 3"
    assert!(matches!(
        Store::open(&q, MergeConfig::default()),
        Err(StoreError::Damaged { .. })
    ));
}

#[test]
fn a_path_that_does_not_exist_is_a_new_empty_store() {
    let d = Dir::new("new");
    let p = d.path("s.db");
    let s = open(&p);
    assert_eq!(s.stats().unwrap().events, 0);
    drop(s);
    assert!(check(&p).unwrap().clean());
    assert!(
        !d.path("s.db.creating").exists(),
        "built beside it and renamed"
    );
}

#[test]
fn regression_a_bit_flipped_in_any_log_payload_is_refused_naming_its_record() {
    let d = Dir::new("flips");
    let p = d.path("s.db");
    build(&p);
    let clean = std::fs::read(&p).unwrap();
    let q = d.path("f.db");
    for (seq, at, len) in payload_offsets(&p) {
        for byte in at..at + len {
            let bit = (byte * 5 % 8) as u8;
            std::fs::write(&q, &clean).unwrap();
            flip(&q, byte, bit);
            assert_eq!(
                damaged_seq(Store::open(&q, MergeConfig::default())),
                Some(seq),
                "bit {bit} of byte {byte} (payload of record {seq})"
            );
        }
    }
}

#[test]
fn regression_a_single_bit_flip_anywhere_is_refused_or_changes_no_answer() {
    // 4 of 16 single-bit flips used to start and answer wrongly (177.025 m
    // became 177.05 m; an event split in two). Now every flip is either
    // refused or harmless (free space, header fields SQLite does not use).
    let d = Dir::new("anywhere");
    let p = d.path("s.db");
    let want = build(&p);
    let clean = std::fs::read(&p).unwrap();
    let q = d.path("f.db");
    let mut refused = 0;
    // Every 7th byte of the file, a bit chosen by the byte's position.
    for byte in (0..clean.len()).step_by(7) {
        let bit = (byte % 8) as u8;
        std::fs::write(&q, &clean).unwrap();
        flip(&q, byte, bit);
        match Store::open(&q, MergeConfig::default()) {
            Ok(s) => assert_eq!(
                answers(&s),
                want,
                "bit {bit} of byte {byte} opened and answered differently"
            ),
            Err(_) => refused += 1,
        }
        for sfx in ["-wal", "-shm"] {
            let _ = std::fs::remove_file(d.path(&format!("f.db{sfx}")));
        }
    }
    assert!(refused > 0);
}

#[test]
fn check_names_the_damaged_record_without_touching_the_file_and_salvage_keeps_the_rest() {
    let d = Dir::new("salvage");
    let p = d.path("s.db");
    build(&p);
    let offsets = payload_offsets(&p);
    // Damage the payload of record 4 (thing-3's sighting) and record 8.
    let (seq4, at4, len4) = offsets[3];
    let (seq8, at8, _) = offsets[7];
    flip(&p, at4 + len4 / 2, 2);
    flip(&p, at8 + 5, 6);
    let before = std::fs::read(&p).unwrap();
    let r = check(&p).unwrap();
    assert!(!r.clean());
    let seqs: Vec<i64> = r.problems.iter().filter_map(|p| p.seq()).collect();
    // thing-3's invalid feedback no longer resolves without its sighting.
    assert!(
        seqs.contains(&seq4) && seqs.contains(&seq8),
        "{:?}",
        r.problems
    );
    assert!(
        r.problems
            .iter()
            .any(|p| p.to_string().contains("checksum")),
        "{:?}",
        r.problems
    );
    assert_eq!(std::fs::read(&p).unwrap(), before, "check wrote nothing");
    assert!(
        !d.path("s.db-wal").exists() || std::fs::metadata(d.path("s.db-wal")).unwrap().len() == 0
    );

    let out = d.path("new.db");
    let s = salvage(&p, &out).unwrap();
    let skipped: Vec<i64> = s.skipped.iter().filter_map(|p| p.seq()).collect();
    assert!(
        skipped.contains(&seq4) && skipped.contains(&seq8),
        "{:?}",
        s.skipped
    );
    assert_eq!(std::fs::read(&p).unwrap(), before, "salvage only read");
    assert!(check(&out).unwrap().clean());
    let n = open(&out);
    assert!(matches!(latest(&n, "thing-3"), Err(Miss::UnknownTag)));
    let l0 = latest(&n, "thing-0").unwrap();
    assert_eq!(l0.sightings.len(), 2, "the merged event is whole");
    assert!(l0.confirmed);
    assert!(l0.tags.contains(&tag("book")), "the label survived");
    assert_eq!(
        latest(&n, "thing-9").unwrap().position_m,
        Some([186.025, 2.5, 0.75])
    );
    assert_eq!(n.pending_count().unwrap(), 7, "the outbox came along");
    drop(n);
    // An existing --out is never overwritten.
    let again = salvage(&p, &out).err().unwrap().to_string();
    assert!(again.contains("exists"), "{again}");
}

#[test]
fn a_gap_in_the_log_is_damage() {
    let d = Dir::new("gap");
    let p = d.path("s.db");
    build(&p);
    let conn = rusqlite::Connection::open(&p).unwrap();
    conn.execute("DELETE FROM log WHERE seq = 5", []).unwrap();
    drop(conn);
    let e = Store::open(&p, MergeConfig::default()).err().unwrap();
    assert!(e.to_string().contains("record 5 is missing"), "{e}");
}

#[test]
fn damaged_settings_are_refused() {
    let d = Dir::new("meta");
    let p = d.path("s.db");
    build(&p);
    let conn = rusqlite::Connection::open(&p).unwrap();
    conn.execute(
        "UPDATE meta SET value = value + 1 WHERE key = 'merge_radius_um'",
        [],
    )
    .unwrap();
    drop(conn);
    let e = Store::open(&p, MergeConfig::default()).err().unwrap();
    assert!(matches!(e, StoreError::Damaged { .. }), "{e}");
    assert!(e.to_string().contains("checksum"), "{e}");
}

#[test]
fn regression_a_second_process_on_one_database_is_refused_with_the_holders_pid() {
    let d = Dir::new("lock");
    let p = d.path("s.db");
    let first = open(&p);
    match Store::open(&p, MergeConfig::default()) {
        Err(e @ StoreError::Locked { .. }) => {
            let m = e.to_string();
            assert!(m.contains(&p.display().to_string()), "{m}");
            assert!(m.contains(&format!("pid {}", std::process::id())), "{m}");
        }
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("two stores on one database"),
    }
    drop(first);
    drop(open(&p));
}

/// The schema-1 store of earlier builds: no checksums.
fn schema_1(p: &Path, events: &[Incoming], feedback: &[(Tag, Feedback, u64)]) {
    let conn = rusqlite::Connection::open(p).unwrap();
    conn.execute_batch(
        "PRAGMA journal_mode=WAL;
         CREATE TABLE meta(key TEXT PRIMARY KEY, value INTEGER NOT NULL);
         CREATE TABLE log(seq INTEGER PRIMARY KEY, kind INTEGER NOT NULL, tag TEXT,
                          received_ns INTEGER NOT NULL, payload BLOB NOT NULL);
         CREATE TABLE outbox(id INTEGER PRIMARY KEY, node TEXT NOT NULL, payload BLOB NOT NULL,
                             delivered INTEGER NOT NULL DEFAULT 0);
         CREATE INDEX outbox_pending ON outbox(node) WHERE delivered = 0;
         INSERT INTO meta VALUES('schema', 1), ('merge_window_ns', 5000000000),
                                ('merge_radius_um', 300000);",
    )
    .unwrap();
    for e in events {
        conn.execute(
            "INSERT INTO log(kind, tag, received_ns, payload) VALUES(1, NULL, ?1, ?2)",
            rusqlite::params![e.received_ns as i64, e.event.encode()],
        )
        .unwrap();
    }
    for (t, f, r) in feedback {
        conn.execute(
            "INSERT INTO log(kind, tag, received_ns, payload) VALUES(2, ?1, ?2, ?3)",
            rusqlite::params![t.as_str(), *r as i64, f.encode()],
        )
        .unwrap();
    }
}

#[test]
fn a_schema_1_store_is_migrated_with_checksums_and_answers_as_before() {
    let d = Dir::new("migrate");
    let p = d.path("old.db");
    let e = ev("cam-a", 1, 100.0, &["cup"], Some([1.0, 2.0, 0.5]));
    let f = Feedback {
        event_id: 1,
        sighting: Sighting {
            node: id("cam-a"),
            local_id: 1,
        },
        verdict: Verdict::Valid,
        label: None,
        other_event_id: None,
        other_sighting: None,
        stamp_ns: None,
    };
    schema_1(&p, std::slice::from_ref(&e), &[(tag("cup"), f, 200 * S)]);
    let r = check(&p).unwrap();
    assert!(r.clean(), "{:?}", r.problems);
    assert_eq!(r.schema, 1);
    let s = open(&p);
    let l = latest(&s, "cup").unwrap();
    assert!(l.confirmed);
    assert_eq!(l.position_m, Some([1.0, 2.0, 0.5]));
    drop(s);
    let r = check(&p).unwrap();
    assert_eq!(r.schema, 4);
    assert!(r.clean(), "{:?}", r.problems);
    assert_eq!(r.good_records, 2);
    // Now a flip is caught.
    let (seq, at, _) = payload_offsets(&p)[0];
    flip(&p, at + 3, 1);
    assert_eq!(
        damaged_seq(Store::open(&p, MergeConfig::default())),
        Some(seq)
    );
}

#[test]
fn a_damaged_schema_1_store_is_refused_and_not_migrated() {
    let d = Dir::new("migrate-bad");
    let p = d.path("old.db");
    let mut bad = ev("cam-a", 1, 100.0, &["cup"], None);
    bad.event.local_id = 1;
    schema_1(&p, &[bad], &[]);
    let conn = rusqlite::Connection::open(&p).unwrap();
    conn.execute("UPDATE log SET payload = x'a1' WHERE seq = 1", [])
        .unwrap();
    drop(conn);
    assert_eq!(
        damaged_seq(Store::open(&p, MergeConfig::default())),
        Some(1)
    );
    assert_eq!(check(&p).unwrap().schema, 1, "left as it was");
}

#[test]
fn regression_labels_on_one_event_are_bounded_in_count_and_reply_size() {
    let d = Dir::new("labels");
    let p = d.path("s.db");
    let mut s = open(&p);
    s.ingest(&[ev("cam-a", 1, 100.0, &["cup"], None)]).unwrap();
    let l = latest(&s, "cup").unwrap();
    let mut refused = 0;
    for i in 0..200u64 {
        let mut f = fb(&l, Verdict::Label, Some((200 + i) * S));
        f.label = Some(tag(&format!("label-{i:03}")));
        match s.feedback(&tag("cup"), f, (300 + i) * S).unwrap() {
            Ok(_) => {}
            Err(FeedbackError::TooManyLabels { event_id, label }) => {
                assert_eq!(event_id, l.event_id);
                assert!(label.as_str() >= "label-064", "{label}");
                refused += 1;
            }
            Err(e) => panic!("{e}"),
        }
    }
    assert_eq!(refused, 200 - wire::MAX_LABELS_PER_EVENT);
    // A label the event has is taken again (it is not a new one).
    let mut again = fb(&l, Verdict::Label, Some(999 * S));
    again.label = Some(tag("label-000"));
    assert!(s.feedback(&tag("cup"), again, 1000 * S).unwrap().is_ok());
    let st = s.stats().unwrap();
    assert_eq!(st.rejected["too_many_labels"], refused as u64);
    assert_eq!(st.rejected["feedback_refused"], 0);
    let got = latest(&s, "cup").unwrap();
    assert_eq!(got.tags.len(), 1 + wire::MAX_LABELS_PER_EVENT);
    // Every tag's answer lists the event's tags: the whole `objects/*`
    // reply is bounded by the bound squared, not by what was sent.
    let core = s.core();
    let core = read_core(&core);
    let total: usize = core
        .tags()
        .into_iter()
        .map(|t| {
            core.latest(t, TimeWindow::default())
                .unwrap()
                .location(t)
                .encode()
                .len()
        })
        .sum();
    assert_eq!(core.tags().len(), 1 + wire::MAX_LABELS_PER_EVENT);
    assert!(total < 256 * 1024, "objects/* is {total} bytes");
    drop(core);
    // The bound holds across a reopen, and a refused label was never logged.
    drop(s);
    let s = open(&p);
    assert_eq!(latest(&s, "cup").unwrap(), got);
}

#[test]
fn regression_a_feedback_stamped_0_is_not_a_duplicate_of_an_unstamped_one() {
    let d = Dir::new("stamp0");
    let p = d.path("s.db");
    let mut s = open(&p);
    s.ingest(&[ev("cam-a", 1, 100.0, &["cup"], None)]).unwrap();
    let l = latest(&s, "cup").unwrap();
    let first = s
        .feedback(&tag("cup"), fb(&l, Verdict::Valid, None), 200 * S)
        .unwrap()
        .unwrap();
    assert!(!first.resolved.duplicate);
    let zero = s
        .feedback(&tag("cup"), fb(&l, Verdict::Valid, Some(0)), 201 * S)
        .unwrap()
        .unwrap();
    assert!(!zero.resolved.duplicate, "stamp 0 is a stamp");
    assert_eq!(zero.resolved.feedback.stamp_ns, Some(0));
    // The same unstamped verdict again, and stamp 0 again, are duplicates.
    for f in [
        fb(&l, Verdict::Valid, None),
        fb(&l, Verdict::Valid, Some(0)),
    ] {
        assert!(
            s.feedback(&tag("cup"), f, 202 * S)
                .unwrap()
                .unwrap()
                .resolved
                .duplicate
        );
    }
    assert_eq!(s.stats().unwrap().feedback, 2);
    drop(s);
    assert_eq!(open(&p).stats().unwrap().feedback, 2, "replays the same");
}
