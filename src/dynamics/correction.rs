//! The shape's change under an added distributed load, about the shape itself (the
//! moving estimate's correction, docs/MODEL.md "Moving rods").

use glam::{DMat3, DQuat, DVec3};

use crate::rod::Rod;
use crate::shape::RodShape;
use crate::wrench::BaseWrench;

/// What an added load per length along a rod, `dq(s)`, changes in its shape when the
/// base wrench stays the measured one, about the bent shape itself and to all orders in
/// `dq` (a frame turned by the deflection turns the change with it, the internal force's
/// lever arms move with the shape, and a large change shortens the rod as it bends it).
///
/// With the base wrench held the load changes the internal force to `n~ = n - int_0^s dq`.
/// The moved rod's frame `R~ = Q R` (`Q` the turn from the shape's frame `R`), its
/// position `p~` and internal moment `m~` follow from the rod's equations, written as
/// their difference from the shape's own and integrated from the clamp by Heun's rule
/// over the shape's points:
///
/// ```text
/// Q'  = [omega] Q,   omega = R~ C R~^T m~ - R~ C R^T m     (C: bending and twist compliance)
/// p~' = Q p' + R~ E (R~^T n~ - R^T n)                      (E: stretch and shear compliance)
/// m~' = n~ x p~'                                           (as m' = n x p')
/// ```
///
/// with `R`, `p`, `n`, `m` the shape's own frame, position, internal force and moment (the
/// moment by the trapezoidal rule from the base's, as `m~`). A step takes the shape's own
/// chord `p_(i+1) - p_i`, turned: what the quasi-static scheme resolved (its RK4 steps)
/// stays resolved, and Heun's error is that of the change alone. To first order in `dq`
/// it is the rod's equations linearised about the shape; about the straight rod, the
/// linear rod's static response to `dq`. The constitutive law is the rod's linear one: a
/// tendon's pull along its own tangent is held as it is (its change with the strain left
/// out). Allocation-free once built.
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
        let force = |i: usize| wrench.force - weight * (h * i as f64);
        let mut here = Moved {
            i: 0,
            turn: DMat3::IDENTITY,
            m: wrench.moment,
            moved_m: wrench.moment,
            moved_n: wrench.force,
        };
        // The shape's own position and frame of the point before (the moved ones are in
        // `shape`).
        let (mut before, mut frame) = (shape.positions[0], shape.rotations[0]);
        // The moved point's displacement from the shape's own, the load taken off so far.
        let (mut shift, mut removed, mut largest) = (DVec3::ZERO, DVec3::ZERO, 0.0f64);
        for i in 1..points {
            let chord = shape.positions[i] - before;
            before = shape.positions[i];
            removed += 0.5 * h * (loads[i - 1] + loads[i]);
            let (n0, n1) = (force(i - 1), force(i));
            let moved_n = n1 - removed;
            // The shape's own moment at the point (trapezoidal, as it is integrated below).
            let m = here.m + 0.5 * (n0 + n1).cross(chord);
            let (omega0, stretch0) = self.rate(&here, &frame, n0);
            frame = shape.rotations[i];
            // Heun's predictor, then the corrector.
            let turn = rotation(h * omega0) * here.turn;
            let step = chord + chord_change(&here.turn, &turn, chord) + h * stretch0;
            let predicted = Moved {
                i,
                turn,
                m,
                moved_m: here.moved_m + 0.5 * (here.moved_n + moved_n).cross(step),
                moved_n,
            };
            let (omega1, stretch1) = self.rate(&predicted, &frame, n1);
            let turn = rotation(0.5 * h * (omega0 + omega1)) * here.turn;
            let change = chord_change(&here.turn, &turn, chord) + 0.5 * h * (stretch0 + stretch1);
            shift += change;
            largest = largest.max(shift.length());
            shape.positions[i] += shift;
            shape.rotations[i] = turn * shape.rotations[i];
            here = Moved {
                turn,
                moved_m: here.moved_m + 0.5 * (here.moved_n + moved_n).cross(chord + change),
                ..predicted
            };
        }
        largest
    }

    /// At a moved point with the shape's frame `frame` and internal force `n` there: the
    /// moved frame's turn rate `omega` (base frame) and the change of its tangent's
    /// stretch and shear, `R~ E (R~^T n~ - R^T n)` (see [`LoadCorrection::apply`]).
    fn rate(&self, at: &Moved, frame: &DMat3, n: DVec3) -> (DVec3, DVec3) {
        let moved = at.turn * *frame;
        let (c, e) = (self.compliance[at.i], self.extension[at.i]);
        let (moved_t, t) = (moved.transpose(), frame.transpose());
        let omega = moved * (c * (moved_t * at.moved_m) - c * (t * at.m));
        let stretch = moved * (e * (moved_t * at.moved_n - t * n));
        (omega, stretch)
    }
}

/// What the turns `a` and `b` at a segment's ends change in its chord: the chord turned by
/// their mean, less the chord (zero, exactly, where neither turns).
fn chord_change(a: &DMat3, b: &DMat3, chord: DVec3) -> DVec3 {
    (0.5 * (*a + *b) - DMat3::IDENTITY) * chord
}

/// The rotation by the rotation vector `v` (base frame).
fn rotation(v: DVec3) -> DMat3 {
    if v == DVec3::ZERO {
        DMat3::IDENTITY
    } else {
        DMat3::from_quat(DQuat::from_scaled_axis(v))
    }
}

/// A point of the moved rod, as [`LoadCorrection::apply`] integrates it: its index, the
/// turn from the shape's frame, the shape's own internal moment, and the moved rod's
/// internal moment and force.
struct Moved {
    i: usize,
    turn: DMat3,
    m: DVec3,
    moved_m: DVec3,
    moved_n: DVec3,
}
