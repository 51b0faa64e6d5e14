//! A running search's stop switch ([`RunControl`]): a cancel, the owner
//! gone, the wait run out or the node shutting down throws it, and every
//! wait of the search thread wakes on it.

use std::sync::{Condvar, Mutex};
use std::time::Duration;

use homeseek_keyexprs::agents::SearchRequest;

/// The stop switch of one running search: whoever notices first that the
/// search must end (a cancel, the owner gone, the wait run out, the node
/// shutting down) says why, and every wait of the search thread wakes.
pub(crate) struct RunControl {
    pub(crate) search_id: u64,
    pub(crate) tag: homeseek_keyexprs::Tag,
    why: Mutex<Option<String>>,
    wake: Condvar,
    /// Told once when the search is stopped (the backend's interrupt).
    on_stop: Option<Box<dyn Fn() + Send + Sync>>,
}

impl RunControl {
    pub(crate) fn new(req: &SearchRequest) -> Self {
        Self {
            search_id: req.search_id,
            tag: req.tag.clone(),
            why: Mutex::new(None),
            wake: Condvar::new(),
            on_stop: None,
        }
    }

    /// Calls `f` once, when the search is stopped.
    pub(crate) fn on_stop(mut self, f: impl Fn() + Send + Sync + 'static) -> Self {
        self.on_stop = Some(Box::new(f));
        self
    }

    /// Stops the search for `why`; the first reason given stays.
    pub(crate) fn cancel(&self, why: impl Into<String>) {
        let mut g = self.why.lock().unwrap_or_else(|p| p.into_inner());
        let first = g.is_none();
        if first {
            *g = Some(why.into());
        }
        self.wake.notify_all();
        drop(g);
        if first {
            if let Some(f) = &self.on_stop {
                f();
            }
        }
    }

    /// Why the search must stop, once it must.
    pub(crate) fn stopped(&self) -> Option<String> {
        self.why.lock().unwrap_or_else(|p| p.into_inner()).clone()
    }

    /// Waits `d`, or less when the search is stopped meanwhile; says whether it was.
    pub(crate) fn sleep(&self, d: Duration) -> bool {
        let g = self.why.lock().unwrap_or_else(|p| p.into_inner());
        let (g, _) = self
            .wake
            .wait_timeout_while(g, d, |why| why.is_none())
            .unwrap_or_else(|p| p.into_inner());
        g.is_some()
    }
}
