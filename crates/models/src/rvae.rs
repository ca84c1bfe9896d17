//! MINT-RVAE (paper section IV): a recurrent VAE over pose-emotion-label windows, used to
//! synthesise windows of the rare intent class.
//!
//! A frame is `z = [pose 51 (standardised u, v and raw confidence per keypoint); emotion 7;
//! label 1]`, D = 59. Encoder: per-frame MLP 256 -> 128 -> 64 (BatchNorm, ReLU, dropout), a GRU,
//! its last state -> linear mu and log-variance -> h in R^32 by reparameterisation. Decoder: a GRU
//! whose state starts from h; each step reads the previous frame concatenated with h; an output
//! MLP gives linear pose, softmax emotion, sigmoid label.
//!
//! Next-frame prediction as the paper trains it (frames 1..T-1 predict 2..T), plus one step the
//! paper leaves implicit: the first frame is predicted from an all-zero start frame, so that
//! generation can decode a whole 15-frame window from h alone.
//!
//! Beyond the paper ([`RvaeConfig::d_step_latent`]): a latent per decoder step, as in a VRNN
//! (Chung et al. 2015). The paper's decoder is deterministic given h, so a window's frame-to-frame
//! motion is its conditional mean: smooth. With a step latent z_t the output MLP reads
//! `[s_t, z_t]`; in training z_t is drawn from a posterior that sees the frame to predict, and a
//! prior p(z_t | s_t) is fitted to it by a per-step KL; generation draws z_t from that prior, so
//! each step's innovation is a learned, body-wide (low-dimensional) draw that the recurrence
//! carries on — randomness correlated in time and across keypoints, as real motion is.

use burn::config::Config;
use burn::module::Module;
use burn::nn::{BatchNorm, BatchNormConfig, Dropout, DropoutConfig, Gru, GruConfig, Linear, LinearConfig};
use burn::tensor::activation::{log_softmax, relu, sigmoid, softmax, softplus};
use burn::tensor::{Device, Distribution, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::rng::SplitMix64;

/// Values per RVAE frame: 51 pose + 7 emotion + 1 label.
pub const RVAE_FRAME: usize = 59;
/// Values per RVAE window: 15 frames of [`RVAE_FRAME`].
pub const RVAE_WINDOW: usize = beckon_features::WINDOW_LEN * RVAE_FRAME;
const POSE: usize = 51;
const EMO: usize = 7;

/// Configuration of [`Rvae`].
#[derive(Config, Debug, PartialEq)]
pub struct RvaeConfig {
    /// Encoder GRU width.
    #[config(default = 128)]
    pub d_encoder: usize,
    /// Decoder GRU width.
    #[config(default = 128)]
    pub d_decoder: usize,
    /// Latent size (the paper: 32).
    #[config(default = 32)]
    pub d_latent: usize,
    /// Dropout in the encoder MLP.
    #[config(default = 0.1)]
    pub dropout: f64,
    /// Beyond the paper: a per-frame logit for "a face was found". The release marks frames with
    /// no face by an all-zero emotion vector, which a softmax can never produce; with this head
    /// the decoder learns when faces go missing (BCE), and sampling zeroes the emotion of frames
    /// whose face probability is at most 0.5.
    #[config(default = false)]
    pub face_head: bool,
    /// Beyond the paper: the size of a latent drawn at every decoder step (a VRNN); 0, the
    /// paper's decoder, for none.
    #[config(default = 0)]
    pub d_step_latent: usize,
}

/// The per-step latent of [`RvaeConfig::d_step_latent`]: a prior from the decoder state and a
/// posterior from the state and the frame to predict, each a diagonal Gaussian.
#[derive(Module, Debug)]
pub struct StepLatent {
    prior: Linear,
    prior_mu: Linear,
    prior_logvar: Linear,
    post: Linear,
    post_mu: Linear,
    post_logvar: Linear,
}

/// Where a decoder step's latent comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StepDraw {
    /// The learned prior p(z_t | s_t): generation, and one-step predictions that must not see
    /// the frame they predict.
    Prior,
    /// The posterior q(z_t | s_t, x_t) from the true frame: training.
    Posterior,
}

/// Width of the step latent's hidden layers.
const STEP_HIDDEN: usize = 64;
/// Log-variances of the step latent are kept in this range: a Gaussian with exp(-8) variance is
/// already a point, and one with exp(8) no latent the decoder can read.
const STEP_LOGVAR: (f32, f32) = (-8.0, 8.0);

/// The MINT-RVAE network.
#[derive(Module, Debug)]
pub struct Rvae {
    enc1: Linear,
    bn1: BatchNorm,
    enc2: Linear,
    bn2: BatchNorm,
    enc3: Linear,
    bn3: BatchNorm,
    dropout: Dropout,
    enc_gru: Gru,
    mu: Linear,
    logvar: Linear,
    dec_init: Linear,
    dec_gru: Gru,
    out1: Linear,
    out2: Linear,
    face: Option<Linear>,
    step_latent: Option<StepLatent>,
    d_latent: usize,
    d_decoder: usize,
    d_step_latent: usize,
}

impl RvaeConfig {
    /// A freshly initialised RVAE.
    pub fn init(&self, device: &Device) -> Rvae {
        let lin = |a, b| LinearConfig::new(a, b).init(device);
        Rvae {
            enc1: lin(RVAE_FRAME, 256),
            bn1: BatchNormConfig::new(256).init(device),
            enc2: lin(256, 128),
            bn2: BatchNormConfig::new(128).init(device),
            enc3: lin(128, 64),
            bn3: BatchNormConfig::new(64).init(device),
            dropout: DropoutConfig::new(self.dropout).init(),
            enc_gru: GruConfig::new(64, self.d_encoder, true).init(device),
            mu: lin(self.d_encoder, self.d_latent),
            logvar: lin(self.d_encoder, self.d_latent),
            dec_init: lin(self.d_latent, self.d_decoder),
            dec_gru: GruConfig::new(RVAE_FRAME + self.d_latent, self.d_decoder, true).init(device),
            out1: lin(self.d_decoder + self.d_step_latent, 128),
            out2: lin(128, RVAE_FRAME),
            face: self.face_head.then(|| lin(128, 1)),
            step_latent: (self.d_step_latent > 0).then(|| StepLatent {
                prior: lin(self.d_decoder, STEP_HIDDEN),
                prior_mu: lin(STEP_HIDDEN, self.d_step_latent),
                prior_logvar: lin(STEP_HIDDEN, self.d_step_latent),
                post: lin(self.d_decoder + RVAE_FRAME, STEP_HIDDEN),
                post_mu: lin(STEP_HIDDEN, self.d_step_latent),
                post_logvar: lin(STEP_HIDDEN, self.d_step_latent),
            }),
            d_latent: self.d_latent,
            d_decoder: self.d_decoder,
            d_step_latent: self.d_step_latent,
        }
    }
}

/// One decoder step's outputs (see `Rvae::step`).
struct Step {
    raw: Tensor<2>,
    face: Option<Tensor<2>>,
    state: Tensor<2>,
    kl: Option<Tensor<2>>,
}

/// Decoder outputs for a sequence of steps.
#[derive(Debug, Clone)]
pub struct Decoded {
    /// Pose values `[batch, T, 51]`.
    pub pose: Tensor<3>,
    /// Emotion logits `[batch, T, 7]`.
    pub emotion_logits: Tensor<3>,
    /// Label logits `[batch, T, 1]`.
    pub label_logits: Tensor<3>,
    /// Face-present logits `[batch, T, 1]`, with [`RvaeConfig::face_head`].
    pub face_logits: Option<Tensor<3>>,
    /// KL(posterior || prior) of the step latents per dimension `[batch, T, d_step_latent]`,
    /// when they were drawn from the posterior.
    pub step_kl: Option<Tensor<3>>,
}

/// The loss terms of eqs. (10)-(16), each a scalar.
#[derive(Debug, Clone)]
pub struct RvaeLoss {
    /// Weighted total.
    pub total: Tensor<1>,
    /// Confidence-weighted Huber on coordinates (0.8) + MSE on confidences (0.2).
    pub pose: Tensor<1>,
    /// KL(true emotion || predicted).
    pub emotion: Tensor<1>,
    /// BCE on labels.
    pub intent: Tensor<1>,
    /// Free-bits KL to the prior.
    pub kl: Tensor<1>,
    /// BCE of the face-present head (zero without it).
    pub face: Tensor<1>,
    /// Free-bits KL of the step latents to their prior, summed over dimensions and averaged
    /// over steps (zero without them).
    pub step_kl: Tensor<1>,
}

/// Loss weights and schedules.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RvaeLossConfig {
    /// Weight of the pose term (the paper: 20).
    pub alpha_pose: f64,
    /// Weight of the emotion term (10).
    pub alpha_emotion: f64,
    /// Weight of the intent term (1).
    pub alpha_intent: f64,
    /// Free-bits floor per latent dimension (0.1).
    pub free_bits: f64,
    /// Largest KL weight (0.8).
    pub eta_max: f64,
    /// Epochs of linear KL warm-up (the paper: 5000, with 700 epochs, so never completed).
    pub warmup_epochs: f64,
    /// Weight of the face-present BCE (beyond the paper; used only with the face head).
    #[serde(default = "one")]
    pub alpha_face: f64,
    /// Largest weight of the step latents' KL (beyond the paper; used only with them). Unlike
    /// eta it reaches its full value: a step prior fitted under a small weight lets the posterior
    /// carry what the prior cannot draw.
    #[serde(default = "one")]
    pub beta_step: f64,
    /// Epochs of linear warm-up of that weight (the presets: a quarter of their epochs).
    #[serde(default = "step_warmup")]
    pub step_warmup_epochs: f64,
}

fn step_warmup() -> f64 {
    30.0
}

fn one() -> f64 {
    1.0
}

impl Default for RvaeLossConfig {
    fn default() -> Self {
        Self {
            alpha_pose: 20.0,
            alpha_emotion: 10.0,
            alpha_intent: 1.0,
            free_bits: 0.1,
            eta_max: 0.8,
            warmup_epochs: 5000.0,
            alpha_face: 1.0,
            beta_step: 1.0,
            step_warmup_epochs: step_warmup(),
        }
    }
}

impl RvaeLossConfig {
    /// eta(e) = eta_max * min(e / E_warm, 1).
    pub fn eta(&self, epoch: usize) -> f64 {
        self.eta_max * (epoch as f64 / self.warmup_epochs).min(1.0)
    }

    /// The step latents' KL weight: beta_step * min(e / E_step, 1).
    pub fn beta(&self, epoch: usize) -> f64 {
        self.beta_step * (epoch as f64 / self.step_warmup_epochs.max(1.0)).min(1.0)
    }
}

impl Rvae {
    /// Posterior mean and log-variance, each `[batch, d_latent]`, of windows `[batch, T, 59]`.
    pub fn encode(&self, x: Tensor<3>) -> (Tensor<2>, Tensor<2>) {
        let [b, t, d] = x.dims();
        let flat = x.reshape([b * t, d]);
        let mut e = self.dropout.forward(relu(self.bn1.forward(self.enc1.forward(flat))));
        e = self.dropout.forward(relu(self.bn2.forward(self.enc2.forward(e))));
        e = self.dropout.forward(relu(self.bn3.forward(self.enc3.forward(e))));
        let seq = self.enc_gru.forward(e.reshape([b, t, 64]), None);
        let [_, _, hd] = seq.dims();
        let last: Tensor<2> = seq.slice([0..b, t - 1..t, 0..hd]).reshape([b, hd]);
        (self.mu.forward(last.clone()), self.logvar.forward(last))
    }

    /// One decoder step: previous frame `[batch, 59]`, latent `[batch, L]`, state `[batch, H]`,
    /// and with step latents the true frame `[batch, 59]` for their posterior -> (raw output
    /// `[batch, 59]`, face logit `[batch, 1]` with the face head, new state, the step latent's
    /// KL per dimension `[batch, d_step_latent]` when drawn from its posterior).
    fn step(&self, prev: Tensor<2>, h: Tensor<2>, state: Tensor<2>, truth: Option<Tensor<2>>) -> Step {
        let [b, _] = prev.dims();
        let input = Tensor::cat(vec![prev, h], 1).unsqueeze_dim::<3>(1);
        let s: Tensor<2> = self.dec_gru.forward(input, Some(state)).reshape([b, self.d_decoder]);
        let (read, kl) = match &self.step_latent {
            None => (s.clone(), None),
            Some(sl) => {
                let (lo, hi) = STEP_LOGVAR;
                let p = relu(sl.prior.forward(s.clone()));
                let (p_mu, p_lv) = (sl.prior_mu.forward(p.clone()), sl.prior_logvar.forward(p).clamp(lo, hi));
                let eps = Tensor::<2>::random([b, self.d_step_latent], Distribution::Normal(0.0, 1.0), &s.device());
                let (z, kl) = match truth {
                    None => (p_mu + (p_lv * 0.5).exp() * eps, None),
                    Some(x) => {
                        let q = relu(sl.post.forward(Tensor::cat(vec![s.clone(), x], 1)));
                        let (q_mu, q_lv) = (sl.post_mu.forward(q.clone()), sl.post_logvar.forward(q).clamp(lo, hi));
                        // KL(N(q_mu, e^q_lv) || N(p_mu, e^p_lv)) per dimension.
                        let kl = ((p_lv.clone() - q_lv.clone()) + (q_lv.clone().exp() + (q_mu.clone() - p_mu).powi_scalar(2)) / p_lv.exp()
                            - 1.0)
                            * 0.5;
                        (q_mu + (q_lv * 0.5).exp() * eps, Some(kl))
                    }
                };
                (Tensor::cat(vec![s.clone(), z], 1), kl)
            }
        };
        let hidden = relu(self.out1.forward(read));
        let face = self.face.as_ref().map(|f| f.forward(hidden.clone()));
        Step { raw: self.out2.forward(hidden), face, state: s, kl }
    }

    /// A raw output turned into a frame as the next step reads it (softmax emotion, sigmoid
    /// label); with the face head the emotion is scaled by the face probability, its expected
    /// value given that a missing face reads as zeros.
    fn as_frame(raw: Tensor<2>, face: Option<&Tensor<2>>) -> Tensor<2> {
        let [b, _] = raw.dims();
        let pose = raw.clone().slice([0..b, 0..POSE]);
        let mut emo = softmax(raw.clone().slice([0..b, POSE..POSE + EMO]), 1);
        if let Some(f) = face {
            emo = emo * sigmoid(f.clone());
        }
        let label = sigmoid(raw.slice([0..b, POSE + EMO..RVAE_FRAME]));
        Tensor::cat(vec![pose, emo, label], 1)
    }

    /// Decodes `steps` frames from latents `h` `[batch, L]`. With `truth` `[batch, steps, 59]`,
    /// step `i + 1` reads the true frame `i` where `teacher[b][i]` is set (scheduled sampling),
    /// else the model's own (detached) prediction. Step latents (if any) are drawn as `draw`
    /// says; [`StepDraw::Posterior`] needs `truth`, without it they come from the prior.
    pub fn decode(&self, h: Tensor<2>, steps: usize, truth: Option<(&Tensor<3>, &[Vec<bool>])>, draw: StepDraw) -> Decoded {
        let [b, _] = h.dims();
        let device = h.device();
        let mut state = self.dec_init.forward(h.clone()).tanh();
        let mut prev = Tensor::<2>::zeros([b, RVAE_FRAME], &device);
        let mut outputs = Vec::with_capacity(steps);
        let mut faces = Vec::with_capacity(steps);
        let mut kls = Vec::with_capacity(steps);
        for i in 0..steps {
            let true_i = truth.map(|(x, _)| -> Tensor<2> { x.clone().slice([0..b, i..i + 1, 0..RVAE_FRAME]).reshape([b, RVAE_FRAME]) });
            let posterior = match draw {
                StepDraw::Posterior if self.step_latent.is_some() => true_i.clone(),
                _ => None,
            };
            let out = self.step(prev, h.clone(), state, posterior);
            state = out.state;
            let predicted = Self::as_frame(out.raw.clone(), out.face.as_ref()).detach();
            if let Some(f) = out.face {
                faces.push(f.unsqueeze_dim::<3>(1));
            }
            if let Some(kl) = out.kl {
                kls.push(kl.unsqueeze_dim::<3>(1));
            }
            prev = match (truth, true_i) {
                (Some((_, teacher)), Some(true_i)) => {
                    let m: Vec<f32> = teacher.iter().map(|t| f32::from(u8::from(t.get(i).copied().unwrap_or(true)))).collect();
                    let m = Tensor::<2>::from_data(TensorData::new(m, [b, 1]), &device);
                    true_i * m.clone() + predicted * (m.neg() + 1.0)
                }
                _ => predicted,
            };
            outputs.push(out.raw.unsqueeze_dim::<3>(1));
        }
        let raw = Tensor::cat(outputs, 1);
        let [_, t, _] = raw.dims();
        Decoded {
            pose: raw.clone().slice([0..b, 0..t, 0..POSE]),
            emotion_logits: raw.clone().slice([0..b, 0..t, POSE..POSE + EMO]),
            label_logits: raw.slice([0..b, 0..t, POSE + EMO..RVAE_FRAME]),
            face_logits: (!faces.is_empty()).then(|| Tensor::cat(faces, 1)),
            step_kl: (!kls.is_empty()).then(|| Tensor::cat(kls, 1)),
        }
    }

    /// The training loss on windows `x` `[batch, T, 59]` with teacher-forcing masks.
    pub fn loss(&self, x: Tensor<3>, teacher: &[Vec<bool>], cfg: &RvaeLossConfig, epoch: usize) -> RvaeLoss {
        let [b, t, _] = x.dims();
        let (mu, logvar) = self.encode(x.clone());
        let eps = Tensor::<2>::random(mu.dims(), Distribution::Normal(0.0, 1.0), &mu.device());
        let h = mu.clone() + (logvar.clone() * 0.5).exp() * eps;
        let d = self.decode(h, t, Some((&x, teacher)), StepDraw::Posterior);
        let (pose, emotion, intent) = reconstruction_terms(&d, &x);
        let kl_d = ((mu.powi_scalar(2) + logvar.clone().exp() - logvar - 1.0) * 0.5).mean_dim(0);
        let kl = kl_d.clamp_min(cfg.free_bits).sum();
        let mut total = pose.clone() * cfg.alpha_pose
            + emotion.clone() * cfg.alpha_emotion
            + intent.clone() * cfg.alpha_intent
            + kl.clone() * cfg.eta(epoch);
        let face = match &d.face_logits {
            Some(z) => {
                // Target: the frame has a face (its emotion vector is not all zero).
                let y = x.clone().slice([0..b, 0..t, POSE..POSE + EMO]).sum_dim(2).greater_elem(0.5).float();
                let bce = (relu(z.clone()) - z.clone() * y + (z.clone().abs().neg().exp() + 1.0).log()).mean();
                total = total + bce.clone() * cfg.alpha_face;
                bce
            }
            None => Tensor::<1>::zeros([1], &x.device()),
        };
        let step_kl = match &d.step_kl {
            Some(kl) => {
                // Free bits per dimension and step, over the batch; then summed over dimensions
                // and averaged over steps, as the window latent's KL is per window.
                let [_, _, k] = kl.dims();
                let per: Tensor<2> = kl.clone().mean_dim(0).reshape([t, k]);
                let step_kl = per.clamp_min(cfg.free_bits).sum_dim(1).mean();
                total = total + step_kl.clone() * cfg.beta(epoch);
                step_kl
            }
            None => Tensor::<1>::zeros([1], &x.device()),
        };
        RvaeLoss { total, pose, emotion, intent, kl, face, step_kl }
    }

    /// Draws `n` windows of `steps` frames from the prior, fully autoregressively.
    /// Returns `[n * steps * 59]` values: pose as generated (standardised coordinates, confidences
    /// clamped to [0, 1]), emotion probabilities, and labels thresholded at 0.5.
    pub fn sample(&self, n: usize, steps: usize, device: &Device) -> Vec<f32> {
        let h = Tensor::<2>::random([n, self.d_latent], Distribution::Normal(0.0, 1.0), device);
        self.generate(h, steps)
    }

    /// Latent size.
    pub fn d_latent(&self) -> usize {
        self.d_latent
    }

    /// Size of the per-step latent (0: the paper's decoder).
    pub fn d_step_latent(&self) -> usize {
        self.d_step_latent
    }

    /// Decodes latents `h` `[n, d_latent]` fully autoregressively into `[n * steps * 59]` values,
    /// as [`Rvae::sample`] returns them.
    pub fn generate(&self, h: Tensor<2>, steps: usize) -> Vec<f32> {
        let [n, _] = h.dims();
        Self::frames_of(self.decode(h, steps, None, StepDraw::Prior), n, steps)
    }

    /// Reconstructions of windows `x` `[n, T, 59]`, as [`Rvae::sample`] returns values: each
    /// encoded to its posterior mean, decoded reading its own previous frames, the step latents
    /// (if any) from their posterior given the window's frames. For the paper's decoder this is
    /// [`Rvae::generate`] of the posterior means.
    pub fn reconstruct(&self, x: Tensor<3>) -> Vec<f32> {
        let [n, t, _] = x.dims();
        let (mu, _) = self.encode(x.clone());
        let own = vec![vec![false; t]; n];
        Self::frames_of(self.decode(mu, t, Some((&x, &own)), StepDraw::Posterior), n, t)
    }

    fn frames_of(d: Decoded, n: usize, steps: usize) -> Vec<f32> {
        let pose: Vec<f32> = d.pose.into_data().try_to_vec::<f32>().unwrap_or_default();
        let emo: Vec<f32> = softmax(d.emotion_logits, 2).into_data().try_to_vec::<f32>().unwrap_or_default();
        let label: Vec<f32> = sigmoid(d.label_logits).into_data().try_to_vec::<f32>().unwrap_or_default();
        let face: Option<Vec<f32>> = d.face_logits.map(|f| sigmoid(f).into_data().try_to_vec::<f32>().unwrap_or_default());
        let mut out = Vec::with_capacity(n * steps * RVAE_FRAME);
        for f in 0..n * steps {
            for k in 0..POSE {
                let v = pose[f * POSE + k];
                // Every third pose value is a confidence, which lives in [0, 1].
                out.push(if k % 3 == 2 { v.clamp(0.0, 1.0) } else { v });
            }
            // With the face head, a frame whose face probability is at most 0.5 has no face: zeros.
            let has_face = face.as_ref().is_none_or(|p| p.get(f).is_some_and(|&p| p > 0.5));
            if has_face {
                out.extend_from_slice(&emo[f * EMO..(f + 1) * EMO]);
            } else {
                out.extend_from_slice(&[0.0; EMO]);
            }
            out.push(if label[f] > 0.5 { 1.0 } else { 0.0 });
        }
        out
    }
}

/// Eqs. (10)-(14) on decoded frames against the truth `[batch, T, 59]`: (pose, emotion, intent).
pub fn reconstruction_terms(d: &Decoded, x: &Tensor<3>) -> (Tensor<1>, Tensor<1>, Tensor<1>) {
    let [b, t, _] = x.dims();
    let true_pose: Tensor<4> = x.clone().slice([0..b, 0..t, 0..POSE]).reshape([b, t, 17, 3]);
    let pred_pose: Tensor<4> = d.pose.clone().reshape([b, t, 17, 3]);
    let xy = |p: &Tensor<4>| p.clone().slice([0..b, 0..t, 0..17, 0..2]);
    let conf = |p: &Tensor<4>| -> Tensor<3> { p.clone().slice([0..b, 0..t, 0..17, 2..3]).reshape([b, t, 17]) };
    // Huber (delta 1) of each joint's 2-D residual norm: q (r - q/2) with q = min(r, 1).
    let r: Tensor<3> = (xy(&pred_pose) - xy(&true_pose)).powi_scalar(2).sum_dim(3).reshape([b, t, 17]).add_scalar(1e-12).sqrt();
    let q = r.clone().clamp_max(1.0);
    let huber = q.clone() * (r - q * 0.5);
    let weight = conf(&true_pose).add_scalar(0.1);
    let coord = (huber * weight).sum_dim(2).mean();
    let conf_mse = (conf(&pred_pose) - conf(&true_pose)).powi_scalar(2).mean();
    let pose = coord * 0.8 + conf_mse * 0.2;

    // KL(true || predicted) over the 7 classes; a frame with no face (all zeros) adds nothing.
    let true_emo = x.clone().slice([0..b, 0..t, POSE..POSE + EMO]);
    let log_pred = log_softmax(d.emotion_logits.clone(), 2);
    let log_true = true_emo.clone().clamp_min(1e-12).log();
    let emotion = (true_emo * (log_true - log_pred)).sum_dim(2).mean();

    // BCE with logits, the stable form: max(z, 0) - z y + log(1 + exp(-|z|)).
    let y = x.clone().slice([0..b, 0..t, POSE + EMO..RVAE_FRAME]);
    let z = d.label_logits.clone();
    let intent = (relu(z.clone()) - z.clone() * y + (z.abs().neg().exp() + 1.0).log()).mean();
    (pose, emotion, intent)
}

/// Beyond the paper: a critic over windows for adversarial training of the decoder (issue 54),
/// as TimeGAN and VAE-GAN train their generators against one. A GRU over a window's frames and a
/// logit from its last state: high for real windows.
#[derive(Module, Debug)]
pub struct WindowCritic {
    gru: Gru,
    out: Linear,
}

/// Configuration of [`WindowCritic`].
#[derive(Config, Debug, PartialEq)]
pub struct WindowCriticConfig {
    /// GRU width.
    #[config(default = 32)]
    pub d_hidden: usize,
}

impl WindowCriticConfig {
    /// A freshly initialised critic.
    pub fn init(&self, device: &Device) -> WindowCritic {
        WindowCritic {
            gru: GruConfig::new(RVAE_FRAME, self.d_hidden, true).init(device),
            out: LinearConfig::new(self.d_hidden, 1).init(device),
        }
    }
}

impl WindowCritic {
    /// One logit per window `[batch]` of windows `[batch, T, 59]`.
    pub fn logits(&self, x: Tensor<3>) -> Tensor<1> {
        let [b, t, _] = x.dims();
        let seq = self.gru.forward(x, None);
        let [_, _, hd] = seq.dims();
        let last: Tensor<2> = seq.slice([0..b, t - 1..t, 0..hd]).reshape([b, hd]);
        self.out.forward(last).reshape([b])
    }

    /// The critic's loss on `real` and `fake` windows: the mean of softplus(-logit) over the real
    /// and softplus(logit) over the fake (binary cross-entropy, real 1, fake 0), and the share
    /// of the two it tells right.
    pub fn loss(&self, real: Tensor<3>, fake: Tensor<3>) -> (Tensor<1>, f64) {
        let (r, f) = (self.logits(real), self.logits(fake));
        let right = |t: &Tensor<1>, real: bool| -> f64 {
            let v: Vec<f32> = t.clone().into_data().try_to_vec::<f32>().unwrap_or_default();
            v.iter().filter(|&&x| (x > 0.0) == real).count() as f64
        };
        let n = (r.dims()[0] + f.dims()[0]).max(1) as f64;
        let accuracy = (right(&r, true) + right(&f, false)) / n;
        let loss = (softplus(r.neg(), 1.0).mean() + softplus(f, 1.0).mean()) * 0.5;
        (loss, accuracy)
    }

    /// The generator's adversarial loss on `fake` windows: mean softplus(-logit), the
    /// non-saturating form (its gradient stays large while the critic wins).
    pub fn fooled(&self, fake: Tensor<3>) -> Tensor<1> {
        softplus(self.logits(fake).neg(), 1.0).mean()
    }
}

impl Rvae {
    /// `n` windows of `steps` frames drawn from the prior as a differentiable tensor
    /// `[n, steps, 59]`: the frames as the next decoder step reads them (pose as generated,
    /// softmax emotion scaled by the face probability with the face head, sigmoid label), so a
    /// critic's gradient reaches the decoder.
    pub fn draw(&self, n: usize, steps: usize, device: &Device) -> Tensor<3> {
        let h = Tensor::<2>::random([n, self.d_latent], Distribution::Normal(0.0, 1.0), device);
        self.draw_from(h, steps)
    }

    /// As [`Rvae::draw`], from latents `h` `[n, d_latent]`.
    pub fn draw_from(&self, h: Tensor<2>, steps: usize) -> Tensor<3> {
        let d = self.decode(h, steps, None, StepDraw::Prior);
        let mut emotion = softmax(d.emotion_logits, 2);
        if let Some(f) = d.face_logits {
            emotion = emotion * sigmoid(f);
        }
        Tensor::cat(vec![d.pose, emotion, sigmoid(d.label_logits)], 2)
    }
}

/// Teacher-forcing masks for a batch: each step reads the truth with probability `p`.
pub fn teacher_masks(rng: &mut SplitMix64, batch: usize, steps: usize, p: f64) -> Vec<Vec<bool>> {
    (0..batch).map(|_| (0..steps).map(|_| ((rng.next_u64() >> 11) as f64 / (1u64 << 53) as f64) < p).collect()).collect()
}

#[cfg(test)]
mod tests {
    use burn::module::Param;

    use super::*;

    fn values<const D: usize>(t: Tensor<D>) -> Vec<f64> {
        t.into_data().try_to_vec::<f32>().unwrap().into_iter().map(f64::from).collect()
    }

    /// `y = x W + b` in f64, W stored as burn does, `[d_in, d_out]`.
    fn linear(l: &Linear, x: &[f64]) -> Vec<f64> {
        let (w, b) = (values(l.weight.val()), values(l.bias.as_ref().unwrap().val()));
        (0..b.len()).map(|j| b[j] + x.iter().enumerate().map(|(i, v)| v * w[i * b.len() + j]).sum::<f64>()).collect()
    }

    fn sigmoid64(v: f64) -> f64 {
        1.0 / (1.0 + (-v).exp())
    }

    /// PyTorch's GRU cell (reset after the hidden transform), as burn's `Gru` computes it.
    fn gru_step(g: &Gru, x: &[f64], h: &[f64]) -> Vec<f64> {
        let gate = |c: &burn::nn::GateController| (linear(&c.input_transform, x), linear(&c.hidden_transform, h));
        let ((ir, hr), (iz, hz), (inn, hn)) = (gate(&g.reset_gate), gate(&g.update_gate), gate(&g.new_gate));
        (0..h.len())
            .map(|j| {
                let (r, z) = (sigmoid64(ir[j] + hr[j]), sigmoid64(iz[j] + hz[j]));
                let n = (inn[j] + r * hn[j]).tanh();
                (1.0 - z) * n + z * h[j]
            })
            .collect()
    }

    /// BatchNorm at inference: running mean and variance, then the affine map.
    fn batch_norm(bn: &BatchNorm, x: &[f64]) -> Vec<f64> {
        let (g, b) = (values(bn.gamma.val()), values(bn.beta.val()));
        let (m, v) = (values(bn.running_mean.value()), values(bn.running_var.value()));
        x.iter().enumerate().map(|(i, x)| (x - m[i]) / (v[i] + bn.epsilon).sqrt() * g[i] + b[i]).collect()
    }

    fn relu64(v: Vec<f64>) -> Vec<f64> {
        v.into_iter().map(|x| x.max(0.0)).collect()
    }

    fn assert_close(ours: &[f64], want: &[f64], what: &str) {
        assert_eq!(ours.len(), want.len(), "{what}");
        let worst = ours.iter().zip(want).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(worst < 1e-4, "{what}: largest difference {worst}");
    }

    /// The encoder on a 2-frame window and two decoder steps, against the paper's equations
    /// written out in f64 from the model's own weights (BatchNorm's scale and shift randomised,
    /// so that it counts).
    #[test]
    fn encoder_and_decoder_steps_against_hand_computed_values() {
        let cfg = RvaeConfig::new().with_d_encoder(6).with_d_decoder(5).with_d_latent(3);
        let (mut rvae, x, h) = crate::with_seed(11, |dev| {
            let normal = |n| Tensor::<1>::random([n], Distribution::Normal(0.0, 0.5), dev);
            let mut rvae = cfg.init(dev);
            for bn in [&mut rvae.bn1, &mut rvae.bn2, &mut rvae.bn3] {
                let n = bn.gamma.val().dims()[0];
                bn.gamma = Param::from_tensor(normal(n) + 1.0);
                bn.beta = Param::from_tensor(normal(n));
            }
            let x = Tensor::<3>::random([1, 2, RVAE_FRAME], Distribution::Normal(0.0, 1.0), dev);
            let h = Tensor::<2>::random([1, 3], Distribution::Normal(0.0, 1.0), dev);
            (rvae, x, h)
        });
        rvae.dropout = DropoutConfig::new(0.0).init();

        // Encoder: per-frame MLP (Linear, BatchNorm, ReLU) x 3, GRU, last state -> mu, log-variance.
        let xs = values(x.clone());
        let mut state = vec![0.0; 6];
        for frame in xs.chunks(RVAE_FRAME) {
            let e = relu64(batch_norm(&rvae.bn1, &linear(&rvae.enc1, frame)));
            let e = relu64(batch_norm(&rvae.bn2, &linear(&rvae.enc2, &e)));
            let e = relu64(batch_norm(&rvae.bn3, &linear(&rvae.enc3, &e)));
            state = gru_step(&rvae.enc_gru, &e, &state);
        }
        let (mu, logvar) = rvae.encode(x);
        assert_close(&values(mu), &linear(&rvae.mu, &state), "mu");
        assert_close(&values(logvar), &linear(&rvae.logvar, &state), "log-variance");

        // Decoder: state from tanh(Linear(h)); step 1 reads an all-zero frame and h; step 2 reads
        // step 1's frame (linear pose, softmax emotion, sigmoid label) and h.
        let hs = values(h.clone());
        let mut s: Vec<f64> = linear(&rvae.dec_init, &hs).into_iter().map(f64::tanh).collect();
        let mut prev = vec![0.0; RVAE_FRAME];
        let mut raws = Vec::new();
        for _ in 0..2 {
            s = gru_step(&rvae.dec_gru, &[prev.clone(), hs.clone()].concat(), &s);
            let raw = linear(&rvae.out2, &relu64(linear(&rvae.out1, &s)));
            let emo: Vec<f64> = raw[POSE..POSE + EMO].iter().map(|v| v.exp()).collect();
            let sum: f64 = emo.iter().sum();
            prev = [raw[..POSE].to_vec(), emo.iter().map(|e| e / sum).collect(), vec![sigmoid64(raw[POSE + EMO])]].concat();
            raws.push(raw);
        }
        let d = rvae.decode(h, 2, None, StepDraw::Prior);
        let (pose, emo, label) = (values(d.pose), values(d.emotion_logits), values(d.label_logits));
        for (t, raw) in raws.iter().enumerate() {
            assert_close(&pose[t * POSE..(t + 1) * POSE], &raw[..POSE], "pose");
            assert_close(&emo[t * EMO..(t + 1) * EMO], &raw[POSE..POSE + EMO], "emotion logits");
            assert_close(&label[t..t + 1], &raw[POSE + EMO..], "label logit");
        }
    }
    /// One Adam step of the decoder on the adversarial loss alone fools a fixed critic more on
    /// the same latents, and one step of the critic tells real from drawn windows better.
    #[test]
    fn one_step_against_the_critic_fools_it_more_and_one_critic_step_judges_better() {
        use burn::optim::{AdamConfig, GradientsParams};
        let scalar = |t: Tensor<1>| -> f32 { t.into_scalar() };
        crate::with_seed(5, |device| {
            let ad = device.clone().autodiff();
            let model = RvaeConfig::new().with_d_encoder(8).with_d_decoder(8).with_d_latent(4).with_face_head(true).init(&ad);
            let critic = WindowCriticConfig::new().with_d_hidden(6).init(&ad);
            let h = Tensor::<2>::random([16, 4], Distribution::Normal(0.0, 1.0), &ad);
            let drawn = model.draw_from(h.clone(), 5);
            assert_eq!(drawn.dims(), [16, 5, RVAE_FRAME]);
            let before = critic.fooled(drawn);
            let loss_before = scalar(before.clone());
            let grads = GradientsParams::from_grads(before.backward(), &model);
            let model = AdamConfig::new().init().step(1e-2, model, grads);
            let loss_after = scalar(critic.fooled(model.draw_from(h.clone(), 5)));
            assert!(loss_after < loss_before, "the decoder's step: {loss_before} -> {loss_after}");

            let real = Tensor::<3>::random([16, 5, RVAE_FRAME], Distribution::Normal(0.5, 1.0), &ad);
            let fake = model.draw_from(h, 5).detach();
            let (judged, _) = critic.loss(real.clone(), fake.clone());
            let judged_before = scalar(judged.clone());
            let grads = GradientsParams::from_grads(judged.backward(), &critic);
            let critic = AdamConfig::new().init().step(1e-2, critic, grads);
            let (judged, accuracy) = critic.loss(real, fake);
            assert!(scalar(judged) < judged_before, "the critic's step lowers its loss");
            assert!((0.0..=1.0).contains(&accuracy));
        });
    }

    /// A step latent's KL to its prior on one decoder step, against eq. KL(N(q) || N(p)) written
    /// out in f64 from the model's weights: prior from the GRU state, posterior from the state
    /// and the true frame.
    #[test]
    fn the_step_latents_kl_against_hand_computed_values() {
        let cfg = RvaeConfig::new().with_d_encoder(4).with_d_decoder(5).with_d_latent(3).with_d_step_latent(2);
        let (rvae, prev, h, truth) = crate::with_seed(12, |dev| {
            let r = |shape| Tensor::<2>::random(shape, Distribution::Normal(0.0, 1.0), dev);
            (cfg.init(dev), r([1, RVAE_FRAME]), r([1, 3]), r([1, RVAE_FRAME]))
        });
        let sl = rvae.step_latent.as_ref().unwrap();
        let hs = values(h.clone());
        let s0: Vec<f64> = linear(&rvae.dec_init, &hs).into_iter().map(f64::tanh).collect();
        let s = gru_step(&rvae.dec_gru, &[values(prev.clone()), hs.clone()].concat(), &s0);
        let p = relu64(linear(&sl.prior, &s));
        let (p_mu, p_lv) = (linear(&sl.prior_mu, &p), linear(&sl.prior_logvar, &p));
        let q = relu64(linear(&sl.post, &[s.clone(), values(truth.clone())].concat()));
        let (q_mu, q_lv) = (linear(&sl.post_mu, &q), linear(&sl.post_logvar, &q));
        let want: Vec<f64> =
            (0..2).map(|j| 0.5 * (p_lv[j] - q_lv[j] + (q_lv[j].exp() + (q_mu[j] - p_mu[j]).powi(2)) / p_lv[j].exp() - 1.0)).collect();
        let state = rvae.dec_init.forward(h.clone()).tanh();
        let out = rvae.step(prev.clone(), h.clone(), state.clone(), Some(truth));
        assert_close(&values(out.kl.unwrap()), &want, "step KL");
        assert_close(&values(out.state), &s, "state");
        // From the prior there is no KL, and the output reads a draw: not the posterior's.
        let drawn = rvae.step(prev, h, state, None);
        assert!(drawn.kl.is_none());
        assert!(want.iter().all(|k| *k >= 0.0));
    }
}
