//! `fitam`: the command line that wires the crates together.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Parser, Subcommand};
use fitam_core::FitamConfig;

#[derive(Parser)]
#[command(
    name = "fitam",
    version,
    about = "Far-field image-based traversability mapping"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Print the default far-field configuration (the paper's simulated setup) as JSON.
    Config,
    /// Validate a far-field configuration file (JSON) and print its derived sizes.
    CheckConfig {
        /// The configuration file.
        path: PathBuf,
    },
}

fn load_config(path: &PathBuf) -> Result<FitamConfig> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read config file {}", path.display()))?;
    let cfg: FitamConfig = serde_json::from_str(&text)
        .with_context(|| format!("{} is not a valid fitam config", path.display()))?;
    cfg.validate()
        .with_context(|| format!("invalid config in {}", path.display()))?;
    Ok(cfg)
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Config => println!("{}", serde_json::to_string_pretty(&FitamConfig::default())?),
        Command::CheckConfig { path } => {
            let cfg = load_config(&path)?;
            println!(
                "{}: valid — {} range bins to {} m, {} slices of {:.4} rad, {} cost classes",
                path.display(),
                cfg.polar.range_bin_count(),
                cfg.polar.max_range(),
                cfg.polar.slice_count(),
                cfg.polar.slice_width,
                cfg.classes.class_count()
            );
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
