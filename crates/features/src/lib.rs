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
/// Values per frame vector.
pub const FRAME_DIMS: usize = MULTIMODAL_DIMS + GEOMETRY_DIMS;
/// Frames a track may go unseen and still be the same stretch: the live runtime forgets it
/// after this, and motion features restart from zero.
pub const TRACK_MEMORY_FRAMES: u64 = 5;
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
}

impl FeatureSet {
    /// Values per frame this set selects.
    pub fn dims(self) -> usize {
        self.range().len()
    }

    /// Where the set lies in a [`FrameVector`].
    pub fn range(self) -> std::ops::Range<usize> {
        match self {
            FeatureSet::Pose => 0..POSE_DIMS,
            FeatureSet::Emotion => POSE_DIMS..MULTIMODAL_DIMS,
            FeatureSet::Multimodal => 0..MULTIMODAL_DIMS,
            FeatureSet::MultimodalGeometry => 0..FRAME_DIMS,
        }
    }

    /// Lower-case name, as flags and reports spell it.
    pub fn name(self) -> &'static str {
        match self {
            FeatureSet::Pose => "pose",
            FeatureSet::Emotion => "emotion",
            FeatureSet::Multimodal => "multimodal",
            FeatureSet::MultimodalGeometry => "multimodal-geometry",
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

/// The whole frame vector of `obs` on a track whose previous observation, `frames_ago` frames
/// before, was `previous` (`None` at a track's start or after more than
/// [`TRACK_MEMORY_FRAMES`]), in an image of `image_size` (width, height; `None`: unknown, the
/// geometry stays zero). Training data and the live runtime both build vectors here.
pub fn frame_vector_in(obs: &Observation, previous: Option<(&Observation, u32)>, image_size: Option<[u32; 2]>) -> FrameVector {
    let mut v = frame_vector(obs);
    if let Some(size) = image_size {
        set_geometry(&mut v, obs, previous, size);
    }
    v
}

/// Rates are clipped to this (a tracker switching people makes the box jump).
const RATE_CLIP: f32 = 2.0;
/// Keypoints below this confidence do not give a head yaw.
const YAW_MIN_CONFIDENCE: f32 = 0.3;

/// Writes the geometry values (indices 58..64), what box normalisation throws away and a camera
/// change should not break: box height over image height (distance); box centre x over image
/// width and centre y over image height, each minus 0.5 (where in view); the per-frame rates
/// of the height and of the centre x, times 10 and clipped to [-2, 2] (approach and passing
/// by; 0 without a previous observation); and head yaw, the nose's x minus the eyes' midpoint,
/// over the eye distance, clipped to [-2, 2] (0 unless nose and both eyes have confidence
/// >= 0.3).
pub fn set_geometry(v: &mut FrameVector, obs: &Observation, previous: Option<(&Observation, u32)>, image_size: [u32; 2]) {
    let (w_img, h_img) = (image_size[0].max(1) as f32, image_size[1].max(1) as f32);
    let place = |b: [f32; 4]| ((b[3] - b[1]) / h_img, (b[0] + b[2]) / 2.0 / w_img - 0.5, (b[1] + b[3]) / 2.0 / h_img - 0.5);
    let (h, cx, cy) = place(obs.box_in_image);
    let (dh, dcx) = previous.filter(|&(_, ago)| ago >= 1).map_or((0.0, 0.0), |(p, ago)| {
        let (ph, pcx, _) = place(p.box_in_image);
        let rate = |now: f32, before: f32| (10.0 * (now - before) / ago as f32).clamp(-RATE_CLIP, RATE_CLIP);
        (rate(h, ph), rate(cx, pcx))
    });
    let [nose, left_eye, right_eye] = [0, 1, 2].map(|k| obs.keypoints_in_image[k]);
    let eye_distance = (left_eye[0] - right_eye[0]).abs();
    let yaw = if [nose, left_eye, right_eye].iter().all(|k| k[2] >= YAW_MIN_CONFIDENCE) && eye_distance > 1e-3 {
        ((nose[0] - (left_eye[0] + right_eye[0]) / 2.0) / eye_distance).clamp(-2.0, 2.0)
    } else {
        0.0
    };
    v[MULTIMODAL_DIMS..].copy_from_slice(&[h, cx, cy, dh, dcx, yaw]);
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
    /// Unstandardised frame vectors.
    pub features: Vec<FrameVector>,
    /// Intent label of each step.
    pub labels: Vec<bool>,
}

/// The labelled track sequences of `sessions`, in session then track order.
pub fn track_sequences(sessions: &[Session]) -> Result<Vec<TrackSequence>, FeatureError> {
    let mut out = Vec::new();
    for s in sessions {
        for track in s.tracks() {
            let mut seq = TrackSequence {
                session: s.meta.id.clone(),
                scene: s.meta.scene.clone(),
                track: track.id,
                frames: Vec::with_capacity(track.observations.len()),
                features: Vec::with_capacity(track.observations.len()),
                labels: Vec::with_capacity(track.observations.len()),
            };
            let mut previous: Option<(u32, &Observation)> = None;
            for (frame, obs) in track.observations {
                let label = obs.label.ok_or_else(|| FeatureError::Unlabelled { session: s.meta.id.clone(), frame, track: track.id })?;
                let before = previous.map(|(f, p)| (p, frame.saturating_sub(f))).filter(|&(_, ago)| u64::from(ago) <= TRACK_MEMORY_FRAMES);
                seq.frames.push(frame);
                seq.features.push(frame_vector_in(obs, before, s.meta.image_size));
                seq.labels.push(label);
                previous = Some((frame, obs));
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
    let range = set.range();
    let dims = range.len();
    let mut inputs = Vec::with_capacity(windows.len() * WINDOW_LEN * dims);
    let mut frame_labels = Vec::with_capacity(windows.len() * WINDOW_LEN);
    for w in windows {
        let s = &sequences[w.sequence];
        for t in w.start..w.start + WINDOW_LEN {
            let mut v = s.features[t];
            standardiser.apply(&mut v);
            inputs.extend_from_slice(&v[range.clone()]);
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
        assert_eq!(&v[MULTIMODAL_DIMS..], &[0.0; GEOMETRY_DIMS], "no geometry without the image");
    }

    #[test]
    fn geometry_by_hand() {
        // 640 x 480 image; box (100, 50)-(300, 450): height 400 / 480, centre (200, 250).
        let mut now = obs([100.0, 50.0, 300.0, 450.0], None);
        // Nose at x 215, eyes at 200 and 220 (confidences 0.5..0.52): yaw (215 - 210) / 20.
        now.keypoints_in_image[0][0] = 215.0;
        now.keypoints_in_image[1][0] = 200.0;
        now.keypoints_in_image[2][0] = 220.0;
        // Two frames before, the box was 40 px shorter and 20 px further left.
        let before = obs([80.0, 90.0, 280.0, 450.0], None);
        let v = frame_vector_in(&now, Some((&before, 2)), Some([640, 480]));
        let want =
            [400.0 / 480.0, 200.0 / 640.0 - 0.5, 250.0 / 480.0 - 0.5, 10.0 * (40.0 / 480.0) / 2.0, 10.0 * (20.0 / 640.0) / 2.0, 0.25];
        for (got, want) in v[MULTIMODAL_DIMS..].iter().zip(want) {
            assert!((got - want).abs() < 1e-6, "{got} vs {want}");
        }
        assert_eq!(v[..MULTIMODAL_DIMS], frame_vector(&now)[..MULTIMODAL_DIMS], "the paper's 58 unchanged");
        // No previous: no motion; a low-confidence eye: no yaw.
        now.keypoints_in_image[1][2] = 0.1;
        let v = frame_vector_in(&now, None, Some([640, 480]));
        assert_eq!((v[MULTIMODAL_DIMS + 3], v[MULTIMODAL_DIMS + 4], v[MULTIMODAL_DIMS + 5]), (0.0, 0.0, 0.0));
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
        let seq = |n: usize, onset: usize| TrackSequence {
            session: "s".into(),
            scene: None,
            track: 1,
            frames: (0..n as u32).collect(),
            features: vec![[0.0; FRAME_DIMS]; n],
            labels: (0..n).map(|t| t >= onset).collect(),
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
