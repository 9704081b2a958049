//! The base-to-tip passes, one per scheme. Each is a single flat loop over
//! preallocated output buffers; no allocation, no branch on effects the rod
//! does not have (`G` and the law types are resolved at compile time).

use glam::{DMat3, DQuat, DVec3};

use super::body::Madd;
use super::tape::{Rk4Slot, Rk4Step, Rk4Tape};
use crate::discrete::law::{Compliance, Extension, Intrinsic, strain};
use crate::discrete::{CORRECTOR_HALVINGS, CORRECTOR_STEPS};
use crate::shape::RodShape;
use crate::wrench::BaseWrench;

/// Joint rotation `R_J(theta) = Rx(theta_t) Ry(theta_n) Rz(theta_b)` (paper eq. 23),
/// multiplied out.
#[inline(always)]
pub(crate) fn joint_rotation(theta: DVec3) -> DMat3 {
    joint_rotation_sc(theta.x.sin_cos(), theta.y.sin_cos(), theta.z.sin_cos())
}

/// [`joint_rotation`] from the sines and cosines of its three angles.
#[inline(always)]
fn joint_rotation_sc((st, ct): (f64, f64), (sn, cn): (f64, f64), (sb, cb): (f64, f64)) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(cn * cb, ct * sb + st * sn * cb, st * sb - ct * sn * cb),
        DVec3::new(-cn * sb, ct * cb - st * sn * sb, st * cb + ct * sn * sb),
        DVec3::new(sn, -st * cn, ct * cn),
    )
}

/// The rotation `exp([theta x])` by a rotation vector (Rodrigues' formula),
/// with its series near zero.
#[inline(always)]
pub(crate) fn exp_rotation(theta: DVec3) -> DMat3 {
    let phi2 = theta.length_squared();
    let (a, b, c) = if phi2 < 1e-8 {
        // sin(phi)/phi, (1 - cos phi)/phi^2, cos phi to O(phi^4) (relative error < 1e-17).
        (1.0 - phi2 / 6.0, 0.5 - phi2 / 24.0, 1.0 - 0.5 * phi2)
    } else {
        let phi = phi2.sqrt();
        let (s, c) = phi.sin_cos();
        (s / phi, (1.0 - c) / phi2, c)
    };
    let (x, y, z) = (theta.x, theta.y, theta.z);
    DMat3::from_cols(
        DVec3::new(c + b * x * x, b * x * y + a * z, b * x * z - a * y),
        DVec3::new(b * x * y - a * z, c + b * y * y, b * y * z + a * x),
        DVec3::new(b * x * z + a * y, b * y * z - a * x, c + b * z * z),
    )
}

/// `F^T v`, as three dot products (no transpose built).
#[inline(always)]
pub(crate) fn local(f: &DMat3, v: DVec3) -> DVec3 {
    DVec3::new(f.x_axis.dot(v), f.y_axis.dot(v), f.z_axis.dot(v))
}

/// The centreline rate in the base frame, `F v` with `v = e_x + C F^T n`
/// (`C` the stretch and shear compliance at point `j`, `n` the internal force);
/// `F e_x` when the rod neither stretches nor shears.
#[inline(always)]
pub(crate) fn tangent<E: Extension>(e: &E, j: usize, rot: &DMat3, n: DVec3) -> DVec3 {
    if E::PRESENT {
        *rot * (DVec3::X + e.at(j) * local(rot, n))
    } else {
        rot.x_axis
    }
}

/// `F [theta x]`: the derivative of a frame along the rod, dF/ds (paper eq. 1).
#[inline(always)]
fn frame_derivative(f: &DMat3, th: DVec3) -> DMat3 {
    DMat3::from_cols(
        th.z * f.y_axis - th.y * f.z_axis,
        th.x * f.z_axis - th.z * f.x_axis,
        th.y * f.x_axis - th.x * f.y_axis,
    )
}

/// Re-orthonormalisation, tangent first (the tangent carries the positions),
/// then y and z treated alike: `y = normalize(u + v x t)` with u, v the parts of y,
/// z normal to the tangent t, `z = t x y`. Unlike Gram-Schmidt on y then z this
/// commutes with rotations about the tangent, so an isotropic rod keeps its
/// axial symmetry exactly (tests/it/invariants.rs).
#[inline(always)]
pub(crate) fn reorthonormalise(f: &DMat3) -> DMat3 {
    // `normalize()` written out (the same bits), to see the lengths.
    let lx = f.x_axis.length();
    let x = f.x_axis * lx.recip();
    let u = f.y_axis - x * x.dot(f.y_axis);
    let v = f.z_axis - x * x.dot(f.z_axis);
    let w = u + v.cross(x);
    let lw = w.length();
    let y = w * lw.recip();
    // A matrix far from any rotation (an RK4 step of many radians: docs/limits.md) can
    // have lengths past f64's range, which would give zero axes, a finite frame that is
    // no rotation: NaN instead, so that the estimate is refused as not finite. Never
    // taken for a finite frame: the same bits.
    if !(lx.is_finite() && lw.is_finite()) {
        return DMat3::NAN;
    }
    DMat3::from_cols(x, y, x.cross(y))
}

/// Passing a straight segment `d` (from A to B = A + d) whose weight `w` acts at
/// its centre: the running internal force `n` and moment `m` (about the current
/// point) become those at B (docs/MODEL.md, passing a link with weight: chain form of `m' = -p' x n`).
#[inline(always)]
fn pass_segment(m: &mut DVec3, n: &mut DVec3, d: DVec3, w: DVec3) {
    *m += (0.5 * d).cross(w) - d.cross(*n);
    *n -= w;
}

/// `chain`: paper eqs. 20-23 with eq. 34. Joint i (0-based) sits at the start of
/// link i, at `p_i`; `theta_i = diag(k_d)^-1 F_i^T tau_i` with
/// `tau_i = (p0 - p_i) x f_b + m_b`; then `F_{i+1} = F_i R_J(theta_i)`,
/// `p_{i+1} = p_i + l F_{i+1} e_x`. With weight (`G`), `w` per link at its centre.
/// A rod that stretches or shears (`E`) has the link `l F_{i+1} v` with
/// `v = e_x + C F_{i+1}^T n_i`, the internal force `n_i` at the joint.
pub(crate) fn chain<K: Compliance, H: Intrinsic, E: Extension, const G: bool>(
    k: &K,
    h: &H,
    e: &E,
    l: f64,
    w: DVec3,
    load: &BaseWrench,
    out: &mut RodShape,
) {
    links::<E, G>(e, l, w, load, out, |j, b| joint_rotation(strain(k, h, j, b)));
}

/// The serial chain shared by [`chain`] and [`chain_cardan`]: joint i at the start
/// of link i, `F_(i+1) = F_i joint(i, F_i^T tau_i)`, `p_(i+1) = p_i + l F_(i+1) v`.
/// `joint` maps a joint's index and local moment to its rotation (inlined: each
/// chain is its own monomorphised loop).
#[inline(always)]
fn links<E: Extension, const G: bool>(
    e: &E,
    l: f64,
    w: DVec3,
    load: &BaseWrench,
    out: &mut RodShape,
    joint: impl Fn(usize, DVec3) -> DMat3,
) {
    let (f, mb) = (load.force, load.moment);
    let mut rot = DMat3::IDENTITY;
    let mut p = DVec3::ZERO;
    let (mut n, mut m) = (f, mb);
    out.positions[0] = p;
    out.rotations[0] = rot;
    let points = out.positions[1..].iter_mut().zip(out.rotations[1..].iter_mut());
    for (j, (pos, frame)) in points.enumerate() {
        let tau = if G { m } else { mb - p.cross(f) };
        rot *= joint(j, local(&rot, tau));
        let d = tangent(e, j, &rot, if G { n } else { f }) * l;
        if G {
            pass_segment(&mut m, &mut n, d, w);
        }
        p += d;
        *pos = p;
        *frame = rot;
    }
}

/// The exact joint balance of eq. 22 in the joint's parent frame:
/// `g(theta) = B(theta) diag(k_d) (theta - theta_hat) - b`, with the joint axes
/// `B = [e_x, Rx(t) e_y, Rx(t) Ry(n) e_z]` (eqs. 24-26 without the parent frame)
/// and `b = F^T tau`. Returns g and its Jacobian.
#[inline(always)]
fn joint_balance(theta: DVec3, kd: DVec3, hat: DVec3, b: DVec3) -> (DVec3, DMat3) {
    let (st, ct) = theta.x.sin_cos();
    let (sn, cn) = theta.y.sin_cos();
    let u = kd * (theta - hat);
    let a_n = DVec3::new(0.0, ct, st);
    let a_b = DVec3::new(sn, -st * cn, ct * cn);
    let g = DVec3::new(u.x, 0.0, 0.0) + u.y * a_n + u.z * a_b - b;
    let da_n_dt = DVec3::new(0.0, -st, ct);
    let da_b_dt = DVec3::new(0.0, -ct * cn, -st * cn);
    let da_b_dn = DVec3::new(cn, st * sn, -ct * sn);
    let jac = DMat3::from_cols(
        DVec3::new(kd.x, 0.0, 0.0) + u.y * da_n_dt + u.z * da_b_dt,
        kd.y * a_n + u.z * da_b_dn,
        kd.z * a_b,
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
#[inline(always)]
pub(crate) fn exact_joint(kinv: DVec3, hat: DVec3, b: DVec3) -> (DVec3, f64) {
    exact_joint_steps::<CORRECTOR_STEPS>(kinv, hat, b)
}

#[inline(always)]
fn exact_joint_steps<const STEPS: usize>(kinv: DVec3, hat: DVec3, b: DVec3) -> (DVec3, f64) {
    // A compliance that underflowed (stiffness near f64::MAX, found by
    // tests/it/fuzz_long.rs) would make k_d infinite and the residual inf * 0 = NaN.
    let kd = kinv.recip().min(DVec3::splat(f64::MAX));
    // The balance is solved scaled by 1 / max|b| when |b| > 1 (k_d and b alike: the
    // Newton steps are the same): unscaled, g and |b| overflow for components above
    // ~1.3e154 and the residual was inf / inf = NaN (found by tests/it/fuzz_long.rs).
    let s = b.abs().max_element();
    let inv = if s > 1.0 { s.recip() } else { 1.0 };
    let (kd_s, b_s) = (kd * inv, b * inv);
    let mut theta = hat + kinv * b;
    let (mut g, mut jac) = joint_balance(theta, kd_s, hat, b_s);
    let mut norm = g.length();
    'steps: for _ in 0..STEPS {
        let det = jac.determinant();
        let scale = jac.x_axis.length() * jac.y_axis.length() * jac.z_axis.length();
        if !(det.abs() > 1e-12 * scale && det.is_finite()) {
            break;
        }
        let mut step = jac.inverse() * g;
        for _ in 0..=CORRECTOR_HALVINGS {
            let trial = theta - step;
            let (g_t, jac_t) = joint_balance(trial, kd_s, hat, b_s);
            let norm_t = g_t.length();
            if norm_t < norm {
                (theta, g, jac, norm) = (trial, g_t, jac_t, norm_t);
                continue 'steps;
            }
            step *= 0.5;
        }
        break;
    }
    let residual = norm / (b_s.length() + f64::MIN_POSITIVE);
    (theta, residual)
}

/// `chain-exact`: the chain of [`chain`] with the exact joint balance of eq. 22.
/// Returns the largest relative joint residual.
pub(crate) fn chain_exact<K: Compliance, H: Intrinsic, E: Extension, const G: bool>(
    k: &K,
    h: &H,
    e: &E,
    l: f64,
    w: DVec3,
    load: &BaseWrench,
    out: &mut RodShape,
) -> f64 {
    let (f, mb) = (load.force, load.moment);
    let mut rot = DMat3::IDENTITY;
    let mut p = DVec3::ZERO;
    let (mut n, mut m) = (f, mb);
    let mut worst: f64 = 0.0;
    out.positions[0] = p;
    out.rotations[0] = rot;
    let points = out.positions[1..].iter_mut().zip(out.rotations[1..].iter_mut());
    for (j, (pos, frame)) in points.enumerate() {
        let tau = if G { m } else { mb - p.cross(f) };
        let hat = if H::PRESENT { h.at(j) } else { DVec3::ZERO };
        let (theta, residual) = exact_joint(k.at(j), hat, local(&rot, tau));
        worst = worst.max(residual);
        rot *= joint_rotation(theta);
        let d = tangent(e, j, &rot, if G { n } else { f }) * l;
        if G {
            pass_segment(&mut m, &mut n, d, w);
        }
        p += d;
        *pos = p;
        *frame = rot;
    }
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
pub(crate) fn cardan_joint(kinv: DVec3, hat: DVec3, b: DVec3) -> (DVec3, DMat3) {
    let t = hat.x + kinv.x * b.x;
    let (st, ct) = t.sin_cos();
    let n = hat.y + kinv.y * (ct * b.y + st * b.z);
    let (sn, cn) = n.sin_cos();
    let z = hat.z + kinv.z * (sn * b.x - st * cn * b.y + ct * cn * b.z);
    let theta = DVec3::new(t, n, z);
    (theta, joint_rotation_sc((st, ct), (sn, cn), z.sin_cos()))
}

/// `chain-cardan`: the chain of [`chain`] whose joints are Cardan stacks with a
/// spring per axis, balanced exactly by [`cardan_joint`] (no iteration).
pub(crate) fn chain_cardan<K: Compliance, H: Intrinsic, E: Extension, const G: bool>(
    k: &K,
    h: &H,
    e: &E,
    l: f64,
    w: DVec3,
    load: &BaseWrench,
    out: &mut RodShape,
) {
    links::<E, G>(e, l, w, load, out, |j, b| {
        let hat = if H::PRESENT { h.at(j) } else { DVec3::ZERO };
        cardan_joint(k.at(j), hat, b).1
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
/// A rod that stretches or shears (`E`): each link is `l F v` with `v` taken at the
/// link's centre (sample point `j + 1` for the link after joint `j`, point 0 the
/// first half link's centre `l/4`), the midpoint rule of `p' = F v`.
pub(crate) fn chain_mid<K: Compliance, H: Intrinsic, E: Extension, const G: bool>(
    k: &K,
    h: &H,
    e: &E,
    l: f64,
    w: DVec3,
    load: &BaseWrench,
    out: &mut RodShape,
) {
    let (f, mb) = (load.force, load.moment);
    let half = 0.5 * l;
    let mut rot = DMat3::IDENTITY;
    let mut joint = tangent(e, 0, &rot, if G { f - 0.25 * w } else { f }) * half;
    let (mut n, mut m) = (f, mb);
    if G {
        pass_segment(&mut m, &mut n, joint, 0.5 * w);
    }
    out.positions[0] = DVec3::ZERO;
    out.rotations[0] = rot;
    let points = out.positions[1..].iter_mut().zip(out.rotations[1..].iter_mut());
    for (j, (pos, frame)) in points.enumerate() {
        let tau = if G { m } else { mb - joint.cross(f) };
        let b = local(&rot, tau);
        let theta0 = strain(k, h, j, b);
        let theta = strain(k, h, j, b - 0.5 * theta0.cross(b));
        rot *= exp_rotation(theta);
        let d = tangent(e, j + 1, &rot, if G { n - 0.5 * w } else { f }) * half;
        *pos = joint + d;
        *frame = rot;
        // After the last joint this prepares a joint past the tip; it is not used.
        if G {
            pass_segment(&mut m, &mut n, 2.0 * d, w);
        }
        joint += 2.0 * d;
    }
}

impl Rk4Step {
    /// The step from `start` to `end` (`start q`, `q` the re-orthonormalisation of `a`).
    ///
    /// With `r = |a_x|` and `w = u + v x x` ([`reorthonormalise`]): `y . dx = y . da_x / r`
    /// and `z . dx = z . da_x / r` (y and z are normal to x), and `z . dy = z . dw / |w|`
    /// with `z . dw = z . da_y - y . da_z + (c_z y - c_y z + (z x v)_perp) . da_x / r`
    /// (`c_y = x . a_y`, `c_z = x . a_z`, `_perp` the part normal to x).
    #[inline(always)]
    fn new(a: &DMat3, start: DMat3, end: DMat3, f: DVec3) -> Self {
        let q = reorthonormalise(a);
        let (x, y, z) = (q.x_axis, q.y_axis, q.z_axis);
        let ir = a.x_axis.length().recip();
        let (cy, cz) = (x.dot(a.y_axis), x.dot(a.z_axis));
        let v = a.z_axis - x * cz;
        let iw = (a.y_axis - x * cy + v.cross(x)).length().recip();
        let zv = z.cross(v);
        Self {
            start,
            end,
            q,
            f,
            alpha: (y * cz - z * cy + zv - x * x.dot(zv)) * (ir * iw),
            beta: z * iw,
            gamma: y * -iw,
            zr: z * -ir,
            yr: y * ir,
        }
    }
}

/// `[theta x]`.
#[inline(always)]
fn skew(t: DVec3) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(0.0, t.z, -t.y),
        DVec3::new(-t.z, 0.0, t.x),
        DVec3::new(t.y, -t.x, 0.0),
    )
}

/// A step of [`rk4`] in the axes of its first frame: the law, the base force, the base
/// moment (weightless) and the weight per length in those axes, and the step's number.
struct Rk4Axes<'a, K, H, E> {
    k: &'a K,
    hat: &'a H,
    e: &'a E,
    f: DVec3,
    mb: DVec3,
    q: DVec3,
    step: usize,
}

/// [`rk4`]'s derivatives of `(a, p, m)` at stage `idx` (frame `a` in the step's axes,
/// `None` for I; position `p`, moment `m`), sample point `j`, arc length `s`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn rk4_rate<K: Compliance, H: Intrinsic, E: Extension, const G: bool, R: Rk4Tape>(
    c: &Rk4Axes<K, H, E>,
    a: Option<&DMat3>,
    p: DVec3,
    m: DVec3,
    j: usize,
    s: f64,
    idx: usize,
    rec: &mut R,
) -> (DMat3, DVec3, DVec3) {
    let tau = if G { m } else { c.mb - p.cross(c.f) };
    let b = a.map_or(tau, |a| local(a, tau));
    let theta = strain(c.k, c.hat, j, b);
    let n = if G { c.f - c.q * s } else { c.f };
    let v = if E::PRESENT {
        DVec3::X + c.e.at(j) * a.map_or(n, |a| local(a, n))
    } else {
        DVec3::X
    };
    let kp = match (E::PRESENT, a) {
        (true, Some(a)) => *a * v,
        (true, None) => v,
        (false, Some(a)) => a.x_axis,
        (false, None) => DVec3::X,
    };
    let km = if G { n.cross(kp) } else { DVec3::ZERO };
    if R::ON
        && let Some(r) = rec.stage(c.step, idx)
    {
        // Only what the sensitivity pass reads for this rod (the first stage's frame is I).
        r.law(tau, b, theta, c.k.at(j));
        if let Some(a) = a {
            r.frame(a);
        }
        if G {
            r.weighted(n, kp);
        } else {
            r.position(p);
        }
        if E::PRESENT {
            r.stretch(n, v, c.e.at(j));
        }
    }
    (a.map_or_else(|| skew(theta), |a| frame_derivative(a, theta)), kp, km)
}

/// `rk4`: the continuous rod `F' = F [theta x]`, `p' = F e_x` with
/// `theta = theta_hat + diag(k)^-1 F^T tau` (docs/MODEL.md, internal force and moment), classic RK4 with
/// step `h`, F re-orthonormalised after each step. Without weight
/// `tau = (p0 - p) x f_b + m_b`; with weight (`q` per unit length) the internal
/// moment m is integrated (`m' = -p' x n`, `n = f_b - q s` exactly).
/// Sample points of the law: `j = 2 i + {0, 1, 2}` at `s_i, s_i + h/2, s_i + h`.
/// A rod that stretches or shears (`E`) has `p' = F v`, `v = e_x + C F^T n`.
///
/// Each step is taken in the axes of its first frame `F`: a stage's frame is `F a` with
/// `a = I + c a_prev [theta x]` (`I` for the first stage), the loads and the position are
/// `F^T` of the world ones, and the step ends at `F q`, `q` the re-orthonormalisation of
/// `I + h/6 (k1 + 2 k2 + 2 k3 + k4)` (the same map as stepping `F` itself: the
/// re-orthonormalisation is the same in any rotated axes; computed as that of `F a`, so
/// that F's round-off does not compound). `rec` gets what the sensitivity pass reads
/// (`uncertainty::lanes`).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn rk4<K: Compliance, H: Intrinsic, E: Extension, const G: bool, const FMA: bool, R: Rk4Tape>(
    k: &K,
    hat: &H,
    e: &E,
    h: f64,
    q: DVec3,
    load: &BaseWrench,
    out: &mut RodShape,
    rec: &mut R,
) {
    let (f, mb) = (load.force, load.moment);
    let zero = DVec3::ZERO;
    let half = 0.5 * h;
    let (hh, hs, two) = (DVec3::splat(half), DVec3::splat(h), DVec3::splat(2.0));
    let sixth = DVec3::splat(h / 6.0);
    // The stage frame I + c a, column by column.
    let stage = |c: DVec3, a: &DMat3| {
        DMat3::from_cols(
            a.x_axis.madd::<FMA>(c, DVec3::X),
            a.y_axis.madd::<FMA>(c, DVec3::Y),
            a.z_axis.madd::<FMA>(c, DVec3::Z),
        )
    };
    let mut rot = DMat3::IDENTITY;
    let mut p = zero;
    let mut m = mb;
    out.positions[0] = p;
    out.rotations[0] = rot;
    let points = out.positions[1..].iter_mut().zip(out.rotations[1..].iter_mut());
    for (i, (pos, frame)) in points.enumerate() {
        let (j, s) = (2 * i, i as f64 * h);
        // The loads, the position and the moment in the step's axes.
        let fl = local(&rot, f);
        let (mbl, ml) = if G {
            (zero, local(&rot, m))
        } else {
            (local(&rot, mb), zero)
        };
        let (ql, pl) = if G {
            (local(&rot, q), zero)
        } else {
            (zero, local(&rot, p))
        };
        let c = Rk4Axes {
            k,
            hat,
            e,
            f: fl,
            mb: mbl,
            q: ql,
            step: i,
        };
        let (r1, p1, m1) = rk4_rate::<K, H, E, G, R>(&c, None, pl, ml, j, s, 0, rec);
        let (r2, p2, m2) = rk4_rate::<K, H, E, G, R>(
            &c,
            Some(&stage(hh, &r1)),
            p1.madd::<FMA>(hh, pl),
            m1.madd::<FMA>(hh, ml),
            j + 1,
            s + half,
            1,
            rec,
        );
        let (r3, p3, m3) = rk4_rate::<K, H, E, G, R>(
            &c,
            Some(&stage(hh, &r2)),
            p2.madd::<FMA>(hh, pl),
            m2.madd::<FMA>(hh, ml),
            j + 1,
            s + half,
            2,
            rec,
        );
        let (r4, p4, m4) = rk4_rate::<K, H, E, G, R>(
            &c,
            Some(&stage(hs, &r3)),
            p3.madd::<FMA>(hs, pl),
            m3.madd::<FMA>(hs, ml),
            j + 2,
            s + h,
            3,
            rec,
        );
        let sum = |a: DVec3, b: DVec3, c: DVec3, d: DVec3| (b + c).madd::<FMA>(two, a + d);
        let a = stage(
            sixth,
            &DMat3::from_cols(
                sum(r1.x_axis, r2.x_axis, r3.x_axis, r4.x_axis),
                sum(r1.y_axis, r2.y_axis, r3.y_axis, r4.y_axis),
                sum(r1.z_axis, r2.z_axis, r3.z_axis, r4.z_axis),
            ),
        );
        // The frame re-orthonormalised in the world's axes (the same as `F q`, q that of
        // `a`, but without the round-off of `F` compounding over the steps).
        let next = reorthonormalise(&(rot * a));
        if R::ON {
            rec.step(i, Rk4Step::new(&a, rot, next, fl));
        }
        p += rot * (sum(p1, p2, p3, p4) * sixth);
        if G {
            m += rot * (sum(m1, m2, m3, m4) * sixth);
        }
        rot = next;
        *pos = p;
        *frame = rot;
    }
}

/// The rotation of a non-zero quaternion of any norm: `R(q / |q|)`.
#[inline(always)]
fn rotation_of(q: DQuat) -> DMat3 {
    let s = 2.0 / q.length_squared();
    let (x, y, z, w) = (q.x, q.y, q.z, q.w);
    let (xx, yy, zz) = (s * x * x, s * y * y, s * z * z);
    let (xy, xz, yz) = (s * x * y, s * x * z, s * y * z);
    let (wx, wy, wz) = (s * w * x, s * w * y, s * w * z);
    DMat3::from_cols(
        DVec3::new(1.0 - yy - zz, xy + wz, xz - wy),
        DVec3::new(xy - wz, 1.0 - xx - zz, yz + wx),
        DVec3::new(xz + wy, yz - wx, 1.0 - xx - yy),
    )
}

/// `rk4-quat`: the same continuous rod and RK4 as [`rk4`], the frame carried as a
/// quaternion `q' = q (0, theta) / 2` instead of a matrix: 4 numbers to update per
/// stage instead of 9, normalised after each step. The rotation matrix of a
/// stage is the unit-quaternion formula applied to the (slightly non-unit)
/// stage quaternion; the flow `q (0, theta) / 2` is tangent to the unit sphere
/// for any theta, so the exact solution stays on it and RK4 keeps order 4.
pub(crate) fn rk4_quat<K: Compliance, H: Intrinsic, E: Extension, const G: bool>(
    k: &K,
    hat: &H,
    e: &E,
    h: f64,
    q_load: DVec3,
    load: &BaseWrench,
    out: &mut RodShape,
) {
    let (f, mb) = (load.force, load.moment);
    let rate = |q: DQuat, p: DVec3, m: DVec3, j: usize, s: f64| -> (DQuat, DVec3, DVec3) {
        let rot = rotation_of(q);
        let tau = if G { m } else { mb - p.cross(f) };
        let theta = strain(k, hat, j, local(&rot, tau));
        let dq = q * DQuat::from_xyzw(0.5 * theta.x, 0.5 * theta.y, 0.5 * theta.z, 0.0);
        let n = if G { f - q_load * s } else { f };
        let dp = tangent(e, j, &rot, n);
        let dm = if G { n.cross(dp) } else { DVec3::ZERO };
        (dq, dp, dm)
    };
    let half = 0.5 * h;
    let sixth = h / 6.0;
    let mut q = DQuat::IDENTITY;
    let mut p = DVec3::ZERO;
    let mut m = mb;
    out.positions[0] = p;
    out.rotations[0] = DMat3::IDENTITY;
    let points = out.positions[1..].iter_mut().zip(out.rotations[1..].iter_mut());
    for (i, (pos, frame)) in points.enumerate() {
        let (j, s) = (2 * i, i as f64 * h);
        let (q1, p1, m1) = rate(q, p, m, j, s);
        let (q2, p2, m2) = rate(q + q1 * half, p + p1 * half, m + m1 * half, j + 1, s + half);
        let (q3, p3, m3) = rate(q + q2 * half, p + p2 * half, m + m2 * half, j + 1, s + half);
        let (q4, p4, m4) = rate(q + q3 * h, p + p3 * h, m + m3 * h, j + 2, s + h);
        q = (q + (q1 + (q2 + q3) * 2.0 + q4) * sixth).normalize();
        p += (p1 + (p2 + p3) * 2.0 + p4) * sixth;
        if G {
            m += (m1 + (m2 + m3) * 2.0 + m4) * sixth;
        }
        *pos = p;
        *frame = DMat3::from_quat(q);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joint_rotation_is_rx_ry_rz() {
        let th = DVec3::new(0.3, -1.1, 2.0);
        let want = DMat3::from_rotation_x(th.x) * DMat3::from_rotation_y(th.y) * DMat3::from_rotation_z(th.z);
        let got = joint_rotation(th);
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
            let r0 = exact_joint_steps::<0>(kinv, DVec3::ZERO, b).1;
            let r1 = exact_joint_steps::<1>(kinv, DVec3::ZERO, b).1;
            let r2 = exact_joint_steps::<2>(kinv, DVec3::ZERO, b).1;
            let r3 = exact_joint_steps::<3>(kinv, DVec3::ZERO, b).1;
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
                let r0 = exact_joint_steps::<0>(kinv, DVec3::ZERO, b).1;
                let (theta, r3) = exact_joint(kinv, DVec3::ZERO, b);
                assert!(theta.is_finite() && r3.is_finite(), "{b}");
                assert!(r3 <= r0, "{b}: {r3:e} > eq. 34's {r0:e}");
                // What plain Newton steps would have done from the same start.
                let kd = kinv.recip();
                let mut t = kinv * b;
                for _ in 0..CORRECTOR_STEPS {
                    let (g, jac) = joint_balance(t, kd, DVec3::ZERO, b);
                    if jac.determinant().abs() > 1e-12 {
                        t -= jac.inverse() * g;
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
    fn rotation_of_any_quaternion_is_its_unit_rotation() {
        let q = DQuat::from_xyzw(0.3, -1.2, 0.5, 2.0);
        let want = DMat3::from_quat(q.normalize());
        for scale in [1e-3, 1.0, 7.0] {
            let got = rotation_of(q * scale);
            assert!((got - want).abs().to_cols_array().iter().all(|e| *e < 1e-15), "{scale}");
        }
    }

    #[test]
    fn exp_rotation_is_rodrigues() {
        for th in [DVec3::new(0.3, -1.1, 2.0), DVec3::new(1e-5, 2e-5, -3e-6), DVec3::ZERO] {
            let want = if th == DVec3::ZERO {
                DMat3::IDENTITY
            } else {
                DMat3::from_axis_angle(th.normalize(), th.length())
            };
            let got = exp_rotation(th);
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
