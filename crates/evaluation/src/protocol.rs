//! One train/test split run end to end, and the paper's protocols built from it (section V.B):
//! cross-subject k-fold by session, and cross-scene.
//!
//! Everything fitted — the standardiser, the model, a tuned threshold — sees the training
//! sequences of its split only. The test side is scored on every frame: a frame's probability is
//! the model's output for it as the last frame of its 15-frame window (what the live system
//! knows at that moment), so the first 14 frames of each track have no score.

use std::time::Instant;

use beckon_features::{batch, windows, FeatureSet, Standardiser, TrackSequence, WINDOW_LEN};
use beckon_models::{
    rebalance, rvae_windows, train_from, train_rvae, Arch, EpochStats, Rebalance, RvaeConfig, RvaeEpoch, RvaeTrainConfig, TemporalConfig,
    TemporalModel, TrainConfig,
};
use serde::{Deserialize, Serialize};

use crate::folds::{stratified_group_k_fold, ClassCounts};
use crate::metrics::{level_metrics, window_score, LevelMetrics};
use crate::EvalError;
// The scoring of windows, where it was (paths used by the binary and tests).
pub use crate::scoring::scores;

/// What to train and how to score it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExperimentConfig {
    /// Backbone.
    pub arch: Arch,
    /// Which features the model reads.
    pub features: FeatureSet,
    /// Model sizes.
    pub model: TemporalConfig,
    /// Optimiser settings.
    pub train: TrainConfig,
    /// Step between training windows (1 = every window, the paper's setting).
    pub train_stride: usize,
    /// Decision threshold when not tuned.
    pub tau: f32,
    /// Pick tau on a validation split of the training sequences (max frame macro-F1).
    pub tune_threshold: bool,
    /// Share of training sessions held out for validation (early stopping, tuning); 0 for none.
    pub validation_share: f64,
    /// MINT-RVAE rebalancing of the training windows, fitted on them alone.
    #[serde(default)]
    pub augment: Option<AugmentConfig>,
    /// Stress tests: the test side scored again under each (the model is not retrained).
    #[serde(default)]
    pub stress: Vec<crate::stress::Stress>,
    /// Fit a temperature on the validation sessions and score calibrated probabilities.
    #[serde(default)]
    pub calibrate: bool,
    /// Choose the engagement rule (tau, frames to engage, release) on the validation sessions
    /// by their trial outcome ([`crate::rule_trials::tune_rule`]).
    #[serde(default)]
    pub tune_rule: bool,
    /// With `tune_rule`: the candidates include approach gates
    /// ([`crate::rule_trials::gate_grid`]), so the rule may also ask where the person goes.
    #[serde(default)]
    pub tune_gate: bool,
    /// How the rule's candidates are ranked on the validation sessions (with `tune_rule`).
    #[serde(default, skip_serializing_if = "is_default_ranking")]
    pub rule_ranking: crate::rule_trials::RuleRanking,
    /// Training-time remedies against another perception stack (beyond the paper).
    #[serde(default)]
    pub remedies: Vec<crate::stress::Remedy>,
    /// Beyond the paper: this share of the training tracks (seeded) mirrored left to right
    /// ([`crate::stress::mirror`]); 0 for none.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub mirror_share: f64,
    /// Mask keypoints below this confidence to the box centre (see
    /// [`Standardiser::mask_below`]); stored with the standardiser, so `run` does the same.
    #[serde(default)]
    pub mask_below: Option<f32>,
    /// Beyond the paper: the training windows of these sessions count this many times each
    /// epoch (a few sessions of a robot's own camera among many of another; see
    /// [`repeats_for_shares`]). Sessions not named count once.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub repeat_sessions: std::collections::BTreeMap<String, usize>,
    /// Beyond the paper: fit the standardiser on these training sessions only (`None`: on every
    /// training session); validation sessions never.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub standardise_sessions: Option<Vec<String>>,
    /// Beyond the paper: train and validate on the sessions as cameras at these rates (frames
    /// per second) deliver them from the data's own rate, each rate a copy of every sequence
    /// (empty: the data as recorded). What makes one model serve cameras from 5 to 30 fps.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub camera_rates: Vec<u16>,
    /// How the runtime will step the model, which the training windows follow (`None`: the
    /// clock, at `rate_hz`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stepping: Option<beckon_models::Stepping>,
    /// The data's frame rate, and with the clock its steps per second (`None`: the release's).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rate_hz: Option<f64>,
    /// Beyond the paper: train on labels whose intent onsets come this many seconds earlier
    /// ([`TrackSequence::with_label_lead`]); validation and test keep the labels as they are.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label_lead_s: Option<f64>,
    /// Beyond the paper: when a track's first probability comes (scored, tuned and calibrated
    /// as the runtime will give it).
    #[serde(default, skip_serializing_if = "is_default_first")]
    pub first_probability: beckon_models::FirstProbability,
}

fn is_default_first(f: &beckon_models::FirstProbability) -> bool {
    *f == beckon_models::FirstProbability::default()
}

/// Serde's test for a share left at zero (kept out of reports, so older ones read the same).
fn is_zero(x: &f64) -> bool {
    *x == 0.0
}

fn is_default_ranking(r: &crate::rule_trials::RuleRanking) -> bool {
    *r == crate::rule_trials::RuleRanking::default()
}

impl ExperimentConfig {
    /// How the runtime feeds a model of this configuration.
    pub fn feed(&self) -> crate::stress::Feed {
        crate::stress::Feed {
            stepping: self.stepping.unwrap_or(beckon_models::Stepping::Clock),
            rate_hz: self.rate_hz.unwrap_or(beckon_core::time::RELEASE_RATE_HZ),
            first: self.first_probability,
        }
    }
}

/// `sequences` as cameras at each of `rates` deliver them to a model fed as `feed` (one copy
/// per rate, each camera's first frame at a phase drawn from `seed` per sequence and rate);
/// with `tag`, each copy's session id gets `@Nfps`, so that trials count each copy as a
/// session of its own. No rates: the sequences as they are.
pub fn at_camera_rates(sequences: &[TrackSequence], rates: &[u16], feed: crate::stress::Feed, seed: u64, tag: bool) -> Vec<TrackSequence> {
    if rates.is_empty() {
        return sequences.to_vec();
    }
    let mut rng = beckon_models::SplitMix64::new(seed ^ 0x0CA3_E7A5);
    let mut out = Vec::with_capacity(sequences.len() * rates.len());
    for &fps in rates {
        let period = 1.0 / f64::from(fps.max(1));
        for s in sequences {
            let phase = rng.open_unit() * period;
            let mut copy = crate::stress::as_camera_feeds(std::slice::from_ref(s), f64::from(fps), phase, feed);
            for c in &mut copy {
                if tag {
                    c.session = format!("{}@{fps}fps", c.session);
                }
            }
            out.extend(copy);
        }
    }
    out
}

/// Where a fine-tuning starts: a model and what was fitted with it (its standardiser,
/// threshold, temperature and rule are kept unless the configuration refits or tunes them).
#[derive(Debug, Clone, Copy)]
pub struct Init<'a> {
    /// The model and what it scores with (same backbone, sizes and features as the
    /// configuration).
    pub from: Scorer<'a>,
    /// Fit a new standardiser on the new training sessions instead of keeping its own.
    pub refit_standardiser: bool,
}

impl<'a> Init<'a> {
    /// Fine-tuning from a model just fitted, keeping everything fitted with it.
    pub fn of_fitted(fitted: &'a Fitted, features: FeatureSet) -> Self {
        Self { from: Scorer::of_fitted(fitted, features), refit_standardiser: false }
    }

    /// Fine-tuning from `c`, after checking that `cfg` trains the same model: one line naming
    /// both when not.
    pub fn of(c: &'a beckon_models::Checkpoint, cfg: &ExperimentConfig, refit_standardiser: bool) -> Result<Self, EvalError> {
        let (h, m) = (&c.header, &cfg.model);
        let describe = |arch: Arch, f: FeatureSet, t: &TemporalConfig| {
            format!("{}/{} hidden {} ff {} heads {}", arch.name(), f.name(), t.d_hidden, t.d_ff, t.n_heads)
        };
        let same = h.model.arch == m.arch
            && h.features == cfg.features
            && h.model.d_hidden == m.d_hidden
            && h.model.d_input == m.d_input
            && (m.arch != Arch::Transformer || (h.model.d_ff == m.d_ff && h.model.n_heads == m.n_heads));
        if !same {
            return Err(EvalError::Sessions(format!(
                "--init: the checkpoint is {}, the training asked for {}; fine-tuning needs the same backbone, size and features",
                describe(h.model.arch, h.features, &h.model),
                describe(m.arch, cfg.features, m)
            )));
        }
        if m.arch == Arch::Lstm {
            return Err(EvalError::Sessions("--init: fine-tuning starts from a GRU or a Transformer, not an LSTM".into()));
        }
        Ok(Self { from: Scorer::of_checkpoint(c), refit_standardiser })
    }
}

/// Window repeats per session that give each group of sessions about its share of the training
/// windows: `groups` are (sessions, windows they hold, share); the group with the most windows
/// per unit of share counts once, the others are repeated (rounded, at least once).
pub fn repeats_for_shares(groups: &[(Vec<String>, usize, f64)]) -> std::collections::BTreeMap<String, usize> {
    let per_share = |&(_, n, share): &(Vec<String>, usize, f64)| if share > 0.0 { n as f64 / share } else { 0.0 };
    let top = groups.iter().map(per_share).fold(0.0f64, f64::max);
    let mut out = std::collections::BTreeMap::new();
    for g in groups {
        let (sessions, n, share) = (&g.0, g.1, g.2);
        if n == 0 || share <= 0.0 {
            continue;
        }
        let r = ((top * share / n as f64).round() as usize).max(1);
        if r > 1 {
            out.extend(sessions.iter().map(|s| (s.clone(), r)));
        }
    }
    out
}

/// How the RVAE rebalances a split's training windows (paper section IV).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AugmentConfig {
    /// Network sizes.
    pub model: RvaeConfig,
    /// Its training.
    pub train: RvaeTrainConfig,
    /// Add synthetic positive windows until this share of training frames is intent.
    pub target_share: f64,
    /// Most windows drawn from the prior per split.
    pub max_draws: usize,
    /// Beyond the paper: draw each synthetic window through an observation model with these
    /// parts, fitted on the split's training windows and the RVAE's reconstructions of them
    /// (`None`: the decoder's means, as the paper samples).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sampler: Option<beckon_models::rvae_sampler::SamplerParts>,
}

impl ExperimentConfig {
    /// The paper's plain setting for `model` reading `features`: tau 0.5 fixed, no validation
    /// split, no rebalancing, stress, calibration, rule tuning, remedies or mask. Change a
    /// field to turn one on.
    pub fn new(model: TemporalConfig, features: FeatureSet, train: TrainConfig, train_stride: usize) -> Self {
        Self {
            arch: model.arch,
            features,
            model,
            train,
            train_stride,
            tau: 0.5,
            tune_threshold: false,
            validation_share: 0.0,
            augment: None,
            stress: Vec::new(),
            calibrate: false,
            tune_rule: false,
            tune_gate: false,
            rule_ranking: crate::rule_trials::RuleRanking::Trials,
            remedies: Vec::new(),
            mirror_share: 0.0,
            mask_below: None,
            repeat_sessions: std::collections::BTreeMap::new(),
            standardise_sessions: None,
            camera_rates: Vec::new(),
            stepping: None,
            rate_hz: None,
            label_lead_s: None,
            first_probability: beckon_models::FirstProbability::FullWindow,
        }
    }

    /// The configuration key used in reports, e.g. `transformer/multimodal`.
    pub fn key(&self) -> String {
        let rvae = match &self.augment {
            Some(a) if a.sampler.is_some() => "+rvae-drawn",
            Some(_) => "+rvae",
            None => "",
        };
        let robust = if self.remedies.is_empty() { "" } else { "+robust" };
        let masked = if self.mask_below.is_some() { "+mask" } else { "" };
        let mirrored = if self.mirror_share > 0.0 { "+mirror" } else { "" };
        let gated = if self.tune_rule && self.tune_gate { "+gate" } else { "" };
        format!("{}/{}{rvae}{robust}{masked}{mirrored}{gated}", self.arch.name(), self.features.name())
    }

    fn needs_validation(&self) -> bool {
        self.validation_share > 0.0 && (self.tune_threshold || self.train.patience.is_some() || self.calibrate || self.tune_rule)
    }
}

/// One split of a protocol: `(train sessions, test sessions)`.
pub type Split = (Vec<String>, Vec<String>);

/// What one split produced.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SplitOutcome {
    /// Sessions trained on (validation included).
    pub train_sessions: Vec<String>,
    /// Sessions held out for validation.
    pub validation_sessions: Vec<String>,
    /// Sessions tested on.
    pub test_sessions: Vec<String>,
    /// Threshold used.
    pub threshold: f32,
    /// The standardiser fitted on the training side.
    pub standardiser: Standardiser,
    /// What RVAE rebalancing did, when on.
    pub rebalance: Option<Rebalance>,
    /// Final RVAE epoch losses, when on.
    pub rvae_final: Option<RvaeEpoch>,
    /// Sessions whose windows the RVAE was fitted on (the training side only).
    pub rvae_sessions: Vec<String>,
    /// Seconds spent training the RVAE, when on (one fit, shared by the variants of a split).
    pub rvae_seconds: Option<f64>,
    /// Frame-level metrics.
    pub frame: LevelMetrics,
    /// Window-level metrics.
    pub window: LevelMetrics,
    /// Training windows seen per epoch.
    pub train_windows: usize,
    /// Test windows (= scored frames).
    pub test_windows: usize,
    /// The share of the test tracks' steps with a probability ([`TestOutcome::frame_coverage`]).
    #[serde(default)]
    pub frame_coverage: f64,
    /// Frame AUROC at each of [`ANTICIPATION_OFFSETS_S`] from the onset ([`anticipation`]).
    #[serde(default)]
    pub anticipation_auroc: Vec<f64>,
    /// The rules tried on the validation sessions and the one chosen (with `tune_rule`).
    #[serde(default)]
    pub rule_curve: Option<crate::rule_trials::RuleCurve>,
    /// Epochs run and the one kept.
    pub epochs_run: usize,
    /// The epoch whose weights were kept.
    pub kept_epoch: usize,
    /// Seconds of training.
    pub train_seconds: f64,
    /// Every epoch.
    pub history: Vec<EpochStats>,
    /// The same model on the stressed test side, one per configured stress.
    #[serde(default)]
    pub stress: Vec<StressOutcome>,
    /// Expected calibration error (15 bins) of the scored test frames.
    #[serde(default)]
    pub frame_ece: f64,
    /// The temperature the probabilities were scaled by, with `calibrate`.
    #[serde(default)]
    pub temperature: Option<f64>,
    /// The engagement rule the test sessions were played through.
    pub rule: beckon_models::EngagementConfig,
    /// Every test session as an offline trial under `rule`.
    pub session_trials: Vec<crate::rule_trials::SessionTrial>,
    /// Every test track as a trial.
    pub track_trials: Vec<crate::rule_trials::TrackTrial>,
    /// Per scored test frame: probability and label.
    #[serde(skip)]
    pub frame_scores: Vec<(f32, bool)>,
    /// Per test window: score and label.
    #[serde(skip)]
    pub window_scores: Vec<(f32, bool)>,
    /// Per test track with an intent onset: (frames since onset, probability).
    #[serde(skip)]
    pub onset_curves: Vec<Vec<(i64, f32)>>,
}

/// A split's test side scored under one stress.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StressOutcome {
    /// Which.
    pub stress: crate::stress::Stress,
    /// Frame-level metrics at the split's threshold.
    pub frame: LevelMetrics,
    /// Window-level metrics.
    pub window: LevelMetrics,
    /// Offline trials of the stressed test side under the split's rule: share of sessions
    /// right (engaged iff they hold intent).
    #[serde(default)]
    pub trial_accuracy: f64,
    /// Median lag of the first engagement after the labelled onset over sessions with intent
    /// that engaged, in seconds of the frames' times.
    #[serde(default)]
    pub lag_median_s: Option<f64>,
    /// Median lag of the engagements after the onset only, in seconds.
    #[serde(default)]
    pub lag_after_onset_median_s: Option<f64>,
    /// Sessions whose first engagement came at or before the onset.
    #[serde(default)]
    pub engaged_at_or_before_onset: usize,
    /// Disengagements inside labelled interactions, per track with intent.
    #[serde(default)]
    pub flicker_per_interaction: f64,
    /// False engagements per minute of observed no-intent tracks.
    #[serde(default)]
    pub false_engagements_per_min: f64,
}

/// Trial accuracy and median onset lag (in seconds of the frames' times) of session trials.
pub fn trial_facts(trials: &[crate::rule_trials::SessionTrial]) -> (f64, Option<f64>) {
    let right = trials.iter().filter(|t| t.detected == t.interaction).count();
    let accuracy = if trials.is_empty() { f64::NAN } else { right as f64 / trials.len() as f64 };
    let lag = beckon_core::median_of(trials.iter().filter_map(|t| t.lag_s).filter(|l| l.is_finite()).collect());
    (accuracy, lag)
}

/// Stride-1 windows over `seqs` with `model`'s frame scores and window scores.
/// A test side scored: the runtime's per-step probabilities, their frame scores and the
/// window scores.
struct TestScores {
    scored: crate::scoring::Scored,
    frame_scores: Vec<(f32, bool)>,
    window_scores: Vec<(f32, bool)>,
}

fn test_scores(
    model: &TemporalModel,
    seqs: &[TrackSequence],
    st: &Standardiser,
    set: FeatureSet,
    temperature: Option<f64>,
    feed: crate::stress::Feed,
) -> TestScores {
    let scored = crate::scoring::scored(model, seqs, st, set, temperature, feed.first);
    let frame_scores = scored.frame_scores(seqs);
    let window_scores = scored
        .windows
        .iter()
        .enumerate()
        .map(|(i, wr)| {
            (
                window_score(&scored.outputs[i * WINDOW_LEN..(i + 1) * WINDOW_LEN]),
                beckon_features::window_label(&seqs[wr.sequence].labels[wr.start..wr.start + WINDOW_LEN]),
            )
        })
        .collect();
    TestScores { scored, frame_scores, window_scores }
}

fn unzip(v: &[(f32, bool)]) -> (Vec<f32>, Vec<bool>) {
    v.iter().copied().unzip()
}

/// Frame-label counts of each session, in first-seen order.
pub fn session_counts(sequences: &[TrackSequence]) -> Vec<(String, ClassCounts)> {
    let mut out: Vec<(String, ClassCounts)> = Vec::new();
    for s in sequences {
        let i = match out.iter().position(|(id, _)| *id == s.session) {
            Some(i) => i,
            None => {
                out.push((s.session.clone(), [0, 0]));
                out.len() - 1
            }
        };
        for &l in &s.labels {
            out[i].1[usize::from(l)] += 1;
        }
    }
    out
}

/// The training and test sequences of a split; a session on both sides is an error.
pub(crate) fn split_sides(
    sequences: &[TrackSequence],
    train_sessions: &[String],
    test_sessions: &[String],
) -> Result<(Vec<TrackSequence>, Vec<TrackSequence>), EvalError> {
    if let Some(s) = train_sessions.iter().find(|s| test_sessions.contains(s)) {
        return Err(EvalError::Leak(s.clone()));
    }
    Ok((subset(sequences, train_sessions), subset(sequences, test_sessions)))
}

/// The sequences of `sessions`, in the order of `sequences`.
pub(crate) fn subset(sequences: &[TrackSequence], sessions: &[String]) -> Vec<TrackSequence> {
    sequences.iter().filter(|s| sessions.contains(&s.session)).cloned().collect()
}

/// Threshold maximising frame macro-F1 on a grid 0.05..=0.95.
pub fn tune_threshold(frame_scores: &[(f32, bool)]) -> f32 {
    let (s, t): (Vec<f32>, Vec<bool>) = frame_scores.iter().copied().unzip();
    let mut best = (f64::NEG_INFINITY, 0.5f32);
    for i in 5..=95 {
        let tau = i as f32 / 100.0;
        let f1 = level_metrics(&s, &t, tau).macro_f1;
        if f1 > best.0 + 1e-12 {
            best = (f1, tau);
        }
    }
    best.1
}

/// Each window's last-frame probability with that frame's label: the frame-level scores.
pub fn last_frame_scores(seqs: &[TrackSequence], w: &[beckon_features::WindowRef], p: &[f32]) -> Vec<(f32, bool)> {
    w.iter().enumerate().map(|(i, w)| (p[i * WINDOW_LEN + WINDOW_LEN - 1], seqs[w.sequence].labels[w.start + WINDOW_LEN - 1])).collect()
}

/// About `share` of the sessions of `sequences`, held out for validation: one fold of a
/// stratified group k-fold with k = round(1 / share).
pub fn validation_sessions(sequences: &[TrackSequence], share: f64, seed: u64) -> Vec<String> {
    let counts = session_counts(sequences);
    let k = (1.0 / share).round().max(2.0) as usize;
    let folds = stratified_group_k_fold(&counts.iter().map(|c| c.1).collect::<Vec<_>>(), k, seed ^ 0xA11D);
    counts.iter().zip(&folds).filter(|(_, &f)| f == 0).map(|(c, _)| c.0.clone()).collect()
}

/// A model fitted on some sessions, with everything fitted alongside it.
#[derive(Debug)]
pub struct Fitted {
    /// The trained model (the epoch kept by early stopping, if on).
    pub model: TemporalModel,
    /// Standardiser fitted on the training sessions (validation sessions excluded).
    pub standardiser: Standardiser,
    /// The threshold: tuned on the validation sessions, or the configured tau.
    pub threshold: f32,
    /// Temperature scaling fitted on the validation sessions, with `calibrate`.
    pub temperature: Option<f64>,
    /// The engagement rule chosen on the validation sessions, with `tune_rule`.
    pub tuned_rule: Option<beckon_models::EngagementConfig>,
    /// The rules tried on the validation sessions, with `tune_rule` (`tuned_rule` is its chosen one).
    pub rule_curve: Option<crate::rule_trials::RuleCurve>,
    /// Sessions held out for validation (empty unless tuning or early stopping needs them).
    pub validation_sessions: Vec<String>,
    /// Training windows per epoch (synthetic ones included).
    pub train_windows: usize,
    /// What RVAE rebalancing did, when on.
    pub rebalance: Option<Rebalance>,
    /// Final RVAE epoch losses, when on.
    pub rvae_final: Option<RvaeEpoch>,
    /// Sessions whose windows the RVAE was fitted on.
    pub rvae_sessions: Vec<String>,
    /// Seconds spent training the RVAE, when on (one fit, shared by the variants of a split).
    pub rvae_seconds: Option<f64>,
    /// Every epoch.
    pub history: Vec<EpochStats>,
    /// The epoch whose weights were kept.
    pub kept_epoch: usize,
    /// Seconds of training.
    pub train_seconds: f64,
    /// How the runtime feeds the model.
    pub feed: crate::stress::Feed,
}

impl Fitted {
    /// The checkpoint header of this model as `cfg` trained it, with `training` as its facts:
    /// the one assembly `train` and every protocol use, so every checkpoint carries the same
    /// fields (the rule chosen on validation, the temperature, the rate and stepping it was fed
    /// at, the camera rates it was trained for).
    pub fn header(&self, cfg: &ExperimentConfig, training: serde_json::Value) -> beckon_models::checkpoint::CheckpointHeader {
        let mut header = beckon_models::checkpoint::CheckpointHeader::new(
            cfg.model.clone(),
            cfg.features,
            self.standardiser.clone(),
            self.threshold,
            training,
        );
        header.temperature = self.temperature.map(|t| t as f32);
        header.engagement = self.tuned_rule;
        if let Some(c) = self.rule_curve.as_ref().filter(|c| Some(c.chosen.rule) == self.tuned_rule) {
            header.operating_points = c.front.clone();
            header.operating_point = Some(c.chosen);
        }
        header.rate_hz = Some(self.feed.rate_hz);
        header.stepping = Some(self.feed.stepping);
        header.first_probability = self.feed.first;
        header.camera_rates = cfg.camera_rates.iter().map(|&r| f64::from(r)).collect();
        header
    }
}

/// RVAEs this process has fitted, with what determines each (its windows, network and
/// training, seed included; see [`fitted_rvae`]); the last few only.
type RvaeMemo = std::sync::Mutex<Vec<(u64, beckon_models::Rvae, Vec<RvaeEpoch>)>>;
static FITTED_RVAES: RvaeMemo = std::sync::Mutex::new(Vec::new());
/// Splits whose RVAE is remembered: a 5-fold protocol's, with room to spare.
const RVAES_KEPT: usize = 8;

/// The RVAE `aug` fits on `real` windows, and its epochs: fitted, or — when this process has
/// fitted one on the same windows with the same network and training — that one. Training is
/// seeded, so a second fit would repeat the first: with `--augment rvae,rvae-drawn` both
/// variants of a split draw from one RVAE (the same as fitted apart), fitted once, not twice.
fn fitted_rvae(aug: &AugmentConfig, real: &[f32]) -> Result<(beckon_models::Rvae, Vec<RvaeEpoch>), EvalError> {
    use std::hash::{Hash, Hasher};
    let mut h = std::collections::hash_map::DefaultHasher::new();
    real.len().hash(&mut h);
    real.iter().for_each(|v| v.to_bits().hash(&mut h));
    format!("{:?} {:?}", aug.model, aug.train).hash(&mut h);
    let key = h.finish();
    // A poisoned memo (a panic elsewhere while it was held) is only a lost shortcut: fit again.
    if let Some((_, rvae, history)) = FITTED_RVAES.lock().ok().and_then(|m| m.iter().find(|e| e.0 == key).cloned()) {
        return Ok((rvae, history));
    }
    let (rvae, history) = train_rvae(&aug.model, real, &aug.train, &mut |_| {})?;
    if let Ok(mut m) = FITTED_RVAES.lock() {
        if m.len() >= RVAES_KEPT {
            m.remove(0);
        }
        m.push((key, rvae.clone(), history.clone()));
    }
    Ok((rvae, history))
}

/// The one training path: `beckon train` and every protocol's split call it.
///
/// Validation sessions are held out of `sequences` only when something uses them (threshold
/// tuning or early stopping) and `validation_share > 0`; then the standardiser, the RVAE and
/// the model see the rest alone.
pub fn fit(sequences: &[TrackSequence], cfg: &ExperimentConfig, on_epoch: &mut dyn FnMut(&EpochStats)) -> Result<Fitted, EvalError> {
    fit_from(sequences, cfg, None, on_epoch)
}

/// As [`fit`], continuing from `init` when given (fine-tuning): its standardiser, threshold,
/// temperature and rule are kept unless the configuration refits or tunes them.
pub fn fit_from(
    sequences: &[TrackSequence],
    cfg: &ExperimentConfig,
    init: Option<&Init<'_>>,
    on_epoch: &mut dyn FnMut(&EpochStats),
) -> Result<Fitted, EvalError> {
    let validation_sessions =
        if cfg.needs_validation() { validation_sessions(sequences, cfg.validation_share, cfg.train.seed) } else { Vec::new() };
    let inner: Vec<TrackSequence> = sequences.iter().filter(|s| !validation_sessions.contains(&s.session)).cloned().collect();
    let valid = subset(sequences, &validation_sessions);

    // Fitted on the training side only (and on the sessions named, when some are).
    let st = match init {
        Some(i) if !i.refit_standardiser => i.from.standardiser.clone(),
        _ => {
            let named = |s: &&TrackSequence| cfg.standardise_sessions.as_ref().is_none_or(|n| n.contains(&s.session));
            Standardiser::fit_masked(inner.iter().filter(named).flat_map(|s| &s.features), cfg.mask_below)?
        }
    };
    let inner = if cfg.remedies.is_empty() { inner } else { crate::stress::remedy(&inner, &cfg.remedies, cfg.train.seed) };
    let inner = if cfg.mirror_share > 0.0 { crate::stress::mirror(&inner, cfg.mirror_share, cfg.train.seed) } else { inner };
    let inner = match cfg.label_lead_s {
        Some(lead) => inner.iter().map(|s| s.with_label_lead(lead)).collect(),
        None => inner,
    };
    // As the runtime will see them: from cameras at each rate (or as recorded), stepped as it
    // steps the model. Validation likewise, each rate's copy a session of its own.
    let feed = cfg.feed();
    let inner = at_camera_rates(&inner, &cfg.camera_rates, feed, cfg.train.seed, false);
    let valid = at_camera_rates(&valid, &cfg.camera_rates, feed, cfg.train.seed ^ 0x7A11D, true);
    let mut train_w = windows(&inner, cfg.train_stride);
    if !cfg.repeat_sessions.is_empty() {
        // Repeated in place, so a window's copies stay beside it before the epoch's shuffle.
        train_w = train_w
            .into_iter()
            .flat_map(|w| std::iter::repeat_n(w, cfg.repeat_sessions.get(&inner[w.sequence].session).copied().unwrap_or(1).max(1)))
            .collect();
    }
    if train_w.is_empty() && feed.stepping == beckon_models::Stepping::Clock {
        // Say it in seconds: on a clock, how long a track must be depends on the clock.
        let longest_s = inner.iter().filter_map(|s| Some(s.times_s.last()? - s.times_s.first()?)).fold(0.0f64, f64::max);
        return Err(EvalError::Sessions(format!(
            "no training windows: on the model's {} Hz clock a track needs {:.2} s ({WINDOW_LEN} steps); the longest training track here is {longest_s:.2} s (a faster --clock-hz, or --stepping per-frame, needs less)",
            feed.rate_hz,
            (WINDOW_LEN - 1) as f64 / feed.rate_hz
        )));
    }
    let mut train_b = batch(&inner, &train_w, &st, cfg.features);
    let (mut rebalance_info, mut rvae_final, mut rvae_sessions, mut rvae_seconds) = (None, None, Vec::new(), None);
    if let Some(aug) = &cfg.augment {
        if cfg.features.end() > beckon_features::MULTIMODAL_DIMS {
            return Err(EvalError::Sessions(format!(
                "MINT-RVAE generates the paper's {} values; it cannot rebalance `{}` windows",
                beckon_features::MULTIMODAL_DIMS,
                cfg.features.name()
            )));
        }
        // Fitted on this split's training windows only: the test side never reaches it.
        let full = batch(&inner, &train_w, &st, FeatureSet::Multimodal);
        let real = rvae_windows(&full)?;
        let (rvae, history) = fitted_rvae(aug, &real)?;
        let sampler = match aug.sampler {
            Some(parts) => {
                let reconstructed = beckon_models::rvae_train::reconstructions(&rvae, &real);
                beckon_models::rvae_sampler::ObservationSampler::fit(&real, &reconstructed, parts)
            }
            None => None,
        };
        let seed = aug.train.seed ^ 0x5A3D;
        let (augmented, info) = rebalance(&train_b, cfg.features, &rvae, sampler.as_ref(), aug.target_share, seed, aug.max_draws);
        train_b = augmented;
        rebalance_info = Some(info);
        rvae_final = history.last().cloned();
        rvae_seconds = Some(history.iter().map(|e| e.seconds).sum());
        rvae_sessions = inner.iter().map(|s| s.session.clone()).collect();
        rvae_sessions.dedup();
    }
    let valid_b = (!valid.is_empty()).then(|| batch(&valid, &windows(&valid, 1), &st, cfg.features));
    let started = Instant::now();
    let trained = train_from(&cfg.model, init.map(|i| i.from.model), &train_b, valid_b.as_ref(), &cfg.train, on_epoch)?;
    let train_seconds = started.elapsed().as_secs_f64();

    // Calibrated first, so that a tuned threshold applies to the probabilities the robot sees.
    let valid_scores = (!valid.is_empty() && (cfg.tune_threshold || cfg.calibrate))
        .then(|| crate::scoring::scored(&trained.model, &valid, &st, cfg.features, None, feed.first).frame_scores(&valid));
    let temperature = match valid_scores.as_ref().filter(|_| cfg.calibrate) {
        Some(s) => Some(crate::calibration::fit_temperature(s)),
        None => init.and_then(|i| i.from.temperature),
    };
    let threshold = match (&valid_scores, cfg.tune_threshold) {
        (Some(s), true) => {
            let calibrated: Vec<(f32, bool)> =
                s.iter().map(|&(p, t)| (temperature.map_or(p, |tt| crate::calibration::apply_temperature(p, tt)), t)).collect();
            tune_threshold(&calibrated)
        }
        _ => init.map_or(cfg.tau, |i| i.from.threshold),
    };
    let rule_curve = (cfg.tune_rule && !valid.is_empty()).then(|| {
        let probs = crate::rule_trials::live_probabilities(&trained.model, &valid, &st, cfg.features, temperature, feed.first);
        crate::rule_trials::tune_rule_on_curve(
            &valid,
            &probs,
            beckon_models::EngagementConfig::paper(threshold),
            cfg.tune_gate,
            cfg.rule_ranking,
        )
    });
    let tuned_rule = rule_curve.as_ref().map(|c| c.chosen.rule).or_else(|| init.map(|i| i.from.rule));
    Ok(Fitted {
        model: trained.model,
        standardiser: st,
        threshold,
        temperature,
        tuned_rule,
        rule_curve,
        validation_sessions,
        train_windows: train_b.len(),
        rebalance: rebalance_info,
        rvae_final,
        rvae_sessions,
        rvae_seconds,
        history: trained.history,
        kept_epoch: trained.kept_epoch,
        train_seconds,
        feed,
    })
}

impl Fitted {
    /// The engagement rule for this model: the tuned one, else the paper's at the threshold.
    pub fn rule(&self) -> beckon_models::EngagementConfig {
        self.tuned_rule.unwrap_or_else(|| beckon_models::EngagementConfig::paper(self.threshold))
    }
}

/// What `beckon train` records in a checkpoint's header about its training.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainingFacts {
    /// The dataset folder.
    pub data: String,
    /// Sessions trained on (validation excluded).
    pub sessions: usize,
    /// Sessions held out for validation.
    pub validation_sessions: Vec<String>,
    /// Training windows per epoch.
    pub train_windows: usize,
    /// Step between training windows.
    pub train_stride: usize,
    /// Optimiser settings.
    pub settings: TrainConfig,
    /// Epochs run.
    pub epochs_run: usize,
    /// The epoch kept.
    pub kept_epoch: usize,
    /// Last epoch's training loss.
    pub final_train_loss: Option<f64>,
    /// Last epoch's validation loss.
    pub final_valid_loss: Option<f64>,
    /// Whether tau was tuned on the validation sessions.
    pub threshold_tuned: bool,
    /// Beckon's version.
    pub beckon: String,
}

impl TrainingFacts {
    /// The facts of `fitted`, trained from `sequences` of the dataset at `data`.
    pub fn of(data: &str, sequences: &[TrackSequence], fitted: &Fitted, cfg: &ExperimentConfig) -> Self {
        let last = fitted.history.last();
        Self {
            data: data.to_owned(),
            sessions: session_counts(sequences).len() - fitted.validation_sessions.len(),
            validation_sessions: fitted.validation_sessions.clone(),
            train_windows: fitted.train_windows,
            train_stride: cfg.train_stride,
            settings: cfg.train.clone(),
            epochs_run: fitted.history.len(),
            kept_epoch: fitted.kept_epoch,
            final_train_loss: last.map(|e| e.train_loss),
            final_valid_loss: last.and_then(|e| e.valid_loss),
            threshold_tuned: cfg.tune_threshold,
            beckon: env!("CARGO_PKG_VERSION").to_owned(),
        }
    }
}

/// A fixed model and what it is scored with: what [`fit`] produced, or a checkpoint's.
#[derive(Debug, Clone, Copy)]
pub struct Scorer<'a> {
    /// The model.
    pub model: &'a TemporalModel,
    /// Its standardiser.
    pub standardiser: &'a Standardiser,
    /// The features it reads.
    pub features: FeatureSet,
    /// Its decision threshold on a frame's probability.
    pub threshold: f32,
    /// Its temperature, when calibrated.
    pub temperature: Option<f64>,
    /// Its engagement rule, for the trials.
    pub rule: beckon_models::EngagementConfig,
    /// How the runtime feeds it (what a camera-rate stress gives it).
    pub feed: crate::stress::Feed,
}

impl<'a> Scorer<'a> {
    /// The scorer of a fitted model.
    pub fn of_fitted(fitted: &'a Fitted, features: FeatureSet) -> Self {
        Self {
            model: &fitted.model,
            standardiser: &fitted.standardiser,
            features,
            threshold: fitted.threshold,
            // As a checkpoint stores it and the robot streams it: a split scores what `run`
            // would, and `eval model` on the saved model gives the split's numbers.
            temperature: fitted.temperature.map(|t| f64::from(t as f32)),
            rule: fitted.rule(),
            feed: fitted.feed,
        }
    }

    /// The scorer of a checkpoint, with its own threshold, temperature and engagement rule.
    pub fn of_checkpoint(c: &'a beckon_models::Checkpoint) -> Self {
        Self {
            model: &c.model,
            standardiser: &c.header.standardiser,
            features: c.header.features,
            threshold: c.header.threshold,
            temperature: c.header.temperature.map(f64::from),
            rule: c.header.engagement_rule(None),
            feed: crate::stress::Feed::of(&c.header),
        }
    }
}

/// What a fixed model does on test sequences: every part of a [`SplitOutcome`] that does not
/// come from training.
#[derive(Debug, Clone)]
pub struct TestOutcome {
    /// Frame-level metrics at the scorer's threshold.
    pub frame: LevelMetrics,
    /// Window-level metrics.
    pub window: LevelMetrics,
    /// Under each stress.
    pub stress: Vec<StressOutcome>,
    /// Expected calibration error of the scored frames.
    pub frame_ece: f64,
    /// Every test session as an offline trial of the scorer's rule.
    pub session_trials: Vec<crate::rule_trials::SessionTrial>,
    /// Every test track as a trial.
    pub track_trials: Vec<crate::rule_trials::TrackTrial>,
    /// Test windows (= scored frames).
    pub test_windows: usize,
    /// The share of the test tracks' steps (as the runtime steps them) that get a probability:
    /// a track's first 14 steps fill its window and get none.
    pub frame_coverage: f64,
    /// Per scored frame: probability and label.
    pub frame_scores: Vec<(f32, bool)>,
    /// Per window: score and label.
    pub window_scores: Vec<(f32, bool)>,
    /// Per track with an intent onset: (frames since onset, probability).
    pub onset_curves: Vec<Vec<(i64, f32)>>,
    /// Frame AUROC at each of [`ANTICIPATION_OFFSETS_S`] from the labelled onset ([`anticipation`]).
    pub anticipation_auroc: Vec<f64>,
}

/// Seconds from the labelled intent onset at which anticipation is scored.
pub const ANTICIPATION_OFFSETS_S: [f64; 4] = [-3.0, -2.0, -1.0, 0.0];

/// How far before an offset's time a step may lie and still stand for it: a slow clock's step
/// (2.8 Hz: 0.36 s) always has one within it.
const ANTICIPATION_REACH_S: f64 = 0.5;

/// Frame AUROC `offset` seconds from the labelled onset, for each of `offsets`: each track whose
/// labels turn from no intent to intent contributes its probability at the last scored step at
/// or before onset + offset (within [`ANTICIPATION_REACH_S`]; a track that began later gives
/// none), against every scored step labelled no intent. NaN where either side is empty.
pub fn anticipation(test: &[TrackSequence], steps: &[Vec<Option<f32>>], offsets: &[f64]) -> Vec<f64> {
    let negatives: Vec<f32> =
        test.iter().zip(steps).flat_map(|(s, p)| s.labels.iter().zip(p).filter_map(|(&l, p)| if l { None } else { *p })).collect();
    offsets
        .iter()
        .map(|&offset| {
            let positives: Vec<f32> = test
                .iter()
                .zip(steps)
                .filter_map(|(s, p)| {
                    let onset = s.labels.windows(2).position(|w| !w[0] && w[1])? + 1;
                    let at = s.times_s[onset] + offset;
                    let i = s.times_s.iter().rposition(|&t| t <= at + 1e-9)?;
                    (0..=i).rev().take_while(|&j| at - s.times_s[j] <= ANTICIPATION_REACH_S).find_map(|j| p[j])
                })
                .collect();
            let scores: Vec<f32> = positives.iter().chain(&negatives).copied().collect();
            let truth: Vec<bool> = (0..scores.len()).map(|i| i < positives.len()).collect();
            crate::metrics::auroc(&scores, &truth).unwrap_or(f64::NAN)
        })
        .collect()
}

/// Scored frames over every step of `test`: the share of labelled person-frames with a
/// probability (0 when there are no steps).
pub fn coverage(test: &[TrackSequence], scored_frames: usize) -> f64 {
    let steps: usize = test.iter().map(|s| s.labels.len()).sum();
    if steps == 0 {
        0.0
    } else {
        scored_frames as f64 / steps as f64
    }
}

/// Scores `scorer` on `test`: every frame with a full window, every window, each stress (drawn
/// from `seed`), and every session and track as a trial of the live rule. The protocols' splits
/// and `beckon eval model` both score here, so a checkpoint scored on the sessions a protocol
/// tested it on gets the protocol's numbers.
pub fn score_test(scorer: &Scorer<'_>, test: &[TrackSequence], stresses: &[crate::stress::Stress], seed: u64) -> TestOutcome {
    let Scorer { model, standardiser: st, features, threshold, temperature, rule, feed } = *scorer;
    // The recording at its own rate as the runtime steps it: a clocked model takes its clock's
    // steps, not one per recorded frame (the stresses start from the recording itself).
    let recorded = test;
    let test = &*crate::stress::as_recorded_feeds(recorded, feed);
    let TestScores { scored, frame_scores, window_scores } = test_scores(model, test, st, features, temperature, feed);
    // The same model on the test side as another perception stack would give it.
    let stress = stresses
        .iter()
        .map(|&s| {
            let stressed = crate::stress::apply(s, recorded, seed, feed);
            let t = test_scores(model, &stressed, st, features, temperature, feed);
            let ((fs, ft), (ws, wt)) = (unzip(&t.frame_scores), unzip(&t.window_scores));
            // Trials as the runtime would play them: its rule counts the stressed steps.
            let probs = crate::rule_trials::live_probabilities(model, &stressed, st, features, temperature, feed.first);
            let (sessions, tracks) = crate::rule_trials::replay_trials(&stressed, &probs, &rule, 0);
            let (trial_accuracy, lag_median_s) = trial_facts(&sessions);
            let o = crate::rule_trials::summarise(sessions, tracks, Vec::new(), beckon_core::time::RELEASE_RATE_HZ);
            StressOutcome {
                stress: s,
                frame: level_metrics(&fs, &ft, threshold),
                window: level_metrics(&ws, &wt, threshold),
                trial_accuracy,
                lag_median_s,
                lag_after_onset_median_s: o.sessions.lag.after_onset_median_s,
                engaged_at_or_before_onset: o.sessions.lag.at_or_before_onset,
                flicker_per_interaction: o.flicker_per_interaction,
                false_engagements_per_min: o.false_engagements_per_min,
            }
        })
        .collect();

    // The test sessions as trials of the live rule.
    let probs = crate::rule_trials::live_probabilities(model, test, st, features, temperature, feed.first);
    let (session_trials, track_trials) = crate::rule_trials::replay_trials(test, &probs, &rule, 0);

    // Onset-aligned curves: tracks whose label turns from 0 to 1.
    let onset_curves = test
        .iter()
        .zip(&scored.steps)
        .filter_map(|(s, steps)| {
            let onset = s.labels.windows(2).position(|p| !p[0] && p[1])? as i64 + 1;
            Some(steps.iter().enumerate().filter_map(|(t, p)| Some((t as i64 - onset, (*p)?))).collect())
        })
        .collect();

    let ((fs, ft), (ws, wt)) = (unzip(&frame_scores), unzip(&window_scores));
    TestOutcome {
        frame: level_metrics(&fs, &ft, threshold),
        window: level_metrics(&ws, &wt, threshold),
        stress,
        frame_ece: crate::calibration::ece(&frame_scores, crate::calibration::ECE_BINS),
        session_trials,
        track_trials,
        test_windows: scored.windows.len(),
        frame_coverage: coverage(test, scored.scored_steps()),
        anticipation_auroc: anticipation(test, &scored.steps, &ANTICIPATION_OFFSETS_S),
        frame_scores,
        window_scores,
        onset_curves,
    }
}

impl SplitOutcome {
    /// A split's outcome for `scorer` on the test side, with no training facts: a fixed model
    /// scored as it is (see [`SplitOutcome::with_training`]).
    pub fn new(train_sessions: &[String], test_sessions: &[String], scorer: &Scorer<'_>, tested: TestOutcome) -> Self {
        let TestOutcome {
            frame,
            window,
            stress,
            frame_ece,
            session_trials,
            track_trials,
            test_windows,
            frame_coverage,
            anticipation_auroc,
            frame_scores,
            window_scores,
            onset_curves,
        } = tested;
        Self {
            train_sessions: train_sessions.to_vec(),
            validation_sessions: Vec::new(),
            test_sessions: test_sessions.to_vec(),
            threshold: scorer.threshold,
            standardiser: scorer.standardiser.clone(),
            rebalance: None,
            rvae_final: None,
            rvae_sessions: Vec::new(),
            rvae_seconds: None,
            frame,
            window,
            train_windows: 0,
            test_windows,
            frame_coverage,
            anticipation_auroc,
            rule_curve: None,
            epochs_run: 0,
            kept_epoch: 0,
            train_seconds: 0.0,
            history: Vec::new(),
            stress,
            frame_ece,
            temperature: scorer.temperature,
            rule: scorer.rule,
            session_trials,
            track_trials,
            frame_scores,
            window_scores,
            onset_curves,
        }
    }

    /// The same with the facts of the training that made the model.
    pub fn with_training(self, fitted: Fitted) -> Self {
        let Fitted {
            validation_sessions,
            rebalance,
            rvae_final,
            rvae_sessions,
            rvae_seconds,
            train_windows,
            history,
            kept_epoch,
            train_seconds,
            rule_curve,
            ..
        } = fitted;
        Self {
            rule_curve,
            validation_sessions,
            rebalance,
            rvae_final,
            rvae_sessions,
            rvae_seconds,
            train_windows,
            epochs_run: history.len(),
            kept_epoch,
            train_seconds,
            history,
            ..self
        }
    }
}

/// Trains on `train_sessions`, tests on `test_sessions`.
pub fn run_split(
    sequences: &[TrackSequence],
    train_sessions: &[String],
    test_sessions: &[String],
    cfg: &ExperimentConfig,
    on_epoch: &mut dyn FnMut(&EpochStats),
) -> Result<SplitOutcome, EvalError> {
    let (train_all, test) = split_sides(sequences, train_sessions, test_sessions)?;
    let fitted = fit(&train_all, cfg, on_epoch)?;
    let scorer = Scorer::of_fitted(&fitted, cfg.features);
    let tested = score_test(&scorer, &test, &cfg.stress, cfg.train.seed);
    let outcome = SplitOutcome::new(train_sessions, test_sessions, &scorer, tested);
    Ok(outcome.with_training(fitted))
}

/// The cross-subject protocol's splits: stratified group k-fold with sessions as groups.
/// Returns `(train sessions, test sessions)` per fold.
pub fn cross_subject_splits(sequences: &[TrackSequence], k: usize, seed: u64) -> Result<Vec<Split>, EvalError> {
    let counts = session_counts(sequences);
    if counts.len() < k {
        return Err(EvalError::TooFewSessions { sessions: counts.len(), folds: k });
    }
    let folds = stratified_group_k_fold(&counts.iter().map(|c| c.1).collect::<Vec<_>>(), k, seed);
    Ok((0..k)
        .map(|f| {
            let (test, train): (Vec<_>, Vec<_>) = counts.iter().zip(&folds).partition(|(_, &g)| g == f);
            (train.into_iter().map(|(c, _)| c.0.clone()).collect(), test.into_iter().map(|(c, _)| c.0.clone()).collect())
        })
        .collect())
}

/// The sessions of `sequences` recorded in one of `scenes`, in first-seen order.
pub fn scene_sessions(sequences: &[TrackSequence], scenes: &[String]) -> Vec<String> {
    let mut v: Vec<String> =
        sequences.iter().filter(|s| s.scene.as_ref().is_some_and(|sc| scenes.contains(sc))).map(|s| s.session.clone()).collect();
    v.dedup();
    v
}

/// A protocol to run: its splits and the data they index.
#[derive(Debug)]
pub struct ProtocolRun<'a> {
    /// `cross-subject` or `cross-scene`.
    pub protocol: &'a str,
    /// The description written into the report.
    pub note: String,
    /// Sequences the training sessions are taken from.
    pub train_sequences: &'a [TrackSequence],
    /// Sequences the test sessions are taken from, when another dataset.
    pub test_sequences: Option<&'a [TrackSequence]>,
    /// The splits.
    pub splits: Vec<Split>,
    /// The data's facts.
    pub data: crate::output::DataFacts,
    /// The seed the folds and models used.
    pub seed: u64,
    /// Worker threads (for the report).
    pub threads: usize,
    /// When the run started (data loading included), for the report's wall time.
    pub started: Instant,
}

impl<'a> ProtocolRun<'a> {
    /// The paper's cross-subject protocol: stratified group `folds`-fold by session (only fold
    /// `only_fold`, 1-based, when given).
    pub fn cross_subject(
        sequences: &'a [TrackSequence],
        data: crate::output::DataFacts,
        folds: usize,
        only_fold: Option<usize>,
        seed: u64,
        threads: usize,
        started: Instant,
    ) -> Result<Self, EvalError> {
        let mut splits = cross_subject_splits(sequences, folds, seed)?;
        if let Some(k) = only_fold {
            if !(1..=folds).contains(&k) {
                return Err(EvalError::Sessions(format!("--only-fold must be between 1 and {folds}")));
            }
            splits = vec![splits.swap_remove(k - 1)];
        }
        let note = format!(
            "Cross-subject: stratified group {folds}-fold by session (the release has no subject ids, so a session stands in for a subject; \
             one subject may appear in several sessions, which makes this protocol optimistic). Standardiser, model and any tuned threshold \
             are fitted on the training folds only; every frame of the test fold with a full 15-frame window is scored.{}",
            only_fold.map(|k| format!(" Only fold {k} of {folds} was run.")).unwrap_or_default()
        );
        Ok(Self { protocol: "cross-subject", note, train_sequences: sequences, test_sequences: None, splits, data, seed, threads, started })
    }

    /// Cross-scene: train on the sessions of `train_scenes`, test on those of `test_scenes`
    /// (taken from `test_sequences` when given, a second dataset; without `test_scenes`, every
    /// session of that dataset, whatever its scene — one whose scenes are unknown included).
    #[allow(clippy::too_many_arguments)]
    pub fn cross_scene(
        sequences: &'a [TrackSequence],
        test_sequences: Option<&'a [TrackSequence]>,
        data: crate::output::DataFacts,
        train_scenes: &[String],
        test_scenes: Option<&[String]>,
        seed: u64,
        threads: usize,
        started: Instant,
    ) -> Result<Self, EvalError> {
        let train_ids = scene_sessions(sequences, train_scenes);
        let (test_ids, tested) = match (test_scenes, test_sequences) {
            (Some(scenes), q) => (scene_sessions(q.unwrap_or(sequences), scenes), format!("scenes {scenes:?}")),
            (None, Some(q)) => (session_counts(q).into_iter().map(|c| c.0).collect(), "every session of the test data".to_owned()),
            (None, None) => return Err(EvalError::Sessions("cross-scene needs --test-scenes, or --test-data to test on all of it".into())),
        };
        if train_ids.is_empty() {
            return Err(EvalError::Sessions(format!("{}: no session in scenes {train_scenes:?}", data.dir)));
        }
        if test_ids.is_empty() {
            return Err(EvalError::Sessions(format!("no test session in {tested}")));
        }
        let note = format!(
            "Cross-scene: train on scenes {train_scenes:?} ({} sessions), test on {tested} ({} sessions). Release scenes are \
             inferred from recording dates (env1 = 2025-05-07, 07-23, 07-29; env2 = 2025-07-30). One split, so sd is 0.",
            train_ids.len(),
            test_ids.len()
        );
        let splits = vec![(train_ids, test_ids)];
        Ok(Self { protocol: "cross-scene", note, train_sequences: sequences, test_sequences, splits, data, seed, threads, started })
    }
}

/// Runs every configuration on every split. `progress(config key, split index, outcome)` is
/// called after each split. The splits of a configuration run side by side on rayon's pool
/// (`--threads` of them at once): each trains from its own seed with generators of its own, so
/// its numbers are the same whatever ran beside it, and the outcomes stay in split order.
pub fn run_protocol(
    run: ProtocolRun<'_>,
    cfgs: &[ExperimentConfig],
    progress: &mut (dyn FnMut(&str, usize, &SplitOutcome) + Send),
) -> Result<crate::Report, EvalError> {
    use rayon::prelude::*;
    let progress = std::sync::Mutex::new(progress);
    let mut configs = std::collections::BTreeMap::new();
    for cfg in cfgs {
        let key = cfg.key();
        let outcomes = run
            .splits
            .par_iter()
            .enumerate()
            .map(|(i, (train_ids, test_ids))| {
                let outcome = match run.test_sequences {
                    None => run_split(run.train_sequences, train_ids, test_ids, cfg, &mut |_| {})?,
                    Some(test_sequences) => {
                        // Test sessions from another dataset: both sides in one list with distinct ids.
                        let mut all = subset(run.train_sequences, train_ids);
                        let renamed: Vec<String> = test_ids.iter().map(|s| format!("test:{s}")).collect();
                        all.extend(subset(test_sequences, test_ids).into_iter().map(|mut s| {
                            s.session = format!("test:{}", s.session);
                            s
                        }));
                        run_split(&all, train_ids, &renamed, cfg, &mut |_| {})?
                    }
                };
                // A progress line is only a report: a poisoned lock (a panicking printer) skips it.
                if let Ok(mut p) = progress.lock() {
                    p(&key, i, &outcome);
                }
                Ok(outcome)
            })
            .collect::<Result<Vec<_>, EvalError>>()?;
        configs.insert(key, crate::ConfigReport::new(cfg.clone(), outcomes));
    }
    Ok(crate::Report {
        protocol: run.protocol.to_owned(),
        protocol_note: run.note,
        data: run.data,
        seed: run.seed,
        machine: beckon_core::Machine::this(run.threads),
        configs,
        seconds: run.started.elapsed().as_secs_f64(),
    })
}

/// What `rvae train` records in an RVAE file's header about its training.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RvaeTrainingFacts {
    /// The dataset folder.
    pub data: String,
    /// Training windows.
    pub windows: usize,
    /// Step between them.
    pub stride: usize,
    /// Training settings.
    pub settings: RvaeTrainConfig,
    /// The last epoch's losses.
    #[serde(rename = "final")]
    pub last: Option<RvaeEpoch>,
    /// Seconds of training.
    pub seconds: f64,
    /// Sessions of the data left out of training, to judge it on (`rvae train
    /// --hold-out-share`); empty: every session trained on.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub held_out_sessions: Vec<String>,
    /// Every epoch's losses (the adversarial ones too), with adversarial training.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub history: Vec<RvaeEpoch>,
}

/// Fits MINT-RVAE on every window (at `stride`) of `sequences` but those of the sessions
/// `held_out`, standardised by a standardiser fitted on the same training windows' frames; the
/// header records the sessions held out (to judge the RVAE on) and, with adversarial training,
/// every epoch's losses.
pub fn fit_rvae(
    data: &str,
    sequences: &[TrackSequence],
    stride: usize,
    model: &RvaeConfig,
    train: &RvaeTrainConfig,
    held_out: &[String],
    on_epoch: &mut dyn FnMut(&RvaeEpoch),
) -> Result<(beckon_models::RvaeHeader, beckon_models::Rvae), EvalError> {
    let sequences: Vec<TrackSequence> = sequences.iter().filter(|s| !held_out.contains(&s.session)).cloned().collect();
    let sequences = &sequences[..];
    let st = Standardiser::fit(sequences.iter().flat_map(|s| &s.features))?;
    let b = batch(sequences, &windows(sequences, stride), &st, FeatureSet::Multimodal);
    let (rvae, history) = train_rvae(model, &rvae_windows(&b)?, train, on_epoch)?;
    let facts = RvaeTrainingFacts {
        data: data.to_owned(),
        windows: b.len(),
        stride,
        settings: train.clone(),
        last: history.last().cloned(),
        seconds: history.iter().map(|e| e.seconds).sum(),
        held_out_sessions: held_out.to_vec(),
        history: if train.adversarial.is_some() { history } else { Vec::new() },
    };
    let training = serde_json::to_value(&facts)?;
    let header = beckon_models::RvaeHeader {
        model: model.clone(),
        standardiser: st,
        feature_layout: beckon_models::checkpoint::FEATURE_LAYOUT_V1.to_owned(),
        training,
    };
    Ok((header, rvae))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // a test fails loudly on purpose
    use super::*;
    use beckon_features::FRAME_DIMS;

    /// Sessions `s00`..: two tracks each (one with intent in every third session), 20 frames.
    fn sessions(n: usize) -> Vec<TrackSequence> {
        (0..n)
            .flat_map(|s| {
                (0..2u32).map(move |t| {
                    let intent = t == 1 && s % 3 == 0;
                    let labels: Vec<bool> = (0..20).map(|f| intent && f >= 8).collect();
                    TrackSequence::of_frames(&format!("s{s:02}"), t, (0..20).collect(), vec![[0f32; FRAME_DIMS]; 20], labels)
                })
            })
            .collect()
    }

    #[test]
    fn cross_subject_folds_test_every_session_once_and_never_train_on_it() {
        let seqs = sessions(12);
        let all: std::collections::BTreeSet<String> = seqs.iter().map(|s| s.session.clone()).collect();
        let splits = cross_subject_splits(&seqs, 4, 7).unwrap();
        assert_eq!(splits.len(), 4);
        let mut tested = Vec::new();
        for (train, test) in &splits {
            assert!(train.iter().all(|s| !test.contains(s)), "a session on both sides: {train:?} / {test:?}");
            let both: std::collections::BTreeSet<String> = train.iter().chain(test).cloned().collect();
            assert_eq!(both, all, "every session on one side");
            // Stratified: the four sessions with intent fall one to a fold.
            let with_intent = test.iter().filter(|s| s[1..].parse::<usize>().unwrap() % 3 == 0).count();
            assert_eq!(with_intent, 1, "{test:?}");
            tested.extend(test.iter().cloned());
        }
        tested.sort();
        assert_eq!(tested, all.iter().cloned().collect::<Vec<_>>(), "each session tested exactly once");
        assert_eq!(cross_subject_splits(&seqs, 4, 7).unwrap(), splits, "the same seed, the same folds");
        assert_ne!(cross_subject_splits(&seqs, 4, 8).unwrap(), splits, "another seed, other folds");
        assert!(cross_subject_splits(&seqs, 13, 7).is_err(), "more folds than sessions");
    }

    #[test]
    fn coverage_is_the_share_of_steps_a_full_window_scores() {
        // Two tracks of 20 steps: each window scores its last step, so 6 of 20 each.
        let seqs = sessions(1);
        let scored = windows(&seqs, 1).len();
        assert_eq!(scored, 2 * (20 - WINDOW_LEN + 1));
        assert!((coverage(&seqs, scored) - 12.0 / 40.0).abs() < 1e-12);
        // A track shorter than a window gets no probability at all.
        let short = vec![TrackSequence::of_frames("s", 1, (0..10).collect(), vec![[0f32; FRAME_DIMS]; 10], vec![false; 10])];
        assert_eq!(windows(&short, 1).len(), 0);
        assert_eq!(coverage(&short, 0), 0.0);
        assert_eq!(coverage(&[], 0), 0.0);
    }

    #[test]
    fn anticipation_scores_each_onset_track_at_its_offset_against_every_no_intent_frame() {
        // 10 steps a second: an approach whose onset is at 3.0 s (step 30) and whose probability
        // is its step / 100, and a passer-by scored 0.25 throughout.
        let mut approach =
            TrackSequence::of_frames("a", 1, (0..50).collect(), vec![[0f32; FRAME_DIMS]; 50], (0..50).map(|i| i >= 30).collect());
        approach.times_s = (0..50).map(|i| f64::from(i) / 10.0).collect();
        let mut passer = TrackSequence::of_frames("b", 2, (0..40).collect(), vec![[0f32; FRAME_DIMS]; 40], vec![false; 40]);
        passer.times_s = approach.times_s[..40].to_vec();
        let steps = vec![(0..50).map(|i| Some(i as f32 / 100.0)).collect::<Vec<_>>(), vec![Some(0.25); 40]];
        let a = anticipation(&[approach.clone(), passer.clone()], &steps, &[-2.0, -1.0, 0.0]);
        // At -2 s (step 10, 0.10): below the passer-by's 0.25 and below the approach's own
        // steps 10-29 that are no intent — AUROC = the share of negatives it beats, ties half.
        let negatives: Vec<f32> = (0..30).map(|i| i as f32 / 100.0).chain(std::iter::repeat_n(0.25, 40)).collect();
        let share = |p: f32| {
            negatives
                .iter()
                .map(|&n| {
                    if p > n {
                        1.0
                    } else if p == n {
                        0.5
                    } else {
                        0.0
                    }
                })
                .sum::<f64>()
                / 70.0
        };
        for (got, step) in a.iter().zip([10, 20, 30]) {
            assert!((got - share(step as f32 / 100.0)).abs() < 1e-9, "{a:?}");
        }
        // A track that begins after onset - 3 s gives nothing there; none at all: NaN.
        assert!(anticipation(&[approach.clone(), passer.clone()], &steps, &[-3.5])[0].is_nan());
        // Unscored steps are not counted: with the approach unscored before 2.5 s and at 2.7 s,
        // -1 s (2.0 s) reaches back at most 0.5 s and finds no probability; -0.3 s (2.7 s) takes
        // step 26, against the 44 scored no-intent steps.
        let mut late = steps.clone();
        late[0][..25].iter_mut().for_each(|p| *p = None);
        late[0][27] = None;
        let b = anticipation(&[approach, passer], &late, &[-1.0, -0.3]);
        assert!(b[0].is_nan(), "{b:?}");
        let negatives: Vec<f32> = [25, 26, 28, 29].iter().map(|&i| i as f32 / 100.0).chain(std::iter::repeat_n(0.25, 40)).collect();
        let beaten = negatives
            .iter()
            .map(|&n| {
                if 0.26 > n {
                    1.0
                } else if 0.26 == n {
                    0.5
                } else {
                    0.0
                }
            })
            .sum::<f64>()
            / 44.0;
        assert!((b[1] - beaten).abs() < 1e-9, "{b:?}");
    }

    #[test]
    fn a_window_is_scored_by_its_last_frame_and_the_threshold_separates_the_classes() {
        let seqs = sessions(1);
        let w = windows(&seqs, 1);
        // Probabilities counting up through every window's frames: the last is i*15 + 14.
        let p: Vec<f32> = (0..w.len() * WINDOW_LEN).map(|k| k as f32).collect();
        let scored = last_frame_scores(&seqs, &w, &p);
        assert_eq!(scored.len(), w.len());
        for (i, (score, label)) in scored.iter().enumerate() {
            assert_eq!(*score, (i * WINDOW_LEN + WINDOW_LEN - 1) as f32);
            assert_eq!(*label, seqs[w[i].sequence].labels[w[i].start + WINDOW_LEN - 1]);
        }
        // Intent frames at 0.7-0.9, others at 0.1-0.3: macro-F1 is 1 exactly where tau
        // separates them, and the tuner keeps the first grid value (0.05 to 0.95) that does.
        let frames: Vec<(f32, bool)> =
            (0..40).map(|k| if k % 2 == 0 { (0.7 + (k % 5) as f32 * 0.05, true) } else { (0.1 + (k % 5) as f32 * 0.05, false) }).collect();
        let separates = |tau: f32| frames.iter().all(|&(s, l)| (s > tau) == l);
        let first = (5..=95).map(|i| i as f32 / 100.0).find(|&t| separates(t)).unwrap();
        let tau = tune_threshold(&frames);
        assert!(separates(tau), "tau {tau}");
        assert_eq!(tau, first);
        assert!(tau < 0.35, "{tau}");
    }
}
