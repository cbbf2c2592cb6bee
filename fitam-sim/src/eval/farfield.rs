//! Far-field predictors plugged into the sense–plan–act loop, and the ground-truth one.

use fitam_core::config::FitamConfig;
use fitam_core::label::{CellObservation, FrameLabelError, LocalCostmap, label_frame};
use fitam_core::{CellIndex, Measurement, PolarGeometry, Pose};

use crate::render::Scene;
use crate::world::World;

/// What a far-field predictor sees at one observation.
pub struct FrameContext<'a> {
    /// The world (a predictor that renders images renders them from it; the ground-truth
    /// predictor reads its costs).
    pub world: &'a World,
    /// Robot pose (its cell centre and heading).
    pub pose: Pose,
    /// Robot cell.
    pub robot: CellIndex,
    /// Yaw of the frame's left edge (slice 0 starts here, slices run clockwise).
    pub left_yaw: f32,
    /// Polar geometry of the configuration.
    pub geometry: &'a PolarGeometry,
    /// The far-field configuration.
    pub config: &'a FitamConfig,
    /// Seed for anything random in this frame (rendering jitter, …).
    pub frame_seed: u64,
    /// The world prepared for rendering, for predictors that see images
    /// ([`FarFieldPredictor::needs_scene`]).
    pub scene: Option<&'a Scene>,
}

/// Why a far-field predictor (or most-recent method) failed on a frame: the predictor's name
/// and the cause, typed where this crate knows it ([`GroundTruthError`]) and boxed for
/// predictors implemented elsewhere (a message or any error converts with `.into()`).
#[derive(Debug, thiserror::Error)]
#[error("far-field predictor `{predictor}`")]
pub struct PredictError {
    /// Predictor name.
    pub predictor: String,
    /// What went wrong.
    pub source: Box<dyn std::error::Error + Send + Sync>,
}

impl PredictError {
    /// `predictor` failed because of `source` (an error, or a message).
    pub fn new(
        predictor: &str,
        source: impl Into<Box<dyn std::error::Error + Send + Sync>>,
    ) -> Self {
        Self {
            predictor: predictor.into(),
            source: source.into(),
        }
    }
}

/// Why the ground-truth predictor could not label a frame (a geometry or label-rule
/// configuration that does not fit the frame).
#[derive(Debug, thiserror::Error)]
pub enum GroundTruthError {
    /// A slice's wedge or a bin's swath could not be built (invalid yaw or indices).
    #[error(transparent)]
    Swath(#[from] fitam_core::SwathError),
    /// The label rule rejected a swath (invalid label configuration).
    #[error(transparent)]
    Label(#[from] fitam_core::LabelError),
    /// A label's class distribution could not be decoded into a measurement.
    #[error(transparent)]
    Decode(#[from] fitam_core::DecodeError),
}

/// The polar frame of a predictor whose measurements are not in the trial's: another camera
/// (a forward camera's K slices of its FOV, looking along the robot's heading), other bins or
/// classes. The trial's belief fuses such a predictor's measurements with this geometry, and
/// hands it a [`FrameContext`] with this configuration, geometry and left yaw.
#[derive(Debug, Clone)]
pub struct PredictorFrame {
    /// The predictor's far-field configuration (its `polar.camera`, bins and classes; fusion
    /// stays the trial's).
    pub config: FitamConfig,
    /// Its polar geometry at the trial's map resolution.
    pub geometry: PolarGeometry,
}

impl PredictorFrame {
    /// The frame of `config` at `resolution`-metre cells.
    pub fn new(config: FitamConfig, resolution: f32) -> Result<Self, fitam_core::ConfigError> {
        let geometry = PolarGeometry::new(&config.polar, resolution)?;
        Ok(Self { config, geometry })
    }

    /// The frame's left yaw: a panorama keeps the trial's random heading; a forward camera
    /// looks along the robot's heading (`ctx.pose.yaw`).
    pub fn left_yaw(&self, ctx: &FrameContext<'_>) -> f32 {
        match self.config.polar.camera {
            fitam_core::config::CameraModel::Panorama => ctx.left_yaw,
            camera => camera.left_yaw(ctx.pose.yaw),
        }
    }
}

/// A far-field predictor: for a frame, one measurement per (slice, bin) or None where it has
/// nothing to say. Implemented by the ground truth here, and by FITAM's ensemble and the
/// Hadsell baseline elsewhere; shared by the trial threads, so it takes `&self`.
pub trait FarFieldPredictor: Send + Sync {
    /// Short name used in reports.
    fn name(&self) -> &str;

    /// Whether the predictor renders images, so the evaluation prepares a [`Scene`] per world.
    fn needs_scene(&self) -> bool {
        false
    }

    /// Its own polar frame, when its measurements are not in the trial's (None: the trial's
    /// configuration, geometry and random heading).
    fn frame(&self) -> Option<&PredictorFrame> {
        None
    }

    /// Fills `out` (cleared first) with K · B entries, slice-major.
    fn predict(
        &self,
        ctx: &FrameContext<'_>,
        out: &mut Vec<Option<Measurement>>,
    ) -> Result<(), PredictError>;
}

/// A far-field method that writes costs into cells directly, the most recent write of a cell
/// winning (the reference's `MapFusionType::MOST_RECENT`): the Hadsell et al. spatial-label
/// baseline. Locally observed cells are never written (the trial also ignores such writes).
pub trait MostRecentFarField: Send + Sync {
    /// Short name used in reports.
    fn name(&self) -> &str;

    /// Whether the method renders images, so the evaluation prepares a [`Scene`] per world.
    fn needs_scene(&self) -> bool {
        false
    }

    /// Fills `out` (cleared first) with the frame's (cell, cost) writes, in order; cells for
    /// which `is_local` holds must not be among them.
    fn observe(
        &self,
        ctx: &FrameContext<'_>,
        is_local: &dyn Fn(CellIndex) -> bool,
        out: &mut Vec<(CellIndex, f32)>,
    ) -> Result<(), PredictError>;
}

/// The true map as a fully observed local costmap (ground-truth labels).
pub struct TrueMap<'a>(pub &'a World);

impl LocalCostmap for TrueMap<'_> {
    fn observation(&self, cell: CellIndex) -> Option<CellObservation> {
        self.0.cost_at(cell).map(CellObservation::Known)
    }
}

/// "GT FF": labels from the true map by the label rule, with the reference's confidence
/// (logit 2.5 on the label, p = e^2.5 / (e^2.5 + G − 1)), decoded like a model's output.
#[derive(Debug, Clone, Copy, Default)]
pub struct GroundTruthFarField;

impl FarFieldPredictor for GroundTruthFarField {
    fn name(&self) -> &str {
        "GT FF"
    }

    fn predict(
        &self,
        ctx: &FrameContext<'_>,
        out: &mut Vec<Option<Measurement>>,
    ) -> Result<(), PredictError> {
        out.clear();
        self.label(ctx, out)
            .map_err(|e| PredictError::new(self.name(), e))
    }
}

impl GroundTruthFarField {
    /// Pushes the decoded ground-truth label of every (slice, bin) of the frame.
    fn label(
        &self,
        ctx: &FrameContext<'_>,
        out: &mut Vec<Option<Measurement>>,
    ) -> Result<(), GroundTruthError> {
        let classes = &ctx.config.classes;
        label_frame(
            ctx.geometry,
            ctx.robot,
            ctx.left_yaw,
            0..ctx.geometry.slice_count(),
            &TrueMap(ctx.world),
            classes,
            &ctx.config.label,
            |bin| {
                let m = match bin.label {
                    Some(l) => Some(
                        classes
                            .decode(&classes.gt_distribution(l.class), classes.variance_model)?,
                    ),
                    None => None,
                };
                out.push(m);
                Ok(())
            },
        )
        .map_err(|e| match e {
            FrameLabelError::Swath(e) => GroundTruthError::Swath(e),
            FrameLabelError::Label(e) => GroundTruthError::Label(e),
            FrameLabelError::Visit(e) => GroundTruthError::Decode(e),
        })
    }
}
