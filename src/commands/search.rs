//! `homeseek search <tag>`: the tier manager from the command line. The
//! store first; when it has no answer, or a stale one, active search by the
//! live agent of best expected utility per cost, with progress shown; the
//! result printed with its evidence and published on `notify`.
//!
//! The command owns its search: it holds the liveliness token
//! `search/<search_id>/owner` the agents watch, so Ctrl-C, SIGTERM, its
//! `--wait-s` running out, or the process vanishing stops every agent of it.
//! `homeseek search --cancel <search_id|tag>` stops a search from elsewhere.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::Args;
use homeseek_keyexprs::agents::{Notice, Outcome, StrategyName};
use homeseek_keyexprs::keys::{ImageKey, SearchOwnerKey};
use homeseek_keyexprs::Tag;
use homeseek_manager::{
    cancel, find, new_search_id, BestUtilityPerCost, CancelTarget, Progress, TierConfig,
    CANCEL_CONFIRM,
};
use homeseek_zenoh::query_raw;
use indicatif::{ProgressBar, ProgressStyle};
use zenoh::Session;

use homeseek_words::describe_notice;

use crate::common::{wait_for_signal, Common, Exit};

/// `homeseek search`
#[derive(Debug, Clone, Args)]
#[command(
    after_help = "Exit codes: 0 found, 3 not found (or stopped before it was), \
2 nothing reachable (no gateway, no agent), 1 any other error, 130 stopped by Ctrl-C.\n\
With --cancel: 0 a search was stopped, 3 none matched, 2 no agent answered."
)]
pub struct SearchArgs {
    /// The object's tag (e.g. `book`).
    #[arg(required_unless_present = "cancel")]
    pub tag: Option<String>,
    /// Stop a running search (by the id `homeseek search` printed, or every
    /// search for a tag) and say which agents stopped.
    #[arg(long, value_name = "SEARCH_ID|TAG", conflicts_with = "tag")]
    pub cancel: Option<String>,
    /// Its object class, for the map's placement prior (the tag by default).
    #[arg(long)]
    pub class: Option<String>,
    /// A store answer older than this many seconds is stale and escalates.
    #[arg(long, default_value_t = 86_400.0)]
    pub stale_s: f64,
    /// Look again now with the agents, however recent the store's answer.
    #[arg(long)]
    pub look: bool,
    /// Longest active search, in the agent's seconds.
    #[arg(long, default_value_t = 1_800.0)]
    pub limit_s: f64,
    /// Longest wait, in real seconds, for the search to end; then every agent
    /// of it is stopped.
    #[arg(long, default_value_t = 600.0)]
    pub wait_s: f64,
    /// Planner: s1 (information gain) or s2 (with travel cost).
    #[arg(long, default_value = "s2")]
    pub strategy: String,
    /// Agents plan without the teammates' limits they learned in past
    /// searches (chapter 6's S2 rather than S3); they still learn from it.
    #[arg(long)]
    pub no_limits: bool,
    /// Save the evidence JPEG (the frame with the bounding box) here.
    #[arg(long, value_name = "FILE.jpg")]
    pub save_image: Option<PathBuf>,
    /// Print the notice as JSON (the wire fields).
    #[arg(long)]
    pub json: bool,
    /// Ask from outside the home, as this enrolled family member (through
    /// the cloud router, with the member's client.json5 as --config): the
    /// request is signed with the search token in --token-file.
    #[arg(long, value_name = "MEMBER", requires = "token_file", conflicts_with_all = ["cancel", "save_image", "no_limits", "strategy", "limit_s"])]
    pub as_member: Option<String>,
    /// The family member's search token (the `token` file of their bundle).
    #[arg(long, value_name = "FILE", requires = "as_member")]
    pub token_file: Option<PathBuf>,
}

/// `homeseek search TAG --as-member M --token-file F`: a family member's
/// search from outside the home, a signed get on `family/search/<tag>`
/// (WIRE.md), answered with the Notice once the search ends.
async fn family_search(common: &Common, a: &SearchArgs, member: &str) -> Result<()> {
    let cfg = config(common, a)?;
    let member =
        homeseek_keyexprs::Id::new(member).with_context(|| format!("--as-member `{member}`"))?;
    let path = a.token_file.as_ref().expect("clap requires --token-file");
    let token = std::fs::read_to_string(path)
        .with_context(|| format!("--token-file {}", path.display()))?;
    let token = token.trim();
    let tag_text = a.tag.as_deref().unwrap_or_default();
    let (thing, _) = homeseek_words::vocabulary::Vocabulary::load()?.tags_for(tag_text)?;
    let mut params = vec![
        format!("wait_s={}", a.wait_s),
        format!("stale_s={}", a.stale_s),
    ];
    if a.look {
        params.push("look=true".into());
    }
    if let Some(c) = &a.class {
        params.push(format!("class={}", Tag::new(c).with_context(|| "--class")?));
    }
    let parameters = params.join(";");
    let session = common.open().await?;
    let stamp_ns = homeseek_zenoh::hlc_now_ns(&session);
    let Some(mac) =
        homeseek_manager::family::mac(token, &cfg.home, &thing.tag, &member, stamp_ns, &parameters)
    else {
        bail!(
            "--token-file {}: not a search token (64 hex digits)",
            path.display()
        );
    };
    let auth = homeseek_keyexprs::agents::FamilyAuth {
        member,
        stamp_ns,
        mac,
    };
    let key = homeseek_keyexprs::keys::FamilySearchKey::new(cfg.home.clone(), thing.tag.clone());
    let selector = format!("{key}?{parameters}");
    let wait = Duration::from_secs_f64(a.wait_s + 30.0);
    let notice = tokio::select! {
        r = homeseek_zenoh::query_one::<homeseek_keyexprs::agents::Notice>(&session, &selector, Some(homeseek_keyexprs::Message::encode(&auth)), wait) => r,
        sig = wait_for_signal() => {
            session.close().await.ok();
            return Err(Exit::interrupted(format!("{sig}: stopped waiting; the search ends by its wait of {} s", a.wait_s)).into());
        }
    };
    session.close().await.ok();
    let notice = match notice {
        Ok(n) => n,
        Err(homeseek_zenoh::QueryError::Remote(e)) if e.error == "unauthorised" => {
            bail!("the home refused the search: {}", e.reason)
        }
        Err(homeseek_zenoh::QueryError::NoReply { .. }) => {
            return Err(Exit::unreachable(format!(
                "home {} did not answer {}: is the member's certificate still enrolled, and is the home's link to the cloud up?",
                cfg.home,
                common.where_()
            ))
            .into())
        }
        Err(e) => return Err(e.into()),
    };
    print_notice(&notice, a.json, cfg.home.as_str())?;
    match notice.outcome {
        Outcome::Found => Ok(()),
        _ => Err(Exit::not_found("").into()),
    }
}

/// The notice for a person, or as JSON (its wire fields).
fn print_notice(notice: &Notice, json: bool, home: &str) -> Result<()> {
    if json {
        println!(
            "{}",
            serde_json::to_string_pretty(&homeseek_words::json::cbor_to_json(
                &homeseek_keyexprs::Message::encode(notice)
            )?)?
        );
    } else {
        print!("{}", describe_notice(notice, home));
    }
    Ok(())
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
    cfg.look = a.look;
    cfg.limit_s = a.limit_s;
    cfg.wait = Duration::from_secs_f64(a.wait_s);
    cfg.query_timeout = common.timeout()?;
    cfg.strategy = match a.strategy.as_str() {
        "s1" => StrategyName::S1,
        "s2" => StrategyName::S2,
        other => bail!("--strategy `{other}`: give s1 or s2"),
    };
    cfg.no_limits = a.no_limits;
    cfg.owner_name = homeseek_manager::this_process("homeseek search");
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
    // A spinner on a terminal; plain lines otherwise, so that a piped or
    // logged search is not silent for minutes.
    let terminal = std::io::stderr().is_terminal();
    let bar = if quiet || !terminal {
        ProgressBar::hidden()
    } else {
        ProgressBar::new_spinner()
    };
    bar.set_style(ProgressStyle::with_template("{spinner} {msg}")?);
    bar.enable_steady_tick(Duration::from_millis(200));
    let started = Instant::now();
    let mut on = |p: Progress| {
        let msg = p.line(started.elapsed().as_secs_f64());
        if quiet {
            tracing::info!("{msg}");
        } else if terminal {
            bar.set_message(msg);
        } else {
            eprintln!("{msg}");
        }
    };
    let notice = find(session, cfg, tag, class, &BestUtilityPerCost, &mut on).await?;
    bar.finish_and_clear();
    Ok(notice)
}

/// `homeseek search`
pub async fn run(common: &Common, a: &SearchArgs) -> Result<()> {
    if let Some(target) = &a.cancel {
        return cancel_command(common, target).await;
    }
    if let Some(member) = &a.as_member {
        return family_search(common, a, member).await;
    }
    let mut cfg = config(common, a)?;
    let tag_text = a.tag.as_deref().unwrap_or_default();
    let (thing, tags) = homeseek_words::vocabulary::Vocabulary::load()?.tags_for(tag_text)?;
    // An active search looks for the thing's class ("keys" for the tag
    // `keyring`) unless --class says.
    let class = match a.class.as_deref() {
        Some(c) => Some(Tag::new(c).with_context(|| "--class")?),
        None => (thing.class != thing.tag).then(|| thing.class.clone()),
    };
    let session = common.open().await?;
    // Tier 1 asks for the thing's tag, or the first older name of it the
    // store knows.
    let tag = homeseek_zenoh::client::first_known(&session, &cfg.home, &tags, cfg.query_timeout)
        .await
        .unwrap_or(thing.tag.clone());
    // The search's owner token: while it lives, the agents go on.
    let search_id = new_search_id(&session);
    let owner_key = SearchOwnerKey::new(cfg.home.clone(), search_id).to_string();
    let token = homeseek_zenoh::declare_alive(&session, &owner_key).await?;
    cfg.search_id = Some(search_id);
    cfg.owner = Some(owner_key);
    let stopped_by = tokio::select! {
        r = search_on(&session, &cfg, &tag, class.as_ref(), a.json) => Ok(r?),
        sig = wait_for_signal() => Err(sig),
    };
    let notice = match stopped_by {
        Ok(n) => n,
        Err(signal) => {
            eprintln!("homeseek: {signal}: stopping search {search_id} for the {tag} (again to quit at once)");
            let target = CancelTarget::Id(search_id);
            let stopping = cancel(
                &session,
                &cfg.home,
                &target,
                &cfg.owner_name,
                signal,
                CANCEL_CONFIRM,
            );
            let report = tokio::select! {
                r = stopping => r?,
                // A second signal: leave now; dropping the owner token
                // stops the agents all the same.
                again = wait_for_signal() => {
                    drop(token);
                    session.close().await.ok();
                    return Err(Exit::interrupted(format!(
                        "{again} again: left without waiting; the agents stop as the owner token goes"
                    ))
                    .into());
                }
            };
            drop(token);
            println!(
                "Cancelled the search for the {tag} (search {search_id}) on {signal}. {}",
                report.summary()
            );
            session.close().await.ok();
            return Err(Exit::interrupted("").into());
        }
    };
    drop(token);
    print_notice(&notice, a.json, cfg.home.as_str())?;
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
    match notice.outcome {
        Outcome::Found => Ok(()),
        Outcome::NotFound | Outcome::Cancelled => Err(Exit::not_found("").into()),
        // The notice said why; with no gateway, also where it was looked for.
        Outcome::Unreachable if notice.text.starts_with("No gateway") => {
            Err(common.no_gateway().into())
        }
        Outcome::Unreachable => Err(Exit::unreachable("").into()),
    }
}

/// `homeseek search --cancel <search_id|tag>`
async fn cancel_command(common: &Common, target: &str) -> Result<()> {
    let home = common.home()?;
    let target = CancelTarget::parse(target).map_err(|e| anyhow::anyhow!("--cancel {e}"))?;
    let session = common.open().await?;
    let report = cancel(
        &session,
        &home,
        &target,
        &homeseek_manager::this_process("homeseek search --cancel"),
        "cancelled from the command line",
        CANCEL_CONFIRM,
    )
    .await?;
    session.close().await.ok();
    let what = match &target {
        CancelTarget::Id(id) => format!("search {id}"),
        CancelTarget::Tag(t) => format!("searches for the {t}"),
    };
    if !report.reached {
        return Err(Exit::unreachable(format!(
            "no search agent answered {}: nothing to cancel",
            common.where_()
        ))
        .into());
    }
    if report.agents.is_empty() {
        return Err(Exit::not_found(format!("no agent is running {what}")).into());
    }
    println!(
        "Cancelled {what} (search {}). {}",
        report
            .search_ids
            .iter()
            .map(u64::to_string)
            .collect::<Vec<_>>()
            .join(", "),
        report.summary()
    );
    for (agent, said) in &report.agents {
        if let Some(said) = said {
            println!("  {agent}: {said}");
        }
    }
    Ok(())
}
