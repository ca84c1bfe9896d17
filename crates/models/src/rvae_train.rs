//! Training MINT-RVAE (paper IV.B), saving it, and rebalancing a training set with its samples.

use std::path::Path;
use std::time::Instant;

use beckon_features::{FeatureSet, Standardiser, WindowBatch, FRAME_DIMS, MULTIMODAL_DIMS, POSE_DIMS, WINDOW_LEN, WINDOW_POSITIVE_MIN};
use burn::module::Module;
use burn::optim::decay::WeightDecayConfig;
use burn::optim::{AdamConfig, GradientsParams};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::checkpoint::{weights_record, write_container, FIRST_VERSION};
use crate::rng::SplitMix64;
use crate::rvae::{teacher_masks, Rvae, RvaeConfig, RvaeLossConfig, StepDraw, WindowCriticConfig, RVAE_FRAME, RVAE_WINDOW};
use crate::ModelError;
use beckon_intent::checkpoint::read_container;

/// How to train the RVAE.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RvaeTrainConfig {
    /// Passes over the windows (the paper: 700).
    pub epochs: usize,
    /// Windows per step (64).
    pub batch_size: usize,
    /// Adam learning rate (1e-3).
    pub learning_rate: f64,
    /// L2 weight decay (1e-5).
    pub weight_decay: f64,
    /// Seeds initialisation, sampling noise, dropout, shuffling and teacher forcing.
    pub seed: u64,
    /// Loss weights and schedules.
    pub loss: RvaeLossConfig,
    /// Beyond the paper: the decoder also trained against a window critic (issue 54); `None`:
    /// the paper's objective alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adversarial: Option<AdversarialConfig>,
}

/// Adversarial training of MINT-RVAE's decoder: a [`WindowCritic`] learns to tell the training
/// windows from windows drawn from the prior ([`Rvae::draw`]), one Adam step per batch, and the
/// RVAE's objective gains `weight` times the critic's non-saturating loss on the drawn windows.
/// The weight rises linearly from 0 over `warmup_epochs`, so the decoder first learns to
/// reconstruct and the critic first learns to judge (the usual remedy for a critic that wins at
/// once and a generator that collapses).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AdversarialConfig {
    /// Weight of the adversarial term at full strength.
    pub weight: f64,
    /// Epochs of its linear warm-up.
    pub warmup_epochs: f64,
    /// The critic's GRU width.
    pub critic_hidden: usize,
    /// The critic's Adam learning rate.
    pub critic_lr: f64,
}

impl AdversarialConfig {
    /// `weight`, warmed up over the first quarter of `epochs`, a GRU-32 critic at lr 1e-3.
    pub fn new(weight: f64, epochs: usize) -> Self {
        Self { weight, warmup_epochs: (epochs as f64 / 4.0).max(1.0), critic_hidden: 32, critic_lr: 1e-3 }
    }

    /// The adversarial term's weight at 1-based `epoch`.
    pub fn weight_at(&self, epoch: usize) -> f64 {
        self.weight * (epoch as f64 / self.warmup_epochs.max(1.0)).min(1.0)
    }
}

impl RvaeTrainConfig {
    /// The paper's preset: 700 epochs, KL warm-up over 5000 epochs (so eta only reaches
    /// 0.8 * 700 / 5000 = 0.112).
    pub fn paper(seed: u64) -> Self {
        let loss = RvaeLossConfig { step_warmup_epochs: 700.0 / 4.0, ..RvaeLossConfig::default() };
        Self { epochs: 700, batch_size: 64, learning_rate: 1e-3, weight_decay: 1e-5, seed, loss, adversarial: None }
    }

    /// Fewer epochs with the paper's schedules scaled to them: the KL warm-up keeps the same
    /// share of training (E_warm = 5000 * epochs / 700) and teacher forcing still anneals 1 -> 0,
    /// so the run follows the paper's curve, only coarser.
    pub fn scaled(epochs: usize, seed: u64) -> Self {
        let mut c = Self::paper(seed);
        c.epochs = epochs.max(1);
        c.loss.warmup_epochs = 5000.0 * c.epochs as f64 / 700.0;
        c.loss.step_warmup_epochs = (c.epochs as f64 / 4.0).max(1.0);
        c
    }

    /// Teacher-forcing probability at 1-based `epoch`: 1 at the first, 0 at the last.
    pub fn teacher_forcing(&self, epoch: usize) -> f64 {
        if self.epochs <= 1 {
            1.0
        } else {
            1.0 - (epoch.saturating_sub(1)) as f64 / (self.epochs - 1) as f64
        }
    }
}

/// One RVAE epoch's mean losses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RvaeEpoch {
    /// 1-based epoch.
    pub epoch: usize,
    /// Weighted total.
    pub total: f64,
    /// Pose term.
    pub pose: f64,
    /// Emotion term.
    pub emotion: f64,
    /// Intent term.
    pub intent: f64,
    /// Free-bits KL.
    pub kl: f64,
    /// Face-present BCE (0 without the face head).
    #[serde(default)]
    pub face: f64,
    /// Free-bits KL of the step latents (0 without them).
    #[serde(default)]
    pub step_kl: f64,
    /// The critic's loss on the drawn windows as the decoder sees it (0 without adversarial
    /// training): what the adversarial term adds, before its weight.
    #[serde(default)]
    pub adversarial: f64,
    /// The critic's own loss (real and drawn windows).
    #[serde(default)]
    pub critic: f64,
    /// The share of real and drawn windows the critic told right, over the epoch's batches.
    #[serde(default)]
    pub critic_accuracy: f64,
    /// Teacher-forcing probability used.
    pub teacher_forcing: f64,
    /// Wall time.
    pub seconds: f64,
}

/// RVAE windows: multimodal (58) standardised frames plus the frame label, `[n * 15 * 59]`.
pub fn rvae_windows(batch: &WindowBatch) -> Result<Vec<f32>, ModelError> {
    if batch.dims != MULTIMODAL_DIMS {
        return Err(ModelError::Layout(format!("the RVAE reads the {MULTIMODAL_DIMS} multimodal frame values, got {}", batch.dims)));
    }
    let mut out = Vec::with_capacity(batch.len() * RVAE_WINDOW);
    for (f, frame) in batch.inputs.chunks_exact(MULTIMODAL_DIMS).enumerate() {
        out.extend_from_slice(frame);
        out.push(f32::from(batch.frame_labels[f]));
    }
    Ok(out)
}

/// Trains an RVAE on `windows` (`[n * 15 * 59]`), reporting every epoch.
pub fn train_rvae(
    cfg: &RvaeConfig,
    windows: &[f32],
    tc: &RvaeTrainConfig,
    on_epoch: &mut dyn FnMut(&RvaeEpoch),
) -> Result<(Rvae, Vec<RvaeEpoch>), ModelError> {
    let per = RVAE_WINDOW;
    let n = windows.len() / per;
    if n == 0 {
        return Err(ModelError::NoTrainingWindows);
    }
    crate::with_seed(tc.seed, |device| {
        let ad = device.clone().autodiff();
        let mut model = cfg.init(&ad);
        let mut optim = AdamConfig::new().with_epsilon(1e-8).with_weight_decay(Some(WeightDecayConfig::new(tc.weight_decay as f32))).init();
        let mut critic = tc.adversarial.as_ref().map(|a| WindowCriticConfig::new().with_d_hidden(a.critic_hidden).init(&ad));
        let mut critic_optim = AdamConfig::new().init();
        let mut rng = SplitMix64::new(tc.seed ^ 0x000A_E50F_7EAC);
        let mut order: Vec<usize> = (0..n).collect();
        let mut history = Vec::with_capacity(tc.epochs);
        for epoch in 1..=tc.epochs {
            let started = Instant::now();
            rng.shuffle(&mut order);
            let tf = tc.teacher_forcing(epoch);
            let mut sums = [0f64; 10];
            for chunk in order.chunks(tc.batch_size.max(2)) {
                // BatchNorm needs more than one row per batch.
                if chunk.len() < 2 {
                    continue;
                }
                let mut x = Vec::with_capacity(chunk.len() * per);
                for &i in chunk {
                    x.extend_from_slice(&windows[i * per..(i + 1) * per]);
                }
                let x = Tensor::<3>::from_data(TensorData::new(x, [chunk.len(), WINDOW_LEN, RVAE_FRAME]), &ad);
                let masks = teacher_masks(&mut rng, chunk.len(), WINDOW_LEN, tf);
                let loss = model.loss(x.clone(), &masks, &tc.loss, epoch);
                let w = chunk.len() as f64;
                for (s, t) in
                    sums.iter_mut().zip([&loss.total, &loss.pose, &loss.emotion, &loss.intent, &loss.kl, &loss.face, &loss.step_kl])
                {
                    let v: f32 = t.clone().into_scalar();
                    *s += f64::from(v) * w;
                }
                let mut total = loss.total;
                let mut drawn = None;
                if let (Some(a), Some(c)) = (&tc.adversarial, &critic) {
                    let fake = model.draw(chunk.len(), WINDOW_LEN, &ad);
                    let fooled = c.fooled(fake.clone());
                    let v: f32 = fooled.clone().into_scalar();
                    sums[7] += f64::from(v) * w;
                    total = total + fooled * a.weight_at(epoch);
                    drawn = Some(fake.detach());
                }
                let grads = GradientsParams::from_grads(total.backward(), &model);
                model = optim.step(tc.learning_rate, model, grads);
                // The critic's step, on the same batch and the windows drawn before the
                // decoder's step.
                if let (Some(a), Some(c), Some(fake)) = (&tc.adversarial, critic.take(), drawn) {
                    let (critic_loss, accuracy) = c.loss(x, fake);
                    let v: f32 = critic_loss.clone().into_scalar();
                    sums[8] += f64::from(v) * w;
                    sums[9] += accuracy * w;
                    let grads = GradientsParams::from_grads(critic_loss.backward(), &c);
                    critic = Some(critic_optim.step(a.critic_lr, c, grads));
                }
            }
            let nf = n as f64;
            if !sums[0].is_finite() {
                return Err(ModelError::Diverged(epoch));
            }
            let e = RvaeEpoch {
                epoch,
                total: sums[0] / nf,
                pose: sums[1] / nf,
                emotion: sums[2] / nf,
                intent: sums[3] / nf,
                kl: sums[4] / nf,
                face: sums[5] / nf,
                step_kl: sums[6] / nf,
                adversarial: sums[7] / nf,
                critic: sums[8] / nf,
                critic_accuracy: sums[9] / nf,
                teacher_forcing: tf,
                seconds: started.elapsed().as_secs_f64(),
            };
            on_epoch(&e);
            history.push(e);
        }
        Ok((model.valid(), history))
    })
}

/// `n` synthetic windows `[n * 15 * 59]` from the prior, seeded.
pub fn sample_windows(model: &Rvae, n: usize, seed: u64) -> Vec<f32> {
    crate::with_seed(seed, |device| {
        let mut out = Vec::with_capacity(n * RVAE_WINDOW);
        let mut left = n;
        while left > 0 {
            let k = left.min(512);
            out.extend(model.sample(k, WINDOW_LEN, device));
            left -= k;
        }
        out
    })
}

/// Calls `f` on `windows` (`[n * 15 * 59]`) in batches of at most 512, each as its values and
/// as a tensor `[k, 15, 59]`, inside a fixed seed.
fn in_window_batches(windows: &[f32], mut f: impl FnMut(&[f32], Tensor<3>)) {
    let per = RVAE_WINDOW;
    crate::with_seed(0, |device| {
        for chunk in windows.chunks(512 * per).filter(|c| c.len() >= per) {
            let chunk = &chunk[..chunk.len() / per * per];
            f(chunk, Tensor::<3>::from_data(TensorData::new(chunk.to_vec(), [chunk.len() / per, WINDOW_LEN, RVAE_FRAME]), device));
        }
    });
}

/// Posterior means `[n * d_latent]` of `windows` (`[n * 15 * 59]`).
pub fn posterior_means(model: &Rvae, windows: &[f32]) -> Vec<f32> {
    let mut out = Vec::with_capacity(windows.len() / (RVAE_WINDOW) * model.d_latent());
    in_window_batches(windows, |_, x| out.extend(model.encode(x).0.into_data().try_to_vec::<f32>().unwrap_or_default()));
    out
}

/// Decodes the given latents `[n * d_latent]` into `[n * 15 * 59]` windows.
pub fn decode_latents(model: &Rvae, latents: &[f32]) -> Vec<f32> {
    let l = model.d_latent();
    let n = latents.len() / l.max(1);
    crate::with_seed(0, |device| {
        let mut out = Vec::with_capacity(n * RVAE_WINDOW);
        for start in (0..n).step_by(512) {
            let k = (n - start).min(512);
            let h = Tensor::<2>::from_data(TensorData::new(latents[start * l..(start + k) * l].to_vec(), [k, l]), device);
            out.extend(model.generate(h, WINDOW_LEN));
        }
        out
    })
}

/// Reconstructions `[n * 15 * 59]` of `windows` (see [`Rvae::reconstruct`]): for the paper's
/// decoder, [`decode_latents`] of [`posterior_means`]; with step latents, their posteriors too.
pub fn reconstructions(model: &Rvae, windows: &[f32]) -> Vec<f32> {
    let mut out = Vec::with_capacity(windows.len());
    in_window_batches(windows, |_, x| out.extend(model.reconstruct(x)));
    out
}

/// A full-covariance Gaussian over latents, fitted to training windows' posterior means: the
/// aggregate posterior the decoder actually learned, where N(0, I) may put mass the decoder
/// never saw (ex-post density estimation, Ghosh et al. 2020).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LatentGaussian {
    /// Mean `[d]`.
    pub mean: Vec<f32>,
    /// Lower Cholesky factor of the covariance, row-major `[d * d]`.
    pub cholesky: Vec<f32>,
}

impl LatentGaussian {
    /// Fits mean and covariance (plus 1e-4 on the diagonal, so it factors) to `[n * d]` points.
    pub fn fit(points: &[f32], d: usize) -> Option<Self> {
        let n = points.len() / d.max(1);
        if n < 2 || d == 0 {
            return None;
        }
        let mut mean = vec![0f64; d];
        for p in points.chunks_exact(d) {
            mean.iter_mut().zip(p).for_each(|(m, &v)| *m += f64::from(v) / n as f64);
        }
        let mut cov = vec![0f64; d * d];
        for p in points.chunks_exact(d) {
            for i in 0..d {
                let a = f64::from(p[i]) - mean[i];
                for j in 0..=i {
                    cov[i * d + j] += a * (f64::from(p[j]) - mean[j]) / (n - 1) as f64;
                }
            }
        }
        // Cholesky of the lower triangle, in place.
        let mut l = vec![0f64; d * d];
        for i in 0..d {
            for j in 0..=i {
                let mut s = cov[i * d + j] + if i == j { 1e-4 } else { 0.0 };
                for k in 0..j {
                    s -= l[i * d + k] * l[j * d + k];
                }
                if i == j {
                    if s <= 0.0 {
                        return None;
                    }
                    l[i * d + i] = s.sqrt();
                } else {
                    l[i * d + j] = s / l[j * d + j];
                }
            }
        }
        Some(Self { mean: mean.iter().map(|&v| v as f32).collect(), cholesky: l.iter().map(|&v| v as f32).collect() })
    }

    /// `n` draws `[n * d]`, seeded.
    pub fn sample(&self, n: usize, seed: u64) -> Vec<f32> {
        let d = self.mean.len();
        let mut rng = SplitMix64::new(seed ^ 0x001A_7E47);
        let mut out = Vec::with_capacity(n * d);
        let mut z = vec![0f64; d];
        for _ in 0..n {
            z.iter_mut().for_each(|v| *v = rng.normal());
            for i in 0..d {
                let s: f64 = (0..=i).map(|k| f64::from(self.cholesky[i * d + k]) * z[k]).sum();
                out.push(self.mean[i] + s as f32);
            }
        }
        out
    }
}

/// The decoder's one-step-ahead residual spread per pose value (`[51]`, standardised units):
/// the sd of (truth - prediction) when `windows` are encoded to their means and decoded with
/// teacher forcing. It is the observation noise of p(x_t | x_<t, h) that [`Rvae::sample`]'s
/// means leave out; fit it on the windows the RVAE was trained on.
pub fn residual_sd(model: &Rvae, windows: &[f32]) -> Vec<f32> {
    let (mut sum, mut sq, mut count) = (vec![0f64; POSE_DIMS], vec![0f64; POSE_DIMS], 0usize);
    in_window_batches(windows, |chunk, x| {
        let (mu, _) = model.encode(x.clone());
        let teacher = vec![vec![true; WINDOW_LEN]; chunk.len() / (RVAE_WINDOW)];
        // Step latents from their prior: a one-step prediction must not see the frame it predicts.
        let d = model.decode(mu, WINDOW_LEN, Some((&x, &teacher)), StepDraw::Prior);
        let pred: Vec<f32> = d.pose.into_data().try_to_vec::<f32>().unwrap_or_default();
        for (f, truth) in chunk.chunks_exact(RVAE_FRAME).enumerate() {
            for j in 0..POSE_DIMS {
                let r = f64::from(truth[j] - pred.get(f * POSE_DIMS + j).copied().unwrap_or(truth[j]));
                sum[j] += r;
                sq[j] += r * r;
            }
            count += 1;
        }
    });
    let c = count.max(1) as f64;
    sum.iter().zip(&sq).map(|(s, q)| ((q / c - (s / c).powi(2)).max(0.0)).sqrt() as f32).collect()
}

/// Adds N(0, sd_j^2) to every frame's pose value j of `windows` (`[n * 15 * 59]`), seeded;
/// confidences stay in [0, 1]. Sampling from the likelihood instead of returning its mean.
pub fn add_observation_noise(windows: &mut [f32], sd: &[f32], seed: u64) {
    let mut rng = SplitMix64::new(seed ^ 0x006E_015E);
    for frame in windows.chunks_exact_mut(RVAE_FRAME) {
        for (j, v) in frame.iter_mut().take(POSE_DIMS).enumerate() {
            let noisy = *v + sd.get(j).copied().unwrap_or(0.0) * rng.normal() as f32;
            *v = if j % 3 == 2 { noisy.clamp(0.0, 1.0) } else { noisy };
        }
    }
}

/// What rebalancing added.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Rebalance {
    /// Intent share of training frames before.
    pub share_before: f64,
    /// After.
    pub share_after: f64,
    /// Synthetic windows added.
    pub added_windows: usize,
    /// Windows drawn from the prior (the positive ones were kept).
    pub drawn_windows: usize,
}

/// Appends synthetic positive windows (>= 7 of 15 frames labelled intent) to `train` until the
/// intent share of its frames reaches `target_share`, drawing at most `max_draws` windows.
/// `train` holds the features of `set`; synthetic windows are in the same standardised space.
/// With `sampler`, each drawn window is the decoder's means drawn through that observation model
/// (keypoints lost, real jitter, faces missed; [`crate::rvae_sampler`]) before it is kept.
pub fn rebalance(
    train: &WindowBatch,
    set: FeatureSet,
    model: &Rvae,
    sampler: Option<&crate::rvae_sampler::ObservationSampler>,
    target_share: f64,
    seed: u64,
    max_draws: usize,
) -> (WindowBatch, Rebalance) {
    let frames = train.frame_labels.len() as f64;
    let mut positives = train.frame_labels.iter().filter(|&&l| l == 1).count() as f64;
    let share_before = if frames > 0.0 { positives / frames } else { 0.0 };
    let mut out = train.clone();
    let mut total = frames;
    let (mut drawn, mut added) = (0usize, 0usize);
    let mut round = 0u64;
    while positives / total.max(1.0) < target_share && drawn < max_draws {
        let k = 256.min(max_draws - drawn);
        let mut synth = sample_windows(model, k, seed.wrapping_add(round));
        if let Some(o) = sampler {
            o.apply(&mut synth, seed.wrapping_add(round));
        }
        round += 1;
        drawn += k;
        for w in synth.chunks_exact(RVAE_WINDOW) {
            let labels: Vec<u8> = w.chunks_exact(RVAE_FRAME).map(|f| u8::from(f[RVAE_FRAME - 1] > 0.5)).collect();
            let pos = labels.iter().filter(|&&l| l == 1).count();
            if pos < WINDOW_POSITIVE_MIN {
                continue;
            }
            for f in w.chunks_exact(RVAE_FRAME) {
                out.inputs.extend(set.parts().iter().flat_map(|r| f[r.clone()].iter().copied()));
            }
            out.frame_labels.extend_from_slice(&labels);
            positives += pos as f64;
            total += WINDOW_LEN as f64;
            added += 1;
            if positives / total >= target_share {
                break;
            }
        }
    }
    (out, Rebalance { share_before, share_after: positives / total.max(1.0), added_windows: added, drawn_windows: drawn })
}

const RVAE_MAGIC: &[u8] = b"BECKON-RVAE\n";

/// Everything of a saved RVAE but its weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RvaeHeader {
    /// Network sizes.
    #[serde(deserialize_with = "rvae_config_with_defaults")]
    pub model: RvaeConfig,
    /// The standardiser of the windows it was fitted on (outputs live in that space).
    pub standardiser: Standardiser,
    /// Must equal the temporal checkpoints' layout.
    pub feature_layout: String,
    /// Training facts.
    pub training: serde_json::Value,
}

impl RvaeHeader {
    /// The sessions its training held out (`training.held_out_sessions`; none in files written
    /// without a hold-out, or before it existed).
    pub fn held_out_sessions(&self) -> Vec<String> {
        self.training["held_out_sessions"]
            .as_array()
            .map(|a| a.iter().filter_map(|v| v.as_str().map(str::to_owned)).collect())
            .unwrap_or_default()
    }
}

/// An RVAE configuration as saved, with fields added since filled by their defaults (files
/// written before the face head have no `face_head`: they have none; nor step latents).
fn rvae_config_with_defaults<'de, D: serde::Deserializer<'de>>(d: D) -> Result<RvaeConfig, D::Error> {
    let mut v = serde_json::Value::deserialize(d)?;
    if let Some(m) = v.as_object_mut() {
        m.entry("face_head").or_insert(serde_json::Value::Bool(false));
        m.entry("d_step_latent").or_insert(serde_json::Value::from(0));
    }
    serde_json::from_value(v).map_err(serde::de::Error::custom)
}

/// Saves an RVAE, atomically.
pub fn save_rvae(path: &Path, header: &RvaeHeader, model: &Rvae) -> Result<(), ModelError> {
    write_container(path, RVAE_MAGIC, FIRST_VERSION, header, model.clone())
}

/// Loads an RVAE.
pub fn load_rvae(path: &Path) -> Result<(RvaeHeader, Rvae), ModelError> {
    let (_, header, weights): (_, RvaeHeader, _) = read_container(path, RVAE_MAGIC, FIRST_VERSION..=FIRST_VERSION, "Beckon RVAE")?;
    if header.feature_layout != crate::checkpoint::FEATURE_LAYOUT_V1 {
        return Err(ModelError::Checkpoint(
            path.display().to_string(),
            format!("feature layout `{}` differs from this build's", header.feature_layout),
        ));
    }
    let record = weights_record(path, weights)?;
    let model = header
        .model
        .init(&Device::flex())
        .try_load_record(record)
        .map_err(|e| ModelError::Checkpoint(path.display().to_string(), format!("weights: {e:?}")))?;
    Ok((header, model.valid()))
}

/// One frame of `rvae sample`'s output.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SampledFrame {
    /// The 51 pose values as generated, in the standardised space.
    pub pose_standardised: Vec<f32>,
    /// The same with the standardiser undone: u, v in the person box (eq. 1), confidences.
    pub pose_in_box: Vec<f32>,
    /// The 7 emotion probabilities.
    pub emotion: Vec<f32>,
    /// The intent label, 0 or 1.
    pub label: u8,
}

/// One window of `rvae sample`'s output (a JSON line).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SampledWindow {
    /// Its index.
    pub window: usize,
    /// Its 15 frames.
    pub frames: Vec<SampledFrame>,
}

/// Sampled windows `[n * 15 * 59]` as records, pose also in box coordinates.
pub fn sampled_records(standardiser: &Standardiser, windows: &[f32]) -> Vec<SampledWindow> {
    windows
        .chunks_exact(RVAE_WINDOW)
        .enumerate()
        .map(|(window, win)| SampledWindow {
            window,
            frames: win
                .chunks_exact(RVAE_FRAME)
                .map(|z| {
                    let mut v = [0f32; FRAME_DIMS];
                    v[..MULTIMODAL_DIMS].copy_from_slice(&z[..MULTIMODAL_DIMS]);
                    let pose_standardised = v[..POSE_DIMS].to_vec();
                    standardiser.invert(&mut v);
                    SampledFrame {
                        pose_standardised,
                        pose_in_box: v[..POSE_DIMS].to_vec(),
                        emotion: v[POSE_DIMS..MULTIMODAL_DIMS].to_vec(),
                        label: z[MULTIMODAL_DIMS] as u8,
                    }
                })
                .collect(),
        })
        .collect()
}
