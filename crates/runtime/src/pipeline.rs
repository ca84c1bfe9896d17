//! The live pipeline for one frame: perceive -> track -> stream intent -> events, with the time
//! each stage took. The frame loop ([`crate::frame_loop`]) drives it for `beckon run`, `bench
//! run`, `eval trials` and `extract`, so what is measured and evaluated is what runs on the robot.

use std::time::Instant;

use beckon_core::Observation;
use beckon_models::Checkpoint;
use beckon_perception::{Perceiver, PerceptionError};
use beckon_tracking::{assign_tracks, Tracker, TrackerConfig};
use image::RgbImage;

use crate::{EngagementConfig, Event, IntentRuntime, TrackState};

/// Milliseconds per stage for one frame (serialised by the live view under these names).
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct StepTimes {
    /// Reading and decoding the frame (set by the frame loop; 0 when stepped directly).
    pub decode_ms: f64,
    /// Letterbox, YOLO-pose, decode and NMS.
    pub pose_ms: f64,
    /// Face boxes and emotion.
    pub face_emotion_ms: f64,
    /// Track assignment.
    pub tracking_ms: f64,
    /// Features, temporal model and the engagement rule for every track.
    pub intent_ms: f64,
}

impl StepTimes {
    /// All stages together.
    pub fn total_ms(&self) -> f64 {
        self.decode_ms + self.pose_ms + self.face_emotion_ms + self.tracking_ms + self.intent_ms
    }
}

/// What one frame gave.
#[derive(Debug, Clone)]
pub struct Step {
    /// The frame's people, with track ids.
    pub observations: Vec<Observation>,
    /// Engage / disengage events this frame.
    pub events: Vec<Event>,
    /// Every track's state this frame.
    pub states: Vec<TrackState>,
    /// Stage times.
    pub times: StepTimes,
}

/// Perceiver and tracker (absent when replaying recorded observations) and intent runtime
/// (absent when perception only), stepped one frame at a time.
pub struct Pipeline<'a> {
    perception: Option<(Perceiver, Tracker)>,
    runtime: Option<IntentRuntime<'a>>,
}

impl std::fmt::Debug for Pipeline<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pipeline").finish_non_exhaustive()
    }
}

impl<'a> Pipeline<'a> {
    /// A pipeline with the default tracker.
    pub fn new(checkpoint: &'a Checkpoint, perceiver: Perceiver, rule: EngagementConfig) -> Self {
        Self { perception: Some((perceiver, Tracker::new(TrackerConfig::default()))), runtime: Some(IntentRuntime::new(checkpoint, rule)) }
    }

    /// The intent runtime alone, for sources that carry tracked observations (`beckon replay`):
    /// an image without them is an error.
    pub fn recorded(checkpoint: &'a Checkpoint, rule: EngagementConfig) -> Self {
        Self { perception: None, runtime: Some(IntentRuntime::new(checkpoint, rule)) }
    }

    /// Perception and tracking only (`beckon extract`): no model, no events, no states.
    pub fn perception_only(perceiver: Perceiver) -> Self {
        Self { perception: Some((perceiver, Tracker::new(TrackerConfig::default()))), runtime: None }
    }

    /// One frame (`index` from 0, `time_s` from the start of the source).
    pub fn step(&mut self, image: &RgbImage, index: u64, time_s: f64) -> Result<Step, PerceptionError> {
        let Some((perceiver, tracker)) = self.perception.as_mut() else {
            return Err(PerceptionError::Image(format!("frame {index}: an image without recorded people, and no perception models")));
        };
        let (persons, ms) = perceiver.perceive_timed(image)?;
        let t = Instant::now();
        let mut observations: Vec<Observation> = persons.iter().map(|p| p.observation()).collect();
        assign_tracks(tracker, &mut observations);
        let tracking_ms = t.elapsed().as_secs_f64() * 1e3;
        let mut step = self.intent(observations, [image.width(), image.height()], index, time_s);
        step.times.pose_ms = ms.pose_ms;
        step.times.face_emotion_ms = ms.face_emotion_ms;
        step.times.tracking_ms = tracking_ms;
        Ok(step)
    }

    /// One frame whose people are already perceived and tracked (a recorded session), in an
    /// image of `image_size` (width, height): from here on it is the live code.
    pub fn step_observed(&mut self, observations: Vec<Observation>, image_size: [u32; 2], index: u64, time_s: f64) -> Step {
        self.intent(observations, image_size, index, time_s)
    }

    fn intent(&mut self, observations: Vec<Observation>, image_size: [u32; 2], index: u64, time_s: f64) -> Step {
        let t = Instant::now();
        let (events, states) = match self.runtime.as_mut() {
            Some(r) => r.step(index, time_s, &observations, Some(image_size)),
            None => (Vec::new(), Vec::new()),
        };
        let intent_ms = t.elapsed().as_secs_f64() * 1e3;
        Step { observations, events, states, times: StepTimes { intent_ms, ..StepTimes::default() } }
    }

    /// The source ended (or failed) after frame `index`: engaged tracks disengage.
    pub fn finish(&mut self, index: u64, time_s: f64) -> Vec<Event> {
        self.runtime.as_mut().map_or_else(Vec::new, |r| r.finish(index, time_s))
    }
}
