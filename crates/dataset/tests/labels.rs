//! Labels saved into a dataset (`beckon label`): only labels change, the old file is kept as a
//! numbered backup, and a save from a stale read is refused with the file untouched.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use beckon_dataset::labels::{read_versioned, save_labels, LabelError, LabelMark};
use beckon_dataset::native::write_dataset;
use beckon_dataset::{DatasetSource, Frame, Observation, Session, SessionMeta};

fn person(track: u32, x: f32) -> Observation {
    Observation {
        track: Some(track),
        box_in_image: [x, 20.0, x + 100.3, 320.0],
        score: Some(0.9),
        keypoints_in_image: std::array::from_fn(|k| [x + k as f32 * 0.1, 40.0 + 10.0 * k as f32, 0.8]),
        emotion: (track == 2).then_some([0.1, 0.1, 0.1, 0.1, 0.1, 0.2, 0.3]),
        label: None,
    }
}

fn session(id: &str) -> Session {
    let frames = (0..6)
        .map(|f| Frame { frame: f, time_s: Some(f64::from(f) / 7.0), persons: vec![person(1, 10.0 + f as f32), person(2, 300.0)] })
        .collect();
    Session {
        meta: SessionMeta {
            id: id.into(),
            scene: None,
            recorded: None,
            source: "cam".into(),
            image_size: Some([640, 480]),
            fps: Some(7.0),
        },
        frames,
    }
}

#[test]
fn a_save_changes_labels_only_keeps_a_backup_and_refuses_a_stale_page() {
    let dir = std::env::temp_dir().join(format!("beckon-labels-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    write_dataset(&dir, &[session("s1"), session("s2")]).unwrap();
    let file = dir.join("sessions/s1.jsonl");
    let original = std::fs::read(&file).unwrap();
    let (read, v0) = read_versioned(&dir, "s1").unwrap();
    assert_eq!(read, session("s1"));

    // Track 1: no intent in frames 0-2, intent from frame 3; track 2 untouched.
    let marks: Vec<LabelMark> = (0..6).map(|f| LabelMark { frame: f, track: 1, label: Some(f >= 3) }).collect();
    let saved = save_labels(&dir, "s1", &v0, &marks).unwrap();
    assert_eq!(saved.changed, 6);
    assert_eq!(saved.backup, dir.join("label-backups/s1.1.jsonl"));
    assert_eq!(std::fs::read(&saved.backup).unwrap(), original, "the backup is the file as it was");
    let (after, v1) = read_versioned(&dir, "s1").unwrap();
    assert_eq!(v1, saved.version);
    assert_ne!(v1, v0);
    let mut expected = session("s1");
    for f in &mut expected.frames {
        f.persons[0].label = Some(f.frame >= 3);
    }
    assert_eq!(after, expected, "labels changed, nothing else");
    // The other commands read the saved labels at once.
    let loaded = DatasetSource::open(&dir).unwrap().find("s1").unwrap();
    assert_eq!(loaded.frames[4].persons[0].label, Some(true));

    // A second page that read the session before the save: refused, the file untouched.
    let stale = [LabelMark { frame: 0, track: 2, label: Some(true) }];
    let saved_bytes = std::fs::read(&file).unwrap();
    let e = save_labels(&dir, "s1", &v0, &stale).unwrap_err();
    assert!(matches!(e, LabelError::Conflict { .. }), "{e}");
    assert!(e.to_string().contains("s1.jsonl") && e.to_string().contains("reload"), "{e}");
    assert_eq!(std::fs::read(&file).unwrap(), saved_bytes);
    // A mark on an observation that does not exist: refused by name, nothing written.
    let e = save_labels(&dir, "s1", &v1, &[LabelMark { frame: 2, track: 9, label: None }]).unwrap_err();
    assert_eq!(e.to_string(), format!("{}: frame 2 has no track 9", file.display()));
    assert_eq!(std::fs::read(&file).unwrap(), saved_bytes);
    let e = save_labels(&dir, "nope", &v1, &[]).unwrap_err();
    assert!(matches!(e, LabelError::NoSession { .. }), "{e}");
    // The next save's backup is numbered on.
    let saved2 = save_labels(&dir, "s1", &v1, &stale).unwrap();
    assert_eq!(saved2.backup, dir.join("label-backups/s1.2.jsonl"));
    assert_eq!(std::fs::read(&saved2.backup).unwrap(), saved_bytes);
    assert_eq!(std::fs::read(dir.join("sessions/s2.jsonl")).unwrap().len(), original.len(), "another session untouched");
    let _ = std::fs::remove_dir_all(&dir);
}
