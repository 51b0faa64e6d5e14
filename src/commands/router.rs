//! `homeseek router`: a zenoh router, loading a router configuration such as
//! the ones `homeseek deploy` writes (mutual TLS, access control), so that a
//! home gateway or a cloud host needs no separate zenohd.

use anyhow::{bail, Result};

use crate::common::{Common, ModeArg};

/// The stopping router's one line, written from the signal handler.
const STOPPING: &[u8] = b"homeseek router: stopping on a signal\n";

/// SIGTERM and SIGINT end the router in the handler itself: see [`run`].
extern "C" fn exit_now(_signal: libc::c_int) {
    // SAFETY: write(2) and _exit(2) are async-signal-safe; the buffer is static.
    unsafe {
        libc::write(2, STOPPING.as_ptr().cast(), STOPPING.len());
        libc::_exit(0);
    }
}

pub async fn run(common: &Common) -> Result<()> {
    if matches!(common.mode, Some(ModeArg::Peer | ModeArg::Client)) {
        bail!("--mode: `homeseek router` runs a router; leave --mode out or give --mode router");
    }
    // At once, without zenoh's graceful close, and without waiting for the
    // async runtime to notice the signal: a router keeps nothing, and
    // while a closing router still accepts links, a router that reconnects
    // to it in that moment can lose the link before zenoh records where it
    // dialled, and then never dials again (zenoh 1.10's
    // `orchestrator::closed_session` returns early when the session has no
    // recorded endpoint; seen: a home whose cloud router restarted stayed
    // cut off). Under load the runtime's signal task may run hundreds of
    // milliseconds late, so the process ends in the handler: every socket
    // closes now, and the peers' retries meet a refusal until the new
    // router listens.
    // SAFETY: installing a handler that only calls async-signal-safe
    // functions, before the session's threads start.
    unsafe {
        libc::signal(libc::SIGTERM, exit_now as *const () as libc::sighandler_t);
        libc::signal(libc::SIGINT, exit_now as *const () as libc::sighandler_t);
    }
    let mut c = common.clone();
    c.mode = Some(ModeArg::Router);
    let session = c.open_serving(true).await?;
    let zid = session.zid();
    tracing::info!(%zid, "router running; Ctrl-C to stop");
    // One line on standard output, for whoever waits for the router to be up.
    println!("router {zid} running");
    // The handler ends the process; this only keeps the session open.
    std::future::pending::<()>().await;
    drop(session);
    Ok(())
}
