//! `homeseek experiments`: the benchmarks and experiments of
//! `homeseek-experiments`, as subcommands.

use anyhow::{Context, Result};
use clap::Subcommand;
use homeseek_experiments::{
    cloud_workers, detection, energy, multi_agent, recognition, retrieval, single_agent,
    store_bench,
};

/// Experiments.
#[derive(Debug, Subcommand)]
pub enum Experiments {
    /// Store get latency/throughput against a bare queryable, and ingest rate.
    StoreBench(store_bench::StoreBenchArgs),
    /// Single-agent active search: S1 against S2 in a simulated home.
    SingleAgent(single_agent::SingleAgentArgs),
    /// Team search: the robot alone, with two PTZ cameras, and all five agents (Figure 6.13).
    MultiAgent(multi_agent::MultiAgentArgs),
    /// Tracking-based retrieval with five dual-camera nodes (Table 4.5, Figure 4.7).
    Retrieval(retrieval::RetrievalArgs),
    /// Recognition rate and latency: colour, SIFT, cascade; constraints; two views (Tables 4.3, 4.4).
    Recognition(recognition::RecognitionArgs),
    /// Object detection error: single-part against dual-camera with ROO mapping (Table 4.2).
    Detection(detection::DetectionArgs),
    /// Power against sampling and detection intervals (Figure 4.5), with the node pipeline's meter.
    Energy(energy::EnergyArgs),
    /// The cloud's recogniser as 1…N worker processes, three homes sending
    /// crops: throughput and p50/p99 latency, and a worker killed under load.
    CloudWorkers(cloud_workers::CloudWorkersArgs),
}

/// Runs an experiment.
pub async fn run(e: &Experiments) -> Result<()> {
    match e {
        Experiments::StoreBench(a) => {
            // The store under test is this very binary's `gateway` command.
            let this = std::env::current_exe().context("locating the homeseek binary")?;
            let programs = store_bench::Programs::beside(this, a.bare_queryable.clone())?;
            store_bench::run(a, &programs).await?;
        }
        Experiments::SingleAgent(a) => tokio::task::block_in_place(|| single_agent::run(a))?,
        Experiments::MultiAgent(a) => tokio::task::block_in_place(|| multi_agent::run(a))?,
        Experiments::Retrieval(a) => tokio::task::block_in_place(|| retrieval::run(a))?,
        Experiments::Recognition(a) => tokio::task::block_in_place(|| recognition::run(a))?,
        Experiments::Detection(a) => tokio::task::block_in_place(|| detection::run(a))?,
        Experiments::Energy(a) => tokio::task::block_in_place(|| energy::run(a))?,
        Experiments::CloudWorkers(a) => {
            // The workers are this very binary's `cloud serve` command.
            let this = std::env::current_exe().context("locating the homeseek binary")?;
            cloud_workers::run(a, &this).await?;
        }
    }
    Ok(())
}
