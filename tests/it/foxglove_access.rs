//! `rodshape run --foxglove` (the real binary, on loopback) lets in what the viewer lets
//! in and nothing else, and lives through what ends a listener:
//! - a handshake naming another Host (what a DNS-rebinding page sends), or from a browser
//!   page of another origin, is refused with 403; a client sending no Origin (not a
//!   browser), the Foxglove app's origin and `--foxglove-allow-origin`'s get the stream;
//! - 1100 idle connections under `ulimit -n 1024`, and a flood past the descriptors a
//!   run may open (its limit lowered to five more than it has open), leave the server
//!   serving: a failed accept is logged, counted in the summary and retried.

use std::io::{Read, Write};
use std::net::{SocketAddr, TcpStream};
use std::process::{Child, Command};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::common;

/// A daemon with `--foxglove 127.0.0.1:0`, its stderr read on a thread.
struct Run {
    child: Child,
    address: SocketAddr,
    said: Arc<Mutex<String>>,
    reader: Option<JoinHandle<()>>,
    /// When its address was said.
    started: Instant,
}

impl Run {
    /// Starts the daemon with these arguments besides `--foxglove`; with `fds`, under
    /// `ulimit -n fds`.
    fn start(extra: &[&str], fds: Option<u32>) -> Self {
        let bin = env!("CARGO_BIN_EXE_rodshape");
        let mut args = vec!["run", "--scheme", "rk4", "--segments", "8", "--duration", "120"];
        args.extend(["--format", "none", "--stats-every", "0", "--foxglove", "127.0.0.1:0"]);
        args.extend(extra);
        let mut command = match fds {
            Some(n) => {
                let mut c = Command::new("sh");
                c.arg("-c").arg(format!("ulimit -n {n} && exec \"$0\" \"$@\"")).arg(bin);
                c
            }
            None => Command::new(bin),
        };
        command.args(&args);
        let (mut child, mut stderr, rest, said) = common::spawn_until(&mut command, "Foxglove WebSocket on ws://");
        let Some(address) = rest.split([' ', '\n']).next().and_then(|a| a.parse().ok()) else {
            let _ = child.kill();
            let _ = child.wait();
            panic!("no Foxglove address said: {said}");
        };
        let said = Arc::new(Mutex::new(said));
        let reader = {
            let said = Arc::clone(&said);
            std::thread::spawn(move || {
                let mut rest = String::new();
                let _ = stderr.read_to_string(&mut rest);
                said.lock().unwrap().push_str(&rest);
            })
        };
        Self {
            child,
            address,
            said,
            reader: Some(reader),
            started: Instant::now(),
        }
    }

    /// Ends the run as Ctrl-C does (SIGTERM); its exit status and all it said.
    fn end(mut self) -> (bool, String) {
        // A run stopped before its sensor delivered a sample ends with exit code 2
        // (docs/deploying.md), not cleanly: let the simulated sensor deliver first (it does
        // within milliseconds; a second is the margin for a loaded machine).
        let up = self.started.elapsed();
        std::thread::sleep(Duration::from_secs(1).saturating_sub(up));
        assert_eq!(unsafe { libc::kill(self.child.id() as libc::pid_t, libc::SIGTERM) }, 0);
        let status = self.child.wait().unwrap();
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
        let said = self.said.lock().unwrap().clone();
        (status.success(), said)
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A Foxglove handshake by hand with this Host and Origin: the status (0: no HTTP
/// response), and for 101 whether the server's info followed.
fn handshake(address: SocketAddr, host: &str, origin: Option<&str>) -> (u16, bool) {
    let mut s = TcpStream::connect(address).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    let mut head = format!(
        "GET / HTTP/1.1\r\nHost: {host}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n\
         Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n\
         Sec-WebSocket-Protocol: foxglove.sdk.v1\r\n"
    );
    if let Some(o) = origin {
        head += &format!("Origin: {o}\r\n");
    }
    s.write_all(format!("{head}\r\n").as_bytes()).unwrap();
    let mut data = Vec::new();
    let mut buf = [0u8; 4096];
    let deadline = Instant::now() + Duration::from_secs(20);
    while Instant::now() < deadline {
        let status = std::str::from_utf8(data.get(9..12).unwrap_or_default())
            .ok()
            .and_then(|t| t.parse::<u16>().ok());
        match status {
            // The server's frames are not masked: the JSON of serverInfo is there as it is.
            Some(101) if data.windows(10).any(|w| w == b"serverInfo") => return (101, true),
            Some(s) if s != 101 && data.windows(4).any(|w| w == b"\r\n\r\n") => return (s, false),
            _ => {}
        }
        match s.read(&mut buf) {
            Ok(0) | Err(_) => break,
            Ok(n) => data.extend_from_slice(&buf[..n]),
        }
    }
    // 0: no HTTP response.
    let status = std::str::from_utf8(data.get(9..12).unwrap_or_default())
        .ok()
        .and_then(|t| t.parse().ok())
        .unwrap_or(0);
    (status, false)
}

/// Tries a native handshake until it gets the stream or `within` has passed.
fn served_within(address: SocketAddr, within: Duration) -> Result<(), String> {
    let t0 = Instant::now();
    let mut last = String::new();
    while t0.elapsed() < within {
        match TcpStream::connect_timeout(&address, Duration::from_secs(2)) {
            Ok(_) => match handshake(address, &address.to_string(), None) {
                (101, true) => return Ok(()),
                other => last = format!("{other:?}"),
            },
            Err(e) => last = e.to_string(),
        }
        std::thread::sleep(Duration::from_millis(200));
    }
    Err(last)
}

#[test]
fn only_native_clients_and_the_foxglove_apps_origins_are_let_in() {
    let run = Run::start(&[], None);
    let a = run.address;
    let port = a.port();
    let own = a.to_string();
    let rebound = format!("evil.example:{port}");
    for (host, origin) in [
        (rebound.as_str(), Some("http://evil.example")),
        (rebound.as_str(), Some(format!("http://evil.example:{port}").as_str())),
        (rebound.as_str(), None),
        (own.as_str(), Some("http://evil.example")),
        (own.as_str(), Some(format!("http://{own}").as_str())),
        (own.as_str(), Some("null")),
        (own.as_str(), Some("https://app.foxglove.dev.evil.example")),
    ] {
        assert_eq!(
            handshake(a, host, origin),
            (403, false),
            "Host {host}, Origin {origin:?}"
        );
    }
    let localhost = format!("localhost:{port}");
    for (host, origin) in [
        (own.as_str(), None),
        (localhost.as_str(), None),
        (own.as_str(), Some("https://app.foxglove.dev")),
    ] {
        assert_eq!(
            handshake(a, host, origin),
            (101, true),
            "Host {host}, Origin {origin:?}"
        );
    }
    // Not named: another origin of this machine.
    assert_eq!(handshake(a, &own, Some("http://lab-pc.local:3000")), (403, false));
    let (ok, said) = run.end();
    assert!(ok, "{said}");
    assert!(
        said.contains("Foxglove connections: 3 served, 8 refused"),
        "the summary counts what was let in: {said}"
    );
}

#[test]
fn an_origin_given_is_let_in() {
    let run = Run::start(&["--foxglove-allow-origin", "http://Lab-PC.local:3000/"], None);
    let (a, own) = (run.address, run.address.to_string());
    assert_eq!(handshake(a, &own, Some("http://lab-pc.local:3000")), (101, true));
    assert_eq!(handshake(a, &own, Some("http://lab-pc.local:3001")), (403, false));
    let (ok, said) = run.end();
    assert!(ok, "{said}");
}

#[test]
fn a_bad_allowed_origin_is_refused_at_start() {
    let out = Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args([
            "run",
            "--duration",
            "0.2",
            "--format",
            "none",
            "--foxglove",
            "127.0.0.1:0",
        ])
        .args(["--foxglove-allow-origin", "*"])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    assert!(
        stderr.contains("--foxglove-allow-origin") && stderr.contains("\"*\""),
        "{stderr}"
    );
}

/// Raises this process's own descriptor limit to what the test needs.
fn allow_fds(n: u64) {
    let mut l = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    assert_eq!(unsafe { libc::getrlimit(libc::RLIMIT_NOFILE, &mut l) }, 0);
    if l.rlim_cur < n && l.rlim_max >= n {
        l.rlim_cur = n;
        assert_eq!(unsafe { libc::setrlimit(libc::RLIMIT_NOFILE, &l) }, 0);
    }
}

/// `n` connections opened (as many as connect within a second each) and held for `hold`.
fn idle_connections(address: SocketAddr, n: usize, hold: Duration) -> usize {
    let held: Vec<TcpStream> = (0..n)
        .filter_map(|_| TcpStream::connect_timeout(&address, Duration::from_secs(1)).ok())
        .collect();
    std::thread::sleep(hold);
    held.len()
}

#[test]
fn idle_connections_past_the_descriptor_limit_leave_it_serving() {
    allow_fds(4096);
    let run = Run::start(&[], Some(1024));
    let opened = idle_connections(run.address, 1100, Duration::from_secs(5));
    assert!(opened > 0);
    let served = served_within(run.address, Duration::from_secs(30));
    let (ok, said) = run.end();
    assert!(
        served.is_ok(),
        "not served after {opened} idle connections: {served:?}; {said}"
    );
    assert!(ok, "{said}");
    assert!(said.contains("Foxglove connections: 1 served"), "{said}");
}

/// Limits the daemon to the descriptors it has open once running (the same count twice,
/// half a second apart) and `spare` more.
fn few_fds(run: &Run, spare: u64) {
    let pid = run.child.id() as libc::pid_t;
    let count = || std::fs::read_dir(format!("/proc/{pid}/fd")).unwrap().count() as u64;
    let mut open = count();
    let t0 = Instant::now();
    loop {
        std::thread::sleep(Duration::from_millis(500));
        let now = count();
        if now == open || t0.elapsed() > Duration::from_secs(20) {
            break;
        }
        open = now;
    }
    let l = libc::rlimit {
        rlim_cur: open + spare,
        rlim_max: open + spare,
    };
    // SAFETY: a valid rlimit for a child of this process; the old value is not asked for.
    assert_eq!(
        unsafe { libc::prlimit(pid, libc::RLIMIT_NOFILE, &l, std::ptr::null_mut()) },
        0
    );
}

#[test]
fn a_failed_accept_is_logged_counted_and_retried() {
    allow_fds(4096);
    // Five descriptors to spare: the front's incomplete requests from one address (up to
    // 8) exhaust them; a client needs three (the front's, the splice's, the SDK's).
    let run = Run::start(&[], None);
    few_fds(&run, 5);
    let opened = idle_connections(run.address, 40, Duration::from_secs(2));
    assert!(opened > 0);
    let served = served_within(run.address, Duration::from_secs(30));
    let (ok, said) = run.end();
    assert!(
        served.is_ok(),
        "not served after {opened} idle connections: {served:?}; {said}"
    );
    assert!(ok, "{said}");
    assert!(
        said.contains("cannot accept a connection on"),
        "the failure is logged: {said}"
    );
    assert!(said.contains("failed accepts (retried)"), "and counted: {said}");
}
