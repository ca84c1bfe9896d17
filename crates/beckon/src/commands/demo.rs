//! `beckon demo`: the live pipeline on the sample video with the default model.

use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, Result};
use clap::Args;

use beckon_perception::cache_dir;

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

/// The sample video: the shared copy, or Debian's opencv-doc package unpacked into the cache.
fn sample_video() -> Result<PathBuf> {
    let shared = Path::new("../shared/media/vtest.avi");
    if shared.is_file() {
        return Ok(shared.to_owned());
    }
    let cached = cache_dir().join("media/vtest.avi");
    if cached.is_file() {
        return Ok(cached);
    }
    let work = cache_dir().join("opencv-doc");
    std::fs::create_dir_all(&work).with_context(|| work.display().to_string())?;
    let ok = Command::new("apt-get").args(["download", "opencv-doc"]).current_dir(&work).status().context("apt-get download opencv-doc")?;
    anyhow::ensure!(ok.success(), "apt-get download opencv-doc failed (run `apt-get update` first?)");
    let deb = std::fs::read_dir(&work)?.filter_map(|e| e.ok().map(|e| e.path())).find(|p| p.extension().is_some_and(|e| e == "deb")).context("no .deb downloaded")?;
    let root = work.join("root");
    let ok = Command::new("dpkg-deb").arg("-x").arg(&deb).arg(&root).status().context("dpkg-deb -x")?;
    anyhow::ensure!(ok.success(), "dpkg-deb -x {} failed", deb.display());
    let found = root.join("usr/share/doc/opencv-doc/examples/data/vtest.avi");
    anyhow::ensure!(found.is_file(), "{}: opencv-doc has no vtest.avi", deb.display());
    std::fs::create_dir_all(cached.parent().unwrap_or(Path::new(".")))?;
    std::fs::copy(&found, &cached).with_context(|| cached.display().to_string())?;
    Ok(cached)
}

pub fn demo(args: DemoArgs) -> Result<()> {
    let models = super::models::ensure_models(args.models)?;
    let source = match args.source {
        Some(s) => s,
        None => sample_video()?,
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
        perception: PerceptionArgs { models: Some(models), ort_lib: None, size: args.size, score_threshold: 0.25, threads: 1, refine_faces: false, engine: super::perceive::EngineArg::Ort },
    })
}
