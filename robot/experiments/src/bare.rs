//! The transport floor of `store-bench`: a zenoh queryable on a home's
//! object keys that answers every get from memory with a reply of a fixed
//! size, and holds a gateway's liveliness token so that the benchmark can
//! wait for it as for a gateway.

use std::sync::Arc;

use crate::error::{refuse, Error, Result};
use homeseek_keyexprs::keys::{gateway_role, NodeAliveKey, ObjectsTree};
use homeseek_keyexprs::Id;
use homeseek_zenoh::SessionOptions;

/// Serves `home`'s object keys on a loopback peer listening on `listen`
/// until `stop` resolves.
pub async fn serve(
    home: &Id,
    listen: &str,
    reply_bytes: usize,
    stop: impl std::future::Future<Output = ()>,
) -> Result<()> {
    if reply_bytes == 0 || reply_bytes > 1 << 20 {
        refuse!("--reply-bytes {reply_bytes}: give 1 to 1048576");
    }
    let session = SessionOptions {
        config_file: None,
        mode: None,
        listen: vec![listen.to_string()],
        connect: Vec::new(),
        no_multicast: true,
    }
    .open()
    .await?;
    let payload: Arc<Vec<u8>> = Arc::new((0..reply_bytes).map(|i| (i % 251) as u8).collect());
    let _q = session
        .declare_queryable(ObjectsTree::new(home.clone()).to_string())
        .callback(move |q| {
            use zenoh::Wait;
            let key = q.key_expr().clone();
            let _ = q.reply(key, payload.as_slice().to_vec()).wait();
        })
        .await
        .map_err(Error::Library)?;
    let _token = homeseek_zenoh::declare_alive(
        &session,
        &NodeAliveKey::new(home.clone(), gateway_role(), Id::new("bare")?).to_string(),
    )
    .await?;
    stop.await;
    Ok(())
}
