//! A ROS `map_server` occupancy grid (the YAML beside a PGM that a SLAM
//! run saves, e.g. `ros2 run nav2_map_server map_saver_cli`) as a home
//! map: the grid's extent is the room, its occupied cells (and, by
//! default, its unknown ones) become `[[obstacle]]` boxes, merged greedily
//! into rectangles. Furniture, lights, mounts and priors are the
//! installer's to add.
//!
//! **Frames.** The home frame's origin is the grid's lower-left corner, so
//! a point (x, y) of the robot's `map` frame is (x − origin_x, y − origin_y)
//! in the home frame (`origin` of the YAML; its yaw must be 0, since a
//! home map's boxes lie along its axes). The written file says so at its
//! top.
//!
//! Pure: the caller reads the files (the image with any PGM reader).

use thiserror::Error;

use crate::map::HomeMap;

/// Why a ROS map could not be imported; each names the field or value.
#[derive(Debug, Error, PartialEq)]
pub enum RosMapError {
    /// A line of the YAML is not `key: value`, or a value is not what the
    /// key takes.
    #[error("{file}: line {line}: {reason}")]
    Yaml {
        /// The YAML file.
        file: String,
        /// Its line, from 1.
        line: usize,
        /// What is wrong.
        reason: String,
    },
    /// A value is out of range or missing.
    #[error("{file}: `{key}`: {reason}")]
    Field {
        /// The YAML file.
        file: String,
        /// The key.
        key: String,
        /// What is wrong.
        reason: String,
    },
    /// The image does not fit the YAML or the home map's limits.
    #[error("the map's image: {0}")]
    Image(String),
    /// The map made from the grid is not a valid home map (a bug, said as
    /// the map loader says it).
    #[error("the imported map: {0}")]
    Map(String),
}

/// How a pixel is read (`mode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Occupied, free or unknown by the thresholds (the default).
    Trinary,
    /// The same thresholds (a scaled probability in between counts as unknown here).
    Scale,
    /// The pixel is the occupancy in percent (0–100); anything else is unknown.
    Raw,
}

/// The `map_server` YAML.
#[derive(Debug, Clone, PartialEq)]
pub struct RosMapYaml {
    /// The image's file name, relative to the YAML.
    pub image: String,
    /// Metres a cell.
    pub resolution: f64,
    /// The lower-left pixel's pose in the robot's map frame: x, y (m), yaw (rad).
    pub origin: [f64; 3],
    /// Whether white is occupied.
    pub negate: bool,
    /// Above this probability a cell is occupied.
    pub occupied_thresh: f64,
    /// Below this one it is free.
    pub free_thresh: f64,
    /// How pixels are read.
    pub mode: Mode,
}

/// Reads a `map_server` YAML (`file` names it in errors): the flat
/// `key: value` lines it is made of, `#` comments; `image`, `resolution`
/// and `origin` are required, `negate` (0), `occupied_thresh` (0.65),
/// `free_thresh` (0.196) and `mode` (`trinary`) default; an unknown key is
/// refused by name.
pub fn parse_yaml(text: &str, file: &str) -> Result<RosMapYaml, RosMapError> {
    let yaml = |line: usize, reason: String| RosMapError::Yaml {
        file: file.to_owned(),
        line,
        reason,
    };
    let field = |key: &str, reason: String| RosMapError::Field {
        file: file.to_owned(),
        key: key.to_owned(),
        reason,
    };
    let (mut image, mut resolution, mut origin) = (None, None, None);
    let mut negate = false;
    let (mut occupied, mut free) = (0.65, 0.196);
    let mut mode = Mode::Trinary;
    let mut seen: Vec<String> = Vec::new();
    for (n, raw) in text.lines().enumerate() {
        let line = n + 1;
        let body = raw.split('#').next().unwrap_or("").trim();
        if body.is_empty() || body == "---" {
            continue;
        }
        let Some((key, value)) = body.split_once(':') else {
            return Err(yaml(line, format!("`{body}` is not `key: value`")));
        };
        let (key, value) = (
            key.trim(),
            value.trim().trim_matches(|c| c == '"' || c == '\''),
        );
        if seen.iter().any(|k| k == key) {
            return Err(yaml(line, format!("`{key}` is given twice")));
        }
        seen.push(key.to_owned());
        let number = |v: &str| -> Result<f64, RosMapError> {
            v.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| yaml(line, format!("`{key}`: `{v}` is not a number")))
        };
        match key {
            "image" if !value.is_empty() => image = Some(value.to_owned()),
            "image" => return Err(yaml(line, "`image` is empty".into())),
            "resolution" => resolution = Some(number(value)?),
            "origin" => {
                let inner = value
                    .strip_prefix('[')
                    .and_then(|v| v.strip_suffix(']'))
                    .ok_or_else(|| yaml(line, format!("`origin`: `{value}` is not [x, y, yaw]")))?;
                let parts = inner
                    .split(',')
                    .map(|p| number(p.trim()))
                    .collect::<Result<Vec<_>, _>>()?;
                let [x, y, yaw] = parts[..] else {
                    return Err(yaml(line, format!("`origin` has {} values, not 3", parts.len())));
                };
                origin = Some([x, y, yaw]);
            }
            "negate" => {
                negate = match value {
                    "0" | "false" => false,
                    "1" | "true" => true,
                    v => return Err(yaml(line, format!("`negate`: `{v}` is not 0 or 1"))),
                }
            }
            "occupied_thresh" => occupied = number(value)?,
            "free_thresh" => free = number(value)?,
            "mode" => {
                mode = match value {
                    "trinary" => Mode::Trinary,
                    "scale" => Mode::Scale,
                    "raw" => Mode::Raw,
                    v => return Err(yaml(line, format!("`mode`: `{v}` is not trinary, scale or raw"))),
                }
            }
            other => {
                return Err(yaml(
                    line,
                    format!("`{other}` is not a map_server key (image, resolution, origin, negate, occupied_thresh, free_thresh, mode)"),
                ))
            }
        }
    }
    let resolution = resolution.ok_or_else(|| field("resolution", "is missing".into()))?;
    if !(resolution > 0.0 && resolution <= 1.0) {
        return Err(field(
            "resolution",
            format!("{resolution} m is not in (0, 1]"),
        ));
    }
    let origin = origin.ok_or_else(|| field("origin", "is missing".into()))?;
    if origin[2].abs() > 1e-9 {
        return Err(field(
            "origin",
            format!("its yaw is {} rad; rotate the map to yaw 0 first (a home map's boxes lie along its axes)", origin[2]),
        ));
    }
    if !((0.0..=1.0).contains(&free) && (0.0..=1.0).contains(&occupied) && free < occupied) {
        return Err(field(
            "free_thresh",
            format!("{free} and occupied_thresh {occupied}: need 0 ≤ free < occupied ≤ 1"),
        ));
    }
    Ok(RosMapYaml {
        image: image.ok_or_else(|| field("image", "is missing".into()))?,
        resolution,
        origin,
        negate,
        occupied_thresh: occupied,
        free_thresh: free,
        mode,
    })
}

/// What a cell of the grid is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Cell {
    /// Free floor.
    Free,
    /// A wall or anything else in the way.
    Occupied,
    /// Not mapped.
    Unknown,
}

impl RosMapYaml {
    /// Where a point (x, y) of the robot's map frame is in the home frame,
    /// in words: `(x + 1.5, y + 0.5)`.
    pub fn in_home_frame(&self) -> String {
        format!("(x {}, y {})", shift(self.origin[0]), shift(self.origin[1]))
    }

    /// The cell a grey pixel (0 black … 255 white) stands for.
    pub fn cell(&self, pixel: u8) -> Cell {
        let p = match self.mode {
            Mode::Raw if pixel <= 100 => f64::from(pixel) / 100.0,
            Mode::Raw => return Cell::Unknown,
            _ if self.negate => f64::from(pixel) / 255.0,
            _ => f64::from(255 - pixel) / 255.0,
        };
        if p > self.occupied_thresh {
            Cell::Occupied
        } else if p < self.free_thresh {
            Cell::Free
        } else {
            Cell::Unknown
        }
    }
}

/// How the home map is made.
#[derive(Debug, Clone, PartialEq)]
pub struct ImportOptions {
    /// The map's name.
    pub name: String,
    /// The room's height, m.
    pub room_height_m: f64,
    /// The obstacles' height, m (walls reach the ceiling by default).
    pub obstacle_height_m: f64,
    /// Whether unmapped cells are obstacles (true: the robot and the
    /// cameras keep to what the SLAM run saw) or free.
    pub unknown_is_obstacle: bool,
}

/// The imported map.
#[derive(Debug, Clone)]
pub struct Imported {
    /// The home map file (TOML), checked by the map loader.
    pub toml: String,
    /// The map it reads as.
    pub map: HomeMap,
    /// Free, occupied and unknown cells.
    pub counts: [usize; 3],
}

/// `- v`, or `+ |v|` for a negative `v`.
fn shift(v: f64) -> String {
    if v < 0.0 {
        format!("+ {}", -v)
    } else {
        format!("- {v}")
    }
}

/// Turns a grey image of `width` × `height` pixels (row-major, the top row
/// first, as a PGM stores it) read by `yaml` into a home map.
pub fn import(
    yaml: &RosMapYaml,
    width: usize,
    height: usize,
    pixels: &[u8],
    opts: &ImportOptions,
) -> Result<Imported, RosMapError> {
    if width == 0 || height == 0 || pixels.len() != width * height {
        return Err(RosMapError::Image(format!(
            "{width} × {height} px with {} pixels",
            pixels.len()
        )));
    }
    let (w_m, d_m) = (
        width as f64 * yaml.resolution,
        height as f64 * yaml.resolution,
    );
    if w_m > 100.0 || d_m > 100.0 {
        return Err(RosMapError::Image(format!(
            "{w_m:.1} × {d_m:.1} m at {} m a cell; a home map is at most 100 m a side",
            yaml.resolution
        )));
    }
    let mut counts = [0usize; 3];
    let blocked: Vec<bool> = pixels
        .iter()
        .map(|&p| {
            let c = yaml.cell(p);
            counts[c as usize] += 1;
            match c {
                Cell::Occupied => true,
                Cell::Free => false,
                Cell::Unknown => opts.unknown_is_obstacle,
            }
        })
        .collect();
    // Greedy rectangles: from each free-to-take blocked cell, as wide as
    // the row allows, then as deep as every row below allows.
    let mut used = vec![false; blocked.len()];
    let take = |r: usize, c: usize, used: &[bool]| blocked[r * width + c] && !used[r * width + c];
    let mut boxes = Vec::new();
    for r in 0..height {
        for c in 0..width {
            if !take(r, c, &used) {
                continue;
            }
            let mut w = 1;
            while c + w < width && take(r, c + w, &used) {
                w += 1;
            }
            let mut h = 1;
            while r + h < height && (c..c + w).all(|cc| take(r + h, cc, &used)) {
                h += 1;
            }
            for rr in r..r + h {
                for cc in c..c + w {
                    used[rr * width + cc] = true;
                }
            }
            boxes.push((c, height - (r + h), w, h));
        }
    }
    let res = yaml.resolution;
    let mut t = String::new();
    t.push_str(&format!(
        "# Imported from a ROS map_server grid ({width} × {height} cells of {res} m).\n\
         # The home frame's origin is the grid's lower-left corner: a point (x, y)\n\
         # of the robot's map frame is {} here.\n\
         # Add furniture, lights, camera mounts and priors (deploy/maps/README.md).\n",
        yaml.in_home_frame()
    ));
    t.push_str(&format!(
        "name = {:?}\n\n[room]\nwidth_m = {w_m}\ndepth_m = {d_m}\nheight_m = {}\n",
        opts.name, opts.room_height_m
    ));
    for (i, (c, r, w, h)) in boxes.iter().enumerate() {
        t.push_str(&format!(
            "\n[[obstacle]]\nname = \"grid-{i}\"\nx_m = {}\ny_m = {}\nw_m = {}\nd_m = {}\nheight_m = {}\n",
            *c as f64 * res,
            *r as f64 * res,
            *w as f64 * res,
            *h as f64 * res,
            opts.obstacle_height_m
        ));
    }
    let map = HomeMap::parse(&t, &format!("{} (imported)", opts.name))
        .map_err(|e| RosMapError::Map(e.to_string()))?;
    Ok(Imported {
        toml: t,
        map,
        counts,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const YAML: &str = "image: home.pgm\nresolution: 0.1\norigin: [-2.0, -1.5, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196 # default\n";

    #[test]
    fn the_yaml_is_read_and_a_bad_one_refused_by_name() {
        let y = parse_yaml(YAML, "home.yaml").unwrap();
        assert_eq!(
            (y.image.as_str(), y.resolution, y.origin),
            ("home.pgm", 0.1, [-2.0, -1.5, 0.0])
        );
        assert_eq!(y.mode, Mode::Trinary);
        assert_eq!(
            (y.cell(0), y.cell(254), y.cell(205)),
            (Cell::Occupied, Cell::Free, Cell::Unknown)
        );
        let bad = |t: &str| parse_yaml(t, "m.yaml").unwrap_err().to_string();
        assert!(bad("image: a.pgm\norigin: [0, 0, 0]\n").contains("`resolution`: is missing"));
        assert!(bad("image: a.pgm\nresolution: 0.05\norigin: [0, 0, 0.5]\n").contains("yaw"));
        assert!(bad("image: a.pgm\nresolution: 0.05\norigin: [0, 0]\n").contains("line 3"));
        assert!(bad("image: a.pgm\nresolution: fine\norigin: [0, 0, 0]\n").contains("line 2"));
        assert!(
            bad("image: a.pgm\nresolution: 0.05\norigin: [0,0,0]\ncolour: red\n")
                .contains("`colour`")
        );
        assert!(bad("image: a.pgm\nresolution: 0.05\nresolution: 0.1\n").contains("twice"));
    }

    #[test]
    fn a_grid_becomes_a_room_with_its_walls_as_boxes() {
        let y = parse_yaml(YAML, "home.yaml").unwrap();
        // 6 × 4 cells: a wall along the top row, a pillar, an unknown corner.
        let (w, h) = (6, 4);
        let mut px = vec![254u8; w * h];
        px[..w].fill(0);
        px[2 * w + 3] = 0;
        px[3 * w] = 205;
        let opts = ImportOptions {
            name: "slam".into(),
            room_height_m: 2.5,
            obstacle_height_m: 2.5,
            unknown_is_obstacle: true,
        };
        let got = import(&y, w, h, &px, &opts).unwrap();
        assert_eq!(got.counts, [16, 7, 1]);
        let m = &got.map;
        assert!((m.room.width_m - 0.6).abs() < 1e-9 && (m.room.depth_m - 0.4).abs() < 1e-9);
        assert_eq!(m.obstacles.len(), 3, "{}", got.toml);
        // The top row is y 0.3–0.4 m; the pillar's cell (row 2, column 3)
        // is x 0.3–0.4, y 0.1–0.2; the unknown corner is at the origin.
        for (x, y, blocked) in [
            (0.05, 0.35, true),
            (0.35, 0.15, true),
            (0.05, 0.05, true),
            (0.15, 0.15, false),
        ] {
            assert_eq!(m.blocks_floor(x, y), blocked, "({x}, {y}):\n{}", got.toml);
        }
        assert!(got.toml.contains("(x + 2, y + 1.5)"), "{}", got.toml);
        let free = ImportOptions {
            unknown_is_obstacle: false,
            ..opts
        };
        let got = import(&y, w, h, &px, &free).unwrap();
        assert!(!got.map.blocks_floor(0.05, 0.05));
        assert!(import(&y, w, h, &px[1..], &free).is_err());
    }
}
