//! Every scheme against exact solutions (docs/MODEL.md, exact solutions).

use crate::common;

use glam::{DMat3, DVec3};
use rodshape::reference::{DEFAULT_TOLERANCE, reference_shape};
use rodshape::{BaseWrench, Rod, RodShape, Scheme};

use common::shape;

/// Segments per scheme giving errors well below the tolerances used here.
fn fine(scheme: Scheme) -> usize {
    match scheme {
        Scheme::Chain | Scheme::ChainExact | Scheme::ChainCardan => 20_000,
        Scheme::ChainMid => 2_000,
        Scheme::Rk4 | Scheme::Rk4Quat | Scheme::Magnus4 | Scheme::Magnus4F32 | Scheme::Rk6 => 400,
    }
}

/// Tolerance on positions (/L) for `fine(scheme)` segments on these cases.
fn tol(scheme: Scheme) -> f64 {
    match scheme {
        Scheme::Chain | Scheme::ChainExact | Scheme::ChainCardan => 5e-4,
        Scheme::ChainMid => 5e-6,
        Scheme::Rk4 | Scheme::Rk4Quat | Scheme::Magnus4 | Scheme::Rk6 => 1e-9,
        // Its round-off floor: about 1e-7 L per step.
        Scheme::Magnus4F32 => 1e-4,
    }
}

/// Circle of radius EI/M under a pure end moment about z.
fn circle(ei: f64, m: f64, s: f64) -> DVec3 {
    let r = ei / m;
    DVec3::new(r * (s / r).sin(), r * (1.0 - (s / r).cos()), 0.0)
}

fn check_circle(rod: &Rod, moment: f64, scheme: Scheme, n: usize) -> f64 {
    let w = BaseWrench::new(DVec3::ZERO, DVec3::new(0.0, 0.0, moment));
    let out = shape(rod, scheme, n, &w);
    let l = rod.length / n as f64;
    let ei = rod.stiffness_at(0.0).z;
    out.positions
        .iter()
        .enumerate()
        .map(|(i, p)| (*p - circle(ei, moment, l * i as f64)).length())
        .fold(0.0, f64::max)
}

#[test]
fn pure_end_moment_bends_a_circle() {
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.3]).unwrap();
    for scheme in Scheme::DOUBLE {
        let err = check_circle(&rod, 1.7, scheme, fine(scheme));
        assert!(err < tol(scheme), "{scheme}: circle error {err:e}");
    }
}

#[test]
fn moment_two_pi_ei_over_l_closes_the_rod() {
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.3]).unwrap();
    let m = 2.0 * std::f64::consts::PI * 1.3;
    for scheme in Scheme::DOUBLE {
        let out = shape(&rod, scheme, fine(scheme), &BaseWrench::new(DVec3::ZERO, DVec3::Z * m));
        let gap = out.tip().length();
        // The tip returns to the base and the tangent to the base tangent.
        assert!(
            gap < 10.0 * tol(scheme),
            "{scheme}: tip {:?} is {gap:e} from the base",
            out.tip()
        );
        assert!(
            (out.tip_rotation().x_axis - DVec3::X).length() < 10.0 * tol(scheme),
            "{scheme}"
        );
    }
}

/// The exact helix of an isotropic rod under a constant moment m, zero force:
/// the tangent precesses about m at rate |m|/EI, so p(s) is a helix about the
/// axis of m with radius sin(phi) EI/|m| and pitch 2 pi cos(phi) EI/|m|.
fn helix(ei: f64, m: DVec3, s: f64) -> DVec3 {
    let omega = m.length() / ei;
    let axis = m.normalize();
    let t0 = DVec3::X;
    let along = t0.dot(axis);
    let perp = t0 - along * axis;
    along * s * axis + (perp * (omega * s).sin() + axis.cross(perp) * (1.0 - (omega * s).cos())) / omega
}

#[test]
fn isotropic_rod_under_constant_moment_is_the_helix() {
    let ei = 1.2;
    let rod = Rod::uniform(2.0, [0.6, ei, ei]).unwrap();
    let m = DVec3::new(1.5, 2.0, -1.0);
    let w = BaseWrench::new(DVec3::ZERO, m);
    let phi = DVec3::X.angle_between(m);
    let curvature = m.length() * phi.sin() / ei;
    let torsion = m.length() * phi.cos() / ei;
    let radius = curvature / (curvature * curvature + torsion * torsion);
    let pitch = 2.0 * std::f64::consts::PI * torsion / (curvature * curvature + torsion * torsion);
    let axis = m.normalize();
    for scheme in Scheme::DOUBLE {
        let n = fine(scheme);
        let out = shape(&rod, scheme, n, &w);
        let l = rod.length / n as f64;
        // Every point is where the exact helix has it ...
        let mut worst: f64 = 0.0;
        for (i, p) in out.positions.iter().enumerate() {
            worst = worst.max((*p - helix(ei, m, l * i as f64)).length() / rod.length);
        }
        assert!(worst < tol(scheme), "{scheme}: helix error {worst:e}");
        // ... and the radius and pitch measured from the shape match.
        let axis_point = axis_point(&out, axis);
        let radii: Vec<f64> = out
            .positions
            .iter()
            .map(|p| {
                let d = *p - axis_point;
                (d - axis * d.dot(axis)).length()
            })
            .collect();
        for r in &radii {
            assert!(
                (r - radius).abs() < 4.0 * tol(scheme) * rod.length,
                "{scheme}: radius {r} vs {radius}"
            );
        }
        let turns = rod.length * (curvature * curvature + torsion * torsion).sqrt() / (2.0 * std::f64::consts::PI);
        let advance = out.tip().dot(axis);
        let measured_pitch = advance / turns;
        assert!(
            (measured_pitch - pitch).abs() < 10.0 * tol(scheme) * rod.length,
            "{scheme}: pitch {measured_pitch} vs {pitch}"
        );
    }
}

/// The helix axis passes through the centroid of one full turn's worth of
/// points projected on the plane normal to it; estimate it from the shape as the
/// mean of the projected points over whole turns.
fn axis_point(out: &RodShape, axis: DVec3) -> DVec3 {
    // The centre of the projected circle: the point equidistant from three
    // projected samples spread over the first turn.
    let proj = |p: DVec3| p - axis * p.dot(axis);
    let n = out.positions.len() - 1;
    let a = proj(out.positions[0]);
    let b = proj(out.positions[n / 7]);
    let c = proj(out.positions[2 * n / 7]);
    circumcentre(a, b, c)
}

fn circumcentre(a: DVec3, b: DVec3, c: DVec3) -> DVec3 {
    let ab = b - a;
    let ac = c - a;
    let n = ab.cross(ac);
    a + (n.cross(ab) * ac.length_squared() + ac.cross(n) * ab.length_squared()) / (2.0 * n.length_squared())
}

/// Solves the elastica's boundary problem: the base moment is x_tip P, and
/// x_tip depends on the shape. A bracketed root search (Illinois) on
/// g(x) = tip_x(x) - x over [0, L]: a test-side solve; the estimator itself never iterates.
fn elastica_tip(alpha: f64, scheme: Scheme, n: usize) -> DVec3 {
    let rod = Rod::uniform(1.0, [1.0, 1.0, 1.0]).unwrap();
    let p = alpha; // P L^2 / EI with L = EI = 1
    let tip_for = |x_tip: f64| shape(&rod, scheme, n, &BaseWrench::new(DVec3::Y * p, DVec3::Z * (x_tip * p))).tip();
    let g = |x: f64| tip_for(x).x - x;
    let (mut a, mut b) = (0.0, 1.0);
    let (mut ga, mut gb) = (g(a), g(b));
    assert!(ga > 0.0 && gb < 0.0, "the root is bracketed by [0, L]");
    let mut side = 0;
    for _ in 0..200 {
        let c = (a * gb - b * ga) / (gb - ga);
        let gc = g(c);
        if gc.abs() < 1e-15 || (b - a).abs() < 1e-15 {
            return tip_for(c);
        }
        if gc.signum() == gb.signum() {
            (b, gb) = (c, gc);
            if side == -1 {
                ga *= 0.5;
            }
            side = -1;
        } else {
            (a, ga) = (c, gc);
            if side == 1 {
                gb *= 0.5;
            }
            side = 1;
        }
    }
    tip_for(0.5 * (a + b))
}

#[test]
fn elastica_tip_deflections_match_bisshopp_drucker() {
    // alpha = P L^2 / EI: (w / L, (L - x) / L), Bisshopp and Drucker (1945), 6 digits.
    let table = [
        (1.0, 0.301721, 0.056433),
        (2.0, 0.493457, 0.160642),
        (5.0, 0.713792, 0.387628),
        (10.0, 0.810609, 0.554996),
    ];
    for scheme in Scheme::DOUBLE {
        for (alpha, w, u) in table {
            let tip = elastica_tip(alpha, scheme, fine(scheme));
            // The table's own rounding is 5e-7.
            let t = tol(scheme).max(1e-6) * alpha.max(1.0);
            assert!((tip.y - w).abs() < t, "{scheme} alpha {alpha}: w/L {} vs {w}", tip.y);
            assert!(
                (1.0 - tip.x - u).abs() < t,
                "{scheme} alpha {alpha}: (L-x)/L {} vs {u}",
                1.0 - tip.x
            );
            assert!(tip.z.abs() < 1e-12);
        }
    }
}

/// Material moment M = F^T m and energy W = M . K^-1 M / 2 along an
/// anisotropic rod under pure moment (both constant for the continuous rod).
fn invariants(out: &RodShape, m: DVec3, k: DVec3) -> (Vec<f64>, Vec<f64>) {
    out.rotations
        .iter()
        .map(|f| {
            let mm = f.transpose() * m;
            (mm.length(), 0.5 * mm.dot(mm / k))
        })
        .unzip()
}

fn relative_spread(v: &[f64]) -> f64 {
    let (lo, hi) = v
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| (a.min(*x), b.max(*x)));
    (hi - lo) / v[0]
}

/// Periods of the material moment's motion (an Euler top), counted from sign changes of M_y.
fn periods(out: &RodShape, m: DVec3) -> f64 {
    let my: Vec<f64> = out.rotations.iter().map(|f| (f.transpose() * m).y).collect();
    my.windows(2).filter(|w| w[0].signum() != w[1].signum()).count() as f64 / 2.0
}

#[test]
fn anisotropic_rod_under_pure_moment_conserves_moment_norm_and_energy() {
    let k = DVec3::new(0.7, 1.0, 1.6);
    let m = DVec3::new(0.8, 0.6, 0.3) * 5.0;
    let w = BaseWrench::new(DVec3::ZERO, m);
    let rod = Rod::uniform(150.0, k.to_array()).unwrap();
    // rk4: both invariants to near round-off over the whole rod.
    for scheme in [Scheme::Rk4, Scheme::Rk4Quat] {
        let out = shape(&rod, scheme, 150_000, &w);
        let p = periods(&out, m);
        assert!(p >= 50.0, "the rod should be at least 50 periods long, is {p}");
        let (norm, energy) = invariants(&out, m, k);
        assert!(
            relative_spread(&norm) < 1e-11,
            "{scheme} |F^T m| drift {:e}",
            relative_spread(&norm)
        );
        assert!(
            relative_spread(&energy) < 1e-9,
            "{scheme} energy drift {:e}",
            relative_spread(&energy)
        );
    }
    // The reference keeps them too, without re-orthonormalisation.
    let (reference, _) = reference_shape(&rod, &w, 10_000, DEFAULT_TOLERANCE).unwrap();
    let (norm, energy) = invariants(&reference, m, k);
    assert!(relative_spread(&norm) < 1e-10 && relative_spread(&energy) < 1e-9);
    // The chains rotate M exactly, so |M| is kept to round-off; their energy
    // error shrinks at the scheme's order. chain-mid holds it over the 50 periods.
    let energy_order = |rod: &Rod, scheme: Scheme, n: usize| {
        let spread = |n| {
            let out = shape(rod, scheme, n, &w);
            let (norm, energy) = invariants(&out, m, k);
            assert!(
                relative_spread(&norm) < 1e-10,
                "{scheme} |F^T m| drift {:e}",
                relative_spread(&norm)
            );
            relative_spread(&energy)
        };
        let (coarse, finer) = (spread(n), spread(2 * n));
        let order = (coarse / finer).log2();
        assert!(
            (order - scheme.order() as f64).abs() < 0.3,
            "{scheme}: energy spread {coarse:e} -> {finer:e}, order {order}"
        );
        finer
    };
    let spread = energy_order(&rod, Scheme::ChainMid, 400_000);
    assert!(spread < 1e-6, "chain-mid energy spread {spread:e}");
    // The paper's chain is explicit Euler on the material moment's motion: over 50
    // periods at 2e5 joints its energy drifts ~17% towards the pure-twist state
    // (docs/limits.md), so its order is measured over the first few periods.
    let short = Rod::uniform(10.0, k.to_array()).unwrap();
    assert!(periods(&shape(&short, Scheme::Rk4, 10_000, &w), m) >= 3.0);
    energy_order(&short, Scheme::Chain, 100_000);
}

#[test]
fn zero_wrench_gives_the_straight_rod() {
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.5]).unwrap();
    for scheme in Scheme::DOUBLE {
        let out = shape(&rod, scheme, 10, &BaseWrench::ZERO);
        for (i, p) in out.positions.iter().enumerate() {
            assert!((*p - DVec3::X * (0.1 * i as f64)).length() < 1e-15, "{scheme}: {p}");
        }
        assert!(out.rotations.iter().all(|r| *r == DMat3::IDENTITY), "{scheme}");
    }
}
