//! Tests of the energy model, one file per part.

mod figures;
mod governor;
mod meter;
mod model;

/// Relative difference of `a` from `b`.
pub(super) fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / b.abs()
}
