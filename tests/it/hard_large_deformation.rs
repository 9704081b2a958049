//! Hard cases, large-deformation family: moments that coil the rod several turns
//! (against the exact circle and the exact discrete polygon), forces that fold it
//! back on itself (against the reference integrator and Bisshopp-Drucker), joints
//! turning more than a radian, and the Euler-angle joint near its singularity
//! (theta_n near +-pi/2) in `chain` and `chain-exact`: finite, and `chain-exact`
//! says when its corrector did not reach its residual.

use crate::common;

use std::f64::consts::{FRAC_PI_2, TAU};

use common::{anisotropic_rod, errors, reference, shape};
use glam::{DMat3, DVec3};
use rodshape::estimator::CORRECTOR_TOLERANCE;
use rodshape::{BaseWrench, Estimator, Rod, RodShape, Scheme};

/// Finite, frames orthonormal to round-off (the chains do not re-orthonormalise:
/// their drift grows with n, tests/it/hard_long_chains.rs measures it).
fn assert_sane(s: &RodShape, label: &str) {
    assert!(s.is_finite(), "{label}: not finite");
    let e = s.max_orthonormality_error();
    let tol = 1e-13 + 1e-15 * s.segments() as f64;
    assert!(e < tol, "{label}: orthonormality {e:e}");
}

/// The chains keep every link length exactly: the polyline is the rod's length.
fn assert_links_kept(s: &RodShape, length: f64, label: &str) {
    let total: f64 = s.positions.windows(2).map(|w| (w[1] - w[0]).length()).sum();
    assert!(
        (total - length).abs() <= 1e-12 * length,
        "{label}: polyline {total} for a rod of {length}"
    );
}

/// The circle of a pure end moment about z: `p(s) = (sin(ks)/k, (1 - cos(ks))/k, 0)`.
fn circle(kappa: f64, s: f64) -> DVec3 {
    DVec3::new((kappa * s).sin() / kappa, (1.0 - (kappa * s).cos()) / kappa, 0.0)
}

#[test]
fn moments_coiling_several_turns_follow_the_circle() {
    // EI_z = 1.5, L = 1: M = turns * 2 pi EI / L coils the rod `turns` times and
    // brings the tip back to the base.
    let rod = anisotropic_rod();
    for turns in [1.0, 3.0, 10.0] {
        let m = turns * TAU * 1.5;
        let kappa = m / 1.5;
        let w = BaseWrench::from_array([0.0, 0.0, 0.0, 0.0, 0.0, m]);
        // (scheme, segments, tolerance on the worst point / L): rk4 needs steps of a
        // few tenths of a radian (docs/limits.md), so its steps grow with the turns.
        let runs = [
            (Scheme::Chain, 20_000, 2.0 / 20_000.0),
            (Scheme::ChainExact, 20_000, 2.0 / 20_000.0),
            (Scheme::ChainCardan, 20_000, 2.0 / 20_000.0),
            (Scheme::ChainMid, 2_000, 1e-5 * turns * turns),
            (Scheme::Rk4, (80.0 * turns) as usize, 1e-6),
            (Scheme::Rk4Quat, (80.0 * turns) as usize, 1e-6),
        ];
        for (scheme, n, tol) in runs {
            let s = shape(&rod, scheme, n, &w);
            assert_sane(&s, scheme.name());
            let l = rod.length / n as f64;
            let worst = s
                .positions
                .iter()
                .enumerate()
                .map(|(i, p)| (*p - circle(kappa, i as f64 * l)).length())
                .fold(0.0, f64::max);
            eprintln!(
                "{turns} turns, {scheme} n = {n}: worst point error {worst:.2e} L, tip {:.2e}",
                s.tip().length()
            );
            assert!(worst < tol, "{turns} turns {scheme}: {worst:e} >= {tol:e}");
        }
    }
}

#[test]
fn joints_above_one_radian_give_the_exact_polygon() {
    // For a pure moment about z the chain is exact in closed form: every joint
    // turns by theta = M l / EI about z (F^T m = m), so p_i is a regular polygon.
    // With n = 4 and three turns each joint turns 4.7 rad.
    let rod = anisotropic_rod();
    for n in [1usize, 2, 3, 4, 7] {
        for turns in [0.4, 1.0, 3.0] {
            let m = turns * TAU * 1.5;
            let w = BaseWrench::from_array([0.0, 0.0, 0.0, 0.0, 0.0, m]);
            let l = rod.length / n as f64;
            let theta = m * l / 1.5;
            for scheme in [Scheme::Chain, Scheme::ChainExact] {
                let mut est = Estimator::new(&rod, scheme, n).unwrap();
                let mut s = est.new_shape();
                est.estimate(&w, &mut s).unwrap();
                assert_sane(&s, scheme.name());
                assert_links_kept(&s, rod.length, scheme.name());
                let mut p = DVec3::ZERO;
                for i in 1..=n {
                    p += l * DVec3::new((i as f64 * theta).cos(), (i as f64 * theta).sin(), 0.0);
                    let err = (s.positions[i] - p).length();
                    assert!(err < 1e-13, "{scheme} n={n} turns={turns}: point {i} off by {err:e}");
                }
                if scheme == Scheme::ChainExact {
                    assert!(est.diagnostics().corrector_converged(), "{:?}", est.diagnostics());
                }
            }
            // chain-mid and rk4 at joint rotations > 1 rad: finite, orthonormal, no
            // claim of accuracy (docs/limits.md: rk4 needs steps of a few tenths of a radian).
            for scheme in [Scheme::ChainMid, Scheme::Rk4, Scheme::Rk4Quat] {
                let s = shape(&rod, scheme, n, &w);
                assert_sane(&s, &format!("{scheme} n={n} turns={turns}"));
            }
        }
    }
}

#[test]
fn forces_that_fold_the_rod_back_match_the_reference() {
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap();
    // The elastica at alpha = 10 (Bisshopp and Drucker): w/L = 0.810609, (L - x)/L = 0.554996.
    let p = 10.0;
    let x_tip = 1.0 - 0.554996;
    let w = BaseWrench::from_array([0.0, p, 0.0, 0.0, 0.0, x_tip * p]);
    let s = shape(&rod, Scheme::Rk4, 256, &w);
    // The base moment uses the 6-digit x_tip: the tip agrees to the table's digits
    // times the map's sensitivity (~1e-5).
    assert!(
        (s.tip().y - 0.810609).abs() < 2e-5 && (1.0 - s.tip().x - 0.554996).abs() < 2e-5,
        "{}",
        s.tip()
    );
    // Folded back: a tip force against the tangent plus a moment that bends the rod
    // through more than pi; the tip ends behind the base (x < 0). In 3-D too.
    let cases = [
        [-4.0, 3.0, 0.0, 0.0, 0.0, 6.0],
        [-2.0, 1.0, 1.5, 0.5, -4.0, 5.0],
        [8.0, -6.0, 2.0, 0.0, 1.0, -9.0],
    ];
    for a in cases {
        let w = BaseWrench::from_array(a);
        let want = reference(&rod, 64, &w);
        for (scheme, n, tol) in [
            (Scheme::Chain, 4096, 5e-3),
            (Scheme::ChainExact, 4096, 5e-3),
            (Scheme::ChainCardan, 4096, 5e-3),
            (Scheme::ChainMid, 512, 1e-4),
            (Scheme::Rk4, 256, 1e-6),
            (Scheme::Rk4Quat, 256, 1e-6),
        ] {
            let s = shape(&rod, scheme, n, &w);
            assert_sane(&s, scheme.name());
            let (tip, _) = errors(&s, &shape_at(&want, n), rod.length);
            eprintln!("{a:?} {scheme} n={n}: tip {} error {tip:.1e} L", s.tip());
            assert!(tip < tol, "{a:?} {scheme}: {tip:e}");
        }
        assert!(
            want.tip().x < 0.0 || want.positions.iter().any(|p| p.x < 0.0),
            "{a:?} is not folded back: {}",
            want.tip()
        );
    }
}

/// A shape with only the tip kept comparable: `errors` looks at the tip and at
/// every point, so give it a shape of the same size whose tip is `r`'s.
fn shape_at(r: &RodShape, n: usize) -> RodShape {
    let mut s = RodShape::new(n, 1.0);
    *s.positions.last_mut().unwrap() = r.tip();
    for p in s.positions.iter_mut().take(n) {
        *p = DVec3::NAN;
    }
    s
}

/// The relative residual of the exact joint balance (eq. 22) at angles `theta`,
/// with the joint axes built from glam rotations (independent of the kernel).
fn exact_residual(kd: DVec3, theta: DVec3, b: DVec3) -> f64 {
    let a_n = DMat3::from_rotation_x(theta.x) * DVec3::Y;
    let a_b = DMat3::from_rotation_x(theta.x) * DMat3::from_rotation_y(theta.y) * DVec3::Z;
    let lhs = DVec3::X * kd.x * theta.x + a_n * kd.y * theta.y + a_b * kd.z * theta.z;
    (lhs - b).length() / b.length().max(f64::MIN_POSITIVE)
}

#[test]
fn euler_joint_near_its_singularity_stays_finite_and_reports_its_residual() {
    // One joint per rod (n = 1), or two and four: the first joint's local moment is
    // m_b, so theta_n = m_y l / EI_y hits pi/2 when m_y = pi/2 EI_y / l. Sweep m_y
    // through it with small and large other components.
    let rod = anisotropic_rod();
    let kd_of = |n: usize| DVec3::new(0.7, 1.0, 1.5) * n as f64;
    let mut unconverged = 0;
    let mut total = 0;
    let mut worst: f64 = 0.0;
    for n in [1usize, 2, 4] {
        let mut exact = Estimator::new(&rod, Scheme::ChainExact, n).unwrap();
        let mut chain = Estimator::new(&rod, Scheme::Chain, n).unwrap();
        let mut s = exact.new_shape();
        let mut c = chain.new_shape();
        for i in 0..=40 {
            let theta_n = FRAC_PI_2 * (0.8 + 0.01 * i as f64); // 0.8 .. 1.2 of pi/2
            for sign in [1.0, -1.0] {
                for extra in [[0.0, 0.0], [1e-8, 1e-8], [0.01, 0.01], [0.3, 0.5], [1.0, -1.0]] {
                    let my = sign * theta_n * 1.0 / (rod.length / n as f64);
                    let w = BaseWrench::from_array([0.0, 0.0, 0.0, extra[0] * n as f64, my, extra[1] * n as f64]);
                    chain.estimate(&w, &mut c).unwrap();
                    assert_sane(&c, "chain");
                    assert_links_kept(&c, rod.length, "chain");
                    exact.estimate(&w, &mut s).unwrap();
                    assert_sane(&s, "chain-exact");
                    assert_links_kept(&s, rod.length, "chain-exact");
                    // The reported residual is never worse than eq. 34's own (the
                    // corrector is guarded), computed here independently per joint.
                    let kd = kd_of(n);
                    let mut predictor_worst: f64 = 0.0;
                    for j in 0..n {
                        let tau = w.moment - s.positions[j].cross(w.force);
                        let b = s.rotations[j].transpose() * tau;
                        predictor_worst = predictor_worst.max(exact_residual(kd, b / kd, b));
                    }
                    let d = exact.diagnostics();
                    assert!(d.max_joint_residual.is_finite());
                    assert!(
                        d.max_joint_residual <= predictor_worst * (1.0 + 1e-12) + 1e-15,
                        "n={n} m_y={my} {extra:?}: residual {:e} above eq. 34's {predictor_worst:e}",
                        d.max_joint_residual
                    );
                    total += 1;
                    if !d.corrector_converged() {
                        unconverged += 1;
                    }
                    worst = worst.max(d.max_joint_residual);
                }
            }
        }
    }
    eprintln!(
        "chain-exact near theta_n = +-pi/2: {unconverged} of {total} estimates above {CORRECTOR_TOLERANCE:e}, worst residual {worst:.2e}"
    );
    assert!(
        unconverged > 0,
        "the sweep should reach cases the corrector cannot solve"
    );
    // A regression case: before the guard, n = 2, m_y = 1.5 (theta_n = 0.75 at the
    // first joint, ~1.5 at the second) with 0.01 N·m on x and z gave a residual of 18
    // and a tip 0.5 L away from chain's; now it is chain's within the (reported) residual.
    let mut exact = Estimator::new(&rod, Scheme::ChainExact, 2).unwrap();
    let mut s = exact.new_shape();
    let w = BaseWrench::from_array([0.0, 0.0, 0.0, 0.01, 1.5, 0.01]);
    exact.estimate(&w, &mut s).unwrap();
    let r = exact.diagnostics().max_joint_residual;
    assert!(!exact.diagnostics().corrector_converged() && r < 0.1, "{r:e}");
    let c = shape(&rod, Scheme::Chain, 2, &w);
    eprintln!("regression case: residual {r:.2e}, tip {} (chain {})", s.tip(), c.tip());
    assert!((s.tip() - c.tip()).length() < 0.05, "{} vs {}", s.tip(), c.tip());
    // Away from the singularity the corrector converges.
    let w = BaseWrench::from_array([0.0, 0.0, 0.0, 0.02, 1.0, 0.02]);
    exact.estimate(&w, &mut s).unwrap();
    assert!(exact.diagnostics().corrector_converged(), "{:?}", exact.diagnostics());
}
