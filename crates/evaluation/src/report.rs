//! Reports: `report.json` (every fold's numbers, the protocol, data, seeds, machine) and
//! `report.md` (the paper's table layout, mean +- sd over folds).

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::path::Path;

use serde::Serialize;

use crate::metrics::Confusion;
use crate::protocol::{ExperimentConfig, SplitOutcome};
use crate::{plots, EvalError};
// The shared pieces, where they were (paths used by the binary and tests).
pub use crate::output::{staged, write_json_and_markdown, DataFacts, Summary, TestDataFacts};

/// One configuration's results.
#[derive(Debug, Clone, Serialize)]
pub struct ConfigReport {
    /// Frame-level AUROC.
    pub frame_auroc: Summary,
    /// The share of the test tracks' steps that get a probability (beside every AUROC: frames
    /// without one are not in it).
    pub frame_coverage: Summary,
    /// Frame AUROC at each of [`crate::protocol::ANTICIPATION_OFFSETS_S`] from the labelled onset.
    pub anticipation_auroc: Vec<(f64, Summary)>,
    /// Frame-level macro-F1.
    pub frame_macro_f1: Summary,
    /// Frame-level balanced accuracy.
    pub frame_bal_acc: Summary,
    /// Window-level AUROC.
    pub window_auroc: Summary,
    /// Window-level macro-F1.
    pub window_macro_f1: Summary,
    /// Window-level balanced accuracy.
    pub window_bal_acc: Summary,
    /// Expected calibration error (15 bins) of the scored test frames.
    pub frame_ece: Summary,
    /// Under each stress test: frame AUROC, and the AUROC lost per split (clean - stressed).
    pub stress: Vec<StressSummary>,
    /// Every test session and track as an offline trial of the live rule, pooled over splits
    /// (rates at [`beckon_core::time::RELEASE_RATE_HZ`] when recordings have no timestamps).
    pub trials: crate::offline_trials::OfflineTrials,
    /// The experiment settings.
    pub settings: ExperimentConfig,
    /// Each split's details (sessions, threshold, counts, epochs, timings, confusion).
    pub splits: Vec<SplitOutcome>,
}

impl ConfigReport {
    /// Collects the splits of one configuration.
    pub fn new(settings: ExperimentConfig, splits: Vec<SplitOutcome>) -> Self {
        let f = |g: &dyn Fn(&SplitOutcome) -> f64| Summary::of(splits.iter().map(g).collect());
        Self {
            frame_auroc: f(&|s| s.frame.auroc),
            frame_coverage: f(&|s| s.frame_coverage),
            anticipation_auroc: crate::protocol::ANTICIPATION_OFFSETS_S
                .iter()
                .enumerate()
                .map(|(k, &offset)| (offset, f(&|s| s.anticipation_auroc.get(k).copied().unwrap_or(f64::NAN))))
                .collect(),
            frame_macro_f1: f(&|s| s.frame.macro_f1),
            frame_bal_acc: f(&|s| s.frame.bal_acc),
            window_auroc: f(&|s| s.window.auroc),
            window_macro_f1: f(&|s| s.window.macro_f1),
            window_bal_acc: f(&|s| s.window.bal_acc),
            frame_ece: f(&|s| s.frame_ece),
            stress: settings
                .stress
                .iter()
                .enumerate()
                .map(|(k, &stress)| StressSummary {
                    stress,
                    frame_auroc: f(&|s| s.stress.get(k).map_or(f64::NAN, |o| o.frame.auroc)),
                    frame_auroc_lost: f(&|s| s.frame.auroc - s.stress.get(k).map_or(f64::NAN, |o| o.frame.auroc)),
                    frame_macro_f1: f(&|s| s.stress.get(k).map_or(f64::NAN, |o| o.frame.macro_f1)),
                    window_auroc: f(&|s| s.stress.get(k).map_or(f64::NAN, |o| o.window.auroc)),
                    trial_accuracy: f(&|s| s.stress.get(k).map_or(f64::NAN, |o| o.trial_accuracy)),
                    trial_accuracy_lost: f(&|s| {
                        let clean = crate::protocol::trial_facts(&s.session_trials).0;
                        clean - s.stress.get(k).map_or(f64::NAN, |o| o.trial_accuracy)
                    }),
                    lag_added_s: f(&|s| {
                        let clean = crate::protocol::trial_facts(&s.session_trials).1;
                        match (s.stress.get(k).and_then(|o| o.lag_median_s), clean) {
                            (Some(stressed), Some(clean)) => stressed - clean,
                            _ => f64::NAN,
                        }
                    }),
                    lag_after_onset_s: f(&|s| s.stress.get(k).and_then(|o| o.lag_after_onset_median_s).unwrap_or(f64::NAN)),
                    flicker_per_interaction: f(&|s| s.stress.get(k).map_or(f64::NAN, |o| o.flicker_per_interaction)),
                    false_engagements_per_min: f(&|s| s.stress.get(k).map_or(f64::NAN, |o| o.false_engagements_per_min)),
                })
                .collect(),
            trials: crate::offline_trials::summarise(
                splits
                    .iter()
                    .enumerate()
                    .flat_map(|(i, s)| {
                        s.session_trials.iter().map(move |t| crate::offline_trials::SessionTrial { split: i + 1, ..t.clone() })
                    })
                    .collect(),
                splits.iter().flat_map(|s| s.track_trials.iter().cloned()).collect(),
                splits.iter().map(|s| s.rule).collect(),
                beckon_core::time::RELEASE_RATE_HZ,
            ),
            settings,
            splits,
        }
    }
}

/// One split's test sessions as trials.
fn split_trials(s: &SplitOutcome) -> crate::offline_trials::OfflineTrials {
    crate::offline_trials::summarise(s.session_trials.clone(), s.track_trials.clone(), Vec::new(), beckon_core::time::RELEASE_RATE_HZ)
}

/// One stress test over the splits.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StressSummary {
    /// Which.
    pub stress: crate::stress::Stress,
    /// Frame AUROC under it.
    pub frame_auroc: Summary,
    /// Clean minus stressed frame AUROC, per split (paired).
    pub frame_auroc_lost: Summary,
    /// Frame macro-F1 under it, at the split's threshold.
    pub frame_macro_f1: Summary,
    /// Window AUROC under it.
    pub window_auroc: Summary,
    /// Offline trial accuracy under it.
    pub trial_accuracy: Summary,
    /// Clean minus stressed trial accuracy, per split (paired).
    pub trial_accuracy_lost: Summary,
    /// Stressed minus clean median onset lag, in seconds, per split (paired; NaN where a side
    /// has no lag).
    pub lag_added_s: Summary,
    /// Median lag of the engagements after the onset under it, in seconds, per split.
    pub lag_after_onset_s: Summary,
    /// Disengagements inside labelled interactions per interaction under it.
    pub flicker_per_interaction: Summary,
    /// False engagements per minute under it.
    pub false_engagements_per_min: Summary,
}

/// A whole run of a protocol.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    /// `cross-subject` or `cross-scene`.
    pub protocol: String,
    /// Human description of the protocol as run.
    pub protocol_note: String,
    /// Data: folder, format, sessions, frames, windows.
    pub data: DataFacts,
    /// Seeds used.
    pub seed: u64,
    /// Machine: cores, threads, OS, build.
    pub machine: beckon_core::Machine,
    /// Results keyed `ARCH/FEATURES`.
    pub configs: BTreeMap<String, ConfigReport>,
    /// Wall time of the run.
    pub seconds: f64,
}

fn cell(s: &Summary) -> String {
    if s.mean.is_nan() {
        "n/a".into()
    } else {
        format!("{:.3} ± {:.3}", s.mean, s.sd)
    }
}

/// The paper's table: one row per configuration, mean ± sd over splits (what `eval` prints).
pub fn table(r: &Report) -> String {
    let mut md = String::new();
    let _ = writeln!(
        md,
        "| configuration | Frame F1 (macro) | Frame bal. acc. | Frame AUROC | Coverage | Window F1 (macro) | Window bal. acc. | Window AUROC |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|");
    for (k, c) in &r.configs {
        let _ = writeln!(
            md,
            "| {k} | {} | {} | {} | {} | {} | {} | {} |",
            cell(&c.frame_macro_f1),
            cell(&c.frame_bal_acc),
            cell(&c.frame_auroc),
            cell(&c.frame_coverage),
            cell(&c.window_macro_f1),
            cell(&c.window_bal_acc),
            cell(&c.window_auroc)
        );
    }
    md
}

/// Writes `report.json`, `report.md` and the plots (precision/recall vs tau, onset-aligned
/// probability, a confusion matrix per configuration) into `out`, all or none.
pub fn write_report(out: &Path, report: &Report) -> Result<(), EvalError> {
    staged(out, |dir| write_report_files(dir, report))
}

fn write_report_files(out: &Path, report: &Report) -> Result<(), EvalError> {
    write_json_and_markdown(out, "report", report, &markdown(report))?;
    let mut curves = Vec::new();
    let mut onsets = Vec::new();
    for (key, c) in &report.configs {
        let (p, r) = plots::pr_bands(&c.splits);
        curves.push((key.clone(), p, r));
        onsets.push((key.clone(), plots::onset_median(&c.splits, 30, 30)));
        let mut total = Confusion::default();
        for s in &c.splits {
            total.add(&s.frame.confusion);
        }
        let scores: Vec<(f32, bool)> = c.splits.iter().flat_map(|s| s.frame_scores.iter().copied()).collect();
        let bins = crate::calibration::reliability(&scores, crate::calibration::ECE_BINS);
        let name = format!("reliability_{}.png", key.replace('/', "_"));
        plots::reliability(
            &out.join(name),
            &format!("{key}: reliability, all splits (ECE {:.3})", crate::calibration::ece(&scores, crate::calibration::ECE_BINS)),
            &bins,
        )?;
        let file = format!("confusion_{}.png", key.replace('/', "_"));
        plots::confusion(&out.join(file), &format!("{key}: frames, all splits"), &total)?;
        let fronts: Vec<plots::OperatingCurve> = c
            .splits
            .iter()
            .enumerate()
            .filter_map(|(i, s)| {
                let curve = s.rule_curve.as_ref()?;
                let at = |p: &beckon_models::OperatingPoint| p.lag_s.map(|l| (p.false_engagements_per_min, l));
                Some((format!("split {}", i + 1), curve.front.iter().filter_map(at).collect(), at(&curve.chosen)))
            })
            .collect();
        let losses: Vec<plots::LossCurve> = c
            .splits
            .iter()
            .enumerate()
            .filter(|(_, s)| !s.history.is_empty())
            .map(|(i, s)| {
                let train = s.history.iter().map(|e| (e.epoch as f64, e.train_loss)).collect();
                let valid = s.history.iter().filter_map(|e| Some((e.epoch as f64, e.valid_loss?))).collect();
                (format!("split {}", i + 1), train, valid, s.kept_epoch)
            })
            .collect();
        if !losses.is_empty() {
            plots::loss_curves(
                &out.join(format!("losses_{}.png", key.replace('/', "_"))),
                &format!("{key}: loss per epoch, kept epoch ringed"),
                &losses,
            )?;
        }
        if !fronts.is_empty() {
            plots::operating_curves(
                &out.join(format!("operating_curve_{}.png", key.replace('/', "_"))),
                &format!("{key}: the rules' lag vs false engagements on validation, chosen ringed"),
                &fronts,
            )?;
        }
    }
    plots::precision_recall(
        &out.join("precision_recall_vs_tau.png"),
        &format!("{}: precision / recall vs tau (mean ± sd over splits)", report.protocol),
        &curves,
    )?;
    plots::onset_aligned(&out.join("onset_aligned.png"), &format!("{}: median p(intent) around intent onset", report.protocol), &onsets)?;
    Ok(())
}

/// The Markdown report.
pub fn markdown(r: &Report) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# Beckon evaluation: {}\n", r.protocol);
    let _ = writeln!(md, "{}\n", r.protocol_note);
    let _ = writeln!(md, "- data: `{}`", serde_json::to_string(&r.data).unwrap_or_default());
    let _ = writeln!(md, "- seed: {}", r.seed);
    let _ = writeln!(md, "- machine: `{}`", serde_json::to_string(&r.machine).unwrap_or_default());
    let _ = writeln!(md, "- wall time: {:.0} s\n", r.seconds);
    let _ = writeln!(md, "Mean ± sample sd over splits.\n");
    md.push_str(&table(r));
    let _ = writeln!(
        md,
        "\n## Anticipation\n\nFrame AUROC of each intent track's probability this many seconds from its labelled onset against every scored no-intent frame.\n"
    );
    let offsets: Vec<String> = crate::protocol::ANTICIPATION_OFFSETS_S.iter().map(|o| format!("{o:+.0} s")).collect();
    let _ = writeln!(md, "| configuration | {} |\n|---|{}", offsets.join(" | "), "---|".repeat(offsets.len()));
    for (k, c) in &r.configs {
        let cells: Vec<String> = c.anticipation_auroc.iter().map(|(_, s)| cell(s)).collect();
        let _ = writeln!(md, "| {k} | {} |", cells.join(" | "));
    }
    let pairs: Vec<(&String, &ConfigReport, &ConfigReport)> =
        r.configs.iter().filter_map(|(k, c)| r.configs.get(&format!("{k}+rvae")).map(|a| (k, c, a))).collect();
    if !pairs.is_empty() {
        let _ = writeln!(md, "\n## MINT-RVAE rebalancing: without vs with (delta = with - without)\n");
        let _ = writeln!(md, "| configuration | frame AUROC | frame F1 | window AUROC | window F1 |");
        let _ = writeln!(md, "|---|---|---|---|---|");
        for (k, c, a) in pairs {
            let d = |x: &Summary, y: &Summary| {
                if x.mean.is_nan() || y.mean.is_nan() {
                    "n/a".to_owned()
                } else {
                    format!("{:.3} -> {:.3} ({:+.3})", x.mean, y.mean, y.mean - x.mean)
                }
            };
            let _ = writeln!(
                md,
                "| {k} | {} | {} | {} | {} |",
                d(&c.frame_auroc, &a.frame_auroc),
                d(&c.frame_macro_f1, &a.frame_macro_f1),
                d(&c.window_auroc, &a.window_auroc),
                d(&c.window_macro_f1, &a.window_macro_f1)
            );
        }
    }
    let _ = writeln!(
        md,
        "\n## Calibration\n\nExpected calibration error of the scored test frames (15 equal-width bins; `reliability_*.png`).\n"
    );
    let _ = writeln!(md, "| configuration | frame ECE | temperature (per split) |\n|---|---|---|");
    for (k, c) in &r.configs {
        let temps: Vec<String> = c.splits.iter().map(|s| s.temperature.map_or("—".into(), |t| format!("{t:.2}"))).collect();
        let _ = writeln!(md, "| {k} | {} | {} |", cell(&c.frame_ece), temps.join(", "));
    }
    let _ = writeln!(
        md,
        "\n## Offline trials\n\nEvery test session is a trial of the live engagement rule (detected: an engage fired; interaction: its labels hold \
         intent), pooled over splits; false engagements per minute of observed no-intent tracks, in the frames' times (recordings \
         without times, the release: {} fps).\n",
        beckon_core::time::RELEASE_RATE_HZ
    );
    let _ = writeln!(md, "| configuration | sessions TP/FP/TN/FN | accuracy | precision | recall | F1 | track accuracy | track recall | false engagements / min | rule per split |");
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|");
    for (k, c) in &r.configs {
        let (t, s) = (&c.trials, &c.trials.sessions);
        let rules: Vec<String> = t
            .split_rules
            .iter()
            .map(|r| {
                let gate = r.gate.map(|g| format!(" lateral<={} scale>={}", g.max_lateral_speed, g.min_scale_rate)).unwrap_or_default();
                format!("{:.2}/{:.2}s of {:.2}s/<{:.2} for {:.2}s{gate}", r.tau, r.engage_s, r.window_s, r.release_tau, r.release_s)
            })
            .collect();
        let _ = writeln!(
            md,
            "| {k} | {}/{}/{}/{} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {:.3} | {} |",
            s.confusion.tp,
            s.confusion.fp,
            s.confusion.tn,
            s.confusion.fn_,
            s.accuracy,
            s.precision,
            s.recall,
            s.f1,
            t.tracks.accuracy,
            t.tracks.recall,
            t.false_engagements_per_min,
            rules.join(", ")
        );
    }
    let _ = writeln!(md, "\nRule: tau / seconds above it within a window to engage / release threshold and seconds below it to release.");
    let stressed: Vec<_> = r.configs.iter().filter(|(_, c)| !c.stress.is_empty()).collect();
    if !stressed.is_empty() {
        let _ = writeln!(md, "\n## Stress tests: the same models on a changed test side\n");
        let _ = writeln!(
            md,
            "| configuration | stress | frame AUROC | AUROC lost (clean - stressed) | frame F1 | window AUROC | trial accuracy | trials lost | onset lag added (s) | lag after onset (s) | flicker / interaction | false engagements / min |"
        );
        let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|---|");
        for (k, c) in stressed {
            let _ = writeln!(
                md,
                "| {k} | none | {} | — | {} | {} | {} | — | — | {} | {} | {} |",
                cell(&c.frame_auroc),
                cell(&c.frame_macro_f1),
                cell(&c.window_auroc),
                cell(&Summary::of(c.splits.iter().map(|s| crate::protocol::trial_facts(&s.session_trials).0).collect())),
                cell(&Summary::of(
                    c.splits.iter().map(|s| split_trials(s).sessions.lag.after_onset_median_s.unwrap_or(f64::NAN)).collect()
                )),
                cell(&Summary::of(c.splits.iter().map(|s| split_trials(s).flicker_per_interaction).collect())),
                cell(&Summary::of(c.splits.iter().map(|s| split_trials(s).false_engagements_per_min).collect()))
            );
            for s in &c.stress {
                let _ = writeln!(
                    md,
                    "| {k} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                    s.stress.name(),
                    cell(&s.frame_auroc),
                    cell(&s.frame_auroc_lost),
                    cell(&s.frame_macro_f1),
                    cell(&s.window_auroc),
                    cell(&s.trial_accuracy),
                    cell(&s.trial_accuracy_lost),
                    cell(&s.lag_added_s),
                    cell(&s.lag_after_onset_s),
                    cell(&s.flicker_per_interaction),
                    cell(&s.false_engagements_per_min)
                );
            }
        }
    }
    for (k, c) in &r.configs {
        let s = &c.settings;
        let _ = writeln!(md, "\n## {k}\n");
        let _ = writeln!(
            md,
            "Model: {:?} d_hidden {} (Transformer d_ff {}, heads {}); {} epochs max, batch {}, lr {}, weight decay {}, Adam eps {}, patience {:?}; train stride {}; tau {} ({}).\n",
            s.arch, s.model.d_hidden, s.model.d_ff, s.model.n_heads, s.train.epochs, s.train.batch_size, s.train.learning_rate, s.train.weight_decay, s.train.adam_epsilon, s.train.patience, s.train_stride, s.tau,
            if s.tune_threshold { "tuned on validation sessions" } else { "fixed" }
        );
        if let Some(a) = &s.augment {
            let _ = writeln!(
                md,
                "MINT-RVAE: {} epochs, KL warm-up {} epochs, eta_max {}, free bits {}, weights {}/{}/{}, target intent share {}.\n",
                a.train.epochs,
                a.train.loss.warmup_epochs,
                a.train.loss.eta_max,
                a.train.loss.free_bits,
                a.train.loss.alpha_pose,
                a.train.loss.alpha_emotion,
                a.train.loss.alpha_intent,
                a.target_share
            );
        }
        let _ = writeln!(md, "| split | test sessions | train windows | test frames | tau | epochs (kept) | train s | frame AUROC | frame F1 | window AUROC | window F1 | frame TP/FP/TN/FN |");
        let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|---|");
        for (i, sp) in c.splits.iter().enumerate() {
            let cf = sp.frame.confusion;
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {:.2} | {} ({}) | {:.0} | {:.3} | {:.3} | {:.3} | {:.3} | {}/{}/{}/{} |",
                i + 1,
                sp.test_sessions.len(),
                sp.train_windows,
                sp.test_windows,
                sp.threshold,
                sp.epochs_run,
                sp.kept_epoch,
                sp.train_seconds,
                sp.frame.auroc,
                sp.frame.macro_f1,
                sp.window.auroc,
                sp.window.macro_f1,
                cf.tp,
                cf.fp,
                cf.tn,
                cf.fn_
            );
        }
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn summary_uses_sample_sd_and_skips_nan() {
        let s = Summary::of(vec![0.8, 0.9, f64::NAN, 1.0]);
        assert!((s.mean - 0.9).abs() < 1e-12);
        assert!((s.sd - 0.1).abs() < 1e-12);
        assert_eq!(s.folds.len(), 4);
    }
}
