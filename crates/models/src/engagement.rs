//! The engagement rule: from one track's per-frame intent probabilities to engage and
//! disengage transitions. It lives beside the checkpoint because a checkpoint may carry the
//! rule chosen for its model on validation sessions.

use std::collections::VecDeque;

use beckon_features::{FrameVector, TRAJECTORY, WINDOW_LEN, WINDOW_POSITIVE_MIN};
use serde::{Deserialize, Serialize};

/// The engagement rule: engage when at least `engage_frames` of a track's last 15
/// probabilities are above `tau` (and, with a `gate`, the person is not passing by or leaving);
/// an engaged track disengages when at most `release_frames` are.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EngagementConfig {
    /// Probability threshold.
    pub tau: f32,
    /// Frames above tau among the last 15 to engage (the paper: 7).
    pub engage_frames: usize,
    /// An engaged track disengages when at most this many of its last 15 are above tau.
    pub release_frames: usize,
    /// What the track's path must show at the frame it engages; `None`: nothing (the paper).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gate: Option<ApproachGate>,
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
        // Values in TRAJECTORY order: scale rate, scale accel, ttc, lateral speed, facing.
        t[3].abs() <= self.max_lateral_speed && t[0] >= self.min_scale_rate
    }
}

impl std::fmt::Display for EngagementConfig {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "tau {:.2}, engage {}/{WINDOW_LEN}, release {}/{WINDOW_LEN}", self.tau, self.engage_frames, self.release_frames)?;
        if let Some(g) = self.gate {
            write!(f, ", while lateral speed <= {} box heights/s and scale rate >= {}/s", g.max_lateral_speed, g.min_scale_rate)?;
        }
        Ok(())
    }
}

impl EngagementConfig {
    /// The paper's rule at `tau`, releasing at 3 of 15.
    pub fn paper(tau: f32) -> Self {
        Self { tau, engage_frames: WINDOW_POSITIVE_MIN, release_frames: 3, gate: None }
    }

    /// Why the rule cannot work, if it cannot: tau outside [0, 1] or not a number, engaging on
    /// 0 or more than 15 frames, or a release level that is not below the engage level (the
    /// track would disengage as it engages).
    pub fn problem(&self) -> Option<String> {
        if !(0.0..=1.0).contains(&self.tau) {
            return Some(format!("tau {} is not a probability in [0, 1]", self.tau));
        }
        if !(1..=WINDOW_LEN).contains(&self.engage_frames) {
            return Some(format!("engage frames {} not in 1..={WINDOW_LEN}", self.engage_frames));
        }
        if self.release_frames >= self.engage_frames {
            return Some(format!("release frames {} must be below engage frames {}", self.release_frames, self.engage_frames));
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
/// `hri_msgs/EngagementLevel`. The band between the release level and the engage level is where
/// the rule can change its mind: a track not engaged with more than `release_frames` of its last
/// 15 above tau is *engaging* (the count is on its way to the rule); an engaged track with fewer
/// than `engage_frames` above is *disengaging* (on its way down to the release level).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EngagementPhase {
    /// No probability yet (the track has fewer than 15 frames).
    Unknown,
    /// Not engaged, at most `release_frames` above tau.
    Disengaged,
    /// Not engaged, more than `release_frames` above tau.
    Engaging,
    /// Engaged, at least `engage_frames` above tau.
    Engaged,
    /// Engaged, fewer than `engage_frames` above tau.
    Disengaging,
}

/// The engagement rule's state for one track: which of the last 15 probabilities were above tau.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Engagement {
    above: VecDeque<bool>,
    engaged: bool,
}

impl Engagement {
    /// Whether the track is engaged.
    pub fn engaged(&self) -> bool {
        self.engaged
    }

    /// How many of the last 15 probabilities were above tau.
    pub fn above_tau(&self) -> usize {
        self.above.iter().filter(|&&a| a).count()
    }

    /// The track's phase under `rule` (the rule it was updated with).
    pub fn phase(&self, rule: &EngagementConfig) -> EngagementPhase {
        let n = self.above_tau();
        match (self.above.is_empty(), self.engaged) {
            (true, _) => EngagementPhase::Unknown,
            (false, false) if n > rule.release_frames => EngagementPhase::Engaging,
            (false, false) => EngagementPhase::Disengaged,
            (false, true) if n >= rule.engage_frames => EngagementPhase::Engaged,
            (false, true) => EngagementPhase::Disengaging,
        }
    }

    /// Takes one frame's probability and its frame vector (which the rule's gate reads).
    pub fn update(&mut self, p: f32, v: &FrameVector, rule: &EngagementConfig) -> Option<Transition> {
        if self.above.len() == WINDOW_LEN {
            self.above.pop_front();
        }
        self.above.push_back(p > rule.tau);
        let n = self.above_tau();
        if !self.engaged && n >= rule.engage_frames && rule.gate.is_none_or(|g| g.passes(v)) {
            self.engaged = true;
            Some(Transition::Engage)
        } else if self.engaged && n <= rule.release_frames {
            self.engaged = false;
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

    #[test]
    fn engages_at_seven_of_fifteen_and_releases_with_hysteresis() {
        let rule = EngagementConfig::paper(0.5);
        let mut e = Engagement::default();
        // Frames above tau interleaved with lows.
        let seq = [0.9, 0.1, 0.9, 0.9, 0.2, 0.9, 0.9, 0.3, 0.9, 0.95];
        let fired: Vec<Option<Transition>> = seq.iter().map(|&p| e.update(p, &V, &rule)).collect();
        // The 7th value above 0.5 (at index 9) engages: ">= 7 of the last 15", not consecutive.
        assert_eq!(fired.iter().position(|t| t.is_some()), Some(9));
        assert_eq!(fired[9], Some(Transition::Engage));
        // Exactly tau is not above it.
        let mut f = Engagement::default();
        assert!((0..15).all(|_| f.update(0.5, &V, &rule).is_none()));
        // Hysteresis: lows must push the count down to 3 before release.
        let mut lows = 0;
        while e.update(0.0, &V, &rule) != Some(Transition::Disengage) {
            lows += 1;
            assert!(lows < 15);
        }
        // 7 above in the window at engagement; after k more lows the oldest highs drop out.
        assert!(e.above.iter().filter(|&&a| a).count() <= 3);
        assert!(!e.engaged());
    }

    #[test]
    fn phases_follow_the_count_through_the_hysteresis_band() {
        use EngagementPhase::*;
        let rule = EngagementConfig::paper(0.5);
        let mut e = Engagement::default();
        assert_eq!(e.phase(&rule), Unknown);
        let mut phases = Vec::new();
        // 3 highs: still at the release level; the 4th enters the band; the 7th engages.
        for _ in 0..7 {
            e.update(0.9, &V, &rule);
            phases.push(e.phase(&rule));
        }
        assert_eq!(phases, [Disengaged, Disengaged, Disengaged, Engaging, Engaging, Engaging, Engaged]);
        // Lows push the highs out only after 15 frames; before that the count stays at 7.
        for _ in 0..8 {
            e.update(0.1, &V, &rule);
        }
        assert_eq!((e.above_tau(), e.phase(&rule)), (7, Engaged));
        e.update(0.1, &V, &rule);
        assert_eq!((e.above_tau(), e.phase(&rule)), (6, Disengaging));
        for _ in 0..2 {
            e.update(0.1, &V, &rule);
        }
        assert_eq!((e.above_tau(), e.phase(&rule)), (4, Disengaging));
        assert_eq!(e.update(0.1, &V, &rule), Some(Transition::Disengage));
        assert_eq!(e.phase(&rule), Disengaged);
    }

    #[test]
    fn unusable_rules_are_named() {
        assert!(EngagementConfig::paper(0.5).problem().is_none());
        assert!(EngagementConfig::paper(f32::NAN).problem().is_some());
        assert!(EngagementConfig { engage_frames: 0, release_frames: 0, ..EngagementConfig::paper(0.5) }.problem().is_some());
        assert!(EngagementConfig { engage_frames: 5, release_frames: 5, ..EngagementConfig::paper(0.5) }.problem().is_some());
        assert!(EngagementConfig { engage_frames: 16, release_frames: 3, ..EngagementConfig::paper(0.5) }.problem().is_some());
        let gated = |max_lateral_speed, min_scale_rate| EngagementConfig {
            gate: Some(ApproachGate { max_lateral_speed, min_scale_rate }),
            ..EngagementConfig::paper(0.5)
        };
        assert!(gated(0.3, -0.05).problem().is_none());
        assert!(gated(f32::INFINITY, f32::NEG_INFINITY).problem().is_none());
        assert!(gated(-0.1, 0.0).problem().is_some());
        assert!(gated(0.3, f32::NAN).problem().is_some());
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
        // Seven highs while walking past: the count is there, the path is not; no engagement
        // until the path passes, and then at once.
        let mut e = Engagement::default();
        assert!((0..7).all(|_| e.update(0.9, &walking_past, &rule).is_none()));
        assert_eq!(e.update(0.9, &leaving, &rule), None);
        assert_eq!(e.update(0.9, &coming_in, &rule), Some(Transition::Engage));
        // Disengaging is not gated: lows while walking past still release.
        let mut released = false;
        for _ in 0..15 {
            released |= e.update(0.1, &walking_past, &rule) == Some(Transition::Disengage);
        }
        assert!(released);
        // Without a gate the same frames engage at the seventh high.
        let mut f = Engagement::default();
        let fired: Vec<_> = (0..7).map(|_| f.update(0.9, &walking_past, &EngagementConfig::paper(0.5))).collect();
        assert_eq!(fired[6], Some(Transition::Engage));
    }
}
