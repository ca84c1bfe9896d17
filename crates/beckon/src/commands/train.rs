//! `beckon train`: fit one model on a whole dataset and save a checkpoint.

use std::path::PathBuf;

use anyhow::{Context, Result};
use beckon_evaluation::protocol::{last_frame_scores, scores, session_counts, tune_threshold, validation_sessions};
use beckon_features::{batch, track_sequences, windows, Standardiser};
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

    // Optional validation sessions, for early stopping and threshold tuning.
    let sessions_total = session_counts(&seqs).len();
    let validation = if args.model.validation_share > 0.0 { validation_sessions(&seqs, args.model.validation_share, args.model.seed) } else { Vec::new() };
    let (valid, train): (Vec<_>, Vec<_>) = seqs.into_iter().partition(|s| validation.contains(&s.session));
    let st = Standardiser::fit(train.iter().flat_map(|s| &s.features))?;
    let train_b = batch(&train, &windows(&train, cfg.train_stride), &st, cfg.features);
    let valid_b = (!valid.is_empty()).then(|| batch(&valid, &windows(&valid, 1), &st, cfg.features));

    let pb = progress::bar(cfg.train.epochs, "epochs");
    let trained = beckon_models::train(&cfg.model, &train_b, valid_b.as_ref(), &cfg.train, &mut |e| {
        pb.set_position(e.epoch as u64);
        pb.set_message(format!("loss {:.4}", e.train_loss));
    })?;
    pb.finish_and_clear();

    let threshold = if cfg.tune_threshold {
        let (w, p) = scores(&trained.model, &valid, &st, cfg.features);
        tune_threshold(&last_frame_scores(&valid, &w, &p))
    } else {
        cfg.tau
    };
    let last = trained.history.last().cloned();
    let training = serde_json::json!({
        "data": args.data.display().to_string(),
        "sessions": sessions_total - validation.len(),
        "validation_sessions": validation,
        "train_windows": train_b.len(),
        "train_stride": cfg.train_stride,
        "settings": cfg.train,
        "epochs_run": trained.history.len(),
        "kept_epoch": trained.kept_epoch,
        "final_train_loss": last.as_ref().map(|e| e.train_loss),
        "final_valid_loss": last.and_then(|e| e.valid_loss),
        "threshold_tuned": cfg.tune_threshold,
        "beckon": env!("CARGO_PKG_VERSION"),
    });
    let header = CheckpointHeader::new(cfg.model.clone(), cfg.features, st, threshold, training);
    checkpoint::save(&args.out, &header, &trained.model)?;
    eprintln!(
        "wrote {} ({} {} on {} windows, {} epochs, tau {threshold:.2})",
        args.out.display(), cfg.arch.name(), cfg.features.name(), train_b.len(), trained.history.len()
    );
    Ok(())
}
