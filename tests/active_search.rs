//! End to end, Tier 2: a `homeseek gateway`, a `homeseek sim` (the simulated
//! home with its agents) and `homeseek search` as separate processes on
//! loopback; waits are on liveliness tokens and replies.

mod support;

use std::time::{Duration, Instant};

use homeseek_keyexprs::agents::{
    AgentCaps, AgentKind, Notice, SearchAccepted, SearchRequest, StrategyName,
};
use homeseek_keyexprs::keys::{AgentCapsKey, AgentSearchKey, ImageKey, SearchTagKey};
use homeseek_keyexprs::Message;
use homeseek_zenoh::{query_one, query_raw, QueryError};
use support::*;

const T: Duration = Duration::from_secs(10);

fn sim(dir: &TempDir, gw: &GatewayProc, map: &str, extra: &[&str]) -> Proc {
    let mut args: Vec<String> = gw.cli_flags();
    let truth = dir.path(&format!("truth-{map}.json"));
    args.extend(
        [
            "sim",
            "--map",
            &format!("deploy/maps/{map}"),
            "--truth-out",
            truth.to_str().unwrap(),
        ]
        .map(String::from),
    );
    // Flat out, unless the test asks for a speed.
    if !extra.contains(&"--speedup") {
        args.extend(["--speedup".to_string(), "0".to_string()]);
    }
    args.extend(extra.iter().map(|s| s.to_string()));
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    spawn(&refs, &dir.path(&format!("sim-{map}.log")))
}

/// A gateway, a test session on it, and a `homeseek sim` of `map` with `extra` flags.
async fn setup(
    name: &str,
    map: &str,
    extra: &[&str],
    agents: usize,
) -> (TempDir, GatewayProc, zenoh::Session, Proc) {
    let dir = TempDir::new(name);
    let gw = GatewayProc::start(&dir, "home", free_port(), &dir.path("g.db"));
    let s = session(&[gw.port]).await;
    wait_for_role(&s, "home", "gateway", T).await;
    let sim = sim(&dir, &gw, map, extra);
    wait_for_agents(&s, "home", agents).await;
    (dir, gw, s, sim)
}

/// Runs `homeseek ARGS` against the gateway.
fn cli(gw: &GatewayProc, args: &[&str]) -> std::process::Output {
    let mut all = gw.cli_flags();
    all.extend(args.iter().map(|a| a.to_string()));
    let refs: Vec<&str> = all.iter().map(String::as_str).collect();
    run(&refs, None)
}

/// Every valid message published on `key`, as they come.
async fn collect<M: Message + Send + 'static>(
    s: &zenoh::Session,
    key: String,
) -> (
    zenoh::pubsub::Subscriber<()>,
    std::sync::Arc<std::sync::Mutex<Vec<M>>>,
) {
    let got = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
    let g2 = got.clone();
    let sub = homeseek_zenoh::subscribe::<M, _>(
        s,
        &key,
        std::sync::Arc::new(homeseek_keyexprs::SystemClock),
        move |r| {
            if let homeseek_zenoh::Received::Msg { msg, .. } = r {
                g2.lock().unwrap().push(msg);
            }
        },
    )
    .await
    .unwrap();
    (sub, got)
}

fn truth(dir: &TempDir, map: &str) -> [f64; 3] {
    let path = dir.path(&format!("truth-{map}.json"));
    let until = Instant::now() + Duration::from_secs(60);
    while !path.exists() {
        assert!(Instant::now() < until, "no truth file");
        std::thread::sleep(Duration::from_millis(100));
    }
    let v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    let b = &v[0]["base_m"];
    [
        b[0].as_f64().unwrap(),
        b[1].as_f64().unwrap(),
        b[2].as_f64().unwrap(),
    ]
}

fn dist(a: [f64; 3], b: [f64; 3]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
}

async fn search_finds_the_book(map: &str, agents: usize) {
    let (dir, gw, s, _sim) = setup(&format!("active-{map}"), map, &["--seed", "3"], agents).await;
    let truth = truth(&dir, map);
    let jpg = dir.path("book.jpg");
    let out = cli(
        &gw,
        &[
            "search",
            "book",
            "--json",
            "--wait-s",
            "300",
            "--save-image",
            jpg.to_str().unwrap(),
        ],
    );
    let text = stdout(&out);
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let json_end = text.rfind('}').unwrap() + 1;
    let notice: serde_json::Value = serde_json::from_str(&text[..json_end]).unwrap();
    assert_eq!(notice["found"], true, "{notice}");
    // Every agent that can help searches, as a team (tier 3).
    assert_eq!(notice["tier"], 3, "{notice}");
    let p = &notice["position_m"];
    let at = [
        p[0].as_f64().unwrap(),
        p[1].as_f64().unwrap(),
        p[2].as_f64().unwrap(),
    ];
    assert!(dist(at, truth) < 0.35, "found at {at:?}, truth {truth:?}");
    let jpeg = std::fs::read(&jpg).unwrap();
    assert_eq!(&jpeg[..3], &[0xFF, 0xD8, 0xFF], "evidence is a JPEG");
    // The find is now a sighting in the store: the request key answers from Tier 1.
    let key = SearchTagKey::new(id("home"), tag("book")).to_string();
    let n: Notice = query_one(&s, &key, None, Duration::from_secs(60))
        .await
        .unwrap();
    assert!(
        n.found && n.tier == 1 && n.by.as_deref() == Some("store"),
        "{n:?}"
    );
    // The saved image is the evidence its finder serves for the find the
    // search announced. (Two agents of a team may both confirm the book
    // before the first's find stops the other: the store then answers
    // with the later find, whose evidence is its own.)
    let found = &notice["sighting"];
    let image = ImageKey::new(
        id("home"),
        id(found["node"].as_str().unwrap()),
        found["local_id"].as_u64().unwrap(),
    )
    .to_string();
    let replies = query_raw(&s, &image, None, T).await.unwrap();
    let (_, bytes) = replies.into_iter().next().unwrap().unwrap();
    assert_eq!(bytes, jpeg);
    let sighting = n.sighting.unwrap();
    let stored = ImageKey::new(id("home"), sighting.node, sighting.local_id).to_string();
    let replies = query_raw(&s, &stored, None, T).await.unwrap();
    let (_, bytes) = replies.into_iter().next().unwrap().unwrap();
    assert_eq!(
        &bytes[..3],
        &[0xFF, 0xD8, 0xFF],
        "the stored find's evidence is a JPEG"
    );
    // A bad parameter on the request key is refused by name.
    let e = query_one::<Notice>(&s, &format!("{key}?stale_s=-1"), None, T)
        .await
        .unwrap_err();
    assert!(
        matches!(&e, QueryError::Remote(r) if r.param.as_deref() == Some("stale_s")),
        "{e}"
    );
    // As on every queryable: a repeated parameter is refused, zenoh's `_` ones are not.
    let e = query_one::<Notice>(&s, &format!("{key}?stale_s=1;stale_s=2"), None, T)
        .await
        .unwrap_err();
    assert!(
        matches!(&e, QueryError::Remote(r) if r.reason.contains("twice")),
        "{e}"
    );
    let n: Notice = query_one(
        &s,
        &format!("{key}?_trace=1"),
        None,
        Duration::from_secs(60),
    )
    .await
    .unwrap();
    assert_eq!(n.tier, 1);
}

#[tokio::test(flavor = "multi_thread")]
async fn search_finds_the_book_in_lpr1_by_active_search_then_the_store_answers() {
    search_finds_the_book("lpr-1.toml", 5).await;
}

#[tokio::test(flavor = "multi_thread")]
async fn search_finds_the_book_in_the_two_room_flat() {
    search_finds_the_book("flat-2room.toml", 2).await;
}

fn request(dry_run: bool, class: &str) -> SearchRequest {
    SearchRequest {
        search_id: 42,
        tag: tag("book"),
        class: tag(class),
        history: Vec::new(),
        strategy: StrategyName::S2,
        limit_s: 600.0,
        dry_run,
        no_limits: false,
        stamp_ns: homeseek_keyexprs::Clock::now_ns(&homeseek_keyexprs::SystemClock),
        owner: None,
        wait_s: Some(120.0),
    }
}

#[tokio::test(flavor = "multi_thread")]
async fn agents_describe_themselves_and_refuse_bad_requests_by_name() {
    let (_dir, gw, s, _sim) = setup(
        "agent-caps",
        "flat-2room.toml",
        // A home (seed 4) whose book the robot does not see at its first
        // look: it misses, reads RFID, and only then finds it.
        &[
            "--agent",
            "deploy/agents/robot-ubot5.toml@1.5,2.8",
            "--seed",
            "4",
        ],
        1,
    )
    .await;
    let alive = wait_for_agents(&s, "home", 1).await;
    assert_eq!(alive, vec!["homeseek/home/agents/robot-ubot5".to_string()]);
    let caps: AgentCaps = query_one(
        &s,
        &AgentCapsKey::new(id("home"), id("robot-ubot5")).to_string(),
        None,
        T,
    )
    .await
    .unwrap();
    assert_eq!(caps.kind, AgentKind::Robot);
    assert!(caps.sensors.contains(&"rfid".to_string()));
    assert!(caps.speed_m_s > 0.0 && caps.speed_m_s <= 1.0);
    let seen = (0..caps.cells() as usize).filter(|i| caps.sees(*i)).count();
    assert!(
        seen > 100 && (seen as u64) < caps.cells(),
        "{seen} of {}",
        caps.cells()
    );
    let key = AgentSearchKey::new(id("home"), id("robot-ubot5")).to_string();
    for (payload, code) in [
        (b"garbage".to_vec(), "bad_payload"),
        (Vec::new(), "bad_payload"),
        (request(true, "unicorn").encode(), "unknown_class"),
    ] {
        let e = query_one::<SearchAccepted>(&s, &key, Some(payload), T)
            .await
            .unwrap_err();
        assert!(
            matches!(&e, QueryError::Remote(r) if r.error == code),
            "{code}: {e}"
        );
    }
    // Still serving, and a dry run is an offer, not a search.
    let offer: SearchAccepted = query_one(&s, &key, Some(request(true, "book").encode()), T)
        .await
        .unwrap();
    assert!(!offer.started);
    assert!(
        offer.visible_mass > 0.1 && offer.visible_mass <= 1.0,
        "{offer:?}"
    );
    assert!(offer.utility_per_s > 0.0);
    let caps2: AgentCaps = query_one(
        &s,
        &AgentCapsKey::new(id("home"), id("robot-ubot5")).to_string(),
        None,
        T,
    )
    .await
    .unwrap();
    assert!(!caps2.busy);
    let nodes = stdout(&cli(&gw, &["nodes"]));
    assert!(
        nodes.contains("agent      robot-ubot5 (robot, camera+depth+rfid, map flat-2room, idle)"),
        "{nodes}"
    );
    // The robot's RFID reader publishes each round while it searches.
    let (_sub, rounds) = collect::<homeseek_keyexprs::agents::TagReads>(
        &s,
        homeseek_keyexprs::keys::AgentRfidKey::new(id("home"), id("robot-ubot5")).to_string(),
    )
    .await;
    let out = cli(&gw, &["search", "book", "--wait-s", "300"]);
    assert!(out.status.success(), "{}", stdout(&out));
    assert!(stdout(&out).contains("robot-ubot5"), "{}", stdout(&out));
    let rounds = rounds.lock().unwrap();
    assert!(
        !rounds.is_empty(),
        "no RFID rounds published: {}",
        stdout(&out)
    );
    assert!(rounds.iter().all(|r| r.reader.as_str() == "robot-ubot5"));
}

/// A map whose one camera mount is inside a pillar: its agent sees nothing.
const BLIND_MAP: &str = "tests/data/blind-map.toml";

#[tokio::test(flavor = "multi_thread")]
async fn an_agent_that_sees_nothing_says_so_and_the_search_reports_it() {
    let dir = TempDir::new("agent-blind");
    let gw = GatewayProc::start(&dir, "home", free_port(), &dir.path("g.db"));
    let s = session(&[gw.port]).await;
    wait_for_role(&s, "home", "gateway", T).await;
    let _sim = spawn_sim(
        &dir,
        &gw,
        &[
            "--map",
            BLIND_MAP,
            "--agent",
            "deploy/agents/ptz-evi-d100.toml@0",
            "--speedup",
            "0",
        ],
    );
    wait_for_agents(&s, "home", 1).await;
    let key = AgentSearchKey::new(id("home"), id("ptz-evi-d100")).to_string();
    let offer: SearchAccepted = query_one(&s, &key, Some(request(false, "book").encode()), T)
        .await
        .unwrap();
    assert_eq!(offer.visible_mass, 0.0);
    assert!(!offer.started);
    let out = cli(&gw, &["search", "book"]);
    assert_eq!(out.status.code(), Some(3), "not found is exit code 3");
    assert!(
        stdout(&out).contains("can see any place"),
        "{}",
        stdout(&out)
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn a_ptz_agent_drives_its_head_over_visca_while_it_searches() {
    let (_dir, gw, s, _sim) = setup(
        "agent-visca",
        "flat-2room.toml",
        &["--agent", "deploy/agents/ptz-evi-d100.toml@0", "--visca"],
        1,
    )
    .await;
    let (_sub, steps) = collect::<homeseek_keyexprs::agents::SearchProgress>(
        &s,
        homeseek_keyexprs::keys::AgentProgressKey::new(id("home"), id("ptz-evi-d100")).to_string(),
    )
    .await;
    let out = cli(&gw, &["search", "book", "--wait-s", "300"]);
    assert!(
        matches!(out.status.code(), Some(0) | Some(3)),
        "{}",
        stdout(&out)
    );
    let details: Vec<String> = steps
        .lock()
        .unwrap()
        .iter()
        .map(|p| p.detail.clone())
        .collect();
    assert!(
        details.iter().any(|d| d.contains("head at pan")),
        "no step reported the VISCA head's position: {details:?}"
    );
}

/// A stale sighting does not answer, but it shapes the prior: the search
/// escalates and, with a history kernel where the book really lies, the
/// agent goes there first.
#[tokio::test(flavor = "multi_thread")]
async fn a_stale_sighting_escalates_and_its_history_guides_the_search() {
    let (dir, gw, s, _sim) = setup(
        "active-history",
        "lpr-1.toml",
        &[
            "--seed",
            "1",
            "--agent",
            "deploy/agents/robot-ubot5.toml@6.0,3.0",
        ],
        1,
    )
    .await;
    let truth = truth(&dir, "lpr-1.toml");
    // A camera saw the book there two days ago.
    let two_days_ns = 2 * 86_400 * 1_000_000_000u64;
    let old = homeseek_keyexprs::Clock::now_ns(&homeseek_keyexprs::SystemClock) - two_days_ns;
    let e = sighting(
        "cam-1",
        1,
        old,
        homeseek_keyexprs::EventKind::Placed,
        &["book"],
        Some(truth),
    );
    homeseek_zenoh::publish(
        &s,
        &homeseek_keyexprs::keys::EdgeEventKey::new(id("home"), id("cam-1")).to_string(),
        &e,
    )
    .await
    .unwrap();
    wait_stats(&s, "home", "the old sighting", |st| st.events >= 1).await;
    let out = cli(
        &gw,
        &["search", "book", "--stale-s", "3600", "--wait-s", "300"],
    );
    let text = stdout(&out);
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("tier 2"),
        "a two-day-old sighting is stale: {text}"
    );
    let looks: u64 = text
        .split(" look")
        .next()
        .and_then(|h| h.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no look count in {text}"));
    assert!(
        looks <= 3,
        "the history kernel should lead it straight there: {text}"
    );
}

/// Regression: after a node reported the book taken away, `get book` gave an
/// older sighting as if it were where the book is. The answer now says what
/// happened since, `search` does not take it as fact, and `search --look`
/// looks again whatever the store says.
#[tokio::test(flavor = "multi_thread")]
async fn regression_an_answer_older_than_a_take_is_said_as_old_and_searched_again() {
    let (dir, gw, s, _sim) = setup(
        "active-taken-since",
        "lpr-1.toml",
        &[
            "--seed",
            "1",
            "--agent",
            "deploy/agents/robot-ubot5.toml@6.0,3.0",
        ],
        1,
    )
    .await;
    let truth = truth(&dir, "lpr-1.toml");
    let now = homeseek_keyexprs::Clock::now_ns(&homeseek_keyexprs::SystemClock);
    let min = 60 * 1_000_000_000u64;
    use homeseek_keyexprs::EventKind::{Placed, Taken};
    let elsewhere = Some([truth[0] + 1.5, truth[1], truth[2]]);
    for e in [
        sighting("cam-1", 1, now - 30 * min, Placed, &["book"], Some(truth)),
        sighting("cam-2", 1, now - 20 * min, Placed, &["book"], elsewhere),
        sighting("cam-2", 2, now - 10 * min, Taken, &["book"], elsewhere),
    ] {
        let node = e.node.clone();
        homeseek_zenoh::publish(
            &s,
            &homeseek_keyexprs::keys::EdgeEventKey::new(id("home"), node).to_string(),
            &e,
        )
        .await
        .unwrap();
    }
    wait_stats(&s, "home", "the three sightings", |st| st.events >= 3).await;
    let out = cli(&gw, &["get", "book"]);
    let text = stdout(&out);
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("30 minutes ago")
            && text.contains("but cam-2 saw it taken away")
            && text.contains("10 minutes ago, so it may not be there now"),
        "{text}"
    );
    let out = cli(&gw, &["search", "book", "--wait-s", "300"]);
    let text = format!("{}{}", stdout(&out), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("it was seen taken away") && text.contains("escalating to tier 2"),
        "a sighting older than a take is not an answer: {text}"
    );
    // The search's own sighting is fresh, and still `--look` looks again.
    let out = cli(&gw, &["search", "book", "--look", "--wait-s", "300"]);
    let text = format!("{}{}", stdout(&out), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains("asked to look again now") && text.contains("escalating to tier 2"),
        "{text}"
    );
}

/// Regression: the capabilities queryable waited on the agent that a running
/// search holds, so it did not answer (nor say `busy`) until the search ended.
#[tokio::test(flavor = "multi_thread")]
async fn caps_blocked_until_a_running_search_ended() {
    let (_dir, _gw, s, _sim) = setup(
        "agent-busy",
        "flat-2room.toml",
        &[
            "--agent",
            "deploy/agents/robot-ubot5.toml@1.5,2.8",
            "--speedup",
            "1",
            "--place",
            "cup",
        ],
        1,
    )
    .await;
    let key = AgentSearchKey::new(id("home"), id("robot-ubot5")).to_string();
    // A book that is not there: the search runs for a long while in real time.
    let offer: SearchAccepted = query_one(&s, &key, Some(request(false, "book").encode()), T)
        .await
        .unwrap();
    assert!(offer.started);
    let caps: AgentCaps = query_one(
        &s,
        &AgentCapsKey::new(id("home"), id("robot-ubot5")).to_string(),
        None,
        Duration::from_secs(3),
    )
    .await
    .unwrap();
    assert!(caps.busy);
    let e = query_one::<SearchAccepted>(&s, &key, Some(request(true, "book").encode()), T)
        .await
        .unwrap_err();
    assert!(
        matches!(&e, QueryError::Remote(r) if r.error == "busy"),
        "{e}"
    );
}
