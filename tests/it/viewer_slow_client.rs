//! The viewer off the real-time path: a browser that connects and never reads
//! neither stops the publisher's offers nor starves another browser, which keeps
//! getting the newest frames (older ones are skipped, not queued).

use std::io::{Read, Write};
use std::net::TcpStream;
use std::time::{Duration, Instant};

use glam::DVec3;
use rodshape::output::ShapeRecord;
use rodshape::viewer::{Viewer, ViewerInfo};
use tungstenite::Message;

/// Points per frame: large frames, so that a browser that never reads fills its socket.
const POINTS: usize = 4001;

#[test]
fn a_stalled_browser_delays_neither_the_publisher_nor_other_browsers() {
    let info = ViewerInfo {
        rod_length: 1.0,
        source: "test".into(),
        budget_ns: 1e5,
    };
    let mut viewer = Viewer::start("127.0.0.1:0", info, POINTS).unwrap();
    let mut tap = viewer.take_tap().unwrap();
    let address = viewer.address();

    // A browser that upgrades to the WebSocket and then never reads.
    let mut stalled = TcpStream::connect(address).unwrap();
    write!(
        stalled,
        "GET /ws HTTP/1.1\r\nHost: {address}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\r\n"
    )
    .unwrap();
    let mut head = [0u8; 12];
    stalled.read_exact(&mut head).unwrap();
    assert_eq!(&head, b"HTTP/1.1 101");

    // A browser that reads, in its own thread.
    let (tx, rx) = std::sync::mpsc::channel::<u64>();
    let reader = std::thread::spawn(move || {
        let stream = TcpStream::connect(address).unwrap();
        stream.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        let (mut ws, _) = tungstenite::client(format!("ws://{address}/ws"), stream).unwrap();
        while let Ok(m) = ws.read() {
            if let Message::Text(t) = m {
                let v: serde_json::Value = serde_json::from_str(t.as_str()).unwrap();
                if v["type"] == "frame" && tx.send(v["seq"].as_u64().unwrap()).is_err() {
                    break;
                }
            }
        }
    });

    let mut e = ShapeRecord::with_capacity(POINTS);
    e.positions
        .extend((0..POINTS).map(|i| DVec3::new(i as f64 / POINTS as f64, 0.1, 0.2)));
    let t0 = Instant::now();
    let mut offered = 0u64;
    let mut received = Vec::new();
    // Offers at 60 Hz of sample time as fast as the loop goes, for a while of wall time.
    while t0.elapsed() < Duration::from_secs(3) {
        e.sample.sequence = offered;
        e.sample.host_time = t0 + Duration::from_millis(20 * offered);
        // Every 20 ms of sample time: what the daemon's 60 Hz decimation lets through.
        tap.offer(&e, None, 0);
        offered += 1;
        received.extend(rx.try_iter());
        std::thread::sleep(Duration::from_millis(2));
    }
    let last_offered = offered - 1;
    // The reading browser keeps up with the newest frames.
    let t1 = Instant::now();
    while received.last() != Some(&last_offered) && t1.elapsed() < Duration::from_secs(5) {
        if let Ok(seq) = rx.recv_timeout(Duration::from_millis(100)) {
            received.push(seq);
        }
    }
    assert!(
        received.len() > 50,
        "{} frames reached the reading browser of {offered} offered",
        received.len()
    );
    assert_eq!(received.last(), Some(&last_offered), "the newest frame arrives");
    assert!(received.windows(2).all(|w| w[0] < w[1]), "frames in order, none twice");
    drop(rx);
    drop(stalled);
    drop(viewer);
    let _ = reader.join();
}
