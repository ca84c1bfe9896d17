//! `beckon rvae`: train MINT-RVAE, sample from it, and score its realism.

use std::path::PathBuf;

use anyhow::{Context, Result};
use beckon_evaluation::{plots, realism, tsne};
use beckon_features::{batch, track_sequences, windows, FeatureSet, Standardiser, TrackSequence, WindowRef, FRAME_DIMS, WINDOW_LEN};
use beckon_models::checkpoint::FEATURE_LAYOUT;
use beckon_models::{load_rvae, rvae_windows, sample_windows, save_rvae, train_rvae, RvaeHeader, SplitMix64, RVAE_FRAME};
use clap::Subcommand;

use super::data::load;
use super::model_args::RvaeArgs;
use crate::progress;

#[derive(Debug, Subcommand)]
pub enum RvaeCommand {
    /// Fit MINT-RVAE on every window of a labelled dataset and save it.
    Train {
        /// Labelled dataset folder.
        #[arg(long)]
        data: PathBuf,
        /// RVAE file to write (atomically).
        #[arg(long)]
        out: PathBuf,
        /// Step between training windows.
        #[arg(long, default_value_t = 5)]
        stride: usize,
        /// Seed.
        #[arg(long, default_value_t = 42)]
        seed: u64,
        /// Worker threads.
        #[arg(long, default_value_t = 1)]
        threads: usize,
        #[command(flatten)]
        rvae: RvaeArgs,
    },
    /// Draw windows from the prior and write them as JSON lines.
    ///
    /// One line per window: `{"window":i,"frames":[{"pose_standardised":[51],
    /// "pose_in_box":[51],"emotion":[7],"label":0|1}, ... 15]}`; `pose_in_box` undoes the
    /// standardiser (u, v normalised in the person box as in eq. 1; confidences as generated).
    Sample {
        /// RVAE file from `beckon rvae train`.
        #[arg(long)]
        model: PathBuf,
        /// Windows to draw.
        #[arg(long, default_value_t = 100)]
        n: usize,
        /// Output file (.jsonl), written atomically.
        #[arg(long)]
        out: PathBuf,
        /// Seed.
        #[arg(long, default_value_t = 42)]
        seed: u64,
    },
    /// Real vs synthetic: a GRU discriminator's accuracy, D = |0.5 - accuracy|, and a t-SNE plot.
    Realism {
        /// Labelled dataset folder (the real windows, standardised as the RVAE's were).
        #[arg(long)]
        data: PathBuf,
        /// RVAE file.
        #[arg(long)]
        model: PathBuf,
        /// Folder for realism.json and tsne.png.
        #[arg(long)]
        out: PathBuf,
        /// Discriminator epochs.
        #[arg(long, default_value_t = 30)]
        epochs: usize,
        /// Points per class in the t-SNE plot.
        #[arg(long, default_value_t = 400)]
        tsne_points: usize,
        /// Seed.
        #[arg(long, default_value_t = 42)]
        seed: u64,
        /// Print JSON only.
        #[arg(long)]
        json: bool,
        /// Diagnostic: blank these parts of every window (real and synthetic) before the
        /// discriminator sees them, to find what gives synthetic windows away.
        #[arg(long, value_delimiter = ',')]
        blank: Vec<BlankArg>,
        /// Experiment: sample pose from the likelihood rather than its mean — add Gaussian
        /// noise with the decoder's one-step-ahead residual sd per pose value, fitted on the real
        /// windows (which the RVAE was trained on).
        #[arg(long)]
        observation_noise: bool,
        /// Where synthetic latents come from: the paper's N(0, I), a Gaussian fitted to the
        /// real windows' posterior means, or those means themselves (reconstructions: not a
        /// generator, the decoder's upper bound).
        #[arg(long, value_enum, default_value_t = LatentArg::Prior)]
        latent: LatentArg,
        /// How the discriminator's 80 / 20 split divides the windows.
        #[arg(long, value_enum, default_value_t = SplitArg::Windows)]
        split: SplitArg,
        /// Calibration, no synthetic windows: score the real tracks of even index against those
        /// of odd index — how far apart two sets of real recordings already look to this
        /// discriminator.
        #[arg(long)]
        real_halves: bool,
    },
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum SplitArg {
    /// Windows at random, as the paper describes it: overlapping stride-1 windows of one track
    /// land on both sides, so recognising a recording already looks like telling real apart.
    Windows,
    /// Real windows by session: real test windows come from recordings the discriminator never
    /// saw (synthetic windows at random).
    Sessions,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum LatentArg {
    /// h ~ N(0, I), as the paper samples.
    Prior,
    /// h ~ a full-covariance Gaussian fitted to the real windows' posterior means.
    Fitted,
    /// h = the posterior mean of each real window (reconstruction).
    Posterior,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum BlankArg {
    /// The 7 emotion values.
    Emotion,
    /// The 17 keypoint confidences.
    Confidence,
    /// The 34 keypoint coordinates.
    Coordinates,
}

/// Zeroes the chosen parts of `[n * 15 * 59]` windows.
fn blank(windows: &mut [f32], parts: &[BlankArg]) {
    for f in windows.chunks_exact_mut(RVAE_FRAME) {
        for part in parts {
            match part {
                BlankArg::Emotion => f[51..58].iter_mut().for_each(|v| *v = 0.0),
                BlankArg::Confidence => (0..17).for_each(|k| f[3 * k + 2] = 0.0),
                BlankArg::Coordinates => (0..17).for_each(|k| {
                    f[3 * k] = 0.0;
                    f[3 * k + 1] = 0.0;
                }),
            }
        }
    }
}

/// Synthetic windows as `--latent` says, as many as there are `real` ones.
fn synthetic_windows(rvae: &beckon_models::Rvae, real: &[f32], latent: LatentArg, seed: u64) -> Result<Vec<f32>> {
    use beckon_models::rvae_train::{decode_latents, posterior_means, LatentGaussian};
    let n = real.len() / (WINDOW_LEN * RVAE_FRAME);
    Ok(match latent {
        LatentArg::Prior => sample_windows(rvae, n, seed),
        LatentArg::Posterior => decode_latents(rvae, &posterior_means(rvae, real)),
        LatentArg::Fitted => {
            let g = LatentGaussian::fit(&posterior_means(rvae, real), rvae.d_latent()).context("posterior means do not fit a Gaussian")?;
            decode_latents(rvae, &g.sample(n, seed))
        }
    })
}

/// The session index of each window.
fn session_groups(seqs: &[TrackSequence], wins: &[WindowRef]) -> Vec<usize> {
    let mut ids: Vec<&str> = seqs.iter().map(|s| s.session.as_str()).collect();
    ids.sort_unstable();
    ids.dedup();
    wins.iter().map(|w| ids.binary_search(&seqs[w.sequence].session.as_str()).unwrap_or(0)).collect()
}

/// `real` windows of even-index tracks, of odd-index tracks, and the groups of the even ones.
fn real_halves_of(real: &[f32], wins: &[WindowRef], groups: &[usize]) -> (Vec<f32>, Vec<f32>, Vec<usize>) {
    let per = WINDOW_LEN * RVAE_FRAME;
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

pub fn run(cmd: RvaeCommand) -> Result<()> {
    match cmd {
        RvaeCommand::Train { data, out, stride, seed, threads, rvae } => {
            beckon_models::set_threads(threads);
            let (_, sessions) = load(&data)?;
            let seqs = track_sequences(&sessions).with_context(|| format!("{}: the RVAE needs labelled data", data.display()))?;
            let st = Standardiser::fit(seqs.iter().flat_map(|s| &s.features))?;
            let b = batch(&seqs, &windows(&seqs, stride), &st, FeatureSet::Multimodal);
            let tc = rvae.train_config(seed);
            let cfg = rvae.model_config();
            let pb = progress::bar(tc.epochs, "epochs");
            let (model, history) = train_rvae(&cfg, &rvae_windows(&b)?, &tc, &mut |e| {
                pb.set_position(e.epoch as u64);
                pb.set_message(format!("loss {:.3}", e.total));
            })?;
            pb.finish_and_clear();
            let last = history.last().cloned();
            let header = RvaeHeader {
                model: cfg,
                standardiser: st,
                feature_layout: FEATURE_LAYOUT.to_owned(),
                training: serde_json::json!({"data": data.display().to_string(), "windows": b.len(), "stride": stride, "settings": tc, "final": last,
                    "seconds": history.iter().map(|e| e.seconds).sum::<f64>()}),
            };
            save_rvae(&out, &header, &model)?;
            eprintln!("wrote {} (RVAE on {} windows, {} epochs)", out.display(), b.len(), history.len());
            Ok(())
        }
        RvaeCommand::Sample { model, n, out, seed } => {
            let (header, rvae) = load_rvae(&model)?;
            let w = sample_windows(&rvae, n, seed);
            beckon_dataset::io::write_atomic(&out, |f| {
                for (i, win) in w.chunks_exact(WINDOW_LEN * RVAE_FRAME).enumerate() {
                    let frames: Vec<serde_json::Value> = win
                        .chunks_exact(RVAE_FRAME)
                        .map(|z| {
                            let mut v = [0f32; FRAME_DIMS];
                            v.copy_from_slice(&z[..FRAME_DIMS]);
                            let standardised = v[..51].to_vec();
                            header.standardiser.invert(&mut v);
                            serde_json::json!({"pose_standardised": standardised, "pose_in_box": &v[..51], "emotion": &v[51..58], "label": z[58] as u8})
                        })
                        .collect();
                    serde_json::to_writer(&mut *f, &serde_json::json!({"window": i, "frames": frames}))?;
                    writeln!(f)?;
                }
                Ok(())
            })?;
            eprintln!("wrote {n} windows to {}", out.display());
            Ok(())
        }
        RvaeCommand::Realism { data, model, out, epochs, tsne_points, seed, json, blank: parts, observation_noise, latent, split, real_halves } => {
            if real_halves && split == SplitArg::Sessions {
                anyhow::bail!("--real-halves with --split sessions would split only one half by session; use --split windows");
            }
            if real_halves && (observation_noise || latent != LatentArg::Prior) {
                anyhow::bail!("--real-halves scores real against real: it takes no --latent or --observation-noise");
            }
            let (header, rvae) = load_rvae(&model)?;
            let (_, sessions) = load(&data)?;
            let seqs = track_sequences(&sessions)?;
            let real_windows = windows(&seqs, 1);
            let mut real = rvae_windows(&batch(&seqs, &real_windows, &header.standardiser, FeatureSet::Multimodal))?;
            let mut groups = session_groups(&seqs, &real_windows);
            let mut synth = if real_halves {
                let (even, odd, even_groups) = real_halves_of(&real, &real_windows, &groups);
                (real, groups) = (even, even_groups);
                odd
            } else {
                synthetic_windows(&rvae, &real, latent, seed)?
            };
            let noise_sd = observation_noise.then(|| beckon_models::rvae_train::residual_sd(&rvae, &real));
            if let Some(sd) = &noise_sd {
                beckon_models::rvae_train::add_observation_noise(&mut synth, sd, seed);
                let coords: Vec<f32> = sd.iter().enumerate().filter(|(j, _)| j % 3 != 2).map(|(_, v)| *v).collect();
                eprintln!("observation noise: coordinate residual sd {:.3}..{:.3}", coords.iter().copied().fold(f32::INFINITY, f32::min), coords.iter().copied().fold(0.0, f32::max));
            }
            let n_real = (real.len() / (WINDOW_LEN * RVAE_FRAME)).min(synth.len() / (WINDOW_LEN * RVAE_FRAME));
            blank(&mut real, &parts);
            blank(&mut synth, &parts);
            let r = realism::realism(&real, &synth, epochs, seed, match split {
                SplitArg::Windows => realism::RealismSplit::Windows,
                SplitArg::Sessions => realism::RealismSplit::Groups(&groups),
            })?;
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            // t-SNE of flattened windows, an equal random subset of each.
            let per = WINDOW_LEN * RVAE_FRAME;
            let k = tsne_points.min(n_real);
            let mut rng = SplitMix64::new(seed);
            let mut idx: Vec<usize> = (0..n_real).collect();
            rng.shuffle(&mut idx);
            let mut pts = Vec::with_capacity(2 * k * per);
            for &i in &idx[..k] {
                pts.extend_from_slice(&real[i * per..(i + 1) * per]);
            }
            pts.extend_from_slice(&synth[..k * per]);
            let y = tsne::tsne(&pts, per, &tsne::TsneConfig { seed, ..Default::default() });
            let (a, b) = if real_halves { ("real, even tracks", "real, odd tracks") } else { ("real", "synthetic") };
            plots::scatter(&out.join("tsne.png"), &format!("t-SNE of windows: {a} vs {b} (D = {:.3})", r.discriminative_score), &[(a.into(), y[..k].to_vec()), (b.into(), y[k..].to_vec())])?;
            let report = serde_json::json!({"accuracy": r.accuracy, "discriminative_score": r.discriminative_score, "windows_per_class": r.windows_per_class,
                "discriminator": {"arch": "gru", "hidden": 32, "epochs": epochs, "split": "80/20", "split_by": format!("{split:?}").to_lowercase()}, "blanked": format!("{parts:?}"), "observation_noise_sd": noise_sd, "latent": format!("{latent:?}"), "real_halves": real_halves, "data": data.display().to_string(), "model": model.display().to_string(), "seed": seed,
                "machine": beckon_evaluation::report::machine(1)});
            beckon_dataset::io::write_atomic(&out.join("realism.json"), |f| {
                serde_json::to_writer_pretty(&mut *f, &report)?;
                writeln!(f)
            })?;
            if json {
                println!("{}", serde_json::json!({"accuracy": r.accuracy, "discriminative_score": r.discriminative_score}));
            } else {
                println!("{a} vs {b}: accuracy {:.3}, D = {:.3} ({} windows each, split by {split:?}; paper, real vs synthetic: 0.577, 0.077)", r.accuracy, r.discriminative_score, r.windows_per_class);
            }
            Ok(())
        }
    }
}
