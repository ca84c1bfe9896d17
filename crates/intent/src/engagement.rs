//! The engagement rule: from one track's intent probabilities, each at its time, to engage and
//! disengage transitions. It counts seconds, not frames or model steps, so a 5 fps and a 30 fps
//! camera that see the same probabilities over time give the same decisions. It lives beside
//! the checkpoint because a checkpoint may carry the rule chosen for its model on validation
//! sessions.

use std::collections::VecDeque;

use beckon_core::time::{MODEL_CLOCK_HZ, RELEASE_RATE_HZ};
use beckon_features::{FrameVector, TRACK_MEMORY_S, TRAJECTORY, WINDOW_LEN, WINDOW_POSITIVE_MIN};
use serde::{Deserialize, Serialize};

/// Slack on the rule's sums of seconds (a period added up from floats).
const SECONDS_SLACK: f64 = 1e-4;

/// The engagement rule, in seconds, with hysteresis: a track engages when its probability has
/// been above `tau` for at least `engage_s` of the last `window_s` seconds (and, with a `gate`,
/// the person is not passing by or leaving); an engaged track disengages when its probability
/// has stayed below `release_tau` (at most `tau`) for `release_s` seconds.
///
/// A probability counts for the time since the one before it (at most [`TRACK_MEMORY_S`]; the
/// first of a track counts for none), so the rule measures time above the threshold the same
/// whatever the rate of the probabilities.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(from = "RuleFile")]
pub struct EngagementConfig {
    /// Probability threshold to engage.
    pub tau: f32,
    /// Probability threshold to release (at most `tau`).
    pub release_tau: f32,
    /// Seconds above `tau` within the last `window_s` to engage.
    pub engage_s: f32,
    /// The span `engage_s` is counted over, in seconds.
    pub window_s: f32,
    /// Seconds below `release_tau` that release an engaged track.
    pub release_s: f32,
    /// What the track's path must show at the moment it engages; `None`: nothing (the paper).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gate: Option<ApproachGate>,
}

/// A rule as files hold it: in seconds, or (checkpoints before the rule counted seconds) as
/// frames of 15, which were model steps at 10 a second.
#[derive(Deserialize)]
struct RuleFile {
    tau: f32,
    #[serde(default)]
    release_tau: Option<f32>,
    #[serde(default)]
    engage_s: Option<f32>,
    #[serde(default)]
    window_s: Option<f32>,
    #[serde(default)]
    release_s: Option<f32>,
    #[serde(default)]
    engage_frames: Option<f32>,
    #[serde(default)]
    release_frames: Option<f32>,
    #[serde(default)]
    gate: Option<ApproachGate>,
}

impl From<RuleFile> for EngagementConfig {
    fn from(f: RuleFile) -> Self {
        // A frame-count rule of an older checkpoint counted steps of the model clock.
        let clock = MODEL_CLOCK_HZ as f32;
        let window = WINDOW_LEN as f32 / clock;
        Self {
            tau: f.tau,
            release_tau: f.release_tau.unwrap_or(f.tau),
            engage_s: f.engage_s.unwrap_or(f.engage_frames.unwrap_or(WINDOW_POSITIVE_MIN as f32) / clock),
            window_s: f.window_s.unwrap_or(window),
            // "At most r of 15 above" is, over a falling probability, 15 - r steps below.
            release_s: f.release_s.unwrap_or((WINDOW_LEN as f32 - f.release_frames.unwrap_or(3.0)) / clock),
            gate: f.gate,
        }
    }
}

/// A condition on where a person is going, read from the trajectory values of the frame vector
/// (`beckon_features::TRAJECTORY`, whatever features the model reads): a track may engage only
/// while it is coming in or standing, not walking across the image or away. Why: people who
/// walk toward the camera and on past it score like people who come up to it; what differs is
/// their path (issue 31). Disengaging is never gated.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ApproachGate {
    /// Largest sideways speed of the box centre over the last second, in box heights per second.
    pub max_lateral_speed: f32,
    /// Smallest scale rate, d ln(box height)/dt per second (negative: leaving).
    pub min_scale_rate: f32,
}

impl ApproachGate {
    /// Whether frame vector `v` shows a path that may engage.
    pub fn passes(&self, v: &FrameVector) -> bool {
        let t = &v[TRAJECTORY];
        // Values in TRAJECTORY order: scale rate, scale accel, ttc, lateral speed, facing, step.
        t[3].abs() <= self.max_lateral_speed && t[0] >= self.min_scale_rate
    }
}

/// A rule with what it did on the validation sessions it was chosen on: one point of the
/// lag-versus-false-engagement curve a checkpoint stores, so that a robot team can move along
/// it (`run --operating-point`) without retraining.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct OperatingPoint {
    /// The rule.
    pub rule: EngagementConfig,
    /// Engagements of tracks with no intent label, per minute of them.
    pub false_engagements_per_min: f64,
    /// Median over the interactions of the first engagement's lag after the labelled onset in
    /// seconds (an engagement before the onset: 0), a missed interaction counted as never;
    /// `None` when more than half are missed.
    pub lag_s: Option<f64>,
    /// Disengagements inside labelled interactions, per interaction.
    pub flicker_per_interaction: f64,
    /// Session-level trial accuracy.
    pub trial_accuracy: f64,
}

impl OperatingPoint {
    /// Why this point cannot be a checkpoint's, if it cannot.
    pub fn problem(&self) -> Option<String> {
        let finite = [self.false_engagements_per_min, self.flicker_per_interaction, self.trial_accuracy];
        if finite.iter().any(|v| !v.is_finite() || *v < 0.0) || self.lag_s.is_some_and(|l| !l.is_finite() || l < 0.0) {
            return Some(format!("operating point {self:?} has a negative or non-finite value"));
        }
        self.rule.problem()
    }
}

impl std::fmt::Display for EngagementConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "p > {:.2} for {:.2} s of {:.2} s to engage, below {:.2} for {:.2} s to release",
            self.tau, self.engage_s, self.window_s, self.release_tau, self.release_s
        )?;
        if let Some(g) = self.gate {
            write!(f, ", while lateral speed <= {} box heights/s and scale rate >= {}/s", g.max_lateral_speed, g.min_scale_rate)?;
        }
        Ok(())
    }
}

impl EngagementConfig {
    /// The paper's rule at `tau` (at least 7 of the last 15 frames above it, releasing at 3 of
    /// 15) in the seconds of the release's rate: 7 frames above within 15, release after 12
    /// below.
    pub fn paper(tau: f32) -> Self {
        let frame = 1.0 / RELEASE_RATE_HZ as f32;
        Self {
            tau,
            release_tau: tau,
            engage_s: WINDOW_POSITIVE_MIN as f32 * frame,
            window_s: WINDOW_LEN as f32 * frame,
            release_s: (WINDOW_LEN - 3) as f32 * frame,
            gate: None,
        }
    }

    /// Why the rule cannot work, if it cannot: a threshold outside [0, 1] or not a number, a
    /// release threshold above the engage threshold (the track would disengage as it engages),
    /// times that are not positive, more than a minute, or an engage time longer than its window.
    pub fn problem(&self) -> Option<String> {
        if !(0.0..=1.0).contains(&self.tau) {
            return Some(format!("tau {} is not a probability in [0, 1]", self.tau));
        }
        if !(0.0..=self.tau).contains(&self.release_tau) {
            return Some(format!("release tau {} must be a probability at most tau {}", self.release_tau, self.tau));
        }
        for (name, s) in [("engage", self.engage_s), ("window", self.window_s), ("release", self.release_s)] {
            if !(s.is_finite() && s > 0.0 && s <= 60.0) {
                return Some(format!("{name} time {s} s is not in (0, 60] seconds"));
            }
        }
        if self.engage_s > self.window_s + SECONDS_SLACK as f32 {
            return Some(format!("engage time {} s is longer than its window {} s", self.engage_s, self.window_s));
        }
        if let Some(g) = self.gate {
            if g.max_lateral_speed.is_nan() || g.max_lateral_speed < 0.0 || g.min_scale_rate.is_nan() {
                return Some(format!("gate {g:?}: the lateral speed must be a number >= 0 and the scale rate a number"));
            }
        }
        None
    }
}

/// A change of engagement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Transition {
    /// The rule fired.
    Engage,
    /// Intent fell below the release level.
    Disengage,
}

/// Where a track stands with respect to the rule, in the five levels of ROS4HRI's
/// `hri_msgs/EngagementLevel`: a track not engaged whose probability was above tau at some time
/// of the window is *engaging* (on its way to the rule); an engaged track whose latest
/// probability is below the release threshold is *disengaging* (on its way to release).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EngagementPhase {
    /// No probability yet (the track's window is not full).
    Unknown,
    /// Not engaged, no time above tau in the window.
    Disengaged,
    /// Not engaged, some time above tau in the window.
    Engaging,
    /// Engaged, the latest probability at or above the release threshold.
    Engaged,
    /// Engaged, the latest probability below the release threshold.
    Disengaging,
}

/// The engagement rule's state for one track.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Engagement {
    /// (time, seconds it counts for) of the probabilities above tau within the window.
    above: VecDeque<(f64, f64)>,
    /// The latest probability's time.
    last_time: Option<f64>,
    /// Whether the latest probability was below the release threshold.
    low_now: bool,
    /// While engaged: the last time the probability was at or above the release threshold.
    last_high: f64,
    engaged: bool,
}

impl Engagement {
    /// Whether the track is engaged.
    pub fn engaged(&self) -> bool {
        self.engaged
    }

    /// Seconds above tau within the window, as of the latest probability.
    pub fn above_s(&self) -> f64 {
        self.above.iter().map(|&(_, c)| c).sum()
    }

    /// The track's phase under `rule` (the rule it was updated with).
    pub fn phase(&self, _rule: &EngagementConfig) -> EngagementPhase {
        match (self.last_time.is_none(), self.engaged) {
            (true, _) => EngagementPhase::Unknown,
            (false, false) if !self.above.is_empty() => EngagementPhase::Engaging,
            (false, false) => EngagementPhase::Disengaged,
            (false, true) if !self.low_now => EngagementPhase::Engaged,
            (false, true) => EngagementPhase::Disengaging,
        }
    }

    /// Takes the probability `p` at `time_s` (seconds, not going back) and its frame vector
    /// (which the rule's gate reads).
    pub fn update(&mut self, p: f32, time_s: f64, v: &FrameVector, rule: &EngagementConfig) -> Option<Transition> {
        let credit = self.last_time.map_or(0.0, |last| (time_s - last).clamp(0.0, TRACK_MEMORY_S));
        self.last_time = Some(time_s);
        if p > rule.tau {
            self.above.push_back((time_s, credit));
        }
        let from = time_s - f64::from(rule.window_s) + SECONDS_SLACK;
        while self.above.front().is_some_and(|&(t, _)| t < from) {
            self.above.pop_front();
        }
        self.low_now = p < rule.release_tau;
        if !self.engaged {
            let enough = self.above_s() >= f64::from(rule.engage_s) - SECONDS_SLACK;
            if enough && rule.gate.is_none_or(|g| g.passes(v)) {
                self.engaged = true;
                self.last_high = time_s;
                return Some(Transition::Engage);
            }
            return None;
        }
        if !self.low_now {
            self.last_high = time_s;
            None
        } else if time_s - self.last_high >= f64::from(rule.release_s) - SECONDS_SLACK {
            self.engaged = false;
            self.above.clear();
            Some(Transition::Disengage)
        } else {
            None
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use beckon_features::FRAME_DIMS;

    /// A frame vector of a person standing still.
    const V: FrameVector = [0.0; FRAME_DIMS];

    /// Feeds `ps` at `fps` from time 0; the transitions with their indices.
    fn run(rule: &EngagementConfig, ps: &[f32], fps: f64) -> Vec<(usize, Transition)> {
        let mut e = Engagement::default();
        ps.iter().enumerate().filter_map(|(i, &p)| e.update(p, i as f64 / fps, &V, rule).map(|t| (i, t))).collect()
    }

    #[test]
    fn the_paper_rule_at_the_release_rate_engages_at_seven_of_fifteen() {
        let rule = EngagementConfig::paper(0.5);
        // At 28 fps each probability counts 1/28 s: highs interleaved with lows, the 7th high
        // (index 9) within 15 frames engages ("7 of the last 15", not consecutive); the first
        // probability counts for no time, so a high first needs one more.
        let seq = [0.1, 0.9, 0.1, 0.9, 0.9, 0.2, 0.9, 0.9, 0.3, 0.9, 0.95, 0.9];
        assert_eq!(run(&rule, &seq, 28.0).first(), Some(&(10, Transition::Engage)));
        // Exactly tau is not above it.
        assert!(run(&rule, &[0.5; 30], 28.0).is_empty());
        // Release after 12 frames below (0.43 s), not 11.
        let mut ps = vec![0.9; 10];
        ps.extend([0.1; 11]);
        assert_eq!(run(&rule, &ps, 28.0), [(7, Transition::Engage)]);
        ps.push(0.1);
        assert_eq!(run(&rule, &ps, 28.0), [(7, Transition::Engage), (21, Transition::Disengage)]);
    }

    #[test]
    fn the_same_probabilities_over_time_decide_alike_at_5_and_30_fps() {
        let rule = EngagementConfig { tau: 0.6, release_tau: 0.4, engage_s: 0.6, window_s: 1.0, release_s: 1.0, gate: None };
        // p(t): low until 2 s, high until 6 s, in the band (0.5) until 8 s, low after.
        let p = |t: f64| {
            if t < 2.0 {
                0.1
            } else if t < 6.0 {
                0.9
            } else if t < 8.0 {
                0.5
            } else {
                0.1
            }
        };
        let times = |fps: f64| -> Vec<(f64, Transition)> {
            let ps: Vec<f32> = (0..(10.0 * fps) as usize).map(|i| p(i as f64 / fps)).collect();
            run(&rule, &ps, fps).into_iter().map(|(i, t)| (i as f64 / fps, t)).collect()
        };
        let (fast, slow) = (times(30.0), times(5.0));
        assert_eq!(fast.len(), 2, "{fast:?}");
        assert_eq!(slow.len(), 2, "{slow:?}");
        for ((a, ta), (b, tb)) in fast.iter().zip(&slow) {
            assert_eq!(ta, tb);
            // Within one 5 fps frame of each other.
            assert!((a - b).abs() <= 0.2 + 1e-9, "{fast:?} vs {slow:?}");
        }
        // Engaged 0.6 s after the rise; the band between the thresholds holds it (hysteresis);
        // released 1 s after it falls below 0.4, at 9 s.
        assert!((fast[0].0 - 2.6).abs() < 0.05 && (fast[1].0 - 9.0).abs() < 0.05, "{fast:?}");
    }

    #[test]
    fn phases_follow_the_rule_through_the_hysteresis_band() {
        use EngagementPhase::*;
        let rule = EngagementConfig { tau: 0.6, release_tau: 0.4, engage_s: 0.3, window_s: 1.0, release_s: 0.5, gate: None };
        let mut e = Engagement::default();
        assert_eq!(e.phase(&rule), Unknown);
        let mut phases = Vec::new();
        for (i, p) in [0.1, 0.9, 0.9, 0.9, 0.9, 0.5, 0.3, 0.3, 0.3, 0.3, 0.3, 0.3].into_iter().enumerate() {
            e.update(p, i as f64 / 10.0, &V, &rule);
            phases.push(e.phase(&rule));
        }
        assert_eq!(
            phases,
            [
                Disengaged,
                Engaging,
                Engaging,
                Engaged,
                Engaged,
                Engaged,
                Disengaging,
                Disengaging,
                Disengaging,
                Disengaging,
                Disengaged,
                Disengaged
            ]
        );
    }

    #[test]
    fn unusable_rules_are_named_and_old_frame_rules_read_as_seconds() {
        assert!(EngagementConfig::paper(0.5).problem().is_none());
        assert!(EngagementConfig::paper(f32::NAN).problem().is_some());
        let p = EngagementConfig::paper(0.5);
        assert!(EngagementConfig { release_tau: 0.6, ..p }.problem().is_some());
        assert!(EngagementConfig { engage_s: 0.0, ..p }.problem().is_some());
        assert!(EngagementConfig { engage_s: 2.0, window_s: 1.0, ..p }.problem().is_some());
        assert!(EngagementConfig { release_s: f32::NAN, ..p }.problem().is_some());
        assert!(EngagementConfig { window_s: 61.0, engage_s: 1.0, ..p }.problem().is_some());
        let gated = |max_lateral_speed, min_scale_rate| EngagementConfig {
            gate: Some(ApproachGate { max_lateral_speed, min_scale_rate }),
            ..EngagementConfig::paper(0.5)
        };
        assert!(gated(0.3, -0.05).problem().is_none());
        assert!(gated(f32::INFINITY, f32::NEG_INFINITY).problem().is_none());
        assert!(gated(-0.1, 0.0).problem().is_some());
        assert!(gated(0.3, f32::NAN).problem().is_some());
        // A rule written in frames (7 of 15 at 10 steps a second, release at 3).
        let old: EngagementConfig = serde_json::from_str(r#"{"tau":0.4,"engage_frames":7,"release_frames":3}"#).unwrap();
        assert_eq!((old.tau, old.release_tau, old.engage_s, old.window_s, old.release_s), (0.4, 0.4, 0.7, 1.5, 1.2));
        let new: EngagementConfig = serde_json::from_str(&serde_json::to_string(&p).unwrap()).unwrap();
        assert_eq!(new, p);
    }

    #[test]
    fn a_gated_rule_engages_only_while_the_path_passes() {
        let gate = ApproachGate { max_lateral_speed: 0.3, min_scale_rate: -0.05 };
        let rule = EngagementConfig { gate: Some(gate), ..EngagementConfig::paper(0.5) };
        let with = |scale_rate: f32, lateral: f32| {
            let mut v = V;
            v[TRAJECTORY.start] = scale_rate;
            v[TRAJECTORY.start + 3] = lateral;
            v
        };
        let (walking_past, leaving, coming_in) = (with(0.1, -0.31), with(-0.06, 0.0), with(0.1, 0.3));
        assert!(!gate.passes(&walking_past) && !gate.passes(&leaving) && gate.passes(&coming_in) && gate.passes(&V));
        // Eight highs while walking past: the time is there, the path is not; no engagement
        // until the path passes, and then at once.
        let mut e = Engagement::default();
        let t = |i: usize| i as f64 / 28.0;
        assert!((0..8).all(|i| e.update(0.9, t(i), &walking_past, &rule).is_none()));
        assert_eq!(e.update(0.9, t(8), &leaving, &rule), None);
        assert_eq!(e.update(0.9, t(9), &coming_in, &rule), Some(Transition::Engage));
        // Disengaging is not gated: lows while walking past still release.
        let released = (10..40).any(|i| e.update(0.1, t(i), &walking_past, &rule) == Some(Transition::Disengage));
        assert!(released);
        // Without a gate the same frames engage at the eighth high (the first counts no time).
        let mut f = Engagement::default();
        let fired: Vec<_> = (0..8).map(|i| f.update(0.9, t(i), &walking_past, &EngagementConfig::paper(0.5))).collect();
        assert_eq!(fired[7], Some(Transition::Engage));
    }
}
