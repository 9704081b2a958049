//! The continuous rod by classic RK4, the frame carried as a matrix (`rk4`) or as a
//! quaternion (`rk4-quat`).

use glam::DVec3;

use super::tape::{Rk4Slot, Rk4Step, Rk4Tape};
use super::{Load, Points, body_centreline_rate, frame_derivative, reorthonormalise, section, skew};
use crate::discrete::law::Law;
use crate::number::{Mat, Quat, Vector};

/// A step of [`rk4`] in the axes of its first frame: the law, the base force, the base
/// moment (weightless) and the weight per length in those axes, and the step's number.
struct Axes<'a, V, L> {
    law: &'a L,
    f: V,
    mb: V,
    q: V,
    step: usize,
}

/// [`rk4`]'s derivatives of `(a, p, m)` at stage `idx` (frame `a` in the step's axes,
/// `None` for I; position `p`, moment `m`), sample point `j`, arc length `s`; what the
/// sensitivity pass reads written on `tape`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn rate<V: Vector, L: Law<V>, const FMA: bool, T: Rk4Tape>(
    c: &Axes<V, L>,
    a: Option<&Mat<V>>,
    p: V,
    m: V,
    j: usize,
    s: f64,
    idx: usize,
    tape: &mut T,
) -> (Mat<V>, V, V) {
    let weighted = c.law.weight().is_some();
    let tau = if weighted { m } else { c.mb - p.cross(c.f) };
    let b = a.map_or(tau, |a| a.local(tau));
    let n = if weighted { c.f - c.q.scale(s) } else { c.f };
    let nl = a.map_or(n, |a| a.local(n));
    let (theta, _, pull) = section::<V, L, FMA>(c.law, j, b, nl);
    let ext = c.law.extension(j);
    let v = match ext {
        Some(e) => (nl - pull).mul_cst_add::<FMA>(e, DVec3::X),
        None => V::cst(DVec3::X),
    };
    let kp = match (ext, a) {
        (Some(_), Some(a)) => a.mul_vec(v),
        (Some(_), None) => v,
        (None, Some(a)) => a.x,
        (None, None) => V::cst(DVec3::X),
    };
    let km = if weighted { n.cross(kp) } else { V::cst(DVec3::ZERO) };
    if T::ON
        && let Some(r) = tape.stage(c.step, idx)
    {
        // Only what the sensitivity pass reads for this rod (the first stage's frame is I).
        r.law(tau.value(), b.value(), theta.value(), c.law.compliance(j).value());
        if let Some(a) = a {
            r.frame(&a.value());
        }
        if weighted {
            r.weighted(n.value(), kp.value());
        } else {
            r.position(p.value());
        }
        if let Some(e) = ext {
            r.stretch(n.value(), v.value(), e);
        }
    }
    (a.map_or_else(|| skew(theta), |a| frame_derivative(a, theta)), kp, km)
}

/// One step of [`rk4`] in its axes from the position `p` and the moment `m` (the one
/// the rod reads: the moment with weight, the position without) at sample point `j`,
/// arc length `s`, step `h`: the frame's increment `a` (the step ends at `F q`, `q` the
/// re-orthonormalisation of `a`) and the position's and moment's increments.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn step<V: Vector, L: Law<V>, const FMA: bool, T: Rk4Tape>(
    c: &Axes<V, L>,
    p: V,
    m: V,
    j: usize,
    s: f64,
    h: f64,
    tape: &mut T,
) -> (Mat<V>, V, V) {
    let half = 0.5 * h;
    let (r1, p1, m1) = rate::<V, L, FMA, T>(c, None, p, m, j, s, 0, tape);
    let a2 = r1.madd_identity::<FMA>(half);
    let (r2, p2, m2) = rate::<V, L, FMA, T>(
        c,
        Some(&a2),
        p1.madd_f::<FMA>(half, p),
        m1.madd_f::<FMA>(half, m),
        j + 1,
        s + half,
        1,
        tape,
    );
    let a3 = r2.madd_identity::<FMA>(half);
    let (r3, p3, m3) = rate::<V, L, FMA, T>(
        c,
        Some(&a3),
        p2.madd_f::<FMA>(half, p),
        m2.madd_f::<FMA>(half, m),
        j + 1,
        s + half,
        2,
        tape,
    );
    let a4 = r3.madd_identity::<FMA>(h);
    let (r4, p4, m4) = rate::<V, L, FMA, T>(
        c,
        Some(&a4),
        p3.madd_f::<FMA>(h, p),
        m3.madd_f::<FMA>(h, m),
        j + 2,
        s + h,
        3,
        tape,
    );
    let sum = |a: V, b: V, c: V, d: V| (b + c).madd_f::<FMA>(2.0, a + d);
    let sixth = h / 6.0;
    let a = Mat::from_cols(
        sum(r1.x, r2.x, r3.x, r4.x),
        sum(r1.y, r2.y, r3.y, r4.y),
        sum(r1.z, r2.z, r3.z, r4.z),
    )
    .madd_identity::<FMA>(sixth);
    (a, sum(p1, p2, p3, p4).scale(sixth), sum(m1, m2, m3, m4).scale(sixth))
}

/// `rk4`: the continuous rod `F' = F [theta x]`, `p' = F e_x` with
/// `theta = theta_hat + diag(k)^-1 F^T tau` (docs/MODEL.md, internal force and moment),
/// classic RK4 with step `h`, F re-orthonormalised after each step. Without weight
/// `tau = (p0 - p) x f_b + m_b`; with weight (`q` per unit length) the internal
/// moment m is integrated (`m' = -p' x n`, `n = f_b - q s` exactly).
/// Sample points of the law: `j = 2 i + {0, 1, 2}` at `s_i, s_i + h/2, s_i + h`.
/// A rod that stretches or shears has `p' = F v`, `v = e_x + C F^T n`.
///
/// Each step is taken in the axes of its first frame `F`: a stage's frame is `F a` with
/// `a = I + c a_prev [theta x]` (`I` for the first stage), the loads and the position are
/// `F^T` of the world ones, and the step ends at `F q`, `q` the re-orthonormalisation of
/// `I + h/6 (k1 + 2 k2 + 2 k3 + k4)` (the same map as stepping `F` itself: the
/// re-orthonormalisation is the same in any rotated axes; computed as that of `F a`, so
/// that F's round-off does not compound). `tape` gets what `rk4`'s own sensitivity pass
/// reads (`uncertainty::lanes`).
#[inline(always)]
pub(crate) fn rk4<V: Vector, L: Law<V>, const FMA: bool, O: Points<V> + ?Sized, T: Rk4Tape>(
    law: &L,
    load: &Load<V>,
    out: &mut O,
    tape: &mut T,
) {
    let (f, mb) = (load.force, load.moment);
    let h = load.step;
    let weight = law.weight().map(V::cst);
    let zero = V::cst(DVec3::ZERO);
    let mut rot = Mat::identity();
    let (mut p, mut m) = (zero, mb);
    for i in 0..load.segments {
        // The loads, the position and the moment in the step's axes.
        let c = Axes {
            law,
            f: rot.local(f),
            mb: if weight.is_some() { zero } else { rot.local(mb) },
            q: weight.map_or(zero, |q| rot.local(q)),
            step: i,
        };
        let (pl, ml) = match weight {
            Some(_) => (zero, rot.local(m)),
            None => (rot.local(p), zero),
        };
        let (a, dp, dm) = step::<V, L, FMA, T>(&c, pl, ml, 2 * i, i as f64 * h, h, tape);
        // The frame re-orthonormalised in the world's axes (the same as `F q`, q that of
        // `a`, but without the round-off of `F` compounding over the steps).
        let next = reorthonormalise(&rot.mul_mat(&a));
        if T::ON {
            tape.step(i, Rk4Step::new(&a.value(), rot.value(), next.value(), c.f.value()));
        }
        p += rot.mul_vec(dp);
        if weight.is_some() {
            m += rot.mul_vec(dm);
        }
        rot = next;
        out.point(i + 1, &p, &rot);
    }
}

/// [`rk4_quat`]'s derivatives of `(q, p, m)` at sample point `j`, arc length `s` (a
/// function, not a closure: the four calls a step are inlined).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn quat_rate<V: Vector, L: Law<V>>(
    law: &L,
    load: &Load<V>,
    weight: Option<V>,
    q: &Quat<V>,
    p: V,
    m: V,
    j: usize,
    s: f64,
) -> (Quat<V>, V, V) {
    let (f, mb) = (load.force, load.moment);
    let rot = q.rotation();
    let tau = if weight.is_some() { m } else { mb - p.cross(f) };
    let n = weight.map_or(f, |q| f - q.scale(s));
    let nl = rot.local(n);
    let (theta, _, pull) = section::<V, L, false>(law, j, rot.local(tau), nl);
    let dp = body_centreline_rate::<V, L, false>(law, j, &rot, nl - pull);
    let dm = if weight.is_some() {
        n.cross(dp)
    } else {
        V::cst(DVec3::ZERO)
    };
    (q.rate(theta), dp, dm)
}

/// `rk4-quat`: the same continuous rod and RK4 as [`rk4`], the frame carried as a
/// quaternion `q' = q (0, theta) / 2` instead of a matrix: 4 numbers to update per
/// stage instead of 9, normalised after each step. The rotation matrix of a
/// stage is the unit-quaternion formula applied to the (slightly non-unit)
/// stage quaternion; the flow `q (0, theta) / 2` is tangent to the unit sphere
/// for any theta, so the exact solution stays on it and RK4 keeps order 4.
/// Portable only.
#[inline(always)]
pub(crate) fn rk4_quat<V: Vector, L: Law<V>, O: Points<V> + ?Sized>(law: &L, load: &Load<V>, out: &mut O) {
    let weight = law.weight().map(V::cst);
    let h = load.step;
    let (half, sixth) = (0.5 * h, h / 6.0);
    let mut q = Quat::identity();
    let mut p = V::cst(DVec3::ZERO);
    let mut m = load.moment;
    for i in 0..load.segments {
        let (j, s) = (2 * i, i as f64 * h);
        let (q1, p1, m1) = quat_rate(law, load, weight, &q, p, m, j, s);
        let (q2, p2, m2) = quat_rate(
            law,
            load,
            weight,
            &q1.madd_f::<false>(half, &q),
            p1.scale(half) + p,
            m1.scale(half) + m,
            j + 1,
            s + half,
        );
        let (q3, p3, m3) = quat_rate(
            law,
            load,
            weight,
            &q2.madd_f::<false>(half, &q),
            p2.scale(half) + p,
            m2.scale(half) + m,
            j + 1,
            s + half,
        );
        let (q4, p4, m4) = quat_rate(
            law,
            load,
            weight,
            &q3.madd_f::<false>(h, &q),
            p3.scale(h) + p,
            m3.scale(h) + m,
            j + 2,
            s + h,
        );
        q = q2
            .add(&q3)
            .madd_f::<false>(2.0, &q1)
            .add(&q4)
            .madd_f::<false>(sixth, &q)
            .normalize();
        p += ((p2 + p3).scale(2.0) + p1 + p4).scale(sixth);
        if weight.is_some() {
            m += ((m2 + m3).scale(2.0) + m1 + m4).scale(sixth);
        }
        out.point(i + 1, &p, &q.rotation_unit());
    }
}
