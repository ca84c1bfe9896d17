//! Trials of the engagement rule on scored tracks, below the protocols that fit the models:
//! a track's probabilities streamed through the live rule (`beckon_runtime`'s `Engagement`, as
//! the robot runs it), scored as session and track trials (detections, false engagements a
//! minute, lag against the labelled onset, flicker), summarised; the rule grid and its tuning
//! by a declared ranking. `offline_trials` runs them under the protocols' splits.

use beckon_core::Session;
use beckon_features::{FeatureSet, Standardiser, TrackSequence};
use beckon_intent::LiveCheckpoint;
use beckon_models::{ApproachGate, TemporalModel};
use beckon_runtime::{live_stretches, Engagement, EngagementConfig, Event, Transition, FORGET_AFTER_S};
use serde::Serialize;

use crate::metrics::Confusion;
use crate::trials::TrialCounts;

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
    /// First engage minus onset, in seconds of the frames' times.
    #[serde(default)]
    pub lag_s: Option<f64>,
    /// Disengagements (intent fell) at moments labelled intent, on tracks with intent.
    #[serde(default)]
    pub flicker: usize,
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
    /// Seconds it was observed for (its steps' gaps within the track memory, the first of a
    /// stretch counting the track's median gap).
    #[serde(default)]
    pub seconds: f64,
    /// Its first engage minus its first intent frame, in frames.
    pub lag_frames: Option<i64>,
    /// The same in seconds.
    #[serde(default)]
    pub lag_s: Option<f64>,
    /// Disengagements (intent fell) at its moments labelled intent.
    #[serde(default)]
    pub flicker: usize,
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
    /// Median lag in seconds of the frames' times.
    pub median_s: Option<f64>,
    /// 90th percentile in seconds.
    pub p90_s: Option<f64>,
    /// Engagements at or before the labelled onset (lag <= 0 s), counted apart.
    pub at_or_before_onset: usize,
    /// Median lag in seconds of the engagements after the onset.
    pub after_onset_median_s: Option<f64>,
}

impl LagSummary {
    fn of(lags: &[(i64, f64)]) -> Self {
        let mut v: Vec<f64> = lags.iter().map(|&(l, _)| l as f64).collect();
        v.sort_by(f64::total_cmp);
        let mut s: Vec<f64> = lags.iter().map(|&(_, l)| l).collect();
        s.sort_by(f64::total_cmp);
        let after: Vec<f64> = s.iter().copied().filter(|&l| l > 0.0).collect();
        let rank = beckon_runtime::bench::nearest_rank;
        Self {
            n: v.len(),
            median_frames: rank(&v, 0.5),
            p90_frames: rank(&v, 0.9),
            median_s: rank(&s, 0.5),
            p90_s: rank(&s, 0.9),
            at_or_before_onset: s.len() - after.len(),
            after_onset_median_s: rank(&after, 0.5),
        }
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
    fn of(detected: impl Iterator<Item = bool>, truth: impl Iterator<Item = bool>, lags: &[(i64, f64)]) -> Self {
        let c = Confusion::of(detected, truth);
        Self {
            confusion: c.into(),
            accuracy: c.accuracy(),
            precision: c.precision(),
            recall: c.recall(),
            f1: c.f1(),
            lag: LagSummary::of(lags),
        }
    }
}

/// What the offline trials of one configuration gave.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct OfflineTrials {
    /// The frame rate of recordings without times (the release's).
    pub fps: f64,
    /// Session-level outcome.
    pub sessions: LevelOutcome,
    /// Track-level outcome.
    pub tracks: LevelOutcome,
    /// `engage` events on no-intent tracks per minute those tracks were observed.
    pub false_engagements_per_min: f64,
    /// Minutes of observed no-intent tracks.
    pub no_intent_track_minutes: f64,
    /// Disengagements at moments labelled intent, per track with intent (a robot that greets,
    /// turns away and greets again).
    pub flicker_per_interaction: f64,
    /// Every session.
    pub session_trials: Vec<SessionTrial>,
    /// Every track.
    pub track_trials: Vec<TrackTrial>,
    /// The engagement rule of each split.
    pub split_rules: Vec<EngagementConfig>,
}

/// Streams `session` through a fresh `IntentRuntime` of `checkpoint` with `rule`: its events
/// (the final disengages included), frame by frame as the robot would see them.
pub fn stream_session(checkpoint: &LiveCheckpoint, rule: EngagementConfig, session: &Session, fps: f64) -> Vec<Event> {
    let mut events = Vec::new();
    let end = beckon_runtime::stream_session(checkpoint, rule, session, fps, |_, e, _| events.extend(e));
    events.extend(end);
    events
}

/// Per step of each sequence, the probability the live runtime gives it (`None` for the first
/// 14 steps of each live stretch, which have no full window yet, unless `first` gives them
/// one): the batch scores of windows that never cross a gap the runtime forgets a track over,
/// so equal to what `Streamer` streams.
pub fn live_probabilities(
    model: &TemporalModel,
    seqs: &[TrackSequence],
    st: &Standardiser,
    set: FeatureSet,
    temperature: Option<f64>,
    first: beckon_models::FirstProbability,
) -> Vec<Vec<Option<f32>>> {
    let (mut pieces, mut owner) = (Vec::new(), Vec::new());
    for (i, s) in seqs.iter().enumerate() {
        for r in live_stretches(&s.times_s, FORGET_AFTER_S) {
            owner.push((i, r.start));
            pieces.push(s.slice(r));
        }
    }
    let scored = crate::scoring::scored(model, &pieces, st, set, temperature, first);
    let mut out: Vec<Vec<Option<f32>>> = seqs.iter().map(|s| vec![None; s.frames.len()]).collect();
    for (&(i, offset), steps) in owner.iter().zip(&scored.steps) {
        out[i][offset..offset + steps.len()].copy_from_slice(steps);
    }
    out
}

/// What the rule did on one track: the frames it engaged at, and its disengagements (intent
/// fell) at steps labelled intent.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrackDecisions {
    /// Frames of the `engage` events.
    pub engages: Vec<u32>,
    /// Disengagements inside a labelled interaction.
    pub flicker: usize,
}

/// What `seq` does under `rule`, given its live probabilities: the runtime's rule state on the
/// steps' times, restarted with each live stretch as the runtime restarts it.
pub fn decisions(seq: &TrackSequence, probs: &[Option<f32>], rule: &EngagementConfig) -> TrackDecisions {
    let mut out = TrackDecisions::default();
    for r in live_stretches(&seq.times_s, FORGET_AFTER_S) {
        let mut state = Engagement::default();
        for i in r {
            match probs[i].and_then(|p| state.update(p, seq.times_s[i], &seq.features[i], rule)) {
                Some(Transition::Engage) => out.engages.push(seq.frames[i]),
                Some(Transition::Disengage) if seq.labels[i] => out.flicker += 1,
                _ => {}
            }
        }
    }
    out
}

/// Seconds `seq` was observed for: each step's gap to the one before within the track memory,
/// the first of each stretch counting the track's median gap.
fn observed_seconds(seq: &TrackSequence) -> f64 {
    let gaps: Vec<f64> = seq.times_s.windows(2).map(|w| w[1] - w[0]).filter(|&g| g > 0.0 && g <= FORGET_AFTER_S).collect();
    let typical = beckon_core::median_of(gaps.clone()).unwrap_or(1.0 / beckon_core::time::RELEASE_RATE_HZ);
    let stretches = live_stretches(&seq.times_s, FORGET_AFTER_S).len();
    gaps.iter().sum::<f64>() + stretches as f64 * typical
}

/// Scores trials: each sequence with what the rule did on it. A session is an interaction when
/// any of its frames is labelled intent; sessions in first-seen order, tested in `split`.
pub fn score_trials(seqs: &[TrackSequence], decided: &[TrackDecisions], split: usize) -> (Vec<SessionTrial>, Vec<TrackTrial>) {
    let time_of = |s: &TrackSequence, frame: u32| s.frames.iter().position(|&f| f == frame).map(|i| s.times_s[i]);
    let tracks: Vec<TrackTrial> = seqs
        .iter()
        .zip(decided)
        .map(|(s, d)| {
            let onset = s.labels.iter().position(|&l| l).map(|i| (s.frames[i], s.times_s[i]));
            let first = d.engages.first().map(|&f| (f, time_of(s, f).unwrap_or(f64::NAN)));
            TrackTrial {
                session: s.session.clone(),
                track: s.track,
                intent: onset.is_some(),
                engaged: first.is_some(),
                frames: s.frames.len(),
                seconds: observed_seconds(s),
                lag_frames: onset.zip(first).map(|(o, f)| i64::from(f.0) - i64::from(o.0)),
                lag_s: onset.zip(first).map(|(o, f)| f.1 - o.1),
                flicker: if onset.is_some() { d.flicker } else { 0 },
            }
        })
        .collect();
    let mut sessions: Vec<&str> = seqs.iter().map(|s| s.session.as_str()).collect();
    sessions.dedup();
    let trials = sessions
        .into_iter()
        .map(|id| {
            let of = || seqs.iter().zip(decided).zip(&tracks).filter(move |((s, _), _)| s.session == id);
            let onset = of()
                .filter_map(|((s, _), _)| s.labels.iter().position(|&l| l).map(|i| (s.frames[i], s.times_s[i])))
                .min_by(|a, b| a.0.cmp(&b.0));
            let first = of()
                .filter_map(|((s, d), _)| d.engages.first().map(|&f| (f, time_of(s, f).unwrap_or(f64::NAN))))
                .min_by(|a, b| a.0.cmp(&b.0));
            let mut frames: Vec<u32> = of().flat_map(|((s, _), _)| s.frames.iter().copied()).collect();
            frames.sort_unstable();
            frames.dedup();
            SessionTrial {
                session: id.to_owned(),
                split,
                interaction: onset.is_some(),
                detected: first.is_some(),
                engagements: of().map(|((_, d), _)| d.engages.len()).sum(),
                false_engagements: of().filter(|(_, t)| !t.intent).map(|((_, d), _)| d.engages.len()).sum(),
                first_engage_frame: first.map(|f| f.0),
                onset_frame: onset.map(|o| o.0),
                lag_frames: onset.zip(first).map(|(o, f)| i64::from(f.0) - i64::from(o.0)),
                lag_s: onset.zip(first).map(|(o, f)| f.1 - o.1),
                flicker: of().map(|(_, t)| t.flicker).sum(),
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
    let decided: Vec<TrackDecisions> = seqs.iter().zip(probs).map(|(s, p)| decisions(s, p, rule)).collect();
    score_trials(seqs, &decided, split)
}

/// The candidate rules [`tune_rule`] ranks, in seconds: tau 0.30..=0.90 in steps of 0.05; a
/// release threshold at tau or 0.1 or 0.2 below it; 0.2, 0.35 or 0.5 s above tau within the
/// last 0.5 or 1 s to engage (the engage time at most the window); release after 0.5, 1 or 2 s
/// below; with `gates`, each of them also under every gate of [`gate_grid`].
pub fn rule_grid(gates: bool) -> Vec<EngagementConfig> {
    let gate_options: Vec<Option<ApproachGate>> =
        std::iter::once(None).chain(if gates { gate_grid() } else { Vec::new() }.into_iter().map(Some)).collect();
    let mut out = Vec::new();
    for gate in gate_options {
        for window_s in [0.5f32, 1.0] {
            for engage_s in [0.2f32, 0.35, 0.5].into_iter().filter(|&e| e <= window_s) {
                for release_s in [0.5f32, 1.0, 2.0] {
                    for t in 6..=18 {
                        let tau = t as f32 / 20.0;
                        for below in [0.0f32, 0.1, 0.2] {
                            let release_tau = ((tau - below) * 100.0).round() / 100.0;
                            out.push(EngagementConfig { tau, release_tau, engage_s, window_s, release_s, gate });
                        }
                    }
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
/// than 0.16 and a tenth shrink faster than -0.056 (measured with times at an assumed 10 fps:
/// at the release's 28 fps the same people move 2.8 times as many box heights a second).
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

/// Issue 39's deployment goals, which [`RuleRanking::Deployment`] counts a rule's cost in: the
/// median engagement lag after the labelled onset (seconds), ...
pub const LAG_GOAL_S: f64 = 0.5;
/// ... disengagements inside a labelled interaction, per interaction, ...
pub const FLICKER_GOAL: f64 = 0.05;
/// ... and engagements of tracks without intent per minute they were observed.
pub const FALSE_ENGAGEMENTS_GOAL_PER_MIN: f64 = 0.3;

/// How [`tune_rule`] ranks the candidate rules on validation sessions; each declared before its
/// results were seen. `Trials` and `Deployment` put session-level trial accuracy first.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RuleRanking {
    /// Then track-level accuracy, then the least flicker, then the fewest false engagements.
    #[default]
    Trials,
    /// Then the least [`deployment_cost`] (how late, how flickering and how often wrongly a
    /// robot would greet, each in units of its goal), then track-level accuracy.
    Deployment,
    /// A declared operating point, constraints rather than a weighted sum: among the rules with
    /// at most [`FALSE_ENGAGEMENTS_GOAL_PER_MIN`] false engagements a minute and
    /// [`FLICKER_GOAL`] flicker, the least median lag after the onset with misses counted as
    /// never ([`operating_point`]), then trial accuracy; with none inside them, the least
    /// excess over the two (each in units of its goal), then the lag.
    OperatingPoint,
}

/// What `rule` did in trials `o`: its point on the lag-versus-false-engagement curve.
pub fn operating_point(rule: EngagementConfig, o: &OfflineTrials) -> beckon_models::OperatingPoint {
    let mut lags: Vec<f64> = o
        .session_trials
        .iter()
        .filter(|t| t.interaction)
        .map(|t| if t.detected { t.lag_s.filter(|l| l.is_finite()).map_or(f64::INFINITY, |l| l.max(0.0)) } else { f64::INFINITY })
        .collect();
    lags.sort_by(f64::total_cmp);
    let lag_s = match lags.len() {
        0 => None,
        n if n % 2 == 1 => Some(lags[n / 2]),
        n => Some((lags[n / 2 - 1] + lags[n / 2]) / 2.0),
    }
    .filter(|l| l.is_finite());
    beckon_models::OperatingPoint {
        rule,
        false_engagements_per_min: o.false_engagements_per_min,
        lag_s,
        flicker_per_interaction: o.flicker_per_interaction,
        trial_accuracy: o.sessions.accuracy,
    }
}

/// The lower front of `points` in false engagements a minute and lag: fewest false engagements
/// first, each point later in the list lagging strictly less than every one before it; among the
/// points within [`FLICKER_GOAL`] when any is.
pub fn operating_front(points: &[beckon_models::OperatingPoint]) -> Vec<beckon_models::OperatingPoint> {
    let steady: Vec<_> = points.iter().filter(|p| p.flicker_per_interaction <= FLICKER_GOAL).copied().collect();
    let mut pool = if steady.is_empty() { points.to_vec() } else { steady };
    let lag = |p: &beckon_models::OperatingPoint| p.lag_s.unwrap_or(f64::INFINITY);
    pool.sort_by(|a, b| a.false_engagements_per_min.total_cmp(&b.false_engagements_per_min).then(lag(a).total_cmp(&lag(b))));
    let mut front: Vec<beckon_models::OperatingPoint> = Vec::new();
    for p in pool {
        if front.last().is_none_or(|q| lag(&p) < lag(q)) {
            front.push(p);
        }
    }
    front
}

/// A rule's cost to a robot, in units of the goals: the median lag after the onset over
/// [`LAG_GOAL_S`] (none engaged after an onset: 0), plus flicker over [`FLICKER_GOAL`], plus
/// false engagements a minute over [`FALSE_ENGAGEMENTS_GOAL_PER_MIN`]. 3.0 is each at its goal.
pub fn deployment_cost(o: &OfflineTrials) -> f64 {
    o.sessions.lag.after_onset_median_s.filter(|v| v.is_finite()).unwrap_or(0.0).max(0.0) / LAG_GOAL_S
        + o.flicker_per_interaction / FLICKER_GOAL
        + o.false_engagements_per_min / FALSE_ENGAGEMENTS_GOAL_PER_MIN
}

/// The engagement rule for a model, chosen on validation sessions (never a test fold) by a rule
/// declared before any result was seen: highest session-level trial accuracy; among those, as
/// `ranking` says ([`RuleRanking`]); then the candidate closest to `preferred` (the paper's rule
/// at the model's threshold): no gate before a gate, then the nearest engage time, window,
/// release time, tau and release threshold. With `gates`, the candidates include
/// [`gate_grid`]'s gates. `seqs` may hold the validation sessions as cameras at several rates
/// deliver them (each copy a session of its own): the rule is then chosen on all of them at
/// once.
pub fn tune_rule(
    seqs: &[TrackSequence],
    probs: &[Vec<Option<f32>>],
    preferred: EngagementConfig,
    gates: bool,
    ranking: RuleRanking,
) -> EngagementConfig {
    tune_rule_on_curve(seqs, probs, preferred, gates, ranking).chosen.rule
}

/// The rules tried on validation sessions: the lower front of their points and the chosen one.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct RuleCurve {
    /// [`operating_front`] of every candidate's point.
    pub front: Vec<beckon_models::OperatingPoint>,
    /// The chosen rule and its point.
    pub chosen: beckon_models::OperatingPoint,
}

/// [`tune_rule`], with the curve of every candidate's point and the chosen rule's point.
pub fn tune_rule_on_curve(
    seqs: &[TrackSequence],
    probs: &[Vec<Option<f32>>],
    preferred: EngagementConfig,
    gates: bool,
    ranking: RuleRanking,
) -> RuleCurve {
    let distance = |r: &EngagementConfig| {
        (
            r.gate != preferred.gate,
            (r.engage_s - preferred.engage_s).abs(),
            (r.window_s - preferred.window_s).abs(),
            (r.release_s - preferred.release_s).abs(),
            (r.tau - preferred.tau).abs(),
            (r.release_tau - preferred.release_tau).abs(),
        )
    };
    let mut grid = rule_grid(gates);
    grid.push(preferred);
    grid.sort_by(|a, b| distance(a).partial_cmp(&distance(b)).unwrap_or(std::cmp::Ordering::Equal));
    let mut best: Option<((f64, f64, f64, f64), beckon_models::OperatingPoint)> = None;
    let mut points = Vec::with_capacity(grid.len());
    for rule in grid {
        let (s, t) = replay_trials(seqs, probs, &rule, 0);
        // The rate only labels the report's times; the ranking reads none of them.
        let o = summarise(s, t, vec![rule], beckon_core::time::RELEASE_RATE_HZ);
        let point = operating_point(rule, &o);
        let key = match ranking {
            RuleRanking::Trials => (o.sessions.accuracy, o.tracks.accuracy, -o.flicker_per_interaction, -o.false_engagements_per_min),
            RuleRanking::Deployment => (o.sessions.accuracy, -deployment_cost(&o), o.tracks.accuracy, 0.0),
            RuleRanking::OperatingPoint => {
                let excess = (o.false_engagements_per_min - FALSE_ENGAGEMENTS_GOAL_PER_MIN).max(0.0) / FALSE_ENGAGEMENTS_GOAL_PER_MIN
                    + (o.flicker_per_interaction - FLICKER_GOAL).max(0.0) / FLICKER_GOAL;
                (-excess, -point.lag_s.unwrap_or(f64::INFINITY), o.sessions.accuracy, 0.0)
            }
        };
        // Strictly better only: ties keep the candidate nearer the preferred rule.
        if best.as_ref().is_none_or(|(k, _)| key > *k) {
            best = Some((key, point));
        }
        points.push(point);
    }
    let front = operating_front(&points);
    let chosen = match best {
        Some((_, p)) => p,
        None => operating_point(preferred, &summarise(Vec::new(), Vec::new(), Vec::new(), beckon_core::time::RELEASE_RATE_HZ)),
    };
    RuleCurve { front, chosen }
}

/// The report of scored trials.
pub fn summarise(
    session_trials: Vec<SessionTrial>,
    track_trials: Vec<TrackTrial>,
    split_rules: Vec<EngagementConfig>,
    fps: f64,
) -> OfflineTrials {
    let lags = |v: &mut dyn Iterator<Item = (Option<i64>, Option<f64>)>| -> Vec<(i64, f64)> {
        v.filter_map(|(f, s)| f.zip(s.filter(|x| x.is_finite()))).collect()
    };
    let session_lags = lags(&mut session_trials.iter().map(|t| (t.lag_frames, t.lag_s)));
    let track_lags = lags(&mut track_trials.iter().map(|t| (t.lag_frames, t.lag_s)));
    let minutes = track_trials.iter().filter(|t| !t.intent).map(|t| t.seconds).sum::<f64>() / 60.0;
    let false_engagements: usize = session_trials.iter().map(|t| t.false_engagements).sum();
    let interactions = track_trials.iter().filter(|t| t.intent).count();
    let flicker: usize = track_trials.iter().map(|t| t.flicker).sum();
    OfflineTrials {
        fps,
        sessions: LevelOutcome::of(session_trials.iter().map(|t| t.detected), session_trials.iter().map(|t| t.interaction), &session_lags),
        tracks: LevelOutcome::of(track_trials.iter().map(|t| t.engaged), track_trials.iter().map(|t| t.intent), &track_lags),
        false_engagements_per_min: if minutes > 0.0 { false_engagements as f64 / minutes } else { 0.0 },
        no_intent_track_minutes: minutes,
        flicker_per_interaction: if interactions > 0 { flicker as f64 / interactions as f64 } else { 0.0 },
        session_trials,
        track_trials,
        split_rules,
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)] // a test fails loudly on purpose
    use super::*;
    use beckon_features::FRAME_DIMS;

    #[test]
    fn a_track_is_stepped_through_the_live_rule_restarting_after_a_gap() {
        // A track at 10 Hz: low for 1 s, high for 1 s, low for 1 s, then lost for 2 s (longer
        // than the runtime's memory) and high again. Labelled intent over the first high and
        // low seconds, so a disengagement there is flicker.
        let frames: Vec<u32> = (0..30).chain(50..60).collect();
        let p = |f: u32| match f {
            0..=9 => 0.2,
            10..=19 => 0.95,
            20..=29 => 0.1,
            _ => 0.95,
        };
        let labels: Vec<bool> = frames.iter().map(|&f| (10..30).contains(&f)).collect();
        let mut seq = TrackSequence::of_frames("s", 1, frames.clone(), vec![[0f32; FRAME_DIMS]; frames.len()], labels);
        seq.times_s = frames.iter().map(|&f| f64::from(f) * 0.1).collect();
        let rule = EngagementConfig { tau: 0.9, release_tau: 0.7, engage_s: 0.2, window_s: 0.5, release_s: 0.5, gate: None };
        let probs: Vec<Option<f32>> = frames.iter().map(|&f| Some(p(f))).collect();
        let d = decisions(&seq, &probs, &rule);
        assert_eq!(d.engages.len(), 2, "once in each stretch: {:?}", d.engages);
        assert!((10..20).contains(&d.engages[0]) && (50..60).contains(&d.engages[1]), "{:?}", d.engages);
        assert_eq!(d.flicker, 1, "released inside the labelled interaction");
        // Steps not yet scored (no probability) decide nothing.
        let unscored: Vec<Option<f32>> = frames.iter().map(|&f| (f >= 50).then(|| p(f))).collect();
        let d = decisions(&seq, &unscored, &rule);
        assert!(d.engages.len() == 1 && d.engages[0] >= 50 && d.flicker == 0, "{d:?}");
        // Scored as trials: one session with intent, detected; its track engaged.
        let (sessions, tracks) = score_trials(std::slice::from_ref(&seq), &[decisions(&seq, &probs, &rule)], 0);
        assert!(sessions.len() == 1 && sessions[0].interaction && sessions[0].detected, "{sessions:?}");
        assert!(tracks.len() == 1 && tracks[0].intent && tracks[0].engaged, "{tracks:?}");
    }

    #[test]
    fn the_operating_point_ranking_meets_its_constraints_at_the_least_lag_on_the_front() {
        // 10 Hz sessions of 6 s. Three with intent from 2 s on, the probability rising at three
        // speeds; three without, each with a 0.3 s spike to 0.85 and a 0.2 s one to 0.6: a quick
        // low-threshold rule engages early and falsely, a slow high one late and never falsely.
        let frames: Vec<u32> = (0..60).collect();
        let mut seqs = Vec::new();
        let mut probs = Vec::new();
        for k in 0..6u32 {
            let intent = k < 3;
            let labels: Vec<bool> = frames.iter().map(|&f| intent && f >= 20).collect();
            let mut seq = TrackSequence::of_frames(&format!("s{k}"), 1, frames.clone(), vec![[0f32; FRAME_DIMS]; 60], labels);
            seq.times_s = frames.iter().map(|&f| f64::from(f) * 0.1).collect();
            probs.push(
                frames
                    .iter()
                    .map(|&f| {
                        Some(match (intent, f) {
                            (true, f) if f >= 20 => (0.3 + f64::from(f - 20) * 0.05 * f64::from(k + 1)).min(0.95) as f32,
                            (false, 30..=32) => 0.85,
                            (false, 45..=46) => 0.6,
                            _ => 0.2,
                        })
                    })
                    .collect::<Vec<_>>(),
            );
            seqs.push(seq);
        }
        let curve = tune_rule_on_curve(&seqs, &probs, EngagementConfig::paper(0.5), false, RuleRanking::OperatingPoint);
        let lag = |p: &beckon_models::OperatingPoint| p.lag_s.unwrap_or(f64::INFINITY);
        // The front: fewest false engagements first, each point lagging less than the one before.
        assert!(curve.front.len() >= 2, "{:?}", curve.front);
        for w in curve.front.windows(2) {
            assert!(w[0].false_engagements_per_min <= w[1].false_engagements_per_min && lag(&w[1]) < lag(&w[0]), "{w:?}");
        }
        // The chosen rule is within both constraints, and no rule within them lags less.
        let c = curve.chosen;
        assert!(c.false_engagements_per_min <= FALSE_ENGAGEMENTS_GOAL_PER_MIN && c.flicker_per_interaction <= FLICKER_GOAL, "{c:?}");
        for rule in rule_grid(false) {
            let (s, t) = replay_trials(&seqs, &probs, &rule, 0);
            let p = operating_point(rule, &summarise(s, t, vec![rule], 10.0));
            if p.false_engagements_per_min <= FALSE_ENGAGEMENTS_GOAL_PER_MIN && p.flicker_per_interaction <= FLICKER_GOAL {
                assert!(lag(&p) >= lag(&c), "{p:?} lags less than the chosen {c:?}");
            }
        }
        // Its point is what the rule does when replayed, and some quicker rule engages falsely.
        let (s, t) = replay_trials(&seqs, &probs, &c.rule, 0);
        assert_eq!(operating_point(c.rule, &summarise(s, t, vec![c.rule], 10.0)), c);
        assert!(
            curve.front.iter().any(|p| p.false_engagements_per_min > FALSE_ENGAGEMENTS_GOAL_PER_MIN && lag(p) < lag(&c)),
            "{:?}",
            curve.front
        );
        // Trials, the default ranking, puts accuracy first and need not respect the constraint.
        let trials = tune_rule(&seqs, &probs, EngagementConfig::paper(0.5), false, RuleRanking::Trials);
        assert!(trials.problem().is_none());
    }
}
