//! `rodshape calibrate stiffness --stretch`: the axial stiffness EA identified from tip
//! positions under axial load, with its standard error; reported not identifiable when
//! the recording has no force that stretches the rod. Recordings written here from the
//! library's forward map (true values known), with seeded position noise.

use crate::common;
use common::ScratchFile;

use std::path::Path;
use std::process::{Command, Output};

use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use rodshape::identify::{self, IdentifySettings, Observations, ProfileModel, StiffnessEstimate, TipSample};
use rodshape::{BaseWrench, Estimator, Profile, Rod, Scheme};
use serde_json::json;

fn rodshape(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rodshape"))
        .args(args)
        .output()
        .unwrap()
}

fn scratch(name: &str) -> ScratchFile {
    ScratchFile::new("calibrate-stretch", name)
}

const EA: f64 = 30.0;
const SIGMA: f64 = 1e-4;

fn soft_rod() -> Rod {
    Rod::uniform(0.5, [0.02, 0.03, 0.04])
        .unwrap()
        .with_extension(Some(Profile::Uniform(EA)), None, None)
        .unwrap()
}

/// Tip samples: random wrenches (axial force up to `axial` N, side forces and moments
/// bending the rod by a few tenths of its length), the tip measured with noise SIGMA.
fn samples(rod: &Rod, count: usize, axial: f64, side: f64, seed: u64) -> Vec<TipSample> {
    let mut rng = Xoshiro256PlusPlus::seed_from_u64(seed);
    let mut uniform = move || 2.0 * rng.random::<f64>() - 1.0;
    let mut est = Estimator::new(rod, Scheme::Rk4, 64).unwrap();
    let mut shape = est.new_shape();
    (0..count)
        .map(|_| {
            let w = BaseWrench::from_array([
                axial * uniform(),
                side * uniform(),
                side * uniform(),
                0.002 * uniform(),
                0.006 * uniform(),
                0.006 * uniform(),
            ]);
            est.estimate(&w, &mut shape).unwrap();
            let noise = glam::DVec3::new(uniform(), uniform(), uniform()) * (SIGMA * 3f64.sqrt());
            TipSample {
                wrench: w,
                position: shape.tip() + noise,
                rotation: None,
                weight: 1.0,
            }
        })
        .collect()
}

fn write_recording(path: &Path, rod: &Rod, samples: &[TipSample]) {
    let mut text = json!({"rodshape_recording": 1, "length": rod.length}).to_string() + "\n";
    for s in samples {
        text +=
            &(json!({"wrench": s.wrench.to_array(), "tip": {"position": s.position.to_array()}}).to_string() + "\n");
    }
    std::fs::write(path, text).unwrap();
}

#[test]
fn stretch_is_identified_from_tips_under_axial_load_with_its_standard_error() {
    let rod = soft_rod();
    let data = samples(&rod, 30, 3.0, 0.02, 7);
    // Library: start from an inextensible prior with the true bending stiffness.
    let prior = Rod::uniform(rod.length, [0.02, 0.03, 0.04]).unwrap();
    let settings = IdentifySettings {
        position_sigma: SIGMA,
        fit_stretch: true,
        ..IdentifySettings::default()
    };
    let fit = identify::profile_by_forward_fit(
        &prior,
        Observations::Tips(&data),
        ProfileModel::Uniform,
        &settings,
        &mut |_| {},
    )
    .unwrap();
    let Some(StiffnessEstimate::Identified {
        value,
        std_error: Some(se),
    }) = fit.stretch
    else {
        panic!("stretch not identified: {:?}", fit.stretch);
    };
    eprintln!("stretch: {value:.4} ± {se:.2e} N (true {EA})");
    assert!((value - EA).abs() < 4.0 * se, "{value} ± {se} vs {EA}");
    assert!(se / EA < 0.01, "standard error {se} too large");
    let (calibrated, _) = fit.apply_to(&prior, true).unwrap();
    assert_eq!(calibrated.stiffness.stretch, Some(Profile::Uniform(value)));

    // CLI: the same through a recording; the rod file written has the stretch.
    let rec = scratch("axial.jsonl");
    write_recording(&rec, &rod, &data);
    let prior_file = scratch("prior.toml");
    std::fs::write(&prior_file, prior.to_toml_string()).unwrap();
    let out_file = scratch("calibrated.toml");
    let out = rodshape(&[
        "calibrate",
        "stiffness",
        "--recording",
        rec.to_str().unwrap(),
        "--model",
        "uniform",
        "--rod",
        prior_file.to_str().unwrap(),
        "--position-sigma",
        "1e-4",
        "--stretch",
        "--out",
        out_file.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("stretch (N), value ± standard error"), "{err}");
    let written = Rod::from_toml_str(&std::fs::read_to_string(&out_file).unwrap()).unwrap();
    let Some(Profile::Uniform(ea)) = written.stiffness.stretch else {
        panic!("no stretch in the written rod file");
    };
    assert!((ea - value).abs() < 1e-6 * value, "{ea} vs {value}");
}

#[test]
fn stretch_without_axial_force_is_reported_not_identifiable() {
    // Pure moments: the internal force is zero, the stretch moves nothing.
    let rod = soft_rod();
    let data = samples(&rod, 20, 0.0, 0.0, 3);
    let rec = scratch("moments.jsonl");
    write_recording(&rec, &rod, &data);
    let prior_file = scratch("prior-moments.toml");
    std::fs::write(
        &prior_file,
        Rod::uniform(rod.length, [0.02, 0.03, 0.04]).unwrap().to_toml_string(),
    )
    .unwrap();
    let out = rodshape(&[
        "calibrate",
        "stiffness",
        "--recording",
        rec.to_str().unwrap(),
        "--model",
        "uniform",
        "--rod",
        prior_file.to_str().unwrap(),
        "--stretch",
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(
        err.contains("stretch is NOT identified") && err.contains("along its axis"),
        "{err}"
    );
    let written = Rod::from_toml_str(&String::from_utf8_lossy(&out.stdout)).unwrap();
    assert_eq!(written.stiffness.stretch, None, "the rod stays inextensible");
    // The linear chain formulas do not fit stretch: a clear error.
    let out = rodshape(&[
        "calibrate",
        "stiffness",
        "--recording",
        rec.to_str().unwrap(),
        "--model",
        "uniform",
        "--scheme",
        "chain",
        "--stretch",
    ]);
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("stretch is identified by the forward-map fit"));
}
