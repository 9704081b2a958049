//! An estimate's own discretisation error, a posteriori: the same scheme on a second grid,
//! and Richardson's extrapolation of the two tips' difference by the scheme's order.
//!
//! With `n` segments a scheme of order `p` puts the tip `e_n ≈ C n^-p` from the continuous
//! rod's. The same pass on `m` segments (`m = n / 2`, or `2 n` where half would be too
//! coarse to follow the order) gives `tip_n - tip_m = e_n (1 - (n/m)^p)`, so
//! `|e_n| ≈ |tip_n - tip_m| / |(n/m)^p - 1|`: an estimate of the error of *this* sample's
//! shape, whatever its load, at the cost of a second pass of half the segments (about half
//! the estimate again; `rodshape sweep --error-estimate` measures it). The scheme's round-off floor (`round_off · n · L`) is added, so that
//! `magnus4-f32`'s floor is not reported as zero.
//!
//! ```
//! use rodshape::estimator::ErrorEstimator;
//! use rodshape::{BaseWrench, Estimator, Rod, Scheme};
//! let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0])?;
//! let wrench = BaseWrench::from_array([0.0, 2.0, 0.5, 0.1, 0.3, 0.0]);
//! let (mut est, mut fine) = (Estimator::new(&rod, Scheme::Rk4, 16)?, Estimator::new(&rod, Scheme::Rk6, 256)?);
//! let (mut shape, mut exact) = (est.new_shape(), fine.new_shape());
//! est.estimate(&wrench, &mut shape)?;
//! fine.estimate(&wrench, &mut exact)?;
//! let mut errors = ErrorEstimator::new(&rod, Scheme::Rk4, 16)?;
//! let estimated = errors.tip_error(&wrench, None, &[], &shape)?;
//! let true_error = (shape.tip() - exact.tip()).length();
//! assert!(estimated > true_error / 3.0 && estimated < true_error * 3.0);
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

use glam::DVec3;

use super::{EstimateError, Estimator};
use crate::rod::Rod;
use crate::scheme::Scheme;
use crate::shape::RodShape;
use crate::wrench::BaseWrench;

/// The tip error of an estimator's shapes, estimated per sample (see the module's text).
/// Allocates nothing per sample.
pub struct ErrorEstimator {
    other: Estimator,
    shape: RodShape,
    segments: usize,
    /// `1 / |(n/m)^p - 1|`.
    factor: f64,
    /// The round-off floor, m.
    floor: f64,
}

impl ErrorEstimator {
    /// For the shapes of `Estimator::new(rod, scheme, segments)`.
    pub fn new(rod: &Rod, scheme: Scheme, segments: usize) -> Result<Self, EstimateError> {
        if segments == 0 {
            return Err(EstimateError::ZeroSegments);
        }
        let other_segments = Self::other_segments(scheme, segments);
        let other = Estimator::new(rod, scheme, other_segments)?;
        let ratio = segments as f64 / other_segments as f64;
        let factor = 1.0 / (ratio.powi(scheme.order() as i32) - 1.0).abs();
        let floor = scheme.round_off() * segments as f64 * rod.length;
        Ok(Self {
            shape: other.new_shape(),
            other,
            segments,
            factor,
            floor,
        })
    }

    /// The second grid's segments for `segments` of `scheme`: half of them (rounded down)
    /// while that many are still in the scheme's asymptotic range (at least 4 steps of a
    /// fourth- or sixth-order scheme, 8 links of a chain), else twice as many (a coarse
    /// grid's own error would not follow `C n^-p`, and a few segments more cost little).
    pub fn other_segments(scheme: Scheme, segments: usize) -> usize {
        let fewest = if scheme.order() >= 4 { 4 } else { 8 };
        if segments / 2 >= fewest {
            segments / 2
        } else {
            2 * segments
        }
    }

    /// The estimated distance of `shape`'s tip from the continuous rod's (m), for the sample
    /// `shape` was estimated from: its wrench, its gravity (`None`: the rod file's) and its
    /// actuation values (empty: none), as given to the estimator. Errors as the estimator's
    /// for the same sample; a `shape` of another size is [`EstimateError::ShapeSize`].
    /// Infinite when the second grid's pass overflows (a load far beyond what the
    /// discretisation resolves: nothing bounds this shape's error).
    pub fn tip_error(
        &mut self,
        wrench: &BaseWrench,
        gravity: Option<DVec3>,
        actuation: &[f64],
        shape: &RodShape,
    ) -> Result<f64, EstimateError> {
        if shape.positions.len() != self.segments + 1 {
            return Err(EstimateError::ShapeSize {
                expected: self.segments + 1,
                got: shape.positions.len(),
            });
        }
        let other = &mut self.shape;
        let done = match (gravity, actuation.is_empty()) {
            (_, false) => self.other.estimate_actuated(wrench, gravity, actuation, other),
            (Some(g), true) => self.other.estimate_with_gravity(wrench, g, other),
            (None, true) => self.other.estimate(wrench, other),
        };
        match done {
            Ok(()) => Ok((shape.tip() - other.tip()).length() * self.factor + self.floor),
            // A load far beyond what the grids resolve: no bound on this shape's error.
            Err(EstimateError::NonFiniteShape { .. }) => Ok(f64::INFINITY),
            Err(e) => Err(e),
        }
    }

    /// The second grid's estimator (its scheme and segments).
    pub fn other(&self) -> &Estimator {
        &self.other
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_second_grid_is_half_or_twice() {
        assert_eq!(ErrorEstimator::other_segments(Scheme::Rk4, 1), 2);
        assert_eq!(ErrorEstimator::other_segments(Scheme::Rk4, 7), 14);
        assert_eq!(ErrorEstimator::other_segments(Scheme::Rk4, 8), 4);
        assert_eq!(ErrorEstimator::other_segments(Scheme::Chain, 8), 16);
        assert_eq!(ErrorEstimator::other_segments(Scheme::Chain, 33), 16);
    }

    #[test]
    fn a_shape_of_another_size_is_refused() {
        let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap();
        let mut e = ErrorEstimator::new(&rod, Scheme::Rk4, 8).unwrap();
        let shape = RodShape::new(4, 1.0);
        let w = BaseWrench::from_array([0.0; 6]);
        assert!(matches!(
            e.tip_error(&w, None, &[], &shape),
            Err(EstimateError::ShapeSize { expected: 9, got: 5 })
        ));
    }
}
