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
//! One step is `T::STAGES` evaluations of the per-stage function (`BodyRate::at`,
//! generic over the law, weight and fused multiply-add), each stage's state built
//! from the tableau's row; p is no stage input (nothing depends on it), so it is
//! only summed. The quaternion is normalised once per step. The same layout as the
//! uncertainty's sensitivity passes (`uncertainty::passes`): the state is `(mu, nu, q)` plus p, the
//! stage derivative a `BodyRate`, the step a fold of stages over a tableau.

use glam::{DMat3, DQuat, DVec3, DVec4, Mat3A, Quat, Vec3A, Vec4};

use crate::discrete::law::{Compliance, Extension, Intrinsic};
use crate::discrete::tableau::{COS_SERIES, MAGNUS_POINTS, MAX_STAGES, SINC_SERIES, SQRT3_12, Tableau, hermite};
use crate::shape::RodShape;
use crate::wrench::BaseWrench;

/// `self * a + b`, fused (one rounding, one instruction) when `FMA`: only inside a
/// `#[target_feature(enable = "fma")]` pass, where it is an instruction (elsewhere
/// `mul_add` is a slow software call).
pub(crate) trait Madd: Copy {
    /// `self * a + b`.
    fn madd<const FMA: bool>(self, a: Self, b: Self) -> Self;
}

macro_rules! impl_madd {
    ($($t:ty),*) => {$(
        impl Madd for $t {
            #[inline(always)]
            fn madd<const FMA: bool>(self, a: Self, b: Self) -> Self {
                if FMA { self.mul_add(a, b) } else { self * a + b }
            }
        }
    )*};
}
impl_madd!(f64, f32, DVec3, DVec4);

/// glam's four-lane f32 types: one `vfmadd` on the whole register when fused
/// (glam's own `mul_add` splits the lanes unless built with `target-feature=+fma`).
macro_rules! impl_madd_lanes {
    ($($t:ty),*) => {$(
        impl Madd for $t {
            #[inline(always)]
            fn madd<const FMA: bool>(self, a: Self, b: Self) -> Self {
                #[cfg(target_arch = "x86_64")]
                if FMA {
                    use std::arch::x86_64::{__m128, _mm_fmadd_ps};
                    let (x, y, z): (__m128, __m128, __m128) = (self.into(), a.into(), b.into());
                    // SAFETY: `FMA` is true only inside the fused kernels, compiled with
                    // FMA enabled and run only where the CPU has it (estimator/mod.rs).
                    return unsafe { _mm_fmadd_ps(x, y, z) }.into();
                }
                self * a + b
            }
        }
    )*};
}
impl_madd_lanes!(Vec3A, Vec4);

/// The squared bounds of the body-frame moment and force, `|mu| = |m|` and
/// `|nu| = |n|`: `|n| <= |f_b| + |q| L` and `|m| <= |m_b| + max|n| max|p|`, with
/// `|p| <= L (1 + C_max max|n|)`. The exact solution stays inside; a step that does
/// not resolve the bending (several radians) can leave it, and RK4's growth there
/// (`(h theta)^4 / 24` a step) would overflow within a few steps: a state beyond
/// twice the bound is brought back to it (never where the steps resolve the rod), so
/// the shape stays finite and is flagged `unresolved`, as `rk4`'s is.
#[inline(always)]
pub(crate) fn body_bounds<E: Extension>(e: &E, load: &BaseWrench, weight: DVec3, length: f64) -> (f64, f64) {
    let n = load.force.length() + weight.length() * length;
    let m = load.moment.length() + n * length * (1.0 + e.max_compliance() * n);
    // Twice the bounds: RK4's drift of |nu| (at its truncation error) never reaches them.
    (4.0 * m * m, 4.0 * n * n)
}

/// Between the law's f64 data and a pass's lanes.
trait Lanes: Copy {
    /// The wide form.
    type Wide;
    /// From f64 (rounded to nearest for f32).
    fn narrow(v: Self::Wide) -> Self;
    /// To f64 (exact).
    fn widen(self) -> Self::Wide;
}

impl Lanes for DVec3 {
    type Wide = DVec3;
    #[inline(always)]
    fn narrow(v: DVec3) -> Self {
        v
    }
    #[inline(always)]
    fn widen(self) -> DVec3 {
        self
    }
}

impl Lanes for DVec4 {
    type Wide = DVec4;
    #[inline(always)]
    fn narrow(v: DVec4) -> Self {
        v
    }
    #[inline(always)]
    fn widen(self) -> DVec4 {
        self
    }
}

impl Lanes for Vec3A {
    type Wide = DVec3;
    #[inline(always)]
    fn narrow(v: DVec3) -> Self {
        v.as_vec3a()
    }
    #[inline(always)]
    fn widen(self) -> DVec3 {
        self.as_dvec3()
    }
}

impl Lanes for Vec4 {
    type Wide = DVec4;
    #[inline(always)]
    fn narrow(v: DVec4) -> Self {
        v.as_vec4()
    }
    #[inline(always)]
    fn widen(self) -> DVec4 {
        self.as_dvec4()
    }
}

/// The body-frame passes and their per-stage function, written once for f64
/// (`glam::DVec3`) and once for f32 (`glam::Vec3A`, SIMD lanes); the law's data
/// stays f64 and is rounded per use in the f32 passes, which publish f64 shapes.
macro_rules! passes {
    ($module:ident, $real:ty, $v3:ty, $v4:ty, $m3:ty, $quat:ty) => {
        #[allow(clippy::unnecessary_cast, reason = "the same code in f64 and f32")]
        pub(crate) mod $module {
            use super::*;

            type Real = $real;
            type V3 = $v3;
            type V4 = $v4;
            type M3 = $m3;

            /// Derivatives of the body-frame state at one stage (module docs).
            #[derive(Clone, Copy)]
            pub(crate) struct Rate {
                /// `mu'`.
                pub mu: V3,
                /// `nu'` (zero with weight: nu is then known in closed form).
                pub nu: V3,
                /// `q'` as (x, y, z, w).
                pub q: V4,
                /// `p'`.
                #[allow(dead_code, reason = "read by rk6, which has no f32 build")]
                pub p: V3,
            }

            impl Rate {
                /// The derivatives at sample point `j` (arc length `s`) of the state
                /// (mu, nu, q); with weight (`G`, `w` per unit length) nu is `F^T (f - w s)`.
                #[inline(always)]
                #[allow(clippy::too_many_arguments)]
                pub(crate) fn at<K: Compliance, H: Intrinsic, E: Extension, const G: bool, const FMA: bool>(
                    k: &K,
                    hat: &H,
                    e: &E,
                    j: usize,
                    (force, w, s): (V3, V3, Real),
                    mu: V3,
                    nu: V3,
                    q: V4,
                ) -> Self {
                    let theta = strain::<K, H, FMA>(k, hat, j, mu);
                    let (x, y, z, qw) = (q.x, q.y, q.z, q.w);
                    // R(q / |q|): a stage quaternion is off the unit sphere by O(h^2).
                    let sc = 2.0 / q.length_squared();
                    let (xx, yy, zz) = (sc * x * x, sc * y * y, sc * z * z);
                    let (xy, xz, yz) = (sc * x * y, sc * x * z, sc * y * z);
                    let (wx, wy, wz) = (sc * qw * x, sc * qw * y, sc * qw * z);
                    let c0 = V3::new(1.0 - yy - zz, xy + wz, xz - wy);
                    let c1 = V3::new(xy - wz, 1.0 - xx - zz, yz + wx);
                    let c2 = V3::new(xz + wy, yz - wx, 1.0 - xx - yy);
                    let nu = if G {
                        // F^T n with n = f - w s: the rows of F^T are F's columns.
                        let n = (-w).madd::<FMA>(V3::splat(s), force);
                        V3::new(c0.dot(n), c1.dot(n), c2.dot(n))
                    } else {
                        nu
                    };
                    let (dp, nu_x_v) = if E::PRESENT {
                        let v = V3::narrow(e.at(j)).madd::<FMA>(nu, V3::X);
                        (c0 * v.x + c1 * v.y + c2 * v.z, nu.cross(v))
                    } else {
                        // nu x e_x = (0, nu_z, -nu_y)
                        (c0, V3::new(0.0, nu.z, -nu.y))
                    };
                    let dmu = mu.cross(theta) + nu_x_v;
                    let dnu = if G { V3::ZERO } else { nu.cross(theta) };
                    // q (0, theta) / 2 = (w theta + q_v x theta, -q_v . theta) / 2
                    let qv = V3::new(x, y, z);
                    let t = (theta * qw + qv.cross(theta)) * 0.5;
                    let dq = V4::new(t.x, t.y, t.z, -0.5 * qv.dot(theta));
                    Self {
                        mu: dmu,
                        nu: dnu,
                        q: dq,
                        p: dp,
                    }
                }
            }

            /// `v` brought back to the squared norm `bound2` if it left it (module docs:
            /// `body_bounds`); a branch never taken where the steps resolve the rod.
            #[inline(always)]
            pub(crate) fn clamp(v: V3, bound2: f64) -> V3 {
                let n2 = v.length_squared() as f64;
                if n2 > bound2 {
                    v * ((bound2 / n2).sqrt() as Real)
                } else {
                    v
                }
            }

            /// The strain `theta_hat + diag(k)^-1 mu` at sample point `j`.
            #[inline(always)]
            pub(crate) fn strain<K: Compliance, H: Intrinsic, const FMA: bool>(k: &K, hat: &H, j: usize, mu: V3) -> V3 {
                if H::PRESENT {
                    V3::narrow(k.at(j)).madd::<FMA>(mu, V3::narrow(hat.at(j)))
                } else {
                    V3::narrow(k.at(j)) * mu
                }
            }

            /// The published frame: the quaternion normalised in f64 and turned into a
            /// rotation matrix in f64 (a rotation to round-off in either precision).
            #[inline(always)]
            pub(crate) fn publish(q: V4) -> DMat3 {
                DMat3::from_quat(DQuat::from_vec4(q.widen()).normalize())
            }

            /// The published frame of a step ending with the unit quaternion `q` and
            /// its rotation `rot`: `rot` itself in f64, from `q` in f64 in f32.
            #[inline(always)]
            fn publish_rotation(rot: &M3, q: V4) -> DMat3 {
                if size_of::<Real>() == 8 {
                    DMat3::from_cols(rot.x_axis.widen(), rot.y_axis.widen(), rot.z_axis.widen())
                } else {
                    publish(q)
                }
            }

            /// `exp` of the rotation vector `w` as a unit quaternion (x, y, z, w):
            /// `(sin(phi/2) w / phi, cos(phi/2))`, by the series of cos y and sin(y)/y
            /// in `y^2 = (phi/2)^2` up to phi = 1 rad (the first omitted terms are
            /// below 1e-18), by `sin_cos` beyond.
            #[inline(always)]
            fn exp_quat<const FMA: bool>(w: V3) -> V4 {
                let y2 = 0.25 * w.length_squared();
                let (c, s) = if y2 < 0.25 {
                    let (mut c, mut s) = (COS_SERIES[0] as Real, SINC_SERIES[0] as Real);
                    for (a, b) in COS_SERIES[1..].iter().zip(&SINC_SERIES[1..]) {
                        c = c.madd::<FMA>(y2, *a as Real);
                        s = s.madd::<FMA>(y2, *b as Real);
                    }
                    (c, s)
                } else {
                    let y = y2.sqrt();
                    let (sy, cy) = y.sin_cos();
                    (cy, sy / y)
                };
                let v = w * (0.5 * s);
                V4::new(v.x, v.y, v.z, c)
            }

            /// The Hamilton product `a b` of quaternions stored (x, y, z, w).
            #[inline(always)]
            fn qmul(a: V4, b: V4) -> V4 {
                V4::new(
                    a.w * b.x + a.x * b.w + a.y * b.z - a.z * b.y,
                    a.w * b.y + a.y * b.w + a.z * b.x - a.x * b.z,
                    a.w * b.z + a.z * b.w + a.x * b.y - a.y * b.x,
                    a.w * b.w - a.x * b.x - a.y * b.y - a.z * b.z,
                )
            }

            /// The rotation of a unit quaternion stored (x, y, z, w).
            #[inline(always)]
            fn rotation(q: V4) -> M3 {
                M3::from_quat(<$quat>::from_vec4(q))
            }

            /// The fourth-order Magnus step over `[0, h]` from the strains at its
            /// two Gauss points, `t1` the earlier: `(h/2)(t1 + t2) + (sqrt(3)/12) h^2 t1 x t2`
            /// (for `F' = F [theta x]` the commutator enters as `+[A1, A2]`).
            #[inline(always)]
            fn magnus_omega<const FMA: bool>(h: Real, t1: V3, t2: V3) -> V3 {
                t1.cross(t2)
                    .madd::<FMA>(V3::splat((SQRT3_12 as Real) * h * h), (t1 + t2) * (0.5 * h))
            }

            /// `F^T n`, as three dot products.
            #[inline(always)]
            fn local(rot: &M3, n: V3) -> V3 {
                V3::new(rot.x_axis.dot(n), rot.y_axis.dot(n), rot.z_axis.dot(n))
            }

            /// `magnus4`: the frame advanced on the rotation group by the
            /// fourth-order Magnus step, `F_(i+1) = F_i exp([Omega x])` with the strain
            /// at the step's two Gauss points, made explicit by the body-frame moment:
            /// `(mu, nu)` is advanced by classic RK4 (whose stages need no frame unless
            /// the rod has weight) and interpolated at the Gauss points by the Hermite
            /// cubic through its values and derivatives at the step's ends (the end
            /// derivative from RK4's last stage, off by O(h^3), moves the interpolant
            /// by O(h^4)). The position: for a rod that neither stretches nor shears,
            /// the corrected trapezoid `h/2 (p'_0 + p'_1) + h^2/12 (p''_0 - p''_1)` with
            /// `p'' = F (theta x e_x)`; else Simpson's rule of `p' = F v`, the middle
            /// frame from a Magnus step over the first half. Frames are exact rotations
            /// (products of unit exponentials).
            #[inline(always)]
            #[allow(clippy::too_many_arguments)]
            pub(crate) fn magnus4<K: Compliance, H: Intrinsic, E: Extension, const G: bool, const FMA: bool>(
                k: &K,
                hat: &H,
                e: &E,
                h: f64,
                weight: DVec3,
                load: &BaseWrench,
                out: &mut RodShape,
            ) {
                const M: usize = MAGNUS_POINTS.len();
                const MID: [f64; 4] = hermite(0.5);
                const HALF_1: [f64; 4] = hermite(MAGNUS_POINTS[1]);
                const HALF_2: [f64; 4] = hermite(MAGNUS_POINTS[2]);
                const GAUSS_1: [f64; 4] = hermite(MAGNUS_POINTS[3]);
                const GAUSS_2: [f64; 4] = hermite(MAGNUS_POINTS[5]);
                let hr = h as Real;
                let f = V3::narrow(load.force);
                let w = V3::narrow(weight);
                let (mut mu, mut nu) = (V3::narrow(load.moment), f);
                let mut q = V4::W;
                let mut rot = M3::IDENTITY;
                let mut p = V3::ZERO;
                let half = 0.5 * hr;
                let (hh, sh) = (V3::splat(half), V3::splat(hr));
                let (hh4, sh4) = (V4::splat(half), V4::splat(hr));
                let six = V3::splat(hr / 6.0);
                // The body-frame force where the frame is known: exact with weight.
                let force_in = |rot: &M3, nu: V3, s: Real| {
                    if G {
                        local(rot, (-w).madd::<FMA>(V3::splat(s), f))
                    } else {
                        nu
                    }
                };
                let tangent_at = |rot: &M3, j: usize, nu: V3| {
                    if E::PRESENT {
                        *rot * V3::narrow(e.at(j)).madd::<FMA>(nu, V3::X)
                    } else {
                        rot.x_axis
                    }
                };
                // A quantity at a fraction of the step from its ends' values and
                // derivatives, Hermite weights `c`.
                let bound = body_bounds(e, load, weight, h * out.segments() as f64);
                let hermite_at = |c: [f64; 4], y0: V3, d0: V3, y1: V3, d1: V3| {
                    let c = c.map(|c| c as Real);
                    (y0 * c[0]).madd::<FMA>(V3::ONE, d0 * (hr * c[1]))
                        + (y1 * c[2]).madd::<FMA>(V3::ONE, d1 * (hr * c[3]))
                };
                out.positions[0] = DVec3::ZERO;
                out.rotations[0] = DMat3::IDENTITY;
                let points = out.positions[1..].iter_mut().zip(out.rotations[1..].iter_mut());
                for (i, (pos, frame)) in points.enumerate() {
                    let (j0, s0) = (M * i, i as Real * hr);
                    let stage = |j: usize, s: Real, mu: V3, nu: V3, q: V4| {
                        Rate::at::<K, H, E, G, FMA>(k, hat, e, j, (f, w, s), mu, nu, q)
                    };
                    let k1 = stage(j0, s0, mu, nu, q);
                    let k2 = stage(
                        j0 + 4,
                        s0 + half,
                        k1.mu.madd::<FMA>(hh, mu),
                        k1.nu.madd::<FMA>(hh, nu),
                        k1.q.madd::<FMA>(hh4, q),
                    );
                    let k3 = stage(
                        j0 + 4,
                        s0 + half,
                        k2.mu.madd::<FMA>(hh, mu),
                        k2.nu.madd::<FMA>(hh, nu),
                        k2.q.madd::<FMA>(hh4, q),
                    );
                    let k4 = stage(
                        j0 + M,
                        s0 + hr,
                        k3.mu.madd::<FMA>(sh, mu),
                        k3.nu.madd::<FMA>(sh, nu),
                        k3.q.madd::<FMA>(sh4, q),
                    );
                    let two = V3::splat(2.0);
                    let mu1 = (k2.mu + k3.mu)
                        .madd::<FMA>(two, k1.mu + k4.mu)
                        .madd::<FMA>(six, mu);
                    let nu1 = if G {
                        nu
                    } else {
                        (k2.nu + k3.nu)
                            .madd::<FMA>(two, k1.nu + k4.nu)
                            .madd::<FMA>(six, nu)
                    };
                    let (mu1, nu1) = (clamp(mu1, bound.0), if G { nu1 } else { clamp(nu1, bound.1) });
                    let g1 = strain::<K, H, FMA>(k, hat, j0 + 3, hermite_at(GAUSS_1, mu, k1.mu, mu1, k4.mu));
                    let g2 = strain::<K, H, FMA>(k, hat, j0 + 5, hermite_at(GAUSS_2, mu, k1.mu, mu1, k4.mu));
                    let q1 = qmul(q, exp_quat::<FMA>(magnus_omega::<FMA>(hr, g1, g2)));
                    // Unit to round-off already; one Newton step keeps it there over millions of steps.
                    let q1 = q1 * (1.5 - 0.5 * q1.length_squared());
                    let rot1 = rotation(q1);
                    let t1 = strain::<K, H, FMA>(k, hat, j0 + 1, hermite_at(HALF_1, mu, k1.mu, mu1, k4.mu));
                    let t2 = strain::<K, H, FMA>(k, hat, j0 + 2, hermite_at(HALF_2, mu, k1.mu, mu1, k4.mu));
                    let rot_mid = rotation(qmul(q, exp_quat::<FMA>(magnus_omega::<FMA>(half, t1, t2))));
                    let nu_mid = if G {
                        force_in(&rot_mid, nu, s0 + half)
                    } else {
                        hermite_at(MID, nu, k1.nu, nu1, k4.nu)
                    };
                    let d0 = tangent_at(&rot, j0, force_in(&rot, nu, s0));
                    let dm = tangent_at(&rot_mid, j0 + 4, nu_mid);
                    let d1 = tangent_at(&rot1, j0 + M, force_in(&rot1, nu1, s0 + hr));
                    p = dm.madd::<FMA>(V3::splat(4.0), d0 + d1).madd::<FMA>(six, p);
                    (mu, nu, q, rot) = (mu1, nu1, q1, rot1);
                    *pos = p.widen();
                    *frame = publish_rotation(&rot, q);
                }
            }
        }
    };
}

passes!(f64_passes, f64, DVec3, DVec4, DMat3, DQuat);
passes!(f32_passes, f32, Vec3A, Vec4, Mat3A, Quat);

use f64_passes::{Rate, clamp, publish};

/// One body-frame pass of tableau `T`: `out.segments()` steps of length `h`.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
pub(crate) fn body_rk<T: Tableau, K: Compliance, H: Intrinsic, E: Extension, const G: bool, const FMA: bool>(
    k: &K,
    hat: &H,
    e: &E,
    h: f64,
    weight: DVec3,
    load: &BaseWrench,
    out: &mut RodShape,
) {
    let hr = h;
    let force = load.force;
    let w = weight;
    let mut mu = load.moment;
    let mut nu = force;
    let mut q = DVec4::W;
    let mut p = DVec3::ZERO;
    let bound = body_bounds(e, load, weight, h * out.segments() as f64);
    out.positions[0] = DVec3::ZERO;
    out.rotations[0] = DMat3::IDENTITY;
    let points = out.positions[1..].iter_mut().zip(out.rotations[1..].iter_mut());
    for (i, (pos, frame)) in points.enumerate() {
        let j0 = T::POINTS * i;
        let zero = Rate {
            mu: DVec3::ZERO,
            nu: DVec3::ZERO,
            q: DVec4::ZERO,
            p: DVec3::ZERO,
        };
        let mut ks = [zero; MAX_STAGES];
        let (mut dp, mut dmu, mut dnu, mut dq) = (DVec3::ZERO, DVec3::ZERO, DVec3::ZERO, DVec4::ZERO);
        for st in 0..T::STAGES {
            let (mut ms, mut ns, mut qs) = (mu, nu, q);
            for (a, kj) in T::A[st].iter().zip(&ks) {
                if *a != 0.0 {
                    let c = *a * h;
                    ms = kj.mu.madd::<FMA>(DVec3::splat(c), ms);
                    if !G {
                        ns = kj.nu.madd::<FMA>(DVec3::splat(c), ns);
                    }
                    qs = kj.q.madd::<FMA>(DVec4::splat(c), qs);
                }
            }
            let node = T::NODE[st];
            // The stage's arc length, for the weight's closed-form force.
            let s = (j0 + node) as f64 * h / T::POINTS as f64;
            let r = Rate::at::<K, H, E, G, FMA>(k, hat, e, j0 + node, (force, w, s), ms, ns, qs);
            ks[st] = r;
            if T::B[st] != 0.0 {
                let b = T::B[st];
                dp = r.p.madd::<FMA>(DVec3::splat(b), dp);
                dmu = r.mu.madd::<FMA>(DVec3::splat(b), dmu);
                if !G {
                    dnu = r.nu.madd::<FMA>(DVec3::splat(b), dnu);
                }
                dq = r.q.madd::<FMA>(DVec4::splat(b), dq);
            }
        }
        let hs = DVec3::splat(hr);
        p = dp.madd::<FMA>(hs, p);
        mu = dmu.madd::<FMA>(hs, mu);
        mu = clamp(mu, bound.0);
        if !G {
            nu = clamp(dnu.madd::<FMA>(hs, nu), bound.1);
        }
        q = dq.madd::<FMA>(DVec4::splat(hr), q);
        q = q * (1.0 / q.length());
        *pos = p;
        *frame = publish(q);
    }
}
