//! Kernels of the hand-written training steps ([`crate::gru_train`], [`crate::transformer_train`]):
//! matrix products on `gemm` (one thread), a vectorisable `exp` and what is built on it, the
//! per-frame cross-entropy and burn's Adam, on flat `f32` buffers.

use beckon_features::WindowBatch;
use burn::tensor::Device;

use crate::temporal::TemporalModel;

/// A hand-written model's weights as one flat vector, their gradient and the optimiser's state.
#[derive(Debug, Clone)]
pub(crate) struct Weights {
    pub(crate) params: Vec<f32>,
    pub(crate) grads: Vec<f32>,
    pub(crate) adam: Adam,
}

impl Weights {
    pub(crate) fn new(params: Vec<f32>, adam_epsilon: f32, weight_decay: f32) -> Self {
        let n = params.len();
        Self { params, grads: vec![0.0; n], adam: Adam::new(n, adam_epsilon, weight_decay) }
    }

    /// One Adam step on the gradient in `grads`.
    pub(crate) fn descend(&mut self, learning_rate: f64) {
        self.adam.step(learning_rate, &mut self.params, &self.grads);
    }
}

/// A training step written out by hand, as the epoch loop sees it.
pub(crate) trait HandTrainer {
    /// Forward and backward: fills the gradient of the mean per-frame cross-entropy over
    /// windows `idx` of `batch` and returns that loss.
    fn loss_and_grads(&mut self, batch: &WindowBatch, idx: &[usize]) -> f32;

    fn weights(&mut self) -> &mut Weights;

    /// The current weights as a burn model on `device`.
    fn model(&self, device: &Device) -> TemporalModel;

    /// One optimiser step on windows `idx`; the batch's mean per-frame loss before it.
    fn step(&mut self, batch: &WindowBatch, idx: &[usize], learning_rate: f64) -> f32 {
        let loss = self.loss_and_grads(batch, idx);
        self.weights().descend(learning_rate);
        loss
    }
}

/// burn's Adam (`AdamConfig` with a `WeightDecayConfig`), the same operations in the same
/// order, in `f32` as burn computes them.
#[derive(Debug, Clone)]
pub(crate) struct Adam {
    beta_1: f32,
    beta_2: f32,
    epsilon: f32,
    weight_decay: f32,
    time: i32,
    moment_1: Vec<f32>,
    moment_2: Vec<f32>,
}

impl Adam {
    /// Adam for `n` weights with burn's (and PyTorch's) betas, no steps taken yet.
    pub(crate) fn new(n: usize, epsilon: f32, weight_decay: f32) -> Self {
        Self { beta_1: 0.9, beta_2: 0.999, epsilon, weight_decay, time: 0, moment_1: vec![0.0; n], moment_2: vec![0.0; n] }
    }

    pub(crate) fn step(&mut self, learning_rate: f64, params: &mut [f32], grads: &[f32]) {
        self.time += 1;
        let bias_correction2_sqrt = (1.0 - self.beta_2.powi(self.time)).sqrt();
        let combined_factor = bias_correction2_sqrt / (1.0 - self.beta_1.powi(self.time));
        let (b1, b2, f1, f2) = (self.beta_1, self.beta_2, 1.0 - self.beta_1, 1.0 - self.beta_2);
        let (eps, wd, lr) = (self.epsilon * bias_correction2_sqrt, self.weight_decay, learning_rate as f32);
        for (((w, &g), m1), m2) in params.iter_mut().zip(grads).zip(&mut self.moment_1).zip(&mut self.moment_2) {
            let g = *w * wd + g;
            *m1 = *m1 * b1 + g * f1;
            *m2 = *m2 * b2 + (g * g) * f2;
            *w -= (*m1 * combined_factor) / (m2.sqrt() + eps) * lr;
        }
    }
}

/// `logits` (`[rows][2]`) becomes the gradient of the mean cross-entropy against `labels`;
/// returns that mean.
#[inline(always)]
pub(crate) fn cross_entropy_grad(logits: &mut [f32], labels: &[usize]) -> f32 {
    let scale = 1.0 / labels.len().max(1) as f32;
    let mut total = 0.0f64;
    for (l, &y) in logits.chunks_exact_mut(2).zip(labels) {
        let m = l[0].max(l[1]);
        let (e0, e1) = ((l[0] - m).exp(), (l[1] - m).exp());
        let lse = m + (e0 + e1).ln();
        total += f64::from(lse - l[y.min(1)]);
        let sum = e0 + e1;
        l[0] = (e0 / sum - if y == 0 { 1.0 } else { 0.0 }) * scale;
        l[1] = (e1 / sum - if y == 0 { 0.0 } else { 1.0 }) * scale;
    }
    (total * f64::from(scale)) as f32
}

/// σ(x) through [`exp`], saturating cleanly at both ends.
#[inline(always)]
pub(crate) fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + exp(-x))
}

/// tanh(x) = 2σ(2x) - 1: within a few 1e-8 of libm's (absolute), exact at ±1.
#[inline(always)]
pub(crate) fn tanh(x: f32) -> f32 {
    2.0 / (1.0 + exp(-2.0 * x)) - 1.0
}

/// e^x to about one unit in the last place: x = k·ln 2 + r with |r| <= ln 2 / 2, a degree-7
/// polynomial for e^r (Cephes' expf coefficients), 2^k from the exponent bits. Branch-free, so
/// loops over it vectorise. Clamped to [-87, 88] (no infinities, no denormals); NaN stays NaN.
#[inline(always)]
pub(crate) fn exp(x: f32) -> f32 {
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    let x = x.clamp(-87.0, 88.0);
    let k = (x * std::f32::consts::LOG2_E + 0.5).floor();
    let r = x - k * LN2_HI - k * LN2_LO;
    let mut p = 1.987_569_1e-4;
    p = p * r + 1.398_2e-3;
    p = p * r + 8.333_452e-3;
    p = p * r + 4.166_579_6e-2;
    p = p * r + 1.666_666_5e-1;
    p = p * r + 0.5;
    let e_r = p * r * r + r + 1.0;
    // 2^k from k's integer in the low bits of k + 1.5·2^23 (k is in [-126, 127] after the
    // clamp, a normal power of two): integer lanes, where `k as i32` (saturating) would make
    // the compiler leave the vector registers for every element.
    const MAGIC: f32 = 12_582_912.0;
    let k_bits = (k + MAGIC).to_bits().wrapping_sub(MAGIC.to_bits()).wrapping_add(127) << 23;
    e_r * f32::from_bits(k_bits)
}

#[inline(always)]
pub(crate) fn add_rows(m: &mut [f32], bias: &[f32]) {
    for row in m.chunks_exact_mut(bias.len()) {
        for (v, b) in row.iter_mut().zip(bias) {
            *v += b;
        }
    }
}

#[inline(always)]
pub(crate) fn column_sums(m: &[f32], out: &mut [f32]) {
    out.fill(0.0);
    for row in m.chunks_exact(out.len()) {
        for (o, v) in out.iter_mut().zip(row) {
            *o += v;
        }
    }
}

/// Σ a ⊙ b in eight interleaved partial sums, added pairwise at the end: a fixed order (the
/// same bits on every run and machine) that the compiler keeps in one vector register, where
/// a single running sum would be one dependent add per value.
#[inline(always)]
pub(crate) fn dot(a: &[f32], b: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let (ca, cb) = (a.chunks_exact(8), b.chunks_exact(8));
    let tail: f32 = ca.remainder().iter().zip(cb.remainder()).map(|(x, y)| x * y).sum();
    for (x, y) in ca.zip(cb) {
        for k in 0..8 {
            acc[k] += x[k] * y[k];
        }
    }
    ((acc[0] + acc[4]) + (acc[2] + acc[6])) + ((acc[1] + acc[5]) + (acc[3] + acc[7])) + tail
}

/// Σ a, in the order of [`dot`].
#[inline(always)]
pub(crate) fn sum(a: &[f32]) -> f32 {
    let mut acc = [0.0f32; 8];
    let chunks = a.chunks_exact(8);
    let tail: f32 = chunks.remainder().iter().sum();
    for x in chunks {
        for k in 0..8 {
            acc[k] += x[k];
        }
    }
    ((acc[0] + acc[4]) + (acc[2] + acc[6])) + ((acc[1] + acc[5]) + (acc[3] + acc[7])) + tail
}

/// A matrix in a slice: `rows x cols`, element (i, j) at `i * row_stride + j * col_stride`.
#[derive(Clone, Copy)]
pub(crate) struct View<'a> {
    data: &'a [f32],
    rows: usize,
    cols: usize,
    row_stride: usize,
    col_stride: usize,
}

impl<'a> View<'a> {
    /// Row-major `rows x cols`.
    pub(crate) fn rows(data: &'a [f32], rows: usize, cols: usize) -> Self {
        Self { data, rows, cols, row_stride: cols, col_stride: 1 }
    }

    /// The transpose, without moving anything.
    pub(crate) fn t(self) -> Self {
        Self { rows: self.cols, cols: self.rows, row_stride: self.col_stride, col_stride: self.row_stride, ..self }
    }

    /// `rows x cols` starting at `data[0]`, rows `row_stride` apart (a block of a wider matrix).
    pub(crate) fn block(data: &'a [f32], rows: usize, cols: usize, row_stride: usize) -> Self {
        Self { data, rows, cols, row_stride, col_stride: 1 }
    }

    fn fits(&self) -> bool {
        self.rows == 0 || self.cols == 0 || (self.rows - 1) * self.row_stride + (self.cols - 1) * self.col_stride < self.data.len()
    }
}

/// `out = a · b`, or `out += a · b` with `accumulate`; `out` is row-major `a.rows x b.cols`.
/// One thread, so the sums' order, and the result, do not depend on the machine's cores.
pub(crate) fn matmul(out: &mut [f32], a: View, b: View, accumulate: bool) {
    assert!(out.len() == a.rows * b.cols, "matmul: {} values for a {}x{} product", out.len(), a.rows, b.cols);
    matmul_strided(out, b.cols, a, b, accumulate);
}

/// [`matmul`] into a block of a wider matrix: `out`'s rows are `out_stride` apart.
pub(crate) fn matmul_strided(out: &mut [f32], out_stride: usize, a: View, b: View, accumulate: bool) {
    let (m, k, n) = (a.rows, a.cols, b.cols);
    // Shapes come from the trainers' own layouts, never from input: a mismatch is a bug here.
    let out_fits = m == 0 || n == 0 || (n <= out_stride && (m - 1) * out_stride + n <= out.len());
    assert!(
        b.rows == k && out_fits && a.fits() && b.fits(),
        "matmul shapes: {m}x{k} · {}x{n} into {} (stride {out_stride})",
        b.rows,
        out.len()
    );
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            out.chunks_mut(out_stride).take(m).for_each(|row| row[..n].fill(0.0));
        }
        return;
    }
    let stride = |s: usize| s as isize;
    // SAFETY: the three views lie inside their slices (checked above), `out`'s m rows of n
    // values `out_stride` apart lie in `out`, borrowed mutably alone, and `gemm` reads `out`
    // only with `read_dst`.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            out.as_mut_ptr(),
            1,
            stride(out_stride),
            accumulate,
            a.data.as_ptr(),
            stride(a.col_stride),
            stride(a.row_stride),
            b.data.as_ptr(),
            stride(b.col_stride),
            stride(b.row_stride),
            1.0,
            1.0,
            false,
            false,
            false,
            gemm::Parallelism::None,
        );
    }
}

/// erf(x) by Abramowitz and Stegun 7.1.26 (within 1.5e-7 absolute, ~5e-7 in f32), on [`exp`]: branch-free,
/// so loops over it vectorise.
#[inline(always)]
pub(crate) fn erf(x: f32) -> f32 {
    let a = x.abs();
    let t = 1.0 / (1.0 + 0.327_591_1 * a);
    let p = ((((1.061_405_4 * t - 1.453_152_1) * t + 1.421_413_8) * t - 0.284_496_74) * t + 0.254_829_6) * t;
    (1.0 - p * exp(-a * a)).copysign(x)
}

/// GELU with erf, as burn's: x/2 · (1 + erf(x/√2)).
#[inline(always)]
pub(crate) fn gelu(x: f32) -> f32 {
    0.5 * x * (1.0 + erf(x * std::f32::consts::FRAC_1_SQRT_2))
}

/// d gelu / dx = Φ(x) + x φ(x).
#[inline(always)]
pub(crate) fn gelu_grad(x: f32) -> f32 {
    const INV_SQRT_2PI: f32 = 0.398_942_3;
    0.5 * (1.0 + erf(x * std::f32::consts::FRAC_1_SQRT_2)) + x * INV_SQRT_2PI * exp(-0.5 * x * x)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    #[test]
    fn exp_is_within_two_ulps_of_libm_and_saturates() {
        let mut worst = 0.0f32;
        for i in -8700..=8800 {
            let x = i as f32 * 0.01;
            let rel = ((exp(x) - x.exp()) / x.exp()).abs();
            worst = worst.max(rel);
        }
        assert!(worst < 2.5e-7, "worst relative error {worst}");
        assert!(sigmoid(-200.0) < 1e-37 && sigmoid(200.0) == 1.0);
        assert!((tanh(0.3) - 0.3f32.tanh()).abs() < 1e-7 && tanh(50.0) == 1.0 && tanh(-50.0) == -1.0);
        assert!(exp(f32::NAN).is_nan());
    }

    #[test]
    fn sums_in_eight_lanes_are_sums() {
        let a: Vec<f32> = (0..37).map(|i| i as f32 * 0.5 - 3.0).collect();
        let b: Vec<f32> = (0..37).map(|i| (i % 5) as f32).collect();
        let want: f32 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
        assert_eq!(dot(&a, &b), want); // small integers and halves: exact in any order
        assert_eq!(sum(&a), a.iter().sum::<f32>());
        assert_eq!(sum(&a[..5]), a[..5].iter().sum::<f32>());
        assert_eq!(dot(&[], &[]), 0.0);
    }

    #[test]
    fn matmul_handles_transposed_views() {
        // a: 2x3, b: 3x2 stored transposed (2x3).
        let a = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
        let bt = [1.0, 0.0, -1.0, 2.0, 1.0, 0.5];
        let mut out = [0.0; 4];
        matmul(&mut out, View::rows(&a, 2, 3), View::rows(&bt, 2, 3).t(), false);
        assert_eq!(out, [-2.0, 5.5, -2.0, 16.0]);
        matmul(&mut out, View::rows(&a, 2, 3), View::rows(&bt, 2, 3).t(), true);
        assert_eq!(out, [-4.0, 11.0, -4.0, 32.0]);
    }

    #[test]
    fn erf_and_gelu_are_close_to_f64_references() {
        let mut worst = 0.0f64;
        for i in -6000..=6000 {
            let x = f64::from(i) * 1e-3;
            let want = erf_f64(x);
            worst = worst.max((f64::from(erf(x as f32)) - want).abs());
        }
        // A and S give 1.5e-7; f32 rounding of the polynomial and of exp adds a few 1e-8 steps.
        assert!(worst < 6e-7, "erf off by {worst}");
        // The gradient against a central difference of the function itself.
        for x in [-3.0f32, -1.2, -0.3, 0.0, 0.4, 1.7, 4.0] {
            let h = 1e-2f32;
            let numeric = (gelu(x + h) - gelu(x - h)) / (2.0 * h);
            assert!((gelu_grad(x) - numeric).abs() < 1e-3, "gelu'({x}) = {} vs {numeric}", gelu_grad(x));
        }
        assert_eq!(gelu(0.0), 0.0);
        assert!((gelu(1.0) - 0.841_344_7).abs() < 1e-6);
    }

    /// erf in f64: its Maclaurin series to |x| = 3 (beyond, the terms' cancellation costs
    /// f64 digits), erfc's continued fraction above.
    fn erf_f64(x: f64) -> f64 {
        let a = x.abs();
        let v = if a <= 3.0 {
            let (mut term, mut sum) = (a, a);
            for n in 1..200 {
                term *= -a * a / f64::from(n);
                sum += term / f64::from(2 * n + 1);
            }
            sum * 2.0 / std::f64::consts::PI.sqrt()
        } else {
            // erfc(a) = exp(-a^2)/sqrt(pi) * 1/(a + 1/2/(a + 1/(a + 3/2/(a + 2/(a + ...)))))
            let mut f = a;
            for k in (1..60).rev() {
                f = a + f64::from(k) / 2.0 / f;
            }
            1.0 - (-a * a).exp() / std::f64::consts::PI.sqrt() / f
        };
        v.copysign(x)
    }

    /// `n` random windows of `d` values a frame, with mixed labels: the hand-written steps' tests.
    pub(crate) fn random_windows(n: usize, d: usize, device: &Device) -> WindowBatch {
        use beckon_features::WINDOW_LEN;
        use burn::tensor::{Distribution, Tensor};
        let inputs = Tensor::<1>::random([n * WINDOW_LEN * d], Distribution::Normal(0.0, 1.0), device)
            .into_data()
            .try_to_vec::<f32>()
            .unwrap_or_default();
        let frame_labels = (0..n * WINDOW_LEN).map(|i| u8::from((i * 7 + i / 5) % 3 == 0)).collect();
        WindowBatch { inputs, frame_labels, dims: d }
    }
}
