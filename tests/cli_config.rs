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
