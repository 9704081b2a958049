//! The simulator plays an actuated scene (calib/scenes/tendon-sine.toml: the tendon robot
//! of calib/tendon-rod.toml, two tendons and a chamber on their programs, a constant load
//! at the tip), and the daemon follows it through real sockets: its truth is the actuated
//! rod, the sensor stream shows only the external load, and the setpoints go on their own
//! UDP socket to `rodshape run --actuation udp://`.
//!
//! - Through the firmware simulator on a pty (what `firmware-sim --actuation-to` runs) and
//!   the real `rodshape run --actuation-clock sensor` on it, the setpoints streamed 200 ms
//!   ahead of their instants (`hold_for_samples = false`), as a controller that plans
//!   ahead would: every sample is estimated with the values of its own instant, whatever
//!   the load of the machine, and every point of every shape is the actuated truth within
//!   1e-5 L; none is flagged `stale_actuation` but those before the first values, the
//!   default 100 ms age limit on the sensor's clock.
//! - Through the in-process simulator (`--sensor sim:`), which sends its setpoints to the
//!   daemon's own actuation port 0.5 ms ahead, after the samples of earlier instants, on
//!   the arrival clock (each sample takes the newest values the reader thread had): every
//!   tip against the true tip; on the daemon's estimating thread, where it runs, it
//!   allocates nothing, on either clock.
//!
//! On the arrival clock, which setpoint a sample is estimated with is the newest the
//! daemon's reader thread had taken, as on a real robot: on a loaded machine a sample may
//! come before its setpoint's datagram was taken (the previous one is used) or after the
//! next one's. So what is checked there holds at any load: every shape estimated with its
//! own instant's values is the actuated truth within 1e-5 L; every other one used exactly
//! the values of another setpoint of the program, never going back, and is as far from its
//! truth as that setpoint's own truth is (the sensor's wrench differs only by the tip's
//! moment arm). How many had their own instant's values is printed. Staleness by age is not
//! checked there (a loaded machine can hold the sender past any bound): none but the
//! samples before the first values is flagged `stale_actuation`.

use std::collections::BTreeMap;
use std::path::Path;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use glam::DVec3;
use rodshape::Scheme;
use rodshape::daemon::actuation::{ActuationSpec, ActuationStream};
use rodshape::daemon::setpoints::ActuationClock;
use rodshape::daemon::source::SimSource;
use rodshape::daemon::{Daemon, DaemonConfig, Sink};
use rodshape::output::Clock;
use rodshape::publish::JsonLines;
use rodshape::rod::MAX_ACTUATORS;
use rodshape::scene::actuation::{Actuation, ActuationPublisher};
use rodshape::scene::firmware::TruthSink;
use rodshape::scene::pty::PtySimulator;
use rodshape::scene::{Firmware, Scene};
use serde_json::Value;

use crate::common::{ScratchDir, json_f64s, json_vec3, rodshape, spawn_until};
use crate::watched_alloc;
use watched_alloc::Watch;

/// The rod's length, m.
const LENGTH: f64 = 0.2;
/// Every shape with its own instant's values is the truth within this, m.
const TOLERANCE: f64 = 1e-5 * LENGTH;
/// Seconds the daemon runs.
const SECONDS: f64 = 2.5;

/// The truth of a sample, by its sensor timestamp: the true points and the values held.
type Truths = BTreeMap<u32, (Vec<DVec3>, Vec<f64>)>;

fn scene() -> Scene {
    Scene::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes/tendon-sine.toml")).unwrap()
}

fn stale(line: &Value) -> bool {
    line["flags"].as_array().unwrap().iter().any(|f| f == "stale_actuation")
}

/// Judges every shape line (its points by `points`) against `truths`; prints and returns
/// how many were estimated with their own instant's values.
fn judge(lines: &[Value], truths: &Truths, actuation: &Actuation, points: impl Fn(&Value) -> Vec<DVec3>) -> usize {
    let (mut own, mut off, mut before, mut earlier) = (0, 0, 0, 0);
    let (mut own_worst, mut off_worst): (f64, f64) = (0.0, 0.0);
    let mut last_setpoint = 0;
    let mut buf = [0.0; MAX_ACTUATORS];
    let distance = |a: &[DVec3], b: &[DVec3]| {
        assert_eq!(a.len(), b.len());
        a.iter().zip(b).map(|(p, q)| (*p - *q).length()).fold(0.0, f64::max)
    };
    for l in lines {
        let ts = l["sensor_time"].as_u64().unwrap() as u32;
        let (truth, held) = truths.get(&ts).unwrap_or_else(|| panic!("no truth for {ts}: {l}"));
        let used = json_f64s(&l["actuation"]);
        if stale(l) {
            assert_eq!(own + off, 0, "stale only before the first values: {l}");
            assert_eq!(used, [0.0; 3], "{l}");
            before += 1;
            continue;
        }
        let d = distance(&points(l), truth);
        if used == *held {
            assert!(
                d < TOLERANCE,
                "{d:e} m from the actuated truth with its own values: {l}"
            );
            own += 1;
            own_worst = own_worst.max(d);
            last_setpoint = last_setpoint.max(actuation.setpoint_at(ts as f64 * 1e-6));
            continue;
        }
        // Another setpoint's values, exactly: the first of the program's setpoints from the
        // last one used on that has them.
        let k = (last_setpoint..last_setpoint + 1000)
            .find(|&k| actuation.setpoint(k, &mut buf) == &used[..])
            .unwrap_or_else(|| panic!("values {used:?} are no setpoint at or after {last_setpoint}: {l}"));
        last_setpoint = k;
        earlier += usize::from(k < actuation.setpoint_at(ts as f64 * 1e-6));
        let instant = (actuation.instant(k) * 1e6).round() as u32;
        let (other, _) = truths
            .range(instant..)
            .next()
            .map(|(_, t)| t)
            .unwrap_or_else(|| panic!("no truth at setpoint {k}"));
        let bound = TOLERANCE + 2.0 * distance(truth, other);
        assert!(d <= bound, "{d:e} m with setpoint {k}'s values (bound {bound:e}): {l}");
        off += 1;
        off_worst = off_worst.max(d);
    }
    eprintln!(
        "{} shapes: {before} before the first values, {own} with their own instant's values (within \
         {own_worst:.1e} m of the actuated truth), {off} with another setpoint's ({earlier} an earlier one's, \
         the rest a later one's; worst {off_worst:.1e} m)",
        lines.len()
    );
    assert!(own > 0, "some sample met its own setpoint");
    own
}

/// Judges every shape line on the sensor's clock: each one after the first values was
/// estimated with the values of its own instant and is the actuated truth within 1e-5 L at
/// every point; the stale ones all come before (estimated with zeros). Returns how many.
fn judge_own_instants(lines: &[Value], truths: &Truths) -> usize {
    let (mut before, mut worst): (usize, f64) = (0, 0.0);
    for (i, l) in lines.iter().enumerate() {
        let ts = l["sensor_time"].as_u64().unwrap() as u32;
        let (truth, held) = truths.get(&ts).unwrap_or_else(|| panic!("no truth for {ts}: {l}"));
        let used = json_f64s(&l["actuation"]);
        if stale(l) {
            assert_eq!(before, i, "stale only before the first values: {l}");
            assert_eq!(used, [0.0; 3], "{l}");
            before += 1;
            continue;
        }
        assert_eq!(
            used, *held,
            "sample {ts} not estimated with its own instant's values: {l}"
        );
        let points: Vec<DVec3> = l["positions"].as_array().unwrap().iter().map(json_vec3).collect();
        assert_eq!(points.len(), truth.len());
        let d = points
            .iter()
            .zip(truth)
            .map(|(p, q)| (*p - *q).length())
            .fold(0.0, f64::max);
        assert!(d < TOLERANCE, "{d:e} m from the actuated truth: {l}");
        worst = worst.max(d);
    }
    eprintln!(
        "{} shapes: {before} before the first values, the rest with their own instant's values \
         (within {worst:.1e} m of the actuated truth)",
        lines.len()
    );
    assert!(
        before * 10 < lines.len(),
        "{before} of {} before the first values",
        lines.len()
    );
    lines.len() - before
}

/// The scene with its setpoints streamed `lead_ms` ahead, not held for the samples.
fn scene_ahead(lead_ms: f64) -> Scene {
    let mut scene = scene();
    let actuation = scene.actuation.as_mut().unwrap();
    actuation.lead_s = lead_ms * 1e-3;
    actuation.hold_for_samples = false;
    scene
}

/// The firmware on a pty, its setpoints 200 ms ahead to the real `rodshape run --actuation
/// --actuation-clock sensor`: every sample with its own instant's values, every point of
/// every shape against the true shape.
#[test]
fn the_daemon_on_the_firmware_simulator_follows_the_actuated_truth() {
    let dir = ScratchDir::new("sim-actuation-pty");
    let link = dir.join("tty");
    let record = dir.join("run.jsonl");
    let scene = scene_ahead(200.0);
    // The daemon first: it binds its actuation port and waits for the sensor.
    let (mut child, mut stderr, rest, mut said) = spawn_until(
        rodshape()
            .args(["run", "--rod", "calib/tendon-rod.toml", "--sensor"])
            .arg(format!("bota:{}", link.display()))
            .args(["--wait-for-sensor", "120", "--scheme", "rk4", "--segments", "32"])
            .args(["--format", "none", "--actuation", "udp://127.0.0.1:0"])
            .args(["--actuation-clock", "sensor", "--duration", &SECONDS.to_string()])
            .arg("--record")
            .arg(&record),
        "reading the actuators' values on actuation on udp://",
    );
    assert!(rest.contains("on the sensor's clock"), "{rest}");
    let address = rest.split_whitespace().next().unwrap().parse().unwrap();
    let truths: Arc<Mutex<Truths>> = Arc::default();
    let mut firmware = Firmware::new(scene.clone()).unwrap();
    let sink = Arc::clone(&truths);
    firmware.set_truth_sink(TruthSink(Box::new(move |t| {
        sink.lock()
            .unwrap()
            .insert(t.timestamp_us, (t.shape.positions.clone(), t.actuation.to_vec()));
    })));
    let setpoints = ActuationPublisher::new(&scene, address).unwrap();
    let sim = PtySimulator::start_with(firmware, Some(setpoints))
        .unwrap()
        .with_symlink(&link)
        .unwrap();
    let status = child.wait().unwrap();
    let stats = sim.stop().unwrap();
    std::io::Read::read_to_string(&mut stderr, &mut said).unwrap();
    assert!(status.success(), "{said}");
    assert!(stats.setpoints.0 > 100 && stats.setpoints.1 == 0, "{stats:?}");
    let lines: Vec<Value> = std::fs::read_to_string(&record)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .filter(|v| v["type"] == "shape")
        .collect();
    assert!(lines.len() > 500, "{} shapes: {said}", lines.len());
    let truths = truths.lock().unwrap();
    judge_own_instants(&lines, &truths);
    // The programs moved the rod: a passive rod under the same load would be far off.
    let (first, last) = (truths.values().next().unwrap(), truths.values().last().unwrap());
    assert!(
        (first.0[32] - last.0[32]).length() > 1e-2 * LENGTH,
        "{:?} {:?}",
        first.0[32],
        last.0[32]
    );
    every_setpoint_taken(&said);
}

/// The daemon's summary: every setpoint the simulator sent that arrived was used, none refused.
fn every_setpoint_taken(said: &str) {
    let summary = said
        .lines()
        .find(|l| l.contains("actuation:") && l.contains("received"))
        .unwrap_or_else(|| panic!("no actuation summary: {said}"));
    let counts: Vec<&str> = summary.split_whitespace().collect();
    assert_eq!(counts[1], counts[3], "received = used: {summary}");
    assert!(summary.contains(", 0 rejected;"), "{summary}");
}

/// `--sensor sim:` with `--actuation`: the in-process simulator sends its setpoints to the
/// daemon's own port; every tip against the true tip.
#[test]
fn the_daemon_on_the_in_process_simulator_hears_its_setpoints() {
    let scene = scene();
    let actuation = scene.actuation.clone().unwrap();
    let out = rodshape()
        .args(["run", "--sensor", "sim:calib/scenes/tendon-sine.toml"])
        .args(["--scheme", "rk4", "--segments", "32", "--format", "jsonl"])
        .args(["--actuation", "udp://127.0.0.1:0", "--max-actuation-age-ms", "600000"])
        .args(["--duration", &SECONDS.to_string()])
        .output()
        .unwrap();
    let said = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{said}");
    assert!(
        said.contains("the simulator sends its actuation setpoints to udp://127.0.0.1:"),
        "{said}"
    );
    let lines: Vec<Value> = String::from_utf8_lossy(&out.stdout)
        .lines()
        .map(|l| serde_json::from_str::<Value>(l).unwrap())
        .collect();
    assert!(lines.len() > 500, "{} shapes: {said}", lines.len());
    // The truth of each sample: its true tip and the values held at its instant.
    let mut buf = [0.0; MAX_ACTUATORS];
    let truths: Truths = lines
        .iter()
        .map(|l| {
            let ts = l["sensor_time"].as_u64().unwrap() as u32;
            let held = actuation.held_at(ts as f64 * 1e-6, &mut buf).to_vec();
            (ts, (vec![json_vec3(&l["true_tip"])], held))
        })
        .collect();
    judge(&lines, &truths, &actuation, |l| vec![json_vec3(&l["tip"]["position"])]);
    every_setpoint_taken(&said);
}

/// This file's watch on the estimating thread of its run.
static WATCH: Watch = Watch::new();

/// The in-process simulator runs on the daemon's estimating thread: the actuated truth's
/// solve and the setpoints' datagrams allocate nothing there either, nor the values' history
/// on the sensor's clock (the setpoints 200 ms ahead).
#[test]
fn the_in_process_actuated_scene_allocates_nothing_on_the_estimating_thread() {
    for (clock, scene) in [
        (ActuationClock::Arrival, scene()),
        (ActuationClock::Sensor, scene_ahead(200.0)),
    ] {
        let rod = scene.rod.clone();
        let stream = ActuationStream::udp(ActuationSpec::parse("udp://127.0.0.1:0").unwrap(), &rod).unwrap();
        let (source, _) = SimSource::new(scene, "tendon-sine".into())
            .unwrap()
            .with_actuation(stream.udp_address().unwrap())
            .unwrap();
        let config = DaemonConfig {
            duration: Some(Duration::from_secs(1)),
            actuation_clock: clock,
            ..DaemonConfig::pinned(Scheme::Rk4, 32, 625_000.0)
        };
        let summary = Daemon::new(config)
            .with_sinks(vec![
                Box::new(JsonLines::new(std::io::sink(), Clock::new())) as Box<dyn Sink>
            ])
            .with_actuation(Some(stream))
            .with_hooks(watched_alloc::watched_by!(WATCH))
            .run(&rod, Box::new(source), Arc::new(AtomicBool::new(false)))
            .unwrap();
        assert!(WATCH.saw_threads_end());
        let counts = summary.actuation.unwrap().counts;
        assert!(
            summary.estimated > 400 && counts.accepted > 50 && counts.rejected == 0,
            "{clock:?}: {summary}"
        );
        assert!(
            summary.max_tip_deviation.unwrap() < 1e-2 * LENGTH,
            "{clock:?}: {summary}"
        );
        assert_eq!(
            WATCH.allocated(),
            0,
            "the estimating thread allocated ({clock:?}); {summary}"
        );
    }
}
