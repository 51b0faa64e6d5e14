//! Answers as JSON for scripts (`--json`): a payload's CBOR as it is, with
//! each UNIX stamp also said as a date beside it.

use thiserror::Error;

/// A reply that is not CBOR.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("reply is not CBOR: {0}")]
pub struct NotCbor(pub String);

/// A CBOR payload as JSON (for `--json` output), with each UNIX stamp
/// (`stamp_ns`, `received_ns`, …) also said as a UTC date beside it
/// (`stamp_utc`).
pub fn cbor_to_json(bytes: &[u8]) -> Result<serde_json::Value, NotCbor> {
    let v: ciborium::value::Value =
        ciborium::from_reader(bytes).map_err(|e| NotCbor(e.to_string()))?;
    let mut j = value_to_json(v);
    with_readable_times(&mut j);
    Ok(j)
}

/// Stamps from 2001 on; smaller `_ns` values are durations, not dates.
const FIRST_STAMP_NS: u64 = 978_307_200_000_000_000;

fn with_readable_times(j: &mut serde_json::Value) {
    match j {
        serde_json::Value::Object(m) => {
            let dates: Vec<(String, String)> = m
                .iter()
                .filter_map(|(k, v)| {
                    let base = k.strip_suffix("_ns")?;
                    let ns = v.as_u64().filter(|ns| *ns >= FIRST_STAMP_NS)?;
                    Some((format!("{base}_utc"), crate::utc(ns)))
                })
                .collect();
            for v in m.values_mut() {
                with_readable_times(v);
            }
            for (k, v) in dates {
                m.entry(k).or_insert(serde_json::Value::String(v));
            }
        }
        serde_json::Value::Array(a) => a.iter_mut().for_each(with_readable_times),
        _ => {}
    }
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
