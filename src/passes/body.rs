//! The body-frame passes (`magnus4`, `magnus4-f32`, `rk6`):
//! the rod in its own (material, body) frame, where the constitutive law needs no
//! transpose and, without weight, the moment's equation does not involve the frame.
//!
//! State per point: the material moment `mu = F^T m`, the material force
//! `nu = F^T n`, the frame as a quaternion `q` (`F = R(q)`) and the position p
//! (docs/MODEL.md, "The body-frame schemes"):
//!
//! ```text
//! theta = theta_hat + diag(k)^-1 mu            (the law, no transpose)
//! v     = e_x + C nu                           (stretch and shear; e_x without)
//! mu'   = mu x theta + nu x v                  (m' = n x p' seen from the body)
//! nu'   = nu x theta                           (n' = 0; with weight nu = F^T (f - w s), exact)
//! q'    = q (0, theta) / 2                     (F' = F [theta x])
//! p'    = F v
//! ```
//!
//! One step is the tableau's stages of [`Rate::at`], each stage's state built from the
//! tableau's row; p is no stage input (nothing depends on it), so it is only summed.
//! The quaternion is normalised once per step.

use glam::DVec3;

use super::{Load, Points, body_centreline_rate, section};
use crate::discrete::law::Law;
use crate::discrete::tableau::{
    Butcher6, COS_SERIES, MAGNUS_POINTS, MAX_STAGES, SINC_SERIES, SQRT3_12, Tableau, hermite,
};
use crate::number::{Mat, Quat, Real, Vector};

/// The squared bounds of the body-frame moment and force, `|mu| = |m|` and
/// `|nu| = |n|`: `|n| <= |f_b| + |q| L` and `|m| <= |m_b| + max|n| max|p|`, with
/// `|p| <= L (1 + C_max max|n|)`. The exact solution stays inside; a step that does
/// not resolve the bending (several radians) can leave it, and RK4's growth there
/// (`(h theta)^4 / 24` a step) would overflow within a few steps: a state beyond
/// twice the bound is brought back to it (never where the steps resolve the rod), so
/// the shape stays finite and is flagged `unresolved`, as `rk4`'s is.
#[inline(always)]
fn body_bounds<V: Vector, L: Law<V>>(law: &L, load: &Load<V>) -> (f64, f64) {
    let length = load.step * load.segments as f64;
    let weight = law.weight().unwrap_or(DVec3::ZERO);
    let n = load.force.value().length() + weight.length() * length;
    let m = load.moment.value().length() + n * length * (1.0 + law.max_extension() * n);
    // Twice the bounds: RK4's drift of |nu| (at its truncation error) never reaches them.
    (4.0 * m * m, 4.0 * n * n)
}

/// `v` brought back to the squared norm `bound2` if it left it ([`body_bounds`]); a
/// branch never taken where the steps resolve the rod (the factor a function of `v`).
#[inline(always)]
fn clamp<V: Vector>(v: V, bound2: f64) -> V {
    let n2 = v.length_squared();
    if n2.value() > bound2 {
        v * n2.recip().scale(bound2).sqrt()
    } else {
        v
    }
}

/// Derivatives of the body-frame state at one stage (module docs).
#[derive(Clone, Copy)]
pub(crate) struct Rate<V: Vector> {
    /// `mu'`.
    pub mu: V,
    /// `nu'` (zero with weight: nu is then known in closed form).
    pub nu: V,
    /// `q'`.
    pub q: Quat<V>,
    /// `p'`.
    pub p: V,
}

impl<V: Vector> Rate<V> {
    #[inline(always)]
    fn zero() -> Self {
        let z = V::cst(DVec3::ZERO);
        Self {
            mu: z,
            nu: z,
            q: Quat::zero(),
            p: z,
        }
    }

    /// The derivatives at sample point `j` (arc length `s`) of the state (mu, nu, q);
    /// with weight (`w` per unit length) nu is `F^T (f - w s)`.
    #[inline(always)]
    fn at<L: Law<V>, const FMA: bool>(law: &L, j: usize, force: V, s: f64, mu: V, nu: V, q: &Quat<V>) -> Self {
        let rot = q.rotation();
        let nu = match law.weight() {
            Some(w) => rot.local(V::cst(w).madd_f::<FMA>(-s, force)),
            None => nu,
        };
        let (theta, _, pull) = section::<V, L, FMA>(law, j, mu, nu);
        let (dp, nu_x_v) = match law.extension(j) {
            Some(e) => {
                // The backbone stretches under its own force; the section's balance
                // takes the total.
                let v = (nu - pull).mul_cst_add::<FMA>(e, DVec3::X);
                (rot.mul_vec(v), nu.cross(v))
            }
            None => {
                // nu x e_x = (0, nu_z, -nu_y)
                let (_, y, z) = nu.xyz();
                (rot.x, V::new(V::R::cst(0.0), z, -y))
            }
        };
        Self {
            mu: mu.cross(theta) + nu_x_v,
            nu: if law.weight().is_some() {
                V::cst(DVec3::ZERO)
            } else {
                nu.cross(theta)
            },
            q: q.rate(theta),
            p: dp,
        }
    }
}

/// One body-frame pass of tableau `T`: `load.segments` steps of length `load.step`.
#[inline(always)]
pub(crate) fn body_rk<T: Tableau, V: Vector, L: Law<V>, const FMA: bool, O: Points<V> + ?Sized>(
    law: &L,
    load: &Load<V>,
    out: &mut O,
) {
    let h = load.step;
    let weighted = law.weight().is_some();
    let (mut mu, mut nu) = (load.moment, load.force);
    let mut q = Quat::identity();
    let mut p = V::cst(DVec3::ZERO);
    let bound = body_bounds(law, load);
    for i in 0..load.segments {
        let j0 = T::POINTS * i;
        let mut ks = [Rate::<V>::zero(); MAX_STAGES];
        let mut acc = Rate::zero();
        for st in 0..T::STAGES {
            let (mut ms, mut ns, mut qs) = (mu, nu, q);
            for (a, kj) in T::A[st].iter().zip(&ks) {
                if *a != 0.0 {
                    let c = *a * h;
                    ms = kj.mu.madd_f::<FMA>(c, ms);
                    if !weighted {
                        ns = kj.nu.madd_f::<FMA>(c, ns);
                    }
                    qs = kj.q.madd_f::<FMA>(c, &qs);
                }
            }
            let node = T::NODE[st];
            // The stage's arc length, for the weight's closed-form force.
            let s = (j0 + node) as f64 * h / T::POINTS as f64;
            let r = Rate::at::<L, FMA>(law, j0 + node, load.force, s, ms, ns, &qs);
            ks[st] = r;
            let b = T::B[st];
            if b != 0.0 {
                acc.p = r.p.madd_f::<FMA>(b, acc.p);
                acc.mu = r.mu.madd_f::<FMA>(b, acc.mu);
                if !weighted {
                    acc.nu = r.nu.madd_f::<FMA>(b, acc.nu);
                }
                acc.q = r.q.madd_f::<FMA>(b, &acc.q);
            }
        }
        p = acc.p.madd_f::<FMA>(h, p);
        mu = clamp(acc.mu.madd_f::<FMA>(h, mu), bound.0);
        if !weighted {
            nu = clamp(acc.nu.madd_f::<FMA>(h, nu), bound.1);
        }
        q = acc.q.madd_f::<FMA>(h, &q).normalize();
        out.point_quat(i + 1, &p, &q.rotation_unit(), &q);
    }
}

/// `rk6`: [`body_rk`] with Butcher's sixth-order tableau.
#[inline(always)]
pub(crate) fn rk6<V: Vector, L: Law<V>, const FMA: bool, O: Points<V> + ?Sized>(law: &L, load: &Load<V>, out: &mut O) {
    body_rk::<Butcher6, V, L, FMA, O>(law, load, out)
}

/// `exp` of the rotation vector `w` as a unit quaternion: `(sin(phi/2) w / phi,
/// cos(phi/2))`, by the series of cos y and sin(y)/y in `y^2 = (phi/2)^2` up to
/// phi = 1 rad (the first omitted terms are below 1e-18), by `sin_cos` beyond.
#[inline(always)]
fn exp_quat<V: Vector, const FMA: bool>(w: V) -> Quat<V> {
    let y2 = w.length_squared().scale(0.25);
    let (c, s) = if y2.value() < 0.25 {
        let (mut c, mut s) = (V::R::cst(COS_SERIES[0]), V::R::cst(SINC_SERIES[0]));
        for (a, b) in COS_SERIES[1..].iter().zip(&SINC_SERIES[1..]) {
            c = c.madd_cst::<FMA>(y2, *a);
            s = s.madd_cst::<FMA>(y2, *b);
        }
        (c, s)
    } else {
        let y = y2.sqrt();
        let (sy, cy) = y.sin_cos();
        (cy, sy * y.recip())
    };
    Quat {
        v: w * s.scale(0.5),
        w: c,
    }
}

/// The fourth-order Magnus step over `[0, h]` from the strains at its two Gauss
/// points, `t1` the earlier: `(h/2)(t1 + t2) + (sqrt(3)/12) h^2 t1 x t2` (for
/// `F' = F [theta x]` the commutator enters as `+[A1, A2]`).
#[inline(always)]
fn magnus_omega<V: Vector, const FMA: bool>(h: f64, t1: V, t2: V) -> V {
    t1.cross(t2).madd_f::<FMA>(SQRT3_12 * h * h, (t1 + t2).scale(0.5 * h))
}

/// The Hermite cubic through `(y0, d0)` and `(y1, d1)` at the ends of a step `h`, at
/// the fraction whose weights are `c`.
#[inline(always)]
fn hermite_at<V: Vector>(c: [f64; 4], h: f64, (y0, d0): (V, V), (y1, d1): (V, V)) -> V {
    (y0.scale(c[0]) + d0.scale(h * c[1])) + (y1.scale(c[2]) + d1.scale(h * c[3]))
}

/// `magnus4`'s RK4 on `(mu, nu)` over one step from arc length `s0`, sample points
/// from `j0`: the first and last stages' rates of `(mu, nu)` and the state at the
/// step's end (clamped).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn magnus_rk4<V: Vector, L: Law<V>, const FMA: bool>(
    law: &L,
    load: &Load<V>,
    j0: usize,
    s0: f64,
    (mu, nu, q): (V, V, &Quat<V>),
    bound: (f64, f64),
) -> ((V, V), (V, V), V, V) {
    const M: usize = MAGNUS_POINTS.len();
    let (h, half) = (load.step, 0.5 * load.step);
    let stage = |j: usize, s: f64, mu: V, nu: V, q: &Quat<V>| Rate::at::<L, FMA>(law, j, load.force, s, mu, nu, q);
    let k1 = stage(j0, s0, mu, nu, q);
    let k2 = stage(
        j0 + 4,
        s0 + half,
        k1.mu.madd_f::<FMA>(half, mu),
        k1.nu.madd_f::<FMA>(half, nu),
        &k1.q.madd_f::<FMA>(half, q),
    );
    let k3 = stage(
        j0 + 4,
        s0 + half,
        k2.mu.madd_f::<FMA>(half, mu),
        k2.nu.madd_f::<FMA>(half, nu),
        &k2.q.madd_f::<FMA>(half, q),
    );
    let k4 = stage(
        j0 + M,
        s0 + h,
        k3.mu.madd_f::<FMA>(h, mu),
        k3.nu.madd_f::<FMA>(h, nu),
        &k3.q.madd_f::<FMA>(h, q),
    );
    let six = h / 6.0;
    let sum = |a: V, b: V, c: V, d: V, y: V| (b + c).madd_f::<FMA>(2.0, a + d).madd_f::<FMA>(six, y);
    let mu1 = clamp(sum(k1.mu, k2.mu, k3.mu, k4.mu, mu), bound.0);
    let nu1 = match law.weight() {
        Some(_) => nu,
        None => clamp(sum(k1.nu, k2.nu, k3.nu, k4.nu, nu), bound.1),
    };
    ((k1.mu, k1.nu), (k4.mu, k4.nu), mu1, nu1)
}

/// The centreline rate `F v` at sample point `j` from the section's total body-frame
/// moment and force: the backbone's force, less the tendons' pull, stretches it
/// ([`section`], solved only for a rod with both tendons and stretch).
#[inline(always)]
fn backbone_rate<V: Vector, L: Law<V>, const FMA: bool>(law: &L, j: usize, rot: &Mat<V>, mu: V, nu: V) -> V {
    let nu_b = match (law.tendons(), law.extension(j)) {
        (Some(_), Some(_)) => nu - section::<V, L, FMA>(law, j, mu, nu).2,
        _ => nu,
    };
    body_centreline_rate::<V, L, FMA>(law, j, rot, nu_b)
}

/// `magnus4`: the frame advanced on the rotation group by the fourth-order Magnus step,
/// `F_(i+1) = F_i exp([Omega x])` with the strain at the step's two Gauss points, made
/// explicit by the body-frame moment: `(mu, nu)` is advanced by classic RK4 (whose
/// stages need no frame unless the rod has weight) and interpolated at the Gauss points
/// by the Hermite cubic through its values and derivatives at the step's ends (the end
/// derivative from RK4's last stage, off by O(h^3), moves the interpolant by O(h^4)).
/// The position: Simpson's rule of `p' = F v`, the middle frame from a Magnus step over
/// the first half. Frames are exact rotations (products of unit exponentials).
#[inline(always)]
pub(crate) fn magnus4<V: Vector, L: Law<V>, const FMA: bool, O: Points<V> + ?Sized>(
    law: &L,
    load: &Load<V>,
    out: &mut O,
) {
    const M: usize = MAGNUS_POINTS.len();
    const MID: [f64; 4] = hermite(0.5);
    const HALF_1: [f64; 4] = hermite(MAGNUS_POINTS[1]);
    const HALF_2: [f64; 4] = hermite(MAGNUS_POINTS[2]);
    const GAUSS_1: [f64; 4] = hermite(MAGNUS_POINTS[3]);
    const GAUSS_2: [f64; 4] = hermite(MAGNUS_POINTS[5]);
    let (h, half) = (load.step, 0.5 * load.step);
    let f = load.force;
    let weight = law.weight().map(V::cst);
    // The body-frame force where the frame is known: exact with weight.
    let force_in = |rot: &Mat<V>, nu: V, s: f64| weight.map_or(nu, |w| rot.local(w.madd_f::<FMA>(-s, f)));
    let bound = body_bounds(law, load);
    let (mut mu, mut nu) = (load.moment, f);
    let mut q = Quat::identity();
    let mut rot = Mat::identity();
    let mut p = V::cst(DVec3::ZERO);
    for i in 0..load.segments {
        let (j0, s0) = (M * i, i as f64 * h);
        let ((k1_mu, k1_nu), (k4_mu, k4_nu), mu1, nu1) =
            magnus_rk4::<V, L, FMA>(law, load, j0, s0, (mu, nu, &q), bound);
        let mu_at = |c: [f64; 4]| hermite_at(c, h, (mu, k1_mu), (mu1, k4_mu));
        // The body force where only tendons read it (their tangent, with stretch and
        // shear): interpolated like the moment; with weight, in the step's first frame
        // (docs/MODEL.md: first order in that coupling alone).
        let nu_at = |c: [f64; 4], at: f64| match weight {
            Some(_) => force_in(&rot, nu, s0 + at * h),
            None => hermite_at(c, h, (nu, k1_nu), (nu1, k4_nu)),
        };
        let moment_at = |c: [f64; 4], at: f64, j: usize| section::<V, L, FMA>(law, j, mu_at(c), nu_at(c, at)).0;
        let (g1, g2) = (
            moment_at(GAUSS_1, MAGNUS_POINTS[3], j0 + 3),
            moment_at(GAUSS_2, MAGNUS_POINTS[5], j0 + 5),
        );
        let q1 = q.mul(&exp_quat::<V, FMA>(magnus_omega::<V, FMA>(h, g1, g2)));
        // Unit to round-off already; one Newton step keeps it there over millions of steps.
        let q1 = q1.times(V::R::cst(1.5) - q1.length_squared().scale(0.5));
        let rot1 = q1.rotation_unit();
        let (t1, t2) = (
            moment_at(HALF_1, MAGNUS_POINTS[1], j0 + 1),
            moment_at(HALF_2, MAGNUS_POINTS[2], j0 + 2),
        );
        let rot_mid = q
            .mul(&exp_quat::<V, FMA>(magnus_omega::<V, FMA>(half, t1, t2)))
            .rotation_unit();
        let nu_mid = match weight {
            Some(_) => force_in(&rot_mid, nu, s0 + half),
            None => hermite_at(MID, h, (nu, k1_nu), (nu1, k4_nu)),
        };
        let d0 = backbone_rate::<V, L, FMA>(law, j0, &rot, mu, force_in(&rot, nu, s0));
        let dm = backbone_rate::<V, L, FMA>(law, j0 + 4, &rot_mid, mu_at(MID), nu_mid);
        let d1 = backbone_rate::<V, L, FMA>(law, j0 + M, &rot1, mu1, force_in(&rot1, nu1, s0 + h));
        p = dm.madd_f::<FMA>(4.0, d0 + d1).madd_f::<FMA>(h / 6.0, p);
        (mu, nu, q, rot) = (mu1, nu1, q1, rot1);
        out.point_quat(i + 1, &p, &rot, &q);
    }
}
