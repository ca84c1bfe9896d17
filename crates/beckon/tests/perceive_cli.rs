//! `beckon perceive` and `beckon extract` on the shared media (skipped without ../shared and
//! ONNX Runtime, required in CI).
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

mod common;
use common::shared;

use std::path::Path;
use std::process::Command;

use serde_json::Value;

fn beckon(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_beckon")).args(args).output().unwrap()
}

#[test]
fn perceive_json_has_the_documented_keys() {
    let Some(shared) = shared() else { return };
    let models = shared.join("models/reference");
    let o = beckon(&["perceive", shared.join("media/astronaut.png").to_str().unwrap(), "--json", "--models", models.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    let p = &v["persons"][0];
    assert_eq!(p["box"].as_array().unwrap().len(), 4);
    assert_eq!(p["keypoints"].as_array().unwrap().len(), 17);
    assert_eq!(p["keypoints"][0].as_array().unwrap().len(), 3);
    assert_eq!(p["face_box"].as_array().unwrap().len(), 4);
    assert!(p["score"].as_f64().unwrap() > 0.5);
    assert!(p["emotion"]["happy"].as_f64().unwrap() > 0.95);
    for e in beckon_dataset::EMOTION_NAMES {
        assert!(p["emotion"][e].is_number(), "{e}");
    }

    // Not an image: one line naming it, exit 1.
    let bad = std::env::temp_dir().join(format!("beckon-notimage-{}.png", std::process::id()));
    std::fs::write(&bad, b"hello").unwrap();
    let o = beckon(&["perceive", bad.to_str().unwrap(), "--models", models.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("not a readable PNG or JPEG") && err.trim_end().lines().count() == 1, "{err}");
    std::fs::remove_file(bad).unwrap();
}

#[test]
fn extract_writes_a_tracked_dataset_every_command_reads() {
    let Some(shared) = shared() else { return };
    let dir = std::env::temp_dir().join(format!("beckon-extract-{}", std::process::id()));
    let frames = dir.join("frames");
    std::fs::create_dir_all(&frames).unwrap();
    for i in 0..3 {
        std::fs::copy(shared.join("media/astronaut.png"), frames.join(format!("{i:04}.png"))).unwrap();
    }
    let out = dir.join("ds");
    let models = shared.join("models/reference");
    let o = beckon(&[
        "extract",
        "--source",
        frames.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--models",
        models.to_str().unwrap(),
        "--size",
        "320",
        "--fps",
        "10",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let sessions = beckon_dataset::DatasetSource::open(&out).unwrap().load_all(|_| {}).unwrap();
    assert_eq!(sessions.len(), 1);
    let s = &sessions[0];
    assert_eq!(s.frames.len(), 3);
    assert_eq!(s.frames[2].time_s, Some(0.2));
    let tracks = s.tracks();
    assert_eq!(tracks.len(), 1, "the same person in every frame is one track");
    assert_eq!(tracks[0].observations.len(), 3);
    assert!(s.frames[0].persons[0].emotion.is_some() && s.frames[0].persons[0].label.is_none());
    let o = beckon(&["data", "stats", out.to_str().unwrap(), "--json"]);
    assert!(o.status.success());
    let v: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["detections"], 3);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn extract_decodes_video_and_refuses_what_is_not_one() {
    let Some(shared) = shared() else { return };
    let dir = std::env::temp_dir().join(format!("beckon-extract-video-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let models = shared.join("models/reference");
    let out = dir.join("ds");
    let o = beckon(&[
        "extract",
        "--source",
        shared.join("media/vtest.avi").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--models",
        models.to_str().unwrap(),
        "--size",
        "320",
        "--max-frames",
        "12",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let s = beckon_dataset::DatasetSource::open(&out).unwrap().load(0).unwrap();
    assert_eq!(s.meta.id, "vtest");
    assert_eq!(s.frames.len(), 12);
    assert_eq!(s.meta.image_size, Some([768, 576]));
    // vtest.avi runs at 10 fps: frame 10 is at 1 s.
    assert!((s.frames[10].time_s.unwrap() - 1.0).abs() < 1e-6, "{:?}", s.frames[10].time_s);

    let not_video = dir.join("notes.avi");
    std::fs::write(&not_video, b"this is text").unwrap();
    let bad_out = dir.join("bad");
    let o = beckon(&[
        "extract",
        "--source",
        not_video.to_str().unwrap(),
        "--out",
        bad_out.to_str().unwrap(),
        "--models",
        models.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("notes.avi") && err.contains("not a video") && err.trim_end().lines().count() == 1, "{err}");
    assert!(!bad_out.exists(), "nothing written");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn run_streams_a_video_into_events_and_frame_records() {
    let Some(shared) = shared() else { return };
    let (dir, model) = common::setup("run");
    let models = shared.join("models/reference");
    let (events, frames, video) = (dir.join("events.jsonl"), dir.join("frames.jsonl"), dir.join("annotated.mkv"));
    let o = beckon(&[
        "run",
        "--source",
        shared.join("media/vtest.avi").to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
        "--models",
        models.to_str().unwrap(),
        "--size",
        "320",
        "--max-frames",
        "30",
        "--tau",
        "0.0",
        "--events",
        events.to_str().unwrap(),
        "--frames",
        frames.to_str().unwrap(),
        "--out-video",
        video.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: Value = serde_json::from_str(String::from_utf8_lossy(&o.stderr).trim()).unwrap();
    assert_eq!(summary["frames_read"], 30);
    assert_eq!(summary["frames_processed"].as_u64().unwrap() + summary["frames_dropped"].as_u64().unwrap(), 30);
    let frame_lines: Vec<Value> = std::fs::read_to_string(&frames).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(frame_lines.len(), 30);
    // With tau 0 every scored frame is above it: any track seen 15 + 6 frames engages, and the
    // run's end disengages it; engage and disengage come in pairs per track.
    let evs: Vec<Value> = std::fs::read_to_string(&events).unwrap().lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    let engages = evs.iter().filter(|e| e["event"] == "engage").count();
    assert_eq!(engages as u64, summary["engagements"].as_u64().unwrap());
    assert_eq!(engages, evs.iter().filter(|e| e["event"] == "disengage").count());
    let long_tracks = {
        let mut n = std::collections::HashMap::new();
        for f in &frame_lines {
            for t in f["tracks"].as_array().unwrap() {
                *n.entry(t["track"].as_u64().unwrap()).or_insert(0) += 1;
            }
        }
        n.values().filter(|&&c| c >= 21).count()
    };
    assert!(engages >= long_tracks, "{engages} engagements, {long_tracks} tracks of >= 21 frames");
    for e in &evs {
        assert!(e["track"].is_u64() && e["frame"].is_u64() && e["time_s"].is_number() && e["box"].as_array().unwrap().len() == 4);
    }

    // The annotated video decodes to every processed frame at the source's size, and each
    // tracked box's top edge carries its state colour (grey, yellow or green, through the codec).
    let mut decoded = beckon_sources::Source::open(&video).unwrap();
    let mut n = 0;
    let mut checked = 0;
    while let Some(f) = decoded.next_frame().unwrap() {
        assert_eq!((f.image.width(), f.image.height()), (768, 576));
        for t in frame_lines[f.index]["tracks"].as_array().unwrap() {
            let b: Vec<f64> = t["box"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
            let (x, y) = (((b[0] + b[2]) / 2.0) as u32, b[1].round().max(0.0) as u32);
            if x >= 768 || y >= 576 {
                continue;
            }
            let p = f.image.get_pixel(x, y).0;
            let near = |c: [u8; 3]| p.iter().zip(c).map(|(&a, b)| (i32::from(a) - i32::from(b)).abs()).sum::<i32>() < 90;
            assert!(near([160, 160, 160]) || near([240, 200, 0]) || near([0, 200, 70]), "frame {}: {p:?} on the box edge", f.index);
            checked += 1;
        }
        n += 1;
    }
    assert_eq!(n, 30);
    assert!(checked > 0, "no tracked box to check in 30 frames");

    // A camera that is not there: one line naming it, exit 1.
    let o = beckon(&["run", "--source", "/dev/video99", "--model", model.to_str().unwrap(), "--models", models.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("/dev/video99") && err.contains("no such camera") && err.trim_end().lines().count() == 1, "{err}");

    // A missing model: one line, exit 1, no event file.
    let gone = dir.join("none.jsonl");
    let o = beckon(&[
        "run",
        "--source",
        shared.join("media/vtest.avi").to_str().unwrap(),
        "--model",
        dir.join("missing.bkn").to_str().unwrap(),
        "--models",
        models.to_str().unwrap(),
        "--events",
        gone.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("missing.bkn"));
    assert!(!gone.exists());
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn yolo_input_fitted_runs_a_4_3_image_at_640_x_480_and_square_at_640_x_640() {
    // The default models folder (scripts/test.sh installs it, fitted inputs included).
    let Some(shared) = shared() else { return };
    let image = shared.join("media/basketball1.png");
    let input = |extra: &[&str]| -> String {
        let mut args = vec!["bench", "perceive", image.to_str().unwrap(), "--runs", "1", "--json"];
        args.extend_from_slice(extra);
        let o = beckon(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let v: Value = serde_json::from_slice(&o.stdout).unwrap();
        v["yolo_input"].as_str().unwrap().to_owned()
    };
    assert_eq!(input(&[]), "640x640");
    assert_eq!(input(&["--yolo-input", "fitted"]), "640x480");
    assert_eq!(input(&["--yolo-input", "fitted", "--size", "480"]), "480x384");
    // A folder without fitted files falls back to the square.
    let reference = shared.join("models/reference");
    assert_eq!(input(&["--yolo-input", "fitted", "--models", reference.to_str().unwrap()]), "640x640");
    let o = beckon(&["perceive", image.to_str().unwrap(), "--yolo-input", "round"]);
    assert_eq!(o.status.code(), Some(2), "a value outside the set is a usage error");
}

#[test]
fn demo_runs_the_default_model_on_the_sample_video() {
    let Some(shared) = shared() else { return };
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let out = std::env::temp_dir().join(format!("beckon-demo-{}", std::process::id()));
    // The default models folder (scripts/test.sh installs it), at the demo's default 640 input.
    let _ = shared;
    let o = Command::new(env!("CARGO_BIN_EXE_beckon"))
        .args(["demo", "--max-frames", "25", "--out", out.to_str().unwrap()])
        .current_dir(&root)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: Value = serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["frames_read"], 25);
    assert_eq!(std::fs::read_to_string(out.join("frames.jsonl")).unwrap().lines().count(), 25);
    assert!(out.join("events.jsonl").is_file());
    let mut video = beckon_sources::Source::open(&out.join("annotated.mp4")).unwrap();
    let mut n = 0;
    while video.next_frame().unwrap().is_some() {
        n += 1;
    }
    assert_eq!(n, 25);
    // The second part: the release session with the clearest onset, replayed to an engagement.
    let replay: Value = serde_json::from_str(&std::fs::read_to_string(out.join("replay-summary.json")).unwrap()).unwrap();
    assert!(replay["engagements"].as_u64().unwrap() >= 1, "the demo's replay shows an engagement: {replay}");
    let mut video = beckon_sources::Source::open(&out.join("replay.mp4")).unwrap();
    let mut n = 0;
    while video.next_frame().unwrap().is_some() {
        n += 1;
    }
    assert_eq!(n as u64, replay["frames_processed"].as_u64().unwrap());
    assert!(std::fs::read_to_string(out.join("replay-events.jsonl")).unwrap().contains(r#""event":"engage""#));
    std::fs::remove_dir_all(out).unwrap();
}

#[test]
fn eval_trials_counts_engagements_against_labels() {
    let Some(shared) = shared() else { return };
    let dir = std::env::temp_dir().join(format!("beckon-trials-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let video = shared.join("media/vtest.avi");
    // The same clip under both labels, with tau 0 (every scored frame above it): a person
    // tracked for 21 frames engages in both, so one TP and one FP.
    let csv = dir.join("trials.csv");
    std::fs::write(&csv, format!("video,label\n{v},interaction\n{v},no_interaction # same clip\n", v = video.display())).unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let out = dir.join("out");
    let o = Command::new(env!("CARGO_BIN_EXE_beckon"))
        // The default models folder (scripts/test.sh installs it) at 480: vtest's people are
        // small, and at 320 none is tracked for 21 of these 60 frames.
        .args([
            "eval",
            "trials",
            "--trials",
            csv.to_str().unwrap(),
            "--max-frames",
            "60",
            "--tau",
            "0",
            "--size",
            "480",
            "--out",
            out.to_str().unwrap(),
        ])
        .current_dir(&root)
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: Value = serde_json::from_str(&std::fs::read_to_string(out.join("trials.json")).unwrap()).unwrap();
    assert_eq!(r["confusion"], serde_json::json!({"tp": 1, "fp": 1, "tn": 0, "fn": 0}));
    assert_eq!(r["accuracy"], 0.5);
    assert_eq!(r["precision"], 0.5);
    assert_eq!(r["recall"], 1.0);
    let t = &r["trials"][0];
    assert_eq!(t["detected"], true);
    // Engagement needs 15 frames for a first probability plus 7 above tau: after >= 21 frames.
    let secs = t["time_to_engage_s"].as_f64().unwrap();
    assert!(t["first_engage_frame"].as_u64().unwrap() >= 21 && secs >= 2.0, "{t}");
    assert!(out.join("confusion.png").is_file() && out.join("trials.md").is_file());

    // A bad label: one line naming the file and line.
    std::fs::write(&csv, format!("{},maybe\n", video.display())).unwrap();
    let o = beckon(&["eval", "trials", "--trials", csv.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("trials.csv: line 1") && err.contains("maybe"), "{err}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_damaged_or_cut_video_is_read_to_its_end_without_a_panic() {
    let Some(shared) = shared() else { return };
    let dir = std::env::temp_dir().join(format!("beckon-damaged-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bytes = std::fs::read(shared.join("media/vtest.avi")).unwrap();
    // Cut after ~1 MB (mid-frame), and a copy of that with 100 kB zeroed in the middle.
    let cut = dir.join("cut.avi");
    std::fs::write(&cut, &bytes[..1_000_000]).unwrap();
    let mut damaged = bytes[..1_000_000].to_vec();
    damaged[500_000..600_000].iter_mut().for_each(|b| *b = 0);
    let hole = dir.join("hole.avi");
    std::fs::write(&hole, &damaged).unwrap();
    let models = shared.join("models/reference");
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/default.bkn");
    let mut counts = Vec::new();
    for video in [&cut, &hole] {
        let frames = dir.join("frames.jsonl");
        let o = beckon(&[
            "run",
            "--source",
            video.to_str().unwrap(),
            "--model",
            model.to_str().unwrap(),
            "--models",
            models.to_str().unwrap(),
            "--size",
            "320",
            "--events",
            dir.join("events.jsonl").to_str().unwrap(),
            "--frames",
            frames.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        // Read to its end, outputs complete, and reported as cut: a warning and exit 3.
        assert_eq!(o.status.code(), Some(3), "{}: {err}", video.display());
        assert!(err.contains("warning") && err.contains("frames its header declares"), "{err}");
        let summary: Value = serde_json::from_str(err.lines().next().unwrap()).unwrap();
        assert_eq!(summary["ended_early"], true);
        let n = std::fs::read_to_string(&frames).unwrap().lines().count();
        assert_eq!(n as u64, summary["frames_processed"].as_u64().unwrap());
        counts.push(n);
    }
    // The cut file yields its whole frames; the damaged one skips what it cannot decode.
    assert!(counts[0] > 50 && counts[1] > 0 && counts[1] < counts[0], "{counts:?}");
    std::fs::remove_dir_all(dir).unwrap();
}

/// `run --record DIR` appends each run as a session of a Beckon dataset that every command
/// reads; with `--record-video` the source's frames go beside it, frame for frame.
#[test]
fn run_records_each_run_as_a_session_every_command_reads() {
    let Some(shared) = shared() else { return };
    let (dir, model) = common::setup("record");
    let data = dir.join("robot");
    let run = |extra: &[&str]| {
        let o = beckon(
            &[
                &[
                    "run",
                    "--source",
                    shared.join("media/vtest.avi").to_str().unwrap(),
                    "--model",
                    model.to_str().unwrap(),
                    "--models",
                    shared.join("models/reference").to_str().unwrap(),
                    "--size",
                    "320",
                    "--max-frames",
                    "30",
                    "--events",
                    "/dev/null",
                    "--record",
                    data.to_str().unwrap(),
                ][..],
                extra,
            ]
            .concat(),
        );
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8_lossy(&o.stderr).into_owned()
    };
    let first = run(&["--record-scene", "hall"]);
    assert!(first.contains("recorded session"), "{first}");
    // A second run into the same folder appends (same start second: a suffixed id).
    run(&["--record-video"]);
    let sessions = beckon_dataset::DatasetSource::open(&data).unwrap().load_all(|_| {}).unwrap();
    assert_eq!(sessions.len(), 2);
    assert_ne!(sessions[0].meta.id, sessions[1].meta.id);
    for s in &sessions {
        assert_eq!(s.frames.len(), 30, "{}", s.meta.id);
        assert_eq!((s.meta.image_size, s.meta.fps, s.meta.source.as_str()), (Some([768, 576]), Some(10.0), "vtest.avi"));
        // The source's frame times, and tracked people without labels.
        let times: Vec<f64> = s.frames.iter().map(|f| f.time_s.unwrap()).collect();
        assert!(times.windows(2).all(|w| (w[1] - w[0] - 0.1).abs() < 1e-6), "{times:?}");
        assert!(s.frames.iter().flat_map(|f| &f.persons).any(|p| p.track.is_some()));
        assert!(s.frames.iter().flat_map(|f| &f.persons).all(|p| p.label.is_none()));
    }
    assert_eq!(sessions[0].meta.scene.as_deref(), Some("hall"));
    let manifest: Value = serde_json::from_str(&std::fs::read_to_string(data.join("beckon-dataset.json")).unwrap()).unwrap();
    let entries = manifest["sessions"].as_array().unwrap();
    assert!(entries[0].get("video").is_none(), "no images kept unless asked");
    let video = data.join(entries[1]["video"].as_str().unwrap());
    let mut frames = 0;
    let mut src = beckon_sources::Source::open(&video).unwrap();
    while src.next_frame().unwrap().is_some() {
        frames += 1;
    }
    assert_eq!(frames, 30, "the video holds the session's frames");
    // No temporaries left, and `data stats` reads the folder.
    let hidden: Vec<_> =
        std::fs::read_dir(data.join("sessions")).unwrap().flatten().filter(|e| e.file_name().to_string_lossy().starts_with('.')).collect();
    assert!(hidden.is_empty(), "{hidden:?}");
    let o = beckon(&["data", "stats", data.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // A folder that is not a dataset is refused before any work.
    let other = dir.join("other");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "x").unwrap();
    let o = beckon(&[
        "run",
        "--source",
        shared.join("media/vtest.avi").to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
        "--record",
        other.to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("not a Beckon dataset"), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::remove_dir_all(dir).unwrap();
}
