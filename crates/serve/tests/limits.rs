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
    let addr: SocketAddr = "127.0.0.1:0".parse().unwrap();
    let access = Access::checked(addr, Some(TOKEN.into()), false, vec![]).unwrap();
    let limits = Limits { max_connections: 3, first_response_within: Duration::from_millis(600) };
    let view = LiveView::start(&ServeConfig {
        addr,
        source: "test".into(),
        rule: EngagementConfig::paper(0.5),
        access,
        blur_faces: false,
        limits,
    })
    .unwrap();
    let addr = view.local_addr();
    assert!(get_page(addr).starts_with("HTTP/1.1 200"), "the page loads");
    // Three sockets that send nothing hold every place; a fourth is closed as it comes.
    let mut idle: Vec<TcpStream> = (0..3).map(|_| TcpStream::connect(addr).unwrap()).collect();
    std::thread::sleep(Duration::from_millis(100));
    let mut extra = TcpStream::connect(addr).unwrap();
    assert!(closed_within(&mut extra, Duration::from_millis(300)), "over the cap: closed at once");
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
