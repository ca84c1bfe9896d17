//! The live view in a real browser: `beckon run --serve 127.0.0.1:0` on vtest, loaded in
//! headless Chromium driven over the DevTools protocol. The screenshot must show a frame that is
//! not blank, a person's box in a state colour and a drawn intent line; the WebSocket messages
//! parse as the documented JSON; a second viewer that connects and leaves mid-run changes
//! nothing in the events. Requests without the run's token, with a foreign Host, or (the
//! WebSocket) from a foreign Origin are refused with 403 and read nothing. Loopback only. Skipped without ../shared, ONNX Runtime or Chromium,
//! all required in CI (scripts/setup.sh installs Debian's chromium).
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

mod browser;
mod common;
use browser::{chromium, connect, http_status, launch, lines_of, near, wait_for_line, Page};
use common::{run_args, setup, shared};

use std::path::Path;
use std::process::{Command, Stdio};

use serde_json::{json, Value};
use tungstenite::Message;

/// Frames of vtest the served run processes: long enough for the page to draw a chart and for
/// a second viewer to come and go while it runs.
const FRAMES: &str = "120";

/// The overlay's state colours (grey is left out: the street has grey everywhere).
const TRANSITIONAL: [u8; 3] = [240, 200, 0];
const INTENT: [u8; 3] = [0, 200, 70];
/// The page's chart palette (page.html).
const PALETTE: [[u8; 3]; 8] = [
    [0x1f, 0x77, 0xb4],
    [0xff, 0x7f, 0x0e],
    [0xd6, 0x27, 0x28],
    [0x94, 0x67, 0xbd],
    [0x17, 0xbe, 0xcf],
    [0xe3, 0x77, 0xc2],
    [0x8c, 0x56, 0x4b],
    [0xbc, 0xbd, 0x22],
];

/// Pixels of `img` inside `rect` ([x, y, w, h] in CSS pixels at scale 1) for which `keep` holds.
fn count_in(img: &image::RgbaImage, rect: &Value, mut keep: impl FnMut(&image::Rgba<u8>) -> bool) -> usize {
    let r: Vec<u32> = rect.as_array().unwrap().iter().map(|v| v.as_f64().unwrap().round() as u32).collect();
    let mut n = 0;
    for y in r[1]..(r[1] + r[3]).min(img.height()) {
        for x in r[0]..(r[0] + r[2]).min(img.width()) {
            n += usize::from(keep(img.get_pixel(x, y)));
        }
    }
    n
}

/// Checks a `frame` message against the documented fields and types.
fn check_frame_message(m: &Value) {
    assert_eq!(m["type"], "frame");
    assert!(m["frame"].is_u64() && m["time_s"].is_f64(), "{m}");
    for key in ["decode_ms", "pose_ms", "face_emotion_ms", "tracking_ms", "intent_ms", "total_ms"] {
        assert!(m["times"][key].is_f64(), "times.{key} in {m}");
    }
    assert!(m["fps"].is_null() || m["fps"].is_f64(), "{m}");
    for t in m["tracks"].as_array().unwrap() {
        assert!(t["track"].is_u64() && t["engaged"].is_boolean() && t["box"].as_array().unwrap().len() == 4, "{t}");
        assert!(t["probability"].is_null() || (0.0..=1.0).contains(&t["probability"].as_f64().unwrap()), "{t}");
    }
    for e in m["events"].as_array().unwrap() {
        assert!(["engage", "disengage"].contains(&e["event"].as_str().unwrap()), "{e}");
    }
}

fn served_run(shared: &Path, model: &Path, events: &Path, summary: &Path) -> Command {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_beckon"));
    cmd.args(run_args(shared, model, "640")).args(["--max-frames", FRAMES, "--events", events.to_str().unwrap()]);
    cmd.args(["--summary", summary.to_str().unwrap()]);
    cmd
}

#[test]
fn the_live_view_draws_in_chromium_and_viewers_change_nothing() {
    let Some(shared) = shared() else { return };
    let Some(chromium) = chromium() else {
        eprintln!("skipped: no Chromium");
        return;
    };
    let (dir, model) = setup("live-view");

    // The same run without a viewer: the events a served run must reproduce.
    let (reference, reference_summary) = (dir.join("reference.jsonl"), dir.join("reference-summary.json"));
    let o = served_run(&shared, &model, &reference, &reference_summary).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));

    let (events, summary) = (dir.join("events.jsonl"), dir.join("summary.json"));
    let mut run = served_run(&shared, &model, &events, &summary)
        .args(["--serve", "127.0.0.1:0", "--wait-for-viewer"])
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let run_lines = lines_of(&mut run);
    let url = wait_for_line(&run_lines, "live view at http://", "beckon");
    let (addr, token) = url.split_once("/?token=").expect("the URL carries the run's token");
    let (addr, token) = (addr.to_owned(), token.trim().to_owned());
    assert!(addr.starts_with("127.0.0.1:") && token.len() == 32, "{url}");
    // Closed doors, each refused on its own: no token, a foreign Host (DNS rebinding), a foreign
    // Origin (another site's page). None of them counts as the viewer the run waits for.
    let upgrade =
        "Upgrade: websocket\r\nConnection: Upgrade\r\nSec-WebSocket-Version: 13\r\nSec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\n";
    let origin = format!("Origin: http://{addr}\r\n");
    let good_ws = format!("/ws?token={token}");
    for (path, host, extra, why) in [
        ("/".to_owned(), addr.clone(), String::new(), "the page without the token"),
        (format!("/?token={}", "0".repeat(32)), addr.clone(), String::new(), "the page with another token"),
        (format!("/?token={token}"), "evil.example".to_owned(), String::new(), "the page under a foreign Host"),
        ("/ws".to_owned(), addr.clone(), format!("{upgrade}{origin}"), "the socket without the token"),
        (good_ws.clone(), addr.clone(), format!("{upgrade}Origin: http://evil.example\r\n"), "the socket from a foreign Origin"),
        (good_ws.clone(), format!("evil.example:{}", addr.rsplit(':').next().unwrap()), format!("{upgrade}{origin}"), "a foreign Host"),
    ] {
        assert_eq!(http_status(&addr, &path, &host, &extra), 403, "{why} was served");
    }
    assert_eq!(http_status(&addr, &format!("/?token={token}"), &addr, ""), 200, "the page with the token");

    let (browser, devtools) = launch(&chromium, &dir.join("chromium-profile"));
    let mut page = Page::open(&devtools, 1400, 900);
    page.call("Page.navigate", json!({"url": format!("http://{addr}/?token={token}")}));
    let stats = page.wait_for("a frame and an intent line", |s| s["frames"].as_u64() >= Some(1) && s["chartPoints"].as_u64() >= Some(10));
    eprintln!("page after its first chart: {stats}");

    // A second viewer comes mid-run, reads the documented messages and leaves.
    let mut viewer = connect(&format!("ws://{addr}/ws?token={token}"));
    let mut seen = (false, 0usize, 0usize); // hello, frame messages, JPEGs
    while seen.1 < 3 || seen.2 < 1 {
        match viewer.read().unwrap() {
            Message::Text(text) => {
                let m: Value = serde_json::from_str(text.as_str()).unwrap();
                match m["type"].as_str().unwrap() {
                    "hello" => {
                        assert!(!seen.0 && seen.1 == 0, "hello comes first, once");
                        assert!(m["rule"]["tau"].is_f64() && m["rule"]["engage_s"].is_f64() && m["history_s"].is_f64(), "{m}");
                        seen.0 = true;
                    }
                    "frame" => {
                        check_frame_message(&m);
                        seen.1 += 1;
                    }
                    other => panic!("the second viewer came mid-run but got `{other}`: {m}"),
                }
            }
            Message::Binary(jpeg) => {
                let img = image::load_from_memory_with_format(&jpeg, image::ImageFormat::Jpeg).unwrap();
                assert_eq!((img.width(), img.height()), (768, 576), "vtest's frame size");
                seen.2 += 1;
            }
            _ => {}
        }
    }
    assert!(seen.0);
    viewer.close(None).unwrap();
    drop(viewer);

    // The screenshot: where the page says its canvases are.
    let rects = page.eval(
        "JSON.stringify(['frame', 'chart'].map((id) => { const r = document.getElementById(id).getBoundingClientRect(); \
         return [r.x, r.y, r.width, r.height]; }))",
    );
    let (png, img) = page.screenshot();
    std::fs::write(dir.join("live-view.png"), &png).unwrap();
    if let Some(keep) = std::env::var_os("BECKON_SCREENSHOT") {
        std::fs::write(keep, &png).unwrap();
    }
    let mut colours = std::collections::HashSet::new();
    count_in(&img, &rects[0], |p| colours.insert([p[0] / 8, p[1] / 8, p[2] / 8]));
    assert!(colours.len() > 200, "the frame canvas is blank: {} colours", colours.len());
    let boxes = count_in(&img, &rects[0], |p| near(p, TRANSITIONAL, 40) || near(p, INTENT, 40));
    assert!(boxes >= 30, "no box in a state colour on the frame ({boxes} pixels)");
    let line = count_in(&img, &rects[1], |p| PALETTE.iter().any(|&c| near(p, c, 30)));
    assert!(line >= 20, "no intent line on the chart ({line} pixels)");

    // The run ends by itself; the page says so; the events are those of the unwatched run.
    let status = run.wait().unwrap();
    assert!(status.success(), "the served run failed");
    let stats = page.wait_for("the end of the run", |s| s["ended"] == json!(true));
    let banner = page.eval("JSON.stringify(document.getElementById('banner').textContent)");
    assert!(banner.as_str().unwrap().starts_with("Run ended"), "{banner}");
    eprintln!("page at the end: {stats}");
    assert_eq!(std::fs::read_to_string(&events).unwrap(), std::fs::read_to_string(&reference).unwrap(), "viewers changed the events");
    let fps = |p: &Path| serde_json::from_str::<Value>(&std::fs::read_to_string(p).unwrap()).unwrap()["achieved_fps"].clone();
    eprintln!("pipeline fps: unwatched {}, watched {}", fps(&reference_summary), fps(&summary));

    drop(browser);
    let _ = std::fs::remove_dir_all(&dir);
}
