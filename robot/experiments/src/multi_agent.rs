//! `homeseek experiments multi-agent`: what a team buys (section 6.3,
//! Figure 6.13). The robot alone, the robot with two PTZ cameras, and all
//! five agents of LPR-1 search for one object over the same placements
//! drawn from the prior, each agent with its file as shipped, every look
//! drawn from its detection model against the placed target
//! (`homeseek_search::team::simulate`: intents and reports shared at once).
//! Team sizes 1 to 5 give time to find against the ideal 1/N; a kill run
//! stops one agent of three at a random moment and counts the finds of
//! what the survivors can see.

use std::path::PathBuf;

use clap::Args;
use homeseek_search::agent::{AgentSpec, PtzAgent, RobotAgent, SearchAgent};
use homeseek_search::grid::Grid;
use homeseek_search::look::Scene;
use homeseek_search::map::HomeMap;
use homeseek_search::planner::Strategy;
use homeseek_search::team::{simulate, TeamOptions, TeamTrial};
use indicatif::{ProgressBar, ProgressStyle};
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::Serialize;

use crate::chapter6_limits::LimitFigure;
use crate::csv_out::CsvFile;
use crate::error::{refuse, During, Result};
use crate::summary::{js, median};

/// `homeseek experiments multi-agent`
#[derive(Debug, Args)]
pub struct MultiAgentArgs {
    /// Home map (it needs four camera mounts).
    #[arg(long, default_value = "lpr-1")]
    pub map: PathBuf,
    /// Object class (a prior of the map).
    #[arg(long, default_value = "book")]
    pub object: String,
    /// The robot's agent file.
    #[arg(long, default_value = "robot-ubot5")]
    pub robot: PathBuf,
    /// The PTZ cameras' agent file.
    #[arg(long, default_value = "ptz-evi-d100")]
    pub ptz: PathBuf,
    /// Placements (each searched by every team).
    #[arg(long, default_value_t = 50)]
    pub trials: u32,
    /// Runs of the kill experiment.
    #[arg(long, default_value_t = 20)]
    pub kill_runs: u32,
    /// Seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Probability grid resolution, metres.
    #[arg(long, default_value_t = 0.05)]
    pub res_m: f64,
    /// Give up after this many simulated seconds.
    #[arg(long, default_value_t = 1800.0)]
    pub limit_s: f64,
    /// Where to write trials.csv, residual.csv, team_size.csv, the plots and summary.json.
    #[arg(long, default_value = "multi-agent-out")]
    pub out: PathBuf,
    /// Regenerate one of chapter 6's figures instead (`fig-<n>.csv`,
    /// `fig-<n>.png`, `fig-<n>-summary.json`): 6.8, four PTZ cameras
    /// independent against sharing; 6.9 (with 6.10), two robots, one kept
    /// out of the east by a gate; 6.11 (with 6.12), two robots, one
    /// half-blind at the couch. 6.9 and 6.11 look for the phone whatever
    /// `--object` says.
    #[arg(long, value_name = "FIGURE")]
    pub figure: Option<Figure>,
    /// With --figure 6.9 or 6.11: learn and run S3 again for each setting
    /// of the parameters the text leaves open (α and kernel width).
    #[arg(long, requires = "figure")]
    pub sweep: bool,
}

/// Chapter 6's figures the experiment regenerates.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Figure {
    /// Four PTZ cameras, uniform prior: independent against sharing.
    #[value(name = "6.8")]
    F6_8,
    /// Two robots, robot B kept out of the east by a gate its map lacks:
    /// S1, S2, S3 with viewpoint limits (Figures 6.9 and 6.10).
    #[value(name = "6.9")]
    F6_9,
    /// Two robots, robot A's detector worse at the couch than its model
    /// says: S1, S2, S3 with reliability limits (Figures 6.11 and 6.12).
    #[value(name = "6.11")]
    F6_11,
}

/// The order PTZ mounts join the robot as the team grows: the two
/// diagonal corners first (the "two PTZ cameras" team), then the others.
const MOUNT_ORDER: [usize; 4] = [0, 3, 1, 2];

/// An agent stops once this little of the probability it can see is left
/// (as in the single-agent experiment).
const EXHAUSTED_BELOW: f64 = 1e-3;

/// One team's results over the placements.
#[derive(Debug, Serialize)]
pub struct TeamSide {
    /// Agents in the team.
    pub agents: Vec<String>,
    /// Placements found.
    pub found: usize,
    /// Placements some member can see.
    pub visible: usize,
    /// Of those, found.
    pub found_of_visible: usize,
    /// Share of the placements no member can see.
    pub share_unseen: f64,
    /// Median simulated seconds to the find, over the placements found.
    pub median_time_to_find_s: Option<f64>,
    /// Median over the placements both this team and the robot alone found
    /// of this team's time divided by the robot's.
    pub median_time_ratio_to_robot: Option<f64>,
}

/// The kill experiment's results.
#[derive(Debug, Serialize)]
pub struct KillSide {
    /// Runs.
    pub runs: u32,
    /// Runs whose placement a survivor can see.
    pub survivors_see: usize,
    /// Of those, found (by a survivor, or by the killed agent before it stopped).
    pub found_of_survivors_see: usize,
    /// Intents that lapsed without their report, over all runs.
    pub lapsed_intents: u64,
}

/// `summary.json` of the multi-agent experiment.
#[derive(Debug, Serialize)]
pub struct Summary {
    pub map: String,
    pub object: String,
    pub trials: u32,
    pub seed: u64,
    pub res_m: f64,
    pub robot: TeamSide,
    pub robot_and_two_ptz: TeamSide,
    pub five: TeamSide,
    /// Median time to find against team size 1 to 5, and the ideal 1/N of the robot's.
    pub by_size: Vec<SizeRow>,
    pub kill: KillSide,
    /// The humans' time for the BOOK in the paper (section 5.3.3), seconds.
    pub paper_humans_book_s: f64,
}

/// Time to find at one team size.
#[derive(Debug, Serialize)]
pub struct SizeRow {
    pub size: usize,
    pub median_time_to_find_s: Option<f64>,
    pub median_time_ratio_to_robot: Option<f64>,
    pub ideal_ratio: f64,
}

struct Setting {
    map: HomeMap,
    grid: Grid,
    scene: Scene,
    prior: Vec<f64>,
    robot: homeseek_search::agent::RobotSpec,
    ptz: homeseek_search::agent::PtzSpec,
}

impl Setting {
    /// The robot at `start` and the first `ptz` mounts of [`MOUNT_ORDER`].
    fn team(&self, start: (f64, f64), ptz: usize) -> Result<Vec<Box<dyn SearchAgent + Send>>> {
        let lights = vec![true; self.map.lights.len()];
        let mut v: Vec<Box<dyn SearchAgent + Send>> = vec![Box::new(RobotAgent::new(
            self.robot.clone(),
            &self.map,
            &self.grid,
            &lights,
            start.0,
            start.1,
        )?)];
        for m in &MOUNT_ORDER[..ptz] {
            v.push(Box::new(PtzAgent::new(
                self.ptz.clone(),
                &self.map.camera_mounts[*m],
                &self.map,
                &self.grid,
                &lights,
            )));
        }
        Ok(v)
    }

    fn names(&self, ptz: usize) -> Vec<String> {
        let mut v = vec![self.robot.name.clone()];
        v.extend(
            MOUNT_ORDER[..ptz]
                .iter()
                .map(|m| format!("{}@{}", self.ptz.name, self.map.camera_mounts[*m].name)),
        );
        v
    }
}

/// One team's run on one placement.
struct Run {
    trial: TeamTrial,
    visible: bool,
}

pub fn run(a: &MultiAgentArgs) -> Result<()> {
    if a.trials == 0 {
        refuse!("--trials must be at least 1");
    }
    if !(a.limit_s.is_finite() && a.limit_s > 0.0) {
        refuse!("--limit-s {}: give a positive number of seconds", a.limit_s);
    }
    match a.figure {
        Some(Figure::F6_8) if a.sweep => {
            refuse!("--sweep goes with --figure 6.9 or 6.11: Figure 6.8 has no learned limits")
        }
        Some(Figure::F6_8) => return crate::chapter6::figure_6_8(a),
        Some(Figure::F6_9) => {
            return crate::chapter6_limits::figure(a, LimitFigure::Viewpoint, a.sweep)
        }
        Some(Figure::F6_11) => {
            return crate::chapter6_limits::figure(a, LimitFigure::Reliability, a.sweep)
        }
        None => {}
    }
    if a.sweep {
        refuse!("--sweep goes with --figure 6.9 or 6.11");
    }
    let map = HomeMap::load(&a.map)?;
    if map.camera_mounts.len() < MOUNT_ORDER.len() {
        refuse!(
            "{} has {} camera mounts: the experiment needs four",
            map.name,
            map.camera_mounts.len()
        );
    }
    let (AgentSpec::Robot(robot), AgentSpec::Ptz(ptz)) =
        (AgentSpec::load(&a.robot)?, AgentSpec::load(&a.ptz)?)
    else {
        refuse!("--robot must be a robot's agent file and --ptz a PTZ camera's");
    };
    let grid = Grid::new(&map, a.res_m)?;
    let prior = grid.prior(&map, &a.object)?;
    let lights = vec![true; map.lights.len()];
    let scene = Scene::new(&grid, &map, &lights);
    let s = Setting {
        map,
        grid,
        scene,
        prior,
        robot,
        ptz,
    };
    std::fs::create_dir_all(&a.out).during(|| format!("creating {}", a.out.display()))?;
    let opts = TeamOptions {
        strategy: Strategy::S2_PAPER,
        limit_s: a.limit_s,
        kill: None,
        alone: false,
        stop_below: EXHAUSTED_BELOW,
        ..TeamOptions::default()
    };
    let bar = ProgressBar::new(u64::from(a.trials) * 5 + u64::from(a.kill_runs));
    bar.set_style(ProgressStyle::with_template(
        "searches {bar:40} {pos}/{len} {elapsed}",
    )?);
    // runs[size - 1][trial]
    let mut runs: Vec<Vec<Run>> = (0..5).map(|_| Vec::new()).collect();
    let mut rows = CsvFile::create(
        &a.out.join("trials.csv"),
        &[
            "trial",
            "team_size",
            "target",
            "visible_to_team",
            "found_by",
            "time_s",
            "looks",
        ],
    )?;
    for t in 0..a.trials {
        let mut setup = Xoshiro256PlusPlus::seed_from_u64(
            a.seed.wrapping_mul(0x9E37_79B9).wrapping_add(u64::from(t)),
        );
        let target = Grid::sample(&s.prior, setup.random::<f64>());
        let Some(start) = s.map.free_spot(s.robot.radius_m, &mut setup) else {
            refuse!("{} has no free place for the robot", s.map.name);
        };
        let look_seed = setup.random::<u64>();
        for size in 1..=5 {
            let mut team = s.team(start, size - 1)?;
            let visible = team.iter().any(|m| m.sees(target));
            let trial = simulate(
                &s.grid,
                &s.scene,
                &s.prior,
                &mut team,
                Some(target),
                look_seed,
                &opts,
            );
            let names = s.names(size - 1);
            rows.row([
                t.to_string(),
                size.to_string(),
                target.to_string(),
                visible.to_string(),
                trial
                    .found_by
                    .map_or_else(String::new, |i| names[i].clone()),
                format!("{:.1}", trial.elapsed_s),
                trial.looks.iter().sum::<usize>().to_string(),
            ])?;
            runs[size - 1].push(Run { trial, visible });
            bar.inc(1);
        }
    }
    rows.finish()?;
    // The kill experiment: three agents, one stopped at a random moment.
    let mut kill = KillSide {
        runs: a.kill_runs,
        survivors_see: 0,
        found_of_survivors_see: 0,
        lapsed_intents: 0,
    };
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(a.seed ^ 0x6b69_6c6c);
    for _ in 0..a.kill_runs {
        let target = Grid::sample(&s.prior, rng.random::<f64>());
        let Some(start) = s.map.free_spot(s.robot.radius_m, &mut rng) else {
            refuse!("{} has no free place for the robot", s.map.name);
        };
        let mut team = s.team(start, 2)?;
        let victim = rng.random_range(0..team.len());
        let at_s = rng.random::<f64>() * 120.0;
        let survivors_see = team
            .iter()
            .enumerate()
            .any(|(i, m)| i != victim && m.sees(target));
        let trial = simulate(
            &s.grid,
            &s.scene,
            &s.prior,
            &mut team,
            Some(target),
            rng.random::<u64>(),
            &TeamOptions {
                kill: Some((victim, at_s)),
                ..opts.clone()
            },
        );
        kill.lapsed_intents += trial.lapsed;
        if survivors_see {
            kill.survivors_see += 1;
            if trial.found_by.is_some() {
                kill.found_of_survivors_see += 1;
            }
        }
        bar.inc(1);
    }
    bar.finish_and_clear();
    let side = |size: usize| -> TeamSide {
        let rs = &runs[size - 1];
        let robot = &runs[0];
        let found = rs.iter().filter(|r| r.trial.found_by.is_some()).count();
        let visible = rs.iter().filter(|r| r.visible).count();
        TeamSide {
            agents: s.names(size - 1),
            found,
            visible,
            found_of_visible: rs
                .iter()
                .filter(|r| r.visible && r.trial.found_by.is_some())
                .count(),
            share_unseen: (rs.len() - visible) as f64 / rs.len() as f64,
            median_time_to_find_s: median(
                rs.iter()
                    .filter(|r| r.trial.found_by.is_some())
                    .map(|r| r.trial.elapsed_s)
                    .collect(),
            ),
            median_time_ratio_to_robot: median(
                rs.iter()
                    .zip(robot)
                    .filter(|(r, b)| r.trial.found_by.is_some() && b.trial.found_by.is_some())
                    .map(|(r, b)| r.trial.elapsed_s / b.trial.elapsed_s.max(1e-9))
                    .collect(),
            ),
        }
    };
    let by_size: Vec<SizeRow> = (1..=5)
        .map(|n| {
            let t = side(n);
            SizeRow {
                size: n,
                median_time_to_find_s: t.median_time_to_find_s,
                median_time_ratio_to_robot: t.median_time_ratio_to_robot,
                ideal_ratio: 1.0 / n as f64,
            }
        })
        .collect();
    let mut sizes = CsvFile::create(
        &a.out.join("team_size.csv"),
        &[
            "team_size",
            "median_time_to_find_s",
            "median_time_ratio_to_robot",
            "ideal_ratio",
        ],
    )?;
    for r in &by_size {
        sizes.row([
            r.size.to_string(),
            r.median_time_to_find_s
                .map_or_else(String::new, |v| format!("{v:.1}")),
            r.median_time_ratio_to_robot
                .map_or_else(String::new, |v| format!("{v:.3}")),
            format!("{:.3}", r.ideal_ratio),
        ])?;
    }
    sizes.finish()?;
    // The team's mean residual per second, for 1, 3 and 5 agents.
    let curve = |size: usize| -> Vec<(f64, f64)> {
        let rs = &runs[size - 1];
        let len = rs
            .iter()
            .map(|r| r.trial.residual_per_s.len())
            .max()
            .unwrap_or(1);
        (0..len)
            .map(|i| {
                let m = rs
                    .iter()
                    .map(|r| {
                        // A found search has nothing left to find.
                        r.trial.residual_per_s.get(i).copied().unwrap_or(
                            if r.trial.found_by.is_some() {
                                0.0
                            } else {
                                *r.trial.residual_per_s.last().unwrap_or(&1.0)
                            },
                        )
                    })
                    .sum::<f64>()
                    / rs.len() as f64;
                (i as f64, m)
            })
            .collect()
    };
    let curves = [curve(1), curve(3), curve(5)];
    let mut res = CsvFile::create(
        &a.out.join("residual.csv"),
        &[
            "step_s",
            "robot_mean_residual",
            "robot_two_ptz_mean_residual",
            "five_mean_residual",
        ],
    )?;
    let len = curves.iter().map(Vec::len).max().unwrap_or(0);
    let at = |c: &[(f64, f64)], i: usize| c.get(i).or(c.last()).map_or(1.0, |p| p.1);
    for i in 0..len {
        res.row([
            i.to_string(),
            format!("{:.6}", at(&curves[0], i)),
            format!("{:.6}", at(&curves[1], i)),
            format!("{:.6}", at(&curves[2], i)),
        ])?;
    }
    res.finish()?;
    crate::plot::line_plot(
        &a.out.join("residual.png"),
        &format!("{} / {}: team residual (Figure 6.13)", s.map.name, a.object),
        "time (s)",
        "mean residual",
        &[
            crate::plot::Series {
                name: "robot",
                rgb: [200, 40, 40],
                points: curves[0].clone(),
            },
            crate::plot::Series {
                name: "robot + 2 PTZ",
                rgb: [30, 140, 60],
                points: curves[1].clone(),
            },
            crate::plot::Series {
                name: "five agents",
                rgb: [30, 80, 200],
                points: curves[2].clone(),
            },
        ],
        0.1,
    )?;
    crate::plot::line_plot_range(
        &a.out.join("team_size.png"),
        "time to find against team size (ratio to the robot alone)",
        "team size",
        "median time ratio",
        &[
            crate::plot::Series {
                name: "measured",
                rgb: [30, 80, 200],
                points: by_size
                    .iter()
                    .filter_map(|r| r.median_time_ratio_to_robot.map(|v| (r.size as f64, v)))
                    .collect(),
            },
            crate::plot::Series {
                name: "ideal 1/N",
                rgb: [120, 120, 120],
                points: by_size
                    .iter()
                    .map(|r| (r.size as f64, r.ideal_ratio))
                    .collect(),
            },
        ],
        1.2,
        None,
    )?;
    let summary = Summary {
        map: s.map.name.clone(),
        object: a.object.clone(),
        trials: a.trials,
        seed: a.seed,
        res_m: a.res_m,
        robot: side(1),
        robot_and_two_ptz: side(3),
        five: side(5),
        by_size,
        kill,
        paper_humans_book_s: 109.0,
    };
    crate::summary::write(&a.out.join("summary.json"), &summary)?;
    println!(
        "multi-agent: {} / {}, {} placements at {} m",
        s.map.name, a.object, a.trials, a.res_m
    );
    for (name, t) in [
        ("robot alone", &summary.robot),
        ("robot + 2 PTZ", &summary.robot_and_two_ptz),
        ("five agents", &summary.five),
    ] {
        println!(
            "  {name}: found {}/{} ({} of the {} it sees; {:.0} % seen by none), median time to find {} s, {} × the robot's",
            t.found,
            a.trials,
            t.found_of_visible,
            t.visible,
            t.share_unseen * 100.0,
            js(&t.median_time_to_find_s),
            js(&t.median_time_ratio_to_robot)
        );
    }
    println!(
        "  kill one of three at a random moment: found {} of the {} the survivors can see ({} intents lapsed)",
        summary.kill.found_of_survivors_see, summary.kill.survivors_see, summary.kill.lapsed_intents
    );
    println!("  (paper: humans 109 s for the BOOK; not comparable in absolute, section 5.3.3)");
    println!("  wrote {}", a.out.display());
    Ok(())
}
