//! The trial loop's shortcuts change no result: trials that start from a shared prior plan
//! drive the same paths, at the same costs, as trials that plan from scratch.

use std::sync::Arc;

use fitam_sim::eval::{
    self, EvalConfig, GroundTruthFarField, Policy, QueryConfig, TrialOutcome, TrialRunner,
};
use fitam_sim::worldgen::WorldConfig;

fn config() -> EvalConfig {
    EvalConfig {
        seed: 23,
        worlds: 2,
        world: WorldConfig::square(400.0, 0),
        queries: QueryConfig {
            count: 3,
            min_distance_m: 200.0,
            edge_margin_m: 30.0,
            ..QueryConfig::default()
        },
        threads: 1,
        ..EvalConfig::default()
    }
}

fn run(runner: &TrialRunner, cfg: &EvalConfig, worlds: &[eval::TestWorld]) -> Vec<TrialOutcome> {
    let policies = [
        Policy::NoFarField,
        Policy::FarField(Arc::new(GroundTruthFarField)),
        Policy::PerfectVision,
    ];
    let mut out = Vec::new();
    for (w, tw) in worlds.iter().enumerate() {
        for (q, pq) in tw.queries.iter().enumerate() {
            for p in &policies {
                out.push(runner.run(&tw.world, pq.query, p, eval::trial_seed(cfg, w, q)));
            }
        }
    }
    out
}

#[test]
fn shared_prior_plans_drive_the_same_paths() {
    let cfg = config();
    let worlds = eval::prepare_worlds(&cfg).unwrap();
    let scratch = run(&TrialRunner::new(cfg.trial.clone()).unwrap(), &cfg, &worlds);
    // One slot: every query's prior is made, shared by its three policies, then evicted.
    let shared = TrialRunner::new(cfg.trial.clone())
        .unwrap()
        .with_prior_plans(1);
    let shared = run(&shared, &cfg, &worlds);
    assert_eq!(scratch.len(), 18);
    assert!(scratch.iter().all(|o| o.reached_goal), "{scratch:?}");
    for (i, (a, b)) in scratch.iter().zip(&shared).enumerate() {
        assert_eq!(a.path, b.path, "trial {i}");
        assert_eq!(a.cost_s.to_bits(), b.cost_s.to_bits(), "trial {i}");
        assert_eq!(a, b, "trial {i}");
    }
}
