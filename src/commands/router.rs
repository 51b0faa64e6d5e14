//! `homeseek router`: a zenoh router, loading a router configuration such as
//! the ones `homeseek deploy` writes (mutual TLS, access control), so that a
//! home gateway or a cloud host needs no separate zenohd.

use anyhow::{bail, Result};

use crate::common::{wait_for_signal, Common, ModeArg};

pub async fn run(common: &Common) -> Result<()> {
    if matches!(common.mode, Some(ModeArg::Peer | ModeArg::Client)) {
        bail!("--mode: `homeseek router` runs a router; leave --mode out or give --mode router");
    }
    let signal = wait_for_signal();
    let mut c = common.clone();
    c.mode = Some(ModeArg::Router);
    let session = c.open_serving(true).await?;
    let zid = session.zid();
    tracing::info!(%zid, "router running; Ctrl-C to stop");
    // One line on standard output, for whoever waits for the router to be up.
    println!("router {zid} running");
    let signal = signal.await;
    tracing::info!("{signal}: stopping");
    // At once, without zenoh's graceful close: a router keeps nothing, and
    // while a closing router still accepts links, a router that reconnects
    // to it in that moment can lose the link before zenoh records where it
    // dialled, and then never dials again (seen: a home whose cloud router
    // restarted stayed cut off). Exiting closes every socket now; the peers'
    // retries then meet a refusal until the new router listens.
    let _ = &session;
    std::process::exit(0)
}
