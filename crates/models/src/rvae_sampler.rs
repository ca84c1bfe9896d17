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
//!   an AR(1) residual per value (coefficient and spread fitted on real minus reconstruction)
//!   whose innovations are whole real innovation vectors, resampled as one: heavy tails kept, and
//!   the body's values move together as they do in real tracks;
//! - **confidence of a seen keypoint**, in logit space: the decoder's plus a joint AR(1) residual
//!   of the 17 (real minus reconstruction), innovations resampled as vectors; or, with
//!   [`SamplerParts::confidence_marginals`], through each keypoint's real marginal: the decoder's
//!   value becomes a rank among the reconstructions', its normal score is mixed with a joint
//!   AR(1) residual of the 17 as real and reconstructed scores are correlated, and the result is
//!   read back off the real seen confidences' quantiles (a Gaussian copula: the real
//!   distribution exactly, never below the lost threshold, with real persistence);
//! - **face present**, per frame, through a copula with the real share and persistence; a frame
//!   without a face has an all-zero emotion vector, as the release marks it;
//! - **emotion**, in log space: the decoder's log-probabilities plus a joint AR(1) residual.
//!
//! Everything works on RVAE window values `[n * 15 * 59]` (standardised coordinates, raw
//! confidences, emotion probabilities, label) and is seeded.

use beckon_features::{POSE_DIMS, WINDOW_LEN};
use serde::{Deserialize, Serialize};

use crate::rng::SplitMix64;
use crate::rvae::{RVAE_FRAME, RVAE_WINDOW};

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
    /// Scale the coordinate jitter so that drawn reconstructions move as much as the real
    /// windows (median step); with `bootstrap`, the real residual sequences are scaled.
    pub match_step: bool,
    /// Coordinate jitter as whole real residual sequences (a random real window's 15 frames of
    /// real minus reconstruction, lost keypoints at 0) instead of the AR(1) process: every
    /// temporal structure of real jitter kept, bursts included.
    pub bootstrap: bool,
    /// With `confidences`: each keypoint's seen confidences drawn through its real marginal (a
    /// Gaussian copula on the decoder's rank, module docs) instead of logit jitter.
    #[serde(default)]
    pub confidence_marginals: bool,
}

impl SamplerParts {
    /// Every part drawn, the jitter as fitted.
    pub const ALL: Self = Self {
        lost: true,
        coordinates: true,
        confidences: true,
        face: true,
        emotion: true,
        match_step: false,
        bootstrap: false,
        confidence_marginals: false,
    };
}

/// Points of a [`Quantiles`] table.
const QUANTILES: usize = 201;

/// A distribution as [`QUANTILES`] equally spaced quantiles (minimum to maximum): ranks of
/// values and values of ranks, linear between the points.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Quantiles(pub Vec<f32>);

impl Quantiles {
    /// The quantiles of `v` (`None` when it is empty).
    fn of(mut v: Vec<f32>) -> Option<Self> {
        if v.is_empty() {
            return None;
        }
        v.sort_by(f32::total_cmp);
        let last = (v.len() - 1) as f64;
        Some(Self((0..QUANTILES).map(|i| v[(last * i as f64 / (QUANTILES - 1) as f64).round() as usize]).collect()))
    }

    /// The rank of `x` in [0, 1].
    fn rank(&self, x: f32) -> f64 {
        let q = &self.0;
        let i = q.partition_point(|&v| v <= x);
        if i == 0 {
            return 0.0;
        }
        if i == q.len() {
            return 1.0;
        }
        let within = f64::from(x - q[i - 1]) / f64::from(q[i] - q[i - 1]);
        (i as f64 - 1.0 + within) / (q.len() - 1) as f64
    }

    /// The value of rank `u` in [0, 1].
    fn value(&self, u: f64) -> f32 {
        let q = &self.0;
        let at = u.clamp(0.0, 1.0) * (q.len() - 1) as f64;
        let i = (at.floor() as usize).min(q.len() - 2);
        let within = (at - i as f64) as f32;
        q[i] + within * (q[i + 1] - q[i])
    }

    /// The normal score of `x`: its rank kept off 0 and 1 by half a step. A value that ties
    /// several points (a saturated confidence) has a span of ranks;
    /// `unit` in [0, 1] places it in that span, so that with uniform units the scores of the
    /// fitted values are standard normal, ties included.
    fn score(&self, x: f32, unit: f64) -> f64 {
        let q = &self.0;
        let (lo, hi) = (q.partition_point(|&v| v < x), q.partition_point(|&v| v <= x));
        let rank = if hi >= lo + 2 { (lo as f64 + unit * (hi - 1 - lo) as f64) / (q.len() - 1) as f64 } else { self.rank(x) };
        let half = 0.5 / (q.len() - 1) as f64;
        inverse_normal_cdf(rank.clamp(half, 1.0 - half))
    }
}

/// One keypoint's seen confidences as a Gaussian copula (module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConfidenceMarginal {
    /// The real confidences of frames in which it is seen.
    pub real: Quantiles,
    /// The reconstructions' confidences of those frames.
    pub decoded: Quantiles,
    /// Correlation of the real and reconstructed normal scores.
    pub rho: f32,
}

impl ConfidenceMarginal {
    /// The confidence drawn for a decoded `mean` with standardised copula residual `r`.
    fn draw(&self, mean: f32, r: f32) -> f32 {
        let rho = f64::from(self.rho);
        let z = rho * self.decoded.score(mean, 0.5) + (1.0 - rho * rho).sqrt() * f64::from(r);
        self.real.value(normal_cdf(z))
    }

    /// The copula residual of a real confidence `real` against its reconstruction `decoded`,
    /// ties placed by `units` ([`Quantiles::score`]).
    fn residual(&self, real: f32, decoded: f32, units: (f64, f64)) -> f32 {
        let rho = f64::from(self.rho);
        ((self.real.score(real, units.0) - rho * self.decoded.score(decoded, units.1)) / (1.0 - rho * rho).sqrt()) as f32
    }
}

/// A persistent residual vector whose values move together: per value an AR(1) (coefficient,
/// spread, mean) whose innovations are whole real innovation vectors, resampled as one, so the
/// real correlation between values (a body moves as one) is kept. Values missing in a real
/// frame (a lost keypoint) count as at their mean.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct JointAr1 {
    /// Per value: lag-1 coefficient.
    pub phi: Vec<f32>,
    /// Per value: stationary spread.
    pub sd: Vec<f32>,
    /// Per value: mean.
    pub mean: Vec<f32>,
    /// Standardised innovation vectors, at most 4,096.
    pub innovations: Vec<Vec<f32>>,
    /// Standardised first vectors of real runs, at most 4,096.
    pub starts: Vec<Vec<f32>>,
}

impl JointAr1 {
    /// Fits runs of consecutive frames, each frame `d` values (`None`: missing).
    fn fit(runs: &[Vec<Vec<Option<f32>>>], d: usize) -> Self {
        let (mut sum, mut sq, mut count) = (vec![0f64; d], vec![0f64; d], vec![0usize; d]);
        for frame in runs.iter().flatten() {
            for (j, v) in frame.iter().enumerate() {
                if let Some(v) = v {
                    sum[j] += f64::from(*v);
                    sq[j] += f64::from(*v).powi(2);
                    count[j] += 1;
                }
            }
        }
        let mean: Vec<f64> = (0..d).map(|j| sum[j] / count[j].max(1) as f64).collect();
        let sd: Vec<f64> = (0..d).map(|j| (sq[j] / count[j].max(1) as f64 - mean[j].powi(2)).max(1e-12).sqrt()).collect();
        let z = |v: Option<f32>, j: usize| v.map_or(0.0, |v| (f64::from(v) - mean[j]) / sd[j]);
        let (mut num, mut den) = (vec![0f64; d], vec![0f64; d]);
        for run in runs {
            for w in run.windows(2) {
                for j in 0..d {
                    if let (Some(_), Some(_)) = (w[0][j], w[1][j]) {
                        num[j] += z(w[0][j], j) * z(w[1][j], j);
                        den[j] += z(w[0][j], j).powi(2);
                    }
                }
            }
        }
        let phi: Vec<f64> = (0..d).map(|j| if den[j] > 0.0 { (num[j] / den[j]).clamp(0.0, 0.99) } else { 0.0 }).collect();
        let (mut innovations, mut starts) = (Vec::new(), Vec::new());
        for run in runs {
            if let Some(first) = run.first() {
                starts.push((0..d).map(|j| z(first[j], j) as f32).collect::<Vec<f32>>());
            }
            for w in run.windows(2) {
                let e: Vec<f32> = (0..d)
                    .map(|j| match (w[0][j], w[1][j]) {
                        (Some(_), Some(_)) => ((z(w[1][j], j) - phi[j] * z(w[0][j], j)) / (1.0 - phi[j] * phi[j]).sqrt()) as f32,
                        _ => 0.0,
                    })
                    .collect();
                innovations.push(e);
            }
        }
        let thin_vectors = |v: Vec<Vec<f32>>| if v.is_empty() { vec![vec![0.0; d]] } else { thin(v) };
        let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
        Self { phi: f32s(&phi), sd: f32s(&sd), mean: f32s(&mean), innovations: thin_vectors(innovations), starts: thin_vectors(starts) }
    }

    /// `steps` vectors of the process, seeded by `rng`.
    fn draw(&self, steps: usize, rng: &mut SplitMix64) -> Vec<Vec<f32>> {
        let d = self.phi.len();
        let mut z = self.starts[rng.below(self.starts.len())].clone();
        let mut out = Vec::with_capacity(steps);
        for _ in 0..steps {
            out.push((0..d).map(|j| self.mean[j] + self.sd[j] * z[j]).collect());
            let e = &self.innovations[rng.below(self.innovations.len())];
            for j in 0..d {
                z[j] = self.phi[j] * z[j] + (1.0 - self.phi[j] * self.phi[j]).sqrt() * e[j];
            }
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
    /// The lost probability read off a mean, scaled so that over the reconstructions of the
    /// real windows it averages the real lost share (the decoder's means sit below the seen
    /// confidence for reasons other than loss).
    pub lost_scale: f32,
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
    /// Residual of the 34 coordinates of seen keypoints (real minus the reconstruction's seen
    /// part), jointly.
    pub coordinates: JointAr1,
    /// Residual of the 17 seen confidences' logits (real minus reconstruction), jointly.
    pub logits: JointAr1,
    /// Whole real coordinate residual windows `[15 * 34]` (lost keypoints at 0), at most 4,096,
    /// with [`SamplerParts::bootstrap`].
    pub residual_windows: Vec<Vec<f32>>,
    /// The same real windows' confidence residuals `[15 * 17]` (lost keypoints at 0), with
    /// [`SamplerParts::bootstrap`] and [`SamplerParts::confidences`]: drawn with the window's
    /// coordinate residual, so that a keypoint whose confidence dips also jitters, as in real
    /// detections. Logit residuals, or with [`SamplerParts::confidence_marginals`] copula
    /// residuals.
    #[serde(default)]
    pub residual_logit_windows: Vec<Vec<f32>>,
    /// Per keypoint, its seen confidences' copula, with [`SamplerParts::confidence_marginals`]
    /// (`None`: never seen in the real windows).
    #[serde(default)]
    pub confidence_marginals: Vec<Option<ConfidenceMarginal>>,
    /// The copula residuals of the 17 seen confidences, jointly (standardised normal scores).
    #[serde(default)]
    pub confidence_scores: Option<JointAr1>,
    /// Residual of the 7 emotion log-probabilities (real minus reconstruction, centred per
    /// frame), jointly.
    pub emotion: JointAr1,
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

/// Every k-th item, at most [`POOL`], in their order.
fn thin<T>(v: Vec<T>) -> Vec<T> {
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
        (self.lost_scale * (self.seen_confidence - mean) / span).clamp(0.0, 1.0)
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
            let mut model = KeypointModel {
                lost_share: lost_share as f32,
                seen_confidence,
                lost_confidence,
                lost_coordinates: [median(lost_u), median(lost_v)],
                lost_confidences: thin(lost_c),
                lost_persistence: Persistence::fit(lost_share, stay as f64 / was_lost.max(1) as f64),
                lost_scale: 1.0,
            };
            let mean_p = (0..n)
                .flat_map(|w| (0..WINDOW_LEN).map(move |t| (w, t)))
                .map(|(w, t)| f64::from(model.lost_probability(at(reconstructed, w, t, 3 * k + 2))))
                .sum::<f64>()
                / frames as f64;
            if mean_p > 0.0 {
                model.lost_scale = (lost_share / mean_p) as f32;
            }
            keypoints.push(model);
        }
        // Per window, one run of frames: the coordinates' residual from the reconstruction's
        // seen part and the confidences' logit deviation, with lost keypoints missing.
        let (mut coordinate_runs, mut logit_runs) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for w in 0..n {
            let (mut cr, mut lr) = (Vec::with_capacity(WINDOW_LEN), Vec::with_capacity(WINDOW_LEN));
            for t in 0..WINDOW_LEN {
                let (mut c, mut l) = (Vec::with_capacity(2 * KEYPOINTS), Vec::with_capacity(KEYPOINTS));
                for (k, m) in keypoints.iter().enumerate() {
                    if lost(w, t, k) {
                        c.extend([None, None]);
                        l.push(None);
                        continue;
                    }
                    let p = m.lost_probability(at(reconstructed, w, t, 3 * k + 2));
                    c.push(Some(at(real, w, t, 3 * k) - m.seen_part(at(reconstructed, w, t, 3 * k), 0, p)));
                    c.push(Some(at(real, w, t, 3 * k + 1) - m.seen_part(at(reconstructed, w, t, 3 * k + 1), 1, p)));
                    l.push(Some(logit(at(real, w, t, 3 * k + 2)) - logit(at(reconstructed, w, t, 3 * k + 2))));
                }
                cr.push(c);
                lr.push(l);
            }
            coordinate_runs.push(cr);
            logit_runs.push(lr);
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
        let mut emotion_runs = Vec::with_capacity(n);
        for w in 0..n {
            let run: Vec<Vec<Option<f32>>> = (0..WINDOW_LEN)
                .map(|t| {
                    if !face(w, t) {
                        return vec![None; EMOTIONS];
                    }
                    let r: Vec<f32> = (0..EMOTIONS)
                        .map(|e| (at(real, w, t, POSE_DIMS + e) + 1e-4).ln() - (at(reconstructed, w, t, POSE_DIMS + e) + 1e-4).ln())
                        .collect();
                    let mean = r.iter().sum::<f32>() / EMOTIONS as f32;
                    r.iter().map(|v| Some(v - mean)).collect()
                })
                .collect();
            emotion_runs.push(run);
        }
        let mut sampler = Self {
            keypoints,
            no_face_share: no_face_share as f32,
            no_face_persistence: Persistence::fit(no_face_share, stay as f64 / was.max(1) as f64),
            residual_windows: Vec::new(),
            residual_logit_windows: Vec::new(),
            confidence_marginals: Vec::new(),
            confidence_scores: None,
            coordinates: JointAr1::fit(&coordinate_runs, 2 * KEYPOINTS),
            logits: JointAr1::fit(&logit_runs, KEYPOINTS),
            emotion: JointAr1::fit(&emotion_runs, EMOTIONS),
            parts,
        };
        if parts.bootstrap {
            let flat = |run: &Vec<Vec<Option<f32>>>| -> Vec<f32> { run.iter().flatten().map(|v| v.unwrap_or(0.0)).collect() };
            let pairs = thin(coordinate_runs.iter().zip(&logit_runs).map(|(c, l)| (flat(c), flat(l))).collect());
            let (coordinates, logits): (Vec<_>, Vec<_>) = pairs.into_iter().unzip();
            sampler.residual_windows = coordinates;
            if parts.confidences && !parts.confidence_marginals {
                sampler.residual_logit_windows = logits;
            }
        }
        if parts.confidences && parts.confidence_marginals {
            sampler.fit_confidence_marginals(real, reconstructed);
        }
        if parts.coordinates && parts.match_step {
            sampler.match_step(real, reconstructed);
        }
        Some(sampler)
    }

    /// Fits each keypoint's seen-confidence copula and the joint AR(1) of their residuals; the
    /// correlation and the residuals on at most [`POOL`] windows (every k-th). (Fitted over every
    /// frame instead, so that a keypoint is lost when its drawn confidence is, it drew too few
    /// losses and was told apart more easily: docs/history.md.)
    fn fit_confidence_marginals(&mut self, real: &[f32], reconstructed: &[f32]) {
        let n = real.len() / RVAE_WINDOW;
        let seen = |w: usize, t: usize, k: usize| at(real, w, t, 3 * k + 2) >= LOST_CONFIDENCE;
        let pairs = |k: usize, windows: &mut dyn Iterator<Item = usize>| -> Vec<(f32, f32)> {
            let mut out = Vec::new();
            for w in windows {
                for t in (0..WINDOW_LEN).filter(|&t| seen(w, t, k)) {
                    out.push((at(real, w, t, 3 * k + 2), at(reconstructed, w, t, 3 * k + 2)));
                }
            }
            out
        };
        let step = n.div_ceil(POOL).max(1);
        let mut marginals = Vec::with_capacity(KEYPOINTS);
        for k in 0..KEYPOINTS {
            let (r, d): (Vec<f32>, Vec<f32>) = pairs(k, &mut (0..n)).into_iter().unzip();
            let (Some(real_q), Some(decoded_q)) = (Quantiles::of(r), Quantiles::of(d)) else {
                marginals.push(None);
                continue;
            };
            let mut rng = SplitMix64::new(0xC0_9A1A + k as u64);
            let scores: Vec<(f64, f64)> = pairs(k, &mut (0..n).step_by(step))
                .into_iter()
                .map(|(r, d)| (real_q.score(r, rng.open_unit()), decoded_q.score(d, rng.open_unit())))
                .collect();
            let count = scores.len() as f64;
            let (mx, my) = scores.iter().fold((0.0, 0.0), |(a, b), (x, y)| (a + x / count, b + y / count));
            let (sxy, sxx, syy) = scores
                .iter()
                .fold((0.0, 0.0, 0.0), |(a, b, c), (x, y)| (a + (x - mx) * (y - my), b + (x - mx).powi(2), c + (y - my).powi(2)));
            let rho = if sxx > 0.0 && syy > 0.0 { (sxy / (sxx * syy).sqrt()).clamp(0.0, 0.99) } else { 0.0 };
            marginals.push(Some(ConfidenceMarginal { real: real_q, decoded: decoded_q, rho: rho as f32 }));
        }
        // Ties are placed once per window and keypoint, so that a run of tied frames keeps one
        // score and its persistence.
        let mut rng = SplitMix64::new(0xC0_9A1B);
        let runs: Vec<Vec<Vec<Option<f32>>>> = (0..n)
            .step_by(step)
            .map(|w| {
                let units: Vec<(f64, f64)> = (0..KEYPOINTS).map(|_| (rng.open_unit(), rng.open_unit())).collect();
                (0..WINDOW_LEN)
                    .map(|t| {
                        (0..KEYPOINTS)
                            .map(|k| match &marginals[k] {
                                Some(m) if seen(w, t, k) => {
                                    Some(m.residual(at(real, w, t, 3 * k + 2), at(reconstructed, w, t, 3 * k + 2), units[k]))
                                }
                                _ => None,
                            })
                            .collect()
                    })
                    .collect()
            })
            .collect();
        self.confidence_scores = Some(JointAr1::fit(&runs, KEYPOINTS));
        self.confidence_marginals = marginals;
        if self.parts.bootstrap {
            // The same windows as the coordinates' residuals (thin keeps every k-th, as here).
            self.residual_logit_windows = runs.iter().map(|run| run.iter().flatten().map(|v| v.unwrap_or(0.0)).collect()).collect();
        }
    }

    /// Scales the coordinate residual so that the reconstructions, drawn through this model,
    /// move as much as the real windows (median step): the residual of real minus
    /// reconstruction also holds the reconstruction's slow errors, which add to the step
    /// when drawn as a persistent process. Two multiplicative corrections, on training data.
    fn match_step(&mut self, real: &[f32], reconstructed: &[f32]) {
        let target = WindowSummary::of(real).median_step;
        for round in 0..2u64 {
            let mut drawn = reconstructed.to_vec();
            self.apply(&mut drawn, 0x57E9 + round);
            let got = WindowSummary::of(&drawn).median_step;
            if !(got > 0.0 && target > 0.0) {
                return;
            }
            let k = target / got;
            if self.residual_windows.is_empty() {
                self.coordinates.sd.iter_mut().for_each(|sd| *sd *= k);
            } else {
                // A decoder with step latents already moves: its reconstructions' own motion and
                // a real residual, drawn apart, add up to more than the real step.
                self.residual_windows.iter_mut().flatten().for_each(|r| *r *= k);
            }
        }
    }

    /// Turns decoded means `windows` (`[n * 15 * 59]`, as [`crate::Rvae::generate`] gives them)
    /// into draws, in place, seeded. Labels are left as they are.
    pub fn apply(&self, windows: &mut [f32], seed: u64) {
        let mut rng = SplitMix64::new(seed ^ 0x0B5E_2FED);
        let parts = self.parts;
        for win in windows.chunks_exact_mut(RVAE_WINDOW) {
            let frame = |t: usize| t * RVAE_FRAME;
            let still = |d: usize| vec![vec![0f32; d]; WINDOW_LEN];
            // With bootstrap, one real window's residuals: its coordinates and, with confidences
            // drawn, its confidence logits.
            let real_window = (!self.residual_windows.is_empty()).then(|| rng.below(self.residual_windows.len()));
            let rows = |v: &[f32], d: usize| -> Vec<Vec<f32>> { v.chunks_exact(d).map(<[f32]>::to_vec).collect() };
            let dc = match (parts.coordinates, real_window) {
                (true, Some(i)) => rows(&self.residual_windows[i], 2 * KEYPOINTS),
                (true, None) => self.coordinates.draw(WINDOW_LEN, &mut rng),
                (false, _) => still(2 * KEYPOINTS),
            };
            // The confidences' residuals (copula or logit): the real window's, else an AR(1)'s.
            let dl = match (parts.confidences, real_window.and_then(|i| self.residual_logit_windows.get(i)), &self.confidence_scores) {
                (true, Some(l), _) => rows(l, KEYPOINTS),
                (true, None, Some(scores)) => scores.draw(WINDOW_LEN, &mut rng),
                (true, None, None) => self.logits.draw(WINDOW_LEN, &mut rng),
                (false, ..) => still(KEYPOINTS),
            };
            for (k, m) in self.keypoints.iter().enumerate() {
                let (u, v, c) = (3 * k, 3 * k + 1, 3 * k + 2);
                let p: Vec<f32> = (0..WINDOW_LEN).map(|t| m.lost_probability(win[frame(t) + c])).collect();
                let marginal = self.confidence_marginals.get(k).and_then(Option::as_ref).filter(|_| parts.confidences);
                let lost = if parts.lost { m.lost_persistence.draw(&p, &mut rng) } else { vec![false; WINDOW_LEN] };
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
                    win[f + u] += dc[t][2 * k];
                    win[f + v] += dc[t][2 * k + 1];
                    if parts.confidences {
                        win[f + c] = match marginal {
                            Some(cm) => cm.draw(win[f + c], dl[t][k]),
                            None => sigmoid(logit(win[f + c]) + dl[t][k]),
                        };
                    }
                }
            }
            if parts.face || parts.emotion {
                let no_face = if parts.face {
                    self.no_face_persistence.draw(&[self.no_face_share; WINDOW_LEN], &mut rng)
                } else {
                    vec![false; WINDOW_LEN]
                };
                let de = if parts.emotion { self.emotion.draw(WINDOW_LEN, &mut rng) } else { vec![vec![0f32; EMOTIONS]; WINDOW_LEN] };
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
                    let logs: Vec<f32> = emo.iter().enumerate().map(|(e, &x)| (x + 1e-4).ln() + de[t][e]).collect();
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
        draws_have_the_real_summary(SamplerParts::ALL);
    }

    #[test]
    fn draws_with_bootstrapped_residuals_have_the_real_windows_summary() {
        draws_have_the_real_summary(SamplerParts { bootstrap: true, ..SamplerParts::ALL });
    }

    #[test]
    fn draws_with_confidence_marginals_have_the_real_windows_summary() {
        draws_have_the_real_summary(SamplerParts { confidence_marginals: true, ..SamplerParts::ALL });
    }

    #[test]
    fn draws_with_bootstrapped_residuals_and_confidence_marginals_have_the_real_windows_summary() {
        draws_have_the_real_summary(SamplerParts { bootstrap: true, confidence_marginals: true, ..SamplerParts::ALL });
    }

    fn draws_have_the_real_summary(parts: SamplerParts) {
        let real = real_like(2000, 1);
        let means = means_of(&real);
        let sampler = ObservationSampler::fit(&real, &means, parts).unwrap();
        assert_eq!(sampler.residual_windows.is_empty(), !parts.bootstrap);
        // With confidences too, one real window's confidence residuals beside each coordinate one.
        let logit_windows = if parts.bootstrap && parts.confidences { sampler.residual_windows.len() } else { 0 };
        assert_eq!(sampler.residual_logit_windows.len(), logit_windows);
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
        // Keypoint 0's losses come in runs, as the real ones (P(lost | lost before) = 2/3).
        let stay = |v: &[f32]| {
            let (mut was, mut kept) = (0usize, 0usize);
            for w in v.chunks_exact(RVAE_WINDOW) {
                for t in 1..WINDOW_LEN {
                    if w[(t - 1) * RVAE_FRAME + 2] < LOST_CONFIDENCE {
                        was += 1;
                        kept += usize::from(w[t * RVAE_FRAME + 2] < LOST_CONFIDENCE);
                    }
                }
            }
            kept as f64 / was.max(1) as f64
        };
        assert!((stay(&drawn) - stay(&real)).abs() < 0.15, "runs: drawn {} real {}", stay(&drawn), stay(&real));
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
    fn matched_bootstrapped_residuals_over_moving_means_keep_the_real_step() {
        // Means that already move (as a decoder with step latents draws them): each value its
        // own walk, at 0.6 of the real one's pace. Real residual sequences (real minus those
        // means) added as they are move about 1.3 times too much; matched, the draws keep the
        // real step.
        let real = real_like(2000, 2);
        let mut rng = SplitMix64::new(5);
        let mut moving = means_of(&real);
        for w in moving.chunks_exact_mut(RVAE_WINDOW) {
            let mut walk = [0f32; POSE_DIMS];
            for t in 0..WINDOW_LEN {
                for (j, x) in walk.iter_mut().enumerate().filter(|(j, _)| j % 3 != 2) {
                    *x += 0.03 * rng.normal() as f32;
                    w[t * RVAE_FRAME + j] += *x;
                }
            }
        }
        let step_of = |parts: SamplerParts| {
            let sampler = ObservationSampler::fit(&real, &moving, parts).unwrap();
            let mut drawn = moving.clone();
            sampler.apply(&mut drawn, 3);
            WindowSummary::of(&drawn).median_step
        };
        let bootstrap = SamplerParts { bootstrap: true, ..SamplerParts::ALL };
        let (r, plain, matched) =
            (WindowSummary::of(&real).median_step, step_of(bootstrap), step_of(SamplerParts { match_step: true, ..bootstrap }));
        assert!(plain > 1.2 * r, "unmatched {plain} against real {r}");
        assert!((matched - r).abs() <= 0.2 * r, "matched {matched} against real {r}");
    }

    #[test]
    fn confidence_marginals_draw_the_real_distribution_and_its_persistence() {
        // Real seen confidences skewed towards 1 with a long low tail, persistent in time (an
        // AR(1) of 0.8 under a monotone map); the decoder's means their window mean, whose low
        // tail is far too high.
        let mut real = real_like(2000, 4);
        let mut rng = SplitMix64::new(9);
        for w in real.chunks_exact_mut(RVAE_WINDOW) {
            for k in 1..KEYPOINTS {
                let mut a = rng.normal();
                for t in 0..WINDOW_LEN {
                    w[t * RVAE_FRAME + 3 * k + 2] = (1.0 - 0.6 * normal_cdf(a).powi(4)) as f32;
                    a = 0.8 * a + 0.6 * rng.normal();
                }
            }
        }
        let means = means_of(&real);
        let sampler = ObservationSampler::fit(&real, &means, SamplerParts { confidence_marginals: true, ..SamplerParts::ALL }).unwrap();
        assert!(sampler.residual_logit_windows.is_empty() && sampler.confidence_scores.is_some());
        let rho = sampler.confidence_marginals[1].as_ref().map_or(0.0, |m| m.rho);
        assert!(rho > 0.3 && rho < 0.99, "rho {rho}");
        let mut drawn = means.clone();
        sampler.apply(&mut drawn, 11);
        // Keypoints 1.. are never lost, so every value is a seen confidence.
        let series = |v: &[f32]| -> Vec<Vec<f32>> {
            v.chunks_exact(RVAE_WINDOW)
                .flat_map(|w| (1..KEYPOINTS).map(move |k| (0..WINDOW_LEN).map(|t| w[t * RVAE_FRAME + 3 * k + 2]).collect()))
                .collect()
        };
        let quantile = |v: &[f32], p: f64| {
            let mut all: Vec<f32> = series(v).concat();
            all.sort_by(f32::total_cmp);
            all[((all.len() - 1) as f64 * p) as usize]
        };
        let lag1 = |v: &[f32]| {
            let pairs: Vec<(f64, f64)> =
                series(v).iter().flat_map(|s| s.windows(2).map(|p| (f64::from(p[0]), f64::from(p[1]))).collect::<Vec<_>>()).collect();
            let n = pairs.len() as f64;
            let (ma, mb) = pairs.iter().fold((0.0, 0.0), |(a, b), (x, y)| (a + x / n, b + y / n));
            let (sab, saa, sbb) = pairs
                .iter()
                .fold((0.0, 0.0, 0.0), |(p, q, r), (x, y)| (p + (x - ma) * (y - mb), q + (x - ma).powi(2), r + (y - mb).powi(2)));
            sab / (saa * sbb).sqrt()
        };
        for p in [0.1, 0.5, 0.9] {
            let (r, d) = (quantile(&real, p), quantile(&drawn, p));
            assert!((r - d).abs() < 0.02, "quantile {p}: real {r}, drawn {d}");
        }
        // The means alone miss the low tail; the draws never go below the lowest real value.
        assert!(quantile(&means, 0.1) - quantile(&real, 0.1) > 0.05);
        assert!(quantile(&drawn, 0.0) >= quantile(&real, 0.0) - 1e-6);
        let (r, d) = (lag1(&real), lag1(&drawn));
        assert!((r - d).abs() < 0.1, "lag-1 correlation: real {r}, drawn {d}");
    }

    #[test]
    fn quantile_tables_rank_and_invert() {
        let q = Quantiles::of((0..1000).map(|i| i as f32 / 999.0).collect()).unwrap();
        assert_eq!(q.0.len(), QUANTILES);
        assert!((q.rank(0.25) - 0.25).abs() < 1e-3 && q.rank(-1.0) == 0.0 && q.rank(2.0) == 1.0);
        assert!((q.value(0.75) - 0.75).abs() < 1e-3);
        // Ties: a value shared by half the points ranks at the top of its run.
        let tied = Quantiles::of([vec![1.0; 500], (0..500).map(|i| i as f32 / 1000.0).collect()].concat()).unwrap();
        assert!(tied.rank(1.0) == 1.0 && tied.value(0.9) == 1.0 && tied.value(0.25) < 0.5);
        // Its score spans the run's ranks (0.5-1.0, kept off 1 by half a step) as the unit goes.
        let (low, high) = (tied.score(1.0, 0.0), tied.score(1.0, 1.0));
        assert!((low - 0.0).abs() < 0.02 && high > 2.5, "{low} {high}");
        assert!(Quantiles::of(Vec::new()).is_none());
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
