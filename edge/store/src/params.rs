//! Query parameters of the store's queryables, parsed and validated.
//!
//! Selectors carry parameters the zenoh way (`?after=…;before=…;limit=…`).
//! Parameters whose names start with `_` are zenoh's own and are ignored;
//! any other unknown parameter is an error, so a typo is not silently
//! answered as if it were absent.

use homeseek_keyexprs::params::walk;
pub use homeseek_keyexprs::params::ParamError;

use crate::core::TimeWindow;

/// Default `limit` of a history query.
pub const DEFAULT_HISTORY_LIMIT: usize = 20;
/// Largest `limit` of a history query.
pub const MAX_HISTORY_LIMIT: usize = 1000;

fn bad(param: &str, reason: impl Into<String>) -> ParamError {
    ParamError::new(param, reason)
}

/// Parameters of `objects/<tag>` and `objects/*`.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct LatestParams {
    /// The time window.
    pub window: TimeWindow,
}

/// Parameters of `objects/<tag>/history`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HistoryParams {
    /// The time window.
    pub window: TimeWindow,
    /// At most this many events (1–1000).
    pub limit: usize,
    /// Include events the user marked invalid.
    pub include_invalid: bool,
}

fn ns(param: &str, v: &str) -> Result<u64, ParamError> {
    if v.is_empty() || !v.bytes().all(|b| b.is_ascii_digit()) {
        return Err(bad(param, format!("`{v}` is not UNIX time in nanoseconds")));
    }
    v.parse()
        .map_err(|_| bad(param, format!("`{v}` does not fit in u64 nanoseconds")))
}

fn boolean(param: &str, v: &str) -> Result<bool, ParamError> {
    match v {
        "" | "true" | "1" | "yes" => Ok(true),
        "false" | "0" | "no" => Ok(false),
        _ => Err(bad(
            param,
            format!("`{v}` is not a boolean (true or false)"),
        )),
    }
}

fn parse<'a>(
    pairs: impl IntoIterator<Item = (&'a str, &'a str)>,
    allowed: &[&str],
    mut each: impl FnMut(&str, &str) -> Result<(), ParamError>,
) -> Result<TimeWindow, ParamError> {
    let mut window = TimeWindow::default();
    let mut known = vec!["after", "before"];
    known.extend_from_slice(allowed);
    walk(pairs, &known, |k, v| {
        match k {
            "after" => window.after_ns = Some(ns(k, v)?),
            "before" => window.before_ns = Some(ns(k, v)?),
            _ => each(k, v)?,
        }
        Ok(())
    })?;
    if let (Some(a), Some(b)) = (window.after_ns, window.before_ns) {
        if a >= b {
            return Err(bad("before", format!("{b} is not after `after` ({a})")));
        }
    }
    Ok(window)
}

impl LatestParams {
    /// Parses `after` and `before`.
    pub fn parse<'a>(
        pairs: impl IntoIterator<Item = (&'a str, &'a str)>,
    ) -> Result<Self, ParamError> {
        Ok(Self {
            window: parse(pairs, &[], |_, _| Ok(()))?,
        })
    }
}

impl HistoryParams {
    /// Parses `after`, `before`, `limit` and `include_invalid`.
    pub fn parse<'a>(
        pairs: impl IntoIterator<Item = (&'a str, &'a str)>,
    ) -> Result<Self, ParamError> {
        let mut limit = DEFAULT_HISTORY_LIMIT;
        let mut include_invalid = false;
        let window = parse(pairs, &["limit", "include_invalid"], |k, v| {
            match k {
                "limit" => {
                    limit = v
                        .parse::<usize>()
                        .ok()
                        .filter(|n| (1..=MAX_HISTORY_LIMIT).contains(n))
                        .ok_or_else(|| {
                            bad(
                                k,
                                format!(
                                    "`{v}` is not a whole number from 1 to {MAX_HISTORY_LIMIT}"
                                ),
                            )
                        })?
                }
                _ => include_invalid = boolean(k, v)?,
            }
            Ok(())
        })?;
        Ok(Self {
            window,
            limit,
            include_invalid,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn history_defaults_and_values() {
        let p = HistoryParams::parse([]).unwrap();
        assert_eq!(p.limit, 20);
        assert!(!p.include_invalid);
        let p = HistoryParams::parse([("after", "10"), ("limit", "5"), ("include_invalid", "")])
            .unwrap();
        assert_eq!(p.window.after_ns, Some(10));
        assert_eq!(p.limit, 5);
        assert!(p.include_invalid);
    }

    #[test]
    fn malformed_parameters_name_themselves() {
        for (pairs, param) in [
            (vec![("limit", "0")], "limit"),
            (vec![("limit", "1001")], "limit"),
            (vec![("limit", "ten")], "limit"),
            (vec![("after", "-5")], "after"),
            (vec![("before", "1e9")], "before"),
            (vec![("after", "9"), ("before", "9")], "before"),
            (vec![("include_invalid", "maybe")], "include_invalid"),
            (vec![("colour", "red")], "colour"),
            (vec![("after", "1"), ("after", "2")], "after"),
        ] {
            let e = HistoryParams::parse(pairs.clone()).unwrap_err();
            assert_eq!(e.param, param, "{pairs:?}");
        }
        assert_eq!(
            LatestParams::parse([("limit", "3")]).unwrap_err().param,
            "limit"
        );
    }

    #[test]
    fn zenoh_reserved_parameters_are_ignored() {
        assert!(LatestParams::parse([("_time", "[now(-1h)..]")]).is_ok());
    }
}
