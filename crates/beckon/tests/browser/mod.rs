//! What the browser tests share: headless Chromium driven over the DevTools protocol, and the
//! child processes and raw HTTP requests around it.
#![allow(dead_code)]

use std::io::{BufRead, BufReader};
use std::net::TcpStream;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use base64::Engine;
use serde_json::{json, Value};
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

/// Headless Chromium with a fresh profile in `profile`, ended when the guard drops; the
/// DevTools URL to drive it.
pub fn launch(chromium: &Path, profile: &Path) -> (KillOnDrop, String) {
    let mut browser = Command::new(chromium)
        .args(["--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--remote-debugging-port=0"])
        .args(["--no-first-run", "--no-default-browser-check", "--disable-background-networking", "--disable-component-update"])
        .args(["--disable-sync", "--remote-allow-origins=*"])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg("about:blank")
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .process_group(0)
        .spawn()
        .unwrap();
    let browser_lines = lines_of(&mut browser);
    let browser = KillOnDrop(browser);
    let devtools = wait_for_line(&browser_lines, "DevTools listening on ", "chromium");
    assert!(devtools.starts_with("ws://127.0.0.1:"), "{devtools}");
    (browser, devtools)
}

pub fn chromium() -> Option<PathBuf> {
    let candidates = std::env::var_os("BECKON_CHROMIUM")
        .map(PathBuf::from)
        .into_iter()
        .chain(["/usr/bin/chromium", "/usr/bin/chromium-browser", "/usr/bin/google-chrome"].map(PathBuf::from));
    let found = candidates.into_iter().find(|p| p.is_file());
    if found.is_none() && std::env::var_os("CI").is_some() {
        panic!("CI needs Chromium (scripts/setup.sh installs Debian's chromium)");
    }
    found
}

/// Lines of a child's stderr, read on a thread.
pub fn lines_of(child: &mut Child) -> mpsc::Receiver<String> {
    let (tx, rx) = mpsc::channel();
    let stderr = child.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    rx
}

pub fn wait_for_line(rx: &mpsc::Receiver<String>, prefix: &str, what: &str) -> String {
    let deadline = Instant::now() + Duration::from_secs(120);
    loop {
        let left = deadline.saturating_duration_since(Instant::now());
        match rx.recv_timeout(left) {
            Ok(line) => {
                if let Some(i) = line.find(prefix) {
                    return line[i + prefix.len()..].trim().to_owned();
                }
            }
            Err(e) => panic!("no `{prefix}` from {what}: {e}"),
        }
    }
}

/// Ends a child and everything it started (Chromium's helpers) when dropped, also on a panic.
pub struct KillOnDrop(pub Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        // SAFETY: signalling the process group our own child leads.
        unsafe { libc::kill(-(self.0.id() as libc::pid_t), libc::SIGKILL) };
        let _ = self.0.wait();
    }
}

pub fn connect(url: &str) -> WebSocket<MaybeTlsStream<TcpStream>> {
    let (ws, _) = tungstenite::connect(url).unwrap();
    if let MaybeTlsStream::Plain(s) = ws.get_ref() {
        s.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    }
    ws
}

/// The status code of one raw HTTP/1.1 GET (`extra`: more header lines, each ending in CRLF).
pub fn http_status(addr: &str, path: &str, host: &str, extra: &str) -> u16 {
    http_request(addr, "GET", path, host, extra, "").0
}

/// One raw HTTP/1.1 request: its status code and body.
pub fn http_request(addr: &str, method: &str, path: &str, host: &str, extra: &str, body: &str) -> (u16, String) {
    use std::io::{Read, Write};
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let length = if body.is_empty() { String::new() } else { format!("Content-Length: {}\r\n", body.len()) };
    write!(s, "{method} {path} HTTP/1.1\r\nHost: {host}\r\n{extra}{length}Connection: close\r\n\r\n{body}").unwrap();
    let mut reply = Vec::new();
    let _ = s.read_to_end(&mut reply);
    let reply = String::from_utf8_lossy(&reply).into_owned();
    let status = reply.get(9..12).and_then(|c| c.parse().ok()).unwrap_or(0);
    let body = reply.split_once("\r\n\r\n").map_or(String::new(), |(_, b)| b.to_owned());
    (status, body)
}

/// A DevTools-protocol client on one page (flat session).
pub struct Page {
    ws: WebSocket<MaybeTlsStream<TcpStream>>,
    session: String,
    next: u64,
    /// The JavaScript expression whose value [`Page::wait_for`] watches (the page's stats).
    pub stats: String,
}

impl Page {
    pub fn call_in(
        ws: &mut WebSocket<MaybeTlsStream<TcpStream>>,
        next: &mut u64,
        session: Option<&str>,
        method: &str,
        params: Value,
    ) -> Value {
        *next += 1;
        let mut msg = json!({"id": *next, "method": method, "params": params});
        if let Some(s) = session {
            msg["sessionId"] = json!(s);
        }
        ws.send(Message::text(msg.to_string())).unwrap();
        loop {
            let Message::Text(reply) = ws.read().unwrap() else { continue };
            let reply: Value = serde_json::from_str(reply.as_str()).unwrap();
            if reply["id"] == json!(*next) {
                assert!(reply.get("error").is_none(), "{method}: {reply}");
                return reply["result"].clone();
            }
        }
    }

    pub fn open(browser_url: &str, width: u32, height: u32) -> Self {
        let mut ws = connect(browser_url);
        let mut next = 0;
        let target = Self::call_in(&mut ws, &mut next, None, "Target.createTarget", json!({"url": "about:blank"}));
        let attached =
            Self::call_in(&mut ws, &mut next, None, "Target.attachToTarget", json!({"targetId": target["targetId"], "flatten": true}));
        let session = attached["sessionId"].as_str().unwrap().to_owned();
        let mut page = Self { ws, session, next, stats: "window.beckonView ? window.beckonView.stats() : null".into() };
        page.call("Emulation.setDeviceMetricsOverride", json!({"width": width, "height": height, "deviceScaleFactor": 1, "mobile": false}));
        page
    }

    pub fn call(&mut self, method: &str, params: Value) -> Value {
        let session = self.session.clone();
        Self::call_in(&mut self.ws, &mut self.next, Some(&session), method, params)
    }

    /// Evaluates a JavaScript expression that returns JSON text, and parses it.
    pub fn eval(&mut self, expression: &str) -> Value {
        let r = self.call("Runtime.evaluate", json!({"expression": expression, "returnByValue": true}));
        r["result"]["value"].as_str().map_or(Value::Null, |text| serde_json::from_str(text).unwrap())
    }

    /// Presses `key` (a DOM key name: "ArrowRight", "i", ...) with the modifiers (1 Alt, 2 Ctrl,
    /// 4 Meta, 8 Shift) as a user would: down then up.
    pub fn key(&mut self, key: &str, modifiers: u32) {
        let code = match key {
            "ArrowRight" => 39,
            "ArrowLeft" => 37,
            " " => 32,
            k if k.len() == 1 => u32::from(k.to_ascii_uppercase().as_bytes()[0]),
            _ => 0,
        };
        let text = if key.len() == 1 && modifiers & 2 == 0 { key } else { "" };
        for kind in ["keyDown", "keyUp"] {
            let params = json!({"type": kind, "key": key, "windowsVirtualKeyCode": code, "modifiers": modifiers, "text": if kind == "keyDown" { text } else { "" }});
            self.call("Input.dispatchKeyEvent", params);
        }
    }

    /// A PNG screenshot of the page, decoded.
    pub fn screenshot(&mut self) -> (Vec<u8>, image::RgbaImage) {
        // A page in the background is not painted, and its screenshot never comes.
        self.call("Page.bringToFront", json!({}));
        let shot = self.call("Page.captureScreenshot", json!({"format": "png"}));
        let png = base64::engine::general_purpose::STANDARD.decode(shot["data"].as_str().unwrap()).unwrap();
        let img = image::load_from_memory(&png).unwrap().to_rgba8();
        (png, img)
    }

    pub fn wait_for(&mut self, what: &str, done: impl Fn(&Value) -> bool) -> Value {
        let deadline = Instant::now() + Duration::from_secs(120);
        loop {
            let stats = self.eval(&format!("JSON.stringify({})", self.stats));
            if done(&stats) {
                return stats;
            }
            assert!(Instant::now() < deadline, "the page never showed {what}: {stats}");
            std::thread::sleep(Duration::from_millis(100));
        }
    }
}

/// Whether pixel `p` is within `tolerance` of colour `c` in each channel.
pub fn near(p: &image::Rgba<u8>, c: [u8; 3], tolerance: i32) -> bool {
    (0..3).all(|i| (i32::from(p[i]) - i32::from(c[i])).abs() <= tolerance)
}
