//! Sessions recorded into a dataset (`run --record`): complete or absent, appended, never
//! sharing an id.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use beckon_dataset::native::{check_recordable, SessionRecorder};
use beckon_dataset::{DatasetSource, Observation, SessionMeta};

fn meta(id: &str) -> SessionMeta {
    SessionMeta { id: id.into(), scene: None, recorded: None, source: "cam".into(), image_size: Some([640, 480]), fps: Some(30.0) }
}

fn person() -> Observation {
    Observation {
        track: Some(1),
        box_in_image: [10.0, 20.0, 110.0, 320.0],
        score: Some(0.9),
        keypoints_in_image: std::array::from_fn(|k| [20.0 + k as f32, 40.0 + 10.0 * k as f32, 0.8]),
        emotion: None,
        label: None,
    }
}

#[test]
fn recorded_sessions_are_complete_or_absent_and_never_share_an_id() {
    let dir = std::env::temp_dir().join(format!("beckon-record-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    check_recordable(&dir).unwrap();
    // Two recordings at once ask for the same id: the second gets a suffix.
    let mut a = SessionRecorder::create(&dir, meta("20261220_120000")).unwrap();
    let mut b = SessionRecorder::create(&dir, meta("20261220_120000")).unwrap();
    assert_eq!((a.id(), b.id()), ("20261220_120000", "20261220_120000-2"));
    for k in 0..3 {
        a.push(Some(k as f64 / 30.0), &[person()]).unwrap();
    }
    b.push(None, &[]).unwrap();
    // Before the end nothing is listed and no session file stands under its final name.
    assert!(!dir.join("beckon-dataset.json").exists());
    assert!(!dir.join("sessions/20261220_120000.jsonl").exists());
    a.finish(None).unwrap();
    // A recording that ends without finishing (an error path drops it) leaves nothing.
    drop(b);
    let sessions = DatasetSource::open(&dir).unwrap().load_all(|_| {}).unwrap();
    assert_eq!(sessions.len(), 1);
    assert_eq!(sessions[0].frames.len(), 3);
    assert_eq!(sessions[0].frames[2].time_s, Some(2.0 / 30.0));
    let files: Vec<String> =
        std::fs::read_dir(dir.join("sessions")).unwrap().flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect();
    assert_eq!(files, ["20261220_120000.jsonl"]);
    // A killed run's temporary (a process that no longer runs) is not a session and does not
    // hold the id; the next recording removes it and appends beside the first.
    let dead = dir.join("sessions/.20261220_130000.jsonl.4000000000.tmp");
    std::fs::write(&dead, "{\"frame\":0").unwrap();
    let mut c = SessionRecorder::create(&dir, meta("20261220_130000")).unwrap();
    assert_eq!(c.id(), "20261220_130000");
    assert!(!dead.exists());
    c.push(Some(0.0), &[person()]).unwrap();
    c.finish(Some("sessions/20261220_130000.mp4".into())).unwrap();
    assert_eq!(DatasetSource::open(&dir).unwrap().load_all(|_| {}).unwrap().len(), 2);
    // A bad observation is refused with its frame and field, and an empty session not listed.
    let mut d = SessionRecorder::create(&dir, meta("x")).unwrap();
    let mut bad = person();
    bad.box_in_image[0] = f32::NAN;
    let e = d.push(Some(0.0), &[bad]).unwrap_err().to_string();
    assert!(e.contains("frame 0, person 0"), "{e}");
    assert!(d.finish(None).unwrap().is_none());
    assert_eq!(DatasetSource::open(&dir).unwrap().load_all(|_| {}).unwrap().len(), 2);
    // A folder of other things is not one to record into.
    let other = dir.join("elsewhere");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("a.txt"), "x").unwrap();
    assert!(check_recordable(&other).unwrap_err().to_string().contains("not a Beckon dataset"));
    std::fs::remove_dir_all(dir).unwrap();
}
