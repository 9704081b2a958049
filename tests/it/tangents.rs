//! The forward-mode sensitivities against independent references: central finite differences
//! of the same scheme (the plain estimator, rebuilt for a stiffness change) for every
//! scheme, and finite differences of the adaptive reference integrator for the continuum.

use glam::{DMat3, DVec3};
use rodshape::reference::reference_shape;
use rodshape::uncertainty::{Direction, SensitivityEstimator, rotation_vector};
use rodshape::{BaseWrench, Estimator, Profile, Rod, RodShape, Scheme};

use crate::uncertainty_support;
use uncertainty_support::{gravities, rods};

fn wrench() -> BaseWrench {
    BaseWrench::from_array([0.0, 2.0, 0.5, 0.1, 0.3, 0.0])
}

/// A shape moved along direction `d` (wrench component, then stiffness parameter) by `t`.
fn moved(
    rod: &Rod,
    scheme: Scheme,
    segments: usize,
    w: &BaseWrench,
    d: usize,
    t: f64,
    shape: &dyn Fn(&Rod, Scheme, usize, &BaseWrench) -> RodShape,
) -> RodShape {
    let mut a = w.to_array();
    if d < 6 {
        a[d] += t;
        shape(rod, scheme, segments, &BaseWrench::from_array(a))
    } else {
        let mut k = rod.stiffness_parameters();
        k[d - 6] += t;
        shape(&rod.with_stiffness_parameters(&k).unwrap(), scheme, segments, w)
    }
}

fn scheme_shape(rod: &Rod, scheme: Scheme, segments: usize, w: &BaseWrench) -> RodShape {
    let mut est = Estimator::new(rod, scheme, segments).unwrap();
    let mut out = est.new_shape();
    est.estimate(w, &mut out).unwrap();
    out
}

/// Central differences of positions and frames (rotation vectors in the point's own
/// frame) along direction `d`.
fn central(plus: &RodShape, minus: &RodShape, nominal: &RodShape, t: f64) -> (Vec<DVec3>, Vec<DVec3>) {
    let dp = plus
        .positions
        .iter()
        .zip(&minus.positions)
        .map(|(a, b)| (*a - *b) / (2.0 * t))
        .collect();
    let dr = nominal
        .rotations
        .iter()
        .zip(plus.rotations.iter().zip(&minus.rotations))
        .map(|(r0, (a, b))| {
            let inv: DMat3 = r0.transpose();
            (rotation_vector(&(inv * *a)) - rotation_vector(&(inv * *b))) / (2.0 * t)
        })
        .collect();
    (dp, dr)
}

/// The largest difference over the points, relative to the largest finite difference.
fn relative(got: &[DVec3], want: &[DVec3]) -> f64 {
    let scale = want.iter().map(|v| v.length()).fold(0.0, f64::max);
    let err = got
        .iter()
        .zip(want)
        .map(|(a, b)| (*a - *b).length())
        .fold(0.0, f64::max);
    err / scale.max(1e-300)
}

/// The sensitivities of every scheme along every direction (six wrench components, each
/// stiffness parameter) agree with central differences of the same scheme to 1e-6
/// relative, for a plain, heavy, curved, tapered and stretchable rod.
#[test]
fn tangents_match_finite_differences_of_the_same_scheme() {
    let w = wrench();
    let segments = 8;
    let mut worst: f64 = 0.0;
    for (name, rod) in rods() {
        for scheme in Scheme::ALL {
            // magnus4-f32's sensitivity is that of magnus4 (f32 rounding has no derivative):
            // checked against magnus4's differences here, against its own below.
            let reference = if scheme == Scheme::Magnus4F32 {
                Scheme::Magnus4
            } else {
                scheme
            };
            let mut est = SensitivityEstimator::new(&rod, scheme, segments).unwrap();
            let (mut shape, mut tan) = (est.new_shape(), est.new_sensitivities());
            est.estimate(&w, &mut shape, &mut tan).unwrap();
            let nominal = scheme_shape(&rod, reference, segments, &w);
            assert_eq!(tan.directions(), 6 + rod.stiffness_parameters().len());
            for d in 0..tan.directions() {
                let t = 1e-5;
                let plus = moved(&rod, reference, segments, &w, d, t, &scheme_shape);
                let minus = moved(&rod, reference, segments, &w, d, -t, &scheme_shape);
                let (dp, dr) = central(&plus, &minus, &nominal, t);
                let got_p: Vec<DVec3> = (0..=segments).map(|i| tan.position(i, d)).collect();
                let got_r: Vec<DVec3> = (0..=segments).map(|i| tan.rotation(i, d)).collect();
                let (ep, er) = (relative(&got_p, &dp), relative(&got_r, &dr));
                worst = worst.max(ep).max(er);
                assert!(
                    ep < 1e-6 && er < 1e-6,
                    "{name} {}: direction {d}: positions off by {ep:.2e}, frames by {er:.2e} (relative)",
                    scheme.name()
                );
            }
        }
    }
    eprintln!("largest relative difference from central differences: {worst:.2e}");
}

/// magnus4-f32's sensitivities against its own central differences, with a step large
/// enough for f32 rounding (1e-7 relative / 1e-2 step: agreement to ~1e-3).
#[test]
fn magnus4_f32_tangents_match_its_own_differences() {
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.5]).unwrap();
    let w = wrench();
    let segments = 10;
    let mut est = SensitivityEstimator::new(&rod, Scheme::Magnus4F32, segments).unwrap();
    let (mut shape, mut tan) = (est.new_shape(), est.new_sensitivities());
    est.estimate(&w, &mut shape, &mut tan).unwrap();
    for d in 0..tan.directions() {
        let t = 1e-2;
        let plus = moved(&rod, Scheme::Magnus4F32, segments, &w, d, t, &scheme_shape);
        let minus = moved(&rod, Scheme::Magnus4F32, segments, &w, d, -t, &scheme_shape);
        let (dp, _) = central(&plus, &minus, &shape, t);
        let got: Vec<DVec3> = (0..=segments).map(|i| tan.position(i, d)).collect();
        let e = relative(&got, &dp);
        assert!(e < 2e-3, "direction {d}: {e:.2e}");
    }
}

/// The continuum: rk4 at 64 steps (its discretisation error ~1e-9 L) against central
/// differences of the adaptive reference integrator (tolerance 1e-13), every direction.
#[test]
fn tangents_match_differences_of_the_adaptive_reference() {
    let w = wrench();
    let segments = 16;
    let reference = |rod: &Rod, _: Scheme, n: usize, w: &BaseWrench| reference_shape(rod, w, n, 1e-13).unwrap().0;
    for (name, rod) in rods() {
        // The reference has no per-stage stiffness tables beyond the rod's own profile:
        // every case applies.
        let fine = 64;
        let mut est = SensitivityEstimator::new(&rod, Scheme::Rk4, fine).unwrap();
        let (mut shape, mut tan) = (est.new_shape(), est.new_sensitivities());
        est.estimate(&w, &mut shape, &mut tan).unwrap();
        let nominal = reference(&rod, Scheme::Rk4, segments, &w);
        let mut worst: f64 = 0.0;
        for d in 0..tan.directions() {
            let t = 1e-4;
            let plus = moved(&rod, Scheme::Rk4, segments, &w, d, t, &reference);
            let minus = moved(&rod, Scheme::Rk4, segments, &w, d, -t, &reference);
            let (dp, dr) = central(&plus, &minus, &nominal, t);
            let stride = fine / segments;
            let got_p: Vec<DVec3> = (0..=segments).map(|i| tan.position(i * stride, d)).collect();
            let got_r: Vec<DVec3> = (0..=segments).map(|i| tan.rotation(i * stride, d)).collect();
            let (ep, er) = (relative(&got_p, &dp), relative(&got_r, &dr));
            worst = worst.max(ep).max(er);
            assert!(
                ep < 1e-6 && er < 1e-6,
                "{name}: direction {d}: rk4/64 sensitivities off the reference's by {ep:.2e} (positions), {er:.2e} (frames)"
            );
        }
        eprintln!("{name}: rk4/{fine} sensitivities vs the adaptive reference's differences: {worst:.2e}");
    }
}

/// Bad input: a NaN wrench is refused with the estimator's error and the buffers stay
/// untouched; a sensitivity buffer of another size is refused.
#[test]
fn bad_input_is_refused() {
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.5]).unwrap();
    let mut est = SensitivityEstimator::new(&rod, Scheme::Rk4, 8).unwrap();
    let (mut shape, mut tan) = (est.new_shape(), est.new_sensitivities());
    let before = tan.clone();
    let nan = BaseWrench::from_array([f64::NAN, 0.0, 0.0, 0.0, 0.0, 0.0]);
    assert!(est.estimate(&nan, &mut shape, &mut tan).is_err());
    assert_eq!(tan, before);
    let mut wrong = SensitivityEstimator::new(&rod, Scheme::Rk4, 4)
        .unwrap()
        .new_sensitivities();
    let e = est.estimate(&wrench(), &mut shape, &mut wrong).unwrap_err();
    assert!(e.to_string().contains("points"), "{e}");
}

/// `rk4`'s own sensitivity pass (the directions as SIMD lanes) against the generic jet pass
/// of the same map, on every rod above and on one with many stations (several passes
/// of twelve lanes), with eight lanes (the wrench alone) and twelve, on the fused and
/// the portable build, and under a sample's own gravity: the same derivative to 1e-11.
#[test]
fn rk4_lane_pass_equals_the_jet_pass() {
    let w = wrench();
    let mut all = rods();
    all.push((
        "stations",
        Rod::uniform(1.0, [0.7, 1.0, 1.5])
            .unwrap()
            .with_stiffness(
                Profile::Stations(vec![1.4, 0.7, 0.9, 1.1, 0.6, 0.8, 1.0]),
                Profile::Stations(vec![2.0, 1.0, 0.5, 0.7, 1.3, 0.9]),
                Profile::Stations(vec![1.5, 1.2, 0.8, 1.6, 1.1]),
            )
            .unwrap(),
    ));
    let wrench_only: Vec<Direction> = (0..6)
        .map(|i| Direction {
            wrench: std::array::from_fn(|j| if i == j { 1.0 } else { 0.3 * j as f64 }),
            stiffness: Vec::new(),

            actuation: Vec::new(),
        })
        .collect();
    let mut worst: f64 = 0.0;
    for (name, rod) in &all {
        for segments in [1, 5, 16] {
            for fused in [true, false] {
                for unit in [true, false] {
                    let build = |jets: bool| {
                        let e = if unit {
                            SensitivityEstimator::new(rod, Scheme::Rk4, segments).unwrap()
                        } else {
                            SensitivityEstimator::with_directions(rod, Scheme::Rk4, segments, &wrench_only).unwrap()
                        };
                        let e = if jets { e.with_jets() } else { e };
                        if fused { e } else { e.portable() }
                    };
                    let (mut lanes, mut jets) = (build(false), build(true));
                    for gravity in gravities(rod) {
                        let (mut s1, mut t1) = (lanes.new_shape(), lanes.new_sensitivities());
                        let (mut s2, mut t2) = (jets.new_shape(), jets.new_sensitivities());
                        match gravity {
                            Some(g) => {
                                lanes.estimate_with_gravity(&w, g, &mut s1, &mut t1).unwrap();
                                jets.estimate_with_gravity(&w, g, &mut s2, &mut t2).unwrap();
                            }
                            None => {
                                lanes.estimate(&w, &mut s1, &mut t1).unwrap();
                                jets.estimate(&w, &mut s2, &mut t2).unwrap();
                            }
                        }
                        assert_eq!(s1, s2, "{name}: the shape is the plain estimator's either way");
                        for d in 0..t1.directions() {
                            let along = |t: &rodshape::uncertainty::ShapeSensitivities, rot: bool| -> Vec<DVec3> {
                                (0..=segments)
                                    .map(|i| if rot { t.rotation(i, d) } else { t.position(i, d) })
                                    .collect()
                            };
                            let ep = relative(&along(&t1, false), &along(&t2, false));
                            let er = relative(&along(&t1, true), &along(&t2, true));
                            worst = worst.max(ep).max(er);
                            assert!(
                                ep < 1e-11 && er < 1e-11,
                                "{name} rk4/{segments} fused {fused} unit {unit} gravity {gravity:?} \
                                 direction {d}: positions {ep:.2e}, frames {er:.2e} apart (relative)"
                            );
                        }
                    }
                }
            }
        }
    }
    eprintln!("largest relative difference, lane pass from jet pass: {worst:.2e}");
}

// The value of the sensitivity passes (unit tests of `uncertainty::sensitivity` once: there
// they built the sensitivity passes of every scheme a second time, for the unit-test harness).

fn rod_kinds() -> Vec<(&'static str, Rod)> {
    let plain = Rod::uniform(1.0, [0.7, 1.0, 1.5]).unwrap();
    let heavy = plain.clone().with_gravity(0.5, DVec3::new(0.0, -3.0, -9.81)).unwrap();
    let curved = plain
        .clone()
        .with_intrinsic(Profile::Uniform(0.5), Profile::Uniform(1.0), Profile::Uniform(-0.8))
        .unwrap();
    let tapered = plain
        .clone()
        .with_stiffness(
            Profile::Stations(vec![1.4, 0.7]),
            Profile::Stations(vec![2.0, 1.0, 0.5]),
            Profile::Uniform(1.5),
        )
        .unwrap();
    let cosserat = plain
        .clone()
        .with_extension(Some(Profile::Uniform(50.0)), Some(Profile::Uniform(30.0)), None)
        .unwrap();
    vec![
        ("plain", plain),
        ("heavy", heavy),
        ("curved", curved),
        ("tapered", tapered),
        ("cosserat", cosserat),
    ]
}

/// `rk4`'s lane pass reads its value off the tape the generic `rk4` pass writes while it
/// estimates: the shape it returns is the plain estimator's, bit for bit, for every rod
/// kind, fused and portable (the one hand-written derivative has no value of its own).
#[test]
fn lane_pass_value_is_the_plain_shape_bit_for_bit() {
    let w = BaseWrench::from_array([0.0, 2.0, 0.5, 0.1, 0.3, 0.0]);
    for (name, rod) in rod_kinds() {
        for fused in [true, false] {
            let mut est = SensitivityEstimator::new(&rod, Scheme::Rk4, 12).unwrap();
            let mut plain = Estimator::new(&rod, Scheme::Rk4, 12).unwrap();
            if !fused {
                est = est.portable();
                plain = plain.portable();
            }
            assert!(est.has_lanes(), "{name}: rk4 runs its lane pass");
            let (mut shape, mut want) = (est.new_shape(), plain.new_shape());
            let mut t = est.new_sensitivities();
            est.estimate(&w, &mut shape, &mut t).unwrap();
            plain.estimate(&w, &mut want).unwrap();
            assert_eq!(shape, want, "{name} fused {fused}");
        }
    }
}

/// The value part of every jet pass is the plain estimator's shape to round-off:
/// the sensitivity passes differentiate the same map the estimator computes.
#[test]
fn value_part_is_the_plain_shape() {
    let w = BaseWrench::from_array([0.0, 2.0, 0.5, 0.1, 0.3, 0.0]);
    for (name, rod) in rod_kinds() {
        for scheme in Scheme::ALL {
            for fused in [true, false] {
                let mut est = SensitivityEstimator::new(&rod, scheme, 12).unwrap();
                if !fused {
                    est = est.portable();
                }
                let (mut shape, mut value) = (est.new_shape(), est.new_shape());
                let mut t = est.new_sensitivities();
                est.estimate(&w, &mut shape, &mut t).unwrap();
                est.value_shape(&w, &mut value);
                let tol = if scheme == Scheme::Magnus4F32 { 1e-5 } else { 1e-13 };
                for (a, b) in shape.positions.iter().zip(&value.positions) {
                    assert!((*a - *b).length() < tol, "{name} {scheme:?} {fused}: {a} vs {b}");
                }
                for (a, b) in shape.rotations.iter().zip(&value.rotations) {
                    let e = (*a - *b).to_cols_array().iter().fold(0.0f64, |m, x| m.max(x.abs()));
                    assert!(e < tol, "{name} {scheme:?} {fused}: frames differ by {e:e}");
                }
                assert!(t.is_finite());
            }
        }
    }
}
