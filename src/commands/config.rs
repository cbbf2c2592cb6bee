//! `fitam config`, `fitam check-config`, and reading JSON configuration files.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use fitam_core::FitamConfig;

/// Reads a JSON file as `T`, naming the file and what it should be on failure.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path, what: &str) -> Result<T> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read {what} file {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is not a valid {what}", path.display()))
}

/// Reads and validates a far-field configuration file.
pub fn load_config(path: &Path) -> Result<FitamConfig> {
    let cfg: FitamConfig = read_json(path, "fitam config")?;
    cfg.validate()
        .with_context(|| format!("invalid config in {}", path.display()))?;
    Ok(cfg)
}

/// `fitam config`.
pub fn config() -> Result<()> {
    println!("{}", serde_json::to_string_pretty(&FitamConfig::default())?);
    Ok(())
}

#[derive(clap::Args)]
pub struct CheckConfigArgs {
    /// The configuration file.
    pub path: PathBuf,
}

/// `fitam check-config`.
pub fn check_config(args: CheckConfigArgs) -> Result<()> {
    let CheckConfigArgs { path } = args;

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
    Ok(())
}
