//! The store's behaviour: merging (Table 4.1), retirement, feedback,
//! queries, and durability across reopen.

use std::path::PathBuf;

use homeseek_keyexprs::*;
use homeseek_store::*;
use proptest::prelude::*;

mod common;

use common::*;

/// A store file in a directory of its own (removed on drop with its
/// `-wal`, `-shm` and `.lock` companions).
struct TempDb(PathBuf, #[allow(dead_code)] Dir);
impl TempDb {
    fn new(name: &str) -> Self {
        let d = Dir::new(name);
        Self(d.path("store.db"), d)
    }
    fn open(&self) -> Store {
        Store::open(&self.0, MergeConfig::default()).unwrap()
    }
}

fn taken(
    node: &str,
    local_id: u64,
    stamp_s: f64,
    tags: &[&str],
    pos: Option<[f64; 3]>,
) -> Incoming {
    let mut i = ev(node, local_id, stamp_s, tags, pos);
    i.event.kind = EventKind::Taken;
    i
}

fn fb(loc: &Location, verdict: Verdict) -> Feedback {
    Feedback {
        event_id: loc.event_id,
        sighting: loc.sightings[0].clone(),
        verdict,
        label: None,
        other_event_id: None,
        other_sighting: None,
        stamp_ns: Some(loc.stamp_ns + 1),
    }
}

#[test]
fn overlapping_nodes_merge_into_one_event() {
    let db = TempDb::new("merge");
    let mut s = db.open();
    let r = s
        .ingest(&[
            ev("a", 1, 100.0, &["book", "cup"], Some([1.0, 1.0, 1.0])),
            ev("b", 9, 104.0, &["book"], Some([1.2, 1.0, 1.0])),
        ])
        .unwrap();
    assert_eq!((r.created, r.merged), (1, 1));
    let l = latest(&s, "book").unwrap();
    assert_eq!(l.tags, vec![tag("book")], "tags are the intersection");
    assert_eq!(l.stamp_ns, 102 * S, "stamp is the mean");
    let p = l.position_m.unwrap();
    assert!((p[0] - 1.1).abs() < 1e-9, "position is the mean: {p:?}");
    assert_eq!(l.sightings.len(), 2);
    assert_eq!(
        latest(&s, "cup").unwrap_err(),
        Miss::UnknownTag,
        "cup left the merged tags"
    );
}

#[test]
fn sightings_that_must_not_merge_stay_apart() {
    let db = TempDb::new("apart");
    let mut s = db.open();
    s.ingest(&[
        ev("a", 1, 100.0, &["book"], Some([1.0, 1.0, 1.0])),
        ev("a", 2, 101.0, &["book"], Some([1.0, 1.0, 1.0])), // same node as a/1
        ev("b", 1, 106.0, &["book"], Some([1.0, 1.0, 1.0])), // 6 s after a/1, 5 s after a/2
        ev("c", 1, 100.5, &["book"], Some([1.5, 1.0, 1.0])), // 0.5 m away
        ev("d", 1, 100.2, &["cup"], Some([1.0, 1.0, 1.0])),  // no shared tag
    ])
    .unwrap();
    let core = s.core();
    let core = read_core(&core);
    // b/1 is within 5 s of a/2 (101 → 106) and merges with it; nothing else merges.
    assert_eq!(core.event_count(), 4);
    assert_eq!(core.merge_count(), 1);
}

#[test]
fn a_late_sighting_joins_its_event_in_place() {
    let db = TempDb::new("late");
    let mut s = db.open();
    s.ingest(&[ev("a", 1, 100.0, &["keys"], None)]).unwrap();
    s.ingest(&[ev("x", 1, 200.0, &["keys"], None)]).unwrap();
    let before = latest(&s, "keys").unwrap();
    assert_eq!(before.event_id, 2);
    s.ingest(&[ev("b", 5, 101.0, &["keys"], None)]).unwrap();
    let core = s.core();
    let core = read_core(&core);
    let g = core.event(1).unwrap();
    assert_eq!(g.members.len(), 2, "joined event 1");
    assert_eq!(g.id, 1, "kept its id");
    assert_eq!(core.event_count(), 2);
}

#[test]
fn a_repeated_sighting_changes_nothing() {
    let db = TempDb::new("dup");
    let mut s = db.open();
    let batch = [
        ev("a", 1, 100.0, &["cup"], None),
        ev("b", 1, 101.0, &["cup"], None),
    ];
    s.ingest(&batch).unwrap();
    let before = latest(&s, "cup").unwrap();
    let r = s.ingest(&batch).unwrap();
    assert_eq!(r.duplicates, 2);
    let r = s.ingest(&[ev("a", 1, 500.0, &["phone"], None)]).unwrap();
    assert_eq!(
        r.duplicates, 1,
        "same (node, local_id) with other content is still a duplicate"
    );
    assert_eq!(latest(&s, "cup").unwrap(), before);
    assert_eq!(latest(&s, "phone").unwrap_err(), Miss::UnknownTag);
}

#[test]
fn taken_retires_the_current_location() {
    let db = TempDb::new("taken");
    let mut s = db.open();
    s.ingest(&[
        ev("k", 1, 100.0, &["cup"], Some([6.0, 1.0, 0.9])),
        taken("k", 2, 400.0, &["cup"], Some([6.05, 1.0, 0.9])),
    ])
    .unwrap();
    match latest(&s, "cup").unwrap_err() {
        Miss::NoLocation { taken_ns, invalid } => {
            assert_eq!(taken_ns, Some(400 * S));
            assert_eq!(invalid, 0);
        }
        other => panic!("{other:?}"),
    }
    s.ingest(&[ev("l", 1, 500.0, &["cup"], Some([2.0, 3.0, 0.7]))])
        .unwrap();
    assert_eq!(latest(&s, "cup").unwrap().position_m, Some([2.0, 3.0, 0.7]));
    let core = s.core();
    let core = read_core(&core);
    let (h, more) = core
        .history(&tag("cup"), TimeWindow::default(), 10, false)
        .unwrap();
    assert!(!more);
    let kinds: Vec<_> = h.iter().map(|g| (g.kind, g.retired_ns)).collect();
    assert_eq!(
        kinds,
        vec![
            (EventKind::Placed, None),
            (EventKind::Taken, None),
            (EventKind::Placed, Some(400 * S))
        ]
    );
}

#[test]
fn regression_an_older_sighting_after_a_take_is_answered_as_old_with_the_take() {
    // The book was seen on the shelf, then on the desk, then taken from the
    // desk: the shelf is the store's answer, but only as an old one.
    let db = TempDb::new("taken-since");
    let mut s = db.open();
    s.ingest(&[
        ev("shelf", 1, 100.0, &["book"], Some([1.0, 1.0, 1.2])),
        ev("desk", 1, 200.0, &["book"], Some([3.0, 2.0, 0.75])),
        taken("desk", 2, 300.0, &["book"], Some([3.0, 2.0, 0.75])),
    ])
    .unwrap();
    let answer = |s: &Store, window: TimeWindow| {
        let core = s.core();
        let core = read_core(&core);
        core.answer(&tag("book"), window)
    };
    let loc = answer(&s, TimeWindow::default()).unwrap();
    assert_eq!(loc.position_m, Some([1.0, 1.0, 1.2]));
    let since = loc.taken_since.expect("the take after the answer");
    assert_eq!((since.stamp_ns, since.nodes), (300 * S, vec![id("desk")]));
    // The cached answer (what a get without a window is served) says so too.
    {
        let core = s.core();
        let core = read_core(&core);
        let cached = core.latest_encoded(&tag("book")).unwrap().unwrap();
        let cached = Location::decode(cached, &DecodeCtx::trusting())
            .unwrap()
            .msg;
        assert_eq!(cached.taken_since.map(|t| t.stamp_ns), Some(300 * S));
    }
    // A window that ends before the take answers without it.
    let before = TimeWindow {
        after_ns: None,
        before_ns: Some(250 * S),
    };
    // (The desk's placement is retired all the same: the shelf answers.)
    let loc = answer(&s, before).unwrap();
    assert_eq!(
        (loc.position_m, loc.taken_since),
        (Some([1.0, 1.0, 1.2]), None)
    );
    // A newer placement is a fresh answer again.
    s.ingest(&[ev("shelf", 2, 400.0, &["book"], Some([1.0, 1.0, 1.2]))])
        .unwrap();
    let loc = answer(&s, TimeWindow::default()).unwrap();
    assert_eq!((loc.stamp_ns, loc.taken_since), (400 * S, None));
}

#[test]
fn taken_names_its_placement_explicitly() {
    let db = TempDb::new("taken-explicit");
    let mut s = db.open();
    let mut t = taken("k", 3, 400.0, &["cup"], None);
    t.event.placed_local_id = Some(1);
    s.ingest(&[
        ev("k", 1, 100.0, &["cup"], Some([6.0, 1.0, 0.9])),
        ev("m", 1, 300.0, &["cup"], Some([1.0, 1.0, 0.9])),
        t,
    ])
    .unwrap();
    // The newer cup sighting elsewhere (m/1) is untouched; k/1 is retired.
    assert_eq!(latest(&s, "cup").unwrap().sightings[0].node, id("m"));
    let core = s.core();
    let core = read_core(&core);
    assert_eq!(core.event(1).unwrap().retired_ns, Some(400 * S));
}

#[test]
fn invalid_brings_the_next_older_forward_and_valid_confirms() {
    let db = TempDb::new("feedback");
    let mut s = db.open();
    s.ingest(&[
        ev("a", 1, 100.0, &["keys"], None),
        ev("a", 2, 200.0, &["keys"], None),
    ])
    .unwrap();
    let newest = latest(&s, "keys").unwrap();
    assert_eq!(newest.event_id, 2);
    let out = s
        .feedback(&tag("keys"), fb(&newest, Verdict::Invalid), 1)
        .unwrap()
        .unwrap();
    assert!(!out.resolved.duplicate);
    assert_eq!(out.resolved.forwards.len(), 1);
    assert_eq!(out.resolved.forwards[0].0, id("a"));
    assert_eq!(out.resolved.forwards[0].1.local_ids, vec![2]);
    let older = latest(&s, "keys").unwrap();
    assert_eq!(older.event_id, 1);
    s.feedback(&tag("keys"), fb(&older, Verdict::Valid), 2)
        .unwrap()
        .unwrap();
    assert!(latest(&s, "keys").unwrap().confirmed);
    // Same feedback again: a duplicate, nothing forwarded.
    let again = s
        .feedback(&tag("keys"), fb(&older, Verdict::Valid), 3)
        .unwrap()
        .unwrap();
    assert!(again.resolved.duplicate);
    assert!(again.outbox_ids.is_empty());
    // Both invalid: no location, and the reason says so.
    s.feedback(&tag("keys"), fb(&older, Verdict::Invalid), 4)
        .unwrap()
        .unwrap();
    assert_eq!(
        latest(&s, "keys").unwrap_err(),
        Miss::NoLocation {
            taken_ns: None,
            invalid: 2
        }
    );
    let core = s.core();
    let core = read_core(&core);
    let (h, _) = core
        .history(&tag("keys"), TimeWindow::default(), 10, false)
        .unwrap();
    assert!(h.is_empty());
    let (h, _) = core
        .history(&tag("keys"), TimeWindow::default(), 10, true)
        .unwrap();
    assert_eq!(h.len(), 2);
}

#[test]
fn a_label_makes_the_event_answer_for_it() {
    let db = TempDb::new("label");
    let mut s = db.open();
    s.ingest(&[ev("a", 1, 100.0, &["unknown"], None)]).unwrap();
    let l = latest(&s, "unknown").unwrap();
    let mut f = fb(&l, Verdict::Label);
    f.label = Some(tag("wallet"));
    s.feedback(&tag("unknown"), f, 1).unwrap().unwrap();
    let w = latest(&s, "wallet").unwrap();
    assert_eq!(w.event_id, l.event_id);
    assert!(w.confirmed);
    assert!(w.tags.contains(&tag("wallet")));
}

#[test]
fn pairs_record_must_and_cannot_links() {
    let db = TempDb::new("pairs");
    let mut s = db.open();
    s.ingest(&[
        ev("a", 1, 100.0, &["cup"], None),
        ev("b", 1, 900.0, &["cup"], None),
    ])
    .unwrap();
    let newest = latest(&s, "cup").unwrap();
    let mut f = fb(&newest, Verdict::Same);
    f.other_sighting = Some(Sighting {
        node: id("a"),
        local_id: 1,
    });
    f.other_event_id = Some(1);
    let out = s.feedback(&tag("cup"), f.clone(), 1).unwrap().unwrap();
    assert_eq!(out.resolved.other_event_id, Some(1));
    assert_eq!(out.resolved.forwards[0].1.other_sightings[0].node, id("a"));
    let core = s.core();
    assert_eq!(read_core(&core).pairs(), &[(2, 1, true)]);
    f.other_sighting = None;
    f.other_event_id = Some(2);
    f.verdict = Verdict::Different;
    assert_eq!(
        s.feedback(&tag("cup"), f, 2).unwrap().unwrap_err(),
        FeedbackError::SameEvent(2)
    );
}

#[test]
fn feedback_on_unknown_events_or_tags_is_refused() {
    let db = TempDb::new("refused");
    let mut s = db.open();
    s.ingest(&[ev("a", 1, 100.0, &["cup"], None)]).unwrap();
    let l = latest(&s, "cup").unwrap();
    let mut f = fb(&l, Verdict::Invalid);
    f.sighting.local_id = 99;
    f.event_id = 99;
    assert!(matches!(
        s.feedback(&tag("cup"), f, 1).unwrap(),
        Err(FeedbackError::UnknownEvent { .. })
    ));
    assert!(matches!(
        s.feedback(&tag("book"), fb(&l, Verdict::Invalid), 1)
            .unwrap(),
        Err(FeedbackError::TagNotOnEvent { .. })
    ));
    assert_eq!(s.stats().unwrap().feedback, 0);
}

#[test]
fn feedback_resolves_by_sighting_in_a_store_with_other_ids() {
    let db = TempDb::new("by-sighting");
    let mut s = db.open();
    s.ingest(&[
        ev("z", 1, 10.0, &["pen"], None),
        ev("a", 1, 100.0, &["cup"], None),
    ])
    .unwrap();
    let l = latest(&s, "cup").unwrap();
    let mut f = fb(&l, Verdict::Invalid);
    f.event_id = 1; // the id it had in another store: here that is the pen
    let out = s.feedback(&tag("cup"), f, 1).unwrap().unwrap();
    assert_eq!(out.resolved.event_id, l.event_id);
}

#[test]
fn time_frames_bound_the_answer() {
    let db = TempDb::new("frame");
    let mut s = db.open();
    s.ingest(&[
        ev("a", 1, 100.0, &["book"], None),
        ev("a", 2, 200.0, &["book"], None),
        ev("a", 3, 300.0, &["book"], None),
    ])
    .unwrap();
    let core = s.core();
    let core = read_core(&core);
    let at = |after: Option<u64>, before: Option<u64>| {
        core.latest(
            &tag("book"),
            TimeWindow {
                after_ns: after.map(|a| a * S),
                before_ns: before.map(|b| b * S),
            },
        )
        .map(|g| g.stamp_ns / S)
    };
    assert_eq!(at(None, None), Ok(300));
    assert_eq!(at(None, Some(300)), Ok(200), "before is exclusive");
    assert_eq!(at(Some(100), Some(101)), Ok(100), "after is inclusive");
    assert_eq!(at(Some(301), None), Err(Miss::NoneInFrame));
    let (h, more) = core
        .history(&tag("book"), TimeWindow::default(), 2, false)
        .unwrap();
    assert_eq!(
        h.iter().map(|g| g.stamp_ns / S).collect::<Vec<_>>(),
        vec![300, 200]
    );
    assert!(more);
}

#[test]
fn a_reopened_store_answers_exactly_as_before() {
    let db = TempDb::new("reopen");
    let snapshot = |s: &Store| {
        let core = s.core();
        let core = read_core(&core);
        let tags: Vec<Tag> = core.tags().into_iter().cloned().collect();
        tags.iter()
            .map(|t| {
                (
                    core.latest(t, TimeWindow::default()).map(|g| g.location(t)),
                    core.history(t, TimeWindow::default(), 1000, true)
                        .unwrap()
                        .0
                        .iter()
                        .map(|g| g.location(t))
                        .collect::<Vec<_>>(),
                )
            })
            .collect::<Vec<_>>()
    };
    let before = {
        let mut s = db.open();
        s.ingest(&[
            ev("a", 1, 100.0, &["book", "cup"], Some([1.0, 1.0, 1.0])),
            ev("b", 1, 101.0, &["book"], Some([1.1, 1.0, 1.0])),
            ev("a", 2, 300.0, &["keys"], None),
            taken("a", 3, 400.0, &["keys"], None),
            ev("c", 1, 500.0, &["keys"], None),
        ])
        .unwrap();
        let l = latest(&s, "keys").unwrap();
        s.feedback(&tag("keys"), fb(&l, Verdict::Invalid), 7)
            .unwrap()
            .unwrap();
        let snap = snapshot(&s);
        // No clean shutdown: the process just goes away.
        s.abandon();
        snap
    };
    let s = db.open();
    assert_eq!(snapshot(&s), before);
    assert_eq!(s.stats().unwrap().feedback, 1);
    assert_eq!(
        s.stats().unwrap().pending_feedback,
        1,
        "the forward to c is still owed"
    );
}

#[test]
fn the_outbox_survives_reopen_until_acknowledged() {
    let db = TempDb::new("outbox");
    {
        let mut s = db.open();
        s.ingest(&[
            ev("a", 1, 100.0, &["cup"], None),
            ev("b", 4, 101.0, &["cup"], None),
        ])
        .unwrap();
        let l = latest(&s, "cup").unwrap();
        let out = s
            .feedback(&tag("cup"), fb(&l, Verdict::Valid), 1)
            .unwrap()
            .unwrap();
        assert_eq!(out.outbox_ids.len(), 2, "one forward per reporting node");
        assert_eq!(s.acknowledge(&id("a"), &out.outbox_ids[..1]).unwrap(), 1);
    }
    let mut s = db.open();
    assert!(s.pending_for(&id("a")).unwrap().is_empty());
    let pending = s.pending_for(&id("b")).unwrap();
    assert_eq!(pending.len(), 1);
    assert_eq!(pending[0].1.local_ids, vec![4]);
    assert_eq!(pending[0].1.verdict, Verdict::Valid);
    assert_eq!(s.acknowledge(&id("b"), &[pending[0].0]).unwrap(), 1);
    assert_eq!(s.stats().unwrap().pending_feedback, 0);
}

#[test]
fn a_forward_is_acknowledged_only_by_its_own_node() {
    let db = TempDb::new("ack");
    let mut s = db.open();
    s.ingest(&[
        ev("a", 1, 100.0, &["cup"], None),
        ev("b", 4, 101.0, &["cup"], None),
    ])
    .unwrap();
    let l = latest(&s, "cup").unwrap();
    let out = s
        .feedback(&tag("cup"), fb(&l, Verdict::Valid), 1)
        .unwrap()
        .unwrap();
    let (for_a, for_b) = (out.outbox_ids[0], out.outbox_ids[1]);
    assert_eq!(
        s.acknowledge(&id("a"), &[for_b]).unwrap(),
        0,
        "a cannot acknowledge b's"
    );
    assert_eq!(s.acknowledge(&id("a"), &[for_a, for_a]).unwrap(), 1);
    assert_eq!(
        s.acknowledge(&id("a"), &[for_a]).unwrap(),
        0,
        "already acknowledged"
    );
    assert_eq!(s.stats().unwrap().pending_feedback, 1);
    drop(s);
    let mut s = db.open();
    assert!(s.pending_for(&id("a")).unwrap().is_empty());
    assert_eq!(s.acknowledge(&id("b"), &[for_b]).unwrap(), 1);
    assert_eq!(s.stats().unwrap().pending_feedback, 0);
}

#[test]
fn a_database_of_another_schema_is_refused() {
    let db = TempDb::new("schema");
    drop(db.open());
    let conn = rusqlite::Connection::open(&db.0).unwrap();
    conn.execute("UPDATE meta SET value = 99 WHERE key = 'schema'", [])
        .unwrap();
    drop(conn);
    match Store::open(&db.0, MergeConfig::default()) {
        Err(StoreError::Config(m)) => assert!(m.contains("schema 99"), "{m}"),
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("opened a database of another schema"),
    }
}

#[test]
fn a_corrupt_log_record_is_reported_not_served() {
    let db = TempDb::new("corrupt");
    {
        let mut s = db.open();
        s.ingest(&[ev("a", 1, 100.0, &["cup"], None)]).unwrap();
    }
    let conn = rusqlite::Connection::open(&db.0).unwrap();
    conn.execute("UPDATE log SET payload = x'ff00' WHERE seq = 1", [])
        .unwrap();
    drop(conn);
    match Store::open(&db.0, MergeConfig::default()) {
        Err(StoreError::Damaged { problem, .. }) => assert_eq!(problem.seq(), Some(1)),
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("served a corrupt log"),
    }
}

#[test]
fn regression_reopening_with_other_merge_settings_is_refused() {
    let db = TempDb::new("merge-settings");
    drop(db.open());
    let other = MergeConfig {
        window_ns: 1_000_000_000,
        radius_m: 0.3,
    };
    match Store::open(&db.0, other) {
        Err(StoreError::Config(m)) => assert!(m.contains("merge_window_ns = 5000000000"), "{m}"),
        Err(e) => panic!("{e}"),
        Ok(_) => panic!("reopened under other merge rules"),
    }
    assert!(Store::open(&db.0, MergeConfig::default()).is_ok());
}

#[test]
fn regression_feedback_with_an_unknown_sighting_does_not_fall_back_to_its_event_id() {
    let db = TempDb::new("no-fallback");
    let mut s = db.open();
    s.ingest(&[
        ev("a", 1, 100.0, &["cup"], None),
        ev("a", 2, 200.0, &["cup"], None),
    ])
    .unwrap();
    let l = latest(&s, "cup").unwrap();
    let mut f = fb(&l, Verdict::Invalid);
    f.sighting = Sighting {
        node: id("zz"),
        local_id: 99,
    };
    assert!(matches!(
        s.feedback(&tag("cup"), f, 1).unwrap(),
        Err(FeedbackError::UnknownEvent { .. })
    ));
    assert_eq!(latest(&s, "cup").unwrap(), l, "nothing was hidden");
}

#[test]
fn regression_a_merged_second_sighting_of_a_take_retires_nothing_more() {
    let db = TempDb::new("take-merge");
    let mut s = db.open();
    s.ingest(&[
        ev("a", 1, 100.0, &["cup"], None),
        ev("a", 2, 200.0, &["cup"], None),
        taken("a", 3, 300.0, &["cup"], None),
        taken("b", 1, 301.0, &["cup"], None),
    ])
    .unwrap();
    let core = s.core();
    let core = read_core(&core);
    assert_eq!(
        core.event(2).unwrap().retired_ns,
        Some(300 * S),
        "the newest placement is taken"
    );
    assert_eq!(
        core.event(1).unwrap().retired_ns,
        None,
        "the older one is not"
    );
    assert_eq!(
        core.event(3).unwrap().members.len(),
        2,
        "the two takes merged"
    );
}

#[test]
fn regression_a_take_with_two_tags_retires_one_object() {
    let db = TempDb::new("take-two-tags");
    let mut s = db.open();
    let mut t = taken("a", 9, 300.0, &["wallet", "purse"], None);
    t.event.tags[0].score = 0.9;
    t.event.tags[1].score = 0.4;
    s.ingest(&[
        ev("a", 1, 100.0, &["wallet"], None),
        ev("b", 1, 150.0, &["purse"], None),
        t,
    ])
    .unwrap();
    assert!(
        latest(&s, "wallet").is_err(),
        "the wallet (best score) was taken"
    );
    assert!(
        latest(&s, "purse").is_ok(),
        "the purse is still where it was"
    );
}

#[test]
fn regression_sightings_per_event_are_capped() {
    let db = TempDb::new("cap");
    let mut s = db.open();
    let batch: Vec<Incoming> = (0..40)
        .map(|n| ev(&format!("n{n}"), 1, 100.0, &["pen"], None))
        .collect();
    s.ingest(&batch).unwrap();
    let core = s.core();
    let core = read_core(&core);
    assert_eq!(
        core.event(1).unwrap().members.len(),
        homeseek_keyexprs::wire::MAX_SIGHTINGS_PER_EVENT
    );
    assert_eq!(core.event_count(), 2);
}

#[test]
fn regression_pair_feedback_reaches_both_events_nodes() {
    let db = TempDb::new("pair-forwards");
    let mut s = db.open();
    s.ingest(&[
        ev("a", 1, 100.0, &["cup"], None),
        ev("b", 1, 900.0, &["cup"], None),
    ])
    .unwrap();
    let newest = latest(&s, "cup").unwrap();
    let mut f = fb(&newest, Verdict::Different);
    f.other_sighting = Some(Sighting {
        node: id("a"),
        local_id: 1,
    });
    let out = s.feedback(&tag("cup"), f, 1).unwrap().unwrap();
    let nodes: Vec<&str> = out
        .resolved
        .forwards
        .iter()
        .map(|(n, _)| n.as_str())
        .collect();
    assert_eq!(nodes, vec!["a", "b"]);
}

#[test]
fn regression_unstamped_feedback_replayed_is_applied_once() {
    let db = TempDb::new("unstamped");
    let mut s = db.open();
    s.ingest(&[ev("a", 1, 100.0, &["cup"], None)]).unwrap();
    let l = latest(&s, "cup").unwrap();
    let mut f = fb(&l, Verdict::Valid);
    f.stamp_ns = None;
    let first = s.feedback(&tag("cup"), f.clone(), 10).unwrap().unwrap();
    assert!(!first.resolved.duplicate);
    assert_eq!(
        first.resolved.feedback.stamp_ns,
        Some(10),
        "stamped at reception for the nodes"
    );
    let again = s.feedback(&tag("cup"), f.clone(), 20).unwrap().unwrap();
    assert!(
        again.resolved.duplicate,
        "the same unstamped verdict is applied once"
    );
    drop(s);
    let mut s = db.open();
    assert_eq!(s.stats().unwrap().feedback, 1);
    assert!(
        s.feedback(&tag("cup"), f, 30)
            .unwrap()
            .unwrap()
            .resolved
            .duplicate
    );
}

fn arb_events() -> impl Strategy<Value = Vec<Incoming>> {
    proptest::collection::vec(
        (
            0..4u8,
            0..20u64,
            0..60u32,
            0..3u8,
            proptest::option::of((0..4u8, 0..4u8)),
            any::<bool>(),
        ),
        1..40,
    )
    .prop_map(|items| {
        items
            .into_iter()
            .map(|(node, lid, t, tg, pos, is_taken)| {
                let tags: &[&str] = match tg {
                    0 => &["book"],
                    1 => &["book", "cup"],
                    _ => &["cup"],
                };
                let pos = pos.map(|(x, y)| [f64::from(x) * 0.2, f64::from(y) * 0.2, 0.0]);
                let node = ["a", "b", "c", "d"][node as usize];
                if is_taken && t % 5 == 0 {
                    taken(node, lid, f64::from(t), tags, pos)
                } else {
                    ev(node, lid, f64::from(t), tags, pos)
                }
            })
            .collect()
    })
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(32))]

    /// Replaying a session twice is harmless, and a reopened store (which
    /// rebuilds from its log) answers as the live one did.
    #[test]
    fn replays_and_reopens_are_idempotent(events in arb_events()) {
        let db = TempDb::new("prop");
        let answers = |s: &Store| {
            let core = s.core();
            let core = read_core(&core);
            ["book", "cup"].iter().map(|t| {
                (core.latest(&tag(t), TimeWindow::default()).map(|g| g.location(&tag(t))),
                 core.history(&tag(t), TimeWindow::default(), 1000, true).map(|(h, _)| h.iter().map(|g| g.location(&tag(t))).collect::<Vec<_>>()))
            }).collect::<Vec<_>>()
        };
        let cache_agrees = |s: &Store| {
            let core = s.core();
            let core = read_core(&core);
            for t in core.tags() {
                let direct = core.answer(t, TimeWindow::default()).ok();
                let cached = core
                    .latest_encoded(t)
                    .expect("refreshed after every batch")
                    .map(|b| Location::decode(b, &DecodeCtx::trusting()).unwrap().msg);
                assert_eq!(cached, direct, "cached answer for {t}");
            }
        };
        let once = {
            let mut s = db.open();
            for e in &events { s.ingest(std::slice::from_ref(e)).unwrap(); cache_agrees(&s); }
            // Feedback changes answers too: reject the newest cup, confirm the newest book.
            for (t, v) in [("cup", Verdict::Invalid), ("book", Verdict::Valid)] {
                if let Ok(l) = latest(&s, t) {
                    s.feedback(&tag(t), fb(&l, v), 1).unwrap().unwrap();
                    cache_agrees(&s);
                }
            }
            let a = answers(&s);
            s.ingest(&events).unwrap();
            prop_assert_eq!(answers(&s), a.clone());
            a
        };
        let s = db.open();
        cache_agrees(&s);
        prop_assert_eq!(answers(&s), once);
        // Every sighting landed in exactly one event.
        let core = s.core();
        let core = read_core(&core);
        let mut uniq = std::collections::HashSet::new();
        for e in &events { uniq.insert((e.event.node.clone(), e.event.local_id)); }
        prop_assert_eq!(core.sighting_count(), uniq.len());
    }
}

/// Regression: a node sending many sightings of one tag within the
/// merge window made every new one scan all of them (quadratic ingest, reads
/// stalled meanwhile). The scan now goes nearest in time first and stops;
/// what merges is unchanged: another node's sighting joins the nearest
/// compatible event, ties to the oldest.
#[test]
fn a_node_flooding_one_tag_within_the_window_still_merges_the_nearest() {
    let db = TempDb::new("flood");
    let mut s = db.open();
    // 3000 sightings of the book from one node within 3 s: none merge.
    let flood: Vec<Incoming> = (0..3000)
        .map(|i| ev("a", i + 1, 100.0 + i as f64 * 0.001, &["book"], None))
        .collect();
    let r = s.ingest(&flood).unwrap();
    assert_eq!((r.created, r.merged), (3000, 0));
    // Node b at 101.2004 s lies between a's sightings at 101.200 s
    // (local_id 1201) and 101.201 s: it joins the nearer.
    let r = s.ingest(&[ev("b", 1, 101.2004, &["book"], None)]).unwrap();
    assert_eq!(r.merged, 1);
    let core = s.core();
    let core = read_core(&core);
    let (hist, _) = core
        .history(&tag("book"), TimeWindow::default(), 5000, true)
        .unwrap();
    let merged: Vec<_> = hist.iter().filter(|g| g.members.len() == 2).collect();
    assert_eq!(merged.len(), 1);
    let locals: Vec<u64> = merged[0].members.iter().map(|m| m.local_id).collect();
    assert!(locals.contains(&1201), "{locals:?}");
}

fn tag_edit(op: TagEditOp, t: &str, into: Option<&str>) -> TagEdit {
    TagEdit {
        op,
        tag: tag(t),
        into: into.map(tag),
    }
}

#[test]
fn forgetting_a_tag_leaves_the_other_tags_and_survives_reopen() {
    let db = TempDb::new("forget");
    let mut s = db.open();
    s.ingest(&[
        ev("a", 1, 100.0, &["book", "notebook"], None),
        ev("a", 2, 200.0, &["book"], None),
    ])
    .unwrap();
    assert_eq!(
        s.edit_tags(&tag_edit(TagEditOp::Forget, "book", None), 300 * S)
            .unwrap(),
        Ok(2)
    );
    let answers = |s: &Store| {
        assert_eq!(latest(s, "book").unwrap_err(), Miss::UnknownTag);
        let nb = latest(s, "notebook").unwrap();
        assert_eq!(nb.tags, vec![tag("notebook")]);
    };
    answers(&s);
    drop(s);
    answers(&db.open());
    // Forgetting is of what is stored: a later sighting is remembered.
    let mut s = db.open();
    s.ingest(&[ev("a", 3, 400.0, &["book"], None)]).unwrap();
    assert_eq!(latest(&s, "book").unwrap().stamp_ns, 400 * S);
    drop(s);
    let r = homeseek_store::check::check(&db.0).unwrap();
    assert_eq!((r.schema, r.tag_edits, r.sightings), (4, 1, 3));
}

#[test]
fn a_renamed_tag_keeps_its_verdicts_and_takes_later_sightings_of_the_old_name() {
    let db = TempDb::new("rename");
    let mut s = db.open();
    s.ingest(&[ev("a", 1, 100.0, &["keyring"], Some([1.0, 1.0, 0.5]))])
        .unwrap();
    let l = latest(&s, "keyring").unwrap();
    s.feedback(&tag("keyring"), fb(&l, Verdict::Valid), 150 * S)
        .unwrap()
        .unwrap();
    let edit = tag_edit(TagEditOp::Rename, "keyring", Some("keys"));
    assert_eq!(s.edit_tags(&edit, 200 * S).unwrap(), Ok(1));
    assert_eq!(latest(&s, "keyring").unwrap_err(), Miss::UnknownTag);
    let keys = latest(&s, "keys").unwrap();
    assert!(keys.confirmed, "the verdict moved with the name");
    assert_eq!(keys.tags, vec![tag("keys")]);
    // The node's recogniser still says keyring: stored as keys.
    s.ingest(&[ev("a", 2, 300.0, &["keyring"], Some([2.0, 1.0, 0.5]))])
        .unwrap();
    assert_eq!(latest(&s, "keys").unwrap().stamp_ns, 300 * S);
    // Feedback sent on the old name's key reaches the event, and the same
    // verdict sent again under either name is a repeat.
    let again = s
        .feedback(&tag("keyring"), fb(&keys, Verdict::Valid), 150 * S)
        .unwrap()
        .unwrap();
    assert!(again.resolved.duplicate);
    drop(s);
    let s = db.open();
    assert_eq!(latest(&s, "keys").unwrap().stamp_ns, 300 * S);
    assert!(!s.core().read().unwrap().tags().contains(&&tag("keyring")));
}

#[test]
fn merging_two_tags_answers_the_newest_of_both_and_edits_are_checked() {
    let db = TempDb::new("merge");
    let mut s = db.open();
    s.ingest(&[
        ev("a", 1, 100.0, &["mug"], None),
        ev("b", 1, 200.0, &["cup"], None),
        ev("a", 2, 300.0, &["mug"], None),
    ])
    .unwrap();
    let refused = |s: &mut Store, e: TagEdit| s.edit_tags(&e, 400 * S).unwrap().unwrap_err();
    assert_eq!(
        refused(&mut s, tag_edit(TagEditOp::Rename, "mug", Some("cup"))),
        TagEditError::IntoKnown(tag("cup"))
    );
    assert_eq!(
        refused(&mut s, tag_edit(TagEditOp::Merge, "mug", Some("beaker"))),
        TagEditError::IntoUnknown(tag("beaker"))
    );
    assert!(matches!(
        refused(&mut s, tag_edit(TagEditOp::Forget, "vase", None)),
        TagEditError::UnknownTag(..)
    ));
    let edit = tag_edit(TagEditOp::Merge, "mug", Some("cup"));
    assert_eq!(s.edit_tags(&edit, 400 * S).unwrap(), Ok(2));
    assert_eq!(latest(&s, "cup").unwrap().stamp_ns, 300 * S);
    let core = s.core();
    let core = read_core(&core);
    let (h, _) = core
        .history(&tag("cup"), TimeWindow::default(), 10, false)
        .unwrap();
    assert_eq!(h.len(), 3);
    drop(core);
    drop(s);
    // Refused edits were not logged; the merge was.
    assert_eq!(homeseek_store::check::check(&db.0).unwrap().tag_edits, 1);
}

fn cloud(node: &str, local_id: u64, tags: &[&str]) -> CloudSighting {
    CloudSighting {
        node: id(node),
        local_id,
        worker: id("w1"),
        tags: tags
            .iter()
            .map(|t| TagScore {
                tag: tag(t),
                score: 30.0,
            })
            .collect(),
        stamp_ns: 150 * S,
    }
}

#[test]
fn the_clouds_tag_survives_the_intersection_and_a_reopen() {
    let db = TempDb::new("cloud");
    let mut s = db.open();
    // Two nodes see one thing: one takes it for a book, the other knows
    // it not. Their intersection is `unknown`: nothing answers for `keys`.
    s.ingest(&[
        ev("a", 1, 100.0, &["unknown"], Some([1.0, 1.0, 1.0])),
        ev("b", 9, 102.0, &["book", "unknown"], Some([1.1, 1.0, 1.0])),
    ])
    .unwrap();
    assert_eq!(latest(&s, "keys").unwrap_err(), Miss::UnknownTag);
    let before = latest(&s, "unknown").unwrap();
    assert_eq!(before.sightings.len(), 2);
    // The cloud names node a's crop.
    let applied = s.cloud(&cloud("a", 1, &["keys"]), 160 * S).unwrap();
    assert_eq!(applied, CloudApplied::Amended(before.event_id));
    let answers = |s: &Store| {
        let k = latest(s, "keys").unwrap();
        assert_eq!(k.event_id, before.event_id);
        assert_eq!(k.tags, vec![tag("keys"), tag("unknown")]);
        assert_eq!(k.source, Source::Cloud, "keys is the cloud's word alone");
        assert_eq!(k.sightings.len(), 2);
        // What the nodes agreed on is still the nodes' word.
        assert_eq!(latest(s, "unknown").unwrap().source, Source::Tracking);
    };
    answers(&s);
    // A later sighting of another node carrying the cloud's tag merges in,
    // and the tag stays although that node knows nothing of `unknown`.
    s.ingest(&[ev("c", 4, 103.0, &["keys"], Some([1.0, 1.1, 1.0]))])
        .unwrap();
    let k = latest(&s, "keys").unwrap();
    assert_eq!((k.event_id, k.sightings.len()), (before.event_id, 3));
    assert_eq!(k.tags, vec![tag("keys")]);
    assert_eq!(k.source, Source::Cloud, "node a never recognised it");
    drop(s);
    let s = db.open();
    let k = latest(&s, "keys").unwrap();
    assert_eq!((k.event_id, k.sightings.len()), (before.event_id, 3));
    assert_eq!(k.tags, vec![tag("keys")]);
    drop(s);
    let r = homeseek_store::check::check(&db.0).unwrap();
    assert!(r.clean(), "{:?}", r.problems);
    assert_eq!((r.cloud_answers, r.sightings), (1, 3));
}

#[test]
fn a_repeated_or_unknown_cloud_answer_changes_and_logs_nothing() {
    let db = TempDb::new("cloud-repeat");
    let mut s = db.open();
    s.ingest(&[ev("a", 1, 100.0, &["unknown"], None)]).unwrap();
    let id = latest(&s, "unknown").unwrap().event_id;
    let c = cloud("a", 1, &["keys"]);
    assert_eq!(s.cloud(&c, 160 * S).unwrap(), CloudApplied::Amended(id));
    assert_eq!(s.cloud(&c, 161 * S).unwrap(), CloudApplied::Unchanged(id));
    assert_eq!(
        s.cloud(&cloud("a", 2, &["keys"]), 162 * S).unwrap(),
        CloudApplied::UnknownSighting
    );
    assert_eq!(
        s.cloud(&cloud("z", 1, &["keys"]), 162 * S).unwrap(),
        CloudApplied::UnknownSighting
    );
    // A second tag from the cloud for the same crop is news.
    assert_eq!(
        s.cloud(&cloud("a", 1, &["keys", "keyring"]), 163 * S)
            .unwrap(),
        CloudApplied::Amended(id)
    );
    assert_eq!(latest(&s, "keyring").unwrap().event_id, id);
    drop(s);
    let r = homeseek_store::check::check(&db.0).unwrap();
    assert_eq!(
        r.cloud_answers, 2,
        "only the answers that changed something"
    );
    assert!(r.notes.is_empty(), "{:?}", r.notes);
}

#[test]
fn a_tag_edit_renames_and_forgets_the_clouds_tags_too() {
    let db = TempDb::new("cloud-edit");
    let mut s = db.open();
    s.ingest(&[
        ev("a", 1, 100.0, &["unknown"], None),
        ev("a", 2, 300.0, &["unknown"], None),
    ])
    .unwrap();
    s.cloud(&cloud("a", 1, &["keyring"]), 160 * S).unwrap();
    s.cloud(&cloud("a", 2, &["phone"]), 360 * S).unwrap();
    let edit = tag_edit(TagEditOp::Rename, "keyring", Some("keys"));
    assert_eq!(s.edit_tags(&edit, 400 * S).unwrap(), Ok(1));
    assert_eq!(latest(&s, "keyring").unwrap_err(), Miss::UnknownTag);
    assert_eq!(latest(&s, "keys").unwrap().source, Source::Cloud);
    // The cloud's later answers under the old name land under the new one.
    s.cloud(&cloud("a", 2, &["keyring"]), 410 * S).unwrap();
    assert_eq!(latest(&s, "keys").unwrap().stamp_ns, 300 * S);
    let forget = tag_edit(TagEditOp::Forget, "phone", None);
    assert_eq!(s.edit_tags(&forget, 420 * S).unwrap(), Ok(1));
    drop(s);
    let s = db.open();
    assert_eq!(latest(&s, "phone").unwrap_err(), Miss::UnknownTag);
    assert_eq!(latest(&s, "keys").unwrap().stamp_ns, 300 * S);
    assert_eq!(latest(&s, "unknown").unwrap().tags.len(), 2);
}
