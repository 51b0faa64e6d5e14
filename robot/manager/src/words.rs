//! Times said to people: a stamp as a UTC date, an age ("3 min ago"), and
//! a time given on the command line as UNIX nanoseconds or as an age
//! (`--after 30m`). Every answer the person reads uses these, so that the
//! store's, the search's and the notices' times read alike.

use thiserror::Error;

/// A time flag that is neither UNIX nanoseconds nor an age.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("{flag} {text}: {why}")]
pub struct TimeError {
    /// The flag (`--after`).
    pub flag: String,
    /// What was given.
    pub text: String,
    /// What is wrong, and what to give.
    pub why: &'static str,
}

/// Parses a time given as UNIX nanoseconds, or as an age such as `90s`,
/// `30m`, `2h`, `3d` (that long before now; jiff's friendly durations, so
/// `1.5h` and `1h30m` too, a day being 24 hours).
pub fn parse_time(flag: &str, text: &str, now_ns: u64) -> Result<u64, TimeError> {
    if !text.is_empty() && text.bytes().all(|b| b.is_ascii_digit()) {
        return text.parse().map_err(|_| TimeError {
            flag: flag.to_owned(),
            text: text.to_owned(),
            why: "does not fit in u64 nanoseconds",
        });
    }
    let age = text
        .parse::<jiff::Span>()
        .ok()
        .and_then(|s| {
            s.to_duration(jiff::SpanRelativeTo::days_are_24_hours())
                .ok()
        })
        .ok_or_else(|| TimeError {
            flag: flag.to_owned(),
            text: text.to_owned(),
            why: "give UNIX nanoseconds or an age like 90s, 30m, 2h, 3d",
        })?;
    if age.is_negative() {
        return Err(TimeError {
            flag: flag.to_owned(),
            text: text.to_owned(),
            why: "the age must be positive",
        });
    }
    let age_ns = u64::try_from(age.as_nanos()).unwrap_or(u64::MAX);
    Ok(now_ns.saturating_sub(age_ns))
}

/// `2026-12-14 11:30:05 UTC`
pub fn utc(stamp_ns: u64) -> String {
    match jiff::Timestamp::from_nanosecond(i128::from(stamp_ns)) {
        Ok(t) => t.strftime("%Y-%m-%d %H:%M:%S UTC").to_string(),
        // Past jiff's year 9999: said as it is.
        Err(_) => format!("{stamp_ns} ns after 1970"),
    }
}

/// `3 min ago`
pub fn ago(stamp_ns: u64, now_ns: u64) -> String {
    if stamp_ns > now_ns {
        return "in the future (clock skew)".into();
    }
    let s = jiff::SignedDuration::from_nanos(i64::try_from(now_ns - stamp_ns).unwrap_or(i64::MAX))
        .as_secs();
    match s {
        0..=59 => format!("{s} s ago"),
        60..=3599 => format!("{} min ago", s / 60),
        3600..=86399 => format!("{:.1} h ago", s as f64 / 3600.0),
        _ => format!("{:.1} days ago", s as f64 / 86400.0),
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
        assert_eq!(utc(u64::MAX), "2554-07-21 23:34:33 UTC");
    }

    #[test]
    fn ages_keep_their_wording() {
        let s = 1_000_000_000u64;
        let now = 1_000_000 * s;
        assert_eq!(ago(now - 5 * s, now), "5 s ago");
        assert_eq!(ago(now - 180 * s, now), "3 min ago");
        assert_eq!(ago(now - 5400 * s, now), "1.5 h ago");
        assert_eq!(ago(now - 2 * 86400 * s, now), "2.0 days ago");
        assert_eq!(ago(now + s, now), "in the future (clock skew)");
    }

    #[test]
    fn times_are_ns_or_ages() {
        let now = 10_000 * 1_000_000_000;
        assert_eq!(parse_time("--after", "123", now).unwrap(), 123);
        assert_eq!(
            parse_time("--after", "2h", now).unwrap(),
            now - 7200 * 1_000_000_000
        );
        assert_eq!(
            parse_time("--after", "30m", now).unwrap(),
            now - 1800 * 1_000_000_000
        );
        assert_eq!(
            parse_time("--after", "3d", now * 100).unwrap(),
            now * 100 - 3 * 86400 * 1_000_000_000
        );
        assert_eq!(
            parse_time("--after", "90s", now).unwrap(),
            now - 90 * 1_000_000_000
        );
        assert_eq!(
            parse_time("--after", "1.5h", now).unwrap(),
            now - 5400 * 1_000_000_000
        );
        assert_eq!(parse_time("--after", "1000d", now).unwrap(), 0, "saturates");
        assert!(parse_time("--after", "yesterday", now).is_err());
        assert!(parse_time("--after", "-5m", now).is_err());
        assert!(parse_time("--after", "", now).is_err());
        assert!(
            parse_time("--after", "5é", now).is_err(),
            "regression: a multi-byte suffix"
        );
    }
}
