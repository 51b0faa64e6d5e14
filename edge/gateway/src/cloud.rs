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
use homeseek_keyexprs::keys::CloudRecogniseKey;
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
/// score is below `below`, and whose region is a crop's (at most
/// [`MAX_CROP_SIDE_PX`] a side), not most of a scene.
pub fn candidate(e: &ObjectEvent, below: f64) -> Option<Candidate> {
    if e.kind != EventKind::Placed || e.roo.w > MAX_CROP_SIDE_PX || e.roo.h > MAX_CROP_SIDE_PX {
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
    /// A sighting the person confirmed, or labelled, is wanted in the
    /// outbox: its crop is a labelled sample for the cloud's history.
    Learn,
    /// What the person's verdict says of each recogniser's answer.
    Outcome(Outcome),
    /// The gateway stops: keep what waits to be learnt, then end.
    Stop,
}

/// Whether each recogniser named a sighting rightly, by the person's
/// verdict: what the escalation policy's accuracies learn from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Outcome {
    /// The node's best score (its confidence, in [0, 1]) and whether its
    /// best tag was right; `None` when it named nothing (only `unknown`)
    /// or the verdict does not say.
    pub local: Option<(f64, bool)>,
    /// Whether the cloud's tag was right; `None` when the cloud named
    /// nothing for it or the verdict does not say.
    pub remote: Option<bool>,
}

/// What `verdict` on `sighting` (tagged `tag`, relabelled `label`) says
/// of its node's best tag and of the cloud's: `valid` makes `tag` the
/// truth, `label` makes `label` the truth, `invalid` says `tag` is wrong
/// (so each recogniser that named `tag` was wrong, and of one that named
/// something else it says nothing).
pub fn outcome(
    sighting: &homeseek_store::core::Member,
    verdict: homeseek_keyexprs::Verdict,
    tag: &homeseek_keyexprs::Tag,
    label: Option<&homeseek_keyexprs::Tag>,
) -> Option<Outcome> {
    use homeseek_keyexprs::Verdict;
    let best = |tags: &[TagScore]| {
        tags.iter()
            .filter(|t| t.tag.as_str() != "unknown")
            .max_by(|a, b| a.score.total_cmp(&b.score))
            .map(|t| (t.tag.clone(), t.score))
    };
    let judge = |named: &homeseek_keyexprs::Tag| -> Option<bool> {
        match verdict {
            Verdict::Valid => Some(named == tag),
            Verdict::Label => label.map(|l| named == l),
            Verdict::Invalid => (named == tag).then_some(false),
            Verdict::Same | Verdict::Different => None,
        }
    };
    let local = best(&sighting.tags)
        .and_then(|(t, score)| judge(&t).map(|right| (score.clamp(0.0, 1.0), right)));
    let remote = best(&sighting.cloud).and_then(|(t, _)| judge(&t));
    (local.is_some() || remote.is_some()).then_some(Outcome { local, remote })
}

/// The escalation thread's handle.
pub(crate) struct Escalation {
    pub(crate) tx: SyncSender<Job>,
    /// The outbox, for the ingest thread to want crops in.
    pub(crate) wanted: std::sync::Mutex<Outbox>,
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

    /// Tells the policy how each recogniser did on a sighting.
    pub(crate) fn outcome(&self, o: Outcome) {
        if self.tx.try_send(Job::Outcome(o)).is_err() {
            debug!("the cloud's queue is full; an outcome is not counted");
        }
    }

    /// Wants the crop of a sighting the person confirmed or labelled as
    /// `tag` (at `stamp_ns`), durably, then wakes the escalation thread to
    /// take it: called before the feedback is acknowledged, so that a
    /// gateway killed after the acknowledgement still has it to send.
    pub(crate) fn learn(
        &self,
        node: &Id,
        local_id: u64,
        tag: &homeseek_keyexprs::Tag,
        stamp_ns: u64,
    ) {
        let mut o = self.wanted.lock().unwrap_or_else(|p| p.into_inner());
        if let Err(e) = o.want(node, local_id, tag, stamp_ns) {
            warn!(node = %node, local_id, "the labelled crop could not be kept for the cloud: {e}");
            return;
        }
        // A full queue is no loss: the thread takes what is wanted anyway.
        let _ = self.tx.try_send(Job::Learn);
    }
}

/// Where the gateway's outbox for the cloud is: beside its store.
pub(crate) fn outbox_path(db: &std::path::Path) -> std::path::PathBuf {
    let mut path = db.as_os_str().to_owned();
    path.push(".cloud-outbox");
    path.into()
}

/// A wanted crop not taken after this long is given up (its node has
/// long forgotten it).
const WANTED_FOR_NS: u64 = 24 * 3600 * 1_000_000_000;
/// Wanted crops not taken yet are tried again this often.
const WANTED_RETRY: Duration = Duration::from_secs(30);

/// The cloud sample id of a sighting `local_id` labelled `tag`: a fixed
/// hash of both, so that one crop labelled twice is two samples and the
/// same label sent again is one.
pub fn sample_id(local_id: u64, tag: &homeseek_keyexprs::Tag) -> u64 {
    homeseek_escalation::rendezvous::weight(tag.as_str(), &local_id.to_be_bytes()) >> 1
}

/// Most samples sent in one upload from the outbox.
const UPLOAD_BATCH: usize = 32;

/// Starts the thread, on the runtime the gateway starts on.
pub(crate) async fn start(
    shared: Arc<Shared>,
    opts: CloudOptions,
    rx: Receiver<Job>,
) -> Result<std::thread::JoinHandle<()>, crate::GatewayError> {
    let policy = Policy::new(opts.policy)?;
    let outbox = Outbox::open(&outbox_path(&shared.db))?;
    let mut cfg = ClientConfig::new(shared.home.clone());
    cfg.try_timeout = opts.try_timeout;
    let client = CloudClient::new(&shared.session, cfg).await?;
    let runtime = tokio::runtime::Handle::current();
    std::thread::Builder::new()
        .name("homeseek-cloud".into())
        .spawn(move || run(&shared, policy, client, outbox, rx, &runtime))
        .map_err(crate::GatewayError::Thread)
}

/// Largest region whose crop leaves the home, px a side (a node's whole
/// high-power image is 640 × 480: a region as large is a scene).
pub const MAX_CROP_SIDE_PX: u32 = 400;

/// The crop of `node`'s sighting `local_id` as it may leave the home: the
/// region the store holds for it no larger than [`MAX_CROP_SIDE_PX`], the
/// gateway's copy or the JPEG its node serves, checked against it
/// (`crops::crop_of_sighting`, kept as a copy when fetched), then
/// decoded and encoded again ([`homeseek_cloud::reencode_crop`]) so that
/// only the crop's pixels go. `Err` says why there is none.
fn crop_for_cloud(shared: &Shared, node: &Id, local_id: u64) -> Result<(Vec<u8>, Roo), String> {
    let roo = homeseek_store::read_core(&shared.core)
        .roo_of(node, local_id)
        .ok_or("the store holds no such sighting")?;
    if roo.w > MAX_CROP_SIDE_PX || roo.h > MAX_CROP_SIDE_PX {
        return Err(format!(
            "its region is {}×{} px, more than {MAX_CROP_SIDE_PX} px a side: too much of the scene",
            roo.w, roo.h
        ));
    }
    let bytes = crate::crops::crop_of_sighting(shared, node, local_id).ok_or(
        "the gateway keeps no copy of it and its node serves none (or not one of its region)",
    )?;
    let (jpeg, _, _) = homeseek_cloud::reencode_crop(&bytes, &roo).map_err(|e| e.to_string())?;
    Ok((jpeg, roo))
}

/// The escalation thread: its policy, the cloud's client, the outbox and
/// what it has decided.
struct Escalator<'a> {
    shared: &'a Shared,
    policy: Policy,
    client: CloudClient,
    outbox: Outbox,
    runtime: &'a tokio::runtime::Handle,
    decided: HashSet<(Id, u64)>,
    order: VecDeque<(Id, u64)>,
    last_measured: Instant,
    /// When wanted crops were last taken.
    last_wanted: Instant,
    /// Crops sent, sightings kept local, answers that named a tag.
    sent: u64,
    kept_local: u64,
    named: u64,
}

impl Escalator<'_> {
    fn reachable(&self) -> bool {
        self.policy.rtt().reachable() && self.policy.rtt().srtt_ms().is_some()
    }

    /// Refreshes what `store/stats` says of the cloud; with `decision`,
    /// the newest decision first.
    fn report(&mut self, decision: Option<CloudDecision>) {
        let now_ns = homeseek_zenoh::hlc_now_ns(&self.shared.session);
        let budget_left = u64::from(self.policy.remaining(self.shared.home.as_str(), now_ns));
        let waiting = match self
            .outbox
            .len()
            .and_then(|n| Ok(n + self.outbox.wanted_len()?))
        {
            Ok(n) => n,
            Err(e) => {
                warn!("the cloud outbox cannot be read: {e}");
                0
            }
        };
        let reachable = self.reachable();
        let mut st = self
            .shared
            .cloud_status
            .lock()
            .unwrap_or_else(|p| p.into_inner());
        let st = st.get_or_insert_with(Default::default);
        st.reachable = reachable;
        st.rtt_ms = self
            .policy
            .rtt()
            .srtt_ms()
            .map(|r| r.round().max(0.0) as u64);
        st.workers = self.client.workers();
        st.workers.truncate(MAX_STATUS_WORKERS);
        (st.sent, st.kept_local, st.named) = (self.sent, self.kept_local, self.named);
        st.budget_left = budget_left;
        st.samples_waiting = waiting;
        if let Some(d) = decision {
            st.recent.insert(0, d);
            st.recent.truncate(MAX_STATUS_DECISIONS);
        }
    }

    /// One round trip to a live worker (a get without payload, which it
    /// refuses at once): a sample, or a miss when none answers or none is
    /// alive. A reply from a router that merely knows the tokens would not
    /// say the link to the workers works; this does.
    fn probe(&mut self) {
        self.last_measured = Instant::now();
        let Some(w) = self.client.workers().into_iter().next() else {
            self.policy.rtt_mut().miss();
            return;
        };
        let key = CloudRecogniseKey::new(self.shared.home.clone(), w).to_string();
        let timeout = Duration::from_millis(self.policy.rtt().timeout_ms().max(1.0) as u64);
        let started = Instant::now();
        let asked = homeseek_zenoh::query_raw(&self.shared.session, &key, None, timeout);
        match self.runtime.block_on(asked) {
            Ok(replies) if !replies.is_empty() => {
                let _ = self
                    .policy
                    .rtt_mut()
                    .sample(started.elapsed().as_secs_f64() * 1e3);
            }
            _ => self.policy.rtt_mut().miss(),
        }
    }

    /// Probes (and sends what the outbox holds, when the cloud answers)
    /// once [`PROBE_PERIOD`] has passed without a measurement, whether or
    /// not requests keep coming.
    fn measure_if_due(&mut self) {
        if self.last_measured.elapsed() < PROBE_PERIOD {
            return;
        }
        self.probe();
        if self.last_wanted.elapsed() >= WANTED_RETRY {
            self.take_wanted();
        }
        if self.reachable() {
            self.flush();
        }
        self.report(None);
    }

    /// Sends what waits in the outbox while the cloud acknowledges it. A
    /// batch the cloud refuses as bad is dropped (said once), so that it
    /// cannot hold up the rest; any other failure stops (the rest waits for
    /// the next try).
    fn flush(&mut self) {
        loop {
            let (node, batch) = match self.outbox.oldest(UPLOAD_BATCH) {
                Ok((Some(n), b)) if !b.is_empty() => (n, b),
                Ok(_) => return,
                Err(e) => {
                    warn!("the cloud outbox cannot be read: {e}");
                    return;
                }
            };
            let seqs: Vec<i64> = batch.iter().map(|(s, _)| *s).collect();
            let up = CloudSamples {
                node,
                samples: batch.into_iter().map(|(_, s)| s).collect(),
            };
            match self.runtime.block_on(self.client.upload(&up)) {
                Ok(a) => {
                    info!(node = %up.node, samples = seqs.len(), new = a.answer.new, held = a.answer.held, "labelled samples stored in the cloud");
                }
                Err(homeseek_cloud::CloudError::Refused(why)) => {
                    warn!(node = %up.node, samples = seqs.len(), "the cloud refused labelled samples; they are dropped: {why}");
                }
                Err(e) => {
                    debug!("labelled samples wait for the cloud: {e}");
                    return;
                }
            }
            if let Err(e) = self.outbox.remove(&seqs) {
                warn!("the cloud outbox cannot be written (the samples go again, harmlessly): {e}");
                return;
            }
        }
    }

    /// Learns each recogniser's accuracy from a verdict.
    fn count(&mut self, o: Outcome) {
        let acc = self.policy.accuracy_mut();
        if let Some((confidence, right)) = o.local {
            if let Err(e) = acc.record_local(confidence, right) {
                debug!("an outcome not counted: {e}");
            }
        }
        if let Some(right) = o.remote {
            acc.record_remote(right);
        }
        debug!(
            local = ?o.local,
            remote = ?o.remote,
            remote_accuracy = acc.remote(),
            "recognisers' accuracy learnt from a verdict"
        );
    }

    /// Sightings the person confirmed or labelled: their crops taken into
    /// the outbox, then sent when they can be.
    fn learn(&mut self) {
        self.take_wanted();
        if self.reachable() {
            self.flush();
        }
        self.report(None);
    }

    /// Takes the crop of every wanted sighting whose crop the gateway can
    /// get now (its copy, or its node's) into the outbox's samples; one it
    /// cannot waits for the next try, and is given up after a day.
    fn take_wanted(&mut self) {
        self.last_wanted = Instant::now();
        let wanted = match self.outbox.wanted(UPLOAD_BATCH) {
            Ok(w) => w,
            Err(e) => return warn!("the cloud outbox cannot be read: {e}"),
        };
        let now_ns = homeseek_zenoh::hlc_now_ns(&self.shared.session);
        for w in wanted {
            let taken = match crop_for_cloud(self.shared, &w.node, w.local_id) {
                Ok((jpeg, _)) => {
                    let sample = CloudSample {
                        id: sample_id(w.local_id, &w.tag),
                        tag: w.tag.clone(),
                        // The gateway's clock: the cloud refuses stamps ahead of its own.
                        stamp_ns: w.stamp_ns,
                        jpeg,
                    };
                    self.outbox.fulfil(&w, &sample)
                }
                Err(why) if now_ns.saturating_sub(w.stamp_ns) > WANTED_FOR_NS => {
                    warn!(node = %w.node, local_id = w.local_id, "a labelled crop given up after a day: {why}");
                    self.outbox.unwant(&w)
                }
                Err(why) => {
                    debug!(node = %w.node, local_id = w.local_id, "a labelled crop waits for its crop: {why}");
                    Ok(())
                }
            };
            if let Err(e) = taken {
                warn!(node = %w.node, local_id = w.local_id, "the cloud outbox: {e}");
            }
        }
    }

    /// Whether `c` is new (a node repeats what the store has not acked).
    fn first_time(&mut self, c: &Candidate) -> bool {
        let key = (c.node.clone(), c.local_id);
        if !self.decided.insert(key.clone()) {
            return false;
        }
        self.order.push_back(key);
        if self.order.len() > DECIDED {
            if let Some(old) = self.order.pop_front() {
                self.decided.remove(&old);
            }
        }
        true
    }

    fn decide(&mut self, c: &Candidate, bytes: usize, now_ns: u64) -> Option<Decision> {
        let req = Request {
            home: self.shared.home.as_str(),
            now_ns,
            confidence: c.confidence,
            bytes,
        };
        match self.policy.decide(&req) {
            Ok(d) => Some(d),
            Err(e) => {
                warn!("escalation policy: {e}");
                None
            }
        }
    }

    /// Keeps `c` local for `decision`, said.
    fn keep_local(&mut self, c: &Candidate, now_ns: u64, decision: &Decision) {
        info!(node = %c.node, local_id = c.local_id, confidence = ?c.confidence, "cloud: {decision}");
        self.kept_local += 1;
        let note = decision_note(c, now_ns, decision, "");
        self.report(Some(note));
    }

    /// Decides one unsure sighting and, when it pays, asks the cloud.
    fn escalate(&mut self, c: Candidate) {
        if !self.first_time(&c) {
            return;
        }
        if self.policy.rtt().srtt_ms().is_none() {
            self.probe();
        }
        let now_ns = homeseek_zenoh::hlc_now_ns(&self.shared.session);
        // Unreachable, or the budget spent: local, without asking the node
        // for its crop (its radio is spent for nothing otherwise).
        if !self.reachable() || self.policy.remaining(self.shared.home.as_str(), now_ns) == 0 {
            if let Some(d) = self.decide(&c, 0, now_ns) {
                if !d.is_remote() {
                    return self.keep_local(&c, now_ns, &d);
                }
                // The probe above may have made it reachable; spent, so go on.
                return self.ask(c, now_ns, d);
            }
            return;
        }
        let (jpeg, roo) = match crop_for_cloud(self.shared, &c.node, c.local_id) {
            Ok(j) => j,
            Err(why) => {
                debug!(node = %c.node, local_id = c.local_id, "no crop to send, the node's answer stands: {why}");
                return;
            }
        };
        let Some(d) = self.decide(&c, jpeg.len(), now_ns) else {
            return;
        };
        if !d.is_remote() {
            return self.keep_local(&c, now_ns, &d);
        }
        self.send(c, now_ns, d, jpeg, roo);
    }

    /// A remote decision made before the crop was fetched.
    fn ask(&mut self, c: Candidate, now_ns: u64, d: Decision) {
        match crop_for_cloud(self.shared, &c.node, c.local_id) {
            Ok((jpeg, roo)) => self.send(c, now_ns, d, jpeg, roo),
            Err(why) => {
                debug!(node = %c.node, local_id = c.local_id, "no crop to send, the node's answer stands: {why}")
            }
        }
    }

    fn send(&mut self, c: Candidate, now_ns: u64, d: Decision, jpeg: Vec<u8>, roo: Roo) {
        info!(node = %c.node, local_id = c.local_id, confidence = ?c.confidence, bytes = jpeg.len(), "cloud: {d}");
        self.sent += 1;
        let crop = CloudCrop {
            node: c.node.clone(),
            local_id: c.local_id,
            roo,
            jpeg,
        };
        let outcome = match self.runtime.block_on(self.client.recognise(&crop)) {
            Ok(asked) => {
                self.last_measured = Instant::now();
                let _ = self
                    .policy
                    .rtt_mut()
                    .sample(asked.try_elapsed.as_secs_f64() * 1e3);
                let a = asked.answer;
                let ms = asked.elapsed.as_millis();
                info!(node = %c.node, local_id = c.local_id, tag = ?a.tag, inliers = a.inliers, runner_up = a.runner_up, worker = %a.worker, ms = ms as u64, "cloud answered");
                let outcome = match &a.tag {
                    Some(t) => format!(
                        "; {} named it {t} ({} matches) in {ms} ms",
                        a.worker, a.inliers
                    ),
                    None => format!("; {} was not sure either ({} matches)", a.worker, a.inliers),
                };
                if let Some(tag) = a.tag {
                    self.named += 1;
                    let s = CloudSighting {
                        node: c.node.clone(),
                        local_id: c.local_id,
                        worker: a.worker,
                        tags: vec![TagScore {
                            tag,
                            score: a.inliers as f64,
                        }],
                        stamp_ns: homeseek_zenoh::hlc_now_ns(&self.shared.session),
                    };
                    let received_ns = s.stamp_ns;
                    if self.shared.send(Input::Cloud(s, received_ns)).is_some() {
                        warn!("the cloud's answer was shed (the ingest queue is full)");
                    }
                }
                outcome
            }
            Err(homeseek_cloud::CloudError::NoWorker { detail, .. }) => {
                self.policy.rtt_mut().miss();
                warn!(node = %c.node, local_id = c.local_id, "no cloud worker answered; the node's answer stands: {detail}");
                "; no worker answered, the node's answer stands".to_owned()
            }
            Err(e) => {
                warn!(node = %c.node, local_id = c.local_id, "cloud: {e}");
                format!("; {e}")
            }
        };
        let note = decision_note(&c, now_ns, &d, &outcome);
        self.report(Some(note));
    }
}

fn run(
    shared: &Shared,
    policy: Policy,
    client: CloudClient,
    outbox: Outbox,
    rx: Receiver<Job>,
    runtime: &tokio::runtime::Handle,
) {
    let mut e = Escalator {
        shared,
        policy,
        client,
        outbox,
        runtime,
        decided: HashSet::new(),
        order: VecDeque::new(),
        last_measured: Instant::now() - PROBE_PERIOD,
        last_wanted: Instant::now() - WANTED_RETRY,
        sent: 0,
        kept_local: 0,
        named: 0,
    };
    e.report(None);
    loop {
        if shared.stopping.load(std::sync::atomic::Ordering::SeqCst) {
            return;
        }
        e.measure_if_due();
        let wait = PROBE_PERIOD.saturating_sub(e.last_measured.elapsed());
        match rx.recv_timeout(wait) {
            Ok(Job::Escalate(c)) => e.escalate(c),
            Ok(Job::Learn) => e.learn(),
            Ok(Job::Outcome(o)) => e.count(o),
            // What waits to be learnt is on disk: it is taken after the next start.
            Ok(Job::Stop) => return,
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => return,
        }
    }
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
        // A region most of a scene wide never leaves the home.
        let mut wide = event(&[("unknown", 0.0)], EventKind::Placed);
        wide.roo.w = MAX_CROP_SIDE_PX + 1;
        assert_eq!(candidate(&wide, 0.5), None);
        wide.roo.w = MAX_CROP_SIDE_PX;
        assert!(candidate(&wide, 0.5).is_some());
        // `unknown` beside a tag does not hide the tag's score.
        let c = candidate(
            &event(&[("book", 0.2), ("unknown", 0.0)], EventKind::Placed),
            0.5,
        );
        assert_eq!(c.unwrap().confidence, Some(0.2));
    }

    fn member(local: &[(&str, f64)], cloud: &[(&str, f64)]) -> homeseek_store::core::Member {
        let scored = |v: &[(&str, f64)]| {
            v.iter()
                .map(|(t, s)| TagScore {
                    tag: Tag::new(t).unwrap(),
                    score: *s,
                })
                .collect()
        };
        homeseek_store::core::Member {
            node: Id::new("desk").unwrap(),
            local_id: 3,
            stamp_ns: 1,
            position_m: None,
            tags: scored(local),
            received_ns: 1,
            placed_local_id: None,
            roo: Roo {
                x: 0,
                y: 0,
                w: 10,
                h: 10,
            },
            cloud: scored(cloud),
        }
    }

    #[test]
    fn a_verdict_says_which_recogniser_was_right() {
        use homeseek_keyexprs::Verdict;
        let t = |s: &str| Tag::new(s).unwrap();
        // The node thought book (0.3), the cloud said cup; the person says cup.
        let m = member(&[("book", 0.3), ("cup", 0.1)], &[("cup", 40.0)]);
        let o = outcome(&m, Verdict::Label, &t("book"), Some(&t("cup"))).unwrap();
        assert_eq!(o.local, Some((0.3, false)));
        assert_eq!(o.remote, Some(true));
        let o = outcome(&m, Verdict::Valid, &t("book"), None).unwrap();
        assert_eq!((o.local, o.remote), (Some((0.3, true)), Some(false)));
        // `invalid` for book: the node was wrong; of the cloud's cup it says nothing.
        let o = outcome(&m, Verdict::Invalid, &t("book"), None).unwrap();
        assert_eq!((o.local, o.remote), (Some((0.3, false)), None));
        // A discarded region has no local answer; with no cloud answer, no outcome.
        let unsure = member(&[("unknown", 0.0)], &[]);
        assert_eq!(outcome(&unsure, Verdict::Valid, &t("book"), None), None);
        let asked = member(&[("unknown", 0.0)], &[("book", 12.0)]);
        let o = outcome(&asked, Verdict::Valid, &t("book"), None).unwrap();
        assert_eq!((o.local, o.remote), (None, Some(true)));
        // Same and different say nothing of either.
        assert_eq!(outcome(&m, Verdict::Same, &t("book"), None), None);
        // A score above 1 counts as full confidence.
        let sure = member(&[("book", 1.7)], &[]);
        let o = outcome(&sure, Verdict::Valid, &t("book"), None).unwrap();
        assert_eq!(o.local, Some((1.0, true)));
    }
}
