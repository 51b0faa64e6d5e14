//! Selector parameters (`?name=value;…`), the way every homeseek queryable
//! reads them: names starting with `_` are zenoh's own and are ignored, a
//! name given twice or one the queryable does not know is an error naming
//! it, so a typo is never answered as if the parameter were absent.

use thiserror::Error;

/// A malformed parameter.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("parameter `{param}`: {reason}")]
pub struct ParamError {
    /// Its name.
    pub param: String,
    /// What was wrong.
    pub reason: String,
}

impl ParamError {
    /// The error of parameter `param`.
    pub fn new(param: &str, reason: impl Into<String>) -> Self {
        Self {
            param: param.to_owned(),
            reason: reason.into(),
        }
    }
}

/// The selector asking `key` with `params` (`key?name=value;…`), as
/// [`walk`] reads it back.
pub fn selector(key: &str, params: &[(&str, String)]) -> String {
    let mut out = key.to_owned();
    for (i, (k, v)) in params.iter().enumerate() {
        out.push(if i == 0 { '?' } else { ';' });
        out.push_str(&format!("{k}={v}"));
    }
    out
}

/// Calls `each` with every parameter of `pairs` whose name is in `known`,
/// in order; refuses repeated and unknown names.
pub fn walk<'a>(
    pairs: impl IntoIterator<Item = (&'a str, &'a str)>,
    known: &[&str],
    mut each: impl FnMut(&str, &str) -> Result<(), ParamError>,
) -> Result<(), ParamError> {
    let mut seen: Vec<&str> = Vec::new();
    for (k, v) in pairs {
        if k.starts_with('_') || k.is_empty() {
            continue;
        }
        if seen.contains(&k) {
            return Err(ParamError::new(k, "is given twice"));
        }
        seen.push(k);
        if !known.contains(&k) {
            return Err(ParamError::new(
                k,
                format!("is not a parameter here (known: {})", known.join(", ")),
            ));
        }
        each(k, v)?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn zenoh_names_are_skipped_and_repeats_and_strangers_refused() {
        let mut got = Vec::new();
        walk(
            [("_time", "x"), ("a", "1"), ("", "")],
            &["a", "b"],
            |k, v| {
                got.push((k.to_owned(), v.to_owned()));
                Ok(())
            },
        )
        .unwrap();
        assert_eq!(got, vec![("a".to_owned(), "1".to_owned())]);
        let e = walk([("a", "1"), ("a", "2")], &["a"], |_, _| Ok(())).unwrap_err();
        assert_eq!(e.to_string(), "parameter `a`: is given twice");
        let e = walk([("c", "1")], &["a", "b"], |_, _| Ok(())).unwrap_err();
        assert_eq!(e.reason, "is not a parameter here (known: a, b)");
        let e = walk([("a", "x")], &["a"], |k, _| Err(ParamError::new(k, "bad"))).unwrap_err();
        assert_eq!(e.param, "a");
    }

    #[test]
    fn a_selector_reads_back_as_it_was_written() {
        assert_eq!(
            selector("homeseek/h/objects/book", &[]),
            "homeseek/h/objects/book"
        );
        let sel = selector(
            "homeseek/h/objects/book/history",
            &[("after", "10".into()), ("limit", "5".into())],
        );
        assert_eq!(sel, "homeseek/h/objects/book/history?after=10;limit=5");
        let (_, params) = sel.split_once('?').unwrap();
        let mut got = Vec::new();
        let pairs = params.split(';').filter_map(|p| p.split_once('='));
        walk(pairs, &["after", "limit"], |k, v| {
            got.push(format!("{k}={v}"));
            Ok(())
        })
        .unwrap();
        assert_eq!(got, ["after=10", "limit=5"]);
    }
}
