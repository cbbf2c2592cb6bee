//! The far-field side of a trial: what a belief sees ([`BeliefView`]), the loop's three calls
//! into it ([`FarFieldBelief`]) and their error ([`BeliefError`]), and the two beliefs of the
//! evaluation — a predictor fused by the Kalman grid ([`KalmanBelief`]) and a most-recent-write
//! overlay ([`MostRecentBelief`]) — which remember the same part of the map
//! ([`FarFieldMemory`]).

use std::collections::HashMap;
use std::fmt;

use fitam_core::config::FusionConfig;
use fitam_core::kalman::LocalObservationError;
use fitam_core::{
    CellEstimate, CellIndex, ConfigError, FarFieldError, KalmanGrid, Measurement, PolarGeometry,
    Swath, SwathError,
};
use serde::{Deserialize, Serialize};

use super::farfield::{FarFieldPredictor, FrameContext, MostRecentFarField, PredictError};
use crate::planner::DStarLite;
use crate::world::World;

use fitam_core::MAP_WINDOW;

/// What a far-field belief remembers during a trial: the same for every method, so that the
/// methods differ in what they predict, not in how long they remember it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FarFieldMemory {
    /// The robot's rolling map (default): [`MAP_WINDOW`]² cells (512 m at 1 m cells) around
    /// the robot, re-centred on it when it strays more than a quarter window from the centre
    /// ([`KalmanGrid::follow`]), so that far-field beliefs more than 256–384 cells behind it
    /// are forgotten (their cells go back to the unknown cost). This is what the perception
    /// node on the robot keeps and publishes, and it bounds a trial's belief to the window
    /// whatever the world's size.
    #[default]
    Window,
    /// Every far-field belief for the whole trial (the reference's evaluation, whose beliefs
    /// span the whole map). The Kalman grid is kept in window-sized tiles made as the robot
    /// first sees them (a tile made late starts with the process noise of every step before,
    /// as if it had been there from the start).
    WholeMap,
}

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
    /// What the belief holds for `cell` now, (mean cost s/m, variance; NaN where the method
    /// has none), for recordings; None where it holds nothing for the cell, or keeps its
    /// belief elsewhere (the default).
    fn estimate(&self, cell: CellIndex) -> Option<(f32, f32)> {
        let _ = cell;
        None
    }
}

type Grid = KalmanGrid<MAP_WINDOW, MAP_WINDOW>;

/// A Kalman belief over the whole map, in [`MAP_WINDOW`]-sized tiles that never move
/// ([`FarFieldMemory::WholeMap`]). Each cell lives in exactly one tile and sees exactly the
/// updates it would in one grid spanning the map.
struct Tiles {
    fusion: FusionConfig,
    /// By tile coordinates (cell coordinates divided by the tile size, rounded down), made
    /// when first written.
    tiles: HashMap<(i32, i32), Box<Grid>>,
    /// Process-noise steps taken so far (a new tile catches up on them).
    steps: u32,
}

impl Tiles {
    const SIZE: i32 = MAP_WINDOW as i32;

    fn new(fusion: FusionConfig) -> Self {
        Self {
            fusion,
            tiles: HashMap::new(),
            steps: 0,
        }
    }

    fn key(cell: CellIndex) -> (i32, i32) {
        (cell.x.div_euclid(Self::SIZE), cell.y.div_euclid(Self::SIZE))
    }

    fn get(&self, cell: CellIndex) -> Option<&Grid> {
        self.tiles.get(&Self::key(cell)).map(Box::as_ref)
    }

    /// The tile `key`, made (with the process noise of every step so far) if missing.
    fn make(&mut self, key: (i32, i32)) -> Result<&mut Grid, ConfigError> {
        use std::collections::hash_map::Entry;
        Ok(match self.tiles.entry(key) {
            Entry::Occupied(e) => e.into_mut(),
            Entry::Vacant(e) => {
                let origin = CellIndex::new(key.0 * Self::SIZE, key.1 * Self::SIZE);
                let mut grid = Grid::new_boxed(self.fusion, origin)?;
                for _ in 0..self.steps {
                    grid.process_noise_step();
                }
                e.insert(grid)
            }
        })
    }

    fn observe_swath(&mut self, swath: &Swath, m: Measurement) -> Result<(), BeliefError> {
        // The tiles the swath's rows touch; each clips the swath to itself.
        let (mut lo, mut hi) = ((i32::MAX, i32::MAX), (i32::MIN, i32::MIN));
        for run in swath.runs() {
            if run.x_end > run.x_start {
                lo = (lo.0.min(run.x_start), lo.1.min(run.y));
                hi = (hi.0.max(run.x_end - 1), hi.1.max(run.y));
            }
        }
        if lo.0 > hi.0 {
            return Ok(());
        }
        let (k0, k1) = (
            Self::key(CellIndex::new(lo.0, lo.1)),
            Self::key(CellIndex::new(hi.0, hi.1)),
        );
        for ty in k0.1..=k1.1 {
            for tx in k0.0..=k1.0 {
                self.make((tx, ty))?.observe_swath(swath, m)?;
            }
        }
        Ok(())
    }

    fn observe_local(&mut self, cell: CellIndex, cost: f32) -> Result<(), BeliefError> {
        self.make(Self::key(cell))?.observe_local(cell, cost)?;
        Ok(())
    }

    fn process_noise_step(&mut self) {
        self.steps += 1;
        for tile in self.tiles.values_mut() {
            tile.process_noise_step();
        }
    }
}

/// The candidates of one iteration, each listed once: stamps kept per slot of a window-sized
/// ring (cell (x, y) in slot (x mod W, y mod H), W × H the window or the world where it is
/// smaller, rounded up to powers of two so that the slot is a mask rather than two divisions,
/// and so that the lookups of a frame's swaths stay in a few megabytes rather than spread over
/// a world-sized array), with the rare second cell of a slot (cells a window apart) in a set.
struct Listed {
    /// The iteration being listed.
    iteration: u32,
    /// The ring's columns and rows.
    width: usize,
    height: usize,
    /// Per slot: the iteration that last listed a cell there, and that cell.
    slots: Vec<(u32, CellIndex)>,
    /// Cells listed this iteration whose slot another cell took first.
    more: std::collections::HashSet<CellIndex>,
}

impl Listed {
    fn new() -> Self {
        Self {
            iteration: 0,
            width: 0,
            height: 0,
            slots: Vec::new(),
            more: std::collections::HashSet::new(),
        }
    }

    /// Forgets everything (a new trial).
    fn reset(&mut self) {
        self.iteration = 0;
        self.slots.clear();
        self.more.clear();
    }

    /// Starts a new iteration on `world`: nothing is listed.
    fn next(&mut self, world: &World) {
        let (w, h) = (
            world.width.clamp(1, MAP_WINDOW).next_power_of_two(),
            world.height.clamp(1, MAP_WINDOW).next_power_of_two(),
        );
        if self.slots.is_empty()
            || self.iteration == u32::MAX
            || (w, h) != (self.width, self.height)
        {
            (self.width, self.height) = (w, h);
            self.slots = vec![(0, CellIndex::new(0, 0)); w * h];
            self.iteration = 0;
        }
        self.iteration += 1;
        self.more.clear();
    }

    /// Lists `c` (a cell of `world`; others are never listed): true the first time this
    /// iteration.
    #[inline]
    fn insert(&mut self, world: &World, c: CellIndex) -> bool {
        if world.index(c).is_none() {
            return false;
        }
        // A cell of the world has non-negative coordinates; the ring's sides are powers of two.
        let (x, y) = (
            c.x as usize & (self.width - 1),
            c.y as usize & (self.height - 1),
        );
        let slot = &mut self.slots[y * self.width + x];
        if slot.0 != self.iteration {
            *slot = (self.iteration, c);
            true
        } else if slot.1 == c {
            false
        } else {
            self.more.insert(c)
        }
    }
}

/// Where a [`KalmanBelief`] keeps its grid ([`FarFieldMemory`]).
enum Store {
    Window(Box<Grid>),
    Tiles(Tiles),
}

impl Store {
    fn estimate(&self, c: CellIndex) -> Option<(CellEstimate, bool)> {
        let grid = match self {
            Store::Window(g) => g.as_ref(),
            Store::Tiles(t) => t.get(c)?,
        };
        grid.estimate(c).map(|e| (e, grid.is_confident(&e)))
    }
}

/// The evaluation's belief: a predictor's measurements fused into the Kalman grid (the robot's
/// rolling window, or the whole map: [`FarFieldMemory`]). Planning costs are re-checked only
/// where they may have changed: swath cells of the frame and the cells shown as confident last
/// time (they may have faded or left the window), tracked as they change, never by diffing the
/// map.
pub struct KalmanBelief<'p> {
    predictor: &'p dyn FarFieldPredictor,
    geometry: PolarGeometry,
    fusion: FusionConfig,
    memory: FarFieldMemory,
    store: Option<Store>,
    /// The window's storage, kept between trials so that a new trial resets it in place.
    spare: Option<Box<Grid>>,
    /// This iteration's candidates, each listed once.
    listed: Listed,
    candidates: Vec<CellIndex>,
    confident: Vec<CellIndex>,
    measurements: Vec<Option<Measurement>>,
}

impl<'p> KalmanBelief<'p> {
    /// A belief fed by `predictor`, remembering the robot's window
    /// ([`FarFieldMemory::Window`]; see [`KalmanBelief::with_memory`]).
    pub fn new(
        predictor: &'p dyn FarFieldPredictor,
        geometry: PolarGeometry,
        fusion: FusionConfig,
    ) -> Self {
        Self {
            predictor,
            geometry,
            fusion,
            memory: FarFieldMemory::Window,
            store: None,
            spare: None,
            listed: Listed::new(),
            candidates: Vec::new(),
            confident: Vec::new(),
            measurements: Vec::new(),
        }
    }

    /// The same belief remembering `memory` (from the next [`FarFieldBelief::begin`]).
    pub fn with_memory(mut self, memory: FarFieldMemory) -> Self {
        self.memory = memory;
        self
    }
}

impl FarFieldBelief for KalmanBelief<'_> {
    fn begin(&mut self, start: CellIndex) -> Result<(), BeliefError> {
        if let Some(Store::Window(g)) = self.store.take() {
            self.spare = Some(g);
        }
        self.store = Some(match self.memory {
            FarFieldMemory::Window => {
                let half = MAP_WINDOW as i32 / 2;
                let origin = start.offset(-half, -half);
                Store::Window(match self.spare.take() {
                    Some(mut g) => {
                        g.reset(self.fusion, origin)?;
                        g
                    }
                    None => Grid::new_boxed(self.fusion, origin)?,
                })
            }
            FarFieldMemory::WholeMap => {
                self.fusion.validate()?;
                Store::Tiles(Tiles::new(self.fusion))
            }
        });
        self.listed.reset();
        self.candidates.clear();
        self.confident.clear();
        Ok(())
    }

    fn frame(&mut self, ctx: &FrameContext<'_>) -> Result<(), BeliefError> {
        let store = self
            .store
            .as_mut()
            .ok_or(BeliefError::NotStarted(BeliefStep::Frame))?;
        self.listed.next(ctx.world);
        self.candidates.clear();
        if let Store::Window(grid) = store {
            grid.follow(ctx.robot);
        }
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
            match store {
                Store::Window(grid) => {
                    grid.observe_swath(&swath, *m)?;
                }
                Store::Tiles(tiles) => tiles.observe_swath(&swath, *m)?,
            }
            for c in swath.cells() {
                if self.listed.insert(ctx.world, c) {
                    self.candidates.push(c);
                }
            }
        }
        match store {
            Store::Window(grid) => grid.process_noise_step(),
            Store::Tiles(tiles) => tiles.process_noise_step(),
        }
        for &c in &self.confident {
            if self.listed.insert(ctx.world, c) {
                self.candidates.push(c);
            }
        }
        Ok(())
    }

    fn local(&mut self, observation: &[(CellIndex, f32)]) -> Result<(), BeliefError> {
        match self.store.as_mut() {
            Some(Store::Window(grid)) => {
                for &(c, cost) in observation {
                    grid.observe_local(c, cost)?;
                }
            }
            Some(Store::Tiles(tiles)) => {
                for &(c, cost) in observation {
                    tiles.observe_local(c, cost)?;
                }
            }
            None => return Err(BeliefError::NotStarted(BeliefStep::Local)),
        }
        Ok(())
    }

    fn changes(
        &mut self,
        view: &BeliefView<'_>,
        out: &mut Vec<(CellIndex, f32)>,
    ) -> Result<(), BeliefError> {
        let store = self
            .store
            .as_ref()
            .ok_or(BeliefError::NotStarted(BeliefStep::Changes))?;
        self.confident.clear();
        for &c in &self.candidates {
            if view.is_known(c) {
                continue;
            }
            let cost = match store.estimate(c) {
                Some((e, true)) => {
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

    fn estimate(&self, cell: CellIndex) -> Option<(f32, f32)> {
        let (e, _) = self.store.as_ref()?.estimate(cell)?;
        Some((e.mean, e.variance))
    }
}

/// A most-recent overlay's storage ([`FarFieldMemory`]): far-field costs, NaN where nothing
/// is remembered.
enum Overlay {
    /// Per world cell (row-major).
    WholeMap(Vec<f32>),
    /// The robot's rolling window: slot (x mod W, y mod W) holds the cell of the window with
    /// those residues, exactly as [`KalmanGrid`] keeps its cells, and moves as its
    /// [`KalmanGrid::follow`] does.
    Window {
        /// World cell at the window's south-west corner.
        origin: CellIndex,
        slots: Vec<f32>,
    },
}

const WINDOW: i32 = MAP_WINDOW as i32;

impl Overlay {
    fn window_slot(origin: CellIndex, c: CellIndex) -> Option<usize> {
        let (dx, dy) = (c.x.wrapping_sub(origin.x), c.y.wrapping_sub(origin.y));
        ((0..WINDOW).contains(&dx) && (0..WINDOW).contains(&dy))
            .then(|| c.y.rem_euclid(WINDOW) as usize * MAP_WINDOW + c.x.rem_euclid(WINDOW) as usize)
    }

    /// Where `c` is kept (None: outside the world or the window).
    fn slot(&self, width: usize, height: usize, c: CellIndex) -> Option<usize> {
        match self {
            Overlay::WholeMap(_) => crate::row_major_index(width, height, c),
            Overlay::Window { origin, .. } => Self::window_slot(*origin, c),
        }
    }

    fn values(&mut self) -> &mut [f32] {
        match self {
            Overlay::WholeMap(v) | Overlay::Window { slots: v, .. } => v,
        }
    }

    /// Keeps the robot at `robot` inside the window ([`KalmanGrid::follow`]'s rule: re-centred
    /// when more than a quarter window from the centre), forgetting what leaves it; pushes the
    /// world cells forgotten to `forgotten`. A no-op for the whole map.
    fn follow(&mut self, robot: CellIndex, forgotten: &mut Vec<CellIndex>) {
        let Overlay::Window { origin, slots } = self else {
            return;
        };
        let centre = origin.offset(WINDOW / 2, WINDOW / 2);
        if (robot.x - centre.x).abs() <= WINDOW / 4 && (robot.y - centre.y).abs() <= WINDOW / 4 {
            return;
        }
        let old = *origin;
        *origin = robot.offset(-(WINDOW / 2), -(WINDOW / 2));
        // The world cell each slot held in the old window; forgotten if the new one lacks it.
        let (ox, oy) = (old.x.rem_euclid(WINDOW), old.y.rem_euclid(WINDOW));
        for (i, v) in slots.iter_mut().enumerate() {
            if v.is_nan() {
                continue;
            }
            let (sx, sy) = ((i % MAP_WINDOW) as i32, (i / MAP_WINDOW) as i32);
            let cell = CellIndex::new(
                old.x + (sx - ox).rem_euclid(WINDOW),
                old.y + (sy - oy).rem_euclid(WINDOW),
            );
            if Self::window_slot(*origin, cell).is_none() {
                *v = f32::NAN;
                forgotten.push(cell);
            }
        }
    }
}

/// The belief of a most-recent method: a cost overlay in which the newest write of a cell
/// wins (NaN = never written), cells observed locally never written, over the robot's window
/// or the whole map ([`FarFieldMemory`]). Only this frame's writes, and the cells the window
/// forgets, can change a planning cost, so only they are re-checked.
pub struct MostRecentBelief<'p> {
    method: &'p dyn MostRecentFarField,
    memory: FarFieldMemory,
    overlay: Option<Overlay>,
    /// Per world cell, whether the local sensor has observed it.
    local: Vec<bool>,
    width: usize,
    height: usize,
    /// This iteration's candidates, each listed once.
    listed: Listed,
    writes: Vec<(CellIndex, f32)>,
    forgotten: Vec<CellIndex>,
    candidates: Vec<CellIndex>,
    /// Where the window starts at the next frame (set by `begin`).
    start: CellIndex,
}

impl<'p> MostRecentBelief<'p> {
    /// A belief fed by `method`, remembering the robot's window
    /// ([`FarFieldMemory::Window`]; see [`MostRecentBelief::with_memory`]).
    pub fn new(method: &'p dyn MostRecentFarField) -> Self {
        Self {
            method,
            memory: FarFieldMemory::Window,
            overlay: None,
            local: Vec::new(),
            width: 0,
            height: 0,
            listed: Listed::new(),
            writes: Vec::new(),
            forgotten: Vec::new(),
            candidates: Vec::new(),
            start: CellIndex::new(0, 0),
        }
    }

    /// The same belief remembering `memory` (from the next [`FarFieldBelief::begin`]).
    pub fn with_memory(mut self, memory: FarFieldMemory) -> Self {
        self.memory = memory;
        self
    }

    fn index(&self, c: CellIndex) -> Option<usize> {
        crate::row_major_index(self.width, self.height, c)
    }
}

impl FarFieldBelief for MostRecentBelief<'_> {
    fn begin(&mut self, start: CellIndex) -> Result<(), BeliefError> {
        self.overlay = None;
        self.local.clear();
        self.listed.reset();
        self.candidates.clear();
        self.start = start;
        Ok(())
    }

    fn frame(&mut self, ctx: &FrameContext<'_>) -> Result<(), BeliefError> {
        let n = ctx.world.width * ctx.world.height;
        if self.local.len() != n || self.overlay.is_none() {
            (self.width, self.height) = (ctx.world.width, ctx.world.height);
            self.local = vec![false; n];
            self.overlay = Some(match self.memory {
                FarFieldMemory::WholeMap => Overlay::WholeMap(vec![f32::NAN; n]),
                FarFieldMemory::Window => Overlay::Window {
                    origin: self.start.offset(-(WINDOW / 2), -(WINDOW / 2)),
                    slots: vec![f32::NAN; MAP_WINDOW * MAP_WINDOW],
                },
            });
        }
        self.listed.next(ctx.world);
        self.candidates.clear();
        let mut forgotten = std::mem::take(&mut self.forgotten);
        forgotten.clear();
        self.overlay
            .as_mut()
            .expect("made above")
            .follow(ctx.robot, &mut forgotten);
        for &c in &forgotten {
            if self.listed.insert(ctx.world, c) {
                self.candidates.push(c);
            }
        }
        self.forgotten = forgotten;
        let local = &self.local;
        let (w, h) = (self.width, self.height);
        let is_local = |c: CellIndex| crate::row_major_index(w, h, c).is_some_and(|i| local[i]);
        self.method.observe(ctx, &is_local, &mut self.writes)?;
        let overlay = self.overlay.as_mut().expect("made above");
        for i in 0..self.writes.len() {
            let (c, cost) = self.writes[i];
            let Some(idx) = crate::row_major_index(w, h, c) else {
                continue;
            };
            if self.local[idx] || !cost.is_finite() {
                continue;
            }
            // A write outside the window is dropped, as the Kalman grid drops it.
            let Some(slot) = overlay.slot(w, h, c) else {
                continue;
            };
            overlay.values()[slot] = cost;
            if self.listed.insert(ctx.world, c) {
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
        let Some(overlay) = self.overlay.as_mut() else {
            return Ok(());
        };
        for &c in &self.candidates {
            if view.is_known(c) {
                continue;
            }
            let v = match overlay.slot(self.width, self.height, c) {
                Some(slot) => overlay.values()[slot],
                None => f32::NAN,
            };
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

    fn estimate(&self, cell: CellIndex) -> Option<(f32, f32)> {
        let overlay = self.overlay.as_ref()?;
        let slot = overlay.slot(self.width, self.height, cell)?;
        let v = match overlay {
            Overlay::WholeMap(v) | Overlay::Window { slots: v, .. } => v[slot],
        };
        // Most recent wins: a cost without a variance.
        (!v.is_nan()).then_some((v, f32::NAN))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planner::{CostGrid, SearchBudget};
    use crate::world::LandCover;
    use fitam_core::Pose;
    use fitam_core::config::FitamConfig;

    struct Constant;

    impl FarFieldPredictor for Constant {
        fn name(&self) -> &str {
            "constant"
        }
        fn predict(
            &self,
            ctx: &FrameContext<'_>,
            out: &mut Vec<Option<Measurement>>,
        ) -> Result<(), PredictError> {
            out.clear();
            let (k, b) = (ctx.geometry.slice_count(), ctx.geometry.bin_count());
            for i in 0..k * b {
                // Different per (slice, bin) and per frame, so order and tiles matter.
                let cost = 0.3 + 0.1 * (i % 7) as f32 + 0.01 * (ctx.frame_seed % 5) as f32;
                out.push(Some(Measurement {
                    cost,
                    variance: 0.05 + 0.01 * (i % 3) as f32,
                    class: 1,
                }));
            }
            Ok(())
        }
    }

    /// Writes `cost` over a 3 × 3 block 60 cells east of the robot while the robot is west of
    /// x = 100, nothing afterwards.
    struct EastWriter;

    impl MostRecentFarField for EastWriter {
        fn name(&self) -> &str {
            "east"
        }
        fn observe(
            &self,
            ctx: &FrameContext<'_>,
            is_local: &dyn Fn(CellIndex) -> bool,
            out: &mut Vec<(CellIndex, f32)>,
        ) -> Result<(), PredictError> {
            out.clear();
            if ctx.robot.x < 100 {
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        let c = ctx.robot.offset(60 + dx, dy);
                        if !is_local(c) {
                            out.push((c, 2.0));
                        }
                    }
                }
            }
            Ok(())
        }
    }

    struct Rig {
        world: World,
        config: FitamConfig,
        geometry: PolarGeometry,
        planner: DStarLite,
        known: Vec<f32>,
    }

    impl Rig {
        fn new(width: usize, height: usize) -> Self {
            let world = World::filled(width, height, 1.0, LandCover::Grass);
            let config = FitamConfig::default();
            let geometry = PolarGeometry::new(&config.polar, 1.0).unwrap();
            let grid = CostGrid::filled(width, height, 1.0, 0.2, 1.0).unwrap();
            let planner = DStarLite::new(
                grid,
                CellIndex::new(1, 1),
                CellIndex::new(width as i32 - 2, height as i32 - 2),
                SearchBudget::UNLIMITED,
            )
            .unwrap();
            Self {
                known: vec![f32::NAN; width * height],
                world,
                config,
                geometry,
                planner,
            }
        }

        /// One frame at `robot` and its changes, applied to the planner; returns them.
        fn step(
            &mut self,
            belief: &mut dyn FarFieldBelief,
            robot: CellIndex,
            seed: u64,
        ) -> Vec<(CellIndex, f32)> {
            let ctx = FrameContext {
                world: &self.world,
                pose: Pose::new(robot.x as f32, robot.y as f32, 0.0),
                robot,
                left_yaw: 0.3 * seed as f32,
                geometry: &self.geometry,
                config: &self.config,
                frame_seed: seed,
                scene: None,
            };
            belief.frame(&ctx).unwrap();
            belief.local(&[]).unwrap();
            let view = BeliefView {
                world: &self.world,
                known: &self.known,
                planner: &self.planner,
                min_cost: 0.2,
                unknown_cost: 1.0,
            };
            let mut out = Vec::new();
            belief.changes(&view, &mut out).unwrap();
            self.planner.update_cells(out.iter().copied()).unwrap();
            out
        }
    }

    #[test]
    fn the_window_forgets_what_the_whole_map_keeps_for_both_methods() {
        let a = CellIndex::new(110, 50); // 60 m east of the first pose
        for memory in [FarFieldMemory::Window, FarFieldMemory::WholeMap] {
            let mut rig = Rig::new(1400, 100);
            let geometry = rig.geometry.clone();
            let mut kalman =
                KalmanBelief::new(&Constant, geometry, rig.config.fusion).with_memory(memory);
            let mut recent = MostRecentBelief::new(&EastWriter).with_memory(memory);
            for belief in [
                &mut kalman as &mut dyn FarFieldBelief,
                &mut recent as &mut dyn FarFieldBelief,
            ] {
                let mut rig = Rig::new(1400, 100);
                belief.begin(CellIndex::new(50, 50)).unwrap();
                let first = rig.step(belief, CellIndex::new(50, 50), 1);
                let written = rig.planner.cost(a);
                assert!(first.iter().any(|&(c, _)| c == a), "{memory:?}");
                assert_ne!(written, 1.0);
                // 400 m east: the window re-centres and `a` leaves it.
                let later = rig.step(belief, CellIndex::new(450, 50), 2);
                match memory {
                    FarFieldMemory::Window => {
                        assert!(later.contains(&(a, 1.0)), "{memory:?}");
                        assert_eq!(rig.planner.cost(a), 1.0);
                    }
                    FarFieldMemory::WholeMap => {
                        assert!(later.iter().all(|&(c, _)| c != a), "{memory:?}");
                        assert_eq!(rig.planner.cost(a), written);
                    }
                }
            }
            rig.planner.compute_path().unwrap();
        }
    }

    #[test]
    fn candidates_are_listed_once_even_a_window_apart() {
        let world = World::filled(1300, 700, 1.0, LandCover::Grass);
        let mut listed = Listed::new();
        for _ in 0..3 {
            listed.next(&world);
            let w = MAP_WINDOW as i32;
            let cells = [
                CellIndex::new(5, 7),
                CellIndex::new(5 + w, 7),
                CellIndex::new(5 + 2 * w, 7 + w),
                CellIndex::new(6, 7),
            ];
            for c in cells {
                assert!(listed.insert(&world, c), "{c:?}");
            }
            for c in cells {
                assert!(!listed.insert(&world, c), "{c:?} twice");
            }
            assert!(
                !listed.insert(&world, CellIndex::new(-1, 3)),
                "outside the world"
            );
        }
        // A world smaller than the window: a slot per cell (its sides rounded up to powers of
        // two), every cell listed once.
        let small = World::filled(40, 30, 1.0, LandCover::Grass);
        listed.next(&small);
        assert_eq!(listed.slots.len(), 64 * 32);
        for y in 0..30 {
            for x in 0..40 {
                assert!(listed.insert(&small, CellIndex::new(x, y)));
            }
        }
        assert!(listed.more.is_empty());
        assert!(!listed.insert(&small, CellIndex::new(39, 29)));
    }

    /// The whole-map tiles hold exactly what one grid spanning the map would (every cell,
    /// bit for bit), whatever tiles the swaths cross and whenever a tile is made.
    #[test]
    fn whole_map_tiles_match_one_big_grid() {
        const BIG: usize = 3 * MAP_WINDOW;
        let rig = Rig::new(BIG, BIG);
        let fusion = rig.config.fusion;
        let mut tiles = Tiles::new(fusion);
        let mut big = KalmanGrid::<BIG, BIG>::new_boxed(fusion, CellIndex::new(0, 0)).unwrap();
        let mut ms = Vec::new();
        let poses = [
            (500, 500),
            (520, 530),
            (1000, 200),
            (1030, 1030),
            (60, 1400),
            (511, 1023),
            (1500, 10),
        ];
        for (step, &(x, y)) in poses.iter().enumerate() {
            let robot = CellIndex::new(x, y);
            let ctx = FrameContext {
                world: &rig.world,
                pose: Pose::new(x as f32, y as f32, 0.0),
                robot,
                left_yaw: 0.7 * step as f32,
                geometry: &rig.geometry,
                config: &rig.config,
                frame_seed: step as u64,
                scene: None,
            };
            Constant.predict(&ctx, &mut ms).unwrap();
            let b = rig.geometry.bin_count();
            for (i, m) in ms.iter().enumerate() {
                let swath = rig
                    .geometry
                    .swath(robot, ctx.left_yaw, i / b, i % b)
                    .unwrap();
                tiles.observe_swath(&swath, m.unwrap()).unwrap();
                big.observe_swath(&swath, m.unwrap()).unwrap();
            }
            for d in 0..30 {
                let c = robot.offset(d, -d);
                tiles.observe_local(c, 0.25).unwrap();
                big.observe_local(c, 0.25).unwrap();
            }
            tiles.process_noise_step();
            big.process_noise_step();
        }
        assert!(tiles.tiles.len() > 4, "the swaths cross several tiles");
        let (mut seen, mut differ) = (0, 0);
        big.for_each_cell(|c, e| {
            let t = tiles.get(c).map(|g| g.estimate(c).unwrap());
            // A tile never made holds the initial belief plus the noise of every step.
            let t = t.unwrap_or(CellEstimate {
                mean: fusion.initial_mean,
                variance: fusion.initial_variance + fusion.process_noise * tiles.steps as f32,
                local: false,
            });
            seen += 1;
            if (t.mean.to_bits(), t.variance.to_bits(), t.local)
                != (e.mean.to_bits(), e.variance.to_bits(), e.local)
            {
                differ += 1;
            }
        });
        assert_eq!((seen, differ), (BIG * BIG, 0));
    }
}
