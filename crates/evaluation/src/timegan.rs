//! The time-series generation benchmark's two scores, as TimeGAN (Yoon et al., NeurIPS 2019)
//! defines them in its public code, on the paper's 58 values per frame (MINT-RVAE's windows
//! without their label), each value min-max scaled by the real windows' range:
//!
//! - **discriminative score**: a post-hoc GRU (hidden `int(58 / 2)` = 29) trained 2,000
//!   iterations of 128 + 128 to tell real windows from synthetic ones on 80 % of each, scored
//!   on the other 20 %: |accuracy - 0.5|;
//! - **predictive score**: a post-hoc GRU trained 5,000 iterations of 128 on the synthetic
//!   windows to predict the last value one step ahead from the other 57, its mean absolute
//!   error on the real test windows; beside it the same network trained on the real training
//!   windows ("real on real"), the bar.
//!
//! Each repeated with seeds `seed, seed + 1, ...` and given as mean ± sd (TimeGAN: 10 repeats).
//! TimeGAN divides real windows at random; stride-1 windows of one track then fall on both
//! sides. `SplitBy::Sessions` divides them by session instead (Beckon's stronger bar).

use beckon_core::rng::SplitMix64;
use beckon_models::posthoc::{discriminator_accuracy, posthoc_hidden, predictor_mae, PostHocConfig, Sequences};
use beckon_models::{RVAE_FRAME, RVAE_WINDOW};
use serde::Serialize;

use crate::folds::{divide_by_groups, SplitBy};
use crate::EvalError;

/// The values per frame scored: MINT-RVAE's frame without its label.
pub const SCORED_VALUES: usize = RVAE_FRAME - 1;

/// A score over repeats.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Repeated {
    /// Mean over the repeats.
    pub mean: f64,
    /// Sample standard deviation over the repeats (0 for one).
    pub sd: f64,
    /// Each repeat's value.
    pub runs: Vec<f64>,
}

impl Repeated {
    fn of(runs: Vec<f64>) -> Self {
        let n = runs.len().max(1) as f64;
        let mean = runs.iter().sum::<f64>() / n;
        let sd = if runs.len() > 1 { (runs.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt() } else { 0.0 };
        Self { mean, sd, runs }
    }
}

/// TimeGAN's scores of one synthetic set against the real one.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TimeganScores {
    /// |accuracy - 0.5| of the post-hoc discriminator.
    pub discriminative: Repeated,
    /// Test MAE of the predictor trained on the synthetic windows.
    pub predictive: Repeated,
    /// Test MAE of the predictor trained on the real training windows.
    pub predictive_real: Repeated,
    /// How the real windows were divided 80 / 20.
    pub split_by: SplitBy,
    /// The post-hoc networks' hidden size.
    pub hidden: usize,
    /// Discriminator iterations.
    pub discriminator_iterations: usize,
    /// Predictor iterations.
    pub predictor_iterations: usize,
    /// Windows per class.
    pub windows: usize,
}

/// The scored values of `[n * 15 * 59]` windows, min-max scaled by `range` (per value: min,
/// max; a constant value scales to 0).
fn scaled(windows: &[f32], range: &[(f32, f32)]) -> Vec<f32> {
    windows
        .chunks_exact(RVAE_FRAME)
        .flat_map(|f| f[..SCORED_VALUES].iter().zip(range).map(|(&v, &(lo, hi))| if hi > lo { (v - lo) / (hi - lo) } else { 0.0 }))
        .collect()
}

fn value_ranges(windows: &[f32]) -> Vec<(f32, f32)> {
    let mut range = vec![(f32::INFINITY, f32::NEG_INFINITY); SCORED_VALUES];
    for f in windows.chunks_exact(RVAE_FRAME) {
        for (r, &v) in range.iter_mut().zip(&f[..SCORED_VALUES]) {
            *r = (r.0.min(v), r.1.max(v));
        }
    }
    range
}

fn gather(values: &[f32], idx: &[usize], per: usize) -> Vec<f32> {
    idx.iter().flat_map(|&i| values[i * per..(i + 1) * per].iter().copied()).collect()
}

/// `0..n` divided 80 / 20 at random, as TimeGAN's `train_test_divide` does each set.
fn divide_at_random(n: usize, rng: &mut SplitMix64) -> (Vec<usize>, Vec<usize>) {
    let mut idx: Vec<usize> = (0..n).collect();
    rng.shuffle(&mut idx);
    let test = idx.split_off(n * 4 / 5);
    (idx, test)
}

/// TimeGAN's scores of `synthetic` against `real` windows (each `[n * 15 * 59]`; `groups`, one
/// session id per real window, for [`SplitBy::Sessions`]), `repeats` times. `iterations`
/// overrides TimeGAN's (2,000 and 5,000), for tests.
pub fn timegan_scores(
    real: &[f32],
    synthetic: &[f32],
    groups: &[usize],
    split_by: SplitBy,
    repeats: usize,
    seed: u64,
    iterations: Option<(usize, usize)>,
) -> Result<TimeganScores, EvalError> {
    let (n_real, n_synth) = (real.len() / RVAE_WINDOW, synthetic.len() / RVAE_WINDOW);
    if n_real < 5 || n_synth < 5 {
        return Err(EvalError::Realism(format!(
            "TimeGAN's scores need 5 windows of each kind at least ({n_real} real, {n_synth} synthetic)"
        )));
    }
    if split_by == SplitBy::Sessions && groups.len() != n_real {
        return Err(EvalError::Realism(format!("{} session ids for {n_real} real windows", groups.len())));
    }
    let range = value_ranges(real);
    let (real, synthetic) = (scaled(real, &range), scaled(synthetic, &range));
    let steps = beckon_features::WINDOW_LEN;
    let per = steps * SCORED_VALUES;
    let (mut disc, mut pred, mut pred_real) = (Vec::new(), Vec::new(), Vec::new());
    let mut d_cfg = PostHocConfig::discriminator(seed);
    let mut p_cfg = PostHocConfig::predictor(seed);
    if let Some((d, p)) = iterations {
        (d_cfg.iterations, p_cfg.iterations) = (d, p);
    }
    for r in 0..repeats.max(1) as u64 {
        let mut rng = SplitMix64::new(seed.wrapping_add(r) ^ 0x7173_6EA1_0000);
        let (real_train, real_test) = match split_by {
            SplitBy::Windows => divide_at_random(n_real, &mut rng),
            SplitBy::Sessions => divide_by_groups(&(0..n_real).collect::<Vec<_>>(), groups, &mut rng),
        };
        let (synth_train, synth_test) = divide_at_random(n_synth, &mut rng);
        let (rt, rs, st, ss) = (
            gather(&real, &real_train, per),
            gather(&real, &real_test, per),
            gather(&synthetic, &synth_train, per),
            gather(&synthetic, &synth_test, per),
        );
        let s = |values| Sequences::new(values, steps, SCORED_VALUES);
        let d = PostHocConfig { seed: seed.wrapping_add(r), ..d_cfg };
        let p = PostHocConfig { seed: seed.wrapping_add(r), ..p_cfg };
        let accuracy = discriminator_accuracy(s(&rt), s(&st), s(&rs), s(&ss), &d)?;
        disc.push((accuracy - 0.5).abs());
        pred.push(predictor_mae(s(&synthetic), s(&rs), &p)?);
        pred_real.push(predictor_mae(s(&rt), s(&rs), &p)?);
    }
    Ok(TimeganScores {
        discriminative: Repeated::of(disc),
        predictive: Repeated::of(pred),
        predictive_real: Repeated::of(pred_real),
        split_by,
        hidden: posthoc_hidden(SCORED_VALUES),
        discriminator_iterations: d_cfg.iterations,
        predictor_iterations: p_cfg.iterations,
        windows: n_real.min(n_synth),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Windows of drifting values `[n * 15 * 59]`, or the same in reverse time.
    fn windows(n: usize, seed: u64, reversed: bool) -> Vec<f32> {
        let mut rng = SplitMix64::new(seed);
        let mut out = Vec::with_capacity(n * RVAE_WINDOW);
        for _ in 0..n {
            let start = rng.open_unit() as f32;
            let frames: Vec<Vec<f32>> = (0..15)
                .map(|t| {
                    (0..RVAE_FRAME).map(|k| start + (t as f32) * 0.1 * (1.0 + k as f32 / 59.0) + 0.02 * rng.open_unit() as f32).collect()
                })
                .collect();
            let order: Vec<usize> = if reversed { (0..15).rev().collect() } else { (0..15).collect() };
            out.extend(order.into_iter().flat_map(|t| frames[t].clone()));
        }
        out
    }

    /// The benchmark's own sanity checks: a set against itself scores ~0; against its
    /// time-reversed copy clearly above 0, and predicts worse than real on real. (That one
    /// training set gives one score, seed for seed, is `beckon_models::posthoc`'s test.)
    #[test]
    fn a_set_scores_zero_against_itself_and_clearly_above_against_its_reversal() {
        let real = windows(120, 1, false);
        let groups: Vec<usize> = (0..120).map(|i| i / 10).collect();
        let quick = Some((300, 150));
        let same = timegan_scores(&real, &real, &groups, SplitBy::Windows, 1, 7, quick).unwrap();
        assert!(same.discriminative.mean < 0.1, "{:?}", same.discriminative);
        let reversed = timegan_scores(&real, &windows(120, 1, true), &groups, SplitBy::Sessions, 2, 7, quick).unwrap();
        assert!(reversed.discriminative.mean > 0.3, "{:?}", reversed.discriminative);
        assert_eq!(reversed.discriminative.runs.len(), 2);
        assert!(reversed.predictive.mean > reversed.predictive_real.mean, "{reversed:?}");
        assert!(timegan_scores(&real[..RVAE_WINDOW * 3], &real, &groups, SplitBy::Windows, 1, 7, quick).is_err());
    }
}
