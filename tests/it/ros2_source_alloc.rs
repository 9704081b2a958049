//! `--sensor ros2:` in process: a WrenchStamped publisher (ros2-client, on `lo`) and the
//! daemon's ROS 2 source; every message in the calibration's frame is estimated, exactly
//! the number sent, and the estimating thread allocates nothing (DDS deserialises on the
//! source's own reader thread). The counting allocator follows tests/it/no_allocation.rs.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use rodshape::daemon::{Daemon, DaemonConfig, accounting_holds};
use rodshape::output::Clock;
use rodshape::ros2::msg::{Header, Time, Vector3, Wrench, WrenchStamped};
use rodshape::ros2::{Network, Ros2Source};
use rodshape::sensor::mounting::Mounting;
use rodshape::{Rod, Scheme};
use ros2_client::qos::{History, QosProfile, Reliability, WhenFull};
use ros2_client::{MessageTypeName, Name};

use crate::watched_alloc;
use watched_alloc::Watch;

/// This file's watch on the estimating threads of its runs.
static WATCH: Watch = Watch::new();

fn message(frame: &str, i: usize, clock: &Clock) -> WrenchStamped {
    let f = i as f64;
    WrenchStamped {
        header: Header {
            stamp: Time::from_unix(clock.unix(Instant::now())),
            frame_id: frame.into(),
        },
        wrench: Wrench {
            force: Vector3 {
                x: 0.0,
                y: 0.5 + f * 1e-3,
                z: 0.1,
            },
            torque: Vector3 {
                x: 0.0,
                y: -0.1,
                z: 0.4,
            },
        },
    }
}

#[test]
fn every_ros2_message_is_estimated_without_allocating() {
    let domain = crate::common::dds_domain(4);
    let network = Network {
        domain_id: domain,
        interface: Some("lo".into()),
    };
    let clock = Clock::new();
    let source = Ros2Source::open(
        "/alloc_test/wrench",
        &network,
        "ft_sensor",
        Mounting::IDENTITY,
        clock,
        1e-3,
    )
    .unwrap();

    let (_context, mut node) = crate::common::ros2_node(domain, "publisher");
    let qos = QosProfile::subscription_default()
        .reliability(Reliability::Reliable {
            when_full: WhenFull::Wait(Duration::from_secs(1)),
        })
        .history(History::KeepLast { depth: 1000 });
    let topic = node
        .create_topic(
            &Name::new("/alloc_test", "wrench").unwrap(),
            MessageTypeName::new("geometry_msgs", "WrenchStamped"),
            &qos,
        )
        .unwrap();
    let publisher = node.create_publisher::<WrenchStamped>(&topic, None).unwrap();
    // Matched once a probe in another frame arrives (it is counted there, not estimated).
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut probes = 0;
    while source.wrong_frame() == 0 {
        assert!(Instant::now() < deadline, "the source never heard the publisher");
        publisher.publish(message("probe", 0, &clock)).unwrap();
        probes += 1;
        std::thread::sleep(Duration::from_millis(50));
    }
    let stop = Arc::new(AtomicBool::new(false));
    let daemon = {
        let stop = Arc::clone(&stop);
        std::thread::spawn(move || {
            let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap();
            let config = DaemonConfig {
                stats_every: None,
                ..DaemonConfig::pinned(Scheme::Rk4, 16, 500_000.0)
            };
            Daemon::new(config)
                .with_sinks(Vec::new())
                .with_hooks(watched_alloc::watched_by!(WATCH))
                .run(&rod, Box::new(source), stop)
                .unwrap()
        })
    };
    const N: usize = 500;
    for i in 0..N {
        publisher.publish(message("ft_sensor", i, &clock)).unwrap();
        std::thread::sleep(Duration::from_micros(500));
    }
    // Late probes still on the way are not estimated either; give the last messages time.
    std::thread::sleep(Duration::from_secs(2));
    stop.store(true, Ordering::Release);
    let summary = daemon.join().unwrap();
    assert!(WATCH.saw_threads_end());
    assert!(accounting_holds(&summary), "{summary}");
    assert_eq!(summary.decoded, N as u64, "{probes} probes sent; {summary}");
    assert_eq!(summary.estimated, N as u64, "{summary}");
    assert_eq!(WATCH.allocated(), 0, "the estimating thread allocated; {summary}");
}
