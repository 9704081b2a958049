//! `--foxglove`: a WebSocket client speaking the Foxglove WebSocket protocol (tungstenite,
//! on loopback) gets the server info and the advertisements, subscribes to the scene,
//! decodes `foxglove.SceneUpdate` messages and checks their points against the daemon's
//! shape of the same sample (the JSON line with the `seq` the scene carries), bit for bit.
//!
//! The subprotocol: the `foxglove` SDK (0.30) serves the protocol under its current name,
//! `foxglove.sdk.v1` (and `v1.1`), which the Foxglove app offers; a client offering only
//! the old name `foxglove.websocket.v1` is refused (checked below), so the client here
//! offers both, as the app does, and must get `foxglove.sdk.v1`.

use std::io::Write;
use std::net::TcpStream;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use foxglove::Decode;
use foxglove::messages::{FrameTransforms, SceneUpdate};
use glam::{DMat3, DVec3};
use rodshape::Scheme;
use rodshape::daemon::source::SimSource;
use rodshape::daemon::{Daemon, DaemonConfig, Sink};
use rodshape::foxglove::{FoxgloveOptions, FoxgloveSink, topics};
use rodshape::output::Clock;
use rodshape::publish::JsonLines;
use rodshape::scene::Scene;
use serde_json::Value;
use tungstenite::client::IntoClientRequest;
use tungstenite::{Message, WebSocket};

/// A `Write` into a shared buffer (the daemon's JSON lines).
#[derive(Clone, Default)]
struct Shared(Arc<Mutex<Vec<u8>>>);

impl Shared {
    /// The JSON lines written, by seq.
    fn lines_by_seq(&self) -> std::collections::HashMap<u64, Value> {
        let text = String::from_utf8(self.0.lock().unwrap().clone()).unwrap();
        text.lines()
            .map(|l| {
                let j: Value = serde_json::from_str(l).unwrap();
                (j["seq"].as_u64().unwrap(), j)
            })
            .collect()
    }
}

impl Write for Shared {
    fn write(&mut self, b: &[u8]) -> std::io::Result<usize> {
        self.0.lock().unwrap().extend_from_slice(b);
        Ok(b.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

fn handshake(addr: std::net::SocketAddr, protocols: &str) -> Result<(WebSocket<TcpStream>, String), String> {
    let mut request = format!("ws://{addr}/").into_client_request().unwrap();
    request
        .headers_mut()
        .insert("Sec-WebSocket-Protocol", protocols.parse().unwrap());
    let stream = TcpStream::connect(addr).unwrap();
    stream.set_read_timeout(Some(Duration::from_secs(20))).unwrap();
    match tungstenite::client::client(request, stream) {
        Ok((ws, response)) => {
            let p = response.headers().get("Sec-WebSocket-Protocol").unwrap();
            Ok((ws, p.to_str().unwrap().to_owned()))
        }
        Err(e) => Err(e.to_string()),
    }
}

fn connect(addr: std::net::SocketAddr) -> WebSocket<TcpStream> {
    let e = handshake(addr, "foxglove.websocket.v1").map(|(_, p)| p).unwrap_err();
    assert!(e.contains("400"), "{e}");
    let (ws, protocol) = handshake(addr, "foxglove.websocket.v1, foxglove.sdk.v1").unwrap();
    assert_eq!(protocol, "foxglove.sdk.v1");
    ws
}

#[test]
fn a_foxglove_client_sees_the_daemons_shapes() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes");
    let scene = Scene::from_file(&dir.join("bota-sine.toml")).unwrap();
    let rod = scene.rod.clone();
    let clock = Clock::new();
    let fox = FoxgloveSink::start(
        FoxgloveOptions {
            address: "127.0.0.1:0".parse().unwrap(),
            parent_frame: "ft_sensor".into(),
            base_in_parent: (DMat3::from_rotation_y(0.5), DVec3::new(0.0, 0.0, 0.035)),
            rod_length: rod.length,
            max_rate_hz: 100.0,
            name: "rodshape test".into(),
            allow_origins: Vec::new(),
        },
        clock,
    )
    .unwrap();
    let addr = fox.address();
    let mut ws = connect(addr);
    // Server info, then the advertisements.
    let mut channels: Vec<Value> = Vec::new();
    let mut info = None;
    while info.is_none() || channels.len() < 5 {
        if let Message::Text(t) = ws.read().unwrap() {
            let j: Value = serde_json::from_str(&t).unwrap();
            match j["op"].as_str().unwrap() {
                "serverInfo" => info = Some(j),
                "advertise" => channels.extend(j["channels"].as_array().unwrap().iter().cloned()),
                _ => {}
            }
        }
    }
    assert_eq!(info.unwrap()["name"], "rodshape test");
    let channel = |topic: &str| {
        channels
            .iter()
            .find(|c| c["topic"] == topic)
            .unwrap_or_else(|| panic!("{topic} not advertised: {channels:?}"))
            .clone()
    };
    let scene_channel = channel(topics::SCENE);
    assert_eq!(scene_channel["schemaName"], "foxglove.SceneUpdate");
    assert_eq!(scene_channel["encoding"], "protobuf");
    assert_eq!(channel(topics::TF)["schemaName"], "foxglove.FrameTransforms");
    assert_eq!(channel(topics::TIP)["schemaName"], "foxglove.PoseInFrame");
    assert_eq!(channel(topics::WRENCH)["encoding"], "json");
    assert_eq!(channel(topics::STATUS)["encoding"], "json");
    let subscribe = serde_json::json!({"op": "subscribe", "subscriptions": [
        {"id": 1, "channelId": scene_channel["id"]},
        {"id": 2, "channelId": channel(topics::TF)["id"]},
        {"id": 3, "channelId": channel(topics::WRENCH)["id"]},
    ]});
    ws.send(Message::Text(subscribe.to_string().into())).unwrap();

    // The daemon, on a simulated sensor, with JSON lines and the Foxglove sink.
    let json = Shared::default();
    let sinks: Vec<Box<dyn Sink>> = vec![Box::new(JsonLines::new(json.clone(), clock)), Box::new(fox)];
    let config = DaemonConfig {
        duration: Some(Duration::from_secs(3)),
        stats_every: None,
        ..DaemonConfig::pinned(Scheme::Rk4, 16, 625_000.0)
    };
    let source = SimSource::new(scene, "bota-sine".into()).unwrap();
    let daemon = std::thread::spawn(move || {
        Daemon::new(config)
            .with_sinks(sinks)
            .run(&rod, Box::new(source), Arc::new(AtomicBool::new(false)))
            .unwrap()
    });
    let mut scenes: Vec<(u64, SceneUpdate)> = Vec::new();
    let (mut transforms, mut wrenches) = (0, Vec::new());
    let deadline = Instant::now() + Duration::from_secs(60);
    while (scenes.len() < 50 || transforms < 10 || wrenches.len() < 10) && Instant::now() < deadline {
        let Ok(m) = ws.read() else { break };
        let Message::Binary(b) = m else { continue };
        // opcode 1 (message data), subscription id u32, log time u64 ns, payload.
        assert_eq!(b[0], 1);
        let sub = u32::from_le_bytes(b[1..5].try_into().unwrap());
        let log_time = u64::from_le_bytes(b[5..13].try_into().unwrap());
        let payload = &b[13..];
        match sub {
            1 => scenes.push((log_time, SceneUpdate::decode(payload).unwrap())),
            2 => {
                let t = FrameTransforms::decode(payload).unwrap();
                assert_eq!(t.transforms.len(), 1);
                let t = &t.transforms[0];
                assert_eq!(
                    (t.parent_frame_id.as_str(), t.child_frame_id.as_str()),
                    ("ft_sensor", "base")
                );
                assert_eq!(t.translation.unwrap().z, 0.035);
                let q = t.rotation.unwrap();
                assert!(
                    (q.y - 0.25f64.sin()).abs() < 1e-15 && (q.w - 0.25f64.cos()).abs() < 1e-15,
                    "{q:?}"
                );
                transforms += 1;
            }
            3 => wrenches.push(serde_json::from_slice::<Value>(payload).unwrap()),
            _ => panic!("subscription {sub}"),
        }
    }
    let summary = daemon.join().unwrap();
    assert!(summary.estimated > 1000, "{summary}");
    let sink = summary.sink("foxglove").unwrap();
    assert!(
        sink.error.is_none() && sink.decimated > 0,
        "decimated to 100 Hz: {summary}"
    );
    let lines = json.lines_by_seq();
    assert!(scenes.len() >= 50 && transforms >= 10 && wrenches.len() >= 10);
    for (log_time, s) in &scenes {
        let rod = s.entities.iter().find(|e| e.id == "rod").unwrap();
        assert_eq!(rod.frame_id, "base");
        let seq: u64 = rod
            .metadata
            .iter()
            .find(|k| k.key == "seq")
            .unwrap()
            .value
            .parse()
            .unwrap();
        let line = &lines[&seq];
        let expected: Vec<[f64; 3]> = line["positions"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| [p[0].as_f64().unwrap(), p[1].as_f64().unwrap(), p[2].as_f64().unwrap()])
            .collect();
        let strip = &rod.lines[0];
        assert_eq!(strip.r#type, 0, "a line strip");
        let got: Vec<[f64; 3]> = strip.points.iter().map(|p| [p.x, p.y, p.z]).collect();
        assert_eq!(
            got, expected,
            "seq {seq}: the scene's points are the shape's, bit for bit"
        );
        assert_eq!(expected.len(), 17);
        // Base and tip axes (6 arrows), the tip's from the tip.
        assert_eq!(rod.arrows.len(), 6);
        let tip_x = rod.arrows[3].pose.unwrap().position.unwrap();
        assert_eq!([tip_x.x, tip_x.y, tip_x.z], expected[16]);
        let host = line["host_time"].as_f64().unwrap();
        assert!(
            (*log_time as f64 * 1e-9 - host).abs() < 1e-6,
            "seq {seq}: log time vs host time"
        );
        let wrench = s.entities.iter().find(|e| e.id == "wrench").unwrap();
        assert!(!wrench.arrows.is_empty());
        assert!(
            s.entities.iter().all(|e| e.id != "actuators"),
            "a passive rod: no actuators"
        );
    }
    for w in &wrenches {
        let line = &lines[&w["seq"].as_u64().unwrap()];
        let f = &w["wrench"]["force"];
        let t = &w["wrench"]["torque"];
        let got = [&f["x"], &f["y"], &f["z"], &t["x"], &t["y"], &t["z"]].map(|c| c.as_f64().unwrap());
        let expected: Vec<f64> = crate::common::json_f64s(&line["wrench"]);
        assert_eq!(got.to_vec(), expected);
        assert_eq!(w["header"]["frame_id"], "base");
    }
}

/// A run reading live actuation (the in-process simulator's setpoints for the tendon robot
/// of calib/scenes/tendon-sine.toml): each scene carries entity `actuators`, each tendon's
/// path a line strip at its offset along the shape (`p + R r`, checked against the library's
/// estimate of the published wrench under the published values, whose points are the
/// published ones bit for bit), the chamber's span, and each one's label with its value.
#[test]
fn a_foxglove_client_sees_the_tendons_of_a_live_actuated_run() {
    use rodshape::actuator_view::ActuatorDrawing;
    use rodshape::daemon::actuation::{ActuationSpec, ActuationStream};
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes/tendon-sine.toml");
    let scene = Scene::from_file(&path).unwrap();
    let rod = scene.rod.clone();
    let clock = Clock::new();
    let mut fox = FoxgloveSink::start(
        FoxgloveOptions {
            address: "127.0.0.1:0".parse().unwrap(),
            parent_frame: "ft_sensor".into(),
            base_in_parent: (DMat3::IDENTITY, DVec3::ZERO),
            rod_length: rod.length,
            max_rate_hz: 50.0,
            name: "rodshape test".into(),
            allow_origins: Vec::new(),
        },
        clock,
    )
    .unwrap();
    fox.draw_actuators(ActuatorDrawing::of(&rod).unwrap());
    let mut ws = connect(fox.address());
    let mut scene_channel = None;
    while scene_channel.is_none() {
        if let Message::Text(t) = ws.read().unwrap() {
            let j: Value = serde_json::from_str(&t).unwrap();
            if j["op"] == "advertise" {
                scene_channel = j["channels"]
                    .as_array()
                    .unwrap()
                    .iter()
                    .find(|c| c["topic"] == topics::SCENE)
                    .cloned();
            }
        }
    }
    let subscribe = serde_json::json!({"op": "subscribe", "subscriptions": [
        {"id": 1, "channelId": scene_channel.unwrap()["id"]},
    ]});
    ws.send(Message::Text(subscribe.to_string().into())).unwrap();

    let stream = ActuationStream::udp(ActuationSpec::parse("udp://127.0.0.1:0").unwrap(), &rod).unwrap();
    let (source, _) = SimSource::new(scene, "tendon-sine".into())
        .unwrap()
        .with_actuation(stream.udp_address().unwrap())
        .unwrap();
    let json = Shared::default();
    let sinks: Vec<Box<dyn Sink>> = vec![Box::new(JsonLines::new(json.clone(), clock)), Box::new(fox)];
    let config = DaemonConfig {
        duration: Some(Duration::from_secs(2)),
        stats_every: None,
        ..DaemonConfig::pinned(Scheme::Rk4, 16, 625_000.0)
    };
    let daemon_rod = rod.clone();
    let daemon = std::thread::spawn(move || {
        Daemon::new(config)
            .with_sinks(sinks)
            .with_actuation(Some(stream))
            .run(&daemon_rod, Box::new(source), Arc::new(AtomicBool::new(false)))
            .unwrap()
    });
    let mut scenes: Vec<SceneUpdate> = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(60);
    while scenes.len() < 40 && Instant::now() < deadline {
        let Ok(m) = ws.read() else { break };
        let Message::Binary(b) = m else { continue };
        scenes.push(SceneUpdate::decode(&b[13..]).unwrap());
    }
    let summary = daemon.join().unwrap();
    let lines = json.lines_by_seq();
    assert!(scenes.len() >= 40, "{} scenes: {summary}", scenes.len());
    let mut est = rodshape::Estimator::new(&rod, Scheme::Rk4, 16).unwrap();
    let mut shape = est.new_shape();
    let mut pulled = 0;
    for s in &scenes {
        let entity = s
            .entities
            .iter()
            .find(|e| e.id == "actuators")
            .expect("the actuators' entity");
        let meta = |key: &str| entity.metadata.iter().find(|k| k.key == key).unwrap().value.clone();
        let seq: u64 = meta("seq").parse().unwrap();
        let line = &lines[&seq];
        let values: Vec<f64> = crate::common::json_f64s(&line["actuation"]);
        let wrench: Vec<f64> = crate::common::json_f64s(&line["wrench"]);
        let wrench = rodshape::BaseWrench::from_array(wrench.try_into().unwrap());
        est.estimate_actuated(&wrench, None, &values, &mut shape).unwrap();
        let published: Vec<DVec3> = line["positions"]
            .as_array()
            .unwrap()
            .iter()
            .map(crate::common::json_vec3)
            .collect();
        assert_eq!(
            shape.positions, published,
            "seq {seq}: the library's shape is the published one"
        );
        assert_eq!((entity.lines.len(), entity.texts.len()), (3, 3), "seq {seq}");
        for (k, (strip, label)) in entity.lines.iter().zip(&entity.texts).enumerate() {
            let name = rod.actuator_name(k);
            assert_eq!(
                meta(&name).parse::<f64>().unwrap(),
                values[k],
                "seq {seq}: {name}'s value"
            );
            let shown: f64 = label
                .text
                .strip_prefix(&format!("{name} "))
                .unwrap()
                .split_whitespace()
                .next()
                .unwrap()
                .parse()
                .unwrap();
            assert!((shown - values[k]).abs() <= 5e-4, "{:?} vs {}", label.text, values[k]);
            let got: Vec<DVec3> = strip.points.iter().map(|p| DVec3::new(p.x, p.y, p.z)).collect();
            let want: Vec<DVec3> = match rod.actuators[k].offset {
                Some([y, z]) => shape
                    .positions
                    .iter()
                    .zip(&shape.rotations)
                    .map(|(p, f)| *p + *f * DVec3::new(0.0, y, z))
                    .collect(),
                // The chamber from 0.1 m: points 8 to 16 of 16 segments on 0.2 m.
                None => shape.positions[8..].to_vec(),
            };
            assert_eq!(got.len(), want.len(), "seq {seq}: {name}");
            for (g, w) in got.iter().zip(&want) {
                assert!((*g - *w).length() < 1e-12, "seq {seq}: {name} at {g}, p + R r is {w}");
            }
            // The label at the line's last point (a little above it).
            let at = label.pose.unwrap().position.unwrap();
            assert!((DVec3::new(at.x, at.y, at.z) - *want.last().unwrap()).length() < 0.05 * rod.length);
        }
        pulled += usize::from(values[0] > 0.0);
    }
    assert!(pulled > 10, "{pulled} scenes with t_y pulled");
}
