//! The real-vs-synthetic discrimination score (paper IV.C, after TimeGAN): a one-layer GRU
//! learns to tell real windows from synthetic ones on 80 % of them and is scored on the other
//! 20 %; D = |0.5 - accuracy| (0 = indistinguishable).

use beckon_features::{WindowBatch, WINDOW_LEN};
use beckon_models::{predict, train, Arch, SplitMix64, TemporalConfig, TrainConfig, RVAE_FRAME, RVAE_WINDOW};
use serde::{Deserialize, Serialize};

pub use crate::folds::{divide_by_groups, SplitBy};
use crate::EvalError;

/// The discrimination result.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Realism {
    /// Test accuracy of the real/synthetic classifier.
    pub accuracy: f64,
    /// |0.5 - accuracy|.
    pub discriminative_score: f64,
    /// Windows of each kind used.
    pub windows_per_class: usize,
}

/// How windows are divided 80 / 20 between the discriminator's training and test sets.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RealismSplit<'a> {
    /// Windows at random, as the paper (after TimeGAN) describes it. With overlapping stride-1
    /// windows, every real test window shares frames with real training windows of its track.
    Windows,
    /// Real windows by group (one group id per real window, e.g. its session): the real test
    /// windows come from groups the discriminator never saw, so recognising a recording does
    /// not count as telling real from synthetic. Synthetic windows are split at random.
    Groups(&'a [usize]),
}

/// Scores `real` against `synthetic` windows (each `[n * 15 * 59]`), using as many of each as the
/// smaller set has. `epochs` trains the discriminator (GRU, hidden 32).
pub fn realism(real: &[f32], synthetic: &[f32], epochs: usize, seed: u64, split: RealismSplit<'_>) -> Result<Realism, EvalError> {
    let per = RVAE_WINDOW;
    let (train_items, test_items) = split_windows(real.len() / per, synthetic.len() / per, split, seed)?;
    let n = (real.len() / per).min(synthetic.len() / per);
    let to_batch = |items: &[(bool, usize)]| {
        let mut b = WindowBatch {
            inputs: Vec::with_capacity(items.len() * per),
            frame_labels: Vec::with_capacity(items.len() * WINDOW_LEN),
            dims: RVAE_FRAME,
        };
        for &(is_real, i) in items {
            let src = if is_real { real } else { synthetic };
            b.inputs.extend_from_slice(&src[i * per..(i + 1) * per]);
            b.frame_labels.extend(std::iter::repeat_n(u8::from(is_real), WINDOW_LEN));
        }
        b
    };
    let (train_b, test_b) = (to_batch(&train_items), to_batch(&test_items));
    let cfg = TemporalConfig::new(Arch::Gru, RVAE_FRAME, 32);
    let t = train(&cfg, &train_b, None, &TrainConfig { epochs, seed, ..TrainConfig::default() }, &mut |_| {})?;
    let p = predict(&t.model, &test_b);
    let correct =
        (0..test_b.len()).filter(|&w| (p[w * WINDOW_LEN + WINDOW_LEN - 1] > 0.5) == (test_b.frame_labels[w * WINDOW_LEN] == 1)).count();
    let accuracy = correct as f64 / test_b.len().max(1) as f64;
    Ok(Realism { accuracy, discriminative_score: (0.5 - accuracy).abs(), windows_per_class: n })
}

/// Discriminator inputs: `(is_real, window index)`.
pub type Items = Vec<(bool, usize)>;

/// The discriminator's training and test items, `(is_real, window index)`: as many real as
/// synthetic windows (the smaller count), divided 80 / 20 as `split` says, seeded.
pub fn split_windows(n_real: usize, n_synthetic: usize, split: RealismSplit<'_>, seed: u64) -> Result<(Items, Items), EvalError> {
    let n = n_real.min(n_synthetic);
    let mut rng = SplitMix64::new(seed);
    let mut pick = |total: usize| {
        let mut idx: Vec<usize> = (0..total).collect();
        rng.shuffle(&mut idx);
        idx.truncate(n);
        idx
    };
    let real_idx = pick(n_real);
    let synth_idx = pick(n_synthetic);
    Ok(match split {
        RealismSplit::Windows => {
            let mut items: Items = real_idx.iter().map(|&i| (true, i)).chain(synth_idx.iter().map(|&i| (false, i))).collect();
            rng.shuffle(&mut items);
            let cut = items.len() * 4 / 5;
            let test = items.split_off(cut);
            (items, test)
        }
        RealismSplit::Groups(groups) => {
            if groups.len() != n_real {
                return Err(EvalError::Realism(format!("{} group ids for {n_real} real windows", groups.len())));
            }
            let (train_idx, test_idx) = divide_by_groups(&real_idx, groups, &mut rng);
            let (mut train, mut test): (Items, Items) =
                (train_idx.iter().map(|&i| (true, i)).collect(), test_idx.iter().map(|&i| (true, i)).collect());
            let k = test.len().min(synth_idx.len());
            test.extend(synth_idx[..k].iter().map(|&i| (false, i)));
            train.extend(synth_idx[k..].iter().map(|&i| (false, i)));
            rng.shuffle(&mut train);
            rng.shuffle(&mut test);
            (train, test)
        }
    })
}

/// Where synthetic latents come from in a realism experiment.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LatentSource {
    /// h ~ N(0, I), as the paper samples.
    Prior,
    /// h ~ a full-covariance Gaussian fitted to the real windows' posterior means.
    Fitted,
    /// h = the posterior mean of each real window (reconstructions: the decoder's upper bound).
    Posterior,
}

/// A part of every window blanked before the discriminator sees it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum WindowPart {
    /// The 7 emotion values.
    Emotion,
    /// The 17 keypoint confidences.
    Confidence,
    /// The 34 keypoint coordinates.
    Coordinates,
}

/// One realism experiment (`beckon rvae realism`).
#[derive(Debug, Clone, PartialEq)]
pub struct RealismExperiment {
    /// Discriminator epochs.
    pub epochs: usize,
    /// Points per class in the t-SNE plot.
    pub tsne_points: usize,
    /// Seed of sampling, split, discriminator and t-SNE.
    pub seed: u64,
    /// Parts blanked in every window.
    pub blank: Vec<WindowPart>,
    /// Add the decoder's one-step-ahead residual noise to synthetic pose.
    pub observation_noise: bool,
    /// Where synthetic latents come from.
    pub latent: LatentSource,
    /// How the split divides real windows.
    pub split: SplitBy,
    /// Calibration: real tracks of even index against those of odd index (no synthetic windows).
    pub real_halves: bool,
    /// Draw synthetic windows through the observation model (beyond the paper), with these
    /// parts drawn; fitted on the real windows and their reconstructions.
    pub sampler: Option<beckon_models::rvae_sampler::SamplerParts>,
    /// Repeats of TimeGAN's benchmark scores on the same windows (0: not computed).
    pub timegan_repeats: usize,
    /// The dataset (for the report).
    pub data: String,
    /// The RVAE file (for the report).
    pub model: String,
}

/// The discriminator as `realism.json` describes it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DiscriminatorFacts {
    /// Always `gru`.
    pub arch: &'static str,
    /// Hidden size.
    pub hidden: usize,
    /// Epochs.
    pub epochs: usize,
    /// Always `80/20`.
    pub split: &'static str,
    /// `windows` or `sessions`.
    pub split_by: SplitBy,
}

/// `realism.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RealismReport {
    /// The score.
    #[serde(flatten)]
    pub realism: Realism,
    /// The discriminator.
    pub discriminator: DiscriminatorFacts,
    /// Parts blanked.
    pub blanked: Vec<WindowPart>,
    /// The per-value residual sd added as observation noise, when on.
    pub observation_noise_sd: Option<Vec<f32>>,
    /// Where latents came from.
    pub latent: LatentSource,
    /// Whether this was the real-halves calibration.
    pub real_halves: bool,
    /// The observation model's parts drawn, when on.
    pub sampler: Option<beckon_models::rvae_sampler::SamplerParts>,
    /// Summary checks of the real windows and of the synthetic ones (before blanking).
    pub summary: WindowSummaries,
    /// TimeGAN's benchmark scores on the same windows, when asked for.
    pub timegan: Option<crate::timegan::TimeganScores>,
    /// The dataset.
    pub data: String,
    /// The RVAE file.
    pub model: String,
    /// Seed.
    pub seed: u64,
    /// Where it ran.
    pub machine: beckon_core::Machine,
    /// t-SNE coordinates per class `(label, [x, y] per window)`, for the plot.
    #[serde(skip)]
    pub tsne: Vec<(String, Vec<[f64; 2]>)>,
}

/// The summary checks of both classes.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct WindowSummaries {
    /// Of the real windows.
    pub real: beckon_models::rvae_sampler::WindowSummary,
    /// Of the synthetic (or second real) windows.
    pub synthetic: beckon_models::rvae_sampler::WindowSummary,
}

/// Zeroes the chosen parts of `[n * 15 * 59]` windows.
pub fn blank(windows: &mut [f32], parts: &[WindowPart]) {
    const EMOTION_START: usize = beckon_features::POSE_DIMS;
    for f in windows.chunks_exact_mut(RVAE_FRAME) {
        for part in parts {
            match part {
                WindowPart::Emotion => f[EMOTION_START..EMOTION_START + beckon_core::EMOTIONS].iter_mut().for_each(|v| *v = 0.0),
                WindowPart::Confidence => (0..beckon_core::KEYPOINTS).for_each(|k| f[3 * k + 2] = 0.0),
                WindowPart::Coordinates => (0..beckon_core::KEYPOINTS).for_each(|k| {
                    f[3 * k] = 0.0;
                    f[3 * k + 1] = 0.0;
                }),
            }
        }
    }
}

/// Synthetic windows from `latent`, as many as there are `real` ones.
pub fn synthetic_windows(rvae: &beckon_models::Rvae, real: &[f32], latent: LatentSource, seed: u64) -> Result<Vec<f32>, EvalError> {
    use beckon_models::rvae_train::{decode_latents, posterior_means, LatentGaussian};
    let n = real.len() / (RVAE_WINDOW);
    Ok(match latent {
        LatentSource::Prior => beckon_models::sample_windows(rvae, n, seed),
        LatentSource::Posterior => beckon_models::rvae_train::reconstructions(rvae, real),
        LatentSource::Fitted => {
            let g = LatentGaussian::fit(&posterior_means(rvae, real), rvae.d_latent())
                .ok_or_else(|| EvalError::Realism("posterior means do not fit a Gaussian".into()))?;
            decode_latents(rvae, &g.sample(n, seed))
        }
    })
}

/// The session index of each window.
pub fn session_groups(seqs: &[beckon_features::TrackSequence], wins: &[beckon_features::WindowRef]) -> Vec<usize> {
    let mut ids: Vec<&str> = seqs.iter().map(|s| s.session.as_str()).collect();
    ids.sort_unstable();
    ids.dedup();
    wins.iter().map(|w| ids.binary_search(&seqs[w.sequence].session.as_str()).unwrap_or(0)).collect()
}

/// `real` windows of even-index tracks, of odd-index tracks, and the groups of the even ones.
fn real_halves_of(real: &[f32], wins: &[beckon_features::WindowRef], groups: &[usize]) -> (Vec<f32>, Vec<f32>, Vec<usize>) {
    let per = RVAE_WINDOW;
    let (mut even, mut odd, mut even_groups) = (Vec::new(), Vec::new(), Vec::new());
    for (i, (w, win)) in wins.iter().zip(real.chunks_exact(per)).enumerate() {
        if w.sequence % 2 == 0 {
            even.extend_from_slice(win);
            even_groups.push(groups[i]);
        } else {
            odd.extend_from_slice(win);
        }
    }
    (even, odd, even_groups)
}

/// Runs one realism experiment on the stride-1 windows of `seqs`, standardised as the RVAE's
/// training windows were (`standardiser`), and a t-SNE of an equal random subset of each class.
pub fn run_experiment(
    seqs: &[beckon_features::TrackSequence],
    standardiser: &beckon_features::Standardiser,
    rvae: &beckon_models::Rvae,
    x: &RealismExperiment,
) -> Result<RealismReport, EvalError> {
    if x.real_halves && x.split == SplitBy::Sessions {
        return Err(EvalError::Realism(
            "--real-halves with --split sessions would split only one half by session; use --split windows".into(),
        ));
    }
    if x.real_halves && (x.observation_noise || x.latent != LatentSource::Prior || x.sampler.is_some()) {
        return Err(EvalError::Realism(
            "--real-halves scores real against real: it takes no --latent, --observation-noise or --sampler".into(),
        ));
    }
    if x.observation_noise && x.sampler.is_some() {
        return Err(EvalError::Realism("--observation-noise and --sampler are two noise models: choose one".into()));
    }
    let real_windows = beckon_features::windows(seqs, 1);
    let mut real =
        beckon_models::rvae_windows(&beckon_features::batch(seqs, &real_windows, standardiser, beckon_features::FeatureSet::Multimodal))?;
    let mut groups = session_groups(seqs, &real_windows);
    let mut synth = if x.real_halves {
        let (even, odd, even_groups) = real_halves_of(&real, &real_windows, &groups);
        (real, groups) = (even, even_groups);
        odd
    } else {
        synthetic_windows(rvae, &real, x.latent, x.seed)?
    };
    let noise_sd = x.observation_noise.then(|| beckon_models::rvae_train::residual_sd(rvae, &real));
    if let Some(sd) = &noise_sd {
        beckon_models::rvae_train::add_observation_noise(&mut synth, sd, x.seed);
    }
    if let Some(parts) = x.sampler {
        let reconstructed = synthetic_windows(rvae, &real, LatentSource::Posterior, x.seed)?;
        let sampler = beckon_models::rvae_sampler::ObservationSampler::fit(&real, &reconstructed, parts)
            .ok_or_else(|| EvalError::Realism("no real windows to fit the observation model on".into()))?;
        sampler.apply(&mut synth, x.seed);
    }
    let summary = WindowSummaries {
        real: beckon_models::rvae_sampler::WindowSummary::of(&real),
        synthetic: beckon_models::rvae_sampler::WindowSummary::of(&synth),
    };
    let per = RVAE_WINDOW;
    let n_real = (real.len() / per).min(synth.len() / per);
    blank(&mut real, &x.blank);
    blank(&mut synth, &x.blank);
    let split = match x.split {
        SplitBy::Windows => RealismSplit::Windows,
        SplitBy::Sessions => RealismSplit::Groups(&groups),
    };
    let r = realism(&real, &synth, x.epochs, x.seed, split)?;
    let timegan = match x.timegan_repeats {
        0 => None,
        repeats => Some(crate::timegan::timegan_scores(&real, &synth, &groups, x.split, repeats, x.seed, None)?),
    };
    // t-SNE of flattened windows, an equal random subset of each.
    let k = x.tsne_points.min(n_real);
    let mut rng = SplitMix64::new(x.seed);
    let mut idx: Vec<usize> = (0..n_real).collect();
    rng.shuffle(&mut idx);
    let mut pts = Vec::with_capacity(2 * k * per);
    for &i in &idx[..k] {
        pts.extend_from_slice(&real[i * per..(i + 1) * per]);
    }
    pts.extend_from_slice(&synth[..k * per]);
    let y = crate::tsne::tsne(&pts, per, &crate::tsne::TsneConfig { seed: x.seed, ..Default::default() });
    let (a, b) = if x.real_halves { ("real, even tracks", "real, odd tracks") } else { ("real", "synthetic") };
    Ok(RealismReport {
        realism: r,
        discriminator: DiscriminatorFacts { arch: "gru", hidden: 32, epochs: x.epochs, split: "80/20", split_by: x.split },
        blanked: x.blank.clone(),
        observation_noise_sd: noise_sd,
        latent: x.latent,
        real_halves: x.real_halves,
        sampler: x.sampler,
        summary,
        timegan,
        data: x.data.clone(),
        model: x.model.clone(),
        seed: x.seed,
        machine: beckon_core::Machine::this(1),
        tsne: vec![(a.into(), y[..k].to_vec()), (b.into(), y[k..].to_vec())],
    })
}
