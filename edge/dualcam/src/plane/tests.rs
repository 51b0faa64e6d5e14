use super::*;

fn desk() -> PlanePoints {
    // A 1.2 × 0.6 m desk at z 0.75, seen as a trapezoid.
    PlanePoints {
        name: "desk".into(),
        z_m: 0.75,
        marks: vec![
            Mark {
                image_px: [100.0, 400.0],
                home_m: [1.0, 2.0],
            },
            Mark {
                image_px: [540.0, 400.0],
                home_m: [2.2, 2.0],
            },
            Mark {
                image_px: [460.0, 200.0],
                home_m: [2.2, 2.6],
            },
            Mark {
                image_px: [180.0, 200.0],
                home_m: [1.0, 2.6],
            },
        ],
    }
}

#[test]
fn marks_map_to_the_home_and_the_middle_is_where_perspective_puts_it() {
    let p = Plane::fit(desk()).unwrap();
    assert!(p.rms_m() < 1e-6, "{}", p.rms_m());
    let c = p.to_home(100.0, 400.0).unwrap();
    assert!((c[0] - 1.0).abs() < 1e-4 && (c[1] - 2.0).abs() < 1e-4 && c[2] == 0.75);
    // The image midline of the trapezoid lies on the desk, at the
    // middle across.
    let m = p.to_home(320.0, 300.0).unwrap();
    assert!((m[0] - 1.6).abs() < 1e-3, "{m:?}");
    assert!(m[1] > 2.0 && m[1] < 2.6, "{m:?}");
    assert!(p.to_home(20.0, 20.0).is_none());
}

#[test]
fn too_few_or_collinear_marks_are_refused_by_plane_name() {
    let mut pts = desk();
    pts.marks.truncate(3);
    assert!(Plane::fit(pts).unwrap_err().to_string().contains("`desk`"));
    let mut pts = desk();
    for (i, m) in pts.marks.iter_mut().enumerate() {
        m.image_px = [i as f64 * 10.0, i as f64 * 10.0];
    }
    assert!(Plane::fit(pts).is_err());
}
