//! The outputs of `beckon run`, each a [`Sink`] of the one frame loop.

use std::io::Write;
use std::path::{Path, PathBuf};

use beckon_sources::VideoWriter;
use serde::Serialize;

use crate::frame_loop::{LoopFrame, RunSummary, Sink, SinkError};
use crate::{Event, Step, TrackState};

/// Where JSON lines go.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LinesTarget {
    /// Standard output, one flushed line at a time (`-`).
    Stdout,
    /// A file, complete under its name when the run ends (a FIFO or device: written in place,
    /// line by line).
    File(PathBuf),
}

impl LinesTarget {
    /// `-` is standard output, anything else a file path.
    pub fn parse(spec: &str) -> Self {
        Self::of_path(std::path::Path::new(spec))
    }

    /// As [`parse`](Self::parse), for a path of any bytes.
    pub fn of_path(path: &std::path::Path) -> Self {
        if path == std::path::Path::new("-") {
            LinesTarget::Stdout
        } else {
            LinesTarget::File(path.to_owned())
        }
    }
}

/// JSON lines, each flushed as it is written: to standard output, to a FIFO or device in place,
/// or to a temporary beside a regular file that is renamed into place when closed (a symlink's
/// target is replaced; see [`beckon_core::atomic`]).
#[derive(Debug)]
pub struct JsonLines {
    path: PathBuf,
    out: Option<LinesOut>,
}

#[derive(Debug)]
enum LinesOut {
    Stdout,
    File(beckon_core::atomic::OutputFile),
}

impl JsonLines {
    /// Opens the target; a file's temporary is created now, so a bad path fails before work.
    pub fn open(target: &LinesTarget) -> Result<Self, SinkError> {
        match target {
            LinesTarget::Stdout => Ok(Self { path: PathBuf::from("-"), out: Some(LinesOut::Stdout) }),
            LinesTarget::File(path) => {
                let f = beckon_core::atomic::OutputFile::create(path).map_err(SinkError::io(path))?;
                Ok(Self { path: path.clone(), out: Some(LinesOut::File(f)) })
            }
        }
    }

    /// Writes one value as a line and flushes it.
    pub fn line(&mut self, value: &impl Serialize) -> Result<(), SinkError> {
        let result = serde_json::to_string(value).map_err(std::io::Error::from).and_then(|text| match &mut self.out {
            Some(LinesOut::Stdout) => {
                let mut out = std::io::stdout().lock();
                writeln!(out, "{text}").and_then(|()| out.flush())
            }
            Some(LinesOut::File(f)) => writeln!(f, "{text}").and_then(|()| f.flush()),
            None => Err(std::io::Error::other("already closed")),
        });
        result.map_err(SinkError::io(&self.path))
    }

    /// Syncs and renames a file into place; a second call does nothing.
    pub fn close(&mut self) -> Result<(), SinkError> {
        if let Some(LinesOut::File(mut f)) = self.out.take() {
            f.commit().map_err(SinkError::io(&self.path))?;
        }
        Ok(())
    }
}

/// `engage` / `disengage` events as JSON lines (see [`Event`]).
#[derive(Debug)]
pub struct EventsSink(JsonLines);

impl EventsSink {
    /// Events to `target`.
    pub fn open(target: &LinesTarget) -> Result<Self, SinkError> {
        JsonLines::open(target).map(Self)
    }
}

impl Sink for EventsSink {
    fn frame(&mut self, _: &LoopFrame<'_>, step: &Step) -> Result<(), SinkError> {
        step.events.iter().try_for_each(|e| self.0.line(e))
    }

    fn finish(&mut self, final_events: &[Event], _: &RunSummary) -> Result<(), SinkError> {
        final_events.iter().try_for_each(|e| self.0.line(e))?;
        self.0.close()
    }
}

/// One line per processed frame: `{"frame","time_s","tracks":[TrackState]}`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FrameRecord<'a> {
    /// Frame index.
    pub frame: u64,
    /// Seconds from the start.
    pub time_s: f64,
    /// Every track seen in the frame.
    pub tracks: &'a [TrackState],
    /// Not perceived (`--perceive-every`): the tracks' boxes and features are the last
    /// perceived frame's. Written only when true.
    #[serde(skip_serializing_if = "std::ops::Not::not")]
    pub held: bool,
    /// Model steps the frame took on the model's clock; written only when not 1 (0: a frame
    /// between steps of a source faster than the model; 2 or more: a slower one, or a drop).
    #[serde(skip_serializing_if = "is_one")]
    pub model_steps: u64,
}

fn is_one(n: &u64) -> bool {
    *n == 1
}

/// Per-frame records as JSON lines.
#[derive(Debug)]
pub struct FramesSink(JsonLines);

impl FramesSink {
    /// Frame records to `path`.
    pub fn open(path: &Path) -> Result<Self, SinkError> {
        JsonLines::open(&LinesTarget::File(path.to_owned())).map(Self)
    }
}

impl Sink for FramesSink {
    fn frame(&mut self, frame: &LoopFrame<'_>, step: &Step) -> Result<(), SinkError> {
        self.0.line(&FrameRecord {
            frame: frame.index,
            time_s: frame.time_s,
            tracks: &step.states,
            held: step.held,
            model_steps: step.model_steps,
        })
    }

    fn finish(&mut self, _: &[Event], _: &RunSummary) -> Result<(), SinkError> {
        self.0.close()
    }
}

/// The annotated video (boxes, skeletons, intent bars; see [`crate::overlay::draw_overlay`]), created at the
/// first frame with its size and the source's rate (25 fps when unknown).
#[derive(Debug)]
pub struct VideoSink {
    path: PathBuf,
    tau: f32,
    writer: Option<VideoWriter>,
    /// The frame being annotated, reused so that no frame allocates.
    canvas: image::RgbImage,
    /// Faces blurred before anything else.
    blur_faces: bool,
}

impl VideoSink {
    /// A video to `path`, the intent bars ticked at `tau`.
    pub fn new(path: &Path, tau: f32) -> Self {
        Self { path: path.to_owned(), tau, writer: None, canvas: image::RgbImage::new(0, 0), blur_faces: false }
    }

    /// With every face blurred before the frame is drawn on and encoded (`--blur-faces`).
    pub fn blurring_faces(self, on: bool) -> Self {
        Self { blur_faces: on, ..self }
    }
}

impl Sink for VideoSink {
    fn frame(&mut self, frame: &LoopFrame<'_>, step: &Step) -> Result<(), SinkError> {
        let writer = match &mut self.writer {
            Some(w) => w,
            None => self.writer.insert(VideoWriter::create(
                &self.path,
                frame.image.width(),
                frame.image.height(),
                frame.source_fps.unwrap_or(beckon_core::time::UNSTATED_SOURCE_RATE_HZ),
            )?),
        };
        crate::overlay::copy_into(&mut self.canvas, frame.image);
        crate::overlay::annotate(&mut self.canvas, &step.observations, &step.states, self.tau, self.blur_faces);
        Ok(writer.write(&self.canvas)?)
    }

    fn finish(&mut self, _: &[Event], _: &RunSummary) -> Result<(), SinkError> {
        // Even after an error mid-stream, the frames so far make a valid video.
        match self.writer.take() {
            Some(w) => Ok(w.finish()?),
            None => Ok(()),
        }
    }
}

/// The run's summary as pretty JSON, written at the end into an output opened at the start (so
/// a folder that cannot be written fails before the run, not after it).
#[derive(Debug)]
pub struct SummarySink {
    path: PathBuf,
    out: Option<beckon_core::atomic::OutputFile>,
}

impl SummarySink {
    /// The summary to `path`; its temporary is created now.
    pub fn open(path: &Path) -> Result<Self, SinkError> {
        let out = beckon_core::atomic::OutputFile::create(path).map_err(SinkError::io(path))?;
        Ok(Self { path: path.to_owned(), out: Some(out) })
    }
}

impl Sink for SummarySink {
    fn frame(&mut self, _: &LoopFrame<'_>, _: &Step) -> Result<(), SinkError> {
        Ok(())
    }

    fn finish(&mut self, _: &[Event], summary: &RunSummary) -> Result<(), SinkError> {
        let Some(mut out) = self.out.take() else { return Ok(()) };
        serde_json::to_writer_pretty(&mut out, summary)
            .map_err(std::io::Error::from)
            .and_then(|()| writeln!(out))
            .and_then(|()| out.commit())
            .map_err(SinkError::io(&self.path))
    }
}

/// Collects every processed frame's tracked observations as a recorded session's frames
/// (`beckon extract`): the same frames a dataset reader would give back.
#[derive(Debug, Default)]
pub struct SessionSink {
    /// The frames so far, renumbered from 0.
    pub frames: Vec<beckon_core::Frame>,
    /// The image size of the first frame.
    pub image_size: Option<[u32; 2]>,
}

impl Sink for SessionSink {
    fn frame(&mut self, frame: &LoopFrame<'_>, step: &Step) -> Result<(), SinkError> {
        self.image_size.get_or_insert([frame.image.width(), frame.image.height()]);
        // Without a frame rate, times are only frame counts: leave them out.
        let time_s = frame.source_fps.is_some().then_some(frame.time_s);
        self.frames.push(beckon_core::Frame { frame: self.frames.len() as u32, time_s, persons: step.observations.clone() });
        Ok(())
    }

    fn finish(&mut self, _: &[Event], _: &RunSummary) -> Result<(), SinkError> {
        Ok(())
    }
}
