//! The tip-load program: the force (N) and moment (N·m) applied at the tip,
//! base frame, as a function of time since the stream started.

use glam::DVec3;
use serde::Deserialize;

use super::SceneError;

/// One keyframe: the tip load at a time; linear in between, held after the last.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Keyframe {
    /// Time, s (keyframes in increasing time).
    pub t: f64,
    /// Tip force, N, base frame. Default 0.
    #[serde(default)]
    pub force: [f64; 3],
    /// Tip moment, N·m, base frame. Default 0.
    #[serde(default)]
    pub moment: [f64; 3],
}

/// The `[load]` table, chosen by `kind`.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case", deny_unknown_fields)]
pub enum LoadProgram {
    /// The same load all the time.
    Constant {
        /// Tip force, N. Default 0.
        #[serde(default)]
        force: [f64; 3],
        /// Tip moment, N·m. Default 0.
        #[serde(default)]
        moment: [f64; 3],
    },
    /// From one load to another in `duration_s`, then held.
    Ramp {
        /// Start force, N. Default 0.
        #[serde(default)]
        from_force: [f64; 3],
        /// Start moment, N·m. Default 0.
        #[serde(default)]
        from_moment: [f64; 3],
        /// End force, N. Default 0.
        #[serde(default)]
        to_force: [f64; 3],
        /// End moment, N·m. Default 0.
        #[serde(default)]
        to_moment: [f64; 3],
        /// Ramp time, s (> 0).
        duration_s: f64,
    },
    /// `mean + amplitude sin(2 pi f t + phase)` per component.
    Sine {
        /// Mean force, N. Default 0.
        #[serde(default)]
        mean_force: [f64; 3],
        /// Mean moment, N·m. Default 0.
        #[serde(default)]
        mean_moment: [f64; 3],
        /// Force amplitude, N. Default 0.
        #[serde(default)]
        amplitude_force: [f64; 3],
        /// Moment amplitude, N·m. Default 0.
        #[serde(default)]
        amplitude_moment: [f64; 3],
        /// Frequency, Hz (>= 0).
        frequency_hz: f64,
        /// Phase, rad. Default 0.
        #[serde(default)]
        phase: f64,
    },
    /// A load held from the start, then taken away at once at `at_s` (a rod let go:
    /// with `[dynamics]` it swings free; a quasi-static rod jumps straight).
    Release {
        /// Tip force held, N. Default 0.
        #[serde(default)]
        force: [f64; 3],
        /// Tip moment held, N·m. Default 0.
        #[serde(default)]
        moment: [f64; 3],
        /// When it is let go, s (>= 0).
        at_s: f64,
    },
    /// `mean + amplitude sin(phi(t))` with the frequency swept linearly from `from_hz`
    /// to `to_hz` over `duration_s`, then held at `to_hz` (the phase continuous).
    Sweep {
        /// Mean force, N. Default 0.
        #[serde(default)]
        mean_force: [f64; 3],
        /// Mean moment, N·m. Default 0.
        #[serde(default)]
        mean_moment: [f64; 3],
        /// Force amplitude, N. Default 0.
        #[serde(default)]
        amplitude_force: [f64; 3],
        /// Moment amplitude, N·m. Default 0.
        #[serde(default)]
        amplitude_moment: [f64; 3],
        /// Start frequency, Hz (>= 0).
        from_hz: f64,
        /// End frequency, Hz (>= 0).
        to_hz: f64,
        /// Sweep time, s (> 0).
        duration_s: f64,
    },
    /// Piecewise linear through keyframes (`[[load.keyframes]]`).
    Keyframes {
        /// At least one, in increasing time.
        keyframes: Vec<Keyframe>,
    },
}

fn v(a: [f64; 3]) -> DVec3 {
    DVec3::from_array(a)
}

/// `mean + amplitude s` of `[mean_force, mean_moment, amplitude_force, amplitude_moment]`.
fn oscillation([mean_force, mean_moment, amplitude_force, amplitude_moment]: [&[f64; 3]; 4], s: f64) -> (DVec3, DVec3) {
    (
        v(*mean_force) + v(*amplitude_force) * s,
        v(*mean_moment) + v(*amplitude_moment) * s,
    )
}

impl LoadProgram {
    /// The tip force and moment at time `t` (s), base frame.
    pub fn at(&self, t: f64) -> (DVec3, DVec3) {
        match self {
            LoadProgram::Constant { force, moment } => (v(*force), v(*moment)),
            LoadProgram::Ramp {
                from_force,
                from_moment,
                to_force,
                to_moment,
                duration_s,
            } => {
                let u = (t / duration_s).clamp(0.0, 1.0);
                (
                    v(*from_force).lerp(v(*to_force), u),
                    v(*from_moment).lerp(v(*to_moment), u),
                )
            }
            LoadProgram::Sine {
                mean_force,
                mean_moment,
                amplitude_force,
                amplitude_moment,
                frequency_hz,
                phase,
            } => {
                let s = (std::f64::consts::TAU * frequency_hz * t + phase).sin();
                oscillation([mean_force, mean_moment, amplitude_force, amplitude_moment], s)
            }
            LoadProgram::Release { force, moment, at_s } => {
                if t < *at_s {
                    (v(*force), v(*moment))
                } else {
                    (DVec3::ZERO, DVec3::ZERO)
                }
            }
            LoadProgram::Sweep {
                mean_force,
                mean_moment,
                amplitude_force,
                amplitude_moment,
                from_hz,
                to_hz,
                duration_s,
            } => {
                let swept = t.clamp(0.0, *duration_s);
                let cycles =
                    from_hz * swept + 0.5 * (to_hz - from_hz) * swept * swept / duration_s + to_hz * (t - swept);
                oscillation(
                    [mean_force, mean_moment, amplitude_force, amplitude_moment],
                    (std::f64::consts::TAU * cycles).sin(),
                )
            }
            LoadProgram::Keyframes { keyframes: k } => {
                let i = k.partition_point(|f| f.t <= t);
                if i == 0 {
                    return (v(k[0].force), v(k[0].moment));
                }
                if i == k.len() {
                    let last = k[k.len() - 1];
                    return (v(last.force), v(last.moment));
                }
                let (a, b) = (k[i - 1], k[i]);
                let u = (t - a.t) / (b.t - a.t);
                (v(a.force).lerp(v(b.force), u), v(a.moment).lerp(v(b.moment), u))
            }
        }
    }

    /// Checks every value; the error names the key and the value.
    pub fn validate(&self) -> Result<(), SceneError> {
        let duration = |d: f64| match d.is_finite() && d > 0.0 {
            true => Ok(()),
            false => Err(invalid(
                "duration_s",
                d.to_string(),
                "must be a time in s greater than 0",
            )),
        };
        let frequency = |key: &str, hz: f64| match hz.is_finite() && hz >= 0.0 {
            true => Ok(()),
            false => Err(invalid(key, hz.to_string(), "must be 0 or more Hz")),
        };
        let oscillation_finite = |a: [&[f64; 3]; 4]| -> Result<(), SceneError> {
            for (key, v) in ["mean_force", "mean_moment", "amplitude_force", "amplitude_moment"]
                .into_iter()
                .zip(a)
            {
                finite(key, v)?;
            }
            Ok(())
        };
        match self {
            LoadProgram::Constant { force, moment } => {
                finite("force", force)?;
                finite("moment", moment)
            }
            LoadProgram::Ramp {
                from_force,
                from_moment,
                to_force,
                to_moment,
                duration_s,
            } => {
                finite("from_force", from_force)?;
                finite("from_moment", from_moment)?;
                finite("to_force", to_force)?;
                finite("to_moment", to_moment)?;
                duration(*duration_s)
            }
            LoadProgram::Sine {
                mean_force,
                mean_moment,
                amplitude_force,
                amplitude_moment,
                frequency_hz,
                phase,
            } => {
                oscillation_finite([mean_force, mean_moment, amplitude_force, amplitude_moment])?;
                frequency("frequency_hz", *frequency_hz)?;
                if !phase.is_finite() {
                    return Err(invalid("phase", phase.to_string(), "must be finite (rad)"));
                }
                Ok(())
            }
            LoadProgram::Release { force, moment, at_s } => {
                finite("force", force)?;
                finite("moment", moment)?;
                if !(at_s.is_finite() && *at_s >= 0.0) {
                    return Err(invalid("at_s", at_s.to_string(), "must be a time in s, 0 or more"));
                }
                Ok(())
            }
            LoadProgram::Sweep {
                mean_force,
                mean_moment,
                amplitude_force,
                amplitude_moment,
                from_hz,
                to_hz,
                duration_s,
            } => {
                oscillation_finite([mean_force, mean_moment, amplitude_force, amplitude_moment])?;
                frequency("from_hz", *from_hz)?;
                frequency("to_hz", *to_hz)?;
                duration(*duration_s)
            }
            LoadProgram::Keyframes { keyframes } => validate_keyframes(keyframes),
        }
    }
}

/// A `load.` key's value outside what it can be.
fn invalid(key: &str, value: String, expected: &str) -> SceneError {
    SceneError::Invalid {
        key: format!("load.{key}"),
        value,
        expected: expected.to_owned(),
    }
}

/// Three finite numbers.
fn finite(key: &str, a: &[f64; 3]) -> Result<(), SceneError> {
    match a.iter().all(|x| x.is_finite()) {
        true => Ok(()),
        false => Err(invalid(key, format!("{a:?}"), "must be three finite numbers")),
    }
}

/// At least one keyframe, finite, in increasing time.
fn validate_keyframes(keyframes: &[Keyframe]) -> Result<(), SceneError> {
    if keyframes.is_empty() {
        return Err(invalid("keyframes", "[]".into(), "needs at least one keyframe"));
    }
    for (i, k) in keyframes.iter().enumerate() {
        finite(&format!("keyframes[{i}].force"), &k.force)?;
        finite(&format!("keyframes[{i}].moment"), &k.moment)?;
        if !k.t.is_finite() || (i > 0 && k.t <= keyframes[i - 1].t) {
            return Err(invalid(
                &format!("keyframes[{i}].t"),
                k.t.to_string(),
                "times must be finite and increasing",
            ));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn programs_evaluate() {
        let ramp = LoadProgram::Ramp {
            from_force: [0.0; 3],
            from_moment: [0.0; 3],
            to_force: [0.0, 2.0, 0.0],
            to_moment: [0.0; 3],
            duration_s: 2.0,
        };
        assert_eq!(ramp.at(1.0).0, DVec3::new(0.0, 1.0, 0.0));
        assert_eq!(ramp.at(5.0).0, DVec3::new(0.0, 2.0, 0.0));
        let k: LoadProgram = toml::from_str(
            "kind = \"keyframes\"\n[[keyframes]]\nt = 0\nforce = [0, 0, 0]\n[[keyframes]]\nt = 1\nforce = [0, 0, 4]\n",
        )
        .unwrap();
        assert_eq!(k.at(0.25).0, DVec3::new(0.0, 0.0, 1.0));
        assert_eq!(k.at(-1.0).0, DVec3::ZERO);
        assert_eq!(k.at(9.0).0, DVec3::new(0.0, 0.0, 4.0));
        let release: LoadProgram = toml::from_str("kind = \"release\"\nforce = [0, 0, 2]\nat_s = 1.0\n").unwrap();
        assert_eq!(release.at(0.999).0, DVec3::new(0.0, 0.0, 2.0));
        assert_eq!(release.at(1.0).0, DVec3::ZERO);
        // The sweep's phase is the integral of its frequency: 2 pi (f0 t + (f1 - f0) t^2 / 2T),
        // then f1 past the end; a quarter cycle past the end it is at its peak.
        let sweep: LoadProgram = toml::from_str(
            "kind = \"sweep\"\namplitude_force = [0, 0, 1]\nfrom_hz = 1.0\nto_hz = 3.0\nduration_s = 2.0\n",
        )
        .unwrap();
        // At t = 2: 1 * 2 + 0.5 * 2 * 4 / 2 = 4 cycles; then 3 Hz: a quarter cycle in 1/12 s.
        assert!(sweep.at(2.0).0.z.abs() < 1e-12);
        assert!((sweep.at(2.0 + 1.0 / 12.0).0.z - 1.0).abs() < 1e-12);
        assert!((sweep.at(0.25).0.z - (std::f64::consts::TAU * (0.25 + 0.5 * 2.0 * 0.0625 / 2.0)).sin()).abs() < 1e-15);
        let bad: Result<LoadProgram, _> = toml::from_str("kind = \"constant\"\nforse = [0, 0, 0]\n");
        assert!(bad.unwrap_err().to_string().contains("forse"));
    }
}
