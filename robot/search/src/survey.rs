//! What an installer should see of a home map before a search relies on
//! it (`homeseek map check`): which surfaces the ceiling PTZ mounts can see
//! (line of sight through the map's furniture and walls, within a reach),
//! and which floor a robot base of a given radius can reach. Pure: the
//! drawing is the caller's.

use crate::grid::{Grid, Place};
use crate::map::{HomeMap, MapError};
use crate::nav::NavGrid;
use crate::sensor::Occluders;

/// What [`survey`] found.
#[derive(Debug, Clone)]
pub struct Survey {
    /// The layered grid the search uses.
    pub grid: Grid,
    /// For each grid cell with a surface, how many mounts see it.
    pub seen_by: Vec<u8>,
    /// The robot's floor cells (cell size `grid.res_m`).
    pub nav: NavGrid,
    /// Floor the robot can reach: the largest connected free region.
    pub reachable: Vec<bool>,
    /// Furniture of which no mount sees any surface cell, by name.
    pub unseen: Vec<String>,
    /// Floor the robot can reach, m².
    pub reachable_m2: f64,
    /// Floor free for the base but cut off from where it can reach, m².
    pub pockets_m2: f64,
}

/// Surveys `map` at `res_m` (0.01–0.5 m): line of sight from each camera
/// mount to each surface cell within `reach_m`, and the floor a base of
/// `radius_m` reaches.
pub fn survey(map: &HomeMap, res_m: f64, reach_m: f64, radius_m: f64) -> Result<Survey, MapError> {
    let grid = Grid::new(map, res_m)?;
    let occ = Occluders::new(map);
    let mut seen_by = vec![0u8; grid.len()];
    for (i, seen) in seen_by.iter_mut().enumerate() {
        let place = grid.place(i);
        if place == Place::None {
            continue;
        }
        let p = grid.point(i);
        for m in &map.camera_mounts {
            let eye = [m.x_m, m.y_m, m.z_m];
            let d2: f64 = (0..3).map(|k| (p[k] - eye[k]).powi(2)).sum();
            if d2 <= reach_m * reach_m && occ.visible(eye, p, place) {
                *seen = seen.saturating_add(1);
            }
        }
    }
    let mut unseen = Vec::new();
    for (fi, f) in map.furniture.iter().enumerate() {
        let on = (0..grid.len()).filter(|&i| grid.place(i) == Place::On(fi as u16));
        if !on.clone().any(|i| seen_by[i] > 0) && on.count() > 0 {
            unseen.push(f.name.clone());
        }
    }
    let nav = NavGrid::new(map, res_m, radius_m);
    // The largest connected free region is where the robot lives.
    let mut label = vec![usize::MAX; nav.len()];
    let mut best: Option<(usize, usize)> = None;
    for start in 0..nav.len() {
        if !nav.is_free(start) || label[start] != usize::MAX {
            continue;
        }
        let region = nav.connected_to(start);
        let size = region.iter().filter(|&&r| r).count();
        for (i, r) in region.iter().enumerate() {
            if *r {
                label[i] = start;
            }
        }
        if best.is_none_or(|(_, s)| size > s) {
            best = Some((start, size));
        }
    }
    let reachable: Vec<bool> = label
        .iter()
        .map(|&l| best.is_some_and(|(b, _)| l == b))
        .collect();
    let cell_m2 = res_m * res_m;
    let reach_n = reachable.iter().filter(|&&r| r).count();
    let free_n = (0..nav.len()).filter(|&i| nav.is_free(i)).count();
    Ok(Survey {
        grid,
        seen_by,
        nav,
        reachable,
        unseen,
        reachable_m2: reach_n as f64 * cell_m2,
        pockets_m2: (free_n - reach_n) as f64 * cell_m2,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO_ROOMS: &str = r#"
name = "two"
[room]
width_m = 6.0
depth_m = 3.0
height_m = 2.5
# A wall with no door cuts the east room off.
[[obstacle]]
name = "wall"
x_m = 3.0
y_m = 0.0
w_m = 0.1
d_m = 3.0
height_m = 2.5
[[furniture]]
name = "desk-west"
kind = "desk"
x_m = 1.0
y_m = 1.0
w_m = 1.0
d_m = 0.6
height_m = 0.75
[[furniture]]
name = "desk-east"
kind = "desk"
x_m = 4.5
y_m = 1.0
w_m = 1.0
d_m = 0.6
height_m = 0.75
[[camera_mount]]
name = "ptz-west"
x_m = 0.2
y_m = 0.2
z_m = 2.4
"#;

    #[test]
    fn a_wall_hides_the_far_desk_and_cuts_off_the_far_floor() {
        let map = HomeMap::parse(TWO_ROOMS, "two.toml").unwrap();
        let s = survey(&map, 0.1, 16.0, 0.2).unwrap();
        assert_eq!(s.unseen, ["desk-east"]);
        // The west room (about 3 × 3 m less the base's margin) is the
        // larger, so it is where the robot is; the east one is a pocket.
        assert!(
            s.reachable_m2 > 5.0 && s.reachable_m2 < 9.0,
            "{}",
            s.reachable_m2
        );
        assert!(s.pockets_m2 > 4.0, "{}", s.pockets_m2);
        let at = |x: f64, y: f64| s.reachable[s.nav.cell_of(x, y)];
        assert!(at(2.0, 2.5));
        assert!(!at(5.0, 2.5));
        // A short reach sees nothing of the desk's top from the corner.
        let near = survey(&map, 0.1, 1.0, 0.2).unwrap();
        assert_eq!(near.unseen, ["desk-west", "desk-east"]);
    }
}
