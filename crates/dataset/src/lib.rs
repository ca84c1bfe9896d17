//! Sessions, frames and person observations, and the two formats they are read from: the
//! MINT-RVAE authors' release (`.npz`) and Beckon's own dataset format (see [`native`]).
//!
//! [`DatasetSource::open`] tells the two apart, so every command reads either the same way.

pub mod combine;
pub mod error;
pub mod io;
pub mod labels;
pub mod native;
pub mod onset;
pub mod release;
pub mod stats;
pub mod suggest;

use std::path::{Path, PathBuf};

/// The vocabulary, re-exported so readers' callers need one import.
pub use beckon_core::observation as model;
pub use beckon_core::{Frame, Observation, Session, SessionMeta, Track, EMOTIONS, EMOTION_NAMES, KEYPOINTS, KEYPOINT_NAMES};
pub use beckon_tracking::{assign_tracks, TrackerConfig};
pub use error::DatasetError;
pub use stats::DatasetStats;

/// Which format a dataset folder holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DatasetFormat {
    /// `feature_session_*.npz` files of the MINT-RVAE release (tracks linked on read).
    Release,
    /// A Beckon dataset (`beckon-dataset.json`).
    Beckon,
}

impl DatasetFormat {
    /// A short name for reports.
    pub fn name(self) -> &'static str {
        match self {
            DatasetFormat::Release => "mint-rvae-release",
            DatasetFormat::Beckon => "beckon-dataset",
        }
    }
}

/// A dataset folder opened for reading, one session at a time.
#[derive(Debug, Clone)]
pub struct DatasetSource {
    root: PathBuf,
    format: DatasetFormat,
    release_files: Vec<PathBuf>,
    manifest: Option<native::Manifest>,
    tracker: TrackerConfig,
}

impl DatasetSource {
    /// Opens `root`: a Beckon dataset if it has a manifest, else the `.npz` files in it.
    pub fn open(root: &Path) -> Result<Self, DatasetError> {
        Self::open_with(root, TrackerConfig::default())
    }

    /// As [`open`](Self::open), with the tracker settings used to link release detections.
    pub fn open_with(root: &Path, tracker: TrackerConfig) -> Result<Self, DatasetError> {
        if !root.is_dir() {
            return Err(DatasetError::file(root, "not a folder (expected a dataset folder)"));
        }
        if root.join(native::MANIFEST).is_file() {
            let manifest = native::read_manifest(root)?;
            return Ok(Self {
                root: root.to_owned(),
                format: DatasetFormat::Beckon,
                release_files: Vec::new(),
                manifest: Some(manifest),
                tracker,
            });
        }
        let entries = std::fs::read_dir(root).map_err(|e| DatasetError::io(root, e))?;
        let mut files = Vec::new();
        for entry in entries {
            let path = entry.map_err(|e| DatasetError::io(root, e))?.path();
            if path.extension().is_some_and(|e| e == "npz") && path.is_file() {
                files.push(path);
            }
        }
        files.sort();
        if files.is_empty() {
            return Err(DatasetError::file(root, format!("no `.npz` release files and no {}", native::MANIFEST)));
        }
        Ok(Self { root: root.to_owned(), format: DatasetFormat::Release, release_files: files, manifest: None, tracker })
    }

    /// The folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Every file the dataset is read from (an output must not overwrite one).
    pub fn files(&self) -> Vec<PathBuf> {
        match &self.manifest {
            Some(m) => {
                std::iter::once(self.root.join(native::MANIFEST)).chain(m.sessions.iter().map(|s| self.root.join(&s.file))).collect()
            }
            None => self.release_files.clone(),
        }
    }

    /// The format found.
    pub fn format(&self) -> DatasetFormat {
        self.format
    }

    /// Number of sessions.
    pub fn len(&self) -> usize {
        match &self.manifest {
            Some(m) => m.sessions.len(),
            None => self.release_files.len(),
        }
    }

    /// True when there are no sessions.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Loads session `i` (0-based, in dataset order).
    pub fn load(&self, i: usize) -> Result<Session, DatasetError> {
        match &self.manifest {
            Some(m) => {
                let entry = m.sessions.get(i).ok_or_else(|| DatasetError::file(&self.root, format!("no session {i}")))?;
                native::read_session(&self.root, entry)
            }
            None => {
                let path = self.release_files.get(i).ok_or_else(|| DatasetError::file(&self.root, format!("no session {i}")))?;
                release::read_release_session(path, self.tracker)
            }
        }
    }

    /// The session ids, in dataset order (without reading the sessions).
    pub fn session_ids(&self) -> Vec<String> {
        match &self.manifest {
            Some(m) => m.sessions.iter().map(|s| s.meta.id.clone()).collect(),
            None => self.release_files.iter().map(|p| release::id_from_name(p).0).collect(),
        }
    }

    /// Loads the session called `id`; an unknown id is an error that lists a few known ones.
    pub fn find(&self, id: &str) -> Result<Session, DatasetError> {
        let ids = self.session_ids();
        match ids.iter().position(|i| i == id) {
            Some(i) => self.load(i),
            None => {
                let some: Vec<&str> = ids.iter().take(3).map(String::as_str).collect();
                let more = if ids.len() > some.len() { ", ..." } else { "" };
                Err(DatasetError::file(
                    &self.root,
                    format!("no session {} (it has {}: {}{more})", beckon_core::escaped_id(id), ids.len(), some.join(", ")),
                ))
            }
        }
    }

    /// Loads every session, calling `progress` after each.
    pub fn load_all(&self, mut progress: impl FnMut(usize)) -> Result<Vec<Session>, DatasetError> {
        (0..self.len())
            .map(|i| {
                let s = self.load(i);
                progress(i + 1);
                s
            })
            .collect()
    }
}
