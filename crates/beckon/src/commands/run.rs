//! `beckon run`: video or image folder -> tracked people -> streaming intent -> events.

use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result};
use beckon_runtime::overlay::draw_overlay;
use beckon_runtime::{EngagementConfig, Pipeline};
use beckon_sources::{Source, VideoWriter};
use clap::Args;
use serde::Serialize;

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
    /// Behave like a live camera: when perception falls behind the source's clock, drop frames
    /// rather than queue them.
    #[arg(long)]
    pub realtime: bool,
    /// Decision threshold [default: the checkpoint's].
    #[arg(long)]
    pub tau: Option<f32>,
    /// Stop after this many frames.
    #[arg(long)]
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

#[derive(Debug, Serialize)]
struct Summary {
    source: String,
    frames_read: usize,
    frames_processed: usize,
    frames_dropped: usize,
    achieved_fps: f64,
    source_fps: Option<f64>,
    people_seen: usize,
    engagements: usize,
    seconds: f64,
}

/// Event sink: stdout, flushed per line, or a temporary file renamed into place at the end.
enum Sink {
    Stdout,
    File { tmp: PathBuf, path: PathBuf, w: std::io::BufWriter<std::fs::File> },
}

impl Sink {
    fn open(spec: &str) -> Result<Self> {
        if spec == "-" {
            return Ok(Sink::Stdout);
        }
        let path = PathBuf::from(spec);
        let tmp = beckon_dataset::io::temporary_for(&path).with_context(|| format!("{}: not a file path", path.display()))?;
        let f = std::fs::File::create(&tmp).with_context(|| format!("{}: cannot create", path.display()))?;
        Ok(Sink::File { tmp, path, w: std::io::BufWriter::new(f) })
    }

    fn line(&mut self, v: &impl Serialize) -> Result<()> {
        let s = serde_json::to_string(v)?;
        match self {
            Sink::Stdout => {
                let mut out = std::io::stdout().lock();
                writeln!(out, "{s}")?;
                out.flush()?;
            }
            Sink::File { w, .. } => writeln!(w, "{s}")?,
        }
        Ok(())
    }

    fn close(self) -> Result<()> {
        if let Sink::File { tmp, path, w } = self {
            let f = w.into_inner().map_err(|e| e.into_error())?;
            f.sync_all()?;
            std::fs::rename(&tmp, &path).with_context(|| path.display().to_string())?;
        }
        Ok(())
    }
}

pub fn run(args: RunArgs) -> Result<()> {
    let ckpt = beckon_models::checkpoint::load(&args.model)?;
    let mut source = Source::open(&args.source)?;
    let tau = args.tau.unwrap_or(ckpt.header.threshold);
    let mut pipeline = Pipeline::new(&ckpt, args.perception.perceiver()?, EngagementConfig::paper(tau));
    let mut events = Sink::open(&args.events)?;
    let mut frames_out = match &args.frames {
        Some(p) => Some(Sink::open(&p.display().to_string())?),
        None => None,
    };
    let started = Instant::now();
    let (mut read, mut processed, mut dropped, mut engagements) = (0usize, 0usize, 0usize, 0usize);
    let mut people = std::collections::BTreeSet::new();
    let mut last = (0u64, 0.0f64);
    let mut video: Option<VideoWriter> = None;
    // A failure mid-stream still flushes and closes what was written, then reports.
    let outcome: Result<()> = (|| {
        while args.max_frames.is_none_or(|m| read < m) {
            let Some(f) = source.next_frame()? else { break };
            read += 1;
            if args.realtime && started.elapsed().as_secs_f64() > f.time_s + 1e-3 && processed > 0 {
                dropped += 1;
                continue;
            }
            let step = pipeline.step(&f.image, f.index as u64, f.time_s).with_context(|| format!("{}: frame {}", args.source.display(), f.index))?;
            let (obs, states) = (&step.observations, &step.states);
            people.extend(obs.iter().filter_map(|o| o.track));
            for e in &step.events {
                engagements += usize::from(e.event == "engage");
                events.line(e)?;
            }
            if let Some(s) = frames_out.as_mut() {
                s.line(&serde_json::json!({"frame": f.index, "time_s": f.time_s, "tracks": states}))?;
            }
            if let Some(path) = &args.out_video {
                if video.is_none() {
                    video = Some(VideoWriter::create(path, f.image.width(), f.image.height(), source.fps().unwrap_or(25.0))?);
                }
                if let Some(v) = video.as_mut() {
                    let mut frame = f.image;
                    draw_overlay(&mut frame, obs, states, tau);
                    v.write(&frame)?;
                }
            }
            processed += 1;
            last = (f.index as u64, f.time_s);
        }
        Ok(())
    })();
    for e in pipeline.finish(last.0, last.1) {
        events.line(&e)?;
    }
    events.close()?;
    if let Some(s) = frames_out {
        s.close()?;
    }
    // Even after an error mid-stream, the frames processed so far make a valid video.
    if let Some(v) = video {
        v.finish()?;
    }
    let seconds = started.elapsed().as_secs_f64();
    let summary = Summary {
        source: args.source.display().to_string(),
        frames_read: read,
        frames_processed: processed,
        frames_dropped: dropped,
        achieved_fps: processed as f64 / seconds.max(1e-9),
        source_fps: source.fps(),
        people_seen: people.len(),
        engagements,
        seconds,
    };
    eprintln!("{}", serde_json::to_string(&summary)?);
    if let Some(p) = &args.summary {
        beckon_dataset::io::write_atomic(p, |w| {
            serde_json::to_writer_pretty(&mut *w, &summary)?;
            writeln!(w)
        })?;
    }
    outcome
}
