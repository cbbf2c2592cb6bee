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
