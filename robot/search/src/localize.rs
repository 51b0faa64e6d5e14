//! LOCALIZE (section 5.2): turning a detection in an image into a position
//! in the home frame, three ways: one camera's ray meeting the known height
//! of the surface it hits ([`ray_to_surface`]), two cameras' rays
//! ([`triangulate`]), or a ray and the range the robot's depth sensor
//! measured along it ([`along_ray`]).

use crate::map::{HomeMap, EDGE_MARGIN_M};

/// The point `range_m` along the unit ray `dir` from `eye_m`.
pub fn along_ray(eye_m: [f64; 3], dir: [f64; 3], range_m: f64) -> Option<[f64; 3]> {
    (range_m.is_finite() && range_m > 0.0).then(|| {
        [
            eye_m[0] + dir[0] * range_m,
            eye_m[1] + dir[1] * range_m,
            eye_m[2] + dir[2] * range_m,
        ]
    })
}

/// Whether (x, y) at height `z` lies on one of the map's surfaces: the open
/// floor (z = 0, not under closed furniture), a furniture top or a shelf
/// level (within [`EDGE_MARGIN_M`] of its edge).
fn is_surface(map: &HomeMap, x: f64, y: f64, z: f64, tol: f64) -> bool {
    if x < 0.0 || y < 0.0 || x > map.room.width_m || y > map.room.depth_m {
        return false;
    }
    let mut over_floor = true;
    let m = EDGE_MARGIN_M;
    for f in map.furniture.iter().filter(|f| {
        x >= f.x_m - m && x < f.x_m + f.w_m + m && y >= f.y_m - m && y < f.y_m + f.d_m + m
    }) {
        if !f.contains(x, y) && z.abs() <= tol {
            // Beside it, on the floor.
            continue;
        }
        if (f.height_m - z).abs() <= tol || f.levels_m.iter().any(|l| (l - z).abs() <= tol) {
            return true;
        }
        if !f.is_open_below() {
            over_floor = false;
        }
    }
    over_floor && z.abs() <= tol && !map.blocks_floor(x, y)
}

/// Where the unit ray `dir` from `eye_m` first meets a surface of the map
/// going down onto it (section 5.2: one camera, known surface height).
/// `lift_m` is how far above the surface the detected point is (half the
/// object's height, say): the ray is met with each surface height plus it.
pub fn ray_to_surface(
    map: &HomeMap,
    eye_m: [f64; 3],
    dir: [f64; 3],
    lift_m: f64,
) -> Option<[f64; 3]> {
    if dir[2] >= -1e-9 {
        return None;
    }
    let mut heights: Vec<f64> = vec![0.0];
    for f in &map.furniture {
        heights.push(f.height_m);
        heights.extend(f.levels_m.iter().copied());
    }
    let mut best: Option<(f64, [f64; 3])> = None;
    for h in heights {
        let t = (h + lift_m - eye_m[2]) / dir[2];
        if t <= 0.0 {
            continue;
        }
        let (x, y) = (eye_m[0] + dir[0] * t, eye_m[1] + dir[1] * t);
        if is_surface(map, x, y, h, 1e-6) && best.is_none_or(|(bt, _)| t < bt) {
            best = Some((t, [x, y, h]));
        }
    }
    best.map(|(_, p)| p)
}

/// The point nearest two rays (the midpoint of their common perpendicular)
/// and the gap between the rays there, metres. `None` when the rays are
/// nearly parallel (under `min_angle_rad` apart) or meet behind a camera.
pub fn triangulate(
    a_eye: [f64; 3],
    a_dir: [f64; 3],
    b_eye: [f64; 3],
    b_dir: [f64; 3],
    min_angle_rad: f64,
) -> Option<([f64; 3], f64)> {
    let dot = |u: [f64; 3], v: [f64; 3]| u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
    let w0 = [
        a_eye[0] - b_eye[0],
        a_eye[1] - b_eye[1],
        a_eye[2] - b_eye[2],
    ];
    let (a, b, c) = (dot(a_dir, a_dir), dot(a_dir, b_dir), dot(b_dir, b_dir));
    let (d, e) = (dot(a_dir, w0), dot(b_dir, w0));
    let den = a * c - b * b;
    let cos = b / (a * c).sqrt();
    if cos.abs() >= min_angle_rad.cos() || den.abs() < 1e-12 {
        return None;
    }
    let s = (b * e - c * d) / den;
    let t = (a * e - b * d) / den;
    if s <= 0.0 || t <= 0.0 {
        return None;
    }
    let p = [
        a_eye[0] + a_dir[0] * s,
        a_eye[1] + a_dir[1] * s,
        a_eye[2] + a_dir[2] * s,
    ];
    let q = [
        b_eye[0] + b_dir[0] * t,
        b_eye[1] + b_dir[1] * t,
        b_eye[2] + b_dir[2] * t,
    ];
    let gap = dot(
        [p[0] - q[0], p[1] - q[1], p[2] - q[2]],
        [p[0] - q[0], p[1] - q[1], p[2] - q[2]],
    )
    .sqrt();
    Some((
        [
            (p[0] + q[0]) / 2.0,
            (p[1] + q[1]) / 2.0,
            (p[2] + q[2]) / 2.0,
        ],
        gap,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit(v: [f64; 3]) -> [f64; 3] {
        let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        [v[0] / n, v[1] / n, v[2] / n]
    }

    const MAP: &str = r#"
name = "t"
[room]
width_m = 5.0
depth_m = 5.0
height_m = 2.5
[[furniture]]
name = "desk"
kind = "desk"
x_m = 2.0
y_m = 2.0
w_m = 1.0
d_m = 1.0
height_m = 0.75
[[furniture]]
name = "shelf"
kind = "shelf"
x_m = 4.0
y_m = 0.5
w_m = 0.5
d_m = 2.0
height_m = 1.8
levels_m = [0.4, 1.0]
open_side = "-x"
[prior.book]
desk = 1.0
"#;

    #[test]
    fn a_ray_meets_the_desk_top_not_the_floor_beneath() {
        let map = HomeMap::parse(MAP, "t").unwrap();
        let eye = [0.0, 0.0, 2.4];
        let target = [2.5, 2.5, 0.75];
        let p = ray_to_surface(&map, eye, unit([2.5, 2.5, 0.75 - 2.4]), 0.0).unwrap();
        for k in 0..3 {
            assert!((p[k] - target[k]).abs() < 1e-6, "{p:?}");
        }
        // Past the desk the same camera's ray meets the floor.
        let p = ray_to_surface(&map, eye, unit([1.5, 3.6, -2.4]), 0.0).unwrap();
        assert!(p[2].abs() < 1e-9 && (p[0] - 1.5).abs() < 1e-6);
        // Looking up meets nothing.
        assert!(ray_to_surface(&map, eye, [0.0, 0.0, 1.0], 0.0).is_none());
    }

    #[test]
    fn a_ray_into_a_shelf_meets_its_level() {
        let map = HomeMap::parse(MAP, "t").unwrap();
        let eye = [1.0, 1.5, 1.3];
        let target = [4.25, 1.5, 1.0];
        let d = unit([target[0] - eye[0], target[1] - eye[1], target[2] - eye[2]]);
        let p = ray_to_surface(&map, eye, d, 0.0).unwrap();
        assert!(
            (p[2] - 1.0).abs() < 1e-9 && (p[0] - 4.25).abs() < 1e-6,
            "{p:?}"
        );
    }

    #[test]
    fn two_rays_meet_at_the_object() {
        let obj = [2.3, 1.1, 0.75];
        let a = [0.0, 0.0, 2.4];
        let b = [5.0, 0.0, 2.4];
        let da = unit([obj[0] - a[0], obj[1] - a[1], obj[2] - a[2]]);
        let db = unit([obj[0] - b[0], obj[1] - b[1], obj[2] - b[2]]);
        let (p, gap) = triangulate(a, da, b, db, 0.05).unwrap();
        assert!(gap < 1e-9);
        for k in 0..3 {
            assert!((p[k] - obj[k]).abs() < 1e-9);
        }
        // Parallel rays, and rays that would meet behind a camera, give nothing.
        assert!(triangulate(a, da, [0.0, 0.1, 2.4], da, 0.05).is_none());
        assert!(triangulate(a, da, b, [-db[0], -db[1], -db[2]], 0.05).is_none());
        // A skew pair reports its gap.
        let (_, gap) = triangulate(a, da, [5.0, 0.0, 2.5], db, 0.05).unwrap();
        assert!(gap > 0.01 && gap < 0.1, "{gap}");
    }

    #[test]
    fn range_places_the_point_along_the_ray() {
        let p = along_ray([1.0, 1.0, 0.8], [0.0, 1.0, 0.0], 2.0).unwrap();
        assert_eq!(p, [1.0, 3.0, 0.8]);
        assert!(along_ray([0.0; 3], [1.0, 0.0, 0.0], f64::INFINITY).is_none());
    }
}
