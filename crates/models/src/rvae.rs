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

use burn::config::Config;
use burn::module::Module;
use burn::nn::{BatchNorm, BatchNormConfig, Dropout, DropoutConfig, Gru, GruConfig, Linear, LinearConfig};
use burn::tensor::activation::{log_softmax, relu, sigmoid, softmax};
use burn::tensor::{Device, Distribution, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use crate::train::SplitMix64;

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
}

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
    d_latent: usize,
    d_decoder: usize,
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
            out1: lin(self.d_decoder, 128),
            out2: lin(128, RVAE_FRAME),
            face: self.face_head.then(|| lin(128, 1)),
            d_latent: self.d_latent,
            d_decoder: self.d_decoder,
        }
    }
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
        }
    }
}

impl RvaeLossConfig {
    /// eta(e) = eta_max * min(e / E_warm, 1).
    pub fn eta(&self, epoch: usize) -> f64 {
        self.eta_max * (epoch as f64 / self.warmup_epochs).min(1.0)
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

    /// One decoder step: previous frame `[batch, 59]`, latent `[batch, L]`, state `[batch, H]`
    /// -> (raw output `[batch, 59]`, face logit `[batch, 1]` with the face head, new state).
    fn step(&self, prev: Tensor<2>, h: Tensor<2>, state: Tensor<2>) -> (Tensor<2>, Option<Tensor<2>>, Tensor<2>) {
        let [b, _] = prev.dims();
        let input = Tensor::cat(vec![prev, h], 1).unsqueeze_dim::<3>(1);
        let s: Tensor<2> = self.dec_gru.forward(input, Some(state)).reshape([b, self.d_decoder]);
        let hidden = relu(self.out1.forward(s.clone()));
        let face = self.face.as_ref().map(|f| f.forward(hidden.clone()));
        (self.out2.forward(hidden), face, s)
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
    /// else the model's own (detached) prediction.
    pub fn decode(&self, h: Tensor<2>, steps: usize, truth: Option<(&Tensor<3>, &[Vec<bool>])>) -> Decoded {
        let [b, _] = h.dims();
        let device = h.device();
        let mut state = self.dec_init.forward(h.clone()).tanh();
        let mut prev = Tensor::<2>::zeros([b, RVAE_FRAME], &device);
        let mut outputs = Vec::with_capacity(steps);
        let mut faces = Vec::with_capacity(steps);
        for i in 0..steps {
            let (raw, face, s) = self.step(prev, h.clone(), state);
            state = s;
            let predicted = Self::as_frame(raw.clone(), face.as_ref()).detach();
            if let Some(f) = face {
                faces.push(f.unsqueeze_dim::<3>(1));
            }
            prev = match truth {
                Some((x, teacher)) => {
                    let true_i: Tensor<2> = x.clone().slice([0..b, i..i + 1, 0..RVAE_FRAME]).reshape([b, RVAE_FRAME]);
                    let m: Vec<f32> = teacher.iter().map(|t| f32::from(u8::from(t.get(i).copied().unwrap_or(true)))).collect();
                    let m = Tensor::<2>::from_data(TensorData::new(m, [b, 1]), &device);
                    true_i * m.clone() + predicted * (m.neg() + 1.0)
                }
                None => predicted,
            };
            outputs.push(raw.unsqueeze_dim::<3>(1));
        }
        let raw = Tensor::cat(outputs, 1);
        let [_, t, _] = raw.dims();
        Decoded {
            pose: raw.clone().slice([0..b, 0..t, 0..POSE]),
            emotion_logits: raw.clone().slice([0..b, 0..t, POSE..POSE + EMO]),
            label_logits: raw.slice([0..b, 0..t, POSE + EMO..RVAE_FRAME]),
            face_logits: (!faces.is_empty()).then(|| Tensor::cat(faces, 1)),
        }
    }

    /// The training loss on windows `x` `[batch, T, 59]` with teacher-forcing masks.
    pub fn loss(&self, x: Tensor<3>, teacher: &[Vec<bool>], cfg: &RvaeLossConfig, epoch: usize) -> RvaeLoss {
        let [b, t, _] = x.dims();
        let (mu, logvar) = self.encode(x.clone());
        let eps = Tensor::<2>::random(mu.dims(), Distribution::Normal(0.0, 1.0), &mu.device());
        let h = mu.clone() + (logvar.clone() * 0.5).exp() * eps;
        let d = self.decode(h, t, Some((&x, teacher)));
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
        RvaeLoss { total, pose, emotion, intent, kl, face }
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

    /// Decodes latents `h` `[n, d_latent]` fully autoregressively into `[n * steps * 59]` values,
    /// as [`Rvae::sample`] returns them.
    pub fn generate(&self, h: Tensor<2>, steps: usize) -> Vec<f32> {
        let [n, _] = h.dims();
        let d = self.decode(h, steps, None);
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
        let d = rvae.decode(h, 2, None);
        let (pose, emo, label) = (values(d.pose), values(d.emotion_logits), values(d.label_logits));
        for (t, raw) in raws.iter().enumerate() {
            assert_close(&pose[t * POSE..(t + 1) * POSE], &raw[..POSE], "pose");
            assert_close(&emo[t * EMO..(t + 1) * EMO], &raw[POSE..POSE + EMO], "emotion logits");
            assert_close(&label[t..t + 1], &raw[POSE + EMO..], "label logit");
        }
    }
}
