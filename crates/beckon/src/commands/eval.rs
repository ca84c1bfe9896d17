//! `beckon eval`: the paper's protocols on a dataset, with reports and plots.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use beckon_evaluation::offline_trials::{run_offline_trials, write_offline_trials, OfflineTrialsConfig, OfflineTrialsReport};
use beckon_evaluation::protocol::ProtocolRun;
use beckon_evaluation::report::{self, DataFacts, TestDataFacts};
use beckon_evaluation::stress::Stress;
use beckon_evaluation::{run_protocol, ExperimentConfig};
use beckon_features::{track_sequences, windows, FeatureSet, TrackSequence};
use beckon_models::Arch;
use clap::Subcommand;

use super::data::load;
use super::model_args::{AugmentArgs, ModelArgs};
use crate::progress;

#[derive(Debug, Subcommand)]
pub enum EvalCommand {
    /// Stratified group k-fold with sessions as groups (the release has no subject ids).
    CrossSubject {
        /// Folds.
        #[arg(long, default_value_t = 5, value_parser = super::values::at_least_two)]
        folds: usize,
        /// Run only this fold (1-based) of the k, e.g. for a quick or expensive comparison.
        #[arg(long)]
        only_fold: Option<usize>,
        #[command(flatten)]
        common: CommonArgs,
    },
    /// Train on some scenes, test on others (e.g. env1 -> env2).
    CrossScene {
        /// Scenes to train on, comma-separated.
        #[arg(long, value_delimiter = ',', required = true)]
        train_scenes: Vec<String>,
        /// Scenes to test on, comma-separated [default with --test-data: every session of it].
        #[arg(long, value_delimiter = ',', required_unless_present = "test_data")]
        test_scenes: Option<Vec<String>>,
        /// A second dataset to take the test scenes from (default: --data).
        #[arg(long)]
        test_data: Option<PathBuf>,
        #[command(flatten)]
        common: CommonArgs,
    },
    /// The paper's deployment trials (Table III): the live pipeline on labelled videos; a trial
    /// is detected when an engage event fires. Confusion matrix (PNG, JSON), accuracy,
    /// precision, recall, F1 and the time to the first engagement per trial.
    Trials(super::trials::TrialsArgs),
    /// The deployment protocol on recorded sessions: under the cross-subject folds, every
    /// held-out session is a trial streamed through the live engagement code; a trial is an
    /// interaction when its labels hold intent and detected when an engage fires. Confusion,
    /// accuracy, precision, recall and F1 per session and per track, false engagements per
    /// minute of no-intent tracks, engagement lag against the labelled onset.
    OfflineTrials {
        /// Labelled dataset folder.
        #[arg(long)]
        data: PathBuf,
        /// Folds.
        #[arg(long, default_value_t = 5, value_parser = super::values::at_least_two)]
        folds: usize,
        /// Frames per second for times and rates (the release has no timestamps: an assumption).
        #[arg(long, default_value_t = 10.0, value_parser = super::values::positive)]
        fps: f64,
        /// Frames above tau among the last 15 to engage [default: the split's rule: tuned with
        /// --tune-rule, else the paper's 7].
        #[arg(long, value_parser = super::values::window_frames)]
        engage_frames: Option<usize>,
        /// An engaged track disengages when at most this many of its last 15 are above tau
        /// [default: the split's rule: tuned with --tune-rule, else 3].
        #[arg(long, value_parser = super::values::window_frames)]
        release_frames: Option<usize>,
        /// Folder for offline_trials.json and offline_trials.md.
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        model: ModelArgs,
    },
}

/// Flags every protocol takes.
#[derive(Debug, clap::Args)]
pub struct CommonArgs {
    /// Dataset folder.
    #[arg(long)]
    data: PathBuf,
    /// Run all 3 architectures x {pose, emotion, multimodal} (ignores --arch/--features); with
    /// --augment rvae (or none,rvae) also multimodal+rvae: the four variants of the paper's Table I.
    #[arg(long)]
    all: bool,
    /// Folder for report.md, report.json and the plots.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    model: ModelArgs,
    #[command(flatten)]
    augment: AugmentArgs,
    /// Stress tests: score each split's test side again, with the same model, as another
    /// perception stack would give it (comma-separated; `all` for every one). report.md gets a
    /// table of the AUROC lost under each.
    #[arg(long, value_enum, value_delimiter = ',')]
    stress: Vec<StressArg>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum StressArg {
    /// Every one below.
    All,
    /// Each face's emotion replaced by the test side's mean emotion.
    EmotionMarginal,
    /// Emotion classes rotated by one.
    EmotionPermuted,
    /// Emotion probabilities squared and renormalised.
    EmotionSharpened,
    /// Emotion probabilities square-rooted and renormalised.
    EmotionFlattened,
    /// Keypoint u, v plus Gaussian noise of sd 0.025 box.
    KeypointJitter,
    /// Keypoint confidences cubed.
    ConfidenceWarp,
    /// Perception on every second frame; the frames between repeat the last perceived.
    #[value(name = "perceive-every-2")]
    PerceiveEvery2,
    /// Perception on every third frame.
    #[value(name = "perceive-every-3")]
    PerceiveEvery3,
}

impl StressArg {
    /// The stress the flag names (`None` for `all`).
    fn stress(self) -> Option<Stress> {
        Some(match self {
            StressArg::All => return None,
            StressArg::EmotionMarginal => Stress::EmotionMarginal,
            StressArg::EmotionPermuted => Stress::EmotionPermuted,
            StressArg::EmotionSharpened => Stress::EmotionSharpened,
            StressArg::EmotionFlattened => Stress::EmotionFlattened,
            StressArg::KeypointJitter => Stress::KeypointJitter,
            StressArg::ConfidenceWarp => Stress::ConfidenceWarp,
            StressArg::PerceiveEvery2 => Stress::PerceiveEvery2,
            StressArg::PerceiveEvery3 => Stress::PerceiveEvery3,
        })
    }
}

/// The stresses a flag list names, in report order, each once.
fn stresses(args: &[StressArg]) -> Vec<Stress> {
    let all = args.contains(&StressArg::All);
    Stress::ALL.into_iter().filter(|s| all || args.iter().any(|a| a.stress() == Some(*s))).collect()
}

/// The configurations to run. `--all` gives Table I: pose, emotion and multimodal per
/// architecture, plus multimodal+rvae when `--augment rvae` is on.
fn configs(args: &ModelArgs, aug: &AugmentArgs, all: bool, stress: &[Stress]) -> Result<Vec<ExperimentConfig>> {
    let mut out = table_one(args, aug, all)?;
    for c in &mut out {
        c.stress = stress.to_vec();
    }
    Ok(out)
}

fn table_one(args: &ModelArgs, aug: &AugmentArgs, all: bool) -> Result<Vec<ExperimentConfig>> {
    let augment = aug.augment(args.seed);
    if !all {
        let plain = args.experiment(args.arch.into(), args.features.into())?;
        let mut out = Vec::new();
        if aug.without_augment() {
            out.push(plain.clone());
        }
        if augment.is_some() {
            out.push(ExperimentConfig { augment, ..plain });
        }
        return Ok(out);
    }
    let mut out = Vec::new();
    for arch in [Arch::Gru, Arch::Lstm, Arch::Transformer] {
        for f in [FeatureSet::Pose, FeatureSet::Emotion, FeatureSet::Multimodal] {
            out.push(args.experiment(arch, f)?);
        }
        if augment.is_some() {
            let mut c = args.experiment(arch, FeatureSet::Multimodal)?;
            c.augment = augment.clone();
            out.push(c);
        }
    }
    Ok(out)
}

fn sequences_of(dir: &Path) -> Result<(DataFacts, Vec<TrackSequence>)> {
    let (source, sessions) = load(dir)?;
    facts_of(dir, &source, &sessions)
}

fn facts_of(
    dir: &Path,
    source: &beckon_dataset::DatasetSource,
    sessions: &[beckon_dataset::Session],
) -> Result<(DataFacts, Vec<TrackSequence>)> {
    let seqs = track_sequences(sessions).with_context(|| format!("{}: evaluation needs labelled data", dir.display()))?;
    let data = DataFacts {
        dir: dir.display().to_string(),
        format: source.format().name().to_owned(),
        frames: sessions.iter().map(|s| s.frames.len()).sum(),
        sessions: sessions.len(),
        test_data: None,
        tracks: seqs.len(),
        windows_stride_1: windows(&seqs, 1).len(),
    };
    Ok((data, seqs))
}

pub fn run(cmd: EvalCommand) -> Result<()> {
    match cmd {
        EvalCommand::Trials(args) => super::trials::run(args),
        EvalCommand::OfflineTrials { data, folds, fps, engage_frames, release_frames, out, model } => {
            beckon_models::set_threads(model.threads);
            let started = Instant::now();
            let (source, sessions) = load(&data)?;
            let (facts, seqs) = facts_of(&data, &source, &sessions)?;
            let cfg = model.experiment(model.arch.into(), model.features.into())?;
            let splits = beckon_evaluation::cross_subject_splits(&seqs, folds, model.seed)?;
            let trials_cfg = OfflineTrialsConfig { fps, tau: None, engage_frames, release_frames };
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let pb = progress::bar(splits.len(), "splits");
            let trials = run_offline_trials(&sessions, &seqs, &splits, &cfg, &trials_cfg, &mut |_| pb.inc(1))?;
            pb.finish_and_clear();
            let protocol_note = format!(
                "Offline trials under the cross-subject stratified group {folds}-fold split by session: per fold, the model is fitted on the \
                 training sessions (tau {}; engagement rule {}), and every test session is streamed frame by frame through the live \
                 engagement code (the rule of each split is in the table). Times assume {fps} fps.",
                if cfg.tune_threshold { "tuned on validation sessions" } else { "fixed" },
                if cfg.tune_rule { "tuned on validation sessions" } else { "the paper's unless set" }
            );
            let report = OfflineTrialsReport {
                protocol_note,
                data: facts,
                seed: model.seed,
                config: cfg.key(),
                settings: cfg,
                trials,
                machine: beckon_core::Machine::this(model.threads),
                seconds: started.elapsed().as_secs_f64(),
            };
            write_offline_trials(&out, &report)?;
            let (s, t) = (&report.trials.sessions, &report.trials.tracks);
            println!(
                "{}: sessions accuracy {:.3}, precision {:.3}, recall {:.3} (TP {} FP {} TN {} FN {}); tracks accuracy {:.3}, recall {:.3}; \
                 false engagements {:.3}/min; lag median {} frames -> {}",
                report.config,
                s.accuracy,
                s.precision,
                s.recall,
                s.confusion.tp,
                s.confusion.fp,
                s.confusion.tn,
                s.confusion.fn_,
                t.accuracy,
                t.recall,
                report.trials.false_engagements_per_min,
                s.lag.median_frames.map_or("n/a".into(), |v| v.to_string()),
                out.display()
            );
            Ok(())
        }
        EvalCommand::CrossSubject { folds, only_fold, common: CommonArgs { data, all, out, model, augment, stress } } => {
            beckon_models::set_threads(model.threads);
            let started = Instant::now();
            let (facts, seqs) = sequences_of(&data)?;
            let run = ProtocolRun::cross_subject(&seqs, facts, folds, only_fold, model.seed, model.threads, started)?;
            finish(run, &configs(&model, &augment, all, &stresses(&stress))?, &out)
        }
        EvalCommand::CrossScene { train_scenes, test_scenes, test_data, common: CommonArgs { data, all, out, model, augment, stress } } => {
            beckon_models::set_threads(model.threads);
            let started = Instant::now();
            let (mut facts, seqs) = sequences_of(&data)?;
            let other = match &test_data {
                Some(d) => {
                    let (f2, q2) = sequences_of(d)?;
                    facts.test_data = Some(TestDataFacts { dir: f2.dir, sessions: f2.sessions });
                    Some(q2)
                }
                None => None,
            };
            let run = ProtocolRun::cross_scene(
                &seqs,
                other.as_deref(),
                facts,
                &train_scenes,
                test_scenes.as_deref(),
                model.seed,
                model.threads,
                started,
            )?;
            finish(run, &configs(&model, &augment, all, &stresses(&stress))?, &out)
        }
    }
}

/// Runs the protocol with a progress bar, writes the report and prints its table.
fn finish(run: ProtocolRun<'_>, cfgs: &[ExperimentConfig], out: &Path) -> Result<()> {
    // Fail on an unusable output folder before hours of training, not after.
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let splits = run.splits.len();
    let pb = progress::bar(cfgs.len() * splits, "splits");
    let report = run_protocol(run, cfgs, &mut |key, i, o| {
        pb.suspend(|| {
            eprintln!(
                "{key} split {}/{splits}: frame AUROC {:.3}, frame macro-F1 {:.3}, window AUROC {:.3} ({} epochs, {:.0} s)",
                i + 1,
                o.frame.auroc,
                o.frame.macro_f1,
                o.window.auroc,
                o.epochs_run,
                o.train_seconds
            )
        });
        pb.inc(1);
    })?;
    pb.finish_and_clear();
    report::write_report(out, &report)?;
    print!("{}", report::table(&report));
    eprintln!("wrote {}/report.md, report.json and plots ({:.0} s)", out.display(), report.seconds);
    Ok(())
}
