//! `rodshape calibrate` end to end: a recording written here from the library's forward
//! map (true stiffness known, seeded 0.5% wrench noise), the binary run on it, the rod
//! file it writes read back and compared with the truth.

use crate::common;
use common::ScratchFile;

use std::path::Path;
use std::process::{Command, Output};

use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use rodshape::{BaseWrench, Estimator, Profile, Rod, Scheme};
use serde_json::json;

fn rodshape(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args(args)
        .output()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn scratch(name: &str) -> ScratchFile {
    ScratchFile::new("calibrate-cli", name)
}

fn tapered_rod() -> Rod {
    Rod::uniform(0.8, [1.0; 3])
        .unwrap()
        .with_stiffness(
            Profile::Uniform(0.7),
            Profile::Stations(vec![2.0, 0.5]),
            Profile::Stations(vec![3.0, 1.0]),
        )
        .unwrap()
}

/// A recording of `count` samples with shapes (rk4, 32 segments), tips and markers.
fn write_recording(path: &Path, rod: &Rod, count: usize, noise: f64, bias: [f64; 6], seed: u64) {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut gaussian = move || {
        let (u1, u2): (f64, f64) = (1.0 - rng.random::<f64>(), rng.random::<f64>());
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    };
    let mut wrng = Xoshiro256PlusPlus::seed_from_u64(seed + 1000);
    let l = rod.length;
    let full = [1.5 / (l * l), 0.5 / l];
    let marker_s: Vec<f64> = [0.25, 0.5, 0.75, 1.0].iter().map(|u| u * l).collect();
    let mut est = Estimator::new(rod, Scheme::Rk4, 32).unwrap();
    let mut shape = est.new_shape();
    let mut text = json!({"rodshape_recording": 1, "length": l, "marker_s": marker_s}).to_string() + "\n";
    for _ in 0..count {
        let w: [f64; 6] = std::array::from_fn(|i| full[i / 3] * (2.0 * wrng.random::<f64>() - 1.0));
        est.estimate(&BaseWrench::from_array(w), &mut shape).unwrap();
        let recorded: Vec<f64> = (0..6)
            .map(|i| w[i] + bias[i] + noise * full[i / 3] * gaussian())
            .collect();
        let rows = |m: glam::DMat3| m.transpose().to_cols_array().to_vec();
        let markers: Vec<[f64; 3]> = [8, 16, 24, 32].iter().map(|i| shape.positions[*i].to_array()).collect();
        let line = json!({
            "wrench": recorded,
            "positions": shape.positions.iter().map(|p| p.to_array()).collect::<Vec<_>>(),
            "rotations": shape.rotations.iter().map(|r| rows(*r)).collect::<Vec<_>>(),
            "tip": {"position": shape.tip().to_array(), "rotation": rows(shape.tip_rotation())},
            "markers": markers,
        });
        text += &(line.to_string() + "\n");
    }
    std::fs::write(path, text).unwrap();
}

fn read_rod(path: &Path) -> Rod {
    Rod::from_toml_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

/// |calibrated - true| at both ends of the rod, relative.
fn worst_relative_error(a: &Rod, b: &Rod, components: &[usize]) -> f64 {
    let mut worst: f64 = 0.0;
    for s in [0.0, a.length] {
        let (ka, kb) = (a.stiffness_at(s), b.stiffness_at(s));
        for &c in components {
            worst = worst.max((ka[c] - kb[c]).abs() / kb[c]);
        }
    }
    worst
}

#[test]
fn stiffness_round_trip_from_shapes_tips_and_markers() {
    let truth = tapered_rod();
    let rec = scratch("rec.jsonl");
    write_recording(&rec, &truth, 30, 0.005, [0.0; 6], 1);
    for (from, components, tolerance) in [("shape", vec![0, 1, 2], 0.02), ("tip", vec![0, 1, 2], 0.05)] {
        let out = scratch(&format!("rod-{from}.toml"));
        let o = rodshape(&[
            "calibrate",
            "stiffness",
            "--recording",
            rec.to_str().unwrap(),
            "--model",
            "taper",
            "--from",
            from,
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{from}: {}", stderr(&o));
        let report = stderr(&o);
        eprintln!("{report}");
        assert!(report.contains("±") && report.contains("condition number") && report.contains("residuals"));
        let calibrated = read_rod(&out);
        let err = worst_relative_error(&calibrated, &truth, &components);
        assert!(err < tolerance, "{from}: relative error {err}\n{report}");
        assert_eq!(calibrated.length, truth.length);
        let d = calibrated.discretisation.unwrap();
        assert_eq!(d.scheme, Some(Scheme::Rk4));
        // The written rod file is usable by `rodshape shape` and checks against the recording.
        let o = rodshape(&["shape", "--rod", out.to_str().unwrap(), "--wrench", "0,1,0,0,0,0.5"]);
        assert!(o.status.success(), "{}", stderr(&o));
        let o = rodshape(&[
            "calibrate",
            "check",
            "--rod",
            out.to_str().unwrap(),
            "--recording",
            rec.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", stderr(&o));
        let table = String::from_utf8_lossy(&o.stdout);
        assert!(
            table.contains("tip position") && table.contains("marker position RMS"),
            "{table}"
        );
    }
    // Markers: bending only; twist kept from the --rod file and flagged in the rod file.
    let prior = scratch("prior.toml");
    std::fs::write(
        &prior,
        "length = 0.8\n[stiffness]\ntwist = 0.7\nbend_y = 1.0\nbend_z = 1.0\n",
    )
    .unwrap();
    let out = scratch("rod-markers.toml");
    let o = rodshape(&[
        "calibrate",
        "stiffness",
        "--recording",
        rec.to_str().unwrap(),
        "--model",
        "taper",
        "--from",
        "markers",
        "--rod",
        prior.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(stderr(&o).contains("twist is NOT identified"), "{}", stderr(&o));
    let text = std::fs::read_to_string(&out).unwrap();
    assert!(text.contains("# twist is NOT identified"), "{text}");
    let calibrated = read_rod(&out);
    assert_eq!(calibrated.stiffness.twist, Profile::Uniform(0.7));
    let err = worst_relative_error(&calibrated, &truth, &[1, 2]);
    assert!(err < 0.1, "markers: relative error {err}\n{}", stderr(&o));
}

#[test]
fn per_joint_round_trip_on_a_chain_is_exact() {
    let truth = tapered_rod();
    let n = 8;
    let mut est = Estimator::new(&truth, Scheme::Chain, n).unwrap();
    let mut shape = est.new_shape();
    let mut text = json!({"rodshape_recording": 1, "length": truth.length}).to_string() + "\n";
    for w in [
        [0.2, 1.0, -0.5, 0.1, 0.2, -0.1],
        [-0.3, -0.4, 0.8, -0.2, 0.1, 0.3],
        [0.1, 0.6, 0.6, 0.3, -0.3, 0.0],
    ] {
        est.estimate(&BaseWrench::from_array(w), &mut shape).unwrap();
        let rows = |m: &glam::DMat3| m.transpose().to_cols_array().to_vec();
        text += &(json!({
            "wrench": w,
            "positions": shape.positions.iter().map(|p| p.to_array()).collect::<Vec<_>>(),
            "rotations": shape.rotations.iter().map(rows).collect::<Vec<_>>(),
        })
        .to_string()
            + "\n");
    }
    let rec = scratch("chain.jsonl");
    std::fs::write(&rec, text).unwrap();
    let out = scratch("rod-joints.toml");
    let o = rodshape(&[
        "calibrate",
        "stiffness",
        "--recording",
        rec.to_str().unwrap(),
        "--model",
        "per-joint",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let calibrated = read_rod(&out);
    let d = calibrated.discretisation.unwrap();
    assert_eq!((d.scheme, d.segments), (Some(Scheme::Chain), Some(n)));
    let l = truth.length / n as f64;
    for i in 0..n {
        let (a, b) = (calibrated.stiffness_at(i as f64 * l), truth.stiffness_at(i as f64 * l));
        assert!((a - b).abs().max_element() < 1e-10, "joint {i}: {a} vs {b}");
    }
}

#[test]
fn tare_gives_the_bias_and_stiffness_uses_it() {
    let truth = tapered_rod();
    let bias = [0.12, -0.05, 0.3, 0.01, 0.002, -0.004];
    // A no-load segment: 100 samples of the unloaded rod with noise, then loaded ones.
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(9);
    let mut text = json!({"rodshape_recording": 1, "length": truth.length}).to_string() + "\n";
    for _ in 0..100 {
        let w: Vec<f64> = bias.iter().map(|b| b + 0.01 * (rng.random::<f64>() - 0.5)).collect();
        text += &(json!({"wrench": w}).to_string() + "\n");
    }
    let noload = scratch("noload.jsonl");
    std::fs::write(&noload, text).unwrap();
    let tare = scratch("tare.toml");
    let o = rodshape(&[
        "calibrate",
        "tare",
        "--recording",
        noload.to_str().unwrap(),
        "--out",
        tare.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let file: toml::Table = toml::from_str(&std::fs::read_to_string(&tare).unwrap()).unwrap();
    let got: Vec<f64> = file["tare"]["bias"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_float().unwrap())
        .collect();
    let std: Vec<f64> = file["tare"]["std"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_float().unwrap())
        .collect();
    for k in 0..6 {
        // Uniform noise of width 0.01: std 0.0029, std of the mean 0.0003.
        assert!((got[k] - bias[k]).abs() < 0.0015, "{k}: {} vs {}", got[k], bias[k]);
        assert!((std[k] - 0.01 / 12f64.sqrt()).abs() < 0.001, "{k}: std {}", std[k]);
    }
    assert_eq!(file["tare"]["samples"].as_integer(), Some(100));
    // A biased loaded recording, tared.
    let rec = scratch("biased.jsonl");
    write_recording(&rec, &truth, 30, 0.0, bias, 2);
    let out = scratch("rod-tared.toml");
    let o = rodshape(&[
        "calibrate",
        "stiffness",
        "--recording",
        rec.to_str().unwrap(),
        "--model",
        "taper",
        "--tare",
        tare.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let err = worst_relative_error(&read_rod(&out), &truth, &[0, 1, 2]);
    assert!(err < 0.02, "tared: relative error {err}\n{}", stderr(&o));
}

#[test]
fn unidentifiable_and_bad_input_are_clear_errors() {
    let truth = tapered_rod();
    // All samples in one plane: twist and bend_y not identifiable, no rod file to fall back on.
    let mut est = Estimator::new(&truth, Scheme::Chain, 8).unwrap();
    let mut shape = est.new_shape();
    let mut text = json!({"rodshape_recording": 1, "length": truth.length}).to_string() + "\n";
    for w in [[0.0, 1.0, 0.0, 0.0, 0.0, 0.2], [0.3, -0.5, 0.0, 0.0, 0.0, 0.4]] {
        est.estimate(&BaseWrench::from_array(w), &mut shape).unwrap();
        let rows = |m: &glam::DMat3| m.transpose().to_cols_array().to_vec();
        text += &(json!({
            "wrench": w,
            "positions": shape.positions.iter().map(|p| p.to_array()).collect::<Vec<_>>(),
            "rotations": shape.rotations.iter().map(rows).collect::<Vec<_>>(),
        })
        .to_string()
            + "\n");
    }
    let rec = scratch("plane.jsonl");
    std::fs::write(&rec, &text).unwrap();
    let o = rodshape(&[
        "calibrate",
        "stiffness",
        "--recording",
        rec.to_str().unwrap(),
        "--model",
        "uniform",
        "--scheme",
        "chain",
    ]);
    assert!(!o.status.success());
    let e = stderr(&o);
    assert!(
        e.contains("not identifiable from these samples") && e.contains("twist"),
        "{e}"
    );
    assert!(!e.contains("NaN") && !e.contains("inf"), "{e}");

    let bad = scratch("bad.jsonl");
    std::fs::write(
        &bad,
        "{\"rodshape_recording\": 1, \"length\": 1}\n{\"wrench\": [1, 2]}\n",
    )
    .unwrap();
    let o = rodshape(&["calibrate", "tare", "--recording", bad.to_str().unwrap()]);
    assert!(!o.status.success());
    assert!(stderr(&o).contains("line 2"), "{}", stderr(&o));
    let o = rodshape(&[
        "calibrate",
        "stiffness",
        "--recording",
        scratch("missing.jsonl").to_str().unwrap(),
        "--model",
        "uniform",
    ]);
    assert!(!o.status.success() && stderr(&o).contains("cannot read recording"));
}
