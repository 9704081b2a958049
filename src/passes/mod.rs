//! Every scheme's base-to-tip pass, written once, generic over its number
//! ([`crate::number::Vector`]) and its law ([`crate::discrete::law::Law`]).
//!
//! An instance is a choice of the two and of fused multiply-add (`FMA`):
//!
//! - the published shape (`crate::estimator`): `glam::DVec3` (`Vec3A` for
//!   `magnus4-f32`) with the law's parts as types ([`law::Parts`]: an effect the rod does
//!   not have is compiled out), each integrator built twice, portable and with FMA
//!   enabled (`#[target_feature]`), chosen at run time;
//! - the shape's sensitivities (`crate::uncertainty`): [`crate::number::jet::V3`] of
//!   jets with the law as run-time tables ([`law::Tables`]), one portable pass per
//!   scheme ([`run_tables`]): the same map and its exact derivative, every branch taken
//!   on the value as the plain pass takes it.
//!
//! Each pass is a single flat loop over the points, handing each to a [`Points`] (the
//! shape buffer, or the sensitivities' sink); no allocation.
//!
//! - [`chain`]: the serial chains (`chain`, `chain-exact`, `chain-cardan`, `chain-mid`);
//! - [`rk4`]: the continuous rod by classic RK4, the frame as a matrix (`rk4`, with the
//!   tape its own sensitivity pass reads) or a quaternion (`rk4-quat`);
//! - [`body`]: the body-frame schemes (`magnus4`, `magnus4-f32`, `rk6`).

pub(crate) mod body;
pub(crate) mod chain;
pub(crate) mod rk4;
pub(crate) mod tape;

use glam::DVec3;

use crate::discrete::law::{self, Law};
use crate::number::{Mat, Quat, Real, Vector};
use crate::scheme::Scheme;
use crate::shape::RodShape;
use tape::NoTape;

/// The base wrench and the discretisation, in the pass's number.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Load<V> {
    /// Base force, N, base frame.
    pub force: V,
    /// Base moment about p0, N·m, base frame.
    pub moment: V,
    /// Segment length (chains) or step (integrators), m.
    pub step: f64,
    /// Segments.
    pub segments: usize,
}

/// Where a pass hands its points: point `i` (1..=segments) with its position and frame.
pub(crate) trait Points<V: Vector> {
    /// Point `i`.
    fn point(&mut self, i: usize, p: &V, rot: &Mat<V>);
    /// Point `i` of a quaternion scheme, its frame made from the unit quaternion `q`.
    #[inline(always)]
    fn point_quat(&mut self, i: usize, p: &V, rot: &Mat<V>, _q: &Quat<V>) {
        self.point(i, p, rot);
    }
}

/// The published shape's points `1..=segments`, as slices of known length (so that the
/// passes' stores need no bounds check of their own); the base point is the caller's.
pub(crate) struct ShapePoints<'a> {
    positions: &'a mut [DVec3],
    rotations: &'a mut [glam::DMat3],
}

impl<'a> ShapePoints<'a> {
    /// The points of `shape`, for a pass of `segments` segments.
    ///
    /// # Panics
    /// If `shape` has fewer than `segments + 1` points (the estimator checks it first).
    #[inline(always)]
    pub(crate) fn new(shape: &'a mut RodShape, segments: usize) -> Self {
        let (positions, rotations) = (&mut shape.positions[..=segments], &mut shape.rotations[..=segments]);
        Self { positions, rotations }
    }
}

/// The published shape: the values in f64.
impl<V: Vector> Points<V> for ShapePoints<'_> {
    #[inline(always)]
    fn point(&mut self, i: usize, p: &V, rot: &Mat<V>) {
        self.positions[i] = p.value();
        // Column by column (the same bits as `rot.value()`, without a copy between).
        let r = &mut self.rotations[i];
        (r.x_axis, r.y_axis, r.z_axis) = (rot.x.value(), rot.y.value(), rot.z.value());
    }
    #[inline(always)]
    fn point_quat(&mut self, i: usize, p: &V, rot: &Mat<V>, q: &Quat<V>) {
        self.positions[i] = p.value();
        self.rotations[i] = V::publish(rot, q);
    }
}

/// Any reader of the points `(i, p_i, F_i)`, behind a trait object (so that a pass is
/// compiled once, whoever reads it).
pub(crate) type Reader<'a, V> = dyn FnMut(usize, &V, &Mat<V>) + 'a;

impl<V: Vector> Points<V> for Reader<'_, V> {
    #[inline(always)]
    fn point(&mut self, i: usize, p: &V, rot: &Mat<V>) {
        self(i, p, rot)
    }
}

/// Runs `scheme`'s pass, portable, with the law decided at run time (one pass per scheme
/// and number): `out(i, p_i, F_i)` for each point i = 1..=segments. `magnus4-f32` runs as
/// `magnus4` (its f32 rounding has no derivative). Returns `chain-exact`'s largest joint
/// residual (0 for the others).
pub(crate) fn run_tables<V: Vector>(scheme: Scheme, law: &law::Tables<V>, load: &Load<V>, out: &mut Reader<V>) -> f64 {
    // Each scheme its own function (not inlined into one body: the passes of all schemes
    // in one body took LLVM minutes to optimise).
    #[inline(never)]
    fn chain_exact<V: Vector>(l: &law::Tables<V>, d: &Load<V>, o: &mut Reader<V>) -> f64 {
        chain::chain_exact::<V, _, _>(l, d, o)
    }
    #[inline(never)]
    fn links<V: Vector>(s: Scheme, l: &law::Tables<V>, d: &Load<V>, o: &mut Reader<V>) {
        match s {
            Scheme::ChainCardan => chain::chain_cardan::<V, _, _>(l, d, o),
            Scheme::ChainMid => chain::chain_mid::<V, _, _>(l, d, o),
            _ => chain::chain::<V, _, _>(l, d, o),
        }
    }
    #[inline(never)]
    fn rk4<V: Vector>(l: &law::Tables<V>, d: &Load<V>, o: &mut Reader<V>) {
        rk4::rk4::<V, _, false, _, _>(l, d, o, &mut NoTape)
    }
    #[inline(never)]
    fn rk4_quat<V: Vector>(l: &law::Tables<V>, d: &Load<V>, o: &mut Reader<V>) {
        rk4::rk4_quat::<V, _, _>(l, d, o)
    }
    #[inline(never)]
    fn magnus4<V: Vector>(l: &law::Tables<V>, d: &Load<V>, o: &mut Reader<V>) {
        body::magnus4::<V, _, false, _>(l, d, o)
    }
    #[inline(never)]
    fn rk6<V: Vector>(l: &law::Tables<V>, d: &Load<V>, o: &mut Reader<V>) {
        body::rk6::<V, _, false, _>(l, d, o)
    }
    match scheme {
        Scheme::ChainExact => return chain_exact(law, load, out),
        Scheme::Chain | Scheme::ChainCardan | Scheme::ChainMid => links(scheme, law, load, out),
        Scheme::Rk4 => rk4(law, load, out),
        Scheme::Rk4Quat => rk4_quat(law, load, out),
        Scheme::Magnus4 | Scheme::Magnus4F32 => magnus4(law, load, out),
        Scheme::Rk6 => rk6(law, load, out),
    }
    0.0
}

/// The strain from the local moment, `theta = theta_hat + diag(k)^-1 b`, at sample
/// point `j` (docs/MODEL.md, the rod: eq. 15 solved for theta).
#[inline(always)]
pub(crate) fn strain<V: Vector, L: Law<V>, const FMA: bool>(law: &L, j: usize, b: V) -> V {
    let k = law.compliance(j);
    let theta = match law.intrinsic(j) {
        Some(hat) => k.madd_cst::<FMA>(b, hat),
        None => k.mul_elem(b),
    };
    // A sensitivity pass's change of the chambers' values (zero value: theta unchanged).
    match law.intrinsic_change(j) {
        Some(d) => theta + d,
        None => theta,
    }
}

/// Most fixed-point steps of the tendons' local solve ([`section`]); the estimator
/// refuses tensions whose contraction factor would need more (`estimator`: 0.5).
pub(crate) const TENDON_STEPS: usize = 64;

/// The section at sample point `j` from its total loads in the body frame, the moment
/// `mu` and the force `nu` (docs/MODEL.md, "Tendons and chambers"): the strain `theta`,
/// the backbone's moment `mu_b` and the tendons' pull `sum tau_i t_i` (body frame; zero
/// without tendons), so that the backbone's force is `nu - pull`.
///
/// Without tendons, `theta = strain(mu)`, `mu_b = mu`. With tendons the backbone
/// carries `mu_b = mu - sum tau_i r_i x t_i`, `nu_b = nu - sum tau_i t_i`, and each
/// tendon's unit tangent `t_i = (v + u x r_i) / |v + u x r_i|` depends on the strain
/// `u` (per length) and `v = e_x + C nu_b`: solved here by fixed-point steps from
/// `t_i = e_x`, each accepted on the value, until the strain stops changing (a local
/// solve at the point, never over the rod). The map contracts by about
/// `sum tau_i (|r_i|^2 / k_min + C_max)`; the estimator refuses tensions that make it
/// 0.5 or more, so [`TENDON_STEPS`] reach round-off. One tendon bending the rod in its
/// own plane has `t = e_x` exactly: the first step is the solution.
#[inline(always)]
pub(crate) fn section<V: Vector, L: Law<V>, const FMA: bool>(law: &L, j: usize, mu: V, nu: V) -> (V, V, V) {
    let zero = V::cst(DVec3::ZERO);
    let Some(tendons) = law.tendons() else {
        return (strain::<V, L, FMA>(law, j, mu), mu, zero);
    };
    let ext = law.extension(j);
    // The tendons' moment and force on the section for the strain per length `u` and
    // the centreline rate `v`.
    let pull = |u: V, v: V| {
        let (mut m, mut f) = (zero, zero);
        for (i, t) in tendons.list.iter().enumerate() {
            let r = V::cst(t.offset);
            let dir = tendon_tangent(u, v, r);
            f = dir.madd_f::<FMA>(t.tension, f);
            m = r.cross(dir).madd_f::<FMA>(t.tension, m);
            // A sensitivity pass's change of the tension (zero value: the pull unchanged).
            if let Some(d) = law.tension_change(i) {
                f += dir * d;
                m += r.cross(dir) * d;
            }
        }
        (m, f)
    };
    let e_x = V::cst(DVec3::X);
    let (mut pm, mut pf) = pull(zero, e_x);
    let mut theta = strain::<V, L, FMA>(law, j, mu - pm);
    for _ in 0..TENDON_STEPS {
        let v = ext.map_or(e_x, |c| (nu - pf).mul_cst_add::<FMA>(c, DVec3::X));
        (pm, pf) = pull(theta.scale(tendons.per_length), v);
        let next = strain::<V, L, FMA>(law, j, mu - pm);
        let change = (next - theta).value().length();
        theta = next;
        // Stops at round-off (and on a NaN, which the estimator then refuses).
        if change.is_nan() || change <= 1e-15 * theta.value().length() {
            break;
        }
    }
    (theta, mu - pm, pf)
}

/// A tendon's unit tangent in the body frame at the offset `r`, for the strain per length
/// `u` and the centreline rate `v`: `(v + u x r) / |v + u x r|` (the tangent of `p + F r`).
#[inline(always)]
pub(crate) fn tendon_tangent<V: Vector>(u: V, v: V, r: V) -> V {
    let w = u.cross(r) + v;
    w * w.length().recip()
}

/// The centreline rate in the base frame, `F v` with `v = e_x + C nu` (`C` the stretch
/// and shear compliance at point `j`, `nu = F^T n` the internal force in the body
/// frame); `F e_x` when the rod neither stretches nor shears.
#[inline(always)]
pub(crate) fn body_centreline_rate<V: Vector, L: Law<V>, const FMA: bool>(law: &L, j: usize, rot: &Mat<V>, nu: V) -> V {
    match law.extension(j) {
        Some(c) => rot.mul_vec(nu.mul_cst_add::<FMA>(c, DVec3::X)),
        None => rot.x,
    }
}

/// [`body_centreline_rate`] from the internal force `n` in the base frame.
#[inline(always)]
pub(crate) fn centreline_rate<V: Vector, L: Law<V>, const FMA: bool>(law: &L, j: usize, rot: &Mat<V>, n: V) -> V {
    match law.extension(j) {
        Some(c) => rot.mul_vec(rot.local(n).mul_cst_add::<FMA>(c, DVec3::X)),
        None => rot.x,
    }
}

/// `F [theta x]`: the derivative of a frame along the rod, dF/ds (paper eq. 1).
#[inline(always)]
pub(crate) fn frame_derivative<V: Vector>(f: &Mat<V>, th: V) -> Mat<V> {
    let (x, y, z) = th.xyz();
    Mat::from_cols(f.y * z - f.z * y, f.z * x - f.x * z, f.x * y - f.y * x)
}

/// `[theta x]`.
#[inline(always)]
pub(crate) fn skew<V: Vector>(t: V) -> Mat<V> {
    let (x, y, z) = t.xyz();
    let o = V::R::cst(0.0);
    Mat::from_cols(V::new(o, z, -y), V::new(-z, o, x), V::new(y, -x, o))
}

/// Re-orthonormalisation, tangent first (the tangent carries the positions),
/// then y and z treated alike: `y = normalize(u + v x t)` with u, v the parts of y,
/// z normal to the tangent t, `z = t x y`. Unlike Gram-Schmidt on y then z this
/// commutes with rotations about the tangent, so an isotropic rod keeps its
/// axial symmetry exactly (tests/it/invariants.rs).
#[inline(always)]
pub(crate) fn reorthonormalise<V: Vector>(f: &Mat<V>) -> Mat<V> {
    let lx = f.x.length();
    let x = f.x * lx.recip();
    let u = f.y - x * x.dot(f.y);
    let v = f.z - x * x.dot(f.z);
    let w = u + v.cross(x);
    let lw = w.length();
    let y = w * lw.recip();
    // A matrix far from any rotation (an RK4 step of many radians: docs/limits.md) can
    // have lengths past f64's range, which would give zero axes, a finite frame that is
    // no rotation: NaN instead, so that the estimate is refused as not finite. Never
    // taken for a finite frame.
    if !(lx.value().is_finite() && lw.value().is_finite()) {
        return Mat::cst(&glam::DMat3::NAN);
    }
    Mat::from_cols(x, y, x.cross(y))
}

/// Passing a straight segment `d` (from A to B = A + d) whose weight `w` acts at
/// its centre: the running internal force `n` and moment `m` (about the current
/// point) become those at B (docs/MODEL.md, passing a link with weight: chain form of
/// `m' = -p' x n`).
#[inline(always)]
pub(crate) fn pass_segment<V: Vector>(m: &mut V, n: &mut V, d: V, w: V) {
    *m += d.scale(0.5).cross(w) - d.cross(*n);
    *n -= w;
}
