//! A recording of `rodshape run --record` feeds `rodshape calibrate tare`, which
//! folds the bias it finds back into the sensor calibration file: a sensor with a
//! known bias, mounted with no tare, comes out with that bias as its tare.

use std::process::Command;

const BIAS_FORCE: [f64; 3] = [0.12, -0.05, 0.31];
const BIAS_MOMENT: [f64; 3] = [0.002, 0.001, -0.004];

#[test]
fn daemon_recording_gives_the_sensor_tare() {
    let root = env!("CARGO_MANIFEST_DIR");
    let dir = std::env::temp_dir().join(format!("rodshape-tare-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // The example mounting, with its tare removed.
    let example = std::fs::read_to_string(format!("{root}/calib/example-calib.toml")).unwrap();
    let untared = example.split("[tare]").next().unwrap().to_owned();
    let calib = dir.join("calib.toml");
    std::fs::write(&calib, untared).unwrap();
    let scene = dir.join("scene.toml");
    std::fs::write(
        &scene,
        format!(
            "rod = \"{root}/calib/example-rod.toml\"\n[sensor]\nprotocol = \"bota\"\ncalibration = \"{}\"\n\
             [load]\nkind = \"constant\"\n[effects.bias]\nforce = {BIAS_FORCE:?}\nmoment = {BIAS_MOMENT:?}\n",
            calib.display()
        ),
    )
    .unwrap();
    let record = dir.join("unloaded.jsonl");
    let rodshape = env!("CARGO_BIN_EXE_rodshape");
    let out = Command::new(rodshape)
        .args([
            "run",
            "--output",
            "none",
            "--stats-every",
            "0",
            "--duration",
            "0.5",
            "--sensor",
        ])
        .arg(format!("sim:{}", scene.display()))
        .arg("--record")
        .arg(&record)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let out = Command::new(rodshape)
        .args(["calibrate", "tare", "--recording"])
        .arg(&record)
        .arg("--calib")
        .arg(&calib)
        .arg("--out")
        .arg(dir.join("tare.toml"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let c = rodshape::sensor::mounting::Calibration::from_toml_str(&std::fs::read_to_string(&calib).unwrap()).unwrap();
    for (got, want) in c
        .tare
        .force
        .iter()
        .chain(&c.tare.moment)
        .zip(BIAS_FORCE.iter().chain(&BIAS_MOMENT))
    {
        // The stream is f32: the bias comes back to f32 rounding.
        assert!((got - want).abs() < 1e-6, "tare {:?} {:?}", c.tare.force, c.tare.moment);
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
