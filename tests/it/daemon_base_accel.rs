//! `--base-pose` with the base's linear acceleration: the daemon estimates every sample
//! under the apparent gravity `R^T (g - a)`, end to end over a real UDP socket against the
//! simulator's truth of a rod under that gravity (the test plays the robot controller and
//! sends the datagrams); bad accelerations are refused and counted; a base that turns fast
//! flags its samples `rotating_base`, a still one never.

use std::net::UdpSocket;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use glam::{DQuat, DVec3};
use rodshape::daemon::base_pose::{BasePoseStream, STANDARD_GRAVITY, Sender, apparent_gravity};
use rodshape::daemon::source::SimSource;
use rodshape::daemon::{Daemon, DaemonConfig, Sink, Summary};
use rodshape::output::Clock;
use rodshape::publish::JsonLines;
use rodshape::scene::Scene;
use rodshape::{BaseWrench, Estimator, Rod, Scheme};
use serde_json::Value;

use crate::common::{ScratchFile, daemon_json_lines, json_vec3 as vec3};

const DENSITY: f64 = 0.2;

/// The example rod (1 m, EI = 1 N m²) on a Bota sensor at 800 Hz with a constant tip load,
/// weighing 0.2 kg/m under `gravity` (base frame; `None`: weightless), no sensor effect.
pub(crate) fn scene(gravity: Option<DVec3>, tip_force: [f64; 3]) -> Scene {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes");
    Scene::from_toml_str(&scene_text("../example-rod.toml", gravity, tip_force), &dir).unwrap()
}

/// That scene's text, its rod file at `rod` (relative to the scene's folder, or absolute).
pub(crate) fn scene_text(rod: &str, gravity: Option<DVec3>, tip_force: [f64; 3]) -> String {
    let mut text = format!(
        "rod = {rod:?}\nseed = 1\n[sensor]\nprotocol = \"bota\"\nsinc = 64\n\
         [load]\nkind = \"constant\"\nforce = {tip_force:?}\n"
    );
    if let Some(g) = gravity {
        text += &format!(
            "[effects.gravity]\nlinear_density = {DENSITY:?}\nacceleration = {:?}\n",
            g.to_array()
        );
    }
    text
}

/// The daemon's rod: the scene's, weighing the same under the world's gravity at rest.
pub(crate) fn daemon_rod(scene: &Scene) -> Rod {
    let g = DVec3::new(0.0, 0.0, -STANDARD_GRAVITY);
    match scene.rod.gravity {
        Some(_) => scene.rod.under_gravity(g),
        None => scene.rod.clone().with_gravity(DENSITY, g).unwrap(),
    }
}

/// Runs `scene` for `seconds` with the daemon's base poses on a UDP stream, sent every 2 ms
/// by this test from its own socket: `datagram(t)` at `t` s since the start (a sequence of
/// datagrams per instant). Returns the summary and the JSON lines.
fn run(scene: Scene, seconds: f64, name: &str, datagram: fn(f64) -> Vec<String>) -> (Summary, Vec<Value>) {
    let poses = BasePoseStream::udp("127.0.0.1:0".parse().unwrap(), Sender::First).unwrap();
    let to = poses.udp_address().unwrap();
    let sending = Arc::new(AtomicBool::new(true));
    let robot = {
        let sending = Arc::clone(&sending);
        std::thread::spawn(move || {
            let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
            let t0 = Instant::now();
            while sending.load(Ordering::Acquire) {
                for d in datagram(t0.elapsed().as_secs_f64()) {
                    socket.send_to(d.as_bytes(), to).unwrap();
                }
                std::thread::sleep(Duration::from_millis(2));
            }
        })
    };
    let (summary, lines) = run_with(scene, seconds, name, poses);
    sending.store(false, Ordering::Release);
    robot.join().unwrap();
    (summary, lines)
}

/// Runs `scene` for `seconds` (rk4/32 pinned) with the daemon's base poses from `poses`.
/// Returns the summary and the JSON lines.
pub(crate) fn run_with(scene: Scene, seconds: f64, name: &str, poses: BasePoseStream) -> (Summary, Vec<Value>) {
    let rod = daemon_rod(&scene);
    let out = ScratchFile::new("base-accel", &format!("{name}.jsonl"));
    let sinks: Vec<Box<dyn Sink>> = vec![Box::new(
        JsonLines::new(std::fs::File::create(&out).unwrap(), Clock::new()).named("file"),
    )];
    let config = DaemonConfig {
        duration: Some(Duration::from_secs_f64(seconds)),
        ..DaemonConfig::pinned(Scheme::Rk4, 32, 625_000.0)
    };
    let source = SimSource::new(scene, "accel".into()).unwrap();
    let summary = Daemon::new(config)
        .with_sinks(sinks)
        .with_base_pose(Some(poses))
        .run(&rod, Box::new(source), Arc::new(AtomicBool::new(false)))
        .unwrap();
    let lines = daemon_json_lines(&out, &summary, "file");
    (summary, lines)
}

fn flagged(line: &Value, flag: &str) -> bool {
    line["flags"].as_array().unwrap().iter().any(|f| f == flag)
}

/// The line's wrench, as estimated.
fn wrench(line: &Value) -> BaseWrench {
    let w: Vec<f64> = crate::common::json_f64s(&line["wrench"]);
    BaseWrench::from_array(w.try_into().unwrap())
}

/// The lines estimated under a streamed pose (after the first had come).
pub(crate) fn with_pose(lines: &[Value]) -> Vec<&Value> {
    lines.iter().filter(|l| !l["base_pose_t"].is_null()).collect()
}

/// Every line estimated under a streamed pose had the apparent gravity `want`, and its tip
/// is the estimator's under that gravity for its wrench (to round-off: the same sum) and
/// the truth's (the scene's rod under that gravity, to the f32 of the sensor's frames).
/// Returns how many lines and the worst distance to the truth.
pub(crate) fn check_apparent_gravity(lines: &[Value], rod: &Rod, want: DVec3) -> (usize, f64) {
    let mut est = Estimator::new(rod, Scheme::Rk4, 32).unwrap();
    let mut shape = est.new_shape();
    let mut worst: f64 = 0.0;
    let lines = with_pose(lines);
    for l in &lines {
        let g = vec3(&l["gravity"]);
        assert!(
            (g - want).length() <= 1e-12 * want.length().max(1.0),
            "{g} for {want}: {l}"
        );
        est.estimate_with_gravity(&wrench(l), want, &mut shape).unwrap();
        let tip = vec3(&l["tip"]["position"]);
        assert!((tip - shape.tip()).length() < 1e-12, "{tip} {}: {l}", shape.tip());
        worst = worst.max((tip - vec3(&l["true_tip"])).length());
    }
    (lines.len(), worst)
}

/// The largest tip distance to the truth of the same wrench estimated under the rod file's
/// gravity (what the daemon did before the stream carried the acceleration).
pub(crate) fn error_at_rest(lines: &[Value], rod: &Rod) -> f64 {
    let mut est = Estimator::new(rod, Scheme::Rk4, 32).unwrap();
    let mut shape = est.new_shape();
    let mut worst: f64 = 0.0;
    for l in with_pose(lines) {
        est.estimate(&wrench(l), &mut shape).unwrap();
        worst = worst.max((shape.tip() - vec3(&l["true_tip"])).length());
    }
    worst
}

/// The scene of a rod weighing twice (under 2 g), the daemon's rod (under g), and 2 g.
pub(crate) fn twice_the_weight() -> (Scene, Rod, DVec3) {
    let twice = DVec3::new(0.0, 0.0, -2.0 * STANDARD_GRAVITY);
    let scene = scene(Some(twice), [0.0, 0.3, 0.0]);
    let rod = daemon_rod(&scene);
    (scene, rod, twice)
}

/// A base accelerating straight up by g: the rod weighs twice, its shape is the estimate
/// under 2 g exactly, the truth's to the sensor's f32.
#[test]
fn a_base_accelerating_up_by_g_doubles_the_weight() {
    let (scene, rod, twice) = twice_the_weight();
    let (summary, lines) = run(scene, 0.6, "up", |t| {
        vec![format!(
            r#"{{"t":{t},"orientation":[1,0,0,0],"acceleration":[0,0,9.81]}}"#
        )]
    });
    eprintln!("{summary}");
    let (n, worst) = check_apparent_gravity(&lines, &rod, twice);
    let at_rest = error_at_rest(&lines, &rod);
    eprintln!("{n} estimates under 2 g: tip within {worst:.1e} m of the truth; under g {at_rest:.1e} m");
    assert!(n > 200, "{summary}");
    assert!(worst < 2e-6, "{worst:e}");
    assert!(at_rest > 1e-2, "the acceleration matters: {at_rest:e}");
    let poses = summary.base_pose.unwrap();
    assert_eq!(poses.rejected, 0, "{summary}");
}

/// Free fall: the rod weighs nothing, the sensor reads nothing, the shape is the straight rod.
#[test]
fn a_falling_base_leaves_the_rod_straight() {
    let scene = scene(None, [0.0, 0.0, 0.0]);
    let rod = daemon_rod(&scene);
    let (summary, lines) = run(scene, 0.5, "fall", |t| {
        vec![format!(
            r#"{{"t":{t},"orientation":[1,0,0,0],"acceleration":[0,0,-9.81]}}"#
        )]
    });
    let (n, worst) = check_apparent_gravity(&lines, &rod, DVec3::ZERO);
    assert!(n > 150 && worst < 1e-12, "{n} {worst:e}: {summary}");
    for l in with_pose(&lines) {
        for p in l["positions"].as_array().unwrap() {
            let p = vec3(p);
            assert!(
                p.y.abs() < 1e-12 && p.z.abs() < 1e-12,
                "straight along its tangent x: {p}"
            );
        }
        assert!((vec3(&l["tip"]["position"]) - DVec3::X).length() < 1e-12, "{l}");
    }
    // The same zero wrench under the rod's weight at rest is a rod held up by nothing: in
    // the linear cantilever q L⁴ / (24 EI) = 8.2e-2 m off.
    let at_rest = error_at_rest(&lines, &rod);
    assert!(at_rest > 5e-2, "{at_rest:e}");
}

/// A tilted base accelerating sideways (and a little down): the rod sees `R^T (g - a)`, the
/// gravity of a scene turned and scaled to it; the acceleration is the world's.
#[test]
fn a_tilted_base_accelerating_sideways_sees_the_turned_gravity() {
    fn pose() -> (DQuat, DVec3) {
        (
            DQuat::from_axis_angle(DVec3::new(0.3, 1.0, 0.2).normalize(), 0.5),
            DVec3::new(4.0, -2.5, -1.0),
        )
    }
    let (q, a) = pose();
    let want = apparent_gravity(q, a);
    // R^T (g - a) by the rotation matrix: another way to the same vector.
    let by_matrix = glam::DMat3::from_quat(q).transpose() * (DVec3::new(0.0, 0.0, -9.81) - a);
    assert!((want - by_matrix).length() < 1e-12);
    let scene = scene(Some(want), [0.0, 0.3, 0.0]);
    let rod = daemon_rod(&scene);
    let (summary, lines) = run(scene, 0.6, "sideways", |t| {
        let (q, a) = pose();
        vec![format!(
            r#"{{"t":{t},"orientation":[{:?},{:?},{:?},{:?}],"acceleration":{:?}}}"#,
            q.w,
            q.x,
            q.y,
            q.z,
            a.to_array()
        )]
    });
    let (n, worst) = check_apparent_gravity(&lines, &rod, want);
    eprintln!("{n} estimates: tip within {worst:.1e} m of the truth");
    assert!(n > 200 && worst < 2e-6, "{n} {worst:e}: {summary}");
    assert!(error_at_rest(&lines, &rod) > 1e-2);
}

/// Accelerations beyond 20 g, NaN or of the wrong length are refused and counted by reason;
/// the good datagrams between them hold.
#[test]
fn bad_accelerations_are_refused_and_counted() {
    let (scene, rod, twice) = twice_the_weight();
    let (summary, lines) = run(scene, 0.5, "bad", |t| {
        let o = r#""orientation":[1,0,0,0]"#;
        vec![
            format!(r#"{{"t":{t},{o},"acceleration":[0,0,9.81]}}"#),
            format!(r#"{{"t":{t},{o},"acceleration":[0,0,197]}}"#),
            format!(r#"{{"t":{t},{o},"acceleration":[-150,150,0]}}"#),
            format!(r#"{{"t":{t},{o},"acceleration":[0,NaN,0]}}"#),
            format!(r#"{{"t":{t},{o},"acceleration":[0,0]}}"#),
        ]
    });
    eprintln!("{summary}");
    let (n, worst) = check_apparent_gravity(&lines, &rod, twice);
    assert!(n > 150 && worst < 2e-6, "{n} {worst:e}");
    let p = summary.base_pose.unwrap();
    assert!(p.accepted > 50, "{summary}");
    // Every instant: one good, two beyond 20 g, two malformed (the reader may have stopped
    // within the last instant's five).
    assert!(p.received.abs_diff(5 * p.accepted) <= 4, "{summary}");
    assert!(p.acceleration.abs_diff(2 * p.accepted) <= 2, "{summary}");
    assert!(p.malformed.abs_diff(2 * p.accepted) <= 2, "{summary}");
    assert_eq!(p.rejected, p.acceleration + p.malformed, "{summary}");
    assert!(summary.to_string().contains(" acceleration beyond 20 g"), "{summary}");
}

/// A base turning at 4 rad/s about x: (|dw/dt| + |w|²) L = 16 m/s² at the far end of the
/// 1 m rod, over the 6 m/s² at which its unmodelled load moves the tip by 1% of L: every
/// sample past the first rate is flagged `rotating_base`, and counted. A still base (a
/// tilted one) never.
#[test]
fn a_spinning_base_is_flagged_rotating_base_and_a_still_one_not() {
    let (summary, lines) = run(scene(None, [0.0, 0.0, 0.0]), 0.6, "spin", |t| {
        let q = DQuat::from_rotation_x(4.0 * t);
        vec![format!(
            r#"{{"t":{t},"orientation":[{:?},{:?},{:?},{:?}]}}"#,
            q.w, q.x, q.y, q.z
        )]
    });
    eprintln!("{summary}");
    let flags: Vec<bool> = with_pose(&lines).iter().map(|l| flagged(l, "rotating_base")).collect();
    let first = flags.iter().position(|f| *f).expect("flagged");
    // (The rate needs two orientations 10 ms apart.)
    assert!(flags[first..].iter().all(|f| *f), "{flags:?}");
    assert!(flags.len() - first > 200, "{}", flags.len());
    let counted = lines.iter().filter(|l| flagged(l, "rotating_base")).count() as u64;
    assert_eq!(summary.rotating_base, counted);
    assert!(
        summary.to_string().contains(&format!("{counted} rotating_base")),
        "{summary}"
    );

    let (summary, lines) = run(scene(None, [0.0, 0.0, 0.0]), 0.4, "still", |t| {
        let q = DQuat::from_rotation_x(0.6);
        vec![format!(
            r#"{{"t":{t},"orientation":[{:?},{:?},{:?},{:?}]}}"#,
            q.w, q.x, q.y, q.z
        )]
    });
    assert!(with_pose(&lines).len() > 100, "{summary}");
    assert!(lines.iter().all(|l| !flagged(l, "rotating_base")), "{summary}");
    assert_eq!(summary.rotating_base, 0);
}

/// The tip error (m) of the records estimated under their own instant's pose (its time within
/// 0.4 ms: a simulator that fell behind catches up in a burst, its poses sent
/// first), after `after` s of sensor time: RMS, largest, and how many.
fn tip_error_after(lines: &[Value], after: f64) -> (f64, f64, usize) {
    let (mut sum, mut worst, mut n) = (0.0, 0.0f64, 0);
    for l in with_pose(lines) {
        let t = l["sensor_time"].as_f64().unwrap() * 1e-6;
        if t < after || (l["base_pose_t"].as_f64().unwrap() - t).abs() > 4e-4 {
            continue;
        }
        let d = (vec3(&l["tip"]["position"]) - vec3(&l["true_tip"])).length();
        sum += d * d;
        worst = worst.max(d);
        n += 1;
    }
    ((sum / n.max(1) as f64).sqrt(), worst, n)
}

/// The accelerating base's scene (calib/scenes/accelerating-base.toml: the moving rod on a
/// base shaken sideways by 0.1 m at 1 Hz, 0.4 g at most) through the daemon, its simulator
/// publishing the base pose as the robot would: with the acceleration on the stream every
/// estimate is under the truth's apparent gravity `g - a` of its pose's instant, and the
/// quasi-static tip error against the moving truth is several times smaller than with the
/// orientations alone (the base's inertial load then read as a tip load).
#[test]
fn an_accelerating_scene_streams_its_acceleration_and_the_estimate_is_closer() {
    use rodshape::scene::pose::BasePoseTable;
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes");
    let run = |acceleration: bool| {
        let mut scene = Scene::from_file(&dir.join("accelerating-base.toml")).unwrap();
        scene.base_pose = Some(BasePoseTable {
            acceleration,
            ..scene.base_pose.unwrap()
        });
        let poses = BasePoseStream::udp("127.0.0.1:0".parse().unwrap(), Sender::First).unwrap();
        let source = SimSource::new(scene.clone(), "shaken".into())
            .unwrap()
            .with_base_pose(poses.udp_address().unwrap())
            .unwrap();
        let out = ScratchFile::new("base-accel", &format!("shaken-{acceleration}.jsonl"));
        let sinks: Vec<Box<dyn Sink>> = vec![Box::new(
            JsonLines::new(std::fs::File::create(&out).unwrap(), Clock::new()).named("file"),
        )];
        let config = DaemonConfig {
            duration: Some(Duration::from_secs_f64(2.0)),
            ..DaemonConfig::pinned(Scheme::Rk4, 32, 625_000.0)
        };
        let summary = Daemon::new(config)
            .with_sinks(sinks)
            .with_base_pose(Some(poses))
            .run(&scene.rod, Box::new(source), Arc::new(AtomicBool::new(false)))
            .unwrap();
        let lines = daemon_json_lines(&out, &summary, "file");
        // Each estimate's gravity is its pose's: the truth's apparent gravity at the pose's
        // instant with the acceleration, the weight alone without.
        for l in with_pose(&lines) {
            let t = l["base_pose_t"].as_f64().unwrap();
            let want = if acceleration {
                scene.gravity_at(t)
            } else {
                DVec3::new(0.0, 0.0, -STANDARD_GRAVITY)
            };
            assert!((vec3(&l["gravity"]) - want).length() < 1e-12, "{want}: {l}");
        }
        (summary, lines)
    };
    let (with, with_lines) = run(true);
    let (without, without_lines) = run(false);
    let (rms, max, n) = tip_error_after(&with_lines, 0.2);
    let (rms0, max0, n0) = tip_error_after(&without_lines, 0.2);
    eprintln!(
        "accelerating base, quasi-static tip error after 0.2 s, own poses: with the acceleration {rms:.2e} m RMS / {max:.2e} max \
         ({n} estimates), orientations alone {rms0:.2e} / {max0:.2e} ({n0})"
    );
    // An idle machine pairs nearly every sample with its own pose (1811 of 1818, 2026-12-24);
    // a loaded one fewer.
    assert!(n > 200 && n0 > 200, "{n} {n0}: {with}\n{without}");
    assert!(rms * 3.0 < rms0, "{rms:e} against {rms0:e}");
}
