use super::*;

#[test]
fn specs_parse_by_kind_and_refuse_nonsense() {
    assert_eq!(
        SourceSpec::parse("/dev/video2").unwrap(),
        SourceSpec::Device(2)
    );
    assert_eq!(SourceSpec::parse("v4l2:0").unwrap(), SourceSpec::Device(0));
    assert!(matches!(
        SourceSpec::parse("rtsp://cam.local/stream").unwrap(),
        SourceSpec::Url(_)
    ));
    assert!(matches!(
        SourceSpec::parse("clip.avi").unwrap(),
        SourceSpec::File(_)
    ));
    assert!(SourceSpec::parse("").is_err());
    assert!(SourceSpec::parse("/dev/videoX").is_err());
    assert!(SourceSpec::parse("ftp://x").is_err());
    assert!(SourceSpec::Device(0).is_live());
    assert!(!SourceSpec::File("a.avi".into()).is_live());
}

#[test]
fn a_file_plays_by_its_timestamps_and_ends() {
    let path = crate::testdata("vtest.avi");
    let mut s =
        CaptureSource::open(SourceSpec::File(path), Box::new(|| 1_000_000_000_000)).unwrap();
    let mut n = 0u64;
    let mut last = 0;
    while let Some(f) = s.next().unwrap() {
        assert!(f.stamp_ns >= last);
        last = f.stamp_ns;
        n += 1;
    }
    assert!(n > 700, "{n} frames");
    // 10 frames a second, played as the recent past: the last frame is
    // stamped about when the file was opened.
    let secs = (1_000_000_000_000 - last) as f64 / 1e9;
    assert!(
        secs.abs() < 0.5,
        "last frame {secs} s before opening, {n} frames"
    );
    assert_eq!(s.stats().frames, n);
}

#[test]
fn a_truncated_file_plays_what_it_has_and_ends() {
    let whole = std::fs::read(crate::testdata("vtest.avi")).unwrap();
    let dir = std::env::temp_dir().join(format!("homeseek-trunc-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("cut.avi");
    std::fs::write(&path, &whole[..whole.len() / 3]).unwrap();
    let mut s =
        CaptureSource::open(SourceSpec::File(path), Box::new(|| 1_000_000_000_000)).unwrap();
    let mut n = 0;
    while let Some(f) = s.next().unwrap() {
        assert_eq!(crate::image::size_px(&f.bgr), [768, 576]);
        n += 1;
    }
    assert!(n > 50 && n < 500, "{n} frames of a third of the file");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_missing_file_or_device_is_refused_by_name() {
    let e = CaptureSource::open(SourceSpec::File("/nonexistent.avi".into()), Box::new(|| 0))
        .unwrap_err();
    assert!(e.to_string().contains("/nonexistent.avi"), "{e}");
    let e = CaptureSource::open(SourceSpec::Device(63), Box::new(|| 0)).unwrap_err();
    assert!(e.to_string().contains("/dev/video63"), "{e}");
}
