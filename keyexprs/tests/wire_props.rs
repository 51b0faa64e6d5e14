//! Property tests of the wire contract: every message round-trips, and no
//! input, however broken, makes a decoder panic.

use ciborium::value::{Integer, Value};
use homeseek_keyexprs::*;
use proptest::prelude::*;

fn tag() -> impl Strategy<Value = Tag> {
    "[a-z0-9_-]{1,64}".prop_map(|s| Tag::new(&s).unwrap())
}
fn id_of(s: &str) -> Id {
    Id::new(s).unwrap()
}
fn id() -> impl Strategy<Value = Id> {
    "[A-Za-z0-9_-]{1,64}".prop_map(|s| Id::new(&s).unwrap())
}
fn finite() -> impl Strategy<Value = f64> {
    -1.0e5..1.0e5f64
}
fn position() -> impl Strategy<Value = Option<[f64; 3]>> {
    proptest::option::of([finite(), finite(), finite()])
}
fn sighting() -> impl Strategy<Value = Sighting> {
    (id(), any::<u64>()).prop_map(|(node, local_id)| Sighting { node, local_id })
}
fn kind() -> impl Strategy<Value = EventKind> {
    prop_oneof![Just(EventKind::Placed), Just(EventKind::Taken)]
}
/// The sources of a sighting (an event is never the cloud's own).
fn source() -> impl Strategy<Value = Source> {
    prop_oneof![Just(Source::Tracking), Just(Source::Search)]
}
/// The sources of a Location.
fn answer_source() -> impl Strategy<Value = Source> {
    prop_oneof![
        Just(Source::Tracking),
        Just(Source::Search),
        Just(Source::Cloud)
    ]
}
fn verdict() -> impl Strategy<Value = Verdict> {
    prop_oneof![
        Just(Verdict::Valid),
        Just(Verdict::Invalid),
        Just(Verdict::Label),
        Just(Verdict::Same),
        Just(Verdict::Different)
    ]
}

fn event() -> impl Strategy<Value = ObjectEvent> {
    (
        id(),
        any::<u64>(),
        kind(),
        0..u64::MAX / 2,
        proptest::collection::btree_map(tag(), 0.0..3.0f64, 1..8),
        (any::<u32>(), any::<u32>(), 1..u32::MAX, 1..u32::MAX),
        position(),
        source(),
        proptest::option::of(any::<u64>()),
    )
        .prop_map(
            |(node, local_id, kind, stamp_ns, tags, (x, y, w, h), position_m, source, placed)| {
                ObjectEvent {
                    node,
                    local_id,
                    kind,
                    stamp_ns,
                    tags: tags
                        .into_iter()
                        .map(|(tag, score)| TagScore { tag, score })
                        .collect(),
                    roo: Roo { x, y, w, h },
                    position_m,
                    source,
                    placed_local_id: placed,
                }
            },
        )
}

fn location() -> impl Strategy<Value = Location> {
    (
        tag(),
        any::<u64>(),
        any::<u64>(),
        position(),
        proptest::collection::vec(tag(), 0..5),
        proptest::collection::vec(sighting(), 0..5),
        (
            answer_source(),
            kind(),
            any::<u64>(),
            any::<bool>(),
            any::<bool>(),
        ),
        (
            proptest::option::of(any::<u64>()),
            proptest::option::of("[a-z0-9 ()._-]{0,60}"),
            proptest::option::of((
                any::<u64>(),
                any::<u64>(),
                proptest::collection::vec(id(), 0..3),
                proptest::option::of("[a-z0-9 ()._-]{0,60}"),
            )),
        ),
    )
        .prop_map(
            |(
                tag,
                event_id,
                stamp_ns,
                position_m,
                tags,
                sightings,
                (source, kind, received_ns, confirmed, invalid),
                (retired_ns, place, taken),
            )| Location {
                tag,
                event_id,
                stamp_ns,
                position_m,
                tags,
                sightings,
                source,
                kind,
                received_ns,
                confirmed,
                invalid,
                retired_ns,
                place,
                taken_since: taken.map(|(event_id, stamp_ns, nodes, place)| TakenSince {
                    event_id,
                    stamp_ns,
                    nodes,
                    place,
                }),
            },
        )
}

fn feedback() -> impl Strategy<Value = Feedback> {
    (
        any::<u64>(),
        sighting(),
        verdict(),
        tag(),
        any::<u64>(),
        proptest::option::of(sighting()),
        proptest::option::of(0..u64::MAX / 2),
    )
        .prop_map(
            |(event_id, sighting, verdict, label, other, other_sighting, stamp_ns)| Feedback {
                event_id,
                sighting,
                verdict,
                label: (verdict == Verdict::Label).then_some(label),
                other_event_id: verdict.is_pair().then_some(other),
                other_sighting: if verdict.is_pair() {
                    other_sighting
                } else {
                    None
                },
                stamp_ns,
            },
        )
}

fn round_trip<M: Message + PartialEq + std::fmt::Debug>(m: &M) {
    let bytes = m.encode();
    let d = M::decode(&bytes, &DecodeCtx::trusting()).unwrap();
    assert_eq!(&d.msg, m);
    assert!(d.unknown_fields.is_empty());
}

proptest! {
    #[test]
    fn object_event_round_trips(e in event()) { round_trip(&e); }

    #[test]
    fn location_round_trips(l in location()) { round_trip(&l); }

    #[test]
    fn history_round_trips(tag in tag(), events in proptest::collection::vec(location(), 0..4), more in any::<bool>()) {
        round_trip(&History { tag, events, more });
    }

    #[test]
    fn feedback_round_trips(f in feedback()) { round_trip(&f); }

    #[test]
    fn ack_round_trips(tag in tag(), event_id in any::<u64>(), verdict in verdict(), stamp_ns in any::<u64>(), duplicate in any::<bool>()) {
        round_trip(&FeedbackAck { tag, event_id, verdict, stamp_ns, duplicate });
    }

    #[test]
    fn edge_feedback_round_trips(
        tag in tag(), event_id in any::<u64>(), local_ids in proptest::collection::vec(any::<u64>(), 0..4),
        verdict in verdict(), label in proptest::option::of(tag()), other in proptest::option::of(any::<u64>()),
        other_sightings in proptest::collection::vec(sighting(), 0..3), stamp_ns in any::<u64>(),
        forward_id in proptest::option::of(any::<u64>())
    ) {
        round_trip(&EdgeFeedback { tag, event_id, local_ids, verdict, label, other_event_id: other, other_sightings, stamp_ns, forward_id });
    }

    #[test]
    fn error_and_stats_round_trip(error in "[a-z_]{1,20}", param in proptest::option::of("[a-z_]{1,10}"), reason in ".{0,80}",
                                  counts in proptest::collection::btree_map("[a-z_]{1,12}", any::<u64>(), 0..6), n in any::<u64>()) {
        round_trip(&ErrorReply { error, param: param.clone(), reason });
        round_trip(&StoreStats { events: n, global_events: n / 2, tags: 3, merges: 1, duplicates: 0, feedback: 2,
                                  pending_feedback: 1, unknown_fields: 4, rejected: counts.clone(), shed: counts,
                                  write_error: param.map(|p| format!("disk full: {p}")), sent_ns: Some(n),
                                  map: Some("lpr-1".into()), disk_free_bytes: Some(n / 3),
                                  cloud: Some(homeseek_keyexprs::cloud::CloudStatus {
                                      reachable: n % 2 == 0, rtt_ms: Some(n % 1000), workers: vec![id_of("w1")],
                                      sent: n / 5, kept_local: n / 7, named: n / 9, budget_left: 200, samples_waiting: n / 13,
                                      recent: vec![homeseek_keyexprs::cloud::CloudDecision {
                                          stamp_ns: n, node: id_of("desk"), local_id: n / 11, remote: true,
                                          reason: "pays".into(), detail: "remote: expected gain 0.90".into() }] }) });
    }

    #[test]
    fn decoding_arbitrary_bytes_never_panics(bytes in proptest::collection::vec(any::<u8>(), 0..512)) {
        let ctx = DecodeCtx::at(1_000);
        let _ = ObjectEvent::decode(&bytes, &ctx);
        let _ = Location::decode(&bytes, &ctx);
        let _ = History::decode(&bytes, &ctx);
        let _ = Feedback::decode(&bytes, &ctx);
        let _ = EdgeFeedback::decode(&bytes, &ctx);
        let _ = StoreStats::decode(&bytes, &ctx);
        let _ = ErrorReply::decode(&bytes, &ctx);
    }

    #[test]
    fn decoding_mutated_events_never_panics(e in event(), at in any::<prop::sample::Index>(), byte in any::<u8>(), cut in any::<prop::sample::Index>()) {
        let mut bytes = e.encode();
        let i = at.index(bytes.len());
        bytes[i] = byte;
        let _ = ObjectEvent::decode(&bytes, &DecodeCtx::at(0));
        // Any strict prefix of a valid event is incomplete CBOR and must be refused.
        let mut whole = e.encode();
        whole.truncate(cut.index(whole.len()));
        prop_assert!(ObjectEvent::decode(&whole, &DecodeCtx::trusting()).is_err());
    }
}

// ---- Decoder rules, one case each -------------------------------------------

fn text(s: &str) -> Value {
    Value::Text(s.into())
}
fn int(n: i128) -> Value {
    Value::Integer(Integer::try_from(n).unwrap())
}
fn map(entries: Vec<(&str, Value)>) -> Value {
    Value::Map(entries.into_iter().map(|(k, v)| (text(k), v)).collect())
}
fn encode(v: &Value) -> Vec<u8> {
    let mut out = Vec::new();
    ciborium::into_writer(v, &mut out).unwrap();
    out
}
fn base_event(extra: Vec<(&str, Value)>, drop: &[&str]) -> Vec<u8> {
    let mut fields = vec![
        ("v", int(1)),
        ("node", text("cam-1")),
        ("local_id", int(7)),
        ("stamp_ns", int(1_000)),
        (
            "tags",
            Value::Array(vec![map(vec![
                ("tag", text("book")),
                ("score", Value::Float(0.9)),
            ])]),
        ),
        (
            "roo",
            map(vec![
                ("x", int(1)),
                ("y", int(2)),
                ("w", int(3)),
                ("h", int(4)),
            ]),
        ),
        ("position_m", Value::Null),
    ];
    fields.retain(|(k, _)| !drop.contains(k));
    for (k, v) in extra {
        fields.retain(|(f, _)| *f != k);
        fields.push((k, v));
    }
    encode(&map(fields))
}
fn reject(bytes: &[u8]) -> WireError {
    ObjectEvent::decode(bytes, &DecodeCtx::at(1_000)).unwrap_err()
}

#[test]
fn a_minimal_foreign_event_decodes_with_defaults() {
    let d = ObjectEvent::decode(&base_event(vec![], &[]), &DecodeCtx::at(1_000)).unwrap();
    assert_eq!(d.msg.kind, EventKind::Placed);
    assert_eq!(d.msg.source, Source::Tracking);
    assert_eq!(d.msg.position_m, None);
}

#[test]
fn floats_of_any_width_and_integers_are_accepted() {
    let pos = Value::Array(vec![int(1), Value::Float(2.5), Value::Float(-0.25)]);
    let d = ObjectEvent::decode(
        &base_event(vec![("position_m", pos)], &[]),
        &DecodeCtx::at(1_000),
    )
    .unwrap();
    assert_eq!(d.msg.position_m, Some([1.0, 2.5, -0.25]));
    // Hand-written half (f16 1.5 = 0xf9 0x3e00) and single precision (f32 0.5) floats.
    let mut bytes = base_event(
        vec![(
            "tags",
            Value::Array(vec![map(vec![("tag", text("cup")), ("score", int(1))])]),
        )],
        &[],
    );
    assert_eq!(
        ObjectEvent::decode(&bytes, &DecodeCtx::at(1_000))
            .unwrap()
            .msg
            .tags[0]
            .score,
        1.0
    );
    let marker = encode(&Value::Float(0.9));
    let f16 = [0xf9u8, 0x3e, 0x00];
    let original = base_event(vec![], &[]);
    let at = original
        .windows(marker.len())
        .position(|w| w == marker.as_slice())
        .unwrap();
    bytes = [&original[..at], &f16[..], &original[at + marker.len()..]].concat();
    assert_eq!(
        ObjectEvent::decode(&bytes, &DecodeCtx::at(1_000))
            .unwrap()
            .msg
            .tags[0]
            .score,
        1.5
    );
    let f32_half = [0xfau8, 0x3f, 0x00, 0x00, 0x00];
    bytes = [
        &original[..at],
        &f32_half[..],
        &original[at + marker.len()..],
    ]
    .concat();
    assert_eq!(
        ObjectEvent::decode(&bytes, &DecodeCtx::at(1_000))
            .unwrap()
            .msg
            .tags[0]
            .score,
        0.5
    );
}

#[test]
fn unknown_fields_are_ignored_and_reported() {
    let d = ObjectEvent::decode(
        &base_event(vec![("colour", text("red"))], &[]),
        &DecodeCtx::at(1_000),
    )
    .unwrap();
    assert_eq!(d.unknown_fields, vec!["colour".to_owned()]);
}

#[test]
fn each_bad_input_is_rejected_with_its_reason_and_field() {
    let cases: Vec<(Vec<u8>, Reject, Option<&str>)> = vec![
        (vec![0xff, 0x00], Reject::Cbor, None),
        (encode(&int(5)), Reject::NotMap, None),
        (
            base_event(vec![("v", int(2))], &[]),
            Reject::Version,
            Some("v"),
        ),
        (base_event(vec![], &["v"]), Reject::Version, Some("v")),
        (
            base_event(vec![], &["node"]),
            Reject::MissingField,
            Some("node"),
        ),
        (
            base_event(vec![("local_id", int(-1))], &[]),
            Reject::BadField,
            Some("local_id"),
        ),
        (
            base_event(vec![("local_id", text("7"))], &[]),
            Reject::BadField,
            Some("local_id"),
        ),
        (
            base_event(
                vec![(
                    "position_m",
                    Value::Array(vec![Value::Float(f64::NAN), int(0), int(0)]),
                )],
                &[],
            ),
            Reject::NonFinite,
            Some("position_m[0]"),
        ),
        (
            base_event(
                vec![(
                    "position_m",
                    Value::Array(vec![Value::Float(f64::INFINITY), int(0), int(0)]),
                )],
                &[],
            ),
            Reject::NonFinite,
            Some("position_m[0]"),
        ),
        (
            base_event(
                vec![("position_m", Value::Array(vec![int(0), int(0)]))],
                &[],
            ),
            Reject::BadField,
            Some("position_m"),
        ),
        (
            base_event(vec![("stamp_ns", int(1_000 + 301_000_000_000))], &[]),
            Reject::FutureStamp,
            Some("stamp_ns"),
        ),
        (
            base_event(vec![("tags", Value::Array(vec![]))], &[]),
            Reject::EmptyTags,
            Some("tags"),
        ),
        (
            base_event(
                vec![(
                    "tags",
                    Value::Array(vec![map(vec![("tag", text("")), ("score", int(1))])]),
                )],
                &[],
            ),
            Reject::BadTag,
            Some("tags[0].tag"),
        ),
        (
            base_event(
                vec![(
                    "tags",
                    Value::Array(vec![map(vec![("tag", text("Book")), ("score", int(1))])]),
                )],
                &[],
            ),
            Reject::BadTag,
            Some("tags[0].tag"),
        ),
        (
            base_event(
                vec![(
                    "tags",
                    Value::Array(vec![map(vec![
                        ("tag", text("book")),
                        ("score", Value::Float(f64::NAN)),
                    ])]),
                )],
                &[],
            ),
            Reject::NonFinite,
            Some("tags[0].score"),
        ),
        (
            base_event(vec![("kind", text("moved"))], &[]),
            Reject::BadField,
            Some("kind"),
        ),
        (
            base_event(
                vec![(
                    "roo",
                    map(vec![
                        ("x", int(1)),
                        ("y", int(2)),
                        ("w", int(0)),
                        ("h", int(4)),
                    ]),
                )],
                &[],
            ),
            Reject::BadField,
            Some("roo"),
        ),
        (
            base_event(vec![("node", text("a/b"))], &[]),
            Reject::BadField,
            Some("node"),
        ),
        (
            vec![0u8; wire::MAX_PAYLOAD_BYTES + 1],
            Reject::Oversize,
            None,
        ),
    ];
    for (bytes, kind, field) in cases {
        let e = reject(&bytes);
        assert_eq!(e.kind, kind, "{e}");
        assert_eq!(e.field.as_deref(), field, "{e}");
    }
}

#[test]
fn deeply_nested_input_is_refused_without_overflowing_the_stack() {
    let mut bytes = vec![0x81u8; wire::MAX_PAYLOAD_BYTES - 1];
    bytes.push(0x00);
    assert_eq!(reject(&bytes).kind, Reject::Cbor);
}

#[test]
fn feedback_rules() {
    let fb = |entries: Vec<(&str, Value)>| {
        let mut f = vec![
            ("v", int(1)),
            ("event_id", int(3)),
            (
                "sighting",
                map(vec![("node", text("cam-1")), ("local_id", int(7))]),
            ),
        ];
        f.extend(entries);
        Feedback::decode(&encode(&map(f)), &DecodeCtx::at(1_000))
    };
    assert!(fb(vec![("verdict", text("invalid"))]).is_ok());
    assert_eq!(
        fb(vec![("verdict", text("label"))])
            .unwrap_err()
            .field
            .as_deref(),
        Some("label")
    );
    assert_eq!(
        fb(vec![("verdict", text("same"))])
            .unwrap_err()
            .field
            .as_deref(),
        Some("other_event_id")
    );
    assert!(fb(vec![("verdict", text("same")), ("other_event_id", int(4))]).is_ok());
    assert_eq!(
        fb(vec![("verdict", text("maybe"))])
            .unwrap_err()
            .field
            .as_deref(),
        Some("verdict")
    );
    assert_eq!(
        fb(vec![("verdict", text("valid")), ("label", text("cup"))])
            .unwrap_err()
            .field
            .as_deref(),
        Some("label")
    );
}

/// An event carrying `n` extra fields named `x0`, `x1`, … (unknown to the decoder).
fn event_with_extra_fields(n: usize) -> Vec<u8> {
    let Value::Map(mut m) =
        ciborium::from_reader::<Value, _>(&base_event(vec![], &[])[..]).unwrap()
    else {
        unreachable!()
    };
    m.extend((0..n).map(|i| (text(&format!("x{i}")), int(0))));
    encode(&Value::Map(m))
}

#[test]
fn regression_a_12000_key_map_is_refused_by_its_size_not_checked_pair_by_pair() {
    // The duplicate-key check compared every key with every earlier one: a
    // 12 000-key map cost 0.29 s. Now a map beyond MAX_MAP_ENTRIES is refused
    // before its keys are read, and one within it is read in linear time.
    // (85 kB: too large for an input, so as a reply, where 16 MiB are allowed.)
    let bytes = event_with_extra_fields(12_000);
    let e = ObjectEvent::decode_reply(&bytes, &DecodeCtx::at(1_000)).unwrap_err();
    assert_eq!(e.kind, Reject::BadField);
    assert!(e.detail.contains("12007 entries"), "{}", e.detail);
    let most = wire::MAX_MAP_ENTRIES - 7; // the event's own seven fields
    let d = ObjectEvent::decode(&event_with_extra_fields(most), &DecodeCtx::at(1_000)).unwrap();
    assert_eq!(d.unknown_fields.len(), most);
    assert_eq!(
        reject(&event_with_extra_fields(most + 1)).kind,
        Reject::BadField
    );
}

#[test]
fn a_field_given_twice_is_refused_wherever_it_is_in_the_map() {
    let mut fields: Vec<(String, Value)> = (0..200).map(|i| (format!("x{i}"), int(0))).collect();
    fields.push(("x3".into(), int(1)));
    let mut m = match ciborium::from_reader::<Value, _>(&base_event(vec![], &[])[..]).unwrap() {
        Value::Map(m) => m,
        _ => unreachable!(),
    };
    m.extend(fields.into_iter().map(|(k, v)| (text(&k), v)));
    let e = reject(&encode(&Value::Map(m)));
    assert_eq!(e.kind, Reject::BadField);
    assert_eq!(e.field.as_deref(), Some("x3"));
    assert!(e.detail.contains("twice"), "{}", e.detail);
}

#[test]
fn regression_a_feedback_stamped_0_keeps_its_stamp() {
    let f = Feedback {
        event_id: 3,
        sighting: Sighting {
            node: Id::new("cam-1").unwrap(),
            local_id: 7,
        },
        verdict: Verdict::Valid,
        label: None,
        other_event_id: None,
        other_sighting: None,
        stamp_ns: Some(0),
    };
    let d = Feedback::decode(&f.encode(), &DecodeCtx::at(1_000)).unwrap();
    assert_eq!(
        d.msg.stamp_ns,
        Some(0),
        "stamp 0 is a stamp, not an absent one"
    );
}

#[test]
fn acks_round_trip_and_refuse_bad_fields() {
    let ack = StoreAck {
        node: Id::new("cam-a").unwrap(),
        local_ids: vec![1, 2, 7],
        stamp_ns: 5,
    };
    round_trip(&ack);
    let mut empty = ack.clone();
    empty.local_ids.clear();
    let e = StoreAck::decode(&empty.encode(), &DecodeCtx::trusting()).unwrap_err();
    assert_eq!(e.field.as_deref(), Some("local_ids"));
    // Regression: an acknowledgement from a host whose
    // clock runs ahead was refused as from the future, so the node re-sent
    // forever and at last dropped events never committed. Its stamp is
    // informational: it counts whatever the clocks say.
    let mut future = ack.clone();
    future.stamp_ns = 1_000_000_000_000_000;
    assert_eq!(
        StoreAck::decode(&future.encode(), &DecodeCtx::at(1_000))
            .unwrap()
            .msg,
        future
    );
    let skewed = EdgeFeedbackAck {
        node: Id::new("cam-a").unwrap(),
        forward_id: 9,
        stamp_ns: 1_000_000_000_000_000,
    };
    assert!(EdgeFeedbackAck::decode(&skewed.encode(), &DecodeCtx::at(1_000)).is_ok());
    let cancel = homeseek_keyexprs::agents::SearchCancel {
        search_id: 7,
        by: "homeseek search on a skewed host".into(),
        reason: "Ctrl-C".into(),
        stamp_ns: 1_000_000_000_000_000,
    };
    assert!(homeseek_keyexprs::agents::SearchCancel::decode(
        &cancel.encode(),
        &DecodeCtx::at(1_000)
    )
    .is_ok());
    let fa = EdgeFeedbackAck {
        node: Id::new("cam-a").unwrap(),
        forward_id: 9,
        stamp_ns: 5,
    };
    round_trip(&fa);
    let mut bad = fa.encode();
    // `forward_id` as text: refused, naming the field.
    let v: Value = ciborium::from_reader(bad.as_slice()).unwrap();
    let Value::Map(items) = v else { panic!() };
    let items: Vec<(Value, Value)> = items
        .into_iter()
        .map(|(k, v)| {
            if k == Value::Text("forward_id".into()) {
                (k, Value::Text("nine".into()))
            } else {
                (k, v)
            }
        })
        .collect();
    bad.clear();
    ciborium::into_writer(&Value::Map(items), &mut bad).unwrap();
    assert_eq!(
        EdgeFeedbackAck::decode(&bad, &DecodeCtx::trusting())
            .unwrap_err()
            .field
            .as_deref(),
        Some("forward_id")
    );
}

#[test]
fn a_place_longer_than_its_bound_is_refused_by_name_even_inside_a_history() {
    let mut l = Location {
        tag: Tag::new("book").unwrap(),
        event_id: 1,
        stamp_ns: 1,
        position_m: Some([1.0, 1.0, 0.75]),
        tags: vec![Tag::new("book").unwrap()],
        sightings: Vec::new(),
        source: Source::Tracking,
        kind: EventKind::Placed,
        received_ns: 1,
        confirmed: false,
        invalid: false,
        retired_ns: None,
        place: Some("x".repeat(MAX_PLACE_BYTES)),
        taken_since: None,
    };
    round_trip(&l);
    l.place = Some("x".repeat(MAX_PLACE_BYTES + 1));
    let e = Location::decode(&l.encode(), &DecodeCtx::trusting()).unwrap_err();
    assert_eq!(
        (e.kind, e.field.as_deref()),
        (Reject::BadField, Some("place")),
        "{e}"
    );
    let h = History {
        tag: l.tag.clone(),
        events: vec![l],
        more: false,
    };
    let e = History::decode(&h.encode(), &DecodeCtx::trusting()).unwrap_err();
    assert_eq!(e.field.as_deref(), Some("events[0].place"), "{e}");
}

#[test]
fn a_take_since_the_answer_is_bounded_like_the_answer_itself() {
    let take = |nodes: usize, place: usize| TakenSince {
        event_id: 2,
        stamp_ns: 2,
        nodes: (0..nodes)
            .map(|i| Id::new(&format!("cam-{i}")).unwrap())
            .collect(),
        place: Some("x".repeat(place)),
    };
    let mut l = Location {
        tag: Tag::new("book").unwrap(),
        event_id: 1,
        stamp_ns: 1,
        position_m: None,
        tags: vec![Tag::new("book").unwrap()],
        sightings: Vec::new(),
        source: Source::Tracking,
        kind: EventKind::Placed,
        received_ns: 1,
        confirmed: false,
        invalid: false,
        retired_ns: None,
        place: None,
        taken_since: Some(take(2, 10)),
    };
    round_trip(&l);
    for (bad, field) in [
        (
            take(wire::MAX_SIGHTINGS_PER_EVENT + 1, 1),
            "taken_since.nodes",
        ),
        (take(1, MAX_PLACE_BYTES + 1), "taken_since.place"),
    ] {
        l.taken_since = Some(bad);
        let e = Location::decode(&l.encode(), &DecodeCtx::trusting()).unwrap_err();
        assert_eq!(
            (e.kind, e.field.as_deref()),
            (Reject::BadField, Some(field)),
            "{e}"
        );
    }
}

#[test]
fn a_tag_edit_names_into_exactly_when_it_renames_or_merges() {
    let edit = |op, into: Option<&str>| TagEdit {
        op,
        tag: Tag::new("keyring").unwrap(),
        into: into.map(|t| Tag::new(t).unwrap()),
    };
    for ok in [
        edit(TagEditOp::Forget, None),
        edit(TagEditOp::Rename, Some("keys")),
        edit(TagEditOp::Merge, Some("keys")),
    ] {
        round_trip(&ok);
        let done = TagEdited {
            edit: ok,
            events: 3,
        };
        round_trip(&done);
    }
    for (bad, kind) in [
        (edit(TagEditOp::Forget, Some("keys")), Reject::BadField),
        (edit(TagEditOp::Rename, None), Reject::MissingField),
        (edit(TagEditOp::Merge, Some("keyring")), Reject::BadField),
    ] {
        let e = TagEdit::decode(&bad.encode(), &DecodeCtx::trusting()).unwrap_err();
        assert_eq!((e.kind, e.field.as_deref()), (kind, Some("into")), "{e}");
    }
}
