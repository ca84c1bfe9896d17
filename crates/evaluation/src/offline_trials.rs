//! Offline trials: the paper's deployment protocol (Table III) on recorded sessions. Every
//! held-out session of a cross-subject split is a trial; its tracked observations are streamed
//! through exactly the live engagement code (`beckon_runtime::IntentRuntime`: the per-track
//! `Streamer` and the engage/disengage rule), and the trial counts as an interaction when its
//! labels contain intent. Detected = an `engage` fired.
//!
//! Beyond the session-level confusion it reports, per track, whether tracks with intent engaged
//! and tracks without did not; false engagements per minute of observed no-intent tracks; and
//! the engagement's lead or lag against the labelled onset (negative: before the onset).

use beckon_core::Session;
use beckon_features::{FeatureSet, TrackSequence};
use beckon_models::checkpoint::Checkpoint;
use beckon_runtime::{EngagementConfig, EventKind};
use serde::Serialize;

use crate::protocol::{fit, ExperimentConfig, Split};
use crate::EvalError;
// The rule's trials, where they were (paths used by the binary and tests).
pub use crate::rule_trials::*;

/// The engagement rule for `fitted`'s model chosen again on `valid` — sessions it did not train
/// on, such as the validation sessions of the model it was fine-tuned from — by
/// [`tune_rule`]'s ranking, from the paper's rule at its threshold. Fine-tuning moves the
/// probabilities under a rule chosen for the model before it (docs/history.md).
pub fn rule_on(fitted: &crate::protocol::Fitted, valid: &[TrackSequence], set: FeatureSet, gates: bool, ranking: RuleRanking) -> RuleCurve {
    let probs = live_probabilities(&fitted.model, valid, &fitted.standardiser, set, fitted.temperature, fitted.feed.first);
    tune_rule_on_curve(valid, &probs, EngagementConfig::paper(fitted.threshold), gates, ranking)
}

/// How the offline trials run.
#[derive(Debug, Clone, PartialEq)]
pub struct OfflineTrialsConfig {
    /// Frames per second of recordings without times (the release).
    pub fps: f64,
    /// Fixed tau for every split; `None`: the split's rule (tuned, or the paper's at the fitted
    /// threshold).
    pub tau: Option<f32>,
    /// Seconds above tau within the rule's window to engage; `None`: the split's rule.
    pub engage_s: Option<f32>,
    /// Seconds below the release threshold that release; `None`: the split's rule.
    pub release_s: Option<f32>,
}

impl OfflineTrialsConfig {
    /// `rule` with this configuration's overrides (a fixed tau releases at itself).
    pub fn rule(&self, rule: EngagementConfig) -> EngagementConfig {
        let engage_s = self.engage_s.unwrap_or(rule.engage_s);
        EngagementConfig {
            tau: self.tau.unwrap_or(rule.tau),
            release_tau: self.tau.unwrap_or(rule.release_tau),
            engage_s,
            window_s: rule.window_s.max(engage_s),
            release_s: self.release_s.unwrap_or(rule.release_s),
            gate: rule.gate,
        }
    }
}

/// Runs the offline trials of `cfg` on `splits` (sessions by id): per split, `fit` on the
/// training sessions (the one training path), then every test session streamed through the live
/// engagement code, frame by frame. `progress(split index)` is called after each split.
pub fn run_offline_trials(
    sessions: &[Session],
    sequences: &[TrackSequence],
    splits: &[Split],
    cfg: &ExperimentConfig,
    trials: &OfflineTrialsConfig,
    progress: &mut dyn FnMut(usize),
) -> Result<OfflineTrials, EvalError> {
    let (mut session_trials, mut track_trials, mut split_rules) = (Vec::new(), Vec::new(), Vec::new());
    for (i, (train_ids, test_ids)) in splits.iter().enumerate() {
        let (train, test) = crate::protocol::split_sides(sequences, train_ids, test_ids)?;
        let fitted = fit(&train, cfg, &mut |_| {})?;
        let rule = trials.rule(fitted.rule());
        if let Some(problem) = rule.problem() {
            return Err(EvalError::Sessions(format!("engagement rule: {problem}")));
        }
        split_rules.push(rule);
        // Streamed as `run` would stream the checkpoint `train` makes of this configuration,
        // with the rule the trials asked for.
        let mut header = fitted.header(cfg, serde_json::Value::Null);
        header.engagement = Some(rule);
        let checkpoint = beckon_models::live(&Checkpoint { header, model: fitted.model })?;
        let mut decided: Vec<TrackDecisions> = vec![TrackDecisions::default(); test.len()];
        for session in sessions.iter().filter(|s| test_ids.contains(&s.meta.id)) {
            for e in stream_session(&checkpoint, rule, session, trials.fps) {
                let Some(k) = test.iter().position(|s| s.session == session.meta.id && s.track == e.track) else { continue };
                let labelled_intent = || test[k].frames.iter().position(|&f| u64::from(f) == e.frame).is_some_and(|i| test[k].labels[i]);
                match (e.event, e.reason) {
                    (EventKind::Engage, _) => decided[k].engages.push(e.frame as u32),
                    (EventKind::Disengage, Some(beckon_runtime::DisengageReason::IntentFell)) if labelled_intent() => {
                        decided[k].flicker += 1
                    }
                    _ => {}
                }
            }
        }
        let (s, t) = score_trials(&test, &decided, i + 1);
        session_trials.extend(s);
        track_trials.extend(t);
        progress(i);
    }
    Ok(summarise(session_trials, track_trials, split_rules, trials.fps))
}

/// `offline_trials.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OfflineTrialsReport {
    /// How the trials were run.
    pub protocol_note: String,
    /// The data.
    pub data: crate::output::DataFacts,
    /// The seed of folds and models.
    pub seed: u64,
    /// The model configuration (key `ARCH/FEATURES`).
    pub config: String,
    /// The configuration itself.
    pub settings: ExperimentConfig,
    /// The outcome.
    pub trials: OfflineTrials,
    /// Where it ran.
    pub machine: beckon_core::Machine,
    /// Wall time.
    pub seconds: f64,
}

/// The report's account of offline trials under a cross-subject `folds`-fold split of a model
/// of `cfg`, its times at `fps`.
pub fn protocol_note(folds: usize, fps: f64, cfg: &ExperimentConfig) -> String {
    format!(
        "Offline trials under the cross-subject stratified group {folds}-fold split by session: per fold, the model is fitted on the \
         training sessions (tau {}; engagement rule {}), and every test session is streamed frame by frame through the live \
         engagement code (the rule of each split is in the table). Times assume {fps} fps.",
        if cfg.tune_threshold { "tuned on validation sessions" } else { "fixed" },
        if cfg.tune_rule { "tuned on validation sessions" } else { "the paper's unless set" }
    )
}

/// The Markdown summary of a report.
pub fn offline_trials_markdown(r: &OfflineTrialsReport) -> String {
    use std::fmt::Write as _;
    let t = &r.trials;
    let mut md = format!(
        "# Offline trials: {}\n\n{}\n\n- data: `{}` ({} sessions)\n- seed: {}\n- fps for times: {}\n\n",
        r.config, r.protocol_note, r.data.dir, r.data.sessions, r.seed, t.fps
    );
    let _ = writeln!(md, "| level | TP | FP | TN | FN | accuracy | precision | recall | F1 | lag median (frames) | lag p90 (frames) |");
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|---|");
    for (name, l) in [("sessions", &t.sessions), ("tracks", &t.tracks)] {
        let c = l.confusion;
        let f = |v: Option<f64>| v.map_or("—".into(), |v| format!("{v:.0}"));
        let _ = writeln!(
            md,
            "| {name} | {} | {} | {} | {} | {:.3} | {:.3} | {:.3} | {:.3} | {} | {} |",
            c.tp,
            c.fp,
            c.tn,
            c.fn_,
            l.accuracy,
            l.precision,
            l.recall,
            l.f1,
            f(l.lag.median_frames),
            f(l.lag.p90_frames)
        );
    }
    let rules: Vec<String> = t.split_rules.iter().map(EngagementConfig::to_string).collect();
    let _ = writeln!(md, "\nEngagement rule per split: {}.", rules.join("; "));
    let _ = writeln!(
        md,
        "\nFalse engagements: {:.3} per minute of observed no-intent tracks ({:.1} minutes at {} fps).",
        t.false_engagements_per_min, t.no_intent_track_minutes, t.fps
    );
    let _ = writeln!(md, "\n| session | split | interaction | engaged | engagements | false | onset frame | first engage | lag (frames) |\n|---|---|---|---|---|---|---|---|---|");
    for s in &t.session_trials {
        let o = |v: Option<u32>| v.map_or("—".into(), |v| v.to_string());
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            s.session,
            s.split,
            s.interaction,
            s.detected,
            s.engagements,
            s.false_engagements,
            o(s.onset_frame),
            o(s.first_engage_frame),
            s.lag_frames.map_or("—".into(), |v| v.to_string())
        );
    }
    md
}

/// Writes `offline_trials.json` and `offline_trials.md` into `out`, both or neither.
pub fn write_offline_trials(out: &std::path::Path, r: &OfflineTrialsReport) -> Result<(), EvalError> {
    crate::output::staged(out, |dir| crate::output::write_json_and_markdown(dir, "offline_trials", r, &offline_trials_markdown(r)))
}
