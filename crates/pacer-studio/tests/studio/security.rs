//! The guard of `pacer_studio::serve` over real TCP (docs/STUDIO.md, "Security"): requests
//! through another host name, from another site's page or with a content type a page can send
//! without asking are refused, and a client that stalls is cut off without stalling others.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use pacer_studio::ServeLimits;
use serde_json::Value;

const HEADER_TIMEOUT: Duration = Duration::from_secs(1);
const BODY_TIMEOUT: Duration = Duration::from_secs(2);
/// Slack on a timeout for a loaded CI machine.
const MARGIN: Duration = Duration::from_secs(4);

/// One studio for these tests, with short timeouts.
fn addr() -> SocketAddr {
    static A: OnceLock<SocketAddr> = OnceLock::new();
    *A.get_or_init(|| {
        crate::browser::spawn_studio(ServeLimits {
            header_timeout: HEADER_TIMEOUT,
            body_timeout: BODY_TIMEOUT,
            max_connections: 16,
        })
    })
}

/// Sends `head` (request line and headers, without the blank line; `Connection: close` and
/// `Content-Length` are added) and `body`; returns the status and the body as JSON (or
/// `Value::Null` if it is none).
fn request(head: &str, body: &[u8]) -> (u16, Value) {
    let mut s = TcpStream::connect(addr()).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    let msg = format!(
        "{head}\r\nConnection: close\r\nContent-Length: {}\r\n\r\n",
        body.len()
    );
    s.write_all(msg.as_bytes()).unwrap();
    s.write_all(body).unwrap();
    let mut out = Vec::new();
    s.read_to_end(&mut out).unwrap();
    let text = String::from_utf8_lossy(&out);
    let status: u16 = text
        .split(' ')
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("no status line: {text:?}"));
    let json = text
        .split_once("\r\n\r\n")
        .and_then(|(_, b)| serde_json::from_str(b).ok())
        .unwrap_or(Value::Null);
    (status, json)
}

fn host() -> String {
    format!("Host: 127.0.0.1:{}", addr().port())
}

fn error_of(v: &Value) -> String {
    v["error"]
        .as_str()
        .unwrap_or_else(|| panic!("no JSON error: {v}"))
        .to_string()
}

#[test]
fn a_foreign_host_is_refused() {
    let port = addr().port();
    for h in [
        format!("127.0.0.1:{port}"),
        format!("localhost:{port}"),
        format!("LOCALHOST:{port}"),
    ] {
        let (st, v) = request(&format!("GET /api/info HTTP/1.1\r\nHost: {h}"), b"");
        assert_eq!(st, 200, "{h}: {v}");
    }
    // DNS rebinding: evil.example resolved to 127.0.0.1; and another port of this machine.
    for h in [
        format!("evil.example:{port}"),
        "evil.example".to_string(),
        format!("127.0.0.1:{}", port.wrapping_add(1)),
    ] {
        let (st, v) = request(&format!("GET /api/info HTTP/1.1\r\nHost: {h}"), b"");
        assert_eq!(st, 403, "{h}: {v}");
        let e = error_of(&v);
        assert!(e.contains("Host") && e.contains(&h), "{e}");
    }
    let (st, v) = request(
        &format!(
            "POST /api/sessions HTTP/1.1\r\nHost: evil.example:{port}\r\nContent-Type: application/json"
        ),
        b"{}",
    );
    assert_eq!(st, 403, "{v}");
}

#[test]
fn a_foreign_origin_is_refused() {
    let port = addr().port();
    let post = |origin: &str| {
        request(
            &format!(
                "POST /api/sessions HTTP/1.1\r\n{}\r\nOrigin: {origin}\r\nContent-Type: application/json",
                host()
            ),
            b"{}",
        )
    };
    for o in [
        "http://evil.example".to_string(),
        format!("http://evil.example:{port}"),
        "null".to_string(),
        format!("https://127.0.0.1:{port}"),
    ] {
        let (st, v) = post(&o);
        assert_eq!(st, 403, "{o}: {v}");
        let e = error_of(&v);
        assert!(e.contains("Origin") && e.contains(&o), "{e}");
    }
    for o in [
        format!("http://127.0.0.1:{port}"),
        format!("http://localhost:{port}"),
    ] {
        let (st, v) = post(&o);
        assert_eq!(st, 200, "{o}: {v}");
        assert!(v["session"].is_string(), "{v}");
    }
}

#[test]
fn json_as_text_plain_is_refused() {
    let (st, v) = request(
        &format!(
            "POST /api/sessions HTTP/1.1\r\n{}\r\nContent-Type: application/json",
            host()
        ),
        b"{}",
    );
    assert_eq!(st, 200, "{v}");
    let s = v["session"].as_str().unwrap().to_string();
    let world = format!("POST /api/sessions/{s}/images/world HTTP/1.1\r\n{}", host());
    for ct in [
        "text/plain",
        "text/plain;charset=UTF-8",
        "application/x-www-form-urlencoded",
        "multipart/form-data; boundary=x",
    ] {
        let (st, v) = request(&format!("{world}\r\nContent-Type: {ct}"), br#"{"seed": 0}"#);
        assert_eq!(st, 415, "{ct}: {v}");
        let e = error_of(&v);
        assert!(e.contains("Content-Type") && e.contains(ct), "{e}");
    }
    let (st, v) = request(&world, br#"{"seed": 0}"#);
    assert_eq!(st, 415, "no content type: {v}");
    assert!(error_of(&v).contains("none"), "{v}");
    let (st, v) = request(
        &format!("{world}\r\nContent-Type: application/json; charset=utf-8"),
        br#"{"seed": 0}"#,
    );
    assert_eq!(st, 200, "{v}");
    // The page's uploads: the bytes as application/octet-stream.
    let png = std::fs::read(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/bev/campus_a.png"),
    )
    .unwrap();
    let (st, v) = request(
        &format!(
            "POST /api/sessions/{s}/images HTTP/1.1\r\n{}\r\nContent-Type: application/octet-stream",
            host()
        ),
        &png,
    );
    assert_eq!(st, 200, "{v}");
}

/// Reads from `s` until the server closes it; panics if it is still open after `limit`.
fn closed_within(mut s: TcpStream, limit: Duration, what: &str) -> Vec<u8> {
    let t = Instant::now();
    s.set_read_timeout(Some(limit)).unwrap();
    let mut out = Vec::new();
    match s.read_to_end(&mut out) {
        Ok(_) => {}
        Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset => {}
        Err(e) => panic!(
            "{what}: still open after {:.1} s ({e})",
            t.elapsed().as_secs_f64()
        ),
    }
    assert!(
        t.elapsed() < limit,
        "{what}: closed after {:.1} s",
        t.elapsed().as_secs_f64()
    );
    out
}

#[test]
fn a_stalled_client_is_cut_off_and_others_are_answered() {
    let connect = || TcpStream::connect(addr()).unwrap();
    // Half a header, then nothing; and a connection that never sends a byte.
    let mut half = connect();
    half.write_all(format!("GET /api/info HTTP/1.1\r\n{}\r\nAcc", host()).as_bytes())
        .unwrap();
    let idle = connect();
    // Headers in full, a body that stops halfway.
    let mut body = connect();
    body.write_all(
        format!(
            "POST /api/sessions HTTP/1.1\r\n{}\r\nContent-Type: application/json\r\nContent-Length: 100\r\n\r\n{{\"a\":",
            host()
        )
        .as_bytes(),
    )
    .unwrap();
    // Meanwhile the others are answered.
    let (st, v) = request(&format!("GET /api/info HTTP/1.1\r\n{}", host()), b"");
    assert_eq!(st, 200, "{v}");

    closed_within(half, HEADER_TIMEOUT + MARGIN, "half a header");
    closed_within(idle, HEADER_TIMEOUT + MARGIN, "no request at all");
    let out = closed_within(body, BODY_TIMEOUT + MARGIN, "half a body");
    let text = String::from_utf8_lossy(&out);
    assert!(text.starts_with("HTTP/1.1 408"), "{text}");
    assert!(text.contains("did not arrive within"), "{text}");

    let (st, v) = request(&format!("GET /api/info HTTP/1.1\r\n{}", host()), b"");
    assert_eq!(st, 200, "after the stalled clients: {v}");
}
