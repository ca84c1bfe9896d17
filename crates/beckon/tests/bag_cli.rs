//! ROS 2 bags in and out, against the independent Python `rosbags` package and the MCAP format's
//! authors' reader (`tests/bags/independent.py`, in the venv `scripts/setup.sh --tests` makes): a
//! bag rosbags writes
//! (MCAP, zstd) plays through `run` and `extract` exactly as the same frames do from a folder,
//! with the stamps' times; a bag `run --mcap` writes, both read — the topics, types, QoS, counts
//! and every message, decoded by the schemas the bag itself carries. Needs `../shared` and ONNX
//! Runtime; skipped without them (and the venv) on a developer machine, all required in CI.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

mod common;
use common::{json_lines, run_args, setup, shared};

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

/// The tests take turns: each runs perception, and side by side on two cores each would run at
/// half speed.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn rosbags_python() -> Option<PathBuf> {
    let python = std::env::var_os("BECKON_ROSBAGS_PYTHON")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| Path::new(&h).join(".cache/beckon/venv-rosbags/bin/python")))?;
    let ok = python.is_file() && Command::new(&python).args(["-c", "import rosbags, mcap_ros2"]).output().is_ok_and(|o| o.status.success());
    match (ok, std::env::var_os("CI").is_some()) {
        (true, _) => Some(python),
        (false, true) => panic!("CI needs the bag test's venv (scripts/setup.sh --tests)"),
        (false, false) => None,
    }
}

fn tool(python: &Path, args: &[&str]) -> Output {
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/bags/independent.py");
    let o = Command::new(python).arg(script).args(args).output().unwrap();
    assert!(o.status.success(), "independent.py {args:?}: {}", String::from_utf8_lossy(&o.stderr));
    o
}

fn beckon(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_beckon")).args(args).output().unwrap()
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// `beckon run` at 320 on `source` with the frame records to `frames`, events nowhere.
fn run_on(source: &Path, model: &Path, models: &Path, frames: &Path, extra: &[&str]) -> Output {
    let mut args = vec!["run", "--source", s(source), "--model", s(model), "--models", s(models), "--size", "320"];
    args.extend(["--frames", s(frames), "--events", "/dev/null"]);
    args.extend(extra);
    beckon(&args)
}

/// `beckon extract` of a bag's `/camera/image_raw` at 320 into session `session` of `data`.
fn extract(bag: &Path, data: &Path, session: &str, models: &Path) -> Output {
    beckon(&[
        "extract",
        "--source",
        s(bag),
        "--topic",
        "/camera/image_raw",
        "--out",
        s(data),
        "--session",
        session,
        "--models",
        s(models),
        "--size",
        "320",
    ])
}

/// Each frame record's tracks as (track, rounded box): what perception and tracking made of it.
fn tracks(records: &[Value]) -> Vec<Vec<(u64, [i64; 4])>> {
    records
        .iter()
        .map(|r| {
            r["tracks"]
                .as_array()
                .unwrap()
                .iter()
                .map(|t| {
                    let b: Vec<i64> = t["box"].as_array().unwrap().iter().map(|v| (v.as_f64().unwrap() * 10.0).round() as i64).collect();
                    (t["track"].as_u64().unwrap(), [b[0], b[1], b[2], b[3]])
                })
                .collect()
        })
        .collect()
}

#[test]
fn a_bag_rosbags_writes_plays_as_its_frames_do_on_the_stamps_clock() {
    let (Some(shared), Some(python)) = (shared(), rosbags_python()) else { return };
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let (dir, model) = setup("bag-in");
    // Twelve 480 x 360 frames panning across a still of vtest (people in it), as PNG, JPEG and raw RGB.
    let still = image::open(shared.join("media/vtest_0300.png")).unwrap().to_rgb8();
    let (png, jpg) = (dir.join("png"), dir.join("jpg"));
    for d in [&png, &jpg] {
        std::fs::create_dir_all(d).unwrap();
    }
    let n = 12;
    for i in 0..n {
        let frame = image::imageops::crop_imm(&still, 8 * i, 40, 480, 360).to_image();
        frame.save(png.join(format!("{i:04}.png"))).unwrap();
        frame.save(jpg.join(format!("{i:04}.jpg"))).unwrap();
        std::fs::write(jpg.join(format!("{i:04}.rgb")), frame.as_raw()).unwrap();
    }
    // Stamps 0.1 s apart but one 0.03 s late: times must be the stamps', not frame counts.
    let t0_ns = 1_765_000_000_250_000_000_i64;
    let stamps_ns: Vec<i64> = (0..n as i64).map(|i| i * 100_000_000 + if i == 5 { 30_000_000 } else { 0 }).collect();
    let stamps: Vec<f64> = stamps_ns.iter().map(|&ns| ns as f64 / 1e9).collect();
    let times = stamps_ns.iter().map(|ns| (t0_ns + ns).to_string()).collect::<Vec<_>>().join(",");
    let bag = dir.join("bag");
    tool(&python, &["write", s(&bag), "--frames", s(&jpg), "--size", "480x360", "--times", &times]);

    let models = shared.join("models/reference");
    let run = |source: &Path, extra: &[&str], frames: &Path| run_on(source, &model, &models, frames, extra);
    // Two image topics: the run asks which, naming both, before any output exists.
    let o = run(&bag, &[], &dir.join("none.jsonl"));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success() && err.contains("2 image topics") && err.contains("/camera/image_raw/compressed"), "{err}");
    assert!(!dir.join("none.jsonl").exists());
    let o = run(&bag, &["--topic", "/chatter"], &dir.join("none.jsonl"));
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("--topic /chatter is std_msgs/msg/String"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let o = run(&png, &["--topic", "/camera/image_raw"], &dir.join("none.jsonl"));
    assert!(String::from_utf8_lossy(&o.stderr).contains("is for a ROS 2 bag"), "{}", String::from_utf8_lossy(&o.stderr));

    for (topic, folder) in [("/camera/image_raw", &png), ("/camera/image_raw/compressed", &jpg)] {
        let (from_bag, from_folder) = (dir.join("bag.jsonl"), dir.join("folder.jsonl"));
        let o = run(&bag, &["--topic", topic], &from_bag);
        assert!(o.status.success(), "{topic}: {}", String::from_utf8_lossy(&o.stderr));
        // The folder's JPEGs are the bag's bytes, its PNGs the raw image's pixels (bgr8, padded rows).
        let o = run(folder, &[], &from_folder);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let (a, b) = (json_lines(&from_bag), json_lines(&from_folder));
        assert_eq!(a.len(), n as usize, "{topic}");
        let people: usize = a.iter().map(|r| r["tracks"].as_array().unwrap().len()).sum();
        assert!(people >= n as usize, "{topic}: {people} tracked people in {n} frames");
        assert_eq!(tracks(&a), tracks(&b), "{topic}: the bag's frames are the folder's pixels");
        for (r, want) in a.iter().zip(&stamps) {
            assert!(
                (r["time_s"].as_f64().unwrap() - want).abs() < 1e-6,
                "{topic}: frame {} at {} s, stamped {want}",
                r["frame"],
                r["time_s"]
            );
        }
    }

    // Beckon's bag of a robot's bag keeps the robot's stamps: the two line up in time.
    let out = dir.join("beckon-bag");
    let o = run(&bag, &["--topic", "/camera/image_raw", "--mcap", s(&out)], &dir.join("f.jsonl"));
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let got: Value = serde_json::from_slice(&tool(&python, &["read", s(&out)]).stdout).unwrap();
    let lists = got["messages"]["/humans/bodies/tracked"].as_array().unwrap();
    assert_eq!(lists.len(), n as usize + 1);
    for (m, t) in lists.iter().zip(&stamps_ns) {
        let stamp = &m["msg"]["header"]["stamp"];
        let ns = stamp["sec"].as_i64().unwrap() * 1_000_000_000 + stamp["nanosec"].as_i64().unwrap();
        assert_eq!(ns, t0_ns + t, "the source image's stamp");
    }

    // extract keeps the stamps' times and the measured rate.
    let data = dir.join("data");
    let o = extract(&bag, &data, "robot", &models);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let manifest: Value = serde_json::from_str(&std::fs::read_to_string(data.join("beckon-dataset.json")).unwrap()).unwrap();
    let fps = manifest["sessions"][0]["fps"].as_f64();
    assert!(fps.is_some_and(|f| (f - 10.0).abs() < 1e-6), "the median interval's rate: {manifest}");
    let lines = json_lines(&data.join("sessions/robot.jsonl"));
    let frame_times: Vec<f64> = lines.iter().filter_map(|l| l["time_s"].as_f64()).collect();
    assert_eq!(frame_times.len(), n as usize, "every frame keeps its time");
    assert!((frame_times[5] - 0.53).abs() < 1e-6, "{frame_times:?}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_bag_run_writes_rosbags_reads_whole_and_it_plays_back() {
    let (Some(shared), Some(python)) = (shared(), rosbags_python()) else { return };
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let (dir, model) = setup("bag-out");
    let (bag, frames, events) = (dir.join("run-bag"), dir.join("frames.jsonl"), dir.join("events.jsonl"));
    let mut args = run_args(&shared, &model, "640");
    args.extend(
        ["--max-frames", "40", "--mcap", s(&bag), "--mcap-frames", "--frames", s(&frames), "--events", s(&events)].map(str::to_owned),
    );
    let o = Command::new(env!("CARGO_BIN_EXE_beckon")).args(&args).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut names: Vec<String> = std::fs::read_dir(&bag).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    names.sort();
    assert_eq!(names, ["metadata.yaml", "run-bag_0.mcap"], "a complete bag, no temporary left");
    // A bag is never written over another.
    let o = Command::new(env!("CARGO_BIN_EXE_beckon")).args(&args).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("not empty"), "{}", String::from_utf8_lossy(&o.stderr));

    let got: Value = serde_json::from_slice(&tool(&python, &["read", s(&bag)]).stdout).unwrap();
    let records = json_lines(&frames);
    let engagements = json_lines(&events).iter().filter(|e| e["event"] == "engage").count();
    assert_eq!(records.len(), 40);
    assert!(engagements >= 1, "tau 0 engages whoever stays 21 frames");
    let connection = |t: &str| got["connections"][t].clone();
    let messages = |t: &str| got["messages"][t].as_array().cloned().unwrap_or_default();
    for (topic, ty) in [
        ("/humans/bodies/tracked", "hri_msgs/msg/IdsList"),
        ("/humans/persons/tracked", "hri_msgs/msg/IdsList"),
        ("/humans/faces/tracked", "hri_msgs/msg/IdsList"),
        ("/intents", "hri_actions_msgs/msg/Intent"),
        ("/beckon/annotated/compressed", "sensor_msgs/msg/CompressedImage"),
    ] {
        assert_eq!(connection(topic)["type"], ty, "{topic}");
    }
    // Nothing dropped: a list a frame and an empty one at the end; an image a frame; an intent an engagement.
    assert_eq!(connection("/humans/bodies/tracked")["count"], 41);
    assert_eq!(connection("/beckon/annotated/compressed")["count"], 40);
    assert_eq!(connection("/intents")["count"].as_u64().unwrap() as usize, engagements);
    let total: u64 = got["connections"].as_object().unwrap().values().map(|c| c["count"].as_u64().unwrap()).sum();
    let read: usize = got["messages"].as_object().unwrap().values().map(|m| m.as_array().unwrap().len()).sum();
    assert_eq!(read as u64, total, "every message decodes with the bag's own schemas");
    // The format's own reader (Foxglove's) decodes the same messages by the same schemas.
    let authors: Value = serde_json::from_slice(&tool(&python, &["mcap", s(&bag.join("run-bag_0.mcap"))]).stdout).unwrap();
    assert_eq!(authors["profile"], "ros2");
    let mut by_type: std::collections::BTreeMap<String, u64> = Default::default();
    for c in got["connections"].as_object().unwrap().values() {
        *by_type.entry(c["type"].as_str().unwrap().to_owned()).or_default() += c["count"].as_u64().unwrap();
    }
    let theirs: std::collections::BTreeMap<String, u64> =
        authors["counts"].as_object().unwrap().iter().map(|(k, v)| (k.clone(), v.as_u64().unwrap())).collect();
    assert_eq!(theirs, by_type);

    // The tracked lists are the frames' tracks; the log times are the stamps; images are JPEGs.
    let lists = messages("/humans/bodies/tracked");
    let stamp = |m: &Value| {
        m["msg"]["header"]["stamp"]["sec"].as_i64().unwrap() * 1_000_000_000 + m["msg"]["header"]["stamp"]["nanosec"].as_i64().unwrap()
    };
    let epoch = stamp(&lists[0]) - (records[0]["time_s"].as_f64().unwrap() * 1e9).round() as i64;
    for (m, r) in lists.iter().zip(&records) {
        let ids: BTreeSet<String> = m["msg"]["ids"].as_array().unwrap().iter().map(|v| v.as_str().unwrap().to_owned()).collect();
        let want: BTreeSet<String> =
            r["tracks"].as_array().unwrap().iter().map(|t| format!("b{:05}", t["track"].as_u64().unwrap())).collect();
        assert_eq!(ids, want, "frame {}", r["frame"]);
        assert_eq!(m["log_time"].as_i64().unwrap(), stamp(m));
        assert!((stamp(m) - epoch - (r["time_s"].as_f64().unwrap() * 1e9).round() as i64).abs() <= 1, "frame {}", r["frame"]);
        assert_eq!(m["msg"]["header"]["frame_id"], "camera_color_optical_frame");
    }
    assert!(lists.last().unwrap()["msg"]["ids"].as_array().unwrap().is_empty(), "nobody tracked at the end");
    for m in messages("/beckon/annotated/compressed") {
        assert_eq!((m["msg"]["format"].as_str(), m["msg"]["head"].as_str()), (Some("jpeg"), Some("ffd8")));
        assert!(m["msg"]["length"].as_u64().unwrap() > 10_000);
    }
    let skeletons: Vec<Value> = got["messages"]
        .as_object()
        .unwrap()
        .iter()
        .filter(|(t, _)| t.ends_with("/skeleton2d"))
        .flat_map(|(_, v)| v.as_array().unwrap().clone())
        .collect();
    assert!(!skeletons.is_empty() && skeletons.iter().all(|m| m["msg"]["skeleton"].as_array().unwrap().len() == 18));
    let intent = &messages("/intents")[0]["msg"];
    assert_eq!(intent["action"], "__intent_engage_with__");
    // Latched topics are recorded as latched, so `ros2 bag play` offers them so again.
    let latched = got["connections"].as_object().unwrap().iter().find(|(t, _)| t.ends_with("/body_id")).unwrap().1.clone();
    assert_eq!(latched["durability"], serde_json::json!(["transient_local"]));
    assert_eq!(connection("/humans/bodies/tracked")["durability"], serde_json::json!(["volatile"]));

    // The bag plays back through run: its annotated frames on the stamps' clock.
    let replayed = dir.join("replayed.jsonl");
    let models = shared.join("models/reference");
    let o = run_on(&bag, &model, &models, &replayed, &["--max-frames", "5"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let again = json_lines(&replayed);
    assert_eq!(again.len(), 5);
    for (a, r) in again.iter().zip(&records) {
        assert!((a["time_s"].as_f64().unwrap() - r["time_s"].as_f64().unwrap()).abs() < 1e-6);
    }
    // A recording cut off (the robot switched off) plays up to its last complete chunk and is
    // reported as cut off (exit 3, as a truncated video); a file that is no MCAP is refused as
    // such.
    let mcap = std::fs::read(bag.join("run-bag_0.mcap")).unwrap();
    let cut = dir.join("cut.mcap");
    std::fs::write(&cut, &mcap[..mcap.len() * 3 / 5]).unwrap();
    let o = run_on(&cut, &model, &models, &replayed, &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(err.contains("cut off"), "{err}");
    let kept = json_lines(&replayed).len();
    assert!((1..40).contains(&kept), "{kept} of 40 frames from 60 % of the file");
    // In its rosbag2 folder, metadata.yaml's count says how many frames are missing.
    let folder = dir.join("cut-bag");
    std::fs::create_dir_all(&folder).unwrap();
    std::fs::copy(bag.join("metadata.yaml"), folder.join("metadata.yaml")).unwrap();
    std::fs::write(folder.join("run-bag_0.mcap"), &mcap[..mcap.len() / 2]).unwrap();
    let o = run_on(&folder, &model, &models, &replayed, &[]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(err.contains("of the 40 frames"), "{err}");
    // Its first 100 kB hold no frame at all: still cut off, not an empty bag that played.
    std::fs::write(folder.join("run-bag_0.mcap"), &mcap[..(100 * 1024).min(mcap.len() / 4)]).unwrap();
    let o = run_on(&folder, &model, &models, &replayed, &[]);
    assert_ne!(o.status.code(), Some(0), "{}", String::from_utf8_lossy(&o.stderr));
    // Ctrl-C ends a run with a complete bag: every frame processed is in it. (795 frames at 320
    // take ~20 s here: after 3 s it is mid-run.)
    let stopped = dir.join("stopped");
    let mut args = run_args(&shared, &model, "320");
    args.extend(["--mcap", s(&stopped), "--events", "/dev/null"].map(str::to_owned));
    let child = Command::new(env!("CARGO_BIN_EXE_beckon")).args(&args).stderr(std::process::Stdio::piped()).spawn().unwrap();
    std::thread::sleep(std::time::Duration::from_secs(3));
    assert!(Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap().success());
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(130), "{err}");
    let summary: Value = serde_json::from_str(err.lines().find(|l| l.starts_with('{')).unwrap()).unwrap();
    let processed = summary["frames_processed"].as_u64().unwrap();
    assert!(summary["stop_signal"] == 2 && (1..795).contains(&processed), "{err}");
    let got: Value = serde_json::from_slice(&tool(&python, &["read", s(&stopped)]).stdout).unwrap();
    assert_eq!(got["connections"]["/humans/bodies/tracked"]["count"].as_u64().unwrap(), processed + 1);
    // A second Ctrl-C ends it at once, and nothing half-written stays under any name: no bag
    // temporary with people's images, no video temporary, no recording's session temporary.
    let (s2, rec) = (dir.join("s2"), dir.join("rec"));
    let mut args = run_args(&shared, &model, "320");
    args.extend(["--mcap", s(&s2), "--mcap-frames", "--record", s(&rec), "--record-video", "--events", "/dev/null"].map(str::to_owned));
    let child = Command::new(env!("CARGO_BIN_EXE_beckon")).args(&args).stderr(std::process::Stdio::piped()).spawn().unwrap();
    std::thread::sleep(std::time::Duration::from_secs(3));
    for _ in 0..2 {
        assert!(Command::new("kill").args(["-INT", &child.id().to_string()]).status().unwrap().success());
        std::thread::sleep(std::time::Duration::from_millis(30));
    }
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130), "{}", String::from_utf8_lossy(&o.stderr));
    let mut left = Vec::new();
    let mut todo = vec![dir.clone()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let (p, name) = (e.path(), e.file_name().to_string_lossy().into_owned());
            if p.is_dir() {
                todo.push(p);
            } else if name.ends_with(".partial") || name.ends_with(".tmp") {
                left.push(p);
            }
        }
    }
    assert!(left.is_empty(), "half-written files left: {left:?}");
    assert!(
        !s2.exists() || std::fs::read_dir(&s2).unwrap().next().is_none() || s2.join("metadata.yaml").is_file(),
        "s2 holds an unfinished bag"
    );
    std::fs::write(&cut, b"not a bag").unwrap();
    let o = run_on(&cut, &model, &models, &replayed, &[]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("not an MCAP file"), "{}", String::from_utf8_lossy(&o.stderr));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_bag_of_one_pixel_wide_yuv_images_plays_whole() {
    // A 1-pixel-wide yuv422 row is half a YUV pair: it panicked (exit 101), and the unwinding
    // deleted what the run had written. Every frame is now read, and `run` and `extract` end well.
    let (Some(shared), Some(python)) = (shared(), rosbags_python()) else { return };
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let (dir, model) = setup("bag-odd");
    let models = shared.join("models/reference");
    for encoding in ["yuv422", "yuv422_yuy2"] {
        let bag = dir.join(format!("bag-{encoding}"));
        tool(&python, &["write-odd", s(&bag), "--encoding", encoding, "--size", "1x4", "--count", "3"]);
        let frames = dir.join(format!("frames-{encoding}.jsonl"));
        let o = run_on(&bag, &model, &models, &frames, &["--topic", "/camera/image_raw"]);
        assert!(o.status.success(), "{encoding}: {}", String::from_utf8_lossy(&o.stderr));
        let records = json_lines(&frames);
        assert_eq!(records.len(), 3, "{encoding}: every frame has its record");
        let data = dir.join(format!("data-{encoding}"));
        let o = extract(&bag, &data, "odd", &models);
        assert!(o.status.success(), "{encoding}: {}", String::from_utf8_lossy(&o.stderr));
        assert_eq!(json_lines(&data.join("sessions/odd.jsonl")).iter().filter(|l| l["time_s"].is_number()).count(), 3, "{encoding}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
