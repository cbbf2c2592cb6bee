//! One module per group of `fitam` subcommands; `main.rs` holds the clap tree and dispatches
//! here.

pub mod bag;
pub mod config;
pub mod eval;
pub mod experiment;
pub mod robot;
pub mod world;
