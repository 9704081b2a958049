//! The rod model: length, stiffness profile, intrinsic strain, gravity, and
//! discretisation defaults, read from a TOML rod file (all SI units).
//!
//! ```toml
//! length = 1.0                      # m
//! [stiffness]                       # N·m²: a number, or values at evenly spaced
//! twist  = 0.7                      # stations base..tip, linearly interpolated
//! bend_y = 1.0
//! bend_z = 1.0
//! stretch = 50.0                    # optional, N: axial stiffness EA (absent: inextensible)
//! shear_y = 20.0                    # optional, N: shear stiffness GA_y (absent: unshearable)
//! [intrinsic]                       # optional, rad/m, default 0
//! bend_z = 0.5
//! [gravity]                         # optional: weight only if this table exists
//! linear_density = 0.05             # kg/m
//! acceleration = [0.0, 0.0, -9.81]  # m/s², base frame
//! [section]                         # optional: for internal loads and strain
//! radius = 0.01                     # m, outer radius of the cross-section
//! max_strain = 0.3                  # optional, the material's strain limit
//! [dynamics]                        # optional: the rod's motion (`run --dynamics`, moving scenes)
//! damping = 1.1                     # 1/s, uniform drag on every element's velocity and spin
//! linear_density = 0.1              # optional, kg/m; default [gravity] linear_density
//! rotary_inertia = [2e-5, 1e-5, 1e-5] # optional, kg·m; default a solid circle of [section] radius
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

    /// The values that define it: one for a uniform profile, one per station otherwise.
    pub fn at_stations(&self) -> &[f64] {
        self.values()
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

/// Most stations a profile of a rod file may have: a station every 0.24 mm of a 1 m rod,
/// far finer than a real rod's stiffness is known (`calibrate stiffness --model stations`
/// fits at most 1000). Each station is a breakpoint the discretisations respect, so the
/// planner's and the estimator's work grows with it.
pub const MAX_STATIONS: usize = 4096;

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
                    if values.len() == MAX_STATIONS {
                        return Err(de::Error::custom(format!(
                            "more than {MAX_STATIONS} stations: the most a profile may have (a station every \
                             {:.2} mm of a 1 m rod; `calibrate stiffness` writes at most 1000); \
                             resample the profile to fewer stations",
                            1e3 / (MAX_STATIONS - 1) as f64
                        )));
                    }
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
    /// Axial (stretch) stiffness EA, N; `None`: the rod is inextensible.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stretch: Option<Profile>,
    /// Shear stiffness GA_y along the local y-axis (shear coefficient included), N;
    /// `None`: no shear strain along y.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shear_y: Option<Profile>,
    /// Shear stiffness GA_z along the local z-axis (shear coefficient included), N;
    /// `None`: no shear strain along z.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shear_z: Option<Profile>,
    /// Covariance of the stiffness parameters ([`Rod::stiffness_parameters`]: the values
    /// of `twist`, then `bend_y`, then `bend_z`, one per station or one for a uniform
    /// profile), (N·m²)², rows; symmetric positive semi-definite. `None`: not known.
    /// Written by `rodshape calibrate stiffness`; used by the uncertainty propagation
    /// (`rodshape::uncertainty`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub covariance: Option<Vec<Vec<f64>>>,
}

impl Stiffness {
    /// Twist and bending only: an inextensible, unshearable (Kirchhoff) rod.
    pub fn kirchhoff(twist: Profile, bend_y: Profile, bend_z: Profile) -> Self {
        Self {
            twist,
            bend_y,
            bend_z,
            stretch: None,
            shear_y: None,
            shear_z: None,
            covariance: None,
        }
    }

    /// The stretch and shear stiffnesses `[EA, GA_y, GA_z]`, each `None` when absent.
    pub fn extension(&self) -> [Option<&Profile>; 3] {
        [self.stretch.as_ref(), self.shear_y.as_ref(), self.shear_z.as_ref()]
    }
}

/// The cross-section, for internal loads and surface strain.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Section {
    /// Outer radius of the cross-section, m (> 0): the surface strain is taken there.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub radius: Option<f64>,
    /// The material's strain limit (dimensionless, > 0): a surface strain above it is
    /// flagged ([`crate::internal::strain_excess`]). Needs `radius`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_strain: Option<f64>,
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

/// How the rod moves (`[dynamics]`): what a dynamic model of it needs beyond its
/// stiffness (docs/MODEL.md, "Moving rods").
#[derive(Clone, Copy, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Dynamics {
    /// Uniform linear damping, 1/s (>= 0): a drag `-damping m v` on every element and
    /// the same rate on its angular velocity (the uniform damper of PyElastica).
    pub damping: f64,
    /// Mass per unit length, kg/m (> 0); default `[gravity] linear_density`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub linear_density: Option<f64>,
    /// Rotary inertia per unit length `rho [J, I_y, I_z]`, kg·m (each > 0); default a
    /// solid circular section of `[section] radius`: `rho A r^2 [1/2, 1/4, 1/4]`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotary_inertia: Option<[f64; 3]>,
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
    /// Cross-section (radius, strain limit); optional.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub section: Option<Section>,
    /// How it moves; optional (only `run --dynamics` and moving scenes read it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub dynamics: Option<Dynamics>,
    /// CLI defaults.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub discretisation: Option<Discretisation>,
    /// Tendons and chambers (`[[actuator]]` tables), in file order: the order of the
    /// values per sample (docs/MODEL.md, "Tendons and chambers").
    #[serde(default, rename = "actuator", skip_serializing_if = "Vec::is_empty")]
    pub actuators: Vec<Actuator>,
}

/// Most actuators a rod file may name (a tendon robot has 3 to 12; each is a term of
/// every sample point's solve).
pub const MAX_ACTUATORS: usize = 32;

/// What an actuator is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ActuatorKind {
    /// A tendon routed parallel to the backbone at `offset`, ending at the tip; its
    /// value is its tension, N (>= 0).
    Tendon,
    /// A pressure chamber: its value times `curvature` adds to the intrinsic strain
    /// between `from` and `to`.
    Chamber,
}

/// One `[[actuator]]` table of a rod file.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Actuator {
    /// Its name (in JointState messages, records and the viewer); default `a0`, `a1`,
    /// ... by position.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// `tendon` or `chamber`.
    pub kind: ActuatorKind,
    /// A tendon's offset from the centreline in the cross-section, `[y, z]`, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset: Option<[f64; 2]>,
    /// A chamber's intrinsic strain per unit of its value, `[twist, bend_y, bend_z]`,
    /// rad/m per unit.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub curvature: Option<[f64; 3]>,
    /// Where a chamber starts, m from the base (default 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub from: Option<f64>,
    /// Where a chamber ends, m from the base (default the rod's length).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub to: Option<f64>,
}

impl Actuator {
    /// A tendon at `offset = [y, z]` m.
    pub fn tendon(name: &str, offset: [f64; 2]) -> Self {
        Self {
            name: Some(name.to_owned()),
            kind: ActuatorKind::Tendon,
            offset: Some(offset),
            curvature: None,
            from: None,
            to: None,
        }
    }

    /// A chamber along the whole rod adding `curvature` (rad/m) per unit of its value.
    pub fn chamber(name: &str, curvature: [f64; 3]) -> Self {
        Self {
            name: Some(name.to_owned()),
            kind: ActuatorKind::Chamber,
            offset: None,
            curvature: Some(curvature),
            from: None,
            to: None,
        }
    }

    /// The tendon's offset in the body frame, `[0, y, z]` (zero for a chamber).
    pub fn offset_vector(&self) -> DVec3 {
        let [y, z] = self.offset.unwrap_or([0.0, 0.0]);
        DVec3::new(0.0, y, z)
    }

    /// A chamber's span, m: `from` (0) to `to` (`length`).
    pub fn span(&self, length: f64) -> (f64, f64) {
        (self.from.unwrap_or(0.0), self.to.unwrap_or(length))
    }
}

impl Rod {
    /// Parses and validates a rod file.
    pub fn from_toml_str(text: &str) -> Result<Self, RodError> {
        let rod: Rod = toml::from_str(text).map_err(|e| RodError::Syntax(crate::files::toml_error(text, &e)))?;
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
            stiffness: Stiffness::kirchhoff(
                Profile::Uniform(stiffness[0]),
                Profile::Uniform(stiffness[1]),
                Profile::Uniform(stiffness[2]),
            ),
            intrinsic: None,
            gravity: None,
            section: None,
            dynamics: None,
            discretisation: None,
            actuators: Vec::new(),
        };
        rod.validate()?;
        Ok(rod)
    }

    /// Replaces the twist and bending stiffness profiles (stretch and shear are kept;
    /// a stiffness covariance, which belonged to the old values, is dropped).
    pub fn with_stiffness(mut self, twist: Profile, bend_y: Profile, bend_z: Profile) -> Result<Self, RodError> {
        self.stiffness.twist = twist;
        self.stiffness.bend_y = bend_y;
        self.stiffness.bend_z = bend_z;
        self.stiffness.covariance = None;
        self.validate()?;
        Ok(self)
    }

    /// Sets the covariance of the stiffness parameters ([`Rod::stiffness_parameters`]),
    /// (N·m²)², as rows; it must be square of that size, symmetric and positive
    /// semi-definite.
    pub fn with_stiffness_covariance(mut self, covariance: Option<Vec<Vec<f64>>>) -> Result<Self, RodError> {
        self.stiffness.covariance = covariance;
        self.validate()?;
        Ok(self)
    }

    /// The stiffness parameters, N·m²: the values of `twist`, then `bend_y`, then
    /// `bend_z` (one for a uniform profile, one per station otherwise). The order of
    /// `stiffness.covariance`'s rows.
    pub fn stiffness_parameters(&self) -> Vec<f64> {
        let k = &self.stiffness;
        [&k.twist, &k.bend_y, &k.bend_z]
            .iter()
            .flat_map(|p| p.values().iter().copied())
            .collect()
    }

    /// The names of [`Rod::stiffness_parameters`]: `twist`, or `twist[i]` for station i.
    pub fn stiffness_parameter_names(&self) -> Vec<String> {
        let k = &self.stiffness;
        let mut names = Vec::new();
        for (name, p) in [("twist", &k.twist), ("bend_y", &k.bend_y), ("bend_z", &k.bend_z)] {
            match p {
                Profile::Uniform(_) => names.push(name.to_owned()),
                Profile::Stations(v) => names.extend((0..v.len()).map(|i| format!("{name}[{i}]"))),
            }
        }
        names
    }

    /// The same rod with other values of its stiffness parameters (same layout as
    /// [`Rod::stiffness_parameters`]); the stiffness covariance is kept.
    pub fn with_stiffness_parameters(&self, values: &[f64]) -> Result<Rod, RodError> {
        let mut rod = self.clone();
        let mut rest = values;
        let k = &mut rod.stiffness;
        for p in [&mut k.twist, &mut k.bend_y, &mut k.bend_z] {
            let n = p.values().len();
            if rest.len() < n {
                break;
            }
            let (head, tail) = rest.split_at(n);
            *p = if matches!(p, Profile::Uniform(_)) {
                Profile::Uniform(head[0])
            } else {
                Profile::Stations(head.to_vec())
            };
            rest = tail;
        }
        let expected = self.stiffness_parameters().len();
        if values.len() != expected {
            return Err(RodError::Invalid {
                key: "stiffness".into(),
                value: format!("{} parameters", values.len()),
                expected: format!("{expected} parameters (twist, bend_y, bend_z values)"),
            });
        }
        rod.validate()?;
        Ok(rod)
    }

    /// Sets the stretch and shear stiffnesses `EA`, `GA_y`, `GA_z` (N); `None` makes
    /// that strain zero (inextensible, unshearable).
    pub fn with_extension(
        mut self,
        stretch: Option<Profile>,
        shear_y: Option<Profile>,
        shear_z: Option<Profile>,
    ) -> Result<Self, RodError> {
        self.stiffness.stretch = stretch;
        self.stiffness.shear_y = shear_y;
        self.stiffness.shear_z = shear_z;
        self.validate()?;
        Ok(self)
    }

    /// Sets the cross-section: radius (m) and the strain limit.
    pub fn with_section(mut self, radius: Option<f64>, max_strain: Option<f64>) -> Result<Self, RodError> {
        self.section = Some(Section { radius, max_strain });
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
    ///
    /// The checks run in a fixed order (length, stiffness, section, intrinsic strain,
    /// gravity, discretisation) so the first problem reported is always the same one.
    pub fn validate(&self) -> Result<(), RodError> {
        if !(self.length.is_finite() && self.length > 0.0) {
            return Err(invalid(
                "length",
                self.length.to_string(),
                "must be a finite length in metres greater than 0",
            ));
        }
        self.validate_stiffness()?;
        if let Some(sec) = &self.section {
            validate_section(sec)?;
        }
        if let Some(h) = &self.intrinsic {
            validate_intrinsic(h)?;
        }
        if let Some(g) = &self.gravity {
            validate_gravity(g)?;
        }
        if let Some(d) = &self.dynamics {
            self.validate_dynamics(d)?;
        }
        if let Some(Discretisation { segments: Some(0), .. }) = self.discretisation {
            return Err(invalid("discretisation.segments", "0".into(), "must be 1 or more"));
        }
        self.validate_actuators()
    }

    /// Checks the `[[actuator]]` tables: each kind with its own keys, finite values,
    /// a tendon inside the section's radius, a chamber's span inside the rod, names
    /// unique.
    fn validate_actuators(&self) -> Result<(), RodError> {
        if self.actuators.len() > MAX_ACTUATORS {
            return Err(invalid(
                "actuator",
                format!("{} tables", self.actuators.len()),
                &format!("at most {MAX_ACTUATORS} actuators"),
            ));
        }
        let radius = self.section.and_then(|s| s.radius);
        for (i, a) in self.actuators.iter().enumerate() {
            let key = |k: &str| format!("actuator[{i}].{k}");
            let refuse = |k: &str, v: String, why: &str| Err(invalid(&key(k), v, why));
            let name = self.actuator_name(i);
            if name.is_empty() || name.len() > 64 || name.chars().any(|c| c.is_control() || c == ',') {
                return refuse(
                    "name",
                    format!("{name:?}"),
                    "must be 1 to 64 characters, no commas or control characters",
                );
            }
            if let Some(j) = (0..i).find(|&j| self.actuator_name(j) == name) {
                return refuse("name", format!("{name:?}"), &format!("is already actuator[{j}]'s name"));
            }
            match a.kind {
                ActuatorKind::Tendon => {
                    for (k, given) in [
                        ("curvature", a.curvature.is_some()),
                        ("from", a.from.is_some()),
                        ("to", a.to.is_some()),
                    ] {
                        if given {
                            return refuse(
                                k,
                                "given".into(),
                                "a tendon has no such key (it runs from the base to the tip)",
                            );
                        }
                    }
                    let Some(off) = a.offset else {
                        return refuse("offset", "missing".into(), "a tendon needs `offset = [y, z]` in m");
                    };
                    let r = DVec3::new(0.0, off[0], off[1]).length();
                    if !r.is_finite() {
                        return refuse("offset", format!("{off:?}"), "must be finite, in m");
                    }
                    if let Some(rad) = radius
                        && r > rad
                    {
                        return refuse(
                            "offset",
                            format!("{off:?}"),
                            &format!("is {r} m from the centreline, outside `section.radius` = {rad} m"),
                        );
                    }
                }
                ActuatorKind::Chamber => {
                    if a.offset.is_some() {
                        return refuse(
                            "offset",
                            "given".into(),
                            "a chamber has no offset: give its `curvature` per unit of its value",
                        );
                    }
                    let Some(c) = a.curvature else {
                        return refuse(
                            "curvature",
                            "missing".into(),
                            "a chamber needs `curvature = [twist, bend_y, bend_z]` in rad/m per unit",
                        );
                    };
                    if !c.iter().all(|x| x.is_finite()) {
                        return refuse("curvature", format!("{c:?}"), "must be finite, rad/m per unit");
                    }
                    let (from, to) = a.span(self.length);
                    if !(from.is_finite() && to.is_finite() && 0.0 <= from && from < to && to <= self.length) {
                        return refuse(
                            "from",
                            format!("{from} to {to}"),
                            &format!("the span must satisfy 0 <= from < to <= length ({} m)", self.length),
                        );
                    }
                }
            }
        }
        Ok(())
    }

    /// Actuator `i`'s name: its `name`, else `a<i>`.
    pub fn actuator_name(&self, i: usize) -> String {
        self.actuators[i].name.clone().unwrap_or_else(|| format!("a{i}"))
    }

    /// Adds an actuator (validated with the rest of the rod).
    pub fn with_actuator(mut self, actuator: Actuator) -> Result<Self, RodError> {
        self.actuators.push(actuator);
        self.validate()?;
        Ok(self)
    }

    /// Checks the stiffness block: bending and twist, then stretch and shear, then the
    /// covariance, whose size depends on the profiles so it must come last.
    fn validate_stiffness(&self) -> Result<(), RodError> {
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
        for (key, p) in [
            ("stiffness.stretch", &k.stretch),
            ("stiffness.shear_y", &k.shear_y),
            ("stiffness.shear_z", &k.shear_z),
        ] {
            if let Some(p) = p
                && !p.values().iter().all(|v| v.is_finite() && *v > 0.0)
            {
                return Err(invalid(
                    key,
                    p.describe(),
                    "every stretch or shear stiffness must be a finite number of N greater than 0 (leave the key out for an inextensible or unshearable rod)",
                ));
            }
        }
        if let Some(cov) = &k.covariance {
            let n = self.stiffness_parameters().len();
            crate::covariance::check_covariance(cov, n).map_err(|problem| {
                invalid(
                    "stiffness.covariance",
                    format!("{cov:?}"),
                    &format!(
                        "{problem}: it must be the {n} x {n} covariance of the stiffness values \
                         (twist, bend_y, bend_z, each per station), (N·m²)², symmetric positive semi-definite"
                    ),
                )
            })?;
        }
        Ok(())
    }

    /// Stiffness `[k_t, k_n, k_b]` (N·m²) at arc length `s` (m).
    pub fn stiffness_at(&self, s: f64) -> DVec3 {
        let u = s / self.length;
        let k = &self.stiffness;
        DVec3::new(k.twist.at(u), k.bend_y.at(u), k.bend_z.at(u))
    }

    /// Stretch and shear compliance `[1/EA, 1/GA_y, 1/GA_z]` (1/N) at arc length `s` (m);
    /// 0 for a strain the rod does not have.
    pub fn extension_compliance_at(&self, s: f64) -> DVec3 {
        let u = s / self.length;
        let c = |p: Option<&Profile>| p.map_or(0.0, |p| 1.0 / p.at(u));
        let [a, b, d] = self.stiffness.extension();
        DVec3::new(c(a), c(b), c(d))
    }

    /// True when the rod stretches or shears (any of `stretch`, `shear_y`, `shear_z` given).
    pub fn has_extension(&self) -> bool {
        self.stiffness.extension().iter().any(Option::is_some)
    }

    /// True when the stretch and shear stiffnesses are the same along the rod (or absent).
    pub fn has_uniform_extension(&self) -> bool {
        self.stiffness
            .extension()
            .iter()
            .all(|p| p.is_none_or(Profile::is_uniform))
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

    /// Mass per unit length (kg/m) when the rod has a `[gravity]` table.
    pub fn linear_density(&self) -> Option<f64> {
        self.gravity.map(|g| g.linear_density)
    }

    /// The gravitational acceleration of the rod file (m/s², base frame); zero without `[gravity]`.
    pub fn default_gravity(&self) -> DVec3 {
        self.gravity.map_or(DVec3::ZERO, |g| DVec3::from_array(g.acceleration))
    }

    /// The same rod with its weight under another gravity vector `g` (m/s², base frame):
    /// for an offline reference of a sample estimated with
    /// [`crate::Estimator::estimate_with_gravity`]. A rod without `[gravity]` is returned unchanged.
    pub fn under_gravity(&self, g: DVec3) -> Rod {
        let mut rod = self.clone();
        if let Some(grav) = &mut rod.gravity {
            grav.acceleration = g.to_array();
        }
        rod
    }

    /// Normalised positions `u = s/L` in `(0, 1)` where a profile has a kink.
    pub fn breakpoints(&self) -> Vec<f64> {
        let mut b: Vec<f64> = Vec::new();
        let k = &self.stiffness;
        for p in [&k.twist, &k.bend_y, &k.bend_z] {
            b.extend(p.breakpoints());
        }
        for p in k.extension().into_iter().flatten() {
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

/// The error for a rod value out of range, naming the key, the value and what was expected.
fn invalid(key: &str, value: String, expected: &str) -> RodError {
    RodError::Invalid {
        key: key.to_owned(),
        value,
        expected: expected.to_owned(),
    }
}

/// Checks the cross-section: a positive radius, and a positive strain limit that has a
/// radius to be measured at.
fn validate_section(sec: &Section) -> Result<(), RodError> {
    if let Some(r) = sec.radius
        && !(r.is_finite() && r > 0.0)
    {
        return Err(invalid(
            "section.radius",
            r.to_string(),
            "must be a finite radius in metres greater than 0",
        ));
    }
    if let Some(e) = sec.max_strain {
        if !(e.is_finite() && e > 0.0) {
            return Err(invalid(
                "section.max_strain",
                e.to_string(),
                "must be a finite strain (dimensionless, 0.05 = 5%) greater than 0",
            ));
        }
        if sec.radius.is_none() {
            return Err(invalid(
                "section.max_strain",
                e.to_string(),
                "needs `section.radius`: the surface strain is taken at that radius",
            ));
        }
    }
    Ok(())
}

/// Checks that every intrinsic strain value is finite (it may have any sign).
fn validate_intrinsic(h: &Intrinsic) -> Result<(), RodError> {
    for (key, p) in [
        ("intrinsic.twist", &h.twist),
        ("intrinsic.bend_y", &h.bend_y),
        ("intrinsic.bend_z", &h.bend_z),
    ] {
        if !p.values().iter().all(|v| v.is_finite()) {
            return Err(invalid(key, p.describe(), "intrinsic strain must be finite (rad/m)"));
        }
    }
    Ok(())
}

impl Rod {
    /// Checks `[dynamics]`: a finite damping rate, a positive mass (here or in
    /// `[gravity]`) and a positive rotary inertia (here or from `[section] radius`).
    fn validate_dynamics(&self, d: &Dynamics) -> Result<(), RodError> {
        if !(d.damping.is_finite() && d.damping >= 0.0) {
            return Err(invalid(
                "dynamics.damping",
                d.damping.to_string(),
                "must be a finite rate in 1/s, 0 or more",
            ));
        }
        if let Some(rho) = d.linear_density
            && !(rho.is_finite() && rho > 0.0)
        {
            return Err(invalid(
                "dynamics.linear_density",
                rho.to_string(),
                "must be a finite mass per length in kg/m greater than 0",
            ));
        }
        if let Some(j) = d.rotary_inertia
            && !j.iter().all(|v| v.is_finite() && *v > 0.0)
        {
            return Err(invalid(
                "dynamics.rotary_inertia",
                format!("{j:?}"),
                "must be three finite rotary inertias per length in kg·m, each greater than 0",
            ));
        }
        if d.linear_density.or(self.linear_density()).is_none_or(|rho| rho <= 0.0) {
            return Err(invalid(
                "dynamics.linear_density",
                "(absent)".into(),
                "a moving rod needs its mass: give `linear_density` here or in [gravity]",
            ));
        }
        if d.rotary_inertia.is_none() && self.section.and_then(|s| s.radius).is_none() {
            return Err(invalid(
                "dynamics.rotary_inertia",
                "(absent)".into(),
                "give `rotary_inertia` here or `[section] radius` (taken as a solid circular section)",
            ));
        }
        Ok(())
    }

    /// The `[dynamics]` table, when the rod file has one.
    pub fn dynamics(&self) -> Option<&Dynamics> {
        self.dynamics.as_ref()
    }

    /// Mass per length (kg/m) a moving rod has: `[dynamics] linear_density`, else
    /// `[gravity] linear_density`.
    pub fn moving_density(&self) -> Option<f64> {
        self.dynamics
            .and_then(|d| d.linear_density)
            .or(self.linear_density())
            .filter(|r| *r > 0.0)
    }

    /// Rotary inertia per length `rho [J, I_y, I_z]` (kg·m) of a moving rod:
    /// `[dynamics] rotary_inertia`, else a solid circle of `[section] radius`.
    pub fn rotary_inertia(&self) -> Option<DVec3> {
        if let Some(j) = self.dynamics.and_then(|d| d.rotary_inertia) {
            return Some(DVec3::from_array(j));
        }
        let (rho, r) = (self.moving_density()?, self.section?.radius?);
        Some(rho * r * r * DVec3::new(0.5, 0.25, 0.25))
    }
}

/// Checks self-weight: a finite, non-negative density and a finite acceleration.
fn validate_gravity(g: &Gravity) -> Result<(), RodError> {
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
    Ok(())
}

/// The world's gravity, m/s², along its -z (z up): what a base orientation turns into
/// gravity in the base frame ([`gravity_in_base`]).
pub const STANDARD_GRAVITY: f64 = 9.81;

/// Gravity in the base frame of a base turned by `q` in a world with z up
/// (`v_world = R v_base`): `R^T (0, 0, -9.81)` m/s² (`q` is normalised first).
pub fn gravity_in_base(q: glam::DQuat) -> DVec3 {
    q.normalize().inverse() * DVec3::new(0.0, 0.0, -STANDARD_GRAVITY)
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
        let e = err(&format!("length = 1\n{base}stretch = -5\n"));
        assert!(e.contains("stiffness.stretch") && e.contains("-5"), "{e}");
        let e = err(&format!("length = 1\n{base}shear_z = [1, 0]\n"));
        assert!(e.contains("stiffness.shear_z") && e.contains("[1.0, 0.0]"), "{e}");
        let e = err(&format!("length = 1\n{base}[section]\nradius = 0\n"));
        assert!(e.contains("section.radius"), "{e}");
        let e = err(&format!("length = 1\n{base}[section]\nmax_strain = 0.1\n"));
        assert!(
            e.contains("section.max_strain") && e.contains("needs `section.radius`"),
            "{e}"
        );
        let e = err(&format!(
            "length = 1\n{base}[section]\nradius = 0.01\nmax_strain = -1\n"
        ));
        assert!(e.contains("section.max_strain") && e.contains("-1"), "{e}");
    }

    #[test]
    fn stretch_and_shear_keys_parse_and_round_trip() {
        let text = "length = 2\n[stiffness]\ntwist = 1\nbend_y = 1\nbend_z = 1\nstretch = [100, 50]\nshear_y = 20\n[section]\nradius = 0.01\nmax_strain = 0.2\n";
        let rod = Rod::from_toml_str(text).unwrap();
        assert!(rod.has_extension() && !rod.has_uniform_extension());
        let c = rod.extension_compliance_at(1.0);
        assert!(
            (c.x - 1.0 / 75.0).abs() < 1e-15 && c.y == 1.0 / 20.0 && c.z == 0.0,
            "{c}"
        );
        assert_eq!(rod.breakpoints(), Vec::<f64>::new());
        assert_eq!(Rod::from_toml_str(&rod.to_toml_string()).unwrap(), rod);
        assert!(!Rod::uniform(1.0, [1.0; 3]).unwrap().has_extension());
    }
}
