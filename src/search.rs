//! `homeseek search <tag>`: the tier manager from the command line. The
//! store first; when it has no answer, or a stale one, active search by the
//! live agent of best expected utility per cost, with progress shown; the
//! result printed with its evidence and published on `notify`.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::Args;
use homeseek_keyexprs::agents::{Notice, StrategyName};
use homeseek_keyexprs::keys::ImageKey;
use homeseek_keyexprs::Tag;
use homeseek_manager::{find, BestUtilityPerCost, Progress, TierConfig};
use homeseek_zenoh::query_raw;
use indicatif::{ProgressBar, ProgressStyle};
use zenoh::Session;

use crate::common::Common;

/// `homeseek search`
#[derive(Debug, Clone, Args)]
pub struct SearchArgs {
    /// The object's tag (e.g. `book`).
    pub tag: String,
    /// Its object class, for the map's placement prior (the tag by default).
    #[arg(long)]
    pub class: Option<String>,
    /// A store answer older than this many seconds is stale and escalates.
    #[arg(long, default_value_t = 86_400.0)]
    pub stale_s: f64,
    /// Longest active search, in the agent's seconds.
    #[arg(long, default_value_t = 1_800.0)]
    pub limit_s: f64,
    /// Longest wait, in real seconds, for the search to end.
    #[arg(long, default_value_t = 600.0)]
    pub wait_s: f64,
    /// Planner: s1 (information gain) or s2 (with travel cost).
    #[arg(long, default_value = "s2")]
    pub strategy: String,
    /// Save the evidence JPEG (the frame with the bounding box) here.
    #[arg(long, value_name = "FILE.jpg")]
    pub save_image: Option<PathBuf>,
    /// Print the notice as JSON (the wire fields).
    #[arg(long)]
    pub json: bool,
}

/// The tier configuration the flags give.
pub fn config(common: &Common, a: &SearchArgs) -> Result<TierConfig> {
    let mut cfg = TierConfig::new(common.home()?);
    if !(a.stale_s.is_finite() && a.stale_s >= 0.0) {
        bail!("--stale-s {}: give seconds, 0 or more", a.stale_s);
    }
    if !(a.limit_s.is_finite() && a.limit_s > 0.0 && a.limit_s <= 86_400.0) {
        bail!(
            "--limit-s {}: give more than 0 and at most 86400 s",
            a.limit_s
        );
    }
    if !(a.wait_s.is_finite() && a.wait_s > 0.0 && a.wait_s <= 86_400.0) {
        bail!(
            "--wait-s {}: give more than 0 and at most 86400 s",
            a.wait_s
        );
    }
    cfg.stale_after_s = a.stale_s;
    cfg.limit_s = a.limit_s;
    cfg.wait = Duration::from_secs_f64(a.wait_s);
    cfg.query_timeout = common.timeout()?;
    cfg.strategy = match a.strategy.as_str() {
        "s1" => StrategyName::S1,
        "s2" => StrategyName::S2,
        other => bail!("--strategy `{other}`: give s1 or s2"),
    };
    Ok(cfg)
}

/// Runs one search on `session`, showing progress; returns the notice.
pub async fn search_on(
    session: &Session,
    cfg: &TierConfig,
    tag: &Tag,
    class: Option<&Tag>,
    quiet: bool,
) -> Result<Notice> {
    let bar = if quiet {
        ProgressBar::hidden()
    } else {
        ProgressBar::new_spinner()
    };
    bar.set_style(ProgressStyle::with_template("{spinner} {msg}")?);
    bar.enable_steady_tick(Duration::from_millis(200));
    let started = Instant::now();
    let mut on = |p: Progress| {
        let msg = match p {
            Progress::Store(_) => "tier 1: the store answered".to_string(),
            Progress::Escalating(why) => format!("tier 1: {why}; escalating to tier 2"),
            Progress::Offers(offers) => format!(
                "tier 2: offers from {}",
                offers
                    .iter()
                    .map(|o| format!(
                        "{} ({:.0} % visible, {:.4}/s)",
                        o.agent,
                        o.visible_mass * 100.0,
                        o.utility_per_s
                    ))
                    .collect::<Vec<_>>()
                    .join(", ")
            ),
            Progress::Started(a) => format!("tier 2: {} is searching", a.agent),
            Progress::Step(s) => format!(
                "tier 2: {}  residual {:.3}  {:.0} s searched ({:.0} s real)  {}",
                s.agent,
                s.residual,
                s.elapsed_s,
                started.elapsed().as_secs_f64(),
                s.detail
            ),
        };
        if quiet {
            tracing::info!("{msg}");
        } else {
            bar.set_message(msg);
        }
    };
    let notice = find(session, cfg, tag, class, &BestUtilityPerCost, &mut on).await?;
    bar.finish_and_clear();
    Ok(notice)
}

/// Prints a notice and where its evidence is.
pub fn print_notice(n: &Notice, home: &str) {
    println!("{}", n.text);
    if let Some([x, y, z]) = n.position_m {
        println!("  position: ({x:.2}, {y:.2}, {z:.2}) m");
    }
    let tier = if n.tier == 1 {
        "store"
    } else {
        "active search"
    };
    println!("  tier {} ({tier}), by {}", n.tier, n.by);
    if let Some(s) = &n.sighting {
        println!(
            "  evidence: homeseek/{home}/edge/{}/image/{} (and roo/{})",
            s.node, s.local_id, s.local_id
        );
    }
    if let Some(r) = n.residual {
        println!("  probability it is somewhere not yet searched: {r:.3}");
    }
}

/// `homeseek search`
pub async fn run(common: &Common, a: &SearchArgs) -> Result<()> {
    let cfg = config(common, a)?;
    let tag = Tag::new(&a.tag).with_context(|| format!("tag `{}`", a.tag))?;
    let class = a
        .class
        .as_deref()
        .map(Tag::new)
        .transpose()
        .with_context(|| "--class")?;
    let session = common.open().await?;
    let notice = search_on(&session, &cfg, &tag, class.as_ref(), a.json).await?;
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&crate::common::cbor_to_json(
                &homeseek_keyexprs::Message::encode(&notice)
            )?)?
        );
    } else {
        print_notice(&notice, cfg.home.as_str());
    }
    if let (Some(path), Some(s)) = (&a.save_image, &notice.sighting) {
        let key = ImageKey::new(cfg.home.clone(), s.node.clone(), s.local_id).to_string();
        let replies = query_raw(&session, &key, None, cfg.query_timeout).await?;
        match replies.into_iter().next() {
            Some(Ok((_, jpeg))) => {
                std::fs::write(path, jpeg)
                    .with_context(|| format!("writing {}", path.display()))?;
                println!("  saved the evidence to {}", path.display());
            }
            Some(Err(e)) => eprintln!("homeseek: no evidence image: {e}"),
            None => eprintln!("homeseek: no evidence image: nobody answered {key}"),
        }
    }
    session.close().await.ok();
    if !notice.found {
        std::process::exit(3);
    }
    Ok(())
}
