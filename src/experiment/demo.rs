//! `fitam demo`: the whole experiment on an embedded default — a training world, a No-FF
//! robot's exploration, hindsight labels and balanced datasets, the ensemble trained on them,
//! its held-out scores, the Hadsell et al. spatial-label baseline trained on the same drive,
//! and the closed-loop evaluation of No FF, FITAM, Hadsell, GT FF and Perfect Vision on
//! held-out worlds. With a `forward` section (`fitam demo --camera forward`) the same drive is
//! also recorded by a forward pinhole camera, a second ensemble is trained on it under the
//! paper's real-robot configuration, and its FITAM row joins the same evaluation.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use fitam_core::camera::CameraIntrinsics;
use fitam_core::config::{CameraModel, FitamConfig};
use fitam_learn::baselines::hadsell::{HadsellConfig, SpatialLabelReport};
use fitam_learn::{Dataset, DatasetConfig, DriveLog};
use fitam_runtime::{FarFieldModel, ModelCard, TrainConfig};
use fitam_sim::eval::{self, BASELINE, EvalConfig, GroundTruthFarField, Policy, TrialRecord};
use fitam_sim::explore::{ExploreConfig, explore};
use fitam_sim::render::{PanoramaConfig, Renderer, Scene};
use fitam_sim::worldgen::{WorldConfig, generate};
use serde::{Deserialize, Serialize};

use crate::experiment::drive_log::drive_log;
use crate::experiment::predictors::{FitamFarField, HadsellFarField, train_baseline};
use crate::experiment::scoring::heldout_metrics;

/// Everything the demo does, with its defaults.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DemoConfig {
    /// The training world (its seed differs from every test world's).
    pub train_world: WorldConfig,
    /// The exploration that collects experience in it.
    pub explore: ExploreConfig,
    /// Labels and balancing.
    pub dataset: DatasetConfig,
    /// The ensemble and its training.
    pub train: TrainConfig,
    /// The held-out evaluation (worlds, queries, loop).
    pub eval: EvalConfig,
    /// Held-out panoramas per test world for the AUC and confidence figures.
    pub heldout_poses: usize,
    /// The Hadsell et al. baseline (trained on the same drive log).
    pub hadsell: HadsellConfig,
    /// A forward camera beside the panorama (None: the panorama only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub forward: Option<ForwardDemo>,
}

/// The forward camera of `fitam demo --camera forward`: the paper's real-robot configuration
/// (§VI: G = 2, B = 4 over 25–100 m, Δθ = π/20, M = 15, σ²_th = 0.4, Q = 0.001) on a 90°
/// pinhole camera that records the same drive as the panorama.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ForwardDemo {
    /// Far-field configuration of the forward model (its camera, bins and classes; fusion,
    /// map and label rule as the trial's).
    pub fitam: FitamConfig,
    /// The camera (its model must be `fitam.polar.camera`).
    pub camera: CameraIntrinsics,
    /// Labels and balancing.
    pub dataset: DatasetConfig,
    /// The ensemble and its training.
    pub train: TrainConfig,
}

impl Default for ForwardDemo {
    /// A 90° × 10° camera of 416 × 64 px (1° below the horizon, 1.5 m high, like the
    /// panorama): its centre slices are 32 px wide, the panorama's slice width; 10 slices of
    /// π/20; 4 bins of 18.75 m; 2 classes split at 1.5 m/s (forest and slower / grass, field
    /// and road), each standing for its interval's midpoint (0.75 and 3.25 m/s).
    fn default() -> Self {
        let fov = std::f32::consts::FRAC_PI_2;
        let mut fitam = FitamConfig::default();
        fitam.polar.camera = CameraModel::Forward { fov };
        fitam.polar.slice_width = std::f32::consts::PI / 20.0;
        fitam.polar.range_edges.clear();
        for e in [25.0, 43.75, 62.5, 81.25, 100.0] {
            let _ = fitam.polar.range_edges.push(e);
        }
        fitam.classes.speed_edges.clear();
        for e in [0.0, 1.5, 5.0] {
            let _ = fitam.classes.speed_edges.push(e);
        }
        fitam.classes.speeds.clear();
        for v in [0.75, 3.25] {
            let _ = fitam.classes.speeds.push(v);
        }
        Self {
            fitam,
            camera: CameraIntrinsics {
                model: CameraModel::Forward { fov },
                width: 416,
                ..CameraIntrinsics::default()
            },
            dataset: DatasetConfig::default(),
            train: TrainConfig::default(),
        }
    }
}

impl ForwardDemo {
    /// Checks the configuration and that the camera is the configuration's.
    pub fn validate(&self) -> Result<()> {
        self.fitam.validate().context("forward.fitam")?;
        self.camera.validate().context("forward.camera")?;
        self.dataset.validate().context("forward.dataset")?;
        check_train(&self.train).context("forward.train")?;
        if self.camera.model != self.fitam.polar.camera {
            anyhow::bail!(
                "forward.camera.model is {:?} but forward.fitam.polar.camera is {:?}",
                self.camera.model,
                self.fitam.polar.camera
            );
        }
        Ok(())
    }
}

impl Default for DemoConfig {
    fn default() -> Self {
        Self {
            train_world: WorldConfig::square(1200.0, 1_000_003),
            explore: ExploreConfig::default(),
            dataset: DatasetConfig::default(),
            train: TrainConfig::default(),
            eval: EvalConfig::default(),
            heldout_poses: 20,
            hadsell: HadsellConfig::default(),
            forward: None,
        }
    }
}

/// The demo trains patchify backbones, which need at least one layer.
fn check_train(train: &TrainConfig) -> Result<()> {
    train.validate()?;
    if train.layers.is_empty() {
        anyhow::bail!(
            "layers is empty: the demo trains a patchify backbone, which needs ≥ 1 layer"
        );
    }
    Ok(())
}

impl DemoConfig {
    /// Checks every section whole, before a world is generated or a file written, naming the
    /// bad field by its path in the file.
    pub fn validate(&self) -> Result<()> {
        self.train_world.validate().context("train_world")?;
        self.explore.validate().context("explore")?;
        self.dataset.validate().context("dataset")?;
        check_train(&self.train).context("train")?;
        self.eval.validate().context("eval")?;
        if self.heldout_poses == 0 {
            anyhow::bail!(
                "heldout_poses is 0: the held-out scores need ≥ 1 panorama per test world"
            );
        }
        self.hadsell.validate().context("hadsell")?;
        if let Some(fw) = &self.forward {
            fw.validate()?;
        }
        let seed = self.train_world.seed;
        if let Some((split, i)) = self.eval.world_of_seed(seed) {
            anyhow::bail!(
                "train_world.seed {seed} is the seed of {} world {i} (eval.seed {}, {} worlds): training, validation and test worlds must differ",
                split.name(),
                self.eval.seed,
                self.eval.worlds
            );
        }
        Ok(())
    }

    /// The default with the forward camera beside the panorama (`fitam demo --camera forward`).
    pub fn forward() -> Self {
        Self {
            forward: Some(ForwardDemo::default()),
            ..Self::default()
        }
    }

    /// Terrain relief of `amplitude_m` metres (worldgen's rolling hills) on the training world
    /// and every test world; land cover is laid out as without it.
    pub fn with_relief(mut self, amplitude_m: f32) -> Self {
        self.train_world.relief.amplitude_m = amplitude_m;
        self.eval.world.relief.amplitude_m = amplitude_m;
        self
    }
}

/// What the demo produced.
pub struct DemoResult {
    /// The trained model (with its card's metrics filled in).
    pub model: Arc<FarFieldModel>,
    /// The forward camera's model, when the demo has one.
    pub forward_model: Option<Arc<FarFieldModel>>,
    /// The dataset it was trained on.
    pub dataset: Dataset,
    /// How the Hadsell baseline trained.
    pub hadsell: SpatialLabelReport,
    /// Every trial.
    pub records: Vec<TrialRecord>,
    /// The Table-I-style summary, Markdown.
    pub table: String,
    /// Wall time of each stage, seconds.
    pub stage_seconds: Vec<(String, f64)>,
}

/// Runs the demo, writing its artefacts into `out` when given.
pub fn run(cfg: &DemoConfig, out: Option<&Path>, progress: bool) -> Result<DemoResult> {
    cfg.validate().context("invalid demo configuration")?;
    let fitam = &cfg.eval.trial.fitam;
    let panorama = PanoramaConfig::default();
    let mut stages = Vec::new();
    let mut t = Instant::now();
    let mut stage = |name: &str, t: &mut Instant| {
        let s = t.elapsed().as_secs_f64();
        if progress {
            log::info!("  {name}: {s:.1} s");
        }
        stages.push((name.to_string(), s));
        *t = Instant::now();
    };
    if let Some(out) = out {
        std::fs::create_dir_all(out)
            .with_context(|| format!("cannot create output folder {}", out.display()))?;
        std::fs::write(
            out.join("demo-config.json"),
            serde_json::to_string_pretty(cfg)?,
        )?;
    }

    if progress {
        log::info!(
            "1/5 exploring a {}×{} training world for {:.0} s of drive time…",
            cfg.train_world.width,
            cfg.train_world.height,
            cfg.explore.duration_s
        );
    }
    let world = generate(&cfg.train_world).context("training world")?;
    let scene = Scene::new(&world)?;
    let renderer = Renderer::new(panorama)?;
    let exploration = explore(&world, &scene, &renderer, fitam, &cfg.explore)?;
    if progress {
        log::info!(
            "  {} panoramas over {:.0} m, {} of {} waypoints reached",
            exploration.frames.len(),
            exploration.distance_m,
            exploration.waypoints_reached,
            exploration.waypoints_tried
        );
    }
    let log = drive_log(&world, exploration, renderer.config().camera);
    let forward_log = match &cfg.forward {
        None => None,
        Some(fw) => {
            fw.validate()?;
            if progress {
                log::info!("1b/5 the same drive with the forward camera…");
            }
            let renderer = Renderer::new(PanoramaConfig {
                camera: fw.camera,
                ..panorama
            })?;
            let exploration = explore(&world, &scene, &renderer, &fw.fitam, &cfg.explore)?;
            Some(drive_log(&world, exploration, fw.camera))
        }
    };
    drop(scene);
    stage("explore", &mut t);

    if progress {
        log::info!("2/5 labelling and balancing…");
    }
    let dataset = Dataset::build(&log, fitam, &cfg.dataset)?;
    if progress {
        eprint!("{}", dataset.summary_table());
    }
    if let Some(out) = out {
        dataset.save(out.join("dataset"))?;
    }
    stage("dataset", &mut t);

    if progress {
        log::info!(
            "3/5 training {} samples, M = {} members per bin…",
            dataset.samples.len(),
            cfg.train.members
        );
    }
    let (spec, weights, report) = fitam_learn::train(&dataset, &log, &cfg.train, progress)?;
    if progress {
        log::info!(
            "  best epoch {} of {}, validation loss {:.4}, {:.0} s",
            report.best_epoch,
            report.history.len(),
            report.best_val_loss,
            report.seconds
        );
    }
    let mut card = ModelCard::new(spec, fitam, panorama.camera.width);
    card.training = Some(report);
    card.intrinsics = log.camera;
    let mut model = FarFieldModel::new(card, weights)?;
    stage("train", &mut t);
    let mut forward_model = match (&cfg.forward, &forward_log) {
        (Some(fw), Some(flog)) => {
            let m = train_forward(fw, flog, out, progress)?;
            stage("forward dataset + train", &mut t);
            Some(m)
        }
        _ => None,
    };
    drop(forward_log);

    if progress {
        log::info!("3b/5 training the Hadsell et al. baseline on the same drive…");
    }
    let (baseline, hadsell_report) =
        train_baseline(&log, &panorama, &cfg.hadsell, progress).context("Hadsell baseline")?;
    drop(log);
    if progress {
        log::info!(
            "  {} patches ({} free / {} obstacle labelled), best epoch {} of {}, held-out accuracy {:.3}, {:.0} s",
            hadsell_report.samples,
            hadsell_report.labelled.0,
            hadsell_report.labelled.1,
            hadsell_report.best_epoch,
            hadsell_report.history.len(),
            hadsell_report.val_accuracy,
            hadsell_report.seconds
        );
    }
    if let Some(out) = out {
        let dir = out.join("hadsell");
        std::fs::create_dir_all(&dir)?;
        std::fs::write(
            dir.join("report.json"),
            serde_json::to_string_pretty(&hadsell_report)?,
        )?;
        baseline.net().save(dir.join("model.safetensors"))?;
    }
    stage("hadsell", &mut t);

    if progress {
        log::info!("4/5 generating held-out worlds and scoring the model…");
    }
    let worlds = eval::prepare_worlds(&cfg.eval)?;
    let refs: Vec<&fitam_sim::world::World> = worlds.iter().map(|w| &w.world).collect();
    let metrics = heldout_metrics(
        &model,
        &refs,
        panorama,
        fitam,
        cfg.heldout_poses,
        cfg.eval.seed ^ 0xa0c,
    )?;
    model.card_mut().metrics = metrics;
    if let Some(out) = out {
        model.save(out.join("model"))?;
    }
    let model = Arc::new(model);
    if let (Some(fw), Some(m)) = (&cfg.forward, forward_model.as_mut()) {
        m.card_mut().metrics = heldout_metrics(
            m,
            &refs,
            PanoramaConfig {
                camera: fw.camera,
                ..panorama
            },
            &fw.fitam,
            cfg.heldout_poses,
            cfg.eval.seed ^ 0xa0c,
        )?;
        if let Some(out) = out {
            m.save(out.join("forward").join("model"))?;
        }
    }
    let forward_model = forward_model.map(Arc::new);
    stage("score", &mut t);

    if progress {
        log::info!("5/5 evaluating No FF, FITAM, Hadsell, GT FF and Perfect Vision…");
    }
    let mut policies = vec![
        Policy::NoFarField,
        Policy::FarField(Arc::new(FitamFarField::new(
            model.clone(),
            panorama,
            fitam,
        )?)),
    ];
    if let (Some(fw), Some(m)) = (&cfg.forward, &forward_model) {
        let forward = PanoramaConfig {
            camera: fw.camera,
            ..panorama
        };
        policies.push(Policy::FarField(Arc::new(
            FitamFarField::new(m.clone(), forward, &fw.fitam)?.named("FITAM forward"),
        )));
    }
    policies.extend([
        Policy::MostRecent(Arc::new(HadsellFarField::new(
            Arc::new(baseline),
            panorama,
        )?)),
        Policy::FarField(Arc::new(GroundTruthFarField)),
        Policy::PerfectVision,
    ]);
    let total = worlds.iter().map(|w| w.queries.len()).sum::<usize>() * policies.len();
    let pb = crate::bar(if progress { total as u64 } else { 0 }, "trials");
    let (records, outcomes) = eval::run_trials(&cfg.eval, &worlds, &policies, &|| pb.inc(1))?;
    pb.finish_and_clear();
    let summaries = eval::summarize(&records, BASELINE);
    let e = &cfg.eval;
    let table = format!(
        "{} {} worlds (seeds {}…{}) × {} queries:\n{}",
        e.worlds,
        e.split.name(),
        e.world_seed(0),
        e.world_seed(e.worlds.saturating_sub(1)),
        e.queries.count,
        eval::markdown_table(&summaries, BASELINE)
    );
    if let Some(out) = out {
        let dir = out.join("eval");
        std::fs::create_dir_all(&dir)?;
        eval::write_results(&dir, &records, &summaries)?;
        eval::write_plots(&dir, &worlds, &records, &outcomes, &policies)?;
    }
    stage("evaluate", &mut t);
    Ok(DemoResult {
        model,
        forward_model,
        dataset,
        hadsell: hadsell_report,
        records,
        table,
        stage_seconds: stages,
    })
}

/// The forward camera's dataset and ensemble, from the forward drive log (written under
/// `out/forward/` when given).
fn train_forward(
    fw: &ForwardDemo,
    log: &DriveLog,
    out: Option<&Path>,
    progress: bool,
) -> Result<FarFieldModel> {
    if progress {
        log::info!("3c/5 the forward camera: labelling, balancing and training…");
    }
    let dataset = Dataset::build(log, &fw.fitam, &fw.dataset).context("forward dataset")?;
    if progress {
        eprint!("{}", dataset.summary_table());
    }
    if let Some(out) = out {
        dataset.save(out.join("forward").join("dataset"))?;
    }
    let (spec, weights, report) = fitam_learn::train(&dataset, log, &fw.train, progress)?;
    if progress {
        log::info!(
            "  {} samples of {} × {} px, best epoch {} of {}, validation loss {:.4}, {:.0} s",
            dataset.samples.len(),
            dataset.slice_px,
            dataset.image_height,
            report.best_epoch,
            report.history.len(),
            report.best_val_loss,
            report.seconds
        );
    }
    let mut card = ModelCard::new(spec, &fw.fitam, fw.camera.width);
    card.training = Some(report);
    card.intrinsics = log.camera;
    Ok(FarFieldModel::new(card, weights)?)
}
