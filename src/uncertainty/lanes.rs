//! The sensitivity pass of `rk4` with the directions outermost, as SIMD lanes
//! (docs/MODEL.md, "Uncertainty: sensitivities").
//!
//! The jet pass (the scheme's own pass, `crate::passes`, over jets) carries every scalar
//! of the scheme as a value and its derivatives side by side, for every scheme. This pass
//! is `rk4`'s alone and is written out by hand: the one hand-specialised copy of a
//! scheme's derivative, kept because it is several times faster than the jet pass
//! (docs/accuracy-and-time.md). Its value is the generic `rk4` pass's own (the published
//! shape, bit for bit), which records what the derivative reads on a tape ([`double::Tape`],
//! [`single::Tape`]; `Estimator::estimate_on_tape`); this pass then steps the
//! derivative along several directions at once, each derivative component a bundle of
//! lanes ([`double::Lane`], [`single::Lane`]), each step in the axes of its first frame
//! like the value. The derivative of a step is linear in the derivative of the state,
//! with coefficients from the value, so every lane operation is a lane times a recorded
//! value plus a lane, stepped with fused multiply-add.
//!
//! The pass is written once (the `lane_pass!` macro) and built in two precisions:
//! - [`double`]: f64 lanes, `[f64; N]` (8 lanes are one AVX-512 register, two AVX2
//!   registers), for the sensitivities themselves ([`super::SensitivityEstimator`]);
//! - [`single`]: f32 lanes, eight a pass, in one 256-bit register ([`single_x86::Ymm`]:
//!   twice the multiply-adds a cycle of f64 lanes, and with AVX-512VL thirty-two
//!   registers for the pass's state), on a tape the pass records in f32, for the
//!   linearised covariance ([`super::LinearEstimator`]): a covariance to about 1e-6
//!   relative (docs/MODEL.md, "Uncertainty: linear"), where its distance from Monte Carlo
//!   is percents.
//!
//! It is the derivative of the same discrete map as the jet pass (the stages, the sum,
//! and the re-orthonormalisation of the frame, each differentiated exactly), not the
//! integrated variational equation: `tests/it/tangents.rs` holds the f64 pass to 1e-11 of
//! the jet pass for every rod the jet pass is tested on, and `tests/it/uncertainty_linear.rs`
//! the f32 pass's covariance to 2e-6 of the jet pass's.

use glam::{DMat3, DVec3, Mat3, Vec3};

use crate::passes::tape::{Rk4Slot, Rk4Step, Rk4Tape};

/// Which build of the pass runs, chosen once from the CPU.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Build {
    /// Plain x86-64 (or any target), no fused multiply-add.
    Portable,
    /// FMA and AVX2.
    Avx2,
    /// FMA, AVX2 and AVX-512 (eight f64 lanes a register).
    Avx512,
}

impl Build {
    /// The widest build this CPU runs.
    pub(crate) fn detect() -> Self {
        #[cfg(target_arch = "x86_64")]
        {
            let avx2 = std::arch::is_x86_feature_detected!("fma") && std::arch::is_x86_feature_detected!("avx2");
            if avx2 && std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("avx512vl")
            {
                return Build::Avx512;
            }
            if avx2 {
                return Build::Avx2;
            }
        }
        Build::Portable
    }
}

/// The lane pass in one precision: `$real` numbers, `$v3` and `$m3` the value's vectors
/// and matrices on the tape, `$v3of` and `$m3of` rounding the pass's f64 ones to them.
macro_rules! lane_pass {
    ($module:ident, $real:ty, $v3:ty, $m3:ty, $v3of:path, $m3of:path) => {
        #[allow(clippy::unnecessary_cast, reason = "the same code in f64 and f32")]
        pub(crate) mod $module {
            use super::*;

            /// This pass's numbers.
            pub(crate) type Real = $real;
            type Vec3T = $v3;
            type Mat3T = $m3;

            /// The value's f64 vector in this pass's precision.
            #[inline(always)]
            fn v3(v: &DVec3) -> Vec3T {
                $v3of(*v)
            }

            /// The value's f64 matrix in this pass's precision.
            #[inline(always)]
            fn m3(m: &DMat3) -> Mat3T {
                $m3of(m)
            }

            /// `a b + c`, fused when `F`.
            #[inline(always)]
            fn fma<const F: bool>(a: Real, b: Real, c: Real) -> Real {
                if F { a.mul_add(b, c) } else { a * b + c }
            }

            /// One number per direction: what every lane operation of the pass is made of.
            pub(crate) trait Lane: Copy {
                /// All lanes zero.
                const ZERO: Self;
                /// The form the seeds are kept in (and handed to the pass in).
                type Store: Copy;
                /// From the storage form.
                fn load(s: Self::Store) -> Self;
                /// Lane `l`.
                #[allow(
                    dead_code,
                    reason = "the f32 pass does not read single lanes, the f64 pass does not sum them"
                )]
                fn get(self, l: usize) -> Real;
                /// `self s`.
                fn s(self, s: Real) -> Self;
                /// `self s + c`.
                fn madd<const F: bool>(self, s: Real, c: Self) -> Self;
                /// `self s - c`.
                fn msub<const F: bool>(self, s: Real, c: Self) -> Self;
                /// `sum_l self_l b_l`, in f64.
                #[allow(
                    dead_code,
                    reason = "the f32 pass does not read single lanes, the f64 pass does not sum them"
                )]
                fn dot(self, b: Self) -> f64;
            }

            /// `N` lanes as an array (the compiler vectorises the loops over it).
            #[derive(Clone, Copy, Debug, PartialEq)]
            pub(crate) struct L<const N: usize>(pub [Real; N]);

            impl<const N: usize> Lane for L<N> {
                const ZERO: Self = Self([0.0; N]);
                type Store = Self;

                #[inline(always)]
                fn load(s: Self) -> Self {
                    s
                }

                #[inline(always)]
                fn get(self, l: usize) -> Real {
                    self.0[l]
                }

                #[inline(always)]
                fn s(self, s: Real) -> Self {
                    let mut o = self.0;
                    for x in &mut o {
                        *x *= s;
                    }
                    Self(o)
                }

                #[inline(always)]
                fn madd<const F: bool>(self, s: Real, c: Self) -> Self {
                    let mut o = c.0;
                    for (x, a) in o.iter_mut().zip(&self.0) {
                        *x = fma::<F>(*a, s, *x);
                    }
                    Self(o)
                }

                #[inline(always)]
                fn msub<const F: bool>(self, s: Real, c: Self) -> Self {
                    let mut o = c.0;
                    for (x, a) in o.iter_mut().zip(&self.0) {
                        *x = fma::<F>(*a, s, -*x);
                    }
                    Self(o)
                }

                #[inline(always)]
                fn dot(self, b: Self) -> f64 {
                    let mut s: Real = 0.0;
                    for (x, y) in self.0.iter().zip(&b.0) {
                        s += x * y;
                    }
                    s as f64
                }
            }

            impl<const N: usize> V<L<N>> {
                /// Sets lane `l` (rounded to this pass's precision).
                pub(crate) fn set_lane(&mut self, l: usize, v: DVec3) {
                    (self.x.0[l], self.y.0[l], self.z.0[l]) = (v.x as Real, v.y as Real, v.z as Real);
                }

                /// True when every lane is zero.
                pub(crate) fn is_zero(&self) -> bool {
                    [&self.x, &self.y, &self.z]
                        .iter()
                        .all(|c| c.0.iter().all(|x| *x == 0.0))
                }
            }

            /// Where a pass hands each point's lanes: `point(i, F_i, F_i^T dp_i, phi_i)` for
            /// i = 1..=segments ([`lanes`]).
            pub(crate) trait Out {
                /// Point `i`: its frame (f64) and its position's and frame's lanes.
                fn point<T: Lane>(&mut self, i: usize, end: &DMat3, dp: &V<T>, phi: &V<T>);
            }

            /// A 3-vector's derivative along the lanes.
            #[derive(Clone, Copy, Debug)]
            pub(crate) struct V<T> {
                pub x: T,
                pub y: T,
                pub z: T,
            }

            impl<T: Lane> V<T> {
                pub(crate) const ZERO: Self = Self {
                    x: T::ZERO,
                    y: T::ZERO,
                    z: T::ZERO,
                };

                /// Lane `l` as a vector.
                #[allow(
                    dead_code,
                    reason = "the f32 pass does not read single lanes, the f64 pass does not sum them"
                )]
                #[inline(always)]
                pub(crate) fn lane(&self, l: usize) -> DVec3 {
                    DVec3::new(self.x.get(l) as f64, self.y.get(l) as f64, self.z.get(l) as f64)
                }

                /// From the storage form.
                #[inline(always)]
                fn load(v: &V<T::Store>) -> Self {
                    Self {
                        x: T::load(v.x),
                        y: T::load(v.y),
                        z: T::load(v.z),
                    }
                }

                /// `self s + c`.
                #[inline(always)]
                fn madd<const F: bool>(self, s: Real, c: Self) -> Self {
                    Self {
                        x: self.x.madd::<F>(s, c.x),
                        y: self.y.madd::<F>(s, c.y),
                        z: self.z.madd::<F>(s, c.z),
                    }
                }

                /// `self . b`, `b` a value.
                #[inline(always)]
                fn dot<const F: bool>(self, b: Vec3T) -> T {
                    self.z.madd::<F>(b.z, self.y.madd::<F>(b.y, self.x.s(b.x)))
                }

                /// `self . b + c`, `b` a value.
                #[inline(always)]
                fn dot_add<const F: bool>(self, b: Vec3T, c: T) -> T {
                    self.z
                        .madd::<F>(b.z, self.y.madd::<F>(b.y, self.x.madd::<F>(b.x, c)))
                }

                /// Component by component with a value.
                #[inline(always)]
                fn mul_elem(self, b: Vec3T) -> Self {
                    Self {
                        x: self.x.s(b.x),
                        y: self.y.s(b.y),
                        z: self.z.s(b.z),
                    }
                }

                /// `self ∘ b + c`.
                #[inline(always)]
                fn mul_elem_add<const F: bool>(self, b: Vec3T, c: Self) -> Self {
                    Self {
                        x: self.x.madd::<F>(b.x, c.x),
                        y: self.y.madd::<F>(b.y, c.y),
                        z: self.z.madd::<F>(b.z, c.z),
                    }
                }

                /// `a x self + c`, `a` a value.
                #[inline(always)]
                fn cross_left_add<const F: bool>(a: Vec3T, d: Self, c: Self) -> Self {
                    Self {
                        x: d.y.madd::<F>(-a.z, d.z.madd::<F>(a.y, c.x)),
                        y: d.z.madd::<F>(-a.x, d.x.madd::<F>(a.z, c.y)),
                        z: d.x.madd::<F>(-a.y, d.y.madd::<F>(a.x, c.z)),
                    }
                }
            }

            /// `a t + c`, `a` a value. (Written as functions, not closures: a closure is not
            /// inlined into the `#[target_feature]` builds once the lanes are register types.)
            #[inline(always)]
            fn col_add<const F: bool, T: Lane>(a: Vec3T, t: T, c: V<T>) -> V<T> {
                V {
                    x: t.madd::<F>(a.x, c.x),
                    y: t.madd::<F>(a.y, c.y),
                    z: t.madd::<F>(a.z, c.z),
                }
            }

            /// `d . a + c`, `a` a value.
            #[inline(always)]
            fn dot_add<const F: bool, T: Lane>(d: V<T>, a: Vec3T, c: T) -> T {
                d.z.madd::<F>(a.z, d.y.madd::<F>(a.y, d.x.madd::<F>(a.x, c)))
            }

            /// `m d + c`, `m` a value.
            #[inline(always)]
            fn mul_vec_add<const F: bool, T: Lane>(m: &Mat3T, d: V<T>, c: V<T>) -> V<T> {
                col_add::<F, T>(
                    m.z_axis,
                    d.z,
                    col_add::<F, T>(m.y_axis, d.y, col_add::<F, T>(m.x_axis, d.x, c)),
                )
            }

            /// `m^T d + c`, `m` a value.
            #[inline(always)]
            fn local_add<const F: bool, T: Lane>(m: &Mat3T, d: V<T>, c: V<T>) -> V<T> {
                V {
                    x: dot_add::<F, T>(d, m.x_axis, c.x),
                    y: dot_add::<F, T>(d, m.y_axis, c.y),
                    z: dot_add::<F, T>(d, m.z_axis, c.z),
                }
            }

            /// A 3 x 3 matrix's derivative along `N` directions, by columns.
            #[derive(Clone, Copy, Debug)]
            pub(crate) struct M<T> {
                pub x: V<T>,
                pub y: V<T>,
                pub z: V<T>,
            }

            impl<T: Lane> M<T> {
                /// `self^T v + c`, `v` a value.
                #[inline(always)]
                fn local_add<const F: bool>(&self, v: Vec3T, c: V<T>) -> V<T> {
                    V {
                        x: dot_add::<F, T>(self.x, v, c.x),
                        y: dot_add::<F, T>(self.y, v, c.y),
                        z: dot_add::<F, T>(self.z, v, c.z),
                    }
                }

                /// `self v + c`, `v` a value.
                #[inline(always)]
                fn mul_vec_add<const F: bool>(&self, v: Vec3T, c: V<T>) -> V<T> {
                    self.z
                        .madd::<F>(v.z, self.y.madd::<F>(v.y, self.x.madd::<F>(v.x, c)))
                }
            }

            /// Column `a b - c d` of the frame's rate: the same of the lanes, and `a dth_b - c dth_d`.
            #[inline(always)]
            #[allow(clippy::too_many_arguments)]
            fn rate_col<const F: bool, T: Lane>(
                dy: V<T>,
                sy: Real,
                dz: V<T>,
                sz: Real,
                y: Vec3T,
                ty: T,
                z: Vec3T,
                tz: T,
            ) -> V<T> {
                V {
                    x: ty.madd::<F>(y.x, tz.madd::<F>(-z.x, dz.x.madd::<F>(-sz, dy.x.s(sy)))),
                    y: ty.madd::<F>(y.y, tz.madd::<F>(-z.y, dz.y.madd::<F>(-sz, dy.y.s(sy)))),
                    z: ty.madd::<F>(y.z, tz.madd::<F>(-z.z, dz.z.madd::<F>(-sz, dy.z.s(sy)))),
                }
            }

            /// `dF [theta x] + F [dtheta x]`, the lanes of the frame's rate `F [theta x]`.
            #[inline(always)]
            fn frame_rate<const F: bool, T: Lane>(f: &Mat3T, df: &M<T>, th: Vec3T, dth: V<T>) -> M<T> {
                M {
                    x: rate_col::<F, T>(df.y, th.z, df.z, th.y, f.y_axis, dth.z, f.z_axis, dth.y),
                    y: rate_col::<F, T>(df.z, th.x, df.x, th.z, f.z_axis, dth.x, f.x_axis, dth.z),
                    z: rate_col::<F, T>(df.x, th.y, df.y, th.x, f.x_axis, dth.y, f.y_axis, dth.x),
                }
            }

            /// `[phi x] + c g` (a stage's frame lanes `L` from the step's rotation vector and a rate).
            #[inline(always)]
            fn skew_add<const F: bool, T: Lane>(phi: &V<T>, c: Real, g: &M<T>) -> M<T> {
                M {
                    x: V {
                        x: g.x.x.s(c),
                        y: g.x.y.madd::<F>(c, phi.z),
                        z: g.x.z.msub::<F>(c, phi.y),
                    },
                    y: V {
                        x: g.y.x.msub::<F>(c, phi.z),
                        y: g.y.y.s(c),
                        z: g.y.z.madd::<F>(c, phi.x),
                    },
                    z: V {
                        x: g.z.x.madd::<F>(c, phi.y),
                        y: g.z.y.msub::<F>(c, phi.x),
                        z: g.z.z.s(c),
                    },
                }
            }

            /// The lanes' compliance derivatives, and what the rod's law has.
            pub(crate) struct Law<'a, S> {
                /// The compliance's derivative along the lanes: one entry (uniform) or one per
                /// sample point (the lanes' storage form).
                pub dcomp: &'a [V<S>],
                /// False when `dcomp` is all zero (no lane changes the stiffness): then it is not read.
                pub stiff: bool,
                /// True when the rod stretches or shears.
                pub ext: bool,
            }

            impl<S> Law<'_, S> {
                /// The compliance derivative's entry for sample point `j`.
                #[inline(always)]
                fn at(&self, j: usize) -> usize {
                    if self.dcomp.len() == 1 { 0 } else { j }
                }
            }

            /// The load's lanes of a pass, and its steps.
            pub(crate) struct Load<S> {
                /// The base force's and moment's lanes (storage form).
                pub dforce: V<S>,
                pub dmoment: V<S>,
                /// Weight per length; `None` without.
                pub weight: Option<Vec3T>,
                pub step: Real,
                pub segments: usize,
            }

            /// One stage's value as the lane pass reads it ([`Rk4Slot`]), in this pass's precision.
            #[derive(Clone, Copy, Debug, Default)]
            pub(crate) struct Stage {
                pub a: Mat3T,
                pub tau: Vec3T,
                pub b: Vec3T,
                pub theta: Vec3T,
                pub p: Vec3T,
                pub n: Vec3T,
                pub kp: Vec3T,
                pub v: Vec3T,
                pub c: Vec3T,
                pub e: Vec3T,
            }

            impl Rk4Slot for Stage {
                #[inline(always)]
                fn law(&mut self, tau: DVec3, b: DVec3, theta: DVec3, c: DVec3) {
                    (self.tau, self.b, self.theta, self.c) = (v3(&tau), v3(&b), v3(&theta), v3(&c));
                }
                #[inline(always)]
                fn frame(&mut self, a: &DMat3) {
                    self.a = m3(a);
                }
                #[inline(always)]
                fn position(&mut self, p: DVec3) {
                    self.p = v3(&p);
                }
                #[inline(always)]
                fn weighted(&mut self, n: DVec3, kp: DVec3) {
                    (self.n, self.kp) = (v3(&n), v3(&kp));
                }
                #[inline(always)]
                fn stretch(&mut self, n: DVec3, v: DVec3, e: DVec3) {
                    (self.n, self.v, self.e) = (v3(&n), v3(&v), v3(&e));
                }
            }

            /// One step's value as the lane pass reads it ([`Rk4Step`]), in this pass's
            /// precision; its last frame (handed to [`Out`]) in f64.
            #[derive(Clone, Copy, Debug, Default)]
            pub(crate) struct Step {
                pub start: Mat3T,
                pub end: DMat3,
                pub q: Mat3T,
                pub f: Vec3T,
                pub alpha: Vec3T,
                pub beta: Vec3T,
                pub gamma: Vec3T,
                pub zr: Vec3T,
                pub yr: Vec3T,
            }

            /// The tape of the plain pass's value for the lane passes (`4 segments` stages,
            /// `segments` steps; `Estimator::estimate_on_tape`), sized once: the value is stepped
            /// once, by the plain kernel itself (so the published shape is the plain one, bit for
            /// bit), for every chunk of lanes, and the lanes read it from memory instead of
            /// competing for the vector registers with it.
            #[derive(Clone, Debug, Default)]
            pub(crate) struct Tape {
                stages: Vec<Stage>,
                steps: Vec<Step>,
            }

            impl Tape {
                /// A tape for passes of `segments` steps.
                pub(crate) fn new(segments: usize) -> Self {
                    Self {
                        stages: vec![Stage::default(); 4 * segments],
                        steps: vec![Step::default(); segments],
                    }
                }

                /// The number of steps recorded.
                pub(crate) fn segments(&self) -> usize {
                    self.steps.len()
                }
            }

            impl Rk4Tape for Tape {
                const ON: bool = true;
                type Slot = Stage;
                #[inline(always)]
                fn stage(&mut self, i: usize, k: usize) -> Option<&mut Stage> {
                    self.stages.get_mut(4 * i + k)
                }
                #[inline(always)]
                fn step(&mut self, i: usize, v: Rk4Step) {
                    self.steps[i] = Step {
                        start: m3(&v.start),
                        end: v.end,
                        q: m3(&v.q),
                        f: v3(&v.f),
                        alpha: v3(&v.alpha),
                        beta: v3(&v.beta),
                        gamma: v3(&v.gamma),
                        zr: v3(&v.zr),
                        yr: v3(&v.yr),
                    };
                }
            }
            /// What the lanes of one step start from, in the axes of its first frame `F`: the
            /// frame's rotation vector `phi` (`dF = F [phi x]`: after the re-orthonormalisation the
            /// frame's derivative is tangent to the rotations), the position's and the moment's
            /// lanes, the base force's and the base moment's.
            struct Start<T> {
                phi: V<T>,
                dp: V<T>,
                dm: V<T>,
                df: V<T>,
                dmb: V<T>,
            }

            /// The lanes of a stage's input (`L = F^T dF_stage`, position, moment) or of a stage's
            /// rates, in the step's axes.
            #[derive(Clone, Copy)]
            struct Lanes<T> {
                da: M<T>,
                dp: V<T>,
                dm: V<T>,
            }

            /// The strain's lanes at sample point `j` from the local moment's `db`.
            #[inline(always)]
            fn strain<const F: bool, T: Lane>(law: &Law<T::Store>, j: usize, sv: &Stage, db: V<T>) -> V<T> {
                if law.stiff {
                    db.mul_elem_add::<F>(sv.c, V::<T>::load(&law.dcomp[law.at(j)]).mul_elem(sv.b))
                } else {
                    db.mul_elem(sv.c)
                }
            }

            /// The lanes of `m' = n x p'` (with weight): `dn x p' + n x dp'`.
            #[inline(always)]
            fn moment_rate<const F: bool, T: Lane>(g: bool, sv: &Stage, dn: V<T>, dkp: V<T>) -> V<T> {
                if g {
                    V::cross_left_add::<F>(-sv.kp, dn, V::cross_left_add::<F>(sv.n, dkp, V::ZERO))
                } else {
                    V::ZERO
                }
            }

            /// The lanes of `tau`: `dm` with weight, else `d(mb - p x f) = dmb - p x df + f x dp`.
            #[inline(always)]
            fn moment_lanes<const F: bool, T: Lane>(
                g: bool,
                k: &Start<T>,
                sv: &Stage,
                f: Vec3T,
                dp: V<T>,
                dm: V<T>,
            ) -> V<T> {
                if g {
                    dm
                } else {
                    V::cross_left_add::<F>(f, dp, V::cross_left_add::<F>(-sv.p, k.df, k.dmb))
                }
            }

            /// The first stage's rate lanes, where `A = I` and `L = [phi x]`: the general
            /// [`rate`] with those put in (`L^T u = u x phi`, `L u = phi x u`,
            /// `L [theta x] + [dtheta x] = theta phi^T - (phi . theta) I + [dtheta x]`).
            #[inline(always)]
            fn first_rate<const F: bool, T: Lane>(
                law: &Law<T::Store>,
                g: bool,
                k: &Start<T>,
                sv: &Stage,
                f: Vec3T,
                j: usize,
            ) -> Lanes<T> {
                let phi = k.phi;
                let dtau = moment_lanes::<F, T>(g, k, sv, f, k.dp, k.dm);
                let db = V::cross_left_add::<F>(sv.tau, phi, dtau);
                let dth = strain::<F, T>(law, j, sv, db);
                let dkp = match law.ext {
                    // v = e_x + e ∘ n: d = phi x v + e ∘ (n x phi + dn)
                    true => V::cross_left_add::<F>(-sv.v, phi, V::cross_left_add::<F>(sv.n, phi, k.df).mul_elem(sv.e)),
                    false => V {
                        x: T::ZERO,
                        y: phi.z,
                        z: phi.y.s(-1.0),
                    },
                };
                let dm = moment_rate::<F, T>(g, sv, k.df, dkp);
                let (p, t, d) = (&phi, sv.theta, &dth);
                let da = M {
                    x: V {
                        x: p.z.madd::<F>(-t.z, p.y.s(-t.y)),
                        y: p.x.madd::<F>(t.y, d.z),
                        z: p.x.msub::<F>(t.z, d.y),
                    },
                    y: V {
                        x: p.y.msub::<F>(t.x, d.z),
                        y: p.z.madd::<F>(-t.z, p.x.s(-t.x)),
                        z: p.y.madd::<F>(t.z, d.x),
                    },
                    z: V {
                        x: p.z.madd::<F>(t.x, d.y),
                        y: p.z.msub::<F>(t.y, d.x),
                        z: p.y.madd::<F>(-t.y, p.x.s(-t.x)),
                    },
                };
                Lanes { da, dp: dkp, dm }
            }

            /// The rate lanes of a later stage with input lanes `y` at sample point `j`, in the
            /// step's axes.
            #[inline(always)]
            fn rate<const F: bool, T: Lane>(
                law: &Law<T::Store>,
                g: bool,
                k: &Start<T>,
                sv: &Stage,
                f: Vec3T,
                y: &Lanes<T>,
                j: usize,
            ) -> Lanes<T> {
                let a = &sv.a;
                let dtau = moment_lanes::<F, T>(g, k, sv, f, y.dp, y.dm);
                let db = y.da.local_add::<F>(sv.tau, local_add::<F, T>(a, dtau, V::ZERO));
                let dth = strain::<F, T>(law, j, sv, db);
                let dkp = if law.ext {
                    // A v, v = e_x + e ∘ A^T n: d = L v + A (e ∘ (L^T n + A^T dn))
                    let dv =
                        y.da.local_add::<F>(sv.n, local_add::<F, T>(a, k.df, V::ZERO))
                            .mul_elem(sv.e);
                    y.da.mul_vec_add::<F>(sv.v, mul_vec_add::<F, T>(a, dv, V::ZERO))
                } else {
                    y.da.x
                };
                let dm = moment_rate::<F, T>(g, sv, k.df, dkp);
                Lanes {
                    da: frame_rate::<F, T>(a, &y.da, sv.theta, dth),
                    dp: dkp,
                    dm,
                }
            }

            /// The stage input's lanes `start + c rate` (the position's only without weight, the
            /// moment's only with: each is read by the rates only then).
            #[inline(always)]
            fn stage<const F: bool, T: Lane>(k: &Start<T>, r: &Lanes<T>, c: Real, g: bool) -> Lanes<T> {
                Lanes {
                    da: skew_add::<F, T>(&k.phi, c, &r.da),
                    dp: if g { V::ZERO } else { r.dp.madd::<F>(c, k.dp) },
                    dm: if g { r.dm.madd::<F>(c, k.dm) } else { V::ZERO },
                }
            }

            /// `acc + w r` (the stages' rates summed as they come; the moment's only with weight).
            #[inline(always)]
            fn accumulate<const F: bool, T: Lane>(acc: &mut Lanes<T>, r: &Lanes<T>, w: Real, g: bool) {
                acc.da = M {
                    x: r.da.x.madd::<F>(w, acc.da.x),
                    y: r.da.y.madd::<F>(w, acc.da.y),
                    z: r.da.z.madd::<F>(w, acc.da.z),
                };
                acc.dp = r.dp.madd::<F>(w, acc.dp);
                if g {
                    acc.dm = r.dm.madd::<F>(w, acc.dm);
                }
            }

            /// The derivative of `rk4`'s pass along the lanes, from the value on `tape`,
            /// each step in the axes of its first frame (docs/MODEL.md, "Uncertainty: sensitivities"):
            /// `out(i, F_i, F_i^T dp_i, phi_i)` for each point i = 1..=segments, with
            /// `dF_i = F_i [phi_i x]`. The lanes of a stage's frame are `L = F^T dF_stage`: `[phi x]`
            /// for the first stage (three lanes, not nine), and the step's end returns to three by
            /// the re-orthonormalisation's derivative.
            #[inline(always)]
            pub(crate) fn lanes<const F: bool, T: Lane>(
                law: &Law<T::Store>,
                load: &Load<T::Store>,
                tape: &Tape,
                out: &mut impl Out,
            ) {
                let g = load.weight.is_some();
                let h = load.step;
                let (half, sixth) = (0.5 * h, h / 6.0);
                // (The base loads' lanes are read from the seeds each step.)
                let (mut phi, mut dp, mut dm) = (
                    V::ZERO,
                    V::ZERO,
                    if g { V::<T>::load(&load.dmoment) } else { V::ZERO },
                );
                for (i, (sv, st)) in tape.stages.chunks_exact(4).zip(&tape.steps).enumerate() {
                    let j = 2 * i;
                    let k = Start {
                        phi,
                        dp,
                        dm,
                        df: local_add::<F, T>(&st.start, V::<T>::load(&load.dforce), V::ZERO),
                        dmb: if g {
                            V::ZERO
                        } else {
                            local_add::<F, T>(&st.start, V::<T>::load(&load.dmoment), V::ZERO)
                        },
                    };
                    let f = st.f;
                    let k1 = first_rate::<F, T>(law, g, &k, &sv[0], f, j);
                    let mut acc = k1;
                    let k2 = rate::<F, T>(law, g, &k, &sv[1], f, &stage::<F, T>(&k, &k1, half, g), j + 1);
                    accumulate::<F, T>(&mut acc, &k2, 2.0, g);
                    let k3 = rate::<F, T>(law, g, &k, &sv[2], f, &stage::<F, T>(&k, &k2, half, g), j + 1);
                    accumulate::<F, T>(&mut acc, &k3, 2.0, g);
                    let k4 = rate::<F, T>(law, g, &k, &sv[3], f, &stage::<F, T>(&k, &k3, h, g), j + 2);
                    accumulate::<F, T>(&mut acc, &k4, 1.0, g);
                    let da = skew_add::<F, T>(&k.phi, sixth, &acc.da);
                    phi = V {
                        x: da
                            .z
                            .dot_add::<F>(st.gamma, da.y.dot_add::<F>(st.beta, da.x.dot::<F>(st.alpha))),
                        y: da.x.dot::<F>(st.zr),
                        z: da.x.dot::<F>(st.yr),
                    };
                    dp = local_add::<F, T>(&st.q, acc.dp.madd::<F>(sixth, k.dp), V::ZERO);
                    dm = if g {
                        local_add::<F, T>(&st.q, acc.dm.madd::<F>(sixth, k.dm), V::ZERO)
                    } else {
                        V::ZERO
                    };
                    out.point(i + 1, &st.end, &dp, &phi);
                }
            }

            /// `sum_l v_l v_l^T` over the lanes (the lanes' outer products summed, a symmetric
            /// 3 x 3, in f64).
            #[allow(
                dead_code,
                reason = "the f32 pass does not read single lanes, the f64 pass does not sum them"
            )]
            #[inline(always)]
            pub(crate) fn outer_sum<T: Lane>(v: &V<T>) -> DMat3 {
                let (xx, xy, xz) = (v.x.dot(v.x), v.x.dot(v.y), v.x.dot(v.z));
                let (yy, yz, zz) = (v.y.dot(v.y), v.y.dot(v.z), v.z.dot(v.z));
                DMat3::from_cols(
                    DVec3::new(xx, xy, xz),
                    DVec3::new(xy, yy, yz),
                    DVec3::new(xz, yz, zz),
                )
            }
        }
    };
}

lane_pass!(double, f64, DVec3, DMat3, std::convert::identity, DMat3::clone);
lane_pass!(single, f32, Vec3, Mat3, DVec3::as_vec3, DMat3::as_mat3);

/// Runs the f64 lane pass on `build`, from the value on `tape` (`out` as [`double::lanes`]).
#[inline(always)]
pub(crate) fn run_double<const N: usize>(
    build: Build,
    law: &double::Law<double::L<N>>,
    load: &double::Load<double::L<N>>,
    tape: &double::Tape,
    out: &mut impl double::Out,
) {
    debug_assert_eq!(tape.segments(), load.segments, "a tape for this many steps");
    #[cfg(target_arch = "x86_64")]
    match build {
        // SAFETY: `Build::detect` chose these only where the CPU has the features.
        Build::Avx512 => return unsafe { double_avx512(law, load, tape, out) },
        Build::Avx2 => return unsafe { double_avx2(law, load, tape, out) },
        Build::Portable => {}
    }
    let _ = build;
    double::lanes::<false, double::L<N>>(law, load, tape, out)
}

/// # Safety
/// The CPU must have FMA and AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "fma,avx2")]
#[inline(never)]
unsafe fn double_avx2<const N: usize>(
    law: &double::Law<double::L<N>>,
    load: &double::Load<double::L<N>>,
    tape: &double::Tape,
    out: &mut impl double::Out,
) {
    double::lanes::<true, double::L<N>>(law, load, tape, out)
}

/// # Safety
/// The CPU must have FMA, AVX2 and AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "fma,avx2,avx512f")]
#[inline(never)]
unsafe fn double_avx512<const N: usize>(
    law: &double::Law<double::L<N>>,
    load: &double::Load<double::L<N>>,
    tape: &double::Tape,
    out: &mut impl double::Out,
) {
    double::lanes::<true, double::L<N>>(law, load, tape, out)
}

/// The f32 pass's lanes a pass.
pub(crate) const SINGLE_LANES: usize = 8;

/// Runs the f32 lane pass (eight lanes) on `build`, from the value on `tape` (`out` as
/// [`single::lanes`]).
#[inline(always)]
pub(crate) fn run_single(
    build: Build,
    law: &single::Law<single::L<SINGLE_LANES>>,
    load: &single::Load<single::L<SINGLE_LANES>>,
    tape: &single::Tape,
    out: &mut impl single::Out,
) {
    debug_assert_eq!(tape.segments(), load.segments, "a tape for this many steps");
    #[cfg(target_arch = "x86_64")]
    match build {
        // SAFETY: `Build::detect` chose these only where the CPU has the features.
        Build::Avx512 => return unsafe { single_x86::avx512(law, load, tape, out) },
        Build::Avx2 => return unsafe { single_x86::avx2(law, load, tape, out) },
        Build::Portable => {}
    }
    let _ = build;
    single::lanes::<false, single::L<SINGLE_LANES>>(law, load, tape, out)
}

/// The f32 pass's register lanes on x86-64: eight f32 in one 256-bit register, written
/// with `std::arch` (as arrays, LLVM merged pairs of them into 512-bit registers with
/// shuffles between, and spilled a third of the pass's operations).
#[cfg(target_arch = "x86_64")]
pub(crate) mod single_x86 {
    use std::arch::x86_64::{
        __m128, __m256, _mm_add_ps, _mm_add_ss, _mm_cvtss_f32, _mm_movehdup_ps, _mm_movehl_ps, _mm256_add_ps,
        _mm256_castps256_ps128, _mm256_extractf128_ps, _mm256_fmadd_ps, _mm256_fmsub_ps, _mm256_loadu_ps,
        _mm256_mul_ps, _mm256_set1_ps, _mm256_storeu_ps, _mm256_sub_ps,
    };

    use super::single::{Lane, Law, Load, Out, Real, Tape, lanes};
    use super::{SINGLE_LANES, single};

    /// Eight f32 lanes in a register. Only ever made inside [`avx2`] and [`avx512`]
    /// (from the seeds, by [`Lane::load`]), which run only where the CPU has AVX2 and
    /// FMA: its operations are those instructions.
    #[derive(Clone, Copy, Debug)]
    struct Ymm(__m256);

    impl Lane for Ymm {
        // SAFETY: all-zero bits are eight 0.0f32.
        const ZERO: Self = Self(unsafe { std::mem::transmute::<[f32; 8], __m256>([0.0; 8]) });
        type Store = single::L<SINGLE_LANES>;

        #[inline(always)]
        fn load(s: Self::Store) -> Self {
            // SAFETY: an unaligned load of eight f32 (AVX, see the type's note).
            Self(unsafe { _mm256_loadu_ps(s.0.as_ptr()) })
        }

        #[inline(always)]
        fn get(self, l: usize) -> Real {
            let mut a = [0.0f32; 8];
            // SAFETY: an unaligned store of eight f32 (AVX, see the type's note).
            unsafe { _mm256_storeu_ps(a.as_mut_ptr(), self.0) };
            a[l]
        }

        #[inline(always)]
        fn s(self, s: Real) -> Self {
            // SAFETY: AVX (see the type's note).
            Self(unsafe { _mm256_mul_ps(self.0, _mm256_set1_ps(s)) })
        }

        #[inline(always)]
        fn madd<const F: bool>(self, s: Real, c: Self) -> Self {
            // SAFETY: FMA and AVX (see the type's note).
            Self(unsafe {
                if F {
                    _mm256_fmadd_ps(self.0, _mm256_set1_ps(s), c.0)
                } else {
                    _mm256_add_ps(_mm256_mul_ps(self.0, _mm256_set1_ps(s)), c.0)
                }
            })
        }

        #[inline(always)]
        fn msub<const F: bool>(self, s: Real, c: Self) -> Self {
            // SAFETY: FMA and AVX (see the type's note).
            Self(unsafe {
                if F {
                    _mm256_fmsub_ps(self.0, _mm256_set1_ps(s), c.0)
                } else {
                    _mm256_sub_ps(_mm256_mul_ps(self.0, _mm256_set1_ps(s)), c.0)
                }
            })
        }

        #[inline(always)]
        fn dot(self, b: Self) -> f64 {
            // SAFETY: AVX (see the type's note).
            unsafe {
                let p = _mm256_mul_ps(self.0, b.0);
                let q: __m128 = _mm_add_ps(_mm256_castps256_ps128(p), _mm256_extractf128_ps::<1>(p));
                let r = _mm_add_ps(q, _mm_movehl_ps(q, q));
                _mm_cvtss_f32(_mm_add_ss(r, _mm_movehdup_ps(r))) as f64
            }
        }
    }

    /// The pass with register lanes.
    ///
    /// # Safety
    /// The CPU must have FMA and AVX2.
    #[target_feature(enable = "fma,avx2")]
    #[inline(never)]
    pub(crate) unsafe fn avx2(
        law: &Law<single::L<SINGLE_LANES>>,
        load: &Load<single::L<SINGLE_LANES>>,
        tape: &Tape,
        out: &mut impl Out,
    ) {
        lanes::<true, Ymm>(law, load, tape, out)
    }

    /// The pass with register lanes and AVX-512VL's thirty-two registers (still 256 bits
    /// wide).
    ///
    /// # Safety
    /// The CPU must have FMA, AVX2, AVX-512F and AVX-512VL.
    #[target_feature(enable = "fma,avx2,avx512f,avx512vl")]
    #[inline(never)]
    pub(crate) unsafe fn avx512(
        law: &Law<single::L<SINGLE_LANES>>,
        load: &Load<single::L<SINGLE_LANES>>,
        tape: &Tape,
        out: &mut impl Out,
    ) {
        lanes::<true, Ymm>(law, load, tape, out)
    }
}
