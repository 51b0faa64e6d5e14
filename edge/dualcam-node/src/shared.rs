//! What the sensing thread shares with the zenoh side: the ring, the
//! status, the unacknowledged events, the gateways alive, and the commands
//! queued for the sensing thread.

use std::sync::atomic::{AtomicBool, AtomicU64};
use std::sync::mpsc;
use std::sync::Mutex;

use homeseek_keyexprs::cloud::CloudModel;
use homeseek_keyexprs::edge::EdgeStatus;
use homeseek_keyexprs::EdgeFeedback;

use crate::ring::Ring;
use crate::unacked::Unacked;

pub(crate) enum Cmd {
    Feedback(EdgeFeedback),
    QueryWake {
        bytes: usize,
    },
    /// A model the cloud trained for this node.
    Model(CloudModel),
    /// A reply to the model fetch that was not a model, with why.
    ModelRefused(String),
}

pub(crate) struct Shared {
    pub(crate) ring: Mutex<Ring>,
    pub(crate) status: Mutex<EdgeStatus>,
    pub(crate) cmds: Mutex<mpsc::Sender<Cmd>>,
    pub(crate) stop: AtomicBool,
    pub(crate) ended: AtomicBool,
    pub(crate) unacked: Mutex<Unacked>,
    /// Live store (gateway) tokens.
    /// The gateway tokens alive now (a set: the history reply and the live
    /// declaration may both deliver one token).
    pub(crate) gateways: Mutex<std::collections::BTreeSet<String>>,
    /// A store's token (re)appeared: send everything unacknowledged.
    pub(crate) gateway_back: AtomicBool,
    /// The node is being dropped: the resend thread ends.
    pub(crate) closing: AtomicBool,
    /// The newest version of the cloud's model taken or refused: the
    /// fetch asks only for newer ones.
    pub(crate) model_after: AtomicU64,
}

impl Shared {
    /// Whether any gateway's token is alive.
    pub(crate) fn gateway_alive(&self) -> bool {
        !self
            .gateways
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .is_empty()
    }

    pub(crate) fn unacked(&self) -> std::sync::MutexGuard<'_, Unacked> {
        self.unacked.lock().unwrap_or_else(|p| p.into_inner())
    }

    pub(crate) fn send(&self, c: Cmd) {
        let tx = self.cmds.lock().unwrap_or_else(|p| p.into_inner());
        let _ = tx.send(c);
    }
}
