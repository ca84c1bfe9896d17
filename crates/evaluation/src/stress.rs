//! Stress tests at evaluation time: the test side's frame vectors are changed the way another
//! perception stack would change them, and the same trained model is scored again. How much
//! AUROC a model loses under each says how much it leans on one emotion model's outputs or one
//! pose model's calibration — what a new camera and scene would break.
//!
//! Transforms act on unstandardised frame vectors (`[u, v, s] x 17`, then 7 emotions), before
//! the split's standardiser; a frame with no face (all-zero emotion) keeps no face.

use beckon_core::{EMOTIONS, KEYPOINTS};
use beckon_features::{FrameVector, TrackSequence, POSE_DIMS};
use beckon_models::SplitMix64;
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
    /// The test side as a camera at `fps` frames a second would deliver it (the release's
    /// steps at the model's rate, [`MODEL_RATE_HZ`]): each camera frame carries the latest step
    /// at or before its time (a faster camera repeats steps, a slower one skips them). With
    /// `clock` the model steps at its own rate on the latest camera frame, holding it when the
    /// camera is slower (the runtime's clock); without, it steps once per camera frame and its
    /// windows and rule count camera frames (the runtime before the clock).
    Camera {
        /// The camera's frame rate.
        fps: u16,
        /// Whether the model steps on its own clock.
        clock: bool,
    },
}

/// The rate the release's steps are taken at (assumed: it has no timestamps) and that its
/// models declare.
pub const MODEL_RATE_HZ: f64 = crate::offline_trials::ASSUMED_FPS;

impl Stress {
    /// Every stress, in report order (the camera rates: 30 and 5 fps, each with and without the
    /// clock).
    pub const ALL: [Stress; 12] = [
        Stress::EmotionMarginal,
        Stress::EmotionPermuted,
        Stress::EmotionSharpened,
        Stress::EmotionFlattened,
        Stress::KeypointJitter,
        Stress::ConfidenceWarp,
        Stress::PerceiveEvery2,
        Stress::PerceiveEvery3,
        Stress::Camera { fps: 30, clock: true },
        Stress::Camera { fps: 30, clock: false },
        Stress::Camera { fps: 5, clock: true },
        Stress::Camera { fps: 5, clock: false },
    ];

    /// The kebab-case name reports and flags use (`camera-30fps`, `camera-5fps-no-clock`).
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
            Stress::Camera { fps, clock } => return format!("camera-{fps}fps{}", if clock { "" } else { "-no-clock" }),
        };
        fixed.to_owned()
    }

    /// The stress a name gives ([`Stress::name`]'s inverse; any camera rate from 1 to 240 fps).
    pub fn parse(name: &str) -> Option<Stress> {
        if let Some(rest) = name.strip_prefix("camera-") {
            let (rate, clock) = match rest.strip_suffix("-no-clock") {
                Some(r) => (r, false),
                None => (rest, true),
            };
            let fps: u16 = rate.strip_suffix("fps")?.parse().ok()?;
            return (1..=240).contains(&fps).then_some(Stress::Camera { fps, clock });
        }
        Stress::ALL.into_iter().find(|s| s.name() == name)
    }

    /// Steps a second of the stressed sequences' frames: a camera's rate when the model steps
    /// on its frames, else the model's.
    pub fn frames_per_second(self) -> f64 {
        match self {
            Stress::Camera { fps, clock: false } => f64::from(fps),
            _ => MODEL_RATE_HZ,
        }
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
pub fn apply(stress: Stress, sequences: &[TrackSequence], seed: u64) -> Vec<TrackSequence> {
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
        Stress::PerceiveEvery2 => return hold_between_perceived(sequences, 2),
        Stress::PerceiveEvery3 => return hold_between_perceived(sequences, 3),
        Stress::Camera { fps, clock } => return at_camera_rate(sequences, f64::from(fps), clock),
    }
    out
}

/// The largest integer `n` with `n <= x`, forgiving a rounding error below it (so that 3 x 10 /
/// 30 is 1, not 0.999...).
fn floor_of(x: f64) -> i64 {
    (x + 1e-9).floor() as i64
}

/// Each track as a camera at `camera_fps` delivers it, stepped per camera frame or (`clock`) by
/// the runtime's own [`beckon_runtime::ModelClock`] at [`MODEL_RATE_HZ`]. Camera frame j (time
/// j / fps) shows release step floor(j x 10 / fps), where the track was seen at it. With the
/// clock, each camera frame takes the model steps due by its time, as live: at 30 or 15 fps
/// every step is taken once, by the first frame showing it (the model gets its own steps
/// back); at 5 fps frame j takes steps 2j - 1 and 2j, both on its observation (the step the
/// camera did not see filled from the frame that came after it, as the runtime fills it). A
/// filled step keeps its own label where the track was seen then (the truth at its time),
/// else the filling frame's.
fn at_camera_rate(sequences: &[TrackSequence], camera_fps: f64, clock: bool) -> Vec<TrackSequence> {
    let ends = session_ends(sequences);
    sequences
        .iter()
        .map(|s| {
            let at: std::collections::HashMap<u32, usize> = s.frames.iter().enumerate().map(|(i, &f)| (f, i)).collect();
            let last = s.frames.last().copied().unwrap_or(0);
            let step_of_camera = |j: i64| floor_of(j as f64 * MODEL_RATE_HZ / camera_fps);
            let mut out = TrackSequence { frames: Vec::new(), features: Vec::new(), labels: Vec::new(), ..s.clone() };
            if clock {
                // The session's camera frames up to its last step, through one clock from its
                // first frame: the steps each frame takes do not depend on who is in it.
                let end = i64::from(ends.get(s.session.as_str()).copied().unwrap_or(last).max(last));
                let mut model_clock = beckon_runtime::ModelClock::new(MODEL_RATE_HZ);
                let mut j = 0i64;
                while step_of_camera(j) <= end {
                    let taken = model_clock.advance(j as f64 / camera_fps);
                    let shown = u32::try_from(step_of_camera(j)).ok().and_then(|d| at.get(&d));
                    if let (Some(&i), true) = (shown, taken > 0) {
                        let newest = model_clock.step_index();
                        for k in newest + 1 - taken..=newest {
                            let Ok(k) = u32::try_from(k) else { continue };
                            out.frames.push(k);
                            out.features.push(s.features[i]);
                            out.labels.push(at.get(&k).map_or(s.labels[i], |&own| s.labels[own]));
                        }
                    }
                    j += 1;
                }
            } else {
                // Every camera frame whose step is one of the track's.
                let cameras = (f64::from(last + 1) * camera_fps / MODEL_RATE_HZ - 1e-9).ceil() as i64;
                for j in 0..cameras.max(0) {
                    let (Ok(frame), Ok(step)) = (u32::try_from(j), u32::try_from(step_of_camera(j))) else { continue };
                    if let Some(&i) = at.get(&step) {
                        out.frames.push(frame);
                        out.features.push(s.features[i]);
                        out.labels.push(s.labels[i]);
                    }
                }
            }
            out
        })
        .collect()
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
            let mut out = TrackSequence { frames: Vec::new(), features: Vec::new(), labels: Vec::new(), ..s.clone() };
            for (i, &f) in s.frames.iter().enumerate().filter(|(_, &f)| f % every == 0) {
                for h in f..=f.saturating_add(every - 1).min(end.max(f)) {
                    let own = s.frames[i..].iter().take(every as usize).position(|&g| g == h);
                    out.frames.push(h);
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
        vec![TrackSequence {
            session: "s".into(),
            scene: None,
            track: 1,
            frames: vec![0, 1, 2],
            features,
            labels: vec![false, false, true],
        }]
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

        // Camera rates. With the clock, 30 and 15 fps give the model its own steps back ...
        for fps in [30, 15] {
            let c = apply(Stress::Camera { fps, clock: true }, &s, 1);
            assert_eq!((&c[0].frames, &c[0].features, &c[0].labels), (&s[0].frames, &s[0].features, &s[0].labels), "{fps} fps");
        }
        // ... and at 5 fps camera frame j (step 2j) takes steps 2j - 1 and 2j: step 1 is filled
        // from step 2, steps 3-4 had no track (step 4 unseen), step 5 from step 6.
        let c5 = apply(Stress::Camera { fps: 5, clock: true }, &s, 1);
        assert_eq!((c5[0].frames.clone(), firsts(&c5)), (vec![0, 1, 2, 5, 6], vec![0.0, 2.0, 2.0, 4.0, 4.0]));
        assert_eq!(c5[0].labels, [false, false, true, true, true], "each step's own label");
        // Without it the model steps per camera frame: each step three times at 30 fps ...
        let n30 = apply(Stress::Camera { fps: 30, clock: false }, &s, 1);
        assert_eq!(n30[0].frames, [0, 1, 2, 3, 4, 5, 6, 7, 8, 15, 16, 17, 18, 19, 20, 21, 22, 23]);
        assert_eq!(firsts(&n30), [0, 0, 0, 1, 1, 1, 2, 2, 2, 3, 3, 3, 4, 4, 4, 5, 5, 5].map(|v| v as f32));
        // ... and every second one at 5 fps (camera frame j is step 2j; step 4 had no track).
        let n5 = apply(Stress::Camera { fps: 5, clock: false }, &s, 1);
        assert_eq!(
            (n5[0].frames.clone(), firsts(&n5), n5[0].labels.clone()),
            (vec![0, 1, 3], vec![0.0, 2.0, 4.0], vec![false, true, true])
        );
        // Names round-trip, any rate parses, nonsense does not.
        for stress in Stress::ALL.into_iter().chain([Stress::Camera { fps: 15, clock: false }]) {
            assert_eq!(Stress::parse(&stress.name()), Some(stress), "{}", stress.name());
        }
        assert_eq!(Stress::parse("camera-0fps"), None);
        assert_eq!(Stress::parse("camera-30"), None);
        assert_eq!(Stress::Camera { fps: 30, clock: false }.frames_per_second(), 30.0);
        assert_eq!(Stress::Camera { fps: 30, clock: true }.frames_per_second(), 10.0);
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
}
