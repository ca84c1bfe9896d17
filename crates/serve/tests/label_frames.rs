//! The labelling page's frames: any frame of a long recorded video is served as that frame,
//! whatever was asked before it — a jump far ahead, back to the start, to the last frame — and a
//! frame past the end is a 404 at once. Loopback only.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::path::Path;
use std::time::Duration;

use beckon_core::SessionMeta;
use beckon_dataset::native::SessionRecorder;
use beckon_serve::label::{LabelConfig, LabelServer};
use beckon_serve::{Access, Limits};
use beckon_sources::{Source, VideoWriter};
use image::{Rgb, RgbImage};

const TOKEN: &str = "label-frames-test-token";
const FRAMES: u32 = 240;

/// Frame `i`: a white bar whose column is the frame's number, on a dark ground.
fn picture(i: u32) -> RgbImage {
    RgbImage::from_fn(96, 64, |x, _| if x / 2 == i % 48 { Rgb([250, 250, 250]) } else { Rgb([20, 40, 60]) })
}

/// (status, body) of `GET path`.
fn get(addr: SocketAddr, path: &str) -> (u16, Vec<u8>) {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(40))).unwrap();
    write!(s, "GET {path} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n").unwrap();
    let mut out = Vec::new();
    s.read_to_end(&mut out).unwrap();
    let head_end = out.windows(4).position(|w| w == b"\r\n\r\n").unwrap();
    let status = std::str::from_utf8(&out[9..12]).unwrap().parse().unwrap();
    (status, out[head_end + 4..].to_vec())
}

/// Mean absolute difference of two images' values.
fn distance(a: &RgbImage, b: &RgbImage) -> f64 {
    a.as_raw().iter().zip(b.as_raw()).map(|(&x, &y)| f64::from(x.abs_diff(y))).sum::<f64>() / a.as_raw().len() as f64
}

fn record(dir: &Path) -> Vec<RgbImage> {
    let meta =
        SessionMeta { id: "long".into(), scene: None, recorded: None, source: "test".into(), image_size: Some([96, 64]), fps: Some(30.0) };
    let mut session = SessionRecorder::create(dir, meta).unwrap();
    for i in 0..FRAMES {
        session.push(Some(f64::from(i) / 30.0), &[]).unwrap();
    }
    session.finish(Some("videos/long.mp4".into())).unwrap();
    std::fs::create_dir_all(dir.join("videos")).unwrap();
    let mut video = VideoWriter::create(&dir.join("videos/long.mp4"), 96, 64, 30.0).unwrap();
    for i in 0..FRAMES {
        video.write(&picture(i)).unwrap();
    }
    video.finish().unwrap();
    // The frames as decoding from the start gives them (the encoder's losses included).
    let mut source = Source::open(&dir.join("videos/long.mp4")).unwrap();
    std::iter::from_fn(|| source.next_frame().unwrap()).map(|f| f.image).collect()
}

#[test]
fn any_frame_of_a_long_video_is_served_as_that_frame_in_any_order() {
    let dir = std::env::temp_dir().join(format!("beckon-label-frames-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let decoded = record(&dir);
    assert_eq!(decoded.len(), FRAMES as usize);
    let addr: SocketAddr = "127.0.0.1:0".parse().unwrap();
    let server = LabelServer::start(LabelConfig {
        addr,
        access: Access::checked(addr, Some(TOKEN.into()), false, vec![]).unwrap(),
        limits: Limits::default(),
        dataset: dir.clone(),
        suggest: None,
        fps: 30.0,
        blur_faces: false,
        probabilities: None,
    })
    .unwrap();
    let addr = server.local_addr();
    // Far ahead, back to the start, the last, just behind it, the middle, one step on.
    for n in [200usize, 3, 239, 236, 120, 121, 0] {
        let (status, body) = get(addr, &format!("/api/frame?id=long&frame={n}&token={TOKEN}"));
        assert_eq!(status, 200, "frame {n}: {}", String::from_utf8_lossy(&body));
        let served = image::load_from_memory(&body).unwrap().to_rgb8();
        let own = distance(&served, &decoded[n]);
        // The bar moves two columns a frame: the neighbours differ by far more than JPEG's loss.
        let next = distance(&served, &decoded[(n + 1) % FRAMES as usize]);
        let prev = distance(&served, &decoded[(n + FRAMES as usize - 1) % FRAMES as usize]);
        assert!(own < 3.0 && own * 3.0 < next.min(prev), "frame {n}: {own:.2} from itself, {next:.2} / {prev:.2} from its neighbours");
    }
    let (status, body) = get(addr, &format!("/api/frame?id=long&frame={FRAMES}&token={TOKEN}"));
    assert_eq!(status, 404, "{}", String::from_utf8_lossy(&body));
    drop(server);
    std::fs::remove_dir_all(&dir).unwrap();
}

fn start(dir: &Path) -> LabelServer {
    let addr: SocketAddr = "127.0.0.1:0".parse().unwrap();
    LabelServer::start(LabelConfig {
        addr,
        access: Access::checked(addr, Some(TOKEN.into()), false, vec![]).unwrap(),
        limits: Limits::default(),
        dataset: dir.to_owned(),
        suggest: None,
        fps: 30.0,
        blur_faces: false,
        probabilities: None,
    })
    .unwrap()
}

#[test]
fn every_frame_the_page_asks_at_once_is_answered_after_a_jump() {
    // The page asks frames f..f+5 at once; a click on the timeline then asks six more far away
    // while they are pending. The decoder worked only towards the last frame asked: 12 of 18
    // requests were closed unanswered. Every one is now answered with its frame.
    let dir = std::env::temp_dir().join(format!("beckon-label-burst-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let decoded = record(&dir);
    let server = start(&dir);
    let addr = server.local_addr();
    let ask = |first: usize| -> Vec<std::thread::JoinHandle<(usize, u16, Vec<u8>)>> {
        (first..first + 6)
            .map(|n| {
                std::thread::spawn(move || {
                    let (status, body) = get(addr, &format!("/api/frame?id=long&frame={n}&token={TOKEN}"));
                    (n, status, body)
                })
            })
            .collect()
    };
    let mut asked = ask(30);
    std::thread::sleep(Duration::from_millis(20));
    asked.extend(ask(180));
    asked.extend(ask(100));
    for a in asked {
        let (n, status, body) = a.join().unwrap();
        assert_eq!(status, 200, "frame {n}: {}", String::from_utf8_lossy(&body));
        let served = image::load_from_memory(&body).unwrap().to_rgb8();
        assert!(distance(&served, &decoded[n]) < 3.0, "frame {n} is that frame");
    }
    drop(server);
    std::fs::remove_dir_all(&dir).unwrap();
}

fn resident_kb() -> u64 {
    let status = std::fs::read_to_string("/proc/self/status").unwrap();
    status.lines().find_map(|l| l.strip_prefix("VmRSS:")).unwrap().split_whitespace().next().unwrap().parse().unwrap()
}

#[test]
fn a_tokenless_save_is_refused_before_its_body_is_read() {
    // 16 concurrent 63 MiB POSTs without the token: the server read each body (64 MiB limit)
    // before it checked the token, 909 MB for 16. Refused now at the headers: the 403 comes
    // while the body is still being sent.
    let dir = std::env::temp_dir().join(format!("beckon-label-body-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    record(&dir);
    let server = start(&dir);
    let addr = server.local_addr();
    let before = resident_kb();
    let posts: Vec<_> = (0..16)
        .map(|_| {
            std::thread::spawn(move || {
                let mut s = TcpStream::connect(addr).unwrap();
                s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
                let len = 63usize << 20;
                write!(
                    s,
                    "POST /api/save?id=long HTTP/1.1\r\nHost: {addr}\r\nContent-Type: application/json\r\nContent-Length: {len}\r\n\r\n"
                )
                .unwrap();
                // The first MiB of the body, then the answer: a server that reads bodies before
                // the token waits for the other 62 (and gives no answer in time).
                let _ = s.write_all(&vec![b' '; 1 << 20]);
                let mut out = Vec::new();
                let _ = s.read_to_end(&mut out);
                String::from_utf8_lossy(&out).into_owned()
            })
        })
        .collect();
    for p in posts {
        let answer = p.join().unwrap();
        assert!(answer.starts_with("HTTP/1.1 403"), "{answer}");
    }
    let grew_mb = (resident_kb().saturating_sub(before)) as f64 / 1024.0;
    assert!(grew_mb < 100.0, "the server grew {grew_mb:.0} MB on 16 tokenless 63 MiB bodies");
    drop(server);
    std::fs::remove_dir_all(&dir).unwrap();
}
