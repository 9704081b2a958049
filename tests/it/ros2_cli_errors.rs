//! Bad ROS 2, Foxglove and IMU settings stop `rodshape run` at once with a message naming the
//! setting and what would be right (no network traffic: each fails before a participant
//! or a server exists).

use std::process::Command;

fn run(args: &[&str], env: &[(&str, &str)]) -> String {
    let mut c = Command::new(env!("CARGO_BIN_EXE_rodshape"));
    c.args([
        "run",
        "--scheme",
        "rk4",
        "--segments",
        "8",
        "--duration",
        "1",
        "--format",
        "none",
    ])
    .args(args)
    .env_remove("ROS_DOMAIN_ID");
    for (k, v) in env {
        c.env(k, v);
    }
    let out = c.output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(!out.status.success(), "{args:?} should fail: {stderr}");
    stderr
}

#[test]
fn bad_ros2_and_foxglove_settings_are_named() {
    let e = run(&["--ros2", "--ros2-interface", "nosuch0"], &[]);
    assert!(
        e.contains("--ros2-interface nosuch0") && e.contains("no such interface") && e.contains("lo"),
        "{e}"
    );
    let e = run(&["--ros2"], &[("ROS_DOMAIN_ID", "abc")]);
    assert!(e.contains("ROS_DOMAIN_ID=\"abc\"") && e.contains("0..=232"), "{e}");
    let e = run(&["--ros2"], &[("ROS_DOMAIN_ID", "300")]);
    assert!(e.contains("ROS_DOMAIN_ID=\"300\""), "{e}");
    let e = run(&["--ros2", "--ros2-namespace", "/1robot"], &[]);
    assert!(e.contains("--ros2-namespace") && e.contains("/1robot"), "{e}");
    let e = run(&["--ros2", "--ros2-hz", "0"], &[]);
    assert!(e.contains("--ros2-hz 0"), "{e}");
    let e = run(&["--sensor", "ros2:/ft/w-1"], &[]);
    assert!(e.contains("ros2:/ft/w-1") && e.contains("/ft/w-1"), "{e}");
    let e = run(&["--sensor", "ros2:/ft/wrench@fast"], &[]);
    assert!(e.contains("\"fast\"") && e.contains("Hz"), "{e}");
    let e = run(&["--foxglove", "localhost:8765"], &[]);
    assert!(
        e.contains("--foxglove \"localhost:8765\"") && e.contains("IP:PORT"),
        "{e}"
    );
    let e = run(&["--foxglove", "--foxglove-hz=-1"], &[]);
    assert!(e.contains("--foxglove-hz -1"), "{e}");
    let calib = std::env::temp_dir().join(format!("rodshape-bad-frame-{}.toml", std::process::id()));
    std::fs::write(&calib, "[mounting]\nsign = \"on-sensor\"\nframe = \"a b\"\n").unwrap();
    let e = run(&["--ros2", "--calib", calib.to_str().unwrap()], &[]);
    let _ = std::fs::remove_file(&calib);
    assert!(e.contains("mounting.frame") && e.contains("\"a b\""), "{e}");
}

#[test]
fn bad_base_imu_settings_are_named() {
    let e = run(&["--base-imu", "tcp://127.0.0.1:1"], &[]);
    assert!(
        e.contains("--base-imu \"tcp://127.0.0.1:1\"") && e.contains("ros2:/TOPIC"),
        "{e}"
    );
    // The built-in scene's rod has no mass: its gravity would change nothing.
    let e = run(&["--base-imu", "ros2:/imu"], &[]);
    assert!(e.contains("--base-imu: the rod has no mass"), "{e}");
    let heavy = ["--sensor", "sim:calib/scenes/bota-tilt.toml", "--base-imu"];
    let e = run(&[&heavy[..], &["ros2:/imu-1"]].concat(), &[]);
    assert!(e.contains("--base-imu ros2:/imu-1"), "{e}");
    let e = run(
        &[&heavy[..], &["ros2:/imu", "--imu-rotation", "1,0,0,0.5"]].concat(),
        &[],
    );
    assert!(
        e.contains("--imu-rotation \"1,0,0,0.5\"") && e.contains("norm 1"),
        "{e}"
    );
    let e = run(&[&heavy[..], &["ros2:/imu", "--imu-rotation", "1,0,0"]].concat(), &[]);
    assert!(e.contains("four finite numbers"), "{e}");
    let e = run(&["--imu-frame", "imu_link"], &[]);
    assert!(e.contains("--base-imu"), "{e}");
}
