//! `rodshape shape` end to end: the binary, a rod file, JSON and CSV out.

use std::process::{Command, Output};

use rodshape::{BaseWrench, Estimator, Rod, Scheme};

fn rodshape(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args(args)
        .output()
        .unwrap()
}

fn example() -> String {
    format!("{}/calib/example-rod.toml", env!("CARGO_MANIFEST_DIR"))
}

#[test]
fn json_has_the_documented_keys_and_matches_the_library() {
    let out = rodshape(&["shape", "--rod", &example(), "--wrench", "0,1,0,0,0,0.5"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("scheme rk4") && stderr.contains("32 segments"),
        "{stderr}"
    );
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(doc["scheme"], "rk4");
    assert_eq!(doc["segments"], 32);
    assert_eq!(doc["length"], 1.0);
    let positions = doc["positions"].as_array().unwrap();
    let rotations = doc["rotations"].as_array().unwrap();
    assert_eq!(positions.len(), 33);
    assert_eq!(rotations.len(), 33);
    assert_eq!(rotations[0].as_array().unwrap().len(), 9);
    // Same numbers as the library, bit for bit (JSON keeps shortest round-trip f64).
    let rod = Rod::from_toml_str(&std::fs::read_to_string(example()).unwrap()).unwrap();
    let mut est = Estimator::new(&rod, Scheme::Rk4, 32).unwrap();
    let mut shape = est.new_shape();
    est.estimate(&BaseWrench::from_array([0.0, 1.0, 0.0, 0.0, 0.0, 0.5]), &mut shape)
        .unwrap();
    let tip: Vec<f64> = doc["tip"]["position"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(tip, shape.tip().to_array());
    let r = shape.tip_rotation();
    let row1: Vec<f64> = doc["tip"]["rotation"][1]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(
        row1,
        vec![r.x_axis.y, r.y_axis.y, r.z_axis.y],
        "rotation rows are row-major"
    );
    let flat: Vec<f64> = rotations[32]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(flat[3..6], row1[..]);
}

#[test]
fn flags_override_the_rod_file_and_csv_has_a_row_per_point() {
    let out = rodshape(&[
        "shape",
        "--rod",
        &example(),
        "--wrench",
        "0,-1,0,0,0,-0.5",
        "--scheme",
        "chain-mid",
        "--segments",
        "10",
        "--format",
        "csv",
    ]);
    assert!(out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("chain-mid (from the command line)"), "{stderr}");
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[0], "i,s,x,y,z,r00,r01,r02,r10,r11,r12,r20,r21,r22");
    assert_eq!(lines.len(), 12);
    assert!(lines[11].starts_with("10,1,"));
}

#[test]
fn bad_input_gives_a_message_and_a_failing_status() {
    let cases: [(&[&str], &str); 5] = [
        (
            &["shape", "--rod", "/nonexistent.toml", "--wrench", "0,0,0,0,0,0"],
            "cannot read rod file /nonexistent.toml",
        ),
        (
            &["shape", "--rod", &example(), "--wrench", "0,0,0"],
            "six comma-separated numbers",
        ),
        (
            &["shape", "--rod", &example(), "--wrench", "0,0,0,0,inf,0"],
            "my is inf",
        ),
        (
            &[
                "shape",
                "--rod",
                &example(),
                "--wrench",
                "0,0,0,0,0,0",
                "--scheme",
                "euler",
            ],
            "unknown scheme",
        ),
        (
            &[
                "shape",
                "--rod",
                &example(),
                "--wrench",
                "0,0,0,0,0,0",
                "--segments",
                "0",
            ],
            "segments = 0",
        ),
    ];
    for (args, needle) in cases {
        let out = rodshape(args);
        assert!(!out.status.success(), "{args:?}");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(needle), "{args:?}: {stderr}");
    }
}

#[test]
fn help_explains_units_and_signs() {
    let out = rodshape(&["shape", "--help"]);
    let text = String::from_utf8_lossy(&out.stdout);
    for needle in ["N·m", "base frame", "moment about p0", "x along the rod's tangent"] {
        assert!(text.contains(needle), "help lacks {needle:?}: {text}");
    }
}
