//! The runtime meter, driven the way a node drives it, against the analytic model.

use super::rel;
use crate::energy::meter::EnergyMeter;
use crate::energy::model::{average_power_mw, Design, EnergyError, PowerProfile, Workload};
use crate::energy::state::{Component, State, Transition};

/// Drives a meter through `duration_s` of the workload, the way a node would.
fn simulate(p: &PowerProfile, design: Design, w: &Workload, duration_s: f64) -> EnergyMeter {
    let mut m = EnergyMeter::new(*p).unwrap();
    let ts = w.sampling_interval_s;
    let d = w.detect_s;
    let samples = (duration_s / ts).round() as u64;
    for _ in 0..samples {
        match design {
            Design::DutyCycled | Design::AlwaysOn => {
                m.charge(State::MicazActive, d).unwrap();
                m.charge(State::MicazSleep, ts - d).unwrap();
                m.charge(State::CyclopsActive, d).unwrap();
                if design == Design::DutyCycled {
                    m.transition(Transition::CyclopsWake);
                    m.charge(State::CyclopsSleep, ts - d - p.cyclops_wake_s)
                        .unwrap();
                } else {
                    m.charge(State::CyclopsIdle, ts - d).unwrap();
                }
            }
            Design::SingleCamera => {
                m.charge(State::Imote2Capture, d).unwrap();
            }
        }
    }
    let td = w.detection_interval_s.unwrap();
    let detections = (duration_s / td).round() as u64;
    match design {
        Design::DutyCycled | Design::AlwaysOn => {
            let b = u64::from(w.batch);
            let period = td * b as f64;
            for _ in 0..detections / b {
                m.transition(Transition::Imote2Wake);
                m.charge(State::Imote2Capture, p.imote2_capture_s).unwrap();
                m.charge(State::Imote2Recognise, w.recognise_s * b as f64)
                    .unwrap();
                let busy = p.imote2_wake_s + p.imote2_capture_s + w.recognise_s * b as f64;
                m.charge(State::Imote2DeepSleep, period - busy).unwrap();
            }
            for _ in 0..detections {
                m.radio_tx(u64::from(w.event_bytes) + u64::from(w.roo_bytes));
                m.radio_rx(u64::from(w.event_bytes));
            }
        }
        Design::SingleCamera => {
            for _ in 0..detections {
                m.charge(State::Imote2Recognise, w.recognise_s).unwrap();
                m.radio_tx(u64::from(w.roo_bytes));
            }
            let busy = samples as f64 * d + detections as f64 * w.recognise_s;
            m.charge(State::Imote2Idle, duration_s - busy).unwrap();
        }
    }
    m
}

#[test]
fn meter_agrees_with_analytic_over_one_hour() {
    let p = PowerProfile::dissertation();
    // 10 s sampling, a detection a minute, batch 4: 15 wake-ups an hour.
    let w = Workload::dissertation(10.0, Some(60.0));
    for design in [Design::DutyCycled, Design::AlwaysOn, Design::SingleCamera] {
        let m = simulate(&p, design, &w, 3600.0);
        let r = m.report();
        let analytic = average_power_mw(&p, design, &w).unwrap();
        println!(
            "{design:?}: meter {:.4} mW over {} s, analytic {analytic:.4} mW",
            r.average_mw, r.elapsed_s
        );
        assert!((r.elapsed_s - 3600.0).abs() < 1e-6);
        assert!(rel(r.average_mw, analytic) < 0.01);
    }
}

#[test]
fn meter_sum_of_states_is_total() {
    let p = PowerProfile::dissertation();
    let m = simulate(
        &p,
        Design::DutyCycled,
        &Workload::dissertation(5.0, Some(30.0)),
        1200.0,
    );
    let r = m.report();
    let sum: f64 = r.by_state.iter().map(|(_, mj)| mj).sum();
    assert!((sum - r.total_mj).abs() <= 1e-9 * r.total_mj);
    assert!((m.total_mj() - r.total_mj).abs() <= 1e-9 * r.total_mj);
    assert_eq!(r.by_state.len(), State::ALL.len() + 4);
    assert!(r.by_state.iter().all(|(_, mj)| *mj >= 0.0));
    assert!((m.component_s(Component::Micaz) - 1200.0).abs() < 1e-6);
    assert!((m.component_s(Component::Cyclops) - 1200.0).abs() < 1e-6);
    assert!((m.component_s(Component::Imote2) - 1200.0).abs() < 1e-6);
}

#[test]
fn meter_refuses_bad_durations_and_budgets() {
    let p = PowerProfile::dissertation();
    let mut m = EnergyMeter::new(p).unwrap();
    for bad in [-1.0, f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
        assert!(matches!(
            m.charge(State::MicazActive, bad),
            Err(EnergyError::InvalidDuration(_))
        ));
    }
    assert_eq!(m.report().total_mj, 0.0);
    assert_eq!(m.report().average_mw, 0.0);
    assert_eq!(m.report().remaining_fraction, None);
    for bad in [0.0, -5.0, f64::NAN, f64::INFINITY] {
        assert!(matches!(
            EnergyMeter::new(p).unwrap().with_budget_mj(bad),
            Err(EnergyError::InvalidBudget(_))
        ));
    }
    let mut bad_profile = p;
    bad_profile.micaz_sleep_mw = -0.1;
    assert!(EnergyMeter::new(bad_profile).is_err());
}

#[test]
fn meter_budget_and_remaining_fraction() {
    let p = PowerProfile::dissertation();
    let mut m = EnergyMeter::new(p).unwrap().with_budget_mj(1000.0).unwrap();
    assert_eq!(m.remaining_fraction(), Some(1.0));
    m.charge(State::MicazActive, 10.0).unwrap(); // 240 mJ
    let r = m.report();
    assert_eq!(r.budget_mj, Some(1000.0));
    assert!((r.remaining_fraction.unwrap() - 0.76).abs() < 1e-12);
    assert!((r.average_mw - 24.0).abs() < 1e-12);
    m.charge(State::Imote2Recognise, 10.0).unwrap();
    assert_eq!(m.report().remaining_fraction, Some(0.0));
    m.radio_tx(1000);
    m.radio_rx(1000);
    let r = m.report();
    let tx = r.by_state.iter().find(|(n, _)| *n == "radio_tx").unwrap().1;
    assert!((tx - 1.6704).abs() < 1e-9);
    let report_json_like = format!("{r:?}");
    assert!(report_json_like.contains("imote2_recognise"));
}
