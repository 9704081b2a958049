//! ROS 2 against an independent DDS implementation (Cyclone DDS, from Python, no ROS
//! install): the daemon's `--ros2` topics are read with the ROS 2 message types declared
//! in Cyclone's IDL and every field of every message received is checked against the
//! daemon's JSON line of the same sample; and WrenchStamped messages published by
//! Cyclone are estimated by `--sensor ros2:`, every one, exactly.
//!
//! All DDS traffic stays on loopback: Cyclone is bound to `lo` with multicast off and
//! the unicast peer 127.0.0.1 (`CYCLONEDDS_URI`), the daemon to `lo` (`--ros2-interface lo`).
//! Each test has its own ROS 2 domain.
//!
//! Needs the Python venv of tests/it/interop/mod.rs; without it the test says so and skips,
//! unless `RODSHAPE_REQUIRE_CYCLONE=1` (set by `.ci/run`).

use crate::interop;

use std::collections::HashMap;
use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};

use glam::{DMat3, DQuat, DVec3};
use rodshape::ros2::msg::Time;
use rodshape::sensor::SensorWrench;
use rodshape::sensor::mounting::Mounting;
use serde_json::Value;

/// The example calibration with its sensor frame named.
fn calibration(dir: &std::path::Path) -> (std::path::PathBuf, String) {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/calib/example-calib.toml"))
        .unwrap()
        .replace("[mounting]\n", "[mounting]\nframe = \"bota_ft\"\n");
    let path = dir.join("calib.toml");
    std::fs::write(&path, &text).unwrap();
    (path, text)
}

fn v(x: &Value) -> Vec<f64> {
    x.as_array().unwrap().iter().map(|c| c.as_f64().unwrap()).collect()
}

fn vec3(x: &Value) -> DVec3 {
    let a = v(x);
    assert_eq!(a.len(), 3, "{x}");
    DVec3::new(a[0], a[1], a[2])
}

fn quat(x: &Value) -> DQuat {
    let a = v(x);
    assert_eq!(a.len(), 4, "{x}");
    DQuat::from_xyzw(a[0], a[1], a[2], a[3])
}

fn stamp(h: &Value) -> (i64, u64) {
    (h["stamp"][0].as_i64().unwrap(), h["stamp"][1].as_u64().unwrap())
}

/// The rotation a unit quaternion stands for, checked column by column against `m`.
fn assert_rotation(q: DQuat, m: DMat3, what: &str) {
    assert!((q.length() - 1.0).abs() < 1e-12, "{what}: |q| = {}", q.length());
    for i in 0..3 {
        let e = DVec3::AXES[i];
        let d = (q * e - m.col(i)).length();
        assert!(d < 1e-12, "{what}: axis {i} off by {d:e}");
    }
}

#[test]
fn ros2_topics_match_the_json_lines_field_by_field() {
    let Some(python) = interop::python("ros2_interop") else {
        return;
    };
    let dir = interop::temp_dir("ros2-out");
    let uri = interop::cyclone_config(&dir);
    let domain = interop::domain(0);
    let (calib, calib_text) = calibration(&dir);
    let mut sub = Command::new(&python)
        .arg(interop::script("cyclone_ros2.py"))
        .args(["subscribe", "/rodshape", "40", "90"])
        .env("CYCLONEDDS_URI", &uri)
        .env("ROS_DOMAIN_ID", &domain)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(sub.stdout.take().unwrap()).lines();
    assert_eq!(lines.next().unwrap().unwrap(), "\"ready\"");
    let daemon = Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args(["run", "--ros2", "--ros2-interface", "lo", "--calib"])
        .arg(&calib)
        .args(["--duration", "6", "--scheme", "rk4", "--segments", "8"])
        .args(["--stats-every", "0", "--output", "jsonl"])
        .env("ROS_DOMAIN_ID", &domain)
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&daemon.stderr);
    assert!(daemon.status.success(), "{stderr}");
    let received: Vec<Value> = lines.map(|l| serde_json::from_str(&l.unwrap()).unwrap()).collect();
    let _ = sub.wait();
    // The daemon's JSON lines by the stamp its host time gives.
    let mut by_stamp: HashMap<(i64, u64), Value> = HashMap::new();
    for line in String::from_utf8(daemon.stdout).unwrap().lines() {
        let j: Value = serde_json::from_str(line).unwrap();
        let t = Time::from_unix(j["host_time"].as_f64().unwrap());
        by_stamp.insert((t.sec as i64, t.nanosec as u64), j);
    }
    assert!(by_stamp.len() > 1000, "{} lines; {stderr}", by_stamp.len());
    let line = |h: &Value, what: &str| -> Value {
        assert_eq!(h["frame_id"], "base", "{what}");
        by_stamp
            .get(&stamp(h))
            .unwrap_or_else(|| panic!("{what}: no JSON line has the stamp {:?}", stamp(h)))
            .clone()
    };
    let mounting = Mounting::from_toml_str(&calib_text).unwrap();
    let mut counts: HashMap<String, usize> = HashMap::new();
    for m in &received {
        let Some(topic) = m["topic"].as_str() else {
            continue;
        };
        *counts.entry(topic.to_owned()).or_default() += 1;
        match topic {
            "shape" => {
                let j = line(&m["header"], "shape");
                let positions = j["positions"].as_array().unwrap();
                let poses = m["poses"].as_array().unwrap();
                assert_eq!(poses.len(), positions.len());
                assert_eq!(poses.len(), 9);
                for (i, (p, q)) in poses.iter().zip(positions).enumerate() {
                    assert_eq!(p["header"], m["header"], "pose {i}");
                    assert_eq!(v(&p["position"]), v(q), "pose {i}: the position bit for bit");
                    let o = quat(&p["orientation"]);
                    assert!((o.length() - 1.0).abs() < 1e-12, "pose {i}: |q| = {}", o.length());
                }
                assert_eq!(quat(&poses[0]["orientation"]), DQuat::IDENTITY, "the base frame");
                let rows = &j["tip"]["rotation"];
                let r = DMat3::from_cols(vec3(&rows[0]), vec3(&rows[1]), vec3(&rows[2])).transpose();
                assert_rotation(quat(&poses[8]["orientation"]), r, "the tip pose in the path");
                // The points' frames are the rod's: each tangent points to the next point
                // (to the discretisation's accuracy, here a few 1e-3).
                for i in 0..8 {
                    let t = quat(&poses[i]["orientation"]) * DVec3::X;
                    let chord = (vec3(&positions[i + 1]) - vec3(&positions[i])).normalize();
                    assert!(t.dot(chord) > 0.99, "pose {i}: tangent {t} vs chord {chord}");
                }
            }
            "tip" => {
                let j = line(&m["header"], "tip");
                assert_eq!(v(&m["pose"]["position"]), v(&j["tip"]["position"]));
                let rows = &j["tip"]["rotation"];
                let r = DMat3::from_cols(vec3(&rows[0]), vec3(&rows[1]), vec3(&rows[2])).transpose();
                assert_rotation(quat(&m["pose"]["orientation"]), r, "tip");
            }
            "wrench" => {
                let j = line(&m["header"], "wrench");
                let w = v(&j["wrench"]);
                assert_eq!(v(&m["force"]), w[..3].to_vec());
                assert_eq!(v(&m["torque"]), w[3..].to_vec());
            }
            "tf_static" => {
                let t = &m["transforms"].as_array().unwrap()[..];
                assert_eq!(t.len(), 1);
                let t = &t[0];
                assert_eq!(
                    t["header"]["frame_id"], "bota_ft",
                    "the calibration's frame is the parent"
                );
                assert_eq!(t["child_frame_id"], "base");
                // v_sensor = Rᵀ v_base + offset, with the file's rows of R and its offset.
                assert_eq!(vec3(&t["translation"]), DVec3::new(0.0, 0.0, 0.035));
                let rt = DMat3::from_cols_array_2d(&[[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]);
                assert_rotation(quat(&t["rotation"]), rt, "tf_static");
                assert_eq!(mounting.base_in_sensor().0, rt);
            }
            other => panic!("unexpected topic {other}"),
        }
    }
    for topic in ["shape", "tip", "wrench"] {
        assert!(counts.get(topic).copied().unwrap_or(0) >= 40, "{counts:?}; {stderr}");
    }
    assert_eq!(counts.get("tf_static"), Some(&1), "{counts:?}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_ros2_wrench_topic_is_estimated_message_for_message() {
    let Some(python) = interop::python("ros2_interop") else {
        return;
    };
    let dir = interop::temp_dir("ros2-in");
    let uri = interop::cyclone_config(&dir);
    let domain = interop::domain(1);
    let (calib, calib_text) = calibration(&dir);
    let daemon = Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args([
            "run",
            "--sensor",
            "ros2:/test/ft/wrench@200",
            "--ros2-interface",
            "lo",
            "--calib",
        ])
        .arg(&calib)
        .args(["--duration", "20", "--scheme", "rk4", "--segments", "8"])
        .args(["--stats-every", "0", "--output", "jsonl"])
        .env("ROS_DOMAIN_ID", &domain)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let publish = |frame: &str, count: &str| {
        let out = Command::new(&python)
            .arg(interop::script("cyclone_ros2.py"))
            .args(["publish", "/test/ft/wrench", frame, count, "200", "15"])
            .env("CYCLONEDDS_URI", &uri)
            .env("ROS_DOMAIN_ID", &domain)
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        String::from_utf8(out.stdout)
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str::<Value>(l).unwrap())
            .filter(|j| j.get("i").is_some())
            .collect::<Vec<_>>()
    };
    let sent = publish("bota_ft", "400");
    let wrong = publish("tool0", "25");
    assert_eq!((sent.len(), wrong.len()), (400, 25));
    let out = daemon.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let lines: Vec<Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(
        lines.len(),
        400,
        "every message in the calibration's frame, and no other; {stderr}"
    );
    assert!(
        stderr.contains("\"tool0\"")
            && stderr.contains("\"bota_ft\"")
            && stderr.contains("25 messages in another frame"),
        "the wrong frame is named: {stderr}"
    );
    let mounting = Mounting::from_toml_str(&calib_text).unwrap();
    let mut on_stamp = 0;
    for (i, (line, s)) in lines.iter().zip(&sent).enumerate() {
        assert_eq!(line["seq"], i as u64);
        let f = i as f64;
        let reading = SensorWrench::from_array([f / 1000.0, 2.0 * f / 1000.0, -f / 1000.0, 0.5, -0.25, f / 1e4]);
        assert_eq!(
            v(&line["wrench"]),
            mounting.apply(&reading).to_array().to_vec(),
            "message {i}"
        );
        let stamp = s["stamp"][0].as_f64().unwrap() + s["stamp"][1].as_f64().unwrap() * 1e-9;
        let host = line["host_time"].as_f64().unwrap();
        // The stamp is the host time (to the f64's resolution), unless it lies after the
        // message's arrival by the host's clock (then the arrival: host time never follows
        // it), which only a drift between the two clocks can cause here.
        assert!(
            host <= stamp + 2e-6 && stamp - host < 0.05,
            "message {i}: host time {host} vs stamp {stamp}"
        );
        on_stamp += usize::from((host - stamp).abs() < 2e-6);
    }
    assert!(on_stamp >= 390, "{on_stamp} of 400 host times are their stamps");
    let _ = std::fs::remove_dir_all(&dir);
}
