//! Backup while the store is being written, and restore only when nobody
//! holds it, keeping what it replaces.

use homeseek_store::backup::{backup, restore};
use homeseek_store::*;

mod common;

use common::*;

#[test]
fn a_backup_taken_while_the_store_is_open_is_consistent_and_restores() {
    let d = Dir::new("backup");
    let db = d.path("store.db");
    let mut s = open(&db);
    s.ingest(&[
        ev("a", 1, 100.0, &["book"], None),
        ev("a", 2, 200.0, &["cup"], None),
    ])
    .unwrap();
    let copy = backup(&db, &d.path("copy.db")).unwrap();
    assert!(copy.report.clean(), "{:?}", copy.report.problems);
    assert_eq!(copy.report.sightings, 2);
    // A backup never overwrites.
    let again = backup(&db, &d.path("copy.db")).unwrap_err();
    assert!(again.to_string().contains("already exists"), "{again}");
    // Written after the backup: not in it.
    s.ingest(&[ev("a", 3, 300.0, &["book"], None)]).unwrap();
    // The store is held: restore is refused and nothing changes.
    let held = restore(&d.path("copy.db"), &db, "20261220T000000Z").unwrap_err();
    assert!(matches!(held, StoreError::Locked { .. }), "{held}");
    assert_eq!(latest(&s, "book").unwrap().stamp_ns, 300 * S);
    drop(s);
    let put = restore(&d.path("copy.db"), &db, "20261220T000000Z").unwrap();
    let kept = put.kept.expect("the replaced store is kept");
    assert!(kept.exists());
    let s = open(&db);
    assert_eq!(latest(&s, "book").unwrap().stamp_ns, 100 * S);
    assert_eq!(s.stats().unwrap().events, 2);
    drop(s);
    // The store it replaced is whole where it was kept.
    let s = open(&kept);
    assert_eq!(latest(&s, "book").unwrap().stamp_ns, 300 * S);
}

#[test]
fn a_file_that_is_not_a_good_store_is_neither_backed_up_nor_restored() {
    let d = Dir::new("backup-bad");
    std::fs::write(d.path("junk.db"), b"not a database at all, only text").unwrap();
    assert!(backup(&d.path("junk.db"), &d.path("copy.db")).is_err());
    assert!(!d.path("copy.db").exists());
    let db = d.path("store.db");
    drop(open(&db));
    assert!(restore(&d.path("junk.db"), &db, "x").is_err());
    assert!(!d.path("store.db.before-restore-x").exists());
}
