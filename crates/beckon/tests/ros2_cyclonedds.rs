//! `beckon run --ros2` against a DDS implementation nobody here wrote: Eclipse Cyclone DDS's
//! Python binding (`tests/ros2/subscriber.py`) subscribes to the ROS4HRI topics under ROS 2's
//! DDS names and types and must decode exactly what the JSON lines of the same run say.
//!
//! Both run in a network namespace of the test's own with nothing but loopback (`unshare -n`,
//! then `lo` up with multicast and a multicast route), so DDS discovery never leaves the
//! machine. Needs root (for the namespace), `../shared`, ONNX Runtime and the `cyclonedds`
//! venv that `scripts/setup.sh --tests` makes; skipped without them on a developer machine, all
//! required in CI.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

mod common;
use common::{cyclone_python, in_loopback_netns, json_lines, run_args, setup, shared};

use std::collections::{BTreeMap, BTreeSet};
use std::io::{BufRead, BufReader, Read};
use std::path::Path;
use std::process::{Command, Stdio};

use serde_json::Value;

/// The two tests take turns: each runs `beckon run`, and side by side on two cores each would
/// run at half speed.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// vtest.avi's frame size.
const WIDTH: f32 = 768.0;
const HEIGHT: f32 = 576.0;

/// A header's stamp in Unix nanoseconds.
fn stamp_ns(header: &Value) -> i64 {
    header["stamp"]["sec"].as_i64().unwrap() * 1_000_000_000 + header["stamp"]["nanosec"].as_i64().unwrap()
}

/// A frame record's time in nanoseconds, rounded as the sink rounds it.
fn time_ns(record: &Value) -> i64 {
    (record["time_s"].as_f64().unwrap() * 1e9).round() as i64
}

fn f32_of(v: &Value) -> f32 {
    v.as_f64().unwrap() as f32
}

/// The box of a frame record's track, normalised as hri_msgs wants it.
fn normalised(track: &Value) -> [f32; 4] {
    let b: Vec<f32> = track["box"].as_array().unwrap().iter().map(f32_of).collect();
    [b[0] / WIDTH, b[1] / HEIGHT, b[2] / WIDTH, b[3] / HEIGHT].map(|v| v.clamp(0.0, 1.0))
}

/// The ROS id of a track (`b00007`).
fn id(prefix: char, track: &Value) -> String {
    format!("{prefix}{:05}", track.as_u64().unwrap())
}

fn level_of(phase: &str) -> u64 {
    match phase {
        "unknown" => 0,
        "disengaged" => 1,
        "engaging" => 2,
        "engaged" => 3,
        "disengaging" => 4,
        other => panic!("phase {other}"),
    }
}

#[test]
fn cyclone_dds_decodes_what_the_json_lines_say() {
    let (Some(shared), Some(python)) = (shared(), cyclone_python()) else { return };
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let (dir, model) = setup("ros2");
    let s = |p: &Path| p.to_str().unwrap().to_owned();
    let (frames, events, received) = (dir.join("frames.jsonl"), dir.join("events.jsonl"), dir.join("received.json"));
    let subscriber = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/ros2/subscriber.py");
    // Every frame perceived (no --realtime: a slow host then drops frames and no track reaches
    // ENGAGED, as it did on a host at ~8 fps): 120 vtest frames take 6 s at this machine's best
    // ~20 fps, so the late subscriber, who joins at the first engagement (frame ~21), has ~5 s
    // to go; tau 0 makes every track of 21 frames engage.
    let mut beckon = vec![env!("CARGO_BIN_EXE_beckon").to_owned()];
    beckon.extend(run_args(&shared, &model, "640"));
    beckon.extend(
        [
            "--max-frames",
            "120",
            "--frames",
            &s(&frames),
            "--events",
            &s(&events),
            "--ros2",
            "--ros-domain-id",
            "42",
            "--ros-frame-id",
            "test_optical_frame",
        ]
        .map(str::to_owned),
    );
    let quoted = |args: &[String]| args.iter().map(|a| format!("'{a}'")).collect::<Vec<_>>().join(" ");
    let script = format!(
        "export CYCLONEDDS_URI='<CycloneDDS><Domain><General><Interfaces><NetworkInterface name=\"lo\" multicast=\"true\"/></Interfaces></General></Domain></CycloneDDS>'; \
         '{py}' '{sub}' --domain 42 --out '{out}' --timeout 90 > '{dir}/sub.log' 2>&1 & \
         for i in $(seq 100); do grep -q ready '{dir}/sub.log' 2>/dev/null && break; sleep 0.1; done; \
         {beckon} 2> '{dir}/beckon.log'; wait $!",
        py = s(&python),
        sub = s(&subscriber),
        out = s(&received),
        dir = s(&dir),
        beckon = quoted(&beckon),
    );
    let o = in_loopback_netns(&script);
    let log = |name: &str| std::fs::read_to_string(dir.join(name)).unwrap_or_default();
    assert!(o.status.success(), "{}\nbeckon: {}\nsubscriber: {}", String::from_utf8_lossy(&o.stderr), log("beckon.log"), log("sub.log"));
    assert!(log("beckon.log").contains(" 0 not, 0 frames dropped"), "{}", log("beckon.log"));

    let got: Value = serde_json::from_str(&std::fs::read_to_string(&received).unwrap()).unwrap();
    assert_eq!(got["ended"], true, "the subscriber saw the end (the tracked bodies published empty)");
    let topic = |t: &str| got["received"][t].as_array().cloned().unwrap_or_default();
    let records = json_lines(&frames);
    let by_time: Vec<(i64, &Value)> = records.iter().map(|r| (time_ns(r), r)).collect();

    // Stamps are the source's time plus one epoch: find it from the boxes (each frame's boxes
    // differ), then every stamped message must name a frame of the JSON lines exactly.
    let mut epochs: BTreeMap<i64, usize> = BTreeMap::new();
    let rois: Vec<(String, Value)> = got["received"]
        .as_object()
        .unwrap()
        .iter()
        .filter(|(t, _)| t.ends_with("/roi"))
        .flat_map(|(t, v)| v.as_array().unwrap().iter().map(|m| (t.clone(), m.clone())).collect::<Vec<_>>())
        .collect();
    // Counts relative to what the run perceived: a late reader misses a new body's first
    // volatile messages.
    let boxes: usize = records.iter().map(|r| r["tracks"].as_array().map_or(0, Vec::len)).sum();
    assert!(rois.len() > 10 && 3 * rois.len() >= boxes, "{} roi messages of {boxes} boxes", rois.len());
    for (t, m) in &rois {
        let body = t.trim_start_matches("/humans/bodies/").trim_end_matches("/roi");
        let roi = [f32_of(&m["xmin"]), f32_of(&m["ymin"]), f32_of(&m["xmax"]), f32_of(&m["ymax"])];
        for (time_s, r) in &by_time {
            let hit = r["tracks"].as_array().unwrap().iter().any(|k| id('b', &k["track"]) == body && normalised(k) == roi);
            if hit {
                *epochs.entry(stamp_ns(&m["header"]) - time_s).or_default() += 1;
            }
        }
    }
    let (&epoch, &agree) = epochs.iter().max_by_key(|(_, &n)| n).unwrap();
    let frame_at = |header: &Value| -> &Value {
        assert_eq!(header["frame_id"], "test_optical_frame");
        let t = stamp_ns(header) - epoch;
        by_time.iter().find(|(time, _)| *time == t).unwrap_or_else(|| panic!("no frame at {t} ns")).1
    };
    let track_of = |record: &Value, prefix: char, name: &str| -> Option<Value> {
        record["tracks"].as_array().unwrap().iter().find(|k| id(prefix, &k["track"]) == name).cloned()
    };
    assert_eq!(agree, rois.len(), "every roi is its frame's box");

    // The tracked lists: the frame's tracks, then empty at the end.
    for (t, prefix) in [("/humans/bodies/tracked", 'b'), ("/humans/persons/tracked", 'p')] {
        let lists = topic(t);
        assert!(lists.len() > 10 && 2 * lists.len() >= records.len(), "{t}: {} lists of {} frames", lists.len(), records.len());
        let (last, rest) = lists.split_last().unwrap();
        assert!(last["ids"].as_array().unwrap().is_empty(), "{t} ends empty");
        for m in rest {
            let record = frame_at(&m["header"]);
            let want: BTreeSet<String> = record["tracks"].as_array().unwrap().iter().map(|k| id(prefix, &k["track"])).collect();
            let ids: BTreeSet<String> = m["ids"].as_array().unwrap().iter().map(|i| i.as_str().unwrap().to_owned()).collect();
            assert_eq!(ids, want, "{t} at {}", record["frame"]);
        }
    }

    // Skeletons: 18 points in [0, 1], the neck between the shoulders.
    let mut skeletons = 0;
    for (t, v) in got["received"].as_object().unwrap().iter().filter(|(t, _)| t.ends_with("/skeleton2d")) {
        for m in v.as_array().unwrap() {
            frame_at(&m["header"]);
            let p = m["skeleton"].as_array().unwrap();
            assert_eq!(p.len(), 18, "{t}");
            assert!(p.iter().all(|q| ["x", "y", "c"].iter().all(|k| (0.0..=1.0).contains(&q[*k].as_f64().unwrap()))), "{t}");
            for k in ["x", "y"] {
                let mid = (f32_of(&p[2][k]) + f32_of(&p[5][k])) / 2.0;
                assert!((f32_of(&p[1][k]) - mid).abs() < 1e-6, "{t}: the neck is the shoulders' midpoint");
            }
            assert_eq!(f32_of(&p[1]["c"]), f32_of(&p[2]["c"]).min(f32_of(&p[5]["c"])));
            skeletons += 1;
        }
    }
    assert!(skeletons > 10 && 3 * skeletons >= boxes, "{skeletons} skeletons of {boxes} boxes");

    // Engagement levels are the frame's phases; some person is ENGAGED.
    let mut levels = BTreeSet::new();
    for (t, v) in got["received"].as_object().unwrap().iter().filter(|(t, _)| t.ends_with("/engagement_status")) {
        let person = t.trim_start_matches("/humans/persons/").trim_end_matches("/engagement_status");
        let (last, rest) = v.as_array().unwrap().split_last().unwrap();
        assert_eq!(last["level"], 0, "{t}: UNKNOWN when forgotten or at the end");
        for m in rest {
            let track = track_of(frame_at(&m["header"]), 'p', person).unwrap();
            assert_eq!(m["level"].as_u64().unwrap(), level_of(track["phase"].as_str().unwrap()), "{t}");
            levels.insert(m["level"].as_u64().unwrap());
        }
    }
    assert!(levels.contains(&3), "someone is ENGAGED: {levels:?}");

    // Probabilities: each person's received values are, in order, among its frames' values.
    for (t, v) in got["received"].as_object().unwrap().iter().filter(|(t, _)| t.ends_with("/intent_probability")) {
        let person = t.trim_start_matches("/humans/persons/").trim_end_matches("/intent_probability");
        let all: Vec<f32> =
            records.iter().filter_map(|r| track_of(r, 'p', person)).filter_map(|k| k["probability"].as_f64()).map(|p| p as f32).collect();
        let mut at = 0;
        for m in v.as_array().unwrap() {
            let p = f32_of(&m["data"]);
            at += all[at..].iter().position(|&q| q == p).unwrap_or_else(|| panic!("{t}: {p} is not a later probability of the track")) + 1;
        }
    }

    // Intents: one ENGAGE_WITH per engage event, with the person as recipient.
    let engages: Vec<Value> = json_lines(&events).into_iter().filter(|e| e["event"] == "engage").collect();
    let intents = topic("/intents");
    assert!(!intents.is_empty(), "an ENGAGE_WITH");
    assert_eq!(intents.len(), engages.len(), "one intent per engagement");
    for (i, e) in intents.iter().zip(&engages) {
        let p = id('p', &e["track"]);
        assert_eq!(i["action"], "__intent_engage_with__");
        assert_eq!(serde_json::from_str::<Value>(i["data"].as_str().unwrap()).unwrap(), serde_json::json!({ "recipient": p }));
        assert_eq!(
            (i["source"].as_str().unwrap(), i["modality"].as_str().unwrap(), i["priority"].as_u64()),
            (p.as_str(), "motion", Some(128))
        );
        assert_eq!(f32_of(&i["confidence"]), f32_of(&e["probability"]));
    }

    // A subscriber that joined late got the latched values of the persons tracked then.
    let late = &got["late"];
    let persons = late["persons"].as_array().unwrap();
    assert!(!persons.is_empty(), "persons were tracked when the late subscriber joined");
    for p in persons.iter().map(|p| p.as_str().unwrap()) {
        let body = late["received"][format!("/humans/persons/{p}/body_id")].as_array().unwrap();
        assert_eq!(body.len(), 1, "{p}: the latched body_id");
        assert_eq!(body[0]["data"].as_str().unwrap(), format!("b{}", &p[1..]));
        let anonymous = late["received"][format!("/humans/persons/{p}/anonymous")].as_array().unwrap();
        assert_eq!(anonymous[0]["data"], true);
        assert!(body[0]["received_s"].as_f64().unwrap() >= late["joined_s"].as_f64().unwrap());
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn with_only_a_loopback_that_is_down_it_runs_and_ctrl_c_ends_it_cleanly() {
    let (Some(shared), Some(_)) = (shared(), cyclone_python()) else { return };
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let (dir, model) = setup("ros2-lo");
    let mut args = run_args(&shared, &model, "320");
    args.extend(["--max-frames", "400", "--ros2", "--events", dir.join("events.jsonl").to_str().unwrap()].map(str::to_owned));
    // A namespace of its own whose loopback is down: no interface to send on at all. unshare
    // execs beckon, so the child is beckon itself.
    let mut child = Command::new("unshare").arg("-n").arg(env!("CARGO_BIN_EXE_beckon")).args(&args).stderr(Stdio::piped()).spawn().unwrap();
    let mut stderr = BufReader::new(child.stderr.take().unwrap());
    let mut lines = String::new();
    while !lines.contains("publishing ROS 2 topics") {
        assert!(stderr.read_line(&mut lines).unwrap() > 0, "{lines}");
    }
    // A second of frames (400 take about 10 s at 320), then Ctrl-C.
    std::thread::sleep(std::time::Duration::from_secs(1));
    assert!(Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap().success());
    stderr.read_to_string(&mut lines).unwrap();
    assert_eq!(child.wait().unwrap().code(), Some(130), "{lines}");
    let summary: Value = serde_json::from_str(lines.lines().find(|l| l.starts_with('{')).unwrap()).unwrap();
    assert_eq!(summary["stop_signal"], 2, "{lines}");
    assert!((1..400).contains(&summary["frames_processed"].as_u64().unwrap()), "{lines}");
    // The publishing thread was joined and said what it did.
    assert!(lines.contains("beckon: ROS 2: "), "{lines}");
    std::fs::remove_dir_all(&dir).ok();
}
