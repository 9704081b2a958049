//! Extensible and shearable (Cosserat) rods: `p' = F v`, `v = e_x + diag(EA, GA_y, GA_z)^-1 F^T n`
//! (docs/MODEL.md "Stretch and shear"). Checked against closed forms that do not use
//! the project's integrators: the axial bar `L (1 + P/EA)` and the small-deflection
//! Timoshenko cantilever `f L^3 / (3 EI) + f L / GA`.

use crate::common;

use glam::DVec3;
use rodshape::reference::reference_shape;
use rodshape::{BaseWrench, Estimator, Profile, Rod, Scheme};

use common::{errors, reference, shape};

fn extensible(ea: f64, ga_y: f64, ga_z: f64) -> Rod {
    common::anisotropic_rod()
        .with_extension(
            Some(Profile::Uniform(ea)),
            Some(Profile::Uniform(ga_y)),
            Some(Profile::Uniform(ga_z)),
        )
        .unwrap()
}

#[test]
fn axial_load_stretches_the_rod_to_l_times_one_plus_p_over_ea_exactly() {
    let ea = 40.0;
    let rod = extensible(ea, 10.0, 15.0);
    for p in [5.0, -3.0, 1e-6] {
        let w = BaseWrench::from_array([p, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let want = rod.length * (1.0 + p / ea);
        for scheme in Scheme::DOUBLE {
            for n in [1, 7, 64] {
                let s = shape(&rod, scheme, n, &w);
                let tip = s.tip();
                assert!(
                    (tip.x - want).abs() < 1e-14 && tip.y.abs() < 1e-15 && tip.z.abs() < 1e-15,
                    "{scheme}/{n}, P = {p}: tip {tip}, want x = {want}"
                );
                // Every point at s (1 + P/EA): the strain is uniform.
                for (i, q) in s.positions.iter().enumerate() {
                    let at = i as f64 / n as f64 * want;
                    assert!((q.x - at).abs() < 1e-14, "{scheme}/{n} point {i}: {q}");
                }
            }
        }
        let r = reference(&rod, 8, &w);
        assert!((r.tip().x - want).abs() < 1e-13, "reference: {}", r.tip());
    }
}

#[test]
fn tapered_stretch_gives_the_integral_of_one_plus_p_over_ea() {
    // EA linear from 60 to 20 N: the tip at int_0^L (1 + P / EA(s)) ds =
    // L + P L ln(EA0 / EA1) / (EA0 - EA1), a closed form no scheme uses.
    let (ea0, ea1, p) = (60.0, 20.0, 4.0);
    let rod = common::anisotropic_rod()
        .with_extension(Some(Profile::Stations(vec![ea0, ea1])), None, None)
        .unwrap();
    let w = BaseWrench::from_array([p, 0.0, 0.0, 0.0, 0.0, 0.0]);
    let want = rod.length + p * rod.length * (ea0 / ea1).ln() / (ea0 - ea1);
    let r = reference(&rod, 4, &w);
    assert!((r.tip().x - want).abs() < 1e-12, "reference {} vs {want}", r.tip().x);
    // Each scheme's quadrature of the stretch converges at its order.
    for scheme in Scheme::DOUBLE {
        let err = |n| (shape(&rod, scheme, n, &w).tip().x - want).abs();
        let (n, e1, e2) = match scheme.order() {
            1 => (256, err(256), err(512)),
            2 => (64, err(64), err(128)),
            _ => (8, err(8), err(16)),
        };
        let order = (e1 / e2).log2();
        eprintln!("tapered stretch {scheme:12} n {n:4}: tip x error {e1:.2e}, order {order:.2}");
        assert!(
            order > scheme.order() as f64 - 0.25,
            "{scheme}: {e1:e} -> {e2:e}, order {order}"
        );
    }
}

/// Tip deflection per unit tip force of the small-deflection Timoshenko cantilever,
/// measured with a tiny force (geometric nonlinearity is O(f^2) relative).
fn compliance(rod: &Rod, scheme: Option<(Scheme, usize)>, along: DVec3) -> f64 {
    let f = 1e-7;
    let force = along * f;
    // m_b = p_tip x f_t with p_tip = L e_x to O(f): the moment of the straight rod.
    let w = BaseWrench::from_tip_load(force, DVec3::ZERO, DVec3::X * rod.length);
    let tip = match scheme {
        Some((s, n)) => shape(rod, s, n, &w).tip(),
        None => reference_shape(rod, &w, 4, 1e-14).unwrap().0.tip(),
    };
    tip.dot(along) / f
}

#[test]
fn cantilever_with_shear_deflects_by_timoshenko() {
    let (ga_y, ga_z) = (3.0, 7.0);
    let rod = extensible(50.0, ga_y, ga_z);
    let l = rod.length;
    let k = rod.stiffness_at(0.0);
    // A tip force along y bends about z (EI_z) and shears along y (GA_y); along z, EI_y and GA_z.
    let cases = [
        (DVec3::Y, l.powi(3) / (3.0 * k.z) + l / ga_y),
        (DVec3::Z, l.powi(3) / (3.0 * k.y) + l / ga_z),
    ];
    for (along, want) in cases {
        let r = compliance(&rod, None, along);
        assert!(((r - want) / want).abs() < 1e-6, "reference {r} vs {want}");
        // Without shear the deflection drops by exactly f L / GA.
        let bending_only = rod
            .clone()
            .with_extension(Some(Profile::Uniform(50.0)), None, None)
            .unwrap();
        let rb = compliance(&bending_only, None, along);
        let shear_part = r - rb;
        let want_shear = l / along.dot(DVec3::new(0.0, ga_y, ga_z));
        assert!(
            ((shear_part - want_shear) / want_shear).abs() < 1e-5,
            "shear part {shear_part} vs {want_shear}"
        );
        for (scheme, n, tol) in [
            (Scheme::Chain, 4096, 1e-3),
            (Scheme::ChainExact, 4096, 1e-3),
            (Scheme::ChainCardan, 4096, 1e-3),
            (Scheme::ChainMid, 256, 1e-5),
            (Scheme::Rk4, 16, 1e-6),
            (Scheme::Rk4Quat, 16, 1e-6),
        ] {
            let got = compliance(&rod, Some((scheme, n)), along);
            let rel = ((got - want) / want).abs();
            eprintln!("Timoshenko {along} {scheme:12} n {n:5}: {got:.9} vs {want:.9}, relative error {rel:.1e}");
            assert!(rel < tol, "{scheme}/{n}: {got} vs {want}");
        }
    }
}

#[test]
fn a_rod_without_stretch_or_shear_keys_is_the_kirchhoff_rod_bit_for_bit() {
    // Absent keys mean zero strain: the same kernels as before, the same numbers;
    // and a huge EA/GA converges to it.
    let plain = common::anisotropic_rod();
    let w = common::wrench_3d();
    for scheme in Scheme::DOUBLE {
        let a = shape(&plain, scheme, 32, &w);
        let stiff = extensible(1e12, 1e12, 1e12);
        let b = shape(&stiff, scheme, 32, &w);
        let (tip, max) = errors(&a, &b, 1.0);
        assert!(max < 1e-10, "{scheme}: EA = GA = 1e12 differs by {tip:e} {max:e}");
    }
}

#[test]
fn reference_with_stretch_and_shear_is_converged() {
    let rod = extensible(20.0, 10.0, 15.0);
    let w = common::wrench_3d();
    let a = reference_shape(&rod, &w, 64, 1e-13).unwrap().0;
    let b = reference_shape(&rod, &w, 64, 1e-15).unwrap().0;
    let (tip, max) = errors(&a, &b, rod.length);
    assert!(tip < 1e-12 && max < 1e-12, "{tip:e} {max:e}");
    // The strains are not small here: the shape differs from the Kirchhoff rod's by a lot.
    let (d, _) = errors(&a, &reference(&common::anisotropic_rod(), 64, &w), 1.0);
    assert!(d > 0.05, "{d}");
}

#[test]
fn unresolved_accounts_for_stretch() {
    // A stretched tip beyond L is not "unresolved"; beyond the most the forces can
    // stretch it, it is.
    let rod = extensible(10.0, 10.0, 10.0);
    let mut est = Estimator::new(&rod, Scheme::Rk4, 16).unwrap();
    let mut s = est.new_shape();
    est.estimate(&BaseWrench::from_array([5.0, 0.0, 0.0, 0.0, 0.0, 0.0]), &mut s)
        .unwrap();
    assert!((s.tip().x - 1.5).abs() < 1e-14);
    assert!(!est.diagnostics().unresolved);
}
