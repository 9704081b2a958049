//! The base wrench: what the rod applies to its clamped base.

use glam::DVec3;
use thiserror::Error;

/// Names of the six wrench components, in the order of [`BaseWrench::to_array`].
pub const COMPONENT_NAMES: [&str; 6] = ["fx", "fy", "fz", "mx", "my", "mz"];

/// The force (N) and moment (N·m) the rod applies to its base, expressed in the
/// base frame, the moment taken about the base point p0 (docs/MODEL.md, frames and signs).
///
/// For a rod loaded only at its tip by `(f_t, m_t)`: `force = f_t` and
/// `moment = m_t + (p_tip - p0) x f_t` (paper eqs. 13-14).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct BaseWrench {
    /// Force on the base, N, base frame.
    pub force: DVec3,
    /// Moment on the base about p0, N·m, base frame.
    pub moment: DVec3,
}

/// A wrench that cannot be used.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum WrenchError {
    /// A component is NaN or infinite.
    #[error("wrench component {component} is {value}: every component must be a finite number")]
    NonFinite {
        /// Which component (`fx` ... `mz`).
        component: &'static str,
        /// The offending value.
        value: f64,
    },
    /// A textual wrench did not have six comma-separated numbers.
    #[error("wrench {text:?}: {reason}; expected six comma-separated numbers fx,fy,fz,mx,my,mz (N, N·m)")]
    Parse {
        /// The text given.
        text: String,
        /// What was wrong.
        reason: String,
    },
}

impl BaseWrench {
    /// The zero wrench (the unloaded rod).
    pub const ZERO: Self = Self {
        force: DVec3::ZERO,
        moment: DVec3::ZERO,
    };

    /// A wrench from its force and moment.
    pub const fn new(force: DVec3, moment: DVec3) -> Self {
        Self { force, moment }
    }

    /// From `[fx, fy, fz, mx, my, mz]`.
    pub const fn from_array(a: [f64; 6]) -> Self {
        Self {
            force: DVec3::new(a[0], a[1], a[2]),
            moment: DVec3::new(a[3], a[4], a[5]),
        }
    }

    /// As `[fx, fy, fz, mx, my, mz]`.
    pub const fn to_array(&self) -> [f64; 6] {
        [
            self.force.x,
            self.force.y,
            self.force.z,
            self.moment.x,
            self.moment.y,
            self.moment.z,
        ]
    }

    /// The wrench of a tip load `(f_t, m_t)` whose tip sits at `tip` (base frame):
    /// `f_b = f_t`, `m_b = m_t + tip x f_t`.
    pub fn from_tip_load(tip_force: DVec3, tip_moment: DVec3, tip: DVec3) -> Self {
        Self {
            force: tip_force,
            moment: tip_moment + tip.cross(tip_force),
        }
    }

    /// Checks that every component is finite; names the first one that is not.
    pub fn validate(&self) -> Result<(), WrenchError> {
        for (value, component) in self.to_array().into_iter().zip(COMPONENT_NAMES) {
            if !value.is_finite() {
                return Err(WrenchError::NonFinite { component, value });
            }
        }
        Ok(())
    }
}

impl std::str::FromStr for BaseWrench {
    type Err = WrenchError;

    /// Parses `fx,fy,fz,mx,my,mz` (N, N·m); rejects anything that is not six finite numbers.
    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let parse_err = |reason: String| WrenchError::Parse {
            text: text.to_owned(),
            reason,
        };
        let parts: Vec<&str> = text.split(',').map(str::trim).collect();
        if parts.len() != 6 {
            return Err(parse_err(format!("found {} values", parts.len())));
        }
        let mut a = [0.0; 6];
        for (i, part) in parts.iter().enumerate() {
            a[i] = part
                .parse::<f64>()
                .map_err(|_| parse_err(format!("{} = {part:?} is not a number", COMPONENT_NAMES[i])))?;
        }
        let w = Self::from_array(a);
        w.validate()?;
        Ok(w)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_six_numbers() {
        let w: BaseWrench = "0, 1, 0, 0,0,0.5".parse().unwrap();
        assert_eq!(w.to_array(), [0.0, 1.0, 0.0, 0.0, 0.0, 0.5]);
    }

    #[test]
    fn rejects_wrong_count_and_words_and_nan() {
        assert!(matches!("1,2,3".parse::<BaseWrench>(), Err(WrenchError::Parse { .. })));
        let e = "1,2,x,0,0,0".parse::<BaseWrench>().unwrap_err();
        assert!(e.to_string().contains("fz"), "{e}");
        let e = "1,2,3,NaN,0,0".parse::<BaseWrench>().unwrap_err();
        assert!(matches!(e, WrenchError::NonFinite { component: "mx", .. }), "{e}");
        assert!(e.to_string().contains("mx"));
    }

    #[test]
    fn tip_load_moment_is_about_the_base() {
        let w = BaseWrench::from_tip_load(DVec3::Y, DVec3::ZERO, DVec3::new(0.9, 0.0, 0.0));
        assert!((w.moment - DVec3::new(0.0, 0.0, 0.9)).length() < 1e-15);
    }
}
