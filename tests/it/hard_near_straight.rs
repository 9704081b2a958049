//! Hard cases, near-straight family: zero and tiny wrenches (down to 1e-12) and
//! wrenches that leave the rod straight (a pure axial force: the paper's W0 of eq. 19,
//! the straight untwisted set; a pure twist: straight but twisted) give the straight rod,
//! for every scheme, with no NaN; the deflection of a tiny wrench is the linear
//! cantilever theory's; and identification on such shapes says "not identifiable".

use crate::common;

use common::anisotropic_rod;
use glam::{DMat3, DVec3};
use rodshape::identify::{self, Component, IdentifySettings, ProfileModel, ShapeSample, StiffnessEstimate};
use rodshape::{BaseWrench, Estimator, Rod, RodShape, Scheme};

const N: usize = 64;

fn estimate(rod: &Rod, scheme: Scheme, n: usize, w: &BaseWrench) -> RodShape {
    let mut est = Estimator::new(rod, scheme, n).unwrap();
    let mut out = est.new_shape();
    est.estimate(w, &mut out)
        .unwrap_or_else(|e| panic!("{scheme}: {w:?}: {e}"));
    assert!(out.is_finite(), "{scheme}: non-finite shape for {w:?}");
    out
}

/// Lateral offsets exactly zero and arc length kept to round-off.
fn assert_straight(shape: &RodShape, length: f64, label: &str) {
    let l = length / shape.segments() as f64;
    for (i, p) in shape.positions.iter().enumerate() {
        assert_eq!((p.y, p.z), (0.0, 0.0), "{label}: point {i} off the axis: {p}");
        assert!(
            (p.x - i as f64 * l).abs() <= 1e-13 * length,
            "{label}: point {i} at x = {}",
            p.x
        );
    }
    assert!(shape.max_orthonormality_error() < 1e-14, "{label}");
}

#[test]
fn zero_wrench_gives_the_straight_rod_with_identity_frames() {
    let rod = anisotropic_rod();
    for scheme in Scheme::DOUBLE {
        for w in [BaseWrench::ZERO, BaseWrench::from_array([-0.0; 6])] {
            let s = estimate(&rod, scheme, N, &w);
            assert_straight(&s, rod.length, scheme.name());
            assert!(s.rotations.iter().all(|r| *r == DMat3::IDENTITY), "{scheme}");
        }
    }
}

#[test]
fn axial_force_on_w0_and_pure_twist_stay_straight() {
    // No bending strain anywhere: an axial force of either sign and any size (W0,
    // docs/MODEL.md, identification: straight and untwisted), and a twist moment of up
    // to several turns (straight, but twisted: not on W0).
    let rod = anisotropic_rod();
    let cases = [
        [1e-12, 0.0, 0.0, 0.0, 0.0, 0.0],
        [-1e-12, 0.0, 0.0, 0.0, 0.0, 0.0],
        [50.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [-50.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        [0.0, 0.0, 0.0, 1e-12, 0.0, 0.0],
        [0.0, 0.0, 0.0, 0.7 * 2.0 * std::f64::consts::TAU, 0.0, 0.0], // two turns of twist
        [-3.0, 0.0, 0.0, 0.4, 0.0, 0.0],
    ];
    for scheme in Scheme::DOUBLE {
        for a in cases {
            let w = BaseWrench::from_array(a);
            let s = estimate(&rod, scheme, N, &w);
            assert_straight(&s, rod.length, &format!("{scheme} {a:?}"));
            // The twist is the exact one, theta_t = m_x L / GJ, at the tip: the chains
            // add their joint twists exactly; RK4 on a constant rotation rate about x
            // has its own error (measured 1.5e-4 rad for two turns in 64 steps), rk6 too
            // (7.4e-9 rad).
            let twist = s.tip_rotation().y_axis.z.atan2(s.tip_rotation().y_axis.y);
            let want = (a[3] * rod.length / 0.7 + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            let tol = match scheme.order() {
                4 => 1e-3,
                6 => 1e-7,
                _ => 1e-9,
            };
            assert!((twist - want).abs() < tol, "{scheme} {a:?}: twist {twist} vs {want}");
        }
    }
}

/// Linear (small-deflection) cantilever theory on the straight rod:
/// `tau(s) = m - s e_x x f`, `y'' = tau_z / EI_z`, `z'' = -tau_y / EI_y`, so
/// `y(L) = m_z L^2 / 2 EI_z - f_y L^3 / 6 EI_z`, `z(L) = -(m_y L^2 / 2 + f_z L^3 / 6) / EI_y`.
fn linear_tip_deflection(w: &BaseWrench, length: f64, bend_y: f64, bend_z: f64) -> (f64, f64) {
    let (l2, l3) = (length * length, length * length * length);
    let y = w.moment.z * l2 / (2.0 * bend_z) - w.force.y * l3 / (6.0 * bend_z);
    let z = -(w.moment.y * l2 / 2.0 + w.force.z * l3 / 6.0) / bend_y;
    (y, z)
}

#[test]
fn tiny_wrenches_deflect_as_linear_theory_says() {
    let rod = anisotropic_rod();
    let direction = [0.3, 1.0, -0.5, 0.2, 0.4, -0.6];
    // Each scheme's own discretisation error relative to the deflection at N = 64
    // (the deflection is linear in the wrench, so is the error): measured 1.1e-2
    // (chain, chain-exact), 5e-5 (chain-mid), 2e-14 (rk4, rk4-quat); the linear
    // theory itself is off by O(|w|) (measured 2e-2 |w| relative).
    let tolerance = |s: Scheme| match s {
        Scheme::Chain | Scheme::ChainExact | Scheme::ChainCardan => 2e-2,
        Scheme::ChainMid => 2e-4,
        Scheme::Rk4 | Scheme::Rk4Quat | Scheme::Magnus4 | Scheme::Rk6 => 1e-12,
        Scheme::Magnus4F32 => 1e-5,
    };
    for scheme in Scheme::DOUBLE {
        for scale in [1e-12, 1e-9, 1e-6] {
            let w = BaseWrench::from_array(direction.map(|v| v * scale));
            let s = estimate(&rod, scheme, N, &w);
            let (y, z) = linear_tip_deflection(&w, rod.length, 1.0, 1.5);
            let tip = s.tip();
            let err = ((tip.y - y).powi(2) + (tip.z - z).powi(2)).sqrt() / (y * y + z * z).sqrt();
            eprintln!(
                "{scheme} scale {scale:e}: tip ({:.3e}, {:.3e}) relative error {err:.1e}",
                tip.y, tip.z
            );
            assert!(
                err < tolerance(scheme) + 0.05 * scale,
                "{scheme} scale {scale:e}: {err:e}"
            );
            // Shortening is second order in the deflection: under round-off here.
            assert!((tip.x - rod.length).abs() < 1e-12, "{scheme}: x {}", tip.x);
            assert!(s.max_orthonormality_error() < 1e-14, "{scheme}");
        }
    }
}

fn samples(rod: &Rod, wrenches: &[[f64; 6]]) -> Vec<ShapeSample> {
    wrenches
        .iter()
        .map(|a| {
            let wrench = BaseWrench::from_array(*a);
            ShapeSample {
                wrench,
                shape: estimate(rod, Scheme::Chain, 16, &wrench),
                weight: 1.0,
            }
        })
        .collect()
}

fn identified(e: &StiffnessEstimate) -> bool {
    matches!(e, StiffnessEstimate::Identified { .. })
}

#[test]
fn identification_on_near_straight_shapes_says_not_identifiable() {
    let rod = anisotropic_rod();
    let settings = IdentifySettings::default();
    // Zero, 1e-12-scale and axial-only wrenches: no component strains above 1e-6 rad/m.
    let straight = samples(
        &rod,
        &[
            [0.0; 6],
            [1e-12, -1e-12, 2e-12, 1e-12, -3e-12, 1e-12],
            [5.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            [-2.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        ],
    );
    let fit = identify::profile_from_shapes(&rod, &straight, ProfileModel::Uniform, &settings).unwrap();
    for c in Component::ALL {
        let p = &fit.component(c).parameters[0];
        assert!(!identified(p), "{}: {p:?} from straight shapes", c.name());
        let text = match p {
            StiffnessEstimate::NotIdentifiable(why) => why.to_string(),
            StiffnessEstimate::Identified { .. } => unreachable!(),
        };
        assert!(text.contains("not identifiable"), "{text}");
    }
    for j in identify::joints(&rod, &straight, &settings).unwrap() {
        assert!(
            j.stiffness.iter().all(|e| !identified(e)),
            "joint {}: {:?}",
            j.joint,
            j.stiffness
        );
    }
    // Pure twist leaves bending unexcited (it is not on W0: the rod twists): twist is
    // identified (exactly, the shapes come from the chain itself), bending is not.
    let twisted = samples(&rod, &[[0.0, 0.0, 0.0, 0.3, 0.0, 0.0], [1.0, 0.0, 0.0, -0.2, 0.0, 0.0]]);
    let fit = identify::profile_from_shapes(&rod, &twisted, ProfileModel::Uniform, &settings).unwrap();
    let twist = fit.component(Component::Twist).parameters[0].value().unwrap();
    assert!((twist - 0.7).abs() < 1e-12, "twist {twist}");
    for c in [Component::BendY, Component::BendZ] {
        assert!(!identified(&fit.component(c).parameters[0]), "{}", c.name());
    }
    // The boundary is the setting: a bending of 1e-5 rad/m (10x min_strain) is identified.
    let bent = samples(&rod, &[[0.0, 0.0, 0.0, 0.0, 0.0, 1e-5]]);
    let fit = identify::profile_from_shapes(&rod, &bent, ProfileModel::Uniform, &settings).unwrap();
    let bend_z = fit.component(Component::BendZ).parameters[0].value().unwrap();
    assert!((bend_z - 1.5).abs() < 1e-6 * 1.5, "bend_z {bend_z}");
}

#[test]
fn subnormal_wrenches_are_handled_as_tiny_ones() {
    // Subnormal components (the smallest positive f64, 4.9e-324) must neither
    // slow the pass into NaN nor be flushed into a wrong shape: the rod is straight
    // to round-off and finite.
    let rod = anisotropic_rod();
    let tiny = f64::from_bits(1);
    for scheme in Scheme::DOUBLE {
        for a in [[tiny; 6], [-tiny, tiny, 0.0, f64::MIN_POSITIVE, -tiny, tiny]] {
            let s = estimate(&rod, scheme, N, &BaseWrench::from_array(a));
            let lateral = s.positions.iter().map(|p| p.y.abs().max(p.z.abs())).fold(0.0, f64::max);
            assert!(lateral < 1e-300, "{scheme}: {lateral:e}");
            assert!((s.tip() - DVec3::new(rod.length, 0.0, 0.0)).length() < 1e-13);
        }
    }
}
