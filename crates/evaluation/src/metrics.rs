//! The paper's metrics (section V.C): macro-F1, balanced accuracy and AUROC, at frame and window
//! level, and the window rule (p > tau for at least 7 consecutive frames).

use beckon_features::WINDOW_POSITIVE_MIN;
use serde::{Deserialize, Serialize};

/// Counts of a binary decision.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Confusion {
    /// Positives called positive.
    pub tp: usize,
    /// Negatives called positive.
    pub fp: usize,
    /// Negatives called negative.
    pub tn: usize,
    /// Positives called negative.
    pub fn_: usize,
}

impl Confusion {
    /// Counts `predicted` against `truth`.
    pub fn of(predicted: impl IntoIterator<Item = bool>, truth: impl IntoIterator<Item = bool>) -> Self {
        let mut c = Confusion::default();
        for (p, t) in predicted.into_iter().zip(truth) {
            match (p, t) {
                (true, true) => c.tp += 1,
                (true, false) => c.fp += 1,
                (false, false) => c.tn += 1,
                (false, true) => c.fn_ += 1,
            }
        }
        c
    }

    /// Adds another confusion's counts.
    pub fn add(&mut self, o: &Confusion) {
        self.tp += o.tp;
        self.fp += o.fp;
        self.tn += o.tn;
        self.fn_ += o.fn_;
    }

    /// Unweighted mean of the two classes' F1; a class with no true and no predicted members
    /// scores 0 (scikit-learn's `zero_division=0`).
    pub fn macro_f1(&self) -> f64 {
        let f1 = |tp: usize, fp: usize, fn_: usize| {
            let d = 2 * tp + fp + fn_;
            if d == 0 {
                0.0
            } else {
                2.0 * tp as f64 / d as f64
            }
        };
        0.5 * (f1(self.tp, self.fp, self.fn_) + f1(self.tn, self.fn_, self.fp))
    }

    /// Mean of the recalls of the classes present (scikit-learn's `balanced_accuracy_score`).
    pub fn balanced_accuracy(&self) -> f64 {
        let mut recalls = Vec::new();
        if self.tp + self.fn_ > 0 {
            recalls.push(self.tp as f64 / (self.tp + self.fn_) as f64);
        }
        if self.tn + self.fp > 0 {
            recalls.push(self.tn as f64 / (self.tn + self.fp) as f64);
        }
        if recalls.is_empty() {
            0.0
        } else {
            recalls.iter().sum::<f64>() / recalls.len() as f64
        }
    }

    /// Precision of the positive class (0 when nothing is called positive).
    pub fn precision(&self) -> f64 {
        if self.tp + self.fp == 0 {
            0.0
        } else {
            self.tp as f64 / (self.tp + self.fp) as f64
        }
    }

    /// Share of decisions that were right (0 with no decisions).
    pub fn accuracy(&self) -> f64 {
        let n = self.tp + self.fp + self.tn + self.fn_;
        if n == 0 {
            0.0
        } else {
            (self.tp + self.tn) as f64 / n as f64
        }
    }

    /// F1 of the positive class (0 when it has no true and no predicted members).
    pub fn f1(&self) -> f64 {
        let d = 2 * self.tp + self.fp + self.fn_;
        if d == 0 {
            0.0
        } else {
            2.0 * self.tp as f64 / d as f64
        }
    }

    /// Recall of the positive class (0 when there are no positives).
    pub fn recall(&self) -> f64 {
        if self.tp + self.fn_ == 0 {
            0.0
        } else {
            self.tp as f64 / (self.tp + self.fn_) as f64
        }
    }
}

/// Area under the ROC curve by the rank-sum (Mann-Whitney) statistic, ties counted half.
/// `None` when only one class is present, or when a score is NaN or infinite (no rank is
/// meaningful then: NaN sorted last once passed for a perfect 1.0).
pub fn auroc(scores: &[f32], truth: &[bool]) -> Option<f64> {
    let n = scores.len().min(truth.len());
    if scores[..n].iter().any(|s| !s.is_finite()) {
        return None;
    }
    let positives = truth[..n].iter().filter(|&&t| t).count();
    let negatives = n - positives;
    if positives == 0 || negatives == 0 {
        return None;
    }
    let mut idx: Vec<usize> = (0..n).collect();
    idx.sort_by(|&a, &b| scores[a].total_cmp(&scores[b]));
    // Average 1-based ranks over runs of equal scores.
    let mut rank_sum_pos = 0.0;
    let mut i = 0;
    while i < n {
        let mut j = i;
        while j + 1 < n && scores[idx[j + 1]] == scores[idx[i]] {
            j += 1;
        }
        let avg_rank = (i + j) as f64 / 2.0 + 1.0;
        rank_sum_pos += avg_rank * idx[i..=j].iter().filter(|&&k| truth[k]).count() as f64;
        i = j + 1;
    }
    let p = positives as f64;
    Some((rank_sum_pos - p * (p + 1.0) / 2.0) / (p * negatives as f64))
}

/// The window's score: the largest tau at which "p > tau for >= 7 consecutive frames" can fire,
/// i.e. the maximum over 7-frame runs of the run's minimum probability.
pub fn window_score(frame_probabilities: &[f32]) -> f32 {
    frame_probabilities
        .windows(WINDOW_POSITIVE_MIN)
        .map(|run| run.iter().copied().fold(f32::INFINITY, f32::min))
        .fold(f32::NEG_INFINITY, f32::max)
}

/// The three metrics of one level.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LevelMetrics {
    /// Macro-F1 at tau.
    pub macro_f1: f64,
    /// Balanced accuracy at tau.
    pub bal_acc: f64,
    /// AUROC over the scores (NaN when a fold has one class only).
    pub auroc: f64,
    /// The confusion at tau.
    pub confusion: Confusion,
}

/// Metrics of scores against truth, a score above `tau` calling positive.
pub fn level_metrics(scores: &[f32], truth: &[bool], tau: f32) -> LevelMetrics {
    let confusion = Confusion::of(scores.iter().map(|&s| s > tau), truth.iter().copied());
    LevelMetrics {
        macro_f1: confusion.macro_f1(),
        bal_acc: confusion.balanced_accuracy(),
        auroc: auroc(scores, truth).unwrap_or(f64::NAN),
        confusion,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn auroc_is_not_computed_over_non_finite_scores() {
        let truth = [false, true, false, true];
        assert_eq!(auroc(&[0.1, 0.9, 0.2, 0.8], &truth), Some(1.0));
        // NaN sorts last: it once gave a model of NaN scores a perfect 1.0.
        assert_eq!(auroc(&[0.1, f32::NAN, 0.2, f32::NAN], &truth), None);
        assert_eq!(auroc(&[0.1, 0.9, f32::INFINITY, 0.8], &truth), None);
    }

    #[test]
    fn hand_worked_confusion() {
        // truth 1 1 1 0 0 0 0 0; predicted 1 1 0 1 0 0 0 0:
        // tp 2, fn 1, fp 1, tn 4. F1+ = 4/6, F1- = 8/10 -> macro 0.7333; recalls 2/3, 4/5 -> 0.7333.
        let truth = [true, true, true, false, false, false, false, false];
        let pred = [true, true, false, true, false, false, false, false];
        let c = Confusion::of(pred, truth);
        assert_eq!(c, Confusion { tp: 2, fp: 1, tn: 4, fn_: 1 });
        assert!((c.macro_f1() - (4.0 / 6.0 + 0.8) / 2.0).abs() < 1e-12);
        assert!((c.balanced_accuracy() - (2.0 / 3.0 + 0.8) / 2.0).abs() < 1e-12);
    }

    #[test]
    fn hand_worked_auroc() {
        // Positives 0.9, 0.4; negatives 0.5, 0.1: pairs won 3 of 4 -> 0.75.
        assert_eq!(auroc(&[0.9, 0.5, 0.4, 0.1], &[true, false, true, false]), Some(0.75));
        // A tie between a positive and a negative counts half: (1 + 0.5) / 2.
        assert_eq!(auroc(&[0.7, 0.7, 0.2], &[true, false, false]), Some(0.75));
        assert_eq!(auroc(&[0.1, 0.2], &[true, true]), None);
    }

    #[test]
    fn hand_worked_window_score() {
        // 7 consecutive frames above 0.6 exist (indices 3..=9, min 0.61); none above 0.7 for 7.
        let p = [0.1, 0.9, 0.2, 0.8, 0.61, 0.9, 0.95, 0.7, 0.8, 0.75, 0.3, 0.9, 0.9, 0.9, 0.9];
        assert_eq!(window_score(&p), 0.61);
        assert!(window_score(&p) > 0.6 && window_score(&p) <= 0.61);
        assert_eq!(window_score(&[0.5; 15]), 0.5);
    }
}
