//! `homeseek edge`: the dual-camera node and its deployment tools.
//!
//! - `edge dualcam`: run a node on real cameras, a video file, a stream or
//!   a simulated scenario;
//! - `edge calibrate`: fit the low-to-high mapping (and the watched planes)
//!   and save the calibration file;
//! - `edge train`: k-means clusters from labelled sample crops, saved as a
//!   model file.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use homeseek_dualcam::calib::{Calibration, ImagePairFit, PointsFile};
use homeseek_dualcam::energy::{Design, PowerProfile};
use homeseek_dualcam::features::Colour;
use homeseek_dualcam::model::Model;
use homeseek_dualcam::node_source::NodeSource;
use homeseek_dualcam::pipeline::PipelineParams;
use homeseek_dualcam::plane::Plane;
use homeseek_dualcam::recognise::RecogniseParams;
use homeseek_dualcam::source::SourceSpec;
use homeseek_dualcam::training::train_from_dir;
use homeseek_dualcam_node::capture::CaptureNode;
use homeseek_dualcam_node::{NodeConfig, NodeError};
use homeseek_sim::household::{
    household_objects, train_on_photos, HOUSEHOLD_CROPS, OPENCV_SAMPLES,
};
use homeseek_sim::scenario::{Scenario, SimNode};

use homeseek_keyexprs::{Clock, Id, SystemClock};

use crate::common::Common;

/// `homeseek edge …`
#[derive(Debug, Subcommand)]
pub enum Edge {
    /// Run a dual-camera node: detect objects put down and taken away,
    /// recognise them, report them to the store, serve their crops.
    Dualcam(DualcamArgs),
    /// Fit the low-to-high camera mapping from a simultaneous pair of
    /// images (SIFT + RANSAC), and the watched planes from marked points.
    Calibrate(CalibrateArgs),
    /// Train the recogniser's clusters from labelled crops
    /// (`DIR/<tag>/*.jpg|png`).
    Train(TrainArgs),
}

/// `homeseek edge dualcam`
#[derive(Debug, Args)]
pub struct DualcamArgs {
    /// The node's name.
    #[arg(long, default_value = "dualcam")]
    pub name: String,
    /// The high-power camera: /dev/videoN, v4l2:N, rtsp://…, http(s)://…
    /// or a video file. Without --low-source the low-power part samples it
    /// downscaled.
    #[arg(long, conflicts_with = "sim")]
    pub source: Option<String>,
    /// A separate low-power camera.
    #[arg(long, requires = "source")]
    pub low_source: Option<String>,
    /// Play a simulated scenario (TOML) instead of cameras.
    #[arg(long, value_name = "SCENARIO.toml")]
    pub sim: Option<PathBuf>,
    /// Calibration file (`edge calibrate`); without it the mapping is the
    /// scaling between the two resolutions (a simulated node calibrates
    /// itself as an installer would).
    #[arg(long, value_name = "FILE")]
    pub calib: Option<PathBuf>,
    /// Recogniser model (`edge train`); without it placed objects are
    /// reported with the single tag `unknown`.
    #[arg(long, value_name = "FILE")]
    pub model: Option<PathBuf>,
    /// Where the ring of crops and scenes, and the refined model, are kept.
    #[arg(long, value_name = "DIR")]
    pub state_dir: Option<PathBuf>,
    /// Size of the ring of crops and scenes, MiB (the oldest go first).
    #[arg(long, default_value_t = 64.0)]
    pub ring_mib: f64,
    /// Low-power image size for cameras, `WxH` px (the Cyclops is 128x128;
    /// a far-away person standing still is a few pixels there, and only
    /// stillness tells them from an object: give more for wide rooms).
    #[arg(long, default_value = "128x128", value_parser = homeseek_dualcam::image::parse_size_px)]
    pub low_px: [u32; 2],
    /// Low-power sampling interval, s (cameras; a scenario sets its own).
    #[arg(long, default_value_t = 2.0)]
    pub sampling_s: f64,
    /// Detections that wake the high-power part.
    #[arg(long, default_value_t = 4)]
    pub batch: u32,
    /// Longest a detection waits for the high-power part, s.
    #[arg(long, default_value_t = 120.0)]
    pub wake_timeout_s: f64,
    /// Keep the low-power camera on between samples (instead of duty-cycled).
    #[arg(long)]
    pub always_on: bool,
    /// Battery budget, J: TH_tag rises as it runs low.
    #[arg(long)]
    pub budget_j: Option<f64>,
    /// Constraints (feedback, SIFT links) that gather before the clusters
    /// are refined (Algorithm 2).
    #[arg(long, default_value_t = 4)]
    pub update_after: usize,
    /// Longest wait between attempts to reopen a failed camera, s.
    #[arg(long, default_value_t = 30.0)]
    pub retry_max_s: f64,
}

/// `homeseek edge calibrate`
#[derive(Debug, Args)]
pub struct CalibrateArgs {
    /// The low-power camera's image.
    #[arg(long, value_name = "IMG")]
    pub low: PathBuf,
    /// The high-power camera's image, taken at the same time.
    #[arg(long, value_name = "IMG")]
    pub high: PathBuf,
    /// Marked points of the watched planes (TOML: `[[plane]]` with `name`,
    /// `z_m` and `marks = [{ image_px = [u, v], home_m = [x, y] }, …]`).
    #[arg(long, value_name = "FILE")]
    pub points: Option<PathBuf>,
    /// Where to save the calibration.
    #[arg(long, value_name = "FILE", default_value = "calibration.toml")]
    pub out: PathBuf,
}

/// `homeseek edge train`
#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Labelled crops: one folder per tag holding its images.
    #[arg(long, value_name = "DIR", required_unless_present = "household")]
    pub samples: Option<PathBuf>,
    /// Train on crops of Debian's photos of the five household objects
    /// instead, as the demo does: the starter model shipped as `household`.
    #[arg(long, conflicts_with_all = ["samples", "k"])]
    pub household: bool,
    /// Where to save the model.
    #[arg(long, value_name = "MODEL", default_value = "model.cbor")]
    pub out: PathBuf,
    /// The colour the histograms are taken in: `camera`, or
    /// `light_adapted` to the surface around each object, for crops as a
    /// node saves them (the region with at least 4 px of its surround).
    /// The model records it, and the node recognises in it. The household
    /// photos have no surround: they train in the camera's colour.
    #[arg(long, default_value = "camera", conflicts_with = "household")]
    pub colour: Colour,
    /// Clusters (default: one per tag).
    #[arg(long)]
    pub k: Option<usize>,
    /// k-means seed.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Algorithm 1: discard a region farther than q × the largest
    /// intra-cluster distance from every cluster.
    #[arg(long, default_value_t = 2.0)]
    pub q: f64,
    /// Algorithm 1: accept colour alone above this membership (T_R).
    #[arg(long, default_value_t = 0.7)]
    pub t_r: f64,
    /// Algorithm 1: compare SIFT with clusters above this membership (T_R^L).
    #[arg(long, default_value_t = 0.2)]
    pub t_r_low: f64,
    /// Algorithm 1: weight of the SIFT score (α).
    #[arg(long, default_value_t = 1.2)]
    pub alpha: f64,
    /// Algorithm 1: tag a region with every cluster scoring above this (TH_tag).
    #[arg(long, default_value_t = 0.3)]
    pub th_tag: f64,
}

/// Runs `homeseek edge …`.
pub async fn run(common: &Common, e: &Edge) -> Result<()> {
    match e {
        Edge::Dualcam(a) => dualcam(common, a).await,
        Edge::Calibrate(a) => calibrate(a),
        Edge::Train(a) => train(a),
    }
}

fn calibrate(a: &CalibrateArgs) -> Result<()> {
    let pair = ImagePairFit::from_files(&a.low, &a.high)?;
    let (affine, q) = (pair.affine, pair.quality);
    println!(
        "low → high: translation ({:.2}, {:.2}) px, scale ({:.4}, {:.4}), rotation {:.3}°",
        affine.tx_px,
        affine.ty_px,
        affine.sx,
        affine.sy,
        affine.theta_rad.to_degrees()
    );
    println!(
        "fit: {} SIFT matches, {} RANSAC inliers, residual {:.2} px RMS",
        q.matches, q.inliers, q.rms_px
    );
    let mut planes = Vec::new();
    if let Some(p) = &a.points {
        for pp in PointsFile::load(p)?.planes {
            let plane = Plane::fit(pp)?;
            println!(
                "plane `{}` at z {:.2} m: {} marks, residual {:.3} m RMS",
                plane.points().name,
                plane.points().z_m,
                plane.points().marks.len(),
                plane.rms_m()
            );
            planes.push(plane);
        }
    }
    let calib = pair.with_planes(planes);
    calib.save(&a.out)?;
    println!("saved {}", a.out.display());
    Ok(())
}

fn train(a: &TrainArgs) -> Result<()> {
    let params = RecogniseParams {
        q: a.q,
        t_r: a.t_r,
        t_r_low: a.t_r_low,
        alpha: a.alpha,
        th_tag: a.th_tag,
    };
    let (model, report) = match &a.samples {
        Some(dir) => train_from_dir(dir, a.colour, a.k, a.seed, params)?,
        None => {
            let kinds = household_objects(Path::new(OPENCV_SAMPLES))?;
            train_on_photos(&kinds, HOUSEHOLD_CROPS, a.seed, params)?
        }
    };
    for (j, c) in report.clusters.iter().enumerate() {
        println!(
            "cluster {j}: {:<12} {:>4} samples, purity {:.0} %",
            c.tag,
            c.size,
            c.purity * 100.0
        );
    }
    for t in &report.missing_tags {
        println!("warning: no cluster carries `{t}`; add samples or clusters (--k)");
    }
    std::fs::write(&a.out, model.to_bytes()?)
        .with_context(|| format!("writing {}", a.out.display()))?;
    println!(
        "saved {} ({} samples, {} clusters, {} colour)",
        a.out.display(),
        model.samples().len(),
        model.clusters().len(),
        model.colour().name()
    );
    Ok(())
}

async fn dualcam(common: &Common, a: &DualcamArgs) -> Result<()> {
    let home = common.home()?;
    let node = Id::new(&a.name).with_context(|| format!("--name `{}`", a.name))?;
    if !(a.ring_mib.is_finite() && a.ring_mib > 0.0) {
        bail!("--ring-mib {}: give a size above 0", a.ring_mib);
    }
    let clock: Arc<dyn Clock> = Arc::new(SystemClock);
    let mut params = PipelineParams::default();
    params.wake.batch = a.batch;
    params.wake.timeout_s = a.wake_timeout_s;
    params.design = if a.always_on {
        Design::AlwaysOn
    } else {
        Design::DutyCycled
    };
    params.budget_mj = a.budget_j.map(|j| j * 1000.0);
    params.update_min_constraints = a.update_after;
    let model = a.model.as_deref().map(Model::load).transpose()?;
    if let Some(m) = &model {
        tracing::info!(
            clusters = m.clusters().len(),
            samples = m.samples().len(),
            colour = m.colour().name(),
            "recognising with the model"
        );
    }
    let c2 = clock.clone();
    // What the mapping is without --calib: a simulated node calibrates
    // itself as an installer would (a printed sheet under the camera, the
    // furniture tops' corners marked); for cameras the sizes are known only
    // from the first frames, and the pipeline maps by the scaling between
    // the two once it has seen both.
    let (source, uncalibrated): (Box<dyn NodeSource>, Calibration) = match (&a.source, &a.sim) {
        (Some(src), None) => {
            let high = SourceSpec::parse(src).context("--source")?;
            let low = a
                .low_source
                .as_deref()
                .map(SourceSpec::parse)
                .transpose()
                .context("--low-source")?;
            let n = CaptureNode::open(high, low, a.low_px, a.sampling_s, move || c2.now_ns())?;
            (Box::new(n), Calibration::identity([0, 0]))
        }
        (None, Some(path)) => {
            let sc = Scenario::load(path)?;
            let mut sim = SimNode::new(node.as_str(), &sc, clock.now_ns())?;
            let calib = match a.calib {
                Some(_) => Calibration::identity([0, 0]),
                None => sim.calibrate_with_sample_sheet()?,
            };
            (Box::new(sim), calib)
        }
        _ => bail!("give --source (a camera, file or stream) or --sim (a scenario)"),
    };
    let calib = match &a.calib {
        Some(p) => Calibration::load(p)?,
        None => uncalibrated,
    };
    let state_dir = a.state_dir.clone().unwrap_or_else(|| {
        homeseek_assets::default_store(home.as_str())
            .with_extension("")
            .join("edge")
            .join(node.as_str())
    });
    let cfg = NodeConfig {
        home,
        node: node.clone(),
        params,
        calib,
        model,
        model_path: a.model.clone(),
        state_dir,
        ring_bytes: (a.ring_mib * 1024.0 * 1024.0) as u64,
        profile: PowerProfile::dissertation(),
        retry_max_s: a.retry_max_s,
        linger: false,
    };
    let session = common.open_serving(false).await?;
    let mut n = homeseek_dualcam_node::start(&session, cfg, source, clock).await?;
    tracing::info!(node = %node, "dual-camera node running; Ctrl-C to stop");
    let stop = n.stop_handle();
    tokio::spawn(async move {
        crate::common::wait_for_signal().await;
        tracing::info!("stopping");
        stop.stop();
    });
    let result: Result<(), NodeError> = n.wait().await;
    // A clean stop: the gateway keeps copies of the crops it answers with.
    match n.hand_over_crops(&session, common.timeout()?).await {
        Ok(kept) => tracing::info!(
            kept = kept.len(),
            "the gateway keeps this node's answered crops"
        ),
        Err(e) => tracing::warn!("no gateway took copies of this node's crops: {e}"),
    }
    session.close().await.ok();
    Ok(result?)
}
