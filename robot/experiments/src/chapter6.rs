//! Chapter 6's figures regenerated (`homeseek experiments multi-agent
//! --figure …`).
//!
//! **Figure 6.8**: the four PTZ cameras of the map search together for an
//! object placed uniformly over every surface, "independent" (each plans on
//! its own looks, messages off) against "sharing" (intents and looks
//! shared), the same agent files, planner and seeds, over the same paired
//! placements; the time until the first camera's find is confirmed. The
//! paper's cooperative team was faster in 8 of 10 runs. Targets: sharing
//! faster in at least 85 % of the pairs both found, its median time at
//! most 0.7 × independent's.
//!
//! The paper's object is a 20 cm green ball; this simulation draws each
//! look from the camera file's own detection model (the simulated pixels
//! are not rendered here), so the ball's detectability is the file's.

use std::path::Path;

use homeseek_search::agent::{AgentSpec, PtzAgent, SearchAgent};
use homeseek_search::grid::Grid;
use homeseek_search::look::Scene;
use homeseek_search::map::HomeMap;
use homeseek_search::planner::Strategy;
use homeseek_search::team::{simulate, TeamOptions, TeamTrial};
use indicatif::{ProgressBar, ProgressStyle};
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::Serialize;

use crate::csv_out::CsvFile;
use crate::error::{refuse, During, Result};
use crate::multi_agent::MultiAgentArgs;
use crate::summary::{js, median};

/// Sharing must be faster in at least this share of the pairs.
pub const FASTER_SHARE_TARGET: f64 = 0.85;
/// Sharing's median time must be at most this share of independent's.
pub const MEDIAN_RATIO_TARGET: f64 = 0.7;

/// One arm's results.
#[derive(Debug, Serialize)]
pub struct Arm {
    /// Placements found.
    pub found: usize,
    /// Median simulated seconds to the find, over the placements found.
    pub median_time_to_find_s: Option<f64>,
}

/// `summary.json` of Figure 6.8.
#[derive(Debug, Serialize)]
pub struct Figure68 {
    pub figure: &'static str,
    pub map: String,
    pub cameras: Vec<String>,
    pub trials: u32,
    pub seed: u64,
    pub res_m: f64,
    pub independent: Arm,
    pub sharing: Arm,
    /// Placements both arms found.
    pub pairs: usize,
    /// Of those, the share where sharing found it sooner.
    pub sharing_faster_share: Option<f64>,
    /// Of those, the share found at the same moment (the finder's looks
    /// before any teammate's message mattered were the same).
    pub tied_share: Option<f64>,
    /// Median over those pairs of sharing's time divided by independent's.
    pub median_time_ratio: Option<f64>,
    /// Sharing's median time to find divided by independent's.
    pub ratio_of_medians: Option<f64>,
    pub target_faster_share: f64,
    pub target_median_ratio: f64,
    /// Both targets met.
    pub met: bool,
    /// The paper: cooperative faster in 8 of 10 runs.
    pub paper_faster_share: f64,
}

/// Figure 6.8: four PTZ cameras, uniform prior, independent against sharing.
pub fn figure_6_8(a: &MultiAgentArgs) -> Result<()> {
    let map = HomeMap::load(&a.map)?;
    if map.camera_mounts.len() < 4 {
        refuse!(
            "{} has {} camera mounts: Figure 6.8 needs four",
            map.name,
            map.camera_mounts.len()
        );
    }
    let AgentSpec::Ptz(ptz) = AgentSpec::load(&a.ptz)? else {
        refuse!("--ptz must be a PTZ camera's agent file");
    };
    let grid = Grid::new(&map, a.res_m)?;
    let lights = vec![true; map.lights.len()];
    let scene = Scene::new(&grid, &map, &lights);
    // Uniform over every surface.
    let surfaces = (0..grid.len()).filter(|k| grid.is_surface(*k)).count();
    if surfaces == 0 {
        refuse!("{} has no surface to place an object on", map.name);
    }
    let prior: Vec<f64> = (0..grid.len())
        .map(|k| {
            if grid.is_surface(k) {
                1.0 / surfaces as f64
            } else {
                0.0
            }
        })
        .collect();
    let mounts: Vec<usize> = (0..4).collect();
    let cameras: Vec<String> = mounts
        .iter()
        .map(|m| format!("{}@{}", ptz.name, map.camera_mounts[*m].name))
        .collect();
    let team = || -> Vec<Box<dyn SearchAgent + Send>> {
        mounts
            .iter()
            .map(|m| {
                Box::new(PtzAgent::new(
                    ptz.clone(),
                    &map.camera_mounts[*m],
                    &map,
                    &grid,
                    &lights,
                )) as Box<dyn SearchAgent + Send>
            })
            .collect()
    };
    std::fs::create_dir_all(&a.out).during(|| format!("creating {}", a.out.display()))?;
    let opts = TeamOptions {
        strategy: Strategy::S2_PAPER,
        limit_s: a.limit_s,
        kill: None,
        alone: false,
        stop_below: 1e-3,
        ..TeamOptions::default()
    };
    let bar = ProgressBar::new(u64::from(a.trials) * 2);
    bar.set_style(ProgressStyle::with_template(
        "searches {bar:40} {pos}/{len} {elapsed}",
    )?);
    let mut rows = CsvFile::create(
        &a.out.join("fig-6-8.csv"),
        &[
            "trial",
            "target",
            "visible",
            "independent_found",
            "independent_s",
            "sharing_found",
            "sharing_s",
        ],
    )?;
    let mut pairs: Vec<(TeamTrial, TeamTrial)> = Vec::new();
    for t in 0..a.trials {
        let mut setup = Xoshiro256PlusPlus::seed_from_u64(
            a.seed
                .wrapping_mul(0x6_8000_0001)
                .wrapping_add(u64::from(t)),
        );
        let target = Grid::sample(&prior, setup.random::<f64>());
        let look_seed = setup.random::<u64>();
        let mut alone_team = team();
        let visible = alone_team.iter().any(|m| m.sees(target));
        let independent = simulate(
            &grid,
            &scene,
            &prior,
            &mut alone_team,
            Some(target),
            look_seed,
            &TeamOptions {
                alone: true,
                ..opts.clone()
            },
        );
        bar.inc(1);
        let sharing = simulate(
            &grid,
            &scene,
            &prior,
            &mut team(),
            Some(target),
            look_seed,
            &opts,
        );
        bar.inc(1);
        rows.row([
            t.to_string(),
            target.to_string(),
            visible.to_string(),
            independent.found_by.is_some().to_string(),
            format!("{:.1}", independent.elapsed_s),
            sharing.found_by.is_some().to_string(),
            format!("{:.1}", sharing.elapsed_s),
        ])?;
        pairs.push((independent, sharing));
    }
    rows.finish()?;
    bar.finish_and_clear();
    let arm = |pick: fn(&(TeamTrial, TeamTrial)) -> &TeamTrial| Arm {
        found: pairs.iter().filter(|p| pick(p).found_by.is_some()).count(),
        median_time_to_find_s: median(
            pairs
                .iter()
                .map(pick)
                .filter(|t| t.found_by.is_some())
                .map(|t| t.elapsed_s)
                .collect(),
        ),
    };
    let (independent, sharing) = (arm(|p| &p.0), arm(|p| &p.1));
    let both: Vec<&(TeamTrial, TeamTrial)> = pairs
        .iter()
        .filter(|(i, s)| i.found_by.is_some() && s.found_by.is_some())
        .collect();
    let faster = (!both.is_empty()).then(|| {
        both.iter()
            .filter(|(i, s)| s.elapsed_s < i.elapsed_s)
            .count() as f64
            / both.len() as f64
    });
    let tied = (!both.is_empty()).then(|| {
        both.iter()
            .filter(|(i, s)| (s.elapsed_s - i.elapsed_s).abs() < 1e-9)
            .count() as f64
            / both.len() as f64
    });
    let ratio = median(
        both.iter()
            .map(|(i, s)| s.elapsed_s / i.elapsed_s.max(1e-9))
            .collect(),
    );
    let ratio_of_medians = match (
        sharing.median_time_to_find_s,
        independent.median_time_to_find_s,
    ) {
        (Some(s), Some(i)) if i > 0.0 => Some(s / i),
        _ => None,
    };
    let met = faster.is_some_and(|f| f >= FASTER_SHARE_TARGET)
        && ratio_of_medians.is_some_and(|r| r <= MEDIAN_RATIO_TARGET);
    plot(&a.out.join("fig-6-8.png"), &map.name, &pairs, a.limit_s)?;
    let summary = Figure68 {
        figure: "6.8",
        map: map.name.clone(),
        cameras,
        trials: a.trials,
        seed: a.seed,
        res_m: a.res_m,
        independent,
        sharing,
        pairs: both.len(),
        sharing_faster_share: faster,
        tied_share: tied,
        median_time_ratio: ratio,
        ratio_of_medians,
        target_faster_share: FASTER_SHARE_TARGET,
        target_median_ratio: MEDIAN_RATIO_TARGET,
        met,
        paper_faster_share: 0.8,
    };
    crate::summary::write(&a.out.join("fig-6-8-summary.json"), &summary)?;
    println!(
        "Figure 6.8: four PTZ cameras in {}, uniform prior, {} paired placements at {} m",
        summary.map, a.trials, a.res_m
    );
    println!(
        "  independent: found {}, median {} s; sharing: found {}, median {} s",
        summary.independent.found,
        js(&summary.independent.median_time_to_find_s),
        summary.sharing.found,
        js(&summary.sharing.median_time_to_find_s)
    );
    println!(
        "  sharing faster in {} of the {} pairs both found, tied in {} (target ≥ {FASTER_SHARE_TARGET} faster; paper 0.8), median ratio {}, ratio of medians {} (target ≤ {MEDIAN_RATIO_TARGET}): {}",
        js(&summary.sharing_faster_share),
        summary.pairs,
        js(&summary.tied_share),
        js(&summary.median_time_ratio),
        js(&summary.ratio_of_medians),
        if met { "met" } else { "missed" }
    );
    println!("  wrote {}", a.out.display());
    Ok(())
}

/// The share of placements found by each time, for both arms.
fn plot(path: &Path, map: &str, pairs: &[(TeamTrial, TeamTrial)], limit_s: f64) -> Result<()> {
    let curve = |pick: fn(&(TeamTrial, TeamTrial)) -> &TeamTrial| -> Vec<(f64, f64)> {
        let mut times: Vec<f64> = pairs
            .iter()
            .map(pick)
            .filter(|t| t.found_by.is_some())
            .map(|t| t.elapsed_s)
            .collect();
        times.sort_by(f64::total_cmp);
        let n = pairs.len().max(1) as f64;
        let mut points = vec![(0.0, 0.0)];
        for (k, t) in times.iter().enumerate() {
            points.push((*t, (k + 1) as f64 / n));
        }
        let last = points.last().map_or(0.0, |p| p.1);
        points.push((
            times.last().copied().unwrap_or(0.0).max(1.0).min(limit_s),
            last,
        ));
        points
    };
    crate::plot::line_plot(
        path,
        &format!("{map}: four PTZ cameras, share found by time (Figure 6.8)"),
        "time (s)",
        "share of placements found",
        &[
            crate::plot::Series {
                name: "independent",
                rgb: [200, 40, 40],
                points: curve(|p| &p.0),
            },
            crate::plot::Series {
                name: "sharing",
                rgb: [30, 80, 200],
                points: curve(|p| &p.1),
            },
        ],
        0.5,
    )
}
