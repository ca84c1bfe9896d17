//! What every report of the evaluation shares, below all of them: the facts of the data a
//! report was made on, a metric over folds, and the writers (JSON and Markdown side by side,
//! several files as one).

use std::path::Path;

use serde::Serialize;

use crate::EvalError;

/// The data a report was made on (fields in alphabetical order, as reports have had them).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DataFacts {
    /// The dataset folder.
    pub dir: String,
    /// `mint-rvae-release` or `beckon-dataset`.
    pub format: String,
    /// Frames in all sessions.
    pub frames: usize,
    /// Sessions read.
    pub sessions: usize,
    /// The dataset the test sessions came from, when not `dir`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub test_data: Option<TestDataFacts>,
    /// Labelled tracks of at least 15 frames.
    pub tracks: usize,
    /// Windows at stride 1.
    pub windows_stride_1: usize,
}

/// A second dataset's facts.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TestDataFacts {
    /// Its folder.
    pub dir: String,
    /// Its sessions.
    pub sessions: usize,
}

/// A metric over folds.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Mean over the folds with a value.
    pub mean: f64,
    /// Sample standard deviation (n - 1) over those folds; 0 for one fold.
    pub sd: f64,
    /// Every fold's value (NaN for a fold where it is undefined, e.g. AUROC with one class).
    pub folds: Vec<f64>,
}

impl Summary {
    /// Summarises `values`, ignoring NaNs for mean and sd.
    pub fn of(values: Vec<f64>) -> Self {
        let ok: Vec<f64> = values.iter().copied().filter(|v| v.is_finite()).collect();
        let n = ok.len() as f64;
        let mean = if ok.is_empty() { f64::NAN } else { ok.iter().sum::<f64>() / n };
        let sd = if ok.len() < 2 { 0.0 } else { (ok.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0)).sqrt() };
        Self { mean, sd, folds: values }
    }
}

/// Writes `STEM.json` (pretty) and `STEM.md` into `out` (created if missing), each atomically:
/// every report of the evaluation goes out this way.
pub fn write_json_and_markdown(out: &Path, stem: &str, value: &impl Serialize, md: &str) -> Result<(), EvalError> {
    let write_err = |path: &Path| {
        let path = path.to_owned();
        move |source| EvalError::Write { path, source }
    };
    std::fs::create_dir_all(out).map_err(write_err(out))?;
    let path = out.join(format!("{stem}.json"));
    beckon_core::atomic::write_atomic(&path, |w| {
        serde_json::to_writer_pretty(&mut *w, value)?;
        writeln!(w)
    })
    .map_err(write_err(&path))?;
    let path = out.join(format!("{stem}.md"));
    beckon_core::atomic::write_atomic(&path, |w| w.write_all(md.as_bytes())).map_err(write_err(&path))
}

/// Writes a report's files as one (see [`beckon_core::atomic::write_staged`]): all of them under
/// their names in `out`, or none.
pub fn staged(out: &Path, fill: impl FnOnce(&Path) -> Result<(), EvalError>) -> Result<(), EvalError> {
    let fail = |source| EvalError::Write { path: out.to_owned(), source };
    let mut inner: Option<EvalError> = None;
    let result = beckon_core::atomic::write_staged(out, |dir| {
        fill(dir).map_err(|e| {
            inner = Some(e);
            std::io::Error::other("report not written")
        })
    });
    match (result, inner) {
        (Err(_), Some(e)) => Err(e),
        (Err(e), None) => Err(fail(e)),
        (Ok(()), _) => Ok(()),
    }
}
