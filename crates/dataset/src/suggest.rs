//! Labels suggested from what people did (`beckon data suggest`): a robot knows, after the fact,
//! who came up to it and stayed. A track that reached the robot — its box at least a share of
//! the image's height, while not walking across the image, for a while — is an interaction,
//! from the start of its last approach (walking back from the frame it reached the robot while
//! its box had been growing); every other track is "no intent". A suggestion for a person to
//! confirm or correct, not a label: the parameters were chosen on the release, where the
//! authors' labels are known (docs/history.md gives the agreement, per scene).

use serde::Serialize;

use crate::model::{Session, Track};

/// The outcome rule's parameters.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SuggestConfig {
    /// The box's height as a share of the image's at which a person has reached the robot.
    pub min_height_share: f32,
    /// For how long, in seconds, the track must stay reached (and not passing) in a row.
    pub min_time_s: f64,
    /// Sideways speed of the box centre above which a person is passing, not staying, in box
    /// heights per second (over the last half second).
    pub max_lateral_speed: f32,
}

impl Default for SuggestConfig {
    /// Chosen on the release's 77 sessions by `scripts/suggest_grid.py` (most sessions agreeing,
    /// then the smallest median onset error; docs/history.md): 0.6 of the image height for 1 s,
    /// at most 0.3 box heights/s sideways.
    fn default() -> Self {
        Self { min_height_share: 0.6, min_time_s: 1.0, max_lateral_speed: 0.3 }
    }
}

/// Observations over which the sideways speed is measured (half a second at 10 fps).
const LATERAL_SPAN: usize = 5;

/// The suggested onset of `track` (a frame number), or `None`: no intent. `fps` turns the
/// rule's times into frames; `image_height` is the session's.
pub fn suggested_onset(track: &Track<'_>, image_height: f32, fps: f64, cfg: &SuggestConfig) -> Option<u32> {
    let obs = &track.observations;
    let height = |i: usize| {
        let b = obs[i].1.box_in_image;
        b[3] - b[1]
    };
    let centre = |i: usize| {
        let b = obs[i].1.box_in_image;
        (b[0] + b[2]) / 2.0
    };
    let need = ((cfg.min_time_s * fps).round() as usize).max(1);
    let mut run = 0;
    for i in 0..obs.len() {
        let j = i.saturating_sub(LATERAL_SPAN);
        let frames = obs[i].0.saturating_sub(obs[j].0).max(1) as f32;
        let lateral = (centre(i) - centre(j)).abs() / frames / height(i).max(1.0) * fps as f32;
        let staying = height(i) >= cfg.min_height_share * image_height && lateral <= cfg.max_lateral_speed;
        run = if staying { run + 1 } else { 0 };
        if run >= need {
            // The last approach: back from where it reached the robot while the box grew.
            let mut k = i + 1 - need;
            while k > 0 && height(k - 1) <= height(k) {
                k -= 1;
            }
            return Some(obs[k].0);
        }
    }
    None
}

/// `session` with every tracked person's labels replaced by the suggestion: intent from the
/// suggested onset on, no intent before it and for every other track; duplicates (no track)
/// stay unlabelled.
pub fn suggest_labels(session: &Session, fps: f64, cfg: &SuggestConfig) -> Session {
    let image_height = session.meta.image_size.map_or(480.0, |s| s[1] as f32);
    let onsets: std::collections::BTreeMap<u32, Option<u32>> =
        session.tracks().iter().map(|t| (t.id, suggested_onset(t, image_height, fps, cfg))).collect();
    let mut out = session.clone();
    for frame in &mut out.frames {
        for p in &mut frame.persons {
            p.label = p.track.map(|id| onsets.get(&id).copied().flatten().is_some_and(|on| frame.frame >= on));
        }
    }
    out
}

/// How suggested labels agree with a dataset's own.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Agreement {
    /// Sessions with a label.
    pub sessions: usize,
    /// Sessions where "anyone intends to interact" is the same both ways.
    pub sessions_agreeing: usize,
    /// Tracks with a label.
    pub tracks: usize,
    /// Tracks whose "intends to interact" is the same both ways.
    pub tracks_agreeing: usize,
    /// Per session with intent both ways: first suggested minus first labelled intent frame.
    pub onset_errors_frames: Vec<i64>,
}

impl Agreement {
    /// Median and 90th percentile (nearest rank) of the onset errors' sizes, in frames.
    pub fn onset_error_median_p90(&self) -> Option<(i64, i64)> {
        let mut a: Vec<i64> = self.onset_errors_frames.iter().map(|e| e.abs()).collect();
        a.sort_unstable();
        let rank = |q: f64| a[((q * a.len() as f64).ceil() as usize).clamp(1, a.len()) - 1];
        (!a.is_empty()).then(|| (rank(0.5), rank(0.9)))
    }
}

/// Compares the suggestion with the labels `sessions` carry; `fps(session)` gives each
/// session's rate.
pub fn agreement(sessions: &[Session], fps: impl Fn(&Session) -> f64, cfg: &SuggestConfig) -> Agreement {
    let mut a = Agreement { sessions: 0, sessions_agreeing: 0, tracks: 0, tracks_agreeing: 0, onset_errors_frames: Vec::new() };
    for s in sessions {
        let image_height = s.meta.image_size.map_or(480.0, |x| x[1] as f32);
        let (mut truth, mut suggested) = (None::<u32>, None::<u32>);
        let mut labelled = false;
        for t in s.tracks() {
            let labels: Vec<(u32, bool)> = t.observations.iter().filter_map(|(f, o)| o.label.map(|l| (*f, l))).collect();
            if labels.is_empty() {
                continue;
            }
            labelled = true;
            let onset = labels.iter().find(|(_, l)| *l).map(|(f, _)| *f);
            let sug = suggested_onset(&t, image_height, fps(s), cfg);
            a.tracks += 1;
            a.tracks_agreeing += usize::from(onset.is_some() == sug.is_some());
            truth = truth.min(onset).or(truth).or(onset);
            suggested = suggested.min(sug).or(suggested).or(sug);
        }
        if !labelled {
            continue;
        }
        a.sessions += 1;
        a.sessions_agreeing += usize::from(truth.is_some() == suggested.is_some());
        if let (Some(t), Some(s)) = (truth, suggested) {
            a.onset_errors_frames.push(i64::from(s) - i64::from(t));
        }
    }
    a
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::{Frame, Observation, SessionMeta};

    fn person(track: u32, x: f32, height: f32) -> Observation {
        let (y1, y2) = (470.0 - height, 470.0);
        Observation {
            track: Some(track),
            box_in_image: [x, y1, x + height * 0.4, y2],
            score: None,
            keypoints_in_image: std::array::from_fn(|k| [x + k as f32, y1 + k as f32, 0.9]),
            emotion: None,
            label: None,
        }
    }

    /// Three people over 80 frames at 10 fps in a 640 x 480 image: one walks up (box growing
    /// from 100 to 400 px over frames 10-40) and stays; one walks past close (400 px tall,
    /// 20 px a frame sideways); one stands far away (150 px) all along.
    fn session() -> Session {
        let frames = (0..80u32)
            .map(|f| {
                let up = if f < 10 { 100.0 } else { (100.0 + 10.0 * (f - 10) as f32).min(400.0) };
                let persons = vec![person(1, 300.0, up), person(2, (f * 20) as f32 % 600.0, 400.0), person(3, 50.0, 150.0)];
                Frame { frame: f, time_s: None, persons }
            })
            .collect();
        let meta =
            SessionMeta { id: "s".into(), scene: None, recorded: None, source: "crafted".into(), image_size: Some([640, 480]), fps: None };
        Session { meta, frames }
    }

    #[test]
    fn who_came_up_and_stayed_is_the_interaction_from_the_start_of_the_approach() {
        let s = session();
        let cfg = SuggestConfig::default();
        let onsets: Vec<Option<u32>> = s.tracks().iter().map(|t| suggested_onset(t, 480.0, 10.0, &cfg)).collect();
        // Track 1 reaches 0.6 x 480 = 288 px at frame 29 and stays; walking back, its box grew
        // from frame 10 and stood still (did not shrink) before: the approach starts at 0.
        assert_eq!(onsets[0], Some(0));
        // Passing close: tall but fast sideways. Far away: never tall.
        assert_eq!(onsets[1..], [None, None]);
        let labelled = suggest_labels(&s, 10.0, &cfg);
        let label_of = |f: usize, track: u32| labelled.frames[f].persons.iter().find(|p| p.track == Some(track)).and_then(|p| p.label);
        assert_eq!((label_of(5, 1), label_of(50, 1), label_of(50, 2), label_of(50, 3)), (Some(true), Some(true), Some(false), Some(false)));
        // Agreement with labels that say track 1 from frame 20: the session agrees, the onset is
        // 20 frames early; every track agrees.
        let mut truth = s.clone();
        for f in &mut truth.frames {
            for p in &mut f.persons {
                p.label = Some(p.track == Some(1) && f.frame >= 20);
            }
        }
        let a = agreement(&[truth], |_| 10.0, &cfg);
        assert_eq!((a.sessions, a.sessions_agreeing, a.tracks, a.tracks_agreeing), (1, 1, 3, 3));
        assert_eq!(a.onset_errors_frames, [-20]);
        assert_eq!(a.onset_error_median_p90(), Some((20, 20)));
    }

    #[test]
    fn the_approach_starts_where_the_box_last_stopped_growing() {
        // Standing (box shrinking slightly: leaning back) until frame 15, then walking up.
        let mut s = session();
        for f in &mut s.frames {
            let h = if f.frame < 15 { 110.0 - f.frame as f32 * 0.5 } else { (103.0 + 15.0 * (f.frame - 15) as f32).min(400.0) };
            f.persons = vec![person(1, 300.0, h)];
        }
        let t = &s.tracks()[0];
        assert_eq!(suggested_onset(t, 480.0, 10.0, &SuggestConfig::default()), Some(14));
        // A higher bar it never reaches: no intent.
        assert_eq!(suggested_onset(t, 480.0, 10.0, &SuggestConfig { min_height_share: 0.9, ..SuggestConfig::default() }), None);
    }
}
