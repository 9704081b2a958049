//! A scene whose base tilts (`[base_tilt]`): the simulator's truth includes the turned
//! weight, and the estimator given that sample's gravity (`estimate_with_gravity`)
//! reproduces the true shape; with the rod file's fixed gravity it does not.

use glam::DVec3;
use rodshape::Estimator;
use rodshape::scene::source::{Pace, SimulatedSensor};
use rodshape::scene::{BaseTilt, Scene};
use rodshape::sensor::mounting::Mounting;

fn scene() -> Scene {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("calib/scenes/bota-tilt.toml");
    Scene::from_file(&path).unwrap()
}

#[test]
fn tilting_base_turns_the_weight_and_the_estimate_follows_with_gravity_per_sample() {
    let scene = scene();
    let tilt = scene.base_tilt.unwrap();
    let rod = scene.rod.clone();
    let (scheme, segments) = (scene.scheme, scene.segments);
    let mut src = SimulatedSensor::new(scene.clone(), Mounting::IDENTITY, Pace::AsFastAsPossible).unwrap();
    let mut est = Estimator::new(&rod, scheme, segments).unwrap();
    let mut with_g = est.new_shape();
    let mut fixed_g = est.new_shape();
    let (mut worst_with, mut worst_fixed): (f64, f64) = (0.0, 0.0);
    let mut angles = Vec::new();
    // 4000 samples at 800 Hz: 5 s, one period of the tilt.
    for _ in 0..4000 {
        let sample = src.next_sample();
        let fw = src.firmware();
        let g = fw.last_gravity();
        // The weight turns: |g| kept, direction R(t)^T g0.
        assert!((g.length() - 9.81).abs() < 1e-12);
        angles.push(g.x.atan2(-g.z));
        est.estimate_with_gravity(&sample.wrench, g, &mut with_g).unwrap();
        est.estimate(&sample.wrench, &mut fixed_g).unwrap();
        let truth = fw.last_shape();
        let d = |s: &rodshape::RodShape| (s.tip() - truth.tip()).length() / rod.length;
        worst_with = worst_with.max(d(&with_g));
        worst_fixed = worst_fixed.max(d(&fixed_g));
    }
    let (lo, hi) = angles
        .iter()
        .fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(*x), b.max(*x)));
    eprintln!(
        "tilt {:.1}..{:.1} deg; tip error / L with gravity per sample {worst_with:.1e}, with the fixed gravity {worst_fixed:.1e}",
        lo.to_degrees(),
        hi.to_degrees()
    );
    // The gravity swept the program's +-40 degrees about y.
    assert!((hi.to_degrees() - tilt.amplitude_deg).abs() < 0.1 && (lo.to_degrees() + tilt.amplitude_deg).abs() < 0.1);
    // The wire carries f32: the estimate from it agrees with the truth to f32 precision.
    assert!(worst_with < 1e-5, "{worst_with:e}");
    assert!(worst_fixed > 1e-2, "{worst_fixed:e}");
}

#[test]
fn a_tilt_without_weight_is_an_error() {
    let mut s = scene();
    s.rod.gravity = None;
    let tilt = BaseTilt {
        axis: [0.0, 1.0, 0.0],
        amplitude_deg: 10.0,
        frequency_hz: 1.0,
        phase: 0.0,
    };
    let e = s.clone().with_base_tilt(tilt).unwrap_err().to_string();
    assert!(e.contains("base_tilt") && e.contains("[effects.gravity]"), "{e}");
    let e = scene()
        .with_base_tilt(BaseTilt { axis: [0.0; 3], ..tilt })
        .unwrap_err()
        .to_string();
    assert!(e.contains("base_tilt.axis"), "{e}");
    // Held still: gravity is the scene's.
    let still = scene();
    assert_eq!(
        Scene {
            base_tilt: None,
            ..still.clone()
        }
        .gravity_at(1.3),
        DVec3::new(0.0, 0.0, -9.81)
    );
}
