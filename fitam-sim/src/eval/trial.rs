//! One planning trial: the reference's sense–plan–act loop (`planner_trial_opengl.py::worker`).
//!
//! Each iteration: (1) a far-field observation at a random heading, fused into the rolling
//! Kalman grid, then one process-noise step; (2) a local observation at the current cell, which
//! fixes those cells to their true cost; (3) the cells whose planning cost changed — tracked as
//! they change, never by diffing the map — go to D* Lite, which replans; (4) the robot follows
//! the path until the next step would pass `movement_per_replan_m` or enter a cell it has not
//! observed. The trial's cost is the true cost of the cells it traversed (destination cost ×
//! step length, the planner's edge model).

use std::f32::consts::TAU;
use std::sync::Arc;

use fitam_core::config::FitamConfig;
use fitam_core::{CellIndex, ErrorChain, PolarGeometry, Pose};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

pub use super::belief::{BeliefView, FarFieldBelief, KalmanBelief, MostRecentBelief};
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
}

impl Default for TrialConfig {
    fn default() -> Self {
        Self {
            fitam: FitamConfig::default(),
            movement_per_replan_m: 20.0,
            max_iterations: 1000,
            occlusion: OcclusionModel::LineOfSight,
            max_expansions_per_plan: 50_000_000,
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

/// Reusable per-thread state: sensors built once per configuration.
pub struct TrialRunner {
    config: TrialConfig,
    geometry: PolarGeometry,
    local: LocalSensor,
    perfect: LocalSensor,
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
        })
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
        match policy {
            Policy::NoFarField => self.run_loop(world, scene, query, &self.local, None, seed),
            Policy::PerfectVision => self.run_loop(world, scene, query, &self.perfect, None, seed),
            Policy::FarField(p) => {
                let mut belief =
                    KalmanBelief::new(p.as_ref(), self.geometry.clone(), self.config.fitam.fusion);
                self.run_loop(world, scene, query, &self.local, Some(&mut belief), seed)
            }
            Policy::MostRecent(m) => {
                let mut belief = MostRecentBelief::new(m.as_ref());
                self.run_loop(world, scene, query, &self.local, Some(&mut belief), seed)
            }
        }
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
        self.run_loop(world, scene, query, &self.local, Some(belief), seed)
    }

    fn run_loop(
        &self,
        world: &World,
        scene: Option<&Scene>,
        query: Query,
        sensor: &LocalSensor,
        mut belief: Option<&mut dyn FarFieldBelief>,
        seed: u64,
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
        let grid = match CostGrid::filled(
            world.width,
            world.height,
            res,
            min_cost,
            unknown.max(min_cost),
        ) {
            Ok(g) => g,
            Err(e) => return fail(outcome, TrialFailure::Planner(ErrorChain(&e).to_string())),
        };
        let budget = SearchBudget::new(self.config.max_expansions_per_plan);
        let mut planner = match DStarLite::new(grid, query.start, query.goal, budget) {
            Ok(p) => p,
            Err(e) => return fail(outcome, TrialFailure::Planner(ErrorChain(&e).to_string())),
        };
        if let Some(b) = belief.as_deref_mut()
            && let Err(e) = b.begin(query.start)
        {
            return fail(outcome, TrialFailure::Predictor(ErrorChain(&e).to_string()));
        }

        // Cells observed locally, with their true cost (NaN = never observed).
        let mut known = vec![f32::NAN; n];
        let mut changes: Vec<(CellIndex, f32)> = Vec::new();
        let mut observation = Vec::new();

        let mut robot = query.start;
        let mut yaw = 0.0f32;
        for iteration in 0..self.config.max_iterations {
            outcome.iterations = iteration + 1;
            changes.clear();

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
                if let Err(e) = b.frame(&ctx) {
                    return fail(outcome, TrialFailure::Predictor(ErrorChain(&e).to_string()));
                }
            }

            // 2. Local observation.
            sensor.observe_into(world, robot, &mut observation);
            for &(c, cost) in &observation {
                let idx = world
                    .index(c)
                    .expect("the sensor returns cells of the world");
                if known[idx].is_nan() {
                    known[idx] = cost;
                    let planned = planner.cost(c);
                    if planned != cost.max(min_cost) {
                        changes.push((c, cost.max(min_cost)));
                    }
                }
            }

            // 3. Far-field planning costs; locally known cells always win.
            if let Some(b) = belief.as_deref_mut() {
                let view = BeliefView {
                    world,
                    known: &known,
                    planner: &planner,
                    min_cost,
                    unknown_cost: unknown.max(min_cost),
                };
                if let Err(e) = b
                    .local(&observation)
                    .and_then(|()| b.changes(&view, &mut changes))
                {
                    return fail(outcome, TrialFailure::Predictor(ErrorChain(&e).to_string()));
                }
            }
            if let Err(e) = planner.update_cells(changes.iter().copied()) {
                return fail(outcome, TrialFailure::Planner(ErrorChain(&e).to_string()));
            }

            if robot == query.goal {
                outcome.reached_goal = true;
                return outcome;
            }
            // 4. Plan and move.
            let path = match planner.compute_path() {
                Ok(p) => p,
                Err(e) => return fail(outcome, TrialFailure::Planner(ErrorChain(&e).to_string())),
            };
            let mut travelled = 0.0f32;
            for &next in &path.cells[1..] {
                let idx = world.index(next).expect("paths stay in the grid");
                let (dx, dy) = (next.x - robot.x, next.y - robot.y);
                let step = step_length_m(robot, next, res);
                if travelled + step > self.config.movement_per_replan_m || known[idx].is_nan() {
                    break;
                }
                travelled += step;
                outcome.cost_s += known[idx] as f64 * step as f64;
                outcome.distance_m += step as f64;
                yaw = (dy as f32).atan2(dx as f32);
                robot = next;
                outcome.path.push(next);
                if let Err(e) = planner.move_start(robot) {
                    return fail(outcome, TrialFailure::Planner(ErrorChain(&e).to_string()));
                }
            }
            if robot == query.goal {
                outcome.reached_goal = true;
                return outcome;
            }
        }
        fail(outcome, TrialFailure::IterationLimit)
    }
}
