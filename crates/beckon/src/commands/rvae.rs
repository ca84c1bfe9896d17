//! `beckon rvae`: train MINT-RVAE, sample from it, and score its realism.

use std::path::PathBuf;

use anyhow::{Context, Result};
use beckon_evaluation::plots;
use beckon_evaluation::protocol::{fit_rvae, validation_sessions};
use beckon_evaluation::realism::{self, LatentSource, RealismExperiment, SplitBy, WindowPart};
use beckon_features::track_sequences;
use beckon_models::{load_rvae, sample_windows, sampled_records, save_rvae};
use clap::Subcommand;

use super::data::load;
use super::model_args::{sampler_parts, RvaeArgs, SamplerArg};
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
        /// Leave this share of the sessions out of training (seeded, stratified by intent), so
        /// that `rvae realism --held-out` can judge the RVAE on recordings it never saw; the
        /// file's header names them.
        #[arg(long, default_value_t = 0.0, value_parser = super::values::share)]
        hold_out_share: f64,
        /// Also draw the losses of every epoch into this PNG (written atomically).
        #[arg(long)]
        plot: Option<PathBuf>,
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
        /// Also TimeGAN's benchmark scores on the same windows (its discriminative and predictive
        /// scores, as its public code computes them: a post-hoc GRU of 29, 2,000 and 5,000
        /// iterations of 128), repeated this many times with seeds seed, seed + 1, ... (TimeGAN:
        /// 10); 0: not computed. Real windows divided as --split says.
        #[arg(long, default_value_t = 0)]
        timegan: usize,
        /// Calibration, no synthetic windows: score the real tracks of even index against those
        /// of odd index — how far apart two sets of real recordings already look to this
        /// discriminator.
        #[arg(long)]
        real_halves: bool,
        /// Beyond the paper: draw synthetic windows through an observation model fitted on the
        /// real windows and their reconstructions — keypoints lost and found with real
        /// persistence, AR(1) coordinate and confidence-logit jitter with the real innovations
        /// (or confidences through each keypoint's real distribution), faces missed, emotion
        /// jitter — instead of the decoder's means. `all`, or the parts to draw; the least told
        /// apart so far: `lost,coordinates,face,emotion,bootstrap,confidence-marginals` on an
        /// RVAE trained with `--rvae-step-latent 8` (docs/history.md). With step latents the
        /// reconstructions it is fitted on draw them from their posterior.
        #[arg(long, value_delimiter = ',')]
        sampler: Vec<SamplerArg>,
        /// Judge on the sessions the RVAE's training held out (`rvae train --hold-out-share`)
        /// only: real windows it never saw.
        #[arg(long)]
        held_out: bool,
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

impl From<SplitArg> for SplitBy {
    fn from(a: SplitArg) -> Self {
        match a {
            SplitArg::Windows => SplitBy::Windows,
            SplitArg::Sessions => SplitBy::Sessions,
        }
    }
}

impl From<LatentArg> for LatentSource {
    fn from(a: LatentArg) -> Self {
        match a {
            LatentArg::Prior => LatentSource::Prior,
            LatentArg::Fitted => LatentSource::Fitted,
            LatentArg::Posterior => LatentSource::Posterior,
        }
    }
}

impl From<BlankArg> for WindowPart {
    fn from(a: BlankArg) -> Self {
        match a {
            BlankArg::Emotion => WindowPart::Emotion,
            BlankArg::Confidence => WindowPart::Confidence,
            BlankArg::Coordinates => WindowPart::Coordinates,
        }
    }
}

pub fn run(cmd: RvaeCommand) -> Result<()> {
    match cmd {
        RvaeCommand::Train { data, out, stride, seed, threads, hold_out_share, plot, rvae } => {
            beckon_models::set_threads(threads);
            // The plot is written after the file: a path that would overwrite it, or the data, is
            // refused before minutes of training.
            if let Some(p) = &plot {
                beckon_core::atomic::check_outputs(&[("--out", &out), ("--plot", p)], &[("--data", &data)]).map_err(anyhow::Error::msg)?;
            }
            let (_, sessions) = load(&data)?;
            let seqs = track_sequences(&sessions).with_context(|| format!("{}: the RVAE needs labelled data", data.display()))?;
            let held_out = if hold_out_share > 0.0 { validation_sessions(&seqs, hold_out_share, seed) } else { Vec::new() };
            let tc = rvae.train_config(seed);
            let pb = progress::bar(tc.epochs, "epochs");
            let mut history = Vec::new();
            let (header, model) = fit_rvae(&data.display().to_string(), &seqs, stride, &rvae.model_config(), &tc, &held_out, &mut |e| {
                pb.set_position(e.epoch as u64);
                pb.set_message(format!("loss {:.3}", e.total));
                history.push(e.clone());
            })?;
            pb.finish_and_clear();
            save_rvae(&out, &header, &model)?;
            if let Some(p) = &plot {
                plots::rvae_losses(p, &format!("MINT-RVAE losses per epoch ({})", out.display()), &history)?;
            }
            if !held_out.is_empty() {
                eprintln!("held out {} sessions: {}", held_out.len(), held_out.join(" "));
            }
            eprintln!("wrote {} (RVAE on {} windows, {} epochs)", out.display(), header.training["windows"], tc.epochs);
            Ok(())
        }
        RvaeCommand::Sample { model, n, out, seed } => {
            let (header, rvae) = load_rvae(&model)?;
            let w = sample_windows(&rvae, n, seed);
            beckon_dataset::io::write_atomic(&out, |f| {
                for record in sampled_records(&header.standardiser, &w) {
                    serde_json::to_writer(&mut *f, &record)?;
                    writeln!(f)?;
                }
                Ok(())
            })?;
            eprintln!("wrote {n} windows to {}", out.display());
            Ok(())
        }
        RvaeCommand::Realism {
            data,
            model,
            out,
            epochs,
            tsne_points,
            seed,
            json,
            blank,
            observation_noise,
            latent,
            split,
            real_halves,
            sampler,
            timegan,
            held_out,
        } => {
            let (header, rvae) = load_rvae(&model)?;
            let (_, sessions) = load(&data)?;
            let mut seqs = track_sequences(&sessions)?;
            if held_out {
                let ids = header.held_out_sessions();
                anyhow::ensure!(
                    !ids.is_empty(),
                    "--held-out: {} held no session out of its training (rvae train --hold-out-share)",
                    model.display()
                );
                seqs.retain(|s| ids.contains(&s.session));
                anyhow::ensure!(
                    !seqs.is_empty(),
                    "--held-out: none of the {} sessions {} held out is in {}",
                    ids.len(),
                    model.display(),
                    data.display()
                );
            }
            let experiment = RealismExperiment {
                epochs,
                tsne_points,
                seed,
                blank: blank.into_iter().map(Into::into).collect(),
                observation_noise,
                latent: latent.into(),
                split: split.into(),
                real_halves,
                sampler: sampler_parts(&sampler),
                timegan_repeats: timegan,
                data: data.display().to_string(),
                model: model.display().to_string(),
            };
            let r = realism::run_experiment(&seqs, &header.standardiser, &rvae, &experiment)?;
            if let Some(sd) = &r.observation_noise_sd {
                let coords: Vec<f32> = sd.iter().enumerate().filter(|(j, _)| j % 3 != 2).map(|(_, v)| *v).collect();
                eprintln!(
                    "observation noise: coordinate residual sd {:.3}..{:.3}",
                    coords.iter().copied().fold(f32::INFINITY, f32::min),
                    coords.iter().copied().fold(0.0, f32::max)
                );
            }
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let (a, b) = (&r.tsne[0].0, &r.tsne[1].0);
            plots::scatter(
                &out.join("tsne.png"),
                &format!("t-SNE of windows: {a} vs {b} (D = {:.3})", r.realism.discriminative_score),
                &r.tsne,
            )?;
            beckon_dataset::io::write_atomic(&out.join("realism.json"), |f| {
                serde_json::to_writer_pretty(&mut *f, &r)?;
                writeln!(f)
            })?;
            let (sr, ss) = (r.summary.real, r.summary.synthetic);
            eprintln!(
                "summary, {a} / {b}: median step {:.4} / {:.4}, confidence q10-50-90 {:.3}-{:.3}-{:.3} / {:.3}-{:.3}-{:.3}, keypoints lost {:.3} / {:.3}, frames without a face {:.3} / {:.3}",
                sr.median_step, ss.median_step,
                sr.confidence_quantiles[0], sr.confidence_quantiles[1], sr.confidence_quantiles[2],
                ss.confidence_quantiles[0], ss.confidence_quantiles[1], ss.confidence_quantiles[2],
                sr.lost_share, ss.lost_share, sr.no_face_share, ss.no_face_share
            );
            let score = r.realism;
            if json {
                println!("{}", serde_json::to_string(&score)?);
            } else {
                println!(
                    "{a} vs {b}: accuracy {:.3}, D = {:.3} ({} windows each, split by {split:?}; paper, real vs synthetic: 0.577, 0.077)",
                    score.accuracy, score.discriminative_score, score.windows_per_class
                );
                if let Some(t) = &r.timegan {
                    println!(
                        "TimeGAN's scores ({} repeats, split by {split:?}): discriminative {:.3} ± {:.3} (paper: 0.077), predictive {:.4} ± {:.4} (real on real {:.4} ± {:.4})",
                        t.discriminative.runs.len(), t.discriminative.mean, t.discriminative.sd, t.predictive.mean, t.predictive.sd, t.predictive_real.mean, t.predictive_real.sd
                    );
                }
            }
            Ok(())
        }
    }
}
