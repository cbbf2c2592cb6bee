//! A local planner consuming the fused map: an MPPI sampler (model-predictive path integral
//! control, Williams et al. 2017) over a unicycle, reading the map in place in shared memory.
//!
//! ```text
//! cargo run --release --example mppi_planner -- --goal-x 300 --goal-y 250 [--prefix fitam]
//! ```
//!
//! Per map it rolls out `SAMPLES` perturbed control sequences over the horizon, scores each by
//! the time it takes across the map (cost in s/m × distance; untraversable or off-map cells
//! are a large penalty) plus the distance left to the goal at the unknown cost, and takes the
//! exponentially weighted mean (temperature λ) as the new nominal sequence. The first control
//! is the command. A map older than `--max-age-ms` (by its stamp, on the publisher's clock)
//! gives a stop command instead: never plan on a stale map.

use std::time::Duration;

use fitam_core::message::FusedMap;
use fitam_ipc::{self as ipc, FusedMapMsg, MAP_WINDOW, PoseMsg, Topic};
use iceoryx2::node::NodeWaitFailure;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

const SAMPLES: usize = 256;
const HORIZON: usize = 40;
const DT: f32 = 0.25;
/// Added per metre on untraversable, unknown-to-the-map or off-map cells, s/m.
const BLOCKED_COST: f32 = 100.0;
/// What each metre still to go at the horizon's end costs, s/m: the planner's unknown cost, so
/// progress over cheaper terrain pays and a detour beats a slow patch.
const GOAL_WEIGHT: f32 = 1.0;

/// Unicycle state: x, y (m, world frame), yaw (rad).
#[derive(Debug, Clone, Copy, PartialEq)]
struct State {
    x: f32,
    y: f32,
    yaw: f32,
}

/// Control: forward speed (m/s), yaw rate (rad/s).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
struct Control {
    v: f32,
    w: f32,
}

struct Mppi {
    nominal: Vec<Control>,
    max_speed: f32,
    sigma: Control,
    lambda: f32,
    rng: ChaCha8Rng,
    samples: Vec<Vec<Control>>,
    costs: Vec<f32>,
}

/// Cost per metre at world point (x, y) of a map: the planning cost, or the penalty where the
/// map has nothing (off the window) or the cell is untraversable.
fn cost_at<const W: usize, const H: usize>(map: &FusedMap<W, H>, x: f32, y: f32) -> f32 {
    let h = &map.header;
    let col = ((x as f64 - h.origin_x_m) / h.resolution_m as f64).round();
    let row = ((y as f64 - h.origin_y_m) / h.resolution_m as f64).round();
    if col < 0.0 || row < 0.0 || col >= W as f64 || row >= H as f64 {
        return BLOCKED_COST;
    }
    let c = map.cost[row as usize][col as usize];
    if c.is_finite() { c } else { BLOCKED_COST }
}

impl Mppi {
    fn new(max_speed: f32, seed: u64) -> Self {
        Self {
            nominal: vec![Control::default(); HORIZON],
            max_speed,
            sigma: Control { v: 1.0, w: 0.6 },
            lambda: 1.0,
            rng: ChaCha8Rng::seed_from_u64(seed),
            samples: vec![vec![Control::default(); HORIZON]; SAMPLES],
            costs: vec![0.0; SAMPLES],
        }
    }

    /// One MPPI iteration from `s` towards `goal` on `map`; returns the command.
    fn step<const W: usize, const H: usize>(
        &mut self,
        map: &FusedMap<W, H>,
        s: State,
        goal: (f32, f32),
    ) -> Control {
        for k in 0..SAMPLES {
            let mut st = s;
            let mut cost = 0.0;
            for t in 0..HORIZON {
                let n = &self.nominal[t];
                // Sample 0 keeps the nominal sequence itself.
                let (dv, dw) = if k == 0 {
                    (0.0, 0.0)
                } else {
                    (gauss(&mut self.rng), gauss(&mut self.rng))
                };
                let u = Control {
                    v: (n.v + self.sigma.v * dv).clamp(0.0, self.max_speed),
                    w: (n.w + self.sigma.w * dw).clamp(-1.0, 1.0),
                };
                self.samples[k][t] = u;
                st.yaw += u.w * DT;
                st.x += u.v * st.yaw.cos() * DT;
                st.y += u.v * st.yaw.sin() * DT;
                cost += cost_at(map, st.x, st.y) * u.v * DT;
            }
            let left = ((goal.0 - st.x).powi(2) + (goal.1 - st.y).powi(2)).sqrt();
            self.costs[k] = cost + left * GOAL_WEIGHT;
        }
        let best = self.costs.iter().copied().fold(f32::INFINITY, f32::min);
        let weights: Vec<f32> = self
            .costs
            .iter()
            .map(|c| (-(c - best) / self.lambda).exp())
            .collect();
        let total: f32 = weights.iter().sum();
        for t in 0..HORIZON {
            let (mut v, mut w) = (0.0, 0.0);
            for (wk, seq) in weights.iter().zip(&self.samples) {
                v += wk * seq[t].v;
                w += wk * seq[t].w;
            }
            self.nominal[t] = Control {
                v: v / total,
                w: w / total,
            };
        }
        let command = self.nominal[0];
        // Warm start: shift the sequence by one step.
        self.nominal.rotate_left(1);
        self.nominal[HORIZON - 1] = self.nominal[HORIZON - 2];
        command
    }
}

/// A standard normal sample (Box–Muller).
fn gauss(rng: &mut ChaCha8Rng) -> f32 {
    let u1: f32 = rng.random_range(f32::EPSILON..1.0);
    let u2: f32 = rng.random();
    (-2.0 * u1.ln()).sqrt() * (std::f32::consts::TAU * u2).cos()
}

/// Plans with MPPI on the node's fused map (see the module documentation).
#[derive(clap::Parser)]
struct Args {
    /// Goal, world x in metres.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    goal_x: f32,
    /// Goal, world y in metres.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    goal_y: f32,
    /// A map older than this (against the newest pose) stops the robot.
    #[arg(long, default_value_t = 500.0)]
    max_age_ms: f64,
    /// Top speed of the rollouts, m/s.
    #[arg(long, default_value_t = 5.0)]
    max_speed: f32,
    /// Plans this many times, then exits (0: until SIGINT/SIGTERM).
    #[arg(long, default_value_t = 0)]
    count: u64,
    /// Service prefix of the node's topics.
    #[arg(long, default_value = "fitam")]
    prefix: String,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Args = clap::Parser::parse();
    let goal = (args.goal_x, args.goal_y);
    let max_age_ns = (args.max_age_ms * 1e6) as u64;
    let (max_speed, count, prefix) = (args.max_speed, args.count, args.prefix);

    ipc::quiet_logging();
    let (node, _) = ipc::create_node("fitam_mppi_example")?;
    let maps = ipc::subscriber::<FusedMapMsg>(&node, &prefix, Topic::FusedMap)?;
    let poses = ipc::subscriber::<PoseMsg>(&node, &prefix, Topic::Pose)?;
    eprintln!(
        "mppi: planning to ({}, {}) on `{}` ({MAP_WINDOW}² cells)",
        goal.0,
        goal.1,
        Topic::FusedMap.service_name(&prefix)
    );
    let mut mppi = Mppi::new(max_speed, 7);
    let mut pose: Option<PoseMsg> = None;
    let mut planned = 0u64;
    while count == 0 || planned < count {
        match node.wait(Duration::from_millis(1)) {
            Ok(()) => {}
            Err(NodeWaitFailure::TerminationRequest | NodeWaitFailure::Interrupt) => break,
        }
        while let Some(p) = poses.receive()? {
            pose = Some(*p.payload());
        }
        let Some(sample) = maps.receive()? else {
            continue;
        };
        let Some(p) = pose else { continue };
        // Borrowed in place from shared memory: no copy of the 2.4 MB map.
        let map = &sample.payload().0;
        let age = p.stamp_ns.saturating_sub(map.header.stamp_ns);
        let command = if age > max_age_ns {
            eprintln!(
                "mppi: map {} is {} ms old: stop",
                map.header.seq,
                age / 1_000_000
            );
            Control::default()
        } else {
            let s = State {
                x: p.x_m as f32,
                y: p.y_m as f32,
                yaw: p.yaw_rad,
            };
            mppi.step(map, s, goal)
        };
        println!(
            "map {}: v {:.2} m/s, ω {:.2} rad/s",
            map.header.seq, command.v, command.w
        );
        planned += 1;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const N: usize = 64;

    /// A 64 m map at 1 m, cost 0.2 s/m, with a slow band (10 s/m) from x = 20 to 40 m except
    /// for a fast gap at y ≥ 44 m.
    fn map() -> Box<FusedMap<N, N>> {
        let mut m = Box::new(FusedMap::<N, N>::zeroed());
        m.header.resolution_m = 1.0;
        m.header.byte_min_cost = 0.2;
        for r in 0..N {
            for c in 0..N {
                let slow = (20..40).contains(&c) && r < 44;
                m.cost[r][c] = if slow { 10.0 } else { 0.2 };
            }
        }
        m
    }

    fn drive(m: &FusedMap<N, N>, start: State, goal: (f32, f32), steps: usize) -> Vec<State> {
        let mut mppi = Mppi::new(5.0, 1);
        let mut s = start;
        let mut trace = vec![s];
        for _ in 0..steps {
            let u = mppi.step(m, s, goal);
            s.yaw += u.w * DT;
            s.x += u.v * s.yaw.cos() * DT;
            s.y += u.v * s.yaw.sin() * DT;
            trace.push(s);
        }
        trace
    }

    #[test]
    fn cost_lookup_follows_the_header() {
        let mut m = map();
        assert_eq!(cost_at(&m, 30.0, 10.0), 10.0);
        assert_eq!(cost_at(&m, 10.0, 10.0), 0.2);
        assert_eq!(cost_at(&m, -5.0, 10.0), BLOCKED_COST);
        m.header.origin_x_m = 100.0;
        assert_eq!(cost_at(&m, 130.0, 10.0), 10.0);
        m.cost[10][30] = f32::INFINITY;
        assert_eq!(cost_at(&m, 130.0, 10.0), BLOCKED_COST);
    }

    #[test]
    fn the_sampler_reaches_the_goal_through_the_fast_gap() {
        let m = map();
        let trace = drive(
            &m,
            State {
                x: 8.0,
                y: 30.0,
                yaw: 0.0,
            },
            (55.0, 30.0),
            240,
        );
        let closest = trace
            .iter()
            .map(|s| ((s.x - 55.0).powi(2) + (s.y - 30.0).powi(2)).sqrt())
            .fold(f32::INFINITY, f32::min);
        // A unicycle at 5 m/s moves 1.25 m per control step: a 5 m goal tolerance.
        assert!(closest < 5.0, "came no closer than {closest} m to the goal");
        // It crossed the band (x 20–40) through the gap, not through the slow cells.
        let crossing: Vec<_> = trace
            .iter()
            .filter(|s| (22.0..38.0).contains(&s.x))
            .collect();
        assert!(!crossing.is_empty());
        assert!(
            crossing.iter().all(|s| s.y >= 43.0),
            "crossed the slow band at y = {:?}",
            crossing.iter().map(|s| s.y).collect::<Vec<_>>()
        );
    }
}
