//! The discretised rod: where a scheme with a given number of segments evaluates the
//! constitutive law (its sample points), the law at those points (compliance, intrinsic
//! strain, stretch and shear, a table per point for every rod), the weight per
//! link or per length, and the constants of the schemes' discrete maps (the tableaux,
//! `chain-exact`'s Newton steps). The one description of the discrete map, which the
//! passes (`passes`) read in every number they are instantiated on (the estimator's and
//! the uncertainty's).

pub(crate) mod law;
pub(crate) mod tableau;

use glam::DVec3;
use thiserror::Error;

use crate::rod::Rod;
use crate::scheme::Scheme;
use law::{TableCompliance, TableExtension, TableIntrinsic};

/// Newton steps taken by `chain-exact` from the eq. 34 value. Measured relative
/// residuals (unit test `corrector_residual_by_steps`) on joints of a 3-D
/// anisotropic case: at |theta| ~ 0.02 rad one step leaves 4e-8 and two reach
/// round-off (docs/MODEL.md's figures); at ~0.1 rad two leave 3e-9 and three reach
/// round-off; at ~0.3 rad three leave 5e-10. Three keeps every joint under
/// [`crate::estimator::CORRECTOR_TOLERANCE`] up to a few tenths of a radian per joint.
pub const CORRECTOR_STEPS: usize = 3;

/// Most halvings of a Newton step that does not lower the residual (the guard of `chain-exact`'s Newton steps, `exact_joint` in `src/passes/chain.rs`).
pub const CORRECTOR_HALVINGS: usize = 4;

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
            let m = tableau::MAGNUS_POINTS.len();
            (
                (0..=m * segments)
                    .map(|j| ((j / m) as f64 + tableau::MAGNUS_POINTS[j % m]) * step)
                    .collect(),
                1.0,
            )
        }
    }
}

/// One rod discretised for one scheme and segment count: the law at the scheme's
/// sample points and the mass per link or per length. Built once (with the
/// estimator); read per sample by the passes.
#[derive(Clone, Debug)]
pub(crate) struct DiscreteRod {
    /// The scheme.
    pub scheme: Scheme,
    /// Links (chains) or steps (integrators).
    pub segments: usize,
    /// The rod length, m.
    pub length: f64,
    /// Segment length (chains) or step (integrators), m.
    pub step: f64,
    /// The compliance at the sample points, in the scheme's unit (a uniform rod's value
    /// repeated: one table layout keeps each pass to one build per effect).
    pub compliance: TableCompliance,
    /// True when the rod's stiffness is uniform (the jets then take its three values).
    pub uniform_compliance: bool,
    /// The intrinsic strain at the sample points, in the scheme's unit; `None` for a
    /// naturally straight rod.
    pub intrinsic: Option<TableIntrinsic>,
    /// The stretch and shear compliance at the sample points (chain-mid: at its link
    /// centres), 1/N; `None` for a Kirchhoff rod.
    pub extension: Option<TableExtension>,
    /// Mass per link (chains) or per unit length (integrators), kg or kg/m; `None` when
    /// the rod has no `[gravity]` table.
    pub mass: Option<f64>,
    /// The rod file's gravity (m/s², base frame; zero without `[gravity]`).
    pub default_gravity: DVec3,
    /// The largest stretch or shear compliance, 1/N (0 for a Kirchhoff rod).
    pub max_extension: f64,
    /// Mass per unit length, kg/m (0 without `[gravity]`).
    pub linear_density: f64,
    /// The rod's actuators at the sample points; `None` without `[[actuator]]`.
    pub actuation: Option<DiscreteActuation>,
}

/// Why a sample's actuation values were refused.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum ActuationError {
    /// Values given for a rod without `[[actuator]]` tables.
    #[error("{got} actuation values given, but the rod file has no [[actuator]] tables")]
    NoActuators {
        /// Values given.
        got: usize,
    },
    /// Not one value per actuator.
    #[error("{got} values given for {expected} actuators (one per [[actuator]] table, in file order)")]
    Count {
        /// Actuators of the rod.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// A value is NaN or infinite.
    #[error("actuator {name}: value {value} is not finite")]
    NonFinite {
        /// The actuator's name.
        name: std::sync::Arc<str>,
        /// The value.
        value: f64,
    },
    /// A tendon's tension is negative (a tendon only pulls).
    #[error("tendon {name}: tension {value} N is negative (a tendon only pulls; a slack tendon is 0)")]
    Negative {
        /// The tendon's name.
        name: std::sync::Arc<str>,
        /// The value, N.
        value: f64,
    },
    /// The tendons pull so hard for this rod that their local solve would not converge
    /// (docs/MODEL.md, "Tendons and chambers").
    #[error(
        "the tendons' tensions give a contraction factor sum tau (|r|^2 / k_min + c_max) = {factor:.3} >= 0.5: \
         beyond what the tendons' local solve converges for (tensions near the rod's buckling load)"
    )]
    TooStrong {
        /// The factor.
        factor: f64,
    },
}

/// One actuator at the scheme's sample points.
#[derive(Clone, Debug, PartialEq)]
pub(crate) enum DiscreteActuator {
    /// A tendon at this body-frame offset `[0, y, z]`, m.
    Tendon(DVec3),
    /// A chamber adding `gain` (scheme's unit, per unit value) to the intrinsic strain
    /// at the sample points `points`.
    Chamber {
        /// Intrinsic strain per unit value, scheme's unit.
        gain: DVec3,
        /// The sample points inside its span.
        points: std::ops::Range<usize>,
    },
}

/// The actuators of a rod at one scheme's sample points (docs/MODEL.md, "Tendons and
/// chambers").
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct DiscreteActuation {
    /// The actuators in file order.
    pub actuators: Vec<DiscreteActuator>,
    /// Their names (shared: an error naming one allocates nothing).
    pub names: Vec<std::sync::Arc<str>>,
    /// The rod's own intrinsic strain at every sample point (scheme's unit): what the
    /// chambers add to.
    pub intrinsic: Vec<DVec3>,
    /// `1 / scale`: the scheme's strain to strain per length.
    pub per_length: f64,
    /// The largest bending or twist compliance, 1/(N·m²), and the largest stretch or
    /// shear compliance, 1/N: the tendons' local solve contracts by about
    /// `sum tau_i (|r_i|^2 k + c)`.
    pub max_compliance: (f64, f64),
}

impl DiscreteActuation {
    /// Checks a sample's values (one per actuator: finite, a tendon's not negative, the
    /// tendons' contraction factor under 0.5) and fills `tendons` with those pulling and
    /// `hat` with the intrinsic strain at every sample point (the chambers' added).
    /// Allocates nothing when the buffers have their capacity (the tendons, the points).
    pub(crate) fn fill(
        &self,
        values: &[f64],
        tendons: &mut Vec<law::Tendon>,
        hat: &mut Vec<DVec3>,
    ) -> Result<(), ActuationError> {
        if values.len() != self.actuators.len() {
            return Err(ActuationError::Count {
                expected: self.actuators.len(),
                got: values.len(),
            });
        }
        let name = |i: usize| self.names[i].clone();
        for (i, v) in values.iter().enumerate() {
            if !v.is_finite() {
                return Err(ActuationError::NonFinite {
                    name: name(i),
                    value: *v,
                });
            }
            if *v < 0.0 && matches!(self.actuators[i], DiscreteActuator::Tendon(_)) {
                return Err(ActuationError::Negative {
                    name: name(i),
                    value: *v,
                });
            }
        }
        let (k, c) = self.max_compliance;
        let mut factor = 0.0;
        tendons.clear();
        for (a, v) in self.actuators.iter().zip(values) {
            if let DiscreteActuator::Tendon(r) = a
                && *v > 0.0
            {
                factor += v * (r.length_squared() * k + c);
                tendons.push(law::Tendon {
                    offset: *r,
                    tension: *v,
                });
            }
        }
        if factor >= 0.5 {
            tendons.clear();
            return Err(ActuationError::TooStrong { factor });
        }
        // Every actuated sample reads the intrinsic strain as a table (the estimator's
        // build for tendons takes tables only).
        hat.clear();
        hat.extend_from_slice(&self.intrinsic);
        for (a, v) in self.actuators.iter().zip(values) {
            if let DiscreteActuator::Chamber { gain, points } = a {
                for h in &mut hat[points.clone()] {
                    *h += *gain * *v;
                }
            }
        }
        Ok(())
    }

    /// The actuators of `rod` at the arc lengths `points` (increasing), strains in the
    /// unit `scale` (per length: 1).
    pub(crate) fn build(rod: &Rod, points: &[f64], scale: f64, max_extension: f64) -> Option<Self> {
        if rod.actuators.is_empty() {
            return None;
        }
        let actuators = rod
            .actuators
            .iter()
            .map(|a| match a.kind {
                crate::rod::ActuatorKind::Tendon => DiscreteActuator::Tendon(a.offset_vector()),
                crate::rod::ActuatorKind::Chamber => {
                    let (from, to) = a.span(rod.length);
                    // Inside the span, ends included (round-off of the points' arc lengths:
                    // 1e-12 of the length).
                    let eps = 1e-12 * rod.length;
                    let first = points.partition_point(|s| *s < from - eps);
                    let end = points.partition_point(|s| *s <= to + eps);
                    DiscreteActuator::Chamber {
                        gain: DVec3::from_array(a.curvature.unwrap_or_default()) * scale,
                        points: first..end.max(first),
                    }
                }
            })
            .collect();
        let stiffest = points
            .iter()
            .map(|s| rod.stiffness_at(*s).min_element())
            .fold(f64::INFINITY, f64::min);
        Some(Self {
            names: (0..rod.actuators.len()).map(|i| rod.actuator_name(i).into()).collect(),
            actuators,
            intrinsic: points.iter().map(|s| rod.intrinsic_at(*s) * scale).collect(),
            per_length: 1.0 / scale,
            max_compliance: (1.0 / stiffest, max_extension),
        })
    }
}

impl DiscreteRod {
    /// The law of `rod` at the sample points of `scheme` with `segments` (at least one)
    /// segments.
    pub(crate) fn new(rod: &Rod, scheme: Scheme, segments: usize) -> Self {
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
        let extension = TableExtension::build(rod, &extension_points);
        let max_extension = extension.as_ref().map_or(0.0, |e| e.1);
        Self {
            scheme,
            segments,
            length: rod.length,
            step,
            compliance: TableCompliance::build(rod, &points, scale),
            uniform_compliance: rod.has_uniform_stiffness(),
            intrinsic: TableIntrinsic::build(rod, &points, scale),
            max_extension,
            linear_density: rod.linear_density().unwrap_or(0.0),
            actuation: DiscreteActuation::build(rod, &points, scale, max_extension),
            extension,
            mass,
            default_gravity: rod.default_gravity(),
        }
    }

    /// The compliance at sample point `j`, in the scheme's unit.
    pub(crate) fn compliance_at(&self, j: usize) -> DVec3 {
        self.compliance.0[j]
    }

    /// The intrinsic strain at sample point `j` (scheme's unit), `None` for a straight rod.
    pub(crate) fn intrinsic_at(&self, j: usize) -> Option<DVec3> {
        self.intrinsic.as_ref().map(|h| h.0[j])
    }

    /// The stretch and shear compliance at sample point `j` (1/N), `None` for a
    /// Kirchhoff rod.
    pub(crate) fn extension_at(&self, j: usize) -> Option<DVec3> {
        self.extension.as_ref().map(|e| e.0[j])
    }

    /// The weight the passes take under `gravity` (per link or per length; `None`
    /// when zero or without mass).
    pub(crate) fn weight(&self, gravity: DVec3) -> Option<DVec3> {
        self.mass.map(|m| gravity * m).filter(|w| *w != DVec3::ZERO)
    }

    /// The scheme's sample points (arc lengths, m) and its strain scale.
    pub(crate) fn sample_points(&self) -> (Vec<f64>, f64) {
        sample_points(self.scheme, self.segments, self.step)
    }
}
