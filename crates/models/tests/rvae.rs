//! MINT-RVAE: the loss terms by hand, the schedules, training, sampling, rebalancing, files.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use beckon_features::{FeatureSet, WindowBatch, MULTIMODAL_DIMS, WINDOW_LEN};
use beckon_models::rvae::{reconstruction_terms, Decoded};
use beckon_models::rvae_sampler::{ObservationSampler, SamplerParts};
use beckon_models::rvae_train::{decode_latents, posterior_means, reconstructions, LatentGaussian};
use beckon_models::{
    load_rvae, rebalance, sample_windows, save_rvae, train_rvae, RvaeConfig, RvaeHeader, RvaeTrainConfig, SplitMix64, RVAE_FRAME,
    RVAE_WINDOW,
};
use burn::tensor::{Device, Tensor, TensorData};

fn t3(v: Vec<f32>, shape: [usize; 3]) -> Tensor<3> {
    Tensor::from_data(TensorData::new(v, shape), &Device::flex())
}

fn scalar(t: Tensor<1>) -> f64 {
    f64::from(t.into_scalar::<f32>())
}

#[test]
fn loss_terms_by_hand() {
    // One frame. Truth: every keypoint at (0, 0) with confidence 0.5; emotion all "angry";
    // label 1. Prediction: keypoint 0 off by (0.3, 0.4) (norm 0.5, Huber 0.125), keypoint 1 off
    // by (3, 4) (norm 5, Huber 4.5); confidences right; uniform emotion; label logit 0.
    let mut truth = vec![0f32; RVAE_FRAME];
    let mut pose = vec![0f32; 51];
    for k in 0..17 {
        truth[3 * k + 2] = 0.5;
        pose[3 * k + 2] = 0.5;
    }
    truth[51] = 1.0;
    truth[58] = 1.0;
    pose[0] = 0.3;
    pose[1] = 0.4;
    pose[3] = 3.0;
    pose[4] = 4.0;
    let d = Decoded {
        pose: t3(pose, [1, 1, 51]),
        emotion_logits: t3(vec![0.0; 7], [1, 1, 7]),
        label_logits: t3(vec![0.0], [1, 1, 1]),
        face_logits: None,
        step_kl: None,
    };
    let (p, e, i) = reconstruction_terms(&d, &t3(truth, [1, 1, RVAE_FRAME]));
    // Pose: 0.8 x (0.125 + 4.5) x (0.5 + 0.1) + 0.2 x 0 = 2.22.
    assert!((scalar(p) - 2.22).abs() < 1e-4);
    // KL(one-hot || uniform over 7) = ln 7.
    assert!((scalar(e) - 7f64.ln()).abs() < 1e-5);
    // BCE(1, sigmoid(0)) = ln 2.
    assert!((scalar(i) - 2f64.ln()).abs() < 1e-6);
}

#[test]
fn schedules_follow_the_paper() {
    let paper = RvaeTrainConfig::paper(1);
    assert_eq!((paper.epochs, paper.loss.warmup_epochs), (700, 5000.0));
    // With 700 epochs the warm-up never completes: eta ends at 0.8 x 700 / 5000.
    assert!((paper.loss.eta(700) - 0.112).abs() < 1e-12);
    let scaled = RvaeTrainConfig::scaled(140, 1);
    assert!((scaled.loss.warmup_epochs - 1000.0).abs() < 1e-9);
    assert!((scaled.loss.eta(140) - paper.loss.eta(700)).abs() < 1e-12, "same end point, scaled");
    // The step latents' KL weight is full after a quarter of the epochs in either preset.
    assert_eq!((paper.loss.step_warmup_epochs, scaled.loss.step_warmup_epochs), (175.0, 35.0));
    assert!((paper.loss.beta(175) - 1.0).abs() < 1e-12 && paper.loss.beta(87) < 0.5);
    assert_eq!(scaled.teacher_forcing(1), 1.0);
    assert_eq!(scaled.teacher_forcing(140), 0.0);
    assert!((scaled.teacher_forcing(70) - (1.0 - 69.0 / 139.0)).abs() < 1e-12);
}

/// Toy windows: standardised-looking frames, labels all `positive`.
fn toy(n: usize, positive: bool, seed: u64) -> Vec<f32> {
    let mut rng = SplitMix64::new(seed);
    let mut out = Vec::with_capacity(n * RVAE_WINDOW);
    for _ in 0..n * WINDOW_LEN {
        for k in 0..51 {
            out.push(if k % 3 == 2 { 0.9 } else { rng.below(200) as f32 / 100.0 - 1.0 });
        }
        let mut e = [0.02f32; 7];
        e[6] = 0.88;
        out.extend_from_slice(&e);
        out.push(f32::from(u8::from(positive)));
    }
    out
}

#[test]
fn training_lowers_the_loss_and_samples_are_well_formed() {
    let data = toy(64, true, 1);
    let (model, history) = train_rvae(&RvaeConfig::new(), &data, &RvaeTrainConfig::scaled(6, 3), &mut |_| {}).unwrap();
    assert_eq!(history.len(), 6);
    assert!(history[5].total < history[0].total, "{:?}", history.iter().map(|e| e.total).collect::<Vec<_>>());
    let w = sample_windows(&model, 5, 9);
    assert_eq!(w.len(), 5 * RVAE_WINDOW);
    for f in w.chunks_exact(RVAE_FRAME) {
        let emo: f32 = f[51..58].iter().sum();
        assert!((emo - 1.0).abs() < 1e-4);
        assert!(f[58] == 0.0 || f[58] == 1.0);
        assert!((0..17).all(|k| (0.0..=1.0).contains(&f[3 * k + 2])));
    }
    assert_eq!(w, sample_windows(&model, 5, 9), "seeded sampling repeats");

    // Rebalancing with a model of all-intent windows lifts a 0 % intent set to the target.
    let real =
        WindowBatch { inputs: vec![0.0; 20 * WINDOW_LEN * MULTIMODAL_DIMS], frame_labels: vec![0; 20 * WINDOW_LEN], dims: MULTIMODAL_DIMS };
    let (aug, info) = rebalance(&real, FeatureSet::Multimodal, &model, None, 0.5, 4, 5000);
    assert_eq!(info.share_before, 0.0);
    assert!(info.share_after >= 0.5, "{info:?}");
    assert_eq!(aug.len(), 20 + info.added_windows);
    assert_eq!(&aug.inputs[..real.inputs.len()], &real.inputs[..], "real windows untouched");
    // Drawn through an observation model fitted on the toy windows and their reconstructions,
    // the added windows move as real ones do: frame to frame more than the decoder's smooth
    // means, and not as they were drawn without it.
    let reconstructed = decode_latents(&model, &posterior_means(&model, &data));
    let sampler = ObservationSampler::fit(&data, &reconstructed, SamplerParts::ALL).unwrap();
    let (drawn, drawn_info) = rebalance(&real, FeatureSet::Multimodal, &model, Some(&sampler), 0.5, 4, 5000);
    assert!(drawn_info.share_after >= 0.5, "{drawn_info:?}");
    let added = |b: &WindowBatch| b.inputs[real.inputs.len()..].to_vec();
    assert_ne!(added(&drawn), added(&aug));
    let step = |v: &[f32]| {
        let d = MULTIMODAL_DIMS;
        let (mut sum, mut n) = (0f64, 0usize);
        for w in v.chunks_exact(WINDOW_LEN * d) {
            for t in 1..WINDOW_LEN {
                for k in 0..17 {
                    sum += f64::from((w[t * d + 3 * k] - w[(t - 1) * d + 3 * k]).abs());
                    n += 1;
                }
            }
        }
        sum / n.max(1) as f64
    };
    assert!(step(&added(&drawn)) > 1.5 * step(&added(&aug)), "{} against {}", step(&added(&drawn)), step(&added(&aug)));

    // Saved and loaded, the model draws the same windows.
    let path = std::env::temp_dir().join(format!("beckon-rvae-{}.rvae", std::process::id()));
    let st = beckon_features::Standardiser { mean: vec![0.0; 34], sd: vec![1.0; 34], fitted_frames: 1, mask_below: None };
    let header = RvaeHeader {
        model: RvaeConfig::new(),
        standardiser: st,
        feature_layout: beckon_models::checkpoint::FEATURE_LAYOUT_V1.into(),
        training: serde_json::Value::Null,
    };
    save_rvae(&path, &header, &model).unwrap();
    let (h2, m2) = load_rvae(&path).unwrap();
    assert_eq!(h2, header);
    assert_eq!(sample_windows(&m2, 5, 9), w);
    std::fs::remove_file(path).unwrap();
}

#[test]
fn the_face_head_learns_when_faces_are_missing() {
    // Toy windows whose second half of frames has no face (all-zero emotion, as the release
    // marks it): with the face head, samples have such frames; without it they never can.
    let mut data = toy(64, true, 5);
    for (f, frame) in data.chunks_exact_mut(RVAE_FRAME).enumerate() {
        if f % WINDOW_LEN >= WINDOW_LEN / 2 {
            frame[51..58].iter_mut().for_each(|v| *v = 0.0);
        }
    }
    let no_face = |w: &[f32]| w.chunks_exact(RVAE_FRAME).filter(|f| f[51..58].iter().sum::<f32>() == 0.0).count();
    let cfg = RvaeConfig::new().with_face_head(true);
    let (model, history) = train_rvae(&cfg, &data, &RvaeTrainConfig::scaled(12, 3), &mut |_| {}).unwrap();
    assert!(history.last().unwrap().face < history[0].face, "face BCE falls: {:?}", history.iter().map(|e| e.face).collect::<Vec<_>>());
    let w = sample_windows(&model, 20, 9);
    let frames = 20 * WINDOW_LEN;
    let missing = no_face(&w);
    assert!(missing > frames / 4 && missing < frames, "{missing} of {frames} sampled frames without a face");
    // Frames that have a face still carry a distribution.
    for f in w.chunks_exact(RVAE_FRAME).filter(|f| f[51..58].iter().sum::<f32>() > 0.0) {
        assert!((f[51..58].iter().sum::<f32>() - 1.0).abs() < 1e-4);
    }
    let (plain, _) = train_rvae(&RvaeConfig::new(), &data, &RvaeTrainConfig::scaled(2, 3), &mut |_| {}).unwrap();
    assert_eq!(no_face(&sample_windows(&plain, 20, 9)), 0);
}

#[test]
fn headers_written_before_the_face_head_and_step_latents_still_load() {
    let st = beckon_features::Standardiser { mean: vec![0.0; 34], sd: vec![1.0; 34], fitted_frames: 1, mask_below: None };
    let header = RvaeHeader { model: RvaeConfig::new(), standardiser: st, feature_layout: "x".into(), training: serde_json::Value::Null };
    let mut v = serde_json::to_value(&header).unwrap();
    assert_eq!(v["model"]["face_head"], false);
    v["model"].as_object_mut().unwrap().remove("face_head");
    v["model"].as_object_mut().unwrap().remove("d_step_latent");
    let old: RvaeHeader = serde_json::from_value(v).unwrap();
    assert!(!old.model.face_head);
    assert_eq!(old.model.d_step_latent, 0, "no step latents");
    assert_eq!(old, header);
}

#[test]
fn the_latent_gaussian_recovers_a_known_covariance() {
    // Points x = A z with A = [[2, 0], [1, 0.5]] and z ~ N(0, I): covariance A A^T =
    // [[4, 2], [2, 1.25]], Cholesky factor A itself.
    let g0 = LatentGaussian { mean: vec![1.0, -1.0], cholesky: vec![2.0, 0.0, 1.0, 0.5] };
    let points = g0.sample(40_000, 7);
    let g = LatentGaussian::fit(&points, 2).unwrap();
    for (got, want) in g.mean.iter().zip(&g0.mean) {
        assert!((got - want).abs() < 0.03, "mean {:?}", g.mean);
    }
    for (got, want) in g.cholesky.iter().zip(&g0.cholesky) {
        assert!((got - want).abs() < 0.03, "cholesky {:?}", g.cholesky);
    }
    assert_eq!(points, g0.sample(40_000, 7), "seeded");
    assert!(LatentGaussian::fit(&[1.0, 2.0], 2).is_none(), "one point has no covariance");
}

#[test]
fn posterior_means_decode_closer_to_their_windows_than_prior_draws() {
    // Two kinds of toy window, all coordinates at -1 or all at +1: a window's own posterior mean
    // must decode nearer to it than an arbitrary prior draw does.
    let mut data = toy(64, true, 2);
    for (w, win) in data.chunks_exact_mut(RVAE_WINDOW).enumerate() {
        let c = if w % 2 == 0 { -1.0 } else { 1.0 };
        for f in win.chunks_exact_mut(RVAE_FRAME) {
            (0..17).for_each(|k| {
                f[3 * k] = c;
                f[3 * k + 1] = c;
            });
        }
    }
    let (model, _) = train_rvae(&RvaeConfig::new(), &data, &RvaeTrainConfig::scaled(30, 3), &mut |_| {}).unwrap();
    let means = posterior_means(&model, &data);
    assert_eq!(means.len(), 64 * model.d_latent());
    let recon = decode_latents(&model, &means);
    assert_eq!(reconstructions(&model, &data), recon, "the paper's decoder reconstructs from the posterior means alone");
    let prior = sample_windows(&model, 64, 1);
    let err = |w: &[f32]| -> f64 {
        w.chunks_exact(RVAE_FRAME)
            .zip(data.chunks_exact(RVAE_FRAME))
            .map(|(a, b)| (0..17).map(|k| f64::from((a[3 * k] - b[3 * k]).abs())).sum::<f64>())
            .sum()
    };
    assert!(err(&recon) < 0.5 * err(&prior), "reconstruction {} vs prior {}", err(&recon), err(&prior));
}

#[test]
fn step_latents_draw_motion_that_the_papers_decoder_averages_away() {
    // Toy windows whose keypoints all move together in a random walk from a random start (a body
    // moving as one, steps of sd 0.15): the paper's decoder, deterministic given h, returns a
    // smooth conditional mean; with a latent per step the draws move frame to frame as the walk
    // does.
    let mut rng = SplitMix64::new(4);
    let mut data = toy(96, true, 6);
    for win in data.chunks_exact_mut(RVAE_WINDOW) {
        let (mut u, mut v) = (rng.normal() as f32, rng.normal() as f32);
        for f in win.chunks_exact_mut(RVAE_FRAME) {
            u += 0.15 * rng.normal() as f32;
            v += 0.15 * rng.normal() as f32;
            for k in 0..17 {
                f[3 * k] = u + 0.1 * k as f32;
                f[3 * k + 1] = v - 0.05 * k as f32;
            }
        }
    }
    // Median over windows and frames of |mean u step| across keypoints.
    let step = |w: &[f32]| {
        let mut steps: Vec<f32> = Vec::new();
        for win in w.chunks_exact(RVAE_WINDOW) {
            let u = |t: usize| (0..17).map(|k| win[t * RVAE_FRAME + 3 * k]).sum::<f32>() / 17.0;
            steps.extend((1..WINDOW_LEN).map(|t| (u(t) - u(t - 1)).abs()));
        }
        steps.sort_by(f32::total_cmp);
        steps[steps.len() / 2]
    };
    let tc = RvaeTrainConfig::scaled(40, 3);
    let (paper, _) = train_rvae(&RvaeConfig::new(), &data, &tc, &mut |_| {}).unwrap();
    let (vrnn, history) = train_rvae(&RvaeConfig::new().with_d_step_latent(4), &data, &tc, &mut |_| {}).unwrap();
    assert!(history.iter().all(|e| e.step_kl > 0.0), "the step KL is reported");
    let (real, means, drawn) = (step(&data), step(&sample_windows(&paper, 96, 1)), step(&sample_windows(&vrnn, 96, 1)));
    assert!(drawn > 2.0 * means, "step latents {drawn} against the paper's decoder {means} (real {real})");
    assert!(drawn > 0.5 * real && drawn < 2.0 * real, "step latents {drawn} against real {real}");
    assert_ne!(sample_windows(&vrnn, 4, 1), sample_windows(&vrnn, 4, 2), "draws differ by seed");
}
