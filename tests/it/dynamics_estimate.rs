//! The moving shape from the base wrench ([`rodshape::dynamics::ModalObserver`]) against
//! the simulator's moving rod (a discrete Cosserat rod of 30 elements; tests/it/dynamics.rs
//! checks it against PyElastica) and PyElastica's own (its base wrench and tip streamed by
//! tests/it/interop/pyelastica_rod.py), sampled at 1 kHz: how much closer to the truth its
//! tip is than the quasi-static estimate's, at f1, at 1.5 f1 and after a release.

use glam::DVec3;
use rodshape::dynamics::ModalObserver;
use rodshape::estimator::Estimator;
use rodshape::rod::Rod;
use rodshape::scene::moving::MovingRod;
use rodshape::scene::{Effects, LoadProgram, Scene, SceneDynamics, SensorTable};
use rodshape::scheme::Scheme;
use rodshape::wrench::BaseWrench;

/// The issue's rod: L = 1 m, EI = 1 N·m², rho A = 0.1 kg/m (f1 = 1.7696 Hz), 5% damping
/// in mode 1 (1.1 /s), a solid section of radius 2 cm.
fn rod() -> Rod {
    Rod::from_toml_str(
        "length = 1.0\n[stiffness]\ntwist = 0.6666666666666666\nbend_y = 1.0\nbend_z = 1.0\n\
         [section]\nradius = 0.02\n[dynamics]\ndamping = 1.1\nlinear_density = 0.1\n",
    )
    .unwrap()
}

/// Its first bending frequency, Hz, from the rod file (`rodshape::modal`'s elements:
/// Euler-Bernoulli's `1.8751^2 sqrt(EI / rho A L^4) / 2 pi` within 1.1e-8, 1.77 Hz).
fn f1() -> f64 {
    rodshape::modal::first_bending_frequency(&rod()).expect("the rod has mass")
}
const RATE: f64 = 1000.0;

/// Tip errors (RMS, max, in L) of the quasi-static and the dynamic estimate over
/// `[from, to]` s of a scene playing `load`.
fn errors(load: LoadProgram, from: f64, to: f64) -> ([f64; 2], [f64; 2], f64) {
    let rod = rod();
    let scene = Scene::new(rod.clone(), SensorTable::default(), load, Effects::default())
        .unwrap()
        .with_dynamics(SceneDynamics {
            damping: None,
            elements: 30,
        })
        .unwrap();
    let mut truth = MovingRod::new(&scene, scene.dynamics.as_ref().unwrap()).unwrap();
    let steps = (to * RATE).round() as usize;
    judge(
        (1..=steps).map(|k| {
            let t = k as f64 / RATE;
            let wrench: BaseWrench = truth.at(&scene, t);
            (t, wrench, truth.shape().tip())
        }),
        from,
    )
}

/// Tip errors (RMS, max, in L) of the quasi-static and the dynamic estimate, each sample
/// `(t, base wrench, true tip)` at `RATE`, over those from `from` s on.
fn judge(samples: impl Iterator<Item = (f64, BaseWrench, DVec3)>, from: f64) -> ([f64; 2], [f64; 2], f64) {
    let rod = rod();
    let mut estimator = Estimator::new(&rod, Scheme::Rk4, 32).unwrap();
    let mut observer = ModalObserver::new(&rod, 32, 1.0 / RATE).unwrap();
    let mut shape = estimator.new_shape();
    let mut velocities = vec![DVec3::ZERO; 33];
    let (mut qs, mut dy) = ([0.0f64; 2], [0.0f64; 2]);
    let (mut count, mut amplitude) = (0usize, 0.0f64);
    for (t, wrench, true_tip) in samples {
        estimator.estimate(&wrench, &mut shape).unwrap();
        let quasi_static = shape.tip();
        observer.update(&wrench, DVec3::ZERO);
        observer.correct(&mut shape, &mut velocities);
        assert!(shape.is_finite());
        if t >= from {
            let (e_qs, e_dy) = ((quasi_static - true_tip).length(), (shape.tip() - true_tip).length());
            qs = [qs[0] + e_qs * e_qs, qs[1].max(e_qs)];
            dy = [dy[0] + e_dy * e_dy, dy[1].max(e_dy)];
            amplitude = amplitude.max(true_tip.z.abs());
            count += 1;
        }
    }
    assert!(count > 0);
    let rms = |a: [f64; 2]| [(a[0] / count as f64).sqrt(), a[1]];
    (rms(qs), rms(dy), amplitude)
}

fn sine(hz: f64, amplitude: f64) -> LoadProgram {
    LoadProgram::Sine {
        mean_force: [0.0; 3],
        mean_moment: [0.0; 3],
        amplitude_force: [0.0, 0.0, amplitude],
        amplitude_moment: [0.0; 3],
        frequency_hz: hz,
        phase: 0.0,
    }
}

/// The quasi-static and the moving estimate's tip RMS errors, and the ratio, logged.
fn ratio(name: &str, load: LoadProgram, from: f64, to: f64) -> f64 {
    logged(name, errors(load, from, to))
}

fn logged(name: &str, (qs, dy, amplitude): ([f64; 2], [f64; 2], f64)) -> f64 {
    let r = qs[0] / dy[0];
    eprintln!(
        "{name}: tip amplitude {amplitude:.3} L; quasi-static RMS {:.2e} max {:.2e}; moving RMS {:.2e} max {:.2e} (L): {r:.1} times closer",
        qs[0], qs[1], dy[0], dy[1]
    );
    r
}

fn release(force: f64) -> LoadProgram {
    LoadProgram::Release {
        force: [0.0, 0.0, force],
        moment: [0.0; 3],
        at_s: 1.0,
    }
}

/// Small motions (tip amplitude 0.03 L), where the linear modal filter holds: at f1, at
/// 1.5 f1 and after a release at least five times closer (measured 40.1, 26.4 and 7.9
/// times, 2026-12-25; 26.7, 22.4 and 6.6 with the correction linearised in the load and
/// the tip load's ramp rate 22, 24.9, 21.0 and 6.0 with Euler-Bernoulli modes).
#[test]
fn small_motions_are_five_times_closer_than_the_quasi_static_estimate() {
    assert!(ratio("sine at f1, 0.03 L", sine(f1(), 0.009), 4.0, 10.0) > 5.0);
    assert!(ratio("sine at 1.5 f1, 0.03 L", sine(1.5 * f1(), 0.09), 4.0, 10.0) > 5.0);
    assert!(ratio("release from 0.03 L", release(0.1), 1.0, 5.0) > 5.0);
}

/// The issue's motions (tip amplitude 0.3 L), with the correction about the bent shape:
/// at f1, at 1.5 f1 and after a release at least five times closer, the issue's target
/// (measured 10.2, 5.6 and 5.2, 2026-12-25; 10.5, 6.3 and 4.1 with the correction
/// linearised in the load and the tip load's ramp rate 22, the release 2.9 before the axial
/// force's filter; the sines 3.0 and 2.1 with the correction linear about the straight rod).
#[test]
fn the_issue_s_motions_are_five_times_closer_than_the_quasi_static_estimate() {
    assert!(ratio("sine at f1, 0.3 L", sine(f1(), 0.09), 4.0, 10.0) > 5.0);
    assert!(ratio("sine at 1.5 f1, 0.24 L", sine(1.5 * f1(), 0.9), 4.0, 10.0) > 5.0);
    assert!(ratio("release from 0.3 L", release(1.0), 1.0, 5.0) > 5.0);
}

/// The rest of the issue's table: sines at 0.05, 0.3, 0.5 and 2 f1, tip amplitudes 0.27 to
/// 0.30 L. The moving estimate is never further off than the quasi-static one (measured
/// 1.09, 3.9, 7.4 and 1.8 times closer, 2026-12-25). At 0.05 f1 both are the simulator's
/// 30 elements against rk4/32 (3e-4 L RMS). At 2 f1 the error left is between 9 and 14 Hz,
/// where the sine's third harmonic (10.6 Hz) meets mode 2 (11.1 Hz), and it falls with
/// the amplitude (14.8 and 7.7 times closer with 0.25 and 1 N, about 0.03 and 0.11 L).
#[test]
fn over_the_issue_s_other_sines_the_moving_estimate_is_never_further_off() {
    let cases = [(0.05, 0.9), (0.3, 0.8), (0.5, 0.7), (2.0, 2.5)];
    let runs: Vec<_> = cases
        .iter()
        .map(|&(times, force)| {
            std::thread::spawn(move || {
                // Over half a period at least, from 4 s on (the rod answers each half
                // period of a sine as the last, mirrored).
                let to = (4.0 + 0.5 / (times * f1())).max(10.0);
                ratio(&format!("sine at {times} f1"), sine(times * f1(), force), 4.0, to)
            })
        })
        .collect();
    for ((times, _), run) in cases.iter().zip(runs) {
        let r = run.join().unwrap();
        assert!(r > 1.0, "sine at {times} f1: {r:.2} times closer");
    }
}

/// PyElastica's base wrench and tip for `program` (`tests/it/interop/pyelastica_rod.py`,
/// 25 elements, at `RATE`), `duration` s after its start (a release's settling not
/// counted): `(t, base wrench, tip)` per sample after the first.
fn pyelastica_stream(python: &std::path::Path, program: &str, duration: f64) -> Vec<(f64, BaseWrench, DVec3)> {
    let dt = 4e-5;
    let every = ((1.0 / RATE) / dt).round() as usize;
    let rows: Vec<_> = crate::interop::pyelastica_rod(python, program, [25, every], [dt, duration], true)
        .into_iter()
        .skip(1)
        .map(|v| {
            assert_eq!(v.len(), 10, "{v:?}");
            let wrench = BaseWrench {
                force: DVec3::new(v[4], v[5], v[6]),
                moment: DVec3::new(v[7], v[8], v[9]),
            };
            (v[0], wrench, DVec3::new(v[1], v[2], v[3]))
        })
        .collect();
    assert_eq!(rows.len(), (duration * RATE).round() as usize);
    rows
}

/// The same estimates on PyElastica's own stream (an independent dynamic Cosserat rod,
/// its base wrench from its internal loads at the clamp): the issue's motions, 0.3 L, at
/// least five times closer at f1, at 1.5 f1 and after a release (measured 10.0, 5.65 and
/// 6.7, 2026-12-25; 10.1, 6.3 and 5.0 with the correction linearised in the load and the
/// tip load's ramp rate 22, the release 3.2 before the axial force's filter).
#[test]
fn on_pyelastica_s_stream_the_issue_s_motions_are_closer_too() {
    let Some(python) = crate::interop::pyelastica("dynamics_estimate::pyelastica") else {
        return;
    };
    let omega_1 = 2.0 * std::f64::consts::PI * f1();
    let cases = [
        (
            "PyElastica: sine at f1, 0.3 L",
            format!("sine:0.09:{}", f1()),
            8.0,
            4.0,
            5.0,
        ),
        (
            "PyElastica: sine at 1.5 f1, 0.24 L",
            format!("sine:0.9:{}", 1.5 * f1()),
            8.0,
            4.0,
            5.0,
        ),
        // Settled 1.5 s at the damping rate 2 w1 under the load (tests/it/dynamics.rs).
        (
            "PyElastica: release from 0.3 L",
            format!("release:1.0:1.5:{}", 2.0 * omega_1),
            4.0,
            0.0,
            5.0,
        ),
    ];
    let runs: Vec<_> = cases
        .iter()
        .map(|(_, program, duration, _, _)| {
            let (python, program, duration) = (python.clone(), program.clone(), *duration);
            std::thread::spawn(move || pyelastica_stream(&python, &program, duration))
        })
        .collect();
    for ((name, _, _, from, floor), run) in cases.iter().zip(runs) {
        let stream = run.join().unwrap();
        let r = logged(name, judge(stream.into_iter(), *from));
        assert!(r > *floor, "{name}: {r:.2} times closer, not more than {floor}");
    }
}

/// The moving estimate's correction ([`rodshape::dynamics::LoadCorrection`]: an added load
/// per length, about the bent shape) against the estimator's own weight, an independent
/// formulation (the weight's internal force in closed form inside the scheme): a rod's shape
/// under a 3-D base wrench and a weight, against the weightless shape under the same wrench
/// corrected by that weight. What is left is the correction's own discretisation (Heun's
/// rule on the change): it falls as the segment's length squared and grows only as the
/// weight (a correction linearised in the load would leave a gap that grows as the weight
/// squared, and does not fall with the segments).
#[test]
fn the_load_correction_is_exact_about_a_bent_shape_but_for_its_second_order_steps() {
    let text = "length = 1.0\n[stiffness]\ntwist = 0.7\nbend_y = 1.0\nbend_z = 2.0\n";
    let weightless = Rod::from_toml_str(text).unwrap();
    let weighted = Rod::from_toml_str(&format!("{text}[gravity]\nlinear_density = 0.1\n")).unwrap();
    // Bent well out of straight in 3-D (asserted below).
    let wrench = BaseWrench {
        force: DVec3::new(0.1, 0.4, -0.6),
        moment: DVec3::new(0.05, 0.9, 0.7),
    };
    let gap = |a: &rodshape::shape::RodShape, b: &rodshape::shape::RodShape| {
        a.positions
            .iter()
            .zip(&b.positions)
            .map(|(p, q)| (*p - *q).length())
            .fold(0.0, f64::max)
    };
    // The weight's effect on the shape, and the gap left after the correction.
    let run = |segments: usize, scale: f64| {
        let mut with = Estimator::new(&weighted, Scheme::Rk4, segments).unwrap();
        let mut without = Estimator::new(&weightless, Scheme::Rk4, segments).unwrap();
        let correction = rodshape::dynamics::LoadCorrection::new(&weightless, segments);
        let g = DVec3::new(0.0, -1.0, -2.0) * scale;
        let (mut truth, mut shape) = (with.new_shape(), without.new_shape());
        with.estimate_with_gravity(&wrench, g, &mut truth).unwrap();
        without.estimate(&wrench, &mut shape).unwrap();
        assert!((shape.tip() - DVec3::X).length() > 0.2, "{}", shape.tip());
        let effect = gap(&truth, &shape);
        let loads = vec![0.1 * g; segments + 1];
        let moved = correction.apply(&wrench, DVec3::ZERO, &loads, &mut shape);
        assert!(moved > 0.5 * effect, "{moved}");
        (effect, gap(&truth, &shape))
    };
    let by_segments: Vec<_> = [16, 32, 64].map(|n| run(n, 1.0).1).into();
    let by_weight: Vec<_> = [1.0, 2.0, 4.0].map(|scale| run(64, scale)).into();
    let order = |e: &[f64]| (e[1] / e[2]).log2().abs();
    let gaps: Vec<f64> = by_weight.iter().map(|r| r.1).collect();
    eprintln!(
        "gap with 16, 32, 64 segments {by_segments:?} (order {:.2}); weight's effect and gap at 1, 2, 4 times \
         the weight {by_weight:?} (order {:.2})",
        order(&by_segments),
        order(&gaps)
    );
    assert!((order(&by_segments) - 2.0).abs() < 0.1, "{by_segments:?}");
    assert!((order(&gaps) - 1.0).abs() < 0.1, "{by_weight:?}");
    let (effect, left) = by_weight[0];
    assert!(effect > 5e-3 && left < 1e-3 * effect, "{by_weight:?}");
}
