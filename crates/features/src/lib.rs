//! The paper's per-frame features (section III, eqs. 1-3), the training-split standardiser, and
//! 15-frame windows over tracks.
//!
//! A frame vector is `[u~1, v~1, s1, ..., u~17, v~17, s17, q1..q7]` (D = 58): each keypoint
//! normalised inside the person box, `((u - u_min) / w, (v - v_min) / h)`, its confidence `s`
//! untouched, then the 7 emotion probabilities. A missing face stays an all-zero emotion vector,
//! as the release stores it: the models see "no face" as zeros, not as a guess.
//! The 34 coordinates are then standardised with statistics of the training split only.

pub mod export;

use beckon_core::{Observation, Session, EMOTIONS, KEYPOINTS};
use serde::{Deserialize, Serialize};

/// Pose values per frame: 17 keypoints x (u, v, s).
pub const POSE_DIMS: usize = 3 * KEYPOINTS;
/// The paper's values per frame (D = 58): pose, then emotion.
pub const MULTIMODAL_DIMS: usize = POSE_DIMS + EMOTIONS;
/// Beyond the paper, after the 58: the box in the image, its motion, the head's yaw
/// (see [`set_geometry`]).
pub const GEOMETRY_DIMS: usize = 6;
/// Beyond the paper, after the geometry: where the track's last second says the person is
/// going, and the time since its previous step (see [`set_trajectory`]).
pub const TRAJECTORY_DIMS: usize = 6;
/// Where the geometry values lie in a [`FrameVector`].
pub const GEOMETRY: std::ops::Range<usize> = MULTIMODAL_DIMS..MULTIMODAL_DIMS + GEOMETRY_DIMS;
/// Where the trajectory values lie in a [`FrameVector`].
pub const TRAJECTORY: std::ops::Range<usize> = GEOMETRY.end..GEOMETRY.end + TRAJECTORY_DIMS;
/// Values per frame vector.
pub const FRAME_DIMS: usize = TRAJECTORY.end;
/// Frames a track may go unseen and still keep its id in outputs that count frames (ROS 2 ids,
/// `--perceive-every`'s bound).
pub const TRACK_MEMORY_FRAMES: u64 = 5;
/// Seconds a track may go unseen and still be the same stretch: the live runtime forgets it
/// after this, and motion values restart from zero. Why 0.5 s: a 5 fps camera that drops one
/// frame (a 0.4 s gap) keeps the track; at the release's rate it is 14 frames, beyond the
/// tracker's own 5-frame memory, so the release's tracks are cut where the tracker cut them.
pub const TRACK_MEMORY_S: f64 = 0.5;
/// The span of a track's past that the trajectory values read, in seconds.
pub const TRAJECTORY_SPAN_S: f64 = 1.0;
/// Most boxes of that span kept (a camera faster than 40 fps is thinned to 40 a second).
const TRAJECTORY_POINTS: usize = 40;
/// Coordinates (u and v of every keypoint) that the standardiser touches.
pub const COORD_DIMS: usize = 2 * KEYPOINTS;
/// Frames per window.
pub const WINDOW_LEN: usize = 15;
/// A window is positive when at least this many of its frames are (the paper's rule).
pub const WINDOW_POSITIVE_MIN: usize = 7;

/// One frame's features, before standardisation.
pub type FrameVector = [f32; FRAME_DIMS];

/// Which part of the frame vector a model sees.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FeatureSet {
    /// The 51 pose values.
    Pose,
    /// The 7 emotion probabilities.
    Emotion,
    /// All 58.
    Multimodal,
    /// Beyond the paper: the 58 and the 6 geometry values (box in the image, its motion, head
    /// yaw).
    #[serde(rename = "multimodal-geometry")]
    MultimodalGeometry,
    /// Beyond the paper: the 51 pose values and the 6 geometry values (no emotion).
    #[serde(rename = "pose-geometry")]
    PoseGeometry,
    /// Beyond the paper: `pose-geometry` and the 5 trajectory values (no emotion).
    #[serde(rename = "pose-trajectory")]
    PoseTrajectory,
    /// Beyond the paper: every value, `multimodal-geometry` and the 5 trajectory values.
    #[serde(rename = "multimodal-trajectory")]
    MultimodalTrajectory,
}

impl FeatureSet {
    /// Every set, in the order flags list them.
    pub const ALL: [FeatureSet; 7] = [
        FeatureSet::Pose,
        FeatureSet::Emotion,
        FeatureSet::Multimodal,
        FeatureSet::MultimodalGeometry,
        FeatureSet::PoseGeometry,
        FeatureSet::PoseTrajectory,
        FeatureSet::MultimodalTrajectory,
    ];

    /// Values per frame this set selects.
    pub fn dims(self) -> usize {
        self.parts().iter().map(|r| r.len()).sum()
    }

    /// Where the set lies in a [`FrameVector`]: ascending, disjoint ranges, read in order.
    // A slice of one range is meant: a set can have several parts.
    #[allow(clippy::single_range_in_vec_init)]
    pub fn parts(self) -> &'static [std::ops::Range<usize>] {
        const POSE: std::ops::Range<usize> = 0..POSE_DIMS;
        match self {
            FeatureSet::Pose => &[POSE],
            FeatureSet::Emotion => &[POSE_DIMS..MULTIMODAL_DIMS],
            FeatureSet::Multimodal => &[0..MULTIMODAL_DIMS],
            FeatureSet::MultimodalGeometry => &[0..GEOMETRY.end],
            FeatureSet::PoseGeometry => &[POSE, GEOMETRY],
            FeatureSet::PoseTrajectory => &[POSE, GEOMETRY.start..TRAJECTORY.end],
            FeatureSet::MultimodalTrajectory => &[0..FRAME_DIMS],
        }
    }

    /// One past the last index of the frame vector the set reads (an older, shorter layout
    /// serves a set that reads no further).
    pub fn end(self) -> usize {
        self.parts().last().map_or(0, |r| r.end)
    }

    /// Whether the set reads the 7 emotion probabilities.
    pub fn reads_emotion(self) -> bool {
        self.parts().iter().any(|r| r.start < MULTIMODAL_DIMS && r.end > POSE_DIMS)
    }

    /// Appends the set's values of `v` to `out`.
    pub fn select_into(self, v: &FrameVector, out: &mut Vec<f32>) {
        for r in self.parts() {
            out.extend_from_slice(&v[r.clone()]);
        }
    }

    /// Lower-case name, as flags and reports spell it.
    pub fn name(self) -> &'static str {
        match self {
            FeatureSet::Pose => "pose",
            FeatureSet::Emotion => "emotion",
            FeatureSet::Multimodal => "multimodal",
            FeatureSet::MultimodalGeometry => "multimodal-geometry",
            FeatureSet::PoseGeometry => "pose-geometry",
            FeatureSet::PoseTrajectory => "pose-trajectory",
            FeatureSet::MultimodalTrajectory => "multimodal-trajectory",
        }
    }
}

/// Index of keypoint `k`'s normalised u in a frame vector (v is the next, s the one after).
pub const fn keypoint_index(k: usize) -> usize {
    3 * k
}

/// Eqs. (1)-(3): the frame vector of one observation, geometry left at zero (see
/// [`frame_vector_in`]).
pub fn frame_vector(obs: &Observation) -> FrameVector {
    let [x1, y1, x2, y2] = obs.box_in_image;
    let (w, h) = (x2 - x1, y2 - y1);
    let mut v = [0f32; FRAME_DIMS];
    for (k, [x, y, c]) in obs.keypoints_in_image.iter().copied().enumerate() {
        let i = keypoint_index(k);
        v[i] = (x - x1) / w;
        v[i + 1] = (y - y1) / h;
        v[i + 2] = c;
    }
    if let Some(e) = obs.emotion {
        v[POSE_DIMS..MULTIMODAL_DIMS].copy_from_slice(&e);
    }
    v
}

/// The whole frame vector of `obs` on a track whose previous observation was `previous`
/// (`None` at a track's start or after more than [`TRACK_MEMORY_S`]), in an image of `image_size` (width, height; `None`: unknown, the
/// geometry stays zero); `previous` is `(observation, seconds before)`. The trajectory values
/// stay zero: they need the track's last second, which [`TrackHistory::vector`] keeps.
pub fn frame_vector_in(obs: &Observation, previous: Option<(&Observation, f64)>, image_size: Option<[u32; 2]>) -> FrameVector {
    let mut v = frame_vector(obs);
    if let Some(size) = image_size {
        set_geometry(&mut v, obs, previous.map(|(p, ago)| (p.box_in_image, ago)), size);
    }
    v
}

/// A track's recent boxes and their times, from which its motion values come. Training data
/// and the live runtime both build every frame vector through one of these per track, so both
/// see the same motion for the same frames; every motion value is per second of the frames'
/// own times, so a camera at another rate gives the same values for the same movement.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TrackHistory {
    /// (time in seconds, box in image pixels) of the observations within the last
    /// [`TRAJECTORY_SPAN_S`], oldest first, at most [`TRAJECTORY_POINTS`] a second.
    past: std::collections::VecDeque<(f64, [f32; 4])>,
    /// The previous observation's time and box.
    last: Option<(f64, [f32; 4])>,
}

impl TrackHistory {
    /// The frame vector of `obs`, seen at `time_s` seconds (after every time this history was
    /// given), in an image of `image_size`; then `obs` joins the history. A time that does not
    /// move forward, or a gap of more than [`TRACK_MEMORY_S`], starts the motion afresh.
    pub fn vector(&mut self, time_s: f64, obs: &Observation, image_size: Option<[u32; 2]>) -> FrameVector {
        let mut v = frame_vector(obs);
        set_frame_values(&mut v, obs, image_size);
        self.motion(&mut v, time_s, obs.box_in_image, image_size);
        v
    }

    /// Writes the values of `v` that depend on the track's past (the geometry's two rates, the
    /// trajectory's motion values and the step time) for a box seen at `time_s`, then adds the
    /// box to the history. The values of the frame alone are left as they are, so a sequence
    /// resampled as a slower camera would deliver it gets its motion again from its own times.
    pub fn motion(&mut self, v: &mut FrameVector, time_s: f64, box_in_image: [f32; 4], image_size: Option<[u32; 2]>) {
        // Not later than the last (or not a number), or after a gap: afresh.
        let afresh = |last: f64| time_s.partial_cmp(&last) != Some(std::cmp::Ordering::Greater) || time_s - last > TRACK_MEMORY_S;
        if self.last.is_some_and(|(last, _)| afresh(last)) {
            self.past.clear();
            self.last = None;
        }
        let step_s = self.last.map_or(0.0, |(last, _)| time_s - last);
        v[TRAJECTORY.start + 5] = step_s as f32;
        if let Some(size) = image_size {
            set_geometry_rates(v, box_in_image, self.last.map(|(t, b)| (b, time_s - t)), size);
            // On the stack: this runs for every track on every frame.
            let mut past = [(0f32, [0f32; 4]); TRAJECTORY_POINTS];
            let n = self.past.len().min(past.len());
            for (slot, &(t, b)) in past.iter_mut().zip(self.past.iter().skip(self.past.len() - n)) {
                *slot = ((t - time_s) as f32, b);
            }
            set_trajectory(v, box_in_image, &past[..n]);
        }
        self.last = Some((time_s, box_in_image));
        if self.past.back().is_none_or(|&(t, _)| time_s - t >= TRAJECTORY_SPAN_S / TRAJECTORY_POINTS as f64 - 1e-9) {
            self.past.push_back((time_s, box_in_image));
        }
        // Kept: boxes at most the span before the next frame can be (1 ms of slack for times
        // that are multiples of a period).
        while self.past.front().is_some_and(|&(t, _)| time_s - t > TRAJECTORY_SPAN_S - 1e-3) {
            self.past.pop_front();
        }
        if self.past.len() > TRAJECTORY_POINTS {
            self.past.pop_front();
        }
    }
}

/// The values of one frame that need no past: box height, centre and head yaw in the geometry,
/// facing in the trajectory (0 where the image size is unknown; see [`set_geometry`]).
pub fn set_frame_values(v: &mut FrameVector, obs: &Observation, image_size: Option<[u32; 2]>) {
    if let Some(size) = image_size {
        set_geometry(v, obs, None, size);
        v[TRAJECTORY.start + 4] = facing(obs);
    }
}

/// Rates are clipped to this (a tracker switching people makes the box jump).
const RATE_CLIP: f32 = 2.0;
/// Keypoints below this confidence do not give a head yaw.
const YAW_MIN_CONFIDENCE: f32 = 0.3;

/// Writes the geometry values (indices 58..64), what box normalisation throws away and a camera
/// change should not break: box height over image height (distance); box centre x over image
/// width and centre y over image height, each minus 0.5 (where in view); the rates of the
/// height and of the centre x per second, clipped to [-2, 2] (approach and passing by; 0
/// without a previous observation), from `previous` = (box, seconds before); and head yaw, the
/// nose's x minus the eyes' midpoint, over the eye distance, clipped to [-2, 2] (0 unless nose
/// and both eyes have confidence >= 0.3).
pub fn set_geometry(v: &mut FrameVector, obs: &Observation, previous: Option<([f32; 4], f64)>, image_size: [u32; 2]) {
    let (h, cx, cy) = place_in_image(obs.box_in_image, image_size);
    let [nose, left_eye, right_eye] = [0, 1, 2].map(|k| obs.keypoints_in_image[k]);
    let eye_distance = (left_eye[0] - right_eye[0]).abs();
    let yaw = if [nose, left_eye, right_eye].iter().all(|k| k[2] >= YAW_MIN_CONFIDENCE) && eye_distance > 1e-3 {
        ((nose[0] - (left_eye[0] + right_eye[0]) / 2.0) / eye_distance).clamp(-2.0, 2.0)
    } else {
        0.0
    };
    v[GEOMETRY].copy_from_slice(&[h, cx, cy, 0.0, 0.0, yaw]);
    set_geometry_rates(v, obs.box_in_image, previous, image_size);
}

/// Box height over image height, centre x over width - 0.5, centre y over height - 0.5.
fn place_in_image(b: [f32; 4], image_size: [u32; 2]) -> (f32, f32, f32) {
    let (w_img, h_img) = (image_size[0].max(1) as f32, image_size[1].max(1) as f32);
    ((b[3] - b[1]) / h_img, (b[0] + b[2]) / 2.0 / w_img - 0.5, (b[1] + b[3]) / 2.0 / h_img - 0.5)
}

/// The geometry's two rates per second (see [`set_geometry`]).
fn set_geometry_rates(v: &mut FrameVector, now: [f32; 4], previous: Option<([f32; 4], f64)>, image_size: [u32; 2]) {
    let (h, cx, _) = place_in_image(now, image_size);
    let (dh, dcx) = previous.filter(|&(_, ago)| ago > 0.0).map_or((0.0, 0.0), |(p, ago)| {
        let (ph, pcx, _) = place_in_image(p, image_size);
        let rate = |now: f32, before: f32| ((now - before) / ago as f32).clamp(-RATE_CLIP, RATE_CLIP);
        (rate(h, ph), rate(cx, pcx))
    });
    v[GEOMETRY.start + 3] = dh;
    v[GEOMETRY.start + 4] = dcx;
}

/// Clip of the scale rate, in 1/s (the box doubling in half a second is already extreme).
const SCALE_RATE_CLIP: f32 = 2.0;
/// Clip of the scale's acceleration, in 1/s².
const SCALE_ACCEL_CLIP: f32 = 4.0;
/// Time to contact beyond which a person is "not coming": its clip, in seconds.
pub const TTC_MAX_S: f32 = 10.0;
/// Clip of the lateral speed, in box heights per second.
const LATERAL_CLIP: f32 = 3.0;
/// Shortest span of the past, in seconds, over which an acceleration is read.
const ACCEL_MIN_SPAN_S: f32 = 0.3;

/// Least-squares fit of `y` on the polynomial in `t` of `degree` (1 or 2): its coefficients,
/// constant first; `None` when the points cannot determine it.
fn poly_fit(points: &[(f32, f32)], degree: usize) -> Option<[f64; 3]> {
    // Normal equations in f64: at most 41 points over one second, well conditioned.
    let n = degree + 1;
    let mut a = [[0f64; 4]; 3];
    for &(t, y) in points {
        let (t, y) = (f64::from(t), f64::from(y));
        let powers = [1.0, t, t * t];
        for i in 0..n {
            for j in 0..n {
                a[i][j] += powers[i] * powers[j];
            }
            a[i][3] += powers[i] * y;
        }
    }
    // Gauss-Jordan with partial pivoting on the n x n system.
    for c in 0..n {
        let pivot = (c..n).max_by(|&i, &j| a[i][c].abs().total_cmp(&a[j][c].abs()))?;
        if a[pivot][c].abs() < 1e-9 {
            return None;
        }
        a.swap(c, pivot);
        let pivot_row = a[c];
        for (r, row) in a.iter_mut().enumerate().take(n) {
            if r != c {
                let f = row[c] / pivot_row[c];
                for (x, p) in row.iter_mut().zip(pivot_row).skip(c) {
                    *x -= f * p;
                }
            }
        }
    }
    let mut out = [0f64; 3];
    for (i, o) in out.iter_mut().enumerate().take(n) {
        *o = a[i][3] / a[i][i];
    }
    Some(out)
}

/// How squarely the head faces the camera, from the face keypoints: 1 when the nose is midway
/// between the ears (or, without both ears, the eyes), falling linearly to 0 when it is over
/// one of them or beyond; 0 when the nose or the pair is not seen (confidence < 0.3), as from
/// behind. `1 - |nose_x - mid_x| / (half the pair's distance)`, clipped to [0, 1].
pub fn facing(obs: &Observation) -> f32 {
    let k = &obs.keypoints_in_image;
    let seen = |i: usize| k[i][2] >= YAW_MIN_CONFIDENCE;
    if !seen(0) {
        return 0.0;
    }
    // COCO: 1, 2 eyes; 3, 4 ears.
    let pair = [(3, 4), (1, 2)].into_iter().find(|&(a, b)| seen(a) && seen(b));
    let Some((a, b)) = pair else { return 0.0 };
    let half = (k[a][0] - k[b][0]).abs() / 2.0;
    if half < 1e-3 {
        return 0.0;
    }
    (1.0 - (k[0][0] - (k[a][0] + k[b][0]) / 2.0).abs() / half).clamp(0.0, 1.0)
}

/// Writes the trajectory's motion values (the first four after the geometry) for a box `now`,
/// from `past`: the track's earlier boxes within its last second, each with its time in seconds
/// before now (negative), oldest first.
/// With h the box height and x the box centre's x, both in pixels, and fits over `past` and now:
/// 1. scale rate, d ln h / dt in 1/s: the slope of a least-squares line through ln h (> 0
///    approaching, < 0 leaving), clipped to [-2, 2];
/// 2. scale acceleration, d² ln h / dt² in 1/s²: twice the quadratic coefficient of a
///    least-squares parabola through ln h (< 0 slowing an approach), clipped to [-4, 4]; 0 over
///    less than 0.3 s or three boxes;
/// 3. time to contact over [`TTC_MAX_S`]: h / (dh/dt) = 1 / (scale rate) seconds while
///    approaching faster than 1 / 10 s, else 10 s; so 1 means "not coming";
/// 4. lateral speed, dx/dt over the current h, in box heights per second: the slope of a
///    least-squares line through x (passing by), clipped to [-3, 3].
///
/// The two after them: 5. facing, see [`facing`] (a value of the frame alone); 6. the step
/// time, seconds since the track's previous observation (0 at its start): what tells the model
/// a 5 fps camera from a 30 fps one.
///
/// Every value is a ratio of pixel lengths or a log of one, so an image of another size gives
/// the same; every rate is per second of the frames' times, so a camera at another rate gives
/// the same for the same movement. Without a past the motion values are 0 and time to contact
/// is 1.
pub fn set_trajectory(v: &mut FrameVector, now: [f32; 4], past: &[(f32, [f32; 4])]) {
    let height = |b: &[f32; 4]| (b[3] - b[1]).max(1e-3);
    let centre = |b: &[f32; 4]| (b[0] + b[2]) / 2.0;
    let past = &past[past.len().saturating_sub(TRAJECTORY_POINTS)..];
    let mut log_h = [(0f32, 0f32); TRAJECTORY_POINTS + 1];
    let mut xs = log_h;
    for (i, (t, b)) in past.iter().chain(std::iter::once(&(0.0, now))).enumerate() {
        log_h[i] = (*t, height(b).ln());
        xs[i] = (*t, centre(b));
    }
    let (log_h, xs) = (&log_h[..=past.len()], &xs[..=past.len()]);
    let rate = poly_fit(log_h, 1).map_or(0.0, |c| c[1] as f32).clamp(-SCALE_RATE_CLIP, SCALE_RATE_CLIP);
    let span = -past.first().map_or(0.0, |(t, _)| *t);
    let accel = if log_h.len() >= 3 && span >= ACCEL_MIN_SPAN_S {
        poly_fit(log_h, 2).map_or(0.0, |c| 2.0 * c[2] as f32).clamp(-SCALE_ACCEL_CLIP, SCALE_ACCEL_CLIP)
    } else {
        0.0
    };
    let ttc = if rate > 1.0 / TTC_MAX_S { (1.0 / rate).min(TTC_MAX_S) } else { TTC_MAX_S };
    let lateral = poly_fit(xs, 1).map_or(0.0, |c| c[1] as f32 / height(&now)).clamp(-LATERAL_CLIP, LATERAL_CLIP);
    v[TRAJECTORY.start..TRAJECTORY.start + 4].copy_from_slice(&[rate, accel, ttc / TTC_MAX_S, lateral]);
}

/// Why features could not be built.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum FeatureError {
    /// The standardiser was given no frames.
    #[error("cannot fit a standardiser on zero frames")]
    EmptyFit,
    /// A training observation has no label.
    #[error("session {session}, frame {frame}, track {track}: observation has no intent label")]
    Unlabelled {
        /// Session id.
        session: String,
        /// Frame index.
        frame: u32,
        /// Track id.
        track: u32,
    },
    /// A saved standardiser has the wrong size.
    #[error("standardiser holds {0} means and {1} deviations, expected {COORD_DIMS} each")]
    BadStandardiser(usize, usize),
    /// A saved standardiser's statistics cannot standardise (a deviation that is zero, negative
    /// or not a number maps every value to infinity or nothing).
    #[error("standardiser coordinate {0}: mean {1} and deviation {2} cannot standardise (a mean within 1e6 and a deviation in [1e-10, 1e6] can)")]
    BadStatistics(usize, String, String),
    /// A saved standardiser's mask threshold is not a confidence.
    #[error("standardiser masks below confidence {0}, which is not in [0, 1]")]
    BadMask(String),
}

/// Per-coordinate mean and standard deviation of the normalised keypoint coordinates, fitted on
/// training frames only; confidences and emotions are left as they are (paper, III.C).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Standardiser {
    /// Means of the 34 coordinates, in keypoint order (u1, v1, u2, v2, ...).
    pub mean: Vec<f32>,
    /// Population standard deviations (ddof 0, as scikit-learn's `StandardScaler`); a constant
    /// coordinate gets 1 so it maps to 0 rather than to infinity.
    pub sd: Vec<f32>,
    /// Frames it was fitted on.
    pub fitted_frames: usize,
    /// Beyond the paper: keypoints whose confidence is below this have their coordinates
    /// masked to the box centre (0.5, 0.5) before standardising — an undetected keypoint's
    /// (0, 0) pixel otherwise normalises to far outside the box — and the confidence stays as
    /// the indicator. `None`: coordinates as recorded (the paper).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mask_below: Option<f32>,
}

/// Masks the coordinates of keypoints whose confidence is below `below` to the box centre.
fn mask(v: &mut FrameVector, below: Option<f32>) {
    let Some(t) = below else { return };
    for k in 0..KEYPOINTS {
        let i = keypoint_index(k);
        if v[i + 2] < t {
            v[i] = 0.5;
            v[i + 1] = 0.5;
        }
    }
}

/// Position in a frame vector of standardised coordinate `j` (0..34).
const fn coord_index(j: usize) -> usize {
    3 * (j / 2) + j % 2
}

impl Standardiser {
    /// Fits on frame vectors (accumulated in f64, so the order of frames hardly matters).
    pub fn fit<'a>(frames: impl IntoIterator<Item = &'a FrameVector>) -> Result<Self, FeatureError> {
        Self::fit_masked(frames, None)
    }

    /// As [`fit`](Self::fit), on frames masked as [`Standardiser::mask_below`] says.
    pub fn fit_masked<'a>(frames: impl IntoIterator<Item = &'a FrameVector>, mask_below: Option<f32>) -> Result<Self, FeatureError> {
        let mut n = 0usize;
        let mut sum = [0f64; COORD_DIMS];
        let mut sum_sq = [0f64; COORD_DIMS];
        // Two passes would be more exact; shifting by the first frame keeps one pass stable.
        let mut shift: Option<[f64; COORD_DIMS]> = None;
        for f in frames {
            let mut masked = *f;
            mask(&mut masked, mask_below);
            let f = &masked;
            let s = shift.get_or_insert_with(|| std::array::from_fn(|j| f64::from(f[coord_index(j)])));
            for j in 0..COORD_DIMS {
                let d = f64::from(f[coord_index(j)]) - s[j];
                sum[j] += d;
                sum_sq[j] += d * d;
            }
            n += 1;
        }
        let shift = shift.ok_or(FeatureError::EmptyFit)?;
        let nf = n as f64;
        let mut mean = Vec::with_capacity(COORD_DIMS);
        let mut sd = Vec::with_capacity(COORD_DIMS);
        for j in 0..COORD_DIMS {
            let m = sum[j] / nf;
            let var = (sum_sq[j] / nf - m * m).max(0.0);
            mean.push((m + shift[j]) as f32);
            let s = var.sqrt();
            sd.push(if s > 1e-12 { s as f32 } else { 1.0 });
        }
        Ok(Self { mean, sd, fitted_frames: n, mask_below })
    }

    /// Checks a loaded standardiser's sizes.
    pub fn validate(&self) -> Result<(), FeatureError> {
        if self.mean.len() != COORD_DIMS || self.sd.len() != COORD_DIMS {
            return Err(FeatureError::BadStandardiser(self.mean.len(), self.sd.len()));
        }
        if let Some(t) = self.mask_below.filter(|t| !(0.0..=1.0).contains(t)) {
            return Err(FeatureError::BadMask(t.to_string()));
        }
        // Coordinates are normalised in the box (of order 1): a mean beyond 1e6 or a deviation
        // outside [1e-10, 1e6] is no fit of them, and would standardise real values to infinity.
        let plausible = |m: f32, sd: f32| m.is_finite() && m.abs() <= 1e6 && sd.is_finite() && (1e-10..=1e6).contains(&sd);
        if let Some((j, (&m, &sd))) = self.mean.iter().zip(&self.sd).enumerate().find(|(_, (m, sd))| !plausible(**m, **sd)) {
            return Err(FeatureError::BadStatistics(j, m.to_string(), sd.to_string()));
        }
        Ok(())
    }

    /// Standardises the coordinates of `v` in place (masked first, when on).
    pub fn apply(&self, v: &mut FrameVector) {
        mask(v, self.mask_below);
        for j in 0..COORD_DIMS {
            let i = coord_index(j);
            v[i] = (v[i] - self.mean[j]) / self.sd[j];
        }
    }

    /// Undoes [`apply`](Self::apply): back to coordinates normalised in the box.
    pub fn invert(&self, v: &mut FrameVector) {
        for j in 0..COORD_DIMS {
            let i = coord_index(j);
            v[i] = v[i] * self.sd[j] + self.mean[j];
        }
    }
}

/// One person's frame vectors and labels along a track.
#[derive(Debug, Clone, PartialEq)]
pub struct TrackSequence {
    /// Session id.
    pub session: String,
    /// Scene of the session, when known.
    pub scene: Option<String>,
    /// Track id within the session.
    pub track: u32,
    /// Frame index of each step.
    pub frames: Vec<u32>,
    /// Seconds since the session's start of each step (from the frames' times, else the
    /// session's rate, else [`beckon_core::time::RELEASE_RATE_HZ`]).
    pub times_s: Vec<f64>,
    /// The person's box in image pixels at each step (the motion values' source).
    pub boxes: Vec<[f32; 4]>,
    /// The session's image size (`None`: no geometry or motion values).
    pub image_size: Option<[u32; 2]>,
    /// Unstandardised frame vectors.
    pub features: Vec<FrameVector>,
    /// Intent label of each step.
    pub labels: Vec<bool>,
}

impl TrackSequence {
    /// The same track with each intent onset moved `lead_s` seconds earlier: a step is labelled
    /// intent when it is, or when a step of this track within the next `lead_s` seconds is (an
    /// interaction's end stays where it is). Training on these labels teaches a model to rise
    /// by the labelled onset rather than a window's worth of evidence after it.
    pub fn with_label_lead(&self, lead_s: f64) -> Self {
        let mut out = self.clone();
        if lead_s > 0.0 {
            // From the end: the next labelled step ahead of each step.
            let mut next_intent: Option<f64> = None;
            for i in (0..self.labels.len()).rev() {
                if self.labels[i] {
                    next_intent = Some(self.times_s[i]);
                }
                out.labels[i] = next_intent.is_some_and(|t| t - self.times_s[i] <= lead_s + 1e-9);
            }
        }
        out
    }

    /// A sequence of `features` at `frames` of the release's rate, with no boxes or image size
    /// (for data made by hand: the motion values are whatever `features` holds).
    pub fn of_frames(session: &str, track: u32, frames: Vec<u32>, features: Vec<FrameVector>, labels: Vec<bool>) -> Self {
        let times_s = frames.iter().map(|&f| beckon_core::time::seconds_at(f64::from(f), beckon_core::time::RELEASE_RATE_HZ)).collect();
        let boxes = vec![[0.0; 4]; frames.len()];
        Self { session: session.to_owned(), scene: None, track, frames, times_s, boxes, image_size: None, features, labels }
    }

    /// The steps `keep` (ascending indices) of this sequence.
    pub fn pick(&self, keep: &[usize]) -> Self {
        Self {
            frames: keep.iter().map(|&i| self.frames[i]).collect(),
            times_s: keep.iter().map(|&i| self.times_s[i]).collect(),
            boxes: keep.iter().map(|&i| self.boxes[i]).collect(),
            features: keep.iter().map(|&i| self.features[i]).collect(),
            labels: keep.iter().map(|&i| self.labels[i]).collect(),
            ..self.clone_meta()
        }
    }

    /// Steps `range` of this sequence.
    pub fn slice(&self, range: std::ops::Range<usize>) -> Self {
        Self {
            frames: self.frames[range.clone()].to_vec(),
            times_s: self.times_s[range.clone()].to_vec(),
            boxes: self.boxes[range.clone()].to_vec(),
            features: self.features[range.clone()].to_vec(),
            labels: self.labels[range].to_vec(),
            ..self.clone_meta()
        }
    }

    fn clone_meta(&self) -> Self {
        Self {
            session: self.session.clone(),
            scene: self.scene.clone(),
            track: self.track,
            frames: Vec::new(),
            times_s: Vec::new(),
            boxes: Vec::new(),
            image_size: self.image_size,
            features: Vec::new(),
            labels: Vec::new(),
        }
    }

    /// The track as the image mirrored left to right would show it (a training augmentation: a
    /// person walking in from the right is no different from one from the left). Each
    /// keypoint takes its mirror's slot ([`MIRRORED_KEYPOINT`]) with `u -> 1 - u`, the box and
    /// the box centre's place and motion are reflected, head yaw and lateral speed change sign;
    /// confidences, emotions, size, approach and facing stay. A keypoint the detector did not
    /// place (the release writes it at pixel (0, 0)) stays at pixel (0, 0), as a detector would
    /// report it in the mirrored image. Without an image size only the pose and the signed
    /// values are mirrored (there is no box to reflect).
    pub fn mirrored(&self) -> Self {
        let mut out = self.clone();
        for (i, v) in out.features.iter_mut().enumerate() {
            let placed = self.image_size.map(|size| (self.boxes[i], size));
            *v = mirror_frame(v, placed);
        }
        if let Some([width, _]) = self.image_size {
            let w = width as f32;
            out.boxes.iter_mut().for_each(|b| *b = [w - b[2], b[1], w - b[0], b[3]]);
        }
        out
    }

    /// The track as a camera at `fps` frames a second would deliver it, its first frame at
    /// `phase_s` (in [0, 1 / fps)) after the session's start: camera frame j shows the latest
    /// step at or before `phase_s + j / fps`; a step shown twice (a camera faster than the
    /// recording) is one step, a step no camera frame shows is gone. The motion values are
    /// measured again over the steps kept, from their own times, as the runtime would measure
    /// them from that camera; every value of a frame alone is kept.
    pub fn as_camera(&self, fps: f64, phase_s: f64) -> Self {
        self.remeasured(&camera_steps(&self.times_s, fps, phase_s))
    }

    /// The steps `keep` (ascending indices), their motion values measured again over the steps
    /// kept (see [`TrackSequence::as_camera`]).
    pub fn remeasured(&self, keep: &[usize]) -> Self {
        let mut out = self.pick(keep);
        let mut history = TrackHistory::default();
        for i in 0..out.features.len() {
            history.motion(&mut out.features[i], out.times_s[i], out.boxes[i], out.image_size);
        }
        out
    }
}

/// COCO's keypoints as a mirrored image shows them: keypoint `k` of the mirrored person is
/// keypoint `MIRRORED_KEYPOINT[k]` of the original (the nose stays, each left point and its
/// right swap).
pub const MIRRORED_KEYPOINT: [usize; KEYPOINTS] = [0, 2, 1, 4, 3, 6, 5, 8, 7, 10, 9, 12, 11, 14, 13, 16, 15];

/// One frame vector mirrored left to right (see [`TrackSequence::mirrored`]); `placed` is the
/// box in image pixels and the image size, when known.
fn mirror_frame(v: &FrameVector, placed: Option<([f32; 4], [u32; 2])>) -> FrameVector {
    let mut out = *v;
    for (k, &from) in MIRRORED_KEYPOINT.iter().enumerate() {
        let (i, j) = (keypoint_index(k), keypoint_index(from));
        let (u, vv, s) = (v[j], v[j + 1], v[j + 2]);
        out[i] = match placed {
            Some(([x1, y1, x2, y2], [width, _])) => {
                let (w, h) = (x2 - x1, y2 - y1);
                // Within half a pixel of the image's corner: not placed, it stays there.
                if ((x1 + u * w).abs() < 0.5 && (y1 + vv * h).abs() < 0.5) && w > 0.0 {
                    -(width as f32 - x2) / w
                } else {
                    1.0 - u
                }
            }
            None => 1.0 - u,
        };
        out[i + 1] = vv;
        out[i + 2] = s;
    }
    // Box centre x, its rate and the head's yaw; the lateral speed.
    for i in [GEOMETRY.start + 1, GEOMETRY.start + 4, GEOMETRY.start + 5, TRAJECTORY.start + 3] {
        out[i] = -v[i];
    }
    out
}

/// Which of the steps at `times_s` (ascending) a camera at `fps`, its frames at `phase_s +
/// j / fps`, shows: for each camera frame, the latest step at or before its time (1 µs of
/// slack), each step once.
pub fn camera_steps(times_s: &[f64], fps: f64, phase_s: f64) -> Vec<usize> {
    let mut keep: Vec<usize> = Vec::new();
    let (Some(&first), Some(&last)) = (times_s.first(), times_s.last()) else { return keep };
    if fps.partial_cmp(&0.0) != Some(std::cmp::Ordering::Greater) {
        return keep;
    }
    let period = 1.0 / fps;
    // The first camera frame at or after the track's first step.
    let mut j = ((first - phase_s) / period - 1e-6).ceil().max(0.0);
    let mut i = 0;
    loop {
        let t = phase_s + j * period;
        if t > last + period {
            break;
        }
        while i + 1 < times_s.len() && times_s[i + 1] <= t + 1e-6 {
            i += 1;
        }
        if times_s[i] <= t + 1e-6 && keep.last() != Some(&i) {
            keep.push(i);
        }
        j += 1.0;
    }
    keep
}

/// The labelled track sequences of `sessions`, in session then track order.
pub fn track_sequences(sessions: &[Session]) -> Result<Vec<TrackSequence>, FeatureError> {
    let mut out = Vec::new();
    for s in sessions {
        let fps = s.frame_rate().unwrap_or(beckon_core::time::RELEASE_RATE_HZ);
        let times: std::collections::HashMap<u32, f64> =
            s.frames.iter().map(|f| (f.frame, f.time_s.filter(|t| t.is_finite()).unwrap_or(f64::from(f.frame) / fps))).collect();
        for track in s.tracks() {
            let n = track.observations.len();
            let mut seq = TrackSequence {
                session: s.meta.id.clone(),
                scene: s.meta.scene.clone(),
                track: track.id,
                frames: Vec::with_capacity(n),
                times_s: Vec::with_capacity(n),
                boxes: Vec::with_capacity(n),
                image_size: s.meta.image_size,
                features: Vec::with_capacity(n),
                labels: Vec::with_capacity(n),
            };
            let mut history = TrackHistory::default();
            for (frame, obs) in track.observations {
                let label = obs.label.ok_or_else(|| FeatureError::Unlabelled { session: s.meta.id.clone(), frame, track: track.id })?;
                let time_s = times.get(&frame).copied().unwrap_or(f64::from(frame) / fps);
                seq.frames.push(frame);
                seq.times_s.push(time_s);
                seq.boxes.push(obs.box_in_image);
                seq.features.push(history.vector(time_s, obs, s.meta.image_size));
                seq.labels.push(label);
            }
            out.push(seq);
        }
    }
    Ok(out)
}

/// A window: `WINDOW_LEN` consecutive steps of one track sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WindowRef {
    /// Index of the sequence.
    pub sequence: usize,
    /// First step in the sequence.
    pub start: usize,
}

/// Windows of `WINDOW_LEN` steps over every sequence, starting every `stride` steps.
/// Sequences shorter than a window give none.
pub fn windows(sequences: &[TrackSequence], stride: usize) -> Vec<WindowRef> {
    let stride = stride.max(1);
    let mut out = Vec::new();
    for (i, s) in sequences.iter().enumerate() {
        let n = s.features.len();
        if n >= WINDOW_LEN {
            out.extend((0..=n - WINDOW_LEN).step_by(stride).map(|start| WindowRef { sequence: i, start }));
        }
    }
    out
}

/// The paper's window label: positive when at least 7 of its 15 frames are.
pub fn window_label(labels: &[bool]) -> bool {
    labels.iter().filter(|&&l| l).count() >= WINDOW_POSITIVE_MIN
}

/// Stride-1 windows over `sequences`, and how many of them the paper's rule calls positive.
pub fn window_counts(sequences: &[TrackSequence]) -> (usize, usize) {
    let w = windows(sequences, 1);
    let positive = w.iter().filter(|w| window_label(&sequences[w.sequence].labels[w.start..w.start + WINDOW_LEN])).count();
    (w.len(), positive)
}

/// Windows as one flat tensor buffer, ready for a model.
#[derive(Debug, Clone, PartialEq)]
pub struct WindowBatch {
    /// `[windows, WINDOW_LEN, dims]` values, row-major.
    pub inputs: Vec<f32>,
    /// `[windows, WINDOW_LEN]` per-frame labels (0 or 1).
    pub frame_labels: Vec<u8>,
    /// Values per frame.
    pub dims: usize,
}

impl WindowBatch {
    /// Number of windows.
    pub fn len(&self) -> usize {
        self.frame_labels.len() / WINDOW_LEN
    }

    /// True when there are no windows.
    pub fn is_empty(&self) -> bool {
        self.frame_labels.is_empty()
    }

    /// The paper's label of window `i`.
    pub fn window_label(&self, i: usize) -> bool {
        let l = &self.frame_labels[i * WINDOW_LEN..(i + 1) * WINDOW_LEN];
        l.iter().filter(|&&v| v == 1).count() >= WINDOW_POSITIVE_MIN
    }
}

/// Standardises and selects the features of `windows`.
pub fn batch(sequences: &[TrackSequence], windows: &[WindowRef], standardiser: &Standardiser, set: FeatureSet) -> WindowBatch {
    let dims = set.dims();
    let mut inputs = Vec::with_capacity(windows.len() * WINDOW_LEN * dims);
    let mut frame_labels = Vec::with_capacity(windows.len() * WINDOW_LEN);
    for w in windows {
        let s = &sequences[w.sequence];
        for t in w.start..w.start + WINDOW_LEN {
            let mut v = s.features[t];
            standardiser.apply(&mut v);
            set.select_into(&v, &mut inputs);
            frame_labels.push(u8::from(s.labels[t]));
        }
    }
    WindowBatch { inputs, frame_labels, dims }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn obs(box_in_image: [f32; 4], emotion: Option<[f32; 7]>) -> Observation {
        let mut kps = [[0f32; 3]; KEYPOINTS];
        for (k, kp) in kps.iter_mut().enumerate() {
            *kp = [box_in_image[0] + 10.0 * k as f32, box_in_image[1] + 20.0 * k as f32, 0.5 + 0.01 * k as f32];
        }
        Observation { track: Some(1), box_in_image, score: None, keypoints_in_image: kps, emotion, label: Some(false) }
    }

    #[test]
    fn a_label_lead_moves_each_onset_earlier_and_no_end() {
        // 28 fps: intent at steps 20-29 and 40-44; a 0.25 s lead labels the 7 steps before each.
        let labels: Vec<bool> = (0..60).map(|i| (20..30).contains(&i) || (40..45).contains(&i)).collect();
        let s = TrackSequence::of_frames("s", 1, (0..60).collect(), vec![[0.0; FRAME_DIMS]; 60], labels.clone());
        let led = s.with_label_lead(0.25);
        let intent: Vec<usize> = (0..60).filter(|&i| led.labels[i]).collect();
        let expected: Vec<usize> = (13..30).chain(33..45).collect();
        assert_eq!(intent, expected);
        assert_eq!(s.with_label_lead(0.0).labels, labels);
        assert_eq!((led.features.len(), led.frames), (60, s.frames.clone()));
    }

    #[test]
    fn eq_1_by_hand() {
        // Box (100, 50)-(300, 450): w 200, h 400. Keypoint 3 at (130, 110) -> (0.15, 0.15).
        let e = [0.1, 0.0, 0.0, 0.6, 0.0, 0.0, 0.3];
        let v = frame_vector(&obs([100.0, 50.0, 300.0, 450.0], Some(e)));
        assert_eq!(&v[9..12], &[0.15, 0.15, 0.53]);
        assert_eq!(&v[0..3], &[0.0, 0.0, 0.5]);
        assert_eq!(&v[POSE_DIMS..MULTIMODAL_DIMS], &e);
        // A keypoint at (0, 0), as undetected ones are stored, falls far outside the box.
        let mut o = obs([100.0, 50.0, 300.0, 450.0], None);
        o.keypoints_in_image[0] = [0.0, 0.0, 0.1];
        let v = frame_vector(&o);
        assert_eq!(&v[0..2], &[-0.5, -0.125]);
        assert_eq!(&v[POSE_DIMS..MULTIMODAL_DIMS], &[0.0; 7], "no face is all zeros");
        assert_eq!(&v[MULTIMODAL_DIMS..], &[0.0; GEOMETRY_DIMS + TRAJECTORY_DIMS], "no geometry without the image");
    }

    #[test]
    fn geometry_by_hand() {
        // 640 x 480 image; box (100, 50)-(300, 450): height 400 / 480, centre (200, 250).
        let mut now = obs([100.0, 50.0, 300.0, 450.0], None);
        // Nose at x 215, eyes at 200 and 220 (confidences 0.5..0.52): yaw (215 - 210) / 20.
        now.keypoints_in_image[0][0] = 215.0;
        now.keypoints_in_image[1][0] = 200.0;
        now.keypoints_in_image[2][0] = 220.0;
        // 0.2 s before, the box was 40 px shorter and 20 px further left.
        let before = obs([80.0, 90.0, 280.0, 450.0], None);
        let v = frame_vector_in(&now, Some((&before, 0.2)), Some([640, 480]));
        let want =
            [400.0 / 480.0, 200.0 / 640.0 - 0.5, 250.0 / 480.0 - 0.5, 10.0 * (40.0 / 480.0) / 2.0, 10.0 * (20.0 / 640.0) / 2.0, 0.25];
        for (got, want) in v[GEOMETRY].iter().zip(want) {
            assert!((got - want).abs() < 1e-6, "{got} vs {want}");
        }
        assert_eq!(v[..MULTIMODAL_DIMS], frame_vector(&now)[..MULTIMODAL_DIMS], "the paper's 58 unchanged");
        // No previous: no motion; a low-confidence eye: no yaw.
        now.keypoints_in_image[1][2] = 0.1;
        let v = frame_vector_in(&now, None, Some([640, 480]));
        assert_eq!((v[MULTIMODAL_DIMS + 3], v[MULTIMODAL_DIMS + 4], v[MULTIMODAL_DIMS + 5]), (0.0, 0.0, 0.0));
    }

    /// A person whose box is `h` px tall with its centre at x = `cx` (feet at y = 450); face
    /// keypoints: nose at `nose`, both ears at `cx` -/+ 10 px (confidence 0.9) when `ears`.
    /// The sequences of one session "s" of `frames` in an image of `size`.
    fn sequences_in(frames: Vec<beckon_core::Frame>, size: [u32; 2]) -> Vec<TrackSequence> {
        let meta =
            beckon_core::SessionMeta { id: "s".into(), scene: None, recorded: None, source: "t".into(), image_size: Some(size), fps: None };
        track_sequences(&[Session { meta, frames }]).unwrap()
    }

    fn walker(cx: f32, h: f32, nose: f32, ears: bool) -> Observation {
        let mut o = obs([cx - h / 4.0, 450.0 - h, cx + h / 4.0, 450.0], None);
        o.keypoints_in_image[0] = [nose, 450.0 - 0.9 * h, 0.9];
        o.keypoints_in_image[1][2] = 0.1; // eyes unseen: the ears decide
        o.keypoints_in_image[2][2] = 0.1;
        let ear = if ears { 0.9 } else { 0.1 };
        o.keypoints_in_image[3] = [cx - 10.0, 450.0 - 0.9 * h, ear];
        o.keypoints_in_image[4] = [cx + 10.0, 450.0 - 0.9 * h, ear];
        o
    }

    /// The first five trajectory values of a track seen at `fps`.
    fn trajectory_at(track: &[Observation], fps: f64) -> Vec<[f32; 5]> {
        let mut history = TrackHistory::default();
        track
            .iter()
            .enumerate()
            .map(|(f, o)| history.vector(f as f64 / fps, o, Some([640, 480]))[TRAJECTORY.start..TRAJECTORY.start + 5].try_into().unwrap())
            .collect()
    }

    fn trajectory_of(track: &[Observation]) -> Vec<[f32; 5]> {
        trajectory_at(track, 10.0)
    }

    fn near(got: &[f32], want: &[f32], tol: f32) -> bool {
        got.iter().zip(want).all(|(g, w)| (g - w).abs() < tol)
    }

    #[test]
    fn trajectory_of_a_person_walking_past() {
        // 200 px tall, 30 px a frame to the right at 10 fps: 300 px/s = 1.5 box heights/s; the
        // same size (not coming: time to contact 10 s -> 1); seen in profile (no ears pair:
        // facing 0).
        let track: Vec<Observation> = (0..15).map(|f| walker(100.0 + 30.0 * f as f32, 200.0, 100.0 + 30.0 * f as f32, false)).collect();
        let t = trajectory_of(&track);
        assert_eq!(t[0], [0.0, 0.0, 1.0, 0.0, 0.0], "no past: no motion");
        for (f, v) in t.iter().enumerate().skip(1) {
            assert!(near(v, &[0.0, 0.0, 1.0, 1.5, 0.0], 1e-4), "frame {f}: {v:?}");
        }
    }

    #[test]
    fn trajectory_of_a_person_walking_up_and_stopping() {
        // ln h grows at 0.5 /s for frames 0..=20 (h = 100 e^(0.05 f)), then the person stands
        // still, facing the camera (nose midway between the ears: facing 1).
        let h = |f: usize| 100.0 * (0.05 * f.min(20) as f32).exp();
        let track: Vec<Observation> = (0..40).map(|f| walker(320.0, h(f), 320.0, true)).collect();
        let t = trajectory_of(&track);
        // Approaching with a full second behind: rate 0.5 /s, no acceleration, contact in
        // 1 / 0.5 = 2 s (0.2 of the 10 s clip), no sideways motion.
        for (f, v) in t.iter().enumerate().filter(|(f, _)| (10..=20).contains(f)) {
            assert!(near(v, &[0.5, 0.0, 0.2, 0.0, 1.0], 2e-3), "frame {f}: {v:?}");
        }
        // Just stopped: still a positive slope over the last second, but slowing down.
        for (f, &[rate, accel, ttc, lateral, _]) in t.iter().enumerate().filter(|(f, _)| (23..=27).contains(f)) {
            assert!(rate > 0.0 && rate < 0.5 && accel < -0.5 && ttc > 0.2 && lateral.abs() < 1e-4, "frame {f}: {:?}", t[f]);
        }
        // Stopped for a second: nothing moves; not coming any closer.
        for (f, v) in t.iter().enumerate().skip(30) {
            assert!(near(v, &[0.0, 0.0, 1.0, 0.0, 1.0], 1e-4), "frame {f}: {v:?}");
        }
        // Turning the head to one ear: facing falls to 0; halfway, to 0.5.
        let mut o = walker(320.0, 100.0, 330.0, true);
        assert_eq!(facing(&o), 0.0);
        o.keypoints_in_image[0][0] = 325.0;
        assert!((facing(&o) - 0.5).abs() < 1e-6);
        o.keypoints_in_image[0][2] = 0.1;
        assert_eq!(facing(&o), 0.0, "no nose seen (from behind)");
    }

    #[test]
    fn a_gap_beyond_the_track_memory_restarts_the_motion() {
        let mut history = TrackHistory::default();
        let [a, b] = [walker(100.0, 200.0, 100.0, true), walker(200.0, 300.0, 200.0, true)];
        history.vector(0.0, &a, Some([640, 480]));
        let near_in_time = history.clone().vector(TRACK_MEMORY_S, &b, Some([640, 480]));
        assert!(near_in_time[TRAJECTORY][0] > 0.0 && near_in_time[GEOMETRY][3] > 0.0);
        assert_eq!(near_in_time[TRAJECTORY.start + 5], TRACK_MEMORY_S as f32, "the step time");
        let after_gap = history.clone().vector(TRACK_MEMORY_S + 0.01, &b, Some([640, 480]));
        let mut fresh = frame_vector_in(&b, None, Some([640, 480]));
        fresh[TRAJECTORY].copy_from_slice(&[0.0, 0.0, 1.0, 0.0, 1.0, 0.0]);
        assert_eq!(&after_gap[MULTIMODAL_DIMS..], &fresh[MULTIMODAL_DIMS..]);
        // A time that goes back is a restart too, never a negative step.
        let back = history.vector(-1.0, &b, Some([640, 480]));
        assert_eq!(&back[MULTIMODAL_DIMS..], &fresh[MULTIMODAL_DIMS..]);
    }

    #[test]
    fn motion_values_are_per_second_at_any_camera_rate() {
        // The same walk up (ln h growing 0.5 /s) and across (0.6 box heights/s at the start)
        // seen at 30, 15, 10 and 5 fps: after a second, the same values within fit noise.
        for fps in [30.0, 15.0, 10.0, 5.0] {
            let n = (3.0 * fps) as usize;
            let track: Vec<Observation> = (0..n)
                .map(|f| {
                    let t = f as f32 / fps as f32;
                    walker(100.0 + 60.0 * t, 100.0 * (0.5 * t).exp(), 100.0 + 60.0 * t, true)
                })
                .collect();
            let tr = trajectory_at(&track, fps);
            let last = tr[n - 1];
            assert!((last[0] - 0.5).abs() < 1e-3, "{fps} fps: scale rate {}", last[0]);
            // Lateral: 60 px/s over the current height (100 e^(0.5 t) px at t = (n-1)/fps).
            let h = 100.0 * (0.5 * (n - 1) as f32 / fps as f32).exp();
            assert!((last[3] - 60.0 / h).abs() < 0.02, "{fps} fps: lateral {} vs {}", last[3], 60.0 / h);
        }
    }

    #[test]
    fn a_camera_view_keeps_the_latest_step_and_measures_motion_again() {
        // Steps at 28 fps; a camera at 10 fps (phase 0) shows steps 0, 2 (0.0714 <= 0.1), 5, 8, ...
        let times: Vec<f64> = (0..29).map(|i| i as f64 / 28.0).collect();
        let keep = camera_steps(&times, 10.0, 0.0);
        assert_eq!(&keep[..4], &[0, 2, 5, 8]);
        assert_eq!(*keep.last().unwrap(), 28);
        // A faster camera shows every step once; a phase moves the grid.
        assert_eq!(camera_steps(&times, 30.0, 0.0), (0..29).collect::<Vec<_>>());
        assert_eq!(&camera_steps(&times, 5.0, 0.1)[..2], &[2, 8]);
        assert!(camera_steps(&[], 5.0, 0.0).is_empty() && camera_steps(&times, 0.0, 0.0).is_empty());
        // A walker at 28 fps seen at 5 fps: the motion values come from the 5 fps steps' times
        // (step time 0.2 s, the same scale rate), not copied from the 28 fps ones.
        let frames: Vec<beckon_core::Frame> = (0..84u32)
            .map(|f| {
                let t = f as f32 / 28.0;
                let mut o = walker(320.0, 100.0 * (0.5 * t).exp(), 320.0, true);
                o.track = Some(1);
                beckon_core::Frame { frame: f, time_s: None, persons: vec![o] }
            })
            .collect();
        let seq = &sequences_in(frames, [640, 480])[0];
        assert!((seq.times_s[28] - 1.0).abs() < 1e-12, "the release's rate: 28 fps");
        let slow = seq.as_camera(5.0, 0.0);
        // Camera frames at 0, 0.2, ..., 3.0 s: the last shows frame 83 (2.96 s).
        assert_eq!((slow.frames.len(), slow.frames[15]), (16, 83));
        assert!((slow.features[5][TRAJECTORY.start + 5] - 0.2).abs() < 0.02, "step time {}", slow.features[5][TRAJECTORY.start + 5]);
        assert!((seq.features[56][TRAJECTORY.start + 5] - 1.0 / 28.0).abs() < 1e-4);
        let at = |s: &TrackSequence, f: u32| s.features[s.frames.iter().position(|&x| x == f).unwrap()];
        let (fast, slow_v) = (at(seq, 56), at(&slow, 56));
        assert!((fast[TRAJECTORY.start] - 0.5).abs() < 1e-3 && (slow_v[TRAJECTORY.start] - 0.5).abs() < 1e-3);
        // The frame's own values are kept: pose, box place, yaw, facing.
        assert_eq!(fast[..GEOMETRY.start + 3], slow_v[..GEOMETRY.start + 3]);
        assert_eq!((fast[GEOMETRY.start + 5], fast[TRAJECTORY.start + 4]), (slow_v[GEOMETRY.start + 5], slow_v[TRAJECTORY.start + 4]));
    }

    #[test]
    fn a_mirrored_track_is_the_track_of_the_mirrored_image() {
        // A person walking right and toward the camera, head turned, some keypoints not placed
        // (pixel (0, 0), confidence 0.2); the same seen in the image mirrored left to right.
        let size = [640u32, 480];
        let person = |f: u32| {
            let t = f as f32 / 28.0;
            let (cx, h) = (200.0 + 60.0 * t, 150.0 * (0.3 * t).exp());
            let mut o = obs([cx - h / 4.0, 450.0 - h, cx + h / 4.0, 450.0], Some([0.1, 0.0, 0.0, 0.6, 0.0, 0.0, 0.3]));
            for (k, kp) in o.keypoints_in_image.iter_mut().enumerate() {
                let wobble = ((f as usize * 7 + k * 13) % 11) as f32;
                *kp = [cx - h / 4.0 + (k as f32 * 0.05 + 0.02) * h / 2.0 + wobble, 450.0 - h + k as f32 * h / 18.0, 0.4 + 0.03 * k as f32];
            }
            o.keypoints_in_image[1] = [cx - 8.0, 450.0 - 0.9 * h, 0.9]; // eyes seen, nose off-centre: a yaw
            o.keypoints_in_image[2] = [cx + 14.0, 450.0 - 0.9 * h, 0.8];
            if f.is_multiple_of(3) {
                o.keypoints_in_image[9] = [0.0, 0.0, 0.2];
            }
            o
        };
        let mirror = |mut o: Observation| {
            let [x1, y1, x2, y2] = o.box_in_image;
            o.box_in_image = [size[0] as f32 - x2, y1, size[0] as f32 - x1, y2];
            let k = o.keypoints_in_image;
            for (slot, &from) in o.keypoints_in_image.iter_mut().zip(&MIRRORED_KEYPOINT) {
                let [x, y, c] = k[from];
                *slot = if [x, y] == [0.0, 0.0] { [0.0, 0.0, c] } else { [size[0] as f32 - x, y, c] };
            }
            o
        };
        let session = |mirrored: bool| {
            let frames = (0..56u32)
                .map(|f| {
                    let o = person(f);
                    beckon_core::Frame { frame: f, time_s: None, persons: vec![if mirrored { mirror(o) } else { o }] }
                })
                .collect();
            sequences_in(frames, size).remove(0)
        };
        let (seq, seen_mirrored) = (session(false), session(true));
        let ours = seq.mirrored();
        let near = |a: &[[f32; 4]], b: &[[f32; 4]]| {
            a.len() == b.len() && a.iter().flatten().zip(b.iter().flatten()).all(|(x, y)| (x - y).abs() < 1e-3)
        };
        assert!(near(&ours.boxes, &seen_mirrored.boxes));
        for (f, (a, b)) in ours.features.iter().zip(&seen_mirrored.features).enumerate() {
            for (i, (x, y)) in a.iter().zip(b).enumerate() {
                assert!((x - y).abs() < 1e-3, "frame {f}, value {i}: mirrored {x}, from the mirrored image {y}");
            }
        }
        // The test moves every value that mirroring changes, and mirroring twice is the track.
        let last = seq.features[50];
        for i in [0, GEOMETRY.start + 1, GEOMETRY.start + 4, GEOMETRY.start + 5, TRAJECTORY.start + 3] {
            assert!((last[i] - ours.features[50][i]).abs() > 1e-3, "value {i} changed: {}", last[i]);
        }
        assert!(seq.features[3][3 * 9] < 0.0, "keypoint 9 not placed at frame 3");
        let twice = ours.mirrored();
        assert!(near(&twice.boxes, &seq.boxes));
        for (a, b) in twice.features.iter().zip(&seq.features) {
            assert!(a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-4));
        }
        // The camera copies measure the mirrored motion from the mirrored boxes.
        let slow = ours.as_camera(5.0, 0.0);
        assert!(slow.features[5][TRAJECTORY.start + 3] < -0.1, "walking left in the mirror: {}", slow.features[5][TRAJECTORY.start + 3]);
    }

    #[test]
    fn vectors_do_not_depend_on_the_image_size() {
        // One session and the same seen by a camera of 1.5x the resolution: every value equal.
        let session = |scale: f32| {
            let frames = (0..30u32)
                .map(|f| {
                    let mut o = walker(150.0 + 8.0 * f as f32, 120.0 + 4.0 * f as f32 + (f % 3) as f32, 152.0 + 8.0 * f as f32, f % 4 != 0);
                    o.box_in_image = o.box_in_image.map(|x| x * scale);
                    o.keypoints_in_image.iter_mut().for_each(|k| {
                        k[0] *= scale;
                        k[1] *= scale;
                    });
                    beckon_core::Frame { frame: f + f / 10, time_s: None, persons: vec![o] }
                })
                .collect();
            let size = [(640.0 * scale) as u32, (480.0 * scale) as u32];
            sequences_in(frames, size)
        };
        let (small, large) = (session(1.0), session(1.5));
        assert_eq!(small[0].features.len(), 30);
        for (f, (a, b)) in small[0].features.iter().zip(&large[0].features).enumerate() {
            for (i, (x, y)) in a.iter().zip(b).enumerate() {
                assert!((x - y).abs() < 1e-4, "frame {f}, value {i}: {x} at 640 x 480, {y} at 960 x 720");
            }
            assert!(a[TRAJECTORY].iter().any(|&x| x != 0.0 && x != 1.0) || f == 0, "frame {f}: the test moves");
        }
    }

    #[test]
    fn feature_sets_select_their_parts() {
        let v: FrameVector = std::array::from_fn(|i| i as f32);
        let mut out = Vec::new();
        FeatureSet::PoseTrajectory.select_into(&v, &mut out);
        let want: Vec<f32> = (0..POSE_DIMS).chain(GEOMETRY.start..TRAJECTORY.end).map(|i| i as f32).collect();
        assert_eq!(out, want);
        assert_eq!(FeatureSet::PoseGeometry.dims(), POSE_DIMS + GEOMETRY_DIMS);
        assert_eq!(FeatureSet::MultimodalTrajectory.dims(), FRAME_DIMS);
        assert_eq!(FeatureSet::PoseGeometry.end(), GEOMETRY.end);
        let readers: Vec<&str> = FeatureSet::ALL.iter().filter(|f| f.reads_emotion()).map(|f| f.name()).collect();
        assert_eq!(readers, ["emotion", "multimodal", "multimodal-geometry", "multimodal-trajectory"]);
    }

    #[test]
    fn standardiser_by_hand_and_it_inverts() {
        // Coordinate u of keypoint 0 over two frames: 0.2 and 0.6 -> mean 0.4, population sd 0.2.
        let mut a = [0f32; FRAME_DIMS];
        let mut b = [0f32; FRAME_DIMS];
        a[0] = 0.2;
        b[0] = 0.6;
        a[2] = 0.9; // a confidence: never touched
        a[POSE_DIMS] = 0.7; // an emotion: never touched
        let st = Standardiser::fit([&a, &b]).unwrap();
        assert!((st.mean[0] - 0.4).abs() < 1e-7 && (st.sd[0] - 0.2).abs() < 1e-7);
        assert_eq!(st.sd[1], 1.0, "a constant coordinate gets sd 1");
        let mut x = a;
        st.apply(&mut x);
        assert!((x[0] + 1.0).abs() < 1e-6);
        assert_eq!(x[2], 0.9);
        assert_eq!(x[POSE_DIMS], 0.7);
        st.invert(&mut x);
        assert!((x[0] - 0.2).abs() < 1e-6);
        assert_eq!(Standardiser::fit(std::iter::empty()), Err(FeatureError::EmptyFit));
        // Masked: keypoint 0 of `a` (confidence 0.9) stays, of `b` (confidence 0) moves to the
        // box centre before the statistics and before standardising.
        let m = Standardiser::fit_masked([&a, &b], Some(0.5)).unwrap();
        assert!((m.mean[0] - 0.35).abs() < 1e-6, "mean of 0.2 and the masked 0.5: {}", m.mean[0]);
        let mut y = b;
        m.apply(&mut y);
        assert!((y[0] - (0.5 - m.mean[0]) / m.sd[0]).abs() < 1e-6);
        assert_eq!(y[2], 0.0, "the confidence stays as the indicator");
    }

    #[test]
    fn coordinate_indices_skip_confidences() {
        let idx: Vec<usize> = (0..6).map(coord_index).collect();
        assert_eq!(idx, vec![0, 1, 3, 4, 6, 7]);
        assert_eq!(coord_index(COORD_DIMS - 1), POSE_DIMS - 2);
    }

    #[test]
    fn windows_strides_and_labels() {
        let seq = |n: usize, onset: usize| {
            TrackSequence::of_frames("s", 1, (0..n as u32).collect(), vec![[0.0; FRAME_DIMS]; n], (0..n).map(|t| t >= onset).collect())
        };
        let seqs = vec![seq(20, 10), seq(14, 0), seq(15, 0)];
        let w = windows(&seqs, 1);
        // 20 steps -> starts 0..=5 (6 windows); 14 -> none; 15 -> one.
        assert_eq!(w.len(), 7);
        assert_eq!(windows(&seqs, 5).iter().map(|w| (w.sequence, w.start)).collect::<Vec<_>>(), vec![(0, 0), (0, 5), (2, 0)]);
        // Onset at 10: window starting at s holds 15 - (10 - s) positives for s <= 10: >= 7 from s = 2.
        let labels: Vec<bool> = (0..6).map(|s| window_label(&seqs[0].labels[s..s + 15])).collect();
        assert_eq!(labels, vec![false, false, true, true, true, true]);
        let st = Standardiser::fit(&seqs[0].features).unwrap();
        let b = batch(&seqs, &w, &st, FeatureSet::Emotion);
        assert_eq!((b.len(), b.dims, b.inputs.len()), (7, 7, 7 * 15 * 7));
        assert_eq!((0..b.len()).map(|i| b.window_label(i)).collect::<Vec<_>>(), vec![false, false, true, true, true, true, true]);
    }
}
