//! `homeseek things`: what this home knows and can search for, by the
//! names people use: the vocabulary's things, and the tags its store holds.

use anyhow::Result;
use homeseek_zenoh::client::stored_tags;

use homeseek_words::vocabulary::Vocabulary;

use crate::common::Common;

/// Runs `homeseek things`.
pub async fn run(common: &Common) -> Result<()> {
    let vocabulary = Vocabulary::load()?;
    let stored: Vec<String> = match common.open().await {
        Ok(session) => {
            let tags = stored_tags(&session, &common.home()?, common.timeout()?).await?;
            session.close().await.ok();
            tags.iter().map(|t| t.to_string()).collect()
        }
        Err(e) => {
            eprintln!("homeseek: {e:#}; listing the vocabulary only");
            Vec::new()
        }
    };
    print!("{}", vocabulary.table(&stored));
    Ok(())
}
