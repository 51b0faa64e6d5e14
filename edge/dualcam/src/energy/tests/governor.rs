//! The TH_tag governor, alone and fed by a meter.

use crate::energy::governor::TagThresholdGovernor;
use crate::energy::meter::EnergyMeter;
use crate::energy::model::PowerProfile;
use crate::energy::state::State;

#[test]
fn governor_cases() {
    let g = TagThresholdGovernor::default();
    assert_eq!(g.validate(), Ok(()));
    assert_eq!(g.th_tag(None), 0.3);
    assert_eq!(g.th_tag(Some(f64::NAN)), 0.3);
    assert_eq!(g.th_tag(Some(1.0)), 0.3);
    assert_eq!(g.th_tag(Some(0.3)), 0.3);
    assert!((g.th_tag(Some(0.15)) - 0.45).abs() < 1e-12);
    assert!((g.th_tag(Some(0.0)) - 0.6).abs() < 1e-12);
    assert!((g.th_tag(Some(-3.0)) - 0.6).abs() < 1e-12);
    assert_eq!(g.th_tag(Some(7.0)), 0.3);
    assert!((g.th_tag(Some(f64::NEG_INFINITY)) - 0.6).abs() < 1e-12);
    // Monotone non-increasing in the remaining fraction.
    let mut prev = f64::INFINITY;
    for i in 0..=100 {
        let t = g.th_tag(Some(f64::from(i) / 100.0));
        assert!(t <= prev);
        prev = t;
    }
    let degenerate = TagThresholdGovernor {
        low_fraction: 0.0,
        ..g
    };
    assert_eq!(degenerate.th_tag(Some(0.0)), 0.3);
    let nan = TagThresholdGovernor {
        low_fraction: f64::NAN,
        ..g
    };
    assert_eq!(nan.th_tag(Some(0.1)), 0.3);
    assert!(nan.validate().is_err());
    assert!(TagThresholdGovernor { base: 0.7, ..g }.validate().is_err());
}

#[test]
fn governor_with_meter() {
    let g = TagThresholdGovernor::default();
    let p = PowerProfile::dissertation();
    let mut m = EnergyMeter::new(p).unwrap().with_budget_mj(100.0).unwrap();
    assert_eq!(g.th_tag(m.remaining_fraction()), 0.3);
    m.charge(State::MicazActive, 3.75).unwrap(); // 90 mJ, 10 % left
    let t = g.th_tag(m.remaining_fraction());
    assert!((t - (0.3 + 0.3 * (0.2 / 0.3))).abs() < 1e-9, "{t}");
}
