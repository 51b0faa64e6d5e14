//! Flags shared by every subcommand, and small formatting helpers.

use std::path::PathBuf;
use std::time::Duration;

use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use homeseek_keyexprs::{Clock, Id, SystemClock};
use homeseek_zenoh::{Mode, SessionOptions};

/// zenoh mode, as a flag.
#[derive(Debug, Clone, Copy, ValueEnum)]
pub enum ModeArg {
    /// Peer (default): talks to other peers and routers directly.
    Peer,
    /// Client of a router.
    Client,
    /// Router.
    Router,
}

/// Flags every subcommand takes.
#[derive(Debug, Clone, Args)]
pub struct Common {
    /// The home's name: the key chunk after `homeseek/`.
    #[arg(long, global = true, env = "HOMESEEK_HOME", default_value = "home")]
    pub home: String,
    /// zenoh mode.
    #[arg(long, global = true, value_enum)]
    pub mode: Option<ModeArg>,
    /// Endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable).
    #[arg(long, global = true)]
    pub listen: Vec<String>,
    /// Endpoint to connect to, e.g. tcp/192.168.1.2:7447 (repeatable).
    #[arg(long, global = true)]
    pub connect: Vec<String>,
    /// A zenoh JSON5 configuration file, applied before the flags above.
    #[arg(long, global = true, value_name = "FILE.json5")]
    pub config: Option<PathBuf>,
    /// Turn multicast scouting off (only --connect endpoints are used).
    #[arg(long, global = true)]
    pub no_multicast: bool,
    /// How long to wait for answers, in seconds.
    #[arg(long, global = true, default_value_t = 5.0)]
    pub timeout: f64,
}

impl Common {
    pub fn home(&self) -> Result<Id> {
        Id::new(&self.home).with_context(|| format!("--home `{}`", self.home))
    }

    pub fn session_options(&self) -> Result<SessionOptions> {
        if let Some(p) = &self.config {
            if !p.is_file() {
                bail!("--config {}: no such file", p.display());
            }
        }
        Ok(SessionOptions {
            config_file: self.config.clone(),
            mode: self.mode.map(|m| match m {
                ModeArg::Peer => Mode::Peer,
                ModeArg::Client => Mode::Client,
                ModeArg::Router => Mode::Router,
            }),
            listen: self.listen.clone(),
            connect: self.connect.clone(),
            no_multicast: self.no_multicast,
        })
    }

    pub async fn open(&self) -> Result<zenoh::Session> {
        Ok(self.session_options()?.open().await?)
    }

    pub fn timeout(&self) -> Result<Duration> {
        if !(self.timeout.is_finite() && self.timeout > 0.0 && self.timeout <= 3600.0) {
            bail!(
                "--timeout {}: give seconds between 0 and 3600",
                self.timeout
            );
        }
        Ok(Duration::from_secs_f64(self.timeout))
    }
}

/// Parses a time given as UNIX nanoseconds, or as an age such as `90s`,
/// `30m`, `2h`, `3d` (that long before now).
pub fn parse_time(flag: &str, text: &str, now_ns: u64) -> Result<u64> {
    if !text.is_empty() && text.bytes().all(|b| b.is_ascii_digit()) {
        return text
            .parse()
            .with_context(|| format!("{flag} {text}: does not fit in u64 nanoseconds"));
    }
    let split = text.char_indices().last().map_or(0, |(i, _)| i);
    let (num, unit) = text.split_at(split);
    let secs: f64 = match (num.parse::<f64>(), unit) {
        (Ok(n), "s") => n,
        (Ok(n), "m") => n * 60.0,
        (Ok(n), "h") => n * 3600.0,
        (Ok(n), "d") => n * 86400.0,
        _ => bail!("{flag} {text}: give UNIX nanoseconds or an age like 90s, 30m, 2h, 3d"),
    };
    if !(secs.is_finite() && secs >= 0.0) {
        bail!("{flag} {text}: the age must be positive");
    }
    Ok(now_ns.saturating_sub((secs * 1e9) as u64))
}

/// `2026-12-14 11:30:05 UTC`
pub fn utc(stamp_ns: u64) -> String {
    let secs = stamp_ns / 1_000_000_000;
    let days = (secs / 86400) as i64;
    let rem = secs % 86400;
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02} {:02}:{:02}:{:02} UTC",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// `3 min ago`
pub fn ago(stamp_ns: u64, now_ns: u64) -> String {
    if stamp_ns > now_ns {
        return "in the future (clock skew)".into();
    }
    let s = (now_ns - stamp_ns) / 1_000_000_000;
    match s {
        0..=59 => format!("{s} s ago"),
        60..=3599 => format!("{} min ago", s / 60),
        3600..=86399 => format!("{:.1} h ago", s as f64 / 3600.0),
        _ => format!("{:.1} days ago", s as f64 / 86400.0),
    }
}

/// Removes an SQLite database and its WAL and shared-memory files, if present.
pub fn remove_db_files(db: &std::path::Path) {
    for suffix in ["", "-wal", "-shm", ".lock"] {
        let mut p = db.as_os_str().to_owned();
        p.push(suffix);
        let _ = std::fs::remove_file(PathBuf::from(p));
    }
}

pub fn now_ns() -> u64 {
    SystemClock.now_ns()
}

/// A CBOR payload as JSON (for `--json` output).
pub fn cbor_to_json(bytes: &[u8]) -> Result<serde_json::Value> {
    let v: ciborium::value::Value = ciborium::from_reader(bytes).context("reply is not CBOR")?;
    Ok(value_to_json(v))
}

fn value_to_json(v: ciborium::value::Value) -> serde_json::Value {
    use ciborium::value::Value as C;
    use serde_json::Value as J;
    match v {
        C::Integer(i) => {
            let i = i128::from(i);
            match (u64::try_from(i), i64::try_from(i)) {
                (Ok(u), _) => J::from(u),
                (_, Ok(s)) => J::from(s),
                _ => J::String(i.to_string()),
            }
        }
        C::Float(f) => serde_json::Number::from_f64(f).map_or(J::Null, J::Number),
        C::Text(s) => J::String(s),
        C::Bool(b) => J::Bool(b),
        C::Null => J::Null,
        C::Bytes(b) => J::Array(b.into_iter().map(J::from).collect()),
        C::Array(a) => J::Array(a.into_iter().map(value_to_json).collect()),
        C::Map(m) => J::Object(
            m.into_iter()
                .map(|(k, v)| {
                    let k = match k {
                        C::Text(s) => s,
                        other => format!("{other:?}"),
                    };
                    (k, value_to_json(v))
                })
                .collect(),
        ),
        C::Tag(_, inner) => value_to_json(*inner),
        _ => J::Null,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn utc_formats_known_dates() {
        assert_eq!(utc(0), "1970-01-01 00:00:00 UTC");
        assert_eq!(
            utc(1_798_000_000 * 1_000_000_000),
            "2026-12-23 04:26:40 UTC"
        );
        assert_eq!(utc(951_782_400 * 1_000_000_000), "2000-02-29 00:00:00 UTC");
    }

    #[test]
    fn times_are_ns_or_ages() {
        let now = 10_000 * 1_000_000_000;
        assert_eq!(parse_time("--after", "123", now).unwrap(), 123);
        assert_eq!(
            parse_time("--after", "2h", now).unwrap(),
            now - 7200 * 1_000_000_000
        );
        assert!(parse_time("--after", "yesterday", now).is_err());
        assert!(parse_time("--after", "-5m", now).is_err());
        assert!(parse_time("--after", "", now).is_err());
        assert!(
            parse_time("--after", "5é", now).is_err(),
            "regression: a multi-byte suffix"
        );
    }
}
