//! Inputs that used to panic, run forever, eat the memory or be accepted silently:
//! each is now a clear error naming what to change (issue "Nothing lost").

use std::process::Command;

fn rodshape(args: &[&str]) -> (bool, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args(args)
        .output()
        .unwrap();
    (out.status.success(), String::from_utf8_lossy(&out.stderr).into_owned())
}

fn temp(name: &str) -> std::path::PathBuf {
    std::env::temp_dir().join(format!("rodshape-refusals-{}-{name}", std::process::id()))
}

const ROD: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/calib/example-rod.toml");

#[test]
fn a_billion_segments_is_refused_with_the_limit_and_the_memory() {
    let (ok, err) = rodshape(&[
        "shape",
        "--rod",
        ROD,
        "--wrench",
        "0,1,0,0,0,0.5",
        "--segments",
        "1000000000",
    ]);
    assert!(!ok);
    assert!(
        err.contains("more than the limit of 2097152") && err.contains("MiB"),
        "{err}"
    );
}

#[test]
fn a_rod_file_past_its_size_limit_is_refused_unread() {
    let path = temp("huge.toml");
    let mut text = std::fs::read_to_string(ROD).unwrap();
    text.push_str(&"# padding\n".repeat(2 << 20));
    std::fs::write(&path, text).unwrap();
    let (ok, err) = rodshape(&["shape", "--rod", path.to_str().unwrap(), "--wrench", "0,1,0,0,0,0"]);
    std::fs::remove_file(&path).unwrap();
    assert!(!ok && err.contains("more than the limit of 16 MiB"), "{err}");
}

#[test]
fn a_million_stations_is_refused() {
    let (ok, err) = rodshape(&[
        "calibrate",
        "stiffness",
        "--recording",
        "/nonexistent",
        "--model",
        "stations",
        "--stations",
        "1000000",
    ]);
    assert!(!ok && err.contains("--stations") && err.contains("1000"), "{err}");
}

#[test]
fn a_recording_of_another_version_or_with_absurd_segments_is_refused() {
    let path = temp("v99.jsonl");
    std::fs::write(
        &path,
        "{\"type\":\"header\",\"format\":\"rodshape-recording\",\"version\":99,\"rod\":\"length = 1.0\"}\n",
    )
    .unwrap();
    let (ok, err) = rodshape(&["replay", path.to_str().unwrap()]);
    assert!(
        !ok && err.contains("version 99") && err.contains("reads rodshape-recording version 1"),
        "{err}"
    );
    let rod = std::fs::read_to_string(ROD).unwrap();
    let header = serde_json::json!({"type": "header", "format": "rodshape-recording", "version": 1, "rod": rod});
    std::fs::write(
        &path,
        format!(
            "{header}\n{{\"type\":\"wrench\",\"seq\":0,\"host_time\":1.0,\"sensor_time\":null,\"wrench\":[0,0,0,0,0,0],\"status\":0}}\n\
             {{\"type\":\"shape\",\"seq\":0,\"scheme\":\"rk4\",\"segments\":1000000000,\"positions\":[]}}\n"
        ),
    )
    .unwrap();
    let (ok, err) = rodshape(&["replay", path.to_str().unwrap()]);
    std::fs::remove_file(&path).unwrap();
    assert!(!ok && err.contains("claims 1000000000 segments"), "{err}");
}

#[test]
fn a_rod_of_more_stations_than_the_limit_is_refused_without_echoing_it() {
    let stations = rodshape::rod::MAX_STATIONS;
    let profile = |n: usize| vec!["1.0"; n].join(", ");
    let path = temp("many-stations.toml");
    std::fs::write(
        &path,
        format!(
            "length = 1.0\n[stiffness]\ntwist = 1.0\nbend_z = 1.0\nbend_y = [{}]\n",
            profile(stations + 1)
        ),
    )
    .unwrap();
    let (ok, err) = rodshape(&["shape", "--rod", path.to_str().unwrap(), "--wrench", "0,1,0,0,0,0"]);
    assert!(!ok && err.contains(&format!("more than {stations} stations")), "{err}");
    assert!(err.len() < 3000, "the message echoes the file: {} bytes", err.len());
    // The limit itself is a rod.
    std::fs::write(
        &path,
        format!(
            "length = 1.0\n[stiffness]\ntwist = 1.0\nbend_z = 1.0\nbend_y = [{}]\n",
            profile(stations)
        ),
    )
    .unwrap();
    let (ok, err) = rodshape(&["shape", "--rod", path.to_str().unwrap(), "--wrench", "0,1,0,0,0,0"]);
    std::fs::remove_file(&path).unwrap();
    assert!(ok, "{err}");
}

/// Issue 28 item 15: what used to start, or end "0 estimated" with exit 0, or say a number
/// without saying whose.
#[test]
fn absurd_sensors_and_calibrations_are_refused_and_said() {
    let run = |extra: &[&str]| {
        let mut args = vec!["run", "--output", "none", "--stats-every", "0", "--duration", "0.5"];
        args.extend_from_slice(extra);
        rodshape(&args)
    };
    for (sensor, said) in [
        ("ati:127.0.0.1:0", "port from 1 to 65535"),
        ("bota:/dev/ttyUSB9@12345", "do not speak 12345 baud"),
        ("ros2:/w@1e9", "outside 0.1 to 20000 Hz"),
    ] {
        let (ok, err) = run(&["--sensor", sensor]);
        assert!(!ok && err.contains(said), "{sensor}: {err}");
    }
    // --calib beside a simulated sensor: said that it does not mount it.
    let calib = concat!(env!("CARGO_MANIFEST_DIR"), "/calib/example-calib.toml");
    let (ok, err) = run(&["--calib", calib]);
    assert!(
        ok && err.contains("a simulated sensor is mounted by its scene"),
        "{err}"
    );
    // A calibration that makes every reading non-finite: a non-zero exit saying so.
    let tare = temp("tare-1e308.toml");
    std::fs::write(
        &tare,
        "[mounting]\nsign = \"on-sensor\"\n[tare]\nforce = [1e308, 1e308, 1e308]\n",
    )
    .unwrap();
    let scene = temp("tare-1e308-scene.toml");
    std::fs::write(
        &scene,
        format!(
            "rod = \"{ROD}\"\n[sensor]\nprotocol = \"bota\"\ncalibration = \"{}\"\n[load]\nkind = \"constant\"\n",
            tare.display()
        ),
    )
    .unwrap();
    let (ok, err) = run(&[&format!("--sensor=sim:{}", scene.display())]);
    assert!(!ok && err.contains("nothing was estimated"), "{err}");
    // A rod so stiff the planner's design loads overflow: said to be the planner's.
    let stiff = temp("stiff.toml");
    std::fs::write(
        &stiff,
        "length = 1.0\n[stiffness]\ntwist = 1e308\nbend_y = 1e308\nbend_z = 1e308\n",
    )
    .unwrap();
    let (ok, err) = run(&["--rod", stiff.to_str().unwrap()]);
    assert!(!ok && err.contains("the planner's design loads"), "{err}");
    for f in [tare, scene, stiff] {
        std::fs::remove_file(f).unwrap();
    }
}
