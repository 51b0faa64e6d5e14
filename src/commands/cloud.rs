//! `homeseek cloud …`: the cloud tier's services. `serve` runs a recogniser
//! worker for one or more homes; `upload` sends a folder of labelled
//! crops to a home's history; `recognise` asks the workers about one
//! image; `retrain` has a worker train the nodes' models on the home's
//! whole history now; `forget` deletes everything the cloud holds for a
//! home.

use std::path::{Path, PathBuf};
use std::time::Duration;

use anyhow::{bail, Context, Result};
use homeseek_cloud::history::forget;
use homeseek_cloud::{ClientConfig, CloudClient, Worker, WorkerConfig};
use homeseek_cloud_recognise::retrain::RetrainParams;
use homeseek_cloud_recognise::GalleryParams;
use homeseek_dualcam::features::Colour;
use homeseek_keyexprs::cloud::{
    CloudCrop, CloudRetrain, CloudSample, CloudSamples, MAX_SAMPLE_SIDE_PX,
};
use homeseek_keyexprs::{Id, Roo, Tag};

use crate::common::{wait_for_signal, Common, Exit};

#[derive(Debug, clap::Subcommand)]
pub enum CloudCmd {
    /// Run a recogniser worker for the homes given (Ctrl-C or SIGTERM stops it).
    Serve(ServeArgs),
    /// Send a folder of labelled crops (`DIR/<tag>/<image>`) to the home's history.
    Upload(UploadArgs),
    /// Ask the home's workers what an image shows (as a crop of its whole frame).
    Recognise(RecogniseArgs),
    /// Have a worker train the home's nodes' models now, on the whole
    /// history (Algorithm 2), and announce them to the nodes.
    Retrain(RetrainArgs),
    /// Delete everything the cloud holds for `--home` (its directory under
    /// `--data`), with the workers on `--data` stopped.
    Forget(ForgetArgs),
}

#[derive(Debug, clap::Args)]
pub struct ServeArgs {
    /// This worker's name (its key `cloud/recognise/<worker>` and its tokens).
    #[arg(long, default_value = "w1")]
    pub worker: String,
    /// A home it serves (repeatable, or comma-separated); `--home` when none.
    #[arg(long = "homes", value_delimiter = ',', value_name = "HOME")]
    pub homes: Vec<String>,
    /// Where the homes' histories are kept (`<data>/<home>/`).
    #[arg(long, value_name = "DIR")]
    pub data: Option<PathBuf>,
    /// The fewest verified SIFT matches (RANSAC inliers) the best sample must keep for a tag.
    #[arg(long, default_value_t = GalleryParams::default().min_inliers)]
    pub min_inliers: u32,
    /// How many times the next tag's matches the best must keep.
    #[arg(long, default_value_t = GalleryParams::default().min_margin)]
    pub min_margin: f64,
    /// Train the nodes' models again this often when the history has grown
    /// (90s, 30m, 6h, 1d); `off`: only when asked (`homeseek cloud retrain`).
    #[arg(long, default_value = "6h", value_name = "SPAN")]
    pub retrain_every: String,
    /// The colour the trained models read a region's hue in.
    #[arg(long, value_enum, default_value_t = ColourArg::LightAdapted)]
    pub colour: ColourArg,
    /// Most samples a trained model keeps (a node holds the newest so many).
    #[arg(long, default_value_t = RetrainParams::default().max_samples)]
    pub max_samples: usize,
}

/// A model's colour, as given on the command line.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum ColourArg {
    /// The camera's colour.
    Camera,
    /// Adapted to the light by the surface around the object.
    LightAdapted,
}

#[derive(Debug, clap::Args)]
pub struct RetrainArgs {
    /// Only this node's model (default: every node that has asked for one).
    #[arg(long)]
    pub node: Option<String>,
    /// How long to wait for the models (90s, 5m, …): training reads the
    /// whole history.
    #[arg(long, default_value = "5m", value_name = "SPAN")]
    pub within: String,
}

#[derive(Debug, clap::Args)]
pub struct UploadArgs {
    /// The folder: one sub-folder per tag, named as the tag, of crops.
    pub dir: PathBuf,
    /// The sender's name the samples are kept under.
    #[arg(long, default_value = "installer")]
    pub node: String,
}

#[derive(Debug, clap::Args)]
pub struct RecogniseArgs {
    /// The image (JPEG, PNG, …); scaled down to fit a crop when larger.
    pub image: PathBuf,
}

#[derive(Debug, clap::Args)]
pub struct ForgetArgs {
    /// Where the cloud keeps the homes' histories.
    #[arg(long, value_name = "DIR")]
    pub data: Option<PathBuf>,
}

fn data_dir(given: &Option<PathBuf>) -> Result<PathBuf> {
    if let Some(d) = given {
        return Ok(d.clone());
    }
    match homeseek_assets::user_data_dir(|k| std::env::var_os(k)) {
        Some(d) => Ok(d.join("cloud")),
        None => {
            bail!("--data: give the cloud's data directory (neither XDG_DATA_HOME nor HOME is set)")
        }
    }
}

pub async fn run(common: &Common, cmd: &CloudCmd) -> Result<()> {
    match cmd {
        CloudCmd::Serve(a) => serve(common, a).await,
        CloudCmd::Upload(a) => upload(common, a).await,
        CloudCmd::Recognise(a) => recognise(common, a).await,
        CloudCmd::Retrain(a) => retrain(common, a).await,
        CloudCmd::Forget(a) => {
            let home = common.home()?;
            let data = data_dir(&a.data)?;
            let gone = forget(&data, &home)?;
            if gone.files == 0 {
                println!(
                    "the cloud held nothing for home {home} under {}",
                    data.display()
                );
            } else {
                println!(
                    "forgot home {home}: {} files ({} bytes) removed from {}",
                    gone.files,
                    gone.bytes,
                    data.display()
                );
            }
            Ok(())
        }
    }
}

async fn serve(common: &Common, a: &ServeArgs) -> Result<()> {
    let worker = Id::new(&a.worker).with_context(|| format!("--worker `{}`", a.worker))?;
    let homes: Vec<Id> = if a.homes.is_empty() {
        vec![common.home()?]
    } else {
        a.homes
            .iter()
            .map(|h| Id::new(h).with_context(|| format!("--homes `{h}`")))
            .collect::<Result<_>>()?
    };
    let data = data_dir(&a.data)?;
    let gallery = GalleryParams {
        min_inliers: a.min_inliers,
        min_margin: a.min_margin,
        ..GalleryParams::default()
    };
    gallery.validate().context("--min-inliers / --min-margin")?;
    let retrain_every = match a.retrain_every.as_str() {
        "off" => None,
        t => Some(homeseek_words::parse_span("--retrain-every", t)?),
    };
    if a.max_samples == 0 {
        bail!("--max-samples 0: a model keeps at least one sample");
    }
    let retrain = RetrainParams {
        colour: match a.colour {
            ColourArg::Camera => Colour::Camera,
            ColourArg::LightAdapted => Colour::LightAdapted,
        },
        max_samples: a.max_samples,
        ..RetrainParams::default()
    };
    // A worker connected to a router (the cloud host's) listens nowhere
    // by default, so that several run on one host; one alone listens on
    // the default endpoint for the homes to reach it.
    let session = common.open_serving(common.connect.is_empty()).await?;
    let cfg = WorkerConfig {
        worker,
        homes,
        data,
        gallery,
        retrain,
        retrain_every,
    };
    let s = session.clone();
    let w = tokio::task::spawn_blocking(move || Worker::start(&s, cfg))
        .await
        .context("the worker's start")??;
    wait_for_signal().await;
    tracing::info!("stopping: answering what is queued");
    tokio::task::spawn_blocking(move || w.stop()).await.ok();
    if tokio::time::timeout(Duration::from_secs(2), session.close())
        .await
        .is_err()
    {
        tracing::warn!("closing the zenoh session took over 2 s; exiting anyway");
    }
    Ok(())
}

fn read_image(p: &Path) -> Result<opencv::core::Mat> {
    Ok(homeseek_dualcam::image::read(p)?)
}

async fn client(common: &Common) -> Result<(zenoh::Session, CloudClient)> {
    let home = common.home()?;
    let session = common.open().await?;
    let mut cfg = ClientConfig::new(home);
    cfg.try_timeout = common.timeout()?;
    let c = CloudClient::new(&session, cfg).await?;
    Ok((session, c))
}

fn no_worker(e: homeseek_cloud::CloudError) -> anyhow::Error {
    match e {
        homeseek_cloud::CloudError::NoWorker { .. } => Exit::unreachable(e.to_string()).into(),
        e => e.into(),
    }
}

async fn upload(common: &Common, a: &UploadArgs) -> Result<()> {
    let node = Id::new(&a.node).with_context(|| format!("--node `{}`", a.node))?;
    let files = homeseek_dualcam::training::labelled_crops(&a.dir)?;
    if files.is_empty() {
        bail!(
            "{}: no crops (give one folder per tag, named as the tag, of images)",
            a.dir.display()
        );
    }
    let mut samples = Vec::with_capacity(files.len());
    for (tag, file) in &files {
        let m = read_image(file)?;
        let (jpeg, _, _) = homeseek_cloud::fit_jpeg(&m, MAX_SAMPLE_SIDE_PX.min(400))?;
        let name = file
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        samples.push(CloudSample {
            // A fixed hash of the tag and the file's name: the same folder
            // sent again is all duplicates.
            id: homeseek_escalation::rendezvous::weight(tag, name.as_bytes()) >> 1,
            tag: Tag::new(tag)?,
            stamp_ns: crate::common::now_ns(),
            jpeg,
        });
    }
    let (session, c) = client(common).await?;
    let asked = c
        .upload(&CloudSamples { node, samples })
        .await
        .map_err(no_worker)?;
    println!(
        "{} samples sent: {} new, {} already held; the cloud holds {} for home {}",
        asked.answer.ids.len(),
        asked.answer.new,
        asked.answer.ids.len() as u64 - asked.answer.new,
        asked.answer.held,
        common.home()?
    );
    session.close().await.ok();
    Ok(())
}

async fn recognise(common: &Common, a: &RecogniseArgs) -> Result<()> {
    let m = read_image(&a.image)?;
    let (jpeg, w, h) = homeseek_cloud::fit_jpeg(&m, 640)?;
    let crop = CloudCrop {
        node: Id::new("cli")?,
        local_id: crate::common::now_ns(),
        roo: Roo { x: 0, y: 0, w, h },
        jpeg,
    };
    let (session, c) = client(common).await?;
    let asked = c.recognise(&crop).await.map_err(no_worker)?;
    let ans = &asked.answer;
    let took = asked.elapsed.as_secs_f64() * 1e3;
    match &ans.tag {
        Some(t) => println!(
            "{t}: {} verified matches (next tag {}), {} samples compared, by {} in {took:.0} ms",
            ans.inliers, ans.runner_up, ans.compared, ans.worker
        ),
        None => {
            session.close().await.ok();
            return Err(Exit::not_found(format!(
                "the cloud is not sure: best {} verified matches, next tag {}, {} samples compared, by {} in {took:.0} ms",
                ans.inliers, ans.runner_up, ans.compared, ans.worker
            ))
            .into());
        }
    }
    session.close().await.ok();
    Ok(())
}

async fn retrain(common: &Common, a: &RetrainArgs) -> Result<()> {
    let node = match &a.node {
        Some(n) => Some(Id::new(n).with_context(|| format!("--node `{n}`"))?),
        None => None,
    };
    let within = homeseek_words::parse_span("--within", &a.within)?;
    let (session, c) = client(common).await?;
    let got = c.retrain(&CloudRetrain { node }, within).await;
    session.close().await.ok();
    let done = match got {
        Ok(d) => d.answer,
        Err(homeseek_cloud::CloudError::NotFound(why)) => return Err(Exit::not_found(why).into()),
        Err(e) => return Err(no_worker(e)),
    };
    for m in &done.models {
        println!(
            "{}: model version {} trained on {} samples ({} kept, {} objects, {} bytes) by {}, announced",
            m.node, m.version, m.samples, m.kept, m.clusters, m.bytes, done.worker
        );
    }
    if done.models.is_empty() {
        println!("no model trained by {}", done.worker);
    }
    Ok(())
}
