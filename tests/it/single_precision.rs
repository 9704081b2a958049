//! `magnus4-f32`: the fastest scheme in single precision. Its truncation error is
//! `magnus4`'s, its round-off floor grows like n * 1e-7 L, and it keeps the
//! invariants a published shape must have (frames exact rotations in f64).

use crate::common;

use glam::DMat3;
use proptest::prelude::*;
use rodshape::plan::{Plan, TimingOptions, design_wrenches};
use rodshape::{BaseWrench, EstimateError, Estimator, Rod, Scheme};

use common::{errors, reference, shape};

/// The error against the reference, f32 and f64, as n grows: equal while the
/// truncation error dominates, then the f32 error flattens at its floor of about
/// n * 1e-7 L (measured on the standard 3-D case, anisotropic bending):
///
/// ```text
/// n        2        4        8        16       32       64       256      1024
/// f64   2.5e-3   1.2e-4   6.6e-6   3.8e-7   2.3e-8   1.4e-9   5.5e-12  3e-14
/// f32   2.5e-3   1.2e-4   6.7e-6   4.3e-7   1.5e-7   2.5e-7   (floor)
/// ```
#[test]
fn error_follows_magnus4_then_flattens_at_its_round_off_floor() {
    let rod = common::anisotropic_rod();
    let w = common::wrench_3d();
    let mut rows = Vec::new();
    for n in [2, 4, 8, 16, 32, 64, 256, 1024] {
        let r = reference(&rod, n, &w);
        let (single, _) = errors(&shape(&rod, Scheme::Magnus4F32, n, &w), &r, rod.length);
        let (double, _) = errors(&shape(&rod, Scheme::Magnus4, n, &w), &r, rod.length);
        eprintln!("n {n:5}: magnus4-f32 {single:.2e} L, magnus4 {double:.2e} L");
        rows.push((n, single, double));
    }
    for &(n, single, double) in &rows {
        // Never worse than the truncation error plus the floor's model.
        let floor = Scheme::Magnus4F32.round_off() * n as f64;
        assert!(
            single <= double + 10.0 * floor,
            "n {n}: {single:e} vs {double:e} + floor {floor:e}"
        );
        if double > 100.0 * floor {
            // Truncation dominates: the same error as in f64, within 10%.
            assert!((single / double - 1.0).abs() < 0.1, "n {n}: {single:e} vs {double:e}");
        }
    }
    // The floor is real: at 1024 steps f32 is far above f64 (round-off, not truncation).
    let (_, single, double) = rows[rows.len() - 1];
    assert!(single > 1e-9 && single > 1e4 * double, "{single:e} vs {double:e}");
}

fn vec3(scale: f64) -> impl Strategy<Value = glam::DVec3> {
    prop::array::uniform3(-scale..scale).prop_map(glam::DVec3::from_array)
}

proptest! {
    // Steps that resolve nothing are rejected (a fifth of the cases or so): with proptest's
    // default of 1024 rejects a run of PROPTEST_CASES=20000 aborted without a failure.
    #![proptest_config(ProptestConfig {
        max_global_rejects: 100_000,
        ..ProptestConfig::with_cases(100)
    })]

    /// The published frames are rotations to f64 round-off (the quaternion is
    /// normalised and turned into a matrix in f64); the points are within its
    /// floor of `magnus4`'s.
    #[test]
    fn frames_are_rotations_and_points_near_magnus4(
        l in 0.1..3.0f64, k in prop::array::uniform3(0.2..5.0f64), n in 1usize..100, f in vec3(5.0), m in vec3(5.0),
    ) {
        let rod = Rod::uniform(l, k).unwrap();
        let w = BaseWrench::new(f, m);
        let strain_bound = (m.length() + f.length() * l) / k.iter().copied().fold(f64::MAX, f64::min);
        let mut est = Estimator::new(&rod, Scheme::Magnus4F32, n).unwrap();
        let mut single = est.new_shape();
        match est.estimate(&w, &mut single) {
            Ok(()) => {}
            // f32 overflows (3.4e38) long before f64 where the steps do not resolve the
            // bending at all (many radians a step): refused, never a non-finite shape.
            Err(EstimateError::NonFiniteShape { .. }) => {
                prop_assert!(strain_bound * l / (n as f64) > 2.0, "overflow at {} rad a step", strain_bound * l / n as f64);
                return Ok(());
            }
            Err(e) => return Err(TestCaseError::fail(e.to_string())),
        }
        prop_assert!(single.max_orthonormality_error() < 1e-12, "{}", single.max_orthonormality_error());
        for r in &single.rotations {
            prop_assert!((r.determinant() - 1.0).abs() < 1e-12);
        }
        // Where the steps resolve the bending, the two agree to the f32 floor
        // (relative to the strain per step, which scales the round-off).
        prop_assume!(strain_bound * l / (n as f64) < 0.5);
        let double = shape(&rod, Scheme::Magnus4, n, &w);
        let (tip, max) = errors(&single, &double, l);
        prop_assert!(max < 1e-6 * n as f64 * (1.0 + strain_bound * l), "tip {} max {}", tip, max);
    }

    /// Isotropic symmetry to the f32 floor, where the steps turn by under 2 rad (as for
    /// the f64 schemes, tests/it/invariants.rs: the round-off grows with the step's
    /// rotation; found at 20 000 cases, one step of 16 rad).
    #[test]
    fn rotating_the_wrench_about_x_rotates_the_shape(
        gj in 0.2..5.0f64, ei in 0.2..5.0f64, n in 1usize..32, f in vec3(2.0), m in vec3(2.0), angle in -3.2..3.2f64,
    ) {
        prop_assume!((m.length() + f.length()) / gj.min(ei) < 2.0 * n as f64);
        let rod = Rod::uniform(1.0, [gj, ei, ei]).unwrap();
        let q = DMat3::from_rotation_x(angle);
        let a = shape(&rod, Scheme::Magnus4F32, n, &BaseWrench::new(f, m));
        let b = shape(&rod, Scheme::Magnus4F32, n, &BaseWrench::new(q * f, q * m));
        for i in 0..=n {
            prop_assert!((q * a.positions[i] - b.positions[i]).length() < 1e-5);
        }
    }
}

/// The planner picks `magnus4-f32` only where its measured error, floor
/// included, meets the request: never for a tip error below its floor.
#[test]
fn the_planner_never_picks_single_precision_below_its_floor() {
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap();
    let wrenches = design_wrenches(&rod);
    let plan = Plan::measure(&rod, &wrenches, 20_000.0, 0.0, &TimingOptions::QUICK).unwrap();
    let singles: Vec<_> = plan
        .measurements()
        .iter()
        .filter(|m| m.scheme == Scheme::Magnus4F32)
        .collect();
    assert!(!singles.is_empty(), "the plan measures magnus4-f32");
    let floor = singles.iter().map(|m| m.tip_error).fold(f64::MAX, f64::min);
    assert!(floor > 1e-9, "its measured floor {floor:e}");
    for target in [floor / 2.0, 1e-9, 1e-10] {
        let pick = plan.cheapest_reaching(target).unwrap();
        assert_ne!(pick.scheme, Scheme::Magnus4F32, "{target:e}: {pick:?}");
    }
}
