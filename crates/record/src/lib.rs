//! Recording: each run appended as a session of a Beckon dataset (`beckon run --record DIR`),
//! the tracked observations `extract` writes with the source's frame times, the image size and
//! rate; with `--record-video` also the source's frames as a video beside the session, for
//! labelling. People's images are kept only when asked for: without it, no pixel is stored.
//!
//! A sink of the one frame loop. A session is complete or absent: frames go to a hidden
//! temporary ([`beckon_dataset::native::SessionRecorder`]) renamed and listed in the manifest at
//! the end of the run (Ctrl-C and source errors end runs normally); a killed run leaves only
//! hidden temporaries, which the next recording into the folder removes.

use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

use beckon_core::SessionMeta;
use beckon_dataset::native::SessionRecorder;
use beckon_runtime::{Event, LoopFrame, RunSummary, Sink, SinkError, Step};
use beckon_sources::VideoWriter;

/// What to record besides the tracked observations.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RecordConfig {
    /// Also the source's frames, as `sessions/ID.mp4`.
    pub video: bool,
    /// Faces blurred in that video (`--blur-faces`).
    pub blur_faces: bool,
    /// The session's scene, when given.
    pub scene: Option<String>,
}

/// The sink of `run --record`: the run as one session of the dataset in `dir`, created at the
/// first frame (named by the run's start time, UTC: `YYYYMMDD_HHMMSS`, as the release's are).
#[derive(Debug)]
pub struct RecordSink {
    dir: PathBuf,
    source: String,
    config: RecordConfig,
    started: SystemTime,
    recorder: Option<SessionRecorder>,
    /// The session's id, kept after the recorder is finished.
    id: Option<String>,
    video: Option<(VideoWriter, String)>,
    canvas: image::RgbImage,
}

fn dataset_error(e: beckon_dataset::DatasetError) -> SinkError {
    SinkError::Other(Box::new(e))
}

impl RecordSink {
    /// Records the run of `source` (as given, its file name kept) into the dataset in `dir`.
    pub fn new(dir: &Path, source: &str, config: RecordConfig) -> Self {
        let name = Path::new(source).file_name().map_or_else(|| source.to_owned(), |n| n.to_string_lossy().into_owned());
        Self {
            dir: dir.to_owned(),
            source: name,
            config,
            started: SystemTime::now(),
            recorder: None,
            id: None,
            video: None,
            canvas: image::RgbImage::new(0, 0),
        }
    }

    /// The session's id, once the first frame has come.
    pub fn session_id(&self) -> Option<&str> {
        self.id.as_deref()
    }
}

/// `(YYYYMMDD_HHMMSS, YYYY-MM-DDTHH:MM:SS)` of `t` in UTC.
pub fn utc_names(t: SystemTime) -> (String, String) {
    let secs = t.duration_since(UNIX_EPOCH).map_or(0, |d| d.as_secs());
    let (days, rem) = ((secs / 86_400) as i64, secs % 86_400);
    // Days since 1970-01-01 to a civil date (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    let (h, m, s) = (rem / 3600, rem / 60 % 60, rem % 60);
    (format!("{year:04}{month:02}{day:02}_{h:02}{m:02}{s:02}"), format!("{year:04}-{month:02}-{day:02}T{h:02}:{m:02}:{s:02}"))
}

impl Sink for RecordSink {
    fn frame(&mut self, frame: &LoopFrame<'_>, step: &Step) -> Result<(), SinkError> {
        if self.recorder.is_none() {
            let (id, recorded) = utc_names(self.started);
            let meta = SessionMeta {
                id,
                scene: self.config.scene.clone(),
                recorded: Some(recorded),
                source: self.source.clone(),
                image_size: Some([frame.image.width(), frame.image.height()]),
                fps: frame.source_fps,
            };
            let recorder = SessionRecorder::create(&self.dir, meta).map_err(dataset_error)?;
            if self.config.video {
                let name = format!("sessions/{}.mp4", recorder.id());
                let writer = VideoWriter::create(
                    &self.dir.join(&name),
                    frame.image.width(),
                    frame.image.height(),
                    frame.source_fps.unwrap_or(25.0),
                )?;
                self.video = Some((writer, name));
            }
            self.id = Some(recorder.id().to_owned());
            self.recorder = Some(recorder);
        }
        if let Some((writer, _)) = &mut self.video {
            if self.config.blur_faces {
                beckon_runtime::overlay::copy_into(&mut self.canvas, frame.image);
                beckon_runtime::overlay::blur_faces(&mut self.canvas, &step.observations);
                writer.write(&self.canvas)?;
            } else {
                writer.write(frame.image)?;
            }
        }
        match &mut self.recorder {
            Some(r) => r.push(Some(frame.time_s), &step.observations).map_err(dataset_error),
            None => Ok(()),
        }
    }

    fn finish(&mut self, _: &[Event], _: &RunSummary) -> Result<(), SinkError> {
        // The video first: the session is listed only with everything it names in place.
        let video = match self.video.take() {
            Some((writer, name)) => {
                writer.finish()?;
                Some(name)
            }
            None => None,
        };
        match self.recorder.take() {
            Some(r) => r.finish(video).map(|_| ()).map_err(dataset_error),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn session_names_are_the_utc_start_time() {
        assert_eq!(utc_names(UNIX_EPOCH), ("19700101_000000".into(), "1970-01-01T00:00:00".into()));
        // 2026-12-20 18:30:05 UTC; and a leap day.
        let t = UNIX_EPOCH + std::time::Duration::from_secs(1_797_791_405);
        assert_eq!(utc_names(t).0, "20261220_183005");
        let leap = UNIX_EPOCH + std::time::Duration::from_secs(951_782_400);
        assert_eq!(utc_names(leap).1, "2000-02-29T00:00:00");
    }
}
