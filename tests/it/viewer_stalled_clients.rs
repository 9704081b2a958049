//! Clients that upgrade to the viewer's stream and never read do not deny the viewer to
//! others (`rodshape run --viewer`, the real binary, on loopback): every client there has
//! the same address, so eight of them fill the per-address limit; a new client takes the
//! place of the one that has read nothing for longest (once that is `STALE_AFTER`), the
//! clients that read keep theirs, and when every place is held by a reader a new client
//! is turned away (503).

use std::io::{BufReader, Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::process::{Child, Command};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use rodshape::viewer::MAX_CLIENTS_PER_ADDRESS;
use tungstenite::Message;

use crate::common;
use crate::viewer_support::{UPGRADE, frames, websocket};

/// `rodshape run --viewer 127.0.0.1:0` and the address it serves.
fn daemon() -> (Child, BufReader<std::process::ChildStderr>, SocketAddr) {
    let mut command = Command::new(env!("CARGO_BIN_EXE_rodshape"));
    command
        .args(["run", "--scheme", "rk4", "--segments", "8", "--duration", "120"])
        .args(["--format", "none", "--stats-every", "0", "--viewer", "127.0.0.1:0"]);
    let (child, stderr, url, _) = common::spawn_until(&mut command, "viewer on http://");
    let address = url.trim().trim_end_matches('/').parse().unwrap();
    (child, stderr, address)
}

/// A client that upgrades and then never reads, with as large a receive buffer as the
/// system gives (so that the viewer's writes to it are long in blocking: what makes it
/// look alive to a server that only notices a full socket).
fn stalled(address: SocketAddr) -> TcpStream {
    use std::os::fd::AsRawFd;
    let mut s = TcpStream::connect(address).unwrap();
    let size: libc::c_int = 64 << 20;
    // SAFETY: a valid socket and a c_int option value of the size given.
    let set = unsafe {
        libc::setsockopt(
            s.as_raw_fd(),
            libc::SOL_SOCKET,
            libc::SO_RCVBUF,
            (&size as *const libc::c_int).cast(),
            std::mem::size_of::<libc::c_int>() as libc::socklen_t,
        )
    };
    assert_eq!(set, 0);
    s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    let mut head = format!("GET /ws HTTP/1.1\r\nHost: {address}\r\n");
    for h in UPGRADE {
        head += h;
        head += "\r\n";
    }
    s.write_all(format!("{head}\r\n").as_bytes()).unwrap();
    let mut status = [0u8; 12];
    s.read_exact(&mut status).unwrap();
    assert_eq!(&status, b"HTTP/1.1 101", "a stalled client is let in first");
    s
}

/// A client that reads every message on its own thread, counting frames, until `stop`.
struct Reader {
    frames: Arc<AtomicU64>,
    failed: Arc<AtomicBool>,
    thread: JoinHandle<()>,
}

fn reader(mut ws: tungstenite::WebSocket<TcpStream>, stop: &Arc<AtomicBool>) -> Reader {
    let (frames, failed, stop) = (
        Arc::new(AtomicU64::new(0)),
        Arc::new(AtomicBool::new(false)),
        Arc::clone(stop),
    );
    let thread = {
        let (frames, failed) = (Arc::clone(&frames), Arc::clone(&failed));
        std::thread::spawn(move || {
            while !stop.load(Ordering::Acquire) {
                match ws.read() {
                    Ok(Message::Text(_)) => {
                        frames.fetch_add(1, Ordering::Relaxed);
                    }
                    Ok(_) => {}
                    Err(_) => {
                        if !stop.load(Ordering::Acquire) {
                            failed.store(true, Ordering::Release);
                        }
                        return;
                    }
                }
            }
        })
    };
    Reader { frames, failed, thread }
}

/// Tries to open a stream until it is let in or `within` has passed; the statuses refused.
fn open_within(address: SocketAddr, within: Duration) -> (Option<tungstenite::WebSocket<TcpStream>>, Vec<u16>) {
    let t0 = Instant::now();
    let mut refused = Vec::new();
    while t0.elapsed() < within {
        match websocket(address, "/ws", None) {
            Ok(ws) => return (Some(ws), refused),
            Err(status) => refused.push(status),
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    (None, refused)
}

#[test]
fn a_client_that_never_reads_gives_its_place_to_a_new_one() {
    let (mut child, mut stderr, a) = daemon();
    let stop = Arc::new(AtomicBool::new(false));
    // One that never reads, then readers up to the per-address limit.
    let _stalled = stalled(a);
    let readers: Vec<Reader> = (1..MAX_CLIENTS_PER_ADDRESS)
        .map(|_| reader(websocket(a, "/ws", None).expect("a reader let in"), &stop))
        .collect();

    let (ws, refused) = open_within(a, Duration::from_secs(30));
    let Some(mut ws) = ws else {
        let _ = child.kill();
        let _ = child.wait();
        panic!(
            "a new client was not let in within 30 s ({} tries refused, e.g. {:?})",
            refused.len(),
            refused.first()
        );
    };
    assert!(refused.iter().all(|&s| s == 503), "{refused:?}");
    let seqs = frames(&mut ws, 3);
    assert!(seqs.windows(2).all(|w| w[0] < w[1]), "{seqs:?}");

    // Every reader kept its place and its frames.
    for r in &readers {
        let before = r.frames.load(Ordering::Relaxed);
        let t0 = Instant::now();
        while r.frames.load(Ordering::Relaxed) <= before && t0.elapsed() < Duration::from_secs(20) {
            std::thread::sleep(Duration::from_millis(50));
        }
        assert!(!r.failed.load(Ordering::Acquire), "a reader lost its stream");
        assert!(
            r.frames.load(Ordering::Relaxed) > before,
            "a reader stopped getting frames"
        );
    }

    // Every place held by a client that reads (the new one reads on its thread too): a
    // newer client is turned away, and nobody is closed for it.
    let newest = reader(ws, &stop);
    assert_eq!(
        websocket(a, "/ws", None).err(),
        Some(503),
        "every place is held by a reader"
    );
    assert!(
        readers
            .iter()
            .chain([&newest])
            .all(|r| !r.failed.load(Ordering::Acquire))
    );

    assert_eq!(unsafe { libc::kill(child.id() as libc::pid_t, libc::SIGTERM) }, 0);
    let mut said = String::new();
    let _ = stderr.read_to_string(&mut said);
    let status = child.wait().unwrap();
    stop.store(true, Ordering::Release);
    for r in readers.into_iter().chain([newest]) {
        let _ = r.thread.join();
    }
    assert!(status.success(), "{said}");
    assert!(
        said.contains("closed 1 streams that read nothing for newer clients"),
        "the summary counts the place taken: {said}"
    );
}
