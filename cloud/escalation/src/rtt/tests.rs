use super::*;

#[test]
fn the_first_reply_sets_the_estimate_and_later_ones_smooth_it_as_rfc_6298_does() {
    let mut r = RoundTrip::new(RttParams::default()).unwrap();
    assert!(!r.reachable(), "no reply yet");
    assert_eq!(r.timeout_ms(), 1000.0);
    r.sample(100.0).unwrap();
    assert_eq!(r.srtt_ms(), Some(100.0));
    assert_eq!(r.rttvar_ms(), 50.0);
    assert_eq!(r.timeout_ms(), 300.0);
    r.sample(200.0).unwrap();
    // RTTVAR = 3/4 · 50 + 1/4 · |100 − 200|; SRTT = 7/8 · 100 + 1/8 · 200.
    assert_eq!(r.rttvar_ms(), 62.5);
    assert_eq!(r.srtt_ms(), Some(112.5));
    assert_eq!(r.timeout_ms(), 112.5 + 250.0);
    assert!(r.reachable());
    assert_eq!(r.samples(), 2);
}

#[test]
fn misses_back_off_the_timeout_and_make_the_remote_unreachable_until_it_answers() {
    let mut r = RoundTrip::new(RttParams::default()).unwrap();
    r.sample(100.0).unwrap();
    r.miss();
    assert_eq!(r.timeout_ms(), 600.0);
    r.miss();
    assert!(r.reachable());
    r.miss();
    assert!(!r.reachable(), "three misses in a row");
    for _ in 0..40 {
        r.miss();
    }
    assert_eq!(r.timeout_ms(), 10_000.0, "bounded");
    r.sample(120.0).unwrap();
    assert!(r.reachable());
    assert_eq!(r.misses(), 0);
}

#[test]
fn a_bad_sample_or_setting_is_refused_by_name() {
    let mut r = RoundTrip::new(RttParams::default()).unwrap();
    for bad in [f64::NAN, -1.0, f64::INFINITY] {
        assert_eq!(r.sample(bad).unwrap_err().field, "rtt_ms");
    }
    assert_eq!(r.samples(), 0);
    let e = RoundTrip::new(RttParams {
        max_timeout_ms: 100.0,
        ..RttParams::default()
    })
    .unwrap_err();
    assert_eq!(e.field, "rtt.max_timeout_ms");
    let e = RoundTrip::new(RttParams {
        unreachable_after: 0,
        ..RttParams::default()
    })
    .unwrap_err();
    assert_eq!(e.field, "rtt.unreachable_after");
}
