//! Streaming inference for one track: one new frame in, that frame's intent probability out —
//! exactly the probability the evaluation scores for it (the model's output for the frame as the
//! last of its 15-frame window), so the robot runs what was measured.
//!
//! GRU and LSTM keep their state, one step per frame: 15 recurrent states advance together as a
//! batch of 15, each started at a different frame (row `t mod 15` is reset to zero at frame `t`).
//! At frame `t` the row started at `t - 14` has seen exactly that frame's window, so its output
//! is the window's last-frame output, at the cost of a single batched step. The Transformer
//! keeps a ring of the last 15 frames and attends over it.

use std::collections::VecDeque;

use beckon_features::{FrameVector, Standardiser, WINDOW_LEN};
use burn::nn::LstmState;
use burn::tensor::activation::softmax;
use burn::tensor::{Device, Tensor, TensorData};

use crate::checkpoint::Checkpoint;
use crate::temporal::{Backbone, TemporalModel};

/// `p` with its logit divided by `temperature`: temperature scaling, monotone, so rankings and
/// AUROC stay as they are.
pub fn temperature_scaled(p: f32, temperature: f64) -> f32 {
    let p = f64::from(p).clamp(1e-7, 1.0 - 1e-7);
    (1.0 / (1.0 + (-(p / (1.0 - p)).ln() / temperature).exp())) as f32
}

/// A GRU prepared for the per-frame step. On one frame's tiny tensors burn's per-operation cost
/// dominated (GRU-96: 60 us a frame, ~30 operations): here the three gates' weights are joined
/// so that a frame is two matrix products on burn's kernels (the input's, once for all 15 rows,
/// and the hidden states'), and the gates are plain loops. The same equations as burn's `Gru`
/// with `reset_after` (PyTorch's form): z = σ(x·Wxz + bxz + h·Whz + bhz), r likewise,
/// n = tanh(x·Wxn + bxn + r ⊙ (h·Whn + bhn)), h' = (1 - z) ⊙ n + z ⊙ h.
#[derive(Debug, Clone)]
pub(crate) struct GruStep {
    pub(crate) d_in: usize,
    pub(crate) h: usize,
    /// `[d_in][3h]`: the input weights of z, r and n side by side.
    pub(crate) wx: Vec<f32>,
    /// `[h][3h]`: the hidden weights of z, r and n side by side.
    pub(crate) wh: Vec<f32>,
    /// `[3h]` each.
    pub(crate) bx: Vec<f32>,
    pub(crate) bh: Vec<f32>,
    pub(crate) clip: Option<f32>,
    /// The head: `[h][2]` and `[2]`.
    pub(crate) head_w: Vec<f32>,
    pub(crate) head_b: Vec<f32>,
}

/// The linear head's probability of intent for one hidden state: softmax over the two logits,
/// class 1 (`head_w` is `[h][2]`, as burn's `Linear` lays it out).
fn head_probability(state: &[f32], head_w: &[f32], head_b: &[f32]) -> f32 {
    let mut logits = [head_b[0], head_b[1]];
    for (v, w) in state.iter().zip(head_w.chunks_exact(2)) {
        logits[0] += v * w[0];
        logits[1] += v * w[1];
    }
    1.0 / (1.0 + (logits[0] - logits[1]).exp())
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap_or_default()
}

fn bias_of(l: &burn::nn::Linear, n: usize) -> Vec<f32> {
    l.bias.as_ref().map_or_else(|| vec![0.0; n], |b| values(b.val()))
}

impl GruStep {
    /// `None` for a GRU this step does not compute (other activations, reset before the
    /// product): the streamer then steps burn's module.
    pub(crate) fn of(gru: &burn::nn::gru::Gru, head: &burn::nn::Linear) -> Option<Self> {
        use burn::nn::activation::Activation;
        let plain = matches!(gru.gate_activation, Activation::Sigmoid(_)) && matches!(gru.hidden_activation, Activation::Tanh(_));
        if !plain || !gru.reset_after {
            return None;
        }
        let h = gru.d_hidden;
        let gates = [&gru.update_gate, &gru.reset_gate, &gru.new_gate];
        let wx = Tensor::cat(gates.iter().map(|g| g.input_transform.weight.val()).collect(), 1);
        let wh = Tensor::cat(gates.iter().map(|g| g.hidden_transform.weight.val()).collect(), 1);
        let bx: Vec<f32> = gates.iter().flat_map(|g| bias_of(&g.input_transform, h)).collect();
        let bh: Vec<f32> = gates.iter().flat_map(|g| bias_of(&g.hidden_transform, h)).collect();
        let ([d_in, _], wh_dims) = (wx.dims(), wh.dims());
        let (wx, wh) = (values(wx), values(wh));
        let step =
            Self { d_in, h, wx, wh, bx, bh, clip: gru.clip.map(|c| c as f32), head_w: values(head.weight.val()), head_b: bias_of(head, 2) };
        let ok = wh_dims == [h, 3 * h]
            && step.wx.len() == d_in * 3 * h
            && step.wh.len() == h * 3 * h
            && step.bx.len() == 3 * h
            && step.bh.len() == 3 * h
            && step.head_w.len() == 2 * h
            && step.head_b.len() == 2;
        ok.then_some(step)
    }

    /// One step of every row of `states` (`[rows][h]`) on the same input `x`.
    fn step(&self, x: &[f32], states: &mut [f32]) {
        let (h, rows) = (self.h, states.len() / self.h.max(1));
        let mut gx = vec![0.0; 3 * h];
        rows_times(x, &self.wx, 3 * h, &mut gx);
        let mut gh = vec![0.0; rows * 3 * h];
        rows_times(states, &self.wh, 3 * h, &mut gh);
        let sigmoid = |v: f32| 1.0 / (1.0 + (-v).exp());
        // tanh through exp (libm's tanhf goes through expm1f, a third of the step's time):
        // within 1e-7 of it, and exact at the ends (0 and 1 from the sigmoid).
        let tanh = |v: f32| 2.0 * sigmoid(2.0 * v) - 1.0;
        for (row, g) in states.chunks_mut(h).zip(gh.chunks(3 * h)) {
            for k in 0..h {
                let z = sigmoid(gx[k] + self.bx[k] + g[k] + self.bh[k]);
                let r = sigmoid(gx[h + k] + self.bx[h + k] + g[h + k] + self.bh[h + k]);
                let n = tanh(gx[2 * h + k] + self.bx[2 * h + k] + r * (g[2 * h + k] + self.bh[2 * h + k]));
                let v = (1.0 - z) * n + z * row[k];
                row[k] = self.clip.map_or(v, |c| v.clamp(-c, c));
            }
        }
    }

    /// The head's probability of intent for one hidden state (softmax over the two classes).
    fn probability(&self, state: &[f32]) -> f32 {
        head_probability(state, &self.head_w, &self.head_b)
    }
}

/// A one-block Transformer prepared for the per-frame step. Only the newest frame's output is
/// wanted and everything but attention is per position, so a frame costs its own embedding,
/// query, key and value, one attention row over the window and the rest for one position,
/// instead of re-encoding all 15 frames. Query, key and value split as e(x)·W + (pos[p]·W + b):
/// the frame's part is computed once, on arrival; the positions' part once per model. Post-norm
/// (burn's default): x1 = LN1(h + MHA(h)), x2 = LN2(x1 + FF(x1)), out = LN(x2), FF = W2 GELU(W1·).
#[derive(Debug, Clone)]
struct TransformerStep {
    d_in: usize,
    d: usize,
    heads: usize,
    d_ff: usize,
    /// `[d_in][d]`, `[d]`.
    embed_w: Vec<f32>,
    embed_b: Vec<f32>,
    /// `[d][3d]`: query, key and value weights side by side (their biases are in `pos_qkv`).
    wqkv: Vec<f32>,
    /// `[15][3d]`: pos[p]·W + b of query, key and value.
    pos_qkv: Vec<f32>,
    /// `[15][d]`: the positions, for the residual.
    pos: Vec<f32>,
    wo: Vec<f32>,
    bo: Vec<f32>,
    w1: Vec<f32>,
    b1: Vec<f32>,
    w2: Vec<f32>,
    b2: Vec<f32>,
    /// (gamma, beta) of norm 1, norm 2 and the block's output norm.
    norms: [(Vec<f32>, Vec<f32>); 3],
    head_w: Vec<f32>,
    head_b: Vec<f32>,
}

/// burn's LayerNorm epsilon, which every norm of these models keeps (their configs do not set it).
const LAYER_NORM_EPS: f32 = 1e-5;

fn layer_norm(x: &mut [f32], (gamma, beta): &(Vec<f32>, Vec<f32>)) {
    let n = x.len() as f32;
    let mean = x.iter().sum::<f32>() / n;
    let var = x.iter().map(|v| (v - mean) * (v - mean)).sum::<f32>() / n;
    let inv = 1.0 / (var + LAYER_NORM_EPS).sqrt();
    for ((v, g), b) in x.iter_mut().zip(gamma).zip(beta) {
        *v = (*v - mean) * inv * g + b;
    }
}

fn norm_parts(n: &burn::nn::LayerNorm, d: usize) -> (Vec<f32>, Vec<f32>) {
    (values(n.gamma.val()), n.beta.as_ref().map_or_else(|| vec![0.0; d], |b| values(b.val())))
}

impl TransformerStep {
    /// `None` for a block this step does not compute (pre-norm, quiet softmax, another
    /// activation, more than one layer).
    fn of(t: &crate::temporal::TransformerBlock, head: &burn::nn::Linear) -> Option<Self> {
        use burn::nn::activation::Activation;
        let [layer] = t.encoder.layers.as_slice() else { return None };
        let mha = &layer.mha;
        if layer.norm_first || mha.quiet_softmax || !matches!(layer.pwff.activation, Activation::Gelu(_)) {
            return None;
        }
        let (d, heads) = (mha.d_model, mha.n_heads);
        if heads == 0 || !d.is_multiple_of(heads) || mha.d_k != d / heads {
            return None;
        }
        let wqkv = values(Tensor::cat(vec![mha.query.weight.val(), mha.key.weight.val(), mha.value.weight.val()], 1));
        let bqkv: Vec<f32> = [&mha.query, &mha.key, &mha.value].iter().flat_map(|l| bias_of(l, d)).collect();
        let pos = values(t.positions.val());
        if pos.len() != WINDOW_LEN * d || wqkv.len() != d * 3 * d {
            return None;
        }
        let mut pos_qkv: Vec<f32> = bqkv.repeat(WINDOW_LEN);
        rows_times(&pos, &wqkv, 3 * d, &mut pos_qkv);
        let embed_w = values(t.embed.weight.val());
        let (w1, w2) = (values(layer.pwff.linear_inner.weight.val()), values(layer.pwff.linear_outer.weight.val()));
        let d_ff = w1.len() / d;
        let step = Self {
            d_in: embed_w.len() / d,
            d,
            heads,
            d_ff,
            embed_b: bias_of(&t.embed, d),
            embed_w,
            wqkv,
            pos_qkv,
            pos,
            wo: values(mha.output.weight.val()),
            bo: bias_of(&mha.output, d),
            b1: bias_of(&layer.pwff.linear_inner, d_ff),
            w1,
            b2: bias_of(&layer.pwff.linear_outer, d),
            w2,
            norms: [norm_parts(&layer.norm_1, d), norm_parts(&layer.norm_2, d), norm_parts(&t.norm, d)],
            head_w: values(head.weight.val()),
            head_b: bias_of(head, 2),
        };
        let ok = step.embed_w.len() == step.d_in * d
            && step.b1.len() == d_ff
            && step.w2.len() == d_ff * d
            && step.wo.len() == d * d
            && step.norms.iter().all(|(g, b)| g.len() == d && b.len() == d)
            && step.head_w.len() == 2 * d
            && step.head_b.len() == 2;
        ok.then_some(step)
    }

    /// A new frame's cached part `[4d]`: its embedding (without position), then its own query,
    /// key and value products.
    fn frame(&self, x: &[f32]) -> Vec<f32> {
        let d = self.d;
        let mut e = self.embed_b.clone();
        rows_times(x, &self.embed_w, d, &mut e);
        let mut qkv = vec![0.0; 3 * d];
        rows_times(&e, &self.wqkv, 3 * d, &mut qkv);
        e.extend(qkv);
        e
    }

    /// The probability for the newest frame of a full window of cached frames (oldest first).
    fn probability(&self, window: &VecDeque<Vec<f32>>) -> f32 {
        let (d, heads) = (self.d, self.heads);
        let dk = d / heads;
        let last = WINDOW_LEN - 1;
        // Part `k` (0 query, 1 key, 2 value) of the frame at position `p`, its position added.
        let at = |p: usize, k: usize| -> Vec<f32> {
            let own = &window[p][d + k * d..d + (k + 1) * d];
            own.iter().zip(&self.pos_qkv[p * 3 * d + k * d..p * 3 * d + (k + 1) * d]).map(|(a, b)| a + b).collect()
        };
        let q = at(last, 0);
        let keys: Vec<Vec<f32>> = (0..WINDOW_LEN).map(|p| at(p, 1)).collect();
        let vals: Vec<Vec<f32>> = (0..WINDOW_LEN).map(|p| at(p, 2)).collect();
        let scale = (dk as f32).sqrt();
        let mut context = vec![0.0; d];
        for h in 0..heads {
            let r = h * dk..(h + 1) * dk;
            let scores: Vec<f32> =
                keys.iter().map(|k| q[r.clone()].iter().zip(&k[r.clone()]).map(|(a, b)| a * b).sum::<f32>() / scale).collect();
            let max = scores.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            let exps: Vec<f32> = scores.iter().map(|s| (s - max).exp()).collect();
            let total: f32 = exps.iter().sum();
            for (w, v) in exps.iter().zip(&vals) {
                for (c, x) in context[r.clone()].iter_mut().zip(&v[r.clone()]) {
                    *c += (w / total) * x;
                }
            }
        }
        // x1 = LN1(h + attention), with h = e + pos of the newest frame.
        let mut x1: Vec<f32> =
            window[last][..d].iter().zip(&self.pos[last * d..(last + 1) * d]).zip(&self.bo).map(|((e, p), b)| e + p + b).collect();
        rows_times(&context, &self.wo, d, &mut x1);
        layer_norm(&mut x1, &self.norms[0]);
        let mut inner = self.b1.clone();
        rows_times(&x1, &self.w1, self.d_ff, &mut inner);
        for v in inner.iter_mut() {
            *v = *v * 0.5 * (1.0 + libm::erff(*v / std::f32::consts::SQRT_2));
        }
        let mut x2: Vec<f32> = x1.iter().zip(&self.b2).map(|(a, b)| a + b).collect();
        rows_times(&inner, &self.w2, d, &mut x2);
        layer_norm(&mut x2, &self.norms[1]);
        layer_norm(&mut x2, &self.norms[2]);
        head_probability(&x2, &self.head_w, &self.head_b)
    }
}

/// A model's weights prepared for the per-frame step, made once and shared by every track's
/// [`Streamer`] (the runtime prepares them once per run); empty for a model the step does not
/// cover (the LSTM), which then streams through burn's modules.
#[derive(Debug)]
pub struct StepWeights(Option<Prepared>);

#[derive(Debug)]
#[allow(clippy::large_enum_variant)] // one per model, made once and shared: boxing would buy nothing
enum Prepared {
    Gru(GruStep),
    Transformer(TransformerStep),
}

impl StepWeights {
    /// The prepared weights of `checkpoint`'s model.
    pub fn of(checkpoint: &Checkpoint) -> std::sync::Arc<Self> {
        let m = &checkpoint.model;
        let prepared = match &m.backbone {
            Backbone::Gru(g) => GruStep::of(g, &m.head).map(Prepared::Gru),
            Backbone::Transformer(t) => TransformerStep::of(t, &m.head).map(Prepared::Transformer),
            Backbone::Lstm(_) => None,
        };
        std::sync::Arc::new(Self(prepared))
    }
}

/// `out[r] += a[r] · w` for every row `r`: `w` is `[k][n]`, `a` `[rows][k]`, `out` `[rows][n]`,
/// written so that it vectorises (each step adds a scaled row of `w` to a row of `out`). On
/// x86-64 with AVX2 and FMA (checked at run time) the loop is compiled for them with fused
/// multiply-adds; elsewhere (aarch64 has NEON always) it is the plain loop.
fn rows_times(a: &[f32], w: &[f32], n: usize, out: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
        // SAFETY: the CPU has AVX2 and FMA (just checked), all the function needs.
        unsafe { rows_times_fma(a, w, n, out) };
        return;
    }
    rows_times_with(a, w, n, out, |x, y, acc| acc + x * y);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn rows_times_fma(a: &[f32], w: &[f32], n: usize, out: &mut [f32]) {
    rows_times_with(a, w, n, out, f32::mul_add);
}

#[inline(always)]
fn rows_times_with(a: &[f32], w: &[f32], n: usize, out: &mut [f32], madd: impl Fn(f32, f32, f32) -> f32) {
    let k = w.len().checked_div(n).unwrap_or(0);
    if k == 0 {
        return;
    }
    // Four rows of `w` per pass over a row of `out` (four multiply-adds per element loaded and
    // stored). A `w` larger than a core's cache (a GRU-256's hidden weights: 768 kB) is walked
    // once for all rows of `a`; a small one row by row. Both add in the same order. (No
    // closures here: they would not inherit the caller's target features.)
    let quads = k / 4;
    macro_rules! four_rows {
        ($q:expr, $a_row:expr, $out_row:expr) => {{
            let i = 4 * $q;
            let rows = &w[i * n..(i + 4) * n];
            let (w0, rest) = rows.split_at(n);
            let (w1, rest) = rest.split_at(n);
            let (w2, w3) = rest.split_at(n);
            let (a0, a1, a2, a3) = ($a_row[i], $a_row[i + 1], $a_row[i + 2], $a_row[i + 3]);
            for ((((o, &x0), &x1), &x2), &x3) in $out_row.iter_mut().zip(w0).zip(w1).zip(w2).zip(w3) {
                *o = madd(a3, x3, madd(a2, x2, madd(a1, x1, madd(a0, x0, *o))));
            }
        }};
    }
    macro_rules! rest_rows {
        ($a_row:expr, $out_row:expr) => {{
            for i in 4 * quads..k {
                let ai = $a_row[i];
                for (o, &wv) in $out_row.iter_mut().zip(&w[i * n..(i + 1) * n]) {
                    *o = madd(ai, wv, *o);
                }
            }
        }};
    }
    if a.len() / k > 1 && w.len() > 65_536 {
        for q in 0..quads {
            for (a_row, out_row) in a.chunks_exact(k).zip(out.chunks_exact_mut(n)) {
                four_rows!(q, a_row, out_row);
            }
        }
        for (a_row, out_row) in a.chunks_exact(k).zip(out.chunks_exact_mut(n)) {
            rest_rows!(a_row, out_row);
        }
    } else {
        for (a_row, out_row) in a.chunks_exact(k).zip(out.chunks_exact_mut(n)) {
            for q in 0..quads {
                four_rows!(q, a_row, out_row);
            }
            rest_rows!(a_row, out_row);
        }
    }
}

/// Per-track streaming state.
#[derive(Debug)]
pub struct Streamer<'a> {
    model: &'a TemporalModel,
    standardiser: &'a Standardiser,
    features: beckon_features::FeatureSet,
    temperature: Option<f32>,
    /// Whether steps before a full window get a probability.
    first: crate::FirstProbability,
    /// Frames pushed so far.
    seen: usize,
    /// Transformer: the last 15 selected, standardised frames.
    ring: VecDeque<Vec<f32>>,
    /// The prepared weights, shared by the run's streamers.
    weights: std::sync::Arc<StepWeights>,
    /// GRU by hand: 15 staggered hidden states `[15][H]`.
    states: Vec<f32>,
    /// Transformer by hand: the last 15 frames' cached parts.
    cached: VecDeque<Vec<f32>>,
    /// A GRU this streamer does not compute by hand: 15 staggered hidden states `[15, H]`.
    hidden: Option<Tensor<2>>,
    /// LSTM: 15 staggered states.
    lstm: Option<LstmState<2>>,
    device: Device,
}

impl<'a> Streamer<'a> {
    /// A streamer for one track of `checkpoint`'s model.
    pub fn new(checkpoint: &'a Checkpoint) -> Self {
        Self::sharing(checkpoint, StepWeights::of(checkpoint))
    }

    /// A streamer for one track using `weights` prepared from `checkpoint` (shared by a run's
    /// tracks instead of prepared for each).
    pub fn sharing(checkpoint: &'a Checkpoint, weights: std::sync::Arc<StepWeights>) -> Self {
        let states = match &weights.0 {
            Some(Prepared::Gru(g)) => vec![0.0; WINDOW_LEN * g.h],
            _ => Vec::new(),
        };
        Self {
            weights,
            states,
            cached: VecDeque::with_capacity(WINDOW_LEN),
            model: &checkpoint.model,
            standardiser: &checkpoint.header.standardiser,
            features: checkpoint.header.features,
            temperature: checkpoint.header.temperature,
            first: checkpoint.header.first_probability,
            seen: 0,
            ring: VecDeque::with_capacity(WINDOW_LEN),
            hidden: None,
            lstm: None,
            device: Device::flex(),
        }
    }

    /// Frames pushed so far.
    pub fn seen(&self) -> usize {
        self.seen
    }

    /// Pushes the frame vector of the track's newest observation and returns its probability
    /// (temperature-scaled when the checkpoint carries a temperature), or `None` until 15
    /// frames have been seen (no full window yet) unless the checkpoint gives one from the
    /// first step ([`crate::FirstProbability::FirstStep`]).
    pub fn push(&mut self, raw: &FrameVector) -> Option<f32> {
        let p = self.push_raw(raw)?;
        Some(match self.temperature {
            Some(t) => temperature_scaled(p, f64::from(t)),
            None => p,
        })
    }

    fn push_raw(&mut self, raw: &FrameVector) -> Option<f32> {
        let mut v = *raw;
        self.standardiser.apply(&mut v);
        let mut frame = Vec::with_capacity(self.features.dims());
        self.features.select_into(&v, &mut frame);
        let t = self.seen;
        self.seen += 1;
        match &self.model.backbone {
            Backbone::Transformer(_) => self.push_window(frame),
            Backbone::Gru(_) | Backbone::Lstm(_) => self.push_recurrent(frame, t),
        }
    }

    fn push_window(&mut self, frame: Vec<f32>) -> Option<f32> {
        let d = frame.len();
        if let Some(Prepared::Transformer(t)) = self.weights.0.as_ref() {
            if t.d_in == d {
                if self.cached.len() == WINDOW_LEN {
                    self.cached.pop_front();
                }
                self.cached.push_back(t.frame(&frame));
                return (self.cached.len() == WINDOW_LEN).then(|| t.probability(&self.cached));
            }
        }
        if self.ring.len() == WINDOW_LEN {
            self.ring.pop_front();
        }
        self.ring.push_back(frame);
        if self.ring.len() < WINDOW_LEN {
            return None;
        }
        let flat: Vec<f32> = self.ring.iter().flatten().copied().collect();
        let x = Tensor::<3>::from_data(TensorData::new(flat, [1, WINDOW_LEN, d]), &self.device);
        let p = values(self.model.probabilities(x));
        p.last().copied()
    }

    /// The staggered row whose state is step `t`'s output: from step 14 on, the row started 14
    /// steps ago, which has seen exactly this step's window; before, with
    /// [`crate::FirstProbability::FirstStep`], row 0, started at the track's first step.
    fn row_to_read(&self, t: usize) -> Option<usize> {
        if t + 1 >= WINDOW_LEN {
            Some((t + 1) % WINDOW_LEN)
        } else {
            (self.first == crate::FirstProbability::FirstStep).then_some(0)
        }
    }

    fn push_recurrent(&mut self, frame: Vec<f32>, t: usize) -> Option<f32> {
        let read = self.row_to_read(t);
        let d = frame.len();
        let n = WINDOW_LEN;
        if let Some(Prepared::Gru(w)) = self.weights.0.as_ref() {
            if w.d_in == d {
                // Row `t mod 15` starts afresh at this frame.
                let (h, states) = (w.h, &mut self.states);
                let start = t % n;
                states[start * h..(start + 1) * h].fill(0.0);
                w.step(&frame, states);
                return read.map(|done| w.probability(&states[done * h..(done + 1) * h]));
            }
        }
        // Row `t mod 15` starts afresh at this frame.
        let start = t % n;
        let keep: Vec<f32> = (0..n).map(|r| if r == start { 0.0 } else { 1.0 }).collect();
        let keep = Tensor::<2>::from_data(TensorData::new(keep, [n, 1]), &self.device);
        let x = Tensor::<3>::from_data(TensorData::new(frame.repeat(n), [n, 1, d]), &self.device);
        let states: Tensor<2> = match &self.model.backbone {
            Backbone::Gru(gru) => {
                let h = self.hidden.take().map(|h| h * keep.clone());
                let out: Tensor<2> = gru.forward(x, h).reshape([n, gru.d_hidden]);
                self.hidden = Some(out.clone());
                out
            }
            Backbone::Lstm(lstm) => {
                let state = self.lstm.take().map(|s| LstmState::new(s.cell * keep.clone(), s.hidden * keep.clone()));
                let (_, state) = lstm.forward(x, state);
                let h = state.hidden.clone();
                self.lstm = Some(state);
                h
            }
            Backbone::Transformer(_) => return None,
        };
        let done = read?;
        let [_, width] = states.dims();
        let row = states.slice([done..done + 1, 0..width]);
        let p = values(softmax(self.model.head.forward(row), 1));
        p.get(1).copied()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::gru::GruConfig;
    use burn::nn::LinearConfig;
    use burn::tensor::Distribution;

    /// The Transformer's one-position step against burn's whole-window forward: the newest
    /// frame's probability, on random weights and inputs.
    #[test]
    fn the_transformer_step_is_the_windows_last_output() {
        use crate::temporal::TemporalConfig;
        use beckon_features::FeatureSet;
        crate::with_seed(11, |device| {
            let cfg = TemporalConfig::new(crate::Arch::Transformer, FeatureSet::Multimodal.dims(), 32).with_d_ff(48);
            let model = cfg.init(device);
            let Backbone::Transformer(block) = &model.backbone else { panic!() };
            let step = TransformerStep::of(block, &model.head).expect("a post-norm GELU block");
            let d = cfg.d_input;
            let x = Tensor::<3>::random([1, WINDOW_LEN, d], Distribution::Normal(0.0, 1.0), device);
            let want = values(model.probabilities(x.clone()))[WINDOW_LEN - 1];
            let frames = values(x);
            let window: VecDeque<Vec<f32>> = frames.chunks(d).map(|f| step.frame(f)).collect();
            let got = step.probability(&window);
            assert!((got - want).abs() < 1e-6, "{got} vs {want}");
        });
    }

    /// The hand-written step against burn's `Gru` on the same weights: 15 rows of random states,
    /// one frame, and the head's probability.
    #[test]
    fn the_gru_step_is_burns_gru() {
        crate::with_seed(7, |device| {
            let (d, h) = (5, 12);
            let gru = GruConfig::new(d, h, true).init(device);
            let head = LinearConfig::new(h, 2).init(device);
            let step = GruStep::of(&gru, &head).expect("a sigmoid/tanh GRU");
            let x = Tensor::<2>::random([1, d], Distribution::Normal(0.0, 1.0), device);
            let state = Tensor::<2>::random([WINDOW_LEN, h], Distribution::Normal(0.0, 0.5), device);
            let want = values(gru.forward(x.clone().repeat_dim(0, WINDOW_LEN).reshape([WINDOW_LEN, 1, d]), Some(state.clone())));
            let mut got = values(state);
            step.step(&values(x), &mut got);
            assert_eq!(got.len(), want.len());
            for (g, w) in got.iter().zip(&want) {
                assert!((g - w).abs() < 1e-6, "{g} vs {w}");
            }
            let row = Tensor::<2>::from_data(TensorData::new(got[..h].to_vec(), [1, h]), device);
            let p = values(softmax(head.forward(row), 1))[1];
            assert!((step.probability(&got[..h]) - p).abs() < 1e-6);
        });
    }
}
