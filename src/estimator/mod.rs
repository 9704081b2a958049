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
//!
//! A rod whose base turns relative to gravity (a soft arm on a robot flange) takes
//! the gravity vector in the base frame per sample, with no rebuild:
//!
//! ```
//! use glam::DVec3;
//! use rodshape::{BaseWrench, Estimator, Rod, Scheme};
//! let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap().with_gravity(0.05, DVec3::new(0.0, 0.0, -9.81)).unwrap();
//! let mut est = Estimator::new(&rod, Scheme::Rk4, 16).unwrap();
//! let mut shape = est.new_shape();
//! let g = DVec3::new(-9.81, 0.0, 0.0); // the base turned so the rod hangs along its tangent
//! est.estimate_with_gravity(&BaseWrench::from_array([-0.4905, 0.0, 0.0, 0.0, 0.0, 0.0]), g, &mut shape).unwrap();
//! assert!(shape.tip().y.abs() < 1e-12 && shape.tip().z.abs() < 1e-12);
//! ```

pub(crate) mod body;
pub(crate) mod kernels;
pub(crate) mod law;

use glam::DVec3;
use thiserror::Error;

use kernels::NoRecord;
pub use kernels::{CORRECTOR_HALVINGS, CORRECTOR_STEPS};
use law::{ComplianceData, ExtensionData, IntrinsicData, NoExtension, NoIntrinsic};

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
/// point and frame, 96; the tables of a profiled rod at the scheme's sample points:
/// up to six per segment (magnus4, rk6) of compliance, intrinsic strain and
/// stretch and shear, 24 bytes each).
pub const BYTES_PER_SEGMENT: usize = 96 + 6 * 3 * 24;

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
    /// The gravity vector given for a sample has a non-finite component.
    #[error("gravity {gravity:?} m/s² is not finite: every component must be a finite number")]
    NonFiniteGravity {
        /// The vector given, base frame, m/s².
        gravity: [f64; 3],
    },
    /// A gravity vector was given for a rod whose file has no mass.
    #[error(
        "a gravity vector was given but the rod has no mass: add a [gravity] table with linear_density (kg/m) to the rod file"
    )]
    NoMass,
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
    /// True when the tip ended farther from the base than the rod can reach: its
    /// length (for a rod that stretches or shears, the length with the largest strain
    /// the sample's forces can cause): impossible, so the steps did not resolve the
    /// bending (an integrator of the continuous rod far outside its stability bound).
    /// The shape is finite but meaningless; use more segments.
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
    extension: ExtensionData,
    /// Mass per link (chains) or per unit length (rk4), kg or kg/m; `None` when the
    /// rod has no `[gravity]` table.
    mass: Option<f64>,
    /// The rod file's gravity (m/s², base frame), used by [`Estimator::estimate`].
    default_gravity: DVec3,
    /// The largest stretch or shear compliance, 1/N (0 for a Kirchhoff rod).
    max_extension: f64,
    /// Mass per unit length, kg/m (0 without `[gravity]`).
    linear_density: f64,
    diagnostics: Diagnostics,
    /// True when the kernels run with fused multiply-add (x86-64 with FMA and AVX2,
    /// detected when built); false runs the portable kernels.
    fused: bool,
}

/// The kernels that have a fused build, each behind a small wrapper so that it is
/// compiled on its own: `portable` as plain x86-64 (or any target), `fused` with
/// FMA and AVX2 enabled (`#[target_feature]`, the kernel inlined into it). A kernel
/// declared `with rec: R` also takes the recorder of its value (`rk4`:
/// `kernels::Rk4Record`, `NoRecord` for the plain estimate).
macro_rules! kernel_builds {
    ($($name:ident => $($kernel:ident)::+ $(<$t:ty>)? $(, with $rec:ident: $r:ident)?;)*) => {
        mod portable {
            use super::*;
            $(
                #[inline(never)]
                #[allow(clippy::too_many_arguments)]
                pub(super) fn $name<
                    K: law::Compliance, H: law::Intrinsic, E: law::Extension, const G: bool
                    $(, $r: kernels::Rk4Record)?
                >(
                    k: &K, h: &H, e: &E, l: f64, w: DVec3, load: &BaseWrench, out: &mut RodShape,
                    $($rec: &mut $r)?
                ) {
                    $($kernel)::+::<$($t,)? K, H, E, G, false $(, $r)?>(k, h, e, l, w, load, out $(, $rec)?)
                }
            )*
        }
        #[cfg(target_arch = "x86_64")]
        mod fused {
            use super::*;
            $(
                /// # Safety
                /// The CPU must have FMA and AVX2.
                #[target_feature(enable = "fma,avx2")]
                #[inline(never)]
                #[allow(clippy::too_many_arguments)]
                pub(super) unsafe fn $name<
                    K: law::Compliance, H: law::Intrinsic, E: law::Extension, const G: bool
                    $(, $r: kernels::Rk4Record)?
                >(
                    k: &K, h: &H, e: &E, l: f64, w: DVec3, load: &BaseWrench, out: &mut RodShape,
                    $($rec: &mut $r)?
                ) {
                    $($kernel)::+::<$($t,)? K, H, E, G, true $(, $r)?>(k, h, e, l, w, load, out $(, $rec)?)
                }
            )*
        }
    };
}

kernel_builds! {
    rk4 => kernels::rk4, with rec: R;
    rk6 => body::body_rk<body::Butcher6>;
    magnus4 => body::f64_passes::magnus4;
    magnus4_f32 => body::f32_passes::magnus4;
}

/// Arc lengths (m) at which `scheme` with `segments` steps of `step` evaluates the
/// constitutive law, and the factor turning a continuous strain (rad/m) into the
/// scheme's unit (the step for the chains, 1 for the integrators).
pub(crate) fn sample_points(scheme: Scheme, segments: usize, step: f64) -> (Vec<f64>, f64) {
    match scheme {
        Scheme::Chain | Scheme::ChainExact | Scheme::ChainCardan => {
            ((0..segments).map(|i| i as f64 * step).collect(), step)
        }
        Scheme::ChainMid => ((0..segments).map(|i| (i as f64 + 0.5) * step).collect(), step),
        Scheme::Rk4 | Scheme::Rk4Quat => ((0..=2 * segments).map(|j| j as f64 * 0.5 * step).collect(), 1.0),
        Scheme::Rk6 => ((0..=6 * segments).map(|j| j as f64 * step / 6.0).collect(), 1.0),
        Scheme::Magnus4 | Scheme::Magnus4F32 => {
            let m = body::MAGNUS_POINTS.len();
            (
                (0..=m * segments)
                    .map(|j| ((j / m) as f64 + body::MAGNUS_POINTS[j % m]) * step)
                    .collect(),
                1.0,
            )
        }
    }
}

/// True when this CPU runs the fused kernels (x86-64 with FMA and AVX2).
fn fused_available() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("fma") && std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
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
        let (points, scale) = sample_points(scheme, segments, step);
        // Where the stretch and shear are taken: at the joints (chains), at the link
        // centres (chain-mid: the first half link's at l/4, then link j's at (j + 1) l),
        // at the stages (rk4).
        let extension_points: Vec<f64> = match scheme {
            Scheme::ChainMid => std::iter::once(0.25 * step)
                .chain((1..=segments).map(|i| i as f64 * step))
                .collect(),
            _ => points.clone(),
        };
        let mass = rod.linear_density().map(|rho| match scheme {
            Scheme::Rk4 | Scheme::Rk4Quat | Scheme::Magnus4 | Scheme::Magnus4F32 | Scheme::Rk6 => rho,
            Scheme::Chain | Scheme::ChainExact | Scheme::ChainCardan | Scheme::ChainMid => rho * step,
        });
        let extension = ExtensionData::build(rod, &extension_points);
        Ok(Self {
            scheme,
            segments,
            length: rod.length,
            step,
            compliance: ComplianceData::build(rod, &points, scale),
            intrinsic: IntrinsicData::build(rod, &points, scale),
            max_extension: extension.max_compliance(),
            linear_density: rod.linear_density().unwrap_or(0.0),
            extension,
            mass,
            default_gravity: rod.default_acceleration(),
            diagnostics: Diagnostics::default(),
            fused: fused_available(),
        })
    }

    /// True when the kernels run with fused multiply-add (x86-64 CPUs with FMA and
    /// AVX2, detected at run time; the default build stays portable).
    pub fn fused(&self) -> bool {
        self.fused
    }

    /// The same estimator on the portable kernels (no fused multiply-add), as a CPU
    /// without FMA runs it: results agree with the fused ones to round-off.
    pub fn portable(mut self) -> Self {
        self.fused = false;
        self
    }

    /// Segment length (chains) or step (integrators), m.
    pub(crate) fn step(&self) -> f64 {
        self.step
    }

    /// The compliance at sample point `j`, in the scheme's unit (any `j` when uniform).
    pub(crate) fn compliance_at(&self, j: usize) -> DVec3 {
        match &self.compliance {
            ComplianceData::Uniform(k) => k.0,
            ComplianceData::Table(k) => k.0[j],
        }
    }

    /// True when the compliance is one value for every sample point.
    pub(crate) fn uniform_compliance(&self) -> bool {
        matches!(self.compliance, ComplianceData::Uniform(_))
    }

    /// The intrinsic strain at sample point `j` (scheme's unit), `None` for a straight rod.
    pub(crate) fn intrinsic_at(&self, j: usize) -> Option<DVec3> {
        match &self.intrinsic {
            IntrinsicData::None => None,
            IntrinsicData::Uniform(h) => Some(h.0),
            IntrinsicData::Table(h) => Some(h.0[j]),
        }
    }

    /// The stretch and shear compliance at sample point `j` (1/N), `None` for a
    /// Kirchhoff rod.
    pub(crate) fn extension_at(&self, j: usize) -> Option<DVec3> {
        match &self.extension {
            ExtensionData::None => None,
            ExtensionData::Uniform(e) => Some(e.0),
            ExtensionData::Table(e) => Some(e.0[j]),
        }
    }

    /// The largest stretch or shear compliance, 1/N (0 for a Kirchhoff rod).
    pub(crate) fn max_extension(&self) -> f64 {
        self.max_extension
    }

    /// The weight the kernels take under `gravity` (per link or per length; `None`
    /// when zero or without mass), as [`Estimator::estimate`] does.
    pub(crate) fn weight(&self, gravity: DVec3) -> Option<DVec3> {
        self.mass.map(|m| gravity * m).filter(|w| *w != DVec3::ZERO)
    }

    /// The scheme's sample points (arc lengths, m) and its strain scale.
    pub(crate) fn sample_points(&self) -> (Vec<f64>, f64) {
        sample_points(self.scheme, self.segments, self.step)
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

    /// Computes the shape for one base wrench into `out` (n + 1 points, base frame),
    /// the rod's weight (if it has a `[gravity]` table) under the rod file's acceleration.
    ///
    /// A non-finite wrench component or a wrongly sized buffer returns an error
    /// and leaves `out` untouched. Allocates nothing.
    pub fn estimate(&mut self, wrench: &BaseWrench, out: &mut RodShape) -> Result<(), EstimateError> {
        self.estimate_under(wrench, self.default_gravity, out, &mut NoRecord)
    }

    /// [`Estimator::estimate`] with this sample's gravity vector `g` (m/s², base frame):
    /// for a base that turns relative to the world (gravity in the base frame is
    /// `R_base^T g_world`). No rebuild, no allocation. The rod must have a mass (a
    /// `[gravity]` table with `linear_density`): else [`EstimateError::NoMass`]; a
    /// non-finite `g` is [`EstimateError::NonFiniteGravity`]. Either leaves `out` untouched.
    pub fn estimate_with_gravity(
        &mut self,
        wrench: &BaseWrench,
        gravity: DVec3,
        out: &mut RodShape,
    ) -> Result<(), EstimateError> {
        if !gravity.is_finite() {
            return Err(EstimateError::NonFiniteGravity {
                gravity: gravity.to_array(),
            });
        }
        if self.mass.is_none() {
            return Err(EstimateError::NoMass);
        }
        self.estimate_under(wrench, gravity, out, &mut NoRecord)
    }

    /// [`Estimator::estimate`] (`gravity` `None`) or [`Estimator::estimate_with_gravity`],
    /// `rk4` recording its value on `rec` for the tangent pass (`uncertainty::lanes`);
    /// the gravity taken. The same shape, bit for bit.
    pub(crate) fn estimate_recorded<R: kernels::Rk4Record>(
        &mut self,
        wrench: &BaseWrench,
        gravity: Option<DVec3>,
        out: &mut RodShape,
        rec: &mut R,
    ) -> Result<DVec3, EstimateError> {
        let g = match gravity {
            None => self.default_gravity,
            Some(g) => {
                if !g.is_finite() {
                    return Err(EstimateError::NonFiniteGravity { gravity: g.to_array() });
                }
                if self.mass.is_none() {
                    return Err(EstimateError::NoMass);
                }
                g
            }
        };
        self.estimate_under(wrench, g, out, rec)?;
        Ok(g)
    }

    /// The rod file's gravity vector (m/s², base frame; zero without `[gravity]`).
    pub fn default_gravity(&self) -> DVec3 {
        self.default_gravity
    }

    /// True when the rod has a mass, so that [`Estimator::estimate_with_gravity`] applies.
    pub fn has_mass(&self) -> bool {
        self.mass.is_some()
    }

    fn estimate_under<R: kernels::Rk4Record>(
        &mut self,
        wrench: &BaseWrench,
        gravity: DVec3,
        out: &mut RodShape,
        rec: &mut R,
    ) -> Result<(), EstimateError> {
        wrench.validate()?;
        let expected = self.segments + 1;
        if out.positions.len() != expected || out.rotations.len() != expected {
            return Err(EstimateError::ShapeSize {
                expected,
                got: out.positions.len().min(out.rotations.len()),
            });
        }
        // Weight per link or per length; the weightless kernels when it is zero.
        let weight = self.mass.map(|m| gravity * m).filter(|w| *w != DVec3::ZERO);
        self.diagnostics.max_joint_residual = match &self.compliance {
            ComplianceData::Uniform(k) => self.with_compliance(k, weight, wrench, out, rec),
            ComplianceData::Table(k) => self.with_compliance(k, weight, wrench, out, rec),
        };
        if !out.is_finite() {
            return Err(EstimateError::NonFiniteShape {
                wrench: wrench.to_array(),
            });
        }
        // Chords are never longer than the arc (1e-9: round-off); the arc of a rod that
        // stretches or shears is at most L (1 + c_max max|n|), |n| <= |f| + |q| L.
        let reach = if self.max_extension > 0.0 {
            let total_weight = weight.map_or(0.0, |_| gravity.length() * self.linear_density * self.length);
            1.0 + self.max_extension * (wrench.force.length() + total_weight)
        } else {
            1.0
        };
        self.diagnostics.unresolved = out.tip().length() > self.length * reach * (1.0 + 1e-9);
        Ok(())
    }

    #[inline(always)]
    fn with_compliance<K: law::Compliance, R: kernels::Rk4Record>(
        &self,
        k: &K,
        weight: Option<DVec3>,
        w: &BaseWrench,
        out: &mut RodShape,
        rec: &mut R,
    ) -> f64 {
        match &self.intrinsic {
            IntrinsicData::None => self.with_intrinsic(k, &NoIntrinsic, weight, w, out, rec),
            IntrinsicData::Uniform(h) => self.with_intrinsic(k, h, weight, w, out, rec),
            IntrinsicData::Table(h) => self.with_intrinsic(k, h, weight, w, out, rec),
        }
    }

    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn with_intrinsic<K: law::Compliance, H: law::Intrinsic, R: kernels::Rk4Record>(
        &self,
        k: &K,
        h: &H,
        weight: Option<DVec3>,
        w: &BaseWrench,
        out: &mut RodShape,
        rec: &mut R,
    ) -> f64 {
        match &self.extension {
            ExtensionData::None => self.dispatch(k, h, &NoExtension, weight, w, out, rec),
            ExtensionData::Uniform(e) => self.dispatch(k, h, e, weight, w, out, rec),
            ExtensionData::Table(e) => self.dispatch(k, h, e, weight, w, out, rec),
        }
    }

    /// Dispatches to the scheme's kernel, monomorphised for the law and for
    /// weight; the fused build of a kernel where the CPU has FMA and AVX2.
    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn dispatch<K: law::Compliance, H: law::Intrinsic, E: law::Extension, R: kernels::Rk4Record>(
        &self,
        k: &K,
        h: &H,
        e: &E,
        weight: Option<DVec3>,
        w: &BaseWrench,
        out: &mut RodShape,
        rec: &mut R,
    ) -> f64 {
        use kernels::{chain, chain_cardan, chain_exact, chain_mid, rk4_quat};
        let l = self.step;
        let z = DVec3::ZERO;
        let fused = self.fused;
        // The fused build where the CPU has it (checked when the estimator was
        // built), else the portable one.
        // `rec: R` passes the recorder to a kernel that takes one (`kernel_builds`).
        macro_rules! pick {
            ($kernel:ident, $g:literal, $q:expr $(, $rec:ident: $r:ty)?) => {{
                #[cfg(target_arch = "x86_64")]
                if fused {
                    // SAFETY: `fused` is true only on a CPU with FMA and AVX2 (`fused_available`).
                    unsafe { fused::$kernel::<K, H, E, $g $(, $r)?>(k, h, e, l, $q, w, out $(, $rec)?) }
                } else {
                    portable::$kernel::<K, H, E, $g $(, $r)?>(k, h, e, l, $q, w, out $(, $rec)?)
                }
                #[cfg(not(target_arch = "x86_64"))]
                portable::$kernel::<K, H, E, $g $(, $r)?>(k, h, e, l, $q, w, out $(, $rec)?)
            }};
        }
        match (self.scheme, weight) {
            (Scheme::Chain, None) => chain::<K, H, E, false>(k, h, e, l, z, w, out),
            (Scheme::Chain, Some(q)) => chain::<K, H, E, true>(k, h, e, l, q, w, out),
            (Scheme::ChainExact, None) => return chain_exact::<K, H, E, false>(k, h, e, l, z, w, out),
            (Scheme::ChainExact, Some(q)) => return chain_exact::<K, H, E, true>(k, h, e, l, q, w, out),
            (Scheme::ChainCardan, None) => chain_cardan::<K, H, E, false>(k, h, e, l, z, w, out),
            (Scheme::ChainCardan, Some(q)) => chain_cardan::<K, H, E, true>(k, h, e, l, q, w, out),
            (Scheme::ChainMid, None) => chain_mid::<K, H, E, false>(k, h, e, l, z, w, out),
            (Scheme::ChainMid, Some(q)) => chain_mid::<K, H, E, true>(k, h, e, l, q, w, out),
            (Scheme::Rk4, None) => pick!(rk4, false, z, rec: R),
            (Scheme::Rk4, Some(q)) => pick!(rk4, true, q, rec: R),
            (Scheme::Rk4Quat, None) => rk4_quat::<K, H, E, false>(k, h, e, l, z, w, out),
            (Scheme::Rk4Quat, Some(q)) => rk4_quat::<K, H, E, true>(k, h, e, l, q, w, out),
            (Scheme::Magnus4, None) => pick!(magnus4, false, z),
            (Scheme::Magnus4, Some(q)) => pick!(magnus4, true, q),
            (Scheme::Rk6, None) => pick!(rk6, false, z),
            (Scheme::Rk6, Some(q)) => pick!(rk6, true, q),
            (Scheme::Magnus4F32, None) => pick!(magnus4_f32, false, z),
            (Scheme::Magnus4F32, Some(q)) => pick!(magnus4_f32, true, q),
        }
        0.0
    }
}
