//! How a home asks the cloud: the live workers (their tokens, followed by a
//! liveliness subscriber), ranked for each crop by rendezvous hashing
//! ([`homeseek_escalation::rendezvous`]) so that every gateway picks the
//! same worker for a crop and a worker's going moves only its own share;
//! the first is asked, and after a timeout, a refusal of its own
//! (`unavailable`, `internal`) or a lost link, the next. A crop refused as
//! bad (`bad_payload`) is not sent again: every worker would refuse it.

use std::collections::BTreeSet;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use homeseek_escalation::rendezvous;
use homeseek_keyexprs::cloud::{
    CloudAnswer, CloudCrop, CloudRetrain, CloudRetrained, CloudSamples, CloudSamplesAck,
};
use homeseek_keyexprs::keys::{
    CloudRecogniseKey, CloudRetrainKey, CloudSamplesKey, CloudWorkerKey, CloudWorkersAll,
};
use homeseek_keyexprs::{Id, Message};
use homeseek_zenoh::{query_one, zerr, QueryError};
use tracing::debug;
use zenoh::pubsub::Subscriber;
use zenoh::sample::SampleKind;
use zenoh::Session;

use crate::CloudError;

/// How a [`CloudClient`] asks.
#[derive(Debug, Clone)]
pub struct ClientConfig {
    /// The home it asks for.
    pub home: Id,
    /// How long one worker has to answer before the next is asked.
    pub try_timeout: Duration,
    /// Most workers tried for one request.
    pub max_tries: usize,
}

impl ClientConfig {
    /// Two tries of 2 s each.
    pub fn new(home: Id) -> Self {
        Self {
            home,
            try_timeout: Duration::from_secs(2),
            max_tries: 2,
        }
    }
}

/// What one request took.
#[derive(Debug, Clone)]
pub struct Asked<T> {
    /// The answer.
    pub answer: T,
    /// The worker that gave it.
    pub worker: Id,
    /// Workers asked (1 when the first answered).
    pub tries: usize,
    /// From the first try to the answer (waits for a token and failed
    /// tries included).
    pub elapsed: Duration,
    /// The answering try's own round trip: what the link and the worker
    /// took for it (what a round-trip estimate should sample).
    pub try_elapsed: Duration,
}

/// A home's handle on the cloud's workers.
pub struct CloudClient {
    session: Session,
    cfg: ClientConfig,
    workers: Arc<Mutex<BTreeSet<Id>>>,
    _watch: Subscriber<()>,
}

impl std::fmt::Debug for CloudClient {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CloudClient")
            .field("home", &self.cfg.home)
            .finish_non_exhaustive()
    }
}

impl CloudClient {
    /// Starts following the home's workers' tokens.
    pub async fn new(session: &Session, cfg: ClientConfig) -> Result<Self, CloudError> {
        let workers = Arc::new(Mutex::new(BTreeSet::new()));
        let seen = Arc::clone(&workers);
        let watch = session
            .liveliness()
            .declare_subscriber(CloudWorkersAll::new(cfg.home.clone()).to_string())
            .history(true)
            .callback(move |sample| {
                let Ok(k) = CloudWorkerKey::parse(sample.key_expr().as_str()) else {
                    debug!(key = %sample.key_expr(), "ignoring a worker token of unexpected shape");
                    return;
                };
                let mut w = seen.lock().unwrap_or_else(|p| p.into_inner());
                match sample.kind() {
                    SampleKind::Put => {
                        w.insert(k.worker);
                    }
                    SampleKind::Delete => {
                        w.remove(&k.worker);
                    }
                }
            })
            .await
            .map_err(zerr)?;
        Ok(Self {
            session: session.clone(),
            cfg,
            workers,
            _watch: watch,
        })
    }

    /// The workers alive now, by name.
    pub fn workers(&self) -> Vec<Id> {
        let w = self.workers.lock().unwrap_or_else(|p| p.into_inner());
        w.iter().cloned().collect()
    }

    /// The workers alive. When none is known yet (a client just opened,
    /// its subscriber not yet told of the tokens), it waits for one for up
    /// to a try's timeout, asking the network too every 200 ms.
    async fn live_workers(&self) -> Result<Vec<Id>, CloudError> {
        let mut known = self.workers();
        let until = Instant::now() + self.cfg.try_timeout;
        let key = CloudWorkersAll::new(self.cfg.home.clone()).to_string();
        while known.is_empty() && Instant::now() < until {
            let ask = until
                .saturating_duration_since(Instant::now())
                .min(Duration::from_millis(200))
                .max(Duration::from_millis(20));
            for k in homeseek_zenoh::alive(&self.session, &key, ask).await? {
                if let Ok(k) = CloudWorkerKey::parse(&k) {
                    known.push(k.worker);
                }
            }
            if known.is_empty() {
                tokio::time::sleep(Duration::from_millis(20)).await;
                known = self.workers();
            }
        }
        Ok(known)
    }

    /// The live workers to try for `request`, best first, at most `max_tries`.
    async fn ranked(&self, request: &[u8]) -> Result<Vec<Id>, CloudError> {
        let known = self.live_workers().await?;
        let names: Vec<&str> = known.iter().map(|w| w.as_str()).collect();
        Ok(rendezvous::rank(&names, request)
            .into_iter()
            .take(self.cfg.max_tries.max(1))
            .filter_map(|w| known.iter().find(|k| k.as_str() == w).cloned())
            .collect())
    }

    /// Asks the workers in turn until one answers.
    async fn ask<M: Message>(
        &self,
        request: &[u8],
        key_of: impl Fn(&Id) -> String,
        payload: Vec<u8>,
        try_timeout: Duration,
    ) -> Result<Asked<M>, CloudError> {
        let started = Instant::now();
        let ranked = self.ranked(request).await?;
        if ranked.is_empty() {
            return Err(CloudError::NoWorker {
                home: self.cfg.home.to_string(),
                detail: "no worker's token is alive".into(),
            });
        }
        let mut tried = Vec::new();
        for (i, w) in ranked.iter().enumerate() {
            let this_try = Instant::now();
            match query_one::<M>(
                &self.session,
                &key_of(w),
                Some(payload.clone()),
                try_timeout,
            )
            .await
            {
                Ok(answer) => {
                    return Ok(Asked {
                        answer,
                        worker: w.clone(),
                        tries: i + 1,
                        elapsed: started.elapsed(),
                        try_elapsed: this_try.elapsed(),
                    })
                }
                Err(QueryError::Remote(e)) if e.error == "bad_payload" || e.error == "bad_key" => {
                    return Err(CloudError::Refused(e.to_string()))
                }
                Err(QueryError::Remote(e)) if e.error == "not_found" => {
                    return Err(CloudError::NotFound(e.reason))
                }
                Err(e) => {
                    debug!(worker = %w, "cloud try failed: {e}");
                    tried.push(format!("{w}: {e}"));
                }
            }
        }
        Err(CloudError::NoWorker {
            home: self.cfg.home.to_string(),
            detail: tried.join("; "),
        })
    }

    /// Recognises one sighting's crop.
    pub async fn recognise(&self, crop: &CloudCrop) -> Result<Asked<CloudAnswer>, CloudError> {
        let home = self.cfg.home.clone();
        let request = rendezvous::sighting(crop.node.as_str(), crop.local_id);
        self.ask(
            &request,
            |w| CloudRecogniseKey::new(home.clone(), w.clone()).to_string(),
            crop.encode(),
            self.cfg.try_timeout,
        )
        .await
    }

    /// Has a worker train the home's nodes' models now on the whole
    /// history, waiting `within` for each try (training reads every
    /// sample); the next worker is asked when one is already training or
    /// does not answer. Nothing to train on is [`CloudError::NotFound`].
    pub async fn retrain(
        &self,
        req: &CloudRetrain,
        within: Duration,
    ) -> Result<Asked<CloudRetrained>, CloudError> {
        let home = self.cfg.home.clone();
        self.ask(
            home.as_str().as_bytes(),
            |w| CloudRetrainKey::new(home.clone(), w.clone()).to_string(),
            req.encode(),
            within,
        )
        .await
    }

    /// Sends labelled samples up, in as many payloads as they need
    /// ([`CloudSamples::batches`]); the answer, all batches' together,
    /// says they are stored. Every worker of the home serves the samples
    /// key, so a get may reach several: any one acknowledging a batch is
    /// enough (each stores a sample once). On an error, the batches before
    /// it are stored and acknowledged: sending everything again is harmless.
    pub async fn upload(&self, up: &CloudSamples) -> Result<Asked<CloudSamplesAck>, CloudError> {
        let started = Instant::now();
        let key = CloudSamplesKey::new(self.cfg.home.clone(), up.node.clone()).to_string();
        let mut total = CloudSamplesAck {
            node: up.node.clone(),
            worker: up.node.clone(),
            ids: Vec::new(),
            new: 0,
            held: 0,
        };
        let mut last = None;
        for batch in CloudSamples::batches(up.node.clone(), up.samples.clone()) {
            let (ack, worker, tries, try_elapsed) = self.upload_batch(&key, &batch).await?;
            total.ids.extend(&ack.ids);
            total.new += ack.new;
            total.held = ack.held;
            total.worker = worker.clone();
            last = Some((worker, tries, try_elapsed));
        }
        let Some((worker, tries, try_elapsed)) = last else {
            return Err(CloudError::Refused(
                "an upload needs at least one sample".into(),
            ));
        };
        Ok(Asked {
            answer: total,
            worker,
            tries,
            elapsed: started.elapsed(),
            try_elapsed,
        })
    }

    /// One batch, until some worker acknowledges it (at most `max_tries`).
    async fn upload_batch(
        &self,
        key: &str,
        batch: &CloudSamples,
    ) -> Result<(CloudSamplesAck, Id, usize, Duration), CloudError> {
        if self.live_workers().await?.is_empty() {
            return Err(CloudError::NoWorker {
                home: self.cfg.home.to_string(),
                detail: "no worker's token is alive".into(),
            });
        }
        let payload = batch.encode();
        let mut tried = Vec::new();
        for attempt in 1..=self.cfg.max_tries.max(1) {
            let this_try = Instant::now();
            let replies = homeseek_zenoh::query::<CloudSamplesAck>(
                &self.session,
                key,
                Some(payload.clone()),
                self.cfg.try_timeout,
            )
            .await?;
            let mut refused = None;
            for r in replies {
                match r {
                    Ok((_, ack)) => {
                        let worker = ack.worker.clone();
                        return Ok((ack, worker, attempt, this_try.elapsed()));
                    }
                    Err(QueryError::Remote(e))
                        if e.error == "bad_payload" || e.error == "bad_key" =>
                    {
                        refused = Some(e.to_string())
                    }
                    Err(e) => tried.push(e.to_string()),
                }
            }
            if let Some(why) = refused {
                return Err(CloudError::Refused(why));
            }
            if tried.is_empty() {
                tried.push("no reply".into());
            }
        }
        Err(CloudError::NoWorker {
            home: self.cfg.home.to_string(),
            detail: tried.join("; "),
        })
    }
}
