//! The estimating thread allocates nothing with a live base pose (`--base-pose`, its
//! slot read per sample; the in-process simulator sending the poses on the same thread)
//! and an IMU beside it (`--base-imu`, its slot read first; readings offered by a thread of
//! the test) and the internal loads on (`--internal`, copied into the sinks' pooled records), with
//! JSON lines and a recorder. The counting allocator follows tests/it/no_allocation.rs.

use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use rodshape::Scheme;
use rodshape::daemon::base_pose::BasePoseStream;
use rodshape::daemon::source::SimSource;
use rodshape::daemon::{Daemon, DaemonConfig, Sink};
use rodshape::output::Clock;
use rodshape::publish::JsonLines;
use rodshape::recording::Recorder;
use rodshape::scene::Scene;

use crate::watched_alloc;
use watched_alloc::Watch;

/// This file's watch on the estimating threads of its runs.
static WATCH: Watch = Watch::new();

#[test]
fn live_base_pose_and_internal_loads_allocate_nothing() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes");
    let mut scene = Scene::from_file(&dir.join("bota-tilt.toml")).unwrap();
    // A strain limit too: the loads feed both the flag and the records.
    scene.rod = scene.rod.clone().with_section(Some(0.01), Some(1e-3)).unwrap();
    let rod = scene.rod.clone();
    let mut poses = BasePoseStream::udp(
        "127.0.0.1:0".parse().unwrap(),
        rodshape::daemon::base_pose::Sender::First,
    )
    .unwrap();
    // An IMU beside it, reading 1.5 g up every millisecond (its newest wins).
    let mut imu = poses.imu_input("test IMU");
    let stop = poses.stop_flag();
    let reader = std::thread::spawn(move || {
        let t0 = std::time::Instant::now();
        while !stop.load(std::sync::atomic::Ordering::Acquire) {
            let now = std::time::Instant::now();
            let t = (now - t0).as_secs_f64();
            imu.offer_imu(t, [0.0, 0.0, 1.5 * 9.81], Some([0.0; 3]), glam::DQuat::IDENTITY, now);
            std::thread::sleep(Duration::from_millis(1));
        }
    });
    let poses = poses.with_thread(reader);
    let source = SimSource::new(scene, "tilt".into())
        .unwrap()
        .with_base_pose(poses.udp_address().unwrap())
        .unwrap();
    let clock = Clock::new();
    let record = std::env::temp_dir().join(format!("rodshape-pose-alloc-{}.jsonl", std::process::id()));
    let sinks: Vec<Box<dyn Sink>> = vec![
        Box::new(JsonLines::new(std::io::sink(), clock)),
        Box::new(Recorder::create(&record, &rod.to_toml_string(), 625_000.0, clock).unwrap()),
    ];
    let config = DaemonConfig {
        duration: Some(Duration::from_secs(1)),
        internal: true,
        ..DaemonConfig::pinned(Scheme::Rk4, 16, 625_000.0)
    };
    let summary = Daemon::new(config)
        .with_sinks(sinks)
        .with_base_pose(Some(poses))
        .with_hooks(watched_alloc::watched_by!(WATCH))
        .run(&rod, Box::new(source), Arc::new(AtomicBool::new(false)))
        .unwrap();
    let text = std::fs::read_to_string(&record).unwrap();
    let _ = std::fs::remove_file(&record);
    assert!(WATCH.saw_threads_end());
    let poses = summary.base_pose.unwrap();
    assert!(summary.estimated > 500 && poses.accepted > 500, "{summary}");
    let shape = text.lines().find(|l| l.contains("\"shape\"")).unwrap();
    assert!(
        shape.contains("\"internal\":[") && shape.contains("\"gravity\":["),
        "{shape}"
    );
    // The IMU's gravity was taken (read from its slot on the watched thread).
    let last = text.lines().rev().find(|l| l.contains("\"shape\"")).unwrap();
    let gravity = &serde_json::from_str::<serde_json::Value>(last).unwrap()["gravity"];
    assert_eq!(*gravity, serde_json::json!([-0.0, -0.0, -1.5 * 9.81]), "{last}");
    assert_eq!(WATCH.allocated(), 0, "the estimating thread allocated; {summary}");
}
