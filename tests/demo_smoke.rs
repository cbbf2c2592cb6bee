//! `fitam demo` end to end on a tiny configuration: every stage runs, writes its artefacts,
//! and the trained model is evaluated in the closed loop beside the other policies.

use fitam::experiment::demo::{DemoConfig, run};
use fitam_runtime::{ConvLayer, FarFieldModel};

#[test]
fn tiny_demo_runs_every_stage() {
    let mut cfg = DemoConfig {
        train_world: fitam_sim::worldgen::WorldConfig::square(400.0, 99),
        ..DemoConfig::default()
    };
    cfg.explore.duration_s = 150.0;
    cfg.train.members = 3;
    cfg.train.layers = vec![ConvLayer::new(4, 8), ConvLayer::new(2, 8)];
    cfg.train.max_epochs = 2;
    cfg.dataset.balancing = fitam_learn::Balancing::CostClass {
        max_imbalance_ratio: 2.0,
    };
    cfg.eval.worlds = 1;
    cfg.eval.world = fitam_sim::worldgen::WorldConfig::square(400.0, 0);
    cfg.eval.queries.count = 2;
    cfg.eval.queries.min_distance_m = 150.0;
    cfg.heldout_poses = 3;
    cfg.hadsell.max_per_class = 150;
    cfg.hadsell.max_epochs = 2;
    let out = std::env::temp_dir().join(format!("fitam-demo-smoke-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let result = run(&cfg, Some(&out), false).unwrap();

    let policies: Vec<&str> = result.records.iter().map(|r| r.policy.as_str()).collect();
    for p in ["No FF", "FITAM", "Hadsell", "GT FF", "Perfect Vision"] {
        assert_eq!(
            policies.iter().filter(|&&q| q == p).count(),
            2,
            "{p}: {policies:?}"
        );
    }
    assert!(result.table.contains("| FITAM |"), "{}", result.table);
    assert!(result.table.contains("| Hadsell |"), "{}", result.table);
    assert!(result.hadsell.samples > 0 && result.hadsell.samples <= 300);
    assert!(result.hadsell.history.len() <= 2);
    let m = &result.model.card().metrics;
    assert_eq!(m.auc_per_bin.len(), 3);
    // The held-out scores are consistent: every scored sample is in its bin's confusion matrix.
    assert!(m.samples_per_bin.iter().sum::<usize>() > 0, "{m:?}");
    for (k, confusion) in m.confusion_per_bin.iter().enumerate() {
        let n: usize = confusion.iter().flatten().sum();
        assert_eq!(n, m.samples_per_bin[k], "bin {k}");
    }
    // A mean max p̄ is ≥ 1/3 for any three-class model (issue 16: the old check could not
    // fail); a trained ensemble is not uniform, so it is strictly above.
    let c = m.confidence_in_distribution.unwrap();
    assert!(c > 1.0 / 3.0 + 1e-3 && c <= 1.0, "confidence {c}");
    for f in [
        "dataset/dataset.json",
        "dataset/samples.csv",
        "model/model.safetensors",
        "model/model.json",
        "eval/table.md",
        "eval/scatter.png",
        "eval/paths.png",
        "hadsell/report.json",
        "hadsell/model.safetensors",
    ] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    // The written model loads and carries its training record.
    let back = FarFieldModel::load(out.join("model")).unwrap();
    assert_eq!(back.card(), result.model.card());
    assert!(back.card().training.as_ref().unwrap().history.len() <= 2);
}
