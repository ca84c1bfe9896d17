//! Training (paper V.A): per-frame cross-entropy, Adam (lr 1e-3, L2 weight decay 1e-5), batch 64,
//! seeded and repeatable. Optional early stopping on a validation split of the training folds.

use std::time::Instant;

use beckon_features::{WindowBatch, WINDOW_LEN};
use burn::module::Module;
use burn::nn::loss::{CrossEntropyLoss, CrossEntropyLossConfig};
use burn::optim::decay::WeightDecayConfig;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Int, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::gru_train::GruTrainer;
use crate::hand::HandTrainer;
use crate::rng::SplitMix64;
use crate::temporal::{DropoutMasks, TemporalInit, TemporalModel};
use crate::transformer_train::TransformerTrainer;
use crate::ModelError;
use beckon_intent::{Arch, TemporalConfig};

/// How to train.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Passes over the training windows (the paper: 100).
    pub epochs: usize,
    /// Windows per optimiser step (the paper: 64).
    pub batch_size: usize,
    /// Adam learning rate (the paper: 1e-3).
    pub learning_rate: f64,
    /// L2 weight decay added to the gradients, as PyTorch's Adam does (the paper: 1e-5).
    pub weight_decay: f64,
    /// Adam epsilon. 1e-8 is PyTorch's default (burn's own default is 1e-5).
    pub adam_epsilon: f32,
    /// Seeds initialisation, dropout and shuffling.
    pub seed: u64,
    /// With a validation set: stop after this many epochs without a lower validation loss and
    /// keep the best epoch's weights. `None` trains every epoch and keeps the last.
    pub patience: Option<usize>,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self { epochs: 100, batch_size: 64, learning_rate: 1e-3, weight_decay: 1e-5, adam_epsilon: 1e-8, seed: 42, patience: None }
    }
}

/// What one epoch did.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochStats {
    /// 1-based epoch.
    pub epoch: usize,
    /// Mean per-frame cross-entropy over the training windows.
    pub train_loss: f64,
    /// Mean per-frame cross-entropy on the validation windows, if any.
    pub valid_loss: Option<f64>,
    /// Wall time of the epoch.
    pub seconds: f64,
}

/// A trained model and how it got there.
#[derive(Debug)]
pub struct Trained {
    /// The inference copy (no autodiff, dropout off).
    pub model: TemporalModel,
    /// Every epoch run.
    pub history: Vec<EpochStats>,
    /// The epoch whose weights were kept.
    pub kept_epoch: usize,
}

/// Windows `idx` of `batch` as an input tensor `[n, 15, dims]` and targets `[n * 15]`.
pub(crate) fn tensors(batch: &WindowBatch, idx: &[usize], device: &Device) -> (Tensor<3>, Tensor<1, Int>) {
    let per = WINDOW_LEN * batch.dims;
    let mut x = Vec::with_capacity(idx.len() * per);
    let mut y = Vec::with_capacity(idx.len() * WINDOW_LEN);
    for &i in idx {
        x.extend_from_slice(&batch.inputs[i * per..(i + 1) * per]);
        y.extend(batch.frame_labels[i * WINDOW_LEN..(i + 1) * WINDOW_LEN].iter().map(|&l| i64::from(l)));
    }
    let n = idx.len();
    (
        Tensor::from_data(TensorData::new(x, [n, WINDOW_LEN, batch.dims]), device),
        Tensor::from_data(TensorData::new(y, [n * WINDOW_LEN]), device),
    )
}

fn mean_loss(model: &TemporalModel, batch: &WindowBatch, device: &Device) -> Result<f64, ModelError> {
    let loss_fn = CrossEntropyLossConfig::new().init(device);
    let all: Vec<usize> = (0..batch.len()).collect();
    let mut total = 0.0;
    for chunk in all.chunks(1024) {
        let (x, y) = tensors(batch, chunk, device);
        let logits = model.forward(x);
        let [b, t, c] = logits.dims();
        let loss: f32 = loss_fn.forward(logits.reshape([b * t, c]), y).into_scalar();
        total += f64::from(loss) * chunk.len() as f64;
    }
    Ok(total / batch.len().max(1) as f64)
}

/// Trains a fresh model of `model_cfg` on `train`, reporting each epoch to `on_epoch`.
pub fn train(
    model_cfg: &TemporalConfig,
    train: &WindowBatch,
    valid: Option<&WindowBatch>,
    cfg: &TrainConfig,
    on_epoch: &mut dyn FnMut(&EpochStats),
) -> Result<Trained, ModelError> {
    train_from(model_cfg, None, train, valid, cfg, on_epoch)
}

/// As [`train`], starting from `init`'s weights when given (fine-tuning: a model of
/// `model_cfg`, the GRU or the Transformer, whose steps are written by hand); zero epochs then
/// give `init` back unchanged.
pub fn train_from(
    model_cfg: &TemporalConfig,
    init: Option<&TemporalModel>,
    train: &WindowBatch,
    valid: Option<&WindowBatch>,
    cfg: &TrainConfig,
    on_epoch: &mut dyn FnMut(&EpochStats),
) -> Result<Trained, ModelError> {
    if train.is_empty() {
        return Err(ModelError::NoTrainingWindows);
    }
    if let Some(problem) = model_cfg.problem() {
        return Err(ModelError::Config(problem));
    }
    if (cfg.epochs == 0 && init.is_none())
        || cfg.batch_size == 0
        || !(cfg.learning_rate.is_finite() && cfg.learning_rate > 0.0)
        || !(cfg.weight_decay.is_finite() && cfg.weight_decay >= 0.0)
    {
        return Err(ModelError::Config(format!(
            "epochs {}, batch {}, learning rate {}, weight decay {}: each must be positive (weight decay at least 0)",
            cfg.epochs, cfg.batch_size, cfg.learning_rate, cfg.weight_decay
        )));
    }
    if train.dims != model_cfg.d_input {
        return Err(ModelError::Layout(format!(
            "training windows have {} values per frame, the model expects {}",
            train.dims, model_cfg.d_input
        )));
    }
    match init {
        None => train_with(model_cfg, train, valid, cfg, on_epoch, Engine::Fastest),
        Some(model) => {
            let learner = Learner::from_model(model, cfg).ok_or_else(|| {
                ModelError::Config(format!(
                    "fine-tuning starts from a GRU or a Transformer; this checkpoint is a {}",
                    model_cfg.arch.name()
                ))
            })?;
            run_epochs(learner, train, valid, cfg, on_epoch, &Device::flex())
        }
    }
}

/// [`train`] on `engine`. Only the initial weights come from burn's seeded generator, so only
/// they are drawn under [`crate::with_seed`]'s lock: shuffling and dropout have generators of
/// their own, and trainings on several threads (folds side by side) do not wait for each other.
fn train_with(
    model_cfg: &TemporalConfig,
    train: &WindowBatch,
    valid: Option<&WindowBatch>,
    cfg: &TrainConfig,
    on_epoch: &mut dyn FnMut(&EpochStats),
    engine: Engine,
) -> Result<Trained, ModelError> {
    let (learner, device) =
        crate::with_seed(cfg.seed, |device| (Learner::new(model_cfg, cfg, &device.clone().autodiff(), engine), device.clone()));
    run_epochs(learner, train, valid, cfg, on_epoch, &device)
}

/// What trains a model of `arch` (for benchmark records).
pub fn training_backend(arch: Arch) -> &'static str {
    match arch {
        Arch::Gru => "Beckon's GRU step by hand (gemm 0.19, one thread)",
        Arch::Transformer => "Beckon's Transformer step by hand (gemm 0.19, one thread)",
        Arch::Lstm => "burn 0.22.1 Flex autodiff (CPU)",
    }
}

/// Which implementation trains.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Engine {
    /// The hand-written step where there is one (GRU, Transformer), burn's autodiff elsewhere.
    Fastest,
    /// burn's autodiff for every model (kept to test the hand-written step against).
    #[cfg_attr(not(test), allow(dead_code))]
    Burn,
}

/// What an optimiser step runs on. Every model can train through burn's autodiff; the GRU and
/// the Transformer train through the hand-written steps of [`crate::gru_train`] and
/// [`crate::transformer_train`] (same equations, same Adam, same dropout masks, several times
/// faster here), which the epoch loop cannot tell apart.
#[allow(clippy::large_enum_variant)] // one per training run: boxing burn's would buy nothing
enum Learner {
    Burn {
        model: Option<TemporalModel>,
        optim: ModuleOptimizer,
        loss_fn: CrossEntropyLoss,
        dropout: DropoutMasks,
    },
    /// The GRU's or the Transformer's hand-written step.
    Hand(Box<dyn HandTrainer>),
}

impl Learner {
    fn new(model_cfg: &TemporalConfig, cfg: &TrainConfig, ad: &Device, engine: Engine) -> Self {
        let model = model_cfg.init(ad);
        let dropout = DropoutMasks::new(cfg.seed ^ 0xD0_0D0F_BEC0);
        let (epsilon, decay) = (cfg.adam_epsilon, cfg.weight_decay as f32);
        // burn draws a weight's initial values when the weight is first read. One forward (its
        // dropout from a throwaway generator, not burn's) reads them all now, in the order
        // burn's own first training step did: a seed keeps its weights, and nothing after this
        // draws from burn's generator.
        let _ = model.forward_train(Tensor::zeros([1, WINDOW_LEN, model_cfg.d_input], ad), &mut DropoutMasks::new(0));
        if engine == Engine::Fastest && model_cfg.arch != Arch::Lstm {
            let valid = model.valid();
            if let Some(gru) = GruTrainer::of(&valid, epsilon, decay) {
                return Learner::Hand(Box::new(gru));
            }
            if let Some(t) = TransformerTrainer::of(&valid, epsilon, decay, dropout.clone()) {
                return Learner::Hand(Box::new(t));
            }
        }
        let optim = AdamConfig::new()
            .with_epsilon(cfg.adam_epsilon)
            .with_weight_decay(Some(WeightDecayConfig::new(cfg.weight_decay as f32)))
            .init();
        Learner::Burn { model: Some(model), optim, loss_fn: CrossEntropyLossConfig::new().init(ad), dropout }
    }

    /// A learner that continues from `model`'s weights (no draw from burn's generator).
    fn from_model(model: &TemporalModel, cfg: &TrainConfig) -> Option<Self> {
        let dropout = DropoutMasks::new(cfg.seed ^ 0xD0_0D0F_BEC0);
        let (epsilon, decay) = (cfg.adam_epsilon, cfg.weight_decay as f32);
        if let Some(gru) = GruTrainer::of(model, epsilon, decay) {
            return Some(Learner::Hand(Box::new(gru)));
        }
        TransformerTrainer::of(model, epsilon, decay, dropout).map(|t| Learner::Hand(Box::new(t) as Box<dyn HandTrainer>))
    }

    /// One step on windows `idx`; the batch's mean per-frame loss before it.
    fn step(&mut self, train: &WindowBatch, idx: &[usize], learning_rate: f64, ad: &Device) -> f32 {
        match self {
            Learner::Hand(hand) => hand.step(train, idx, learning_rate),
            Learner::Burn { model, optim, loss_fn, dropout } => {
                let Some(m) = model.take() else { return f32::NAN };
                let (x, y) = tensors(train, idx, ad);
                let logits = m.forward_train(x, dropout);
                let [b, t, c] = logits.dims();
                let loss = loss_fn.forward(logits.reshape([b * t, c]), y);
                let value: f32 = loss.clone().into_scalar();
                let grads = GradientsParams::from_grads(loss.backward(), &m);
                *model = Some(optim.step(learning_rate, m, grads));
                value
            }
        }
    }

    /// The inference copy of the current weights.
    fn model(&self, device: &Device) -> Option<TemporalModel> {
        match self {
            Learner::Hand(hand) => Some(hand.model(device)),
            Learner::Burn { model, .. } => model.as_ref().map(|m| m.valid()),
        }
    }
}

fn run_epochs(
    mut learner: Learner,
    train: &WindowBatch,
    valid: Option<&WindowBatch>,
    cfg: &TrainConfig,
    on_epoch: &mut dyn FnMut(&EpochStats),
    device: &Device,
) -> Result<Trained, ModelError> {
    let device = device.clone();
    let ad = device.clone().autodiff();
    let mut rng = SplitMix64::new(cfg.seed ^ 0x005E_ED0F_BEC0);
    let mut order: Vec<usize> = (0..train.len()).collect();
    let lost = || ModelError::Config("the model was lost in a training step".into());

    let mut history = Vec::with_capacity(cfg.epochs);
    let mut best: Option<(f64, usize, TemporalModel)> = None;
    for epoch in 1..=cfg.epochs {
        let started = Instant::now();
        rng.shuffle(&mut order);
        let mut total = 0.0;
        for chunk in order.chunks(cfg.batch_size.max(1)) {
            total += f64::from(learner.step(train, chunk, cfg.learning_rate, &ad)) * chunk.len() as f64;
        }
        let train_loss = total / train.len() as f64;
        if !train_loss.is_finite() {
            return Err(ModelError::Diverged(epoch));
        }
        let valid_loss = match valid {
            Some(v) if !v.is_empty() => Some(mean_loss(&learner.model(&device).ok_or_else(lost)?, v, &device)?),
            _ => None,
        };
        let stats = EpochStats { epoch, train_loss, valid_loss, seconds: started.elapsed().as_secs_f64() };
        on_epoch(&stats);
        history.push(stats);

        if let (Some(patience), Some(vl)) = (cfg.patience, valid_loss) {
            let improved = best.as_ref().is_none_or(|(b, _, _)| vl < *b);
            if improved {
                best = Some((vl, epoch, learner.model(&device).ok_or_else(lost)?));
            } else if best.as_ref().is_some_and(|(_, e, _)| epoch - e >= patience) {
                break;
            }
        }
    }
    let (model, kept_epoch) = match best {
        Some((_, epoch, m)) => (m, epoch),
        None => (learner.model(&device).ok_or_else(lost)?, history.len()),
    };
    Ok(Trained { model, history, kept_epoch })
}

/// Per-frame intent probabilities `[windows * 15]` (window-major) for every window of `batch`.
pub fn predict(model: &TemporalModel, batch: &WindowBatch) -> Vec<f32> {
    let device = Device::flex();
    let all: Vec<usize> = (0..batch.len()).collect();
    let mut out = Vec::with_capacity(batch.len() * WINDOW_LEN);
    for chunk in all.chunks(1024) {
        let (x, _) = tensors(batch, chunk, &device);
        // `iter` converts whatever float type the backend holds: no empty vector can stand in
        // for a chunk's probabilities.
        out.extend(model.probabilities(x).into_data().iter::<f32>());
    }
    debug_assert_eq!(out.len(), batch.len() * WINDOW_LEN);
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    /// Whole epochs, shuffling and a validation split included: the hand-written step and burn's
    /// autodiff start from the same weights (and, for the Transformer, draw the same dropout
    /// masks) and stay together, rounding apart. Returns the hand-written run's epochs.
    fn trains_as_burn_does(model_cfg: TemporalConfig, tolerance: f64) -> Vec<EpochStats> {
        let (d, n) = (model_cfg.d_input, 150);
        let inputs: Vec<f32> = crate::with_seed(2, |dev| {
            Tensor::<1>::random([n * WINDOW_LEN * d], Distribution::Normal(0.0, 1.0), dev)
                .into_data()
                .try_to_vec::<f32>()
                .unwrap_or_default()
        });
        // Intent follows the first value, so there is something to learn.
        let frame_labels = inputs.chunks(d).map(|f| u8::from(f[0] > 0.3)).collect();
        let all = WindowBatch { inputs, frame_labels, dims: d };
        let cfg = TrainConfig { epochs: 4, batch_size: 16, learning_rate: 1e-2, seed: 3, ..TrainConfig::default() };
        let run = |engine| {
            let mut epochs = Vec::new();
            let trained = train_with(&model_cfg, &all, Some(&all), &cfg, &mut |e| epochs.push(e.clone()), engine);
            let trained = trained.unwrap_or_else(|e| panic!("{e}"));
            (epochs, predict(&trained.model, &all))
        };
        let ((fast, p_fast), (burn, p_burn)) = (run(Engine::Fastest), run(Engine::Burn));
        assert_eq!(fast.len(), 4);
        for (f, b) in fast.iter().zip(&burn) {
            assert!((f.train_loss - b.train_loss).abs() < tolerance, "epoch {}: {} vs burn's {}", f.epoch, f.train_loss, b.train_loss);
            let (fv, bv) = (f.valid_loss.unwrap_or(f64::NAN), b.valid_loss.unwrap_or(f64::NAN));
            assert!((fv - bv).abs() < tolerance, "epoch {}: validation {fv} vs burn's {bv}", f.epoch);
        }
        let worst = p_fast.iter().zip(&p_burn).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
        assert!(f64::from(worst) < 10.0 * tolerance, "probabilities differ by up to {worst}");
        fast
    }

    #[test]
    fn the_hand_written_gru_trains_as_burn_does() {
        let fast = trains_as_burn_does(TemporalConfig::new(Arch::Gru, 6, 8), 1e-4);
        assert!(fast[3].train_loss < 0.8 * fast[0].train_loss, "learns: {fast:?}");
    }

    /// With dropout (0.1, the default): both draw the same masks.
    #[test]
    fn the_hand_written_transformer_trains_as_burn_does() {
        let model_cfg = TemporalConfig::new(Arch::Transformer, 6, 16).with_d_ff(24).with_n_heads(4);
        let fast = trains_as_burn_does(model_cfg, 1e-4);
        assert!(fast[3].train_loss < 0.8 * fast[0].train_loss, "learns: {fast:?}");
    }

    #[test]
    fn splitmix_is_the_published_sequence() {
        // First outputs of SplitMix64 seeded with 1234567 (Vigna's reference implementation).
        let mut r = SplitMix64::new(1234567);
        assert_eq!(r.next_u64(), 6457827717110365317);
        assert_eq!(r.next_u64(), 3203168211198807973);
        let mut v: Vec<usize> = (0..10).collect();
        r.shuffle(&mut v);
        let mut sorted = v.clone();
        sorted.sort();
        assert_eq!(sorted, (0..10).collect::<Vec<_>>());
        assert_ne!(v, sorted);
    }
}
