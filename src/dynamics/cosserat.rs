//! The discrete Cosserat rod and its position Verlet step (docs/MODEL.md, "Moving rods").
//!
//! State: node positions `x_i` and velocities `v_i` (base frame), element frames `q_j`
//! (unit quaternions, material to base: the columns of their matrix are the element's
//! x (tangent), y and z axes) and angular velocities `w_j` in the element's own axes.
//! Per element: shear and stretch strain `sigma_j = q_j^T (x_{j+1} - x_j) / l^_j - e_x`,
//! stress `n_j = S_j sigma_j` (material), the force `q_j n_j / e_j` on its two nodes
//! (`e_j` its dilatation). Per Voronoi region `k` between elements `k - 1` and `k`:
//! curvature `kappa_k = log(q_{k-1}^-1 q_k) / D^_k`, couple `tau_k = B_k (kappa_k - kappa^_k)`.
//! The torque on element `j` (its axes):
//!
//! ```text
//! T_j = tau_{j+1} / eps_{j+1}^3 - tau_j / eps_j^3                      bending and twist
//!     + (D^_{j+1} kappa_{j+1} x tau_{j+1} / eps_{j+1}^3 + D^_j kappa_j x tau_j / eps_j^3) / 2
//!     + l^_j (q_j^T t_j) x n_j                                          shear couple
//!     + (J_j w_j / e_j) x w_j + (J_j w_j / e_j) de_j/dt / e_j          transport, dilatation
//! ```
//!
//! and `m_i dv_i/dt = F_i`, `J_j dw_j/dt = e_j T_j`.
//!
//! The clamp: the base node is held, and region 0, of rest length `h / 2`, joins the
//! base frame (element "-1", held) to element 0, so that the rod bends from the base
//! point itself. (PyElastica's `OneEndFixedBC` holds element 0's frame instead: its rod
//! then bends only from the first element's far node, a clamp half an element out and
//! a first-order error, 2.5% in the first frequency with 40 elements; this one converges
//! at second order, tests below.)

use glam::{DMat3, DQuat, DVec3};

use super::DynamicsError;
use crate::rod::Rod;
use crate::shape::RodShape;
use crate::wrench::BaseWrench;

/// Fewest elements a rod is cut into (three Voronoi regions).
pub const MIN_ELEMENTS: usize = 4;

/// Shear correction of a solid circular section, as PyElastica takes it.
const SHEAR_CORRECTION: f64 = 27.0 / 28.0;
/// Poisson's ratio of the section when stretch and shear come from its radius (an
/// incompressible soft material, PyElastica's default).
const POISSON: f64 = 0.5;
/// Fraction of the stability limit `2 / omega_max` that [`CosseratRod::max_step`] gives.
const STEP_SAFETY: f64 = 0.5;

/// The external loads during a step, base frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Loads {
    /// Force at the tip node, N.
    pub tip_force: DVec3,
    /// Moment on the last element, N·m.
    pub tip_moment: DVec3,
    /// Gravity (or the apparent gravity `g - a` of a translating base), m/s².
    pub gravity: DVec3,
}

/// A clamped-free discrete Cosserat rod (Gazzola et al. 2018), stepped in time.
#[derive(Clone, Debug)]
pub struct CosseratRod {
    n: usize,
    damping: f64,
    // State.
    x: Vec<DVec3>,
    v: Vec<DVec3>,
    q: Vec<DQuat>,
    w: Vec<DVec3>,
    time: f64,
    // Constants.
    mass: Vec<f64>,
    inertia: Vec<DVec3>,
    rest_length: Vec<f64>,
    rest_voronoi: Vec<f64>,
    shear: Vec<DVec3>,
    bend: Vec<DVec3>,
    rest_kappa: Vec<DVec3>,
    max_step: f64,
    // Scratch, rewritten by every force evaluation.
    force: Vec<DVec3>,
    torque: Vec<DVec3>,
    stress: Vec<DVec3>,
    element_force: Vec<DVec3>,
    dilatation: Vec<f64>,
    couple: Vec<DVec3>,
    spin_couple: Vec<DVec3>,
    kappa: Vec<DVec3>,
}

impl CosseratRod {
    /// The rod of a rod file with a `[dynamics]` table, cut into `elements` equal
    /// elements, straight along the base x-axis and at rest. Stretch and shear take
    /// the file's `stretch`, `shear_y`, `shear_z` where given, else those of a solid
    /// circular section of `[section] radius` with the file's bending stiffness
    /// (Poisson's ratio 1/2, shear correction 27/28, as PyElastica).
    pub fn new(rod: &Rod, elements: usize) -> Result<Self, DynamicsError> {
        let dynamics = rod.dynamics().ok_or(DynamicsError::NoDynamics)?;
        if elements < MIN_ELEMENTS {
            return Err(DynamicsError::TooFewElements(elements));
        }
        let rho = rod.moving_density().ok_or(DynamicsError::NoInertia)?;
        let inertia_per_length = rod.rotary_inertia().ok_or(DynamicsError::NoInertia)?;
        let n = elements;
        let h = rod.length / n as f64;
        let centre = |j: usize| (j as f64 + 0.5) * h;
        let extension = |s: f64| extension_stiffness(rod, s);
        let mut shear = Vec::with_capacity(n);
        for j in 0..n {
            shear.push(extension(centre(j)).ok_or(DynamicsError::NoExtension)?);
        }
        let rest_length = vec![h; n];
        // Region 0 spans [0, h/2] (the clamp to element 0's centre), region k >= 1
        // [(k - 1/2) h, (k + 1/2) h]; the bending stiffness of a region is its half
        // elements' average, its intrinsic strain that at its middle.
        let mut rest_voronoi = vec![h; n];
        rest_voronoi[0] = 0.5 * h;
        let bend: Vec<DVec3> = (0..n)
            .map(|k| match k {
                0 => rod.stiffness_at(centre(0)),
                k => 0.5 * (rod.stiffness_at(centre(k - 1)) + rod.stiffness_at(centre(k))),
            })
            .collect();
        let rest_kappa = (0..n)
            .map(|k| rod.intrinsic_at(if k == 0 { 0.25 * h } else { k as f64 * h }))
            .collect();
        let mut mass = vec![0.0; n + 1];
        for j in 0..n {
            mass[j] += 0.5 * rho * h;
            mass[j + 1] += 0.5 * rho * h;
        }
        let inertia = vec![inertia_per_length * h; n];
        let max_step = stability_step(rho, inertia_per_length, &shear, &bend, h);
        Ok(Self {
            n,
            damping: dynamics.damping,
            x: (0..=n).map(|i| DVec3::X * (i as f64 * h)).collect(),
            v: vec![DVec3::ZERO; n + 1],
            q: vec![DQuat::IDENTITY; n],
            w: vec![DVec3::ZERO; n],
            time: 0.0,
            mass,
            inertia,
            rest_length,
            rest_voronoi,
            shear,
            bend,
            rest_kappa,
            max_step,
            force: vec![DVec3::ZERO; n + 1],
            torque: vec![DVec3::ZERO; n],
            stress: vec![DVec3::ZERO; n],
            element_force: vec![DVec3::ZERO; n],
            dilatation: vec![1.0; n],
            couple: vec![DVec3::ZERO; n],
            spin_couple: vec![DVec3::ZERO; n],
            kappa: vec![DVec3::ZERO; n],
        })
    }

    /// Number of elements.
    pub fn elements(&self) -> usize {
        self.n
    }

    /// The largest stable time step, s: half the position Verlet limit `2 / omega_max`
    /// of the rod's fastest element-scale wave (axial, shear, bending or twist).
    pub fn max_step(&self) -> f64 {
        self.max_step
    }

    /// The damping rate, 1/s.
    pub fn damping(&self) -> f64 {
        self.damping
    }

    /// Replaces the damping rate (1/s, finite, >= 0), e.g. to settle faster.
    pub fn set_damping(&mut self, damping: f64) {
        debug_assert!(damping.is_finite() && damping >= 0.0);
        self.damping = damping;
    }

    /// Time stepped so far, s.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Node positions, base frame, m.
    pub fn positions(&self) -> &[DVec3] {
        &self.x
    }

    /// Node velocities, base frame, m/s.
    pub fn velocities(&self) -> &[DVec3] {
        &self.v
    }

    /// The tip node's position, m.
    pub fn tip(&self) -> DVec3 {
        self.x[self.n]
    }

    /// One position Verlet step of `dt` seconds (`dt <= max_step()`), the loads those
    /// at the step's midpoint: half a drift, the forces, a kick with exact damping, half
    /// a drift. Allocates nothing.
    pub fn step(&mut self, dt: f64, loads: &Loads) {
        self.drift(0.5 * dt);
        self.evaluate(loads);
        let decay = (-self.damping * dt).exp();
        for i in 1..=self.n {
            self.v[i] = (self.v[i] + dt * self.force[i] / self.mass[i]) * decay;
        }
        for j in 0..self.n {
            let alpha = self.dilatation[j] * self.torque[j] / self.inertia[j];
            self.w[j] = (self.w[j] + dt * alpha) * decay;
        }
        self.drift(0.5 * dt);
        self.time += dt;
    }

    /// Steps to `until` (s) in equal steps no longer than [`Self::max_step`], the loads
    /// at each step's midpoint from `loads(t)`. Returns the number of steps.
    pub fn advance(&mut self, until: f64, mut loads: impl FnMut(f64) -> Loads) -> usize {
        let span = until - self.time;
        if span.is_nan() || span <= 0.0 {
            return 0;
        }
        let steps = (span / self.max_step).ceil() as usize;
        let dt = span / steps as f64;
        let start = self.time;
        for k in 0..steps {
            let l = loads(start + (k as f64 + 0.5) * dt);
            self.step(dt, &l);
        }
        self.time = until;
        steps
    }

    /// Settles the rod at rest under constant loads: `duration` seconds of steps with
    /// the damping rate `damping` (then the rod's own rate again), the velocities then
    /// zeroed. The clock does not move: the rod starts its program from this state.
    pub fn settle(&mut self, loads: &Loads, damping: f64, duration: f64) {
        let own = self.damping;
        let start = self.time;
        self.damping = damping;
        self.advance(start + duration, |_| *loads);
        self.damping = own;
        self.time = start;
        self.v.fill(DVec3::ZERO);
        self.w.fill(DVec3::ZERO);
    }

    /// The wrench the rod puts on its clamp now, under `loads` (base frame, moment
    /// about the base point): the force holding the base node, and region 0's couple
    /// on the base frame (the clamp is its left element).
    pub fn base_wrench(&mut self, loads: &Loads) -> BaseWrench {
        self.evaluate(loads);
        BaseWrench {
            force: self.element_force[0] + self.mass[0] * loads.gravity,
            moment: self.couple[0] + 0.5 * self.spin_couple[0],
        }
    }

    /// The shape now as a [`RodShape`] of `elements()` segments: the nodes, and at each
    /// the frame halfway between its two elements' (the end elements' at the ends).
    pub fn write_shape(&self, out: &mut RodShape) {
        let n = self.n;
        out.positions.resize(n + 1, DVec3::ZERO);
        out.rotations.resize(n + 1, DMat3::IDENTITY);
        for i in 0..=n {
            out.positions[i] = self.x[i];
            let q = match i {
                0 => self.q[0],
                i if i == n => self.q[n - 1],
                i => self.q[i - 1].slerp(self.q[i], 0.5),
            };
            out.rotations[i] = DMat3::from_quat(q);
        }
    }

    /// Mechanical energy (J): kinetic, elastic, and the potential of gravity and of
    /// a constant tip force. Bounded (not constant) under the undamped Verlet step.
    pub fn energy(&mut self, loads: &Loads) -> f64 {
        self.evaluate(loads);
        let mut e = 0.0;
        for i in 0..=self.n {
            e += 0.5 * self.mass[i] * self.v[i].length_squared() - self.mass[i] * loads.gravity.dot(self.x[i]);
        }
        for j in 0..self.n {
            let sigma = self.stress[j] / self.shear[j];
            e += 0.5 * self.rest_length[j] * sigma.dot(self.stress[j]);
            e += 0.5 * (self.inertia[j] * self.w[j]).dot(self.w[j]) / self.dilatation[j];
        }
        for k in 0..self.n {
            let strain = self.kappa[k] - self.rest_kappa[k];
            e += 0.5 * self.rest_voronoi[k] * (self.bend[k] * strain).dot(strain);
        }
        e - loads.tip_force.dot(self.x[self.n])
    }

    /// True when every node and frame is finite.
    pub fn is_finite(&self) -> bool {
        self.x.iter().chain(&self.v).chain(&self.w).all(|p| p.is_finite()) && self.q.iter().all(|q| q.is_finite())
    }

    /// Moves positions by `v h` and turns frames by `w h` (the base node stays).
    fn drift(&mut self, h: f64) {
        for i in 1..=self.n {
            self.x[i] += h * self.v[i];
        }
        for j in 0..self.n {
            self.q[j] = (self.q[j] * DQuat::from_scaled_axis(h * self.w[j])).normalize();
        }
    }

    /// Internal and external forces on every node and torques on every element.
    fn evaluate(&mut self, loads: &Loads) {
        let n = self.n;
        for j in 0..n {
            let d = self.x[j + 1] - self.x[j];
            let length = d.length();
            let to_base = DMat3::from_quat(self.q[j]);
            let e = length / self.rest_length[j];
            let local = to_base.transpose() * d;
            let stress = self.shear[j] * (local / self.rest_length[j] - DVec3::X);
            let rate = d.dot(self.v[j + 1] - self.v[j]) / (length * self.rest_length[j]);
            let spin = self.inertia[j] * self.w[j] / e;
            self.dilatation[j] = e;
            self.stress[j] = stress;
            self.element_force[j] = to_base * stress / e;
            self.torque[j] =
                self.rest_length[j] * (local / length).cross(stress) + spin.cross(self.w[j]) + spin * (rate / e);
        }
        for k in 0..n {
            let (relative, eps) = if k == 0 {
                (self.q[0], self.dilatation[0])
            } else {
                let lengths =
                    self.dilatation[k - 1] * self.rest_length[k - 1] + self.dilatation[k] * self.rest_length[k];
                (
                    self.q[k - 1].inverse() * self.q[k],
                    0.5 * lengths / self.rest_voronoi[k],
                )
            };
            let kappa = relative.to_scaled_axis() / self.rest_voronoi[k];
            let scale = 1.0 / (eps * eps * eps);
            let couple = self.bend[k] * (kappa - self.rest_kappa[k]);
            self.kappa[k] = kappa;
            self.couple[k] = couple * scale;
            self.spin_couple[k] = kappa.cross(couple) * (self.rest_voronoi[k] * scale);
        }
        for j in 0..n {
            let right = if j + 1 < n {
                self.couple[j + 1] + 0.5 * self.spin_couple[j + 1]
            } else {
                DVec3::ZERO
            };
            self.torque[j] += right - self.couple[j] + 0.5 * self.spin_couple[j];
        }
        self.torque[n - 1] += DMat3::from_quat(self.q[n - 1]).transpose() * loads.tip_moment;
        for i in 0..=n {
            let pull = if i < n { self.element_force[i] } else { DVec3::ZERO };
            let push = if i > 0 { self.element_force[i - 1] } else { DVec3::ZERO };
            self.force[i] = pull - push + self.mass[i] * loads.gravity;
        }
        self.force[n] += loads.tip_force;
    }
}

/// The shear compliance `1 / GA` (1/N) along body axis `axis` (1: y, 2: z) at arc length
/// `s` of the moving rod (the rod file's, else its circular section's); 0 when neither
/// is known.
pub(crate) fn shear_compliance(rod: &Rod, s: f64, axis: usize) -> f64 {
    extension_stiffness(rod, s).map_or(0.0, |k| 1.0 / k[axis])
}

/// Stretch and shear stiffness `[EA, GA_y, GA_z]` (N) at arc length `s`: the rod file's
/// where given, else a solid circular section's; `None` when neither is known.
fn extension_stiffness(rod: &Rod, s: f64) -> Option<DVec3> {
    let u = s / rod.length;
    let given = rod.stiffness.extension().map(|p| p.map(|p| p.at(u)));
    let section = rod.section.and_then(|sec| sec.radius).map(|r| {
        let k = rod.stiffness_at(s);
        let area = std::f64::consts::PI * r * r;
        let second_moment = area * r * r / 4.0;
        let young = 0.5 * (k.y + k.z) / second_moment;
        let shear = SHEAR_CORRECTION * young / (2.0 * (1.0 + POISSON)) * area;
        [young * area, shear, shear]
    });
    let mut out = [0.0; 3];
    for c in 0..3 {
        out[c] = given[c].or(section.map(|v| v[c]))?;
    }
    Some(DVec3::from_array(out))
}

/// Half the position Verlet stability limit of the fastest element-scale wave: axial
/// and shear waves between nodes (`2 sqrt(EA / rho) / h`), the shear-rotation mode of
/// one element (`sqrt(GA / J + 4 GA / (rho h^2))`), bending and twist waves between
/// elements (`2 sqrt(B / J) / h`).
fn stability_step(rho: f64, inertia: DVec3, shear: &[DVec3], bend: &[DVec3], h: f64) -> f64 {
    let mut omega: f64 = 0.0;
    for s in shear {
        let wave = 2.0 * (s.max_element() / rho).sqrt() / h;
        let rotation = (s.y.max(s.z) / inertia.y.min(inertia.z) + 4.0 * s.y.max(s.z) / (rho * h * h)).sqrt();
        omega = omega.max(wave).max(rotation);
    }
    // Region 0 is half as long: twice as stiff.
    for b in bend {
        omega = omega.max(2.0 * (2.0 * *b / inertia).max_element().sqrt() / h);
    }
    STEP_SAFETY * 2.0 / omega
}

#[cfg(test)]
mod tests {
    use nalgebra::{DMatrix, SymmetricEigen};

    use super::*;

    /// L = 1 m, EI = 1 N·m², rho A = 0.1 kg/m, a slender solid section (r = 2 mm).
    fn rod(damping: f64, radius: f64) -> Rod {
        Rod::from_toml_str(&format!(
            "length = 1.0\n[stiffness]\ntwist = 0.6666666666666666\nbend_y = 1.0\nbend_z = 1.0\n\
             [section]\nradius = {radius}\n[dynamics]\ndamping = {damping}\nlinear_density = 0.1\n"
        ))
        .unwrap()
    }

    /// The generalised accelerations (nodes 1..=n, then elements 0..n) at the state.
    fn accelerations(r: &mut CosseratRod) -> Vec<f64> {
        r.evaluate(&Loads::default());
        let mut a = Vec::new();
        for i in 1..=r.n {
            a.extend((r.force[i] / r.mass[i]).to_array());
        }
        for j in 0..r.n {
            a.extend((r.dilatation[j] * r.torque[j] / r.inertia[j]).to_array());
        }
        a
    }

    /// Moves generalised coordinate `c` by `h`: a node's position, or an element's frame
    /// turned about one of its own axes.
    fn perturb(r: &mut CosseratRod, c: usize, h: f64) {
        let nodes = 3 * r.n;
        if c < nodes {
            r.x[1 + c / 3][c % 3] += h;
        } else {
            let (j, axis) = ((c - nodes) / 3, (c - nodes) % 3);
            let mut turn = DVec3::ZERO;
            turn[axis] = h;
            r.q[j] *= DQuat::from_scaled_axis(turn);
        }
    }

    /// Natural frequencies (Hz) of the straight rod's small motions, and for each the
    /// share of its mass-weighted mode shape in the z displacements of the nodes.
    fn modes(r: &CosseratRod) -> Vec<(f64, f64)> {
        let dim = 6 * r.n;
        let mut m = Vec::with_capacity(dim);
        for i in 1..=r.n {
            m.extend([r.mass[i]; 3]);
        }
        for j in 0..r.n {
            m.extend(r.inertia[j].to_array());
        }
        let mut stiffness = DMatrix::zeros(dim, dim);
        let h = 1e-7;
        for c in 0..dim {
            let (mut plus, mut minus) = (r.clone(), r.clone());
            perturb(&mut plus, c, h);
            perturb(&mut minus, c, -h);
            let (ap, am) = (accelerations(&mut plus), accelerations(&mut minus));
            for row in 0..dim {
                // K = -M da/dq, made symmetric with the mass square roots.
                stiffness[(row, c)] = -(ap[row] - am[row]) / (2.0 * h) * m[row].sqrt() / m[c].sqrt();
            }
        }
        let symmetric = 0.5 * (&stiffness + stiffness.transpose());
        let eig = SymmetricEigen::new(symmetric);
        let mut out: Vec<(f64, f64)> = (0..dim)
            .map(|k| {
                let v = eig.eigenvectors.column(k);
                let z: f64 = (0..r.n).map(|i| v[3 * i + 2].powi(2)).sum();
                (
                    eig.eigenvalues[k].max(0.0).sqrt() / (2.0 * std::f64::consts::PI),
                    z / v.norm_squared(),
                )
            })
            .collect();
        out.sort_by(|a, b| a.0.total_cmp(&b.0));
        out
    }

    #[test]
    fn the_first_three_bending_frequencies_are_euler_bernoulli_s() {
        let r = CosseratRod::new(&rod(0.0, 0.002), 64).unwrap();
        let bending: Vec<f64> = modes(&r).into_iter().filter(|m| m.1 > 0.5).map(|m| m.0).collect();
        let scale = (1.0f64 / 0.1).sqrt() / (2.0 * std::f64::consts::PI);
        for (k, beta) in [1.875_104_07, 4.694_091_13, 7.854_757_44].into_iter().enumerate() {
            let exact = beta * beta * scale;
            let err = (bending[k] - exact).abs() / exact;
            assert!(
                err < 5e-3,
                "mode {}: {} Hz against {exact} Hz ({err:.2e})",
                k + 1,
                bending[k]
            );
        }
    }

    #[test]
    fn the_frequencies_converge_at_second_order() {
        let exact = 1.875_104_07f64.powi(2) * (10.0f64).sqrt() / (2.0 * std::f64::consts::PI);
        let first = |n| {
            let r = CosseratRod::new(&rod(0.0, 0.002), n).unwrap();
            let f = modes(&r).into_iter().find(|m| m.1 > 0.5).unwrap().0;
            (f - exact).abs()
        };
        let order = (first(10) / first(20)).log2();
        assert!((1.7..2.4).contains(&order), "order {order}");
    }

    /// A 16-element rod damped at `damping`, settled under the tip force `f` and let go:
    /// the rod and its energy then (the tip force gone).
    fn released(damping: f64, f: DVec3) -> (CosseratRod, f64) {
        let mut r = CosseratRod::new(&rod(damping, 0.02), 16).unwrap();
        let hold = Loads {
            tip_force: f,
            ..Loads::default()
        };
        r.settle(&hold, 20.0, 2.0);
        let e0 = r.energy(&Loads::default());
        (r, e0)
    }

    #[test]
    fn the_undamped_rod_s_energy_stays_bounded_over_a_million_steps() {
        // Released: the energy of the free rod stays what it was.
        let (mut r, e0) = released(0.0, DVec3::new(0.0, 0.02, 0.05));
        let free = Loads::default();
        let dt = r.max_step();
        let (mut early, mut late) = (0.0f64, 0.0f64);
        for k in 0..1_000_000 {
            r.step(dt, &free);
            if k % 100 == 0 {
                let dev = (r.energy(&free) - e0).abs();
                if k < 100_000 {
                    early = early.max(dev);
                } else if k >= 900_000 {
                    late = late.max(dev);
                }
            }
        }
        assert!(r.is_finite());
        assert!(early < 1e-3 * e0, "energy error {early:e} J of {e0:e} J early");
        assert!(
            late < 2.0 * early + 1e-12,
            "energy drifts: {early:e} J early, {late:e} J late"
        );
    }

    #[test]
    fn damping_takes_the_energy_at_its_rate() {
        let (mut r, e0) = released(1.0, DVec3::new(0.0, 0.0, 0.05));
        let free = Loads::default();
        r.advance(3.0, |_| free);
        let e = r.energy(&free);
        // Mode 1's energy decays like exp(-c t) (c << omega_1).
        let expected = e0 * (-3.0f64).exp();
        assert!((e / expected - 1.0).abs() < 0.15, "{e} J against {expected} J");
    }
}
