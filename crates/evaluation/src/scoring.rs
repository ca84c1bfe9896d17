//! Windows of tracks scored by a model: the one place the evaluation turns tracks into model
//! inputs and probabilities, below the protocols and the rule's trials.

use beckon_features::{batch, windows, FeatureSet, Standardiser, TrackSequence};
use beckon_models::{predict, TemporalModel};

/// Per-frame probabilities `[windows * 15]` for stride-1 windows over `seqs`.
pub fn scores(
    model: &TemporalModel,
    seqs: &[TrackSequence],
    st: &Standardiser,
    set: FeatureSet,
) -> (Vec<beckon_features::WindowRef>, Vec<f32>) {
    let w = windows(seqs, 1);
    let b = batch(seqs, &w, st, set);
    (w, predict(model, &b))
}
