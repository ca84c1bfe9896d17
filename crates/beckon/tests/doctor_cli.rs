//! `beckon doctor` says what is wrong and how to fix it (without its DDS check, which would talk
//! beyond loopback, and without the speed test).
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use std::process::Command;

use beckon_core::models_dir::{installed_files, ModelsDir};

fn doctor(args: &[&str]) -> (Option<i32>, String) {
    let o = Command::new(env!("CARGO_BIN_EXE_beckon")).arg("doctor").args(args).args(["--no-bench", "--no-dds"]).output().unwrap();
    (o.status.code(), String::from_utf8_lossy(&o.stdout).into_owned() + &String::from_utf8_lossy(&o.stderr))
}

/// A models folder with every file an install writes and a manifest of their hashes.
fn fake_models(dir: &std::path::Path) {
    std::fs::create_dir_all(dir).unwrap();
    let mut files = serde_json::Map::new();
    for name in installed_files() {
        let bytes = format!("contents of {name}");
        std::fs::write(dir.join(&name), &bytes).unwrap();
        files.insert(name, beckon_install::sha256_hex(bytes.as_bytes()).into());
    }
    std::fs::write(ModelsDir::at(dir).manifest(), serde_json::json!({ "files": files }).to_string()).unwrap();
}

#[test]
fn a_changed_model_file_is_named_with_the_command_that_fixes_it() {
    let dir = std::env::temp_dir().join(format!("beckon-doctor-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    fake_models(&dir);
    // The runtime library: a real one when this machine has it (the ONNX line is not what is
    // tested here).
    let ort = beckon_perception::default_ort_library();
    let ort = ort.to_str().unwrap();
    let (_, out) = doctor(&["--models", dir.to_str().unwrap(), "--ort-lib", ort]);
    assert!(out.lines().any(|l| l.starts_with("ok    models: ") && l.contains("verified")), "{out}");
    let victim = installed_files().into_iter().next().unwrap();
    std::fs::write(dir.join(&victim), "tampered").unwrap();
    let (code, out) = doctor(&["--models", dir.to_str().unwrap(), "--ort-lib", ort]);
    assert_eq!(code, Some(1), "{out}");
    let line = out.lines().find(|l| l.starts_with("FAIL  models: ")).unwrap_or_else(|| panic!("{out}"));
    assert!(line.contains(&victim) && line.contains("changed") && line.contains("fix: beckon models install"), "{line}");
    // A missing file too, and a folder with no install at all.
    std::fs::remove_file(dir.join(&victim)).unwrap();
    let (_, out) = doctor(&["--models", dir.to_str().unwrap(), "--ort-lib", ort]);
    assert!(out.contains(&format!("{victim} missing")), "{out}");
    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let (code, out) = doctor(&["--models", empty.to_str().unwrap(), "--ort-lib", ort]);
    assert_eq!(code, Some(1));
    assert!(out.contains("FAIL  models: not installed"), "{out}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_missing_onnx_runtime_is_reported_with_the_command_that_installs_it() {
    let (code, out) = doctor(&["--ort-lib", "/nonexistent/libonnxruntime.so"]);
    assert_eq!(code, Some(1), "{out}");
    let line = out.lines().find(|l| l.starts_with("FAIL  ONNX Runtime: ")).unwrap_or_else(|| panic!("{out}"));
    assert!(line.contains("/nonexistent/libonnxruntime.so") && line.contains("fix: beckon models install"), "{line}");
    assert!(out.contains("not ready"), "{out}");
}

#[test]
fn the_ready_line_names_a_camera_only_when_one_exists() {
    let dir = std::env::temp_dir().join(format!("beckon-doctor-ready-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    fake_models(&dir);
    let ort = beckon_perception::default_ort_library();
    if !ort.is_file() {
        return; // no ONNX Runtime on this machine: doctor is not ready (the test above covers that)
    }
    let (code, out) = doctor(&["--models", dir.to_str().unwrap(), "--ort-lib", ort.to_str().unwrap()]);
    assert_eq!(code, Some(0), "{out}");
    let ready = out.lines().find(|l| l.starts_with("ready: ")).unwrap_or_else(|| panic!("{out}"));
    let camera = (0..10).map(|k| format!("/dev/video{k}")).find(|p| std::path::Path::new(p).exists());
    match camera {
        Some(cam) => assert!(ready.contains(&format!("--source {cam} ")), "{ready}"),
        None => assert!(!ready.contains("/dev/video") && ready.contains("no camera here"), "{ready}"),
    }
    std::fs::remove_dir_all(dir).unwrap();
}
