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

/// How windows are divided 80 / 20 between the discriminator's training and test sets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RealismSplit<'a> {
    /// Windows at random, as the paper (after TimeGAN) describes it. With overlapping stride-1
    /// windows, every real test window shares frames with real training windows of its track.
    Windows,
    /// Real windows by group (one group id per real window, e.g. its session): the real test
    /// windows come from groups the discriminator never saw, so recognising a recording does
    /// not count as telling real from synthetic. Synthetic windows are split at random.
    Groups(&'a [usize]),
}

/// Scores `real` against `synthetic` windows (each `[n * 15 * 59]`), using as many of each as the
/// smaller set has. `epochs` trains the discriminator (GRU, hidden 32).
pub fn realism(real: &[f32], synthetic: &[f32], epochs: usize, seed: u64, split: RealismSplit<'_>) -> Result<Realism, EvalError> {
    let per = WINDOW_LEN * RVAE_FRAME;
    let (train_items, test_items) = split_windows(real.len() / per, synthetic.len() / per, split, seed)?;
    let n = (real.len() / per).min(synthetic.len() / per);
    let to_batch = |items: &[(bool, usize)]| {
        let mut b = WindowBatch { inputs: Vec::with_capacity(items.len() * per), frame_labels: Vec::with_capacity(items.len() * WINDOW_LEN), dims: RVAE_FRAME };
        for &(is_real, i) in items {
            let src = if is_real { real } else { synthetic };
            b.inputs.extend_from_slice(&src[i * per..(i + 1) * per]);
            b.frame_labels.extend(std::iter::repeat_n(u8::from(is_real), WINDOW_LEN));
        }
        b
    };
    let (train_b, test_b) = (to_batch(&train_items), to_batch(&test_items));
    let cfg = TemporalConfig::new(Arch::Gru, RVAE_FRAME, 32);
    let t = train(&cfg, &train_b, None, &TrainConfig { epochs, seed, ..TrainConfig::default() }, &mut |_| {})?;
    let p = predict(&t.model, &test_b);
    let correct = (0..test_b.len()).filter(|&w| (p[w * WINDOW_LEN + WINDOW_LEN - 1] > 0.5) == (test_b.frame_labels[w * WINDOW_LEN] == 1)).count();
    let accuracy = correct as f64 / test_b.len().max(1) as f64;
    Ok(Realism { accuracy, discriminative_score: (0.5 - accuracy).abs(), windows_per_class: n })
}

/// Discriminator inputs: `(is_real, window index)`.
pub type Items = Vec<(bool, usize)>;

/// The discriminator's training and test items, `(is_real, window index)`: as many real as
/// synthetic windows (the smaller count), divided 80 / 20 as `split` says, seeded.
pub fn split_windows(n_real: usize, n_synthetic: usize, split: RealismSplit<'_>, seed: u64) -> Result<(Items, Items), EvalError> {
    let n = n_real.min(n_synthetic);
    let mut rng = SplitMix64::new(seed);
    let mut pick = |total: usize| {
        let mut idx: Vec<usize> = (0..total).collect();
        rng.shuffle(&mut idx);
        idx.truncate(n);
        idx
    };
    let real_idx = pick(n_real);
    let synth_idx = pick(n_synthetic);
    Ok(match split {
        RealismSplit::Windows => {
            let mut items: Items = real_idx.iter().map(|&i| (true, i)).chain(synth_idx.iter().map(|&i| (false, i))).collect();
            rng.shuffle(&mut items);
            let cut = items.len() * 4 / 5;
            let test = items.split_off(cut);
            (items, test)
        }
        RealismSplit::Groups(groups) => {
            if groups.len() != n_real {
                return Err(EvalError::Realism(format!("{} group ids for {n_real} real windows", groups.len())));
            }
            let mut ids: Vec<usize> = real_idx.iter().map(|&i| groups[i]).collect();
            ids.sort_unstable();
            ids.dedup();
            rng.shuffle(&mut ids);
            // Whole groups go to the test set until it holds a fifth of the real windows.
            let mut test_groups = std::collections::HashSet::new();
            let mut in_test = 0usize;
            for g in ids {
                if in_test * 5 >= n {
                    break;
                }
                in_test += real_idx.iter().filter(|&&i| groups[i] == g).count();
                test_groups.insert(g);
            }
            let (mut train, mut test): (Items, Items) = real_idx.iter().map(|&i| (true, i)).partition(|&(_, i)| !test_groups.contains(&groups[i]));
            let k = test.len().min(synth_idx.len());
            test.extend(synth_idx[..k].iter().map(|&i| (false, i)));
            train.extend(synth_idx[k..].iter().map(|&i| (false, i)));
            rng.shuffle(&mut train);
            rng.shuffle(&mut test);
            (train, test)
        }
    })
}
