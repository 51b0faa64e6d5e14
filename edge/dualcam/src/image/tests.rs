use super::*;

#[test]
fn rgb_round_trips_through_bgr_and_png() {
    let rgb: Vec<u8> = (0..4 * 3 * 3).map(|i| (i * 7) as u8).collect();
    let m = bgr_from_rgb(4, 3, &rgb).unwrap();
    check_bgr(&m, "frame").unwrap();
    let px = *m.at_2d::<core::Vec3b>(0, 1).unwrap();
    assert_eq!([px[2], px[1], px[0]], [rgb[3], rgb[4], rgb[5]]);
    let back = decode(&png(&m).unwrap()).unwrap();
    assert_eq!(back.data_bytes().unwrap(), m.data_bytes().unwrap());
    assert!(bgr_from_rgb(4, 3, &rgb[1..]).is_err());
    assert!(decode(b"not an image").is_err());
}

#[test]
fn rectangles_clip_and_overlap() {
    let r = PxRect {
        x: -2.0,
        y: 1.5,
        w: 5.0,
        h: 10.0,
    };
    assert_eq!(r.to_cv_clipped(10, 8), Some(Rect::new(0, 1, 3, 7)));
    assert_eq!(
        PxRect {
            x: 20.0,
            y: 0.0,
            w: 2.0,
            h: 2.0
        }
        .to_cv_clipped(10, 8),
        None
    );
    let a = PxRect {
        x: 0.0,
        y: 0.0,
        w: 2.0,
        h: 2.0,
    };
    let b = PxRect {
        x: 1.0,
        y: 0.0,
        w: 2.0,
        h: 2.0,
    };
    assert!((a.iou(&b) - 1.0 / 3.0).abs() < 1e-12);
}

#[test]
fn sizes_are_w_by_h_within_16_to_4096_px() {
    assert_eq!(parse_size_px("128x96"), Ok([128, 96]));
    assert_eq!(parse_size_px("320X240"), Ok([320, 240]));
    assert_eq!(
        parse_size_px("128").unwrap_err(),
        "`128`: give WxH, e.g. 128x128"
    );
    assert_eq!(
        parse_size_px("8x8").unwrap_err(),
        "`8x8`: each side must be 16 to 4096 px"
    );
    assert!(parse_size_px("5000x100").is_err());
}
