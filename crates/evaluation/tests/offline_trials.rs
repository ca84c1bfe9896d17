//! Offline trials on a crafted dataset whose outcome is known: with tau 0 every track engages at
//! the 7th scored frame (its 21st observation), with tau 1 none does, whatever the model.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use beckon_core::{Frame, Observation, Session, SessionMeta};
use beckon_evaluation::offline_trials::{run_offline_trials, OfflineTrialsConfig};
use beckon_evaluation::{cross_subject_splits, ExperimentConfig};
use beckon_features::{track_sequences, FeatureSet, FRAME_DIMS};
use beckon_models::{Arch, TemporalConfig, TrainConfig};

fn person(track: u32, x: f32, label: bool) -> Observation {
    let keypoints = std::array::from_fn(|k| [x + 10.0 + k as f32, 50.0 + 8.0 * k as f32, 0.9]);
    Observation {
        track: Some(track),
        box_in_image: [x, 40.0, x + 60.0, 200.0],
        score: None,
        keypoints_in_image: keypoints,
        emotion: None,
        label: Some(label),
    }
}

/// Six 40-frame sessions, one person each; even sessions turn to intent at frame 20. Session 0
/// also has a second person (track 2) who never intends to interact.
fn sessions() -> Vec<Session> {
    (0..6)
        .map(|s| {
            let frames = (0..40u32)
                .map(|f| {
                    let mut persons = vec![person(1, 100.0, s % 2 == 0 && f >= 20)];
                    if s == 0 {
                        persons.push(person(2, 400.0, false));
                    }
                    Frame { frame: f, time_s: None, persons }
                })
                .collect();
            let meta = SessionMeta {
                id: format!("s{s}"),
                scene: None,
                recorded: None,
                source: "crafted".into(),
                image_size: Some([640, 480]),
                fps: None,
            };
            Session { meta, frames }
        })
        .collect()
}

fn config() -> ExperimentConfig {
    ExperimentConfig {
        arch: Arch::Gru,
        features: FeatureSet::Multimodal,
        model: TemporalConfig::new(Arch::Gru, FRAME_DIMS, 8),
        train: TrainConfig { epochs: 1, seed: 3, ..TrainConfig::default() },
        train_stride: 5,
        tau: 0.5,
        tune_threshold: false,
        validation_share: 0.0,
        augment: None,
        stress: Vec::new(),
        calibrate: false,
    }
}

#[test]
fn trial_accounting_at_the_extremes_of_tau() {
    let sessions = sessions();
    let seqs = track_sequences(&sessions).unwrap();
    let splits = cross_subject_splits(&seqs, 3, 1).unwrap();
    let trials = |tau| OfflineTrialsConfig { fps: 10.0, tau: Some(tau), engage_frames: 7, release_frames: 3 };

    let all = run_offline_trials(&sessions, &seqs, &splits, &config(), &trials(0.0), &mut |_| {}).unwrap();
    assert_eq!(all.session_trials.len(), 6, "every session is tested once");
    let c = all.sessions.confusion;
    assert_eq!((c.tp, c.fp, c.tn, c.fn_), (3, 3, 0, 0));
    assert_eq!((all.sessions.accuracy, all.sessions.recall), (0.5, 1.0));
    // Every track engages at its 21st observation: frame 20, exactly the labelled onset.
    assert!(all.session_trials.iter().all(|t| t.first_engage_frame == Some(20)));
    assert_eq!(all.sessions.lag.median_frames, Some(0.0));
    let t = all.tracks.confusion;
    assert_eq!((t.tp, t.fp, t.tn, t.fn_), (3, 4, 0, 0), "7 tracks: 3 with intent, 4 without");
    let s0 = all.session_trials.iter().find(|t| t.session == "s0").unwrap();
    assert_eq!((s0.engagements, s0.false_engagements), (2, 1));
    // 4 false engagements over 4 no-intent tracks x 40 frames at 10 fps = 16 s.
    assert!((all.no_intent_track_minutes - 160.0 / 10.0 / 60.0).abs() < 1e-12);
    assert!((all.false_engagements_per_min - 4.0 / (16.0 / 60.0)).abs() < 1e-9);

    let none = run_offline_trials(&sessions, &seqs, &splits, &config(), &trials(1.0), &mut |_| {}).unwrap();
    let c = none.sessions.confusion;
    assert_eq!((c.tp, c.fp, c.tn, c.fn_), (0, 0, 3, 3));
    assert_eq!(none.false_engagements_per_min, 0.0);
    assert_eq!(none.sessions.lag.n, 0);
}
