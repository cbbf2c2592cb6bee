//! `fitam`: the command line that wires the crates together.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use fitam::bar;
use fitam::demo::{self, DemoConfig};
use fitam::learning::FitamFarField;
use fitam::simdrive::{self, NodeProcess};
use fitam_core::{FitamConfig, Pose};
use fitam_runtime::FarFieldModel;
use fitam_runtime::node::{self, NodeConfig};
use fitam_sim::eval::{self, BASELINE, EvalConfig, GroundTruthFarField, Policy};
use fitam_sim::render::{PanoramaConfig, Renderer, Scene};
use fitam_sim::world;
use fitam_sim::worldgen::{WorldConfig, generate};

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
    /// The whole experiment on the embedded default: explore a training world, label, train
    /// the ensemble and the Hadsell et al. baseline, score the ensemble on held-out worlds and
    /// evaluate No FF, FITAM, Hadsell, GT FF and Perfect Vision; prints the table and writes
    /// the models, dataset, results and plots.
    Demo {
        /// Demo config (JSON, see `fitam demo-config`); default: the embedded one.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Override the exploration's drive time, seconds.
        #[arg(long)]
        explore_seconds: Option<f64>,
        /// Override the number of test worlds.
        #[arg(long)]
        worlds: Option<usize>,
        /// Override the queries per test world.
        #[arg(long)]
        queries: Option<usize>,
        /// Override the training epoch limit.
        #[arg(long)]
        epochs: Option<usize>,
        /// Terrain relief (rolling hills) of this many metres on the training and test worlds,
        /// where the Hadsell baseline's flat-ground projection misplaces far-field cells.
        #[arg(long)]
        relief: Option<f32>,
        /// Output folder.
        #[arg(long, default_value = "out/demo")]
        out: PathBuf,
    },
    /// Print the default demo configuration as JSON (a starting point for `demo --config`).
    DemoConfig,
    /// Let a No-FF robot explore a generated world and write its drive log (the demo's step 1).
    Collect {
        /// Demo config (JSON) whose `train_world` and `explore` are used; default: the embedded one.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Override the drive time, seconds.
        #[arg(long)]
        seconds: Option<f64>,
        /// Output folder (drivelog.json, map.safetensors, frames/).
        #[arg(long, default_value = "out/drivelog")]
        out: PathBuf,
    },
    /// Build the dataset from a drive log and train the ensemble (the demo's steps 2–3).
    Train {
        /// Drive-log folder (from `fitam collect` or a robot's recorder).
        log: PathBuf,
        /// Demo config (JSON) whose `dataset`, `train` and `eval.trial.fitam` are used.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Train heads only on a frozen torchvision ResNet-18 from this safetensors file.
        #[arg(long)]
        resnet18: Option<PathBuf>,
        /// Output folder (model/ and dataset/).
        #[arg(long, default_value = "out/train")]
        out: PathBuf,
    },
    /// Score a trained model on the held-out evaluation worlds: per-bin ROC AUC, confusion,
    /// confidence in and out of distribution.
    Score {
        /// Model folder (model.safetensors + model.json, as `fitam demo` writes).
        model: PathBuf,
        /// Panoramas per world.
        #[arg(long, default_value_t = 20)]
        poses: usize,
    },
    /// Run the simulated evaluation (No FF, GT FF, Perfect Vision) and write its reports.
    Eval {
        /// Evaluation config (JSON); default: the embedded small evaluation.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Use the paper's scale instead: 5 km worlds, queries ≥ 1 km apart.
        #[arg(long, conflicts_with = "config")]
        paper_scale: bool,
        /// Override the number of worlds.
        #[arg(long)]
        worlds: Option<usize>,
        /// Override the number of queries per world.
        #[arg(long)]
        queries: Option<usize>,
        /// Override the worker thread count.
        #[arg(long)]
        threads: Option<usize>,
        /// Also evaluate FITAM with this trained model folder.
        #[arg(long)]
        model: Option<PathBuf>,
        /// Output folder.
        #[arg(long, default_value = "out/eval")]
        out: PathBuf,
    },
    /// Print the default evaluation configuration as JSON (a starting point for --config).
    EvalConfig,
    /// Generate a world and save it (class PNG, metadata, preview).
    World {
        /// Side length, metres.
        #[arg(long, default_value_t = 1000.0)]
        size: f32,
        /// Seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Terrain relief amplitude, metres (0 = flat).
        #[arg(long, default_value_t = 0.0)]
        relief: f32,
        /// Output folder.
        #[arg(long, default_value = "out/world")]
        out: PathBuf,
    },
    /// Render a panorama of a saved world to PNG.
    Render {
        /// World folder (from `fitam world`).
        world: PathBuf,
        /// Camera x, metres.
        #[arg(long)]
        x: f32,
        /// Camera y, metres.
        #[arg(long)]
        y: f32,
        /// Yaw of the panorama's column 0, radians.
        #[arg(long, default_value_t = 0.0)]
        yaw: f32,
        /// Output PNG.
        #[arg(long, default_value = "out/panorama.png")]
        out: PathBuf,
    },
    /// The perception node: subscribes to poses, camera frames and local costmaps over
    /// iceoryx2, fuses the ensemble's predictions, publishes the fused map zero-copy. Stops on
    /// SIGINT/SIGTERM.
    Run {
        /// Node configuration (JSON, see `fitam node-config`); defaults otherwise.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Model directory (overrides the configuration's).
        #[arg(long)]
        model: Option<PathBuf>,
    },
    /// Print the default node configuration as JSON.
    NodeConfig,
    /// Drive the simulator through a running perception node: publish poses, panoramas and
    /// local costmaps over iceoryx2, plan on the fused maps it publishes.
    SimDrive {
        /// Model directory (the node's model; also used in process with --compare).
        #[arg(long, default_value = "out/demo/model")]
        model: PathBuf,
        /// Evaluation configuration (JSON, see `fitam eval-config`); its trial settings must
        /// match the node's.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Number of worlds (overrides the configuration).
        #[arg(long, default_value_t = 1)]
        worlds: usize,
        /// Queries per world (overrides the configuration).
        #[arg(long, default_value_t = 2)]
        queries: usize,
        /// Service prefix.
        #[arg(long, default_value = "fitam")]
        prefix: String,
        /// Start `fitam run` as a child process for the drive (and stop it after).
        #[arg(long)]
        spawn_node: bool,
        /// Also run each trial in process and fail unless both cost the same.
        #[arg(long)]
        compare: bool,
        /// Seconds to wait for each fused map.
        #[arg(long, default_value_t = 60.0)]
        timeout_s: f64,
    },
    /// The CAN bridge: speed limits from the node's fused map and the robot's pose (both over
    /// iceoryx2) to the vehicle over SocketCAN, with the watchdog. Stops on SIGINT/SIGTERM.
    Bridge {
        /// SocketCAN interface (e.g. can0, vcan0).
        #[arg(long, default_value = "can0")]
        interface: String,
        /// Service prefix.
        #[arg(long, default_value = "fitam")]
        prefix: String,
    },
    /// Print the headers of fused maps as they arrive (like `ros2 topic echo`).
    Watch {
        /// Service prefix.
        #[arg(long, default_value = "fitam")]
        prefix: String,
        /// Stop after this many maps (0: run until interrupted).
        #[arg(long, default_value_t = 0)]
        count: u64,
    },
    /// Print the default far-field configuration (the paper's simulated setup) as JSON.
    Config,
    /// Validate a far-field configuration file (JSON) and print its derived sizes.
    CheckConfig {
        /// The configuration file.
        path: PathBuf,
    },
}

fn read_json<T: serde::de::DeserializeOwned>(path: &Path, what: &str) -> Result<T> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read {what} file {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("{} is not a valid {what}", path.display()))
}

fn load_config(path: &Path) -> Result<FitamConfig> {
    let cfg: FitamConfig = read_json(path, "fitam config")?;
    cfg.validate()
        .with_context(|| format!("invalid config in {}", path.display()))?;
    Ok(cfg)
}

fn run_eval(cfg: EvalConfig, model: Option<&Path>, out: &Path) -> Result<()> {
    if cfg.worlds == 0 || cfg.queries.count == 0 {
        bail!(
            "evaluation needs at least one world and one query (worlds = {}, queries = {})",
            cfg.worlds,
            cfg.queries.count
        );
    }
    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create output folder {}", out.display()))?;
    std::fs::write(out.join("config.json"), serde_json::to_string_pretty(&cfg)?)?;
    let t0 = Instant::now();
    eprintln!(
        "generating {} worlds of {}×{} cells and {} queries each ({} threads)…",
        cfg.worlds, cfg.world.width, cfg.world.height, cfg.queries.count, cfg.threads
    );
    let worlds = eval::prepare_worlds(&cfg)?;
    let mut policies = vec![Policy::NoFarField];
    if let Some(dir) = model {
        let m = FarFieldModel::load(dir)
            .with_context(|| format!("cannot load the model in {}", dir.display()))?;
        policies.push(Policy::FarField(Arc::new(FitamFarField::new(
            Arc::new(m),
            PanoramaConfig::default(),
            &cfg.trial.fitam,
        )?)));
    }
    policies.push(Policy::FarField(Arc::new(GroundTruthFarField)));
    policies.push(Policy::PerfectVision);
    let total = worlds.iter().map(|w| w.queries.len()).sum::<usize>() * policies.len();
    let pb = bar(total as u64, "trials");
    let t1 = Instant::now();
    let (records, outcomes) = eval::run_trials(&cfg, &worlds, &policies, &|| pb.inc(1))?;
    pb.finish();
    let trial_secs = t1.elapsed().as_secs_f64();
    let summaries = eval::summarize(&records, BASELINE);
    eval::write_results(out, &records, &summaries)?;
    eval::write_plots(out, &worlds, &records, &outcomes, &policies).map_err(anyhow::Error::msg)?;
    println!("{}", eval::markdown_table(&summaries, BASELINE));
    println!(
        "{} trials in {:.1} s ({:.1} trials/min on {} threads; {:.1} s total with world generation)",
        records.len(),
        trial_secs,
        records.len() as f64 / trial_secs * 60.0,
        cfg.threads,
        t0.elapsed().as_secs_f64()
    );
    println!(
        "results in {}: trials.jsonl, trials.csv, summary.json, table.md, scatter.png, paths.png",
        out.display()
    );
    Ok(())
}

static STOP: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

extern "C" fn request_stop(_: libc::c_int) {
    STOP.store(true, std::sync::atomic::Ordering::Relaxed);
}

/// `fitam bridge`: the SocketCAN sender on the iceoryx2 map and pose.
fn bridge(interface: &str, prefix: &str) -> Result<()> {
    use firmware_bridge::clock::MonotonicClock;
    use firmware_bridge::iceoryx::{IceoryxMapSource, IceoryxPoseSource};
    use firmware_bridge::sender::{SenderConfig, SpeedLimitSender};
    use firmware_bridge::socketcan_bus::SocketCanBus;
    let clock = MonotonicClock::new();
    let maps = IceoryxMapSource::connect(prefix, clock)?;
    let poses = IceoryxPoseSource::connect(prefix, clock)?;
    let mut sender = SpeedLimitSender::new(
        SenderConfig::default(),
        SocketCanBus::new(interface),
        maps,
        poses,
        clock,
    )
    .map_err(|e| anyhow::anyhow!("sender configuration: {e}"))?;
    // SAFETY: the handler only stores to an atomic.
    unsafe {
        libc::signal(
            libc::SIGINT,
            request_stop as *const () as libc::sighandler_t,
        );
        libc::signal(
            libc::SIGTERM,
            request_stop as *const () as libc::sighandler_t,
        );
    }
    eprintln!("fitam bridge: `{prefix}/fused_map` + `{prefix}/pose` → {interface}");
    sender.run_until(&STOP);
    let s = sender.stats();
    eprintln!("fitam bridge: stopped — {s:?}");
    if let Some(e) = sender.link_error() {
        bail!("{interface}: {e}");
    }
    Ok(())
}

/// `fitam watch`: one line per fused map received.
fn watch(prefix: &str, count: u64) -> Result<()> {
    use fitam_runtime::iceoryx2::node::NodeWaitFailure;
    use fitam_runtime::ipc::{self, FusedMapMsg, Topic};
    ipc::quiet_logging();
    let (node, _) = ipc::create_node("fitam_watch")?;
    let maps = ipc::subscriber::<FusedMapMsg>(&node, prefix, Topic::FusedMap)?;
    let mut seen = 0;
    while count == 0 || seen < count {
        match node.wait(std::time::Duration::from_millis(1)) {
            Ok(()) => {}
            Err(NodeWaitFailure::TerminationRequest | NodeWaitFailure::Interrupt) => break,
        }
        while let Some(s) = maps
            .receive()
            .map_err(|e| anyhow::anyhow!("receiving a map: {e:?}"))?
        {
            let m = &s.payload().0;
            let h = &m.header;
            let confident = m.costmap.iter().flatten().filter(|&&b| b != 255).count();
            println!(
                "map {} stamp {} ns origin cell ({}, {}) {}×{} at {} m, model {:016x}: {} cells known",
                h.seq,
                h.stamp_ns,
                h.origin_cell_x,
                h.origin_cell_y,
                h.width,
                h.height,
                h.resolution_m,
                h.model_id,
                confident
            );
            seen += 1;
        }
    }
    Ok(())
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Demo {
            config,
            explore_seconds,
            worlds,
            queries,
            epochs,
            relief,
            out,
        } => {
            let mut cfg: DemoConfig = match config {
                Some(path) => read_json(&path, "demo config")?,
                None => DemoConfig::default(),
            };
            if let Some(r) = relief {
                cfg = cfg.with_relief(r);
            }
            if let Some(s) = explore_seconds {
                cfg.explore.duration_s = s;
            }
            if let Some(w) = worlds {
                cfg.eval.worlds = w;
            }
            if let Some(q) = queries {
                cfg.eval.queries.count = q;
            }
            if let Some(e) = epochs {
                cfg.train.max_epochs = e;
            }
            let t = Instant::now();
            let result = demo::run(&cfg, Some(&out), true)?;
            let m = &result.model.card().metrics;
            println!("{}", result.table);
            println!(
                "model: AUC per bin {:?}; mean confidence {:.3} in distribution, out of distribution {:.3} (M = {}) vs {:.3} (M = 1)",
                m.auc_per_bin
                    .iter()
                    .map(|a| a.map(|v| (v * 1000.0).round() / 1000.0))
                    .collect::<Vec<_>>(),
                m.confidence_in_distribution.unwrap_or(f64::NAN),
                m.confidence_ood_all_members.unwrap_or(f64::NAN),
                cfg.train.members,
                m.confidence_ood_one_member.unwrap_or(f64::NAN),
            );
            let stages: Vec<String> = result
                .stage_seconds
                .iter()
                .map(|(n, s)| format!("{n} {s:.0} s"))
                .collect();
            println!(
                "done in {:.1} min ({}); model, dataset, results and plots in {}",
                t.elapsed().as_secs_f64() / 60.0,
                stages.join(", "),
                out.display()
            );
        }
        Command::Score { model, poses } => {
            let m = FarFieldModel::load(&model)
                .with_context(|| format!("cannot load the model in {}", model.display()))?;
            let cfg = EvalConfig::default();
            let worlds = eval::prepare_worlds(&cfg)?;
            let refs: Vec<_> = worlds.iter().map(|w| &w.world).collect();
            let metrics = fitam::learning::heldout_metrics(
                &m,
                &refs,
                PanoramaConfig::default(),
                &cfg.trial.fitam,
                poses,
                cfg.seed ^ 0xa0c,
            )?;
            println!("{}", serde_json::to_string_pretty(&metrics)?);
        }
        Command::Collect {
            config,
            seconds,
            out,
        } => {
            let mut cfg: DemoConfig = match config {
                Some(path) => read_json(&path, "demo config")?,
                None => DemoConfig::default(),
            };
            if let Some(s) = seconds {
                cfg.explore.duration_s = s;
            }
            let t = Instant::now();
            let world = generate(&cfg.train_world)?;
            let scene = Scene::new(&world)?;
            let renderer = Renderer::new(PanoramaConfig::default())?;
            let exploration = fitam_sim::explore::explore(
                &world,
                &scene,
                &renderer,
                &cfg.eval.trial.fitam,
                &cfg.explore,
            )?;
            let (frames, metres) = (exploration.frames.len(), exploration.distance_m);
            let log = fitam::learning::drive_log(&world, exploration);
            log.save(&out)?;
            println!(
                "{frames} panoramas over {metres:.0} m ({:.1} % of the world observed) in {:.1} s; drive log in {}",
                100.0 * log.map.observed_fraction(),
                t.elapsed().as_secs_f64(),
                out.display()
            );
        }
        Command::Train {
            log,
            config,
            resnet18,
            out,
        } => {
            let cfg: DemoConfig = match config {
                Some(path) => read_json(&path, "demo config")?,
                None => DemoConfig::default(),
            };
            let fitam = &cfg.eval.trial.fitam;
            let log = fitam_runtime::DriveLog::load(&log)
                .with_context(|| format!("cannot read the drive log in {}", log.display()))?;
            let dataset = fitam_runtime::Dataset::build(&log, fitam, &cfg.dataset)?;
            eprint!("{}", dataset.summary_table());
            dataset.save(out.join("dataset"))?;
            let width = log.frames[0].image.width;
            let card = |spec| fitam_runtime::ModelCard::new(spec, fitam, width);
            let model = match resnet18 {
                None => {
                    let (spec, weights, report) =
                        fitam_runtime::train(&dataset, &log, &cfg.train, true)?;
                    let mut c = card(spec);
                    c.training = Some(report);
                    FarFieldModel::new(c, weights)?
                }
                Some(path) => {
                    let backbone = fitam_runtime::FrozenBackbone::resnet18(&path, "")?;
                    fitam_runtime::train_frozen(&dataset, &log, &cfg.train, backbone, card, true)?.0
                }
            };
            model.save(out.join("model"))?;
            let r = model.card().training.as_ref().expect("trained");
            println!(
                "best epoch {} of {}, validation loss {:.4}, {:.0} s; model in {}",
                r.best_epoch,
                r.history.len(),
                r.best_val_loss,
                r.seconds,
                out.join("model").display()
            );
        }
        Command::DemoConfig => {
            println!("{}", serde_json::to_string_pretty(&DemoConfig::default())?)
        }
        Command::Eval {
            config,
            paper_scale,
            worlds,
            queries,
            threads,
            model,
            out,
        } => {
            let mut cfg = match (config, paper_scale) {
                (Some(path), _) => read_json(&path, "evaluation config")?,
                (None, true) => EvalConfig::paper_scale(),
                (None, false) => EvalConfig::default(),
            };
            if let Some(w) = worlds {
                cfg.worlds = w;
            }
            if let Some(q) = queries {
                cfg.queries.count = q;
            }
            if let Some(t) = threads {
                cfg.threads = t;
            }
            run_eval(cfg, model.as_deref(), &out)?;
        }
        Command::EvalConfig => {
            println!("{}", serde_json::to_string_pretty(&EvalConfig::default())?)
        }
        Command::World {
            size,
            seed,
            relief,
            out,
        } => {
            let cfg = WorldConfig::square(size, seed).with_relief(relief);
            let t = Instant::now();
            let w = generate(&cfg)?;
            world::save_with_config(&w, Some(&cfg), &out)?;
            world::preview_png(&w, out.join("preview.png"))?;
            println!("{}", w.summary());
            println!(
                "generated in {:.2} s, saved to {}",
                t.elapsed().as_secs_f64(),
                out.display()
            );
        }
        Command::Render {
            world: dir,
            x,
            y,
            yaw,
            out,
        } => {
            let w = world::load(&dir)?;
            let (wx, wy) = (
                w.width as f32 * w.resolution,
                w.height as f32 * w.resolution,
            );
            if !(0.0..wx).contains(&x) || !(0.0..wy).contains(&y) {
                bail!("camera ({x}, {y}) m lies outside the world (0..{wx} × 0..{wy} m)");
            }
            let scene = Scene::new(&w)?;
            let renderer = Renderer::new(PanoramaConfig::default())?;
            let img = renderer.render(&scene, Pose::new(x, y, yaw), 0)?;
            if let Some(parent) = out.parent() {
                std::fs::create_dir_all(parent)?;
            }
            img.save_png(&out)?;
            println!("wrote {} ({}×{})", out.display(), img.width, img.height);
        }
        Command::Run { config, model } => {
            let mut cfg = match &config {
                Some(p) => NodeConfig::load(p)?,
                None => NodeConfig::default(),
            };
            if let Some(m) = model {
                cfg.model = m;
            }
            node::run(&cfg, None)?;
        }
        Command::NodeConfig => {
            println!("{}", serde_json::to_string_pretty(&NodeConfig::default())?)
        }
        Command::SimDrive {
            model,
            config,
            worlds,
            queries,
            prefix,
            spawn_node,
            compare,
            timeout_s,
        } => {
            let mut cfg: EvalConfig = match &config {
                Some(p) => read_json(p, "evaluation config")?,
                None => EvalConfig::default(),
            };
            cfg.worlds = worlds;
            cfg.queries.count = queries;
            let m = FarFieldModel::load(&model)
                .with_context(|| format!("cannot load the model in {}", model.display()))?;
            let node = spawn_node
                .then(|| {
                    NodeProcess::spawn(&NodeConfig {
                        model: model.clone(),
                        service_prefix: prefix.clone(),
                        fitam: cfg.trial.fitam.clone(),
                        ..NodeConfig::default()
                    })
                })
                .transpose()?;
            let mut mismatches = 0;
            let results = simdrive::drive(
                &cfg,
                Arc::new(m),
                &prefix,
                std::time::Duration::from_secs_f64(timeout_s),
                compare,
                |r| {
                    let o = &r.remote;
                    print!(
                        "world {} query {}: cost {:.3} s over {:.0} m in {} iterations{}",
                        r.world,
                        r.query,
                        o.cost_s,
                        o.distance_m,
                        o.iterations,
                        o.failure
                            .as_ref()
                            .map(|f| format!(", failed: {f:?}"))
                            .unwrap_or_default()
                    );
                    if let Some(p) = &r.in_process {
                        let same = p.cost_s == o.cost_s && p.path == o.path;
                        mismatches += usize::from(!same);
                        print!(
                            "; in process {:.3} s — {}",
                            p.cost_s,
                            if same { "identical" } else { "DIFFERENT" }
                        );
                    }
                    println!();
                },
            )?;
            if let Some(n) = node {
                let status = n.stop()?;
                if !status.success() {
                    bail!("the perception node exited with {status}");
                }
            }
            if let Some(f) = results.iter().find_map(|r| r.remote.failure.as_ref()) {
                bail!("a trial through the node failed: {f:?}");
            }
            if mismatches > 0 {
                bail!(
                    "{mismatches} trial(s) differ between the node and the in-process evaluation"
                );
            }
        }
        Command::Watch { prefix, count } => watch(&prefix, count)?,
        Command::Bridge { interface, prefix } => bridge(&interface, &prefix)?,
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
