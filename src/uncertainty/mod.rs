//! How sure the shape is: the covariance of every estimated point (and of the tip
//! frame) from the sensor's noise and the stiffness's uncertainty, per sample, with no
//! allocation (docs/MODEL.md, "Uncertainty").
//!
//! The map from the base wrench w and the stiffness parameters k to the shape is one
//! explicit pass of the scheme. [`SigmaPointEstimator`] propagates their covariance
//! through it by the unscented (sigma-point) transform: `2 n + 1` passes of the same
//! scheme, `n` the number of independent noise directions (at most 6 for the wrench plus
//! one per stiffness parameter), no derivative needed. The wrench directions reuse the
//! estimator; the stiffness directions do not depend on the sample, so their `2 n_k`
//! perturbed estimators are built once.
//!
//! ```
//! use rodshape::uncertainty::{SigmaPointEstimator, Sources};
//! use rodshape::{BaseWrench, Rod, Scheme};
//! let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap();
//! // 1 mN and 0.1 mN·m of sensor noise on every axis, base frame.
//! let sources = Sources::wrench_sigma([1e-3, 1e-3, 1e-3, 1e-4, 1e-4, 1e-4]);
//! let mut est = SigmaPointEstimator::new(&rod, Scheme::Rk4, 16, &sources, Default::default()).unwrap();
//! let (mut shape, mut cov) = (est.new_shape(), est.new_covariance());
//! est.estimate(&BaseWrench::from_array([0.0, 2.0, 0.5, 0.1, 0.3, 0.0]), &mut shape, &mut cov).unwrap();
//! assert!(cov.tip_sigma() > 0.0 && cov.tip_sigma() < 1e-3); // m
//! ```

mod lanes;
mod linear;
mod matrix;
pub mod noise;
pub mod sensitivity;

use glam::{DMat3, DQuat, DVec3};
use thiserror::Error;

pub use linear::LinearEstimator;
pub use matrix::largest_eigenvalue;
pub use sensitivity::{Direction, LANES, SensitivityEstimator, ShapeSensitivities};

use crate::covariance::{CovarianceProblem, Matrix6, check_covariance, diagonal, to_matrix};
use crate::estimator::{EstimateError, Estimator};
use crate::rod::{Rod, RodError};
use crate::scheme::Scheme;
use crate::shape::RodShape;
use crate::wrench::{BaseWrench, COMPONENT_NAMES};

/// What the covariance includes.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Sources {
    /// The base wrench's covariance (base frame, moment about p0): N², N²·m, N²·m²;
    /// `None`: the wrench is taken as exact.
    pub wrench: Option<Matrix6>,
    /// The covariance of the rod's stiffness parameters ([`Rod::stiffness_parameters`]),
    /// (N·m²)²; `None`: the stiffness is taken as exact.
    pub stiffness: Option<Vec<Vec<f64>>>,
    /// The actuators' values' standard deviations, one per `[[actuator]]` in file order
    /// (N for a tendon, a chamber's unit), independent; `None`: the values are exact.
    /// Only on an actuated rod, with [`CovarianceEstimator::estimate_actuated`].
    pub actuation: Option<Vec<f64>>,
}

impl Sources {
    /// Independent wrench noise with these standard deviations (N, N·m, base frame).
    pub fn wrench_sigma(sigma: [f64; 6]) -> Self {
        Self {
            wrench: Some(diagonal(sigma)),
            ..Self::default()
        }
    }

    /// What the command line and the files give: `wrench_sigma` (standard deviations,
    /// base frame) if given, else `calibration_noise` (a calibration's `[noise]` already
    /// mapped to the base frame, [`crate::sensor::Mounting::base_covariance`]); and the
    /// rod file's `stiffness.covariance` when it has one.
    pub fn gather(wrench_sigma: Option<[f64; 6]>, calibration_noise: Option<Matrix6>, rod: &Rod) -> Self {
        Self {
            wrench: wrench_sigma.map(diagonal).or(calibration_noise),
            stiffness: rod.stiffness.covariance.clone(),
            actuation: None,
        }
    }

    /// The same sources with the actuators' standard deviations (`--actuation-sigma`).
    pub fn with_actuation_sigma(mut self, sigma: Option<Vec<f64>>) -> Self {
        self.actuation = sigma;
        self
    }

    /// The actuation's standard deviations checked against `rod` (one per actuator, each
    /// finite and not negative, on a rod with actuators): the actuators with a non-zero
    /// one and it (none without [`Sources::actuation`]).
    pub fn actuation_steps(&self, rod: &Rod) -> Result<Vec<(usize, f64)>, UncertaintyError> {
        let Some(sigma) = &self.actuation else {
            return Ok(Vec::new());
        };
        let bad = |problem: String| Err(UncertaintyError::ActuationSigma { problem });
        if rod.actuators.is_empty() {
            return bad("the rod has no [[actuator]] tables".into());
        }
        if sigma.len() != rod.actuators.len() {
            return bad(format!(
                "{} values for {} actuators (one per [[actuator]], in file order, or one for all)",
                sigma.len(),
                rod.actuators.len()
            ));
        }
        for (i, v) in sigma.iter().enumerate() {
            if !(v.is_finite() && *v >= 0.0) {
                return bad(format!(
                    "{}: {v} is not a standard deviation (finite, 0 or more)",
                    rod.actuator_name(i)
                ));
            }
        }
        Ok(sigma.iter().copied().enumerate().filter(|(_, v)| *v > 0.0).collect())
    }

    /// True when nothing is uncertain (no source given).
    pub fn is_empty(&self) -> bool {
        self.wrench.is_none() && self.stiffness.is_none() && self.actuation.is_none()
    }

    /// The names of the sources included (`"wrench"`, `"stiffness"`, `"actuation"`), for
    /// the output.
    pub fn names(&self) -> Vec<&'static str> {
        let mut v = Vec::new();
        if self.wrench.is_some() {
            v.push("wrench");
        }
        if self.stiffness.is_some() {
            v.push("stiffness");
        }
        if self.actuation.is_some() {
            v.push("actuation");
        }
        v
    }
}

/// The spread and weights of the scaled unscented transform (Julier and Uhlmann;
/// Wan and van der Merwe's `alpha, beta, kappa`). Sigma points sit at
/// `x ± sqrt(n + lambda) s_i`, `lambda = alpha² (n + kappa) - n`; the mean weight of the
/// centre is `lambda / (n + lambda)`, its covariance weight that plus `1 - alpha² + beta`,
/// every other point `1 / (2 (n + lambda))`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SigmaPointSettings {
    /// Spread, > 0. Default 1 (the points at `sqrt(n)` standard deviations).
    pub alpha: f64,
    /// Prior knowledge of the distribution, >= 0. Default 2 (optimal for a Gaussian).
    pub beta: f64,
    /// Secondary spread, with `n + kappa > 0`. Default 0 (every weight positive, so the
    /// covariance is positive semi-definite).
    pub kappa: f64,
}

impl Default for SigmaPointSettings {
    fn default() -> Self {
        Self {
            alpha: 1.0,
            beta: 2.0,
            kappa: 0.0,
        }
    }
}

/// How a covariance is computed, named in the output.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Method {
    /// Linearised: `J Sigma J^T` with the Jacobian of the scheme's own pass by forward
    /// mode ([`LinearEstimator`]); the default (one sensitivity pass for up to
    /// [`LANES`] noise directions).
    #[default]
    Linear,
    /// The unscented transform through `2 n + 1` passes of the scheme ([`SigmaPointEstimator`]).
    SigmaPoint,
}

impl Method {
    /// Every method, in the order of the command line's help.
    pub const ALL: [Method; 2] = [Method::Linear, Method::SigmaPoint];

    /// The name in JSON and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Method::Linear => "linear",
            Method::SigmaPoint => "sigma-point",
        }
    }
}

/// A method name that is not one of [`Method::ALL`].
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("unknown uncertainty method {given:?}; expected one of: linear, sigma-point")]
pub struct UnknownMethod {
    /// The name given.
    pub given: String,
}

impl std::str::FromStr for Method {
    type Err = UnknownMethod;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Method::ALL
            .into_iter()
            .find(|m| m.name() == s)
            .ok_or_else(|| UnknownMethod { given: s.to_owned() })
    }
}

/// Either propagation behind one surface, chosen by [`Method`] when built (for the
/// command line and the daemon).
#[derive(Clone, Debug)]
#[allow(clippy::large_enum_variant, reason = "built once and kept; never moved per sample")]
pub enum CovarianceEstimator {
    /// [`LinearEstimator`].
    Linear(LinearEstimator),
    /// [`SigmaPointEstimator`].
    SigmaPoint(SigmaPointEstimator),
}

impl CovarianceEstimator {
    /// Builds the estimator of `method` (sigma-point with the default settings).
    pub fn new(
        rod: &Rod,
        scheme: Scheme,
        segments: usize,
        sources: &Sources,
        method: Method,
    ) -> Result<Self, UncertaintyError> {
        Ok(match method {
            Method::Linear => Self::Linear(LinearEstimator::new(rod, scheme, segments, sources)?),
            Method::SigmaPoint => Self::SigmaPoint(SigmaPointEstimator::new(
                rod,
                scheme,
                segments,
                sources,
                SigmaPointSettings::default(),
            )?),
        })
    }

    /// The nominal estimator (scheme, segments, the last sample's diagnostics).
    pub fn estimator(&self) -> &Estimator {
        match self {
            Self::Linear(e) => e.estimator(),
            Self::SigmaPoint(e) => e.estimator(),
        }
    }

    /// Passes of the scheme per sample (sensitivity passes count as one each; a sensitivity
    /// pass costs several plain ones: docs/uncertainty.md).
    pub fn passes(&self) -> usize {
        match self {
            Self::Linear(e) => e.passes(),
            Self::SigmaPoint(e) => e.passes(),
        }
    }

    /// The independent noise directions.
    pub fn directions(&self) -> usize {
        match self {
            Self::Linear(e) => e.directions(),
            Self::SigmaPoint(e) => e.directions(),
        }
    }

    /// The method, for the output.
    pub fn method(&self) -> Method {
        match self {
            Self::Linear(e) => e.method(),
            Self::SigmaPoint(e) => e.method(),
        }
    }

    /// The sources included (`"wrench"`, `"stiffness"`).
    pub fn sources(&self) -> &[&'static str] {
        match self {
            Self::Linear(e) => e.sources(),
            Self::SigmaPoint(e) => e.sources(),
        }
    }

    /// A shape buffer sized for this estimator.
    pub fn new_shape(&self) -> RodShape {
        self.estimator().new_shape()
    }

    /// A covariance buffer sized for this estimator.
    pub fn new_covariance(&self) -> ShapeCovariance {
        ShapeCovariance::new(self.estimator().segments())
    }

    /// The shape and its covariance, as [`SigmaPointEstimator::estimate`].
    pub fn estimate(
        &mut self,
        wrench: &BaseWrench,
        shape: &mut RodShape,
        cov: &mut ShapeCovariance,
    ) -> Result<(), EstimateError> {
        match self {
            Self::Linear(e) => e.estimate(wrench, shape, cov),
            Self::SigmaPoint(e) => e.estimate(wrench, shape, cov),
        }
    }

    /// The shape and its covariance with this sample's actuation (and gravity when
    /// given), as [`LinearEstimator::estimate_actuated`].
    pub fn estimate_actuated(
        &mut self,
        wrench: &BaseWrench,
        gravity: Option<DVec3>,
        actuation: &[f64],
        shape: &mut RodShape,
        cov: &mut ShapeCovariance,
    ) -> Result<(), EstimateError> {
        match self {
            Self::Linear(e) => e.estimate_actuated(wrench, gravity, actuation, shape, cov),
            Self::SigmaPoint(e) => e.estimate_actuated(wrench, gravity, actuation, shape, cov),
        }
    }

    /// The shape and its covariance under this sample's gravity, as
    /// [`SigmaPointEstimator::estimate_with_gravity`].
    pub fn estimate_with_gravity(
        &mut self,
        wrench: &BaseWrench,
        gravity: DVec3,
        shape: &mut RodShape,
        cov: &mut ShapeCovariance,
    ) -> Result<(), EstimateError> {
        match self {
            Self::Linear(e) => e.estimate_with_gravity(wrench, gravity, shape, cov),
            Self::SigmaPoint(e) => e.estimate_with_gravity(wrench, gravity, shape, cov),
        }
    }
}

/// Why an uncertainty propagation could not be built or run.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum UncertaintyError {
    /// A covariance that no distribution has (or of the wrong size).
    #[error("{what}: {problem}")]
    Covariance {
        /// Which covariance (`wrench covariance`, `stiffness covariance`).
        what: &'static str,
        /// What is wrong with it.
        problem: CovarianceProblem,
    },
    /// A stiffness sigma point is not a valid rod (a stiffness at or below zero): the
    /// stiffness covariance is too wide for this spread.
    #[error(
        "the stiffness covariance is too wide for the sigma points: parameter {parameter} = {value} ± {spread:.3e} \
         (sqrt(n + lambda) standard deviations) reaches zero or below ({reason})"
    )]
    StiffnessSpread {
        /// The parameter's name (`bend_y`, `twist[2]`).
        parameter: String,
        /// Its nominal value, N·m².
        value: f64,
        /// How far the sigma point moves it, N·m².
        spread: f64,
        /// What the rod check said.
        reason: String,
    },
    /// The actuators' standard deviations do not fit the rod (`--actuation-sigma`).
    #[error("actuation sigma: {problem}")]
    ActuationSigma {
        /// What is wrong with them.
        problem: String,
    },
    /// Settings outside their range.
    #[error(
        "sigma-point settings alpha = {alpha}, beta = {beta}, kappa = {kappa}: need alpha > 0, beta >= 0, n + kappa > 0 (n = {n})"
    )]
    Settings {
        /// alpha.
        alpha: f64,
        /// beta.
        beta: f64,
        /// kappa.
        kappa: f64,
        /// The number of directions.
        n: usize,
    },
    /// The estimator could not be built, or the sample could not be estimated.
    #[error(transparent)]
    Estimate(#[from] EstimateError),
}

/// The covariance of an estimated shape, preallocated ([`SigmaPointEstimator::new_covariance`]).
#[derive(Clone, Debug, PartialEq)]
pub struct ShapeCovariance {
    /// Per point p_0..p_n, the 3 x 3 covariance of its position, m², base frame
    /// (zero at the clamped base).
    pub positions: Vec<DMat3>,
    /// The 3 x 3 covariance of the tip frame's rotation, rad²: of the rotation vector
    /// `delta` with `R = R_tip exp([delta x])`, in the tip frame's own axes (x the tangent).
    pub tip_rotation: DMat3,
}

impl ShapeCovariance {
    /// Zero covariances for `segments + 1` points.
    pub fn new(segments: usize) -> Self {
        Self {
            positions: vec![DMat3::ZERO; segments + 1],
            tip_rotation: DMat3::ZERO,
        }
    }

    /// The tip's position covariance, m².
    pub fn tip_position(&self) -> DMat3 {
        *self.positions.last().expect("a shape has at least two points")
    }

    /// The square root of the largest eigenvalue of the tip's position covariance, m:
    /// the standard deviation of the tip along its worst direction.
    pub fn tip_sigma(&self) -> f64 {
        let lambda = largest_eigenvalue(&self.tip_position());
        if lambda.is_nan() {
            f64::INFINITY
        } else {
            lambda.max(0.0).sqrt()
        }
    }

    /// True when every entry is finite (a sigma pass that overflowed leaves infinities).
    pub fn is_finite(&self) -> bool {
        self.positions.iter().all(|m| m.is_finite()) && self.tip_rotation.is_finite()
    }

    fn fill(&mut self, v: f64) {
        for m in &mut self.positions {
            *m = DMat3::from_cols(DVec3::splat(v), DVec3::splat(v), DVec3::splat(v));
        }
        self.tip_rotation = DMat3::from_cols(DVec3::splat(v), DVec3::splat(v), DVec3::splat(v));
    }
}

/// Running sums of the deviations of one output (a point, or the tip rotation) from
/// the nominal: `sum d` and `sum d d^T` (upper triangle).
#[derive(Clone, Copy, Debug, Default)]
struct Moments {
    sum: DVec3,
    outer: [f64; 6],
}

impl Moments {
    #[inline(always)]
    fn add(&mut self, d: DVec3) {
        self.sum += d;
        self.outer[0] += d.x * d.x;
        self.outer[1] += d.x * d.y;
        self.outer[2] += d.x * d.z;
        self.outer[3] += d.y * d.y;
        self.outer[4] += d.y * d.z;
        self.outer[5] += d.z * d.z;
    }

    /// `W sum d d^T + c W² sum d sum d^T`, c = beta - alpha² (the centre's weights folded in).
    #[inline(always)]
    fn covariance(&self, weight: f64, correction: f64) -> DMat3 {
        let o = &self.outer;
        let m = self.sum * weight;
        let a = DMat3::from_cols(
            DVec3::new(o[0], o[1], o[2]),
            DVec3::new(o[1], o[3], o[4]),
            DVec3::new(o[2], o[4], o[5]),
        ) * weight;
        a + DMat3::from_cols(m * m.x, m * m.y, m * m.z) * correction
    }
}

/// The unscented transform of the wrench and stiffness covariance through the scheme:
/// an [`Estimator`] that also gives each point's position covariance and the tip
/// frame's rotation covariance. Build once; [`SigmaPointEstimator::estimate`] allocates nothing.
///
/// Each sigma point is one full pass of the configured scheme, so the covariance is
/// that of the discrete map the estimator computes. The wrench and stiffness are taken
/// as independent. The reported shape is the estimate at the given wrench (the
/// nominal pass); the covariances are about the transform's mean.
#[derive(Clone, Debug)]
pub struct SigmaPointEstimator {
    nominal: Estimator,
    /// A copy of the nominal estimator for the wrench sigma passes (the nominal's
    /// diagnostics stay those of the sample).
    passes: Estimator,
    /// `sqrt(n + lambda) s_i` for the wrench's square-root columns.
    wrench_steps: Vec<[f64; 6]>,
    /// The estimators of the stiffness sigma points, `+` and `-` of each direction.
    stiffness: Vec<Estimator>,
    /// `(actuator, sqrt(n + lambda) sigma)` of each actuator with a standard deviation.
    actuation_steps: Vec<(usize, f64)>,
    /// Which actuators are tendons (a sigma point's tension below zero is a slack tendon: 0).
    tendon: Vec<bool>,
    /// A sigma point's actuation values (capacity: the actuators).
    values: Vec<f64>,
    weight: f64,
    correction: f64,
    scratch: RodShape,
    points: Vec<Moments>,
    rotation: Moments,
    sources: Vec<&'static str>,
}

impl SigmaPointEstimator {
    /// Builds the estimator and the sigma points of `sources` (checked: square, symmetric,
    /// positive semi-definite, of the right size).
    pub fn new(
        rod: &Rod,
        scheme: Scheme,
        segments: usize,
        sources: &Sources,
        settings: SigmaPointSettings,
    ) -> Result<Self, UncertaintyError> {
        let nominal = Estimator::new(rod, scheme, segments)?;
        let wrench_columns = match &sources.wrench {
            Some(w) => {
                let rows: Vec<Vec<f64>> = w.iter().map(|r| r.to_vec()).collect();
                let m = to_matrix(&rows).map_err(|problem| UncertaintyError::Covariance {
                    what: "wrench covariance",
                    problem,
                })?;
                matrix::square_root_columns(&m)
            }
            None => Vec::new(),
        };
        let values = rod.stiffness_parameters();
        let stiffness_columns = match &sources.stiffness {
            Some(rows) => {
                check_covariance(rows, values.len()).map_err(|problem| UncertaintyError::Covariance {
                    what: "stiffness covariance",
                    problem,
                })?;
                matrix::square_root_columns(&to_matrix(rows).expect("checked"))
            }
            None => Vec::new(),
        };
        let actuation = sources.actuation_steps(rod)?;
        let n = wrench_columns.len() + stiffness_columns.len() + actuation.len();
        let SigmaPointSettings { alpha, beta, kappa } = settings;
        let valid = alpha.is_finite() && alpha > 0.0 && beta.is_finite() && beta >= 0.0 && kappa.is_finite();
        if !valid || (n > 0 && n as f64 + kappa <= 0.0) {
            return Err(UncertaintyError::Settings { alpha, beta, kappa, n });
        }
        let lambda = alpha * alpha * (n as f64 + kappa) - n as f64;
        let gamma = (n as f64 + lambda).sqrt();
        let wrench_steps = wrench_columns
            .iter()
            .map(|c| std::array::from_fn(|i| gamma * c[i]))
            .collect();
        let names = rod.stiffness_parameter_names();
        let mut stiffness = Vec::with_capacity(2 * stiffness_columns.len());
        for c in &stiffness_columns {
            for sign in [1.0, -1.0] {
                let moved: Vec<f64> = values.iter().zip(c).map(|(v, s)| v + sign * gamma * s).collect();
                let perturbed = rod.with_stiffness_parameters(&moved).map_err(|e: RodError| {
                    let worst = moved
                        .iter()
                        .enumerate()
                        .min_by(|a, b| a.1.total_cmp(b.1))
                        .map_or(0, |(i, _)| i);
                    UncertaintyError::StiffnessSpread {
                        parameter: names[worst].clone(),
                        value: values[worst],
                        spread: gamma * c[worst].abs(),
                        reason: e.to_string(),
                    }
                })?;
                stiffness.push(Estimator::new(&perturbed, scheme, segments)?);
            }
        }
        let weight = if n > 0 { 0.5 / (n as f64 + lambda) } else { 0.0 };
        Ok(Self {
            actuation_steps: actuation.iter().map(|(i, s)| (*i, gamma * s)).collect(),
            tendon: rod
                .actuators
                .iter()
                .map(|a| a.kind == crate::rod::ActuatorKind::Tendon)
                .collect(),
            values: Vec::with_capacity(rod.actuators.len()),
            passes: nominal.clone(),
            scratch: nominal.new_shape(),
            points: vec![Moments::default(); segments + 1],
            nominal,
            wrench_steps,
            stiffness,
            weight,
            correction: beta - alpha * alpha,
            rotation: Moments::default(),
            sources: sources.names(),
        })
    }

    /// The nominal estimator (scheme, segments, the last sample's diagnostics).
    pub fn estimator(&self) -> &Estimator {
        &self.nominal
    }

    /// Passes of the scheme per sample: `2 n + 1`.
    pub fn passes(&self) -> usize {
        1 + 2 * self.directions()
    }

    /// The independent noise directions `n` (the rank of the wrench covariance plus that
    /// of the stiffness covariance plus the actuators with a standard deviation).
    pub fn directions(&self) -> usize {
        self.wrench_steps.len() + self.stiffness.len() / 2 + self.actuation_steps.len()
    }

    /// The method, for the output.
    pub fn method(&self) -> Method {
        Method::SigmaPoint
    }

    /// The sources included (`"wrench"`, `"stiffness"`).
    pub fn sources(&self) -> &[&'static str] {
        &self.sources
    }

    /// A shape buffer sized for this estimator.
    pub fn new_shape(&self) -> RodShape {
        self.nominal.new_shape()
    }

    /// A covariance buffer sized for this estimator.
    pub fn new_covariance(&self) -> ShapeCovariance {
        ShapeCovariance::new(self.nominal.segments())
    }

    /// The shape at `wrench` into `shape` and its covariance into `cov`, under the rod
    /// file's gravity. Errors as [`Estimator::estimate`] (then neither buffer is
    /// touched). A sigma pass that overflows (a wrench near the limits of the pass)
    /// leaves the shape valid and the covariance infinite ([`ShapeCovariance::is_finite`]).
    pub fn estimate(
        &mut self,
        wrench: &BaseWrench,
        shape: &mut RodShape,
        cov: &mut ShapeCovariance,
    ) -> Result<(), EstimateError> {
        self.estimate_under(wrench, None, None, shape, cov)
    }

    /// [`SigmaPointEstimator::estimate`] with this sample's gravity vector (m/s², base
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

    /// [`SigmaPointEstimator::estimate`] (`gravity` `None`) or
    /// [`SigmaPointEstimator::estimate_with_gravity`] with this sample's actuation, as
    /// [`Estimator::estimate_actuated`]; the actuators' standard deviations
    /// ([`Sources::actuation`]) move one value a sigma point (a tendon's tension below
    /// zero taken as 0: a slack tendon).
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
        let expected = self.nominal.segments() + 1;
        if cov.positions.len() != expected {
            return Err(EstimateError::ShapeSize {
                expected,
                got: cov.positions.len(),
            });
        }
        run(&mut self.nominal, wrench, (gravity, actuation), shape)?;
        self.points.iter_mut().for_each(|m| *m = Moments::default());
        self.rotation = Moments::default();
        let tip_inverse = shape.tip_rotation().transpose();
        let mut failed = false;
        for step in &self.wrench_steps {
            for sign in [1.0, -1.0] {
                let w = wrench.to_array();
                let moved = BaseWrench::from_array(std::array::from_fn(|i| w[i] + sign * step[i]));
                match run(&mut self.passes, &moved, (gravity, actuation), &mut self.scratch) {
                    Ok(()) => accumulate(shape, &self.scratch, &tip_inverse, &mut self.points, &mut self.rotation),
                    Err(_) => failed = true,
                }
            }
        }
        for est in &mut self.stiffness {
            match run(est, wrench, (gravity, actuation), &mut self.scratch) {
                Ok(()) => accumulate(shape, &self.scratch, &tip_inverse, &mut self.points, &mut self.rotation),
                Err(_) => failed = true,
            }
        }
        for &(i, step) in &self.actuation_steps {
            let Some(values) = actuation else { break };
            for sign in [1.0, -1.0] {
                self.values.clear();
                self.values.extend_from_slice(values);
                let v = values[i] + sign * step;
                self.values[i] = if self.tendon[i] { v.max(0.0) } else { v };
                let moved = Some(self.values.as_slice());
                match run(&mut self.passes, wrench, (gravity, moved), &mut self.scratch) {
                    Ok(()) => accumulate(shape, &self.scratch, &tip_inverse, &mut self.points, &mut self.rotation),
                    Err(_) => failed = true,
                }
            }
        }
        if failed {
            cov.fill(f64::INFINITY);
            return Ok(());
        }
        for (out, m) in cov.positions.iter_mut().zip(&self.points) {
            *out = m.covariance(self.weight, self.correction);
        }
        cov.tip_rotation = self.rotation.covariance(self.weight, self.correction);
        if !cov.is_finite() {
            cov.fill(f64::INFINITY);
        }
        Ok(())
    }
}

/// One pass, with the sample's gravity and actuation when given.
#[inline(always)]
fn run(
    est: &mut Estimator,
    w: &BaseWrench,
    (gravity, actuation): (Option<DVec3>, Option<&[f64]>),
    out: &mut RodShape,
) -> Result<(), EstimateError> {
    match (gravity, actuation) {
        (_, Some(values)) => est.estimate_actuated(w, gravity, values, out),
        (Some(g), None) => est.estimate_with_gravity(w, g, out),
        (None, None) => est.estimate(w, out),
    }
}

/// Adds one sigma pass's deviations from the nominal shape.
#[inline(always)]
fn accumulate(
    nominal: &RodShape,
    pass: &RodShape,
    tip_inverse: &DMat3,
    points: &mut [Moments],
    rotation: &mut Moments,
) {
    for ((m, p), q) in points.iter_mut().zip(&pass.positions).zip(&nominal.positions) {
        m.add(*p - *q);
    }
    rotation.add(rotation_vector(&(*tip_inverse * pass.tip_rotation())));
}

/// The rotation vector of a rotation matrix (its logarithm), through the quaternion.
#[inline(always)]
pub fn rotation_vector(r: &DMat3) -> DVec3 {
    let q = DQuat::from_mat3(r);
    // The shorter way round: w >= 0.
    let q = if q.w < 0.0 { -q } else { q };
    let v = DVec3::new(q.x, q.y, q.z);
    let n = v.length();
    // angle = 2 atan2(|v|, w), accurate for small angles too (acos(w) is not: it loses
    // half the digits near w = 1).
    if n == 0.0 {
        DVec3::ZERO
    } else {
        v * (2.0 * n.atan2(q.w) / n)
    }
}

/// The ellipsoid of a position covariance at `k` standard deviations: its orientation
/// (columns: the principal axes, a proper rotation) and its semi-axes `k sqrt(lambda_i)`
/// along them, m. For drawing (MCAP scenes, the viewer); a non-finite covariance gives
/// `None`.
pub fn ellipsoid(cov: &DMat3, k: f64) -> Option<(DMat3, DVec3)> {
    if !cov.is_finite() {
        return None;
    }
    let m = nalgebra::Matrix3::from_fn(|i, j| 0.5 * (cov.col(j)[i] + cov.col(i)[j]));
    let eig = nalgebra::SymmetricEigen::new(m);
    let v = eig.eigenvectors;
    let col = |j: usize| DVec3::new(v[(0, j)], v[(1, j)], v[(2, j)]);
    let (a, b) = (col(0), col(1));
    // A right-handed frame: the third axis from the first two.
    let axes = DMat3::from_cols(a, b, a.cross(b));
    let semi = DVec3::new(eig.eigenvalues[0], eig.eigenvalues[1], eig.eigenvalues[2]).max(DVec3::ZERO);
    Some((axes, DVec3::new(semi.x.sqrt(), semi.y.sqrt(), semi.z.sqrt()) * k))
}

/// The row-major 9 numbers of a 3 x 3 matrix (the output's layout).
pub fn rows(m: &DMat3) -> [f64; 9] {
    m.transpose().to_cols_array()
}

/// Names of the wrench covariance's rows, `fx .. mz`.
pub const WRENCH_COMPONENTS: [&str; 6] = COMPONENT_NAMES;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ellipsoid_axes_rebuild_the_covariance() {
        let c = DMat3::from_cols(
            DVec3::new(4e-6, 1e-6, -5e-7),
            DVec3::new(1e-6, 3e-6, 2e-7),
            DVec3::new(-5e-7, 2e-7, 1e-6),
        );
        let (axes, semi) = ellipsoid(&c, 2.0).unwrap();
        assert!((axes.determinant() - 1.0).abs() < 1e-12);
        assert!(
            (axes.transpose() * axes - DMat3::IDENTITY)
                .to_cols_array()
                .iter()
                .all(|e| e.abs() < 1e-12)
        );
        // axes diag((semi / k)²) axes^T = c.
        let back = axes * DMat3::from_diagonal(semi * semi / 4.0) * axes.transpose();
        assert!(
            (back - c).to_cols_array().iter().all(|e| e.abs() < 1e-18),
            "{back} vs {c}"
        );
        assert!(ellipsoid(&DMat3::from_diagonal(DVec3::splat(f64::INFINITY)), 2.0).is_none());
    }

    #[test]
    fn rotation_vector_is_the_logarithm() {
        for v in [
            DVec3::new(0.3, -0.2, 0.1),
            DVec3::new(1e-9, 0.0, -2e-9),
            DVec3::new(0.0, 3.0, 0.0),
        ] {
            let r = DMat3::from_axis_angle(v.normalize(), v.length());
            assert!((rotation_vector(&r) - v).length() < 1e-12 * v.length().max(1.0), "{v}");
        }
    }
}
