//! `beckon demo`: the live pipeline on the sample video with the default model.

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use super::perceive::{PerceptionArgs, SizeArg};
use super::run::{run, RunArgs};

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Folder for events.jsonl, frames.jsonl, summary.json and annotated.mp4.
    #[arg(long, default_value = "results/demo")]
    pub out: PathBuf,
    /// Intent checkpoint.
    #[arg(long, default_value = "models/default.bkn")]
    pub model: PathBuf,
    /// Models folder [default: $BECKON_MODELS, else ~/.cache/beckon/models, installed with
    /// `beckon models install` first when missing].
    #[arg(long)]
    pub models: Option<PathBuf>,
    /// Video [default: ../shared/media/vtest.avi, else Debian's opencv-doc copy, fetched into
    /// the cache with apt-get download + dpkg-deb -x when missing].
    #[arg(long)]
    pub source: Option<PathBuf>,
    /// Stop after this many frames.
    #[arg(long)]
    pub max_frames: Option<usize>,
    /// YOLO input size (480: vtest.avi's small people are mostly missed at 320).
    #[arg(long, value_enum, default_value = "480")]
    pub size: SizeArg,
}

pub fn demo(args: DemoArgs) -> Result<()> {
    let models = beckon_install::ensure_models(args.models, |m| eprintln!("models: {m}"))?;
    let source = match args.source {
        Some(s) => s,
        None => beckon_install::sample_video()?,
    };
    std::fs::create_dir_all(&args.out).with_context(|| args.out.display().to_string())?;
    eprintln!("demo: {} with {} -> {}", source.display(), args.model.display(), args.out.display());
    run(RunArgs {
        source,
        model: args.model,
        events: args.out.join("events.jsonl").display().to_string(),
        frames: Some(args.out.join("frames.jsonl")),
        realtime: false,
        tau: None,
        max_frames: args.max_frames,
        summary: Some(args.out.join("summary.json")),
        out_video: Some(args.out.join("annotated.mp4")),
        perception: PerceptionArgs {
            models: Some(models),
            ort_lib: None,
            size: args.size,
            score_threshold: 0.25,
            threads: 1,
            refine_faces: false,
            engine: super::perceive::EngineArg::Ort,
        },
    })
}
