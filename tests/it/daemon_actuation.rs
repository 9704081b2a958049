//! `run --actuation udp://`: the daemon takes the actuators' values per sample from a live
//! UDP stream. Through the real `rodshape run` and real sockets, a simulated sensor under
//! the tendon robot of calib/tendon-rod.toml with nothing touching it (the sensor reads
//! zero): straight and `stale_actuation` before the first datagram, then with 10 N on the
//! first tendon the closed-form arc of curvature tau r / EI; bad datagrams refused and
//! counted, never used; a recording (JSON lines and MCAP) replayed bit for bit; and the
//! estimating thread allocates nothing with actuation on.

use std::io::BufRead;
use std::net::{SocketAddr, UdpSocket};
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

use glam::DVec3;
use rodshape::Scheme;
use rodshape::daemon::actuation::{ActuationSpec, ActuationStream};
use rodshape::daemon::source::SimSource;
use rodshape::daemon::{Daemon, DaemonConfig, Sink};
use rodshape::output::Clock;
use rodshape::publish::JsonLines;
use rodshape::recording::Recorder;
use rodshape::scene::Scene;
use serde_json::Value;

use crate::common::{ScratchDir, json_vec3, rodshape, spawn_until};
use crate::watched_alloc;
use watched_alloc::Watch;

/// The tendon robot's length, m, its first tendon's offset, m, and the bending stiffness
/// it bends against (EI_z, N·m²), from calib/tendon-rod.toml.
pub(crate) const LENGTH: f64 = 0.2;
const OFFSET: f64 = 0.005;
const EI: f64 = 0.14;
/// The section's radius, m (calib/tendon-rod.toml).
const RADIUS: f64 = 0.01;
/// The first tendon's tension the tests send, N.
pub(crate) const TENSION: f64 = 10.0;

/// A scene: a Bota sensor at 800 Hz under the tendon robot, nothing touching it.
pub(crate) fn scene_text() -> String {
    let rod = Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/tendon-rod.toml");
    format!(
        "rod = {:?}\nseed = 1\n\n[sensor]\nprotocol = \"bota\"\nsinc = 64\n\n[load]\nkind = \"constant\"\n",
        rod.display().to_string()
    )
}

/// The closed form: one tendon at `y = r` pulled with `tau`, nothing else, bends the
/// inextensible rod into an arc of curvature `tau r / EI` towards +y: the point at `s` is
/// `(sin(k s), 1 - cos(k s), 0) / k`.
fn arc_point(s: f64) -> DVec3 {
    let k = TENSION * OFFSET / EI;
    DVec3::new((k * s).sin(), 1.0 - (k * s).cos(), 0.0) / k
}

pub(crate) fn flags(line: &Value) -> Vec<&str> {
    line["flags"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| f.as_str().unwrap())
        .collect()
}

pub(crate) fn shape_lines(path: &Path) -> Vec<Value> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .filter(|v| v["type"] == "shape")
        .collect()
}

/// Runs `rodshape run` on the scene with `--actuation` on a free port and `--record FILE`,
/// `--publish` to a socket of the test; once the first estimate is published, sends from
/// `sender` 10 N on the first tendon every 5 ms for `seconds`, with bad datagrams among
/// them (and one good-looking one from another port); returns what it said on stderr.
fn run_and_actuate(dir: &ScratchDir, record: &Path, seconds: f64) -> String {
    let scene = dir.join("tendon-scene.toml");
    std::fs::write(&scene, scene_text()).unwrap();
    let sender = UdpSocket::bind("127.0.0.1:0").unwrap();
    let stranger = UdpSocket::bind("127.0.0.1:0").unwrap();
    let published = UdpSocket::bind("127.0.0.1:0").unwrap();
    published.set_read_timeout(Some(Duration::from_secs(30))).unwrap();
    let from = sender.local_addr().unwrap();
    let (mut child, mut stderr, rest, mut said) = spawn_until(
        rodshape()
            .arg("run")
            .arg("--sensor")
            .arg(format!("sim:{}", scene.display()))
            .args(["--scheme", "rk4", "--segments", "32", "--format", "none"])
            .arg("--actuation")
            .arg(format!("udp://127.0.0.1:0?from={from}"))
            // Staleness by age is not what these runs check (a loaded machine can hold the
            // sender past any bound): only "none yet" flags a sample here.
            .args(["--max-actuation-age-ms", "600000"])
            // The backbone's loads in every line (the strains are the backbone's).
            .arg("--internal")
            .arg("--publish")
            .arg(format!("udp://{}", published.local_addr().unwrap()))
            .arg("--record")
            .arg(record)
            .args(["--duration", &format!("{}", seconds + 1.0)]),
        "reading the actuators' values on actuation on udp://",
    );
    let address: SocketAddr = rest.split_whitespace().next().unwrap().parse().unwrap();
    // The daemon estimates (stale, straight) before the first values come.
    let mut buf = [0u8; 65536];
    let (n, _) = published.recv_from(&mut buf).expect("a published estimate");
    let first: Value = serde_json::from_slice(&buf[..n]).unwrap();
    assert!(flags(&first).contains(&"stale_actuation"), "{first}");
    let send = |s: &UdpSocket, text: String| {
        s.send_to(text.as_bytes(), address).unwrap();
    };
    let steps = (seconds / 0.005) as usize;
    for i in 0..steps {
        let t = 100.0 + i as f64 * 0.005;
        send(&sender, format!(r#"{{"t": {t}, "values": [{TENSION}, 0, 0]}}"#));
        if i == 10 {
            // Refused, each for its reason; none of them is ever used.
            send(&stranger, format!(r#"{{"t": {t}, "values": [20, 0, 0]}}"#));
            send(&sender, format!(r#"{{"t": {t}, "values": [21, 0]}}"#));
            send(&sender, format!(r#"{{"t": {t}, "values": [22, NaN, 0]}}"#));
            send(&sender, format!(r#"{{"t": {t}, "values": [23, -1, 0]}}"#));
            send(&sender, format!(r#"{{"t": {}, "values": [24, 0, 0]}}"#, t - 1.0));
            send(&sender, "not json".into());
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    let status = child.wait().unwrap();
    let mut line = String::new();
    while stderr.read_line(&mut line).unwrap_or(0) > 0 {
        said.push_str(&line);
        line.clear();
    }
    assert!(status.success(), "{said}");
    said
}

/// Checks every recorded shape: before the first values, zero actuation, straight and
/// stale; after, the values sent, the closed-form arc and not stale. Returns how many of
/// each.
pub(crate) fn check_shapes(lines: &[Value]) -> (usize, usize) {
    let (mut before, mut after) = (0, 0);
    for l in lines {
        let actuation: Vec<f64> = l["actuation"]
            .as_array()
            .unwrap_or_else(|| panic!("every shape says its actuation: {l}"))
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        let points: Vec<DVec3> = l["positions"].as_array().unwrap().iter().map(json_vec3).collect();
        assert_eq!(points.len(), 33);
        if actuation == [0.0, 0.0, 0.0] {
            assert_eq!(after, 0, "zero actuation only before the first values: {l}");
            assert!(flags(l).contains(&"stale_actuation"), "{l}");
            for (i, p) in points.iter().enumerate() {
                let straight = DVec3::new(LENGTH * i as f64 / 32.0, 0.0, 0.0);
                assert!((*p - straight).length() < 1e-12, "straight: {p} at {i}: {l}");
            }
            before += 1;
        } else {
            assert_eq!(actuation, [TENSION, 0.0, 0.0], "only the good values are used: {l}");
            assert!(!flags(l).contains(&"stale_actuation"), "{l}");
            for (i, p) in points.iter().enumerate() {
                let error = (*p - arc_point(LENGTH * i as f64 / 32.0)).length();
                assert!(error < 1e-6 * LENGTH, "{error:e} m from the arc at point {i}: {l}");
            }
            after += 1;
        }
        check_internal(l, if after > 0 { TENSION * OFFSET / EI } else { 0.0 });
    }
    (before, after)
}

/// `--internal` on the actuated rod (when the line has them): the rod as a whole carries
/// nothing (the sensor reads zero: the tendon's pull is internal), while its backbone bends
/// with the arc's `curvature`, its surface strain `r k` at every point. Each tendon's force
/// is its tension along its own tangent, which on the arc (`u x r` along the tangent) is the
/// backbone's: `tau (cos k s, sin k s, 0)` for the pulled one, zero for the other; the
/// backbone carries the rest, `-tau t` and the moment `-(R r) x tau t = (0, 0, tau r)`.
fn check_internal(l: &Value, curvature: f64) {
    let Some(internal) = l.get("internal") else {
        return;
    };
    let internal = internal.as_array().unwrap();
    assert_eq!(internal.len(), 33, "{l}");
    let tension = if curvature > 0.0 { TENSION } else { 0.0 };
    for p in internal {
        let total = json_vec3(&p["force"]).length() + json_vec3(&p["moment"]).length();
        assert!(total < 1e-9, "the rod carries nothing: {p}");
        let strain = p["bending_strain"].as_f64().unwrap();
        assert!(
            (strain - RADIUS * curvature).abs() < 1e-9 * RADIUS,
            "bending strain {strain}: {p}"
        );
        let ks = curvature * p["s"].as_f64().unwrap();
        let pulled = DVec3::new(ks.cos(), ks.sin(), 0.0) * tension;
        let tendons = p["tendons"]
            .as_object()
            .unwrap_or_else(|| panic!("each tendon's force: {p}"));
        assert_eq!(
            tendons.keys().collect::<Vec<_>>(),
            ["t_y", "t_z"],
            "the tendons, not the chamber: {p}"
        );
        let error = (json_vec3(&tendons["t_y"]) - pulled).length();
        assert!(error < 1e-9 * TENSION, "t_y's force {error:e} N off tau t: {p}");
        assert_eq!(json_vec3(&tendons["t_z"]), DVec3::ZERO, "t_z is slack: {p}");
        let backbone = &p["backbone"];
        let error = (json_vec3(&backbone["force"]) + pulled).length();
        assert!(
            error < 1e-9 * TENSION,
            "the backbone's force {error:e} N off -tau t: {p}"
        );
        let error = (json_vec3(&backbone["moment"]) - DVec3::new(0.0, 0.0, tension * OFFSET)).length();
        assert!(
            error < 1e-9 * TENSION * OFFSET,
            "the backbone's moment {error:e} N·m off (0, 0, tau r): {p}"
        );
    }
}

#[test]
fn live_tendon_tension_curls_the_rod_into_its_arc_and_replays_bit_for_bit() {
    let dir = ScratchDir::new("rodshape-actuation-udp");
    let record = dir.join("run.jsonl");
    let said = run_and_actuate(&dir, &record, 1.0);
    let lines = shape_lines(&record);
    assert!(
        lines.iter().all(|l| l.get("internal").is_some()),
        "--internal in every line"
    );
    let (before, after) = check_shapes(&lines);
    assert!(before >= 1 && after > 100, "{before} before, {after} after: {said}");
    // The summary counts the refusals by reason, and the stale estimates.
    let summary = actuation_summary(&said);
    for reason in [
        "1 from another sender",
        "1 time went back",
        "1 wrong length",
        "1 not finite",
        "1 negative tension",
        "1 malformed",
    ] {
        assert!(summary.contains(reason), "{reason:?} not in {summary:?}");
    }
    assert!(
        summary.contains(&format!("{before} estimates flagged stale_actuation")),
        "{summary}"
    );
    // Stale actuation is not the sensor's status (the simulated sensor's is always clean).
    let by_status = crate::common::summary_number(&said, "flagged by sensor status: ");
    assert_eq!(by_status, Some(0), "{said}");
    replays_bit_for_bit(&record, lines.len());
    // The replay compares the tendons' forces too: one changed in the last bit of one line
    // is one shape not reproduced.
    let text = std::fs::read_to_string(&record).unwrap();
    let line = text.lines().rfind(|l| l.contains("\"tendons\":{\"t_y\":[")).unwrap();
    let mut v: Value = serde_json::from_str(line).unwrap();
    let x = v["internal"][32]["tendons"]["t_y"][0].as_f64().unwrap();
    v["internal"][32]["tendons"]["t_y"][0] = f64::from_bits(x.to_bits() + 1).into();
    let tampered = dir.join("tampered.jsonl");
    std::fs::write(&tampered, text.replace(line, &v.to_string())).unwrap();
    let out = rodshape().arg("replay").arg(&tampered).arg("--quiet").output().unwrap();
    let said = String::from_utf8_lossy(&out.stderr);
    let n = lines.len();
    assert!(
        said.contains(&format!("{} of {n} published shapes reproduced", n - 1)),
        "{said}"
    );
}

/// The summary's actuation line of what a run said on stderr.
pub(crate) fn actuation_summary(said: &str) -> &str {
    said.lines()
        .find(|l| l.contains("actuation:") && l.contains("received"))
        .unwrap_or_else(|| panic!("no actuation summary: {said}"))
}

/// Every one of the `shapes` recorded shapes of `record` is reproduced by `rodshape
/// replay`, bit for bit, with the recorded values.
pub(crate) fn replays_bit_for_bit(record: &Path, shapes: usize) {
    let out = rodshape().arg("replay").arg(record).arg("--quiet").output().unwrap();
    let text = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{text}");
    assert!(
        text.contains(&format!("{shapes} of {shapes} published shapes reproduced")),
        "{text}"
    );
}

#[test]
fn an_mcap_recording_of_an_actuated_run_replays_bit_for_bit() {
    let dir = ScratchDir::new("rodshape-actuation-mcap");
    let record = dir.join("run.mcap");
    let said = run_and_actuate(&dir, &record, 0.5);
    let out = rodshape().arg("replay").arg(&record).output().unwrap();
    let text = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{text}\n{said}");
    // The replay prints each shape as the daemon published it, with its recorded values.
    // (A raw sample without its shape in the recording, if any, has no values to replay.)
    let lines: Vec<Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .filter(|l| l.get("actuation").is_some())
        .collect();
    let (before, after) = check_shapes(&lines);
    assert!(before >= 1 && after > 50, "{before} before, {after} after: {text}");
    assert!(
        text.contains(&format!("{0} of {0} published shapes reproduced", lines.len())),
        "{text}"
    );
}

#[test]
fn actuation_is_refused_for_a_rod_without_actuators() {
    let out = rodshape()
        .args([
            "run",
            "--rod",
            "calib/example-rod.toml",
            "--actuation",
            "udp://127.0.0.1:0",
        ])
        .args(["--duration", "1"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{text}");
    assert!(
        text.contains("--actuation: the rod file calib/example-rod.toml has no [[actuator]] tables"),
        "{text}"
    );
    // Bad addresses and topics are refused before anything opens.
    for (spec, says) in [
        ("udp://localhost:9000", "is a name"),
        ("ros2:/joint-states", "--actuation ros2:/joint-states"),
        ("ros2:/joint-states", "letters, digits and _"),
    ] {
        let out = rodshape()
            .args(["run", "--rod", "calib/tendon-rod.toml", "--actuation", spec])
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && text.contains(says), "{spec}: {text}");
    }
    // The sensor's clock needs a sensor that has one: a Robotiq's frames carry no timestamp.
    let out = rodshape()
        .args([
            "run",
            "--sensor",
            "sim:calib/scenes/robotiq-ramp.toml",
            "--rod",
            "calib/tendon-rod.toml",
        ])
        .args([
            "--actuation",
            "udp://127.0.0.1:0",
            "--actuation-clock",
            "sensor",
            "--duration",
            "1",
        ])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success()
            && text.contains("--actuation-clock sensor: this sensor")
            && text.contains("no timestamps"),
        "{text}"
    );
}

/// Sends the values `[first(i), 1.5, 0.25]` to `address` every millisecond (the i-th at
/// `t = i` ms) until `stop`.
pub(crate) fn keep_sending(
    address: SocketAddr,
    stop: Arc<AtomicBool>,
    first: fn(u64) -> f64,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
        let mut i = 0u64;
        while !stop.load(Ordering::Acquire) {
            let text = format!(r#"{{"t": {}, "values": [{}, 1.5, 0.25]}}"#, i as f64 * 1e-3, first(i));
            socket.send_to(text.as_bytes(), address).unwrap();
            i += 1;
            std::thread::sleep(Duration::from_millis(1));
        }
    })
}

/// This file's watch on the estimating thread of its run.
static WATCH: Watch = Watch::new();

#[test]
fn live_actuation_allocates_nothing_on_the_estimating_thread() {
    let dir = ScratchDir::new("rodshape-actuation-alloc");
    let scene = Scene::from_toml_str(&scene_text(), &dir).unwrap();
    let rod = scene.rod.clone();
    let stream = ActuationStream::udp(ActuationSpec::parse("udp://127.0.0.1:0").unwrap(), &rod).unwrap();
    let stop = Arc::new(AtomicBool::new(false));
    let sender = keep_sending(stream.udp_address().unwrap(), Arc::clone(&stop), |i| (i % 7) as f64);
    let clock = Clock::new();
    let record = dir.join("alloc.jsonl");
    let sinks: Vec<Box<dyn Sink>> = vec![
        Box::new(JsonLines::new(std::io::sink(), clock)),
        Box::new(Recorder::create(&record, &rod.to_toml_string(), 625_000.0, clock).unwrap()),
    ];
    let config = DaemonConfig {
        duration: Some(Duration::from_secs(1)),
        error_estimate: Some(1e-3),
        // The backbone's loads of the actuated rod, every sample.
        internal: true,
        ..DaemonConfig::pinned(Scheme::Rk4, 16, 625_000.0)
    };
    let source = SimSource::new(scene, "tendon".into()).unwrap();
    let summary = Daemon::new(config)
        .with_sinks(sinks)
        .with_actuation(Some(stream))
        .with_hooks(watched_alloc::watched_by!(WATCH))
        .run(&rod, Box::new(source), Arc::new(AtomicBool::new(false)))
        .unwrap();
    stop.store(true, Ordering::Release);
    sender.join().unwrap();
    assert!(WATCH.saw_threads_end());
    let counts = summary.actuation.unwrap().counts;
    assert!(summary.estimated > 500 && counts.accepted > 100, "{summary}");
    // The values were taken (read from the slot on the watched thread) and recorded.
    let lines = shape_lines(&record);
    assert!(
        lines
            .iter()
            .any(|l| l["actuation"][1] == 1.5 && l["actuation"][0] != 0.0),
        "{:?}",
        lines.last()
    );
    assert_eq!(WATCH.allocated(), 0, "the estimating thread allocated; {summary}");
}
