//! Team search's faults over real processes on loopback (issue 12, section
//! 4): two agents, each a `homeseek sim` in a zenoh namespace of its own,
//! reach the home and each other only through a relay (`support::relay`)
//! that can drop, copy and delay every session message between them.
//!
//! - The relay copies and delays their intents and looks (past the intents'
//!   lapse, so they come out of order): each agent's belief at the end is
//!   its start fused with the looks it took in, in order, to 1e-9; garbage,
//!   wrong versions and out-of-range fields on every session key the agents
//!   read are counted under their key and reason and dropped, and the team
//!   still finds the book.
//! - A partition of 30 s between the two, healed: both go on searching
//!   through it, each fills the gap in the other's looks from the session's
//!   log once it hears past it, and the session ends once.
//!
//! Each agent writes its fused belief and every look it fused at the end of
//! the search (`homeseek sim --belief-out`), and the test fuses those looks
//! again in order; each keeps what it learned of its team (`--state-dir`).

mod support;

use std::collections::{BTreeMap, BTreeSet};
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use homeseek_agent::BeliefDump;
use homeseek_keyexprs::agents::{SearchProgress, SearchState};
use homeseek_keyexprs::keys::AgentProgressAll;
use homeseek_keyexprs::team::{AgentPose, TeamIntent, TeamLeave, TeamLook};
use homeseek_keyexprs::{Message, SystemClock};
use homeseek_search::belief::Belief;
use homeseek_search::grid::Grid;
use homeseek_search::look::Scene;
use homeseek_search::map::HomeMap;
use homeseek_search::team::Team;
use homeseek_zenoh::{cbor_encoding, Received};
use rand::{RngExt, SeedableRng};
use rand_xoshiro::Xoshiro256PlusPlus;
use support::relay::{pass, Hop, Policy, Relay};
use support::*;

/// The two agents: (agent file, id, namespace).
const TEAM: [(&str, &str, &str); 2] = [
    ("robot-ubot5", "robot-a", "na"),
    ("ptz-evi-d100@1", "ptz-se", "nb"),
];

/// The placement's seed (the same in both processes).
const SEED: &str = "6";

/// The session's messages between agents (not progress, not the log).
fn session_message(key: &str) -> bool {
    let parts: Vec<&str> = key.split('/').collect();
    parts.len() == 6
        && parts[2] == "search"
        && matches!(parts[4], "poim" | "orm" | "leave" | "pose" | "belief")
}

/// The home, the relay and the two agents' processes.
struct Rig {
    dir: TempDir,
    gw: GatewayProc,
    s: zenoh::Session,
    relay: Relay,
    _sims: Vec<Proc>,
    /// Every progress heard, with when.
    progress: Arc<Mutex<Vec<(Instant, SearchProgress)>>>,
    /// Every look as it left its agent, with when.
    sent: Arc<Mutex<Vec<(Instant, TeamLook)>>>,
    _subs: Vec<zenoh::pubsub::Subscriber<()>>,
}

impl Rig {
    /// `place`: what the simulated home holds (the book is searched for).
    async fn start(name: &str, policy: Policy, place: &str) -> Rig {
        let dir = TempDir::new(name);
        let gw = GatewayProc::start(&dir, "home", free_port(), &dir.path("g.db"));
        let s = session(&[gw.port]).await;
        wait_for_role(&s, "home", "gateway", Duration::from_secs(10)).await;
        let namespaces: Vec<&str> = TEAM.iter().map(|t| t.2).collect();
        // A session of its own: it forwards what others put, the test's too.
        let relay = Relay::start(&session(&[gw.port]).await, &namespaces, policy).await;
        let progress: Arc<Mutex<Vec<(Instant, SearchProgress)>>> = Arc::default();
        let p2 = progress.clone();
        let mut subs = vec![homeseek_zenoh::subscribe::<SearchProgress, _>(
            &s,
            &AgentProgressAll::new(id("home")).to_string(),
            Arc::new(SystemClock),
            move |r| {
                if let Received::Msg { msg, .. } = r {
                    p2.lock().unwrap().push((Instant::now(), msg));
                }
            },
        )
        .await
        .unwrap()];
        let sent: Arc<Mutex<Vec<(Instant, TeamLook)>>> = Arc::default();
        for (_, _, ns) in TEAM {
            let sent = sent.clone();
            subs.push(
                homeseek_zenoh::subscribe::<TeamLook, _>(
                    &s,
                    &format!("{ns}/homeseek/home/search/*/orm/*"),
                    Arc::new(SystemClock),
                    move |r| {
                        if let Received::Msg { msg, .. } = r {
                            sent.lock().unwrap().push((Instant::now(), msg));
                        }
                    },
                )
                .await
                .unwrap(),
            );
        }
        let beliefs = dir.path("beliefs");
        let states = dir.path("state");
        let sims = TEAM
            .iter()
            .map(|(file, agent, ns)| {
                let config = dir.path(&format!("{ns}.json5"));
                std::fs::write(
                    &config,
                    format!(
                        "{{ namespace: \"{ns}\", listen: {{ endpoints: [\"tcp/127.0.0.1:0\"] }} }}"
                    ),
                )
                .unwrap();
                let mut args = gw.cli_flags();
                args.extend([
                    "--config".into(),
                    config.to_str().unwrap().into(),
                    "sim".into(),
                    "--map".into(),
                    "lpr-1".into(),
                    "--seed".into(),
                    SEED.into(),
                    "--speedup".into(),
                    "1".into(),
                    "--place".into(),
                    place.into(),
                    "--agent".into(),
                    format!("{file}={agent}"),
                    "--belief-out".into(),
                    beliefs.to_str().unwrap().into(),
                    "--state-dir".into(),
                    states.to_str().unwrap().into(),
                ]);
                let refs: Vec<&str> = args.iter().map(String::as_str).collect();
                spawn(&refs, &dir.path(&format!("sim-{agent}.log")))
            })
            .collect();
        // Their tokens reach the home through the relay.
        wait_for_agents(&s, "home", TEAM.len()).await;
        Rig {
            dir,
            gw,
            s,
            relay,
            _sims: sims,
            progress,
            sent,
            _subs: subs,
        }
    }

    fn search(&self, extra: &[&str]) -> Proc {
        let mut args = self.gw.cli_flags();
        args.extend(["search", "book", "--json", "--wait-s", "400"].map(String::from));
        args.extend(extra.iter().map(|a| a.to_string()));
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        spawn_with_stdout(
            &refs,
            &self.dir.path("search.log"),
            &self.dir.path("search.out"),
        )
    }

    /// The search's id, once an agent is searching.
    async fn running(&self, within: Duration) -> u64 {
        let until = Instant::now() + within;
        loop {
            if let Some((_, p)) = self
                .progress
                .lock()
                .unwrap()
                .iter()
                .find(|(_, p)| p.state == SearchState::Running)
            {
                return p.search_id;
            }
            assert!(Instant::now() < until, "no agent started searching");
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    /// The notice `homeseek search` printed, once it ended (it exits with
    /// success only for a find).
    fn notice(&self, search: &mut Proc, found: bool) -> serde_json::Value {
        let status = search.wait_exit(Duration::from_secs(400));
        let text = std::fs::read_to_string(self.dir.path("search.out")).unwrap();
        assert_eq!(status.success(), found, "{text}\n{}", search.log_text());
        let end = text.rfind('}').unwrap() + 1;
        let notice: serde_json::Value = serde_json::from_str(&text[..end]).unwrap();
        assert_eq!(notice["found"], found, "{notice}");
        notice
    }

    /// Each agent's belief dump of the search.
    async fn dumps(&self, search_id: u64) -> Vec<BeliefDump> {
        let mut out = Vec::new();
        for (_, agent, _) in TEAM {
            let path = BeliefDump::path(&self.dir.path("beliefs"), agent, search_id);
            let until = Instant::now() + Duration::from_secs(60);
            while !path.exists() {
                assert!(Instant::now() < until, "{agent} wrote no belief");
                tokio::time::sleep(Duration::from_millis(50)).await;
            }
            out.push(serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap());
        }
        out
    }

    /// Each agent's final progresses of the search so far.
    fn ends(&self, search_id: u64) -> BTreeMap<String, Vec<(Instant, SearchState)>> {
        let mut ends: BTreeMap<String, Vec<(Instant, SearchState)>> = BTreeMap::new();
        for (at, p) in self.progress.lock().unwrap().iter() {
            if p.search_id == search_id && p.state != SearchState::Running {
                ends.entry(p.agent.to_string())
                    .or_default()
                    .push((*at, p.state));
            }
        }
        ends
    }

    /// The session ended once: one final progress from each agent (the
    /// teammates of the finder end as it is confirmed, shortly after).
    async fn ended_once(&self, search_id: u64) -> BTreeMap<String, (Instant, SearchState)> {
        let until = Instant::now() + Duration::from_secs(60);
        while self.ends(search_id).len() < TEAM.len() {
            assert!(
                Instant::now() < until,
                "not every agent ended: {:?}",
                self.ends(search_id)
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        // Their beliefs are written just before their final progress.
        let _ = self.dumps(search_id).await;
        let ends = self.ends(search_id);
        for (_, agent, _) in TEAM {
            let e = ends.get(agent).map(Vec::as_slice).unwrap_or_default();
            assert_eq!(e.len(), 1, "{agent} ended {} times: {e:?}", e.len());
        }
        ends.into_iter().map(|(a, e)| (a, e[0])).collect()
    }
}

/// Fuses the dump's looks again, ordered by agent and sequence number,
/// into its starting belief: the belief it ended with, to 1e-9.
fn check_in_order(d: &BeliefDump, grid: &Grid, scene: &Scene) {
    assert_eq!(d.cells, grid.len(), "{}: another grid", d.agent);
    let mut looks: Vec<&TeamLook> = d.looks.iter().collect();
    looks.sort_by(|a, b| (a.agent.as_str(), a.seq).cmp(&(b.agent.as_str(), b.seq)));
    let fused: BTreeSet<(String, u64)> =
        looks.iter().map(|l| (l.agent.to_string(), l.seq)).collect();
    assert_eq!(fused.len(), looks.len(), "{}: a look fused twice", d.agent);
    let mut t = Team::new(
        "checker",
        Belief::new(&d.initial_pdf, &vec![true; grid.len()]).unwrap(),
    );
    for l in looks {
        t.fuse(grid, scene, &homeseek_agent::look_report(l, grid).unwrap());
    }
    let worst = t
        .belief()
        .pdf()
        .iter()
        .zip(&d.pdf)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(
        worst < 1e-9,
        "{}: its belief differs from the in-order fusion by {worst}",
        d.agent
    );
    assert!(
        (t.belief().residual() - d.residual).abs() < 1e-9,
        "{}: residual {} against {} in order",
        d.agent,
        d.residual,
        t.belief().residual()
    );
}

fn lpr1() -> (Grid, Scene) {
    let map = HomeMap::load(Path::new("deploy/maps/lpr-1.toml")).unwrap();
    let grid = Grid::new(&map, 0.05).unwrap();
    let scene = Scene::new(&grid, &map, &vec![true; map.lights.len()]);
    (grid, scene)
}

/// Bad messages [`garbage`] puts on each session key.
const GARBAGE_PER_KEY: u64 = 4;

/// Garbage on each session key an agent reads, from a sender `junk`: not
/// CBOR, a wrong version, a field out of range, and a payload that names
/// another agent than its key ([`GARBAGE_PER_KEY`] each).
async fn garbage(s: &zenoh::Session, search_id: u64, template: &TeamLook) {
    let at = |kind: &str| format!("homeseek/home/search/{search_id}/{kind}/junk");
    let put = |key: String, bytes: Vec<u8>| async move {
        s.put(key, bytes).encoding(cbor_encoding()).await.unwrap();
    };
    let mut look = template.clone();
    look.agent = id("junk");
    let intent = TeamIntent {
        search_id,
        agent: id("junk"),
        seq: 1,
        stamp_ns: look.stamp_ns,
        view: look.view,
        detection: look.detection,
        for_s: 1.0,
    };
    let leave = TeamLeave {
        search_id,
        agent: id("junk"),
        stamp_ns: look.stamp_ns,
        reason: "testing".into(),
    };
    let pose = AgentPose {
        search_id,
        agent: id("junk"),
        stamp_ns: look.stamp_ns,
        position_m: [1.0, 1.0, 0.0],
        radius_m: 0.2,
    };
    for kind in ["poim", "orm", "leave", "pose"] {
        put(at(kind), b"\xff\x00garbage".to_vec()).await;
        // {"v": 99}
        put(at(kind), vec![0xa1, 0x61, b'v', 0x18, 99]).await;
    }
    // Out of range.
    let mut far = intent.clone();
    far.for_s = 1e6;
    put(at("poim"), far.encode()).await;
    let mut far = look.clone();
    far.view.zoom01 = 7.5;
    put(at("orm"), far.encode()).await;
    let mut far = leave.clone();
    far.reason = "x".repeat(300);
    put(at("leave"), far.encode()).await;
    let mut far = pose.clone();
    far.radius_m = 9.0;
    put(at("pose"), far.encode()).await;
    // Another agent than the key's.
    let mut other = intent;
    other.agent = id("someone-else");
    put(at("poim"), other.encode()).await;
    look.agent = id("someone-else");
    put(at("orm"), look.encode()).await;
    let mut other = leave;
    other.agent = id("someone-else");
    put(at("leave"), other.encode()).await;
    let mut other = pose;
    other.agent = id("someone-else");
    put(at("pose"), other.encode()).await;
}

#[tokio::test(flavor = "multi_thread")]
async fn looks_copied_delayed_and_reordered_fuse_to_the_in_order_belief_and_garbage_is_dropped() {
    // Every intent and look between the two: one to three copies, each
    // delayed up to 5 s (an intent lapses 2 s after its look is due).
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(12);
    let policy: Policy = Box::new(move |h: &Hop| {
        let kind = h.key.split('/').nth(4).unwrap_or_default();
        if session_message(h.key) && matches!(kind, "poim" | "orm") {
            (0..rng.random_range(1..=3usize))
                .map(|_| Duration::from_millis(rng.random_range(0..5000u64)))
                .collect()
        } else {
            vec![Duration::ZERO]
        }
    });
    let rig = Rig::start("team-relay", policy, "book").await;
    let mut search = rig.search(&[]);
    let search_id = rig.running(Duration::from_secs(120)).await;
    // Garbage once a look has gone (a template for well-formed ones).
    let until = Instant::now() + Duration::from_secs(60);
    let template = loop {
        if let Some((_, l)) = rig.sent.lock().unwrap().first() {
            break l.clone();
        }
        assert!(Instant::now() < until, "no look was sent");
        tokio::time::sleep(Duration::from_millis(20)).await;
    };
    garbage(&rig.s, search_id, &template).await;
    let notice = rig.notice(&mut search, true);
    eprintln!("{notice}");
    assert_eq!(notice["tier"], 3, "{notice}");
    rig.ended_once(search_id).await;
    let stats = rig.relay.stats();
    eprintln!("relay: {stats:?}");
    assert!(
        stats.duplicated > 0 && stats.reordered > 0,
        "the relay neither copied nor reordered: {stats:?}"
    );
    let (grid, scene) = lpr1();
    let dumps = rig.dumps(search_id).await;
    for d in &dumps {
        eprintln!(
            "{}: {} looks fused, {} heard twice, {} log fetches, {} missing, {} dropped",
            d.agent,
            d.looks.len(),
            d.duplicates,
            d.log_fetches,
            d.missing,
            d.dropped.values().sum::<u64>()
        );
        check_in_order(d, &grid, &scene);
        let mates = d
            .looks
            .iter()
            .filter(|l| l.agent.as_str() != d.agent)
            .count();
        assert!(mates > 0, "{}: fused none of its teammate's looks", d.agent);
        // Garbage: counted under its key and reason, dropped.
        for kind in ["poim", "orm", "leave", "pose"] {
            let prefix = format!("homeseek/home/search/{search_id}/{kind}: ");
            let reasons: Vec<(&String, &u64)> = d
                .dropped
                .iter()
                .filter(|(k, _)| k.starts_with(&prefix))
                .collect();
            let n: u64 = reasons.iter().map(|(_, n)| **n).sum();
            assert!(
                n >= GARBAGE_PER_KEY && reasons.len() >= 3,
                "{}: garbage on {kind}: {reasons:?}",
                d.agent
            );
        }
    }
    assert!(
        dumps.iter().map(|d| d.duplicates).sum::<u64>() > 0,
        "no agent heard a look twice"
    );
    // Each learned where both looked (section 6.2), kept for its next search.
    for (_, agent, _) in TEAM {
        let l =
            homeseek_agent::learned::load(&rig.dir.path("state"), agent, "lpr-1", &grid).unwrap();
        assert_eq!(l.searches, 1, "{agent}");
        assert!(
            TEAM.iter().all(|t| l.reach.contains_key(t.1)),
            "{agent} learned the reach of {:?}",
            l.reach.keys().collect::<Vec<_>>()
        );
    }
    // ... and says so in `homeseek nodes` (its AgentCaps).
    let mut args = rig.gw.cli_flags();
    args.push("nodes".into());
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let nodes = stdout(&run(&refs, None));
    let mut names: Vec<&str> = TEAM.iter().map(|t| t.1).collect();
    names.sort_unstable();
    let learned = format!(
        "learned from 1 search where {} and {} look",
        names[0], names[1]
    );
    for (_, agent, _) in TEAM {
        assert!(
            nodes
                .lines()
                .any(|l| l.contains(&format!(" {agent} (")) && l.contains(&learned)),
            "{agent}: {learned}\n{nodes}"
        );
    }
    // A request may ask them to plan without those limits: they do, and
    // still learn from the search.
    let mut again = rig.search(&["--look", "--no-limits", "--limit-s", "20"]);
    again.wait_exit(Duration::from_secs(400));
    for (_, agent, _) in TEAM {
        let log = std::fs::read_to_string(rig.dir.path(&format!("sim-{agent}.log"))).unwrap();
        assert!(
            log.contains("planning without its teammates' limits learned in 1 search, as asked"),
            "{agent}:\n{log}"
        );
        let path = homeseek_agent::learned::path(&rig.dir.path("state"), agent, "lpr-1", &grid);
        let until = Instant::now() + Duration::from_secs(60);
        loop {
            let l = homeseek_agent::learned::load(&rig.dir.path("state"), agent, "lpr-1", &grid)
                .unwrap();
            if l.searches == 2 {
                break;
            }
            assert!(
                Instant::now() < until,
                "{} not learned from again",
                path.display()
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn a_partition_of_30_s_between_two_agents_heals_and_the_session_ends_once() {
    let cut = Arc::new(AtomicBool::new(false));
    let cut2 = cut.clone();
    let policy: Policy = Box::new(move |h: &Hop| {
        if cut2.load(Ordering::SeqCst) && session_message(h.key) {
            Vec::new()
        } else {
            vec![Duration::ZERO]
        }
    });
    // The book is not in the home (it went out with someone): the team
    // searches until its time runs out, so the partition always falls
    // mid-search.
    let rig = Rig::start("team-partition", policy, "cup").await;
    let mut search = rig.search(&["--limit-s", "75"]);
    let search_id = rig.running(Duration::from_secs(120)).await;
    cut.store(true, Ordering::SeqCst);
    let cut_at = Instant::now();
    let healed_at = cut_at + Duration::from_secs(30);
    while Instant::now() < healed_at {
        assert!(
            search.child.try_wait().unwrap().is_none(),
            "the search ended during the partition: {}\n{}",
            std::fs::read_to_string(rig.dir.path("search.out")).unwrap_or_default(),
            search.log_text()
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    cut.store(false, Ordering::SeqCst);
    rig.relay.set_policy(pass());
    let dropped = rig.relay.stats().dropped;
    assert!(dropped > 0, "the partition cut nothing");
    let notice = rig.notice(&mut search, false);
    assert_eq!(notice["tier"], 3, "{notice}");
    let ends = rig.ended_once(search_id).await;
    // Both went on searching through the partition: neither ended in it,
    // both took looks after it (a robot's step can take half a minute),
    // and the camera, a look a second, looked on all through it.
    let progress = rig.progress.lock().unwrap().clone();
    let sent = rig.sent.lock().unwrap().clone();
    for (_, agent, _) in TEAM {
        assert!(
            ends[agent].0 > healed_at,
            "{agent} ended in the partition: {:?}",
            ends[agent]
        );
        let after = sent
            .iter()
            .any(|(at, l)| l.agent.as_str() == agent && *at > healed_at);
        assert!(after, "{agent} took no look after the partition");
    }
    let camera = TEAM[1].1;
    let during = progress
        .iter()
        .filter(|(at, p)| {
            p.agent.as_str() == camera
                && p.state == SearchState::Running
                && *at > cut_at + Duration::from_secs(5)
                && *at < healed_at
        })
        .count();
    assert!(
        during > 10,
        "{camera} looked {during} times in the partition"
    );
    // Whoever searched on after the heal, and heard its teammate there,
    // filled the gap from the log: every look its teammate took before
    // the heal is in its belief, each once.
    let dumps = rig.dumps(search_id).await;
    let (grid, scene) = lpr1();
    let mut filled = 0;
    for d in &dumps {
        eprintln!(
            "{}: ended {:?}, {} looks fused, {} log fetches, {} missing",
            d.agent,
            ends[&d.agent].1,
            d.looks.len(),
            d.log_fetches,
            d.missing
        );
        check_in_order(d, &grid, &scene);
        let fused: BTreeSet<(String, u64)> = d
            .looks
            .iter()
            .map(|l| (l.agent.to_string(), l.seq))
            .collect();
        let mate_after_heal = sent.iter().any(|(at, l)| {
            l.agent.as_str() != d.agent
                && *at > healed_at + Duration::from_secs(1)
                && *at + Duration::from_secs(3) < ends[&d.agent].0
        });
        if !mate_after_heal {
            continue;
        }
        let lost: Vec<u64> = sent
            .iter()
            .filter(|(at, l)| l.agent.as_str() != d.agent && *at < healed_at)
            .filter(|(_, l)| !fused.contains(&(l.agent.to_string(), l.seq)))
            .map(|(_, l)| l.seq)
            .collect();
        assert!(
            lost.is_empty(),
            "{}: teammate's looks {lost:?} of the partition never fused",
            d.agent
        );
        assert!(d.log_fetches >= 2, "{}: never asked the log again", d.agent);
        filled += 1;
    }
    assert!(filled > 0, "no agent searched on after the heal: {ends:?}");
}
