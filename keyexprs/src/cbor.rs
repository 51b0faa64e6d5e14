//! Small helpers to read and write CBOR maps field by field, so that every
//! decoder validates every field and names the one that was wrong.

use std::collections::HashMap;

use ciborium::value::{Integer, Value};

use crate::ids::{Id, Tag};
use crate::wire::{Reject, WireError, MAX_MAP_ENTRIES};

/// Conversion between a message and its CBOR map (the sealed half of `Message`).
pub trait Codec: Sized {
    /// Builds the CBOR value.
    fn to_value(&self) -> Value;
    /// Reads the fields (after `v` has been checked).
    fn from_map(map: &mut MapReader, ctx: &crate::wire::DecodeCtx) -> Result<Self, WireError>;
}

/// Builds a CBOR map with text keys, in insertion order.
#[derive(Default)]
pub(crate) struct MapBuilder(Vec<(Value, Value)>);

impl MapBuilder {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn put(mut self, key: &str, value: Value) -> Self {
        self.0.push((Value::Text(key.to_owned()), value));
        self
    }
    pub fn opt(self, key: &str, value: Option<Value>) -> Self {
        match value {
            Some(v) => self.put(key, v),
            None => self,
        }
    }
    pub fn build(self) -> Value {
        Value::Map(self.0)
    }
}

pub(crate) fn u(v: u64) -> Value {
    Value::Integer(Integer::from(v))
}
pub(crate) fn f(v: f64) -> Value {
    Value::Float(v)
}
pub(crate) fn t(v: &str) -> Value {
    Value::Text(v.to_owned())
}
pub(crate) fn b(v: bool) -> Value {
    Value::Bool(v)
}
pub(crate) fn arr<T>(items: &[T], each: impl Fn(&T) -> Value) -> Value {
    Value::Array(items.iter().map(each).collect())
}
pub(crate) fn opt_pos(p: &Option<[f64; 3]>) -> Value {
    match p {
        Some(p) => arr(p, |x| f(*x)),
        None => Value::Null,
    }
}

pub(crate) fn encode(value: &Value) -> Vec<u8> {
    let mut out = Vec::with_capacity(128);
    // Writing into a Vec cannot fail, and every Value built here is finite in size.
    if ciborium::into_writer(value, &mut out).is_err() {
        out.clear();
    }
    out
}

fn err(kind: Reject, field: &str, detail: impl Into<String>) -> WireError {
    WireError {
        kind,
        field: Some(field.to_owned()),
        detail: detail.into(),
    }
}

fn type_name(v: &Value) -> &'static str {
    match v {
        Value::Integer(_) => "integer",
        Value::Bytes(_) => "bytes",
        Value::Float(_) => "float",
        Value::Text(_) => "text",
        Value::Bool(_) => "bool",
        Value::Null => "null",
        Value::Tag(_, _) => "tagged value",
        Value::Array(_) => "array",
        Value::Map(_) => "map",
        _ => "unknown value",
    }
}

/// Reads the fields of one CBOR map, remembering which were used.
pub struct MapReader {
    path: String,
    entries: Vec<(String, Option<Value>)>,
    /// Position of each name in `entries`.
    index: HashMap<String, usize>,
    unknown: Vec<String>,
}

impl MapReader {
    pub fn new(path: &str, value: Value) -> Result<Self, WireError> {
        let Value::Map(items) = value else {
            return Err(WireError {
                kind: Reject::NotMap,
                field: (!path.is_empty()).then(|| path.to_owned()),
                detail: format!("expected a map, found {}", type_name(&value)),
            });
        };
        if items.len() > MAX_MAP_ENTRIES {
            return Err(WireError {
                kind: Reject::BadField,
                field: (!path.is_empty()).then(|| path.to_owned()),
                detail: format!(
                    "a map of {} entries; a message map has at most {MAX_MAP_ENTRIES}",
                    items.len()
                ),
            });
        }
        let mut entries = Vec::with_capacity(items.len());
        let mut unknown = Vec::new();
        // Linear in the map's size: an index of the names seen so far (a
        // scan of `entries` per key made a 12 000-key map cost 0.29 s).
        let mut index: HashMap<String, usize> = HashMap::with_capacity(items.len());
        for (k, v) in items {
            match k {
                Value::Text(k) => {
                    if index.contains_key(&k) {
                        return Err(err(
                            Reject::BadField,
                            &join(path, &k),
                            "field appears twice",
                        ));
                    }
                    index.insert(k.clone(), entries.len());
                    entries.push((k, Some(v)));
                }
                other => unknown.push(join(path, &format!("<{} key>", type_name(&other)))),
            }
        }
        Ok(Self {
            path: path.to_owned(),
            entries,
            index,
            unknown,
        })
    }

    pub fn field(&self, name: &str) -> String {
        join(&self.path, name)
    }

    /// Takes a field; `None` when absent or null.
    pub fn take(&mut self, name: &str) -> Option<Value> {
        let slot = self.entries.get_mut(*self.index.get(name)?)?;
        match slot.1.take() {
            Some(Value::Null) | None => None,
            Some(v) => Some(v),
        }
    }

    pub fn req(&mut self, name: &str) -> Result<Value, WireError> {
        self.take(name)
            .ok_or_else(|| err(Reject::MissingField, &self.field(name), "is required"))
    }

    pub fn u64(&mut self, name: &str) -> Result<u64, WireError> {
        let v = self.req(name)?;
        as_u64(&self.field(name), v)
    }
    pub fn opt_u64(&mut self, name: &str) -> Result<Option<u64>, WireError> {
        let field = self.field(name);
        self.take(name).map(|v| as_u64(&field, v)).transpose()
    }
    pub fn f64(&mut self, name: &str) -> Result<f64, WireError> {
        let v = self.req(name)?;
        as_f64(&self.field(name), v)
    }
    pub fn opt_f64(&mut self, name: &str) -> Result<Option<f64>, WireError> {
        let field = self.field(name);
        self.take(name).map(|v| as_f64(&field, v)).transpose()
    }
    pub fn bytes(&mut self, name: &str) -> Result<Vec<u8>, WireError> {
        let field = self.field(name);
        match self.req(name)? {
            Value::Bytes(b) => Ok(b),
            other => Err(err(
                Reject::BadField,
                &field,
                format!("expected bytes, found {}", type_name(&other)),
            )),
        }
    }
    pub fn bool(&mut self, name: &str) -> Result<bool, WireError> {
        let field = self.field(name);
        self.opt_bool(name)?
            .ok_or_else(|| err(Reject::MissingField, &field, "is required"))
    }
    pub fn text(&mut self, name: &str) -> Result<String, WireError> {
        let v = self.req(name)?;
        as_text(&self.field(name), v)
    }
    pub fn opt_text(&mut self, name: &str) -> Result<Option<String>, WireError> {
        let field = self.field(name);
        self.take(name).map(|v| as_text(&field, v)).transpose()
    }
    pub fn id(&mut self, name: &str) -> Result<Id, WireError> {
        let field = self.field(name);
        let s = self.text(name)?;
        Id::new(&s).map_err(|e| err(Reject::BadField, &field, e.to_string()))
    }
    pub fn tag(&mut self, name: &str) -> Result<Tag, WireError> {
        let field = self.field(name);
        let s = self.text(name)?;
        as_tag(&field, &s)
    }
    pub fn opt_tag(&mut self, name: &str) -> Result<Option<Tag>, WireError> {
        let field = self.field(name);
        match self.opt_text(name)? {
            Some(s) => Ok(Some(as_tag(&field, &s)?)),
            None => Ok(None),
        }
    }
    pub fn opt_bool(&mut self, name: &str) -> Result<Option<bool>, WireError> {
        let field = self.field(name);
        match self.take(name) {
            None => Ok(None),
            Some(Value::Bool(b)) => Ok(Some(b)),
            Some(v) => Err(err(
                Reject::BadField,
                &field,
                format!("expected bool, found {}", type_name(&v)),
            )),
        }
    }
    pub fn array(&mut self, name: &str) -> Result<Vec<Value>, WireError> {
        let v = self.req(name)?;
        as_array(&self.field(name), v)
    }
    pub fn opt_array(&mut self, name: &str) -> Result<Vec<Value>, WireError> {
        let field = self.field(name);
        match self.take(name) {
            None => Ok(Vec::new()),
            Some(v) => as_array(&field, v),
        }
    }
    pub fn opt_position(&mut self, name: &str) -> Result<Option<[f64; 3]>, WireError> {
        let field = self.field(name);
        let Some(v) = self.take(name) else {
            return Ok(None);
        };
        let items = as_array(&field, v)?;
        if items.len() != 3 {
            return Err(err(
                Reject::BadField,
                &field,
                format!("expected [x, y, z], found {} numbers", items.len()),
            ));
        }
        let mut out = [0.0; 3];
        for (i, item) in items.into_iter().enumerate() {
            out[i] = as_f64(&format!("{field}[{i}]"), item)?;
            if out[i].abs() > 1.0e6 {
                return Err(err(
                    Reject::BadField,
                    &format!("{field}[{i}]"),
                    format!("{} m is not a position in a home", out[i]),
                ));
            }
        }
        Ok(Some(out))
    }

    /// Merges another reader's unknown fields into this one's.
    pub fn absorb(&mut self, other: MapReader) {
        self.unknown.extend(other.finish());
    }

    /// The unknown fields: present but never taken.
    pub fn finish(self) -> Vec<String> {
        let mut unknown = self.unknown;
        for (k, v) in self.entries {
            if v.is_some() {
                unknown.push(join(&self.path, &k));
            }
        }
        unknown
    }
}

fn join(path: &str, name: &str) -> String {
    if path.is_empty() {
        name.to_owned()
    } else {
        format!("{path}.{name}")
    }
}

pub(crate) fn as_u64(field: &str, v: Value) -> Result<u64, WireError> {
    match v {
        Value::Integer(i) => u64::try_from(i).map_err(|_| {
            err(
                Reject::BadField,
                field,
                format!("{} is not an unsigned 64-bit integer", i128::from(i)),
            )
        }),
        other => Err(err(
            Reject::BadField,
            field,
            format!("expected unsigned integer, found {}", type_name(&other)),
        )),
    }
}

pub(crate) fn as_u32(field: &str, v: Value) -> Result<u32, WireError> {
    let n = as_u64(field, v)?;
    u32::try_from(n).map_err(|_| err(Reject::BadField, field, format!("{n} exceeds u32")))
}

/// Any float width, or an integer (other encoders write 1.0 as 1). Never NaN or infinite.
pub(crate) fn as_f64(field: &str, v: Value) -> Result<f64, WireError> {
    let x = match v {
        Value::Float(x) => x,
        Value::Integer(i) => i128::from(i) as f64,
        other => {
            return Err(err(
                Reject::BadField,
                field,
                format!("expected number, found {}", type_name(&other)),
            ))
        }
    };
    if !x.is_finite() {
        return Err(err(Reject::NonFinite, field, format!("{x} is not finite")));
    }
    Ok(x)
}

pub(crate) fn as_text(field: &str, v: Value) -> Result<String, WireError> {
    match v {
        Value::Text(s) => Ok(s),
        other => Err(err(
            Reject::BadField,
            field,
            format!("expected text, found {}", type_name(&other)),
        )),
    }
}

pub(crate) fn as_tag(field: &str, s: &str) -> Result<Tag, WireError> {
    Tag::new(s).map_err(|e| err(Reject::BadTag, field, format!("tag {e}")))
}

pub(crate) fn as_array(field: &str, v: Value) -> Result<Vec<Value>, WireError> {
    match v {
        Value::Array(items) => Ok(items),
        other => Err(err(
            Reject::BadField,
            field,
            format!("expected array, found {}", type_name(&other)),
        )),
    }
}

pub(crate) fn bad(field: &str, detail: impl Into<String>) -> WireError {
    err(Reject::BadField, field, detail)
}
