//! The small boundary problem of a tip load: which base wrench does a rod
//! carrying `(f_t, m_t)` at its tip (and maybe its weight) put on its base?
//!
//! The force is known at once, `f_b = f_t + q L`. The moment depends on the
//! shape: `m_b = m_t + p_tip x f_t + ∫ p(s) x q ds` (docs/MODEL.md, frames and signs), and
//! the shape depends on `m_b` through the estimator. Newton's method on the
//! three moment components, the Jacobian by finite differences, warm-started
//! from the previous sample's moment: a few steps per sample.

use glam::{DMat3, DVec3};

use crate::estimator::{EstimateError, Estimator};
use crate::rod::{MAX_ACTUATORS, Rod};
use crate::scheme::Scheme;
use crate::shape::RodShape;
use crate::wrench::BaseWrench;

/// Newton steps per sample once warm.
pub const WARM_STEPS: usize = 4;
/// Newton steps for the first sample (from the straight rod).
pub const COLD_STEPS: usize = 40;
/// Residual (N·m) relative to the load's moment scale under which the solve stops.
pub const TOLERANCE: f64 = 1e-11;

/// Solves tip load -> base wrench, reusing its buffers (no allocation per sample).
#[derive(Clone, Debug)]
pub struct TipLoadSolver {
    estimator: Estimator,
    shape: RodShape,
    probe: RodShape,
    /// Mass per length, kg/m, when the rod has weight.
    density: Option<f64>,
    /// The rod file's gravity, m/s², base frame.
    default_gravity: DVec3,
    /// This sample's weight per length (N/m, base frame).
    weight: Option<DVec3>,
    /// This sample's gravity, m/s², base frame.
    gravity: DVec3,
    length: f64,
    warm: Option<DVec3>,
    residual: f64,
    /// This sample's actuation values (the first `actuators`; none: the passive rod).
    actuation: [f64; MAX_ACTUATORS],
    actuators: usize,
}

impl TipLoadSolver {
    /// A solver for a rod (its weight included if it has one).
    pub fn new(rod: &Rod, scheme: Scheme, segments: usize) -> Result<Self, EstimateError> {
        let estimator = Estimator::new(rod, scheme, segments)?;
        let shape = estimator.new_shape();
        Ok(Self {
            probe: shape.clone(),
            shape,
            estimator,
            density: rod.linear_density(),
            default_gravity: rod.default_gravity(),
            weight: rod.active_gravity(),
            gravity: rod.default_gravity(),
            length: rod.length,
            warm: None,
            residual: 0.0,
            actuation: [0.0; MAX_ACTUATORS],
            actuators: 0,
        })
    }

    /// The shape of the last solved sample (base frame).
    pub fn shape(&self) -> &RodShape {
        &self.shape
    }

    /// The actuation values of the last solve (none for [`TipLoadSolver::solve`] and
    /// [`TipLoadSolver::solve_with_gravity`]: the passive rod).
    pub fn actuation(&self) -> &[f64] {
        &self.actuation[..self.actuators]
    }

    /// The moment residual |r| (N·m) left by the last solve.
    pub fn residual(&self) -> f64 {
        self.residual
    }

    /// The weight's moment about p0 for a shape, trapezoidal over the shape's points.
    fn weight_moment(&self, shape: &RodShape) -> DVec3 {
        let Some(q) = self.weight else {
            return DVec3::ZERO;
        };
        let n = shape.positions.len() - 1;
        let h = self.length / n as f64;
        let mut sum = DVec3::ZERO;
        for (i, p) in shape.positions.iter().enumerate() {
            let w = if i == 0 || i == n { 0.5 } else { 1.0 };
            sum += p.cross(q) * w;
        }
        sum * h
    }

    /// r(m) = m - (m_t + p_tip(m) x f_t + ∫ p x q ds), with the shape left in `out`.
    fn residual_at(
        &mut self,
        f_b: DVec3,
        m: DVec3,
        f_t: DVec3,
        m_t: DVec3,
        into_probe: bool,
    ) -> Result<DVec3, EstimateError> {
        let w = BaseWrench::new(f_b, m);
        let out = if into_probe { &mut self.probe } else { &mut self.shape };
        let gravity = self.density.map(|_| self.weight.map_or(DVec3::ZERO, |_| self.gravity));
        match (gravity, self.actuators) {
            (_, 1..) => {
                let values = self.actuation;
                self.estimator
                    .estimate_actuated(&w, gravity, &values[..self.actuators], out)?
            }
            (Some(g), 0) => self.estimator.estimate_with_gravity(&w, g, out)?,
            (None, 0) => self.estimator.estimate(&w, out)?,
        }
        let shape = if into_probe { &self.probe } else { &self.shape };
        let implied = m_t + shape.tip().cross(f_t) + self.weight_moment(shape);
        Ok(m - implied)
    }

    /// The base wrench of the tip load `(f_t, m_t)` (N, N·m, base frame); the
    /// true shape is then [`TipLoadSolver::shape`].
    pub fn solve(&mut self, f_t: DVec3, m_t: DVec3) -> Result<BaseWrench, EstimateError> {
        self.solve_with_gravity(f_t, m_t, self.default_gravity)
    }

    /// [`TipLoadSolver::solve`] with the rod's weight under `gravity` (m/s², base frame):
    /// a base that turns relative to the world. Without a mass the gravity is ignored.
    pub fn solve_with_gravity(&mut self, f_t: DVec3, m_t: DVec3, gravity: DVec3) -> Result<BaseWrench, EstimateError> {
        self.solve_actuated(f_t, m_t, gravity, &[])
    }

    /// [`TipLoadSolver::solve_with_gravity`] with the rod's actuators at `values` (one per
    /// `[[actuator]]`, file order; none: the passive rod): the sensor carries the external
    /// loads only, the actuation bends the rod between them (docs/MODEL.md, "Tendons and
    /// chambers"), so the tip the load acts at is the actuated rod's.
    pub fn solve_actuated(
        &mut self,
        f_t: DVec3,
        m_t: DVec3,
        gravity: DVec3,
        values: &[f64],
    ) -> Result<BaseWrench, EstimateError> {
        if values.len() > MAX_ACTUATORS {
            return Err(crate::estimator::ActuationError::Count {
                expected: self.estimator.actuators(),
                got: values.len(),
            }
            .into());
        }
        self.actuation[..values.len()].copy_from_slice(values);
        self.actuators = values.len();
        if !gravity.is_finite() {
            return Err(EstimateError::NonFiniteGravity {
                gravity: gravity.to_array(),
            });
        }
        self.gravity = gravity;
        self.weight = self.density.map(|rho| gravity * rho).filter(|q| *q != DVec3::ZERO);
        let f_b = f_t + self.weight.map_or(DVec3::ZERO, |q| q * self.length);
        let scale = 1.0 + m_t.length() + f_t.length() * self.length + f_b.length() * self.length;
        let (mut m, steps) = match self.warm {
            Some(m) => (m, WARM_STEPS),
            None => (m_t + (DVec3::X * self.length).cross(f_t), COLD_STEPS),
        };
        let mut r = self.residual_at(f_b, m, f_t, m_t, false)?;
        for _ in 0..steps {
            if r.length() <= TOLERANCE * scale {
                break;
            }
            let h = 1e-6 * scale;
            let mut cols = [DVec3::ZERO; 3];
            for (j, col) in cols.iter_mut().enumerate() {
                let mut dm = DVec3::ZERO;
                dm[j] = h;
                *col = (self.residual_at(f_b, m + dm, f_t, m_t, true)? - r) / h;
            }
            let jac = DMat3::from_cols(cols[0], cols[1], cols[2]);
            if jac.determinant().abs() < 1e-300 {
                break;
            }
            let step = -(jac.inverse() * r);
            // Backtrack when a full step makes things worse (large loads, cold start).
            let mut t = 1.0;
            loop {
                let trial = m + step * t;
                let rt = self.residual_at(f_b, trial, f_t, m_t, true)?;
                if rt.length() < r.length() || t < 1.0 / 64.0 {
                    m = trial;
                    break;
                }
                t *= 0.5;
            }
            r = self.residual_at(f_b, m, f_t, m_t, false)?;
        }
        self.residual = r.length();
        self.warm = Some(m);
        Ok(BaseWrench::new(f_b, m))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn small_load_matches_the_straight_rod_and_large_load_is_consistent() {
        let rod = Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap();
        let mut s = TipLoadSolver::new(&rod, Scheme::Rk4, 32).unwrap();
        let w = s.solve(DVec3::new(0.0, 1e-6, 0.0), DVec3::ZERO).unwrap();
        assert!((w.moment - DVec3::new(0.0, 0.0, 1e-6)).length() < 1e-12, "{w:?}");
        let f_t = DVec3::new(0.0, 1.5, 0.5);
        let m_t = DVec3::new(0.1, 0.0, 0.2);
        s.solve(f_t, m_t).unwrap();
        let w = s.solve(f_t, m_t).unwrap(); // warm
        let expected = BaseWrench::from_tip_load(f_t, m_t, s.shape().tip());
        assert!((w.moment - expected.moment).length() < 1e-9, "{w:?} vs {expected:?}");
        assert!(s.residual() < 1e-9);
        // A bent rod: the tip has moved off the x-axis.
        assert!(s.shape().tip().y > 0.1);
    }

    #[test]
    fn gravity_per_sample_is_the_rod_rebuilt_under_it() {
        let rod = Rod::uniform(0.5, [1.0, 1.0, 1.0])
            .unwrap()
            .with_gravity(0.3, DVec3::new(0.0, 0.0, -9.81))
            .unwrap();
        let g = DVec3::new(4.0, -3.0, -8.0);
        let mut s = TipLoadSolver::new(&rod, Scheme::Rk4, 32).unwrap();
        let (f_t, m_t) = (DVec3::new(0.0, 0.2, 0.1), DVec3::new(0.0, 0.05, 0.0));
        let a = s.solve_with_gravity(f_t, m_t, g).unwrap();
        let mut rebuilt = TipLoadSolver::new(&rod.under_gravity(g), Scheme::Rk4, 32).unwrap();
        let b = rebuilt.solve(f_t, m_t).unwrap();
        assert!((a.force - b.force).length() < 1e-15 && (a.moment - b.moment).length() < 1e-12);
        assert!((a.force - (f_t + g * 0.3 * 0.5)).length() < 1e-15);
        assert!(s.solve_with_gravity(f_t, m_t, DVec3::NAN).is_err());
    }

    #[test]
    fn weight_alone_loads_the_base_with_its_moment() {
        let rod = Rod::uniform(0.5, [1.0, 1.0, 1.0])
            .unwrap()
            .with_gravity(0.01, DVec3::new(0.0, 0.0, -9.81))
            .unwrap();
        let mut s = TipLoadSolver::new(&rod, Scheme::Rk4, 64).unwrap();
        let w = s.solve(DVec3::ZERO, DVec3::ZERO).unwrap();
        let q = 0.01 * 9.81;
        assert!((w.force.z + q * 0.5).abs() < 1e-12);
        // Nearly straight: m ≈ ∫ s x̂ × (0, 0, -q) ds = (0, q L²/2, 0).
        assert!((w.moment.y - q * 0.125).abs() < 1e-3 * q, "{w:?}");
        assert!(s.residual() < 1e-9);
    }
}
