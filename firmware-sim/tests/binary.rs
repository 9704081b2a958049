//! The firmware-sim binary itself: prints its pty path first, makes the symlink,
//! serves a real reader, writes the truth file, cleans up on exit.

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::Duration;

use rodshape::sensor::{Protocol, ReaderConfig, SerialReader};

#[test]
fn serves_a_reader_on_its_pty_and_writes_the_truth() {
    let dir = std::env::temp_dir().join(format!("firmware-sim-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let link = dir.join("ttyFT");
    let truth = dir.join("truth.csv");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("../calib/scenes/bota-sine.toml");
    let mut child = Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
        .arg("--scene")
        .arg(&scene)
        .arg("--link")
        .arg(&link)
        .arg("--truth")
        .arg(&truth)
        .args(["--seconds", "3"])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut first_line = String::new();
    BufReader::new(child.stdout.take().unwrap())
        .read_line(&mut first_line)
        .unwrap();
    let pty = first_line.trim();
    assert!(pty.starts_with("/dev/"), "{pty:?}");
    assert_eq!(std::fs::read_link(&link).unwrap(), Path::new(pty));

    let mut reader = SerialReader::open(ReaderConfig::new(link.to_str().unwrap(), Protocol::Bota)).unwrap();
    for _ in 0..200 {
        reader
            .next_sample(Duration::from_secs(10))
            .unwrap()
            .wrench
            .validate()
            .unwrap();
    }
    let counters = reader.close().unwrap();
    assert!(counters.faults.is_clean(), "{}", counters.faults);

    assert!(child.wait().unwrap().success());
    assert!(!link.exists(), "the symlink is removed on exit");
    let text = std::fs::read_to_string(&truth).unwrap();
    let mut lines = text.lines();
    assert!(lines.next().unwrap().starts_with("time_s,timestamp_us,sent,"));
    let rows: Vec<&str> = lines.collect();
    assert!(rows.len() as u64 >= counters.faults.frames, "{} rows", rows.len());
    // 18 leading columns (gravity gx, gy, gz last), then 33 points of 3 coordinates (rk4, 32 segments).
    assert_eq!(rows[0].split(',').count(), 18 + 33 * 3);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn plays_an_ati_net_ft_on_loopback_udp_and_http() {
    use rodshape::sensor::netft::{NetFtConfig, NetFtReader};
    let dir = std::env::temp_dir().join(format!("firmware-sim-ati-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let truth = dir.join("truth.csv");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("../calib/scenes/ati-7khz.toml");
    let mut child = Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
        .arg("--scene")
        .arg(&scene)
        .args(["--listen", "127.0.0.1:0", "--seconds", "3"])
        .arg("--truth")
        .arg(&truth)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut out = BufReader::new(child.stdout.take().unwrap());
    let (mut udp, mut http) = (String::new(), String::new());
    out.read_line(&mut udp).unwrap();
    out.read_line(&mut http).unwrap();
    let http: std::net::SocketAddr = http.trim().parse().unwrap();
    let spec = format!("{},http={}", udp.trim(), http.port());
    let mut reader = NetFtReader::open(NetFtConfig::from_spec(&spec).unwrap()).unwrap();
    assert_eq!(reader.sample_period(), 1.0 / 7000.0);
    let mut samples = Vec::with_capacity(8192);
    while samples.len() < 3500 {
        reader.poll(Duration::from_secs(1), &mut samples).unwrap();
    }
    let c = reader.close().unwrap();
    assert!(samples.iter().all(|s| s.wrench.validate().is_ok() && s.status.is_ok()));
    assert_eq!(c.codec.bad_length + c.codec.out_of_sequence, 0, "{}", c.codec);
    assert!(child.wait().unwrap().success());
    let text = std::fs::read_to_string(&truth).unwrap();
    assert!(
        text.lines().count() as u64 > c.samples,
        "a truth row per record generated"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A non-finite `--seconds` is refused (it ran forever), and a truth file that could not
/// be written (a full disk) fails the run, naming the file (it exited 0, the data lost).
#[test]
fn a_non_finite_duration_is_refused_and_a_lost_truth_file_fails_the_run() {
    let scene = concat!(env!("CARGO_MANIFEST_DIR"), "/../calib/scenes/bota-sine.toml");
    let exe = env!("CARGO_BIN_EXE_firmware-sim");
    let out = std::process::Command::new(exe)
        .args(["--scene", scene, "--seconds", "nan"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.to_lowercase().contains("--seconds nan"),
        "{err}"
    );
    let out = std::process::Command::new(exe)
        .args(["--scene", scene, "--seconds", "0.5", "--truth", "/dev/full"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "a lost truth file must fail the run: {err}");
    assert!(
        err.contains("/dev/full") && err.contains("No space left on device"),
        "{err}"
    );
}
