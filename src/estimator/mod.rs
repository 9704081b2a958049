//! The estimator: base wrench in, rod shape out, by one explicit base-to-tip pass.
//!
//! ```
//! use rodshape::{BaseWrench, Estimator, Rod, Scheme};
//! let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap();
//! let mut est = Estimator::new(&rod, Scheme::Rk4, 16).unwrap();
//! let mut shape = est.new_shape();
//! est.estimate(&BaseWrench::from_array([0.0, 2.0, 0.5, 0.1, 0.3, 0.0]), &mut shape).unwrap();
//! assert_eq!(shape.positions.len(), 17);
//! ```

mod kernels;
mod law;

use glam::DVec3;
use thiserror::Error;

pub use kernels::{CORRECTOR_HALVINGS, CORRECTOR_STEPS};
use law::{ComplianceData, IntrinsicData, NoIntrinsic};

use crate::rod::Rod;
use crate::scheme::Scheme;
use crate::shape::RodShape;
use crate::wrench::{BaseWrench, WrenchError};

/// Relative joint residual under which `chain-exact` counts a joint as solved.
pub const CORRECTOR_TOLERANCE: f64 = 1e-9;

/// Most segments an estimator takes (2^21): a limit on memory, not on accuracy
/// (rk4 reaches 1e-6 L with 16; the chains need about 2.6e5 for it).
pub const MAX_SEGMENTS: usize = 1 << 21;

/// About what one segment takes in an estimator and its shape, bytes (the shape's
/// point and frame, the tables of a profiled rod at the scheme's sample points).
pub const BYTES_PER_SEGMENT: usize = 96 + 2 * 200;

/// Why an estimator could not be built or an estimate not made.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum EstimateError {
    /// Zero segments asked for.
    #[error("segments = 0: a rod needs at least one segment")]
    ZeroSegments,
    /// More segments than [`MAX_SEGMENTS`].
    #[error(
        "segments = {given}: more than the limit of {max} (it would take about {mib} MiB); \
         rk4 reaches 1e-6 L with 16 segments"
    )]
    TooManySegments {
        /// Segments asked for.
        given: usize,
        /// The limit.
        max: usize,
        /// The memory it would take, MiB.
        mib: usize,
    },
    /// The wrench has a non-finite component; the shape was not touched.
    #[error(transparent)]
    Wrench(#[from] WrenchError),
    /// The output buffer is not sized for this estimator.
    #[error(
        "shape buffer has {got} points, this estimator writes {expected} (segments + 1); allocate it with Estimator::new_shape"
    )]
    ShapeSize {
        /// Points the estimator writes.
        expected: usize,
        /// Points the buffer has.
        got: usize,
    },
    /// The pass overflowed (absurd wrench or rod values): the shape in the
    /// buffer is not valid and must not be used.
    #[error("the shape is not finite (wrench {wrench:?} overflowed the integration); the shape buffer is invalid")]
    NonFiniteShape {
        /// The wrench that overflowed, `[fx, fy, fz, mx, my, mz]`.
        wrench: [f64; 6],
    },
}

/// What the last estimate reports beyond the shape.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Diagnostics {
    /// `chain-exact` only: the largest relative residual `|A diag(k_d) theta - tau| / |tau|`
    /// over the joints after the corrector (0 for other schemes).
    pub max_joint_residual: f64,
    /// True when the tip ended farther from the base than the rod is long: impossible
    /// for an inextensible rod, so the steps did not resolve the bending (an
    /// integrator of the continuous rod far outside its stability bound). The shape
    /// is finite but meaningless; use more segments.
    pub unresolved: bool,
}

impl Diagnostics {
    /// False when `chain-exact` left a joint above [`CORRECTOR_TOLERANCE`]
    /// (e.g. an Euler joint near theta_n = +-pi/2).
    pub fn corrector_converged(&self) -> bool {
        self.max_joint_residual <= CORRECTOR_TOLERANCE
    }
}

/// A reusable estimator for one rod, scheme and segment count. Build once, then
/// call [`Estimator::estimate`] per sample: it allocates nothing.
///
/// A rod from rod-file text under a pure moment `m_z = EI_z / R`: an exact circle of
/// radius R bending towards +y (`docs/MODEL.md`), which `rk4` with 16 steps meets to
/// better than 1e-6 L.
///
/// ```
/// use rodshape::{BaseWrench, Estimator, Rod, Scheme};
/// let rod = Rod::from_toml_str("length = 1.0\n[stiffness]\ntwist = 0.7\nbend_y = 1.0\nbend_z = 2.0\n")?;
/// let mut est = Estimator::new(&rod, Scheme::Rk4, 16)?;
/// let mut shape = est.new_shape();
/// est.estimate(&BaseWrench::from_array([0.0, 0.0, 0.0, 0.0, 0.0, 2.0]), &mut shape)?;
/// let (r, tip) = (1.0, shape.tip()); // R = EI_z / m_z = 1 m; the arc is L / R = 1 rad
/// assert!((tip - glam::DVec3::new(r * 1f64.sin(), r * (1.0 - 1f64.cos()), 0.0)).length() < 1e-6);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug)]
pub struct Estimator {
    scheme: Scheme,
    segments: usize,
    length: f64,
    /// Segment length (chains) or step (rk4), m.
    step: f64,
    compliance: ComplianceData,
    intrinsic: IntrinsicData,
    /// Weight per link (chains) or per unit length (rk4), N or N/m; `None` when weightless.
    weight: Option<DVec3>,
    diagnostics: Diagnostics,
}

impl Estimator {
    /// Builds the estimator: precomputes the compliance (and intrinsic strain)
    /// at the scheme's sample points; stores per-point arrays only for tapered rods.
    pub fn new(rod: &Rod, scheme: Scheme, segments: usize) -> Result<Self, EstimateError> {
        if segments == 0 {
            return Err(EstimateError::ZeroSegments);
        }
        if segments > MAX_SEGMENTS {
            return Err(EstimateError::TooManySegments {
                given: segments,
                max: MAX_SEGMENTS,
                mib: segments.saturating_mul(BYTES_PER_SEGMENT) >> 20,
            });
        }
        let step = rod.length / segments as f64;
        // Arc lengths at which each scheme evaluates the constitutive law, and the
        // factor turning a continuous strain (rad/m) into the scheme's unit.
        let (points, scale): (Vec<f64>, f64) = match scheme {
            Scheme::Chain | Scheme::ChainExact => ((0..segments).map(|i| i as f64 * step).collect(), step),
            Scheme::ChainMid => ((0..segments).map(|i| (i as f64 + 0.5) * step).collect(), step),
            Scheme::Rk4 | Scheme::Rk4Quat => ((0..=2 * segments).map(|j| j as f64 * 0.5 * step).collect(), 1.0),
        };
        let weight = rod.active_gravity().map(|q| match scheme {
            Scheme::Rk4 | Scheme::Rk4Quat => q,
            Scheme::Chain | Scheme::ChainExact | Scheme::ChainMid => q * step,
        });
        Ok(Self {
            scheme,
            segments,
            length: rod.length,
            step,
            compliance: ComplianceData::build(rod, &points, scale),
            intrinsic: IntrinsicData::build(rod, &points, scale),
            weight,
            diagnostics: Diagnostics::default(),
        })
    }

    /// The scheme.
    pub fn scheme(&self) -> Scheme {
        self.scheme
    }

    /// The number of segments (links or steps).
    pub fn segments(&self) -> usize {
        self.segments
    }

    /// The rod length, m.
    pub fn length(&self) -> f64 {
        self.length
    }

    /// What the last estimate reported.
    pub fn diagnostics(&self) -> Diagnostics {
        self.diagnostics
    }

    /// A shape buffer sized for this estimator (the straight rod).
    pub fn new_shape(&self) -> RodShape {
        RodShape::new(self.segments, self.length)
    }

    /// Computes the shape for one base wrench into `out` (n + 1 points, base frame).
    ///
    /// A non-finite wrench component or a wrongly sized buffer returns an error
    /// and leaves `out` untouched. Allocates nothing.
    pub fn estimate(&mut self, wrench: &BaseWrench, out: &mut RodShape) -> Result<(), EstimateError> {
        wrench.validate()?;
        let expected = self.segments + 1;
        if out.positions.len() != expected || out.rotations.len() != expected {
            return Err(EstimateError::ShapeSize {
                expected,
                got: out.positions.len().min(out.rotations.len()),
            });
        }
        self.diagnostics.max_joint_residual = match (&self.compliance, &self.intrinsic) {
            (ComplianceData::Uniform(k), IntrinsicData::None) => self.run(k, &NoIntrinsic, wrench, out),
            (ComplianceData::Uniform(k), IntrinsicData::Uniform(h)) => self.run(k, h, wrench, out),
            (ComplianceData::Uniform(k), IntrinsicData::Table(h)) => self.run(k, h, wrench, out),
            (ComplianceData::Table(k), IntrinsicData::None) => self.run(k, &NoIntrinsic, wrench, out),
            (ComplianceData::Table(k), IntrinsicData::Uniform(h)) => self.run(k, h, wrench, out),
            (ComplianceData::Table(k), IntrinsicData::Table(h)) => self.run(k, h, wrench, out),
        };
        if !out.is_finite() {
            return Err(EstimateError::NonFiniteShape {
                wrench: wrench.to_array(),
            });
        }
        // Chords of an inextensible rod are never longer than its arc (1e-9: round-off).
        self.diagnostics.unresolved = out.tip().length() > self.length * (1.0 + 1e-9);
        Ok(())
    }

    /// Dispatches to the scheme's kernel, monomorphised for the law and for weight.
    #[inline(always)]
    fn run<K: law::Compliance, H: law::Intrinsic>(&self, k: &K, h: &H, w: &BaseWrench, out: &mut RodShape) -> f64 {
        use kernels::{chain, chain_exact, chain_mid, rk4, rk4_quat};
        let l = self.step;
        match (self.scheme, self.weight) {
            (Scheme::Chain, None) => chain::<K, H, false>(k, h, l, DVec3::ZERO, w, out),
            (Scheme::Chain, Some(q)) => chain::<K, H, true>(k, h, l, q, w, out),
            (Scheme::ChainExact, None) => return chain_exact::<K, H, false>(k, h, l, DVec3::ZERO, w, out),
            (Scheme::ChainExact, Some(q)) => return chain_exact::<K, H, true>(k, h, l, q, w, out),
            (Scheme::ChainMid, None) => chain_mid::<K, H, false>(k, h, l, DVec3::ZERO, w, out),
            (Scheme::ChainMid, Some(q)) => chain_mid::<K, H, true>(k, h, l, q, w, out),
            (Scheme::Rk4, None) => rk4::<K, H, false>(k, h, l, DVec3::ZERO, w, out),
            (Scheme::Rk4, Some(q)) => rk4::<K, H, true>(k, h, l, q, w, out),
            (Scheme::Rk4Quat, None) => rk4_quat::<K, H, false>(k, h, l, DVec3::ZERO, w, out),
            (Scheme::Rk4Quat, Some(q)) => rk4_quat::<K, H, true>(k, h, l, q, w, out),
        }
        0.0
    }
}
