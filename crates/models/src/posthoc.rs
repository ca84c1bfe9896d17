//! TimeGAN's post-hoc networks (Yoon et al., NeurIPS 2019), as its public code trains them
//! (`metrics/discriminative_metrics.py`, `metrics/predictive_metrics.py`): one GRU layer of
//! `int(dim / 2)` units and a one-unit dense output, Adam at its defaults (lr 1e-3), a fixed
//! number of iterations, each on a fresh random batch of 128. The discriminator reads a whole
//! sequence and scores its last state (real 1, synthetic 0, sigmoid cross-entropy); the
//! predictor reads the first `dim - 1` values at steps `0..seq - 1` and predicts the last value
//! one step ahead (sigmoid output, mean absolute error). Sequences are `[n][seq][dim]`, flat.

use burn::module::Module;
use burn::nn::{Gru, GruConfig, Linear, LinearConfig};
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::activation::{log_sigmoid, sigmoid};
use burn::tensor::{Device, Tensor, TensorData};

use crate::rng::SplitMix64;
use crate::ModelError;

/// How a post-hoc network trains.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PostHocConfig {
    /// Optimiser steps (TimeGAN: 2,000 for the discriminator, 5,000 for the predictor).
    pub iterations: usize,
    /// Sequences per step (TimeGAN: 128).
    pub batch_size: usize,
    /// Seeds initialisation and batches.
    pub seed: u64,
}

impl PostHocConfig {
    /// TimeGAN's discriminator: 2,000 steps of 128.
    pub fn discriminator(seed: u64) -> Self {
        Self { iterations: 2000, batch_size: 128, seed }
    }

    /// TimeGAN's predictor: 5,000 steps of 128.
    pub fn predictor(seed: u64) -> Self {
        Self { iterations: 5000, batch_size: 128, seed }
    }
}

/// Sequences of one shape: `values` is `[n][steps][dim]`.
#[derive(Debug, Clone, Copy)]
pub struct Sequences<'a> {
    /// The values, flat.
    pub values: &'a [f32],
    /// Steps per sequence.
    pub steps: usize,
    /// Values per step.
    pub dim: usize,
}

impl<'a> Sequences<'a> {
    /// `values` as sequences of `steps` steps of `dim` values.
    pub fn new(values: &'a [f32], steps: usize, dim: usize) -> Self {
        Self { values, steps, dim }
    }

    fn len(&self) -> usize {
        self.values.len().checked_div(self.steps * self.dim).unwrap_or(0)
    }

    /// Sequences `idx` as a `[idx.len(), steps, dim]` tensor of the values `cols` of steps `rows`.
    fn tensor(&self, idx: &[usize], rows: std::ops::Range<usize>, cols: std::ops::Range<usize>, device: &Device) -> Tensor<3> {
        let per = self.steps * self.dim;
        let mut out = Vec::with_capacity(idx.len() * rows.len() * cols.len());
        for &i in idx {
            let s = &self.values[i * per..(i + 1) * per];
            for t in rows.clone() {
                out.extend_from_slice(&s[t * self.dim + cols.start..t * self.dim + cols.end]);
            }
        }
        Tensor::from_data(TensorData::new(out, [idx.len(), rows.len(), cols.len()]), device)
    }
}

#[derive(Module, Debug)]
struct PostHoc {
    gru: Gru,
    out: Linear,
}

impl PostHoc {
    /// Initialised from `seed` on the autodiff `device`. burn draws a weight's values when it
    /// is first read: one forward under its seeded lock reads them all, so training after it
    /// draws nothing from burn's generator and need not hold the lock.
    fn seeded(d_in: usize, hidden: usize, seed: u64, device: &Device) -> Self {
        crate::with_seed(seed, |_| {
            let m = Self { gru: GruConfig::new(d_in, hidden, true).init(device), out: LinearConfig::new(hidden, 1).init(device) };
            let _ = m.logits(Tensor::zeros([1, 1, d_in], device));
            m
        })
    }

    /// One logit per step, `[batch, steps]`.
    fn logits(&self, x: Tensor<3>) -> Tensor<2> {
        let h = self.gru.forward(x, None);
        let [b, t, _] = h.dims();
        self.out.forward(h).reshape([b, t])
    }
}

/// TimeGAN's hidden size for `dim` values per step: `int(dim / 2)`, at least one.
pub fn posthoc_hidden(dim: usize) -> usize {
    (dim / 2).max(1)
}

/// `n` indices drawn as TimeGAN's `batch_generator` draws them: the first `n` of a fresh random
/// permutation of `0..len` (all of them when fewer).
fn batch(rng: &mut SplitMix64, len: usize, n: usize) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..len).collect();
    rng.shuffle(&mut idx);
    idx.truncate(n);
    idx
}

fn check(what: &str, s: &Sequences<'_>, min_steps: usize) -> Result<(), ModelError> {
    if s.len() == 0 || s.steps < min_steps || s.values.len() != s.len() * s.steps * s.dim {
        return Err(ModelError::Config(format!("{what}: no whole sequences of at least {min_steps} steps")));
    }
    Ok(())
}

/// TimeGAN's discriminator trained on `train_real` (1) against `train_synthetic` (0) and its
/// accuracy on the test sets together, at threshold 0.5.
pub fn discriminator_accuracy(
    train_real: Sequences<'_>,
    train_synthetic: Sequences<'_>,
    test_real: Sequences<'_>,
    test_synthetic: Sequences<'_>,
    cfg: &PostHocConfig,
) -> Result<f64, ModelError> {
    for (what, s) in [
        ("real training", &train_real),
        ("synthetic training", &train_synthetic),
        ("real test", &test_real),
        ("synthetic test", &test_synthetic),
    ] {
        check(what, s, 1)?;
    }
    let (steps, dim) = (train_real.steps, train_real.dim);
    let device = Device::flex();
    let ad = device.clone().autodiff();
    let mut model = PostHoc::seeded(dim, posthoc_hidden(dim), cfg.seed, &ad);
    let mut optim = AdamConfig::new().init();
    let mut rng = SplitMix64::new(cfg.seed ^ 0x7173_6EA1);
    let last = |logits: Tensor<2>| {
        let [b, _] = logits.dims();
        logits.slice([0..b, steps - 1..steps])
    };
    for _ in 0..cfg.iterations {
        let real = train_real.tensor(&batch(&mut rng, train_real.len(), cfg.batch_size), 0..steps, 0..dim, &ad);
        let fake = train_synthetic.tensor(&batch(&mut rng, train_synthetic.len(), cfg.batch_size), 0..steps, 0..dim, &ad);
        // -log σ(z) for real, -log σ(-z) = -log(1 - σ(z)) for synthetic, each a batch mean.
        let loss = log_sigmoid(last(model.logits(real))).mean().neg() - log_sigmoid(last(model.logits(fake)).neg()).mean();
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(1e-3, model, grads);
    }
    let model = model.valid();
    let mut correct = 0usize;
    for (set, label) in [(test_real, true), (test_synthetic, false)] {
        let all: Vec<usize> = (0..set.len()).collect();
        for chunk in all.chunks(1024) {
            let p = model.logits(set.tensor(chunk, 0..steps, 0..dim, &device)).into_data().try_to_vec::<f32>().unwrap_or_default();
            correct += p.chunks(steps).filter(|z| (z[steps - 1] > 0.0) == label).count();
        }
    }
    Ok(correct as f64 / (test_real.len() + test_synthetic.len()) as f64)
}

/// TimeGAN's predictor trained on `train` and its mean absolute error on `test`: per sequence
/// the mean over its `steps - 1` predictions, then the mean over sequences.
pub fn predictor_mae(train: Sequences<'_>, test: Sequences<'_>, cfg: &PostHocConfig) -> Result<f64, ModelError> {
    check("predictor training", &train, 2)?;
    check("predictor test", &test, 2)?;
    if train.dim < 2 || test.dim != train.dim || test.steps != train.steps {
        return Err(ModelError::Config("predictor: training and test sequences of one shape, at least two values a step".into()));
    }
    let (steps, dim) = (train.steps, train.dim);
    let target =
        |s: &Sequences<'_>, idx: &[usize], device: &Device| s.tensor(idx, 1..steps, dim - 1..dim, device).reshape([idx.len(), steps - 1]);
    let device = Device::flex();
    let ad = device.clone().autodiff();
    let mut model = PostHoc::seeded(dim - 1, posthoc_hidden(dim), cfg.seed, &ad);
    let mut optim = AdamConfig::new().init();
    let mut rng = SplitMix64::new(cfg.seed ^ 0x9E_D1C7);
    for _ in 0..cfg.iterations {
        let idx = batch(&mut rng, train.len(), cfg.batch_size);
        let x = train.tensor(&idx, 0..steps - 1, 0..dim - 1, &ad);
        let loss = (sigmoid(model.logits(x)) - target(&train, &idx, &ad)).abs().mean();
        let grads = GradientsParams::from_grads(loss.backward(), &model);
        model = optim.step(1e-3, model, grads);
    }
    let model = model.valid();
    let mut total = 0.0;
    let all: Vec<usize> = (0..test.len()).collect();
    for chunk in all.chunks(1024) {
        let x = test.tensor(chunk, 0..steps - 1, 0..dim - 1, &device);
        let err: Vec<f32> = (sigmoid(model.logits(x)) - target(&test, chunk, &device)).abs().into_data().try_to_vec().unwrap_or_default();
        total += err.chunks(steps - 1).map(|e| e.iter().map(|&v| f64::from(v)).sum::<f64>() / (steps - 1) as f64).sum::<f64>();
    }
    Ok(total / test.len() as f64)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Ramps with noise, `[n][steps][dim]`, in [0, 1]: rising, or (`reversed`) the same in reverse time.
    fn ramps(n: usize, steps: usize, dim: usize, seed: u64, reversed: bool) -> Vec<f32> {
        let mut rng = SplitMix64::new(seed);
        let mut out = Vec::with_capacity(n * steps * dim);
        for _ in 0..n {
            let start = rng.open_unit() as f32 * 0.3;
            let seq: Vec<Vec<f32>> = (0..steps)
                .map(|t| (0..dim).map(|_| (start + 0.6 * t as f32 / steps as f32 + 0.05 * rng.open_unit() as f32).min(1.0)).collect())
                .collect();
            let order: Vec<usize> = if reversed { (0..steps).rev().collect() } else { (0..steps).collect() };
            out.extend(order.into_iter().flat_map(|t| seq[t].clone()));
        }
        out
    }

    #[test]
    fn the_discriminator_tells_time_reversed_sequences_apart_and_not_a_set_from_itself() {
        const STEPS: usize = 8;
        const DIM: usize = 10;
        let (steps, dim) = (STEPS, DIM);
        let cfg = PostHocConfig { iterations: 600, batch_size: 32, seed: 3 };
        fn s(values: &[f32]) -> Sequences<'_> {
            Sequences { values, steps: STEPS, dim: DIM }
        }
        let (train, test) = (ramps(200, steps, dim, 1, false), ramps(100, steps, dim, 2, false));
        let (train_rev, test_rev) = (ramps(200, steps, dim, 1, true), ramps(100, steps, dim, 2, true));
        let reversed = discriminator_accuracy(s(&train), s(&train_rev), s(&test), s(&test_rev), &cfg).unwrap();
        assert!(reversed > 0.9, "time-reversed ramps told apart at only {reversed}");
        // The same windows on both sides: each test window is scored the same in both roles, so
        // exactly half the answers are right.
        let same = discriminator_accuracy(s(&train), s(&train), s(&test), s(&test), &cfg).unwrap();
        assert!((same - 0.5).abs() < 1e-9, "{same}");
    }

    #[test]
    fn the_predictor_learns_a_ramp_and_its_score_is_an_error_on_the_test_set() {
        const STEPS: usize = 8;
        const DIM: usize = 10;
        let (steps, dim) = (STEPS, DIM);
        fn s(values: &[f32]) -> Sequences<'_> {
            Sequences { values, steps: STEPS, dim: DIM }
        }
        let (train, test) = (ramps(200, steps, dim, 1, false), ramps(50, steps, dim, 2, false));
        let trained = predictor_mae(s(&train), s(&test), &PostHocConfig { iterations: 600, batch_size: 32, seed: 5 }).unwrap();
        let untrained = predictor_mae(s(&train), s(&test), &PostHocConfig { iterations: 0, batch_size: 32, seed: 5 }).unwrap();
        assert!(trained < 0.06 && trained < untrained / 2.0, "trained {trained}, untrained {untrained}");
        // The same training set and seed give the same score: a real-on-real baseline and a
        // synthetic set equal to it match by construction.
        let again = predictor_mae(s(&train), s(&test), &PostHocConfig { iterations: 600, batch_size: 32, seed: 5 }).unwrap();
        assert_eq!(trained, again);
        assert!(predictor_mae(s(&train[..5]), s(&test), &PostHocConfig::predictor(0)).is_err(), "a partial sequence");
    }
}
