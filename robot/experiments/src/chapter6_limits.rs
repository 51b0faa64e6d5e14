//! Chapter 6's experiments on teammates' limits (section 6.3.2),
//! regenerated: two robots of LPR-1, each handicapped in a way its own
//! planner is not told of, searched with the text's three strategies:
//!
//! - **S1**, independent: each plans on its own looks (messages off);
//! - **S2**, sharing: intents and looks shared (section 6.1);
//! - **S3**, sharing and compensating the teammates' learned limits
//!   (eq. 6.3 for viewpoint limits, eq. 6.7 for reliability limits).
//!
//! All three plan with the chapter-5 S2 utility (w = 0.6) as their base;
//! the planner's `Strategy` is not what the names refer to. S3's maps are
//! learned over 10 searches of S3 itself (learning after each, starting
//! from nothing), then frozen for every trial. A team residual comes from
//! an observer that fuses every look, also when the agents share nothing;
//! once the object is found the residual is 0.
//!
//! - **Figures 6.9–6.10**: robot B cannot enter the room east of x = 8 m (a
//!   closed gate its map lacks: it learns of it only by driving into it, and
//!   forgets it with the next search). Median time to a team residual of
//!   0.1; target S3 < S2 < S1, the spread reported (Figure 6.10's standard
//!   deviations).
//! - **Figures 6.11–6.12**: robot A's detector, in the couch's east end,
//!   detects with `P_d × 0.2` of what its model says (a place holding at most
//!   15 % of the prior's mass). Targets: S3's median time to find an object
//!   placed there at most 0.7 × S2's, and S3 no worse than S2 over all
//!   placements.
//!
//! The object is the phone: the uBot-5 sees 99.8 % of its prior in LPR-1,
//! where it sees only 68 % of the book's (the top shelves are above its
//! reach), so a team residual of 0.1 is reachable.
//!
//! With `--sweep`, S3 is learned and run again for each setting of the
//! parameters the text leaves open (the two α and the kernel widths).

use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};

use homeseek_search::agent::{AgentSpec, RobotAgent, RobotSpec, SearchAgent};
use homeseek_search::grid::{Grid, Place};
use homeseek_search::limits::{Learned, LimitKinds, LimitParams};
use homeseek_search::look::Scene;
use homeseek_search::map::HomeMap;
use homeseek_search::team::{member_name, simulate, Handicap, TeamOptions, TeamTrial};
use indicatif::{ProgressBar, ProgressStyle};
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use serde::Serialize;

use crate::csv_out::CsvFile;
use crate::error::{refuse, During, Result};
use crate::multi_agent::MultiAgentArgs;
use crate::plot::{line_plot_range, Series};
use crate::summary::js;

/// Searches S3 learns from before its maps are frozen.
pub const LEARNING_SEARCHES: u32 = 10;
/// Figure 6.9's level of the team residual.
pub const RESIDUAL_LEVEL: f64 = 0.1;
/// Robot B's gate: it cannot enter the room east of this, metres.
pub const GATE_X_M: f64 = 8.0;
/// Robot A's detector's true `P_d` in the couch's east end over its model's.
pub const PD_FACTOR: f64 = 0.2;
/// The handicapped region may hold at most this share of the prior.
pub const REGION_MASS_MAX: f64 = 0.15;
/// Figure 6.11's target: S3's median time in the region over S2's.
pub const REGION_RATIO_TARGET: f64 = 0.7;
/// The object the two robots look for (see the module's documentation).
pub const OBJECT: &str = "phone";

/// Which pair of figures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LimitFigure {
    /// Figures 6.9–6.10: viewpoint limits (robot B's gate).
    Viewpoint,
    /// Figures 6.11–6.12: reliability limits (robot A's blind couch end).
    Reliability,
}

/// The text's three strategies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum S {
    S1,
    S2,
    S3,
}

const STRATEGIES: [S; 3] = [S::S1, S::S2, S::S3];

impl S {
    fn name(self) -> &'static str {
        match self {
            S::S1 => "S1",
            S::S2 => "S2",
            S::S3 => "S3",
        }
    }
}

/// One strategy's results over the trials.
#[derive(Debug, Serialize)]
pub struct StrategySide {
    /// S1, S2 or S3.
    pub strategy: &'static str,
    /// What it is.
    pub about: &'static str,
    /// Trials that reached the measure (the level, or the find).
    pub reached: usize,
    /// Median seconds to it; trials that never reached it count as later
    /// than any that did (`None` when half or more never did).
    pub median_s: Option<f64>,
    /// First and third quartiles, seconds, likewise.
    pub p25_s: Option<f64>,
    pub p75_s: Option<f64>,
    /// Mean and standard deviation over the trials that reached it.
    pub mean_s: Option<f64>,
    pub sd_s: Option<f64>,
    /// Found by the team.
    pub found: usize,
    /// Moves robot B ended at the gate, over all trials.
    pub blocked_moves: usize,
}

/// What S3 learned before it was frozen.
#[derive(Debug, Serialize)]
pub struct LearnedSide {
    pub searches: u64,
    /// Learning searches that found the object.
    pub found: usize,
    /// Learning searches whose object lay in the handicapped region
    /// (Figure 6.11 only).
    pub in_region: Option<usize>,
    /// Agents with a reach map, and with a reliability map.
    pub reach_of: Vec<String>,
    pub obs_of: Vec<String>,
    /// Share of robot A's reliability map's weight inside the region.
    pub a_obs_in_region: Option<f64>,
}

/// The parameters of eq. 6.2 and 6.6 and the kernels.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct ParamsSide {
    pub reach_alpha: f64,
    pub obs_alpha: f64,
    pub reach_sigma_of_field: f64,
    pub obs_sigma_m: f64,
}

impl From<LimitParams> for ParamsSide {
    fn from(p: LimitParams) -> Self {
        Self {
            reach_alpha: p.reach_alpha,
            obs_alpha: p.obs_alpha,
            reach_sigma_of_field: p.reach_sigma_of_field,
            obs_sigma_m: p.obs_sigma_m,
        }
    }
}

/// One row of the sweep: S3 learned and run with other parameters.
#[derive(Debug, Serialize)]
pub struct SweepRow {
    pub params: ParamsSide,
    /// S3's median seconds (in the region, for Figure 6.11).
    pub median_s: Option<f64>,
    /// Over all placements (Figure 6.11 only).
    pub overall_median_s: Option<f64>,
}

/// `fig-6-9-summary.json` and `fig-6-11-summary.json`.
#[derive(Debug, Serialize)]
pub struct LimitsSummary {
    pub figure: &'static str,
    pub map: String,
    pub object: &'static str,
    pub robot: String,
    /// The handicap, in words.
    pub handicap: String,
    /// What is measured, in words.
    pub measure: &'static str,
    pub trials: u32,
    pub seed: u64,
    pub res_m: f64,
    pub limit_s: f64,
    pub params: ParamsSide,
    pub learned: LearnedSide,
    /// The three strategies (in the region, for Figure 6.11).
    pub strategies: Vec<StrategySide>,
    /// Figure 6.11: the three over placements from the whole prior.
    pub overall: Option<Vec<StrategySide>>,
    /// Figure 6.11: the region's share of the prior.
    pub region_prior_mass: Option<f64>,
    /// S3's median over S2's (in the region, for Figure 6.11).
    pub s3_over_s2: Option<f64>,
    /// S2's median over S1's.
    pub s2_over_s1: Option<f64>,
    /// The targets, in words, and whether each was met.
    pub targets: Vec<(String, bool)>,
    pub met: bool,
    pub sweep: Vec<SweepRow>,
}

/// The two robots, the map and what is fixed for the figure.
struct Setting {
    which: LimitFigure,
    map: HomeMap,
    grid: Grid,
    scene: Scene,
    prior: Vec<f64>,
    /// The prior restricted to the region (Figure 6.11).
    region_prior: Vec<f64>,
    region: Vec<bool>,
    /// The region's share of the prior.
    region_mass: f64,
    robot: RobotSpec,
    limit_s: f64,
}

/// One placement: the object's cell, the robots' starts, the looks' seed.
#[derive(Debug, Clone, Copy)]
struct Placement {
    target: usize,
    starts: [(f64, f64); 2],
    look_seed: u64,
}

impl Setting {
    fn new(a: &MultiAgentArgs, which: LimitFigure) -> Result<Self> {
        let map = HomeMap::load(&a.map)?;
        let AgentSpec::Robot(robot) = AgentSpec::load(&a.robot)? else {
            refuse!("--robot must be a robot's agent file");
        };
        let grid = Grid::new(&map, a.res_m)?;
        let prior = grid.prior(&map, OBJECT)?;
        let lights = vec![true; map.lights.len()];
        let scene = Scene::new(&grid, &map, &lights);
        let region: Vec<bool> = match which {
            LimitFigure::Viewpoint => vec![false; grid.len()],
            LimitFigure::Reliability => {
                let Some(couch) = map.furniture.iter().position(|f| f.name == "couch") else {
                    refuse!("{} has no furniture named couch", map.name);
                };
                let f = &map.furniture[couch];
                let half_x = f.x_m + f.w_m / 2.0;
                (0..grid.len())
                    .map(|k| grid.place(k) == Place::On(couch as u16) && grid.point(k)[0] >= half_x)
                    .collect()
            }
        };
        let mass: f64 = (0..grid.len())
            .filter(|k| region[*k])
            .map(|k| prior[k])
            .sum();
        if which == LimitFigure::Reliability && !(mass > 0.0 && mass <= REGION_MASS_MAX) {
            refuse!(
                "the couch's east end holds {mass:.3} of the {OBJECT}'s prior: Figure 6.11 needs more than 0 and at most {REGION_MASS_MAX}"
            );
        }
        if which == LimitFigure::Viewpoint && map.room.width_m <= GATE_X_M + 1.0 {
            refuse!(
                "{} is {} m wide: Figure 6.9's gate stands at x = {GATE_X_M} m",
                map.name,
                map.room.width_m
            );
        }
        let region_prior = if mass > 0.0 {
            (0..grid.len())
                .map(|k| if region[k] { prior[k] / mass } else { 0.0 })
                .collect()
        } else {
            Vec::new()
        };
        Ok(Self {
            which,
            map,
            grid,
            scene,
            prior,
            region_prior,
            region,
            region_mass: mass,
            robot,
            limit_s: a.limit_s,
        })
    }

    /// A placement from `prior`, the robots placed at random (robot B west
    /// of the gate in Figure 6.9, so that the gate stands between it and
    /// the east).
    fn place(&self, prior: &[f64], rng: &mut Xoshiro256PlusPlus) -> Result<Placement> {
        let target = Grid::sample(prior, rng.random::<f64>());
        let r = self.robot.radius_m;
        let Some(a) = self.map.free_spot(r, rng) else {
            refuse!("{} has no free place for a robot", self.map.name);
        };
        let b = (0..1000)
            .filter_map(|_| self.map.free_spot(r, rng))
            .find(|(x, _)| self.which == LimitFigure::Reliability || *x < GATE_X_M - 2.0 * r);
        let Some(b) = b else {
            refuse!("{} has no free place west of the gate", self.map.name);
        };
        Ok(Placement {
            target,
            starts: [a, b],
            look_seed: rng.random::<u64>(),
        })
    }

    /// Robot A and robot B at `starts`, B behind its gate in Figure 6.9.
    fn team(&self, starts: [(f64, f64); 2]) -> Result<Vec<Box<dyn SearchAgent + Send>>> {
        let lights = vec![true; self.map.lights.len()];
        let robot = |(x, y): (f64, f64)| {
            RobotAgent::new(self.robot.clone(), &self.map, &self.grid, &lights, x, y)
        };
        let a = robot(starts[0])?;
        let mut b = robot(starts[1])?;
        if self.which == LimitFigure::Viewpoint {
            b = b.with_unmapped_obstacle([
                GATE_X_M,
                0.0,
                self.map.room.width_m,
                self.map.room.depth_m,
            ])?;
        }
        Ok(vec![Box::new(a), Box::new(b)])
    }

    fn kinds(&self) -> LimitKinds {
        match self.which {
            LimitFigure::Viewpoint => LimitKinds::Viewpoint,
            LimitFigure::Reliability => LimitKinds::Reliability,
        }
    }

    /// The options of strategy `s`, S3's terms from `learned`.
    fn options(&self, s: S, learned: &Learned, p: &LimitParams) -> TeamOptions {
        let names = [member_name(0), member_name(1)];
        let limits = match s {
            S::S3 => (0..2)
                .map(|i| learned.term_of(&names[i], &[names[1 - i].as_str()], p, self.kinds()))
                .collect(),
            _ => Vec::new(),
        };
        TeamOptions {
            limit_s: self.limit_s,
            alone: s == S::S1,
            limits,
            handicap: (self.which == LimitFigure::Reliability).then(|| Handicap {
                member: 0,
                cells: self.region.clone(),
                pd_factor: PD_FACTOR,
            }),
            ..TeamOptions::default()
        }
    }

    fn run(&self, p: &Placement, opts: &TeamOptions) -> Result<TeamTrial> {
        let mut team = self.team(p.starts)?;
        Ok(simulate(
            &self.grid,
            &self.scene,
            &self.prior,
            &mut team,
            Some(p.target),
            p.look_seed,
            opts,
        ))
    }

    /// S3's 10 learning searches, learning after each; returns what was
    /// learned and how many found the object and lay in the region.
    fn learn(&self, seed: u64, p: &LimitParams) -> Result<(Learned, usize, usize)> {
        let mut learned = Learned::new(&self.map.name, &self.grid);
        let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed ^ 0x006c_6561_726e);
        let (mut found, mut in_region) = (0, 0);
        for _ in 0..LEARNING_SEARCHES {
            let place = self.place(&self.prior, &mut rng)?;
            in_region += usize::from(self.region[place.target]);
            let trial = self.run(&place, &self.options(S::S3, &learned, p))?;
            let finder = trial.found_by.map(member_name);
            found += usize::from(finder.is_some());
            learned.learn(
                &self.grid,
                &self.scene,
                &trial.log,
                finder.as_deref().map(|f| (f, place.target)),
                p,
            );
        }
        Ok((learned, found, in_region))
    }

    /// The measure of one trial: seconds to the team residual level
    /// (Figure 6.9) or to the find (Figure 6.11); `None` if never.
    fn measure(&self, t: &TeamTrial) -> Option<f64> {
        match self.which {
            LimitFigure::Viewpoint => {
                if t.found_by.is_some() {
                    let before = t.residual_per_s.iter().position(|r| *r <= RESIDUAL_LEVEL);
                    Some(before.map_or(t.elapsed_s, |s| (s as f64).min(t.elapsed_s)))
                } else {
                    t.residual_per_s
                        .iter()
                        .position(|r| *r <= RESIDUAL_LEVEL)
                        .map(|s| s as f64)
                }
            }
            LimitFigure::Reliability => t.found_by.is_some().then_some(t.elapsed_s),
        }
    }

    /// The team residual at each whole second to the limit: 0 once found,
    /// the last value once the team stopped.
    fn curve(&self, t: &TeamTrial) -> Vec<f64> {
        let n = self.limit_s.ceil() as usize + 1;
        let mut c = t.residual_per_s.clone();
        c.truncate(n);
        let tail = if t.found_by.is_some() {
            0.0
        } else {
            c.last().copied().unwrap_or(1.0)
        };
        if t.found_by.is_some() {
            let from = (t.elapsed_s.ceil() as usize).min(c.len());
            c.truncate(from.max(1));
        }
        c.resize(n, tail);
        c
    }
}

/// Runs `f` on `0..n` over the machine's cores, the results in order.
fn par_map<T: Send>(n: usize, f: impl Fn(usize) -> T + Sync) -> Vec<T> {
    let workers = std::thread::available_parallelism()
        .map_or(1, std::num::NonZeroUsize::get)
        .clamp(1, n.max(1));
    let next = AtomicUsize::new(0);
    let mut out: Vec<(usize, T)> = std::thread::scope(|s| {
        let handles: Vec<_> = (0..workers)
            .map(|_| {
                s.spawn(|| {
                    let mut mine = Vec::new();
                    loop {
                        let k = next.fetch_add(1, Ordering::Relaxed);
                        if k >= n {
                            return mine;
                        }
                        mine.push((k, f(k)));
                    }
                })
            })
            .collect();
        handles
            .into_iter()
            .flat_map(|h| h.join().expect("an experiment worker panicked"))
            .collect()
    });
    out.sort_by_key(|(k, _)| *k);
    out.into_iter().map(|(_, t)| t).collect()
}

/// The median and quartiles of `v`, those never reached counting as later
/// than any that were.
fn quantile(v: &[Option<f64>], q: f64) -> Option<f64> {
    let mut reached: Vec<f64> = v.iter().flatten().copied().collect();
    reached.sort_by(f64::total_cmp);
    if v.is_empty() {
        return None;
    }
    let at = q * (v.len() - 1) as f64;
    let (lo, hi) = (at.floor() as usize, at.ceil() as usize);
    let (a, b) = (reached.get(lo)?, reached.get(hi)?);
    Some(a + (b - a) * (at - lo as f64))
}

fn side(s: S, trials: &[TeamTrial], measures: &[Option<f64>]) -> StrategySide {
    let reached: Vec<f64> = measures.iter().flatten().copied().collect();
    let mean = (!reached.is_empty()).then(|| reached.iter().sum::<f64>() / reached.len() as f64);
    let sd = mean.map(|m| {
        (reached.iter().map(|x| (x - m).powi(2)).sum::<f64>() / reached.len() as f64).sqrt()
    });
    StrategySide {
        strategy: s.name(),
        about: match s {
            S::S1 => "independent: each plans on its own looks",
            S::S2 => "sharing intents and looks",
            S::S3 => "sharing, compensating the teammate's learned limits",
        },
        reached: reached.len(),
        median_s: quantile(measures, 0.5),
        p25_s: quantile(measures, 0.25),
        p75_s: quantile(measures, 0.75),
        mean_s: mean,
        sd_s: sd,
        found: trials.iter().filter(|t| t.found_by.is_some()).count(),
        blocked_moves: trials.iter().map(|t| t.blocked.iter().sum::<usize>()).sum(),
    }
}

/// One evaluation: every strategy over the same placements.
struct Eval {
    /// trials[strategy][trial]
    trials: Vec<Vec<TeamTrial>>,
    measures: Vec<Vec<Option<f64>>>,
}

fn evaluate(
    s: &Setting,
    places: &[Placement],
    strategies: &[S],
    learned: &Learned,
    p: &LimitParams,
    bar: &ProgressBar,
) -> Result<Eval> {
    let jobs = places.len() * strategies.len();
    let runs = par_map(jobs, |k| {
        let (t, st) = (k / strategies.len(), strategies[k % strategies.len()]);
        let r = s.run(&places[t], &s.options(st, learned, p));
        bar.inc(1);
        r
    });
    let mut trials: Vec<Vec<TeamTrial>> = strategies.iter().map(|_| Vec::new()).collect();
    for (k, r) in runs.into_iter().enumerate() {
        trials[k % strategies.len()].push(r?);
    }
    let measures = trials
        .iter()
        .map(|ts| ts.iter().map(|t| s.measure(t)).collect())
        .collect();
    Ok(Eval { trials, measures })
}

/// Mean and standard deviation of a strategy's residual curves, each a
/// point per second.
struct Curves {
    mean: Vec<(f64, f64)>,
    sd: Vec<(f64, f64)>,
}

/// Mean and standard deviation of the curves at each second.
fn mean_sd(curves: &[Vec<f64>]) -> Curves {
    let n = curves.first().map_or(0, Vec::len);
    let k = curves.len().max(1) as f64;
    let mut mean = Vec::with_capacity(n);
    let mut sd = Vec::with_capacity(n);
    for t in 0..n {
        let m = curves.iter().map(|c| c[t]).sum::<f64>() / k;
        let v = curves.iter().map(|c| (c[t] - m).powi(2)).sum::<f64>() / k;
        mean.push((t as f64, m));
        sd.push((t as f64, v.sqrt()));
    }
    Curves { mean, sd }
}

const RGB: [[u8; 3]; 3] = [[200, 40, 40], [30, 80, 200], [20, 150, 60]];

/// Figures 6.9–6.10 or 6.11–6.12.
pub fn figure(a: &MultiAgentArgs, which: LimitFigure, sweep: bool) -> Result<()> {
    let s = Setting::new(a, which)?;
    let (fig, fig_sd) = match which {
        LimitFigure::Viewpoint => ("6.9", "6.10"),
        LimitFigure::Reliability => ("6.11", "6.12"),
    };
    let stem = fig.replace('.', "-");
    std::fs::create_dir_all(&a.out).during(|| format!("creating {}", a.out.display()))?;
    let params = LimitParams::default();
    let mut setup = Xoshiro256PlusPlus::seed_from_u64(a.seed.wrapping_mul(0x6_9000_0001));
    let places: Vec<Placement> = (0..a.trials)
        .map(|_| s.place(&s.prior, &mut setup))
        .collect::<Result<_>>()?;
    let region_places: Vec<Placement> = if which == LimitFigure::Reliability {
        (0..a.trials)
            .map(|_| s.place(&s.region_prior, &mut setup))
            .collect::<Result<_>>()?
    } else {
        Vec::new()
    };
    let sweep_params = if sweep { sweep_of(which) } else { Vec::new() };
    let sets = 1 + usize::from(which == LimitFigure::Reliability);
    let total = u64::from(LEARNING_SEARCHES) * (1 + sweep_params.len()) as u64
        + (a.trials as usize * 3 * sets + sweep_params.len() * a.trials as usize * sets) as u64;
    let bar = ProgressBar::new(total);
    bar.set_style(ProgressStyle::with_template(
        "searches {bar:40} {pos}/{len} {elapsed}",
    )?);
    let (learned, learn_found, learn_in_region) = s.learn(a.seed, &params)?;
    bar.inc(u64::from(LEARNING_SEARCHES));
    // The measured set: the region's placements for Figure 6.11.
    let main_places = if which == LimitFigure::Reliability {
        &region_places
    } else {
        &places
    };
    let main = evaluate(&s, main_places, &STRATEGIES, &learned, &params, &bar)?;
    let overall = if which == LimitFigure::Reliability {
        Some(evaluate(&s, &places, &STRATEGIES, &learned, &params, &bar)?)
    } else {
        None
    };
    let mut sweep_rows = Vec::new();
    for p in &sweep_params {
        let (l, _, _) = s.learn(a.seed, p)?;
        bar.inc(u64::from(LEARNING_SEARCHES));
        let m = evaluate(&s, main_places, &[S::S3], &l, p, &bar)?;
        let o = if which == LimitFigure::Reliability {
            Some(evaluate(&s, &places, &[S::S3], &l, p, &bar)?)
        } else {
            None
        };
        sweep_rows.push(SweepRow {
            params: (*p).into(),
            median_s: quantile(&m.measures[0], 0.5),
            overall_median_s: o.and_then(|o| quantile(&o.measures[0], 0.5)),
        });
    }
    bar.finish_and_clear();
    // Files: one row per trial and strategy, the curves, the plots.
    let mut rows = CsvFile::create(
        &a.out.join(format!("fig-{stem}.csv")),
        &[
            "set",
            "trial",
            "strategy",
            "target",
            "in_region",
            "found_by",
            "time_s",
            "measure_s",
            "looks",
            "blocked_moves",
        ],
    )?;
    let mut sets_out: Vec<(&str, &Eval, &[Placement])> = vec![(
        if which == LimitFigure::Reliability {
            "region"
        } else {
            "all"
        },
        &main,
        main_places,
    )];
    if let Some(o) = &overall {
        sets_out.push(("all", o, &places));
    }
    for (set, e, ps) in &sets_out {
        for (si, st) in STRATEGIES.iter().enumerate() {
            for (t, trial) in e.trials[si].iter().enumerate() {
                rows.row([
                    (*set).to_owned(),
                    t.to_string(),
                    st.name().to_owned(),
                    ps[t].target.to_string(),
                    s.region[ps[t].target].to_string(),
                    trial.found_by.map_or_else(String::new, member_name),
                    format!("{:.1}", trial.elapsed_s),
                    e.measures[si][t].map_or_else(String::new, |v| format!("{v:.1}")),
                    trial.looks.iter().sum::<usize>().to_string(),
                    trial.blocked.iter().sum::<usize>().to_string(),
                ])?;
            }
        }
    }
    rows.finish()?;
    let curves: Vec<Curves> = main
        .trials
        .iter()
        .map(|ts| mean_sd(&ts.iter().map(|t| s.curve(t)).collect::<Vec<_>>()))
        .collect();
    let mut c = CsvFile::create(
        &a.out.join(format!("fig-{stem}-residual.csv")),
        &[
            "t_s", "S1_mean", "S1_sd", "S2_mean", "S2_sd", "S3_mean", "S3_sd",
        ],
    )?;
    for t in 0..curves[0].mean.len() {
        let mut row = vec![t.to_string()];
        for c in &curves {
            row.push(format!("{:.5}", c.mean[t].1));
            row.push(format!("{:.5}", c.sd[t].1));
        }
        c.row(row)?;
    }
    c.finish()?;
    let title = match which {
        LimitFigure::Viewpoint => "two robots, B kept west of x = 8 m",
        LimitFigure::Reliability => "two robots, A half-blind at the couch's east end",
    };
    let x_end = curves
        .iter()
        .flat_map(|c| c.mean.iter().find(|p| p.1 <= 1e-3).map(|p| p.0))
        .fold(60.0f64, f64::max)
        .min(s.limit_s);
    let cut = |v: &[(f64, f64)]| v.iter().copied().filter(|p| p.0 <= x_end).collect();
    let series = |pick: fn(&Curves) -> &Vec<(f64, f64)>| {
        STRATEGIES
            .iter()
            .zip(&curves)
            .zip(RGB)
            .map(|((st, c), rgb)| Series {
                name: st.name(),
                rgb,
                points: cut(pick(c)),
            })
            .collect::<Vec<_>>()
    };
    line_plot_range(
        &a.out.join(format!("fig-{stem}.png")),
        &format!("{}: {title}, mean team residual (Figure {fig})", s.map.name),
        "time (s)",
        "team residual",
        &series(|c| &c.mean),
        1.0,
        (which == LimitFigure::Viewpoint).then_some(RESIDUAL_LEVEL),
    )?;
    let sd_max = curves
        .iter()
        .flat_map(|c| c.sd.iter().map(|p| p.1))
        .fold(0.05f64, f64::max);
    line_plot_range(
        &a.out.join(format!("fig-{}.png", fig_sd.replace('.', "-"))),
        &format!(
            "{}: standard deviation of the team residual (Figure {fig_sd})",
            s.map.name
        ),
        "time (s)",
        "standard deviation",
        &series(|c| &c.sd),
        sd_max * 1.1,
        None,
    )?;
    // The summary and the targets.
    let sides: Vec<StrategySide> = STRATEGIES
        .iter()
        .enumerate()
        .map(|(i, st)| side(*st, &main.trials[i], &main.measures[i]))
        .collect();
    let overall_sides: Option<Vec<StrategySide>> = overall.as_ref().map(|o| {
        STRATEGIES
            .iter()
            .enumerate()
            .map(|(i, st)| side(*st, &o.trials[i], &o.measures[i]))
            .collect()
    });
    let ratio = |x: Option<f64>, y: Option<f64>| match (x, y) {
        (Some(x), Some(y)) if y > 0.0 => Some(x / y),
        _ => None,
    };
    let s3_over_s2 = ratio(sides[2].median_s, sides[1].median_s);
    let s2_over_s1 = ratio(sides[1].median_s, sides[0].median_s);
    let targets: Vec<(String, bool)> = match which {
        LimitFigure::Viewpoint => vec![
            (
                "S3 < S2 in median time to team residual 0.1".into(),
                s3_over_s2.is_some_and(|r| r < 1.0),
            ),
            (
                "S2 < S1 in median time to team residual 0.1".into(),
                s2_over_s1.is_some_and(|r| r < 1.0),
            ),
        ],
        LimitFigure::Reliability => {
            let all = overall_sides.as_ref().expect("Figure 6.11 has both sets");
            vec![
                (
                    format!(
                        "S3's median time to find in the region at most {REGION_RATIO_TARGET} × S2's"
                    ),
                    s3_over_s2.is_some_and(|r| r <= REGION_RATIO_TARGET),
                ),
                (
                    "S3 no worse than S2 in median time to find over all placements".into(),
                    match (all[2].median_s, all[1].median_s) {
                        (Some(s3), Some(s2)) => s3 <= s2,
                        _ => false,
                    },
                ),
            ]
        }
    };
    let a_obs_in_region = learned.obs.get(&member_name(0)).and_then(|m| {
        let total: f64 = m.sum.iter().sum();
        (total > 0.0).then(|| {
            m.sum
                .iter()
                .enumerate()
                .filter(|(k, _)| s.region[*k])
                .map(|(_, v)| v)
                .sum::<f64>()
                / total
        })
    });
    let summary = LimitsSummary {
        figure: fig,
        map: s.map.name.clone(),
        object: OBJECT,
        robot: s.robot.name.clone(),
        handicap: match which {
            LimitFigure::Viewpoint => format!(
                "robot B ({}) cannot enter x > {GATE_X_M} m: a closed gate its map lacks",
                member_name(1)
            ),
            LimitFigure::Reliability => format!(
                "robot A ({})'s detector has P_d × {PD_FACTOR} on the couch's east end, unknown to its model",
                member_name(0)
            ),
        },
        measure: match which {
            LimitFigure::Viewpoint => "seconds to a team residual of 0.1 (0 once found)",
            LimitFigure::Reliability => "seconds to the find",
        },
        trials: a.trials,
        seed: a.seed,
        res_m: a.res_m,
        limit_s: a.limit_s,
        params: params.into(),
        learned: LearnedSide {
            searches: learned.searches,
            found: learn_found,
            in_region: (which == LimitFigure::Reliability).then_some(learn_in_region),
            reach_of: learned.reach.keys().cloned().collect(),
            obs_of: learned.obs.keys().cloned().collect(),
            a_obs_in_region,
        },
        strategies: sides,
        overall: overall_sides,
        region_prior_mass: (which == LimitFigure::Reliability).then_some(s.region_mass),
        s3_over_s2,
        s2_over_s1,
        met: targets.iter().all(|t| t.1),
        targets,
        sweep: sweep_rows,
    };
    crate::summary::write(&a.out.join(format!("fig-{stem}-summary.json")), &summary)?;
    print(&summary, &a.out);
    Ok(())
}

/// The settings the sweep tries: for Figure 6.9 the α of eq. 6.2 and the
/// reach kernel, for Figure 6.11 the α of eq. 6.6 and the reliability
/// kernel; the other two at their defaults.
fn sweep_of(which: LimitFigure) -> Vec<LimitParams> {
    let d = LimitParams::default();
    let mut out = Vec::new();
    match which {
        LimitFigure::Viewpoint => {
            for reach_alpha in [0.5, 1.0] {
                for reach_sigma_of_field in [0.25, 0.5, 1.0] {
                    out.push(LimitParams {
                        reach_alpha,
                        reach_sigma_of_field,
                        ..d
                    });
                }
            }
        }
        LimitFigure::Reliability => {
            for obs_alpha in [0.5, 1.0, 2.0] {
                for obs_sigma_m in [0.15, 0.3, 0.6] {
                    out.push(LimitParams {
                        obs_alpha,
                        obs_sigma_m,
                        ..d
                    });
                }
            }
        }
    }
    out
}

fn print(s: &LimitsSummary, out: &Path) {
    println!(
        "Figure {}: {} in {}, looking for the {}; {} trials at {} m, S3 learned over {} searches ({} found{})",
        s.figure,
        s.handicap,
        s.map,
        s.object,
        s.trials,
        s.res_m,
        s.learned.searches,
        s.learned.found,
        s.learned
            .in_region
            .map_or_else(String::new, |n| format!(", {n} in the region"))
    );
    let table = |label: &str, sides: &[StrategySide]| {
        println!("  {label} ({}):", s.measure);
        for x in sides {
            println!(
                "    {}: median {} s (quartiles {} – {}), mean {} ± {} s over the {} that reached it, found {}, blocked moves {}",
                x.strategy,
                js(&x.median_s.map(|v| (v * 10.0).round() / 10.0)),
                js(&x.p25_s.map(|v| (v * 10.0).round() / 10.0)),
                js(&x.p75_s.map(|v| (v * 10.0).round() / 10.0)),
                js(&x.mean_s.map(|v| (v * 10.0).round() / 10.0)),
                js(&x.sd_s.map(|v| (v * 10.0).round() / 10.0)),
                x.reached,
                x.found,
                x.blocked_moves
            );
        }
    };
    table(
        if s.overall.is_some() {
            "placed in the region"
        } else {
            "placed from the prior"
        },
        &s.strategies,
    );
    if let Some(o) = &s.overall {
        table("placed from the whole prior", o);
    }
    println!(
        "  S3/S2 {}, S2/S1 {}",
        js(&s.s3_over_s2.map(|v| (v * 1000.0).round() / 1000.0)),
        js(&s.s2_over_s1.map(|v| (v * 1000.0).round() / 1000.0))
    );
    for (t, met) in &s.targets {
        println!("  {t}: {}", if *met { "met" } else { "missed" });
    }
    for r in &s.sweep {
        println!(
            "  sweep α_reach {} σ_reach {} α_obs {} σ_obs {} m: S3 median {} s{}",
            r.params.reach_alpha,
            r.params.reach_sigma_of_field,
            r.params.obs_alpha,
            r.params.obs_sigma_m,
            js(&r.median_s.map(|v| (v * 10.0).round() / 10.0)),
            r.overall_median_s
                .map_or_else(String::new, |v| format!(", over all {:.1} s", v))
        );
    }
    println!("  wrote {}", out.display());
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quartiles_count_what_never_reached_as_later_than_all() {
        let v = [Some(3.0), None, Some(1.0), Some(2.0), None];
        assert_eq!(quantile(&v, 0.5), Some(3.0));
        assert_eq!(quantile(&v, 0.25), Some(2.0));
        assert_eq!(quantile(&v, 0.75), None);
        assert_eq!(quantile(&[], 0.5), None);
    }

    #[test]
    fn work_shared_over_threads_comes_back_in_order() {
        let v = par_map(37, |k| k * k);
        assert_eq!(v, (0..37).map(|k| k * k).collect::<Vec<_>>());
    }
}
