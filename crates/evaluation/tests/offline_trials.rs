//! Offline trials on a crafted dataset whose outcome is known: with tau 0 every track engages at
//! the 7th scored frame (its 21st observation), with tau 1 none does, whatever the model.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use beckon_core::{Frame, Observation, Session, SessionMeta};
use beckon_evaluation::offline_trials::{
    live_probabilities, replay_trials, rule_grid, run_offline_trials, score_trials, stream_session, tune_rule, OfflineTrialsConfig,
};
use beckon_evaluation::stress::{apply, Stress};
use beckon_evaluation::{cross_subject_splits, fit, ExperimentConfig};
use beckon_features::{track_sequences, FeatureSet, MULTIMODAL_DIMS};
use beckon_models::checkpoint::{Checkpoint, CheckpointHeader};
use beckon_models::{ApproachGate, EngagementConfig};
use beckon_models::{Arch, TemporalConfig, TrainConfig};
use beckon_runtime::{EventKind, IntentRuntime};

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
    let train = TrainConfig { epochs: 1, seed: 3, ..TrainConfig::default() };
    ExperimentConfig::new(TemporalConfig::new(Arch::Gru, MULTIMODAL_DIMS, 8), FeatureSet::Multimodal, train, 5)
}

#[test]
fn trial_accounting_at_the_extremes_of_tau() {
    let sessions = sessions();
    let seqs = track_sequences(&sessions).unwrap();
    let splits = cross_subject_splits(&seqs, 3, 1).unwrap();
    let trials = |tau| OfflineTrialsConfig { fps: 10.0, tau: Some(tau), engage_frames: Some(7), release_frames: Some(3) };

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

/// The shared release, where it is beside the checkout (CI has it).
fn release() -> Option<Vec<Session>> {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/mint-rvae/Env1_2");
    if !dir.is_dir() {
        assert!(std::env::var_os("CI").is_none(), "CI must have ../shared/data/mint-rvae/Env1_2 beside the checkout");
        eprintln!("skipping: {} not found", dir.display());
        return None;
    }
    Some(beckon_dataset::DatasetSource::open(&dir).unwrap().load_all(|_| {}).unwrap())
}

/// The release's first 40 sessions trained on for `epochs`, the rest to test.
struct ReleaseSplit {
    sessions: Vec<Session>,
    test_ids: Vec<String>,
    test: Vec<beckon_features::TrackSequence>,
    cfg: ExperimentConfig,
    fitted: beckon_evaluation::Fitted,
    checkpoint: Checkpoint,
}

fn release_split(epochs: usize) -> Option<ReleaseSplit> {
    let sessions = release()?;
    let seqs = track_sequences(&sessions).unwrap();
    let ids: Vec<String> = sessions.iter().map(|s| s.meta.id.clone()).collect();
    let (train_ids, test_ids) = (&ids[..40], ids[40..].to_vec());
    let train: Vec<_> = seqs.iter().filter(|s| train_ids.contains(&s.session)).cloned().collect();
    let test: Vec<_> = seqs.iter().filter(|s| test_ids.contains(&s.session)).cloned().collect();
    let cfg = ExperimentConfig { train: TrainConfig { epochs, seed: 5, ..TrainConfig::default() }, ..config() };
    let fitted = fit(&train, &cfg, &mut |_| {}).unwrap();
    let header = CheckpointHeader::new(cfg.model.clone(), cfg.features, fitted.standardiser.clone(), 0.5, serde_json::Value::Null);
    let checkpoint = Checkpoint { header, model: fitted.model.clone() };
    Some(ReleaseSplit { sessions, test_ids, test, cfg, fitted, checkpoint })
}

/// The paper's rule at `tau`, engaging only while a track moves sideways at most 0.2 box heights
/// a second and does not shrink faster than 5 % a second.
fn gated(tau: f32) -> EngagementConfig {
    EngagementConfig { gate: Some(ApproachGate { max_lateral_speed: 0.2, min_scale_rate: -0.05 }), ..EngagementConfig::paper(tau) }
}

#[test]
fn replayed_trials_equal_streamed_trials() {
    // Real sessions (tracks with gaps the runtime forgets over, a second person), a real model:
    // what every protocol report computes from batch scores must be what `run` would do.
    let Some(ReleaseSplit { sessions, test_ids, test, cfg, fitted, checkpoint }) = release_split(3) else { return };
    let gaps = test.iter().filter(|s| beckon_runtime::live_stretches(&s.frames, beckon_runtime::FORGET_AFTER_FRAMES).len() > 1).count();
    assert!(gaps > 0, "the test side has tracks the runtime restarts");
    let probs = live_probabilities(&fitted.model, &test, &fitted.standardiser, cfg.features, None);
    let mut engaged_somewhere = 0;
    for rule in [
        EngagementConfig::paper(0.3),
        EngagementConfig::paper(0.5),
        EngagementConfig { tau: 0.6, engage_frames: 5, release_frames: 1, gate: None },
        gated(0.3),
    ] {
        let mut engages = vec![Vec::new(); test.len()];
        for session in sessions.iter().filter(|s| test_ids.contains(&s.meta.id)) {
            for e in stream_session(&checkpoint, rule, session, 10.0).iter().filter(|e| e.event == EventKind::Engage) {
                let k = test.iter().position(|s| s.session == session.meta.id && s.track == e.track).unwrap();
                engages[k].push(e.frame as u32);
            }
        }
        let streamed = score_trials(&test, &engages, 0);
        let replayed = replay_trials(&test, &probs, &rule, 0);
        assert_eq!(replayed, streamed, "rule {rule:?}");
        engaged_somewhere += streamed.0.iter().filter(|t| t.detected).count();
    }
    assert!(engaged_somewhere > 0, "the comparison saw engagements");
    // The gate changed what these real tracks did: it is read, live and replayed alike.
    assert_ne!(replay_trials(&test, &probs, &gated(0.3), 0).1, replay_trials(&test, &probs, &EngagementConfig::paper(0.3), 0).1);
}

#[test]
fn perceiving_every_other_frame_live_is_the_perceive_every_2_stress() {
    // What `eval --stress perceive-every-2` scores must be what `run --perceive-every 2` gives:
    // the runtime perceives the even frames and repeats their people on the odd ones.
    let Some(ReleaseSplit { sessions, test_ids, test, cfg, fitted, checkpoint }) = release_split(2) else { return };
    let held = apply(Stress::PerceiveEvery2, &test, 0);
    let probs = live_probabilities(&fitted.model, &held, &fitted.standardiser, cfg.features, None);

    let mut live = std::collections::HashMap::new();
    for session in sessions.iter().filter(|s| test_ids.contains(&s.meta.id)) {
        let mut runtime = IntentRuntime::new(&checkpoint, EngagementConfig::paper(0.5));
        let mut last = Vec::new();
        for frame in &session.frames {
            let (f, t) = (u64::from(frame.frame), f64::from(frame.frame) / 10.0);
            let (_, states) = if f % 2 == 0 {
                last.clone_from(&frame.persons);
                runtime.step(f, t, &frame.persons, session.meta.image_size)
            } else {
                runtime.repeat(f, t, &last)
            };
            for s in states {
                live.insert((session.meta.id.clone(), s.track, frame.frame), s.probability);
            }
        }
    }
    let (mut scored, mut moved) = (0, 0);
    for ((h, p), t) in held.iter().zip(&probs).zip(&test) {
        moved += usize::from(h.features != t.features);
        for (f, p) in h.frames.iter().zip(p) {
            let l = live.get(&(h.session.clone(), h.track, *f)).copied();
            let Some(l) = l else { panic!("session {}, track {}, frame {f}: not live", h.session, h.track) };
            assert_eq!(l.is_some(), p.is_some(), "session {}, track {}, frame {f}", h.session, h.track);
            if let (Some(l), Some(p)) = (l, p) {
                assert!((l - p).abs() < 1e-5, "session {}, track {}, frame {f}: live {l} vs stressed {p}", h.session, h.track);
                scored += 1;
            }
        }
    }
    let steps: usize = held.iter().map(|h| h.frames.len()).sum();
    assert!(scored > 1000 && moved > 10, "{scored} scored, {moved} tracks changed");
    assert!(live.len() >= steps && live.len() <= steps + 2 * test.len(), "live {} vs stressed {steps} steps", live.len());
}

#[test]
fn the_rule_is_tuned_by_the_declared_ranking() {
    // One no-intent track whose probability sits at 0.55 and one intent track at 0.8 from its
    // onset: any tau in [0.55, 0.8) separates them; ties go to the candidate nearest the paper's
    // rule at the preferred tau (0.5 -> 0.55 is nearest).
    let sessions = sessions();
    let seqs: Vec<_> = track_sequences(&sessions).unwrap().into_iter().filter(|s| s.session == "s0" || s.session == "s2").collect();
    let probs: Vec<Vec<Option<f32>>> = seqs
        .iter()
        .map(|s| {
            s.labels
                .iter()
                .enumerate()
                .map(|(i, &l)| {
                    (i >= 14).then_some(if s.track == 2 {
                        0.55
                    } else if l {
                        0.8
                    } else {
                        0.1
                    })
                })
                .collect()
        })
        .collect();
    let rule = tune_rule(&seqs, &probs, EngagementConfig::paper(0.5), 10.0, false);
    assert_eq!((rule.engage_frames, rule.release_frames), (7, 3));
    assert!((rule.tau - 0.55).abs() < 1e-6, "{rule:?}");
    let (s, t) = replay_trials(&seqs, &probs, &rule, 0);
    assert!(s.iter().all(|t| t.detected == t.interaction) && t.iter().all(|t| t.engaged == t.intent));
    // At the paper's 0.5 the passer-by engages: tuning changed the outcome.
    let (_, t) = replay_trials(&seqs, &probs, &EngagementConfig::paper(0.5), 0);
    assert!(t.iter().any(|t| t.engaged && !t.intent));
    assert!(rule_grid(false).iter().all(|r| r.problem().is_none()));
}

#[test]
fn a_tuned_gate_stops_a_passer_by_that_no_threshold_can() {
    // Session 0's second person walks across the image (8 px a frame, box 160 px tall: 0.5 box
    // heights a second at 10 fps) and scores as high as the intent track: every count rule
    // engages both or neither; a gate on the sideways speed separates them.
    let mut sessions = sessions();
    for f in &mut sessions[0].frames {
        let x = 400.0 - 8.0 * f.frame as f32;
        f.persons[1] = person(2, x, false);
    }
    let seqs: Vec<_> = track_sequences(&sessions).unwrap().into_iter().filter(|s| s.session == "s0" || s.session == "s2").collect();
    let probs: Vec<Vec<Option<f32>>> = seqs
        .iter()
        .map(|s| s.labels.iter().enumerate().map(|(i, &l)| (i >= 14).then_some(if s.track == 2 || l { 0.8 } else { 0.1 })).collect())
        .collect();
    let all_right = |rule: &EngagementConfig| {
        let (s, t) = replay_trials(&seqs, &probs, rule, 0);
        s.iter().all(|t| t.detected == t.interaction) && t.iter().all(|t| t.engaged == t.intent)
    };
    let ungated = tune_rule(&seqs, &probs, EngagementConfig::paper(0.5), 10.0, false);
    assert!(ungated.gate.is_none() && !all_right(&ungated), "{ungated:?}");
    let gated = tune_rule(&seqs, &probs, EngagementConfig::paper(0.5), 10.0, true);
    let gate = gated.gate.expect("a gate");
    assert!(all_right(&gated), "{gated:?}");
    // The gate that won reads the lateral speed (the scale rate alone cannot tell them apart).
    assert!(gate.max_lateral_speed < 0.5, "{gate:?}");
    assert!(rule_grid(true).iter().all(|r| r.problem().is_none()));
    assert!(rule_grid(true).len() > rule_grid(false).len());
}

/// Streams `session` through a fresh runtime as a camera at `fps` would deliver it: each release
/// frame (10 a second) lasts `fps / 10` camera frames (30: three; 5: every other release frame
/// is not delivered at all). Returns each engage's (track, time).
fn engage_times_at(checkpoint: &Checkpoint, rule: EngagementConfig, session: &Session, fps: u32) -> Vec<(u32, f64)> {
    let mut runtime = IntentRuntime::new(checkpoint, rule);
    let mut out = Vec::new();
    let mut camera_frame = 0u64;
    let mut push = |runtime: &mut IntentRuntime, frame: &Frame, camera_frame: u64| {
        let t = camera_frame as f64 / f64::from(fps);
        let (events, _) = runtime.step(camera_frame, t, &frame.persons, session.meta.image_size);
        out.extend(events.iter().filter(|e| e.event == EventKind::Engage).map(|e| (e.track, e.time_s)));
    };
    for frame in &session.frames {
        match fps {
            30 => {
                for _ in 0..3 {
                    push(&mut runtime, frame, camera_frame);
                    camera_frame += 1;
                }
            }
            5 if frame.frame % 2 == 1 => {}
            _ => {
                push(&mut runtime, frame, camera_frame);
                camera_frame += 1;
            }
        }
    }
    out
}

#[test]
fn a_session_engages_at_the_same_time_at_5_10_and_30_fps() {
    // The model steps on its own clock (10 a second here), not once per camera frame: the same
    // people doing the same things engage at the same time whatever the camera's rate.
    let Some(ReleaseSplit { sessions, test_ids, checkpoint, .. }) = release_split(3) else { return };
    assert_eq!(checkpoint.header.rate_hz(), 10.0);
    let rule = EngagementConfig::paper(0.3);
    let step_s = 1.0 / checkpoint.header.rate_hz();
    let (mut compared, mut worst_30, mut worst_5) = (0, 0f64, 0f64);
    for session in sessions.iter().filter(|s| test_ids.contains(&s.meta.id)) {
        let at_10 = engage_times_at(&checkpoint, rule, session, 10);
        let at_30 = engage_times_at(&checkpoint, rule, session, 30);
        let at_5 = engage_times_at(&checkpoint, rule, session, 5);
        // The first engagement of each track.
        let first = |e: &[(u32, f64)], track: u32| e.iter().find(|(t, _)| *t == track).map(|&(_, s)| s);
        for &(track, t10) in at_10.iter().filter(|(tr, t)| first(&at_10, *tr) == Some(*t)) {
            let t30 = first(&at_30, track).unwrap_or_else(|| panic!("{}: track {track} engaged at 10 fps, not at 30", session.meta.id));
            worst_30 = worst_30.max((t30 - t10).abs());
            if let Some(t5) = first(&at_5, track) {
                worst_5 = worst_5.max((t5 - t10).abs());
            }
            compared += 1;
        }
    }
    assert!(compared > 5, "only {compared} engagements compared");
    eprintln!("{compared} engagements: 30 fps within {worst_30:.3} s, 5 fps within {worst_5:.3} s of 10 fps");
    assert!(worst_30 <= step_s + 1e-9, "30 fps engages {worst_30} s from 10 fps");
    // A 5 fps camera stamps events with its frames' times, two model steps apart, and gives the
    // model every other observation (each held for two steps): within one of its frames.
    assert!(worst_5 <= 2.0 * step_s + 1e-9, "5 fps engages {worst_5} s from 10 fps");

    // Without the clock (the model stepping once per camera frame, as a model declaring the
    // camera's 30 a second would), 30 fps engages three times sooner.
    let mut per_frame = CheckpointHeader { rate_hz: Some(30.0), ..checkpoint.header.clone() };
    per_frame.training = serde_json::Value::Null;
    let per_frame = Checkpoint { header: per_frame, model: checkpoint.model.clone() };
    let session =
        sessions.iter().filter(|s| test_ids.contains(&s.meta.id)).find(|s| !engage_times_at(&checkpoint, rule, s, 10).is_empty()).unwrap();
    let (with_clock, without) = (engage_times_at(&checkpoint, rule, session, 10)[0].1, engage_times_at(&per_frame, rule, session, 30)[0].1);
    assert!((with_clock - without).abs() > step_s, "{}: {with_clock} s vs {without} s per camera frame", session.meta.id);
}
