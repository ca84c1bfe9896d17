//! `beckon replay` on a session of the authors' release: the events are those of streaming the
//! session through the intent runtime frame by frame (the live code from tracked observations
//! on), every frame is drawn with the recording's label band, and an unknown session is one
//! line naming it. Skipped without ../shared, required in CI.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

mod common;
use common::{json_lines, run_args, setup_with, shared};

use std::path::Path;
use std::process::Command;

/// The session `beckon demo` replays (its rule picks it from the default model's validation
/// sessions; see `crates/beckon/src/commands/demo.rs`).
const SESSION: &str = "20250723_162041";

#[test]
fn replay_streams_the_live_runtime_and_draws_the_labels() {
    let Some(shared) = shared() else { return };
    let data = shared.join("data/mint-rvae/Env1_2");
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/default.bkn");
    let dir = std::env::temp_dir().join(format!("beckon-replay-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (events, frames, video) = (dir.join("events.jsonl"), dir.join("frames.jsonl"), dir.join("replay.mkv"));
    let o = Command::new(env!("CARGO_BIN_EXE_beckon"))
        .args(["replay", "--data", data.to_str().unwrap(), "--session", SESSION, "--model", model.to_str().unwrap()])
        .args(["--events", events.to_str().unwrap(), "--frames", frames.to_str().unwrap(), "--out-video", video.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let dataset = beckon_dataset::DatasetSource::open(&data).unwrap();
    let session = dataset.find(SESSION).unwrap();
    let ckpt = beckon_intent::load(&model).unwrap();
    let streamed = beckon_evaluation::offline_trials::stream_session(
        &ckpt,
        ckpt.header.engagement_rule(None),
        &session,
        beckon_core::time::RELEASE_RATE_HZ,
    );
    // As text: both sides print the same f32s the same way.
    let expected: String = streamed.iter().map(|e| serde_json::to_string(e).unwrap() + "\n").collect();
    assert_eq!(std::fs::read_to_string(&events).unwrap(), expected, "replay's events are the streamed session's");
    assert!(json_lines(&events).iter().any(|e| e["event"] == "engage"), "the demo session engages");
    assert_eq!(json_lines(&frames).len(), session.frames.len(), "one record per recorded frame");

    // The video: every frame at the session's size; a labelled-intent frame shows the band.
    let mut decoded = beckon_sources::Source::open(&video).unwrap();
    let onset = session.frames.iter().position(|f| f.persons.iter().any(|p| p.label == Some(true))).unwrap();
    let mut n = 0;
    while let Some(f) = decoded.next_frame().unwrap() {
        assert_eq!(f.image.dimensions(), (640, 480));
        if n == onset + 5 {
            let blue = f.image.pixels().filter(|p| p[2] > 200 && p[0] < 110 && (110..=170).contains(&p[1])).count();
            assert!(blue > 30, "the label band is drawn ({blue} pixels)");
        }
        n += 1;
    }
    assert_eq!(n, session.frames.len());

    let o = Command::new(env!("CARGO_BIN_EXE_beckon"))
        .args(["replay", "--data", data.to_str().unwrap(), "--session", "20990101_000000", "--events", "-"])
        .args(["--model", model.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1));
    assert!(err.trim().lines().count() == 1 && err.contains("no session `20990101_000000`"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Each track's first frame record in `records` (`run --frames` / `replay --frames`), by track.
fn first_records(records: &[serde_json::Value]) -> std::collections::BTreeMap<u64, serde_json::Value> {
    let mut first = std::collections::BTreeMap::new();
    for r in records {
        for t in r["tracks"].as_array().unwrap() {
            first.entry(t["track"].as_u64().unwrap()).or_insert_with(|| t.clone());
        }
    }
    first
}

/// A checkpoint trained with `--first-probability first-step` gives every track a probability
/// on its first frame in `run` (from pixels) and `replay` (a recorded session) alike, and says
/// so on its card; the same training without it gives none there.
#[test]
fn a_first_step_model_scores_each_tracks_first_frame_in_run_and_replay() {
    let Some(shared) = shared() else { return };
    let data = shared.join("data/mint-rvae/Env1_2");
    for (flags, first_scored) in [(&["--first-probability", "first-step"][..], true), (&[][..], false)] {
        let (dir, model) = setup_with(if first_scored { "first-step" } else { "full-window" }, flags);
        let card = Command::new(env!("CARGO_BIN_EXE_beckon")).args(["models", "card", model.to_str().unwrap()]).output().unwrap();
        let card = String::from_utf8_lossy(&card.stdout);
        assert_eq!(card.contains("from a track's first step"), first_scored, "{card}");
        let frames = dir.join("replay-frames.jsonl");
        let o = Command::new(env!("CARGO_BIN_EXE_beckon"))
            .args(["replay", "--data", data.to_str().unwrap(), "--session", SESSION, "--model", model.to_str().unwrap()])
            .args(["--events", dir.join("e.jsonl").to_str().unwrap(), "--frames", frames.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let replayed = first_records(&json_lines(&frames));
        let mut args = run_args(&shared, &model, "640");
        let frames = dir.join("run-frames.jsonl");
        args.extend(
            ["--max-frames", "30", "--events", dir.join("r.jsonl").to_str().unwrap(), "--frames", frames.to_str().unwrap()]
                .map(str::to_owned),
        );
        let o = Command::new(env!("CARGO_BIN_EXE_beckon")).args(&args).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let ran = first_records(&json_lines(&frames));
        assert!(!replayed.is_empty() && ran.len() >= 2, "{} replayed tracks, {} run", replayed.len(), ran.len());
        for (what, first) in [("replay", &replayed), ("run", &ran)] {
            for (track, state) in first {
                let p = &state["probability"];
                assert_eq!(p.is_number(), first_scored, "{what} track {track}'s first frame: {state} ({flags:?})");
                if first_scored {
                    assert!((0.0..=1.0).contains(&p.as_f64().unwrap()), "{what}: {state}");
                }
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// The probe's rates, worker counts and ROS 2 names: refused as usage errors (exit 2), never
/// a panic or a `null` time.
#[test]
fn impossible_rates_workers_and_ros_names_are_usage_errors() {
    let beckon = |args: &[&str]| Command::new(env!("CARGO_BIN_EXE_beckon")).args(args).output().unwrap();
    for fps in ["1e-20", "1e-308", "0", "inf", "5000"] {
        let o = beckon(&["replay", "--data", "x", "--model", "m.bkn", "--realtime", "--fps", fps]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "--fps {fps}: {err}");
        assert!(err.contains("frame rate in [0.1, 1000]") || err.contains("invalid float"), "--fps {fps}: {err}");
    }
    let o = beckon(&["run", "--source", "x.mp4", "--model", "m.bkn", "--workers", "64"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("at most") && err.contains("80 MB"), "{err}");
    // ROS 2's own name rules, at parse time, in our words (exit 2, as a bad --ros-domain-id).
    let long = "a".repeat(300);
    for (flag, value) in
        [("--ros-namespace", "/a//b"), ("--ros-namespace", "/9abc"), ("--ros-node", long.as_str()), ("--ros-domain-id", "233")]
    {
        let o = beckon(&["run", "--source", "x.mp4", "--model", "m.bkn", "--ros2", flag, value]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{flag} {value}: {err}");
    }
    // A session id is shown on one line and cut, however it was given.
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../dataset/tests/fixtures");
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/default.bkn");
    let weird = format!("x\n{}", "y".repeat(5000));
    let o = beckon(&["replay", "--data", fixtures.to_str().unwrap(), "--session", &weird, "--model", model.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    assert!(err.contains("no session `x\\ny") && err.lines().count() == 1 && err.len() < 400, "{err}");
    // A bad ROS_DOMAIN_ID is as bad as the flag: exit 2, once the source and model are read.
    let Some(shared) = shared() else { return };
    let o = Command::new(env!("CARGO_BIN_EXE_beckon"))
        .args(["run", "--source", shared.join("media/vtest.avi").to_str().unwrap(), "--model", model.to_str().unwrap(), "--ros2"])
        .args(["--models", shared.join("models/reference").to_str().unwrap(), "--max-frames", "1"])
        .env("ROS_DOMAIN_ID", "abc")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("ROS_DOMAIN_ID: `abc` is not a ROS 2 domain id (0-232)"), "{err}");
}

/// The probe's `--realtime` defect: a replay far cheaper than its frame period dropped frames
/// (a lateness of 1 ms was allowed) and its engagement moved between runs. Not behind the
/// source's clock, it drops none and two runs give the same events.
#[test]
fn realtime_drops_nothing_when_the_pipeline_keeps_up() {
    let Some(shared) = shared() else { return };
    let data = shared.join("data/mint-rvae/Env1_2");
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../models/default.bkn");
    let dir = std::env::temp_dir().join(format!("beckon-replay-rt-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let mut runs = Vec::new();
    for run in 0..2 {
        let (events, summary) = (dir.join(format!("events{run}.jsonl")), dir.join(format!("summary{run}.json")));
        // 25 fps: a 40 ms period, where a replayed frame costs well under 1 ms (and a busy CI
        // host rarely holds a process off its core for that long).
        let o = Command::new(env!("CARGO_BIN_EXE_beckon"))
            .args(["replay", "--data", data.to_str().unwrap(), "--session", SESSION, "--model", model.to_str().unwrap()])
            .args(["--realtime", "--fps", "25", "--events", events.to_str().unwrap(), "--summary", summary.to_str().unwrap()])
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let s: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
        assert_eq!(s["frames_dropped"], 0, "run {run}: {s}");
        runs.push(std::fs::read_to_string(&events).unwrap());
    }
    assert_eq!(runs[0], runs[1], "the same events in every run that keeps up");
    assert!(runs[0].contains("\"engage\""));
    let _ = std::fs::remove_dir_all(&dir);
}

/// A checkpoint trained with the rule tuned stores the lag-versus-false-engagement curve of the
/// rules it tried, the chosen rule on it; `replay --operating-point F` streams the stored rule
/// of least lag within F false engagements a minute; a checkpoint without a curve says so.
#[test]
fn a_tuned_checkpoint_stores_its_operating_curve_and_replay_moves_along_it() {
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../dataset/tests/fixtures");
    let (dir, model) = setup_with("operating-point", &["--validation-share", "0.5", "--tune-rule", "--rule-ranking", "operating-point"]);
    let h = beckon_models::checkpoint::load(&model).unwrap().header;
    let chosen = h.operating_point.expect("the chosen rule's point");
    assert_eq!(Some(chosen.rule), h.engagement, "the stored point is the stored rule's");
    assert!(!h.operating_points.is_empty(), "the curve is stored");
    let card = Command::new(env!("CARGO_BIN_EXE_beckon")).args(["models", "card", model.to_str().unwrap()]).output().unwrap();
    let card = String::from_utf8_lossy(&card.stdout);
    assert!(card.contains("  rule ranked by: operating-point") && card.contains("  operating points: "), "{card}");
    let replay = |model: &Path, extra: &[&str]| {
        Command::new(env!("CARGO_BIN_EXE_beckon"))
            .args(["replay", "--data", fixtures.to_str().unwrap(), "--session", "20250507_120000", "--events", "-"])
            .args(["--model", model.to_str().unwrap()])
            .args(extra)
            .output()
            .unwrap()
    };
    let loosest = h.operating_points.iter().map(|p| p.false_engagements_per_min).fold(0.0, f64::max);
    let o = replay(&model, &["--operating-point", &format!("{}", loosest + 1.0)]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let want = h.rule_at(loosest + 1.0).unwrap();
    let said = String::from_utf8_lossy(&o.stderr);
    assert!(said.contains(&format!("{:.2} a minute", want.false_engagements_per_min)), "{said}");
    // Below the curve's fewest, and on a checkpoint with none: one line, exit 1.
    let fewest = h.operating_points[0].false_engagements_per_min;
    if fewest > 0.0 {
        let o = replay(&model, &["--operating-point", &format!("{}", fewest / 2.0)]);
        assert!(o.status.code() == Some(1) && String::from_utf8_lossy(&o.stderr).contains("the fewest is"));
    }
    let (bare_dir, bare) = setup_with("no-operating-point", &[]);
    let o = replay(&bare, &["--operating-point", "1"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.code() == Some(1) && err.trim().lines().count() == 1 && err.contains("stores no operating points"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
    let _ = std::fs::remove_dir_all(&bare_dir);
}
