//! `beckon eval trials`: the paper's deployment protocol (Table III) on labelled videos.

use std::path::PathBuf;

use anyhow::Result;
use beckon_evaluation::trials::{read_trials, run_trials, write_trials_report, TrialLabel, TrialsConfig};
use beckon_runtime::Pipeline;
use clap::Args;

use super::perceive::PerceptionArgs;

#[derive(Debug, Args)]
pub struct TrialsArgs {
    /// CSV with one trial per row: `video,label`, label `interaction` or `no_interaction`
    /// (an optional header row `video,label`; lines starting with `#` are comments; quote a path
    /// that holds a comma; relative paths are from the CSV's folder).
    #[arg(long)]
    pub trials: PathBuf,
    /// Intent checkpoint.
    #[arg(long, default_value = "models/default.bkn")]
    pub model: PathBuf,
    /// The engagement rule's threshold [default: the checkpoint's rule, else its threshold].
    #[arg(long, value_parser = super::values::probability)]
    pub tau: Option<f32>,
    /// The checkpoint's stored rule of least lag with at most this many false engagements a
    /// minute on its validation sessions (`beckon models card` lists the curve's points).
    #[arg(long, value_parser = super::values::non_negative)]
    pub operating_point: Option<f64>,
    /// Stop each trial after this many frames.
    #[arg(long)]
    pub max_frames: Option<usize>,
    /// Folder for trials.json, trials.md and confusion.png.
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub perception: PerceptionArgs,
}

pub fn run(args: TrialsArgs) -> Result<()> {
    let trials = read_trials(&args.trials)?;
    let ckpt = beckon_intent::load(&args.model)?;
    let rule = super::engagement_rule(&ckpt, args.tau, args.operating_point)?;
    let tau = rule.tau;
    let config = TrialsConfig {
        trials_file: args.trials.clone(),
        model: args.model.clone(),
        tau,
        size: args.perception.size.yolo().pixels(),
        yolo_input: args.perception.shape(),
        threads: args.perception.threads,
        max_frames: args.max_frames,
    };
    let n = trials.len();
    let report = run_trials(&trials, &config, &mut || Ok(Pipeline::new(&ckpt, args.perception.perceiver()?, rule)), &mut |k, t| {
        let label = if t.label == TrialLabel::Interaction { "interaction" } else { "no_interaction" };
        eprintln!("trial {}/{n}: {} ({label}): {}", k + 1, t.video, if t.detected { "engaged" } else { "no engagement" });
    })?;
    write_trials_report(&args.out, &report)?;
    println!(
        "{} trials: accuracy {:.3}, precision {:.3}, recall {:.3}, F1 {:.3} -> {}",
        report.trials.len(),
        report.accuracy,
        report.precision,
        report.recall,
        report.f1,
        args.out.display()
    );
    Ok(())
}
