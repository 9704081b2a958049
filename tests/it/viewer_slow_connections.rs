//! Slow connections cannot deny the viewer: a request must be complete within a
//! few seconds (else the viewer answers 408 and closes it), a client holds only a
//! few incomplete requests at once (its oldest is closed for a new one), and none
//! of that takes a thread from the browsers served. Here 16 connections sending
//! their request one byte a second, and a flood of idle ones, are held while a
//! browser loads the page and gets frames over the WebSocket.

use crate::viewer_support;

use std::io::{ErrorKind, Read, Write};
use std::net::TcpStream;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use rodshape::viewer::MAX_PENDING_PER_CLIENT;
use viewer_support::{Fed, frames, get, websocket};

/// What the viewer did with a connection that never finished its request.
fn ending(mut s: TcpStream) -> String {
    s.set_read_timeout(Some(Duration::from_secs(60))).unwrap();
    let mut data = Vec::new();
    match s.read_to_end(&mut data) {
        Ok(_) => String::from_utf8_lossy(&data).into_owned(),
        Err(e) if e.kind() == ErrorKind::ConnectionReset => format!("reset after {:?}", String::from_utf8_lossy(&data)),
        Err(e) => panic!("the viewer kept a slow connection open: {e}"),
    }
}

#[test]
fn sixteen_slow_connections_deny_neither_the_page_nor_the_stream() {
    let fed = Fed::start();
    let a = fed.address();
    let request = format!(
        "GET / HTTP/1.1\r\nHost: {a}\r\nUser-Agent: {}\r\n\r\n",
        "slow".repeat(16)
    );
    let slow: Vec<TcpStream> = (0..16).map(|_| TcpStream::connect(a).unwrap()).collect();
    let writers: Vec<TcpStream> = slow.iter().map(|s| s.try_clone().unwrap()).collect();
    let stop = Arc::new(AtomicBool::new(false));
    let dripper = {
        let (stop, request) = (Arc::clone(&stop), request.clone());
        std::thread::spawn(move || {
            let mut writers = writers;
            for &byte in request.as_bytes() {
                if stop.load(Ordering::Acquire) {
                    break;
                }
                for w in &mut writers {
                    // A write fails once the viewer has closed the connection.
                    let _ = w.write_all(&[byte]);
                }
                std::thread::sleep(Duration::from_secs(1));
            }
        })
    };
    let t0 = Instant::now();
    // The slow requests are under way: the page loads and the stream flows.
    std::thread::sleep(Duration::from_millis(1500));
    let page = get(a, "/", &[&format!("Host: {a}")]);
    assert_eq!(page.status, 200, "{page:?}");
    assert!(page.text.contains("<canvas"));
    let mut ws = websocket(a, "/ws", Some(&format!("http://{a}"))).expect("the WebSocket opens");
    let seqs = frames(&mut ws, 10);
    assert!(seqs.windows(2).all(|w| w[0] < w[1]), "{seqs:?}");
    let served = t0.elapsed();

    // Each slow connection is closed long before its request could end: timed out
    // (408), or, past the few a client may hold, closed for a newer one (503).
    for s in slow {
        let end = ending(s);
        assert!(
            end.is_empty()
                || end.contains("408 Request Timeout")
                || end.contains("closed for a newer connection")
                || end.starts_with("reset"),
            "a slow request was answered {end:?}"
        );
    }
    let closed = t0.elapsed();
    stop.store(true, Ordering::Release);
    dripper.join().unwrap();
    assert!(
        closed < Duration::from_secs(request.len() as u64 / 2),
        "the slow connections were not timed out: closed after {closed:?}"
    );
    let counts = fed.viewer.counts();
    assert_eq!(
        counts.timed_out + counts.evicted,
        16,
        "every slow connection accounted for: {counts:?}"
    );
    assert!(counts.timed_out >= 1, "{counts:?}");
    assert!(counts.evicted as usize >= 16 - MAX_PENDING_PER_CLIENT, "{counts:?}");
    assert_eq!((counts.pages, counts.streams, counts.busy), (1, 1, 0), "{counts:?}");
    eprintln!("page and 10 frames after {served:?}; slow connections closed after {closed:?}");
}

#[test]
fn a_flood_of_idle_connections_from_one_client_denies_nothing() {
    let fed = Fed::start();
    let a = fed.address();
    let idle: Vec<TcpStream> = (0..100).map(|_| TcpStream::connect(a).unwrap()).collect();
    for round in 0..3 {
        let page = get(a, "/", &[&format!("Host: {a}")]);
        assert_eq!(page.status, 200, "round {round}: {page:?}");
        let mut ws = websocket(a, "/ws", None).expect("the WebSocket opens");
        frames(&mut ws, 3);
    }
    // The viewer closed (most of) them: a client holds only a few incomplete requests.
    let t0 = Instant::now();
    let open = loop {
        let open = idle
            .iter()
            .filter(|s| {
                s.set_nonblocking(true).unwrap();
                let mut b = [0u8; 64];
                matches!((&**s).read(&mut b), Err(e) if e.kind() == ErrorKind::WouldBlock)
            })
            .count();
        if open <= MAX_PENDING_PER_CLIENT || t0.elapsed() > Duration::from_secs(30) {
            break open;
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    assert!(
        open <= MAX_PENDING_PER_CLIENT,
        "{open} of 100 idle connections are still open"
    );
    let counts = fed.viewer.counts();
    assert!(counts.evicted as usize >= 100 - MAX_PENDING_PER_CLIENT, "{counts:?}");
    assert_eq!((counts.pages, counts.streams, counts.busy), (3, 3, 0), "{counts:?}");
}
