//! The Transformer's training step written out by hand: forward, backward, per-frame
//! cross-entropy and Adam, on flat buffers.
//!
//! Why: profiling an epoch on burn's autodiff put about half of it outside the matrix
//! products (per-operation dispatch, the graph, allocation, copies, GELU's erf one value at a
//! time), and burn's products of the 15 x 15 attention run one small batched kernel per
//! operation. Here each product is one `gemm` call on reused buffers and the element-wise parts
//! are plain loops.
//!
//! The model is [`crate::temporal::TransformerBlock`] + head, post-norm as burn builds it
//! (rows are window-major frames, `[n * 15][·]`):
//! h = x·We + be + pos; q, k, v = h·W + b; per window and head a = softmax(q·kᵀ / √d_k),
//! c = drop(a)·v; x1 = LN1(h + drop(c·Wo + bo)); x2 = LN2(x1 + drop(drop(gelu(x1·W1 + b1))·W2 + b2));
//! logits = LN(x2)·Wh + bh. The dropout masks come from [`DropoutMasks`] in the order burn's
//! training copy draws them (attention, attention output, feed-forward inner, feed-forward
//! output), so the two trainings see the same masks and can be tested against each other.

use std::ops::Range;

use beckon_features::{WindowBatch, WINDOW_LEN};
use burn::module::Param;
use burn::nn::{LayerNorm, Linear};
use burn::tensor::{Device, Tensor, TensorData};

use crate::hand::{
    add_rows, column_sums, cross_entropy_grad, dot, exp, gelu, gelu_grad, matmul, matmul_strided, sum, HandTrainer, View, Weights,
};
use crate::temporal::{Backbone, DropoutMasks, TemporalModel};

/// burn's LayerNorm epsilon, which every norm of these models keeps (their configs do not set it).
const LAYER_NORM_EPS: f32 = 1e-5;

/// The weights, in their order in the flat vector.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Part {
    EmbedW,
    EmbedB,
    Pos,
    QueryW,
    QueryB,
    KeyW,
    KeyB,
    ValueW,
    ValueB,
    OutW,
    OutB,
    Norm1G,
    Norm1B,
    InnerW,
    InnerB,
    OuterW,
    OuterB,
    Norm2G,
    Norm2B,
    NormG,
    NormB,
    HeadW,
    HeadB,
}

const ORDER: [Part; 23] = [
    Part::EmbedW,
    Part::EmbedB,
    Part::Pos,
    Part::QueryW,
    Part::QueryB,
    Part::KeyW,
    Part::KeyB,
    Part::ValueW,
    Part::ValueB,
    Part::OutW,
    Part::OutB,
    Part::Norm1G,
    Part::Norm1B,
    Part::InnerW,
    Part::InnerB,
    Part::OuterW,
    Part::OuterB,
    Part::Norm2G,
    Part::Norm2B,
    Part::NormG,
    Part::NormB,
    Part::HeadW,
    Part::HeadB,
];

/// Sizes and where each weight sits in the flat vector.
#[derive(Debug, Clone)]
struct Layout {
    d_in: usize,
    d: usize,
    heads: usize,
    d_ff: usize,
    offsets: [usize; ORDER.len() + 1],
}

impl Layout {
    fn new(d_in: usize, d: usize, heads: usize, d_ff: usize) -> Self {
        let mut offsets = [0; ORDER.len() + 1];
        let len = |w: Part| match w {
            Part::EmbedW => d_in * d,
            Part::Pos => WINDOW_LEN * d,
            Part::QueryW | Part::KeyW | Part::ValueW | Part::OutW => d * d,
            Part::InnerW | Part::OuterW => d * d_ff,
            Part::InnerB => d_ff,
            Part::HeadW => 2 * d,
            Part::HeadB => 2,
            _ => d,
        };
        for (i, &w) in ORDER.iter().enumerate() {
            offsets[i + 1] = offsets[i] + len(w);
        }
        Self { d_in, d, heads, d_ff, offsets }
    }

    fn range(&self, w: Part) -> Range<usize> {
        let i = w as usize;
        self.offsets[i]..self.offsets[i + 1]
    }
}

/// Dropout probabilities of the four places burn's encoder layer drops.
#[derive(Debug, Clone, Copy)]
struct Drops {
    attention: f64,
    attention_out: f64,
    inner: f64,
    outer: f64,
}

/// A layer norm's kept values for its backward pass.
#[derive(Debug, Clone, Default)]
struct Norm {
    /// `[rows][d]` (x - mean) / std.
    xhat: Vec<f32>,
    /// `[rows]` 1 / std.
    rstd: Vec<f32>,
    /// `[rows][d]` the output.
    y: Vec<f32>,
}

/// Buffers of one step, kept between steps.
#[derive(Debug, Clone, Default)]
struct Scratch {
    /// `[rows][d_in]` inputs; `[rows]` labels.
    x: Vec<f32>,
    labels: Vec<usize>,
    /// `[rows][d]` embedding + positions.
    h: Vec<f32>,
    /// `[rows][d]` each.
    q: Vec<f32>,
    k: Vec<f32>,
    v: Vec<f32>,
    /// `[n][heads][15][15]` attention weights, then with dropout.
    att: Vec<f32>,
    att_dropped: Vec<f32>,
    /// `[rows][d]` the heads' context side by side.
    ctx: Vec<f32>,
    norm1: Norm,
    /// `[rows][d_ff]` the inner pre-activation, then the activation with dropout.
    inner: Vec<f32>,
    inner_dropped: Vec<f32>,
    norm2: Norm,
    norm: Norm,
    /// `[rows][2]` logits, then their gradient.
    logits: Vec<f32>,
    /// Dropout masks in burn's shapes.
    mask_att: Vec<f32>,
    mask_out: Vec<f32>,
    mask_inner: Vec<f32>,
    mask_outer: Vec<f32>,
    /// Backward: `[rows][d]` working gradients, `[rows][d_ff]`, `[15][15]`.
    dy: Vec<f32>,
    dx: Vec<f32>,
    dinner: Vec<f32>,
    dctx: Vec<f32>,
    dq: Vec<f32>,
    dk: Vec<f32>,
    dv: Vec<f32>,
    dh: Vec<f32>,
    datt: Vec<f32>,
}

/// A Transformer + head being trained by hand.
#[derive(Debug, Clone)]
pub(crate) struct TransformerTrainer {
    layout: Layout,
    drops: Drops,
    weights: Weights,
    dropout: DropoutMasks,
    scratch: Scratch,
    /// The model the weights came from: its structure, for [`TransformerTrainer::model`].
    template: TemporalModel,
}

fn values<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().try_to_vec::<f32>().unwrap_or_default()
}

fn linear_parts(l: &Linear) -> Option<[Vec<f32>; 2]> {
    Some([values(l.weight.val()), values(l.bias.as_ref()?.val())])
}

fn norm_parts(n: &LayerNorm) -> Option<[Vec<f32>; 2]> {
    Some([values(n.gamma.val()), values(n.beta.as_ref()?.val())])
}

impl TransformerTrainer {
    /// A trainer starting from `model`'s weights, or `None` if this step does not compute
    /// `model` (not a Transformer, pre-norm, quiet softmax, another activation, more than one
    /// layer, a missing bias). `dropout` draws the masks.
    pub(crate) fn of(model: &TemporalModel, adam_epsilon: f32, weight_decay: f32, dropout: DropoutMasks) -> Option<Self> {
        use burn::nn::activation::Activation;
        let Backbone::Transformer(t) = &model.backbone else { return None };
        let [layer] = t.encoder.layers.as_slice() else { return None };
        let (mha, ff) = (&layer.mha, &layer.pwff);
        if layer.norm_first || mha.quiet_softmax || !matches!(ff.activation, Activation::Gelu(_)) {
            return None;
        }
        let (d, heads) = (mha.d_model, mha.n_heads);
        if heads == 0 || !d.is_multiple_of(heads) || mha.d_k != d / heads {
            return None;
        }
        let [embed_w, embed_b] = linear_parts(&t.embed)?;
        let d_in = embed_w.len() / d.max(1);
        let [inner_w, inner_b] = linear_parts(&ff.linear_inner)?;
        let layout = Layout::new(d_in, d, heads, inner_b.len());
        let [query_w, query_b] = linear_parts(&mha.query)?;
        let [key_w, key_b] = linear_parts(&mha.key)?;
        let [value_w, value_b] = linear_parts(&mha.value)?;
        let [out_w, out_b] = linear_parts(&mha.output)?;
        let [norm1_g, norm1_b] = norm_parts(&layer.norm_1)?;
        let [outer_w, outer_b] = linear_parts(&ff.linear_outer)?;
        let [norm2_g, norm2_b] = norm_parts(&layer.norm_2)?;
        let [norm_g, norm_b] = norm_parts(&t.norm)?;
        let [head_w, head_b] = linear_parts(&model.head)?;
        // In `ORDER`.
        let pieces = [
            embed_w,
            embed_b,
            values(t.positions.val()),
            query_w,
            query_b,
            key_w,
            key_b,
            value_w,
            value_b,
            out_w,
            out_b,
            norm1_g,
            norm1_b,
            inner_w,
            inner_b,
            outer_w,
            outer_b,
            norm2_g,
            norm2_b,
            norm_g,
            norm_b,
            head_w,
            head_b,
        ];
        // Every weight must have the size the layout gives it (positions for 15 frames).
        if pieces.iter().zip(ORDER).any(|(v, w)| v.len() != layout.range(w).len()) {
            return None;
        }
        let params = pieces.concat();
        let drops =
            Drops { attention: mha.dropout.prob, attention_out: layer.dropout.prob, inner: ff.dropout.prob, outer: layer.dropout.prob };
        Some(Self {
            layout,
            drops,
            weights: Weights::new(params, adam_epsilon, weight_decay),
            dropout,
            scratch: Scratch::default(),
            template: model.clone(),
        })
    }

    fn part(&self, w: Part) -> &[f32] {
        &self.weights.params[self.layout.range(w)]
    }
}

impl HandTrainer for TransformerTrainer {
    fn weights(&mut self) -> &mut Weights {
        &mut self.weights
    }

    /// The current weights as a burn model on `device` (the template's structure).
    fn model(&self, device: &Device) -> TemporalModel {
        let Layout { d_in, d, d_ff, .. } = self.layout;
        let mut model = self.template.clone();
        let t2 = |w: Part, rows: usize, cols: usize| {
            Param::from_tensor(Tensor::from_data(TensorData::new(self.part(w).to_vec(), [rows, cols]), device))
        };
        let t1 = |w: Part| {
            let v = self.part(w).to_vec();
            let n = v.len();
            Param::from_tensor(Tensor::from_data(TensorData::new(v, [n]), device))
        };
        let set_linear = |l: &mut Linear, w: Part, b: Part, rows: usize, cols: usize| {
            l.weight = t2(w, rows, cols);
            l.bias = Some(t1(b));
        };
        let set_norm = |n: &mut LayerNorm, g: Part, b: Part| {
            n.gamma = t1(g);
            n.beta = Some(t1(b));
        };
        if let Backbone::Transformer(t) = &mut model.backbone {
            set_linear(&mut t.embed, Part::EmbedW, Part::EmbedB, d_in, d);
            t.positions = t2(Part::Pos, WINDOW_LEN, d);
            if let Some(layer) = t.encoder.layers.first_mut() {
                set_linear(&mut layer.mha.query, Part::QueryW, Part::QueryB, d, d);
                set_linear(&mut layer.mha.key, Part::KeyW, Part::KeyB, d, d);
                set_linear(&mut layer.mha.value, Part::ValueW, Part::ValueB, d, d);
                set_linear(&mut layer.mha.output, Part::OutW, Part::OutB, d, d);
                set_norm(&mut layer.norm_1, Part::Norm1G, Part::Norm1B);
                set_linear(&mut layer.pwff.linear_inner, Part::InnerW, Part::InnerB, d, d_ff);
                set_linear(&mut layer.pwff.linear_outer, Part::OuterW, Part::OuterB, d_ff, d);
                set_norm(&mut layer.norm_2, Part::Norm2G, Part::Norm2B);
            }
            set_norm(&mut t.norm, Part::NormG, Part::NormB);
        }
        set_linear(&mut model.head, Part::HeadW, Part::HeadB, d, 2);
        model
    }

    /// Forward and backward: fills `self.weights.grads` with the gradient of the mean per-frame
    /// cross-entropy over windows `idx` (dropout drawn anew) and returns that loss.
    fn loss_and_grads(&mut self, batch: &WindowBatch, idx: &[usize]) -> f32 {
        // The element-wise loops (norms, GELU, softmax, masks) compiled for AVX2 where the CPU
        // has it: x86-64's baseline lacks even a vector `floor`, which `exp` needs. Without
        // fused multiply-adds in the source the results are the same bits either way.
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has AVX2 and FMA (just checked), all the function needs.
            return unsafe { self.loss_and_grads_avx2(batch, idx) };
        }
        self.loss_and_grads_plain(batch, idx)
    }
}

impl TransformerTrainer {
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    fn loss_and_grads_avx2(&mut self, batch: &WindowBatch, idx: &[usize]) -> f32 {
        self.loss_and_grads_plain(batch, idx)
    }

    #[inline(always)]
    fn loss_and_grads_plain(&mut self, batch: &WindowBatch, idx: &[usize]) -> f32 {
        let Layout { d_in, d, heads, d_ff, .. } = self.layout;
        let (n, t_len) = (idx.len(), WINDOW_LEN);
        let rows = n * t_len;
        let d_k = d / heads;
        let scale = (d_k as f32).sqrt();
        let Self { layout, drops, weights, dropout, scratch: s, .. } = self;
        let (params, grads) = (&weights.params, &mut weights.grads);
        let p = |w: Part| &params[layout.range(w)];

        s.x.clear();
        s.labels.clear();
        for &i in idx {
            s.x.extend_from_slice(&batch.inputs[i * t_len * d_in..(i + 1) * t_len * d_in]);
            s.labels.extend(batch.frame_labels[i * t_len..(i + 1) * t_len].iter().map(|&l| usize::from(l)));
        }
        // The masks, in the order (and shapes) burn's training copy draws them.
        let att_len = n * heads * t_len * t_len;
        let drop_att = dropout.fill(att_len, drops.attention, &mut s.mask_att);
        let drop_out = dropout.fill(rows * d, drops.attention_out, &mut s.mask_out);
        let drop_inner = dropout.fill(rows * d_ff, drops.inner, &mut s.mask_inner);
        let drop_outer = dropout.fill(rows * d, drops.outer, &mut s.mask_outer);

        // Embedding and positions.
        s.h.resize(rows * d, 0.0);
        matmul(&mut s.h, View::rows(&s.x, rows, d_in), View::rows(p(Part::EmbedW), d_in, d), false);
        add_rows(&mut s.h, p(Part::EmbedB));
        for window in s.h.chunks_exact_mut(t_len * d) {
            for (v, pos) in window.iter_mut().zip(p(Part::Pos)) {
                *v += pos;
            }
        }
        // Attention.
        for (out, w, b) in
            [(&mut s.q, Part::QueryW, Part::QueryB), (&mut s.k, Part::KeyW, Part::KeyB), (&mut s.v, Part::ValueW, Part::ValueB)]
        {
            out.resize(rows * d, 0.0);
            matmul(out, View::rows(&s.h, rows, d), View::rows(p(w), d, d), false);
            add_rows(out, p(b));
        }
        s.att.resize(att_len, 0.0);
        s.ctx.resize(rows * d, 0.0);
        let tt = t_len * t_len;
        for i in 0..n {
            for head in 0..heads {
                let at = i * t_len * d + head * d_k;
                let block = (i * heads + head) * tt..(i * heads + head + 1) * tt;
                let a = &mut s.att[block.clone()];
                let (q, k) = (View::block(&s.q[at..], t_len, d_k, d), View::block(&s.k[at..], t_len, d_k, d));
                matmul(a, q, k.t(), false);
                for row in a.chunks_exact_mut(t_len) {
                    softmax_scaled(row, scale);
                }
            }
        }
        let att_used: &[f32] = if drop_att {
            product_into(&mut s.att_dropped, &s.att, &s.mask_att);
            &s.att_dropped
        } else {
            &s.att
        };
        for i in 0..n {
            for head in 0..heads {
                let at = i * t_len * d + head * d_k;
                let block = (i * heads + head) * tt..(i * heads + head + 1) * tt;
                let v = View::block(&s.v[at..], t_len, d_k, d);
                matmul_strided(&mut s.ctx[at..], d, View::rows(&att_used[block], t_len, t_len), v, false);
            }
        }
        // x1 = LN1(h + drop(ctx·Wo + bo)), the sum built in `dx`.
        s.dx.resize(rows * d, 0.0);
        matmul(&mut s.dx, View::rows(&s.ctx, rows, d), View::rows(p(Part::OutW), d, d), false);
        add_rows(&mut s.dx, p(Part::OutB));
        if drop_out {
            mul_in_place(&mut s.dx, &s.mask_out);
        }
        add_in_place(&mut s.dx, &s.h);
        layer_norm(&s.dx, p(Part::Norm1G), p(Part::Norm1B), d, &mut s.norm1);
        // Feed-forward: x2 = LN2(x1 + drop(drop(gelu(x1·W1 + b1))·W2 + b2)).
        s.inner.resize(rows * d_ff, 0.0);
        matmul(&mut s.inner, View::rows(&s.norm1.y, rows, d), View::rows(p(Part::InnerW), d, d_ff), false);
        add_rows(&mut s.inner, p(Part::InnerB));
        s.inner_dropped.resize(s.inner.len(), 0.0);
        for (o, &u) in s.inner_dropped.iter_mut().zip(&s.inner) {
            *o = gelu(u);
        }
        if drop_inner {
            mul_in_place(&mut s.inner_dropped, &s.mask_inner);
        }
        matmul(&mut s.dx, View::rows(&s.inner_dropped, rows, d_ff), View::rows(p(Part::OuterW), d_ff, d), false);
        add_rows(&mut s.dx, p(Part::OuterB));
        if drop_outer {
            mul_in_place(&mut s.dx, &s.mask_outer);
        }
        add_in_place(&mut s.dx, &s.norm1.y);
        layer_norm(&s.dx, p(Part::Norm2G), p(Part::Norm2B), d, &mut s.norm2);
        layer_norm(&s.norm2.y, p(Part::NormG), p(Part::NormB), d, &mut s.norm);
        s.logits.resize(rows * 2, 0.0);
        matmul(&mut s.logits, View::rows(&s.norm.y, rows, d), View::rows(p(Part::HeadW), d, 2), false);
        add_rows(&mut s.logits, p(Part::HeadB));
        let loss = cross_entropy_grad(&mut s.logits, &s.labels);

        // Backward. Each weight's gradient is written once, whole.
        let r = |w: Part| layout.range(w);
        // A norm's gamma and beta lie side by side.
        let norm_pair = |g: Part, b: Part| r(g).start..r(b).end;
        matmul(&mut grads[r(Part::HeadW)], View::rows(&s.norm.y, rows, d).t(), View::rows(&s.logits, rows, 2), false);
        column_sums(&s.logits, &mut grads[r(Part::HeadB)]);
        s.dy.resize(rows * d, 0.0);
        matmul(&mut s.dy, View::rows(&s.logits, rows, 2), View::rows(p(Part::HeadW), d, 2).t(), false);
        layer_norm_backward(&s.dy, &s.norm, p(Part::NormG), d, &mut s.dx, &mut grads[norm_pair(Part::NormG, Part::NormB)]);
        layer_norm_backward(&s.dx, &s.norm2, p(Part::Norm2G), d, &mut s.dy, &mut grads[norm_pair(Part::Norm2G, Part::Norm2B)]);
        // dy: the gradient on x2's sum. Through the feed-forward (dx: its part on x1).
        dropped_into(&mut s.dx, &s.dy, drop_outer.then_some(&s.mask_outer[..]));
        matmul(&mut grads[r(Part::OuterW)], View::rows(&s.inner_dropped, rows, d_ff).t(), View::rows(&s.dx, rows, d), false);
        column_sums(&s.dx, &mut grads[r(Part::OuterB)]);
        s.dinner.resize(rows * d_ff, 0.0);
        matmul(&mut s.dinner, View::rows(&s.dx, rows, d), View::rows(p(Part::OuterW), d_ff, d).t(), false);
        if drop_inner {
            mul_in_place(&mut s.dinner, &s.mask_inner);
        }
        for (g, &u) in s.dinner.iter_mut().zip(&s.inner) {
            *g *= gelu_grad(u);
        }
        matmul(&mut grads[r(Part::InnerW)], View::rows(&s.norm1.y, rows, d).t(), View::rows(&s.dinner, rows, d_ff), false);
        column_sums(&s.dinner, &mut grads[r(Part::InnerB)]);
        // The residual's part and the feed-forward's, on x1.
        matmul(&mut s.dy, View::rows(&s.dinner, rows, d_ff), View::rows(p(Part::InnerW), d, d_ff).t(), true);
        layer_norm_backward(&s.dy, &s.norm1, p(Part::Norm1G), d, &mut s.dh, &mut grads[norm_pair(Part::Norm1G, Part::Norm1B)]);
        // dh: the gradient on x1's sum, h's residual part already in. Through the attention.
        dropped_into(&mut s.dx, &s.dh, drop_out.then_some(&s.mask_out[..]));
        matmul(&mut grads[r(Part::OutW)], View::rows(&s.ctx, rows, d).t(), View::rows(&s.dx, rows, d), false);
        column_sums(&s.dx, &mut grads[r(Part::OutB)]);
        s.dctx.resize(rows * d, 0.0);
        matmul(&mut s.dctx, View::rows(&s.dx, rows, d), View::rows(p(Part::OutW), d, d).t(), false);
        for buf in [&mut s.dq, &mut s.dk, &mut s.dv] {
            buf.resize(rows * d, 0.0);
        }
        s.datt.resize(tt, 0.0);
        for i in 0..n {
            for head in 0..heads {
                let at = i * t_len * d + head * d_k;
                let block = (i * heads + head) * tt..(i * heads + head + 1) * tt;
                let dctx = View::block(&s.dctx[at..], t_len, d_k, d);
                let (q, k, v) = (
                    View::block(&s.q[at..], t_len, d_k, d),
                    View::block(&s.k[at..], t_len, d_k, d),
                    View::block(&s.v[at..], t_len, d_k, d),
                );
                matmul_strided(&mut s.dv[at..], d, View::rows(&att_used[block.clone()], t_len, t_len).t(), dctx, false);
                matmul(&mut s.datt, dctx, v.t(), false);
                if drop_att {
                    mul_in_place(&mut s.datt, &s.mask_att[block.clone()]);
                }
                for (g, a) in s.datt.chunks_exact_mut(t_len).zip(s.att[block].chunks_exact(t_len)) {
                    softmax_backward_scaled(g, a, scale);
                }
                let ds = View::rows(&s.datt, t_len, t_len);
                matmul_strided(&mut s.dq[at..], d, ds, k, false);
                matmul_strided(&mut s.dk[at..], d, ds.t(), q, false);
            }
        }
        for (dpart, w, b) in [(&s.dq, Part::QueryW, Part::QueryB), (&s.dk, Part::KeyW, Part::KeyB), (&s.dv, Part::ValueW, Part::ValueB)] {
            matmul(&mut grads[r(w)], View::rows(&s.h, rows, d).t(), View::rows(dpart, rows, d), false);
            column_sums(dpart, &mut grads[r(b)]);
            matmul(&mut s.dh, View::rows(dpart, rows, d), View::rows(p(w), d, d).t(), true);
        }
        // Embedding and positions.
        let dpos = &mut grads[r(Part::Pos)];
        dpos.fill(0.0);
        for window in s.dh.chunks_exact(t_len * d) {
            for (g, v) in dpos.iter_mut().zip(window) {
                *g += v;
            }
        }
        matmul(&mut grads[r(Part::EmbedW)], View::rows(&s.x, rows, d_in).t(), View::rows(&s.dh, rows, d), false);
        column_sums(&s.dh, &mut grads[r(Part::EmbedB)]);
        loss
    }
}

/// `out = a ⊙ b`. A loop of its own: `extend` over a mapped iterator went through a generic
/// `fold` outside the AVX2 build.
#[inline(always)]
fn product_into(out: &mut Vec<f32>, a: &[f32], b: &[f32]) {
    out.resize(a.len(), 0.0);
    for ((o, x), y) in out.iter_mut().zip(a).zip(b) {
        *o = x * y;
    }
}

/// `out = g ⊙ mask`, or `g` itself without dropout.
#[inline(always)]
fn dropped_into(out: &mut Vec<f32>, g: &[f32], mask: Option<&[f32]>) {
    match mask {
        Some(mask) => product_into(out, g, mask),
        None => {
            out.clear();
            out.extend_from_slice(g);
        }
    }
}

#[inline(always)]
fn mul_in_place(a: &mut [f32], b: &[f32]) {
    for (x, y) in a.iter_mut().zip(b) {
        *x *= y;
    }
}

#[inline(always)]
fn add_in_place(a: &mut [f32], b: &[f32]) {
    for (x, y) in a.iter_mut().zip(b) {
        *x += y;
    }
}

/// One row of scores: divided by `scale`, then softmax, in place.
#[inline(always)]
fn softmax_scaled(row: &mut [f32], scale: f32) {
    let mut max = f32::NEG_INFINITY;
    for v in row.iter_mut() {
        *v /= scale;
        max = max.max(*v);
    }
    let mut sum = 0.0;
    for v in row.iter_mut() {
        *v = exp(*v - max);
        sum += *v;
    }
    for v in row.iter_mut() {
        *v /= sum;
    }
}

/// One row back through [`softmax_scaled`]: `g` (the gradient on its output `a`) becomes the
/// gradient on the unscaled scores.
#[inline(always)]
fn softmax_backward_scaled(g: &mut [f32], a: &[f32], scale: f32) {
    let dot: f32 = g.iter().zip(a).map(|(g, a)| g * a).sum();
    for (g, a) in g.iter_mut().zip(a) {
        *g = a * (*g - dot) / scale;
    }
}

/// Layer norm over rows of `d` (biased variance, epsilon 1e-5), keeping what the backward needs.
#[inline(always)]
fn layer_norm(x: &[f32], gamma: &[f32], beta: &[f32], d: usize, out: &mut Norm) {
    let rows = x.len() / d;
    out.xhat.resize(x.len(), 0.0);
    out.y.resize(x.len(), 0.0);
    out.rstd.resize(rows, 0.0);
    let kept = out.xhat.chunks_exact_mut(d).zip(out.y.chunks_exact_mut(d)).zip(out.rstd.iter_mut());
    for (row, ((xhat, y), rstd)) in x.chunks_exact(d).zip(kept) {
        let mean = sum(row) / d as f32;
        for (xh, v) in xhat.iter_mut().zip(row) {
            *xh = v - mean;
        }
        let var = dot(xhat, xhat) / d as f32;
        let inv = 1.0 / (var + LAYER_NORM_EPS).sqrt();
        *rstd = inv;
        for (((xh, y), g), b) in xhat.iter_mut().zip(y.iter_mut()).zip(gamma).zip(beta) {
            *xh *= inv;
            *y = *xh * g + b;
        }
    }
}

/// Back through [`layer_norm`]: `dy` (on its output) gives `dx` (on its input) and the gradients
/// of gamma and beta, side by side in `dgamma_dbeta` (`[2][d]`, as they lie in the flat vector).
#[inline(always)]
fn layer_norm_backward(dy: &[f32], kept: &Norm, gamma: &[f32], d: usize, dx: &mut Vec<f32>, dgamma_dbeta: &mut [f32]) {
    dx.resize(dy.len(), 0.0);
    dgamma_dbeta.fill(0.0);
    let (dgamma, dbeta) = dgamma_dbeta.split_at_mut(d);
    let inv_d = 1.0 / d as f32;
    for (((dy, xhat), rstd), dx) in dy.chunks_exact(d).zip(kept.xhat.chunks_exact(d)).zip(&kept.rstd).zip(dx.chunks_exact_mut(d)) {
        for (((dg, db), &gy), &xh) in dgamma.iter_mut().zip(dbeta.iter_mut()).zip(dy).zip(xhat) {
            *dg += gy * xh;
            *db += gy;
        }
        // First dy ⊙ gamma, the gradient on x̂; then, in place, the gradient on x.
        for ((o, &gy), &gm) in dx.iter_mut().zip(dy).zip(gamma) {
            *o = gy * gm;
        }
        let (mean_g, mean_gx) = (sum(dx) * inv_d, dot(dx, xhat) * inv_d);
        for (o, &xh) in dx.iter_mut().zip(xhat) {
            *o = rstd * (*o - mean_g - xh * mean_gx);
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
    use burn::optim::decay::WeightDecayConfig;
    use burn::optim::{AdamConfig, GradientsParams};

    fn flat(model: &TemporalModel) -> Vec<f32> {
        TransformerTrainer::of(model, 1e-8, 0.0, DropoutMasks::new(0)).map(|t| t.weights.params).unwrap_or_default()
    }

    /// burn's gradients in the trainer's flat layout: the same walk over the modules as
    /// [`TransformerTrainer::of`] makes over the weights.
    fn burn_grads(model: &TemporalModel, grads: &burn::tensor::Gradients) -> Vec<f32> {
        let Backbone::Transformer(t) = &model.backbone else { return Vec::new() };
        let Some(layer) = t.encoder.layers.first() else { return Vec::new() };
        fn of<const D: usize>(p: &Param<Tensor<D>>, grads: &burn::tensor::Gradients) -> Vec<f32> {
            p.val().grad(grads).map(values).unwrap_or_else(|| vec![0.0; p.val().shape().num_elements()])
        }
        let lin = |l: &Linear| [of(&l.weight, grads), l.bias.as_ref().map(|b| of(b, grads)).unwrap_or_default()].concat();
        let norm = |n: &LayerNorm| [of(&n.gamma, grads), n.beta.as_ref().map(|b| of(b, grads)).unwrap_or_default()].concat();
        let mut out = lin(&t.embed);
        out.extend(of(&t.positions, grads));
        for l in [&layer.mha.query, &layer.mha.key, &layer.mha.value, &layer.mha.output] {
            out.extend(lin(l));
        }
        out.extend(norm(&layer.norm_1));
        out.extend(lin(&layer.pwff.linear_inner));
        out.extend(lin(&layer.pwff.linear_outer));
        out.extend(norm(&layer.norm_2));
        out.extend(norm(&t.norm));
        out.extend(lin(&model.head));
        out
    }

    /// Three Adam steps by hand and by burn's autodiff (through the training copy of burn's
    /// encoder, the same dropout masks) from the same weights on the same batches: the loss,
    /// every gradient and every weight after each step agree.
    #[test]
    fn steps_match_burns_autodiff_training() {
        for dropout in [0.0, 0.1] {
            crate::with_seed(11, |device| {
                let ad = device.clone().autodiff();
                let (d_in, d) = (5, 8);
                let cfg = TemporalConfig::new(Arch::Transformer, d_in, d).with_d_ff(12).with_n_heads(2).with_dropout(dropout);
                let mut model = cfg.init(&ad);
                let mut burn_drop = DropoutMasks::new(5);
                // burn draws each weight when it is first read: read them all before copying.
                let _ = model.forward_train(Tensor::zeros([1, WINDOW_LEN, d_in], &ad), &mut DropoutMasks::new(99));
                let mut ours = TransformerTrainer::of(&model.valid(), 1e-8, 1e-5, DropoutMasks::new(5)).expect("a plain Transformer");
                let mut optim = AdamConfig::new().with_epsilon(1e-8).with_weight_decay(Some(WeightDecayConfig::new(1e-5))).init();
                let batch = crate::hand::tests::random_windows(9, d_in, device);
                let loss_fn = CrossEntropyLossConfig::new().init(&ad);
                for (step, idx) in [vec![0, 3, 5, 8], vec![1, 2, 4], vec![8, 7, 6, 0, 2]].iter().enumerate() {
                    let (x, y) = crate::train::tensors(&batch, idx, &ad);
                    let logits = model.forward_train(x, &mut burn_drop).reshape([idx.len() * WINDOW_LEN, 2]);
                    let loss = loss_fn.forward(logits, y);
                    let want_loss: f32 = loss.clone().into_scalar();
                    let raw = loss.backward();
                    let want_grads = burn_grads(&model, &raw);
                    let grads = GradientsParams::from_grads(raw, &model);
                    model = optim.step(1e-2, model, grads);

                    let got_loss = ours.loss_and_grads(&batch, idx);
                    let at = format!("dropout {dropout}, step {step}");
                    assert!((got_loss - want_loss).abs() < 1e-5, "{at}: loss {got_loss} vs burn's {want_loss}");
                    assert_eq!(ours.weights.grads.len(), want_grads.len(), "{at}");
                    for (j, (g, w)) in ours.weights.grads.iter().zip(&want_grads).enumerate() {
                        assert!((g - w).abs() <= 1e-6 + 1e-4 * w.abs(), "{at}: gradient {j}: {g} vs burn's {w}");
                    }
                    ours.weights.descend(1e-2);
                    let (got, want) = (ours.weights.params.clone(), flat(&model.valid()));
                    assert_eq!(got.len(), want.len());
                    // The key bias adds one constant to a row of scores, which softmax removes:
                    // its gradient is zero but for rounding (checked above to 1e-6), and Adam
                    // scales that noise up to whole steps, differently in the two. It is left out.
                    let key_bias = ours.layout.range(Part::KeyB);
                    let differ = got.iter().zip(&want).enumerate().filter(|(j, _)| !key_bias.contains(j));
                    let (j, worst) = differ.map(|(j, (g, w))| (j, (g - w).abs())).fold((0, 0.0f32), |a, b| if b.1 > a.1 { b } else { a });
                    let which = ORDER.iter().find(|&&w| ours.layout.range(w).contains(&j));
                    assert!(worst < 2e-6, "{at}: weights differ by up to {worst} at {j} ({which:?})");
                }
                let back = ours.model(device);
                assert_eq!(flat(&back), ours.weights.params);
                assert_eq!(back.num_params(), model.valid().num_params());
            });
        }
    }

    #[test]
    fn layer_norm_backward_matches_a_central_difference() {
        let (d, x) = (4, vec![0.3f32, -1.2, 2.0, 0.1, 1.0, 1.5, -0.5, 0.0]);
        let (gamma, beta) = (vec![1.0, 0.5, -2.0, 1.5], vec![0.1, 0.0, 0.2, -0.3]);
        // Loss = Σ w ⊙ LN(x) for fixed w.
        let w = [0.7f32, -0.2, 0.4, 1.1, -0.6, 0.3, 0.9, -1.0];
        let loss = |x: &[f32]| {
            let mut n = Norm::default();
            layer_norm(x, &gamma, &beta, d, &mut n);
            n.y.iter().zip(&w).map(|(y, w)| f64::from(y * w)).sum::<f64>()
        };
        let mut kept = Norm::default();
        layer_norm(&x, &gamma, &beta, d, &mut kept);
        let (mut dx, mut grads) = (Vec::new(), vec![0.0; 8]);
        layer_norm_backward(&w, &kept, &gamma, d, &mut dx, &mut grads);
        for i in 0..x.len() {
            let (mut up, mut down) = (x.clone(), x.clone());
            up[i] += 1e-2;
            down[i] -= 1e-2;
            let numeric = (loss(&up) - loss(&down)) / 2e-2;
            assert!((f64::from(dx[i]) - numeric).abs() < 2e-3, "dx[{i}] = {} vs {numeric}", dx[i]);
        }
        // d loss / d beta = Σ_rows w.
        assert!((grads[4] - (0.7 - 0.6)).abs() < 1e-6 && (grads[7] - (1.1 - 1.0)).abs() < 1e-6);
    }
}
