//! `beckon run --source ros2:TOPIC` against a camera driver nobody here wrote: Eclipse Cyclone
//! DDS's Python binding (`tests/ros2/camera.py`) publishes vtest.avi's frames as
//! `sensor_msgs/Image` (bgr8) or `CompressedImage` (JPEG) at 30 fps, best effort, under ROS 2's
//! DDS names; Beckon subscribes as a camera does (the newest image, the rest skipped and
//! counted), and its tracks must equal those of a run on the same frames from a folder. Its
//! ROS4HRI output is heard by the Cyclone listener of `ros2_cyclonedds.rs`, stamped with the
//! images' stamps and frame id — from which the latency of each engagement_status is measured.
//!
//! In a network namespace with only loopback, as the other ROS 2 test; needs root, `../shared`,
//! ONNX Runtime and the `cyclonedds` venv (skipped without them on a developer machine, required
//! in CI).
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

mod common;
use common::{cyclone_python, in_loopback_netns, json_lines, setup, shared};

use std::path::{Path, PathBuf};

use serde_json::Value;

/// One test at a time: each runs perception, and side by side on two cores both would be slow.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Frames published per test run.
const FRAMES: usize = 150;
/// The publisher's rate.
const FPS: f64 = 30.0;

fn s(p: &Path) -> String {
    p.to_str().unwrap().to_owned()
}

/// vtest.avi's first `FRAMES` frames at a webcam's 640 x 480 in `dir`: NNNN.png and NNNN.bgr
/// (raw) or NNNN.jpg.
fn write_frames(shared: &Path, dir: &Path, jpeg: bool) {
    std::fs::create_dir_all(dir).unwrap();
    let mut source = beckon_sources::Source::open(&shared.join("media/vtest.avi")).unwrap();
    for k in 0..FRAMES {
        let mut f = source.next_frame().unwrap().unwrap();
        f.image = image::imageops::resize(&f.image, 640, 480, image::imageops::FilterType::Triangle);
        if jpeg {
            // Buffered: the encoder writes a few bytes at a time (unbuffered, ~0.1 s a frame).
            let mut out = std::io::BufWriter::new(std::fs::File::create(dir.join(format!("{k:04}.jpg"))).unwrap());
            image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90).encode_image(&f.image).unwrap();
        } else {
            f.image.save(dir.join(format!("{k:04}.png"))).unwrap();
            let bgr: Vec<u8> = f.image.pixels().flat_map(|p| [p.0[2], p.0[1], p.0[0]]).collect();
            std::fs::write(dir.join(format!("{k:04}.bgr")), bgr).unwrap();
            std::fs::write(dir.join("size.txt"), format!("{} {}", f.image.width(), f.image.height())).unwrap();
        }
    }
}

/// `beckon run` on a source, quoted for the shell, with the test's perception settings.
fn beckon_run(shared: &Path, model: &Path, source: &str, extra: &[&str]) -> String {
    let mut args = vec![env!("CARGO_BIN_EXE_beckon").to_owned()];
    args.extend(
        [
            "run",
            "--source",
            source,
            "--model",
            &s(model),
            "--models",
            &s(&shared.join("models/reference")),
            "--size",
            "640",
            "--tau",
            "0.0",
        ]
        .map(str::to_owned),
    );
    args.extend(extra.iter().map(|a| (*a).to_owned()));
    args.iter().map(|a| format!("'{a}'")).collect::<Vec<_>>().join(" ")
}

/// The Cyclone DDS configuration: loopback only.
const CYCLONE_URI: &str = "export CYCLONEDDS_URI='<CycloneDDS><Domain><General><Interfaces><NetworkInterface name=\"lo\" multicast=\"true\"/></Interfaces></General></Domain></CycloneDDS>'; ";

/// A frame record's tracks as (track, box) pairs, boxes to 0.01 px.
fn tracks(record: &Value) -> Vec<(u64, Vec<i64>)> {
    record["tracks"]
        .as_array()
        .unwrap()
        .iter()
        .map(|t| {
            (
                t["track"].as_u64().unwrap(),
                t["box"].as_array().unwrap().iter().map(|v| (v.as_f64().unwrap() * 100.0).round() as i64).collect(),
            )
        })
        .collect()
}

/// Publishes the frames on a topic (raw or JPEG), Beckon reads it live with --ros2 and a Cyclone
/// listener hears the output; then the frames Beckon took are run again from a folder.
fn live_topic_equals_the_frames_on_disk(jpeg: bool) {
    let (Some(shared), Some(python)) = (shared(), cyclone_python()) else { return };
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let (dir, model) = setup(if jpeg { "ros2-camera-jpeg" } else { "ros2-camera-raw" });
    let frames_dir = dir.join("frames");
    write_frames(&shared, &frames_dir, jpeg);
    let (topic, kind) = if jpeg { ("/camera/image_raw/compressed", "compressed") } else { ("/camera/image_raw", "raw") };
    let (records_path, events, summary_path, received, stamps) =
        (dir.join("frames.jsonl"), dir.join("events.jsonl"), dir.join("summary.json"), dir.join("received.json"), dir.join("t0.txt"));
    let tests = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/ros2");
    let beckon = beckon_run(
        &shared,
        &model,
        &format!("ros2:{topic}"),
        &[
            "--frames",
            &s(&records_path),
            "--events",
            &s(&events),
            "--summary",
            &s(&summary_path),
            "--ros2",
            "--ros-domain-id",
            "43",
            "--topic-timeout",
            "3",
        ],
    );
    // Beckon first, the camera 2 s later: it must wait for the publisher, saying so.
    let script = format!(
        "{CYCLONE_URI}'{py}' '{sub}' --domain 43 --out '{out}' --timeout 90 > '{d}/sub.log' 2>&1 & sub=$!; \
         for i in $(seq 100); do grep -q ready '{d}/sub.log' 2>/dev/null && break; sleep 0.1; done; \
         {beckon} 2> '{d}/beckon.log' & b=$!; sleep 2; \
         '{py}' '{cam}' --domain 43 --frames '{frames}' --topic {topic} --kind {kind} --fps {FPS} --stamps '{stamps}' > '{d}/camera.log' 2>&1; \
         wait $b; wait $sub",
        py = s(&python),
        sub = s(&tests.join("subscriber.py")),
        cam = s(&tests.join("camera.py")),
        out = s(&received),
        d = s(&dir),
        frames = s(&frames_dir),
        stamps = s(&stamps),
    );
    let o = in_loopback_netns(&script);
    let log = |name: &str| std::fs::read_to_string(dir.join(name)).unwrap_or_default();
    let blog = log("beckon.log");
    assert!(
        o.status.success(),
        "{}\nbeckon: {blog}\ncamera: {}\nsubscriber: {}",
        String::from_utf8_lossy(&o.stderr),
        log("camera.log"),
        log("sub.log")
    );
    assert!(blog.contains(&format!("ros2:{topic}: no publisher yet on domain 43; waiting")), "{blog}");
    assert!(blog.contains("no image for 3.0 s: the source ends"), "{blog}");

    // Every image published was taken or counted as skipped (best effort on loopback may lose a
    // fragmented one under load: at most 1 in 15).
    let summary: Value = serde_json::from_str(&log("summary.json")).unwrap();
    let (read, skipped) = (summary["frames_read"].as_u64().unwrap() as usize, summary["frames_dropped"].as_u64().unwrap() as usize);
    assert!(read + skipped <= FRAMES && read + skipped + FRAMES / 15 >= FRAMES, "{read} read + {skipped} skipped of {FRAMES}: {summary}");
    assert!(read >= 10, "{summary}");

    // Which published frame each record is, from its stamp: T0 + k / FPS.
    let t0_ns = std::fs::read_to_string(&stamps).unwrap().trim().parse::<i64>().unwrap() * 1_000_000_000;
    let start_ns = summary["source_start_unix_ns"].as_i64().unwrap();
    let period_ns = (1e9 / FPS).round() as i64;
    let records = json_lines(&records_path);
    assert_eq!(records.len(), read, "every frame taken was processed");
    let taken: Vec<usize> = records
        .iter()
        .map(|r| {
            let stamp = start_ns + (r["time_s"].as_f64().unwrap() * 1e9).round() as i64;
            let k = (stamp - t0_ns) as f64 / period_ns as f64;
            assert!((k - k.round()).abs() < 1e-3, "stamp {stamp} is not a published frame's");
            k.round() as usize
        })
        .collect();
    assert!(taken.windows(2).all(|w| w[0] < w[1]), "frames in order: {taken:?}");

    // The same frames from a folder: the same tracks, frame for frame.
    let again = dir.join("again");
    std::fs::create_dir_all(&again).unwrap();
    let ext = if jpeg { "jpg" } else { "png" };
    for &k in &taken {
        std::fs::copy(frames_dir.join(format!("{k:04}.{ext}")), again.join(format!("{k:04}.{ext}"))).unwrap();
    }
    let folder_records = dir.join("again.jsonl");
    let o = std::process::Command::new("bash")
        .arg("-c")
        .arg(format!("{} 2> '{}/again.log'", beckon_run(&shared, &model, &s(&again), &["--frames", &s(&folder_records)]), s(&dir)))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", log("again.log"));
    let from_disk = json_lines(&folder_records);
    assert_eq!(from_disk.len(), records.len());
    let mut people = 0;
    for (live, disk) in records.iter().zip(&from_disk) {
        assert_eq!(
            tracks(live),
            tracks(disk),
            "frame {} (published {})",
            live["frame"],
            taken[records.iter().position(|r| r == live).unwrap()]
        );
        people += tracks(live).len();
    }
    // How many boxes depends on how many frames this machine could take (a track is confirmed
    // over consecutive frames, and the fewer taken the farther people move between them: 8 in 19
    // frames on an idle 2-core VM, more on faster ones); the comparison above needs some.
    assert!(people > 0, "people were tracked: {people} boxes in {} frames", records.len());
    eprintln!("{kind}: {read} frames taken, {skipped} skipped of {FRAMES}; {people} boxes");

    // The output: stamped with the images' own stamps and their camera's frame id. Latency:
    // from an image's stamp to the listener's receipt of that frame's /humans/persons/tracked,
    // which goes out with its engagement_status messages (a listener subscribes to a person's
    // topics only once it has seen the person, so those miss a track's first frames).
    let got: Value = serde_json::from_str(&std::fs::read_to_string(&received).unwrap()).unwrap();
    let published: std::collections::BTreeSet<i64> = taken.iter().map(|&k| t0_ns + k as i64 * period_ns).collect();
    let stamp_of =
        |m: &Value| m["header"]["stamp"]["sec"].as_i64().unwrap() * 1_000_000_000 + m["header"]["stamp"]["nanosec"].as_i64().unwrap();
    let mut statuses = 0;
    for (t, v) in got["received"].as_object().unwrap() {
        let messages = v.as_array().unwrap();
        for (i, m) in messages.iter().enumerate() {
            if m.get("header").is_none() {
                continue;
            }
            // The end's messages (the last UNKNOWN, the empty lists) are stamped after the last frame.
            let end = i + 1 == messages.len() && (t.ends_with("/tracked") || t.ends_with("/engagement_status"));
            if !end {
                assert!(published.contains(&stamp_of(m)), "{t}: stamp {} is a taken image's", stamp_of(m));
            }
            assert_eq!(m["header"]["frame_id"], "camera_test_optical_frame", "{t}: the camera's frame id");
            statuses += usize::from(t.ends_with("/engagement_status") && !end);
        }
    }
    assert!(statuses >= 1, "engagement_status heard");
    let lists = got["received"]["/humans/persons/tracked"].as_array().unwrap();
    let mut latencies_ms: Vec<f64> =
        lists[..lists.len() - 1].iter().map(|m| (m["received_s"].as_f64().unwrap() * 1e9 - stamp_of(m) as f64) / 1e6).collect();
    assert!(latencies_ms.len() * 2 >= records.len(), "{} lists for {} frames", latencies_ms.len(), records.len());
    latencies_ms.sort_by(f64::total_cmp);
    let q = |p: f64| latencies_ms[((latencies_ms.len() - 1) as f64 * p).round() as usize];
    // Measured, not asserted (speed is for benchmarks): said in the test's output.
    eprintln!(
        "latency, image stamp -> its frame's output heard ({kind}, 640 x 480 at {FPS} fps, --size 640): p50 {:.0} ms, p99 {:.0} ms over {} frames",
        q(0.5),
        q(0.99),
        latencies_ms.len()
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_live_raw_image_topic_gives_the_tracks_of_the_same_frames_on_disk() {
    live_topic_equals_the_frames_on_disk(false);
}

#[test]
fn a_live_jpeg_topic_gives_the_tracks_of_the_same_frames_on_disk() {
    live_topic_equals_the_frames_on_disk(true);
}

/// Runs `script` (Beckon's command line is `{beckon}` in it) with a camera publishing from the
/// raw frames; returns Beckon's log and summary.
fn faulty(
    name: &str,
    jpeg: bool,
    extra: &[&str],
    script: impl Fn(&str, &str) -> String,
) -> Option<(String, Option<Value>, std::process::Output, PathBuf)> {
    let (Some(shared), Some(python)) = (shared(), cyclone_python()) else { return None };
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let (dir, model) = setup(name);
    let frames_dir = dir.join("frames");
    write_frames(&shared, &frames_dir, jpeg);
    if jpeg {
        // A 4K camera's JPEG: vtest's first frame scaled to 3840 x 2160.
        let first =
            image::open(frames_dir.join("0000.jpg")).unwrap().resize_exact(3840, 2160, image::imageops::FilterType::Triangle).to_rgb8();
        std::fs::create_dir_all(dir.join("big")).unwrap();
        let mut out = std::io::BufWriter::new(std::fs::File::create(dir.join("big/0000.jpg")).unwrap());
        image::codecs::jpeg::JpegEncoder::new_with_quality(&mut out, 90).encode_image(&first).unwrap();
    }
    let mut args = vec!["--events", "EVENTS", "--ros-domain-id", "44"];
    args.extend_from_slice(extra);
    let events = s(&dir.join("events.jsonl"));
    let args: Vec<&str> = args.iter().map(|a| if *a == "EVENTS" { events.as_str() } else { a }).collect();
    let beckon = beckon_run(&shared, &model, "ros2:/camera/image_raw", &args);
    let camera = format!(
        "'{}' '{}' --domain 44 --frames '{}' --topic /camera/image_raw --kind {}",
        s(&python),
        s(&Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/ros2/camera.py")),
        s(&frames_dir),
        if jpeg { "compressed" } else { "raw" }
    );
    let o = in_loopback_netns(&format!("{CYCLONE_URI}cd '{}'; {}", s(&dir), script(&beckon, &camera)));
    let log = std::fs::read_to_string(dir.join("beckon.log")).unwrap_or_default();
    let summary = log.lines().find(|l| l.starts_with('{')).map(|l| serde_json::from_str(l).unwrap());
    Some((log, summary, o, dir))
}

#[test]
fn a_publisher_of_another_type_is_named_in_one_line() {
    let Some((log, _, o, dir)) = faulty("ros2-camera-type", false, &[], |beckon, camera| {
        format!("{camera} --type string --fps 10 --count 100 > camera.log 2>&1 & sleep 1; rc=0; {beckon} 2> beckon.log || rc=$?; echo \"exit $rc\" >> beckon.log; kill %1 || true")
    }) else {
        return;
    };
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(log.contains("exit 1"), "{log}");
    let error = log.lines().find(|l| l.starts_with("beckon: error")).unwrap_or_else(|| panic!("{log}"));
    assert!(error.contains("ros2:/camera/image_raw") && error.contains("std_msgs/msg/String"), "{error}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn two_publishers_and_a_killed_one_are_read_counted_and_the_silence_ends_the_run() {
    // Two cameras on one topic at 15 fps each, one killed after 1 s; the run ends 2 s after the
    // last image, its outputs complete.
    let Some((log, summary, o, dir)) = faulty("ros2-camera-two", false, &["--topic-timeout", "2"], |beckon, camera| {
        format!(
            "{beckon} 2> beckon.log & b=$!; sleep 1; \
             {camera} --fps 15 --count 45 > a.log 2>&1 & a=$!; {camera} --fps 15 --count 45 > b.log 2>&1 & c=$!; \
             sleep 2; kill -9 $a; wait $c; rc=0; wait $b || rc=$?; echo \"exit $rc\" >> beckon.log"
        )
    }) else {
        return;
    };
    assert!(o.status.success(), "{}\n{log}", String::from_utf8_lossy(&o.stderr));
    assert!(log.contains("exit 0"), "{log}");
    let summary = summary.unwrap_or_else(|| panic!("{log}"));
    // Both publishers' frames came (more than one camera's 45), each taken or counted skipped.
    let (read, skipped) = (summary["frames_read"].as_u64().unwrap(), summary["frames_dropped"].as_u64().unwrap());
    assert!(read + skipped > 45 && read + skipped <= 90, "{summary}");
    assert!(log.contains("no image for 2.0 s: the source ends"), "{log}");
    assert!(!json_lines(&dir.join("events.jsonl")).is_empty() || summary["engagements"] == 0, "{log}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_4k_camera_is_read_and_a_size_change_ends_the_run_in_one_line() {
    // Three 4K JPEGs (a 4K camera's compressed topic; 25 MB each once decoded), then 640 x 480
    // on the same topic. (Raw 4K over UDP needs a larger net.core.rmem_max than
    // Linux's default: docs/ros2.md.)
    let Some((log, summary, o, dir)) = faulty("ros2-camera-4k", true, &["--topic-timeout", "5"], |beckon, camera| {
        format!(
            "{beckon} 2> beckon.log & b=$!; sleep 1; \
             {big} --fps 2 --count 3 > big.log 2>&1; {camera} --fps 15 --count 20 > camera.log 2>&1; \
             rc=0; wait $b || rc=$?; echo \"exit $rc\" >> beckon.log",
            big = camera.replace("/frames'", "/big'"),
        )
    }) else {
        return;
    };
    assert!(o.status.success(), "{}\n{log}", String::from_utf8_lossy(&o.stderr));
    assert!(log.contains("exit 1"), "{log}");
    let summary = summary.unwrap_or_else(|| panic!("{log}"));
    assert!(summary["frames_processed"].as_u64().unwrap() >= 1, "a 4K frame went through: {summary}");
    assert!(summary["people_seen"].as_u64().unwrap() >= 1, "people in the 4K frame: {summary}");
    let error = log.lines().find(|l| l.starts_with("beckon: error")).unwrap_or_else(|| panic!("{log}"));
    assert!(error.contains("ros2:/camera/image_raw") && error.contains("the image size changed from 3840 x 2160 to 640 x 480"), "{error}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn ctrl_c_while_waiting_for_a_publisher_ends_the_run_cleanly() {
    let Some((log, summary, o, dir)) = faulty("ros2-camera-wait", false, &["--summary", "summary.json"], |beckon, _| {
        format!("{beckon} 2> beckon.log & b=$!; sleep 2; kill -INT $b; rc=0; wait $b || rc=$?; echo \"exit $rc\" >> beckon.log")
    }) else {
        return;
    };
    assert!(o.status.success(), "{}\n{log}", String::from_utf8_lossy(&o.stderr));
    assert!(log.contains("no publisher yet") && log.contains("exit 130"), "{log}");
    let summary = summary.unwrap_or_else(|| panic!("{log}"));
    assert_eq!((summary["stop_signal"].as_u64(), summary["frames_read"].as_u64()), (Some(2), Some(0)), "{summary}");
    // The outputs are complete: the summary file written, the events file there (empty).
    let written: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(written, summary);
    assert!(json_lines(&dir.join("events.jsonl")).is_empty());
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn ros2_topics_lists_the_image_topics_with_their_publishers_qos() {
    let (Some(shared), Some(python)) = (shared(), cyclone_python()) else { return };
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    let dir = std::env::temp_dir().join(format!("beckon-ros2-topics-{}", std::process::id()));
    write_frames(&shared, &dir.join("frames"), true);
    let camera = |topic: &str, extra: &str| {
        format!(
            "'{}' '{}' --domain 46 --frames '{}' --kind compressed --fps 5 --count 100 --topic {topic} {extra} > /dev/null 2>&1 &",
            s(&python),
            s(&Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/ros2/camera.py")),
            s(&dir.join("frames"))
        )
    };
    let script = format!(
        "{CYCLONE_URI}{} {} {} sleep 1; '{}' ros2 topics --ros-domain-id 46 --wait 2 --json > '{}/topics.json'; kill $(jobs -p) || true",
        camera("/front/image_raw/compressed", ""),
        camera("/back/image_raw/compressed", "--reliable"),
        camera("/chatter", "--type string"),
        env!("CARGO_BIN_EXE_beckon"),
        s(&dir)
    );
    let o = in_loopback_netns(&script);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let topics: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("topics.json")).unwrap()).unwrap();
    let compressed = "sensor_msgs/msg/CompressedImage";
    assert_eq!(
        topics,
        serde_json::json!([
            {"topic": "/back/image_raw/compressed", "type": compressed, "publishers": [{"reliable": true, "transient_local": false}]},
            {"topic": "/front/image_raw/compressed", "type": compressed, "publishers": [{"reliable": false, "transient_local": false}]},
        ]),
        "the image topics, not /chatter"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn forged_data_frags_neither_take_memory_nor_pass_for_a_camera_that_stopped() {
    // A camera publishes for 5 s; from 1.5 s on, forged DATA_FRAGs declaring samples of up to
    // 4 GiB from unknown writers hit every participant's metatraffic and user ports (200 a
    // second, for 8 s). RustDDS 0.15.1 allocated each declared size: 8.56 GB, then "the source
    // ends", exit 0. Now: resident memory stays within 100 MB, frames keep flowing, and the
    // silence after the camera stops, under attack, ends the run with an error that says so.
    let forge = s(&Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/ros2/forge_datafrag.py"));
    // The camera sends JPEGs: a raw 640 x 480 image is 15 fragments, and under load the ones a
    // best-effort reader only partly receives are rightly held (up to 10 s, within the topics'
    // budget), which would be counted against the attack (149 MB once, with a build beside it).
    let Some((log, summary, o, dir)) =
        faulty("ros2-camera-forged", true, &["--topic-timeout", "3", "--frames", "frames.jsonl"], |beckon, camera| {
            format!(
                "{beckon} 2> beckon.log & b=$!; sleep 1; \
             {camera} --fps 30 --count 150 > camera.log 2>&1 & c=$!; sleep 1.5; \
             python3 '{forge}' --domain 44 --pid $b --seconds 8 --out forged.json > forge.log 2>&1; \
             wait $c; rc=0; wait $b || rc=$?; echo \"exit $rc\" >> beckon.log"
            )
        })
    else {
        return;
    };
    assert!(o.status.success(), "{}\n{log}", String::from_utf8_lossy(&o.stderr));
    let forged: Value = serde_json::from_str(&std::fs::read_to_string(dir.join("forged.json")).unwrap()).unwrap();
    let grew_mb = (forged["peak_rss_kb"].as_f64().unwrap() - forged["start_rss_kb"].as_f64().unwrap()) / 1024.0;
    assert!(forged["sent"].as_u64().unwrap() > 500, "{forged}");
    eprintln!("forged fragments: resident memory grew {grew_mb:.1} MB: {forged}");
    assert!(grew_mb < 100.0, "resident memory grew {grew_mb:.0} MB under forged fragments: {forged}");
    let summary = summary.unwrap_or_else(|| panic!("{log}"));
    assert!(summary["messages_refused"].as_u64().is_some_and(|n| n > 100), "the refused samples are counted: {summary}");
    assert!(summary["frames_read"].as_u64().unwrap() >= 10, "{summary}");
    // Frames kept coming while the attack went on (it began 1.5 s into the camera's 5 s).
    let times: Vec<f64> = json_lines(&dir.join("frames.jsonl")).iter().filter_map(|r| r["time_s"].as_f64()).collect();
    assert!(times.iter().filter(|&&t| t > 2.0).count() >= 5, "frames under attack: {times:?}");
    assert!(times.last().is_some_and(|&t| t > 4.0), "frames to the camera's end: {times:?}");
    assert!(log.contains("exit 1"), "{log}");
    let error = log.lines().find(|l| l.starts_with("beckon: error")).unwrap_or_else(|| panic!("{log}"));
    assert!(error.contains("while DDS refused") && error.contains("not the camera's end"), "{error}");
    assert!(!log.contains("the source ends"), "{log}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn samples_that_never_decode_end_the_wait_in_one_line_and_are_counted() {
    // A publisher of the Image type's name whose samples cannot be read: the run waited for ever
    // before its first good image (--topic-timeout applied only after one) and counted nothing.
    let Some((log, summary, o, dir)) = faulty("ros2-camera-broken", false, &["--topic-timeout", "2"], |beckon, camera| {
        format!(
            "{camera} --type broken --fps 10 --count 80 > camera.log 2>&1 & sleep 1; rc=0; {beckon} 2> beckon.log || rc=$?; \
             echo \"exit $rc\" >> beckon.log; kill %1 || true"
        )
    }) else {
        return;
    };
    assert!(o.status.success(), "{}\n{log}", String::from_utf8_lossy(&o.stderr));
    assert!(log.contains("exit 1"), "{log}");
    let error = log.lines().find(|l| l.starts_with("beckon: error")).unwrap_or_else(|| panic!("{log}"));
    assert!(error.contains("no readable image for 2.0 s") && error.contains("could not be read"), "{error}");
    let summary = summary.unwrap_or_else(|| panic!("{log}"));
    assert!(summary["messages_refused"].as_u64().is_some_and(|n| n >= 5), "{summary}");
    assert_eq!(summary["frames_read"].as_u64(), Some(0), "{summary}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn ros_localhost_discovery_keeps_every_dds_socket_on_loopback() {
    // ROS 2's ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: the camera is still read, and every UDP
    // socket Beckon holds is bound to loopback or the multicast group, none to 0.0.0.0.
    let Some((log, summary, o, dir)) = faulty("ros2-camera-localhost", false, &["--topic-timeout", "2"], |beckon, camera| {
        format!(
            "export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; {beckon} 2> beckon.log & b=$!; sleep 1; \
             {camera} --fps 15 --count 45 > camera.log 2>&1 & c=$!; sleep 2; \
             ss -Huanp | grep \"pid=$b,\" > sockets.txt || true; wait $c; rc=0; wait $b || rc=$?; echo \"exit $rc\" >> beckon.log"
        )
    }) else {
        return;
    };
    assert!(o.status.success(), "{}\n{log}", String::from_utf8_lossy(&o.stderr));
    assert!(log.contains("exit 0"), "{log}");
    let summary = summary.unwrap_or_else(|| panic!("{log}"));
    assert!(summary["frames_read"].as_u64().is_some_and(|n| n >= 10), "the camera was discovered on loopback: {summary}");
    let sockets = std::fs::read_to_string(dir.join("sockets.txt")).unwrap();
    let locals: Vec<&str> = sockets.lines().filter_map(|l| l.split_whitespace().nth(3)).collect();
    assert!(locals.len() >= 4, "Beckon's UDP sockets: {sockets}");
    for local in &locals {
        assert!(local.starts_with("127.0.0.1:") || local.starts_with("239.255.0.1:"), "a socket not on loopback: {local}\n{sockets}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_live_one_pixel_wide_yuv_camera_is_read_to_its_end() {
    // Probe 4's panic, through a live Cyclone DDS publisher: a 1 x 4 yuv422 image is half a
    // YUV pair a row. The run reads every frame it takes and ends when the camera stops.
    let Some((log, summary, o, dir)) = faulty("ros2-camera-yuv", false, &["--topic-timeout", "2"], |beckon, camera| {
        format!(
            "mkdir -p tiny && printf '1 4' > tiny/size.txt && for i in 0 1 2 3 4 5 6 7 8 9; do printf '\\200\\200\\200\\200\\200\\200\\200\\200' > tiny/000$i.bgr; done; \
             {beckon} 2> beckon.log & b=$!; sleep 1; {tiny} --fps 10 --count 20 --encoding yuv422 > camera.log 2>&1; \
             rc=0; wait $b || rc=$?; echo \"exit $rc\" >> beckon.log",
            tiny = camera.replace("/frames'", "/tiny'"),
        )
    }) else {
        return;
    };
    assert!(o.status.success(), "{}\n{log}", String::from_utf8_lossy(&o.stderr));
    assert!(log.contains("exit 0") && !log.contains("panicked"), "{log}");
    let summary = summary.unwrap_or_else(|| panic!("{log}"));
    assert!(summary["frames_read"].as_u64().is_some_and(|n| n >= 5), "{summary}");
    std::fs::remove_dir_all(&dir).ok();
}
