//! Hard cases, near-buckling family: axial compression around and beyond the
//! Euler load with a tiny lateral moment. The result is finite and continuous in
//! the wrench, and its sensitivity d tip / d wrench (central finite differences)
//! is reported and checked against the linearised rod: for `f_b = -P e_x`,
//! `m_b = m e_z`, `y'' = (m - P y) / EI`, so `y(L) = m (1 - cos(w L)) / P`,
//! `w = sqrt(P / EI)`; under tension (`f_b = +P e_x`) `y(L) = m (cosh(w L) - 1) / P`.
//!
//! What the measurements show: the base-wrench-to-shape map is an initial value
//! problem, so it is not singular at the Euler load (the tip-load-to-shape map is);
//! its sensitivity to the base moment there is 4 L^2 / (pi^2 EI). It is under
//! *tension* that the map amplifies: by cosh(sqrt(P/EI) L) / P (docs/limits.md).

use std::f64::consts::PI;

use glam::DVec3;
use rodshape::{BaseWrench, Estimator, Rod, Scheme};

const N: usize = 256;

fn tip(est: &mut Estimator, a: [f64; 6]) -> DVec3 {
    let mut s = est.new_shape();
    est.estimate(&BaseWrench::from_array(a), &mut s).unwrap();
    assert!(s.is_finite(), "{a:?}");
    s.tip()
}

/// d tip / d wrench by central differences, step `h` per component: 3 x 6, column j
/// is d tip / d w_j.
fn jacobian(est: &mut Estimator, a: [f64; 6], h: f64) -> [DVec3; 6] {
    std::array::from_fn(|j| {
        let (mut up, mut down) = (a, a);
        up[j] += h;
        down[j] -= h;
        (tip(est, up) - tip(est, down)) / (2.0 * h)
    })
}

fn euler_load(k: f64, length: f64) -> f64 {
    PI * PI * k / (4.0 * length * length)
}

#[test]
fn compression_through_the_euler_load_is_finite_smooth_and_as_sensitive_as_linear_theory_says() {
    let rod = Rod::uniform(1.0, [1.0, 1.0, 1.0]).unwrap();
    let pe = euler_load(1.0, 1.0);
    let m = 1e-6;
    eprintln!("P/P_E   dy/dm_z (FD)   linear theory   |J| (max column)");
    for scheme in [Scheme::Rk4, Scheme::ChainMid] {
        let mut est = Estimator::new(&rod, scheme, if scheme == Scheme::Rk4 { N } else { 4 * N }).unwrap();
        for ratio in [0.5, 0.9, 0.99, 0.999, 1.0, 1.001, 1.01, 1.1, 2.0, 4.0, 10.0] {
            let p = ratio * pe;
            let a = [-p, 0.0, 0.0, 0.0, 0.0, m];
            let j = jacobian(&mut est, a, 1e-7);
            let w = p.sqrt();
            let want = (1.0 - w.cos()) / p;
            let got = j[5].y;
            let big = j.iter().map(|c| c.length()).fold(0.0, f64::max);
            eprintln!("{scheme} {ratio:>6}  {got:.6e}  {want:.6e}  {big:.3e}");
            // At P = 4 P_E, 1 - cos(wL) = 2: the tip is most sensitive there (0.203 m/(N·m)).
            let tol = if scheme == Scheme::Rk4 { 1e-6 } else { 1e-4 };
            assert!(
                (got - want).abs() <= tol * want.abs().max(1e-3),
                "{scheme} P/P_E = {ratio}: {got:e} vs {want:e}"
            );
            assert!(j.iter().all(|c| c.is_finite()));
        }
    }
}

#[test]
fn the_shape_is_continuous_in_the_wrench_across_the_euler_load() {
    // A sweep of P from 0.5 to 3 P_E in small steps, with a lateral moment large
    // enough to bend the rod visibly: no jump between neighbours larger than the
    // local derivative allows (the map is smooth, not only finite).
    let rod = Rod::uniform(1.0, [1.0, 1.0, 1.0]).unwrap();
    let pe = euler_load(1.0, 1.0);
    for scheme in Scheme::ALL {
        let n = if scheme.order() == 4 { N } else { 4 * N };
        let mut est = Estimator::new(&rod, scheme, n).unwrap();
        for m in [1e-9, 1e-3, 0.3] {
            let steps = 500;
            let dp = 2.5 * pe / steps as f64;
            let mut previous = tip(&mut est, [-0.5 * pe, 0.0, 0.0, 0.0, 0.0, m]);
            let mut worst: f64 = 0.0;
            for i in 1..=steps {
                let p = 0.5 * pe + i as f64 * dp;
                let t = tip(&mut est, [-p, 0.0, 0.0, 0.0, 0.0, m]);
                worst = worst.max((t - previous).length() / dp);
                previous = t;
            }
            // |d tip / d P| stays of the order of the deflection per unit load.
            assert!(worst < 1.0 + 10.0 * m, "{scheme} m = {m}: |d tip/dP| up to {worst:e}");
        }
    }
}

#[test]
fn tension_amplifies_base_moment_errors_exponentially() {
    // The measured limit: under tension P the tip moves by (cosh(sqrt(P/EI) L) - 1) / P
    // per N·m of base moment. Measured with rk4 (steps resolving sqrt(P/EI)).
    let rod = Rod::uniform(1.0, [1.0, 1.0, 1.0]).unwrap();
    let mut est = Estimator::new(&rod, Scheme::Rk4, 1024).unwrap();
    eprintln!("P L^2/EI   dy/dm_z (FD)   (cosh(wL)-1)/P");
    let mut boundary = None;
    for p in [1.0f64, 10.0, 50.0, 100.0, 150.0, 200.0, 300.0, 400.0] {
        let w = p.sqrt();
        let want = (w.cosh() - 1.0) / p;
        // Tiny moment and step: stay in the linear regime even at e^20.
        let m = 1e-12;
        let j = jacobian(&mut est, [p, 0.0, 0.0, 0.0, 0.0, m], 1e-13);
        let got = j[5].y;
        eprintln!("{p:>8}  {got:.4e}  {want:.4e}");
        assert!((got - want).abs() < 1e-3 * want, "P = {p}: {got:e} vs {want:e}");
        if boundary.is_none() && got > 1e3 {
            boundary = Some(p);
        }
    }
    // 1e3 m per N·m (a 1 mN·m sensor error moves the tip by a metre) is crossed
    // between P L^2 / EI = 150 and 200.
    assert_eq!(boundary, Some(200.0));
}
