//! The paper's simulated evaluation (Section V): worlds, queries, trials of every policy in
//! parallel with a fixed thread count, paired metrics against No FF, and reports.

pub mod belief;
pub mod farfield;
pub mod metrics;
pub mod plot;
pub mod queries;
pub mod shard;
pub mod trial;

use std::io::Write;
use std::path::Path;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

pub use belief::{
    BeliefError, BeliefStep, BeliefView, FarFieldBelief, FarFieldMemory, KalmanBelief,
    MostRecentBelief,
};
pub use farfield::{
    FarFieldPredictor, FrameContext, GroundTruthFarField, MostRecentFarField, PredictError,
    PredictorFrame, TrueMap,
};
pub use metrics::{Estimate, MethodSummary, Proportion, markdown_table, summarize};
pub use plot::PlotError;
pub use queries::{PlannedQuery, QueryConfig, QueryConfigError, QueryError, sample_queries};
pub use shard::{JobSpace, MergedShards, RunIdentity, ShardError, ShardRun, ShardSpec};
pub use trial::{
    FrameShot, IterationView, Policy, Query, StageClock, StageTimes, TrialConfig, TrialFailure,
    TrialObserver, TrialOutcome, TrialRunner, TrialSetupError,
};

use crate::world::World;
use crate::worldgen::{WorldConfig, generate};

/// Name of the baseline policy in reports.
pub const BASELINE: &str = "No FF";

/// Which worlds an evaluation draws. Every tuning decision is made on validation worlds;
/// test worlds are only reported. Their seeds are disjoint (see [`EvalConfig::world_seed`]),
/// and a training world must be neither (the demo checks it).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Split {
    /// For tuning: world i has seed `seed + i` (the worlds the defaults were tuned on).
    Validation,
    /// For reporting: world i has seed `TEST_SEED_BASE + seed + i`.
    #[default]
    Test,
}

impl Split {
    /// Its name in reports.
    pub fn name(self) -> &'static str {
        match self {
            Split::Validation => "validation",
            Split::Test => "test",
        }
    }
}

/// Test-world seeds start here: 2⁴⁰ above the validation seeds, so the two never meet for
/// any seed and world count below 2⁴⁰.
pub const TEST_SEED_BASE: u64 = 1 << 40;

/// An evaluation: which worlds, which queries, how trials run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct EvalConfig {
    /// Seed of everything: world i of the split uses [`EvalConfig::world_seed`], its queries
    /// that seed + 1000.
    pub seed: u64,
    /// Validation worlds (tuning) or test worlds (reporting).
    pub split: Split,
    /// Number of test worlds.
    pub worlds: usize,
    /// Generator settings of the test worlds (their seeds are replaced as above).
    pub world: WorldConfig,
    /// Queries per world.
    pub queries: QueryConfig,
    /// The sense–plan–act loop.
    pub trial: TrialConfig,
    /// Worker threads (fixed, so that results and timings repeat).
    pub threads: usize,
}

impl Default for EvalConfig {
    /// The embedded default: small enough for a few minutes on 2 cores.
    fn default() -> Self {
        Self {
            seed: 7,
            split: Split::Test,
            worlds: 4,
            world: WorldConfig::square(600.0, 0),
            queries: QueryConfig {
                count: 10,
                min_distance_m: 300.0,
                edge_margin_m: 50.0,
                ..QueryConfig::default()
            },
            trial: TrialConfig::default(),
            threads: 2,
        }
    }
}

impl EvalConfig {
    /// Checks what needs no world: threads, the query settings and the trial's configuration.
    /// [`prepare_worlds`] and [`run_trials`] call it first.
    pub fn validate(&self) -> Result<(), EvalError> {
        if self.threads == 0 {
            return Err(EvalError::NoThreads);
        }
        self.queries.validate()?;
        self.world.validate().map_err(EvalError::WorldConfig)?;
        TrialRunner::new(self.trial.clone())?;
        Ok(())
    }

    /// The seed of world `i` of this evaluation's split.
    pub fn world_seed(&self, i: usize) -> u64 {
        let base = match self.split {
            Split::Validation => 0,
            Split::Test => TEST_SEED_BASE,
        };
        self.seed.wrapping_add(base).wrapping_add(i as u64)
    }

    /// The seed of world `i`'s queries.
    pub fn query_seed(&self, i: usize) -> u64 {
        self.world_seed(i).wrapping_add(1000)
    }

    /// Which split's world `seed` is, and its index, for either split of this evaluation's
    /// seed and world count (a training world must be neither).
    pub fn world_of_seed(&self, seed: u64) -> Option<(Split, usize)> {
        [Split::Validation, Split::Test]
            .into_iter()
            .find_map(|split| {
                let cfg = EvalConfig {
                    split,
                    ..self.clone()
                };
                let i = seed.wrapping_sub(cfg.world_seed(0));
                (i < self.worlds as u64).then_some((split, i as usize))
            })
    }

    /// The paper's scale: 5 km worlds, queries ≥ 1 km apart, 100 per world.
    pub fn paper_scale() -> Self {
        Self {
            worlds: 1,
            world: WorldConfig::square(5000.0, 0),
            queries: QueryConfig::default(),
            ..Self::default()
        }
    }
}

/// One trial's line in the results file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialRecord {
    /// World index.
    pub world: usize,
    /// Query index within the world.
    pub query: usize,
    /// Policy name.
    pub policy: String,
    /// Start cell (x, y).
    pub start: (i32, i32),
    /// Goal cell (x, y).
    pub goal: (i32, i32),
    /// Straight-line start–goal distance, metres.
    pub straight_line_m: f64,
    /// Optimal cost on the fully known map, seconds.
    pub optimal_cost_s: f64,
    /// Reached the goal.
    pub reached_goal: bool,
    /// True cost of the cells traversed, seconds.
    pub cost_s: f64,
    /// Distance driven, metres.
    pub distance_m: f64,
    /// Replanning iterations.
    pub iterations: u32,
    /// Failure reason, if any.
    pub failure: Option<TrialFailure>,
}

/// Why an evaluation could not run.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// A world could not be generated.
    #[error("world {index}")]
    World {
        /// World index.
        index: usize,
        /// Cause.
        source: crate::world::WorldError,
    },
    /// Queries could not be drawn.
    #[error("world {index}")]
    Queries {
        /// World index.
        index: usize,
        /// Cause.
        source: QueryError,
    },
    /// A world could not be prepared for rendering.
    #[error("world {index}: scene")]
    Scene {
        /// World index.
        index: usize,
        /// Cause.
        source: crate::render::SceneError,
    },
    /// The trial configuration is invalid.
    #[error(transparent)]
    Setup(#[from] trial::TrialSetupError),
    /// The query settings are invalid.
    #[error(transparent)]
    QueryConfig(#[from] queries::QueryConfigError),
    /// The test worlds' generator settings are invalid.
    #[error("world")]
    WorldConfig(#[source] crate::world::WorldError),
    /// `threads` is 0.
    #[error("threads = 0: the evaluation needs at least one worker thread")]
    NoThreads,
    /// The thread pool could not start.
    #[error("thread pool")]
    Threads(#[source] rayon::ThreadPoolBuildError),
    /// A job names a world that was not prepared, or a query or policy that does not exist.
    #[error("trial (world, query, policy) = {job:?} is not among the prepared worlds and policies")]
    Job {
        /// The job.
        job: Job,
    },
    /// Writing results failed.
    #[error("writing {path}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
}

/// A generated test world with its queries.
pub struct TestWorld {
    /// Its index among the evaluation's worlds (what seeds it).
    pub index: usize,
    /// The world.
    pub world: World,
    /// Its queries.
    pub queries: Vec<PlannedQuery>,
}

/// Generates the test worlds and their queries (in parallel, deterministically).
pub fn prepare_worlds(cfg: &EvalConfig) -> Result<Vec<TestWorld>, EvalError> {
    prepare_worlds_of(cfg, &(0..cfg.worlds).collect::<Vec<_>>())
}

/// World `i` of `cfg`'s split alone, without its queries (the world of a report's path
/// figure).
pub fn test_world(cfg: &EvalConfig, i: usize) -> Result<World, EvalError> {
    let wc = WorldConfig {
        seed: cfg.world_seed(i),
        ..cfg.world.clone()
    };
    generate(&wc).map_err(|source| EvalError::World { index: i, source })
}

/// [`prepare_worlds`] for the worlds `indices` only (a shard's), in that order; each is the
/// same world with the same queries as in the whole evaluation.
pub fn prepare_worlds_of(cfg: &EvalConfig, indices: &[usize]) -> Result<Vec<TestWorld>, EvalError> {
    cfg.validate()?;
    let min_cost = 1.0 / cfg.trial.fitam.robot_max_speed;
    let pool = pool(cfg.threads)?;
    pool.install(|| {
        indices
            .par_iter()
            .map(|&i| {
                let world = test_world(cfg, i)?;
                let queries = sample_queries(&world, &cfg.queries, min_cost, cfg.query_seed(i))
                    .map_err(|source| EvalError::Queries { index: i, source })?;
                Ok(TestWorld {
                    index: i,
                    world,
                    queries,
                })
            })
            .collect()
    })
}

/// The seed of world `w`'s query `q`: the same for every policy, so paired trials see the same
/// headings and frames (and so does a sim-in-the-loop drive of that trial).
pub fn trial_seed(cfg: &EvalConfig, w: usize, q: usize) -> u64 {
    cfg.seed ^ ((w as u64) << 40) ^ ((q as u64) << 20)
}

fn pool(threads: usize) -> Result<rayon::ThreadPool, EvalError> {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(EvalError::Threads)
}

/// One trial: (world, query, policy) indices. An evaluation numbers its trials in this
/// lexicographic order, the order of its reports ([`JobSpace`]).
pub type Job = (usize, usize, usize);

/// Runs every policy on every query of every world; `progress` is called after each trial.
/// Records come back in (world, query, policy) order whatever the thread count.
pub fn run_trials(
    cfg: &EvalConfig,
    worlds: &[TestWorld],
    policies: &[Policy],
    progress: &(dyn Fn() + Sync),
) -> Result<(Vec<TrialRecord>, Vec<TrialOutcome>), EvalError> {
    run_trials_observed(cfg, worlds, policies, progress, None)
}

/// [`run_trials`] with observers ([`run_jobs_observed`]).
pub fn run_trials_observed(
    cfg: &EvalConfig,
    worlds: &[TestWorld],
    policies: &[Policy],
    progress: &(dyn Fn() + Sync),
    observers: Option<&ObserverFactory<'_>>,
) -> Result<(Vec<TrialRecord>, Vec<TrialOutcome>), EvalError> {
    let jobs: Vec<Job> = worlds
        .iter()
        .flat_map(|tw| {
            (0..tw.queries.len())
                .flat_map(move |q| (0..policies.len()).map(move |p| (tw.index, q, p)))
        })
        .collect();
    run_jobs_observed(
        cfg,
        worlds,
        policies,
        &jobs,
        &|_, _, _| progress(),
        observers,
    )
}

/// Runs the trials `jobs`, whose worlds are among `worlds` (by [`TestWorld::index`]);
/// `on_trial` is called after each, on the thread that ran it. Records come back in the order
/// of `jobs` whatever the thread count. A trial that panics is recorded as failed
/// ([`TrialFailure::Panic`]) and the others go on, so one bad trial costs a shard one record.
pub fn run_jobs(
    cfg: &EvalConfig,
    worlds: &[TestWorld],
    policies: &[Policy],
    jobs: &[Job],
    on_trial: &(dyn Fn(Job, &TrialRecord, &TrialOutcome) + Sync),
) -> Result<(Vec<TrialRecord>, Vec<TrialOutcome>), EvalError> {
    run_jobs_observed(cfg, worlds, policies, jobs, on_trial, None)
}

/// Makes the observer of a trial (None: the trial runs unobserved), e.g. a recorder
/// ([`run_jobs_observed`]).
pub type ObserverFactory<'a> =
    dyn Fn(Job, &TestWorld, &Policy) -> Option<Box<dyn TrialObserver + 'a>> + Sync + 'a;

/// [`run_jobs`] with each trial shown to the observer `observers` makes for it
/// ([`TrialRunner::run_observed`]), which is then given the outcome
/// ([`TrialObserver::finish`]). Observed trials run on a wall clock, so their iterations'
/// stage times are measured; their records and outcomes are those of unobserved ones. With
/// observers, every world gets a scene (so that a recorder can render its panoramas).
pub fn run_jobs_observed(
    cfg: &EvalConfig,
    worlds: &[TestWorld],
    policies: &[Policy],
    jobs: &[Job],
    on_trial: &(dyn Fn(Job, &TrialRecord, &TrialOutcome) + Sync),
    observers: Option<&ObserverFactory<'_>>,
) -> Result<(Vec<TrialRecord>, Vec<TrialOutcome>), EvalError> {
    cfg.validate()?;
    // Each job's slot in `worlds`, checked before any trial runs.
    let slots = jobs
        .iter()
        .map(|&(w, q, p)| {
            worlds
                .iter()
                .position(|tw| tw.index == w)
                .filter(|&i| q < worlds[i].queries.len() && p < policies.len())
                .ok_or(EvalError::Job { job: (w, q, p) })
        })
        .collect::<Result<Vec<usize>, _>>()?;
    // Each worker thread runs the policies of one query after another (jobs are in (world,
    // query, policy) order), so one shared prior plan per thread, and one to spare, suffice;
    // one thread runs the jobs strictly in order and needs no spare (a planner less to
    // allocate: 0.7 GB on a 5 km world).
    let priors = if cfg.threads == 1 { 1 } else { cfg.threads + 1 };
    let runner = TrialRunner::new(cfg.trial.clone())?.with_prior_plans(priors);
    let needs_scene = observers.is_some() || policies.iter().any(Policy::needs_scene);
    let scenes: Vec<Option<crate::render::Scene>> = if needs_scene {
        pool(cfg.threads)?.install(|| {
            worlds
                .par_iter()
                .enumerate()
                .map(|(i, tw)| {
                    crate::render::Scene::new(&tw.world)
                        .map(Some)
                        .map_err(|source| EvalError::Scene { index: i, source })
                })
                .collect::<Result<Vec<_>, _>>()
        })?
    } else {
        worlds.iter().map(|_| None).collect()
    };
    let results: Vec<(TrialRecord, TrialOutcome)> = pool(cfg.threads)?.install(|| {
        jobs.par_iter()
            .zip(&slots)
            .map(|(&(w, q, p), &slot)| {
                let tw = &worlds[slot];
                let pq = tw.queries[q];
                let seed = trial_seed(cfg, w, q);
                let mut observer = observers.and_then(|f| f((w, q, p), tw, &policies[p]));
                let out = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| match observer
                    .as_deref_mut()
                {
                    None => runner.run_with_scene(
                        &tw.world,
                        scenes[slot].as_ref(),
                        pq.query,
                        &policies[p],
                        seed,
                    ),
                    Some(o) => {
                        let t0 = std::time::Instant::now();
                        runner.run_observed(
                            &tw.world,
                            scenes[slot].as_ref(),
                            pq.query,
                            &policies[p],
                            seed,
                            &|| t0.elapsed(),
                            &mut StageTimes::default(),
                            Some(o),
                        )
                    }
                }))
                .unwrap_or_else(|panic| {
                    TrialOutcome::failed(
                        pq.query.start,
                        TrialFailure::Panic(panic_message(&*panic)),
                    )
                });
                let (s, g) = (pq.query.start, pq.query.goal);
                let record = TrialRecord {
                    world: w,
                    query: q,
                    policy: policies[p].name(),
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
                };
                if let Some(o) = observer.as_deref_mut() {
                    o.finish(&out);
                }
                on_trial((w, q, p), &record, &out);
                (record, out)
            })
            .collect()
    });
    Ok(results.into_iter().unzip())
}

/// The message of a caught panic (`panic!`'s payload is a `&str` or a `String`).
fn panic_message(payload: &(dyn std::any::Any + Send)) -> String {
    payload
        .downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| payload.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "a panic without a message".into())
}

/// Writes `scatter.png` (each method's cost against No FF's) and `paths.png` (the first
/// trial's world with every policy's path) into `dir`.
pub fn write_plots(
    dir: &Path,
    worlds: &[TestWorld],
    records: &[TrialRecord],
    outcomes: &[TrialOutcome],
    policies: &[Policy],
) -> Result<(), PlotError> {
    let names: Vec<String> = policies.iter().map(Policy::name).collect();
    let paths: Vec<_> = records
        .iter()
        .zip(outcomes)
        .filter(|(r, _)| r.world == 0 && r.query == 0)
        .map(|(r, o)| (r.policy.clone(), o.path.clone()))
        .collect();
    let first = worlds.first().and_then(|tw| {
        Some(PathFigure {
            world: &tw.world,
            query: tw.queries.first()?.query,
            paths: &paths,
        })
    });
    write_figures(dir, records, &names, first)
}

/// What `paths.png` draws: the first trial's world and query, each policy's path on it.
pub struct PathFigure<'a> {
    /// World 0.
    pub world: &'a World,
    /// Its query 0.
    pub query: Query,
    /// (policy, cells driven), in policy order.
    pub paths: &'a [(String, Vec<fitam_core::CellIndex>)],
}

/// [`write_plots`] from what a report keeps: the records, the method names in order, and the
/// path figure (None: no `paths.png`). Each PNG gets an SVG beside it; the legends carry the
/// methods' table values ([`summarize`]).
pub fn write_figures(
    dir: &Path,
    records: &[TrialRecord],
    names: &[String],
    first: Option<PathFigure<'_>>,
) -> Result<(), PlotError> {
    let summaries = summarize(records, BASELINE);
    plot::scatter(
        &dir.join("scatter.png"),
        records,
        names,
        BASELINE,
        &summaries,
    )?;
    let Some(f) = first else {
        return Ok(());
    };
    // The first trial's records: world 0, query 0, one per policy.
    let trial: std::collections::HashMap<&str, &TrialRecord> = records
        .iter()
        .filter(|r| r.world == 0 && r.query == 0)
        .map(|r| (r.policy.as_str(), r))
        .collect();
    let lines: Vec<plot::PathLine<'_>> = f
        .paths
        .iter()
        .map(|(policy, cells)| plot::PathLine {
            policy,
            cells,
            words: match trial.get(policy.as_str()) {
                Some(r) if r.reached_goal => {
                    format!("{:.0} s, {:.0} m driven", r.cost_s, r.distance_m)
                }
                Some(r) => format!("failed after {:.0} m", r.distance_m),
                None => String::new(),
            },
        })
        .collect();
    let straight = trial.values().next().map_or(0.0, |r| r.straight_line_m);
    plot::paths(
        &dir.join("paths.png"),
        format!("World 0, query 0: each method's path ({straight:.0} m start to goal)"),
        f.world,
        &lines,
        f.query.start,
        f.query.goal,
    )
}

/// Writes `trials.jsonl`, `trials.csv`, `summary.json` and `table.md` into `dir`.
pub fn write_results(
    dir: &Path,
    records: &[TrialRecord],
    summaries: &[MethodSummary],
) -> Result<(), EvalError> {
    let io = |path: &Path| {
        let p = path.display().to_string();
        move |source| EvalError::Io {
            path: p.clone(),
            source,
        }
    };
    std::fs::create_dir_all(dir).map_err(io(dir))?;
    let jsonl = dir.join("trials.jsonl");
    let mut f = std::io::BufWriter::new(std::fs::File::create(&jsonl).map_err(io(&jsonl))?);
    for r in records {
        writeln!(
            f,
            "{}",
            serde_json::to_string(r).expect("records serialise")
        )
        .map_err(io(&jsonl))?;
    }
    f.flush().map_err(io(&jsonl))?;
    let csv = dir.join("trials.csv");
    let mut f = std::io::BufWriter::new(std::fs::File::create(&csv).map_err(io(&csv))?);
    writeln!(
        f,
        "world,query,policy,start_x,start_y,goal_x,goal_y,straight_line_m,optimal_cost_s,reached_goal,cost_s,distance_m,iterations,failure"
    )
    .map_err(io(&csv))?;
    for r in records {
        let failure = r.failure.as_ref().map(|f| {
            serde_json::to_string(f)
                .expect("serialises")
                .replace(',', ";")
        });
        writeln!(
            f,
            "{},{},{},{},{},{},{},{:.3},{:.3},{},{:.3},{:.3},{},{}",
            r.world,
            r.query,
            r.policy,
            r.start.0,
            r.start.1,
            r.goal.0,
            r.goal.1,
            r.straight_line_m,
            r.optimal_cost_s,
            r.reached_goal,
            r.cost_s,
            r.distance_m,
            r.iterations,
            failure.unwrap_or_default()
        )
        .map_err(io(&csv))?;
    }
    f.flush().map_err(io(&csv))?;
    let summary = dir.join("summary.json");
    std::fs::write(
        &summary,
        serde_json::to_string_pretty(summaries).expect("serialises"),
    )
    .map_err(io(&summary))?;
    let table = dir.join("table.md");
    std::fs::write(&table, markdown_table(summaries, BASELINE)).map_err(io(&table))?;
    Ok(())
}

#[cfg(test)]
mod split_tests {
    use super::*;

    /// Validation worlds keep the seeds the defaults were tuned on (seed + i, their queries
    /// 1000 above); test worlds are disjoint from them, and every seed of either split is
    /// found back.
    #[test]
    fn validation_and_test_worlds_are_disjoint() {
        let val = EvalConfig {
            split: Split::Validation,
            worlds: 50,
            ..EvalConfig::default()
        };
        let test = EvalConfig {
            split: Split::Test,
            ..val.clone()
        };
        assert_eq!(val.world_seed(3), 10);
        assert_eq!(val.query_seed(3), 1010);
        assert_eq!(test.world_seed(3), TEST_SEED_BASE + 10);
        let a: std::collections::BTreeSet<u64> = (0..50)
            .flat_map(|i| [val.world_seed(i), val.query_seed(i)])
            .collect();
        assert!(
            (0..50).all(|i| !a.contains(&test.world_seed(i)) && !a.contains(&test.query_seed(i)))
        );
        assert_eq!(val.world_of_seed(10), Some((Split::Validation, 3)));
        assert_eq!(
            val.world_of_seed(TEST_SEED_BASE + 56),
            Some((Split::Test, 49))
        );
        assert_eq!(val.world_of_seed(57), None);
        assert_eq!(val.world_of_seed(6), None);
        // The default reports on test worlds.
        assert_eq!(EvalConfig::default().split, Split::Test);
    }
}
