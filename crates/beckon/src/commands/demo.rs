//! `beckon demo`: the live pipeline on the sample video with the default model, then a replay
//! of a recorded session in which a person approaches and engages.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::Args;

use super::perceive::{PerceptionArgs, SizeArg};
use super::replay::{replay_session, ReplayArgs};
use super::run::{run, OutputArgs, Ros2Args, RunArgs};

/// Observations of "no intent" a demo onset must follow (3 s at the release's assumed 10 fps).
const DEMO_LEAD_FRAMES: usize = 30;

#[derive(Debug, Args)]
pub struct DemoArgs {
    /// Folder for events.jsonl, frames.jsonl, summary.json and annotated.mp4 (the video), and
    /// replay.mp4, replay-events.jsonl and replay-summary.json (the replay).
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
    /// Stop the video after this many frames.
    #[arg(long)]
    pub max_frames: Option<usize>,
    /// YOLO input size. With the default 2 x 2 tiles, 480 finds someone in every frame of
    /// vtest.avi (5.0 tracked a frame, the smallest 48 px tall), at twice the speed of 640 with
    /// tiles; the whole frame alone at 640 leaves 172 of 795 frames without anyone
    /// (docs/history.md).
    #[arg(long, value_enum, default_value = "480")]
    pub size: SizeArg,
    /// Overlapping tiles YOLO also sees each frame as (`run --tiles`), for the video's small,
    /// distant walkers.
    #[arg(long, value_name = "COLSxROWS", default_value = "2x2", value_parser = beckon_perception::tiles::Tiles::parse)]
    pub tiles: beckon_perception::tiles::Tiles,
    /// The whole frame only, without tiles (4 YOLO runs a frame fewer; misses vtest's smaller
    /// walkers).
    #[arg(long)]
    pub no_tiles: bool,
    /// The recorded sessions to choose the replay from (skipped when the folder is missing):
    /// of the model's validation sessions (never trained on), the one with the clearest
    /// labelled onset — the longest run of frames labelled with intent that follows at least
    /// 30 frames of the same person labelled without.
    #[arg(long, default_value = "../shared/data/mint-rvae/Env1_2")]
    pub data: PathBuf,
    #[command(flatten)]
    pub ros2: Ros2Args,
}

pub fn demo(args: DemoArgs) -> Result<()> {
    let models = beckon_install::ensure_models(args.models, |m| eprintln!("models: {m}"))?;
    let source = match args.source {
        Some(s) => s,
        None => beckon_install::sample_video()?,
    };
    std::fs::create_dir_all(&args.out).with_context(|| args.out.display().to_string())?;
    eprintln!("demo: {} with {} -> {}", source.display(), args.model.display(), args.out.display());
    let out = |name: &str| args.out.join(name);
    run(RunArgs {
        source,
        topic: None,
        fps: None,
        topic_timeout: None,
        model: args.model.clone(),
        outputs: OutputArgs {
            events: out("events.jsonl"),
            frames: Some(out("frames.jsonl")),
            out_video: Some(out("annotated.mp4")),
            summary: Some(out("summary.json")),
            serve: None,
            access: Default::default(),
            blur_faces: false,
            wait_for_viewer: false,
            ros2: args.ros2.clone(),
            bag: Default::default(),
        },
        record: super::run::RecordArgs::default(),
        realtime: false,
        drop_late: false,
        tau: None,
        operating_point: None,
        max_frames: args.max_frames,
        reconnect: None,
        perception: PerceptionArgs {
            models: Some(models),
            ort_lib: None,
            size: args.size,
            yolo_input: super::perceive::ShapeArg::Square,
            score_threshold: 0.25,
            threads: 1,
            refine_faces: false,
            pose_windows: None,
            perceive_every: 1,
            tiles: (!args.no_tiles).then_some(args.tiles),
            engine: super::perceive::EngineArg::Ort,
            workers: super::values::cores(),
        },
    })?;
    if !args.data.is_dir() {
        eprintln!("demo: {} is missing: no replay", args.data.display());
        return Ok(());
    }
    let session = demo_session(&args.data, &args.model)?;
    eprintln!("demo: replaying session {session} of {} -> {}", args.data.display(), out("replay.mp4").display());
    let summary = replay_session(&ReplayArgs {
        data: args.data.clone(),
        session,
        model: args.model.clone(),
        outputs: OutputArgs {
            events: out("replay-events.jsonl"),
            frames: None,
            out_video: Some(out("replay.mp4")),
            summary: Some(out("replay-summary.json")),
            serve: None,
            access: Default::default(),
            blur_faces: false,
            wait_for_viewer: false,
            ros2: args.ros2.clone(),
            bag: Default::default(),
        },
        fps: beckon_core::time::RELEASE_RATE_HZ,
        realtime: false,
        tau: None,
        operating_point: None,
    })?;
    eprintln!("demo: the replay engaged {} time(s)", summary.engagements);
    Ok(())
}

/// The session the demo replays, by the rule of `--data`'s help.
fn demo_session(data: &Path, model: &Path) -> Result<String> {
    let ckpt = beckon_intent::load(model)?;
    let dataset = beckon_dataset::DatasetSource::open(data)?;
    let mut ids = ckpt.header.validation_sessions();
    if ids.is_empty() {
        eprintln!("demo: {} lists no validation sessions: choosing from all of {}", model.display(), data.display());
        ids = dataset.session_ids();
    }
    let sessions = ids.iter().map(|id| dataset.find(id)).collect::<Result<Vec<_>, _>>()?;
    let onset = beckon_dataset::onset::clearest_onset(&sessions, DEMO_LEAD_FRAMES)
        .with_context(|| format!("{}: no session has a labelled onset of intent to replay", data.display()))?;
    let id = ids[onset.session].clone();
    eprintln!(
        "demo: clearest onset: session {id}, person {} from frame {} ({} frames without intent before, {} with)",
        onset.track, onset.frame, onset.lead, onset.intent
    );
    Ok(id)
}
