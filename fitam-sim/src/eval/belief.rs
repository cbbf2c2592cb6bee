//! The far-field side of a trial: what a belief sees ([`BeliefView`]), the loop's three calls
//! into it ([`FarFieldBelief`]) and their error ([`BeliefError`]), and the two beliefs of the
//! evaluation — a predictor fused by the rolling Kalman grid ([`KalmanBelief`]) and a
//! most-recent-write overlay ([`MostRecentBelief`]).

use std::fmt;

use fitam_core::config::FusionConfig;
use fitam_core::kalman::LocalObservationError;
use fitam_core::{
    CellIndex, ConfigError, FarFieldError, KalmanGrid, Measurement, PolarGeometry, SwathError,
};

use super::farfield::{FarFieldPredictor, FrameContext, MostRecentFarField, PredictError};
use crate::planner::DStarLite;
use crate::world::World;

use fitam_core::MAP_WINDOW;

/// A step of the loop that calls into a [`FarFieldBelief`] (named in [`BeliefError::NotStarted`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BeliefStep {
    /// [`FarFieldBelief::frame`].
    Frame,
    /// [`FarFieldBelief::local`].
    Local,
    /// [`FarFieldBelief::changes`].
    Changes,
}

impl fmt::Display for BeliefStep {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            BeliefStep::Frame => "frame",
            BeliefStep::Local => "local observation",
            BeliefStep::Changes => "changes",
        })
    }
}

/// Why a far-field belief could not take a step of the loop (the trial then fails with
/// [`TrialFailure::Predictor`](super::TrialFailure::Predictor) and this error's message).
#[derive(Debug, thiserror::Error)]
pub enum BeliefError {
    /// A step came before [`FarFieldBelief::begin`] started the trial.
    #[error("{0} before begin")]
    NotStarted(BeliefStep),
    /// The far-field predictor failed on the frame.
    #[error(transparent)]
    Predict(#[from] PredictError),
    /// The Kalman grid could not start: its fusion configuration is invalid.
    #[error(transparent)]
    Fusion(#[from] ConfigError),
    /// A (slice, bin) of the frame has no swath (the frame's yaw or indices are invalid).
    #[error(transparent)]
    Swath(#[from] SwathError),
    /// The Kalman grid rejected a far-field measurement (not finite, negative variance, …).
    #[error(transparent)]
    Measurement(#[from] FarFieldError),
    /// The Kalman grid rejected a local observation (a cost that is not a valid cost).
    #[error(transparent)]
    LocalObservation(#[from] LocalObservationError),
    /// A belief implemented elsewhere failed (e.g. the sim-in-the-loop drive's IPC with a
    /// perception node); build it from a message or any error with `.into()` or
    /// [`BeliefError::other`].
    #[error("{0}")]
    Other(Box<dyn std::error::Error + Send + Sync>),
}

impl BeliefError {
    /// A failure of a belief implemented outside this crate, with its cause.
    pub fn other(cause: impl Into<Box<dyn std::error::Error + Send + Sync>>) -> Self {
        BeliefError::Other(cause.into())
    }
}

impl From<String> for BeliefError {
    fn from(message: String) -> Self {
        BeliefError::Other(message.into())
    }
}

impl From<&str> for BeliefError {
    fn from(message: &str) -> Self {
        BeliefError::Other(message.into())
    }
}

/// What a belief sees when it reports planning costs (step 3).
pub struct BeliefView<'a> {
    /// The world (for cell indices).
    pub world: &'a World,
    /// True cost of every locally observed cell, NaN elsewhere (world row-major).
    pub known: &'a [f32],
    /// The planner, for the costs it holds now.
    pub planner: &'a DStarLite,
    /// Floor of every planning cost (1 / robot max speed).
    pub min_cost: f32,
    /// Planning cost of a cell without a confident estimate.
    pub unknown_cost: f32,
}

impl BeliefView<'_> {
    /// Whether `cell` was observed locally (its planning cost is then its true cost).
    pub fn is_known(&self, cell: CellIndex) -> bool {
        self.world
            .index(cell)
            .is_some_and(|i| !self.known[i].is_nan())
    }
}

/// The far-field side of a trial, in the loop's three steps. [`KalmanBelief`] fuses in this
/// process; the sim-in-the-loop drive implements it over IPC with a perception node.
pub trait FarFieldBelief {
    /// A trial starts at `start`: forget everything.
    fn begin(&mut self, start: CellIndex) -> Result<(), BeliefError>;
    /// Step 1: the frame of this iteration.
    fn frame(&mut self, ctx: &FrameContext<'_>) -> Result<(), BeliefError>;
    /// Step 2: all that the local sensor observes this iteration, (cell, true cost).
    fn local(&mut self, observation: &[(CellIndex, f32)]) -> Result<(), BeliefError>;
    /// Step 3: pushes (cell, planning cost) for every cell not known locally whose far-field
    /// planning cost (confident mean or the unknown cost, floored at the minimum) differs
    /// from the planner's.
    fn changes(
        &mut self,
        view: &BeliefView<'_>,
        out: &mut Vec<(CellIndex, f32)>,
    ) -> Result<(), BeliefError>;
}

/// The evaluation's belief: a predictor's measurements fused into the rolling Kalman grid.
/// Planning costs are re-checked only where they may have changed: swath cells of the frame
/// and the cells shown as confident last time (they may have faded or left the window),
/// tracked as they change, never by diffing the map.
pub struct KalmanBelief<'p> {
    predictor: &'p dyn FarFieldPredictor,
    geometry: PolarGeometry,
    fusion: FusionConfig,
    grid: Option<Box<KalmanGrid<MAP_WINDOW, MAP_WINDOW>>>,
    /// Per world cell, the iteration that listed it as a candidate (deduplication).
    listed: Vec<u32>,
    iteration: u32,
    candidates: Vec<CellIndex>,
    confident: Vec<CellIndex>,
    measurements: Vec<Option<Measurement>>,
}

impl<'p> KalmanBelief<'p> {
    /// A belief fed by `predictor`.
    pub fn new(
        predictor: &'p dyn FarFieldPredictor,
        geometry: PolarGeometry,
        fusion: FusionConfig,
    ) -> Self {
        Self {
            predictor,
            geometry,
            fusion,
            grid: None,
            listed: Vec::new(),
            iteration: 0,
            candidates: Vec::new(),
            confident: Vec::new(),
            measurements: Vec::new(),
        }
    }

    fn list(
        listed: &mut [u32],
        iteration: u32,
        world: &World,
        c: CellIndex,
        out: &mut Vec<CellIndex>,
    ) {
        if let Some(idx) = world.index(c)
            && listed[idx] != iteration
        {
            listed[idx] = iteration;
            out.push(c);
        }
    }
}

impl FarFieldBelief for KalmanBelief<'_> {
    fn begin(&mut self, start: CellIndex) -> Result<(), BeliefError> {
        let half = MAP_WINDOW as i32 / 2;
        self.grid = Some(KalmanGrid::new_boxed(
            self.fusion,
            start.offset(-half, -half),
        )?);
        self.listed.clear();
        self.iteration = 0;
        self.candidates.clear();
        self.confident.clear();
        Ok(())
    }

    fn frame(&mut self, ctx: &FrameContext<'_>) -> Result<(), BeliefError> {
        let grid = self
            .grid
            .as_deref_mut()
            .ok_or(BeliefError::NotStarted(BeliefStep::Frame))?;
        if self.listed.len() != ctx.world.width * ctx.world.height {
            self.listed = vec![u32::MAX; ctx.world.width * ctx.world.height];
        }
        self.iteration += 1;
        self.candidates.clear();
        grid.follow(ctx.robot);
        // A predictor with its own frame (another camera, bins or classes) sees it.
        let own;
        let (ctx, geometry) = match self.predictor.frame() {
            Some(f) => {
                own = FrameContext {
                    left_yaw: f.left_yaw(ctx),
                    geometry: &f.geometry,
                    config: &f.config,
                    ..*ctx
                };
                (&own, &f.geometry)
            }
            None => (ctx, &self.geometry),
        };
        self.predictor.predict(ctx, &mut self.measurements)?;
        let b = geometry.bin_count();
        for (i, m) in self.measurements.iter().enumerate() {
            let Some(m) = m else { continue };
            let swath = geometry.swath(ctx.robot, ctx.left_yaw, i / b, i % b)?;
            grid.observe_swath(&swath, *m)?;
            for c in swath.cells() {
                Self::list(
                    &mut self.listed,
                    self.iteration,
                    ctx.world,
                    c,
                    &mut self.candidates,
                );
            }
        }
        grid.process_noise_step();
        for &c in &self.confident {
            Self::list(
                &mut self.listed,
                self.iteration,
                ctx.world,
                c,
                &mut self.candidates,
            );
        }
        Ok(())
    }

    fn local(&mut self, observation: &[(CellIndex, f32)]) -> Result<(), BeliefError> {
        let grid = self
            .grid
            .as_deref_mut()
            .ok_or(BeliefError::NotStarted(BeliefStep::Local))?;
        for &(c, cost) in observation {
            grid.observe_local(c, cost)?;
        }
        Ok(())
    }

    fn changes(
        &mut self,
        view: &BeliefView<'_>,
        out: &mut Vec<(CellIndex, f32)>,
    ) -> Result<(), BeliefError> {
        let grid = self
            .grid
            .as_deref()
            .ok_or(BeliefError::NotStarted(BeliefStep::Changes))?;
        self.confident.clear();
        for &c in &self.candidates {
            if view.is_known(c) {
                continue;
            }
            let cost = match grid.estimate(c) {
                Some(e) if grid.is_confident(&e) => {
                    self.confident.push(c);
                    e.mean.max(view.min_cost)
                }
                _ => view.unknown_cost,
            };
            if view.planner.cost(c) != cost {
                out.push((c, cost));
            }
        }
        Ok(())
    }
}

/// The belief of a most-recent method: a cost overlay in which the newest write of a cell
/// wins (NaN = never written), cells observed locally never written. Only this frame's writes
/// can change a planning cost, so only they are re-checked.
pub struct MostRecentBelief<'p> {
    method: &'p dyn MostRecentFarField,
    /// Far-field cost per world cell, NaN where nothing was written.
    overlay: Vec<f32>,
    /// Per world cell, whether the local sensor has observed it.
    local: Vec<bool>,
    width: usize,
    height: usize,
    /// Per world cell, the iteration that listed it as a candidate (deduplication).
    listed: Vec<u32>,
    iteration: u32,
    writes: Vec<(CellIndex, f32)>,
    candidates: Vec<CellIndex>,
}

impl<'p> MostRecentBelief<'p> {
    /// A belief fed by `method`.
    pub fn new(method: &'p dyn MostRecentFarField) -> Self {
        Self {
            method,
            overlay: Vec::new(),
            local: Vec::new(),
            width: 0,
            height: 0,
            listed: Vec::new(),
            iteration: 0,
            writes: Vec::new(),
            candidates: Vec::new(),
        }
    }

    fn index(&self, c: CellIndex) -> Option<usize> {
        crate::row_major_index(self.width, self.height, c)
    }
}

impl FarFieldBelief for MostRecentBelief<'_> {
    fn begin(&mut self, _start: CellIndex) -> Result<(), BeliefError> {
        self.overlay.clear();
        self.local.clear();
        self.listed.clear();
        self.candidates.clear();
        self.iteration = 0;
        Ok(())
    }

    fn frame(&mut self, ctx: &FrameContext<'_>) -> Result<(), BeliefError> {
        let n = ctx.world.width * ctx.world.height;
        if self.overlay.len() != n {
            (self.width, self.height) = (ctx.world.width, ctx.world.height);
            self.overlay = vec![f32::NAN; n];
            self.local = vec![false; n];
            self.listed = vec![u32::MAX; n];
        }
        self.iteration += 1;
        self.candidates.clear();
        let local = &self.local;
        let (w, h) = (self.width, self.height);
        let is_local = |c: CellIndex| crate::row_major_index(w, h, c).is_some_and(|i| local[i]);
        self.method.observe(ctx, &is_local, &mut self.writes)?;
        for i in 0..self.writes.len() {
            let (c, cost) = self.writes[i];
            let Some(idx) = self.index(c) else { continue };
            if self.local[idx] || !cost.is_finite() {
                continue;
            }
            self.overlay[idx] = cost;
            if self.listed[idx] != self.iteration {
                self.listed[idx] = self.iteration;
                self.candidates.push(c);
            }
        }
        Ok(())
    }

    fn local(&mut self, observation: &[(CellIndex, f32)]) -> Result<(), BeliefError> {
        for &(c, _) in observation {
            if let Some(idx) = self.index(c) {
                self.local[idx] = true;
            }
        }
        Ok(())
    }

    fn changes(
        &mut self,
        view: &BeliefView<'_>,
        out: &mut Vec<(CellIndex, f32)>,
    ) -> Result<(), BeliefError> {
        for &c in &self.candidates {
            if view.is_known(c) {
                continue;
            }
            let Some(idx) = self.index(c) else { continue };
            let v = self.overlay[idx];
            let cost = if v.is_nan() {
                view.unknown_cost
            } else {
                v.max(view.min_cost)
            };
            if view.planner.cost(c) != cost {
                out.push((c, cost));
            }
        }
        Ok(())
    }
}
