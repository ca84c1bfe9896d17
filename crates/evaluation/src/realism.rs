//! The real-vs-synthetic discrimination score (paper IV.C, after TimeGAN): a one-layer GRU
//! learns to tell real windows from synthetic ones on 80 % of them and is scored on the other
//! 20 %; D = |0.5 - accuracy| (0 = indistinguishable).

use beckon_features::{WindowBatch, WINDOW_LEN};
use beckon_models::{predict, train, Arch, SplitMix64, TemporalConfig, TrainConfig, RVAE_FRAME};
use serde::{Deserialize, Serialize};

use crate::EvalError;

/// The discrimination result.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Realism {
    /// Test accuracy of the real/synthetic classifier.
    pub accuracy: f64,
    /// |0.5 - accuracy|.
    pub discriminative_score: f64,
    /// Windows of each kind used.
    pub windows_per_class: usize,
}

/// Scores `real` against `synthetic` windows (each `[n * 15 * 59]`), using as many of each as the
/// smaller set has. `epochs` trains the discriminator (GRU, hidden 32).
pub fn realism(real: &[f32], synthetic: &[f32], epochs: usize, seed: u64) -> Result<Realism, EvalError> {
    let per = WINDOW_LEN * RVAE_FRAME;
    let n = (real.len() / per).min(synthetic.len() / per);
    let mut rng = SplitMix64::new(seed);
    let mut pick = |total: usize| {
        let mut idx: Vec<usize> = (0..total).collect();
        rng.shuffle(&mut idx);
        idx.truncate(n);
        idx
    };
    let real_idx = pick(real.len() / per);
    let synth_idx = pick(synthetic.len() / per);
    // (source, index, is_real), shuffled, then split 80 / 20.
    let mut items: Vec<(bool, usize)> = real_idx.iter().map(|&i| (true, i)).chain(synth_idx.iter().map(|&i| (false, i))).collect();
    rng.shuffle(&mut items);
    let cut = items.len() * 4 / 5;
    let to_batch = |items: &[(bool, usize)]| {
        let mut b = WindowBatch { inputs: Vec::with_capacity(items.len() * per), frame_labels: Vec::with_capacity(items.len() * WINDOW_LEN), dims: RVAE_FRAME };
        for &(is_real, i) in items {
            let src = if is_real { real } else { synthetic };
            b.inputs.extend_from_slice(&src[i * per..(i + 1) * per]);
            b.frame_labels.extend(std::iter::repeat_n(u8::from(is_real), WINDOW_LEN));
        }
        b
    };
    let (train_b, test_b) = (to_batch(&items[..cut]), to_batch(&items[cut..]));
    let cfg = TemporalConfig::new(Arch::Gru, RVAE_FRAME, 32);
    let t = train(&cfg, &train_b, None, &TrainConfig { epochs, seed, ..TrainConfig::default() }, &mut |_| {})?;
    let p = predict(&t.model, &test_b);
    let correct = (0..test_b.len()).filter(|&w| (p[w * WINDOW_LEN + WINDOW_LEN - 1] > 0.5) == (test_b.frame_labels[w * WINDOW_LEN] == 1)).count();
    let accuracy = correct as f64 / test_b.len().max(1) as f64;
    Ok(Realism { accuracy, discriminative_score: (0.5 - accuracy).abs(), windows_per_class: n })
}
