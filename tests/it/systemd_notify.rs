//! systemd's notifications (a `Type=notify` unit) on a real Unix datagram socket in the
//! test, as `NOTIFY_SOCKET`: the binary says READY=1 once it estimates, STATUS= with its
//! status line, WATCHDOG=1 at the loop's pace with `WATCHDOG_USEC` set, and STOPPING=1 on
//! the way out; and a loop stalled on purpose (the daemon's `after_estimate` hook, in
//! process) pings no more until it moves again.

use std::os::unix::net::UnixDatagram;
use std::path::Path;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use rodshape::Scheme;
use rodshape::daemon::notify::Notifier;
use rodshape::daemon::source::SimSource;
use rodshape::daemon::{Daemon, DaemonConfig, Hooks};
use rodshape::scene::Scene;

use crate::common::{ScratchDir, rodshape};

/// The notifications received on `socket` until `done` says so, each with when it came.
fn listen(socket: UnixDatagram, done: Arc<AtomicBool>) -> std::thread::JoinHandle<Vec<(Instant, String)>> {
    socket.set_read_timeout(Some(Duration::from_millis(20))).unwrap();
    std::thread::spawn(move || {
        let mut got = Vec::new();
        let mut buf = vec![0u8; 4096];
        loop {
            match socket.recv(&mut buf) {
                Ok(n) => got.push((Instant::now(), String::from_utf8_lossy(&buf[..n]).into_owned())),
                Err(_) if done.load(Ordering::Acquire) => return got,
                Err(_) => {}
            }
        }
    })
}

/// The times of the WATCHDOG=1 pings.
fn pings(got: &[(Instant, String)]) -> Vec<Instant> {
    got.iter().filter(|(_, m)| m == "WATCHDOG=1").map(|(t, _)| *t).collect()
}

#[test]
fn the_daemon_tells_systemd_it_is_ready_its_status_and_pings_its_watchdog() {
    let dir = ScratchDir::new("notify-binary");
    for address in [
        dir.join("notify.sock").display().to_string(),
        format!("@rodshape-test-{}", std::process::id()),
    ] {
        let socket = match address.strip_prefix('@') {
            Some(name) => {
                use std::os::linux::net::SocketAddrExt;
                let at = std::os::unix::net::SocketAddr::from_abstract_name(name).unwrap();
                UnixDatagram::bind_addr(&at).unwrap()
            }
            None => UnixDatagram::bind(&address).unwrap(),
        };
        let done = Arc::new(AtomicBool::new(false));
        let listener = listen(socket, Arc::clone(&done));
        let o = rodshape()
            .args([
                "run",
                "--duration=6",
                "--stats-every=0.25",
                "--scheme=rk4",
                "--segments=8",
                "--format=none",
            ])
            .env("NOTIFY_SOCKET", &address)
            .env("WATCHDOG_USEC", "2000000")
            .output()
            .unwrap();
        std::thread::sleep(Duration::from_millis(100));
        done.store(true, Ordering::Release);
        let got = listener.join().unwrap();
        let stderr = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{stderr}");
        let messages: Vec<&str> = got.iter().map(|(_, m)| m.as_str()).collect();
        // Ready once, after the status of the start (planning, opening the sensor).
        let ready: Vec<usize> = (0..got.len())
            .filter(|&i| messages[i].starts_with("READY=1\n"))
            .collect();
        assert_eq!(ready.len(), 1, "{messages:#?}");
        assert!(
            messages[..ready[0]].iter().any(|m| m.starts_with("STATUS=opening the")),
            "{messages:#?}"
        );
        assert!(
            messages[ready[0]].contains("STATUS=") && messages[ready[0]].contains("-> rk4/8"),
            "{messages:#?}"
        );
        // The status line, several times (every 0.25 s of a 6 s run).
        let statuses = messages
            .iter()
            .filter(|m| m.starts_with("STATUS=") && m.contains(" Hz | tip ["))
            .count();
        assert!(statuses >= 4, "{messages:#?}");
        // The watchdog: every half interval (1 s) while the loop moves, never a gap of the
        // interval (2 s) itself, systemd's limit (the interval is long so that a loaded
        // machine's scheduling cannot make the test fail; the ping's pace is what is tested).
        let pings = pings(&got);
        assert!(pings.len() >= 3, "{} pings: {messages:#?}", pings.len());
        let gaps: Vec<Duration> = pings.windows(2).map(|w| w[1] - w[0]).collect();
        assert!(
            gaps.iter().all(|g| *g >= Duration::from_millis(950)),
            "pings too close: {gaps:?}"
        );
        assert!(
            gaps.iter().all(|g| *g < Duration::from_secs(2)),
            "a gap of the watchdog's interval: {gaps:?}"
        );
        // Stopping last.
        assert!(messages.last().unwrap().starts_with("STOPPING=1"), "{messages:#?}");
    }
}

/// When the stall began and ended (set by the hook).
static STALL: Mutex<Option<(Instant, Option<Instant>)>> = Mutex::new(None);
/// The sample the loop stalls at.
const STALL_AT: u64 = 400;
/// How long it stalls.
const STALL_FOR: Duration = Duration::from_millis(1500);

fn stall_once(seq: u64) {
    if seq == STALL_AT {
        let start = Instant::now();
        *STALL.lock().unwrap() = Some((start, None));
        std::thread::sleep(STALL_FOR);
        *STALL.lock().unwrap() = Some((start, Some(Instant::now())));
    }
}

#[test]
fn a_stalled_loop_stops_the_watchdogs_pings() {
    let dir = ScratchDir::new("notify-stall");
    let path = dir.join("notify.sock");
    let socket = UnixDatagram::bind(&path).unwrap();
    let done = Arc::new(AtomicBool::new(false));
    let listener = listen(socket, Arc::clone(&done));
    let scene_file = Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes/bota-sine.toml");
    let scene = Scene::from_file(&scene_file).unwrap();
    let rod = scene.rod.clone();
    let source = SimSource::new(scene, "bota-sine".into()).unwrap();
    let interval = Duration::from_millis(200);
    let notifier = Notifier::new(path.to_str().unwrap(), Some(interval)).unwrap();
    let config = DaemonConfig {
        duration: Some(Duration::from_secs(3)),
        ..DaemonConfig::pinned(Scheme::Rk4, 8, 1e6)
    };
    let summary = Daemon::new(config)
        .with_notify(Some(notifier))
        .with_hooks(Hooks {
            after_estimate: Some(stall_once),
            ..Hooks::default()
        })
        .run(&rod, Box::new(source), Arc::new(AtomicBool::new(false)))
        .unwrap();
    std::thread::sleep(Duration::from_millis(50));
    done.store(true, Ordering::Release);
    let got = listener.join().unwrap();
    let (start, end) = STALL.lock().unwrap().expect("the loop reached the stall");
    let end = end.expect("the stall ended");
    assert!(summary.estimated > STALL_AT, "{summary}");
    let pings = pings(&got);
    let before = pings.iter().filter(|t| **t < start).count();
    let after = pings.iter().filter(|t| **t > end).count();
    // At most one ping after the stall began (for progress made just before it), within
    // half an interval and the reporter's tick; then none until the loop moves again.
    let quiet_from = start + interval / 2 + Duration::from_millis(60);
    let during: Vec<Duration> = pings
        .iter()
        .filter(|t| **t > quiet_from && **t < end)
        .map(|t| *t - start)
        .collect();
    assert!(before >= 2, "{before} pings before the stall: {got:#?}");
    assert!(
        during.is_empty(),
        "pings while the loop was stalled, after its start by {during:?}"
    );
    assert!(after >= 2, "{after} pings after the stall: the loop moved again");
}
