//! The numbers the schemes compute with. Every scheme's base-to-tip pass
//! (`crate::passes`) is written once over a [`Vector`] and its [`Real`]; an instance is a
//! choice of number:
//!
//! - `glam::DVec3` over `f64`: the published shape (`Estimator`), with fused
//!   multiply-add in the builds that have it (`FMA`, chosen at run time);
//! - `glam::Vec3A` over `f32` (SIMD lanes): `magnus4-f32`;
//! - [`jet::V3`] over a [`jet::Jet`] (a value and its derivatives along several
//!   directions): the shape and its exact derivative, for the sensitivities and the
//!   linearised covariance (`uncertainty`).
//!
//! The frame and the quaternion ([`Mat`], [`Quat`]) are defined once over any
//! [`Vector`]: their algebra is the same in every number. Constants stay `f64` (a
//! step, a tableau's weight) and are rounded to the number's precision where they meet
//! it; branches of a scheme are decided on [`Real::value`], so a jet takes the branch
//! the plain number takes.

pub(crate) mod jet;

use std::ops::{Add, AddAssign, Mul, Neg, Sub, SubAssign};

use glam::{DMat3, DQuat, DVec3, Vec3A};

/// A scalar of a pass: `f64`, `f32`, or a [`jet::Jet`].
pub(crate) trait Real:
    Copy + Add<Output = Self> + Sub<Output = Self> + Mul<Output = Self> + Neg<Output = Self> + AddAssign + SubAssign
{
    /// A constant (rounded to this precision; no derivative).
    fn cst(v: f64) -> Self;
    /// The value (what the scheme's branches decide on), in f64.
    fn value(self) -> f64;
    /// `sqrt x`.
    fn sqrt(self) -> Self;
    /// `1 / x`.
    fn recip(self) -> Self;
    /// `(sin x, cos x)`.
    fn sin_cos(self) -> (Self, Self);
    /// `self a + b`, fused (one rounding) when `FMA`.
    fn madd<const FMA: bool>(self, a: Self, b: Self) -> Self;
    /// `self a` with a constant `a`.
    fn scale(self, a: f64) -> Self;
    /// `self a + c` with a constant `c`, fused when `FMA`.
    #[inline(always)]
    fn madd_cst<const FMA: bool>(self, a: Self, c: f64) -> Self {
        self.madd::<FMA>(a, Self::cst(c))
    }
    /// `self a + b` with a constant `a`, fused when `FMA`.
    #[inline(always)]
    fn madd_f<const FMA: bool>(self, a: f64, b: Self) -> Self {
        self.madd::<FMA>(Self::cst(a), b)
    }
    /// `self + a` with a constant `a`.
    #[inline(always)]
    fn offset(self, a: f64) -> Self {
        self + Self::cst(a)
    }
}

/// A 3-vector of a pass, over its scalar [`Vector::R`].
pub(crate) trait Vector:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Neg<Output = Self>
    + Mul<<Self as Vector>::R, Output = Self>
    + AddAssign
    + SubAssign
{
    /// The scalar.
    type R: Real;
    /// From components.
    fn new(x: Self::R, y: Self::R, z: Self::R) -> Self;
    /// The components.
    fn xyz(self) -> (Self::R, Self::R, Self::R);
    /// A constant (rounded to this precision).
    fn cst(v: DVec3) -> Self;
    /// The value, in f64.
    fn value(self) -> DVec3;
    /// `a . b`, as `(a_x b_x + a_y b_y) + a_z b_z`.
    fn dot(self, b: Self) -> Self::R;
    /// `a x b`.
    fn cross(self, b: Self) -> Self;
    /// Component by component.
    fn mul_elem(self, b: Self) -> Self;
    /// `self ∘ a + b`, component by component, fused when `FMA`.
    fn madd<const FMA: bool>(self, a: Self, b: Self) -> Self;
    /// `self a` with a constant `a`.
    fn scale(self, a: f64) -> Self;
    /// `self a + b` with a constant `a`, fused when `FMA`.
    fn madd_f<const FMA: bool>(self, a: f64, b: Self) -> Self;
    /// `self ∘ a + c` with a constant `c`, fused when `FMA`.
    #[inline(always)]
    fn madd_cst<const FMA: bool>(self, a: Self, c: DVec3) -> Self {
        self.madd::<FMA>(a, Self::cst(c))
    }
    /// `self + c` with a constant `c`.
    #[inline(always)]
    fn add_cst(self, c: DVec3) -> Self {
        self + Self::cst(c)
    }
    /// `self ∘ c + d` with constants `c` and `d`, fused when `FMA`.
    #[inline(always)]
    fn mul_cst_add<const FMA: bool>(self, c: DVec3, d: DVec3) -> Self {
        self.madd::<FMA>(Self::cst(c), Self::cst(d))
    }
    /// `|v|²`.
    #[inline(always)]
    fn length_squared(self) -> Self::R {
        self.dot(self)
    }
    /// `|v|`.
    #[inline(always)]
    fn length(self) -> Self::R {
        self.length_squared().sqrt()
    }
    /// The published (f64) frame of a quaternion scheme's step, from its frame `rot`
    /// and the unit quaternion `q` it was made from: `rot` itself, except where this
    /// precision is coarser than the published one (f32: `q` normalised in f64).
    #[inline(always)]
    fn publish(rot: &Mat<Self>, _q: &Quat<Self>) -> DMat3 {
        rot.value()
    }
}

/// A 3 x 3 matrix by columns (a frame: its columns are the body axes in the base frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Mat<V> {
    /// First column.
    pub x: V,
    /// Second column.
    pub y: V,
    /// Third column.
    pub z: V,
}

impl<V: Vector> Mat<V> {
    /// From columns.
    #[inline(always)]
    pub(crate) fn from_cols(x: V, y: V, z: V) -> Self {
        Self { x, y, z }
    }
    /// The identity.
    #[inline(always)]
    pub(crate) fn identity() -> Self {
        Self::cst(&DMat3::IDENTITY)
    }
    /// A constant matrix.
    #[inline(always)]
    pub(crate) fn cst(m: &DMat3) -> Self {
        Self::from_cols(V::cst(m.x_axis), V::cst(m.y_axis), V::cst(m.z_axis))
    }
    /// The value, in f64.
    #[inline(always)]
    pub(crate) fn value(&self) -> DMat3 {
        DMat3::from_cols(self.x.value(), self.y.value(), self.z.value())
    }
    /// `M v`, as `(x v_x + y v_y) + z v_z`.
    #[inline(always)]
    pub(crate) fn mul_vec(&self, v: V) -> V {
        let (a, b, c) = v.xyz();
        self.x * a + self.y * b + self.z * c
    }
    /// `M N`.
    #[inline(always)]
    pub(crate) fn mul_mat(&self, b: &Self) -> Self {
        Self::from_cols(self.mul_vec(b.x), self.mul_vec(b.y), self.mul_vec(b.z))
    }
    /// `M^T v`, as three dot products (no transpose built).
    #[inline(always)]
    pub(crate) fn local(&self, v: V) -> V {
        V::new(self.x.dot(v), self.y.dot(v), self.z.dot(v))
    }
    /// `c ∘ M + I`, column by column (`c` per row): a Runge-Kutta stage's frame.
    #[inline(always)]
    pub(crate) fn madd_identity<const FMA: bool>(&self, c: f64) -> Self {
        Self::from_cols(
            self.x.madd_f::<FMA>(c, V::cst(DVec3::X)),
            self.y.madd_f::<FMA>(c, V::cst(DVec3::Y)),
            self.z.madd_f::<FMA>(c, V::cst(DVec3::Z)),
        )
    }
    /// The determinant, `z . (x x y)`.
    #[inline(always)]
    pub(crate) fn determinant(&self) -> V::R {
        self.z.dot(self.x.cross(self.y))
    }
    /// `M^-1 v` by Cramer's rule, `det` the determinant: the rows of the inverse are the
    /// columns' cross products over it.
    #[inline(always)]
    pub(crate) fn solve(&self, det: V::R, v: V) -> V {
        let inv = det.recip();
        V::new(
            self.y.cross(self.z).dot(v) * inv,
            self.z.cross(self.x).dot(v) * inv,
            self.x.cross(self.y).dot(v) * inv,
        )
    }
}

/// A quaternion, vector part and scalar part (a frame: `F = R(q / |q|)`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Quat<V: Vector> {
    /// The vector part (x, y, z).
    pub v: V,
    /// The scalar part.
    pub w: V::R,
}

impl<V: Vector> Quat<V> {
    /// The identity rotation.
    #[inline(always)]
    pub(crate) fn identity() -> Self {
        Self {
            v: V::cst(DVec3::ZERO),
            w: V::R::cst(1.0),
        }
    }
    /// Zero.
    #[inline(always)]
    pub(crate) fn zero() -> Self {
        Self {
            v: V::cst(DVec3::ZERO),
            w: V::R::cst(0.0),
        }
    }
    /// `|q|²`.
    #[inline(always)]
    pub(crate) fn length_squared(&self) -> V::R {
        self.v.length_squared() + self.w * self.w
    }
    /// `q a + b` with a constant `a`, fused when `FMA`.
    #[inline(always)]
    pub(crate) fn madd_f<const FMA: bool>(&self, a: f64, b: &Self) -> Self {
        Self {
            v: self.v.madd_f::<FMA>(a, b.v),
            w: self.w.madd_f::<FMA>(a, b.w),
        }
    }
    /// `q s`.
    #[inline(always)]
    pub(crate) fn times(&self, s: V::R) -> Self {
        Self {
            v: self.v * s,
            w: self.w * s,
        }
    }
    /// `q + p`.
    #[inline(always)]
    pub(crate) fn add(&self, b: &Self) -> Self {
        Self {
            v: self.v + b.v,
            w: self.w + b.w,
        }
    }
    /// `q / |q|`.
    #[inline(always)]
    pub(crate) fn normalize(&self) -> Self {
        self.times(self.length_squared().sqrt().recip())
    }
    /// `q (0, theta) / 2`: the rate of a frame turning at `theta` in its own axes
    /// (`F' = F [theta x]`).
    #[inline(always)]
    pub(crate) fn rate(&self, theta: V) -> Self {
        Self {
            v: (theta * self.w + self.v.cross(theta)).scale(0.5),
            w: -self.v.dot(theta).scale(0.5),
        }
    }
    /// The Hamilton product `q p`.
    #[inline(always)]
    pub(crate) fn mul(&self, b: &Self) -> Self {
        Self {
            v: b.v * self.w + self.v * b.w + self.v.cross(b.v),
            w: self.w * b.w - self.v.dot(b.v),
        }
    }
    /// The rotation `R(q / |q|)` of a non-zero quaternion of any norm (a Runge-Kutta
    /// stage's quaternion is off the unit sphere by O(h²)).
    #[inline(always)]
    pub(crate) fn rotation(&self) -> Mat<V> {
        let s = self.length_squared().recip().scale(2.0);
        let (x, y, z) = self.v.xyz();
        let w = self.w;
        let (xx, yy, zz) = (s * x * x, s * y * y, s * z * z);
        let (xy, xz, yz) = (s * x * y, s * x * z, s * y * z);
        let (wx, wy, wz) = (s * w * x, s * w * y, s * w * z);
        let one = V::R::cst(1.0);
        Mat::from_cols(
            V::new(one - yy - zz, xy + wz, xz - wy),
            V::new(xy - wz, one - xx - zz, yz + wx),
            V::new(xz + wy, yz - wx, one - xx - yy),
        )
    }
    /// The rotation of a unit quaternion (no normalisation; glam's `DMat3::from_quat`).
    #[inline(always)]
    pub(crate) fn rotation_unit(&self) -> Mat<V> {
        let (x, y, z) = self.v.xyz();
        let w = self.w;
        let (x2, y2, z2) = (x + x, y + y, z + z);
        let (xx, xy, xz) = (x * x2, x * y2, x * z2);
        let (yy, yz, zz) = (y * y2, y * z2, z * z2);
        let (wx, wy, wz) = (w * x2, w * y2, w * z2);
        let one = V::R::cst(1.0);
        Mat::from_cols(
            V::new(one - (yy + zz), xy + wz, xz - wy),
            V::new(xy - wz, one - (xx + zz), yz + wx),
            V::new(xz + wy, yz - wx, one - (xx + yy)),
        )
    }
}

macro_rules! real_float {
    ($($t:ty),*) => {$(
        #[allow(clippy::unnecessary_cast, reason = "the same code in f64 and f32")]
        impl Real for $t {
            #[inline(always)]
            fn cst(v: f64) -> Self {
                v as $t
            }
            #[inline(always)]
            fn value(self) -> f64 {
                self as f64
            }
            #[inline(always)]
            fn sqrt(self) -> Self {
                <$t>::sqrt(self)
            }
            #[inline(always)]
            fn recip(self) -> Self {
                <$t>::recip(self)
            }
            #[inline(always)]
            fn sin_cos(self) -> (Self, Self) {
                <$t>::sin_cos(self)
            }
            /// Fused only inside a `#[target_feature(enable = "fma")]` pass, where it is an
            /// instruction (elsewhere `mul_add` is a slow software call).
            #[inline(always)]
            fn madd<const FMA: bool>(self, a: Self, b: Self) -> Self {
                if FMA { self.mul_add(a, b) } else { self * a + b }
            }
            #[inline(always)]
            fn scale(self, a: f64) -> Self {
                self * (a as $t)
            }
        }
    )*};
}
real_float!(f64, f32);

impl Vector for DVec3 {
    type R = f64;
    #[inline(always)]
    fn new(x: f64, y: f64, z: f64) -> Self {
        DVec3::new(x, y, z)
    }
    #[inline(always)]
    fn xyz(self) -> (f64, f64, f64) {
        (self.x, self.y, self.z)
    }
    #[inline(always)]
    fn cst(v: DVec3) -> Self {
        v
    }
    #[inline(always)]
    fn value(self) -> DVec3 {
        self
    }
    #[inline(always)]
    fn dot(self, b: Self) -> f64 {
        DVec3::dot(self, b)
    }
    #[inline(always)]
    fn cross(self, b: Self) -> Self {
        DVec3::cross(self, b)
    }
    #[inline(always)]
    fn mul_elem(self, b: Self) -> Self {
        self * b
    }
    #[inline(always)]
    fn madd<const FMA: bool>(self, a: Self, b: Self) -> Self {
        if FMA { self.mul_add(a, b) } else { self * a + b }
    }
    #[inline(always)]
    fn scale(self, a: f64) -> Self {
        self * a
    }
    #[inline(always)]
    fn madd_f<const FMA: bool>(self, a: f64, b: Self) -> Self {
        self.madd::<FMA>(DVec3::splat(a), b)
    }
}

impl Vector for Vec3A {
    type R = f32;
    #[inline(always)]
    fn new(x: f32, y: f32, z: f32) -> Self {
        Vec3A::new(x, y, z)
    }
    #[inline(always)]
    fn xyz(self) -> (f32, f32, f32) {
        (self.x, self.y, self.z)
    }
    #[inline(always)]
    fn cst(v: DVec3) -> Self {
        v.as_vec3a()
    }
    #[inline(always)]
    fn value(self) -> DVec3 {
        self.as_dvec3()
    }
    #[inline(always)]
    fn dot(self, b: Self) -> f32 {
        Vec3A::dot(self, b)
    }
    #[inline(always)]
    fn cross(self, b: Self) -> Self {
        Vec3A::cross(self, b)
    }
    #[inline(always)]
    fn mul_elem(self, b: Self) -> Self {
        self * b
    }
    /// One `vfmadd` on the whole register when fused (glam's own `mul_add` splits the
    /// lanes unless built with `target-feature=+fma`).
    #[inline(always)]
    fn madd<const FMA: bool>(self, a: Self, b: Self) -> Self {
        #[cfg(target_arch = "x86_64")]
        if FMA {
            use std::arch::x86_64::{__m128, _mm_fmadd_ps};
            let (x, y, z): (__m128, __m128, __m128) = (self.into(), a.into(), b.into());
            // SAFETY: `FMA` is true only inside the fused passes, compiled with FMA
            // enabled and run only where the CPU has it (`crate::estimator`).
            return unsafe { _mm_fmadd_ps(x, y, z) }.into();
        }
        self * a + b
    }
    #[inline(always)]
    fn scale(self, a: f64) -> Self {
        self * (a as f32)
    }
    #[inline(always)]
    fn madd_f<const FMA: bool>(self, a: f64, b: Self) -> Self {
        self.madd::<FMA>(Vec3A::splat(a as f32), b)
    }
    /// The quaternion normalised in f64 and turned into a rotation matrix in f64: a
    /// rotation to f64's round-off, whatever f32's.
    #[inline(always)]
    fn publish(_rot: &Mat<Self>, q: &Quat<Self>) -> DMat3 {
        let v = q.v.as_dvec3();
        DMat3::from_quat(DQuat::from_xyzw(v.x, v.y, v.z, q.w as f64).normalize())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solve_inverts() {
        let m = Mat::<DVec3>::from_cols(
            DVec3::new(2.0, 0.3, -0.1),
            DVec3::new(0.5, 1.5, 0.2),
            DVec3::new(-0.4, 0.1, 3.0),
        );
        let v = DVec3::new(1.0, -2.0, 0.5);
        let x = m.solve(m.determinant(), v);
        assert!((m.mul_vec(x) - v).length() < 1e-14);
    }

    #[test]
    fn quaternion_rotations_are_glams() {
        let q = DQuat::from_xyzw(0.3, -1.2, 0.5, 2.0);
        let want = DMat3::from_quat(q.normalize());
        for scale in [1e-3, 1.0, 7.0] {
            let s = q * scale;
            let got = Quat {
                v: DVec3::new(s.x, s.y, s.z),
                w: s.w,
            };
            let e = (got.rotation().value() - want)
                .abs()
                .to_cols_array()
                .iter()
                .fold(0.0f64, |m, x| m.max(*x));
            assert!(e < 1e-15, "{scale}: {e:e}");
        }
        let u = q.normalize();
        let unit = Quat {
            v: DVec3::new(u.x, u.y, u.z),
            w: u.w,
        };
        assert_eq!(unit.rotation_unit().value(), DMat3::from_quat(u));
        let p = DQuat::from_xyzw(-0.2, 0.4, 0.1, 0.9);
        let prod = unit.mul(&Quat {
            v: DVec3::new(p.x, p.y, p.z),
            w: p.w,
        });
        let want = u * p;
        let e = (DVec3::new(prod.v.x, prod.v.y, prod.v.z) - DVec3::new(want.x, want.y, want.z)).length();
        assert!(e < 1e-15 && (prod.w - want.w).abs() < 1e-15);
    }
}
