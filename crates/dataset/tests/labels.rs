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
    assert_eq!(saved.backup, Some(dir.join("label-backups/s1.1.jsonl")));
    assert_eq!(std::fs::read(saved.backup.as_ref().unwrap()).unwrap(), original, "the backup is the file as it was");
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
    assert_eq!(saved2.backup, Some(dir.join("label-backups/s1.2.jsonl")));
    assert_eq!(std::fs::read(saved2.backup.as_ref().unwrap()).unwrap(), saved_bytes);
    // A save that changes nothing writes nothing; one observation marked twice counts once
    // (the later mark); backups beyond the newest 20 are removed.
    let same = save_labels(&dir, "s1", &saved2.version, &stale).unwrap();
    assert_eq!((same.changed, same.backup.clone(), same.version.clone()), (0, None, saved2.version.clone()));
    let twice = [LabelMark { frame: 1, track: 2, label: Some(false) }, LabelMark { frame: 1, track: 2, label: Some(true) }];
    let saved3 = save_labels(&dir, "s1", &same.version, &twice).unwrap();
    assert_eq!(saved3.changed, 1);
    assert_eq!(read_versioned(&dir, "s1").unwrap().0.frames[1].persons[1].label, Some(true), "the later mark");
    let mut version = saved3.version;
    for k in 0..25u32 {
        version = save_labels(&dir, "s1", &version, &[LabelMark { frame: 5, track: 2, label: Some(k % 2 == 0) }]).unwrap().version;
    }
    let kept: Vec<String> =
        std::fs::read_dir(dir.join("label-backups")).unwrap().map(|e| e.unwrap().file_name().into_string().unwrap()).collect();
    assert_eq!(kept.len(), beckon_dataset::labels::BACKUPS_KEPT, "{kept:?}");
    assert!(kept.contains(&"s1.28.jsonl".to_owned()) && !kept.contains(&"s1.8.jsonl".to_owned()), "{kept:?}");
    assert_eq!(std::fs::read(dir.join("sessions/s2.jsonl")).unwrap().len(), original.len(), "another session untouched");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn saves_from_one_version_at_once_never_both_succeed_and_never_share_a_backup() {
    // Two labelling servers (here: eight threads, each its own lock handle, as separate
    // processes have) saving one session from the same version at once: exactly one saves,
    // the others are told to reload, and every backup is its own file.
    let dir = std::env::temp_dir().join(format!("beckon-labels-race-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    write_dataset(&dir, &[session("s1")]).unwrap();
    for round in 0..10u32 {
        let (_, version) = read_versioned(&dir, "s1").unwrap();
        let barrier = std::sync::Arc::new(std::sync::Barrier::new(8));
        let handles: Vec<_> = (0..8u32)
            .map(|_| {
                let (dir, version, barrier) = (dir.clone(), version.clone(), barrier.clone());
                std::thread::spawn(move || {
                    // Every observation to this round's value: whichever save wins changes them all.
                    let marks: Vec<LabelMark> =
                        (0..6).flat_map(|frame| [1, 2].map(|track| LabelMark { frame, track, label: Some(round % 2 == 0) })).collect();
                    barrier.wait();
                    save_labels(&dir, "s1", &version, &marks)
                })
            })
            .collect();
        let outcomes: Vec<_> = handles.into_iter().map(|h| h.join().unwrap()).collect();
        let saved: Vec<_> = outcomes.iter().filter_map(|o| o.as_ref().ok()).collect();
        assert_eq!(saved.len(), 1, "round {round}: {} saves reported saved from one version", saved.len());
        assert!(outcomes.iter().filter_map(|o| o.as_ref().err()).all(|e| matches!(e, LabelError::Conflict { .. })));
        assert_eq!(read_versioned(&dir, "s1").unwrap().1, saved[0].version, "round {round}: the file is the one reported saved");
    }
    let backups = std::fs::read_dir(dir.join("label-backups")).unwrap().count();
    assert_eq!(backups, 10, "one backup per successful save, none overwritten");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_labelling_page_has_the_dataset_alone_and_says_who_holds_it() {
    use beckon_dataset::native::{claim, DatasetUse};
    let dir = std::env::temp_dir().join(format!("beckon-labels-claim-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    write_dataset(&dir, &[session("s1")]).unwrap();
    let first = claim(&dir, DatasetUse::Labelling).unwrap();
    let second = claim(&dir, DatasetUse::Labelling).unwrap_err().to_string();
    assert!(second.contains("busy") && second.contains(&format!("`beckon label` (process {})", std::process::id())), "{second}");
    let recording = claim(&dir, DatasetUse::Recording).unwrap_err().to_string();
    assert!(recording.contains("is labelling it"), "{recording}");
    drop(first);
    // Recordings share it; a labelling page waits for them to end.
    let (a, b) = (claim(&dir, DatasetUse::Recording).unwrap(), claim(&dir, DatasetUse::Recording).unwrap());
    let while_recording = claim(&dir, DatasetUse::Labelling).unwrap_err().to_string();
    assert!(while_recording.contains("recording"), "{while_recording}");
    drop((a, b));
    claim(&dir, DatasetUse::Labelling).unwrap();
    // A new folder can be claimed for recording and recorded into.
    let fresh = dir.join("new");
    let _c = claim(&fresh, DatasetUse::Recording).unwrap();
    beckon_dataset::native::check_recordable(&fresh).unwrap();
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_session_file_linked_to_outside_the_dataset_is_neither_read_nor_rewritten() {
    let dir = std::env::temp_dir().join(format!("beckon-labels-link-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    write_dataset(&dir.join("data"), &[session("s1")]).unwrap();
    // The session's file replaced by a link to a copy outside the dataset.
    let outside = dir.join("outside.jsonl");
    std::fs::rename(dir.join("data/sessions/s1.jsonl"), &outside).unwrap();
    std::os::unix::fs::symlink(&outside, dir.join("data/sessions/s1.jsonl")).unwrap();
    let before = std::fs::read(&outside).unwrap();
    let e = read_versioned(&dir.join("data"), "s1").unwrap_err().to_string();
    assert!(e.contains("outside the dataset") && e.contains("s1.jsonl"), "{e}");
    let marks = [LabelMark { frame: 0, track: 1, label: Some(true) }];
    let e = save_labels(&dir.join("data"), "s1", "0000000000000000", &marks).unwrap_err().to_string();
    assert!(e.contains("outside the dataset"), "{e}");
    assert_eq!(std::fs::read(&outside).unwrap(), before, "the file outside is untouched");
    // A link that stays inside the dataset is followed.
    std::fs::create_dir_all(dir.join("data/store")).unwrap();
    std::fs::rename(&outside, dir.join("data/store/s1.jsonl")).unwrap();
    std::fs::remove_file(dir.join("data/sessions/s1.jsonl")).unwrap();
    std::os::unix::fs::symlink("../store/s1.jsonl", dir.join("data/sessions/s1.jsonl")).unwrap();
    assert_eq!(read_versioned(&dir.join("data"), "s1").unwrap().0, session("s1"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_manifest_names_the_field_that_leaves_the_dataset() {
    let dir = std::env::temp_dir().join(format!("beckon-labels-manifest-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    write_dataset(&dir, &[session("s1")]).unwrap();
    let path = dir.join(beckon_dataset::native::MANIFEST);
    let mut m: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    m["sessions"][0]["video"] = serde_json::json!("../../etc/passwd");
    std::fs::write(&path, serde_json::to_string(&m).unwrap()).unwrap();
    let e = beckon_dataset::native::read_manifest(&dir).unwrap_err().to_string();
    assert!(e.contains("its video `../../etc/passwd`") && !e.contains("sessions/s1.jsonl"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}
