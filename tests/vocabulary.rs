//! The names people type: a real gateway holds sightings under their tags,
//! and `get`, `find` and `things` answer what a person types ("Book",
//! "tv remote", "keys"), older names still answer, and a slip gets the
//! nearest name.

mod support;

use std::time::Duration;

use homeseek_keyexprs::EventKind;
use support::*;

fn cli(gw: &GatewayProc, args: &[&str]) -> std::process::Output {
    let flags = gw.cli_flags();
    let mut all: Vec<&str> = flags.iter().map(String::as_str).collect();
    all.extend(args);
    run(&all, None)
}

#[tokio::test(flavor = "multi_thread")]
async fn what_people_type_finds_what_the_store_holds() {
    let dir = TempDir::new("vocabulary");
    let gw = GatewayProc::start(&dir, "vh", free_port(), &dir.path("store.db"));
    let s = session(&[gw.port]).await;
    wait_for_role(&s, "vh", "gateway", Duration::from_secs(30)).await;
    let t0 = now() - 600_000_000_000;
    // `mug` is an older name of the cup: sightings stored under it answer.
    for (i, t) in ["book", "keyring", "tv_remote", "mug"].iter().enumerate() {
        let e = sighting(
            "cam-a",
            i as u64 + 1,
            t0 + i as u64,
            EventKind::Placed,
            &[t],
            Some([1.0, 1.0, 0.75]),
        );
        put(&s, "vh", &e).await;
    }
    wait_stats(&s, "vh", "4 sightings", |st| st.events == 4).await;

    for (typed, answer) in [
        ("Book", "book: "),
        ("tv remote", "tv_remote: "),
        ("the Remote", "tv_remote: "),
        ("keys", "keyring: "),
        ("cup", "mug: "),
    ] {
        let o = cli(&gw, &["get", typed]);
        let text = stdout(&o);
        assert!(
            o.status.success(),
            "get {typed}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(text.starts_with(answer), "get {typed}: {text}");
    }

    // Regression: a word spelt right was "corrected" to itself.
    let o = cli(&gw, &["get", "phone"]);
    assert_eq!(o.status.code(), Some(3));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!err.contains("did you mean"), "{err}");
    let o = cli(&gw, &["get", "bok"]);
    assert_eq!(o.status.code(), Some(3));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("did you mean book?"), "{err}");
    let o = cli(&gw, &["get", "bo?k"]);
    assert_eq!(o.status.code(), Some(1));
    assert!(
        String::from_utf8_lossy(&o.stderr)
            .contains("`bo?k` is not something homeseek can look for; did you mean book?"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );

    let o = run(
        &[
            "--home",
            "vh",
            "--connect",
            &endpoint(gw.port),
            "--no-multicast",
            "find",
            "keys",
            "--answers",
            "q",
            "--out-dir",
            dir.path("crops").to_str().unwrap(),
        ],
        None,
    );
    assert!(
        stdout(&o).contains("Are these your keys? [y]es / [n]o / [q]uit"),
        "{}",
        stdout(&o)
    );

    let o = cli(&gw, &["things"]);
    let text = stdout(&o);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let line = |tag: &str| {
        text.lines()
            .find(|l| {
                l.split_whitespace().nth(1) == Some(tag) || l.split_whitespace().next() == Some(tag)
            })
            .unwrap_or_else(|| panic!("no {tag} in:\n{text}"))
            .to_owned()
    };
    assert!(
        line("keyring").starts_with("keys ") && line("keyring").contains(" yes "),
        "{text}"
    );
    assert!(
        line("cup").contains(" yes "),
        "the cup is stored as mug: {text}"
    );
    assert!(line("screwdriver").contains(" - "), "{text}");
}
