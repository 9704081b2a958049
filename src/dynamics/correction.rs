//! The shape's change under an added distributed load, linearised about the shape
//! itself (the moving estimate's correction, docs/MODEL.md "Moving rods").

use glam::{DMat3, DQuat, DVec3};

use crate::rod::Rod;
use crate::shape::RodShape;
use crate::wrench::BaseWrench;

/// What an added load per length along a rod, `dq(s)`, changes in its shape when the
/// base wrench stays the measured one, to first order in `dq` but about the bent shape
/// (not the straight rod: a frame turned by the deflection turns the change with it, and
/// the internal force's lever arms move with the shape).
///
/// With the base wrench held the load changes the internal force by `dn(s) = -int_0^s dq`;
/// the change of the frame (a small turn `dtheta`, base frame), of the position `dp` and
/// of the internal moment `dm` then follow from the rod's equations linearised about the
/// shape, integrated from the clamp by Heun's rule over the shape's points:
///
/// ```text
/// dtheta' = R C R^T (dm - dtheta x m)               (C: bending and twist compliance)
/// dp'     = dtheta x p' + R E R^T (dn - dtheta x n) (E: stretch and shear compliance)
/// dm'     = dn x p' + n x dp'                       (from m' = n x p')
/// ```
///
/// with `R`, `p'`, `n`, `m` the shape's own frame, tangent, internal force and moment
/// (the moment by the trapezoidal rule from the base's). The constitutive law is the
/// rod's linear one: a tendon's pull along its own tangent is held as it is (its change
/// with the strain left out). About the straight rod it is the linear rod's static
/// response to `dq`. Allocation-free once built.
#[derive(Clone, Debug)]
pub struct LoadCorrection {
    /// At each point: the bending and twist compliance `1 / [k_t, k_n, k_b]` and the
    /// stretch and shear compliance (zero for a strain the rod does not have).
    compliance: Vec<DVec3>,
    extension: Vec<DVec3>,
    length: f64,
}

impl LoadCorrection {
    /// For shapes of `segments` equal segments of `rod`.
    pub fn new(rod: &Rod, segments: usize) -> Self {
        let segments = segments.max(1);
        let at = |i: usize| rod.length * i as f64 / segments as f64;
        Self {
            compliance: (0..=segments).map(|i| rod.stiffness_at(at(i)).recip()).collect(),
            extension: (0..=segments).map(|i| rod.extension_compliance_at(at(i))).collect(),
            length: rod.length,
        }
    }

    /// Moves `shape`, the equilibrium under the base wrench `wrench` and the weight `weight`
    /// per length (base frame, zero without one), by what the added load `loads` per length
    /// at its points (base frame, N/m, as a weight: the internal force is `F - int q`)
    /// changes; returns the largest displacement of a point, m.
    pub fn apply(&self, wrench: &BaseWrench, weight: DVec3, loads: &[DVec3], shape: &mut RodShape) -> f64 {
        let points = self.compliance.len().min(shape.positions.len()).min(loads.len());
        if points < 2 {
            return 0.0;
        }
        let h = self.length / (self.compliance.len() - 1) as f64;
        // Point i of the shape as it came, its internal moment integrated from the base's
        // (m' = n x p' by the trapezoidal rule).
        let node = |i: usize, shape: &RodShape, before: Option<&Node>| {
            let (r, p) = (shape.rotations[i], shape.positions[i]);
            let n = wrench.force - weight * (h * i as f64);
            let tangent = r * (DVec3::X + self.extension[i] * (r.transpose() * n));
            let m = before.map_or(wrench.moment, |b| b.m + 0.5 * (b.n + n).cross(p - b.p));
            Node { r, p, tangent, n, m, i }
        };
        let mut here = node(0, shape, None);
        let (mut x, mut cumulative, mut largest) = (Tangent::default(), DVec3::ZERO, 0.0f64);
        for i in 1..points {
            let next = node(i, shape, Some(&here));
            let next_cumulative = cumulative + 0.5 * h * (loads[i - 1] + loads[i]);
            let k1 = self.rate(&here, &x, -cumulative);
            let k2 = self.rate(&next, &x.plus(h, &k1), -next_cumulative);
            x = x.plus(0.5 * h, &k1.plus(1.0, &k2));
            shape.positions[i] += x.p;
            if x.theta != DVec3::ZERO {
                shape.rotations[i] = DMat3::from_quat(DQuat::from_scaled_axis(x.theta)) * shape.rotations[i];
            }
            largest = largest.max(x.p.length());
            (here, cumulative) = (next, next_cumulative);
        }
        largest
    }

    /// The derivative of the correction `x` at a point of the shape, with the change
    /// `dn` of the internal force there (see [`LoadCorrection::apply`]).
    fn rate(&self, at: &Node, x: &Tangent, dn: DVec3) -> Tangent {
        let rt = at.r.transpose();
        let theta = at.r * (self.compliance[at.i] * (rt * (x.m - x.theta.cross(at.m))));
        let p = x.theta.cross(at.tangent) + at.r * (self.extension[at.i] * (rt * (dn - x.theta.cross(at.n))));
        Tangent {
            theta,
            p,
            m: dn.cross(at.tangent) + at.n.cross(p),
        }
    }
}

/// A point of the quasi-static shape, as [`LoadCorrection::apply`] linearises about it:
/// its frame, position, tangent `p'`, internal force and moment, and index.
struct Node {
    r: DMat3,
    p: DVec3,
    tangent: DVec3,
    n: DVec3,
    m: DVec3,
    i: usize,
}

/// The correction at a point: the frame's small turn (base frame), the position's
/// displacement and the internal moment's change.
#[derive(Clone, Copy, Debug, Default)]
struct Tangent {
    theta: DVec3,
    p: DVec3,
    m: DVec3,
}

impl Tangent {
    /// `self + scale * rate`.
    fn plus(&self, scale: f64, rate: &Tangent) -> Tangent {
        Tangent {
            theta: self.theta + scale * rate.theta,
            p: self.p + scale * rate.p,
            m: self.m + scale * rate.m,
        }
    }
}
