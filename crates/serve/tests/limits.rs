//! The live view holds a bounded number of connections and closes the ones it never answered:
//! idle sockets cannot pile up, and once they are gone the operator's page loads again.
#![allow(clippy::unwrap_used, clippy::expect_used)] // a test fails loudly on purpose

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::time::{Duration, Instant};

use beckon_runtime::EngagementConfig;
use beckon_serve::{Access, Limits, LiveView, ServeConfig};

const TOKEN: &str = "limits-test-token-0123";

/// Whether the server closed `s` (read gives end of file or an error) within `within`.
fn closed_within(s: &mut TcpStream, within: Duration) -> bool {
    s.set_read_timeout(Some(within)).unwrap();
    let mut b = [0u8; 16];
    !matches!(s.read(&mut b), Err(e) if e.kind() == std::io::ErrorKind::WouldBlock || e.kind() == std::io::ErrorKind::TimedOut)
}

/// A live view on a free loopback port with the test's token, and its address.
fn start(limits: Limits) -> (LiveView, SocketAddr) {
    let addr: SocketAddr = "127.0.0.1:0".parse().unwrap();
    let access = Access::checked(addr, Some(TOKEN.into()), false, vec![]).unwrap();
    let config = ServeConfig { addr, source: "test".into(), rule: EngagementConfig::paper(0.5), access, blur_faces: false, limits };
    let view = LiveView::start(&config).unwrap();
    let addr = view.local_addr();
    (view, addr)
}

fn get_page(addr: SocketAddr) -> String {
    let mut s = TcpStream::connect(addr).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    write!(s, "GET /?token={TOKEN} HTTP/1.1\r\nHost: {addr}\r\nConnection: close\r\n\r\n").unwrap();
    let mut out = String::new();
    let _ = s.read_to_string(&mut out);
    out
}

#[test]
fn connections_are_capped_and_unanswered_ones_closed() {
    let (view, addr) = start(Limits { max_connections: 3, first_response_within: Duration::from_millis(600) });
    assert!(get_page(addr).starts_with("HTTP/1.1 200"), "the page loads");
    // Three sockets that send nothing hold every place; a fourth takes the place of the
    // oldest, which is closed for it.
    let mut idle: Vec<TcpStream> = (0..3).map(|_| TcpStream::connect(addr).unwrap()).collect();
    std::thread::sleep(Duration::from_millis(100));
    let extra = TcpStream::connect(addr).unwrap();
    assert!(closed_within(&mut idle[0], Duration::from_millis(300)), "over the cap: the oldest unanswered one is closed");
    idle[0] = extra;
    // The idle ones are closed once their time is up, and the page loads again.
    let start = Instant::now();
    for s in &mut idle {
        assert!(closed_within(s, Duration::from_secs(3)), "an unanswered connection stays open");
    }
    let waited = start.elapsed();
    assert!(waited >= Duration::from_millis(300) && waited < Duration::from_secs(3), "closed after {waited:?}");
    assert!(get_page(addr).starts_with("HTTP/1.1 200"), "the page loads after the idle sockets are gone");
    // A header sent a byte at a time is cut at the deadline too.
    let mut slow = TcpStream::connect(addr).unwrap();
    let started = Instant::now();
    for b in b"GET / HTTP/1.1\r\nHost: x" {
        if slow.write_all(&[*b]).is_err() {
            break;
        }
        std::thread::sleep(Duration::from_millis(60));
        if started.elapsed() > Duration::from_secs(2) {
            break;
        }
    }
    assert!(closed_within(&mut slow, Duration::from_secs(2)), "a slow header holds its connection");
    assert!(started.elapsed() < Duration::from_secs(3));
    drop(view);
}

#[test]
fn one_local_process_holding_80_connections_cannot_keep_the_operator_out() {
    // The default bounds (64 places, 10 s to a first answer). A hostile local process opens 80
    // connections and reopens each one the server closes, for 4 s; meanwhile the operator's 30
    // requests with the token must each be answered.
    let (view, addr) = start(Limits::default());
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let hostile = {
        let stop = std::sync::Arc::clone(&stop);
        std::thread::spawn(move || {
            let mut held: Vec<TcpStream> = (0..80).filter_map(|_| TcpStream::connect(addr).ok()).collect();
            let (mut reopened, started) = (0usize, Instant::now());
            while !stop.load(std::sync::atomic::Ordering::SeqCst) && started.elapsed() < Duration::from_secs(20) {
                for s in &mut held {
                    s.set_nonblocking(true).unwrap();
                    let mut b = [0u8; 1];
                    let closed = match s.read(&mut b) {
                        Ok(0) => true,
                        Ok(_) => false,
                        Err(e) => e.kind() != std::io::ErrorKind::WouldBlock,
                    };
                    if closed {
                        if let Ok(n) = TcpStream::connect(addr) {
                            *s = n;
                            reopened += 1;
                        }
                    }
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            reopened
        })
    };
    std::thread::sleep(Duration::from_millis(300));
    let started = Instant::now();
    let mut served = 0;
    for _ in 0..30 {
        served += usize::from(get_page(addr).starts_with("HTTP/1.1 200"));
        std::thread::sleep(Duration::from_millis(100));
    }
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    let reopened = hostile.join().unwrap();
    assert_eq!(served, 30, "{served} of 30 of the operator's requests answered while 80 connections were held ({reopened} reopened)");
    assert!(reopened > 0, "the hostile connections were closed to make room");
    assert!(started.elapsed() < Duration::from_secs(15));
    // A refused request is answered and its connection closed: refusals hold no place.
    let mut s = TcpStream::connect(addr).unwrap();
    write!(s, "GET / HTTP/1.1\r\nHost: {addr}\r\n\r\n").unwrap();
    let mut out = String::new();
    s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let _ = s.read_to_string(&mut out);
    assert!(out.starts_with("HTTP/1.1 403") && out.to_ascii_lowercase().contains("connection: close"), "{out}");
    drop(view);
}

#[test]
fn tokenless_requests_of_any_kind_hold_no_place_and_the_operator_is_served() {
    // Probe 4: a tokenless 404 (`/nope`) or a `/ws` without upgrade headers (400) was answered and
    // kept alive with no deadline; 64 of them reset every new connection, the operator's too.
    // Now every request is checked first: without the token it is refused and closed, and a
    // connection that never carried the token can always be closed for a newer one. 200
    // tokenless connections of four kinds are held, each reopened as soon as it is closed.
    let (view, addr) = start(Limits::default());
    let requests: [&'static [u8]; 4] = [
        b"GET /nope HTTP/1.1\r\nHost: HOST\r\n\r\n",
        b"GET /ws HTTP/1.1\r\nHost: HOST\r\n\r\n",
        b"GET /nope?token=wrong HTTP/1.1\r\nHost: HOST\r\nConnection: keep-alive\r\n\r\n",
        b"",
    ];
    let open = move |k: usize| {
        let mut s = TcpStream::connect(addr).ok()?;
        let request = String::from_utf8_lossy(requests[k % 4]).replace("HOST", &addr.to_string());
        s.write_all(request.as_bytes()).ok()?;
        Some(s)
    };
    // Each tokenless request is refused with 403 and its connection closed.
    for k in 0..3 {
        let mut s = open(k).unwrap();
        let mut out = String::new();
        s.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
        let _ = s.read_to_string(&mut out);
        assert!(out.starts_with("HTTP/1.1 403") && out.to_ascii_lowercase().contains("connection: close"), "request {k}: {out}");
    }
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let hostile = {
        let stop = std::sync::Arc::clone(&stop);
        std::thread::spawn(move || {
            let mut held: Vec<(usize, Option<TcpStream>)> = (0..200).map(|k| (k, open(k))).collect();
            let (mut reopened, started) = (0usize, Instant::now());
            while !stop.load(std::sync::atomic::Ordering::SeqCst) && started.elapsed() < Duration::from_secs(20) {
                for (k, slot) in &mut held {
                    let closed = match slot {
                        None => true,
                        Some(s) => {
                            s.set_nonblocking(true).unwrap();
                            let mut b = [0u8; 512];
                            match s.read(&mut b) {
                                Ok(0) => true,
                                // An answer (a 403): read on until the close.
                                Ok(_) => false,
                                Err(e) => e.kind() != std::io::ErrorKind::WouldBlock,
                            }
                        }
                    };
                    if closed {
                        *slot = open(*k);
                        reopened += 1;
                    }
                }
                std::thread::sleep(Duration::from_millis(5));
            }
            reopened
        })
    };
    std::thread::sleep(Duration::from_millis(500));
    let mut served = 0;
    for _ in 0..30 {
        served += usize::from(get_page(addr).starts_with("HTTP/1.1 200"));
        std::thread::sleep(Duration::from_millis(100));
    }
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    let reopened = hostile.join().unwrap();
    assert_eq!(served, 30, "{served} of 30 of the operator's requests answered while 200 tokenless connections were held");
    assert!(reopened > 200, "the tokenless connections were closed ({reopened} reopened)");
    drop(view);
}
