//! The far-field predictors the simulator's policies call: FITAM (the runtime's ensemble) and
//! the Hadsell et al. baseline (the learning crate's patch classifier).

pub mod fitam;
pub mod hadsell;

pub use fitam::FitamFarField;
pub use hadsell::{HadsellFarField, camera_of, train_baseline};
