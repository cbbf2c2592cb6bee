//! `fitam ablate`: the paper's Table II ablations (§V-C) under the demo's protocol. Every row
//! trains its own ensemble on the same drive of the same training world (II-1: the same drive
//! cut shorter; II-2: one model with eleven 25 m bins out to 300 m, rows ignoring the bins
//! beyond their max distance), and every row is evaluated on the same queries of the same
//! held-out worlds, beside No FF, GT FF and Perfect Vision, in one evaluation.
//!
//! Row configurations follow the reference's generated ablation configs
//! (`results/configs/simulated_radial_configs/create_configs.py`): range bins are
//! `linspace(25, 100, N + 1)`, a heading bin is a slice of `2π / N`, and the cost classes are the
//! reference's `{2..6}_speeds` edges and speeds over 0–5 m/s.

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result};
use fitam_core::Measurement;
use fitam_core::config::FitamConfig;
use fitam_learn::{Dataset, DriveLog};
use fitam_runtime::{FarFieldModel, ModelCard};
use fitam_sim::eval::{
    self, BASELINE, FarFieldPredictor, FrameContext, GroundTruthFarField, MethodSummary, Policy,
    PredictError, PredictorFrame, TrialRecord,
};
use fitam_sim::explore::explore;
use fitam_sim::render::{PanoramaConfig, Renderer, Scene};
use fitam_sim::worldgen::generate;
use serde::{Deserialize, Serialize};

use crate::experiment::demo::DemoConfig;
use crate::experiment::drive_log::drive_log;
use crate::experiment::predictors::FitamFarField;

/// One of Table II's families.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "snake_case")]
pub enum Family {
    /// II-1: minutes of driving the dataset is made from.
    CollectionTime,
    /// II-2: the farthest range bin whose predictions are used.
    MaxDistance,
    /// II-3: range bins over 25–100 m.
    RangeBins,
    /// II-4: heading bins over 360°.
    HeadingBins,
    /// II-5: range and heading bins jointly (`XrYh`).
    RangeHeading,
    /// II-6: cost classes over 0–5 m/s.
    Classes,
}

impl Family {
    /// Every family, in the paper's order.
    pub const ALL: [Family; 6] = [
        Family::CollectionTime,
        Family::MaxDistance,
        Family::RangeBins,
        Family::HeadingBins,
        Family::RangeHeading,
        Family::Classes,
    ];

    /// The paper's number, `II-1` … `II-6`.
    pub fn id(self) -> &'static str {
        match self {
            Family::CollectionTime => "II-1",
            Family::MaxDistance => "II-2",
            Family::RangeBins => "II-3",
            Family::HeadingBins => "II-4",
            Family::RangeHeading => "II-5",
            Family::Classes => "II-6",
        }
    }

    /// The paper's title.
    pub fn title(self) -> &'static str {
        match self {
            Family::CollectionTime => "Dataset collection time",
            Family::MaxDistance => "Max prediction distance",
            Family::RangeBins => "Range bin fidelity",
            Family::HeadingBins => "Heading bin fidelity",
            Family::RangeHeading => "Range and heading bin fidelity",
            Family::Classes => "Number of cost classes",
        }
    }
}

/// What `fitam ablate` runs, with small defaults (see the README for how long they take).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AblateConfig {
    /// The training world, the exploration (its `duration_s` is the whole collection budget),
    /// labels, training and the held-out evaluation: the demo's. The Hadsell baseline, the
    /// forward camera and the held-out scores are not used.
    pub demo: DemoConfig,
    /// The families to run, in this order.
    pub families: Vec<Family>,
    /// II-1 rows: drive times, seconds (each at most `demo.explore.duration_s`).
    pub collection_s: Vec<f64>,
    /// II-2's model: 25 m bins from the configuration's inner edge out to this, metres (the
    /// paper: eleven bins to 300 m).
    pub long_range_m: f32,
    /// II-2 rows: max distances, metres (bin edges of that model, at most `long_range_m`).
    pub max_distance_m: Vec<f32>,
    /// II-3 rows: range bins over 25–100 m.
    pub range_bins: Vec<usize>,
    /// II-4 rows: heading bins over 360°.
    pub heading_bins: Vec<usize>,
    /// II-5 rows: `[range bins, heading bins]`.
    pub range_heading: Vec<[usize; 2]>,
    /// II-6 rows: cost classes (2 to 6).
    pub classes: Vec<usize>,
}

impl Default for AblateConfig {
    /// The paper's rows, on the demo's training world and drive, evaluated like the paper's
    /// ablations with 10 queries per world, on 4 test worlds.
    fn default() -> Self {
        let mut demo = DemoConfig::default();
        demo.eval.worlds = 4;
        demo.eval.queries.count = 10;
        Self {
            collection_s: vec![600.0, 1800.0, demo.explore.duration_s],
            demo,
            families: Family::ALL.to_vec(),
            long_range_m: 300.0,
            max_distance_m: vec![100.0, 150.0, 200.0, 250.0, 300.0],
            range_bins: vec![1, 2, 4, 8, 10],
            heading_bins: vec![4, 8, 16, 32, 64],
            range_heading: vec![[1, 4], [2, 8], [4, 16], [8, 32], [10, 64]],
            classes: vec![2, 3, 4, 5, 6],
        }
    }
}

/// The reference's ablation classes (`vary_classes/{2..6}_speeds`): class edges and each
/// class's speed, m/s.
fn class_table(classes: usize) -> Option<(&'static [f32], &'static [f32])> {
    Some(match classes {
        2 => (&[0.0, 2.5, 5.0], &[1.6667, 3.3333]),
        3 => (&[0.0, 1.1, 3.5, 5.0], &[0.5, 2.5, 5.0]),
        4 => (&[0.0, 0.3, 1.1, 3.5, 5.0], &[0.15, 0.75, 2.5, 5.0]),
        5 => (
            &[0.0, 0.3, 1.1, 2.5, 3.5, 5.0],
            &[0.15, 0.75, 2.0, 3.0, 5.0],
        ),
        6 => (
            &[0.0, 0.3, 0.6, 1.1, 2.5, 3.5, 5.0],
            &[0.1, 0.5, 1.0, 2.0, 3.0, 5.0],
        ),
        _ => return None,
    })
}

/// The bin width of II-2's model, metres.
const LONG_RANGE_BIN_M: f32 = 25.0;

/// `base` with `n` range bins of equal width over its range (25–100 m by default).
fn with_range_bins(base: &FitamConfig, n: usize, outer: f32) -> Result<FitamConfig> {
    let mut f = base.clone();
    let inner = base.polar.range_edges.first().copied().unwrap_or(25.0);
    f.polar.range_edges.clear();
    for i in 0..=n {
        let e = inner + (outer - inner) * i as f32 / n as f32;
        f.polar
            .range_edges
            .push(e)
            .map_err(|_| anyhow::anyhow!("{n} range bins: more than the core's maximum"))?;
    }
    f.validate().with_context(|| format!("{n} range bins"))?;
    Ok(f)
}

/// `base` with `n` heading bins (slices of 2π / n).
fn with_heading_bins(base: &FitamConfig, n: usize) -> Result<FitamConfig> {
    let mut f = base.clone();
    f.polar.slice_width = std::f32::consts::TAU / n as f32;
    f.validate().with_context(|| format!("{n} heading bins"))?;
    Ok(f)
}

/// `base` with the reference's `n`-class table.
fn with_classes(base: &FitamConfig, n: usize) -> Result<FitamConfig> {
    let (edges, speeds) =
        class_table(n).with_context(|| format!("{n} cost classes: the tables have 2 to 6"))?;
    let mut f = base.clone();
    f.classes.speed_edges.clear();
    f.classes.speeds.clear();
    for &e in edges {
        let _ = f.classes.speed_edges.push(e);
    }
    for &s in speeds {
        let _ = f.classes.speeds.push(s);
    }
    f.validate().with_context(|| format!("{n} cost classes"))?;
    Ok(f)
}

/// One model a family trains: its far-field configuration, and its drive's length when it is
/// shorter than the whole drive.
struct ModelSpec {
    /// Folder name under `rows/`.
    name: String,
    fitam: FitamConfig,
    drive_s: Option<f64>,
}

/// One row of a family: its label, the model it uses and the range it keeps.
struct RowSpec {
    family: Family,
    label: String,
    model: usize,
    max_distance_m: Option<f32>,
}

impl AblateConfig {
    /// Checks the configuration whole, naming the bad row.
    pub fn validate(&self) -> Result<()> {
        self.demo.validate().context("demo")?;
        if self.families.is_empty() {
            anyhow::bail!("families is empty: nothing to ablate");
        }
        let mut seen = Vec::new();
        for f in &self.families {
            if seen.contains(f) {
                anyhow::bail!("families lists {} twice", f.id());
            }
            seen.push(*f);
            let empty = match f {
                Family::CollectionTime => self.collection_s.is_empty(),
                Family::MaxDistance => self.max_distance_m.is_empty(),
                Family::RangeBins => self.range_bins.is_empty(),
                Family::HeadingBins => self.heading_bins.is_empty(),
                Family::RangeHeading => self.range_heading.is_empty(),
                Family::Classes => self.classes.is_empty(),
            };
            if empty {
                anyhow::bail!("{} ({}) has no rows", f.id(), f.title());
            }
        }
        // Only the rows of the families run are checked (the others are never read).
        let runs = |f: Family| self.families.contains(&f);
        let full = self.demo.explore.duration_s;
        for &t in self
            .collection_s
            .iter()
            .filter(|_| runs(Family::CollectionTime))
        {
            if !(t.is_finite() && t > 0.0 && t <= full) {
                anyhow::bail!(
                    "collection_s has {t}: expected a drive time in (0, {full}] s (demo.explore.duration_s)"
                );
            }
        }
        let inner = self
            .demo
            .eval
            .trial
            .fitam
            .polar
            .range_edges
            .first()
            .copied()
            .unwrap_or(0.0);
        let on_edge = |d: f32| {
            let bins = (d - inner) / LONG_RANGE_BIN_M;
            d > inner && (bins - bins.round()).abs() < 1e-4
        };
        if runs(Family::MaxDistance) && !on_edge(self.long_range_m) {
            anyhow::bail!(
                "long_range_m is {}: expected {inner} m plus a whole number of 25 m bins",
                self.long_range_m
            );
        }
        for &d in self
            .max_distance_m
            .iter()
            .filter(|_| runs(Family::MaxDistance))
        {
            if !(on_edge(d) && d <= self.long_range_m) {
                anyhow::bail!(
                    "max_distance_m has {d}: expected a bin edge of II-2's model ({inner} m plus a multiple of 25 m, at most long_range_m = {})",
                    self.long_range_m
                );
            }
        }
        let (_, rows) = self.plan()?;
        for (i, r) in rows.iter().enumerate() {
            if rows[..i]
                .iter()
                .any(|q| q.family == r.family && q.label == r.label)
            {
                anyhow::bail!("{} lists the row {} twice", r.family.id(), r.label);
            }
        }
        Ok(())
    }

    /// The models to train and the rows, family by family.
    fn plan(&self) -> Result<(Vec<ModelSpec>, Vec<RowSpec>)> {
        let base = &self.demo.eval.trial.fitam;
        let outer = base.polar.max_range();
        let (mut models, mut rows) = (Vec::new(), Vec::new());
        // A row with a model of its own.
        let own = |models: &mut Vec<ModelSpec>,
                   rows: &mut Vec<RowSpec>,
                   family: Family,
                   label: String,
                   fitam: FitamConfig,
                   drive_s: Option<f64>| {
            models.push(ModelSpec {
                name: format!("{}-{}", family.id(), label.replace(' ', "")),
                fitam,
                drive_s,
            });
            rows.push(RowSpec {
                family,
                label,
                model: models.len() - 1,
                max_distance_m: None,
            });
        };
        for &family in &self.families {
            let (m, r) = (&mut models, &mut rows);
            match family {
                Family::CollectionTime => {
                    for &t in &self.collection_s {
                        let drive = (t < self.demo.explore.duration_s).then_some(t);
                        let label = if t % 60.0 == 0.0 {
                            format!("{:.0} min", t / 60.0)
                        } else {
                            format!("{t} s")
                        };
                        own(m, r, family, label, base.clone(), drive);
                    }
                }
                Family::MaxDistance => {
                    let inner = base.polar.range_edges.first().copied().unwrap_or(0.0);
                    let bins = ((self.long_range_m - inner) / LONG_RANGE_BIN_M).round() as usize;
                    m.push(ModelSpec {
                        name: format!("{}-{bins}x25m", family.id()),
                        fitam: with_range_bins(base, bins, self.long_range_m)?,
                        drive_s: None,
                    });
                    for &d in &self.max_distance_m {
                        r.push(RowSpec {
                            family,
                            label: format!("{d:.0} m"),
                            model: m.len() - 1,
                            max_distance_m: Some(d),
                        });
                    }
                }
                Family::RangeBins => {
                    for &n in &self.range_bins {
                        own(
                            m,
                            r,
                            family,
                            format!("{n}"),
                            with_range_bins(base, n, outer)?,
                            None,
                        );
                    }
                }
                Family::HeadingBins => {
                    for &n in &self.heading_bins {
                        own(
                            m,
                            r,
                            family,
                            format!("{n}"),
                            with_heading_bins(base, n)?,
                            None,
                        );
                    }
                }
                Family::RangeHeading => {
                    for &[rb, hb] in &self.range_heading {
                        let f = with_heading_bins(&with_range_bins(base, rb, outer)?, hb)?;
                        own(m, r, family, format!("{rb}r{hb}h"), f, None);
                    }
                }
                Family::Classes => {
                    for &n in &self.classes {
                        own(m, r, family, format!("{n}"), with_classes(base, n)?, None);
                    }
                }
            }
        }
        Ok((models, rows))
    }
}

/// Per range bin of `fitam`, whether it lies within `max_m` (its outer edge at most `max_m`).
fn kept_bins(fitam: &FitamConfig, max_m: f32) -> Vec<bool> {
    fitam.polar.range_edges[1..]
        .iter()
        .map(|&outer| outer <= max_m + 1e-3)
        .collect()
}

/// A predictor whose bins beyond `max_m` say nothing (II-2: the reference's `num_active_bins`).
struct RangeCut {
    inner: FitamFarField,
    name: String,
    /// Per range bin, whether it lies within the max distance.
    keep: Vec<bool>,
}

impl RangeCut {
    fn new(inner: FitamFarField, fitam: &FitamConfig, max_m: f32, name: String) -> Self {
        let keep = kept_bins(fitam, max_m);
        Self { inner, name, keep }
    }
}

impl FarFieldPredictor for RangeCut {
    fn name(&self) -> &str {
        &self.name
    }

    fn needs_scene(&self) -> bool {
        self.inner.needs_scene()
    }

    fn frame(&self) -> Option<&PredictorFrame> {
        self.inner.frame()
    }

    fn predict(
        &self,
        ctx: &FrameContext<'_>,
        out: &mut Vec<Option<Measurement>>,
    ) -> Result<(), PredictError> {
        self.inner.predict(ctx, out)?;
        let b = self.keep.len();
        for (i, m) in out.iter_mut().enumerate() {
            if !self.keep[i % b] {
                *m = None;
            }
        }
        Ok(())
    }
}

/// What `fitam ablate` produced.
pub struct AblateResult {
    /// Every trial (No FF, every row, GT FF, Perfect Vision), in the evaluation's order.
    pub records: Vec<TrialRecord>,
    /// The summaries of those trials, per policy.
    pub summaries: Vec<MethodSummary>,
    /// Table II, Markdown: a table per family, then this project beside the paper.
    pub table: String,
    /// Each model trained by this run, with its time (drive, labels, training), seconds.
    pub train_seconds: Vec<(String, f64)>,
    /// The models found under `out/rows/` from an earlier run or array task of the same rows,
    /// and used as they were.
    pub reused: Vec<String>,
}

/// The paper's Table II (1,840 trials per row): per family, `(row label, % trials improved,
/// avg % diff)`.
fn paper_row(family: Family, label: &str) -> Option<(f64, f64)> {
    let table: &[(&str, f64, f64)] = match family {
        Family::CollectionTime => &[
            ("10 min", 80.8, 7.4),
            ("30 min", 82.7, 9.0),
            ("60 min", 88.0, 15.3),
            ("120 min", 91.6, 18.2),
            ("360 min", 92.3, 18.9),
        ],
        Family::MaxDistance => &[
            ("100 m", 92.3, 18.7),
            ("150 m", 94.1, 22.8),
            ("200 m", 94.5, 24.6),
            ("250 m", 94.2, 25.2),
            ("300 m", 94.0, 25.4),
        ],
        Family::RangeBins => &[
            ("1", 87.3, 15.5),
            ("2", 91.6, 18.5),
            ("4", 92.7, 19.3),
            ("8", 93.6, 20.1),
            ("10", 93.9, 20.2),
        ],
        Family::HeadingBins => &[
            ("4", 80.4, 9.5),
            ("8", 87.1, 14.1),
            ("16", 92.1, 18.6),
            ("32", 92.2, 19.0),
            ("64", 92.5, 18.5),
        ],
        Family::RangeHeading => &[
            ("1r4h", 79.9, 6.7),
            ("2r8h", 86.1, 13.1),
            ("4r16h", 91.7, 18.9),
            ("8r32h", 93.4, 20.3),
            ("10r64h", 93.9, 19.9),
        ],
        Family::Classes => &[
            ("2", 45.1, -1.1),
            ("3", 92.2, 19.3),
            ("4", 89.6, 14.8),
            ("5", 89.5, 15.0),
            ("6", 90.4, 18.0),
        ],
    };
    table
        .iter()
        .find(|(l, _, _)| *l == label)
        .map(|&(_, imp, diff)| (imp, diff))
}

/// Runs the ablations, writing into `out` when given: `ablate-config.json`, `table-ii.md`,
/// the evaluation's reports under `eval/`, and each row's model under `rows/<name>/model`.
pub fn run(cfg: &AblateConfig, out: Option<&Path>, progress: bool) -> Result<AblateResult> {
    cfg.validate().context("invalid ablation configuration")?;
    let (models, rows) = cfg.plan()?;
    let demo = &cfg.demo;
    let panorama = PanoramaConfig::default();
    if let Some(out) = out {
        std::fs::create_dir_all(out)
            .with_context(|| format!("cannot create output folder {}", out.display()))?;
        std::fs::write(
            out.join("ablate-config.json"),
            serde_json::to_string_pretty(cfg)?,
        )?;
    }

    let mut drives = Drives::new(demo, panorama, progress);
    let mut trained = Vec::with_capacity(models.len());
    let (mut train_seconds, mut reused) = (Vec::new(), Vec::new());
    for (i, m) in models.iter().enumerate() {
        if progress {
            log::info!("model {} of {}: {}", i + 1, models.len(), m.name);
        }
        let (model, seconds) = obtain(cfg, m, &mut drives, out)?;
        match seconds {
            Some(s) => train_seconds.push((m.name.clone(), s)),
            None => reused.push(m.name.clone()),
        }
        trained.push(Arc::new(model));
    }
    drop(drives);

    let mut policies = vec![Policy::NoFarField];
    for r in &rows {
        let m = &models[r.model];
        let name = format!("{} {}", r.family.id(), r.label);
        let p = FitamFarField::new(trained[r.model].clone(), panorama, &m.fitam)?;
        let p: Arc<dyn FarFieldPredictor> = match r.max_distance_m {
            None => Arc::new(p.named(name)),
            Some(d) => Arc::new(RangeCut::new(p, &m.fitam, d, name)),
        };
        policies.push(Policy::FarField(p));
    }
    policies.extend([
        Policy::FarField(Arc::new(GroundTruthFarField)),
        Policy::PerfectVision,
    ]);
    let worlds = eval::prepare_worlds(&demo.eval)?;
    let total = worlds.iter().map(|w| w.queries.len()).sum::<usize>() * policies.len();
    let pb = crate::bar(if progress { total as u64 } else { 0 }, "trials");
    let (records, outcomes) = eval::run_trials(&demo.eval, &worlds, &policies, &|| pb.inc(1))?;
    pb.finish_and_clear();
    let summaries = eval::summarize(&records, BASELINE);
    let table = table_ii(cfg, &rows, &summaries);
    if let Some(out) = out {
        let dir = out.join("eval");
        std::fs::create_dir_all(&dir)?;
        eval::write_results(&dir, &records, &summaries)?;
        eval::write_plots(&dir, &worlds, &records, &outcomes, &policies)?;
        std::fs::write(out.join("table-ii.md"), &table)?;
    }
    Ok(AblateResult {
        records,
        summaries,
        table,
        train_seconds,
        reused,
    })
}

/// How many models `cfg` trains (the size of a SLURM array of [`train_model`] tasks).
pub fn model_count(cfg: &AblateConfig) -> Result<usize> {
    cfg.validate().context("invalid ablation configuration")?;
    Ok(cfg.plan()?.0.len())
}

/// Trains model `index` of `cfg` into `out/rows/` (one task of a SLURM array), or finds it
/// there already; a later [`run`] with the same `out` uses it. Returns its folder name and
/// its training time (None: it was there).
pub fn train_model(
    cfg: &AblateConfig,
    index: usize,
    out: &Path,
    progress: bool,
) -> Result<(String, Option<f64>)> {
    cfg.validate().context("invalid ablation configuration")?;
    let (models, _) = cfg.plan()?;
    let m = models.get(index).with_context(|| {
        format!(
            "model {index}: this configuration trains {} models (0 to {})",
            models.len(),
            models.len().saturating_sub(1)
        )
    })?;
    let mut drives = Drives::new(&cfg.demo, PanoramaConfig::default(), progress);
    let (_, seconds) = obtain(cfg, m, &mut drives, Some(out))?;
    Ok((m.name.clone(), seconds))
}

/// The training world and the drives made in it so far, made when a model first needs them
/// (a run whose models are all found explores nothing).
struct Drives<'a> {
    cfg: &'a DemoConfig,
    panorama: PanoramaConfig,
    progress: bool,
    scene: Option<(fitam_sim::world::World, Scene, Renderer)>,
    /// By drive time (`None`: the whole budget).
    logs: Vec<(Option<u64>, DriveLog)>,
}

impl<'a> Drives<'a> {
    /// Nothing made yet.
    fn new(cfg: &'a DemoConfig, panorama: PanoramaConfig, progress: bool) -> Self {
        Self {
            cfg,
            panorama,
            progress,
            scene: None,
            logs: Vec::new(),
        }
    }

    /// The drive of `seconds` (None: the whole budget); a shorter one is the same seeded drive
    /// stopped earlier.
    fn log(&mut self, seconds: Option<f64>) -> Result<&DriveLog> {
        let key = seconds.map(f64::to_bits);
        if let Some(i) = self.logs.iter().position(|(k, _)| *k == key) {
            return Ok(&self.logs[i].1);
        }
        if self.scene.is_none() {
            let world = generate(&self.cfg.train_world).context("training world")?;
            let scene = Scene::new(&world)?;
            self.scene = Some((world, scene, Renderer::new(self.panorama)?));
        }
        let (world, scene, renderer) = self.scene.as_ref().expect("made above");
        let mut ex = self.cfg.explore.clone();
        if let Some(s) = seconds {
            ex.duration_s = s;
        }
        if self.progress {
            log::info!(
                "exploring the training world for {:.0} s of drive time…",
                ex.duration_s
            );
        }
        let exploration = explore(world, scene, renderer, &self.cfg.eval.trial.fitam, &ex)?;
        let log = drive_log(world, exploration, renderer.config().camera);
        self.logs.push((key, log));
        Ok(&self.logs.last().expect("pushed").1)
    }
}

/// What a row's model depends on, written beside it as `row.json`: a model is reused only
/// where this matches whole.
#[derive(Serialize)]
struct RowKey<'a> {
    fitam: &'a FitamConfig,
    drive_s: f64,
    train_world: &'a fitam_sim::worldgen::WorldConfig,
    explore: &'a fitam_sim::explore::ExploreConfig,
    dataset: &'a fitam_learn::DatasetConfig,
    train: &'a fitam_runtime::TrainConfig,
    panorama_width: u32,
}

/// Model `m`: the one under `out/rows/<name>/` when its `row.json` matches, else trained (and
/// saved there, `row.json` last, so an interrupted task leaves nothing that looks finished).
/// The time is None for a model found.
fn obtain(
    cfg: &AblateConfig,
    m: &ModelSpec,
    drives: &mut Drives<'_>,
    out: Option<&Path>,
) -> Result<(FarFieldModel, Option<f64>)> {
    let demo = &cfg.demo;
    let panorama = drives.panorama;
    let key = serde_json::to_value(RowKey {
        fitam: &m.fitam,
        drive_s: m.drive_s.unwrap_or(demo.explore.duration_s),
        train_world: &demo.train_world,
        explore: &demo.explore,
        dataset: &demo.dataset,
        train: &demo.train,
        panorama_width: panorama.camera.width,
    })?;
    let dir = out.map(|o| o.join("rows").join(&m.name));
    if let Some(dir) = &dir {
        let stored = std::fs::read(dir.join("row.json"))
            .ok()
            .and_then(|b| serde_json::from_slice::<serde_json::Value>(&b).ok());
        if stored.as_ref() == Some(&key) {
            let model = FarFieldModel::load(dir.join("model"))
                .with_context(|| format!("{}: its row.json matches but its model", m.name))?;
            return Ok((model, None));
        }
    }
    let t = Instant::now();
    let log = drives.log(m.drive_s)?;
    let dataset = Dataset::build(log, &m.fitam, &demo.dataset)
        .with_context(|| format!("{}: dataset", m.name))?;
    let (spec, weights, report) = fitam_learn::train(&dataset, log, &demo.train, false)
        .with_context(|| format!("{}: training", m.name))?;
    let mut card = ModelCard::new(spec, &m.fitam, panorama.camera.width);
    card.training = Some(report);
    card.intrinsics = log.camera;
    let model = FarFieldModel::new(card, weights)?;
    let seconds = t.elapsed().as_secs_f64();
    if let Some(dir) = &dir {
        model.save(dir.join("model"))?;
        std::fs::write(dir.join("row.json"), serde_json::to_vec_pretty(&key)?)?;
    }
    Ok((model, Some(seconds)))
}

/// Table II: per family, the evaluation's table of its rows beside No FF, GT FF and Perfect
/// Vision (the same trials for every family), then its rows beside the paper's.
fn table_ii(cfg: &AblateConfig, rows: &[RowSpec], summaries: &[MethodSummary]) -> String {
    let e = &cfg.demo.eval;
    let mut s = format!(
        "Table II on {} {} worlds (seeds {}…{}) × {} queries; every row on the same trials.\n",
        e.worlds,
        e.split.name(),
        e.world_seed(0),
        e.world_seed(e.worlds.saturating_sub(1)),
        e.queries.count,
    );
    let pick = |name: &str| summaries.iter().find(|m| m.method == name).cloned();
    for &family in &cfg.families {
        let mine: Vec<&RowSpec> = rows.iter().filter(|r| r.family == family).collect();
        let mut subset: Vec<MethodSummary> = Vec::new();
        subset.extend(pick(BASELINE));
        for r in &mine {
            subset.extend(pick(&format!("{} {}", family.id(), r.label)));
        }
        subset.extend(pick("GT FF"));
        subset.extend(pick("Perfect Vision"));
        s.push_str(&format!("\n### {} {}\n\n", family.id(), family.title()));
        s.push_str(&eval::markdown_table(&subset, BASELINE));
        s.push_str(
            "\n| row | % Trials Imp: here / paper | Avg. % Diff: here / paper |\n|---|---:|---:|\n",
        );
        for r in &mine {
            let Some(m) = pick(&format!("{} {}", family.id(), r.label)) else {
                continue;
            };
            let (imp, diff) = (m.improved_pct.pct, m.avg_diff_pct.mean);
            let paper = paper_row(family, &r.label);
            let fmt = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.1}"));
            s.push_str(&format!(
                "| {} | {} / {} | {} / {} |\n",
                r.label,
                fmt(Some(imp)),
                fmt(paper.map(|p| p.0)),
                fmt(Some(diff)),
                fmt(paper.map(|p| p.1)),
            ));
        }
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rows_follow_the_reference_configs() {
        let cfg = AblateConfig::default();
        cfg.validate().unwrap();
        let (models, rows) = cfg.plan().unwrap();
        // II-2 trains one model for its five rows.
        assert_eq!(rows.len(), 3 + 5 + 5 + 5 + 5 + 5);
        assert_eq!(models.len(), 3 + 1 + 5 + 5 + 5 + 5);
        let model_of = |family: Family, label: &str| {
            let r = rows
                .iter()
                .find(|r| r.family == family && r.label == label)
                .unwrap();
            &models[r.model]
        };
        let edges = |f: &FitamConfig| f.polar.range_edges.to_vec();
        assert_eq!(
            edges(&model_of(Family::RangeBins, "4").fitam),
            vec![25.0, 43.75, 62.5, 81.25, 100.0]
        );
        assert_eq!(
            edges(&model_of(Family::RangeBins, "1").fitam),
            vec![25.0, 100.0]
        );
        let long = &model_of(Family::MaxDistance, "150 m").fitam;
        assert_eq!(long.polar.range_edges.len(), 12);
        assert_eq!(long.polar.max_range(), 300.0);
        assert_eq!(
            model_of(Family::HeadingBins, "64")
                .fitam
                .polar
                .slice_count(),
            64
        );
        let joint = &model_of(Family::RangeHeading, "2r8h").fitam;
        assert_eq!(
            (joint.polar.range_edges.len(), joint.polar.slice_count()),
            (3, 8)
        );
        let c = &model_of(Family::Classes, "5").fitam.classes;
        assert_eq!(c.speed_edges.to_vec(), vec![0.0, 0.3, 1.1, 2.5, 3.5, 5.0]);
        assert_eq!(c.speeds.len(), 5);
        assert_eq!(
            model_of(Family::CollectionTime, "10 min").drive_s,
            Some(600.0)
        );
        assert!(model_of(Family::CollectionTime, "60 min").drive_s.is_none());
    }

    #[test]
    fn bad_rows_are_named() {
        let bad = |f: &dyn Fn(&mut AblateConfig)| {
            let mut c = AblateConfig::default();
            f(&mut c);
            format!("{:#}", c.validate().unwrap_err())
        };
        assert!(bad(&|c| c.classes = vec![7]).contains("7 cost classes"));
        assert!(bad(&|c| c.max_distance_m = vec![110.0]).contains("max_distance_m has 110"));
        assert!(bad(&|c| c.max_distance_m = vec![325.0]).contains("max_distance_m has 325"));
        assert!(bad(&|c| c.long_range_m = 310.0).contains("long_range_m is 310"));
        assert!(bad(&|c| c.collection_s = vec![1e9]).contains("collection_s has"));
        assert!(bad(&|c| c.range_bins = vec![17]).contains("17 range bins"));
        assert!(bad(&|c| c.families = vec![Family::Classes, Family::Classes]).contains("twice"));
        assert!(bad(&|c| c.heading_bins.clear()).contains("II-4"));
        assert!(bad(&|c| c.range_bins = vec![2, 2]).contains("II-3 lists the row 2 twice"));
        // The rows of a family not run are not read.
        let c = AblateConfig {
            families: vec![Family::Classes],
            collection_s: vec![1e9],
            max_distance_m: vec![110.0],
            ..AblateConfig::default()
        };
        c.validate().unwrap();
    }

    #[test]
    fn range_cut_keeps_the_bins_within_the_max_distance() {
        let long = with_range_bins(&FitamConfig::default(), 11, 300.0).unwrap();
        // Outer edges 50, 75, …, 300: a 150 m row keeps the first five bins.
        let keep = kept_bins(&long, 150.0);
        assert_eq!(keep.len(), 11);
        assert_eq!(keep.iter().position(|&k| !k), Some(5));
        assert!(keep[..5].iter().all(|&k| k) && keep[5..].iter().all(|&k| !k));
        assert!(kept_bins(&long, 300.0).iter().all(|&k| k));
    }
}
