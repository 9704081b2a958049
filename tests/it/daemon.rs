//! The daemon end to end on simulated sensors in process: every sample
//! accounted for, estimates that follow the true tip, flags and rejections
//! counted, recordings that replay bit for bit. (Through a real pseudo-terminal:
//! tests/it/daemon_pty.rs.)

use std::path::Path;
use std::process::Command;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use rodshape::daemon::source::SimSource;
use rodshape::daemon::{Daemon, DaemonConfig, Summary};
use rodshape::scene::Scene;
use rodshape::{Rod, Scheme};

fn run_scene(scene_file: &str, seconds: f64) -> (Rod, Summary) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("calib/scenes")
        .join(scene_file);
    let scene = Scene::from_file(&path).unwrap();
    let rod = scene.rod.clone();
    let source = SimSource::new(scene, scene_file.into()).unwrap();
    let config = DaemonConfig {
        duration: Some(Duration::from_secs_f64(seconds)),
        ..DaemonConfig::pinned(Scheme::Rk4, 16, 625_000.0)
    };
    let summary = Daemon::new(config)
        .run(&rod, Box::new(source), Arc::new(AtomicBool::new(false)))
        .unwrap();
    (rod, summary)
}

/// decoded = estimated + shed + rejected; the decoder's frames = decoded + those the
/// source still held when it closed.
fn assert_accounted(s: &Summary) {
    assert!(rodshape::daemon::accounting_holds(s), "{s}");
    assert_eq!(s.source.faults.frames, s.decoded + s.source.skipped, "{s}");
}

#[test]
fn clean_stream_every_sample_accounted_and_on_the_true_tip() {
    let (_, s) = run_scene("bota-sine.toml", 2.0);
    assert_accounted(&s);
    // 800 Hz for 2 s: every frame is decoded and estimated, none skipped.
    assert!(s.source.faults.frames > 1000, "{s}");
    assert_eq!(s.shed, 0, "{s}");
    assert!(s.source.faults.is_clean(), "{s}");
    assert_eq!(s.rejected_wrench + s.non_finite_shape, 0);
    // The stream is the true wrench in f32: the tip is the truth to f32 round-off
    // times the map's sensitivity, far under the scheme's own error (rk4/16 ~ 1e-6 L).
    let d = s.max_tip_deviation.unwrap();
    assert!(d < 2e-6, "tip {d:e} m from the truth");
    // Misses are measured, not asserted away: a loaded machine may preempt a thread.
    assert!(s.misses <= s.estimated);
}

#[test]
fn faulty_stream_counts_every_fault_and_never_publishes_nan() {
    let (_, s) = run_scene("bota-faults.toml", 3.0);
    assert_accounted(&s);
    let f = &s.source.faults;
    assert!(f.crc_errors > 0 && f.bytes_skipped > 0 && f.lost_samples > 0, "{s}");
    assert!(s.max_tip_deviation.unwrap().is_finite());
}

#[test]
fn cli_runs_on_the_embedded_default_records_and_replays() {
    let dir = std::env::temp_dir().join(format!("rodshape-daemon-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let record = dir.join("run.jsonl");
    let out = Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args([
            "run",
            "--duration",
            "1.5",
            "--format",
            "jsonl",
            "--stats-every",
            "0.5",
            "--record",
        ])
        .arg(&record)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("planned in") && stderr.contains("rodshape run summary"),
        "{stderr}"
    );
    assert!(stderr.contains(" Hz | tip ["), "no status line: {stderr}");
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert!(lines.len() > 100, "{} estimates in 1.5 s at 800 Hz", lines.len());
    let mut last_seq = None;
    for v in &lines {
        for key in [
            "seq",
            "host_time",
            "sensor_time",
            "wrench",
            "scheme",
            "segments",
            "compute_ns",
            "positions",
            "tip",
            "flags",
        ] {
            assert!(v.get(key).is_some(), "{v} lacks {key}");
        }
        let n = v["segments"].as_u64().unwrap() as usize;
        assert_eq!(v["positions"].as_array().unwrap().len(), n + 1);
        assert_eq!(v["tip"]["position"], v["positions"][n]);
        let seq = v["seq"].as_u64().unwrap();
        assert!(last_seq.is_none_or(|l| seq > l), "sequence goes forward");
        last_seq = Some(seq);
        let tip: Vec<f64> = crate::common::json_f64s(&v["tip"]["position"]);
        let truth: Vec<f64> = crate::common::json_f64s(&v["true_tip"]);
        let d = tip.iter().zip(&truth).map(|(a, b)| (a - b).powi(2)).sum::<f64>().sqrt();
        assert!(
            d < 1e-5,
            "seq {seq}: {d} m off the true tip with {}/{}; {stderr}",
            v["scheme"],
            v["segments"]
        );
    }
    // The recording replays to the same shapes, bit for bit.
    let replay = Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .arg("replay")
        .arg(&record)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&replay.stderr);
    assert!(replay.status.success(), "{stderr}");
    assert!(
        stderr.contains(&format!(
            "{0} of {0} published shapes reproduced bit for bit",
            lines.len()
        )),
        "{stderr}"
    );
    // Replay recomputes every recorded sample, the skipped ones too.
    let replayed = String::from_utf8(replay.stdout).unwrap();
    let recorded = std::fs::read_to_string(&record).unwrap();
    let raw = recorded
        .lines()
        .filter(|l| l.starts_with("{\"type\":\"wrench\""))
        .count();
    assert_eq!(replayed.lines().count(), raw);
    assert!(raw >= lines.len());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_arguments_are_clear_errors() {
    for (args, needle) in [
        (&["run", "--sensor", "usb0"][..], "expected bota:PORT"),
        // An unknown kind names every kind there is, csv: and ros2: included.
        (
            &["run", "--sensor", "foo:bar"][..],
            "no sensor kind \"foo\"; expected bota:PORT[@BAUD], robotiq:PORT, ati:IP[:PORT], sim:SCENE.toml, ros2:/TOPIC[@HZ] or csv:FILE[,realtime]",
        ),
        (
            &[
                "run",
                "--sensor",
                "bota:/dev/rodshape-no-such-port",
                "--duration",
                "1",
                "--wait-for-sensor",
                "0",
            ][..],
            "cannot open /dev/rodshape-no-such-port",
        ),
        (
            &[
                "run",
                "--sensor",
                "bota:/dev/rodshape-no-such-port",
                "--wait-for-sensor",
                "0.5",
            ][..],
            "no sensor after waiting",
        ),
        (&["run", "--duration", "1e30"][..], "at most"),
        (&["run", "--stats-every", "1e30"][..], "--stats-every"),
        (&["run", "--stats-every", "nan"][..], "--stats-every"),
        (&["run", "--tip-error", "nan"][..], "--tip-error"),
        (&["run", "--accuracy=-1"][..], "--tip-error"),
        (
            &["run", "--publish-hz", "0", "--publish", "udp://127.0.0.1:9"][..],
            "--publish-hz",
        ),
        (&["run", "--publish", "udp://127.0.0.1"][..], "the port is missing"),
        (&["run", "--sinc", "0"][..], "--sinc"),
        (
            &[
                "run",
                "--publish",
                "udp://127.0.0.1:9",
                "--scheme",
                "rk4",
                "--segments",
                "2048",
            ][..],
            "more than the 65507 UDP",
        ),
        (&["run", "--wait-for-sensor=-1"][..], "--wait-for-sensor"),
        (
            &["run", "--budget-us", "0.001", "--duration", "1"][..],
            "no configuration fits a budget",
        ),
        (
            &["run", "--publish", "tcp://x:1", "--duration", "1"][..],
            "expected udp://HOST:PORT",
        ),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_rodshape"))
            .args(args)
            .output()
            .unwrap();
        assert!(!out.status.success(), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
}

/// A source that delivers `batches` reads of `size` samples each, one read every `pause`,
/// claiming a sample period of `period` s.
struct BatchSource {
    batches: usize,
    size: usize,
    period: f64,
    pause: Duration,
    next: u64,
}

impl rodshape::daemon::source::Source for BatchSource {
    fn poll(
        &mut self,
        timeout: Duration,
        out: &mut Vec<rodshape::sensor::WrenchSample>,
        _log: &rodshape::daemon::source::Log,
    ) -> usize {
        if self.batches == 0 {
            std::thread::sleep(timeout);
            return 0;
        }
        std::thread::sleep(self.pause);
        self.batches -= 1;
        let now = std::time::Instant::now();
        for _ in 0..self.size.min(out.capacity() - out.len()) {
            let w = rodshape::BaseWrench::from_array([0.0, 0.3, 0.0, 0.0, 0.0, 0.3]);
            out.push(rodshape::sensor::WrenchSample {
                sequence: self.next,
                ..rodshape::sensor::WrenchSample::at(now, w)
            });
            self.next += 1;
        }
        self.size
    }
    fn counters(&self) -> rodshape::daemon::source::SourceCounters {
        Default::default()
    }
    fn sample_period(&self) -> f64 {
        self.period
    }
    fn describe(&self) -> String {
        "batches".into()
    }
}

fn run_batches(source: BatchSource, budget_ns: f64) -> Summary {
    use rodshape::daemon::{Daemon, Sink};
    use rodshape::output::Clock;
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap();
    let record = std::env::temp_dir().join(format!("rodshape-batches-{}-{budget_ns}.jsonl", std::process::id()));
    let recorder =
        rodshape::recording::Recorder::create(&record, &rod.to_toml_string(), budget_ns, Clock::new()).unwrap();
    let sinks: Vec<Box<dyn Sink>> = vec![Box::new(recorder)];
    // The batches come far faster than their stated period (that is the test), so a
    // ring of one second at that period holds little more than one batch:
    // a recorder slowed by a loaded machine would drop (counted) what this test wants
    // recorded. Its ring holds the whole run instead.
    let config = DaemonConfig {
        duration: Some(Duration::from_millis(1500)),
        ring_seconds: 5.0,
        ..DaemonConfig::pinned(Scheme::Rk4, 16, budget_ns)
    };
    let s = Daemon::new(config)
        .with_sinks(sinks)
        .run(&rod, Box::new(source), Arc::new(AtomicBool::new(false)))
        .unwrap();
    let _ = std::fs::remove_file(&record);
    assert!(rodshape::daemon::accounting_holds(&s), "{s}");
    assert_eq!(
        s.sink("recorder").unwrap().raw,
        s.decoded,
        "the recorder gets every sample: {s}"
    );
    s
}

/// Under real overload (samples claimed faster than one estimate takes) the oldest of
/// each read are shed, counted, and the recorder still gets them all.
#[test]
fn overload_sheds_the_oldest_and_counts_them() {
    let s = run_batches(
        BatchSource {
            batches: 20,
            size: 1000,
            period: 1e-8,
            pause: Duration::from_millis(10),
            next: 0,
        },
        20_000.0,
    );
    eprintln!("{s}");
    assert_eq!(s.decoded, 20_000, "{s}");
    assert!(s.shed > 10_000 && s.estimated > 0, "{s}");
}

/// A backlog left by a pause (a read of 800 samples at 1 kHz: under a second, but far
/// over the budget to clear) while the machine keeps up is estimated whole, not shed.
#[test]
fn a_backlog_after_a_pause_is_cleared_not_shed() {
    let s = run_batches(
        BatchSource {
            batches: 5,
            size: 800,
            period: 1e-3,
            pause: Duration::from_millis(50),
            next: 0,
        },
        500_000.0,
    );
    eprintln!("{s}");
    assert_eq!((s.decoded, s.shed), (4000, 0), "{s}");
}
