//! What a client of the home asks for besides single messages: a
//! sighting's evidence (its crop or full image) from whichever node still
//! serves it, and the user's word on a sighting sent to the store.

use std::time::Duration;

use homeseek_keyexprs::keys::{
    edge_role, ImageKey, NodeAliveKey, ObjectFeedbackKey, ObjectKey, RooKey, StoreRooKey,
};
use homeseek_keyexprs::{Feedback, FeedbackAck, Id, Location, Message, Tag, Verdict};
use thiserror::Error;
use zenoh::Session;

use crate::{alive_settled, query_one, query_raw, QueryError};

/// Why the user's word could not be given.
#[derive(Debug, Error)]
pub enum FeedbackSendError {
    /// The location names no sighting to give feedback on.
    #[error("event {0} has no sighting to give feedback on")]
    NoSighting(u64),
    /// The store did not take it.
    #[error(transparent)]
    Query(#[from] QueryError),
}

/// The first of `keys` (crop or image keys of one event's sightings) that
/// a node answers, with its bytes; `None` when no node serves any.
///
/// A crop is asked of the gateway first (`store/roo/<node>/<local_id>`),
/// which answers from its copy or fetches it once from the node and keeps
/// it, so that it outlives the node; the node itself when no gateway does.
///
/// A session that has just opened may not have heard of a node's
/// queryable yet: when the node's liveliness token shows it is up, the key
/// is asked once more.
pub async fn fetch_first(
    session: &Session,
    keys: &[String],
    timeout: Duration,
) -> Option<(String, Vec<u8>)> {
    let ask = |k: String| async move {
        match query_raw(session, &k, None, timeout).await {
            Ok(replies) => replies.into_iter().find_map(Result::ok),
            Err(_) => None,
        }
    };
    for k in keys {
        if let Ok(r) = RooKey::parse(k) {
            let kept = StoreRooKey::new(r.home, r.node, r.local_id).to_string();
            if let Some((_, bytes)) = ask(kept).await {
                return Some((k.clone(), bytes));
            }
        }
        if let Some(found) = ask(k.clone()).await {
            return Some(found);
        }
        let node = RooKey::parse(k)
            .map(|r| (r.home, r.node))
            .or_else(|_| ImageKey::parse(k).map(|r| (r.home, r.node)));
        if let Ok((home, node)) = node {
            let alive = NodeAliveKey::new(home, edge_role(), node);
            let wait = timeout.min(Duration::from_secs(2));
            let up = alive_settled(session, &alive.to_string(), wait).await;
            if up.is_ok_and(|a| !a.is_empty()) {
                if let Some(found) = ask(k.clone()).await {
                    return Some(found);
                }
            }
        }
    }
    None
}

/// Gives the user's `verdict` on the first sighting of `loc` to the store,
/// stamped `stamp_ns`; returns the store's acknowledgement.
pub async fn give_feedback(
    session: &Session,
    home: &Id,
    loc: &Location,
    verdict: Verdict,
    stamp_ns: u64,
    timeout: Duration,
) -> Result<FeedbackAck, FeedbackSendError> {
    let Some(sighting) = loc.sightings.first().cloned() else {
        return Err(FeedbackSendError::NoSighting(loc.event_id));
    };
    let fb = Feedback {
        event_id: loc.event_id,
        sighting,
        verdict,
        label: None,
        other_event_id: None,
        other_sighting: None,
        stamp_ns: Some(stamp_ns),
    };
    let key = ObjectFeedbackKey::new(home.clone(), loc.tag.clone()).to_string();
    Ok(query_one::<FeedbackAck>(session, &key, Some(fb.encode()), timeout).await?)
}

/// The first of `tags` (a thing's tag, then its older names) the store
/// has ever seen; the first tag when it knows none of them or does not
/// answer.
pub async fn first_known(
    session: &Session,
    home: &Id,
    tags: &[Tag],
    timeout: Duration,
) -> Option<Tag> {
    for t in tags {
        let key = ObjectKey::new(home.clone(), t.clone()).to_string();
        match query_one::<Location>(session, &key, None, timeout).await {
            Err(QueryError::Remote(e)) if e.error == "unknown_tag" => continue,
            _ => return Some(t.clone()),
        }
    }
    tags.first().cloned()
}

/// The tags the store of `home` has a current location for.
pub async fn stored_tags(
    session: &Session,
    home: &Id,
    timeout: Duration,
) -> Result<Vec<Tag>, crate::Error> {
    let key = homeseek_keyexprs::keys::ObjectsAll::new(home.clone()).to_string();
    let replies = crate::query::<Location>(session, &key, None, timeout).await?;
    Ok(replies
        .into_iter()
        .filter_map(|r| r.ok().map(|(_, l)| l.tag))
        .collect())
}
