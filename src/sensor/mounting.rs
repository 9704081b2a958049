//! Sensor-to-rod mounting: the tare, the sign convention, and the rigid
//! transform from the sensor's origin and axes to the rod base p0 and its
//! axes (docs/MODEL.md, frames and signs), read from a calibration file (`calib/README.md`).
//!
//! Per sample, in this order (no allocation):
//!
//! 1. tare: `f = f_s - tare.force`, `m = m_s - tare.moment` (sensor frame);
//! 2. sign: both negated when the sensor reports the wrench it applies to the rod;
//! 3. moment about p0: `m_p0 = m - r x f`, with `r` = p0 - sensor origin (sensor axes);
//! 4. rotation into base axes: `f_b = R f`, `m_b = R m_p0`.

use std::path::Path;

use glam::{DMat3, DVec3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::sample::SensorWrench;
use crate::wrench::BaseWrench;

/// How far from orthonormal (max entry of |RᵀR - I|) a mounting rotation may be.
pub use crate::shape::TYPED_ROTATION_TOLERANCE as ROTATION_TOLERANCE;

/// A calibration file or value that cannot be used.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum MountingError {
    /// The file could not be read.
    #[error("calibration file {path}: {message}")]
    Io {
        /// The path given.
        path: String,
        /// The operating system's message.
        message: String,
    },
    /// Not valid TOML, an unknown key, a missing key or a value of the wrong type.
    #[error("calibration file: {0}")]
    Syntax(String),
    /// A key has a value outside what it can be.
    #[error("calibration file: `{key}` = {value}: {expected}")]
    Invalid {
        /// The key, dotted (`mounting.rotation`).
        key: String,
        /// The value found.
        value: String,
        /// What it must be.
        expected: String,
    },
}

/// Which wrench the sensor reports.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum SignConvention {
    /// The wrench the rod (and its clamp) applies to the sensor: same sign as [`BaseWrench`].
    OnSensor,
    /// The wrench the sensor applies to the rod: negated.
    OnRod,
}

/// The `[mounting]` table.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct MountingTable {
    /// Rotation R from sensor axes to base axes, as three rows: `v_base = R v_sensor`
    /// (so row i is base axis i in sensor coordinates). Proper orthonormal. Default identity.
    #[serde(default = "identity_rows")]
    pub rotation: [[f64; 3]; 3],
    /// Position of the rod base point p0 relative to the sensor origin, m, sensor axes. Default 0.
    #[serde(default)]
    pub offset: [f64; 3],
    /// Which wrench the sensor reports (`on-sensor` or `on-rod`). Required: a wrong sign
    /// mirrors every shape, so it is never guessed.
    pub sign: SignConvention,
    /// The sensor's frame name (ROS `frame_id`): the base frame's parent on
    /// `/tf_static`, and the frame a `ros2:` sensor's messages must be in.
    /// Default [`DEFAULT_SENSOR_FRAME`].
    #[serde(default = "default_frame")]
    pub frame: String,
}

/// The sensor's frame name when the calibration gives none.
pub const DEFAULT_SENSOR_FRAME: &str = "ft_sensor";

fn default_frame() -> String {
    DEFAULT_SENSOR_FRAME.to_owned()
}

fn identity_rows() -> [[f64; 3]; 3] {
    [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
}

/// The `[tare]` table: the sensor's reading with nothing the estimator models on it
/// (bias), subtracted from every reading before anything else.
#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TareTable {
    /// Force bias, N, sensor axes. Default 0.
    #[serde(default)]
    pub force: [f64; 3],
    /// Moment bias about the sensor origin, N·m, sensor axes. Default 0.
    #[serde(default)]
    pub moment: [f64; 3],
}

/// The `[ati]` table: the counts per unit of an ATI Net F/T or Axia (its `cfgcpf` and
/// `cfgcpt` when its units are N and N·m), used instead of reading the device's
/// `/netftapi2.xml`. Other sensors ignore it.
#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct AtiTable {
    /// Counts per newton, greater than 0. No default: a wrong value scales every force.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub counts_per_force: Option<f64>,
    /// Counts per newton-metre, greater than 0. No default.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub counts_per_torque: Option<f64>,
}

/// The `[noise]` table: the covariance of one reading's noise, sensor axes, the moment
/// about the sensor origin (rows and columns `fx, fy, fz, mx, my, mz`; N², N²·m, N²·m²).
/// Either the full matrix or the standard deviations of independent components, not
/// both. Written by `rodshape calibrate tare`, or by hand from the sensor's datasheet.
#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct NoiseTable {
    /// The 6 x 6 covariance, rows; symmetric positive semi-definite.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub covariance: Option<[[f64; 6]; 6]>,
    /// Standard deviations of independent components, N and N·m (>= 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma: Option<[f64; 6]>,
}

impl NoiseTable {
    /// The covariance (sensor axes), from whichever key is given; `None` when neither.
    pub fn matrix(&self) -> Option<[[f64; 6]; 6]> {
        self.covariance.or_else(|| self.sigma.map(crate::covariance::diagonal))
    }
}

/// A calibration file: `[mounting]` (required), `[tare]`, `[noise]` and `[ati]` (optional).
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Calibration {
    /// The sensor-to-base transform and sign.
    pub mounting: MountingTable,
    /// The bias; all zero when absent.
    #[serde(default)]
    pub tare: TareTable,
    /// The sensor's noise; absent: not known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub noise: Option<NoiseTable>,
    /// ATI counts per unit; absent: read from the device.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ati: Option<AtiTable>,
    /// Where the `[tare]` came from (written by `rodshape calibrate tare --calib`); the
    /// estimator does not read it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tare_source: Option<TareSource>,
}

/// The `[tare_source]` table `rodshape calibrate tare --calib` writes beside the `[tare]`
/// it computed: the recording it came from and the tare that recording's wrenches were
/// mounted with, so a second run on the same recording recovers the raw readings (and
/// gives the same file) instead of applying the bias again.
#[derive(Clone, Debug, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TareSource {
    /// A fingerprint of the recording's wrenches (`fnv1a64:` and 16 hex digits).
    pub recording: String,
    /// The force tare the recording was mounted with, N, sensor axes.
    pub force: [f64; 3],
    /// The moment tare the recording was mounted with, N·m, sensor axes.
    pub moment: [f64; 3],
}

impl Calibration {
    /// Parses and validates a calibration file's text.
    pub fn from_toml_str(text: &str) -> Result<Self, MountingError> {
        let c: Calibration =
            toml::from_str(text).map_err(|e| MountingError::Syntax(crate::files::toml_error(text, &e)))?;
        c.validate()?;
        Ok(c)
    }

    /// Reads and validates a calibration file.
    pub fn from_file(path: &Path) -> Result<Self, MountingError> {
        let text = crate::files::read_to_string_bounded(path, crate::files::MAX_SMALL_FILE).map_err(|e| {
            MountingError::Io {
                path: path.display().to_string(),
                message: e.to_string(),
            }
        })?;
        Self::from_toml_str(&text)
    }

    /// The ATI counts per unit of the `[ati]` table: `None` without the table; an
    /// error naming the key when only one of the two is given.
    pub fn ati_counts(&self) -> Result<Option<crate::sensor::ati::CountsPerUnit>, MountingError> {
        let Some(a) = self.ati else { return Ok(None) };
        let missing = |key: &str| MountingError::Invalid {
            key: key.to_owned(),
            value: "(absent)".to_owned(),
            expected: "needed with the other counts-per-unit value: both or neither".to_owned(),
        };
        let force = a.counts_per_force.ok_or_else(|| missing("ati.counts_per_force"))?;
        let torque = a.counts_per_torque.ok_or_else(|| missing("ati.counts_per_torque"))?;
        crate::sensor::ati::CountsPerUnit::new(force, torque)
            .map(Some)
            .map_err(|e| MountingError::Invalid {
                key: format!("ati.{}", e.field().unwrap_or("counts")),
                value: match e.field() {
                    Some("counts_per_force") => force.to_string(),
                    _ => torque.to_string(),
                },
                expected: "must be a finite number of counts per unit greater than 0 (never guessed)".to_owned(),
            })
    }

    /// Checks every value; the error names the key and the value.
    pub fn validate(&self) -> Result<(), MountingError> {
        let invalid = |key: &str, value: String, expected: &str| MountingError::Invalid {
            key: key.to_owned(),
            value,
            expected: expected.to_owned(),
        };
        let m = &self.mounting;
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !m.rotation.iter().all(|r| finite(r)) {
            return Err(invalid(
                "mounting.rotation",
                format!("{:?}", m.rotation),
                "must be finite",
            ));
        }
        let r = rows_to_mat(&m.rotation);
        let err = crate::shape::orthonormality_error(&r);
        if err.is_nan() || err > ROTATION_TOLERANCE || r.determinant() <= 0.0 {
            return Err(invalid(
                "mounting.rotation",
                format!("{:?}", m.rotation),
                &format!(
                    "must be a rotation: orthonormal rows (within {ROTATION_TOLERANCE:e}) and determinant +1 \
                     (found |RᵀR - I| = {err:.1e}, det = {:.6}); a mirrored sensor is a sign or axis error",
                    r.determinant()
                ),
            ));
        }
        let f = &m.frame;
        if f.is_empty() || f.starts_with('/') || !f.chars().all(|c| c.is_ascii_alphanumeric() || "_/".contains(c)) {
            return Err(invalid(
                "mounting.frame",
                format!("{f:?}"),
                "must be a ROS frame id: letters, digits, _ and /, not starting with /",
            ));
        }
        for (key, v) in [
            ("mounting.offset", &m.offset),
            ("tare.force", &self.tare.force),
            ("tare.moment", &self.tare.moment),
            (
                "tare_source.force",
                self.tare_source.as_ref().map_or(&[0.0; 3], |t| &t.force),
            ),
            (
                "tare_source.moment",
                self.tare_source.as_ref().map_or(&[0.0; 3], |t| &t.moment),
            ),
        ] {
            if !finite(v) {
                return Err(invalid(key, format!("{v:?}"), "must be three finite numbers"));
            }
        }
        if let Some(noise) = &self.noise {
            match (noise.covariance, noise.sigma) {
                (Some(_), Some(_)) => {
                    return Err(invalid(
                        "noise",
                        "covariance and sigma".into(),
                        "give either `covariance` (6 x 6) or `sigma` (6 standard deviations), not both",
                    ));
                }
                (None, None) => {
                    return Err(invalid(
                        "noise",
                        "(empty)".into(),
                        "needs `covariance` (6 x 6, N², N²·m, N²·m²) or `sigma` (6 standard deviations, N and N·m)",
                    ));
                }
                (Some(c), None) => {
                    crate::covariance::check_covariance6(&c).map_err(|problem| {
                        invalid(
                            "noise.covariance",
                            format!("{c:?}"),
                            &format!("{problem}: it must be a covariance (symmetric positive semi-definite)"),
                        )
                    })?;
                }
                (None, Some(s)) => {
                    if !s.iter().all(|v| v.is_finite() && *v >= 0.0) {
                        return Err(invalid(
                            "noise.sigma",
                            format!("{s:?}"),
                            "must be six finite standard deviations, 0 or more (N, N·m)",
                        ));
                    }
                }
            }
        }
        self.ati_counts()?;
        Ok(())
    }
}

fn rows_to_mat(rows: &[[f64; 3]; 3]) -> DMat3 {
    DMat3::from_cols_array_2d(rows).transpose()
}

/// The mounting applied per sample: [`SensorWrench`] in, [`BaseWrench`] out.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mounting {
    rotation: DMat3,
    offset: DVec3,
    sign: f64,
    tare: SensorWrench,
}

impl Default for Mounting {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Mounting {
    /// The sensor is at p0 with the base's axes, reports the wrench on itself, no bias.
    pub const IDENTITY: Self = Self {
        rotation: DMat3::IDENTITY,
        offset: DVec3::ZERO,
        sign: 1.0,
        tare: SensorWrench::ZERO,
    };

    /// The mounting of a validated calibration.
    pub fn from_calibration(c: &Calibration) -> Result<Self, MountingError> {
        c.validate()?;
        Ok(Self {
            rotation: rows_to_mat(&c.mounting.rotation),
            offset: DVec3::from_array(c.mounting.offset),
            sign: match c.mounting.sign {
                SignConvention::OnSensor => 1.0,
                SignConvention::OnRod => -1.0,
            },
            tare: SensorWrench {
                force: DVec3::from_array(c.tare.force),
                moment: DVec3::from_array(c.tare.moment),
            },
        })
    }

    /// Parses a calibration file's text.
    pub fn from_toml_str(text: &str) -> Result<Self, MountingError> {
        Self::from_calibration(&Calibration::from_toml_str(text)?)
    }

    /// Reads a calibration file.
    pub fn from_file(path: &Path) -> Result<Self, MountingError> {
        Self::from_calibration(&Calibration::from_file(path)?)
    }

    /// Replaces the tare (e.g. the mean of readings taken with the rod unloaded and weightless).
    pub fn with_tare(mut self, tare: SensorWrench) -> Self {
        self.tare = tare;
        self
    }

    /// The tare, sensor frame.
    pub fn tare(&self) -> SensorWrench {
        self.tare
    }

    /// R, from sensor axes to base axes (`v_base = R v_sensor`).
    pub fn rotation(&self) -> DMat3 {
        self.rotation
    }

    /// p0 relative to the sensor origin, m, sensor axes.
    pub fn offset(&self) -> DVec3 {
        self.offset
    }

    /// The base frame in the sensor frame, as a transform `v_sensor = Rᵀ v_base + offset`:
    /// its rotation `Rᵀ` and translation `offset` (what `/tf_static` publishes).
    pub fn base_in_sensor(&self) -> (DMat3, DVec3) {
        (self.rotation.transpose(), self.offset)
    }

    /// The linear part of [`Mounting::apply`] as a 6 x 6 matrix `M` (rows of the base
    /// wrench, columns of the reading; the tare does not enter):
    /// `M = sign [[R, 0], [-R [r x], R]]`.
    pub fn linear_map(&self) -> [[f64; 6]; 6] {
        let mut m = [[0.0; 6]; 6];
        for c in 0..6 {
            let mut e = [0.0; 6];
            e[c] = 1.0;
            let unit = SensorWrench::from_array(e);
            let zero = SensorWrench::ZERO;
            let shifted = |w: SensorWrench| SensorWrench {
                force: w.force + self.tare.force,
                moment: w.moment + self.tare.moment,
            };
            let col = self.apply(&shifted(unit)).to_array();
            let base = self.apply(&shifted(zero)).to_array();
            for r in 0..6 {
                m[r][c] = col[r] - base[r];
            }
        }
        m
    }

    /// A covariance of readings (sensor axes, moment about the sensor origin) as the
    /// covariance of the base wrench it gives: `M C M^T`.
    pub fn base_covariance(&self, sensor: &[[f64; 6]; 6]) -> [[f64; 6]; 6] {
        congruence(&self.linear_map(), sensor)
    }

    /// The inverse of [`Mounting::base_covariance`]: a base-wrench covariance (as
    /// measured on mounted recordings) as the covariance of the readings.
    pub fn sensor_covariance(&self, base: &[[f64; 6]; 6]) -> [[f64; 6]; 6] {
        // M^-1 = sign [[R^T, 0], [[r x] R^T, R^T]]: the same map as reading_for without the tare.
        let mut inv = [[0.0; 6]; 6];
        for c in 0..6 {
            let mut e = [0.0; 6];
            e[c] = 1.0;
            let w = self.reading_for(&BaseWrench::from_array(e)).to_array();
            let z = self.reading_for(&BaseWrench::ZERO).to_array();
            for r in 0..6 {
                inv[r][c] = w[r] - z[r];
            }
        }
        congruence(&inv, base)
    }

    /// Turns one reading into the base wrench. Allocates nothing; a non-finite
    /// reading gives a non-finite wrench, which [`BaseWrench::validate`] rejects.
    pub fn apply(&self, reading: &SensorWrench) -> BaseWrench {
        let f = (reading.force - self.tare.force) * self.sign;
        let m = (reading.moment - self.tare.moment) * self.sign;
        let m_p0 = m - self.offset.cross(f);
        BaseWrench::new(self.rotation * f, self.rotation * m_p0)
    }

    /// The reading a sensor mounted like this would report for a base wrench
    /// (the inverse of [`Mounting::apply`]; used by the simulator).
    pub fn reading_for(&self, wrench: &BaseWrench) -> SensorWrench {
        let rt = self.rotation.transpose();
        let f = rt * wrench.force;
        let m = rt * wrench.moment + self.offset.cross(f);
        SensorWrench {
            force: f * self.sign + self.tare.force,
            moment: m * self.sign + self.tare.moment,
        }
    }
}

/// `A C A^T`, symmetrised.
#[allow(clippy::needless_range_loop)] // indices as in the matrix formulas
fn congruence(a: &[[f64; 6]; 6], c: &[[f64; 6]; 6]) -> [[f64; 6]; 6] {
    let mut out = [[0.0; 6]; 6];
    for i in 0..6 {
        for j in 0..6 {
            out[i][j] = (0..6)
                .map(|k| (0..6).map(|l| a[i][k] * c[k][l] * a[j][l]).sum::<f64>())
                .sum();
        }
    }
    for i in 0..6 {
        for j in 0..i {
            let v = 0.5 * (out[i][j] + out[j][i]);
            out[i][j] = v;
            out[j][i] = v;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_maps_to_the_base_frame_and_back() {
        let text = "[mounting]\nrotation = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]\noffset = [0.01, -0.02, 0.05]\nsign = \"on-rod\"\n[tare]\nforce = [0.3, 0, 0]\n[noise]\nsigma = [0.01, 0.02, 0.03, 0.001, 0.002, 0.003]\n";
        let c = Calibration::from_toml_str(text).unwrap();
        let m = Mounting::from_calibration(&c).unwrap();
        let sensor = c.noise.unwrap().matrix().unwrap();
        let base = m.base_covariance(&sensor);
        // Independent check: the covariance of mapped samples is M C M^T; the base fx is
        // minus the sensor z force (sign on-rod, R maps sensor z to base x).
        assert!((base[0][0] - 0.03f64.powi(2)).abs() < 1e-18, "{:?}", base[0]);
        let back = m.sensor_covariance(&base);
        for i in 0..6 {
            for j in 0..6 {
                assert!((back[i][j] - sensor[i][j]).abs() < 1e-15, "{i}{j}");
            }
        }
        let e = err(
            "[mounting]\nsign = \"on-rod\"\n[noise]\ncovariance = [[1, 2, 0, 0, 0, 0], [2, 1, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0], [0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 0, 1]]\n",
        );
        assert!(
            e.contains("noise.covariance") && e.contains("not positive semi-definite"),
            "{e}"
        );
        let e = err("[mounting]\nsign = \"on-rod\"\n[noise]\nsigma = [1, 1, 1, 1, 1, -1]\n");
        assert!(e.contains("noise.sigma"), "{e}");
        let e = err("[mounting]\nsign = \"on-rod\"\n[noise]\n");
        assert!(e.contains("noise"), "{e}");
    }

    const EXAMPLE: &str = include_str!("../../calib/example-calib.toml");

    #[test]
    fn the_example_file_is_valid() {
        Mounting::from_toml_str(EXAMPLE).unwrap();
    }

    #[test]
    fn ati_counts_are_optional_and_round_trip() {
        let c = Calibration::from_toml_str(EXAMPLE).unwrap();
        assert_eq!(c.ati_counts().unwrap(), None);
        let text = "[mounting]\nsign = \"on-sensor\"\n[ati]\ncounts_per_force = 1000000\ncounts_per_torque = 2e6\n";
        let c = Calibration::from_toml_str(text).unwrap();
        let counts = c.ati_counts().unwrap().unwrap();
        assert_eq!((counts.counts_per_force(), counts.counts_per_torque()), (1e6, 2e6));
        let back = Calibration::from_toml_str(&toml::to_string(&c).unwrap()).unwrap();
        assert_eq!(back, c);
    }

    #[test]
    fn identity_passes_readings_through() {
        let w = SensorWrench::from_array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(Mounting::IDENTITY.apply(&w).to_array(), w.to_array());
    }

    #[test]
    fn offset_moves_the_moment_to_p0() {
        // p0 sits 0.1 m along the sensor z-axis; a force along x at p0 reads as a moment about y at the sensor.
        let m = Mounting::from_toml_str("[mounting]\noffset = [0, 0, 0.1]\nsign = \"on-sensor\"\n").unwrap();
        let at_sensor = SensorWrench::from_array([2.0, 0.0, 0.0, 0.0, 0.2, 0.0]);
        let b = m.apply(&at_sensor);
        assert!((b.moment - DVec3::ZERO).length() < 1e-15, "{b:?}");
        assert_eq!(b.force, DVec3::new(2.0, 0.0, 0.0));
    }

    #[test]
    fn rotation_sign_and_tare_in_order_and_inverse() {
        let text = r#"
[mounting]
rotation = [[0, 0, 1], [0, 1, 0], [-1, 0, 0]]
offset = [0.01, -0.02, 0.05]
sign = "on-rod"
[tare]
force = [0.3, -0.1, 0.2]
moment = [0.01, 0.0, -0.02]
"#;
        let m = Mounting::from_toml_str(text).unwrap();
        let reading = SensorWrench::from_array([0.3, -0.1, 5.2, 0.01, 0.0, -0.02]);
        let b = m.apply(&reading);
        // Tare leaves f_s = (0, 0, 5); sign gives (0, 0, -5); R maps sensor z to base x.
        assert!((b.force - DVec3::new(-5.0, 0.0, 0.0)).length() < 1e-12, "{b:?}");
        let w = BaseWrench::from_array([0.5, -1.0, 2.0, 0.1, -0.2, 0.3]);
        let back = m.apply(&m.reading_for(&w));
        assert!((back.force - w.force).length() < 1e-12 && (back.moment - w.moment).length() < 1e-12);
    }

    fn err(text: &str) -> String {
        Mounting::from_toml_str(text).unwrap_err().to_string()
    }

    #[test]
    fn errors_name_the_key_and_value() {
        let e = err("[mounting]\nsign = \"on-sensor\"\nrotation = [[1, 0, 0], [0, 1, 0], [0, 0, -1]]\n");
        assert!(
            e.contains("mounting.rotation") && e.contains("-1.0") && e.contains("det"),
            "{e}"
        );
        let e = err("[mounting]\nsign = \"on-sensor\"\nrotation = [[1, 0.1, 0], [0, 1, 0], [0, 0, 1]]\n");
        assert!(e.contains("mounting.rotation") && e.contains("orthonormal"), "{e}");
        let e = err("[mounting]\nsign = \"on-sensor\"\noffset = [0, nan, 0]\n");
        assert!(e.contains("mounting.offset") && e.contains("NaN"), "{e}");
        let e = err("[mounting]\nsign = \"on-sensor\"\n[tare]\nforce = [0, 0, inf]\n");
        assert!(e.contains("tare.force"), "{e}");
        let e = err("[mounting]\nsign = \"up\"\n");
        assert!(e.contains("up") && e.contains("on-sensor"), "{e}");
        let e = err("[mounting]\n");
        assert!(e.contains("sign"), "{e}");
        let e = err("[mounting]\nsign = \"on-rod\"\nframe = \"/ft\"\n");
        assert!(e.contains("mounting.frame") && e.contains("/ft"), "{e}");
        let e = err("[mounting]\nsign = \"on-rod\"\nofset = [0, 0, 0]\n");
        assert!(e.contains("unknown field `ofset`"), "{e}");
        let e = err("[mounting]\nsign = \"on-rod\"\noffset = [0, 0]\n");
        assert!(e.contains("offset") || e.contains("3"), "{e}");
        let e = err("[mounting]\nsign = \"on-rod\"\n[ati]\ncounts_per_force = 0\ncounts_per_torque = 1e6\n");
        assert!(e.contains("ati.counts_per_force") && e.contains("= 0"), "{e}");
        let e = err("[mounting]\nsign = \"on-rod\"\n[ati]\ncounts_per_force = 1e6\n");
        assert!(e.contains("ati.counts_per_torque") && e.contains("absent"), "{e}");
        let e = err("[mounting]\nsign = \"on-rod\"\n[ati]\ncounts_per_newton = 1e6\n");
        assert!(e.contains("counts_per_newton"), "{e}");
        let e = Mounting::from_file(Path::new("/nonexistent/calib.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/calib.toml"), "{e}");
    }
}
