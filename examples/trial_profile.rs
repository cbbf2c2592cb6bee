//! Where a paper-scale trial's time goes: world generation, query sampling (ground truth),
//! the scene, and per policy every stage of the sense–plan–act loop, in core-seconds (the
//! CPU time of the thread that does the work, so a loaded machine does not inflate it).
//!
//! ```text
//! cargo run --release --example trial_profile -- --queries 2 [--model out/demo/model] [--json p.json]
//! ```
//!
//! The configuration is `fitam eval --paper-scale` (5 km worlds, queries ≥ 1 km apart) with
//! `--worlds` and `--queries` as given; trials run one after the other on the main thread, with
//! the same worlds, queries and seeds as `fitam eval` (so `--records` writes the lines of its
//! `trials.jsonl`, in its order).

use std::io::Write;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use anyhow::{Context, Result};
use clap::Parser;
use fitam::experiment::predictors::FitamFarField;
use fitam_core::Measurement;
use fitam_runtime::FarFieldModel;
use fitam_sim::eval::{
    self, EvalConfig, FarFieldPredictor, FrameContext, GroundTruthFarField, Policy, PredictError,
    PredictorFrame, StageTimes, TrialRecord, TrialRunner,
};
use fitam_sim::render::{PanoramaConfig, Scene};

/// Profiles paper-scale trials (see the module documentation).
#[derive(Parser)]
struct Args {
    /// Worlds (5 km each).
    #[arg(long, default_value_t = 1)]
    worlds: usize,
    /// Queries per world.
    #[arg(long, default_value_t = 2)]
    queries: usize,
    /// Also profile FITAM with this trained model folder.
    #[arg(long)]
    model: Option<PathBuf>,
    /// Writes the breakdown as JSON here.
    #[arg(long)]
    json: Option<PathBuf>,
    /// Writes the trial records here, one JSON line each (`fitam eval`'s `trials.jsonl`).
    #[arg(long)]
    records: Option<PathBuf>,
    /// Which worlds: `test` (what is reported) or `validation` (what is tuned on).
    #[arg(long, default_value = "test")]
    split: String,
}

/// CPU time consumed by the calling thread.
fn thread_cpu() -> Duration {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; the clock id is a constant the kernel knows.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    assert_eq!(rc, 0, "clock_gettime(CLOCK_THREAD_CPUTIME_ID)");
    Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

/// CPU time consumed by the whole process (every thread), user + system.
fn process_cpu() -> Duration {
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: `ru` is a valid, writable rusage.
    let rc = unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) };
    assert_eq!(rc, 0, "getrusage");
    let tv = |t: libc::timeval| Duration::new(t.tv_sec as u64, t.tv_usec as u32 * 1000);
    tv(ru.ru_utime) + tv(ru.ru_stime)
}

/// A far-field predictor that also accounts the thread CPU time of its `predict` calls (the
/// rendering and inference, or the ground truth's labels), so that the frame stage splits
/// into prediction and fusion.
struct Timed {
    inner: Arc<dyn FarFieldPredictor>,
    spent: Mutex<Duration>,
}

impl FarFieldPredictor for Timed {
    fn name(&self) -> &str {
        self.inner.name()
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
        let t0 = thread_cpu();
        let r = self.inner.predict(ctx, out);
        *self.spent.lock().expect("not poisoned") += thread_cpu() - t0;
        r
    }
}

fn secs(d: Duration) -> f64 {
    d.as_secs_f64()
}

fn main() -> Result<()> {
    let args = Args::parse();
    let mut cfg = EvalConfig::paper_scale();
    cfg.worlds = args.worlds;
    cfg.queries.count = args.queries;
    cfg.threads = 1;
    cfg.split = match args.split.as_str() {
        "test" => eval::Split::Test,
        "validation" => eval::Split::Validation,
        other => anyhow::bail!("--split {other}: expected test or validation"),
    };
    cfg.validate()?;

    // World generation alone (world 0's generator settings), then the whole preparation.
    let c0 = process_cpu();
    let wc = fitam_sim::worldgen::WorldConfig {
        seed: cfg.world_seed(0),
        ..cfg.world.clone()
    };
    drop(fitam_sim::worldgen::generate(&wc)?);
    let generate = process_cpu() - c0;
    let c0 = process_cpu();
    let worlds = eval::prepare_worlds(&cfg)?;
    let prepare = process_cpu() - c0;

    let mut policies: Vec<(Policy, Option<Arc<Timed>>)> = vec![(Policy::NoFarField, None)];
    let timed = |p: Arc<dyn FarFieldPredictor>| {
        let t = Arc::new(Timed {
            inner: p,
            spent: Mutex::new(Duration::ZERO),
        });
        (Policy::FarField(t.clone()), Some(t))
    };
    if let Some(dir) = &args.model {
        let m = FarFieldModel::load(dir)
            .with_context(|| format!("cannot load the model in {}", dir.display()))?;
        policies.push(timed(Arc::new(FitamFarField::new(
            Arc::new(m),
            PanoramaConfig::default(),
            &cfg.trial.fitam,
        )?)));
    }
    policies.push(timed(Arc::new(GroundTruthFarField)));
    policies.push((Policy::PerfectVision, None));

    let c0 = process_cpu();
    let scenes: Vec<Option<Scene>> = if policies.iter().any(|(p, _)| p.needs_scene()) {
        worlds
            .iter()
            .map(|tw| Scene::new(&tw.world).map(Some))
            .collect::<Result<_, _>>()?
    } else {
        worlds.iter().map(|_| None).collect()
    };
    let scene = process_cpu() - c0;

    // As `fitam eval` runs them: a query's trials share the planner's prior plan.
    let runner = TrialRunner::new(cfg.trial.clone())?.with_prior_plans(1);
    let mut per_policy = vec![StageTimes::default(); policies.len()];
    let mut records = Vec::new();
    let c0 = process_cpu();
    for (w, tw) in worlds.iter().enumerate() {
        for (q, pq) in tw.queries.iter().enumerate() {
            for (p, (policy, _)) in policies.iter().enumerate() {
                let mut t = StageTimes::default();
                let out = runner.run_profiled(
                    &tw.world,
                    scenes[w].as_ref(),
                    pq.query,
                    policy,
                    eval::trial_seed(&cfg, w, q),
                    &thread_cpu,
                    &mut t,
                );
                eprintln!(
                    "world {w} query {q} {:<15} {:7.2} s  iterations {:4}  reached {}  cost {:.3} s  first plan {:.2} s ({} exp.)  replans {:.2} s ({} exp.)",
                    policy.name(),
                    secs(t.total()),
                    out.iterations,
                    out.reached_goal,
                    out.cost_s,
                    secs(t.first_plan),
                    t.first_plan_expansions,
                    secs(t.replan),
                    t.replan_expansions,
                );
                per_policy[p].add(&t);
                let (s, g) = (pq.query.start, pq.query.goal);
                records.push(TrialRecord {
                    world: w,
                    query: q,
                    policy: policy.name(),
                    start: (s.x, s.y),
                    goal: (g.x, g.y),
                    straight_line_m: (((s.x - g.x).pow(2) + (s.y - g.y).pow(2)) as f64).sqrt()
                        * tw.world.resolution as f64,
                    optimal_cost_s: pq.optimal_cost_s,
                    reached_goal: out.reached_goal,
                    cost_s: out.cost_s,
                    distance_m: out.distance_m,
                    iterations: out.iterations,
                    failure: out.failure.clone(),
                });
            }
        }
    }
    let trials_cpu = process_cpu() - c0;
    let queries: usize = worlds.iter().map(|w| w.queries.len()).sum();
    let trials = records.len();

    println!(
        "CPU: {}",
        std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(
                |s| s.lines().find(|l| l.starts_with("model name")).map(|l| l
                    .split(':')
                    .nth(1)
                    .unwrap_or("")
                    .trim()
                    .to_string())
            )
            .unwrap_or_else(|| "unknown".into())
    );
    println!(
        "{} world(s), {queries} queries, {trials} trials, {} policies",
        worlds.len(),
        policies.len()
    );
    let shared = prepare + scene;
    let total = shared + trials_cpu;
    println!("\nshared per world (core-seconds):");
    println!("  world generation       {:8.2}", secs(generate));
    println!(
        "  query sampling + truth {:8.2}  ({} queries)",
        secs(prepare.saturating_sub(generate)),
        queries
    );
    println!("  scene                  {:8.2}", secs(scene));
    println!(
        "  (a query's trials share the planner's prior plan: its first trial makes it, in its \"prior plan\" stage, the others copy it)"
    );
    println!("\nper trial, mean over queries (core-seconds):");
    let mut json = serde_json::Map::new();
    for (p, (policy, timed)) in policies.iter().enumerate() {
        let t = &per_policy[p];
        let n = queries as f64;
        let total_p = secs(t.total());
        println!(
            "  {:<15} total {:8.2}   updated cells {:.0}, expansions first {:.0} later {:.0}",
            policy.name(),
            total_p / n,
            t.cells_updated as f64 / n,
            t.first_plan_expansions as f64 / n,
            t.replan_expansions as f64 / n
        );
        let mut stages = serde_json::Map::new();
        for (name, d) in t.stages() {
            let share = if total_p > 0.0 {
                100.0 * secs(d) / total_p
            } else {
                0.0
            };
            println!("      {name:<14} {:8.3} s  {share:5.1} %", secs(d) / n);
            stages.insert(name.into(), (secs(d) / n).into());
        }
        if let Some(tp) = timed {
            let predict = *tp.spent.lock().expect("not poisoned");
            println!(
                "        of the frame: predict {:.3} s, fusion {:.3} s",
                secs(predict) / n,
                secs(t.frame.saturating_sub(predict)) / n
            );
            stages.insert("frame: predict".into(), (secs(predict) / n).into());
            *tp.spent.lock().expect("not poisoned") = Duration::ZERO;
        }
        json.insert(policy.name(), stages.into());
    }
    println!(
        "\ntrials: {:.2} core-s ({:.2} per trial); with the shared work {:.2} core-s, {:.2} per trial; {:.2} trials per core-minute",
        secs(trials_cpu),
        secs(trials_cpu) / trials as f64,
        secs(total),
        secs(total) / trials as f64,
        trials as f64 * 60.0 / secs(total)
    );
    json.insert("world_generation_s".into(), secs(generate).into());
    json.insert(
        "query_sampling_s".into(),
        secs(prepare.saturating_sub(generate)).into(),
    );
    json.insert("scene_s".into(), secs(scene).into());
    json.insert("trials_core_s".into(), secs(trials_cpu).into());
    json.insert("total_core_s".into(), secs(total).into());
    json.insert("trials".into(), trials.into());
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&json)?)?;
    }
    if let Some(path) = &args.records {
        let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
        // `fitam eval`'s order: world, query, policy.
        for r in &records {
            writeln!(f, "{}", serde_json::to_string(r)?)?;
        }
        f.flush()?;
    }
    Ok(())
}
