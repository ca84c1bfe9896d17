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

use super::model_args::{AugmentArgs, ModelArgs};
use crate::progress;
use beckon_evaluation::recipe::{Choices, Recipe, FINE_TUNE_EPOCHS, FINE_TUNE_LR, TARGET_SHARE};

#[derive(Debug, Subcommand)]
pub enum EvalCommand {
    /// The few-shot adaptation protocol: a source model, then k labelled sessions of a target
    /// domain given to it by joint training and by fine-tuning, tested against the source model
    /// on the target sessions not given (report.md table and adaptation.png against k).
    Adaptation(AdaptationArgs),
    /// Score a fixed checkpoint on labelled recordings, without training: how does this model do
    /// on my robot? Frame and window AUROC, macro-F1, balanced accuracy, ECE and a reliability
    /// diagram, and every session and track as an offline trial of the checkpoint's own
    /// engagement rule (accuracy, false engagements per minute, onset lag); report.md,
    /// report.json and plots as the protocols write them. With several --model, each is scored
    /// on the same sessions and the one to deploy is named: the first (the one in service)
    /// unless another has a higher trial accuracy, or the same with fewer false engagements per
    /// minute, or both the same and a higher frame AUROC.
    Model {
        /// The checkpoint (`beckon train`, or models/default.bkn); repeatable, the first being
        /// the model in service.
        #[arg(long, required = true)]
        model: Vec<PathBuf>,
        /// Labelled dataset folder (the release or a Beckon dataset); repeatable.
        #[arg(long, required = true)]
        data: Vec<PathBuf>,
        /// Folder for report.md, report.json and the plots.
        #[arg(long)]
        out: PathBuf,
        /// Stress tests, as for the protocols.
        #[arg(long, value_delimiter = ',', value_parser = stress_arg)]
        stress: Vec<StressArg>,
        /// Seed of the stress tests' draws.
        #[arg(long, default_value_t = 42)]
        seed: u64,
        /// Worker threads for tensor kernels.
        #[arg(long, default_value_t = super::values::cores(), value_parser = super::values::at_least_one)]
        threads: usize,
    },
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
        #[command(flatten)]
        data: super::train::DataArgs,
        /// Folds.
        #[arg(long, default_value_t = 5, value_parser = super::values::at_least_two)]
        folds: usize,
        /// Frames per second of recordings without times (the release: 28, its walking
        /// cadence's estimate).
        #[arg(long, default_value_t = beckon_core::time::RELEASE_RATE_HZ, value_parser = super::values::frame_rate)]
        fps: f64,
        /// Seconds above tau within the rule's window to engage [default: the split's rule:
        /// tuned with --tune-rule, else the paper's 7 of 15 frames at 28 fps, 0.25 s].
        #[arg(long, value_parser = super::values::seconds)]
        engage_s: Option<f32>,
        /// Seconds below the release threshold that release an engaged track [default: the
        /// split's rule: tuned with --tune-rule, else 12 frames at 28 fps, 0.43 s].
        #[arg(long, value_parser = super::values::seconds)]
        release_s: Option<f32>,
        /// Folder for offline_trials.json and offline_trials.md.
        #[arg(long)]
        out: PathBuf,
        #[command(flatten)]
        model: ModelArgs,
    },
}

/// `eval adaptation`'s flags.
#[derive(Debug, clap::Args)]
pub struct AdaptationArgs {
    /// Labelled dataset folder; repeatable (scenes are then `NAME/SCENE`, or `NAME` for a
    /// dataset without scenes).
    #[arg(long, required = true)]
    data: Vec<PathBuf>,
    /// The source domain: scenes to train the source model on, comma-separated.
    #[arg(long, value_delimiter = ',', required = true)]
    source_scenes: Vec<String>,
    /// The target domain: scenes whose sessions are given (k of them) and tested on.
    #[arg(long, value_delimiter = ',', required = true)]
    target_scenes: Vec<String>,
    /// Target sessions given, comma-separated: one row of the curve each.
    #[arg(long, value_delimiter = ',', default_value = "0,1,2,4,8")]
    k: Vec<usize>,
    /// Seeds of the models and of the draws, comma-separated.
    #[arg(long, value_delimiter = ',', default_value = "42,1,2")]
    seeds: Vec<u64>,
    /// Joint training: the given target sessions' share of the training windows (their windows
    /// repeated to reach it), or `natural`: as many as they are. 0.5 was chosen on env1 -> env2
    /// (docs/history.md).
    #[arg(long, value_parser = super::values::share_or_natural, default_value_t = super::values::ShareArg(Some(TARGET_SHARE)))]
    target_share: super::values::ShareArg,
    /// Joint training: the sessions its standardiser is fitted on (all training sessions, the
    /// source's, or the k target sessions').
    #[arg(long, value_enum, default_value_t = AdaptStandardiser::All)]
    standardise_on: AdaptStandardiser,
    /// Fine-tuning's epochs; several (comma-separated) give one fine-tuning arm per epochs x
    /// learning rate, to compare settings.
    #[arg(long, value_delimiter = ',', default_values_t = [FINE_TUNE_EPOCHS])]
    fine_tune_epochs: Vec<usize>,
    /// Fine-tuning's learning rate; several as for --fine-tune-epochs.
    #[arg(long, value_delimiter = ',', default_values_t = [FINE_TUNE_LR], value_parser = super::values::positive)]
    fine_tune_lr: Vec<f64>,
    /// Leave the joint arm out (it trains a model afresh per seed and k: the costly one) to
    /// compare fine-tuning settings alone.
    #[arg(long)]
    no_joint: bool,
    /// Folder for report.md, report.json and adaptation.png.
    #[arg(long)]
    out: PathBuf,
    #[command(flatten)]
    model: ModelArgs,
}

/// Where joint training's standardiser is fitted (`eval adaptation --standardise-on`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum AdaptStandardiser {
    /// Every training session.
    All,
    /// The source's sessions.
    Source,
    /// The k target sessions.
    Target,
}

impl From<AdaptStandardiser> for beckon_evaluation::adaptation::StandardiseOn {
    fn from(a: AdaptStandardiser) -> Self {
        match a {
            AdaptStandardiser::All => Self::All,
            AdaptStandardiser::Source => Self::Source,
            AdaptStandardiser::Target => Self::Target,
        }
    }
}

/// `eval adaptation`.
fn eval_adaptation(a: AdaptationArgs) -> Result<()> {
    use beckon_evaluation::adaptation::{self, AdaptationConfig, AdaptationReport, FineTuneSetting};
    beckon_models::set_threads(a.model.threads);
    let started = Instant::now();
    // Adaptation starts from the model a team deploys: the default recipe unless told.
    Recipe::refuse_rebalancing(a.model.recipe(), "eval adaptation")?;
    let model = a.model.with_recipe(Some(Recipe::Default));
    let cfg = model.experiment(model.arch(), model.features())?;
    let loaded = super::data::load_many(&a.data)?;
    let (_, seqs) = facts_of_loaded(&loaded)?;
    let source = beckon_evaluation::protocol::scene_sessions(&seqs, &a.source_scenes);
    let target = beckon_evaluation::protocol::scene_sessions(&seqs, &a.target_scenes);
    let dirs = loaded.dirs();
    anyhow::ensure!(!source.is_empty(), "{dirs}: no session in source scenes {:?}", a.source_scenes);
    anyhow::ensure!(!target.is_empty(), "{dirs}: no session in target scenes {:?}", a.target_scenes);
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    let ad = AdaptationConfig {
        ks: a.k.clone(),
        seeds: a.seeds.clone(),
        target_share: a.target_share.0,
        standardise_on: a.standardise_on.into(),
        fine_tune: a
            .fine_tune_epochs
            .iter()
            .flat_map(|&epochs| a.fine_tune_lr.iter().map(move |&learning_rate| FineTuneSetting { epochs, learning_rate }))
            .collect(),
        joint: !a.no_joint,
    };
    let total = ad.rows(&cfg);
    let pb = progress::bar(total, "rows");
    let rows = adaptation::run_adaptation(&seqs, &source, &target, &cfg, &ad, &|r| {
        pb.suspend(|| {
            eprintln!(
                "seed {} k {} {}{}: frame AUROC {:.3}, trials {:.3}, false engagements {:.2}/min ({} test sessions)",
                r.seed,
                r.k,
                r.method.name(),
                r.fine_tune.map(|s| format!(" ({} epochs, lr {})", s.epochs, s.learning_rate)).unwrap_or_default(),
                r.frame_auroc,
                r.trial_accuracy,
                r.false_engagements_per_min,
                r.tested
            )
        });
        pb.inc(1);
    })?;
    pb.finish_and_clear();
    let cells = adaptation::cells(&rows);
    let note = ad.protocol_note(&dirs, (&a.source_scenes, &a.target_scenes), (source.len(), target.len()), &cfg);
    let report = AdaptationReport {
        protocol_note: note,
        source_sessions: source,
        target_sessions: target,
        adaptation: ad,
        settings: cfg,
        rows,
        cells,
        machine: beckon_core::Machine::this(a.model.threads),
        seconds: started.elapsed().as_secs_f64(),
    };
    adaptation::write_adaptation(&a.out, &report)?;
    print!("{}", adaptation::table(&report.cells));
    eprintln!("wrote {}/report.md, report.json and adaptation.png ({:.0} s)", a.out.display(), report.seconds);
    Ok(())
}

/// Flags every protocol takes.
#[derive(Debug, clap::Args)]
pub struct CommonArgs {
    #[command(flatten)]
    data: super::train::DataArgs,
    /// Run all 3 architectures x {pose, emotion, multimodal} (ignores --arch/--features); with
    /// --augment rvae (or none,rvae) also multimodal+rvae: the four variants of the paper's Table I
    /// (and multimodal+rvae-drawn with rvae-drawn).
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
    /// perception stack or camera would give it (comma-separated; `all` for every one):
    /// emotion-marginal, emotion-permuted, emotion-sharpened, emotion-flattened,
    /// keypoint-jitter (u, v plus noise of sd 0.025 box), confidence-warp (cubed),
    /// perceive-every-2, perceive-every-3 (the frames between repeat the last perceived), and
    /// camera-Nfps for any N from 1 to 240 (the test tracks as a camera at N fps delivers them
    /// from the recording's own rate: each camera frame the latest recorded frame at or before
    /// its time, repeated when the camera is faster, skipped when slower; the model stepped as
    /// its checkpoint says, per frame or on its clock). `all` holds camera-30fps, -15fps, -10fps
    /// and -5fps. report.md gets a table of the AUROC and trial accuracy lost, and the onset lag
    /// added, under each.
    #[arg(long, value_delimiter = ',', value_parser = stress_arg)]
    stress: Vec<StressArg>,
}

/// One `--stress` value: `all`, or one stress.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StressArg {
    /// Every stress of [`Stress::ALL`].
    All,
    /// One.
    One(Stress),
}

/// Parses a `--stress` value.
fn stress_arg(s: &str) -> Result<StressArg, String> {
    if s == "all" {
        return Ok(StressArg::All);
    }
    Stress::parse(s).map(StressArg::One).ok_or_else(|| {
        let names: Vec<String> = Stress::ALL.iter().map(|s| s.name()).filter(|n| !n.starts_with("camera-")).collect();
        format!("`{s}` is not a stress: all, {}, or camera-Nfps (N from 1 to 240)", names.join(", "))
    })
}

/// The stresses a flag list names: `all`'s in report order, then those named, each once.
fn stresses(args: &[StressArg]) -> Vec<Stress> {
    let mut out: Vec<Stress> = if args.contains(&StressArg::All) { Stress::ALL.to_vec() } else { Vec::new() };
    for a in args {
        if let StressArg::One(s) = a {
            if !out.contains(s) {
                out.push(*s);
            }
        }
    }
    out
}

/// The configurations to run. `--all` gives Table I: pose, emotion and multimodal per
/// architecture, plus multimodal+rvae when `--augment rvae` is on.
fn configs(args: &ModelArgs, aug: &AugmentArgs, all: bool, stress: &[Stress]) -> Result<Vec<ExperimentConfig>> {
    // The paper's protocols reproduce its Table I: its recipe unless told.
    let mut out = table_one(&args.with_recipe(Some(Recipe::Paper)), &aug.with_recipe(args.recipe()), all)?;
    for c in &mut out {
        c.stress = stress.to_vec();
    }
    Ok(out)
}

fn table_one(args: &Choices, aug: &AugmentArgs, all: bool) -> Result<Vec<ExperimentConfig>> {
    let augments = aug.augments(args.seed);
    if !all {
        let plain = args.experiment(args.arch(), args.features())?;
        let mut out = Vec::new();
        if aug.without_augment() {
            out.push(plain.clone());
        }
        for a in augments {
            out.push(ExperimentConfig { augment: Some(a), ..plain.clone() });
        }
        return Ok(out);
    }
    let mut out = Vec::new();
    for arch in [Arch::Gru, Arch::Lstm, Arch::Transformer] {
        for f in [FeatureSet::Pose, FeatureSet::Emotion, FeatureSet::Multimodal] {
            out.push(args.experiment(arch, f)?);
        }
        for a in &augments {
            let mut c = args.experiment(arch, FeatureSet::Multimodal)?;
            c.augment = Some(a.clone());
            out.push(c);
        }
    }
    Ok(out)
}

fn sequences_of(dir: &Path) -> Result<(DataFacts, Vec<TrackSequence>)> {
    facts_of_loaded(&super::data::load_many(&[dir.to_owned()])?)
}

/// Loads `data` and sets every configuration's window repeats and standardiser sessions.
fn load_for(data: &super::train::DataArgs, cfgs: &mut [ExperimentConfig]) -> Result<(super::data::Loaded, DataFacts, Vec<TrackSequence>)> {
    let loaded = data.load()?;
    let (facts, seqs) = facts_of_loaded(&loaded)?;
    for c in cfgs {
        data.apply(&loaded, &seqs, c.train_stride, c);
    }
    Ok((loaded, facts, seqs))
}

/// `eval model`: checkpoints scored as they are on every session of `data`.
fn eval_model(models: &[PathBuf], data: &[PathBuf], out: &Path, stress: &[Stress], seed: u64, threads: usize) -> Result<()> {
    beckon_models::set_threads(threads);
    let started = Instant::now();
    let ckpts = models.iter().map(|m| beckon_models::checkpoint::load(m)).collect::<Result<Vec<_>, _>>()?;
    let loaded = super::data::load_many(data)?;
    let (facts, seqs) = facts_of_loaded(&loaded)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let paired: Vec<(&Path, &beckon_models::Checkpoint)> = models.iter().map(PathBuf::as_path).zip(&ckpts).collect();
    let (mut report, deploy) =
        beckon_evaluation::checkpoints::score_checkpoints(&paired, &seqs, facts, stress, seed, beckon_core::Machine::this(threads));
    report.seconds = started.elapsed().as_secs_f64();
    report::write_report(out, &report)?;
    print!("{}", report::table(&report));
    for (k, c) in &report.configs {
        let (s, t) = (&c.trials.sessions, &c.trials.tracks);
        println!(
            "{k}: trials: sessions accuracy {:.3} (TP {} FP {} TN {} FN {}), tracks accuracy {:.3}; false engagements {:.3}/min; ECE {:.3}",
            s.accuracy,
            s.confusion.tp,
            s.confusion.fp,
            s.confusion.tn,
            s.confusion.fn_,
            t.accuracy,
            c.trials.false_engagements_per_min,
            c.frame_ece.mean
        );
    }
    if let Some(best) = deploy {
        println!("deploy: {}", models[best].display());
    }
    eprintln!("wrote {}/report.md, report.json and plots ({:.0} s)", out.display(), report.seconds);
    Ok(())
}

/// The facts and labelled sequences of datasets loaded together.
fn facts_of_loaded(loaded: &super::data::Loaded) -> Result<(DataFacts, Vec<TrackSequence>)> {
    let dir = loaded.dirs();
    let seqs = track_sequences(&loaded.sessions).with_context(|| format!("{dir}: evaluation needs labelled data"))?;
    let data = DataFacts {
        dir,
        format: loaded.format().to_owned(),
        frames: loaded.sessions.iter().map(|s| s.frames.len()).sum(),
        sessions: loaded.sessions.len(),
        test_data: None,
        tracks: seqs.len(),
        windows_stride_1: windows(&seqs, 1).len(),
    };
    Ok((data, seqs))
}

pub fn run(cmd: EvalCommand) -> Result<()> {
    match cmd {
        EvalCommand::Adaptation(a) => eval_adaptation(a),
        EvalCommand::Model { model, data, out, stress, seed, threads } => {
            eval_model(&model, &data, &out, &stresses(&stress), seed, threads)
        }
        EvalCommand::Trials(args) => super::trials::run(args),
        EvalCommand::OfflineTrials { data, folds, fps, engage_s, release_s, out, model } => {
            let threads = model.threads;
            beckon_models::set_threads(threads);
            let started = Instant::now();
            Recipe::refuse_rebalancing(model.recipe(), "eval offline-trials")?;
            let model = model.with_recipe(Some(Recipe::Paper));
            let mut cfg = [model.experiment(model.arch(), model.features())?];
            let (loaded, facts, seqs) = load_for(&data, &mut cfg)?;
            let [cfg] = cfg;
            let sessions = loaded.sessions;
            let splits = beckon_evaluation::cross_subject_splits(&seqs, folds, model.seed)?;
            let trials_cfg = OfflineTrialsConfig { fps, tau: None, engage_s, release_s };
            std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
            let pb = progress::bar(splits.len(), "splits");
            let trials = run_offline_trials(&sessions, &seqs, &splits, &cfg, &trials_cfg, &mut |_| pb.inc(1))?;
            pb.finish_and_clear();
            let protocol_note = beckon_evaluation::offline_trials::protocol_note(folds, fps, &cfg);
            let report = OfflineTrialsReport {
                protocol_note,
                data: facts,
                seed: model.seed,
                config: cfg.key(),
                settings: cfg,
                trials,
                machine: beckon_core::Machine::this(threads),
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
            let mut cfgs = configs(&model, &augment, all, &stresses(&stress))?;
            let (_, facts, seqs) = load_for(&data, &mut cfgs)?;
            let run = ProtocolRun::cross_subject(&seqs, facts, folds, only_fold, model.seed, model.threads, started)?;
            finish(run, &cfgs, &out)
        }
        EvalCommand::CrossScene { train_scenes, test_scenes, test_data, common: CommonArgs { data, all, out, model, augment, stress } } => {
            beckon_models::set_threads(model.threads);
            let started = Instant::now();
            let mut cfgs = configs(&model, &augment, all, &stresses(&stress))?;
            let (_, mut facts, seqs) = load_for(&data, &mut cfgs)?;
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
            finish(run, &cfgs, &out)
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
