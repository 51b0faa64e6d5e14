//! The analytic model: the profile, workloads and the average power of each design.

use crate::energy::model::{average_power_mw, Design, EnergyError, PowerProfile, Workload};

#[test]
fn dissertation_profile_is_valid() {
    let p = PowerProfile::dissertation();
    assert_eq!(p.validate(), Ok(()));
    assert!((p.radio_tx_uj_per_byte - 1.6704).abs() < 1e-9);
    assert!((p.radio_rx_uj_per_byte - 1.8048).abs() < 1e-9);
    assert!((p.imote2_deep_sleep_mw - 1.755).abs() < 1e-9);
    for (name, v) in p.fields() {
        println!("{name} = {v}");
    }
}

#[test]
fn dual_below_single_without_detections_1_to_60_s() {
    let p = PowerProfile::dissertation();
    for ts in 1..=60 {
        let w = Workload::dissertation(f64::from(ts), None);
        let single = average_power_mw(&p, Design::SingleCamera, &w).unwrap();
        for design in [Design::DutyCycled, Design::AlwaysOn] {
            let dual = average_power_mw(&p, design, &w).unwrap();
            assert!(dual < single, "{design:?} at {ts} s: {dual} >= {single}");
        }
    }
}

#[test]
fn power_falls_as_sampling_interval_grows() {
    let p = PowerProfile::dissertation();
    for design in [Design::DutyCycled, Design::AlwaysOn, Design::SingleCamera] {
        for detections in [None, Some(60.0)] {
            let mut prev = f64::INFINITY;
            for i in 0..200 {
                let ts = 1.0 + f64::from(i) * 0.5;
                let w = Workload::dissertation(ts, detections);
                let now = average_power_mw(&p, design, &w).unwrap();
                assert!(now < prev, "{design:?} {detections:?} at {ts} s");
                prev = now;
            }
        }
    }
}

#[test]
fn power_falls_as_detection_interval_grows() {
    let p = PowerProfile::dissertation();
    for design in [Design::DutyCycled, Design::AlwaysOn, Design::SingleCamera] {
        let mut prev = f64::INFINITY;
        for i in 0..200 {
            let td = 12.0 + f64::from(i) * 2.0;
            let w = Workload::dissertation(10.0, Some(td));
            let now = average_power_mw(&p, design, &w).unwrap();
            assert!(now < prev, "{design:?} at {td} s");
            prev = now;
        }
    }
}

#[test]
fn validation_names_the_field() {
    let mut p = PowerProfile::dissertation();
    p.cyclops_wake_mj = -1.0;
    assert_eq!(
        p.validate(),
        Err(EnergyError::InvalidProfile {
            field: "cyclops_wake_mj",
            value: -1.0
        })
    );
    let mut p = PowerProfile::dissertation();
    p.radio_rx_uj_per_byte = f64::INFINITY;
    match p.validate() {
        Err(EnergyError::InvalidProfile { field, .. }) => {
            assert_eq!(field, "radio_rx_uj_per_byte");
        }
        other => panic!("unexpected {other:?}"),
    }
    let mut p = PowerProfile::dissertation();
    p.imote2_idle_mw = f64::NAN;
    let err = average_power_mw(
        &p,
        Design::SingleCamera,
        &Workload::dissertation(10.0, None),
    )
    .unwrap_err();
    assert!(err.to_string().contains("imote2_idle_mw"), "{err}");
}

#[test]
fn workload_validation() {
    let p = PowerProfile::dissertation();
    let bad = [
        Workload {
            sampling_interval_s: 0.0,
            ..Workload::dissertation(10.0, None)
        },
        Workload {
            detection_interval_s: Some(f64::NAN),
            ..Workload::dissertation(10.0, None)
        },
        Workload {
            batch: 0,
            ..Workload::dissertation(10.0, None)
        },
        Workload {
            detect_s: -0.1,
            ..Workload::dissertation(10.0, None)
        },
        Workload {
            recognise_s: f64::INFINITY,
            ..Workload::dissertation(10.0, None)
        },
    ];
    for w in bad {
        for d in [Design::DutyCycled, Design::AlwaysOn, Design::SingleCamera] {
            assert!(matches!(
                average_power_mw(&p, d, &w),
                Err(EnergyError::InvalidWorkload { .. })
            ));
        }
    }
    // Detection slower than sampling.
    let w = Workload {
        detect_s: 2.0,
        ..Workload::dissertation(1.0, None)
    };
    assert!(matches!(
        average_power_mw(&p, Design::SingleCamera, &w),
        Err(EnergyError::Infeasible { .. })
    ));
}
