//! Beyond the paper: an observation model that turns the RVAE decoder's conditional means into
//! draws that move, flicker and lose keypoints as real tracks do (issue 42).
//!
//! The decoder returns E[x_t | x_<t, h]. Real frames are not means: a keypoint is either seen
//! (confidence ~0.99, coordinates jittering around the body) or lost (confidence ~0, coordinates
//! at the image origin), faces come and go, and the jitter is persistent and heavy-tailed. Each
//! of these is fitted here on real windows and their RVAE reconstructions, and drawn per step
//! with the persistence of the real events:
//! - **keypoint lost**, per keypoint: its probability per frame read off the decoder's mean
//!   confidence (a mean of seen and lost), drawn through a Gaussian copula whose lag-1
//!   correlation gives the real runs of lost frames; a lost keypoint takes the real lost
//!   coordinates and a confidence drawn from the real lost ones;
//! - **coordinates of a seen keypoint**: the decoder's mean with its lost share taken out, plus
//!   an AR(1) residual per value (coefficient and spread fitted on real minus reconstruction),
//!   its innovations resampled from the real ones (heavy tails kept);
//! - **confidence of a seen keypoint**, in logit space: the real mean logit plus an AR(1)
//!   deviation, innovations resampled;
//! - **face present**, per frame, through a copula with the real share and persistence; a frame
//!   without a face has an all-zero emotion vector, as the release marks it;
//! - **emotion**, in log space: the decoder's log-probabilities plus an AR(1) residual per class.
//!
//! Everything works on RVAE window values `[n * 15 * 59]` (standardised coordinates, raw
//! confidences, emotion probabilities, label) and is seeded.

use beckon_features::{POSE_DIMS, WINDOW_LEN};
use serde::{Deserialize, Serialize};

use crate::rvae::{RVAE_FRAME, RVAE_WINDOW};
use crate::train::SplitMix64;

const KEYPOINTS: usize = beckon_core::KEYPOINTS;
const EMOTIONS: usize = beckon_core::EMOTIONS;
/// A keypoint whose raw confidence is below this is lost (YOLO-pose reports ~0 and (0, 0)).
pub const LOST_CONFIDENCE: f32 = 0.1;
/// Innovations kept per value for resampling.
const POOL: usize = 4096;
/// Logits are taken of confidences clamped to [EPS, 1 - EPS].
const EPS: f32 = 1e-4;

/// Which parts of the observation model are drawn (each can be left at the decoder's mean, for
/// the ablation that chooses among them).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct SamplerParts {
    /// Keypoints lost and found.
    pub lost: bool,
    /// Coordinate jitter of seen keypoints.
    pub coordinates: bool,
    /// Confidences of seen keypoints.
    pub confidences: bool,
    /// Faces found and missed.
    pub face: bool,
    /// Emotion jitter.
    pub emotion: bool,
}

impl SamplerParts {
    /// Every part drawn.
    pub const ALL: Self = Self { lost: true, coordinates: true, confidences: true, face: true, emotion: true };
}

/// A persistent residual: x_t = phi x_{t-1} + sd sqrt(1 - phi^2) eta_t, eta resampled from the
/// real standardised innovations (x_0 = sd eta_0).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ar1 {
    /// Lag-1 coefficient.
    pub phi: f32,
    /// Stationary spread.
    pub sd: f32,
    /// Standardised innovations (unit variance), at most 4,096.
    pub innovations: Vec<f32>,
}

impl Ar1 {
    /// Fits series (each a run of consecutive values) by their lag-1 correlation and spread.
    fn fit(series: &[Vec<f32>]) -> Self {
        let all: Vec<f64> = series.iter().flatten().map(|&v| f64::from(v)).collect();
        let n = all.len().max(1) as f64;
        let mean = all.iter().sum::<f64>() / n;
        let var = (all.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).max(1e-12);
        let (mut num, mut den) = (0f64, 0f64);
        for s in series {
            for w in s.windows(2) {
                num += (f64::from(w[0]) - mean) * (f64::from(w[1]) - mean);
                den += (f64::from(w[0]) - mean).powi(2);
            }
        }
        let phi = if den > 0.0 { (num / den).clamp(0.0, 0.99) } else { 0.0 };
        let sd = var.sqrt();
        let scale = sd * (1.0 - phi * phi).sqrt();
        let mut innovations: Vec<f32> = Vec::new();
        for s in series {
            for w in s.windows(2) {
                let e = ((f64::from(w[1]) - mean) - phi * (f64::from(w[0]) - mean)) / scale.max(1e-12);
                innovations.push(e as f32);
            }
        }
        if innovations.is_empty() {
            innovations.push(0.0);
        }
        // Every k-th, to keep at most POOL in their order of appearance (deterministic).
        let step = innovations.len().div_ceil(POOL);
        let mut innovations: Vec<f32> = innovations.into_iter().step_by(step.max(1)).collect();
        // Unit variance, so that the stationary spread is `sd` whatever the pool's.
        let v = innovations.iter().map(|e| f64::from(*e).powi(2)).sum::<f64>() / innovations.len() as f64;
        if v > 0.0 {
            let k = (1.0 / v.sqrt()) as f32;
            innovations.iter_mut().for_each(|e| *e *= k);
        }
        Self { phi: phi as f32, sd: sd as f32, innovations }
    }

    /// `steps` values of the process, seeded by `rng`.
    fn draw(&self, steps: usize, rng: &mut SplitMix64) -> Vec<f32> {
        let mut out = Vec::with_capacity(steps);
        let mut pick = || self.innovations[rng.below(self.innovations.len())];
        let mut x = self.sd * pick();
        let scale = self.sd * (1.0 - self.phi * self.phi).sqrt();
        for _ in 0..steps {
            out.push(x);
            x = self.phi * x + scale * pick();
        }
        out
    }
}

/// Binary events (lost, no face) with a per-frame probability and a real persistence: a
/// Gaussian copula, z_t = rho z_{t-1} + sqrt(1 - rho^2) e_t, the event when Phi(z_t) < p_t.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Persistence {
    /// The copula's lag-1 correlation.
    pub rho: f32,
}

impl Persistence {
    /// The rho whose events of marginal `share` continue with probability `stay` (the real
    /// P(event at t | event at t - 1)), found on a grid by simulation (deterministic).
    fn fit(share: f64, stay: f64) -> Self {
        if !(share > 0.0 && share < 1.0) {
            return Self { rho: 0.0 };
        }
        let threshold = inverse_normal_cdf(share);
        let mut best = (f64::INFINITY, 0.0);
        for g in 0..50 {
            let rho = f64::from(g) / 50.0;
            let mut rng = SplitMix64::new(0x5EED_0042);
            let (mut both, mut first) = (0usize, 0usize);
            for _ in 0..4000 {
                let a = rng.normal();
                let b = rho * a + (1.0 - rho * rho).sqrt() * rng.normal();
                if a < threshold {
                    first += 1;
                    both += usize::from(b < threshold);
                }
            }
            let p = both as f64 / first.max(1) as f64;
            if (p - stay).abs() < best.0 {
                best = ((p - stay).abs(), rho);
            }
        }
        Self { rho: best.1 as f32 }
    }

    /// Events for `p` (one probability per step).
    fn draw(&self, p: &[f32], rng: &mut SplitMix64) -> Vec<bool> {
        let rho = f64::from(self.rho);
        let mut z = rng.normal();
        let mut out = Vec::with_capacity(p.len());
        for &pt in p {
            out.push(normal_cdf(z) < f64::from(pt));
            z = rho * z + (1.0 - rho * rho).sqrt() * rng.normal();
        }
        out
    }
}

/// One keypoint's fitted observation model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KeypointModel {
    /// Share of real frames in which it is lost.
    pub lost_share: f32,
    /// Mean confidence when seen.
    pub seen_confidence: f32,
    /// Mean confidence when lost.
    pub lost_confidence: f32,
    /// Its (standardised) coordinates when lost: the median of the real ones.
    pub lost_coordinates: [f32; 2],
    /// Real confidences when lost (resampled), at most 4,096.
    pub lost_confidences: Vec<f32>,
    /// Persistence of being lost.
    pub lost_persistence: Persistence,
    /// Mean logit of the confidence when seen.
    pub seen_logit: f32,
    /// Deviation of the seen confidence's logit from its mean.
    pub logit: Ar1,
    /// Residual of each coordinate when seen (real minus the reconstruction's seen part).
    pub coordinates: [Ar1; 2],
}

/// The fitted observation model ([module docs](self)).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ObservationSampler {
    /// Per keypoint, in COCO order.
    pub keypoints: Vec<KeypointModel>,
    /// Share of real frames with no face.
    pub no_face_share: f32,
    /// Persistence of a missing face.
    pub no_face_persistence: Persistence,
    /// Residual of each emotion class's log-probability (real minus reconstruction).
    pub emotion: Vec<Ar1>,
    /// The parts drawn.
    pub parts: SamplerParts,
}

fn logit(c: f32) -> f32 {
    let c = c.clamp(EPS, 1.0 - EPS);
    (c / (1.0 - c)).ln()
}

fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// Standard normal CDF (Abramowitz-Stegun 7.1.26 on erf; error < 1.5e-7).
fn normal_cdf(x: f64) -> f64 {
    let z = x.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * z);
    let poly = t * (0.254_829_592 + t * (-0.284_496_736 + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    let erf = 1.0 - poly * (-z * z).exp();
    if x >= 0.0 {
        0.5 * (1.0 + erf)
    } else {
        0.5 * (1.0 - erf)
    }
}

/// Inverse of [`normal_cdf`] by bisection (to 1e-9).
fn inverse_normal_cdf(p: f64) -> f64 {
    let (mut lo, mut hi) = (-9.0, 9.0);
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if normal_cdf(mid) < p {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

fn median(mut v: Vec<f32>) -> f32 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f32::total_cmp);
    v[v.len() / 2]
}

/// Every k-th value, at most [`POOL`].
fn thin(v: Vec<f32>) -> Vec<f32> {
    let step = v.len().div_ceil(POOL).max(1);
    v.into_iter().step_by(step).collect()
}

/// A frame's value `j`.
fn at(windows: &[f32], w: usize, t: usize, j: usize) -> f32 {
    windows[w * RVAE_WINDOW + t * RVAE_FRAME + j]
}

fn has_face(frame: &[f32]) -> bool {
    frame[POSE_DIMS..POSE_DIMS + EMOTIONS].iter().sum::<f32>() > 0.5
}

impl KeypointModel {
    /// The probability that this keypoint is lost in a frame whose decoded mean confidence is
    /// `mean`: the mixing weight of lost in seen / lost.
    fn lost_probability(&self, mean: f32) -> f32 {
        let span = self.seen_confidence - self.lost_confidence;
        if self.lost_share <= 0.0 || span <= 1e-6 {
            return self.lost_share;
        }
        ((self.seen_confidence - mean) / span).clamp(0.0, 1.0)
    }

    /// A decoded mean coordinate `mean` (value `i` of 2) with its lost share `p` taken out.
    fn seen_part(&self, mean: f32, i: usize, p: f32) -> f32 {
        let p = p.min(0.8);
        (mean - p * self.lost_coordinates[i]) / (1.0 - p)
    }
}

impl ObservationSampler {
    /// Fits the model on `real` windows and `reconstructed`, the RVAE's decoding of each (from
    /// its posterior mean), both `[n * 15 * 59]`, window for window. `None` when there are none.
    pub fn fit(real: &[f32], reconstructed: &[f32], parts: SamplerParts) -> Option<Self> {
        let n = real.len() / RVAE_WINDOW;
        if n == 0 || reconstructed.len() != real.len() {
            return None;
        }
        let lost = |w: usize, t: usize, k: usize| at(real, w, t, 3 * k + 2) < LOST_CONFIDENCE;
        let mut keypoints = Vec::with_capacity(KEYPOINTS);
        for k in 0..KEYPOINTS {
            let (mut lost_frames, mut stay, mut was_lost) = (0usize, 0usize, 0usize);
            let (mut seen_sum, mut lost_sum) = (0f64, 0f64);
            let (mut lost_u, mut lost_v, mut lost_c) = (Vec::new(), Vec::new(), Vec::new());
            let mut logits = Vec::new();
            for w in 0..n {
                for t in 0..WINDOW_LEN {
                    let c = at(real, w, t, 3 * k + 2);
                    if lost(w, t, k) {
                        lost_frames += 1;
                        lost_sum += f64::from(c);
                        lost_u.push(at(real, w, t, 3 * k));
                        lost_v.push(at(real, w, t, 3 * k + 1));
                        lost_c.push(c);
                    } else {
                        seen_sum += f64::from(c);
                        logits.push(logit(c));
                    }
                    if t > 0 && lost(w, t - 1, k) {
                        was_lost += 1;
                        stay += usize::from(lost(w, t, k));
                    }
                }
            }
            let frames = n * WINDOW_LEN;
            let seen_frames = frames - lost_frames;
            let lost_share = lost_frames as f64 / frames as f64;
            let seen_confidence = (seen_sum / seen_frames.max(1) as f64) as f32;
            let lost_confidence = (lost_sum / lost_frames.max(1) as f64) as f32;
            let seen_logit = logits.iter().map(|&v| f64::from(v)).sum::<f64>() / logits.len().max(1) as f64;
            let mut model = KeypointModel {
                lost_share: lost_share as f32,
                seen_confidence,
                lost_confidence,
                lost_coordinates: [median(lost_u), median(lost_v)],
                lost_confidences: thin(lost_c),
                lost_persistence: Persistence::fit(lost_share, stay as f64 / was_lost.max(1) as f64),
                seen_logit: seen_logit as f32,
                logit: Ar1::fit(&[]),
                coordinates: [Ar1::fit(&[]), Ar1::fit(&[])],
            };
            // Runs of seen frames: the confidence logit's deviation and the coordinates' residual
            // from the reconstruction's seen part.
            let (mut logit_runs, mut u_runs, mut v_runs) = (Vec::new(), Vec::new(), Vec::new());
            for w in 0..n {
                let (mut lr, mut ur, mut vr) = (Vec::new(), Vec::new(), Vec::new());
                for t in 0..=WINDOW_LEN {
                    if t == WINDOW_LEN || lost(w, t, k) {
                        for (run, runs) in [(&mut lr, &mut logit_runs), (&mut ur, &mut u_runs), (&mut vr, &mut v_runs)] {
                            if run.len() >= 2 {
                                runs.push(std::mem::take(run));
                            }
                            run.clear();
                        }
                        continue;
                    }
                    let p = model.lost_probability(at(reconstructed, w, t, 3 * k + 2));
                    lr.push(logit(at(real, w, t, 3 * k + 2)) - model.seen_logit);
                    ur.push(at(real, w, t, 3 * k) - model.seen_part(at(reconstructed, w, t, 3 * k), 0, p));
                    vr.push(at(real, w, t, 3 * k + 1) - model.seen_part(at(reconstructed, w, t, 3 * k + 1), 1, p));
                }
            }
            model.logit = Ar1::fit(&logit_runs);
            model.coordinates = [Ar1::fit(&u_runs), Ar1::fit(&v_runs)];
            keypoints.push(model);
        }
        // Faces.
        let (mut no_face, mut stay, mut was) = (0usize, 0usize, 0usize);
        let face = |w: usize, t: usize| has_face(&real[w * RVAE_WINDOW + t * RVAE_FRAME..w * RVAE_WINDOW + (t + 1) * RVAE_FRAME]);
        for w in 0..n {
            for t in 0..WINDOW_LEN {
                no_face += usize::from(!face(w, t));
                if t > 0 && !face(w, t - 1) {
                    was += 1;
                    stay += usize::from(!face(w, t));
                }
            }
        }
        let no_face_share = no_face as f64 / (n * WINDOW_LEN) as f64;
        // Emotion: log-probability residuals on frames with a face, centred per frame (a
        // softmax does not see a common shift).
        let mut emotion_runs: Vec<Vec<Vec<f32>>> = vec![Vec::new(); EMOTIONS];
        for w in 0..n {
            let mut runs: Vec<Vec<f32>> = vec![Vec::new(); EMOTIONS];
            for t in 0..=WINDOW_LEN {
                if t == WINDOW_LEN || !face(w, t) {
                    for (e, run) in runs.iter_mut().enumerate() {
                        if run.len() >= 2 {
                            emotion_runs[e].push(std::mem::take(run));
                        }
                        run.clear();
                    }
                    continue;
                }
                let r: Vec<f32> = (0..EMOTIONS)
                    .map(|e| (at(real, w, t, POSE_DIMS + e) + 1e-4).ln() - (at(reconstructed, w, t, POSE_DIMS + e) + 1e-4).ln())
                    .collect();
                let mean = r.iter().sum::<f32>() / EMOTIONS as f32;
                for (e, run) in runs.iter_mut().enumerate() {
                    run.push(r[e] - mean);
                }
            }
        }
        Some(Self {
            keypoints,
            no_face_share: no_face_share as f32,
            no_face_persistence: Persistence::fit(no_face_share, stay as f64 / was.max(1) as f64),
            emotion: emotion_runs.iter().map(|runs| Ar1::fit(runs)).collect(),
            parts,
        })
    }

    /// Turns decoded means `windows` (`[n * 15 * 59]`, as [`crate::Rvae::generate`] gives them)
    /// into draws, in place, seeded. Labels are left as they are.
    pub fn apply(&self, windows: &mut [f32], seed: u64) {
        let mut rng = SplitMix64::new(seed ^ 0x0B5E_2FED);
        let parts = self.parts;
        for win in windows.chunks_exact_mut(RVAE_WINDOW) {
            let frame = |t: usize| t * RVAE_FRAME;
            for (k, m) in self.keypoints.iter().enumerate() {
                let (u, v, c) = (3 * k, 3 * k + 1, 3 * k + 2);
                let p: Vec<f32> = (0..WINDOW_LEN).map(|t| m.lost_probability(win[frame(t) + c])).collect();
                let lost = if parts.lost { m.lost_persistence.draw(&p, &mut rng) } else { vec![false; WINDOW_LEN] };
                let du = if parts.coordinates { m.coordinates[0].draw(WINDOW_LEN, &mut rng) } else { vec![0.0; WINDOW_LEN] };
                let dv = if parts.coordinates { m.coordinates[1].draw(WINDOW_LEN, &mut rng) } else { vec![0.0; WINDOW_LEN] };
                let dl = if parts.confidences { m.logit.draw(WINDOW_LEN, &mut rng) } else { vec![0.0; WINDOW_LEN] };
                for t in 0..WINDOW_LEN {
                    let f = frame(t);
                    if lost[t] {
                        win[f + u] = m.lost_coordinates[0];
                        win[f + v] = m.lost_coordinates[1];
                        win[f + c] = if m.lost_confidences.is_empty() {
                            m.lost_confidence
                        } else {
                            m.lost_confidences[rng.below(m.lost_confidences.len())]
                        };
                        continue;
                    }
                    if parts.lost {
                        // Seen: the mean without its lost share.
                        win[f + u] = m.seen_part(win[f + u], 0, p[t]);
                        win[f + v] = m.seen_part(win[f + v], 1, p[t]);
                    }
                    win[f + u] += du[t];
                    win[f + v] += dv[t];
                    if parts.confidences {
                        win[f + c] = sigmoid(m.seen_logit + dl[t]);
                    }
                }
            }
            if parts.face || parts.emotion {
                let no_face = if parts.face {
                    self.no_face_persistence.draw(&[self.no_face_share; WINDOW_LEN], &mut rng)
                } else {
                    vec![false; WINDOW_LEN]
                };
                let de: Vec<Vec<f32>> =
                    self.emotion.iter().map(|a| if parts.emotion { a.draw(WINDOW_LEN, &mut rng) } else { vec![0.0; WINDOW_LEN] }).collect();
                for t in 0..WINDOW_LEN {
                    let e0 = frame(t) + POSE_DIMS;
                    let emo = &mut win[e0..e0 + EMOTIONS];
                    if no_face[t] {
                        emo.iter_mut().for_each(|x| *x = 0.0);
                        continue;
                    }
                    if emo.iter().sum::<f32>() <= 0.5 {
                        // The decoder's face head said no face; with the face drawn here, a
                        // uniform mean stands in.
                        if parts.face {
                            emo.iter_mut().for_each(|x| *x = 1.0 / EMOTIONS as f32);
                        } else {
                            continue;
                        }
                    }
                    let logs: Vec<f32> = emo.iter().enumerate().map(|(e, &x)| (x + 1e-4).ln() + de[e][t]).collect();
                    let top = logs.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                    let total: f32 = logs.iter().map(|l| (l - top).exp()).sum();
                    for (x, l) in emo.iter_mut().zip(&logs) {
                        *x = (l - top).exp() / total;
                    }
                }
            }
        }
    }
}

/// Summary statistics of windows `[n * 15 * 59]`, the checks real and synthetic windows are
/// compared by (issue 42).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WindowSummary {
    /// Median |frame-to-frame step| of the coordinates of keypoints seen in both frames
    /// (standardised units).
    pub median_step: f32,
    /// Confidence quantiles 10 %, 50 %, 90 % over every keypoint and frame.
    pub confidence_quantiles: [f32; 3],
    /// Share of keypoint-frames lost (confidence below [`LOST_CONFIDENCE`]).
    pub lost_share: f32,
    /// Share of frames without a face.
    pub no_face_share: f32,
}

impl WindowSummary {
    /// The summary of `windows`.
    pub fn of(windows: &[f32]) -> Self {
        let mut steps = Vec::new();
        let mut confs = Vec::new();
        let (mut lost, mut no_face, mut frames) = (0usize, 0usize, 0usize);
        for win in windows.chunks_exact(RVAE_WINDOW) {
            for t in 0..WINDOW_LEN {
                let f = &win[t * RVAE_FRAME..(t + 1) * RVAE_FRAME];
                frames += 1;
                no_face += usize::from(!has_face(f));
                for k in 0..KEYPOINTS {
                    confs.push(f[3 * k + 2]);
                    lost += usize::from(f[3 * k + 2] < LOST_CONFIDENCE);
                    if t > 0 {
                        let g = &win[(t - 1) * RVAE_FRAME..t * RVAE_FRAME];
                        if f[3 * k + 2] >= LOST_CONFIDENCE && g[3 * k + 2] >= LOST_CONFIDENCE {
                            steps.push((f[3 * k] - g[3 * k]).abs());
                            steps.push((f[3 * k + 1] - g[3 * k + 1]).abs());
                        }
                    }
                }
            }
        }
        confs.sort_by(f32::total_cmp);
        let q = |p: f64| confs.get(((confs.len().max(1) - 1) as f64 * p) as usize).copied().unwrap_or(0.0);
        Self {
            median_step: median(steps),
            confidence_quantiles: [q(0.1), q(0.5), q(0.9)],
            lost_share: lost as f32 / (frames * KEYPOINTS).max(1) as f32,
            no_face_share: no_face as f32 / frames.max(1) as f32,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Synthetic "real" windows with known structure: keypoint 0 lost in runs (lost 3 frames
    /// of every 10, in one run), coordinates a random walk, no face every 5th window's middle.
    fn real_like(n: usize, seed: u64) -> Vec<f32> {
        let mut rng = SplitMix64::new(seed);
        let mut out = vec![0f32; n * RVAE_WINDOW];
        for w in 0..n {
            let start = rng.below(10);
            let mut walk = [0f32; 2 * KEYPOINTS];
            for t in 0..WINDOW_LEN {
                let f = &mut out[w * RVAE_WINDOW + t * RVAE_FRAME..w * RVAE_WINDOW + (t + 1) * RVAE_FRAME];
                for k in 0..KEYPOINTS {
                    walk[2 * k] += 0.05 * rng.normal() as f32;
                    walk[2 * k + 1] += 0.05 * rng.normal() as f32;
                    let lost = k == 0 && (start..start + 3).contains(&(t % 10));
                    if lost {
                        (f[3 * k], f[3 * k + 1], f[3 * k + 2]) = (-2.0, -2.0, 0.01);
                    } else {
                        (f[3 * k], f[3 * k + 1], f[3 * k + 2]) = (walk[2 * k], walk[2 * k + 1], 0.995 - 0.01 * rng.open_unit() as f32);
                    }
                }
                if !(w % 5 == 0 && (5..10).contains(&t)) {
                    f[POSE_DIMS] = 0.9;
                    f[POSE_DIMS + 1] = 0.1;
                }
            }
        }
        out
    }

    /// A decoder's means for them: smooth (the walk's window mean), confidences mixed.
    fn means_of(real: &[f32]) -> Vec<f32> {
        let mut out = real.to_vec();
        for (wo, wi) in out.chunks_exact_mut(RVAE_WINDOW).zip(real.chunks_exact(RVAE_WINDOW)) {
            for j in 0..POSE_DIMS {
                let mean = (0..WINDOW_LEN).map(|t| wi[t * RVAE_FRAME + j]).sum::<f32>() / WINDOW_LEN as f32;
                (0..WINDOW_LEN).for_each(|t| wo[t * RVAE_FRAME + j] = mean);
            }
            for t in 0..WINDOW_LEN {
                (0..EMOTIONS).for_each(|e| wo[t * RVAE_FRAME + POSE_DIMS + e] = if e < 2 { 0.45 } else { 0.1 / 5.0 });
            }
        }
        out
    }

    #[test]
    fn draws_from_smooth_means_have_the_real_windows_summary() {
        let real = real_like(400, 1);
        let means = means_of(&real);
        let sampler = ObservationSampler::fit(&real, &means, SamplerParts::ALL).unwrap();
        let k0 = &sampler.keypoints[0];
        // Keypoint 0 is lost 3 frames in 10, in runs: its persistence is far above chance.
        assert!((k0.lost_share - 0.3).abs() < 0.05, "{}", k0.lost_share);
        assert!(k0.lost_persistence.rho > 0.5, "{:?}", k0.lost_persistence);
        assert_eq!(k0.lost_coordinates, [-2.0, -2.0]);
        assert_eq!(sampler.keypoints[1].lost_share, 0.0);
        let mut drawn = means.clone();
        sampler.apply(&mut drawn, 7);
        let (r, m, d) = (WindowSummary::of(&real), WindowSummary::of(&means), WindowSummary::of(&drawn));
        // The means are still (step 0), their confidences mixed; the draws move and keep
        // their confidences like the real ones, within 20 %.
        assert!(m.median_step < 1e-6, "{m:?}");
        let near = |a: f32, b: f32| (a - b).abs() <= 0.2 * b.abs().max(1e-3);
        assert!(near(d.median_step, r.median_step), "step: drawn {d:?} real {r:?}");
        assert!(near(d.lost_share, r.lost_share), "lost: drawn {d:?} real {r:?}");
        assert!(near(d.no_face_share, r.no_face_share), "no face: drawn {d:?} real {r:?}");
        assert!((d.confidence_quantiles[1] - r.confidence_quantiles[1]).abs() < 0.01, "conf: drawn {d:?} real {r:?}");
        // A drawn emotion vector is a distribution or all zero.
        for f in drawn.chunks_exact(RVAE_FRAME) {
            let s: f32 = f[POSE_DIMS..POSE_DIMS + EMOTIONS].iter().sum();
            assert!(s == 0.0 || (s - 1.0).abs() < 1e-4, "{s}");
        }
        // Seeded: the same seed, the same draws; another, others.
        let mut again = means.clone();
        sampler.apply(&mut again, 7);
        assert_eq!(again, drawn);
        sampler.apply(&mut again, 8);
        assert_ne!(again, drawn);
    }

    #[test]
    fn the_copula_keeps_the_share_and_the_runs_it_was_fitted_to() {
        let p = Persistence::fit(0.2, 0.7);
        let mut rng = SplitMix64::new(3);
        let (mut on, mut stay, mut was) = (0usize, 0usize, 0usize);
        for _ in 0..2000 {
            let e = p.draw(&[0.2; 15], &mut rng);
            on += e.iter().filter(|&&x| x).count();
            for w in e.windows(2) {
                if w[0] {
                    was += 1;
                    stay += usize::from(w[1]);
                }
            }
        }
        let share = on as f64 / 30_000.0;
        let kept = stay as f64 / was as f64;
        assert!((share - 0.2).abs() < 0.02 && (kept - 0.7).abs() < 0.05, "share {share}, kept {kept}");
        assert!((normal_cdf(inverse_normal_cdf(0.2)) - 0.2).abs() < 1e-6);
    }
}
