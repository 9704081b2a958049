//! Internal loads along an estimated rod: the internal force and moment at every
//! point (base frame) and the strain they cause at the section's surface, to watch the
//! material's strain limit (`[section] radius`, `max_strain`).
//!
//! The balance of the part beyond arc length `s` (docs/MODEL.md, internal force and
//! moment) gives them from
//! the base wrench and the shape, with no further integration of the rod:
//!
//! ```text
//! n(s) = f_b - q s
//! m(s) = m_b - p(s) x f_b + (s p(s) - int_0^s p dx) x q
//! ```
//!
//! (`q` the weight per unit length; the last term is zero without weight). The integral
//! of the positions is taken by the cubic Hermite rule on the shape's points and
//! tangents (fourth order, exact for a chain's straight links up to the tangent jump,
//! so within each scheme's own error). Allocates nothing: the caller sizes the output.

use glam::DVec3;
use thiserror::Error;

use crate::rod::Rod;
use crate::shape::RodShape;
use crate::wrench::{BaseWrench, WrenchError};

/// The loads carried through the cross-section at one point.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct InternalLoad {
    /// Arc length of the point on the unstressed rod, m.
    pub arc_length: f64,
    /// Internal force `n(s)`: what the part beyond `s` applies to the part before, N, base frame.
    pub force: DVec3,
    /// Internal moment `m(s)` about `p(s)`, N·m, base frame.
    pub moment: DVec3,
    /// Axial strain `(F^T n)_x / EA` (0 for an inextensible rod).
    pub axial_strain: f64,
    /// Bending strain at the surface, `r |(M_y / EI_y, M_z / EI_z)|` with `M = F^T m`;
    /// `None` without `[section] radius`.
    pub bending_strain: Option<f64>,
    /// The largest normal strain on the surface, `|axial| + bending`; `None` without a radius.
    pub surface_strain: Option<f64>,
    /// On an actuated rod ([`actuated_internal_loads`]), the backbone's share of `force`
    /// and `moment` (the rest is the tendons'); the strains above are then the
    /// backbone's. `None` on a passive rod, whose backbone carries everything.
    pub backbone: Option<Backbone>,
}

/// The loads the backbone of an actuated rod carries through a cross-section
/// (docs/MODEL.md, "Tendons and chambers").
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Backbone {
    /// `n_b = n - sum tau_i t_i`, N, base frame.
    pub force: DVec3,
    /// `m_b = m - sum (F r_i) x tau_i t_i`, N·m about `p(s)`, base frame.
    pub moment: DVec3,
}

/// Why internal loads could not be computed.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum InternalError {
    /// The wrench has a non-finite component.
    #[error(transparent)]
    Wrench(#[from] WrenchError),
    /// The gravity vector has a non-finite component.
    #[error("gravity {gravity:?} m/s² is not finite")]
    NonFiniteGravity {
        /// The vector given.
        gravity: [f64; 3],
    },
    /// The actuation values cannot be used.
    #[error(transparent)]
    Actuation(#[from] crate::discrete::ActuationError),
    /// The output does not have one entry per shape point, or the shape has no segment.
    #[error("internal loads: the shape has {points} points and the output {out} entries; they must match (at least 2)")]
    Size {
        /// Points of the shape.
        points: usize,
        /// Entries of the output.
        out: usize,
    },
}

/// Internal loads at every point of `shape` (estimated for `wrench`, with the rod's
/// weight under `gravity`, m/s² base frame; pass [`Rod::default_gravity`] for the
/// rod file's), into `out` (one entry per point).
pub fn internal_loads(
    rod: &Rod,
    wrench: &BaseWrench,
    gravity: DVec3,
    shape: &RodShape,
    out: &mut [InternalLoad],
) -> Result<(), InternalError> {
    wrench.validate()?;
    if !gravity.is_finite() {
        return Err(InternalError::NonFiniteGravity {
            gravity: gravity.to_array(),
        });
    }
    let points = shape.positions.len();
    if points < 2 || out.len() != points || shape.rotations.len() != points {
        return Err(InternalError::Size { points, out: out.len() });
    }
    let q = gravity * rod.linear_density().unwrap_or(0.0);
    let h = rod.length / (points - 1) as f64;
    let radius = rod.section.and_then(|s| s.radius);
    let (f, mb) = (wrench.force, wrench.moment);
    let tangent = |i: usize, n: DVec3| {
        let rot = shape.rotations[i];
        rot * (DVec3::X + rod.extension_compliance_at(i as f64 * h) * (rot.transpose() * n))
    };
    let mut integral = DVec3::ZERO;
    let mut previous_tangent = tangent(0, f);
    for (i, slot) in out.iter_mut().enumerate() {
        let s = i as f64 * h;
        let p = shape.positions[i] - shape.positions[0];
        let n = f - q * s;
        let t = tangent(i, n);
        if i > 0 {
            let p0 = shape.positions[i - 1] - shape.positions[0];
            // Cubic Hermite: int p = h (p0 + p1) / 2 + h^2 (t0 - t1) / 12.
            integral += (p0 + p) * (0.5 * h) + (previous_tangent - t) * (h * h / 12.0);
        }
        previous_tangent = t;
        let m = mb - p.cross(f) + (p * s - integral).cross(q);
        let rot = shape.rotations[i];
        let local_n = rot.transpose() * n;
        let local_m = rot.transpose() * m;
        let k = rod.stiffness_at(s);
        let axial_strain = rod.extension_compliance_at(s).x * local_n.x;
        let curvature = (local_m.y / k.y).hypot(local_m.z / k.z);
        let bending_strain = radius.map(|r| r * curvature);
        *slot = InternalLoad {
            arc_length: s,
            force: n,
            moment: m,
            axial_strain,
            bending_strain,
            surface_strain: bending_strain.map(|b| b + axial_strain.abs()),
            backbone: None,
        };
    }
    Ok(())
}

/// [`internal_loads`] of an actuated rod under this sample's `actuation` (one value per
/// `[[actuator]]`, as [`crate::Estimator::estimate_actuated`] takes them): each point's
/// total loads, the backbone's share ([`InternalLoad::backbone`], with the strains taken
/// from it) and each tendon's force `tau_i t_i` (N, base frame) in `tendons`, one row of
/// `rod.actuators.len()` per point (zero for a chamber). The tangents are solved at each
/// point as the schemes solve them (`passes::section`) on the shape's own frames.
/// Allocates (its tables): for offline use (`rodshape shape --internal`); the daemon builds
/// an [`ActuatedLoads`] once.
pub fn actuated_internal_loads(
    rod: &Rod,
    wrench: &BaseWrench,
    gravity: DVec3,
    actuation: &[f64],
    shape: &RodShape,
    out: &mut [InternalLoad],
    tendons: &mut [DVec3],
) -> Result<(), InternalError> {
    let Some(mut loads) = ActuatedLoads::new(rod, shape.positions.len()) else {
        return Err(crate::discrete::ActuationError::NoActuators { got: actuation.len() }.into());
    };
    loads.compute(wrench, gravity, actuation, shape, out, tendons)
}

/// [`actuated_internal_loads`] for shapes of one point count, its tables built once:
/// [`ActuatedLoads::compute`] allocates nothing (the daemon's `--internal` and strain limit
/// on an actuated rod, one per configuration).
#[derive(Clone, Debug)]
pub struct ActuatedLoads {
    rod: Rod,
    act: crate::discrete::DiscreteActuation,
    pulling: Vec<crate::discrete::law::Tendon>,
    hat: Vec<DVec3>,
}

impl ActuatedLoads {
    /// The actuators of `rod` at the `points` points of its shapes (equally spaced in arc
    /// length, as the estimator's); `None` for a rod without actuators.
    pub fn new(rod: &Rod, points: usize) -> Option<Self> {
        let h = rod.length / points.saturating_sub(1).max(1) as f64;
        let arcs: Vec<f64> = (0..points).map(|i| i as f64 * h).collect();
        let max_extension = arcs
            .iter()
            .map(|s| rod.extension_compliance_at(*s).max_element())
            .fold(0.0, f64::max);
        let act = crate::discrete::DiscreteActuation::build(rod, &arcs, 1.0, max_extension)?;
        Some(Self {
            rod: rod.clone(),
            pulling: Vec::with_capacity(act.actuators.len()),
            hat: Vec::with_capacity(points),
            act,
        })
    }

    /// [`actuated_internal_loads`] of the rod this was built for, on a shape of the point
    /// count it was built for; without allocating.
    pub fn compute(
        &mut self,
        wrench: &BaseWrench,
        gravity: DVec3,
        actuation: &[f64],
        shape: &RodShape,
        out: &mut [InternalLoad],
        tendons: &mut [DVec3],
    ) -> Result<(), InternalError> {
        use crate::discrete::DiscreteActuator;
        use crate::discrete::law::{Tables, Tendons};
        let rod = &self.rod;
        internal_loads(rod, wrench, gravity, shape, out)?;
        let count = rod.actuators.len();
        if out.len() != self.act.intrinsic.len() || tendons.len() != out.len() * count {
            return Err(InternalError::Size {
                points: out.len(),
                out: tendons.len() / count.max(1),
            });
        }
        let act = &self.act;
        act.fill(actuation, &mut self.pulling, &mut self.hat)?;
        let (pulling, hat) = (&self.pulling, &self.hat);
        let radius = rod.section.and_then(|s| s.radius);
        for (j, load) in out.iter_mut().enumerate() {
            let s = load.arc_length;
            let rot = shape.rotations[j];
            let (comp, ext) = ([DVec3::ONE / rod.stiffness_at(s)], [rod.extension_compliance_at(s)]);
            let own_hat = [rod.intrinsic_at(s)];
            let law = Tables {
                comp: &comp,
                hat: if hat.is_empty() { &own_hat } else { &hat[j..=j] },
                ext: if rod.has_extension() { &ext } else { &[] },
                max_ext: ext[0].max_element(),
                weight: None,
                tendons: Some(Tendons {
                    list: pulling,
                    per_length: 1.0,
                }),
                dhat: &[],
                dtension: &[],
            };
            let (mu, nu) = (rot.transpose() * load.moment, rot.transpose() * load.force);
            let (u, mu_b, pull) = crate::passes::section::<DVec3, _, false>(&law, 0, mu, nu);
            let nu_b = nu - pull;
            let v = DVec3::X + ext[0] * nu_b;
            for (k, a) in act.actuators.iter().enumerate() {
                tendons[j * count + k] = match a {
                    DiscreteActuator::Tendon(r) => rot * crate::passes::tendon_tangent(u, v, *r) * actuation[k],
                    DiscreteActuator::Chamber { .. } => DVec3::ZERO,
                };
            }
            let k = rod.stiffness_at(s);
            load.axial_strain = ext[0].x * nu_b.x;
            let curvature = (mu_b.y / k.y).hypot(mu_b.z / k.z);
            load.bending_strain = radius.map(|r| r * curvature);
            load.surface_strain = load.bending_strain.map(|b| b + load.axial_strain.abs());
            load.backbone = Some(Backbone {
                force: rot * nu_b,
                moment: rot * mu_b,
            });
        }
        Ok(())
    }
}

/// The tendons of `rod` as `--internal` names each one's force (`"tendons": {NAME: ...}`):
/// each tendon's index among the actuators, and its name; a chamber has no force of its own.
pub fn tendon_names(rod: &Rod) -> Vec<(usize, String)> {
    (0..rod.actuators.len())
        .filter(|i| rod.actuators[*i].kind == crate::rod::ActuatorKind::Tendon)
        .map(|i| (i, rod.actuator_name(i)))
        .collect()
}

/// Where a rod's surface strain goes past its `[section] max_strain`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StrainExcess {
    /// Index of the worst point.
    pub point: usize,
    /// Its arc length, m.
    pub arc_length: f64,
    /// Its surface strain.
    pub strain: f64,
    /// The rod file's `max_strain`.
    pub limit: f64,
}

/// The worst point whose surface strain exceeds the rod's `max_strain`; `None` when
/// every point is within it, or the rod has no limit (no allocation: for the daemon's
/// `strain_limit` flag).
pub fn strain_excess(rod: &Rod, loads: &[InternalLoad]) -> Option<StrainExcess> {
    let limit = rod.section.and_then(|s| s.max_strain)?;
    let (point, load) = loads
        .iter()
        .enumerate()
        .filter_map(|(i, l)| l.surface_strain.map(|e| (i, l, e)))
        .max_by(|a, b| a.2.total_cmp(&b.2))
        .map(|(i, l, _)| (i, l))?;
    let strain = load.surface_strain?;
    (strain > limit).then_some(StrainExcess {
        point,
        arc_length: load.arc_length,
        strain,
        limit,
    })
}
