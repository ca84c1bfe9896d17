//! Reader of the MINT-RVAE authors' feature release (`feature_session_YYYYMMDD_HHMMSS.npz`).
//!
//! Each file holds one object array, `dataset`, of frames; a frame is a list of per-person dicts
//! (`box`, `pose`, `feature_emotion`, `label`, ...). The release has no person ids: detections
//! are linked into tracks here with [`beckon_tracking::Tracker`]. Emotion percentages become
//! probabilities (/100); an all-zero vector, the release's "no face", becomes `None`.
//!
//! Scenes are not in the files. Recording dates map to the paper's environments as their counts
//! imply (Env1 = 54 sessions on 2025-05-07, 07-23, 07-29; Env2 = 23 on 07-30): an inference,
//! stated wherever it is used.

use std::path::Path;

use beckon_formats::{read_npz, NdArray, Value};
use beckon_tracking::{Tracker, TrackerConfig};

use crate::model::{Frame, Observation, Session, SessionMeta, EMOTIONS, KEYPOINTS};
use crate::DatasetError;

/// Image size of every release video.
pub const RELEASE_IMAGE_SIZE: [u32; 2] = [640, 480];

/// The scene of a release recording date (`YYYYMMDD`), inferred from the paper's counts.
pub fn release_scene(date: &str) -> Option<&'static str> {
    match date {
        "20250507" | "20250723" | "20250729" => Some("env1"),
        "20250730" => Some("env2"),
        _ => None,
    }
}

/// Session id and ISO recording time from a release file name.
pub(crate) fn id_from_name(path: &Path) -> (String, Option<String>, Option<String>) {
    let stem = path.file_stem().map(|s| s.to_string_lossy().into_owned()).unwrap_or_default();
    let id = stem.strip_prefix("feature_session_").unwrap_or(&stem).to_owned();
    let b = id.as_bytes();
    let well_formed = b.len() == 15 && b[8] == b'_' && b.iter().enumerate().all(|(i, c)| i == 8 || c.is_ascii_digit());
    if !well_formed {
        return (id, None, None);
    }
    let recorded = format!("{}-{}-{}T{}:{}:{}", &id[0..4], &id[4..6], &id[6..8], &id[9..11], &id[11..13], &id[13..15]);
    let scene = release_scene(&id[..8]).map(str::to_owned);
    (id, Some(recorded), scene)
}

/// Reads one release file and links its detections into tracks.
pub fn read_release_session(path: &Path, tracker: TrackerConfig) -> Result<Session, DatasetError> {
    let bytes = std::fs::read(path).map_err(|e| DatasetError::io(path, e))?;
    let arrays = read_npz(&bytes).map_err(|e| DatasetError::file(path, e.to_string()))?;
    let Some((_, dataset)) = arrays.iter().find(|(k, _)| k == "dataset") else {
        let keys: Vec<&str> = arrays.iter().map(|(k, _)| k.as_str()).collect();
        return Err(DatasetError::file(path, format!("not a MINT-RVAE release file: no `dataset` array (it holds: {})", keys.join(", "))));
    };
    let frames_in = frames_of(dataset).map_err(|d| DatasetError::file(path, d))?;
    if frames_in.is_empty() {
        return Err(DatasetError::file(path, "session has no frames"));
    }

    let mut tracker = Tracker::new(tracker);
    let mut frames = Vec::with_capacity(frames_in.len());
    for (f, people) in frames_in.iter().enumerate() {
        let mut persons = people.iter().enumerate().map(|(p, person)| parse_person(path, f, p, person)).collect::<Result<Vec<_>, _>>()?;
        crate::assign_tracks(&mut tracker, &mut persons);
        frames.push(Frame { frame: f as u32, time_s: None, persons });
    }

    let (id, recorded, scene) = id_from_name(path);
    Ok(Session {
        meta: SessionMeta { id, scene, recorded, source: path.display().to_string(), image_size: Some(RELEASE_IMAGE_SIZE), fps: None },
        frames,
    })
}

/// The persons of each frame. numpy stores the frame list as a 1-D array of lists, except when
/// every frame has the same number k of persons: then `np.array` made it 2-D, `[frames, k]`,
/// with the person dicts as elements (31 of the 77 release files are `[N, 1]`).
fn frames_of(dataset: &NdArray) -> Result<Vec<Vec<&Value>>, String> {
    let objects = dataset.objects().ok_or_else(|| format!("`dataset` must be an object array, found dtype {}", dataset.dtype.descr()))?;
    match dataset.shape[..] {
        [_] => objects
            .iter()
            .enumerate()
            .map(|(f, frame)| {
                frame
                    .as_seq()
                    .map(|people| people.iter().collect())
                    .ok_or_else(|| format!("frame {f}: expected a list of persons, found {}", frame.type_name()))
            })
            .collect(),
        [n, k] => Ok((0..n)
            .map(|f| (0..k).map(|p| if dataset.fortran_order { &objects[p * n + f] } else { &objects[f * k + p] }).collect())
            .collect()),
        _ => Err(format!("`dataset` must be 1-D (frames) or 2-D (frames x persons), found shape {:?}", dataset.shape)),
    }
}

fn parse_person(path: &Path, frame: usize, person: usize, v: &Value) -> Result<Observation, DatasetError> {
    let field_err =
        |field: &str, detail: String| DatasetError::Field { path: path.to_path_buf(), frame, person, field: field.to_owned(), detail };
    if !matches!(v, Value::Dict(_)) {
        return Err(field_err("(person)", format!("expected a dict, found {}", v.type_name())));
    }
    let get = |field: &str| v.get(field).ok_or_else(|| field_err(field, "missing".into()));
    let numbers = |field: &str, shape: &[usize]| -> Result<Vec<f64>, DatasetError> {
        let value = get(field)?;
        let values = numeric(value, shape).map_err(|d| field_err(field, d))?;
        if let Some(i) = values.iter().position(|x| !x.is_finite()) {
            let at = match shape {
                [_, cols] => format!("[{}, {}]", i / cols, i % cols),
                _ => format!("[{i}]"),
            };
            return Err(field_err(field, format!("value {at} is {}", values[i])));
        }
        Ok(values)
    };

    let b = numbers("box", &[4])?;
    let box_in_image = [b[0] as f32, b[1] as f32, b[2] as f32, b[3] as f32];

    let pose = numbers("pose", &[KEYPOINTS, 3])?;
    let mut keypoints_in_image = [[0f32; 3]; KEYPOINTS];
    for (kp, xyc) in keypoints_in_image.iter_mut().zip(pose.chunks_exact(3)) {
        *kp = [xyc[0] as f32, xyc[1] as f32, xyc[2] as f32];
    }

    // Percentages summing to 100; all zero is the release's "no face".
    let percent = numbers("feature_emotion", &[EMOTIONS])?;
    let emotion = if percent.iter().all(|&p| p == 0.0) {
        None
    } else {
        let mut q = [0f32; EMOTIONS];
        for (q, p) in q.iter_mut().zip(&percent) {
            *q = (p / 100.0) as f32;
        }
        Some(q)
    };

    let label = match get("label")? {
        Value::Str(s) if s == "interaction" => true,
        Value::Str(s) if s == "no_interaction" => false,
        other => {
            let shown = match other {
                Value::Str(s) => format!("`{s}`"),
                o => o.type_name().to_owned(),
            };
            return Err(field_err("label", format!("expected `interaction` or `no_interaction`, found {shown}")));
        }
    };

    let obs = Observation { track: None, box_in_image, score: None, keypoints_in_image, emotion, label: Some(label) };
    // Name the release's own field in the message, not ours.
    obs.check().map_err(|p| {
        let field = match p.field {
            "keypoints" => "pose",
            "emotion" => "feature_emotion",
            f => f,
        };
        field_err(field, p.detail)
    })?;
    Ok(obs)
}

/// The numbers of an array (or nested list) that must have exactly `shape`.
fn numeric(v: &Value, shape: &[usize]) -> Result<Vec<f64>, String> {
    match v {
        Value::Array(a) => {
            if a.shape != shape {
                return Err(format!("expected shape {shape:?}, found {:?}", a.shape));
            }
            array_numbers(a)
        }
        Value::List(_) | Value::Tuple(_) => {
            let mut out = Vec::new();
            flatten(v, shape, &mut out)?;
            Ok(out)
        }
        other => Err(format!("expected an array of shape {shape:?}, found {}", other.type_name())),
    }
}

fn array_numbers(a: &NdArray) -> Result<Vec<f64>, String> {
    a.to_f64_vec().map_err(|e| e.to_string())
}

fn flatten(v: &Value, shape: &[usize], out: &mut Vec<f64>) -> Result<(), String> {
    match (shape.split_first(), v) {
        (None, v) => out.push(v.as_f64().ok_or_else(|| format!("expected a number, found {}", v.type_name()))?),
        (Some((&n, rest)), Value::List(items) | Value::Tuple(items)) if items.len() == n => {
            for item in items {
                flatten(item, rest, out)?;
            }
        }
        (Some(_), other) => return Err(format!("expected shape {shape:?}, found a {} that does not fit", other.type_name())),
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_dates_and_scenes_from_names() {
        let (id, rec, scene) = id_from_name(Path::new("x/feature_session_20250730_151028.npz"));
        assert_eq!((id.as_str(), rec.as_deref(), scene.as_deref()), ("20250730_151028", Some("2025-07-30T15:10:28"), Some("env2")));
        let (_, _, scene) = id_from_name(Path::new("feature_session_20250729_000000.npz"));
        assert_eq!(scene.as_deref(), Some("env1"));
        let (id, rec, scene) = id_from_name(Path::new("mine.npz"));
        assert_eq!((id.as_str(), rec, scene), ("mine", None, None));
    }
}
