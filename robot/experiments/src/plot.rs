//! A small headless line plot written as PNG (no fonts or system libraries
//! needed): axes with ticks, a 5 × 7 bitmap font for the labels, one
//! polyline per series.

use std::path::Path;

use anyhow::{Context, Result};

const W: usize = 900;
const H: usize = 560;
const LEFT: usize = 80;
const RIGHT: usize = 30;
const TOP: usize = 40;
const BOTTOM: usize = 60;

/// A series: name, colour and points.
pub struct Series<'a> {
    pub name: &'a str,
    pub rgb: [u8; 3],
    pub points: Vec<(f64, f64)>,
}

struct Canvas {
    px: Vec<u8>,
}

impl Canvas {
    fn new() -> Self {
        Self {
            px: vec![255; W * H * 3],
        }
    }
    fn set(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < W && (y as usize) < H {
            let i = (y as usize * W + x as usize) * 3;
            self.px[i..i + 3].copy_from_slice(&c);
        }
    }
    fn line(&mut self, (x0, y0): (i64, i64), (x1, y1): (i64, i64), c: [u8; 3], thick: i64) {
        let (dx, dy) = ((x1 - x0).abs(), -(y1 - y0).abs());
        let (sx, sy) = (if x0 < x1 { 1 } else { -1 }, if y0 < y1 { 1 } else { -1 });
        let (mut x, mut y, mut err) = (x0, y0, dx + dy);
        loop {
            for ox in 0..thick {
                for oy in 0..thick {
                    self.set(x + ox, y + oy, c);
                }
            }
            if x == x1 && y == y1 {
                break;
            }
            let e2 = 2 * err;
            if e2 >= dy {
                err += dy;
                x += sx;
            }
            if e2 <= dx {
                err += dx;
                y += sy;
            }
        }
    }
    fn text(&mut self, x: i64, y: i64, s: &str, c: [u8; 3], scale: i64) {
        let mut cx = x;
        for ch in s.chars() {
            let rows = glyph(ch);
            for (ry, bits) in rows.iter().enumerate() {
                for bx in 0..5 {
                    if bits & (0b10000 >> bx) != 0 {
                        for ox in 0..scale {
                            for oy in 0..scale {
                                self.set(cx + bx * scale + ox, y + ry as i64 * scale + oy, c);
                            }
                        }
                    }
                }
            }
            cx += 6 * scale;
        }
    }
}

fn glyph(c: char) -> [u8; 7] {
    match c {
        '0' => [0x0E, 0x11, 0x13, 0x15, 0x19, 0x11, 0x0E],
        '1' => [0x04, 0x0C, 0x04, 0x04, 0x04, 0x04, 0x0E],
        '2' => [0x0E, 0x11, 0x01, 0x02, 0x04, 0x08, 0x1F],
        '3' => [0x1F, 0x02, 0x04, 0x02, 0x01, 0x11, 0x0E],
        '4' => [0x02, 0x06, 0x0A, 0x12, 0x1F, 0x02, 0x02],
        '5' => [0x1F, 0x10, 0x1E, 0x01, 0x01, 0x11, 0x0E],
        '6' => [0x06, 0x08, 0x10, 0x1E, 0x11, 0x11, 0x0E],
        '7' => [0x1F, 0x01, 0x02, 0x04, 0x08, 0x08, 0x08],
        '8' => [0x0E, 0x11, 0x11, 0x0E, 0x11, 0x11, 0x0E],
        '9' => [0x0E, 0x11, 0x11, 0x0F, 0x01, 0x02, 0x0C],
        '.' => [0, 0, 0, 0, 0, 0x0C, 0x0C],
        '-' => [0, 0, 0, 0x1F, 0, 0, 0],
        '(' => [0x02, 0x04, 0x08, 0x08, 0x08, 0x04, 0x02],
        ')' => [0x08, 0x04, 0x02, 0x02, 0x02, 0x04, 0x08],
        ':' => [0, 0x0C, 0x0C, 0, 0x0C, 0x0C, 0],
        '/' => [0x01, 0x01, 0x02, 0x04, 0x08, 0x10, 0x10],
        'S' => [0x0F, 0x10, 0x10, 0x0E, 0x01, 0x01, 0x1E],
        'a' => [0, 0, 0x0E, 0x01, 0x0F, 0x11, 0x0F],
        'b' => [0x10, 0x10, 0x16, 0x19, 0x11, 0x11, 0x1E],
        'c' => [0, 0, 0x0E, 0x10, 0x10, 0x11, 0x0E],
        'd' => [0x01, 0x01, 0x0D, 0x13, 0x11, 0x11, 0x0F],
        'e' => [0, 0, 0x0E, 0x11, 0x1F, 0x10, 0x0E],
        'g' => [0, 0x0F, 0x11, 0x11, 0x0F, 0x01, 0x0E],
        'h' => [0x10, 0x10, 0x16, 0x19, 0x11, 0x11, 0x11],
        'i' => [0x04, 0, 0x0C, 0x04, 0x04, 0x04, 0x0E],
        'k' => [0x10, 0x10, 0x12, 0x14, 0x18, 0x14, 0x12],
        'l' => [0x0C, 0x04, 0x04, 0x04, 0x04, 0x04, 0x0E],
        'm' => [0, 0, 0x1A, 0x15, 0x15, 0x11, 0x11],
        'n' => [0, 0, 0x16, 0x19, 0x11, 0x11, 0x11],
        'o' => [0, 0, 0x0E, 0x11, 0x11, 0x11, 0x0E],
        'p' => [0, 0, 0x1E, 0x11, 0x1E, 0x10, 0x10],
        'r' => [0, 0, 0x16, 0x19, 0x10, 0x10, 0x10],
        's' => [0, 0, 0x0E, 0x10, 0x0E, 0x01, 0x1E],
        't' => [0x08, 0x08, 0x1C, 0x08, 0x08, 0x09, 0x06],
        'u' => [0, 0, 0x11, 0x11, 0x11, 0x13, 0x0D],
        'v' => [0, 0, 0x11, 0x11, 0x11, 0x0A, 0x04],
        'w' => [0, 0, 0x11, 0x11, 0x15, 0x15, 0x0A],
        'x' => [0, 0, 0x11, 0x0A, 0x04, 0x0A, 0x11],
        'y' => [0, 0, 0x11, 0x11, 0x0F, 0x01, 0x0E],
        'f' => [0x06, 0x09, 0x08, 0x1C, 0x08, 0x08, 0x08],
        'j' => [0x02, 0x00, 0x06, 0x02, 0x02, 0x12, 0x0C],
        'q' => [0x00, 0x00, 0x0D, 0x13, 0x0F, 0x01, 0x01],
        'z' => [0x00, 0x00, 0x1F, 0x02, 0x04, 0x08, 0x1F],
        ',' => [0x00, 0x00, 0x00, 0x00, 0x0C, 0x04, 0x08],
        '%' => [0x18, 0x19, 0x02, 0x04, 0x08, 0x13, 0x03],
        '=' => [0x00, 0x00, 0x1F, 0x00, 0x1F, 0x00, 0x00],
        '+' => [0x00, 0x04, 0x04, 0x1F, 0x04, 0x04, 0x00],
        '_' => [0x00, 0x00, 0x00, 0x00, 0x00, 0x00, 0x1F],
        '<' => [0x02, 0x04, 0x08, 0x10, 0x08, 0x04, 0x02],
        '>' => [0x08, 0x04, 0x02, 0x01, 0x02, 0x04, 0x08],
        // Capitals in the small letters' shapes (the font has no others).
        c if c.is_ascii_uppercase() => glyph(c.to_ascii_lowercase()),
        _ => [0; 7],
    }
}

fn fmt_tick(v: f64) -> String {
    if v >= 100.0 || v == v.round() {
        format!("{v:.0}")
    } else {
        format!("{v:.1}")
    }
}

/// Plots `series` (y in 0..1) against x in 0..x_max, with a dashed
/// horizontal line at `mark_y`, to `path`.
pub fn line_plot(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
    mark_y: f64,
) -> Result<()> {
    line_plot_range(path, title, x_label, y_label, series, 1.0, Some(mark_y))
}

/// Plots `series` (y in 0..y_max) against x in 0..x_max, with a dashed
/// horizontal line at `mark_y` if given, to `path`.
pub fn line_plot_range(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
    y_max: f64,
    mark_y: Option<f64>,
) -> Result<()> {
    let y_max = if y_max.is_finite() && y_max > 0.0 {
        y_max
    } else {
        1.0
    };
    let mut c = Canvas::new();
    let x_max = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .fold(1.0f64, f64::max);
    let (pw, ph) = ((W - LEFT - RIGHT) as f64, (H - TOP - BOTTOM) as f64);
    let to_px = |x: f64, y: f64| -> (i64, i64) {
        (
            (LEFT as f64 + x / x_max * pw).round() as i64,
            (TOP as f64 + (1.0 - (y / y_max).clamp(0.0, 1.0)) * ph).round() as i64,
        )
    };
    let grey = [210, 210, 210];
    let black = [0, 0, 0];
    for k in 0..=10 {
        let y = k as f64 / 10.0 * y_max;
        let (x0, py) = to_px(0.0, y);
        let (x1, _) = to_px(x_max, y);
        c.line((x0, py), (x1, py), grey, 1);
        if k % 2 == 0 {
            let label = fmt_tick(y);
            c.text(
                LEFT as i64 - 8 - label.len() as i64 * 12,
                py - 7,
                &label,
                black,
                2,
            );
        }
    }
    let step = {
        let raw = x_max / 8.0;
        let mag = 10f64.powf(raw.log10().floor());
        [1.0, 2.0, 5.0, 10.0]
            .iter()
            .map(|m| m * mag)
            .find(|s| *s >= raw)
            .unwrap_or(raw)
    };
    let mut x = 0.0;
    while x <= x_max + 1e-9 {
        let (px, y0) = to_px(x, 0.0);
        let (_, y1) = to_px(x, y_max);
        c.line((px, y0), (px, y1), grey, 1);
        let label = fmt_tick(x);
        c.text(px - (label.len() as i64 * 6), y0 + 8, &label, black, 2);
        x += step;
    }
    let (ax0, ay0) = to_px(0.0, 0.0);
    let (ax1, ay1) = to_px(x_max, y_max);
    c.line((ax0, ay0), (ax1, ay0), black, 2);
    c.line((ax0, ay0), (ax0, ay1), black, 2);
    if let Some(mark_y) = mark_y {
        let (mx0, my) = to_px(0.0, mark_y);
        let (mx1, _) = to_px(x_max, mark_y);
        let mut mx = mx0;
        while mx < mx1 {
            c.line((mx, my), ((mx + 8).min(mx1), my), [120, 120, 120], 2);
            mx += 16;
        }
    }
    for s in series {
        for w in s.points.windows(2) {
            c.line(to_px(w[0].0, w[0].1), to_px(w[1].0, w[1].1), s.rgb, 2);
        }
    }
    c.text((W / 2) as i64 - title.len() as i64 * 6, 4, title, black, 2);
    c.text((W / 2) as i64 - 60, H as i64 - 26, x_label, black, 2);
    c.text(6, TOP as i64 - 17, y_label, black, 2);
    for (k, s) in series.iter().enumerate() {
        let (lx, ly) = (
            W as i64 - RIGHT as i64 - 150,
            TOP as i64 + 12 + 22 * k as i64,
        );
        c.line((lx, ly + 6), (lx + 30, ly + 6), s.rgb, 3);
        c.text(lx + 40, ly, s.name, black, 2);
    }
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), W as u32, H as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header()?;
    writer.write_image_data(&c.px)?;
    Ok(())
}
