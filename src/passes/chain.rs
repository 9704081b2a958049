//! The serial chains: rigid links joined by elastic joints (paper eqs. 20-23 with
//! eq. 34), their joints solved by eq. 34 (`chain`), exactly by a guarded Newton
//! corrector (`chain-exact`), exactly in closed form for Cardan joints (`chain-cardan`),
//! or placed at the link middles as rotation vectors (`chain-mid`). Portable only: the
//! chains have no fused build.

use glam::DVec3;

use super::{Load, Points, centreline_rate, pass_segment, section};
use crate::discrete::law::Law;
use crate::discrete::{CORRECTOR_HALVINGS, CORRECTOR_STEPS};
use crate::number::{Mat, Real, Vector};

/// Joint rotation `R_J(theta) = Rx(theta_t) Ry(theta_n) Rz(theta_b)` (paper eq. 23),
/// multiplied out.
#[inline(always)]
pub(crate) fn joint_rotation<V: Vector>(theta: V) -> Mat<V> {
    let (t, n, b) = theta.xyz();
    joint_rotation_sc(t.sin_cos(), n.sin_cos(), b.sin_cos())
}

/// [`joint_rotation`] from the sines and cosines of its three angles.
#[inline(always)]
fn joint_rotation_sc<R: Real, V: Vector<R = R>>((st, ct): (R, R), (sn, cn): (R, R), (sb, cb): (R, R)) -> Mat<V> {
    Mat::from_cols(
        V::new(cn * cb, ct * sb + st * sn * cb, st * sb - ct * sn * cb),
        V::new(-(cn * sb), ct * cb - st * sn * sb, st * cb + ct * sn * sb),
        V::new(sn, -(st * cn), ct * cn),
    )
}

/// The rotation `exp([theta x])` by a rotation vector (Rodrigues' formula),
/// with its series near zero.
#[inline(always)]
pub(crate) fn exp_rotation<V: Vector>(theta: V) -> Mat<V> {
    let phi2 = theta.length_squared();
    let one = V::R::cst(1.0);
    let (a, b, c) = if phi2.value() < 1e-8 {
        // sin(phi)/phi, (1 - cos phi)/phi^2, cos phi to O(phi^4) (relative error < 1e-17).
        (
            one - phi2.scale(1.0 / 6.0),
            V::R::cst(0.5) - phi2.scale(1.0 / 24.0),
            one - phi2.scale(0.5),
        )
    } else {
        let phi = phi2.sqrt();
        let (s, c) = phi.sin_cos();
        (s * phi.recip(), (one - c) * phi2.recip(), c)
    };
    let (x, y, z) = theta.xyz();
    Mat::from_cols(
        V::new(c + b * x * x, b * x * y + a * z, b * x * z - a * y),
        V::new(b * x * y - a * z, c + b * y * y, b * y * z + a * x),
        V::new(b * x * z + a * y, b * y * z - a * x, c + b * z * z),
    )
}

/// `chain`: paper eqs. 20-23 with eq. 34. Joint i (0-based) sits at the start of
/// link i, at `p_i`; `theta_i = diag(k_d)^-1 F_i^T tau_i` with
/// `tau_i = (p0 - p_i) x f_b + m_b`; then `F_{i+1} = F_i R_J(theta_i)`,
/// `p_{i+1} = p_i + l F_{i+1} e_x`. With weight, `w` per link at its centre.
/// A rod that stretches or shears has the link `l F_{i+1} v` with
/// `v = e_x + C F_{i+1}^T n_i`, the internal force `n_i` at the joint.
#[inline(always)]
pub(crate) fn chain<V: Vector, L: Law<V>, O: Points<V> + ?Sized>(law: &L, load: &Load<V>, out: &mut O) {
    links(law, load, out, |_, theta, _| joint_rotation(theta));
}

/// The serial chain shared by [`chain`], [`chain_cardan`] and [`chain_exact`]: joint i at
/// the start of link i, `F_(i+1) = F_i joint(i, F_i^T tau_i)`, `p_(i+1) = p_i + l F_(i+1) v`.
/// `joint` maps a joint's index, eq. 34's angles and the backbone's local moment
/// ([`section`]: the local moment less the tendons') to its rotation (inlined: each
/// chain is its own monomorphised loop). The link is stretched by the backbone's force,
/// the tendons' pull (body axes) taken along the link.
#[inline(always)]
fn links<V: Vector, L: Law<V>, O: Points<V> + ?Sized>(
    law: &L,
    load: &Load<V>,
    out: &mut O,
    mut joint: impl FnMut(usize, V, V) -> Mat<V>,
) {
    let (f, mb) = (load.force, load.moment);
    let weight = law.weight().map(V::cst);
    let mut rot = Mat::identity();
    let mut p = V::cst(DVec3::ZERO);
    let (mut n, mut m) = (f, mb);
    for j in 0..load.segments {
        let tau = if weight.is_some() { m } else { mb - p.cross(f) };
        let nj = if weight.is_some() { n } else { f };
        let (theta, mu_b, pull) = section::<V, L, false>(law, j, rot.local(tau), rot.local(nj));
        rot = rot.mul_mat(&joint(j, theta, mu_b));
        // The tendons run along the link: their pull in the link's frame (a passive rod
        // skips the product, which no compiler may drop: `F 0` is NaN for a NaN F).
        let nj_b = if law.tendons().is_some() {
            nj - rot.mul_vec(pull)
        } else {
            nj
        };
        let d = centreline_rate::<V, L, false>(law, j, &rot, nj_b).scale(load.step);
        if let Some(w) = weight {
            pass_segment(&mut m, &mut n, d, w);
        }
        p += d;
        out.point(j + 1, &p, &rot);
    }
}

/// The exact joint balance of eq. 22 in the joint's parent frame:
/// `g(theta) = B(theta) diag(k_d) (theta - theta_hat) - b`, with the joint axes
/// `B = [e_x, Rx(t) e_y, Rx(t) Ry(n) e_z]` (eqs. 24-26 without the parent frame)
/// and `b = F^T tau`. Returns g and its Jacobian.
#[inline(always)]
fn joint_balance<V: Vector>(theta: V, kd: V, hat: V, b: V) -> (V, Mat<V>) {
    let (t, n, _) = theta.xyz();
    let (st, ct) = t.sin_cos();
    let (sn, cn) = n.sin_cos();
    let (ux, uy, uz) = kd.mul_elem(theta - hat).xyz();
    let (kx, ky, kz) = kd.xyz();
    let z = V::R::cst(0.0);
    let a_n = V::new(z, ct, st);
    let a_b = V::new(sn, -(st * cn), ct * cn);
    let g = V::new(ux, z, z) + a_n * uy + a_b * uz - b;
    let da_n_dt = V::new(z, -st, ct);
    let da_b_dt = V::new(z, -(ct * cn), -(st * cn));
    let da_b_dn = V::new(cn, st * sn, -(ct * sn));
    let jac = Mat::from_cols(
        V::new(kx, z, z) + da_n_dt * uy + da_b_dt * uz,
        a_n * ky + da_b_dn * uz,
        a_b * kz,
    );
    (g, jac)
}

/// Solves the exact joint balance by [`CORRECTOR_STEPS`] Newton steps from
/// eq. 34's `theta0 = hat + kinv b`. Returns the angles and the relative residual
/// `|g| / |b|`.
///
/// The steps are guarded: a step is taken only if it lowers `|g|`, else it is
/// halved (up to [`CORRECTOR_HALVINGS`] times) and the corrector stops when no
/// halving helps. Near the Euler joint's singularity (theta_n = +-pi/2, where the
/// joint axes e_x and a_b align) and for joints turning more than about a radian,
/// a plain Newton step can throw the angles far away (measured: residuals from 1e-2
/// to 1e3 and a tip that jumps across the rod, tests/it/hard_large_deformation.rs);
/// with the guard the result is never worse than eq. 34's, and the residual says how
/// far from the exact balance it is. Where the Jacobian is singular the step is skipped.
/// Each step is accepted or refused on the value of the residual, so a jet's derivative
/// is that of the iterate the plain corrector returns.
#[inline(always)]
pub(crate) fn exact_joint<V: Vector>(kinv: V, hat: V, b: V) -> (V, f64) {
    exact_joint_steps::<V, CORRECTOR_STEPS>(kinv, hat, b)
}

#[inline(always)]
fn exact_joint_steps<V: Vector, const STEPS: usize>(kinv: V, hat: V, b: V) -> (V, f64) {
    // A compliance that underflowed (stiffness near f64::MAX, found by
    // tests/it/fuzz_long.rs) would make k_d infinite and the residual inf * 0 = NaN.
    let cap = |x: V::R| {
        let r = x.recip();
        if r.value() > f64::MAX { V::R::cst(f64::MAX) } else { r }
    };
    let (a, c, e) = kinv.xyz();
    let kd = V::new(cap(a), cap(c), cap(e));
    // The balance is solved scaled by 1 / max|b| when |b| > 1 (k_d and b alike: the
    // Newton steps are the same, so the scale is a constant): unscaled, g and |b|
    // overflow for components above ~1.3e154 and the residual was inf / inf = NaN
    // (found by tests/it/fuzz_long.rs).
    let s = b.value().abs().max_element();
    let inv = if s > 1.0 { s.recip() } else { 1.0 };
    let (kd_s, b_s) = (kd.scale(inv), b.scale(inv));
    let mut theta = kinv.madd::<false>(b, hat);
    let (mut g, mut jac) = joint_balance(theta, kd_s, hat, b_s);
    let mut norm = g.value().length();
    'steps: for _ in 0..STEPS {
        let det = jac.determinant();
        let j = jac.value();
        let scale = j.x_axis.length() * j.y_axis.length() * j.z_axis.length();
        if !(det.value().abs() > 1e-12 * scale && det.value().is_finite()) {
            break;
        }
        let mut step = jac.solve(det, g);
        for _ in 0..=CORRECTOR_HALVINGS {
            let trial = theta - step;
            let (g_t, jac_t) = joint_balance(trial, kd_s, hat, b_s);
            let norm_t = g_t.value().length();
            if norm_t < norm {
                (theta, g, jac, norm) = (trial, g_t, jac_t, norm_t);
                continue 'steps;
            }
            step = step.scale(0.5);
        }
        break;
    }
    let residual = norm / (b_s.value().length() + f64::MIN_POSITIVE);
    (theta, residual)
}

/// The intrinsic strain of joint `j` in the pass's number (zero for a straight rod), with a
/// sensitivity pass's change of the chambers' values ([`Law::intrinsic_change`]).
#[inline(always)]
fn joint_intrinsic<V: Vector, L: Law<V>>(law: &L, j: usize) -> V {
    let hat = V::cst(law.intrinsic(j).unwrap_or(DVec3::ZERO));
    match law.intrinsic_change(j) {
        Some(d) => hat + d,
        None => hat,
    }
}

/// `chain-exact`: the chain of [`chain`] with the exact joint balance of eq. 22.
/// Returns the largest relative joint residual.
#[inline(always)]
pub(crate) fn chain_exact<V: Vector, L: Law<V>, O: Points<V> + ?Sized>(law: &L, load: &Load<V>, out: &mut O) -> f64 {
    let mut worst: f64 = 0.0;
    links(law, load, out, |j, _, b| {
        let (theta, residual) = exact_joint(law.compliance(j), joint_intrinsic(law, j), b);
        worst = worst.max(residual);
        joint_rotation(theta)
    });
    worst
}

/// The Cardan joint balance solved in closed form (docs/MODEL.md, "Cardan joints
/// solved exactly"): a gimbal stack `Rx(theta_t) Ry(theta_n) Rz(theta_b)` with a
/// torsion spring on each axis balances stage by stage, `k_j (theta_j - hat_j) = a_j . b`
/// (`A^T b = diag(k_d) (theta - hat)`, virtual work), with the axes in the parent frame
/// `a_t = e_x`, `a_n = Rx(theta_t) e_y`, `a_b = Rx(theta_t) Ry(theta_n) e_z`. Each axis
/// depends only on the angles before it, so the angles follow one after another.
/// Returns the angles and the joint rotation `R_J(theta)` (sines and cosines shared).
#[inline(always)]
pub(crate) fn cardan_joint<V: Vector>(kinv: V, hat: V, b: V) -> (V, Mat<V>) {
    let (kx, ky, kz) = kinv.xyz();
    let (bx, by, bz) = b.xyz();
    let (hx, hy, hz) = hat.xyz();
    let t = kx * bx + hx;
    let (st, ct) = t.sin_cos();
    let n = (ky * (ct * by + st * bz)) + hy;
    let (sn, cn) = n.sin_cos();
    let z = (kz * (sn * bx - st * cn * by + ct * cn * bz)) + hz;
    (V::new(t, n, z), joint_rotation_sc((st, ct), (sn, cn), z.sin_cos()))
}

/// `chain-cardan`: the chain of [`chain`] whose joints are Cardan stacks with a
/// spring per axis, balanced exactly by [`cardan_joint`] (no iteration).
#[inline(always)]
pub(crate) fn chain_cardan<V: Vector, L: Law<V>, O: Points<V> + ?Sized>(law: &L, load: &Load<V>, out: &mut O) {
    links(law, load, out, |j, _, b| {
        cardan_joint(law.compliance(j), joint_intrinsic(law, j), b).1
    });
}

/// `chain-mid`: joints at the link middles. Joint i (0-based) sits at arc length
/// `(i + 1/2) l`; the first and last links are `l/2`. The reported point i + 1 is
/// the middle of the link after joint i (arc length `(i + 1) l`, the tip for the
/// last), with that link's frame. With weight, each link's weight at its centre.
///
/// Two details make it second order in 3-D, not only in the plane (where
/// it was first measured; docs/MODEL.md, chain-mid): the joint is a rotation vector
/// (`exp([theta x])`: an Euler-angle joint `Rx Ry Rz` differs from it by
/// `(theta_n theta_b, -theta_t theta_b, theta_t theta_n) / 2`, an O(l^2) error per
/// joint), and the moment is taken in the frame at the joint, half-way through
/// its rotation, `exp(-theta/2) F^T tau ~ b - theta0 x b / 2` with eq. 34's
/// `theta0`, explicitly (one cross product). Both are exponential-midpoint steps
/// of the continuous rod; each alone leaves an O(l) global error.
///
/// A rod that stretches or shears: each link is `l F v` with `v` taken at the
/// link's centre (sample point `j + 1` for the link after joint `j`, point 0 the
/// first half link's centre `l/4`), the midpoint rule of `p' = F v`.
#[inline(always)]
pub(crate) fn chain_mid<V: Vector, L: Law<V>, O: Points<V> + ?Sized>(law: &L, load: &Load<V>, out: &mut O) {
    let (f, mb) = (load.force, load.moment);
    let weight = law.weight();
    let w = V::cst(weight.unwrap_or(DVec3::ZERO));
    let half = 0.5 * load.step;
    let mut rot = Mat::identity();
    let first = match weight {
        Some(wv) => f - V::cst(0.25 * wv),
        None => f,
    };
    // The first half link's backbone force: less the tendons' pull at the first joint
    // (solved only for a rod with both tendons and stretch).
    let first = match (law.tendons(), law.extension(0)) {
        (Some(_), Some(_)) => first - section::<V, L, false>(law, 0, mb, first).2,
        _ => first,
    };
    let mut joint = centreline_rate::<V, L, false>(law, 0, &rot, first).scale(half);
    let (mut n, mut m) = (f, mb);
    if let Some(wv) = weight {
        pass_segment(&mut m, &mut n, joint, V::cst(0.5 * wv));
    }
    for j in 0..load.segments {
        let tau = if weight.is_some() { m } else { mb - joint.cross(f) };
        let (b, nu) = (rot.local(tau), rot.local(if weight.is_some() { n } else { f }));
        let theta0 = section::<V, L, false>(law, j, b, nu).0;
        // The loads in the frame half-way through the joint: exp(-theta0 / 2) of them.
        let half_way = |x: V| x - theta0.cross(x).scale(0.5);
        let (theta, _, pull) = section::<V, L, false>(law, j, half_way(b), half_way(nu));
        rot = rot.mul_mat(&exp_rotation(theta));
        let nj = match weight {
            Some(wv) => n - V::cst(0.5 * wv),
            None => f,
        };
        // The tendons run along the link: their pull in the link's frame (skipped as in
        // `links` for a passive rod).
        let nj = if law.tendons().is_some() {
            nj - rot.mul_vec(pull)
        } else {
            nj
        };
        let d = centreline_rate::<V, L, false>(law, j + 1, &rot, nj).scale(half);
        out.point(j + 1, &(joint + d), &rot);
        // After the last joint this prepares a joint past the tip; it is not used.
        if weight.is_some() {
            pass_segment(&mut m, &mut n, d.scale(2.0), w);
        }
        joint += d.scale(2.0);
    }
}

#[cfg(test)]
mod tests {
    use glam::DMat3;

    use super::*;

    #[test]
    fn joint_rotation_is_rx_ry_rz() {
        let th = DVec3::new(0.3, -1.1, 2.0);
        let want = DMat3::from_rotation_x(th.x) * DMat3::from_rotation_y(th.y) * DMat3::from_rotation_z(th.z);
        let got = joint_rotation(th).value();
        assert!((got - want).abs().to_cols_array().iter().all(|e| *e < 1e-15));
    }

    /// docs/MODEL.md's claim (chain-exact), measured on the joints of a 3-D anisotropic
    /// case: the residual after 0, 1, 2, 3 Newton steps.
    #[test]
    fn corrector_residual_by_steps() {
        let l = 1.0 / 16.0;
        let kinv = DVec3::new(1.0 / 0.7, 1.0, 1.0 / 1.5) * l;
        // Local moments of the 3-D case's first and a mid joint, and a harder one.
        let mut residuals = Vec::new();
        for b in [
            DVec3::new(0.1, 0.3, 0.0),
            DVec3::new(0.4, -0.9, 1.1),
            DVec3::new(1.0, -4.0, 3.0),
        ] {
            let r0 = exact_joint_steps::<DVec3, 0>(kinv, DVec3::ZERO, b).1;
            let r1 = exact_joint_steps::<DVec3, 1>(kinv, DVec3::ZERO, b).1;
            let r2 = exact_joint_steps::<DVec3, 2>(kinv, DVec3::ZERO, b).1;
            let r3 = exact_joint_steps::<DVec3, 3>(kinv, DVec3::ZERO, b).1;
            eprintln!("{b}: residuals after 0..3 steps {r0:.1e} {r1:.1e} {r2:.1e} {r3:.1e}");
            assert!(r1 < 0.1 * r0 && r2 < 0.1 * r1 && r3 < 0.1 * r2.max(1e-14), "{b}");
            residuals.push([r1, r2, r3]);
        }
        // docs/MODEL.md's figures hold for the 3-D case's first joint (|theta| ~ 0.02):
        assert!(residuals[0][0] < 1e-7 && residuals[0][1] < 1e-15);
        // For joints of ~0.1 rad two steps leave ~3e-9 and three reach round-off;
        // at ~0.3 rad three leave ~5e-10: hence CORRECTOR_STEPS = 3.
        assert!(residuals[1][1] < 1e-8 && residuals[1][2] < 1e-15);
        assert!(residuals[2][2] < 1e-9);
    }

    /// The guard: on joints near the Euler singularity and beyond a radian, the
    /// corrector's residual never exceeds eq. 34's (zero steps) and stays finite.
    #[test]
    fn guarded_corrector_is_never_worse_than_eq34() {
        let kinv = DVec3::new(1.0 / 0.7, 1.0, 1.0 / 1.5);
        let mut worse_unguarded = 0;
        for i in 0..=40 {
            for side in [0.0, 1e-8, 0.01, 0.3, 1.0, -2.0] {
                let b = DVec3::new(side, std::f64::consts::FRAC_PI_2 * (0.8 + 0.01 * i as f64), 0.5 * side);
                let r0 = exact_joint_steps::<DVec3, 0>(kinv, DVec3::ZERO, b).1;
                let (theta, r3) = exact_joint(kinv, DVec3::ZERO, b);
                assert!(theta.is_finite() && r3.is_finite(), "{b}");
                assert!(r3 <= r0, "{b}: {r3:e} > eq. 34's {r0:e}");
                // What plain Newton steps would have done from the same start.
                let kd = kinv.recip();
                let mut t = kinv * b;
                for _ in 0..CORRECTOR_STEPS {
                    let (g, jac) = joint_balance(t, kd, DVec3::ZERO, b);
                    if jac.value().determinant().abs() > 1e-12 {
                        t -= jac.value().inverse() * g;
                    }
                }
                if joint_balance(t, kd, DVec3::ZERO, b).0.length() / b.length() > r0 {
                    worse_unguarded += 1;
                }
            }
        }
        // Unguarded Newton made some of these joints worse than where it started.
        assert!(worse_unguarded > 0);
    }

    #[test]
    fn exp_rotation_is_rodrigues() {
        for th in [DVec3::new(0.3, -1.1, 2.0), DVec3::new(1e-5, 2e-5, -3e-6), DVec3::ZERO] {
            let want = if th == DVec3::ZERO {
                DMat3::IDENTITY
            } else {
                DMat3::from_axis_angle(th.normalize(), th.length())
            };
            let got = exp_rotation(th).value();
            assert!((got - want).abs().to_cols_array().iter().all(|e| *e < 1e-15), "{th}");
        }
    }

    #[test]
    fn corrector_solves_the_exact_balance() {
        let kinv = DVec3::new(1.0 / 0.7, 1.0, 0.5) * 0.1;
        let b = DVec3::new(0.4, -2.0, 3.0);
        let (theta, residual) = exact_joint(kinv, DVec3::ZERO, b);
        // Independent check with the paper's axes built from glam rotations.
        let a_n = DMat3::from_rotation_x(theta.x) * DVec3::Y;
        let a_b = DMat3::from_rotation_x(theta.x) * DMat3::from_rotation_y(theta.y) * DVec3::Z;
        let kd = kinv.recip();
        let lhs = DVec3::X * kd.x * theta.x + a_n * kd.y * theta.y + a_b * kd.z * theta.z;
        let independent = (lhs - b).length() / b.length();
        assert!(independent < 1e-9, "{independent:e}");
        assert!(
            (independent - residual).abs() < 1e-14,
            "{independent:e} vs {residual:e}"
        );
    }
}
