//! `chain` is the paper's serial chain to round-off, and `chain-exact`'s shapes
//! satisfy the exact joint balance of eq. 22. Both checked by independent,
//! literal implementations written here with nalgebra.

use crate::common;

use glam::DVec3;
use nalgebra::{Matrix3, Rotation3, Vector3};
use rodshape::{BaseWrench, Rod, RodShape, Scheme};

fn v(a: DVec3) -> Vector3<f64> {
    Vector3::new(a.x, a.y, a.z)
}

fn rot(axis: Vector3<f64>, angle: f64) -> Matrix3<f64> {
    *Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), angle).matrix()
}

/// Paper eqs. 20-23 with eq. 34, written out: joint i at p_{i-1},
/// theta_i = diag(k_d,i)^-1 F_{i-1}^T tau_i (+ l theta_hat), k_d = k / l,
/// tau_i the moment about p_{i-1} of everything outboard: the base wrench minus
/// each inboard link's weight (at its centre), summed directly (O(n^2)).
fn paper_chain(rod: &Rod, w: &BaseWrench, n: usize) -> (Vec<Vector3<f64>>, Vec<Matrix3<f64>>) {
    let l = rod.length / n as f64;
    let weight = v(rod.active_gravity().unwrap_or(DVec3::ZERO)) * l;
    let (fb, mb) = (v(w.force), v(w.moment));
    let mut p = vec![Vector3::zeros()];
    let mut f = vec![Matrix3::identity()];
    for i in 1..=n {
        let (p_prev, f_prev) = (p[i - 1], f[i - 1]);
        let inboard = i - 1; // links 1..i-1 lie between the base and joint i
        let centres: Vec<Vector3<f64>> = (1..=inboard).map(|j| (p[j - 1] + p[j]) / 2.0).collect();
        let n_out = fb - weight * inboard as f64;
        let m_out_p0 = centres.iter().fold(mb, |m, c| m - c.cross(&weight));
        let tau = m_out_p0 + (-p_prev).cross(&n_out);
        let s = (i - 1) as f64 * l;
        let kd = v(rod.stiffness_at(s)) / l;
        let local = f_prev.transpose() * tau;
        let theta = Vector3::new(local.x / kd.x, local.y / kd.y, local.z / kd.z) + v(rod.intrinsic_at(s)) * l;
        let rj = rot(Vector3::x(), theta.x) * rot(Vector3::y(), theta.y) * rot(Vector3::z(), theta.z);
        let fi = f_prev * rj;
        p.push(p_prev + fi * Vector3::x() * l);
        f.push(fi);
    }
    (p, f)
}

fn max_difference(shape: &RodShape, p: &[Vector3<f64>], f: &[Matrix3<f64>]) -> f64 {
    let mut worst: f64 = 0.0;
    for i in 0..p.len() {
        worst = worst.max((v(shape.positions[i]) - p[i]).amax());
        let r = shape.rotations[i];
        let g = Matrix3::from_column_slice(&r.to_cols_array());
        worst = worst.max((g - f[i]).amax());
    }
    worst
}

#[test]
fn chain_matches_the_paper_to_round_off() {
    let w = common::wrench_3d();
    let heavy_w = BaseWrench::from_array([0.5, 1.0, 2.0, 0.1, -0.2, 0.3]);
    let cases = [
        ("anisotropic", common::anisotropic_rod(), w),
        ("gravity", common::heavy_rod(), heavy_w),
        ("intrinsic", common::curved_rod(), w),
        ("tapered", common::tapered_rod(), w),
    ];
    for (case, rod, w) in cases {
        for n in [1, 7, 64] {
            let (p, f) = paper_chain(&rod, &w, n);
            let d = max_difference(&common::shape(&rod, Scheme::Chain, n, &w), &p, &f);
            assert!(d < 1e-13, "{case}, n = {n}: differs from the paper's chain by {d:e}");
        }
    }
}

/// Euler angles of R = Rx(t) Ry(n) Rz(b).
fn euler_xyz(r: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(
        (-r[(1, 2)]).atan2(r[(2, 2)]),
        r[(0, 2)].asin(),
        (-r[(0, 1)]).atan2(r[(0, 0)]),
    )
}

#[test]
fn chain_exact_satisfies_the_exact_joint_balance() {
    // Recover theta_i from consecutive frames and check eq. 22 with the joint
    // axes of eqs. 24-26: A_i diag(k_d) theta_i = tau_i.
    for (rod, w) in [
        (common::anisotropic_rod(), common::wrench_3d()),
        (
            common::anisotropic_rod(),
            BaseWrench::from_array([1.0, -4.0, 3.0, 0.5, 1.0, -2.0]),
        ),
        (
            common::heavy_rod(),
            BaseWrench::from_array([0.5, 1.0, 2.0, 0.1, -0.2, 0.3]),
        ),
    ] {
        let n = 16;
        let l = rod.length / n as f64;
        let mut est = rodshape::Estimator::new(&rod, Scheme::ChainExact, n).unwrap();
        let mut shape = est.new_shape();
        est.estimate(&w, &mut shape).unwrap();
        assert!(est.diagnostics().corrector_converged(), "{:?}", est.diagnostics());
        let p: Vec<Vector3<f64>> = shape.positions.iter().map(|x| v(*x)).collect();
        let f: Vec<Matrix3<f64>> = shape
            .rotations
            .iter()
            .map(|r| Matrix3::from_column_slice(&r.to_cols_array()))
            .collect();
        let weight = v(rod.active_gravity().unwrap_or(DVec3::ZERO)) * l;
        let mut worst: f64 = 0.0;
        for i in 1..=n {
            let theta = euler_xyz(&(f[i - 1].transpose() * f[i]));
            let a_t = f[i - 1] * Vector3::x();
            let a_n = f[i - 1] * rot(Vector3::x(), theta.x) * Vector3::y();
            let a_b = f[i - 1] * rot(Vector3::x(), theta.x) * rot(Vector3::y(), theta.y) * Vector3::z();
            let a = Matrix3::from_columns(&[a_t, a_n, a_b]);
            let kd = v(rod.stiffness_at((i - 1) as f64 * l)) / l;
            let lhs = a * kd.component_mul(&theta);
            let inboard = i - 1;
            let n_out = v(w.force) - weight * inboard as f64;
            let m_p0 = (1..=inboard).fold(v(w.moment), |m, j| m - ((p[j - 1] + p[j]) / 2.0).cross(&weight));
            let tau = m_p0 - p[i - 1].cross(&n_out);
            worst = worst.max((lhs - tau).norm() / tau.norm());
        }
        // The independent residual agrees with the one the estimator reports.
        let reported = est.diagnostics().max_joint_residual;
        assert!(
            worst < rodshape::estimator::CORRECTOR_TOLERANCE,
            "eq. 22 residual {worst:e}"
        );
        assert!(
            worst < 10.0 * reported + 1e-13,
            "eq. 22 residual {worst:e}, reported {reported:e}"
        );
    }
}
