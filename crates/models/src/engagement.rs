//! The engagement rule: from one track's per-frame intent probabilities to engage and
//! disengage transitions. It lives beside the checkpoint because a checkpoint may carry the
//! rule chosen for its model on validation sessions.

use std::collections::VecDeque;

use beckon_features::{WINDOW_LEN, WINDOW_POSITIVE_MIN};
use serde::{Deserialize, Serialize};

/// The engagement rule: engage when at least `engage_frames` of a track's last 15
/// probabilities are above `tau`; an engaged track disengages when at most `release_frames` are.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EngagementConfig {
    /// Probability threshold.
    pub tau: f32,
    /// Frames above tau among the last 15 to engage (the paper: 7).
    pub engage_frames: usize,
    /// An engaged track disengages when at most this many of its last 15 are above tau.
    pub release_frames: usize,
}

impl EngagementConfig {
    /// The paper's rule at `tau`, releasing at 3 of 15.
    pub fn paper(tau: f32) -> Self {
        Self { tau, engage_frames: WINDOW_POSITIVE_MIN, release_frames: 3 }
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

    /// Takes one frame's probability.
    pub fn update(&mut self, p: f32, rule: &EngagementConfig) -> Option<Transition> {
        if self.above.len() == WINDOW_LEN {
            self.above.pop_front();
        }
        self.above.push_back(p > rule.tau);
        let n = self.above.iter().filter(|&&a| a).count();
        if !self.engaged && n >= rule.engage_frames {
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

    #[test]
    fn engages_at_seven_of_fifteen_and_releases_with_hysteresis() {
        let rule = EngagementConfig::paper(0.5);
        let mut e = Engagement::default();
        // Frames above tau interleaved with lows.
        let seq = [0.9, 0.1, 0.9, 0.9, 0.2, 0.9, 0.9, 0.3, 0.9, 0.95];
        let fired: Vec<Option<Transition>> = seq.iter().map(|&p| e.update(p, &rule)).collect();
        // The 7th value above 0.5 (at index 9) engages: ">= 7 of the last 15", not consecutive.
        assert_eq!(fired.iter().position(|t| t.is_some()), Some(9));
        assert_eq!(fired[9], Some(Transition::Engage));
        // Exactly tau is not above it.
        let mut f = Engagement::default();
        assert!((0..15).all(|_| f.update(0.5, &rule).is_none()));
        // Hysteresis: lows must push the count down to 3 before release.
        let mut lows = 0;
        while e.update(0.0, &rule) != Some(Transition::Disengage) {
            lows += 1;
            assert!(lows < 15);
        }
        // 7 above in the window at engagement; after k more lows the oldest highs drop out.
        assert!(e.above.iter().filter(|&&a| a).count() <= 3);
        assert!(!e.engaged());
    }

    #[test]
    fn unusable_rules_are_named() {
        assert!(EngagementConfig::paper(0.5).problem().is_none());
        assert!(EngagementConfig::paper(f32::NAN).problem().is_some());
        assert!(EngagementConfig { tau: 0.5, engage_frames: 0, release_frames: 0 }.problem().is_some());
        assert!(EngagementConfig { tau: 0.5, engage_frames: 5, release_frames: 5 }.problem().is_some());
        assert!(EngagementConfig { tau: 0.5, engage_frames: 16, release_frames: 3 }.problem().is_some());
    }
}
