//! `homeseek gateway`: the object-location store and the tier manager on a
//! zenoh session that others connect to.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, Result};
use homeseek_gateway::{Gateway, GatewayConfig, DEFAULT_BATCH_MAX};
use homeseek_keyexprs::{Id, SystemClock};
use homeseek_store::MergeConfig;

use crate::common::{wait_for_signal, Common};

#[derive(Debug, clap::Args)]
pub struct GatewayArgs {
    /// The SQLite database file (created if absent).
    #[arg(long, value_name = "PATH")]
    pub db: Option<PathBuf>,
    /// This gateway's node name.
    #[arg(long, default_value = "gateway")]
    pub name: String,
    /// Sightings from different nodes merge within this many seconds.
    #[arg(long, default_value_t = 5.0)]
    pub merge_window_s: f64,
    /// ... and within this many metres, where both positions are known.
    #[arg(long, default_value_t = 0.3)]
    pub merge_radius_m: f64,
    /// The home's map (a file, or a shipped map's name): every answer then
    /// says where in words ("on top of the desk desk-2") besides metres.
    #[arg(long, value_name = "MAP")]
    pub map: Option<PathBuf>,
    /// Most MiB of crop copies kept beside the database, so that crops
    /// outlive their nodes (0: none).
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u64).range(0..=65_536))]
    pub crop_cache_mb: u64,
    /// The home's family file (`homeseek deploy add-member` writes it):
    /// family members outside the home may then ask for searches on
    /// `family/search/<tag>` with their search token. Read at every request.
    #[arg(long, value_name = "FILE")]
    pub family: Option<PathBuf>,
    /// Ask the cloud's recognisers (`homeseek cloud serve`) about the crops
    /// of placements a node was unsure of, when the escalation policy says
    /// it pays; their answers join the sightings' tags (source `cloud`).
    #[arg(long)]
    pub cloud: bool,
    /// With --cloud: a node's best score below this is unsure (fixed
    /// before any measurement; `unknown` always is).
    #[arg(long, default_value_t = homeseek_gateway::cloud::DEFAULT_ESCALATE_BELOW, requires = "cloud")]
    pub cloud_below: f64,
    /// With --cloud: most crops sent to the cloud an hour.
    #[arg(long, default_value_t = 200, requires = "cloud")]
    pub cloud_budget: u32,
}

pub async fn run(common: &Common, args: &GatewayArgs) -> Result<()> {
    let home = common.home()?;
    let node = Id::new(&args.name).with_context(|| format!("--name `{}`", args.name))?;
    if !(args.merge_window_s.is_finite() && (0.0..=3600.0).contains(&args.merge_window_s)) {
        anyhow::bail!(
            "--merge-window-s {}: give 0 to 3600 seconds",
            args.merge_window_s
        );
    }
    if !(args.merge_radius_m.is_finite() && (0.0..=100.0).contains(&args.merge_radius_m)) {
        anyhow::bail!(
            "--merge-radius-m {}: give 0 to 100 metres",
            args.merge_radius_m
        );
    }
    let db = args
        .db
        .clone()
        .unwrap_or_else(|| homeseek_assets::default_store(home.as_str()));
    if db.is_dir() {
        anyhow::bail!(
            "--db {} is a directory; give the database file's path, e.g. {}",
            db.display(),
            db.join(format!("{home}.db")).display()
        );
    }
    if let Some(dir) = db.parent().filter(|d| !d.as_os_str().is_empty()) {
        if let Err(e) = std::fs::create_dir_all(dir) {
            anyhow::bail!(
                "cannot open store {}: its directory {} cannot be created ({e}); create it, or give --db a path in a writable directory",
                db.display(),
                dir.display()
            );
        }
    }
    if let Some(f) = &args.family {
        if !f.is_file() {
            anyhow::bail!("--family {}: no such file (homeseek deploy writes it into the gateway's bundle as family.json)", f.display());
        }
    }
    let cloud = if args.cloud {
        if !(args.cloud_below.is_finite() && (0.0..=1.0).contains(&args.cloud_below)) {
            anyhow::bail!(
                "--cloud-below {}: give a score from 0 to 1",
                args.cloud_below
            );
        }
        let mut c = homeseek_gateway::cloud::CloudOptions::new();
        c.escalate_below = args.cloud_below;
        c.policy.budget.requests = args.cloud_budget;
        // A crop the gateway has no copy of is fetched from its node: the
        // node's radio pays for its bytes (the dissertation's energy model).
        c.policy.radio_uj_per_byte =
            homeseek_dualcam::energy::PowerProfile::dissertation().radio_tx_uj_per_byte;
        c.policy
            .validate()
            .map_err(|e| anyhow::anyhow!("--cloud-budget: {e}"))?;
        c.try_timeout = common.timeout()?.min(std::time::Duration::from_secs(2));
        Some(c)
    } else {
        None
    };
    let session = common.open_serving(true).await?;
    let map = args.map.as_deref();
    let map = map.map(|m| crate::common::placer("--map", m)).transpose()?;
    let gw = Gateway::start(
        session.clone(),
        GatewayConfig {
            home: home.clone(),
            node,
            db: db.clone(),
            merge: MergeConfig {
                window_ns: (args.merge_window_s * 1e9) as u64,
                radius_m: args.merge_radius_m,
            },
            batch_max: DEFAULT_BATCH_MAX,
            map: map.as_ref().map(|m| m.0.clone()),
            crop_cache_bytes: args.crop_cache_mb << 20,
            placer: map.map(|m| m.1),
            cloud,
        },
        Arc::new(SystemClock),
    )
    .await?;
    let mut tiers = homeseek_manager::TierConfig::new(home.clone());
    tiers.query_timeout = common.timeout()?;
    // A search asked of the gateway is owned by the gateway: its agents stop
    // when it goes (and when the get's wait_s runs out).
    tiers.owner = Some(
        homeseek_keyexprs::keys::NodeAliveKey::new(
            home.clone(),
            homeseek_keyexprs::keys::gateway_role(),
            Id::new(&args.name)?,
        )
        .to_string(),
    );
    tiers.owner_name = format!("gateway {}", args.name);
    let _family = match &args.family {
        Some(f) => Some(homeseek_manager::serve_family(&session, tiers.clone(), f.clone()).await?),
        None => None,
    };
    let _search = homeseek_manager::serve(&session, tiers).await?;
    tracing::info!(home = %home, db = %db.display(), zid = %session.zid(), "gateway running (store, and the tier manager on search/*); Ctrl-C to stop");
    wait_for_signal().await;
    tracing::info!("stopping: writing what is queued");
    // Bounded in every state (a full disk, a consumer that reads nothing):
    // the gateway gives up on what it cannot write within a few seconds.
    tokio::task::spawn_blocking(move || gw.stop()).await.ok();
    drop(_search);
    drop(_family);
    if tokio::time::timeout(std::time::Duration::from_secs(2), session.close())
        .await
        .is_err()
    {
        tracing::warn!("closing the zenoh session took over 2 s; exiting anyway");
    }
    Ok(())
}
