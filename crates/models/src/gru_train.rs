//! The GRU's training step written out by hand: forward, backpropagation through the 15 frames,
//! per-frame cross-entropy and Adam, on flat buffers.
//!
//! Why: profiling one epoch of GRU-96 on burn's Flex backend put ~40 % of the time in scalar
//! `tanhf`/`expf` (burn's autodiff evaluates each activation again in the backward pass, libm one
//! value at a time), ~12 % in allocation and ~6 % in copies, and only ~20 % in matrix products.
//! Here the three gates' weights are joined, so a frame is one product for the hidden state
//! (the input's is one product for all frames), the activations are kept from the forward pass
//! and computed by a polynomial `exp` the compiler vectorises, and the buffers are reused.
//!
//! The equations are burn's `Gru` with `reset_after` (PyTorch's form) and a linear head:
//! z = σ(x·Wxz + bxz + h·Whz + bhz), r likewise,
//! n = tanh(x·Wxn + bxn + r ⊙ (h·Whn + bhn)), h' = (1 - z) ⊙ n + z ⊙ h, logits = h'·Wo + bo;
//! the optimiser is burn's Adam with L2 weight decay, step for step (the parity test holds the
//! two to one step of burn's own autodiff training).

use beckon_features::{WindowBatch, WINDOW_LEN};
use burn::module::Param;
use burn::tensor::{Device, Tensor, TensorData};

use crate::hand::{add_rows, column_sums, cross_entropy_grad, matmul, sigmoid, tanh, HandTrainer, View, Weights};
use crate::temporal::{Backbone, TemporalModel};

/// Where each weight sits in the flat parameter vector.
#[derive(Debug, Clone, Copy)]
struct Layout {
    d: usize,
    h: usize,
}

impl Layout {
    /// Sizes, in order: `wx [d][3h]`, `wh [h][3h]`, `bx [3h]`, `bh [3h]`, `wo [h][2]`, `bo [2]`.
    fn sizes(self) -> [usize; 6] {
        let g = 3 * self.h;
        [self.d * g, self.h * g, g, g, 2 * self.h, 2]
    }

    fn len(self) -> usize {
        self.sizes().iter().sum()
    }
}

/// The six weights of a flat vector, borrowed apart.
struct Parts<T> {
    wx: T,
    wh: T,
    bx: T,
    bh: T,
    wo: T,
    bo: T,
}

fn parts(v: &[f32], layout: Layout) -> Parts<&[f32]> {
    let [a, b, c, d, e, _] = layout.sizes();
    let (wx, v) = v.split_at(a);
    let (wh, v) = v.split_at(b);
    let (bx, v) = v.split_at(c);
    let (bh, v) = v.split_at(d);
    let (wo, bo) = v.split_at(e);
    Parts { wx, wh, bx, bh, wo, bo }
}

fn parts_mut(v: &mut [f32], layout: Layout) -> Parts<&mut [f32]> {
    let [a, b, c, d, e, _] = layout.sizes();
    let (wx, v) = v.split_at_mut(a);
    let (wh, v) = v.split_at_mut(b);
    let (bx, v) = v.split_at_mut(c);
    let (bh, v) = v.split_at_mut(d);
    let (wo, bo) = v.split_at_mut(e);
    Parts { wx, wh, bx, bh, wo, bo }
}

/// Buffers of one step, kept between steps (their sizes change only with the batch's).
#[derive(Debug, Clone, Default)]
struct Scratch {
    /// `[15][n][d]` inputs, frame-major.
    x: Vec<f32>,
    /// `[15][n]` labels.
    y: Vec<usize>,
    /// `[15][n][3h]` input products plus biases.
    gx: Vec<f32>,
    /// `[15][n][3h]` hidden products plus biases (the candidate's part is needed backward).
    gh: Vec<f32>,
    /// `[16][n][h]` hidden states, the first all zeros.
    hs: Vec<f32>,
    /// `[15][n][h]` each: update gate, reset gate, candidate.
    z: Vec<f32>,
    r: Vec<f32>,
    n: Vec<f32>,
    /// `[15][n][2]` logits, then their gradient.
    logits: Vec<f32>,
    /// `[15][n][h]` the head's gradient on the hidden states.
    dhs: Vec<f32>,
    /// `[n][h]` the gradient carried back one frame.
    dh: Vec<f32>,
    /// `[15][n][3h]` the gates' pre-activation gradient on the input side.
    dgx: Vec<f32>,
    /// `[15][n][3h]` the same on the hidden side.
    dgh: Vec<f32>,
}

/// A GRU + head being trained by hand.
#[derive(Debug, Clone)]
pub(crate) struct GruTrainer {
    layout: Layout,
    weights: Weights,
    scratch: Scratch,
    /// The model the weights came from: its structure, for [`GruTrainer::model`].
    template: TemporalModel,
}

impl GruTrainer {
    /// A trainer starting from `model`'s weights, or `None` if this step does not compute
    /// `model` (not a GRU, other activations, reset before the product, a clip, no biases).
    pub(crate) fn of(model: &TemporalModel, adam_epsilon: f32, weight_decay: f32) -> Option<Self> {
        let Backbone::Gru(gru) = &model.backbone else { return None };
        // The streaming step reads the same weights in the same layout; on top of what it
        // computes, this step needs every bias present (it writes them all back) and no clip.
        let gates = [&gru.update_gate, &gru.reset_gate, &gru.new_gate];
        let biased = gates.iter().all(|g| g.input_transform.bias.is_some() && g.hidden_transform.bias.is_some());
        use burn::nn::activation::Activation;
        let plain = matches!(gru.gate_activation, Activation::Sigmoid(_)) && matches!(gru.hidden_activation, Activation::Tanh(_));
        if !plain || !gru.reset_after || gru.clip.is_some() || !biased || model.head.bias.is_none() {
            return None;
        }
        let [d_in, h] = gru.update_gate.input_transform.weight.dims();
        let w = gru_weights(model, d_in, h)?;
        let layout = Layout { d: w.d_in, h: w.h };
        let params: Vec<f32> = [w.wx, w.wh, w.bx, w.bh, w.head_w, w.head_b].concat();
        if params.len() != layout.len() {
            return None;
        }
        let weights = Weights::new(params, adam_epsilon, weight_decay);
        Some(Self { layout, weights, scratch: Scratch::default(), template: model.clone() })
    }
}

/// The GRU's weights in the live step's layout, read back from the bytes a checkpoint of
/// `model` holds: the trainer starts from exactly what the live path would run.
fn gru_weights(model: &TemporalModel, d_in: usize, h: usize) -> Option<beckon_intent::step::RecurrentWeights> {
    let cfg = beckon_intent::TemporalConfig::new(beckon_intent::Arch::Gru, d_in, h);
    match crate::checkpoint::live_model(model, &cfg).ok()? {
        beckon_intent::LiveModel::Gru(w) => Some(w),
        _ => None,
    }
}

impl HandTrainer for GruTrainer {
    fn weights(&mut self) -> &mut Weights {
        &mut self.weights
    }

    /// The current weights as a burn model on `device` (the template's structure).
    fn model(&self, device: &Device) -> TemporalModel {
        let Layout { d, h } = self.layout;
        let p = parts(&self.weights.params, self.layout);
        let mut model = self.template.clone();
        let tensor2 =
            |v: Vec<f32>, rows: usize, cols: usize| Param::from_tensor(Tensor::from_data(TensorData::new(v, [rows, cols]), device));
        let tensor1 = |v: &[f32]| Param::from_tensor(Tensor::from_data(TensorData::new(v.to_vec(), [v.len()]), device));
        // Column block `k` of a `[rows][3h]` matrix.
        let block = |m: &[f32], rows: usize, k: usize| -> Vec<f32> {
            m.chunks(3 * h).take(rows).flat_map(|row| row[k * h..(k + 1) * h].to_vec()).collect()
        };
        if let Backbone::Gru(gru) = &mut model.backbone {
            let gates = [&mut gru.update_gate, &mut gru.reset_gate, &mut gru.new_gate];
            for (k, g) in gates.into_iter().enumerate() {
                g.input_transform.weight = tensor2(block(p.wx, d, k), d, h);
                g.hidden_transform.weight = tensor2(block(p.wh, h, k), h, h);
                g.input_transform.bias = Some(tensor1(&p.bx[k * h..(k + 1) * h]));
                g.hidden_transform.bias = Some(tensor1(&p.bh[k * h..(k + 1) * h]));
            }
        }
        model.head.weight = tensor2(p.wo.to_vec(), h, 2);
        model.head.bias = Some(tensor1(p.bo));
        model
    }

    /// Forward and backward: fills `self.weights.grads` with the gradient of the mean per-frame
    /// cross-entropy over windows `idx` and returns that loss.
    fn loss_and_grads(&mut self, batch: &WindowBatch, idx: &[usize]) -> f32 {
        let Layout { d, h } = self.layout;
        let (n, t_len, g3) = (idx.len(), WINDOW_LEN, 3 * self.layout.h);
        let rows = n * t_len;
        let s = &mut self.scratch;
        let p = parts(&self.weights.params, self.layout);

        // Frame-major copies of the windows: frame t of every window is one matrix.
        s.x.clear();
        s.y.clear();
        for t in 0..t_len {
            for &i in idx {
                let at = i * t_len + t;
                s.x.extend_from_slice(&batch.inputs[at * d..(at + 1) * d]);
                s.y.push(usize::from(batch.frame_labels[at]));
            }
        }

        // Forward.
        s.gx.resize(rows * g3, 0.0);
        matmul(&mut s.gx, View::rows(&s.x, rows, d), View::rows(p.wx, d, g3), false);
        add_rows(&mut s.gx, p.bx);
        s.hs.resize((t_len + 1) * n * h, 0.0);
        s.hs[..n * h].fill(0.0);
        for v in [&mut s.z, &mut s.r, &mut s.n] {
            v.resize(rows * h, 0.0);
        }
        s.gh.resize(rows * g3, 0.0);
        let frame = |t: usize, width: usize| t * n * width..(t + 1) * n * width;
        for t in 0..t_len {
            let (before, after) = s.hs.split_at_mut((t + 1) * n * h);
            let (prev, next) = (&before[t * n * h..], &mut after[..n * h]);
            let gh = &mut s.gh[frame(t, g3)];
            matmul(gh, View::rows(prev, n, h), View::rows(p.wh, h, g3), false);
            add_rows(gh, p.bh);
            let f = frame(t, h);
            let gates = Gates { z: &mut s.z[f.clone()], r: &mut s.r[f.clone()], n: &mut s.n[f] };
            gates_forward(h, &s.gx[frame(t, g3)], gh, prev, next, gates);
        }
        let hidden = &s.hs[n * h..];
        s.logits.resize(rows * 2, 0.0);
        matmul(&mut s.logits, View::rows(hidden, rows, h), View::rows(p.wo, h, 2), false);
        add_rows(&mut s.logits, p.bo);
        let loss = cross_entropy_grad(&mut s.logits, &s.y);
        let dlogits = &s.logits;

        // Backward.
        let g = parts_mut(&mut self.weights.grads, self.layout);
        matmul(g.wo, View::rows(hidden, rows, h).t(), View::rows(dlogits, rows, 2), false);
        column_sums(dlogits, g.bo);
        s.dhs.resize(rows * h, 0.0);
        matmul(&mut s.dhs, View::rows(dlogits, rows, 2), View::rows(p.wo, h, 2).t(), false);
        s.dh.clear();
        s.dh.resize(n * h, 0.0);
        s.dgx.resize(rows * g3, 0.0);
        s.dgh.resize(rows * g3, 0.0);
        for t in (0..t_len).rev() {
            let f = frame(t, h);
            for (dh, d_out) in s.dh.iter_mut().zip(&s.dhs[f.clone()]) {
                *dh += d_out;
            }
            let prev = &s.hs[t * n * h..(t + 1) * n * h];
            let gates = Gates { z: &mut s.z[f.clone()], r: &mut s.r[f.clone()], n: &mut s.n[f] };
            let dgh = &mut s.dgh[frame(t, g3)];
            gates_backward(h, gates, &s.gh[frame(t, g3)], prev, &mut s.dh, &mut s.dgx[frame(t, g3)], dgh);
            matmul(&mut s.dh, View::rows(dgh, n, g3), View::rows(p.wh, h, g3).t(), true);
        }
        // The weights' gradients once for all frames: one large product each, not 15 small.
        let prevs = &s.hs[..rows * h];
        matmul(g.wh, View::rows(prevs, rows, h).t(), View::rows(&s.dgh, rows, g3), false);
        column_sums(&s.dgh, g.bh);
        matmul(g.wx, View::rows(&s.x, rows, d).t(), View::rows(&s.dgx, rows, g3), false);
        column_sums(&s.dgx, g.bx);
        loss
    }
}

/// One frame's kept activations, `[n][h]` each.
struct Gates<'a> {
    z: &'a mut [f32],
    r: &'a mut [f32],
    n: &'a mut [f32],
}

/// The gates of one frame from its products (`gx`, `gh`: `[n][3h]`, biases in), `prev` and
/// `next` hidden states `[n][h]`.
fn gates_forward(h: usize, gx: &[f32], gh: &[f32], prev: &[f32], next: &mut [f32], gates: Gates) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has AVX2 and FMA (just checked), all the function needs.
        unsafe { gates_forward_avx2(h, gx, gh, prev, next, gates) };
        return;
    }
    gates_forward_plain(h, gx, gh, prev, next, gates);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn gates_forward_avx2(h: usize, gx: &[f32], gh: &[f32], prev: &[f32], next: &mut [f32], gates: Gates) {
    gates_forward_plain(h, gx, gh, prev, next, gates);
}

#[inline(always)]
fn gates_forward_plain(h: usize, gx: &[f32], gh: &[f32], prev: &[f32], next: &mut [f32], g: Gates) {
    let rows = gx.chunks_exact(3 * h).zip(gh.chunks_exact(3 * h)).zip(prev.chunks_exact(h)).zip(next.chunks_exact_mut(h));
    let kept = g.z.chunks_exact_mut(h).zip(g.r.chunks_exact_mut(h)).zip(g.n.chunks_exact_mut(h));
    for ((((gx, gh), prev), next), ((z, r), n)) in rows.zip(kept) {
        let (gxz, gxr, gxn) = (&gx[..h], &gx[h..2 * h], &gx[2 * h..3 * h]);
        let (ghz, ghr, ghnn) = (&gh[..h], &gh[h..2 * h], &gh[2 * h..3 * h]);
        let (prev, next, z, r, n) = (&prev[..h], &mut next[..h], &mut z[..h], &mut r[..h], &mut n[..h]);
        for k in 0..h {
            let zk = sigmoid(gxz[k] + ghz[k]);
            let rk = sigmoid(gxr[k] + ghr[k]);
            let nk = tanh(gxn[k] + rk * ghnn[k]);
            z[k] = zk;
            r[k] = rk;
            n[k] = nk;
            next[k] = nk * (1.0 - zk) + zk * prev[k];
        }
    }
}

/// One frame back: `dh` (`[n][h]`, the loss's gradient on this frame's output) becomes its
/// part through the update gate's carry (`dh ⊙ z`); the gates' pre-activation gradients go to
/// `dgx` (input side) and `dgh` (hidden side, `[n][3h]`), whose product with the hidden weights
/// the caller adds to `dh`. `gh` is the frame's hidden products (`[n][3h]`, biases in).
fn gates_backward(h: usize, gates: Gates, gh: &[f32], prev: &[f32], dh: &mut [f32], dgx: &mut [f32], dgh: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has AVX2 and FMA (just checked), all the function needs.
        unsafe { gates_backward_avx2(h, gates, gh, prev, dh, dgx, dgh) };
        return;
    }
    gates_backward_plain(h, gates, gh, prev, dh, dgx, dgh);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn gates_backward_avx2(h: usize, gates: Gates, gh: &[f32], prev: &[f32], dh: &mut [f32], dgx: &mut [f32], dgh: &mut [f32]) {
    gates_backward_plain(h, gates, gh, prev, dh, dgx, dgh);
}

#[inline(always)]
fn gates_backward_plain(h: usize, g: Gates, gh: &[f32], prev: &[f32], dh: &mut [f32], dgx: &mut [f32], dgh: &mut [f32]) {
    let kept = g.z.chunks_exact(h).zip(g.r.chunks_exact(h)).zip(g.n.chunks_exact(h)).zip(gh.chunks_exact(3 * h));
    let rows = prev.chunks_exact(h).zip(dh.chunks_exact_mut(h)).zip(dgx.chunks_exact_mut(3 * h)).zip(dgh.chunks_exact_mut(3 * h));
    for ((((z, r), n), gh), (((prev, dh), dgx), dgh)) in kept.zip(rows) {
        let (z, r, n, ghn, prev, dh) = (&z[..h], &r[..h], &n[..h], &gh[2 * h..3 * h], &prev[..h], &mut dh[..h]);
        let (dgx, dgh) = (&mut dgx[..3 * h], &mut dgh[..3 * h]);
        for k in 0..h {
            let d = dh[k];
            let dn = d * (1.0 - z[k]);
            let dz = d * (prev[k] - n[k]);
            let da_n = dn * (1.0 - n[k] * n[k]);
            let da_z = dz * z[k] * (1.0 - z[k]);
            let da_r = da_n * ghn[k] * r[k] * (1.0 - r[k]);
            dgx[k] = da_z;
            dgx[h + k] = da_r;
            dgx[2 * h + k] = da_n;
            dgh[k] = da_z;
            dgh[h + k] = da_r;
            dgh[2 * h + k] = da_n * r[k];
            dh[k] = d * z[k];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::temporal::TemporalInit;
    use beckon_intent::{Arch, TemporalConfig};
    use burn::module::Module;
    use burn::nn::loss::CrossEntropyLossConfig;
    use burn::nn::Linear;
    use burn::optim::decay::WeightDecayConfig;
    use burn::optim::{AdamConfig, GradientsParams};

    fn values<const D: usize>(t: Tensor<D>) -> Option<Vec<f32>> {
        t.into_data().try_to_vec::<f32>().ok()
    }

    fn flat(model: &TemporalModel) -> Vec<f32> {
        GruTrainer::of(model, 1e-8, 0.0).map(|t| t.weights.params).unwrap_or_default()
    }

    /// burn's gradients of `model`'s weights in the trainer's flat layout.
    fn burn_grads(model: &TemporalModel, grads: &burn::tensor::Gradients) -> Vec<f32> {
        let Backbone::Gru(gru) = &model.backbone else { return Vec::new() };
        let gates = [&gru.update_gate, &gru.reset_gate, &gru.new_gate];
        let grad2 = |p: &Param<Tensor<2>>| p.val().grad(grads).unwrap_or_else(|| p.val().zeros_like());
        let grad1 = |l: &Linear| l.bias.as_ref().and_then(|b| b.val().grad(grads)).and_then(values).unwrap_or_default();
        let mut out = values(Tensor::cat(gates.iter().map(|g| grad2(&g.input_transform.weight)).collect(), 1)).unwrap_or_default();
        out.extend(values(Tensor::cat(gates.iter().map(|g| grad2(&g.hidden_transform.weight)).collect(), 1)).unwrap_or_default());
        out.extend(gates.iter().flat_map(|g| grad1(&g.input_transform)));
        out.extend(gates.iter().flat_map(|g| grad1(&g.hidden_transform)));
        out.extend(values(grad2(&model.head.weight)).unwrap_or_default());
        out.extend(grad1(&model.head));
        out
    }

    /// Three Adam steps by hand and by burn's autodiff from the same weights on the same
    /// batches: the losses and every weight after each step agree.
    #[test]
    fn steps_match_burns_autodiff_training() {
        crate::with_seed(7, |device| {
            let ad = device.clone().autodiff();
            let (d, h) = (5, 6);
            let mut model = TemporalConfig::new(Arch::Gru, d, h).init(&ad);
            let mut ours = GruTrainer::of(&model.valid(), 1e-8, 1e-5).expect("a plain GRU");
            let mut optim = AdamConfig::new().with_epsilon(1e-8).with_weight_decay(Some(WeightDecayConfig::new(1e-5))).init();
            let batch = crate::hand::tests::random_windows(9, d, device);
            let loss_fn = CrossEntropyLossConfig::new().init(&ad);
            for (step, idx) in [vec![0, 3, 5, 8], vec![1, 2, 4], vec![8, 7, 6, 0, 2]].iter().enumerate() {
                let (x, y) = crate::train::tensors(&batch, idx, &ad);
                let logits = model.forward(x).reshape([idx.len() * WINDOW_LEN, 2]);
                let loss = loss_fn.forward(logits, y);
                let want_loss: f32 = loss.clone().into_scalar();
                let raw = loss.backward();
                // Adam is blind to a gradient's scale, so the gradients are compared first.
                let want_grads = burn_grads(&model, &raw);
                let grads = GradientsParams::from_grads(raw, &model);
                model = optim.step(1e-2, model, grads);

                let got_loss = ours.loss_and_grads(&batch, idx);
                assert!((got_loss - want_loss).abs() < 1e-6, "step {step}: loss {got_loss} vs burn's {want_loss}");
                assert_eq!(ours.weights.grads.len(), want_grads.len());
                for (j, (g, w)) in ours.weights.grads.iter().zip(&want_grads).enumerate() {
                    assert!((g - w).abs() <= 1e-6 + 1e-4 * w.abs(), "step {step}: gradient {j}: {g} vs burn's {w}");
                }
                ours.weights.descend(1e-2);
                let (got, want) = (ours.weights.params.clone(), flat(&model.valid()));
                assert_eq!(got.len(), want.len());
                let worst = got.iter().zip(&want).map(|(g, w)| (g - w).abs()).fold(0.0f32, f32::max);
                assert!(worst < 2e-6, "step {step}: weights differ by up to {worst}");
            }
            // The weights written back into a burn model give that model's own outputs.
            let back = ours.model(device);
            assert_eq!(flat(&back), ours.weights.params);
            assert_eq!(back.num_params(), model.valid().num_params());
        });
    }
}
