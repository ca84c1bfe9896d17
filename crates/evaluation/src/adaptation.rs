//! The few-shot adaptation protocol: a model trained on a source domain (one robot, scene or
//! dataset), then given k labelled sessions of a target domain, tested on the target sessions
//! it was not given.
//!
//! Per seed: the source model is fitted once on the source sessions (the one training path,
//! [`crate::fit`]). For each k the target sessions are drawn — nested, so the sessions of k = 2
//! are those of k = 1 and one more, and holding both kinds (a session with intent and one
//! without) from k = 2 on — and every method is scored on the same undrawn target sessions:
//! - `zero-shot`: the source model as it is (at k = 0: exactly the cross-scene protocol);
//! - `joint`: trained afresh on the source and the k sessions together, the k sessions'
//!   windows repeated to the configured share, the standardiser fitted on the configured side;
//! - `fine-tune`: the source model trained further on the k sessions alone, with its
//!   standardiser, temperature and engagement rule kept (k sessions are too few to hold out
//!   validation sessions from).

use std::collections::BTreeMap;

use beckon_features::TrackSequence;
use serde::Serialize;

use crate::protocol::{fit, fit_from, repeats_for_shares, score_test, session_counts, subset, ExperimentConfig, Init, Scorer, TestOutcome};
use crate::EvalError;

/// How a target's few sessions are used.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// The source model, not adapted.
    ZeroShot,
    /// Source and target sessions trained on together.
    Joint,
    /// The source model trained further on the target sessions.
    FineTune,
    /// Fine-tuned, then its engagement rule chosen again on the source model's validation
    /// sessions (held out from both trainings): fine-tuning moves the probabilities under a
    /// rule chosen for the model before it.
    FineTuneRule,
}

impl Method {
    /// The name reports use.
    pub fn name(self) -> &'static str {
        match self {
            Method::ZeroShot => "zero-shot",
            Method::Joint => "joint",
            Method::FineTune => "fine-tune",
            Method::FineTuneRule => "fine-tune + rule",
        }
    }
}

/// Which of joint training's sessions its standardiser is fitted on.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum StandardiseOn {
    /// Every training session, source and target.
    #[default]
    All,
    /// The source's training sessions only: the target's few are standardised as the source
    /// model standardises them.
    Source,
    /// The k target sessions only: the statistics of the camera the model will run on.
    Target,
}

/// One fine-tuning setting.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FineTuneSetting {
    /// Epochs.
    pub epochs: usize,
    /// Learning rate.
    pub learning_rate: f64,
}

impl FineTuneSetting {
    /// An order-able key (rows of one setting group together).
    fn key(self) -> (usize, u64) {
        (self.epochs, self.learning_rate.to_bits())
    }
}

/// The protocol's settings.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct AdaptationConfig {
    /// Target sessions given, each a row of the curve.
    pub ks: Vec<usize>,
    /// Seeds: the models' and the draws'.
    pub seeds: Vec<u64>,
    /// Joint training: the target sessions' share of the training windows (their windows are
    /// repeated to reach it); `None`: as many as they are.
    pub target_share: Option<f64>,
    /// Joint training: the sessions its standardiser is fitted on.
    #[serde(default)]
    pub standardise_on: StandardiseOn,
    /// Fine-tuning's settings: one arm (and one `fine-tune + rule` arm) each.
    pub fine_tune: Vec<FineTuneSetting>,
    /// Train the joint arm (skipped to compare fine-tuning settings alone).
    pub joint: bool,
}

impl AdaptationConfig {
    /// Rows a run makes with a model of `cfg`: per seed, one at k = 0 (zero-shot) and at every
    /// other k zero-shot, joint, and each setting's fine-tune (and its `+ rule` when the rule is
    /// tuned).
    pub fn rows(&self, cfg: &ExperimentConfig) -> usize {
        let per_k = 1 + usize::from(self.joint) + self.fine_tune.len() * (1 + usize::from(cfg.tune_rule));
        self.seeds.len() * self.ks.iter().map(|&k| if k == 0 { 1 } else { per_k }).sum::<usize>()
    }

    /// The report's account of the run, in words: `dirs` the data, `source` and `target` the
    /// scenes' sessions, `scenes` the (source, target) scene names.
    pub fn protocol_note(&self, dirs: &str, scenes: (&[String], &[String]), sessions: (usize, usize), cfg: &ExperimentConfig) -> String {
        let epochs: Vec<usize> = unique(self.fine_tune.iter().map(|s| s.epochs));
        let rates: Vec<f64> = unique(self.fine_tune.iter().map(|s| s.learning_rate));
        let joint = if self.joint {
            format!(
                "joint (trained afresh on source + k{}, standardised on {}), ",
                self.target_share
                    .map(|s| format!(", the k sessions' windows repeated to {:.0} % of the windows", 100.0 * s))
                    .unwrap_or_default(),
                match self.standardise_on {
                    StandardiseOn::All => "every training session",
                    StandardiseOn::Source => "the source's sessions",
                    StandardiseOn::Target => "the k target sessions",
                }
            )
        } else {
            String::new()
        };
        format!(
            "Few-shot adaptation on {dirs}: source scenes {:?} ({} sessions), target scenes {:?} ({} sessions). Per seed, the source model \
             ({}, trained as `eval cross-scene` trains) is fitted once; k target sessions are drawn (nested over k, one with intent and one \
             without from k = 2) and every method is tested on the same remaining target sessions: zero-shot (the source model), {joint}\
             fine-tune (the source model, {epochs:?} more epochs at learning rate {rates:?} on the k sessions alone, its standardiser, temperature and \
             engagement rule kept; `+ rule`: the rule chosen again on the source model's validation sessions). k = 0 is the cross-scene protocol. Nothing is tuned on the tested \
             sessions. Rates at an assumed {} fps.",
            scenes.0,
            sessions.0,
            scenes.1,
            sessions.1,
            cfg.key(),
            beckon_core::time::RELEASE_RATE_HZ
        )
    }
}

/// The distinct values of `xs`, in their first order.
fn unique<T: PartialEq>(xs: impl Iterator<Item = T>) -> Vec<T> {
    let mut out = Vec::new();
    for x in xs {
        if !out.contains(&x) {
            out.push(x);
        }
    }
    out
}

/// One method at one k and seed.
#[derive(Debug, Clone, Serialize)]
pub struct AdaptationRow {
    /// The seed.
    pub seed: u64,
    /// Target sessions given.
    pub k: usize,
    /// How they were used.
    pub method: Method,
    /// The fine-tuning's setting (fine-tuning arms only).
    pub fine_tune: Option<FineTuneSetting>,
    /// The target sessions given.
    pub given: Vec<String>,
    /// The target sessions tested on.
    pub tested: usize,
    /// Frame AUROC on them.
    pub frame_auroc: f64,
    /// Frame macro-F1.
    pub frame_macro_f1: f64,
    /// Expected calibration error.
    pub frame_ece: f64,
    /// Offline trials: share of test sessions right (engaged iff they hold intent).
    pub trial_accuracy: f64,
    /// Offline trials: recall of the sessions with intent.
    pub trial_recall: f64,
    /// `engage` events on no-intent tracks per minute of them.
    pub false_engagements_per_min: f64,
    /// Median engagement lag after the labelled onset, in frames.
    pub lag_median_frames: Option<f64>,
}

/// A (k, method) cell over seeds.
#[derive(Debug, Clone, Serialize)]
pub struct AdaptationCell {
    /// Target sessions given.
    pub k: usize,
    /// The method.
    pub method: Method,
    /// The fine-tuning's setting (fine-tuning arms only).
    pub fine_tune: Option<FineTuneSetting>,
    /// Frame AUROC over seeds.
    pub frame_auroc: crate::Summary,
    /// Frame AUROC minus zero-shot's on the same test sessions, per seed.
    pub frame_auroc_gain: crate::Summary,
    /// Trial accuracy over seeds.
    pub trial_accuracy: crate::Summary,
    /// False engagements per minute over seeds.
    pub false_engagements_per_min: crate::Summary,
    /// ECE over seeds.
    pub frame_ece: crate::Summary,
}

impl AdaptationCell {
    /// The method's name, with its fine-tuning setting where it has one.
    pub fn label(&self) -> String {
        match self.fine_tune {
            Some(s) => format!("{} ({} epochs, lr {})", self.method.name(), s.epochs, s.learning_rate),
            None => self.method.name().to_owned(),
        }
    }
}

/// A whole adaptation run.
#[derive(Debug, Clone, Serialize)]
pub struct AdaptationReport {
    /// What was run, in words.
    pub protocol_note: String,
    /// Source and target sessions.
    pub source_sessions: Vec<String>,
    /// The target's sessions.
    pub target_sessions: Vec<String>,
    /// The settings.
    pub adaptation: AdaptationConfig,
    /// The model's settings (the seed is each row's).
    pub settings: ExperimentConfig,
    /// Every (seed, k, method).
    pub rows: Vec<AdaptationRow>,
    /// Every (k, method) over seeds.
    pub cells: Vec<AdaptationCell>,
    /// The machine.
    pub machine: beckon_core::Machine,
    /// Wall time.
    pub seconds: f64,
}

/// The target sessions given at each k for `seed`: one seeded order of `target` (session,
/// holds intent) whose first two hold one of each kind when both exist; k takes its first k.
pub fn draw_order(target: &[(String, bool)], seed: u64) -> Vec<String> {
    let mut order: Vec<&(String, bool)> = target.iter().collect();
    beckon_models::SplitMix64::new(seed ^ 0x00AD_A9E5).shuffle(&mut order);
    // The first of the other kind moves to second place.
    if let Some(first) = order.first().map(|t| t.1) {
        if let Some(j) = order.iter().position(|t| t.1 != first) {
            let other = order.remove(j);
            order.insert(1.min(order.len()), other);
        }
    }
    order.into_iter().map(|t| t.0.clone()).collect()
}

fn row(
    seed: u64,
    k: usize,
    (method, fine_tune): (Method, Option<FineTuneSetting>),
    given: &[String],
    tested: usize,
    o: &TestOutcome,
) -> AdaptationRow {
    let trials =
        crate::offline_trials::summarise(o.session_trials.clone(), o.track_trials.clone(), Vec::new(), beckon_core::time::RELEASE_RATE_HZ);
    AdaptationRow {
        seed,
        k,
        method,
        fine_tune,
        given: given.to_vec(),
        tested,
        frame_auroc: o.frame.auroc,
        frame_macro_f1: o.frame.macro_f1,
        frame_ece: o.frame_ece,
        trial_accuracy: trials.sessions.accuracy,
        trial_recall: trials.sessions.recall,
        false_engagements_per_min: trials.false_engagements_per_min,
        lag_median_frames: trials.sessions.lag.median_frames,
    }
}

/// Runs the protocol: `source` and `target` name sessions of `sequences`; `cfg` is the model
/// and its training (its seed is replaced by each of `ad.seeds`). `progress` hears of each row.
pub fn run_adaptation(
    sequences: &[TrackSequence],
    source: &[String],
    target: &[String],
    cfg: &ExperimentConfig,
    ad: &AdaptationConfig,
    progress: &(dyn Fn(&AdaptationRow) + Sync),
) -> Result<Vec<AdaptationRow>, EvalError> {
    use rayon::prelude::*;
    if let Some(s) = source.iter().find(|s| target.contains(s)) {
        return Err(EvalError::Leak(s.clone()));
    }
    let kinds: Vec<(String, bool)> = session_counts(&subset(sequences, target)).into_iter().map(|(id, c)| (id, c[1] > 0)).collect();
    if let Some(&k) = ad.ks.iter().find(|&&k| k >= kinds.len()) {
        return Err(EvalError::Sessions(format!("k = {k} leaves no target session to test on ({} target sessions)", kinds.len())));
    }
    let per_seed = ad
        .seeds
        .par_iter()
        .map(|&seed| -> Result<Vec<AdaptationRow>, EvalError> {
            let mut cfg = cfg.clone();
            cfg.train.seed = seed;
            let source_seqs = subset(sequences, source);
            let base = fit(&source_seqs, &cfg, &mut |_| {})?;
            let base_scorer = Scorer::of_fitted(&base, cfg.features);
            let order = draw_order(&kinds, seed);
            let valid = subset(sequences, &base.validation_sessions);
            let mut rows = Vec::new();
            for &k in &ad.ks {
                let given = &order[..k];
                // The test side keeps the target's order: k = 0 is the cross-scene protocol's.
                let tested: Vec<String> = target.iter().filter(|s| !given.contains(s)).cloned().collect();
                let test = subset(sequences, &tested);
                let n = session_counts(&test).len();
                let mut emit = |method, o: &TestOutcome| {
                    let r = row(seed, k, method, given, n, o);
                    progress(&r);
                    rows.push(r);
                };
                emit((Method::ZeroShot, None), &score_test(&base_scorer, &test, &cfg.stress, seed));
                if k == 0 {
                    continue;
                }
                // Joint: the source and the k sessions, the k at their share of the windows.
                if ad.joint {
                    let mut joint_ids: Vec<String> = source.to_vec();
                    joint_ids.extend(given.iter().cloned());
                    let joint_seqs = subset(sequences, &joint_ids);
                    let mut joint_cfg = cfg.clone();
                    if let Some(share) = ad.target_share {
                        let count = |ids: &[String]| beckon_features::windows(&subset(sequences, ids), cfg.train_stride).len();
                        joint_cfg.repeat_sessions =
                            repeats_for_shares(&[(source.to_vec(), count(source), 1.0 - share), (given.to_vec(), count(given), share)]);
                    }
                    joint_cfg.standardise_sessions = match ad.standardise_on {
                        StandardiseOn::All => None,
                        StandardiseOn::Source => Some(source.to_vec()),
                        StandardiseOn::Target => Some(given.to_vec()),
                    };
                    let joint = fit(&joint_seqs, &joint_cfg, &mut |_| {})?;
                    emit((Method::Joint, None), &score_test(&Scorer::of_fitted(&joint, cfg.features), &test, &cfg.stress, seed));
                }
                // Fine-tune: the source model on the k sessions alone; nothing held out.
                for &setting in &ad.fine_tune {
                    let mut ft_cfg = cfg.clone();
                    ft_cfg.train.epochs = setting.epochs;
                    ft_cfg.train.learning_rate = setting.learning_rate;
                    ft_cfg.train.patience = None;
                    ft_cfg.validation_share = 0.0;
                    (ft_cfg.tune_threshold, ft_cfg.tune_rule, ft_cfg.calibrate) = (false, false, false);
                    ft_cfg.augment = None;
                    let init = Init::of_fitted(&base, cfg.features);
                    let tuned = fit_from(&subset(sequences, given), &ft_cfg, Some(&init), &mut |_| {})?;
                    emit(
                        (Method::FineTune, Some(setting)),
                        &score_test(&Scorer::of_fitted(&tuned, cfg.features), &test, &cfg.stress, seed),
                    );
                    // The rule again, on sessions neither model trained on: the source's validation.
                    if cfg.tune_rule && !valid.is_empty() {
                        let curve = crate::offline_trials::rule_on(&tuned, &valid, cfg.features, cfg.tune_gate, cfg.rule_ranking);
                        let retuned = crate::protocol::Fitted { tuned_rule: Some(curve.chosen.rule), rule_curve: Some(curve), ..tuned };
                        emit(
                            (Method::FineTuneRule, Some(setting)),
                            &score_test(&Scorer::of_fitted(&retuned, cfg.features), &test, &cfg.stress, seed),
                        );
                    }
                }
            }
            Ok(rows)
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(per_seed.into_iter().flatten().collect())
}

/// Every (k, method) over the seeds, with its gain over zero-shot on the same test sessions.
pub fn cells(rows: &[AdaptationRow]) -> Vec<AdaptationCell> {
    let key = |r: &AdaptationRow| (r.k, r.method, r.fine_tune.map(FineTuneSetting::key));
    let mut keys: Vec<_> = rows.iter().map(key).collect();
    keys.sort();
    keys.dedup();
    let zero: BTreeMap<(u64, usize), f64> =
        rows.iter().filter(|r| r.method == Method::ZeroShot).map(|r| ((r.seed, r.k), r.frame_auroc)).collect();
    keys.into_iter()
        .map(|(k, method, setting)| {
            let mine: Vec<&AdaptationRow> = rows.iter().filter(|r| key(r) == (k, method, setting)).collect();
            let of = |f: &dyn Fn(&AdaptationRow) -> f64| crate::Summary::of(mine.iter().map(|r| f(r)).collect());
            AdaptationCell {
                k,
                method,
                fine_tune: mine.first().and_then(|r| r.fine_tune),
                frame_auroc: of(&|r| r.frame_auroc),
                frame_auroc_gain: of(&|r| r.frame_auroc - zero.get(&(r.seed, r.k)).copied().unwrap_or(f64::NAN)),
                trial_accuracy: of(&|r| r.trial_accuracy),
                false_engagements_per_min: of(&|r| r.false_engagements_per_min),
                frame_ece: of(&|r| r.frame_ece),
            }
        })
        .collect()
}

fn cell(s: &crate::Summary) -> String {
    if s.mean.is_nan() {
        "n/a".into()
    } else {
        format!("{:.3} ± {:.3}", s.mean, s.sd)
    }
}

/// The report's table: one row per (k, method).
pub fn table(cells: &[AdaptationCell]) -> String {
    use std::fmt::Write;
    let mut md = String::from(
        "| k | method | frame AUROC | gain over zero-shot | trial accuracy | false engagements / min | ECE |\n|---|---|---|---|---|---|---|\n",
    );
    for c in cells {
        let gain = if c.method == Method::ZeroShot {
            "—".to_owned()
        } else {
            format!("{:+.3} ± {:.3}", c.frame_auroc_gain.mean, c.frame_auroc_gain.sd)
        };
        let _ = writeln!(
            md,
            "| {} | {} | {} | {gain} | {} | {} | {} |",
            c.k,
            c.label(),
            cell(&c.frame_auroc),
            cell(&c.trial_accuracy),
            cell(&c.false_engagements_per_min),
            cell(&c.frame_ece)
        );
    }
    md
}

/// The method to deploy at each k, by the rule `beckon eval model` names a model to deploy
/// with: zero-shot (the model in service) unless another method has a higher mean trial
/// accuracy, or the same with fewer false engagements per minute, or both the same and a higher
/// frame AUROC.
pub fn recommended(cells: &[AdaptationCell]) -> Vec<(usize, &AdaptationCell)> {
    let mut ks: Vec<usize> = cells.iter().map(|c| c.k).collect();
    ks.dedup();
    ks.into_iter()
        .filter_map(|k| {
            let zero = cells.iter().find(|c| c.k == k && c.method == Method::ZeroShot)?;
            let at_k: Vec<&AdaptationCell> =
                std::iter::once(zero).chain(cells.iter().filter(|c| c.k == k && c.method != Method::ZeroShot)).collect();
            let scores: Vec<DeployScore> = at_k
                .iter()
                .map(|c| DeployScore {
                    trial_accuracy: c.trial_accuracy.mean,
                    false_engagements_per_min: c.false_engagements_per_min.mean,
                    frame_auroc: c.frame_auroc.mean,
                })
                .collect();
            Some((k, at_k[to_deploy(&scores)]))
        })
        .collect()
}

/// What the choice of a model to deploy reads of each candidate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DeployScore {
    /// Session trials' accuracy.
    pub trial_accuracy: f64,
    /// False engagements a minute of no-intent tracks.
    pub false_engagements_per_min: f64,
    /// Frame AUROC (NaN when undefined: ranks last).
    pub frame_auroc: f64,
}

/// The candidate to deploy, the first being the model in service: it stays unless another has
/// a higher trial accuracy, or the same with fewer false engagements a minute, or both the same
/// and a higher frame AUROC (of several better ones, the best, the earliest on a tie). The one
/// rule of `eval model` and the adaptation protocol.
pub fn to_deploy(candidates: &[DeployScore]) -> usize {
    let key = |s: &DeployScore| {
        let auroc = if s.frame_auroc.is_nan() { f64::NEG_INFINITY } else { s.frame_auroc };
        (s.trial_accuracy, -s.false_engagements_per_min, auroc)
    };
    let mut best = 0;
    for (i, c) in candidates.iter().enumerate().skip(1) {
        if key(c).partial_cmp(&key(&candidates[best])) == Some(std::cmp::Ordering::Greater) {
            best = i;
        }
    }
    best
}

/// Writes report.json, report.md and `adaptation.png` (frame AUROC and trial accuracy against k
/// per method) into `out`, all or none.
pub fn write_adaptation(out: &std::path::Path, report: &AdaptationReport) -> Result<(), EvalError> {
    use std::fmt::Write;
    let mut md = String::from("# Beckon evaluation: adaptation\n\n");
    let _ = writeln!(md, "{}\n", report.protocol_note);
    let _ = writeln!(md, "- machine: `{}`", serde_json::to_string(&report.machine).unwrap_or_default());
    let _ = writeln!(md, "- seeds: {:?}; wall time {:.0} s\n", report.adaptation.seeds, report.seconds);
    let _ = writeln!(md, "Mean ± sample sd over seeds; every method of a row is tested on the same target sessions.\n");
    md.push_str(&table(&report.cells));
    let _ = writeln!(md, "\nTo deploy at each k (as `eval model` chooses: zero-shot unless another has a higher trial accuracy, then fewer false engagements, then a higher AUROC):");
    for (k, c) in recommended(&report.cells) {
        let _ = writeln!(md, "- k = {k}: {}", c.label());
    }
    crate::report::staged(out, |dir| {
        crate::report::write_json_and_markdown(dir, "report", report, &md)?;
        let series = |what: &str, f: &dyn Fn(&AdaptationCell) -> f64| -> Vec<(String, Vec<(f64, f64)>)> {
            let mut labels: Vec<String> = report.cells.iter().map(AdaptationCell::label).collect();
            labels.dedup();
            let mut seen = std::collections::HashSet::new();
            labels.retain(|l| seen.insert(l.clone()));
            labels
                .into_iter()
                .map(|l| {
                    let pts = report.cells.iter().filter(|c| c.label() == l).map(|c| (c.k as f64, f(c))).collect();
                    (format!("{l} {what}"), pts)
                })
                .collect()
        };
        crate::plots::curves(
            &dir.join("adaptation.png"),
            "frame AUROC (thick) and trial accuracy (thin) on the target's untouched sessions",
            "target sessions given (k)",
            &series("AUROC", &|c| c.frame_auroc.mean),
            &series("trials", &|c| c.trial_accuracy.mean),
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_model_in_service_stays_unless_another_is_strictly_better() {
        let s = |a: f64, fe: f64, auroc: f64| DeployScore { trial_accuracy: a, false_engagements_per_min: fe, frame_auroc: auroc };
        assert_eq!(to_deploy(&[s(0.9, 1.0, 0.9), s(0.9, 1.0, 0.9)]), 0, "a tie keeps the model in service");
        assert_eq!(to_deploy(&[s(0.9, 1.0, 0.9), s(0.95, 3.0, 0.5)]), 1, "trial accuracy first");
        assert_eq!(to_deploy(&[s(0.9, 1.0, 0.9), s(0.9, 0.5, 0.5)]), 1, "then fewer false engagements");
        assert_eq!(to_deploy(&[s(0.9, 1.0, 0.9), s(0.9, 1.0, 0.91), s(0.9, 1.0, 0.95)]), 2, "then AUROC, the best of several");
        assert_eq!(to_deploy(&[s(0.9, 1.0, f64::NAN), s(0.9, 1.0, 0.1)]), 1, "an undefined AUROC ranks last");
        assert_eq!(to_deploy(&[s(0.9, 1.0, 0.9), s(0.8, 0.0, 1.0)]), 0);
    }
}
