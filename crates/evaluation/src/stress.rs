//! Stress tests at evaluation time: the test side's frame vectors are changed the way another
//! perception stack would change them, and the same trained model is scored again. How much
//! AUROC a model loses under each says how much it leans on one emotion model's outputs or one
//! pose model's calibration — what a new camera and scene would break.
//!
//! Transforms act on unstandardised frame vectors (`[u, v, s] x 17`, then 7 emotions), before
//! the split's standardiser; a frame with no face (all-zero emotion) keeps no face.

use beckon_core::{EMOTIONS, KEYPOINTS};
use beckon_features::{FrameVector, TrackSequence, POSE_DIMS, WINDOW_LEN};
use beckon_models::{SplitMix64, Stepping};
use serde::{Deserialize, Serialize};

/// One way of changing the test side.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Stress {
    /// Every face's emotion replaced by the test split's mean emotion over frames with a face:
    /// the emotion carries no information about the frame.
    EmotionMarginal,
    /// Emotion classes rotated by one (angry <- disgust, ..., neutral <- angry): a model whose
    /// classes mean something else.
    EmotionPermuted,
    /// Emotion probabilities sharpened (p^2, renormalised): a more confident emotion model.
    EmotionSharpened,
    /// Emotion probabilities flattened (p^0.5, renormalised): a less confident one.
    EmotionFlattened,
    /// Keypoint u, v jittered by Gaussian noise of sd 0.025 of the box size.
    KeypointJitter,
    /// Keypoint confidences warped monotonically, s -> s^3: a pose model calibrated otherwise.
    ConfidenceWarp,
    /// Perception on every second frame only (`--perceive-every 2`): each frame between
    /// repeats the features of the track's last perceived frame.
    #[serde(rename = "perceive-every-2")]
    PerceiveEvery2,
    /// The same on every third frame (`--perceive-every 3`).
    #[serde(rename = "perceive-every-3")]
    PerceiveEvery3,
    /// The test side as a camera at `fps` frames a second would deliver it from the release's
    /// own rate ([`beckon_core::time::RELEASE_RATE_HZ`]): each camera frame shows the latest
    /// recorded frame at or before its time (a camera faster than the recording shows each
    /// once, a slower one skips some), the motion values measured again over the frames shown,
    /// and the model stepped on them as its runtime steps it ([`Feed`]).
    Camera {
        /// The camera's frame rate.
        fps: u16,
    },
}

/// How a model's runtime takes a camera's frames: what a stress that changes the frames'
/// times gives the model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Feed {
    /// Per perceived frame, or on a clock.
    pub stepping: Stepping,
    /// The clock's steps per second (with [`Stepping::Clock`]).
    pub rate_hz: f64,
    /// Which of a track's steps get a probability.
    pub first: beckon_models::FirstProbability,
}

impl Feed {
    /// How the runtime feeds the model of `header`.
    pub fn of(header: &beckon_models::CheckpointHeader) -> Self {
        Self { stepping: header.stepping(), rate_hz: header.rate_hz(), first: header.first_probability }
    }
}

/// The camera rates every rate-robustness report scores: 30, 15, 10 and 5 fps.
pub const CAMERA_RATES: [u16; 4] = [30, 15, 10, 5];

impl Stress {
    /// Every stress, in report order (the camera rates: 30, 15, 10 and 5 fps).
    pub const ALL: [Stress; 12] = [
        Stress::EmotionMarginal,
        Stress::EmotionPermuted,
        Stress::EmotionSharpened,
        Stress::EmotionFlattened,
        Stress::KeypointJitter,
        Stress::ConfidenceWarp,
        Stress::PerceiveEvery2,
        Stress::PerceiveEvery3,
        Stress::Camera { fps: 30 },
        Stress::Camera { fps: 15 },
        Stress::Camera { fps: 10 },
        Stress::Camera { fps: 5 },
    ];

    /// The kebab-case name reports and flags use (`camera-30fps`).
    pub fn name(self) -> String {
        let fixed = match self {
            Stress::EmotionMarginal => "emotion-marginal",
            Stress::EmotionPermuted => "emotion-permuted",
            Stress::EmotionSharpened => "emotion-sharpened",
            Stress::EmotionFlattened => "emotion-flattened",
            Stress::KeypointJitter => "keypoint-jitter",
            Stress::ConfidenceWarp => "confidence-warp",
            Stress::PerceiveEvery2 => "perceive-every-2",
            Stress::PerceiveEvery3 => "perceive-every-3",
            Stress::Camera { fps } => return format!("camera-{fps}fps"),
        };
        fixed.to_owned()
    }

    /// The stress a name gives ([`Stress::name`]'s inverse; any camera rate from 1 to 240 fps).
    pub fn parse(name: &str) -> Option<Stress> {
        if let Some(rest) = name.strip_prefix("camera-") {
            let fps: u16 = rest.strip_suffix("fps")?.parse().ok()?;
            return (1..=240).contains(&fps).then_some(Stress::Camera { fps });
        }
        Stress::ALL.into_iter().find(|s| s.name() == name)
    }
}

/// Sd of the keypoint jitter, in box widths / heights.
pub const JITTER_SD: f32 = 0.025;

fn emotion(v: &mut FrameVector) -> &mut [f32] {
    &mut v[POSE_DIMS..POSE_DIMS + EMOTIONS]
}

fn has_face(v: &FrameVector) -> bool {
    v[POSE_DIMS..POSE_DIMS + EMOTIONS].iter().any(|&p| p > 0.0)
}

fn power(e: &mut [f32], exponent: f32) {
    e.iter_mut().for_each(|p| *p = p.powf(exponent));
    let sum: f32 = e.iter().sum();
    if sum > 0.0 {
        e.iter_mut().for_each(|p| *p /= sum);
    }
}

/// `sequences` changed by `stress` (seeded where random).
pub fn apply(stress: Stress, sequences: &[TrackSequence], seed: u64, feed: Feed) -> Vec<TrackSequence> {
    let mut out = sequences.to_vec();
    let frames = out.iter_mut().flat_map(|s| s.features.iter_mut());
    match stress {
        Stress::EmotionMarginal => {
            let (mut mean, mut n) = ([0f64; EMOTIONS], 0usize);
            for v in sequences.iter().flat_map(|s| &s.features).filter(|v| has_face(v)) {
                for (m, p) in mean.iter_mut().zip(&v[POSE_DIMS..POSE_DIMS + EMOTIONS]) {
                    *m += f64::from(*p);
                }
                n += 1;
            }
            let mean = mean.map(|m| (m / n.max(1) as f64) as f32);
            for v in frames.filter(|v| has_face(v)) {
                emotion(v).copy_from_slice(&mean);
            }
        }
        Stress::EmotionPermuted => frames.for_each(|v| emotion(v).rotate_left(1)),
        Stress::EmotionSharpened => frames.for_each(|v| power(emotion(v), 2.0)),
        Stress::EmotionFlattened => frames.for_each(|v| power(emotion(v), 0.5)),
        Stress::KeypointJitter => {
            let mut rng = SplitMix64::new(seed ^ 0x0071_77E5);
            for v in frames {
                for k in 0..KEYPOINTS {
                    v[3 * k] += JITTER_SD * rng.normal() as f32;
                    v[3 * k + 1] += JITTER_SD * rng.normal() as f32;
                }
            }
        }
        Stress::ConfidenceWarp => frames.for_each(|v| (0..KEYPOINTS).for_each(|k| v[3 * k + 2] = v[3 * k + 2].powi(3))),
        Stress::PerceiveEvery2 | Stress::PerceiveEvery3 => {
            let every = if stress == Stress::PerceiveEvery2 { 2 } else { 3 };
            return match feed.stepping {
                // Held frames take no step: the model sees the perceived frames, their motion
                // measured between them.
                Stepping::PerFrame => sequences
                    .iter()
                    .map(|s| s.remeasured(&(0..s.frames.len()).filter(|&i| s.frames[i] % every == 0).collect::<Vec<_>>()))
                    .collect(),
                Stepping::Clock => hold_between_perceived(sequences, every),
            };
        }
        Stress::Camera { fps } => return as_camera_feeds(sequences, f64::from(fps), 0.0, feed),
    }
    out
}

/// Each track as a camera at `camera_fps` (its frames at `phase_s + j / fps`) delivers it
/// ([`TrackSequence::as_camera`]), then stepped as `feed` says: once per camera frame, or by the
/// runtime's own [`beckon_runtime::ModelClock`] at `feed.rate_hz` started at the session's
/// first camera frame, each frame taking the steps due by its time — those it repeats are the
/// track's previous frame vector held (as the runtime holds it), the last is the frame's own;
/// a frame between steps takes none. Steps keep the frame's time, label and frame index.
pub fn as_camera_feeds(sequences: &[TrackSequence], camera_fps: f64, phase_s: f64, feed: Feed) -> Vec<TrackSequence> {
    sequences
        .iter()
        .map(|s| {
            let seen = s.as_camera(camera_fps, phase_s);
            match feed.stepping {
                Stepping::PerFrame => seen,
                Stepping::Clock => through_clock(&seen, feed.rate_hz, phase_s),
            }
        })
        .collect()
}

/// The recorded `sequences` stepped as `feed` says, as the runtime steps a recording played at
/// its own rate: as they are, once per frame; or through a [`beckon_runtime::ModelClock`] at
/// `feed.rate_hz` started at each session's first frame (as `replay` and the offline trials
/// start it), a frame between ticks taking no step.
pub fn as_recorded_feeds(sequences: &[TrackSequence], feed: Feed) -> std::borrow::Cow<'_, [TrackSequence]> {
    match feed.stepping {
        Stepping::PerFrame => std::borrow::Cow::Borrowed(sequences),
        Stepping::Clock => {
            let mut starts: std::collections::HashMap<&str, f64> = std::collections::HashMap::new();
            for s in sequences {
                if let Some(&t) = s.times_s.first() {
                    let start = starts.entry(s.session.as_str()).or_insert(t);
                    *start = start.min(t);
                }
            }
            std::borrow::Cow::Owned(
                sequences.iter().map(|s| through_clock(s, feed.rate_hz, starts.get(s.session.as_str()).copied().unwrap_or(0.0))).collect(),
            )
        }
    }
}

/// `seen` (a camera's frames of one track) stepped by a model clock at `rate_hz` started at
/// `start_s` (see [`as_camera_feeds`]).
fn through_clock(seen: &TrackSequence, rate_hz: f64, start_s: f64) -> TrackSequence {
    let mut clock = beckon_runtime::ModelClock::starting_at(rate_hz, start_s);
    let mut steps: Vec<(usize, bool)> = Vec::new();
    for (i, &t) in seen.times_s.iter().enumerate() {
        let due = clock.advance(t);
        if due == 0 {
            continue;
        }
        if let Some(&(prev, _)) = steps.last() {
            let held = (due - 1).min(WINDOW_LEN as u64);
            steps.extend(std::iter::repeat_n((prev, true), held as usize));
        }
        steps.push((i, false));
    }
    let mut out = seen.pick(&[]);
    // A held step is the previous frame vector at this frame's time, label and index.
    let mut at = 0;
    for (k, &(i, held)) in steps.iter().enumerate() {
        if !held {
            at = i;
        } else {
            // The frame that takes it is the next real step's.
            at = steps[k..].iter().find(|(_, h)| !h).map_or(at, |&(j, _)| j);
        }
        out.frames.push(seen.frames[at]);
        out.times_s.push(seen.times_s[at]);
        out.boxes.push(seen.boxes[at]);
        out.features.push(seen.features[i]);
        out.labels.push(seen.labels[at]);
    }
    out
}

/// Each session's last frame with anyone seen.
fn session_ends(sequences: &[TrackSequence]) -> std::collections::HashMap<&str, u32> {
    let mut ends: std::collections::HashMap<&str, u32> = std::collections::HashMap::new();
    for s in sequences {
        let end = ends.entry(s.session.as_str()).or_default();
        *end = s.frames.last().map_or(*end, |&f| f.max(*end));
    }
    ends
}

/// The steps the live pipeline gives each track when only frames `f % every == 0` are
/// perceived (`--perceive-every`, [`beckon_runtime::IntentRuntime::repeat`]): a track seen at
/// a perceived frame has that frame's vector on it and on the `every - 1` frames after (up to
/// the last frame anyone is seen in its session), whether or not it was there; a step on a
/// frame between whose track was not seen at the perceived frame is gone. Labels stay each
/// frame's own, or the perceived frame's where the track was not there. Motion values (the
/// geometry set) are the recorded per-frame ones, where live they span the perceived frames.
fn hold_between_perceived(sequences: &[TrackSequence], every: u32) -> Vec<TrackSequence> {
    let ends = session_ends(sequences);
    sequences
        .iter()
        .map(|s| {
            let end = ends.get(s.session.as_str()).copied().unwrap_or(0);
            let mut out = s.pick(&[]);
            let period = s.times_s.windows(2).map(|w| w[1] - w[0]).find(|&d| d > 0.0).unwrap_or(1.0 / beckon_core::time::RELEASE_RATE_HZ)
                / f64::from(s.frames.windows(2).map(|w| w[1].saturating_sub(w[0])).find(|&d| d > 0).unwrap_or(1));
            for (i, &f) in s.frames.iter().enumerate().filter(|(_, &f)| f % every == 0) {
                for h in f..=f.saturating_add(every - 1).min(end.max(f)) {
                    let own = s.frames[i..].iter().take(every as usize).position(|&g| g == h);
                    out.frames.push(h);
                    out.times_s.push(s.times_s[i] + f64::from(h - f) * period);
                    out.boxes.push(s.boxes[i]);
                    out.features.push(s.features[i]);
                    out.labels.push(own.map_or(s.labels[i], |j| s.labels[i + j]));
                }
            }
            out
        })
        .collect()
}

/// A training-time remedy: training tracks changed the way another perception stack might
/// change them, so the model cannot lean on one stack's particulars. Each changed track draws
/// its own strength, held for the whole track (a stack's bias is steady, not frame noise).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Remedy {
    /// Another emotion model: probabilities tempered by T (log-uniform in [1/2, 2]), mixed
    /// toward uniform by a share in [0, 1/2), and each face dropped to "no face" with
    /// probability 0.1.
    EmotionModel,
    /// Another pose model's calibration: confidences s -> s^g, g log-uniform in [1/3, 3].
    ConfidenceWarp,
    /// Another pose model's precision: keypoint u, v plus Gaussian noise of sd drawn uniformly
    /// in [0, 0.03] of the box.
    KeypointJitter,
}

impl Remedy {
    /// Every remedy.
    pub const ALL: [Remedy; 3] = [Remedy::EmotionModel, Remedy::ConfidenceWarp, Remedy::KeypointJitter];
}

/// Share of training tracks a remedy changes (the rest stay as recorded).
pub const REMEDY_SHARE: f64 = 0.5;

/// `sequences` with `remedies` applied, each to a seeded random half of the tracks.
pub fn remedy(sequences: &[TrackSequence], remedies: &[Remedy], seed: u64) -> Vec<TrackSequence> {
    let mut rng = SplitMix64::new(seed ^ 0x4E3E_D1E5);
    let mut out = sequences.to_vec();
    let log_uniform = |rng: &mut SplitMix64, lo: f64, hi: f64| (lo.ln() + rng.open_unit() * (hi.ln() - lo.ln())).exp();
    for s in &mut out {
        for &r in remedies {
            if rng.open_unit() >= REMEDY_SHARE {
                continue;
            }
            match r {
                Remedy::EmotionModel => {
                    let (t, mix) = (log_uniform(&mut rng, 0.5, 2.0) as f32, (0.5 * rng.open_unit()) as f32);
                    for v in s.features.iter_mut().filter(|v| has_face(v)) {
                        if rng.open_unit() < 0.1 {
                            emotion(v).fill(0.0);
                            continue;
                        }
                        power(emotion(v), 1.0 / t);
                        emotion(v).iter_mut().for_each(|p| *p = (1.0 - mix) * *p + mix / EMOTIONS as f32);
                    }
                }
                Remedy::ConfidenceWarp => {
                    let g = log_uniform(&mut rng, 1.0 / 3.0, 3.0) as f32;
                    s.features.iter_mut().for_each(|v| (0..KEYPOINTS).for_each(|k| v[3 * k + 2] = v[3 * k + 2].powf(g)));
                }
                Remedy::KeypointJitter => {
                    let sd = 0.03 * rng.open_unit() as f32;
                    for v in &mut s.features {
                        for k in 0..KEYPOINTS {
                            v[3 * k] += sd * rng.normal() as f32;
                            v[3 * k + 1] += sd * rng.normal() as f32;
                        }
                    }
                }
            }
        }
    }
    out
}

/// `sequences` with a seeded `share` of them mirrored left to right
/// ([`TrackSequence::mirrored`]): a training augmentation, so that which side a person comes
/// from teaches the model nothing (beyond the paper).
pub fn mirror(sequences: &[TrackSequence], share: f64, seed: u64) -> Vec<TrackSequence> {
    let mut rng = SplitMix64::new(seed ^ 0x3112_0E0F);
    sequences.iter().map(|s| if rng.open_unit() < share { s.mirrored() } else { s.clone() }).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A crafted track: frame 0 has a face (happy 0.6, neutral 0.4), frame 1 has none, frame 2
    /// has a face (sad 1.0); keypoint k at u = k / 100, v = 0.5, confidence 0.5.
    fn crafted() -> Vec<TrackSequence> {
        let frame = |e: [f32; EMOTIONS]| {
            let mut v = [0f32; beckon_features::FRAME_DIMS];
            for k in 0..KEYPOINTS {
                v[3 * k] = k as f32 / 100.0;
                v[3 * k + 1] = 0.5;
                v[3 * k + 2] = 0.5;
            }
            v[POSE_DIMS..POSE_DIMS + EMOTIONS].copy_from_slice(&e);
            v
        };
        let features = vec![frame([0.0, 0.0, 0.0, 0.6, 0.0, 0.0, 0.4]), frame([0.0; EMOTIONS]), frame([0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0])];
        vec![TrackSequence::of_frames("s", 1, vec![0, 1, 2], features, vec![false, false, true])]
    }

    /// The runtime's feed before rate-robust models: a clock at 10 steps a second.
    const CLOCK_10: Feed = Feed { stepping: Stepping::Clock, rate_hz: 10.0, first: beckon_models::FirstProbability::FullWindow };
    /// Per perceived frame.
    const PER_FRAME: Feed = Feed { stepping: Stepping::PerFrame, rate_hz: 28.0, first: beckon_models::FirstProbability::FullWindow };

    fn apply(stress: Stress, sequences: &[TrackSequence], seed: u64) -> Vec<TrackSequence> {
        super::apply(stress, sequences, seed, CLOCK_10)
    }

    fn emo(s: &[TrackSequence], f: usize) -> Vec<f32> {
        s[0].features[f][POSE_DIMS..POSE_DIMS + EMOTIONS].to_vec()
    }

    #[test]
    fn emotion_stresses_by_hand_and_missing_faces_stay_missing() {
        let s = crafted();
        let m = apply(Stress::EmotionMarginal, &s, 1);
        assert_eq!(emo(&m, 0), vec![0.0, 0.0, 0.0, 0.3, 0.5, 0.0, 0.2], "mean of the two faces");
        assert_eq!(emo(&m, 2), emo(&m, 0));
        assert_eq!(emo(&m, 1), vec![0.0; EMOTIONS], "no face stays no face");
        let p = apply(Stress::EmotionPermuted, &s, 1);
        assert_eq!(emo(&p, 0), vec![0.0, 0.0, 0.6, 0.0, 0.0, 0.4, 0.0]);
        let sharp = apply(Stress::EmotionSharpened, &s, 1);
        let (h, n) = (0.36f32 / 0.52, 0.16f32 / 0.52);
        assert!((emo(&sharp, 0)[3] - h).abs() < 1e-6 && (emo(&sharp, 0)[6] - n).abs() < 1e-6);
        let flat = apply(Stress::EmotionFlattened, &s, 1);
        let (a, b) = (0.6f32.sqrt(), 0.4f32.sqrt());
        assert!((emo(&flat, 0)[3] - a / (a + b)).abs() < 1e-6);
        assert_eq!(emo(&flat, 1), vec![0.0; EMOTIONS]);
        // Pose untouched by emotion stresses.
        assert_eq!(m[0].features[0][..POSE_DIMS], s[0].features[0][..POSE_DIMS]);
    }

    #[test]
    fn pose_stresses_move_what_they_say_and_nothing_else() {
        let s = crafted();
        let w = apply(Stress::ConfidenceWarp, &s, 1);
        assert!(w[0].features.iter().all(|v| (0..KEYPOINTS).all(|k| v[3 * k + 2] == 0.125 && v[3 * k] == s[0].features[0][3 * k])));
        let j = apply(Stress::KeypointJitter, &s, 1);
        assert_eq!(j[0].features[0][2], 0.5, "confidences untouched");
        assert_eq!(emo(&j, 0), emo(&s, 0));
        let d: Vec<f32> = (0..3)
            .flat_map(|f| (0..KEYPOINTS).map(move |k| (f, k)))
            .map(|(f, k)| j[0].features[f][3 * k] - s[0].features[f][3 * k])
            .collect();
        let sd = (d.iter().map(|x| x * x).sum::<f32>() / d.len() as f32).sqrt();
        assert!(sd > 0.01 && sd < 0.04, "jitter sd {sd}");
        assert_eq!(apply(Stress::KeypointJitter, &s, 1)[0].features, j[0].features, "seeded");
    }

    #[test]
    fn perceiving_every_kth_frame_repeats_the_last_perceived_step() {
        let mut s = crafted();
        // Frames 0, 1, 2, then a gap: 5 (not perceived, 4 unseen), 6 (perceived), 7.
        s[0].frames = vec![0, 1, 2, 5, 6, 7];
        s[0].times_s = s[0].frames.iter().map(|&f| f64::from(f) / 28.0).collect();
        s[0].boxes = vec![[0.0; 4]; 6];
        let extra = s[0].features.clone();
        s[0].features.extend(extra);
        for (i, v) in s[0].features.iter_mut().enumerate() {
            v[0] = i as f32;
        }
        s[0].labels = vec![false, false, true, true, true, false];
        let firsts = |t: &[TrackSequence]| t[0].features.iter().map(|v| v[0]).collect::<Vec<_>>();
        let two = apply(Stress::PerceiveEvery2, &s, 1);
        // 3 is held from 2 though the track was not there; 5 is gone (4 did not see it).
        assert_eq!(two[0].frames, vec![0, 1, 2, 3, 6, 7]);
        assert_eq!(firsts(&two), vec![0.0, 0.0, 2.0, 2.0, 4.0, 4.0]);
        assert_eq!(two[0].features[1], s[0].features[0], "the whole vector is held");
        assert_eq!(two[0].labels, vec![false, false, true, true, true, false], "own labels; 3 takes 2's");
        let three = apply(Stress::PerceiveEvery3, &s, 1);
        // 6 is held on 7, not past the session's last frame (7).
        assert_eq!(three[0].frames, vec![0, 1, 2, 6, 7]);
        assert_eq!(firsts(&three), vec![0.0, 0.0, 0.0, 4.0, 4.0]);
        assert_eq!(three[0].labels, vec![false, false, true, true, false]);

        // Per-frame stepping: the frames perceived are the steps, their step times measured
        // again between them.
        let two = super::apply(Stress::PerceiveEvery2, &s, 1, PER_FRAME);
        assert_eq!((two[0].frames.clone(), firsts(&two)), (vec![0, 2, 6], vec![0.0, 2.0, 4.0]));
        assert!((two[0].features[2][beckon_features::TRAJECTORY.start + 5] - 4.0 / 28.0).abs() < 1e-6);

        // Camera rates from the release's 28 fps (frames 0, 1, 2, 5, 6, 7 at f / 28 s).
        let step_time = |t: &[TrackSequence], i: usize| t[0].features[i][beckon_features::TRAJECTORY.start + 5];
        // Per frame: a 30 fps camera shows every frame once; the step time is measured again.
        let c30 = super::apply(Stress::Camera { fps: 30 }, &s, 1, PER_FRAME);
        assert_eq!((c30[0].frames.clone(), firsts(&c30)), (s[0].frames.clone(), firsts(&s)));
        assert!((step_time(&c30, 3) - 3.0 / 28.0).abs() < 1e-6 && step_time(&c30, 0) == 0.0);
        // A 5 fps camera (0, 0.2, 0.4 s) shows frames 0, 5 (0.179 s) and 7 (0.25 s).
        let c5 = super::apply(Stress::Camera { fps: 5 }, &s, 1, PER_FRAME);
        assert_eq!(
            (c5[0].frames.clone(), firsts(&c5), c5[0].labels.clone()),
            (vec![0, 5, 7], vec![0.0, 3.0, 5.0], vec![false, true, false])
        );
        assert!((step_time(&c5, 1) - 5.0 / 28.0).abs() < 1e-6 && (step_time(&c5, 2) - 2.0 / 28.0).abs() < 1e-6);
        // On a 10 Hz clock: from the 30 fps camera, frames 0, 2 (0.071 s, within 0.3 of the
        // step at 0.1 s) and 5 take a step each, the others none ...
        let k30 = apply(Stress::Camera { fps: 30 }, &s, 1);
        assert_eq!((k30[0].frames.clone(), firsts(&k30)), (vec![0, 2, 5], vec![0.0, 2.0, 3.0]));
        // ... and from the 5 fps camera frame 5 takes two steps, the first holding frame 0.
        let k5 = apply(Stress::Camera { fps: 5 }, &s, 1);
        assert_eq!(
            (k5[0].frames.clone(), firsts(&k5), k5[0].labels.clone()),
            (vec![0, 5, 5], vec![0.0, 0.0, 3.0], vec![false, true, true])
        );
        // Names round-trip, any rate parses, nonsense does not.
        for stress in Stress::ALL.into_iter().chain([Stress::Camera { fps: 7 }]) {
            assert_eq!(Stress::parse(&stress.name()), Some(stress), "{}", stress.name());
        }
        assert_eq!(Stress::parse("camera-0fps"), None);
        assert_eq!(Stress::parse("camera-30"), None);
        assert_eq!(Stress::parse("camera-30fps-no-clock"), None);
    }

    #[test]
    fn remedies_change_about_half_the_tracks_and_keep_faces_valid() {
        let base = crafted();
        let many: Vec<TrackSequence> = (0..200).map(|i| TrackSequence { track: i, ..base[0].clone() }).collect();
        let r = remedy(&many, &[Remedy::EmotionModel], 9);
        let changed = r.iter().zip(&many).filter(|(a, b)| a.features != b.features).count();
        assert!((70..=130).contains(&changed), "{changed} of 200 changed");
        for s in &r {
            assert_eq!(s.labels, base[0].labels, "labels untouched");
            assert_eq!(s.features[1][POSE_DIMS..POSE_DIMS + EMOTIONS], [0.0; EMOTIONS], "no face stays no face");
            for v in &s.features {
                let sum: f32 = v[POSE_DIMS..POSE_DIMS + EMOTIONS].iter().sum();
                assert!(sum == 0.0 || (sum - 1.0).abs() < 1e-5, "emotion sums to {sum}");
                assert_eq!(v[..POSE_DIMS], base[0].features[0][..POSE_DIMS], "pose untouched");
            }
        }
        let w = remedy(&many, &[Remedy::ConfidenceWarp], 9);
        let monotone = w.iter().all(|s| s.features.iter().all(|v| (0..KEYPOINTS).all(|k| v[3 * k + 2] > 0.0 && v[3 * k + 2] < 1.0)));
        assert!(monotone, "a warp of 0.5 stays inside (0, 1)");
        assert_eq!(remedy(&many, &Remedy::ALL, 9), remedy(&many, &Remedy::ALL, 9), "seeded");
        assert_ne!(remedy(&many, &Remedy::ALL, 9), remedy(&many, &Remedy::ALL, 10));
    }

    #[test]
    fn mirroring_turns_the_share_asked_and_only_those() {
        let base = crafted();
        let many: Vec<TrackSequence> = (0..200).map(|i| TrackSequence { track: i, ..base[0].clone() }).collect();
        let m = mirror(&many, 0.5, 3);
        let turned: Vec<bool> = m.iter().zip(&many).map(|(a, b)| a.features != b.features).collect();
        let n = turned.iter().filter(|&&t| t).count();
        assert!((70..=130).contains(&n), "{n} of 200 mirrored");
        for (a, b) in m.iter().zip(&many).filter(|(a, b)| a.features != b.features) {
            assert_eq!(a.features, b.mirrored().features);
            assert_eq!(a.labels, b.labels);
        }
        assert!(mirror(&many, 0.0, 3) == many && mirror(&many, 1.0, 3).iter().zip(&many).all(|(a, b)| a.features == b.mirrored().features));
        assert_eq!(mirror(&many, 0.5, 3), m, "seeded");
    }
}
