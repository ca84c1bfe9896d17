//! The one frame loop: source -> [`Pipeline`] -> sinks. `beckon run`, `bench run`, `eval trials`
//! and `extract` all go through [`run_frames`]; what differs between them is only which sinks
//! they hand it. A new output is a new [`Sink`], nothing else.

use beckon_core::time;
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::Instant;

use beckon_perception::PerceptionError;
use beckon_sources::{Source, SourceError};
use image::RgbImage;
use serde::Serialize;

use crate::pipeline::{Done, Submitted};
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
    /// Behave like a live camera: hold the source's clock (wait for a frame's time), and a
    /// frame the pipeline is behind for is held or dropped ([`LateFrames`]).
    pub realtime: bool,
    /// What `realtime` does with a frame the pipeline is behind for.
    pub late_frames: LateFrames,
    /// Reopen the source at its end until this many seconds have passed (benchmarks of memory
    /// over time); `None`: one pass.
    pub repeat_for_s: Option<f64>,
    /// End cleanly (sinks finished, engaged tracks disengaged) when this is set.
    pub stop: Option<StopRequest>,
    /// When the source fails (an unplugged camera), or a source of unknown length ends, reopen
    /// it instead of ending the run (`None`: a fault ends the run with its error).
    pub reconnect: Option<Reconnect>,
}

/// What happens to a frame that comes when the pipeline is already behind the source's clock.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum LateFrames {
    /// Processed without perception ([`Pipeline::push_held`]): it carries the last perceived
    /// frame's people and a probability, the model steps on it, and the run catches up — so
    /// perception runs as often as the CPU allows.
    #[default]
    Hold,
    /// Dropped, as a camera drops frames nobody reads: the outputs skip it.
    Drop,
}

/// How a faulty source is reopened.
#[derive(Debug, Clone, Copy)]
pub struct Reconnect {
    /// Time between attempts to reopen.
    pub every: std::time::Duration,
    /// Told each fault and each return, for a log line (the loop itself prints nothing).
    pub notify: fn(&str),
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
    /// Unix nanoseconds of `time_s` 0 when the source carries absolute stamps (a ROS 2 bag's
    /// images): outputs that stamp their messages keep the source's times.
    pub source_start_unix_ns: Option<i64>,
    /// The camera's coordinate frame as the source names it (a ROS 2 topic's `header.frame_id`).
    pub source_frame_id: Option<&'a str>,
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
    /// Frames dropped because the pipeline was behind the source's clock (`--realtime`), or
    /// skipped by a live source (a ROS 2 topic) because a newer image had come.
    pub frames_dropped: usize,
    /// Frames the pipeline was behind for, processed without perception (`--realtime`).
    #[serde(default)]
    pub frames_held: usize,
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
    /// Times the source was lost and reopened (`--reconnect`).
    pub reconnects: usize,
    /// Frames whose timestamp did not move forward (a stamp out of order, a clock set back):
    /// their time is the previous frame's plus one period instead, so that times never go back
    /// or stand still; `run` warns.
    pub stamps_corrected: usize,
    /// Unix nanoseconds of `time_s` 0 when the source's frames carry absolute stamps (a ROS 2
    /// bag or topic): a frame's stamp is this plus its `time_s`, to line the outputs up with
    /// the robot's other logs.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source_start_unix_ns: Option<i64>,
    /// Messages a live source refused before they were frames: DDS fragments declaring more
    /// than a frame may be, over the reassembly bound, or from an unmatched writer (forged
    /// packets, or a camera beyond the bounds), and samples not readable as the topic's type
    /// (docs/ros2.md). Only when there were any.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub messages_refused: u64,
}

fn is_zero(n: &u64) -> bool {
    *n == 0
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
    /// Another sink's own error (a recorded dataset's, say), kept with its source.
    #[error(transparent)]
    Other(Box<dyn std::error::Error + Send + Sync>),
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

/// The signal a stop request carries, if one has come.
fn requested(stop: Option<StopRequest>) -> Option<usize> {
    stop.map(|s| s.load(std::sync::atomic::Ordering::SeqCst)).filter(|&s| s != 0)
}

/// Calls `reopen` every `r.every` until it gives a source; `None` when a stop request comes first.
fn reopen_until_back(reopen: &mut dyn FnMut() -> Result<Source, SourceError>, r: &Reconnect, stop: Option<StopRequest>) -> Option<Source> {
    let mut told = false;
    loop {
        if requested(stop).is_some() {
            return None;
        }
        match reopen() {
            Ok(s) => return Some(s),
            Err(e) if !told => {
                (r.notify)(&format!("{e} (still trying)"));
                told = true;
            }
            Err(_) => {}
        }
        std::thread::sleep(r.every);
    }
}

/// Hands a finished frame to every sink and counts it.
fn deliver(
    d: Done,
    sinks: &mut [&mut dyn Sink],
    summary: &mut RunSummary,
    people: &mut BTreeSet<u32>,
    last: &mut (u64, f64),
    stamps: &SourceStamps,
) -> Result<(), RunError> {
    let Done { image, index, time_s, step } = d;
    people.extend(step.observations.iter().filter_map(|o| o.track));
    summary.engagements += step.events.iter().filter(|e| e.event == EventKind::Engage).count();
    let frame = LoopFrame {
        index,
        time_s,
        image: &image,
        source_fps: summary.source_fps,
        source_start_unix_ns: stamps.start_unix_ns,
        source_frame_id: stamps.frame_id.as_deref(),
    };
    for sink in sinks.iter_mut() {
        sink.frame(&frame, &step)?;
    }
    summary.frames_processed += 1;
    *last = (index, time_s);
    Ok(())
}

/// What the first pass's source says of its stamps, once its first frame is read.
#[derive(Debug, Default)]
struct SourceStamps {
    start_unix_ns: Option<i64>,
    frame_id: Option<String>,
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
        frames_held: 0,
        achieved_fps: 0.0,
        source_fps: None,
        people_seen: 0,
        engagements: 0,
        seconds: 0.0,
        stop_signal: None,
        frames_declared: None,
        ended_early: false,
        reconnects: 0,
        stamps_corrected: 0,
        source_start_unix_ns: None,
        messages_refused: 0,
    };
    let mut people = BTreeSet::new();
    let mut last_time_s = f64::NEG_INFINITY;
    let mut last = (0u64, 0.0f64);
    // The first pass's: times run on across passes from its time 0.
    let mut stamps = SourceStamps::default();
    let mut outcome: Result<(), RunError> = (|| {
        // Index and clock carry on across passes.
        let (mut index_offset, mut time_offset) = (0u64, 0.0f64);
        let mut first = Some(source);
        // Set while the source is lost: when it was lost, on the wall clock.
        let mut lost_at: Option<Instant> = None;
        loop {
            let mut source = match (first.take(), lost_at, config.reconnect) {
                (Some(s), _, _) => s,
                (None, Some(since), Some(r)) => {
                    let Some(s) = reopen_until_back(reopen, &r, config.stop) else {
                        summary.stop_signal = requested(config.stop);
                        return Ok(());
                    };
                    // The frames the outage would have had count, so the runtime forgets the
                    // people it was tracking (they may be gone) instead of joining two moments.
                    let outage_s = since.elapsed().as_secs_f64();
                    index_offset += time::frames_in(outage_s, s.fps().unwrap_or(time::UNSTATED_SOURCE_RATE_HZ)).round() as u64;
                    time_offset += outage_s;
                    summary.reconnects += 1;
                    (r.notify)(&format!("{source_name}: the source is back after {outage_s:.1} s"));
                    lost_at = None;
                    s
                }
                (None, _, _) => reopen()?,
            };
            summary.source_fps = source.fps();
            summary.frames_declared = source.len_hint();
            let mut pass_end = (0u64, 0.0f64);
            let mut read_in_pass = 0usize;
            let mut skipped_in_pass = 0usize;
            loop {
                if config.max_frames.is_some_and(|m| summary.frames_read >= m) {
                    return Ok(());
                }
                if let Some(signal) = requested(config.stop) {
                    summary.stop_signal = Some(signal);
                    return Ok(());
                }
                let t = Instant::now();
                let read = source.next_frame();
                summary.messages_refused = summary.messages_refused.max(source.refused());
                let next = match (read, config.reconnect) {
                    (Ok(f), _) => f,
                    (Err(e), Some(r)) => {
                        (r.notify)(&format!("{e}: the source is lost; reopening every {:.1} s", r.every.as_secs_f64()));
                        lost_at = Some(Instant::now());
                        break;
                    }
                    (Err(e), None) => return Err(e.into()),
                };
                // A live source's skipped frames count as dropped, as they happen.
                summary.frames_dropped += source.skipped().saturating_sub(skipped_in_pass);
                skipped_in_pass = source.skipped();
                let Some(f) = next else {
                    // A live topic ends when asked to stop while it waits for an image.
                    if let Some(signal) = requested(config.stop) {
                        summary.stop_signal = Some(signal);
                        return Ok(());
                    }
                    // A live source (no length) that ends has gone away too.
                    if let (Some(r), None) = (config.reconnect, source.len_hint()) {
                        (r.notify)(&format!("{source_name}: the source ended; reopening every {:.1} s", r.every.as_secs_f64()));
                        lost_at = Some(Instant::now());
                    }
                    break;
                };
                let decode_ms = t.elapsed().as_secs_f64() * 1e3;
                summary.frames_read += 1;
                if summary.frames_read == 1 {
                    stamps = SourceStamps { start_unix_ns: source.start_unix_ns(), frame_id: source.frame_id() };
                    summary.source_start_unix_ns = stamps.start_unix_ns;
                }
                read_in_pass += 1;
                let period_s = time::period_s(summary.source_fps.filter(|f| *f > 0.0).unwrap_or(time::UNSTATED_SOURCE_RATE_HZ));
                let (index, mut time_s) = (index_offset + f.index as u64, time_offset + f.time_s);
                if summary.frames_read > 1 && time_s.partial_cmp(&last_time_s) != Some(std::cmp::Ordering::Greater) {
                    // Kept monotonic: every output, the model's clock and a recording read it.
                    time_s = last_time_s + period_s;
                    summary.stamps_corrected += 1;
                }
                last_time_s = time_s;
                let mut f = f;
                f.time_s = time_s - time_offset;
                pass_end = (f.index as u64 + 1, f.time_s);
                // Realtime holds the source's clock: a file is not read faster than it plays...
                // (a live source is that clock: it gives a frame when one comes, the newest).
                let realtime = config.realtime && !source.is_live();
                let ahead_s = time_s - started.elapsed().as_secs_f64();
                if realtime && ahead_s > 0.0 {
                    std::thread::sleep(std::time::Duration::from_secs_f64(ahead_s));
                }
                // ...and a frame the pipeline is behind for — the next one is already due — is
                // dropped, as a camera would. Lateness within one frame period is the jitter of
                // waking up and of uneven frames, not being behind.
                let behind = realtime && summary.frames_processed > 0 && started.elapsed().as_secs_f64() > time_s + period_s;
                if behind && config.late_frames == LateFrames::Drop {
                    summary.frames_dropped += 1;
                    continue;
                }
                let submitted = Submitted { frame: f, index, time_s, decode_ms, read_at: t };
                let pushed = if behind {
                    summary.frames_held += 1;
                    pipeline.push_held(submitted)
                } else {
                    pipeline.push(submitted)
                };
                let done = pushed.map_err(|source| RunError::Perception { source_name: source_name.to_owned(), frame: index, source })?;
                for d in done {
                    deliver(d, sinks, &mut summary, &mut people, &mut last, &stamps)?;
                }
                if config.repeat_for_s.is_some_and(|s| started.elapsed().as_secs_f64() >= s) {
                    return Ok(());
                }
            }
            // The source said it had more: tolerate a header off by 1 % (+1), not a cut file.
            if let Some(declared) = summary.frames_declared {
                summary.ended_early |= read_in_pass + declared / 100 + 1 < declared;
            }
            summary.ended_early |= source.cut_off();
            // A live source measures its rate as frames come.
            summary.source_fps = summary.source_fps.or_else(|| source.fps());
            index_offset += pass_end.0;
            time_offset += pass_end.1 + time::period_s(summary.source_fps.unwrap_or(time::UNSTATED_SOURCE_RATE_HZ));
            if lost_at.is_some() {
                continue;
            }
            if config.repeat_for_s.is_none_or(|s| started.elapsed().as_secs_f64() >= s) || pass_end.0 == 0 {
                return Ok(());
            }
        }
    })();
    // Frames still in flight with perception workers are finished and handed over in order
    // (after an error too: they were read before it).
    match pipeline.flush() {
        Ok(done) => {
            for d in done {
                if let Err(e) = deliver(d, sinks, &mut summary, &mut people, &mut last, &stamps) {
                    outcome = outcome.and(Err(e));
                    break;
                }
            }
        }
        Err(source) => outcome = outcome.and(Err(RunError::Perception { source_name: source_name.to_owned(), frame: last.0 + 1, source })),
    }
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

#[cfg(test)]
mod tests {
    use super::*;
    use beckon_core::{Frame, Observation, Session, SessionMeta, KEYPOINTS};
    use beckon_sources::Recorded;
    use std::sync::atomic::{AtomicUsize, Ordering};

    fn checkpoint() -> beckon_intent::LiveCheckpoint {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/default.bkn");
        beckon_intent::load(&path).unwrap()
    }

    /// 30 frames of one person standing still.
    fn recorded() -> Source {
        Source::Recorded(Recorded::new(still_person(), 10.0))
    }

    /// The session of [`recorded`].
    fn still_person() -> Session {
        let person = Observation {
            track: Some(1),
            box_in_image: [100.0, 50.0, 200.0, 400.0],
            score: None,
            keypoints_in_image: [[150.0, 200.0, 0.9]; KEYPOINTS],
            emotion: None,
            label: None,
        };
        let frames = (0..30).map(|f| Frame { frame: f, time_s: None, persons: vec![person.clone()] }).collect();
        let meta = SessionMeta { id: "s".into(), scene: None, recorded: None, source: "t".into(), image_size: Some([640, 480]), fps: None };
        Session { meta, frames }
    }

    /// A folder whose only frame is not an image: reading it fails, as an unplugged camera does.
    fn failing(name: &str) -> (PathBuf, Source) {
        let dir = std::env::temp_dir().join(format!("beckon-loop-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("0000.png"), b"not a png").unwrap();
        let source = Source::open(&dir).unwrap();
        (dir, source)
    }

    #[derive(Default)]
    struct Indices(Vec<u64>);

    impl Sink for Indices {
        fn frame(&mut self, frame: &LoopFrame<'_>, _: &Step) -> Result<(), SinkError> {
            self.0.push(frame.index);
            Ok(())
        }
        fn finish(&mut self, _: &[Event], _: &RunSummary) -> Result<(), SinkError> {
            Ok(())
        }
    }

    static NOTES: AtomicUsize = AtomicUsize::new(0);

    #[test]
    fn a_lost_source_ends_the_run_or_with_reconnect_comes_back() {
        let ckpt = checkpoint();
        let rule = ckpt.header.engagement_rule(None);
        // Without --reconnect the fault is the run's error, after the sinks are finished.
        let (dir, source) = failing("plain");
        let mut pipeline = Pipeline::recorded(&ckpt, rule);
        let (summary, outcome) = run_frames("cam", source, &mut || Ok(recorded()), &mut pipeline, &LoopConfig::default(), &mut []);
        assert!(matches!(outcome, Err(RunError::Source(SourceError::Frame { .. }))), "{outcome:?}");
        assert_eq!(summary.frames_processed, 0);

        // With it: two attempts find nothing (the device is gone), the third gets it back.
        let (_, source) = failing("plain");
        let mut attempts = 0;
        let mut reopen = || {
            attempts += 1;
            if attempts <= 2 {
                Err(SourceError::Open { path: "cam".into(), detail: "no such device".into() })
            } else {
                Ok(recorded())
            }
        };
        let config = LoopConfig {
            reconnect: Some(Reconnect {
                every: std::time::Duration::from_millis(20),
                notify: |_| {
                    NOTES.fetch_add(1, Ordering::SeqCst);
                },
            }),
            ..LoopConfig::default()
        };
        let mut pipeline = Pipeline::recorded(&ckpt, rule);
        let mut seen = Indices::default();
        let (summary, outcome) = run_frames("cam", source, &mut reopen, &mut pipeline, &config, &mut [&mut seen]);
        outcome.unwrap();
        assert_eq!(summary.reconnects, 1);
        assert_eq!(summary.frames_processed, 30, "every frame of the returned source");
        // Lost, still trying (told once), back.
        assert_eq!(NOTES.load(Ordering::SeqCst), 3);
        assert_eq!(attempts, 3);
        assert!(seen.0.windows(2).all(|w| w[1] == w[0] + 1), "indices run on");

        // Ctrl-C while waiting for the device ends the run cleanly.
        static STOP: AtomicUsize = AtomicUsize::new(0);
        let (_, source) = failing("plain");
        let mut never = || {
            STOP.store(2, Ordering::SeqCst);
            Err(SourceError::Open { path: "cam".into(), detail: "no such device".into() })
        };
        let config = LoopConfig { stop: Some(&STOP), ..config };
        let (summary, outcome) = run_frames("cam", source, &mut never, &mut pipeline, &config, &mut []);
        outcome.unwrap();
        assert_eq!((summary.stop_signal, summary.reconnects), (Some(2), 0));
        let _ = std::fs::remove_dir_all(dir);
    }

    #[derive(Default)]
    struct Times(Vec<f64>);

    impl Sink for Times {
        fn frame(&mut self, frame: &LoopFrame<'_>, _: &Step) -> Result<(), SinkError> {
            self.0.push(frame.time_s);
            Ok(())
        }
        fn finish(&mut self, _: &[Event], _: &RunSummary) -> Result<(), SinkError> {
            Ok(())
        }
    }

    #[test]
    fn timestamps_that_go_back_are_kept_monotonic_and_counted() {
        let ckpt = checkpoint();
        let rule = ckpt.header.engagement_rule(None);
        // A clock set back after frame 9 (times 5.0 s .. then 0.0 s ..), and one stamp repeated.
        let mut session = still_person();
        for f in &mut session.frames {
            f.time_s = Some(if f.frame < 10 { 5.0 + f64::from(f.frame) / 10.0 } else { f64::from(f.frame - 10) / 10.0 });
        }
        session.frames[3].time_s = session.frames[2].time_s;
        let source = Source::Recorded(Recorded::new(session, 10.0));
        let mut pipeline = Pipeline::recorded(&ckpt, rule);
        let mut times = Times::default();
        let (summary, outcome) = run_frames("s", source, &mut || Ok(recorded()), &mut pipeline, &LoopConfig::default(), &mut [&mut times]);
        outcome.unwrap();
        assert!(times.0.windows(2).all(|w| w[1] > w[0]), "{:?}", times.0);
        // Frame 3 (a repeat) and frames 10.. until the set-back clock passes the last time.
        assert!(summary.stamps_corrected >= 2, "{summary:?}");
        assert!(times.0.iter().all(|&t| t >= 5.0), "no frame at time 0: {:?}", times.0);
    }
}
