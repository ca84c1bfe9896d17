//! `beckon data ...` as a user runs it: real binary, real files.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use std::path::{Path, PathBuf};
use std::process::Command;

use serde_json::Value as Json;

fn beckon(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_beckon")).args(args).output().unwrap()
}

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../dataset/tests/fixtures")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("beckon-cli-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn stats_json(dir: &Path) -> Json {
    let out = beckon(&["data", "stats", dir.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    serde_json::from_slice(&out.stdout).unwrap()
}

#[test]
fn stats_json_matches_what_numpy_wrote() {
    let got = stats_json(&fixtures());
    let want: Json = serde_json::from_str(&std::fs::read_to_string(fixtures().join("expected.json")).unwrap()).unwrap();
    for key in ["sessions", "frames", "detections", "intent_detections", "frames_by_persons", "no_face"] {
        assert_eq!(got[key], want["total"][key], "{key}");
    }
    assert_eq!(got["format"], "mint-rvae-release");
}

#[test]
fn convert_then_stats_gives_the_same_counts() {
    let out_dir = tmp("convert");
    let ds = out_dir.join("ds");
    let out = beckon(&["data", "convert", fixtures().to_str().unwrap(), "--out", ds.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mut a = stats_json(&fixtures());
    let mut b = stats_json(&ds);
    assert_eq!(b["format"], "beckon-dataset");
    for j in [&mut a, &mut b] {
        let o = j.as_object_mut().unwrap();
        o.remove("format");
        o.remove("scene_note");
    }
    assert_eq!(a, b);
    std::fs::remove_dir_all(out_dir).unwrap();
}

#[test]
fn convert_keeps_the_sessions_named_and_refuses_unknown_ones() {
    let d = tmp("convert-part");
    let fx = fixtures();
    let fx = fx.to_str().unwrap();
    let ids = |ds: &Path| -> Vec<String> {
        let m: Json = serde_json::from_str(&std::fs::read_to_string(ds.join("beckon-dataset.json")).unwrap()).unwrap();
        m["sessions"].as_array().unwrap().iter().map(|s| s["id"].as_str().unwrap().to_owned()).collect()
    };
    let (one, rest) = (d.join("one"), d.join("rest"));
    let o = beckon(&["data", "convert", fx, "--sessions", "20250723_093000", "--out", one.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(ids(&one), ["20250723_093000"]);
    let o = beckon(&["data", "convert", fx, "--except-sessions", "20250723_093000", "--out", rest.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(ids(&rest), ["20250507_120000", "20250730_170000"]);
    let o = beckon(&["data", "convert", fx, "--scenes", "env2", "--out", d.join("env2").to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(ids(&d.join("env2")), ["20250730_170000"]);
    // An unknown id is named, escaped and cut, and nothing is written.
    let weird = format!("no\nsuch{}", "x".repeat(200));
    let o = beckon(&["data", "convert", fx, "--sessions", &weird, "--out", d.join("none").to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1));
    assert!(err.contains("no session `no\\nsuch") && err.contains('…') && err.lines().count() == 1, "{err}");
    assert!(!d.join("none").exists());
    std::fs::remove_dir_all(d).unwrap();
}

#[test]
fn export_writes_one_row_per_person_frame() {
    let d = tmp("export");
    let csv = d.join("all.csv");
    let out = beckon(&["data", "export", fixtures().to_str().unwrap(), "--out", csv.to_str().unwrap()]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = std::fs::read_to_string(&csv).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    let want: Json = serde_json::from_str(&std::fs::read_to_string(fixtures().join("expected.json")).unwrap()).unwrap();
    assert_eq!(lines.len() as u64, 1 + want["total"]["detections"].as_u64().unwrap(), "header + one row per detection");
    let header: Vec<&str> = lines[0].split(',').collect();
    assert_eq!(header.len(), 5 + 4 + 51 + 7);
    assert_eq!(&header[..5], &["session", "scene", "track", "frame", "label"]);
    assert_eq!(header[9], "nose_x");
    assert_eq!(header[66], "emotion_neutral");
    assert!(lines[1..].iter().all(|l| l.split(',').count() == header.len()));
    // The first data row is session 20250507_120000, frame 2 (frames 0 and 1 are empty).
    let first: Vec<&str> = lines[1].split(',').collect();
    assert_eq!(&first[..5], &["20250507_120000", "env1", "1", "2", "0"]);
    // No face at frames 5 and 6 of that session: empty emotion cells.
    let no_face = lines.iter().filter(|l| l.ends_with(",,,,,,")).count();
    assert_eq!(no_face, 2);

    // --normalised writes eq. (1) coordinates: inside the box, so mostly in [0, 1].
    let norm = d.join("norm.csv");
    assert!(beckon(&["data", "export", fixtures().to_str().unwrap(), "--out", norm.to_str().unwrap(), "--normalised"]).status.success());
    let text = std::fs::read_to_string(&norm).unwrap();
    let row: Vec<f64> = text.lines().nth(1).unwrap().split(',').skip(9).take(51).map(|v| v.parse().unwrap()).collect();
    assert!(row.chunks(3).all(|k| (0.0..=1.0).contains(&k[0]) && (0.0..=1.0).contains(&k[1])));
    std::fs::remove_dir_all(d).unwrap();
}

#[test]
fn bad_input_is_one_line_a_failure_and_nothing_written() {
    let d = tmp("bad");
    for bad in ["nan_pose.npz", "evil.npz", "truncated.npz"] {
        let one = d.join(bad.replace(".npz", ""));
        std::fs::create_dir_all(&one).unwrap();
        std::fs::copy(fixtures().join("bad").join(bad), one.join(bad)).unwrap();
        let csv = d.join(format!("{bad}.csv"));
        let out = beckon(&["data", "export", one.to_str().unwrap(), "--out", csv.to_str().unwrap()]);
        assert_eq!(out.status.code(), Some(1));
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(err.trim_end().lines().count(), 1, "{err}");
        assert!(err.starts_with("beckon: error: ") && err.contains(bad), "{err}");
        assert!(!csv.exists(), "{bad}: a CSV was written");
        assert_eq!(std::fs::read_dir(&d).unwrap().filter(|e| e.as_ref().unwrap().path().is_file()).count(), 0, "temporary left behind");
    }
    let out = beckon(&["data", "stats", d.join("nowhere").to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("nowhere: not a folder"));
    std::fs::remove_dir_all(d).unwrap();
}

#[test]
fn every_subcommand_has_help() {
    let all: &[&[&str]] = &[
        &["--help"],
        &["data", "--help"],
        &["data", "stats", "--help"],
        &["data", "export", "--help"],
        &["data", "convert", "--help"],
        &["train", "--help"],
        &["eval", "--help"],
        &["eval", "cross-subject", "--help"],
        &["eval", "cross-scene", "--help"],
        &["rvae", "--help"],
        &["rvae", "train", "--help"],
        &["rvae", "sample", "--help"],
        &["rvae", "realism", "--help"],
        &["perceive", "--help"],
        &["extract", "--help"],
        &["run", "--help"],
        &["bench", "--help"],
        &["bench", "stream", "--help"],
    ];
    for args in all {
        let out = beckon(args);
        assert!(out.status.success());
        assert!(String::from_utf8_lossy(&out.stdout).contains("Usage: beckon"));
    }
}

/// `data suggest` on the release: the agreement it reports is the one docs/history.md gives
/// (the defaults were chosen there, so this is a floor, not a target), and `--out` writes a
/// dataset whose labels are the suggestion's.
#[test]
fn suggested_labels_agree_with_the_releases_and_are_written_as_a_dataset() {
    let release = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../../shared/data/mint-rvae/Env1_2");
    if !release.is_dir() {
        assert!(std::env::var_os("CI").is_none(), "CI must have ../shared");
        return;
    }
    let out = tmp("suggest");
    let o = beckon(&["data", "suggest", release.to_str().unwrap(), "--out", out.join("s").to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8_lossy(&o.stdout);
    let all = text.lines().find(|l| l.starts_with("all: ")).unwrap();
    let agreeing: usize = all.split("sessions agreeing ").nth(1).unwrap().split(' ').next().unwrap().parse().unwrap();
    assert!(agreeing >= 65, "{all}");
    assert!(text.lines().any(|l| l.starts_with("scene env2: ")), "per scene: {text}");
    let stats = stats_json(&out.join("s"));
    assert_eq!(stats["sessions"], 77);
    assert!(stats["intent_detections"].as_u64().unwrap() > 0);
    // Stricter than anyone in the release can be: nobody is suggested.
    let o = beckon(&["data", "suggest", release.to_str().unwrap(), "--min-height-share", "1", "--out", out.join("none").to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_eq!(stats_json(&out.join("none"))["intent_detections"], 0);
    std::fs::remove_dir_all(out).unwrap();
}
