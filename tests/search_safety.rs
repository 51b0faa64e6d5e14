//! End to end: a stopped search stops its robot. A
//! `homeseek gateway`, a `homeseek sim` whose robot searches for a book that
//! is not there (so the search would run for many minutes), and `homeseek
//! search` as separate processes on loopback. Each way of stopping — Ctrl-C,
//! `--cancel` from another process, the owner vanishing, `--wait-s` and a
//! get's `wait_s` running out — must end the robot's search, which then says
//! so in a final `cancelled` progress.
//!
//! The bounds asserted are the safety requirements (2 s after a
//! cancel; zenoh's 10 s lease plus 2 s after the owner vanishes), each with
//! 2 s of margin for a loaded CI machine; the measured times are printed.

mod support;

use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use homeseek_keyexprs::agents::{AgentCaps, Notice, Outcome, SearchProgress, SearchState};
use homeseek_keyexprs::keys::{AgentCapsKey, AgentProgressKey, SearchTagKey};
use homeseek_zenoh::query_one;
use support::*;

const T: Duration = Duration::from_secs(10);
const ROBOT: &str = "robot-ubot5";
/// The bound after a cancel, plus margin for a loaded machine.
const AFTER_CANCEL: Duration = Duration::from_secs(2 + 2);
/// zenoh's lease plus the 2 s, plus margin.
const AFTER_VANISH: Duration = Duration::from_secs(10 + 2 + 2);

type Seen = Arc<Mutex<Vec<(Instant, SearchProgress)>>>;

struct Home {
    dir: TempDir,
    gw: GatewayProc,
    s: zenoh::Session,
    _sim: Proc,
    seen: Seen,
    _sub: zenoh::pubsub::Subscriber<()>,
}

/// A gateway and a simulated flat whose robot searches in real time for a
/// book that is not there.
async fn home(name: &str) -> Home {
    let (dir, gw, s, sim) = gateway_and_sim(
        name,
        &[
            "--map",
            "deploy/maps/flat-2room.toml",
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
    let seen: Seen = Arc::default();
    let s2 = seen.clone();
    let sub = homeseek_zenoh::subscribe::<SearchProgress, _>(
        &s,
        &AgentProgressKey::new(id("home"), id(ROBOT)).to_string(),
        Arc::new(homeseek_keyexprs::SystemClock),
        move |r| {
            if let homeseek_zenoh::Received::Msg { msg, .. } = r {
                s2.lock().unwrap().push((Instant::now(), msg));
            }
        },
    )
    .await
    .unwrap();
    Home {
        dir,
        gw,
        s,
        _sim: sim,
        seen,
        _sub: sub,
    }
}

impl Home {
    fn search_args(&self, extra: &[&str]) -> Vec<String> {
        let mut all = self.gw.cli_flags();
        all.push("search".into());
        all.extend(extra.iter().map(|a| a.to_string()));
        all
    }

    /// Starts `homeseek search EXTRA` as a process; its stdout goes to `out`.
    fn spawn_search(&self, name: &str, extra: &[&str]) -> (Proc, std::path::PathBuf) {
        let args = self.search_args(extra);
        let refs: Vec<&str> = args.iter().map(String::as_str).collect();
        let out = self.dir.path(&format!("{name}.out"));
        let p = spawn_with_stdout(&refs, &self.dir.path(&format!("{name}.log")), &out);
        (p, out)
    }

    async fn caps(&self) -> AgentCaps {
        query_one(
            &self.s,
            &AgentCapsKey::new(id("home"), id(ROBOT)).to_string(),
            None,
            T,
        )
        .await
        .unwrap()
    }

    /// Waits until the robot runs a search; its id.
    async fn running(&self, search: &mut Proc) -> u64 {
        let until = Instant::now() + Duration::from_secs(90);
        loop {
            if let Some((id, t)) = self.caps().await.running {
                assert_eq!(t.as_str(), "book");
                return id;
            }
            if let Ok(Some(status)) = search.child.try_wait() {
                panic!(
                    "the search ended ({status}) before the robot ran it:\n{}",
                    search.log_text()
                );
            }
            assert!(
                Instant::now() < until,
                "the robot never started the search:\n{}",
                search.log_text()
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    /// Waits for the robot's final progress of `search_id`; when it came.
    async fn stopped(&self, search_id: u64, within: Duration) -> (Instant, SearchProgress) {
        let until = Instant::now() + within + Duration::from_secs(30);
        loop {
            if let Some(end) = self
                .seen
                .lock()
                .unwrap()
                .iter()
                .find(|(_, p)| p.search_id == search_id && p.state.is_final())
                .cloned()
            {
                return end;
            }
            assert!(
                Instant::now() < until,
                "the robot never stopped search {search_id}"
            );
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
    }

    /// After its final progress the robot is free again and says nothing more
    /// of the search.
    async fn free_after(&self, search_id: u64) {
        let until = Instant::now() + T;
        while self.caps().await.busy {
            assert!(Instant::now() < until, "the robot is still busy");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        let seen = self.seen.lock().unwrap();
        let of_it: Vec<&SearchProgress> = seen
            .iter()
            .map(|(_, p)| p)
            .filter(|p| p.search_id == search_id)
            .collect();
        let last = of_it.last().unwrap();
        assert_eq!(last.state, SearchState::Cancelled, "{last:?}");
        assert_eq!(
            of_it.iter().filter(|p| p.state.is_final()).count(),
            1,
            "one final progress"
        );
    }
}

fn text(path: &std::path::Path) -> String {
    std::fs::read_to_string(path).unwrap_or_default()
}

/// Regression: Ctrl-C on `homeseek search` ended the command silently while
/// the robot kept searching (seen a minute later, up to --limit-s).
#[tokio::test(flavor = "multi_thread")]
async fn ctrl_c_on_search_left_the_robot_searching() {
    let h = home("cancel-ctrl-c").await;
    let (mut search, out) = h.spawn_search("search", &["book", "--wait-s", "600"]);
    let id = h.running(&mut search).await;
    let sent = Instant::now();
    search.signal("INT");
    let (at, end) = h.stopped(id, AFTER_CANCEL).await;
    let took = at.duration_since(sent);
    eprintln!("Ctrl-C to the robot's cancelled progress: {took:?}");
    assert_eq!(end.state, SearchState::Cancelled, "{end:?}");
    assert!(
        end.detail.contains("Ctrl-C") && end.detail.contains("homeseek search on"),
        "who stopped it: {}",
        end.detail
    );
    assert!(
        took <= AFTER_CANCEL,
        "the robot stopped {took:?} after Ctrl-C"
    );
    let status = search.wait_exit(T);
    assert_eq!(status.code(), Some(130), "{}", search.log_text());
    let said = text(&out);
    assert!(
        said.contains(&format!("Cancelled the search for the book (search {id})"))
            && said.contains(&format!("{ROBOT} stopped")),
        "{said}"
    );
    h.free_after(id).await;
}

#[tokio::test(flavor = "multi_thread")]
async fn search_cancel_from_another_process_stops_the_robot_and_says_who() {
    let h = home("cancel-cli").await;
    let (mut search, out) = h.spawn_search("search", &["book", "--wait-s", "600"]);
    let id = h.running(&mut search).await;
    let sent = Instant::now();
    let args = h.search_args(&["--cancel", "book"]);
    let refs: Vec<&str> = args.iter().map(String::as_str).collect();
    let cancelled = run(&refs, None);
    let said = stdout(&cancelled);
    assert_eq!(
        cancelled.status.code(),
        Some(0),
        "{said}{}",
        String::from_utf8_lossy(&cancelled.stderr)
    );
    assert!(
        said.contains(&format!("search {id}")) && said.contains(&format!("{ROBOT} stopped")),
        "{said}"
    );
    let (at, end) = h.stopped(id, AFTER_CANCEL).await;
    let took = at.duration_since(sent);
    eprintln!("--cancel to the robot's cancelled progress: {took:?}");
    assert!(
        took <= AFTER_CANCEL,
        "the robot stopped {took:?} after --cancel"
    );
    assert!(end.detail.contains("--cancel"), "{}", end.detail);
    // The owner hears it too, and ends as "not found" saying who stopped it.
    let status = search.wait_exit(T);
    assert_eq!(status.code(), Some(3), "{}", search.log_text());
    assert!(text(&out).contains("was stopped"), "{}", text(&out));
    h.free_after(id).await;
    // Nothing left to cancel: exit 3, by name.
    let again = run(&refs, None);
    assert_eq!(
        again.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
    assert!(
        String::from_utf8_lossy(&again.stderr)
            .contains("no agent is running searches for the book"),
        "{}",
        String::from_utf8_lossy(&again.stderr)
    );
}

#[tokio::test(flavor = "multi_thread")]
async fn a_search_whose_owner_vanishes_stops_the_robot() {
    let h = home("cancel-vanish").await;
    let (mut search, _out) = h.spawn_search("search", &["book", "--wait-s", "600"]);
    let id = h.running(&mut search).await;
    let sent = Instant::now();
    search.kill9();
    let (at, end) = h.stopped(id, AFTER_VANISH).await;
    let took = at.duration_since(sent);
    eprintln!("kill -9 of the owner to the robot's cancelled progress: {took:?}");
    assert_eq!(end.state, SearchState::Cancelled, "{end:?}");
    assert!(end.detail.contains("owner went away"), "{}", end.detail);
    assert!(
        took <= AFTER_VANISH,
        "the robot stopped {took:?} after its owner vanished"
    );
    h.free_after(id).await;
}

/// Regression: `--wait-s` running out ended the command while the robot
/// kept searching.
#[tokio::test(flavor = "multi_thread")]
async fn wait_s_running_out_left_the_robot_searching() {
    let h = home("cancel-wait").await;
    let (mut search, out) = h.spawn_search("search", &["book", "--wait-s", "8"]);
    let id = h.running(&mut search).await;
    let status = search.wait_exit(Duration::from_secs(60));
    let exited = Instant::now();
    assert_eq!(status.code(), Some(3), "{}", search.log_text());
    let (at, end) = h.stopped(id, AFTER_CANCEL).await;
    assert!(
        at <= exited + AFTER_CANCEL,
        "the robot stopped {:?} after the command ended",
        at.saturating_duration_since(exited)
    );
    assert!(end.detail.contains("wait of 8 s ran out"), "{}", end.detail);
    assert!(text(&out).contains("wait of 8 s ran out"), "{}", text(&out));
    h.free_after(id).await;
}

/// A client that holds no token (a plain get, as from Python) bounds its
/// search with `wait_s`; the gateway's tier manager owns it meanwhile.
#[tokio::test(flavor = "multi_thread")]
async fn a_get_with_wait_s_ends_its_search_when_the_wait_runs_out() {
    let h = home("cancel-get").await;
    let key = SearchTagKey::new(id("home"), tag("book")).to_string();
    let started = Instant::now();
    let n: Notice = query_one(
        &h.s,
        &format!("{key}?wait_s=6"),
        None,
        Duration::from_secs(90),
    )
    .await
    .unwrap();
    eprintln!("get with wait_s=6 answered after {:?}", started.elapsed());
    assert_eq!(n.outcome, Outcome::Cancelled, "{n:?}");
    assert!(!n.found);
    assert!(n.text.contains("wait of 6 s ran out"), "{}", n.text);
    let id = n.search_id.expect("the notice names its search");
    let (_, end) = h.stopped(id, AFTER_CANCEL).await;
    assert_eq!(end.state, SearchState::Cancelled, "{end:?}");
    h.free_after(id).await;
    // A bad wait is refused by name.
    let e = query_one::<Notice>(&h.s, &format!("{key}?wait_s=0"), None, T)
        .await
        .unwrap_err();
    assert!(
        matches!(&e, homeseek_zenoh::QueryError::Remote(r) if r.param.as_deref() == Some("wait_s")),
        "{e}"
    );
}

/// The owner's host vanishing (no connection closed, only silence): the
/// robot stops once zenoh's lease on the owner's session runs out.
#[tokio::test(flavor = "multi_thread")]
async fn a_search_whose_owner_falls_silent_stops_the_robot_within_the_lease() {
    let h = home("cancel-silent").await;
    let (mut search, _out) = h.spawn_search("search", &["book", "--wait-s", "600"]);
    let id = h.running(&mut search).await;
    let sent = Instant::now();
    // Frozen, its sockets open: as a host that lost power or its network.
    search.signal("STOP");
    let (at, end) = h.stopped(id, AFTER_VANISH).await;
    let took = at.duration_since(sent);
    eprintln!("owner frozen to the robot's cancelled progress: {took:?}");
    search.signal("CONT");
    assert_eq!(end.state, SearchState::Cancelled, "{end:?}");
    assert!(end.detail.contains("owner went away"), "{}", end.detail);
    assert!(
        took <= AFTER_VANISH,
        "the robot stopped {took:?} after its owner fell silent"
    );
    h.free_after(id).await;
}

/// A search asked of the gateway (a plain get) is owned by the gateway: a
/// robot that loses it does not finish a search nobody waits for.
#[tokio::test(flavor = "multi_thread")]
async fn a_robot_that_loses_its_gateway_stops_searching() {
    let mut h = home("cancel-gateway").await;
    let key = SearchTagKey::new(id("home"), tag("book")).to_string();
    let s = h.s.clone();
    // The get waits on the gateway, which will not answer: it is killed.
    let asked = tokio::spawn(async move {
        let _ = query_one::<Notice>(
            &s,
            &format!("{key}?wait_s=600"),
            None,
            Duration::from_secs(60),
        )
        .await;
    });
    let until = Instant::now() + Duration::from_secs(90);
    let id = loop {
        if let Some((id, _)) = h.caps().await.running {
            break id;
        }
        assert!(Instant::now() < until, "the robot never started the search");
        tokio::time::sleep(Duration::from_millis(50)).await;
    };
    let sent = Instant::now();
    h.gw.proc.kill9();
    let (at, end) = h.stopped(id, AFTER_VANISH).await;
    let took = at.duration_since(sent);
    eprintln!("gateway kill -9 to the robot's cancelled progress: {took:?}");
    assert_eq!(end.state, SearchState::Cancelled, "{end:?}");
    assert!(
        end.detail.contains("owner went away") && end.detail.contains("nodes/gateway"),
        "{}",
        end.detail
    );
    assert!(
        took <= AFTER_VANISH,
        "the robot stopped {took:?} after losing its gateway"
    );
    asked.abort();
}

/// Regression: a cancel that came while no agent ran the
/// search (between the offers, or between two agents) reached nobody, and
/// the manager then started the next agent all the same. Agents remember
/// cancelled searches and refuse them.
#[tokio::test(flavor = "multi_thread")]
async fn a_cancel_between_two_agents_was_lost() {
    use homeseek_keyexprs::agents::{SearchCancel, SearchRequest, StrategyName};
    use homeseek_keyexprs::keys::{AgentSearchKey, SearchCancelKey};
    use homeseek_keyexprs::Message;
    let h = home("cancel-between").await;
    let search_id = 4242;
    let now = homeseek_keyexprs::Clock::now_ns(&homeseek_keyexprs::SystemClock);
    homeseek_zenoh::publish(
        &h.s,
        &SearchCancelKey::new(id("home"), search_id).to_string(),
        &SearchCancel {
            search_id,
            by: "the test".into(),
            reason: "between agents".into(),
            stamp_ns: now,
        },
    )
    .await
    .unwrap();
    let request = SearchRequest {
        search_id,
        tag: tag("book"),
        class: tag("book"),
        history: Vec::new(),
        strategy: StrategyName::S2,
        limit_s: 600.0,
        dry_run: false,
        no_limits: false,
        stamp_ns: now,
        owner: None,
        wait_s: Some(60.0),
    };
    // The cancel and the request travel one link in order.
    let e = query_one::<homeseek_keyexprs::agents::SearchAccepted>(
        &h.s,
        &AgentSearchKey::new(id("home"), id(ROBOT)).to_string(),
        Some(request.encode()),
        T,
    )
    .await
    .unwrap_err();
    assert!(
        matches!(&e, homeseek_zenoh::QueryError::Remote(r) if r.error == "cancelled"),
        "{e}"
    );
    assert!(!h.caps().await.busy);
}
