//! Beckon's own dataset format, version 1: what `beckon extract` writes and every command reads.
//!
//! ```text
//! DIR/beckon-dataset.json     manifest: format, version, layout, one entry per session
//! DIR/sessions/<id>.jsonl     one JSON object per frame, frame 0 first
//! ```
//! A frame line is `{"frame":0,"time_s":0.0,"persons":[{"track":1,"box":[x1,y1,x2,y2],
//! "score":0.91,"keypoints":[[x,y,c],...17],"emotion":[7 probabilities]|null,"label":true|null}]}`,
//! all positions in image pixels. Plain JSON so that any language can read it; floats are written
//! in their shortest exact form, so a round trip is lossless. Session files are written first and
//! the manifest last, each atomically: a dataset with a manifest is complete.

use std::io::BufRead;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::io::write_atomic;
use crate::model::{Frame, Session, SessionMeta, EMOTION_NAMES, KEYPOINT_NAMES};
use crate::DatasetError;

/// The manifest's file name; its presence marks a Beckon dataset.
pub const MANIFEST: &str = "beckon-dataset.json";
/// The `format` field's value.
pub const FORMAT: &str = "beckon-dataset";
/// The version this build writes and the newest it reads.
pub const VERSION: u32 = 1;

/// The manifest of a Beckon dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Always [`FORMAT`].
    pub format: String,
    /// Format version, [`VERSION`] for this build.
    pub version: u32,
    /// Keypoint order of every `keypoints` array.
    pub keypoint_order: Vec<String>,
    /// Class order of every `emotion` array.
    pub emotion_order: Vec<String>,
    /// Sessions in dataset order.
    pub sessions: Vec<ManifestSession>,
}

/// One session's entry in the manifest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ManifestSession {
    /// The session's metadata.
    #[serde(flatten)]
    pub meta: SessionMeta,
    /// Its frames file, relative to the dataset folder.
    pub file: String,
    /// Frame count, checked on read.
    pub frames: usize,
    /// The source's frames as a video, relative to the dataset folder, frame i of it being the
    /// session's frame i (`run --record-video`, for labelling); absent unless asked for.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub video: Option<String>,
}

fn valid_id(id: &str) -> bool {
    !id.is_empty() && id.len() <= 200 && id.bytes().all(|b| b.is_ascii_alphanumeric() || b"_-.".contains(&b)) && !id.starts_with('.')
}

/// Reads and checks the manifest of the dataset in `dir`.
pub fn read_manifest(dir: &Path) -> Result<Manifest, DatasetError> {
    let path = dir.join(MANIFEST);
    let text = std::fs::read_to_string(&path).map_err(|e| DatasetError::io(&path, e))?;
    let manifest: Manifest = serde_json::from_str(&text).map_err(|e| DatasetError::file(&path, e.to_string()))?;
    if manifest.format != FORMAT {
        return Err(DatasetError::file(&path, format!("format is `{}`, expected `{FORMAT}`", manifest.format)));
    }
    if manifest.version == 0 || manifest.version > VERSION {
        return Err(DatasetError::file(
            &path,
            format!("format version {} is not supported (this build reads 1 to {VERSION})", manifest.version),
        ));
    }
    if manifest.keypoint_order != KEYPOINT_NAMES || manifest.emotion_order != EMOTION_NAMES {
        return Err(DatasetError::file(&path, "keypoint_order or emotion_order differs from COCO-17 / angry..neutral"));
    }
    let mut seen = std::collections::HashSet::new();
    for s in &manifest.sessions {
        if !valid_id(&s.meta.id) || !seen.insert(s.meta.id.as_str()) {
            return Err(DatasetError::file(&path, format!("session id `{}` is invalid or repeated", s.meta.id)));
        }
        for (field, f) in [("file", Some(&s.file)), ("video", s.video.as_ref())] {
            if let Some(f) = f.filter(|f| f.contains("..") || Path::new(f).is_absolute()) {
                return Err(DatasetError::file(&path, format!("session `{}`: its {field} `{f}` must stay inside the dataset", s.meta.id)));
            }
        }
    }
    Ok(manifest)
}

/// `relative` (a manifest's file or video) inside the dataset `dir`, once its links are
/// resolved: a name that stays inside as written but is a link to outside (a symlinked session
/// file or video) is refused, so nothing outside the dataset is read, served or rewritten.
pub fn inside(dir: &Path, relative: &str) -> Result<PathBuf, DatasetError> {
    let path = dir.join(relative);
    let real = path.canonicalize().map_err(|e| DatasetError::io(&path, e))?;
    let root = dir.canonicalize().map_err(|e| DatasetError::io(dir, e))?;
    if !real.starts_with(&root) {
        return Err(DatasetError::file(&path, format!("is a link to {}, outside the dataset {}: refused", real.display(), root.display())));
    }
    Ok(path)
}

/// Reads one session of a manifest.
pub fn read_session(dir: &Path, entry: &ManifestSession) -> Result<Session, DatasetError> {
    let path: PathBuf = inside(dir, &entry.file)?;
    let file = std::fs::File::open(&path).map_err(|e| DatasetError::io(&path, e))?;
    let mut frames = Vec::with_capacity(entry.frames);
    for (i, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line.map_err(|e| DatasetError::io(&path, e))?;
        if line.trim().is_empty() {
            continue;
        }
        let frame: Frame = serde_json::from_str(&line).map_err(|e| DatasetError::file(&path, format!("line {}: {e}", i + 1)))?;
        let index = frames.len();
        if frame.frame as usize != index {
            return Err(DatasetError::file(&path, format!("line {}: frame {} where frame {index} was expected", i + 1, frame.frame)));
        }
        for (p, obs) in frame.persons.iter().enumerate() {
            obs.check().map_err(|problem| DatasetError::Field {
                path: path.clone(),
                frame: index,
                person: p,
                field: problem.field.to_owned(),
                detail: problem.detail,
            })?;
        }
        frames.push(frame);
    }
    if frames.len() != entry.frames {
        return Err(DatasetError::file(&path, format!("{} frames, the manifest says {} (truncated?)", frames.len(), entry.frames)));
    }
    if frames.is_empty() {
        return Err(DatasetError::file(&path, "session has no frames"));
    }
    Ok(Session { meta: entry.meta.clone(), frames })
}

/// Writes `sessions` as a Beckon dataset in `dir` (created if needed). Every observation is
/// checked first, so nothing is written for bad data.
pub fn write_dataset(dir: &Path, sessions: &[Session]) -> Result<(), DatasetError> {
    if dir.exists() {
        return write_dataset_into(dir, sessions);
    }
    // A new folder is written beside its name and renamed into place: a failure part-way leaves
    // no half-written dataset under the name.
    let name = dir.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let staging = dir.with_file_name(format!(".{name}.{}.tmp", std::process::id()));
    let _ = std::fs::remove_dir_all(&staging);
    let result = write_dataset_into(&staging, sessions)
        .and_then(|()| beckon_core::atomic::rename_durably(&staging, dir).map_err(|e| DatasetError::io(dir, e)));
    if result.is_err() {
        let _ = std::fs::remove_dir_all(&staging);
    }
    result
}

fn write_dataset_into(dir: &Path, sessions: &[Session]) -> Result<(), DatasetError> {
    let manifest_path = dir.join(MANIFEST);
    let mut seen = std::collections::HashSet::new();
    for s in sessions {
        if !valid_id(&s.meta.id) || !seen.insert(s.meta.id.as_str()) {
            return Err(DatasetError::file(
                &manifest_path,
                format!("session id `{}` is invalid or repeated (letters, digits, _ - . only)", s.meta.id),
            ));
        }
        for (f, frame) in s.frames.iter().enumerate() {
            if frame.frame as usize != f {
                return Err(DatasetError::file(
                    &manifest_path,
                    format!("session `{}`: frame {} stored at position {f}", s.meta.id, frame.frame),
                ));
            }
            for (p, obs) in frame.persons.iter().enumerate() {
                obs.check().map_err(|problem| DatasetError::Field {
                    path: PathBuf::from(&s.meta.source),
                    frame: f,
                    person: p,
                    field: problem.field.to_owned(),
                    detail: problem.detail,
                })?;
            }
        }
    }
    let sessions_dir = dir.join("sessions");
    std::fs::create_dir_all(&sessions_dir).map_err(|e| DatasetError::io(&sessions_dir, e))?;
    let mut entries = Vec::with_capacity(sessions.len());
    for s in sessions {
        let file = format!("sessions/{}.jsonl", s.meta.id);
        write_atomic(&dir.join(&file), |w| {
            for frame in &s.frames {
                serde_json::to_writer(&mut *w, frame)?;
                w.write_all(b"\n")?;
            }
            Ok(())
        })?;
        entries.push(ManifestSession { meta: s.meta.clone(), file, frames: s.frames.len(), video: None });
    }
    let manifest = Manifest {
        format: FORMAT.to_owned(),
        version: VERSION,
        keypoint_order: KEYPOINT_NAMES.iter().map(|s| s.to_string()).collect(),
        emotion_order: EMOTION_NAMES.iter().map(|s| s.to_string()).collect(),
        sessions: entries,
    };
    write_atomic(&manifest_path, |w| {
        serde_json::to_writer_pretty(&mut *w, &manifest)?;
        w.write_all(b"\n")
    })
}

/// A session being recorded into the Beckon dataset in `dir` (`beckon run --record`), appended
/// beside the sessions already there. Frames go to a hidden temporary beside the session's file
/// as they come; [`SessionRecorder::finish`] renames it into place and only then lists the
/// session in the manifest, so a dataset lists complete sessions only: a run killed part-way
/// leaves a hidden `.ID.jsonl.PID.tmp` (removed by the next recording) and no session.
#[derive(Debug)]
pub struct SessionRecorder {
    dir: PathBuf,
    meta: SessionMeta,
    file: String,
    out: beckon_core::atomic::OutputFile,
    frames: usize,
}

/// Serialises the manifest's read-modify-write between recorders of one folder, and label
/// saves' version check and write between processes.
pub(crate) fn manifest_lock(dir: &Path) -> Result<std::fs::File, DatasetError> {
    let path = dir.join(".beckon-dataset.lock");
    let f = std::fs::OpenOptions::new().create(true).truncate(false).write(true).open(&path).map_err(|e| DatasetError::io(&path, e))?;
    f.lock().map_err(|e| DatasetError::io(&path, e))?;
    Ok(f)
}

/// The manifest of `dir`, or a new empty one when `dir` has none and holds nothing else.
fn manifest_or_new(dir: &Path) -> Result<Manifest, DatasetError> {
    if dir.join(MANIFEST).exists() {
        return read_manifest(dir);
    }
    let foreign = std::fs::read_dir(dir)
        .map_err(|e| DatasetError::io(dir, e))?
        .flatten()
        .any(|e| !matches!(e.file_name().to_str(), Some("sessions" | ".beckon-dataset.lock" | USE_LOCK)));
    if foreign {
        return Err(DatasetError::file(dir, format!("holds files but no {MANIFEST}: not a Beckon dataset to record into")));
    }
    Ok(Manifest {
        format: FORMAT.to_owned(),
        version: VERSION,
        keypoint_order: KEYPOINT_NAMES.iter().map(|s| s.to_string()).collect(),
        emotion_order: EMOTION_NAMES.iter().map(|s| s.to_string()).collect(),
        sessions: Vec::new(),
    })
}

/// The file whose lock says who uses a dataset for a whole run (see [`claim`]).
const USE_LOCK: &str = ".beckon-dataset-use.lock";

/// What a run does with a dataset for as long as it holds it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DatasetUse {
    /// `beckon label`: it alone (its page reads and saves sessions).
    Labelling,
    /// `beckon run --record`: several recordings may share it.
    Recording,
}

/// A dataset claimed for a run; dropping it (or the process ending) lets it go.
#[derive(Debug)]
pub struct DatasetClaim {
    _file: std::fs::File,
}

/// Claims the dataset `dir` (created if missing) for `what`: a labelling server has it alone,
/// recordings share it. A second `beckon label`, or a recording while one labels (or a label
/// server while one records), is refused with who holds it — a lock the operating system drops
/// when its holder ends, so a killed run never leaves the dataset locked.
pub fn claim(dir: &Path, what: DatasetUse) -> Result<DatasetClaim, DatasetError> {
    std::fs::create_dir_all(dir).map_err(|e| DatasetError::io(dir, e))?;
    let path = dir.join(USE_LOCK);
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .read(true)
        .write(true)
        .open(&path)
        .map_err(|e| DatasetError::io(&path, e))?;
    let got = match what {
        DatasetUse::Labelling => file.try_lock(),
        DatasetUse::Recording => file.try_lock_shared(),
    };
    match got {
        Ok(()) => {}
        Err(std::fs::TryLockError::WouldBlock) => {
            let holder = std::fs::read_to_string(&path).unwrap_or_default();
            let holder = holder.trim();
            let who = match what {
                DatasetUse::Labelling if holder.is_empty() => "a recording (`beckon run --record`) is writing into it".to_owned(),
                DatasetUse::Labelling => format!("it is in use by {holder}, or a recording (`beckon run --record`) is writing into it"),
                DatasetUse::Recording => {
                    format!("{} is labelling it; stop it first", if holder.is_empty() { "`beckon label`" } else { holder })
                }
            };
            return Err(DatasetError::file(dir, format!("the dataset is busy: {who}")));
        }
        Err(std::fs::TryLockError::Error(e)) => return Err(DatasetError::io(&path, e)),
    }
    if what == DatasetUse::Labelling {
        // Who holds it, for the next one refused (a recorder shares the lock and writes nothing).
        use std::io::{Seek, Write};
        let me = format!("`beckon label` (process {})\n", std::process::id());
        let _ = file.set_len(0);
        let _ = (&file).seek(std::io::SeekFrom::Start(0));
        let _ = (&file).write_all(me.as_bytes());
    }
    Ok(DatasetClaim { _file: file })
}

/// Whether sessions can be recorded into `dir`: missing, empty, or a Beckon dataset (checked
/// before a run starts, so that a wrong folder fails before any work).
pub fn check_recordable(dir: &Path) -> Result<(), DatasetError> {
    match std::fs::metadata(dir) {
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(DatasetError::io(dir, e)),
        Ok(m) if !m.is_dir() => Err(DatasetError::file(dir, "is not a folder")),
        Ok(_) => manifest_or_new(dir).map(|_| ()),
    }
}

impl SessionRecorder {
    /// Starts recording a session of `meta` into `dir` (created if missing; an existing folder
    /// must be a Beckon dataset or empty). The id is `meta.id`, or `ID-2`, `ID-3`, ... when
    /// a session of the dataset, or one being recorded, has it.
    pub fn create(dir: &Path, mut meta: SessionMeta) -> Result<Self, DatasetError> {
        if !valid_id(&meta.id) {
            return Err(DatasetError::file(dir, format!("session id `{}` is invalid (letters, digits, _ - . only)", meta.id)));
        }
        let sessions = dir.join("sessions");
        std::fs::create_dir_all(&sessions).map_err(|e| DatasetError::io(&sessions, e))?;
        let _lock = manifest_lock(dir)?;
        let manifest = manifest_or_new(dir)?;
        // Another recorder's temporary, `.ID.jsonl.PID.tmp` of a live process, holds its id.
        let recording = |file: &Path| {
            beckon_core::atomic::remove_stale_temporaries(file);
            let prefix = format!(".{}.", file.file_name().map(|n| n.to_string_lossy()).unwrap_or_default());
            std::fs::read_dir(&sessions)
                .into_iter()
                .flatten()
                .flatten()
                .any(|e| e.file_name().to_str().is_some_and(|n| n.starts_with(&prefix) && n.ends_with(".tmp")))
        };
        let taken = |id: &str| {
            let file = sessions.join(format!("{id}.jsonl"));
            manifest.sessions.iter().any(|s| s.meta.id == id) || file.exists() || recording(&file)
        };
        let base = meta.id.clone();
        let id = (1..).map(|k| if k == 1 { base.clone() } else { format!("{base}-{k}") }).find(|id| !taken(id)).unwrap_or(base);
        meta.id = id;
        let file = format!("sessions/{}.jsonl", meta.id);
        let out = beckon_core::atomic::OutputFile::create(&dir.join(&file)).map_err(|e| DatasetError::io(dir.join(&file), e))?;
        Ok(Self { dir: dir.to_owned(), meta, file, out, frames: 0 })
    }

    /// The session's id (the one asked for, or with a suffix).
    pub fn id(&self) -> &str {
        &self.meta.id
    }

    /// Appends the next frame's people (numbered in order from 0, whatever `frame.frame` says).
    pub fn push(&mut self, time_s: Option<f64>, persons: &[crate::model::Observation]) -> Result<(), DatasetError> {
        let path = self.dir.join(&self.file);
        for (p, obs) in persons.iter().enumerate() {
            obs.check().map_err(|problem| DatasetError::Field {
                path: path.clone(),
                frame: self.frames,
                person: p,
                field: problem.field.to_owned(),
                detail: problem.detail,
            })?;
        }
        let frame = Frame { frame: self.frames as u32, time_s, persons: persons.to_vec() };
        let line = serde_json::to_string(&frame).map_err(|e| DatasetError::file(&path, e.to_string()))?;
        use std::io::Write;
        self.out.write_all(line.as_bytes()).and_then(|()| self.out.write_all(b"\n")).map_err(|e| DatasetError::io(&path, e))?;
        self.frames += 1;
        Ok(())
    }

    /// Completes the session: its file renamed into place, then listed in the manifest (with
    /// `video`, relative to the dataset, when one was recorded beside it). A session without
    /// frames is dropped, not listed. Returns the session's entry.
    pub fn finish(mut self, video: Option<String>) -> Result<Option<ManifestSession>, DatasetError> {
        if self.frames == 0 {
            return Ok(None);
        }
        let path = self.dir.join(&self.file);
        self.out.commit().map_err(|e| DatasetError::io(&path, e))?;
        let _lock = manifest_lock(&self.dir)?;
        let mut manifest = manifest_or_new(&self.dir)?;
        let entry = ManifestSession { meta: self.meta.clone(), file: self.file.clone(), frames: self.frames, video };
        manifest.sessions.push(entry.clone());
        write_atomic(&self.dir.join(MANIFEST), |w| {
            serde_json::to_writer_pretty(&mut *w, &manifest)?;
            w.write_all(b"\n")
        })?;
        Ok(Some(entry))
    }
}
