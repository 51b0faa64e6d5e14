//! `homeseek demo`: the whole system in one process on one embedded zenoh
//! peer, fed a scripted home session seen by overlapping camera nodes.
//!
//! The script is data (who saw what, where, when); everything else is the
//! real system: the events travel as CBOR puts through zenoh to the store's
//! subscriber, are durably written to SQLite and merged, and the questions
//! are real zenoh gets on the objects' keys, answered by the store's
//! queryable. Then the simulated home's search agents join the same peer,
//! and an object the cameras never saw is found by active search (Tier 2).
//! A later issue replaces the script with simulated dual-camera nodes.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Result;
use clap::Args;
use homeseek_gateway::{Gateway, GatewayConfig, DEFAULT_BATCH_MAX};
use homeseek_keyexprs::keys::{
    EdgeEventKey, NodeAliveKey, ObjectFeedbackKey, ObjectKey, StoreStatsKey,
};
use homeseek_keyexprs::{
    EventKind, Feedback, FeedbackAck, Id, Location, Message, ObjectEvent, Roo, Sighting, Source,
    StoreStats, SystemClock, Tag, TagScore, Verdict,
};
use homeseek_recorder::Recorder;
use homeseek_store::MergeConfig;
use homeseek_zenoh::{publish, query_one};

use crate::common::{ago, now_ns, remove_db_files, Common};

/// `homeseek demo`
#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Also record the session's traffic to this MCAP file.
    #[arg(long, value_name = "FILE.mcap")]
    pub record: Option<PathBuf>,
    /// Keep the store here instead of a temporary file.
    #[arg(long, value_name = "PATH")]
    pub db: Option<PathBuf>,
    /// The simulated home the search agents run in.
    #[arg(long, default_value = "deploy/maps/lpr-1.toml")]
    pub map: PathBuf,
    /// Seed of the simulated home.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Simulated seconds per real second in the active search.
    #[arg(long, default_value_t = 50.0)]
    pub speedup: f64,
}

/// One scripted sighting: minutes into the session, node, what, where.
struct Step {
    minute: f64,
    node: &'static str,
    kind: EventKind,
    tags: &'static [(&'static str, f64)],
    position_m: Option<[f64; 3]>,
    roo: (u32, u32, u32, u32),
    note: &'static str,
}

const fn placed(
    minute: f64,
    node: &'static str,
    tags: &'static [(&'static str, f64)],
    p: [f64; 3],
    roo: (u32, u32, u32, u32),
    note: &'static str,
) -> Step {
    Step {
        minute,
        node,
        kind: EventKind::Placed,
        tags,
        position_m: Some(p),
        roo,
        note,
    }
}

/// Two hours of a morning: the living-room and shelf cameras overlap on the
/// bookshelf; the kitchen camera sees the counter.
const SCRIPT: &[Step] = &[
    placed(
        0.0,
        "cam-living",
        &[("book", 0.92), ("tv_remote", 0.35)],
        [3.10, 0.40, 1.52],
        (402, 118, 64, 90),
        "a book is put on the middle shelf",
    ),
    placed(
        0.0833,
        "cam-shelf",
        &[("book", 0.81)],
        [3.18, 0.45, 1.50],
        (211, 260, 70, 96),
        "the shelf camera sees the same book",
    ),
    placed(
        12.0,
        "cam-living",
        &[("keys", 0.88), ("phone", 0.31)],
        [1.20, 2.05, 0.74],
        (150, 300, 40, 28),
        "keys are dropped on the side table",
    ),
    placed(
        25.0,
        "cam-kitchen",
        &[("cup", 0.95)],
        [6.40, 1.10, 0.91],
        (330, 210, 52, 60),
        "a cup is left on the kitchen counter",
    ),
    Step {
        minute: 48.0,
        node: "cam-kitchen",
        kind: EventKind::Taken,
        tags: &[("cup", 0.93)],
        position_m: Some([6.41, 1.12, 0.91]),
        roo: (330, 210, 52, 60),
        note: "the cup is picked up from the counter",
    },
    placed(
        51.0,
        "cam-living",
        &[("cup", 0.86)],
        [2.30, 3.40, 0.72],
        (520, 340, 48, 55),
        "the cup is put down on the desk",
    ),
    placed(
        51.05,
        "cam-shelf",
        &[("cup", 0.79), ("book", 0.32)],
        [2.36, 3.35, 0.73],
        (40, 380, 50, 58),
        "the shelf camera sees the cup on the desk too",
    ),
    placed(
        95.0,
        "cam-kitchen",
        &[("keys", 0.41), ("tv_remote", 0.37)],
        [6.10, 0.80, 0.91],
        (280, 240, 38, 30),
        "a dark glasses case on the counter is taken for keys",
    ),
];

fn tags(list: &[(&str, f64)]) -> Result<Vec<TagScore>> {
    list.iter()
        .map(|(t, s)| {
            Ok(TagScore {
                tag: Tag::new(t)?,
                score: *s,
            })
        })
        .collect()
}

fn say(loc: &Location, now: u64) {
    let place = loc
        .position_m
        .map(|[x, y, z]| format!("({x:.2}, {y:.2}, {z:.2}) m"))
        .unwrap_or_else(|| "an unknown place".into());
    let nodes: Vec<String> = loc
        .sightings
        .iter()
        .map(|s| format!("{} #{}", s.node, s.local_id))
        .collect();
    println!(
        "    -> {}: at {place}, seen {} (event {}, {} sighting(s): {})",
        loc.tag,
        ago(loc.stamp_ns, now),
        loc.event_id,
        loc.sightings.len(),
        nodes.join(", ")
    );
}

/// Runs the demo.
pub async fn run(common: &Common, a: &DemoArgs) -> Result<()> {
    let home = common.home()?;
    let clock = Arc::new(SystemClock);
    let timeout = common.timeout()?;
    let temp = std::env::temp_dir().join(format!("homeseek-demo-{}.db", std::process::id()));
    let db = a.db.clone().unwrap_or_else(|| temp.clone());
    let mut opts = common.session_options()?;
    if common.connect.is_empty() && common.listen.is_empty() && common.config.is_none() {
        // Embedded: one peer, nothing to discover, nothing to listen on.
        opts.no_multicast = true;
        opts.listen = Vec::new();
    }
    let session = opts.open().await?;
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
        },
        clock.clone(),
    )
    .await?;
    println!("store: {} (SQLite, WAL, synchronous=FULL)\n", db.display());

    let mut tokens = Vec::new();
    for node in ["cam-living", "cam-shelf", "cam-kitchen"] {
        let key = NodeAliveKey::new(
            home.clone(),
            homeseek_keyexprs::keys::edge_role(),
            Id::new(node)?,
        );
        tokens.push(homeseek_zenoh::declare_alive(&session, &key.to_string()).await?);
    }

    let now = now_ns();
    let start = now - 2 * 3600 * 1_000_000_000;
    println!("The morning, as the cameras reported it:");
    let mut local_ids: std::collections::HashMap<&str, u64> = Default::default();
    let mut published = Vec::new();
    for step in SCRIPT {
        let id = local_ids.entry(step.node).or_insert(0);
        *id += 1;
        let stamp_ns = start + (step.minute * 60e9) as u64;
        let (x, y, w, h) = step.roo;
        let e = ObjectEvent {
            node: Id::new(step.node)?,
            local_id: *id,
            kind: step.kind,
            stamp_ns,
            tags: tags(step.tags)?,
            roo: Roo { x, y, w, h },
            position_m: step.position_m,
            source: Source::Tracking,
            placed_local_id: None,
        };
        println!(
            "  {:>5.1} min  {:<11} {:<6} {}",
            step.minute,
            step.node,
            step.kind.as_str(),
            step.note
        );
        let key = EdgeEventKey::new(home.clone(), e.node.clone()).to_string();
        publish(&session, &key, &e).await?;
        published.push((key, e));
    }
    // Replaying sightings is harmless: each (node, local_id) counts once.
    for (key, e) in published.iter().take(3) {
        publish(&session, key, e).await?;
    }
    gateway.flush();

    let ask = |tag: &str| -> Result<String> {
        Ok(ObjectKey::new(home.clone(), Tag::new(tag)?).to_string())
    };
    println!("\nWhere is my book?");
    let book: Location = query_one(&session, &ask("book")?, None, timeout).await?;
    say(&book, now);
    println!("    (two cameras saw it 5 s apart and 8 cm apart: merged into one event, tags = their intersection {:?})",
        book.tags.iter().map(|t| t.as_str()).collect::<Vec<_>>());

    println!("\nWhere is my cup?");
    let cup: Location = query_one(&session, &ask("cup")?, None, timeout).await?;
    say(&cup, now);
    println!(
        "    (the counter sighting was retired when the kitchen camera saw the cup taken away)"
    );

    println!("\nWhere are my keys?");
    let keys: Location = query_one(&session, &ask("keys")?, None, timeout).await?;
    say(&keys, now);
    println!("    The user looks at the crop: that is a glasses case, not the keys. Marking it invalid...");
    let fb = Feedback {
        event_id: keys.event_id,
        sighting: keys.sightings.first().cloned().unwrap_or(Sighting {
            node: Id::new("cam-kitchen")?,
            local_id: 0,
        }),
        verdict: Verdict::Invalid,
        label: None,
        other_event_id: None,
        other_sighting: None,
        stamp_ns: Some(now_ns()),
    };
    let fkey = ObjectFeedbackKey::new(home.clone(), Tag::new("keys")?).to_string();
    let ack: FeedbackAck = query_one(&session, &fkey, Some(fb.encode()), timeout).await?;
    println!(
        "    store acknowledged: event {} is {} for keys (durably written; forwarded to the node)",
        ack.event_id,
        ack.verdict.as_str()
    );
    let keys: Location = query_one(&session, &ask("keys")?, None, timeout).await?;
    say(&keys, now);

    // Tier 2: the simulated home's agents join the same zenoh peer.
    println!(
        "\nThe simulated home {} comes online: a robot and a PTZ camera on every mount.",
        a.map.display()
    );
    let sim = crate::sim::start(
        &session,
        home.clone(),
        &crate::sim::SimArgs {
            map: a.map.clone(),
            catalogue: "deploy/objects/catalogue.toml".into(),
            agents: Vec::new(),
            place: vec!["screwdriver".into()],
            seed: a.seed,
            speedup: a.speedup,
            res_m: 0.05,
            stop_below: 0.01,
            visca: true,
            truth_out: None,
        },
    )
    .await?;
    let mut tiers = homeseek_manager::TierConfig::new(home.clone());
    tiers.query_timeout = timeout;
    tiers.wait = std::time::Duration::from_secs(900);
    for (what, t) in [("my screwdriver", "screwdriver"), ("my wallet", "wallet")] {
        println!("\nWhere is {what}?");
        let tag = Tag::new(t)?;
        let mut steps = 0u64;
        let mut on = |p: homeseek_manager::Progress| match p {
            homeseek_manager::Progress::Store(l) => say(&l, now),
            homeseek_manager::Progress::Escalating(why) => {
                println!("    tier 1: {why}; escalating to active search")
            }
            homeseek_manager::Progress::Offers(offers) => {
                for o in offers {
                    println!(
                        "    offer: {:<15} sees {:>3.0} % of where it could be, {:.4} expected finds/s",
                        o.agent.as_str(),
                        o.visible_mass * 100.0,
                        o.utility_per_s
                    );
                }
            }
            homeseek_manager::Progress::Started(o) => println!("    tier 2: {} searches", o.agent),
            homeseek_manager::Progress::Step(p) => {
                steps += 1;
                if steps % 10 == 1 || p.state.is_final() {
                    println!(
                        "      {:>6.0} s  residual {:.3}  {}",
                        p.elapsed_s, p.residual, p.detail
                    );
                }
            }
        };
        let notice = homeseek_manager::find(
            &session,
            &tiers,
            &tag,
            None,
            &homeseek_manager::BestUtilityPerCost,
            &mut on,
        )
        .await?;
        println!("    -> {}", notice.text);
        if let Some(s) = &notice.sighting {
            println!(
                "       evidence: homeseek/{home}/edge/{}/image/{} (a JPEG with the bounding box)",
                s.node, s.local_id
            );
        }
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

    drop(tokens);
    gateway.stop();
    if let Some(r) = recorder {
        let (n, _) = tokio::task::spawn_blocking(move || r.finish()).await??;
        if let Some(p) = &a.record {
            println!("recorded {n} messages to {}", p.display());
        }
    }
    session.close().await.ok();
    if a.db.is_none() {
        remove_db_files(&temp);
    }
    Ok(())
}
