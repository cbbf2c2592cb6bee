//! `fitam eval` and `fitam eval-config`: the simulated evaluation and its reports.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use fitam::bar;
use fitam::experiment::predictors::FitamFarField;
use fitam_runtime::FarFieldModel;
use fitam_sim::eval::{self, BASELINE, EvalConfig, GroundTruthFarField, Policy};
use fitam_sim::render::PanoramaConfig;

use super::config::{SplitArg, read_json};

/// Runs the evaluation of `cfg` (FITAM too with `model`) and writes its reports to `out`.
fn run_eval(cfg: EvalConfig, model: Option<&Path>, out: &Path) -> Result<()> {
    if cfg.worlds == 0 || cfg.queries.count == 0 {
        bail!(
            "evaluation needs at least one world and one query (worlds = {}, queries = {})",
            cfg.worlds,
            cfg.queries.count
        );
    }
    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create output folder {}", out.display()))?;
    std::fs::write(out.join("config.json"), serde_json::to_string_pretty(&cfg)?)?;
    let t0 = Instant::now();
    log::info!(
        "generating {} worlds of {}×{} cells and {} queries each ({} threads)…",
        cfg.worlds,
        cfg.world.width,
        cfg.world.height,
        cfg.queries.count,
        cfg.threads
    );
    let worlds = eval::prepare_worlds(&cfg)?;
    log::info!(
        "{} worlds of the {} split (seeds {}…{})",
        cfg.worlds,
        cfg.split.name(),
        cfg.world_seed(0),
        cfg.world_seed(cfg.worlds - 1)
    );
    let mut policies = vec![Policy::NoFarField];
    if let Some(dir) = model {
        let m = FarFieldModel::load(dir)
            .with_context(|| format!("cannot load the model in {}", dir.display()))?;
        policies.push(Policy::FarField(Arc::new(FitamFarField::new(
            Arc::new(m),
            PanoramaConfig::default(),
            &cfg.trial.fitam,
        )?)));
    }
    policies.push(Policy::FarField(Arc::new(GroundTruthFarField)));
    policies.push(Policy::PerfectVision);
    let total = worlds.iter().map(|w| w.queries.len()).sum::<usize>() * policies.len();
    let pb = bar(total as u64, "trials");
    let t1 = Instant::now();
    let (records, outcomes) = eval::run_trials(&cfg, &worlds, &policies, &|| pb.inc(1))?;
    pb.finish();
    let trial_secs = t1.elapsed().as_secs_f64();
    let summaries = eval::summarize(&records, BASELINE);
    eval::write_results(out, &records, &summaries)?;
    eval::write_plots(out, &worlds, &records, &outcomes, &policies)?;
    println!(
        "{} worlds ({} split):\n{}",
        cfg.worlds,
        cfg.split.name(),
        eval::markdown_table(&summaries, BASELINE)
    );
    println!(
        "{} trials in {:.1} s ({:.1} trials/min on {} threads; {:.1} s total with world generation)",
        records.len(),
        trial_secs,
        records.len() as f64 / trial_secs * 60.0,
        cfg.threads,
        t0.elapsed().as_secs_f64()
    );
    println!(
        "results in {}: trials.jsonl, trials.csv, summary.json, table.md, scatter.png, paths.png",
        out.display()
    );
    Ok(())
}

#[derive(clap::Args)]
pub struct EvalArgs {
    /// Evaluation config (JSON); default: the embedded small evaluation.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Use the paper's scale instead: 5 km worlds, queries ≥ 1 km apart.
    #[arg(long, conflicts_with = "config")]
    pub paper_scale: bool,
    /// Override the number of worlds.
    #[arg(long)]
    pub worlds: Option<usize>,
    /// Override the number of queries per world.
    #[arg(long)]
    pub queries: Option<usize>,
    /// Override the worker thread count.
    #[arg(long)]
    pub threads: Option<usize>,
    /// Also evaluate FITAM with this trained model folder.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Override the split: `validation` worlds for tuning, `test` worlds for reporting.
    #[arg(long, value_enum)]
    pub split: Option<SplitArg>,
    /// Output folder.
    #[arg(long, default_value = "out/eval")]
    pub out: PathBuf,
}

/// `fitam eval`.
pub fn eval(args: EvalArgs) -> Result<()> {
    let EvalArgs {
        config,
        paper_scale,
        worlds,
        queries,
        threads,
        model,
        split,
        out,
    } = args;

    let mut cfg = match (&config, paper_scale) {
        (Some(path), _) => read_json(path, "evaluation config")?,
        (None, true) => EvalConfig::paper_scale(),
        (None, false) => EvalConfig::default(),
    };
    if let Some(w) = worlds {
        cfg.worlds = w;
    }
    if let Some(q) = queries {
        cfg.queries.count = q;
    }
    if let Some(t) = threads {
        cfg.threads = t;
    }
    if let Some(s) = split {
        cfg.split = s.into();
    }
    // Everything that needs no world is checked before the first is generated, naming the file.
    cfg.validate().with_context(|| match &config {
        Some(path) => format!("invalid evaluation config in {}", path.display()),
        None => "invalid evaluation settings".into(),
    })?;
    run_eval(cfg, model.as_deref(), &out)?;
    Ok(())
}

/// `fitam eval-config`.
pub fn eval_config() -> Result<()> {
    println!("{}", serde_json::to_string_pretty(&EvalConfig::default())?);
    Ok(())
}
