//! One CSV row per person-frame (`beckon data export`), for pandas or R.

use std::io::Write;

use beckon_core::{Session, EMOTION_NAMES, KEYPOINT_NAMES};

use crate::{frame_vector, POSE_DIMS};

/// The header: session, scene, track, frame, label, the box, 17 keypoints x (x, y, conf), the
/// 7 emotions.
pub fn csv_header() -> Vec<String> {
    let mut header: Vec<String> =
        ["session", "scene", "track", "frame", "label", "box_x1", "box_y1", "box_x2", "box_y2"].into_iter().map(String::from).collect();
    for k in KEYPOINT_NAMES {
        header.extend([format!("{k}_x"), format!("{k}_y"), format!("{k}_conf")]);
    }
    header.extend(EMOTION_NAMES.iter().map(|e| format!("emotion_{e}")));
    header
}

/// Writes the header and one row per person-frame of `sessions`; keypoints in image pixels, or
/// with `normalised` as the paper's eq. (1) puts them in the box. A missing track, label or
/// emotion is an empty field. Returns the rows written.
pub fn write_csv(out: impl Write, sessions: &[Session], normalised: bool) -> Result<usize, csv::Error> {
    let mut w = csv::Writer::from_writer(out);
    w.write_record(csv_header())?;
    let mut rows = 0;
    let mut record: Vec<String> = Vec::new();
    for s in sessions {
        for frame in &s.frames {
            for obs in &frame.persons {
                record.clear();
                record.push(s.meta.id.clone());
                record.push(s.meta.scene.clone().unwrap_or_default());
                record.push(obs.track.map(|t| t.to_string()).unwrap_or_default());
                record.push(frame.frame.to_string());
                record.push(obs.label.map(|l| u8::from(l).to_string()).unwrap_or_default());
                record.extend(obs.box_in_image.iter().map(f32::to_string));
                if normalised {
                    record.extend(frame_vector(obs)[..POSE_DIMS].iter().map(f32::to_string));
                } else {
                    record.extend(obs.keypoints_in_image.iter().flatten().map(f32::to_string));
                }
                match obs.emotion {
                    Some(e) => record.extend(e.iter().map(f32::to_string)),
                    None => record.extend(std::iter::repeat_n(String::new(), EMOTION_NAMES.len())),
                }
                w.write_record(&record)?;
                rows += 1;
            }
        }
    }
    w.flush()?;
    Ok(rows)
}
