//! The tape of the `rk4` pass: the interface through which `rk4` writes the values of
//! its stages and steps as it estimates, for its sensitivity pass to read
//! (`uncertainty::lanes` implements it on its own tapes, in f64 and in f32), and
//! [`NoTape`], which writes nothing (the plain estimate: the writes compiled away).

use glam::{DMat3, DVec3};

use super::reorthonormalise;
use crate::number::Mat;

/// Where `rk4` writes what `rk4`'s sensitivity pass (`uncertainty::lanes`) reads of one
/// stage's value, in the axes of its step's first frame `F` (each vector `F^T` of the
/// world one), each tape in its own precision: the stage's frame `F a`, the moment
/// `tau` and its local `b = a^T tau`, the strain, the position (weightless), the
/// internal force `n`, the position's rate `a v` and `v`, the compliance and the stretch
/// and shear compliance at its sample point. `rk4` writes only what the sensitivity pass
/// reads for the rod: the frame from the second stage on (the first's is I), the
/// position without weight, the force and the position's rate with weight, the force,
/// `v` and the stretch compliance with stretch.
pub(crate) trait Rk4Slot {
    /// The moment, its local, the strain and the compliance.
    fn law(&mut self, tau: DVec3, b: DVec3, theta: DVec3, c: DVec3);
    /// The stage's frame `a`.
    fn frame(&mut self, a: &DMat3);
    /// The position (weightless).
    fn position(&mut self, p: DVec3);
    /// The internal force and the position's rate (with weight).
    fn weighted(&mut self, n: DVec3, kp: DVec3);
    /// The internal force, `v` and the stretch and shear compliance (with stretch).
    fn stretch(&mut self, n: DVec3, v: DVec3, e: DVec3);
}

/// What `rk4`'s sensitivity pass reads of one step's value: its first frame `F` and last
/// `F q` (world), `q`, the base force in `F`'s axes, and the coefficients of the
/// re-orthonormalisation's derivative (`uncertainty::lanes`: the rotation vector of
/// `dq` along `da` is `(da_x . alpha + da_y . beta + da_z . gamma, da_x . zr, da_x . yr)`).
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Rk4Step {
    pub start: DMat3,
    pub end: DMat3,
    pub q: DMat3,
    pub f: DVec3,
    pub alpha: DVec3,
    pub beta: DVec3,
    pub gamma: DVec3,
    pub zr: DVec3,
    pub yr: DVec3,
}

impl Rk4Step {
    /// The step from `start` to `end` (`start q`, `q` the re-orthonormalisation of `a`).
    ///
    /// With `r = |a_x|` and `w = u + v x x` ([`reorthonormalise`]): `y . dx = y . da_x / r`
    /// and `z . dx = z . da_x / r` (y and z are normal to x), and `z . dy = z . dw / |w|`
    /// with `z . dw = z . da_y - y . da_z + (c_z y - c_y z + (z x v)_perp) . da_x / r`
    /// (`c_y = x . a_y`, `c_z = x . a_z`, `_perp` the part normal to x).
    #[inline(always)]
    pub(crate) fn new(a: &DMat3, start: DMat3, end: DMat3, f: DVec3) -> Self {
        let q = reorthonormalise(&Mat::<DVec3>::cst(a)).value();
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

/// Where `rk4` writes its value for the sensitivity pass, or nothing ([`NoTape`]: the
/// plain estimate, the writes compiled away).
pub(crate) trait Rk4Tape {
    /// False for [`NoTape`].
    const ON: bool;
    /// Where a stage is written.
    type Slot: Rk4Slot;
    /// Stage `k` (0..4) of step `i`, to be written (`None`: not on this tape).
    fn stage(&mut self, i: usize, k: usize) -> Option<&mut Self::Slot>;
    /// Step `i`.
    fn step(&mut self, i: usize, v: Rk4Step);
}

/// Writes nothing: the plain estimate's tape.
pub(crate) struct NoTape;

impl Rk4Slot for NoTape {
    fn law(&mut self, _: DVec3, _: DVec3, _: DVec3, _: DVec3) {}
    fn frame(&mut self, _: &DMat3) {}
    fn position(&mut self, _: DVec3) {}
    fn weighted(&mut self, _: DVec3, _: DVec3) {}
    fn stretch(&mut self, _: DVec3, _: DVec3, _: DVec3) {}
}

impl Rk4Tape for NoTape {
    const ON: bool = false;
    type Slot = NoTape;
    #[inline(always)]
    fn stage(&mut self, _: usize, _: usize) -> Option<&mut NoTape> {
        None
    }
    #[inline(always)]
    fn step(&mut self, _: usize, _: Rk4Step) {}
}
