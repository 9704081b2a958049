//! `calibrate tare --rod` on a heavy rod: the unloaded rod's base wrench is its own
//! weight's, which the tare must not remove. A no-load recording simulated here (the
//! true wrench is the weight's, plus a known sensor bias) gives back the bias alone,
//! at the tare orientation given by `--gravity`.

use crate::common;
use common::ScratchFile;

use std::path::Path;
use std::process::{Command, Output};

use glam::DVec3;
use rodshape::Rod;
use rodshape::scene::TipLoadSolver;

const BIAS: [f64; 6] = [0.12, -0.05, 0.31, 0.002, 0.001, -0.004];

fn rodshape(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args(args)
        .output()
        .unwrap()
}

fn scratch(name: &str) -> ScratchFile {
    ScratchFile::new("tare-gravity", name)
}

fn heavy(acceleration: DVec3) -> Rod {
    Rod::uniform(0.6, [0.2, 0.3, 0.3])
        .unwrap()
        .with_gravity(0.4, acceleration)
        .unwrap()
}

fn simulate_unloaded(rod_file: &Path, out: &Path) {
    let bias = BIAS.map(|v| v.to_string()).join(",");
    let o = rodshape(&[
        "calibrate",
        "simulate",
        "--rod",
        rod_file.to_str().unwrap(),
        "--unloaded",
        "--samples",
        "20",
        "--bias",
        &bias,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

fn tare(args: &[&str]) -> [f64; 6] {
    let o = rodshape(&[&["calibrate", "tare"], args].concat());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let text = String::from_utf8(o.stdout).unwrap();
    let v: toml::Value = toml::from_str(&text).unwrap();
    let b = v["tare"]["bias"].as_array().unwrap();
    std::array::from_fn(|i| b[i].as_float().unwrap())
}

#[test]
fn the_tare_of_a_heavy_rod_keeps_its_weight() {
    let g = DVec3::new(0.0, 0.0, -9.81);
    let rod = heavy(g);
    let rod_file = scratch("heavy.toml");
    std::fs::write(&rod_file, rod.to_toml_string()).unwrap();
    let rec = scratch("unloaded.jsonl");
    simulate_unloaded(&rod_file, &rec);
    let rec = rec.to_str().unwrap();

    // The weight wrench, independently: f = rho L g, m ~ (L^2/2) e_x x rho g (the sag is small).
    let mut solver = TipLoadSolver::new(&rod, rodshape::Scheme::Rk4, 64).unwrap();
    let w = solver.solve(DVec3::ZERO, DVec3::ZERO).unwrap();
    assert!((w.force - g * 0.4 * 0.6).length() < 1e-14);
    let straight = DVec3::X.cross(g) * (0.4 * 0.6 * 0.6 / 2.0);
    assert!((w.moment - straight).length() < 0.05 * straight.length(), "{w:?}");

    // Without the rod: the bias includes the weight (what the old tare did).
    let naive = tare(&["--recording", rec]);
    assert!((naive[2] - (BIAS[2] + w.force.z)).abs() < 1e-9, "{naive:?}");
    // With it: the sensor bias alone.
    let got = tare(&["--recording", rec, "--rod", rod_file.to_str().unwrap()]);
    for k in 0..6 {
        assert!((got[k] - BIAS[k]).abs() < 1e-9, "component {k}: {got:?} vs {BIAS:?}");
    }

    // Tared with the base turned: the recording made under another gravity direction,
    // the tare told that orientation with --gravity.
    let turned = DVec3::new(-6.0, 2.0, -7.5);
    let turned_file = scratch("heavy-turned.toml");
    std::fs::write(&turned_file, heavy(turned).to_toml_string()).unwrap();
    let rec2 = scratch("unloaded-turned.jsonl");
    simulate_unloaded(&turned_file, &rec2);
    let gravity = format!("{},{},{}", turned.x, turned.y, turned.z);
    let got = tare(&[
        "--recording",
        rec2.to_str().unwrap(),
        "--rod",
        rod_file.to_str().unwrap(),
        "--gravity",
        &gravity,
    ]);
    for k in 0..6 {
        assert!((got[k] - BIAS[k]).abs() < 1e-9, "turned, component {k}: {got:?}");
    }
    // A gravity for a massless rod is an error.
    let light = scratch("light.toml");
    std::fs::write(&light, Rod::uniform(0.6, [0.2, 0.3, 0.3]).unwrap().to_toml_string()).unwrap();
    let o = rodshape(&[
        "calibrate",
        "tare",
        "--recording",
        rec,
        "--rod",
        light.to_str().unwrap(),
        "--gravity",
        "0,0,-9.81",
    ]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("no mass"));
}
