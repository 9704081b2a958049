//! Weight: an independent closed form (the small-deflection heavy cantilever,
//! `q L^4 / (8 EI)`), gravity given per sample (`Estimator::estimate_with_gravity`,
//! against the reference of the rod rebuilt under that gravity), and the rod turned
//! by a base orientation about its tangent equal to the shape turned back.

use crate::common;

use glam::{DMat3, DQuat, DVec3};
use rodshape::{BaseWrench, EstimateError, Estimator, Rod, RodShape, Scheme};

use common::{errors, reference};

/// The base wrench a heavy rod with no tip load puts on its base, to first order in
/// the deflection: the weight `rho L g` and its moment about p0 `(L^2/2) e_x x rho g`.
fn straight_weight_wrench(rod: &Rod, g: DVec3) -> BaseWrench {
    let rho = rod.linear_density().unwrap();
    let l = rod.length;
    BaseWrench::new(g * (rho * l), DVec3::X.cross(g) * (rho * l * l / 2.0))
}

fn estimate(rod: &Rod, scheme: Scheme, n: usize, w: &BaseWrench, g: DVec3) -> RodShape {
    let mut est = Estimator::new(rod, scheme, n).unwrap();
    let mut out = est.new_shape();
    est.estimate_with_gravity(w, g, &mut out).unwrap();
    out
}

#[test]
fn heavy_cantilever_sags_by_q_l4_over_8_ei() {
    // Euler-Bernoulli, uniformly loaded cantilever: w(L) = q L^4 / (8 EI). A tiny load
    // (the geometric nonlinearity is O(q^2) relative); the axial part of the moment
    // from the sag is O(q^2) too. Gravity along -z bends about y (EI_y); along y, EI_z.
    let rod = common::anisotropic_rod().with_gravity(1e-6, DVec3::ZERO).unwrap();
    let l = rod.length;
    let k = rod.stiffness_at(0.0);
    for (g, ei) in [(DVec3::new(0.0, 0.0, -9.81), k.y), (DVec3::new(0.0, 9.81, 0.0), k.z)] {
        let q = rod.linear_density().unwrap() * g.length();
        let want = q * l.powi(4) / (8.0 * ei);
        let w = straight_weight_wrench(&rod, g);
        let sag = |s: &RodShape| s.tip().dot(g.normalize());
        let r = reference(&rod.under_gravity(g), 8, &w);
        let rel = (sag(&r) / want - 1.0).abs();
        assert!(rel < 1e-6, "reference: {} vs {want}", sag(&r));
        for (scheme, n, tol) in [
            (Scheme::Chain, 4096, 1e-3),
            (Scheme::ChainExact, 4096, 1e-3),
            (Scheme::ChainCardan, 4096, 1e-3),
            (Scheme::ChainMid, 256, 1e-5),
            (Scheme::Rk4, 16, 1e-6),
            (Scheme::Rk4Quat, 16, 1e-6),
        ] {
            let got = sag(&estimate(&rod, scheme, n, &w, g));
            let rel = (got / want - 1.0).abs();
            eprintln!("q L^4/8EI, g = {g}: {scheme:12} n {n:5}: {got:.6e} vs {want:.6e}, relative {rel:.1e}");
            assert!(rel < tol, "{scheme}: {got:e} vs {want:e}");
        }
    }
}

/// Base orientations to try (rotations of the base relative to the world).
fn orientations() -> Vec<DMat3> {
    [
        DQuat::IDENTITY,
        DQuat::from_rotation_y(0.7),
        DQuat::from_axis_angle(DVec3::new(1.0, -2.0, 0.5).normalize(), 2.3),
        DQuat::from_rotation_x(std::f64::consts::PI),
    ]
    .map(DMat3::from_quat)
    .to_vec()
}

#[test]
fn gravity_per_sample_equals_the_rod_rebuilt_under_that_gravity() {
    // One estimator, the gravity vector changed every sample (the base turning under a
    // fixed world gravity: g_base = R^T g_world), against the reference of a rod whose
    // file says that acceleration. Heavy enough that the weight matters.
    let rod = common::heavy_rod();
    let g_world = DVec3::new(0.0, 0.0, -9.81);
    let w = BaseWrench::from_array([0.5, 1.0, 2.0, 0.1, -0.2, 0.3]);
    for (scheme, n, tol) in [
        (Scheme::Chain, 512, 2e-3),
        (Scheme::ChainExact, 512, 2e-3),
        (Scheme::ChainCardan, 512, 2e-3),
        (Scheme::ChainMid, 128, 5e-5),
        (Scheme::Rk4, 32, 1e-6),
        (Scheme::Rk4Quat, 32, 1e-6),
    ] {
        let mut est = Estimator::new(&rod, scheme, n).unwrap();
        let mut out = est.new_shape();
        for r in orientations() {
            let g = r.transpose() * g_world;
            est.estimate_with_gravity(&w, g, &mut out).unwrap();
            let want = reference(&rod.under_gravity(g), n, &w);
            let (tip, max) = errors(&out, &want, rod.length);
            assert!(max < tol, "{scheme}/{n}, g = {g}: tip {tip:e} max {max:e}");
        }
        // The rod file's gravity is the default.
        est.estimate(&w, &mut out).unwrap();
        let mut again = est.new_shape();
        est.estimate_with_gravity(&w, est.default_gravity(), &mut again)
            .unwrap();
        assert_eq!(out, again, "{scheme}");
    }
}

#[test]
fn the_rod_turned_about_its_tangent_is_the_shape_turned_back() {
    // An isotropic rod (GJ, EI, EI) whose base is turned by R about its tangent sees
    // gravity R^T g and the tip load R^T f: its shape in the base frame is the first
    // shape turned back, R^T p, frames R^T F R. Exact for the schemes that keep the
    // axial symmetry (chain-mid, rk4, rk4-quat: tests/it/invariants.rs), to round-off.
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0])
        .unwrap()
        .with_gravity(0.3, DVec3::ZERO)
        .unwrap()
        .with_extension(Some(rodshape::Profile::Uniform(30.0)), None, None)
        .unwrap();
    let g = DVec3::new(0.0, 2.0, -9.81);
    let w = BaseWrench::from_array([0.4, 1.0, -2.0, 0.1, 0.3, -0.5]);
    for scheme in [Scheme::ChainMid, Scheme::Rk4, Scheme::Rk4Quat] {
        let n = 24;
        let a = estimate(&rod, scheme, n, &w, g);
        for angle in [0.3, 2.0, -1.0] {
            let r = DMat3::from_rotation_x(angle);
            let turned = BaseWrench::new(r.transpose() * w.force, r.transpose() * w.moment);
            let b = estimate(&rod, scheme, n, &turned, r.transpose() * g);
            for i in 0..=n {
                let dp = (r.transpose() * a.positions[i] - b.positions[i]).length();
                let df = (r.transpose() * a.rotations[i] * r - b.rotations[i])
                    .abs()
                    .to_cols_array();
                assert!(dp < 1e-13, "{scheme} angle {angle}: point {i} off by {dp:e}");
                assert!(df.iter().all(|e| *e < 1e-13), "{scheme} angle {angle}: frame {i}");
            }
        }
    }
}

#[test]
fn gravity_per_sample_is_checked() {
    let mut plain = Estimator::new(&common::anisotropic_rod(), Scheme::Rk4, 8).unwrap();
    let mut out = plain.new_shape();
    let before = out.clone();
    let w = common::wrench_3d();
    let e = plain
        .estimate_with_gravity(&w, DVec3::new(0.0, 0.0, -9.81), &mut out)
        .unwrap_err();
    assert_eq!(e, EstimateError::NoMass);
    assert!(e.to_string().contains("linear_density"), "{e}");
    let mut heavy = Estimator::new(&common::heavy_rod(), Scheme::Rk4, 8).unwrap();
    let e = heavy
        .estimate_with_gravity(&w, DVec3::new(0.0, f64::NAN, -9.81), &mut out)
        .unwrap_err();
    assert!(matches!(e, EstimateError::NonFiniteGravity { .. }), "{e}");
    assert!(e.to_string().contains("not finite"), "{e}");
    assert_eq!(out, before, "a rejected sample leaves the shape untouched");
    // Zero gravity on a heavy rod is the weightless rod.
    heavy.estimate_with_gravity(&w, DVec3::ZERO, &mut out).unwrap();
    let mut weightless = Estimator::new(&common::anisotropic_rod(), Scheme::Rk4, 8).unwrap();
    let mut want = weightless.new_shape();
    weightless.estimate(&w, &mut want).unwrap();
    assert_eq!(out, want);
}
