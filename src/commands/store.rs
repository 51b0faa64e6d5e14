//! `homeseek store check|salvage`: look at a store file for damage, and
//! rescue its good records into a new store.

use std::path::PathBuf;

use anyhow::{bail, Result};
use clap::{Args, Subcommand};
use homeseek_store::check::{check, salvage};
use homeseek_store::StoreError;

/// The store's maintenance commands.
#[derive(Debug, Subcommand)]
pub enum StoreCmd {
    /// Check a store file for damage without changing it: every record's
    /// checksum and decoding, gaps, SQLite's integrity check (exit 0 when
    /// clean, 1 when damaged).
    Check(CheckArgs),
    /// Write a new store from the good records of a damaged one, in order,
    /// saying what was skipped (the damaged file is only read).
    Salvage(SalvageArgs),
}

#[derive(Debug, Args)]
pub struct CheckArgs {
    /// The store's SQLite file.
    #[arg(long, value_name = "FILE")]
    db: PathBuf,
}

#[derive(Debug, Args)]
pub struct SalvageArgs {
    /// The damaged store's SQLite file.
    #[arg(long, value_name = "FILE")]
    db: PathBuf,
    /// The new store to write (must not exist).
    #[arg(long, value_name = "NEW")]
    out: PathBuf,
}

/// A store too damaged to read any record from.
fn unreadable(e: StoreError) -> anyhow::Error {
    match e {
        StoreError::Damaged { path, problem } => anyhow::anyhow!(
            "store {} cannot be read at all ({problem}); restore it from a backup, or move it away and start the gateway on a new store",
            path.display()
        ),
        other => other.into(),
    }
}

pub fn run(cmd: &StoreCmd) -> Result<()> {
    match cmd {
        StoreCmd::Check(a) => {
            let r = check(&a.db).map_err(unreadable)?;
            let db = a.db.display();
            println!(
                "store {db}: schema {}, {} good log records ({} sightings, {} feedback, {} tag edits, {} cloud answers), {} good outbox entries",
                r.schema, r.good_records, r.sightings, r.feedback, r.tag_edits, r.cloud_answers, r.good_outbox
            );
            for n in &r.notes {
                println!("note: {n}");
            }
            if r.clean() {
                println!("clean: no damage found");
                return Ok(());
            }
            println!("damaged: {} problem(s)", r.problems.len());
            for p in &r.problems {
                println!("  {p}");
            }
            bail!(
                "store {db} is damaged ({} problem(s), listed above); run `homeseek store salvage --db {db} --out NEW` and start the gateway on NEW",
                r.problems.len()
            )
        }
        StoreCmd::Salvage(a) => {
            let r = salvage(&a.db, &a.out).map_err(unreadable)?;
            println!(
                "salvaged store {} into {}: {} log records and {} outbox entries written",
                a.db.display(),
                r.out.display(),
                r.records,
                r.outbox
            );
            if r.skipped.is_empty() {
                println!("nothing skipped");
            } else {
                println!("skipped {}:", r.skipped.len());
                for p in &r.skipped {
                    println!("  {p}");
                }
            }
            println!(
                "start the gateway with --db {} (keep {} until you are satisfied)",
                r.out.display(),
                a.db.display()
            );
            Ok(())
        }
    }
}
