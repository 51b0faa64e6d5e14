//! Figure 4.5: its crossovers and curves.

use super::rel;
use crate::energy::figures::{
    crossover_detection_s, crossover_sampling_s, figure_4_5a, figure_4_5b,
};
use crate::energy::model::{average_power_mw, Design, PowerProfile, Workload};

#[test]
fn sampling_crossover_near_6_s() {
    let p = PowerProfile::dissertation();
    let x = crossover_sampling_s(&p, &Workload::dissertation(10.0, None), 1.0, 60.0)
        .expect("crossover exists");
    println!("duty-cycled vs always-on crossover: {x:.3} s sampling interval");
    // Closed form: T* = detect + (E_wake - P_sleep t_wake) / (P_idle - P_sleep).
    let closed = Workload::DISSERTATION_DETECT_S
        + (p.cyclops_wake_mj - p.cyclops_sleep_mw * p.cyclops_wake_s)
            / (p.cyclops_idle_mw - p.cyclops_sleep_mw);
    assert!((x - closed).abs() < 1e-6, "{x} vs closed form {closed}");
    assert!(rel(x, 6.0) < 0.3, "crossover {x}");
    // Below it always-on is cheaper, above it duty-cycling.
    let below = Workload::dissertation(x * 0.8, None);
    let above = Workload::dissertation(x * 1.2, None);
    assert!(
        average_power_mw(&p, Design::AlwaysOn, &below).unwrap()
            < average_power_mw(&p, Design::DutyCycled, &below).unwrap()
    );
    assert!(
        average_power_mw(&p, Design::DutyCycled, &above).unwrap()
            < average_power_mw(&p, Design::AlwaysOn, &above).unwrap()
    );
}

#[test]
fn detection_crossovers_near_20_s() {
    let p = PowerProfile::dissertation();
    let base = Workload::dissertation(Workload::FIGURE_4_5B_SAMPLING_S, Some(60.0));
    for design in [Design::DutyCycled, Design::AlwaysOn] {
        let x = crossover_detection_s(&p, design, &base, 1.0, 1000.0).expect("crossover");
        println!("{design:?} vs single-part crossover: {x:.3} s between detections");
        assert!(rel(x, 20.0) < 0.3, "{design:?} crossover {x}");
        let below = Workload::dissertation(10.0, Some(x * 0.8));
        let above = Workload::dissertation(10.0, Some(x * 1.2));
        assert!(
            average_power_mw(&p, design, &below).unwrap()
                > average_power_mw(&p, Design::SingleCamera, &below).unwrap()
        );
        assert!(
            average_power_mw(&p, design, &above).unwrap()
                < average_power_mw(&p, Design::SingleCamera, &above).unwrap()
        );
    }
    assert_eq!(
        crossover_detection_s(&p, Design::SingleCamera, &base, 1.0, 1000.0),
        None
    );
}

#[test]
fn crossover_bad_ranges_give_none() {
    let p = PowerProfile::dissertation();
    let w = Workload::dissertation(10.0, None);
    assert_eq!(crossover_sampling_s(&p, &w, 10.0, 1.0), None);
    assert_eq!(crossover_sampling_s(&p, &w, 0.0, 10.0), None);
    assert_eq!(crossover_sampling_s(&p, &w, f64::NAN, 10.0), None);
    assert_eq!(crossover_sampling_s(&p, &w, 20.0, 60.0), None);
}

#[test]
fn figures_have_one_row_per_interval() {
    let p = PowerProfile::dissertation();
    let a = figure_4_5a(&p, &[0.5, 1.0, 6.0, 30.0]);
    assert_eq!(a.len(), 4);
    // 0.5 s cannot hold a Cyclops wake transition + detection.
    assert_eq!(a[0].duty_mw, None);
    assert!(a[0].always_on_mw.is_some());
    assert!(a[3].duty_mw.unwrap() < a[3].always_on_mw.unwrap());
    assert!(a[1].duty_mw.unwrap() > a[1].always_on_mw.unwrap());
    let b = figure_4_5b(&p, &[5.0, 10.0, 100.0]);
    assert_eq!(b.len(), 3);
    // A batch of 4 every 20 s cannot hold a 21 s wake-up + 8 s recognition.
    assert_eq!(b[0].duty_mw, None);
    assert!(b[1].duty_mw.unwrap() > b[1].single_mw.unwrap());
    assert!(b[2].duty_mw.unwrap() < b[2].single_mw.unwrap());
    for r in a.iter().chain(b.iter()) {
        println!("{r:?}");
    }
}
