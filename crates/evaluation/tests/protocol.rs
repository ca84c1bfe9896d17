//! The protocol on synthetic sequences whose answer is known: folds partition sessions, nothing
//! of a test fold reaches the standardiser or the model, and a learnable signal is learnt.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use beckon_evaluation::protocol::ProtocolRun;
use beckon_evaluation::AugmentConfig;
use beckon_evaluation::{cross_subject_splits, run_protocol, run_split, DataFacts, ExperimentConfig};
use beckon_features::{FeatureSet, TrackSequence, FRAME_DIMS, MULTIMODAL_DIMS};
use beckon_models::{Arch, SplitMix64, TemporalConfig, TrainConfig};

/// `n` sessions of one 40-frame track each; in odd sessions intent starts at frame 20 and
/// keypoint 0's u coordinate rises with it (a signal a model can learn).
fn sessions(n: usize, offset: f32) -> Vec<TrackSequence> {
    let mut rng = SplitMix64::new(9);
    (0..n)
        .map(|s| {
            let positive = s % 2 == 1;
            let labels: Vec<bool> = (0..40).map(|t| positive && t >= 20).collect();
            let features = labels
                .iter()
                .map(|&l| {
                    let mut v = [0f32; FRAME_DIMS];
                    // The paper's 58 only: the geometry values stay zero.
                    for x in v[..MULTIMODAL_DIMS].iter_mut() {
                        *x = (rng.below(1000) as f32 / 1000.0) * 0.2 + offset;
                    }
                    if l {
                        v[0] += 1.0;
                    }
                    v
                })
                .collect();
            TrackSequence::of_frames(&format!("s{s:02}"), 1, (0..40).collect(), features, labels)
        })
        .collect()
}

fn config() -> ExperimentConfig {
    let train = TrainConfig { epochs: 15, seed: 5, ..TrainConfig::default() };
    ExperimentConfig::new(TemporalConfig::new(Arch::Gru, MULTIMODAL_DIMS, 16), FeatureSet::Multimodal, train, 1)
}

#[test]
fn folds_partition_the_sessions() {
    let seqs = sessions(12, 0.0);
    let splits = cross_subject_splits(&seqs, 4, 1).unwrap();
    let mut tested: Vec<String> = splits.iter().flat_map(|(_, test)| test.clone()).collect();
    tested.sort();
    let all: Vec<String> = (0..12).map(|s| format!("s{s:02}")).collect();
    assert_eq!(tested, all, "every session tested exactly once");
    for (train, test) in &splits {
        assert!(train.iter().all(|s| !test.contains(s)));
        assert_eq!(train.len() + test.len(), 12);
        // Stratified: each test fold holds both positive (odd) and negative (even) sessions.
        assert!(test.iter().any(|s| s.ends_with(['1', '3', '5', '7', '9'])) && test.iter().any(|s| s.ends_with(['0', '2', '4', '6', '8'])));
    }
    assert!(cross_subject_splits(&seqs, 13, 1).is_err());
}

#[test]
fn a_learnable_signal_is_learnt_and_runs_repeat_bit_for_bit() {
    let seqs = sessions(12, 0.0);
    let (train, test) = cross_subject_splits(&seqs, 4, 1).unwrap().remove(0);
    let a = run_split(&seqs, &train, &test, &config(), &mut |_| {}).unwrap();
    assert!(a.frame.auroc > 0.95, "frame AUROC {}", a.frame.auroc);
    assert!(a.window.auroc > 0.95, "window AUROC {}", a.window.auroc);
    // 40-frame tracks: 26 scored frames each.
    assert_eq!(a.test_windows, 26 * test.len());
    let b = run_split(&seqs, &train, &test, &config(), &mut |_| {}).unwrap();
    assert_eq!(a.frame_scores, b.frame_scores, "same seed, same numbers");
}

/// Folds side by side on two threads give, fold for fold, the numbers they give one at a time:
/// nothing random is shared between trainings (the Transformer's dropout included).
#[test]
fn folds_side_by_side_give_the_numbers_they_give_alone() {
    let seqs = sessions(12, 0.0);
    let transformer = TemporalConfig::new(Arch::Transformer, MULTIMODAL_DIMS, 16).with_d_ff(16);
    let cfgs = [
        config(),
        ExperimentConfig::new(transformer, FeatureSet::Multimodal, TrainConfig { epochs: 4, seed: 5, ..TrainConfig::default() }, 1),
    ];
    let run_on = |threads| {
        let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap();
        pool.install(|| {
            let facts = DataFacts {
                dir: "synthetic".into(),
                format: "synthetic".into(),
                frames: 12 * 40,
                sessions: 12,
                test_data: None,
                tracks: 12,
                windows_stride_1: 12 * 26,
            };
            let run = ProtocolRun::cross_subject(&seqs, facts, 3, None, 1, threads, std::time::Instant::now()).unwrap();
            run_protocol(run, &cfgs, &mut |_, _, _| {}).unwrap()
        })
    };
    let (alone, side_by_side) = (run_on(1), run_on(2));
    assert_eq!(alone.configs.len(), 2);
    for (key, a) in &alone.configs {
        let b = &side_by_side.configs[key];
        assert_eq!(a.splits.len(), 3);
        for (i, (x, y)) in a.splits.iter().zip(&b.splits).enumerate() {
            assert_eq!(x.test_sessions, y.test_sessions, "{key} split {i}: in split order");
            assert_eq!(x.frame_scores, y.frame_scores, "{key} split {i}");
        }
    }
}

#[test]
fn the_test_split_never_reaches_the_standardiser() {
    // Test sessions sit at +100 in every value; if they leaked into the fit the mean would move.
    let mut seqs = sessions(8, 0.0);
    let test_ids: Vec<String> = vec!["s00".into(), "s01".into()];
    for s in seqs.iter_mut().filter(|s| test_ids.contains(&s.session)) {
        for v in s.features.iter_mut() {
            v.iter_mut().for_each(|x| *x += 100.0);
        }
    }
    let train_ids: Vec<String> = (2..8).map(|s| format!("s{s:02}")).collect();
    let out = run_split(
        &seqs,
        &train_ids,
        &test_ids,
        &ExperimentConfig { train: TrainConfig { epochs: 1, ..config().train }, ..config() },
        &mut |_| {},
    )
    .unwrap();
    assert!(out.standardiser.mean.iter().all(|&m| m < 2.0), "{:?}", out.standardiser.mean);
    assert_eq!(out.standardiser.fitted_frames, 6 * 40);
    // A session on both sides is refused.
    assert!(run_split(&seqs, &train_ids, &["s02".to_owned()], &config(), &mut |_| {}).is_err());
}

#[test]
fn the_rvae_sees_training_sessions_only() {
    let seqs = sessions(8, 0.0);
    let train_ids: Vec<String> = (2..8).map(|s| format!("s{s:02}")).collect();
    let test_ids: Vec<String> = vec!["s00".into(), "s01".into()];
    let aug = AugmentConfig {
        model: beckon_models::RvaeConfig::new(),
        train: beckon_models::RvaeTrainConfig::scaled(2, 1),
        target_share: 0.5,
        max_draws: 512,
        sampler: None,
    };
    let cfg = ExperimentConfig { train: TrainConfig { epochs: 1, ..config().train }, augment: Some(aug.clone()), ..config() };
    assert_eq!(cfg.key(), "gru/multimodal+rvae");
    let out = run_split(&seqs, &train_ids, &test_ids, &cfg, &mut |_| {}).unwrap();
    assert!(!out.rvae_sessions.is_empty());
    assert!(out.rvae_sessions.iter().all(|s| train_ids.contains(s) && !test_ids.contains(s)), "{:?}", out.rvae_sessions);
    let info = out.rebalance.unwrap();
    assert!(info.share_before < 0.5);
    assert!(out.train_windows >= 6 * 26, "real training windows kept");
    // Drawn through the observation model, fitted on the same training side: the same windows
    // drawn from the prior (their labels as they were), drawn again, train another model.
    let longer = AugmentConfig { train: beckon_models::RvaeTrainConfig::scaled(8, 1), max_draws: 4096, ..aug };
    let plain = ExperimentConfig { augment: Some(longer.clone()), ..cfg.clone() };
    let drawn = AugmentConfig { sampler: Some(beckon_models::rvae_sampler::SamplerParts::ALL), ..longer };
    let cfg_drawn = ExperimentConfig { augment: Some(drawn), ..cfg };
    assert_eq!(cfg_drawn.key(), "gru/multimodal+rvae-drawn");
    let (out, out_drawn) = (
        run_split(&seqs, &train_ids, &test_ids, &plain, &mut |_| {}).unwrap(),
        run_split(&seqs, &train_ids, &test_ids, &cfg_drawn, &mut |_| {}).unwrap(),
    );
    assert_eq!(out_drawn.rvae_sessions, out.rvae_sessions);
    assert_eq!(out_drawn.rebalance, out.rebalance);
    // Both variants draw from one RVAE fitted once: its epochs are the same record, seconds
    // included (two fits would time differently).
    assert_eq!(out_drawn.rvae_final, out.rvae_final);
    assert_eq!(out_drawn.rvae_seconds, out.rvae_seconds);
    let info = out.rebalance.unwrap();
    assert!(info.added_windows > 0, "{info:?}");
    assert_ne!(out_drawn.frame_scores, out.frame_scores, "the drawn windows train another model");
}

/// Stress tests score the trained model again on a changed test side: on a toy whose only
/// signal is the "happy" probability, replacing emotion by its marginal removes the signal,
/// jittering keypoints does not.
#[test]
fn stress_tests_find_what_the_model_leans_on() {
    use beckon_evaluation::stress::Stress;
    let mut rng = SplitMix64::new(4);
    let seqs: Vec<TrackSequence> = (0..12)
        .map(|s| {
            let labels: Vec<bool> = (0..120).map(|t| s % 2 == 1 && t >= 60).collect();
            let features = labels
                .iter()
                .map(|&l| {
                    let mut v = [0f32; FRAME_DIMS];
                    for x in v.iter_mut().take(beckon_features::POSE_DIMS) {
                        *x = rng.below(1000) as f32 / 1000.0;
                    }
                    let happy = if l { 0.9 } else { 0.1 };
                    v[beckon_features::POSE_DIMS + 3] = happy;
                    v[MULTIMODAL_DIMS - 1] = 1.0 - happy;
                    v
                })
                .collect();
            TrackSequence::of_frames(&format!("s{s:02}"), 1, (0..120).collect(), features, labels)
        })
        .collect();
    let base = config();
    let train = TrainConfig { epochs: 15, ..base.train.clone() };
    let camera = |fps| Stress::Camera { fps };
    let stress = vec![Stress::EmotionMarginal, Stress::KeypointJitter, camera(30), camera(5)];
    // Stepped once per perceived frame, as the runtime steps a rate-robust model.
    let cfg = ExperimentConfig { stress, train, stepping: Some(beckon_models::Stepping::PerFrame), ..base };
    let splits = cross_subject_splits(&seqs, 3, 2).unwrap();
    let (train, test) = &splits[0];
    let o = run_split(&seqs, train, test, &cfg, &mut |_| {}).unwrap();
    assert!(o.frame.auroc > 0.95, "clean {}", o.frame.auroc);
    assert_eq!(o.stress.iter().map(|s| s.stress).collect::<Vec<_>>(), cfg.stress);
    assert!(o.stress[0].frame.auroc < 0.75, "emotion marginal {}", o.stress[0].frame.auroc);
    assert!(o.stress[1].frame.auroc > 0.95, "keypoint jitter {}", o.stress[1].frame.auroc);
    // A 30 fps camera of a 28 fps recording shows every frame once: the same frames, the same
    // trials and lags.
    let clean = beckon_evaluation::protocol::trial_facts(&o.session_trials);
    assert_eq!(o.stress[2].frame.auroc.to_bits(), o.frame.auroc.to_bits());
    assert_eq!((o.stress[2].trial_accuracy, o.stress[2].lag_median_s), clean);
    // A 5 fps camera shows about one frame in six: another, shorter test side, scored all the same.
    assert!(o.stress[3].trial_accuracy.is_finite() && o.stress[3].frame.auroc.is_finite());
    let frames = |c: &beckon_evaluation::metrics::Confusion| c.tp + c.fp + c.tn + c.fn_;
    assert!(frames(&o.stress[3].frame.confusion) < frames(&o.frame.confusion) / 4);
    let report = beckon_evaluation::ConfigReport::new(cfg.clone(), vec![o]);
    assert!(report.stress[0].frame_auroc_lost.mean > 0.2);
    assert_eq!((report.stress[2].trial_accuracy_lost.mean, report.stress[2].lag_added_s.mean), (0.0, 0.0));
}
