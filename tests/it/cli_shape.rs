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
    let tip: Vec<f64> = crate::common::json_f64s(&doc["tip"]["position"]);
    assert_eq!(tip, shape.tip().to_array());
    let r = shape.tip_rotation();
    let row1: Vec<f64> = crate::common::json_f64s(&doc["tip"]["rotation"][1]);
    assert_eq!(
        row1,
        vec![r.x_axis.y, r.y_axis.y, r.z_axis.y],
        "rotation rows are row-major"
    );
    let flat: Vec<f64> = crate::common::json_f64s(&rotations[32]);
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
            "[possible values: chain,",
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

#[test]
fn internal_loads_gravity_and_the_first_bending_frequency() {
    let dir = std::env::temp_dir().join(format!("rodshape-cli-internal-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let rod_path = dir.join("soft.toml");
    std::fs::write(
        &rod_path,
        "length = 0.5\n[stiffness]\ntwist = 0.02\nbend_y = 0.03\nbend_z = 0.03\nstretch = 40\nshear_y = 20\nshear_z = 20\n[gravity]\nlinear_density = 0.2\n[section]\nradius = 0.01\nmax_strain = 0.02\n",
    )
    .unwrap();
    let rod_file = rod_path.to_str().unwrap();
    let wrench = "0.5,0.2,0,0,0,0.06";
    let out = rodshape(&["shape", "--rod", rod_file, "--wrench", wrench, "--internal"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stderr = String::from_utf8_lossy(&out.stderr);
    // The first bending frequency from EI and the density (the library's value).
    let rod = Rod::from_toml_str(&std::fs::read_to_string(&rod_path).unwrap()).unwrap();
    let f1 = rodshape::modal::first_bending_frequency(&rod).unwrap();
    assert!(
        stderr.contains(&format!("first bending frequency {f1:.3} Hz")),
        "{stderr}"
    );
    assert!(stderr.contains("exceeds the rod's max_strain 0.02"), "{stderr}");
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let internal = doc["internal"].as_array().unwrap();
    assert_eq!(internal.len(), 33);
    // At the base: the base wrench itself, and the surface strain r |m| / EI + P/EA.
    assert_eq!(internal[0]["force"][0], 0.5);
    assert_eq!(internal[0]["moment"][2], 0.06);
    let base_strain = internal[0]["surface_strain"].as_f64().unwrap();
    assert!(
        (base_strain - (0.01 * 0.06 / 0.03 + 0.5 / 40.0)).abs() < 1e-15,
        "{base_strain}"
    );
    // The weight: the force at the tip is f_b - rho g L.
    let tip_fz = internal[32]["force"][2].as_f64().unwrap();
    assert!((tip_fz - 0.2 * 9.81 * 0.5).abs() < 1e-14, "{tip_fz}");

    // --gravity: the base turned; the library gives the same shape.
    let out = rodshape(&[
        "shape",
        "--rod",
        rod_file,
        "--wrench",
        wrench,
        "--gravity",
        "-9.81,0,0",
        "--format",
        "csv",
        "--internal",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8(out.stdout).unwrap();
    let header = text.lines().next().unwrap();
    assert!(
        header.ends_with(",nx,ny,nz,mx,my,mz,axial_strain,bending_strain,surface_strain"),
        "{header}"
    );
    let last: Vec<f64> = text
        .lines()
        .last()
        .unwrap()
        .split(',')
        .map(|v| v.parse().unwrap())
        .collect();
    let mut est = Estimator::new(&rod, Scheme::Rk4, 32).unwrap();
    let mut shape = est.new_shape();
    est.estimate_with_gravity(&wrench.parse().unwrap(), glam::DVec3::new(-9.81, 0.0, 0.0), &mut shape)
        .unwrap();
    assert_eq!(&last[2..5], &shape.tip().to_array());
    // Tip force along x: 0.5 + 0.2 * 9.81 * 0.5.
    assert!((last[14] - (0.5 + 0.981)).abs() < 1e-14, "{}", last[14]);

    // Errors: a gravity vector for a massless rod, a bad vector.
    let out = rodshape(&[
        "shape",
        "--rod",
        &example(),
        "--wrench",
        wrench,
        "--gravity",
        "0,0,-9.81",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("linear_density"));
    let out = rodshape(&["shape", "--rod", rod_file, "--wrench", wrench, "--gravity", "0,nan,1"]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("not a finite number"));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `shape`'s `error_estimate` (m) and `inaccurate` against the reference's true error: a
/// load the default discretisation resolves, and one it does not (issue 28 item 16: 3000 N
/// on the example rod put rk4/32's tip 9% of L off with nothing said).
#[test]
fn shape_gives_its_own_error_and_says_when_it_is_inaccurate() {
    use rodshape::reference::reference_shape;
    let rod = Rod::from_toml_str(&std::fs::read_to_string(example()).unwrap()).unwrap();
    for (wrench, inaccurate) in [("0,1,0,0,0,0.5", false), ("0,3000,0,0,0,0", true)] {
        let out = rodshape(&["shape", "--rod", &example(), "--wrench", wrench, "--segments", "32"]);
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{stderr}");
        let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        // null: the second grid's pass overflowed, nothing bounds the error.
        let estimated = doc["error_estimate"].as_f64().unwrap_or(f64::INFINITY);
        assert_eq!(doc["inaccurate"], inaccurate, "{wrench}: {stderr}");
        assert_eq!(stderr.contains("warning: inaccurate"), inaccurate, "{stderr}");
        let w: Vec<f64> = wrench.split(',').map(|v| v.parse().unwrap()).collect();
        let exact = reference_shape(&rod, &BaseWrench::from_array(w.try_into().unwrap()), 1, 1e-13)
            .unwrap()
            .0
            .tip();
        let truth = (crate::common::json_vec3(&doc["tip"]["position"]) - exact).length();
        eprintln!("{wrench}: estimated {estimated:.3e} m, true {truth:.3e} m");
        assert!(
            estimated > truth / 3.0 && (inaccurate || estimated < truth * 3.0),
            "{wrench}: estimated {estimated:e} m, true {truth:e} m"
        );
        assert_eq!(truth > 1e-6 * rod.length, inaccurate);
    }
    // With 64 segments the second grid (32) resolves the 3000 N: an estimate, not a bound.
    let out = rodshape(&[
        "shape",
        "--rod",
        &example(),
        "--wrench",
        "0,3000,0,0,0,0",
        "--segments",
        "64",
    ]);
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(doc["inaccurate"], true);
    assert!(doc["error_estimate"].as_f64().is_some_and(|e| e > 1e-3), "{doc}");
    // A load that overflows the pass itself: said with what resolves it.
    let out = rodshape(&["shape", "--rod", &example(), "--wrench", "0,1e4,0,0,0,0"]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && stderr.contains("more --segments"), "{stderr}");
}
