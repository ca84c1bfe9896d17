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
use beckon_models::checkpoint::{Checkpoint, CheckpointHeader};
use beckon_runtime::{EngagementConfig, Event, EventKind, IntentRuntime};
use serde::Serialize;

use crate::metrics::Confusion;
use crate::protocol::{fit, ExperimentConfig, Split};
use crate::trials::TrialCounts;
use crate::EvalError;

/// One session as a trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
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
    /// Frames in the session.
    pub frames: usize,
}

/// One track as a trial.
#[derive(Debug, Clone, PartialEq, Serialize)]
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
    /// The engagement rule (tau per split is the fitted threshold unless set).
    pub engage_frames: usize,
    /// Frames above tau at or below which an engaged track disengages.
    pub release_frames: usize,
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
    /// The threshold of each split.
    pub split_thresholds: Vec<f32>,
}

/// Streams `session` through a fresh `IntentRuntime` of `checkpoint` with `rule`: its events
/// (the final disengages included), frame by frame as the robot would see them.
pub fn stream_session(checkpoint: &Checkpoint, rule: EngagementConfig, session: &Session, fps: f64) -> Vec<Event> {
    let mut runtime = IntentRuntime::new(checkpoint, rule);
    let mut events = Vec::new();
    let time = |f: &beckon_core::Frame| f.time_s.unwrap_or(f64::from(f.frame) / fps);
    for frame in &session.frames {
        let (e, _) = runtime.step(u64::from(frame.frame), time(frame), &frame.persons);
        events.extend(e);
    }
    let (last, t) = session.frames.last().map_or((0, 0.0), |f| (u64::from(f.frame), time(f)));
    events.extend(runtime.finish(last, t));
    events
}

/// Scores one session's events against its labels.
fn score_session(session: &Session, split: usize, events: &[Event]) -> (SessionTrial, Vec<TrackTrial>) {
    let engages: Vec<&Event> = events.iter().filter(|e| e.event == EventKind::Engage).collect();
    let mut tracks = Vec::new();
    for track in session.tracks() {
        let onset = track.observations.iter().find(|(_, o)| o.label == Some(true)).map(|(f, _)| *f);
        let first = engages.iter().find(|e| e.track == track.id).map(|e| e.frame as u32);
        tracks.push(TrackTrial {
            session: session.meta.id.clone(),
            track: track.id,
            intent: onset.is_some(),
            engaged: first.is_some(),
            frames: track.observations.len(),
            lag_frames: onset.zip(first).map(|(o, f)| i64::from(f) - i64::from(o)),
        });
    }
    let onset = session.frames.iter().find(|f| f.persons.iter().any(|o| o.label == Some(true))).map(|f| f.frame);
    let first = engages.first().map(|e| e.frame as u32);
    let no_intent: Vec<u32> = tracks.iter().filter(|t| !t.intent).map(|t| t.track).collect();
    let trial = SessionTrial {
        session: session.meta.id.clone(),
        split,
        interaction: onset.is_some(),
        detected: first.is_some(),
        engagements: engages.len(),
        false_engagements: engages.iter().filter(|e| no_intent.contains(&e.track)).count(),
        first_engage_frame: first,
        onset_frame: onset,
        lag_frames: onset.zip(first).map(|(o, f)| i64::from(f) - i64::from(o)),
        frames: session.frames.len(),
    };
    (trial, tracks)
}

/// How the offline trials run.
#[derive(Debug, Clone, PartialEq)]
pub struct OfflineTrialsConfig {
    /// Frames per second for times and rates.
    pub fps: f64,
    /// Fixed tau for every split; `None`: the split's fitted threshold.
    pub tau: Option<f32>,
    /// Frames above tau among the last 15 to engage.
    pub engage_frames: usize,
    /// An engaged track disengages at or below this many.
    pub release_frames: usize,
}

/// Runs the offline trials of `cfg` on `splits` (sessions by id): per split, `fit` on the
/// training sessions (the one training path), then every test session streamed through the live
/// engagement code. `progress(split index)` is called after each split.
pub fn run_offline_trials(
    sessions: &[Session],
    sequences: &[beckon_features::TrackSequence],
    splits: &[Split],
    cfg: &ExperimentConfig,
    trials: &OfflineTrialsConfig,
    progress: &mut dyn FnMut(usize),
) -> Result<OfflineTrials, EvalError> {
    let (mut session_trials, mut track_trials, mut split_thresholds) = (Vec::new(), Vec::new(), Vec::new());
    for (i, (train_ids, test_ids)) in splits.iter().enumerate() {
        let (train, _) = crate::protocol::split_sides(sequences, train_ids, test_ids)?;
        let fitted = fit(&train, cfg, &mut |_| {})?;
        let tau = trials.tau.unwrap_or(fitted.threshold);
        split_thresholds.push(tau);
        let mut header = CheckpointHeader::new(cfg.model.clone(), cfg.features, fitted.standardiser, tau, serde_json::Value::Null);
        header.temperature = fitted.temperature.map(|t| t as f32);
        let checkpoint = Checkpoint { header, model: fitted.model };
        let rule = EngagementConfig { tau, engage_frames: trials.engage_frames, release_frames: trials.release_frames };
        for session in sessions.iter().filter(|s| test_ids.contains(&s.meta.id)) {
            let events = stream_session(&checkpoint, rule, session, trials.fps);
            let (trial, tracks) = score_session(session, i + 1, &events);
            session_trials.push(trial);
            track_trials.extend(tracks);
        }
        progress(i);
    }
    Ok(summarise(session_trials, track_trials, split_thresholds, trials))
}

/// The report of scored trials.
pub fn summarise(
    session_trials: Vec<SessionTrial>,
    track_trials: Vec<TrackTrial>,
    split_thresholds: Vec<f32>,
    cfg: &OfflineTrialsConfig,
) -> OfflineTrials {
    let fps = cfg.fps;
    let session_lags: Vec<i64> = session_trials.iter().filter_map(|t| t.lag_frames).collect();
    let track_lags: Vec<i64> = track_trials.iter().filter_map(|t| t.lag_frames).collect();
    let no_intent_frames: usize = track_trials.iter().filter(|t| !t.intent).map(|t| t.frames).sum();
    let minutes = no_intent_frames as f64 / fps / 60.0;
    let false_engagements: usize = session_trials.iter().map(|t| t.false_engagements).sum();
    OfflineTrials {
        fps,
        engage_frames: cfg.engage_frames,
        release_frames: cfg.release_frames,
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
        split_thresholds,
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

/// Writes `offline_trials.json` and `offline_trials.md` into `out`, each atomically.
pub fn write_offline_trials(out: &std::path::Path, r: &OfflineTrialsReport) -> Result<(), EvalError> {
    crate::report::write_json_and_markdown(out, "offline_trials", r, &offline_trials_markdown(r))
}
