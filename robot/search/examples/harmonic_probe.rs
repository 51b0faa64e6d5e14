//! Prints harmonic solve cycles and times on LPR-1 (a development probe).
use std::path::PathBuf;
use std::time::Instant;

use homeseek_search::map::HomeMap;
use homeseek_search::nav::{Harmonic, NavGrid};

fn main() {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../deploy/maps/lpr-1.toml");
    let map = HomeMap::load(&p).unwrap();
    let nav = NavGrid::new(&map, 0.05, 0.25);
    for tol in [1e-3, 1e-6] {
        let sink = nav.nearest_free(6.0, 3.0, 1.0).unwrap();
        let t = Instant::now();
        let h = Harmonic::solve(&nav, sink, None, tol);
        let cold = t.elapsed();
        let sink2 = nav.nearest_free(7.0, 3.5, 1.0).unwrap();
        let t = Instant::now();
        let w = Harmonic::solve(&nav, sink2, Some(&h), tol);
        let warm = t.elapsed();
        let t = Instant::now();
        let _ = w.path_lengths(&nav);
        println!(
            "tol {tol:e}: cold {} cycles {:?} (res {:e}), warm {} cycles {:?}, lengths {:?}",
            h.cycles,
            cold,
            h.residual,
            w.cycles,
            warm,
            t.elapsed()
        );
    }
}
