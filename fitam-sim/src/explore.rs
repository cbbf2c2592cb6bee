//! Training experience: a No-FF robot exploring a world (reference
//! `generation/limited_overhead.py`, paper §V-A).
//!
//! The robot drives between random waypoints. Per waypoint, up to `max_iterations_per_waypoint`
//! times: D* Lite on its belief (unknown cells at the unknown cost) plans to the waypoint, the
//! path is cut at the first cell not yet observed, and the robot drives it, taking a local
//! observation at every cell it passes and a panorama every `frame_spacing_m` metres. It stops
//! once the drive time (the true cost of the cells traversed) exceeds `duration_s`. The
//! result is what a robot's recorder keeps: the frames with their poses and every cell it
//! observed, which labels all frames in hindsight.

use std::f32::consts::TAU;

use fitam_core::config::FitamConfig;
use fitam_core::{CellIndex, Pose};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::planner::{CostGrid, DStarLite, SearchBudget};
use crate::render::{Image, Renderer, Scene};
use crate::sensing::{LocalSensor, OcclusionModel};
use crate::world::World;

/// How the robot explores.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExploreConfig {
    /// Drive time to collect, seconds (reference: 36 000 s = 10 h).
    pub duration_s: f64,
    /// Distance between panoramas, metres (reference 2).
    pub frame_spacing_m: f32,
    /// Replans allowed per waypoint (reference 50).
    pub max_iterations_per_waypoint: u32,
    /// Waypoints are drawn at least this far from the world's edge, metres.
    pub edge_margin_m: f32,
    /// Occlusion model of the local sensor.
    pub occlusion: OcclusionModel,
    /// Seed of the start, waypoints and panorama headings.
    pub seed: u64,
}

impl Default for ExploreConfig {
    /// One hour of drive time (the reference: 10 h): about 3000 panoramas on a 1.2 km world,
    /// which trains the default model in a few minutes on 2 cores.
    fn default() -> Self {
        Self {
            duration_s: 3600.0,
            frame_spacing_m: 2.0,
            max_iterations_per_waypoint: 50,
            edge_margin_m: 20.0,
            occlusion: OcclusionModel::LineOfSight,
            seed: 0,
        }
    }
}

impl ExploreConfig {
    /// Checks every field before a world is generated.
    pub fn validate(&self) -> Result<(), ExploreError> {
        let bad = |field, value: &dyn std::fmt::Display, expected| {
            Err(ExploreError::Field {
                field,
                value: value.to_string(),
                expected,
            })
        };
        // NaN fails every comparison below.
        if !(self.duration_s.is_finite() && self.duration_s > 0.0) {
            return bad("duration_s", &self.duration_s, "finite and > 0");
        }
        if !(self.frame_spacing_m.is_finite() && self.frame_spacing_m > 0.0) {
            return bad("frame_spacing_m", &self.frame_spacing_m, "finite and > 0");
        }
        if self.max_iterations_per_waypoint == 0 {
            return bad(
                "max_iterations_per_waypoint",
                &self.max_iterations_per_waypoint,
                "≥ 1",
            );
        }
        if !(self.edge_margin_m.is_finite() && self.edge_margin_m >= 0.0) {
            return bad("edge_margin_m", &self.edge_margin_m, "finite and ≥ 0");
        }
        Ok(())
    }
}

/// One panorama taken on the drive.
#[derive(Debug, Clone, PartialEq)]
pub struct ExploreFrame {
    /// Camera pose (yaw = the panorama's left yaw, the robot's heading).
    pub pose: Pose,
    /// Drive time, seconds.
    pub time_s: f64,
    /// The panorama.
    pub image: Image,
}

/// One local observation on the drive: where and when the robot looked, and how many cells it
/// saw for the first time (the next `new_cells` entries of [`Exploration::observed_order`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ObservationStep {
    /// Drive time, seconds.
    pub time_s: f64,
    /// The robot's cell.
    pub at: CellIndex,
    /// Cells observed here first.
    pub new_cells: u32,
}

/// What the drive recorded.
#[derive(Debug, Clone, PartialEq)]
pub struct Exploration {
    /// Panoramas in time order.
    pub frames: Vec<ExploreFrame>,
    /// True cost of every observed cell (NaN never observed), world layout.
    pub observed_cost: Vec<f32>,
    /// Land-cover id of every observed cell (255 never observed).
    pub observed_cover: Vec<u8>,
    /// Drive time, seconds.
    pub duration_s: f64,
    /// Distance driven, metres.
    pub distance_m: f64,
    /// Waypoints reached / tried.
    pub waypoints_reached: usize,
    /// Waypoints tried.
    pub waypoints_tried: usize,
    /// Every local observation, in time order (what a recorder's local costmap topic would
    /// carry; exported to recordings).
    pub steps: Vec<ObservationStep>,
    /// Row-major world indices of the observed cells in the order first observed.
    pub observed_order: Vec<u32>,
}

/// Why exploration could not run.
#[derive(Debug, thiserror::Error)]
pub enum ExploreError {
    /// The far-field configuration is invalid.
    #[error("exploration configuration")]
    Fitam(#[source] fitam_core::ConfigError),
    /// A field of [`ExploreConfig`] is out of range.
    #[error("exploration configuration: {field} is {value}, expected {expected}")]
    Field {
        /// The field.
        field: &'static str,
        /// Its value.
        value: String,
        /// What it must be.
        expected: &'static str,
    },
    /// The local sensor's parameters (radius, resolution) are invalid.
    #[error("exploration configuration")]
    Sensor(#[source] crate::sensing::SensorError),
    /// The robot's belief costmap could not be built (invalid speed or unknown cost).
    #[error("exploration configuration")]
    Belief(#[source] crate::planner::CostGridError),
    /// An observed cell's cost could not be written to the belief (a cell outside the world
    /// or a cost below the robot's minimum).
    #[error("exploration configuration")]
    ObservedCost(#[source] crate::planner::CellCostError),
    /// The world is too small for [`ExploreConfig::edge_margin_m`].
    #[error("world: {width} × {height} cells leave no room inside a {margin}-cell margin")]
    NoRoom {
        /// World columns.
        width: i32,
        /// World rows.
        height: i32,
        /// Edge margin, cells.
        margin: i32,
    },
    /// No traversable cell was found inside the margin (10 000 random draws).
    #[error("world: no traversable cell")]
    NoTraversableCell,
    /// Rendering failed.
    #[error("render")]
    Render(#[from] crate::render::RenderError),
}

/// Drives a No-FF robot over `world` and records its experience.
pub fn explore(
    world: &World,
    scene: &Scene,
    renderer: &Renderer,
    fitam: &FitamConfig,
    cfg: &ExploreConfig,
) -> Result<Exploration, ExploreError> {
    fitam.validate().map_err(ExploreError::Fitam)?;
    cfg.validate()?;
    let res = world.resolution;
    let sensor = LocalSensor::new(fitam.map.local_radius, res, cfg.occlusion)
        .map_err(ExploreError::Sensor)?;
    let min_cost = 1.0 / fitam.robot_max_speed;
    let unknown = fitam.fusion.unknown_cost.max(min_cost);
    let n = world.cell_count();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let margin = (cfg.edge_margin_m / res).ceil() as i32;
    let (w, h) = (world.width as i32, world.height as i32);
    if w <= 2 * margin || h <= 2 * margin {
        return Err(ExploreError::NoRoom {
            width: w,
            height: h,
            margin,
        });
    }
    let draw_free = |rng: &mut ChaCha8Rng| -> Option<CellIndex> {
        for _ in 0..10_000 {
            let c = CellIndex::new(
                rng.random_range(margin..w - margin),
                rng.random_range(margin..h - margin),
            );
            if world.cost_at(c).is_some_and(f32::is_finite) {
                return Some(c);
            }
        }
        None
    };
    let mut robot = draw_free(&mut rng).ok_or(ExploreError::NoTraversableCell)?;

    let mut out = Exploration {
        frames: Vec::new(),
        observed_cost: vec![f32::NAN; n],
        observed_cover: vec![255; n],
        duration_s: 0.0,
        distance_m: 0.0,
        waypoints_reached: 0,
        waypoints_tried: 0,
        steps: Vec::new(),
        observed_order: Vec::new(),
    };
    let mut seen = Vec::new();
    let mut fresh: Vec<(CellIndex, f32)> = Vec::new();
    let mut observe = |at: CellIndex, out: &mut Exploration, fresh: &mut Vec<(CellIndex, f32)>| {
        sensor.observe_into(world, at, &mut seen);
        let before = out.observed_order.len();
        for &(c, cost) in &seen {
            let i = world.index(c).expect("sensor cells are in the world");
            if out.observed_cost[i].is_nan() {
                out.observed_cost[i] = cost;
                out.observed_cover[i] = world.cover[i] as u8;
                out.observed_order.push(i as u32);
                fresh.push((c, cost.max(min_cost)));
            }
        }
        out.steps.push(ObservationStep {
            time_s: out.duration_s,
            at,
            new_cells: (out.observed_order.len() - before) as u32,
        });
    };
    let take_frame = |pose: Pose, time_s: f64, out: &mut Exploration| {
        let mut image = Image::default();
        renderer.render_into(scene, pose, 0, &mut image)?;
        out.frames.push(ExploreFrame {
            pose,
            time_s,
            image,
        });
        Ok::<(), ExploreError>(())
    };

    observe(robot, &mut out, &mut fresh);
    let (px, py) = robot.centre(res);
    take_frame(Pose::new(px, py, rng.random_range(0.0..TAU)), 0.0, &mut out)?;
    let mut since_frame = 0.0f32;
    // The belief, carried from waypoint to waypoint.
    let mut belief = CostGrid::filled(world.width, world.height, res, min_cost, unknown)
        .map_err(ExploreError::Belief)?;

    'waypoints: while out.duration_s < cfg.duration_s && out.waypoints_tried < 100_000 {
        let Some(goal) = draw_free(&mut rng) else {
            break;
        };
        out.waypoints_tried += 1;
        for (c, cost) in fresh.drain(..) {
            belief
                .set_cost(c, cost)
                .map_err(ExploreError::ObservedCost)?;
        }
        let Ok(mut planner) =
            DStarLite::new(belief.clone(), robot, goal, SearchBudget::new(20_000_000))
        else {
            continue;
        };
        for _ in 0..cfg.max_iterations_per_waypoint {
            let Ok(path) = planner.compute_path() else {
                continue 'waypoints;
            };
            let mut moved = false;
            for &next in &path.cells[1..] {
                let i = world.index(next).expect("paths stay in the world");
                let cost = out.observed_cost[i];
                if cost.is_nan() || !cost.is_finite() {
                    break;
                }
                let (dx, dy) = (next.x - robot.x, next.y - robot.y);
                let step = crate::planner::step_length_m(robot, next, res);
                out.duration_s += (cost * step) as f64;
                out.distance_m += step as f64;
                robot = next;
                moved = true;
                observe(robot, &mut out, &mut fresh);
                since_frame += step;
                if since_frame >= cfg.frame_spacing_m {
                    since_frame = 0.0;
                    let (px, py) = robot.centre(res);
                    take_frame(
                        Pose::new(px, py, (dy as f32).atan2(dx as f32)),
                        out.duration_s,
                        &mut out,
                    )?;
                }
                if out.duration_s >= cfg.duration_s {
                    break 'waypoints;
                }
            }
            if robot == goal {
                out.waypoints_reached += 1;
                continue 'waypoints;
            }
            if !moved && fresh.is_empty() {
                continue 'waypoints;
            }
            let changes: Vec<(CellIndex, f32)> = fresh.clone();
            for (c, cost) in fresh.drain(..) {
                let _ = belief.set_cost(c, cost);
            }
            if planner.move_start(robot).is_err() || planner.update_cells(changes).is_err() {
                continue 'waypoints;
            }
        }
    }
    Ok(out)
}
