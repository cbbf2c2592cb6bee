//! The experiment: where the simulator meets the runtime and the learning crate. The simulated
//! robot's explorations become drive logs, trained models become the simulator's far-field
//! predictors, held-out worlds and drive logs score them (in every season, for Table IV), the demo runs it all end to end, and `sim-drive`
//! drives the simulator through the perception node over iceoryx2.

pub mod ablate;
pub mod demo;
pub mod drive_log;
pub mod predictors;
pub mod recording;
pub mod scoring;
pub mod seasons;
pub mod sim_drive;
