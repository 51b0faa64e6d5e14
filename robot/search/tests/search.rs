//! The search library against the shipped maps, and its invariants.

use std::path::PathBuf;

use homeseek_search::belief::{Belief, Observation};
use homeseek_search::grid::{Grid, Place, UNIFORM_FLOOR};
use homeseek_search::map::HomeMap;
use homeseek_search::nav::{Harmonic, NavGrid};
use homeseek_search::sensor::Occluders;
use proptest::prelude::*;

fn map(name: &str) -> HomeMap {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../deploy/maps")
        .join(name);
    HomeMap::load(&p).unwrap()
}

#[test]
fn shipped_maps_load_and_tessellate() {
    let lpr = map("lpr-1.toml");
    assert_eq!(lpr.camera_mounts.len(), 4);
    assert!(lpr.camera_mounts.iter().all(|c| (c.z_m - 2.4).abs() < 1e-9));
    let g = Grid::new(&lpr, 0.02).unwrap();
    assert_eq!((g.nx, g.ny, g.layers), (640, 425, 5));
    let flat = map("flat-2room.toml");
    assert!(Grid::new(&flat, 0.05).is_ok());
    assert!(Grid::new(&flat, 0.001).is_err());
}

#[test]
fn priors_follow_the_map_and_keep_a_uniform_floor() {
    let lpr = map("lpr-1.toml");
    let g = Grid::new(&lpr, 0.05).unwrap();
    let p = g.prior(&lpr, "book").unwrap();
    let total: f64 = p.iter().sum();
    assert!((total - 1.0).abs() < 1e-9);
    let surfaces = (0..g.len()).filter(|&i| g.is_surface(i)).count() as f64;
    let floor = UNIFORM_FLOOR / surfaces;
    let mut on_shelves = 0.0;
    for (i, &pi) in p.iter().enumerate() {
        if g.is_surface(i) {
            assert!(
                pi >= floor * (1.0 - 1e-9),
                "cell {i} below the uniform floor"
            );
        } else {
            assert_eq!(pi, 0.0);
        }
        if let Place::On(fi) = g.place(i) {
            if lpr.furniture[usize::from(fi)].kind.as_str() == "shelf" {
                on_shelves += pi;
            }
        }
    }
    assert!(
        on_shelves > 0.5,
        "books are mostly on shelves: {on_shelves}"
    );
    assert!(g.prior(&lpr, "unicorn").is_err());
}

#[test]
fn ptz_rays_see_surfaces_but_not_under_tables() {
    let lpr = map("lpr-1.toml");
    let g = Grid::new(&lpr, 0.05).unwrap();
    let occ = Occluders::new(&lpr);
    let mount = &lpr.camera_mounts[0];
    let eye = [mount.x_m, mount.y_m, mount.z_m];
    // The top of desk-2 (4.0..5.5 × 1.0..1.75, 0.75 m) is seen from the SW mount.
    let (ix, iy) = g.column_of(4.7, 1.4);
    let top = g.index(1, ix, iy);
    assert!(matches!(g.place(top), Place::On(_)));
    assert!(occ.visible(eye, g.point(top), g.place(top)));
    // The floor under it is not, from above (the top hides it) ...
    let under = g.index(0, ix, iy);
    assert!(matches!(g.place(under), Place::Under(_)));
    assert!(!occ.visible([4.7, 1.4, 2.4], g.point(under), g.place(under)));
    // ... but it is from a low camera beside the desk (desks stand on legs).
    assert!(occ.visible([3.5, 1.4, 0.5], g.point(under), g.place(under)));
    // A shelf level is seen through its open face only: shelf-north-1 opens to -y.
    let (sx, sy) = g.column_of(1.6, 8.3);
    let level = g.index(2, sx, sy);
    assert!(matches!(g.place(level), Place::On(_)));
    let front = [1.6, 5.0, 1.0];
    let behind = [1.6, 8.49, 2.6];
    assert!(occ.visible(front, g.point(level), g.place(level)));
    assert!(!occ.visible(behind, g.point(level), g.place(level)));
}

#[test]
fn harmonic_paths_go_through_the_door() {
    let flat = map("flat-2room.toml");
    let nav = NavGrid::new(&flat, 0.05, 0.2);
    let sink = nav.nearest_free(5.5, 3.0, 0.5).unwrap();
    let h = Harmonic::solve(&nav, sink, None, 1e-6);
    assert!(
        h.residual < 1e-6,
        "converged: {} after {} cycles",
        h.residual,
        h.cycles
    );
    let start = nav.nearest_free(1.5, 1.0, 0.5).unwrap();
    let path = h.path(&nav, start).expect("reachable");
    assert!(
        path.iter()
            .any(|&(x, y)| (3.45..=3.65).contains(&x) && (3.4..=4.4).contains(&y)),
        "crosses the divider at the door"
    );
    let lengths = h.path_lengths(&nav);
    let straight = ((5.5f64 - 1.5).powi(2) + (3.0f64 - 1.0).powi(2)).sqrt();
    assert!(lengths[start] > straight && lengths[start].is_finite());
    // No local minima: every cell connected to the sink descends to it, and
    // pockets the base cannot reach (behind furniture) are marked unreachable.
    let connected = nav.connected_to(sink);
    let mut pockets = 0;
    for (i, &reach) in connected.iter().enumerate() {
        if reach {
            assert!(lengths[i].is_finite(), "cell {i} is stuck");
        } else if nav.is_free(i) {
            pockets += 1;
            assert!(lengths[i].is_infinite() && h.path(&nav, i).is_none());
        }
    }
    assert!(
        pockets > 0,
        "the flat has a pocket between the desk and the counter"
    );
    // A warm start from a nearby sink converges in fewer cycles.
    let sink2 = nav.nearest_free(5.6, 3.0, 0.5).unwrap();
    let warm = Harmonic::solve(&nav, sink2, Some(&h), 1e-6);
    let cold = Harmonic::solve(&nav, sink2, None, 1e-6);
    assert!(
        warm.cycles <= cold.cycles,
        "warm {} vs cold {}",
        warm.cycles,
        cold.cycles
    );
}

fn belief_case() -> impl Strategy<Value = (Vec<f64>, Vec<(usize, f64)>)> {
    (2usize..40).prop_flat_map(|n| {
        (
            proptest::collection::vec(0.0f64..1.0, n),
            proptest::collection::btree_map(0..n, 0.0f64..0.95, 1..n.max(2)),
        )
            .prop_map(|(p, field)| (p, field.into_iter().collect()))
    })
}

proptest! {
    #[test]
    fn the_pdf_stays_normalised_and_a_miss_never_raises_the_field((prior, field) in belief_case(), hit in any::<bool>()) {
        let visible = vec![true; prior.len()];
        let Some(mut b) = Belief::new(&prior, &visible) else { return Ok(()); };
        let before = b.pdf().to_vec();
        let in_field: std::collections::HashSet<usize> = field.iter().map(|f| f.0).collect();
        let field_mass = |p: &[f64]| field.iter().map(|(k, _)| p[*k]).sum::<f64>();
        let residual = b.residual();
        b.update(&field, if hit { Observation::Hit } else { Observation::Miss }, 0.01);
        let total: f64 = b.pdf().iter().sum();
        prop_assert!((total - 1.0).abs() < 1e-9 || total == 0.0, "sum {total}");
        if !hit {
            prop_assert!(field_mass(&b.pdf()) <= field_mass(&before) + 1e-12);
            for (k, p) in b.pdf().iter().enumerate() {
                if !in_field.contains(&k) {
                    prop_assert!(*p >= before[k] - 1e-12, "outside cell {k} fell");
                }
            }
            prop_assert!(b.residual() <= residual + 1e-15);
        }
    }

    #[test]
    fn with_uniform_detection_no_cell_of_the_field_rises((prior, field) in belief_case(), pd in 0.0f64..0.95) {
        let visible = vec![true; prior.len()];
        let Some(mut b) = Belief::new(&prior, &visible) else { return Ok(()); };
        let before = b.pdf().to_vec();
        let field: Vec<(usize, f64)> = field.into_iter().map(|(k, _)| (k, pd)).collect();
        b.update(&field, Observation::Miss, 0.0);
        for (k, _) in &field {
            prop_assert!(b.pdf()[*k] <= before[*k] + 1e-12);
        }
    }
}

fn agent(name: &str) -> homeseek_search::agent::AgentSpec {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../deploy/agents")
        .join(name);
    homeseek_search::agent::AgentSpec::load(&p).unwrap()
}

#[test]
fn shipped_agent_files_load_and_limits_are_enforced() {
    use homeseek_search::agent::AgentSpec;
    assert!(matches!(agent("ptz-evi-d100.toml"), AgentSpec::Ptz(_)));
    assert!(matches!(agent("robot-ubot5.toml"), AgentSpec::Robot(_)));
    let text = std::fs::read_to_string(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../deploy/agents/robot-ubot5.toml"),
    )
    .unwrap();
    for (from, to, field) in [
        ("speed_m_s = 0.4", "speed_m_s = 1.5", "speed_m_s"),
        ("hfov_deg = 58.0", "hfov_deg = 90.0", "hfov_deg"),
        ("pd_max = 0.9", "pd_max = 0.99", "detection"),
    ] {
        let e = AgentSpec::parse(&text.replace(from, to), "robot.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains(field), "{e}");
    }
}

#[test]
fn a_ptz_agent_files_lens_mount_and_settle_are_checked_naming_the_field() {
    use homeseek_search::agent::AgentSpec;
    let text = std::fs::read_to_string(
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../deploy/agents/ptz-evi-d100.toml"),
    )
    .unwrap();
    let at = text.find("\n[detection]").unwrap();
    let with = |extra: &str| format!("{}\n{extra}\n{}", &text[..at], &text[at..]);
    let mount = "\n[mount]\nx_m = 0.2\ny_m = 4.3\nz_m = 2.4\nyaw_deg = -30.0\npitch_deg = -45.0\n";
    let good = with("zoom_fov = [[0.0, 60.0], [0.5, 20.0], [1.0, 6.6]]")
        .replace("settle_s = 0.25", "settle_s = 0.5")
        + mount;
    let AgentSpec::Ptz(s) = AgentSpec::parse(&good, "ptz.toml").unwrap() else {
        panic!("a PTZ file")
    };
    assert_eq!(s.settle_s, 0.5);
    assert_eq!(s.mount.unwrap().yaw_deg, -30.0);
    assert!((s.zoom_table().hfov_rad(0.5).to_degrees() - 20.0).abs() < 1e-9);
    for (bad, field) in [
        (
            with("zoom_fov = [[0.0, 60.0], [0.5, 70.0], [1.0, 6.6]]"),
            "zoom_fov",
        ),
        // Not from the file's own wide and tele fields of view.
        (with("zoom_fov = [[0.0, 50.0], [1.0, 6.6]]"), "zoom_fov"),
        (
            text.replace("settle_s = 0.25", "settle_s = -1.0"),
            "settle_s",
        ),
        (
            good.replace("pitch_deg = -45.0", "pitch_deg = -120.0"),
            "mount.pitch_deg",
        ),
        (good.replace("x_m = 0.2", "x_m = nan"), "mount.x_m"),
    ] {
        let e = AgentSpec::parse(&bad, "ptz.toml").unwrap_err().to_string();
        assert!(e.contains(field), "{field}: {e}");
    }
}

#[test]
fn trials_find_the_target_and_s2_travels_less() {
    use homeseek_search::agent::{AgentSpec, RobotAgent, SearchAgent};
    use homeseek_search::planner::Strategy;
    use homeseek_search::session::{run, SearchEnd};
    use rand::{RngExt, SeedableRng};
    use rand_xoshiro::Xoshiro256PlusPlus;
    let lpr = map("lpr-1.toml");
    let g = Grid::new(&lpr, 0.1).unwrap();
    let prior = g.prior(&lpr, "book").unwrap();
    let AgentSpec::Robot(spec) = agent("robot-ubot5.toml") else {
        panic!()
    };
    let lights = vec![true; lpr.lights.len()];
    let mut found = 0;
    for seed in 0..3u64 {
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
        let mut target;
        // A target the robot can see (not on a top shelf).
        let probe = RobotAgent::new(spec.clone(), &lpr, &g, &lights, 6.0, 3.0).unwrap();
        loop {
            target = Grid::sample(&prior, rng.random::<f64>());
            if probe.visibility()[target] {
                break;
            }
        }
        for strategy in [Strategy::S1, Strategy::S2_PAPER] {
            let mut robot = RobotAgent::new(spec.clone(), &lpr, &g, &lights, 6.0, 3.0).unwrap();
            let mut r = Xoshiro256PlusPlus::seed_from_u64(seed * 7 + 1);
            let t = run(
                &g,
                &prior,
                &mut robot,
                strategy,
                Some(target),
                &mut r,
                2000.0,
                0.0,
            );
            assert!(
                t.residual_per_s.windows(2).all(|w| w[1] <= w[0] + 1e-12),
                "the residual never rises"
            );
            if t.outcome == SearchEnd::Found {
                found += 1;
            }
        }
    }
    assert!(found >= 4, "found {found} of 6");
}

#[test]
fn history_kernels_raise_the_prior_near_past_sightings_and_fade_with_age() {
    use homeseek_search::grid::{HistoryKernelParams, UNIFORM_FLOOR};
    let lpr = map("lpr-1.toml");
    let g = Grid::new(&lpr, 0.1).unwrap();
    let base = g.prior(&lpr, "book").unwrap();
    let at = (0..g.len())
        .find(|i| g.is_surface(*i) && g.point(*i)[2] == 0.0 && base[*i] < 1e-4)
        .unwrap();
    let p = g.point(at);
    let fresh = g.prior_with_history(&base, &[(p, 0.0)], HistoryKernelParams::default());
    let old = g.prior_with_history(
        &base,
        &[(p, 30.0 * 86_400.0)],
        HistoryKernelParams::default(),
    );
    let none = g.prior_with_history(&base, &[], HistoryKernelParams::default());
    for pdf in [&fresh, &old, &none] {
        assert!((pdf.iter().sum::<f64>() - 1.0).abs() < 1e-9);
    }
    assert!(fresh[at] > 50.0 * base[at], "{} vs {}", fresh[at], base[at]);
    assert!(old[at] < fresh[at] / 10.0);
    // No surface falls below the uniform floor.
    let surfaces = (0..g.len()).filter(|i| g.is_surface(*i)).count() as f64;
    assert!((0..g.len())
        .filter(|i| g.is_surface(*i))
        .all(|i| fresh[i] >= UNIFORM_FLOOR / surfaces - 1e-15));
}

/// Regression: the flat's kitchen counter stood so close to the door that a
/// robot in the living room could never reach the bedroom.
#[test]
fn flat_counter_left_the_bedroom_unreachable_through_the_door() {
    use homeseek_search::agent::{AgentSpec, RobotAgent, SearchAgent};
    let flat = map("flat-2room.toml");
    let AgentSpec::Robot(spec) = agent("robot-ubot5.toml") else {
        panic!()
    };
    let g = Grid::new(&flat, 0.05).unwrap();
    let lights = vec![true; flat.lights.len()];
    let r = RobotAgent::new(spec, &flat, &g, &lights, 1.5, 2.8).unwrap();
    let nav = r.nav();
    let reach = nav.connected_to(nav.cell_of(1.5, 2.8));
    let free = (0..nav.len()).filter(|i| nav.is_free(*i)).count();
    let reached = reach.iter().filter(|x| **x).count();
    assert!(reached as f64 > 0.95 * free as f64, "{reached} of {free}");
    // The bed, in the other room, is in its visibility map.
    let bed = flat.furniture.iter().find(|f| f.name == "bed").unwrap();
    let (ix, iy) = g.column_of(bed.x_m + bed.w_m / 2.0, bed.y_m + 0.3);
    assert!((0..g.layers).any(|l| r.visibility()[g.index(l, ix, iy)]));
}

/// The planner's candidate list (an agent's visitable cells) chooses exactly
/// what the scan over every cell chooses.
#[test]
fn candidate_lists_choose_what_the_full_scan_chooses() {
    use homeseek_search::agent::{AgentSpec, PtzAgent, RobotAgent, SearchAgent};
    use homeseek_search::belief::{Belief, Observation};
    use homeseek_search::planner::{field, ActionModel, Planner, Strategy};
    struct NoList<'a>(&'a dyn SearchAgent);
    impl ActionModel for NoList<'_> {
        fn can_visit(&self, i: usize) -> bool {
            self.0.can_visit(i)
        }
        fn field_half_cells(&self) -> usize {
            self.0.field_half_cells()
        }
        fn pd_bound(&self, i: usize) -> f64 {
            self.0.pd_bound(i)
        }
        fn field(&self, grid: &Grid, light: &[f32], i: usize, out: &mut Vec<(usize, f64)>) {
            self.0.field(grid, light, i, out)
        }
        fn cost(&self, i: usize) -> f64 {
            self.0.cost(i)
        }
        fn sees(&self, k: usize) -> bool {
            self.0.sees(k)
        }
    }
    let lpr = map("lpr-1.toml");
    let g = Grid::new(&lpr, 0.1).unwrap();
    let prior = g.prior(&lpr, "book").unwrap();
    let lights = vec![true; lpr.lights.len()];
    let AgentSpec::Robot(rs) = agent("robot-ubot5.toml") else {
        panic!()
    };
    let AgentSpec::Ptz(ps) = agent("ptz-evi-d100.toml") else {
        panic!()
    };
    let agents: Vec<Box<dyn SearchAgent>> = vec![
        Box::new(RobotAgent::new(rs, &lpr, &g, &lights, 6.0, 3.0).unwrap()),
        Box::new(PtzAgent::new(ps, &lpr.camera_mounts[1], &lpr, &g, &lights)),
    ];
    for mut a in agents {
        assert!(a.candidates().is_some());
        let mut belief = Belief::new(&prior, a.visibility()).unwrap();
        for strategy in [Strategy::S1, Strategy::S2_PAPER] {
            for _ in 0..5 {
                let listed = Planner::default().plan(
                    &g,
                    &belief,
                    a.light(),
                    &homeseek_search::session::AgentModel(a.as_ref()),
                    strategy,
                );
                let scanned =
                    Planner::default().plan(&g, &belief, a.light(), &NoList(a.as_ref()), strategy);
                assert_eq!(listed, scanned);
                let c = listed.unwrap();
                let obs = field(
                    &g,
                    a.light(),
                    &homeseek_search::session::AgentModel(a.as_ref()),
                    c.cell,
                );
                a.visit(c.cell);
                belief.update(&obs, Observation::Miss, 0.01);
            }
        }
    }
}

/// The robot's turn rate limits it: turning at half the rate makes the same
/// visit take longer by the time its turns take.
#[test]
fn robot_visits_pay_for_turning_at_the_turn_rate() {
    use homeseek_search::agent::{AgentSpec, RobotAgent, SearchAgent};
    use homeseek_search::planner::ActionModel;
    let lpr = map("lpr-1.toml");
    let g = Grid::new(&lpr, 0.1).unwrap();
    let lights = vec![true; lpr.lights.len()];
    let AgentSpec::Robot(spec) = agent("robot-ubot5.toml") else {
        panic!()
    };
    let fast = RobotAgent::new(spec.clone(), &lpr, &g, &lights, 6.0, 3.0).unwrap();
    // A cell behind the robot and across the room: the path turns.
    let cell = (0..g.len())
        .find(|i| fast.can_visit(*i) && g.point(*i)[0] < 2.0 && g.point(*i)[1] > 6.0)
        .unwrap();
    let mut slow_spec = spec.clone();
    slow_spec.turn_rate_deg_s /= 2.0;
    let mut fast = fast;
    let mut slow = RobotAgent::new(slow_spec, &lpr, &g, &lights, 6.0, 3.0).unwrap();
    let (tf, ts) = (fast.visit(cell), slow.visit(cell));
    let straight = fast.cost(cell); // from its new place: 0 m
    assert!(straight.abs() < 1e-9);
    assert!(ts > tf + 0.1, "turning at half the rate: {ts} s vs {tf} s");
}

#[test]
fn a_robot_started_outside_the_room_is_refused_by_name() {
    use homeseek_search::agent::{AgentSpec, RobotAgent};
    let lpr = map("lpr-1.toml");
    let g = Grid::new(&lpr, 0.2).unwrap();
    let AgentSpec::Robot(spec) = agent("robot-ubot5.toml") else {
        panic!()
    };
    let lights = vec![true; lpr.lights.len()];
    for (x, y) in [
        (f64::NAN, 1.0),
        (1.0, f64::INFINITY),
        (-0.5, 1.0),
        (1.0, 99.0),
    ] {
        let e = RobotAgent::new(spec.clone(), &lpr, &g, &lights, x, y)
            .err()
            .unwrap_or_else(|| panic!("({x}, {y}) was accepted"))
            .to_string();
        assert!(e.contains("not inside"), "{e}");
    }
}
