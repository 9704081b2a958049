//! The rod's first bending frequency: the estimator is quasi-static, so loads must
//! vary well below it (docs/limits.md). Offline (nalgebra), pure.
//!
//! The clamped-free Euler-Bernoulli beam `rho A w_tt + (EI w'')'' = 0` by cubic Hermite
//! finite elements (each element's `EI` at its centre, the mass consistent), in both
//! bending planes; the lower first eigenfrequency is returned. For a uniform rod it is
//! `f_1 = (1.8751^2 / (2 pi L^2)) sqrt(EI / rho A)` (checked in the tests: 1.1e-8 relative).
//! Stretch, shear (Timoshenko), rotary inertia, tension and weight are not included:
//! they lower (shear, rotary inertia, compression) or raise (tension) it by a few
//! percent for slender rods.

use nalgebra::DMatrix;

use crate::rod::Rod;

/// Finite elements along the rod.
const ELEMENTS: usize = 64;

/// The first bending frequency (Hz) of the rod clamped at its base, free at its tip,
/// from its bending stiffness and `[gravity] linear_density`; `None` when the rod has
/// no mass (no `[gravity]` table, or a zero density).
pub fn first_bending_frequency(rod: &Rod) -> Option<f64> {
    let rho = rod.linear_density().filter(|r| *r > 0.0)?;
    let in_plane = |component: usize| first_frequency(rod.length, rho, |s| rod.stiffness_at(s)[component]);
    let f = in_plane(1)?.min(in_plane(2)?);
    f.is_finite().then_some(f)
}

fn first_frequency(length: f64, rho: f64, ei: impl Fn(f64) -> f64) -> Option<f64> {
    let h = length / ELEMENTS as f64;
    // Free degrees of freedom: (w, w') at nodes 1..=ELEMENTS (node 0 is clamped).
    let dofs = 2 * ELEMENTS;
    let mut k = DMatrix::<f64>::zeros(dofs, dofs);
    let mut m = DMatrix::<f64>::zeros(dofs, dofs);
    for e in 0..ELEMENTS {
        let c = ei((e as f64 + 0.5) * h) / h.powi(3);
        let ke = [
            [12.0, 6.0 * h, -12.0, 6.0 * h],
            [6.0 * h, 4.0 * h * h, -6.0 * h, 2.0 * h * h],
            [-12.0, -6.0 * h, 12.0, -6.0 * h],
            [6.0 * h, 2.0 * h * h, -6.0 * h, 4.0 * h * h],
        ];
        let d = rho * h / 420.0;
        let me = [
            [156.0, 22.0 * h, 54.0, -13.0 * h],
            [22.0 * h, 4.0 * h * h, 13.0 * h, -3.0 * h * h],
            [54.0, 13.0 * h, 156.0, -22.0 * h],
            [-13.0 * h, -3.0 * h * h, -22.0 * h, 4.0 * h * h],
        ];
        for a in 0..4 {
            for b in 0..4 {
                // Global dof of local a: 2 e + a, minus the two clamped ones.
                let (ga, gb) = ((2 * e + a).checked_sub(2), (2 * e + b).checked_sub(2));
                if let (Some(ga), Some(gb)) = (ga, gb) {
                    k[(ga, gb)] += c * ke[a][b];
                    m[(ga, gb)] += d * me[a][b];
                }
            }
        }
    }
    // K x = w^2 M x with M = L L^T: the symmetric L^-1 K L^-T has the same eigenvalues.
    let l = m.cholesky()?.l();
    let y = l.solve_lower_triangular(&k)?;
    let c = l.solve_lower_triangular(&y.transpose())?;
    let c = (&c + c.transpose()) * 0.5;
    let lowest = c.symmetric_eigenvalues().iter().copied().fold(f64::INFINITY, f64::min);
    (lowest > 0.0).then(|| lowest.sqrt() / (2.0 * std::f64::consts::PI))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rod::Profile;
    use glam::DVec3;

    /// `beta_1 L` of the clamped-free beam: the first root of `1 + cos x cosh x = 0`.
    fn beta1() -> f64 {
        let mut x: f64 = 1.875;
        for _ in 0..50 {
            let g = 1.0 + x.cos() * x.cosh();
            let dg = -x.sin() * x.cosh() + x.cos() * x.sinh();
            x -= g / dg;
        }
        x
    }

    #[test]
    fn uniform_rod_has_the_closed_form_frequency() {
        let b = beta1();
        assert!((b - 1.875_104_068_711_961).abs() < 1e-12, "{b}");
        for (l, ei, rho) in [(1.0, 1.0, 0.05), (0.3, 2e-3, 0.4), (2.0, 50.0, 1.2)] {
            let rod = Rod::uniform(l, [0.7 * ei, ei, 3.0 * ei])
                .unwrap()
                .with_gravity(rho, DVec3::new(0.0, 0.0, -9.81))
                .unwrap();
            let want = b * b / (2.0 * std::f64::consts::PI * l * l) * (ei / rho).sqrt();
            let got = first_bending_frequency(&rod).unwrap();
            // Measured 1.1e-8 relative with 64 elements (the FE error falls as h^4).
            assert!((got / want - 1.0).abs() < 5e-8, "L {l}: {got} vs {want}");
        }
    }

    #[test]
    fn softer_tip_raises_it_and_no_mass_gives_none() {
        let uniform = Rod::uniform(1.0, [1.0; 3])
            .unwrap()
            .with_gravity(0.1, DVec3::ZERO)
            .unwrap();
        let f0 = first_bending_frequency(&uniform).unwrap();
        // Stiff at the clamp, soft at the tip: the clamp carries the bending, higher.
        let p = Profile::Stations(vec![2.0, 0.5]);
        let tapered = uniform
            .clone()
            .with_stiffness(Profile::Uniform(1.0), p.clone(), p)
            .unwrap();
        assert!(first_bending_frequency(&tapered).unwrap() > f0);
        assert_eq!(first_bending_frequency(&Rod::uniform(1.0, [1.0; 3]).unwrap()), None);
    }
}
