//! `homeseek experiments single-agent`: S1 against S2 (Figure 5.6) for one
//! agent, map and object, over seeded trials that vary the agent's start
//! and the object's placement. A step is one second of simulated time; the
//! residual uncertainty is the probability that the target is still unfound
//! given every observation so far.

use std::path::PathBuf;

use crate::error::{refuse, During, Result};
use clap::Args;
use homeseek_search::agent::{AgentSpec, PtzAgent, RobotAgent, SearchAgent};
use homeseek_search::grid::Grid;
use homeseek_search::map::HomeMap;
use homeseek_search::objects::Catalogue;
use homeseek_search::planner::Strategy;
use homeseek_search::session::{ModelSensor, Observer, Search, SearchEnd, TrialResult};
use homeseek_sim::{SimCamera, SimHome};
use homeseek_vision::observe::{CameraObserver, Ranging};
use indicatif::{ProgressBar, ProgressStyle};
use rand::{Rng, RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::Serialize;

use crate::csv_out::CsvFile;
use crate::summary::{js, median};

/// `homeseek experiments single-agent`
#[derive(Debug, Args)]
pub struct SingleAgentArgs {
    /// Home map.
    #[arg(long, default_value = "deploy/maps/lpr-1.toml")]
    pub map: PathBuf,
    /// Object class (a prior of the map).
    #[arg(long, default_value = "book")]
    pub object: String,
    /// Agent file.
    #[arg(long, default_value = "deploy/agents/robot-ubot5.toml")]
    pub agent: PathBuf,
    /// Trials (each runs S1 and S2 from the same start, for the same placement).
    #[arg(long, default_value_t = 50)]
    pub trials: u32,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Probability grid resolution, metres.
    #[arg(long, default_value_t = 0.05)]
    pub res_m: f64,
    /// Give up after this many simulated seconds.
    #[arg(long, default_value_t = 1800.0)]
    pub limit_s: f64,
    /// Where to write residual.csv, trials.csv and summary.json.
    #[arg(long, default_value = "single-agent-out")]
    pub out: PathBuf,
    /// How looks are answered: `vision` renders each frame of the simulated
    /// home and detects the target in it (CamShift); `model` draws each look
    /// from the agent's detection model (fast, no pixels).
    #[arg(long, default_value = "vision")]
    pub sensor: String,
    /// Width of the rendered frames, px (height is 3/4 of it).
    #[arg(long, default_value_t = 160)]
    pub frame_px: u32,
    /// The object catalogue (what the target looks like).
    #[arg(long, default_value = "deploy/objects/catalogue.toml")]
    pub catalogue: PathBuf,
}

/// A find counts as correct when localised this close to the truth, metres.
const CORRECT_WITHIN_M: f64 = 0.35;

/// A search ends as exhausted once this little of the probability the agent
/// can see is left: the object is not where this agent can look.
const EXHAUSTED_BELOW: f64 = 1e-3;

/// `summary.json` of the single-agent experiment.
#[derive(Debug, Serialize)]
pub struct Summary {
    pub map: String,
    pub object: String,
    pub agent: String,
    pub trials: u32,
    pub seed: u64,
    pub res_m: f64,
    pub sensor: String,
    pub frame_px: u32,
    #[serde(rename = "S1")]
    pub s1: Side,
    #[serde(rename = "S2")]
    pub s2: Side,
}

/// One strategy's results over the trials.
#[derive(Debug, Serialize)]
pub struct Side {
    /// Median steps (simulated seconds) until the mean residual is 0.1.
    pub median_steps_to_0_1: Option<f64>,
    /// Median time to a correct find, seconds.
    pub median_time_to_find_s: Option<f64>,
    pub found: usize,
    pub false_finds: usize,
    pub exhausted: usize,
    /// Trials where the agent could see the target's cell at all.
    pub target_visible: usize,
    pub found_of_visible: usize,
}

/// A run and whether its find was the target.
struct Judged {
    result: TrialResult,
    correct: bool,
    /// Whether the agent could see the target's cell at all.
    visible: bool,
}

fn make_agent(
    spec: &AgentSpec,
    map: &HomeMap,
    grid: &Grid,
    rng: &mut Xoshiro256PlusPlus,
) -> Result<Box<dyn SearchAgent>> {
    let lights = vec![true; map.lights.len()];
    Ok(match spec {
        AgentSpec::Ptz(s) => {
            if map.camera_mounts.is_empty() {
                refuse!("{} has no camera mount for a PTZ agent", map.name);
            }
            let m = &map.camera_mounts[(rng.next_u64() % map.camera_mounts.len() as u64) as usize];
            Box::new(PtzAgent::new(s.clone(), m, map, grid, &lights))
        }
        AgentSpec::Robot(s) => {
            let Some((x, y)) = map.free_spot(s.radius_m, rng) else {
                refuse!("{} has no free place for the robot", map.name);
            };
            Box::new(RobotAgent::new(s.clone(), map, grid, &lights, x, y)?)
        }
    })
}

/// Runs the experiment.
pub fn run(a: &SingleAgentArgs) -> Result<()> {
    if a.trials == 0 {
        refuse!("--trials must be at least 1");
    }
    if !(a.limit_s.is_finite() && a.limit_s > 0.0) {
        refuse!("--limit-s {}: give a positive number of seconds", a.limit_s);
    }
    let map = HomeMap::load(&a.map)?;
    let spec = AgentSpec::load(&a.agent)?;
    let grid = Grid::new(&map, a.res_m)?;
    let prior = grid.prior(&map, &a.object)?;
    let agent_name = spec.name().to_string();
    std::fs::create_dir_all(&a.out).during(|| format!("creating {}", a.out.display()))?;
    let bar = ProgressBar::new(u64::from(a.trials));
    bar.set_style(ProgressStyle::with_template(
        "trials {bar:40} {pos}/{len} {elapsed}",
    )?);
    let mut results: [Vec<(Judged, TrialResult)>; 2] = [Vec::new(), Vec::new()];
    let strategies = [Strategy::S1, Strategy::S2_PAPER];
    let mut rows: Vec<[String; 9]> = Vec::new();
    let vision = match a.sensor.as_str() {
        "vision" => true,
        "model" => false,
        other => refuse!("--sensor `{other}`: give vision or model"),
    };
    if !(32..=1280).contains(&a.frame_px) {
        refuse!("--frame-px {}: give 32 to 1280", a.frame_px);
    }
    let catalogue = Catalogue::load(&a.catalogue)?;
    let look = catalogue.get(&a.object)?.clone();
    let ranging = match spec {
        AgentSpec::Ptz(_) => Ranging::Surface,
        AgentSpec::Robot(_) => Ranging::Depth,
    };
    let false_alarm = match &spec {
        AgentSpec::Ptz(s) => s.detection.false_alarm,
        AgentSpec::Robot(s) => s.detection.false_alarm,
    };
    // The observer of one run: the target rendered where it lies (or
    // nowhere, for a coverage run) and found in the pixels, or drawn from
    // the detection model.
    let make_observer = |target: Option<usize>, seed: u64| -> Result<Box<dyn Observer>> {
        if !vision {
            return Ok(Box::new(ModelSensor::new(
                target.map(|t| (t, grid.point(t))),
                false_alarm,
                Xoshiro256PlusPlus::seed_from_u64(seed),
            )));
        }
        let mut home = SimHome::new(map.clone(), catalogue.clone());
        if let Some(t) = target {
            home.place_at(&a.object, t, grid.point(t), seed % 2 == 1)?;
        }
        let camera = SimCamera::new(
            std::sync::Arc::new(home),
            a.frame_px,
            a.frame_px * 3 / 4,
            seed,
        );
        Ok(Box::new(
            CameraObserver::new(camera, &look, map.clone(), ranging)?.with_grid(grid.clone()),
        ))
    };
    for t in 0..a.trials {
        let mut setup = Xoshiro256PlusPlus::seed_from_u64(
            a.seed.wrapping_mul(0x9E37_79B9).wrapping_add(u64::from(t)),
        );
        let target = Grid::sample(&prior, setup.random::<f64>());
        let agent_seed = setup.next_u64();
        let look_seed = setup.next_u64();
        for (s, strategy) in strategies.iter().enumerate() {
            let mut agent = make_agent(
                &spec,
                &map,
                &grid,
                &mut Xoshiro256PlusPlus::seed_from_u64(agent_seed),
            )?;
            let visible = agent.visibility()[target];
            let mut observer = make_observer(Some(target), look_seed)?;
            let found = Search::new(
                &grid,
                &prior,
                agent.as_ref(),
                *strategy,
                a.limit_s,
                EXHAUSTED_BELOW,
            )
            .run_to_end(agent.as_mut(), observer.as_mut());
            let mut agent = make_agent(
                &spec,
                &map,
                &grid,
                &mut Xoshiro256PlusPlus::seed_from_u64(agent_seed),
            )?;
            let mut observer = make_observer(None, look_seed)?;
            let coverage = Search::new(&grid, &prior, agent.as_ref(), *strategy, a.limit_s, 0.1)
                .run_to_end(agent.as_mut(), observer.as_mut());
            let truth = grid.point(target);
            let correct = found.outcome == SearchEnd::Found
                && found.found_at_m.is_some_and(|p| {
                    ((p[0] - truth[0]).powi(2)
                        + (p[1] - truth[1]).powi(2)
                        + (p[2] - truth[2]).powi(2))
                    .sqrt()
                        <= CORRECT_WITHIN_M
                });
            let found = Judged {
                result: found,
                correct,
                visible,
            };
            rows.push([
                t.to_string(),
                ["S1", "S2"][s].to_string(),
                target.to_string(),
                visible.to_string(),
                found.result.outcome.as_str().to_string(),
                found.correct.to_string(),
                found.result.looks.to_string(),
                format!("{:.1}", found.result.elapsed_s),
                coverage
                    .seconds_to(0.1)
                    .map_or(String::new(), |v| v.to_string()),
            ]);
            results[s].push((found, coverage));
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    let longest = results
        .iter()
        .flatten()
        .map(|r| r.1.residual_per_s.len())
        .max()
        .unwrap_or(1);
    let mut csv = CsvFile::create(
        &a.out.join("residual.csv"),
        &["step_s", "s1_mean_residual", "s2_mean_residual"],
    )?;
    for step in 0..longest {
        let mean = |rs: &[(Judged, TrialResult)]| {
            rs.iter()
                .map(|(_, r)| {
                    *r.residual_per_s
                        .get(step)
                        .or(r.residual_per_s.last())
                        .unwrap_or(&1.0)
                })
                .sum::<f64>()
                / rs.len() as f64
        };
        csv.row([
            step.to_string(),
            format!("{:.6}", mean(&results[0])),
            format!("{:.6}", mean(&results[1])),
        ])?;
    }
    csv.finish()?;
    let curve = |rs: &[(Judged, TrialResult)]| -> Vec<(f64, f64)> {
        (0..longest)
            .map(|step| {
                let m = rs
                    .iter()
                    .map(|(_, r)| {
                        *r.residual_per_s
                            .get(step)
                            .or(r.residual_per_s.last())
                            .unwrap_or(&1.0)
                    })
                    .sum::<f64>()
                    / rs.len() as f64;
                (step as f64, m)
            })
            .collect()
    };
    crate::plot::line_plot(
        &a.out.join("residual.png"),
        &format!("{} {} {}", map.name, a.object, agent_name),
        "steps (s)",
        "residual",
        &[
            crate::plot::Series {
                name: "S1",
                rgb: [200, 40, 40],
                points: curve(&results[0]),
            },
            crate::plot::Series {
                name: "S2",
                rgb: [30, 80, 200],
                points: curve(&results[1]),
            },
        ],
        0.1,
    )?;
    let mut trials = CsvFile::create(
        &a.out.join("trials.csv"),
        &[
            "trial",
            "strategy",
            "target",
            "target_visible",
            "outcome",
            "correct",
            "looks",
            "time_s",
            "seconds_to_0_1",
        ],
    )?;
    for r in &rows {
        trials.row(r)?;
    }
    trials.finish()?;
    let side = |rs: &[(Judged, TrialResult)]| {
        let steps: Vec<f64> = rs
            .iter()
            .filter_map(|(_, c)| c.seconds_to(0.1))
            .map(|v| v as f64)
            .collect();
        let times: Vec<f64> = rs
            .iter()
            .filter(|(f, _)| f.correct)
            .map(|(f, _)| f.result.elapsed_s)
            .collect();
        Side {
            median_steps_to_0_1: median(steps),
            median_time_to_find_s: median(times),
            found: rs.iter().filter(|(f, _)| f.correct).count(),
            false_finds: rs
                .iter()
                .filter(|(f, _)| f.result.outcome == SearchEnd::Found && !f.correct)
                .count(),
            exhausted: rs
                .iter()
                .filter(|(f, _)| f.result.outcome == SearchEnd::Exhausted)
                .count(),
            target_visible: rs.iter().filter(|(f, _)| f.visible).count(),
            found_of_visible: rs.iter().filter(|(f, _)| f.visible && f.correct).count(),
        }
    };
    let summary = Summary {
        map: map.name.clone(),
        object: a.object.clone(),
        agent: agent_name.clone(),
        trials: a.trials,
        seed: a.seed,
        res_m: a.res_m,
        sensor: a.sensor.clone(),
        frame_px: a.frame_px,
        s1: side(&results[0]),
        s2: side(&results[1]),
    };
    crate::summary::write(&a.out.join("summary.json"), &summary)?;
    println!(
        "single-agent: {} / {} / {}, {} trials at {} m",
        map.name, a.object, agent_name, a.trials, a.res_m
    );
    for (name, s) in [("S1", &summary.s1), ("S2", &summary.s2)] {
        println!(
            "  {name}: median steps to 0.1 residual {}, median time to find {} s, found {}/{} ({} of the {} it could see), {} false finds",
            js(&s.median_steps_to_0_1), js(&s.median_time_to_find_s), s.found, a.trials,
            s.found_of_visible, s.target_visible, s.false_finds
        );
    }
    println!("  (paper, Figure 5.6: S2 22 steps, S1 37; real robot 193.7 s for the BOOK)");
    println!("  wrote {}", a.out.display());
    Ok(())
}
