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
    /// eqs. 24-26) by [`crate::estimator::CORRECTOR_STEPS`] Newton steps from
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
}

impl Scheme {
    /// Every scheme, cheapest-per-segment first.
    pub const ALL: [Scheme; 6] = [
        Scheme::Chain,
        Scheme::ChainMid,
        Scheme::ChainCardan,
        Scheme::ChainExact,
        Scheme::Rk4,
        Scheme::Rk4Quat,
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
        }
    }

    /// The order of convergence to the continuous rod, measured in
    /// `tests/convergence.rs` (error ratio when the segment count doubles = 2^order).
    pub const fn order(self) -> u32 {
        match self {
            Scheme::Chain | Scheme::ChainExact | Scheme::ChainCardan => 1,
            Scheme::ChainMid => 2,
            Scheme::Rk4 | Scheme::Rk4Quat => 4,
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
    fn names_round_trip() {
        for s in Scheme::ALL {
            assert_eq!(s.name().parse::<Scheme>().unwrap(), s);
            assert_eq!(s.to_string(), s.name());
        }
        assert!("euler".parse::<Scheme>().is_err());
    }
}
