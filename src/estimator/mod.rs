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

use glam::{DVec3, Vec3A};
use thiserror::Error;

mod error;
pub use error::ErrorEstimator;

pub use crate::discrete::ActuationError;
use crate::discrete::law::{self, Law, NoExtension, NoIntrinsic, NoWeight, Parts, Weighted};
use crate::discrete::{DiscreteActuator, DiscreteRod};
use crate::passes::tape::{NoTape, Rk4Tape};
use crate::passes::{self, Load, ShapePoints};
use crate::rod::Rod;
use crate::scheme::Scheme;
use crate::shape::RodShape;
use crate::wrench::{BaseWrench, WrenchError};

/// Relative joint residual under which `chain-exact` counts a joint as solved.
pub const CORRECTOR_TOLERANCE: f64 = 1e-9;

/// Most segments an estimator takes (2^21): a limit on memory, not on accuracy
/// (rk4 reaches 1e-6 L with 16; the chains need about 2.6e5 for it).
pub const MAX_SEGMENTS: usize = 1 << 21;

/// About what one segment takes in an estimator and its shape at most, bytes (the
/// shape's point and frame, 96; the law's tables at the scheme's sample points, up to
/// six per segment (magnus4, rk6) of compliance, intrinsic strain and stretch and
/// shear, 24 bytes each).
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
    /// The actuation values of a sample cannot be used (the shape was not touched).
    #[error("actuation: {0}")]
    Actuation(#[from] ActuationError),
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
    /// The rod at the scheme's sample points, with its mass and the rod file's gravity
    /// (used by [`Estimator::estimate`]).
    rod: DiscreteRod,
    diagnostics: Diagnostics,
    /// True when the kernels run with fused multiply-add (x86-64 with FMA and AVX2,
    /// detected when built); false runs the portable kernels.
    fused: bool,
    /// This sample's tendons with a tension (capacity: the rod's tendons).
    tendons: Vec<law::Tendon>,
    /// This sample's intrinsic strain with the chambers' (one per sample point; empty
    /// for a passive rod).
    actuated: law::TableIntrinsic,
}

/// A sample's actuation as the passes take it: the tendons with a tension and the
/// intrinsic strain with the chambers' (`None`: the rod's own).
struct Actuated<'a> {
    tendons: Option<law::Tendons<'a>>,
    hat: Option<&'a law::TableIntrinsic>,
}

/// The integrators' passes (`crate::passes`), each built twice behind a small wrapper so
/// that it is compiled on its own: `portable` as plain x86-64 (or any target), `fused`
/// with FMA and AVX2 enabled (`#[target_feature]`, the pass inlined into it, `FMA` on).
/// A pass declared `with tape: T` also takes the tape it writes its value on (`rk4`:
/// `Rk4Tape`, `NoTape` for the plain estimate).
macro_rules! fused_builds {
    ($($name:ident => $($pass:ident)::+ [$v:ty] $(, with tape: $t:ident)?;)*) => {
        mod portable {
            use super::*;
            $(
                #[inline(never)]
                pub(super) fn $name<L: Law<$v> $(, $t: Rk4Tape)?>(
                    law: &L, load: &Load<$v>, out: &mut ShapePoints $(, tape: &mut $t)?
                ) {
                    $($pass)::+::<$v, L, false, ShapePoints $(, $t)?>(law, load, out $(, tape as &mut $t)?)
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
                pub(super) unsafe fn $name<L: Law<$v> $(, $t: Rk4Tape)?>(
                    law: &L, load: &Load<$v>, out: &mut ShapePoints $(, tape: &mut $t)?
                ) {
                    $($pass)::+::<$v, L, true, ShapePoints $(, $t)?>(law, load, out $(, tape as &mut $t)?)
                }
            )*
        }
    };
}

fused_builds! {
    rk4 => passes::rk4::rk4[DVec3], with tape: T;
    rk6 => passes::body::rk6[DVec3];
    magnus4 => passes::body::magnus4[DVec3];
    magnus4_f32 => passes::body::magnus4[Vec3A];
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
    /// Builds the estimator: precomputes the law (compliance, intrinsic strain, stretch
    /// and shear) at the scheme's sample points.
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
        let rod = DiscreteRod::new(rod, scheme, segments);
        let (tendons, points) = rod.actuation.as_ref().map_or((0, 0), |a| {
            let tendons = a
                .actuators
                .iter()
                .filter(|a| matches!(a, DiscreteActuator::Tendon(_)))
                .count();
            (tendons, a.intrinsic.len())
        });
        Ok(Self {
            rod,
            diagnostics: Diagnostics::default(),
            fused: fused_available(),
            tendons: Vec::with_capacity(tendons),
            actuated: law::TableIntrinsic(Vec::with_capacity(points)),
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

    /// The rod as this estimator's scheme discretises it: what the uncertainty's
    /// passes read of the law at the sample points.
    pub(crate) fn discrete(&self) -> &DiscreteRod {
        &self.rod
    }

    /// The scheme.
    pub fn scheme(&self) -> Scheme {
        self.rod.scheme
    }

    /// The number of segments (links or steps).
    pub fn segments(&self) -> usize {
        self.rod.segments
    }

    /// The rod length, m.
    pub fn length(&self) -> f64 {
        self.rod.length
    }

    /// What the last estimate reported.
    pub fn diagnostics(&self) -> Diagnostics {
        self.diagnostics
    }

    /// A shape buffer sized for this estimator (the straight rod).
    pub fn new_shape(&self) -> RodShape {
        RodShape::new(self.rod.segments, self.rod.length)
    }

    /// Computes the shape for one base wrench into `out` (n + 1 points, base frame),
    /// the rod's weight (if it has a `[gravity]` table) under the rod file's acceleration.
    ///
    /// A non-finite wrench component or a wrongly sized buffer returns an error
    /// and leaves `out` untouched. Allocates nothing.
    pub fn estimate(&mut self, wrench: &BaseWrench, out: &mut RodShape) -> Result<(), EstimateError> {
        self.estimate_under(wrench, self.rod.default_gravity, out, &mut NoTape)
    }

    /// The number of actuators (`[[actuator]]` tables) the rod has: the values
    /// [`Estimator::estimate_actuated`] takes.
    pub fn actuators(&self) -> usize {
        self.rod.actuation.as_ref().map_or(0, |a| a.actuators.len())
    }

    /// [`Estimator::estimate`] (`gravity` `None`) or [`Estimator::estimate_with_gravity`]
    /// with this sample's actuation: one value per `[[actuator]]` of the rod, in file
    /// order (a tendon's tension in N, a chamber's value in the unit its `curvature` is
    /// per; docs/MODEL.md, "Tendons and chambers"). The base wrench is what the sensor
    /// measures: the external loads only. No rebuild, no allocation. Bad values are an
    /// [`EstimateError::Actuation`] and leave `out` untouched.
    ///
    /// One tendon at `y = 5 mm` pulled with 10 N, nothing touching the rod: the sensor
    /// reads zero, and the rod curls into an arc of curvature `tau r / EI` towards it.
    ///
    /// ```
    /// use rodshape::rod::Actuator;
    /// use rodshape::{BaseWrench, Estimator, Rod, Scheme};
    /// let rod = Rod::uniform(0.2, [0.05, 0.1, 0.1])?.with_actuator(Actuator::tendon("t1", [0.005, 0.0]))?;
    /// let mut est = Estimator::new(&rod, Scheme::Rk4, 16)?;
    /// let mut shape = est.new_shape();
    /// est.estimate_actuated(&BaseWrench::from_array([0.0; 6]), None, &[10.0], &mut shape)?;
    /// let kappa: f64 = 10.0 * 0.005 / 0.1; // 0.5 1/m
    /// let (arc, tip) = (kappa * 0.2, shape.tip());
    /// assert!((tip - glam::DVec3::new(arc.sin(), 1.0 - arc.cos(), 0.0) / kappa).length() < 1e-9);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn estimate_actuated(
        &mut self,
        wrench: &BaseWrench,
        gravity: Option<DVec3>,
        actuation: &[f64],
        out: &mut RodShape,
    ) -> Result<(), EstimateError> {
        let g = self.gravity_or_default(gravity)?;
        self.actuate(actuation)?;
        let result = self.estimate_under_actuated(wrench, g, out, &mut NoTape, true);
        self.tendons.clear();
        result
    }

    /// Checks this sample's actuation values and fills the tendons and the actuated
    /// intrinsic strain (no allocation: the buffers have their capacity).
    fn actuate(&mut self, values: &[f64]) -> Result<(), ActuationError> {
        let Some(act) = &self.rod.actuation else {
            return Err(ActuationError::NoActuators { got: values.len() });
        };
        act.fill(values, &mut self.tendons, &mut self.actuated.0)
    }

    /// The gravity of a sample: the rod file's (`None`) or the one given, checked.
    fn gravity_or_default(&self, gravity: Option<DVec3>) -> Result<DVec3, EstimateError> {
        match gravity {
            None => Ok(self.rod.default_gravity),
            Some(g) => {
                if !g.is_finite() {
                    return Err(EstimateError::NonFiniteGravity { gravity: g.to_array() });
                }
                if self.rod.mass.is_none() {
                    return Err(EstimateError::NoMass);
                }
                Ok(g)
            }
        }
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
        let g = self.gravity_or_default(Some(gravity))?;
        self.estimate_under(wrench, g, out, &mut NoTape)
    }

    /// [`Estimator::estimate`] (`gravity` `None`) or [`Estimator::estimate_with_gravity`],
    /// `rk4` writing its value on `tape` for its sensitivity pass (`uncertainty::lanes`);
    /// the gravity taken. The same shape, bit for bit.
    pub(crate) fn estimate_on_tape<R: Rk4Tape>(
        &mut self,
        wrench: &BaseWrench,
        gravity: Option<DVec3>,
        out: &mut RodShape,
        tape: &mut R,
    ) -> Result<DVec3, EstimateError> {
        let g = self.gravity_or_default(gravity)?;
        self.estimate_under(wrench, g, out, tape)?;
        Ok(g)
    }

    /// The rod file's gravity vector (m/s², base frame; zero without `[gravity]`).
    pub fn default_gravity(&self) -> DVec3 {
        self.rod.default_gravity
    }

    /// True when the rod has a mass, so that [`Estimator::estimate_with_gravity`] applies.
    pub fn has_mass(&self) -> bool {
        self.rod.mass.is_some()
    }

    fn estimate_under<R: Rk4Tape>(
        &mut self,
        wrench: &BaseWrench,
        gravity: DVec3,
        out: &mut RodShape,
        rec: &mut R,
    ) -> Result<(), EstimateError> {
        self.estimate_under_actuated(wrench, gravity, out, rec, false)
    }

    /// The estimate, with this sample's actuation ([`Estimator::actuate`]) when `actuated`.
    fn estimate_under_actuated<R: Rk4Tape>(
        &mut self,
        wrench: &BaseWrench,
        gravity: DVec3,
        out: &mut RodShape,
        rec: &mut R,
        actuated: bool,
    ) -> Result<(), EstimateError> {
        wrench.validate()?;
        let expected = self.rod.segments + 1;
        if out.positions.len() != expected || out.rotations.len() != expected {
            return Err(EstimateError::ShapeSize {
                expected,
                got: out.positions.len().min(out.rotations.len()),
            });
        }
        // Weight per link or per length; the weightless kernels when it is zero.
        let weight = self.rod.weight(gravity);
        let act = Actuated {
            tendons: (actuated && !self.tendons.is_empty()).then(|| law::Tendons {
                list: &self.tendons,
                per_length: self.rod.actuation.as_ref().map_or(1.0, |a| a.per_length),
            }),
            hat: (actuated && !self.actuated.0.is_empty()).then_some(&self.actuated),
        };
        self.diagnostics.max_joint_residual = match (act.tendons, act.hat, &self.rod.intrinsic) {
            (Some(t), _, _) => self.with_tendons(t, weight, wrench, out, rec),
            // Chambers make the intrinsic strain a table of this sample.
            (None, Some(h), _) | (None, None, Some(h)) => self.with_intrinsic(h, weight, wrench, out, rec),
            (None, None, None) => self.with_intrinsic(&NoIntrinsic, weight, wrench, out, rec),
        };
        if !out.is_finite() {
            return Err(EstimateError::NonFiniteShape {
                wrench: wrench.to_array(),
            });
        }
        // Chords are never longer than the arc (1e-9: round-off); the arc of a rod that
        // stretches or shears is at most L (1 + c_max max|n|), |n| <= |f| + |q| L.
        let d = &self.rod;
        let reach = if d.max_extension > 0.0 {
            let total_weight = weight.map_or(0.0, |_| gravity.length() * d.linear_density * d.length);
            let pull: f64 = act.tendons.map_or(0.0, |t| t.list.iter().map(|t| t.tension).sum());
            1.0 + d.max_extension * (wrench.force.length() + total_weight + pull)
        } else {
            1.0
        };
        self.diagnostics.unresolved = out.tip().length() > d.length * reach * (1.0 + 1e-9);
        Ok(())
    }

    /// A sample whose tendons pull: the passes built for [`law::WithTendons`] (so that
    /// a rod's other builds hold no trace of the tendons).
    #[inline(always)]
    fn with_tendons<R: Rk4Tape>(
        &self,
        tendons: law::Tendons,
        weight: Option<DVec3>,
        w: &BaseWrench,
        out: &mut RodShape,
        rec: &mut R,
    ) -> f64 {
        let (k, hat) = (&self.rod.compliance, &self.actuated);
        macro_rules! go {
            ($ext:expr, $weight:expr) => {
                self.dispatch(
                    &law::WithTendons {
                        law: Parts {
                            k,
                            hat,
                            ext: $ext,
                            weight: $weight,
                        },
                        tendons,
                    },
                    w,
                    out,
                    rec,
                )
            };
        }
        match (&self.rod.extension, weight) {
            (None, None) => go!(&NoExtension, NoWeight),
            (None, Some(q)) => go!(&NoExtension, Weighted(q)),
            (Some(e), None) => go!(e, NoWeight),
            (Some(e), Some(q)) => go!(e, Weighted(q)),
        }
    }

    #[inline(always)]
    fn with_intrinsic<H: law::Intrinsic, R: Rk4Tape>(
        &self,
        hat: &H,
        weight: Option<DVec3>,
        w: &BaseWrench,
        out: &mut RodShape,
        rec: &mut R,
    ) -> f64 {
        match &self.rod.extension {
            None => self.with_extension(hat, &NoExtension, weight, w, out, rec),
            Some(e) => self.with_extension(hat, e, weight, w, out, rec),
        }
    }

    #[inline(always)]
    fn with_extension<H: law::Intrinsic, E: law::Extension, R: Rk4Tape>(
        &self,
        hat: &H,
        ext: &E,
        weight: Option<DVec3>,
        w: &BaseWrench,
        out: &mut RodShape,
        rec: &mut R,
    ) -> f64 {
        let k = &self.rod.compliance;
        match weight {
            None => self.dispatch(
                &Parts {
                    k,
                    hat,
                    ext,
                    weight: NoWeight,
                },
                w,
                out,
                rec,
            ),
            Some(q) => self.dispatch(
                &Parts {
                    k,
                    hat,
                    ext,
                    weight: Weighted(q),
                },
                w,
                out,
                rec,
            ),
        }
    }

    /// Runs the scheme's pass, monomorphised for the law (its parts and the weight); the
    /// fused build of an integrator where the CPU has FMA and AVX2.
    #[inline(always)]
    fn dispatch<L: Law<DVec3> + Law<Vec3A>, R: Rk4Tape>(
        &self,
        law: &L,
        w: &BaseWrench,
        out: &mut RodShape,
        tape: &mut R,
    ) -> f64 {
        use passes::chain::{chain, chain_cardan, chain_exact, chain_mid};
        let load = Load {
            force: w.force,
            moment: w.moment,
            step: self.rod.step,
            segments: self.rod.segments,
        };
        out.positions[0] = DVec3::ZERO;
        out.rotations[0] = glam::DMat3::IDENTITY;
        let out = &mut ShapePoints::new(out, load.segments);
        let fused = self.fused;
        // The fused build where the CPU has it (checked when the estimator was
        // built), else the portable one.
        macro_rules! build {
            ($pass:ident, $load:expr $(, $tape:ident)?) => {{
                #[cfg(target_arch = "x86_64")]
                if fused {
                    // SAFETY: `fused` is true only on a CPU with FMA and AVX2 (`fused_available`).
                    unsafe { fused::$pass(law, $load, out $(, $tape)?) }
                } else {
                    portable::$pass(law, $load, out $(, $tape)?)
                }
                #[cfg(not(target_arch = "x86_64"))]
                portable::$pass(law, $load, out $(, $tape)?)
            }};
        }
        match self.rod.scheme {
            Scheme::Chain => chain(law, &load, out),
            Scheme::ChainExact => return chain_exact(law, &load, out),
            Scheme::ChainCardan => chain_cardan(law, &load, out),
            Scheme::ChainMid => chain_mid(law, &load, out),
            Scheme::Rk4 => build!(rk4, &load, tape),
            Scheme::Rk4Quat => passes::rk4::rk4_quat(law, &load, out),
            Scheme::Magnus4 => build!(magnus4, &load),
            Scheme::Rk6 => build!(rk6, &load),
            Scheme::Magnus4F32 => {
                let narrow = Load {
                    force: w.force.as_vec3a(),
                    moment: w.moment.as_vec3a(),
                    step: load.step,
                    segments: load.segments,
                };
                build!(magnus4_f32, &narrow)
            }
        }
        0.0
    }
}
