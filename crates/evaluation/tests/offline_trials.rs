//! Offline trials on a crafted dataset whose outcome is known: with tau 0 every track engages
//! 6 frames after its first probability (its 21st observation, at the release's 28 fps), with
//! tau 1 none does, whatever the model.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use beckon_core::{Frame, Observation, Session, SessionMeta};
use beckon_evaluation::offline_trials::{
    deployment_cost, live_probabilities, replay_trials, rule_grid, run_offline_trials, score_trials, summarise, tune_rule, OfflineTrials,
    OfflineTrialsConfig, RuleRanking, TrackDecisions, LAG_GOAL_S,
};
use beckon_evaluation::stress::{apply, Stress};
use beckon_evaluation::{cross_subject_splits, fit, ExperimentConfig};
use beckon_features::{track_sequences, FeatureSet, MULTIMODAL_DIMS};
use beckon_intent::LiveCheckpoint;
use beckon_models::checkpoint::{Checkpoint, CheckpointHeader};
use beckon_models::{ApproachGate, EngagementConfig, FirstProbability};
use beckon_models::{Arch, TemporalConfig, TrainConfig};
use beckon_runtime::{DisengageReason, EventKind, IntentRuntime};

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
    let frame = 1.0 / 28.0;
    let trials = |tau| OfflineTrialsConfig { fps: 28.0, tau: Some(tau), engage_s: Some(6.0 * frame), release_s: Some(12.0 * frame) };

    let all = run_offline_trials(&sessions, &seqs, &splits, &config(), &trials(0.0), &mut |_| {}).unwrap();
    assert_eq!(all.session_trials.len(), 6, "every session is tested once");
    let c = all.sessions.confusion;
    assert_eq!((c.tp, c.fp, c.tn, c.fn_), (3, 3, 0, 0));
    assert_eq!((all.sessions.accuracy, all.sessions.recall), (0.5, 1.0));
    // Every track engages at its 21st observation: frame 20, exactly the labelled onset.
    assert!(all.session_trials.iter().all(|t| t.first_engage_frame == Some(20)));
    assert_eq!(all.sessions.lag.median_frames, Some(0.0));
    assert_eq!((all.sessions.lag.median_s, all.sessions.lag.at_or_before_onset), (Some(0.0), 3), "counted apart");
    assert_eq!(all.sessions.lag.after_onset_median_s, None);
    assert_eq!(all.flicker_per_interaction, 0.0);
    let t = all.tracks.confusion;
    assert_eq!((t.tp, t.fp, t.tn, t.fn_), (3, 4, 0, 0), "7 tracks: 3 with intent, 4 without");
    let s0 = all.session_trials.iter().find(|t| t.session == "s0").unwrap();
    assert_eq!((s0.engagements, s0.false_engagements), (2, 1));
    // 4 false engagements over 4 no-intent tracks x 40 frames at 28 fps = 5.71 s.
    assert!((all.no_intent_track_minutes - 160.0 / 28.0 / 60.0).abs() < 1e-9, "{}", all.no_intent_track_minutes);
    assert!((all.false_engagements_per_min - 4.0 / (160.0 / 28.0 / 60.0)).abs() < 1e-6);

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
    checkpoint: LiveCheckpoint,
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
    let mut header = CheckpointHeader::new(cfg.model.clone(), cfg.features, fitted.standardiser.clone(), 0.5, serde_json::Value::Null);
    // As `train` declares a model of the release: its 28 fps, stepped on that clock.
    header.rate_hz = Some(28.0);
    let checkpoint = beckon_models::live(&Checkpoint { header, model: fitted.model.clone() }).unwrap();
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
    // what every protocol report computes from batch scores must be what `run` would do, with
    // the first probability once a window is full and from a track's first step alike.
    let Some(ReleaseSplit { mut sessions, test_ids, cfg, fitted, checkpoint, .. }) = release_split(3) else { return };
    // A track unseen for 0.7 s in the middle (longer than the runtime's memory) in each test
    // session, so that the runtime restarts it and replaying must too.
    for s in sessions.iter_mut().filter(|s| test_ids.contains(&s.meta.id)) {
        let gap = s.frames.len() / 3..s.frames.len() / 3 + 20;
        for f in &mut s.frames[gap] {
            f.persons.retain(|p| p.track != Some(1));
        }
    }
    let test: Vec<_> = track_sequences(&sessions).unwrap().into_iter().filter(|s| test_ids.contains(&s.session)).collect();
    let gaps = test.iter().filter(|s| beckon_runtime::live_stretches(&s.times_s, beckon_runtime::FORGET_AFTER_S).len() > 1).count();
    assert!(gaps > 0, "the test side has tracks the runtime restarts");
    for first in [FirstProbability::FullWindow, FirstProbability::FirstStep] {
        let checkpoint = LiveCheckpoint {
            header: CheckpointHeader { first_probability: first, ..checkpoint.header.clone() },
            model: checkpoint.model.clone(),
        };
        let probs = live_probabilities(&fitted.model, &test, &fitted.standardiser, cfg.features, None, first);
        let mut engaged_somewhere = 0;
        for rule in [
            EngagementConfig::paper(0.3),
            EngagementConfig::paper(0.5),
            EngagementConfig { tau: 0.6, release_tau: 0.4, engage_s: 0.3, window_s: 1.0, release_s: 0.5, gate: None },
            gated(0.3),
        ] {
            let mut decided = vec![TrackDecisions::default(); test.len()];
            let mut compared = [0usize; 2];
            for session in sessions.iter().filter(|s| test_ids.contains(&s.meta.id)) {
                let index = |track: u32| test.iter().position(|s| s.session == session.meta.id && s.track == track).unwrap();
                let (mut events, mut frames) = (Vec::new(), Vec::new());
                let end = beckon_runtime::stream_session(&checkpoint, rule, session, 28.0, |frame, e, states| {
                    events.extend(e);
                    frames.push((frame, states));
                });
                events.extend(end);
                // Each step's streamed probability is the replayed one, and with `first-step` a
                // track's first frame has one.
                for (frame, states) in frames {
                    for st in states {
                        let k = index(st.track);
                        let i = test[k].frames.iter().position(|&f| f == frame).unwrap();
                        match (st.probability, probs[k][i]) {
                            (Some(a), Some(b)) => assert!((a - b).abs() < 1e-5, "{first:?} track {} frame {frame}: {a} vs {b}", st.track),
                            (a, b) => assert_eq!(a.is_some(), b.is_some(), "{first:?} track {} frame {frame}", st.track),
                        }
                        compared[usize::from(i == 0)] += 1;
                        if i == 0 {
                            assert_eq!(st.probability.is_some(), first == FirstProbability::FirstStep, "{first:?}: a track's first frame");
                        }
                    }
                }
                for e in events {
                    let k = index(e.track);
                    let i = test[k].frames.iter().position(|&f| u64::from(f) == e.frame);
                    match (e.event, e.reason) {
                        (EventKind::Engage, _) => decided[k].engages.push(e.frame as u32),
                        (EventKind::Disengage, Some(DisengageReason::IntentFell)) if i.is_some_and(|i| test[k].labels[i]) => {
                            decided[k].flicker += 1
                        }
                        _ => {}
                    }
                }
            }
            assert!(compared[0] > 1000 && compared[1] > 10, "{compared:?}");
            let streamed = score_trials(&test, &decided, 0);
            let replayed = replay_trials(&test, &probs, &rule, 0);
            assert_eq!(replayed, streamed, "{first:?} rule {rule:?}");
            engaged_somewhere += streamed.0.iter().filter(|t| t.detected).count();
        }
        assert!(engaged_somewhere > 0, "the comparison saw engagements");
        // The gate changed what these real tracks did: it is read, live and replayed alike.
        assert_ne!(replay_trials(&test, &probs, &gated(0.3), 0).1, replay_trials(&test, &probs, &EngagementConfig::paper(0.3), 0).1);
    }
}

#[test]
fn perceiving_every_other_frame_live_is_the_perceive_every_2_stress() {
    // What `eval --stress perceive-every-2` scores must be what `run --perceive-every 2` gives:
    // the runtime perceives the even frames and repeats their people on the odd ones.
    let Some(ReleaseSplit { sessions, test_ids, test, cfg, fitted, checkpoint }) = release_split(2) else { return };
    let held = apply(Stress::PerceiveEvery2, &test, 0, beckon_evaluation::stress::Feed::of(&checkpoint.header));
    let probs = live_probabilities(&fitted.model, &held, &fitted.standardiser, cfg.features, None, fitted.feed.first);

    let mut live = std::collections::HashMap::new();
    for session in sessions.iter().filter(|s| test_ids.contains(&s.meta.id)) {
        let mut runtime = IntentRuntime::new(&checkpoint, EngagementConfig::paper(0.5));
        let mut last = Vec::new();
        for frame in &session.frames {
            let (f, t) = (u64::from(frame.frame), f64::from(frame.frame) / 28.0);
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
    // rule at the preferred tau (0.5 -> 0.55 is nearest; 0.2 s of 0.5 s the nearest times).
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
    let rule = tune_rule(&seqs, &probs, EngagementConfig::paper(0.5), false, RuleRanking::Trials);
    assert_eq!((rule.engage_s, rule.window_s, rule.release_s, rule.release_tau), (0.2, 0.5, 0.5, 0.55), "{rule:?}");
    assert!((rule.tau - 0.55).abs() < 1e-6, "{rule:?}");
    let (s, t) = replay_trials(&seqs, &probs, &rule, 0);
    assert!(s.iter().all(|t| t.detected == t.interaction) && t.iter().all(|t| t.engaged == t.intent));
    // At the paper's 0.5 the passer-by engages: tuning changed the outcome.
    let (_, t) = replay_trials(&seqs, &probs, &EngagementConfig::paper(0.5), 0);
    assert!(t.iter().any(|t| t.engaged && !t.intent));
    assert!(rule_grid(false).iter().all(|r| r.problem().is_none()));
}

#[test]
fn the_deployment_ranking_engages_sooner_where_trials_tie() {
    // The passer-by sits at 0.3; the intent track at 0.7 for its first 0.25 s of intent (of
    // 0.7 s), 0.95 after. Every tau in [0.3, 0.95) gets every trial right: ranked by trials the
    // tie goes to the tau nearest the preferred 0.9 (waiting out the 0.25 s), ranked by
    // deployment cost to one below 0.7 that engages 0.2 s after the onset.
    let sessions = sessions();
    let seqs: Vec<_> = track_sequences(&sessions).unwrap().into_iter().filter(|s| s.session == "s0" || s.session == "s2").collect();
    let probs: Vec<Vec<Option<f32>>> = seqs
        .iter()
        .map(|s| {
            let onset = s.labels.iter().position(|&l| l);
            (0..s.labels.len())
                .map(|i| {
                    let p = match onset {
                        _ if s.track == 2 => 0.3,
                        Some(o) if i >= o && s.times_s[i] - s.times_s[o] < 0.25 => 0.7,
                        Some(o) if i >= o => 0.95,
                        _ => 0.1,
                    };
                    (i >= 14).then_some(p)
                })
                .collect()
        })
        .collect();
    let outcome = |rule: &EngagementConfig| {
        let (s, t) = replay_trials(&seqs, &probs, rule, 0);
        assert!(s.iter().all(|t| t.detected == t.interaction) && t.iter().all(|t| t.engaged == t.intent), "{rule:?}");
        summarise(s, t, vec![*rule], 28.0)
    };
    let by_trials = tune_rule(&seqs, &probs, EngagementConfig::paper(0.9), false, RuleRanking::Trials);
    let by_cost = tune_rule(&seqs, &probs, EngagementConfig::paper(0.9), false, RuleRanking::Deployment);
    assert!(by_trials.tau >= 0.7 && by_cost.tau < 0.7, "{by_trials:?} / {by_cost:?}");
    let (slow, fast) = (outcome(&by_trials), outcome(&by_cost));
    let lag = |o: &OfflineTrials| o.sessions.lag.after_onset_median_s.unwrap();
    assert!(lag(&slow) > 0.4 && lag(&fast) < 0.3, "{} / {}", lag(&slow), lag(&fast));
    assert!(deployment_cost(&fast) < deployment_cost(&slow));
    // The cost is in units of the goals: the lag alone here.
    assert!((deployment_cost(&fast) - lag(&fast) / LAG_GOAL_S).abs() < 1e-9);
}

#[test]
fn a_tuned_gate_stops_a_passer_by_that_no_threshold_can() {
    // Session 0's second person walks across the image (3 px a frame, box 160 px tall: 0.53 box
    // heights a second at 28 fps) and scores as high as the intent track: every rule
    // engages both or neither; a gate on the sideways speed separates them.
    let mut sessions = sessions();
    for f in &mut sessions[0].frames {
        let x = 400.0 - 3.0 * f.frame as f32;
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
    let ungated = tune_rule(&seqs, &probs, EngagementConfig::paper(0.5), false, RuleRanking::Trials);
    assert!(ungated.gate.is_none() && !all_right(&ungated), "{ungated:?}");
    let gated = tune_rule(&seqs, &probs, EngagementConfig::paper(0.5), true, RuleRanking::Trials);
    let gate = gated.gate.expect("a gate");
    assert!(all_right(&gated), "{gated:?}");
    // The gate that won reads the lateral speed (the scale rate alone cannot tell them apart).
    assert!(gate.max_lateral_speed < 0.5, "{gate:?}");
    assert!(rule_grid(true).iter().all(|r| r.problem().is_none()));
    assert!(rule_grid(true).len() > rule_grid(false).len());
}

/// Streams `session` (recorded at 28 fps) through a fresh runtime as a camera at `fps` would
/// deliver it: camera frame j, stamped j / fps, shows the latest recorded frame at or before
/// that time. Returns per track its first engage time, and the tracks that engaged.
fn engage_times_at(
    checkpoint: &LiveCheckpoint,
    rule: EngagementConfig,
    session: &Session,
    fps: f64,
) -> std::collections::BTreeMap<u32, f64> {
    let mut runtime = IntentRuntime::new(checkpoint, rule);
    let mut out = std::collections::BTreeMap::new();
    let times: Vec<f64> = session.frames.iter().map(|f| f64::from(f.frame) / 28.0).collect();
    for (j, i) in beckon_features::camera_steps(&times, fps, 0.0).into_iter().enumerate() {
        let frame = &session.frames[i];
        let (events, _) = runtime.step(j as u64, j as f64 / fps, &frame.persons, session.meta.image_size);
        for e in events.iter().filter(|e| e.event == EventKind::Engage) {
            out.entry(e.track).or_insert(e.time_s);
        }
    }
    out
}

/// How far apart a 30 fps and a 5 fps rendering of the test sessions decide: the share of
/// sessions right (engaged iff labelled with intent) at each rate, and the median gap between
/// the first engagements of tracks that engaged at both.
fn rate_gap(checkpoint: &LiveCheckpoint, rule: EngagementConfig, sessions: &[Session]) -> (f64, f64, f64) {
    let (mut right_fast, mut right_slow, mut gaps) = (0, 0, Vec::new());
    for session in sessions {
        let intent = session.frames.iter().flat_map(|f| &f.persons).any(|p| p.label == Some(true));
        let (fast, slow) = (engage_times_at(checkpoint, rule, session, 30.0), engage_times_at(checkpoint, rule, session, 5.0));
        right_fast += usize::from(fast.is_empty() != intent);
        right_slow += usize::from(slow.is_empty() != intent);
        gaps.extend(fast.iter().filter_map(|(track, t)| slow.get(track).map(|u| (t - u).abs())));
    }
    gaps.sort_by(f64::total_cmp);
    let n = sessions.len() as f64;
    (right_fast as f64 / n, right_slow as f64 / n, gaps.get(gaps.len() / 2).copied().unwrap_or(f64::NAN))
}

#[test]
fn a_session_decides_alike_at_5_and_30_fps() {
    // A model trained as cameras at 30, 15, 10 and 5 fps deliver the release, stepped once per
    // perceived frame, with the rule in seconds: the same people doing the same things get the
    // same decisions from a 30 fps and a 5 fps camera.
    let Some(ReleaseSplit { sessions, test_ids, cfg, .. }) = release_split(3) else { return };
    let seqs = track_sequences(&sessions).unwrap();
    let train: Vec<_> = seqs.iter().filter(|s| !test_ids.contains(&s.session)).cloned().collect();
    let test_sessions: Vec<Session> = sessions.iter().filter(|s| test_ids.contains(&s.meta.id)).cloned().collect();
    let rule = EngagementConfig { tau: 0.5, release_tau: 0.4, engage_s: 0.35, window_s: 1.0, release_s: 1.0, gate: None };
    let checkpoint_of = |cfg: &ExperimentConfig| {
        let fitted = fit(&train, cfg, &mut |_| {}).unwrap();
        let mut header = CheckpointHeader::new(cfg.model.clone(), cfg.features, fitted.standardiser.clone(), 0.5, serde_json::Value::Null);
        header.stepping = Some(fitted.feed.stepping);
        header.rate_hz = Some(28.0);
        beckon_models::live(&Checkpoint { header, model: fitted.model }).unwrap()
    };
    let robust = ExperimentConfig {
        features: FeatureSet::PoseTrajectory,
        model: TemporalConfig::new(Arch::Gru, FeatureSet::PoseTrajectory.dims(), 8),
        camera_rates: vec![30, 15, 10, 5],
        stepping: Some(beckon_models::Stepping::PerFrame),
        ..cfg.clone()
    };
    let (fast, slow, median) = rate_gap(&checkpoint_of(&robust), rule, &test_sessions);
    eprintln!("rate-robust: trials right {fast:.3} at 30 fps, {slow:.3} at 5 fps; first engagements {median:.2} s apart (median)");
    // The goals: trial accuracy within 0.02 between the rates (here one session of the 37 is
    // 0.027: at most one more or fewer right), the onset as far apart as the goals' lags allow
    // (0.5 s at 30 fps, 1 s at 5 fps) and one 5 fps frame.
    assert!((fast - slow).abs() <= 0.03, "trials right {fast:.3} at 30 fps, {slow:.3} at 5 fps");
    assert!(median <= 0.7, "first engagements {median} s apart at 5 and 30 fps");
    // For the record (docs/history.md compares the two at scale): trained on the recording's own
    // frames and stepped on a clock at its 28 fps, a 5 fps camera's frames held five or six
    // steps each; with motion in seconds and the rule in seconds it holds up here too.
    let as_recorded = ExperimentConfig { camera_rates: Vec::new(), stepping: Some(beckon_models::Stepping::Clock), ..robust };
    let (fast_before, slow_before, median_before) = rate_gap(&checkpoint_of(&as_recorded), rule, &test_sessions);
    eprintln!(
        "trained as recorded, clock at 28: trials right {fast_before:.3} at 30 fps, {slow_before:.3} at 5 fps; {median_before:.2} s apart"
    );
}
