//! `fitam`: the command line that wires the crates together.

use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, Subcommand};

mod commands;

use commands::{bag, config, eval, experiment, robot, world};

#[derive(Parser)]
#[command(
    name = "fitam",
    version,
    about = "Far-field image-based traversability mapping"
)]
struct Cli {
    /// Log level of the node, the bridge and the commands (error, warn, info, debug, trace,
    /// off); `RUST_LOG` refines it per module.
    #[arg(long, global = true, default_value = "info")]
    log_level: log::LevelFilter,
    #[command(subcommand)]
    command: Command,
}

/// Every subcommand's help ends with what it reads and writes: a `Reads:` paragraph and a
/// `Writes:` paragraph (files, iceoryx2 services, ROS 2 topics, CAN), shown by
/// `fitam help <command>` and `fitam <command> --help` (tests/cli_help.rs checks every one).
#[derive(Subcommand)]
enum Command {
    /// The whole experiment on the embedded default: explore a training world, label, train
    /// the ensemble and the Hadsell et al. baseline, score the ensemble on held-out worlds and
    /// evaluate No FF, FITAM, Hadsell, GT FF and Perfect Vision; prints the table and writes
    /// the models, dataset, results and plots.
    ///
    /// Reads: the demo configuration (--config, JSON) or the embedded one; nothing else.
    ///
    /// Writes: --out (default out/demo): demo-config.json, the drive log, dataset, model/
    /// (model.safetensors, model.json), report.json, the tables and plots; the table on stdout.
    Demo(experiment::DemoArgs),
    /// The paper's Table II ablations: every row (collection time, max prediction distance,
    /// range bins, heading bins, both, cost classes) trains its own ensemble on the demo's
    /// drive, and all rows are evaluated on the same held-out queries beside No FF, GT FF and
    /// Perfect Vision; prints Table II beside the paper's.
    ///
    /// Reads: the ablation configuration (--config, JSON) or the embedded one; nothing else.
    ///
    /// Writes: --out (default out/ablate): ablate-config.json, table-ii.md, each row's model
    /// and row.json under rows/ (reused by a later run of the same rows), the evaluation's
    /// reports and plots under eval/; Table II on stdout. With --train-model I, only that
    /// model under rows/.
    Ablate(experiment::AblateArgs),
    /// Print the default demo configuration as JSON (a starting point for `demo --config`).
    ///
    /// Reads: nothing.
    ///
    /// Writes: the configuration on stdout.
    DemoConfig(experiment::DemoConfigArgs),
    /// Let a No-FF robot explore a generated world and write its drive log (the demo's step 1).
    ///
    /// Reads: the demo configuration (--config) or the embedded one.
    ///
    /// Writes: the drive log in --out (drivelog.json, map.safetensors, frames/*.png); with
    /// --mcap, the drive as a rosbag2 MCAP file.
    Collect(experiment::CollectArgs),
    /// Import a robot's recorded drive (rosbag2 MCAP: camera, pose, local costmap) into a drive
    /// log, or list a bag's topics (`--list`).
    ///
    /// Reads: the bag (MCAP file: the ROS 2 topics named by --config or the options), the
    /// import configuration (--config).
    ///
    /// Writes: the drive log in --out (drivelog.json, map.safetensors, frames/); with --list,
    /// the bag's topics on stdout only.
    Import(bag::ImportArgs),
    /// Print the default import configuration as JSON (a starting point for `import --config`).
    ///
    /// Reads: nothing.
    ///
    /// Writes: the configuration on stdout.
    ImportConfig,
    /// Build the dataset from a drive log and train the ensemble (the demo's steps 2–3).
    ///
    /// Reads: the drive-log folder, the demo configuration (--config), a frozen backbone's
    /// weights file (--resnet18, --weights).
    ///
    /// Writes: --out (default out/train): model/ (model.safetensors, model.json) and dataset/.
    Train(experiment::TrainArgs),
    /// Score a trained model on the held-out evaluation worlds, or on a drive log (`--log`):
    /// per-bin ROC AUC, confusion, confidence in and out of distribution.
    ///
    /// Reads: the model folder, the drive log (--log), the demo configuration (--config).
    ///
    /// Writes: the scores on stdout; JSON to --json and figures (PNG + SVG) to --figures when
    /// asked.
    Score(experiment::ScoreArgs),
    /// Table IV: train on a summer drive, score on held-out summer, fall and winter drives, for
    /// the jointly trained backbone and frozen ones.
    ///
    /// Reads: the seasons configuration (--config) or the embedded one, frozen backbones'
    /// weights files (--resnet18, --dinov2).
    ///
    /// Writes: --out (default out/seasons): seasons-config.json, table.md, results.json,
    /// models/; the table on stdout.
    Seasons(experiment::SeasonsArgs),
    /// Run the simulated evaluation (No FF, GT FF, Perfect Vision) and write its reports.
    ///
    /// Reads: the evaluation configuration (--config) or the embedded one, a model folder
    /// (--model); `eval merge`: shard files.
    ///
    /// Writes: the reports in --out (config.json, tables, plots); with --shard, one
    /// shard-I-of-N.jsonl; with --record, one MCAP file per trial.
    Eval(eval::EvalArgs),
    /// Print the default evaluation configuration as JSON (a starting point for --config).
    ///
    /// Reads: nothing.
    ///
    /// Writes: the configuration on stdout.
    EvalConfig,
    /// Generate a world and save it (class PNG, metadata, preview).
    ///
    /// Reads: nothing (the world comes from --size, --seed, --relief).
    ///
    /// Writes: the world folder --out (class PNG, metadata JSON, preview.png).
    World(world::WorldArgs),
    /// Render a panorama of a saved world to PNG.
    ///
    /// Reads: the world folder (from `fitam world`).
    ///
    /// Writes: the panorama PNG (--out).
    Render(world::RenderArgs),
    /// The perception node: subscribes to poses, camera frames and local costmaps over
    /// iceoryx2, fuses the ensemble's predictions, publishes the fused map zero-copy. Stops on
    /// SIGINT/SIGTERM.
    ///
    /// Reads: the node configuration (--config, JSON), the model folder (model.json,
    /// model.safetensors); iceoryx2 `<prefix>/pose`, `<prefix>/camera/panorama`,
    /// `<prefix>/local_costmap`.
    ///
    /// Writes: iceoryx2 `<prefix>/fused_map` (the map) and `<prefix>/node_stats` (its counters,
    /// see `fitam watch --stats`); the log on stderr; with --record, an MCAP file.
    Run(robot::RunArgs),
    /// Print the default node configuration as JSON.
    ///
    /// Reads: nothing.
    ///
    /// Writes: the configuration on stdout.
    NodeConfig,
    /// Drive the simulator through a running perception node: publish poses, panoramas and
    /// local costmaps over iceoryx2, plan on the fused maps it publishes.
    ///
    /// Reads: the model folder, the evaluation configuration (--config); iceoryx2
    /// `<prefix>/fused_map`.
    ///
    /// Writes: iceoryx2 `<prefix>/pose`, `<prefix>/camera/panorama`, `<prefix>/local_costmap`;
    /// with --spawn-node, a node configuration in a temporary folder; one line per trial on
    /// stdout.
    SimDrive(robot::SimDriveArgs),
    /// The CAN bridge: speed limits from the node's fused map and the robot's pose (both over
    /// iceoryx2) to the vehicle over SocketCAN, with the watchdog. Stops on SIGINT/SIGTERM.
    ///
    /// Reads: the bridge configuration (--config); iceoryx2 `<prefix>/fused_map` and
    /// `<prefix>/pose`; CAN: the vehicle's status frame 0x2A2.
    ///
    /// Writes: CAN (SocketCAN, --interface): the speed limit 0x2A0 every period and the
    /// heartbeat 0x2A1; the log on stderr.
    Bridge(robot::BridgeArgs),
    /// Print the default bridge configuration (interface, timing, vehicle limits) as JSON.
    ///
    /// Reads: nothing.
    ///
    /// Writes: the configuration on stdout.
    BridgeConfig,
    /// The ROS 2 bridge, no ROS installation needed: the fused map out as nav_msgs/OccupancyGrid
    /// on /fitam/costmap (RELIABLE + TRANSIENT_LOCAL, for Nav2), odometry, /tf, camera and local
    /// costmap in to the node's iceoryx2 services. Stops on SIGINT/SIGTERM.
    ///
    /// Reads: the ROS 2 bridge configuration (--config); iceoryx2 `<prefix>/fused_map`; ROS 2
    /// /odom, /tf, /tf_static and, when configured, a camera and a local costmap topic.
    ///
    /// Writes: ROS 2 /fitam/costmap (and a grid_map_msgs/GridMap topic when configured);
    /// iceoryx2 `<prefix>/pose`, `<prefix>/camera/panorama`, `<prefix>/local_costmap`.
    Ros2Bridge(robot::Ros2BridgeArgs),
    /// Print the default ROS 2 bridge configuration (services, topics, frames, inputs) as JSON.
    ///
    /// Reads: nothing.
    ///
    /// Writes: the configuration on stdout.
    Ros2BridgeConfig,
    /// Print the headers of fused maps as they arrive (like `ros2 topic echo`), the poses
    /// (--poses), or the node's health once a second (--stats).
    ///
    /// Reads: iceoryx2 `<prefix>/fused_map` (headers only, in place); with --poses,
    /// `<prefix>/pose`; with --stats, `<prefix>/node_stats` and the maps' seq.
    ///
    /// Writes: one line per map, pose or second on stdout; nothing to any service.
    Watch(robot::WatchArgs),
    /// Print the default far-field configuration (the paper's simulated setup) as JSON.
    ///
    /// Reads: nothing.
    ///
    /// Writes: the configuration on stdout.
    Config,
    /// Validate a configuration file (JSON; far-field by default, --kind for the others) and
    /// print its derived sizes.
    ///
    /// Reads: the configuration file (and, for --kind seasons, checks that the weights files
    /// it names exist); no model, bag, interface or service is opened.
    ///
    /// Writes: a summary line on stdout, or the bad field on stderr (exit status 1).
    CheckConfig(config::CheckConfigArgs),
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Demo(args) => experiment::demo(args),
        Command::Ablate(args) => experiment::ablate(args),
        Command::DemoConfig(args) => experiment::demo_config(args),
        Command::Collect(args) => experiment::collect(args),
        Command::Import(args) => bag::import(args),
        Command::ImportConfig => bag::import_config(),
        Command::Train(args) => experiment::train(args),
        Command::Score(args) => experiment::score(args),
        Command::Seasons(args) => experiment::seasons(args),
        Command::Eval(args) => eval::eval(args),
        Command::EvalConfig => eval::eval_config(),
        Command::World(args) => world::world(args),
        Command::Render(args) => world::render(args),
        Command::Run(args) => robot::run(args),
        Command::NodeConfig => robot::node_config(),
        Command::SimDrive(args) => robot::sim_drive(args),
        Command::Bridge(args) => robot::bridge(args),
        Command::BridgeConfig => robot::bridge_config(),
        Command::Ros2Bridge(args) => robot::ros2_bridge(args),
        Command::Ros2BridgeConfig => robot::ros2_bridge_config(),
        Command::Watch(args) => robot::watch(args),
        Command::Config => config::config(),
        Command::CheckConfig(args) => config::check_config(args),
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    env_logger::Builder::new()
        .filter_level(cli.log_level)
        // RustDDS and ros2-client log every discovery step at info and warn (a participant's
        // own reflection included): only their errors, unless RUST_LOG asks for more.
        .filter_module("rustdds", log::LevelFilter::Error.min(cli.log_level))
        .filter_module("ros2_client", log::LevelFilter::Error.min(cli.log_level))
        .parse_default_env()
        .format_target(false)
        .init();
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::CommandFactory;

    /// Every subcommand, nested ones too (`eval merge`), as its path of names.
    fn subcommands(cmd: &clap::Command, path: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
        // clap's own `help` subcommand says nothing of files.
        for sub in cmd.get_subcommands().filter(|s| s.get_name() != "help") {
            path.push(sub.get_name().to_string());
            out.push(path.clone());
            subcommands(sub, path, out);
            path.pop();
        }
    }

    #[test]
    fn the_command_line_is_consistent() {
        Cli::command().debug_assert();
    }

    /// `fitam help <command>` (and `--help`) says what the command reads and writes: a line
    /// starting `Reads: ` and one starting `Writes: `, each saying something.
    #[test]
    fn every_subcommand_says_what_it_reads_and_writes() {
        let mut cli = Cli::command();
        let mut all = Vec::new();
        subcommands(&cli, &mut Vec::new(), &mut all);
        assert!(all.len() > 20, "{all:?}");
        assert!(all.contains(&vec!["eval".to_string(), "merge".to_string()]));
        let mut missing = Vec::new();
        for path in &all {
            let mut cmd = &mut cli;
            for name in path {
                cmd = cmd.find_subcommand_mut(name).expect("listed");
            }
            let help = cmd.render_long_help().to_string();
            for label in ["Reads: ", "Writes: "] {
                let said = help
                    .lines()
                    .map(str::trim_start)
                    .any(|l| l.starts_with(label) && l.len() > label.len() + 3);
                if !said {
                    missing.push(format!("`fitam {}` lacks {label:?}", path.join(" ")));
                }
            }
            // The short help (`-h`, the command list) stays a summary.
            let short = cmd.get_about().map(|a| a.to_string()).unwrap_or_default();
            assert!(!short.contains("Reads:"), "{}: {short}", path.join(" "));
        }
        assert!(missing.is_empty(), "{}", missing.join("\n"));
    }

    /// The words of the unit's `ExecStart=` (no quoting or specifiers in it: they are refused).
    fn exec_start(unit: &str) -> Vec<String> {
        let lines: Vec<&str> = unit
            .lines()
            .filter_map(|l| l.trim().strip_prefix("ExecStart="))
            .collect();
        assert_eq!(lines.len(), 1, "one ExecStart= line: {lines:?}");
        let line = lines[0];
        assert!(
            !line.contains(['"', '\'', '%', '\\', '$']),
            "ExecStart uses quoting, specifiers or variables this check does not parse: {line}"
        );
        line.split_whitespace().map(String::from).collect()
    }

    /// deploy/systemd/fitam-node.service starts a command `fitam` accepts, with its flags, from
    /// where `cargo install --path . --root /usr/local` puts it, on a config in a folder the
    /// unit lets it read: a renamed subcommand or flag fails here, not on the robot.
    #[test]
    fn the_systemd_unit_runs_a_command_fitam_accepts() {
        let unit = include_str!("../deploy/systemd/fitam-node.service");
        let words = exec_start(unit);
        assert_eq!(words[0], "/usr/local/bin/fitam", "{words:?}");
        let mut argv = words.clone();
        argv[0] = "fitam".into();
        let cli = Cli::try_parse_from(&argv)
            .unwrap_or_else(|e| panic!("`{}` is refused:\n{e}", words.join(" ")));
        let Command::Run(args) = cli.command else {
            panic!("the unit must start the perception node (`fitam run`): {words:?}");
        };
        let config = args.config.expect("the unit names its --config");
        assert!(config.is_absolute(), "{}", config.display());
        let readable = unit
            .lines()
            .filter_map(|l| l.trim().strip_prefix("ReadOnlyPaths="))
            .flat_map(str::split_whitespace)
            .any(|p| config.starts_with(p));
        assert!(
            readable,
            "{} is not under the unit's ReadOnlyPaths",
            config.display()
        );
        assert!(
            unit.lines().any(|l| l.trim() == "ReadWritePaths=/dev/shm"),
            "iceoryx2 needs /dev/shm writable"
        );

        // The check is not vacuous: a flag `fitam run` does not have is refused.
        let mut bad = argv.clone();
        bad.push("--no-such-flag".into());
        assert!(Cli::try_parse_from(&bad).is_err());
    }
}
