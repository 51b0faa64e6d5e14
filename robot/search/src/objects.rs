//! The object catalogue (`deploy/objects/catalogue.toml`): what each class
//! of object looks like to the simulator (size, colour) and which RFID tag
//! it carries. Agents build their colour model from a class's colour; the
//! simulator renders objects with it.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Deserialize;

use crate::map::MapError;

/// How one class of object looks.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Appearance {
    /// Size along x, along y and height, metres.
    pub size_m: [f64; 3],
    /// Colour, sRGB 0–255.
    pub rgb: [u8; 3],
    /// The EPC of its RFID tag, 24 hex digits.
    pub epc: String,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct CatalogueFile {
    class: BTreeMap<String, Appearance>,
}

/// Every known class.
#[derive(Debug, Clone, PartialEq)]
pub struct Catalogue {
    /// By class (a lower-case tag).
    pub classes: BTreeMap<String, Appearance>,
}

/// Sizes a catalogue accepts, metres.
const SIZE_RANGE_M: (f64, f64) = (0.005, 2.0);

impl Catalogue {
    /// Reads and validates a catalogue file, or the shipped one by name
    /// (`catalogue`; see `homeseek_assets`).
    pub fn load(path: &Path) -> Result<Self, MapError> {
        let (text, origin) = crate::map::read_asset(homeseek_assets::Kind::Objects, path)?;
        Self::parse(&text, &origin)
    }

    /// Parses and validates catalogue text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, MapError> {
        let file: CatalogueFile = toml::from_str(text).map_err(|e| MapError::Syntax {
            path: origin.into(),
            detail: e.to_string(),
        })?;
        let invalid = |item: &str, reason: String| MapError::Invalid {
            map: origin.into(),
            item: format!("class \"{item}\""),
            reason,
        };
        let mut epcs = BTreeMap::new();
        for (name, a) in &file.class {
            let tag_ok = !name.is_empty()
                && name.len() <= 64
                && name.bytes().all(|b| {
                    b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-'
                });
            if !tag_ok {
                return Err(invalid(name, "is not a tag ([a-z0-9_-], 1–64)".into()));
            }
            for (k, s) in a.size_m.iter().enumerate() {
                if !(s.is_finite() && *s >= SIZE_RANGE_M.0 && *s <= SIZE_RANGE_M.1) {
                    return Err(invalid(
                        name,
                        format!(
                            "size_m[{k}] = {s}: give {} to {} m",
                            SIZE_RANGE_M.0, SIZE_RANGE_M.1
                        ),
                    ));
                }
            }
            if a.epc.len() != 24 || !a.epc.bytes().all(|b| b.is_ascii_hexdigit()) {
                return Err(invalid(
                    name,
                    format!("epc `{}` is not 24 hex digits", a.epc),
                ));
            }
            if let Some(other) = epcs.insert(a.epc.to_ascii_lowercase(), name.clone()) {
                return Err(invalid(
                    name,
                    format!("epc {} is also class {other}'s", a.epc),
                ));
            }
        }
        Ok(Self {
            classes: file.class,
        })
    }

    /// The appearance of `class`.
    pub fn get(&self, class: &str) -> Result<&Appearance, MapError> {
        self.classes.get(class).ok_or_else(|| MapError::Invalid {
            map: "object catalogue".into(),
            item: format!("class \"{class}\""),
            reason: format!(
                "is not in the catalogue (known: {})",
                self.classes.keys().cloned().collect::<Vec<_>>().join(", ")
            ),
        })
    }

    /// The class whose tag has this EPC.
    pub fn class_of_epc(&self, epc: &str) -> Option<&str> {
        self.classes
            .iter()
            .find(|(_, a)| a.epc.eq_ignore_ascii_case(epc))
            .map(|(c, _)| c.as_str())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const OK: &str = r#"
[class.book]
size_m = [0.22, 0.16, 0.04]
rgb = [200, 30, 40]
epc = "300833b2ddd9014000000001"
"#;

    #[test]
    fn parses_and_finds_by_epc() {
        let c = Catalogue::parse(OK, "t").unwrap();
        assert_eq!(c.get("book").unwrap().rgb, [200, 30, 40]);
        assert_eq!(c.class_of_epc("300833B2DDD9014000000001"), Some("book"));
        assert!(c.get("cup").unwrap_err().to_string().contains("book"));
    }

    #[test]
    fn refuses_bad_entries_naming_them() {
        for (bad, needle) in [
            (OK.replace("0.22", "-1"), "size_m[0]"),
            (OK.replace("class.book", "class.Book"), "not a tag"),
            (OK.replace("300833b2ddd9014000000001", "xyz"), "epc"),
            (OK.replace("rgb = [200, 30, 40]", "rgb = [300, 0, 0]"), "t"),
            (format!("{OK}\n[class.cup]\nsize_m=[0.1,0.1,0.1]\nrgb=[1,2,3]\nepc=\"300833b2ddd9014000000001\"\n"), "also class"),
        ] {
            let e = Catalogue::parse(&bad, "t").unwrap_err().to_string();
            assert!(e.contains(needle), "{e}");
        }
    }

    #[test]
    fn shipped_catalogue_loads() {
        let path =
            Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy/objects/catalogue.toml");
        let c = Catalogue::load(&path).unwrap();
        for class in [
            "book",
            "keys",
            "phone",
            "cup",
            "tv_remote",
            "clamp",
            "screwdriver",
        ] {
            assert!(c.get(class).is_ok(), "{class}");
        }
    }
}
