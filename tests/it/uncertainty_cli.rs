//! Where the covariances come from and where they go, through the binary:
//! `calibrate tare` edits the calibration file in place (comments kept, FILE.bak, the
//! changes printed) with the noise covariance about a linear drift, and refuses a loaded
//! recording without --force; `calibrate stiffness` writes `stiffness.covariance`;
//! `shape --wrench-sigma` gives the documented keys; a covariance that is not one is an
//! error naming the file.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use rodshape::sensor::mounting::{Calibration, Mounting};

fn rodshape(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args(args)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rodshape-uncertainty-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The recording's wrenches and times (JSON lines of `calibrate simulate`).
fn wrenches(path: &Path) -> Vec<[f64; 6]> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .filter(|v| v.get("wrench").is_some())
        .map(|v| std::array::from_fn(|i| v["wrench"][i].as_f64().unwrap()))
        .collect()
}

#[test]
fn tare_edits_the_calibration_in_place_with_the_noise_and_refuses_a_loaded_rod() {
    let d = dir("tare");
    let rod = root().join("calib/example-rod.toml");
    let calib = d.join("sensor.toml");
    let original = std::fs::read_to_string(root().join("calib/example-calib.toml")).unwrap();
    std::fs::write(&calib, &original).unwrap();
    let unloaded = d.join("unloaded.jsonl");
    let o = rodshape(&[
        "calibrate",
        "simulate",
        "--rod",
        s(&rod),
        "--unloaded",
        "--samples",
        "2000",
        "--noise",
        "0.002",
        "--bias",
        "0.1,-0.2,0.05,0.01,0.0,0.002",
        "--seed",
        "4",
        "--out",
        s(&unloaded),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let o = rodshape(&[
        "calibrate",
        "tare",
        "--recording",
        s(&unloaded),
        "--rod",
        s(&rod),
        "--calib",
        s(&calib),
        "--out",
        s(&d.join("tare.toml")),
    ]);
    let err = stderr(&o);
    assert!(o.status.success(), "{err}");
    // Edited in place: every comment of the user's file is still there, the old file is kept.
    let edited = std::fs::read_to_string(&calib).unwrap();
    for line in original.lines().filter(|l| l.trim_start().starts_with('#')) {
        assert!(edited.contains(line), "comment {line:?} lost:\n{edited}");
    }
    assert!(edited.contains("# m: p0 relative to the sensor origin"), "{edited}");
    assert_eq!(std::fs::read_to_string(d.join("sensor.toml.bak")).unwrap(), original);
    assert!(
        err.contains("tare.force: [0.12, -0.05, 0.31]") && err.contains("noise.covariance: (absent) ->"),
        "{err}"
    );
    // The noise, in sensor axes, maps back to the covariance of the recorded (base-frame)
    // wrenches: checked against the sample covariance computed here (the simulated noise
    // has no drift, so about the mean and about a line agree to O(1/n)).
    let c = Calibration::from_toml_str(&edited).unwrap();
    let m = Mounting::from_calibration(&c).unwrap();
    let base = m.base_covariance(&c.noise.unwrap().covariance.unwrap());
    let w = wrenches(&unloaded);
    let n = w.len() as f64;
    let mean: [f64; 6] = std::array::from_fn(|k| w.iter().map(|x| x[k]).sum::<f64>() / n);
    for a in 0..6 {
        let var = w.iter().map(|x| (x[a] - mean[a]).powi(2)).sum::<f64>() / (n - 1.0);
        assert!((base[a][a] / var - 1.0).abs() < 5e-3, "{a}: {} vs {var}", base[a][a]);
    }
    // A loaded recording (random loads bending the rod by up to half its length) is refused
    // and nothing is written; --force writes it.
    let loaded = d.join("loaded.jsonl");
    let o = rodshape(&[
        "calibrate",
        "simulate",
        "--rod",
        s(&rod),
        "--samples",
        "200",
        "--noise",
        "0.002",
        "--out",
        s(&loaded),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let before = std::fs::read_to_string(&calib).unwrap();
    let o = rodshape(&[
        "calibrate",
        "tare",
        "--recording",
        s(&loaded),
        "--rod",
        s(&rod),
        "--calib",
        s(&calib),
    ]);
    let err = stderr(&o);
    assert!(!o.status.success(), "{err}");
    assert!(
        err.contains("does not look like a recording of the unloaded rod") && err.contains("--force"),
        "{err}"
    );
    assert_eq!(std::fs::read_to_string(&calib).unwrap(), before, "nothing written");
    let o = rodshape(&[
        "calibrate",
        "tare",
        "--recording",
        s(&loaded),
        "--rod",
        s(&rod),
        "--calib",
        s(&calib),
        "--force",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_ne!(std::fs::read_to_string(&calib).unwrap(), before);
    // A load that comes and goes (a touch mid-recording) is refused without a rod file too.
    let touched = d.join("touched.jsonl");
    let text: String = std::fs::read_to_string(&unloaded)
        .unwrap()
        .lines()
        .enumerate()
        .map(|(i, l)| {
            let mut v: serde_json::Value = serde_json::from_str(l).unwrap();
            if let Some(w) = v.get_mut("wrench") {
                w[1] = (w[1].as_f64().unwrap() + if (800..1200).contains(&i) { 0.2 } else { 0.0 }).into();
            }
            v.to_string() + "\n"
        })
        .collect();
    std::fs::write(&touched, text).unwrap();
    let o = rodshape(&["calibrate", "tare", "--recording", s(&touched)]);
    let err = stderr(&o);
    assert!(!o.status.success() && err.contains("fy varies"), "{err}");
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn a_covariance_that_is_not_one_is_an_error_naming_the_file() {
    let d = dir("bad");
    let bad = d.join("bad-noise.toml");
    std::fs::write(
        &bad,
        "[mounting]\nsign = \"on-sensor\"\n[noise]\ncovariance = [[1, 2, 0, 0, 0, 0], [2, 1, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0], [0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 1]]\n",
    )
    .unwrap();
    let rod = root().join("calib/example-rod.toml");
    for args in [
        vec![
            "shape",
            "--rod",
            s(&rod),
            "--wrench",
            "0,1,0,0,0,0.5",
            "--uncertainty",
            "--calib",
            s(&bad),
        ],
        vec![
            "run",
            "--uncertainty",
            "--calib",
            s(&bad),
            "--duration",
            "0.1",
            "--format",
            "none",
        ],
    ] {
        let o = rodshape(&args);
        let err = stderr(&o);
        assert!(!o.status.success(), "{args:?}: {err}");
        assert!(
            err.contains(s(&bad)) && err.contains("noise.covariance") && err.contains("not positive semi-definite"),
            "{args:?}: {err}"
        );
    }
    let asym = d.join("asym.toml");
    std::fs::write(
        &asym,
        "[mounting]\nsign = \"on-sensor\"\n[noise]\ncovariance = [[1, 0.5, 0, 0, 0, 0], [0.4, 1, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0], [0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 1]]\n",
    )
    .unwrap();
    let o = rodshape(&[
        "shape",
        "--rod",
        s(&rod),
        "--wrench",
        "0,1,0,0,0,0.5",
        "--uncertainty",
        "--calib",
        s(&asym),
    ]);
    let err = stderr(&o);
    assert!(
        !o.status.success() && err.contains(s(&asym)) && err.contains("not symmetric"),
        "{err}"
    );
    // Nothing uncertain: said, not silently zero.
    let o = rodshape(&["shape", "--rod", s(&rod), "--wrench", "0,1,0,0,0,0.5", "--uncertainty"]);
    assert!(
        !o.status.success() && stderr(&o).contains("nothing is uncertain"),
        "{}",
        stderr(&o)
    );
    let o = rodshape(&[
        "shape",
        "--rod",
        s(&rod),
        "--wrench",
        "0,1,0,0,0,0.5",
        "--wrench-sigma",
        "1,1,1,1,1",
    ]);
    assert!(!o.status.success() && stderr(&o).contains("six"), "{}", stderr(&o));
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn shape_gives_the_covariance_keys_and_stiffness_covariance_flows_from_the_calibration() {
    let d = dir("stiffness");
    let rod = root().join("calib/example-rod.toml");
    let o = rodshape(&[
        "shape",
        "--rod",
        s(&rod),
        "--wrench",
        "0,1,0,0,0,0.5",
        "--wrench-sigma",
        "0.01,0.01,0.01,0.001,0.001,0.001",
        "--uncertainty-method",
        "sigma-point",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let points = v["positions"].as_array().unwrap().len();
    assert_eq!(v["position_covariances"].as_array().unwrap().len(), points);
    assert_eq!(
        v["position_covariances"][0],
        serde_json::json!(vec![0.0; 9]),
        "the base is exact"
    );
    assert_eq!(v["uncertainty"]["method"], "sigma-point");
    assert_eq!(v["uncertainty"]["sources"], serde_json::json!(["wrench"]));
    assert_eq!(v["uncertainty"]["passes"], 13);
    let tip: Vec<f64> = crate::common::json_f64s(&v["position_covariances"][points - 1]);
    for i in 0..3 {
        for j in 0..3 {
            assert_eq!(v["tip"]["position_covariance"][i][j].as_f64().unwrap(), tip[3 * i + j]);
            assert_eq!(tip[3 * i + j], tip[3 * j + i], "symmetric");
        }
    }
    let sigma = v["tip"]["sigma"].as_f64().unwrap();
    assert!(
        sigma > 0.0 && sigma * sigma <= tip[0] + tip[4] + tip[8] + 1e-18,
        "{sigma}"
    );

    // calibrate stiffness writes the covariance of what it identified; shape uses it.
    let rec = d.join("loaded.jsonl");
    let o = rodshape(&[
        "calibrate",
        "simulate",
        "--rod",
        s(&rod),
        "--samples",
        "30",
        "--noise",
        "0.002",
        "--seed",
        "2",
        "--out",
        s(&rec),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let out = d.join("calibrated.toml");
    let o = rodshape(&[
        "calibrate",
        "stiffness",
        "--recording",
        s(&rec),
        "--model",
        "uniform",
        "--from",
        "tip",
        "--rod",
        s(&rod),
        "--out",
        s(&out),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let calibrated = rodshape::Rod::from_toml_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    let cov = calibrated
        .stiffness
        .covariance
        .clone()
        .expect("stiffness.covariance written");
    assert_eq!(cov.len(), 3);
    let k = calibrated.stiffness_parameters();
    for i in 0..3 {
        let rel = cov[i][i].sqrt() / k[i];
        assert!(rel > 0.0 && rel < 0.2, "parameter {i}: relative standard error {rel}");
    }
    assert!(
        std::fs::read_to_string(&out)
            .unwrap()
            .contains("# stiffness.covariance")
    );
    let o = rodshape(&["shape", "--rod", s(&out), "--wrench", "0,1,0,0,0,0.5", "--uncertainty"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["uncertainty"]["sources"], serde_json::json!(["stiffness"]));
    // Linear by default: the shape's pass and one sensitivity pass for the three stiffnesses.
    assert_eq!(v["uncertainty"]["method"], "linear");
    assert_eq!(v["uncertainty"]["passes"], 2);
    std::fs::remove_dir_all(&d).unwrap();
}

/// A run with --uncertainty records the covariances (JSON lines and MCAP, where the scene
/// carries a 2-sigma ellipsoid per point) and replays bit for bit.
#[test]
fn recordings_with_uncertainty_carry_it_and_replay_bit_for_bit() {
    let d = dir("record");
    for name in ["run.jsonl", "run.mcap"] {
        let path = d.join(name);
        let o = rodshape(&[
            "run",
            "--duration",
            "0.5",
            "--stats-every",
            "0",
            "--format",
            "none",
            "--scheme",
            "rk4",
            "--segments",
            "16",
            "--wrench-sigma",
            "0.01,0.01,0.01,0.002,0.002,0.002",
            "--record",
            s(&path),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let o = rodshape(&["replay", s(&path), "--quiet"]);
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        if name.ends_with(".jsonl") {
            let text = std::fs::read_to_string(&path).unwrap();
            let shape = text
                .lines()
                .find(|l| l.contains("\"type\":\"shape\""))
                .expect("a shape line");
            let v: serde_json::Value = serde_json::from_str(shape).unwrap();
            assert_eq!(v["position_covariances"].as_array().unwrap().len(), 17, "{shape}");
            assert!(v["tip"]["sigma"].as_f64().unwrap() > 0.0);
        } else {
            use foxglove::Decode;
            let bytes = std::fs::read(&path).unwrap();
            let mut scenes = 0;
            for m in mcap::MessageStream::new(&bytes).unwrap() {
                let m = m.unwrap();
                if m.channel.topic == "/shape/scene" {
                    let v = foxglove::messages::SceneUpdate::decode(&m.data[..]).unwrap();
                    let spheres = &v.entities[0].spheres;
                    // One ellipsoid per point past the base (the simulated truth adds one).
                    assert!(spheres.len() >= 16, "{v:?}");
                    let size = spheres.last().unwrap().size.unwrap();
                    assert!(size.x >= 0.0 && size.z > 0.0, "{v:?}");
                    scenes += 1;
                } else if m.channel.topic == "/shape" {
                    let v: rodshape::recording::cdr::ShapeMsg = rodshape::recording::cdr::decode(&m.data).unwrap();
                    assert_eq!(v.position_covariances.len(), 17 * 9);
                    assert_eq!((v.tip_sigma.len(), v.tip_rotation_covariance.len()), (1, 9));
                    assert!(v.tip_sigma[0] > 0.0);
                }
            }
            assert!(scenes > 10);
        }
    }
    std::fs::remove_dir_all(&d).unwrap();
}

/// `shape --uncertainty` is linear by default (one sensitivity pass besides the shape's)
/// and agrees with `--uncertainty-method sigma-point` at small noise; an unknown method
/// is refused with the names of the known ones.
#[test]
fn shape_uncertainty_is_linear_by_default_and_agrees_with_sigma_points_at_small_noise() {
    let rod = root().join("calib/example-rod.toml");
    let run = |method: Option<&str>| {
        let mut args = vec![
            "shape",
            "--rod",
            s(&rod),
            "--wrench",
            "0,1,0,0,0,0.5",
            "--wrench-sigma",
            "0.001,0.001,0.001,0.0001,0.0001,0.0001",
        ];
        if let Some(m) = method {
            args.extend(["--uncertainty-method", m]);
        }
        let o = rodshape(&args);
        assert!(o.status.success(), "{}", stderr(&o));
        serde_json::from_slice::<serde_json::Value>(&o.stdout).unwrap()
    };
    let linear = run(None);
    assert_eq!(linear["uncertainty"]["method"], "linear");
    assert_eq!(linear["uncertainty"]["passes"], 2);
    let sigma = run(Some("sigma-point"));
    assert_eq!(sigma["uncertainty"]["method"], "sigma-point");
    let (a, b) = (
        linear["tip"]["sigma"].as_f64().unwrap(),
        sigma["tip"]["sigma"].as_f64().unwrap(),
    );
    assert!(a > 0.0 && (a - b).abs() < 1e-3 * b, "linear {a:e} vs sigma-point {b:e}");
    let o = rodshape(&[
        "shape",
        "--rod",
        s(&rod),
        "--wrench",
        "0,1,0,0,0,0.5",
        "--wrench-sigma",
        "0.001,0.001,0.001,0.0001,0.0001,0.0001",
        "--uncertainty-method",
        "monte-carlo",
    ]);
    assert!(
        !o.status.success() && stderr(&o).contains("linear, sigma-point"),
        "{}",
        stderr(&o)
    );
}
