//! The experiment's commands: the end-to-end demo and its steps (collect a drive log, train,
//! score a model on held-out worlds or a drive log), and the seasons comparison (Table IV).

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use fitam::experiment::demo::{self, DemoConfig};
use fitam::experiment::drive_log::{drive_log, write_mcap};
use fitam::experiment::scoring::{LogSamples, LogScoreConfig, heldout_scored};
use fitam::experiment::seasons::{self, Backbone};
use fitam_learn::{Dataset, DriveLog, FrozenBackbone, train_frozen};
use fitam_runtime::{FarFieldModel, ModelCard};
use fitam_sim::eval::{self, EvalConfig};
use fitam_sim::render::{PanoramaConfig, Renderer, Scene, Season};
use fitam_sim::worldgen::generate;

use super::config::{load_ablate_config, load_demo_config, load_seasons_config};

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
    /// Evaluate on `validation` worlds (for tuning) instead of the `test` worlds reported.
    #[arg(long, value_enum)]
    pub split: Option<super::config::SplitArg>,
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
    /// `forward`: also record the drive with a 90° forward camera, train the paper's
    /// real-robot configuration on it (G = 2, B = 4, Δθ = π/20) and evaluate its FITAM row
    /// beside the panorama's (the embedded forward default, or the config's `forward`).
    #[arg(long, value_enum)]
    pub camera: Option<CameraArg>,
    /// Output folder.
    #[arg(long, default_value = "out/demo")]
    pub out: PathBuf,
}

/// Which cameras the demo runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum CameraArg {
    /// The panorama only.
    Panorama,
    /// A forward camera beside the panorama.
    Forward,
}

#[derive(clap::Args)]
pub struct DemoConfigArgs {
    /// `forward`: the configuration of `fitam demo --camera forward`.
    #[arg(long, value_enum)]
    pub camera: Option<CameraArg>,
}

/// `fitam demo`.
pub fn demo(args: DemoArgs) -> Result<()> {
    let DemoArgs {
        config,
        explore_seconds,
        worlds,
        split,
        queries,
        epochs,
        relief,
        camera,
        out,
    } = args;

    let mut cfg = load_demo_config(config.as_deref())?;
    match camera {
        Some(CameraArg::Forward) if cfg.forward.is_none() => {
            cfg.forward = DemoConfig::forward().forward;
        }
        Some(CameraArg::Panorama) => cfg.forward = None,
        _ => {}
    }
    if let Some(r) = relief {
        cfg = cfg.with_relief(r);
    }
    if let Some(s) = explore_seconds {
        cfg.explore.duration_s = s;
    }
    if let Some(w) = worlds {
        cfg.eval.worlds = w;
    }
    if let Some(s) = split {
        cfg.eval.split = s.into();
    }
    if let Some(q) = queries {
        cfg.eval.queries.count = q;
    }
    if let Some(e) = epochs {
        cfg.train.max_epochs = e;
        if let Some(fw) = cfg.forward.as_mut() {
            fw.train.max_epochs = e;
        }
    }
    let t = Instant::now();
    let result = demo::run(&cfg, Some(&out), true)?;
    println!("{}", result.table);
    let models = std::iter::once(("model", &result.model, cfg.train.members)).chain(
        result
            .forward_model
            .iter()
            .zip(&cfg.forward)
            .map(|(m, fw)| ("forward model", m, fw.train.members)),
    );
    for (name, model, members) in models {
        let m = &model.card().metrics;
        println!(
            "{name}: AUC per bin {:?}; mean confidence {:.3} in distribution, out of distribution {:.3} (M = {members}) vs {:.3} (M = 1)",
            m.auc_per_bin
                .iter()
                .map(|a| a.map(|v| (v * 1000.0).round() / 1000.0))
                .collect::<Vec<_>>(),
            m.confidence_in_distribution.unwrap_or(f64::NAN),
            m.confidence_ood_all_members.unwrap_or(f64::NAN),
            m.confidence_ood_one_member.unwrap_or(f64::NAN),
        );
    }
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
pub fn demo_config(args: DemoConfigArgs) -> Result<()> {
    let cfg = match args.camera {
        Some(CameraArg::Forward) => DemoConfig::forward(),
        _ => DemoConfig::default(),
    };
    println!("{}", serde_json::to_string_pretty(&cfg)?);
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
    /// Render the drive's frames in this season (summer, fall, winter); the route and the
    /// hindsight map do not depend on it.
    #[arg(long, default_value_t = Season::Summer)]
    pub season: Season,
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
        season,
        out,
        mcap,
    } = args;

    let mut cfg = load_demo_config(config.as_deref())?;
    if let Some(s) = seconds {
        cfg.explore.duration_s = s;
    }
    let t = Instant::now();
    let world = generate(&cfg.train_world)?;
    let scene = Scene::with_style(&world, &season.style())?;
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
    /// Demo config (JSON) whose `dataset`, `train` and `eval.trial.fitam` are used; for a drive
    /// log of a forward camera, its `forward` section's (`fitam demo-config --camera forward`).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Train heads only on a frozen torchvision ResNet-18 from this safetensors file.
    #[arg(long, conflicts_with = "backbone")]
    pub resnet18: Option<PathBuf>,
    /// Train heads only on this frozen backbone, read from `--weights` (`dinov2`: a Hugging
    /// Face `Dinov2Model` safetensors file, e.g. facebook/dinov2-small's model.safetensors;
    /// the model card records its path and SHA-256 instead of copying it).
    #[arg(long, value_enum, requires = "weights")]
    pub backbone: Option<BackboneArg>,
    /// The frozen backbone's weights file.
    #[arg(long, requires = "backbone")]
    pub weights: Option<PathBuf>,
    /// DINOv2 feature: the CLS token, or CLS ⊕ mean patch token.
    #[arg(long, value_enum, default_value_t = Dinov2FeatureArg::Cls)]
    pub dinov2_feature: Dinov2FeatureArg,
    /// DINOv2 attention heads (default: hidden size / 64, as every released DINOv2).
    #[arg(long)]
    pub dinov2_heads: Option<usize>,
    /// Output folder (model/ and dataset/).
    #[arg(long, default_value = "out/train")]
    pub out: PathBuf,
}

/// `fitam train --backbone`.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum BackboneArg {
    /// A torchvision ResNet-18 state dict (as `--resnet18`).
    Resnet18,
    /// A DINOv2 ViT (S/14, B/14, with or without registers) in the Hugging Face layout.
    Dinov2,
}

/// `fitam train --dinov2-feature`.
#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Dinov2FeatureArg {
    /// The CLS token after the final LayerNorm.
    Cls,
    /// CLS ⊕ the mean patch token.
    ClsMean,
}

/// `fitam train`.
pub fn train(args: TrainArgs) -> Result<()> {
    let TrainArgs {
        log,
        config,
        resnet18,
        backbone,
        weights,
        dinov2_feature,
        dinov2_heads,
        out,
    } = args;
    let (resnet18, dinov2) = match (backbone, weights) {
        (Some(BackboneArg::Resnet18), Some(w)) => (Some(w), None),
        (Some(BackboneArg::Dinov2), Some(w)) => (resnet18, Some(w)),
        _ => (resnet18, None),
    };

    let cfg = load_demo_config(config.as_deref())?;
    let log = DriveLog::load(&log)
        .with_context(|| format!("cannot read the drive log in {}", log.display()))?;
    let forward = log
        .camera
        .is_some_and(|c| c.model != fitam_core::config::CameraModel::Panorama);
    let (fitam, dataset_cfg, train_cfg) = match &cfg.forward {
        Some(fw) if forward => (&fw.fitam, &fw.dataset, &fw.train),
        _ => (&cfg.eval.trial.fitam, &cfg.dataset, &cfg.train),
    };
    let dataset = Dataset::build(&log, fitam, dataset_cfg)?;
    eprint!("{}", dataset.summary_table());
    dataset.save(out.join("dataset"))?;
    let width = log.frames[0].image.width;
    let camera = log.camera;
    let card = |spec| {
        let mut c = ModelCard::new(spec, fitam, width);
        c.intrinsics = camera;
        c
    };
    let model = match (resnet18, dinov2) {
        (_, Some(path)) => {
            let feature = match dinov2_feature {
                Dinov2FeatureArg::Cls => fitam_runtime::dinov2::Dinov2Feature::Cls,
                Dinov2FeatureArg::ClsMean => fitam_runtime::dinov2::Dinov2Feature::ClsMean,
            };
            let backbone = FrozenBackbone::dinov2(&path, dinov2_heads, feature)
                .with_context(|| format!("cannot load DINOv2 from {}", path.display()))?;
            train_frozen(&dataset, &log, train_cfg, backbone, card, true)?.0
        }
        (None, None) => {
            let (spec, weights, report) = fitam_learn::train(&dataset, &log, train_cfg, true)?;
            let mut c = card(spec);
            c.training = Some(report);
            FarFieldModel::new(c, weights)?
        }
        (Some(path), None) => {
            let backbone = FrozenBackbone::resnet18(&path, "")?;
            train_frozen(&dataset, &log, train_cfg, backbone, card, true)?.0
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
    /// Score on this drive log (imported or from `fitam collect`), labelled from its own
    /// hindsight map, instead of the held-out evaluation worlds.
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// Demo config (JSON) whose `eval.trial.fitam` labels the log (default: the embedded one).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Held-out worlds: panoramas per world.
    #[arg(long, default_value_t = 20)]
    pub poses: usize,
    /// Held-out worlds: render them in this season (summer, fall, winter).
    #[arg(long, default_value_t = Season::Summer)]
    pub season: Season,
    /// Drive log: bootstrap resamples of its frames for the AUC interval (0: none).
    #[arg(long, default_value_t = LogScoreConfig::default().bootstrap)]
    pub bootstrap: usize,
    /// Drive log: skip the out-of-distribution confidence (two more passes of the model).
    #[arg(long)]
    pub no_ood: bool,
    /// Also write the scores as JSON to this file.
    #[arg(long)]
    pub json: Option<PathBuf>,
    /// Also draw the figures into this folder: reliability.png (the top class's predicted
    /// probability against how often it is right, per range bin, with counts), confusion.png
    /// (per range bin) and auc_per_bin.png, each with an SVG beside it.
    #[arg(long, value_name = "DIR")]
    pub figures: Option<PathBuf>,
}

/// `fitam score`.
pub fn score(args: ScoreArgs) -> Result<()> {
    let ScoreArgs {
        model,
        log,
        config,
        poses,
        season,
        bootstrap,
        no_ood,
        json,
        figures,
    } = args;

    let cfg = load_demo_config(config.as_deref())?;
    let score_cfg = LogScoreConfig {
        bootstrap,
        ood: !no_ood,
        ..LogScoreConfig::default()
    };
    score_cfg.validate()?;
    let m = FarFieldModel::load(&model)
        .with_context(|| format!("cannot load the model in {}", model.display()))?;
    let text = match log {
        Some(dir) => {
            let log = DriveLog::load(&dir)
                .with_context(|| format!("cannot read the drive log in {}", dir.display()))?;
            let mut pool = LogSamples::new(&m, &cfg.eval.trial.fitam, &score_cfg)
                .with_context(|| format!("scoring the drive log in {}", dir.display()))?;
            pool.add(&m, &log)
                .with_context(|| format!("scoring the drive log in {}", dir.display()))?;
            if let Some(fig) = &figures {
                let files = pool.samples().write_figures(fig, "the drive log")?;
                println!("figures: {}", list_files(&files));
            }
            let s = pool.finish();
            if let Some(path) = &json {
                write_json(path, &s)?;
            }
            s.text()
        }
        None => {
            let eval_cfg = EvalConfig::default();
            let worlds = eval::prepare_worlds(&eval_cfg)?;
            let refs: Vec<_> = worlds.iter().map(|w| &w.world).collect();
            let (metrics, samples) = heldout_scored(
                &m,
                &refs,
                PanoramaConfig::default(),
                &eval_cfg.trial.fitam,
                poses,
                eval_cfg.seed ^ 0xa0c,
                &season.style(),
            )?;
            if let Some(fig) = &figures {
                let files = samples.write_figures(fig, "held-out worlds")?;
                println!("figures: {}", list_files(&files));
            }
            if let Some(path) = &json {
                write_json(path, &metrics)?;
            }
            serde_json::to_string_pretty(&metrics)?
        }
    };
    println!("{text}");
    Ok(())
}

fn list_files(files: &[PathBuf]) -> String {
    files
        .iter()
        .map(|f| f.display().to_string())
        .collect::<Vec<_>>()
        .join(", ")
}

fn write_json(path: &std::path::Path, value: &impl serde::Serialize) -> Result<()> {
    std::fs::write(path, serde_json::to_string_pretty(value)?)
        .with_context(|| format!("cannot write {}", path.display()))
}

#[derive(clap::Args)]
pub struct SeasonsArgs {
    /// Seasons config (JSON, see `fitam seasons --print-config`); default: the embedded one.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Print the configuration that would run, as JSON, and exit.
    #[arg(long)]
    pub print_config: bool,
    /// Override the training drive time, seconds.
    #[arg(long)]
    pub explore_seconds: Option<f64>,
    /// Override each held-out drive's time, seconds.
    #[arg(long)]
    pub heldout_seconds: Option<f64>,
    /// Override the number of held-out worlds.
    #[arg(long)]
    pub worlds: Option<usize>,
    /// Override the training epoch limit.
    #[arg(long)]
    pub epochs: Option<usize>,
    /// Add a frozen ResNet-18 from this torchvision state dict (safetensors).
    #[arg(long)]
    pub resnet18_weights: Option<PathBuf>,
    /// Add a frozen DINOv2 from this Hugging Face `model.safetensors` (needs the runtime's
    /// DINOv2 backbone; this build refuses it).
    #[arg(long)]
    pub dinov2_weights: Option<PathBuf>,
    /// Leave out the random-weight ResNet-18 control.
    #[arg(long)]
    pub no_random_resnet18: bool,
    /// Output folder (seasons-config.json, table.md, results.json, models/).
    #[arg(long, default_value = "out/seasons")]
    pub out: PathBuf,
}

/// `fitam seasons`.
pub fn seasons(args: SeasonsArgs) -> Result<()> {
    let mut cfg = load_seasons_config(args.config.as_deref())?;
    if let Some(s) = args.explore_seconds {
        cfg.demo.explore.duration_s = s;
    }
    if let Some(s) = args.heldout_seconds {
        cfg.heldout_explore.duration_s = s;
    }
    if let Some(w) = args.worlds {
        cfg.heldout_worlds = w;
    }
    if let Some(e) = args.epochs {
        cfg.demo.train.max_epochs = e;
    }
    if args.no_random_resnet18 {
        cfg.backbones
            .retain(|b| !matches!(b, Backbone::RandomResNet18 { .. }));
    }
    if let Some(weights) = args.resnet18_weights {
        cfg.backbones.push(Backbone::ResNet18 {
            weights,
            prefix: String::new(),
        });
    }
    if let Some(weights) = args.dinov2_weights {
        cfg.backbones.push(Backbone::Dinov2 { weights });
    }
    if args.print_config {
        println!("{}", serde_json::to_string_pretty(&cfg)?);
        return Ok(());
    }
    let t = Instant::now();
    let result = seasons::run(&cfg, Some(&args.out), true)?;
    println!("{}", result.table);
    println!(
        "done in {:.1} min; table, results and models in {}",
        t.elapsed().as_secs_f64() / 60.0,
        args.out.display()
    );
    Ok(())
}

#[derive(clap::Args)]
pub struct AblateArgs {
    /// Ablation config (JSON, see `--print-config`); default: the embedded one.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Run only these families (repeatable; default: the config's).
    #[arg(long = "family", value_enum)]
    pub families: Vec<fitam::experiment::ablate::Family>,
    /// Override the number of test worlds.
    #[arg(long)]
    pub worlds: Option<usize>,
    /// Override the queries per test world.
    #[arg(long)]
    pub queries: Option<usize>,
    /// Evaluate on `validation` worlds (for tuning) instead of the `test` worlds reported.
    #[arg(long, value_enum)]
    pub split: Option<super::config::SplitArg>,
    /// Print the configuration (after the overrides) as JSON and exit.
    #[arg(long)]
    pub print_config: bool,
    /// Print how many models the configuration trains and exit (a SLURM array's size).
    #[arg(long, conflicts_with = "train_model")]
    pub count_models: bool,
    /// Train only model I (0-based) into --out/rows/ and exit: one task of a SLURM array. A
    /// later `ablate` with the same --out and configuration uses the models it finds there.
    #[arg(long, value_name = "I")]
    pub train_model: Option<usize>,
    /// Output folder.
    #[arg(long, default_value = "out/ablate")]
    pub out: PathBuf,
}

/// `fitam ablate`.
pub fn ablate(args: AblateArgs) -> Result<()> {
    let mut cfg = load_ablate_config(args.config.as_deref())?;
    if !args.families.is_empty() {
        cfg.families = args.families;
    }
    if let Some(w) = args.worlds {
        cfg.demo.eval.worlds = w;
    }
    if let Some(q) = args.queries {
        cfg.demo.eval.queries.count = q;
    }
    if let Some(s) = args.split {
        cfg.demo.eval.split = s.into();
    }
    if args.print_config {
        cfg.validate()?;
        println!("{}", serde_json::to_string_pretty(&cfg)?);
        return Ok(());
    }
    use fitam::experiment::ablate;
    if args.count_models {
        println!("{}", ablate::model_count(&cfg)?);
        return Ok(());
    }
    if let Some(i) = args.train_model {
        let (name, seconds) = ablate::train_model(&cfg, i, &args.out, true)?;
        match seconds {
            Some(s) => println!(
                "model {i} ({name}) trained in {s:.1} s into {}",
                args.out.display()
            ),
            None => println!(
                "model {i} ({name}) was there already in {}",
                args.out.display()
            ),
        }
        return Ok(());
    }
    let t = Instant::now();
    let result = ablate::run(&cfg, Some(&args.out), true)?;
    println!("{}", result.table);
    let train: f64 = result.train_seconds.iter().map(|(_, s)| s).sum();
    println!(
        "done in {:.1} min ({} models trained in {:.1} min, {} found); results in {}",
        t.elapsed().as_secs_f64() / 60.0,
        result.train_seconds.len(),
        train / 60.0,
        result.reused.len(),
        args.out.display()
    );
    Ok(())
}
