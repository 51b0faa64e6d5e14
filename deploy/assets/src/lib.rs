//! The files homeseek ships, found wherever `homeseek` runs.
//!
//! The home maps, the agents, the object catalogue, the scenarios and the
//! starter recogniser model under `deploy/` are embedded in every binary, so that an installed `homeseek`
//! (`cargo install --path .`) runs its demo, its simulator and its
//! experiments from any folder. A file argument (`--map`, an agent, a
//! scenario's `map = …`) is read as follows:
//!
//! 1. a file that exists at the path given (relative to the working
//!    folder) is read as it is;
//! 2. otherwise the path's name (`deploy/maps/lpr-1.toml` → `lpr-1`, or
//!    just `lpr-1`) is looked up, in this order, in
//!    `$HOMESEEK_DATA/<kind>/`, `$XDG_DATA_HOME/homeseek/<kind>/` (or
//!    `~/.local/share/homeseek/<kind>/`), `<prefix>/share/homeseek/<kind>/`
//!    beside the running binary (`<prefix>/bin/homeseek`), and
//!    `/usr/share/homeseek/<kind>/`, as `<name>.toml` (`<name>.cbor`); the first that exists
//!    is read, so an installer's edited copy wins over the shipped one;
//! 3. last, the copy embedded in the binary.
//!
//! `<kind>` is `maps`, `agents`, `objects`, `scenarios` (each `.toml`) or
//! `models` (`.cbor`), as under `deploy/`. A name found nowhere is refused with the places looked in and
//! the names shipped.

use std::ffi::OsString;
use std::path::{Path, PathBuf};

use thiserror::Error;

/// What kind of file, as the folder under `deploy/` names it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Kind {
    /// Home maps (`deploy/maps/`).
    Maps,
    /// Search agents (`deploy/agents/`).
    Agents,
    /// The object catalogue (`deploy/objects/`).
    Objects,
    /// Simulated dual-camera scenarios (`deploy/scenarios/`).
    Scenarios,
    /// Recogniser models (`deploy/models/`, `.cbor`): `household` is the
    /// starter model for the five household objects.
    Models,
}

impl Kind {
    /// The folder's name.
    pub fn dir(self) -> &'static str {
        match self {
            Kind::Maps => "maps",
            Kind::Agents => "agents",
            Kind::Objects => "objects",
            Kind::Scenarios => "scenarios",
            Kind::Models => "models",
        }
    }
    /// The file name ending of the kind.
    fn ending(self) -> &'static str {
        match self {
            Kind::Models => ".cbor",
            _ => ".toml",
        }
    }
    /// What one file is, for people.
    fn what(self) -> &'static str {
        match self {
            Kind::Maps => "map",
            Kind::Agents => "agent",
            Kind::Objects => "object catalogue",
            Kind::Scenarios => "scenario",
            Kind::Models => "model",
        }
    }
}

/// The files embedded in the binary: kind, name, contents.
const SHIPPED: &[(Kind, &str, &[u8])] = &[
    (Kind::Maps, "lpr-1", include_bytes!("../../maps/lpr-1.toml")),
    (
        Kind::Maps,
        "flat-2room",
        include_bytes!("../../maps/flat-2room.toml"),
    ),
    (
        Kind::Agents,
        "robot-ubot5",
        include_bytes!("../../agents/robot-ubot5.toml"),
    ),
    (
        Kind::Agents,
        "ptz-evi-d100",
        include_bytes!("../../agents/ptz-evi-d100.toml"),
    ),
    (
        Kind::Objects,
        "catalogue",
        include_bytes!("../../objects/catalogue.toml"),
    ),
    (
        Kind::Objects,
        "vocabulary",
        include_bytes!("../../objects/vocabulary.toml"),
    ),
    (
        Kind::Scenarios,
        "desk-1",
        include_bytes!("../../scenarios/desk-1.toml"),
    ),
    (
        Kind::Models,
        "household",
        include_bytes!("../../models/household.cbor"),
    ),
];

/// The names shipped of a kind.
pub fn shipped(kind: Kind) -> Vec<&'static str> {
    SHIPPED
        .iter()
        .filter(|(k, _, _)| *k == kind)
        .map(|(_, n, _)| *n)
        .collect()
}

/// A file's contents and where they came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Asset {
    /// Its bytes.
    pub bytes: Vec<u8>,
    /// Where it was read: a path, or `embedded deploy/<kind>/<name>.toml`.
    pub origin: String,
    /// The file it was read from (`None` for the embedded copy): a file's
    /// own relative paths are taken from its folder.
    pub path: Option<PathBuf>,
}

/// Why a file could not be had.
#[derive(Debug, Error)]
pub enum AssetError {
    /// The file exists but cannot be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// A text file that is not UTF-8.
    #[error("{0}: not UTF-8 text")]
    NotText(String),
    /// No such file, and no such name in the search folders or shipped.
    #[error(transparent)]
    NotFound(Box<Missing>),
}

/// A file or name found nowhere, and where it was looked for.
#[derive(Debug, Error)]
#[error("{given}: no such file, and no {what} named `{name}` in {looked} or shipped with homeseek (shipped: {shipped})")]
pub struct Missing {
    /// The path or name given.
    pub given: String,
    /// What kind of file.
    pub what: &'static str,
    /// The name looked up.
    pub name: String,
    /// The folders looked in.
    pub looked: String,
    /// The names shipped.
    pub shipped: String,
}

/// Where homeseek keeps this user's data: `$XDG_DATA_HOME/homeseek`, or
/// `~/.local/share/homeseek`; `None` when neither variable is set.
pub fn user_data_dir(env: impl Fn(&str) -> Option<OsString>) -> Option<PathBuf> {
    let set = |k: &str| env(k).filter(|v| !v.is_empty()).map(PathBuf::from);
    match (set("XDG_DATA_HOME"), set("HOME")) {
        (Some(x), _) => Some(x.join("homeseek")),
        (None, Some(h)) => Some(h.join(".local/share/homeseek")),
        (None, None) => None,
    }
}

/// Where a home's store lives when nothing says: `<home>.db` in
/// [`user_data_dir`], or in the working folder without one.
pub fn default_store(home: &str) -> PathBuf {
    user_data_dir(|k| std::env::var_os(k))
        .unwrap_or_else(|| PathBuf::from("."))
        .join(format!("{home}.db"))
}

/// Where a name is looked for: the environment and the running binary.
#[derive(Debug, Clone, Default)]
pub struct SearchPath {
    /// The folders, in order, each holding `<kind>/<name>.toml`.
    pub dirs: Vec<PathBuf>,
}

impl Asset {
    /// Its contents as text.
    pub fn text(&self) -> Result<&str, AssetError> {
        std::str::from_utf8(&self.bytes).map_err(|_| AssetError::NotText(self.origin.clone()))
    }
}

impl SearchPath {
    /// The search path of this process (`HOMESEEK_DATA`, `XDG_DATA_HOME`
    /// or `HOME`, the binary's prefix, `/usr/share`).
    pub fn from_env() -> Self {
        Self::new(|k| std::env::var_os(k), std::env::current_exe().ok())
    }

    /// The search path for an environment `env` and a running binary `exe`.
    pub fn new(env: impl Fn(&str) -> Option<OsString>, exe: Option<PathBuf>) -> Self {
        let mut dirs = Vec::new();
        let set = |k: &str| env(k).filter(|v| !v.is_empty()).map(PathBuf::from);
        if let Some(d) = set("HOMESEEK_DATA") {
            dirs.push(d);
        }
        dirs.extend(user_data_dir(&env));
        if let Some(prefix) = exe
            .as_deref()
            .and_then(Path::parent)
            .filter(|bin| bin.file_name().is_some_and(|n| n == "bin"))
            .and_then(Path::parent)
        {
            dirs.push(prefix.join("share/homeseek"));
        }
        dirs.push(PathBuf::from("/usr/share/homeseek"));
        dirs.dedup();
        Self { dirs }
    }

    /// Reads the `kind` file at `given` (a path or a name), as the crate's
    /// documentation says.
    pub fn read(&self, kind: Kind, given: &Path) -> Result<Asset, AssetError> {
        if let Some(a) = read_file(given)? {
            return Ok(a);
        }
        let name = name_of(kind, given);
        for dir in &self.dirs {
            let p = dir
                .join(kind.dir())
                .join(format!("{name}{}", kind.ending()));
            if let Some(a) = read_file(&p)? {
                return Ok(a);
            }
        }
        match SHIPPED.iter().find(|(k, n, _)| *k == kind && *n == name) {
            Some((_, n, bytes)) => Ok(Asset {
                bytes: bytes.to_vec(),
                origin: format!("embedded deploy/{}/{n}{}", kind.dir(), kind.ending()),
                path: None,
            }),
            None => Err(AssetError::NotFound(Box::new(Missing {
                given: given.display().to_string(),
                what: kind.what(),
                name,
                looked: self
                    .dirs
                    .iter()
                    .map(|d| d.join(kind.dir()).display().to_string())
                    .collect::<Vec<_>>()
                    .join(", "),
                shipped: shipped(kind).join(", "),
            }))),
        }
    }
}

/// Reads `kind` at `given` on this process's search path.
pub fn read(kind: Kind, given: &Path) -> Result<Asset, AssetError> {
    SearchPath::from_env().read(kind, given)
}

/// The file's text if it exists; `None` if there is no file there.
fn read_file(path: &Path) -> Result<Option<Asset>, AssetError> {
    if !path.is_file() {
        return Ok(None);
    }
    let bytes = std::fs::read(path).map_err(|source| AssetError::Read {
        path: path.display().to_string(),
        source,
    })?;
    Ok(Some(Asset {
        bytes,
        origin: path.display().to_string(),
        path: Some(path.to_owned()),
    }))
}

/// The name a path stands for: its file name without the kind's ending.
fn name_of(kind: Kind, given: &Path) -> String {
    let file = given
        .file_name()
        .map(|f| f.to_string_lossy().into_owned())
        .unwrap_or_default();
    file.strip_suffix(kind.ending()).unwrap_or(&file).to_owned()
}
