//! The rod model: length, stiffness profile, intrinsic strain, gravity, and
//! discretisation defaults, read from a TOML rod file (all SI units).
//!
//! ```toml
//! length = 1.0                      # m
//! [stiffness]                       # N·m²: a number, or values at evenly spaced
//! twist  = 0.7                      # stations base..tip, linearly interpolated
//! bend_y = 1.0
//! bend_z = 1.0
//! [intrinsic]                       # optional, rad/m, default 0
//! bend_z = 0.5
//! [gravity]                         # optional: weight only if this table exists
//! linear_density = 0.05             # kg/m
//! acceleration = [0.0, 0.0, -9.81]  # m/s², base frame
//! [discretisation]                  # optional defaults for the CLI
//! scheme = "rk4"
//! segments = 32
//! ```

use std::fmt;

use glam::DVec3;
use serde::de::{self, Deserializer, SeqAccess, Visitor};
use serde::{Deserialize, Serialize, Serializer};
use thiserror::Error;

use crate::scheme::Scheme;

/// A rod file or rod value that cannot be used.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum RodError {
    /// The text is not valid TOML, has an unknown key, or a value of the wrong type.
    #[error("rod file: {0}")]
    Syntax(String),
    /// A key has a value outside what it can be.
    #[error("rod file: `{key}` = {value}: {expected}")]
    Invalid {
        /// The key, dotted (`stiffness.bend_y`).
        key: String,
        /// The value found, as written.
        value: String,
        /// What it must be.
        expected: String,
    },
}

/// A quantity along the rod: one value for the whole rod, or values at
/// evenly spaced stations from base (first) to tip (last), linearly interpolated.
#[derive(Clone, Debug, PartialEq)]
pub enum Profile {
    /// The same value everywhere.
    Uniform(f64),
    /// Values at `len()` evenly spaced stations, base to tip (at least two).
    Stations(Vec<f64>),
}

impl Profile {
    /// The value at normalised arc length `u = s / L` in `[0, 1]`.
    pub fn at(&self, u: f64) -> f64 {
        match self {
            Profile::Uniform(v) => *v,
            Profile::Stations(v) => {
                let last = v.len() - 1;
                let x = (u.clamp(0.0, 1.0)) * last as f64;
                let i = (x.floor() as usize).min(last - 1);
                let t = x - i as f64;
                v[i] + t * (v[i + 1] - v[i])
            }
        }
    }

    /// True when the value is the same everywhere.
    pub fn is_uniform(&self) -> bool {
        match self {
            Profile::Uniform(_) => true,
            Profile::Stations(v) => v.windows(2).all(|w| w[0] == w[1]),
        }
    }

    /// True when the value is zero everywhere.
    pub fn is_zero(&self) -> bool {
        match self {
            Profile::Uniform(v) => *v == 0.0,
            Profile::Stations(v) => v.iter().all(|x| *x == 0.0),
        }
    }

    /// The station positions (`u` in `[0, 1]`) where the profile has a kink;
    /// empty when uniform.
    pub fn breakpoints(&self) -> Vec<f64> {
        match self {
            Profile::Uniform(_) => Vec::new(),
            Profile::Stations(v) => {
                let last = (v.len() - 1) as f64;
                (1..v.len() - 1).map(|i| i as f64 / last).collect()
            }
        }
    }

    fn values(&self) -> &[f64] {
        match self {
            Profile::Uniform(v) => std::slice::from_ref(v),
            Profile::Stations(v) => v,
        }
    }

    fn describe(&self) -> String {
        match self {
            Profile::Uniform(v) => format!("{v}"),
            Profile::Stations(v) => format!("{v:?}"),
        }
    }
}

impl<'de> Deserialize<'de> for Profile {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl<'de> Visitor<'de> for V {
            type Value = Profile;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str(
                    "a number, or an array of at least two numbers (values at evenly spaced stations base..tip)",
                )
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Profile, E> {
                Ok(Profile::Uniform(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Profile, E> {
                Ok(Profile::Uniform(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Profile, E> {
                Ok(Profile::Uniform(v as f64))
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Profile, A::Error> {
                let mut values = Vec::new();
                while let Some(x) = seq.next_element::<Number>()? {
                    values.push(x.0);
                }
                if values.len() < 2 {
                    return Err(de::Error::invalid_length(
                        values.len(),
                        &"at least two stations (a single value is written as a plain number)",
                    ));
                }
                Ok(Profile::Stations(values))
            }
        }
        d.deserialize_any(V)
    }
}

impl Serialize for Profile {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Profile::Uniform(v) => s.serialize_f64(*v),
            Profile::Stations(v) => v.serialize(s),
        }
    }
}

/// A number that may be written as a TOML integer or float.
struct Number(f64);

impl<'de> Deserialize<'de> for Number {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V;
        impl Visitor<'_> for V {
            type Value = Number;
            fn expecting(&self, f: &mut fmt::Formatter) -> fmt::Result {
                f.write_str("a number")
            }
            fn visit_f64<E: de::Error>(self, v: f64) -> Result<Number, E> {
                Ok(Number(v))
            }
            fn visit_i64<E: de::Error>(self, v: i64) -> Result<Number, E> {
                Ok(Number(v as f64))
            }
            fn visit_u64<E: de::Error>(self, v: u64) -> Result<Number, E> {
                Ok(Number(v as f64))
            }
        }
        d.deserialize_any(V)
    }
}

/// Stiffness of the rod (continuous values, N·m²).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Stiffness {
    /// Twist stiffness GJ about the local x-axis (tangent), N·m².
    pub twist: Profile,
    /// Bending stiffness EI_y about the local y-axis, N·m².
    pub bend_y: Profile,
    /// Bending stiffness EI_z about the local z-axis, N·m².
    pub bend_z: Profile,
}

/// Unstressed strain of the rod (rad/m); each component defaults to 0.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Intrinsic {
    /// Intrinsic twist rate about the local x-axis, rad/m. Default 0.
    #[serde(default = "zero_profile")]
    pub twist: Profile,
    /// Intrinsic curvature about the local y-axis, rad/m. Default 0.
    #[serde(default = "zero_profile")]
    pub bend_y: Profile,
    /// Intrinsic curvature about the local z-axis, rad/m. Default 0.
    #[serde(default = "zero_profile")]
    pub bend_z: Profile,
}

fn zero_profile() -> Profile {
    Profile::Uniform(0.0)
}

/// The rod's own weight, a uniform distributed load.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Gravity {
    /// Mass per unit length, kg/m (>= 0).
    pub linear_density: f64,
    /// Gravitational acceleration in the base frame, m/s². Default `[0, 0, -9.81]`.
    #[serde(default = "standard_gravity")]
    pub acceleration: [f64; 3],
}

fn standard_gravity() -> [f64; 3] {
    [0.0, 0.0, -9.81]
}

impl Gravity {
    /// Weight per unit length `q = rho g`, N/m, base frame.
    pub fn load_per_length(&self) -> DVec3 {
        DVec3::from_array(self.acceleration) * self.linear_density
    }
}

/// Defaults for the CLI; both optional.
#[derive(Clone, Copy, Debug, PartialEq, Default, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Discretisation {
    /// Integration scheme (`chain`, `chain-exact`, `chain-mid`, `rk4`, ...).
    pub scheme: Option<Scheme>,
    /// Number of segments (links or steps), >= 1.
    pub segments: Option<usize>,
}

/// A validated rod. Build it from a rod file with [`Rod::from_toml_str`] or
/// in code with [`Rod::uniform`] and the `with_*` methods.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Rod {
    /// Length L of the rod, m (> 0).
    pub length: f64,
    /// Stiffness profile, N·m².
    pub stiffness: Stiffness,
    /// Intrinsic (unstressed) strain, rad/m; `None` for a naturally straight rod.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub intrinsic: Option<Intrinsic>,
    /// Self-weight; `None` means weight is not simulated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub gravity: Option<Gravity>,
    /// CLI defaults.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub discretisation: Option<Discretisation>,
}

impl Rod {
    /// Parses and validates a rod file.
    pub fn from_toml_str(text: &str) -> Result<Self, RodError> {
        let rod: Rod = toml::from_str(text).map_err(|e| RodError::Syntax(e.to_string()))?;
        rod.validate()?;
        Ok(rod)
    }

    /// The rod file text for this rod.
    pub fn to_toml_string(&self) -> String {
        toml::to_string(self).expect("a rod always serialises")
    }

    /// A uniform, naturally straight, weightless rod with stiffness
    /// `[twist, bend_y, bend_z]` (N·m²).
    pub fn uniform(length: f64, stiffness: [f64; 3]) -> Result<Self, RodError> {
        let rod = Rod {
            length,
            stiffness: Stiffness {
                twist: Profile::Uniform(stiffness[0]),
                bend_y: Profile::Uniform(stiffness[1]),
                bend_z: Profile::Uniform(stiffness[2]),
            },
            intrinsic: None,
            gravity: None,
            discretisation: None,
        };
        rod.validate()?;
        Ok(rod)
    }

    /// Replaces the stiffness profile.
    pub fn with_stiffness(mut self, twist: Profile, bend_y: Profile, bend_z: Profile) -> Result<Self, RodError> {
        self.stiffness = Stiffness { twist, bend_y, bend_z };
        self.validate()?;
        Ok(self)
    }

    /// Adds intrinsic strain `[twist, bend_y, bend_z]`, rad/m.
    pub fn with_intrinsic(mut self, twist: Profile, bend_y: Profile, bend_z: Profile) -> Result<Self, RodError> {
        self.intrinsic = Some(Intrinsic { twist, bend_y, bend_z });
        self.validate()?;
        Ok(self)
    }

    /// Adds self-weight: density kg/m, acceleration m/s² in the base frame.
    pub fn with_gravity(mut self, linear_density: f64, acceleration: DVec3) -> Result<Self, RodError> {
        self.gravity = Some(Gravity {
            linear_density,
            acceleration: acceleration.to_array(),
        });
        self.validate()?;
        Ok(self)
    }

    /// Checks every value; the error names the key and the value.
    pub fn validate(&self) -> Result<(), RodError> {
        let invalid = |key: &str, value: String, expected: &str| RodError::Invalid {
            key: key.to_owned(),
            value,
            expected: expected.to_owned(),
        };
        if !(self.length.is_finite() && self.length > 0.0) {
            return Err(invalid(
                "length",
                self.length.to_string(),
                "must be a finite length in metres greater than 0",
            ));
        }
        let k = &self.stiffness;
        for (key, p) in [
            ("stiffness.twist", &k.twist),
            ("stiffness.bend_y", &k.bend_y),
            ("stiffness.bend_z", &k.bend_z),
        ] {
            if !p.values().iter().all(|v| v.is_finite() && *v > 0.0) {
                return Err(invalid(
                    key,
                    p.describe(),
                    "every stiffness must be a finite number of N·m² greater than 0",
                ));
            }
        }
        if let Some(h) = &self.intrinsic {
            for (key, p) in [
                ("intrinsic.twist", &h.twist),
                ("intrinsic.bend_y", &h.bend_y),
                ("intrinsic.bend_z", &h.bend_z),
            ] {
                if !p.values().iter().all(|v| v.is_finite()) {
                    return Err(invalid(key, p.describe(), "intrinsic strain must be finite (rad/m)"));
                }
            }
        }
        if let Some(g) = &self.gravity {
            if !(g.linear_density.is_finite() && g.linear_density >= 0.0) {
                return Err(invalid(
                    "gravity.linear_density",
                    g.linear_density.to_string(),
                    "must be a finite mass per length in kg/m, 0 or more",
                ));
            }
            if !g.acceleration.iter().all(|a| a.is_finite()) {
                return Err(invalid(
                    "gravity.acceleration",
                    format!("{:?}", g.acceleration),
                    "must be three finite numbers in m/s²",
                ));
            }
        }
        if let Some(Discretisation { segments: Some(0), .. }) = self.discretisation {
            return Err(invalid("discretisation.segments", "0".into(), "must be 1 or more"));
        }
        Ok(())
    }

    /// Stiffness `[k_t, k_n, k_b]` (N·m²) at arc length `s` (m).
    pub fn stiffness_at(&self, s: f64) -> DVec3 {
        let u = s / self.length;
        let k = &self.stiffness;
        DVec3::new(k.twist.at(u), k.bend_y.at(u), k.bend_z.at(u))
    }

    /// Intrinsic strain (rad/m) at arc length `s` (m); zero when the rod has none.
    pub fn intrinsic_at(&self, s: f64) -> DVec3 {
        match &self.intrinsic {
            None => DVec3::ZERO,
            Some(h) => {
                let u = s / self.length;
                DVec3::new(h.twist.at(u), h.bend_y.at(u), h.bend_z.at(u))
            }
        }
    }

    /// True when the stiffness is the same along the whole rod.
    pub fn has_uniform_stiffness(&self) -> bool {
        let k = &self.stiffness;
        k.twist.is_uniform() && k.bend_y.is_uniform() && k.bend_z.is_uniform()
    }

    /// The intrinsic strain, if the rod has any that is not zero.
    pub fn active_intrinsic(&self) -> Option<&Intrinsic> {
        self.intrinsic
            .as_ref()
            .filter(|h| !(h.twist.is_zero() && h.bend_y.is_zero() && h.bend_z.is_zero()))
    }

    /// True when the intrinsic strain is the same along the rod (or absent).
    pub fn has_uniform_intrinsic(&self) -> bool {
        self.active_intrinsic()
            .is_none_or(|h| h.twist.is_uniform() && h.bend_y.is_uniform() && h.bend_z.is_uniform())
    }

    /// Weight per unit length (N/m, base frame), if the rod is weighed and it is not zero.
    pub fn active_gravity(&self) -> Option<DVec3> {
        self.gravity.map(|g| g.load_per_length()).filter(|q| *q != DVec3::ZERO)
    }

    /// Normalised positions `u = s/L` in `(0, 1)` where a profile has a kink.
    pub fn breakpoints(&self) -> Vec<f64> {
        let mut b: Vec<f64> = Vec::new();
        let k = &self.stiffness;
        for p in [&k.twist, &k.bend_y, &k.bend_z] {
            b.extend(p.breakpoints());
        }
        if let Some(h) = &self.intrinsic {
            for p in [&h.twist, &h.bend_y, &h.bend_z] {
                b.extend(p.breakpoints());
            }
        }
        b.sort_by(f64::total_cmp);
        b.dedup();
        b
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EXAMPLE: &str = r#"
length = 1.0
[stiffness]
twist = 0.7
bend_y = [1.0, 2.0, 4.0]
bend_z = 1
[gravity]
linear_density = 0.05
"#;

    #[test]
    fn parses_numbers_arrays_and_defaults() {
        let rod = Rod::from_toml_str(EXAMPLE).unwrap();
        assert_eq!(rod.stiffness.bend_z, Profile::Uniform(1.0));
        assert_eq!(rod.gravity.unwrap().acceleration, [0.0, 0.0, -9.81]);
        assert!((rod.stiffness_at(0.25).y - 1.5).abs() < 1e-15);
        assert!((rod.stiffness_at(0.75).y - 3.0).abs() < 1e-15);
        assert_eq!(rod.stiffness_at(1.0).y, 4.0);
        assert!(!rod.has_uniform_stiffness());
        assert_eq!(rod.breakpoints(), vec![0.5]);
    }

    #[test]
    fn round_trips_through_toml() {
        let rod = Rod::from_toml_str(EXAMPLE).unwrap();
        assert_eq!(Rod::from_toml_str(&rod.to_toml_string()).unwrap(), rod);
    }

    fn err(text: &str) -> String {
        Rod::from_toml_str(text).unwrap_err().to_string()
    }

    #[test]
    fn errors_name_the_key_and_value() {
        let base = "[stiffness]\ntwist = 1\nbend_y = 1\nbend_z = 1\n";
        let e = err(&format!("length = -1\n{base}"));
        assert!(e.contains("`length` = -1"), "{e}");
        let e = err(&format!("length = 1\n{}", base.replace("bend_y = 1", "bend_y = 0")));
        assert!(e.contains("stiffness.bend_y") && e.contains("= 0"), "{e}");
        let e = err(&format!("length = 1\ncolour = 3\n{base}"));
        assert!(e.contains("unknown field `colour`"), "{e}");
        let e = err(&format!("length = 1\n{}", base.replace("twist = 1", "twist = [1]")));
        assert!(e.contains("at least two stations"), "{e}");
        let e = err(&format!(
            "length = 1\n{}",
            base.replace("twist = 1", "twist = \"stiff\"")
        ));
        assert!(e.contains("a number, or an array"), "{e}");
        let e = err(&format!("length = 1\n{base}[gravity]\nlinear_density = -0.1\n"));
        assert!(e.contains("gravity.linear_density") && e.contains("-0.1"), "{e}");
        let e = err(&format!(
            "length = 1\n{base}[gravity]\nlinear_density = 1\nacceleration = [0, 1]\n"
        ));
        assert!(e.contains("acceleration"), "{e}");
        let e = err(&format!("length = 1\n{base}[discretisation]\nsegments = 0\n"));
        assert!(e.contains("discretisation.segments"), "{e}");
        let e = err(&format!("length = 1\n{base}[discretisation]\nscheme = \"euler\"\n"));
        assert!(e.contains("euler"), "{e}");
        let e = err("length = 1\n");
        assert!(e.contains("stiffness"), "{e}");
        let e = err(&format!("length = nan\n{base}"));
        assert!(e.contains("`length` = NaN"), "{e}");
    }
}
