//! The tier manager (section 3.3.2 of the dissertation), first step: to
//! find a tag it asks the store (Tier 1); when the store has no location,
//! or only a stale one, it escalates to active search (Tier 2) with the
//! live agent of best expected utility per cost, passing it the tag's
//! detection history for the prior, follows its progress, and tells the
//! person the result on `homeseek/<home>/notify`.
//!
//! Agent selection sits behind one seam, [`AgentSelector`], so that several
//! agents at once, leases and the human teammate can join later.
//! [`serve`] offers the same as a request key, `homeseek/<home>/search/<tag>`.
//!
//! Every search has an id, its keys under `search/<search_id>/`, and an
//! owner: the liveliness token the request names (the CLI's
//! `search/<search_id>/owner`, or the gateway's own token for a
//! `search/<tag>` get) and a wait after which it ends. [`cancel`] stops every
//! agent of a search and reports who stopped.

#![warn(missing_docs)]

pub mod family;
pub mod policy;

use std::sync::Arc;
use std::time::Duration;

use homeseek_keyexprs::agents::{
    check_owner_key, AgentCaps, FamilyAuth, HistoryKernel, Notice, Outcome, SearchAccepted,
    SearchCancel, SearchProgress, SearchRequest, StrategyName, MAX_HISTORY, MAX_SEARCH_S,
};
use homeseek_keyexprs::keys::{
    AgentAliveKey, AgentCapsAll, AgentCapsKey, AgentProgressAll, AgentProgressKey, AgentSearchKey,
    AgentsAll, FamilySearchAll, FamilySearchKey, NotifyKey, ObjectHistoryKey, ObjectKey, SearchAll,
    SearchCancelKey, SearchProgressKey, SearchTagKey, TeamLogKey, TeamLookKey, TeamLooksAll,
};
use homeseek_keyexprs::params::{walk, ParamError};
use homeseek_keyexprs::team::{TeamLook, TeamLooks, MAX_TEAM_LOOKS};
use homeseek_keyexprs::{
    Clock, DecodeCtx, ErrorReply, EventKind, History, Id, IdError, Location, Message, SystemClock,
    Tag,
};
use homeseek_zenoh::{hlc_now_ns, publish, query_one, QueryError, Received};
use thiserror::Error;
use tracing::{debug, info, warn};
use zenoh::pubsub::Subscriber;
use zenoh::query::{Query, Queryable};
use zenoh::Session;

/// How the manager decides and how long it waits.
#[derive(Debug, Clone)]
pub struct TierConfig {
    /// The home.
    pub home: Id,
    /// A store answer older than this is stale and escalates, seconds.
    pub stale_after_s: f64,
    /// Look again now whatever the store says (`homeseek search --look`):
    /// its answer, however fresh, escalates.
    pub look: bool,
    /// Longest active search, in the agent's (possibly simulated) seconds.
    pub limit_s: f64,
    /// Longest wall-clock wait for an agent's search to end.
    pub wait: Duration,
    /// Timeout of each query (store, agents).
    pub query_timeout: Duration,
    /// The planner agents use.
    pub strategy: StrategyName,
    /// Agents plan without the teammates' limits they learned.
    pub no_limits: bool,
    /// The search's id; a fresh one (the session's clock) when `None`.
    pub search_id: Option<u64>,
    /// The owner's liveliness token the agents watch (see [`SearchRequest::owner`]).
    pub owner: Option<String>,
    /// Who owns the search, for people (`homeseek search on laptop (pid 42)`).
    pub owner_name: String,
}

impl TierConfig {
    /// Defaults for `home`: stale after a day, searches up to 30 minutes.
    pub fn new(home: Id) -> Self {
        Self {
            home,
            stale_after_s: 86_400.0,
            look: false,
            limit_s: 1_800.0,
            wait: Duration::from_secs(1_800),
            query_timeout: Duration::from_secs(5),
            strategy: StrategyName::S2,
            no_limits: false,
            search_id: None,
            owner: None,
            owner_name: "the tier manager".into(),
        }
    }
}

/// A fresh search id: the session's HLC time, unique per session and
/// increasing.
pub fn new_search_id(session: &Session) -> u64 {
    hlc_now_ns(session)
}

/// How long [`cancel`] waits for agents to confirm that they stopped.
pub const CANCEL_CONFIRM: Duration = Duration::from_secs(5);

/// Why the manager could not answer at all.
#[derive(Debug, Error)]
pub enum ManagerError {
    /// zenoh failed.
    #[error(transparent)]
    Zenoh(#[from] homeseek_zenoh::Error),
}

/// Why the store's answer was not enough.
#[derive(Debug, Clone, PartialEq)]
pub enum Escalation {
    /// No store answered.
    NoStore,
    /// The store knows no location (never seen, taken, or every candidate rejected).
    NoLocation(String),
    /// The last sighting is older than the threshold.
    Stale {
        /// Its age, seconds.
        age_s: f64,
    },
    /// A sensor saw the object taken away after the store's last sighting
    /// of it, so that sighting says where it was, not where it is.
    TakenSince {
        /// How long ago the take was, seconds.
        ago_s: f64,
    },
    /// The person asked to look again now (`search --look`).
    LookAgain {
        /// The age of the store's answer, seconds.
        age_s: f64,
    },
}

impl std::fmt::Display for Escalation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Escalation::NoStore => write!(f, "no store answered"),
            Escalation::NoLocation(why) => write!(f, "the store has no location ({why})"),
            Escalation::Stale { age_s } => {
                write!(f, "the store's last sighting is stale ({:.0} s old)", age_s)
            }
            Escalation::TakenSince { ago_s } => write!(
                f,
                "it was seen taken away {:.0} s ago, after the store's last sighting of it",
                ago_s
            ),
            Escalation::LookAgain { age_s } => write!(
                f,
                "asked to look again now (the store's last sighting is {:.0} s old)",
                age_s
            ),
        }
    }
}

/// What the manager reports while it works.
#[derive(Debug, Clone)]
pub enum Progress {
    /// Tier 1 answered.
    Store(Location),
    /// Going to Tier 2, and why.
    Escalating(Escalation),
    /// The live agents' offers.
    Offers(Vec<SearchAccepted>),
    /// This agent is searching.
    Started(SearchAccepted),
    /// A step of its search.
    Step(SearchProgress),
    /// These agents are asked to search (a team, tier 3, when more than
    /// one), and why.
    Team {
        /// The agents.
        agents: Vec<Id>,
        /// 3 for a team, 2 for one agent.
        tier: u8,
        /// Why.
        reason: String,
    },
}

impl Progress {
    /// The step as `search` shows it (one line; `real_s` is how long the
    /// person has waited).
    pub fn line(&self, real_s: f64) -> String {
        match self {
            Progress::Store(_) => "tier 1: the store answered".to_string(),
            Progress::Escalating(why) => format!("tier 1: {why}; escalating to tier 2"),
            Progress::Offers(offers) if offers.is_empty() => {
                "tier 2: no agent made an offer".into()
            }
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
            Progress::Started(a) => format!("{} is searching", a.agent),
            Progress::Team {
                agents,
                tier,
                reason,
            } => format!(
                "tier {tier}: {} {}: {reason}",
                agents.iter().map(Id::as_str).collect::<Vec<_>>().join(", "),
                if agents.len() > 1 {
                    "search together"
                } else {
                    "searches"
                }
            ),
            Progress::Step(s) => format!(
                "{}  residual {:.3}  {:.0} s searched ({real_s:.0} s real)  {}",
                s.agent, s.residual, s.elapsed_s, s.detail
            ),
        }
    }
}

/// This process, for people, as a search's owner is named:
/// `homeseek search on laptop (pid 4242)` for `program` "homeseek search".
pub fn this_process(program: &str) -> String {
    let host = std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|h| h.trim().to_owned())
        .filter(|h| !h.is_empty())
        .unwrap_or_else(|| "this host".into());
    format!("{program} on {host} (pid {})", std::process::id())
}

/// Chooses which agent searches, from their offers.
pub trait AgentSelector: Send + Sync {
    /// The index of the chosen offer, or `None` when no offer is worth taking.
    fn choose(&self, offers: &[SearchAccepted]) -> Option<usize>;
}

/// The offer of best expected utility per cost (detections per second),
/// among agents that see any of the prior's mass.
#[derive(Debug, Default, Clone, Copy)]
pub struct BestUtilityPerCost;

impl AgentSelector for BestUtilityPerCost {
    fn choose(&self, offers: &[SearchAccepted]) -> Option<usize> {
        offers
            .iter()
            .enumerate()
            .filter(|(_, o)| o.visible_mass > 0.0 && o.utility_per_s > 0.0)
            .max_by(|a, b| {
                a.1.utility_per_s
                    .total_cmp(&b.1.utility_per_s)
                    .then(b.1.agent.as_str().cmp(a.1.agent.as_str()))
            })
            .map(|(i, _)| i)
    }
}

/// What people call `tag` and its verb, from the vocabulary ("keys",
/// "were" for `keyring`); the tag itself, singular, when it has no entry.
fn name_of(tag: &Tag) -> (String, &'static str) {
    static VOCABULARY: std::sync::OnceLock<Option<homeseek_words::vocabulary::Vocabulary>> =
        std::sync::OnceLock::new();
    let v = VOCABULARY.get_or_init(|| homeseek_words::vocabulary::Vocabulary::load().ok());
    match v.as_ref().and_then(|v| v.by_tag(tag)) {
        Some(t) => (t.name.clone(), if t.plural { "were" } else { "was" }),
        None => (tag.to_string(), "was"),
    }
}

fn words(p: [f64; 3]) -> String {
    format!("({:.2}, {:.2}, {:.2}) m", p[0], p[1], p[2])
}

/// Finds `tag` (of object class `class`, the tag itself by default): Tier 1,
/// then Tier 2. The answer is also published on `notify`.
pub async fn find(
    session: &Session,
    cfg: &TierConfig,
    tag: &Tag,
    class: Option<&Tag>,
    selector: &dyn AgentSelector,
    on: &mut (dyn FnMut(Progress) + Send),
) -> Result<Notice, ManagerError> {
    let now_ns = hlc_now_ns(session);
    let home = cfg.home.clone();
    let object_key = ObjectKey::new(home.clone(), tag.clone()).to_string();
    let escalation =
        match query_one::<Location>(session, &object_key, None, cfg.query_timeout).await {
            Ok(loc) => {
                let age_s = now_ns.saturating_sub(loc.stamp_ns) as f64 / 1e9;
                let taken_ago_s = loc
                    .taken_since
                    .as_ref()
                    .map(|t| now_ns.saturating_sub(t.stamp_ns) as f64 / 1e9);
                if !cfg.look && taken_ago_s.is_none() && age_s <= cfg.stale_after_s {
                    on(Progress::Store(loc.clone()));
                    // The store's words for the place when it has the
                    // home's map, else the position in metres.
                    let where_ = loc.place.clone().or_else(|| loc.position_m.map(words));
                    let said = match (&loc.place, loc.position_m) {
                        (Some(p), _) => format!(" {p}"),
                        (None, Some(p)) => format!(" at {}", words(p)),
                        (None, None) => String::new(),
                    };
                    let (name, was) = name_of(tag);
                    let notice = Notice {
                        stamp_ns: now_ns,
                        tag: tag.clone(),
                        found: true,
                        outcome: Outcome::Found,
                        search_id: None,
                        tier: 1,
                        by: Some("store".into()),
                        position_m: loc.position_m,
                        place: where_.clone(),
                        sighting: loc.sightings.first().cloned(),
                        residual: None,
                        text: format!(
                            "The {name} {was} last seen {}{}, by {}.",
                            homeseek_words::ago(loc.stamp_ns, now_ns),
                            said,
                            loc.sightings
                                .iter()
                                .map(|s| s.node.to_string())
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                    };
                    notify(session, cfg, &notice).await;
                    return Ok(notice);
                }
                match (cfg.look, taken_ago_s) {
                    (true, _) => Escalation::LookAgain { age_s },
                    (false, Some(ago_s)) => Escalation::TakenSince { ago_s },
                    (false, None) => Escalation::Stale { age_s },
                }
            }
            Err(QueryError::Remote(e)) => Escalation::NoLocation(e.reason),
            Err(QueryError::NoReply(_)) => Escalation::NoStore,
            Err(e) => {
                warn!("store answer for {tag}: {e}");
                Escalation::NoStore
            }
        };
    info!(%tag, "escalating to active search: {escalation}");
    on(Progress::Escalating(escalation.clone()));
    let history = history_kernels(session, cfg, tag, now_ns).await;
    let no_store = escalation == Escalation::NoStore;
    let notice = search(
        session,
        cfg,
        tag,
        class.unwrap_or(tag),
        history,
        selector,
        no_store,
        on,
    )
    .await?;
    notify(session, cfg, &notice).await;
    Ok(notice)
}

async fn notify(session: &Session, cfg: &TierConfig, notice: &Notice) {
    if let Err(e) = publish(
        session,
        &NotifyKey::new(cfg.home.clone()).to_string(),
        notice,
    )
    .await
    {
        warn!("notify: {e}");
    }
}

/// The tag's past placements (not those the person marked invalid), as kernels.
async fn history_kernels(
    session: &Session,
    cfg: &TierConfig,
    tag: &Tag,
    now_ns: u64,
) -> Vec<HistoryKernel> {
    let key = format!(
        "{}?limit={MAX_HISTORY}",
        ObjectHistoryKey::new(cfg.home.clone(), tag.clone())
    );
    match query_one::<History>(session, &key, None, cfg.query_timeout).await {
        Ok(h) => h
            .events
            .iter()
            .filter(|l| l.kind == EventKind::Placed && !l.invalid)
            .filter_map(|l| {
                l.position_m.map(|p| HistoryKernel {
                    position_m: p,
                    age_s: now_ns.saturating_sub(l.stamp_ns) as f64 / 1e9,
                })
            })
            .take(MAX_HISTORY)
            .collect(),
        Err(e) => {
            info!("no history for {tag}: {e}");
            Vec::new()
        }
    }
}

#[allow(clippy::too_many_arguments)]
async fn search(
    session: &Session,
    cfg: &TierConfig,
    tag: &Tag,
    class: &Tag,
    history: Vec<HistoryKernel>,
    selector: &dyn AgentSelector,
    no_store: bool,
    on: &mut (dyn FnMut(Progress) + Send),
) -> Result<Notice, ManagerError> {
    let home = cfg.home.clone();
    // What people call it, and its verb, for the notices' sentences.
    let (name, was) = &name_of(tag);
    let search_id = cfg.search_id.unwrap_or_else(|| new_search_id(session));
    let wait_s = cfg.wait.as_secs_f64().clamp(1e-3, MAX_SEARCH_S);
    let request = |dry_run: bool| SearchRequest {
        search_id,
        tag: tag.clone(),
        class: class.clone(),
        history: history.clone(),
        strategy: cfg.strategy,
        limit_s: cfg.limit_s,
        dry_run,
        no_limits: cfg.no_limits,
        stamp_ns: hlc_now_ns(session),
        owner: cfg.owner.clone(),
        wait_s: Some(wait_s),
    };
    let ended = |outcome: Outcome, by: Option<&str>, residual: Option<f64>, text: String| Notice {
        stamp_ns: hlc_now_ns(session),
        tag: tag.clone(),
        found: false,
        outcome,
        search_id: Some(search_id),
        tier: 2,
        by: by.map(Into::into),
        position_m: None,
        place: None,
        sighting: None,
        residual,
        text,
    };
    // A session that has just opened may not have heard of every agent yet.
    let agents: Vec<Id> = homeseek_zenoh::alive_settled(
        session,
        &AgentsAll::new(home.clone()).to_string(),
        cfg.query_timeout,
    )
    .await?
    .iter()
    .filter_map(|k| AgentAliveKey::parse(k).ok().map(|a| a.agent))
    .collect();
    if agents.is_empty() {
        return Ok(if no_store {
            ended(
                Outcome::Unreachable,
                None,
                None,
                format!(
                    "No gateway and no search agent answered: nothing could look for the {tag}."
                ),
            )
        } else {
            ended(
                Outcome::Unreachable,
                None,
                None,
                format!("No search agent is online to look for the {tag}."),
            )
        });
    }
    // Every agent's offer, asked at once.
    let dry = request(true).encode();
    let mut asks = tokio::task::JoinSet::new();
    for a in &agents {
        let (s, key, payload, t) = (
            session.clone(),
            AgentSearchKey::new(home.clone(), a.clone()).to_string(),
            dry.clone(),
            cfg.query_timeout,
        );
        asks.spawn(async move {
            (
                key.clone(),
                query_one::<SearchAccepted>(&s, &key, Some(payload), t).await,
            )
        });
    }
    let mut state = policy::Session::default();
    while let Some(joined) = asks.join_next().await {
        match joined {
            Ok((_, Ok(offer))) => state.offers.push(offer),
            Ok((key, Err(e))) => {
                info!("{key}: no offer: {e}");
                let who = AgentSearchKey::parse(&key).map_or(key.clone(), |k| k.agent.to_string());
                let why = match e {
                    QueryError::Remote(r) => r.reason,
                    other => other.to_string(),
                };
                match state.refusals.iter_mut().find(|(w, _)| *w == why) {
                    Some((_, agents)) => agents.push(who),
                    None => state.refusals.push((why, vec![who])),
                }
            }
            Err(e) => warn!("offer task: {e}"),
        }
    }
    state
        .offers
        .sort_by(|a, b| a.agent.as_str().cmp(b.agent.as_str()));
    // Their grids: teammates must share one.
    match homeseek_zenoh::query::<AgentCaps>(
        session,
        &AgentCapsAll::new(home.clone()).to_string(),
        None,
        cfg.query_timeout,
    )
    .await
    {
        Ok(caps) => {
            for (_, c) in caps.into_iter().flatten() {
                state
                    .grids
                    .insert(c.agent.to_string(), policy::GridShape::of(&c));
            }
        }
        Err(e) => warn!("no agent's grid known ({e}): agents search alone"),
    }
    on(Progress::Offers(state.offers.clone()));
    let clock: Arc<dyn Clock> = Arc::new(SystemClock);
    let deadline = tokio::time::Instant::now() + cfg.wait;
    let progress_key = SearchProgressKey::new(home.clone(), search_id).to_string();
    // A cancel may come while no agent runs the search (between offers, or
    // between two agents): the manager hears it too and starts no other.
    let cancelled: Arc<std::sync::Mutex<Option<String>>> = Arc::default();
    let c2 = cancelled.clone();
    let _cancels = homeseek_zenoh::subscribe::<SearchCancel, _>(
        session,
        &SearchCancelKey::new(home.clone(), search_id).to_string(),
        clock.clone(),
        move |r| {
            if let Received::Msg { msg, .. } = r {
                if msg.search_id == search_id {
                    let mut g = c2.lock().unwrap_or_else(|p| p.into_inner());
                    g.get_or_insert(format!("cancelled by {}: {}", msg.by, msg.reason));
                }
            }
        },
    )
    .await?;
    // Every agent's progress of this search, subscribed before any starts.
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<SearchProgress>();
    let _progress = homeseek_zenoh::subscribe::<SearchProgress, _>(
        session,
        &AgentProgressAll::new(home.clone()).to_string(),
        clock.clone(),
        move |r| match r {
            Received::Msg { key, msg, .. } if msg.search_id == search_id => {
                match AgentProgressKey::parse(&key) {
                    Ok(k) if k.agent == msg.agent => {
                        let _ = tx.send(msg);
                    }
                    _ => warn!("progress on {key} names agent {}: dropped", msg.agent),
                }
            }
            Received::Msg { .. } => {}
            Received::Bad { key, error } => warn!("bad progress on {key}: {error}"),
        },
    )
    .await?;
    // The session's log of looks, served to an agent that joins or takes over.
    let (_log_sub, _log, found_by) = serve_log(session, &home, search_id, clock.clone()).await?;
    let what = policy::Subject {
        tag: tag.to_string(),
        name: name.clone(),
        was,
    };
    let mut tier = 2u8;
    loop {
        if let Some(why) = cancelled.lock().unwrap_or_else(|p| p.into_inner()).clone() {
            state.cancelled = Some(why);
        }
        if state.found_by.is_none() {
            state.found_by = found_by.lock().unwrap_or_else(|p| p.into_inner()).clone();
        }
        match policy::decide(&state, selector, &what) {
            policy::Decision::Recruit {
                agents,
                tier: t,
                reason,
            } => {
                tier = tier.max(t);
                on(Progress::Team {
                    agents: agents.clone(),
                    tier: t,
                    reason,
                });
                let mut starts = tokio::task::JoinSet::new();
                state.recruited(&agents);
                for agent in agents {
                    let (s, key, payload, t) = (
                        session.clone(),
                        AgentSearchKey::new(home.clone(), agent.clone()).to_string(),
                        request(false).encode(),
                        cfg.query_timeout,
                    );
                    starts.spawn(async move {
                        (
                            agent,
                            query_one::<SearchAccepted>(&s, &key, Some(payload), t).await,
                        )
                    });
                }
                while let Some(joined) = starts.join_next().await {
                    let Ok((agent, r)) = joined else { continue };
                    match r {
                        Ok(acc) if acc.started => on(Progress::Started(acc)),
                        Ok(_) => state.lost(agent.as_str(), "sees none of the places it could be"),
                        Err(e) => {
                            info!("{agent} did not take the search: {e}");
                            state.lost(agent.as_str(), format!("did not take the search: {e}"));
                        }
                    }
                }
            }
            policy::Decision::Wait => {
                let tick = tokio::time::sleep(Duration::from_secs(2));
                tokio::select! {
                    msg = rx.recv() => {
                        let Some(p) = msg else { continue };
                        if let Err(e) = publish(session, &progress_key, &p).await {
                            warn!("search progress: {e}");
                        }
                        on(Progress::Step(p.clone()));
                        state.progress(&p);
                    }
                    _ = tokio::time::sleep_until(deadline) => state.out_of_time = true,
                    _ = tick => {
                        // A searching agent whose token is gone is lost; the
                        // others go on. A failed check is not an answer.
                        let searching: Vec<Id> = state
                            .members
                            .iter()
                            .filter(|m| m.doing == policy::Doing::Searching)
                            .map(|m| m.agent.clone())
                            .collect();
                        for agent in searching {
                            let key = AgentAliveKey::new(home.clone(), agent.clone()).to_string();
                            match homeseek_zenoh::alive(session, &key, cfg.query_timeout).await {
                                Ok(alive) if alive.is_empty() => {
                                    info!("{agent} went offline while searching for the {tag}");
                                    state.lost(agent.as_str(), "went offline while searching");
                                }
                                Ok(_) => {}
                                Err(e) => debug!("checking {agent}'s token: {e}"),
                            }
                        }
                    }
                }
            }
            policy::Decision::Found(p) => {
                // Every teammate stops on the finder's look; the cancel
                // makes sure of the ones that missed it.
                let stop = SearchCancel {
                    search_id,
                    by: cfg.owner_name.clone(),
                    reason: format!("{} found it", p.agent),
                    stamp_ns: hlc_now_ns(session),
                };
                if let Err(e) = publish(
                    session,
                    &SearchCancelKey::new(home.clone(), search_id).to_string(),
                    &stop,
                )
                .await
                {
                    warn!("telling the team: {e}");
                }
                return Ok(Notice {
                    stamp_ns: hlc_now_ns(session),
                    tag: tag.clone(),
                    found: true,
                    outcome: Outcome::Found,
                    search_id: Some(search_id),
                    tier,
                    by: Some(p.agent.to_string()),
                    position_m: p.position_m,
                    place: Some(p.detail.clone()),
                    sighting: p.sighting.clone(),
                    residual: None,
                    text: format!(
                        "Found the {} {} ({} after {:.0} s of search, {}).",
                        name,
                        p.detail,
                        p.agent,
                        p.elapsed_s,
                        homeseek_words::counted(p.looks, "look")
                    ),
                });
            }
            policy::Decision::Stop {
                outcome,
                by,
                residual,
                text,
            } => {
                let mut notice = ended(outcome, by.as_ref().map(Id::as_str), residual, text);
                notice.tier = tier;
                // An agent taken for lost may search on unheard: stop it.
                if !state.out_of_time
                    && state
                        .members
                        .iter()
                        .any(|m| matches!(m.doing, policy::Doing::Lost(_)))
                {
                    let stop = SearchCancel {
                        search_id,
                        by: cfg.owner_name.clone(),
                        reason: "the search ended".into(),
                        stamp_ns: hlc_now_ns(session),
                    };
                    let key = SearchCancelKey::new(home.clone(), search_id).to_string();
                    if let Err(e) = publish(session, &key, &stop).await {
                        warn!("stopping lost agents: {e}");
                    }
                }
                if state.out_of_time {
                    // Stop the agents (they would stop by themselves at
                    // their wait_s too) and say so.
                    let why = format!("its wait of {:.0} s ran out", cfg.wait.as_secs_f64());
                    let report = cancel(
                        session,
                        &home,
                        &CancelTarget::Id(search_id),
                        &cfg.owner_name,
                        &why,
                        CANCEL_CONFIRM,
                    )
                    .await?;
                    notice.text = format!("{}: {why}. {}", notice.text, report.summary());
                }
                return Ok(notice);
            }
        }
    }
}

/// Serves the session's log of looks on `search/<search_id>/looks` (every
/// TeamLook heard, oldest first, at most [`MAX_TEAM_LOOKS`]) while the
/// returned handles live; also who took a `found` look, once one is heard.
#[allow(clippy::type_complexity)]
async fn serve_log(
    session: &Session,
    home: &Id,
    search_id: u64,
    clock: Arc<dyn Clock>,
) -> Result<
    (
        Subscriber<()>,
        Queryable<()>,
        Arc<std::sync::Mutex<Option<Id>>>,
    ),
    ManagerError,
> {
    let log: Arc<std::sync::Mutex<Vec<TeamLook>>> = Arc::default();
    let found: Arc<std::sync::Mutex<Option<Id>>> = Arc::default();
    let (l2, f2) = (log.clone(), found.clone());
    let sub = homeseek_zenoh::subscribe::<TeamLook, _>(
        session,
        &TeamLooksAll::new(home.clone(), search_id).to_string(),
        clock,
        move |r| match r {
            Received::Msg { key, msg, .. } => {
                let named = TeamLookKey::parse(&key)
                    .is_ok_and(|k| k.agent == msg.agent && k.search_id == msg.search_id);
                if !named {
                    return warn!("look on {key} names another agent or search: dropped");
                }
                if msg.outcome == homeseek_keyexprs::team::LookOutcome::Found {
                    f2.lock()
                        .unwrap_or_else(|p| p.into_inner())
                        .get_or_insert(msg.agent.clone());
                }
                let mut log = l2.lock().unwrap_or_else(|p| p.into_inner());
                if !log.iter().any(|l| l.agent == msg.agent && l.seq == msg.seq) {
                    if log.len() == MAX_TEAM_LOOKS {
                        log.remove(0);
                    }
                    log.push(msg);
                }
            }
            Received::Bad { key, error } => warn!("bad look on {key}: {error}"),
        },
    )
    .await?;
    let key = TeamLogKey::new(home.clone(), search_id).to_string();
    let reply_key = key.clone();
    let qbl = session
        .declare_queryable(key)
        .callback(move |q| {
            let looks = log.lock().unwrap_or_else(|p| p.into_inner()).clone();
            let msg = TeamLooks { search_id, looks };
            if let Err(e) = homeseek_zenoh::reply(&q, &reply_key, &msg) {
                warn!("log reply: {e}");
            }
        })
        .await
        .map_err(homeseek_zenoh::zerr)?;
    Ok((sub, qbl, found))
}

/// Which search [`cancel`] stops.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CancelTarget {
    /// The search with this id.
    Id(u64),
    /// Every running search for this tag.
    Tag(Tag),
}

/// Why [`CancelTarget::parse`] refused a text.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum CancelTargetError {
    /// All digits, but more than a search id holds.
    #[error("`{text}`: too large for a search id")]
    IdTooLarge {
        /// The text given.
        text: String,
    },
    /// Not a search id, and not a valid tag either.
    #[error("`{text}`: neither a search id nor a tag ({reason})")]
    Neither {
        /// The text given.
        text: String,
        /// Why it is not a tag.
        reason: IdError,
    },
}

impl CancelTarget {
    /// `123` is an id, anything else a tag.
    pub fn parse(text: &str) -> Result<Self, CancelTargetError> {
        if !text.is_empty() && text.bytes().all(|b| b.is_ascii_digit()) {
            return text
                .parse()
                .map(CancelTarget::Id)
                .map_err(|_| CancelTargetError::IdTooLarge { text: text.into() });
        }
        Tag::new(text)
            .map(CancelTarget::Tag)
            .map_err(|reason| CancelTargetError::Neither {
                text: text.into(),
                reason,
            })
    }
}

/// What [`cancel`] did: the agents that ran the search, and for each what
/// it said when it stopped (`None`: it did not confirm in time).
#[derive(Debug, Clone, Default)]
pub struct CancelReport {
    /// The searches asked to stop.
    pub search_ids: Vec<u64>,
    /// Agents that were running them, with what they said when they stopped.
    pub agents: Vec<(Id, Option<String>)>,
    /// Whether any agent answered at all (false: nothing reachable).
    pub reached: bool,
}

impl CancelReport {
    /// One sentence: who stopped, who did not confirm.
    pub fn summary(&self) -> String {
        if self.agents.is_empty() {
            return "No agent was running it.".into();
        }
        let stopped: Vec<&str> = self
            .agents
            .iter()
            .filter(|(_, p)| p.is_some())
            .map(|(a, _)| a.as_str())
            .collect();
        let silent: Vec<&str> = self
            .agents
            .iter()
            .filter(|(_, p)| p.is_none())
            .map(|(a, _)| a.as_str())
            .collect();
        let mut out = String::new();
        if !stopped.is_empty() {
            out.push_str(&format!("{} stopped.", stopped.join(", ")));
        }
        if !silent.is_empty() {
            if !out.is_empty() {
                out.push(' ');
            }
            out.push_str(&format!(
                "{} did not confirm within {:.0} s.",
                silent.join(", "),
                CANCEL_CONFIRM.as_secs_f64()
            ));
        }
        out
    }
}

/// Stops every agent of the search `target` names: puts a [`SearchCancel`]
/// on `search/<search_id>/cancel` for each matching running search and
/// waits up to `confirm` for each agent's final progress. `by` and `reason`
/// are for people (the agents' final progress repeats them).
pub async fn cancel(
    session: &Session,
    home: &Id,
    target: &CancelTarget,
    by: &str,
    reason: &str,
    confirm: Duration,
) -> Result<CancelReport, ManagerError> {
    // A session that has just opened may not have heard of every agent yet.
    let alive =
        homeseek_zenoh::alive_settled(session, &AgentsAll::new(home.clone()).to_string(), confirm)
            .await?;
    // Which agents run what, from their capabilities.
    let caps = if alive.is_empty() {
        Vec::new()
    } else {
        homeseek_zenoh::query::<AgentCaps>(
            session,
            &AgentCapsAll::new(home.clone()).to_string(),
            None,
            confirm,
        )
        .await?
    };
    let mut report = CancelReport {
        reached: !alive.is_empty(),
        ..CancelReport::default()
    };
    for c in caps.into_iter().flatten() {
        let (_, c) = c;
        let Some((id, t)) = &c.running else { continue };
        let hit = match target {
            CancelTarget::Id(want) => id == want,
            CancelTarget::Tag(want) => t == want,
        };
        if hit {
            if !report.search_ids.contains(id) {
                report.search_ids.push(*id);
            }
            report.agents.push((c.agent.clone(), None));
        }
    }
    if let CancelTarget::Id(id) = target {
        // Between two agents, or not yet started: cancel it all the same.
        if !report.search_ids.contains(id) {
            report.search_ids.push(*id);
        }
    }
    report.agents.sort_by(|a, b| a.0.as_str().cmp(b.0.as_str()));
    // Listen for the agents' last words before asking them to stop.
    let (tx, mut rx) = tokio::sync::mpsc::unbounded_channel::<SearchProgress>();
    let ids = report.search_ids.clone();
    let _sub = homeseek_zenoh::subscribe::<SearchProgress, _>(
        session,
        &AgentProgressAll::new(home.clone()).to_string(),
        Arc::new(SystemClock),
        move |r| {
            if let Received::Msg { msg, .. } = r {
                if msg.state.is_final() && ids.contains(&msg.search_id) {
                    let _ = tx.send(msg);
                }
            }
        },
    )
    .await?;
    for id in &report.search_ids {
        let msg = SearchCancel {
            search_id: *id,
            by: by.chars().take(128).collect(),
            reason: reason.chars().take(256).collect(),
            stamp_ns: hlc_now_ns(session),
        };
        publish(
            session,
            &SearchCancelKey::new(home.clone(), *id).to_string(),
            &msg,
        )
        .await?;
    }
    let until = tokio::time::Instant::now() + confirm;
    while report.agents.iter().any(|(_, p)| p.is_none()) {
        tokio::select! {
            msg = rx.recv() => {
                let Some(p) = msg else { break };
                if let Some(slot) = report.agents.iter_mut().find(|(a, _)| *a == p.agent) {
                    slot.1 = Some(format!("{}: {}", p.state.as_str(), p.detail));
                }
            }
            _ = tokio::time::sleep_until(until) => break,
        }
    }
    // An agent that did not answer may have stopped without being heard
    // (or ended on its own): its capabilities say.
    for (agent, p) in report.agents.iter_mut().filter(|(_, p)| p.is_none()) {
        let key = AgentCapsKey::new(home.clone(), agent.clone()).to_string();
        if let Ok(c) = query_one::<AgentCaps>(session, &key, None, confirm).await {
            if c.running
                .is_none_or(|(id, _)| !report.search_ids.contains(&id))
            {
                *p = Some("no longer running it".into());
            }
        }
    }
    Ok(report)
}

/// How long a `search/<tag>` get's search runs when it gives no `wait_s`, seconds.
pub const DEFAULT_GET_WAIT_S: f64 = 300.0;

/// Serves `homeseek/<home>/search/<tag>` (parameters: `class`, `stale_s`,
/// `look`, `wait_s`, `owner`): each query runs [`find`] and is answered with its
/// [`Notice`]. The search is owned by the token `owner` names, or by
/// `cfg.owner` (the gateway's own token), and ends after `wait_s` seconds
/// ([`DEFAULT_GET_WAIT_S`] when not given).
pub async fn serve(session: &Session, cfg: TierConfig) -> Result<Queryable<()>, ManagerError> {
    let handle = tokio::runtime::Handle::current();
    let s = session.clone();
    let cfg = Arc::new(cfg);
    session
        .declare_queryable(SearchAll::new(cfg.home.clone()).to_string())
        .callback(move |q: Query| {
            let (s, cfg) = (s.clone(), cfg.clone());
            handle.spawn(async move { answer(&s, &cfg, q, None).await });
        })
        .await
        .map_err(|e| ManagerError::Zenoh(homeseek_zenoh::zerr(e)))
}

/// Serves `homeseek/<home>/family/search/<tag>`, the search a family member
/// asks for from outside the home (through the cloud): a get whose payload
/// is a [`FamilyAuth`], checked against the family file at `family` (read
/// again at every request, see [`family`]), and answered as
/// [`serve`] answers, with the same parameters but `owner` (the search is
/// the gateway's). A request without a member's token is answered
/// `unauthorised`, and no search starts.
pub async fn serve_family(
    session: &Session,
    cfg: TierConfig,
    family: std::path::PathBuf,
) -> Result<Queryable<()>, ManagerError> {
    let handle = tokio::runtime::Handle::current();
    let s = session.clone();
    let cfg = Arc::new(cfg);
    let family = Arc::new(FamilyGate {
        file: family,
        replays: Default::default(),
    });
    session
        .declare_queryable(FamilySearchAll::new(cfg.home.clone()).to_string())
        .callback(move |q: Query| {
            let (s, cfg, family) = (s.clone(), cfg.clone(), family.clone());
            handle.spawn(async move { answer(&s, &cfg, q, Some(&family)).await });
        })
        .await
        .map_err(|e| ManagerError::Zenoh(homeseek_zenoh::zerr(e)))
}

/// Checks a family request's [`FamilyAuth`]; `Err` carries the reply to send.
fn family_check(
    cfg: &TierConfig,
    q: &Query,
    tag: &Tag,
    family: &FamilyGate,
) -> Result<String, ErrorReply> {
    let refuse = |error: &str, reason: &str| ErrorReply {
        error: error.into(),
        param: None,
        reason: reason.into(),
    };
    let unauthorised = "not an enrolled family member, or not signed with their search token";
    let Some(payload) = q.payload() else {
        return Err(refuse(
            "unauthorised",
            "a family search carries a FamilyAuth payload (the member and the request's MAC)",
        ));
    };
    let auth = FamilyAuth::decode(&payload.to_bytes(), &DecodeCtx::trusting())
        .map_err(|e| refuse("bad_payload", &format!("FamilyAuth: {e}")))?
        .msg;
    let file = &family.file;
    let text = std::fs::read_to_string(file).map_err(|e| {
        warn!(file = %file.display(), "family file unreadable, refusing family searches: {e}");
        refuse("unavailable", "the gateway cannot read its family file")
    })?;
    let now_ns = SystemClock.now_ns();
    let mut replays = family.replays.lock().unwrap_or_else(|p| p.into_inner());
    let verdict = family::authorise(
        &text,
        &cfg.home,
        tag,
        q.parameters().as_str(),
        &auth,
        now_ns,
        &mut replays,
    );
    drop(replays);
    let refused = |why: &str| {
        info!(member = %auth.member, tag = %tag, "family search refused: {why}");
    };
    match verdict {
        Ok(()) => Ok(auth.member.to_string()),
        Err(family::Refusal::BadFile(why)) => {
            warn!(file = %file.display(), "family file refused, refusing family searches: {why}");
            Err(refuse(
                "unavailable",
                "the gateway's family file is damaged",
            ))
        }
        Err(family::Refusal::BadToken(m)) => {
            warn!(file = %file.display(), "family file: member {m}'s token is not 64 hex digits; refusing them");
            Err(refuse("unauthorised", unauthorised))
        }
        Err(family::Refusal::NotAllowed) => {
            refused("not a member, or the MAC does not match");
            Err(refuse("unauthorised", unauthorised))
        }
        Err(family::Refusal::Stale) => {
            refused("stale");
            Err(refuse(
                "unauthorised",
                "the request's stamp_ns is more than a minute from the gateway's clock",
            ))
        }
        Err(family::Refusal::Replayed) => {
            refused("replayed");
            Err(refuse("unauthorised", "this request was already made once"))
        }
        Err(family::Refusal::Busy) => Err(refuse(
            "unavailable",
            "too many family searches this minute; ask again",
        )),
    }
}

/// A gateway's family file and the requests it has accepted lately.
struct FamilyGate {
    file: std::path::PathBuf,
    replays: std::sync::Mutex<family::Replays>,
}

fn bad(param: Option<&str>, reason: String) -> ErrorReply {
    ErrorReply {
        error: if param.is_some() {
            "bad_parameter"
        } else {
            "bad_key"
        }
        .into(),
        param: param.map(Into::into),
        reason,
    }
}

async fn answer(session: &Session, cfg: &TierConfig, q: Query, family: Option<&FamilyGate>) {
    let key = q.key_expr().as_str().to_owned();
    let parsed = match family {
        None => SearchTagKey::parse(&key).map(|k| k.tag),
        Some(_) => FamilySearchKey::parse(&key).map(|k| k.tag),
    };
    let tag = match parsed {
        Ok(t) => t,
        Err(e) => {
            let _ = homeseek_zenoh::reply_error(&q, &bad(None, e.to_string()));
            return;
        }
    };
    let member = match family.map(|f| family_check(cfg, &q, &tag, f)).transpose() {
        Ok(m) => m,
        Err(reply) => {
            let _ = homeseek_zenoh::reply_error(&q, &reply);
            return;
        }
    };
    let mut cfg = cfg.clone();
    if let Some(m) = &member {
        cfg.owner_name = format!("family member {m} (from outside the home)");
        info!(member = %m, tag = %tag, "family search");
    }
    let params: &[&str] = if member.is_some() {
        &["class", "stale_s", "wait_s", "look"]
    } else {
        &["class", "stale_s", "wait_s", "owner", "look"]
    };
    cfg.wait = Duration::from_secs_f64(DEFAULT_GET_WAIT_S);
    cfg.search_id = None;
    let mut class = None;
    let parsed = walk(q.parameters().iter(), params, |name, value| {
        match name {
            "class" => {
                let t = Tag::new(value)
                    .map_err(|e| ParamError::new(name, format!("`{value}`: {e}")))?;
                class = Some(t);
            }
            "owner" => {
                check_owner_key(name, value).map_err(|e| ParamError::new(name, e.to_string()))?;
                if !value.starts_with(&format!("homeseek/{}/", cfg.home)) {
                    return Err(ParamError::new(
                        name,
                        format!("`{value}` is not a token of home {}", cfg.home),
                    ));
                }
                cfg.owner = Some(value.to_owned());
                cfg.owner_name = format!("the owner of {value}");
            }
            "look" => match value {
                "" | "true" => cfg.look = true,
                "false" => cfg.look = false,
                _ => {
                    return Err(ParamError::new(
                        name,
                        format!("`{value}`: give true or false"),
                    ))
                }
            },
            "wait_s" => match value.parse::<f64>() {
                Ok(v) if v.is_finite() && v > 0.0 && v <= MAX_SEARCH_S => {
                    cfg.wait = Duration::from_secs_f64(v)
                }
                _ => {
                    return Err(ParamError::new(
                        name,
                        format!("`{value}`: give seconds, more than 0 and at most {MAX_SEARCH_S}"),
                    ))
                }
            },
            _ => match value.parse::<f64>() {
                Ok(v) if v.is_finite() && v >= 0.0 => cfg.stale_after_s = v,
                _ => {
                    return Err(ParamError::new(
                        name,
                        format!("`{value}`: give seconds, 0 or more"),
                    ))
                }
            },
        }
        Ok(())
    });
    if let Err(e) = parsed {
        let _ = homeseek_zenoh::reply_error(&q, &bad(Some(&e.param), e.reason));
        return;
    }
    match find(
        session,
        &cfg,
        &tag,
        class.as_ref(),
        &BestUtilityPerCost,
        &mut |_| {},
    )
    .await
    {
        Ok(notice) => {
            if let Err(e) = homeseek_zenoh::reply(&q, &key, &notice) {
                warn!("search reply: {e}");
            }
        }
        Err(e) => {
            let _ = homeseek_zenoh::reply_error(
                &q,
                &ErrorReply {
                    error: "internal".into(),
                    param: None,
                    reason: e.to_string(),
                },
            );
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn offer(agent: &str, mass: f64, u: f64) -> SearchAccepted {
        SearchAccepted {
            search_id: 1,
            agent: Id::new(agent).unwrap(),
            started: false,
            visible_mass: mass,
            expected_time_s: 1.0,
            utility_per_s: u,
        }
    }

    #[test]
    fn notices_name_the_thing_as_people_do() {
        let t = |s: &str| Tag::new(s).unwrap();
        assert_eq!(name_of(&t("keyring")), ("keys".to_string(), "were"));
        assert_eq!(name_of(&t("tv_remote")), ("TV remote".to_string(), "was"));
        assert_eq!(name_of(&t("tag00525")), ("tag00525".to_string(), "was"));
    }

    #[test]
    fn the_best_utility_per_cost_wins_and_blind_agents_never_do() {
        let s = BestUtilityPerCost;
        assert_eq!(
            s.choose(&[offer("a", 0.5, 0.01), offer("b", 0.4, 0.02)]),
            Some(1)
        );
        assert_eq!(
            s.choose(&[offer("a", 0.0, 0.0), offer("b", 0.0, 0.0)]),
            None
        );
        assert_eq!(s.choose(&[]), None);
        // Ties go to the first agent by name, so runs replay.
        assert_eq!(
            s.choose(&[offer("b", 0.5, 0.01), offer("a", 0.5, 0.01)]),
            Some(1)
        );
    }

    #[test]
    fn escalations_say_why() {
        assert!(Escalation::Stale { age_s: 90_000.0 }
            .to_string()
            .contains("stale"));
        assert!(Escalation::NoLocation("never seen".into())
            .to_string()
            .contains("never seen"));
    }

    #[test]
    fn progress_says_what_happened_even_with_no_offer() {
        assert_eq!(
            Progress::Offers(Vec::new()).line(0.0),
            "tier 2: no agent made an offer"
        );
        let line = Progress::Escalating(Escalation::NoStore).line(0.0);
        assert!(
            line.starts_with("tier 1: ") && line.ends_with("; escalating to tier 2"),
            "{line}"
        );
    }
}
