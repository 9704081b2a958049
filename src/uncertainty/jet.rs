//! Forward-mode derivatives: a dual number ("jet") carrying a value and its derivative
//! along `N` independent directions, and the small 3-vector, 3 x 3 matrix and quaternion
//! types the sensitivity passes ([`super::sensitivity`]) are written with, generic over the
//! scalar so that one pass serves `f64` (the plain map) and [`Jet`] (the map and its
//! derivative).
//!
//! The `N` derivative lanes are a structure of arrays (`[f64; N]` beside the value):
//! every operation is the same loop over the lanes, which the compiler turns into SIMD
//! (two f64 a register on SSE2, four on AVX2), so the directions are done together.

use std::ops::{Add, AddAssign, Mul, Neg, Sub, SubAssign};

/// A scalar the sensitivity passes compute with: `f64`, or a [`Jet`] (value and derivatives).
pub trait Real:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Neg<Output = Self>
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
    + AddAssign
    + SubAssign
{
    /// A constant (zero derivative).
    fn cst(v: f64) -> Self;
    /// The value part (what branches of the scheme decide on).
    fn value(self) -> f64;
    /// `sqrt`, with its derivative `1 / (2 sqrt x)`.
    fn sqrt(self) -> Self;
    /// `1 / x`, with its derivative `-1 / x²`.
    fn recip(self) -> Self;
    /// `(sin x, cos x)`, with derivatives `cos x`, `-sin x`.
    fn sin_cos(self) -> (Self, Self);
}

impl Real for f64 {
    #[inline(always)]
    fn cst(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn value(self) -> f64 {
        self
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn recip(self) -> Self {
        f64::recip(self)
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        f64::sin_cos(self)
    }
}

/// A value and its derivatives along `N` directions (forward-mode automatic
/// differentiation): `x + sum_i d_i eps_i` with `eps_i eps_j = 0`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Jet<const N: usize> {
    /// The value.
    pub v: f64,
    /// The derivative along each direction.
    pub d: [f64; N],
}

impl<const N: usize> Jet<N> {
    /// A value with the given derivatives.
    #[inline(always)]
    pub fn new(v: f64, d: [f64; N]) -> Self {
        Self { v, d }
    }

    /// `self * a` with `a` a plain number, derivatives scaled alike.
    #[inline(always)]
    fn scale(self, a: f64) -> Self {
        let mut d = self.d;
        for x in &mut d {
            *x *= a;
        }
        Self { v: self.v * a, d }
    }

    /// The value `v` with derivatives `self.d * a` (the chain rule of a function whose
    /// derivative at `self.v` is `a`).
    #[inline(always)]
    fn chain(self, v: f64, a: f64) -> Self {
        let mut d = self.d;
        for x in &mut d {
            *x *= a;
        }
        Self { v, d }
    }
}

impl<const N: usize> Add for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn add(self, b: Self) -> Self {
        let mut d = self.d;
        for (x, y) in d.iter_mut().zip(&b.d) {
            *x += *y;
        }
        Self { v: self.v + b.v, d }
    }
}

impl<const N: usize> Sub for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, b: Self) -> Self {
        let mut d = self.d;
        for (x, y) in d.iter_mut().zip(&b.d) {
            *x -= *y;
        }
        Self { v: self.v - b.v, d }
    }
}

impl<const N: usize> Mul for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, b: Self) -> Self {
        let mut d = [0.0; N];
        for ((x, p), q) in d.iter_mut().zip(&self.d).zip(&b.d) {
            *x = self.v * *q + b.v * *p;
        }
        Self { v: self.v * b.v, d }
    }
}

impl<const N: usize> Neg for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        self.scale(-1.0)
    }
}

impl<const N: usize> Add<f64> for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn add(self, b: f64) -> Self {
        Self {
            v: self.v + b,
            d: self.d,
        }
    }
}

impl<const N: usize> Sub<f64> for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, b: f64) -> Self {
        Self {
            v: self.v - b,
            d: self.d,
        }
    }
}

impl<const N: usize> Mul<f64> for Jet<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, b: f64) -> Self {
        self.scale(b)
    }
}

impl<const N: usize> AddAssign for Jet<N> {
    #[inline(always)]
    fn add_assign(&mut self, b: Self) {
        *self = *self + b;
    }
}

impl<const N: usize> SubAssign for Jet<N> {
    #[inline(always)]
    fn sub_assign(&mut self, b: Self) {
        *self = *self - b;
    }
}

impl<const N: usize> Real for Jet<N> {
    #[inline(always)]
    fn cst(v: f64) -> Self {
        Self { v, d: [0.0; N] }
    }
    #[inline(always)]
    fn value(self) -> f64 {
        self.v
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        let r = self.v.sqrt();
        self.chain(r, 0.5 / r)
    }
    #[inline(always)]
    fn recip(self) -> Self {
        let r = 1.0 / self.v;
        self.chain(r, -r * r)
    }
    #[inline(always)]
    fn sin_cos(self) -> (Self, Self) {
        let (s, c) = self.v.sin_cos();
        (self.chain(s, c), self.chain(c, -s))
    }
}

/// A 3-vector of [`Real`]s.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct V3<T> {
    /// x.
    pub x: T,
    /// y.
    pub y: T,
    /// z.
    pub z: T,
}

impl<T: Real> V3<T> {
    /// From components.
    #[inline(always)]
    pub fn new(x: T, y: T, z: T) -> Self {
        Self { x, y, z }
    }
    /// A constant vector.
    #[inline(always)]
    pub fn cst(v: glam::DVec3) -> Self {
        Self::new(T::cst(v.x), T::cst(v.y), T::cst(v.z))
    }
    /// Zero.
    #[inline(always)]
    pub fn zero() -> Self {
        Self::cst(glam::DVec3::ZERO)
    }
    /// The value parts.
    #[inline(always)]
    pub fn value(&self) -> glam::DVec3 {
        glam::DVec3::new(self.x.value(), self.y.value(), self.z.value())
    }
    /// The dot product.
    #[inline(always)]
    pub fn dot(self, b: Self) -> T {
        self.x * b.x + self.y * b.y + self.z * b.z
    }
    /// The cross product.
    #[inline(always)]
    pub fn cross(self, b: Self) -> Self {
        Self::new(
            self.y * b.z - b.y * self.z,
            self.z * b.x - b.z * self.x,
            self.x * b.y - b.x * self.y,
        )
    }
    /// `|v|²`.
    #[inline(always)]
    pub fn length_squared(self) -> T {
        self.dot(self)
    }
    /// `v / |v|`.
    #[inline(always)]
    pub fn normalize(self) -> Self {
        self * self.length_squared().sqrt().recip()
    }
    /// Component by component.
    #[inline(always)]
    pub fn mul_elem(self, b: Self) -> Self {
        Self::new(self.x * b.x, self.y * b.y, self.z * b.z)
    }
    /// Every component times `a`.
    #[inline(always)]
    pub fn scale(self, a: f64) -> Self {
        Self::new(self.x * a, self.y * a, self.z * a)
    }
    /// Component by component with a plain vector.
    #[inline(always)]
    pub fn mul_cst(self, b: glam::DVec3) -> Self {
        Self::new(self.x * b.x, self.y * b.y, self.z * b.z)
    }
    /// Plus a plain vector.
    #[inline(always)]
    pub fn add_cst(self, b: glam::DVec3) -> Self {
        Self::new(self.x + b.x, self.y + b.y, self.z + b.z)
    }
}

impl<T: Real> Add for V3<T> {
    type Output = Self;
    #[inline(always)]
    fn add(self, b: Self) -> Self {
        Self::new(self.x + b.x, self.y + b.y, self.z + b.z)
    }
}

impl<T: Real> Sub for V3<T> {
    type Output = Self;
    #[inline(always)]
    fn sub(self, b: Self) -> Self {
        Self::new(self.x - b.x, self.y - b.y, self.z - b.z)
    }
}

impl<T: Real> Neg for V3<T> {
    type Output = Self;
    #[inline(always)]
    fn neg(self) -> Self {
        Self::new(-self.x, -self.y, -self.z)
    }
}

impl<T: Real> Mul<T> for V3<T> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, a: T) -> Self {
        Self::new(self.x * a, self.y * a, self.z * a)
    }
}

impl<T: Real> AddAssign for V3<T> {
    #[inline(always)]
    fn add_assign(&mut self, b: Self) {
        *self = *self + b;
    }
}

impl<T: Real> SubAssign for V3<T> {
    #[inline(always)]
    fn sub_assign(&mut self, b: Self) {
        *self = *self - b;
    }
}

/// A 3 x 3 matrix of [`Real`]s by columns (a frame: columns the body axes in the base frame).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct M3<T> {
    /// First column.
    pub x: V3<T>,
    /// Second column.
    pub y: V3<T>,
    /// Third column.
    pub z: V3<T>,
}

impl<T: Real> M3<T> {
    /// From columns.
    #[inline(always)]
    pub fn from_cols(x: V3<T>, y: V3<T>, z: V3<T>) -> Self {
        Self { x, y, z }
    }
    /// The identity.
    #[inline(always)]
    pub fn identity() -> Self {
        Self::from_cols(
            V3::cst(glam::DVec3::X),
            V3::cst(glam::DVec3::Y),
            V3::cst(glam::DVec3::Z),
        )
    }
    /// The value parts.
    #[inline(always)]
    pub fn value(&self) -> glam::DMat3 {
        glam::DMat3::from_cols(self.x.value(), self.y.value(), self.z.value())
    }
    /// `M v`.
    #[inline(always)]
    pub fn mul_vec(&self, v: V3<T>) -> V3<T> {
        self.x * v.x + self.y * v.y + self.z * v.z
    }
    /// `M N`.
    #[inline(always)]
    pub fn mul_mat(&self, b: &Self) -> Self {
        Self::from_cols(self.mul_vec(b.x), self.mul_vec(b.y), self.mul_vec(b.z))
    }
    /// `M^T v`, as three dot products.
    #[inline(always)]
    pub fn local(&self, v: V3<T>) -> V3<T> {
        V3::new(self.x.dot(v), self.y.dot(v), self.z.dot(v))
    }
    /// `a M + B`, column by column (a Runge-Kutta stage).
    #[inline(always)]
    pub fn madd(&self, a: f64, b: &Self) -> Self {
        Self::from_cols(self.x.scale(a) + b.x, self.y.scale(a) + b.y, self.z.scale(a) + b.z)
    }
    /// `M + N`.
    #[inline(always)]
    pub fn add(&self, b: &Self) -> Self {
        Self::from_cols(self.x + b.x, self.y + b.y, self.z + b.z)
    }
    /// The determinant.
    #[inline(always)]
    pub fn determinant(&self) -> T {
        self.z.dot(self.x.cross(self.y))
    }
    /// The inverse times `v`, by Cramer's rule with the given determinant.
    #[inline(always)]
    pub fn solve(&self, det: T, v: V3<T>) -> V3<T> {
        // Rows of the inverse: the cross products of the columns over the determinant.
        let inv = det.recip();
        V3::new(
            self.y.cross(self.z).dot(v) * inv,
            self.z.cross(self.x).dot(v) * inv,
            self.x.cross(self.y).dot(v) * inv,
        )
    }
}

/// A quaternion `(x, y, z, w)` of [`Real`]s (a frame: `F = R(q / |q|)`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Q4<T> {
    /// The vector part.
    pub v: V3<T>,
    /// The scalar part.
    pub w: T,
}

impl<T: Real> Q4<T> {
    /// The identity rotation.
    #[inline(always)]
    pub fn identity() -> Self {
        Self {
            v: V3::zero(),
            w: T::cst(1.0),
        }
    }
    /// `|q|²`.
    #[inline(always)]
    pub fn length_squared(&self) -> T {
        self.v.length_squared() + self.w * self.w
    }
    /// `a q + b`.
    #[inline(always)]
    pub fn madd(&self, a: f64, b: &Self) -> Self {
        Self {
            v: self.v.scale(a) + b.v,
            w: self.w * a + b.w,
        }
    }
    /// `q s`.
    #[inline(always)]
    pub fn times(&self, s: T) -> Self {
        Self {
            v: self.v * s,
            w: self.w * s,
        }
    }
    /// `q + p`.
    #[inline(always)]
    pub fn add(&self, b: &Self) -> Self {
        Self {
            v: self.v + b.v,
            w: self.w + b.w,
        }
    }
    /// `q (0, theta) / 2`: the rate of a frame turning at `theta` in its own axes.
    #[inline(always)]
    pub fn rate(&self, theta: V3<T>) -> Self {
        Self {
            v: (theta * self.w + self.v.cross(theta)).scale(0.5),
            w: -self.v.dot(theta) * 0.5,
        }
    }
    /// The Hamilton product `q p`.
    #[inline(always)]
    pub fn mul(&self, b: &Self) -> Self {
        Self {
            v: b.v * self.w + self.v * b.w + self.v.cross(b.v),
            w: self.w * b.w - self.v.dot(b.v),
        }
    }
    /// `q / |q|`.
    #[inline(always)]
    pub fn normalize(&self) -> Self {
        self.times(self.length_squared().sqrt().recip())
    }
    /// The rotation `R(q / |q|)` of a non-zero quaternion of any norm.
    #[inline(always)]
    pub fn rotation(&self) -> M3<T> {
        let s = self.length_squared().recip() * 2.0;
        let (x, y, z, w) = (self.v.x, self.v.y, self.v.z, self.w);
        let (xx, yy, zz) = (s * x * x, s * y * y, s * z * z);
        let (xy, xz, yz) = (s * x * y, s * x * z, s * y * z);
        let (wx, wy, wz) = (s * w * x, s * w * y, s * w * z);
        let one = T::cst(1.0);
        M3::from_cols(
            V3::new(one - yy - zz, xy + wz, xz - wy),
            V3::new(xy - wz, one - xx - zz, yz + wx),
            V3::new(xz + wy, yz - wx, one - xx - yy),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jet_rules_match_calculus() {
        // f(x, y) = sin(x) sqrt(y) / (x y) at (0.7, 2.3), derivatives in both directions.
        let (x0, y0) = (0.7, 2.3);
        let x = Jet::<2>::new(x0, [1.0, 0.0]);
        let y = Jet::<2>::new(y0, [0.0, 1.0]);
        let f = x.sin_cos().0 * y.sqrt() * (x * y).recip();
        let g = |x: f64, y: f64| x.sin() * y.sqrt() / (x * y);
        assert!((f.v - g(x0, y0)).abs() < 1e-15);
        let dx = (x0.cos() * x0 - x0.sin()) / (x0 * x0) * y0.sqrt() / y0;
        let dy = x0.sin() / x0 * (-0.5) * y0.powf(-1.5);
        assert!((f.d[0] - dx).abs() < 1e-14, "{} vs {dx}", f.d[0]);
        assert!((f.d[1] - dy).abs() < 1e-14, "{} vs {dy}", f.d[1]);
    }

    #[test]
    fn solve_inverts() {
        let m = M3::<f64>::from_cols(V3::new(2.0, 0.3, -0.1), V3::new(0.5, 1.5, 0.2), V3::new(-0.4, 0.1, 3.0));
        let v = V3::new(1.0, -2.0, 0.5);
        let x = m.solve(m.determinant(), v);
        let back = m.mul_vec(x);
        assert!((back.value() - v.value()).length() < 1e-14);
    }
}
