//! FITAM's far-field predictor: the runtime's ensemble behind the simulator's far-field trait.

use std::sync::Arc;

use fitam_core::Measurement;
use fitam_core::config::FitamConfig;
use fitam_runtime::FarFieldModel;
use fitam_runtime::perception::frame_measurements;
use fitam_sim::eval::{FarFieldPredictor, FrameContext, PredictError, PredictorFrame};
use fitam_sim::render::{PanoramaConfig, Renderer};

use crate::experiment::drive_log::render_frame;

/// FITAM's far-field predictor: renders the frame at the frame's pose (a panorama at the
/// trial's random heading, a forward camera along the robot's heading), runs the ensemble on
/// its K slices in one batch and decodes each (slice, bin) distribution into (z, R).
pub struct FitamFarField {
    model: Arc<FarFieldModel>,
    renderer: Renderer,
    columns: Vec<u32>,
    name: String,
    min_variance: f32,
    /// The model's own polar frame (its camera, bins and classes), which the trial's belief
    /// fuses its measurements in.
    frame: PredictorFrame,
}

impl FitamFarField {
    /// A predictor for `model`, rendering panoramas with `panorama` (which must be what the
    /// model was trained on) under `fitam`'s bins and classes.
    pub fn new(
        model: Arc<FarFieldModel>,
        panorama: PanoramaConfig,
        fitam: &FitamConfig,
    ) -> anyhow::Result<Self> {
        model.card().check_against(fitam)?;
        model.check_camera(&panorama.camera)?;
        let columns = model.frame_columns();
        if columns.len() != fitam.polar.slice_count() {
            anyhow::bail!(
                "the model cuts {} slices from a panorama but the configuration has K = {}",
                columns.len(),
                fitam.polar.slice_count()
            );
        }
        Ok(Self {
            model,
            renderer: Renderer::new(panorama)?,
            columns,
            frame: PredictorFrame::new(fitam.clone(), fitam.map.resolution)?,
            name: "FITAM".into(),
            min_variance: 0.0,
        })
    }

    /// Floors the measurement variance R at `r` (0 = none): caps the confidence of any single
    /// frame, as the reference's GT FF caps its own at p = 0.859.
    pub fn with_min_variance(mut self, r: f32) -> Self {
        self.min_variance = r.max(0.0);
        self
    }

    /// Renames the policy in reports.
    pub fn named(mut self, name: impl Into<String>) -> Self {
        self.name = name.into();
        self
    }
}

impl FarFieldPredictor for FitamFarField {
    fn name(&self) -> &str {
        &self.name
    }

    fn needs_scene(&self) -> bool {
        true
    }

    fn frame(&self) -> Option<&PredictorFrame> {
        Some(&self.frame)
    }

    fn predict(
        &self,
        ctx: &FrameContext<'_>,
        out: &mut Vec<Option<Measurement>>,
    ) -> Result<(), PredictError> {
        out.clear();
        let err = |reason| PredictError::new(&self.name, reason);
        let image = render_frame(&self.renderer, ctx).map_err(err)?;
        let mut ms = Vec::new();
        frame_measurements(
            &self.model,
            &image,
            &self.columns,
            ctx.config,
            self.min_variance,
            &mut ms,
        )
        .map_err(|e| err(e.to_string()))?;
        out.extend(ms.into_iter().map(Some));
        Ok(())
    }
}
