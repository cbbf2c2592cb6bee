//! `fitam ablate` end to end on a tiny configuration: every family's rows train their own
//! models (II-2's rows share one), all rows run on the same queries beside No FF, GT FF and
//! Perfect Vision, and Table II is written with the paper's figures beside.

use std::collections::BTreeSet;

use fitam::experiment::ablate::{AblateConfig, Family, model_count, run, train_model};
use fitam_runtime::{ConvLayer, FarFieldModel};

fn tiny() -> AblateConfig {
    let mut cfg = AblateConfig::default();
    let demo = &mut cfg.demo;
    demo.train_world = fitam_sim::worldgen::WorldConfig::square(400.0, 99);
    demo.explore.duration_s = 240.0;
    demo.train.members = 2;
    demo.train.layers = vec![ConvLayer::new(4, 8), ConvLayer::new(2, 8)];
    demo.train.max_epochs = 1;
    demo.dataset.balancing = fitam_learn::Balancing::CostClass {
        max_imbalance_ratio: 2.0,
    };
    demo.eval.worlds = 1;
    demo.eval.world = fitam_sim::worldgen::WorldConfig::square(400.0, 0);
    demo.eval.queries.count = 2;
    demo.eval.queries.min_distance_m = 150.0;
    cfg.families = vec![
        Family::CollectionTime,
        Family::MaxDistance,
        Family::RangeBins,
        Family::HeadingBins,
        Family::Classes,
    ];
    cfg.collection_s = vec![180.0, 240.0];
    cfg.long_range_m = 125.0;
    cfg.max_distance_m = vec![50.0, 125.0];
    cfg.range_bins = vec![2];
    cfg.heading_bins = vec![8];
    cfg.classes = vec![2];
    cfg
}

#[test]
fn tiny_ablation_trains_every_row_and_writes_table_ii() {
    let cfg = tiny();
    let out = std::env::temp_dir().join(format!("fitam-ablate-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    let result = run(&cfg, Some(&out), false).unwrap();

    // 2 + 1 + 1 + 1 + 1 models; II-2's two rows share one.
    let names: Vec<&str> = result
        .train_seconds
        .iter()
        .map(|(n, _)| n.as_str())
        .collect();
    assert_eq!(
        names,
        [
            "II-1-3min",
            "II-1-4min",
            "II-2-4x25m",
            "II-3-2",
            "II-4-8",
            "II-6-2"
        ]
    );
    let policies: BTreeSet<&str> = result.records.iter().map(|r| r.policy.as_str()).collect();
    for p in [
        "No FF",
        "II-1 3 min",
        "II-1 4 min",
        "II-2 50 m",
        "II-2 125 m",
        "II-3 2",
        "II-4 8",
        "II-6 2",
        "GT FF",
        "Perfect Vision",
    ] {
        assert!(policies.contains(p), "{p} missing: {policies:?}");
    }
    // Every policy ran the same two queries.
    for p in &policies {
        let queries: Vec<(usize, usize)> = result
            .records
            .iter()
            .filter(|r| r.policy == *p)
            .map(|r| (r.world, r.query))
            .collect();
        assert_eq!(queries, [(0, 0), (0, 1)], "{p}");
    }
    // Each row's model has its own bins, heads and classes.
    let model =
        |name: &str| FarFieldModel::load(out.join("rows").join(name).join("model")).unwrap();
    assert_eq!(model("II-3-2").card().range_edges, [25.0, 62.5, 100.0]);
    let eighth = std::f32::consts::TAU / 8.0;
    assert!((model("II-4-8").card().slice_width - eighth).abs() < 1e-6);
    assert_eq!(model("II-6-2").card().class_speeds, [1.6667, 3.3333]);
    assert_eq!(
        model("II-2-4x25m").card().range_edges,
        [25.0, 50.0, 75.0, 100.0, 125.0]
    );

    let table = std::fs::read_to_string(out.join("table-ii.md")).unwrap();
    assert_eq!(table, result.table);
    for h in [
        "### II-1",
        "### II-2",
        "### II-3",
        "### II-4",
        "### II-6",
        "| GT FF |",
    ] {
        assert!(table.contains(h), "{h} missing:\n{table}");
    }
    assert!(!table.contains("### II-5"), "{table}");
    // The paper's figure beside a row it has (2 classes: 45.1 % / −1.1 %).
    assert!(
        table.contains("| 2 | ") && table.contains(" / 45.1 | "),
        "{table}"
    );
    for f in ["ablate-config.json", "eval/trials.jsonl", "eval/table.md"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }

    // A second run finds every model (row.json matches) and gives the same trials.
    let again = run(&cfg, Some(&out), false).unwrap();
    assert!(again.train_seconds.is_empty(), "{:?}", again.train_seconds);
    assert_eq!(again.reused.len(), 6);
    assert_eq!(again.records, result.records);
    // A changed row is trained again: the model found no longer matches it.
    let mut changed = cfg.clone();
    changed.demo.train.seed ^= 1;
    let (name, seconds) = train_model(&changed, 3, &out, false).unwrap();
    assert_eq!(name, "II-3-2");
    assert!(seconds.is_some());
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn array_tasks_train_one_model_each_and_the_run_uses_them() {
    let cfg = tiny();
    let out = std::env::temp_dir().join(format!("fitam-ablate-array-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&out);
    assert_eq!(model_count(&cfg).unwrap(), 6);
    for i in [0, 2, 5] {
        assert!(train_model(&cfg, i, &out, false).unwrap().1.is_some());
    }
    assert!(train_model(&cfg, 2, &out, false).unwrap().1.is_none());
    let err = format!("{:#}", train_model(&cfg, 6, &out, false).unwrap_err());
    assert!(err.contains("trains 6 models (0 to 5)"), "{err}");
    let result = run(&cfg, Some(&out), false).unwrap();
    let mut reused = result.reused.clone();
    reused.sort();
    assert_eq!(reused, ["II-1-3min", "II-2-4x25m", "II-6-2"]);
    assert_eq!(result.train_seconds.len(), 3);
    let _ = std::fs::remove_dir_all(&out);
}
