//! `beckon run`: video or image folder -> tracked people -> streaming intent -> events.

use std::path::{Path, PathBuf};

use anyhow::Result;
use beckon_runtime::sinks::{EventsSink, FramesSink, LinesTarget, SummarySink, VideoSink};
use beckon_runtime::{run_frames, LoopConfig, Pipeline, Sink};
use beckon_sources::Source;
use clap::Args;

use super::perceive::PerceptionArgs;

#[derive(Debug, Args)]
pub struct RunArgs {
    /// A video file, a camera (/dev/videoN, through FFmpeg's video4linux2 device), or a folder
    /// of frames.
    #[arg(long)]
    pub source: PathBuf,
    /// Intent checkpoint from `beckon train`.
    #[arg(long)]
    pub model: PathBuf,
    /// JSON-lines events (`engage` / `disengage` with track, frame, time_s, probability, box):
    /// a file (written through a temporary file, complete when the run ends) or `-` for
    /// standard output, one flushed line per event.
    #[arg(long, default_value = "-")]
    pub events: String,
    /// Also write one JSON line per frame with every track's probability and state.
    #[arg(long)]
    pub frames: Option<PathBuf>,
    /// Behave like a live camera: hold the source's clock (a file plays at its own rate, not
    /// faster) and, when perception falls behind it, drop frames rather than queue them.
    #[arg(long)]
    pub realtime: bool,
    /// The engagement rule's threshold [default: the checkpoint's rule, else its threshold].
    #[arg(long, value_parser = super::values::probability)]
    pub tau: Option<f32>,
    /// Stop after this many frames.
    #[arg(long, value_parser = super::values::at_least_one)]
    pub max_frames: Option<usize>,
    /// Also write the annotated video here (.mp4, .mkv or .avi; H.264 when FFmpeg has libx264,
    /// else MPEG-4): boxes, skeletons and an intent bar per person, grey for low intent, yellow
    /// transitional, green engaged; the bar's white tick marks tau. Processed frames only.
    #[arg(long)]
    pub out_video: Option<PathBuf>,
    /// Also write the run's summary (frames, dropped, fps, people, engagements) as JSON here.
    #[arg(long)]
    pub summary: Option<PathBuf>,
    #[command(flatten)]
    pub perception: PerceptionArgs,
}

pub fn run(args: RunArgs) -> Result<()> {
    let ckpt = beckon_models::checkpoint::load(&args.model)?;
    // The source opens before any output is created: a bad source leaves nothing behind.
    let source = Source::open(&args.source)?;
    let rule = super::engagement_rule(&ckpt, args.tau)?;
    let tau = rule.tau;
    let mut pipeline = Pipeline::new(&ckpt, args.perception.perceiver()?, rule);
    // Outputs that would overwrite each other or an input are refused before anything is written.
    let mut outputs: Vec<(&str, &Path)> = Vec::new();
    outputs.extend((args.events != "-").then(|| ("--events", Path::new(&args.events))));
    outputs.extend(args.frames.as_deref().map(|p| ("--frames", p)));
    outputs.extend(args.out_video.as_deref().map(|p| ("--out-video", p)));
    outputs.extend(args.summary.as_deref().map(|p| ("--summary", p)));
    beckon_core::atomic::check_outputs(&outputs, &[("--source", &args.source), ("--model", &args.model)]).map_err(anyhow::Error::msg)?;
    // Outputs open before the first frame, so a bad path fails before any work.
    let mut events = EventsSink::open(&LinesTarget::parse(&args.events))?;
    let mut frames = args.frames.as_deref().map(FramesSink::open).transpose()?;
    let mut video = args.out_video.as_deref().map(|p| VideoSink::new(p, tau));
    let mut summary_file = args.summary.as_deref().map(SummarySink::open).transpose()?;
    let mut sinks: Vec<&mut dyn Sink> = vec![&mut events];
    sinks.extend(frames.as_mut().map(|s| s as &mut dyn Sink));
    sinks.extend(video.as_mut().map(|s| s as &mut dyn Sink));
    sinks.extend(summary_file.as_mut().map(|s| s as &mut dyn Sink));
    let config = LoopConfig {
        max_frames: args.max_frames,
        realtime: args.realtime,
        repeat_for_s: None,
        stop: Some(crate::signals::stop_on_signals()?),
    };
    let name = args.source.display().to_string();
    let (summary, outcome) = run_frames(&name, source, &mut || Source::open(&args.source), &mut pipeline, &config, &mut sinks);
    eprintln!("{}", serde_json::to_string(&summary)?);
    outcome?;
    if summary.ended_early {
        eprintln!(
            "beckon: warning: {name}: the source ended after {} of the {} frames its header declares (truncated or damaged?)",
            summary.frames_read,
            summary.frames_declared.unwrap_or(0)
        );
        return Err(super::EndedEarly.into());
    }
    Ok(())
}
