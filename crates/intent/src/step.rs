//! A checkpoint's model as plain weights, prepared for the per-frame step: the same equations as
//! the trainer's modules (burn's `Gru`, `Lstm` and post-norm `TransformerEncoder` with their
//! defaults, which are all Beckon builds), on a frame's tiny vectors without a tensor library.
//! On one frame burn's per-operation cost dominated (GRU-96: 60 us a frame, ~30 operations):
//! here a frame is a few matrix-vector products and plain loops.

use std::collections::{BTreeMap, VecDeque};

use beckon_core::rng::SplitMix64;
use beckon_features::WINDOW_LEN;

use crate::burnpack::Tensor;
use crate::config::{Arch, TemporalConfig};

/// A recurrent layer (GRU or LSTM) and its head, its gates' weights side by side: a GRU's
/// three (update z, reset r, new n), an LSTM's four (input i, forget f, output o, cell g).
///
/// GRU, burn's `Gru` with `reset_after` (PyTorch's form): z = σ(x·Wxz + bxz + h·Whz + bhz), r
/// likewise, n = tanh(x·Wxn + bxn + r ⊙ (h·Whn + bhn)), h' = (1 - z) ⊙ n + z ⊙ h.
/// LSTM, burn's `Lstm`: i = σ(x·Wxi + bxi + h·Whi + bhi), f and o likewise, g = tanh(...),
/// c' = f ⊙ c + i ⊙ g, h' = o ⊙ tanh(c').
#[derive(Debug, Clone, PartialEq)]
pub struct RecurrentWeights {
    /// Values per frame.
    pub d_in: usize,
    /// Hidden size.
    pub h: usize,
    /// `[d_in][gates * h]`: the gates' input weights side by side.
    pub wx: Vec<f32>,
    /// `[h][gates * h]`: the gates' hidden weights side by side.
    pub wh: Vec<f32>,
    /// `[gates * h]`: the gates' input biases.
    pub bx: Vec<f32>,
    /// `[gates * h]`: the gates' hidden biases.
    pub bh: Vec<f32>,
    /// The head: `[h][2]`.
    pub head_w: Vec<f32>,
    /// The head's bias, `[2]`.
    pub head_b: Vec<f32>,
}

fn sigmoid(v: f32) -> f32 {
    1.0 / (1.0 + (-v).exp())
}

/// tanh through exp (libm's tanhf goes through expm1f, a third of the GRU step's time): within
/// 1e-7 of it, and exact at the ends (0 and 1 from the sigmoid).
fn tanh(v: f32) -> f32 {
    2.0 * sigmoid(2.0 * v) - 1.0
}

impl RecurrentWeights {
    /// One GRU step of every row of `states` (`[rows][h]`) on the same input `x` (`[d_in]`).
    pub fn gru_step(&self, x: &[f32], states: &mut [f32]) {
        let (h, rows) = (self.h, states.len() / self.h.max(1));
        let mut gx = vec![0.0; 3 * h];
        rows_times(x, &self.wx, 3 * h, &mut gx);
        let mut gh = vec![0.0; rows * 3 * h];
        rows_times(states, &self.wh, 3 * h, &mut gh);
        for (row, g) in states.chunks_mut(h).zip(gh.chunks(3 * h)) {
            for k in 0..h {
                let z = sigmoid(gx[k] + self.bx[k] + g[k] + self.bh[k]);
                let r = sigmoid(gx[h + k] + self.bx[h + k] + g[h + k] + self.bh[h + k]);
                let n = tanh(gx[2 * h + k] + self.bx[2 * h + k] + r * (g[2 * h + k] + self.bh[2 * h + k]));
                row[k] = (1.0 - z) * n + z * row[k];
            }
        }
    }

    /// One LSTM step of every row of `hidden` and `cell` (each `[rows][h]`) on the same input `x`.
    pub fn lstm_step(&self, x: &[f32], hidden: &mut [f32], cell: &mut [f32]) {
        let (h, rows) = (self.h, hidden.len() / self.h.max(1));
        let mut gx = vec![0.0; 4 * h];
        rows_times(x, &self.wx, 4 * h, &mut gx);
        let mut gh = vec![0.0; rows * 4 * h];
        rows_times(hidden, &self.wh, 4 * h, &mut gh);
        let pre = |g: &[f32], part: usize, k: usize| gx[part * h + k] + self.bx[part * h + k] + g[part * h + k] + self.bh[part * h + k];
        for ((row, c), g) in hidden.chunks_mut(h).zip(cell.chunks_mut(h)).zip(gh.chunks(4 * h)) {
            for k in 0..h {
                let (i, f, o, cand) = (sigmoid(pre(g, 0, k)), sigmoid(pre(g, 1, k)), sigmoid(pre(g, 2, k)), tanh(pre(g, 3, k)));
                c[k] = f * c[k] + i * cand;
                row[k] = o * tanh(c[k]);
            }
        }
    }

    /// The head's probability of intent for one hidden state.
    pub fn probability(&self, state: &[f32]) -> f32 {
        head_probability(state, &self.head_w, &self.head_b)
    }
}

/// A one-block Transformer prepared for the per-frame step. Only the newest frame's output is
/// wanted and everything but attention is per position, so a frame costs its own embedding,
/// query, key and value, one attention row over the window and the rest for one position,
/// instead of re-encoding all 15 frames. Query, key and value split as e(x)·W + (pos[p]·W + b):
/// the frame's part is computed once, on arrival; the positions' part once per model. Post-norm
/// (burn's default): x1 = LN1(h + MHA(h)), x2 = LN2(x1 + FF(x1)), out = LN(x2), FF = W2 GELU(W1·).
#[derive(Debug, Clone, PartialEq)]
pub struct TransformerWeights {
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

impl TransformerWeights {
    /// A new frame's cached part `[4d]`: its embedding (without position), then its own query,
    /// key and value products.
    pub fn frame(&self, x: &[f32]) -> Vec<f32> {
        let d = self.d;
        let mut e = self.embed_b.clone();
        rows_times(x, &self.embed_w, d, &mut e);
        let mut qkv = vec![0.0; 3 * d];
        rows_times(&e, &self.wqkv, 3 * d, &mut qkv);
        e.extend(qkv);
        e
    }

    /// The probability for the newest frame of a full window of cached frames (oldest first).
    pub fn probability(&self, window: &VecDeque<Vec<f32>>) -> f32 {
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

/// The linear head's probability of intent for one hidden state: softmax over the two logits,
/// class 1 (`head_w` is `[h][2]`).
fn head_probability(state: &[f32], head_w: &[f32], head_b: &[f32]) -> f32 {
    let mut logits = [head_b[0], head_b[1]];
    for (v, w) in state.iter().zip(head_w.chunks_exact(2)) {
        logits[0] += v * w[0];
        logits[1] += v * w[1];
    }
    1.0 / (1.0 + (logits[0] - logits[1]).exp())
}

/// A checkpoint's model, ready for the per-frame step.
#[derive(Debug, Clone, PartialEq)]
#[allow(clippy::large_enum_variant)] // one per model, made once and shared: boxing would buy nothing
pub enum LiveModel {
    /// A GRU and its head.
    Gru(RecurrentWeights),
    /// An LSTM and its head.
    Lstm(RecurrentWeights),
    /// A one-block Transformer and its head.
    Transformer(TransformerWeights),
}

/// The names and shapes of every tensor of `cfg`'s model, as the trainer's modules name them in
/// a checkpoint of container `version` (2: under `backbone.Gru.` and the like; 1: `gru.`).
fn expected_tensors(cfg: &TemporalConfig, version: u32) -> Vec<(String, Vec<usize>)> {
    let (d_in, h, ff) = (cfg.d_input, cfg.d_hidden, cfg.d_ff);
    let prefix = backbone_prefix(cfg, version);
    let linear = |name: &str, rows: usize, cols: usize| {
        [(format!("{prefix}{name}.weight"), vec![rows, cols]), (format!("{prefix}{name}.bias"), vec![cols])]
    };
    let norm = |name: &str| [(format!("{prefix}{name}.gamma"), vec![h]), (format!("{prefix}{name}.beta"), vec![h])];
    let mut out: Vec<(String, Vec<usize>)> = match cfg.arch {
        Arch::Gru | Arch::Lstm => {
            let gates: &[&str] = if cfg.arch == Arch::Gru { &GATES_GRU } else { &GATES_LSTM };
            gates
                .iter()
                .flat_map(|g| {
                    linear(&format!("{g}.input_transform"), d_in, h).into_iter().chain(linear(&format!("{g}.hidden_transform"), h, h))
                })
                .collect()
        }
        Arch::Transformer => {
            let mut t: Vec<_> = linear("embed", d_in, h).into_iter().collect();
            t.push((format!("{prefix}positions"), vec![WINDOW_LEN, h]));
            for part in ["query", "key", "value", "output"] {
                t.extend(linear(&format!("{LAYER}.mha.{part}"), h, h));
            }
            t.extend(linear(&format!("{LAYER}.pwff.linear_inner"), h, ff));
            t.extend(linear(&format!("{LAYER}.pwff.linear_outer"), ff, h));
            t.extend(norm(&format!("{LAYER}.norm_1")));
            t.extend(norm(&format!("{LAYER}.norm_2")));
            t.extend(norm("norm"));
            t
        }
    };
    out.push(("head.weight".into(), vec![h, 2]));
    out.push(("head.bias".into(), vec![2]));
    out
}

/// burn's GRU gates, in the order the step lays them side by side.
const GATES_GRU: [&str; 3] = ["update_gate", "reset_gate", "new_gate"];
/// burn's LSTM gates, likewise.
const GATES_LSTM: [&str; 4] = ["input_gate", "forget_gate", "output_gate", "cell_gate"];
/// The Transformer's one encoder layer.
const LAYER: &str = "encoder.layers.0";

/// Where a backbone's tensors are named in a checkpoint of container `version`: 2, the one
/// `Backbone` enum (`backbone.Gru.`); 1, three optional backbones (`gru.`).
fn backbone_prefix(cfg: &TemporalConfig, version: u32) -> String {
    match (version, cfg.arch) {
        (1, arch) => format!("{}.", arch.name()),
        (_, Arch::Gru) => "backbone.Gru.".into(),
        (_, Arch::Lstm) => "backbone.Lstm.".into(),
        (_, Arch::Transformer) => "backbone.Transformer.".into(),
    }
}

impl LiveModel {
    /// `cfg`'s model from the tensors of a checkpoint of container `version`: exactly the
    /// tensors its modules have, each of its shape, every value finite; or what is not.
    pub fn from_tensors(cfg: &TemporalConfig, version: u32, mut tensors: BTreeMap<String, Tensor>) -> Result<Self, String> {
        if let Some(problem) = cfg.problem() {
            return Err(format!("model: {problem}"));
        }
        let mut values = BTreeMap::new();
        for (name, shape) in expected_tensors(cfg, version) {
            let t = tensors.remove(&name).ok_or_else(|| format!("weights: no tensor `{name}` (a {} needs it)", cfg.arch.name()))?;
            if t.shape != shape {
                return Err(format!("weights: tensor `{name}` is {:?}, the model's is {shape:?}", t.shape));
            }
            if let Some(bad) = t.values.iter().position(|v| !v.is_finite()) {
                return Err(format!("weights: tensor `{name}` holds a NaN or infinite value (at {bad}): no probability could be computed"));
            }
            values.insert(name, t.values);
        }
        if let Some(extra) = tensors.keys().next() {
            return Err(format!("weights: tensor `{extra}` is not part of a {} (another model's weights?)", cfg.arch.name()));
        }
        // Every name below was checked present above.
        let (head_w, head_b) = (values.remove("head.weight").unwrap_or_default(), values.remove("head.bias").unwrap_or_default());
        let prefix = backbone_prefix(cfg, version);
        let mut take = |name: &str| values.remove(&format!("{prefix}{name}")).unwrap_or_default();
        let (d_in, h) = (cfg.d_input, cfg.d_hidden);
        Ok(match cfg.arch {
            Arch::Gru | Arch::Lstm => {
                let gates: &[&str] = if cfg.arch == Arch::Gru { &GATES_GRU } else { &GATES_LSTM };
                let (mut wx, mut wh, mut bx, mut bh) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
                for gate in gates {
                    wx.push(take(&format!("{gate}.input_transform.weight")));
                    wh.push(take(&format!("{gate}.hidden_transform.weight")));
                    bx.extend(take(&format!("{gate}.input_transform.bias")));
                    bh.extend(take(&format!("{gate}.hidden_transform.bias")));
                }
                let (wx, wh) = (side_by_side(&wx, d_in, h), side_by_side(&wh, h, h));
                let w = RecurrentWeights { d_in, h, wx, wh, bx, bh, head_w, head_b };
                if cfg.arch == Arch::Gru {
                    LiveModel::Gru(w)
                } else {
                    LiveModel::Lstm(w)
                }
            }
            Arch::Transformer => {
                let mut linear = |name: &str| (take(&format!("{name}.weight")), take(&format!("{name}.bias")));
                let (embed_w, embed_b) = linear("embed");
                let (wq, bq) = linear(&format!("{LAYER}.mha.query"));
                let (wk, bk) = linear(&format!("{LAYER}.mha.key"));
                let (wv, bv) = linear(&format!("{LAYER}.mha.value"));
                let (wo, bo) = linear(&format!("{LAYER}.mha.output"));
                let (w1, b1) = linear(&format!("{LAYER}.pwff.linear_inner"));
                let (w2, b2) = linear(&format!("{LAYER}.pwff.linear_outer"));
                let mut norm = |name: &str| (take(&format!("{name}.gamma")), take(&format!("{name}.beta")));
                let norms = [norm(&format!("{LAYER}.norm_1")), norm(&format!("{LAYER}.norm_2")), norm("norm")];
                let pos = take("positions");
                let wqkv = side_by_side(&[wq, wk, wv], h, h);
                let mut pos_qkv: Vec<f32> = [bq, bk, bv].concat().repeat(WINDOW_LEN);
                rows_times(&pos, &wqkv, 3 * h, &mut pos_qkv);
                let (heads, d_ff) = (cfg.n_heads, cfg.d_ff);
                let t = TransformerWeights {
                    d_in,
                    d: h,
                    heads,
                    d_ff,
                    embed_w,
                    embed_b,
                    wqkv,
                    pos_qkv,
                    pos,
                    wo,
                    bo,
                    w1,
                    b1,
                    w2,
                    b2,
                    norms,
                    head_w,
                    head_b,
                };
                LiveModel::Transformer(t)
            }
        })
    }

    /// `cfg`'s model with seeded random weights, uniform in ±1/√width (norms at 1 and 0): for
    /// benchmarks, where a step's cost does not depend on the weights' values.
    pub fn seeded(cfg: &TemporalConfig, seed: u64) -> Result<Self, String> {
        let mut rng = SplitMix64::new(seed);
        let bound = 1.0 / (cfg.d_hidden.max(1) as f64).sqrt();
        let tensors = expected_tensors(cfg, 2)
            .into_iter()
            .map(|(name, shape)| {
                let n = shape.iter().product();
                let values = if name.ends_with(".gamma") {
                    vec![1.0; n]
                } else if name.ends_with(".beta") {
                    vec![0.0; n]
                } else {
                    (0..n).map(|_| ((2.0 * rng.open_unit() - 1.0) * bound) as f32).collect()
                };
                (name, Tensor { shape, values })
            })
            .collect();
        Self::from_tensors(cfg, 2, tensors)
    }

    /// Values per frame the model reads.
    pub fn d_input(&self) -> usize {
        match self {
            LiveModel::Gru(g) => g.d_in,
            LiveModel::Lstm(l) => l.d_in,
            LiveModel::Transformer(t) => t.d_in,
        }
    }

    /// The probability of every frame of one track's `frames` (standardised, selected;
    /// `[seq][d_input]`) as the last of its window, from the 15th on; for a recurrent model
    /// the first 14 frames too, each after the frames before it. What
    /// [`crate::Streamer`] streams, for whole sequences (the load-time check, tests).
    pub fn window_probabilities(&self, frames: &[f32]) -> Vec<Option<f32>> {
        let d = self.d_input().max(1);
        let rows: Vec<&[f32]> = frames.chunks_exact(d).collect();
        let mut out = Vec::with_capacity(rows.len());
        let mut cached: VecDeque<Vec<f32>> = VecDeque::with_capacity(WINDOW_LEN);
        for end in 0..rows.len() {
            let p = match self {
                LiveModel::Transformer(t) => {
                    if cached.len() == WINDOW_LEN {
                        cached.pop_front();
                    }
                    cached.push_back(t.frame(rows[end]));
                    (cached.len() == WINDOW_LEN).then(|| t.probability(&cached))
                }
                LiveModel::Gru(g) => {
                    let mut state = vec![0.0; g.h];
                    for x in &rows[(end + 1).saturating_sub(WINDOW_LEN)..=end] {
                        g.gru_step(x, &mut state);
                    }
                    Some(g.probability(&state))
                }
                LiveModel::Lstm(l) => {
                    let (mut state, mut cell) = (vec![0.0; l.h], vec![0.0; l.h]);
                    for x in &rows[(end + 1).saturating_sub(WINDOW_LEN)..=end] {
                        l.lstm_step(x, &mut state, &mut cell);
                    }
                    Some(l.probability(&state))
                }
            };
            out.push(p);
        }
        out
    }
}

/// Matrices `[rows][cols]` side by side: `[rows][parts * cols]`.
fn side_by_side(parts: &[Vec<f32>], rows: usize, cols: usize) -> Vec<f32> {
    let mut out = Vec::with_capacity(rows * cols * parts.len());
    for r in 0..rows {
        for p in parts {
            out.extend_from_slice(&p[r * cols..(r + 1) * cols]);
        }
    }
    out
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A checkpoint's tensors that are not the model's, of the wrong shape, missing or not
    /// finite are each refused by name.
    #[test]
    fn wrong_tensors_are_refused_by_name() {
        let cfg = TemporalConfig::new(Arch::Gru, 5, 4);
        let good = |cfg: &TemporalConfig| -> BTreeMap<String, Tensor> {
            expected_tensors(cfg, 2).into_iter().map(|(n, s)| (n, Tensor { values: vec![0.1; s.iter().product()], shape: s })).collect()
        };
        assert!(LiveModel::from_tensors(&cfg, 2, good(&cfg)).is_ok());
        let mut missing = good(&cfg);
        missing.remove("head.bias");
        assert!(LiveModel::from_tensors(&cfg, 2, missing).unwrap_err().contains("no tensor `head.bias`"));
        let mut extra = good(&cfg);
        extra.insert("backbone.Gru.clip".into(), Tensor { shape: vec![1], values: vec![0.0] });
        assert!(LiveModel::from_tensors(&cfg, 2, extra).unwrap_err().contains("`backbone.Gru.clip` is not part of a gru"));
        let mut shaped = good(&cfg);
        shaped.insert("head.weight".into(), Tensor { shape: vec![2, 4], values: vec![0.0; 8] });
        assert!(LiveModel::from_tensors(&cfg, 2, shaped).unwrap_err().contains("is [2, 4], the model's is [4, 2]"));
        let mut nan = good(&cfg);
        nan.get_mut("backbone.Gru.reset_gate.hidden_transform.weight").unwrap().values[3] = f32::NAN;
        assert!(LiveModel::from_tensors(&cfg, 2, nan).unwrap_err().contains("NaN"));
        // A GRU's weights are not an LSTM's.
        let lstm = TemporalConfig::new(Arch::Lstm, 5, 4);
        assert!(LiveModel::from_tensors(&lstm, 2, good(&cfg)).is_err());
    }

    /// One GRU step by hand on tiny numbers: with all weights zero but the new gate's input
    /// bias, z = 0.5 and n = tanh(b), so h' = 0.5 tanh(b) + 0.5 h.
    #[test]
    fn a_gru_step_follows_its_equations() {
        let (d_in, h) = (2, 1);
        let mut g = RecurrentWeights {
            d_in,
            h,
            wx: vec![0.0; d_in * 3 * h],
            wh: vec![0.0; 3 * h],
            bx: vec![0.0, 0.0, 0.7],
            bh: vec![0.0; 3],
            head_w: vec![0.0, 1.0],
            head_b: vec![0.0, 0.0],
        };
        let mut state = [0.4f32];
        g.gru_step(&[1.0, -1.0], &mut state);
        let want = 0.5 * 0.7f32.tanh() + 0.5 * 0.4;
        assert!((state[0] - want).abs() < 1e-6, "{} vs {want}", state[0]);
        assert!((g.probability(&state) - sigmoid(state[0])).abs() < 1e-6);
        // The update gate at 1 keeps the state whatever the input.
        g.bx[0] = 40.0;
        let mut kept = [0.25f32];
        g.gru_step(&[3.0, 3.0], &mut kept);
        assert!((kept[0] - 0.25).abs() < 1e-6);
    }

    /// The streamed window probabilities of a recurrent model depend only on the last 15 frames.
    #[test]
    fn a_window_forgets_what_came_before_it() {
        let cfg = TemporalConfig::new(Arch::Lstm, 3, 6);
        let model = LiveModel::seeded(&cfg, 4).unwrap();
        let frames: Vec<f32> = (0..20 * 3).map(|i| ((i * 7919) % 13) as f32 / 6.0 - 1.0).collect();
        let mut changed = frames.clone();
        changed[0] += 5.0; // frame 0, outside the window that ends at frame 15
        let (a, b) = (model.window_probabilities(&frames), model.window_probabilities(&changed));
        assert_ne!(a[14], b[14]);
        assert_eq!(a[15..], b[15..]);
    }
}
