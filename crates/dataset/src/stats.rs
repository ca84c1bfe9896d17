//! Counts over a dataset: what `beckon data stats` prints.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::model::Session;

/// Tracks at least this long can hold a full 15-frame window.
pub const WINDOW_FRAMES: usize = 15;

/// Counts for one scene.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct SceneStats {
    /// Sessions in the scene.
    pub sessions: usize,
    /// Frames, empty ones included.
    pub frames: usize,
    /// Person observations.
    pub detections: usize,
    /// Observations labelled intent.
    pub intent_detections: usize,
}

/// Counts over a whole dataset.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize)]
pub struct DatasetStats {
    /// Sessions.
    pub sessions: usize,
    /// Frames, empty ones included.
    pub frames: usize,
    /// Person observations (duplicates included).
    pub detections: usize,
    /// Observations labelled intent.
    pub intent_detections: usize,
    /// How many frames hold 0, 1, 2, ... persons (keys are the person counts).
    pub frames_by_persons: BTreeMap<String, usize>,
    /// Observations with no face (no emotion vector).
    pub no_face: usize,
    /// Sessions with at least one intent observation.
    pub sessions_with_intent: usize,
    /// Tracks over all sessions.
    pub tracks: usize,
    /// Tracks of at least 15 observations.
    pub tracks_min_15: usize,
    /// Observations in those tracks.
    pub detections_in_tracks_min_15: usize,
    /// Intent observations in those tracks.
    pub intent_detections_in_tracks_min_15: usize,
    /// Observations without a track: duplicates of another detection in the same frame, and
    /// low-score detections that continued no track.
    pub duplicates: usize,
    /// The same counts per scene (`unknown` when a session has none).
    pub by_scene: BTreeMap<String, SceneStats>,
}

impl DatasetStats {
    /// Counts `sessions`.
    pub fn of(sessions: &[Session]) -> Self {
        let mut s = DatasetStats { sessions: sessions.len(), ..Default::default() };
        for session in sessions {
            let scene = s.by_scene.entry(session.meta.scene.clone().unwrap_or_else(|| "unknown".into())).or_default();
            scene.sessions += 1;
            scene.frames += session.frames.len();
            let mut intent_here = 0;
            for frame in &session.frames {
                *s.frames_by_persons.entry(frame.persons.len().to_string()).or_default() += 1;
                for obs in &frame.persons {
                    s.detections += 1;
                    scene.detections += 1;
                    if obs.label == Some(true) {
                        intent_here += 1;
                    }
                    s.no_face += usize::from(obs.emotion.is_none());
                    s.duplicates += usize::from(obs.track.is_none());
                }
            }
            scene.intent_detections += intent_here;
            s.intent_detections += intent_here;
            s.sessions_with_intent += usize::from(intent_here > 0);
            s.frames += session.frames.len();
            for track in session.tracks() {
                s.tracks += 1;
                if track.observations.len() >= WINDOW_FRAMES {
                    s.tracks_min_15 += 1;
                    s.detections_in_tracks_min_15 += track.observations.len();
                    s.intent_detections_in_tracks_min_15 += track.observations.iter().filter(|(_, o)| o.label == Some(true)).count();
                }
            }
        }
        s
    }
}
