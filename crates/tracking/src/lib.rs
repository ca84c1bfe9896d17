//! Links per-frame person detections into tracks with stable ids.
//!
//! The same tracker serves offline data (the MINT-RVAE release has no person ids) and, later, the
//! live runtime, so a model is trained on exactly the kind of sequences it will see on the robot.
//!
//! Association is greedy, best pairs first: a track and a detection are candidates when their
//! boxes overlap by `match_iou`, and candidates are ranked by IoU — or, when both carry at
//! least three keypoints visible in both, by the mean of IoU and keypoint similarity (COCO's
//! OKS against the track's last pose), which keeps identities right when people cross. Detections with a score go in two rounds,
//! as ByteTrack does: confident ones (score >= `high_score`) first, then the rest may only
//! continue a track left unmatched (they never start one), which keeps a person through a frame
//! of motion blur or partial occlusion. Within a round, confirmed tracks (seen in `min_hits`
//! frames) are matched before tentative ones, so a one-frame flicker cannot steal an
//! established identity. A detection left unmatched that overlaps one matched in the same frame
//! by `duplicate_iou` or more is a duplicate of that person (detectors emit these): it gets no
//! track rather than a spurious one. Tracks survive `max_missed_frames` frames without a match.

use beckon_core::Observation;
pub use beckon_core::{iou, oks, BoxInImage, KeypointsInImage as Keypoints};

/// Tracker settings; the defaults suit person boxes at 10-30 fps.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackerConfig {
    /// Least IoU between a track's last box and a detection for them to match.
    pub match_iou: f32,
    /// An unmatched detection overlapping a matched one at least this much is a duplicate.
    pub duplicate_iou: f32,
    /// Frames a track may go unmatched before it ends (its memory through occlusion).
    pub max_missed_frames: u32,
    /// Matches a track needs before it is confirmed and takes precedence.
    pub min_hits: u32,
    /// Detections at or above this score are matched first and may start tracks; lower ones
    /// only continue unmatched tracks.
    pub high_score: f32,
    /// Frames between updates (`--perceive-every K`). Above 1, detections are matched against
    /// where each track's box is predicted to be — its last box moved by its velocity per
    /// update, times the updates since it was seen — both boxes widened by
    /// [`BUFFER_PER_FRAME`] of their size per frame between updates (a track's first move has
    /// no velocity yet): a walker moves further between such updates than an IoU of 0.3
    /// bridges. At 1 (every frame) boxes are matched where they were, so the tracks of
    /// every-frame sources, the release's among them, stay as they are.
    pub frames_per_update: u32,
}

/// How much each box is widened on every side, per frame between updates, as a share of its
/// width and height (at most [`MAX_BUFFER`]).
pub const BUFFER_PER_FRAME: f32 = 0.1;
/// The widest buffer, as a share of the box's size on each side.
pub const MAX_BUFFER: f32 = 0.5;

impl Default for TrackerConfig {
    fn default() -> Self {
        Self { match_iou: 0.3, duplicate_iou: 0.6, max_missed_frames: 5, min_hits: 3, high_score: 0.5, frames_per_update: 1 }
    }
}

impl TrackerConfig {
    fn predicts(&self) -> bool {
        self.frames_per_update > 1
    }

    /// `b` widened by the buffer on every side (exactly `b` at one frame per update).
    fn buffered(&self, b: &BoxInImage) -> BoxInImage {
        let share = (BUFFER_PER_FRAME * self.frames_per_update.saturating_sub(1) as f32).min(MAX_BUFFER);
        let (dw, dh) = (share * (b[2] - b[0]), share * (b[3] - b[1]));
        [b[0] - dw, b[1] - dh, b[2] + dw, b[3] + dh]
    }
}

/// One detection for [`Tracker::update_detections`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detection {
    /// Box in image pixels.
    pub box_in_image: BoxInImage,
    /// Detector score (`None`: taken as confident).
    pub score: Option<f32>,
    /// Pose, when the detector gives one.
    pub keypoints: Option<Keypoints>,
}

#[derive(Debug, Clone)]
struct TrackState {
    id: u32,
    last_box: BoxInImage,
    last_keypoints: Option<Keypoints>,
    hits: u32,
    missed: u32,
    /// Change of the box's corners per update, from its last two matches (with
    /// `predict_motion`).
    velocity: [f32; 4],
}

impl TrackState {
    /// Where the box and keypoints are expected in this update.
    fn predicted(&self, predict: bool) -> (BoxInImage, Option<Keypoints>) {
        if !predict {
            return (self.last_box, self.last_keypoints);
        }
        let steps = (self.missed + 1) as f32;
        let b: BoxInImage = std::array::from_fn(|i| self.last_box[i] + self.velocity[i] * steps);
        let (dx, dy) =
            ((b[0] + b[2] - self.last_box[0] - self.last_box[2]) / 2.0, (b[1] + b[3] - self.last_box[1] - self.last_box[3]) / 2.0);
        let k = self.last_keypoints.map(|k| k.map(|[x, y, c]| [x + dx, y + dy, c]));
        (b, k)
    }
}

/// What the tracker decided for one detection.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Assignment {
    /// The detection belongs to this track (new or continuing).
    Track(u32),
    /// A duplicate of another detection in the same frame, which holds the track.
    Duplicate,
    /// A low-score detection that continued no track (it starts none).
    Unmatched,
}

impl Assignment {
    /// The track id, if any.
    pub fn track(self) -> Option<u32> {
        match self {
            Assignment::Track(id) => Some(id),
            Assignment::Duplicate | Assignment::Unmatched => None,
        }
    }
}

/// An online multi-person tracker. Feed it every frame in order, including empty ones.
#[derive(Debug, Clone)]
pub struct Tracker {
    config: TrackerConfig,
    tracks: Vec<TrackState>,
    next_id: u32,
}

impl Tracker {
    /// A tracker with no tracks; ids start at 1.
    pub fn new(config: TrackerConfig) -> Self {
        Self { config, tracks: Vec::new(), next_id: 1 }
    }

    /// Assigns this frame's detections (boxes in image pixels), all taken as confident, and
    /// advances one frame. Returns one assignment per detection, in input order.
    pub fn update(&mut self, boxes: &[BoxInImage]) -> Vec<Assignment> {
        self.update_scored(boxes, None)
    }

    /// As [`update`](Self::update), with detector scores for the two-round association. A
    /// low-score detection that continues no track is reported as [`Assignment::Unmatched`].
    pub fn update_scored(&mut self, boxes: &[BoxInImage], scores: Option<&[f32]>) -> Vec<Assignment> {
        let dets: Vec<Detection> = boxes
            .iter()
            .enumerate()
            .map(|(d, b)| Detection { box_in_image: *b, score: scores.and_then(|s| s.get(d).copied()), keypoints: None })
            .collect();
        self.update_detections(&dets)
    }

    /// As [`update_scored`](Self::update_scored), with poses: candidates are ranked by IoU and
    /// keypoint similarity together (see the module docs).
    pub fn update_detections(&mut self, dets: &[Detection]) -> Vec<Assignment> {
        let boxes: Vec<BoxInImage> = dets.iter().map(|d| d.box_in_image).collect();
        let mut assigned: Vec<Option<Assignment>> = vec![None; boxes.len()];
        let mut track_taken = vec![false; self.tracks.len()];
        let high: Vec<bool> = dets.iter().map(|d| d.score.is_none_or(|s| s >= self.config.high_score)).collect();
        // Boxes as compared (widened between updates; as they are at every frame), once.
        let compared: Vec<BoxInImage> = boxes.iter().map(|b| self.config.buffered(b)).collect();

        for (high_round, confirmed_stage) in [(true, true), (true, false), (false, true), (false, false)] {
            let mut pairs: Vec<(f32, usize, usize)> = Vec::new();
            for (t, track) in self.tracks.iter().enumerate() {
                if track_taken[t] || (track.hits >= self.config.min_hits) != confirmed_stage {
                    continue;
                }
                let (expected_box, expected_keypoints) = track.predicted(self.config.predicts());
                let expected_compared = self.config.buffered(&expected_box);
                for (d, b) in compared.iter().enumerate() {
                    if assigned[d].is_none() && high[d] == high_round {
                        let overlap = iou(&expected_compared, b);
                        if overlap >= self.config.match_iou {
                            let area = (expected_box[2] - expected_box[0]) * (expected_box[3] - expected_box[1]);
                            let pose = match (&expected_keypoints, &dets[d].keypoints) {
                                (Some(a), Some(k)) => oks(a, k, area),
                                _ => None,
                            };
                            pairs.push((pose.map_or(overlap, |p| 0.5 * (overlap + p)), t, d));
                        }
                    }
                }
            }
            // Best overlap first; ties broken by track then detection order, so runs repeat.
            pairs.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)).then(a.2.cmp(&b.2)));
            for (_, t, d) in pairs {
                if !track_taken[t] && assigned[d].is_none() {
                    track_taken[t] = true;
                    assigned[d] = Some(Assignment::Track(self.tracks[t].id));
                    let track = &mut self.tracks[t];
                    if self.config.predicts() {
                        let steps = (track.missed + 1) as f32;
                        track.velocity = std::array::from_fn(|i| (boxes[d][i] - track.last_box[i]) / steps);
                    }
                    track.last_box = boxes[d];
                    track.last_keypoints = dets[d].keypoints;
                    track.hits += 1;
                    track.missed = 0;
                }
            }
        }

        for (track, taken) in self.tracks.iter_mut().zip(&track_taken) {
            if !taken {
                track.missed += 1;
            }
        }
        self.tracks.retain(|t| t.missed <= self.config.max_missed_frames);

        // Unmatched detections: duplicates of a matched one, or new people.
        for d in 0..boxes.len() {
            if assigned[d].is_some() {
                continue;
            }
            if !high[d] {
                assigned[d] = Some(Assignment::Unmatched);
                continue;
            }
            let duplicate = (0..boxes.len()).any(|o| {
                o != d && matches!(assigned[o], Some(Assignment::Track(_))) && iou(&boxes[o], &boxes[d]) >= self.config.duplicate_iou
            });
            assigned[d] = Some(if duplicate {
                Assignment::Duplicate
            } else {
                let id = self.next_id;
                self.next_id += 1;
                self.tracks.push(TrackState {
                    id,
                    last_box: boxes[d],
                    last_keypoints: dets[d].keypoints,
                    hits: 1,
                    missed: 0,
                    velocity: [0.0; 4],
                });
                Assignment::Track(id)
            });
        }
        assigned.into_iter().map(|a| a.unwrap_or(Assignment::Duplicate)).collect()
    }
}

/// Gives one frame's observations their track ids: every source (the release, extracted video,
/// the live camera) links people through this one call. Detector scores, when present, drive
/// the two-round association.
pub fn assign_tracks(tracker: &mut Tracker, observations: &mut [Observation]) {
    let detections: Vec<Detection> = observations
        .iter()
        .map(|o| Detection { box_in_image: o.box_in_image, score: o.score, keypoints: Some(o.keypoints_in_image) })
        .collect();
    for (o, a) in observations.iter_mut().zip(tracker.update_detections(&detections)) {
        o.track = a.track();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shifted(b: BoxInImage, dx: f32) -> BoxInImage {
        [b[0] + dx, b[1], b[2] + dx, b[3]]
    }

    #[test]
    fn two_walkers_keep_their_ids_and_a_gap_is_bridged() {
        let mut tr = Tracker::new(TrackerConfig::default());
        let a = [100.0, 100.0, 200.0, 400.0];
        let b = [400.0, 100.0, 500.0, 400.0];
        assert_eq!(tr.update(&[a, b]), vec![Assignment::Track(1), Assignment::Track(2)]);
        // Reversed input order: ids follow the boxes, not the order.
        assert_eq!(tr.update(&[shifted(b, -5.0), shifted(a, 5.0)]), vec![Assignment::Track(2), Assignment::Track(1)]);
        // A leaves for 3 frames (within memory), then returns near where it was.
        for _ in 0..3 {
            assert_eq!(tr.update(&[shifted(b, -5.0)]), vec![Assignment::Track(2)]);
        }
        assert_eq!(tr.update(&[shifted(a, 10.0)]), vec![Assignment::Track(1)]);
    }

    #[test]
    fn low_score_detections_continue_tracks_but_start_none() {
        let mut tr = Tracker::new(TrackerConfig::default());
        let a = [100.0, 100.0, 200.0, 400.0];
        let far = [400.0, 100.0, 500.0, 400.0];
        assert_eq!(tr.update_scored(&[a], Some(&[0.9])), vec![Assignment::Track(1)]);
        // Blurred frame: A's detection scores 0.3 and still continues track 1; a low-score box
        // elsewhere starts nothing.
        assert_eq!(tr.update_scored(&[shifted(a, 4.0), far], Some(&[0.3, 0.2])), vec![Assignment::Track(1), Assignment::Unmatched]);
        // A confident detection wins the track over a low one overlapping it as well.
        let near = shifted(a, 6.0);
        assert_eq!(tr.update_scored(&[shifted(a, 5.0), near], Some(&[0.2, 0.8])), vec![Assignment::Unmatched, Assignment::Track(1)]);
    }

    #[test]
    fn memory_runs_out() {
        let cfg = TrackerConfig { max_missed_frames: 2, ..TrackerConfig::default() };
        let mut tr = Tracker::new(cfg);
        let a = [100.0, 100.0, 200.0, 400.0];
        assert_eq!(tr.update(&[a]), vec![Assignment::Track(1)]);
        for _ in 0..3 {
            tr.update(&[]);
        }
        assert_eq!(tr.update(&[a]), vec![Assignment::Track(2)]);
    }

    #[test]
    fn a_duplicate_box_gets_no_track_and_cannot_steal_the_identity() {
        let mut tr = Tracker::new(TrackerConfig::default());
        let a = [100.0, 100.0, 200.0, 400.0];
        for i in 0..5 {
            assert_eq!(tr.update(&[shifted(a, i as f32)]), vec![Assignment::Track(1)]);
        }
        // The detector fires twice on the same person.
        let dup = [103.0, 102.0, 201.0, 396.0];
        assert_eq!(tr.update(&[dup, shifted(a, 5.0)]), vec![Assignment::Duplicate, Assignment::Track(1)]);
        assert_eq!(tr.update(&[shifted(a, 6.0)]), vec![Assignment::Track(1)]);
    }

    #[test]
    fn a_confirmed_track_wins_over_a_newer_tentative_one() {
        let mut tr = Tracker::new(TrackerConfig { duplicate_iou: 0.95, ..TrackerConfig::default() });
        let a = [100.0, 100.0, 200.0, 400.0];
        for _ in 0..4 {
            tr.update(&[a]);
        }
        // A second box overlapping A by about 0.5: below the duplicate bar, so a new track (2).
        let b = [140.0, 100.0, 240.0, 400.0];
        assert_eq!(tr.update(&[a, b]), vec![Assignment::Track(1), Assignment::Track(2)]);
        // Next frame one box, closer to B's last box than to A's: the confirmed track 1 is matched
        // first, since its IoU (0.54) clears the bar.
        let c = [130.0, 100.0, 230.0, 400.0];
        assert!(iou(&a, &c) >= 0.3 && iou(&b, &c) > iou(&a, &c));
        assert_eq!(tr.update(&[c]), vec![Assignment::Track(1)]);
    }

    #[test]
    fn a_walker_seen_every_fifth_frame_keeps_one_id_with_motion_predicted() {
        // 8 px a frame, seen every 5th: 40 px between updates on a 60 px wide box (IoU 0.2).
        let at = |update: usize| shifted([100.0, 100.0, 160.0, 300.0], 40.0 * update as f32);
        assert!(iou(&at(0), &at(1)) < 0.3);
        let ids = |cfg: TrackerConfig| {
            let mut tr = Tracker::new(cfg);
            (0..8).map(|u| tr.update(&[at(u)])[0].track().unwrap_or(0)).collect::<Vec<_>>()
        };
        assert_eq!(ids(TrackerConfig::default()), [1, 2, 3, 4, 5, 6, 7, 8], "without prediction each update is a new person");
        let predicted = TrackerConfig { frames_per_update: 5, ..TrackerConfig::default() };
        // The first move has no velocity yet; the buffer bridges it, the velocity the rest.
        assert_eq!(ids(predicted), [1; 8]);
        // A missed update is bridged by the velocity times two.
        let mut tr = Tracker::new(predicted);
        tr.update(&[at(0)]);
        tr.update(&[[100.0, 100.0, 160.0, 300.0]]);
        assert_eq!(tr.update(&[at(0)]), [Assignment::Track(1)]);
    }

    fn pose_at(x: f32) -> Keypoints {
        std::array::from_fn(|k| [x + (k % 5) as f32 * 4.0, 20.0 + k as f32 * 10.0, 0.9])
    }

    #[test]
    fn keypoints_keep_identities_where_boxes_alone_would_swap_them() {
        // Frame 1: A and B side by side, poses around x = 40 and x = 100.
        let a = Detection { box_in_image: [0.0, 0.0, 100.0, 200.0], score: None, keypoints: Some(pose_at(40.0)) };
        let b = Detection { box_in_image: [60.0, 0.0, 160.0, 200.0], score: None, keypoints: Some(pose_at(100.0)) };
        // Frame 2: boxes that overlap the other person's old box more (IoU 0.82 vs 0.33), poses
        // that stay put (+5 px): boxes alone swap A and B, boxes with poses do not.
        let x = Detection { box_in_image: [50.0, 0.0, 150.0, 200.0], score: None, keypoints: Some(pose_at(45.0)) };
        let y = Detection { box_in_image: [10.0, 0.0, 110.0, 200.0], score: None, keypoints: Some(pose_at(105.0)) };
        let mut with_pose = Tracker::new(TrackerConfig::default());
        assert_eq!(with_pose.update_detections(&[a, b]), vec![Assignment::Track(1), Assignment::Track(2)]);
        assert_eq!(with_pose.update_detections(&[x, y]), vec![Assignment::Track(1), Assignment::Track(2)]);
        let mut boxes_only = Tracker::new(TrackerConfig::default());
        boxes_only.update(&[a.box_in_image, b.box_in_image]);
        assert_eq!(boxes_only.update(&[x.box_in_image, y.box_in_image]), vec![Assignment::Track(2), Assignment::Track(1)]);
    }
}
