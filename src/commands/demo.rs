//! `homeseek demo`: the whole system in one process on one embedded zenoh
//! peer, with a simulated home.
//!
//! Tier 1: two simulated dual-camera nodes watch a desk from two sides.
//! Their frames are rendered from the simulated home (textured objects put
//! down and taken away, people passing); everything else is the real
//! system: each node is calibrated as at deployment, detects still objects,
//! recognises them with a model trained from labelled crops, publishes its
//! events through zenoh to the store, which merges and durably keeps them,
//! and serves its crops; the user's feedback goes back to the nodes. Then
//! the simulated home's search agents join the same peer, and an object the
//! cameras never saw is found by active search (Tier 2).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{Context, Result};
use clap::Args;
use homeseek_dualcam::energy::PowerProfile;
use homeseek_dualcam::pipeline::PipelineParams;
use homeseek_dualcam_node::NodeConfig;
use homeseek_gateway::{Gateway, GatewayConfig, DEFAULT_BATCH_MAX};
use homeseek_keyexprs::keys::{ObjectKey, RooKey, StoreStatsKey};
use homeseek_keyexprs::{Id, Location, ObjectEvent, Source, StoreStats, SystemClock, Tag, Verdict};
use homeseek_recorder::Recorder;
use homeseek_sim::desk::{DeskCam, DeskDemo, DESK_S};
use homeseek_store::MergeConfig;
use homeseek_zenoh::client::give_feedback;
use homeseek_zenoh::query_one;

use homeseek_words::{describe_location, describe_notice, edge_status_line, event_line, indented};

use crate::common::{now_ns, placer, wait_for_signal, Common, Exit};

/// `homeseek demo`
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Also record the session's traffic to this MCAP file.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Keep the store here instead of a temporary file.
    #[arg(long, value_name = "PATH")]
    pub db: Option<PathBuf>,
    /// The simulated home the search agents run in: a map file, or a
    /// shipped map's name (lpr-1, flat-2room).
    #[arg(long, default_value = "lpr-1")]
    pub map: PathBuf,
    /// Seed of the simulated home.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Simulated seconds per real second in the active search.
    #[arg(long, default_value_t = 50.0)]
    pub speedup: f64,
}

/// Runs the demo. Its scratch (the store, unless `--db` says where, and the
/// edge nodes' state) is a temporary folder removed however the demo ends:
/// done, failed, or stopped by Ctrl-C or SIGTERM.
pub async fn run(common: &Common, a: &DemoArgs) -> Result<()> {
    let scratch = tempfile::Builder::new()
        .prefix("homeseek-demo-")
        .tempdir()
        .context("making the demo's temporary folder")?;
    let result = tokio::select! {
        r = demo(common, a, scratch.path()) => r,
        signal = wait_for_signal() => {
            Err(Exit::interrupted(format!("{signal}: the demo stopped")).into())
        }
    };
    scratch
        .close()
        .context("removing the demo's temporary folder")?;
    result
}

async fn demo(common: &Common, a: &DemoArgs, scratch: &Path) -> Result<()> {
    let home = common.home()?;
    // The home's map: the store says its answers' places from it, and the
    // search agents need it after the desk's four minutes (a map that
    // cannot be had is said now).
    let (map_name, placer) = placer("--map", &a.map)?;
    let clock = Arc::new(SystemClock);
    let timeout = common.timeout()?;
    let db = a.db.clone().unwrap_or_else(|| scratch.join("store.db"));
    let session = open_embedded(common).await?;
    println!(
        "homeseek demo: one embedded zenoh peer ({}), home `{home}`",
        session.zid()
    );
    let recorder = match &a.record {
        Some(p) => Some(Recorder::start(
            &session,
            &[homeseek_keyexprs::keys::HomeAll::new(home.clone()).to_string()],
            p,
            home.as_str(),
            clock.clone(),
        )?),
        None => None,
    };
    let gateway = Gateway::start(
        session.clone(),
        GatewayConfig {
            home: home.clone(),
            node: Id::new("gateway")?,
            db: db.clone(),
            merge: MergeConfig::default(),
            batch_max: DEFAULT_BATCH_MAX,
            placer: Some(placer),
            map: Some(map_name),
            crop_cache_bytes: 16 << 20,
            cloud: None,
        },
        clock.clone(),
    )
    .await?;
    println!("store: {} (SQLite, WAL, synchronous=FULL)\n", db.display());

    // Tier 1: two simulated dual-camera nodes on the same peer.
    let desk_sim = train_recogniser(a.seed)?;
    let state = scratch.join("edge");
    let now = now_ns();
    // The nodes play the scenario as the recent past, ending now.
    let t0 = now.saturating_sub((DESK_S * 1e9) as u64);
    let _events = homeseek_zenoh::subscribe::<ObjectEvent, _>(
        &session,
        &homeseek_keyexprs::keys::EdgeEventsAll::new(home.clone()).to_string(),
        clock.clone(),
        move |r| print_tracking_event(r, t0),
    )
    .await?;
    let desk = Desk {
        session: &session,
        home: &home,
        timeout,
        now,
    };
    let mut nodes = desk.start_cams(&desk_sim, &state, clock.clone()).await?;
    println!("\nFour minutes at the desk (played at 40x), as the nodes reported them:");
    // Wait for the nodes to have played the four minutes (they go on
    // serving their crops and taking feedback).
    let until = std::time::Instant::now() + std::time::Duration::from_secs(300);
    while !nodes.iter().all(|n| n.source_ended()) {
        if std::time::Instant::now() > until {
            anyhow::bail!("the simulated nodes did not finish within 5 minutes");
        }
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
    }
    tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    gateway.flush();

    desk.ask_the_store().await?;

    println!("\nThe nodes, as `homeseek nodes` shows them:");
    for n in &nodes {
        println!("  {}", edge_status_line(&n.status()));
    }
    for n in &nodes {
        n.stop();
    }
    for n in &mut nodes {
        n.wait().await?;
    }
    drop(nodes);

    desk.active_search(a).await?;

    let stats: StoreStats = query_one(
        &session,
        &StoreStatsKey::new(home.clone()).to_string(),
        None,
        timeout,
    )
    .await?;
    println!(
        "\nstore/stats: {} sightings in {} events over {} tags, {} merged, {} duplicates ignored, {} feedback",
        stats.events, stats.global_events, stats.tags, stats.merges, stats.duplicates, stats.feedback
    );

    gateway.stop();
    if let Some(r) = recorder {
        let (n, _) = tokio::task::spawn_blocking(move || r.finish()).await??;
        if let Some(p) = &a.record {
            println!("recorded {n} messages to {}", p.display());
        }
    }
    session.close().await.ok();
    Ok(())
}

/// The demo's zenoh session: embedded (one peer, nothing to discover,
/// nothing to listen on) unless the flags say where to go.
async fn open_embedded(common: &Common) -> Result<zenoh::Session> {
    let mut opts = common.session_options()?;
    if common.connect.is_empty() && common.listen.is_empty() && common.config.is_none() {
        opts.no_multicast = true;
        opts.listen = Vec::new();
    }
    Ok(opts.open().await?)
}

/// The recogniser the nodes share, trained from labelled crops of the
/// household objects' photos, and the desk's scenario; says what it was
/// trained on.
fn train_recogniser(seed: u64) -> Result<DeskDemo> {
    let desk = DeskDemo::new(seed)?;
    println!(
        "A recogniser trained on {} labelled crops of {} objects ({} clusters).",
        desk.model.samples().len(),
        desk.kinds.len(),
        desk.model.clusters().len()
    );
    Ok(desk)
}

/// One line per tracking event the nodes publish, in seconds of the desk's
/// scenario.
fn print_tracking_event(r: homeseek_zenoh::Received<ObjectEvent>, t0: u64) {
    if let homeseek_zenoh::Received::Msg { msg: e, .. } = r {
        if e.source == Source::Tracking {
            println!("  {}", event_line(&e, t0));
        }
    }
}

/// What the demo's questions share: its session, its home, how long to
/// wait for answers, and when the desk's four minutes ended.
struct Desk<'a> {
    session: &'a zenoh::Session,
    home: &'a Id,
    timeout: std::time::Duration,
    /// When the desk's four minutes ended.
    now: u64,
}

impl Desk<'_> {
    /// The desk's two simulated dual-camera nodes, each calibrated with the
    /// sample sheet as at deployment, on the demo's peer.
    async fn start_cams(
        &self,
        desk: &DeskDemo,
        state: &Path,
        clock: Arc<SystemClock>,
    ) -> Result<Vec<homeseek_dualcam_node::DualcamNode>> {
        let (session, home, now) = (self.session, self.home, self.now);
        let mut nodes = Vec::new();
        for cam in desk.cams(now) {
            let DeskCam { name, node, calib } = cam?;
            println!(
                "{}: calibrated low → high from {} SIFT inliers (residual {:.2} px); {} surfaces marked",
                name,
                calib.fit.map_or(0, |f| f.inliers),
                calib.fit.map_or(0.0, |f| f.rms_px),
                calib.planes.len()
            );
            let mut params = PipelineParams::default();
            params.wake.batch = 1;
            params.update_min_constraints = 1;
            let cfg = NodeConfig {
                home: home.clone(),
                node: Id::new(name)?,
                params,
                calib,
                model: Some(desk.model.clone()),
                model_path: None,
                state_dir: state.join(name),
                ring_bytes: 16 << 20,
                profile: PowerProfile::dissertation(),
                retry_max_s: 5.0,
                linger: true,
            };
            let _ = std::fs::remove_dir_all(state.join(name));
            nodes.push(
                homeseek_dualcam_node::start(session, cfg, Box::new(node), clock.clone()).await?,
            );
        }
        Ok(nodes)
    }

    /// Tier 1: where the book, the keys and the TV remote are, as the store
    /// answers; the user's word on the book goes back to the nodes.
    async fn ask_the_store(&self) -> Result<()> {
        let (session, home, timeout, now) = (self.session, self.home, self.timeout, self.now);
        let ask = |tag: &str| -> Result<String> {
            Ok(ObjectKey::new(home.clone(), Tag::new(tag)?).to_string())
        };
        println!("\nWhere is my book?");
        let book: Location = query_one(session, &ask("book")?, None, timeout).await?;
        print!("{}", indented(&describe_location(&book, now)));
        let crops: Vec<String> = book
            .sightings
            .iter()
            .map(|s| RooKey::new(home.clone(), s.node.clone(), s.local_id).to_string())
            .collect();
        match homeseek_zenoh::client::fetch_first(session, &crops, timeout).await {
            Some((key, jpeg)) => {
                let [w, h] =
                    homeseek_dualcam::image::size_px(&homeseek_dualcam::image::decode(&jpeg)?);
                println!("    crop: a {w}x{h} JPEG ({} B) from {key}", jpeg.len());
            }
            None => println!("    (no crop served)"),
        }
        if book.sightings.len() > 1 {
            println!(
                "    (both nodes saw it: merged into one event, tags = their intersection {:?})",
                book.tags.iter().map(|t| t.as_str()).collect::<Vec<_>>()
            );
        }
        println!("    The user looks at the crop: yes, that is the book. Marking it valid...");
        let ack = give_feedback(session, home, &book, Verdict::Valid, now_ns(), timeout).await?;
        println!(
            "    store acknowledged: event {} is {} for book; forwarded to the nodes, which refine their clusters",
            ack.event_id,
            ack.verdict.as_str()
        );

        println!("\nWhere are my keys?");
        match query_one::<Location>(session, &ask("keyring")?, None, timeout).await {
            Ok(l) => print!("{}", indented(&describe_location(&l, now))),
            Err(e) => println!("    -> no current location ({e})"),
        }
        println!("    (the nodes saw the key ring put down at 30 s and taken away again at 140 s)");

        println!("\nWhere is my TV remote?");
        let remote: Location = query_one(session, &ask("tv_remote")?, None, timeout).await?;
        print!("{}", indented(&describe_location(&remote, now)));
        Ok(())
    }

    /// Tier 2: the simulated home's agents join the same zenoh peer, and
    /// objects the cameras never saw are found by active search.
    async fn active_search(&self, a: &DemoArgs) -> Result<()> {
        let (session, home, timeout) = (self.session, self.home, self.timeout);
        println!(
            "\nThe simulated home {} comes online: a robot and a PTZ camera on every mount.",
            a.map.display()
        );
        let sim = crate::commands::sim::start(
            session,
            home.clone(),
            &crate::commands::sim::SimArgs {
                map: a.map.clone(),
                catalogue: "catalogue".into(),
                agents: Vec::new(),
                place: vec!["screwdriver".into()],
                seed: a.seed,
                speedup: a.speedup,
                res_m: 0.05,
                stop_below: 0.01,
                visca: true,
                truth_out: None,
                belief_out: None,
                state_dir: None,
            },
        )
        .await?;
        let mut tiers = homeseek_manager::TierConfig::new(home.clone());
        tiers.query_timeout = timeout;
        tiers.wait = std::time::Duration::from_secs(900);
        let mut sim = sim;
        for (what, t) in [("my screwdriver", "screwdriver"), ("my wallet", "wallet")] {
            println!("\nWhere is {what}?");
            let tag = Tag::new(t)?;
            let mut steps = 0u64;
            let started = std::time::Instant::now();
            let nodes = &mut sim.nodes;
            let mut switched_off = false;
            let mut on = |p: homeseek_manager::Progress| {
                if let homeseek_manager::Progress::Step(s) = &p {
                    steps += 1;
                    // The team goes on without one of its agents: the first
                    // to report a step is switched off.
                    if t == "screwdriver" && !switched_off && !s.state.is_final() {
                        if let Some(i) = nodes.iter().position(|(id, _)| *id == s.agent) {
                            let (id, node) = nodes.remove(i);
                            tokio::task::block_in_place(|| drop(node));
                            switched_off = true;
                            println!("    ({id} is switched off mid-search; the others go on)");
                        }
                    }
                    if steps % 10 != 1 && !s.state.is_final() {
                        return;
                    }
                }
                println!("    {}", p.line(started.elapsed().as_secs_f64()));
            };
            let notice = homeseek_manager::find(
                session,
                &tiers,
                &tag,
                None,
                &homeseek_manager::BestUtilityPerCost,
                &mut on,
            )
            .await?;
            print!("{}", indented(&describe_notice(&notice, home.as_str())));
            if t == "screwdriver" {
                if let Some(truth) = sim.truth.first() {
                    println!(
                        "       (the simulator had put it {})",
                        sim.map.describe(truth.base_m)
                    );
                }
            }
        }
        drop(sim);
        Ok(())
    }
}
