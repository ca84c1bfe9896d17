//! Scoring a fixed model, fine-tuning and the adaptation protocol, on synthetic sequences whose
//! answer is known: a saved model scored as it is gets exactly its split's numbers, zero epochs
//! of fine-tuning give the initial model back bit for bit, and the adaptation protocol at k = 0
//! is the cross-scene protocol.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use beckon_evaluation::adaptation::{cells, draw_order, run_adaptation, AdaptationConfig, FineTuneSetting, Method};
use beckon_evaluation::protocol::{fit, fit_from, score_test, Init, Scorer};
use beckon_evaluation::{run_split, ExperimentConfig};
use beckon_features::{FeatureSet, TrackSequence, FRAME_DIMS, MULTIMODAL_DIMS};
use beckon_models::checkpoint::{self, CheckpointHeader};
use beckon_models::{Arch, SplitMix64, TemporalConfig, TrainConfig};

/// `n` sessions of scene `scene` with one 40-frame track each; in odd sessions intent starts
/// at frame 20 and keypoint 0's u rises with it by `signal`.
fn sessions(n: usize, scene: &str, signal: f32, seed: u64) -> Vec<TrackSequence> {
    let mut rng = SplitMix64::new(seed);
    (0..n)
        .map(|s| {
            let positive = s % 2 == 1;
            let labels: Vec<bool> = (0..40).map(|t| positive && t >= 20).collect();
            let features = labels
                .iter()
                .map(|&l| {
                    let mut v = [0f32; FRAME_DIMS];
                    for x in v[..MULTIMODAL_DIMS].iter_mut() {
                        *x = (rng.below(1000) as f32 / 1000.0) * 0.2;
                    }
                    if l {
                        v[0] += signal;
                    }
                    v
                })
                .collect();
            TrackSequence {
                scene: Some(scene.into()),
                ..TrackSequence::of_frames(&format!("{scene}-{s:02}"), 1, (0..40).collect(), features, labels)
            }
        })
        .collect()
}

fn config(seed: u64) -> ExperimentConfig {
    let train = TrainConfig { epochs: 6, seed, ..TrainConfig::default() };
    let mut c = ExperimentConfig::new(TemporalConfig::new(Arch::Gru, MULTIMODAL_DIMS, 8), FeatureSet::Multimodal, train, 2);
    (c.validation_share, c.calibrate) = (0.25, true);
    c
}

fn ids(seqs: &[TrackSequence]) -> Vec<String> {
    seqs.iter().map(|s| s.session.clone()).collect()
}

#[test]
fn a_saved_model_scored_as_it_is_gets_its_splits_numbers() {
    let mut all = sessions(8, "a", 1.0, 3);
    all.extend(sessions(4, "b", 1.0, 4));
    let (train, test) = (ids(&all[..8]), ids(&all[8..]));
    let cfg = config(5);
    let split = run_split(&all, &train, &test, &cfg, &mut |_| {}).unwrap();
    // The same training, saved and loaded as `beckon train` and `beckon eval model` do.
    let fitted = fit(&all[..8], &cfg, &mut |_| {}).unwrap();
    let mut header =
        CheckpointHeader::new(cfg.model.clone(), cfg.features, fitted.standardiser.clone(), fitted.threshold, serde_json::Value::Null);
    header.temperature = fitted.temperature.map(|t| t as f32);
    header.engagement = fitted.tuned_rule;
    // As `beckon train` declares them: the runtime steps the model, and `eval model` scores
    // it, as the split did (a clock at the data's rate).
    (header.stepping, header.rate_hz) = (Some(fitted.feed.stepping), Some(fitted.feed.rate_hz));
    let path = std::env::temp_dir().join(format!("beckon-adapt-{}.bkn", std::process::id()));
    checkpoint::save(&path, &header, &fitted.model).unwrap();
    let loaded = checkpoint::load(&path).unwrap();
    std::fs::remove_file(&path).unwrap();
    let scored = score_test(&Scorer::of_checkpoint(&loaded), &all[8..], &[], 5);
    assert!(split.temperature.is_some(), "calibrated, so the temperature's path is tested too");
    assert_eq!(scored.frame_scores, split.frame_scores, "every frame's probability");
    assert_eq!(scored.window_scores, split.window_scores);
    assert_eq!(scored.frame.auroc.to_bits(), split.frame.auroc.to_bits());
    assert_eq!(scored.session_trials, split.session_trials);
    assert_eq!(scored.frame_ece.to_bits(), split.frame_ece.to_bits());
}

#[test]
fn zero_epochs_of_fine_tuning_give_the_initial_model_back_and_more_epochs_move_it() {
    let source = sessions(8, "a", 1.0, 3);
    let target = sessions(4, "b", 1.0, 6);
    let cfg = config(5);
    let base = fit(&source, &cfg, &mut |_| {}).unwrap();
    let init = Init::of_fitted(&base, cfg.features);
    let mut ft = cfg.clone();
    (ft.validation_share, ft.calibrate, ft.train.epochs) = (0.0, false, 0);
    let same = fit_from(&target, &ft, Some(&init), &mut |_| {}).unwrap();
    let before = score_test(&Scorer::of_fitted(&base, cfg.features), &target, &[], 5);
    let after = score_test(&Scorer::of_fitted(&same, cfg.features), &target, &[], 5);
    assert_eq!(after.frame_scores, before.frame_scores, "zero epochs: the initial model's scores bit for bit");
    let kept_temperature = base.temperature.map(|t| f64::from(t as f32));
    assert_eq!((same.standardiser == base.standardiser, same.temperature, same.rule()), (true, kept_temperature, base.rule()));
    ft.train.epochs = 3;
    let moved = fit_from(&target, &ft, Some(&init), &mut |_| {}).unwrap();
    let moved_scores = score_test(&Scorer::of_fitted(&moved, cfg.features), &target, &[], 5);
    assert_ne!(moved_scores.frame_scores, before.frame_scores, "three epochs change the model");
    assert_eq!(moved.standardiser, base.standardiser, "kept unless refitted");
    let refit = Init { refit_standardiser: true, ..init };
    assert_ne!(fit_from(&target, &ft, Some(&refit), &mut |_| {}).unwrap().standardiser, base.standardiser);
}

#[test]
fn a_mismatched_checkpoint_is_refused_naming_both() {
    let cfg = config(5);
    let fitted = fit(&sessions(4, "a", 1.0, 3), &cfg, &mut |_| {}).unwrap();
    let header = CheckpointHeader::new(cfg.model.clone(), cfg.features, fitted.standardiser.clone(), 0.5, serde_json::Value::Null);
    let ckpt = beckon_models::Checkpoint { header, model: fitted.model };
    assert!(Init::of(&ckpt, &cfg, false).is_ok());
    let mut other = cfg.clone();
    other.model.d_hidden = 16;
    let e = Init::of(&ckpt, &other, false).unwrap_err().to_string();
    assert!(e.contains("gru/multimodal hidden 8") && e.contains("gru/multimodal hidden 16"), "{e}");
    let pose = ExperimentConfig::new(TemporalConfig::new(Arch::Gru, FeatureSet::Pose.dims(), 8), FeatureSet::Pose, cfg.train.clone(), 2);
    let e = Init::of(&ckpt, &pose, false).unwrap_err().to_string();
    assert!(e.contains("gru/multimodal") && e.contains("gru/pose"), "{e}");
}

#[test]
fn adaptation_at_k_0_is_the_cross_scene_protocol_and_draws_are_nested() {
    let mut all = sessions(8, "a", 1.0, 3);
    all.extend(sessions(6, "b", 0.6, 7));
    let (source, target) = (ids(&all[..8]), ids(&all[8..]));
    let cfg = config(5);
    let ad = AdaptationConfig {
        ks: vec![0, 2],
        seeds: vec![5],
        target_share: Some(0.5),
        standardise_on: Default::default(),
        fine_tune: vec![FineTuneSetting { epochs: 2, learning_rate: 3e-4 }],
        joint: true,
    };
    let rows = run_adaptation(&all, &source, &target, &cfg, &ad, &|_| {}).unwrap();
    let cross_scene = run_split(&all, &source, &target, &cfg, &mut |_| {}).unwrap();
    let zero = rows.iter().find(|r| r.k == 0).unwrap();
    assert_eq!((zero.method, zero.tested), (Method::ZeroShot, 6));
    assert_eq!(zero.frame_auroc.to_bits(), cross_scene.frame.auroc.to_bits(), "k = 0 is cross-scene");
    assert_eq!(zero.frame_ece.to_bits(), cross_scene.frame_ece.to_bits());
    let at2: Vec<_> = rows.iter().filter(|r| r.k == 2).collect();
    assert_eq!(at2.iter().map(|r| r.method).collect::<Vec<_>>(), [Method::ZeroShot, Method::Joint, Method::FineTune]);
    assert!(at2.iter().all(|r| r.tested == 4 && r.given == at2[0].given), "every method on the same sessions");
    assert!(at2[0].given.iter().all(|s| target.contains(s)));
    // Each cell's gain is its rows' AUROC less the zero-shot row's of the same seed and k (the
    // zero-shot cell's own gain is 0 by that definition; the others' are what is reported).
    let c = cells(&rows);
    for cell in c.iter().filter(|c| c.k == 2) {
        let mine: Vec<_> = rows.iter().filter(|r| r.k == 2 && r.method == cell.method).collect();
        let gains: Vec<f64> = mine
            .iter()
            .map(|r| {
                r.frame_auroc - rows.iter().find(|z| z.method == Method::ZeroShot && z.k == 2 && z.seed == r.seed).unwrap().frame_auroc
            })
            .collect();
        let mean = gains.iter().sum::<f64>() / gains.len() as f64;
        assert!((cell.frame_auroc_gain.mean - mean).abs() < 1e-12, "{:?}: {} against {mean}", cell.method, cell.frame_auroc_gain.mean);
    }
    let joint = c.iter().find(|c| c.k == 2 && c.method == Method::Joint).unwrap();
    assert!(joint.frame_auroc_gain.mean != 0.0, "another model than the zero-shot one: {joint:?}");
    // Draws: both kinds in the first two, one seeded order whatever k.
    let kinds: Vec<(String, bool)> = (0..6).map(|i| (format!("b-{i:02}"), i % 2 == 1)).collect();
    for seed in 0..20 {
        let order = draw_order(&kinds, seed);
        assert_eq!(order.len(), 6);
        let kind = |s: &String| kinds.iter().find(|k| &k.0 == s).unwrap().1;
        assert_ne!(kind(&order[0]), kind(&order[1]), "seed {seed}: {order:?}");
    }
    assert_ne!(draw_order(&kinds, 1), draw_order(&kinds, 2));
    // With the rule tuned, fine-tuning also comes with the rule chosen again on the source's
    // validation sessions: the same model (the same AUROC, bit for bit), another rule.
    let mut with_rule = cfg.clone();
    with_rule.tune_rule = true;
    let rows = run_adaptation(&all, &source, &target, &with_rule, &AdaptationConfig { ks: vec![2], ..ad.clone() }, &|_| {}).unwrap();
    let of = |m| rows.iter().find(|r| r.method == m).unwrap();
    let (ft, ftr) = (of(Method::FineTune), of(Method::FineTuneRule));
    assert_eq!((ft.frame_auroc.to_bits(), &ft.given, ft.tested), (ftr.frame_auroc.to_bits(), &ftr.given, ftr.tested));
    // The joint model's standardiser on the k target sessions alone: another joint model, the
    // same zero-shot and fine-tuned ones (their standardiser is the source model's).
    use beckon_evaluation::adaptation::StandardiseOn;
    let on_target = run_adaptation(
        &all,
        &source,
        &target,
        &cfg,
        &AdaptationConfig { ks: vec![2], standardise_on: StandardiseOn::Target, ..ad.clone() },
        &|_| {},
    )
    .unwrap();
    let on_all = run_adaptation(&all, &source, &target, &cfg, &AdaptationConfig { ks: vec![2], ..ad.clone() }, &|_| {}).unwrap();
    let auroc =
        |rows: &[beckon_evaluation::adaptation::AdaptationRow], m| rows.iter().find(|r| r.method == m).unwrap().frame_auroc.to_bits();
    assert_ne!(auroc(&on_target, Method::Joint), auroc(&on_all, Method::Joint));
    assert_eq!(auroc(&on_target, Method::FineTune), auroc(&on_all, Method::FineTune));
    // Several fine-tuning settings, the joint arm left out: one arm per setting, a cell each;
    // zero epochs is the source model itself.
    let grid = AdaptationConfig {
        ks: vec![2],
        joint: false,
        fine_tune: vec![FineTuneSetting { epochs: 0, learning_rate: 3e-4 }, FineTuneSetting { epochs: 2, learning_rate: 1e-3 }],
        ..ad.clone()
    };
    let rows = run_adaptation(&all, &source, &target, &cfg, &grid, &|_| {}).unwrap();
    assert_eq!(
        rows.iter().map(|r| (r.method, r.fine_tune.map(|s| s.epochs))).collect::<Vec<_>>(),
        [(Method::ZeroShot, None), (Method::FineTune, Some(0)), (Method::FineTune, Some(2))]
    );
    assert_eq!(rows[1].frame_auroc.to_bits(), rows[0].frame_auroc.to_bits(), "zero epochs: the source model");
    let c = cells(&rows);
    assert_eq!(
        c.iter().map(|c| c.label()).collect::<Vec<_>>(),
        ["zero-shot", "fine-tune (0 epochs, lr 0.0003)", "fine-tune (2 epochs, lr 0.001)"]
    );
    // No target session left to test: refused.
    let too_many = AdaptationConfig { ks: vec![6], ..ad };
    assert!(run_adaptation(&all, &source, &target, &cfg, &too_many, &|_| {}).is_err());
}

#[test]
fn repeated_sessions_weigh_more_in_training() {
    let source = sessions(8, "a", 1.0, 3);
    let mut cfg = config(5);
    cfg.validation_share = 0.0;
    cfg.calibrate = false;
    let plain = fit(&source, &cfg, &mut |_| {}).unwrap();
    cfg.repeat_sessions = [("a-01".to_owned(), 3)].into_iter().collect();
    let weighted = fit(&source, &cfg, &mut |_| {}).unwrap();
    // a-01 holds 13 windows at stride 2: two more copies of each.
    assert_eq!(weighted.train_windows, plain.train_windows + 2 * 13);
    assert_eq!(plain.standardiser.fitted_frames, 8 * 40);
    cfg.standardise_sessions = Some(vec!["a-00".into(), "a-03".into()]);
    assert_eq!(fit(&source, &cfg, &mut |_| {}).unwrap().standardiser.fitted_frames, 2 * 40, "fitted on the sessions named only");
    let shares =
        beckon_evaluation::protocol::repeats_for_shares(&[(vec!["src".into()], 770, 0.7), (vec!["t1".into(), "t2".into()], 40, 0.3)]);
    // 770 / 0.7 = 1100 windows per unit share; 0.3 of that is 330 = 40 x 8.25 -> 8.
    assert_eq!(shares.into_iter().collect::<Vec<_>>(), [("t1".to_owned(), 8), ("t2".to_owned(), 8)]);
}

#[test]
fn the_method_to_deploy_must_beat_the_model_in_service_on_trials() {
    use beckon_evaluation::adaptation::{recommended, AdaptationCell};
    use beckon_evaluation::Summary;
    let cell = |k, method, auroc: f64, trials: f64, fe: f64| AdaptationCell {
        k,
        method,
        fine_tune: None,
        frame_auroc: Summary::of(vec![auroc]),
        frame_auroc_gain: Summary::of(vec![0.0]),
        trial_accuracy: Summary::of(vec![trials]),
        false_engagements_per_min: Summary::of(vec![fe]),
        frame_ece: Summary::of(vec![0.1]),
    };
    let cells = vec![
        // k = 4: fine-tuning reads frames better but engages worse: the model in service stays.
        cell(4, Method::ZeroShot, 0.88, 0.89, 0.3),
        cell(4, Method::Joint, 0.91, 0.89, 0.3),
        cell(4, Method::FineTune, 0.93, 0.58, 0.0),
        // k = 8: joint has better trials.
        cell(8, Method::ZeroShot, 0.87, 0.93, 0.0),
        cell(8, Method::Joint, 0.89, 1.00, 0.0),
        cell(8, Method::FineTune, 0.94, 0.73, 0.0),
    ];
    // At k = 4 the tie on trials and false engagements goes to the higher AUROC (joint).
    let chosen = |cells: &[AdaptationCell]| recommended(cells).into_iter().map(|(k, c)| (k, c.method)).collect::<Vec<_>>();
    assert_eq!(chosen(&cells), [(4, Method::Joint), (8, Method::Joint)]);
    let same = vec![cell(2, Method::ZeroShot, 0.8, 0.9, 0.5), cell(2, Method::Joint, 0.8, 0.9, 0.5)];
    assert_eq!(chosen(&same), [(2, Method::ZeroShot)], "a tie keeps the model in service");
}
