//! Escalation to the cloud's recogniser: the gateway's side of "chosen only
//! when it pays". After a batch of sightings is committed, each placement
//! the node was unsure of ([`candidate`]: Algorithm 1 discarded the region,
//! its tag is `unknown`, or its best score is below a threshold fixed
//! before any measurement, [`DEFAULT_ESCALATE_BELOW`]) goes to one thread,
//! which asks the escalation policy (`homeseek-escalation`: expected gain,
//! the measured round trip, the node's radio energy for the crop's bytes,
//! the home's budget) and logs the decision with its reason. Sent, it is
//! the sighting's **crop only**, the one the gateway passes on
//! (`crops::fetch_crop`: at most its region and a node's margin, nothing
//! but its image), never a scene. An answer with a tag goes back to the
//! ingest thread as a CloudSighting, logged and united with the event's tags.
//!
//! The round trip is measured continuously: every answer is a sample, and
//! while no request goes, a liveliness query of the workers' tokens every
//! [`PROBE_PERIOD`]; a request or probe that gets nothing counts as a miss,
//! and after the policy's misses in a row the cloud is unreachable (every
//! request stays local, each within the client's bounded tries) until a
//! probe answers again.

use std::collections::{HashSet, VecDeque};
use std::sync::mpsc::{Receiver, RecvTimeoutError, SyncSender, TrySendError};
use std::sync::Arc;
use std::time::{Duration, Instant};

use homeseek_cloud::outbox::Outbox;
use homeseek_cloud::{ClientConfig, CloudClient};
use homeseek_escalation::{Decision, Policy, PolicyParams, Request};
use homeseek_keyexprs::cloud::{
    CloudCrop, CloudDecision, CloudSample, CloudSamples, MAX_DECISION_BYTES, MAX_STATUS_DECISIONS,
    MAX_STATUS_WORKERS,
};
use homeseek_keyexprs::keys::CloudWorkersAll;
use homeseek_keyexprs::{CloudSighting, EventKind, Id, ObjectEvent, Roo, TagScore};
use tracing::{debug, info, warn};

use crate::{Input, Shared};

/// The score below which a node's best tag is unsure, fixed before any
/// measurement (the tag threshold's usual value, `TH_tag`, is above it).
pub const DEFAULT_ESCALATE_BELOW: f64 = 0.5;
/// How often the link is probed while no request measures it.
pub const PROBE_PERIOD: Duration = Duration::from_secs(5);
/// Sightings waiting to be decided; beyond this they stay local.
pub(crate) const CANDIDATES: usize = 256;
/// Sightings remembered as decided, so that a node's repeats are not asked again.
const DECIDED: usize = 8192;

/// How the gateway escalates.
#[derive(Debug, Clone)]
pub struct CloudOptions {
    /// The policy's settings.
    pub policy: PolicyParams,
    /// A best score below this is unsure.
    pub escalate_below: f64,
    /// How long one worker has to answer before the next is asked.
    pub try_timeout: Duration,
}

impl CloudOptions {
    /// The policy's defaults, [`DEFAULT_ESCALATE_BELOW`], 2 s a try.
    pub fn new() -> Self {
        Self {
            policy: PolicyParams::default(),
            escalate_below: DEFAULT_ESCALATE_BELOW,
            try_timeout: Duration::from_secs(2),
        }
    }
}

impl Default for CloudOptions {
    fn default() -> Self {
        Self::new()
    }
}

/// A sighting the node was unsure of.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// The node.
    pub node: Id,
    /// Its id of the sighting.
    pub local_id: u64,
    /// The sighting's region (what its crop may show).
    pub roo: Roo,
    /// The node's best score in [0, 1]; none when it discarded the region.
    pub confidence: Option<f64>,
}

/// Whether `e` is worth asking the cloud about: a placement whose tags
/// are only `unknown` (Algorithm 1 discarded the region), or whose best
/// score is below `below`.
pub fn candidate(e: &ObjectEvent, below: f64) -> Option<Candidate> {
    if e.kind != EventKind::Placed {
        return None;
    }
    let known: Vec<&TagScore> = e
        .tags
        .iter()
        .filter(|t| t.tag.as_str() != "unknown")
        .collect();
    let confidence = known
        .iter()
        .map(|t| t.score)
        .fold(None, |m: Option<f64>, s| Some(m.map_or(s, |m| m.max(s))));
    match confidence {
        Some(c) if c >= below => None,
        c => Some(Candidate {
            node: e.node.clone(),
            local_id: e.local_id,
            roo: e.roo,
            confidence: c.map(|c| c.clamp(0.0, 1.0)),
        }),
    }
}

/// What the escalation thread is given.
pub(crate) enum Job {
    /// A committed sighting the node was unsure of.
    Escalate(Candidate),
    /// A sighting the person confirmed as `tag`, or labelled so: its crop
    /// is a labelled sample for the cloud's history.
    Learn {
        node: Id,
        local_id: u64,
        tag: homeseek_keyexprs::Tag,
        stamp_ns: u64,
    },
}

/// The escalation thread's handle.
pub(crate) struct Escalation {
    pub(crate) tx: SyncSender<Job>,
}

impl Escalation {
    /// Offers a committed sighting; never waits (a full queue keeps it local).
    pub(crate) fn offer(&self, e: &ObjectEvent, below: f64) {
        if let Some(c) = candidate(e, below) {
            if let Err(TrySendError::Full(Job::Escalate(c))) = self.tx.try_send(Job::Escalate(c)) {
                debug!(node = %c.node, local_id = c.local_id, "escalation queue full; the node's answer stands");
            }
        }
    }

    /// Offers a sighting the person confirmed or labelled as `tag`.
    pub(crate) fn learn(
        &self,
        node: &Id,
        local_id: u64,
        tag: &homeseek_keyexprs::Tag,
        stamp_ns: u64,
    ) {
        let job = Job::Learn {
            node: node.clone(),
            local_id,
            tag: tag.clone(),
            stamp_ns,
        };
        if self.tx.try_send(job).is_err() {
            warn!(node = %node, local_id, "the cloud's queue is full; this labelled crop is not sent");
        }
    }
}

/// The cloud sample id of a sighting `local_id` labelled `tag`: a fixed
/// hash of both, so that one crop labelled twice is two samples and the
/// same label sent again is one.
pub fn sample_id(local_id: u64, tag: &homeseek_keyexprs::Tag) -> u64 {
    homeseek_escalation::rendezvous::weight(tag.as_str(), &local_id.to_be_bytes()) >> 1
}

/// Most samples sent in one upload from the outbox.
const UPLOAD_BATCH: usize = 32;

/// Sends what waits in the outbox while the cloud acknowledges it; stops at
/// the first failure (the rest waits for the next try). How many went up.
fn flush(outbox: &mut Outbox, client: &CloudClient, runtime: &tokio::runtime::Handle) -> u64 {
    let mut sent = 0;
    loop {
        let (node, batch) = match outbox.oldest(UPLOAD_BATCH) {
            Ok((Some(n), b)) if !b.is_empty() => (n, b),
            Ok(_) => return sent,
            Err(e) => {
                warn!("the cloud outbox cannot be read: {e}");
                return sent;
            }
        };
        let seqs: Vec<i64> = batch.iter().map(|(s, _)| *s).collect();
        let up = CloudSamples {
            node,
            samples: batch.into_iter().map(|(_, s)| s).collect(),
        };
        match runtime.block_on(client.upload(&up)) {
            Ok(a) => {
                if let Err(e) = outbox.remove(&seqs) {
                    warn!("the cloud outbox cannot be written (the samples go again, harmlessly): {e}");
                    return sent;
                }
                sent += seqs.len() as u64;
                info!(node = %up.node, samples = seqs.len(), new = a.answer.new, held = a.answer.held, "labelled samples stored in the cloud");
            }
            Err(e) => {
                debug!("labelled samples wait for the cloud: {e}");
                return sent;
            }
        }
    }
}

/// Starts the thread, on the runtime the gateway starts on.
pub(crate) async fn start(
    shared: Arc<Shared>,
    opts: CloudOptions,
    rx: Receiver<Job>,
) -> Result<std::thread::JoinHandle<()>, crate::GatewayError> {
    let policy = Policy::new(opts.policy).map_err(|e| crate::GatewayError::Cloud(e.to_string()))?;
    let mut path = shared.db.as_os_str().to_owned();
    path.push(".cloud-outbox");
    let outbox = Outbox::open(std::path::Path::new(&path))
        .map_err(|e| crate::GatewayError::Cloud(e.to_string()))?;
    let mut cfg = ClientConfig::new(shared.home.clone());
    cfg.try_timeout = opts.try_timeout;
    let client = CloudClient::new(&shared.session, cfg)
        .await
        .map_err(|e| crate::GatewayError::Cloud(e.to_string()))?;
    let runtime = tokio::runtime::Handle::current();
    std::thread::Builder::new()
        .name("homeseek-cloud".into())
        .spawn(move || run(&shared, policy, client, outbox, rx, &runtime))
        .map_err(crate::GatewayError::Thread)
}

fn run(
    shared: &Shared,
    mut policy: Policy,
    client: CloudClient,
    mut outbox: Outbox,
    rx: Receiver<Job>,
    runtime: &tokio::runtime::Handle,
) {
    let mut decided: HashSet<(Id, u64)> = HashSet::new();
    let mut order: VecDeque<(Id, u64)> = VecDeque::new();
    let mut last_measured = Instant::now() - PROBE_PERIOD;
    // Crops sent, sightings kept local, answers that named a tag.
    let (mut sent, mut kept_local, mut named) = (0u64, 0u64, 0u64);
    report(shared, &mut policy, &client, None, (0, 0, 0));
    report_outbox(shared, &outbox);
    loop {
        if shared.stopping.load(std::sync::atomic::Ordering::SeqCst) {
            return;
        }
        let wait = PROBE_PERIOD.saturating_sub(last_measured.elapsed());
        let c = match rx.recv_timeout(wait) {
            Ok(Job::Escalate(c)) => c,
            Ok(Job::Learn {
                node,
                local_id,
                tag,
                stamp_ns,
            }) => {
                let Some(jpeg) = crate::crops::fetch_crop(shared, &node, local_id) else {
                    debug!(node = %node, local_id, "no crop to learn from");
                    continue;
                };
                let sample = CloudSample {
                    id: sample_id(local_id, &tag),
                    tag,
                    stamp_ns,
                    jpeg,
                };
                match outbox.add(&node, &sample) {
                    Ok(_) => {
                        flush(&mut outbox, &client, runtime);
                    }
                    Err(e) => {
                        warn!(node = %node, local_id, "the labelled crop could not be kept for the cloud: {e}")
                    }
                }
                report_outbox(shared, &outbox);
                continue;
            }
            Err(RecvTimeoutError::Timeout) => {
                probe(shared, &mut policy, runtime);
                last_measured = Instant::now();
                if policy.rtt().reachable() {
                    flush(&mut outbox, &client, runtime);
                }
                report(
                    shared,
                    &mut policy,
                    &client,
                    None,
                    (sent, kept_local, named),
                );
                report_outbox(shared, &outbox);
                continue;
            }
            Err(RecvTimeoutError::Disconnected) => return,
        };
        let key = (c.node.clone(), c.local_id);
        if !decided.insert(key.clone()) {
            continue;
        }
        order.push_back(key);
        if order.len() > DECIDED {
            if let Some(old) = order.pop_front() {
                decided.remove(&old);
            }
        }
        if policy.rtt().srtt_ms().is_none() {
            probe(shared, &mut policy, runtime);
            last_measured = Instant::now();
        }
        let Some(jpeg) = crate::crops::fetch_crop(shared, &c.node, c.local_id) else {
            debug!(node = %c.node, local_id = c.local_id, "no crop to send; the node's answer stands");
            continue;
        };
        let now_ns = homeseek_zenoh::hlc_now_ns(&shared.session);
        let decision = match policy.decide(&Request {
            home: shared.home.as_str(),
            now_ns,
            confidence: c.confidence,
            bytes: jpeg.len(),
        }) {
            Ok(d) => d,
            Err(e) => {
                warn!("escalation policy: {e}");
                continue;
            }
        };
        info!(node = %c.node, local_id = c.local_id, confidence = ?c.confidence, bytes = jpeg.len(), "cloud: {decision}");
        if !decision.is_remote() {
            kept_local += 1;
            let note = decision_note(&c, now_ns, &decision, "");
            report(
                shared,
                &mut policy,
                &client,
                Some(note),
                (sent, kept_local, named),
            );
            continue;
        }
        sent += 1;
        let crop = CloudCrop {
            node: c.node.clone(),
            local_id: c.local_id,
            roo: c.roo,
            jpeg,
        };
        match runtime.block_on(client.recognise(&crop)) {
            Ok(asked) => {
                last_measured = Instant::now();
                let _ = policy.rtt_mut().sample(asked.elapsed.as_secs_f64() * 1e3);
                let a = asked.answer;
                info!(node = %c.node, local_id = c.local_id, tag = ?a.tag, inliers = a.inliers, runner_up = a.runner_up, worker = %a.worker, ms = asked.elapsed.as_millis() as u64, "cloud answered");
                let outcome = match &a.tag {
                    Some(t) => format!(
                        "; {} named it {t} ({} matches) in {} ms",
                        a.worker,
                        a.inliers,
                        asked.elapsed.as_millis()
                    ),
                    None => format!("; {} was not sure either ({} matches)", a.worker, a.inliers),
                };
                named += u64::from(a.tag.is_some());
                let note = decision_note(&c, now_ns, &decision, &outcome);
                report(
                    shared,
                    &mut policy,
                    &client,
                    Some(note),
                    (sent, kept_local, named),
                );
                let Some(tag) = a.tag else { continue };
                let s = CloudSighting {
                    node: c.node,
                    local_id: c.local_id,
                    worker: a.worker,
                    tags: vec![TagScore {
                        tag,
                        score: a.inliers as f64,
                    }],
                    stamp_ns: homeseek_zenoh::hlc_now_ns(&shared.session),
                };
                let received_ns = s.stamp_ns;
                if shared.send(Input::Cloud(s, received_ns)).is_some() {
                    warn!("the cloud's answer was shed (the ingest queue is full)");
                }
            }
            Err(homeseek_cloud::CloudError::NoWorker { detail, .. }) => {
                policy.rtt_mut().miss();
                warn!(node = %c.node, local_id = c.local_id, "no cloud worker answered; the node's answer stands: {detail}");
                let note = decision_note(
                    &c,
                    now_ns,
                    &decision,
                    "; no worker answered, the node's answer stands",
                );
                report(
                    shared,
                    &mut policy,
                    &client,
                    Some(note),
                    (sent, kept_local, named),
                );
            }
            Err(e) => {
                warn!(node = %c.node, local_id = c.local_id, "cloud: {e}");
                let note = decision_note(&c, now_ns, &decision, &format!("; {e}"));
                report(
                    shared,
                    &mut policy,
                    &client,
                    Some(note),
                    (sent, kept_local, named),
                );
            }
        }
    }
}

/// Refreshes what `store/stats` says of the cloud; with `decision`, the
/// newest decision first.
fn report(
    shared: &Shared,
    policy: &mut Policy,
    client: &CloudClient,
    decision: Option<CloudDecision>,
    counts: (u64, u64, u64),
) {
    let now_ns = homeseek_zenoh::hlc_now_ns(&shared.session);
    let budget_left = u64::from(policy.remaining(shared.home.as_str(), now_ns));
    let mut st = shared
        .cloud_status
        .lock()
        .unwrap_or_else(|p| p.into_inner());
    let st = st.get_or_insert_with(Default::default);
    st.reachable = policy.rtt().reachable() && policy.rtt().srtt_ms().is_some();
    st.rtt_ms = policy.rtt().srtt_ms().map(|r| r.round().max(0.0) as u64);
    st.workers = client.workers();
    st.workers.truncate(MAX_STATUS_WORKERS);
    (st.sent, st.kept_local, st.named) = counts;
    st.budget_left = budget_left;
    if let Some(d) = decision {
        st.recent.insert(0, d);
        st.recent.truncate(MAX_STATUS_DECISIONS);
    }
}

fn report_outbox(shared: &Shared, outbox: &Outbox) {
    let waiting = outbox.len().unwrap_or(0);
    let mut st = shared
        .cloud_status
        .lock()
        .unwrap_or_else(|p| p.into_inner());
    st.get_or_insert_with(Default::default).samples_waiting = waiting;
}

fn decision_note(c: &Candidate, stamp_ns: u64, d: &Decision, outcome: &str) -> CloudDecision {
    let mut detail = format!("{d}{outcome}");
    if detail.len() > MAX_DECISION_BYTES {
        let mut cut = MAX_DECISION_BYTES;
        while !detail.is_char_boundary(cut) {
            cut -= 1;
        }
        detail.truncate(cut);
    }
    CloudDecision {
        stamp_ns,
        node: c.node.clone(),
        local_id: c.local_id,
        remote: d.is_remote(),
        reason: d.reason().to_owned(),
        detail,
    }
}

/// One round trip to wherever the workers' tokens are: a sample, or a miss
/// when no worker is alive.
fn probe(shared: &Shared, policy: &mut Policy, runtime: &tokio::runtime::Handle) {
    let key = CloudWorkersAll::new(shared.home.clone()).to_string();
    let timeout = Duration::from_millis(policy.rtt().timeout_ms().max(1.0) as u64);
    let started = Instant::now();
    match runtime.block_on(homeseek_zenoh::alive(&shared.session, &key, timeout)) {
        Ok(w) if !w.is_empty() => {
            let _ = policy
                .rtt_mut()
                .sample(started.elapsed().as_secs_f64() * 1e3);
        }
        _ => policy.rtt_mut().miss(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use homeseek_keyexprs::{Source, Tag};

    fn event(tags: &[(&str, f64)], kind: EventKind) -> ObjectEvent {
        ObjectEvent {
            node: Id::new("desk").unwrap(),
            local_id: 3,
            kind,
            stamp_ns: 1,
            tags: tags
                .iter()
                .map(|(t, s)| TagScore {
                    tag: Tag::new(t).unwrap(),
                    score: *s,
                })
                .collect(),
            roo: Roo {
                x: 0,
                y: 0,
                w: 10,
                h: 10,
            },
            position_m: None,
            source: Source::Tracking,
            placed_local_id: None,
        }
    }

    #[test]
    fn only_placements_the_node_was_unsure_of_are_candidates() {
        let c = candidate(&event(&[("unknown", 0.0)], EventKind::Placed), 0.5).unwrap();
        assert_eq!((c.local_id, c.confidence), (3, None));
        let c = candidate(
            &event(&[("book", 0.3), ("cup", 0.45)], EventKind::Placed),
            0.5,
        )
        .unwrap();
        assert_eq!(c.confidence, Some(0.45));
        assert_eq!(
            candidate(&event(&[("book", 0.8)], EventKind::Placed), 0.5),
            None
        );
        assert_eq!(
            candidate(&event(&[("book", 0.5)], EventKind::Placed), 0.5),
            None
        );
        assert_eq!(
            candidate(&event(&[("unknown", 0.0)], EventKind::Taken), 0.5),
            None
        );
        // `unknown` beside a tag does not hide the tag's score.
        let c = candidate(
            &event(&[("book", 0.2), ("unknown", 0.0)], EventKind::Placed),
            0.5,
        );
        assert_eq!(c.unwrap().confidence, Some(0.2));
    }
}
