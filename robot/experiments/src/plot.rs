//! Line plots written as PNG with plotters' bitmap backend: headless, real
//! text (DejaVu Sans, loaded once from the system's fonts), axes with
//! labelled ticks, a legend, one line per series.

use std::path::Path;
use std::sync::OnceLock;

use crate::error::{refuse, Error, Result};
use plotters::prelude::*;
use plotters::style::{register_font, FontStyle};

const W: u32 = 900;
const H: u32 = 560;

/// The font the plots are written in: Debian's `fonts-dejavu-core`.
/// `HOMESEEK_PLOT_FONT` names another TrueType file.
pub const FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";

/// The family name the font is registered under.
pub(crate) const FAMILY: &str = "sans-serif";

/// A series: name, colour and points.
pub struct Series<'a> {
    pub name: &'a str,
    pub rgb: [u8; 3],
    pub points: Vec<(f64, f64)>,
}

/// Registers the plots' font once per process.
pub(crate) fn font() -> Result<()> {
    static LOADED: OnceLock<std::result::Result<(), String>> = OnceLock::new();
    LOADED
        .get_or_init(|| {
            let path = std::env::var_os("HOMESEEK_PLOT_FONT")
                .map_or_else(|| FONT.into(), std::path::PathBuf::from);
            let bytes = std::fs::read(&path).map_err(|e| {
                format!(
                    "the plots need the font {} ({e}): install Debian's fonts-dejavu-core, or name a TrueType file in HOMESEEK_PLOT_FONT",
                    path.display()
                )
            })?;
            // plotters keeps registered fonts for the whole process.
            let bytes: &'static [u8] = Box::leak(bytes.into_boxed_slice());
            register_font(FAMILY, FontStyle::Normal, bytes)
                .map_err(|_| format!("{} is not a TrueType font", path.display()))
        })
        .clone()
        .map_err(Error::Plot)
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
    font()?;
    let y_max = if y_max.is_finite() && y_max > 0.0 {
        y_max
    } else {
        1.0
    };
    let x_max = series
        .iter()
        .flat_map(|s| s.points.iter().map(|p| p.0))
        .fold(1.0f64, f64::max);
    draw(path, title, x_label, y_label, series, x_max, y_max, mark_y)
        .map_err(|e| Error::Plot(format!("plotting {}: {e}", path.display())))?;
    if !path.is_file() {
        refuse!("plotting {}: no file was written", path.display());
    }
    Ok(())
}

/// A tick's label: whole numbers without decimals.
fn tick(v: f64) -> String {
    if v.abs() >= 100.0 || v == v.round() {
        format!("{v:.0}")
    } else if ((v * 10.0).round() - v * 10.0).abs() < 1e-9 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

#[allow(clippy::too_many_arguments)]
fn draw(
    path: &Path,
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
    x_max: f64,
    y_max: f64,
    mark_y: Option<f64>,
) -> std::result::Result<(), Box<dyn std::error::Error>> {
    let root = BitMapBackend::new(path, (W, H)).into_drawing_area();
    root.fill(&WHITE)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, (FAMILY, 22))
        .margin(16)
        .x_label_area_size(48)
        .y_label_area_size(64)
        .build_cartesian_2d(0.0..x_max, 0.0..y_max)?;
    chart
        .configure_mesh()
        .x_desc(x_label)
        .y_desc(y_label)
        .label_style((FAMILY, 15))
        .axis_desc_style((FAMILY, 17))
        .x_label_formatter(&|v| tick(*v))
        .y_label_formatter(&|v| tick(*v))
        .light_line_style(RGBColor(242, 242, 242))
        .bold_line_style(RGBColor(205, 205, 205))
        .draw()?;
    if let Some(m) = mark_y {
        // Dashed: one short segment every 1/60 of the width.
        let dash = x_max / 60.0;
        let grey = RGBColor(120, 120, 120).stroke_width(2);
        let mut x = 0.0;
        while x < x_max {
            let end = (x + dash / 2.0).min(x_max);
            chart.draw_series(LineSeries::new([(x, m), (end, m)], grey))?;
            x += dash;
        }
    }
    for s in series {
        let colour = RGBColor(s.rgb[0], s.rgb[1], s.rgb[2]);
        let points = s.points.iter().map(|&(x, y)| (x, y.clamp(0.0, y_max)));
        chart
            .draw_series(LineSeries::new(points, colour.stroke_width(2)))?
            .label(s.name)
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 24, y)], colour.stroke_width(3)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .label_font((FAMILY, 15))
        .background_style(WHITE.mix(0.85))
        .border_style(RGBColor(160, 160, 160))
        .draw()?;
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn writes_a_png_with_text() {
        let dir = std::env::temp_dir().join(format!("homeseek-plot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("p.png");
        line_plot_range(
            &path,
            "Figure: rate against TH_tag",
            "TH_tag",
            "rate",
            &[Series {
                name: "with feedback",
                rgb: [30, 80, 200],
                points: vec![(0.1, 0.5), (0.3, 0.9), (0.5, 0.7)],
            }],
            1.0,
            Some(0.95),
        )
        .unwrap();
        let bytes = std::fs::read(&path).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        assert!(bytes.len() > 5_000, "{} bytes", bytes.len());
    }
}
