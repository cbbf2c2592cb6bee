//! `fitam sim-drive`: the simulator as the robot's sensors and actuators, the perception node
//! (`fitam run`) in another process. Per iteration of the evaluation's loop it publishes the
//! robot's pose, the rendered panorama and the local costmap over iceoryx2, waits for the
//! fused map of that stamp, and plans on it — so the whole on-robot path runs as separate
//! processes, and on the same seed a trial costs what the in-process evaluation's does.

use std::time::{Duration, Instant};

use fitam_core::CellIndex;
use fitam_ipc::{
    self as fipc, CameraFrameMsg, FrameHeader, FusedMapMsg, LOCAL_SIDE, LocalCostmapMsg,
    LocalHeader, PoseMsg, Topic,
};
use fitam_sim::eval::{BeliefError, BeliefView, FarFieldBelief, FrameContext};
use fitam_sim::render::{PanoramaConfig, Renderer};
use iceoryx2::node::Node;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::ipc;

type Pub<T> = Publisher<ipc::Service, T, ()>;

/// Simulated time between iterations: stamps are simulation time, 100 ms apart.
const TICK_NS: u64 = 100_000_000;

/// Why a step of the drive through the node failed.
#[derive(Debug, thiserror::Error)]
pub enum RemoteBeliefError {
    /// iceoryx2 refused a loan, a send or a receive.
    #[error("{what}: {reason}")]
    Ipc {
        /// The step, e.g. "publishing the pose".
        what: &'static str,
        /// iceoryx2's error, as it prints it.
        reason: String,
    },
    /// The trial has no scene to render the node's camera frame from.
    #[error("no scene to render the frame from")]
    NoScene,
    /// The renderer failed.
    #[error(transparent)]
    Render(#[from] fitam_sim::render::RenderError),
    /// A locally observed cell does not fit the local costmap message around the robot.
    #[error(
        "observed cell ({x}, {y}) lies outside the {LOCAL_SIDE}-cell local costmap around the robot"
    )]
    OutsideLocalCostmap {
        /// Cell x.
        x: i32,
        /// Cell y.
        y: i32,
    },
    /// The node published no map of this iteration's stamp in time.
    #[error(
        "no fused map of stamp {stamp_ns} ns within {timeout_s:.0} s: is `fitam run` serving these services?"
    )]
    NoMap {
        /// The iteration's stamp.
        stamp_ns: u64,
        /// How long the drive waited.
        timeout_s: f64,
    },
}

impl RemoteBeliefError {
    fn ipc(what: &'static str) -> impl FnOnce(&dyn std::fmt::Debug) -> BeliefError {
        move |e| {
            BeliefError::other(Self::Ipc {
                what,
                reason: format!("{e:?}"),
            })
        }
    }
}

/// The far-field belief of a trial, held by a perception node reached over iceoryx2.
pub struct RemoteBelief {
    node: Node<ipc::Service>,
    poses: Pub<PoseMsg>,
    frames: Pub<CameraFrameMsg>,
    locals: Pub<LocalCostmapMsg>,
    maps: Subscriber<ipc::Service, FusedMapMsg, ()>,
    renderer: Renderer,
    resolution: f32,
    timeout: Duration,
    epoch: u32,
    stamp_ns: u64,
    seq: u64,
    robot: CellIndex,
    /// Cells whose planning cost came from a confident far-field estimate last time.
    shown: Vec<CellIndex>,
    /// Radius around the robot, in cells, of every cell a frame can update (the far field's
    /// outer range edge, plus a cell for the swaths' half-open edges).
    reach: i32,
    /// Fused maps received and used.
    pub maps_used: u64,
}

impl RemoteBelief {
    /// Connects to the services under `prefix`; panoramas are rendered with `panorama`; the
    /// node's far field ends `max_range` metres from the robot.
    pub fn connect(
        prefix: &str,
        panorama: PanoramaConfig,
        resolution: f32,
        max_range: f32,
        timeout: Duration,
    ) -> anyhow::Result<Self> {
        fipc::quiet_logging();
        let (node, _) = fipc::create_node("fitam_sim_drive")?;
        Ok(Self {
            poses: fipc::publisher(&node, prefix, Topic::Pose)?,
            frames: fipc::publisher(&node, prefix, Topic::Camera)?,
            locals: fipc::publisher(&node, prefix, Topic::LocalCostmap)?,
            maps: fipc::subscriber(&node, prefix, Topic::FusedMap)?,
            node,
            renderer: Renderer::new(panorama)?,
            resolution,
            timeout,
            // Epochs from the wall clock, so a restarted drive never reuses the node's epoch.
            epoch: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_secs() as u32)
                .unwrap_or(0),
            stamp_ns: 0,
            seq: 0,
            robot: CellIndex::new(0, 0),
            shown: Vec::new(),
            reach: (max_range / resolution).ceil() as i32 + 1,
            maps_used: 0,
        })
    }

    fn publish_pose(&mut self, x: f32, y: f32, yaw: f32) -> Result<(), BeliefError> {
        let pose = PoseMsg {
            seq: self.seq,
            stamp_ns: self.stamp_ns,
            x_m: x as f64,
            y_m: y as f64,
            yaw_rad: yaw,
            map_epoch: self.epoch,
        };
        self.poses
            .send_copy(pose)
            .map(|_| ())
            .map_err(|e| RemoteBeliefError::ipc("publishing the pose")(&e))
    }
}

impl FarFieldBelief for RemoteBelief {
    fn begin(&mut self, _start: CellIndex) -> Result<(), BeliefError> {
        // A new epoch: the node starts an empty map at the first pose of this trial.
        self.epoch = self.epoch.wrapping_add(1);
        self.shown.clear();
        Ok(())
    }

    fn frame(&mut self, ctx: &FrameContext<'_>) -> Result<(), BeliefError> {
        let scene = ctx
            .scene
            .ok_or_else(|| BeliefError::other(RemoteBeliefError::NoScene))?;
        self.stamp_ns += TICK_NS;
        self.seq += 1;
        self.robot = ctx.robot;
        self.publish_pose(ctx.pose.x, ctx.pose.y, ctx.pose.yaw)?;
        let image = self
            .renderer
            .render(
                scene,
                fitam_core::Pose::new(ctx.pose.x, ctx.pose.y, ctx.left_yaw),
                ctx.frame_seed,
            )
            .map_err(|e| BeliefError::other(RemoteBeliefError::Render(e)))?;
        let camera = self.renderer.config().camera;
        let mut sample = self
            .frames
            .loan_uninit()
            .map_err(|e| RemoteBeliefError::ipc("loaning a frame")(&e))?;
        let slot = sample.payload_mut().as_mut_ptr();
        // SAFETY: the header is written whole and the pixels through a raw pointer into the
        // loaned sample; bytes past the image are never read (the header bounds them) but are
        // zeroed so that the whole payload is initialised.
        let sample = unsafe {
            std::ptr::addr_of_mut!((*slot).header).write(
                FrameHeader {
                    seq: self.seq,
                    stamp_ns: self.stamp_ns,
                    left_yaw_rad: ctx.left_yaw,
                    ..FrameHeader::default()
                }
                .with_camera(&camera),
            );
            let data = std::ptr::addr_of_mut!((*slot).data) as *mut u8;
            let n = image.rgb.len().min(fipc::FRAME_CAPACITY);
            std::ptr::copy_nonoverlapping(image.rgb.as_ptr(), data, n);
            std::ptr::write_bytes(data.add(n), 0, fipc::FRAME_CAPACITY - n);
            sample.assume_init()
        };
        sample
            .send()
            .map(|_| ())
            .map_err(|e| RemoteBeliefError::ipc("publishing the frame")(&e))
    }

    fn local(&mut self, observation: &[(CellIndex, f32)]) -> Result<(), BeliefError> {
        let half = LOCAL_SIDE as i32 / 2;
        let origin = self.robot.offset(-half, -half);
        let mut sample = self
            .locals
            .loan_uninit()
            .map_err(|e| RemoteBeliefError::ipc("loaning a local costmap")(&e))?;
        let slot = sample.payload_mut().as_mut_ptr();
        // SAFETY: header and every cost are written before assume_init.
        let sample = unsafe {
            std::ptr::addr_of_mut!((*slot).header).write(LocalHeader {
                seq: self.seq,
                stamp_ns: self.stamp_ns,
                origin_cell_x: origin.x,
                origin_cell_y: origin.y,
                width: LOCAL_SIDE as u32,
                height: LOCAL_SIDE as u32,
                resolution_m: self.resolution,
                map_epoch: self.epoch,
            });
            let cost = std::ptr::addr_of_mut!((*slot).cost) as *mut f32;
            for i in 0..LOCAL_SIDE * LOCAL_SIDE {
                cost.add(i).write(f32::NAN);
            }
            for &(c, v) in observation {
                let (col, row) = (c.x - origin.x, c.y - origin.y);
                if !(0..LOCAL_SIDE as i32).contains(&col) || !(0..LOCAL_SIDE as i32).contains(&row)
                {
                    return Err(BeliefError::other(RemoteBeliefError::OutsideLocalCostmap {
                        x: c.x,
                        y: c.y,
                    }));
                }
                cost.add(row as usize * LOCAL_SIDE + col as usize).write(v);
            }
            sample.assume_init()
        };
        sample
            .send()
            .map(|_| ())
            .map_err(|e| RemoteBeliefError::ipc("publishing the local costmap")(&e))
    }

    fn changes(
        &mut self,
        view: &BeliefView<'_>,
        out: &mut Vec<(CellIndex, f32)>,
    ) -> Result<(), BeliefError> {
        let deadline = Instant::now() + self.timeout;
        let sample = loop {
            match self
                .maps
                .receive()
                .map_err(|e| RemoteBeliefError::ipc("receiving a map")(&e))?
            {
                Some(s) if s.payload().0.header.stamp_ns == self.stamp_ns => break s,
                Some(_) => continue,
                None if Instant::now() > deadline => {
                    return Err(BeliefError::other(RemoteBeliefError::NoMap {
                        stamp_ns: self.stamp_ns,
                        timeout_s: self.timeout.as_secs_f64(),
                    }));
                }
                None => {
                    let _ = self.node.wait(Duration::from_micros(100));
                }
            }
        };
        self.maps_used += 1;
        // Read in place: the map stays in shared memory.
        let map = &sample.payload().0;
        let h = &map.header;
        // Only two kinds of cell can change between maps: those this frame's swaths updated
        // (within `reach` of the robot) and those confident last time (they may fade under
        // process noise, or leave the window). Every other cell of the window holds the unknown
        // cost, as the planner does: no scan of the 512² window.
        let (w, hgt) = (h.width as i32, h.height as i32);
        let inside = |c: CellIndex| {
            let (dx, dy) = (c.x - h.origin_cell_x, c.y - h.origin_cell_y);
            (0..w).contains(&dx) && (0..hgt).contains(&dy)
        };
        let r = self.reach;
        let near = |c: CellIndex| {
            let (dx, dy) = (c.x - self.robot.x, c.y - self.robot.y);
            dx * dx + dy * dy <= r * r
        };
        let mut candidates: Vec<CellIndex> = self
            .shown
            .iter()
            .copied()
            .filter(|&c| inside(c) && !near(c))
            .collect();
        for dy in -r..=r {
            let half = ((r * r - dy * dy) as f64).sqrt() as i32;
            candidates.extend(
                (-half..=half)
                    .map(|dx| self.robot.offset(dx, dy))
                    .filter(|&c| inside(c)),
            );
        }
        // In the window's row-major order, as a scan of the map would list them.
        candidates.sort_unstable_by_key(|c| (c.y, c.x));
        let mut shown = Vec::with_capacity(self.shown.len());
        for cell in candidates {
            if view.world.index(cell).is_none() || view.is_known(cell) {
                continue;
            }
            let (col, row) = (cell.x - h.origin_cell_x, cell.y - h.origin_cell_y);
            let cost = map.cost[row as usize][col as usize].max(view.min_cost);
            if cost != view.unknown_cost {
                shown.push(cell);
            }
            if view.planner.cost(cell) != cost {
                out.push((cell, cost));
            }
        }
        // Cells shown before that have left the window are unknown again.
        for &c in &self.shown {
            if !inside(c) && !view.is_known(c) && view.planner.cost(c) != view.unknown_cost {
                out.push((c, view.unknown_cost));
            }
        }
        self.shown = shown;
        Ok(())
    }
}

/// One trial driven through the node, beside the in-process evaluation of the same trial.
#[derive(Debug, Clone, PartialEq)]
pub struct DriveResult {
    /// World index.
    pub world: usize,
    /// Query index.
    pub query: usize,
    /// Outcome through the node.
    pub remote: fitam_sim::eval::TrialOutcome,
    /// Outcome in process (when compared).
    pub in_process: Option<fitam_sim::eval::TrialOutcome>,
}

/// Drives every trial of `cfg` through the node serving `prefix`; with `compare`, also runs
/// each in process with `model` for the check that both agree.
pub fn drive(
    cfg: &fitam_sim::eval::EvalConfig,
    model: std::sync::Arc<fitam_runtime::FarFieldModel>,
    prefix: &str,
    timeout: Duration,
    compare: bool,
    mut report: impl FnMut(&DriveResult),
) -> anyhow::Result<Vec<DriveResult>> {
    use fitam_sim::eval::{Policy, TrialRunner, prepare_worlds, trial_seed};
    use fitam_sim::render::Scene;

    let panorama = PanoramaConfig::default();
    let fitam = &cfg.trial.fitam;
    let predictor = crate::experiment::predictors::FitamFarField::new(model, panorama, fitam)?;
    let policy = Policy::FarField(std::sync::Arc::new(predictor));
    let runner = TrialRunner::new(cfg.trial.clone())?;
    let mut belief = RemoteBelief::connect(
        prefix,
        panorama,
        fitam.map.resolution,
        fitam.polar.max_range(),
        timeout,
    )?;
    let worlds = prepare_worlds(cfg)?;
    let mut results = Vec::new();
    for (w, tw) in worlds.iter().enumerate() {
        let scene = Scene::new(&tw.world)?;
        for (q, pq) in tw.queries.iter().enumerate() {
            let seed = trial_seed(cfg, w, q);
            let remote =
                runner.run_with_belief(&tw.world, Some(&scene), pq.query, &mut belief, seed);
            let in_process = compare
                .then(|| runner.run_with_scene(&tw.world, Some(&scene), pq.query, &policy, seed));
            let r = DriveResult {
                world: w,
                query: q,
                remote,
                in_process,
            };
            report(&r);
            results.push(r);
        }
    }
    Ok(results)
}

/// A perception node started as a child process (`fitam run --config …`), stopped with
/// SIGTERM when dropped.
pub struct NodeProcess {
    child: std::process::Child,
    config: std::path::PathBuf,
}

impl NodeProcess {
    /// Starts `fitam run` with `cfg` (written to a temporary file) from this executable.
    pub fn spawn(cfg: &fitam_runtime::node::NodeConfig) -> anyhow::Result<Self> {
        let path = std::env::temp_dir().join(format!(
            "fitam-node-{}-{}.json",
            std::process::id(),
            cfg.service_prefix.replace('/', "_")
        ));
        // The file lives elsewhere: give it the model's absolute path (relative ones resolve
        // against the file's folder).
        let cfg = fitam_runtime::node::NodeConfig {
            model: std::path::absolute(&cfg.model)?,
            ..cfg.clone()
        };
        std::fs::write(&path, serde_json::to_string_pretty(&cfg)?)?;
        let exe = std::env::current_exe()?;
        let child = std::process::Command::new(exe)
            .arg("run")
            .arg("--config")
            .arg(&path)
            .spawn()?;
        Ok(Self {
            child,
            config: path,
        })
    }

    /// Stops the node with SIGTERM and waits for it; its exit status.
    pub fn stop(mut self) -> anyhow::Result<std::process::ExitStatus> {
        self.terminate()
    }

    fn terminate(&mut self) -> anyhow::Result<std::process::ExitStatus> {
        // SAFETY: plain syscall on our own child's pid.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        Ok(self.child.wait()?)
    }
}

impl Drop for NodeProcess {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.terminate();
        }
        let _ = std::fs::remove_file(&self.config);
    }
}
