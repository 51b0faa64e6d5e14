//! End to end: a real `homeseek gateway` process on loopback, driven from
//! this test process (events in, locations out, feedback, faults).

mod support;

use std::time::Duration;

use homeseek_keyexprs::keys::{
    edge_role, EdgeEventKey, EdgeFeedbackKey, NodeAliveKey, ObjectFeedbackKey, ObjectHistoryKey,
    ObjectKey, ObjectsAll,
};
use homeseek_keyexprs::*;
use homeseek_zenoh::{publish, query, query_one, QueryError};
use support::*;

fn event(
    node: &str,
    local_id: u64,
    stamp_ns: u64,
    tags: &[&str],
    pos: Option<[f64; 3]>,
) -> ObjectEvent {
    sighting(node, local_id, stamp_ns, EventKind::Placed, tags, pos)
}

const T: Duration = Duration::from_secs(5);

/// What a node does with a forward it has applied: acknowledges it, so the
/// store stops sending it.
async fn ack_forward(s: &zenoh::Session, home: &str, node: &str, fwd: &EdgeFeedback) {
    let ack = EdgeFeedbackAck {
        node: id(node),
        forward_id: fwd.forward_id.expect("the store numbers its forwards"),
        stamp_ns: now(),
    };
    publish(
        s,
        &homeseek_keyexprs::keys::EdgeFeedbackAckKey::new(id(home), id(node)).to_string(),
        &ack,
    )
    .await
    .unwrap();
}

fn remote(r: Result<Location, QueryError>) -> ErrorReply {
    match r {
        Err(QueryError::Remote(e)) => e,
        other => panic!("expected an error reply, got {other:?}"),
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn events_merge_and_answer_gets() {
    let dir = TempDir::new("merge");
    let gw = GatewayProc::start(&dir, "h1", free_port(), &dir.path("store.db"));
    let s = session(&[gw.port]).await;
    wait_for_role(&s, "h1", "gateway", Duration::from_secs(30)).await;
    let t0 = now() - 3_600_000_000_000;
    put(
        &s,
        "h1",
        &event("cam-a", 1, t0, &["book", "cup"], Some([1.0, 2.0, 1.5])),
    )
    .await;
    put(
        &s,
        "h1",
        &event(
            "cam-b",
            1,
            t0 + 2_000_000_000,
            &["book"],
            Some([1.1, 2.0, 1.5]),
        ),
    )
    .await;
    put(
        &s,
        "h1",
        &event("cam-a", 2, t0 + 600_000_000_000, &["keys"], None),
    )
    .await;
    wait_stats(&s, "h1", "3 sightings", |st| st.events == 3).await;

    let book = latest(&s, "h1", "book").await.unwrap();
    assert_eq!(book.sightings.len(), 2);
    assert_eq!(book.tags, vec![tag("book")]);
    assert_eq!(book.stamp_ns, t0 + 1_000_000_000);
    assert!(
        book.received_ns > 0,
        "the store keeps its HLC reception time"
    );
    assert!((book.position_m.unwrap()[0] - 1.05).abs() < 1e-9);

    // objects/*: one reply per known tag, each on its own key.
    let all = query::<Location>(&s, &ObjectsAll::new(id("h1")).to_string(), None, T)
        .await
        .unwrap();
    let mut keys: Vec<String> = all.into_iter().map(|r| r.unwrap().0).collect();
    keys.sort();
    assert_eq!(
        keys,
        vec!["homeseek/h1/objects/book", "homeseek/h1/objects/keys"]
    );
    let all2 = query::<Location>(&s, "homeseek/h1/objects/**", None, T)
        .await
        .unwrap();
    assert_eq!(all2.len(), 2, "** gives latest locations, never history");

    // Time frame.
    let sel = format!("{}?before={}", ObjectKey::new(id("h1"), tag("book")), t0);
    assert_eq!(
        remote(query_one(&s, &sel, None, T).await).error,
        "no_location"
    );

    // History, and its parameters.
    let h: History = query_one(
        &s,
        &format!("{}?limit=5", ObjectHistoryKey::new(id("h1"), tag("book"))),
        None,
        T,
    )
    .await
    .unwrap();
    assert_eq!(h.events.len(), 1);
    assert!(!h.more);
    let e = remote(
        query_one(
            &s,
            &format!("{}?limit=0", ObjectHistoryKey::new(id("h1"), tag("book"))),
            None,
            T,
        )
        .await,
    );
    assert_eq!(
        (e.error.as_str(), e.param.as_deref()),
        ("bad_parameter", Some("limit"))
    );
    let e = remote(
        query_one(
            &s,
            &format!("{}?after=soon", ObjectKey::new(id("h1"), tag("book"))),
            None,
            T,
        )
        .await,
    );
    assert_eq!(e.param.as_deref(), Some("after"));
    assert_eq!(
        remote(latest(&s, "h1", "wallet").await).error,
        "unknown_tag"
    );

    // The CLI reads the same thing, as text and as JSON.
    let flags = gw.cli_flags();
    let mut args: Vec<&str> = flags.iter().map(String::as_str).collect();
    args.extend(["get", "book", "--json"]);
    let o = run(&args, None);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let j: serde_json::Value = serde_json::from_str(&stdout(&o)).unwrap();
    assert_eq!(j["tag"], "book");
    assert_eq!(j["sightings"].as_array().unwrap().len(), 2);
    // Ids and stamps stay, with the stamps also as dates.
    assert!(j["event_id"].is_u64() && j["stamp_ns"].is_u64(), "{j}");
    let utc = j["stamp_utc"].as_str().unwrap();
    assert!(utc.starts_with("20") && utc.ends_with(" UTC"), "{j}");
    let mut args: Vec<&str> = flags.iter().map(String::as_str).collect();
    args.extend(["get", "book"]);
    let text = stdout(&run(&args, None));
    assert!(
        text.contains("seen by cam-a and cam-b") && text.contains(" ago (") && !text.contains('#'),
        "{text}"
    );
    let mut args: Vec<&str> = flags.iter().map(String::as_str).collect();
    args.extend(["get", "wallet"]);
    let o = run(&args, None);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("unknown_tag"));
    let mut args: Vec<&str> = flags.iter().map(String::as_str).collect();
    args.extend(["nodes"]);
    assert!(stdout(&run(&args, None)).contains("gateway"));
}

#[tokio::test(flavor = "multi_thread")]
async fn feedback_hides_forwards_and_waits_for_offline_nodes() {
    let dir = TempDir::new("feedback");
    let gw = GatewayProc::start(&dir, "h2", free_port(), &dir.path("store.db"));
    let s = session(&[gw.port]).await;
    wait_for_role(&s, "h2", "gateway", Duration::from_secs(30)).await;

    // cam-a is online: feedback subscriber first, then its token.
    let (tx, rx) = std::sync::mpsc::channel::<EdgeFeedback>();
    let tx = std::sync::Mutex::new(tx);
    let _sub = homeseek_zenoh::subscribe::<EdgeFeedback, _>(
        &s,
        &EdgeFeedbackKey::new(id("h2"), id("cam-a")).to_string(),
        std::sync::Arc::new(SystemClock),
        move |r| {
            if let homeseek_zenoh::Received::Msg { msg, .. } = r {
                let _ = tx.lock().unwrap().send(msg);
            }
        },
    )
    .await
    .unwrap();
    let _token = homeseek_zenoh::declare_alive(
        &s,
        &NodeAliveKey::new(id("h2"), edge_role(), id("cam-a")).to_string(),
    )
    .await
    .unwrap();

    let t0 = now() - 7_200_000_000_000;
    put(&s, "h2", &event("cam-a", 1, t0, &["keys"], None)).await;
    put(
        &s,
        "h2",
        &event("cam-b", 7, t0 + 3_600_000_000_000, &["keys"], None),
    )
    .await;
    put(
        &s,
        "h2",
        &event(
            "cam-a",
            2,
            t0 + 3_600_000_000_000 + 1_000_000_000,
            &["keys"],
            None,
        ),
    )
    .await;
    wait_stats(&s, "h2", "3 sightings", |st| st.events == 3).await;
    let newest = latest(&s, "h2", "keys").await.unwrap();
    assert_eq!(newest.sightings.len(), 2);

    let fb = verdict_on(&newest, Verdict::Invalid);
    let key = ObjectFeedbackKey::new(id("h2"), tag("keys")).to_string();
    let ack: FeedbackAck = query_one(&s, &key, Some(fb.encode()), T).await.unwrap();
    assert_eq!(ack.event_id, newest.event_id);
    assert!(!ack.duplicate);
    // Acknowledged means applied: the next older answers now.
    let older = latest(&s, "h2", "keys").await.unwrap();
    assert_eq!(
        older.sightings,
        vec![Sighting {
            node: id("cam-a"),
            local_id: 1
        }]
    );

    let fwd = rx
        .recv_timeout(Duration::from_secs(10))
        .expect("cam-a got the feedback");
    assert_eq!(fwd.verdict, Verdict::Invalid);
    assert_eq!(fwd.local_ids, vec![2]);
    assert_eq!(fwd.event_id, newest.event_id);
    ack_forward(&s, "h2", "cam-a", &fwd).await;
    assert_eq!(
        wait_stats(&s, "h2", "one pending", |st| st.pending_feedback == 1)
            .await
            .pending_feedback,
        1
    );

    // cam-b comes online later: its subscriber, then its token, then delivery.
    let (tx_b, rx_b) = std::sync::mpsc::channel::<EdgeFeedback>();
    let tx_b = std::sync::Mutex::new(tx_b);
    let _sub_b = homeseek_zenoh::subscribe::<EdgeFeedback, _>(
        &s,
        &EdgeFeedbackKey::new(id("h2"), id("cam-b")).to_string(),
        std::sync::Arc::new(SystemClock),
        move |r| {
            if let homeseek_zenoh::Received::Msg { msg, .. } = r {
                let _ = tx_b.lock().unwrap().send(msg);
            }
        },
    )
    .await
    .unwrap();
    let _token_b = homeseek_zenoh::declare_alive(
        &s,
        &NodeAliveKey::new(id("h2"), edge_role(), id("cam-b")).to_string(),
    )
    .await
    .unwrap();
    let fwd_b = rx_b
        .recv_timeout(Duration::from_secs(10))
        .expect("cam-b got the held feedback");
    assert_eq!(fwd_b.local_ids, vec![7]);
    ack_forward(&s, "h2", "cam-b", &fwd_b).await;
    wait_stats(&s, "h2", "nothing pending", |st| st.pending_feedback == 0).await;

    // Feedback as a put works too, and bad feedback gets are refused with reasons.
    let mut valid = fb.clone();
    valid.verdict = Verdict::Valid;
    valid.event_id = older.event_id;
    valid.sighting = older.sightings[0].clone();
    publish(&s, &key, &valid).await.unwrap();
    wait_stats(&s, "h2", "2 feedback", |st| st.feedback == 2).await;
    assert!(latest(&s, "h2", "keys").await.unwrap().confirmed);
    let mut unknown = fb.clone();
    unknown.sighting.local_id = 999;
    unknown.event_id = 999;
    let e = match query_one::<FeedbackAck>(&s, &key, Some(unknown.encode()), T).await {
        Err(QueryError::Remote(e)) => e,
        other => panic!("{other:?}"),
    };
    assert_eq!(e.error, "unknown_event");
    let e = match query_one::<FeedbackAck>(&s, &key, Some(vec![0xff, 0x13]), T).await {
        Err(QueryError::Remote(e)) => e,
        other => panic!("{other:?}"),
    };
    assert_eq!(e.error, "bad_payload");
    let e = match query_one::<FeedbackAck>(&s, &key, None, T).await {
        Err(QueryError::Remote(e)) => e,
        other => panic!("{other:?}"),
    };
    assert_eq!(e.error, "bad_payload");

    // homeseek find, scripted: the valid one is shown and confirmed.
    let flags = gw.cli_flags();
    let out_dir = dir.path("find");
    let mut args: Vec<&str> = flags.iter().map(String::as_str).collect();
    args.extend(["find", "keys", "--out-dir", out_dir.to_str().unwrap()]);
    let o = run(&args, Some("y\n"));
    let text = stdout(&o);
    assert!(
        o.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        text.contains("Candidate: keys") && text.contains("Confirmed"),
        "{text}"
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn find_walks_back_through_candidates() {
    let dir = TempDir::new("find");
    let gw = GatewayProc::start(&dir, "h5", free_port(), &dir.path("store.db"));
    let s = session(&[gw.port]).await;
    wait_for_role(&s, "h5", "gateway", Duration::from_secs(30)).await;
    let t0 = now() - 7_200_000_000_000;
    for i in 0..3u64 {
        put(
            &s,
            "h5",
            &event(
                "cam-a",
                i + 1,
                t0 + i * 600_000_000_000,
                &["phone"],
                Some([i as f64, 0.0, 0.8]),
            ),
        )
        .await;
    }
    wait_stats(&s, "h5", "3 sightings", |st| st.events == 3).await;
    let flags = gw.cli_flags();
    let mut args: Vec<&str> = flags.iter().map(String::as_str).collect();
    args.extend([
        "find",
        "phone",
        "--answers",
        "nny",
        "--out-dir",
        dir.0.to_str().unwrap(),
    ]);
    let o = run(&args, None);
    let text = stdout(&o);
    assert!(
        o.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(text.matches("Candidate:").count(), 3, "{text}");
    assert_eq!(text.matches("Marked event").count(), 2, "{text}");
    assert!(
        text.contains("at (0.00, 0.00, 0.80) m"),
        "the oldest is confirmed last: {text}"
    );
    let l = latest(&s, "h5", "phone").await.unwrap();
    assert!(l.confirmed);
    assert_eq!(l.position_m, Some([0.0, 0.0, 0.8]));
    // Rejecting everything ends with a clear message and a failure status.
    let mut args: Vec<&str> = flags.iter().map(String::as_str).collect();
    args.extend([
        "find",
        "phone",
        "--answers",
        "n",
        "--out-dir",
        dir.0.to_str().unwrap(),
    ]);
    let o = run(&args, None);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("no (more) candidates"));
}

#[tokio::test(flavor = "multi_thread")]
async fn garbage_on_every_key_leaves_the_store_answering() {
    let dir = TempDir::new("garbage");
    let gw = GatewayProc::start(&dir, "h3", free_port(), &dir.path("store.db"));
    let s = session(&[gw.port]).await;
    wait_for_role(&s, "h3", "gateway", Duration::from_secs(30)).await;
    let t0 = now() - 1_000_000_000_000;
    put(
        &s,
        "h3",
        &event("cam-a", 1, t0, &["cup"], Some([1.0, 1.0, 1.0])),
    )
    .await;
    wait_stats(&s, "h3", "1 sighting", |st| st.events == 1).await;
    let before = latest(&s, "h3", "cup").await.unwrap();

    let raw = |key: &str, bytes: Vec<u8>| {
        let s = s.clone();
        let key = key.to_owned();
        async move {
            s.put(key, bytes)
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .await
                .unwrap()
        }
    };
    let ev_key = "homeseek/h3/edge/cam-a/event";
    let mut bad = Vec::new();
    bad.push((vec![0xde, 0xad, 0xbe, 0xef], "cbor"));
    bad.push((b"{\"v\":1}".to_vec(), "cbor"));
    let mut e = event("cam-a", 2, t0, &["cup"], None);
    let mut wrong_v = e.encode();
    // The first field is v = 1 (0x61 'v' 0x01): make it 9.
    let p = wrong_v.windows(2).position(|w| w == [0x61, b'v']).unwrap();
    wrong_v[p + 2] = 0x09;
    bad.push((wrong_v, "version"));
    e.position_m = Some([f64::NAN, 0.0, 0.0]);
    bad.push((e.encode(), "non_finite"));
    e.position_m = Some([f64::INFINITY, 0.0, 0.0]);
    bad.push((e.encode(), "non_finite"));
    e.position_m = None;
    e.stamp_ns = now() + 3_600_000_000_000;
    bad.push((e.encode(), "future_stamp"));
    e.stamp_ns = t0;
    e.tags.clear();
    bad.push((e.encode(), "empty_tags"));
    bad.push((vec![0u8; 70_000], "oversize"));
    let other_node = event("cam-z", 3, t0, &["cup"], None);
    for (bytes, _) in &bad {
        raw(ev_key, bytes.clone()).await;
    }
    // A payload naming another node than its key.
    raw(ev_key, other_node.encode()).await;
    // Garbage feedback puts and a malformed key.
    raw("homeseek/h3/objects/cup/feedback", vec![0x01, 0x02]).await;
    raw("homeseek/h3/edge/cam-a/event", vec![]).await;
    // Garbage queries.
    for sel in [
        "homeseek/h3/objects/Cup",
        "homeseek/h3/objects/cup/nonsense",
        "homeseek/h3/objects/cup?limit=3",
        "homeseek/h3/objects/cup/history?limit=99999",
        "homeseek/h3/objects/cup/history?include_invalid=perhaps",
        "homeseek/h3/objects/cup?after=5;after=6",
        "homeseek/h3/objects/*/history",
        "homeseek/h3/objects/*/feedback",
    ] {
        let r = homeseek_zenoh::query_raw(&s, sel, Some(vec![0xff]), T)
            .await
            .unwrap();
        assert!(
            r.iter().all(|r| matches!(r, Err(QueryError::Remote(_)))),
            "{sel}: {r:?}"
        );
    }
    let st = wait_stats(&s, "h3", "every bad input counted", |st| {
        st.rejected.values().sum::<u64>() >= bad.len() as u64 + 4
    })
    .await;
    for (_, reason) in &bad {
        assert!(st.rejected[*reason] >= 1, "{reason}: {st:?}");
    }
    assert_eq!(st.rejected["node_mismatch"], 1);
    assert_eq!(st.events, 1, "nothing bad was stored");
    assert_eq!(
        latest(&s, "h3", "cup").await.unwrap(),
        before,
        "still answering, unchanged"
    );
    // Unknown fields are accepted and counted.
    let mut extra = homeseek_keyexprs::ObjectEvent::encode(&event("cam-a", 5, t0, &["cup"], None));
    // Append a field by rewriting the map header (small maps: 0xa0 + n).
    assert!(extra[0] > 0xa0 && extra[0] < 0xb7);
    extra[0] += 1;
    extra.extend_from_slice(&[0x65, b'c', b'o', b'l', b'o', b'r', 0x63, b'r', b'e', b'd']);
    raw(ev_key, extra).await;
    wait_stats(&s, "h3", "unknown field counted, event stored", |st| {
        st.unknown_fields == 1 && st.events == 2
    })
    .await;
}

#[tokio::test(flavor = "multi_thread")]
async fn what_a_get_returned_survives_kill_9_in_the_middle_of_ingest() {
    let dir = TempDir::new("kill9");
    let mut gw = GatewayProc::start(&dir, "h4", free_port(), &dir.path("store.db"));
    let s = session(&[gw.port]).await;
    wait_for_role(&s, "h4", "gateway", Duration::from_secs(30)).await;
    let t0 = now() - 1_000_000_000_000;
    // A publisher streams sightings, one tag each, while this test asks for them.
    let publisher = {
        let s = s.clone();
        tokio::spawn(async move {
            for i in 0..100_000u64 {
                let e = event(
                    "cam-a",
                    i,
                    t0 + i * 1_000_000,
                    &[&format!("t{i:06}")],
                    Some([1.0, 2.0, 0.5]),
                );
                if publish(
                    &s,
                    &EdgeEventKey::new(id("h4"), id("cam-a")).to_string(),
                    &e,
                )
                .await
                .is_err()
                {
                    return;
                }
            }
        })
    };
    let mut returned: Vec<Location> = Vec::new();
    let mut acked: Option<FeedbackAck> = None;
    let mut i = 0u64;
    while returned.len() < 150 {
        let t = format!("t{i:06}");
        match latest(&s, "h4", &t).await {
            Ok(l) => {
                returned.push(l);
                i += 1;
            }
            Err(QueryError::Remote(e)) if e.error == "unknown_tag" => {
                tokio::time::sleep(Duration::from_millis(1)).await;
            }
            Err(e) => panic!("{t}: {e}"),
        }
        if returned.len() == 100 && acked.is_none() {
            let l = &returned[50];
            let fb = verdict_on(l, Verdict::Valid);
            let key = ObjectFeedbackKey::new(id("h4"), l.tag.clone()).to_string();
            acked = Some(query_one(&s, &key, Some(fb.encode()), T).await.unwrap());
        }
    }
    // Kill at once, with the publisher still going and batches in flight.
    gw.proc.kill9();
    publisher.abort();
    gw.restart(&dir);
    wait_stats(&s, "h4", "restarted with what it had", |st| {
        st.events >= 150
    })
    .await;
    for l in &returned[..50] {
        assert_eq!(
            &latest(&s, "h4", l.tag.as_str()).await.unwrap(),
            l,
            "{} survived",
            l.tag
        );
    }
    let confirmed = latest(&s, "h4", returned[50].tag.as_str()).await.unwrap();
    assert!(confirmed.confirmed, "the acknowledged feedback survived");
    assert_eq!(acked.unwrap().event_id, confirmed.event_id);
    for l in &returned[51..] {
        assert_eq!(
            &latest(&s, "h4", l.tag.as_str()).await.unwrap(),
            l,
            "{} survived",
            l.tag
        );
    }
}

/// CI once saw `search/book` start a second active search right after the
/// first one's find: the find went out as a put, announced before the store
/// held it. A find now goes by get on `store/events/<node>`, answered only
/// once committed, so the very next get answers it.
#[tokio::test(flavor = "multi_thread")]
async fn regression_a_find_is_announced_only_after_the_store_holds_it() {
    use homeseek_keyexprs::keys::StoreEventKey;
    let dir = TempDir::new("acked-find");
    let gw = GatewayProc::start(&dir, "h1", free_port(), &dir.path("store.db"));
    let s = session(&[gw.port]).await;
    wait_for_role(&s, "h1", "gateway", Duration::from_secs(30)).await;
    let key = StoreEventKey::new(id("h1"), id("robot-1")).to_string();
    for n in 0..20u64 {
        let tag = format!("thing{n}");
        let mut e = event("robot-1", 100 + n, now(), &[&tag], Some([1.0, 2.0, 0.8]));
        e.source = Source::Search;
        let ack: StoreAck = query_one(&s, &key, Some(e.encode()), T).await.unwrap();
        assert_eq!(ack.local_ids, vec![100 + n]);
        let loc: Location = query_one(
            &s,
            &ObjectKey::new(id("h1"), tag.parse().unwrap()).to_string(),
            None,
            T,
        )
        .await
        .expect("the store answers what it acknowledged");
        assert_eq!(loc.sightings[0].local_id, 100 + n);
    }
    // Sent twice, acknowledged twice, stored once.
    let e = event("robot-1", 100, now(), &["thing0"], Some([1.0, 2.0, 0.8]));
    let ack: StoreAck = query_one(&s, &key, Some(e.encode()), T).await.unwrap();
    assert_eq!(ack.local_ids, vec![100]);
    // Garbage, and an event of another node, get error replies naming why.
    let bad = query_one::<StoreAck>(&s, &key, Some(vec![0xff, 0x00]), T).await;
    assert!(
        matches!(bad, Err(QueryError::Remote(ref e)) if e.error == "bad_payload"),
        "{bad:?}"
    );
    let other = event("cam-9", 1, now(), &["cup"], None);
    match query_one::<StoreAck>(&s, &key, Some(other.encode()), T).await {
        Err(QueryError::Remote(e)) => assert_eq!(e.param.as_deref(), Some("node")),
        r => panic!("expected a refusal, got {r:?}"),
    }
    assert_eq!(stats(&s, "h1").await.events, 20);
}
