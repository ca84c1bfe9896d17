//! `beckon eval`: the paper's protocols on a dataset, with reports and plots.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use beckon_evaluation::{cross_subject_splits, plots, report, run_split, ConfigReport, ExperimentConfig, Report};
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
        #[arg(long, default_value_t = 5)]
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
        /// Scenes to test on, comma-separated.
        #[arg(long, value_delimiter = ',', required = true)]
        test_scenes: Vec<String>,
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
}

/// The configurations to run. `--all` gives Table I: pose, emotion and multimodal per
/// architecture, plus multimodal+rvae when `--augment rvae` is on.
fn configs(args: &ModelArgs, aug: &AugmentArgs, all: bool) -> Result<Vec<ExperimentConfig>> {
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

fn sequences_of(dir: &Path) -> Result<(beckon_dataset::DatasetSource, Vec<beckon_dataset::Session>, Vec<TrackSequence>)> {
    let (source, sessions) = load(dir)?;
    let seqs = track_sequences(&sessions).with_context(|| format!("{}: evaluation needs labelled data", dir.display()))?;
    Ok((source, sessions, seqs))
}

fn data_json(dir: &Path, source: &beckon_dataset::DatasetSource, sessions: &[beckon_dataset::Session], seqs: &[TrackSequence]) -> serde_json::Value {
    serde_json::json!({
        "dir": dir.display().to_string(),
        "format": source.format().name(),
        "sessions": sessions.len(),
        "frames": sessions.iter().map(|s| s.frames.len()).sum::<usize>(),
        "tracks": seqs.len(),
        "windows_stride_1": windows(seqs, 1).len(),
    })
}

pub fn run(cmd: EvalCommand) -> Result<()> {
    match cmd {
        EvalCommand::Trials(args) => super::trials::run(args),
        EvalCommand::CrossSubject { folds, only_fold, common: CommonArgs { data, all, out, model, augment } } => {
            beckon_models::set_threads(model.threads);
            let started = Instant::now();
            let (source, sessions, seqs) = sequences_of(&data)?;
            let mut splits = cross_subject_splits(&seqs, folds, model.seed)?;
            if let Some(k) = only_fold {
                anyhow::ensure!((1..=folds).contains(&k), "--only-fold must be between 1 and {folds}");
                splits = vec![splits.swap_remove(k - 1)];
            }
            let note = format!(
                "Cross-subject: stratified group {folds}-fold by session (the release has no subject ids, so a session stands in for a subject; \
                 one subject may appear in several sessions, which makes this protocol optimistic). Standardiser, model and any tuned threshold \
                 are fitted on the training folds only; every frame of the test fold with a full 15-frame window is scored.{}",
                only_fold.map(|k| format!(" Only fold {k} of {folds} was run.")).unwrap_or_default()
            );
            let cfgs = configs(&model, &augment, all)?;
            let data_v = data_json(&data, &source, &sessions, &seqs);
            run_protocol("cross-subject", note, &cfgs, &seqs, &seqs, &splits, data_v, &model, &out, started)
        }
        EvalCommand::CrossScene { train_scenes, test_scenes, test_data, common: CommonArgs { data, all, out, model, augment } } => {
            beckon_models::set_threads(model.threads);
            let started = Instant::now();
            let (source, sessions, seqs) = sequences_of(&data)?;
            let (test_seqs, test_desc) = match &test_data {
                Some(d) => {
                    let (_, s2, q2) = sequences_of(d)?;
                    (q2, serde_json::json!({"dir": d.display().to_string(), "sessions": s2.len()}))
                }
                None => (seqs.clone(), serde_json::Value::Null),
            };
            let in_scenes = |q: &[TrackSequence], scenes: &[String]| -> Vec<String> {
                let mut v: Vec<String> = q.iter().filter(|s| s.scene.as_ref().is_some_and(|sc| scenes.contains(sc))).map(|s| s.session.clone()).collect();
                v.dedup();
                v
            };
            let train_ids = in_scenes(&seqs, &train_scenes);
            let test_ids = in_scenes(&test_seqs, &test_scenes);
            anyhow::ensure!(!train_ids.is_empty(), "{}: no session in scenes {:?}", data.display(), train_scenes);
            anyhow::ensure!(!test_ids.is_empty(), "no test session in scenes {:?}", test_scenes);
            let note = format!(
                "Cross-scene: train on scenes {train_scenes:?} ({} sessions), test on scenes {test_scenes:?} ({} sessions). Release scenes are \
                 inferred from recording dates (env1 = 2025-05-07, 07-23, 07-29; env2 = 2025-07-30). One split, so sd is 0.",
                train_ids.len(),
                test_ids.len()
            );
            let mut data_v = data_json(&data, &source, &sessions, &seqs);
            data_v["test_data"] = test_desc;
            let cfgs = configs(&model, &augment, all)?;
            run_protocol("cross-scene", note, &cfgs, &seqs, &test_seqs, &[(train_ids, test_ids)], data_v, &model, &out, started)
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn run_protocol(
    protocol: &str,
    note: String,
    cfgs: &[ExperimentConfig],
    train_seqs: &[TrackSequence],
    test_seqs: &[TrackSequence],
    splits: &[(Vec<String>, Vec<String>)],
    data: serde_json::Value,
    args: &ModelArgs,
    out: &Path,
    started: Instant,
) -> Result<()> {
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    let same_data = std::ptr::eq(train_seqs, test_seqs);
    let mut configs = BTreeMap::new();
    let total = cfgs.len() * splits.len();
    let pb = progress::bar(total, "splits");
    for cfg in cfgs {
        let mut outcomes = Vec::new();
        for (i, (train_ids, test_ids)) in splits.iter().enumerate() {
            pb.set_message(format!("{} {}/{}", cfg.key(), i + 1, splits.len()));
            let outcome = if same_data {
                run_split(train_seqs, train_ids, test_ids, cfg, &mut |_| {})?
            } else {
                // Test sessions from another dataset: put both sides in one list with distinct ids.
                let mut all: Vec<TrackSequence> = train_seqs.iter().filter(|s| train_ids.contains(&s.session)).cloned().collect();
                let renamed: Vec<String> = test_ids.iter().map(|s| format!("test:{s}")).collect();
                all.extend(test_seqs.iter().filter(|s| test_ids.contains(&s.session)).cloned().map(|mut s| {
                    s.session = format!("test:{}", s.session);
                    s
                }));
                run_split(&all, train_ids, &renamed, cfg, &mut |_| {})?
            };
            eprintln!(
                "{} split {}/{}: frame AUROC {:.3}, frame macro-F1 {:.3}, window AUROC {:.3} ({} epochs, {:.0} s)",
                cfg.key(), i + 1, splits.len(), outcome.frame.auroc, outcome.frame.macro_f1, outcome.window.auroc, outcome.epochs_run, outcome.train_seconds
            );
            outcomes.push(outcome);
            pb.inc(1);
        }
        configs.insert(cfg.key(), ConfigReport::new(cfg.clone(), outcomes));
    }
    pb.finish_and_clear();

    let report = Report {
        protocol: protocol.to_owned(),
        protocol_note: note,
        data,
        seed: args.seed,
        machine: report::machine(args.threads),
        configs,
        seconds: started.elapsed().as_secs_f64(),
    };
    write_outputs(&report, out)?;
    print!("{}", report_table(&report));
    eprintln!("wrote {}/report.md, report.json and plots ({:.0} s)", out.display(), report.seconds);
    Ok(())
}

fn report_table(r: &Report) -> String {
    let md = report::markdown(r);
    md.lines().skip_while(|l| !l.starts_with("| configuration")).take_while(|l| l.starts_with('|')).map(|l| format!("{l}\n")).collect()
}

fn write_outputs(report: &Report, out: &Path) -> Result<()> {
    beckon_dataset::io::write_atomic(&out.join("report.json"), |w| {
        serde_json::to_writer_pretty(&mut *w, report)?;
        writeln!(w)
    })?;
    let md = report::markdown(report);
    beckon_dataset::io::write_atomic(&out.join("report.md"), |w| w.write_all(md.as_bytes()))?;
    let mut curves = Vec::new();
    let mut onsets = Vec::new();
    for (key, c) in &report.configs {
        let (p, r) = plots::pr_bands(&c.splits);
        curves.push((key.clone(), p, r));
        onsets.push((key.clone(), plots::onset_median(&c.splits, 30, 30)));
        let mut total = beckon_evaluation::metrics::Confusion::default();
        for s in &c.splits {
            total.add(&s.frame.confusion);
        }
        let file = format!("confusion_{}.png", key.replace('/', "_"));
        plots::confusion(&out.join(file), &format!("{key}: frames, all splits"), &total)?;
    }
    plots::precision_recall(&out.join("precision_recall_vs_tau.png"), &format!("{}: precision / recall vs tau (mean ± sd over splits)", report.protocol), &curves)?;
    plots::onset_aligned(&out.join("onset_aligned.png"), &format!("{}: median p(intent) around intent onset", report.protocol), &onsets)?;
    Ok(())
}

