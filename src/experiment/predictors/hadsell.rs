//! The Hadsell et al. spatial-label baseline wired into the simulator: trained from the same
//! drive log as FITAM ([`train_baseline`]), and run as a most-recent far-field method on the
//! rendered panorama ([`HadsellFarField`]). The geometry, labels, classifier and map update
//! are `fitam_learn::baselines::hadsell`'s.

use std::sync::Arc;

use anyhow::Result;
use fitam_core::CellIndex;
use fitam_core::camera::CameraIntrinsics;
use fitam_learn::baselines::hadsell::{
    HadsellConfig, PatchLayout, SpatialLabelBaseline, SpatialLabelReport, SpatialLabelUpdate,
    build_dataset, train_net,
};
use fitam_learn::drivelog::DriveLog;
use fitam_sim::eval::{FrameContext, MostRecentFarField, PredictError};
use fitam_sim::render::{PanoramaConfig, Renderer};

use crate::experiment::drive_log::render_frame;

/// The camera of a renderer configuration, checked to be a panorama (what the baseline reads).
pub fn camera_of(panorama: &PanoramaConfig) -> Result<CameraIntrinsics> {
    if panorama.camera.model != fitam_core::camera::CameraModel::Panorama {
        anyhow::bail!(
            "the Hadsell baseline reads 360° panoramas, not {:?}",
            panorama.camera.model
        );
    }
    Ok(panorama.camera)
}

/// Labels, balances and trains the baseline on `log` (frames rendered with `panorama`).
pub fn train_baseline(
    log: &DriveLog,
    panorama: &PanoramaConfig,
    cfg: &HadsellConfig,
    progress: bool,
) -> Result<(SpatialLabelBaseline, SpatialLabelReport)> {
    let layout = PatchLayout::new(camera_of(panorama)?, cfg)?;
    let ds = build_dataset(log, &layout, cfg)?;
    let (net, report) = train_net(&ds, cfg, progress)?;
    let update = SpatialLabelUpdate::new(&layout, cfg, log.map.resolution)?;
    Ok((SpatialLabelBaseline::new(layout, net, update)?, report))
}

/// The baseline as the simulator's most-recent far-field method: renders the panorama at the
/// frame's pose, classifies the patches on its footlines and writes their polar bins.
pub struct HadsellFarField {
    baseline: Arc<SpatialLabelBaseline>,
    renderer: Renderer,
    name: String,
}

impl HadsellFarField {
    /// A method rendering with `panorama`, which must be the camera the baseline was trained
    /// on.
    pub fn new(baseline: Arc<SpatialLabelBaseline>, panorama: PanoramaConfig) -> Result<Self> {
        if camera_of(&panorama)? != *baseline.layout().camera() {
            anyhow::bail!(
                "panorama {:?} is not the camera the baseline was trained on ({:?})",
                panorama,
                baseline.layout().camera()
            );
        }
        Ok(Self {
            baseline,
            renderer: Renderer::new(panorama)?,
            name: "Hadsell".into(),
        })
    }
}

impl MostRecentFarField for HadsellFarField {
    fn name(&self) -> &str {
        &self.name
    }

    fn needs_scene(&self) -> bool {
        true
    }

    fn observe(
        &self,
        ctx: &FrameContext<'_>,
        is_local: &dyn Fn(CellIndex) -> bool,
        out: &mut Vec<(CellIndex, f32)>,
    ) -> Result<(), PredictError> {
        out.clear();
        let err = |reason| PredictError::new(&self.name, reason);
        let image = render_frame(&self.renderer, ctx).map_err(err)?;
        self.baseline
            .frame_writes(
                &image,
                ctx.robot,
                ctx.left_yaw,
                ctx.config.fusion.unknown_cost,
                is_local,
                out,
            )
            .map_err(|e| err(e.to_string()))
    }
}
