//! `beckon run`'s outputs under signals and special files: a Ctrl-C leaves every output
//! complete; a FIFO, a symlink and a stale temporary at output paths are treated as they should
//! be; outputs that would overwrite each other are refused. Skipped without ../shared and ONNX
//! Runtime, required in CI.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

mod common;
use common::{json_lines, run_args, setup, shared};

use std::os::unix::fs::FileTypeExt;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

#[test]
fn sigint_ends_the_run_cleanly_with_every_output_complete() {
    let Some(shared) = shared() else { return };
    let (dir, model) = setup("sigint");
    let (events, frames, video, summary) =
        (dir.join("events.jsonl"), dir.join("frames.jsonl"), dir.join("out.mkv"), dir.join("summary.json"));
    let mut args = run_args(&shared, &model, "640");
    for (flag, p) in [("--events", &events), ("--frames", &frames), ("--out-video", &video), ("--summary", &summary)] {
        args.extend([flag.to_owned(), p.to_str().unwrap().to_owned()]);
    }
    let mut child = Command::new(env!("CARGO_BIN_EXE_beckon")).args(&args).stderr(Stdio::null()).spawn().unwrap();
    // Frame records are flushed line by line into the hidden temporary: wait for 40 of them.
    let tmp = dir.join(format!(".frames.jsonl.{}.tmp", child.id()));
    let started = Instant::now();
    while std::fs::read_to_string(&tmp).map_or(0, |t| t.lines().count()) < 40 {
        assert!(started.elapsed() < Duration::from_secs(120), "the run did not reach 40 frames");
        assert!(child.try_wait().unwrap().is_none(), "the run ended before it was stopped");
        std::thread::sleep(Duration::from_millis(50));
    }
    // SAFETY: sending a signal to our own child process.
    assert_eq!(unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) }, 0);
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(130), "exit code after SIGINT");

    let s: Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!(s["stop_signal"], 2);
    let processed = s["frames_processed"].as_u64().unwrap();
    assert!((40..795).contains(&processed), "stopped early: {processed} of vtest's 795 frames");
    assert_eq!(json_lines(&frames).len() as u64, processed, "a record for every processed frame");
    // Every engaged track was disengaged at the stop: events come in pairs.
    let evs = json_lines(&events);
    let engages = evs.iter().filter(|e| e["event"] == "engage").count();
    assert!(engages > 0, "tau 0 engages tracks of 21 frames");
    assert_eq!(engages, evs.iter().filter(|e| e["event"] == "disengage").count());
    assert_eq!(engages as u64, s["engagements"].as_u64().unwrap());
    // The video was finalised: it decodes to every processed frame.
    let mut decoded = beckon_sources::Source::open(&video).unwrap();
    let mut n = 0;
    while decoded.next_frame().unwrap().is_some() {
        n += 1;
    }
    assert_eq!(n, processed);
    let left: Vec<_> =
        std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).filter(|n| n.to_string_lossy().starts_with('.')).collect();
    assert!(left.is_empty(), "temporaries left: {left:?}");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn fifos_and_symlinks_at_output_paths_are_written_through() {
    let Some(shared) = shared() else { return };
    let (dir, model) = setup("special");
    // Frames into a FIFO another process reads, events through a symlink, and a temporary a
    // killed run left beside the events' target (PID above Linux's maximum: never running).
    let fifo = dir.join("frames.fifo");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: a valid NUL-terminated path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let target = dir.join("events.jsonl");
    std::fs::write(&target, b"old\n").unwrap();
    let link = dir.join("latest.jsonl");
    std::os::unix::fs::symlink("events.jsonl", &link).unwrap();
    let stale = dir.join(".events.jsonl.4194304.tmp");
    std::fs::write(&stale, b"half").unwrap();
    let reader = {
        let fifo = fifo.clone();
        std::thread::spawn(move || std::fs::read_to_string(fifo).unwrap())
    };
    let mut args = run_args(&shared, &model, "640");
    args.extend(["--max-frames", "60", "--frames", fifo.to_str().unwrap(), "--events", link.to_str().unwrap()].map(str::to_owned));
    let o = Command::new(env!("CARGO_BIN_EXE_beckon")).args(&args).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let read = reader.join().unwrap();
    assert_eq!(read.lines().count(), 60, "the FIFO's reader got every frame record");
    assert!(read.lines().all(|l| serde_json::from_str::<Value>(l).is_ok()));
    assert!(std::fs::symlink_metadata(&fifo).unwrap().file_type().is_fifo(), "the FIFO is still a FIFO");
    assert!(std::fs::symlink_metadata(&link).unwrap().file_type().is_symlink(), "the link is still a link");
    let evs = json_lines(&target);
    assert!(!evs.is_empty() && evs.iter().all(|e| e["event"].is_string()), "the link's target holds the events");
    assert!(!stale.exists(), "the stale temporary was cleaned up");

    // Two outputs to one file, or an output over an input: refused before anything is written.
    let same = dir.join("same.jsonl");
    let mut args = run_args(&shared, &model, "640");
    args.extend(["--events", same.to_str().unwrap(), "--frames", dir.join(".").join("same.jsonl").to_str().unwrap()].map(str::to_owned));
    let o = Command::new(env!("CARGO_BIN_EXE_beckon")).args(&args).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("--events and --frames") && err.trim_end().lines().count() == 1, "{err}");
    assert!(!same.exists());
    let mut args = run_args(&shared, &model, "640");
    args.extend(["--summary", model.to_str().unwrap()].map(str::to_owned));
    let o = Command::new(env!("CARGO_BIN_EXE_beckon")).args(&args).output().unwrap();
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("is the input --model"));
    assert!(beckon_models::checkpoint::load(&model).is_ok(), "the model is untouched");
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn a_cut_video_is_reported_and_realtime_holds_the_source_clock() {
    let Some(shared) = shared() else { return };
    let (dir, model) = setup("cut");
    // The first 200 kB of vtest.avi: 6 of the 795 frames its header declares.
    let cut = dir.join("cut.avi");
    std::fs::write(&cut, &std::fs::read(shared.join("media/vtest.avi")).unwrap()[..200_000]).unwrap();
    let events = dir.join("events.jsonl");
    let mut args = run_args(&shared, &model, "640");
    args[2] = cut.to_str().unwrap().to_owned();
    args.extend(["--events".to_owned(), events.to_str().unwrap().to_owned()]);
    let o = Command::new(env!("CARGO_BIN_EXE_beckon")).args(&args).output().unwrap();
    assert_eq!(o.status.code(), Some(3), "a cut file is not a normal end");
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("warning") && err.contains("cut.avi") && err.contains("of the 795 frames"), "{err}");
    assert!(events.is_file(), "the outputs are complete all the same");
    // A file whose name looks like an FFmpeg protocol is read as the file it is.
    std::fs::copy(&cut, dir.join("concat:missing.avi|other.avi")).unwrap();
    let mut args = run_args(&shared, &model, "320");
    args[2] = "concat:missing.avi|other.avi".to_owned();
    let o = Command::new(env!("CARGO_BIN_EXE_beckon")).args(&args).current_dir(&dir).output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(err.contains("of the 795 frames"), "{err}");

    // vtest plays at 10 fps: 20 frames under --realtime take at least 1.9 s of wall time,
    // however fast the machine (a lower bound on the clock, not a speed test).
    let mut args = run_args(&shared, &model, "320");
    args.extend(["--realtime", "--max-frames", "20"].map(str::to_owned));
    let o = Command::new(env!("CARGO_BIN_EXE_beckon")).args(&args).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let summary: Value = serde_json::from_str(String::from_utf8_lossy(&o.stderr).trim().lines().last().unwrap()).unwrap();
    assert!(summary["seconds"].as_f64().unwrap() >= 1.9, "{summary}");
    assert_eq!(summary["source_fps"], 10.0);
    std::fs::remove_dir_all(dir).unwrap();
}

#[test]
fn two_perception_workers_give_the_same_events_and_frames_as_one() {
    let Some(shared) = shared() else { return };
    let (dir, model) = setup("workers");
    let run_every = |workers: &str, windows: Option<&str>, every: &str| {
        let tag = format!("{workers}-{}-{every}", windows.unwrap_or("whole"));
        let (events, frames) = (dir.join(format!("events-{tag}.jsonl")), dir.join(format!("frames-{tag}.jsonl")));
        let mut args = run_args(&shared, &model, "640");
        args.extend(["--max-frames", "120", "--threads", "1", "--workers", workers, "--perceive-every", every].map(str::to_owned));
        if let Some(n) = windows {
            args.extend(["--pose-windows".to_owned(), n.to_owned()]);
        }
        args.extend([
            "--events".to_owned(),
            events.to_str().unwrap().to_owned(),
            "--frames".to_owned(),
            frames.to_str().unwrap().to_owned(),
        ]);
        let o = Command::new(env!("CARGO_BIN_EXE_beckon")).args(&args).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        (std::fs::read_to_string(events).unwrap(), std::fs::read_to_string(frames).unwrap())
    };
    let run = |workers: &str, windows: Option<&str>| run_every(workers, windows, "1");
    let (one, two) = (run("1", None), run("2", None));
    // Tau 0: every track of 21 frames engages, so the events say something.
    assert!(one.0.contains("\"engage\""), "{}", one.0);
    assert_eq!(one.1.lines().count(), 120);
    assert_eq!(one, two, "frames are perceived two at a time but tracked and scored in order");
    // Pose on windows between whole frames: windows come from the people of two frames before
    // whatever the worker count, so one, two and three workers agree again.
    let windowed = run("1", Some("4"));
    assert_ne!(windowed.1, one.1, "windows were used: keypoints move by fractions of a pixel");
    assert_eq!(windowed.1.lines().count(), 120);
    assert_eq!(run("2", Some("4")), windowed);
    assert_eq!(run("3", Some("4")), windowed);
    // Perceiving every other frame: odd frames repeat the even frame's tracks (boxes as they
    // were), marked held; the events still come, and any worker count agrees.
    let every = run_every("1", None, "2");
    let records: Vec<serde_json::Value> = every.1.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(records.len(), 120);
    for (f, r) in records.iter().enumerate() {
        assert_eq!(r["held"].as_bool().unwrap_or(false), f % 2 == 1, "frame {f}: {r}");
        if f % 2 == 1 {
            let boxes = |r: &serde_json::Value| {
                r["tracks"].as_array().unwrap().iter().map(|t| (t["track"].clone(), t["box"].clone())).collect::<Vec<_>>()
            };
            let before = boxes(&records[f - 1]);
            assert_eq!(boxes(r), before, "frame {f} holds frame {}'s people: {r}", f - 1);
        }
    }
    assert!(records.iter().skip(30).step_by(2).any(|r| !r["tracks"].as_array().unwrap().is_empty()), "people were held");
    assert!(every.0.contains("\"engage\""), "{}", every.0);
    assert_ne!(every.1, one.1);
    assert_eq!(run_every("2", None, "2"), every);
    assert_eq!(run_every("3", None, "2"), every);
    let both = run_every("1", Some("4"), "3");
    assert_eq!(run_every("2", Some("4"), "3"), both, "windows and held frames together");
    std::fs::remove_dir_all(&dir).ok();
}

/// The probe's `--out-video` defects: an unknown extension or a folder that takes no file is
/// found before any work, named for what it is, and leaves no output behind.
#[test]
fn an_unwritable_video_fails_before_any_output_exists() {
    let Some(shared) = shared() else { return };
    let (dir, model) = setup("video-check");
    let locked = dir.join("locked");
    std::fs::create_dir(&locked).unwrap();
    std::fs::set_permissions(&locked, std::os::unix::fs::PermissionsExt::from_mode(0o500)).unwrap();
    // Root writes anywhere: the permission case is real only for other users.
    // SAFETY: geteuid has no preconditions.
    let as_root = unsafe { libc::geteuid() } == 0;
    let cases = [
        (dir.join("out.foo"), "no video container for `.foo`"),
        (dir.join("missing/out.mp4"), "the folder does not exist"),
        (locked.join("out.mp4"), "permission denied"),
    ];
    for (video, cause) in cases.iter().filter(|(_, c)| !(as_root && c.starts_with("permission"))) {
        let (events, frames, summary) = (dir.join("events.jsonl"), dir.join("frames.jsonl"), dir.join("summary.json"));
        let mut args = run_args(&shared, &model, "320");
        for (flag, p) in [("--events", &events), ("--frames", &frames), ("--out-video", video), ("--summary", &summary)] {
            args.extend([flag.to_owned(), p.to_str().unwrap().to_owned()]);
        }
        let o = Command::new(env!("CARGO_BIN_EXE_beckon")).args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(1), "{err}");
        assert!(err.contains(cause) && err.trim_end().lines().count() == 1, "{}: {err}", video.display());
        assert!(!err.contains("(os error"), "one cause, said once: {err}");
        for p in [&events, &frames, &summary] {
            assert!(!p.exists(), "{} was left behind", p.display());
        }
    }
    std::fs::set_permissions(&locked, std::os::unix::fs::PermissionsExt::from_mode(0o700)).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn ctrl_c_while_reconnecting_to_a_fifo_ends_the_run_at_once_with_its_outputs() {
    let Some(shared) = shared() else { return };
    let (dir, model) = setup("fifo-reconnect");
    // A stream to pipe in (Matroska declares no frame count: a live source, so its end is a loss).
    let clip = dir.join("clip.mkv");
    let mut args = run_args(&shared, &model, "640");
    args.extend(
        ["--max-frames", "15", "--events", dir.join("e0.jsonl").to_str().unwrap(), "--out-video", clip.to_str().unwrap()]
            .map(str::to_owned),
    );
    let o = Command::new(env!("CARGO_BIN_EXE_beckon")).args(&args).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let fifo = dir.join("camera.fifo");
    let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
    // SAFETY: a valid C path.
    assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
    let writer = {
        let (fifo, clip) = (fifo.clone(), clip.clone());
        std::thread::spawn(move || std::fs::write(fifo, std::fs::read(clip).unwrap()).unwrap())
    };
    let (events, summary, video) = (dir.join("events.jsonl"), dir.join("summary.json"), dir.join("annotated.mp4"));
    let mut args = run_args(&shared, &model, "640");
    args[2] = fifo.to_str().unwrap().to_owned();
    for (flag, p) in [("--events", &events), ("--summary", &summary), ("--out-video", &video)] {
        args.extend([flag.to_owned(), p.to_str().unwrap().to_owned()]);
    }
    args.extend(["--reconnect", "0.5"].map(str::to_owned));
    let mut child = Command::new(env!("CARGO_BIN_EXE_beckon")).args(&args).stderr(Stdio::piped()).spawn().unwrap();
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        use std::io::BufRead;
        for line in std::io::BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    // The writer ends; the run loses its source and waits for the FIFO's next writer.
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let line = rx.recv_timeout(deadline.saturating_duration_since(Instant::now())).expect("the run never lost its source");
        if line.contains("the source ended; reopening") {
            break;
        }
    }
    writer.join().unwrap();
    std::thread::sleep(Duration::from_millis(800));
    // SAFETY: signalling our own child.
    assert_eq!(unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGINT) }, 0);
    let sent = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if sent.elapsed() > Duration::from_secs(10) {
            let _ = child.kill();
            panic!("Ctrl-C was ignored while the run waited for the FIFO's writer");
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(status.code(), Some(130), "exit code after SIGINT");
    assert!(sent.elapsed() < Duration::from_secs(3), "took {:?} to stop", sent.elapsed());
    let s: Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
    assert_eq!((s["frames_read"].as_u64(), s["stop_signal"].as_u64()), (Some(15), Some(2)), "{s}");
    assert!(std::fs::metadata(&video).unwrap().len() > 10_000, "the annotated video is complete");
    json_lines(&events);
    let hidden: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().ends_with(".tmp"))
        .map(|e| e.path())
        .collect();
    assert!(hidden.is_empty(), "temporaries left: {hidden:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn perceiving_every_fifth_frame_does_not_split_the_tracks() {
    let Some(shared) = shared() else { return };
    let (dir, model) = setup("perceive-every-5");
    // Walkers move a third of their width between perceived frames five apart: matched where
    // they were, each would become a new person every few updates (10 people where 4 walk).
    let people = |every: &str| {
        let summary = dir.join(format!("summary-{every}.json"));
        let mut args = run_args(&shared, &model, "640");
        args.extend(
            ["--max-frames", "100", "--perceive-every", every, "--events", dir.join(format!("e{every}.jsonl")).to_str().unwrap()]
                .map(str::to_owned),
        );
        args.extend(["--summary".to_owned(), summary.to_str().unwrap().to_owned()]);
        let o = Command::new(env!("CARGO_BIN_EXE_beckon")).args(&args).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let s: Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
        s["people_seen"].as_u64().unwrap()
    };
    let (every_frame, every_fifth) = (people("1"), people("5"));
    assert!(every_fifth <= every_frame + 1, "{every_fifth} people perceiving every 5th frame, {every_frame} perceiving every frame");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn realtime_holds_the_frames_it_is_behind_for_instead_of_dropping_them() {
    let Some(shared) = shared() else { return };
    let (dir, model) = setup("realtime-hold");
    // 40 frames of vtest at 100 fps: perception at 640 takes far more than the 10 ms a frame
    // has on any CPU, so the run is behind from its second frame whatever else the machine
    // runs (vtest's own 10 fps was sometimes kept up with, and the test then asserted nothing).
    let frames_dir = dir.join("frames");
    std::fs::create_dir(&frames_dir).unwrap();
    for i in 0..40 {
        std::fs::copy(shared.join("media/vtest_0300.png"), frames_dir.join(format!("f{i:03}.png"))).unwrap();
    }
    let run = |extra: &[&str]| {
        let (frames, summary) = (dir.join("frames.jsonl"), dir.join("summary.json"));
        let mut args = run_args(&shared, &model, "640");
        let source = args.iter().position(|a| a == "--source").unwrap() + 1;
        args[source] = frames_dir.to_str().unwrap().to_owned();
        args.extend(["--fps", "100", "--realtime", "--threads", "1", "--events", dir.join("e.jsonl").to_str().unwrap()].map(str::to_owned));
        args.extend(["--frames", frames.to_str().unwrap(), "--summary", summary.to_str().unwrap()].map(str::to_owned));
        args.extend(extra.iter().map(|s| s.to_string()));
        let o = Command::new(env!("CARGO_BIN_EXE_beckon")).args(&args).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let s: Value = serde_json::from_str(&std::fs::read_to_string(&summary).unwrap()).unwrap();
        (s, json_lines(&frames))
    };
    // A video keeps its own clock: --fps there is refused, before any output exists.
    let mut video = run_args(&shared, &model, "640");
    video.extend(["--fps", "100", "--summary", dir.join("video-summary.json").to_str().unwrap()].map(str::to_owned));
    let o = Command::new(env!("CARGO_BIN_EXE_beckon")).args(&video).output().unwrap();
    assert_eq!(o.status.code(), Some(2), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stderr).contains("--fps is for a folder of frames"));
    assert!(!dir.join("video-summary.json").exists());
    let (dropping, records) = run(&["--drop-late"]);
    assert_eq!(dropping["frames_held"], 0);
    assert_eq!(dropping["source_fps"], 100.0);
    assert!(dropping["frames_dropped"].as_u64().unwrap() > 0, "{dropping}");
    assert_eq!(dropping["frames_processed"].as_u64().unwrap() + dropping["frames_dropped"].as_u64().unwrap(), 40, "{dropping}");
    assert_eq!(records.len() as u64, dropping["frames_processed"].as_u64().unwrap());
    let (holding, records) = run(&[]);
    // Every frame read is processed and has its record; those the run was behind for are held.
    assert_eq!((holding["frames_processed"].as_u64(), holding["frames_dropped"].as_u64()), (Some(40), Some(0)), "{holding}");
    assert_eq!(records.len(), 40);
    let held = records.iter().filter(|r| r["held"] == true).count() as u64;
    assert_eq!(held, holding["frames_held"].as_u64().unwrap());
    assert!(held > 0, "a run behind its source holds frames: {holding}");
    // A held frame shows the people of the frame perceived before it.
    for w in records.windows(2).filter(|w| w[1]["held"] == true) {
        let ids = |r: &Value| r["tracks"].as_array().unwrap().iter().map(|t| t["track"].clone()).collect::<Vec<_>>();
        if w[0]["held"] != true {
            assert_eq!(ids(&w[1]), ids(&w[0]), "{} then {}", w[0], w[1]);
        }
    }
    eprintln!("dropping: {dropping}\nholding: {holding}");
    let _ = std::fs::remove_dir_all(&dir);
}
