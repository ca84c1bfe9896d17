//! The paper's deployment protocol (Table III) on videos: each trial is a video labelled
//! `interaction` or `no_interaction`; the live pipeline runs on it through the one frame loop,
//! and the trial counts as detected when an `engage` event fires.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use beckon_core::Machine;
use beckon_runtime::{run_frames, Event, EventKind, LoopConfig, LoopFrame, Pipeline, RunError, RunSummary, Sink, SinkError, Step};
use beckon_sources::Source;
use serde::{Deserialize, Serialize};

use crate::metrics::Confusion;

/// A trial's label.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrialLabel {
    /// Someone in the video intends to interact.
    Interaction,
    /// No one does.
    NoInteraction,
}

/// One row of a trials file.
#[derive(Debug, Clone, PartialEq)]
pub struct TrialSpec {
    /// The video (relative paths are taken from the trials file's folder).
    pub video: PathBuf,
    /// Its label.
    pub label: TrialLabel,
}

/// A trials file could not be read.
#[derive(Debug, thiserror::Error)]
pub enum TrialsError {
    /// The file itself.
    #[error("{}: {source}", path.display())]
    Read {
        /// The trials file.
        path: PathBuf,
        /// Why.
        #[source]
        source: csv::Error,
    },
    /// A row is wrong.
    #[error("{}: line {line}: {detail}", path.display())]
    Row {
        /// The trials file.
        path: PathBuf,
        /// 1-based line.
        line: u64,
        /// What is wrong.
        detail: String,
    },
    /// No rows.
    #[error("{}: no trials", path.display())]
    Empty {
        /// The trials file.
        path: PathBuf,
    },
    /// A trial's run failed.
    #[error(transparent)]
    Run(#[from] RunError),
    /// The perception models could not be loaded.
    #[error(transparent)]
    Perception(#[from] beckon_perception::PerceptionError),
    /// The report or its plot could not be written.
    #[error(transparent)]
    Report(#[from] crate::EvalError),
}

/// The longest trials file read: some hundred thousand rows.
const MAX_TRIALS_BYTES: u64 = 16 << 20;

/// Reads a trials CSV: rows `video,label` with label `interaction` or `no_interaction`; an
/// optional header row `video,label`; a line starting with `#` is a comment, and so is
/// anything after a `#` that follows the label.
pub fn read_trials(path: &Path) -> Result<Vec<TrialSpec>, TrialsError> {
    let read_err = |source| TrialsError::Read { path: path.to_owned(), source };
    // Read with a bound first: a device or pipe that never ends (/dev/zero) is one endless
    // record to a CSV reader, and would be held whole.
    let mut bytes = Vec::new();
    std::fs::File::open(path)
        .and_then(|f| std::io::Read::read_to_end(&mut std::io::Read::take(f, MAX_TRIALS_BYTES + 1), &mut bytes))
        .map_err(|e| read_err(csv::Error::from(e)))?;
    if bytes.len() as u64 > MAX_TRIALS_BYTES {
        return Err(TrialsError::Row {
            path: path.to_owned(),
            line: 1,
            detail: format!("the file is longer than {} MiB: not a list of trials", MAX_TRIALS_BYTES >> 20),
        });
    }
    let mut reader =
        csv::ReaderBuilder::new().has_headers(false).comment(Some(b'#')).trim(csv::Trim::All).flexible(true).from_reader(bytes.as_slice());
    let base = path.parent().unwrap_or(Path::new("."));
    let mut out = Vec::new();
    for (i, record) in reader.records().enumerate() {
        let record = record.map_err(read_err)?;
        let line = record.position().map_or(i as u64 + 1, |p| p.line());
        let row = |detail: String| TrialsError::Row { path: path.to_owned(), line, detail };
        if record.len() != 2 {
            return Err(row(format!("expected 2 fields `video,label`, found {}", record.len())));
        }
        // A `#` after the label starts a trailing comment.
        let (video, label) = (&record[0], record[1].split('#').next().unwrap_or("").trim());
        let label = match label {
            "interaction" => TrialLabel::Interaction,
            "no_interaction" => TrialLabel::NoInteraction,
            l if out.is_empty() && i == 0 && l.eq_ignore_ascii_case("label") => continue,
            other => return Err(row(format!("label `{other}` is not `interaction` or `no_interaction`"))),
        };
        if video.is_empty() {
            return Err(row("no video path".into()));
        }
        let video = Path::new(video);
        out.push(TrialSpec { video: if video.is_absolute() { video.to_owned() } else { base.join(video) }, label });
    }
    if out.is_empty() {
        return Err(TrialsError::Empty { path: path.to_owned() });
    }
    Ok(out)
}

/// One trial's outcome.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialOutcome {
    /// The video.
    pub video: String,
    /// Its label.
    pub label: TrialLabel,
    /// Whether an `engage` fired.
    pub detected: bool,
    /// Seconds from the first frame to the first `engage`.
    pub time_to_engage_s: Option<f64>,
    /// The frame of the first `engage`.
    pub first_engage_frame: Option<u64>,
    /// `engage` events.
    pub engagements: usize,
    /// Frames processed.
    pub frames: usize,
}

/// The trial-level confusion counts as `trials.json` spells them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct TrialCounts {
    /// Interactions engaged.
    pub tp: usize,
    /// No-interaction trials engaged.
    pub fp: usize,
    /// No-interaction trials not engaged.
    pub tn: usize,
    /// Interactions not engaged.
    #[serde(rename = "fn")]
    pub fn_: usize,
}

/// `trials.json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TrialsReport {
    /// The trials file.
    pub trials_file: String,
    /// The intent checkpoint.
    pub model: String,
    /// The threshold used.
    pub tau: f32,
    /// YOLO input side.
    pub size: u32,
    /// How frames were padded for YOLO (`fitted` or `square`).
    pub yolo_input: &'static str,
    /// Counts.
    pub confusion: TrialCounts,
    /// Trial-level accuracy.
    pub accuracy: f64,
    /// Precision.
    pub precision: f64,
    /// Recall.
    pub recall: f64,
    /// F1.
    pub f1: f64,
    /// Every trial.
    pub trials: Vec<TrialOutcome>,
    /// Wall time.
    pub seconds: f64,
    /// Where it ran.
    pub machine: Machine,
}

impl From<Confusion> for TrialCounts {
    fn from(c: Confusion) -> Self {
        Self { tp: c.tp, fp: c.fp, tn: c.tn, fn_: c.fn_ }
    }
}

impl TrialsReport {
    /// The confusion as the metrics module counts it.
    pub fn confusion(&self) -> Confusion {
        let c = self.confusion;
        Confusion { tp: c.tp, fp: c.fp, tn: c.tn, fn_: c.fn_ }
    }
}

/// Records the first `engage` of a trial.
#[derive(Debug, Default)]
struct EngageRecorder {
    start_s: Option<f64>,
    first: Option<(f64, u64)>,
    engagements: usize,
}

impl Sink for EngageRecorder {
    fn frame(&mut self, frame: &LoopFrame<'_>, step: &Step) -> Result<(), SinkError> {
        let t0 = *self.start_s.get_or_insert(frame.time_s);
        for e in step.events.iter().filter(|e| e.event == EventKind::Engage) {
            self.engagements += 1;
            self.first.get_or_insert((e.time_s - t0, e.frame));
        }
        Ok(())
    }

    fn finish(&mut self, _: &[Event], _: &RunSummary) -> Result<(), SinkError> {
        Ok(())
    }
}

/// How the trials are run.
#[derive(Debug, Clone)]
pub struct TrialsConfig {
    /// The trials file (for the report).
    pub trials_file: PathBuf,
    /// The checkpoint (for the report).
    pub model: PathBuf,
    /// The threshold.
    pub tau: f32,
    /// YOLO input side (for the report).
    pub size: u32,
    /// How frames are padded for YOLO (for the report).
    pub yolo_input: beckon_perception::YoloShape,
    /// Intra-op threads (for the report).
    pub threads: usize,
    /// Stop each trial after this many frames.
    pub max_frames: Option<usize>,
}

/// Runs every trial with a fresh pipeline from `new_pipeline` (no track or state carries over
/// between videos), calling `progress` after each.
pub fn run_trials<'c>(
    trials: &[TrialSpec],
    config: &TrialsConfig,
    new_pipeline: &mut dyn FnMut() -> Result<Pipeline<'c>, TrialsError>,
    progress: &mut dyn FnMut(usize, &TrialOutcome),
) -> Result<TrialsReport, TrialsError> {
    let started = Instant::now();
    let mut outcomes = Vec::with_capacity(trials.len());
    for (k, trial) in trials.iter().enumerate() {
        let mut pipeline = new_pipeline()?;
        let mut recorder = EngageRecorder::default();
        let loop_config = LoopConfig { max_frames: config.max_frames, ..LoopConfig::default() };
        let name = trial.video.display().to_string();
        let (summary, result) = run_frames(
            &name,
            Source::open(&trial.video).map_err(RunError::from)?,
            &mut || Source::open(&trial.video),
            &mut pipeline,
            &loop_config,
            &mut [&mut recorder],
        );
        result?;
        let outcome = TrialOutcome {
            video: name,
            label: trial.label,
            detected: recorder.first.is_some(),
            time_to_engage_s: recorder.first.map(|f| f.0),
            first_engage_frame: recorder.first.map(|f| f.1),
            engagements: recorder.engagements,
            frames: summary.frames_processed,
        };
        progress(k, &outcome);
        outcomes.push(outcome);
    }
    let c = Confusion::of(outcomes.iter().map(|t| t.detected), trials.iter().map(|t| t.label == TrialLabel::Interaction));
    Ok(TrialsReport {
        trials_file: config.trials_file.display().to_string(),
        model: config.model.display().to_string(),
        tau: config.tau,
        size: config.size,
        yolo_input: config.yolo_input.name(),
        confusion: c.into(),
        accuracy: c.accuracy(),
        precision: c.precision(),
        recall: c.recall(),
        f1: c.f1(),
        trials: outcomes,
        seconds: started.elapsed().as_secs_f64(),
        machine: Machine::this(config.threads),
    })
}

/// The Markdown table of a trials report.
pub fn trials_markdown(r: &TrialsReport) -> String {
    let c = r.confusion;
    let mut md = format!(
        "# Trials\n\n{} trials from `{}`, model `{}`, tau {}, YOLO input {}.\n\n| | predicted engage | predicted none |\n|---|---|---|\n| interaction | TP {} | FN {} |\n| no interaction | FP {} | TN {} |\n\naccuracy {:.3}, precision {:.3}, recall {:.3}, F1 {:.3}\n\n| video | label | engaged | time to first engage (s) |\n|---|---|---|---|\n",
        r.trials.len(), r.trials_file, r.model, r.tau, r.size, c.tp, c.fn_, c.fp, c.tn, r.accuracy, r.precision, r.recall, r.f1
    );
    for t in &r.trials {
        let label = match t.label {
            TrialLabel::Interaction => "interaction",
            TrialLabel::NoInteraction => "no_interaction",
        };
        let _ =
            writeln!(md, "| {} | {label} | {} | {} |", t.video, t.detected, t.time_to_engage_s.map_or("—".into(), |s| format!("{s:.2}")));
    }
    md
}

/// Writes `trials.json`, `trials.md` and `confusion.png` into `out`, all or none.
pub fn write_trials_report(out: &Path, r: &TrialsReport) -> Result<(), TrialsError> {
    crate::output::staged(out, |dir| {
        crate::output::write_json_and_markdown(dir, "trials", r, &trials_markdown(r))?;
        crate::plots::confusion(&dir.join("confusion.png"), "Trials: engage event vs label", &r.confusion())
    })?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_trials_file_with_header_comments_and_quotes_reads_and_a_bad_label_names_its_line() {
        let dir = std::env::temp_dir().join(format!("beckon-trials-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("trials.csv");
        std::fs::write(&path, "video,label\n# a comment\n\"a, b.mp4\",interaction\n/abs/c.mp4 , no_interaction # walks past\n").unwrap();
        let t = read_trials(&path).unwrap();
        assert_eq!(
            t,
            vec![
                TrialSpec { video: dir.join("a, b.mp4"), label: TrialLabel::Interaction },
                TrialSpec { video: "/abs/c.mp4".into(), label: TrialLabel::NoInteraction }
            ]
        );
        std::fs::write(&path, "x.mp4,interaction\ny.mp4,maybe\n").unwrap();
        let e = read_trials(&path).unwrap_err().to_string();
        assert!(e.contains("line 2") && e.contains("`maybe`"), "{e}");
        std::fs::write(&path, "# nothing\n").unwrap();
        assert!(matches!(read_trials(&path), Err(TrialsError::Empty { .. })));
        std::fs::remove_dir_all(dir).unwrap();
    }

    #[test]
    fn an_endless_file_is_refused_after_its_bound() {
        // /dev/zero was read into one record without end (6.77 GB in 20 s).
        let e = read_trials(Path::new("/dev/zero")).unwrap_err().to_string();
        assert!(e.contains("/dev/zero") && e.contains("longer than 16 MiB"), "{e}");
    }
}
