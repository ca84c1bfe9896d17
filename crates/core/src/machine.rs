//! The machine a figure was measured on: every report and benchmark records it.

use serde::{Deserialize, Serialize};

/// Machine facts for a report (fields in alphabetical order, as reports have always had them).
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Machine {
    /// `x86_64`, `aarch64`, ...
    pub arch: String,
    /// The tensor backend of the temporal models.
    pub backend: String,
    /// Beckon's version.
    pub beckon: String,
    /// Cores available to the process.
    pub cores: usize,
    /// The CPU's model name (`/proc/cpuinfo`), or `unknown`.
    pub cpu: String,
    /// `linux`, ...
    pub os: String,
    /// Worker threads the measurement used.
    pub threads: usize,
}

impl Machine {
    /// This machine, measured with `threads` worker threads.
    pub fn this(threads: usize) -> Self {
        let cpu = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|t| t.lines().find(|l| l.starts_with("model name")).and_then(|l| l.split(':').nth(1)).map(|s| s.trim().to_owned()))
            .unwrap_or_else(|| "unknown".into());
        Self {
            arch: std::env::consts::ARCH.into(),
            backend: "burn 0.22.1 Flex (CPU)".into(),
            beckon: env!("CARGO_PKG_VERSION").into(),
            cores: std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1),
            cpu,
            os: std::env::consts::OS.into(),
            threads,
        }
    }
}
