//! `beckon replay`: a recorded session's tracked people through the live runtime, drawn on a
//! canvas of the session's image size, with the recording's labels as a band.

use std::path::PathBuf;

use anyhow::{Context, Result};
use beckon_runtime::{LoopConfig, Pipeline, RunSummary};
use beckon_sources::{Recorded, Source};
use clap::Args;

use super::run::{run_outputs, OutputArgs};

#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// A dataset folder: the MINT-RVAE release or a Beckon dataset.
    #[arg(long)]
    pub data: PathBuf,
    /// The session's id: for the release, the file name without `feature_session_` and
    /// `.npz` (e.g. 20250507_143013); for a Beckon dataset, its manifest's id. An unknown id is
    /// an error that names a few known ones.
    #[arg(long)]
    pub session: String,
    /// Intent checkpoint.
    #[arg(long, default_value = "models/default.bkn")]
    pub model: PathBuf,
    #[command(flatten)]
    pub outputs: OutputArgs,
    /// Frames per second of a session without a rate of its own (the release has none; 28 is its
    /// walking cadence's estimate): the frames' times, in which the motion values and the
    /// engagement rule count seconds, and the playing speed with --realtime.
    #[arg(long, default_value_t = beckon_core::time::RELEASE_RATE_HZ, value_parser = super::values::frame_rate)]
    pub fps: f64,
    /// Play at the session's rate rather than as fast as possible (for watching with --serve).
    #[arg(long)]
    pub realtime: bool,
    /// The engagement rule's threshold [default: the checkpoint's rule, else its threshold].
    #[arg(long, value_parser = super::values::probability)]
    pub tau: Option<f32>,
    /// The checkpoint's stored rule of least lag with at most this many false engagements a
    /// minute on its validation sessions (`beckon models card` lists the curve's points).
    #[arg(long, value_parser = super::values::non_negative)]
    pub operating_point: Option<f64>,
}

pub fn replay(args: ReplayArgs) -> Result<()> {
    replay_session(&args).map(|_| ())
}

/// Replays `args.session` into the outputs `args` names; the run's summary.
pub fn replay_session(args: &ReplayArgs) -> Result<RunSummary> {
    let ckpt = beckon_intent::load(&args.model)?;
    let data = beckon_dataset::DatasetSource::open(&args.data)?;
    let session = data.find(&args.session)?;
    let rule = super::engagement_rule(&ckpt, args.tau, args.operating_point)?;
    let mut pipeline = Pipeline::recorded(&ckpt, rule);
    let name = format!("{} session {}", args.data.display(), beckon_core::escaped_id(&args.session));
    let files = data.files();
    let mut inputs: Vec<(&str, &std::path::Path)> = files.iter().map(|f| ("--data", f.as_path())).collect();
    inputs.push(("--model", args.model.as_path()));
    let source = Source::Recorded(Recorded::new(session.clone(), args.fps));
    let looping = LoopConfig { realtime: args.realtime, ..LoopConfig::default() };
    let fps = args.fps;
    let mut reopen = move || Ok(Source::Recorded(Recorded::new(session.clone(), fps)));
    run_outputs(&name, source, &mut reopen, &mut pipeline, rule, &args.outputs, &inputs, looping, None)
        .with_context(|| format!("replay of session {}", beckon_core::escaped_id(&args.session)))
}
