//! `--sensor ros2:` fed messages in frames that are not the calibration's, each a new one
//! and the first a 64 KB name (issue 28 item 14): before, one stderr line per frame,
//! each echoing the name twice, and a set of every name seen. Now the first is said,
//! then at most one line every 5 s with the count, the name cut to 80 characters.

use std::io::Read;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use rodshape::output::Clock;
use rodshape::ros2::msg::{Header, Time, Vector3, Wrench, WrenchStamped};
use ros2_client::qos::{History, QosProfile, Reliability, WhenFull};
use ros2_client::{MessageTypeName, Name};

fn message(frame: String, clock: &Clock) -> WrenchStamped {
    let zero = Vector3 { x: 0.0, y: 0.0, z: 0.0 };
    WrenchStamped {
        header: Header {
            stamp: Time::from_unix(clock.unix(Instant::now())),
            frame_id: frame,
        },
        wrench: Wrench {
            force: zero,
            torque: zero,
        },
    }
}

#[test]
fn messages_in_foreign_frames_do_not_flood_the_log() {
    let domain = crate::common::dds_domain(5);
    let mut cmd = crate::common::rodshape();
    cmd.args(["run", "--sensor", "ros2:/flood/wrench@100", "--ros2-interface", "lo"])
        .args(["--duration", "10", "--output", "none", "--stats-every", "0"])
        .env("ROS_DOMAIN_ID", domain.to_string());
    let (mut child, mut stderr, _, said) = crate::common::spawn_until(&mut cmd, "->");
    let done = Arc::new(AtomicBool::new(false));
    let publisher = {
        let done = Arc::clone(&done);
        std::thread::spawn(move || {
            let (_context, mut node) = crate::common::ros2_node(domain, "flood");
            let qos = QosProfile::subscription_default()
                .reliability(Reliability::Reliable {
                    when_full: WhenFull::Wait(Duration::from_millis(100)),
                })
                .history(History::KeepLast { depth: 100 });
            let topic = node
                .create_topic(
                    &Name::new("/flood", "wrench").unwrap(),
                    MessageTypeName::new("geometry_msgs", "WrenchStamped"),
                    &qos,
                )
                .unwrap();
            let publisher = node.create_publisher::<WrenchStamped>(&topic, None).unwrap();
            let clock = Clock::new();
            let mut sent = 0u64;
            while !done.load(Ordering::Acquire) {
                // Every message a frame of its own; every 100th a 64 KB name.
                let frame = if sent % 100 == 0 {
                    format!("{sent}{}", "x".repeat(64 << 10))
                } else {
                    format!("frame_{sent}")
                };
                let _ = publisher.publish(message(frame, &clock));
                sent += 1;
                std::thread::sleep(Duration::from_millis(1));
            }
            sent
        })
    };
    let give_up = Instant::now() + Duration::from_secs(120);
    while child.try_wait().unwrap().is_none() {
        assert!(Instant::now() < give_up, "the daemon did not end");
        std::thread::sleep(Duration::from_millis(50));
    }
    done.store(true, Ordering::Release);
    let sent = publisher.join().unwrap();
    let mut rest = String::new();
    stderr.read_to_string(&mut rest).unwrap();
    let all = format!("{said}{rest}");
    let lines = all.matches("a WrenchStamped in frame").count();
    let heard: u64 = all
        .split(" messages in another frame")
        .next()
        .and_then(|s| s.rsplit(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(
        heard >= 100,
        "{heard} of {sent} messages heard: {}",
        &all[..all.len().min(4000)]
    );
    // The first, then one at most every 5 s of a run of about 10 s.
    assert!(
        (1..=4).contains(&lines),
        "{lines} lines for {heard} messages: {}",
        &all[..all.len().min(4000)]
    );
    assert!(all.len() < 20_000, "{} bytes of stderr for {heard} messages", all.len());
}
