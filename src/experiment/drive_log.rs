//! The simulated robot's exploration as a drive log: exactly what a robot's recorder writes,
//! so training reads the simulator's drives and a real robot's alike; and as a rosbag2 MCAP
//! ([`write_mcap`]) that `fitam import` reads back into the same drive log.
//!
//! A recorder stamps in whole nanoseconds and keeps orientations as quaternions: the log keeps
//! drive times in whole nanoseconds and each left yaw as its quaternion gives it back (the same
//! angle in (−π, π], to the last bit; `fitam_bag::export::recorded_left_yaw`), so the MCAP
//! round trip is exact.

use std::path::Path;

use fitam_bag::export::{BagWriter, ExportError, ExportNames, drive_ns, recorded_left_yaw};
use fitam_bag::grid::MapBounds;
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
            // The explorer's pose yaw is the camera's axis; the log keeps the left edge's, as
            // its exported quaternion gives it back.
            left_yaw: recorded_left_yaw(&camera, camera.left_yaw(f.pose.yaw)),
            time_s: whole_ns(f.time_s),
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
            cover_names: cover_names(),
        },
        camera: Some(camera),
    }
}

fn cover_names() -> Vec<String> {
    LandCover::ALL
        .iter()
        .map(|c| c.name().to_string())
        .collect()
}

/// Drive time to the nearest whole nanosecond (what a recorder's stamp holds).
fn whole_ns(time_s: f64) -> f64 {
    drive_ns(time_s).map_or(time_s, |ns| ns as f64 / 1e9)
}

/// Writes the exploration of `world` as a rosbag2 MCAP ([`fitam_bag::export`]): per frame the
/// odometry, `/tf`, CameraInfo and the PNG image; per local observation a GridMap of the cells
/// first observed there (cost in s/m, cover class ids); the world's extent and the cover names
/// in the costmap channel's metadata. `fitam import` gives back [`drive_log`]'s log exactly.
pub fn write_mcap(
    world: &World,
    exploration: &Exploration,
    camera: CameraIntrinsics,
    path: &Path,
) -> Result<(), ExportError> {
    let file = std::fs::File::create(path).map_err(|e| ExportError::Mcap(e.into()))?;
    let mut bag = BagWriter::new(
        std::io::BufWriter::new(file),
        ExportNames::default(),
        camera,
        &cover_names(),
        Some(MapBounds {
            origin: [0, 0],
            width: world.width,
            height: world.height,
        }),
    )?;
    let (mut frames, mut steps) = (
        exploration.frames.iter().peekable(),
        exploration.steps.iter(),
    );
    let mut order = exploration.observed_order.iter();
    let mut cells = Vec::new();
    // Steps and frames in time order (a step before a frame of the same time).
    loop {
        let step = steps.next();
        while let Some(f) =
            frames.next_if(|f| step.is_none_or(|s| whole_ns(f.time_s) < whole_ns(s.time_s)))
        {
            bag.frame(
                whole_ns(f.time_s),
                f.pose.x,
                f.pose.y,
                f.pose.yaw,
                &f.image.rgb,
            )?;
        }
        let Some(step) = step else { break };
        cells.clear();
        for &i in order.by_ref().take(step.new_cells as usize) {
            let i = i as usize;
            cells.push((
                (i % world.width) as i32,
                (i / world.width) as i32,
                exploration.observed_cost[i],
                exploration.observed_cover[i],
            ));
        }
        bag.costmap(whole_ns(step.time_s), world.resolution, &cells)?;
    }
    bag.finish()?
        .into_inner()
        .map_err(|e| ExportError::Mcap(e.into_error().into()))?;
    Ok(())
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
