//! FITAM's simulator and evaluation: procedural land-cover worlds, a panorama renderer,
//! occluded local sensing, a D* Lite global planner and the paper's sense–plan–act loop.
//!
//! Grid convention (shared with `fitam-core`): a world of `width × height` cells at
//! `resolution` metres; cell (x, y) has its centre at (x·res, y·res) metres, x east, y north;
//! row-major storage with index `y · width + x`, row 0 the southernmost.

pub use fitam_core as core;

pub mod eval;
pub mod planner;
pub mod render;
pub mod sensing;
pub mod world;
pub mod worldgen;
