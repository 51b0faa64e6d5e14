//! The simulated home's cameras: renders what a pinhole camera at a pose sees
//! of a home map and the objects placed in it, by casting one ray per pixel
//! against the room, the furniture (table tops, shelf boards and panels,
//! closed pieces), the obstacles and the objects. Surfaces are lit by the
//! map's lights (switched on or off) over a dim ambient level, and every
//! pixel gets seeded sensor noise. A depth image comes with each frame: the
//! robot's range sensor.
//!
//! Objects are boxes turned about the vertical through their base
//! ([`PlacedObject::yaw_rad`]), flat-coloured or wearing a [`Skin`]: a
//! [`Texture`] on any of their six faces. A texture is sampled where each
//! pixel's ray meets the face, so a face at an angle shows it in true
//! perspective, and filtered to the pixel's footprint on the face (a
//! mipmap, trilinear), as a camera's pixel integrates what it sees instead
//! of picking one texel; furniture stays axis-aligned. Each light and the ambient level
//! have an RGB tint ([`Scene::set_light_tint`], [`Scene::set_ambient_tint`]),
//! white unless set, so switching one light of several changes the hue of
//! what the others still light. There are no shadows.
//!
//! Ground truth enters here only: a frame is pixels, and whoever detects
//! the target in it (the agents' colour detector) sees nothing else. The camera geometry
//! ([`View`]) and the frames ([`Frame`]) are the core's (`homeseek-search`).

use std::sync::Arc;

use thiserror::Error;

use homeseek_search::camera::{Frame, View};
use homeseek_search::map::{FurnitureKind, HomeMap, Side};
use homeseek_search::vec3::{dot, sub};
use rand_distr::{Distribution, StandardNormal};
use rand_xoshiro::Xoshiro256PlusPlus;

/// Why a [`Texture`] was refused.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum TextureError {
    /// A side is 0 px.
    #[error("texture of {width} × {height} px: a side is 0")]
    Empty {
        /// Width, px.
        width: u32,
        /// Height, px.
        height: u32,
    },
    /// The buffer is not 3 bytes a pixel.
    #[error("texture of {width} × {height} px needs {expected} bytes of RGB, got {actual}")]
    Length {
        /// Width, px.
        width: u32,
        /// Height, px.
        height: u32,
        /// Bytes needed (3 a pixel).
        expected: u64,
        /// Bytes given.
        actual: usize,
    },
}

/// A picture for a face of an object ([`Skin`]): row-major RGB, 3 bytes a
/// pixel, row 0 at the top of the picture.
///
/// On the top face, columns run along the object's local x and rows against
/// its local y (row 0 at the +y edge), so a top-down view with x to the right
/// and y up shows it upright when the object is not turned; [`Face`] says
/// how the other faces show theirs. Build it with [`Texture::new`]; a
/// texture whose fields disagree (built by hand) is not put on.
#[derive(Clone, PartialEq, Eq)]
pub struct Texture {
    /// Width, px.
    pub width: u32,
    /// Height, px.
    pub height: u32,
    /// Row-major RGB, 3 bytes a pixel.
    pub rgb: Vec<u8>,
}

impl std::fmt::Debug for Texture {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Texture")
            .field("width", &self.width)
            .field("height", &self.height)
            .field("rgb_len", &self.rgb.len())
            .finish()
    }
}

impl Texture {
    /// A texture of `width` × `height` px; refused if a side is 0 or `rgb`
    /// is not `width * height * 3` bytes.
    pub fn new(width: u32, height: u32, rgb: Vec<u8>) -> Result<Self, TextureError> {
        if width == 0 || height == 0 {
            return Err(TextureError::Empty { width, height });
        }
        let expected = u64::from(width) * u64::from(height) * 3;
        if u64::try_from(rgb.len()).ok() != Some(expected) {
            return Err(TextureError::Length {
                width,
                height,
                expected,
                actual: rgb.len(),
            });
        }
        Ok(Self { width, height, rgb })
    }

    fn is_valid(&self) -> bool {
        self.width > 0
            && self.height > 0
            && u64::try_from(self.rgb.len()).ok()
                == Some(u64::from(self.width) * u64::from(self.height) * 3)
    }

    /// The nearest pixel to texture coordinates (`u`, `v`), each 0..1: `u`
    /// from the left edge, `v` from the bottom edge (row `height - 1`).
    /// Coordinates outside are clamped to the edge; black if the fields
    /// disagree.
    pub fn sample(&self, u: f64, v: f64) -> [u8; 3] {
        let (w, h) = (self.width as usize, self.height as usize);
        // NaN casts to 0, out-of-range floats saturate; `min` keeps the edges.
        let col = ((u * w as f64).floor().max(0.0) as usize).min(w.saturating_sub(1));
        let row = (((1.0 - v) * h as f64).floor().max(0.0) as usize).min(h.saturating_sub(1));
        let texel = row
            .checked_mul(w)
            .and_then(|i| i.checked_add(col))
            .and_then(|i| i.checked_mul(3))
            .and_then(|o| self.rgb.get(o..o.checked_add(3)?));
        match texel {
            Some(p) => [p[0], p[1], p[2]],
            None => [0, 0, 0],
        }
    }

    /// The mean colour, 0..255 a channel (0 for an empty buffer).
    pub fn mean_rgb(&self) -> [f64; 3] {
        let mut sum = [0u64; 3];
        for p in self.rgb.chunks_exact(3) {
            for c in 0..3 {
                sum[c] += u64::from(p[c]);
            }
        }
        let n = (self.rgb.len() / 3).max(1) as f64;
        sum.map(|s| s as f64 / n)
    }
}

/// An object put somewhere in the scene: a box standing on its base, turned
/// by `yaw_rad` about the vertical through `base_m`.
#[derive(Debug, Clone, PartialEq)]
pub struct PlacedObject {
    /// Its class.
    pub class: String,
    /// Centre of its bottom face, metres.
    pub base_m: [f64; 3],
    /// Size along its local x, along its local y, height, metres.
    pub size_m: [f64; 3],
    /// Turn about the vertical through `base_m`, radians, counter-clockwise
    /// seen from above: local x points along (cos, sin) of it in the home
    /// frame. 0 is axis-aligned; a non-finite turn counts as 0.
    pub yaw_rad: f64,
    /// Colour (of an untextured object, or of one whose textures are invalid).
    pub rgb: [u8; 3],
    /// Pictures on its faces; a face without one shows the mean colour of
    /// those it has (or `rgb` when it has none).
    pub skin: Skin,
}

/// A face of an object's box, in its own frame (before the turn).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Face {
    /// The face up (+z).
    Top,
    /// The face it stands on (−z).
    Bottom,
    /// The side facing its local +x.
    PlusX,
    /// The side facing its local −x.
    MinusX,
    /// The side facing its local +y.
    PlusY,
    /// The side facing its local −y.
    MinusY,
}

impl Face {
    /// Every face.
    pub const ALL: [Face; 6] = [
        Face::Top,
        Face::Bottom,
        Face::PlusX,
        Face::MinusX,
        Face::PlusY,
        Face::MinusY,
    ];

    fn index(self) -> usize {
        self as usize
    }

    /// The face a ray along `dl` (object frame) enters through, given the
    /// axis of the face it hit.
    fn hit(axis: usize, dl: [f64; 3]) -> Face {
        match (axis, dl[axis] < 0.0) {
            (2, true) => Face::Top,
            (2, false) => Face::Bottom,
            (0, true) => Face::PlusX,
            (0, false) => Face::MinusX,
            (1, true) => Face::PlusY,
            _ => Face::MinusY,
        }
    }

    /// Texture coordinates (`u` from the picture's left edge, `v` from its
    /// bottom edge, each 0..1) of the point `l` (object frame, origin at
    /// the base's centre) on this face of a box of `size`, and the face's
    /// width and height, metres.
    ///
    /// The top shows its picture upright seen from above with local x to
    /// the right; the bottom mirrors it, seen from below. A side shows its
    /// picture upright seen from outside, its bottom edge on the base, so
    /// the four sides run on counter-clockwise seen from above (−y, +x,
    /// +y, −x): a picture cut in four along its width wraps around.
    fn uv(self, l: [f64; 3], size: [f64; 3]) -> ([f64; 2], [f64; 2]) {
        let [sx, sy, sz] = size;
        let (x, y) = (l[0] / sx + 0.5, l[1] / sy + 0.5);
        let z = l[2] / sz;
        match self {
            Face::Top => ([x, y], [sx, sy]),
            Face::Bottom => ([x, 1.0 - y], [sx, sy]),
            Face::MinusY => ([x, z], [sx, sz]),
            Face::PlusX => ([y, z], [sy, sz]),
            Face::PlusY => ([1.0 - x, z], [sx, sz]),
            Face::MinusX => ([1.0 - y, z], [sy, sz]),
        }
    }
}

/// What an object wears: a texture on each face that has one. Cheap to
/// clone (the pictures are shared); each picture is kept with its
/// mipmap, made once when it is put on.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Skin {
    faces: [Option<Arc<Mipmap>>; 6],
}

impl Skin {
    /// No pictures: a flat-coloured object.
    pub fn none() -> Self {
        Self::default()
    }

    /// `texture` on the top face only.
    pub fn top(texture: &Texture) -> Self {
        Self::none().with(Face::Top, texture)
    }

    /// This skin with `texture` on `face` (an invalid texture, built by
    /// hand with fields that disagree, leaves the face bare).
    pub fn with(mut self, face: Face, texture: &Texture) -> Self {
        self.faces[face.index()] = texture.is_valid().then(|| Arc::new(Mipmap::of(texture)));
        self
    }

    /// The picture on `face`, if it has one.
    pub fn face(&self, face: Face) -> Option<&Texture> {
        self.faces[face.index()].as_deref().map(|m| &m.levels[0])
    }

    /// The mean colour of the pictures, 0..255 a channel, weighing each
    /// picture alike; `None` without any.
    pub fn mean_rgb(&self) -> Option<[f64; 3]> {
        let means: Vec<[f64; 3]> = self.faces.iter().flatten().map(|m| m.mean_rgb).collect();
        if means.is_empty() {
            return None;
        }
        let n = means.len() as f64;
        Some([0, 1, 2].map(|c| means.iter().map(|m| m[c]).sum::<f64>() / n))
    }
}

/// A texture and its halvings down to one pixel (each texel the mean of
/// the 2 × 2 it covers).
#[derive(Debug, Clone, PartialEq)]
struct Mipmap {
    levels: Vec<Texture>,
    mean_rgb: [f64; 3],
}

impl Mipmap {
    fn of(texture: &Texture) -> Self {
        let mut levels = vec![texture.clone()];
        loop {
            let last = &levels[levels.len() - 1];
            if last.width == 1 && last.height == 1 {
                break;
            }
            let next = halved(last);
            levels.push(next);
        }
        Self {
            mean_rgb: texture.mean_rgb(),
            levels,
        }
    }

    /// The colour at (`u`, `v`) for a pixel covering `texels` texels of
    /// the full picture across: bilinear within the two levels around that
    /// footprint, blended between them.
    fn sample(&self, u: f64, v: f64, texels: f64) -> [f32; 3] {
        let lod = texels.max(1.0).log2().min((self.levels.len() - 1) as f64);
        let lo = lod.floor() as usize;
        let f = (lod - lo as f64) as f32;
        let a = bilinear(&self.levels[lo], u, v);
        if f == 0.0 || lo + 1 >= self.levels.len() {
            return a;
        }
        let b = bilinear(&self.levels[lo + 1], u, v);
        [0, 1, 2].map(|c| a[c] + (b[c] - a[c]) * f)
    }
}

/// `t` halved (rounding up) on each side longer than 1 px.
fn halved(t: &Texture) -> Texture {
    let (w, h) = (t.width as usize, t.height as usize);
    let (nw, nh) = (w.div_ceil(2), h.div_ceil(2));
    let mut rgb = Vec::with_capacity(nw * nh * 3);
    for y in 0..nh {
        for x in 0..nw {
            let mut sum = [0u32; 3];
            let mut n = 0u32;
            for yy in (2 * y)..(2 * y + 2).min(h) {
                for xx in (2 * x)..(2 * x + 2).min(w) {
                    let o = (yy * w + xx) * 3;
                    for (s, v) in sum.iter_mut().zip(&t.rgb[o..o + 3]) {
                        *s += u32::from(*v);
                    }
                    n += 1;
                }
            }
            rgb.extend(sum.map(|s| ((s + n / 2) / n) as u8));
        }
    }
    Texture {
        width: nw as u32,
        height: nh as u32,
        rgb,
    }
}

/// Bilinear sample of `t` at (`u`, `v`) (as [`Texture::sample`] takes
/// them), 0..1 a channel; clamped at the edges.
fn bilinear(t: &Texture, u: f64, v: f64) -> [f32; 3] {
    let (w, h) = (t.width as usize, t.height as usize);
    let fx = (u.clamp(0.0, 1.0) * w as f64 - 0.5).max(0.0);
    let fy = ((1.0 - v.clamp(0.0, 1.0)) * h as f64 - 0.5).max(0.0);
    let (x0, y0) = ((fx as usize).min(w - 1), (fy as usize).min(h - 1));
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (ax, ay) = ((fx - x0 as f64) as f32, (fy - y0 as f64) as f32);
    let at = |x: usize, y: usize, c: usize| f32::from(t.rgb[(y * w + x) * 3 + c]);
    [0, 1, 2].map(|c| {
        let top = at(x0, y0, c) + (at(x1, y0, c) - at(x0, y0, c)) * ax;
        let bottom = at(x0, y1, c) + (at(x1, y1, c) - at(x0, y1, c)) * ax;
        (top + (bottom - top) * ay) / 255.0
    })
}

#[derive(Debug, Clone)]
struct Solid {
    lo: [f64; 3],
    hi: [f64; 3],
    albedo: [f32; 3],
}

/// An object prepared for one render: its box in the frame the ray is
/// intersected in (the home frame when not turned, else its own), and the
/// eye in that frame.
struct ObjectBox<'a> {
    lo: [f64; 3],
    hi: [f64; 3],
    /// cos and sin of the turn; `None`: not turned, intersected in the home frame.
    turn: Option<(f64, f64)>,
    /// The eye in the frame the box is given in.
    eye: [f64; 3],
    base: [f64; 3],
    size: [f64; 3],
    /// The flat colour, or the skin's mean (bare faces).
    albedo: [f32; 3],
    skin: &'a Skin,
}

impl ObjectBox<'_> {
    /// A ray direction of the home frame in the box's frame.
    fn local(&self, d: [f64; 3]) -> [f64; 3] {
        match self.turn {
            None => d,
            Some((c, s)) => [c * d[0] + s * d[1], -s * d[0] + c * d[1], d[2]],
        }
    }
}

/// A home ready to render: its solids, lights and objects.
#[derive(Debug, Clone)]
pub struct Scene {
    room: [f64; 3],
    solids: Vec<Solid>,
    objects: Vec<PlacedObject>,
    lights: Vec<([f64; 3], f64)>,
    lights_on: Vec<bool>,
    light_tints: Vec<[f64; 3]>,
    ambient_tint: [f64; 3],
    /// Light level everywhere with every light off (0..1).
    pub ambient: f64,
    /// Sensor noise, standard deviation in 0–255 levels.
    pub noise_sigma: f64,
}

const BOARD_M: f64 = 0.02;
const TOP_SLAB_M: f64 = 0.04;
const WHITE: [f64; 3] = [1.0, 1.0, 1.0];

/// A tint with each component in 0..=1 (NaN as 0).
fn tint(rgb: [f64; 3]) -> [f64; 3] {
    rgb.map(|c| if c.is_nan() { 0.0 } else { c.clamp(0.0, 1.0) })
}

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
            light_tints: vec![WHITE; map.lights.len()],
            ambient_tint: WHITE,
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

    /// Tints light `i` (in the map's order): each channel of what it lights
    /// is scaled by the tint's component, clamped to 0..=1 (NaN as 0); white,
    /// `[1.0, 1.0, 1.0]`, unless set. False if there is no such light.
    pub fn set_light_tint(&mut self, i: usize, rgb: [f64; 3]) -> bool {
        match self.light_tints.get_mut(i) {
            Some(t) => {
                *t = tint(rgb);
                true
            }
            None => false,
        }
    }

    /// Light `i`'s tint, if there is such a light.
    pub fn light_tint(&self, i: usize) -> Option<[f64; 3]> {
        self.light_tints.get(i).copied()
    }

    /// Tints the ambient level, as [`Scene::set_light_tint`] does a light.
    pub fn set_ambient_tint(&mut self, rgb: [f64; 3]) {
        self.ambient_tint = tint(rgb);
    }

    /// The ambient level's tint.
    pub fn ambient_tint(&self) -> [f64; 3] {
        self.ambient_tint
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

    /// Light level (0..1) at `p_m`, untinted (as if every tint were white).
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

    /// Light level (0..1) of each channel at `p_m`, each light and the
    /// ambient scaled by their tints; with every tint white each channel is
    /// [`Scene::light_at`].
    pub fn light_rgb_at(&self, p_m: [f64; 3]) -> [f64; 3] {
        let mut level = self.ambient_tint.map(|t| self.ambient * t);
        for (l, (pos, radius)) in self.lights.iter().enumerate() {
            if self.lights_on[l] {
                let d2 = dot(sub(p_m, *pos), sub(p_m, *pos));
                let f = 1.0 / (1.0 + d2 / (radius * radius));
                let t = self.light_tints[l];
                for c in 0..3 {
                    level[c] += f * t[c];
                }
            }
        }
        level.map(|c| c.min(1.0))
    }

    /// Renders the view, with noise drawn from `rng`.
    pub fn render(&self, view: &View, rng: &mut Xoshiro256PlusPlus) -> Frame {
        let (w, h) = (view.width as usize, view.height as usize);
        let mut rgb = vec![0u8; w * h * 3];
        let mut depth_m = vec![f32::INFINITY; w * h];
        let e = view.eye_m;
        let boxes: Vec<ObjectBox<'_>> = self.objects.iter().map(|o| object_box(o, e)).collect();
        // The angle one pixel spans at the image's centre.
        let px_rad = 2.0 * (view.hfov_rad / 2.0).tan() / f64::from(view.width.max(1));
        for py in 0..h {
            for px in 0..w {
                let d = view.ray(px as f64 + 0.5, py as f64 + 0.5);
                let inv = inverse(d);
                let (mut t_hit, mut colour, mut face) = self.room_hit(e, d, inv);
                for s in &self.solids {
                    if let Some((t, axis)) = slab(s.lo, s.hi, e, inv) {
                        if t < t_hit {
                            t_hit = t;
                            colour = s.albedo;
                            face = (axis, d[axis] < 0.0);
                        }
                    }
                }
                // The object hit, with the ray in its frame.
                let mut object: Option<(&ObjectBox<'_>, [f64; 3])> = None;
                for b in &boxes {
                    let dl = b.local(d);
                    let invl = if b.turn.is_some() { inverse(dl) } else { inv };
                    if let Some((t, axis)) = slab(b.lo, b.hi, b.eye, invl) {
                        if t < t_hit {
                            t_hit = t;
                            colour = b.albedo;
                            face = (axis, dl[axis] < 0.0);
                            object = Some((b, dl));
                        }
                    }
                }
                if let Some((b, dl)) = object {
                    let hit = Face::hit(face.0, dl);
                    if let Some(tex) = b.skin.faces[hit.index()].as_deref() {
                        // The point hit, in the object's frame about its base.
                        let mut l = [0.0; 3];
                        for k in 0..3 {
                            l[k] = b.eye[k] + dl[k] * t_hit;
                        }
                        if b.turn.is_none() {
                            l = sub(l, b.base);
                        }
                        let ([u, v], [fw, fh]) = hit.uv(l, b.size);
                        // The pixel's footprint on the face, metres: the
                        // geometric mean of its two axes (across, and
                        // along the slant).
                        let slant = dl[face.0].abs().max(0.05);
                        let across_m = t_hit * px_rad / slant.sqrt();
                        let top = &tex.levels[0];
                        let per_m = (f64::from(top.width) / fw).max(f64::from(top.height) / fh);
                        colour = tex.sample(u, v, across_m * per_m);
                    }
                }
                let p = [
                    e[0] + d[0] * t_hit,
                    e[1] + d[1] * t_hit,
                    e[2] + d[2] * t_hit,
                ];
                let facing = match face {
                    (2, true) => 1.0,
                    (2, false) => 0.7,
                    _ => 0.85,
                };
                let light = self.light_rgb_at(p);
                let o = (py * w + px) * 3;
                for c in 0..3 {
                    let shade = facing * light[c];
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

/// Per-axis reciprocals of a ray direction (huge for a zero component).
fn inverse(d: [f64; 3]) -> [f64; 3] {
    d.map(|c| if c.abs() < 1e-12 { 1e12 } else { 1.0 / c })
}

/// `o` prepared for rendering from `eye`: an unturned object keeps its box
/// in the home frame (exactly as before turns existed), a turned one is
/// intersected in its own frame, origin at its base.
fn object_box(o: &PlacedObject, eye: [f64; 3]) -> ObjectBox<'_> {
    let albedo = match o.skin.mean_rgb() {
        Some(m) => m.map(|c| (c / 255.0) as f32),
        None => albedo(o.rgb),
    };
    let (half_x, half_y) = (o.size_m[0] / 2.0, o.size_m[1] / 2.0);
    let base = o.base_m;
    if o.yaw_rad == 0.0 || !o.yaw_rad.is_finite() {
        return ObjectBox {
            lo: [base[0] - half_x, base[1] - half_y, base[2]],
            hi: [base[0] + half_x, base[1] + half_y, base[2] + o.size_m[2]],
            turn: None,
            eye,
            base,
            size: o.size_m,
            albedo,
            skin: &o.skin,
        };
    }
    let (s, c) = o.yaw_rad.sin_cos();
    let r = sub(eye, base);
    ObjectBox {
        lo: [-half_x, -half_y, 0.0],
        hi: [half_x, half_y, o.size_m[2]],
        turn: Some((c, s)),
        eye: [c * r[0] + s * r[1], -s * r[0] + c * r[1], r[2]],
        base,
        size: o.size_m,
        albedo,
        skin: &o.skin,
    }
}

/// Where a ray enters the box `lo`..`hi`: (t, axis of the face).
fn slab(lo: [f64; 3], hi: [f64; 3], e: [f64; 3], inv: [f64; 3]) -> Option<(f64, usize)> {
    let mut t0 = 0.0f64;
    let mut t1 = f64::INFINITY;
    let mut axis = 0;
    for k in 0..3 {
        let (mut a, mut b) = ((lo[k] - e[k]) * inv[k], (hi[k] - e[k]) * inv[k]);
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

/// A standard normal draw.
fn gauss(rng: &mut Xoshiro256PlusPlus) -> f64 {
    StandardNormal.sample(rng)
}
