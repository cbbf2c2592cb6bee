//! One planning trial: the reference's sense–plan–act loop (`planner_trial_opengl.py::worker`).
//!
//! Each iteration: (1) a far-field observation at a random heading, fused into the rolling
//! Kalman grid, then one process-noise step; (2) a local observation at the current cell, which
//! fixes those cells to their true cost; (3) the cells whose planning cost changed — tracked as
//! they change, never by diffing the map — go to D* Lite, which replans; (4) the robot follows
//! the path until the next step would pass `movement_per_replan_m` or enter a cell it has not
//! observed. The trial's cost is the true cost of the cells it traversed (destination cost ×
//! step length, the planner's edge model).

use std::collections::VecDeque;
use std::f32::consts::TAU;
use std::sync::{Arc, Mutex, OnceLock};
use std::time::Duration;

use fitam_core::config::FitamConfig;
use fitam_core::{CellIndex, ErrorChain, PolarGeometry, Pose};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

pub use super::belief::{
    BeliefView, FarFieldBelief, FarFieldMemory, KalmanBelief, MostRecentBelief,
};
use super::farfield::{FarFieldPredictor, FrameContext, MostRecentFarField};
use crate::planner::{CostGrid, DStarLite, SearchBudget, step_length_m};
use crate::render::Scene;
use crate::sensing::{LocalSensor, OcclusionModel, PERFECT_VISION_RADIUS_M};
use crate::world::World;

/// What a trial's robot knows beyond its local sensor.
#[derive(Clone)]
pub enum Policy {
    /// Local observations only (the baseline every method is compared with).
    NoFarField,
    /// Local observations of the full 100 m disk without occlusion, no far field.
    PerfectVision,
    /// Local observations plus a far-field predictor fused by the Kalman grid.
    FarField(Arc<dyn FarFieldPredictor>),
    /// Local observations plus a far-field method whose cell writes are fused most recent
    /// wins (the Hadsell et al. baseline).
    MostRecent(Arc<dyn MostRecentFarField>),
}

impl Policy {
    /// Name used in reports.
    pub fn name(&self) -> String {
        match self {
            Policy::NoFarField => "No FF".into(),
            Policy::PerfectVision => "Perfect Vision".into(),
            Policy::FarField(p) => p.name().into(),
            Policy::MostRecent(p) => p.name().into(),
        }
    }

    /// Whether the policy renders images (the evaluation then prepares a scene per world).
    pub fn needs_scene(&self) -> bool {
        match self {
            Policy::FarField(p) => p.needs_scene(),
            Policy::MostRecent(p) => p.needs_scene(),
            Policy::NoFarField | Policy::PerfectVision => false,
        }
    }
}

impl std::fmt::Debug for Policy {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.name())
    }
}

/// Parameters of the loop (defaults: the reference's `EvaluationConfig`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrialConfig {
    /// Far-field configuration (bins, classes, Kalman parameters, local radius).
    pub fitam: FitamConfig,
    /// Distance travelled between replans, metres.
    pub movement_per_replan_m: f32,
    /// Iterations before a trial counts as failed.
    pub max_iterations: u32,
    /// Occlusion model of the local sensor.
    pub occlusion: OcclusionModel,
    /// Vertex expansions allowed per replan; beyond it the trial fails.
    pub max_expansions_per_plan: u64,
    /// What the far-field beliefs remember, the same for every method: `window` (default), the
    /// robot's rolling 512-cell map that forgets beliefs 256–384 cells behind it, as the
    /// perception node does; or `whole_map`, everything for the whole trial (the reference's
    /// evaluation). See [`FarFieldMemory`].
    pub far_field_memory: FarFieldMemory,
}

impl Default for TrialConfig {
    fn default() -> Self {
        Self {
            fitam: FitamConfig::default(),
            movement_per_replan_m: 20.0,
            max_iterations: 1000,
            occlusion: OcclusionModel::LineOfSight,
            max_expansions_per_plan: 50_000_000,
            far_field_memory: FarFieldMemory::Window,
        }
    }
}

/// A start–goal pair on one world.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Query {
    /// Start cell.
    pub start: CellIndex,
    /// Goal cell.
    pub goal: CellIndex,
}

/// Why a trial ended without reaching the goal.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrialFailure {
    /// The iteration limit was reached.
    IterationLimit,
    /// The planner found no path on the belief (or ran out of its budget).
    Planner(String),
    /// The far-field predictor failed.
    Predictor(String),
    /// The trial panicked (a bug: the message says where); the evaluation went on.
    Panic(String),
}

/// The outcome of one trial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrialOutcome {
    /// Whether the robot reached the goal.
    pub reached_goal: bool,
    /// True cost of the traversed cells, seconds.
    pub cost_s: f64,
    /// Distance driven, metres.
    pub distance_m: f64,
    /// Replanning iterations.
    pub iterations: u32,
    /// Why it failed, if it did.
    pub failure: Option<TrialFailure>,
    /// Cells visited, in order (start first).
    #[serde(skip)]
    pub path: Vec<CellIndex>,
}

impl TrialOutcome {
    /// A trial that ended at `start` before its first iteration, for `failure`.
    pub fn failed(start: CellIndex, failure: TrialFailure) -> Self {
        Self {
            reached_goal: false,
            cost_s: 0.0,
            distance_m: 0.0,
            iterations: 0,
            failure: Some(failure),
            path: vec![start],
        }
    }
}

/// Where a trial's time went, stage by stage of the loop, on the clock given to
/// [`TrialRunner::run_profiled`] (e.g. the thread's CPU time). The stages partition the
/// trial: their sum is its time.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StageTimes {
    /// Building the loop's buffers and starting the belief.
    pub setup: Duration,
    /// The planner's prior plan: its first search on the map before any observation, done once
    /// per query and shared by its trials (see [`TrialRunner::with_prior_plans`]); a trial that
    /// finds it made copies it.
    pub prior_plan: Duration,
    /// Step 1: the far-field frame (prediction — rendering and inference, or the ground
    /// truth's labels — and its fusion into the belief).
    pub frame: Duration,
    /// Step 2: the local observation and the cells it newly reveals.
    pub local: Duration,
    /// Step 3: the belief's local update and its planning-cost changes.
    pub changes: Duration,
    /// Handing the changed cells to the planner ([`DStarLite::update_cells`]).
    pub update: Duration,
    /// The first [`DStarLite::compute_path`] of the trial (a repair of the prior plan when it
    /// is shared).
    pub first_plan: Duration,
    /// Every later [`DStarLite::compute_path`].
    pub replan: Duration,
    /// Following the path ([`DStarLite::move_start`] per step).
    pub travel: Duration,
    /// Cells handed to the planner, summed over the iterations.
    pub cells_updated: u64,
    /// Vertex expansions of the first plan.
    pub first_plan_expansions: u64,
    /// Vertex expansions of the later plans, summed.
    pub replan_expansions: u64,
}

impl StageTimes {
    /// The stages' durations with their names, in loop order.
    pub fn stages(&self) -> [(&'static str, Duration); 9] {
        [
            ("setup", self.setup),
            ("prior plan", self.prior_plan),
            ("frame", self.frame),
            ("local", self.local),
            ("changes", self.changes),
            ("update_cells", self.update),
            ("first plan", self.first_plan),
            ("replans", self.replan),
            ("travel", self.travel),
        ]
    }

    /// The sum of the stages.
    pub fn total(&self) -> Duration {
        self.stages().iter().map(|(_, d)| *d).sum()
    }

    /// What was added to these since they were `earlier` (saturating: a stage never goes back).
    pub fn since(&self, earlier: &StageTimes) -> StageTimes {
        StageTimes {
            setup: self.setup.saturating_sub(earlier.setup),
            prior_plan: self.prior_plan.saturating_sub(earlier.prior_plan),
            frame: self.frame.saturating_sub(earlier.frame),
            local: self.local.saturating_sub(earlier.local),
            changes: self.changes.saturating_sub(earlier.changes),
            update: self.update.saturating_sub(earlier.update),
            first_plan: self.first_plan.saturating_sub(earlier.first_plan),
            replan: self.replan.saturating_sub(earlier.replan),
            travel: self.travel.saturating_sub(earlier.travel),
            cells_updated: self.cells_updated.saturating_sub(earlier.cells_updated),
            first_plan_expansions: self
                .first_plan_expansions
                .saturating_sub(earlier.first_plan_expansions),
            replan_expansions: self
                .replan_expansions
                .saturating_sub(earlier.replan_expansions),
        }
    }

    /// Adds `other`'s times and counts to these.
    pub fn add(&mut self, other: &StageTimes) {
        self.setup += other.setup;
        self.prior_plan += other.prior_plan;
        self.frame += other.frame;
        self.local += other.local;
        self.changes += other.changes;
        self.update += other.update;
        self.first_plan += other.first_plan;
        self.replan += other.replan;
        self.travel += other.travel;
        self.cells_updated += other.cells_updated;
        self.first_plan_expansions += other.first_plan_expansions;
        self.replan_expansions += other.replan_expansions;
    }
}

/// A clock for [`TrialRunner::run_profiled`]: any monotonic reading (the thread's CPU time,
/// wall time since some instant, …).
pub type StageClock<'a> = &'a dyn Fn() -> Duration;

/// The clock of unprofiled trials: always zero, so the loop's laps cost nothing.
fn no_clock() -> Duration {
    Duration::ZERO
}

/// A stopwatch over a [`StageClock`]: each lap adds the time since the last one to a stage.
struct Laps<'a> {
    clock: StageClock<'a>,
    mark: Duration,
}

impl<'a> Laps<'a> {
    fn start(clock: StageClock<'a>) -> Self {
        Self {
            clock,
            mark: clock(),
        }
    }

    /// Starts the next lap now, counting the time since the last in no stage (an observer's).
    fn skip(&mut self) {
        self.mark = (self.clock)();
    }

    #[inline]
    fn lap(&mut self, stage: &mut Duration) {
        let now = (self.clock)();
        *stage += now.saturating_sub(self.mark);
        self.mark = now;
    }
}

/// The far-field frame of an iteration: where it was taken, and what a predictor was given.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameShot {
    /// Robot pose when the frame was taken (the iteration's start).
    pub pose: Pose,
    /// Yaw of the frame's left edge ([`FrameContext::left_yaw`]).
    pub left_yaw: f32,
    /// The frame's seed ([`FrameContext::frame_seed`]).
    pub frame_seed: u64,
}

/// What a trial shows a [`TrialObserver`] at the end of each iteration.
pub struct IterationView<'a> {
    /// Iteration index, from 0.
    pub iteration: u32,
    /// The world.
    pub world: &'a World,
    /// The world prepared for rendering, where the trial has one.
    pub scene: Option<&'a Scene>,
    /// The trial's query.
    pub query: Query,
    /// The far-field frame of this iteration (None without far field).
    pub frame: Option<FrameShot>,
    /// Robot pose after this iteration's travel (heading of its last step).
    pub robot: Pose,
    /// The planner, holding the planning cost of every cell.
    pub planner: &'a DStarLite,
    /// The far-field belief, where the trial has one in this process.
    pub belief: Option<&'a dyn FarFieldBelief>,
    /// The path planned this iteration, from the robot's cell before travel (empty when the
    /// robot stood on the goal).
    pub plan: &'a [CellIndex],
    /// Cells driven so far, start first.
    pub driven: &'a [CellIndex],
    /// True cost of the cells driven so far, seconds.
    pub cost_s: f64,
    /// Distance driven so far, metres.
    pub distance_m: f64,
    /// Where this iteration's time went, on the trial's clock (zero on an unprofiled one).
    pub times: StageTimes,
}

/// Sees every iteration of a trial ([`TrialRunner::run_observed`]), e.g. to record it. It
/// cannot change the trial: it gets shared references only, and its time is not counted in
/// the stages. It has no way to fail the trial; a recorder keeps its own first error.
pub trait TrialObserver {
    /// Called once per iteration that completed, after its travel (or when the robot stood on
    /// the goal), in order.
    fn iteration(&mut self, view: &IterationView<'_>);

    /// Called once after the trial, with its outcome, by [`super::run_jobs_observed`] (a
    /// recorder closes its file here).
    fn finish(&mut self, outcome: &TrialOutcome) {
        let _ = outcome;
    }
}

/// What a prior plan depends on: the prior map (its shape, resolution, minimum and unknown
/// cost), the query and the search budget — not the world, which the planner has not seen.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct PriorKey {
    width: usize,
    height: usize,
    resolution: u32,
    min_cost: u32,
    unknown: u32,
    start: CellIndex,
    goal: CellIndex,
    budget: SearchBudget,
}

/// A prior plan being made or made: the planner after its first search on the prior map, or
/// None where that search did not succeed (the trial then plans from scratch).
type PriorSlot = Arc<OnceLock<Option<DStarLite>>>;

/// The most recent prior plans, shared by the trials of a query (whatever policy, whatever
/// thread); the least recently used goes first.
struct PriorPlans {
    capacity: usize,
    slots: Mutex<VecDeque<(PriorKey, PriorSlot)>>,
}

impl PriorPlans {
    /// The slot of `key`'s prior plan, and the planners of the plans it evicted that nobody
    /// else holds (for reuse).
    fn slot(&self, key: PriorKey) -> Option<(PriorSlot, Vec<DStarLite>)> {
        if self.capacity == 0 {
            return None;
        }
        let mut slots = self.slots.lock().unwrap_or_else(|e| e.into_inner());
        let slot = match slots.iter().position(|(k, _)| *k == key) {
            Some(i) => slots.remove(i).expect("found").1,
            None => Arc::new(OnceLock::new()),
        };
        slots.push_back((key, slot.clone()));
        let mut evicted = Vec::new();
        while slots.len() > self.capacity {
            let (_, old) = slots.pop_front().expect("over capacity");
            if let Some(p) = Arc::try_unwrap(old)
                .ok()
                .and_then(OnceLock::into_inner)
                .flatten()
            {
                evicted.push(p);
            }
        }
        Some((slot, evicted))
    }
}

/// Reusable state: sensors built once per configuration, and the prior plans of the queries
/// being run.
pub struct TrialRunner {
    config: TrialConfig,
    geometry: PolarGeometry,
    local: LocalSensor,
    perfect: LocalSensor,
    priors: PriorPlans,
    /// Planners of finished trials and of evicted prior plans, at most `priors.capacity`: the
    /// next trial copies its prior plan into one of them (`clone_from`), and the next prior
    /// plan starts from one ([`DStarLite::reset_filled`]), which skips the page faults and
    /// zeroing of a fresh 0.7 GB planner on a 5 km world (they cost more than the writes).
    spare: Mutex<Vec<DStarLite>>,
    /// Maps of observed cells of finished trials, at most `priors.capacity`.
    spare_known: Mutex<Vec<Vec<f32>>>,
}

/// A trial's locally observed cells (true cost, NaN = never observed), handed back to the
/// runner when the trial ends.
struct KnownMap<'a> {
    cells: Vec<f32>,
    runner: &'a TrialRunner,
}

impl Drop for KnownMap<'_> {
    fn drop(&mut self) {
        let mut spare = self
            .runner
            .spare_known
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        if spare.len() < self.runner.priors.capacity {
            spare.push(std::mem::take(&mut self.cells));
        }
    }
}

/// A trial's planner, handed back to the runner's spares when the trial ends.
struct Lent<'a> {
    planner: Option<DStarLite>,
    runner: &'a TrialRunner,
}

impl std::ops::Deref for Lent<'_> {
    type Target = DStarLite;
    fn deref(&self) -> &DStarLite {
        self.planner.as_ref().expect("held until dropped")
    }
}

impl std::ops::DerefMut for Lent<'_> {
    fn deref_mut(&mut self) -> &mut DStarLite {
        self.planner.as_mut().expect("held until dropped")
    }
}

impl Drop for Lent<'_> {
    fn drop(&mut self) {
        if let Some(p) = self.planner.take() {
            self.runner.keep_spare(p);
        }
    }
}

/// A configuration that cannot run.
#[derive(Debug, thiserror::Error)]
pub enum TrialSetupError {
    /// The far-field configuration is invalid.
    #[error("invalid far-field configuration")]
    Config(#[from] fitam_core::ConfigError),
    /// The sensor parameters are invalid.
    #[error("invalid local sensor")]
    Sensor(#[from] crate::sensing::SensorError),
    /// Loop parameters out of range.
    #[error("invalid trial configuration: {0}")]
    Loop(&'static str),
}

impl TrialRunner {
    /// Validates the configuration and precomputes sensors and geometry.
    pub fn new(config: TrialConfig) -> Result<Self, TrialSetupError> {
        config.fitam.validate()?;
        if !(config.movement_per_replan_m.is_finite() && config.movement_per_replan_m > 0.0) {
            return Err(TrialSetupError::Loop(
                "movement_per_replan_m must be finite and > 0",
            ));
        }
        if config.max_iterations == 0 {
            return Err(TrialSetupError::Loop("max_iterations must be ≥ 1"));
        }
        let res = config.fitam.map.resolution;
        let geometry = PolarGeometry::new(&config.fitam.polar, res)?;
        let local = LocalSensor::new(config.fitam.map.local_radius, res, config.occlusion)?;
        let perfect = LocalSensor::new(PERFECT_VISION_RADIUS_M, res, OcclusionModel::None)?;
        Ok(Self {
            config,
            geometry,
            local,
            perfect,
            priors: PriorPlans {
                capacity: 0,
                slots: Mutex::new(VecDeque::new()),
            },
            spare: Mutex::new(Vec::new()),
            spare_known: Mutex::new(Vec::new()),
        })
    }

    /// Shares prior plans between the trials of a query: the planner's first search, on the
    /// map before any observation (every cell at the unknown cost), depends on the query but
    /// not on the policy, so it is made once, kept for the `capacity` most recent queries, and
    /// each trial starts from a copy of it (its first plan then repairs it for what the trial
    /// observed at the start). D* Lite's repairs reach the same costs-to-goal as a search from
    /// scratch, so the paths, costs and records are the same; a query costs one first search
    /// instead of one per policy. A copy holds the planner's whole state (about 28 bytes per
    /// cell, 0.7 GB on a 5 km world), so memory grows by `capacity` planners. 0 (the default
    /// of [`TrialRunner::new`]) plans every trial from scratch.
    pub fn with_prior_plans(mut self, capacity: usize) -> Self {
        self.priors.capacity = capacity;
        self
    }

    /// The planner of a trial of `query` on a `width × height` world: a copy of the shared
    /// prior plan where there is one, else a fresh planner; the error is the trial's failure.
    fn planner(
        &self,
        width: usize,
        height: usize,
        query: Query,
    ) -> Result<DStarLite, TrialFailure> {
        let cfg = &self.config.fitam;
        let (res, min_cost) = (cfg.map.resolution, 1.0 / cfg.robot_max_speed);
        let unknown = cfg.fusion.unknown_cost.max(min_cost);
        let budget = SearchBudget::new(self.config.max_expansions_per_plan);
        let planner_failure =
            |e: &dyn std::error::Error| TrialFailure::Planner(ErrorChain(e).to_string());
        let fresh = || -> Result<DStarLite, TrialFailure> {
            if let Some(mut p) = self.take_spare(width, height, res, min_cost) {
                p.reset_filled(unknown, query.start, query.goal, budget)
                    .map_err(|e| planner_failure(&e))?;
                return Ok(p);
            }
            let grid = CostGrid::filled(width, height, res, min_cost, unknown)
                .map_err(|e| planner_failure(&e))?;
            DStarLite::new(grid, query.start, query.goal, budget).map_err(|e| planner_failure(&e))
        };
        let key = PriorKey {
            width,
            height,
            resolution: res.to_bits(),
            min_cost: min_cost.to_bits(),
            unknown: unknown.to_bits(),
            start: query.start,
            goal: query.goal,
            budget,
        };
        if let Some((slot, evicted)) = self.priors.slot(key) {
            evicted.into_iter().for_each(|p| self.keep_spare(p));
            let prior = slot.get_or_init(|| {
                let mut p = fresh().ok()?;
                // A start on the goal, a budget too small: the trial plans from scratch.
                (query.start != query.goal && p.compute_path().is_ok()).then_some(p)
            });
            if let Some(p) = prior {
                let spare = self.take_spare(width, height, res, min_cost);
                return Ok(match spare {
                    Some(mut s) => {
                        s.clone_from(p);
                        s
                    }
                    None => p.clone(),
                });
            }
        }
        fresh()
    }

    /// A trial's map of locally observed cells, all NaN (never observed), in the memory of a
    /// finished trial's where there is one (100 MB of fresh pages on a 5 km world otherwise).
    fn known_map(&self, n: usize) -> KnownMap<'_> {
        let spare = self
            .spare_known
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .pop();
        let cells = match spare {
            Some(mut v) if v.len() == n => {
                v.fill(f32::NAN);
                v
            }
            _ => crate::mem::filled(n, f32::NAN),
        };
        KnownMap {
            cells,
            runner: self,
        }
    }

    /// Keeps a planner no trial or prior plan holds any more, while there is room.
    fn keep_spare(&self, p: DStarLite) {
        let mut spare = self.spare.lock().unwrap_or_else(|e| e.into_inner());
        if spare.len() < self.priors.capacity {
            spare.push(p);
        }
    }

    /// A spare planner on a grid of this shape, resolution and minimum cost (its memory is
    /// what is reused; the rest is overwritten).
    fn take_spare(
        &self,
        width: usize,
        height: usize,
        res: f32,
        min_cost: f32,
    ) -> Option<DStarLite> {
        let mut spare = self.spare.lock().unwrap_or_else(|e| e.into_inner());
        let fits = |p: &DStarLite| {
            let g = p.grid();
            (g.width(), g.height()) == (width, height)
                && g.resolution().to_bits() == res.to_bits()
                && g.min_cost().to_bits() == min_cost.to_bits()
        };
        let i = spare.iter().position(fits)?;
        Some(spare.swap_remove(i))
    }

    /// The configuration.
    pub fn config(&self) -> &TrialConfig {
        &self.config
    }

    /// Runs one trial of `policy` on `world` from `query.start` to `query.goal`; `seed` drives
    /// the far-field headings (and any predictor randomness), so a trial is reproducible.
    pub fn run(&self, world: &World, query: Query, policy: &Policy, seed: u64) -> TrialOutcome {
        self.run_with_scene(world, None, query, policy, seed)
    }

    /// [`TrialRunner::run`] with the world's [`Scene`], for predictors that render images.
    pub fn run_with_scene(
        &self,
        world: &World,
        scene: Option<&Scene>,
        query: Query,
        policy: &Policy,
        seed: u64,
    ) -> TrialOutcome {
        let mut times = StageTimes::default();
        self.run_profiled(world, scene, query, policy, seed, &no_clock, &mut times)
    }

    /// [`TrialRunner::run_with_scene`], adding where the time went on `clock` to `times`.
    #[allow(clippy::too_many_arguments)]
    pub fn run_profiled(
        &self,
        world: &World,
        scene: Option<&Scene>,
        query: Query,
        policy: &Policy,
        seed: u64,
        clock: StageClock<'_>,
        times: &mut StageTimes,
    ) -> TrialOutcome {
        self.run_observed(world, scene, query, policy, seed, clock, times, None)
    }

    /// [`TrialRunner::run_profiled`] with `observer` shown every iteration
    /// ([`IterationView`]); the trial's outcome is the same with or without one, and the
    /// observer's own time is counted in no stage.
    #[allow(clippy::too_many_arguments)]
    pub fn run_observed(
        &self,
        world: &World,
        scene: Option<&Scene>,
        query: Query,
        policy: &Policy,
        seed: u64,
        clock: StageClock<'_>,
        times: &mut StageTimes,
        observer: Option<&mut dyn TrialObserver>,
    ) -> TrialOutcome {
        let mut laps = Laps::start(clock);
        let (sensor, mut kalman, mut recent) = match policy {
            Policy::NoFarField => (&self.local, None, None),
            Policy::PerfectVision => (&self.perfect, None, None),
            Policy::FarField(p) => (
                &self.local,
                Some(
                    KalmanBelief::new(p.as_ref(), self.geometry.clone(), self.config.fitam.fusion)
                        .with_memory(self.config.far_field_memory),
                ),
                None,
            ),
            Policy::MostRecent(m) => (
                &self.local,
                None,
                Some(MostRecentBelief::new(m.as_ref()).with_memory(self.config.far_field_memory)),
            ),
        };
        let belief: Option<&mut dyn FarFieldBelief> = match (&mut kalman, &mut recent) {
            (Some(k), _) => Some(k),
            (_, Some(r)) => Some(r),
            _ => None,
        };
        laps.lap(&mut times.setup);
        self.run_loop(
            world, scene, query, sensor, belief, seed, times, laps, observer,
        )
    }

    /// A far-field trial whose belief lives elsewhere (a perception node over IPC): the same
    /// loop, headings and frame seeds as [`TrialRunner::run_with_scene`] with a far-field policy.
    pub fn run_with_belief(
        &self,
        world: &World,
        scene: Option<&Scene>,
        query: Query,
        belief: &mut dyn FarFieldBelief,
        seed: u64,
    ) -> TrialOutcome {
        let mut times = StageTimes::default();
        self.run_loop(
            world,
            scene,
            query,
            &self.local,
            Some(belief),
            seed,
            &mut times,
            Laps::start(&no_clock),
            None,
        )
    }

    #[allow(clippy::too_many_arguments)]
    fn run_loop(
        &self,
        world: &World,
        scene: Option<&Scene>,
        query: Query,
        sensor: &LocalSensor,
        mut belief: Option<&mut dyn FarFieldBelief>,
        seed: u64,
        times: &mut StageTimes,
        mut laps: Laps<'_>,
        mut observer: Option<&mut dyn TrialObserver>,
    ) -> TrialOutcome {
        let cfg = &self.config.fitam;
        let res = cfg.map.resolution;
        let n = world.width * world.height;
        let unknown = cfg.fusion.unknown_cost;
        let min_cost = 1.0 / cfg.robot_max_speed;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);

        let mut outcome = TrialOutcome {
            reached_goal: false,
            cost_s: 0.0,
            distance_m: 0.0,
            iterations: 0,
            failure: None,
            path: vec![query.start],
        };
        let fail = |mut o: TrialOutcome, f: TrialFailure| {
            o.failure = Some(f);
            o
        };
        laps.lap(&mut times.setup);
        let planner = self.planner(world.width, world.height, query);
        laps.lap(&mut times.prior_plan);
        let mut planner = match planner {
            Ok(p) => Lent {
                planner: Some(p),
                runner: self,
            },
            Err(f) => return fail(outcome, f),
        };
        if let Some(b) = belief.as_deref_mut()
            && let Err(e) = b.begin(query.start)
        {
            return fail(outcome, TrialFailure::Predictor(ErrorChain(&e).to_string()));
        }

        // Cells observed locally, with their true cost (NaN = never observed).
        let mut known = self.known_map(n);
        let mut changes: Vec<(CellIndex, f32)> = Vec::new();
        let mut observation = Vec::new();

        let mut robot = query.start;
        let mut yaw = 0.0f32;
        laps.lap(&mut times.setup);
        for iteration in 0..self.config.max_iterations {
            outcome.iterations = iteration + 1;
            changes.clear();
            // Only an observed trial copies its times; an unobserved one pays one branch.
            let times_before = observer.is_some().then_some(*times);
            let mut shot = None;
            // Shows an observed trial's iteration with `plan` (a macro: the view borrows what the
            // loop goes on to change).
            macro_rules! show {
                ($plan:expr) => {
                    if let (Some(o), Some(before)) = (observer.as_deref_mut(), times_before) {
                        let (px, py) = robot.centre(res);
                        o.iteration(&IterationView {
                            iteration,
                            world,
                            scene,
                            query,
                            frame: shot,
                            robot: Pose::new(px, py, yaw),
                            planner: &planner,
                            belief: belief.as_deref(),
                            plan: $plan,
                            driven: &outcome.path,
                            cost_s: outcome.cost_s,
                            distance_m: outcome.distance_m,
                            times: times.since(&before),
                        });
                    }
                };
            }

            // 1. Far field.
            if let Some(b) = belief.as_deref_mut() {
                let left_yaw = rng.random_range(0.0..TAU);
                let (px, py) = robot.centre(res);
                let ctx = FrameContext {
                    world,
                    pose: Pose::new(px, py, yaw),
                    robot,
                    left_yaw,
                    geometry: &self.geometry,
                    config: cfg,
                    frame_seed: rng.random(),
                    scene,
                };
                if observer.is_some() {
                    shot = Some(FrameShot {
                        pose: ctx.pose,
                        left_yaw,
                        frame_seed: ctx.frame_seed,
                    });
                }
                let framed = b.frame(&ctx);
                laps.lap(&mut times.frame);
                if let Err(e) = framed {
                    return fail(outcome, TrialFailure::Predictor(ErrorChain(&e).to_string()));
                }
            }

            // 2. Local observation.
            sensor.observe_into(world, robot, &mut observation);
            for &(c, cost) in &observation {
                let idx = world
                    .index(c)
                    .expect("the sensor returns cells of the world");
                if known.cells[idx].is_nan() {
                    known.cells[idx] = cost;
                    let planned = planner.cost(c);
                    if planned != cost.max(min_cost) {
                        changes.push((c, cost.max(min_cost)));
                    }
                }
            }
            laps.lap(&mut times.local);

            // 3. Far-field planning costs; locally known cells always win.
            if let Some(b) = belief.as_deref_mut() {
                let view = BeliefView {
                    world,
                    known: &known.cells,
                    planner: &planner,
                    min_cost,
                    unknown_cost: unknown.max(min_cost),
                };
                let changed = b
                    .local(&observation)
                    .and_then(|()| b.changes(&view, &mut changes));
                laps.lap(&mut times.changes);
                if let Err(e) = changed {
                    return fail(outcome, TrialFailure::Predictor(ErrorChain(&e).to_string()));
                }
            }
            let updated = planner.update_cells(changes.iter().copied());
            laps.lap(&mut times.update);
            times.cells_updated += changes.len() as u64;
            if let Err(e) = updated {
                return fail(outcome, TrialFailure::Planner(ErrorChain(&e).to_string()));
            }

            if robot == query.goal {
                show!(&[]);
                outcome.reached_goal = true;
                return outcome;
            }
            // 4. Plan and move.
            let planned = planner.compute_path();
            if iteration == 0 {
                laps.lap(&mut times.first_plan);
                times.first_plan_expansions += planner.last_expansions();
            } else {
                laps.lap(&mut times.replan);
                times.replan_expansions += planner.last_expansions();
            }
            let path = match planned {
                Ok(p) => p,
                Err(e) => return fail(outcome, TrialFailure::Planner(ErrorChain(&e).to_string())),
            };
            let mut travelled = 0.0f32;
            for &next in &path.cells[1..] {
                let idx = world.index(next).expect("paths stay in the grid");
                let (dx, dy) = (next.x - robot.x, next.y - robot.y);
                let step = step_length_m(robot, next, res);
                if travelled + step > self.config.movement_per_replan_m || known.cells[idx].is_nan()
                {
                    break;
                }
                travelled += step;
                outcome.cost_s += known.cells[idx] as f64 * step as f64;
                outcome.distance_m += step as f64;
                yaw = (dy as f32).atan2(dx as f32);
                robot = next;
                outcome.path.push(next);
                if let Err(e) = planner.move_start(robot) {
                    return fail(outcome, TrialFailure::Planner(ErrorChain(&e).to_string()));
                }
            }
            laps.lap(&mut times.travel);
            if observer.is_some() {
                show!(&path.cells);
                laps.skip();
            }
            if robot == query.goal {
                outcome.reached_goal = true;
                return outcome;
            }
        }
        fail(outcome, TrialFailure::IterationLimit)
    }
}
