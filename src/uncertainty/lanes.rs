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

    #[inline(always)]
    fn add(self, b: Self) -> Self {
        let mut o = self.0;
        for (x, y) in o.iter_mut().zip(&b.0) {
            *x += *y;
        }
        Self(o)
    }

    #[inline(always)]
    fn sub(self, b: Self) -> Self {
        let mut o = self.0;
        for (x, y) in o.iter_mut().zip(&b.0) {
            *x -= *y;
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
    const ZERO: Self = Self {
        x: V::ZERO,
        y: V::ZERO,
        z: V::ZERO,
    };

    /// `self s + c`.
    #[inline(always)]
    fn madd<const F: bool>(&self, s: f64, c: &Self) -> Self {
        Self {
            x: self.x.madd::<F>(s, c.x),
            y: self.y.madd::<F>(s, c.y),
            z: self.z.madd::<F>(s, c.z),
        }
    }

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

/// `v / |v|` and its derivative `(dv - u (u . dv)) / |v|`.
#[inline(always)]
fn normalize<const F: bool, const N: usize>(v: DVec3, dv: V<N>) -> (DVec3, V<N>) {
    let r = v.length_squared().sqrt().recip();
    let u = v * r;
    let t = dv.dot::<F>(u).s(-1.0);
    // (dv + u (-(u . dv))) r
    let d = V {
        x: t.madd::<F>(u.x, dv.x).s(r),
        y: t.madd::<F>(u.y, dv.y).s(r),
        z: t.madd::<F>(u.z, dv.z).s(r),
    };
    (u, d)
}

/// `u - x (x . u)` (u's part orthogonal to the unit x) and its derivative.
#[inline(always)]
fn reject<const F: bool, const N: usize>(x: DVec3, dx: V<N>, u: DVec3, du: V<N>) -> (DVec3, V<N>) {
    let c = x.dot(u);
    // d(x . u) = dx . u + x . du
    let dc = du.dot::<F>(x).add(dx.dot::<F>(u));
    let d = V {
        x: dc.madd::<F>(-x.x, dx.x.madd::<F>(-c, du.x)),
        y: dc.madd::<F>(-x.y, dx.y.madd::<F>(-c, du.y)),
        z: dc.madd::<F>(-x.z, dx.z.madd::<F>(-c, du.z)),
    };
    (u - x * c, d)
}

/// `rk4`'s re-orthonormalisation (tangent first, then y and z alike; `reorthonormalise`
/// in kernels.rs) and its derivative.
#[inline(always)]
fn reorthonormalise<const F: bool, const N: usize>(a: &DMat3, da: &M<N>) -> (DMat3, M<N>) {
    let (x, dx) = normalize::<F, N>(a.x_axis, da.x);
    let (u, du) = reject::<F, N>(x, dx, a.y_axis, da.y);
    let (v, dv) = reject::<F, N>(x, dx, a.z_axis, da.z);
    // w = u + v x x: dw = du + dv x x + v x dx = du - x x dv + v x dx
    let w = u + v.cross(x);
    let dw = V::cross_left_add::<F>(v, dx, V::cross_left_add::<F>(-x, dv, du));
    let (y, dy) = normalize::<F, N>(w, dw);
    // z = x x y: dz = dx x y + x x dy = -(y x dx) + x x dy
    let z = x.cross(y);
    let dz = V::cross_left_add::<F>(-y, dx, V::cross_left_add::<F>(x, dy, V::ZERO));
    (DMat3::from_cols(x, y, z), M { x: dx, y: dy, z: dz })
}

/// The law's values at the sample points, and the lanes' compliance derivatives.
pub(crate) struct Law<'a, const N: usize> {
    /// Compliance: one entry (uniform) or one per sample point.
    pub comp: &'a [DVec3],
    /// Its derivative along the lanes, the same layout (all zero: no stiffness direction).
    pub dcomp: &'a [V<N>],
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

/// The state of `rk4`, value and lanes.
#[derive(Clone, Copy)]
struct State<const N: usize> {
    rot: DMat3,
    p: DVec3,
    m: DVec3,
    drot: M<N>,
    dp: V<N>,
    dm: V<N>,
}

impl<const N: usize> State<N> {
    /// `self + k c` (a stage; `m` only under weight).
    #[inline(always)]
    fn stage<const F: bool>(&self, k: &Self, c: f64, g: bool) -> Self {
        Self {
            rot: DMat3::from_cols(
                k.rot.x_axis * c + self.rot.x_axis,
                k.rot.y_axis * c + self.rot.y_axis,
                k.rot.z_axis * c + self.rot.z_axis,
            ),
            p: k.p * c + self.p,
            m: if g { k.m * c + self.m } else { self.m },
            drot: k.drot.madd::<F>(c, &self.drot),
            dp: k.dp.madd::<F>(c, self.dp),
            dm: if g { k.dm.madd::<F>(c, self.dm) } else { self.dm },
        }
    }
}

/// The rates of `(F, p, m)` at sample point `j` (arc length `s`) and their lanes.
#[inline(always)]
fn rate<const F: bool, const N: usize>(law: &Law<N>, load: &Load<N>, y: &State<N>, j: usize, s: f64) -> State<N> {
    let g = load.weight.is_some();
    let (f, df) = (load.force, load.dforce);
    let (tau, dtau) = if g {
        (y.m, y.dm)
    } else {
        // mb - p x f: d = dmb - p x df + f x dp
        (
            load.moment - y.p.cross(f),
            V::cross_left_add::<F>(f, y.dp, V::cross_left_add::<F>(-y.p, df, load.dmoment)),
        )
    };
    let b = y.rot.transpose() * tau;
    let db = y.drot.local_add::<F>(tau, local_add::<F, N>(&y.rot, dtau, V::ZERO));
    let (c, dc) = if law.comp.len() == 1 {
        (law.comp[0], law.dcomp[0])
    } else {
        (law.comp[j], law.dcomp[j])
    };
    let theta = c * b + pick(law.hat, j).unwrap_or(DVec3::ZERO);
    let dtheta = db.mul_elem_add::<F>(c, dc.mul_elem(b));
    let n = match load.weight {
        Some(q) => f - q * s,
        None => f,
    };
    let (kp, dkp) = match pick(law.ext, j) {
        Some(e) => {
            // F (e_x + e ∘ F^T n): d = dF v + F (e ∘ (dF^T n + F^T dn))
            let v = e * (y.rot.transpose() * n) + DVec3::X;
            let dv = y
                .drot
                .local_add::<F>(n, local_add::<F, N>(&y.rot, df, V::ZERO))
                .mul_elem(e);
            (
                y.rot * v,
                y.drot.mul_vec_add::<F>(v, mul_vec_add::<F, N>(&y.rot, dv, V::ZERO)),
            )
        }
        None => (y.rot.x_axis, y.drot.x),
    };
    // n x dp: d = dn x dp + n x ddp = -(dp x dn) + n x ddp
    let (km, dkm) = if g {
        (
            n.cross(kp),
            V::cross_left_add::<F>(-kp, df, V::cross_left_add::<F>(n, dkp, V::ZERO)),
        )
    } else {
        (DVec3::ZERO, V::ZERO)
    };
    let (krot, dkrot) = frame_rate::<F, N>(&y.rot, &y.drot, theta, dtheta);
    State {
        rot: krot,
        p: kp,
        m: km,
        drot: dkrot,
        dp: dkp,
        dm: dkm,
    }
}

/// `rk4`'s pass (`rk4` in `uncertainty::passes`, the same map) with the derivative along
/// the lanes; `out(i, p_i, dp_i, F_i, dF_i)` for each point i = 1..=segments.
#[inline(always)]
pub(crate) fn rk4<const F: bool, const N: usize>(
    law: &Law<N>,
    load: &Load<N>,
    out: &mut impl FnMut(usize, &V<N>, &DMat3, &M<N>),
) {
    let g = load.weight.is_some();
    let h = load.step;
    let (half, sixth) = (0.5 * h, h / 6.0);
    let mut y = State {
        rot: DMat3::IDENTITY,
        p: DVec3::ZERO,
        m: load.moment,
        drot: M::ZERO,
        dp: V::ZERO,
        dm: load.dmoment,
    };
    for i in 0..load.segments {
        let (j, s) = (2 * i, i as f64 * h);
        // The stages' rates summed as they come, `k1 + 2 k2 + 2 k3 + k4` (fewer live
        // registers than keeping all four), then `y + sum h/6`.
        let k1 = rate::<F, N>(law, load, &y, j, s);
        let mut acc = k1;
        let k2 = rate::<F, N>(law, load, &y.stage::<F>(&k1, half, g), j + 1, s + half);
        acc = acc.stage::<F>(&k2, 2.0, g);
        let k3 = rate::<F, N>(law, load, &y.stage::<F>(&k2, half, g), j + 1, s + half);
        acc = acc.stage::<F>(&k3, 2.0, g);
        let k4 = rate::<F, N>(law, load, &y.stage::<F>(&k3, h, g), j + 2, s + h);
        acc = acc.stage::<F>(&k4, 1.0, g);
        let next = y.stage::<F>(&acc, sixth, g);
        (y.rot, y.drot) = reorthonormalise::<F, N>(&next.rot, &next.drot);
        (y.p, y.dp, y.m, y.dm) = (next.p, next.dp, next.m, next.dm);
        out(i + 1, &y.dp, &y.rot, &y.drot);
    }
}

/// The rotation vectors `vee(F^T dF)` of a frame's derivative along the lanes (the skew
/// part, in the frame's own axes; `frame_tangent` in tangent.rs), as lanes.
#[inline(always)]
pub(crate) fn frame_tangent<const F: bool, const N: usize>(f: &DMat3, df: &M<N>) -> V<N> {
    V {
        x: df.y.dot::<F>(f.z_axis).sub(df.z.dot::<F>(f.y_axis)).s(0.5),
        y: df.z.dot::<F>(f.x_axis).sub(df.x.dot::<F>(f.z_axis)).s(0.5),
        z: df.x.dot::<F>(f.y_axis).sub(df.y.dot::<F>(f.x_axis)).s(0.5),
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
    out: &mut impl FnMut(usize, &V<N>, &DMat3, &M<N>),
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
fn rk4_portable<const N: usize>(law: &Law<N>, load: &Load<N>, out: &mut impl FnMut(usize, &V<N>, &DMat3, &M<N>)) {
    rk4::<false, N>(law, load, out)
}

/// # Safety
/// The CPU must have FMA and AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "fma,avx2")]
#[inline(never)]
unsafe fn rk4_avx2<const N: usize>(law: &Law<N>, load: &Load<N>, out: &mut impl FnMut(usize, &V<N>, &DMat3, &M<N>)) {
    rk4::<true, N>(law, load, out)
}

/// # Safety
/// The CPU must have FMA, AVX2 and AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "fma,avx2,avx512f")]
#[inline(never)]
unsafe fn rk4_avx512<const N: usize>(law: &Law<N>, load: &Load<N>, out: &mut impl FnMut(usize, &V<N>, &DMat3, &M<N>)) {
    rk4::<true, N>(law, load, out)
}
