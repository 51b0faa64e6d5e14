//! Search requests on `agents/<agent>/search` (a dry run answered with
//! the agent's offer, a real one started on a thread of its own) and
//! cancels on `search/<search_id>/cancel`.

use std::sync::atomic::Ordering;
use std::sync::Arc;

use homeseek_keyexprs::agents::{SearchAccepted, SearchCancel, SearchRequest};
use homeseek_keyexprs::keys::SearchCancelKey;
use homeseek_keyexprs::{DecodeCtx, ErrorReply, Message};
use homeseek_zenoh::{reply, reply_error};
use tracing::{info, warn};
use zenoh::query::Query;

use crate::control::RunControl;
use crate::node::Shared;
use crate::offer::same_estimate;

/// How many cancelled search ids an agent remembers.
const CANCELS_REMEMBERED: usize = 256;

/// An error reply with its code, the parameter at fault and the reason.
pub(crate) fn err(code: &str, param: Option<&str>, reason: impl Into<String>) -> ErrorReply {
    ErrorReply {
        error: code.into(),
        param: param.map(Into::into),
        reason: reason.into(),
    }
}

impl Shared {
    /// A SearchCancel: stops the running search if it is the one named.
    pub(crate) fn on_cancel(&self, key: &str, msg: &SearchCancel) {
        match SearchCancelKey::parse(key) {
            Ok(k) if k.search_id == msg.search_id => {}
            _ => {
                warn!("cancel on {key} names search {}: ignored", msg.search_id);
                return;
            }
        }
        {
            let mut gone = self.cancelled.lock().unwrap_or_else(|p| p.into_inner());
            if !gone.contains(&msg.search_id) {
                gone.push_back(msg.search_id);
                while gone.len() > CANCELS_REMEMBERED {
                    gone.pop_front();
                }
            }
        }
        match self.running() {
            Some(run) if run.search_id == msg.search_id => {
                info!(agent = %self.cfg.agent, "search {} cancelled by {}: {}", msg.search_id, msg.by, msg.reason);
                run.cancel(format!("cancelled by {}: {}", msg.by, msg.reason));
            }
            _ => {}
        }
    }

    pub(crate) fn on_search(this: &Arc<Self>, q: Query) {
        let bytes = q
            .payload()
            .map(|p| p.to_bytes().into_owned())
            .unwrap_or_default();
        let req = match SearchRequest::decode(&bytes, &DecodeCtx::at(this.clock.now_ns())) {
            Ok(d) => d.msg,
            Err(e) => {
                let _ = reply_error(&q, &err("bad_payload", None, format!("SearchRequest: {e}")));
                return;
            }
        };
        if let Some(owner) = &req.owner {
            let home_prefix = format!("homeseek/{}/", this.cfg.home);
            if !owner.starts_with(&home_prefix) {
                let _ = reply_error(
                    &q,
                    &err(
                        "bad_payload",
                        Some("owner"),
                        format!("`{owner}` is not a token of home {}", this.cfg.home),
                    ),
                );
                return;
            }
        }
        if !req.dry_run
            && this
                .cancelled
                .lock()
                .unwrap_or_else(|p| p.into_inner())
                .contains(&req.search_id)
        {
            let _ = reply_error(
                &q,
                &err(
                    "cancelled",
                    None,
                    format!("search {} was cancelled", req.search_id),
                ),
            );
            return;
        }
        if this.busy.load(Ordering::SeqCst) {
            let _ = reply_error(
                &q,
                &err(
                    "busy",
                    None,
                    format!("{} is already searching", this.cfg.agent),
                ),
            );
            return;
        }
        // The manager's dry run and then its real request for the same
        // search share one estimate: the real one takes what the dry run left.
        let cached = this
            .offer
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .take()
            .filter(|(asked, _)| same_estimate(asked, &req));
        let estimate = match cached {
            Some((_, e)) => e,
            None => {
                let agent = match this.agent_here() {
                    Ok(a) => a,
                    Err(why) => {
                        let why = format!("it cannot search from where it is: {why}");
                        let _ = reply_error(&q, &err("unavailable", None, why));
                        return;
                    }
                };
                match this.estimate(agent.as_ref(), &req) {
                    Ok(e) => e,
                    Err(e) => {
                        let _ = reply_error(&q, &e);
                        return;
                    }
                }
            }
        };
        let (visible_mass, utility) = (estimate.visible_mass, estimate.utility);
        let offer = SearchAccepted {
            search_id: req.search_id,
            agent: this.cfg.agent.clone(),
            started: !req.dry_run && visible_mass > 0.0,
            visible_mass: visible_mass.clamp(0.0, 1.0),
            expected_time_s: if utility > 0.0 {
                visible_mass / utility
            } else {
                0.0
            },
            utility_per_s: utility,
        };
        if !req.dry_run && this.busy.swap(true, Ordering::SeqCst) {
            let _ = reply_error(&q, &err("busy", None, "another search started first"));
            return;
        }
        let run = (!req.dry_run && offer.started).then(|| {
            let backend = this.backend.clone();
            Arc::new(RunControl::new(&req).on_stop(move || backend.interrupt()))
        });
        if !req.dry_run && run.is_none() {
            // It sees nothing of the prior: the offer says so, and it stays free.
            this.busy.store(false, Ordering::SeqCst);
        }
        if let Some(run) = &run {
            *this.running.lock().unwrap_or_else(|p| p.into_inner()) = Some(run.clone());
        }
        if let Err(e) = reply(&q, q.key_expr().as_str(), &offer) {
            warn!("search reply: {e}");
        }
        drop(q);
        if req.dry_run {
            *this.offer.lock().unwrap_or_else(|p| p.into_inner()) = Some((req, estimate));
            return;
        }
        let Some(run) = run else {
            return;
        };
        let s = this.clone();
        let spawned = std::thread::Builder::new()
            .name(format!("search-{}", this.cfg.agent))
            .spawn(move || {
                s.run_search(&req, &estimate.prior, visible_mass, &run);
                *s.running.lock().unwrap_or_else(|p| p.into_inner()) = None;
                s.busy.store(false, Ordering::SeqCst);
            });
        if let Err(e) = spawned {
            *this.running.lock().unwrap_or_else(|p| p.into_inner()) = None;
            this.busy.store(false, Ordering::SeqCst);
            warn!("could not start the search thread: {e}");
        }
    }
}
