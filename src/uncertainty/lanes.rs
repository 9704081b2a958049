//! The tangent pass of `rk4` with the directions outermost, as SIMD lanes
//! (docs/MODEL.md, "Uncertainty: tangents").
//!
//! The jet pass (`uncertainty::passes` over [`super::jet::Jet`]) carries every scalar of
//! the scheme as a value and its derivatives side by side, for every scheme. This pass
//! is `rk4`'s alone and is written out by hand. The value is the plain kernel's own
//! pass, which records what the derivative reads on a [`Tape`]
//! (`Estimator::estimate_recorded`); this pass then steps the derivative along `N`
//! directions, each derivative component an array of `N` lanes (`[f64; N]`), each step
//! in the axes of its first frame like the value. The derivative of a step is linear in
//! the derivative of the state, with coefficients from the value, so every lane
//! operation is a lane times a recorded value plus a lane: one loop over the lanes that
//! the compiler keeps in vector registers (8 lanes are one AVX-512 register, two AVX2
//! registers), stepped with fused multiply-add.
//!
//! It is the derivative of the same discrete map as the jet pass (the stages, the sum,
//! and the re-orthonormalisation of the frame, each differentiated exactly), not the
//! integrated variational equation: `tests/tangents.rs` holds the two to 1e-11 of each
//! other for every rod the jet pass is tested on.

use glam::{DMat3, DVec3};

use crate::estimator::kernels::{Rk4Record, Rk4Stage, Rk4Step};

/// `a b + c`, fused when `F`.
#[inline(always)]
fn fma<const F: bool>(a: f64, b: f64, c: f64) -> f64 {
    if F { a.mul_add(b, c) } else { a * b + c }
}

/// One number per direction.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct L<const N: usize>(pub [f64; N]);

impl<const N: usize> L<N> {
    const ZERO: Self = Self([0.0; N]);

    /// `self s`.
    #[inline(always)]
    fn s(self, s: f64) -> Self {
        let mut o = self.0;
        for x in &mut o {
            *x *= s;
        }
        Self(o)
    }

    /// `self s + c`.
    #[inline(always)]
    fn madd<const F: bool>(self, s: f64, c: Self) -> Self {
        let mut o = c.0;
        for (x, a) in o.iter_mut().zip(&self.0) {
            *x = fma::<F>(*a, s, *x);
        }
        Self(o)
    }

    /// `self s - c`.
    #[inline(always)]
    fn msub<const F: bool>(self, s: f64, c: Self) -> Self {
        let mut o = c.0;
        for (x, a) in o.iter_mut().zip(&self.0) {
            *x = fma::<F>(*a, s, -*x);
        }
        Self(o)
    }
}

/// A 3-vector's derivative along `N` directions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct V<const N: usize> {
    pub x: L<N>,
    pub y: L<N>,
    pub z: L<N>,
}

impl<const N: usize> V<N> {
    pub(crate) const ZERO: Self = Self {
        x: L::ZERO,
        y: L::ZERO,
        z: L::ZERO,
    };

    /// Lane `l` as a vector.
    #[inline(always)]
    pub(crate) fn lane(&self, l: usize) -> DVec3 {
        DVec3::new(self.x.0[l], self.y.0[l], self.z.0[l])
    }

    /// Sets lane `l`.
    pub(crate) fn set_lane(&mut self, l: usize, v: DVec3) {
        (self.x.0[l], self.y.0[l], self.z.0[l]) = (v.x, v.y, v.z);
    }

    /// `self s + c`.
    #[inline(always)]
    fn madd<const F: bool>(self, s: f64, c: Self) -> Self {
        Self {
            x: self.x.madd::<F>(s, c.x),
            y: self.y.madd::<F>(s, c.y),
            z: self.z.madd::<F>(s, c.z),
        }
    }

    /// `self . b`, `b` a value.
    #[inline(always)]
    fn dot<const F: bool>(self, b: DVec3) -> L<N> {
        self.z.madd::<F>(b.z, self.y.madd::<F>(b.y, self.x.s(b.x)))
    }

    /// `self . b + c`, `b` a value.
    #[inline(always)]
    fn dot_add<const F: bool>(self, b: DVec3, c: L<N>) -> L<N> {
        self.z.madd::<F>(b.z, self.y.madd::<F>(b.y, self.x.madd::<F>(b.x, c)))
    }

    /// Component by component with a value.
    #[inline(always)]
    fn mul_elem(self, b: DVec3) -> Self {
        Self {
            x: self.x.s(b.x),
            y: self.y.s(b.y),
            z: self.z.s(b.z),
        }
    }

    /// `self ∘ b + c`.
    #[inline(always)]
    fn mul_elem_add<const F: bool>(self, b: DVec3, c: Self) -> Self {
        Self {
            x: self.x.madd::<F>(b.x, c.x),
            y: self.y.madd::<F>(b.y, c.y),
            z: self.z.madd::<F>(b.z, c.z),
        }
    }

    /// `a x self + c`, `a` a value.
    #[inline(always)]
    fn cross_left_add<const F: bool>(a: DVec3, d: Self, c: Self) -> Self {
        Self {
            x: d.y.madd::<F>(-a.z, d.z.madd::<F>(a.y, c.x)),
            y: d.z.madd::<F>(-a.x, d.x.madd::<F>(a.z, c.y)),
            z: d.x.madd::<F>(-a.y, d.y.madd::<F>(a.x, c.z)),
        }
    }
}

/// `m d + c`, `m` a value.
#[inline(always)]
fn mul_vec_add<const F: bool, const N: usize>(m: &DMat3, d: V<N>, c: V<N>) -> V<N> {
    let col = |a: DVec3, t: L<N>, c: V<N>| V {
        x: t.madd::<F>(a.x, c.x),
        y: t.madd::<F>(a.y, c.y),
        z: t.madd::<F>(a.z, c.z),
    };
    col(m.z_axis, d.z, col(m.y_axis, d.y, col(m.x_axis, d.x, c)))
}

/// `m^T d + c`, `m` a value.
#[inline(always)]
fn local_add<const F: bool, const N: usize>(m: &DMat3, d: V<N>, c: V<N>) -> V<N> {
    let dot = |a: DVec3, c: L<N>| d.z.madd::<F>(a.z, d.y.madd::<F>(a.y, d.x.madd::<F>(a.x, c)));
    V {
        x: dot(m.x_axis, c.x),
        y: dot(m.y_axis, c.y),
        z: dot(m.z_axis, c.z),
    }
}

/// A 3 x 3 matrix's derivative along `N` directions, by columns.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct M<const N: usize> {
    pub x: V<N>,
    pub y: V<N>,
    pub z: V<N>,
}

impl<const N: usize> M<N> {
    /// `self^T v + c`, `v` a value.
    #[inline(always)]
    fn local_add<const F: bool>(&self, v: DVec3, c: V<N>) -> V<N> {
        let dot = |col: V<N>, c: L<N>| col.z.madd::<F>(v.z, col.y.madd::<F>(v.y, col.x.madd::<F>(v.x, c)));
        V {
            x: dot(self.x, c.x),
            y: dot(self.y, c.y),
            z: dot(self.z, c.z),
        }
    }

    /// `self v + c`, `v` a value.
    #[inline(always)]
    fn mul_vec_add<const F: bool>(&self, v: DVec3, c: V<N>) -> V<N> {
        self.z.madd::<F>(v.z, self.y.madd::<F>(v.y, self.x.madd::<F>(v.x, c)))
    }
}

/// `dF [theta x] + F [dtheta x]`, the lanes of the frame's rate `F [theta x]`.
#[inline(always)]
fn frame_rate<const F: bool, const N: usize>(f: &DMat3, df: &M<N>, th: DVec3, dth: V<N>) -> M<N> {
    // Column a b - c d of the value: the same of the lanes, and a dth_b - c dth_d.
    let col = |dy: V<N>, sy: f64, dz: V<N>, sz: f64, y: DVec3, ty: L<N>, z: DVec3, tz: L<N>| {
        let one =
            |dyc: L<N>, dzc: L<N>, yc: f64, zc: f64| ty.madd::<F>(yc, tz.madd::<F>(-zc, dzc.madd::<F>(-sz, dyc.s(sy))));
        V {
            x: one(dy.x, dz.x, y.x, z.x),
            y: one(dy.y, dz.y, y.y, z.y),
            z: one(dy.z, dz.z, y.z, z.z),
        }
    };
    M {
        x: col(df.y, th.z, df.z, th.y, f.y_axis, dth.z, f.z_axis, dth.y),
        y: col(df.z, th.x, df.x, th.z, f.z_axis, dth.x, f.x_axis, dth.z),
        z: col(df.x, th.y, df.y, th.x, f.x_axis, dth.y, f.y_axis, dth.x),
    }
}

/// `[phi x] + c g` (a stage's frame lanes `L` from the step's rotation vector and a rate).
#[inline(always)]
fn skew_add<const F: bool, const N: usize>(phi: &V<N>, c: f64, g: &M<N>) -> M<N> {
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
pub(crate) struct Law<'a, const N: usize> {
    /// The compliance's derivative along the lanes: one entry (uniform) or one per
    /// sample point.
    pub dcomp: &'a [V<N>],
    /// False when `dcomp` is all zero (no lane changes the stiffness): then it is not read.
    pub stiff: bool,
    /// True when the rod stretches or shears.
    pub ext: bool,
}

impl<const N: usize> Law<'_, N> {
    /// The compliance derivative's entry for sample point `j`.
    #[inline(always)]
    fn at(&self, j: usize) -> usize {
        if self.dcomp.len() == 1 { 0 } else { j }
    }
}

/// The load's lanes of a pass, and its steps.
pub(crate) struct Load<const N: usize> {
    pub dforce: V<N>,
    pub dmoment: V<N>,
    /// Weight per length; `None` without.
    pub weight: Option<DVec3>,
    pub step: f64,
    pub segments: usize,
}

/// The plain pass's record of its value for the lane passes (`4 segments` stages,
/// `segments` steps; `Estimator::estimate_recorded`), sized once: the value is stepped
/// once, by the plain kernel itself (so the published shape is the plain one, bit for
/// bit), for every chunk of lanes, and the lanes read it from memory instead of
/// competing for the vector registers with it.
#[derive(Clone, Debug, Default)]
pub(crate) struct Tape {
    stages: Vec<Rk4Stage>,
    steps: Vec<Rk4Step>,
}

impl Tape {
    /// A tape for passes of `segments` steps.
    pub(crate) fn new(segments: usize) -> Self {
        Self {
            stages: vec![Rk4Stage::default(); 4 * segments],
            steps: vec![Rk4Step::default(); segments],
        }
    }
}

impl Rk4Record for Tape {
    const ON: bool = true;
    #[inline(always)]
    fn stage(&mut self, i: usize, k: usize) -> Option<&mut Rk4Stage> {
        self.stages.get_mut(4 * i + k)
    }
    #[inline(always)]
    fn step(&mut self, i: usize, v: Rk4Step) {
        self.steps[i] = v;
    }
}

/// What the lanes of one step start from, in the axes of its first frame `F`: the
/// frame's rotation vector `phi` (`dF = F [phi x]`: after the re-orthonormalisation the
/// frame's derivative is tangent to the rotations), the position's and the moment's
/// lanes, the base force's and the base moment's.
struct Start<const N: usize> {
    phi: V<N>,
    dp: V<N>,
    dm: V<N>,
    df: V<N>,
    dmb: V<N>,
}

/// The lanes of a stage's input (`L = F^T dF_stage`, position, moment) or of a stage's
/// rates, in the step's axes.
#[derive(Clone, Copy)]
struct Lanes<const N: usize> {
    da: M<N>,
    dp: V<N>,
    dm: V<N>,
}

/// The strain's lanes at sample point `j` from the local moment's `db`.
#[inline(always)]
fn strain<const F: bool, const N: usize>(law: &Law<N>, j: usize, sv: &Rk4Stage, db: V<N>) -> V<N> {
    if law.stiff {
        db.mul_elem_add::<F>(sv.c, law.dcomp[law.at(j)].mul_elem(sv.b))
    } else {
        db.mul_elem(sv.c)
    }
}

/// The lanes of `m' = n x p'` (with weight): `dn x p' + n x dp'`.
#[inline(always)]
fn moment_rate<const F: bool, const N: usize>(g: bool, sv: &Rk4Stage, dn: V<N>, dkp: V<N>) -> V<N> {
    if g {
        V::cross_left_add::<F>(-sv.kp, dn, V::cross_left_add::<F>(sv.n, dkp, V::ZERO))
    } else {
        V::ZERO
    }
}

/// The lanes of `tau`: `dm` with weight, else `d(mb - p x f) = dmb - p x df + f x dp`.
#[inline(always)]
fn moment_lanes<const F: bool, const N: usize>(
    g: bool,
    k: &Start<N>,
    sv: &Rk4Stage,
    f: DVec3,
    dp: V<N>,
    dm: V<N>,
) -> V<N> {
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
fn first_rate<const F: bool, const N: usize>(
    law: &Law<N>,
    g: bool,
    k: &Start<N>,
    sv: &Rk4Stage,
    f: DVec3,
    j: usize,
) -> Lanes<N> {
    let phi = k.phi;
    let dtau = moment_lanes::<F, N>(g, k, sv, f, k.dp, k.dm);
    let db = V::cross_left_add::<F>(sv.tau, phi, dtau);
    let dth = strain::<F, N>(law, j, sv, db);
    let dkp = match law.ext {
        // v = e_x + e ∘ n: d = phi x v + e ∘ (n x phi + dn)
        true => V::cross_left_add::<F>(-sv.v, phi, V::cross_left_add::<F>(sv.n, phi, k.df).mul_elem(sv.e)),
        false => V {
            x: L::ZERO,
            y: phi.z,
            z: phi.y.s(-1.0),
        },
    };
    let dm = moment_rate::<F, N>(g, sv, k.df, dkp);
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
fn rate<const F: bool, const N: usize>(
    law: &Law<N>,
    g: bool,
    k: &Start<N>,
    sv: &Rk4Stage,
    f: DVec3,
    y: &Lanes<N>,
    j: usize,
) -> Lanes<N> {
    let a = &sv.a;
    let dtau = moment_lanes::<F, N>(g, k, sv, f, y.dp, y.dm);
    let db = y.da.local_add::<F>(sv.tau, local_add::<F, N>(a, dtau, V::ZERO));
    let dth = strain::<F, N>(law, j, sv, db);
    let dkp = if law.ext {
        // A v, v = e_x + e ∘ A^T n: d = L v + A (e ∘ (L^T n + A^T dn))
        let dv =
            y.da.local_add::<F>(sv.n, local_add::<F, N>(a, k.df, V::ZERO))
                .mul_elem(sv.e);
        y.da.mul_vec_add::<F>(sv.v, mul_vec_add::<F, N>(a, dv, V::ZERO))
    } else {
        y.da.x
    };
    let dm = moment_rate::<F, N>(g, sv, k.df, dkp);
    Lanes {
        da: frame_rate::<F, N>(a, &y.da, sv.theta, dth),
        dp: dkp,
        dm,
    }
}

/// The stage input's lanes `start + c rate` (the position's only without weight, the
/// moment's only with: each is read by the rates only then).
#[inline(always)]
fn stage<const F: bool, const N: usize>(k: &Start<N>, r: &Lanes<N>, c: f64, g: bool) -> Lanes<N> {
    Lanes {
        da: skew_add::<F, N>(&k.phi, c, &r.da),
        dp: if g { V::ZERO } else { r.dp.madd::<F>(c, k.dp) },
        dm: if g { r.dm.madd::<F>(c, k.dm) } else { V::ZERO },
    }
}

/// `acc + w r` (the stages' rates summed as they come; the moment's only with weight).
#[inline(always)]
fn accumulate<const F: bool, const N: usize>(acc: &mut Lanes<N>, r: &Lanes<N>, w: f64, g: bool) {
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
/// each step in the axes of its first frame (docs/MODEL.md, "Uncertainty: tangents"):
/// `out(i, F_i, F_i^T dp_i, phi_i)` for each point i = 1..=segments, with
/// `dF_i = F_i [phi_i x]`. The lanes of a stage's frame are `L = F^T dF_stage`: `[phi x]`
/// for the first stage (three lanes, not nine), and the step's end returns to three by
/// the re-orthonormalisation's derivative.
#[inline(always)]
fn lanes<const F: bool, const N: usize>(
    law: &Law<N>,
    load: &Load<N>,
    tape: &Tape,
    out: &mut impl FnMut(usize, &DMat3, &V<N>, &V<N>),
) {
    let g = load.weight.is_some();
    let h = load.step;
    let (half, sixth) = (0.5 * h, h / 6.0);
    let (mut phi, mut dp, mut dm) = (V::ZERO, V::ZERO, if g { load.dmoment } else { V::ZERO });
    for (i, (sv, st)) in tape.stages.chunks_exact(4).zip(&tape.steps).enumerate() {
        let j = 2 * i;
        let k = Start {
            phi,
            dp,
            dm,
            df: local_add::<F, N>(&st.start, load.dforce, V::ZERO),
            dmb: if g {
                V::ZERO
            } else {
                local_add::<F, N>(&st.start, load.dmoment, V::ZERO)
            },
        };
        let f = st.f;
        let k1 = first_rate::<F, N>(law, g, &k, &sv[0], f, j);
        let mut acc = k1;
        let k2 = rate::<F, N>(law, g, &k, &sv[1], f, &stage::<F, N>(&k, &k1, half, g), j + 1);
        accumulate::<F, N>(&mut acc, &k2, 2.0, g);
        let k3 = rate::<F, N>(law, g, &k, &sv[2], f, &stage::<F, N>(&k, &k2, half, g), j + 1);
        accumulate::<F, N>(&mut acc, &k3, 2.0, g);
        let k4 = rate::<F, N>(law, g, &k, &sv[3], f, &stage::<F, N>(&k, &k3, h, g), j + 2);
        accumulate::<F, N>(&mut acc, &k4, 1.0, g);
        let da = skew_add::<F, N>(&k.phi, sixth, &acc.da);
        phi = V {
            x: da
                .z
                .dot_add::<F>(st.gamma, da.y.dot_add::<F>(st.beta, da.x.dot::<F>(st.alpha))),
            y: da.x.dot::<F>(st.zr),
            z: da.x.dot::<F>(st.yr),
        };
        dp = local_add::<F, N>(&st.q, acc.dp.madd::<F>(sixth, k.dp), V::ZERO);
        dm = if g {
            local_add::<F, N>(&st.q, acc.dm.madd::<F>(sixth, k.dm), V::ZERO)
        } else {
            V::ZERO
        };
        out(i + 1, &st.end, &dp, &phi);
    }
}

/// `sum_l v_l v_l^T` over the lanes (the lanes' outer products summed, a symmetric 3 x 3).
#[inline(always)]
pub(crate) fn outer_sum<const N: usize>(v: &V<N>) -> DMat3 {
    let dot = |a: &L<N>, b: &L<N>| {
        let mut s = 0.0;
        for (x, y) in a.0.iter().zip(&b.0) {
            s += x * y;
        }
        s
    };
    let (xx, xy, xz) = (dot(&v.x, &v.x), dot(&v.x, &v.y), dot(&v.x, &v.z));
    let (yy, yz, zz) = (dot(&v.y, &v.y), dot(&v.y, &v.z), dot(&v.z, &v.z));
    DMat3::from_cols(DVec3::new(xx, xy, xz), DVec3::new(xy, yy, yz), DVec3::new(xz, yz, zz))
}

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
            if avx2 && std::arch::is_x86_feature_detected!("avx512f") {
                return Build::Avx512;
            }
            if avx2 {
                return Build::Avx2;
            }
        }
        Build::Portable
    }
}

/// Runs `rk4`'s lane pass on `build`, from the value on `tape` (`out` as [`lanes`]).
#[inline(always)]
pub(crate) fn run_rk4<const N: usize>(
    build: Build,
    law: &Law<N>,
    load: &Load<N>,
    tape: &Tape,
    out: &mut impl FnMut(usize, &DMat3, &V<N>, &V<N>),
) {
    debug_assert_eq!(tape.steps.len(), load.segments, "a tape for this many steps");
    #[cfg(target_arch = "x86_64")]
    match build {
        // SAFETY: `Build::detect` chose these only where the CPU has the features.
        Build::Avx512 => return unsafe { rk4_avx512(law, load, tape, out) },
        Build::Avx2 => return unsafe { rk4_avx2(law, load, tape, out) },
        Build::Portable => {}
    }
    let _ = build;
    rk4_portable(law, load, tape, out)
}

#[inline(never)]
fn rk4_portable<const N: usize>(
    law: &Law<N>,
    load: &Load<N>,
    tape: &Tape,
    out: &mut impl FnMut(usize, &DMat3, &V<N>, &V<N>),
) {
    lanes::<false, N>(law, load, tape, out)
}

/// # Safety
/// The CPU must have FMA and AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "fma,avx2")]
#[inline(never)]
unsafe fn rk4_avx2<const N: usize>(
    law: &Law<N>,
    load: &Load<N>,
    tape: &Tape,
    out: &mut impl FnMut(usize, &DMat3, &V<N>, &V<N>),
) {
    lanes::<true, N>(law, load, tape, out)
}

/// # Safety
/// The CPU must have FMA, AVX2 and AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "fma,avx2,avx512f")]
#[inline(never)]
unsafe fn rk4_avx512<const N: usize>(
    law: &Law<N>,
    load: &Load<N>,
    tape: &Tape,
    out: &mut impl FnMut(usize, &DMat3, &V<N>, &V<N>),
) {
    lanes::<true, N>(law, load, tape, out)
}
