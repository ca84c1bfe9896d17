//! The one frame loop: source -> [`Pipeline`] -> sinks. `beckon run`, `bench run`, `eval trials`
//! and `extract` all go through [`run_frames`]; what differs between them is only which sinks
//! they hand it. A new output is a new [`Sink`], nothing else.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::Instant;

use beckon_perception::PerceptionError;
use beckon_sources::{Source, SourceError};
use image::RgbImage;
use serde::Serialize;

use crate::{Event, EventKind, Pipeline, Step};

/// A request to stop, set from outside the loop (by a signal handler, hence a static): 0 while
/// none, else the signal's number. The loop checks it before every frame and ends as if the
/// source had.
pub type StopRequest = &'static std::sync::atomic::AtomicUsize;

/// How the loop reads its source.
#[derive(Debug, Clone, Copy, Default)]
pub struct LoopConfig {
    /// Stop after this many frames read.
    pub max_frames: Option<usize>,
    /// Behave like a live camera: hold the source's clock (wait for a frame's time) and drop a
    /// frame when the pipeline is behind it.
    pub realtime: bool,
    /// Reopen the source at its end until this many seconds have passed (benchmarks of memory
    /// over time); `None`: one pass.
    pub repeat_for_s: Option<f64>,
    /// End cleanly (sinks finished, engaged tracks disengaged) when this is set.
    pub stop: Option<StopRequest>,
}

/// One frame as the sinks see it. Index and time run on across repeated passes.
#[derive(Debug, Clone, Copy)]
pub struct LoopFrame<'a> {
    /// Frame index from 0 (frames dropped in realtime mode count).
    pub index: u64,
    /// Seconds from the first frame of the first pass, on the source's clock.
    pub time_s: f64,
    /// The pixels.
    pub image: &'a RgbImage,
    /// The source's frame rate, when known.
    pub source_fps: Option<f64>,
}

/// What a run did; written by `beckon run` as its summary line. The field names are public.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RunSummary {
    /// The source as given.
    pub source: String,
    /// Frames read from the source.
    pub frames_read: usize,
    /// Frames the pipeline processed.
    pub frames_processed: usize,
    /// Frames dropped because the pipeline was behind the source's clock (`--realtime`).
    pub frames_dropped: usize,
    /// Processed frames per second of wall time.
    pub achieved_fps: f64,
    /// The source's own rate, when known.
    pub source_fps: Option<f64>,
    /// Distinct track ids seen.
    pub people_seen: usize,
    /// `engage` events.
    pub engagements: usize,
    /// Wall time of the run.
    pub seconds: f64,
    /// The signal that ended the run early and cleanly (2: SIGINT, 15: SIGTERM), if one did.
    pub stop_signal: Option<usize>,
    /// Frames the source's header declares, when it does.
    pub frames_declared: Option<usize>,
    /// The source ended well before the frames its header declares (a truncated or damaged
    /// file): `run` warns and exits with 3.
    pub ended_early: bool,
}

/// A sink could not write.
#[derive(Debug, thiserror::Error)]
pub enum SinkError {
    /// Writing a file or stream failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The output (`-` for standard output).
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Encoding the annotated video failed.
    #[error(transparent)]
    Video(#[from] SourceError),
}

impl SinkError {
    /// An I/O error on the output at `path`.
    pub fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SinkError + '_ {
        move |source| SinkError::Io { path: path.to_owned(), source }
    }
}

/// Why a run stopped before its source ended.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// The source could not be opened or read (an unplugged camera, a corrupt file).
    #[error(transparent)]
    Source(#[from] SourceError),
    /// Perception failed on a frame.
    #[error("{source_name}: frame {frame}: {source}")]
    Perception {
        /// The source as given.
        source_name: String,
        /// The frame.
        frame: u64,
        /// Why.
        #[source]
        source: PerceptionError,
    },
    /// An output failed.
    #[error(transparent)]
    Sink(#[from] SinkError),
}

/// An output of the frame loop.
pub trait Sink {
    /// Takes one processed frame and what the pipeline made of it (its events included).
    fn frame(&mut self, frame: &LoopFrame<'_>, step: &Step) -> Result<(), SinkError>;

    /// The run is over, normally or not: the events of the source's end (engaged tracks
    /// disengage) and the summary. Called exactly once, also after an error, so that what was
    /// written so far is flushed and closed.
    fn finish(&mut self, final_events: &[Event], summary: &RunSummary) -> Result<(), SinkError>;
}

/// Runs `pipeline` over the frames of `source` (opened by the caller, so that a bad source fails
/// before any output exists; `reopen` gives the next pass when `repeat_for_s` asks for one),
/// handing every processed frame to each sink in order. Returns the summary, and the error that
/// ended the run early, if any; the sinks are finished in both cases (the first sink error at
/// finishing is returned when the run was fine).
pub fn run_frames(
    source_name: &str,
    source: Source,
    reopen: &mut dyn FnMut() -> Result<Source, SourceError>,
    pipeline: &mut Pipeline<'_>,
    config: &LoopConfig,
    sinks: &mut [&mut dyn Sink],
) -> (RunSummary, Result<(), RunError>) {
    let started = Instant::now();
    let mut summary = RunSummary {
        source: source_name.to_owned(),
        frames_read: 0,
        frames_processed: 0,
        frames_dropped: 0,
        achieved_fps: 0.0,
        source_fps: None,
        people_seen: 0,
        engagements: 0,
        seconds: 0.0,
        stop_signal: None,
        frames_declared: None,
        ended_early: false,
    };
    let mut people = BTreeSet::new();
    let mut last = (0u64, 0.0f64);
    let mut outcome: Result<(), RunError> = (|| {
        // Index and clock carry on across passes.
        let (mut index_offset, mut time_offset) = (0u64, 0.0f64);
        let mut first = Some(source);
        loop {
            let mut source = match first.take() {
                Some(s) => s,
                None => reopen()?,
            };
            summary.source_fps = source.fps();
            summary.frames_declared = source.len_hint();
            let mut pass_end = (0u64, 0.0f64);
            let mut read_in_pass = 0usize;
            loop {
                if config.max_frames.is_some_and(|m| summary.frames_read >= m) {
                    return Ok(());
                }
                if let Some(signal) = config.stop.map(|s| s.load(std::sync::atomic::Ordering::SeqCst)).filter(|&s| s != 0) {
                    summary.stop_signal = Some(signal);
                    return Ok(());
                }
                let t = Instant::now();
                let Some(f) = source.next_frame()? else { break };
                let decode_ms = t.elapsed().as_secs_f64() * 1e3;
                summary.frames_read += 1;
                read_in_pass += 1;
                let (index, time_s) = (index_offset + f.index as u64, time_offset + f.time_s);
                pass_end = (f.index as u64 + 1, f.time_s);
                // Realtime holds the source's clock: a file is not read faster than it plays...
                let ahead_s = time_s - started.elapsed().as_secs_f64();
                if config.realtime && ahead_s > 0.0 {
                    std::thread::sleep(std::time::Duration::from_secs_f64(ahead_s));
                }
                // ...and a frame the pipeline is already late for is dropped, as a camera would.
                if config.realtime && summary.frames_processed > 0 && started.elapsed().as_secs_f64() > time_s + 1e-3 {
                    summary.frames_dropped += 1;
                    continue;
                }
                let mut step = match f.observations {
                    Some(observed) => pipeline.step_observed(observed, [f.image.width(), f.image.height()], index, time_s),
                    None => pipeline.step(&f.image, index, time_s).map_err(|source| RunError::Perception {
                        source_name: source_name.to_owned(),
                        frame: index,
                        source,
                    })?,
                };
                step.times.decode_ms = decode_ms;
                people.extend(step.observations.iter().filter_map(|o| o.track));
                summary.engagements += step.events.iter().filter(|e| e.event == EventKind::Engage).count();
                let frame = LoopFrame { index, time_s, image: &f.image, source_fps: summary.source_fps };
                for sink in sinks.iter_mut() {
                    sink.frame(&frame, &step)?;
                }
                summary.frames_processed += 1;
                last = (index, time_s);
                if config.repeat_for_s.is_some_and(|s| started.elapsed().as_secs_f64() >= s) {
                    return Ok(());
                }
            }
            // The source said it had more: tolerate a header off by 1 % (+1), not a cut file.
            if let Some(declared) = summary.frames_declared {
                summary.ended_early |= read_in_pass + declared / 100 + 1 < declared;
            }
            index_offset += pass_end.0;
            time_offset += pass_end.1 + 1.0 / summary.source_fps.unwrap_or(30.0);
            if config.repeat_for_s.is_none_or(|s| started.elapsed().as_secs_f64() >= s) || pass_end.0 == 0 {
                return Ok(());
            }
        }
    })();
    let final_events = pipeline.finish(last.0, last.1);
    summary.people_seen = people.len();
    summary.seconds = started.elapsed().as_secs_f64();
    summary.achieved_fps = summary.frames_processed as f64 / summary.seconds.max(1e-9);
    for sink in sinks.iter_mut() {
        // Every sink is finished even when one fails; the run's own error comes first.
        if let Err(e) = sink.finish(&final_events, &summary) {
            if outcome.is_ok() {
                outcome = Err(e.into());
            }
        }
    }
    (summary, outcome)
}
