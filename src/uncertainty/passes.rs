//! Every scheme's base-to-tip pass written once, generic over the scalar ([`Real`]):
//! with `f64` it is the plain map (the same operations as `src/estimator/kernels.rs` and
//! `body.rs`, without fused multiply-add), with a [`super::jet::Jet`] it is that map
//! and its exact derivative along the jet's directions (forward mode: every branch the
//! scheme takes is decided on the value, as the plain pass decides it, and each
//! operation carries its own derivative, so the sensitivity is that of the discrete map,
//! normalisations, projections, exponentials and Newton steps included).
//!
//! The plain kernels stay the hot path of the shape; these are the sensitivity path. A
//! unit test in `sensitivity.rs` checks that the value part of a jet pass reproduces the
//! plain estimator's shape to round-off for every scheme (it is the same map).

use glam::DVec3;

use super::jet::{M3, Q4, Real, V3};
use crate::discrete::tableau::{
    Butcher6, COS_SERIES, MAGNUS_POINTS, MAX_STAGES, SINC_SERIES, SQRT3_12, Tableau, hermite,
};
use crate::discrete::{CORRECTOR_HALVINGS, CORRECTOR_STEPS};
use crate::scheme::Scheme;

/// The constitutive law at the scheme's sample points.
#[derive(Clone, Copy)]
pub(crate) struct Law<'a, T> {
    /// Compliance `diag(k)^-1` in the scheme's unit, one entry (uniform) or one per point.
    pub comp: &'a [V3<T>],
    /// Intrinsic strain: none (empty), uniform (one) or one per point.
    pub hat: &'a [DVec3],
    /// Stretch and shear compliance, 1/N: none (empty), uniform (one) or one per point.
    pub ext: &'a [DVec3],
}

/// The entry of a per-point table at `j`: none (empty), uniform (one) or `v[j]`.
#[inline(always)]
pub(crate) fn pick<X: Copy>(v: &[X], j: usize) -> Option<X> {
    match v.len() {
        0 => None,
        1 => Some(v[0]),
        _ => Some(v[j]),
    }
}

impl<T: Real> Law<'_, T> {
    /// `theta = theta_hat + diag(k)^-1 b` at sample point `j`.
    #[inline(always)]
    fn strain(&self, j: usize, b: V3<T>) -> V3<T> {
        let k = if self.comp.len() == 1 {
            self.comp[0]
        } else {
            self.comp[j]
        };
        let t = k.mul_elem(b);
        match pick(self.hat, j) {
            Some(h) => t.add_cst(h),
            None => t,
        }
    }

    /// The intrinsic strain at `j` (zero for a straight rod).
    #[inline(always)]
    fn hat(&self, j: usize) -> DVec3 {
        pick(self.hat, j).unwrap_or(DVec3::ZERO)
    }

    /// The compliance at `j`.
    #[inline(always)]
    fn k(&self, j: usize) -> V3<T> {
        if self.comp.len() == 1 {
            self.comp[0]
        } else {
            self.comp[j]
        }
    }

    /// The centreline rate `F (e_x + C F^T n)`; `F e_x` for a Kirchhoff rod.
    #[inline(always)]
    fn tangent(&self, j: usize, rot: &M3<T>, n: V3<T>) -> V3<T> {
        match pick(self.ext, j) {
            Some(e) => rot.mul_vec(rot.local(n).mul_cst(e).add_cst(DVec3::X)),
            None => rot.x,
        }
    }

    /// `F v` with `v = e_x + C nu`, nu already in the body frame.
    #[inline(always)]
    fn body_tangent(&self, j: usize, rot: &M3<T>, nu: V3<T>) -> V3<T> {
        match pick(self.ext, j) {
            Some(e) => rot.mul_vec(nu.mul_cst(e).add_cst(DVec3::X)),
            None => rot.x,
        }
    }
}

/// What a pass needs beyond the law.
#[derive(Clone, Copy)]
pub(crate) struct Load<T> {
    /// Base force, N, base frame.
    pub force: V3<T>,
    /// Base moment about p0, N·m, base frame.
    pub moment: V3<T>,
    /// Weight per link (chains) or per length (integrators); `None` without.
    pub weight: Option<DVec3>,
    /// Segment length or step, m.
    pub step: f64,
    /// Segments.
    pub segments: usize,
    /// The squared bounds of the body-frame moment and force (`body_bounds` in
    /// `src/estimator/body.rs`), for the body-frame schemes.
    pub bounds: (f64, f64),
}

/// What a pass hands each point to: `out(i, p_i, F_i)`. A trait object, so that each
/// scheme's pass is compiled once per scalar, whoever reads its points.
pub(crate) type Out<'a, T> = dyn FnMut(usize, &V3<T>, &M3<T>) + 'a;

/// Runs `scheme`'s pass; `out(i, p_i, F_i)` for each point i = 1..=segments.
pub(crate) fn run<T: Real>(scheme: Scheme, law: &Law<T>, load: &Load<T>, out: &mut Out<T>) {
    match scheme {
        Scheme::Chain => links(law, load, out, |j, b| joint_rotation(law.strain(j, b))),
        Scheme::ChainCardan => links(law, load, out, |j, b| cardan_joint(law.k(j), law.hat(j), b)),
        Scheme::ChainExact => links(law, load, out, |j, b| {
            joint_rotation(exact_joint(law.k(j), law.hat(j), b))
        }),
        Scheme::ChainMid => chain_mid(law, load, out),
        Scheme::Rk4 => rk4(law, load, out),
        Scheme::Rk4Quat => rk4_quat(law, load, out),
        // magnus4-f32's sensitivity is that of the same scheme in f64 (f32 rounding has no derivative).
        Scheme::Magnus4 | Scheme::Magnus4F32 => magnus4(law, load, out),
        Scheme::Rk6 => body_rk::<Butcher6, T>(law, load, out),
    }
}

/// `Rx(t) Ry(n) Rz(b)` (paper eq. 23).
#[inline(always)]
fn joint_rotation<T: Real>(theta: V3<T>) -> M3<T> {
    joint_rotation_sc(theta.x.sin_cos(), theta.y.sin_cos(), theta.z.sin_cos())
}

#[inline(always)]
fn joint_rotation_sc<T: Real>((st, ct): (T, T), (sn, cn): (T, T), (sb, cb): (T, T)) -> M3<T> {
    M3::from_cols(
        V3::new(cn * cb, ct * sb + st * sn * cb, st * sb - ct * sn * cb),
        V3::new(-(cn * sb), ct * cb - st * sn * sb, st * cb + ct * sn * sb),
        V3::new(sn, -(st * cn), ct * cn),
    )
}

/// `exp([theta x])` by Rodrigues' formula, its series near zero (as `exp_rotation`).
#[inline(always)]
fn exp_rotation<T: Real>(theta: V3<T>) -> M3<T> {
    let phi2 = theta.length_squared();
    let one = T::cst(1.0);
    let (a, b, c) = if phi2.value() < 1e-8 {
        (
            one - phi2 * (1.0 / 6.0),
            T::cst(0.5) - phi2 * (1.0 / 24.0),
            one - phi2 * 0.5,
        )
    } else {
        let phi = phi2.sqrt();
        let (s, c) = phi.sin_cos();
        (s * phi.recip(), (one - c) * phi2.recip(), c)
    };
    let (x, y, z) = (theta.x, theta.y, theta.z);
    M3::from_cols(
        V3::new(c + b * x * x, b * x * y + a * z, b * x * z - a * y),
        V3::new(b * x * y - a * z, c + b * y * y, b * y * z + a * x),
        V3::new(b * x * z + a * y, b * y * z - a * x, c + b * z * z),
    )
}

/// The running force and moment past a straight segment `d` whose weight `w` acts at its centre.
#[inline(always)]
fn pass_segment<T: Real>(m: &mut V3<T>, n: &mut V3<T>, d: V3<T>, w: DVec3) {
    let wv = V3::cst(w);
    *m += d.scale(0.5).cross(wv) - d.cross(*n);
    *n -= wv;
}

/// The serial chain of `chain`, `chain-cardan` and `chain-exact` (one function each).
#[inline(never)]
fn links<T: Real>(law: &Law<T>, load: &Load<T>, out: &mut Out<T>, joint: impl Fn(usize, V3<T>) -> M3<T>) {
    let (f, mb) = (load.force, load.moment);
    let g = load.weight.is_some();
    let w = load.weight.unwrap_or(DVec3::ZERO);
    let mut rot = M3::identity();
    let mut p = V3::zero();
    let (mut n, mut m) = (f, mb);
    for j in 0..load.segments {
        let tau = if g { m } else { mb - p.cross(f) };
        rot = rot.mul_mat(&joint(j, rot.local(tau)));
        let d = law.tangent(j, &rot, if g { n } else { f }).scale(load.step);
        if g {
            pass_segment(&mut m, &mut n, d, w);
        }
        p += d;
        out(j + 1, &p, &rot);
    }
}

/// The Cardan joint balanced stage by stage (`cardan_joint`).
#[inline(always)]
fn cardan_joint<T: Real>(kinv: V3<T>, hat: DVec3, b: V3<T>) -> M3<T> {
    let t = kinv.x * b.x + hat.x;
    let (st, ct) = t.sin_cos();
    let n = kinv.y * (ct * b.y + st * b.z) + hat.y;
    let (sn, cn) = n.sin_cos();
    let z = kinv.z * (sn * b.x - st * cn * b.y + ct * cn * b.z) + hat.z;
    joint_rotation_sc((st, ct), (sn, cn), z.sin_cos())
}

/// The exact joint balance `g(theta)` and its Jacobian (`joint_balance`).
#[inline(always)]
fn joint_balance<T: Real>(theta: V3<T>, kd: V3<T>, hat: DVec3, b: V3<T>) -> (V3<T>, M3<T>) {
    let (st, ct) = theta.x.sin_cos();
    let (sn, cn) = theta.y.sin_cos();
    let u = kd.mul_elem(theta.add_cst(-hat));
    let z = T::cst(0.0);
    let a_n = V3::new(z, ct, st);
    let a_b = V3::new(sn, -(st * cn), ct * cn);
    let g = V3::new(u.x, z, z) + a_n * u.y + a_b * u.z - b;
    let da_n_dt = V3::new(z, -st, ct);
    let da_b_dt = V3::new(z, -(ct * cn), -(st * cn));
    let da_b_dn = V3::new(cn, st * sn, -(ct * sn));
    let jac = M3::from_cols(
        V3::new(kd.x, z, z) + da_n_dt * u.y + da_b_dt * u.z,
        a_n * kd.y + da_b_dn * u.z,
        a_b * kd.z,
    );
    (g, jac)
}

/// `chain-exact`'s guarded Newton corrector from eq. 34 (`exact_joint_steps`): the
/// same steps and halvings, each accepted or refused on the value of the residual, so
/// the derivative is that of the iterate the plain corrector returns.
#[inline(always)]
fn exact_joint<T: Real>(kinv: V3<T>, hat: DVec3, b: V3<T>) -> V3<T> {
    let cap = |x: T| {
        let r = x.recip();
        if r.value() > f64::MAX { T::cst(f64::MAX) } else { r }
    };
    let kd = V3::new(cap(kinv.x), cap(kinv.y), cap(kinv.z));
    // The same scaling as the plain corrector; the Newton steps do not depend on it, so
    // it is a constant here.
    let s = b.value().abs().max_element();
    let inv = if s > 1.0 { s.recip() } else { 1.0 };
    let (kd_s, b_s) = (kd.scale(inv), b.scale(inv));
    let mut theta = kinv.mul_elem(b).add_cst(hat);
    let (mut g, mut jac) = joint_balance(theta, kd_s, hat, b_s);
    let mut norm = g.value().length();
    'steps: for _ in 0..CORRECTOR_STEPS {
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
    theta
}

/// `chain-mid` (kernels.rs): rotation-vector joints at the link middles.
// Its own function (not inlined into `run`): the passes of all schemes in one body
// took LLVM minutes to optimise.
#[inline(never)]
fn chain_mid<T: Real>(law: &Law<T>, load: &Load<T>, out: &mut Out<T>) {
    let (f, mb) = (load.force, load.moment);
    let g = load.weight.is_some();
    let w = load.weight.unwrap_or(DVec3::ZERO);
    let half = 0.5 * load.step;
    let mut rot = M3::identity();
    let mut joint = law
        .tangent(0, &rot, if g { f - V3::cst(0.25 * w) } else { f })
        .scale(half);
    let (mut n, mut m) = (f, mb);
    if g {
        pass_segment(&mut m, &mut n, joint, 0.5 * w);
    }
    for j in 0..load.segments {
        let tau = if g { m } else { mb - joint.cross(f) };
        let b = rot.local(tau);
        let theta0 = law.strain(j, b);
        let theta = law.strain(j, b - theta0.cross(b).scale(0.5));
        rot = rot.mul_mat(&exp_rotation(theta));
        let d = law
            .tangent(j + 1, &rot, if g { n - V3::cst(0.5 * w) } else { f })
            .scale(half);
        out(j + 1, &(joint + d), &rot);
        if g {
            pass_segment(&mut m, &mut n, d.scale(2.0), w);
        }
        joint += d.scale(2.0);
    }
}

/// `F [theta x]`.
#[inline(always)]
fn frame_derivative<T: Real>(f: &M3<T>, th: V3<T>) -> M3<T> {
    M3::from_cols(
        f.y * th.z - f.z * th.y,
        f.z * th.x - f.x * th.z,
        f.x * th.y - f.y * th.x,
    )
}

/// The re-orthonormalisation of `rk4` (tangent first, then y and z alike).
#[inline(always)]
fn reorthonormalise<T: Real>(f: &M3<T>) -> M3<T> {
    let x = f.x.normalize();
    let u = f.y - x * x.dot(f.y);
    let v = f.z - x * x.dot(f.z);
    let y = (u + v.cross(x)).normalize();
    M3::from_cols(x, y, x.cross(y))
}

/// `rk4` (kernels.rs): classic RK4 on `(F, p, m)`, F re-orthonormalised after each step.
// Its own function (not inlined into `run`): the passes of all schemes in one body
// took LLVM minutes to optimise.
#[inline(never)]
fn rk4<T: Real>(law: &Law<T>, load: &Load<T>, out: &mut Out<T>) {
    let (f, mb) = (load.force, load.moment);
    let g = load.weight.is_some();
    let q = load.weight.unwrap_or(DVec3::ZERO);
    let h = load.step;
    let rate = |rot: &M3<T>, p: V3<T>, m: V3<T>, j: usize, s: f64| {
        let tau = if g { m } else { mb - p.cross(f) };
        let theta = law.strain(j, rot.local(tau));
        let n = if g { f - V3::cst(q * s) } else { f };
        let dp = law.tangent(j, rot, n);
        let dm = if g { n.cross(dp) } else { V3::zero() };
        (frame_derivative(rot, theta), dp, dm)
    };
    let half = 0.5 * h;
    let sixth = h / 6.0;
    let mut rot = M3::identity();
    let mut p = V3::zero();
    let mut m = mb;
    for i in 0..load.segments {
        let (j, s) = (2 * i, i as f64 * h);
        let (r1, p1, m1) = rate(&rot, p, m, j, s);
        let (r2, p2, m2) = rate(
            &r1.madd(half, &rot),
            p1.scale(half) + p,
            m1.scale(half) + m,
            j + 1,
            s + half,
        );
        let (r3, p3, m3) = rate(
            &r2.madd(half, &rot),
            p2.scale(half) + p,
            m2.scale(half) + m,
            j + 1,
            s + half,
        );
        let (r4, p4, m4) = rate(&r3.madd(h, &rot), p3.scale(h) + p, m3.scale(h) + m, j + 2, s + h);
        let sum = r2.add(&r3).madd(2.0, &r1.add(&r4));
        rot = reorthonormalise(&sum.madd(sixth, &rot));
        p = ((p2 + p3).scale(2.0) + (p1 + p4)).scale(sixth) + p;
        if g {
            m = ((m2 + m3).scale(2.0) + (m1 + m4)).scale(sixth) + m;
        }
        out(i + 1, &p, &rot);
    }
}

/// The rotation of a unit quaternion (glam's `DMat3::from_quat`, no normalisation).
#[inline(always)]
fn rotation_unit<T: Real>(q: &Q4<T>) -> M3<T> {
    let (x, y, z, w) = (q.v.x, q.v.y, q.v.z, q.w);
    let (x2, y2, z2) = (x + x, y + y, z + z);
    let (xx, xy, xz) = (x * x2, x * y2, x * z2);
    let (yy, yz, zz) = (y * y2, y * z2, z * z2);
    let (wx, wy, wz) = (w * x2, w * y2, w * z2);
    let one = T::cst(1.0);
    M3::from_cols(
        V3::new(one - (yy + zz), xy + wz, xz - wy),
        V3::new(xy - wz, one - (xx + zz), yz + wx),
        V3::new(xz + wy, yz - wx, one - (xx + yy)),
    )
}

/// `rk4-quat` (kernels.rs): RK4 with the frame as a quaternion, normalised each step.
// Its own function (not inlined into `run`): the passes of all schemes in one body
// took LLVM minutes to optimise.
#[inline(never)]
fn rk4_quat<T: Real>(law: &Law<T>, load: &Load<T>, out: &mut Out<T>) {
    let (f, mb) = (load.force, load.moment);
    let g = load.weight.is_some();
    let ql = load.weight.unwrap_or(DVec3::ZERO);
    let h = load.step;
    let rate = |q: &Q4<T>, p: V3<T>, m: V3<T>, j: usize, s: f64| {
        let rot = q.rotation();
        let tau = if g { m } else { mb - p.cross(f) };
        let theta = law.strain(j, rot.local(tau));
        let dq = q.rate(theta);
        let n = if g { f - V3::cst(ql * s) } else { f };
        let dp = law.tangent(j, &rot, n);
        let dm = if g { n.cross(dp) } else { V3::zero() };
        (dq, dp, dm)
    };
    let half = 0.5 * h;
    let sixth = h / 6.0;
    let mut q = Q4::identity();
    let mut p = V3::zero();
    let mut m = mb;
    for i in 0..load.segments {
        let (j, s) = (2 * i, i as f64 * h);
        let (q1, p1, m1) = rate(&q, p, m, j, s);
        let (q2, p2, m2) = rate(
            &q1.madd(half, &q),
            p + p1.scale(half),
            m + m1.scale(half),
            j + 1,
            s + half,
        );
        let (q3, p3, m3) = rate(
            &q2.madd(half, &q),
            p + p2.scale(half),
            m + m2.scale(half),
            j + 1,
            s + half,
        );
        let (q4, p4, m4) = rate(&q3.madd(h, &q), p + p3.scale(h), m + m3.scale(h), j + 2, s + h);
        let dq = q1.add(&q2.add(&q3).madd(2.0, &q4));
        q = dq.madd(sixth, &q).normalize();
        p += (p1 + (p2 + p3).scale(2.0) + p4).scale(sixth);
        if g {
            m += (m1 + (m2 + m3).scale(2.0) + m4).scale(sixth);
        }
        out(i + 1, &p, &rotation_unit(&q));
    }
}

/// The body-frame state's derivatives at one stage (`Rate` in body.rs).
#[derive(Clone, Copy)]
struct Rate<T> {
    mu: V3<T>,
    nu: V3<T>,
    q: Q4<T>,
    p: V3<T>,
}

impl<T: Real> Rate<T> {
    #[inline(always)]
    fn zero() -> Self {
        Self {
            mu: V3::zero(),
            nu: V3::zero(),
            q: Q4 {
                v: V3::zero(),
                w: T::cst(0.0),
            },
            p: V3::zero(),
        }
    }

    /// At sample point `j` (arc length `s`) of the state (mu, nu, q); with weight nu is
    /// `F^T (f - w s)`.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn at(law: &Law<T>, j: usize, force: V3<T>, w: Option<DVec3>, s: f64, mu: V3<T>, nu: V3<T>, q: &Q4<T>) -> Self {
        let theta = law.strain(j, mu);
        let rot = q.rotation();
        let nu = match w {
            Some(w) => rot.local(force - V3::cst(w * s)),
            None => nu,
        };
        let (dp, nu_x_v) = match pick(law.ext, j) {
            Some(e) => {
                let v = nu.mul_cst(e).add_cst(DVec3::X);
                (rot.mul_vec(v), nu.cross(v))
            }
            None => (rot.x, V3::new(T::cst(0.0), nu.z, -nu.y)),
        };
        Self {
            mu: mu.cross(theta) + nu_x_v,
            nu: if w.is_some() { V3::zero() } else { nu.cross(theta) },
            q: q.rate(theta),
            p: dp,
        }
    }
}

/// `v` brought back to the squared norm `bound2` if it left it (`clamp` in body.rs),
/// the factor a function of `v` too.
#[inline(always)]
fn clamp<T: Real>(v: V3<T>, bound2: f64) -> V3<T> {
    let n2 = v.length_squared();
    if n2.value() > bound2 {
        v * (n2.recip() * bound2).sqrt()
    } else {
        v
    }
}

/// `rk6` (body.rs `body_rk`): an explicit tableau on the body-frame state.
// Its own function (not inlined into `run`): the passes of all schemes in one body
// took LLVM minutes to optimise.
#[inline(never)]
fn body_rk<Tb: Tableau, T: Real>(law: &Law<T>, load: &Load<T>, out: &mut Out<T>) {
    let h = load.step;
    let g = load.weight.is_some();
    let mut mu = load.moment;
    let mut nu = load.force;
    let mut q = Q4::identity();
    let mut p = V3::zero();
    for i in 0..load.segments {
        let j0 = Tb::POINTS * i;
        let mut ks = [Rate::zero(); MAX_STAGES];
        let mut acc = Rate::zero();
        for st in 0..Tb::STAGES {
            let (mut ms, mut ns, mut qs) = (mu, nu, q);
            for (a, kj) in Tb::A[st].iter().zip(&ks) {
                if *a != 0.0 {
                    let c = *a * h;
                    ms = kj.mu.scale(c) + ms;
                    if !g {
                        ns = kj.nu.scale(c) + ns;
                    }
                    qs = kj.q.madd(c, &qs);
                }
            }
            let node = Tb::NODE[st];
            let s = (j0 + node) as f64 * h / Tb::POINTS as f64;
            let r = Rate::at(law, j0 + node, load.force, load.weight, s, ms, ns, &qs);
            ks[st] = r;
            let b = Tb::B[st];
            if b != 0.0 {
                acc.p = r.p.scale(b) + acc.p;
                acc.mu = r.mu.scale(b) + acc.mu;
                if !g {
                    acc.nu = r.nu.scale(b) + acc.nu;
                }
                acc.q = r.q.madd(b, &acc.q);
            }
        }
        p = acc.p.scale(h) + p;
        mu = clamp(acc.mu.scale(h) + mu, load.bounds.0);
        if !g {
            nu = clamp(acc.nu.scale(h) + nu, load.bounds.1);
        }
        q = acc.q.madd(h, &q).normalize();
        out(i + 1, &p, &rotation_unit(&q.normalize()));
    }
}

/// `exp` of a rotation vector as a unit quaternion (`exp_quat` in body.rs: the series
/// of cos y and sin(y)/y in `y² = (phi/2)²` up to phi = 1 rad, `sin_cos` beyond).
#[inline(always)]
fn exp_quat<T: Real>(w: V3<T>) -> Q4<T> {
    let y2 = w.length_squared() * 0.25;
    let (c, s) = if y2.value() < 0.25 {
        let (mut c, mut s) = (T::cst(COS_SERIES[0]), T::cst(SINC_SERIES[0]));
        for (a, b) in COS_SERIES[1..].iter().zip(&SINC_SERIES[1..]) {
            c = c * y2 + *a;
            s = s * y2 + *b;
        }
        (c, s)
    } else {
        let y = y2.sqrt();
        let (sy, cy) = y.sin_cos();
        (cy, sy * y.recip())
    };
    Q4 { v: w * (s * 0.5), w: c }
}

/// The fourth-order Magnus step from the strains at the two Gauss points.
#[inline(always)]
fn magnus_omega<T: Real>(h: f64, t1: V3<T>, t2: V3<T>) -> V3<T> {
    t1.cross(t2).scale(SQRT3_12 * h * h) + (t1 + t2).scale(0.5 * h)
}

/// `magnus4` (body.rs): RK4 on `(mu, nu)`, the frame by the fourth-order Magnus step
/// from Hermite-interpolated strains, the position by Simpson's rule.
// Its own function (not inlined into `run`): the passes of all schemes in one body
// took LLVM minutes to optimise.
#[inline(never)]
fn magnus4<T: Real>(law: &Law<T>, load: &Load<T>, out: &mut Out<T>) {
    const M: usize = MAGNUS_POINTS.len();
    const MID: [f64; 4] = hermite(0.5);
    const HALF_1: [f64; 4] = hermite(MAGNUS_POINTS[1]);
    const HALF_2: [f64; 4] = hermite(MAGNUS_POINTS[2]);
    const GAUSS_1: [f64; 4] = hermite(MAGNUS_POINTS[3]);
    const GAUSS_2: [f64; 4] = hermite(MAGNUS_POINTS[5]);
    let h = load.step;
    let f = load.force;
    let g = load.weight.is_some();
    let w = load.weight.unwrap_or(DVec3::ZERO);
    let (mut mu, mut nu) = (load.moment, f);
    let mut q = Q4::identity();
    let mut rot = M3::identity();
    let mut p = V3::zero();
    let half = 0.5 * h;
    let six = h / 6.0;
    let force_in = |rot: &M3<T>, nu: V3<T>, s: f64| if g { rot.local(f - V3::cst(w * s)) } else { nu };
    let hermite_at = |c: [f64; 4], y0: V3<T>, d0: V3<T>, y1: V3<T>, d1: V3<T>| {
        (y0.scale(c[0]) + d0.scale(h * c[1])) + (y1.scale(c[2]) + d1.scale(h * c[3]))
    };
    for i in 0..load.segments {
        let (j0, s0) = (M * i, i as f64 * h);
        let stage = |j: usize, s: f64, mu: V3<T>, nu: V3<T>, q: &Q4<T>| Rate::at(law, j, f, load.weight, s, mu, nu, q);
        let k1 = stage(j0, s0, mu, nu, &q);
        let k2 = stage(
            j0 + 4,
            s0 + half,
            k1.mu.scale(half) + mu,
            k1.nu.scale(half) + nu,
            &k1.q.madd(half, &q),
        );
        let k3 = stage(
            j0 + 4,
            s0 + half,
            k2.mu.scale(half) + mu,
            k2.nu.scale(half) + nu,
            &k2.q.madd(half, &q),
        );
        let k4 = stage(
            j0 + M,
            s0 + h,
            k3.mu.scale(h) + mu,
            k3.nu.scale(h) + nu,
            &k3.q.madd(h, &q),
        );
        let mu1 = ((k2.mu + k3.mu).scale(2.0) + (k1.mu + k4.mu)).scale(six) + mu;
        let nu1 = if g {
            nu
        } else {
            ((k2.nu + k3.nu).scale(2.0) + (k1.nu + k4.nu)).scale(six) + nu
        };
        let (mu1, nu1) = (
            clamp(mu1, load.bounds.0),
            if g { nu1 } else { clamp(nu1, load.bounds.1) },
        );
        let g1 = law.strain(j0 + 3, hermite_at(GAUSS_1, mu, k1.mu, mu1, k4.mu));
        let g2 = law.strain(j0 + 5, hermite_at(GAUSS_2, mu, k1.mu, mu1, k4.mu));
        let q1 = q.mul(&exp_quat(magnus_omega(h, g1, g2)));
        let q1 = q1.times(T::cst(1.5) - q1.length_squared() * 0.5);
        let rot1 = rotation_unit(&q1);
        let t1 = law.strain(j0 + 1, hermite_at(HALF_1, mu, k1.mu, mu1, k4.mu));
        let t2 = law.strain(j0 + 2, hermite_at(HALF_2, mu, k1.mu, mu1, k4.mu));
        let rot_mid = rotation_unit(&q.mul(&exp_quat(magnus_omega(half, t1, t2))));
        let nu_mid = if g {
            force_in(&rot_mid, nu, s0 + half)
        } else {
            hermite_at(MID, nu, k1.nu, nu1, k4.nu)
        };
        let d0 = law.body_tangent(j0, &rot, force_in(&rot, nu, s0));
        let dm = law.body_tangent(j0 + 4, &rot_mid, nu_mid);
        let d1 = law.body_tangent(j0 + M, &rot1, force_in(&rot1, nu1, s0 + h));
        p = (dm.scale(4.0) + (d0 + d1)).scale(six) + p;
        (mu, nu, q, rot) = (mu1, nu1, q1, rot1);
        out(i + 1, &p, &rot);
    }
}
