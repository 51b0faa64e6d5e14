//! `homeseek record` and `homeseek replay`.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::Args;
use homeseek_keyexprs::keys::{tool_role, NodeAliveKey, NodesAll, EVERYTHING};
use homeseek_keyexprs::{Id, SystemClock};
use homeseek_recorder::{read_recording, Recorder, ReplayOptions};
use homeseek_zenoh::wait_alive;
use indicatif::{ProgressBar, ProgressStyle};
use zenoh::key_expr::KeyExpr;

use crate::common::{wait_for_signal, Common};

/// `homeseek record`
#[derive(Debug, Args)]
pub struct RecordArgs {
    /// The MCAP file to write.
    #[arg(long, value_name = "FILE.mcap")]
    pub out: PathBuf,
    /// Key expressions to record (default: `homeseek/**`, every home).
    pub key_exprs: Vec<String>,
    /// Stop by itself after this many seconds.
    #[arg(long)]
    pub duration_s: Option<f64>,
}

/// `homeseek record`
pub async fn record(common: &Common, a: &RecordArgs) -> Result<()> {
    let home = common.home()?;
    let keys = if a.key_exprs.is_empty() {
        vec![EVERYTHING.to_owned()]
    } else {
        a.key_exprs.clone()
    };
    for k in &keys {
        KeyExpr::try_from(k.as_str()).map_err(|e| anyhow::anyhow!("key expression `{k}`: {e}"))?;
    }
    let duration = match a.duration_s {
        Some(d) => Some(
            Duration::try_from_secs_f64(d)
                .ok()
                .filter(|d| !d.is_zero() && *d <= Duration::from_secs(366 * 86400))
                .ok_or_else(|| {
                    anyhow::anyhow!(
                        "--duration-s {d}: give a positive number of seconds, at most a year"
                    )
                })?,
        ),
        None => None,
    };
    // Listen for the signals before anything that a signal must finish cleanly.
    let signal = wait_for_signal();
    tokio::pin!(signal);
    let session = common.open_serving(false).await?;
    let recorder = Recorder::start(
        &session,
        &keys,
        &a.out,
        home.as_str(),
        Arc::new(SystemClock),
    )?;
    let name = Id::new(&format!("record-{}", std::process::id()))?;
    let _token = homeseek_zenoh::declare_alive(
        &session,
        &NodeAliveKey::new(home, tool_role(), name).to_string(),
    )
    .await?;
    tracing::info!(file = %a.out.display(), keys = ?keys, "recording; Ctrl-C or SIGTERM to finish");
    let bar = ProgressBar::new_spinner();
    bar.set_style(ProgressStyle::with_template("{spinner} {elapsed} {msg}")?);
    let deadline = duration.map(|d| Instant::now() + d);
    loop {
        let (n, bytes) = recorder.progress();
        bar.set_message(format!("{n} messages, {bytes} bytes → {}", a.out.display()));
        bar.tick();
        if deadline.is_some_and(|d| Instant::now() >= d) {
            break;
        }
        tokio::select! {
            _ = &mut signal => break,
            _ = tokio::time::sleep(Duration::from_millis(200)) => {}
        }
    }
    let (n, bytes) = tokio::task::spawn_blocking(move || recorder.finish()).await??;
    bar.finish_and_clear();
    eprintln!(
        "recorded {n} messages ({bytes} bytes) to {}",
        a.out.display()
    );
    session.close().await.ok();
    Ok(())
}

/// `homeseek replay`
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The MCAP recording.
    pub file: PathBuf,
    /// Timing scale: 2 plays twice as fast; 0 as fast as possible.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Start again at the end, until Ctrl-C.
    #[arg(long = "loop")]
    pub repeat: bool,
    /// Wait up to this long for a homeseek node to be listening before publishing.
    #[arg(long, default_value_t = 10.0)]
    pub wait_s: f64,
    /// Publish even when no homeseek node is there to receive it.
    #[arg(long)]
    pub force: bool,
}

/// `homeseek replay`
pub async fn replay(common: &Common, a: &ReplayArgs) -> Result<()> {
    let home = common.home()?;
    if !(a.speed.is_finite() && a.speed >= 0.0) {
        bail!(
            "--speed {}: give 0 (as fast as possible) or a positive factor",
            a.speed
        );
    }
    if !(a.wait_s.is_finite() && a.wait_s >= 0.0) {
        bail!("--wait-s {}: give a number of seconds", a.wait_s);
    }
    let file = a.file.clone();
    let messages = tokio::task::spawn_blocking(move || read_recording(&file))
        .await?
        .with_context(|| format!("reading {}", a.file.display()))?;
    let session = if a.force {
        common.open_serving(false).await?
    } else {
        common.open().await?
    };
    let nodes = NodesAll::new(home.clone()).to_string();
    if !wait_alive(&session, &nodes, Duration::from_secs_f64(a.wait_s)).await? {
        if !a.force {
            session.close().await.ok();
            return Err(crate::common::Exit::unreachable(format!(
                "no homeseek node answered {} within {} s: nothing would receive the replay (give --force to publish anyway)",
                common.where_(),
                a.wait_s
            ))
            .into());
        }
        tracing::warn!(
            "no homeseek node answered within {} s; publishing anyway (--force)",
            a.wait_s
        );
    }
    let total = messages.len() as u64;
    let bar = ProgressBar::new(total);
    bar.set_style(ProgressStyle::with_template(
        "{bar:40} {pos}/{len} messages {elapsed}",
    )?);
    let stop = Arc::new(AtomicBool::new(false));
    let (s2, b2, stop2) = (session.clone(), bar.clone(), Arc::clone(&stop));
    let opts = ReplayOptions {
        speed: a.speed,
        repeat: a.repeat,
    };
    let mut task = tokio::task::spawn_blocking(move || {
        homeseek_recorder::replay(&s2, &messages, opts, &stop2, |n| {
            b2.set_position(if total > 0 { n % (total + 1) } else { n })
        })
    });
    let published = tokio::select! {
        r = &mut task => r??,
        _ = wait_for_signal() => {
            stop.store(true, Ordering::Relaxed);
            task.await??
        }
    };
    bar.finish_and_clear();
    // A get travels behind the puts on the same link: once the gateway has
    // answered, it has received everything replayed.
    let stats = homeseek_gateway::stats_key(&home);
    let _ = homeseek_zenoh::query_raw(&session, &stats, None, common.timeout()?).await;
    eprintln!("replayed {published} messages from {}", a.file.display());
    session.close().await.ok();
    Ok(())
}
