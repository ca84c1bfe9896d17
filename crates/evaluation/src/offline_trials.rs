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
use beckon_features::{FeatureSet, Standardiser, TrackSequence, WINDOW_LEN};
use beckon_models::checkpoint::{Checkpoint, CheckpointHeader};
use beckon_models::{ApproachGate, TemporalModel};
use beckon_runtime::{live_stretches, Engagement, EngagementConfig, Event, EventKind, Transition, FORGET_AFTER_FRAMES};
use serde::Serialize;

use crate::metrics::Confusion;
use crate::protocol::{fit, ExperimentConfig, Split};
use crate::trials::TrialCounts;
use crate::EvalError;

/// The frame rate assumed for times and rates where recordings carry none (the release).
pub const ASSUMED_FPS: f64 = 10.0;

/// One session as a trial.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct SessionTrial {
    /// Session id.
    pub session: String,
    /// The split (1-based) it was tested in.
    pub split: usize,
    /// Whether any of its frames is labelled intent.
    pub interaction: bool,
    /// Whether an `engage` fired.
    pub detected: bool,
    /// `engage` events.
    pub engagements: usize,
    /// `engage` events on tracks with no intent label.
    pub false_engagements: usize,
    /// Frame of the first `engage`.
    pub first_engage_frame: Option<u32>,
    /// First frame labelled intent.
    pub onset_frame: Option<u32>,
    /// First engage minus onset, in frames (interaction sessions that engaged).
    pub lag_frames: Option<i64>,
    /// Frames with a labelled, tracked person.
    pub frames: usize,
}

/// One track as a trial.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct TrackTrial {
    /// Session id.
    pub session: String,
    /// Track id.
    pub track: u32,
    /// Whether any of its frames is labelled intent.
    pub intent: bool,
    /// Whether it engaged.
    pub engaged: bool,
    /// Frames it was observed in.
    pub frames: usize,
    /// Its first engage minus its first intent frame, in frames.
    pub lag_frames: Option<i64>,
}

/// Median and 90th percentile (nearest rank) of lags, in frames and seconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LagSummary {
    /// How many lags.
    pub n: usize,
    /// Median lag in frames.
    pub median_frames: Option<f64>,
    /// 90th percentile of the lag in frames.
    pub p90_frames: Option<f64>,
    /// Median lag in seconds at the report's frame rate.
    pub median_s: Option<f64>,
    /// 90th percentile in seconds.
    pub p90_s: Option<f64>,
}

impl LagSummary {
    fn of(lags: &[i64], fps: f64) -> Self {
        let mut v: Vec<f64> = lags.iter().map(|&l| l as f64).collect();
        v.sort_by(f64::total_cmp);
        let (m, p90) = (beckon_runtime::bench::nearest_rank(&v, 0.5), beckon_runtime::bench::nearest_rank(&v, 0.9));
        Self { n: v.len(), median_frames: m, p90_frames: p90, median_s: m.map(|x| x / fps), p90_s: p90.map(|x| x / fps) }
    }
}

/// Counts and rates of one level (sessions or tracks).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct LevelOutcome {
    /// Confusion of detected vs interaction.
    pub confusion: TrialCounts,
    /// Accuracy.
    pub accuracy: f64,
    /// Precision.
    pub precision: f64,
    /// Recall.
    pub recall: f64,
    /// F1.
    pub f1: f64,
    /// Engagement lag against the labelled onset.
    pub lag: LagSummary,
}

impl LevelOutcome {
    fn of(detected: impl Iterator<Item = bool>, truth: impl Iterator<Item = bool>, lags: &[i64], fps: f64) -> Self {
        let c = Confusion::of(detected, truth);
        Self {
            confusion: c.into(),
            accuracy: c.accuracy(),
            precision: c.precision(),
            recall: c.recall(),
            f1: c.f1(),
            lag: LagSummary::of(lags, fps),
        }
    }
}

/// What the offline trials of one configuration gave.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OfflineTrials {
    /// The frame rate used for times (the release has no timestamps).
    pub fps: f64,
    /// Session-level outcome.
    pub sessions: LevelOutcome,
    /// Track-level outcome.
    pub tracks: LevelOutcome,
    /// `engage` events on no-intent tracks per minute those tracks were observed.
    pub false_engagements_per_min: f64,
    /// Minutes of observed no-intent tracks.
    pub no_intent_track_minutes: f64,
    /// Every session.
    pub session_trials: Vec<SessionTrial>,
    /// Every track.
    pub track_trials: Vec<TrackTrial>,
    /// The engagement rule of each split.
    pub split_rules: Vec<EngagementConfig>,
}

/// Streams `session` through a fresh `IntentRuntime` of `checkpoint` with `rule`: its events
/// (the final disengages included), frame by frame as the robot would see them.
pub fn stream_session(checkpoint: &Checkpoint, rule: EngagementConfig, session: &Session, fps: f64) -> Vec<Event> {
    let mut events = Vec::new();
    let end = beckon_runtime::stream_session(checkpoint, rule, session, fps, |_, e, _| events.extend(e));
    events.extend(end);
    events
}

/// Per step of each sequence, the probability the live runtime gives it (`None` for the first
/// 14 steps of each live stretch, which have no full window yet): the batch scores of windows
/// that never cross a gap the runtime forgets a track over, so equal to what `Streamer` streams.
pub fn live_probabilities(
    model: &TemporalModel,
    seqs: &[TrackSequence],
    st: &Standardiser,
    set: FeatureSet,
    temperature: Option<f64>,
) -> Vec<Vec<Option<f32>>> {
    let (mut pieces, mut owner) = (Vec::new(), Vec::new());
    for (i, s) in seqs.iter().enumerate() {
        for r in live_stretches(&s.frames, FORGET_AFTER_FRAMES) {
            pieces.push(TrackSequence {
                session: s.session.clone(),
                scene: s.scene.clone(),
                track: s.track,
                frames: s.frames[r.clone()].to_vec(),
                features: s.features[r.clone()].to_vec(),
                labels: s.labels[r.clone()].to_vec(),
            });
            owner.push((i, r.start));
        }
    }
    let (w, p) = crate::protocol::scores(model, &pieces, st, set);
    let mut out: Vec<Vec<Option<f32>>> = seqs.iter().map(|s| vec![None; s.frames.len()]).collect();
    for (k, wr) in w.iter().enumerate() {
        let (i, offset) = owner[wr.sequence];
        let v = p[k * WINDOW_LEN + WINDOW_LEN - 1];
        out[i][offset + wr.start + WINDOW_LEN - 1] = Some(temperature.map_or(v, |t| crate::calibration::apply_temperature(v, t)));
    }
    out
}

/// The frames at which `seq` engages under `rule`, given its live probabilities: the runtime's
/// rule state, restarted with each live stretch as the runtime restarts it.
pub fn engage_frames(seq: &TrackSequence, probs: &[Option<f32>], rule: &EngagementConfig) -> Vec<u32> {
    let mut out = Vec::new();
    for r in live_stretches(&seq.frames, FORGET_AFTER_FRAMES) {
        let mut state = Engagement::default();
        for i in r {
            if probs[i].is_some_and(|p| state.update(p, &seq.features[i], rule) == Some(Transition::Engage)) {
                out.push(seq.frames[i]);
            }
        }
    }
    out
}

/// Scores trials: each sequence with the frames it engaged at. A session is an interaction when
/// any of its frames is labelled intent; sessions in first-seen order, tested in `split`.
pub fn score_trials(seqs: &[TrackSequence], engages: &[Vec<u32>], split: usize) -> (Vec<SessionTrial>, Vec<TrackTrial>) {
    let tracks: Vec<TrackTrial> = seqs
        .iter()
        .zip(engages)
        .map(|(s, e)| {
            let onset = s.labels.iter().position(|&l| l).map(|i| s.frames[i]);
            TrackTrial {
                session: s.session.clone(),
                track: s.track,
                intent: onset.is_some(),
                engaged: !e.is_empty(),
                frames: s.frames.len(),
                lag_frames: onset.zip(e.first()).map(|(o, &f)| i64::from(f) - i64::from(o)),
            }
        })
        .collect();
    let mut sessions: Vec<&str> = seqs.iter().map(|s| s.session.as_str()).collect();
    sessions.dedup();
    let trials = sessions
        .into_iter()
        .map(|id| {
            let of = || seqs.iter().zip(engages).zip(&tracks).filter(move |((s, _), _)| s.session == id);
            let onset = of().filter_map(|((s, _), _)| s.labels.iter().position(|&l| l).map(|i| s.frames[i])).min();
            let first = of().filter_map(|((_, e), _)| e.first().copied()).min();
            let mut frames: Vec<u32> = of().flat_map(|((s, _), _)| s.frames.iter().copied()).collect();
            frames.sort_unstable();
            frames.dedup();
            SessionTrial {
                session: id.to_owned(),
                split,
                interaction: onset.is_some(),
                detected: first.is_some(),
                engagements: of().map(|((_, e), _)| e.len()).sum(),
                false_engagements: of().filter(|(_, t)| !t.intent).map(|((_, e), _)| e.len()).sum(),
                first_engage_frame: first,
                onset_frame: onset,
                lag_frames: onset.zip(first).map(|(o, f)| i64::from(f) - i64::from(o)),
                frames: frames.len(),
            }
        })
        .collect();
    (trials, tracks)
}

/// The trials of `seqs` under `rule`, scored from their live probabilities (see
/// [`live_probabilities`]): what streaming every session through the runtime gives, without
/// streaming (the test `replayed_trials_equal_streamed_trials` holds the two together).
pub fn replay_trials(
    seqs: &[TrackSequence],
    probs: &[Vec<Option<f32>>],
    rule: &EngagementConfig,
    split: usize,
) -> (Vec<SessionTrial>, Vec<TrackTrial>) {
    let engages: Vec<Vec<u32>> = seqs.iter().zip(probs).map(|(s, p)| engage_frames(s, p, rule)).collect();
    score_trials(seqs, &engages, split)
}

/// The candidate rules [`tune_rule`] ranks: tau 0.30..=0.90 in steps of 0.05, 5, 7, 9 or 11 of
/// 15 frames to engage, release at 1, 3 or 5 (below the engage level); with `gates`, each of
/// them also under every gate of [`gate_grid`].
pub fn rule_grid(gates: bool) -> Vec<EngagementConfig> {
    let gate_options: Vec<Option<ApproachGate>> =
        std::iter::once(None).chain(if gates { gate_grid() } else { Vec::new() }.into_iter().map(Some)).collect();
    let mut out = Vec::new();
    for gate in gate_options {
        for engage_frames in [5, 7, 9, 11] {
            for release_frames in [1, 3, 5].into_iter().filter(|&r| r < engage_frames) {
                for t in 6..=18 {
                    out.push(EngagementConfig { tau: t as f32 / 20.0, engage_frames, release_frames, gate });
                }
            }
        }
    }
    out
}

/// The approach gates [`tune_rule`] may add: lateral speed at most 0.2, 0.3 or 0.45 box heights
/// per second or any, and scale rate at least -0.1 or -0.05 per second or any (not both any).
/// Why these: on the release, 95 % of intent frames move sideways at most 0.25 box heights/s
/// and 95 % have a scale rate above -0.02/s, where a quarter of no-intent frames move faster
/// than 0.16 and a tenth shrink faster than -0.056 (times at the assumed 10 fps).
pub fn gate_grid() -> Vec<ApproachGate> {
    let mut out = Vec::new();
    for max_lateral_speed in [0.2, 0.3, 0.45, f32::INFINITY] {
        for min_scale_rate in [-0.1, -0.05, f32::NEG_INFINITY] {
            if max_lateral_speed.is_finite() || min_scale_rate.is_finite() {
                out.push(ApproachGate { max_lateral_speed, min_scale_rate });
            }
        }
    }
    out
}

/// The engagement rule for a model, chosen on validation sessions (never a test fold) by a rule
/// declared before any result was seen: highest session-level trial accuracy; among those, the
/// highest track-level accuracy; then the fewest false engagements per minute; then the
/// candidate closest to `preferred` (the paper's rule at the model's threshold): no gate before
/// a gate, then fewest changes to engage frames, then release, then tau. With `gates`, the
/// candidates include [`gate_grid`]'s gates.
pub fn tune_rule(
    seqs: &[TrackSequence],
    probs: &[Vec<Option<f32>>],
    preferred: EngagementConfig,
    fps: f64,
    gates: bool,
) -> EngagementConfig {
    let distance = |r: &EngagementConfig| {
        (
            r.gate != preferred.gate,
            r.engage_frames.abs_diff(preferred.engage_frames),
            r.release_frames.abs_diff(preferred.release_frames),
            (r.tau - preferred.tau).abs(),
        )
    };
    let mut grid = rule_grid(gates);
    grid.push(preferred);
    grid.sort_by(|a, b| distance(a).partial_cmp(&distance(b)).unwrap_or(std::cmp::Ordering::Equal));
    let mut best: Option<((f64, f64, f64), EngagementConfig)> = None;
    for rule in grid {
        let (s, t) = replay_trials(seqs, probs, &rule, 0);
        let o = summarise(s, t, vec![rule], fps);
        let key = (o.sessions.accuracy, o.tracks.accuracy, -o.false_engagements_per_min);
        // Strictly better only: ties keep the candidate nearer the preferred rule.
        if best.as_ref().is_none_or(|(k, _)| key > *k) {
            best = Some((key, rule));
        }
    }
    best.map_or(preferred, |(_, r)| r)
}

/// The engagement rule for `fitted`'s model chosen again on `valid` — sessions it did not train
/// on, such as the validation sessions of the model it was fine-tuned from — by
/// [`tune_rule`]'s ranking, from the paper's rule at its threshold. Fine-tuning moves the
/// probabilities under a rule chosen for the model before it (docs/results.md).
pub fn rule_on(fitted: &crate::protocol::Fitted, valid: &[TrackSequence], set: FeatureSet, gates: bool) -> EngagementConfig {
    let probs = live_probabilities(&fitted.model, valid, &fitted.standardiser, set, fitted.temperature);
    tune_rule(valid, &probs, EngagementConfig::paper(fitted.threshold), ASSUMED_FPS, gates)
}

/// How the offline trials run.
#[derive(Debug, Clone, PartialEq)]
pub struct OfflineTrialsConfig {
    /// Frames per second for times and rates.
    pub fps: f64,
    /// Fixed tau for every split; `None`: the split's rule (tuned, or the paper's at the fitted
    /// threshold).
    pub tau: Option<f32>,
    /// Frames above tau among the last 15 to engage; `None`: the split's rule.
    pub engage_frames: Option<usize>,
    /// An engaged track disengages at or below this many; `None`: the split's rule.
    pub release_frames: Option<usize>,
}

impl OfflineTrialsConfig {
    /// `rule` with this configuration's overrides.
    pub fn rule(&self, rule: EngagementConfig) -> EngagementConfig {
        EngagementConfig {
            tau: self.tau.unwrap_or(rule.tau),
            engage_frames: self.engage_frames.unwrap_or(rule.engage_frames),
            release_frames: self.release_frames.unwrap_or(rule.release_frames),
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
        let mut header =
            CheckpointHeader::new(cfg.model.clone(), cfg.features, fitted.standardiser, fitted.threshold, serde_json::Value::Null);
        header.temperature = fitted.temperature.map(|t| t as f32);
        header.engagement = Some(rule);
        let checkpoint = Checkpoint { header, model: fitted.model };
        let mut engages: Vec<Vec<u32>> = vec![Vec::new(); test.len()];
        for session in sessions.iter().filter(|s| test_ids.contains(&s.meta.id)) {
            for e in stream_session(&checkpoint, rule, session, trials.fps).iter().filter(|e| e.event == EventKind::Engage) {
                if let Some(k) = test.iter().position(|s| s.session == session.meta.id && s.track == e.track) {
                    engages[k].push(e.frame as u32);
                }
            }
        }
        let (s, t) = score_trials(&test, &engages, i + 1);
        session_trials.extend(s);
        track_trials.extend(t);
        progress(i);
    }
    Ok(summarise(session_trials, track_trials, split_rules, trials.fps))
}

/// The report of scored trials.
pub fn summarise(
    session_trials: Vec<SessionTrial>,
    track_trials: Vec<TrackTrial>,
    split_rules: Vec<EngagementConfig>,
    fps: f64,
) -> OfflineTrials {
    let session_lags: Vec<i64> = session_trials.iter().filter_map(|t| t.lag_frames).collect();
    let track_lags: Vec<i64> = track_trials.iter().filter_map(|t| t.lag_frames).collect();
    let no_intent_frames: usize = track_trials.iter().filter(|t| !t.intent).map(|t| t.frames).sum();
    let minutes = no_intent_frames as f64 / fps / 60.0;
    let false_engagements: usize = session_trials.iter().map(|t| t.false_engagements).sum();
    OfflineTrials {
        fps,
        sessions: LevelOutcome::of(
            session_trials.iter().map(|t| t.detected),
            session_trials.iter().map(|t| t.interaction),
            &session_lags,
            fps,
        ),
        tracks: LevelOutcome::of(track_trials.iter().map(|t| t.engaged), track_trials.iter().map(|t| t.intent), &track_lags, fps),
        false_engagements_per_min: if minutes > 0.0 { false_engagements as f64 / minutes } else { 0.0 },
        no_intent_track_minutes: minutes,
        session_trials,
        track_trials,
        split_rules,
    }
}

/// `offline_trials.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OfflineTrialsReport {
    /// How the trials were run.
    pub protocol_note: String,
    /// The data.
    pub data: crate::report::DataFacts,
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
    crate::report::staged(out, |dir| crate::report::write_json_and_markdown(dir, "offline_trials", r, &offline_trials_markdown(r)))
}
