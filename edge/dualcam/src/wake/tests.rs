use super::*;
use proptest::prelude::*;

const S: u64 = 1_000_000_000;

fn batcher() -> WakeBatcher<u32> {
    WakeBatcher::new(WakeParams::default()).unwrap()
}

#[test]
fn params_validation() {
    assert_eq!(WakeParams::default().validate(), Ok(()));
    assert_eq!(
        WakeBatcher::<u8>::new(WakeParams {
            batch: 0,
            timeout_s: 1.0
        })
        .unwrap_err(),
        WakeError::ZeroBatch
    );
    for t in [0.0, -1.0, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            WakeParams {
                batch: 1,
                timeout_s: t
            }
            .validate(),
            Err(WakeError::InvalidTimeout(_))
        ));
    }
    let huge = WakeParams {
        batch: 1,
        timeout_s: 1e300,
    };
    assert_eq!(huge.timeout_ns(), u64::MAX);
    assert_eq!(
        WakeParams {
            batch: 1,
            timeout_s: 1e-12
        }
        .timeout_ns(),
        1
    );
}

#[test]
fn batch_reason_in_order() {
    let mut b = batcher();
    for i in 0..3 {
        b.push(i, i as u64 * S);
        assert_eq!(b.poll(i as u64 * S), None);
    }
    assert_eq!(b.pending(), 3);
    b.push(3, 3 * S);
    assert_eq!(b.next_deadline_ns(), Some(3 * S));
    let w = b.poll(3 * S).unwrap();
    assert_eq!(w.reason, Reason::Batch);
    assert_eq!(w.items, vec![0, 1, 2, 3]);
    assert_eq!(w.at_ns, 3 * S);
    assert_eq!(b.pending(), 0);
    assert_eq!(b.poll(4 * S), None);
    assert_eq!(b.next_deadline_ns(), None);
}

#[test]
fn timeout_reason_with_fewer_items() {
    let mut b = batcher();
    b.push(7, 10 * S);
    b.push(8, 50 * S);
    assert_eq!(b.next_deadline_ns(), Some(130 * S));
    assert_eq!(b.poll(129 * S), None);
    let w = b.poll(130 * S).unwrap();
    assert_eq!(w.reason, Reason::Timeout);
    assert_eq!(w.items, vec![7, 8]);
    assert_eq!(b.pending(), 0);
}

#[test]
fn query_takes_everything_pending() {
    let mut b = batcher();
    let w = b.wake_for_query(5);
    assert_eq!(w.reason, Reason::Query);
    assert!(w.items.is_empty());
    b.push(1, S);
    b.push(2, 2 * S);
    assert_eq!(b.pending_items().copied().collect::<Vec<_>>(), vec![1, 2]);
    let w = b.wake_for_query(3 * S);
    assert_eq!(w.reason, Reason::Query);
    assert_eq!(w.items, vec![1, 2]);
    assert_eq!(b.pending(), 0);
}

#[test]
fn clock_going_backwards_does_not_panic() {
    let mut b = batcher();
    b.push(1, 1000 * S);
    b.push(2, 5 * S); // clock stepped back: stamped at 1000 s
    assert_eq!(b.poll(0), None);
    assert_eq!(b.next_deadline_ns(), Some(1120 * S));
    assert_eq!(b.poll(1119 * S), None);
    assert_eq!(b.poll(u64::MAX).unwrap().reason, Reason::Timeout);
    // After seeing u64::MAX, everything is "now"; no overflow.
    b.push(3, 0);
    assert_eq!(b.next_deadline_ns(), Some(u64::MAX));
    assert_eq!(b.poll(0), None);
    assert_eq!(b.wake_for_query(1).at_ns, u64::MAX);
}

#[test]
fn batch_of_one_wakes_per_item() {
    let mut b = WakeBatcher::new(WakeParams {
        batch: 1,
        timeout_s: 1.0,
    })
    .unwrap();
    b.push("a", 0);
    let w = b.poll(0).unwrap();
    assert_eq!((w.reason, w.items), (Reason::Batch, vec!["a"]));
}

#[derive(Debug, Clone)]
enum Op {
    Push(u64),
    Poll(u64),
    Query(u64),
}

fn op() -> impl Strategy<Value = Op> {
    prop_oneof![
        4 => (0u64..400 * S).prop_map(Op::Push),
        3 => (0u64..400 * S).prop_map(Op::Poll),
        1 => (0u64..400 * S).prop_map(Op::Query),
    ]
}

proptest! {
    #[test]
    fn every_item_comes_out_exactly_once_in_order(
        ops in proptest::collection::vec(op(), 0..200),
        batch in 1u32..8,
        timeout_s in 0.5f64..200.0,
    ) {
        let mut b = WakeBatcher::new(WakeParams { batch, timeout_s }).unwrap();
        let mut next = 0u32;
        let mut out = Vec::new();
        for op in ops {
            match op {
                Op::Push(t) => { b.push(next, t); next += 1; }
                Op::Poll(t) => {
                    if let Some(w) = b.poll(t) {
                        prop_assert!(!w.items.is_empty());
                        match w.reason {
                            Reason::Batch => prop_assert!(w.items.len() >= batch as usize),
                            Reason::Timeout => prop_assert!(w.items.len() < batch as usize),
                            Reason::Query => prop_assert!(false, "poll gave Query"),
                        }
                        out.extend(w.items);
                    }
                }
                Op::Query(t) => out.extend(b.wake_for_query(t).items),
            }
            if let Some(d) = b.next_deadline_ns() {
                // Polling at the deadline always wakes.
                let mut probe = b.clone();
                prop_assert!(probe.poll(d).is_some());
            }
        }
        out.extend(b.wake_for_query(0).items);
        prop_assert_eq!(out, (0..next).collect::<Vec<_>>());
    }
}
