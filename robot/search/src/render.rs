//! The simulated home's cameras: renders what a pinhole camera at a pose sees
//! of a home map and the objects placed in it, by casting one ray per pixel
//! against the room, the furniture (table tops, shelf boards and panels,
//! closed pieces), the obstacles and the objects. Surfaces are lit by the
//! map's lights (switched on or off) over a dim ambient level, and every
//! pixel gets seeded sensor noise. A depth image comes with each frame: the
//! robot's range sensor.
//!
//! Ground truth enters here only: a frame is pixels, and whoever detects
//! the target in it (the agents' colour detector) sees nothing else.

use crate::map::{FurnitureKind, HomeMap, Side};
use crate::trial::Rng;

/// An RGB frame with its depth image.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Row-major RGB, 3 bytes a pixel.
    pub rgb: Vec<u8>,
    /// Row-major range along each pixel's ray, metres.
    pub depth_m: Vec<f32>,
}

/// A pinhole camera's pose and intrinsics in the home frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// Optical centre, metres.
    pub eye_m: [f64; 3],
    forward: [f64; 3],
    right: [f64; 3],
    up: [f64; 3],
    focal_px: f64,
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Horizontal field of view, radians.
    pub hfov_rad: f64,
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
fn unit(a: [f64; 3]) -> [f64; 3] {
    let n = dot(a, a).sqrt().max(1e-12);
    [a[0] / n, a[1] / n, a[2] / n]
}

impl View {
    /// A camera at `eye_m` looking at `target_m` with a level horizon.
    pub fn looking_at(
        eye_m: [f64; 3],
        target_m: [f64; 3],
        hfov_rad: f64,
        width: u32,
        height: u32,
    ) -> Self {
        let forward = unit(sub(target_m, eye_m));
        let side = cross(forward, [0.0, 0.0, 1.0]);
        let right = if dot(side, side) < 1e-9 {
            [1.0, 0.0, 0.0]
        } else {
            unit(side)
        };
        let up = cross(right, forward);
        let hfov = hfov_rad.clamp(1e-3, 3.0);
        Self {
            eye_m,
            forward,
            right,
            up,
            focal_px: f64::from(width) / 2.0 / (hfov / 2.0).tan(),
            width,
            height,
            hfov_rad: hfov,
        }
    }

    /// The unit ray through pixel coordinates (`u`, `v`) (pixel centres at +0.5).
    pub fn ray(&self, u: f64, v: f64) -> [f64; 3] {
        let x = u - f64::from(self.width) / 2.0;
        let y = v - f64::from(self.height) / 2.0;
        unit([
            self.forward[0] * self.focal_px + self.right[0] * x - self.up[0] * y,
            self.forward[1] * self.focal_px + self.right[1] * x - self.up[1] * y,
            self.forward[2] * self.focal_px + self.right[2] * x - self.up[2] * y,
        ])
    }

    /// Where the point `p_m` falls in the image, if in front of the camera.
    pub fn project(&self, p_m: [f64; 3]) -> Option<(f64, f64)> {
        let rel = sub(p_m, self.eye_m);
        let z = dot(rel, self.forward);
        if z <= 1e-6 {
            return None;
        }
        Some((
            self.focal_px * dot(rel, self.right) / z + f64::from(self.width) / 2.0,
            -self.focal_px * dot(rel, self.up) / z + f64::from(self.height) / 2.0,
        ))
    }
}

/// An object put somewhere in the scene.
#[derive(Debug, Clone, PartialEq)]
pub struct PlacedObject {
    /// Its class.
    pub class: String,
    /// Centre of its bottom face, metres.
    pub base_m: [f64; 3],
    /// Size along x, along y, height, metres.
    pub size_m: [f64; 3],
    /// Colour.
    pub rgb: [u8; 3],
}

#[derive(Debug, Clone)]
struct Solid {
    lo: [f64; 3],
    hi: [f64; 3],
    albedo: [f32; 3],
}

/// A home ready to render: its solids, lights and objects.
#[derive(Debug, Clone)]
pub struct Scene {
    room: [f64; 3],
    solids: Vec<Solid>,
    objects: Vec<PlacedObject>,
    lights: Vec<([f64; 3], f64)>,
    lights_on: Vec<bool>,
    /// Light level everywhere with every light off (0..1).
    pub ambient: f64,
    /// Sensor noise, standard deviation in 0–255 levels.
    pub noise_sigma: f64,
}

const BOARD_M: f64 = 0.02;
const TOP_SLAB_M: f64 = 0.04;

fn albedo(rgb: [u8; 3]) -> [f32; 3] {
    rgb.map(|c| f32::from(c) / 255.0)
}

impl Scene {
    /// Builds the scene of `map` with every light on and no objects.
    pub fn new(map: &HomeMap) -> Self {
        let mut solids = Vec::new();
        for o in &map.obstacles {
            solids.push(Solid {
                lo: [o.x_m, o.y_m, 0.0],
                hi: [o.x_m + o.w_m, o.y_m + o.d_m, o.height_m],
                albedo: albedo([205, 203, 198]),
            });
        }
        for f in &map.furniture {
            let (x0, y0, x1, y1) = (f.x_m, f.y_m, f.x_m + f.w_m, f.y_m + f.d_m);
            let wood = albedo([150, 124, 96]);
            match f.kind {
                FurnitureKind::Shelf if !f.levels_m.is_empty() => {
                    let mut boards = f.levels_m.clone();
                    boards.push(f.height_m);
                    for h in boards {
                        solids.push(Solid {
                            lo: [x0, y0, (h - BOARD_M).max(0.0)],
                            hi: [x1, y1, h],
                            albedo: wood,
                        });
                    }
                    let open = f.open_side.unwrap_or(Side::MinusY);
                    // Panels on every side but the open one.
                    let panels = [
                        (Side::MinusX, [x0, y0], [x0 + BOARD_M, y1]),
                        (Side::PlusX, [x1 - BOARD_M, y0], [x1, y1]),
                        (Side::MinusY, [x0, y0], [x1, y0 + BOARD_M]),
                        (Side::PlusY, [x0, y1 - BOARD_M], [x1, y1]),
                    ];
                    for (side, lo, hi) in panels {
                        if side != open {
                            solids.push(Solid {
                                lo: [lo[0], lo[1], 0.0],
                                hi: [hi[0], hi[1], f.height_m],
                                albedo: wood,
                            });
                        }
                    }
                }
                _ if f.is_open_below() => solids.push(Solid {
                    lo: [x0, y0, (f.height_m - TOP_SLAB_M).max(0.0)],
                    hi: [x1, y1, f.height_m],
                    albedo: wood,
                }),
                kind => solids.push(Solid {
                    lo: [x0, y0, 0.0],
                    hi: [x1, y1, f.height_m],
                    albedo: albedo(match kind {
                        FurnitureKind::Couch => [96, 98, 112],
                        FurnitureKind::Bed => [200, 198, 188],
                        FurnitureKind::Toolbox => [70, 72, 76],
                        _ => [150, 124, 96],
                    }),
                }),
            }
        }
        Self {
            room: [map.room.width_m, map.room.depth_m, map.room.height_m],
            solids,
            objects: Vec::new(),
            lights: map
                .lights
                .iter()
                .map(|l| ([l.x_m, l.y_m, l.z_m], l.radius_m))
                .collect(),
            lights_on: vec![true; map.lights.len()],
            ambient: 0.08,
            noise_sigma: 4.0,
        }
    }

    /// Switches light `i` (in the map's order) on or off; false if there is no such light.
    pub fn set_light(&mut self, i: usize, on: bool) -> bool {
        match self.lights_on.get_mut(i) {
            Some(l) => {
                *l = on;
                true
            }
            None => false,
        }
    }

    /// Puts an object in the scene; returns its index.
    pub fn place(&mut self, object: PlacedObject) -> usize {
        self.objects.push(object);
        self.objects.len() - 1
    }

    /// The objects in the scene.
    pub fn objects(&self) -> &[PlacedObject] {
        &self.objects
    }

    /// Takes every object away.
    pub fn clear_objects(&mut self) {
        self.objects.clear();
    }

    /// Light level (0..1) at `p_m`.
    pub fn light_at(&self, p_m: [f64; 3]) -> f64 {
        let mut level = self.ambient;
        for (l, (pos, radius)) in self.lights.iter().enumerate() {
            if self.lights_on[l] {
                let d2 = dot(sub(p_m, *pos), sub(p_m, *pos));
                level += 1.0 / (1.0 + d2 / (radius * radius));
            }
        }
        level.min(1.0)
    }

    /// Renders the view, with noise drawn from `rng`.
    pub fn render(&self, view: &View, rng: &mut Rng) -> Frame {
        let (w, h) = (view.width as usize, view.height as usize);
        let mut rgb = vec![0u8; w * h * 3];
        let mut depth_m = vec![f32::INFINITY; w * h];
        let object_solids: Vec<Solid> = self
            .objects
            .iter()
            .map(|o| Solid {
                lo: [
                    o.base_m[0] - o.size_m[0] / 2.0,
                    o.base_m[1] - o.size_m[1] / 2.0,
                    o.base_m[2],
                ],
                hi: [
                    o.base_m[0] + o.size_m[0] / 2.0,
                    o.base_m[1] + o.size_m[1] / 2.0,
                    o.base_m[2] + o.size_m[2],
                ],
                albedo: albedo(o.rgb),
            })
            .collect();
        let e = view.eye_m;
        for py in 0..h {
            for px in 0..w {
                let d = view.ray(px as f64 + 0.5, py as f64 + 0.5);
                let inv = d.map(|c| if c.abs() < 1e-12 { 1e12 } else { 1.0 / c });
                let (mut t_hit, mut colour, mut face) = self.room_hit(e, d, inv);
                for s in self.solids.iter().chain(&object_solids) {
                    if let Some((t, axis)) = slab(s, e, inv) {
                        if t < t_hit {
                            t_hit = t;
                            colour = s.albedo;
                            face = (axis, d[axis] < 0.0);
                        }
                    }
                }
                let p = [
                    e[0] + d[0] * t_hit,
                    e[1] + d[1] * t_hit,
                    e[2] + d[2] * t_hit,
                ];
                let shade = match face {
                    (2, true) => 1.0,
                    (2, false) => 0.7,
                    _ => 0.85,
                } * self.light_at(p);
                let o = (py * w + px) * 3;
                for c in 0..3 {
                    let v = f64::from(colour[c]) * 255.0 * shade + self.noise_sigma * gauss(rng);
                    rgb[o + c] = v.round().clamp(0.0, 255.0) as u8;
                }
                depth_m[py * w + px] = t_hit as f32;
            }
        }
        Frame {
            width: view.width,
            height: view.height,
            rgb,
            depth_m,
        }
    }

    /// Where a ray from inside the room leaves it: (t, albedo, face).
    fn room_hit(&self, e: [f64; 3], d: [f64; 3], inv: [f64; 3]) -> (f64, [f32; 3], (usize, bool)) {
        let mut best = (f64::INFINITY, 0usize);
        for k in 0..3 {
            let t = if d[k] > 0.0 {
                (self.room[k] - e[k]) * inv[k]
            } else {
                -e[k] * inv[k]
            };
            if t > 0.0 && t < best.0 {
                best = (t, k);
            }
        }
        let albedo = match (best.1, d[best.1] < 0.0) {
            (2, true) => albedo([140, 140, 134]),
            (2, false) => albedo([232, 232, 230]),
            _ => albedo([214, 208, 196]),
        };
        (best.0, albedo, (best.1, d[best.1] < 0.0))
    }
}

/// Where a ray enters a solid: (t, axis of the face).
fn slab(s: &Solid, e: [f64; 3], inv: [f64; 3]) -> Option<(f64, usize)> {
    let mut t0 = 0.0f64;
    let mut t1 = f64::INFINITY;
    let mut axis = 0;
    for k in 0..3 {
        let (mut a, mut b) = ((s.lo[k] - e[k]) * inv[k], (s.hi[k] - e[k]) * inv[k]);
        if a > b {
            std::mem::swap(&mut a, &mut b);
        }
        if a > t0 {
            t0 = a;
            axis = k;
        }
        t1 = t1.min(b);
        if t0 > t1 {
            return None;
        }
    }
    (t0 > 0.0).then_some((t0, axis))
}

/// An approximately standard normal draw (Irwin–Hall with four uniforms).
fn gauss(rng: &mut Rng) -> f64 {
    (rng.unit() + rng.unit() + rng.unit() + rng.unit() - 2.0) * 3f64.sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    const MAP: &str = r#"
name = "box"
[room]
width_m = 4.0
depth_m = 4.0
height_m = 2.5
[[furniture]]
name = "table"
kind = "table"
x_m = 1.5
y_m = 1.5
w_m = 1.0
d_m = 1.0
height_m = 0.75
[[light]]
name = "l"
x_m = 2.0
y_m = 2.0
z_m = 2.4
[prior.book]
table = 1.0
"#;

    fn scene() -> Scene {
        Scene::new(&HomeMap::parse(MAP, "t").unwrap())
    }

    fn book(base: [f64; 3]) -> PlacedObject {
        PlacedObject {
            class: "book".into(),
            base_m: base,
            size_m: [0.22, 0.16, 0.04],
            rgb: [200, 30, 40],
        }
    }

    fn pixel(f: &Frame, u: u32, v: u32) -> [u8; 3] {
        let o = ((v * f.width + u) * 3) as usize;
        [f.rgb[o], f.rgb[o + 1], f.rgb[o + 2]]
    }

    #[test]
    fn projection_and_ray_agree() {
        let v = View::looking_at([0.5, 0.5, 2.0], [2.0, 2.0, 0.75], 1.0, 160, 120);
        let (u, w) = v.project([2.0, 2.0, 0.75]).unwrap();
        assert!((u - 80.0).abs() < 1e-6 && (w - 60.0).abs() < 1e-6);
        let p = [2.3, 1.7, 0.2];
        let (u, w) = v.project(p).unwrap();
        let r = v.ray(u, w);
        let to = unit(sub(p, v.eye_m));
        assert!(dot(r, to) > 1.0 - 1e-9);
    }

    #[test]
    fn the_book_shows_where_it_lies_and_its_depth_is_the_range() {
        let mut s = scene();
        s.place(book([2.0, 2.0, 0.75]));
        let v = View::looking_at([0.5, 0.5, 2.0], [2.0, 2.0, 0.77], 0.5, 160, 120);
        let f = s.render(&v, &mut Rng::new(1));
        let [r, g, b] = pixel(&f, 80, 60);
        assert!(r > 120 && g < 60 && b < 70, "{r} {g} {b}");
        let range = dot(
            sub([2.0, 2.0, 0.79], v.eye_m),
            sub([2.0, 2.0, 0.79], v.eye_m),
        )
        .sqrt();
        assert!((f64::from(f.depth_m[60 * 160 + 80]) - range).abs() < 0.1);
        // The table top around it is wood, not red.
        let [r, g, _] = pixel(&f, 20, 60);
        assert!(r < 200 && g > 60);
    }

    #[test]
    fn the_table_hides_what_lies_under_it_from_above() {
        let mut s = scene();
        s.place(book([2.0, 2.0, 0.0]));
        let v = View::looking_at([2.0, 1.0, 2.4], [2.0, 2.0, 0.0], 0.5, 80, 60);
        let f = s.render(&v, &mut Rng::new(2));
        let reds = f.rgb.chunks(3).filter(|p| p[0] > 120 && p[1] < 60).count();
        assert_eq!(reds, 0);
        // From low down, it shows under the table.
        let v = View::looking_at([2.0, 0.6, 0.3], [2.0, 2.0, 0.02], 0.6, 80, 60);
        let f = s.render(&v, &mut Rng::new(2));
        let reds = f.rgb.chunks(3).filter(|p| p[0] > 120 && p[1] < 60).count();
        assert!(reds > 10, "{reds}");
    }

    #[test]
    fn switching_the_light_off_darkens_the_frame() {
        let mut s = scene();
        let v = View::looking_at([0.5, 0.5, 2.0], [2.0, 2.0, 0.75], 1.0, 40, 30);
        let lit: u64 = s
            .render(&v, &mut Rng::new(3))
            .rgb
            .iter()
            .map(|c| u64::from(*c))
            .sum();
        assert!(s.set_light(0, false));
        assert!(!s.set_light(5, false));
        let dark: u64 = s
            .render(&v, &mut Rng::new(3))
            .rgb
            .iter()
            .map(|c| u64::from(*c))
            .sum();
        assert!(dark * 4 < lit, "{dark} vs {lit}");
    }

    #[test]
    fn same_seed_same_frame() {
        let s = scene();
        let v = View::looking_at([0.5, 0.5, 2.0], [2.0, 2.0, 0.75], 1.0, 40, 30);
        assert_eq!(
            s.render(&v, &mut Rng::new(9)),
            s.render(&v, &mut Rng::new(9))
        );
        assert_ne!(
            s.render(&v, &mut Rng::new(9)).rgb,
            s.render(&v, &mut Rng::new(10)).rgb
        );
    }
}
