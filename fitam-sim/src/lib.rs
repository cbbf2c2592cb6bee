//! FITAM's simulator and evaluation: procedural land-cover worlds, a panorama renderer,
//! occluded local sensing, a D* Lite global planner and the paper's sense–plan–act loop.
//!
//! This crate is being built; see the project's issues for what lands next.

pub use fitam_core as core;
