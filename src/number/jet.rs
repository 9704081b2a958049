//! Forward-mode derivatives: a dual number ("jet") carrying a value and its derivative
//! along `N` independent directions, and the 3-vector [`V3`] of them: the number of the
//! passes (`crate::passes`) that give the shape's sensitivities (`crate::uncertainty`),
//! the map and its exact derivative.
//!
//! The `N` derivative lanes are a structure of arrays (`[f64; N]` beside the value):
//! every operation is the same loop over the lanes, which the compiler turns into SIMD
//! (two f64 a register on SSE2, four on AVX2), so the directions are done together.

use std::ops::{Add, AddAssign, Mul, Neg, Sub, SubAssign};

use glam::DVec3;

use super::{Real, Vector};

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
    /// Never fused: the jets run in the portable build only.
    #[inline(always)]
    fn madd<const FMA: bool>(self, a: Self, b: Self) -> Self {
        self * a + b
    }
    #[inline(always)]
    fn scale(self, a: f64) -> Self {
        Jet::scale(self, a)
    }
    #[inline(always)]
    fn offset(self, a: f64) -> Self {
        self + a
    }
    /// A constant adds to the value only.
    #[inline(always)]
    fn madd_cst<const FMA: bool>(self, a: Self, c: f64) -> Self {
        self * a + c
    }
    /// A constant scales without its (zero) derivatives.
    #[inline(always)]
    fn madd_f<const FMA: bool>(self, a: f64, b: Self) -> Self {
        self.scale(a) + b
    }
}

/// A 3-vector of [`Real`]s (of jets: a vector and its derivatives).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct V3<T> {
    /// x.
    pub x: T,
    /// y.
    pub y: T,
    /// z.
    pub z: T,
}

impl<T: Real> Vector for V3<T> {
    type R = T;
    #[inline(always)]
    fn new(x: T, y: T, z: T) -> Self {
        Self { x, y, z }
    }
    #[inline(always)]
    fn xyz(self) -> (T, T, T) {
        (self.x, self.y, self.z)
    }
    #[inline(always)]
    fn cst(v: DVec3) -> Self {
        Self::new(T::cst(v.x), T::cst(v.y), T::cst(v.z))
    }
    #[inline(always)]
    fn value(self) -> DVec3 {
        DVec3::new(self.x.value(), self.y.value(), self.z.value())
    }
    #[inline(always)]
    fn dot(self, b: Self) -> T {
        self.x * b.x + self.y * b.y + self.z * b.z
    }
    #[inline(always)]
    fn cross(self, b: Self) -> Self {
        Self::new(
            self.y * b.z - b.y * self.z,
            self.z * b.x - b.z * self.x,
            self.x * b.y - b.x * self.y,
        )
    }
    #[inline(always)]
    fn mul_elem(self, b: Self) -> Self {
        Self::new(self.x * b.x, self.y * b.y, self.z * b.z)
    }
    #[inline(always)]
    fn madd<const FMA: bool>(self, a: Self, b: Self) -> Self {
        self.mul_elem(a) + b
    }
    #[inline(always)]
    fn scale(self, a: f64) -> Self {
        Self::new(self.x.scale(a), self.y.scale(a), self.z.scale(a))
    }
    #[inline(always)]
    fn madd_f<const FMA: bool>(self, a: f64, b: Self) -> Self {
        self.scale(a) + b
    }
    /// A constant's components multiply without its (zero) derivatives.
    #[inline(always)]
    fn madd_cst<const FMA: bool>(self, a: Self, c: DVec3) -> Self {
        self.mul_elem(a).add_cst(c)
    }
    /// A constant adds to the values only.
    #[inline(always)]
    fn add_cst(self, c: DVec3) -> Self {
        Self::new(self.x.offset(c.x), self.y.offset(c.y), self.z.offset(c.z))
    }
    /// Constants scale and add without their (zero) derivatives.
    #[inline(always)]
    fn mul_cst_add<const FMA: bool>(self, c: DVec3, d: DVec3) -> Self {
        Self::new(self.x.scale(c.x), self.y.scale(c.y), self.z.scale(c.z)).add_cst(d)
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
}
