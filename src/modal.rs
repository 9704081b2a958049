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
//!
//! The moving estimate's modes ([`bending_modes`]) are the Timoshenko rod's where the
//! rod file gives its shear and rotary inertia (its `[section] radius`, or `[stiffness]
//! shear_y`, `shear_z` and `[dynamics] rotary_inertia`): the higher modes are what a
//! release rings, and there they matter. On the moving test rod (1 m, radius 2 cm) they
//! lower mode 4 by 2.8% and mode 8 by 10.2%; the elements' frequencies are within 8e-4
//! of the continuous Timoshenko rod's (its frequency equation solved in the tests).

use nalgebra::{DMatrix, DVector};

use crate::rod::Rod;

/// Finite elements along the rod.
const ELEMENTS: usize = 64;

/// The first bending frequency (Hz) of the rod clamped at its base, free at its tip,
/// from its bending stiffness and its mass per length (`[dynamics] linear_density`, else
/// `[gravity] linear_density`); `None` when the rod has no mass.
pub fn first_bending_frequency(rod: &Rod) -> Option<f64> {
    let rho = rod.moving_density()?;
    let in_plane = |component: usize| first_frequency(rod.length, rho, |s| rod.stiffness_at(s)[component]);
    let f = in_plane(1)?.min(in_plane(2)?);
    f.is_finite().then_some(f)
}

fn first_frequency(length: f64, rho: f64, ei: impl Fn(f64) -> f64) -> Option<f64> {
    let (k, m) = plane_matrices(length, rho, ei);
    let (lowest, _) = lowest_modes(&k, &m, 1)?.into_iter().next()?;
    Some(lowest / (2.0 * std::f64::consts::PI))
}

/// The stiffness and consistent mass matrices of one Euler-Bernoulli bending plane: the
/// degrees of freedom `(w, w')` at nodes `1..=ELEMENTS` (node 0 clamped), `h = L / ELEMENTS`.
fn plane_matrices(length: f64, rho: f64, ei: impl Fn(f64) -> f64) -> (DMatrix<f64>, DMatrix<f64>) {
    timoshenko_matrices(length, rho, |s| (ei(s), 0.0, 0.0))
}

/// The same for a Timoshenko plane: `section(s)` gives `(EI, 1 / GA, rho I)` at an
/// element's centre (shear compliance and rotary inertia per length; zero for an
/// Euler-Bernoulli rod). The slope degree of freedom is then the section's rotation. The
/// stiffness is the shear-flexible cubic element's (Przemieniecki, "Theory of Matrix
/// Structural Analysis", 1968: `Phi = 12 EI / (GA h^2)`, exact for a uniform element
/// under end loads), the masses (translational and rotary) the consistent ones of its
/// shear-dependent shape functions (Friedman and Kosmatka, Computers & Structures 47,
/// 1993).
fn timoshenko_matrices(
    length: f64,
    rho: f64,
    section: impl Fn(f64) -> (f64, f64, f64),
) -> (DMatrix<f64>, DMatrix<f64>) {
    let h = length / ELEMENTS as f64;
    let dofs = 2 * ELEMENTS;
    let mut k = DMatrix::<f64>::zeros(dofs, dofs);
    let mut m = DMatrix::<f64>::zeros(dofs, dofs);
    for e in 0..ELEMENTS {
        let (ei, shear_compliance, rotary) = section((e as f64 + 0.5) * h);
        let phi = 12.0 * ei * shear_compliance / (h * h);
        let c = ei / (h.powi(3) * (1.0 + phi));
        let ke = [
            [12.0, 6.0 * h, -12.0, 6.0 * h],
            [6.0 * h, (4.0 + phi) * h * h, -6.0 * h, (2.0 - phi) * h * h],
            [-12.0, -6.0 * h, 12.0, -6.0 * h],
            [6.0 * h, (2.0 - phi) * h * h, -6.0 * h, (4.0 + phi) * h * h],
        ];
        // Consistent masses of the same (shear-dependent) shape functions; Phi = 0 gives
        // the Euler-Bernoulli cubic's.
        let (p, p2) = (phi, phi * phi);
        let (t1, t2) = (
            (35.0 * p2 + 77.0 * p + 44.0) * h / 4.0,
            (35.0 * p2 + 63.0 * p + 26.0) * h / 4.0,
        );
        let (t3, t4) = (
            (7.0 * p2 + 14.0 * p + 8.0) * h * h / 4.0,
            (7.0 * p2 + 14.0 * p + 6.0) * h * h / 4.0,
        );
        let (t0, t5) = (70.0 * p2 + 147.0 * p + 78.0, 35.0 * p2 + 63.0 * p + 27.0);
        let d = rho * h / (210.0 * (1.0 + p).powi(2));
        let me = [
            [t0, t1, t5, -t2],
            [t1, t3, t2, -t4],
            [t5, t2, t0, -t1],
            [-t2, -t4, -t1, t3],
        ];
        let (u1, u2, u3) = (
            (15.0 * p - 3.0) * h,
            (10.0 * p2 + 5.0 * p + 4.0) * h * h,
            (5.0 * p2 - 5.0 * p - 1.0) * h * h,
        );
        let r = rotary / (30.0 * (1.0 + p).powi(2) * h);
        let re = [
            [36.0, -u1, -36.0, -u1],
            [-u1, u2, u1, u3],
            [-36.0, u1, 36.0, u1],
            [-u1, u3, u1, u2],
        ];
        for a in 0..4 {
            for b in 0..4 {
                // Global dof of local a: 2 e + a, minus the two clamped ones.
                let (ga, gb) = ((2 * e + a).checked_sub(2), (2 * e + b).checked_sub(2));
                if let (Some(ga), Some(gb)) = (ga, gb) {
                    k[(ga, gb)] += c * ke[a][b];
                    m[(ga, gb)] += d * me[a][b] + r * re[a][b];
                }
            }
        }
    }
    (k, m)
}

/// The lowest bending modes of one plane of a clamped-free rod, mass-normalised
/// (`phi^T M phi = 1`), with what a base-wrench observer needs of them
/// ([`crate::dynamics::ModalObserver`]).
#[derive(Clone, Debug)]
pub struct PlaneModes {
    /// Rod length, m.
    pub length: f64,
    /// Circular frequencies, rad/s, lowest first.
    pub omega: Vec<f64>,
    /// Each mode's `(w, w')` at the free nodes (`2 ELEMENTS` values; for a rod that
    /// shears, `w'` is the section's rotation).
    pub shapes: Vec<Vec<f64>>,
    /// `Gamma_k = int rho A phi_k ds` (the mode's share of the base force).
    pub gamma: Vec<f64>,
    /// `Lambda_k = int rho A s phi_k ds` (its share of the base moment; plus `int rho I
    /// psi_k ds` for a rod with rotary inertia, `psi_k` its section rotation).
    pub lambda: Vec<f64>,
    /// The static deflection `(w, w')` under a unit tip force, and under a unit tip moment.
    pub unit_force: Vec<f64>,
    /// See `unit_force`.
    pub unit_moment: Vec<f64>,
}

impl PlaneModes {
    /// Tip deflection and slope of a nodal vector.
    pub fn tip(v: &[f64]) -> (f64, f64) {
        (v[v.len() - 2], v[v.len() - 1])
    }

    /// The deflection `w(s)` and slope `w'(s)` of a nodal vector at arc length `s`,
    /// cubic Hermite inside the element.
    pub fn at(&self, v: &[f64], s: f64) -> (f64, f64) {
        let h = self.length / ELEMENTS as f64;
        let e = ((s / h).floor().max(0.0) as usize).min(ELEMENTS - 1);
        let x = (s - e as f64 * h) / h;
        let node = |i: usize| {
            if i == 0 {
                (0.0, 0.0)
            } else {
                (v[2 * (i - 1)], v[2 * (i - 1) + 1])
            }
        };
        let ((w0, t0), (w1, t1)) = (node(e), node(e + 1));
        let (x2, x3) = (x * x, x * x * x);
        let w = w0 * (1.0 - 3.0 * x2 + 2.0 * x3)
            + t0 * h * (x - 2.0 * x2 + x3)
            + w1 * (3.0 * x2 - 2.0 * x3)
            + t1 * h * (x3 - x2);
        let slope = (w0 * (-6.0 * x + 6.0 * x2) + w1 * (6.0 * x - 6.0 * x2)) / h
            + t0 * (1.0 - 4.0 * x + 3.0 * x2)
            + t1 * (3.0 * x2 - 2.0 * x);
        (w, slope)
    }
}

/// The `count` lowest bending modes of the rod in the plane of stiffness component
/// `component` (1: `bend_y`, deflection along z; 2: `bend_z`, along y), with mass
/// `rho` per length, its shear and rotary inertia as a moving rod has them (Timoshenko;
/// Euler-Bernoulli for a rod without); `None` when they cannot be computed (no positive
/// stiffness).
pub fn bending_modes(rod: &Rod, rho: f64, component: usize, count: usize) -> Option<PlaneModes> {
    let length = rod.length;
    // Bending about body y (component 1) deflects along z: its shear is along z (axis
    // 2), its rotary inertia about y (1); and the other way round.
    let rotary = rod.rotary_inertia().map_or(0.0, |j| j[component]);
    let (k, m) = timoshenko_matrices(length, rho, |s| {
        let shear = crate::dynamics::shear_compliance(rod, s, 3 - component);
        (rod.stiffness_at(s)[component], shear, rotary)
    });
    // The rigid motions' nodal vectors: translation (w = 1, w' = 0), rotation (w = s, w' = 1).
    let h = length / ELEMENTS as f64;
    let dofs = 2 * ELEMENTS;
    let translation = DMatrix::from_fn(dofs, 1, |r, _| if r % 2 == 0 { 1.0 } else { 0.0 });
    let rotation = DMatrix::from_fn(dofs, 1, |r, _| if r % 2 == 0 { (r / 2 + 1) as f64 * h } else { 1.0 });
    let (mut omega, mut shapes, mut gamma, mut lambda) = (vec![], vec![], vec![], vec![]);
    for (w, phi) in lowest_modes(&k, &m, count)? {
        let mphi = &m * &phi;
        omega.push(w);
        gamma.push(translation.dot(&mphi));
        lambda.push(rotation.dot(&mphi));
        shapes.push(phi.iter().copied().collect());
    }
    let static_under = |tip: usize| -> Option<Vec<f64>> {
        let mut f = DMatrix::zeros(dofs, 1);
        f[dofs - 2 + tip] = 1.0;
        Some(k.clone().cholesky()?.solve(&f).iter().copied().collect())
    };
    Some(PlaneModes {
        length,
        omega,
        shapes,
        gamma,
        lambda,
        unit_force: static_under(0)?,
        unit_moment: static_under(1)?,
    })
}

/// The `count` lowest eigenpairs `(omega, phi)` of `K phi = omega^2 M phi`, lowest
/// first, each `phi` mass-normalised (`phi^T M phi = 1`); `None` when `M` is not positive
/// definite or a frequency is not positive.
fn lowest_modes(k: &DMatrix<f64>, m: &DMatrix<f64>, count: usize) -> Option<Vec<(f64, DVector<f64>)>> {
    // K x = w^2 M x with M = L L^T: the symmetric L^-1 K L^-T has the same eigenvalues.
    let l = m.clone().cholesky()?.l();
    let y = l.solve_lower_triangular(k)?;
    let c = l.solve_lower_triangular(&y.transpose())?;
    let eig = ((&c + c.transpose()) * 0.5).symmetric_eigen();
    let mut order: Vec<usize> = (0..eig.eigenvalues.len()).collect();
    order.sort_by(|a, b| eig.eigenvalues[*a].total_cmp(&eig.eigenvalues[*b]));
    let lt = l.transpose();
    let mut modes = Vec::with_capacity(count);
    for &i in order.iter().take(count) {
        let value = eig.eigenvalues[i];
        if value.is_nan() || value <= 0.0 {
            return None;
        }
        // x = L^-T z is M-normalised when z is unit.
        let phi = lt.solve_upper_triangular(&eig.eigenvectors.column(i).into_owned())?;
        modes.push((value.sqrt(), phi));
    }
    Some(modes)
}

/// The lowest stretch modes of a clamped-free rod, mass-normalised, with what a
/// base-force observer needs of them ([`crate::dynamics::ModalObserver`]): the axial
/// motion `u_tt rho A = (EA u')'`, by linear elements (each element's `EA` at its centre,
/// the mass consistent).
#[derive(Clone, Debug)]
pub struct AxialModes {
    /// Circular frequencies, rad/s, lowest first.
    pub omega: Vec<f64>,
    /// Each mode's axial displacement at the free nodes (`ELEMENTS` values).
    pub shapes: Vec<Vec<f64>>,
    /// `Gamma_k = int rho A phi_k ds` (the mode's share of the base's axial force).
    pub gamma: Vec<f64>,
}

/// The `count` lowest stretch modes of the moving rod (its stretch stiffness the rod
/// file's `stretch`, else its circular section's), with mass `rho` per length; `None` for
/// a rod that does not stretch (or without positive stiffness).
pub fn axial_modes(rod: &Rod, rho: f64, count: usize) -> Option<AxialModes> {
    let h = rod.length / ELEMENTS as f64;
    let mut k = DMatrix::<f64>::zeros(ELEMENTS, ELEMENTS);
    let mut m = DMatrix::<f64>::zeros(ELEMENTS, ELEMENTS);
    for e in 0..ELEMENTS {
        let compliance = crate::dynamics::shear_compliance(rod, (e as f64 + 0.5) * h, 0);
        if !(compliance > 0.0 && compliance.is_finite()) {
            return None;
        }
        let (c, d) = (1.0 / (compliance * h), rho * h / 6.0);
        for (a, b, sign, mass) in [(0, 0, 1.0, 2.0), (0, 1, -1.0, 1.0), (1, 0, -1.0, 1.0), (1, 1, 1.0, 2.0)] {
            // Global dof of node e + a, minus the clamped node 0.
            if let (Some(ga), Some(gb)) = ((e + a).checked_sub(1), (e + b).checked_sub(1)) {
                k[(ga, gb)] += sign * c;
                m[(ga, gb)] += mass * d;
            }
        }
    }
    let translation = DMatrix::from_element(ELEMENTS, 1, 1.0);
    let (mut omega, mut shapes, mut gamma) = (vec![], vec![], vec![]);
    for (w, phi) in lowest_modes(&k, &m, count)? {
        omega.push(w);
        gamma.push(translation.dot(&(&m * &phi)));
        shapes.push(phi.iter().copied().collect());
    }
    Some(AxialModes { omega, shapes, gamma })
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
    fn modes_are_the_closed_form_beam_s_and_their_sums_complete() {
        let rod = Rod::uniform(1.0, [1.0; 3]).unwrap();
        let modes = bending_modes(&rod, 0.1, 1, 6).unwrap();
        for (k, beta) in [1.875_104_07, 4.694_091_13, 7.854_757_44].into_iter().enumerate() {
            let want = beta * beta * 10f64.sqrt();
            assert!(
                (modes.omega[k] / want - 1.0).abs() < 1e-6,
                "mode {k}: {}",
                modes.omega[k]
            );
        }
        // Mode 1 of the clamped-free beam: phi(L)^2 rho A L = 4 (the closed form's tip value 2).
        let (tip, _) = PlaneModes::tip(&modes.shapes[0]);
        assert!((tip * tip * 0.1 - 4.0).abs() < 1e-6, "{tip}");
        // Static tip deflection under a unit force: L^3 / 3 EI; its modal sum converges to it.
        let (w, _) = PlaneModes::tip(&modes.unit_force);
        assert!((w - 1.0 / 3.0).abs() < 1e-9);
        let sum: f64 = (0..6)
            .map(|k| PlaneModes::tip(&modes.shapes[k]).0.powi(2) / modes.omega[k].powi(2))
            .sum();
        assert!((sum / w - 1.0).abs() < 2e-3, "{sum}");
        // Over all the discrete modes, sum_k Gamma_k phi_k(L) = 1 and sum_k Lambda_k
        // phi_k(L) = L (a tip force's resultant and moment: sum_k phi_k phi_k^T M = I).
        let all = bending_modes(&rod, 0.1, 1, 2 * ELEMENTS).unwrap();
        let tips = all.shapes.iter().map(|v| PlaneModes::tip(v).0);
        let g: f64 = all.gamma.iter().zip(tips.clone()).map(|(g, t)| g * t).sum();
        let l: f64 = all.lambda.iter().zip(tips).map(|(l, t)| l * t).sum();
        assert!((g - 1.0).abs() < 1e-9 && (l - 1.0).abs() < 1e-9, "{g} {l}");
        // w = L s^2 / 2 - s^3 / 6, w' = L s - s^2 / 2 under the unit tip force.
        let (w, slope) = modes.at(&modes.unit_force, 0.5);
        assert!(
            (w - (0.25 / 2.0 - 0.125 / 6.0)).abs() < 1e-9 && (slope - 0.375).abs() < 1e-9,
            "{w} {slope}"
        );
    }

    /// The continuous uniform Timoshenko cantilever's boundary determinant at circular
    /// frequency `w`: `(w, psi, V, M)' = (psi + V / GA, M / EI, -rho A w^2 w, -V - rho I
    /// w^2 psi)` from the clamp (`w = psi = 0`) by RK4, the free end's `V = M = 0`.
    fn timoshenko_determinant(w: f64, ei: f64, ga: f64, rho: f64, rho_i: f64) -> f64 {
        let rate = |y: [f64; 4]| {
            [
                y[1] + y[2] / ga,
                y[3] / ei,
                -rho * w * w * y[0],
                -y[2] - rho_i * w * w * y[1],
            ]
        };
        let end = |start: [f64; 4]| {
            let (steps, mut y) = (4000, start);
            let h = 1.0 / steps as f64;
            let at = |y: [f64; 4], k: [f64; 4], c: f64| std::array::from_fn(|i| y[i] + c * k[i]);
            for _ in 0..steps {
                let k1 = rate(y);
                let k2 = rate(at(y, k1, 0.5 * h));
                let k3 = rate(at(y, k2, 0.5 * h));
                let k4 = rate(at(y, k3, h));
                y = std::array::from_fn(|i| y[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]));
            }
            y
        };
        let (a, b) = (end([0.0, 0.0, 1.0, 0.0]), end([0.0, 0.0, 0.0, 1.0]));
        a[2] * b[3] - a[3] * b[2]
    }

    /// The stretch modes of a uniform rod against the clamped-free bar's closed form,
    /// `omega_k = (2 k - 1) pi / (2 L) sqrt(EA / rho A)` (`EA` from the section: the
    /// bending stiffness's Young's modulus), and their masses' share: `sum_k Gamma_k
    /// phi_k(L)` tends to 1 (a tip force's base force is all inertia at first).
    #[test]
    fn a_uniform_rod_s_stretch_modes_are_the_bar_s() {
        let rod = Rod::from_toml_str(
            "length = 0.8\n[stiffness]\ntwist = 0.7\nbend_y = 1.0\nbend_z = 1.0\n[section]\nradius = 0.02\n\
             [dynamics]\ndamping = 1.0\nlinear_density = 0.1\n",
        )
        .unwrap();
        let rho = 0.1;
        let modes = axial_modes(&rod, rho, 4).expect("the rod stretches");
        let r: f64 = 0.02;
        let ea = 1.0 / (std::f64::consts::PI * r.powi(4) / 4.0) * std::f64::consts::PI * r * r;
        for (k, w) in modes.omega.iter().enumerate() {
            let exact = (2 * k + 1) as f64 * std::f64::consts::PI / (2.0 * 0.8) * (ea / rho).sqrt();
            let error = (w / exact - 1.0).abs();
            // Linear elements with consistent masses: about (beta h)^2 / 24 high.
            assert!(error < 2e-3, "mode {}: {w} against {exact} ({error:.1e})", k + 1);
            assert!(w / exact > 1.0, "mode {} not above the exact one", k + 1);
        }
        let share: f64 = (0..4)
            .map(|k| modes.gamma[k] * modes.shapes[k][modes.shapes[k].len() - 1])
            .sum();
        assert!((0.85..1.0).contains(&share), "{share}");
        // A rod without a section or a stretch stiffness does not stretch.
        let stiff = Rod::from_toml_str("length = 1.0\n[stiffness]\ntwist = 1.0\nbend_y = 1.0\nbend_z = 1.0\n").unwrap();
        assert!(axial_modes(&stiff, rho, 4).is_none());
    }

    #[test]
    fn a_rod_that_shears_has_the_continuous_timoshenko_rod_s_modes() {
        // The moving test rod: 1 m, EI = 1, rho A = 0.1, radius 2 cm (GA and rho I from it).
        let rod = Rod::from_toml_str(
            "length = 1.0\n[stiffness]\ntwist = 0.6666666666666666\nbend_y = 1.0\nbend_z = 1.0\n\
             [section]\nradius = 0.02\n[dynamics]\ndamping = 1.1\nlinear_density = 0.1\n",
        )
        .unwrap();
        let ga = 1.0 / crate::dynamics::shear_compliance(&rod, 0.5, 2);
        let rho_i = rod.rotary_inertia().unwrap()[1];
        let modes = bending_modes(&rod, 0.1, 1, 8).unwrap();
        let euler = bending_modes(&Rod::uniform(1.0, [1.0; 3]).unwrap(), 0.1, 1, 8).unwrap();
        // The roots of the determinant, bracketed on a 0.2% grid.
        let det = |w: f64| timoshenko_determinant(w, 1.0, ga, 0.1, rho_i);
        let mut roots = vec![];
        let mut w = 5.0;
        while roots.len() < 8 {
            let next = w * 1.002;
            if det(w).signum() != det(next).signum() {
                let (mut lo, mut hi) = (w, next);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if det(lo).signum() == det(mid).signum() {
                        lo = mid
                    } else {
                        hi = mid
                    }
                }
                roots.push(0.5 * (lo + hi));
            }
            w = next;
        }
        for (k, &want) in roots.iter().enumerate() {
            let got = modes.omega[k];
            eprintln!(
                "mode {}: {got:.4} rad/s, continuous {want:.4} ({:+.2e}); Euler-Bernoulli {:+.2}%",
                k + 1,
                got / want - 1.0,
                100.0 * (want / euler.omega[k] - 1.0)
            );
            // Measured 2026-12-24: 3.9e-8 (mode 1) to 7.7e-4 (mode 8), the FE above.
            assert!((got / want - 1.0).abs() < 1.5e-3, "mode {}: {got} vs {want}", k + 1);
        }
        // The shear lowers mode 8 by a tenth: this is not the Euler-Bernoulli rod.
        assert!(roots[7] < 0.92 * euler.omega[7]);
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
