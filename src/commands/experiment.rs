//! The experiment's commands: the end-to-end demo and its steps (collect a drive log, train,
//! score a model on held-out worlds).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use fitam::experiment::demo::{self, DemoConfig};
use fitam::experiment::drive_log::{drive_log, write_mcap};
use fitam::experiment::scoring::heldout_metrics;
use fitam_learn::{Dataset, DriveLog, FrozenBackbone, train_frozen};
use fitam_runtime::{FarFieldModel, ModelCard};
use fitam_sim::eval::{self, EvalConfig};
use fitam_sim::render::{PanoramaConfig, Renderer, Scene};
use fitam_sim::worldgen::generate;

use super::config::read_json;

#[derive(clap::Args)]
pub struct DemoArgs {
    /// Demo config (JSON, see `fitam demo-config`); default: the embedded one.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override the exploration's drive time, seconds.
    #[arg(long)]
    pub explore_seconds: Option<f64>,
    /// Override the number of test worlds.
    #[arg(long)]
    pub worlds: Option<usize>,
    /// Override the queries per test world.
    #[arg(long)]
    pub queries: Option<usize>,
    /// Override the training epoch limit.
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Terrain relief (rolling hills) of this many metres on the training and test worlds,
    /// where the Hadsell baseline's flat-ground projection misplaces far-field cells.
    #[arg(long)]
    pub relief: Option<f32>,
    /// Output folder.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
}

/// `fitam demo`.
pub fn demo(args: DemoArgs) -> Result<()> {
    let DemoArgs {
        config,
        explore_seconds,
        worlds,
        queries,
        epochs,
        relief,
        out,
    } = args;

    let mut cfg: DemoConfig = match config {
        Some(path) => read_json(&path, "demo config")?,
        None => DemoConfig::default(),
    };
    if let Some(r) = relief {
        cfg = cfg.with_relief(r);
    }
    if let Some(s) = explore_seconds {
        cfg.explore.duration_s = s;
    }
    if let Some(w) = worlds {
        cfg.eval.worlds = w;
    }
    if let Some(q) = queries {
        cfg.eval.queries.count = q;
    }
    if let Some(e) = epochs {
        cfg.train.max_epochs = e;
    }
    let t = Instant::now();
    let result = demo::run(&cfg, Some(&out), true)?;
    let m = &result.model.card().metrics;
    println!("{}", result.table);
    println!(
        "model: AUC per bin {:?}; mean confidence {:.3} in distribution, out of distribution {:.3} (M = {}) vs {:.3} (M = 1)",
        m.auc_per_bin
            .iter()
            .map(|a| a.map(|v| (v * 1000.0).round() / 1000.0))
            .collect::<Vec<_>>(),
        m.confidence_in_distribution.unwrap_or(f64::NAN),
        m.confidence_ood_all_members.unwrap_or(f64::NAN),
        cfg.train.members,
        m.confidence_ood_one_member.unwrap_or(f64::NAN),
    );
    let stages: Vec<String> = result
        .stage_seconds
        .iter()
        .map(|(n, s)| format!("{n} {s:.0} s"))
        .collect();
    println!(
        "done in {:.1} min ({}); model, dataset, results and plots in {}",
        t.elapsed().as_secs_f64() / 60.0,
        stages.join(", "),
        out.display()
    );
    Ok(())
}

/// `fitam demo-config`.
pub fn demo_config() -> Result<()> {
    println!("{}", serde_json::to_string_pretty(&DemoConfig::default())?);
    Ok(())
}

#[derive(clap::Args)]
pub struct CollectArgs {
    /// Demo config (JSON) whose `train_world` and `explore` are used; default: the embedded one.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override the drive time, seconds.
    #[arg(long)]
    pub seconds: Option<f64>,
    /// Output folder (drivelog.json, map.safetensors, frames/).
    #[arg(long, default_value = "out/drivelog")]
    pub out: PathBuf,
    /// Also write the drive as a rosbag2 MCAP (CompressedImage png, CameraInfo, Odometry, /tf,
    /// /tf_static, GridMap local costmaps) that `fitam import` reads back into the same log.
    #[arg(long)]
    pub mcap: Option<PathBuf>,
}

/// `fitam collect`.
pub fn collect(args: CollectArgs) -> Result<()> {
    let CollectArgs {
        config,
        seconds,
        out,
        mcap,
    } = args;

    let mut cfg: DemoConfig = match config {
        Some(path) => read_json(&path, "demo config")?,
        None => DemoConfig::default(),
    };
    if let Some(s) = seconds {
        cfg.explore.duration_s = s;
    }
    let t = Instant::now();
    let world = generate(&cfg.train_world)?;
    let scene = Scene::new(&world)?;
    let renderer = Renderer::new(PanoramaConfig::default())?;
    let exploration = fitam_sim::explore::explore(
        &world,
        &scene,
        &renderer,
        &cfg.eval.trial.fitam,
        &cfg.explore,
    )?;
    let (frames, metres) = (exploration.frames.len(), exploration.distance_m);
    if let Some(path) = &mcap {
        write_mcap(&world, &exploration, renderer.config().camera, path)
            .with_context(|| format!("cannot write {}", path.display()))?;
        println!("rosbag2 MCAP in {}", path.display());
    }
    let log = drive_log(&world, exploration, renderer.config().camera);
    log.save(&out)?;
    println!(
        "{frames} panoramas over {metres:.0} m ({:.1} % of the world observed) in {:.1} s; drive log in {}",
        100.0 * log.map.observed_fraction(),
        t.elapsed().as_secs_f64(),
        out.display()
    );
    Ok(())
}

#[derive(clap::Args)]
pub struct TrainArgs {
    /// Drive-log folder (from `fitam collect` or a robot's recorder).
    pub log: PathBuf,
    /// Demo config (JSON) whose `dataset`, `train` and `eval.trial.fitam` are used.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Train heads only on a frozen torchvision ResNet-18 from this safetensors file.
    #[arg(long)]
    pub resnet18: Option<PathBuf>,
    /// Output folder (model/ and dataset/).
    #[arg(long, default_value = "out/train")]
    pub out: PathBuf,
}

/// `fitam train`.
pub fn train(args: TrainArgs) -> Result<()> {
    let TrainArgs {
        log,
        config,
        resnet18,
        out,
    } = args;

    let cfg: DemoConfig = match config {
        Some(path) => read_json(&path, "demo config")?,
        None => DemoConfig::default(),
    };
    let fitam = &cfg.eval.trial.fitam;
    let log = DriveLog::load(&log)
        .with_context(|| format!("cannot read the drive log in {}", log.display()))?;
    let dataset = Dataset::build(&log, fitam, &cfg.dataset)?;
    eprint!("{}", dataset.summary_table());
    dataset.save(out.join("dataset"))?;
    let width = log.frames[0].image.width;
    let card = |spec| ModelCard::new(spec, fitam, width);
    let model = match resnet18 {
        None => {
            let (spec, weights, report) = fitam_learn::train(&dataset, &log, &cfg.train, true)?;
            let mut c = card(spec);
            c.training = Some(report);
            FarFieldModel::new(c, weights)?
        }
        Some(path) => {
            let backbone = FrozenBackbone::resnet18(&path, "")?;
            train_frozen(&dataset, &log, &cfg.train, backbone, card, true)?.0
        }
    };
    model.save(out.join("model"))?;
    let r = model.card().training.as_ref().expect("trained");
    println!(
        "best epoch {} of {}, validation loss {:.4}, {:.0} s; model in {}",
        r.best_epoch,
        r.history.len(),
        r.best_val_loss,
        r.seconds,
        out.join("model").display()
    );
    Ok(())
}

#[derive(clap::Args)]
pub struct ScoreArgs {
    /// Model folder (model.safetensors + model.json, as `fitam demo` writes).
    pub model: PathBuf,
    /// Panoramas per world.
    #[arg(long, default_value_t = 20)]
    pub poses: usize,
}

/// `fitam score`.
pub fn score(args: ScoreArgs) -> Result<()> {
    let ScoreArgs { model, poses } = args;

    let m = FarFieldModel::load(&model)
        .with_context(|| format!("cannot load the model in {}", model.display()))?;
    let cfg = EvalConfig::default();
    let worlds = eval::prepare_worlds(&cfg)?;
    let refs: Vec<_> = worlds.iter().map(|w| &w.world).collect();
    let metrics = heldout_metrics(
        &m,
        &refs,
        PanoramaConfig::default(),
        &cfg.trial.fitam,
        poses,
        cfg.seed ^ 0xa0c,
    )?;
    println!("{}", serde_json::to_string_pretty(&metrics)?);
    Ok(())
}
