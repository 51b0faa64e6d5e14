//! Places said in words, with the room where the map names its rooms.

use homeseek_search::map::HomeMap;

#[test]
fn a_place_in_a_map_with_rooms_says_the_room() {
    let flat = HomeMap::load(std::path::Path::new("flat-2room")).unwrap();
    assert_eq!(
        flat.describe([5.5, 1.0, 0.5]),
        "on top of the bed in the bedroom"
    );
    assert!(
        flat.describe([1.0, 1.0, 0.0])
            .ends_with(" in the living room"),
        "{}",
        flat.describe([1.0, 1.0, 0.0])
    );
    // In the wall's strip: no room.
    assert!(!flat.describe([3.55, 1.0, 1.0]).contains(" in the "));
    // A map without rooms says the furniture alone, as before.
    let lpr = HomeMap::load(std::path::Path::new("lpr-1")).unwrap();
    assert!(!lpr.describe([1.0, 1.0, 0.0]).contains(" in the "));
}

#[test]
fn rooms_that_overlap_or_have_no_name_are_refused_by_name() {
    let map = |areas: &str| {
        format!("name = \"m\"\n[room]\nwidth_m = 4.0\ndepth_m = 4.0\nheight_m = 2.5\n{areas}")
    };
    let area = |name: &str, x: f64| {
        format!("[[area]]\nname = \"{name}\"\nx_m = {x}\ny_m = 0.0\nw_m = 2.0\nd_m = 4.0\n")
    };
    let ok = map(&(area("study", 0.0) + &area("hall", 2.0)));
    assert_eq!(HomeMap::parse(&ok, "ok").unwrap().areas.len(), 2);
    let overlap = map(&(area("study", 0.0) + &area("hall", 1.0)));
    let e = HomeMap::parse(&overlap, "overlap").unwrap_err().to_string();
    assert!(
        e.contains("area \"hall\"") && e.contains("overlaps area \"study\""),
        "{e}"
    );
    let e = HomeMap::parse(&map(&area(" ", 0.0)), "nameless")
        .unwrap_err()
        .to_string();
    assert!(e.contains("1 to 40 bytes"), "{e}");
    let e = HomeMap::parse(&map(&area("attic", 3.0)), "outside")
        .unwrap_err()
        .to_string();
    assert!(e.contains("outside the room"), "{e}");
}
