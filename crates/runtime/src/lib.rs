//! From tracked observations to events a robot can act on.
//!
//! Per track, a [`Streamer`] gives the frame's intent probability exactly as the evaluation
//! scores it; the engagement rule is the paper's (p > tau for at least 7 of the last 15 frames)
//! with hysteresis: an engaged track disengages only when at most `release_frames` of its last
//! 15 frames are above tau, or when the tracker loses it.

pub mod bench;
pub mod frame_loop;
pub mod overlay;
pub mod pipeline;
pub mod sinks;

use std::collections::BTreeMap;

pub use frame_loop::{run_frames, LoopConfig, LoopFrame, Reconnect, RunError, RunSummary, Sink, SinkError, StopRequest};
pub use pipeline::{Pipeline, Step, StepTimes};

use beckon_core::Observation;
use beckon_features::{TrackHistory, TRACK_MEMORY_FRAMES};
pub use beckon_models::engagement::{Engagement, EngagementConfig, EngagementPhase, Transition};
use beckon_models::{Checkpoint, Streamer};
use serde::Serialize;

/// What happened to a track's engagement. Serialised as `"engage"` / `"disengage"`: the
/// JSON-lines event format is a public contract.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    /// The rule fired: the person intends to interact.
    Engage,
    /// The person no longer does, or is gone.
    Disengage,
}

/// Why a track disengaged. Serialised as `"intent_fell"` / `"track_lost"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum DisengageReason {
    /// At most `release_frames` of the last 15 probabilities were above tau.
    IntentFell,
    /// The tracker forgot the track, or the source ended.
    TrackLost,
}

/// An event for the robot.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Event {
    /// Engage or disengage.
    pub event: EventKind,
    /// Track id.
    pub track: u32,
    /// Frame index.
    pub frame: u64,
    /// Seconds from the start of the source.
    pub time_s: f64,
    /// The frame's intent probability (absent when the track was lost).
    pub probability: Option<f32>,
    /// The person's box `[x1, y1, x2, y2]` in image pixels (last seen).
    #[serde(rename = "box")]
    pub box_in_image: [f32; 4],
    /// Why a disengage happened.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub reason: Option<DisengageReason>,
}

impl Event {
    /// An engaged track the tracker forgot, or that was still engaged when the source ended.
    fn track_lost(track: u32, frame: u64, time_s: f64, last_box: [f32; 4]) -> Self {
        Self {
            event: EventKind::Disengage,
            track,
            frame,
            time_s,
            probability: None,
            box_in_image: last_box,
            reason: Some(DisengageReason::TrackLost),
        }
    }
}

/// One track's state in the current frame, for overlays and per-frame records.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrackState {
    /// Track id.
    pub track: u32,
    /// This frame's probability, once the track has 15 frames.
    pub probability: Option<f32>,
    /// Whether the track is engaged.
    pub engaged: bool,
    /// Where it stands with respect to the rule (`unknown` until its first probability).
    pub phase: EngagementPhase,
    /// Box in image pixels.
    #[serde(rename = "box")]
    pub box_in_image: [f32; 4],
}

struct PerTrack<'a> {
    streamer: Streamer<'a>,
    rule: Engagement,
    /// The last frame it was in, perceived or held.
    seen_frame: u64,
    /// The last perceived observation.
    last: Observation,
    /// Its recent boxes, for the motion features (perceived frames only).
    history: TrackHistory,
    /// Its frame vector, which frames not perceived repeat.
    last_vector: beckon_features::FrameVector,
}

impl PerTrack<'_> {
    /// Streams `v` and applies the rule: the frame's probability, and the event it caused.
    fn score(
        &mut self,
        v: &beckon_features::FrameVector,
        rule: &EngagementConfig,
        id: u32,
        frame: u64,
        time_s: f64,
        box_in_image: [f32; 4],
    ) -> (TrackState, Option<Event>) {
        let p = self.streamer.push(v);
        let event = p.and_then(|p| {
            let (event, reason) = match self.rule.update(p, v, rule)? {
                Transition::Engage => (EventKind::Engage, None),
                Transition::Disengage => (EventKind::Disengage, Some(DisengageReason::IntentFell)),
            };
            Some(Event { event, track: id, frame, time_s, probability: Some(p), box_in_image, reason })
        });
        let state = TrackState { track: id, probability: p, engaged: self.rule.engaged(), phase: self.rule.phase(rule), box_in_image };
        (state, event)
    }
}

/// Streaming intent for every track of a source.
pub struct IntentRuntime<'a> {
    checkpoint: &'a Checkpoint,
    /// The model's weights prepared for streaming, once for every track.
    weights: std::sync::Arc<beckon_models::StepWeights>,
    rule: EngagementConfig,
    tracks: BTreeMap<u32, PerTrack<'a>>,
    /// Frames a track may be unseen before it is dropped (the tracker's memory).
    pub forget_after: u64,
}

/// Frames a track may go unseen before the runtime drops it: when it comes back (under the
/// same id) it starts afresh, with a new window, no engagement and no motion.
pub const FORGET_AFTER_FRAMES: u64 = TRACK_MEMORY_FRAMES;

/// The stretches of one track the runtime streams as one, given the frames it was seen in
/// (ascending): a new stretch starts after a gap of more than `forget_after` frames. Offline
/// scoring cuts tracks here so that it sees exactly the windows the runtime sees.
pub fn live_stretches(frames: &[u32], forget_after: u64) -> Vec<std::ops::Range<usize>> {
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..frames.len() {
        if u64::from(frames[i]).saturating_sub(u64::from(frames[i - 1])) > forget_after {
            out.push(start..i);
            start = i;
        }
    }
    if !frames.is_empty() {
        out.push(start..frames.len());
    }
    out
}

impl std::fmt::Debug for IntentRuntime<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IntentRuntime")
            .field("rule", &self.rule)
            .field("tracks", &self.tracks.keys().collect::<Vec<_>>())
            .finish_non_exhaustive()
    }
}

impl<'a> IntentRuntime<'a> {
    /// A runtime for `checkpoint` with `rule`.
    pub fn new(checkpoint: &'a Checkpoint, rule: EngagementConfig) -> Self {
        Self {
            checkpoint,
            weights: beckon_models::StepWeights::of(checkpoint),
            rule,
            tracks: BTreeMap::new(),
            forget_after: FORGET_AFTER_FRAMES,
        }
    }

    /// Feeds one frame's tracked observations (those without a track are ignored) in an image of
    /// `image_size` (width, height; `None` when unknown: no geometry values) and returns the
    /// events it caused and the state of every track seen in it.
    pub fn step(
        &mut self,
        frame: u64,
        time_s: f64,
        observations: &[Observation],
        image_size: Option<[u32; 2]>,
    ) -> (Vec<Event>, Vec<TrackState>) {
        let mut events = Vec::new();
        let mut states = Vec::new();
        for obs in observations {
            let Some(id) = obs.track else { continue };
            // Back after longer than the tracker's memory: the old stretch ended unseen. This
            // does not depend on which frames in between were fed.
            if let Some(old) = self.tracks.get(&id).filter(|t| frame.saturating_sub(t.seen_frame) > self.forget_after) {
                if old.rule.engaged() {
                    events.push(Event::track_lost(id, frame, time_s, old.last.box_in_image));
                }
                self.tracks.remove(&id);
            }
            let (ckpt, weights) = (self.checkpoint, &self.weights);
            let t = self.tracks.entry(id).or_insert_with(|| PerTrack {
                streamer: Streamer::sharing(ckpt, std::sync::Arc::clone(weights)),
                rule: Engagement::default(),
                seen_frame: frame,
                last: obs.clone(),
                history: TrackHistory::default(),
                last_vector: [0.0; beckon_features::FRAME_DIMS],
            });
            let v = t.history.vector(frame, obs, image_size);
            t.seen_frame = frame;
            t.last = obs.clone();
            t.last_vector = v;
            let (state, event) = t.score(&v, &self.rule, id, frame, time_s, obs.box_in_image);
            events.extend(event);
            states.push(state);
        }
        self.forget(frame, time_s, &mut events);
        (events, states)
    }

    /// Drops the tracks unseen for longer than `forget_after` at `frame`: an engaged one
    /// disengages.
    fn forget(&mut self, frame: u64, time_s: f64, events: &mut Vec<Event>) {
        let forget = self.forget_after;
        let lost: Vec<u32> = self.tracks.iter().filter(|(_, t)| frame.saturating_sub(t.seen_frame) > forget).map(|(&id, _)| id).collect();
        for id in lost {
            if let Some(t) = self.tracks.remove(&id) {
                if t.rule.engaged() {
                    events.push(Event::track_lost(id, frame, time_s, t.last.box_in_image));
                }
            }
        }
    }

    /// A frame that was not perceived (`--perceive-every`): each track of `observations` (the
    /// last perceived frame's) streams its last frame vector again and counts as seen; motion
    /// stays measured between perceived frames. What the evaluation's `perceive-every` stresses
    /// do to the release's test tracks.
    pub fn repeat(&mut self, frame: u64, time_s: f64, observations: &[Observation]) -> (Vec<Event>, Vec<TrackState>) {
        let mut events = Vec::new();
        let mut states = Vec::new();
        for id in observations.iter().filter_map(|o| o.track) {
            let Some(t) = self.tracks.get_mut(&id) else { continue };
            t.seen_frame = frame;
            let v = t.last_vector;
            let (state, event) = t.score(&v, &self.rule, id, frame, time_s, t.last.box_in_image);
            events.extend(event);
            states.push(state);
        }
        self.forget(frame, time_s, &mut events);
        (events, states)
    }

    /// Ends the stream: every engaged track disengages (`track_lost`).
    pub fn finish(&mut self, frame: u64, time_s: f64) -> Vec<Event> {
        std::mem::take(&mut self.tracks)
            .into_iter()
            .filter(|(_, t)| t.rule.engaged())
            .map(|(id, t)| Event::track_lost(id, frame, time_s, t.last.box_in_image))
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn event_json_lines_keep_their_public_field_names_and_values() {
        let engage = Event {
            event: EventKind::Engage,
            track: 3,
            frame: 42,
            time_s: 4.2,
            probability: Some(0.75),
            box_in_image: [1.0, 2.0, 30.0, 40.0],
            reason: None,
        };
        assert_eq!(
            serde_json::to_string(&engage).unwrap(),
            r#"{"event":"engage","track":3,"frame":42,"time_s":4.2,"probability":0.75,"box":[1.0,2.0,30.0,40.0]}"#
        );
        let fell = Event { event: EventKind::Disengage, reason: Some(DisengageReason::IntentFell), ..engage.clone() };
        assert!(serde_json::to_string(&fell).unwrap().ends_with(r#""reason":"intent_fell"}"#));
        let lost = Event { event: EventKind::Disengage, probability: None, reason: Some(DisengageReason::TrackLost), ..engage };
        assert_eq!(
            serde_json::to_string(&lost).unwrap(),
            r#"{"event":"disengage","track":3,"frame":42,"time_s":4.2,"probability":null,"box":[1.0,2.0,30.0,40.0],"reason":"track_lost"}"#
        );
    }

    #[test]
    fn stretches_split_where_the_runtime_forgets() {
        assert_eq!(live_stretches(&[], 5), Vec::<std::ops::Range<usize>>::new());
        // 9 - 4 = 5 frames is within memory; 15 - 9 = 6 is not.
        assert_eq!(live_stretches(&[3, 4, 9, 15, 16], 5), vec![0..3, 3..5]);
        assert_eq!(live_stretches(&[0, 6, 12], 5), vec![0..1, 1..2, 2..3]);
    }
}
