//! Tier 3 over real processes on loopback: five agents, each in a
//! `homeseek sim` of its own, find the BOOK in LPR-1 together through
//! `homeseek search book`; one of them is killed with `kill -9` mid-search
//! and the others finish; the next request for the book is answered by the
//! store.

mod support;

use std::time::{Duration, Instant};

use homeseek_keyexprs::agents::{AgentCaps, Notice, SearchProgress, SearchState};
use homeseek_keyexprs::keys::{AgentCapsKey, AgentProgressAll, SearchTagKey};
use homeseek_zenoh::query_one;
use support::*;

const T: Duration = Duration::from_secs(10);

const TEAM: [(&str, &str); 5] = [
    ("robot-ubot5", "robot-a"),
    ("ptz-evi-d100@0", "ptz-sw"),
    ("ptz-evi-d100@1", "ptz-se"),
    ("ptz-evi-d100@2", "ptz-nw"),
    ("ptz-evi-d100@3", "ptz-ne"),
];

#[tokio::test(flavor = "multi_thread")]
async fn five_agents_in_five_processes_find_the_book_though_one_is_killed() {
    let dir = TempDir::new("team-search");
    let gw = GatewayProc::start(&dir, "home", free_port(), &dir.path("g.db"));
    let s = session(&[gw.port]).await;
    wait_for_role(&s, "home", "gateway", T).await;
    let truth_path = dir.path("truth.json");
    let mut sims: Vec<Proc> = TEAM
        .iter()
        .enumerate()
        .map(|(i, (file, name))| {
            let mut args = gw.cli_flags();
            args.extend(
                [
                    "sim",
                    "--map",
                    "lpr-1",
                    "--seed",
                    "3",
                    "--speedup",
                    "1",
                    "--agent",
                    &format!("{file}={name}"),
                ]
                .map(String::from),
            );
            // Every process places the book alike (the same seed); one says where.
            if i == 0 {
                args.extend(["--truth-out".into(), truth_path.to_str().unwrap().into()]);
            }
            let refs: Vec<&str> = args.iter().map(String::as_str).collect();
            spawn(&refs, &dir.path(&format!("sim-{name}.log")))
        })
        .collect();
    wait_for_agents(&s, "home", TEAM.len()).await;
    // Where the book is, and who can see it: the victim is an agent whose
    // loss leaves someone who can.
    let until = Instant::now() + Duration::from_secs(60);
    while !truth_path.exists() {
        assert!(Instant::now() < until, "no truth file");
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    let truth: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&truth_path).unwrap()).unwrap();
    let cell = truth[0]["cell"].as_u64().unwrap() as usize;
    let mut sees = Vec::new();
    for (_, name) in TEAM {
        let key = AgentCapsKey::new(id("home"), id(name)).to_string();
        let caps: AgentCaps = query_one(&s, &key, None, T).await.unwrap();
        sees.push(caps.sees(cell));
    }
    // One that sees it too, so that its claims matter.
    let victim = (0..TEAM.len())
        .find(|v| sees[*v] && (0..TEAM.len()).any(|o| o != *v && sees[o]))
        .expect("two agents see the book");
    let victim_name = TEAM[victim].1;
    // Kill the victim once the team is searching (any member's first step).
    let running = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let r2 = running.clone();
    let _watch = homeseek_zenoh::subscribe::<SearchProgress, _>(
        &s,
        &AgentProgressAll::new(id("home")).to_string(),
        std::sync::Arc::new(homeseek_keyexprs::SystemClock),
        move |r| {
            if let homeseek_zenoh::Received::Msg { msg, .. } = r {
                if msg.state == SearchState::Running {
                    r2.store(true, std::sync::atomic::Ordering::SeqCst);
                }
            }
        },
    )
    .await
    .unwrap();
    let out_path = dir.path("search.out");
    let mut args = gw.cli_flags();
    args.extend(["search", "book", "--json", "--wait-s", "300"].map(String::from));
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let mut search = spawn_with_stdout(&refs, &dir.path("search.log"), &out_path);
    let until = Instant::now() + Duration::from_secs(120);
    let mut killed = false;
    while Instant::now() < until {
        if running.load(std::sync::atomic::Ordering::SeqCst) {
            sims[victim].kill9();
            killed = true;
            break;
        }
        if search.child.try_wait().unwrap().is_some() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    let status = search.wait_exit(Duration::from_secs(300));
    let text = std::fs::read_to_string(&out_path).unwrap();
    assert!(status.success(), "{text}\n{}", search.log_text());
    let json_end = text.rfind('}').unwrap() + 1;
    let notice: serde_json::Value = serde_json::from_str(&text[..json_end]).unwrap();
    assert_eq!(notice["found"], true, "{notice}");
    assert_eq!(notice["tier"], 3, "{notice}");
    let by = notice["by"].as_str().unwrap();
    let base = &truth[0]["base_m"];
    let p = &notice["position_m"];
    let d: f64 = (0..3)
        .map(|i| (p[i].as_f64().unwrap() - base[i].as_f64().unwrap()).powi(2))
        .sum::<f64>()
        .sqrt();
    assert!(d < 0.35, "{by} found it {d:.2} m from where it is");
    assert!(killed, "the search ended before the kill");
    assert_ne!(by, victim_name, "a killed agent found nothing");
    // The next request is answered by the store.
    let key = SearchTagKey::new(id("home"), tag("book")).to_string();
    let n: Notice = query_one(&s, &key, None, Duration::from_secs(60))
        .await
        .unwrap();
    assert!(n.found && n.tier == 1, "{n:?}");
    drop(sims);
}
