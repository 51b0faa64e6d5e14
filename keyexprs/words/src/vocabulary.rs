//! The names people type for the things a home knows: one vocabulary
//! (`deploy/objects/vocabulary.toml`) maps what is typed ("Keys", "tv
//! remote", "my book") to the tag Tier 1 stores and the class Tier 2
//! searches for, and says what to call the thing in a sentence. The wire's
//! tag pattern stays strict: clients normalise before they ask.

use std::collections::BTreeMap;

use homeseek_keyexprs::{IdError, Tag};
use serde::Deserialize;
use thiserror::Error;

/// A thing of the vocabulary, by its tag.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Thing {
    /// The tag its sightings are stored under (Tier 1).
    pub tag: Tag,
    /// The object class an active search looks for (Tier 2).
    pub class: Tag,
    /// What a sentence calls it ("keys", "TV remote").
    pub name: String,
    /// Whether the name is plural ("Are these your keys?").
    pub plural: bool,
    /// Other names people use for it.
    pub aliases: Vec<String>,
}

impl Thing {
    /// `the keys were` / `the book was`: the name with its verb.
    pub fn the_was(&self) -> String {
        format!(
            "the {} {}",
            self.name,
            if self.plural { "were" } else { "was" }
        )
    }
    /// `Are these your keys?` / `Is this your book?`
    pub fn is_this_yours(&self) -> String {
        if self.plural {
            format!("Are these your {}?", self.name)
        } else {
            format!("Is this your {}?", self.name)
        }
    }
}

/// Why a vocabulary file or a typed name was refused.
#[derive(Debug, Error)]
pub enum VocabularyError {
    /// Not valid TOML for a vocabulary.
    #[error("{origin}: {detail}")]
    Syntax {
        /// The file.
        origin: String,
        /// What was wrong.
        detail: String,
    },
    /// A tag, class or alias that cannot be.
    #[error("{origin}: thing `{thing}`: {detail}")]
    Invalid {
        /// The file.
        origin: String,
        /// The thing.
        thing: String,
        /// What was wrong.
        detail: String,
    },
    /// What was typed is no thing of the vocabulary and cannot be a tag.
    #[error("`{typed}` is not something homeseek can look for{}", did_you_mean(.suggestion))]
    Unknown {
        /// What was typed.
        typed: String,
        /// The nearest known name, if one is near.
        suggestion: Option<String>,
        /// Why it cannot be a tag.
        #[source]
        source: IdError,
    },
}

fn did_you_mean(s: &Option<String>) -> String {
    s.as_ref()
        .map(|s| format!("; did you mean {s}?"))
        .unwrap_or_default()
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    #[serde(default)]
    thing: BTreeMap<String, ThingFile>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct ThingFile {
    #[serde(default)]
    aliases: Vec<String>,
    class: Option<String>,
    name: Option<String>,
    #[serde(default)]
    plural: bool,
}

/// The things a home knows by name.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Vocabulary {
    things: Vec<Thing>,
}

/// What is typed, as the vocabulary compares it: lower case, without a
/// leading "my" or "the", words joined by `_`.
pub fn normalise(typed: &str) -> String {
    let lower = typed.trim().to_lowercase();
    let mut words: Vec<&str> = lower
        .split(|c: char| c.is_whitespace() || c == '-' || c == '_')
        .filter(|w| !w.is_empty())
        .collect();
    while words.len() > 1 && matches!(words[0], "my" | "the" | "our" | "a") {
        words.remove(0);
    }
    words.join("_")
}

impl Vocabulary {
    /// Parses and checks vocabulary text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<Self, VocabularyError> {
        let file: File = toml::from_str(text).map_err(|e| VocabularyError::Syntax {
            origin: origin.into(),
            detail: e.to_string(),
        })?;
        let mut things: Vec<Thing> = Vec::new();
        for (tag, t) in file.thing {
            let bad = |detail: String| VocabularyError::Invalid {
                origin: origin.into(),
                thing: tag.clone(),
                detail,
            };
            let tag_ = Tag::new(&tag).map_err(|e| bad(format!("the tag {e}")))?;
            let class = match &t.class {
                Some(c) => Tag::new(c).map_err(|e| bad(format!("class `{c}` {e}")))?,
                None => tag_.clone(),
            };
            let aliases: Vec<String> = t.aliases.iter().map(|a| normalise(a)).collect();
            if let Some(a) = aliases.iter().find(|a| a.is_empty()) {
                return Err(bad(format!("an empty alias `{a}`")));
            }
            things.push(Thing {
                name: t.name.unwrap_or_else(|| tag.replace(['_', '-'], " ")),
                tag: tag_,
                class,
                plural: t.plural,
                aliases,
            });
        }
        // A name may stand for one thing only.
        let mut seen: BTreeMap<&str, &str> = BTreeMap::new();
        for t in &things {
            for n in std::iter::once(t.tag.as_str()).chain(t.aliases.iter().map(String::as_str)) {
                if let Some(other) = seen.insert(n, t.tag.as_str()) {
                    if other != t.tag.as_str() {
                        return Err(VocabularyError::Invalid {
                            origin: origin.into(),
                            thing: t.tag.to_string(),
                            detail: format!("`{n}` also names `{other}`"),
                        });
                    }
                }
            }
        }
        Ok(Self { things })
    }

    /// The things as `homeseek things` lists them: name, tag, the class
    /// searched for, whether the store holds it (`stored`: the tags it has
    /// a location for), other names; then the stored tags it has no
    /// other name for.
    pub fn table(&self, stored: &[String]) -> String {
        let holds = |t: &Thing| {
            stored
                .iter()
                .any(|s| s == t.tag.as_str() || t.aliases.contains(s))
        };
        let mut out = format!(
            "{:<14} {:<14} {:<12} {:<9} also called\n",
            "name", "tag", "searched as", "stored"
        );
        for t in &self.things {
            let aliases: Vec<String> = t.aliases.iter().map(|a| a.replace('_', " ")).collect();
            out.push_str(&format!(
                "{:<14} {:<14} {:<12} {:<9} {}\n",
                t.name,
                t.tag.as_str(),
                t.class.as_str(),
                if holds(t) { "yes" } else { "-" },
                aliases.join(", ")
            ));
        }
        let others: Vec<&str> = stored
            .iter()
            .filter(|s| {
                !self
                    .things
                    .iter()
                    .any(|t| t.tag.as_str() == s.as_str() || t.aliases.contains(s))
            })
            .map(String::as_str)
            .collect();
        if !others.is_empty() {
            out.push_str(&format!(
                "\nAlso in this home's store (no other names): {}\n",
                others.join(", ")
            ));
        }
        out
    }

    /// The vocabulary homeseek ships, or an installer's copy (see
    /// `homeseek_assets`: `objects/vocabulary.toml`).
    pub fn load() -> Result<Self, VocabularyError> {
        let file = |e: homeseek_assets::AssetError| VocabularyError::Syntax {
            origin: "vocabulary".into(),
            detail: e.to_string(),
        };
        let a = homeseek_assets::read(homeseek_assets::Kind::Objects, "vocabulary".as_ref())
            .map_err(file)?;
        Self::parse(a.text().map_err(file)?, &a.origin)
    }

    /// The things, by tag.
    pub fn things(&self) -> &[Thing] {
        &self.things
    }

    /// The thing stored under `tag`, if the vocabulary knows it.
    pub fn by_tag(&self, tag: &Tag) -> Option<&Thing> {
        self.things.iter().find(|t| &t.tag == tag)
    }

    /// What `typed` stands for: a thing by its tag or an alias, or else a
    /// tag the vocabulary does not know (the store may); refused, with the
    /// nearest name, when it cannot be a tag.
    pub fn resolve(&self, typed: &str) -> Result<Thing, VocabularyError> {
        let n = normalise(typed);
        if let Some(t) = self
            .things
            .iter()
            .find(|t| t.tag.as_str() == n || t.aliases.contains(&n))
        {
            return Ok(t.clone());
        }
        match Tag::new(&n) {
            Ok(tag) => Ok(Thing {
                name: n.replace(['_', '-'], " "),
                class: tag.clone(),
                tag,
                plural: false,
                aliases: Vec::new(),
            }),
            Err(source) => Err(VocabularyError::Unknown {
                typed: typed.into(),
                suggestion: self.nearest(&n),
                source,
            }),
        }
    }

    /// The tags to ask the store for `typed`, in order: its thing's tag,
    /// then what was typed and the thing's other names where they are tags
    /// (sightings stored under an older name still answer).
    pub fn tags_for(&self, typed: &str) -> Result<(Thing, Vec<Tag>), VocabularyError> {
        let thing = self.resolve(typed)?;
        let mut tags = vec![thing.tag.clone()];
        let names = std::iter::once(normalise(typed)).chain(thing.aliases.iter().cloned());
        for t in names.filter_map(|n| Tag::new(&n).ok()) {
            if !tags.contains(&t) {
                tags.push(t);
            }
        }
        Ok((thing, tags))
    }

    /// The known name nearest to `typed` (a tag or an alias, said as its
    /// thing's name), when it is a slip away: at most 2 edits (a swap of two letters is one), or 1 for
    /// names of up to 4 letters.
    pub fn nearest(&self, typed: &str) -> Option<String> {
        let n = normalise(typed);
        let mut best: Option<(usize, &Thing)> = None;
        for t in &self.things {
            for name in std::iter::once(t.tag.as_str()).chain(t.aliases.iter().map(String::as_str))
            {
                let d = strsim::osa_distance(&n, name);
                let near = if name.len() <= 4 { 1 } else { 2 };
                if d > 0 && d <= near && best.is_none_or(|(b, _)| d < b) {
                    best = Some((d, t));
                }
            }
        }
        best.map(|(_, t)| t.name.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> Vocabulary {
        let text = include_str!("../../../deploy/objects/vocabulary.toml");
        Vocabulary::parse(text, "vocabulary.toml").unwrap()
    }

    #[test]
    fn what_people_type_is_normalised_to_the_stored_tag_and_the_searched_class() {
        let v = shipped();
        let r = |typed: &str| v.resolve(typed).unwrap();
        assert_eq!(normalise("  My TV-Remote "), "tv_remote");
        assert_eq!(r("Book").tag.as_str(), "book");
        assert_eq!(r("tv remote").tag.as_str(), "tv_remote");
        assert_eq!(r("the remote").tag.as_str(), "tv_remote");
        let keys = r("keys");
        assert_eq!(
            (keys.tag.as_str(), keys.class.as_str()),
            ("keyring", "keys")
        );
        assert_eq!(keys.is_this_yours(), "Are these your keys?");
        assert_eq!(keys.the_was(), "the keys were");
        assert_eq!(r("book").is_this_yours(), "Is this your book?");
        // Not in the vocabulary but a tag: the store may know it.
        let w = r("Wallet");
        assert_eq!((w.tag.as_str(), w.class.as_str()), ("wallet", "wallet"));
    }

    #[test]
    fn older_names_are_asked_after_the_thing_s_tag() {
        let v = shipped();
        let (_, tags) = v.tags_for("keys").unwrap();
        let tags: Vec<&str> = tags.iter().map(Tag::as_str).collect();
        assert_eq!(tags[..2], ["keyring", "keys"]);
        assert!(tags.contains(&"key"), "{tags:?}");
    }

    #[test]
    fn a_slip_gets_the_nearest_name_and_a_non_tag_is_refused_with_it() {
        let v = shipped();
        assert_eq!(v.nearest("bok").as_deref(), Some("book"));
        assert_eq!(v.nearest("kyes").as_deref(), Some("keys"));
        assert_eq!(v.nearest("umbrella"), None);
        let e = v.resolve("bo?k").unwrap_err().to_string();
        assert_eq!(
            e,
            "`bo?k` is not something homeseek can look for; did you mean book?"
        );
    }

    #[test]
    fn a_bad_vocabulary_is_refused_naming_the_thing() {
        let e = Vocabulary::parse("[thing.Book]\n", "v.toml")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("v.toml: thing `Book`: the tag"), "{e}");
        let e = Vocabulary::parse(
            "[thing.a]\naliases = [\"x\"]\n[thing.b]\naliases = [\"x\"]\n",
            "v.toml",
        )
        .unwrap_err()
        .to_string();
        assert_eq!(e, "v.toml: thing `b`: `x` also names `a`");
        assert!(Vocabulary::parse("[thing.a]\ncolour = 1\n", "v.toml").is_err());
    }
}
