//! Hard cases, extreme-parameter family: lengths and stiffnesses from 1e-6 to 1e6
//! (SI), stiffness ratios of 1e6 between axes and along the rod, intrinsic
//! curvature of many turns, heavy rods whose weight dominates the wrench. Each is
//! checked against something exact (scaling law, circle) or independent (the
//! adaptive reference integrator).

use crate::common;

use std::f64::consts::TAU;

use common::{errors, reference, shape, wrench_3d};
use glam::DVec3;
use rodshape::{BaseWrench, Profile, Rod, Scheme};

/// Segments per scheme for the comparisons below (tolerances are per case, set
/// from the measured errors the tests print).
fn runs() -> [(Scheme, usize); 6] {
    [
        (Scheme::Chain, 2_000),
        (Scheme::ChainExact, 2_000),
        (Scheme::ChainCardan, 2_000),
        (Scheme::ChainMid, 400),
        (Scheme::Rk4, 128),
        (Scheme::Rk4Quat, 128),
    ]
}

#[test]
fn lengths_and_stiffnesses_from_1e_minus_6_to_1e6_obey_the_scaling_law() {
    // The shape depends on the loads only through f L^2 / k and m L / k: a rod c
    // times longer and s times stiffer under (f s / c^2, m s / c) has the shape
    // scaled by c. Exact in arithmetic; checked to 1e-12 relative in floating point.
    let base = Rod::uniform(1.0, [0.7, 1.0, 1.5]).unwrap();
    let w = wrench_3d();
    for (scheme, n) in runs() {
        let n = n.min(256);
        let unit = shape(&base, scheme, n, &w);
        for c in [1e-6, 1e-3, 1.0, 1e3, 1e6] {
            for s in [1e-6, 1.0, 1e6] {
                let rod = Rod::uniform(c, [0.7 * s, s, 1.5 * s]).unwrap();
                let scaled = BaseWrench::new(w.force * (s / (c * c)), w.moment * (s / c));
                let got = shape(&rod, scheme, n, &scaled);
                let worst = got
                    .positions
                    .iter()
                    .zip(&unit.positions)
                    .map(|(p, q)| (*p / c - *q).length())
                    .fold(0.0, f64::max);
                assert!(worst < 1e-12, "{scheme} L = {c:e}, k x {s:e}: {worst:e}");
                let frames = got
                    .rotations
                    .iter()
                    .zip(&unit.rotations)
                    .map(|(a, b)| (*a - *b).abs().to_cols_array().into_iter().fold(0.0, f64::max))
                    .fold(0.0, f64::max);
                assert!(frames < 1e-12, "{scheme} L = {c:e}, k x {s:e}: frames {frames:e}");
            }
        }
    }
}

/// Worst point error (fraction of L) of each of [`runs`]' schemes against the reference.
fn against_reference(rod: &Rod, w: &BaseWrench, label: &str, tolerances: [f64; 6]) {
    for ((scheme, n), tol) in runs().into_iter().zip(tolerances) {
        let got = shape(rod, scheme, n, w);
        assert!(
            got.is_finite() && got.max_orthonormality_error() < 1e-11,
            "{label} {scheme}"
        );
        let want = reference(rod, n, w);
        let (tip, worst) = errors(&got, &want, rod.length);
        eprintln!("{label} {scheme} n={n}: tip {tip:.1e} L, worst {worst:.1e} L");
        assert!(worst < tol, "{label} {scheme}: {worst:e} >= {tol:e}");
    }
}

#[test]
fn stiffness_ratio_1e6_between_axes() {
    // Loads that keep every strain rate |m| / k under ~10 rad/m: twist 1e6 times
    // softer than bend_z; bend_y 1e6 softer than bend_z; bend_y 1e6 softer than twist.
    // Measured worst errors: chain 2000 1.6e-6..1.1e-1 (C: the soft axis bends 3 rad), chain-mid 400
    // 3.7e-9..7.5e-4, rk4 128 2.2e-13..2.2e-4.
    let cases = [
        (
            [1e-3, 1.0, 1e3],
            [0.0, 3e-3, 1e-3, 1e-3, 5e-3, 5e-3],
            [1e-5, 1e-5, 1e-5, 1e-7, 1e-11, 1e-11],
        ),
        (
            [1.0, 1e-3, 1e3],
            [0.0, 1.0, 1e-3, 0.0, 1e-3, 1.0],
            [2e-3, 2e-3, 2e-3, 3e-4, 5e-6, 5e-6],
        ),
        (
            [1e3, 1e-3, 1.0],
            [0.0, 1.0, 1e-3, 0.0, 2e-3, 1.0],
            [0.3, 0.3, 0.3, 2e-3, 1e-3, 1e-3],
        ),
    ];
    for (k, w, tol) in cases {
        let rod = Rod::uniform(1.0, k).unwrap();
        against_reference(&rod, &BaseWrench::from_array(w), &format!("k = {k:?}"), tol);
    }
}

#[test]
fn stiffness_ratio_1e6_with_a_large_moment_needs_steps_resolving_the_euler_top() {
    // A real limit (docs/limits.md): the material moment F^T m precesses like an
    // Euler top with frequency omega = |m| sqrt((1/k1 - 1/k3)(1/k2 - 1/k3)) per unit
    // length (k1 < k2 < k3 the stiffnesses about the axes other than the one m is
    // about... here m is about the stiffest axis). Here k = [1, 1e-3, 1e3], m_z = 100:
    // omega = 100 sqrt(999 * 1) = 3161 rad/m. The reference (adaptive) resolves it;
    // the fixed-step schemes are far off until h omega < ~1, and rk4 is unstable
    // beyond h omega = 2.83 (its stability limit on the imaginary axis).
    let rod = Rod::uniform(1.0, [1.0, 1e-3, 1e3]).unwrap();
    let w = BaseWrench::from_array([0.0, 0.0, 1e-3, 0.0, 1e-3, 100.0]);
    let omega = 100.0 * (999.0f64 * 0.999).sqrt();
    for (scheme, n, tol) in [
        (Scheme::ChainMid, 40_000, 1e-6), // h omega = 0.08: measured 4.2e-7
        (Scheme::Rk4, 16_384, 1e-7),      // h omega = 0.19: measured 1.0e-8
        (Scheme::Rk4, 4_096, 1e-3),       // h omega = 0.77
    ] {
        let got = shape(&rod, scheme, n, &w);
        let want = reference(&rod, n, &w);
        let (_, worst) = errors(&got, &want, rod.length);
        eprintln!(
            "euler top: {scheme} n={n} (h omega = {:.2}): worst {worst:.1e} L",
            omega / n as f64
        );
        assert!(worst < tol, "{scheme} n={n}: {worst:e}");
    }
    // Under-resolved: finite and wrong, or a NonFiniteShape error; never NaN.
    // Measured: rk4 128 overflows (error), rk4 1024 (h omega = 3.1) ends 40 L from
    // the reference tip, chain-mid 4000 0.98 L, chain 2000 0.99 L.
    for (scheme, n) in [
        (Scheme::Rk4, 128),
        (Scheme::Rk4, 1024),
        (Scheme::ChainMid, 4000),
        (Scheme::Chain, 2000),
    ] {
        let mut est = rodshape::Estimator::new(&rod, scheme, n).unwrap();
        let mut s = est.new_shape();
        match est.estimate(&w, &mut s) {
            Ok(()) => assert!(s.is_finite()),
            Err(e) => assert!(matches!(e, rodshape::EstimateError::NonFiniteShape { .. }), "{e}"),
        }
    }
}

#[test]
fn stiffness_ratio_1e6_along_the_rod() {
    // Stiff at the base, 1e6 times softer at the tip (linear stations: the soft end
    // is short), the other way round, and soft in the middle.
    // Measured (worst / L): [1e3, 1e-3]: all schemes <= 2.5e-11. [1e-3, 1e3]: chain
    // 4.9e-5, chain-mid 5.9e-7, rk4 1.3e-4 at 128 steps, and rk4 only first order
    // there (3.2e-5 at 512, 7.7e-6 at 2048, 1.7e-6 at 8192): the compliance 1/k
    // changes by 7800x within its first step (k/k' = 1e-6 m at the base), and RK4's
    // Simpson weights put h/6 on the base value. docs/limits.md.
    let cases: [(Vec<f64>, [f64; 6]); 3] = [
        (vec![1e3, 1e-3], [1e-9, 1e-9, 1e-9, 1e-12, 1e-13, 1e-13]),
        (vec![1e-3, 1e3], [1e-4, 1e-4, 1e-4, 2e-6, 3e-4, 3e-4]),
        // A near-hinge in the middle: measured chain 1.2e-2, chain-mid 1.6e-4, rk4 6.5e-2.
        (vec![1.0, 1e-6, 1.0], [3e-2, 3e-2, 3e-2, 5e-4, 0.2, 0.2]),
    ];
    for (stations, tol) in cases {
        let p = Profile::Stations(stations.clone());
        let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0])
            .unwrap()
            .with_stiffness(p.clone(), p.clone(), p)
            .unwrap();
        let w = BaseWrench::from_array([0.0, 1e-4, 0.0, 0.0, 0.0, 1e-4]);
        against_reference(&rod, &w, &format!("stations {stations:?}"), tol);
    }
}

#[test]
fn intrinsic_curvature_of_many_turns_gives_the_circle() {
    // Unstressed curvature of 20 turns over the length, no load: the circle of
    // radius 1/kappa_hat, exactly, for every scheme.
    let kappa = 20.0 * TAU;
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.5])
        .unwrap()
        .with_intrinsic(Profile::Uniform(0.0), Profile::Uniform(0.0), Profile::Uniform(kappa))
        .unwrap();
    for (scheme, n, tol) in [
        (Scheme::Chain, 20_000, 2e-4),
        (Scheme::ChainExact, 20_000, 2e-4),
        (Scheme::ChainCardan, 20_000, 2e-4),
        (Scheme::ChainMid, 4_000, 3e-6),
        (Scheme::Rk4, 2_000, 3e-7),
        (Scheme::Rk4Quat, 2_000, 3e-7),
    ] {
        let s = shape(&rod, scheme, n, &BaseWrench::ZERO);
        let l = rod.length / n as f64;
        let worst = s
            .positions
            .iter()
            .enumerate()
            .map(|(i, p)| {
                let t = kappa * i as f64 * l;
                (*p - DVec3::new(t.sin(), 1.0 - t.cos(), 0.0) / kappa).length()
            })
            .fold(0.0, f64::max);
        eprintln!("20 intrinsic turns, {scheme} n={n}: worst point {worst:.1e} L");
        assert!(worst < tol, "{scheme}: {worst:e}");
    }
    // With intrinsic twist as well and a load: against the reference.
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.5])
        .unwrap()
        .with_intrinsic(
            Profile::Uniform(3.0 * TAU),
            Profile::Uniform(2.0 * TAU),
            Profile::Uniform(-TAU),
        )
        .unwrap();
    // Measured: chain 3.1e-3, chain-exact 2.5e-3, chain-mid 5.9e-5, rk4 9.6e-6, rk4-quat 7.5e-7.
    against_reference(
        &rod,
        &wrench_3d(),
        "intrinsic helix + load",
        [6e-3, 6e-3, 6e-3, 1.2e-4, 2e-5, 2e-5],
    );
}

#[test]
fn heavy_rods_whose_weight_dominates_the_wrench() {
    // 10 kg/m on a rod of EI = 1: the weight (98 N) dwarfs the tip load. The base
    // wrench carries the weight; the tip load is small.
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.5])
        .unwrap()
        .with_gravity(10.0, DVec3::new(0.0, -9.81, 0.0))
        .unwrap();
    let weight = DVec3::new(0.0, -98.1, 0.0);
    for (tip_force, m) in [
        (DVec3::ZERO, DVec3::new(0.0, 0.0, -20.0)),
        (DVec3::new(0.1, 0.2, 0.0), DVec3::new(0.5, 1.0, -30.0)),
    ] {
        let w = BaseWrench::new(weight + tip_force, m);
        // Measured: chain 2.7e-3, chain-mid 2.8e-5, rk4 4.9e-6, rk4-quat 8.8e-7.
        against_reference(
            &rod,
            &w,
            &format!("heavy, tip force {tip_force}"),
            [5e-3, 5e-3, 5e-3, 6e-5, 1e-5, 1e-5],
        );
    }
}

#[test]
fn subnormal_and_huge_stiffness_in_a_rod_are_finite_or_an_error() {
    // Values a rod file may hold that are legal but absurd: the estimate is finite
    // or a NonFiniteShape error, never NaN, and chain-exact's residual is finite.
    for k in [1e-300, 1e-30, 1e30, 1e300, f64::MAX] {
        let rod = Rod::uniform(1.0, [k, 1.0, k]).unwrap();
        for scheme in Scheme::DOUBLE {
            let mut est = rodshape::Estimator::new(&rod, scheme, 8).unwrap();
            let mut s = est.new_shape();
            match est.estimate(&BaseWrench::from_array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6]), &mut s) {
                Ok(()) => {
                    assert!(s.is_finite(), "{scheme} k = {k:e}");
                    assert!(est.diagnostics().max_joint_residual.is_finite(), "{scheme} k = {k:e}");
                }
                Err(e) => assert!(
                    matches!(e, rodshape::EstimateError::NonFiniteShape { .. }),
                    "{scheme} k = {k:e}: {e}"
                ),
            }
        }
    }
}
