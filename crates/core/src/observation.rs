//! The dataset model every command shares: session -> frames -> person observations.
//!
//! All positions are in image pixels (`_in_image`). Observations carry the track id the tracker
//! gave them, so from here on offline data and the live camera look the same.

use serde::{Deserialize, Serialize};

/// COCO-17 keypoints per person.
pub const KEYPOINTS: usize = 17;
/// Emotion classes per face.
pub const EMOTIONS: usize = 7;
/// Emotion class order, as the release and FER/DeepFace use it.
pub const EMOTION_NAMES: [&str; EMOTIONS] = ["angry", "disgust", "fear", "happy", "sad", "surprise", "neutral"];
/// COCO-17 keypoint names, in order.
pub const KEYPOINT_NAMES: [&str; KEYPOINTS] = [
    "nose",
    "left_eye",
    "right_eye",
    "left_ear",
    "right_ear",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hip",
    "right_hip",
    "left_knee",
    "right_knee",
    "left_ankle",
    "right_ankle",
];

/// One person in one frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Observation {
    /// Track id from the tracker; `None` for a duplicate detection of someone already tracked.
    pub track: Option<u32>,
    /// Person box `[x1, y1, x2, y2]` in image pixels.
    #[serde(rename = "box")]
    pub box_in_image: [f32; 4],
    /// Detector score of the box, when the source has one (the release does not).
    #[serde(default)]
    pub score: Option<f32>,
    /// 17 COCO keypoints `[x, y, confidence]`, x and y in image pixels.
    #[serde(rename = "keypoints")]
    pub keypoints_in_image: [[f32; 3]; KEYPOINTS],
    /// Emotion probabilities in [`EMOTION_NAMES`] order summing to 1; `None` when no face was found.
    pub emotion: Option<[f32; EMOTIONS]>,
    /// Ground-truth intent, when labelled.
    #[serde(default)]
    pub label: Option<bool>,
}

/// One video frame and everyone in it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Frame {
    /// Index of the frame in its session, from 0.
    pub frame: u32,
    /// Seconds since the session started, when the source has timestamps (the release does not).
    #[serde(default)]
    pub time_s: Option<f64>,
    /// Persons detected, possibly none.
    pub persons: Vec<Observation>,
}

/// Facts about a session.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SessionMeta {
    /// Unique within a dataset, e.g. `20250507_141645`.
    pub id: String,
    /// Scene name such as `env1`, when known.
    pub scene: Option<String>,
    /// Recording time, ISO 8601 (`2025-05-07T14:16:45`), when known.
    pub recorded: Option<String>,
    /// Where the session came from: a file path or a description.
    pub source: String,
    /// Image width and height in pixels, when known.
    #[serde(default)]
    pub image_size: Option<[u32; 2]>,
    /// Frames per second, when known.
    #[serde(default)]
    pub fps: Option<f64>,
}

/// A recorded session.
#[derive(Debug, Clone, PartialEq)]
pub struct Session {
    /// Its metadata.
    pub meta: SessionMeta,
    /// Its frames, in order, including empty ones.
    pub frames: Vec<Frame>,
}

/// One person's observations across a session, in frame order.
#[derive(Debug, Clone)]
pub struct Track<'a> {
    /// Track id.
    pub id: u32,
    /// `(frame index, observation)` pairs, frames ascending. Frames where the track was missed
    /// are absent (the tracker's memory bridges short gaps).
    pub observations: Vec<(u32, &'a Observation)>,
}

impl Session {
    /// The session's tracks, ordered by id; duplicates (no track) are left out.
    pub fn tracks(&self) -> Vec<Track<'_>> {
        let mut by_id: std::collections::BTreeMap<u32, Vec<(u32, &Observation)>> = Default::default();
        for frame in &self.frames {
            for obs in &frame.persons {
                if let Some(id) = obs.track {
                    by_id.entry(id).or_default().push((frame.frame, obs));
                }
            }
        }
        by_id.into_iter().map(|(id, observations)| Track { id, observations }).collect()
    }

    /// Number of person observations in all frames.
    pub fn detections(&self) -> usize {
        self.frames.iter().map(|f| f.persons.len()).sum()
    }

    /// Frames per second: the declared `fps`, else the median rate between consecutive frames
    /// with times; `None` when neither is known (the release).
    pub fn frame_rate(&self) -> Option<f64> {
        if let Some(fps) = self.meta.fps.filter(|f| f.is_finite() && *f > 0.0) {
            return Some(fps);
        }
        let rates: Vec<f64> = self
            .frames
            .windows(2)
            .filter_map(|w| {
                let dt = w[1].time_s? - w[0].time_s?;
                let frames = f64::from(w[1].frame.checked_sub(w[0].frame)?);
                (dt > 0.0 && frames > 0.0).then(|| frames / dt)
            })
            .filter(|r| r.is_finite())
            .collect();
        median_of(rates)
    }
}

/// The median of `values` (the upper one of an even count); `None` for none.
pub fn median_of(mut values: Vec<f64>) -> Option<f64> {
    values.sort_by(f64::total_cmp);
    values.get(values.len() / 2).copied()
}

/// A problem with one field of an observation.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct FieldProblem {
    /// The field (`box`, `keypoints`, `emotion`, `score`).
    pub field: &'static str,
    /// What is wrong.
    pub detail: String,
}

impl Observation {
    /// Checks the invariants every reader and writer relies on: finite numbers, a non-empty box,
    /// confidences and score in [0, 1], emotion probabilities >= 0 summing to 1.
    pub fn check(&self) -> Result<(), FieldProblem> {
        let problem = |field, detail| Err(FieldProblem { field, detail });
        let b = self.box_in_image;
        if b.iter().any(|v| !v.is_finite()) || b[2] <= b[0] || b[3] <= b[1] {
            return problem("box", format!("needs finite x1 < x2 and y1 < y2, found {b:?}"));
        }
        for (k, kp) in self.keypoints_in_image.iter().enumerate() {
            if kp.iter().any(|v| !v.is_finite()) {
                return problem("keypoints", format!("keypoint {k} is not finite: {kp:?}"));
            }
            if !(0.0..=1.0 + 1e-6).contains(&kp[2]) {
                return problem("keypoints", format!("keypoint {k} confidence {} is outside [0, 1]", kp[2]));
            }
        }
        if let Some(s) = self.score {
            if !(0.0..=1.0 + 1e-6).contains(&s) {
                return problem("score", format!("{s} is outside [0, 1]"));
            }
        }
        if let Some(e) = self.emotion {
            let sum: f32 = e.iter().sum();
            if e.iter().any(|p| !p.is_finite() || *p < 0.0) || (sum - 1.0).abs() > 5e-3 {
                return problem("emotion", format!("probabilities must be >= 0 and sum to 1, found {e:?}"));
            }
        }
        Ok(())
    }
}
