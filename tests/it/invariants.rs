//! Properties every shape keeps, over random rods and wrenches (proptest).

use crate::common;

use glam::{DMat3, DVec3};
use proptest::prelude::*;
use rodshape::{BaseWrench, Estimator, Profile, Rod, Scheme};

fn scheme() -> impl Strategy<Value = Scheme> {
    prop::sample::select(Scheme::DOUBLE.to_vec())
}

fn vec3(scale: f64) -> impl Strategy<Value = DVec3> {
    prop::array::uniform3(-scale..scale).prop_map(DVec3::from_array)
}

fn wrench() -> impl Strategy<Value = BaseWrench> {
    (vec3(5.0), vec3(5.0)).prop_map(|(f, m)| BaseWrench::new(f, m))
}

fn rod() -> impl Strategy<Value = Rod> {
    (0.1..3.0f64, prop::array::uniform3(0.2..5.0f64)).prop_map(|(l, k)| Rod::uniform(l, k).unwrap())
}

/// A bound on the strain (rad/m) anywhere along a uniform rod under `w`.
fn strain_bound(rod: &Rod, w: &BaseWrench) -> f64 {
    (w.moment.length() + w.force.length() * rod.length) / rod.stiffness_at(0.0).min_element()
}

fn estimate(rod: &Rod, scheme: Scheme, n: usize, w: &BaseWrench) -> rodshape::RodShape {
    let mut est = Estimator::new(rod, scheme, n).unwrap();
    let mut out = est.new_shape();
    est.estimate(w, &mut out).unwrap();
    out
}

proptest! {
    // About a fifth of the cases are rejected (steps that resolve nothing): with proptest's
    // default of 1024 rejects a run of PROPTEST_CASES=20000 aborted without a failure.
    #![proptest_config(ProptestConfig {
        max_global_rejects: 100_000,
        ..ProptestConfig::with_cases(200)
    })]

    /// The chains keep every link exactly l long (sum L); chain-mid's, rk4's,
    /// magnus4's and rk6's points are on an inextensible curve, so their chords sum
    /// to at most L (rk4 and rk6 only where their steps resolve the bending: under
    /// 0.5 rad a step; magnus4 always: each step is Simpson's rule, positive
    /// weights, of unit tangents of exact rotations).
    #[test]
    fn link_lengths_sum_to_length(rod in rod(), s in scheme(), n in 1usize..64, w in wrench()) {
        let l = rod.length / n as f64;
        prop_assume!(!matches!(s, Scheme::Rk4 | Scheme::Rk4Quat | Scheme::Rk6) || strain_bound(&rod, &w) * l < 0.5);
        let out = estimate(&rod, s, n, &w);
        let chords: Vec<f64> = out.positions.windows(2).map(|p| (p[1] - p[0]).length()).collect();
        let total: f64 = chords.iter().sum();
        prop_assert!(total <= rod.length * (1.0 + 1e-12), "chords sum to {} > {}", total, rod.length);
        if matches!(s, Scheme::Chain | Scheme::ChainExact | Scheme::ChainCardan) {
            for c in &chords {
                prop_assert!((c - l).abs() < 1e-12 * rod.length, "link {} vs {}", c, l);
            }
            prop_assert!((total - rod.length).abs() < 1e-11 * rod.length);
        }
    }

    /// Frames are rotations to 1e-12, even where a step turns by more than 2 rad and
    /// `rk4`, `rk4-quat` and `rk6` resolve nothing (their stage frames grow like the
    /// step's angle to the fourth power or more before the re-orthonormalisation):
    /// there an estimate may also be refused as not finite.
    #[test]
    fn frames_stay_orthonormal(rod in rod(), s in scheme(), n in 1usize..200, w in wrench()) {
        let l = rod.length / n as f64;
        let unresolved = matches!(s, Scheme::Rk4 | Scheme::Rk4Quat | Scheme::Rk6) && strain_bound(&rod, &w) * l > 2.0;
        let mut est = Estimator::new(&rod, s, n).unwrap();
        let mut out = est.new_shape();
        match est.estimate(&w, &mut out) {
            Ok(()) => {}
            Err(rodshape::EstimateError::NonFiniteShape { .. }) if unresolved => return Ok(()),
            Err(e) => return Err(TestCaseError::fail(format!("{e}"))),
        }
        prop_assert!(out.max_orthonormality_error() < 1e-12, "{}", out.max_orthonormality_error());
        for r in &out.rotations {
            prop_assert!((r.determinant() - 1.0).abs() < 1e-12);
        }
    }

    /// The zero wrench gives the straight rod, or the intrinsic shape: with a
    /// uniform intrinsic strain and no load every segment turns by the same
    /// rotation, so the frames are powers of the first joint's rotation.
    #[test]
    fn zero_wrench_gives_the_unstressed_shape(rod in rod(), s in scheme(), n in 1usize..64, hat in vec3(3.0)) {
        let straight = estimate(&rod, s, n, &BaseWrench::ZERO);
        let l = rod.length / n as f64;
        for (i, p) in straight.positions.iter().enumerate() {
            prop_assert!((*p - DVec3::X * (l * i as f64)).length() < 1e-14 * rod.length);
        }
        prop_assert!(straight.rotations.iter().all(|r| *r == DMat3::IDENTITY));

        let curved = rod.clone().with_intrinsic(Profile::Uniform(hat.x), Profile::Uniform(hat.y), Profile::Uniform(hat.z)).unwrap();
        let out = estimate(&curved, s, n, &BaseWrench::ZERO);
        let step = out.rotations[1];
        let mut f = DMat3::IDENTITY;
        for r in &out.rotations {
            prop_assert!((*r - f).abs().to_cols_array().into_iter().fold(0.0, f64::max) < 1e-11, "{} vs {}", r, f);
            f *= step;
        }
        // chain-mid's rotation-vector joints make the unstressed frames exactly
        // exp(s [hat x]), the helix (or circle) with that Darboux vector.
        if s == Scheme::ChainMid {
            let exact = DMat3::from_axis_angle(hat.normalize_or(DVec3::X), hat.length() * rod.length);
            let err = (out.tip_rotation() - exact).abs().to_cols_array().into_iter().fold(0.0, f64::max);
            prop_assert!(err < 1e-11, "{}", err);
        }
    }

    /// For an isotropic rod (EI_y = EI_z), rotating the wrench about the base
    /// x-axis rotates the whole shape by the same angle: exactly for the schemes
    /// with rotation-vector joints or the continuous rod (the paper's Euler-angle
    /// joints break it slightly; see the test below).
    #[test]
    fn rotating_the_wrench_about_x_rotates_the_shape(
        l in 0.1..3.0f64, gj in 0.2..5.0f64, ei in 0.2..5.0f64,
        s in prop::sample::select(vec![Scheme::ChainMid, Scheme::Rk4, Scheme::Rk4Quat, Scheme::Magnus4, Scheme::Rk6]), n in 1usize..64, w in wrench(), angle in -3.2..3.2f64,
    ) {
        let rod = Rod::uniform(l, [gj, ei, ei]).unwrap();
        // Round-off grows with the step's rotation; keep steps and joints under 2 rad
        // (chain-mid with joints of 37 to 75 rad, found by this property: 2e-8 and 4e-10 L).
        let strain_bound = (w.moment.length() + w.force.length() * l) / gj.min(ei);
        prop_assume!(strain_bound * l < 2.0 * n as f64);
        let q = DMat3::from_rotation_x(angle);
        let a = estimate(&rod, s, n, &w);
        let b = estimate(&rod, s, n, &BaseWrench::new(q * w.force, q * w.moment));
        for i in 0..=n {
            prop_assert!((q * a.positions[i] - b.positions[i]).length() < 1e-11 * l);
            // Frames rotate as F -> Q F Q^T (the base frame itself is turned).
            let want = q * a.rotations[i] * q.transpose();
            prop_assert!((want - b.rotations[i]).abs().to_cols_array().into_iter().fold(0.0, f64::max) < 1e-11);
        }
    }
}

/// The Euler-angle joints `Rx Ry Rz` of `chain`, `chain-exact` and `chain-cardan`
/// are not equivariant under rotations about x, so an isotropic rod's axial
/// symmetry holds for them only up to an error measured to fall as 1/n^2 (1/n for
/// the Cardan balance).
#[test]
fn euler_joint_chains_keep_the_axial_symmetry_to_second_order() {
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap();
    let w = common::wrench_3d();
    let q = DMat3::from_rotation_x(1.0);
    let turned = BaseWrench::new(q * w.force, q * w.moment);
    // (scheme, order of the asymmetry). A Cardan stack balanced stage by stage,
    // `k_b theta_b = a_b . b` with `a_b = (sin n, -sin t cos n, cos t cos n)`, couples
    // the axes at O(theta^2) per joint: its asymmetry is first order (measured
    // 1.58e-4 -> 7.86e-5 L). That is the physical joint, not a discretisation defect.
    for (s, order) in [
        (Scheme::Chain, 2.0),
        (Scheme::ChainExact, 2.0),
        (Scheme::ChainCardan, 1.0),
    ] {
        let asymmetry = |n| (q * estimate(&rod, s, n, &w).tip() - estimate(&rod, s, n, &turned).tip()).length();
        let (a, b) = (asymmetry(200), asymmetry(400));
        eprintln!("{s}: asymmetry n = 200 {a:.3e}, 400 {b:.3e}");
        assert!(a > 1e-8, "{s}: {a:e}");
        assert!(((a / b).log2() - order).abs() < 0.1, "{s}: asymmetry {a:e} -> {b:e}");
    }
}

/// The fused build (FMA and AVX2, where the CPU has them) and the portable one
/// agree to round-off on every scheme and effect; a CPU without FMA runs the latter.
#[test]
fn fused_and_portable_kernels_agree() {
    let w = common::wrench_3d();
    let rods = [
        common::anisotropic_rod(),
        common::heavy_rod(),
        common::curved_rod(),
        common::tapered_rod(),
        common::anisotropic_rod()
            .with_extension(Some(Profile::Uniform(20.0)), Some(Profile::Uniform(10.0)), None)
            .unwrap(),
    ];
    for rod in &rods {
        for s in Scheme::ALL {
            let mut fused = Estimator::new(rod, s, 16).unwrap();
            let mut portable = fused.clone().portable();
            assert!(!portable.fused());
            let (mut a, mut b) = (fused.new_shape(), portable.new_shape());
            fused.estimate(&w, &mut a).unwrap();
            portable.estimate(&w, &mut b).unwrap();
            let (tip, max) = common::errors(&a, &b, rod.length);
            // f32 round-off is the tolerance of magnus4-f32, f64's of the others.
            let tol = 1e3 * s.round_off();
            assert!(
                max < tol && common::frame_error(&a, &b) < tol.max(1e-12),
                "{s}: {tip:e} {max:e}"
            );
        }
    }
}
