//! The true rod of a scene: at rest under each sample's load (the tip-load solve,
//! [`TipLoadSolver`]) or, with the scene's `[dynamics]` table, moving
//! ([`MovingRod`]: a discrete Cosserat rod stepped between samples, [`crate::dynamics`]).
//! A scene without `[dynamics]` costs nothing more than before.

use glam::DVec3;
use serde::Deserialize;

use super::solver::TipLoadSolver;
use super::{Scene, SceneError};
use crate::dynamics::{CosseratRod, Loads};
use crate::estimator::EstimateError;
use crate::shape::RodShape;
use crate::wrench::BaseWrench;

/// Elements of a moving scene's rod unless `[dynamics] elements` says.
pub const DEFAULT_ELEMENTS: usize = 50;
/// Most elements a moving scene's rod may have (each costs every step).
pub const MAX_ELEMENTS: usize = 400;
/// Most steps the start is settled with (a quarter of a second of a core for 50
/// elements; `calib/moving-rod.toml` settles in 1.6e5).
pub const MAX_SETTLE_STEPS: usize = 200_000;

/// A scene's `[dynamics]` table: the rod moves.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SceneDynamics {
    /// Damping rate, 1/s (>= 0); default the rod file's `[dynamics] damping`.
    #[serde(default)]
    pub damping: Option<f64>,
    /// Elements of the discrete Cosserat rod. Default [`DEFAULT_ELEMENTS`].
    #[serde(default = "default_elements")]
    pub elements: usize,
}

fn default_elements() -> usize {
    DEFAULT_ELEMENTS
}

/// The scene's rod, moving: stepped from the last sample's time to this one's, the load
/// and gravity programs evaluated at each step's midpoint. It starts at rest under the
/// load of time 0 (settled before the stream starts); a clock that goes back (the stream
/// restarted) starts it there again.
#[derive(Clone, Debug)]
pub struct MovingRod {
    rod: CosseratRod,
    start: CosseratRod,
    shape: RodShape,
}

impl MovingRod {
    /// The scene's moving rod (the scene has a `[dynamics]` table).
    pub fn new(scene: &Scene, dynamics: &SceneDynamics) -> Result<Self, SceneError> {
        let mut rod = CosseratRod::new(&scene.rod, dynamics.elements).map_err(|e| SceneError::Invalid {
            key: "dynamics".into(),
            value: format!("(rod file, {} elements)", dynamics.elements),
            expected: e.to_string(),
        })?;
        // Mode 1 critically damped for 40 / omega_1: the start is at rest to e^-40 (at
        // most MAX_SETTLE_STEPS steps: a very soft rod starts less settled, not later).
        let omega = crate::modal::first_bending_frequency(&scene.rod).map_or(1.0, |f| std::f64::consts::TAU * f);
        let duration = (40.0 / omega).min(MAX_SETTLE_STEPS as f64 * rod.max_step());
        rod.settle(&loads_at(scene, 0.0), 2.0 * omega, duration);
        let mut shape = RodShape::new(dynamics.elements, scene.rod.length);
        rod.write_shape(&mut shape);
        Ok(Self {
            start: rod.clone(),
            rod,
            shape,
        })
    }

    /// The base wrench at time `t` (s, from the stream's start), the rod stepped there.
    pub fn at(&mut self, scene: &Scene, t: f64) -> BaseWrench {
        if t < self.rod.time() {
            self.rod.clone_from(&self.start);
        }
        self.rod.advance(t, |s| loads_at(scene, s));
        self.rod.write_shape(&mut self.shape);
        self.rod.base_wrench(&loads_at(scene, t))
    }

    /// The shape at the last [`MovingRod::at`].
    pub fn shape(&self) -> &RodShape {
        &self.shape
    }

    /// The velocities of the shape's points (m/s, base frame).
    pub fn velocities(&self) -> &[DVec3] {
        self.rod.velocities()
    }

    /// The largest stable step of its rod, s.
    pub fn max_step(&self) -> f64 {
        self.rod.max_step()
    }
}

fn loads_at(scene: &Scene, t: f64) -> Loads {
    let (tip_force, tip_moment) = scene.load.at(t);
    Loads {
        tip_force,
        tip_moment,
        gravity: scene.gravity_at(t),
    }
}

/// What a simulated sensor sits under: a rod at rest under each sample's load, or one
/// that moves.
#[derive(Clone, Debug)]
pub enum TrueRod {
    /// The quasi-static rod: each sample's tip load solved for its base wrench.
    AtRest(Box<TipLoadSolver>),
    /// The moving rod of a scene with `[dynamics]`.
    Moving(Box<MovingRod>),
}

impl TrueRod {
    /// The scene's rod.
    pub fn new(scene: &Scene) -> Result<Self, SceneError> {
        Ok(match &scene.dynamics {
            None => TrueRod::AtRest(Box::new(TipLoadSolver::new(&scene.rod, scene.scheme, scene.segments)?)),
            Some(d) => TrueRod::Moving(Box::new(MovingRod::new(scene, d)?)),
        })
    }

    /// The true base wrench of the sample at time `t` with tip load `(f_t, m_t)` and
    /// `gravity` (the scene's programs at `t`), the rod actuated with the scene's values held
    /// at `t` when it has an `[actuation]` ([`TrueRod::actuation`]).
    pub fn wrench_at(
        &mut self,
        scene: &Scene,
        t: f64,
        (f_t, m_t): (DVec3, DVec3),
        gravity: DVec3,
    ) -> Result<BaseWrench, EstimateError> {
        match self {
            TrueRod::AtRest(solver) => match &scene.actuation {
                None => solver.solve_with_gravity(f_t, m_t, gravity),
                Some(a) => {
                    let mut values = [0.0; crate::rod::MAX_ACTUATORS];
                    solver.solve_actuated(f_t, m_t, gravity, a.held_at(t, &mut values))
                }
            },
            // A moving scene has no `[actuation]` (`Scene::validate`).
            TrueRod::Moving(rod) => Ok(rod.at(scene, t)),
        }
    }

    /// The actuation values the last sample's truth was solved with (none without an
    /// `[actuation]`: the passive rod).
    pub fn actuation(&self) -> &[f64] {
        match self {
            TrueRod::AtRest(solver) => solver.actuation(),
            TrueRod::Moving(_) => &[],
        }
    }

    /// The true shape of the last sample.
    pub fn shape(&self) -> &RodShape {
        match self {
            TrueRod::AtRest(solver) => solver.shape(),
            TrueRod::Moving(rod) => rod.shape(),
        }
    }

    /// The velocities of the true shape's points when the rod moves.
    pub fn velocities(&self) -> Option<&[DVec3]> {
        match self {
            TrueRod::AtRest(_) => None,
            TrueRod::Moving(rod) => Some(rod.velocities()),
        }
    }
}
