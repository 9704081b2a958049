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
    let dir = std::env::temp_dir().join(format!("firmware-sim-ati-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let truth = dir.join("truth.csv");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("../calib/scenes/ati-7khz.toml");
    let (mut child, mut reader) = start_ati(&scene, &["--seconds", "3", "--truth", truth.to_str().unwrap()]);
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

/// `--actuation-to`: the scene's setpoints on their own socket, each the datagram
/// `rodshape run --actuation udp://` reads, `t` on the sensor's clock; the truth file says
/// the values held per sample; refused for a scene without `[actuation]` and for a
/// non-loopback address.
#[test]
fn streams_an_actuated_scenes_setpoints_and_writes_their_truth() {
    let dir = std::env::temp_dir().join(format!("firmware-sim-actuation-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let truth = dir.join("truth.csv");
    let scenes = Path::new(env!("CARGO_MANIFEST_DIR")).join("../calib/scenes");
    let listener = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    listener.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let to = listener.local_addr().unwrap();
    let status = Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
        .arg("--scene")
        .arg(scenes.join("tendon-sine.toml"))
        .arg("--actuation-to")
        .arg(to.to_string())
        .arg("--truth")
        .arg(&truth)
        .args(["--seconds", "1"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()
        .unwrap();
    assert!(status.success());
    let scene = rodshape::scene::Scene::from_file(&scenes.join("tendon-sine.toml")).unwrap();
    let k = checked_setpoints(&listener, &scene);
    let actuation = scene.actuation.unwrap();
    let mut held = [0.0; rodshape::rod::MAX_ACTUATORS];
    assert!(k as f64 >= 0.9 / actuation.period(), "{k} setpoints in 1 s");
    let text = std::fs::read_to_string(&truth).unwrap();
    let mut lines = text.lines();
    assert!(lines.next().unwrap().ends_with(",z32,t_y,t_z,tip_chamber"));
    for row in lines {
        let cells: Vec<f64> = row.split(',').map(|c| c.parse().unwrap()).collect();
        assert_eq!(cells.len(), 18 + 33 * 3 + 3);
        assert_eq!(cells[18 + 33 * 3..], *actuation.held_at(cells[0], &mut held), "{row}");
    }
    for (scene, to, says) in [
        ("bota-sine.toml", "127.0.0.1:9", "[actuation]"),
        ("tendon-sine.toml", "192.0.2.1:9", "loopback"),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
            .arg("--scene")
            .arg(scenes.join(scene))
            .args(["--actuation-to", to, "--seconds", "1"])
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && text.contains("--actuation-to") && text.contains(says),
            "{text}"
        );
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `--actuation-to` beside an ATI device: while a reader streams, the scene's setpoints go
/// out in order, each exactly the program's (the daemon's own parser reads them).
#[test]
fn an_ati_device_streams_an_actuated_scenes_setpoints() {
    let dir = std::env::temp_dir().join(format!("firmware-sim-ati-actuation-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scenes = Path::new(env!("CARGO_MANIFEST_DIR")).join("../calib/scenes");
    let text = std::fs::read_to_string(scenes.join("tendon-sine.toml"))
        .unwrap()
        .replace(
            "rod = \"../tendon-rod.toml\"",
            &format!("rod = {:?}", scenes.join("../tendon-rod.toml")),
        )
        .replace("protocol = \"bota\"\nsinc = 64", "protocol = \"ati\"\nrate_hz = 1000.0");
    let scene_file = dir.join("tendon-ati.toml");
    std::fs::write(&scene_file, &text).unwrap();
    let listener = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let to = listener.local_addr().unwrap().to_string();
    let (mut child, mut reader) = start_ati(&scene_file, &["--seconds", "3", "--actuation-to", &to]);
    let mut samples = Vec::with_capacity(4096);
    while samples.len() < 1000 {
        reader.poll(Duration::from_secs(1), &mut samples).unwrap();
    }
    reader.close().unwrap();
    assert!(child.wait().unwrap().success());
    let scene = rodshape::scene::Scene::from_file(&scene_file).unwrap();
    let k = checked_setpoints(&listener, &scene);
    let actuation = scene.actuation.unwrap();
    // A second of records streamed (1000 at 1 kHz): at least 90% of that second's setpoints.
    assert!(k as f64 >= 0.9 / actuation.period(), "{k} setpoints");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The setpoint datagrams waiting on `listener`, each read with the daemon's own parser
/// and checked: setpoint k at the scene's instant k, its values the programs' there,
/// exactly. Returns how many.
fn checked_setpoints(listener: &std::net::UdpSocket, scene: &rodshape::scene::Scene) -> u64 {
    let actuators = rodshape::daemon::actuation::Actuators::of(&scene.rod);
    let actuation = scene.actuation.as_ref().unwrap();
    let (mut buf, mut held) = ([0u8; 4096], [0.0; rodshape::rod::MAX_ACTUATORS]);
    listener.set_nonblocking(true).unwrap();
    let mut k = 0;
    while let Ok((n, _)) = listener.recv_from(&mut buf) {
        let (t, values) = rodshape::daemon::actuation::parse_datagram(&buf[..n], &actuators).unwrap();
        assert_eq!(t, actuation.instant(k));
        assert_eq!(values, actuation.setpoint(k, &mut held), "at {t}");
        k += 1;
    }
    k
}

/// Starts firmware-sim on an ATI `scene` (with `args`) and opens a Net F/T reader on the
/// addresses it prints first (RDT, then HTTP): streaming starts.
fn start_ati(scene: &Path, args: &[&str]) -> (std::process::Child, rodshape::sensor::netft::NetFtReader) {
    use rodshape::sensor::netft::{NetFtConfig, NetFtReader};
    let mut child = Command::new(env!("CARGO_BIN_EXE_firmware-sim"))
        .arg("--scene")
        .arg(scene)
        .args(["--listen", "127.0.0.1:0"])
        .args(args)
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
    (
        child,
        NetFtReader::open(NetFtConfig::from_spec(&spec).unwrap()).unwrap(),
    )
}
