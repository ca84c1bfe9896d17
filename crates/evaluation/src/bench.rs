//! `beckon bench train`: training throughput (windows per second) of the paper's models on a
//! dataset's windows, in the shape `../shared/reference/torch_train_bench.py` prints for
//! PyTorch, so that `scripts/bench_training.sh` can put the two side by side.

use beckon_features::{batch, windows, FeatureSet, Standardiser, TrackSequence};
use beckon_models::{train, Arch, EpochStats, TemporalConfig, TrainConfig};
use serde::Serialize;

use crate::EvalError;

/// What to time.
#[derive(Debug, Clone, PartialEq)]
pub struct TrainBenchConfig {
    /// Window stride (1: every window, as the paper's protocol trains).
    pub stride: usize,
    /// Epochs per model (the first is left out of the median: it warms caches and allocators).
    pub epochs: usize,
    /// The Transformer's feed-forward width (the paper's model: 256).
    pub d_ff: usize,
    /// Kernel threads (reported; the caller sets the pool).
    pub threads: usize,
    /// Seeds initialisation and shuffling.
    pub seed: u64,
}

/// One model's throughput, with the reference script's field names.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrainBench {
    /// `transformer` or `gru`.
    pub model: String,
    /// The Transformer's feed-forward width.
    pub ff: Option<usize>,
    /// Kernel threads.
    pub threads: usize,
    /// Window stride.
    pub stride: usize,
    /// Training windows.
    pub windows: usize,
    /// Seconds of every epoch.
    pub epoch_s: Vec<f64>,
    /// Median epoch after the first.
    pub epoch_s_median: f64,
    /// Windows per second at the median epoch.
    pub windows_per_s: f64,
    /// What trained.
    pub backend: &'static str,
}

/// Trains the paper's multimodal `arch` (Transformer 256 wide, GRU 96) for `cfg.epochs` on every
/// window of `sequences` (standardised over all of them, as the reference script does), batch
/// 64, Adam as in training, and times each epoch.
pub fn bench_train(
    sequences: &[TrackSequence],
    arch: Arch,
    cfg: &TrainBenchConfig,
    on_epoch: &mut dyn FnMut(&EpochStats),
) -> Result<TrainBench, EvalError> {
    let st = Standardiser::fit_masked(sequences.iter().flat_map(|s| &s.features), None)?;
    let w = windows(sequences, cfg.stride.max(1));
    let b = batch(sequences, &w, &st, FeatureSet::Multimodal);
    let model = TemporalConfig::paper(arch, FeatureSet::Multimodal).with_d_ff(cfg.d_ff);
    let train_cfg = TrainConfig { epochs: cfg.epochs.max(1), seed: cfg.seed, ..TrainConfig::default() };
    let trained = train(&model, &b, None, &train_cfg, on_epoch)?;
    let epoch_s: Vec<f64> = trained.history.iter().map(|e| e.seconds).collect();
    let mut steady: Vec<f64> = epoch_s.iter().skip(usize::from(epoch_s.len() > 1)).copied().collect();
    steady.sort_by(f64::total_cmp);
    // The mean of the middle two for an even count, as numpy's median in the reference script
    // (not the nearest rank of `bench run`): the two sides' figures are compared as ratios.
    let median = match steady.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => steady[n / 2],
        n => (steady[n / 2 - 1] + steady[n / 2]) / 2.0,
    };
    Ok(TrainBench {
        model: arch.name().to_owned(),
        ff: (arch == Arch::Transformer).then_some(cfg.d_ff),
        threads: cfg.threads,
        stride: cfg.stride.max(1),
        windows: b.len(),
        epoch_s,
        epoch_s_median: median,
        windows_per_s: b.len() as f64 / median,
        backend: beckon_models::training_backend(arch),
    })
}
