//! `fitam config`, `fitam check-config`, and reading JSON configuration files.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use fitam::experiment::demo::DemoConfig;
use fitam::experiment::seasons::SeasonsConfig;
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

/// Reads a `what` file and validates it whole, naming the file on failure; the embedded
/// default without a file.
fn load_validated<T: serde::de::DeserializeOwned + Default>(
    path: Option<&Path>,
    what: &str,
    validate: impl FnOnce(&T) -> Result<()>,
) -> Result<T> {
    let Some(path) = path else {
        return Ok(T::default());
    };
    let cfg: T = read_json(path, what)?;
    validate(&cfg).with_context(|| format!("invalid {what} in {}", path.display()))?;
    Ok(cfg)
}

/// Reads and validates a demo configuration file (`fitam demo-config`).
pub fn load_demo_config(path: Option<&Path>) -> Result<DemoConfig> {
    load_validated(path, "demo config", DemoConfig::validate)
}

/// Reads and validates an ablation configuration file (`fitam ablate --print-config`).
pub fn load_ablate_config(path: Option<&Path>) -> Result<fitam::experiment::ablate::AblateConfig> {
    load_validated(
        path,
        "ablation config",
        fitam::experiment::ablate::AblateConfig::validate,
    )
}

/// Reads and validates a seasons configuration file.
pub fn load_seasons_config(path: Option<&Path>) -> Result<SeasonsConfig> {
    load_validated(path, "seasons config", SeasonsConfig::validate)
}

/// `fitam config`.
pub fn config() -> Result<()> {
    println!("{}", serde_json::to_string_pretty(&FitamConfig::default())?);
    Ok(())
}

/// `--split`: the worlds an evaluation draws.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SplitArg {
    /// Validation worlds, where tuning decisions are made.
    Validation,
    /// Test worlds, only reported (the default).
    Test,
}

impl From<SplitArg> for fitam_sim::eval::Split {
    fn from(s: SplitArg) -> Self {
        match s {
            SplitArg::Validation => Self::Validation,
            SplitArg::Test => Self::Test,
        }
    }
}

/// Which configuration a file holds.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
pub enum ConfigKind {
    /// The far-field configuration (`fitam config`).
    Fitam,
    /// A node configuration (`fitam node-config`); its model is not opened.
    Node,
    /// An evaluation configuration (`fitam eval-config`).
    Eval,
    /// A bag import configuration (`fitam import-config`); no bag is opened.
    Import,
    /// A demo configuration (`fitam demo-config`), also read by `collect`, `train` and
    /// `score`.
    Demo,
    /// An ablation configuration (`fitam ablate --print-config`).
    Ablate,
    /// A seasons configuration (`fitam seasons`); the weights files it names must exist.
    Seasons,
    /// A CAN bridge configuration (`fitam bridge-config`); no interface is opened.
    Bridge,
    /// A ROS 2 bridge configuration (`fitam ros2-bridge-config`); no service is opened.
    Ros2Bridge,
}

#[derive(clap::Args)]
pub struct CheckConfigArgs {
    /// The configuration file.
    pub path: PathBuf,
    /// What it configures.
    #[arg(long, value_enum, default_value = "fitam")]
    pub kind: ConfigKind,
}

/// `fitam check-config`: validates a file whole, naming the bad field, without opening any
/// file it names.
pub fn check_config(args: CheckConfigArgs) -> Result<()> {
    let CheckConfigArgs { path, kind } = args;
    let fitam = match kind {
        ConfigKind::Import => {
            let cfg = super::bag::load_import_config(&path)?;
            println!(
                "{}: valid import configuration — images from `{}`, costmaps from `{}`, poses interpolated across ≤ {} s",
                path.display(),
                cfg.camera.image_topic,
                cfg.costmap.topic,
                cfg.max_gap_s
            );
            return Ok(());
        }
        ConfigKind::Ablate => {
            let cfg = load_ablate_config(Some(&path))?;
            println!(
                "{}: valid ablation configuration — families {}, on {} test worlds × {} queries",
                path.display(),
                cfg.families
                    .iter()
                    .map(|f| f.id())
                    .collect::<Vec<_>>()
                    .join(", "),
                cfg.demo.eval.worlds,
                cfg.demo.eval.queries.count
            );
            return Ok(());
        }
        ConfigKind::Demo => {
            let cfg = load_demo_config(Some(&path))?;
            println!(
                "{}: valid demo configuration — {:.0} s of exploration on a {} × {} m world, {} members, {} test worlds × {} queries",
                path.display(),
                cfg.explore.duration_s,
                cfg.train_world.width,
                cfg.train_world.height,
                cfg.train.members,
                cfg.eval.worlds,
                cfg.eval.queries.count
            );
            cfg.eval.trial.fitam
        }
        ConfigKind::Seasons => {
            let cfg = load_seasons_config(Some(&path))?;
            println!(
                "{}: valid seasons configuration — {} seasons, {} backbones, {} held-out worlds",
                path.display(),
                cfg.seasons.len(),
                cfg.backbones.len(),
                cfg.heldout_worlds
            );
            cfg.demo.eval.trial.fitam
        }
        ConfigKind::Bridge => {
            let cfg = super::robot::BridgeConfig::load(&path)?;
            println!(
                "{}: valid bridge configuration — `{}/fused_map` + `{}/pose` → {} every {} ms, vehicle ≤ {} m/s, safe speed {} m/s",
                path.display(),
                cfg.service_prefix,
                cfg.service_prefix,
                cfg.interface,
                cfg.period_ms,
                cfg.vehicle.max_mps,
                cfg.safe_speed_mps
            );
            return Ok(());
        }
        ConfigKind::Ros2Bridge => {
            let cfg = super::robot::load_ros2_bridge_config(&path)?;
            println!(
                "{}: valid ros2-bridge configuration — `{}/fused_map` → {} in frame `{}`, DDS domain {}",
                path.display(),
                cfg.service_prefix,
                cfg.costmap.topic,
                cfg.world_frame,
                cfg.domain_id
            );
            return Ok(());
        }
        ConfigKind::Fitam => load_config(&path)?,
        ConfigKind::Node => {
            let cfg = fitam_runtime::node::NodeConfig::load(&path)?;
            cfg.validate()
                .with_context(|| format!("invalid node config in {}", path.display()))?;
            println!(
                "{}: valid node configuration — services under `{}`, model {} (not opened)",
                path.display(),
                cfg.service_prefix,
                cfg.model.display()
            );
            cfg.fitam
        }
        ConfigKind::Eval => {
            let cfg: fitam_sim::eval::EvalConfig = read_json(&path, "evaluation config")?;
            cfg.validate()
                .with_context(|| format!("invalid evaluation config in {}", path.display()))?;
            println!(
                "{}: valid evaluation configuration — {} worlds × {} queries on {} threads",
                path.display(),
                cfg.worlds,
                cfg.queries.count,
                cfg.threads
            );
            cfg.trial.fitam
        }
    };
    println!(
        "{}: valid — {} range bins to {} m, {} slices of {:.4} rad, {} cost classes",
        path.display(),
        fitam.polar.range_bin_count(),
        fitam.polar.max_range(),
        fitam.polar.slice_count(),
        fitam.polar.slice_width,
        fitam.classes.class_count()
    );
    Ok(())
}
