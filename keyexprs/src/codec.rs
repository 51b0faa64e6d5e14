//! The CBOR codec of every wire message. Messages derive serde's traits and
//! declare their remaining rules in [`Wire::validate`]; this module turns
//! them into bytes and back, enforcing the rules WIRE.md states for all.
//!
//! Decoding ([`from_bytes`]): the size limit, then CBOR into a
//! `ciborium::Value`, then serde deserialization through [`De`], which
//! visits each struct's fields in declaration order (the order of WIRE.md's
//! tables) and enforces the structural rules: a message map has `v`, at most
//! [`MAX_MAP_ENTRIES`] entries and no key twice; its unknown fields are
//! collected as dotted paths; absent and `null` are alike; unsigned integers
//! are unsigned; any float width, or an integer, reads as an `f64`, never NaN
//! or infinite; ids and tags are valid. Last, the message's own validation
//! pass checks ranges, sizes, stamps and the fields that depend on each
//! other, naming the field at fault.

use std::collections::HashSet;
use std::fmt;
use std::marker::PhantomData;

use ciborium::value::Value;
use serde::de::value::{StrDeserializer, StringDeserializer};
use serde::de::{self, DeserializeOwned, DeserializeSeed, Visitor};
use serde::{ser, Deserialize, Deserializer, Serialize, Serializer};

use crate::error::{
    DecodeCtx, Reject, WireError, MAX_MAP_ENTRIES, MAX_PAYLOAD_BYTES, MAX_REPLY_BYTES, WIRE_VERSION,
};
use crate::ids::{Tag, TAG_NEWTYPE};

/// A decoded message and the unknown fields it carried.
#[derive(Debug, Clone, PartialEq)]
pub struct Decoded<T> {
    /// The message.
    pub msg: T,
    /// Dotted paths of fields this version does not know (ignored).
    pub unknown_fields: Vec<String>,
}

/// How a message meets WIRE.md beyond the shape serde derives for it
/// (sealed: implemented by the messages of this crate).
pub trait Wire: Serialize + DeserializeOwned {
    /// Checks what the field types cannot say (ranges, sizes, stamps, fields
    /// that depend on each other), in the order of WIRE.md's table, naming
    /// the field at fault; reads the wire fields the struct does not hold
    /// one to one with [`Checks::take`].
    fn validate(&mut self, _c: &mut Checks<'_>) -> Result<(), WireError> {
        Ok(())
    }
    /// Wire fields the struct does not hold one to one, appended when encoding.
    fn extra_fields(&self) -> Vec<(&'static str, Value)> {
        Vec::new()
    }
}

/// A wire message (sealed: the messages are the ones of this crate).
pub trait Message: Wire {
    /// The message's name in the contract.
    const NAME: &'static str;
    /// Encodes to CBOR.
    fn encode(&self) -> Vec<u8> {
        to_bytes(self)
    }
    /// Decodes and validates an input (at most [`MAX_PAYLOAD_BYTES`]).
    fn decode(bytes: &[u8], ctx: &DecodeCtx) -> Result<Decoded<Self>, WireError> {
        Self::decode_limited(bytes, ctx, MAX_PAYLOAD_BYTES)
    }
    /// Decodes and validates a reply (at most [`MAX_REPLY_BYTES`]).
    fn decode_reply(bytes: &[u8], ctx: &DecodeCtx) -> Result<Decoded<Self>, WireError> {
        Self::decode_limited(bytes, ctx, MAX_REPLY_BYTES)
    }
    /// Decodes and validates a payload of at most `max_bytes`.
    fn decode_limited(
        bytes: &[u8],
        ctx: &DecodeCtx,
        max_bytes: usize,
    ) -> Result<Decoded<Self>, WireError> {
        from_bytes(bytes, ctx, max_bytes)
    }
}

/// Implements [`Message`] for message structs, named as in the contract.
macro_rules! messages {
    ($($t:ident),* $(,)?) => {
        $(impl $crate::codec::Message for $t {
            const NAME: &'static str = stringify!($t);
        })*
    };
}
pub(crate) use messages;

/// The message's CBOR map: `v`, its fields, then its extra fields.
fn message_value<T: Wire>(msg: &T) -> Result<Value, ciborium::value::Error> {
    let mut value = Value::serialized(msg)?;
    if let Value::Map(fields) = &mut value {
        fields.insert(0, (text("v"), Value::Integer(WIRE_VERSION.into())));
        let extra = msg.extra_fields().into_iter();
        fields.extend(extra.map(|(k, v)| (text(k), v)));
    }
    Ok(value)
}

fn text(s: &str) -> Value {
    Value::Text(s.to_owned())
}

fn to_bytes<T: Wire>(msg: &T) -> Vec<u8> {
    let mut out = Vec::with_capacity(128);
    // A message always serializes, and writing into a Vec cannot fail.
    if let Ok(value) = message_value(msg) {
        if ciborium::into_writer(&value, &mut out).is_err() {
            out.clear();
        }
    }
    out
}

fn from_bytes<T: Wire>(bytes: &[u8], ctx: &DecodeCtx, max: usize) -> Result<Decoded<T>, WireError> {
    if bytes.len() > max {
        return Err(WireError::new(
            Reject::Oversize,
            format!("{} bytes, at most {max}", bytes.len()),
        ));
    }
    let value: Value = ciborium::from_reader(bytes)
        .map_err(|e| WireError::new(Reject::Cbor, format!("not CBOR: {e}")))?;
    let mut unknown = Vec::new();
    let mut rest = Vec::new();
    let root = De {
        value,
        path: String::new(),
        field: false,
        versioned: false,
        unknown: &mut unknown,
        rest: Some(&mut rest),
    };
    let Versioned(mut msg) = Versioned::<T>::deserialize(root)?;
    let mut checks = Checks {
        ctx,
        rest,
        unknown: &mut unknown,
    };
    msg.validate(&mut checks)?;
    let rest = checks.rest.into_iter().map(|(k, _)| k);
    unknown.extend(rest);
    Ok(Decoded {
        msg,
        unknown_fields: unknown,
    })
}

/// What a message's validation consults besides its fields.
pub struct Checks<'a> {
    ctx: &'a DecodeCtx,
    /// The top-level map's text-keyed entries serde did not read.
    rest: Vec<(String, Value)>,
    unknown: &'a mut Vec<String>,
}

impl Checks<'_> {
    /// The future-stamp rule for the stamp in `field`.
    pub fn stamp(&self, field: &str, stamp_ns: u64) -> Result<(), WireError> {
        self.ctx.check_stamp(field, stamp_ns)
    }
    /// Reads the top-level wire field `name` that the struct does not hold
    /// one to one (absent reads as `null`), under the rules of every field;
    /// it is then not unknown.
    pub fn take<T: DeserializeOwned>(&mut self, name: &str) -> Result<T, WireError> {
        let value = match self.rest.iter().position(|(k, _)| k == name) {
            Some(i) => self.rest.remove(i).1,
            None => Value::Null,
        };
        let de = De {
            value,
            path: name.to_owned(),
            field: true,
            versioned: false,
            unknown: self.unknown,
            rest: None,
        };
        T::deserialize(de).map_err(|e| e.within(name))
    }
}

// ---- Validation helpers ------------------------------------------------------

/// A `bad_field` error of `field`.
pub(crate) fn bad(field: impl AsRef<str>, detail: impl Into<String>) -> WireError {
    WireError::at(Reject::BadField, field.as_ref(), detail)
}

/// `x` within `lo ..= hi`.
pub(crate) fn range(field: impl AsRef<str>, x: f64, lo: f64, hi: f64) -> Result<(), WireError> {
    if x < lo || x > hi {
        return Err(bad(field, format!("{x} is outside {lo} ..= {hi}")));
    }
    Ok(())
}

/// Text of at most `max` bytes.
pub(crate) fn short(field: &str, s: &str, max: usize) -> Result<(), WireError> {
    if s.len() > max {
        return Err(bad(field, format!("is {} bytes, at most {max}", s.len())));
    }
    Ok(())
}

/// An array of at most `max` entries.
pub(crate) fn at_most(field: &str, len: usize, max: usize) -> Result<(), WireError> {
    if len > max {
        return Err(bad(field, format!("has {len} entries, at most {max}")));
    }
    Ok(())
}

/// A position in a home: no coordinate beyond ±10⁶ m.
pub(crate) fn position(field: &str, p: Option<&[f64; 3]>) -> Result<(), WireError> {
    for (i, x) in p.into_iter().flatten().enumerate() {
        if x.abs() > 1.0e6 {
            let detail = format!("{x} m is not a position in a home");
            return Err(bad(format!("{field}[{i}]"), detail));
        }
    }
    Ok(())
}

// ---- Field helpers (serde attributes) ----------------------------------------

/// `deserialize_with` for an optional field with a default: absent or null
/// reads as `T::default()`.
pub(crate) fn or_default<'de, D: Deserializer<'de>, T: Deserialize<'de> + Default>(
    d: D,
) -> Result<T, D::Error> {
    Ok(Option::<T>::deserialize(d)?.unwrap_or_default())
}

/// `deserialize_with` for a required field of a nested map whose absence
/// WIRE.md counts as `bad_field` rather than `missing_field`.
pub(crate) fn present<'de, D: Deserializer<'de>, T: Deserialize<'de>>(d: D) -> Result<T, D::Error> {
    Option::<T>::deserialize(d)?.ok_or_else(|| de::Error::custom("is required"))
}

/// `deserialize_with` for a tag whose absence the validation fills in
/// from another field: absent or null reads as [`Tag::unset`].
pub(crate) fn tag_or_unset<'de, D: Deserializer<'de>>(d: D) -> Result<Tag, D::Error> {
    Ok(Option::<Tag>::deserialize(d)?.unwrap_or_else(Tag::unset))
}

/// `with` for a CBOR byte string.
pub(crate) mod bytes {
    use super::*;

    pub fn serialize<S: Serializer>(b: &[u8], s: S) -> Result<S::Ok, S::Error> {
        s.serialize_bytes(b)
    }
    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
        struct Bytes;
        impl Visitor<'_> for Bytes {
            type Value = Vec<u8>;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("bytes")
            }
            fn visit_byte_buf<E>(self, b: Vec<u8>) -> Result<Vec<u8>, E> {
                Ok(b)
            }
            fn visit_bytes<E>(self, b: &[u8]) -> Result<Vec<u8>, E> {
                Ok(b.to_vec())
            }
        }
        d.deserialize_byte_buf(Bytes)
    }
}

/// `with` for an array of messages, each a map with its own `v`.
pub(crate) mod versioned {
    use super::*;

    pub fn serialize<S: Serializer, T: Wire>(items: &[T], s: S) -> Result<S::Ok, S::Error> {
        s.collect_seq(items.iter().map(Versioned))
    }
    pub fn deserialize<'de, D: Deserializer<'de>, T: Wire>(d: D) -> Result<Vec<T>, D::Error> {
        let items = Vec::<Versioned<T>>::deserialize(d)?;
        Ok(items.into_iter().map(|m| m.0).collect())
    }
}

/// A message map with its `v`. Deserializes as the newtype [`VERSIONED`],
/// which tells [`De`] to check `v`.
struct Versioned<T>(T);

const VERSIONED: &str = "homeseek::Versioned";

impl<T: Wire> Serialize for Versioned<&T> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let value = message_value(self.0).map_err(ser::Error::custom)?;
        value.serialize(s)
    }
}

impl<'de, T: Deserialize<'de>> Deserialize<'de> for Versioned<T> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V<T>(PhantomData<T>);
        impl<'de, T: Deserialize<'de>> Visitor<'de> for V<T> {
            type Value = Versioned<T>;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a message map")
            }
            fn visit_newtype_struct<D: Deserializer<'de>>(
                self,
                d: D,
            ) -> Result<Self::Value, D::Error> {
                T::deserialize(d).map(Versioned)
            }
        }
        d.deserialize_newtype_struct(VERSIONED, V(PhantomData))
    }
}

// ---- The deserializer ---------------------------------------------------------

impl de::Error for WireError {
    fn custom<T: fmt::Display>(msg: T) -> Self {
        WireError::new(Reject::BadField, msg.to_string())
    }
    fn unknown_variant(variant: &str, expected: &'static [&'static str]) -> Self {
        let names: Vec<String> = expected.iter().map(|e| format!("`{e}`")).collect();
        let expected = match names.split_last() {
            Some((last, [])) => last.clone(),
            Some((last, init)) => format!("{} or {last}", init.join(", ")),
            None => "nothing".into(),
        };
        Self::custom(format_args!("is `{variant}`; expected {expected}"))
    }
    fn invalid_length(len: usize, exp: &dyn de::Expected) -> Self {
        Self::custom(format_args!("has {len} entries; expected {exp}"))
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

fn join(path: &str, name: &str) -> String {
    if path.is_empty() {
        name.to_owned()
    } else {
        format!("{path}.{name}")
    }
}

/// An unsigned integer of at most `max` (the largest of type `ty`).
fn unsigned(path: &str, value: &Value, max: u64, ty: &str) -> Result<u64, WireError> {
    let Value::Integer(i) = value else {
        let found = type_name(value);
        let detail = format!("expected unsigned integer, found {found}");
        return Err(WireError::at(Reject::BadField, path, detail));
    };
    let n = i128::from(*i);
    let n = u64::try_from(n).map_err(|_| {
        let detail = format!("{n} is not an unsigned 64-bit integer");
        WireError::at(Reject::BadField, path, detail)
    })?;
    if n > max {
        return Err(WireError::at(
            Reject::BadField,
            path,
            format!("{n} exceeds {ty}"),
        ));
    }
    Ok(n)
}

/// `v`: present and [`WIRE_VERSION`] (a bad one is named `v` at any depth).
fn check_version(v: Option<Value>) -> Result<(), WireError> {
    let v = match v {
        None | Some(Value::Null) => {
            return Err(WireError::at(Reject::Version, "v", "is required"));
        }
        Some(v) => unsigned("v", &v, u32::MAX.into(), "u32").map_err(|e| WireError {
            kind: Reject::Version,
            ..e
        })?,
    };
    if v != u64::from(WIRE_VERSION) {
        let detail = format!("is {v}; this receiver speaks version {WIRE_VERSION}");
        return Err(WireError::at(Reject::Version, "v", detail));
    }
    Ok(())
}

/// A serde deserializer over one CBOR value at `path` (dotted, empty at
/// the root), enforcing the structural rules of the wire contract.
struct De<'u> {
    value: Value,
    path: String,
    /// A field's value, where `null` means absent (an array element's
    /// `null` is a wrong type instead).
    field: bool,
    /// A message map, with its own `v`.
    versioned: bool,
    /// Where unknown fields are collected, in the order they are met.
    unknown: &'u mut Vec<String>,
    /// At the root: where the top-level map's unread text-keyed entries go.
    rest: Option<&'u mut Vec<(String, Value)>>,
}

impl De<'_> {
    fn err(&self, kind: Reject, detail: impl Into<String>) -> WireError {
        WireError::at(kind, &self.path, detail)
    }
    /// The value is not of the type `expected`: a field left out (or
    /// `null`) is missing, anything else is a bad field.
    fn wrong(&self, expected: &str) -> WireError {
        if self.field && self.value == Value::Null {
            return self.err(Reject::MissingField, "is required");
        }
        let found = type_name(&self.value);
        self.err(
            Reject::BadField,
            format!("expected {expected}, found {found}"),
        )
    }
    fn unsigned(&self, max: u64, ty: &str) -> Result<u64, WireError> {
        match self.value {
            Value::Integer(_) => unsigned(&self.path, &self.value, max, ty),
            _ => Err(self.wrong("unsigned integer")),
        }
    }
    fn number(&self) -> Result<f64, WireError> {
        let x = match self.value {
            Value::Float(x) => x,
            // Other encoders write 1.0 as 1.
            Value::Integer(i) => i128::from(i) as f64,
            _ => return Err(self.wrong("number")),
        };
        if !x.is_finite() {
            return Err(self.err(Reject::NonFinite, format!("{x} is not finite")));
        }
        Ok(x)
    }
    fn child(&mut self, value: Value, path: String, field: bool) -> De<'_> {
        De {
            value,
            path,
            field,
            versioned: false,
            unknown: self.unknown,
            rest: None,
        }
    }
}

impl<'de> Deserializer<'de> for De<'_> {
    type Error = WireError;

    fn deserialize_any<V: Visitor<'de>>(self, v: V) -> Result<V::Value, WireError> {
        match self.value {
            Value::Integer(i) => match u64::try_from(i) {
                Ok(n) => v.visit_u64(n),
                Err(_) => v.visit_i128(i.into()),
            },
            Value::Float(_) => self.deserialize_f64(v),
            Value::Text(s) => v.visit_string(s),
            Value::Bytes(b) => v.visit_byte_buf(b),
            Value::Bool(b) => v.visit_bool(b),
            Value::Null => v.visit_none(),
            Value::Array(_) => self.deserialize_seq(v),
            Value::Map(_) => self.deserialize_map(v),
            _ => Err(self.wrong("a plain value")),
        }
    }
    fn deserialize_bool<V: Visitor<'de>>(self, v: V) -> Result<V::Value, WireError> {
        match self.value {
            Value::Bool(b) => v.visit_bool(b),
            _ => Err(self.wrong("bool")),
        }
    }
    fn deserialize_i8<V: Visitor<'de>>(self, v: V) -> Result<V::Value, WireError> {
        match self.value {
            Value::Integer(i) => match i8::try_from(i128::from(i)) {
                Ok(n) => v.visit_i8(n),
                Err(_) => Err(self.err(Reject::BadField, "is outside -128 ..= 127")),
            },
            _ => Err(self.wrong("integer")),
        }
    }
    fn deserialize_u8<V: Visitor<'de>>(self, v: V) -> Result<V::Value, WireError> {
        v.visit_u64(self.unsigned(u8::MAX.into(), "u8")?)
    }
    fn deserialize_u16<V: Visitor<'de>>(self, v: V) -> Result<V::Value, WireError> {
        v.visit_u64(self.unsigned(u16::MAX.into(), "u16")?)
    }
    fn deserialize_u32<V: Visitor<'de>>(self, v: V) -> Result<V::Value, WireError> {
        v.visit_u64(self.unsigned(u32::MAX.into(), "u32")?)
    }
    fn deserialize_u64<V: Visitor<'de>>(self, v: V) -> Result<V::Value, WireError> {
        v.visit_u64(self.unsigned(u64::MAX, "u64")?)
    }
    fn deserialize_f32<V: Visitor<'de>>(self, v: V) -> Result<V::Value, WireError> {
        self.deserialize_f64(v)
    }
    fn deserialize_f64<V: Visitor<'de>>(self, v: V) -> Result<V::Value, WireError> {
        v.visit_f64(self.number()?)
    }
    fn deserialize_str<V: Visitor<'de>>(self, v: V) -> Result<V::Value, WireError> {
        self.deserialize_string(v)
    }
    fn deserialize_string<V: Visitor<'de>>(self, v: V) -> Result<V::Value, WireError> {
        match self.value {
            Value::Text(s) => v.visit_string(s),
            _ => Err(self.wrong("text")),
        }
    }
    fn deserialize_bytes<V: Visitor<'de>>(self, v: V) -> Result<V::Value, WireError> {
        self.deserialize_byte_buf(v)
    }
    fn deserialize_byte_buf<V: Visitor<'de>>(self, v: V) -> Result<V::Value, WireError> {
        match self.value {
            Value::Bytes(b) => v.visit_byte_buf(b),
            _ => Err(self.wrong("bytes")),
        }
    }
    fn deserialize_option<V: Visitor<'de>>(self, v: V) -> Result<V::Value, WireError> {
        match self.value {
            Value::Null => v.visit_none(),
            _ => v.visit_some(self),
        }
    }
    fn deserialize_newtype_struct<V: Visitor<'de>>(
        mut self,
        name: &'static str,
        v: V,
    ) -> Result<V::Value, WireError> {
        if name == VERSIONED {
            self.versioned = true;
        } else if name == TAG_NEWTYPE {
            let Value::Text(s) = &self.value else {
                return Err(self.wrong("text"));
            };
            if let Err(e) = Tag::new(s) {
                return Err(self.err(Reject::BadTag, format!("tag {e}")));
            }
        }
        v.visit_newtype_struct(self)
    }
    fn deserialize_seq<V: Visitor<'de>>(mut self, v: V) -> Result<V::Value, WireError> {
        let items = match std::mem::replace(&mut self.value, Value::Null) {
            Value::Array(items) => items,
            other => {
                self.value = other;
                return Err(self.wrong("array"));
            }
        };
        let total = items.len();
        let mut seq = Items {
            items: items.into_iter().enumerate(),
            de: &mut self,
        };
        let out = v.visit_seq(&mut seq)?;
        let left = seq.items.len();
        if left > 0 {
            let detail = format!("has {total} entries; expected {}", total - left);
            return Err(self.err(Reject::BadField, detail));
        }
        Ok(out)
    }
    fn deserialize_tuple<V: Visitor<'de>>(self, _len: usize, v: V) -> Result<V::Value, WireError> {
        self.deserialize_seq(v)
    }
    /// A map of data (StoreStats' counters), not a message map: no limit
    /// on its entries, a key given twice keeps its last value, and anything
    /// but a map reads as an empty one (as it always has).
    fn deserialize_map<V: Visitor<'de>>(mut self, v: V) -> Result<V::Value, WireError> {
        let items = match std::mem::replace(&mut self.value, Value::Null) {
            Value::Map(items) => items,
            _ => Vec::new(),
        };
        v.visit_map(Entries {
            items: items.into_iter(),
            value: None,
            key: String::new(),
            de: &mut self,
        })
    }
    /// A message map: its fields are visited in declaration order (every
    /// one of them: a field left out reads as `null`).
    fn deserialize_struct<V: Visitor<'de>>(
        mut self,
        _name: &'static str,
        fields: &'static [&'static str],
        v: V,
    ) -> Result<V::Value, WireError> {
        let items = match std::mem::replace(&mut self.value, Value::Null) {
            Value::Map(items) => items,
            Value::Null if self.field => return Err(self.wrong("map")),
            other => {
                let detail = format!("expected a map, found {}", type_name(&other));
                return Err(self.err(Reject::NotMap, detail));
            }
        };
        if items.len() > MAX_MAP_ENTRIES {
            let detail = format!(
                "a map of {} entries; a message map has at most {MAX_MAP_ENTRIES}",
                items.len()
            );
            return Err(self.err(Reject::BadField, detail));
        }
        let mut values: Vec<Option<Value>> = vec![None; fields.len()];
        let mut version = None;
        let mut rest = Vec::new();
        let mut seen = HashSet::with_capacity(items.len());
        for (key, value) in items {
            let Value::Text(key) = key else {
                let name = format!("<{} key>", type_name(&key));
                self.unknown.push(join(&self.path, &name));
                continue;
            };
            if !seen.insert(key.clone()) {
                let path = join(&self.path, &key);
                return Err(WireError::at(
                    Reject::BadField,
                    &path,
                    "field appears twice",
                ));
            }
            match fields.iter().position(|f| *f == key) {
                Some(i) => values[i] = Some(value),
                None if self.versioned && key == "v" => version = Some(value),
                None => rest.push((key, value)),
            }
        }
        if self.versioned {
            check_version(version)?;
        }
        let out = v.visit_map(Fields {
            names: fields.iter(),
            values: values.into_iter(),
            de: &mut self,
        })?;
        match self.rest {
            Some(top) => top.extend(rest),
            None => {
                let unknown = rest.into_iter().map(|(k, _)| join(&self.path, &k));
                self.unknown.extend(unknown);
            }
        }
        Ok(out)
    }
    fn deserialize_enum<V: Visitor<'de>>(
        self,
        _name: &'static str,
        _variants: &'static [&'static str],
        v: V,
    ) -> Result<V::Value, WireError> {
        match self.value {
            Value::Text(s) => v.visit_enum(StringDeserializer::<WireError>::new(s)),
            _ => Err(self.wrong("text")),
        }
    }

    serde::forward_to_deserialize_any! {
        i16 i32 i64 i128 u128 char unit unit_struct tuple_struct identifier ignored_any
    }
}

/// The elements of an array, at `path[i]`.
struct Items<'a, 'u> {
    items: std::iter::Enumerate<std::vec::IntoIter<Value>>,
    de: &'a mut De<'u>,
}

impl<'de> de::SeqAccess<'de> for Items<'_, '_> {
    type Error = WireError;
    fn next_element_seed<T: DeserializeSeed<'de>>(
        &mut self,
        seed: T,
    ) -> Result<Option<T::Value>, WireError> {
        let Some((i, value)) = self.items.next() else {
            return Ok(None);
        };
        let path = format!("{}[{i}]", self.de.path);
        let child = self.de.child(value, path.clone(), false);
        seed.deserialize(child)
            .map(Some)
            .map_err(|e| e.within(&path))
    }
    fn size_hint(&self) -> Option<usize> {
        Some(self.items.len())
    }
}

/// A message map's fields, in declaration order, at `path.name`.
struct Fields<'a, 'u> {
    names: std::slice::Iter<'static, &'static str>,
    values: std::vec::IntoIter<Option<Value>>,
    de: &'a mut De<'u>,
}

impl<'de> de::MapAccess<'de> for Fields<'_, '_> {
    type Error = WireError;
    fn next_key_seed<K: DeserializeSeed<'de>>(
        &mut self,
        seed: K,
    ) -> Result<Option<K::Value>, WireError> {
        match self.names.clone().next() {
            Some(name) => seed.deserialize(StrDeserializer::new(name)).map(Some),
            None => Ok(None),
        }
    }
    fn next_value_seed<V: DeserializeSeed<'de>>(&mut self, seed: V) -> Result<V::Value, WireError> {
        let name = self.names.next().copied().unwrap_or_default();
        let value = self.values.next().flatten().unwrap_or(Value::Null);
        let path = join(&self.de.path, name);
        let child = self.de.child(value, path.clone(), true);
        seed.deserialize(child).map_err(|e| e.within(&path))
    }
}

/// A data map's entries: keys at `path`, values at `path.key`.
struct Entries<'a, 'u> {
    items: std::vec::IntoIter<(Value, Value)>,
    value: Option<Value>,
    key: String,
    de: &'a mut De<'u>,
}

impl<'de> de::MapAccess<'de> for Entries<'_, '_> {
    type Error = WireError;
    fn next_key_seed<K: DeserializeSeed<'de>>(
        &mut self,
        seed: K,
    ) -> Result<Option<K::Value>, WireError> {
        let Some((key, value)) = self.items.next() else {
            return Ok(None);
        };
        self.key = key.as_text().unwrap_or_default().to_owned();
        self.value = Some(value);
        let path = self.de.path.clone();
        let child = self.de.child(key, path.clone(), false);
        seed.deserialize(child)
            .map(Some)
            .map_err(|e| e.within(&path))
    }
    fn next_value_seed<V: DeserializeSeed<'de>>(&mut self, seed: V) -> Result<V::Value, WireError> {
        let value = self.value.take().unwrap_or(Value::Null);
        let path = join(&self.de.path, &self.key);
        let child = self.de.child(value, path.clone(), false);
        seed.deserialize(child).map_err(|e| e.within(&path))
    }
}
