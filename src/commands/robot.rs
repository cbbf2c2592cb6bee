//! The commands that run on (or stand in for) the robot: the perception node, the simulator
//! driven through it, the CAN bridge and the map watcher.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use fitam::experiment::sim_drive::{self, NodeProcess};
use fitam_runtime::FarFieldModel;
use fitam_runtime::node::{self, NodeConfig};
use fitam_sim::eval::EvalConfig;

use super::config::read_json;

static STOP: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

extern "C" fn request_stop(_: libc::c_int) {
    STOP.store(true, std::sync::atomic::Ordering::Relaxed);
}

/// `fitam bridge`: the SocketCAN sender on the iceoryx2 map and pose.
pub fn bridge(args: BridgeArgs) -> Result<()> {
    let BridgeArgs { interface, prefix } = args;
    use firmware_bridge::clock::MonotonicClock;
    use firmware_bridge::iceoryx::{IceoryxMapSource, IceoryxPoseSource};
    use firmware_bridge::sender::{SenderConfig, SpeedLimitSender};
    use firmware_bridge::socketcan_bus::SocketCanBus;
    let clock = MonotonicClock::new();
    let maps = IceoryxMapSource::connect(&prefix, clock)?;
    let poses = IceoryxPoseSource::connect(&prefix, clock)?;
    let mut sender = SpeedLimitSender::new(
        SenderConfig::default(),
        SocketCanBus::new(&interface),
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
    log::info!("`{prefix}/fused_map` + `{prefix}/pose` → {interface}");
    sender.run_until(&STOP);
    let s = sender.stats();
    log::info!("stopped — {s:?}");
    if let Some(e) = sender.link_error() {
        bail!("{interface}: {e}");
    }
    Ok(())
}

/// `fitam watch`: one line per fused map received.
pub fn watch(args: WatchArgs) -> Result<()> {
    let WatchArgs { prefix, count } = args;
    use fitam_ipc::{FusedMapMsg, Topic};
    use iceoryx2::node::NodeWaitFailure;
    fitam_ipc::quiet_logging();
    let (node, _) = fitam_ipc::create_node("fitam_watch")?;
    let maps = fitam_ipc::subscriber::<FusedMapMsg>(&node, &prefix, Topic::FusedMap)?;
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

#[derive(clap::Args)]
pub struct RunArgs {
    /// Node configuration (JSON, see `fitam node-config`); defaults otherwise.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Model directory (overrides the configuration's).
    #[arg(long)]
    pub model: Option<PathBuf>,
}

/// `fitam run`.
pub fn run(args: RunArgs) -> Result<()> {
    let RunArgs { config, model } = args;

    let mut cfg = match &config {
        Some(p) => NodeConfig::load(p)?,
        None => NodeConfig::default(),
    };
    if let Some(m) = model {
        cfg.model = m;
    }
    node::run(&cfg, None)?;
    Ok(())
}

/// `fitam node-config`.
pub fn node_config() -> Result<()> {
    println!("{}", serde_json::to_string_pretty(&NodeConfig::default())?);
    Ok(())
}

#[derive(clap::Args)]
pub struct SimDriveArgs {
    /// Model directory (the node's model; also used in process with --compare).
    #[arg(long, default_value = "out/demo/model")]
    pub model: PathBuf,
    /// Evaluation configuration (JSON, see `fitam eval-config`); its trial settings must
    /// match the node's.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Number of worlds (overrides the configuration).
    #[arg(long, default_value_t = 1)]
    pub worlds: usize,
    /// Queries per world (overrides the configuration).
    #[arg(long, default_value_t = 2)]
    pub queries: usize,
    /// Service prefix.
    #[arg(long, default_value = "fitam")]
    pub prefix: String,
    /// Start `fitam run` as a child process for the drive (and stop it after).
    #[arg(long)]
    pub spawn_node: bool,
    /// Also run each trial in process and fail unless both cost the same.
    #[arg(long)]
    pub compare: bool,
    /// Seconds to wait for each fused map.
    #[arg(long, default_value_t = 60.0)]
    pub timeout_s: f64,
}

/// `fitam sim-drive`.
pub fn sim_drive(args: SimDriveArgs) -> Result<()> {
    let SimDriveArgs {
        model,
        config,
        worlds,
        queries,
        prefix,
        spawn_node,
        compare,
        timeout_s,
    } = args;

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
    let results = sim_drive::drive(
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
        bail!("{mismatches} trial(s) differ between the node and the in-process evaluation");
    }
    Ok(())
}

#[derive(clap::Args)]
pub struct BridgeArgs {
    /// SocketCAN interface (e.g. can0, vcan0).
    #[arg(long, default_value = "can0")]
    pub interface: String,
    /// Service prefix.
    #[arg(long, default_value = "fitam")]
    pub prefix: String,
}

#[derive(clap::Args)]
pub struct WatchArgs {
    /// Service prefix.
    #[arg(long, default_value = "fitam")]
    pub prefix: String,
    /// Stop after this many maps (0: run until interrupted).
    #[arg(long, default_value_t = 0)]
    pub count: u64,
}
