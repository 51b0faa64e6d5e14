//! Home maps: the documented, human-editable TOML format of `deploy/maps/`.
//!
//! A map gives the room's extent, the furniture (footprint, height, shelf
//! levels, whether the floor below is open), obstacles (walls, pillars),
//! lights, camera mounts, and per object class a placement prior: the weight
//! of each furniture kind (and of the floor) as a place where such objects
//! are put. Coordinates are the home frame: metres, x along the room's
//! width, y along its depth, z up, origin at a floor corner. Boxes are given
//! by their minimum corner (`x_m`, `y_m`) and size (`w_m` along x, `d_m`
//! along y).
//!
//! [`HomeMap::load`] refuses a bad map with an error naming the item and
//! what is wrong.

use std::collections::BTreeMap;
use std::path::Path;

use homeseek_assets::Kind;

use serde::Deserialize;
use thiserror::Error;

use rand::RngExt;
use rand_xoshiro::Xoshiro256PlusPlus;

/// How far past a surface's edge a ray may meet its height and still count
/// (an object overhanging a shelf board, a centroid on an object's side).
pub const EDGE_MARGIN_M: f64 = 0.12;

/// A refused map.
#[derive(Debug, Error)]
pub enum MapError {
    /// No such file or shipped name, or it cannot be read.
    #[error(transparent)]
    File(#[from] homeseek_assets::AssetError),
    /// Not valid TOML, or a field of the wrong type.
    #[error("{path}: {detail}")]
    Syntax {
        /// The file.
        path: String,
        /// What the parser said.
        detail: String,
    },
    /// A well-formed map that describes an impossible home.
    #[error("{map}: {item}: {reason}")]
    Invalid {
        /// The map's name.
        map: String,
        /// The item (e.g. `furniture "desk-1"`).
        item: String,
        /// What is wrong.
        reason: String,
    },
}

/// What a piece of furniture is; priors refer to these.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FurnitureKind {
    /// A desk (open below).
    Desk,
    /// A table (open below).
    Table,
    /// A shelf or bookcase (levels inside, open on one side).
    Shelf,
    /// A toolbox.
    Toolbox,
    /// A couch or sofa.
    Couch,
    /// A kitchen counter.
    Counter,
    /// A bed.
    Bed,
    /// A closed cabinet or dresser.
    Cabinet,
}

impl FurnitureKind {
    /// The name used in maps and priors.
    pub fn as_str(self) -> &'static str {
        match self {
            FurnitureKind::Desk => "desk",
            FurnitureKind::Table => "table",
            FurnitureKind::Shelf => "shelf",
            FurnitureKind::Toolbox => "toolbox",
            FurnitureKind::Couch => "couch",
            FurnitureKind::Counter => "counter",
            FurnitureKind::Bed => "bed",
            FurnitureKind::Cabinet => "cabinet",
        }
    }
    /// Every kind.
    pub const ALL: [FurnitureKind; 8] = [
        FurnitureKind::Desk,
        FurnitureKind::Table,
        FurnitureKind::Shelf,
        FurnitureKind::Toolbox,
        FurnitureKind::Couch,
        FurnitureKind::Counter,
        FurnitureKind::Bed,
        FurnitureKind::Cabinet,
    ];
}

/// The side of a shelf that is open (its levels are seen through it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
pub enum Side {
    /// Facing +x.
    #[serde(rename = "+x")]
    PlusX,
    /// Facing −x.
    #[serde(rename = "-x")]
    MinusX,
    /// Facing +y.
    #[serde(rename = "+y")]
    PlusY,
    /// Facing −y.
    #[serde(rename = "-y")]
    MinusY,
}

/// The room.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Room {
    /// Extent along x, metres.
    pub width_m: f64,
    /// Extent along y, metres.
    pub depth_m: f64,
    /// Ceiling height, metres.
    pub height_m: f64,
}

/// A named part of the home's floor (a room: "the study", "the kitchen"),
/// so that places are said with it ("on top of the desk-1 in the study").
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Area {
    /// What people call it, with its article left out ("study").
    pub name: String,
    /// Corner, metres.
    pub x_m: f64,
    /// Corner, metres.
    pub y_m: f64,
    /// Extent along x, metres.
    pub w_m: f64,
    /// Extent along y, metres.
    pub d_m: f64,
}

impl Area {
    fn contains(&self, x: f64, y: f64) -> bool {
        x >= self.x_m && x < self.x_m + self.w_m && y >= self.y_m && y < self.y_m + self.d_m
    }
}

/// A piece of furniture: a box whose top (and shelf levels) hold objects.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Furniture {
    /// Unique name.
    pub name: String,
    /// Kind.
    pub kind: FurnitureKind,
    /// Minimum x corner, metres.
    pub x_m: f64,
    /// Minimum y corner, metres.
    pub y_m: f64,
    /// Size along x, metres.
    pub w_m: f64,
    /// Size along y, metres.
    pub d_m: f64,
    /// Height of the top surface, metres.
    pub height_m: f64,
    /// Heights of shelf boards below the top, metres (shelves only).
    #[serde(default)]
    pub levels_m: Vec<f64>,
    /// The open side of a shelf.
    #[serde(default)]
    pub open_side: Option<Side>,
    /// Whether the floor below is open (tables and desks stand on legs);
    /// defaults to true for desks and tables.
    #[serde(default)]
    pub open_below: Option<bool>,
}

impl Furniture {
    /// Whether objects can lie on the floor under it.
    pub fn is_open_below(&self) -> bool {
        self.open_below.unwrap_or(matches!(
            self.kind,
            FurnitureKind::Desk | FurnitureKind::Table
        ))
    }
    /// Whether the point (x, y) is inside its footprint.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        x >= self.x_m && x < self.x_m + self.w_m && y >= self.y_m && y < self.y_m + self.d_m
    }
}

/// A wall, pillar or other obstacle: blocks movement and sight, holds nothing.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Obstacle {
    /// Unique name.
    pub name: String,
    /// Minimum x corner, metres.
    pub x_m: f64,
    /// Minimum y corner, metres.
    pub y_m: f64,
    /// Size along x, metres.
    pub w_m: f64,
    /// Size along y, metres.
    pub d_m: f64,
    /// Height, metres.
    pub height_m: f64,
}

/// A light.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Light {
    /// Unique name.
    pub name: String,
    /// Position, metres.
    pub x_m: f64,
    /// Position, metres.
    pub y_m: f64,
    /// Position, metres.
    pub z_m: f64,
    /// Distance at which its contribution halves, metres.
    #[serde(default = "default_light_radius")]
    pub radius_m: f64,
}

fn default_light_radius() -> f64 {
    3.0
}

/// A camera mount (PTZ heads are placed on these).
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraMount {
    /// Unique name.
    pub name: String,
    /// Position, metres.
    pub x_m: f64,
    /// Position, metres.
    pub y_m: f64,
    /// Position, metres.
    pub z_m: f64,
}

/// Where objects of one class are put: a weight per furniture kind and the floor.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct ClassPrior {
    /// Weight of the floor.
    #[serde(default)]
    pub floor: f64,
    /// Weight of each furniture kind's surfaces (`desk = 1.0`).
    #[serde(flatten)]
    pub on: BTreeMap<String, f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct MapFile {
    name: String,
    room: Room,
    #[serde(default)]
    area: Vec<Area>,
    #[serde(default)]
    furniture: Vec<Furniture>,
    #[serde(default)]
    obstacle: Vec<Obstacle>,
    #[serde(default)]
    light: Vec<Light>,
    #[serde(default)]
    camera_mount: Vec<CameraMount>,
    #[serde(default)]
    prior: BTreeMap<String, ClassPrior>,
}

/// A validated home map.
#[derive(Debug, Clone, PartialEq)]
pub struct HomeMap {
    /// Its name.
    pub name: String,
    /// The room.
    pub room: Room,
    /// Its named parts (rooms), which places are said with; may be none.
    pub areas: Vec<Area>,
    /// Furniture.
    pub furniture: Vec<Furniture>,
    /// Obstacles.
    pub obstacles: Vec<Obstacle>,
    /// Lights.
    pub lights: Vec<Light>,
    /// Camera mounts.
    pub camera_mounts: Vec<CameraMount>,
    /// Placement priors by object class (a lower-case tag).
    pub priors: BTreeMap<String, ClassPrior>,
}

/// Reads a shipped kind of file given by path or name (see
/// `homeseek_assets`): the text and where it came from.
pub(crate) fn read_asset(kind: Kind, path: &Path) -> Result<(String, String), MapError> {
    let a = homeseek_assets::read(kind, path)?;
    Ok((a.text()?.to_owned(), a.origin))
}

fn finite_pos(v: f64) -> bool {
    v.is_finite() && v > 0.0
}

impl HomeMap {
    /// Reads and validates a map file, or a shipped map by name
    /// (`lpr-1`; see `homeseek_assets` for where it is looked for).
    pub fn load(path: &Path) -> Result<Self, MapError> {
        let (text, origin) = read_asset(Kind::Maps, path)?;
        Self::parse(&text, &origin)
    }

    /// Parses and validates map text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, MapError> {
        let f: MapFile = toml::from_str(text).map_err(|e| MapError::Syntax {
            path: origin.to_owned(),
            detail: e.to_string(),
        })?;
        let map = HomeMap {
            name: f.name,
            room: f.room,
            areas: f.area,
            furniture: f.furniture,
            obstacles: f.obstacle,
            lights: f.light,
            camera_mounts: f.camera_mount,
            priors: f.prior,
        };
        map.validate()?;
        Ok(map)
    }

    fn invalid(&self, item: String, reason: impl Into<String>) -> MapError {
        MapError::Invalid {
            map: self.name.clone(),
            item,
            reason: reason.into(),
        }
    }

    fn validate(&self) -> Result<(), MapError> {
        let r = &self.room;
        for (what, v) in [
            ("width_m", r.width_m),
            ("depth_m", r.depth_m),
            ("height_m", r.height_m),
        ] {
            if !finite_pos(v) || v > 100.0 {
                return Err(
                    self.invalid("room".into(), format!("{what} = {v}: give 0 to 100 metres"))
                );
            }
        }
        for (i, a) in self.areas.iter().enumerate() {
            let item = format!("area \"{}\"", a.name);
            if a.name.trim().is_empty() || a.name.len() > 40 {
                return Err(self.invalid(item, "give it a name of 1 to 40 bytes (\"study\")"));
            }
            self.check_box(&item, [a.x_m, a.y_m, a.w_m, a.d_m], self.room.height_m)?;
            for b in &self.areas[..i] {
                if b.name == a.name {
                    return Err(self.invalid(item, "the name is used twice"));
                }
                let apart = a.x_m + a.w_m <= b.x_m
                    || b.x_m + b.w_m <= a.x_m
                    || a.y_m + a.d_m <= b.y_m
                    || b.y_m + b.d_m <= a.y_m;
                if !apart {
                    return Err(self.invalid(item, format!("it overlaps area \"{}\"", b.name)));
                }
            }
        }
        let mut names = std::collections::HashSet::new();
        let mut boxes: Vec<(String, [f64; 4])> = Vec::new();
        for f in &self.furniture {
            let item = format!("furniture \"{}\"", f.name);
            self.check_box(&item, [f.x_m, f.y_m, f.w_m, f.d_m], f.height_m)?;
            if !names.insert(f.name.clone()) {
                return Err(self.invalid(item, "the name is used twice"));
            }
            for l in &f.levels_m {
                if !(l.is_finite() && *l > 0.0 && *l < f.height_m) {
                    return Err(self.invalid(
                        item,
                        format!(
                            "shelf level {l} m is not between the floor and the top ({} m)",
                            f.height_m
                        ),
                    ));
                }
            }
            if !f.levels_m.is_empty() && f.kind != FurnitureKind::Shelf {
                return Err(self.invalid(item, "only shelves have levels"));
            }
            if f.kind == FurnitureKind::Shelf && !f.levels_m.is_empty() && f.open_side.is_none() {
                return Err(self.invalid(
                    item,
                    "a shelf with levels needs open_side (+x, -x, +y or -y)",
                ));
            }
            boxes.push((item, [f.x_m, f.y_m, f.w_m, f.d_m]));
        }
        for o in &self.obstacles {
            let item = format!("obstacle \"{}\"", o.name);
            self.check_box(&item, [o.x_m, o.y_m, o.w_m, o.d_m], o.height_m)?;
            if !names.insert(o.name.clone()) {
                return Err(self.invalid(item, "the name is used twice"));
            }
            boxes.push((item, [o.x_m, o.y_m, o.w_m, o.d_m]));
        }
        for (i, (a, ba)) in boxes.iter().enumerate() {
            for (b, bb) in &boxes[i + 1..] {
                let overlap_x = ba[0] < bb[0] + bb[2] - 1e-9 && bb[0] < ba[0] + ba[2] - 1e-9;
                let overlap_y = ba[1] < bb[1] + bb[3] - 1e-9 && bb[1] < ba[1] + ba[3] - 1e-9;
                if overlap_x && overlap_y {
                    return Err(self.invalid(a.clone(), format!("overlaps {b}")));
                }
            }
        }
        for l in &self.lights {
            self.check_point(&format!("light \"{}\"", l.name), l.x_m, l.y_m, l.z_m)?;
            if !finite_pos(l.radius_m) {
                return Err(
                    self.invalid(format!("light \"{}\"", l.name), "radius_m must be positive")
                );
            }
        }
        for c in &self.camera_mounts {
            self.check_point(&format!("camera_mount \"{}\"", c.name), c.x_m, c.y_m, c.z_m)?;
        }
        for (class, p) in &self.priors {
            let item = format!("prior \"{class}\"");
            let valid_class = !class.is_empty()
                && class.len() <= 64
                && class
                    .chars()
                    .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_' || c == '-');
            if !valid_class {
                return Err(self.invalid(item, "a class is a lower-case tag [a-z0-9_-]{1,64}"));
            }
            let mut total = p.floor;
            if !(p.floor.is_finite() && p.floor >= 0.0) {
                return Err(self.invalid(
                    item,
                    format!("floor = {}: weights are finite and not negative", p.floor),
                ));
            }
            for (kind, w) in &p.on {
                if !FurnitureKind::ALL.iter().any(|k| k.as_str() == kind) {
                    let known: Vec<&str> = FurnitureKind::ALL.iter().map(|k| k.as_str()).collect();
                    return Err(self.invalid(
                        item,
                        format!(
                            "unknown place `{kind}` (known: floor, {})",
                            known.join(", ")
                        ),
                    ));
                }
                if !(w.is_finite() && *w >= 0.0) {
                    return Err(self.invalid(
                        item,
                        format!("{kind} = {w}: weights are finite and not negative"),
                    ));
                }
                total += w;
            }
            if total <= 0.0 {
                return Err(self.invalid(item, "every weight is zero"));
            }
        }
        Ok(())
    }

    fn check_box(&self, item: &str, b: [f64; 4], h: f64) -> Result<(), MapError> {
        let [x, y, w, d] = b;
        if !(finite_pos(w) && finite_pos(d) && finite_pos(h)) {
            return Err(self.invalid(
                item.into(),
                format!("size {w} × {d} × {h} m: sizes must be positive"),
            ));
        }
        if !(x.is_finite() && y.is_finite())
            || x < 0.0
            || y < 0.0
            || x + w > self.room.width_m + 1e-9
            || y + d > self.room.depth_m + 1e-9
        {
            return Err(self.invalid(
                item.into(),
                format!(
                    "footprint [{x}, {}] × [{y}, {}] m lies outside the room (0..{} × 0..{} m)",
                    x + w,
                    y + d,
                    self.room.width_m,
                    self.room.depth_m
                ),
            ));
        }
        if h > self.room.height_m {
            return Err(self.invalid(
                item.into(),
                format!(
                    "height {h} m exceeds the ceiling ({} m)",
                    self.room.height_m
                ),
            ));
        }
        Ok(())
    }

    fn check_point(&self, item: &str, x: f64, y: f64, z: f64) -> Result<(), MapError> {
        let r = &self.room;
        let inside = [x, y, z].iter().all(|v| v.is_finite())
            && (0.0..=r.width_m).contains(&x)
            && (0.0..=r.depth_m).contains(&y)
            && (0.0..=r.height_m).contains(&z);
        if !inside {
            return Err(self.invalid(
                item.into(),
                format!("({x}, {y}, {z}) m lies outside the room"),
            ));
        }
        Ok(())
    }

    /// The prior of an object class, or an error naming the known classes.
    pub fn prior(&self, class: &str) -> Result<&ClassPrior, MapError> {
        self.priors.get(class).ok_or_else(|| {
            let known: Vec<&str> = self.priors.keys().map(String::as_str).collect();
            self.invalid(
                format!("class \"{class}\""),
                format!(
                    "the map does not say where one is usually kept (it says so for {})",
                    known.join(", ")
                ),
            )
        })
    }

    /// Where `p_m` is, in words: the piece of furniture whose top or shelf
    /// level it lies on, the floor under one, or the floor.
    pub fn describe(&self, p_m: [f64; 3]) -> String {
        let place = self.describe_in_room(p_m);
        match self.areas.iter().find(|a| a.contains(p_m[0], p_m[1])) {
            Some(a) => format!("{place} in the {}", a.name),
            None => place,
        }
    }

    fn describe_in_room(&self, p_m: [f64; 3]) -> String {
        let near = |a: f64, b: f64| (a - b).abs() <= 0.12;
        let m = EDGE_MARGIN_M;
        let over = |f: &&Furniture| {
            p_m[0] >= f.x_m - m
                && p_m[0] < f.x_m + f.w_m + m
                && p_m[1] >= f.y_m - m
                && p_m[1] < f.y_m + f.d_m + m
        };
        // "the desk desk-2", but "the toolbox" where the name says what it is.
        let label = |f: &Furniture| {
            if f.name.contains(f.kind.as_str()) {
                f.name.clone()
            } else {
                format!("{} {}", f.kind.as_str(), f.name)
            }
        };
        for f in self.furniture.iter().filter(over) {
            if near(p_m[2], f.height_m) {
                return format!("on top of the {}", label(f));
            }
            if let Some(l) = f.levels_m.iter().position(|h| near(p_m[2], *h)) {
                return format!(
                    "on shelf {} of the {} ({:.2} m up)",
                    l + 1,
                    label(f),
                    f.levels_m[l]
                );
            }
        }
        if p_m[2] < 0.12 {
            if let Some(f) = self.furniture.iter().find(|f| f.contains(p_m[0], p_m[1])) {
                return format!("on the floor under the {}", label(f));
            }
            return format!("on the floor at ({:.1}, {:.1}) m", p_m[0], p_m[1]);
        }
        format!("at ({:.2}, {:.2}, {:.2}) m", p_m[0], p_m[1], p_m[2])
    }

    /// Whether a vertical line at (x, y) is blocked for a body on the floor
    /// (furniture that is not open below, or an obstacle).
    pub fn blocks_floor(&self, x: f64, y: f64) -> bool {
        self.obstacles
            .iter()
            .any(|o| x >= o.x_m && x < o.x_m + o.w_m && y >= o.y_m && y < o.y_m + o.d_m)
            || self
                .furniture
                .iter()
                .any(|f| f.contains(x, y) && !f.is_open_below())
    }

    /// A random place where a base of radius `radius_m` stands free, drawn
    /// uniformly over the room (up to 10 000 tries); `None` if none was found.
    pub fn free_spot(&self, radius_m: f64, rng: &mut Xoshiro256PlusPlus) -> Option<(f64, f64)> {
        (0..10_000).find_map(|_| {
            let (x, y) = (
                rng.random::<f64>() * self.room.width_m,
                rng.random::<f64>() * self.room.depth_m,
            );
            (!self.blocks_base(x, y, radius_m)).then_some((x, y))
        })
    }

    /// Whether a robot base of radius `r` at (x, y) collides with anything
    /// (tables count: their legs and frames stop a base).
    pub fn blocks_base(&self, x: f64, y: f64, r: f64) -> bool {
        if x < r || y < r || x > self.room.width_m - r || y > self.room.depth_m - r {
            return true;
        }
        let hit = |bx: f64, by: f64, bw: f64, bd: f64| {
            let cx = x.clamp(bx, bx + bw);
            let cy = y.clamp(by, by + bd);
            (cx - x).powi(2) + (cy - y).powi(2) < r * r
        };
        self.obstacles
            .iter()
            .any(|o| hit(o.x_m, o.y_m, o.w_m, o.d_m))
            || self
                .furniture
                .iter()
                .any(|f| hit(f.x_m, f.y_m, f.w_m, f.d_m))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const OK: &str = r#"
name = "t"
[room]
width_m = 4.0
depth_m = 3.0
height_m = 2.5
[[furniture]]
name = "desk"
kind = "desk"
x_m = 0.5
y_m = 0.5
w_m = 1.2
d_m = 0.6
height_m = 0.75
[prior.book]
floor = 0.1
desk = 1.0
"#;

    fn refuse(text: &str) -> String {
        HomeMap::parse(text, "test.toml").unwrap_err().to_string()
    }

    #[test]
    fn a_good_map_loads() {
        let m = HomeMap::parse(OK, "t").unwrap();
        assert_eq!(m.furniture.len(), 1);
        assert!(m.furniture[0].is_open_below());
        assert!(m.prior("book").is_ok());
        let e = m.prior("cup").unwrap_err().to_string();
        assert!(
            e.contains("class \"cup\": the map does not say where one is usually kept (it says so for book)"),
            "{e}"
        );
    }

    #[test]
    fn bad_maps_are_refused_naming_the_item() {
        let e = refuse(&OK.replace("x_m = 0.5", "x_m = 3.5"));
        assert!(
            e.contains("furniture \"desk\"") && e.contains("outside the room"),
            "{e}"
        );
        let e = refuse(&OK.replace("w_m = 1.2", "w_m = -1.2"));
        assert!(
            e.contains("furniture \"desk\"") && e.contains("positive"),
            "{e}"
        );
        let e = refuse(&OK.replace("kind = \"desk\"", "kind = \"piano\""));
        assert!(e.contains("piano"), "{e}");
        let e = refuse(&OK.replace("desk = 1.0", "piano = 1.0"));
        assert!(
            e.contains("prior \"book\"") && e.contains("unknown place `piano`"),
            "{e}"
        );
        let e = refuse(&format!("{OK}\n[[obstacle]]\nname = \"pillar\"\nx_m = 1.0\ny_m = 0.6\nw_m = 0.2\nd_m = 0.2\nheight_m = 2.0\n"));
        assert!(
            e.contains("furniture \"desk\": overlaps obstacle \"pillar\""),
            "{e}"
        );
        let e = refuse(&OK.replace("[prior.book]", "[prior.Book]"));
        assert!(e.contains("prior \"Book\""), "{e}");
        let e = refuse("name = 3");
        assert!(e.contains("test.toml"), "{e}");
        let e = refuse(&OK.replace("height_m = 0.75", "height_m = 0.75\nlevels_m = [0.3]"));
        assert!(e.contains("only shelves"), "{e}");
        assert!(HomeMap::load(Path::new("/nonexistent/map.toml"))
            .unwrap_err()
            .to_string()
            .contains("/nonexistent/map.toml"));
    }
}
