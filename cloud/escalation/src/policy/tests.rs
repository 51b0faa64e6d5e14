use super::*;
use proptest::prelude::*;

const S: u64 = 1_000_000_000;

/// A policy whose link has answered in `rtt_ms`.
fn linked(params: PolicyParams, rtt_ms: f64) -> Policy {
    let mut p = Policy::new(params).unwrap();
    p.rtt_mut().sample(rtt_ms).unwrap();
    p
}

fn req(confidence: Option<f64>, now_ns: u64) -> Request<'static> {
    Request {
        home: "home-a",
        now_ns,
        confidence,
        bytes: 3000,
    }
}

#[test]
fn an_unsure_region_goes_remote_and_a_confident_one_stays_local() {
    let mut p = linked(PolicyParams::default(), 80.0);
    // Prior: the remote is right 90 % of the time, the local recogniser as
    // often as its confidence says.
    let d = p.decide(&req(Some(0.35), 0)).unwrap();
    assert!(d.is_remote(), "{d}");
    let Decision::Remote { gain, rtt_ms, .. } = d else {
        unreachable!()
    };
    assert!((gain - (0.9 - 0.35)).abs() < 1e-9, "{gain}");
    assert_eq!(rtt_ms, 80.0);
    let d = p.decide(&req(Some(0.95), 0)).unwrap();
    assert_eq!(d.reason(), "small_gain", "{d}");
    // A discarded region has no local answer: all the remote's accuracy
    // is gain.
    let Decision::Remote { gain, .. } = p.decide(&req(None, 0)).unwrap() else {
        panic!("a discarded region goes remote");
    };
    assert!((gain - 0.9).abs() < 1e-9);
    assert_eq!(p.remaining("home-a", 0), 198);
}

#[test]
fn outcomes_teach_it_where_the_local_recogniser_is_right() {
    let mut p = linked(PolicyParams::default(), 80.0);
    assert!(p.decide(&req(Some(0.45), 0)).unwrap().is_remote());
    // At 0.4–0.5 the local recogniser turns out right every time.
    for _ in 0..40 {
        p.accuracy_mut().record_local(0.42, true).unwrap();
    }
    let d = p.decide(&req(Some(0.45), 0)).unwrap();
    assert_eq!(d.reason(), "small_gain", "{d}");
    // Other confidences keep their prior.
    assert!(p.decide(&req(Some(0.25), 0)).unwrap().is_remote());
    // And a remote that is often wrong is worth less.
    for _ in 0..100 {
        p.accuracy_mut().record_remote(false);
    }
    assert_eq!(
        p.decide(&req(Some(0.25), 0)).unwrap().reason(),
        "small_gain"
    );
}

#[test]
fn an_unreachable_or_slow_remote_keeps_every_request_local() {
    let mut p = Policy::new(PolicyParams::default()).unwrap();
    let d = p.decide(&req(None, 0)).unwrap();
    assert_eq!(d, Decision::Local(Local::Unreachable { misses: 0 }), "{d}");
    p.rtt_mut().sample(3000.0).unwrap();
    let d = p.decide(&req(None, 0)).unwrap();
    assert_eq!(d.reason(), "slow_link", "{d}");
    assert!(d.to_string().contains("3000 ms is over 2000 ms"), "{d}");
    for _ in 0..3 {
        p.rtt_mut().miss();
    }
    assert_eq!(p.decide(&req(None, 0)).unwrap().reason(), "unreachable");
    assert_eq!(p.remaining("home-a", 0), 200, "nothing was spent");
}

#[test]
fn a_battery_node_sends_only_what_the_gain_is_worth() {
    let params = PolicyParams {
        // The MICAz's radio, about 0.1 µJ per byte … made dear.
        radio_uj_per_byte: 100.0,
        max_radio_mj_per_gain: 500.0,
        ..PolicyParams::default()
    };
    let mut p = linked(params, 50.0);
    // 3000 B cost 300 mJ: worth it for a gain of 0.9 (450 mJ), not 0.55.
    assert!(p.decide(&req(None, 0)).unwrap().is_remote());
    let d = p.decide(&req(Some(0.35), 0)).unwrap();
    assert_eq!(
        d,
        Decision::Local(Local::Energy {
            radio_mj: 300.0,
            worth_mj: (0.9 - 0.35) * 500.0
        }),
        "{d}"
    );
}

#[test]
fn a_home_spends_at_most_its_budget_in_any_window_and_homes_are_apart() {
    let params = PolicyParams {
        budget: BudgetParams {
            requests: 3,
            window_s: 60.0,
        },
        ..PolicyParams::default()
    };
    let mut p = linked(params, 50.0);
    for t in 0..3 {
        assert!(p.decide(&req(None, t * S)).unwrap().is_remote());
    }
    let d = p.decide(&req(None, 10 * S)).unwrap();
    assert_eq!(d.reason(), "budget", "{d}");
    let other = Request {
        home: "home-b",
        ..req(None, 10 * S)
    };
    assert!(
        p.decide(&other).unwrap().is_remote(),
        "another home's budget"
    );
    // The first request leaves the window at 60 s.
    assert!(!p.decide(&req(None, 59 * S)).unwrap().is_remote());
    assert!(p.decide(&req(None, 60 * S)).unwrap().is_remote());
    // A clock stepped back frees nothing.
    assert!(!p.decide(&req(None, 0)).unwrap().is_remote());
}

#[test]
fn settings_default_one_by_one_and_bad_ones_are_refused_by_name() {
    let partial: PolicyParams = toml::from_str("min_gain = 0.2\n[budget]\nrequests = 5").unwrap();
    assert_eq!(partial.min_gain, 0.2);
    assert_eq!(partial.budget.requests, 5);
    assert_eq!(partial.budget.window_s, 3600.0);
    assert_eq!(partial.rtt, RttParams::default());
    let e = toml::from_str::<PolicyParams>("min_gian = 0.2").unwrap_err();
    assert!(e.to_string().contains("min_gian"), "{e}");
    for (params, field) in [
        (
            PolicyParams {
                min_gain: 1.5,
                ..PolicyParams::default()
            },
            "min_gain",
        ),
        (
            PolicyParams {
                max_rtt_ms: f64::NAN,
                ..PolicyParams::default()
            },
            "max_rtt_ms",
        ),
        (
            PolicyParams {
                budget: BudgetParams {
                    requests: 10,
                    window_s: 0.0,
                },
                ..PolicyParams::default()
            },
            "budget.window_s",
        ),
        (
            PolicyParams {
                accuracy: AccuracyParams {
                    bins: 0,
                    ..AccuracyParams::default()
                },
                ..PolicyParams::default()
            },
            "accuracy.bins",
        ),
    ] {
        assert_eq!(Policy::new(params).unwrap_err().field, field);
    }
    let mut p = linked(PolicyParams::default(), 50.0);
    assert_eq!(
        p.decide(&req(Some(1.2), 0)).unwrap_err().field,
        "confidence"
    );
    assert_eq!(
        p.accuracy_mut().record_local(-0.1, true).unwrap_err().field,
        "confidence"
    );
}

proptest! {
    /// Whatever the requests, outcomes and link: a home never goes over its
    /// budget in any window, nothing goes remote while the remote is
    /// unreachable, and a remote decision always clears every threshold.
    #[test]
    fn no_decision_breaks_a_rule(
        steps in proptest::collection::vec(
            (0u64..5_000, proptest::option::of(0.0f64..=1.0), 0usize..20_000, 0u8..6, any::<bool>()),
            1..200,
        )
    ) {
        let params = PolicyParams {
            budget: BudgetParams { requests: 5, window_s: 10.0 },
            radio_uj_per_byte: 20.0,
            ..PolicyParams::default()
        };
        let mut p = Policy::new(params).unwrap();
        let mut now_ns = 0;
        let mut remote_at: Vec<u64> = Vec::new();
        for (dt_ms, confidence, bytes, event, right) in steps {
            now_ns += dt_ms * 1_000_000;
            match event {
                0 => p.rtt_mut().miss(),
                1 => p.rtt_mut().sample(dt_ms as f64).unwrap(),
                2 => p.accuracy_mut().record_remote(right),
                3 => if let Some(c) = confidence {
                    p.accuracy_mut().record_local(c, right).unwrap();
                },
                _ => {}
            }
            let reachable = p.rtt().reachable();
            let d = p.decide(&Request { home: "h", now_ns, confidence, bytes }).unwrap();
            if let Decision::Remote { gain, rtt_ms, radio_mj } = d {
                prop_assert!(reachable);
                prop_assert!(gain >= params.min_gain);
                prop_assert!(rtt_ms <= params.max_rtt_ms);
                prop_assert!(radio_mj <= gain * params.max_radio_mj_per_gain + 1e-9);
                remote_at.push(now_ns);
            }
            let in_window = remote_at.iter().filter(|&&t| now_ns - t < 10 * S).count();
            prop_assert!(in_window <= 5, "{} remote requests in 10 s", in_window);
        }
    }
}
