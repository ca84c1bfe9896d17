//! `beckon train`: fit one model on a whole dataset and save a checkpoint.

use std::path::PathBuf;

use anyhow::{Context, Result};
use beckon_evaluation::protocol::{fit, TrainingFacts};
use beckon_features::track_sequences;
use beckon_models::checkpoint::{self, CheckpointHeader};
use clap::Args;

use super::data::load;
use super::model_args::ModelArgs;
use crate::progress;

#[derive(Debug, Args)]
pub struct TrainArgs {
    /// Labelled dataset folder (the release or a Beckon dataset).
    #[arg(long)]
    pub data: PathBuf,
    /// Checkpoint file to write (atomically).
    #[arg(long)]
    pub out: PathBuf,
    #[command(flatten)]
    pub model: ModelArgs,
}

pub fn run(args: TrainArgs) -> Result<()> {
    beckon_models::set_threads(args.model.threads);
    let cfg = args.model.experiment(args.model.arch.into(), args.model.features.into())?;
    let (_, sessions) = load(&args.data)?;
    let seqs = track_sequences(&sessions).with_context(|| format!("{}: training needs labelled data", args.data.display()))?;
    let pb = progress::bar(cfg.train.epochs, "epochs");
    let fitted = fit(&seqs, &cfg, &mut |e| {
        pb.set_position(e.epoch as u64);
        pb.set_message(format!("loss {:.4}", e.train_loss));
    })?;
    pb.finish_and_clear();
    let rule = fitted.rule();
    let facts = TrainingFacts::of(&args.data.display().to_string(), &seqs, &fitted, &cfg);
    let mut header =
        CheckpointHeader::new(cfg.model.clone(), cfg.features, fitted.standardiser, fitted.threshold, serde_json::to_value(&facts)?);
    header.temperature = fitted.temperature.map(|t| t as f32);
    header.engagement = fitted.tuned_rule;
    checkpoint::save(&args.out, &header, &fitted.model)?;
    eprintln!(
        "wrote {} ({} {} on {} windows, {} epochs, tau {:.2}; engagement rule {:?})",
        args.out.display(),
        cfg.arch.name(),
        cfg.features.name(),
        facts.train_windows,
        facts.epochs_run,
        fitted.threshold,
        rule
    );
    Ok(())
}
