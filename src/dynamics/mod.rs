//! Rods that move (docs/MODEL.md, "Moving rods"): a discrete Cosserat rod stepped in
//! time ([`CosseratRod`]), the simulator's truth for moving scenes; and the moving shape
//! estimated from the base wrench ([`ModalObserver`], `run --dynamics`).
//!
//! The discretisation is Gazzola et al.'s (R. Soc. open sci. 2018), the one PyElastica
//! implements: `n + 1` nodes carry the mass and the velocity, `n` elements carry a frame,
//! an angular velocity and the rotary inertia, stretch and shear live on the elements
//! and bending and twist on the `n - 1` Voronoi regions between them. It is stepped
//! with the symplectic position Verlet scheme (bounded energy error, no numerical
//! damping), the physical damping applied exactly (`v <- exp(-c dt) v`, the same for
//! the spin). The base node and the first element are clamped; what the clamp holds
//! them with is the base wrench a sensor under it reads.
//!
//! Pure and allocation-free once built: every buffer is sized in
//! [`CosseratRod::new`] and [`ModalObserver::new`].

mod correction;
mod cosserat;
mod observer;

pub use correction::LoadCorrection;
pub(crate) use cosserat::shear_compliance;
pub use cosserat::{CosseratRod, Loads, MIN_ELEMENTS};
pub use observer::{DYNAMIC_ERROR_MARGIN, MODES, ModalObserver};

use thiserror::Error;

/// A rod that cannot be stepped.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum DynamicsError {
    /// The rod file has no `[dynamics]` table.
    #[error("the rod file has no [dynamics] table (damping, and its mass in [gravity] or [dynamics])")]
    NoDynamics,
    /// The rod has no mass or no rotary inertia (the rod file's checks name which).
    #[error(
        "a moving rod needs its mass and rotary inertia ([dynamics] linear_density or [gravity], [section] radius or [dynamics] rotary_inertia)"
    )]
    NoInertia,
    /// Stretch and shear stiffness are needed and cannot be taken from the section.
    #[error(
        "a moving rod stretches and shears: give [stiffness] stretch, shear_y and shear_z, or [section] radius (a solid circular section)"
    )]
    NoExtension,
    /// Too few elements.
    #[error("{0} elements: a discrete Cosserat rod needs at least {MIN_ELEMENTS}")]
    TooFewElements(usize),
    /// A time step that is not a positive finite number, or above the stability limit.
    #[error("time step {dt} s: must be positive and at most {limit:.3e} s (the rod's fastest wave)")]
    Step {
        /// The step asked for.
        dt: f64,
        /// The stability limit.
        limit: f64,
    },
}
