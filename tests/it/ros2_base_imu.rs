//! `--base-imu ros2:/imu` against an independent DDS peer: Cyclone DDS (from the test
//! virtual environment) publishes `sensor_msgs/msg/Imu` readings on `lo`, the daemon
//! estimates every sample under the apparent gravity `-R_base_imu f` of the newest reading,
//! end to end against the simulator's truth of a rod under that gravity. An IMU at rest on
//! a tilted base (mounted turned on it; `rodshape run` with `--base-pose` too, whose
//! stream the IMU's readings win over) gives the UDP orientation path's gravity; one
//! reading 2 g up gives twice the weight; bad readings are refused and counted by reason.

use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use glam::{DQuat, DVec3};
use rodshape::Rod;
use rodshape::daemon::base_pose::{BasePoseStream, STANDARD_GRAVITY, apparent_gravity, parse_datagram};
use rodshape::ros2::{ImuOptions, Network, base_imu_stream};
use rodshape::scene::Scene;
use serde_json::Value;

use crate::common::{ScratchDir, stdout_json_lines};
use crate::daemon_base_accel::{
    check_apparent_gravity, daemon_rod, error_at_rest, run_with, scene_text, twice_the_weight,
};
use crate::interop::{self, Publisher};

/// The Cyclone DDS publisher of IMU readings `f` (IMU frame, m/s²) at 200 Hz on `/imu`
/// in frame `imu_link` (with six bad readings after each good one when `bad`), on the
/// ROS 2 domain of `slot`, started once the reader exists.
fn publish_imu(python: &Path, test: &str, slot: u16, f: DVec3, bad: bool) -> Publisher {
    let mut args = vec!["publish_imu".to_owned(), "/imu".into(), "imu_link".into(), "200".into()];
    args.extend([f.x, f.y, f.z].map(|v| format!("{v:?}")));
    args.extend([if bad { "1" } else { "0" }, "60"].map(String::from));
    Publisher::start(python, test, slot, &args)
}

/// The IMU stream on the domain of `slot` (frame named or the first reading's, mounted at
/// `imu_in_base`), the publisher of `f`, and the stream once its first reading is in.
fn imu_stream(
    test: &str,
    slot: u16,
    frame: Option<&str>,
    imu_in_base: DQuat,
    f: DVec3,
    bad: bool,
) -> Option<(BasePoseStream, Publisher)> {
    let options = ImuOptions {
        network: Network {
            domain_id: crate::common::dds_domain(slot),
            interface: Some("lo".into()),
        },
        topic: "/imu".into(),
        frame: frame.map(str::to_owned),
        imu_in_base,
    };
    let python = interop::python(test)?;
    let mut stream = base_imu_stream(&options, None).unwrap();
    let publisher = publish_imu(&python, test, slot, f, bad);
    let t0 = Instant::now();
    while stream.newest().is_none() {
        assert!(t0.elapsed() < Duration::from_secs(30), "no IMU reading: {stream:?}");
        std::thread::sleep(Duration::from_millis(5));
    }
    Some((stream, publisher))
}

/// Every line estimated under a reading has the gravity `want` (its shape the estimator's
/// under it, the truth's to the sensor's f32), which matters (the rod file's gravity is
/// 1 cm off); more than 300 of them.
fn check_under(lines: &[Value], rod: &Rod, want: DVec3, said: &str) {
    let (n, worst) = check_apparent_gravity(lines, rod, want);
    eprintln!("{n} estimates under {want} m/s²: tip within {worst:.1e} m of the truth");
    assert!(n > 300 && worst < 2e-6, "{n} {worst:e}: {said}");
    assert!(error_at_rest(lines, rod) > 1e-2, "the IMU's gravity matters");
}

/// An IMU at rest on a tilted base, mounted turned on it: it reads `-M^T R^T g`, and every
/// sample is estimated under the gravity the UDP orientation path gives the same tilt,
/// `R^T g`, to round-off. Through `rodshape run`, with an orientation stream beside it
/// (`--base-pose udp://`, silent here) that the IMU's readings win over.
#[test]
fn an_imu_at_rest_on_a_tilted_base_gives_the_orientation_paths_gravity() {
    let test = "ros2_base_imu_rest";
    let Some(python) = interop::python(test) else {
        return;
    };
    let tilt = DQuat::from_axis_angle(DVec3::new(0.3, 1.0, 0.2).normalize(), 0.5);
    // What the UDP path makes of this orientation.
    let datagram = format!(
        r#"{{"t":1,"orientation":[{:?},{:?},{:?},{:?}]}}"#,
        tilt.w, tilt.x, tilt.y, tilt.z
    );
    let (_, q, a) = parse_datagram(datagram.as_bytes()).unwrap();
    let want = apparent_gravity(q, a);
    // The IMU on the base: a quarter turn about z, tipped by 0.3 rad about its x; it
    // reads the specific force in its own axes.
    let m = DQuat::from_rotation_z(std::f64::consts::FRAC_PI_2) * DQuat::from_rotation_x(0.3);
    let f = m.inverse() * -want;
    let dir = ScratchDir::new("base-imu-cli");
    let rod_file = Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/example-rod.toml");
    let scene_file = dir.join("tilted.toml");
    std::fs::write(
        &scene_file,
        scene_text(rod_file.to_str().unwrap(), Some(want), [0.0, 0.3, 0.0]),
    )
    .unwrap();
    let rod = daemon_rod(&Scene::from_file(&scene_file).unwrap());
    let daemon = Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .arg("run")
        .arg(format!("--sensor=sim:{}", scene_file.display()))
        .args([
            "--scheme",
            "rk4",
            "--segments",
            "32",
            "--duration",
            "2.5",
            "--format",
            "jsonl",
        ])
        .args([
            "--ros2-interface",
            "lo",
            "--base-pose",
            "udp://127.0.0.1:0",
            "--base-imu",
            "ros2:/imu",
        ])
        .arg(format!("--imu-rotation={:?},{:?},{:?},{:?}", m.w, m.x, m.y, m.z))
        .env("ROS_DOMAIN_ID", interop::domain(6))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let publisher = publish_imu(&python, test, 6, f, false);
    let out = daemon.wait_with_output().unwrap();
    let sent = publisher.stop();
    let said = String::from_utf8_lossy(&out.stderr);
    eprintln!("{said}\nsent {sent}");
    check_under(&stdout_json_lines(&out), &rod, want, &said);
    assert!(said.contains("its readings win over the base pose's"), "{said}");
    assert!(
        said.contains("the IMU's frame is \"imu_link\" (the first reading's"),
        "{said}"
    );
    assert!(said.contains(" used, 0 rejected;"), "{said}");
}

/// An IMU reading 2 g up (the base accelerating up at g): twice the weight, to round-off;
/// between the good readings, bad ones (a NaN, 25 g, another frame, a stamp 1 s back, no
/// acceleration, and a message cut after its header that DDS cannot decode) are refused,
/// each counted by its reason, none ever used.
#[test]
fn an_imu_reading_2g_up_doubles_the_weight_and_bad_readings_are_counted() {
    let (scene, rod, twice) = twice_the_weight();
    let f = DVec3::new(0.0, 0.0, 2.0 * STANDARD_GRAVITY);
    let Some((stream, publisher)) = imu_stream("ros2_base_imu_2g", 7, Some("imu_link"), DQuat::IDENTITY, f, true)
    else {
        return;
    };
    let (summary, lines) = run_with(scene, 0.8, "imu-2g", stream);
    let sent = publisher.stop();
    eprintln!("{summary}\nsent {sent}");
    check_under(&lines, &rod, twice, &summary.to_string());
    let p = summary.base_pose.unwrap();
    assert!(p.accepted > 50, "{summary}");
    // Each bad kind refused under its reason (best effort: a reading may be lost, never
    // taken for another kind); nothing else refused, nothing counted twice.
    for (count, kinds) in [(p.malformed, 3), (p.acceleration, 1), (p.frame, 1), (p.went_back, 1)] {
        assert!(count >= kinds * p.accepted / 2, "{summary}");
    }
    assert_eq!(
        p.rejected,
        p.malformed + p.acceleration + p.frame + p.went_back,
        "{summary}"
    );
    assert_eq!(p.received, p.accepted + p.rejected, "{summary}");
    assert!(p.received <= 7 * sent["good"].as_u64().unwrap(), "{summary}: {sent}");
    let said = summary.to_string();
    for reason in [
        "malformed",
        "acceleration beyond 20 g",
        "another frame",
        "time went back",
    ] {
        assert!(said.contains(reason), "{said}");
    }
}
