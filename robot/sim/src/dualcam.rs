//! Simulated dual-camera nodes (chapter 4): a low-power and a high-power
//! camera mounted side by side, watching a simulated room in which objects
//! are put down and taken away, people walk through and stand about, and
//! lights go on and off.
//!
//! The two cameras differ as real mounts do: the low-power one sits a few
//! centimetres away, with its own field of view, so its image relates to the
//! high-power one by roughly an affine map (section 4.2.2). Frames are
//! rendered from the scene; the ground truth (where each object's box falls
//! in each image) is only for scoring.

use crate::render::{PlacedObject, Scene};
use homeseek_search::camera::{Frame, View};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

use crate::people::Walker;

/// Where a dual-camera node is mounted and what its parts are.
#[derive(Debug, Clone, PartialEq)]
pub struct DualCamRig {
    /// The node's name.
    pub name: String,
    /// High-power camera's optical centre, metres.
    pub eye_m: [f64; 3],
    /// The point it looks at, metres.
    pub target_m: [f64; 3],
    /// High-power horizontal field of view, rad.
    pub hfov_rad: f64,
    /// High-power image size, px.
    pub high_px: [u32; 2],
    /// Low-power image size, px.
    pub low_px: [u32; 2],
    /// The low-power camera's offset from the high-power one, metres.
    pub low_offset_m: [f64; 3],
    /// The low-power camera's (square) field of view over the high-power
    /// one's vertical field of view.
    pub low_fov_ratio: f64,
}

impl DualCamRig {
    /// A rig with the dissertation's parts (128 × 128 and 640 × 480) at
    /// `eye_m` looking at `target_m`.
    pub fn new(name: &str, eye_m: [f64; 3], target_m: [f64; 3], hfov_rad: f64) -> Self {
        Self {
            name: name.to_string(),
            eye_m,
            target_m,
            hfov_rad,
            high_px: [640, 480],
            low_px: [128, 128],
            low_offset_m: [0.03, 0.0, -0.02],
            low_fov_ratio: 1.0,
        }
    }

    /// The high-power camera.
    pub fn high_view(&self) -> View {
        View::looking_at(
            self.eye_m,
            self.target_m,
            self.hfov_rad,
            self.high_px[0],
            self.high_px[1],
        )
    }

    /// The low-power camera. Its square sensor covers about the high-power
    /// image's height, so their fields of view overlap.
    pub fn low_view(&self) -> View {
        let eye = [
            self.eye_m[0] + self.low_offset_m[0],
            self.eye_m[1] + self.low_offset_m[1],
            self.eye_m[2] + self.low_offset_m[2],
        ];
        let target = [
            self.target_m[0] + self.low_offset_m[0],
            self.target_m[1] + self.low_offset_m[1],
            self.target_m[2] + self.low_offset_m[2],
        ];
        // Vertical fov of the high camera, as the low camera's square fov.
        let aspect = f64::from(self.high_px[1]) / f64::from(self.high_px[0]);
        let vfov = 2.0 * ((self.hfov_rad / 2.0).tan() * aspect).atan();
        View::looking_at(
            eye,
            target,
            vfov * self.low_fov_ratio,
            self.low_px[0],
            self.low_px[1],
        )
    }
}

/// Where `object` falls in `view`: the box around its visible corners, px
/// (`[x, y, w, h]`); `None` when it is behind the camera or out of frame.
pub fn truth_box(view: &View, object: &PlacedObject) -> Option<[f64; 4]> {
    let (s, c) = object.yaw_rad.sin_cos();
    let (hx, hy) = (object.size_m[0] / 2.0, object.size_m[1] / 2.0);
    let mut pts = Vec::with_capacity(8);
    for &(dx, dy) in &[(-hx, -hy), (hx, -hy), (-hx, hy), (hx, hy)] {
        for &z in &[object.base_m[2], object.base_m[2] + object.size_m[2]] {
            let p = [
                object.base_m[0] + c * dx - s * dy,
                object.base_m[1] + s * dx + c * dy,
                z,
            ];
            pts.push(view.project(p)?);
        }
    }
    let x0 = pts
        .iter()
        .map(|p| p.0)
        .fold(f64::INFINITY, f64::min)
        .max(0.0);
    let x1 = pts
        .iter()
        .map(|p| p.0)
        .fold(f64::NEG_INFINITY, f64::max)
        .min(f64::from(view.width));
    let y0 = pts
        .iter()
        .map(|p| p.1)
        .fold(f64::INFINITY, f64::min)
        .max(0.0);
    let y1 = pts
        .iter()
        .map(|p| p.1)
        .fold(f64::NEG_INFINITY, f64::max)
        .min(f64::from(view.height));
    (x1 > x0 && y1 > y0).then_some([x0, y0, x1 - x0, y1 - y0])
}

/// A simulated room over time: its objects, its people and its lights.
#[derive(Debug, Clone)]
pub struct SimRoom {
    scene: Scene,
    objects: Vec<(u64, PlacedObject)>,
    walkers: Vec<Walker>,
    next_id: u64,
    rng: Xoshiro256PlusPlus,
}

impl SimRoom {
    /// A room rendered from `scene` (its furniture and lights), with noise
    /// drawn from `seed`.
    pub fn new(scene: Scene, seed: u64) -> Self {
        Self {
            scene,
            objects: Vec::new(),
            walkers: Vec::new(),
            next_id: 1,
            rng: Xoshiro256PlusPlus::seed_from_u64(seed),
        }
    }

    /// Puts an object down; returns its id.
    pub fn put(&mut self, object: PlacedObject) -> u64 {
        let id = self.next_id;
        self.next_id += 1;
        self.objects.push((id, object));
        id
    }

    /// Takes object `id` away; whether it was there.
    pub fn take(&mut self, id: u64) -> bool {
        let before = self.objects.len();
        self.objects.retain(|(i, _)| *i != id);
        self.objects.len() != before
    }

    /// The objects in the room now.
    pub fn objects(&self) -> &[(u64, PlacedObject)] {
        &self.objects
    }

    /// Adds a person walking through.
    pub fn walk(&mut self, walker: Walker) {
        self.walkers.push(walker);
    }

    /// Switches light `i`; whether there is such a light.
    pub fn set_light(&mut self, i: usize, on: bool) -> bool {
        self.scene.set_light(i, on)
    }

    /// The scene (to tint lights, for example).
    pub fn scene_mut(&mut self) -> &mut Scene {
        &mut self.scene
    }

    /// Sets the scene's objects to the room at `t_s`: what lies about and
    /// whoever is in the room (in place: the furniture is not copied).
    fn stage(&mut self, t_s: f64) {
        self.scene.clear_objects();
        for (_, o) in &self.objects {
            self.scene.place(o.clone());
        }
        for w in &self.walkers {
            if let Some(body) = w.at(t_s) {
                self.scene.place(body);
            }
        }
    }

    /// Renders both cameras of `rig` at `t_s`: (low, high).
    pub fn render(&mut self, rig: &DualCamRig, t_s: f64) -> (Frame, Frame) {
        self.stage(t_s);
        let low = self.scene.render(&rig.low_view(), &mut self.rng);
        let high = self.scene.render(&rig.high_view(), &mut self.rng);
        (low, high)
    }

    /// Renders one view at `t_s`.
    pub fn render_view(&mut self, view: &View, t_s: f64) -> Frame {
        self.stage(t_s);
        self.scene.render(view, &mut self.rng)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::render::Skin;
    use homeseek_search::map::HomeMap;

    /// The renderer tests' box room.
    const MAP: &str = include_str!("../tests/data/box.toml");

    #[test]
    fn an_object_shows_in_both_cameras_where_its_truth_box_says() {
        let scene = Scene::new(&HomeMap::parse(MAP, "t").unwrap());
        let mut room = SimRoom::new(scene, 1);
        let book = PlacedObject {
            class: "book".into(),
            base_m: [2.0, 2.0, 0.75],
            size_m: [0.22, 0.16, 0.04],
            yaw_rad: 0.3,
            rgb: [200, 30, 40],
            skin: Skin::none(),
        };
        let id = room.put(book.clone());
        let rig = DualCamRig::new("n1", [2.0, 0.6, 1.9], [2.0, 2.0, 0.75], 1.0);
        let (low, high) = room.render(&rig, 0.0);
        assert_eq!(
            (low.width, low.height, high.width, high.height),
            (128, 128, 640, 480)
        );
        for (f, v) in [(&low, rig.low_view()), (&high, rig.high_view())] {
            let b = truth_box(&v, &book).unwrap();
            let (cx, cy) = ((b[0] + b[2] / 2.0) as u32, (b[1] + b[3] / 2.0) as u32);
            let o = ((cy * f.width + cx) * 3) as usize;
            assert!(
                f.rgb[o] > 100 && f.rgb[o + 1] < 60,
                "{:?}",
                &f.rgb[o..o + 3]
            );
        }
        assert!(room.take(id));
        assert!(!room.take(id));
        let (_, high) = room.render(&rig, 1.0);
        let b = truth_box(&rig.high_view(), &book).unwrap();
        let (cx, cy) = ((b[0] + b[2] / 2.0) as u32, (b[1] + b[3] / 2.0) as u32);
        let o = ((cy * high.width + cx) * 3) as usize;
        assert!(high.rgb[o + 1] > 60, "the table shows again");
    }
}
