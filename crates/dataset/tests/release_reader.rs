//! The reader against files numpy itself wrote (`scripts/make_fixtures.py`), whose contents
//! numpy reported in `fixtures/expected.json`, and against the real release in `../shared`.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use std::path::{Path, PathBuf};

use beckon_dataset::{native, release, DatasetError, DatasetFormat, DatasetSource, DatasetStats, TrackerConfig};
use serde_json::Value as Json;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures")
}

fn expected() -> Json {
    let text = std::fs::read_to_string(fixtures().join("expected.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn floats(v: &Json) -> Vec<f64> {
    let mut out = Vec::new();
    fn walk(v: &Json, out: &mut Vec<f64>) {
        match v {
            Json::Array(a) => a.iter().for_each(|x| walk(x, out)),
            x => out.push(x.as_f64().unwrap()),
        }
    }
    walk(v, &mut out);
    out
}

#[test]
fn fixture_counts_match_what_numpy_wrote() {
    let source = DatasetSource::open(&fixtures()).unwrap();
    assert_eq!(source.format(), DatasetFormat::Release);
    let sessions = source.load_all(|_| {}).unwrap();
    let stats = serde_json::to_value(DatasetStats::of(&sessions)).unwrap();
    let want = &expected()["total"];
    for key in ["sessions", "frames", "detections", "intent_detections", "no_face", "frames_by_persons"] {
        assert_eq!(stats[key], want[key], "{key}");
    }
}

#[test]
fn fixture_values_match_numpy_exactly() {
    let e = expected();
    for (name, want) in e["sessions"].as_object().unwrap() {
        let s = release::read_release_session(&fixtures().join(name), TrackerConfig::default()).unwrap();
        let first = s.frames.iter().flat_map(|f| &f.persons).next().unwrap();
        let got_box: Vec<f64> = first.box_in_image.iter().map(|&v| f64::from(v)).collect();
        assert_eq!(got_box, floats(&want["first_box"]), "{name} box");
        // float32 in the file, so f32 -> f64 is exact against numpy's .astype(float).
        let got_pose: Vec<f64> = first.keypoints_in_image.iter().flatten().map(|&v| f64::from(v)).collect();
        assert_eq!(got_pose, floats(&want["first_pose"]), "{name} pose");
        let want_emotion: Vec<f64> = floats(&want["first_feature_emotion"]).iter().map(|p| p / 100.0).collect();
        let got_emotion = first.emotion.unwrap();
        for (g, w) in got_emotion.iter().zip(&want_emotion) {
            assert!((f64::from(*g) - w).abs() < 1e-7, "{name} emotion {g} vs {w}");
        }
    }
}

#[test]
fn session_metadata_comes_from_the_file_name() {
    let s = release::read_release_session(&fixtures().join("feature_session_20250730_170000.npz"), TrackerConfig::default()).unwrap();
    assert_eq!(s.meta.id, "20250730_170000");
    assert_eq!(s.meta.scene.as_deref(), Some("env2"));
    assert_eq!(s.meta.recorded.as_deref(), Some("2025-07-30T17:00:00"));
    assert_eq!(s.meta.image_size, Some([640, 320 + 160]));
}

#[test]
fn tracks_follow_the_people_the_generator_made() {
    // Session 1: one walker over frames 2..29 with a duplicate box at frame 8.
    let s = release::read_release_session(&fixtures().join("feature_session_20250507_120000.npz"), TrackerConfig::default()).unwrap();
    let tracks = s.tracks();
    assert_eq!(tracks.len(), 1, "the duplicate must not start a track");
    assert_eq!(tracks[0].observations.len(), 28);
    assert_eq!(s.frames[8].persons.iter().filter(|o| o.track.is_none()).count(), 1);
    // Session 3: the walker all 25 frames, and a second person in frames 4..9.
    let s = release::read_release_session(&fixtures().join("feature_session_20250730_170000.npz"), TrackerConfig::default()).unwrap();
    let lens: Vec<(usize, u32)> = s.tracks().iter().map(|t| (t.observations.len(), t.observations[0].0)).collect();
    assert_eq!(lens, vec![(25, 0), (6, 4)]);
}

#[test]
fn every_pickle_protocol_reads_the_same() {
    let e = &expected()["pickle"];
    for proto in 2..=5 {
        let bytes = std::fs::read(fixtures().join(format!("frames_protocol{proto}.pkl"))).unwrap();
        let v = beckon_formats::unpickle(&bytes).unwrap_or_else(|err| panic!("protocol {proto}: {err}"));
        let beckon_formats::Value::Array(a) = v else { panic!("protocol {proto}: not an array") };
        let frames = a.objects().unwrap();
        assert_eq!(frames.len() as u64, e["frames"].as_u64().unwrap());
        let first = &frames[0].as_seq().unwrap()[0];
        let beckon_formats::Value::Array(pose) = first.get("pose").unwrap() else { panic!() };
        assert_eq!(pose.to_f64_vec().unwrap(), floats(&e["first_pose"]), "protocol {proto}");
        let region: Vec<f64> = first.get("region").unwrap().as_seq().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
        assert_eq!(region, floats(&e["region"]), "protocol {proto} numpy scalars");
        let labels: Vec<String> = frames
            .iter()
            .flat_map(|f| f.as_seq().unwrap())
            .map(|p| match p.get("label") {
                Some(beckon_formats::Value::Str(s)) => s.clone(),
                _ => panic!(),
            })
            .collect();
        let want: Vec<String> = e["labels"].as_array().unwrap().iter().map(|v| v.as_str().unwrap().to_owned()).collect();
        assert_eq!(labels, want);
    }
}

fn bad(name: &str) -> String {
    let path = fixtures().join("bad").join(name);
    release::read_release_session(&path, TrackerConfig::default()).unwrap_err().to_string()
}

#[test]
fn bad_files_get_one_line_naming_file_frame_and_field() {
    let cases = [
        ("truncated.npz", "not a zip archive"),
        ("corrupt.npz", ""),
        ("not_release.npz", "not a MINT-RVAE release file: no `dataset` array (it holds: weights)"),
        ("nan_pose.npz", "frame 3, person 0, field `pose`: value [5, 1] is NaN"),
        ("short_pose.npz", "frame 2, person 0, field `pose`: expected shape [17, 3], found [16, 3]"),
        ("bad_label.npz", "frame 4, person 0, field `label`: expected `interaction` or `no_interaction`, found `maybe`"),
        ("empty_session.npz", "session has no frames"),
        ("evil.npz", "refusing global `posix.system`"),
    ];
    for (file, fragment) in cases {
        let msg = bad(file);
        assert!(msg.contains(file), "{msg}");
        assert!(msg.contains(fragment), "{file}: {msg}");
        assert!(!msg.contains('\n'), "{msg}");
    }
}

#[test]
fn a_native_dataset_round_trips_losslessly() {
    let sessions = DatasetSource::open(&fixtures()).unwrap().load_all(|_| {}).unwrap();
    let dir = std::env::temp_dir().join(format!("beckon-roundtrip-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    native::write_dataset(&dir, &sessions).unwrap();
    let source = DatasetSource::open(&dir).unwrap();
    assert_eq!(source.format(), DatasetFormat::Beckon);
    let back = source.load_all(|_| {}).unwrap();
    assert_eq!(back, sessions);

    // A session file cut short is noticed.
    let file = dir.join("sessions/20250507_120000.jsonl");
    let text = std::fs::read_to_string(&file).unwrap();
    let cut: Vec<&str> = text.lines().take(10).collect();
    std::fs::write(&file, cut.join("\n")).unwrap();
    let err = DatasetSource::open(&dir).unwrap().load(0).unwrap_err();
    assert!(matches!(err, DatasetError::File { .. }));
    assert!(err.to_string().contains("10 frames, the manifest says 30"), "{err}");

    // A manifest from a newer Beckon is refused, not guessed at.
    let m = dir.join(native::MANIFEST);
    let text = std::fs::read_to_string(&m).unwrap().replace("\"version\": 1", "\"version\": 7");
    std::fs::write(&m, text).unwrap();
    let err = DatasetSource::open(&dir).unwrap_err().to_string();
    assert!(err.contains("format version 7 is not supported"), "{err}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The shared release, where it is beside the checkout (CI has it; so does every developer).
fn release_dir() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/mint-rvae/Env1_2");
    if dir.is_dir() {
        Some(dir)
    } else if std::env::var_os("CI").is_some() {
        panic!("CI must have ../shared/data/mint-rvae/Env1_2 beside the checkout");
    } else {
        eprintln!("skipping: {} not found", dir.display());
        None
    }
}

#[test]
fn the_real_release_has_the_counts_numpy_reports() {
    let Some(dir) = release_dir() else { return };
    let sessions = DatasetSource::open(&dir).unwrap().load_all(|_| {}).unwrap();
    let stats = serde_json::to_value(DatasetStats::of(&sessions)).unwrap();
    let want: Json = serde_json::json!({"sessions":77,"frames":10999,"detections":10170,"intent_detections":3350,
        "frames_by_persons":{"0":890,"1":10048,"2":61},"no_face":1418});
    for (k, v) in want.as_object().unwrap() {
        assert_eq!(&stats[k], v, "{k}");
    }
    assert_eq!(stats["sessions_with_intent"], 39);
    // Per-date counts from the release's README, grouped by the inferred scenes.
    assert_eq!(stats["by_scene"]["env1"]["sessions"], 54);
    assert_eq!(stats["by_scene"]["env1"]["frames"], 2284 + 1953 + 3005);
    assert_eq!(stats["by_scene"]["env2"]["sessions"], 23);
    assert_eq!(stats["by_scene"]["env2"]["frames"], 3757);
}
