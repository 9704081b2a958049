//! The integration schemes of the base-to-tip map (docs/MODEL.md, the schemes).

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

/// How the rod is discretised and integrated from base to tip.
/// All are explicit: a fixed amount of work per segment, no open-ended iteration.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Scheme {
    /// The paper's serial chain (eqs. 20-23) with the explicit joint balance of
    /// eq. 34, joints at the start of each link. First order in 1/n.
    Chain,
    /// The same chain solving the exact joint balance of eq. 22 (joint axes of
    /// eqs. 24-26) by [`crate::discrete::CORRECTOR_STEPS`] Newton steps from
    /// the eq. 34 value. First order as an approximation of the continuum.
    ChainExact,
    /// The chain whose joints are Cardan (gimbal) stacks `Rx Ry Rz` with a torsion
    /// spring per axis, balanced stage by stage (`A^T tau = diag(k_d) theta`, virtual
    /// work) in closed form, one angle after another: exact for such a chain, no
    /// iteration. First order as an approximation of the continuum.
    ChainCardan,
    /// The chain with its joints at the link middles (first and last links l/2),
    /// rotation-vector joints and the moment taken at the joint's half rotation.
    /// Second order, at about the cost of `chain`.
    ChainMid,
    /// The continuous rod integrated by classic RK4 on (F, p) (and the internal
    /// moment when weight is on), F re-orthonormalised after each step. Fourth order.
    Rk4,
    /// `rk4` with the frame carried as a unit quaternion (normalised each step):
    /// the same order, fewer operations per stage.
    Rk4Quat,
    /// The frame advanced on the rotation group by the fourth-order Magnus step,
    /// `F exp(Omega)` from the strain at two Gauss points, made explicit by the
    /// body-frame moment (RK4, Hermite-interpolated); positions by Simpson's rule.
    /// Fourth order; frames exact rotations.
    Magnus4,
    /// The continuous rod in its own (body) frame, the material moment and force
    /// `F^T m`, `F^T n` with the frame as a quaternion (the law needs no transpose),
    /// by Butcher's seven-stage sixth-order Runge-Kutta method. Sixth order.
    Rk6,
    /// `magnus4` in single precision (`glam::Vec3A`, SIMD lanes): fourth order
    /// down to its round-off floor (about 1e-7 L times the steps); shapes published
    /// in f64, frames exact rotations in f64.
    Magnus4F32,
}

impl Scheme {
    /// Every scheme, cheapest-per-segment first.
    pub const ALL: [Scheme; 9] = [
        Scheme::Chain,
        Scheme::ChainMid,
        Scheme::ChainCardan,
        Scheme::ChainExact,
        Scheme::Rk4,
        Scheme::Rk4Quat,
        Scheme::Magnus4,
        Scheme::Magnus4F32,
        Scheme::Rk6,
    ];

    /// Every double-precision scheme: those whose results hold to f64 round-off
    /// (all but `magnus4-f32`, whose floor is about 1e-7 L per step).
    pub const DOUBLE: [Scheme; 8] = [
        Scheme::Chain,
        Scheme::ChainMid,
        Scheme::ChainCardan,
        Scheme::ChainExact,
        Scheme::Rk4,
        Scheme::Rk4Quat,
        Scheme::Magnus4,
        Scheme::Rk6,
    ];

    /// The name used in files, flags and output.
    pub const fn name(self) -> &'static str {
        match self {
            Scheme::Chain => "chain",
            Scheme::ChainExact => "chain-exact",
            Scheme::ChainCardan => "chain-cardan",
            Scheme::ChainMid => "chain-mid",
            Scheme::Rk4 => "rk4",
            Scheme::Rk4Quat => "rk4-quat",
            Scheme::Magnus4 => "magnus4",
            Scheme::Rk6 => "rk6",
            Scheme::Magnus4F32 => "magnus4-f32",
        }
    }

    /// The order of convergence to the continuous rod, measured in
    /// `tests/it/convergence.rs` (error ratio when the segment count doubles = 2^order).
    pub const fn order(self) -> u32 {
        match self {
            Scheme::Chain | Scheme::ChainExact | Scheme::ChainCardan => 1,
            Scheme::ChainMid => 2,
            Scheme::Rk4 | Scheme::Rk4Quat | Scheme::Magnus4 | Scheme::Magnus4F32 => 4,
            Scheme::Rk6 => 6,
        }
    }

    /// The relative round-off floor of the scheme's arithmetic: its tip error does
    /// not fall much below `floor * segments` (L). f64 schemes: 1e-16; `magnus4-f32`: 1e-7.
    pub const fn round_off(self) -> f64 {
        match self {
            Scheme::Magnus4F32 => 1e-7,
            _ => 1e-16,
        }
    }
}

impl fmt::Display for Scheme {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A scheme name that is not one of [`Scheme::ALL`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown scheme {given:?}; expected one of: {}", Scheme::names())]
pub struct UnknownScheme {
    /// The name given.
    pub given: String,
}

impl Scheme {
    /// Every scheme's name, comma-separated, in the order of [`Scheme::ALL`].
    pub fn names() -> String {
        Scheme::ALL.map(Scheme::name).join(", ")
    }
}

impl FromStr for Scheme {
    type Err = UnknownScheme;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Scheme::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| UnknownScheme { given: s.to_owned() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn double_is_all_but_single_precision() {
        let single: Vec<Scheme> = Scheme::ALL
            .into_iter()
            .filter(|s| !Scheme::DOUBLE.contains(s))
            .collect();
        assert_eq!(single, [Scheme::Magnus4F32]);
        assert!(Scheme::DOUBLE.iter().all(|s| s.round_off() == 1e-16));
        assert_eq!(Scheme::Magnus4F32.round_off(), 1e-7);
    }

    #[test]
    fn names_round_trip() {
        for s in Scheme::ALL {
            assert_eq!(s.name().parse::<Scheme>().unwrap(), s);
            assert_eq!(s.to_string(), s.name());
            // Files (rod files, recordings) spell it the same way.
            assert_eq!(serde_json::to_string(&s).unwrap(), format!("\"{}\"", s.name()));
        }
        assert!("euler".parse::<Scheme>().is_err());
    }
}
