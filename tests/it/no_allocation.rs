//! The per-sample hot path allocates nothing: a counting global allocator sees
//! zero allocations across many estimates, for every scheme and every effect.
//! It counts per thread, so the test harness's own threads do not count.

use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use glam::DVec3;
use rodshape::{BaseWrench, Estimator, Profile, Rod, Scheme};

use crate::watched_alloc;
use watched_alloc::{Watch, allocations};

#[test]
fn estimate_allocates_nothing() {
    let plain = Rod::uniform(1.0, [0.7, 1.0, 1.5]).unwrap();
    let everything = plain
        .clone()
        .with_stiffness(
            Profile::Stations(vec![1.4, 0.7]),
            Profile::Stations(vec![2.0, 1.0, 0.5]),
            Profile::Uniform(1.0),
        )
        .unwrap()
        .with_intrinsic(
            Profile::Uniform(0.1),
            Profile::Stations(vec![0.0, 1.0]),
            Profile::Uniform(0.0),
        )
        .unwrap()
        .with_gravity(0.1, DVec3::new(0.0, 0.0, -9.81))
        .unwrap();
    // Stretch and shear, uniform and tapered.
    let cosserat = plain
        .clone()
        .with_extension(Some(Profile::Uniform(50.0)), Some(Profile::Uniform(20.0)), None)
        .unwrap();
    let cosserat_everything = everything
        .clone()
        .with_extension(
            Some(Profile::Stations(vec![50.0, 30.0])),
            None,
            Some(Profile::Uniform(20.0)),
        )
        .unwrap();
    let wrenches = [
        BaseWrench::from_array([0.0, 2.0, 0.5, 0.1, 0.3, 0.0]),
        BaseWrench::ZERO,
        BaseWrench::from_array([f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]), // rejected, also without allocating
    ];
    // Gravity per sample on the heavy rods: a base turning, and a rejected vector.
    let gravities = [
        DVec3::new(0.0, 0.0, -9.81),
        DVec3::new(-9.81, 0.0, 0.0),
        DVec3::new(f64::INFINITY, 0.0, 0.0),
        DVec3::new(3.0, -4.0, 8.0),
    ];
    for rod in [&plain, &everything, &cosserat, &cosserat_everything] {
        for scheme in Scheme::ALL {
            let mut est = Estimator::new(rod, scheme, 64).unwrap();
            let mut shape = est.new_shape();
            let before = allocations();
            let mut ok = 0;
            for i in 0..1000 {
                ok += est.estimate(&wrenches[i % 3], &mut shape).is_ok() as usize;
                if est.has_mass() {
                    let g = gravities[i % gravities.len()];
                    let _ = est.estimate_with_gravity(&wrenches[i % 3], g, &mut shape);
                } else {
                    // Rejected (no mass), also without allocating.
                    assert!(
                        est.estimate_with_gravity(&wrenches[0], gravities[0], &mut shape)
                            .is_err()
                    );
                }
            }
            let after = allocations();
            assert_eq!(ok, 667);
            assert_eq!(
                after - before,
                0,
                "{scheme}: {} allocations in 1000 estimates",
                after - before
            );
        }
    }
    // The counter does count: building an estimator allocates.
    let before = allocations();
    let est = Estimator::new(&plain, Scheme::Rk4, 8).unwrap();
    let _shape = est.new_shape();
    assert!(allocations() > before);
}

/// The daemon's estimating thread (which reads the simulated sensor, decodes,
/// mounts, estimates and feeds every sink), from its first sample to the end of
/// the run, allocates nothing: on a simulated sensor delivering 16 ms bursts, for
/// a second, with JSON lines, a recorder and a decimated sink on, each estimate's
/// error estimated, and the planner's front (so the controller switches configurations).
#[test]
fn daemon_estimator_thread_allocates_nothing() {
    use rodshape::daemon::source::SimSource;
    use rodshape::daemon::{Daemon, DaemonConfig, Sink};
    use rodshape::output::Clock;
    use rodshape::plan::Measurement;
    use rodshape::publish::{JsonLines, Udp};
    use rodshape::recording::Recorder;
    use rodshape::scene::Scene;

    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes");
    let text = std::fs::read_to_string(dir.join("bota-sine.toml")).unwrap() + "\n[effects.burst]\nperiod_ms = 16.0\n";
    let scene = Scene::from_toml_str(&text, &dir).unwrap();
    let rod = scene.rod.clone();
    let m = |scheme, segments| Measurement {
        scheme,
        segments,
        tip_error: 0.0,
        max_error: 0.0,
        ns_median: 1000.0,
        ns_p99: 1000.0,
    };
    let config = DaemonConfig {
        // A budget so small every sample misses (the controller steps down the front) and
        // most of each burst is shed (the backlog cannot clear in it).
        budget_ns: 1.0,
        front: vec![m(Scheme::Rk4, 4), m(Scheme::ChainMid, 16), m(Scheme::Rk4, 32)],
        start: 2,
        pinned: false,
        duration: Some(Duration::from_secs(1)),
        stats_every: None,
        realtime: false,
        cpu: None,
        busy_poll: false,
        ring_seconds: 1.0,
        stop_on_sink_error: false,
        gravity: None,
        max_pose_age: Duration::from_millis(100),
        max_actuation_age: Duration::from_millis(100),
        actuation_clock: Default::default(),
        internal: false,
        dynamics: false,
        // Each estimate's own error, by every configuration's second grid.
        error_estimate: Some(1e-6),
        dynamic_error: None,
    };
    let clock = Clock::new();
    let record = std::env::temp_dir().join(format!("rodshape-noalloc-{}.jsonl", std::process::id()));
    let sinks: Vec<Box<dyn Sink>> = vec![
        Box::new(JsonLines::new(std::io::sink(), clock)),
        Box::new(Recorder::create(&record, &rod.to_toml_string(), 1.0, clock).unwrap()),
        Box::new(Udp::new("127.0.0.1:9".parse().unwrap(), 60.0, clock).unwrap()),
    ];
    let source = SimSource::new(scene, "bota-sine".into()).unwrap();
    static WATCH: Watch = Watch::new();
    let summary = Daemon::new(config)
        .with_sinks(sinks)
        .with_hooks(watched_alloc::watched_by!(WATCH))
        .run(&rod, Box::new(source), Arc::new(AtomicBool::new(false)))
        .unwrap();
    let _ = std::fs::remove_file(&record);
    assert!(summary.source.bursts > 10 && summary.estimated > 50, "{summary}");
    assert_eq!(summary.sink("recorder").unwrap().raw, summary.decoded, "{summary}");
    assert!(WATCH.saw_threads_end(), "the hook ran on the estimator thread");
    assert!(summary.estimated > 50 && summary.changes >= 2, "{summary}");
    assert_eq!(WATCH.allocated(), 0, "the estimator thread allocated; {summary}");
}

/// `--dynamics`: the modal filter per sample, its state handed on when the configuration
/// changes, the velocities into every sink's record: no allocation on the estimating thread.
#[test]
fn daemon_estimator_thread_allocates_nothing_with_dynamics() {
    use rodshape::daemon::source::SimSource;
    use rodshape::daemon::{Daemon, DaemonConfig, Sink};
    use rodshape::output::Clock;
    use rodshape::plan::Measurement;
    use rodshape::publish::{JsonLines, Udp};
    use rodshape::scene::Scene;

    let scene =
        Scene::from_file(&std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes/moving-release.toml"))
            .unwrap();
    let rod = scene.rod.clone();
    let m = |scheme, segments| Measurement::unmeasured(scheme, segments);
    let config = DaemonConfig {
        // Every sample misses: the controller steps down the front, the filter's state
        // goes with it.
        budget_ns: 1.0,
        front: vec![m(Scheme::Rk4, 4), m(Scheme::ChainMid, 16), m(Scheme::Rk4, 32)],
        start: 2,
        pinned: false,
        duration: Some(Duration::from_millis(1500)),
        dynamics: true,
        // The bound of the quasi-static error and its flag, from the same filter.
        dynamic_error: Some(0.01),
        ..DaemonConfig::default()
    };
    let clock = Clock::new();
    let sinks: Vec<Box<dyn Sink>> = vec![
        Box::new(JsonLines::new(std::io::sink(), clock)),
        Box::new(Udp::new("127.0.0.1:9".parse().unwrap(), 60.0, clock).unwrap()),
    ];
    let source = SimSource::new(scene, "moving-release".into()).unwrap();
    static WATCH: Watch = Watch::new();
    let summary = Daemon::new(config)
        .with_sinks(sinks)
        .with_hooks(watched_alloc::watched_by!(WATCH))
        .run(&rod, Box::new(source), Arc::new(AtomicBool::new(false)))
        .unwrap();
    assert!(WATCH.saw_threads_end(), "the hook ran on the estimator thread");
    assert!(summary.estimated > 50 && summary.changes >= 2, "{summary}");
    assert_eq!(WATCH.allocated(), 0, "the estimator thread allocated; {summary}");
}
