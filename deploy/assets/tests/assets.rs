//! Where the shipped files are found: a file given, the search folders in
//! order, the embedded copy, and a clear refusal otherwise.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

use homeseek_assets::{shipped, AssetError, Kind, SearchPath};

const KINDS: [Kind; 5] = [
    Kind::Maps,
    Kind::Agents,
    Kind::Objects,
    Kind::Scenarios,
    Kind::Models,
];

fn ending(kind: Kind) -> &'static str {
    if kind == Kind::Models {
        ".cbor"
    } else {
        ".toml"
    }
}

fn path(env: &[(&str, &Path)], exe: Option<&Path>) -> SearchPath {
    let env: Vec<(String, OsString)> = env
        .iter()
        .map(|(k, v)| (k.to_string(), v.as_os_str().to_owned()))
        .collect();
    SearchPath::new(
        move |k| env.iter().find(|(n, _)| n == k).map(|(_, v)| v.clone()),
        exe.map(Path::to_owned),
    )
}

#[test]
fn every_shipped_name_is_embedded_with_the_text_of_its_file() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let nowhere = path(&[], None);
    for kind in KINDS {
        assert!(!shipped(kind).is_empty(), "{kind:?}");
        for name in shipped(kind) {
            let a = nowhere.read(kind, Path::new(name)).unwrap();
            let file = root
                .join(kind.dir())
                .join(format!("{name}{}", ending(kind)));
            assert_eq!(a.bytes, std::fs::read(&file).unwrap(), "{name}");
            assert_eq!(a.path, None);
            assert_eq!(
                a.origin,
                format!("embedded deploy/{}/{name}{}", kind.dir(), ending(kind))
            );
        }
    }
}

#[test]
fn every_file_under_deploy_is_shipped() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    for kind in KINDS {
        for e in std::fs::read_dir(root.join(kind.dir())).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "toml" || x == "cbor") {
                let name = p.file_stem().unwrap().to_string_lossy().into_owned();
                assert!(
                    shipped(kind).contains(&name.as_str()),
                    "{} is not embedded",
                    p.display()
                );
            }
        }
    }
}

#[test]
fn a_source_tree_path_read_from_elsewhere_is_the_shipped_file() {
    // `deploy/maps/lpr-1.toml` does not exist relative to this test's
    // working folder (the crate's), so its name is looked up.
    let a = path(&[], None)
        .read(Kind::Maps, Path::new("deploy/maps/lpr-1.toml"))
        .unwrap();
    assert_eq!(a.origin, "embedded deploy/maps/lpr-1.toml");
}

#[test]
fn a_file_that_exists_wins_then_the_folders_in_order_then_the_embedded_copy() {
    let dir = tempfile::TempDir::new().unwrap();
    let mine = dir.path().join("mine.toml");
    std::fs::write(&mine, "name = \"mine\"").unwrap();
    let data = dir.path().join("data");
    let xdg = dir.path().join("xdg");
    let prefix = dir.path().join("prefix");
    for d in [&data, &xdg.join("homeseek"), &prefix.join("share/homeseek")] {
        std::fs::create_dir_all(d.join("maps")).unwrap();
    }
    let exe = prefix.join("bin/homeseek");
    let sp = path(
        &[("HOMESEEK_DATA", &data), ("XDG_DATA_HOME", &xdg)],
        Some(&exe),
    );
    assert_eq!(
        sp.dirs,
        [
            data.clone(),
            xdg.join("homeseek"),
            prefix.join("share/homeseek"),
            PathBuf::from("/usr/share/homeseek")
        ]
    );
    let read = |given: &Path| sp.read(Kind::Maps, given).unwrap();
    assert_eq!(read(&mine).text().unwrap(), "name = \"mine\"");
    assert_eq!(
        read(Path::new("lpr-1")).origin,
        "embedded deploy/maps/lpr-1.toml"
    );
    let prefixed = prefix.join("share/homeseek/maps/lpr-1.toml");
    std::fs::write(&prefixed, "from the prefix").unwrap();
    assert_eq!(read(Path::new("lpr-1")).path, Some(prefixed));
    std::fs::write(xdg.join("homeseek/maps/lpr-1.toml"), "from xdg").unwrap();
    assert_eq!(read(Path::new("lpr-1")).text().unwrap(), "from xdg");
    std::fs::write(data.join("maps/lpr-1.toml"), "from HOMESEEK_DATA").unwrap();
    assert_eq!(
        read(Path::new("deploy/maps/lpr-1.toml")).text().unwrap(),
        "from HOMESEEK_DATA"
    );
    // HOME stands in for XDG_DATA_HOME when that is unset; a binary not in
    // a `bin` folder (cargo's target/) has no prefix.
    let home = path(
        &[("HOME", dir.path())],
        Some(Path::new("/work/target/debug/homeseek")),
    );
    assert_eq!(
        home.dirs,
        [
            dir.path().join(".local/share/homeseek"),
            PathBuf::from("/usr/share/homeseek")
        ]
    );
}

#[test]
fn an_unknown_name_is_refused_with_where_it_looked_and_what_is_shipped() {
    let e = path(&[], None)
        .read(Kind::Maps, Path::new("maps/castle.toml"))
        .unwrap_err();
    assert!(matches!(&e, AssetError::NotFound(m) if m.name == "castle"));
    assert_eq!(
        e.to_string(),
        "maps/castle.toml: no such file, and no map named `castle` in /usr/share/homeseek/maps or shipped with homeseek (shipped: lpr-1, flat-2room)"
    );
}
