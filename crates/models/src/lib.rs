//! Training on burn's Flex CPU backend: the paper's GRU, LSTM and one-block Transformer
//! (section V.A) as burn modules, their trainers (burn's autodiff and the hand-written GRU and
//! Transformer steps), batch scoring, checkpoints written and read as modules, and MINT-RVAE.
//! The live path (`beckon-intent`) reads the same files without burn; the types both speak in
//! (the model's config, the checkpoint's header, the engagement rule) are its, re-exported here.

pub mod checkpoint;
mod gru_train;
mod hand;
pub mod posthoc;
pub mod rvae;
pub mod rvae_sampler;
pub mod rvae_train;
pub mod temporal;
pub mod train;
mod transformer_train;

pub use beckon_core::rng;
pub use beckon_core::rng::SplitMix64;
pub use beckon_intent::{
    temperature_scaled, ApproachGate, Arch, Engagement, EngagementConfig, EngagementPhase, OperatingPoint, TemporalConfig, Transition,
};
pub use checkpoint::{live, live_model, Checkpoint, CheckpointHeader, FirstProbability, Stepping};
pub use rvae::{Rvae, RvaeConfig, RvaeLossConfig, WindowCritic, WindowCriticConfig, RVAE_FRAME, RVAE_WINDOW};
pub use rvae_train::{
    load_rvae, rebalance, rvae_windows, sample_windows, sampled_records, save_rvae, train_rvae, AdversarialConfig, Rebalance, RvaeEpoch,
    RvaeHeader, RvaeTrainConfig, SampledWindow,
};
pub use temporal::{Backbone, TemporalInit, TemporalModel, TransformerBlock};
pub use train::{predict, train, train_from, training_backend, EpochStats, TrainConfig, Trained};

/// Why a model could not be trained, saved or loaded.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// Nothing to train on.
    #[error("no training windows (tracks need at least 15 frames)")]
    NoTrainingWindows,
    /// Inputs do not match the model.
    #[error("feature layout mismatch: {0}")]
    Layout(String),
    /// Sizes or settings that cannot train or hold a model.
    #[error("model settings: {0}")]
    Config(String),
    /// The loss became NaN or infinite.
    #[error("training diverged at epoch {0} (loss is not finite)")]
    Diverged(usize),
    /// A checkpoint could not be written or read.
    #[error("{0}: {1}")]
    Checkpoint(String, String),
    /// A file could not be written (nothing is left under its name).
    #[error("{}: cannot write: {source}", path.display())]
    Write {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
}

impl From<beckon_intent::CheckpointError> for ModelError {
    fn from(e: beckon_intent::CheckpointError) -> Self {
        match e {
            beckon_intent::CheckpointError::Invalid { path, detail } => ModelError::Checkpoint(path, detail),
            beckon_intent::CheckpointError::Write { path, source } => ModelError::Write { path, source },
        }
    }
}

/// Uses `threads` worker threads for tensor kernels (rayon's global pool; once per process).
pub fn set_threads(threads: usize) {
    // Fails only if the pool was already built, in which case its size stays.
    let _ = rayon::ThreadPoolBuilder::new().num_threads(threads.max(1)).build_global();
}

/// burn seeds one process-wide generator, so two threads drawing from it at once would
/// interleave their draws. Every draw from it in Beckon runs under this lock (training only
/// initialises under it; its later randomness has generators of its own): the same seed then
/// gives the same numbers, bit for bit, whatever else the process does.
static RNG_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Runs `f` with burn's generator seeded with `seed` and held for this thread alone.
pub fn with_seed<T>(seed: u64, f: impl FnOnce(&burn::tensor::Device) -> T) -> T {
    let _guard = RNG_LOCK.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let device = burn::tensor::Device::flex();
    device.seed(seed);
    f(&device)
}
