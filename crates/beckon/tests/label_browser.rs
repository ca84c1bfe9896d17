//! Recording then labelling, as a team would: `beckon run --record --record-video` on vtest,
//! then `beckon label` in headless Chromium driven over the DevTools protocol. The page shows
//! the recorded frames; keys step, choose a track, mark "intent from this frame", undo, redo,
//! accept a suggestion and save; the session file then holds exactly those labels, the old one
//! a numbered backup. A second page that read the session before the save is refused with a
//! message and changes nothing; so is a request without the token or from another site.
//! Loopback only. Skipped without ../shared, ONNX Runtime or Chromium, all required in CI.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

mod browser;
mod common;
use browser::{chromium, http_request, launch, lines_of, near, wait_for_line, KillOnDrop, Page};
use common::{run_args, setup, shared};

use std::collections::BTreeMap;
use std::os::unix::process::CommandExt;
use std::path::Path;
use std::process::{Command, Stdio};

use serde_json::{json, Value};

/// The page's intent colour (label.html).
const INTENT: [u8; 3] = [0x00, 0xc8, 0x46];

const STATS: &str = "window.beckonLabel ? window.beckonLabel.stats() : null";

/// Per frame, track -> label, as the session file holds them.
fn labels_of(file: &Path) -> Vec<BTreeMap<u64, Value>> {
    std::fs::read_to_string(file)
        .unwrap()
        .lines()
        .map(|l| {
            let f: Value = serde_json::from_str(l).unwrap();
            f["persons"]
                .as_array()
                .unwrap()
                .iter()
                .filter(|p| p["track"].is_u64())
                .map(|p| (p["track"].as_u64().unwrap(), p["label"].clone()))
                .collect()
        })
        .collect()
}

fn open_session(page: &mut Page, url: &str, id: &str) -> Value {
    page.stats = STATS.into();
    page.call("Page.navigate", json!({"url": url}));
    page.wait_for("the session list", |s| s["sessions"].as_u64() >= Some(1));
    page.eval("JSON.stringify(document.querySelector('#sessions li').click() || null)");
    page.wait_for("the recorded frame", |s| s["session"] == json!(id) && s["imageDrawn"] == json!(true))
}

#[test]
fn a_recorded_session_is_labelled_in_chromium_and_a_stale_page_cannot_overwrite_it() {
    let Some(shared) = shared() else { return };
    let Some(chromium) = chromium() else {
        eprintln!("skipped: no Chromium");
        return;
    };
    let (dir, model) = setup("label");
    let data = dir.join("robot");
    let o = Command::new(env!("CARGO_BIN_EXE_beckon"))
        .args(run_args(&shared, &model, "640"))
        .args(["--max-frames", "40", "--events", dir.join("events.jsonl").to_str().unwrap(), "--record", data.to_str().unwrap()])
        .arg("--record-video")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let mut server = Command::new(env!("CARGO_BIN_EXE_beckon"))
        .args(["label", "--data", data.to_str().unwrap(), "--serve", "127.0.0.1:0", "--suggest", "--model", model.to_str().unwrap()])
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()
        .unwrap();
    let lines = lines_of(&mut server);
    let server = KillOnDrop(server);
    let url = wait_for_line(&lines, "labelling page at ", "beckon label");
    let (addr, token) = url.trim_start_matches("http://").split_once("/?token=").unwrap();
    let (addr, token) = (addr.to_owned(), token.to_owned());

    // The session as the API gives it: its id, version and tracks.
    let (status, list) = http_request(&addr, "GET", &format!("/api/sessions?token={token}"), &addr, "", "");
    assert_eq!(status, 200, "{list}");
    let list: Value = serde_json::from_str(&list).unwrap();
    let id = list[0]["id"].as_str().unwrap().to_owned();
    assert_eq!((list[0]["frames"].as_u64(), list[0]["video"].as_bool()), (Some(40), Some(true)), "{list}");
    let (status, view) = http_request(&addr, "GET", &format!("/api/session?token={token}&id={id}"), &addr, "", "");
    assert_eq!(status, 200);
    let view: Value = serde_json::from_str(&view).unwrap();
    let v0 = view["version"].as_str().unwrap().to_owned();
    let file = data.join(format!("sessions/{id}.jsonl"));
    let original = std::fs::read(&file).unwrap();
    let before = labels_of(&file);

    // Closed doors: no token, a foreign Host, a save posted by another site's page.
    let body = json!({"version": v0, "marks": []}).to_string();
    let json_type = "Content-Type: application/json\r\n";
    for (method, path, host, extra, why) in [
        ("GET", "/api/sessions".to_owned(), addr.clone(), String::new(), "the list without the token"),
        ("GET", format!("/api/session?token={token}&id={id}"), "evil.example".to_owned(), String::new(), "a foreign Host"),
        ("GET", format!("/api/frame?id={id}&frame=0"), addr.clone(), String::new(), "a frame without the token"),
        (
            "POST",
            format!("/api/save?token={token}&id={id}"),
            addr.clone(),
            format!("{json_type}Origin: http://evil.example\r\n"),
            "another site's save",
        ),
    ] {
        assert_eq!(http_request(&addr, method, &path, &host, &extra, &body).0, 403, "{why} was served");
    }

    // A track seen before and at frame `at`, where the page marks intent from.
    let persons = view["persons"].as_array().unwrap();
    let frames_of = |t: u64| -> Vec<usize> {
        (0..persons.len()).filter(|&f| persons[f].as_array().unwrap().iter().any(|p| p["track"].as_u64() == Some(t))).collect()
    };
    let mut tracks: Vec<u64> = persons.iter().flat_map(|ps| ps.as_array().unwrap().iter().filter_map(|p| p["track"].as_u64())).collect();
    tracks.sort_unstable();
    tracks.dedup();
    let track = *tracks.iter().max_by_key(|&&t| frames_of(t).len()).unwrap();
    let seen = frames_of(track);
    assert!(seen.len() >= 10, "track {track} has {} frames", seen.len());
    let at = seen[seen.len() / 2];
    let other = tracks.iter().copied().find(|&t| t != track);

    let (browser, devtools) = launch(&chromium, &dir.join("chromium-profile"));
    let page_url = format!("http://{addr}/?token={token}");
    let mut page = Page::open(&devtools, 1400, 1000);
    let stats = open_session(&mut page, &page_url, &id);
    eprintln!("page A open: {stats}");
    // A second page reads the session too, before the first one saves.
    let mut late = Page::open(&devtools, 1400, 1000);
    open_session(&mut late, &page_url, &id);

    // The frame shown is the recording, not a blank canvas.
    let rect = page.eval("JSON.stringify((() => { const r = document.getElementById('frame').getBoundingClientRect(); return [r.x, r.y, r.width, r.height]; })())");
    let (png, img) = page.screenshot();
    std::fs::write(dir.join("label.png"), &png).unwrap();
    let r: Vec<u32> = rect.as_array().unwrap().iter().map(|v| v.as_f64().unwrap() as u32).collect();
    let mut colours = std::collections::HashSet::new();
    for y in r[1]..(r[1] + r[3]).min(img.height()) {
        for x in r[0]..(r[0] + r[2]).min(img.width()) {
            let p = img.get_pixel(x, y);
            colours.insert([p[0] / 8, p[1] / 8, p[2] / 8]);
        }
    }
    assert!(colours.len() > 200, "the frame canvas shows no recorded frame: {} colours", colours.len());

    // Step to the frame, choose the track, mark; undo and redo.
    for _ in 0..at {
        page.key("ArrowRight", 0);
    }
    let stats = page.wait_for("the frame stepped to", |s| s["frame"].as_u64() == Some(at as u64));
    assert!(stats["tracksHere"].as_array().unwrap().contains(&json!(track)), "{stats}");
    for _ in 0..tracks.len() + 1 {
        if page.eval(&format!("JSON.stringify({STATS})"))["selected"] == json!(track) {
            break;
        }
        page.key("]", 0);
    }
    page.key("i", 0);
    let s = page.wait_for("the mark", |s| s["dirty"] == json!(true));
    assert_eq!((s["selected"].clone(), s["undo"].as_u64()), (json!(track), Some(1)), "{s}");
    page.key("z", 2);
    page.wait_for("the undo", |s| s["dirty"] == json!(false) && s["redo"].as_u64() == Some(1));
    page.key("Z", 2 | 8);
    page.wait_for("the redo", |s| s["dirty"] == json!(true) && s["undo"].as_u64() == Some(1));
    page.key("s", 0);
    let s = page.wait_for("the save", |s| s["saves"].as_u64() == Some(1));
    assert!(s["status"].as_str().unwrap().contains("label-backups"), "{s}");

    // The track's timeline shows the intent it was given.
    let rect = page.eval("JSON.stringify((() => { const r = document.getElementById('tracks').getBoundingClientRect(); return [r.x, r.y, r.width, r.height]; })())");
    let (png, img) = page.screenshot();
    if let Some(keep) = std::env::var_os("BECKON_SCREENSHOT") {
        std::fs::write(keep, &png).unwrap();
    }
    let r: Vec<u32> = rect.as_array().unwrap().iter().map(|v| v.as_f64().unwrap() as u32).collect();
    let green = (r[1]..(r[1] + r[3]).min(img.height()))
        .flat_map(|y| (r[0]..(r[0] + r[2]).min(img.width())).map(move |x| (x, y)))
        .filter(|&(x, y)| near(img.get_pixel(x, y), INTENT, 30))
        .count();
    assert!(green >= 20, "no intent on the timeline ({green} pixels)");

    // The file holds exactly those labels; the one before is the backup.
    let after = labels_of(&file);
    for (f, row) in after.iter().enumerate() {
        for (t, label) in row {
            let want = if *t == track { json!(f >= at) } else { before[f][t].clone() };
            assert_eq!(label, &want, "frame {f} track {t}");
        }
    }
    assert_eq!(std::fs::read(data.join(format!("label-backups/{id}.1.jsonl"))).unwrap(), original);
    let saved = std::fs::read(&file).unwrap();

    // The late page marks and saves: refused with a message, the file as the first page left it.
    late.key("n", 0);
    late.wait_for("the late mark", |s| s["dirty"] == json!(true));
    late.key("s", 0);
    let s = late.wait_for("the refusal", |s| s["error"].is_string());
    assert!(s["error"].as_str().unwrap().contains("reload"), "{s}");
    assert_eq!(std::fs::read(&file).unwrap(), saved, "a stale page overwrote the labels");
    let (status, reply) = http_request(&addr, "POST", &format!("/api/save?token={token}&id={id}"), &addr, json_type, &body);
    assert_eq!(status, 409, "{reply}");

    // Another track's suggestion accepted with one key, saved.
    if let Some(other) = other {
        let first = frames_of(other)[0];
        page.key("Home", 0);
        for _ in 0..first {
            page.key("ArrowRight", 0);
        }
        page.wait_for("the other track's first frame", |s| s["frame"].as_u64() == Some(first as u64));
        for _ in 0..tracks.len() + 1 {
            if page.eval(&format!("JSON.stringify({STATS})"))["selected"] == json!(other) {
                break;
            }
            page.key("]", 0);
        }
        page.key("a", 0);
        page.key("s", 0);
        page.wait_for("the second save", |s| s["saves"].as_u64() == Some(2));
        let after = labels_of(&file);
        for &f in &frames_of(other) {
            let suggested =
                persons[f].as_array().unwrap().iter().find(|p| p["track"].as_u64() == Some(other)).unwrap()["suggested"].clone();
            assert!(suggested.is_boolean(), "--suggest gives every tracked person a suggestion");
            assert_eq!(after[f][&other], suggested, "frame {f}");
        }
        assert!(data.join(format!("label-backups/{id}.2.jsonl")).is_file());
    }

    // A save as large as an hour at 30 fps with five people (540,000 marks, ~20 MB: past axum's
    // 2 MB default body limit, which answered 413 in plain text) is taken; the marks here all
    // name one observation, and the later counts.
    let (_, session) = http_request(&addr, "GET", &format!("/api/session?token={token}&id={id}"), &addr, "", "");
    let version = serde_json::from_str::<Value>(&session).unwrap()["version"].as_str().unwrap().to_owned();
    // The page marked this observation; the last of the marks takes its label away.
    assert!(labels_of(&file)[at][&track].is_boolean());
    let marks: Vec<Value> = (0..540_000)
        .map(|k| json!({"frame": at, "track": track, "label": if k == 539_999 { Value::Null } else { json!(k % 2 == 0) }}))
        .collect();
    let big = json!({"version": version, "marks": marks}).to_string();
    assert!(big.len() > 16 << 20, "{} bytes", big.len());
    let (status, reply) = http_request(&addr, "POST", &format!("/api/save?token={token}&id={id}"), &addr, json_type, &big);
    assert_eq!(status, 200, "{}", &reply[..reply.len().min(300)]);
    assert!(reply.contains("\"changed\":1"), "{reply}");
    assert_eq!(labels_of(&file)[at][&track], Value::Null);

    drop(browser);
    // Ctrl-C ends the page at once.
    // SAFETY: signalling our own child.
    unsafe { libc::kill(server.0.id() as libc::pid_t, libc::SIGINT) };
    let mut server = server;
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(10);
    let code = loop {
        if let Some(status) = server.0.try_wait().unwrap() {
            break status.code();
        }
        assert!(std::time::Instant::now() < deadline, "beckon label ignored Ctrl-C");
        std::thread::sleep(std::time::Duration::from_millis(50));
    };
    assert_eq!(code, Some(130));
    let _ = std::fs::remove_dir_all(&dir);
}
