//! Validated names that appear in keys and messages.

use std::fmt;
use std::sync::Arc;

use serde::de::{self, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use thiserror::Error;

/// Longest id or tag accepted, in bytes.
pub const MAX_NAME_LEN: usize = 64;

/// A name that failed validation.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum IdError {
    /// Empty string.
    #[error("is empty")]
    Empty,
    /// Longer than [`MAX_NAME_LEN`].
    #[error("is {0} bytes long, more than {MAX_NAME_LEN}")]
    TooLong(usize),
    /// A character outside the allowed set.
    #[error("`{text}` has {found:?}; allowed are {allowed}")]
    BadChar {
        /// The rejected text.
        text: String,
        /// The first offending character.
        found: char,
        /// The allowed set.
        allowed: &'static str,
    },
    /// Not a decimal number.
    #[error("`{0}` is not a decimal u64")]
    NotNumber(String),
}

fn check(text: &str, ok: fn(char) -> bool, allowed: &'static str) -> Result<(), IdError> {
    if text.is_empty() {
        return Err(IdError::Empty);
    }
    if text.len() > MAX_NAME_LEN {
        return Err(IdError::TooLong(text.len()));
    }
    if let Some(found) = text.chars().find(|c| !ok(*c)) {
        return Err(IdError::BadChar {
            text: text.chars().take(80).collect(),
            found,
            allowed,
        });
    }
    Ok(())
}

/// A home, node or role name: `[A-Za-z0-9_-]{1,64}`, safe as one key chunk.
///
/// Shared text (`Arc<str>`): a clone is a count, not a copy, so that a store
/// holding a million sightings of fifty nodes holds fifty names.
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Id(Arc<str>);

impl Id {
    /// Validates `text` as an id.
    pub fn new(text: &str) -> Result<Self, IdError> {
        check(
            text,
            |c| c.is_ascii_alphanumeric() || c == '_' || c == '-',
            "[A-Za-z0-9_-]",
        )?;
        Ok(Self(text.into()))
    }
    /// The id as text.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// An id from a constant of this crate that is known to be valid.
    pub(crate) fn from_trusted(text: &'static str) -> Self {
        debug_assert!(Id::new(text).is_ok());
        Self(text.into())
    }
}

/// An object class tag: `[a-z0-9_-]{1,64}` (lower case, the home map's class names).
/// Shared text, as [`Id`].
#[derive(Debug, Clone, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Tag(Arc<str>);

impl Tag {
    /// Validates `text` as a tag.
    pub fn new(text: &str) -> Result<Self, IdError> {
        check(
            text,
            |c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_' || c == '-',
            "[a-z0-9_-]",
        )?;
        Ok(Self(text.into()))
    }
    /// The tag as text.
    pub fn as_str(&self) -> &str {
        &self.0
    }

    /// An empty tag, which [`Tag::new`] never makes: it stands in for a
    /// field a decoder fills in from another one.
    pub(crate) fn unset() -> Self {
        Self("".into())
    }
}

/// The newtype name a [`Tag`] deserializes as, so that the wire codec can
/// count an invalid one as `bad_tag` rather than `bad_field`.
pub(crate) const TAG_NEWTYPE: &str = "homeseek::Tag";

impl<'de> Deserialize<'de> for Id {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let text = String::deserialize(d)?;
        Id::new(&text).map_err(de::Error::custom)
    }
}

impl<'de> Deserialize<'de> for Tag {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct TagVisitor;
        impl<'de> Visitor<'de> for TagVisitor {
            type Value = Tag;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a tag")
            }
            fn visit_newtype_struct<D: Deserializer<'de>>(self, d: D) -> Result<Tag, D::Error> {
                let text = String::deserialize(d)?;
                Tag::new(&text).map_err(|e| de::Error::custom(format_args!("tag {e}")))
            }
        }
        d.deserialize_newtype_struct(TAG_NEWTYPE, TagVisitor)
    }
}

macro_rules! text_impls {
    ($t:ty) => {
        impl fmt::Display for $t {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(&self.0)
            }
        }
        impl Serialize for $t {
            fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.serialize_str(&self.0)
            }
        }
        impl std::str::FromStr for $t {
            type Err = IdError;
            fn from_str(s: &str) -> Result<Self, IdError> {
                Self::new(s)
            }
        }
        impl AsRef<str> for $t {
            fn as_ref(&self) -> &str {
                &self.0
            }
        }
    };
}
text_impls!(Id);
text_impls!(Tag);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tags_are_lower_case_class_names() {
        assert!(Tag::new("tv_remote").is_ok());
        assert!(Tag::new("key-ring2").is_ok());
        assert_eq!(Tag::new(""), Err(IdError::Empty));
        assert!(matches!(
            Tag::new("Book"),
            Err(IdError::BadChar { found: 'B', .. })
        ));
        assert!(Tag::new("a/b").is_err());
        assert!(Tag::new("*").is_err());
        assert!(matches!(
            Tag::new(&"a".repeat(65)),
            Err(IdError::TooLong(65))
        ));
    }

    #[test]
    fn ids_allow_upper_case_but_no_key_syntax() {
        assert!(Id::new("LivingRoom-Cam_1").is_ok());
        for bad in ["a/b", "$*", "a*", "**", "a?b", "a#b", "a b"] {
            assert!(Id::new(bad).is_err(), "{bad}");
        }
    }
}
