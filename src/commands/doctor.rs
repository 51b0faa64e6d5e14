//! `homeseek doctor`: checks the home end to end and says what to fix.

use std::path::PathBuf;

use anyhow::Result;
use clap::Args;
use homeseek_doctor::{gather, judge, Level};

use crate::common::{now_ns, Common};

/// `homeseek doctor`
#[derive(Debug, Args)]
pub struct DoctorArgs {
    /// A zenoh configuration (a router's, the gateway's) whose TLS
    /// certificates to check for expiry; repeatable. `--config` is checked too.
    #[arg(long = "tls-config", value_name = "FILE.json5")]
    pub tls_configs: Vec<PathBuf>,
}

/// Runs `homeseek doctor`: exit 0 when nothing fails (warnings allowed).
pub async fn run(common: &Common, a: &DoctorArgs) -> Result<()> {
    let home = common.home()?;
    let mut configs = a.tls_configs.clone();
    configs.extend(common.config.clone());
    let session = common.open().await?;
    let seen = gather(&session, &home, common.timeout()?, &configs).await?;
    session.close().await.ok();
    let findings = judge(&seen, now_ns());
    for f in &findings {
        println!("{f}");
    }
    let failed = findings.iter().filter(|f| f.level == Level::Fail).count();
    let warned = findings.iter().filter(|f| f.level == Level::Warn).count();
    println!(
        "{failed} to fix, {warned} to look at, {} fine",
        findings.len() - failed - warned
    );
    match failed {
        0 => Ok(()),
        n => anyhow::bail!("{n} finding(s) to fix, listed above"),
    }
}
