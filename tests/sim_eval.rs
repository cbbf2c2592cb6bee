//! The simulated evaluation end to end on a tiny seeded configuration.

use std::sync::Arc;

use fitam_sim::eval::{self, BASELINE, EvalConfig, GroundTruthFarField, Policy, QueryConfig};
use fitam_sim::worldgen::WorldConfig;

fn tiny(threads: usize) -> EvalConfig {
    EvalConfig {
        seed: 11,
        worlds: 2,
        world: WorldConfig::square(320.0, 0),
        queries: QueryConfig {
            count: 3,
            min_distance_m: 150.0,
            edge_margin_m: 30.0,
            ..QueryConfig::default()
        },
        threads,
        ..EvalConfig::default()
    }
}

fn policies() -> Vec<Policy> {
    vec![
        Policy::NoFarField,
        Policy::FarField(Arc::new(GroundTruthFarField)),
        Policy::PerfectVision,
    ]
}

#[test]
fn evaluation_is_deterministic_across_runs_and_thread_counts_and_far_field_helps() {
    let cfg = tiny(2);
    let worlds = eval::prepare_worlds(&cfg).unwrap();
    let (a, paths_a) = eval::run_trials(&cfg, &worlds, &policies(), &|| {}).unwrap();
    let (b, paths_b) = eval::run_trials(
        &tiny(1),
        &eval::prepare_worlds(&tiny(1)).unwrap(),
        &policies(),
        &|| {},
    )
    .unwrap();
    assert_eq!(a, b, "results depend on the run or the thread count");
    assert_eq!(paths_a, paths_b);
    assert_eq!(a.len(), 2 * 3 * 3);

    // Every trial reached its goal, paid at least the optimal cost, and drove a connected path.
    for (r, o) in a.iter().zip(&paths_a) {
        assert!(r.reached_goal, "{r:?}");
        assert!(
            r.cost_s >= r.optimal_cost_s * (1.0 - 1e-6),
            "cheaper than optimal: {r:?}"
        );
        assert_eq!(o.path.first().map(|c| (c.x, c.y)), Some(r.start));
        assert_eq!(o.path.last().map(|c| (c.x, c.y)), Some(r.goal));
        assert!(
            o.path
                .windows(2)
                .all(|w| (w[0].x - w[1].x).abs() <= 1 && (w[0].y - w[1].y).abs() <= 1)
        );
    }
    // With the true far field (and with a 100 m unoccluded view) trials get cheaper on average.
    let s = eval::summarize(&a, BASELINE);
    for method in ["GT FF", "Perfect Vision"] {
        let m = s.iter().find(|m| m.method == method).unwrap();
        assert!(
            m.avg_diff_pct.mean > 0.0,
            "{method} did not lower the average cost: {m:?}"
        );
    }
    let dir = std::env::temp_dir().join(format!("fitam-eval-{}", std::process::id()));
    eval::write_results(&dir, &a, &s).unwrap();
    let jsonl = std::fs::read_to_string(dir.join("trials.jsonl")).unwrap();
    assert_eq!(jsonl.lines().count(), a.len());
    let back: eval::TrialRecord = serde_json::from_str(jsonl.lines().next().unwrap()).unwrap();
    assert_eq!(back, a[0]);
    assert!(
        std::fs::read_to_string(dir.join("table.md"))
            .unwrap()
            .contains("| GT FF |")
    );
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn impossible_queries_are_a_clear_error() {
    let cfg = EvalConfig {
        queries: QueryConfig {
            count: 2,
            min_distance_m: 5000.0,
            max_attempts: 50,
            ..QueryConfig::default()
        },
        ..tiny(1)
    };
    let err = eval::prepare_worlds(&cfg)
        .err()
        .expect("a 320 m world has no 5 km queries");
    // The world's index, then the cause, each once.
    let err = fitam_core::ErrorChain(&err).to_string();
    assert!(
        err.starts_with("world 0: ") && err.matches("min_distance_m").count() == 1,
        "{err}"
    );
}

/// The evaluation's settings are checked before any world is generated, naming the field
/// (issue 16: `threads: 0` ran on every core, a negative `min_distance_m` was accepted, and
/// `max_attempts: 0` advised lowering `min_distance_m`).
#[test]
fn evaluation_settings_are_checked_before_any_world() {
    let mut cfg = tiny(1);
    cfg.threads = 0;
    let err = eval::prepare_worlds(&cfg).err().expect("threads 0");
    assert!(matches!(err, eval::EvalError::NoThreads), "{err}");

    let mut cfg = tiny(1);
    cfg.queries.min_distance_m = -5.0;
    let err = eval::prepare_worlds(&cfg).err().expect("negative distance");
    assert!(err.to_string().contains("queries.min_distance_m"), "{err}");

    let mut cfg = tiny(1);
    cfg.queries.max_attempts = 0;
    let err = eval::prepare_worlds(&cfg).err().expect("no draws");
    let msg = err.to_string();
    assert!(
        msg.contains("queries.max_attempts") && !msg.contains("lower min_distance_m"),
        "{msg}"
    );
    assert!(tiny(1).validate().is_ok());
}

/// The sense–plan–act loop's three rules (issue 16: untested): a replan drives at most
/// `movement_per_replan_m`, never onto a cell it has not observed, and a trial stops at
/// `max_iterations`.
#[test]
fn the_loop_caps_travel_stops_at_unobserved_cells_and_limits_iterations() {
    use fitam_sim::eval::{TrialFailure, TrialRunner};
    let cfg = tiny(1);
    let worlds = eval::prepare_worlds(&cfg).unwrap();
    let tw = &worlds[0];
    // A diagonal step is √2 m: a replan may stop up to one step short of its cap.
    let step = std::f64::consts::SQRT_2;

    // The iteration limit: 3 replans on a ≥ 150 m query cannot reach the goal.
    let limited = TrialRunner::new(fitam_sim::eval::TrialConfig {
        max_iterations: 3,
        ..cfg.trial.clone()
    })
    .unwrap();
    let q = tw.queries[0].query;
    let o = limited.run(&tw.world, q, &Policy::NoFarField, 1);
    assert_eq!(o.failure, Some(TrialFailure::IterationLimit));
    assert!(!o.reached_goal && o.iterations == 3, "{o:?}");
    assert!(o.distance_m <= 3.0 * 20.0, "{}", o.distance_m);

    for pq in &tw.queries {
        // The 20 m cap, on the default loop: never more than 20 m per replan.
        let runner = TrialRunner::new(cfg.trial.clone()).unwrap();
        let o = runner.run(&tw.world, pq.query, &Policy::PerfectVision, 1);
        assert!(o.reached_goal, "{o:?}");
        assert!(
            o.distance_m <= o.iterations as f64 * 20.0,
            "{} m in {} replans",
            o.distance_m,
            o.iterations
        );
        // Without the cap, No FF still stops at the first cell it has not observed: within
        // its 25 m sensing radius of where the replan started, so one replan drives at most
        // about the radius (a path can bend inside the disk: allow twice that).
        let uncapped = TrialRunner::new(fitam_sim::eval::TrialConfig {
            movement_per_replan_m: 10_000.0,
            ..cfg.trial.clone()
        })
        .unwrap();
        let o = uncapped.run(&tw.world, pq.query, &Policy::NoFarField, 1);
        assert!(o.reached_goal, "{o:?}");
        let per_replan = o.distance_m / o.iterations as f64;
        assert!(
            o.iterations > 1 && per_replan <= 2.0 * 25.0 + step,
            "{} m in {} replans",
            o.distance_m,
            o.iterations
        );
    }
}
