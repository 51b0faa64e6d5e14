//! `homeseek map …`: the installer's map. `check` validates a home map,
//! says what the cameras cannot see and where the robot cannot go, and
//! draws it as a PNG; `import-ros` turns a ROS `map_server` occupancy grid
//! (YAML and image, as a SLAM run saves them) into a home map's room and
//! obstacles.

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use homeseek_search::agent::AgentSpec;
use homeseek_search::map::HomeMap;
use homeseek_search::ros_map::{import, parse_yaml, ImportOptions};
use homeseek_search::survey::survey;
use homeseek_words::{counted, listed};

#[derive(Debug, clap::Subcommand)]
pub enum MapCmd {
    /// Validate a home map, say what no camera sees and where the robot
    /// cannot go, and draw it (`--png`).
    Check(CheckArgs),
    /// Make a home map from a ROS map_server occupancy grid (MAP.yaml and
    /// the image it names).
    ImportRos(ImportArgs),
}

#[derive(Debug, clap::Args)]
pub struct CheckArgs {
    /// The map: a file, or a shipped map's name (`lpr-1`).
    pub map: PathBuf,
    /// Draw it to this PNG.
    #[arg(long, value_name = "FILE")]
    pub png: Option<PathBuf>,
    /// The PTZ agent whose detection range bounds what a mount sees.
    #[arg(long, default_value = "ptz-evi-d100", value_name = "AGENT")]
    pub ptz: PathBuf,
    /// The robot agent whose base decides where it can go.
    #[arg(long, default_value = "robot-ubot5", value_name = "AGENT")]
    pub robot: PathBuf,
    /// Cell size of the survey, m.
    #[arg(long, default_value_t = 0.1)]
    pub res_m: f64,
}

#[derive(Debug, clap::Args)]
pub struct ImportArgs {
    /// The map_server YAML.
    pub yaml: PathBuf,
    /// Where to write the home map (TOML).
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// The map's name (default: the YAML's file stem).
    #[arg(long)]
    pub name: Option<String>,
    /// The room's height, and the obstacles', m.
    #[arg(long, default_value_t = 2.5)]
    pub height_m: f64,
    /// Unmapped cells are free floor (default: obstacles, so that the
    /// robot keeps to what the SLAM run saw).
    #[arg(long)]
    pub unknown_free: bool,
    /// Replace `--out` if it exists.
    #[arg(long)]
    pub force: bool,
}

pub fn run(cmd: &MapCmd) -> Result<()> {
    match cmd {
        MapCmd::Check(a) => check(a),
        MapCmd::ImportRos(a) => import_ros(a),
    }
}

fn check(a: &CheckArgs) -> Result<()> {
    let map = HomeMap::load(&a.map)?;
    let reach_m =
        match AgentSpec::load(&a.ptz).with_context(|| format!("--ptz {}", a.ptz.display()))? {
            AgentSpec::Ptz(p) => p.detection.zero_range_m,
            AgentSpec::Robot(_) => bail!("--ptz {}: a robot, not a PTZ camera", a.ptz.display()),
        };
    let radius_m = match AgentSpec::load(&a.robot)
        .with_context(|| format!("--robot {}", a.robot.display()))?
    {
        AgentSpec::Robot(r) => r.radius_m,
        AgentSpec::Ptz(_) => bail!("--robot {}: a PTZ camera, not a robot", a.robot.display()),
    };
    let s = survey(&map, a.res_m, reach_m, radius_m)?;
    let n = |v: usize, noun: &str| counted(v as u64, noun);
    let irregular = |v: usize, one: &str, many: &str| {
        if v == 1 {
            format!("1 {one}")
        } else {
            format!("{v} {many}")
        }
    };
    let furniture = irregular(
        map.furniture.len(),
        "piece of furniture",
        "pieces of furniture",
    );
    println!(
        "{}: {:.1} × {:.1} × {:.1} m; {}, {furniture} ({} with shelf levels), {}, {}, {}, priors for {}",
        map.name,
        map.room.width_m,
        map.room.depth_m,
        map.room.height_m,
        n(map.areas.len(), "room"),
        map.furniture.iter().filter(|f| !f.levels_m.is_empty()).count(),
        irregular(map.obstacles.len(), "wall or pillar", "walls and pillars"),
        n(map.lights.len(), "light"),
        n(map.camera_mounts.len(), "camera mount"),
        irregular(map.priors.len(), "class", "classes"),
    );
    if map.camera_mounts.is_empty() {
        println!("no camera mount: PTZ agents have nowhere to stand");
    } else if s.unseen.is_empty() {
        println!("every piece of furniture is seen by a camera mount (within {reach_m:.0} m)");
    } else {
        println!(
            "seen by no camera mount (within {reach_m:.0} m): {}",
            listed(&s.unseen)
        );
    }
    println!(
        "the robot (base radius {radius_m:.2} m) reaches {:.1} m² of floor{}",
        s.reachable_m2,
        // Less is a cell or two beside a corner.
        if s.pockets_m2 >= 0.1 {
            format!("; {:.1} m² of free floor is cut off from it", s.pockets_m2)
        } else {
            String::new()
        }
    );
    if let Some(png) = &a.png {
        homeseek_experiments::map_png::draw_map(png, &map, &s)?;
        println!("drawn to {}", png.display());
    }
    Ok(())
}

fn import_ros(a: &ImportArgs) -> Result<()> {
    if a.out.exists() && !a.force {
        bail!("{} exists; give --force to replace it", a.out.display());
    }
    if !(a.height_m.is_finite() && a.height_m > 0.0 && a.height_m <= 10.0) {
        bail!("--height-m {}: give a height from 0 to 10 m", a.height_m);
    }
    let text = std::fs::read_to_string(&a.yaml)
        .with_context(|| format!("reading {}", a.yaml.display()))?;
    let yaml = parse_yaml(&text, &a.yaml.display().to_string())?;
    let image = resolve(&a.yaml, &yaml.image);
    let (width, height, pixels) = read_grey(&image)?;
    let name = match &a.name {
        Some(n) => n.clone(),
        None => a.yaml.file_stem().map_or_else(
            || "imported".to_owned(),
            |s| s.to_string_lossy().into_owned(),
        ),
    };
    let got = import(
        &yaml,
        width,
        height,
        &pixels,
        &ImportOptions {
            name,
            room_height_m: a.height_m,
            obstacle_height_m: a.height_m,
            unknown_is_obstacle: !a.unknown_free,
        },
    )?;
    let tmp = a.out.with_extension("toml.tmp");
    std::fs::write(&tmp, &got.toml).with_context(|| format!("writing {}", tmp.display()))?;
    std::fs::rename(&tmp, &a.out).with_context(|| format!("writing {}", a.out.display()))?;
    let [free, occupied, unknown] = got.counts;
    println!(
        "{}: {:.1} × {:.1} m from {width} × {height} cells of {} m ({free} free, {occupied} occupied, {unknown} unknown{}); {} obstacles; written to {}",
        got.map.name,
        got.map.room.width_m,
        got.map.room.depth_m,
        yaml.resolution,
        if a.unknown_free { " as free" } else { " as obstacles" },
        got.map.obstacles.len(),
        a.out.display()
    );
    println!(
        "the robot's map frame: (x, y) there is {} here; add furniture, lights, camera mounts and priors, then `homeseek map check {}`",
        yaml.in_home_frame(),
        a.out.display()
    );
    Ok(())
}

/// The image a YAML names: relative to the YAML's folder.
fn resolve(yaml: &Path, image: &str) -> PathBuf {
    let p = Path::new(image);
    if p.is_absolute() {
        p.to_path_buf()
    } else {
        yaml.parent().unwrap_or(Path::new(".")).join(p)
    }
}

/// The image's grey pixels, top row first (PGM, PNG, … as OpenCV reads them).
fn read_grey(path: &Path) -> Result<(usize, usize, Vec<u8>)> {
    use opencv::prelude::*;
    let name = path.to_str().context("the image's path is not UTF-8")?;
    if !path.is_file() {
        bail!("{}: no such image (the YAML's `image`)", path.display());
    }
    let m = opencv::imgcodecs::imread(name, opencv::imgcodecs::IMREAD_GRAYSCALE)
        .with_context(|| format!("reading {}", path.display()))?;
    if m.empty() {
        bail!(
            "{}: not an image OpenCV reads (PGM, PNG, …)",
            path.display()
        );
    }
    let (w, h) = (m.cols() as usize, m.rows() as usize);
    let m = if m.is_continuous() { m } else { m.try_clone()? };
    let bytes = m.data_bytes()?.to_vec();
    if bytes.len() != w * h {
        bail!(
            "{}: {} bytes for {w} × {h} grey pixels",
            path.display(),
            bytes.len()
        );
    }
    Ok((w, h, bytes))
}
