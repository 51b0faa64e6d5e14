//! Who may start a search from outside the home.
//!
//! The gateway's router sees every request that comes through the cloud as
//! the cloud router's certificate, so router rules cannot tell a family
//! member from a cloud service. A family member's request therefore carries
//! a [`FamilyAuth`]: an HMAC-SHA256, keyed with the search token the home
//! issued at enrolment, over what the request asks ([`mac`]). The token
//! never crosses the network, so the cloud, which relays and sees the
//! request, can neither forge one nor change its tag or parameters; a
//! request older or newer than [`FRESH_NS`] is refused, and so is one seen
//! before ([`Replays`]). The tier manager checks it against the gateway's
//! family file, written by `homeseek deploy add-member` and read again at
//! every request, so enrolling or revoking a member needs no restart. Pure:
//! the caller reads the file and the clock.

use std::collections::{BTreeMap, HashMap, HashSet};

use homeseek_keyexprs::agents::FamilyAuth;
use homeseek_keyexprs::{Id, Tag};
use ring::hmac;
use serde::Deserialize;

/// The family file's format version.
pub const FAMILY_FILE_VERSION: u32 = 1;

/// How far a request's `stamp_ns` may be from the gateway's clock, ns.
pub const FRESH_NS: u64 = 60_000_000_000;

/// Most requests of one member remembered against replays (more within
/// [`FRESH_NS`] are refused until older ones age out): one member cannot
/// crowd out the others.
pub const MAX_REMEMBERED: usize = 256;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct FamilyFile {
    v: u32,
    home: String,
    members: Vec<Entry>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct Entry {
    name: String,
    token: String,
}

/// Why a family request is refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Refusal {
    /// The file cannot be used (the gateway's fault, logged): nobody is let in.
    BadFile(String),
    /// Not a member, not their token, or not this request (said the same
    /// way, so a caller learns nothing of who is enrolled).
    NotAllowed,
    /// Stamped too far from the gateway's clock.
    Stale,
    /// Seen before.
    Replayed,
    /// Too many requests of this member within the freshness window.
    Busy,
    /// The family file gives this member a token that is not 64 hex digits
    /// (the file's fault: answered as [`Refusal::NotAllowed`] is, and logged).
    BadToken(String),
}

/// What the MAC covers, one field a line.
fn signed_text(home: &Id, tag: &Tag, member: &Id, stamp_ns: u64, parameters: &str) -> String {
    format!("homeseek family search v1\n{home}\n{tag}\n{member}\n{stamp_ns}\n{parameters}")
}

/// The bytes of hex digits, two a byte; `None` for anything else (a sign,
/// a space, an odd count).
fn hex_bytes(hex: &str) -> Option<Vec<u8>> {
    if hex.len() % 2 != 0 || !hex.bytes().all(|b| b.is_ascii_hexdigit()) {
        return None;
    }
    (0..hex.len())
        .step_by(2)
        .map(|i| u8::from_str_radix(&hex[i..i + 2], 16).ok())
        .collect()
}

/// A search token's length, bytes (64 hex digits).
pub const TOKEN_BYTES: usize = 32;

fn key_of(token_hex: &str) -> Option<hmac::Key> {
    let bytes = hex_bytes(token_hex)?;
    (bytes.len() == TOKEN_BYTES).then(|| hmac::Key::new(hmac::HMAC_SHA256, &bytes))
}

/// The MAC a member sends: HMAC-SHA256 keyed with their token (hex) over
/// the home, the tag, the member, the stamp and the get's parameters
/// (exactly as sent, e.g. `wait_s=60`), in lower-case hex. `None` when the
/// token is not hex.
pub fn mac(
    token_hex: &str,
    home: &Id,
    tag: &Tag,
    member: &Id,
    stamp_ns: u64,
    parameters: &str,
) -> Option<String> {
    let key = key_of(token_hex)?;
    let tag_bytes = hmac::sign(
        &key,
        signed_text(home, tag, member, stamp_ns, parameters).as_bytes(),
    );
    Some(
        tag_bytes
            .as_ref()
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect(),
    )
}

/// Requests seen within the freshness window, against replays. Kept in
/// memory: for a minute after the gateway restarts, a request it accepted
/// just before could be replayed once more.
#[derive(Debug, Default)]
pub struct Replays {
    by_stamp: BTreeMap<u64, Vec<(String, String)>>,
    seen: HashSet<String>,
    per_member: HashMap<String, usize>,
}

impl Replays {
    /// Forgets what is too old to be accepted anyway.
    fn expire(&mut self, now_ns: u64) {
        let keep_from = now_ns.saturating_sub(FRESH_NS);
        let old: Vec<u64> = self.by_stamp.range(..keep_from).map(|(k, _)| *k).collect();
        for k in old {
            for (member, mac) in self.by_stamp.remove(&k).unwrap_or_default() {
                self.seen.remove(&mac);
                if let Some(n) = self.per_member.get_mut(&member) {
                    *n = n.saturating_sub(1);
                }
            }
        }
    }
}

/// Whether `auth`, asking for `tag` with `parameters`, is a member of
/// `home` in the family file `text` at `now_ns`; an accepted request is
/// remembered in `replays`.
pub fn authorise(
    text: &str,
    home: &Id,
    tag: &Tag,
    parameters: &str,
    auth: &FamilyAuth,
    now_ns: u64,
    replays: &mut Replays,
) -> Result<(), Refusal> {
    let f: FamilyFile = serde_json::from_str(text)
        .map_err(|e| Refusal::BadFile(format!("not a family file: {e}")))?;
    if f.v != FAMILY_FILE_VERSION {
        return Err(Refusal::BadFile(format!(
            "v {} (this build reads {FAMILY_FILE_VERSION})",
            f.v
        )));
    }
    if f.home != home.as_str() {
        return Err(Refusal::BadFile(format!(
            "it is home {}'s, this gateway serves {home}",
            f.home
        )));
    }
    if auth.stamp_ns.abs_diff(now_ns) > FRESH_NS {
        return Err(Refusal::Stale);
    }
    // A stranger's request is checked against a key all the same, so the
    // time taken says nothing of who is enrolled.
    let member = f.members.iter().find(|m| m.name == auth.member.as_str());
    let key = match member {
        Some(m) => match key_of(&m.token) {
            Some(k) => Some(k),
            // Refused as a stranger is; the gateway logs the file's fault.
            None => return Err(Refusal::BadToken(m.name.clone())),
        },
        None => None,
    };
    let stranger = hmac::Key::new(hmac::HMAC_SHA256, &[0u8; TOKEN_BYTES]);
    let Some(sent) = hex_bytes(&auth.mac) else {
        return Err(Refusal::NotAllowed);
    };
    let text = signed_text(home, tag, &auth.member, auth.stamp_ns, parameters);
    let verified = hmac::verify(key.as_ref().unwrap_or(&stranger), text.as_bytes(), &sent).is_ok();
    if !verified || key.is_none() {
        return Err(Refusal::NotAllowed);
    }
    replays.expire(now_ns);
    if replays.seen.contains(&auth.mac) {
        return Err(Refusal::Replayed);
    }
    let member = auth.member.as_str().to_owned();
    let n = replays.per_member.entry(member.clone()).or_default();
    if *n >= MAX_REMEMBERED {
        return Err(Refusal::Busy);
    }
    *n += 1;
    replays.seen.insert(auth.mac.clone());
    replays
        .by_stamp
        .entry(auth.stamp_ns)
        .or_default()
        .push((member, auth.mac.clone()));
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const T: &str = "0123456789abcdef0123456789abcdef0123456789abcdef0123456789abcdef";
    const NOW: u64 = 1_797_000_000_000_000_000;

    fn file() -> String {
        format!(r#"{{"v":1,"home":"h-1","members":[{{"name":"ann","token":"{T}"}}]}}"#)
    }

    fn signed(member: &str, token: &str, tag: &str, params: &str, stamp_ns: u64) -> FamilyAuth {
        let member = Id::new(member).unwrap();
        FamilyAuth {
            mac: mac(
                token,
                &Id::new("h-1").unwrap(),
                &Tag::new(tag).unwrap(),
                &member,
                stamp_ns,
                params,
            )
            .unwrap(),
            member,
            stamp_ns,
        }
    }

    fn check(
        auth: &FamilyAuth,
        tag: &str,
        params: &str,
        replays: &mut Replays,
    ) -> Result<(), Refusal> {
        authorise(
            &file(),
            &Id::new("h-1").unwrap(),
            &Tag::new(tag).unwrap(),
            params,
            auth,
            NOW,
            replays,
        )
    }

    #[test]
    fn only_a_member_with_their_token_is_let_in_once() {
        let mut r = Replays::default();
        let ok = signed("ann", T, "book", "wait_s=60", NOW);
        assert_eq!(check(&ok, "book", "wait_s=60", &mut r), Ok(()));
        assert_eq!(
            check(&ok, "book", "wait_s=60", &mut r),
            Err(Refusal::Replayed)
        );
        let other = T.replace('0', "1");
        assert_eq!(
            check(&signed("ann", &other, "book", "", NOW), "book", "", &mut r),
            Err(Refusal::NotAllowed)
        );
        assert_eq!(
            check(&signed("bob", T, "book", "", NOW), "book", "", &mut r),
            Err(Refusal::NotAllowed)
        );
    }

    #[test]
    fn what_the_cloud_relays_it_cannot_change() {
        let mut r = Replays::default();
        let ok = signed("ann", T, "book", "wait_s=60", NOW + 1);
        // Another tag, other parameters: the MAC no longer matches.
        assert_eq!(
            check(&ok, "keys", "wait_s=60", &mut r),
            Err(Refusal::NotAllowed)
        );
        assert_eq!(
            check(&ok, "book", "wait_s=600;look", &mut r),
            Err(Refusal::NotAllowed)
        );
        let mut moved = ok.clone();
        moved.stamp_ns += 1;
        assert_eq!(
            check(&moved, "book", "wait_s=60", &mut r),
            Err(Refusal::NotAllowed)
        );
        assert_eq!(check(&ok, "book", "wait_s=60", &mut r), Ok(()));
    }

    #[test]
    fn a_token_is_64_hex_digits_and_nothing_else() {
        assert_eq!(hex_bytes("0a+b"), None);
        assert_eq!(hex_bytes("+1"), None);
        assert_eq!(hex_bytes("0A1b"), Some(vec![0x0a, 0x1b]));
        assert!(key_of(&T[..62]).is_none());
        let home = Id::new("h-1").unwrap();
        let short = file().replace(T, &T[..62]);
        let ok = signed("ann", T, "book", "", NOW);
        let got = authorise(
            &short,
            &home,
            &Tag::new("book").unwrap(),
            "",
            &ok,
            NOW,
            &mut Replays::default(),
        );
        assert_eq!(got, Err(Refusal::BadToken("ann".into())));
    }

    #[test]
    fn a_stale_request_is_refused() {
        let mut r = Replays::default();
        let old = signed("ann", T, "book", "", NOW - FRESH_NS - 1);
        assert_eq!(check(&old, "book", "", &mut r), Err(Refusal::Stale));
        let ahead = signed("ann", T, "book", "", NOW + FRESH_NS + 1);
        assert_eq!(check(&ahead, "book", "", &mut r), Err(Refusal::Stale));
    }

    #[test]
    fn a_bad_file_lets_nobody_in() {
        let home = Id::new("h-1").unwrap();
        let ok = signed("ann", T, "book", "", NOW);
        for bad in [
            "junk".to_string(),
            file().replace("\"v\":1", "\"v\":2"),
            file().replace("h-1", "h-2"),
        ] {
            let got = authorise(
                &bad,
                &home,
                &Tag::new("book").unwrap(),
                "",
                &ok,
                NOW,
                &mut Replays::default(),
            );
            assert!(matches!(got, Err(Refusal::BadFile(_))), "{bad}: {got:?}");
        }
    }
}
