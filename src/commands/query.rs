//! `homeseek get` and `homeseek find`: the user's side of the store.

use std::io::BufRead;
use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use clap::Args;
use homeseek_keyexprs::keys::{ImageKey, ObjectHistoryKey, ObjectKey, ObjectsAll, RooKey};
use homeseek_keyexprs::{History, Location, Message, Verdict};
use homeseek_zenoh::client::{fetch_first, first_known, give_feedback};
use homeseek_zenoh::{query_one, query_raw, QueryError};

use homeseek_words::{describe_location, parse_time};

use homeseek_words::json::cbor_to_json;

use crate::common::{now_ns, Common};

/// `homeseek get`
#[derive(Debug, Args)]
pub struct GetArgs {
    /// The object's tag (e.g. `book`), or `*` for every known tag.
    pub tag: String,
    /// Past sightings, newest first, instead of the latest.
    #[arg(long)]
    pub history: bool,
    /// Print the replies as JSON (the wire fields).
    #[arg(long)]
    pub json: bool,
    /// Only sightings at or after this time (UNIX ns, or an age: 30m, 2h, 3d).
    #[arg(long)]
    pub after: Option<String>,
    /// Only sightings before this time (UNIX ns, or an age).
    #[arg(long)]
    pub before: Option<String>,
    /// With --history: at most this many (1–1000).
    #[arg(long)]
    pub limit: Option<u32>,
    /// With --history: include sightings marked invalid.
    #[arg(long)]
    pub include_invalid: bool,
}

/// `homeseek get`
pub async fn get(common: &Common, a: &GetArgs) -> Result<()> {
    let home = common.home()?;
    let now = now_ns();
    let mut params: Vec<(&str, String)> = Vec::new();
    if let Some(t) = &a.after {
        params.push(("after", parse_time("--after", t, now)?.to_string()));
    }
    if let Some(t) = &a.before {
        params.push(("before", parse_time("--before", t, now)?.to_string()));
    }
    if !a.history && (a.limit.is_some() || a.include_invalid) {
        bail!("--limit and --include-invalid go with --history");
    }
    if let Some(l) = a.limit {
        params.push(("limit", l.to_string()));
    }
    if a.include_invalid {
        params.push(("include_invalid", "true".into()));
    }
    let all = a.tag == "*";
    if all && a.history {
        bail!("--history needs one tag, not `*`");
    }
    let vocabulary = homeseek_words::vocabulary::Vocabulary::load()?;
    let session = common.open().await?;
    let key = match all {
        true => ObjectsAll::new(home.clone()).to_string(),
        false => {
            // The thing's tag, or the first older name of it the store knows.
            let (thing, tags) = vocabulary.tags_for(&a.tag)?;
            let tag = first_known(&session, &home, &tags, common.timeout()?).await;
            let tag = tag.unwrap_or(thing.tag);
            match a.history {
                true => ObjectHistoryKey::new(home.clone(), tag).to_string(),
                false => ObjectKey::new(home.clone(), tag).to_string(),
            }
        }
    };
    let sel = homeseek_keyexprs::params::selector(&key, &params);
    let replies = query_raw(&session, &sel, None, common.timeout()?).await?;
    session.close().await.ok();
    if replies.is_empty() {
        return Err(common.no_gateway().into());
    }
    let mut failed = None;
    let mut missing = false;
    let mut json_out = Vec::new();
    for r in replies {
        match r {
            Ok((_, bytes)) if a.json => json_out.push(cbor_to_json(&bytes)?),
            Ok((key, bytes)) => {
                let ctx = homeseek_keyexprs::DecodeCtx::trusting();
                if a.history {
                    let h = History::decode_reply(&bytes, &ctx)
                        .map_err(|error| QueryError::BadReply { key, error })?
                        .msg;
                    println!(
                        "{} sighting(s) of {}{}",
                        h.events.len(),
                        h.tag,
                        if h.more { " (more with --limit)" } else { "" }
                    );
                    for loc in &h.events {
                        println!("{}", describe_location(loc, now));
                    }
                } else {
                    let loc = Location::decode_reply(&bytes, &ctx)
                        .map_err(|error| QueryError::BadReply { key, error })?
                        .msg;
                    println!("{}", describe_location(&loc, now));
                }
            }
            Err(QueryError::Remote(e)) => {
                missing |= e.is_miss();
                if a.json {
                    json_out.push(
                        serde_json::json!({"error": e.error, "param": e.param, "reason": e.reason}),
                    );
                }
                failed = Some(e.to_string());
            }
            Err(e) => failed = Some(e.to_string()),
        }
    }
    if a.json {
        let out = if all || json_out.len() != 1 {
            serde_json::Value::Array(json_out)
        } else {
            json_out.remove(0)
        };
        println!("{}", serde_json::to_string_pretty(&out)?);
    }
    // A suggestion only when it is another word than the one asked
    // (regression: `get book` of an empty store said "did you mean book?").
    let slip = vocabulary
        .nearest(&a.tag)
        .filter(|n| !n.eq_ignore_ascii_case(a.tag.trim()))
        .map(|n| format!("; did you mean {n}?"))
        .unwrap_or_default();
    match failed {
        Some(e) if missing => {
            Err(crate::common::Exit::not_found(format!("{}: {e}{slip}", a.tag)).into())
        }
        Some(e) => bail!("{}: {e}", a.tag),
        None => Ok(()),
    }
}

/// `homeseek find`
#[derive(Debug, Args)]
pub struct FindArgs {
    /// The object's tag.
    pub tag: String,
    /// Scripted answers, one letter per candidate: y (valid), n (invalid), q (quit).
    /// Without it, answers are read from standard input, one per line.
    #[arg(long)]
    pub answers: Option<String>,
    /// Where to save the crops and images fetched from the nodes.
    #[arg(long, default_value = ".")]
    pub out_dir: PathBuf,
}

enum Answer {
    Yes,
    No,
    Quit,
}

struct Answers {
    scripted: Option<std::vec::IntoIter<char>>,
}

impl Answers {
    fn next(&mut self) -> Result<Answer> {
        loop {
            let c = match &mut self.scripted {
                Some(it) => it.next().unwrap_or('q'),
                None => {
                    let mut line = String::new();
                    if std::io::stdin().lock().read_line(&mut line)? == 0 {
                        'q'
                    } else {
                        line.trim().chars().next().unwrap_or(' ')
                    }
                }
            };
            match c.to_ascii_lowercase() {
                'y' => return Ok(Answer::Yes),
                'n' => return Ok(Answer::No),
                'q' => return Ok(Answer::Quit),
                _ => eprintln!("answer y (yes, that's it), n (no) or q (quit)"),
            }
        }
    }
}

fn save(dir: &std::path::Path, name: &str, bytes: &[u8]) -> Result<PathBuf> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let p = dir.join(name);
    std::fs::write(&p, bytes).with_context(|| format!("writing {}", p.display()))?;
    Ok(p)
}

/// `homeseek find`: section 4.4.2's interactive retrieval.
pub async fn find(common: &Common, a: &FindArgs) -> Result<()> {
    let home = common.home()?;
    let (thing, tags) = homeseek_words::vocabulary::Vocabulary::load()?.tags_for(&a.tag)?;
    let timeout = common.timeout()?;
    let session = common.open().await?;
    // The thing's tag, or the first older name of it the store knows.
    let tag = first_known(&session, &home, &tags, timeout)
        .await
        .unwrap_or(thing.tag.clone());
    let mut answers = Answers {
        scripted: a.answers.as_ref().map(|s| {
            s.chars()
                .filter(|c| !c.is_whitespace())
                .collect::<Vec<_>>()
                .into_iter()
        }),
    };
    let key = ObjectKey::new(home.clone(), tag.clone()).to_string();
    let result = loop {
        let now = now_ns();
        let loc = match query_one::<Location>(&session, &key, None, timeout).await {
            Ok(l) => l,
            Err(QueryError::Remote(e)) if e.is_miss() => {
                break Err(crate::common::Exit::not_found(format!(
                    "no (more) candidates for {tag}: {}",
                    e.reason
                ))
                .into())
            }
            Err(QueryError::Remote(e)) => break Err(anyhow::anyhow!("{tag}: {}", e.reason)),
            Err(QueryError::NoReply(_)) => break Err(common.no_gateway().into()),
            Err(e) => break Err(e.into()),
        };
        println!("Candidate: {}", describe_location(&loc, now));
        let crop_keys: Vec<String> = loc
            .sightings
            .iter()
            .map(|s| RooKey::new(home.clone(), s.node.clone(), s.local_id).to_string())
            .collect();
        match fetch_first(&session, &crop_keys, timeout).await {
            Some((k, bytes)) => {
                let name = format!("{tag}-event{}-crop.jpg", loc.event_id);
                let p = save(&a.out_dir, &name, &bytes)?;
                println!("    crop from {k} saved to {}", p.display());
            }
            None => println!("    (no node serves a crop of this sighting)"),
        }
        println!("{} [y]es / [n]o / [q]uit", thing.is_this_yours());
        match answers.next()? {
            Answer::Yes => {
                let ack =
                    give_feedback(&session, &home, &loc, Verdict::Valid, now_ns(), timeout).await?;
                println!("Confirmed (event {}).", ack.event_id);
                let image_keys: Vec<String> = loc
                    .sightings
                    .iter()
                    .map(|s| ImageKey::new(home.clone(), s.node.clone(), s.local_id).to_string())
                    .collect();
                match fetch_first(&session, &image_keys, timeout).await {
                    Some((k, bytes)) => {
                        let p = save(
                            &a.out_dir,
                            &format!("{tag}-event{}-scene.jpg", loc.event_id),
                            &bytes,
                        )?;
                        println!("    full image from {k} saved to {}", p.display());
                    }
                    None => println!("    (no node serves the full image)"),
                }
                break Ok(());
            }
            Answer::No => {
                let ack = give_feedback(&session, &home, &loc, Verdict::Invalid, now_ns(), timeout)
                    .await?;
                println!(
                    "Marked event {} invalid for {tag}; looking at the next older sighting.",
                    ack.event_id
                );
            }
            Answer::Quit => break Ok(()),
        }
    };
    session.close().await.ok();
    result
}
