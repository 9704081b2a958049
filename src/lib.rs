//! rodshape: real-time shape estimation of elastic rods (soft and continuum
//! robots) from the wrench measured at the clamped base.
//!
//! The rod is a Kirchhoff rod (linear elastic; inextensible and unshearable unless
//! its file gives stretch or shear stiffness: then a Cosserat rod, docs/MODEL.md).
//! Given the base wrench, its shape follows from one explicit integration from
//! base to tip, no iteration (`docs/MODEL.md`; Takano's elastic rod
//! system theory, sections 3-5). This crate's math core ([`rod`], [`estimator`],
//! [`reference`](mod@reference)) does no I/O; the CLI and the daemon are layers around it.
//!
//! Conventions: SI units; the base frame has its origin at the clamped base
//! point p0, x along the base tangent, y and z the principal bending axes.
//! Stiffness `[twist, bend_y, bend_z]` = `[GJ, EI_y, EI_z]` in N·m². The base
//! wrench is what the rod applies to its base, moment about p0.

#![warn(missing_docs)]

pub mod actuator_view;
pub mod covariance;
pub mod daemon;
pub mod discrete;
pub mod dynamics;
pub mod estimator;
pub mod files;
#[cfg(feature = "foxglove")]
pub mod foxglove;
#[cfg(any(feature = "foxglove", feature = "mcap"))]
pub mod foxglove_msgs;
pub mod identify;
pub mod internal;
pub mod modal;
#[cfg(any(feature = "ros2", feature = "mcap"))]
pub mod msg;
pub(crate) mod number;
pub mod output;
pub(crate) mod passes;
pub mod plan;
pub mod publish;
pub mod ratelimit;
pub mod recording;
pub mod reference;
pub mod rng;
pub mod rod;
#[cfg(feature = "ros2")]
pub mod ros2;
pub mod scene;
pub mod scheme;
pub mod sensor;
pub mod shape;
pub mod uncertainty;
#[cfg(feature = "viewer")]
pub mod viewer;
pub mod wrench;

pub use estimator::{Diagnostics, EstimateError, Estimator};
pub use rod::{Profile, Rod, RodError};
pub use scheme::Scheme;
pub use shape::RodShape;
pub use wrench::BaseWrench;
