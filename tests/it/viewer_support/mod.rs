//! A viewer fed with estimates, and real clients for it (raw HTTP over a TCP
//! socket on loopback, and tungstenite's WebSocket client), for the viewer's
//! access tests.
#![allow(dead_code)]

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use glam::DVec3;
use rodshape::output::ShapeRecord;
use rodshape::viewer::{Viewer, ViewerInfo};
use tungstenite::client::IntoClientRequest;
use tungstenite::http::HeaderValue;
use tungstenite::{Message, WebSocket};

/// Points of each estimate offered.
pub const POINTS: usize = 9;

/// A viewer on 127.0.0.1 with a thread offering it an estimate every 10 ms.
pub struct Fed {
    pub viewer: Viewer,
    stop: Arc<AtomicBool>,
    feeder: Option<JoinHandle<()>>,
}

impl Fed {
    pub fn start() -> Self {
        let info = ViewerInfo {
            rod_length: 1.0,
            source: "test".into(),
            budget_ns: 1e5,
        };
        let mut viewer = Viewer::start("127.0.0.1:0", info, POINTS).unwrap();
        let mut tap = viewer.take_tap().unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let feeder = {
            let stop = Arc::clone(&stop);
            std::thread::spawn(move || {
                let mut e = ShapeRecord::with_capacity(POINTS);
                e.positions
                    .extend((0..POINTS).map(|i| DVec3::new(0.0, 0.0, i as f64 / (POINTS - 1) as f64)));
                let t0 = Instant::now();
                let mut seq = 0;
                while !stop.load(Ordering::Acquire) {
                    e.sample.sequence = seq;
                    e.sample.host_time = t0 + Duration::from_millis(20 * seq);
                    tap.offer(&e, None, 0);
                    seq += 1;
                    std::thread::sleep(Duration::from_millis(10));
                }
            })
        };
        Self {
            viewer,
            stop,
            feeder: Some(feeder),
        }
    }

    pub fn address(&self) -> SocketAddr {
        self.viewer.address()
    }
}

impl Drop for Fed {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
        if let Some(f) = self.feeder.take() {
            let _ = f.join();
        }
    }
}

/// A response: its status and the whole text (head and body).
#[derive(Debug)]
pub struct Response {
    pub status: u16,
    pub text: String,
}

/// Sends `head` as is and reads the response: to the end of the connection, or,
/// for `101 Switching Protocols`, to the end of its head.
pub fn raw(address: SocketAddr, head: &str) -> Response {
    let mut s = TcpStream::connect(address).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    s.write_all(head.as_bytes()).unwrap();
    let mut data = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        if data.starts_with(b"HTTP/1.1 101") && data.windows(4).any(|w| w == b"\r\n\r\n") {
            break;
        }
        match s.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => data.extend_from_slice(&buf[..n]),
            // A server that closes with the request unread resets the connection.
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionReset && !data.is_empty() => break,
            Err(e) => panic!(
                "reading the response to {head:?}: {e} (got {:?})",
                String::from_utf8_lossy(&data)
            ),
        }
    }
    let text = String::from_utf8_lossy(&data).into_owned();
    let status = text
        .strip_prefix("HTTP/1.1 ")
        .and_then(|t| t.get(..3))
        .and_then(|t| t.parse().ok())
        .unwrap_or_else(|| panic!("not an HTTP response to {head:?}: {text:?}"));
    Response { status, text }
}

/// A GET of `path` with these header lines (each `Name: value`).
pub fn get(address: SocketAddr, path: &str, headers: &[&str]) -> Response {
    let mut head = format!("GET {path} HTTP/1.1\r\n");
    for h in headers {
        head.push_str(h);
        head.push_str("\r\n");
    }
    head.push_str("Connection: close\r\n\r\n");
    raw(address, &head)
}

/// The header lines of a WebSocket upgrade (without Host and Origin).
pub const UPGRADE: [&str; 4] = [
    "Upgrade: websocket",
    "Connection: Upgrade",
    "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==",
    "Sec-WebSocket-Version: 13",
];

/// A WebSocket upgrade of `path` by hand, with this Host and Origin (each left out when `None`).
pub fn upgrade(address: SocketAddr, path: &str, host: Option<&str>, origin: Option<&str>) -> Response {
    let mut head = format!("GET {path} HTTP/1.1\r\n");
    if let Some(h) = host {
        head.push_str(&format!("Host: {h}\r\n"));
    }
    if let Some(o) = origin {
        head.push_str(&format!("Origin: {o}\r\n"));
    }
    for h in UPGRADE {
        head.push_str(h);
        head.push_str("\r\n");
    }
    head.push_str("\r\n");
    raw(address, &head)
}

/// A WebSocket opened by tungstenite's client on `ws://{address}{path}` (which sends
/// `Host: {address}`), with this Origin; the HTTP status when it is refused.
pub fn websocket(address: SocketAddr, path: &str, origin: Option<&str>) -> Result<WebSocket<TcpStream>, u16> {
    let mut request = format!("ws://{address}{path}").into_client_request().unwrap();
    if let Some(o) = origin {
        request
            .headers_mut()
            .insert("Origin", HeaderValue::from_str(o).unwrap());
    }
    let stream = TcpStream::connect(address).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    match tungstenite::client(request, stream) {
        Ok((ws, _)) => Ok(ws),
        Err(tungstenite::HandshakeError::Failure(tungstenite::Error::Http(response))) => {
            Err(response.status().as_u16())
        }
        Err(e) => panic!("WebSocket handshake on {address}{path}: {e}"),
    }
}

/// Reads the hello and then `n` frames; their seqs.
pub fn frames(ws: &mut WebSocket<TcpStream>, n: usize) -> Vec<u64> {
    let mut hello = false;
    let mut seqs = Vec::new();
    while seqs.len() < n {
        let m = ws.read().expect("a message from the viewer");
        let Message::Text(t) = m else { continue };
        let v: serde_json::Value = serde_json::from_str(t.as_str()).unwrap();
        match v["type"].as_str() {
            Some("hello") => hello = true,
            Some("frame") => {
                assert!(hello, "a frame before the hello");
                seqs.push(v["seq"].as_u64().unwrap());
            }
            _ => panic!("unexpected message {v}"),
        }
    }
    seqs
}
