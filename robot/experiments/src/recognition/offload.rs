//! The cloud tier's recognition offload, measured in the recognition
//! experiment: the node recognises every VARY-ILLUM sample with its own
//! cascade, and the cloud recogniser
//! ([`homeseek_cloud_recognise::Gallery`]: verified SIFT against every
//! labelled sample of the home) may answer instead, under three policies:
//!
//! - `never`: the node's answer always stands;
//! - `always`: every crop goes to the cloud, whose answer stands when it is
//!   sure;
//! - `policy`: [`homeseek_escalation::Policy`] decides each crop from the
//!   node's confidence, the link's round trip, the node's radio energy for
//!   the crop's JPEG and the home's budget, and learns both recognisers'
//!   accuracies from the user's verdicts on the answers given.
//!
//! The cloud's samples are the home's labelled history: the training set
//! and FIXED-ILLUM, never the VARY-ILLUM crops it is tested on. The link is
//! not simulated: every request takes [`LINK_RTT_MS`], fed to the policy's
//! estimator as each reply's round trip, plus the cloud's own measured
//! recognition time. The node keeps today's parameters.

use std::collections::BTreeMap;
use std::time::Instant;

use homeseek_cloud_recognise::{Gallery, GalleryParams};
use homeseek_dualcam::energy::PowerProfile;
use homeseek_dualcam::features::Sift;
use homeseek_dualcam::image::jpeg;
use homeseek_dualcam::recognise::{Method, Outcome, Recognition};
use homeseek_escalation::{Policy, PolicyParams, Request};
use homeseek_sim::household::ObjectKind;
use serde::Serialize;

use super::{recognise_timed, Colour, Models, SampleSet};
use crate::error::Result;

/// The round trip every cloud request is taken to have, ms: a home's
/// broadband link to a cloud region nearby.
pub const LINK_RTT_MS: f64 = 60.0;
/// JPEG quality of the crops sent, as a node encodes them.
const CROP_JPEG_QUALITY: u8 = 85;
/// The home the requests are for.
const HOME: &str = "home";

/// One policy's run over the test set.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Run {
    pub correct: usize,
    pub total: usize,
    pub rate: f64,
    /// Crops sent to the cloud.
    pub requests: usize,
    /// Of them, answered by a sure cloud.
    pub cloud_answered: usize,
    /// JPEG bytes sent, in all and per query.
    pub bytes: usize,
    pub bytes_per_query: f64,
    /// Round trip and the cloud's recognition, per query (all queries), ms.
    pub added_latency_ms_per_query: f64,
    /// The policy's decisions by reason.
    pub reasons: BTreeMap<&'static str, usize>,
}

/// The three policies with one local recogniser.
#[derive(Debug, Clone, Serialize)]
pub struct LocalReport {
    /// The node's recogniser (a Table 4.3 method).
    pub local: &'static str,
    pub never: Run,
    pub always: Run,
    pub policy: Run,
    /// always − never, and policy − never, rate points.
    pub always_gain: f64,
    pub policy_gain: f64,
    /// The targets: always ≥ never + 10 points; the policy gets
    /// ≥ 80 % of always's gain with ≤ 50 % of its requests.
    pub always_gain_ge_10: bool,
    pub policy_gain_ge_80pct: bool,
    pub policy_requests_le_50pct: bool,
}

/// `summary.json`'s `cloud`.
#[derive(Debug, Clone, Serialize)]
pub struct CloudReport {
    pub test_set: &'static str,
    /// The sets the cloud's samples come from.
    pub gallery_sets: Vec<&'static str>,
    pub gallery_samples: usize,
    pub link_rtt_ms: f64,
    /// The cloud's recognition of one crop, mean, ms (this machine).
    pub cloud_recognise_ms: f64,
    pub radio_uj_per_byte: f64,
    pub policy: PolicyParams,
    pub locals: Vec<LocalReport>,
}

/// What one test sample gives, whatever the policy.
struct Case {
    truth: &'static str,
    local: Option<String>,
    confidence: Option<f64>,
    cloud: Option<String>,
    cloud_ms: f64,
    bytes: usize,
}

/// The local cascade's confidence in its best cluster, in [0, 1]: the
/// colour membership where colour decided, the combined score scaled by
/// `1 + α` where SIFT was consulted; none for a discard.
fn confidence(rec: &Recognition, alpha: f64) -> Option<f64> {
    let Outcome::Recognised { best_cluster, .. } = rec.outcome else {
        return None;
    };
    let r = rec.memberships.get(best_cluster).copied().unwrap_or(0.0);
    let c = match rec.r_sift.get(best_cluster) {
        Some(s) => (r + alpha * s) / (1.0 + alpha),
        None => r,
    };
    Some(c.clamp(0.0, 1.0))
}

/// The cloud's answer where it is sure, else the node's.
fn answered(c: &Case, remote: bool) -> Option<&str> {
    match (&c.cloud, remote) {
        (Some(t), true) => Some(t),
        _ => c.local.as_deref(),
    }
}

fn score(run: &mut Run, c: &Case, remote: bool) -> bool {
    let ok = answered(c, remote) == Some(c.truth);
    run.total += 1;
    run.correct += usize::from(ok);
    if remote {
        run.requests += 1;
        run.cloud_answered += usize::from(c.cloud.is_some());
        run.bytes += c.bytes;
        run.added_latency_ms_per_query += LINK_RTT_MS + c.cloud_ms;
    }
    ok
}

fn finish(mut run: Run) -> Run {
    let n = run.total.max(1) as f64;
    run.rate = run.correct as f64 / n;
    run.bytes_per_query = run.bytes as f64 / n;
    run.added_latency_ms_per_query /= n;
    run
}

/// The policy over the cases in order, learning from the user's verdict on
/// each answer: a local answer's verdict is the local recogniser's outcome;
/// a remote one's is the cloud's, and, when the user confirms it, also
/// says whether the node's own answer was right.
fn with_policy(params: PolicyParams, cases: &[Case]) -> Result<Run> {
    let mut policy = Policy::new(params)?;
    let mut run = Run::default();
    for (i, c) in cases.iter().enumerate() {
        // A probe before the first request: the link answers.
        if policy.rtt().samples() == 0 {
            policy.rtt_mut().sample(LINK_RTT_MS)?;
        }
        let d = policy.decide(&Request {
            home: HOME,
            now_ns: i as u64 * 60_000_000_000,
            confidence: c.confidence,
            bytes: c.bytes,
        })?;
        *run.reasons.entry(d.reason()).or_default() += 1;
        let remote = d.is_remote();
        let ok = score(&mut run, c, remote);
        if remote {
            policy.rtt_mut().sample(LINK_RTT_MS + c.cloud_ms)?;
            if c.cloud.is_some() {
                policy.accuracy_mut().record_remote(ok);
            }
            if let (Some(conf), true) = (c.confidence, ok) {
                policy
                    .accuracy_mut()
                    .record_local(conf, c.local.as_deref() == Some(c.truth))?;
            }
        } else if let Some(conf) = c.confidence {
            policy.accuracy_mut().record_local(conf, ok)?;
        }
    }
    Ok(finish(run))
}

/// Runs the comparison for the node's cascade on the camera's colour (the
/// paper's node) and on light-adapted colour.
pub(super) fn compare(
    models: &Models,
    sift: &mut Sift,
    kinds: &[ObjectKind],
    history: &[&SampleSet],
    test: &SampleSet,
) -> Result<CloudReport> {
    let mut gallery = Gallery::new(GalleryParams::default())?;
    let mut stamp_ns = 0;
    for set in history {
        for shot in &set.shots {
            for (v, crop) in shot.crops.iter().enumerate() {
                stamp_ns += 1;
                gallery.add(kinds[shot.truth].tag, &format!("view-{v}"), stamp_ns, crop)?;
            }
        }
    }
    let mut cloud: Vec<(Option<String>, f64, usize)> = Vec::with_capacity(test.shots.len());
    for shot in &test.shots {
        let crop = &shot.crops[0];
        let started = Instant::now();
        let a = gallery.recognise(crop)?;
        let ms = started.elapsed().as_secs_f64() * 1e3;
        cloud.push((a.tag, ms, jpeg(crop, CROP_JPEG_QUALITY)?.len()));
    }
    let radio_uj_per_byte = PowerProfile::dissertation().radio_tx_uj_per_byte;
    let params = PolicyParams {
        radio_uj_per_byte,
        ..PolicyParams::default()
    };
    let mut locals = Vec::new();
    for (name, colour) in [
        ("cascade_raw", Colour::Camera),
        ("cascade", Colour::LightAdapted),
    ] {
        let alpha = models.of(colour).params().alpha;
        let mut cases = Vec::with_capacity(test.shots.len());
        for (shot, (tag, ms, bytes)) in test.shots.iter().zip(&cloud) {
            let t = recognise_timed(models, sift, &shot.crops[0], Method::Cascade, colour)?;
            cases.push(Case {
                truth: kinds[shot.truth].tag,
                local: t.rec.best_tag().map(str::to_string),
                confidence: confidence(&t.rec, alpha),
                cloud: tag.clone(),
                cloud_ms: *ms,
                bytes: *bytes,
            });
        }
        let (mut never, mut always) = (Run::default(), Run::default());
        for c in &cases {
            score(&mut never, c, false);
            score(&mut always, c, true);
        }
        let (never, always) = (finish(never), finish(always));
        let policy = with_policy(params, &cases)?;
        let always_gain = always.rate - never.rate;
        let policy_gain = policy.rate - never.rate;
        locals.push(LocalReport {
            local: name,
            always_gain_ge_10: always_gain >= 0.10 - 1e-9,
            policy_gain_ge_80pct: always_gain > 0.0 && policy_gain >= 0.8 * always_gain - 1e-9,
            policy_requests_le_50pct: 2 * policy.requests <= always.requests,
            always_gain,
            policy_gain,
            never,
            always,
            policy,
        });
    }
    let n = cloud.len().max(1) as f64;
    Ok(CloudReport {
        test_set: test.name,
        gallery_sets: history.iter().map(|s| s.name).collect(),
        gallery_samples: gallery.samples().len(),
        link_rtt_ms: LINK_RTT_MS,
        cloud_recognise_ms: cloud.iter().map(|c| c.1).sum::<f64>() / n,
        radio_uj_per_byte,
        policy: params,
        locals,
    })
}
