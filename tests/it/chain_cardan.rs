//! `chain-cardan`: a chain of Cardan (gimbal) joints `Rx Ry Rz` with a torsion
//! spring per axis, balanced stage by stage in closed form (docs/MODEL.md). Checked
//! independently of the kernel: the stage axes are taken by finite differences of
//! `R_J(theta)` built here with nalgebra, the moments by direct sums over the links,
//! and every stage of every joint must balance its spring to round-off.

use crate::common;

use glam::{DMat3, DVec3};
use nalgebra::{Matrix3, Rotation3, Vector3};
use rodshape::identify::{self, IdentifySettings, JointBalance, ShapeSample, joint_angles};
use rodshape::{BaseWrench, Profile, Rod, RodShape, Scheme};

use common::shape;

fn m3(a: DMat3) -> Matrix3<f64> {
    Matrix3::from_column_slice(&a.to_cols_array())
}

fn v3(a: DVec3) -> Vector3<f64> {
    Vector3::new(a.x, a.y, a.z)
}

/// `R_J(theta) = Rx Ry Rz`, from nalgebra's axis-angle rotations.
fn r_j(t: Vector3<f64>) -> Matrix3<f64> {
    let r = |axis: Vector3<f64>, a: f64| *Rotation3::from_axis_angle(&nalgebra::Unit::new_normalize(axis), a).matrix();
    r(Vector3::x(), t.x) * r(Vector3::y(), t.y) * r(Vector3::z(), t.z)
}

/// The stage axes in the parent frame: column j is `vee(dR/dtheta_j R^T)`, the
/// angular velocity of the child per unit rate of stage j (central differences).
fn axes_by_finite_differences(t: Vector3<f64>) -> Matrix3<f64> {
    let h = 1e-6;
    let r = r_j(t);
    let mut a = Matrix3::zeros();
    for j in 0..3 {
        let mut e = Vector3::zeros();
        e[j] = h;
        let d = (r_j(t + e) - r_j(t - e)) / (2.0 * h) * r.transpose();
        // d is skew-symmetric to O(h^2); take its axial vector.
        let w = Vector3::new(d[(2, 1)] - d[(1, 2)], d[(0, 2)] - d[(2, 0)], d[(1, 0)] - d[(0, 1)]) * 0.5;
        a.set_column(j, &w);
    }
    a
}

/// Largest relative stage imbalance `|k_d,j (theta_j - hat_j) - a_j . b| / |b|` over
/// every joint of a chain shape, the axes by finite differences, the moment at each
/// joint summed directly from the base wrench and every inboard link's weight.
fn worst_stage_imbalance(rod: &Rod, w: &BaseWrench, s: &RodShape, finite_differences: bool) -> f64 {
    let n = s.segments();
    let l = rod.length / n as f64;
    let weight = v3(rod.active_gravity().unwrap_or(DVec3::ZERO)) * l;
    let mut worst: f64 = 0.0;
    for i in 0..n {
        let p_i = v3(s.positions[i]);
        let centres = (0..i).map(|j| (v3(s.positions[j]) + v3(s.positions[j + 1])) / 2.0);
        let m_out = centres.fold(v3(w.moment), |m, c| m - c.cross(&weight));
        let n_out = v3(w.force) - weight * i as f64;
        let tau = m_out - p_i.cross(&n_out);
        let parent = m3(s.rotations[i]);
        let b = parent.transpose() * tau;
        let relative = parent.transpose() * m3(s.rotations[i + 1]);
        let rel = DMat3::from_cols_slice(relative.as_slice());
        let theta = v3(joint_angles(&rel));
        let a = if finite_differences {
            axes_by_finite_differences(theta)
        } else {
            let [a, b, c] = identify::cardan_axes(DVec3::new(theta.x, theta.y, theta.z)).map(v3);
            Matrix3::from_columns(&[a, b, c])
        };
        let kd = v3(rod.stiffness_at(i as f64 * l)) / l;
        let hat = v3(rod.intrinsic_at(i as f64 * l)) * l;
        let stage = kd.component_mul(&(theta - hat)) - a.transpose() * b;
        worst = worst.max(stage.norm() / b.norm().max(1e-300));
    }
    worst
}

#[test]
fn every_stage_of_every_joint_balances_its_spring_to_round_off() {
    let cases = [
        ("anisotropic", common::anisotropic_rod(), common::wrench_3d()),
        (
            "heavy",
            common::heavy_rod(),
            BaseWrench::from_array([0.5, 1.0, 2.0, 0.1, -0.2, 0.3]),
        ),
        ("intrinsic", common::curved_rod(), common::wrench_3d()),
        ("tapered", common::tapered_rod(), common::wrench_3d()),
        // Joints of two radians and near theta_n = -pi/2 (n = 1: theta = (2.14, -1.49, ..)),
        // inside the range where joint_angles reads the angles back (|theta_n| < pi/2).
        (
            "large",
            Rod::uniform(1.0, [0.7, 1.0, 1.5]).unwrap(),
            BaseWrench::from_array([0.0, 0.5, -0.3, 1.5, 1.2, -1.0]),
        ),
    ];
    for (case, rod, w) in cases {
        for n in [1, 2, 4, 32] {
            let s = shape(&rod, Scheme::ChainCardan, n, &w);
            let worst = worst_stage_imbalance(&rod, &w, &s, true);
            let closed = worst_stage_imbalance(&rod, &w, &s, false);
            eprintln!(
                "{case:12} n {n:3}: worst stage imbalance {worst:.1e} (finite-difference axes), {closed:.1e} (closed-form axes)"
            );
            // Central differences of R_J with h = 1e-6: O(h^2) = 1e-12 plus round-off / h.
            assert!(worst < 1e-8, "{case} n = {n}: {worst:e}");
            assert!(closed < 1e-13, "{case} n = {n}: {closed:e}");
        }
    }
}

#[test]
fn the_kernel_axes_are_the_finite_difference_axes() {
    for t in [
        Vector3::new(0.3, -1.1, 2.0),
        Vector3::new(1e-3, 1.5, -0.2),
        Vector3::new(-2.5, 0.7, -0.2),
    ] {
        let fd = axes_by_finite_differences(t);
        let closed = identify::cardan_axes(DVec3::new(t.x, t.y, t.z));
        for (j, axis) in closed.iter().enumerate() {
            let d = (fd.column(j) - v3(*axis)).norm();
            assert!(d < 1e-9, "axis {j} at {t:?}: {d:e}");
        }
        // Not orthogonal: a_t . a_b = sin theta_n.
        assert!((fd.column(0).dot(&fd.column(2)) - t.y.sin()).abs() < 1e-9);
    }
}

#[test]
fn a_single_cardan_joint_is_the_stage_by_stage_solution_and_differs_from_eq_22() {
    // One link: the joint's moment is m_b (p = 0), its parent frame the identity.
    let rod = Rod::uniform(1.0, [0.7, 1.0, 1.5]).unwrap();
    let w = BaseWrench::from_array([0.0, 0.0, 0.0, 0.4, -0.9, 1.1]);
    let c = shape(&rod, Scheme::ChainCardan, 1, &w);
    let e = shape(&rod, Scheme::ChainExact, 1, &w);
    let theta = joint_angles(&c.rotations[1]);
    // Solved by hand, one angle after another.
    let k = rod.stiffness_at(0.0);
    let t = w.moment.x / k.x;
    let n = (t.cos() * w.moment.y + t.sin() * w.moment.z) / k.y;
    let b = (n.sin() * w.moment.x - t.sin() * n.cos() * w.moment.y + t.cos() * n.cos() * w.moment.z) / k.z;
    assert!((theta - DVec3::new(t, n, b)).length() < 1e-15, "{theta}");
    // eq. 22 (A diag(k) theta = tau) is another balance: the two joints differ at O(theta^2).
    let theta_e = joint_angles(&e.rotations[1]);
    let d = (theta - theta_e).length();
    assert!(d > 0.05, "chain-cardan and chain-exact agree to {d:e}");
}

#[test]
fn cardan_identification_recovers_the_joint_springs_exactly() {
    // k_j = (a_j . F^T tau) / theta_j inverts chain-cardan exactly; eq. 34's inverse does not.
    let rod = common::anisotropic_rod()
        .with_stiffness(
            Profile::Stations(vec![1.4, 0.7]),
            Profile::Stations(vec![2.0, 0.5]),
            Profile::Uniform(1.5),
        )
        .unwrap();
    let n = 16;
    let wrenches = [
        [0.0, 2.0, 0.5, 0.1, 0.3, 0.0],
        [0.3, -1.0, 1.5, -0.4, 0.2, 0.5],
        [-0.2, 0.5, -1.0, 0.6, -0.3, 0.2],
    ];
    let samples: Vec<ShapeSample> = wrenches
        .iter()
        .map(|a| {
            let w = BaseWrench::from_array(*a);
            ShapeSample {
                wrench: w,
                shape: shape(&rod, Scheme::ChainCardan, n, &w),
                weight: 1.0,
            }
        })
        .collect();
    let settings = IdentifySettings::default();
    let cardan = identify::joints_with(&rod, &samples, &settings, JointBalance::Cardan).unwrap();
    let eq34 = identify::joints_with(&rod, &samples, &settings, JointBalance::Eq34).unwrap();
    let (mut worst_cardan, mut worst_eq34): (f64, f64) = (0.0, 0.0);
    for (jc, je) in cardan.iter().zip(&eq34) {
        let want = rod.stiffness_at(jc.arc_length);
        for c in 0..3 {
            let rel = |e: &identify::StiffnessEstimate| (e.value().unwrap() / want[c] - 1.0).abs();
            worst_cardan = worst_cardan.max(rel(&jc.stiffness[c]));
            worst_eq34 = worst_eq34.max(rel(&je.stiffness[c]));
        }
    }
    eprintln!("cardan identification: worst relative error {worst_cardan:.1e}; eq. 34's inverse {worst_eq34:.1e}");
    assert!(worst_cardan < 1e-10, "{worst_cardan:e}");
    assert!(worst_eq34 > 1e-4, "{worst_eq34:e}");
}
