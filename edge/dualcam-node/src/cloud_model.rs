//! Models the cloud trains for this node (Algorithm 2 on the home's whole
//! labelled history): fetched from `cloud/models/<node>` when the node
//! starts, when the cloud announces one (`cloud/model-ready/<node>`), when
//! a cloud worker's token appears (the link healed) and every ten minutes;
//! each checked whole before it replaces the node's own, which stays when
//! the new one is refused (the refusal names the version and the field).

use std::path::{Path, PathBuf};
use std::sync::atomic::Ordering;
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::Arc;
use std::time::Duration;

use homeseek_dualcam::model::Model;
use homeseek_keyexprs::cloud::CloudModel;
use homeseek_keyexprs::Id;
use homeseek_zenoh::{query_wait, QueryError};
use tracing::{debug, warn};
use zenoh::Session;

use crate::shared::{Cmd, Shared};

/// The node asks again this often even when nothing is announced.
const RECHECK: Duration = Duration::from_secs(600);
/// How long a fetch waits for the workers' replies (a model may be
/// several MiB over a home's downlink).
const FETCH_TIMEOUT: Duration = Duration::from_secs(60);

/// Where the first local id recognised with the cloud's model is kept:
/// events before it added their samples to an older model.
pub(crate) fn since_file(state_dir: &Path) -> PathBuf {
    state_dir.join("model.since")
}

/// The first local id whose sample belongs to the model in the state
/// directory (0 when the node has never taken a model from the cloud, or
/// the file does not read).
pub(crate) fn model_since(state_dir: &Path) -> u64 {
    std::fs::read_to_string(since_file(state_dir))
        .ok()
        .and_then(|t| t.trim().parse().ok())
        .unwrap_or(0)
}

/// Fetches on each trigger (and every [`RECHECK`]) a model newer than the
/// newest the node has taken or refused, and hands it to the sensing
/// thread; ends when the node closes.
pub(crate) fn fetch_loop(s: &Arc<Shared>, session: &Session, key: &str, rx: &Receiver<()>) {
    loop {
        match rx.recv_timeout(RECHECK) {
            Ok(()) | Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => return,
        }
        while rx.try_recv().is_ok() {}
        if s.closing.load(Ordering::SeqCst) {
            return;
        }
        let after = s.model_after.load(Ordering::SeqCst);
        let selector = format!("{key}?after={after}");
        let replies = match query_wait::<CloudModel>(session, &selector, None, FETCH_TIMEOUT) {
            Ok(r) => r,
            Err(e) => {
                debug!(key, "asking for the cloud's model: {e}");
                continue;
            }
        };
        let mut best: Option<CloudModel> = None;
        for r in replies {
            match r {
                Ok((_, m)) if best.as_ref().is_none_or(|b| m.version > b.version) => best = Some(m),
                Ok(_) => {}
                Err(QueryError::BadReply { key, error }) => {
                    let why = format!("a model that is not a CloudModel ({key}): {error}");
                    warn!("refused {why}");
                    s.send(Cmd::ModelRefused(why));
                }
                Err(e) => debug!(key, "a cloud worker: {e}"),
            }
        }
        if let Some(m) = best.filter(|m| m.version > after) {
            s.send(Cmd::Model(m));
        }
    }
}

/// The model in `m` when it is whole and this node's: refused naming the
/// field at fault otherwise.
pub(crate) fn accept(node: &Id, m: &CloudModel) -> Result<Model, String> {
    if m.node != *node {
        return Err(format!("node: the model is for `{}`", m.node));
    }
    let model = Model::from_bytes(&m.model).map_err(|e| format!("model: {e}"))?;
    if model.cloud_version() != Some(m.version) {
        return Err(format!(
            "model.cloud_version: the file says {}, the message {}",
            model
                .cloud_version()
                .map_or_else(|| "none".to_owned(), |v| v.to_string()),
            m.version
        ));
    }
    Ok(model)
}

#[cfg(test)]
mod tests {
    use super::*;
    use homeseek_dualcam::model::LabelledSample;
    use homeseek_dualcam::recognise::RecogniseParams;

    fn model(version: Option<u64>) -> Model {
        let s = |tag: &str, bin: usize| {
            let mut hist = vec![0.0; 32];
            hist[bin] = 1.0;
            LabelledSample {
                tag: tag.into(),
                hist,
                sift: None,
                stamp_ns: 1,
            }
        };
        let (mut m, _) = Model::train(
            vec![s("book", 3), s("cup", 20)],
            None,
            1,
            RecogniseParams::default(),
        )
        .unwrap();
        if let Some(v) = version {
            m.set_cloud_version(v).unwrap();
        }
        m
    }

    fn message(node: &str, version: u64, model: Vec<u8>) -> CloudModel {
        CloudModel {
            node: Id::new(node).unwrap(),
            version,
            trained_ns: 1,
            samples: 2,
            model,
        }
    }

    #[test]
    fn a_model_is_taken_only_whole_for_this_node_and_of_its_version() {
        let me = Id::new("desk").unwrap();
        let good = model(Some(2)).to_bytes().unwrap();
        assert!(accept(&me, &message("desk", 2, good.clone())).is_ok());
        let e = accept(&me, &message("hall", 2, good.clone())).unwrap_err();
        assert!(e.starts_with("node:"), "{e}");
        let e = accept(&me, &message("desk", 3, good.clone())).unwrap_err();
        assert!(e.contains("cloud_version"), "{e}");
        let e = accept(&me, &message("desk", 1, model(None).to_bytes().unwrap())).unwrap_err();
        assert!(e.contains("cloud_version"), "{e}");
        let mut cut = good.clone();
        cut.truncate(good.len() / 2);
        let e = accept(&me, &message("desk", 2, cut)).unwrap_err();
        assert!(e.starts_with("model:"), "{e}");
    }
}
