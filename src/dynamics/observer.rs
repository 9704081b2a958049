//! The moving shape from the base wrench (`run --dynamics`; docs/MODEL.md, "Moving
//! rods"): a Kalman filter on the rod's lowest bending modes, fed by the measured base
//! wrench, gives the inertial part of the deflection that the quasi-static shape puts
//! in the wrong place; the published shape is the quasi-static one corrected by it.
//!
//! Per bending plane (deflection `w` along base z, from `bend_y`; along base y, from
//! `bend_z`) the linear clamped-free rod (Timoshenko's, with the moving rod's shear and
//! rotary inertia: [`bending_modes`]), `N` mass-normalised modes `phi_k`, a uniform
//! damping rate `c`, an unknown tip force `u` and tip moment `m` (each a random walk plus
//! an integrated random walk, the moment's rates the force's times [`MOMENT_ARM`] L; the
//! base force measured [`UNMODELLED_FORCE`] times as noisily as the moment per length):
//!
//! ```text
//! q_k'' + c q_k' + omega_k^2 q_k = phi_k(L) u + phi_k'(L) m
//! F = u - sum_k Gamma_k (q_k'' + c q_k')          base force (weight taken off)
//! M = L u + m - sum_k Lambda_k (q_k'' + c q_k')   base moment, same plane
//! ```
//!
//! (`Gamma_k`, `Lambda_k`: the mode's mass times 1 and times s, plus its rotary
//! inertia.) The rod's deflection is `w = sum_k q_k phi_k + u r_F + m r_M` (the modes'
//! and, for the modes above `N`, the static response: `r = w_static - sum_k phi_k
//! phi_k(L) / omega_k^2`); the quasi-static
//! estimate's is `w_qs = F w_F + (M - L F) w_M` (`w_F`, `w_M`: static deflections under a
//! unit tip force and moment). Their difference `w - w_qs`, linear about the straight
//! rod, is the size the bound `dynamic_error` is made of. The published shape is the
//! quasi-static one moved by the modes' inertial and damping loads
//! `-rho A sum_k phi_k (q_k'' + c q_k')`, linearised about the bent shape itself
//! ([`LoadCorrection`]): about the straight rod it is `w - w_qs`, and at 0.3 L it follows
//! the rod's frames and lever arms, where `w - w_qs` along the base axes does not. Both
//! vanish at rest, and the filter starts there: from its fixed point for the first
//! sample's load (a run that starts with the rod loaded does not see a transient the rod
//! never had). The filter's gain is the steady-state one, computed once (nalgebra); a
//! sample costs two small matrix-vector products per plane and two passes over the
//! shape's points, and allocates nothing.

use glam::DVec3;
use nalgebra::{DMatrix, DVector};

use super::{DynamicsError, LoadCorrection};
use crate::modal::{PlaneModes, bending_modes};
use crate::rod::Rod;
use crate::shape::RodShape;
use crate::wrench::BaseWrench;

/// Modes per plane the observer carries (eight: a release excites the higher modes, which
/// a four-mode filter attributes to the lower ones; on the simulator's small release,
/// while tuning on 2026-12-23, four modes gained 6 times and eight 9).
pub const MODES: usize = 8;
/// Base-force noise the filter assumes, N (a 6-axis sensor's resolution order).
const FORCE_NOISE: f64 = 1e-3;
/// How fast the filter lets the tip load step, in multiples of omega_1. This and the
/// next three were chosen together on the simulator's sines at f1 and 1.5 f1 and its
/// releases, at 0.03 and 0.3 L (`cargo test --test it dynamics_estimate -- --nocapture`,
/// 2026-12-24, with the Euler-Bernoulli modes of then; the grid: docs/MODEL.md, "A release
/// is what is left"). Each number below is the ratio "times closer than the quasi-static
/// estimate" with that one constant changed: with 3 a release gains 5.6 and 2.7 times
/// (0.03 and 0.3 L) against 6.0 and 2.8 (6.5 and 2.9 with the Timoshenko modes).
const STEP_RATE: f64 = 10.0;
/// How fast the tip load's rate of change may change, in multiples of omega_1: a fast
/// ramp follows the sines and reads more of a release's ringing as a tip load that keeps
/// changing. With 30 the sine at 1.5 f1 and 0.24 L gains 8.1 times (6.1 with 22), a
/// release from 0.03 L 3.5 (6.0); with 15 that release 7.8 but that sine 4.0.
const RAMP_RATE: f64 = 22.0;
/// The tip moment's rates are the force's times this many lengths: the loads that change
/// fast are expected near the tip (a force within a fifth of L of it; a payload, a
/// contact at the tip). The base wrench alone cannot tell a tip load from the modes'
/// inertial loads (a tip force and moment explain any base force and moment), so this
/// prior is part of what splits them: with the moment as free as the force (1 L) a
/// release gains 3.4 and 2.1 times (0.03 and 0.3 L); with 0.1 L the sine at 1.5 f1 and
/// 0.24 L 4.6.
const MOMENT_ARM: f64 = 0.2;
/// The base force's noise is this many times the base moment's per length. What the
/// filter cannot explain is mostly the ringing of the modes above its [`MODES`], and that
/// rings in the base force, not in the moment: a mode's moment arm `Lambda_k / Gamma_k`
/// falls from 0.73 L (mode 1) to 0.04 L (mode 9) and on. After a release those modes
/// carry a base force of the release's order for seconds (damped at the rate of mode 1)
/// while they hardly move the tip; with 1 the filter reads more of it as a tip load that
/// jumps from sample to sample (a release gains 4.1 and 2.5 times, against 6.0 and 2.8).
const UNMODELLED_FORCE: f64 = 3.0;

/// One bending plane's filter and its tables at the shape's points.
#[derive(Clone, Debug)]
struct Plane {
    /// Transition, row-major, `dim x dim` (`dim = 2 N + 4`: q, q', u, m, u', m').
    a: Vec<f64>,
    /// Steady-state gain, `dim x 2`.
    k: Vec<f64>,
    /// The filter's fixed point for a constant measurement y, `x = S y`: `dim x 2`,
    /// `S = (I - (I - K C) A)^-1 K` (the rod at rest under the measured load).
    rest: Vec<f64>,
    /// Measurement rows (F, M), `2 x dim`.
    c: Vec<f64>,
    x: Vec<f64>,
    prior: Vec<f64>,
    /// Per point: deflection of each mode, then of r_F, r_M, w_F, w_M.
    table: Vec<f64>,
    /// Per mode: `omega_k^2`, `phi_k(L)`, `phi_k'(L)` (its acceleration-load from the state).
    drive: Vec<[f64; 3]>,
    /// Per mode, this sample: `q_k'' + c q_k'` from the state.
    accelerations: Vec<f64>,
    length: f64,
}

/// How many times its largest correction the filter's bound of the quasi-static error is
/// (`dynamic_error`): measured on the simulator's moving scenes (`tests/it/daemon_dynamics.rs`).
pub const DYNAMIC_ERROR_MARGIN: f64 = 2.0;

/// The modal observer of a rod (see the module's documentation).
#[derive(Clone, Debug)]
pub struct ModalObserver {
    planes: [Plane; 2],
    points: usize,
    /// Mass per length of the weight the quasi-static estimate models, kg/m.
    weight_density: f64,
    /// Mass per length of the moving rod, kg/m.
    density: f64,
    length: f64,
    /// The shape's change under the inertial loads.
    correction: LoadCorrection,
    /// The linear correction at each point (base frame: the size `dynamic_error` is
    /// made of), the inertial and damping load per length the filter sees there
    /// (`-rho A (w'' + c w')`, base frame), the points' velocities.
    offsets: Vec<DVec3>,
    loads: Vec<DVec3>,
    velocities: Vec<DVec3>,
    /// The sample's measured base wrench and the gravity it was measured under.
    wrench: BaseWrench,
    gravity: DVec3,
    /// False until the first sample (and after a restart): the filter then starts from the
    /// rod at rest under that sample's load, not from the straight rod.
    started: bool,
}

impl ModalObserver {
    /// The observer of a rod with `[dynamics]` for shapes of `segments` segments and a
    /// sensor sampled every `period` seconds.
    pub fn new(rod: &Rod, segments: usize, period: f64) -> Result<Self, DynamicsError> {
        let dynamics = rod.dynamics().ok_or(DynamicsError::NoDynamics)?;
        let rho = rod.moving_density().ok_or(DynamicsError::NoInertia)?;
        // The weight the quasi-static estimate models (none without [gravity]).
        let weight_density = rod.linear_density().unwrap_or(0.0);
        if !(period.is_finite() && period > 0.0) {
            return Err(DynamicsError::Step {
                dt: period,
                limit: f64::INFINITY,
            });
        }
        let plane = |component| {
            let modes = bending_modes(rod, rho, component, MODES).ok_or(DynamicsError::NoInertia)?;
            Ok(Plane::new(&modes, dynamics.damping, period, segments))
        };
        let points = segments + 1;
        Ok(Self {
            planes: [plane(1)?, plane(2)?],
            points,
            weight_density,
            density: rho,
            length: rod.length,
            correction: LoadCorrection::new(rod, segments),
            offsets: vec![DVec3::ZERO; points],
            loads: vec![DVec3::ZERO; points],
            velocities: vec![DVec3::ZERO; points],
            wrench: BaseWrench::default(),
            gravity: DVec3::ZERO,
            started: false,
        })
    }

    /// Takes one sample: the measured base wrench and the gravity it was measured
    /// under (base frame; the weight of the straight rod, as the quasi-static estimate
    /// models it from `[gravity]`, is taken off).
    pub fn update(&mut self, wrench: &BaseWrench, gravity: DVec3) {
        let (f, m) = (wrench.force, wrench.moment);
        let weight = self.weight_density * self.length;
        let lever = 0.5 * weight * self.length;
        // Plane 0: deflection along z (force f_z, moment -m_y); plane 1: along y (f_y, m_z).
        let measured = [
            (f.z - weight * gravity.z, -m.y - lever * gravity.z),
            (f.y - weight * gravity.y, m.z - lever * gravity.y),
        ];
        for (p, y) in self.planes.iter_mut().zip(measured) {
            if !self.started {
                p.rest_at(y);
            }
            p.update(y);
        }
        self.started = true;
        self.wrench = *wrench;
        self.gravity = gravity;
        self.tabulate(measured);
        // A wrench near f64's range overflows the filter, or makes a correction no rod
        // could have (a thousand lengths, a million radians): the filter starts again from
        // rest instead (never a non-finite shape). The bounds are far from any motion: a
        // release's transient turns a frame's slope correction past a right angle.
        let within = |v: &[DVec3], bound: f64| v.iter().all(|d| d.is_finite() && d.length() <= bound);
        if !(within(&self.offsets, 1e3 * self.length)
            && within(&self.loads, f64::MAX)
            && within(&self.velocities, f64::MAX))
        {
            for p in &mut self.planes {
                p.x.fill(0.0);
                p.accelerations.fill(0.0);
            }
            self.started = false;
            self.offsets.fill(DVec3::ZERO);
            self.loads.fill(DVec3::ZERO);
            self.velocities.fill(DVec3::ZERO);
        }
    }

    /// Takes the filter's state from another observer of the same rod (one for shapes of
    /// another number of points), without allocating.
    pub fn take_state(&mut self, other: &ModalObserver) {
        for (p, q) in self.planes.iter_mut().zip(&other.planes) {
            p.x.copy_from_slice(&q.x);
        }
        self.started = other.started;
    }

    /// The largest linear correction `w - w_qs` along the rod now, m (what
    /// [`ModalObserver::dynamic_error`] is made of; the published correction is
    /// [`ModalObserver::correct`]'s).
    pub fn max_correction(&self) -> f64 {
        self.offsets.iter().map(|d| d.length()).fold(0.0, f64::max)
    }

    /// A bound of the quasi-static shape's error now, m: [`DYNAMIC_ERROR_MARGIN`] times the
    /// largest correction (the filter's own error is up to about half of it after a
    /// release, docs/MODEL.md "Moving rods").
    pub fn dynamic_error(&self) -> f64 {
        DYNAMIC_ERROR_MARGIN * self.max_correction()
    }

    /// Corrects a quasi-static shape into the moving rod's and writes the points'
    /// velocities (m/s, base frame); returns the largest displacement of a point, m.
    ///
    /// The shape is the equilibrium under the measured base wrench (and the weight the
    /// estimate models). The moving rod carries, besides, the inertial and damping loads
    /// the filter sees, `-rho A (w'' + c w')` per length along the rod: the shape is
    /// moved by what they change, linearised about the shape itself
    /// ([`LoadCorrection`]).
    pub fn correct(&self, shape: &mut RodShape, velocities: &mut [DVec3]) -> f64 {
        let count = velocities.len().min(self.points);
        velocities[..count].copy_from_slice(&self.velocities[..count]);
        let weight = self.weight_density * self.gravity;
        self.correction.apply(&self.wrench, weight, &self.loads, shape)
    }

    /// The linear correction, the inertial loads and the velocities at the points from
    /// the state.
    fn tabulate(&mut self, measured: [(f64, f64); 2]) {
        for i in 0..self.points {
            let (mut d, mut a, mut v) = ([0.0; 2], [0.0; 2], [0.0; 2]);
            for (p, plane) in self.planes.iter().enumerate() {
                (d[p], a[p], v[p]) = plane.at(i, measured[p]);
            }
            self.offsets[i] = DVec3::new(0.0, d[1], d[0]);
            self.loads[i] = -self.density * DVec3::new(0.0, a[1], a[0]);
            self.velocities[i] = DVec3::new(0.0, v[1], v[0]);
        }
    }
}

impl Plane {
    fn new(modes: &PlaneModes, damping: f64, period: f64, segments: usize) -> Self {
        let n = modes.omega.len();
        let dim = 2 * n + 4;
        let length = modes.length;
        let tip: Vec<(f64, f64)> = modes.shapes.iter().map(|v| PlaneModes::tip(v)).collect();
        // Continuous model.
        let mut ac = DMatrix::<f64>::zeros(dim, dim);
        // The tip load changes at a rate that is itself a random walk.
        ac[(2 * n, 2 * n + 2)] = 1.0;
        ac[(2 * n + 1, 2 * n + 3)] = 1.0;
        for k in 0..n {
            ac[(k, n + k)] = 1.0;
            ac[(n + k, k)] = -modes.omega[k].powi(2);
            ac[(n + k, n + k)] = -damping;
            ac[(n + k, 2 * n)] = tip[k].0;
            ac[(n + k, 2 * n + 1)] = tip[k].1;
        }
        let a = (ac * period).exp();
        // F and M in terms of the state: q'' + c q' = -omega^2 q + phi(L) u + phi'(L) m.
        let mut c = DMatrix::<f64>::zeros(2, dim);
        c[(0, 2 * n)] = 1.0;
        c[(1, 2 * n)] = length;
        c[(1, 2 * n + 1)] = 1.0;
        for k in 0..n {
            let w2 = modes.omega[k].powi(2);
            for (row, share) in [(0, modes.gamma[k]), (1, modes.lambda[k])] {
                c[(row, k)] += share * w2;
                c[(row, 2 * n)] -= share * tip[k].0;
                c[(row, 2 * n + 1)] -= share * tip[k].1;
            }
        }
        let noise = DMatrix::from_diagonal(&DVector::from_vec(vec![
            (FORCE_NOISE * UNMODELLED_FORCE).powi(2),
            (FORCE_NOISE * length).powi(2),
        ]));
        // The tip load is a random walk (a step, a release) plus an integrated one (a
        // load that keeps changing, a sine): their rates in multiples of omega_1.
        let (step, ramp) = (STEP_RATE * modes.omega[0], RAMP_RATE * modes.omega[0]);
        let mut q = DMatrix::<f64>::zeros(dim, dim);
        q[(2 * n, 2 * n)] = (FORCE_NOISE * step).powi(2) * period;
        let arm = MOMENT_ARM * length;
        q[(2 * n + 1, 2 * n + 1)] = (FORCE_NOISE * arm * step).powi(2) * period;
        q[(2 * n + 2, 2 * n + 2)] = (FORCE_NOISE * ramp * ramp).powi(2) * period;
        q[(2 * n + 3, 2 * n + 3)] = (FORCE_NOISE * arm * ramp * ramp).powi(2) * period;
        let k = steady_gain(&a, &c, &q, &noise);
        let identity = DMatrix::<f64>::identity(dim, dim);
        let rest = (&identity - (&identity - &k * &c) * &a)
            .try_inverse()
            .map_or_else(|| DMatrix::zeros(dim, 2), |inv| inv * &k);
        // Tables at the points s_i = i L / segments.
        let residual = |unit: &[f64], which: usize| -> Vec<f64> {
            let mut r = unit.to_vec();
            for (kk, shape) in modes.shapes.iter().enumerate() {
                let input = if which == 0 { tip[kk].0 } else { tip[kk].1 };
                let scale = input / modes.omega[kk].powi(2);
                for (ri, si) in r.iter_mut().zip(shape) {
                    *ri -= scale * si;
                }
            }
            r
        };
        let (r_f, r_m) = (residual(&modes.unit_force, 0), residual(&modes.unit_moment, 1));
        let vectors: Vec<&[f64]> = modes
            .shapes
            .iter()
            .map(|v| v.as_slice())
            .chain([r_f.as_slice(), r_m.as_slice(), &modes.unit_force, &modes.unit_moment])
            .collect();
        let mut table = Vec::with_capacity((segments + 1) * vectors.len());
        for i in 0..=segments {
            let s = length * i as f64 / segments as f64;
            for v in &vectors {
                table.push(modes.at(v, s).0);
            }
        }
        let flat = |m: &DMatrix<f64>| {
            (0..m.nrows())
                .flat_map(|r| (0..m.ncols()).map(move |col| m[(r, col)]))
                .collect()
        };
        Self {
            a: flat(&a),
            k: flat(&k),
            rest: flat(&rest),
            c: flat(&c),
            x: vec![0.0; dim],
            prior: vec![0.0; dim],
            table,
            drive: (0..n).map(|k| [modes.omega[k].powi(2), tip[k].0, tip[k].1]).collect(),
            accelerations: vec![0.0; n],
            length,
        }
    }

    /// The rod at rest under the measured (F, M): the filter's fixed point for it.
    fn rest_at(&mut self, (f, m): (f64, f64)) {
        for (r, x) in self.x.iter_mut().enumerate() {
            *x = self.rest[2 * r] * f + self.rest[2 * r + 1] * m;
        }
    }

    /// Predict and correct with the measured (F, M).
    fn update(&mut self, (f, m): (f64, f64)) {
        let dim = self.x.len();
        for r in 0..dim {
            let row = &self.a[r * dim..(r + 1) * dim];
            self.prior[r] = row.iter().zip(&self.x).map(|(a, x)| a * x).sum();
        }
        let predict = |row: &[f64]| -> f64 { row.iter().zip(&self.prior).map(|(c, x)| c * x).sum() };
        let innovation = [f - predict(&self.c[..dim]), m - predict(&self.c[dim..])];
        for r in 0..dim {
            self.x[r] = self.prior[r] + self.k[2 * r] * innovation[0] + self.k[2 * r + 1] * innovation[1];
        }
        // q'' + c q' = -omega^2 q + phi(L) u + phi'(L) m.
        let n = self.drive.len();
        let (u, m) = (self.x[2 * n], self.x[2 * n + 1]);
        for (k, [w2, tip, slope]) in self.drive.iter().enumerate() {
            self.accelerations[k] = -w2 * self.x[k] + tip * u + slope * m;
        }
    }

    /// The linear correction, the modes' `w'' + c w'` and the velocity at point `i`, the
    /// plane's measured (F, M).
    fn at(&self, i: usize, (f, m): (f64, f64)) -> (f64, f64, f64) {
        let n = (self.x.len() - 4) / 2;
        let row = &self.table[i * (n + 4)..(i + 1) * (n + 4)];
        let (u, tip_moment) = (self.x[2 * n], self.x[2 * n + 1]);
        let weights = (0..n)
            .map(|k| self.x[k])
            .chain([u, tip_moment, -f, -(m - self.length * f)]);
        let d = weights.zip(row).map(|(wgt, w)| wgt * w).sum();
        let a = (0..n).map(|k| self.accelerations[k] * row[k]).sum();
        let v = (0..n).map(|k| self.x[n + k] * row[k]).sum();
        (d, a, v)
    }
}

/// The steady-state Kalman gain of `x' = A x + w`, `y = C x + v` (covariances Q, R), by
/// iterating the Riccati recursion to its fixed point.
fn steady_gain(a: &DMatrix<f64>, c: &DMatrix<f64>, q: &DMatrix<f64>, r: &DMatrix<f64>) -> DMatrix<f64> {
    let dim = a.nrows();
    let mut p = DMatrix::<f64>::identity(dim, dim) * 1e-6;
    let mut gain = DMatrix::<f64>::zeros(dim, c.nrows());
    for _ in 0..200_000 {
        let prior = a * &p * a.transpose() + q;
        let s = c * &prior * c.transpose() + r;
        let Some(s_inv) = s.try_inverse() else { break };
        let next_gain = &prior * c.transpose() * s_inv;
        let next = (DMatrix::identity(dim, dim) - &next_gain * c) * &prior;
        let p_sym = (&next + next.transpose()) * 0.5;
        let change = (&next_gain - &gain).abs().max();
        gain = next_gain;
        p = p_sym;
        if change < 1e-13 * (1.0 + gain.abs().max()) {
            break;
        }
    }
    gain
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::Rng;

    fn rod() -> Rod {
        Rod::from_toml_str(
            "length = 1.0\n[stiffness]\ntwist = 0.7\nbend_y = 1.0\nbend_z = 2.0\n[section]\nradius = 0.02\n\
             [gravity]\nlinear_density = 0.1\n[dynamics]\ndamping = 1.1\n",
        )
        .unwrap()
    }

    #[test]
    fn at_rest_it_corrects_nothing() {
        let mut o = ModalObserver::new(&rod(), 16, 1e-3).unwrap();
        // A constant tip load and the weight: the filter settles on the static rod.
        let g = DVec3::new(0.0, 0.0, -9.81);
        let tip = DVec3::new(0.0, 0.2, -0.3);
        let weight = 0.1 * g;
        let w = BaseWrench {
            force: tip + weight,
            moment: DVec3::X.cross(tip) + 0.5 * DVec3::X.cross(weight),
        };
        for _ in 0..20_000 {
            o.update(&w, g);
        }
        assert!(o.max_correction() < 1e-9, "{}", o.max_correction());
    }

    #[test]
    fn no_finite_wrench_stream_moves_a_shape_to_a_non_finite_one() {
        let mut o = ModalObserver::new(&rod(), 8, 1e-3).unwrap();
        let mut rng = Rng::new(7);
        let mut velocities = vec![DVec3::ZERO; 9];
        for k in 0..20_000 {
            // Ordinary wrenches, jumps, and now and then one near f64's range.
            let scale = if k % 997 == 0 {
                1e300
            } else {
                10f64.powf(rng.between(-3.0, 3.0))
            };
            let mut v = || DVec3::new(rng.normal(), rng.normal(), rng.normal()) * scale;
            let w = BaseWrench {
                force: v(),
                moment: v(),
            };
            let mut shape = RodShape::new(8, 1.0);
            o.update(&w, DVec3::new(0.0, 0.0, -9.81));
            o.correct(&mut shape, &mut velocities);
            assert!(
                shape.is_finite() && velocities.iter().all(|v| v.is_finite()),
                "sample {k}"
            );
        }
    }
}
