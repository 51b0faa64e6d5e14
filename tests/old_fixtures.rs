//! Data written by an older binary still reads the same: a store and an MCAP
//! recording that the demo wrote before the wire codec moved to serde
//! (`tests/fixtures/before-restructure/`, with the answers that binary gave).
//! The store must open and answer exactly as before; the recording must replay
//! into a fresh store to the same answers (compared without the store-local
//! receive times and event ids, which a replay assigns anew).
//!
//! `HOMESEEK_BLESS=1 cargo test --test old_fixtures` rewrites the expected
//! answers; only do that with the binary that wrote the fixtures.

mod support;

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use serde_json::Value;
use support::*;

/// The tags the demo session touched.
const TAGS: [&str; 4] = ["book", "keyring", "tv_remote", "screwdriver"];

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/fixtures/before-restructure")
        .join(name)
}

fn get_json(gw: &GatewayProc, args: &[&str]) -> Value {
    let mut flags = gw.cli_flags();
    flags.push("get".into());
    flags.extend(args.iter().map(|s| s.to_string()));
    flags.push("--json".into());
    let a: Vec<&str> = flags.iter().map(String::as_str).collect();
    let o = run(&a, None);
    let text = stdout(&o);
    // An unknown or taken-away tag exits 3 and still prints its JSON answer.
    assert!(
        o.status.code() == Some(0) || o.status.code() == Some(3),
        "get {args:?}: {:?}\n{text}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    serde_json::from_str(&text).unwrap_or_else(|e| panic!("get {args:?}: {e}: {text}"))
}

/// Every answer a user can get about the session's tags.
fn answers(gw: &GatewayProc) -> Value {
    let mut out = serde_json::Map::new();
    out.insert("*".into(), get_json(gw, &["*"]));
    for t in TAGS {
        out.insert(format!("{t} latest"), get_json(gw, &[t]));
        out.insert(
            format!("{t} history"),
            get_json(gw, &[t, "--history", "--include-invalid"]),
        );
    }
    Value::Object(out)
}

/// Drops what a replay assigns anew: receive times and store event ids.
fn without_store_local(v: &Value) -> Value {
    match v {
        Value::Object(m) => Value::Object(
            m.iter()
                .filter(|(k, _)| !matches!(k.as_str(), "received_ns" | "event_id"))
                .map(|(k, v)| (k.clone(), without_store_local(v)))
                .collect(),
        ),
        Value::Array(a) => Value::Array(a.iter().map(without_store_local).collect()),
        other => other.clone(),
    }
}

/// The data of an answer: without the sentences for people (`reason`) and
/// the dates said from its stamps (`*_utc`), which may be worded anew.
fn data(v: &Value) -> Value {
    match v {
        Value::Object(m) => Value::Object(
            m.iter()
                .filter(|(k, _)| k.as_str() != "reason" && !k.ends_with("_utc"))
                .map(|(k, v)| (k.clone(), data(v)))
                .collect(),
        ),
        Value::Array(a) => Value::Array(a.iter().map(data).collect()),
        other => other.clone(),
    }
}

fn expect(name: &str, got: &Value) {
    let path = fixture(name);
    if std::env::var_os("HOMESEEK_BLESS").is_some() {
        std::fs::write(&path, serde_json::to_string_pretty(got).unwrap() + "\n").unwrap();
        return;
    }
    let want: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert_eq!(
        data(&want),
        data(got),
        "answers differ from {}:\n{}",
        path.display(),
        serde_json::to_string_pretty(got).unwrap()
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn a_store_written_before_the_restructure_opens_and_answers_as_before() {
    let dir = TempDir::new("old-store");
    let db = dir.path("store.db");
    std::fs::copy(fixture("store.db"), &db).unwrap();
    let gw = GatewayProc::start(&dir, "home", free_port(), &db);
    wait_for_gateway(&gw).await;
    expect("store-answers.json", &answers(&gw));
}

#[tokio::test(flavor = "multi_thread")]
async fn a_recording_made_before_the_restructure_replays_to_the_same_answers() {
    let dir = TempDir::new("old-recording");
    let gw = GatewayProc::start(&dir, "home", free_port(), &dir.path("fresh.db"));
    wait_for_gateway(&gw).await;
    let mut flags = gw.cli_flags();
    let rec = fixture("session.mcap");
    flags.extend([
        "replay".into(),
        rec.display().to_string(),
        "--speed".into(),
        "0".into(),
    ]);
    let a: Vec<&str> = flags.iter().map(String::as_str).collect();
    let o = run(&a, None);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The replay's puts are ingested in the gateway's own time: wait until
    // the answers stop changing against the recorded ones, bounded.
    let want_path = fixture("replay-answers.json");
    let until = Instant::now() + Duration::from_secs(60);
    let got = loop {
        let got = without_store_local(&answers(&gw));
        if std::env::var_os("HOMESEEK_BLESS").is_some() {
            // Settle: the same answers twice in a row.
            let again = without_store_local(&answers(&gw));
            if again == got {
                break got;
            }
        } else {
            let want: Value =
                serde_json::from_str(&std::fs::read_to_string(&want_path).unwrap()).unwrap();
            if data(&got) == data(&want) || Instant::now() > until {
                break got;
            }
        }
        assert!(Instant::now() < until, "replay answers never settled");
    };
    expect("replay-answers.json", &got);
}

async fn wait_for_gateway(gw: &GatewayProc) {
    let s = session(&[gw.port]).await;
    wait_for_role(&s, &gw.home, "gateway", Duration::from_secs(30)).await;
}
