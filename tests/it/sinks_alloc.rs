//! With the ROS 2 and Foxglove sinks on (a Foxglove client connected and subscribed, the
//! ROS 2 sink asking for every point's frame), the daemon still estimates every sample,
//! and its estimating thread allocates nothing: the pattern of tests/it/no_allocation.rs
//! (a counting allocator that counts on the marked thread only), in its own binary
//! because the estimating-thread hook can be set once per process.

use std::net::TcpStream;
use std::sync::Arc;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

use glam::{DMat3, DVec3};
use rodshape::Scheme;
use rodshape::daemon::source::SimSource;
use rodshape::daemon::{Daemon, DaemonConfig, Sink, accounting_holds};
use rodshape::foxglove::{FoxgloveOptions, FoxgloveSink};
use rodshape::output::Clock;
use rodshape::publish::JsonLines;
use rodshape::recording::Recorder;
use rodshape::ros2::{Network, Ros2Sink, Ros2SinkOptions};
use rodshape::scene::Scene;
use tungstenite::Message;
use tungstenite::client::IntoClientRequest;

use crate::watched_alloc;
use watched_alloc::Watch;

/// This file's watch on the estimating threads of its runs.
static WATCH: Watch = Watch::new();

#[test]
fn with_ros2_and_foxglove_every_sample_is_estimated_and_the_thread_allocates_nothing() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes");
    let text = std::fs::read_to_string(dir.join("bota-sine.toml")).unwrap() + "\n[effects.burst]\nperiod_ms = 16.0\n";
    let scene = Scene::from_toml_str(&text, &dir).unwrap();
    let rod = scene.rod.clone();
    let clock = Clock::new();
    let base_in_parent = (DMat3::IDENTITY, DVec3::new(0.0, 0.0, 0.035));
    let ros2 = Ros2Sink::new(
        &Ros2SinkOptions {
            network: Network {
                domain_id: crate::common::dds_domain(2),
                interface: Some("lo".into()),
            },
            namespace: "/rodshape".into(),
            parent_frame: "ft_sensor".into(),
            base_in_parent,
            max_rate_hz: None,
        },
        clock,
    )
    .unwrap();
    let fox = FoxgloveSink::start(
        FoxgloveOptions {
            address: "127.0.0.1:0".parse().unwrap(),
            parent_frame: "ft_sensor".into(),
            base_in_parent,
            rod_length: rod.length,
            max_rate_hz: 1000.0,
            name: "rodshape".into(),
            allow_origins: Vec::new(),
        },
        clock,
    )
    .unwrap();
    // A client subscribed to every channel, reading on its own thread.
    let addr = fox.address();
    let mut request = format!("ws://{addr}/").into_client_request().unwrap();
    request
        .headers_mut()
        .insert("Sec-WebSocket-Protocol", "foxglove.sdk.v1".parse().unwrap());
    let (mut ws, _) = tungstenite::client::client(request, TcpStream::connect(addr).unwrap()).unwrap();
    let client = std::thread::spawn(move || {
        let mut subscribed = false;
        let mut binary = 0u64;
        while let Ok(m) = ws.read() {
            match m {
                Message::Text(t) if !subscribed => {
                    let j: serde_json::Value = serde_json::from_str(&t).unwrap();
                    if j["op"] == "advertise" {
                        let subs: Vec<_> = j["channels"]
                            .as_array()
                            .unwrap()
                            .iter()
                            .enumerate()
                            .map(|(i, c)| serde_json::json!({"id": i, "channelId": c["id"]}))
                            .collect();
                        let msg = serde_json::json!({"op": "subscribe", "subscriptions": subs});
                        ws.send(Message::Text(msg.to_string().into())).unwrap();
                        subscribed = true;
                    }
                }
                Message::Binary(_) => binary += 1,
                _ => {}
            }
        }
        binary
    });
    let record = std::env::temp_dir().join(format!("rodshape-sinks-alloc-{}.mcap", std::process::id()));
    let sinks: Vec<Box<dyn Sink>> = vec![
        Box::new(JsonLines::new(std::io::sink(), clock)),
        Box::new(
            Recorder::create(&record, &rod.to_toml_string(), 625_000.0, clock)
                .unwrap()
                .with_frames("ft_sensor", base_in_parent)
                .unwrap(),
        ),
        Box::new(ros2),
        Box::new(fox),
    ];
    let config = DaemonConfig {
        duration: Some(Duration::from_secs(2)),
        stats_every: None,
        ..DaemonConfig::pinned(Scheme::Rk4, 16, 625_000.0)
    };
    let source = SimSource::new(scene, "bota-sine".into()).unwrap();
    let summary = Daemon::new(config)
        .with_sinks(sinks)
        .with_hooks(watched_alloc::watched_by!(WATCH))
        .run(&rod, Box::new(source), Arc::new(AtomicBool::new(false)))
        .unwrap();
    let _ = std::fs::remove_file(&record);
    let received = client.join().unwrap();
    assert!(WATCH.saw_threads_end(), "the hook ran on the estimating thread");
    assert!(accounting_holds(&summary) && summary.source.bursts > 10, "{summary}");
    assert_eq!(summary.estimated, summary.decoded, "every sample estimated: {summary}");
    assert!(summary.estimated > 1000, "{summary}");
    for name in ["ros2", "foxglove", "recorder", "stdout"] {
        let s = summary.sink(name).unwrap();
        assert!(s.error.is_none(), "{name}: {summary}");
        assert_eq!(
            s.estimates + s.dropped + s.decimated,
            summary.estimated,
            "{name}: {summary}"
        );
    }
    assert!(summary.sink("ros2").unwrap().estimates > 0, "{summary}");
    assert!(received > 100, "the Foxglove client got {received} messages");
    assert_eq!(WATCH.allocated(), 0, "the estimating thread allocated; {summary}");
}
