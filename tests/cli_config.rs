//! The `fitam` command line on configuration files.

use std::process::Command;

fn fitam(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_fitam"))
        .args(args)
        .output()
        .expect("run fitam")
}

#[test]
fn default_config_round_trips_and_bad_fields_are_named() {
    let out = fitam(&["config"]);
    assert!(out.status.success());
    let dir = std::env::temp_dir().join(format!("fitam-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let good = dir.join("good.json");
    std::fs::write(&good, &out.stdout).unwrap();
    let ok = fitam(&["check-config", good.to_str().unwrap()]);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    assert!(String::from_utf8_lossy(&ok.stdout).contains("32 slices"));

    let mut v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    v["fusion"]["process_noise"] = serde_json::json!(-0.5);
    let bad = dir.join("bad.json");
    std::fs::write(&bad, v.to_string()).unwrap();
    let err = fitam(&["check-config", bad.to_str().unwrap()]);
    assert!(!err.status.success());
    let msg = String::from_utf8_lossy(&err.stderr);
    assert!(
        msg.contains("fusion.process_noise") && msg.contains("bad.json"),
        "{msg}"
    );

    let missing = fitam(&["check-config", dir.join("nope.json").to_str().unwrap()]);
    assert!(String::from_utf8_lossy(&missing.stderr).contains("cannot read fitam config file"));
    std::fs::remove_dir_all(&dir).ok();
}

/// The default configuration as JSON, with `edit` applied, checked by `fitam check-config`:
/// (success, stderr).
fn check_edited(name: &str, edit: impl FnOnce(&mut serde_json::Value)) -> (bool, String) {
    let out = fitam(&["config"]);
    let mut v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    edit(&mut v);
    let dir = std::env::temp_dir().join(format!("fitam-cli-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("cfg.json");
    std::fs::write(&path, v.to_string()).unwrap();
    let r = fitam(&["check-config", path.to_str().unwrap()]);
    std::fs::remove_dir_all(&dir).ok();
    (
        r.status.success(),
        String::from_utf8_lossy(&r.stderr).into_owned(),
    )
}

/// A misspelt key is an error at every level of the far-field configuration, not a default
/// silently kept (issue 16: `"robot_max_sped"` was ignored).
#[test]
fn unknown_keys_are_rejected_at_every_level() {
    let (ok, msg) = check_edited("top", |v| v["robot_max_sped"] = serde_json::json!(4.0));
    assert!(!ok && msg.contains("robot_max_sped"), "{msg}");
    let (ok, msg) = check_edited("nested", |v| {
        v["fusion"]["variance_treshold"] = serde_json::json!(0.4)
    });
    assert!(!ok && msg.contains("variance_treshold"), "{msg}");
    let (ok, msg) = check_edited("camera", |v| {
        v["polar"]["camera"] = serde_json::json!({"Forward": {"fov": 1.5, "fvo": 1.0}})
    });
    assert!(!ok && msg.contains("fvo"), "{msg}");
}

/// A panorama's slices must cover the ring once: Δθ = 0.2 rad gives 32 slices over 6.4 rad, and
/// the overlap would be fused twice per frame (issue 16). Δθ = π/20 divides 2π and passes.
#[test]
fn a_panorama_slice_width_must_divide_the_ring() {
    let (ok, msg) = check_edited("overlap", |v| {
        v["polar"]["slice_width"] = serde_json::json!(0.2)
    });
    assert!(
        !ok && msg.contains("polar.slice_width") && msg.contains("2π / K"),
        "{msg}"
    );
    let (ok, msg) = check_edited("divides", |v| {
        v["polar"]["slice_width"] = serde_json::json!(std::f32::consts::PI / 20.0)
    });
    assert!(ok, "{msg}");
    // A forward camera's last slice may be partial (the paper's setup): no such rule.
    let (ok, msg) = check_edited("forward", |v| {
        v["polar"]["camera"] = serde_json::json!({"Forward": {"fov": 1.5}});
        v["polar"]["slice_width"] = serde_json::json!(0.2)
    });
    assert!(ok, "{msg}");
}

/// `check-config --kind node|eval` checks the other configurations whole, and a misspelt key
/// nested under `fitam` in a node configuration or `trial.fitam` in an evaluation one is named
/// (issue 16: `check-config` could not check a node config, and nested keys were ignored).
#[test]
fn check_config_checks_node_and_eval_configs() {
    let dir = std::env::temp_dir().join(format!("fitam-cli-kinds-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for (kind, print) in [("node", "node-config"), ("eval", "eval-config")] {
        let out = fitam(&[print]);
        assert!(out.status.success());
        let good = dir.join(format!("{kind}.json"));
        std::fs::write(&good, &out.stdout).unwrap();
        let ok = fitam(&["check-config", "--kind", kind, good.to_str().unwrap()]);
        assert!(
            ok.status.success(),
            "{}",
            String::from_utf8_lossy(&ok.stderr)
        );
        let mut v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let fitam_cfg = if kind == "node" {
            &mut v["fitam"]
        } else {
            &mut v["trial"]["fitam"]
        };
        fitam_cfg["robot_max_sped"] = serde_json::json!(4.0);
        let bad = dir.join(format!("{kind}-bad.json"));
        std::fs::write(&bad, v.to_string()).unwrap();
        let err = fitam(&["check-config", "--kind", kind, bad.to_str().unwrap()]);
        assert!(!err.status.success());
        let msg = String::from_utf8_lossy(&err.stderr);
        assert!(msg.contains("robot_max_sped"), "{kind}: {msg}");
    }
    // A node configuration's byte_max_cost below byte_min_cost, named.
    let mut v: serde_json::Value = serde_json::from_slice(&fitam(&["node-config"]).stdout).unwrap();
    v["byte_max_cost"] = serde_json::json!(0.1);
    let bad = dir.join("node-bytes.json");
    std::fs::write(&bad, v.to_string()).unwrap();
    let err = fitam(&["check-config", "--kind", "node", bad.to_str().unwrap()]);
    let msg = String::from_utf8_lossy(&err.stderr);
    assert!(
        !err.status.success() && msg.contains("byte_max_cost"),
        "{msg}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// An invalid world in an evaluation config is reported before any world is generated, naming
/// the file and the field, once (issue 16: world-config errors came only after generation had
/// started, did not name the file, and repeated themselves).
#[test]
fn eval_reports_a_bad_world_config_before_generating_naming_the_file() {
    let dir = std::env::temp_dir().join(format!("fitam-cli-eval-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut v: serde_json::Value = serde_json::from_slice(&fitam(&["eval-config"]).stdout).unwrap();
    v["world"]["land"]["woodland_fraction"] = serde_json::json!(7.0);
    let bad = dir.join("eval-bad.json");
    std::fs::write(&bad, v.to_string()).unwrap();
    let out = fitam(&[
        "eval",
        "--config",
        bad.to_str().unwrap(),
        "--out",
        dir.join("out").to_str().unwrap(),
    ]);
    let msg = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{msg}");
    assert!(
        msg.contains("eval-bad.json") && msg.contains("woodland_fraction"),
        "{msg}"
    );
    assert_eq!(msg.matches("woodland_fraction").count(), 1, "{msg}");
    assert!(!msg.contains("generating"), "no world was generated: {msg}");
    std::fs::remove_dir_all(&dir).ok();
}

/// `render` and the renderer agree on where a world ends (issue 16: the command said
/// `0..W` while the renderer takes `−res/2..(W − ½)·res`, the cells' edges).
#[test]
fn render_states_the_bounds_it_applies() {
    let dir = std::env::temp_dir().join(format!("fitam-cli-render-{}", std::process::id()));
    let world = dir.join("world");
    let w = fitam(&[
        "world",
        "--size",
        "100",
        "--seed",
        "1",
        "--out",
        world.to_str().unwrap(),
    ]);
    assert!(w.status.success(), "{}", String::from_utf8_lossy(&w.stderr));
    let render = |x: &str| {
        fitam(&[
            "render",
            world.to_str().unwrap(),
            &format!("--x={x}"),
            "--y",
            "50",
            "--out",
            dir.join("p.png").to_str().unwrap(),
        ])
    };
    // Inside the first cell, west of x = 0: the world's edge is at −0.5 m.
    assert!(render("-0.25").status.success());
    let out = render("99.75");
    let msg = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && msg.contains("-0.5..99.5"), "{msg}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn the_forward_demo_config_is_embedded_and_reads_back() {
    let out = fitam(&["demo-config", "--camera", "forward"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let cfg: fitam::experiment::demo::DemoConfig = serde_json::from_slice(&out.stdout).unwrap();
    let fw = cfg.forward.expect("a forward section");
    fw.validate().unwrap();
    assert_eq!(fw.fitam.polar.slice_count(), 10);
    assert_eq!(fw.fitam.polar.range_bin_count(), 4);
    assert_eq!(fw.fitam.classes.class_count(), 2);
    // The panoramic default has none.
    let out = fitam(&["demo-config"]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(v.get("forward").is_none());
}

/// `v` with the field at `path` (keys from the top) set to `value`.
fn with_field(v: &serde_json::Value, path: &[&str], value: serde_json::Value) -> serde_json::Value {
    let mut v = v.clone();
    let (last, parents) = path.split_last().expect("a path");
    let mut at = &mut v;
    for p in parents {
        at = &mut at[*p];
    }
    at[*last] = value;
    v
}

/// A demo configuration is validated whole at load, every section and the demo's own fields,
/// naming the field by its path and the file; `fitam demo` refuses it before it writes
/// anything (issue 16: the demo, explore, dataset and train sections were checked only when
/// their stage began, minutes in, or not at all).
#[test]
fn check_config_checks_demo_and_seasons_configs_whole() {
    let dir = std::env::temp_dir().join(format!("fitam-cli-demo-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for camera in ["panorama", "forward"] {
        let out = fitam(&["demo-config", "--camera", camera]);
        let good = dir.join(format!("{camera}.json"));
        std::fs::write(&good, &out.stdout).unwrap();
        let ok = fitam(&["check-config", "--kind", "demo", good.to_str().unwrap()]);
        assert!(
            ok.status.success(),
            "{camera}: {}",
            String::from_utf8_lossy(&ok.stderr)
        );
    }
    let default: serde_json::Value =
        serde_json::from_slice(&fitam(&["demo-config", "--camera", "forward"]).stdout).unwrap();
    let cases: [(&str, &[&str], serde_json::Value, &str); 13] = [
        ("train", &["train", "members"], 0.into(), "members is 0"),
        (
            "train",
            &["train", "bootstrap_fraction"],
            1.0.into(),
            "bootstrap_fraction",
        ),
        (
            "train",
            &["train", "optimizer", "lr"],
            (-1.0).into(),
            "optimizer.lr",
        ),
        (
            "train",
            &["train", "layers"],
            serde_json::json!([]),
            "layers is empty",
        ),
        (
            "explore",
            &["explore", "frame_spacing_m"],
            0.0.into(),
            "frame_spacing_m",
        ),
        (
            "explore",
            &["explore", "max_iterations_per_waypoint"],
            0.into(),
            "max_iterations_per_waypoint",
        ),
        (
            "dataset",
            &["dataset", "sample_density"],
            (-1.0).into(),
            "sample_density",
        ),
        (
            "dataset",
            &["dataset", "balancing", "min_dominance"],
            1.5.into(),
            "balancing.min_dominance",
        ),
        ("json", &["heldout_poses"], 0.into(), "heldout_poses is 0"),
        (
            "json",
            &["train_world", "seed"],
            9.into(),
            "train_world.seed 9 is the seed of validation world 2",
        ),
        (
            "json",
            &["train_world", "seed"],
            ((1u64 << 40) + 8).into(),
            "is the seed of test world 1",
        ),
        (
            "forward.train",
            &["forward", "train", "batch_size"],
            0.into(),
            "batch_size",
        ),
        (
            "forward.dataset",
            &["forward", "dataset", "sample_density"],
            0.0.into(),
            "sample_density",
        ),
    ];
    for (i, (section, path, value, expect)) in cases.into_iter().enumerate() {
        let v = with_field(&default, path, value);
        let bad = dir.join(format!("bad-{i}.json"));
        std::fs::write(&bad, v.to_string()).unwrap();
        let err = fitam(&["check-config", "--kind", "demo", bad.to_str().unwrap()]);
        let msg = String::from_utf8_lossy(&err.stderr);
        assert!(
            !err.status.success()
                && msg.contains(&format!("bad-{i}.json"))
                && msg.contains(&format!("{section}:"))
                && msg.contains(expect),
            "{path:?}: {msg}"
        );
    }
    // `fitam demo` refuses it before its first stage: no output folder is made.
    let out = dir.join("demo-out");
    let bad = dir.join("bad-0.json");
    let err = fitam(&[
        "demo",
        "--config",
        bad.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let msg = String::from_utf8_lossy(&err.stderr);
    assert!(
        !err.status.success() && msg.contains("members is 0"),
        "{msg}"
    );
    assert!(
        !out.exists(),
        "the demo wrote {} before refusing",
        out.display()
    );

    // Seasons: the default is valid; a held-out exploration of 0 s is named.
    let mut v = serde_json::to_value(fitam::experiment::seasons::SeasonsConfig::default()).unwrap();
    let good = dir.join("seasons.json");
    std::fs::write(&good, v.to_string()).unwrap();
    let ok = fitam(&["check-config", "--kind", "seasons", good.to_str().unwrap()]);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    v["heldout_explore"]["duration_s"] = 0.0.into();
    let bad = dir.join("seasons-bad.json");
    std::fs::write(&bad, v.to_string()).unwrap();
    let err = fitam(&["check-config", "--kind", "seasons", bad.to_str().unwrap()]);
    let msg = String::from_utf8_lossy(&err.stderr);
    assert!(
        !err.status.success() && msg.contains("heldout_explore:") && msg.contains("duration_s"),
        "{msg}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// The CAN bridge reads a configuration file too (before, its timing and vehicle limits were
/// compiled-in defaults): validated whole before any interface or service is opened, unknown
/// keys rejected, the bad field named.
#[test]
fn bridge_config_is_validated_before_anything_opens() {
    let dir = std::env::temp_dir().join(format!("fitam-cli-bridge-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = fitam(&["bridge-config"]);
    assert!(out.status.success());
    let good = dir.join("bridge.json");
    std::fs::write(&good, &out.stdout).unwrap();
    let ok = fitam(&["check-config", "--kind", "bridge", good.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&ok.stdout);
    assert!(
        ok.status.success() && text.contains("can0 every 50 ms"),
        "{text}"
    );
    let default: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let cases: [(&[&str], serde_json::Value, &str); 7] = [
        (&["period_ms"], 0.into(), "period"),
        (&["pose_timeout_ms"], 20.into(), "pose_timeout_ms 20"),
        (&["vehicle", "decel_mps2"], 0.0.into(), "decel_mps2"),
        (&["vehicle", "max_mps"], 80.0.into(), "vehicle_max_mps"),
        (&["safe_speed_mps"], 9.0.into(), "safe speed 9"),
        (
            &["interface"],
            "can0/../x".into(),
            "not a network interface name",
        ),
        (
            &["vehicle", "max_sped"],
            1.0.into(),
            "unknown field `max_sped`",
        ),
    ];
    for (i, (path, value, expect)) in cases.into_iter().enumerate() {
        let v = with_field(&default, path, value);
        let bad = dir.join(format!("bad-{i}.json"));
        std::fs::write(&bad, v.to_string()).unwrap();
        for args in [
            vec!["check-config", "--kind", "bridge", bad.to_str().unwrap()],
            // The bridge itself refuses it before it looks for the interface or the services.
            vec!["bridge", "--config", bad.to_str().unwrap()],
        ] {
            let err = fitam(&args);
            let msg = String::from_utf8_lossy(&err.stderr);
            assert!(
                !err.status.success()
                    && msg.contains(&format!("bad-{i}.json"))
                    && msg.contains(expect),
                "{path:?} {args:?}: {msg}"
            );
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

/// `fitam ros2-bridge-config` prints a valid default; a bad field is named by `check-config` and
/// by `ros2-bridge` itself before any service or DDS participant is opened.
#[test]
fn ros2_bridge_config_is_validated_before_anything_opens() {
    let dir = std::env::temp_dir().join(format!("fitam-cli-ros2-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = fitam(&["ros2-bridge-config"]);
    assert!(out.status.success());
    let good = dir.join("ros2.json");
    std::fs::write(&good, &out.stdout).unwrap();
    let ok = fitam(&[
        "check-config",
        "--kind",
        "ros2-bridge",
        good.to_str().unwrap(),
    ]);
    let text = String::from_utf8_lossy(&ok.stdout);
    assert!(
        ok.status.success() && text.contains("→ /fitam/costmap in frame `map`"),
        "{text}"
    );
    let default: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let cases: [(&[&str], serde_json::Value, &str); 4] = [
        (
            &["costmap", "topic"],
            "fitam/costmap".into(),
            "costmap.topic",
        ),
        (&["domain_id"], 300.into(), "domain_id = 300"),
        (&["odometry_topic"], serde_json::Value::Null, "base_frame"),
        (&["costmap", "topik"], "/x".into(), "unknown field `topik`"),
    ];
    for (i, (path, value, expect)) in cases.into_iter().enumerate() {
        let v = with_field(&default, path, value);
        let bad = dir.join(format!("bad-{i}.json"));
        std::fs::write(&bad, v.to_string()).unwrap();
        for args in [
            vec![
                "check-config",
                "--kind",
                "ros2-bridge",
                bad.to_str().unwrap(),
            ],
            vec!["ros2-bridge", "--config", bad.to_str().unwrap()],
        ] {
            let err = fitam(&args);
            let msg = String::from_utf8_lossy(&err.stderr);
            assert!(
                !err.status.success()
                    && msg.contains(&format!("bad-{i}.json"))
                    && msg.contains(expect),
                "{path:?} {args:?}: {msg}"
            );
        }
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn ablate_config_prints_checks_and_names_a_bad_row() {
    let dir = std::env::temp_dir().join(format!("fitam-cli-ablate-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let out = fitam(&[
        "ablate",
        "--print-config",
        "--family",
        "classes",
        "--worlds",
        "2",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut cfg: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(cfg["families"], serde_json::json!(["classes"]));
    assert_eq!(cfg["demo"]["eval"]["worlds"], 2);
    let good = dir.join("ablate.json");
    std::fs::write(&good, serde_json::to_vec(&cfg).unwrap()).unwrap();
    let ok = fitam(&["check-config", "--kind", "ablate", good.to_str().unwrap()]);
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    assert!(String::from_utf8_lossy(&ok.stdout).contains("families II-6"));
    cfg["classes"] = serde_json::json!([3, 7]);
    let bad = dir.join("bad.json");
    std::fs::write(&bad, serde_json::to_vec(&cfg).unwrap()).unwrap();
    for args in [
        vec!["check-config", "--kind", "ablate", bad.to_str().unwrap()],
        vec![
            "ablate",
            "--config",
            bad.to_str().unwrap(),
            "--out",
            dir.to_str().unwrap(),
        ],
    ] {
        let o = fitam(&args);
        assert!(!o.status.success(), "{args:?} accepted a 7-class row");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains("7 cost classes"), "{args:?}: {err}");
    }
    // Nothing was written for the refused run.
    assert!(!dir.join("ablate-config.json").exists());
    let _ = std::fs::remove_dir_all(&dir);
}
