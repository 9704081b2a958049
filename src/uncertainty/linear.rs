//! The linearised covariance:
//! `Sigma_p = J_w Sigma_w J_w^T + J_k Sigma_k J_k^T + J_a Sigma_a J_a^T` per point from
//! the sensitivities of the scheme's own pass (the wrench, the stiffness and an actuated
//! rod's actuation values; docs/MODEL.md, "Uncertainty: linear").
//!
//! With `Sigma = S S^T` (the columns `s_i` of the square root of each source's
//! covariance, wrench and stiffness independent), `J Sigma J^T = sum_i (J s_i)(J s_i)^T`:
//! the sensitivity passes are seeded with the columns `s_i` themselves, so they give `J s_i`
//! directly and the covariance is a sum of outer products, with no Jacobian formed.

use glam::{DMat3, DVec3};

use super::sensitivity::{Direction, SensitivityEstimator, ShapeSensitivities};
use super::{Method, ShapeCovariance, Sources, UncertaintyError, matrix};
use crate::covariance::{check_covariance, to_matrix};
use crate::estimator::{EstimateError, Estimator};
use crate::rod::Rod;
use crate::scheme::Scheme;
use crate::shape::RodShape;
use crate::wrench::BaseWrench;

/// The linearised propagation of the wrench and stiffness covariance through the
/// scheme: an [`Estimator`] that also gives each point's position covariance and the
/// tip frame's rotation covariance, from one sensitivity pass per [`super::LANES`] noise
/// directions. Build once; [`LinearEstimator::estimate`] allocates nothing.
///
/// Exact for the discrete map to first order: where the shape is far from linear in
/// the noise (large deflection with wide noise, the tension case) the sigma-point
/// variant ([`super::SigmaPointEstimator`]) keeps the second-order part.
#[derive(Clone, Debug)]
pub struct LinearEstimator {
    sensitivities: SensitivityEstimator,
    buffer: ShapeSensitivities,
    sources: Vec<&'static str>,
}

impl LinearEstimator {
    /// Builds the estimator and its noise directions from `sources` (checked: square,
    /// symmetric, positive semi-definite, of the right size).
    pub fn new(rod: &Rod, scheme: Scheme, segments: usize, sources: &Sources) -> Result<Self, UncertaintyError> {
        let mut directions = Vec::new();
        if let Some(w) = &sources.wrench {
            let rows: Vec<Vec<f64>> = w.iter().map(|r| r.to_vec()).collect();
            let m = to_matrix(&rows).map_err(|problem| UncertaintyError::Covariance {
                what: "wrench covariance",
                problem,
            })?;
            for c in matrix::square_root_columns(&m) {
                directions.push(Direction::wrench(std::array::from_fn(|i| c[i])));
            }
        }
        if let Some(rows) = &sources.stiffness {
            let n = rod.stiffness_parameters().len();
            check_covariance(rows, n).map_err(|problem| UncertaintyError::Covariance {
                what: "stiffness covariance",
                problem,
            })?;
            for c in matrix::square_root_columns(&to_matrix(rows).expect("checked")) {
                directions.push(Direction {
                    stiffness: c,
                    ..Direction::wrench([0.0; 6])
                });
            }
        }
        // Independent values: the square root of their covariance is diagonal.
        for (i, sigma) in sources.actuation_steps(rod)? {
            let mut a = vec![0.0; rod.actuators.len()];
            a[i] = sigma;
            directions.push(Direction {
                actuation: a,
                ..Direction::wrench([0.0; 6])
            });
        }
        let sensitivities = SensitivityEstimator::with_directions(rod, scheme, segments, &directions)?;
        Ok(Self {
            buffer: sensitivities.new_sensitivities(),
            sensitivities,
            sources: sources.names(),
        })
    }

    /// The same estimator with the generic f64 jet pass for every scheme, `rk4` included
    /// (the reference its f32 lane pass is tested against).
    pub fn with_jets(mut self) -> Self {
        self.sensitivities = self.sensitivities.with_jets();
        self.buffer = self.sensitivities.new_sensitivities();
        self
    }

    /// The same estimator on the portable build (no fused multiply-add).
    pub fn portable(mut self) -> Self {
        self.sensitivities = self.sensitivities.portable();
        self
    }

    /// The plain estimator (scheme, segments, the last sample's diagnostics).
    pub fn estimator(&self) -> &Estimator {
        self.sensitivities.estimator()
    }

    /// The independent noise directions (the rank of the wrench covariance plus that of
    /// the stiffness covariance).
    pub fn directions(&self) -> usize {
        self.sensitivities.directions()
    }

    /// Passes per sample: the shape's and one sensitivity pass per [`super::LANES`] directions
    /// (`rk4`: one f32 lane pass per eight).
    pub fn passes(&self) -> usize {
        1 + self.sensitivities.covariance_passes()
    }

    /// The method, for the output.
    pub fn method(&self) -> Method {
        Method::Linear
    }

    /// The sources included (`"wrench"`, `"stiffness"`).
    pub fn sources(&self) -> &[&'static str] {
        &self.sources
    }

    /// A shape buffer sized for this estimator.
    pub fn new_shape(&self) -> RodShape {
        self.sensitivities.new_shape()
    }

    /// A covariance buffer sized for this estimator.
    pub fn new_covariance(&self) -> ShapeCovariance {
        ShapeCovariance::new(self.sensitivities.estimator().segments())
    }

    /// The shape at `wrench` into `shape` and its covariance into `cov`, under the rod
    /// file's gravity. Errors as [`Estimator::estimate`] (then neither buffer is
    /// touched). Sensitivities that overflow leave the shape valid and the covariance
    /// infinite ([`ShapeCovariance::is_finite`]).
    pub fn estimate(
        &mut self,
        wrench: &BaseWrench,
        shape: &mut RodShape,
        cov: &mut ShapeCovariance,
    ) -> Result<(), EstimateError> {
        self.estimate_under(wrench, None, None, shape, cov)
    }

    /// [`LinearEstimator::estimate`] with this sample's gravity vector (m/s², base
    /// frame), as [`Estimator::estimate_with_gravity`].
    pub fn estimate_with_gravity(
        &mut self,
        wrench: &BaseWrench,
        gravity: DVec3,
        shape: &mut RodShape,
        cov: &mut ShapeCovariance,
    ) -> Result<(), EstimateError> {
        self.estimate_under(wrench, Some(gravity), None, shape, cov)
    }

    /// [`LinearEstimator::estimate`] (`gravity` `None`) or
    /// [`LinearEstimator::estimate_with_gravity`] with this sample's actuation, as
    /// [`Estimator::estimate_actuated`]: the sensitivities of the actuated rod, with the
    /// actuators' standard deviations ([`Sources::actuation`]) among the directions.
    pub fn estimate_actuated(
        &mut self,
        wrench: &BaseWrench,
        gravity: Option<DVec3>,
        actuation: &[f64],
        shape: &mut RodShape,
        cov: &mut ShapeCovariance,
    ) -> Result<(), EstimateError> {
        self.estimate_under(wrench, gravity, Some(actuation), shape, cov)
    }

    fn estimate_under(
        &mut self,
        wrench: &BaseWrench,
        gravity: Option<DVec3>,
        actuation: Option<&[f64]>,
        shape: &mut RodShape,
        cov: &mut ShapeCovariance,
    ) -> Result<(), EstimateError> {
        let expected = self.sensitivities.estimator().segments() + 1;
        if cov.positions.len() != expected {
            return Err(EstimateError::ShapeSize {
                expected,
                got: cov.positions.len(),
            });
        }
        if self.sensitivities.has_lanes() && actuation.is_none() {
            // rk4: summed straight from the lanes, no sensitivity buffer.
            self.sensitivities
                .estimate_outer(wrench, gravity, shape, &mut cov.positions, &mut cov.tip_rotation)?;
        } else {
            match (gravity, actuation) {
                (_, Some(values)) => {
                    self.sensitivities
                        .estimate_actuated(wrench, gravity, values, shape, &mut self.buffer)?
                }
                (Some(g), None) => self
                    .sensitivities
                    .estimate_with_gravity(wrench, g, shape, &mut self.buffer)?,
                (None, None) => self.sensitivities.estimate(wrench, shape, &mut self.buffer)?,
            }
            let n = self.buffer.directions();
            for (i, out) in cov.positions.iter_mut().enumerate() {
                *out = outer_sum(&self.buffer.positions[i * n..(i + 1) * n]);
            }
            cov.tip_rotation = outer_sum(&self.buffer.rotations[(expected - 1) * n..expected * n]);
        }
        if !cov.is_finite() {
            cov.fill(f64::INFINITY);
        }
        Ok(())
    }
}

/// `sum_i t_i t_i^T`.
#[inline(always)]
fn outer_sum(t: &[DVec3]) -> DMat3 {
    let (mut xx, mut xy, mut xz, mut yy, mut yz, mut zz) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for v in t {
        xx += v.x * v.x;
        xy += v.x * v.y;
        xz += v.x * v.z;
        yy += v.y * v.y;
        yz += v.y * v.z;
        zz += v.z * v.z;
    }
    DMat3::from_cols(DVec3::new(xx, xy, xz), DVec3::new(xy, yy, yz), DVec3::new(xz, yz, zz))
}
