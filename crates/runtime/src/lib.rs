//! From tracked observations to events a robot can act on.
//!
//! Per track, a [`Streamer`] gives the frame's intent probability exactly as the evaluation
//! scores it; the engagement rule counts seconds with hysteresis (p above tau for `engage_s`
//! of the last `window_s` seconds engages; below `release_tau` for `release_s` seconds, or the
//! tracker losing the track, releases).

pub mod bench;
pub mod frame_loop;
pub mod overlay;
pub mod pipeline;
pub mod sinks;

use std::collections::BTreeMap;

pub use frame_loop::{run_frames, LateFrames, LoopConfig, LoopFrame, Reconnect, RunError, RunSummary, Sink, SinkError, StopRequest};
pub use pipeline::{Pipeline, Step, StepTimes};

use beckon_core::Observation;
use beckon_features::{TrackHistory, TRACK_MEMORY_FRAMES, TRACK_MEMORY_S};
pub use beckon_intent::engagement::{Engagement, EngagementConfig, EngagementPhase, Transition};
use beckon_intent::{LiveCheckpoint, Stepping, Streamer};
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
    /// The probability stayed below the rule's release threshold for its release time.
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
    /// This frame's probability: once the track's window is full, or from its first step when
    /// the checkpoint says so (`first_probability`).
    pub probability: Option<f32>,
    /// Whether the track is engaged.
    pub engaged: bool,
    /// Where it stands with respect to the rule (`unknown` until its first probability).
    pub phase: EngagementPhase,
    /// Box in image pixels.
    #[serde(rename = "box")]
    pub box_in_image: [f32; 4],
}

/// How early, in model steps, a frame may come and still take the step due after it: a camera
/// at the model's rate whose frames come up to 30 % of a period early (against the first frame)
/// still steps once a frame, and a camera three times faster still steps at the frame of each
/// tick (below 1/3).
pub const CLOCK_TOLERANCE_STEPS: f64 = 0.3;

/// The model's clock: which of the model's steps fall due by a frame's time. The model steps at
/// the rate its checkpoint declares, whatever the camera's: step k is due at the first frame's
/// time plus k / rate, and a frame takes the steps due by its time, or by 0.3 of a step after
/// it (a camera's jitter must not move a step to the next frame). A camera at the model's
/// rate gives one step a frame (the clock changes nothing there); a faster one gives some frames
/// none (they update the overlay and outputs only); a slower one, or a dropped frame, gives a
/// frame several (the last observation held for the missing ones).
#[derive(Debug, Clone, PartialEq)]
pub struct ModelClock {
    rate_hz: f64,
    start_s: Option<f64>,
    /// Steps taken so far.
    steps: u64,
}

impl ModelClock {
    /// A clock at `rate_hz` steps per second.
    pub fn new(rate_hz: f64) -> Self {
        Self { rate_hz, start_s: None, steps: 0 }
    }

    /// A clock at `rate_hz` whose first step is due at `start_s` (a session's first frame), no
    /// step taken yet.
    pub fn starting_at(rate_hz: f64, start_s: f64) -> Self {
        Self { rate_hz, start_s: start_s.is_finite().then_some(start_s), steps: 0 }
    }

    /// The steps due at a frame at `time_s`: 1 at the first frame, then the ticks passed since
    /// the frame before (0 between ticks; a time that goes back gives none). A frame without a
    /// usable time (not finite) takes one step, as frames did before the clock.
    pub fn advance(&mut self, time_s: f64) -> u64 {
        if !time_s.is_finite() {
            self.steps += 1;
            return 1;
        }
        let start = *self.start_s.get_or_insert(time_s);
        let due = ((time_s - start) * self.rate_hz + CLOCK_TOLERANCE_STEPS).floor();
        // Saturating: a bad clock far in the future must not overflow (the steps are capped by
        // the caller anyway: more than a window's worth of held steps change nothing).
        let due = if due >= 0.0 { (due.min(u64::MAX as f64 / 2.0) as u64).saturating_add(1) } else { 0 };
        let n = due.saturating_sub(self.steps);
        self.steps = self.steps.max(due);
        n
    }

    /// The index of the latest step (0 at the first frame).
    pub fn step_index(&self) -> u64 {
        self.steps.saturating_sub(1)
    }
}

struct PerTrack<'a> {
    streamer: Streamer<'a>,
    rule: Engagement,
    /// The time it was last in a frame, perceived or held.
    seen_s: f64,
    /// Its latest probability (a frame between model steps shows it).
    probability: Option<f32>,
    /// Whether its model has stepped yet.
    stepped: bool,
    /// The last perceived observation.
    last: Observation,
    /// Its recent boxes and their times, for the motion features (perceived frames only).
    history: TrackHistory,
    /// Its frame vector, which frames not perceived repeat.
    last_vector: beckon_features::FrameVector,
}

/// Where a track's step happens: its id, the camera frame and time, its box.
#[derive(Clone, Copy)]
struct At {
    id: u32,
    frame: u64,
    time_s: f64,
    box_in_image: [f32; 4],
}

impl PerTrack<'_> {
    /// Streams `v` and applies the rule: the frame's probability, and the event it caused.
    fn score(&mut self, v: &beckon_features::FrameVector, rule: &EngagementConfig, at: At) -> (TrackState, Option<Event>) {
        let p = self.streamer.push(v);
        self.probability = p;
        self.stepped = true;
        let event = p.and_then(|p| {
            let (event, reason) = match self.rule.update(p, at.time_s, v, rule)? {
                Transition::Engage => (EventKind::Engage, None),
                Transition::Disengage => (EventKind::Disengage, Some(DisengageReason::IntentFell)),
            };
            Some(Event {
                event,
                track: at.id,
                frame: at.frame,
                time_s: at.time_s,
                probability: Some(p),
                box_in_image: at.box_in_image,
                reason,
            })
        });
        (self.state(rule, at.id, at.box_in_image), event)
    }

    /// Its state now, without stepping.
    fn state(&self, rule: &EngagementConfig, id: u32, box_in_image: [f32; 4]) -> TrackState {
        TrackState { track: id, probability: self.probability, engaged: self.rule.engaged(), phase: self.rule.phase(rule), box_in_image }
    }

    /// `steps` model steps at one frame: all but the last repeat its last frame vector (the
    /// observation held over the steps the source did not deliver), the last takes `v`. More
    /// than a window's held steps would change nothing the model or the rule can see.
    fn steps(
        &mut self,
        steps: u64,
        v: &beckon_features::FrameVector,
        rule: &EngagementConfig,
        at: At,
        events: &mut Vec<Event>,
    ) -> TrackState {
        let held = if self.stepped { steps.saturating_sub(1).min(beckon_features::WINDOW_LEN as u64) } else { 0 };
        for _ in 0..held {
            let last = self.last_vector;
            events.extend(self.score(&last, rule, at).1);
        }
        let (state, event) = self.score(v, rule, at);
        events.extend(event);
        state
    }
}

/// Streaming intent for every track of a source.
pub struct IntentRuntime<'a> {
    checkpoint: &'a LiveCheckpoint,
    rule: EngagementConfig,
    tracks: BTreeMap<u32, PerTrack<'a>>,
    /// Seconds a track may be unseen before it is dropped.
    pub forget_after_s: f64,
    /// How the model steps: once per perceived frame, or on its clock.
    stepping: Stepping,
    clock: ModelClock,
    /// Model steps the last frame took.
    last_steps: u64,
}

/// Frames a track may go unseen before outputs that count frames forget its id (ROS 2).
pub const FORGET_AFTER_FRAMES: u64 = TRACK_MEMORY_FRAMES;

/// Seconds a track may go unseen before the runtime drops it: when it comes back (under the
/// same id) it starts afresh, with a new window, no engagement and no motion.
pub const FORGET_AFTER_S: f64 = TRACK_MEMORY_S;

/// The stretches of one track the runtime streams as one, given the times it was seen at
/// (ascending): a new stretch starts after a gap of more than `forget_after_s` seconds. Offline
/// scoring cuts tracks here so that it sees exactly the windows the runtime sees.
pub fn live_stretches(times_s: &[f64], forget_after_s: f64) -> Vec<std::ops::Range<usize>> {
    let mut out = Vec::new();
    let mut start = 0;
    for i in 1..times_s.len() {
        if times_s[i] - times_s[i - 1] > forget_after_s {
            out.push(start..i);
            start = i;
        }
    }
    if !times_s.is_empty() {
        out.push(start..times_s.len());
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
    pub fn new(checkpoint: &'a LiveCheckpoint, rule: EngagementConfig) -> Self {
        Self {
            checkpoint,
            rule,
            tracks: BTreeMap::new(),
            forget_after_s: FORGET_AFTER_S,
            stepping: checkpoint.header.stepping(),
            clock: ModelClock::new(checkpoint.header.rate_hz()),
            last_steps: 0,
        }
    }

    /// How many model steps the last frame took (per-frame stepping: 1 for a perceived frame,
    /// 0 for a held one; on the clock, 0: a frame between steps; more than 1: a source slower
    /// than the model, or a frame dropped).
    pub fn last_steps(&self) -> u64 {
        self.last_steps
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
        let steps = match self.stepping {
            Stepping::PerFrame => 1,
            Stepping::Clock => self.clock.advance(time_s),
        };
        self.last_steps = steps;
        for obs in observations {
            let Some(id) = obs.track else { continue };
            // Back after longer than the tracker's memory: the old stretch ended unseen. This
            // does not depend on which frames in between were fed.
            if let Some(old) = self.tracks.get(&id).filter(|t| time_s - t.seen_s > self.forget_after_s) {
                if old.rule.engaged() {
                    events.push(Event::track_lost(id, frame, time_s, old.last.box_in_image));
                }
                self.tracks.remove(&id);
            }
            let ckpt = self.checkpoint;
            let t = self.tracks.entry(id).or_insert_with(|| PerTrack {
                streamer: Streamer::new(ckpt),
                rule: Engagement::default(),
                seen_s: time_s,
                probability: None,
                stepped: false,
                last: obs.clone(),
                history: TrackHistory::default(),
                last_vector: [0.0; beckon_features::FRAME_DIMS],
            });
            t.seen_s = time_s;
            t.last = obs.clone();
            if steps == 0 {
                // Between model steps: the frame moves the box, not the model.
                states.push(t.state(&self.rule, id, obs.box_in_image));
                continue;
            }
            // Motion is measured per second of the frames' own times, as training measured it.
            let v = t.history.vector(time_s, obs, image_size);
            states.push(t.steps(steps, &v, &self.rule, At { id, frame, time_s, box_in_image: obs.box_in_image }, &mut events));
            t.last_vector = v;
        }
        self.forget(frame, time_s, &mut events);
        (events, states)
    }

    /// Drops the tracks unseen for longer than `forget_after_s`: an engaged one disengages.
    fn forget(&mut self, frame: u64, time_s: f64, events: &mut Vec<Event>) {
        let forget = self.forget_after_s;
        let lost: Vec<u32> = self.tracks.iter().filter(|(_, t)| time_s - t.seen_s > forget).map(|(&id, _)| id).collect();
        for id in lost {
            if let Some(t) = self.tracks.remove(&id) {
                if t.rule.engaged() {
                    events.push(Event::track_lost(id, frame, time_s, t.last.box_in_image));
                }
            }
        }
    }

    /// A frame that was not perceived (`--perceive-every`, or a frame the run is behind for):
    /// each track of `observations` (the last perceived frame's) counts as seen. Stepped per
    /// frame, the model does not step: a held frame shows nothing new, and the next perceived
    /// frame's step time says how long it was. On the clock, the steps due stream the track's
    /// last frame vector again (motion stays measured between perceived frames): what the
    /// evaluation's `perceive-every` stresses do to the release's test tracks.
    pub fn repeat(&mut self, frame: u64, time_s: f64, observations: &[Observation]) -> (Vec<Event>, Vec<TrackState>) {
        let mut events = Vec::new();
        let mut states = Vec::new();
        let steps = match self.stepping {
            Stepping::PerFrame => 0,
            Stepping::Clock => self.clock.advance(time_s),
        };
        self.last_steps = steps;
        for id in observations.iter().filter_map(|o| o.track) {
            let Some(t) = self.tracks.get_mut(&id) else { continue };
            t.seen_s = time_s;
            let (v, box_in_image) = (t.last_vector, t.last.box_in_image);
            if steps == 0 || !t.stepped {
                states.push(t.state(&self.rule, id, box_in_image));
                continue;
            }
            states.push(t.steps(steps, &v, &self.rule, At { id, frame, time_s, box_in_image }, &mut events));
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

/// Streams a recorded `session` through a fresh [`IntentRuntime`] of `checkpoint` with `rule`,
/// frame by frame as the robot would have seen it (frame times from the session, else index /
/// `fps`): `on_frame` hears each frame's number, events and track states; the events of the
/// end (tracks still engaged disengage) are returned.
pub fn stream_session(
    checkpoint: &LiveCheckpoint,
    rule: EngagementConfig,
    session: &beckon_core::Session,
    fps: f64,
    mut on_frame: impl FnMut(u32, Vec<Event>, Vec<TrackState>),
) -> Vec<Event> {
    let mut runtime = IntentRuntime::new(checkpoint, rule);
    let time = |f: &beckon_core::Frame| f.time_s.unwrap_or(f64::from(f.frame) / fps);
    for frame in &session.frames {
        let (events, states) = runtime.step(u64::from(frame.frame), time(frame), &frame.persons, session.meta.image_size);
        on_frame(frame.frame, events, states);
    }
    let (last, t) = session.frames.last().map_or((0, 0.0), |f| (u64::from(f.frame), time(f)));
    runtime.finish(last, t)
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
    fn the_model_clock_steps_at_its_rate_whatever_the_camera() {
        let steps = |rate: f64, times: &[f64]| -> Vec<u64> {
            let mut c = ModelClock::new(rate);
            times.iter().map(|&t| c.advance(t)).collect()
        };
        // A camera at the model's rate, with a jitter of a tenth of a frame: one step a frame.
        let jittered: Vec<f64> = (0..50).map(|k| k as f64 / 10.0 + if k % 3 == 1 { -0.01 } else { 0.01 }).collect();
        assert!(steps(10.0, &jittered).iter().all(|&n| n == 1), "{:?}", steps(10.0, &jittered));
        // 30 fps into a 10 Hz model: a step on every third frame, at the frame of its tick.
        let thirty: Vec<f64> = (0..9).map(|k| k as f64 / 30.0).collect();
        assert_eq!(steps(10.0, &thirty), [1, 0, 0, 1, 0, 0, 1, 0, 0]);
        // 5 fps: two steps a frame; a dropped frame at 10 fps: two steps at the next.
        assert_eq!(steps(10.0, &[0.0, 0.2, 0.4]), [1, 2, 2]);
        assert_eq!(steps(10.0, &[0.0, 0.1, 0.3, 0.4]), [1, 1, 2, 1]);
        // A time that goes back takes no step; one without a time takes one; a huge jump does
        // not overflow.
        assert_eq!(steps(10.0, &[1.0, 0.5, 1.1]), [1, 0, 1]);
        assert_eq!(steps(10.0, &[0.0, f64::NAN, 0.1]), [1, 1, 0]);
        assert!(steps(10.0, &[0.0, 1e300])[1] > 1_000_000);
        let mut c = ModelClock::new(28.0);
        // 10 fps into a 28 Hz model: 2.8 steps a frame on average.
        let total: u64 = (0..10).map(|k| c.advance(k as f64 / 10.0)).sum();
        assert_eq!((total, c.step_index()), (26, 25));
    }

    #[test]
    fn stretches_split_where_the_runtime_forgets() {
        assert_eq!(live_stretches(&[], 0.5), Vec::<std::ops::Range<usize>>::new());
        // 0.8 - 0.4 = 0.4 s is within memory; 1.5 - 0.8 = 0.7 s is not.
        assert_eq!(live_stretches(&[0.3, 0.4, 0.8, 1.5, 1.6], 0.5), vec![0..3, 3..5]);
        assert_eq!(live_stretches(&[0.0, 0.6, 1.2], 0.5), vec![0..1, 1..2, 2..3]);
    }
}
