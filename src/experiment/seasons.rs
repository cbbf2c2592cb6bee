//! `fitam seasons`: the paper's Table IV in the simulator. A No-FF robot explores a training
//! world in one season (summer); each backbone's ensemble is trained on that drive log. Robots
//! then explore held-out worlds (the evaluation's test seeds, never the training world's), and
//! each held-out drive is rendered again, frame for frame at the same poses, in every season:
//! the same route and the same hindsight map, only the appearance changes. Every model is
//! scored on every season's held-out logs by the rule of
//! [`score_log`](super::scoring::score_log) (class-weighted ROC AUC per range bin with a
//! bootstrap interval over frames).
//!
//! Backbones: the jointly trained default; a frozen ResNet-18 with seeded random weights (the
//! control where pretrained weights cannot be downloaded); a frozen ResNet-18 from a
//! user-supplied torchvision state dict; and a frozen DINOv2 from a user-supplied Hugging Face
//! file ([`Backbone::Dinov2`]).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use candle_core::{DType, Device, Tensor};
use fitam_learn::{Dataset, DriveLog, FrozenBackbone, train_frozen};
use fitam_runtime::{FarFieldModel, ModelCard};
use fitam_sim::explore::{ExploreConfig, explore};
use fitam_sim::render::{PanoramaConfig, Renderer, Scene, Season};
use fitam_sim::worldgen::{WorldConfig, generate};
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};

use super::demo::DemoConfig;
use super::drive_log::drive_log;
use super::scoring::{LogSamples, LogScore, LogScoreConfig};

/// A backbone of the comparison.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Backbone {
    /// The default patchify CNN, trained jointly with the heads (the paper's "No Pre").
    Joint,
    /// A frozen torchvision-layout ResNet-18 with seeded random weights (He-uniform
    /// convolutions, identity batch norms): the control for pretrained features.
    RandomResNet18 {
        /// Seed of the weights.
        seed: u64,
    },
    /// A frozen ResNet-18 from a torchvision state dict in a safetensors file (e.g. ImageNet
    /// weights converted from torchvision's `resnet18` checkpoint).
    ResNet18 {
        /// The safetensors file.
        weights: PathBuf,
        /// Prefix of its tensor names ("" for a bare state dict).
        #[serde(default)]
        prefix: String,
    },
    /// A frozen DINOv2 ViT from a Hugging Face `model.safetensors` (`fitam_runtime::dinov2`),
    /// its CLS feature.
    Dinov2 {
        /// The safetensors file.
        weights: PathBuf,
    },
}

impl Backbone {
    /// The row label of the table.
    pub fn label(&self) -> String {
        match self {
            Backbone::Joint => "jointly trained (No Pre)".into(),
            Backbone::RandomResNet18 { .. } => "ResNet-18, frozen, random weights".into(),
            Backbone::ResNet18 { weights, .. } => format!(
                "ResNet-18, frozen, {}",
                weights.file_name().unwrap_or_default().to_string_lossy()
            ),
            Backbone::Dinov2 { weights } => format!(
                "DINOv2, frozen, {}",
                weights.file_name().unwrap_or_default().to_string_lossy()
            ),
        }
    }

    /// A short name for file names.
    pub fn slug(&self) -> &'static str {
        match self {
            Backbone::Joint => "joint",
            Backbone::RandomResNet18 { .. } => "resnet18-random",
            Backbone::ResNet18 { .. } => "resnet18",
            Backbone::Dinov2 { .. } => "dinov2",
        }
    }
}

/// Everything `fitam seasons` does, with its defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SeasonsConfig {
    /// The training world, its exploration, the dataset, the training and the FITAM
    /// configuration (`eval.trial.fitam`); `eval.world`, `eval.seed` and `eval.split` give the
    /// held-out worlds (world i: `eval.world_seed(i)`, the test split by default). Its
    /// queries, Hadsell and held-out poses are unused.
    pub demo: DemoConfig,
    /// The season the training drive is rendered in.
    pub train_season: Season,
    /// The seasons the held-out drives are rendered in.
    pub seasons: Vec<Season>,
    /// Held-out worlds.
    pub heldout_worlds: usize,
    /// The exploration of each held-out world (its seed is offset by the world's index).
    pub heldout_explore: ExploreConfig,
    /// The backbones compared.
    pub backbones: Vec<Backbone>,
    /// Scoring (bootstrap, confidence out of distribution).
    pub score: LogScoreConfig,
}

impl Default for SeasonsConfig {
    /// A half-hour training drive, two held-out worlds explored for 5 min of drive time each,
    /// the jointly trained backbone and the random frozen ResNet-18, 200 bootstrap resamples.
    fn default() -> Self {
        let mut demo = DemoConfig::default();
        demo.explore.duration_s = 1800.0;
        Self {
            demo,
            train_season: Season::Summer,
            seasons: Season::ALL.to_vec(),
            heldout_worlds: 2,
            heldout_explore: ExploreConfig {
                duration_s: 300.0,
                seed: 77,
                ..ExploreConfig::default()
            },
            backbones: vec![Backbone::Joint, Backbone::RandomResNet18 { seed: 18 }],
            score: LogScoreConfig {
                ood: false,
                ..LogScoreConfig::default()
            },
        }
    }
}

impl SeasonsConfig {
    /// The held-out worlds' generator settings, in order.
    pub fn heldout_world_configs(&self) -> Vec<WorldConfig> {
        (0..self.heldout_worlds)
            .map(|i| WorldConfig {
                seed: self.demo.eval.world_seed(i),
                ..self.demo.eval.world.clone()
            })
            .collect()
    }

    /// Checks the fields this command reads, before any work (and any weights file) is touched.
    pub fn validate(&self) -> Result<()> {
        self.demo.validate().context("demo")?;
        self.heldout_explore.validate().context("heldout_explore")?;
        self.score.validate()?;
        if self.seasons.is_empty() {
            bail!("seasons config: seasons is empty");
        }
        if self.heldout_worlds == 0 {
            bail!("seasons config: heldout_worlds must be ≥ 1");
        }
        if self.backbones.is_empty() {
            bail!("seasons config: backbones is empty");
        }
        let train_seed = self.demo.train_world.seed;
        if let Some(w) = self
            .heldout_world_configs()
            .iter()
            .position(|w| w.seed == train_seed)
        {
            bail!("seasons config: held-out world {w} has the training world's seed {train_seed}");
        }
        for b in &self.backbones {
            match b {
                Backbone::Dinov2 { weights } if !weights.is_file() => bail!(
                    "seasons config: backbone dinov2: weights file {} does not exist",
                    weights.display()
                ),
                Backbone::ResNet18 { weights, .. } if !weights.is_file() => bail!(
                    "seasons config: backbone resnet18: weights file {} does not exist",
                    weights.display()
                ),
                _ => {}
            }
        }
        Ok(())
    }
}

/// One row of the table: a backbone scored on one season's held-out logs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeasonRow {
    /// The backbone's label.
    pub backbone: String,
    /// The season of the held-out logs.
    pub season: Season,
    /// The scores, pooled over the held-out worlds.
    pub score: LogScore,
}

/// What `fitam seasons` produced.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeasonsResult {
    /// The configuration it ran.
    pub config: SeasonsConfig,
    /// Frames of the training drive and samples of its balanced dataset.
    pub train_frames: usize,
    /// Balanced training samples.
    pub train_samples: usize,
    /// Training wall time of each backbone, seconds.
    pub train_seconds: Vec<(String, f64)>,
    /// Frames of each held-out drive.
    pub heldout_frames: Vec<usize>,
    /// Every (backbone, season) row, backbone-major.
    pub rows: Vec<SeasonRow>,
    /// The Markdown table.
    pub table: String,
}

/// A seeded random torchvision-layout ResNet-18 as a frozen backbone: He-uniform convolutions,
/// identity batch norms (the fixture `tests/runtime_learning.rs` uses).
pub fn random_resnet18(seed: u64) -> Result<FrozenBackbone> {
    let dev = Device::Cpu;
    // The tensor names and shapes, from building the network on a fresh VarMap.
    let varmap = candle_nn::VarMap::new();
    let vb = candle_nn::VarBuilder::from_varmap(&varmap, DType::F32, &dev);
    fitam_runtime::resnet::ResNet18::new(vb)?;
    let mut shapes: Vec<(String, Vec<usize>)> = varmap
        .data()
        .lock()
        .map_err(|_| anyhow::anyhow!("ResNet-18 var map poisoned"))?
        .iter()
        .map(|(k, v)| (k.clone(), v.as_tensor().dims().to_vec()))
        .collect();
    shapes.sort();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let mut tensors = Vec::with_capacity(shapes.len());
    for (name, dims) in shapes {
        let n: usize = dims.iter().product();
        let bn_scale = name.ends_with("running_var")
            || ((name.contains("bn") || name.contains("downsample.1")) && name.ends_with("weight"));
        let data: Vec<f32> = if bn_scale {
            vec![1.0; n]
        } else if dims.len() == 4 {
            let a = (6.0f32 / (dims[1] * dims[2] * dims[3]) as f32).sqrt();
            (0..n).map(|_| rng.random_range(-a..a)).collect()
        } else {
            vec![0.0; n]
        };
        tensors.push((name, Tensor::from_vec(data, dims, &dev)?));
    }
    let map: HashMap<String, Tensor> = tensors.iter().cloned().collect();
    let net = fitam_runtime::resnet::ResNet18::new(candle_nn::VarBuilder::from_tensors(
        map,
        DType::F32,
        &dev,
    ))?;
    // Named as the loader names them, so that the trained model saves and loads.
    let prefix = fitam_runtime::model::RESNET18_PREFIX;
    let tensors = tensors
        .into_iter()
        .map(|(k, t)| (format!("{prefix}.{k}"), t))
        .collect();
    Ok(FrozenBackbone::ResNet18 { net, tensors })
}

/// Trains `backbone`'s ensemble on the training drive.
fn train_backbone(
    backbone: &Backbone,
    cfg: &SeasonsConfig,
    dataset: &Dataset,
    log: &DriveLog,
    progress: bool,
) -> Result<FarFieldModel> {
    let fitam = &cfg.demo.eval.trial.fitam;
    let width = log.frames[0].image.width;
    let card = |spec| ModelCard::new(spec, fitam, width);
    let frozen = match backbone {
        Backbone::Joint => {
            let (spec, weights, report) =
                fitam_learn::train(dataset, log, &cfg.demo.train, progress)?;
            let mut c = card(spec);
            c.training = Some(report);
            return Ok(FarFieldModel::new(c, weights)?);
        }
        Backbone::RandomResNet18 { seed } => random_resnet18(*seed)?,
        Backbone::ResNet18 { weights, prefix } => FrozenBackbone::resnet18(weights, prefix)
            .with_context(|| format!("ResNet-18 weights {}", weights.display()))?,
        Backbone::Dinov2 { weights } => {
            FrozenBackbone::dinov2(weights, None, fitam_runtime::dinov2::Dinov2Feature::Cls)
                .with_context(|| format!("DINOv2 weights {}", weights.display()))?
        }
    };
    Ok(train_frozen(dataset, log, &cfg.demo.train, frozen, card, progress)?.0)
}

/// Runs the comparison, writing `seasons-config.json`, `table.md`, `results.json` and each
/// backbone's model into `out` when given.
pub fn run(cfg: &SeasonsConfig, out: Option<&Path>, progress: bool) -> Result<SeasonsResult> {
    cfg.validate()?;
    let fitam = &cfg.demo.eval.trial.fitam;
    let panorama = PanoramaConfig::default();
    let renderer = Renderer::new(panorama)?;
    if let Some(out) = out {
        std::fs::create_dir_all(out)
            .with_context(|| format!("cannot create output folder {}", out.display()))?;
        std::fs::write(
            out.join("seasons-config.json"),
            serde_json::to_string_pretty(cfg)?,
        )?;
    }
    let info = |m: String| {
        if progress {
            log::info!("{m}");
        }
    };

    // 1. The training drive, in the training season.
    info(format!(
        "exploring the {}×{} training world for {:.0} s of drive time ({})…",
        cfg.demo.train_world.width,
        cfg.demo.train_world.height,
        cfg.demo.explore.duration_s,
        cfg.train_season
    ));
    let world = generate(&cfg.demo.train_world).context("training world")?;
    let scene = Scene::with_style(&world, &cfg.train_season.style())?;
    let exploration = explore(&world, &scene, &renderer, fitam, &cfg.demo.explore)?;
    drop(scene);
    let log = drive_log(&world, exploration, renderer.config().camera);
    drop(world);
    let dataset = Dataset::build(&log, fitam, &cfg.demo.dataset)?;
    if progress {
        eprint!("{}", dataset.summary_table());
    }

    // 2. Every backbone's ensemble on it.
    let mut models = Vec::new();
    let mut train_seconds = Vec::new();
    for b in &cfg.backbones {
        info(format!(
            "training {} on {} samples…",
            b.label(),
            dataset.samples.len()
        ));
        let t = Instant::now();
        let model = train_backbone(b, cfg, &dataset, &log, progress)
            .with_context(|| format!("training backbone {}", b.slug()))?;
        train_seconds.push((b.label(), t.elapsed().as_secs_f64()));
        if let Some(out) = out {
            model.save(out.join("models").join(b.slug()))?;
        }
        models.push(model);
    }
    let (train_frames, train_samples) = (log.frames.len(), dataset.samples.len());
    drop(log);
    drop(dataset);

    // 3. The held-out drives: explored once, rendered in every season at the same poses.
    let mut heldout = Vec::new();
    for (i, wc) in cfg.heldout_world_configs().iter().enumerate() {
        let world = generate(wc).with_context(|| format!("held-out world {i}"))?;
        let scene = Scene::with_style(&world, &Season::Summer.style())?;
        let explore_cfg = ExploreConfig {
            seed: cfg.heldout_explore.seed.wrapping_add(i as u64),
            ..cfg.heldout_explore.clone()
        };
        let exploration = explore(&world, &scene, &renderer, fitam, &explore_cfg)
            .with_context(|| format!("exploring held-out world {i}"))?;
        info(format!(
            "held-out world {i} (seed {}): {} frames over {:.0} m",
            wc.seed,
            exploration.frames.len(),
            exploration.distance_m
        ));
        heldout.push((world, exploration));
    }
    let heldout_frames = heldout.iter().map(|(_, e)| e.frames.len()).collect();

    let mut pools: Vec<Vec<LogSamples>> = Vec::new();
    for season in &cfg.seasons {
        let mut row = Vec::new();
        for m in &models {
            row.push(LogSamples::new(m, fitam, &cfg.score)?);
        }
        for (i, (world, exploration)) in heldout.iter().enumerate() {
            let scene = Scene::with_style(world, &season.style())?;
            let mut e = exploration.clone();
            for f in &mut e.frames {
                renderer.render_into(&scene, f.pose, 0, &mut f.image)?;
            }
            let log = drive_log(world, e, renderer.config().camera);
            info(format!(
                "scoring on held-out world {i} in {season} ({} frames)…",
                log.frames.len()
            ));
            for (pool, m) in row.iter_mut().zip(&models) {
                pool.add(m, &log)?;
            }
        }
        pools.push(row);
    }
    // Backbone-major rows.
    let mut by_season: Vec<std::vec::IntoIter<LogSamples>> =
        pools.into_iter().map(|r| r.into_iter()).collect();
    let mut cells: Vec<Vec<LogScore>> = vec![Vec::new(); cfg.backbones.len()];
    for it in &mut by_season {
        for (b, pool) in it.enumerate() {
            cells[b].push(pool.finish());
        }
    }
    let mut rows = Vec::new();
    for (b, scores) in cfg.backbones.iter().zip(cells) {
        for (season, score) in cfg.seasons.iter().zip(scores) {
            rows.push(SeasonRow {
                backbone: b.label(),
                season: *season,
                score,
            });
        }
    }
    let table = markdown_table(&rows);
    let result = SeasonsResult {
        config: cfg.clone(),
        train_frames,
        train_samples,
        train_seconds,
        heldout_frames,
        rows,
        table,
    };
    if let Some(out) = out {
        std::fs::write(out.join("table.md"), &result.table)?;
        std::fs::write(
            out.join("results.json"),
            serde_json::to_string_pretty(&result)?,
        )?;
    }
    Ok(result)
}

/// The rows as a Markdown table like the paper's Table IV: backbone × season, AUC per range bin
/// with its bootstrap interval, and the samples behind each.
pub fn markdown_table(rows: &[SeasonRow]) -> String {
    use std::fmt::Write;
    let Some(first) = rows.first() else {
        return String::new();
    };
    let mut s = String::from("| Backbone | Season |");
    for b in &first.score.bins {
        let _ = write!(s, " AUC {:.0}–{:.0} m |", b.range_m[0], b.range_m[1]);
    }
    s.push_str(" Samples per bin | Frames |\n|---|---|");
    for _ in &first.score.bins {
        s.push_str("---:|");
    }
    s.push_str("---:|---:|\n");
    for r in rows {
        let _ = write!(s, "| {} | {} |", r.backbone, r.season);
        for b in &r.score.bins {
            let cell = match (b.auc, b.auc_interval) {
                (Some(a), Some([lo, hi])) => format!(" {a:.3} [{lo:.3}, {hi:.3}] |"),
                (Some(a), None) => format!(" {a:.3} |"),
                _ => " – |".into(),
            };
            s.push_str(&cell);
        }
        let samples: Vec<String> = r.score.bins.iter().map(|b| b.samples.to_string()).collect();
        let _ = writeln!(s, " {} | {} |", samples.join(" / "), r.score.frames);
    }
    s
}
