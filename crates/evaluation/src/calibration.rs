//! Calibration: expected calibration error with its reliability bins, and temperature scaling
//! (Guo et al. 2017) fitted on validation sessions. A temperature T rescales the model's logit:
//! p' = sigmoid(logit(p) / T); it keeps every ranking (AUROC is unchanged) and moves
//! probabilities toward what they claim.

use serde::{Deserialize, Serialize};

/// Bins of the expected calibration error.
pub const ECE_BINS: usize = 15;

/// One reliability bin: `[lo, hi)` of predicted probability.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ReliabilityBin {
    /// Lower edge.
    pub lo: f64,
    /// Upper edge.
    pub hi: f64,
    /// Frames in the bin.
    pub count: usize,
    /// Their mean predicted probability.
    pub mean_predicted: f64,
    /// The share of them that are intent.
    pub observed: f64,
}

/// Reliability bins of `scores` (probability, truth), `bins` equal-width bins over [0, 1]
/// (1.0 falls in the last).
pub fn reliability(scores: &[(f32, bool)], bins: usize) -> Vec<ReliabilityBin> {
    let mut acc = vec![(0usize, 0f64, 0usize); bins];
    for &(p, t) in scores {
        let b = ((f64::from(p) * bins as f64) as usize).min(bins - 1);
        acc[b].0 += 1;
        acc[b].1 += f64::from(p);
        acc[b].2 += usize::from(t);
    }
    acc.iter()
        .enumerate()
        .map(|(i, &(count, sum, pos))| ReliabilityBin {
            lo: i as f64 / bins as f64,
            hi: (i + 1) as f64 / bins as f64,
            count,
            mean_predicted: if count > 0 { sum / count as f64 } else { f64::NAN },
            observed: if count > 0 { pos as f64 / count as f64 } else { f64::NAN },
        })
        .collect()
}

/// Expected calibration error: the count-weighted mean |observed - predicted| over the bins;
/// NaN without scores.
pub fn ece(scores: &[(f32, bool)], bins: usize) -> f64 {
    if scores.is_empty() {
        return f64::NAN;
    }
    let n = scores.len() as f64;
    reliability(scores, bins).iter().filter(|b| b.count > 0).map(|b| b.count as f64 / n * (b.observed - b.mean_predicted).abs()).sum()
}

fn logit(p: f32) -> f64 {
    let p = f64::from(p).clamp(1e-7, 1.0 - 1e-7);
    (p / (1.0 - p)).ln()
}

/// `p` with its logit divided by `temperature` (the streamer's own function, so evaluation and
/// the robot calibrate alike).
pub fn apply_temperature(p: f32, temperature: f64) -> f32 {
    beckon_models::temperature_scaled(p, temperature)
}

fn nll(scores: &[(f32, bool)], temperature: f64) -> f64 {
    scores
        .iter()
        .map(|&(p, t)| {
            let z = logit(p) / temperature;
            // -log sigmoid(z) for intent, -log sigmoid(-z) otherwise, written stably.
            let s = if t { -z } else { z };
            s.max(0.0) + (-s.abs()).exp().ln_1p()
        })
        .sum::<f64>()
        / scores.len().max(1) as f64
}

/// The temperature minimising the negative log-likelihood of `scores`: a golden-section search
/// over log T in [-3, 3] (T from 0.05 to 20). 1 without scores.
pub fn fit_temperature(scores: &[(f32, bool)]) -> f64 {
    if scores.is_empty() {
        return 1.0;
    }
    let f = |log_t: f64| nll(scores, log_t.exp());
    let (mut a, mut b) = (-3.0f64, 3.0f64);
    let g = (5f64.sqrt() - 1.0) / 2.0;
    let (mut c, mut d) = (b - g * (b - a), a + g * (b - a));
    for _ in 0..80 {
        if f(c) < f(d) {
            b = d;
        } else {
            a = c;
        }
        c = b - g * (b - a);
        d = a + g * (b - a);
    }
    ((a + b) / 2.0).exp()
}

#[cfg(test)]
mod tests {
    use super::*;
    use beckon_models::SplitMix64;

    #[test]
    fn ece_by_hand() {
        // Two bins used: 0.1 x 4 with one positive (observed 0.25), 0.9 x 4 with three (0.75).
        let s: Vec<(f32, bool)> =
            [(0.1, true), (0.1, false), (0.1, false), (0.1, false), (0.9, true), (0.9, true), (0.9, true), (0.9, false)].to_vec();
        assert!((ece(&s, 15) - 0.15).abs() < 1e-6);
        let perfect: Vec<(f32, bool)> = (0..10).map(|i| (0.5, i % 2 == 0)).collect();
        assert!(ece(&perfect, 15).abs() < 1e-9);
        assert!(ece(&[], 15).is_nan());
        assert_eq!(reliability(&[(1.0, true)], 15)[14].count, 1, "1.0 falls in the last bin");
    }

    /// Labels drawn from sigmoid(z), the model reporting sigmoid(2.5 z): an over-confident model
    /// whose temperature is 2.5. The fit finds it, and calibrated scores have a small ECE.
    #[test]
    fn a_known_temperature_is_recovered() {
        let mut rng = SplitMix64::new(12);
        let scores: Vec<(f32, bool)> = (0..20_000)
            .map(|_| {
                let z = 2.0 * rng.normal();
                let truth = (rng.below(1_000_000) as f64 / 1e6) < 1.0 / (1.0 + (-z).exp());
                ((1.0 / (1.0 + (-2.5 * z).exp())) as f32, truth)
            })
            .collect();
        let t = fit_temperature(&scores);
        assert!((t - 2.5).abs() < 0.15, "fitted temperature {t}");
        let calibrated: Vec<(f32, bool)> = scores.iter().map(|&(p, y)| (apply_temperature(p, t), y)).collect();
        assert!(
            ece(&calibrated, ECE_BINS) < 0.02 && ece(&scores, ECE_BINS) > 0.05,
            "{} -> {}",
            ece(&scores, ECE_BINS),
            ece(&calibrated, ECE_BINS)
        );
        assert!((apply_temperature(0.3, 1.0) - 0.3).abs() < 1e-6);
    }
}
