//! A home map drawn for its installer (`homeseek map check --png`): the
//! floor the robot reaches and the pockets it cannot, furniture by kind
//! with its shelf levels, the surfaces no camera mount sees, walls and
//! pillars, rooms, lights and the mounts, from a
//! [`homeseek_search::survey::Survey`].

use std::path::Path;

use homeseek_search::grid::Place;
use homeseek_search::map::HomeMap;
use homeseek_search::survey::Survey;
use plotters::prelude::*;

use crate::error::{refuse, Error, Result};
use crate::plot::{font, FAMILY};

/// Pixels a metre for a map of `wm` × `dm` m: about 900 × 700 px, at
/// least 640 px wide for the legend.
fn px_m(wm: f64, dm: f64) -> f64 {
    (900.0 / wm)
        .min(700.0 / dm)
        .clamp(20.0, 150.0)
        .max(572.0 / wm)
}

/// Draws `map` with what `survey` found of it to `path` (PNG).
pub fn draw_map(path: &Path, map: &HomeMap, survey: &Survey) -> Result<()> {
    font()?;
    draw(path, map, survey).map_err(|e| Error::Plot(format!("drawing {}: {e}", path.display())))?;
    if !path.is_file() {
        refuse!("drawing {}: no file was written", path.display());
    }
    Ok(())
}

fn draw(
    path: &Path,
    map: &HomeMap,
    s: &Survey,
) -> std::result::Result<(), Box<dyn std::error::Error>> {
    let (wm, dm) = (map.room.width_m, map.room.depth_m);
    // One scale on both axes: the plot's area is the map's at `px` a
    // metre, the rest the axes' labels (44 + 2 × 12 px across; caption,
    // 32 and 2 × 12 px down) and the legend (48 px).
    let px = px_m(wm, dm);
    let w = (wm * px).round() as u32 + 68;
    let h = (dm * px).round() as u32 + 90 + 48;
    let root = BitMapBackend::new(path, (w, h)).into_drawing_area();
    root.fill(&WHITE)?;
    let (chart_area, legend) = root.split_vertically(h - 48);
    let mut chart = ChartBuilder::on(&chart_area)
        .caption(
            format!("{}: {:.1} × {:.1} m", map.name, wm, dm),
            (FAMILY, 20),
        )
        .margin(12)
        .x_label_area_size(32)
        .y_label_area_size(44)
        .build_cartesian_2d(0.0..wm, 0.0..dm)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .label_style((FAMILY, 12))
        .draw()?;
    let r = s.nav.res_m;
    // The floor: reachable, a pocket, or taken.
    let reach = RGBColor(205, 236, 205);
    let pocket = RGBColor(250, 215, 160);
    chart.draw_series((0..s.nav.len()).filter(|&i| s.nav.is_free(i)).map(|i| {
        let (x, y) = s.nav.center(i);
        let c = if s.reachable[i] { reach } else { pocket };
        Rectangle::new(
            [(x - r / 2.0, y - r / 2.0), (x + r / 2.0, y + r / 2.0)],
            c.filled(),
        )
    }))?;
    // Floor no mount sees, hatched with a dot per cell.
    let g = &s.grid;
    chart.draw_series(
        (0..g.len())
            .filter(|&i| matches!(g.place(i), Place::Floor) && s.seen_by[i] == 0)
            .map(|i| {
                Circle::new(
                    (g.point(i)[0], g.point(i)[1]),
                    1,
                    RGBColor(150, 150, 150).filled(),
                )
            }),
    )?;
    for a in &map.areas {
        chart.draw_series(std::iter::once(Rectangle::new(
            [(a.x_m, a.y_m), (a.x_m + a.w_m, a.y_m + a.d_m)],
            RGBColor(90, 90, 160).stroke_width(1),
        )))?;
        chart.draw_series(std::iter::once(Text::new(
            a.name.clone(),
            (a.x_m + 0.08, a.y_m + a.d_m - 0.12),
            (FAMILY, 13).into_font().color(&RGBColor(90, 90, 160)),
        )))?;
    }
    for f in &map.furniture {
        let unseen = s.unseen.contains(&f.name);
        let fill = match f.kind.as_str() {
            "shelf" | "cabinet" => RGBColor(196, 164, 132),
            "desk" | "table" | "counter" => RGBColor(170, 190, 215),
            _ => RGBColor(200, 200, 200),
        };
        let edge = if unseen {
            RGBColor(210, 30, 30).stroke_width(3)
        } else {
            RGBColor(60, 60, 60).stroke_width(1)
        };
        let corners = [(f.x_m, f.y_m), (f.x_m + f.w_m, f.y_m + f.d_m)];
        chart.draw_series(std::iter::once(Rectangle::new(corners, fill.filled())))?;
        chart.draw_series(std::iter::once(Rectangle::new(corners, edge)))?;
        let levels = if f.levels_m.is_empty() {
            format!("{:.2} m", f.height_m)
        } else {
            let l: Vec<String> = f.levels_m.iter().map(|v| format!("{v:.1}")).collect();
            format!("{} / {:.1} m", l.join(" / "), f.height_m)
        };
        chart.draw_series(std::iter::once(Text::new(
            format!("{} {levels}", f.name),
            (f.x_m + 0.04, f.y_m + f.d_m / 2.0),
            (FAMILY, 11),
        )))?;
    }
    chart.draw_series(map.obstacles.iter().map(|o| {
        Rectangle::new(
            [(o.x_m, o.y_m), (o.x_m + o.w_m, o.y_m + o.d_m)],
            RGBColor(70, 70, 70).filled(),
        )
    }))?;
    for l in &map.lights {
        chart.draw_series(std::iter::once(Circle::new(
            (l.x_m, l.y_m),
            5,
            RGBColor(240, 200, 0).filled(),
        )))?;
    }
    for m in &map.camera_mounts {
        chart.draw_series(std::iter::once(TriangleMarker::new(
            (m.x_m, m.y_m),
            7,
            RGBColor(20, 20, 20).filled(),
        )))?;
        chart.draw_series(std::iter::once(Text::new(
            format!("{} ({:.1} m)", m.name, m.z_m),
            // Beside the mount, on the side with room for the label.
            (
                if m.x_m > wm - 1.6 {
                    m.x_m - 1.5
                } else {
                    m.x_m + 0.1
                },
                m.y_m + 0.1,
            ),
            (FAMILY, 11),
        )))?;
    }
    let note = format!(
        "green: floor the robot reaches ({:.1} m²)   orange: floor cut off from it ({:.1} m²)",
        s.reachable_m2, s.pockets_m2
    );
    legend.draw(&Text::new(note, (12, 6), (FAMILY, 12)))?;
    legend.draw(&Text::new(
        "grey dots: floor no camera sees   red edge: furniture no camera sees   ▲ camera mount   ● light",
        (12, 24),
        (FAMILY, 12),
    ))?;
    root.present()?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shipped_map_is_drawn() {
        let map = homeseek_search::map::HomeMap::load(Path::new("lpr-1")).unwrap();
        let s = homeseek_search::survey::survey(&map, 0.1, 16.0, 0.25).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let p = std::env::var_os("HOMESEEK_KEEP_PNG")
            .map_or_else(|| dir.path().join("lpr-1.png"), std::path::PathBuf::from);
        draw_map(&p, &map, &s).unwrap();
        let bytes = std::fs::read(&p).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n");
        assert!(bytes.len() > 20_000, "{} bytes", bytes.len());
    }
}
