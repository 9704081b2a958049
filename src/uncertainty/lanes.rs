//! The tangent pass of `rk4` with the directions outermost, as SIMD lanes
//! (docs/MODEL.md, "Uncertainty: tangents").
//!
//! The jet pass (`uncertainty::passes` over [`super::jet::Jet`]) carries every scalar of
//! the scheme as a value and its derivatives side by side, for every scheme. This pass
//! is `rk4`'s alone and is written out by hand: the state's value is stepped once in
//! glam's `DVec3`/`DMat3`, and next to it its derivative along `N` directions, each
//! derivative component an array of `N` lanes (`[f64; N]`). The derivative of a step is
//! linear in the derivative of the state, with coefficients from the value, so every
//! lane operation is a lane times a value plus a lane: one loop over the lanes that the
//! compiler keeps in vector registers (8 lanes are one AVX-512 register, two AVX2
//! registers), stepped with fused multiply-add.
//!
//! It is the derivative of the same discrete map as the jet pass (the stages, the sum,
//! and the re-orthonormalisation of the frame, each differentiated exactly), not the
//! integrated variational equation: `tests/tangents.rs` holds the two to 1e-11 of each
//! other for every rod the jet pass is tested on.

use glam::{DMat3, DVec3};

use super::passes::pick;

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

/// `F [theta x]` (the frame's rate) and its derivative `dF [theta x] + F [dtheta x]`.
#[inline(always)]
fn frame_rate<const F: bool, const N: usize>(f: &DMat3, df: &M<N>, th: DVec3, dth: V<N>) -> (DMat3, M<N>) {
    let value = DMat3::from_cols(
        f.y_axis * th.z - f.z_axis * th.y,
        f.z_axis * th.x - f.x_axis * th.z,
        f.x_axis * th.y - f.y_axis * th.x,
    );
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
    let d = M {
        x: col(df.y, th.z, df.z, th.y, f.y_axis, dth.z, f.z_axis, dth.y),
        y: col(df.z, th.x, df.x, th.z, f.z_axis, dth.x, f.x_axis, dth.z),
        z: col(df.x, th.y, df.y, th.x, f.x_axis, dth.y, f.y_axis, dth.x),
    };
    (value, d)
}

/// `rk4`'s re-orthonormalisation `Q` of `a` (`reorthonormalise` in kernels.rs: the first
/// axis normalised, the other two rejected from it, `y` the normalised `u + v x x`,
/// `z = x x y`) and the rotation vector `vee(Q^T dQ)` of its derivative along `da`, in
/// `Q`'s axes.
///
/// With `r = |a_x|` and `w = u + v x x`: `y . dx = y . da_x / r` and
/// `z . dx = z . da_x / r` (y and z are normal to x), and `z . dy = z . dw / |w|` with
/// `z . dw = z . da_y - y . da_z + (c_z y - c_y z + (z x v)_perp) . da_x / r`
/// (`c_y = x . a_y`, `c_z = x . a_z`, `_perp` the part normal to x): each component of
/// the rotation vector is one dot product of the lanes with value vectors.
#[inline(always)]
fn reorthonormalise<const F: bool, const N: usize>(a: &DMat3, da: &M<N>) -> (DMat3, V<N>) {
    let ir = a.x_axis.length().recip();
    let x = a.x_axis * ir;
    let (cy, cz) = (x.dot(a.y_axis), x.dot(a.z_axis));
    let (u, v) = (a.y_axis - x * cy, a.z_axis - x * cz);
    let w = u + v.cross(x);
    let iw = w.length().recip();
    let y = w * iw;
    let z = x.cross(y);
    let zv = z.cross(v);
    let alpha = (y * cz - z * cy + zv - x * x.dot(zv)) * (ir * iw);
    let phi = V {
        x: da
            .z
            .dot_add::<F>(y * -iw, da.y.dot_add::<F>(z * iw, da.x.dot::<F>(alpha))),
        y: da.x.dot::<F>(z * -ir),
        z: da.x.dot::<F>(y * ir),
    };
    (DMat3::from_cols(x, y, z), phi)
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

/// `[theta x]`.
#[inline(always)]
fn skew(t: DVec3) -> DMat3 {
    DMat3::from_cols(
        DVec3::new(0.0, t.z, -t.y),
        DVec3::new(-t.z, 0.0, t.x),
        DVec3::new(t.y, -t.x, 0.0),
    )
}

/// The law's values at the sample points, and the lanes' compliance derivatives.
pub(crate) struct Law<'a, const N: usize> {
    /// Compliance: one entry (uniform) or one per sample point.
    pub comp: &'a [DVec3],
    /// Its derivative along the lanes, the same layout.
    pub dcomp: &'a [V<N>],
    /// False when `dcomp` is all zero (no lane changes the stiffness): then it is not read.
    pub stiff: bool,
    /// Intrinsic strain: none (empty), uniform (one) or one per point.
    pub hat: &'a [DVec3],
    /// Stretch and shear compliance: none, uniform or one per point.
    pub ext: &'a [DVec3],
}

/// The load of a pass and its lanes.
pub(crate) struct Load<const N: usize> {
    pub force: DVec3,
    pub moment: DVec3,
    pub dforce: V<N>,
    pub dmoment: V<N>,
    /// Weight per length; `None` without.
    pub weight: Option<DVec3>,
    pub step: f64,
    pub segments: usize,
}

/// What one step starts from, in the axes of its first frame `F` (each vector `F^T` of
/// the world one): the base force, the base moment (weightless) or the running moment
/// (with weight), the weight per length, the position; and the lanes: the frame's
/// rotation vector `phi` (`dF = F [phi x]`: after the re-orthonormalisation the frame's
/// derivative is tangent to the rotations), the position's and the moment's, the base
/// force's and the base moment's.
struct Start<const N: usize> {
    f: DVec3,
    mb: DVec3,
    m: DVec3,
    q: DVec3,
    p: DVec3,
    phi: V<N>,
    dp: V<N>,
    dm: V<N>,
    df: V<N>,
    dmb: V<N>,
}

/// A stage's input (frame `F A`, position and moment, in the step's axes, with their
/// lanes, `L = F^T dF_stage`), or a stage's rates in the same axes (`A [theta x]`,
/// `p'`, `m'` and their lanes).
#[derive(Clone, Copy)]
struct State<const N: usize> {
    a: DMat3,
    p: DVec3,
    m: DVec3,
    da: M<N>,
    dp: V<N>,
    dm: V<N>,
}

/// The strain at sample point `j` from the local moment `b`, and its lanes.
#[inline(always)]
fn strain<const F: bool, const N: usize>(law: &Law<N>, j: usize, b: DVec3, db: V<N>) -> (DVec3, V<N>) {
    let j = if law.comp.len() == 1 { 0 } else { j };
    let c = law.comp[j];
    let theta = c * b + pick(law.hat, j).unwrap_or(DVec3::ZERO);
    let dtheta = if law.stiff {
        db.mul_elem_add::<F>(c, law.dcomp[j].mul_elem(b))
    } else {
        db.mul_elem(c)
    };
    (theta, dtheta)
}

/// `m' = n x p'` (with weight) and its lanes `dn x p' + n x dp'`.
#[inline(always)]
fn moment_rate<const F: bool, const N: usize>(g: bool, n: DVec3, kp: DVec3, dn: V<N>, dkp: V<N>) -> (DVec3, V<N>) {
    if g {
        (
            n.cross(kp),
            V::cross_left_add::<F>(-kp, dn, V::cross_left_add::<F>(n, dkp, V::ZERO)),
        )
    } else {
        (DVec3::ZERO, V::ZERO)
    }
}

/// The first stage's rates, where `A = I` and `L = [phi x]`: the general [`rate`] with
/// those put in (`L^T u = u x phi`, `L u = phi x u`,
/// `L [theta x] + [dtheta x] = theta phi^T - (phi . theta) I + [dtheta x]`).
#[inline(always)]
fn first_rate<const F: bool, const N: usize>(law: &Law<N>, load: &Load<N>, k: &Start<N>, j: usize, s: f64) -> State<N> {
    let g = load.weight.is_some();
    let phi = k.phi;
    let (tau, dtau) = if g {
        (k.m, k.dm)
    } else {
        // mb - p x f: d = dmb - p x df + f x dp
        (
            k.mb - k.p.cross(k.f),
            V::cross_left_add::<F>(k.f, k.dp, V::cross_left_add::<F>(-k.p, k.df, k.dmb)),
        )
    };
    let db = V::cross_left_add::<F>(tau, phi, dtau);
    let (th, dth) = strain::<F, N>(law, j, tau, db);
    let n = k.f - k.q * s;
    let (kp, dkp) = match pick(law.ext, j) {
        Some(e) => {
            // v = e_x + e ∘ n: d = phi x v + e ∘ (n x phi + dn)
            let v = e * n + DVec3::X;
            let dv = V::cross_left_add::<F>(n, phi, k.df).mul_elem(e);
            (v, V::cross_left_add::<F>(-v, phi, dv))
        }
        None => (
            DVec3::X,
            V {
                x: L::ZERO,
                y: phi.z,
                z: phi.y.s(-1.0),
            },
        ),
    };
    let (km, dkm) = moment_rate::<F, N>(g, n, kp, k.df, dkp);
    let (p, t, d) = (&phi, th, &dth);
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
    State {
        a: skew(th),
        p: kp,
        m: km,
        da,
        dp: dkp,
        dm: dkm,
    }
}

/// The rates of a later stage `y` at sample point `j` (arc length `s`), in the step's
/// axes, and their lanes.
#[inline(always)]
fn rate<const F: bool, const N: usize>(
    law: &Law<N>,
    load: &Load<N>,
    k: &Start<N>,
    y: &State<N>,
    j: usize,
    s: f64,
) -> State<N> {
    let g = load.weight.is_some();
    let (tau, dtau) = if g {
        (y.m, y.dm)
    } else {
        (
            k.mb - y.p.cross(k.f),
            V::cross_left_add::<F>(k.f, y.dp, V::cross_left_add::<F>(-y.p, k.df, k.dmb)),
        )
    };
    let b = y.a.transpose() * tau;
    let db = y.da.local_add::<F>(tau, local_add::<F, N>(&y.a, dtau, V::ZERO));
    let (th, dth) = strain::<F, N>(law, j, b, db);
    let n = k.f - k.q * s;
    let (kp, dkp) = match pick(law.ext, j) {
        Some(e) => {
            // A v, v = e_x + e ∘ A^T n: d = L v + A (e ∘ (L^T n + A^T dn))
            let v = e * (y.a.transpose() * n) + DVec3::X;
            let dv =
                y.da.local_add::<F>(n, local_add::<F, N>(&y.a, k.df, V::ZERO))
                    .mul_elem(e);
            (
                y.a * v,
                y.da.mul_vec_add::<F>(v, mul_vec_add::<F, N>(&y.a, dv, V::ZERO)),
            )
        }
        None => (y.a.x_axis, y.da.x),
    };
    let (km, dkm) = moment_rate::<F, N>(g, n, kp, k.df, dkp);
    let (ka, dka) = frame_rate::<F, N>(&y.a, &y.da, th, dth);
    State {
        a: ka,
        p: kp,
        m: km,
        da: dka,
        dp: dkp,
        dm: dkm,
    }
}

/// The stage input `start + c rate` (the position only without weight, the moment only
/// with: each is read by the rates only then).
#[inline(always)]
fn stage<const F: bool, const N: usize>(k: &Start<N>, r: &State<N>, c: f64, g: bool) -> State<N> {
    State {
        a: DMat3::from_cols(
            r.a.x_axis * c + DVec3::X,
            r.a.y_axis * c + DVec3::Y,
            r.a.z_axis * c + DVec3::Z,
        ),
        p: if g { DVec3::ZERO } else { r.p * c + k.p },
        m: if g { r.m * c + k.m } else { DVec3::ZERO },
        da: skew_add::<F, N>(&k.phi, c, &r.da),
        dp: if g { V::ZERO } else { r.dp.madd::<F>(c, k.dp) },
        dm: if g { r.dm.madd::<F>(c, k.dm) } else { V::ZERO },
    }
}

/// `acc + w r` (the stages' rates summed as they come; the moment only with weight).
#[inline(always)]
fn accumulate<const F: bool, const N: usize>(acc: &mut State<N>, r: &State<N>, w: f64, g: bool) {
    acc.a = DMat3::from_cols(
        r.a.x_axis * w + acc.a.x_axis,
        r.a.y_axis * w + acc.a.y_axis,
        r.a.z_axis * w + acc.a.z_axis,
    );
    acc.p = r.p * w + acc.p;
    acc.da = M {
        x: r.da.x.madd::<F>(w, acc.da.x),
        y: r.da.y.madd::<F>(w, acc.da.y),
        z: r.da.z.madd::<F>(w, acc.da.z),
    };
    acc.dp = r.dp.madd::<F>(w, acc.dp);
    if g {
        acc.m = r.m * w + acc.m;
        acc.dm = r.dm.madd::<F>(w, acc.dm);
    }
}

/// The step's start at frame `rot`, position `p`, moment `m` (world) with the lanes
/// `phi`, `dp`, `dm` (already in `rot`'s axes).
#[inline(always)]
fn start<const F: bool, const N: usize>(
    load: &Load<N>,
    rot: &DMat3,
    p: DVec3,
    m: DVec3,
    lanes: (V<N>, V<N>, V<N>),
) -> Start<N> {
    let g = load.weight.is_some();
    let t = rot.transpose();
    Start {
        f: t * load.force,
        mb: if g { DVec3::ZERO } else { t * load.moment },
        m: if g { t * m } else { DVec3::ZERO },
        q: t * load.weight.unwrap_or(DVec3::ZERO),
        p: if g { DVec3::ZERO } else { t * p },
        phi: lanes.0,
        dp: lanes.1,
        dm: lanes.2,
        df: local_add::<F, N>(rot, load.dforce, V::ZERO),
        dmb: if g {
            V::ZERO
        } else {
            local_add::<F, N>(rot, load.dmoment, V::ZERO)
        },
    }
}

/// `rk4`'s pass (`rk4` in `uncertainty::passes`, the same map) with its derivative along
/// the lanes, each step in the axes of its first frame (docs/MODEL.md, "Uncertainty:
/// tangents"): `out(i, F_i, F_i^T dp_i, phi_i)` for each point i = 1..=segments, with
/// `dF_i = F_i [phi_i x]`.
///
/// A stage's frame is `F A` with `A = I + c A_prev [theta x]`, and the re-orthonormalised
/// frame of the step's end is `F Q` with `Q` that of `A` (the re-orthonormalisation is
/// the same in any rotated axes), so the lanes of a stage's frame are `L = F^T dF_stage`:
/// `[phi x]` for the first stage (three lanes, not nine), and the step's end returns to
/// three by [`reorthonormalise`].
#[inline(always)]
pub(crate) fn rk4<const F: bool, const N: usize>(
    law: &Law<N>,
    load: &Load<N>,
    out: &mut impl FnMut(usize, &DMat3, &V<N>, &V<N>),
) {
    let g = load.weight.is_some();
    let h = load.step;
    let (half, sixth) = (0.5 * h, h / 6.0);
    let mut rot = DMat3::IDENTITY;
    let (mut p, mut m) = (DVec3::ZERO, load.moment);
    let mut k = start::<F, N>(
        load,
        &rot,
        p,
        m,
        (V::ZERO, V::ZERO, if g { load.dmoment } else { V::ZERO }),
    );
    for i in 0..load.segments {
        let (j, s) = (2 * i, i as f64 * h);
        let k1 = first_rate::<F, N>(law, load, &k, j, s);
        let mut acc = k1;
        let k2 = rate::<F, N>(law, load, &k, &stage::<F, N>(&k, &k1, half, g), j + 1, s + half);
        accumulate::<F, N>(&mut acc, &k2, 2.0, g);
        let k3 = rate::<F, N>(law, load, &k, &stage::<F, N>(&k, &k2, half, g), j + 1, s + half);
        accumulate::<F, N>(&mut acc, &k3, 2.0, g);
        let k4 = rate::<F, N>(law, load, &k, &stage::<F, N>(&k, &k3, h, g), j + 2, s + h);
        accumulate::<F, N>(&mut acc, &k4, 1.0, g);
        let a = DMat3::from_cols(
            acc.a.x_axis * sixth + DVec3::X,
            acc.a.y_axis * sixth + DVec3::Y,
            acc.a.z_axis * sixth + DVec3::Z,
        );
        let (q, phi) = reorthonormalise::<F, N>(&a, &skew_add::<F, N>(&k.phi, sixth, &acc.da));
        p += rot * (acc.p * sixth);
        if g {
            m += rot * (acc.m * sixth);
        }
        rot *= q;
        let dp = local_add::<F, N>(&q, acc.dp.madd::<F>(sixth, k.dp), V::ZERO);
        let dm = if g {
            local_add::<F, N>(&q, acc.dm.madd::<F>(sixth, k.dm), V::ZERO)
        } else {
            V::ZERO
        };
        out(i + 1, &rot, &dp, &phi);
        k = start::<F, N>(load, &rot, p, m, (phi, dp, dm));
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

/// Runs [`rk4`] on `build`.
#[inline(always)]
pub(crate) fn run_rk4<const N: usize>(
    build: Build,
    law: &Law<N>,
    load: &Load<N>,
    out: &mut impl FnMut(usize, &DMat3, &V<N>, &V<N>),
) {
    #[cfg(target_arch = "x86_64")]
    match build {
        // SAFETY: `Build::detect` chose these only where the CPU has the features.
        Build::Avx512 => return unsafe { rk4_avx512(law, load, out) },
        Build::Avx2 => return unsafe { rk4_avx2(law, load, out) },
        Build::Portable => {}
    }
    let _ = build;
    rk4_portable(law, load, out)
}

#[inline(never)]
fn rk4_portable<const N: usize>(law: &Law<N>, load: &Load<N>, out: &mut impl FnMut(usize, &DMat3, &V<N>, &V<N>)) {
    rk4::<false, N>(law, load, out)
}

/// # Safety
/// The CPU must have FMA and AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "fma,avx2")]
#[inline(never)]
unsafe fn rk4_avx2<const N: usize>(law: &Law<N>, load: &Load<N>, out: &mut impl FnMut(usize, &DMat3, &V<N>, &V<N>)) {
    rk4::<true, N>(law, load, out)
}

/// # Safety
/// The CPU must have FMA, AVX2 and AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "fma,avx2,avx512f")]
#[inline(never)]
unsafe fn rk4_avx512<const N: usize>(law: &Law<N>, load: &Load<N>, out: &mut impl FnMut(usize, &DMat3, &V<N>, &V<N>)) {
    rk4::<true, N>(law, load, out)
}
