//! Saving labels into a Beckon dataset (`beckon label`): the session file rewritten with new
//! `label` values and nothing else changed, atomically, the previous file kept as a numbered
//! backup, and refused when the file changed since the labeller read it.
//!
//! A session's version is a hash of its file's bytes: a labeller reads it with the session and
//! sends it back with its labels; another save (another page, another process, an editor) in
//! between changes the bytes, so the second save is refused instead of silently replacing the
//! first. The check, the backup and the write happen under the dataset's lock (the one
//! recorders take to list a session), so two processes saving from one version can never both
//! succeed, and no two saves name the same backup.

use std::path::{Path, PathBuf};

use crate::io::write_atomic;
use crate::native::{read_manifest, read_session, ManifestSession};
use crate::{DatasetError, Session};

/// The folder, inside the dataset, that keeps the labels a save replaced.
pub const BACKUPS: &str = "label-backups";

/// One person's label in one frame: `label` for the observation of `track` in `frame`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Deserialize, serde::Serialize)]
pub struct LabelMark {
    /// The frame.
    pub frame: u32,
    /// The track.
    pub track: u32,
    /// Intent, no intent, or unlabelled.
    pub label: Option<bool>,
}

/// Why labels were not saved.
#[derive(Debug, thiserror::Error)]
pub enum LabelError {
    /// The dataset or the session could not be read or written.
    #[error(transparent)]
    Dataset(#[from] DatasetError),
    /// No such session in the manifest.
    #[error("{}: no session `{id}`", dir.display())]
    NoSession {
        /// The dataset.
        dir: PathBuf,
        /// The session asked for.
        id: String,
    },
    /// The file changed since the labels were read.
    #[error("{}: saved by someone else since this page read it; reload the session (your labels were not saved)", path.display())]
    Conflict {
        /// The session's file.
        path: PathBuf,
    },
    /// A mark names a frame or a track the session does not have.
    #[error("{}: frame {frame} has no track {track}", path.display())]
    NoObservation {
        /// The session's file.
        path: PathBuf,
        /// The frame.
        frame: u32,
        /// The track.
        track: u32,
    },
}

/// 64-bit FNV-1a of `bytes`, as 16 hex digits: a version, not a secret.
fn fnv1a(bytes: &[u8]) -> String {
    let hash = bytes.iter().fold(0xcbf2_9ce4_8422_2325_u64, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3));
    format!("{hash:016x}")
}

/// The manifest entry of session `id` in the dataset `dir`.
pub fn entry(dir: &Path, id: &str) -> Result<ManifestSession, LabelError> {
    read_manifest(dir)?
        .sessions
        .into_iter()
        .find(|s| s.meta.id == id)
        .ok_or_else(|| LabelError::NoSession { dir: dir.to_owned(), id: id.to_owned() })
}

/// Session `id` of the dataset `dir` and its version.
pub fn read_versioned(dir: &Path, id: &str) -> Result<(Session, String), LabelError> {
    let entry = entry(dir, id)?;
    let path = crate::native::inside(dir, &entry.file)?;
    let bytes = std::fs::read(&path).map_err(|e| DatasetError::io(&path, e))?;
    let version = fnv1a(&bytes);
    Ok((read_session(dir, &entry)?, version))
}

/// What a save did.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Saved {
    /// The session's new version.
    pub version: String,
    /// Where the labels it replaced are kept (`None`: nothing changed, nothing written).
    pub backup: Option<PathBuf>,
    /// Observations whose label changed.
    pub changed: usize,
}

/// Backups kept per session: the oldest beyond these are removed at each save.
pub const BACKUPS_KEPT: usize = 20;

/// Sets the labels `marks` name in session `id` of the dataset `dir`, if its file is still at
/// `version`; every other observation, and every other field, stays as it was. Two marks of one
/// observation: the later counts. The file before the save is kept as
/// `label-backups/ID.N.jsonl` (N counting up from 1; the newest [`BACKUPS_KEPT`] are kept); a
/// save that changes nothing writes nothing.
pub fn save_labels(dir: &Path, id: &str, version: &str, marks: &[LabelMark]) -> Result<Saved, LabelError> {
    let _lock = crate::native::manifest_lock(dir)?;
    let entry = entry(dir, id)?;
    let path = crate::native::inside(dir, &entry.file)?;
    let before = std::fs::read(&path).map_err(|e| DatasetError::io(&path, e))?;
    if fnv1a(&before) != version {
        return Err(LabelError::Conflict { path });
    }
    let mut session = read_session(dir, &entry)?;
    let original = session.clone();
    for m in marks {
        let person = session
            .frames
            .get_mut(m.frame as usize)
            .and_then(|f| f.persons.iter_mut().find(|p| p.track == Some(m.track)))
            .ok_or(LabelError::NoObservation { path: path.clone(), frame: m.frame, track: m.track })?;
        person.label = m.label;
    }
    let changed = session
        .frames
        .iter()
        .zip(&original.frames)
        .flat_map(|(a, b)| a.persons.iter().zip(&b.persons))
        .filter(|(a, b)| a.label != b.label)
        .count();
    if changed == 0 {
        return Ok(Saved { version: version.to_owned(), backup: None, changed });
    }
    let backups = dir.join(BACKUPS);
    std::fs::create_dir_all(&backups).map_err(|e| DatasetError::io(&backups, e))?;
    let mut after = Vec::with_capacity(before.len());
    for frame in &session.frames {
        serde_json::to_writer(&mut after, frame).map_err(|e| DatasetError::file(&path, e.to_string()))?;
        after.push(b'\n');
    }
    let backup = next_backup(&backups, id)?;
    write_atomic(&backup, |w| w.write_all(&before))?;
    // A save that fails (a full disk) leaves no backup of itself, and the old backups are
    // pruned only once it has happened.
    if let Err(e) = write_atomic(&path, |w| w.write_all(&after)) {
        let _ = std::fs::remove_file(&backup);
        return Err(e.into());
    }
    prune_backups(&backups, id);
    Ok(Saved { version: fnv1a(&after), backup: Some(backup), changed })
}

/// The numbers N of the `ID.N.jsonl` backups in `backups`.
fn backup_numbers(backups: &Path, id: &str) -> Result<Vec<u32>, LabelError> {
    let prefix = format!("{id}.");
    Ok(std::fs::read_dir(backups)
        .map_err(|e| DatasetError::io(backups, e))?
        .filter_map(Result::ok)
        .filter_map(|e| {
            let name = e.file_name().into_string().ok()?;
            name.strip_prefix(&prefix)?.strip_suffix(".jsonl")?.parse::<u32>().ok()
        })
        .collect())
}

/// `ID.N.jsonl` in `backups` with N one more than the highest there.
fn next_backup(backups: &Path, id: &str) -> Result<PathBuf, LabelError> {
    let highest = backup_numbers(backups, id)?.into_iter().max().unwrap_or(0);
    Ok(backups.join(format!("{id}.{}.jsonl", highest + 1)))
}

/// Removes all but the newest [`BACKUPS_KEPT`] backups of `id` (best effort: a backup that
/// cannot be removed stays).
fn prune_backups(backups: &Path, id: &str) {
    let Ok(mut numbers) = backup_numbers(backups, id) else { return };
    numbers.sort_unstable();
    let old = numbers.len().saturating_sub(BACKUPS_KEPT);
    for n in &numbers[..old] {
        let _ = std::fs::remove_file(backups.join(format!("{id}.{n}.jsonl")));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fnv1a_matches_its_published_vectors() {
        // From the FNV reference: "" and "a".
        assert_eq!(fnv1a(b""), "cbf29ce484222325");
        assert_eq!(fnv1a(b"a"), "af63dc4c8601ec8c");
    }
}
