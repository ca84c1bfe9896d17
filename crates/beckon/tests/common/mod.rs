//! What the CLI tests share.

use std::path::{Path, PathBuf};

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
