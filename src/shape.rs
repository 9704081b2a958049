//! The estimated shape of the rod: positions and frames at the segment ends.

use glam::{DMat3, DVec3};

/// A rod shape in the base frame: `segments + 1` points from the base
/// (`positions[0]` = p0 = origin, `rotations[0]` = identity) to the tip
/// (`positions[segments]`), with the frame `F_i` at each (columns are the local
/// x (tangent), y and z axes in base coordinates).
///
/// Allocate once with [`RodShape::new`] (or `Estimator::new_shape`) and reuse:
/// the estimator writes into it without allocating.
#[derive(Clone, Debug, PartialEq)]
pub struct RodShape {
    /// Positions p_0 ... p_n, m, base frame.
    pub positions: Vec<DVec3>,
    /// Frames F_0 ... F_n (rotation matrices), base frame.
    pub rotations: Vec<DMat3>,
}

impl RodShape {
    /// A straight shape of `segments` equal segments along the base x-axis,
    /// sized for an estimator with that many segments.
    pub fn new(segments: usize, length: f64) -> Self {
        let l = length / segments as f64;
        Self {
            positions: (0..=segments).map(|i| DVec3::X * (l * i as f64)).collect(),
            rotations: vec![DMat3::IDENTITY; segments + 1],
        }
    }

    /// Number of segments (points minus one).
    pub fn segments(&self) -> usize {
        self.positions.len().saturating_sub(1)
    }

    /// Tip position, m.
    pub fn tip(&self) -> DVec3 {
        *self.positions.last().expect("a shape has at least two points")
    }

    /// Tip frame.
    pub fn tip_rotation(&self) -> DMat3 {
        *self.rotations.last().expect("a shape has at least two points")
    }

    /// True when every position and frame entry is finite.
    pub fn is_finite(&self) -> bool {
        self.positions.iter().all(|p| p.is_finite()) && self.rotations.iter().all(|r| r.is_finite())
    }

    /// The largest deviation of a frame from orthonormality, max |F^T F - I| (entrywise;
    /// NaN when a frame has a NaN).
    pub fn max_orthonormality_error(&self) -> f64 {
        self.rotations
            .iter()
            .map(orthonormality_error)
            .fold(0.0, |a, e| if e.is_nan() || a.is_nan() { f64::NAN } else { a.max(e) })
    }
}

/// How far a matrix is from orthonormal: the largest entry of |RᵀR - I|; NaN when an
/// entry of `r` is NaN (so a check must test `err.is_nan() || err > tolerance`). The one
/// place the project measures it.
pub fn orthonormality_error(r: &DMat3) -> f64 {
    let e = r.transpose() * *r - DMat3::IDENTITY;
    e.to_cols_array().into_iter().fold(0.0, |a: f64, x| {
        if x.is_nan() || a.is_nan() {
            f64::NAN
        } else {
            a.max(x.abs())
        }
    })
}

/// The tolerance on [`orthonormality_error`] for a rotation a person types into a file
/// (a calibration's mounting): seven significant digits.
pub const TYPED_ROTATION_TOLERANCE: f64 = 1e-6;

/// The tolerance on [`orthonormality_error`] for a frame measured by an instrument (a
/// motion tracker's frames in a recording): orthonormal to about 0.1%.
pub const MEASURED_ROTATION_TOLERANCE: f64 = 1e-3;
