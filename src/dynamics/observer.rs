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
//! `-rho A sum_k phi_k (q_k'' + c q_k')`, about the bent shape itself and to all orders in
//! the load ([`LoadCorrection`]): to first order about the straight rod it is `w - w_qs`,
//! and at 0.3 L it follows the rod's frames and lever arms, where `w - w_qs` along the
//! base axes does not. Both vanish at rest, and the filter starts there: from its fixed
//! point for the first sample's load (a run that starts with the rod loaded does not see
//! a transient the rod never had).
//!
//! For a rod that stretches, a third filter of the same form reads the axial base force
//! `F_x` with the rod's lowest [`AXIAL_MODES`] stretch modes ([`axial_modes`]) and one
//! axial tip force `u_x`, its noise [`UNMODELLED_AXIAL`] times the force's: what it does
//! not read as the tip's (the stretch modes' ringing, and the axial share of a bent rod's
//! bending modes) is inertia, which the quasi-static shape took for an axial tip force,
//! and which bends a bent rod. The published correction moves that part of `F_x` to the
//! clamp (a load on the first segment), where it bends nothing. A release from 0.3 L rings
//! the stretch modes (the test rod's first at 79 Hz) and bends the high modes' inertia
//! into `F_x`: this made it 4.5 times closer on the simulator, 5.6 on PyElastica (2.9
//! and 3.2 without it, when the correction was still linearised in the load; 5.2 and 6.7
//! with the slower [`RAMP_RATE`] of now).
//!
//! Each filter's gain is the steady-state one, computed once (nalgebra); a sample costs
//! two small matrix-vector products per filter and two passes over the shape's points,
//! and allocates nothing.

use glam::DVec3;
use nalgebra::{DMatrix, DVector};

use super::{DynamicsError, LoadCorrection};
use crate::modal::{AxialModes, PlaneModes, axial_modes, bending_modes};
use crate::rod::Rod;
use crate::shape::RodShape;
use crate::wrench::BaseWrench;

/// Modes per plane the observer carries (eight: a release excites the higher modes, which
/// a four-mode filter attributes to the lower ones; on the simulator's small release,
/// while tuning on 2026-12-23, four modes gained 6 times and eight 9).
pub const MODES: usize = 8;
/// Stretch modes the observer carries (the moving test rod's are at 79, 237, 395 and
/// 553 Hz).
pub const AXIAL_MODES: usize = 4;
/// The axial base force's noise, in multiples of [`FORCE_NOISE`]. Besides the stretch
/// modes it carries what the bending modes of a bent rod put along its axis, which the
/// filter does not model, and the filter's tip load is what the quasi-static shape keeps
/// of it ([`ModalObserver::update`]). Chosen on the simulator's and PyElastica's motions
/// at 0.3 L (`cargo test --test it dynamics_estimate -- --nocapture`, 2026-12-25, with the
/// tip load's ramp rate at 22): a release from 0.3 L comes 4.1, 4.2, 4.5 and 4.5 times
/// closer with 30, 90, 300 and 1000 (PyElastica's 4.8, 5.15, 5.6 and 5.7), the sine at f1
/// 15.0, 14.5, 11.7 and 5.9 times (the sine at 1.5 f1 6.6, 6.8, 6.7 and 4.3). With the
/// ramp at 19, 200, 300 and 600 give the release 5.15, 5.2 and 5.2, the sine at f1 11.7,
/// 10.2 and 6.9, the sine at 1.5 f1 5.8, 5.6 and 4.5.
const UNMODELLED_AXIAL: f64 = 300.0;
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
/// changing. Chosen again with the correction to all orders in the load (2026-12-25, the
/// same command): the sine at 1.5 f1 and 0.24 L and the release from 0.3 L come 4.6 and
/// 5.8 times closer with 16, 5.3 and 5.4 with 18, 5.6 and 5.2 with 19, 6.0 and 5.0 with
/// 20, 6.7 and 4.5 with 22 (the value before) and 8.4 and 3.4 with 27 (the release from
/// 0.03 L 8.3, 8.2, 7.9, 7.5, 6.5 and 4.3). 19 keeps both over the issue's 5 (on
/// PyElastica's stream 5.65 and 6.7).
const RAMP_RATE: f64 = 19.0;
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

/// The most channels a [`Plane`] reads (the bending plane's force and moment): its
/// innovation is a stack array of this size.
const MAX_CHANNELS: usize = 2;

/// One channel group's filter (a bending plane: the base force and moment, a tip force
/// and moment; or the stretch: the axial base force, an axial tip force) and its tables
/// at the shape's points. With `N` modes and `J` tip-load inputs (as many as measured
/// channels), the state is `(q, q', u, u')`, `dim = 2 N + 2 J`.
#[derive(Clone, Debug)]
struct Plane {
    /// Transition, row-major, `dim x dim`.
    a: Vec<f64>,
    /// Steady-state gain, `dim x J`.
    k: Vec<f64>,
    /// The filter's fixed point for a constant measurement y, `x = S y`: `dim x J`,
    /// `S = (I - (I - K C) A)^-1 K` (the rod at rest under the measured load).
    rest: Vec<f64>,
    /// Measurement rows, `J x dim`.
    c: Vec<f64>,
    /// The measured channels in terms of the static tip load, `y = D u` (`J x J`, lower
    /// triangular: the bending plane's `F = u`, `M = L u + m`).
    direct: Vec<f64>,
    x: Vec<f64>,
    prior: Vec<f64>,
    /// Per point: deflection of each mode, then the residual `r_j` and the static
    /// deflection `w_j` of each input.
    table: Vec<f64>,
    /// Per mode: `omega_k^2`, then its generalized force per unit of each input.
    drive: Vec<f64>,
    /// Per mode, this sample: `q_k'' + c q_k'` from the state.
    accelerations: Vec<f64>,
    /// The static tip load of the measured channels, this sample (`D^-1 y`).
    measured: Vec<f64>,
    inputs: usize,
}

/// What a [`Plane`] is built from: the modes' frequencies, how each input drives them,
/// each channel's share of their inertia, the channels' direct response to the inputs
/// and their noise, each input's rate scale, and the tables at the shape's points.
struct Spec {
    omega: Vec<f64>,
    /// The rod's lowest bending frequency, rad/s (the tip load's rates are its multiples).
    omega_1: f64,
    /// `N x J`: mode k's generalized force per unit input j.
    drive: Vec<f64>,
    /// `J x N`: channel r's inertial share of mode k (`Gamma_k`, `Lambda_k`).
    shares: Vec<f64>,
    direct: Vec<f64>,
    noise: Vec<f64>,
    rates: Vec<f64>,
    /// Per point `i` (of `segments + 1`): each mode's deflection, then each input's static
    /// deflection under its unit.
    at_points: Vec<f64>,
}

impl Spec {
    /// A bending plane's (deflection along z from `bend_y`, along y from `bend_z`).
    fn bending(modes: &PlaneModes, omega_1: f64, segments: usize) -> Self {
        let n = modes.omega.len();
        let tip: Vec<(f64, f64)> = modes.shapes.iter().map(|v| PlaneModes::tip(v)).collect();
        let vectors: Vec<&[f64]> = modes
            .shapes
            .iter()
            .map(|v| v.as_slice())
            .chain([modes.unit_force.as_slice(), &modes.unit_moment])
            .collect();
        let length = modes.length;
        Self {
            omega: modes.omega.clone(),
            omega_1,
            drive: tip.iter().flat_map(|t| [t.0, t.1]).collect(),
            shares: modes.gamma.iter().chain(&modes.lambda).copied().collect(),
            direct: vec![1.0, 0.0, length, 1.0],
            noise: vec![FORCE_NOISE * UNMODELLED_FORCE, FORCE_NOISE * length],
            rates: vec![1.0, MOMENT_ARM * length],
            at_points: points(length, segments, |s| vectors.iter().map(|v| modes.at(v, s).0).collect()),
        }
        .checked(n, 2)
    }

    /// The stretch's (the axial force along base x). Only its tip load is used
    /// ([`ModalObserver::update`]), so it has no tables at the points.
    fn axial(modes: &AxialModes, omega_1: f64) -> Self {
        let n = modes.omega.len();
        Self {
            omega: modes.omega.clone(),
            omega_1,
            drive: modes.shapes.iter().map(|v| v[v.len() - 1]).collect(),
            shares: modes.gamma.clone(),
            direct: vec![1.0],
            noise: vec![FORCE_NOISE * UNMODELLED_AXIAL],
            rates: vec![1.0],
            at_points: Vec::new(),
        }
        .checked(n, 1)
    }

    fn checked(self, n: usize, j: usize) -> Self {
        debug_assert_eq!(self.drive.len(), n * j);
        debug_assert_eq!(self.shares.len(), j * n);
        debug_assert_eq!(self.direct.len(), j * j);
        self
    }
}

/// `values(s)` at the points `s_i = i L / segments`, concatenated.
fn points(length: f64, segments: usize, values: impl Fn(f64) -> Vec<f64>) -> Vec<f64> {
    let segments = segments.max(1);
    (0..=segments)
        .flat_map(|i| values(length * i as f64 / segments as f64))
        .collect()
}

/// How many times its largest correction the filter's bound of the quasi-static error is
/// (`dynamic_error`): measured on the simulator's moving scenes (`tests/it/daemon_dynamics.rs`).
pub const DYNAMIC_ERROR_MARGIN: f64 = 2.0;

/// The modal observer of a rod (see the module's documentation).
#[derive(Clone, Debug)]
pub struct ModalObserver {
    planes: [Plane; 2],
    /// The stretch's filter, for a rod that stretches.
    axial: Option<Plane>,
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
        let modes = |component| bending_modes(rod, rho, component, MODES).ok_or(DynamicsError::NoInertia);
        let bending = [modes(1)?, modes(2)?];
        let plane = |m: &PlaneModes| Plane::new(&Spec::bending(m, m.omega[0], segments), dynamics.damping, period);
        // The stretch, for a rod that stretches, its tip load's rates the slower plane's.
        let omega_1 = bending[0].omega[0].min(bending[1].omega[0]);
        let axial =
            axial_modes(rod, rho, AXIAL_MODES).map(|m| Plane::new(&Spec::axial(&m, omega_1), dynamics.damping, period));
        let points = segments + 1;
        Ok(Self {
            planes: [plane(&bending[0]), plane(&bending[1])],
            axial,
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
        let started = self.started;
        let step = |p: &mut Plane, y: &[f64]| {
            if !started {
                p.rest_at(y);
            }
            p.update(y);
        };
        for (p, (f, m)) in self.planes.iter_mut().zip(measured) {
            step(p, &[f, m]);
        }
        if let Some(p) = &mut self.axial {
            // The stretch: the axial force f_x.
            step(p, &[f.x - weight * gravity.x]);
        }
        self.started = true;
        self.wrench = *wrench;
        self.gravity = gravity;
        self.tabulate();
        // A wrench near f64's range overflows the filter, or makes a correction no rod
        // could have (a thousand lengths, a million radians): the filter starts again from
        // rest instead (never a non-finite shape). The bounds are far from any motion: a
        // release's transient turns a frame's slope correction past a right angle.
        let within = |v: &[DVec3], bound: f64| v.iter().all(|d| d.is_finite() && d.length() <= bound);
        if !(within(&self.offsets, 1e3 * self.length)
            && within(&self.loads, f64::MAX)
            && within(&self.velocities, f64::MAX))
        {
            for p in self.planes.iter_mut().chain(&mut self.axial) {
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
        if let (Some(p), Some(q)) = (&mut self.axial, &other.axial) {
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
    /// moved by what they change, about the shape itself ([`LoadCorrection`]).
    pub fn correct(&self, shape: &mut RodShape, velocities: &mut [DVec3]) -> f64 {
        let count = velocities.len().min(self.points);
        velocities[..count].copy_from_slice(&self.velocities[..count]);
        let weight = self.weight_density * self.gravity;
        self.correction.apply(&self.wrench, weight, &self.loads, shape)
    }

    /// The linear correction, the inertial loads and the velocities at the points from
    /// the state.
    fn tabulate(&mut self) {
        for i in 0..self.points {
            let [(dz, az, vz), (dy, ay, vy)] = [0, 1].map(|p| self.planes[p].at(i));
            self.offsets[i] = DVec3::new(0.0, dy, dz);
            self.loads[i] = -self.density * DVec3::new(0.0, ay, az);
            self.velocities[i] = DVec3::new(0.0, vy, vz);
        }
        if let Some(p) = &self.axial {
            // The axial force the stretch filter does not read as the tip's is the rod's
            // inertia (its stretch modes and, bent, the bending modes' axial share): the
            // quasi-static shape took it as an axial tip load, which bends a bent rod. It
            // is moved to the clamp, where it bends nothing: a load on the first segment.
            let h = self.length / (self.points - 1) as f64;
            self.loads[0].x += p.unexplained() / (0.5 * h);
        }
    }
}

impl Plane {
    fn new(spec: &Spec, damping: f64, period: f64) -> Self {
        let (n, j) = (spec.omega.len(), spec.noise.len());
        assert!(j <= MAX_CHANNELS, "a filter of {j} channels");
        let dim = 2 * n + 2 * j;
        let drive = |k: usize, i: usize| spec.drive[k * j + i];
        // Continuous model.
        let mut ac = DMatrix::<f64>::zeros(dim, dim);
        for i in 0..j {
            // The tip load changes at a rate that is itself a random walk.
            ac[(2 * n + i, 2 * n + j + i)] = 1.0;
        }
        for k in 0..n {
            ac[(k, n + k)] = 1.0;
            ac[(n + k, k)] = -spec.omega[k].powi(2);
            ac[(n + k, n + k)] = -damping;
            for i in 0..j {
                ac[(n + k, 2 * n + i)] = drive(k, i);
            }
        }
        let a = (ac * period).exp();
        // The channels in terms of the state: q'' + c q' = -omega^2 q + drive u.
        let mut c = DMatrix::<f64>::zeros(j, dim);
        for r in 0..j {
            for i in 0..j {
                c[(r, 2 * n + i)] = spec.direct[r * j + i];
            }
            for k in 0..n {
                let share = spec.shares[r * n + k];
                c[(r, k)] += share * spec.omega[k].powi(2);
                for i in 0..j {
                    c[(r, 2 * n + i)] -= share * drive(k, i);
                }
            }
        }
        let noise = DMatrix::from_diagonal(&DVector::from_iterator(j, spec.noise.iter().map(|v| v * v)));
        // The tip load is a random walk (a step, a release) plus an integrated one (a
        // load that keeps changing, a sine): their rates in multiples of omega_1 (the
        // rod's lowest bending mode's: the load's time scale is the motion's).
        let (step, ramp) = (STEP_RATE * spec.omega_1, RAMP_RATE * spec.omega_1);
        let mut q = DMatrix::<f64>::zeros(dim, dim);
        for (i, rate) in spec.rates.iter().enumerate() {
            q[(2 * n + i, 2 * n + i)] = (FORCE_NOISE * rate * step).powi(2) * period;
            q[(2 * n + j + i, 2 * n + j + i)] = (FORCE_NOISE * rate * ramp * ramp).powi(2) * period;
        }
        let k = steady_gain(&a, &c, &q, &noise);
        let identity = DMatrix::<f64>::identity(dim, dim);
        let rest = (&identity - (&identity - &k * &c) * &a)
            .try_inverse()
            .map_or_else(|| DMatrix::zeros(dim, j), |inv| inv * &k);
        // Tables at the points: the modes, each input's residual (the static response of
        // the modes above N: r = w_static - sum_k phi_k drive_k / omega_k^2) and its static
        // deflection.
        let width = n + j;
        let mut table = Vec::with_capacity(spec.at_points.len() / width * (n + 2 * j));
        for point in spec.at_points.chunks_exact(width) {
            let (modes, statics) = point.split_at(n);
            table.extend_from_slice(modes);
            for (i, w) in statics.iter().enumerate() {
                let modal: f64 = (0..n).map(|k| modes[k] * drive(k, i) / spec.omega[k].powi(2)).sum();
                table.push(w - modal);
            }
            table.extend_from_slice(statics);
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
            direct: spec.direct.clone(),
            x: vec![0.0; dim],
            prior: vec![0.0; dim],
            table,
            drive: (0..n)
                .flat_map(|k| std::iter::once(spec.omega[k].powi(2)).chain((0..j).map(move |i| drive(k, i))))
                .collect(),
            accelerations: vec![0.0; n],
            measured: vec![0.0; j],
            inputs: j,
        }
    }

    /// The rod at rest under the measured channels `y`: the filter's fixed point for them.
    fn rest_at(&mut self, y: &[f64]) {
        let j = self.inputs;
        for (r, x) in self.x.iter_mut().enumerate() {
            *x = self.rest[j * r..j * (r + 1)].iter().zip(y).map(|(s, y)| s * y).sum();
        }
    }

    /// Predict and correct with the measured channels `y`.
    fn update(&mut self, y: &[f64]) {
        let (dim, j) = (self.x.len(), self.inputs);
        for r in 0..dim {
            let row = &self.a[r * dim..(r + 1) * dim];
            self.prior[r] = row.iter().zip(&self.x).map(|(a, x)| a * x).sum();
        }
        let mut innovation = [0.0; MAX_CHANNELS];
        for (r, v) in innovation.iter_mut().enumerate().take(j) {
            let row = &self.c[r * dim..(r + 1) * dim];
            *v = y[r] - row.iter().zip(&self.prior).map(|(c, x)| c * x).sum::<f64>();
        }
        for r in 0..dim {
            let gain = &self.k[j * r..j * (r + 1)];
            self.x[r] = self.prior[r] + gain.iter().zip(&innovation).map(|(k, v)| k * v).sum::<f64>();
        }
        // q'' + c q' = -omega^2 q + drive u.
        let n = self.accelerations.len();
        for (k, row) in self.drive.chunks_exact(1 + j).enumerate() {
            let load: f64 = row[1..].iter().zip(&self.x[2 * n..2 * n + j]).map(|(d, u)| d * u).sum();
            self.accelerations[k] = -row[0] * self.x[k] + load;
        }
        // The static tip load the measured channels stand for (D lower triangular).
        for (r, y) in y.iter().enumerate().take(j) {
            let known: f64 = (0..r).map(|i| self.direct[r * j + i] * self.measured[i]).sum();
            self.measured[r] = (y - known) / self.direct[r * j + r];
        }
    }

    /// The measured channel's static tip load less the filter's tip load (a one-channel
    /// filter's).
    fn unexplained(&self) -> f64 {
        let n = self.accelerations.len();
        self.measured[0] - self.x[2 * n]
    }

    /// The linear correction, the modes' `w'' + c w'` and the velocity at point `i`.
    fn at(&self, i: usize) -> (f64, f64, f64) {
        let (n, j) = (self.accelerations.len(), self.inputs);
        let row = &self.table[i * (n + 2 * j)..(i + 1) * (n + 2 * j)];
        let load = &self.x[2 * n..2 * n + j];
        let weights = self.x[..n]
            .iter()
            .chain(load)
            .copied()
            .chain(self.measured.iter().map(|u| -u));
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
        let tip = DVec3::new(0.15, 0.2, -0.3);
        let weight = 0.1 * g;
        let w = BaseWrench {
            force: tip + weight,
            moment: DVec3::X.cross(tip) + 0.5 * DVec3::X.cross(weight),
        };
        for _ in 0..20_000 {
            o.update(&w, g);
        }
        assert!(o.max_correction() < 1e-9, "{}", o.max_correction());
        // Nor does it load the rod: not along it either (the stretch filter's tip force is
        // the measured axial force).
        assert!(o.axial.is_some());
        let largest = o.loads.iter().map(|l| l.length()).fold(0.0, f64::max);
        assert!(largest < 1e-9, "{largest}");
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
