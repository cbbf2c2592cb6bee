//! The simulated robot's exploration as a drive log: exactly what a robot's recorder writes,
//! so training reads the simulator's drives and a real robot's alike.

use fitam_core::camera::CameraIntrinsics;
use fitam_core::{CellIndex, Pose};
use fitam_learn::drivelog::{DriveLog, LoggedFrame, ObservedMap};
use fitam_runtime::RgbImage;
use fitam_sim::eval::FrameContext;
use fitam_sim::explore::Exploration;
use fitam_sim::render::{Image, Renderer};
use fitam_sim::world::{LandCover, World};

/// The drive log of an exploration of `world`, its frames taken with `camera` (the renderer's
/// intrinsics).
pub fn drive_log(world: &World, exploration: Exploration, camera: CameraIntrinsics) -> DriveLog {
    let frames = exploration
        .frames
        .into_iter()
        .map(|f| LoggedFrame {
            x: f.pose.x,
            y: f.pose.y,
            // The explorer's pose yaw is the camera's axis; the log keeps the left edge's.
            left_yaw: camera.left_yaw(f.pose.yaw),
            time_s: f.time_s,
            image: to_rgb(f.image),
        })
        .collect();
    DriveLog {
        frames,
        map: ObservedMap {
            width: world.width,
            height: world.height,
            resolution: world.resolution,
            origin: CellIndex::new(0, 0),
            cost: exploration.observed_cost,
            cover: Some(exploration.observed_cover),
            cover_names: LandCover::ALL
                .iter()
                .map(|c| c.name().to_string())
                .collect(),
        },
        camera: Some(camera),
    }
}

pub(crate) fn to_rgb(image: Image) -> RgbImage {
    RgbImage {
        width: image.width,
        height: image.height,
        data: image.rgb,
    }
}

/// The frame: rendered from the evaluation's scene at the robot's position, a panorama's left
/// edge at the frame's left yaw, a forward camera's axis along the robot's heading.
pub(crate) fn render_frame(
    renderer: &Renderer,
    ctx: &FrameContext<'_>,
) -> Result<RgbImage, String> {
    let scene = ctx.scene.ok_or("no scene to render the frame from")?;
    let camera_yaw = match renderer.config().camera.model {
        fitam_core::config::CameraModel::Panorama => ctx.left_yaw,
        fitam_core::config::CameraModel::Forward { .. } => ctx.pose.yaw,
    };
    let pose = Pose::new(ctx.pose.x, ctx.pose.y, camera_yaw);
    renderer
        .render(scene, pose, ctx.frame_seed)
        .map(to_rgb)
        .map_err(|e| e.to_string())
}
