//! Inputs shared by the gungraun and criterion benchmarks: everything seeded and fixed, so
//! instruction counts repeat exactly.

#![allow(dead_code)]

use fitam_core::config::FitamConfig;
use fitam_core::{CellIndex, KalmanGrid, Measurement, PolarGeometry};

/// The 1000 × 1000 grid of the design budget.
pub const N: usize = 1000;
pub type Grid = KalmanGrid<N, N>;

pub struct FrameInput {
    pub grid: Box<Grid>,
    pub geometry: PolarGeometry,
    pub robot: CellIndex,
    pub left_yaw: f32,
    pub measurements: Vec<Measurement>,
}

/// A 1000 × 1000 grid centred on the robot, its 25 m local disk frozen as a robot's lidar
/// would leave it, and one frame of 32 × 3 measurements decoded from a fixed pseudo-random
/// sequence of class distributions.
pub fn frame_input() -> FrameInput {
    let cfg = FitamConfig::default();
    let geometry = PolarGeometry::new(&cfg.polar, cfg.map.resolution).unwrap();
    let mut grid = Grid::new_boxed(cfg.fusion, CellIndex::new(-500, -500)).unwrap();
    let robot = CellIndex::new(3, -2);
    for dy in -25i32..=25 {
        for dx in -25i32..=25 {
            if dx * dx + dy * dy <= 625 {
                grid.observe_local(robot.offset(dx, dy), 0.5).unwrap();
            }
        }
    }
    grid.process_noise_step();
    let mut state = 0x2545_f491_4f6c_dd1d_u64;
    let mut next = || {
        // xorshift64*: fixed, dependency-free.
        state ^= state >> 12;
        state ^= state << 25;
        state ^= state >> 27;
        (state.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 40) as f32 / (1u64 << 24) as f32
    };
    let measurements = (0..geometry.slice_count() * geometry.bin_count())
        .map(|_| {
            let (a, b) = (next(), next());
            let p = [a * (1.0 - b), (1.0 - a) * (1.0 - b), b];
            let s: f32 = p.iter().sum();
            cfg.classes
                .decode(&p.map(|v| v / s), cfg.classes.variance_model)
                .unwrap()
        })
        .collect();
    FrameInput {
        grid,
        geometry,
        robot,
        left_yaw: 0.7,
        measurements,
    }
}

/// One far-field step: fuse the frame, then the process-noise step.
pub fn far_field_step(input: &mut FrameInput) -> usize {
    let up = input
        .grid
        .fuse_frame(
            &input.geometry,
            input.robot,
            input.left_yaw,
            &input.measurements,
        )
        .unwrap();
    input.grid.process_noise_step();
    up.updated
}
