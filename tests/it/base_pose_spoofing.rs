//! `run --sensor sim:bota-tilt --base-pose udp://...` while another local process sends
//! its own orientation (`{"t":999,"orientation":[0,1,0,0]}`: gravity pointing up in the
//! base frame) to the same port: the daemon hears only the simulator of its run, so no
//! estimate runs under the forged gravity, and the summary counts the forged datagrams as
//! refused, from another sender.

use std::net::UdpSocket;
use std::path::Path;
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use crate::common;

#[test]
fn a_forged_base_pose_from_another_process_is_refused_and_counted() {
    let dir = std::env::temp_dir().join(format!("rodshape-spoof-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let record = dir.join("tilt.jsonl");
    let _ = std::fs::remove_file(&record);
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes/bota-tilt.toml");
    let mut command = Command::new(env!("CARGO_BIN_EXE_rodshape"));
    command
        .args(["run", "--duration", "3", "--format", "none", "--stats-every", "1"])
        .args(["--scheme", "rk4", "--segments", "16"])
        .arg(format!("--sensor=sim:{}", scene.display()))
        .args(["--base-pose", "udp://127.0.0.1:0", "--record"])
        .arg(&record);
    let (mut child, mut stderr, rest, mut said) = common::spawn_until(&mut command, "base poses on udp://127.0.0.1:");
    let port = rest
        .split(|c: char| !c.is_ascii_digit())
        .next()
        .and_then(|p| p.parse::<u16>().ok());
    let Some(port) = port else {
        let _ = child.kill();
        let _ = child.wait();
        panic!("no base-pose port said: {said}");
    };
    // The forger: its own socket, as fast as it goes (a datagram every half millisecond).
    let stop = Arc::new(AtomicBool::new(false));
    let forged = Arc::new(AtomicU64::new(0));
    let forger = {
        let (stop, forged) = (Arc::clone(&stop), Arc::clone(&forged));
        std::thread::spawn(move || {
            let s = UdpSocket::bind("127.0.0.1:0").unwrap();
            while !stop.load(Ordering::Acquire) {
                if s.send_to(br#"{"t":999,"orientation":[0,1,0,0]}"#, ("127.0.0.1", port))
                    .is_ok()
                {
                    forged.fetch_add(1, Ordering::Relaxed);
                }
                std::thread::sleep(Duration::from_micros(500));
            }
        })
    };
    let mut rest = String::new();
    std::io::Read::read_to_string(&mut stderr, &mut rest).unwrap();
    said.push_str(&rest);
    let status = child.wait().unwrap();
    stop.store(true, Ordering::Release);
    forger.join().unwrap();
    assert!(status.success(), "{said}");
    assert!(forged.load(Ordering::Relaxed) > 100, "the forger sent: {said}");

    let rec = rodshape::recording::read(&record).unwrap();
    assert!(rec.shapes.len() > 500, "{said}");
    let upward = rec
        .shapes
        .iter()
        .filter(|s| s.gravity.is_some_and(|g| g[2] > 0.0))
        .count();
    assert_eq!(
        upward,
        0,
        "{upward} of {} estimates ran under the forged gravity: {said}",
        rec.shapes.len()
    );
    assert!(
        rec.shapes.iter().all(|s| s.gravity.is_some()),
        "every estimate had the simulator's gravity"
    );
    let summary = said
        .lines()
        .find(|l| l.contains("base poses:") && l.contains("received"))
        .unwrap_or_else(|| panic!("no base-pose summary: {said}"));
    let refused: u64 = summary
        .split(" from another sender")
        .next()
        .and_then(|t| t.rsplit(['(', ' ']).next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("the summary counts the forged datagrams by their reason: {summary}"));
    assert!(refused > 100, "{summary}");
    assert!(
        said.lines()
            .any(|l| l.contains("| base poses") && l.contains("from another sender")),
        "the status line says it too: {said}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
