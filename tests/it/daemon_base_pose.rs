//! `--base-pose`: the daemon takes the newest base orientation per sample from a live
//! UDP stream, end to end against the simulator's truth (the in-process simulator plays
//! the robot too: it publishes its `[base_tilt]` as the stream), flags `stale_gravity` when
//! the stream stalls, records each shape's gravity so a replay reproduces it bit for
//! bit, and refuses what it cannot read before planning. Also `run --internal`.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use glam::DVec3;
use rodshape::daemon::base_pose::BasePoseStream;
use rodshape::daemon::source::SimSource;
use rodshape::daemon::{Daemon, DaemonConfig, Sink, Summary};
use rodshape::internal::{InternalLoad, internal_loads};
use rodshape::output::Clock;
use rodshape::publish::JsonLines;
use rodshape::scene::Scene;
use rodshape::scene::pose::BasePoseTable;
use rodshape::{BaseWrench, Estimator, Rod, Scheme};
use serde_json::Value;

use crate::common::{daemon_json_lines, json_vec3 as vec3};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("rodshape-base-pose-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// The tilting scene of calib/scenes (a heavy rod turned +-40 degrees about y), faster:
/// 0.5 Hz, so that a gravity a few samples old would be seen.
fn tilting(table: Option<BasePoseTable>) -> Scene {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes");
    let text = std::fs::read_to_string(dir.join("bota-tilt.toml"))
        .unwrap()
        .replace("frequency_hz = 0.2", "frequency_hz = 0.5");
    let mut scene = Scene::from_toml_str(&text, &dir).unwrap();
    scene.base_pose = table;
    scene
}

/// Runs the scene for `seconds`, its base poses on a UDP stream when `live`, JSON lines
/// into a file; returns the summary and the lines.
fn run_scene(scene: Scene, live: bool, seconds: f64, dir: &Path) -> (Summary, Vec<Value>) {
    let rod = scene.rod.clone();
    let out = dir.join(format!("live-{live}.jsonl"));
    let sinks: Vec<Box<dyn Sink>> = vec![Box::new(
        JsonLines::new(std::fs::File::create(&out).unwrap(), Clock::new()).named("file"),
    )];
    let config = DaemonConfig {
        duration: Some(Duration::from_secs_f64(seconds)),
        ..DaemonConfig::pinned(Scheme::Rk4, 32, 625_000.0)
    };
    let stop = Arc::new(AtomicBool::new(false));
    let summary = if live {
        let poses = BasePoseStream::udp(
            "127.0.0.1:0".parse().unwrap(),
            rodshape::daemon::base_pose::Sender::First,
        )
        .unwrap();
        let source = SimSource::new(scene, "tilt".into())
            .unwrap()
            .with_base_pose(poses.udp_address().unwrap())
            .unwrap();
        Daemon::new(config)
            .with_sinks(sinks)
            .with_base_pose(Some(poses))
            .run(&rod, Box::new(source), stop)
            .unwrap()
    } else {
        let source = SimSource::new(scene, "tilt".into()).unwrap();
        Daemon::new(config)
            .with_sinks(sinks)
            .run(&rod, Box::new(source), stop)
            .unwrap()
    };
    let lines = daemon_json_lines(&out, &summary, "file");
    (summary, lines)
}

fn is_stale(line: &Value) -> bool {
    line["flags"].as_array().unwrap().iter().any(|f| f == "stale_gravity")
}

/// The sample's instant on the simulator's clock: its Bota timestamp (µs from boot).
fn sample_time(line: &Value) -> f64 {
    line["sensor_time"].as_u64().unwrap() as f64 * 1e-6
}

#[test]
fn live_base_poses_follow_the_simulators_truth() {
    let dir = scratch("truth");
    let (live, lines) = run_scene(tilting(Some(BasePoseTable::default())), true, 1.5, &dir);
    let (fixed, _) = run_scene(tilting(None), false, 1.5, &dir);
    eprintln!("{live}");
    let poses = live.base_pose.unwrap();
    assert!(poses.accepted > 1000 && poses.rejected == 0, "{live}");
    // Every sample is paired with the newest orientation the reader thread had taken. Which
    // one that is depends on how soon the machine woke that thread (on a loaded machine the
    // sample often comes first and the previous pose holds), so what is checked is what
    // holds at any load: the poses never go back, and every shape is as far from the truth
    // as its pose's age explains. How many had their own instant's pose is printed.
    let mut own = 0;
    let mut own_worst: f64 = 0.0;
    let mut worst: f64 = 0.0;
    let mut near_worst: f64 = 0.0;
    let mut oldest: f64 = 0.0;
    let mut last_pose = f64::NEG_INFINITY;
    for l in &lines {
        let deviation = (vec3(&l["tip"]["position"]) - vec3(&l["true_tip"])).length();
        worst = worst.max(deviation);
        assert!(l["gravity"].is_array(), "every line says its gravity: {l}");
        if l["base_pose_t"].is_null() {
            assert!(is_stale(l), "before the first pose: stale");
            continue;
        }
        let t_pose = l["base_pose_t"].as_f64().unwrap();
        assert!(
            t_pose >= last_pose,
            "the newest pose never goes back: {t_pose} after {last_pose}"
        );
        last_pose = t_pose;
        let age = t_pose - sample_time(l);
        oldest = oldest.max(-age);
        // The truth's own gravity to the f32 of the sensor frames, and past that the gravity
        // turning at most 40 deg x 2 pi 0.5 Hz = 2.2 rad/s, which moves this tip by under
        // 0.4 m/s x the age (at 2.5 ms: 0.31 deg, 1e-3 m).
        assert!(
            deviation < 2e-6 + 0.4 * age.abs(),
            "{deviation:e} m with a pose {age:e} s away: {l}"
        );
        if age.abs() < 1e-6 {
            own += 1;
            own_worst = own_worst.max(deviation);
        } else if age.abs() < 2.6e-3 {
            near_worst = near_worst.max(deviation);
        }
    }
    let fraction = own as f64 / lines.len() as f64;
    eprintln!(
        "{} estimates: {:.1}% with their own instant's orientation (tip within {own_worst:.1e} m of the truth); \
         within 2 samples {near_worst:.1e} m; the oldest pose {:.1} ms; worst of all {worst:.1e} m; \
         with the rod file's gravity {:.1e} m",
        lines.len(),
        100.0 * fraction,
        oldest * 1e3,
        fixed.max_tip_deviation.unwrap()
    );
    assert!(lines.len() > 1000, "{live}");
    assert!(own > 0, "some sample met its own instant's pose: {live}");
    assert!(own_worst < 2e-6, "{own_worst:e}");
    assert!(fixed.max_tip_deviation.unwrap() > 1e-2, "{fixed}");
    assert_eq!(live.stale_gravity, lines.iter().filter(|l| is_stale(l)).count() as u64);
    // Only the first samples, before the reader thread took the first pose.
    let first_fresh = lines.iter().position(|l| !is_stale(l)).unwrap();
    assert!(lines[first_fresh..].iter().all(|l| !is_stale(l)), "{live}");
    assert!(live.stale_gravity < 100, "{live}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_stalled_pose_stream_flags_stale_gravity() {
    let dir = scratch("stall");
    let table = BasePoseTable {
        stall_after_s: Some(0.3),
        ..BasePoseTable::default()
    };
    let (summary, lines) = run_scene(tilting(Some(table)), true, 0.8, &dir);
    eprintln!("{summary}");
    // Staleness runs on the host's clock: a sample is stale when it arrived over 100 ms after
    // the newest pose did. On a loaded machine the simulator may fall behind its own clock
    // and catch up, so the samples' arrivals (their host_time: the in-process source has no
    // mapping) are what the windows are drawn on. The last pose arrived no later than the
    // first estimate that took it, shortly after that sample's arrival.
    let last_pose = lines
        .iter()
        .filter_map(|l| l["base_pose_t"].as_f64())
        .fold(0.0, f64::max);
    assert!(
        (0.29..=0.3).contains(&last_pose),
        "the stream stalls at 0.3 s: {last_pose}"
    );
    let first_with_last = lines
        .iter()
        .position(|l| l["base_pose_t"].as_f64() == Some(last_pose))
        .unwrap();
    let last_arrival = lines[first_with_last]["host_time"].as_f64().unwrap();
    let (mut before, mut after) = (0, 0);
    for l in &lines {
        let t = sample_time(l);
        let since_last = l["host_time"].as_f64().unwrap() - last_arrival;
        // (The reader thread's first wake-up may come late on a loaded machine: from 0.1 s.)
        if (0.1..0.29).contains(&t) {
            before += 1;
            assert!(!is_stale(l), "the stream runs at {t} s: {l}");
        }
        // (50 ms for the estimate of that sample to come after its arrival.)
        if since_last > 0.1 + 0.05 {
            after += 1;
            assert!(
                is_stale(l),
                "the last pose is over 100 ms old at {t} s ({since_last} s after its sample): {l}"
            );
            assert!(l["base_pose_t"].as_f64().unwrap() <= 0.3, "the last pose holds");
        }
    }
    assert!(before > 50 && after > 100, "{before} {after}");
    assert_eq!(
        summary.stale_gravity,
        lines.iter().filter(|l| is_stale(l)).count() as u64
    );
    assert!(
        summary.to_string().contains("estimates flagged stale_gravity"),
        "{summary}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

fn rodshape(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args(args)
        .output()
        .unwrap()
}

#[test]
fn bad_base_pose_streams_are_refused_before_planning() {
    for (spec, says) in [
        ("udp://localhost:9870", "is a name"),
        ("udp://192.168.10.20:9870", "not a loopback address"),
        ("udp://127.0.0.1", "port"),
        ("http://127.0.0.1:9870", "expected udp://"),
    ] {
        let o = rodshape(&["run", "--duration", "0.2", "--base-pose", spec]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success(), "{spec}");
        assert!(err.contains(says), "{spec}: {err}");
        assert!(!err.contains("planned"), "refused before planning: {err}");
    }
    // The example rod has no mass.
    let o = rodshape(&["run", "--duration", "0.2", "--base-pose", "udp://127.0.0.1:0"]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("no mass"));
    let tilt = Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes/bota-tilt.toml");
    let o = rodshape(&[
        "run",
        "--duration",
        "0.2",
        &format!("--sensor=sim:{}", tilt.display()),
        "--base-pose",
        "udp://127.0.0.1:0",
        "--max-pose-age-ms",
        "0",
    ]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("--max-pose-age-ms 0"));
}

/// The command line end to end: the tilting scene publishes its base orientation to the
/// daemon's stream; the recording keeps each shape's gravity and replays bit for bit.
#[test]
fn run_base_pose_records_and_replays_bit_for_bit() {
    let dir = scratch("cli");
    let scene = Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes/bota-tilt.toml");
    for ext in ["jsonl", "mcap"] {
        let record = dir.join(format!("tilt.{ext}"));
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_rodshape"))
            .args(["run", "--duration", "1", "--format", "none", "--stats-every", "0.5"])
            .args(["--scheme", "rk4", "--segments", "16"])
            .arg(format!("--sensor=sim:{}", scene.display()))
            .args(["--base-pose", "udp://127.0.0.1:0", "--record"])
            .arg(&record)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "{err}");
        assert!(
            err.contains("the simulator publishes its base orientation to udp://127.0.0.1:"),
            "{err}"
        );
        assert!(err.contains("first base pose"), "{err}");
        assert!(err.contains("| base poses "), "the status line: {err}");
        assert!(err.contains("estimates flagged stale_gravity"), "{err}");
        let rec = rodshape::recording::read(&record).unwrap();
        assert!(rec.shapes.len() > 500);
        assert!(
            rec.shapes.iter().all(|s| s.gravity.is_some()),
            "every shape keeps its gravity"
        );
        let first = rec.shapes[10].gravity.unwrap();
        let last = rec.shapes.last().unwrap().gravity.unwrap();
        assert!(
            (DVec3::from_array(first) - DVec3::from_array(last)).length() > 0.1,
            "the base turned: {first:?} {last:?}"
        );
        let r = rodshape(&["replay", "--quiet", record.to_str().unwrap()]);
        let rerr = String::from_utf8_lossy(&r.stderr);
        assert!(r.status.success(), "{ext}: {rerr}");
        let n = rec.shapes.len();
        assert!(
            rerr.contains(&format!("{n} of {n} published shapes reproduced")),
            "{rerr}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `run --internal`: every line carries the internal loads of its shape, the keys of
/// `shape --internal`, equal to them computed from the same wrench; at the base they are
/// the base wrench, at the tip the tip load (a force alone: no moment).
#[test]
fn run_internal_publishes_the_internal_loads() {
    let dir = scratch("internal");
    let out = rodshape(&[
        "run",
        "--duration",
        "0.4",
        "--format",
        "jsonl",
        "--stats-every",
        "0",
        "--scheme",
        "rk4",
        "--segments",
        "16",
        "--internal",
        "--radius",
        "0.01",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let text = String::from_utf8_lossy(&out.stdout);
    let rod = Rod::from_toml_str(&std::fs::read_to_string("calib/example-rod.toml").unwrap())
        .unwrap()
        .with_section(Some(0.01), None)
        .unwrap();
    let mut est = Estimator::new(&rod, Scheme::Rk4, 16).unwrap();
    let mut shape = est.new_shape();
    let mut loads = vec![InternalLoad::default(); 17];
    let mut n = 0;
    for line in text.lines() {
        let v: Value = serde_json::from_str(line).unwrap();
        let w: Vec<f64> = crate::common::json_f64s(&v["wrench"]);
        let wrench = BaseWrench::from_array(w.clone().try_into().unwrap());
        est.estimate(&wrench, &mut shape).unwrap();
        internal_loads(&rod, &wrench, rod.default_gravity(), &shape, &mut loads).unwrap();
        let internal = v["internal"].as_array().unwrap();
        assert_eq!(internal.len(), 17);
        for (got, want) in internal.iter().zip(&loads) {
            assert_eq!(got["s"].as_f64().unwrap(), want.arc_length);
            assert_eq!(vec3(&got["force"]), want.force);
            assert_eq!(vec3(&got["moment"]), want.moment);
            assert_eq!(got["axial_strain"].as_f64().unwrap(), want.axial_strain);
            assert_eq!(got["bending_strain"].as_f64(), want.bending_strain);
            assert_eq!(got["surface_strain"].as_f64(), want.surface_strain);
        }
        // The base carries the base wrench; the tip only the tip force (no moment).
        assert_eq!(vec3(&internal[0]["force"]), DVec3::new(w[0], w[1], w[2]));
        assert_eq!(vec3(&internal[0]["moment"]), DVec3::new(w[3], w[4], w[5]));
        let tip_moment = vec3(&internal[16]["moment"]).length();
        // To the scheme's own error at 16 steps (the tip position enters m(L) = m_b - p(L) x f_b).
        assert!(tip_moment < 1e-6, "{tip_moment:e}");
        n += 1;
    }
    assert!(n > 100, "{n} lines; {err}");
    // Recorded and replayed bit for bit, the internal loads compared too; one changed is found.
    for ext in ["jsonl", "mcap"] {
        let record = dir.join(format!("internal.{ext}"));
        let o = rodshape(&[
            "run",
            "--duration",
            "0.4",
            "--format",
            "none",
            "--stats-every",
            "0",
            "--scheme",
            "rk4",
            "--segments",
            "16",
            "--internal",
            "--radius",
            "0.01",
            "--record",
            record.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let rec = rodshape::recording::read(&record).unwrap();
        assert!(rec.shapes.iter().all(|s| s.internal.len() == 17), "{ext}");
        let r = rodshape(&["replay", "--quiet", record.to_str().unwrap()]);
        let n = rec.shapes.len();
        let rerr = String::from_utf8_lossy(&r.stderr);
        assert!(r.status.success(), "{ext}: {rerr}");
        assert!(
            rerr.contains(&format!("{n} of {n} published shapes reproduced")),
            "{rerr}"
        );
    }
    let record = dir.join("internal.jsonl");
    let text = std::fs::read_to_string(&record).unwrap();
    let at = text.find("\"axial_strain\":").unwrap() + "\"axial_strain\":".len();
    let changed = format!("{}1e-9{}", &text[..at], &text[at..][text[at..].find(',').unwrap()..]);
    std::fs::write(&record, changed).unwrap();
    let r = rodshape(&["replay", "--quiet", record.to_str().unwrap()]);
    let rerr = String::from_utf8_lossy(&r.stderr);
    assert!(!r.status.success() && rerr.contains("internal loads differ"), "{rerr}");
    // Off by default: no key.
    let out = rodshape(&["run", "--duration", "0.2", "--format", "jsonl", "--stats-every", "0"]);
    let first = String::from_utf8_lossy(&out.stdout).lines().next().unwrap().to_owned();
    assert!(!first.contains("\"internal\""), "{first}");
    let _ = std::fs::remove_dir_all(&dir);
}
