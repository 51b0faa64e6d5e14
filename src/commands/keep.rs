//! A store an installer can keep: `homeseek forget|rename|merge` edit its
//! tags through the running gateway; `homeseek backup|restore` copy its file.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;
use homeseek_keyexprs::keys::StoreTagsKey;
use homeseek_keyexprs::{DecodeCtx, Message, Tag, TagEdit, TagEditOp, TagEdited};
use homeseek_store::backup::{backup, restore, Copied};
use homeseek_zenoh::{query_one, QueryError};

use crate::common::{now_ns, Common, Exit};

/// `homeseek forget`, `rename` and `merge`: the tag, and what it becomes.
#[derive(Debug, Args)]
pub struct TagArgs {
    /// The tag as the store keeps it (`homeseek get '*'` lists them).
    pub tag: String,
    /// The tag it becomes (rename, merge).
    #[arg(required = false)]
    pub into: Option<String>,
}

/// `homeseek backup` and `restore`: the store's file, and the copy.
#[derive(Debug, Args)]
pub struct CopyArgs {
    /// The store's SQLite file (the gateway's `--db`).
    #[arg(long, value_name = "FILE")]
    pub db: PathBuf,
    /// The backup: written by `backup` (must not exist), read by `restore`.
    pub copy: PathBuf,
}

fn tag(what: &str, typed: &str) -> Result<Tag> {
    Tag::new(typed).with_context(|| format!("{what} `{typed}`"))
}

/// Sends one tag edit to the gateway and says what it did.
pub async fn edit(common: &Common, op: TagEditOp, a: &TagArgs) -> Result<()> {
    let edit = TagEdit {
        op,
        tag: tag("tag", &a.tag)?,
        into: a.into.as_deref().map(|t| tag("into", t)).transpose()?,
    };
    // The wire's own checks (`into` with rename and merge only), said here.
    TagEdit::decode(&edit.encode(), &DecodeCtx::trusting()).with_context(|| op.as_str())?;
    let session = common.open().await?;
    let key = StoreTagsKey::new(common.home()?).to_string();
    let done = query_one::<TagEdited>(&session, &key, Some(edit.encode()), common.timeout()?).await;
    session.close().await.ok();
    let done = match done {
        Ok(d) => d,
        Err(QueryError::NoReply(_)) => return Err(common.no_gateway().into()),
        Err(QueryError::Remote(e)) if e.error == "unknown_tag" => {
            return Err(Exit::not_found(e.reason).into())
        }
        Err(e) => return Err(e.into()),
    };
    let n = homeseek_words::counted(done.events, "event");
    match (op, &done.edit.into) {
        (TagEditOp::Forget, _) => {
            println!("forgot {} ({n} no longer answer for it)", done.edit.tag)
        }
        (_, Some(into)) => println!(
            "{} is now {into}: {n} moved, and later sightings named {} are stored as {into}",
            done.edit.tag, done.edit.tag
        ),
        (_, None) => {}
    }
    Ok(())
}

fn said(verb: &str, c: &Copied) {
    let r = &c.report;
    println!(
        "{verb} {} ({} bytes): {} sightings, {} feedback, {} tag edits, {} cloud answers, checked clean",
        c.path.display(),
        c.bytes,
        r.sightings,
        r.feedback,
        r.tag_edits,
        r.cloud_answers
    );
    if let Some(k) = &c.kept {
        println!("the store it replaced is kept as {}", k.display());
    }
}

/// `homeseek backup`: a consistent copy while the gateway runs.
pub fn run_backup(a: &CopyArgs) -> Result<()> {
    said("backed up to", &backup(&a.db, &a.copy)?);
    Ok(())
}

/// `homeseek restore`: the copy in place of the store (gateway stopped).
pub fn run_restore(a: &CopyArgs) -> Result<()> {
    // "2026-12-20 15:01:02 UTC" -> "20261220T150102Z"
    let stamp = homeseek_words::utc(now_ns()).replace(['-', ':'], "");
    let stamp = stamp.replace(" UTC", "Z").replace(' ', "T");
    let done = restore(&a.copy, &a.db, &stamp).map_err(|e| match e {
        homeseek_store::StoreError::Locked { .. } => {
            anyhow::anyhow!("{e}; stop the gateway that holds it, restore, then start it again")
        }
        e => e.into(),
    })?;
    said("restored", &done);
    Ok(())
}
