//! The CPU cost of label feedback on one event, per label, as the event
//! collects labels: bounded by `MAX_LABELS_PER_EVENT` and flat per input
//! (it was quadratic per input, cubic in all: 400 → 800 labels cost 20.6 s
//! of gateway CPU). The work measured is the store's own, in memory:
//! resolving the feedback, applying it and re-encoding the answers it
//! changed (the log write is an fsync, the same for every input).

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use homeseek_keyexprs::wire::MAX_LABELS_PER_EVENT;
use homeseek_keyexprs::*;
use homeseek_store::{Core, MergeConfig};

fn core_with_labels(n: usize) -> (Core, Feedback) {
    let mut core = Core::new(MergeConfig::default());
    let e = ObjectEvent {
        node: Id::new("cam-a").unwrap(),
        local_id: 1,
        kind: EventKind::Placed,
        stamp_ns: 1_000_000_000,
        tags: vec![TagScore {
            tag: Tag::new("cup").unwrap(),
            score: 0.9,
        }],
        roo: Roo {
            x: 0,
            y: 0,
            w: 10,
            h: 10,
        },
        position_m: Some([1.0, 2.0, 0.5]),
        source: Source::Tracking,
        placed_local_id: None,
    };
    core.apply_event(&e, 1_000_000_001);
    let label = |i: usize| Feedback {
        event_id: 1,
        sighting: Sighting {
            node: e.node.clone(),
            local_id: 1,
        },
        verdict: Verdict::Label,
        label: Some(Tag::new(&format!("label-{i:05}")).unwrap()),
        other_event_id: None,
        other_sighting: None,
        stamp_ns: Some(2_000_000_000 + i as u64),
    };
    let cup = Tag::new("cup").unwrap();
    for i in 0..n {
        if let Ok(r) = core.resolve_feedback(&cup, label(i), 3_000_000_000) {
            core.apply_feedback(&r);
            core.refresh();
        }
    }
    (core, label(n))
}

fn bench(c: &mut Criterion) {
    let mut g = c.benchmark_group("label_feedback");
    let cup = Tag::new("cup").unwrap();
    // One more label on an event that has `n`: accepted below the bound,
    // refused at it; either way a bounded amount of work.
    for n in [0, 16, MAX_LABELS_PER_EVENT - 1, MAX_LABELS_PER_EVENT, 1200] {
        g.bench_function(format!("one_label_after_{n}"), |b| {
            b.iter_batched(
                || core_with_labels(n),
                |(mut core, fb)| {
                    if let Ok(r) = core.resolve_feedback(&cup, fb, 3_000_000_000) {
                        core.apply_feedback(&r);
                        core.refresh();
                    }
                    core
                },
                BatchSize::LargeInput,
            )
        });
    }
    g.finish();
    let mut g = c.benchmark_group("cbor_map");
    for n in [16, 256, 12_000] {
        let map = ciborium::value::Value::Map(
            std::iter::once(("v".to_owned(), 1))
                .chain((0..n).map(|i| (format!("x{i}"), 0)))
                .map(|(k, v)| {
                    (
                        ciborium::value::Value::Text(k),
                        ciborium::value::Value::Integer(v.into()),
                    )
                })
                .collect(),
        );
        let mut bytes = Vec::new();
        ciborium::into_writer(&map, &mut bytes).unwrap();
        g.bench_function(format!("decode_{n}_keys"), |b| {
            b.iter(|| Feedback::decode_reply(&bytes, &DecodeCtx::trusting()).is_err())
        });
    }
    g.finish();
    // One more sighting of a tag from a node that has sent `n` of it within
    // the merge window: flat in `n` (it was a scan of all `n`).
    let mut g = c.benchmark_group("flood_ingest");
    let sighting = |local_id: u64, stamp_ns: u64| ObjectEvent {
        node: Id::new("cam-a").unwrap(),
        local_id,
        kind: EventKind::Placed,
        stamp_ns,
        tags: vec![TagScore {
            tag: Tag::new("book").unwrap(),
            score: 0.9,
        }],
        roo: Roo {
            x: 0,
            y: 0,
            w: 10,
            h: 10,
        },
        position_m: None,
        source: Source::Tracking,
        placed_local_id: None,
    };
    for n in [100u64, 1_000, 10_000] {
        let flooded = || {
            let mut core = Core::new(MergeConfig::default());
            for i in 0..n {
                core.apply_event(&sighting(i + 1, 1_000_000_000 + i * 100_000), 1);
            }
            core
        };
        // One iteration is one more sighting; each fresh flooded core takes
        // at most 64 more, so the flood stays at about `n`.
        g.bench_function(format!("one_more_after_{n}"), |b| {
            b.iter_custom(|iters| {
                let mut total = std::time::Duration::ZERO;
                let mut left = iters;
                while left > 0 {
                    let mut core = flooded();
                    let k = left.min(64);
                    let start = std::time::Instant::now();
                    for j in 0..k {
                        let i = n + j;
                        core.apply_event(&sighting(i + 1, 1_000_000_000 + i * 100_000), 1);
                    }
                    total += start.elapsed();
                    left -= k;
                }
                total
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
