//! What the CLI tests share (each test binary uses some of it).
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value;

/// `../shared` beside the checkout, with the reference models and ONNX Runtime; `None` skips
/// the test on a developer machine without them (CI must have them).
pub fn shared() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared");
    if dir.join("models/reference").is_dir() && beckon_perception::default_ort_library().is_file() {
        Some(dir)
    } else if std::env::var_os("CI").is_some() {
        panic!("CI needs ../shared and ONNX Runtime (scripts/setup.sh)");
    } else {
        None
    }
}

/// A scratch folder and a one-epoch GRU trained on the dataset fixtures.
pub fn setup(name: &str) -> (PathBuf, PathBuf) {
    setup_with(name, &[])
}

/// [`setup`] with more `beckon train` flags.
pub fn setup_with(name: &str, train_flags: &[&str]) -> (PathBuf, PathBuf) {
    let dir = std::env::temp_dir().join(format!("beckon-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../dataset/tests/fixtures");
    let model = dir.join("m.bkn");
    let o = Command::new(env!("CARGO_BIN_EXE_beckon"))
        .args([
            "train",
            "--data",
            fixtures.to_str().unwrap(),
            "--recipe",
            "paper",
            "--arch",
            "gru",
            "--epochs",
            "1",
            "--out",
            model.to_str().unwrap(),
        ])
        .args(train_flags)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    (dir, model)
}

/// `beckon run` on vtest at `size` (at 320 its distant people are missed) with tau 0: every track
/// seen in 21 frames engages.
pub fn run_args(shared: &Path, model: &Path, size: &str) -> Vec<String> {
    let s = |p: &Path| p.to_str().unwrap().to_owned();
    ["run", "--source", &s(&shared.join("media/vtest.avi")), "--model", &s(model), "--models", &s(&shared.join("models/reference"))]
        .into_iter()
        .map(str::to_owned)
        .chain(["--size", size, "--tau", "0.0"].map(str::to_owned))
        .collect()
}

pub fn json_lines(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect()
}

/// Cyclone DDS's Python, from the venv scripts/setup.sh --tests makes (the ROS 2 tests' other
/// side); `None` skips on a developer machine without it or without root (for the namespace).
pub fn cyclone_python() -> Option<PathBuf> {
    let python = std::env::var_os("BECKON_CYCLONEDDS_PYTHON")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| Path::new(&h).join(".cache/beckon/venv-cyclonedds/bin/python")))?;
    let ok = python.is_file() && Command::new(&python).args(["-c", "import cyclonedds"]).output().is_ok_and(|o| o.status.success());
    let root = Command::new("id").arg("-u").output().is_ok_and(|o| o.stdout.starts_with(b"0\n"));
    match (ok && root, std::env::var_os("CI").is_some()) {
        (true, _) => Some(python),
        (false, true) => panic!("CI needs root and the cyclonedds venv (scripts/setup.sh --tests)"),
        (false, false) => None,
    }
}

/// Runs `script` in a fresh network namespace with only loopback, up, multicast-capable.
pub fn in_loopback_netns(script: &str) -> std::process::Output {
    let setup = "ip link set lo up && ip link set lo multicast on && ip route add 224.0.0.0/4 dev lo && ";
    Command::new("unshare").args(["-n", "bash", "-c"]).arg(format!("set -e; {setup}{script}")).output().unwrap()
}
