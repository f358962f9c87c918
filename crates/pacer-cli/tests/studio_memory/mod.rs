//! `pacer studio` under the hostile upload sequence, in a memory bound: one 8192 x 4096 PNG
//! (a few hundred KB) uploaded 16 times into one session, and its costmap asked for, with the
//! server's address space limited (`ulimit -v`, 3 GiB). The server forgets the least recently
//! used images to stay within its byte budget, refuses to cost a BEV above 2048 x 1024, still
//! answers afterwards, and its peak resident memory stays under the bound docs/STUDIO.md gives.

use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Command, Stdio};

/// The address-space limit the server runs under, KiB.
const ULIMIT_V_KIB: u64 = 3 << 20;
/// The peak resident memory docs/STUDIO.md promises under this sequence.
const PEAK_RSS_BOUND: u64 = 1 << 30;

/// One HTTP/1.0 request; the status and the body.
fn request(addr: &str, method: &str, path: &str, ctype: &str, body: &[u8]) -> (u16, String) {
    let mut s = TcpStream::connect(addr).unwrap_or_else(|e| panic!("{addr}: {e}"));
    let head = format!(
        "{method} {path} HTTP/1.0\r\nHost: {addr}\r\nContent-Type: {ctype}\r\nContent-Length: {}\r\n\r\n",
        body.len()
    );
    let sent = s
        .write_all(head.as_bytes())
        .and_then(|()| s.write_all(body));
    let mut reply = Vec::new();
    let read = s.read_to_end(&mut reply);
    let text = String::from_utf8_lossy(&reply).into_owned();
    assert!(
        sent.is_ok() && read.is_ok() && text.starts_with("HTTP/1."),
        "{method} {path}: no answer ({sent:?}, {read:?}): {text:.200}"
    );
    let status = text[9..12].parse().unwrap();
    let body = text
        .split_once("\r\n\r\n")
        .map_or("", |(_, b)| b)
        .to_string();
    (status, body)
}

fn peak_rss(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let kib: u64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .expect("VmHWM");
    kib << 10
}

#[test]
fn the_studio_survives_the_hostile_upload_sequence_within_its_memory_bound() {
    let mut png = Vec::new();
    image::RgbImage::from_fn(8192, 4096, |x, y| {
        image::Rgb([(x / 64) as u8, (y / 64) as u8, 90])
    })
    .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
    .unwrap();
    let mut child = Command::new("sh")
        .arg("-c")
        .arg(format!(
            "ulimit -v {ULIMIT_V_KIB} && exec \"$0\" studio --port 0"
        ))
        .arg(env!("CARGO_BIN_EXE_pacer"))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    struct Kill(std::process::Child);
    impl Drop for Kill {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
    let mut line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut line)
        .unwrap();
    let mut child = Kill(child);
    let addr = line
        .split_whitespace()
        .find_map(|w| w.strip_prefix("http://"))
        .unwrap_or_else(|| panic!("no URL printed: {line}"))
        .trim_end_matches('/')
        .to_string();
    let json = "application/json";
    let (code, body) = request(&addr, "POST", "/api/sessions", json, b"{}");
    assert_eq!(code, 200, "{body}");
    let v: serde_json::Value = serde_json::from_str(&body).unwrap();
    let s = format!("/api/sessions/{}", v["session"].as_str().unwrap());
    let mut ids = Vec::new();
    for k in 0..16 {
        let (code, body) = request(
            &addr,
            "POST",
            &format!("{s}/images"),
            "application/octet-stream",
            &png,
        );
        assert_eq!(code, 200, "upload {k}: {body}");
        let v: serde_json::Value = serde_json::from_str(&body).unwrap();
        ids.push(v["id"].as_u64().unwrap());
    }
    let (code, body) = request(&addr, "GET", &format!("{s}/images/{}", ids[0]), json, b"");
    assert_eq!(
        code, 404,
        "the first upload is forgotten to stay in budget: {body:.200}"
    );
    assert!(body.contains("forgotten"), "{body:.300}");
    let last = ids[15];
    let req = serde_json::json!({
        "bev": last,
        "context": {
            "patches": [{"id": "a", "image": last, "crop": [0, 0, 32, 32]},
                        {"id": "b", "image": last, "crop": [4096, 2048, 32, 32]}],
            "pairs": [["a", "b"]],
        },
    });
    let (code, body) = request(
        &addr,
        "POST",
        &format!("{s}/costmap"),
        json,
        req.to_string().as_bytes(),
    );
    assert_eq!(code, 422, "{body:.300}");
    assert!(
        body.contains("8192 x 4096") && body.contains("2048 x 1024"),
        "{body:.300}"
    );
    let (code, body) = request(&addr, "GET", "/api/info", json, b"");
    assert_eq!(code, 200, "the server still answers: {body:.200}");
    let peak = peak_rss(child.0.id());
    eprintln!(
        "studio peak RSS under the hostile sequence: {} MiB",
        peak >> 20
    );
    assert!(
        peak < PEAK_RSS_BOUND,
        "peak RSS {} MiB over the bound of {} MiB",
        peak >> 20,
        PEAK_RSS_BOUND >> 20
    );
    let _ = child.0.kill();
}
