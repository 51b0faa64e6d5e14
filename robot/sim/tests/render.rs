//! The renderer: what the simulated cameras see of a home map and the
//! objects placed in it (occlusion, lights and their tints, textures, turns,
//! seeded noise, the depth image).

use std::sync::Arc;

use homeseek_search::camera::{Frame, View};
use homeseek_search::map::HomeMap;
use homeseek_search::vec3::{dot, sub};
use homeseek_sim::render::{Face, PlacedObject, Scene, Skin, Texture, TextureError};
use rand::SeedableRng;
use rand_xoshiro::Xoshiro256PlusPlus;

/// A 4 m box room with one table and one light.
const MAP: &str = include_str!("data/box.toml");

fn scene() -> Scene {
    Scene::new(&HomeMap::parse(MAP, "t").unwrap())
}

fn book(base: [f64; 3]) -> PlacedObject {
    PlacedObject {
        class: "book".into(),
        base_m: base,
        size_m: [0.22, 0.16, 0.04],
        yaw_rad: 0.0,
        rgb: [200, 30, 40],
        skin: Skin::none(),
    }
}

fn pixel(f: &Frame, u: u32, v: u32) -> [u8; 3] {
    let o = ((v * f.width + u) * 3) as usize;
    [f.rgb[o], f.rgb[o + 1], f.rgb[o + 2]]
}

#[test]
fn the_book_shows_where_it_lies_and_its_depth_is_the_range() {
    let mut s = scene();
    s.place(book([2.0, 2.0, 0.75]));
    let v = View::looking_at([0.5, 0.5, 2.0], [2.0, 2.0, 0.77], 0.5, 160, 120);
    let f = s.render(&v, &mut Xoshiro256PlusPlus::seed_from_u64(1));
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
    let f = s.render(&v, &mut Xoshiro256PlusPlus::seed_from_u64(2));
    let reds = f.rgb.chunks(3).filter(|p| p[0] > 120 && p[1] < 60).count();
    assert_eq!(reds, 0);
    // From low down, it shows under the table.
    let v = View::looking_at([2.0, 0.6, 0.3], [2.0, 2.0, 0.02], 0.6, 80, 60);
    let f = s.render(&v, &mut Xoshiro256PlusPlus::seed_from_u64(2));
    let reds = f.rgb.chunks(3).filter(|p| p[0] > 120 && p[1] < 60).count();
    assert!(reds > 10, "{reds}");
}

#[test]
fn switching_the_light_off_darkens_the_frame() {
    let mut s = scene();
    let v = View::looking_at([0.5, 0.5, 2.0], [2.0, 2.0, 0.75], 1.0, 40, 30);
    let lit: u64 = s
        .render(&v, &mut Xoshiro256PlusPlus::seed_from_u64(3))
        .rgb
        .iter()
        .map(|c| u64::from(*c))
        .sum();
    assert!(s.set_light(0, false));
    assert!(!s.set_light(5, false));
    let dark: u64 = s
        .render(&v, &mut Xoshiro256PlusPlus::seed_from_u64(3))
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
        s.render(&v, &mut Xoshiro256PlusPlus::seed_from_u64(9)),
        s.render(&v, &mut Xoshiro256PlusPlus::seed_from_u64(9))
    );
    assert_ne!(
        s.render(&v, &mut Xoshiro256PlusPlus::seed_from_u64(9)).rgb,
        s.render(&v, &mut Xoshiro256PlusPlus::seed_from_u64(10)).rgb
    );
}

fn top_down(z: f64, hfov: f64) -> View {
    View::looking_at([2.0, 2.0, z], [2.0, 2.0, 0.0], hfov, 80, 80)
}

fn pixel_at(f: &Frame, v: &View, p: [f64; 3]) -> [u8; 3] {
    let (u, w) = v.project(p).unwrap();
    pixel(f, u as u32, w as u32)
}

fn is_red(p: [u8; 3]) -> bool {
    p[0] > 120 && p[1] < 60 && p[2] < 60
}

#[test]
fn a_turned_object_covers_a_turned_footprint() {
    let v = top_down(2.4, 1.0);
    let stick = |yaw: f64| PlacedObject {
        class: "stick".into(),
        base_m: [2.0, 2.0, 0.75],
        size_m: [0.8, 0.08, 0.04],
        yaw_rad: yaw,
        rgb: [220, 20, 20],
        skin: Skin::none(),
    };
    // The red pixels' extent across (u) and down (v) the image.
    let extent = |yaw: f64| {
        let mut s = scene();
        s.place(stick(yaw));
        let f = s.render(&v, &mut Xoshiro256PlusPlus::seed_from_u64(4));
        let (mut u0, mut u1, mut v0, mut v1) = (u32::MAX, 0, u32::MAX, 0);
        for y in 0..f.height {
            for x in 0..f.width {
                if is_red(pixel(&f, x, y)) {
                    (u0, u1, v0, v1) = (u0.min(x), u1.max(x), v0.min(y), v1.max(y));
                }
            }
        }
        (u1 - u0 + 1, v1 - v0 + 1, f)
    };
    let (du, dv, _) = extent(0.0);
    assert!(du > 4 * dv, "{du} × {dv}");
    let (du, dv, _) = extent(std::f64::consts::FRAC_PI_2);
    assert!(dv > 4 * du, "{du} × {dv}");
    // At 45° it lies along the diagonal, not along x.
    let (_, _, f) = extent(std::f64::consts::FRAC_PI_4);
    let r = 0.3 * std::f64::consts::FRAC_1_SQRT_2;
    assert!(is_red(pixel_at(&f, &v, [2.0 + r, 2.0 + r, 0.79])));
    assert!(is_red(pixel_at(&f, &v, [2.0 - r, 2.0 - r, 0.79])));
    assert!(!is_red(pixel_at(&f, &v, [2.3, 2.0, 0.79])));
    assert!(!is_red(pixel_at(&f, &v, [2.0, 2.3, 0.79])));
    // The depth of its top is the range, as for an unturned one.
    let d = f.depth_m[40 * 80 + 40];
    assert!((f64::from(d) - (2.4 - 0.79)).abs() < 0.01, "{d}");
}

/// 2 × 2 px: red, blue on the top row; green, yellow below.
fn quadrants() -> Arc<Texture> {
    let rgb = [[255, 0, 0], [0, 0, 255], [0, 255, 0], [255, 255, 0]].concat();
    Arc::new(Texture::new(2, 2, rgb).unwrap())
}

fn tile(yaw: f64, texture: Arc<Texture>) -> PlacedObject {
    PlacedObject {
        class: "tile".into(),
        base_m: [2.0, 2.0, 0.75],
        size_m: [0.4, 0.4, 0.1],
        yaw_rad: yaw,
        rgb: [128, 128, 128],
        skin: Skin::top(&texture),
    }
}

/// The dominant colour of a pixel: r, g, b, y(ellow), or '?'.
fn hue_name(p: [u8; 3]) -> char {
    let [r, g, b] = p.map(i32::from);
    match (r > 120, g > 120, b > 120) {
        (true, false, false) if g < 60 && b < 60 => 'r',
        (false, true, false) if r < 60 && b < 60 => 'g',
        (false, false, true) if r < 60 && g < 60 => 'b',
        (true, true, false) if b < 60 => 'y',
        _ => '?',
    }
}

#[test]
fn a_textured_top_shows_its_picture_and_turns_with_the_object() {
    let v = top_down(2.0, 0.6);
    // Seen from above: (−x, +y), (+x, +y), (−x, −y), (+x, −y) of the home frame.
    let corners = |yaw: f64| -> String {
        let mut s = scene();
        s.place(tile(yaw, quadrants()));
        let f = s.render(&v, &mut Xoshiro256PlusPlus::seed_from_u64(5));
        [[-0.1, 0.1], [0.1, 0.1], [-0.1, -0.1], [0.1, -0.1]]
            .iter()
            .map(|[x, y]| hue_name(pixel_at(&f, &v, [2.0 + x, 2.0 + y, 0.85])))
            .collect()
    };
    assert_eq!(corners(0.0), "rbgy");
    assert_eq!(corners(std::f64::consts::PI), "ygbr");
    // A quarter turn counter-clockwise (local x along +y): the picture turns with it.
    assert_eq!(corners(std::f64::consts::FRAC_PI_2), "byrg");
    // Left half red, right half blue: left and right of the face, swapped by half a turn.
    let halves = Arc::new(
        Texture::new(
            4,
            1,
            [[255, 0, 0], [255, 0, 0], [0, 0, 255], [0, 0, 255]].concat(),
        )
        .unwrap(),
    );
    for (yaw, want) in [(0.0, "rb"), (std::f64::consts::PI, "br")] {
        let mut s = scene();
        s.place(tile(yaw, halves.clone()));
        let f = s.render(&v, &mut Xoshiro256PlusPlus::seed_from_u64(6));
        let got: String = [-0.12, 0.12]
            .iter()
            .map(|x| hue_name(pixel_at(&f, &v, [2.0 + x, 2.0, 0.85])))
            .collect();
        assert_eq!(got, want, "yaw {yaw}");
    }
}

#[test]
fn the_sides_of_a_textured_object_show_its_mean_colour() {
    let halves = Arc::new(Texture::new(2, 1, [[255, 0, 0], [0, 0, 255]].concat()).unwrap());
    let mut s = scene();
    s.place(tile(0.0, halves));
    // Level with the tile, facing its −y side.
    let v = View::looking_at([2.0, 1.0, 0.8], [2.0, 2.0, 0.8], 0.5, 80, 60);
    let f = s.render(&v, &mut Xoshiro256PlusPlus::seed_from_u64(7));
    for x in [-0.12, 0.12] {
        let [r, g, b] = pixel_at(&f, &v, [2.0 + x, 1.8, 0.8]).map(i32::from);
        // Purple (half red, half blue) on both halves, darker than the lit top would be.
        assert!((r - b).abs() < 20 && r > g + 40 && r < 127, "{r} {g} {b}");
    }
}

#[test]
fn a_texture_must_fit_its_buffer() {
    assert_eq!(
        Texture::new(0, 2, vec![]),
        Err(TextureError::Empty {
            width: 0,
            height: 2
        })
    );
    assert!(matches!(
        Texture::new(2, 2, vec![0; 11]),
        Err(TextureError::Length {
            expected: 12,
            actual: 11,
            ..
        })
    ));
    let t = Texture::new(2, 1, vec![10, 20, 30, 30, 40, 50]).unwrap();
    assert_eq!(t.mean_rgb(), [20.0, 30.0, 40.0]);
    assert_eq!(t.sample(0.2, 0.5), [10, 20, 30]);
    assert_eq!(t.sample(0.8, 0.5), [30, 40, 50]);
    assert_eq!(t.sample(-3.0, f64::NAN), [10, 20, 30]);
    assert_eq!(t.sample(7.0, 2.0), [30, 40, 50]);
    let huge = Texture {
        width: u32::MAX,
        height: u32::MAX,
        rgb: vec![1; 3],
    };
    assert_eq!(huge.sample(0.0, 1.0), [1, 1, 1]);
    assert_eq!(huge.sample(1.0, 0.0), [0, 0, 0]);
    // Built by hand with the wrong length: the object's flat colour instead.
    let bad = Texture {
        width: 3,
        height: 3,
        rgb: vec![0; 5],
    };
    assert_eq!(Skin::top(&bad).face(Face::Top), None);
    let v = top_down(2.0, 0.6);
    let flat = |skin| {
        let mut s = scene();
        s.place(PlacedObject {
            skin,
            ..tile(0.0, quadrants())
        });
        s.render(&v, &mut Xoshiro256PlusPlus::seed_from_u64(8))
    };
    assert_eq!(flat(Skin::top(&bad)), flat(Skin::none()));
}

#[test]
fn a_side_shows_its_own_picture_upright_and_in_perspective() {
    // Red left half, blue right half on the −y side; yellow top half, green
    // bottom half on the +x side; nothing on top.
    let halves = Texture::new(
        16,
        1,
        (0..16)
            .flat_map(|i| if i < 8 { [255, 0, 0] } else { [0, 0, 255] })
            .collect(),
    )
    .unwrap();
    let rows = Texture::new(
        1,
        16,
        (0..16)
            .flat_map(|i| if i < 8 { [255, 255, 0] } else { [0, 255, 0] })
            .collect(),
    )
    .unwrap();
    let skin = Skin::none()
        .with(Face::MinusY, &halves)
        .with(Face::PlusX, &rows);
    let mut s = scene();
    s.place(PlacedObject {
        size_m: [0.4, 0.4, 0.2],
        skin,
        ..tile(0.0, quadrants())
    });
    // Level with the side, from −y and well to the left: the side at a
    // steep angle, its near (left) half wider in the image than its far half.
    let v = View::looking_at([1.3, 1.3, 0.85], [2.0, 1.8, 0.85], 1.2, 320, 240);
    let f = s.render(&v, &mut Xoshiro256PlusPlus::seed_from_u64(9));
    let at = |p: [f64; 3]| hue_name(pixel_at(&f, &v, p));
    assert_eq!((at([1.9, 1.8, 0.85]), at([2.1, 1.8, 0.85])), ('r', 'b'));
    let (l, _) = v.project([1.8, 1.8, 0.85]).unwrap();
    let (m, _) = v.project([2.0, 1.8, 0.85]).unwrap();
    let (r, _) = v.project([2.2, 1.8, 0.85]).unwrap();
    // Where red gives way to blue along the middle row: at the image of the
    // side's middle, not halfway between its ends as a flat stretch would put it.
    let (_, row) = v.project([2.0, 1.8, 0.85]).unwrap();
    let boundary = (l.round() as u32..r.round() as u32)
        .find(|&u| {
            let [pr, _, pb] = pixel(&f, u, row as u32);
            pb > pr
        })
        .unwrap() as f64;
    assert!((m - (l + r) / 2.0).abs() > 6.0, "{l} {m} {r}");
    assert!((boundary - m).abs() <= 1.5, "{boundary} vs {m} ({l}..{r})");
    // The +x side from +x: its top row on top.
    let v = View::looking_at([3.0, 2.0, 0.85], [2.0, 2.0, 0.85], 0.6, 120, 90);
    let f = s.render(&v, &mut Xoshiro256PlusPlus::seed_from_u64(10));
    let at = |p: [f64; 3]| hue_name(pixel_at(&f, &v, p));
    assert_eq!((at([2.2, 2.0, 0.9]), at([2.2, 2.0, 0.8])), ('y', 'g'));
}

#[test]
fn a_fine_picture_seen_from_afar_blends_as_a_camera_would() {
    // A 1 px checkerboard of black and white on a 40 cm top, 256 texels
    // across, seen from 6 m: each pixel covers many texels and shows their
    // grey, not one texel's black or white.
    let n = 256u32;
    let rgb: Vec<u8> = (0..n * n)
        .flat_map(|i| {
            let v = if (i % n + i / n) % 2 == 0 { 255 } else { 0 };
            [v, v, v]
        })
        .collect();
    let board = Texture::new(n, n, rgb).unwrap();
    let mut s = scene();
    s.noise_sigma = 0.0;
    s.place(PlacedObject {
        skin: Skin::top(&board),
        ..tile(0.0, quadrants())
    });
    let v = top_down(6.0, 0.5);
    let f = s.render(&v, &mut Xoshiro256PlusPlus::seed_from_u64(11));
    let mut seen = Vec::new();
    for dx in [-0.1, 0.0, 0.1] {
        for dy in [-0.1, 0.0, 0.1] {
            seen.push(i32::from(pixel_at(&f, &v, [2.0 + dx, 2.0 + dy, 0.85])[0]));
        }
    }
    let (lo, hi) = (*seen.iter().min().unwrap(), *seen.iter().max().unwrap());
    assert!(hi - lo < 30, "{seen:?}");
    assert!(lo > 40, "{seen:?}");
}

const TWO_LIGHTS: &str = r#"
name = "two"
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
name = "warm"
x_m = 1.0
y_m = 2.0
z_m = 2.4
radius_m = 1.0
[[light]]
name = "cool"
x_m = 3.0
y_m = 2.0
z_m = 2.4
radius_m = 1.0
[prior.book]
table = 1.0
"#;

/// Hue of a colour, degrees (0 red, 120 green, 240 blue).
fn hue_deg([r, g, b]: [f64; 3]) -> f64 {
    let (max, min) = (r.max(g).max(b), r.min(g).min(b));
    let c = (max - min).max(1e-9);
    let h = if max == r {
        (g - b) / c
    } else if max == g {
        (b - r) / c + 2.0
    } else {
        (r - g) / c + 4.0
    };
    (h * 60.0).rem_euclid(360.0)
}

/// Mean colour of a grey tile's top, seen from above.
fn grey_tile_mean(s: &Scene) -> [f64; 3] {
    let v = top_down(2.0, 0.2);
    let f = s.render(&v, &mut Xoshiro256PlusPlus::seed_from_u64(11));
    let mut sum = [0.0; 3];
    for p in f.rgb.chunks(3) {
        for c in 0..3 {
            sum[c] += f64::from(p[c]);
        }
    }
    sum.map(|c| c / (f.rgb.len() / 3) as f64)
}

#[test]
fn switching_off_the_warm_light_shifts_the_hue_to_the_cool_one() {
    let mut s = Scene::new(&HomeMap::parse(TWO_LIGHTS, "t").unwrap());
    s.place(PlacedObject {
        class: "tile".into(),
        base_m: [2.0, 2.0, 0.75],
        size_m: [1.0, 1.0, 0.02],
        yaw_rad: 0.0,
        rgb: [200, 200, 200],
        skin: Skin::none(),
    });
    assert!(s.set_light_tint(0, [1.0, 0.6, 0.3]));
    assert!(s.set_light_tint(1, [0.4, 0.7, 1.0]));
    assert!(!s.set_light_tint(2, [1.0, 0.0, 0.0]));
    assert_eq!(s.light_tint(1), Some([0.4, 0.7, 1.0]));
    let both = grey_tile_mean(&s);
    assert!(s.set_light(0, false));
    let cool = grey_tile_mean(&s);
    let (h_both, h_cool) = (hue_deg(both), hue_deg(cool));
    // Both on: faintly warm (red a little over blue); the cool one alone: clearly blue.
    assert!(both[0] > both[2] + 2.0, "{both:?}");
    assert!(cool[2] > cool[0] + 15.0, "{cool:?}");
    let turn = (h_both - h_cool).abs().min(360.0 - (h_both - h_cool).abs());
    assert!(turn > 90.0, "{h_both} → {h_cool}");
    assert!((180.0..=240.0).contains(&h_cool), "{h_cool}");
    // Untinted, the same switch only darkens: the grey stays grey.
    let mut s = Scene::new(&HomeMap::parse(TWO_LIGHTS, "t").unwrap());
    s.place(PlacedObject {
        class: "tile".into(),
        base_m: [2.0, 2.0, 0.75],
        size_m: [1.0, 1.0, 0.02],
        yaw_rad: 0.0,
        rgb: [200, 200, 200],
        skin: Skin::none(),
    });
    s.set_light(0, false);
    let [r, g, b] = grey_tile_mean(&s);
    assert!((r - b).abs() < 1.0 && (r - g).abs() < 1.0, "{r} {g} {b}");
}

#[test]
fn the_ambient_tint_colours_a_room_with_every_light_off() {
    let mut s = scene();
    s.set_light(0, false);
    s.ambient = 0.3;
    s.set_ambient_tint([0.2, 1.0, 0.2]);
    assert_eq!(s.ambient_tint(), [0.2, 1.0, 0.2]);
    let [r, g, b] = s.light_rgb_at([2.0, 2.0, 0.75]);
    assert!((r - 0.06).abs() < 1e-12 && (g - 0.3).abs() < 1e-12 && (b - 0.06).abs() < 1e-12);
    // Tints are clamped to 0..=1.
    s.set_ambient_tint([-1.0, f64::NAN, 7.0]);
    assert_eq!(s.ambient_tint(), [0.0, 0.0, 1.0]);
}

#[test]
fn white_tints_render_exactly_as_untinted_light() {
    let mut s = Scene::new(&HomeMap::parse(TWO_LIGHTS, "t").unwrap());
    s.place(book([2.0, 2.0, 0.75]));
    s.place(tile(0.7, quadrants()));
    let v = View::looking_at([0.5, 0.5, 2.0], [2.0, 2.0, 0.75], 1.0, 64, 48);
    let before = s.render(&v, &mut Xoshiro256PlusPlus::seed_from_u64(12));
    for p in [[2.0, 2.0, 0.75], [0.1, 3.9, 2.4], [1.0, 2.0, 2.3]] {
        let l = s.light_at(p);
        assert_eq!(s.light_rgb_at(p), [l, l, l]);
    }
    assert!(s.set_light_tint(0, [1.0, 1.0, 1.0]));
    assert!(s.set_light_tint(1, [1.0, 1.0, 1.0]));
    s.set_ambient_tint([1.0, 1.0, 1.0]);
    assert_eq!(
        s.render(&v, &mut Xoshiro256PlusPlus::seed_from_u64(12)),
        before
    );
    // A tint changes the frame; light_at stays the untinted level.
    let l = s.light_at([2.0, 2.0, 0.75]);
    s.set_light_tint(1, [0.5, 0.5, 1.0]);
    assert_ne!(
        s.render(&v, &mut Xoshiro256PlusPlus::seed_from_u64(12)),
        before
    );
    assert_eq!(s.light_at([2.0, 2.0, 0.75]), l);
}

#[test]
fn a_full_turn_or_none_leaves_the_footprint_where_it_was() {
    let v = top_down(2.4, 1.0);
    let frame = |yaw: f64| {
        let mut s = scene();
        s.place(PlacedObject {
            yaw_rad: yaw,
            size_m: [0.6, 0.2, 0.04],
            ..book([2.0, 2.0, 0.75])
        });
        s.render(&v, &mut Xoshiro256PlusPlus::seed_from_u64(13))
    };
    let reds =
        |f: &Frame| -> Vec<bool> { f.rgb.chunks(3).map(|p| p[0] > 120 && p[1] < 60).collect() };
    let straight = reds(&frame(0.0));
    assert!(straight.iter().filter(|r| **r).count() > 50);
    // Not bit-identical (a different path), but the same pixels are red.
    for yaw in [std::f64::consts::TAU, -std::f64::consts::PI, 1e-9, f64::NAN] {
        let turned = reds(&frame(yaw));
        let differ = straight.iter().zip(&turned).filter(|(a, b)| a != b).count();
        assert!(differ <= 2, "yaw {yaw}: {differ} pixels differ");
    }
}
