//! The paper's temporal models (section V.A): GRU and LSTM (one recurrent layer + linear head) and
//! a compact Transformer (learnable positional embeddings, one encoder block, 4 heads,
//! LayerNorm + Linear head). Each maps a window `[batch, 15, D]` to intent logits for every frame,
//! `[batch, 15, 2]`.

use beckon_intent::{Arch, TemporalConfig};
use burn::module::{Module, Param};
use burn::nn::transformer::{TransformerEncoder, TransformerEncoderConfig, TransformerEncoderInput, TransformerEncoderLayer};
use burn::nn::{Gru, GruConfig, LayerNorm, LayerNormConfig, Linear, LinearConfig, Lstm, LstmConfig};
use burn::tensor::activation::{quiet_softmax, softmax};
use burn::tensor::{Device, Distribution, Tensor, TensorData};

/// Builds burn modules of a [`TemporalConfig`] (the config itself is the live crate's, which
/// reads the weights these modules write).
pub trait TemporalInit {
    /// A freshly initialised model on `device`.
    fn init(&self, device: &Device) -> TemporalModel;
}

impl TemporalInit for TemporalConfig {
    fn init(&self, device: &Device) -> TemporalModel {
        TemporalModel { backbone: init_backbone(self, device), head: LinearConfig::new(self.d_hidden, 2).init(device) }
    }
}

/// The backbone alone (initialised before the head, so a seed gives the same weights as
/// version-1 models did).
fn init_backbone(cfg: &TemporalConfig, device: &Device) -> Backbone {
    match cfg.arch {
        Arch::Gru => Backbone::Gru(GruConfig::new(cfg.d_input, cfg.d_hidden, true).init(device)),
        Arch::Lstm => Backbone::Lstm(LstmConfig::new(cfg.d_input, cfg.d_hidden, true).init(device)),
        Arch::Transformer => Backbone::Transformer(TransformerBlock {
            embed: LinearConfig::new(cfg.d_input, cfg.d_hidden).init(device),
            positions: Param::from_tensor(Tensor::random([cfg.window_len, cfg.d_hidden], Distribution::Normal(0.0, 0.02), device)),
            encoder: TransformerEncoderConfig::new(cfg.d_hidden, cfg.d_ff, cfg.n_heads, 1).with_dropout(cfg.dropout).init(device),
            norm: LayerNormConfig::new(cfg.d_hidden).init(device),
        }),
    }
}

/// A model in the layout of version-1 checkpoints, to load their weights into.
pub(crate) fn init_v1(cfg: &TemporalConfig, device: &Device) -> TemporalModelV1 {
    let head = |d| LinearConfig::new(cfg.d_hidden, 2).init(d);
    match init_backbone(cfg, device) {
        Backbone::Gru(g) => TemporalModelV1 { gru: Some(g), lstm: None, transformer: None, head: head(device) },
        Backbone::Lstm(l) => TemporalModelV1 { gru: None, lstm: Some(l), transformer: None, head: head(device) },
        Backbone::Transformer(t) => TemporalModelV1 { gru: None, lstm: None, transformer: Some(t), head: head(device) },
    }
}
/// The Transformer backbone: embed, add positions, one encoder block, LayerNorm.
#[derive(Module, Debug)]
pub struct TransformerBlock {
    /// Frame vector -> model width.
    pub embed: Linear,
    /// Learnable positional embeddings `[window_len, d_model]`.
    pub positions: Param<Tensor<2>>,
    /// One encoder block.
    pub encoder: TransformerEncoder,
    /// Output normalisation before the head.
    pub norm: LayerNorm,
}

impl TransformerBlock {
    /// `[batch, seq, d_input]` -> `[batch, seq, d_model]`, attending over the whole window.
    pub fn seq(&self, x: Tensor<3>) -> Tensor<3> {
        let [_, seq, _] = x.dims();
        #[allow(clippy::single_range_in_vec_init)] // burn slices take one range per dimension
        let positions = self.positions.val().slice([0..seq]).unsqueeze_dim::<3>(0);
        let h = self.embed.forward(x) + positions;
        self.norm.forward(self.encoder.forward(TransformerEncoderInput::new(h)))
    }

    /// [`TransformerBlock::seq`] for training: the same layers with dropout from `drop`.
    pub(crate) fn seq_train(&self, x: Tensor<3>, drop: &mut DropoutMasks) -> Tensor<3> {
        let [_, seq, _] = x.dims();
        #[allow(clippy::single_range_in_vec_init)] // burn slices take one range per dimension
        let positions = self.positions.val().slice([0..seq]).unsqueeze_dim::<3>(0);
        let h = self.embed.forward(x) + positions;
        let h = self.encoder.layers.iter().fold(h, |h, layer| encoder_layer_train(layer, h, drop));
        self.norm.forward(h)
    }
}

/// Dropout for training, drawn from a seeded SplitMix64: 16 bits a value. burn's `Dropout` draws
/// each mask value as an `f32` sample of its ChaCha generator, which took ~12 % of a Transformer
/// epoch here; the mask is the same kind (keep with probability 1 - p, scaled by 1 / (1 - p)).
#[derive(Debug, Clone)]
pub(crate) struct DropoutMasks {
    rng: beckon_core::rng::SplitMix64,
}

impl DropoutMasks {
    pub(crate) fn new(seed: u64) -> Self {
        Self { rng: beckon_core::rng::SplitMix64::new(seed) }
    }

    /// A mask of `n` values, each `1 / (1 - prob)` with probability `1 - prob`, else 0, into
    /// `mask`; `false` (and nothing drawn) when `prob` is 0. The hand-written Transformer step
    /// draws its masks here too, in the same order, so the two trainings see the same masks.
    #[inline(always)]
    pub(crate) fn fill(&mut self, n: usize, prob: f64, mask: &mut Vec<f32>) -> bool {
        mask.clear();
        if prob <= 0.0 {
            return false;
        }
        let keep = 1.0 - prob;
        let (threshold, scale) = ((keep * 65536.0).round() as u64, (1.0 / keep) as f32);
        mask.reserve(n + 3);
        while mask.len() < n {
            let mut bits = self.rng.next_u64();
            for _ in 0..4 {
                mask.push(if bits & 0xFFFF < threshold { scale } else { 0.0 });
                bits >>= 16;
            }
        }
        mask.truncate(n);
        true
    }

    /// `x` with each value kept with probability `1 - prob` and scaled by `1 / (1 - prob)`.
    fn apply<const D: usize>(&mut self, x: Tensor<D>, prob: f64) -> Tensor<D> {
        let dims = x.dims();
        let mut mask = Vec::new();
        if !self.fill(dims.iter().product::<usize>(), prob, &mut mask) {
            return x;
        }
        let mask = Tensor::from_data(TensorData::new(mask, dims), &x.device());
        x * mask
    }
}

/// burn's encoder layer (post- or pre-norm as configured), step for step, with its dropouts
/// drawn by `drop`.
fn encoder_layer_train(layer: &TransformerEncoderLayer, x: Tensor<3>, drop: &mut DropoutMasks) -> Tensor<3> {
    let residual = if layer.norm_first { layer.norm_2.forward(x.clone()) } else { x.clone() };
    let mha = &layer.mha;
    let [b, s, d] = residual.dims();
    let heads = |l: &Linear| l.forward(residual.clone()).reshape([b, s, mha.n_heads, mha.d_k]).swap_dims(1, 2);
    let (q, k, v) = (heads(&mha.query), heads(&mha.key), heads(&mha.value));
    let scores = q.matmul(k.transpose()).div_scalar((mha.d_k as f32).sqrt());
    let weights = if mha.quiet_softmax { quiet_softmax(scores, 3) } else { softmax(scores, 3) };
    let context = drop.apply(weights, mha.dropout.prob).matmul(v).swap_dims(1, 2).reshape([b, s, d]);
    let mut x = x + drop.apply(mha.output.forward(context), layer.dropout.prob);
    let residual = if layer.norm_first {
        layer.norm_1.forward(x.clone())
    } else {
        x = layer.norm_1.forward(x);
        x.clone()
    };
    let ff = &layer.pwff;
    let inner = drop.apply(ff.activation.forward(ff.linear_inner.forward(residual)), ff.dropout.prob);
    let x = x + drop.apply(ff.linear_outer.forward(inner), layer.dropout.prob);
    if layer.norm_first {
        x
    } else {
        layer.norm_2.forward(x)
    }
}

/// One of the paper's three backbones. Recurrent ones also step frame by frame (see
/// [`crate::Streamer`]); all of them map a window at once with [`Backbone::seq`].
#[derive(Module, Debug)]
#[allow(clippy::large_enum_variant)] // one backbone per model, made once: boxing would buy nothing
pub enum Backbone {
    /// One GRU layer.
    Gru(Gru),
    /// One LSTM layer.
    Lstm(Lstm),
    /// Embedding, positions, one encoder block, LayerNorm.
    Transformer(TransformerBlock),
}

impl Backbone {
    /// Hidden states for every frame: `[batch, seq, d_input]` -> `[batch, seq, d_hidden]`.
    pub fn seq(&self, x: Tensor<3>) -> Tensor<3> {
        match self {
            Backbone::Gru(gru) => gru.forward(x, None),
            Backbone::Lstm(lstm) => lstm.forward(x, None).0,
            Backbone::Transformer(t) => t.seq(x),
        }
    }
}

/// A per-frame intent classifier over windows: a backbone and a linear head.
#[derive(Module, Debug)]
pub struct TemporalModel {
    /// The backbone.
    pub backbone: Backbone,
    /// Hidden -> 2 logits (no intent, intent).
    pub head: Linear,
}

impl TemporalModel {
    /// Intent logits for every frame.
    ///
    /// - `x`: `[batch, seq, d_input]` standardised frame vectors.
    /// - returns `[batch, seq, 2]`.
    pub fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        self.head.forward(self.backbone.seq(x))
    }

    /// [`TemporalModel::forward`] for training, dropout drawn from `drop`.
    pub(crate) fn forward_train(&self, x: Tensor<3>, drop: &mut DropoutMasks) -> Tensor<3> {
        match &self.backbone {
            Backbone::Transformer(t) => self.head.forward(t.seq_train(x, drop)),
            _ => self.forward(x),
        }
    }

    /// Intent probability for every frame, `[batch, seq]`.
    pub fn probabilities(&self, x: Tensor<3>) -> Tensor<2> {
        let logits = self.forward(x);
        let [b, t, _] = logits.dims();
        softmax(logits, 2).slice([0..b, 0..t, 1..2]).reshape([b, t])
    }
}

/// The layout of version-1 checkpoints: three optional backbones, exactly one present. Kept only
/// to read those files; [`TemporalModelV1::into_current`] moves the weights over.
#[derive(Module, Debug)]
pub(crate) struct TemporalModelV1 {
    gru: Option<Gru>,
    lstm: Option<Lstm>,
    transformer: Option<TransformerBlock>,
    head: Linear,
}

impl TemporalModelV1 {
    /// The same model in the current layout; `None` unless exactly one backbone is present.
    pub(crate) fn into_current(self) -> Option<TemporalModel> {
        let backbone = match (self.gru, self.lstm, self.transformer) {
            (Some(g), None, None) => Backbone::Gru(g),
            (None, Some(l), None) => Backbone::Lstm(l),
            (None, None, Some(t)) => Backbone::Transformer(t),
            _ => return None,
        };
        Some(TemporalModel { backbone, head: self.head })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use beckon_features::FeatureSet;

    /// Parameter counts worked out by hand from each layer's definition.
    #[test]
    fn parameter_counts() {
        // Under the lock: initialising draws from burn's generator (see `with_seed`).
        crate::with_seed(0, parameter_counts_on);
    }

    fn parameter_counts_on(dev: &Device) {
        // GRU: 3 gates x (input D->H with bias + hidden H->H with bias) + head H->2.
        let gru = |d: usize, h: usize| 3 * (d * h + h + h * h + h) + (h * 2 + 2);
        assert_eq!(TemporalConfig::new(Arch::Gru, 58, 96).init(dev).num_params(), gru(58, 96));
        // LSTM: 4 gates.
        let lstm = |d: usize, h: usize| 4 * (d * h + h + h * h + h) + (h * 2 + 2);
        assert_eq!(TemporalConfig::new(Arch::Lstm, 7, 16).init(dev).num_params(), lstm(7, 16));
        // Transformer: embed D->M, positions 15 x M, attention 4 x (M->M + bias), FF M->F->M,
        // two LayerNorms in the block + one after it (gamma and beta each), head M->2.
        let (d, m, f) = (58, 256, 256);
        let want = (d * m + m) + 15 * m + 4 * (m * m + m) + (m * f + f + f * m + m) + 3 * 2 * m + (m * 2 + 2);
        assert_eq!(TemporalConfig::new(Arch::Transformer, d, m).init(dev).num_params(), want);
    }

    /// The training forward is burn's encoder step for step: without dropout, its outputs.
    #[test]
    fn the_training_forward_is_burns_encoder_without_dropout() {
        crate::with_seed(3, |dev| {
            let model = TemporalConfig::new(Arch::Transformer, 5, 8).with_n_heads(2).with_d_ff(12).with_dropout(0.0).init(dev);
            let x = Tensor::<3>::random([3, 15, 5], Distribution::Normal(0.0, 1.0), dev);
            let want: Vec<f32> = model.forward(x.clone()).into_data().iter::<f32>().collect();
            let got: Vec<f32> = model.forward_train(x, &mut DropoutMasks::new(1)).into_data().iter::<f32>().collect();
            assert_eq!((got.len(), want.len()), (3 * 15 * 2, 3 * 15 * 2));
            for (g, w) in got.iter().zip(&want) {
                assert!((g - w).abs() < 1e-6, "{g} vs burn's {w}");
            }
        });
    }

    #[test]
    fn dropout_masks_keep_the_right_share_scaled_and_repeat_under_a_seed() {
        let dev = Device::flex();
        let ones = || Tensor::<2>::ones([200, 500], &dev);
        let values = |t: Tensor<2>| t.into_data().iter::<f32>().collect::<Vec<f32>>();
        let a = values(DropoutMasks::new(9).apply(ones(), 0.1));
        let dropped = a.iter().filter(|&&v| v == 0.0).count() as f64 / a.len() as f64;
        assert!((dropped - 0.1).abs() < 0.005, "dropped {dropped}");
        assert!(a.iter().all(|&v| v == 0.0 || (v - 1.0 / 0.9).abs() < 1e-6));
        assert_eq!(a, values(DropoutMasks::new(9).apply(ones(), 0.1)));
        assert_ne!(a, values(DropoutMasks::new(10).apply(ones(), 0.1)));
        assert_eq!(values(DropoutMasks::new(9).apply(ones(), 0.0)), vec![1.0; 100_000]);
    }

    #[test]
    fn every_arch_gives_a_probability_per_frame() {
        for arch in [Arch::Gru, Arch::Lstm, Arch::Transformer] {
            // burn draws a weight when it is first read: the forward runs under the lock too,
            // or its draws would land in another test's seeded sequence.
            let p = crate::with_seed(7, |dev| {
                let model = TemporalConfig::paper(arch, FeatureSet::Multimodal).init(dev);
                model.probabilities(Tensor::<3>::random([3, 15, 58], Distribution::Normal(0.0, 1.0), dev))
            });
            assert_eq!(p.dims(), [3, 15]);
            let v: Vec<f32> = p.into_data().try_to_vec::<f32>().unwrap();
            assert!(v.iter().all(|p| (0.0..=1.0).contains(p)), "{arch:?}");
        }
    }
}
