//! The daemon against a sensor firmware on a real pseudo-terminal (the serial
//! reader, the pty, the firmware simulator; nothing mocked): every sample the
//! sensor made is accounted for, the estimated tip follows the true one, faults are
//! counted and never published as NaN, and an unplugged sensor is found again.
//! No timing thresholds: the counts must add up however loaded the machine is.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::Duration;

use glam::DVec3;
use rodshape::daemon::source::SerialSource;
use rodshape::daemon::{Daemon, DaemonConfig, Sink, Summary};
use rodshape::output::Clock;
use rodshape::recording::Recorder;
use rodshape::scene::firmware::TruthSink;
use rodshape::scene::pty::PtySimulator;
use rodshape::scene::{Firmware, Scene};
use rodshape::sensor::{Protocol, ReaderConfig};
use rodshape::{Rod, Scheme};

const PERIOD_US: u32 = 1250; // sinc 64: 800 Hz
const BUDGET_NS: f64 = 625_000.0; // the default: half the sample period

type TrueTips = Arc<Mutex<HashMap<u32, DVec3>>>;

fn scene(name: &str) -> Scene {
    Scene::from_file(&Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes").join(name)).unwrap()
}

/// Starts the scene's firmware on a pty, keeping the true tip of every sample by its timestamp.
fn start(scene: Scene, link: Option<&Path>) -> (PtySimulator, TrueTips) {
    let tips: TrueTips = Arc::default();
    let mut firmware = Firmware::new(scene).unwrap();
    let sink = Arc::clone(&tips);
    firmware.set_truth_sink(TruthSink(Box::new(move |t| {
        sink.lock().unwrap().insert(t.timestamp_us, t.shape.tip());
    })));
    let mut sim = PtySimulator::start(firmware).unwrap();
    if let Some(link) = link {
        sim = sim.with_symlink(link).unwrap();
    }
    (sim, tips)
}

fn temp(name: &str) -> PathBuf {
    std::env::temp_dir().join(format!("rodshape-pty-{}-{name}", std::process::id()))
}

fn config(seconds: f64) -> DaemonConfig {
    DaemonConfig {
        duration: Some(Duration::from_secs_f64(seconds)),
        ..DaemonConfig::pinned(Scheme::Rk4, 16, BUDGET_NS)
    }
}

/// Runs the daemon with a recorder on `record` (and nothing else) for `seconds`.
fn run_recorded(rod: &Rod, source: SerialSource, seconds: f64, record: &Path) -> Summary {
    let recorder = Recorder::create(record, &rod.to_toml_string(), BUDGET_NS, Clock::new()).unwrap();
    let sinks: Vec<Box<dyn Sink>> = vec![Box::new(recorder)];
    Daemon::new(config(seconds))
        .with_sinks(sinks)
        .run(rod, Box::new(source), Arc::new(AtomicBool::new(false)))
        .unwrap()
}

fn reader_config(port: &str) -> ReaderConfig {
    let mut c = ReaderConfig::new(port, Protocol::Bota);
    // Safety nets, not thresholds: a loaded machine may starve the reader for seconds,
    // and the stop at the end must be acknowledged for the counts to be final.
    c.watchdog = Duration::from_secs(60);
    c.ack_timeout = Duration::from_secs(20);
    c
}

/// The raw wrench lines of a recording: (seq, host time, read time, sensor time).
fn wrenches(record: &Path) -> Vec<(u64, f64, f64, u32)> {
    let text = std::fs::read_to_string(record).unwrap();
    text.lines()
        .filter(|l| l.starts_with("{\"type\":\"wrench\""))
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            (
                v["seq"].as_u64().unwrap(),
                v["host_time"].as_f64().unwrap(),
                v["read_time"].as_f64().unwrap(),
                v["sensor_time"].as_u64().unwrap() as u32,
            )
        })
        .collect()
}

/// The shape lines of a recording: (sensor time, tip, flags, compute_ns, wrench finite).
fn shapes(record: &Path) -> Vec<(u32, DVec3, Vec<String>, f64)> {
    let text = std::fs::read_to_string(record).unwrap();
    text.lines()
        .filter(|l| l.starts_with("{\"type\":\"shape\""))
        .map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            let tip: Vec<f64> = crate::common::json_f64s(&v["tip"]["position"]);
            let wrench = v["wrench"].as_array().unwrap();
            assert!(wrench.iter().all(|x| x.as_f64().is_some_and(f64::is_finite)), "{l}");
            let flags = v["flags"]
                .as_array()
                .unwrap()
                .iter()
                .map(|f| f.as_str().unwrap().to_owned())
                .collect();
            (
                v["sensor_time"].as_u64().unwrap() as u32,
                DVec3::from_slice(&tip),
                flags,
                v["compute_ns"].as_f64().unwrap(),
            )
        })
        .collect()
}

/// Sensor-made = decoded + rejected by the decoder + lost by the timestamps + the
/// samples before the first and after the last valid frame; decoded = estimated +
/// shed + rejected; every decoded frame recorded, every estimate recorded.
fn assert_accounted(sim: &PtySimulator, s: &Summary, record: &Path) {
    assert!(!sim.stats().streaming, "the daemon's close stopped the stream: {s}");
    // The reader configures the sensor, which restarts its stream: count the last stream.
    let stream = sim.stats().firmware.last_stream;
    let gap = |a: u32, b: u32| u64::from(b.wrapping_sub(a)) / u64::from(PERIOD_US);
    let c = &s.source;
    let head = gap(stream.first_timestamp_us.unwrap(), c.first_sensor_time_us.unwrap());
    let tail = gap(c.last_sensor_time_us.unwrap(), stream.last_timestamp_us.unwrap());
    let f = &c.faults;
    assert!(rodshape::daemon::accounting_holds(s), "{s}");
    assert_eq!(f.frames, s.decoded + c.skipped, "{s}");
    let recorder = s.sink("recorder").unwrap();
    assert_eq!((recorder.raw, recorder.raw_dropped), (s.decoded, 0), "{s}");
    assert_eq!((recorder.estimates, recorder.dropped), (s.estimated, 0), "{s}");
    // The file holds them all, in order, with sample numbers counting up by one.
    let raw = wrenches(record);
    assert_eq!(raw.len() as u64, s.decoded, "{s}");
    assert!(raw.windows(2).all(|w| w[1].0 == w[0].0 + 1), "{s}");
    assert_eq!(shapes(record).len() as u64, s.estimated, "{s}");
    assert_eq!(
        f.frames + f.non_finite + f.lost_samples + head + tail,
        stream.frames_generated,
        "{s}\n{stream:?}"
    );
}

/// Deadline misses (arrival to hand-off over the budget) are counted, and flagged on
/// exactly as many estimates. (Not asserted zero: a thread preempted on a loaded
/// 2-core machine misses, and the count is what the daemon must report, not hide.)
fn assert_misses_flagged(lines: &[(u32, DVec3, Vec<String>, f64)], s: &Summary) {
    let flagged = lines
        .iter()
        .filter(|l| l.2.iter().any(|f| f == "deadline_miss"))
        .count() as u64;
    assert_eq!(flagged, s.misses, "{s}");
}

#[test]
fn pty_800hz_every_sample_accounted_tip_on_the_truth() {
    let (sim, tips) = start(scene("bota-sine.toml"), None);
    let record = temp("clean.jsonl");
    let rod: Rod = scene("bota-sine.toml").rod;
    let source = SerialSource::open(reader_config(sim.slave_path())).unwrap();
    let summary = run_recorded(&rod, source, 3.0, &record);
    eprintln!("{summary}");
    assert_accounted(&sim, &summary, &record);
    assert!(summary.source.faults.is_clean(), "{summary}");
    let lines = shapes(&record);
    assert!(lines.len() > 100, "{summary}");
    assert_misses_flagged(&lines, &summary);
    // The stream is the true wrench in f32, so the tip is the truth up to rk4/16's
    // error (~1e-6 L) and f32 rounding; no sensor noise in this scene.
    let tips = tips.lock().unwrap();
    let worst = lines
        .iter()
        .map(|(t, tip, _, _)| (*tip - tips[t]).length())
        .fold(0.0, f64::max);
    assert!(worst < 1e-5, "estimated tip {worst:e} m from the truth");
    sim.stop().unwrap();
    std::fs::remove_file(&record).unwrap();
}

#[test]
fn pty_faults_are_counted_and_never_published_as_nan() {
    let (sim, tips) = start(scene("bota-faults.toml"), None);
    let record = temp("faults.jsonl");
    let scene = scene("bota-faults.toml");
    let mut reader = reader_config(sim.slave_path());
    reader.mounting = scene.mounting; // the sensor sits in the scene's mounting
    let source = SerialSource::open(reader).unwrap();
    let summary = run_recorded(&scene.rod, source, 3.0, &record);
    eprintln!("{summary}");
    assert_accounted(&sim, &summary, &record);
    assert!(summary.source.bursts > 0, "the scene's bursts: {summary}");
    let f = &summary.source.faults;
    assert!(
        f.crc_errors > 0 && f.bytes_skipped > 0 && f.lost_samples > 0,
        "{summary}"
    );
    let lines = shapes(&record);
    assert!(!lines.is_empty());
    assert_misses_flagged(&lines, &summary);
    // With noise, bias and drift on, the tip is near the truth, not on it: the
    // scene's bias (0.31 N, 4e-3 N·m on a 1 m rod of EI 1) moves it by a few cm at most.
    let tips = tips.lock().unwrap();
    for (t, tip, _, _) in &lines {
        assert!(tip.is_finite());
        assert!((*tip - tips[t]).length() < 0.2, "{tip} vs {}", tips[t]);
    }
    sim.stop().unwrap();
    std::fs::remove_file(&record).unwrap();
}

/// The USB adapter's 16 ms bursts (13 frames a read at 800 Hz): every frame is
/// decoded, estimated and recorded, and each gets its own host time from the sensor's
/// clock, a period apart, though the frames of one read share their read time.
#[test]
fn pty_bursts_every_frame_estimated_each_with_its_own_time() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes");
    let text = std::fs::read_to_string(dir.join("bota-sine.toml")).unwrap() + "\n[effects.burst]\nperiod_ms = 16.0\n";
    let scene = Scene::from_toml_str(&text, &dir).unwrap();
    let rod = scene.rod.clone();
    let (sim, tips) = start(scene, None);
    let record = temp("bursts.jsonl");
    let source = SerialSource::open(reader_config(sim.slave_path())).unwrap();
    let summary = run_recorded(&rod, source, 3.0, &record);
    eprintln!("{summary}");
    assert_accounted(&sim, &summary, &record);
    assert!(summary.source.faults.is_clean(), "{summary}");
    assert!(summary.source.bursts > 50, "{summary}");
    assert_eq!(
        summary.shed, 0,
        "13 frames of 2 us each do not overload a 625 us budget: {summary}"
    );
    let raw = wrenches(&record);
    let shared_read = raw.windows(2).filter(|w| w[1].2 == w[0].2).count();
    assert!(
        shared_read > raw.len() / 2,
        "most frames share a read: {shared_read} of {}",
        raw.len()
    );
    // Host times: increasing, never after the read, and a sensor period apart within a burst
    // once the fit has seen the least-delayed frame (the first bursts).
    for w in raw.windows(2) {
        assert!(w[1].1 >= w[0].1 && w[1].1 <= w[1].2 + 1e-9, "{w:?}");
    }
    let late: Vec<_> = raw[raw.len() / 2..].windows(2).filter(|w| w[1].2 == w[0].2).collect();
    for w in &late {
        let dt = w[1].1 - w[0].1;
        let ds = f64::from(w[1].3.wrapping_sub(w[0].3)) * 1e-6;
        assert!((dt - ds).abs() < 2e-5, "host {dt} s vs sensor {ds} s apart");
    }
    let lines = shapes(&record);
    let tips = tips.lock().unwrap();
    let worst = lines
        .iter()
        .map(|(t, tip, _, _)| (*tip - tips[t]).length())
        .fold(0.0, f64::max);
    assert!(worst < 1e-5, "estimated tip {worst:e} m from the truth");
    sim.stop().unwrap();
    std::fs::remove_file(&record).unwrap();
}

#[test]
fn unplugged_sensor_is_found_again() {
    let link = temp("sensor-link");
    let (first, _) = start(scene("bota-sine.toml"), Some(&link));
    let record = temp("replug.jsonl");
    let rod = scene("bota-sine.toml").rod;
    let source = SerialSource::open(reader_config(link.to_str().unwrap())).unwrap();
    let daemon = {
        let record = record.clone();
        std::thread::spawn(move || run_recorded(&rod, source, 5.0, &record))
    };
    std::thread::sleep(Duration::from_millis(1500));
    first.stop().unwrap(); // unplugged: the pty and the link are gone
    std::thread::sleep(Duration::from_millis(700));
    let (second, _) = start(scene("bota-sine.toml"), Some(&link)); // plugged in again, same path
    let summary = daemon.join().unwrap();
    eprintln!("{summary}");
    assert!(summary.source.reconnects >= 1, "{summary}");
    // Sample numbers keep counting across the reconnect: they identify samples in the run.
    let raw = wrenches(&record);
    assert!(raw.windows(2).all(|w| w[1].0 == w[0].0 + 1), "{summary}");
    // Samples came from both sensors: the second one's clock starts again at 0.
    let lines = shapes(&record);
    let restarts = lines.windows(2).filter(|w| w[1].0 < w[0].0).count();
    assert!(restarts >= 1, "no samples after the replug: {summary}");
    second.stop().unwrap();
    std::fs::remove_file(&record).unwrap();
}

/// A process spawned while a simulated sensor runs (by any thread of the process: a test
/// running beside, a subprocess) does not keep its pty open: stopping the simulator still
/// unplugs the sensor for its reader. serialport's `TTYPort::pair` opens both ends without
/// close-on-exec, so such a child kept the master open for its whole life, the slave was
/// never hung up, and `unplugged_sensor_is_found_again` failed now and then (no reconnect:
/// a Python peer or a `rodshape` of another test held the pty).
#[test]
fn a_process_spawned_meanwhile_does_not_keep_the_sensor_plugged_in() {
    let (sim, _) = start(scene("bota-sine.toml"), None);
    let mut child = Command::new("sleep").arg("30").spawn().unwrap();
    let mut port = std::fs::File::open(sim.slave_path()).unwrap();
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        use std::io::Read;
        let mut buf = [0u8; 4096];
        // Frames until the master is closed, then end of file or EIO: the hang-up.
        let end = loop {
            match port.read(&mut buf) {
                Ok(0) => break "end of file".to_string(),
                Ok(_) => continue,
                Err(e) => break e.to_string(),
            }
        };
        let _ = tx.send(end);
    });
    std::thread::sleep(Duration::from_millis(200));
    sim.stop().unwrap();
    let seen = rx.recv_timeout(Duration::from_secs(10));
    child.kill().unwrap();
    child.wait().unwrap();
    assert!(
        seen.is_ok(),
        "the reader never saw the sensor unplugged while a child process lived"
    );
}

/// A sensor that is not there yet (plugged in a moment later) is waited for, with the
/// reconnect's back-off, and then read.
#[test]
fn a_sensor_plugged_in_after_the_start_is_waited_for() {
    let link = temp("later-link");
    let _ = std::fs::remove_file(&link);
    let mut daemon = Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args([
            "run",
            "--format",
            "jsonl",
            "--duration",
            "4",
            "--wait-for-sensor",
            "60",
            "--sensor",
        ])
        .arg(format!("bota:{}", link.display()))
        .args(["--rod", concat!(env!("CARGO_MANIFEST_DIR"), "/calib/example-rod.toml")])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // The sensor is plugged in once the daemon says it waits (after its planning, which
    // takes longer on a loaded machine), not after a fixed sleep: its stderr is read on a
    // thread, line by line, and handed over.
    let stderr_pipe = daemon.stderr.take().unwrap();
    let (lines_tx, lines_rx) = std::sync::mpsc::channel::<String>();
    let reader = std::thread::spawn(move || {
        use std::io::BufRead;
        for line in std::io::BufReader::new(stderr_pipe).lines().map_while(Result::ok) {
            let _ = lines_tx.send(line);
        }
    });
    let mut stderr = String::new();
    while !stderr.contains("waiting for the sensor") {
        // A safety net, not a timing threshold: the daemon waits up to 60 s itself.
        match lines_rx.recv_timeout(Duration::from_secs(60)) {
            Ok(line) => stderr.push_str(&(line + "\n")),
            Err(e) => panic!("the daemon never said it waits for the sensor ({e}): {stderr}"),
        }
    }
    let (sim, _) = start(scene("bota-sine.toml"), Some(&link));
    let out = daemon.wait_with_output().unwrap();
    reader.join().unwrap();
    stderr.extend(lines_rx.try_iter().map(|l| l + "\n"));
    assert!(out.status.success(), "{stderr}");
    assert!(stderr.contains("found"), "{stderr}");
    assert!(String::from_utf8_lossy(&out.stdout).lines().count() > 100, "{stderr}");
    sim.stop().unwrap();
}

#[test]
fn cli_against_a_pty_exits_zero_with_the_summary() {
    let (sim, _) = start(scene("bota-sine.toml"), None);
    let out = Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args([
            "run",
            "--sensor",
            &format!("bota:{}", sim.slave_path()),
            "--duration",
            "1.5",
            "--format",
            "jsonl",
        ])
        .args(["--rod", concat!(env!("CARGO_MANIFEST_DIR"), "/calib/example-rod.toml")])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("bota sensor on /dev/pts/") && stderr.contains("rodshape run summary"),
        "{stderr}"
    );
    assert!(String::from_utf8_lossy(&out.stdout).lines().count() > 100, "{stderr}");
    sim.stop().unwrap();
}
