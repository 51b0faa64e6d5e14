//! `homeseek-bare-queryable`: the transport floor that `homeseek experiments
//! store-bench` starts beside the gateway it measures (a queryable answering
//! from memory). Not meant to be run by hand.

use clap::Parser;
use homeseek_experiments::error::{Error, Result};
use homeseek_keyexprs::Id;

/// A bare zenoh queryable on a home's object keys, answering from memory.
#[derive(Debug, Parser)]
#[command(name = "homeseek-bare-queryable", version, about)]
struct Args {
    /// The home's name (the key chunk after `homeseek/`).
    #[arg(long, default_value = "bare")]
    home: String,
    /// Endpoint to listen on, e.g. tcp/127.0.0.1:7448.
    #[arg(long)]
    listen: String,
    /// Size of every reply, bytes.
    #[arg(long)]
    reply_bytes: usize,
}

#[tokio::main]
async fn main() -> Result<()> {
    let a = Args::parse();
    let home = Id::new(&a.home).map_err(|e| Error::Refused(format!("--home `{}`: {e}", a.home)))?;
    homeseek_experiments::bare::serve(&home, &a.listen, a.reply_bytes, stop()).await
}

/// Resolves on SIGTERM or Ctrl-C (store-bench kills it when it is done).
async fn stop() {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{signal, SignalKind};
        if let (Ok(mut term), Ok(mut int)) = (
            signal(SignalKind::terminate()),
            signal(SignalKind::interrupt()),
        ) {
            tokio::select! {
                _ = term.recv() => {}
                _ = int.recv() => {}
            }
            return;
        }
    }
    let _ = tokio::signal::ctrl_c().await;
}
