//! Simulated sensors: a scene (rod, tip-load program, sensor effects) played as
//! the firmware of a Bota or Robotiq sensor, on a pseudo-terminal
//! ([`pty::PtySimulator`], what `firmware-sim` runs) or in-process without one
//! ([`source::SimulatedSensor`], the daemon's embedded default).
//!
//! The true base wrench of each sample comes from the tip load by solving the
//! small boundary problem `m_b = m_t + p_tip(w) x f_t (+ weight)` with a few
//! warm-started Newton steps around the estimator ([`solver::TipLoadSolver`]).
//! Every sensor effect is off unless the scene file names it.

pub mod actuation;
pub mod ati;
pub mod firmware;
pub mod load;
pub mod moving;
pub mod pose;
#[cfg(feature = "serial")]
pub mod pty;
pub mod sender;
pub mod solver;
pub mod source;
#[cfg(feature = "ati")]
pub mod udp;

use std::path::{Path, PathBuf};

use serde::Deserialize;
use thiserror::Error;

pub use firmware::{Firmware, FirmwareStats, Truth, TruthSink};
pub use load::LoadProgram;
pub use moving::{SceneDynamics, TrueRod};
pub use solver::TipLoadSolver;

use crate::estimator::EstimateError;
use crate::rod::{Rod, RodError};
use crate::scheme::Scheme;
pub use crate::sensor::Protocol;
use crate::sensor::mounting::{Mounting, MountingError};

/// A scene file or value that cannot be used.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum SceneError {
    /// A file could not be read.
    #[error("{what} {path}: {message}")]
    Io {
        /// Which file (`scene file`, `rod file`, `calibration file`).
        what: &'static str,
        /// The path.
        path: String,
        /// The operating system's message.
        message: String,
    },
    /// Not valid TOML, an unknown key, a missing key or a value of the wrong type.
    #[error("scene file: {0}")]
    Syntax(String),
    /// A key has a value outside what it can be.
    #[error("scene file: `{key}` = {value}: {expected}")]
    Invalid {
        /// The key, dotted.
        key: String,
        /// The value found.
        value: String,
        /// What it must be.
        expected: String,
    },
    /// The rod file named by the scene.
    #[error("rod file {path}: {source}")]
    Rod {
        /// The path.
        path: String,
        /// What was wrong.
        source: RodError,
    },
    /// The calibration file named by the scene.
    #[error("calibration file {path}: {source}")]
    Mounting {
        /// The path.
        path: String,
        /// What was wrong.
        source: MountingError,
    },
    /// The estimator could not be built or the boundary problem not solved.
    #[error("tip-load solve: {0}")]
    Solve(#[from] EstimateError),
    /// Opening or running the pseudo-terminal.
    #[error("pseudo-terminal: {0}")]
    Pty(String),
    /// Binding or running the simulated Net F/T's sockets.
    #[error("simulated Net F/T: {0}")]
    Socket(String),
}

/// The protocol of a serial scene: an ATI scene is played over UDP, not on a pty.
pub fn serial_protocol(p: Protocol) -> Result<Protocol, SceneError> {
    if p.is_serial() {
        Ok(p)
    } else {
        Err(SceneError::Invalid {
            key: "sensor.protocol".into(),
            value: format!("\"{p}\""),
            expected: "bota or robotiq for a serial sensor: an ATI Net F/T is played over UDP \
                       (`firmware-sim --protocol ati --listen 127.0.0.1:PORT`, rodshape::scene::udp)"
                .into(),
        })
    }
}

/// The `[sensor]` table: what the simulated device is.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorTable {
    /// Protocol, `bota`, `robotiq` or `ati`. Default `bota`.
    #[serde(default = "default_protocol")]
    pub protocol: Protocol,
    /// Bota: sinc filter length at boot (64: 800 Hz); the `f` command changes it. Default 64.
    #[serde(default = "default_sinc")]
    pub sinc: u16,
    /// Robotiq and ATI: stream rate, Hz (Robotiq: 100; ATI: its RDT rate, up to 7000). Default 100.
    #[serde(default = "default_rate")]
    pub rate_hz: f64,
    /// ATI: records per datagram in buffered mode. Default 10.
    #[serde(default = "default_rdt_buffer")]
    pub rdt_buffer: usize,
    /// ATI: counts per N (`cfgcpf`, served in `/netftapi2.xml` with unit N). Default 1000000.
    #[serde(default = "default_counts")]
    pub counts_per_force: f64,
    /// ATI: counts per N·m (`cfgcpt`, unit Nm). Default 1000000.
    #[serde(default = "default_counts")]
    pub counts_per_torque: f64,
    /// Bota: whether the device streams right after boot, as the real one does. Default true.
    #[serde(default = "yes")]
    pub stream_at_boot: bool,
    /// Calibration file (relative to the scene file) whose mounting the sensor sits in:
    /// it reports the reading that mounting maps to the true base wrench. Default: identity.
    #[serde(default)]
    pub calibration: Option<PathBuf>,
}

impl SensorTable {
    /// The sample period the sensor streams at, s: a Bota's from its sinc filter, the others'
    /// from `rate_hz`.
    pub fn sample_period(&self) -> f64 {
        match self.protocol {
            Protocol::Bota => crate::sensor::bota::sample_period_us(self.sinc) * 1e-6,
            Protocol::Robotiq | Protocol::Ati => 1.0 / self.rate_hz,
        }
    }
}

fn default_protocol() -> Protocol {
    Protocol::Bota
}
fn default_sinc() -> u16 {
    64
}
fn default_rate() -> f64 {
    100.0
}
fn yes() -> bool {
    true
}
fn default_rdt_buffer() -> usize {
    10
}
fn default_counts() -> f64 {
    1e6
}

impl Default for SensorTable {
    fn default() -> Self {
        Self {
            protocol: default_protocol(),
            sinc: default_sinc(),
            rate_hz: default_rate(),
            rdt_buffer: default_rdt_buffer(),
            counts_per_force: default_counts(),
            counts_per_torque: default_counts(),
            stream_at_boot: true,
            calibration: None,
        }
    }
}

/// Per-channel triple for forces (N) and moments (N·m).
#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Channels {
    /// Forces, N (or N per unit of the effect).
    #[serde(default)]
    pub force: [f64; 3],
    /// Moments, N·m (or N·m per unit of the effect).
    #[serde(default)]
    pub moment: [f64; 3],
}

/// Sensor effects; each is off unless its table is present.
#[derive(Clone, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Effects {
    /// The rod's weight: present = on. Its keys default to the rod file's `[gravity]`.
    pub gravity: Option<GravityEffect>,
    /// White noise, standard deviation per channel (N, N·m).
    pub noise: Option<Channels>,
    /// Constant bias per channel (N, N·m), sensor frame.
    pub bias: Option<Channels>,
    /// Bias drift per channel, per second (N/s, N·m/s).
    pub bias_drift: Option<Channels>,
    /// Temperature drift.
    pub temperature: Option<TemperatureEffect>,
    /// Quantisation step per channel (N, N·m); 0 leaves a channel alone.
    pub quantisation: Option<Channels>,
    /// Saturation: a channel beyond this magnitude is clamped and the frame flagged overrange.
    pub saturation: Option<Channels>,
    /// Frames dropped (never sent) with this probability.
    pub dropped_frames: Option<Probability>,
    /// Garbage bytes inserted after a frame with this probability.
    pub garbage: Option<GarbageEffect>,
    /// One bit of a frame flipped (bad CRC) with this probability.
    pub bit_flips: Option<Probability>,
    /// Frames held back and delivered in bursts (a USB adapter's latency timer).
    pub burst: Option<BurstEffect>,
    /// A serial line that carries bytes at its baud rate, 10 bits a byte (a pty has no such limit).
    pub link: Option<LinkEffect>,
    /// Bota: the timestamp starts here (µs), to exercise its wrap at 2³²; ATI: the first
    /// rdt_sequence and ft_sequence.
    pub timestamp_wrap: Option<TimestampWrap>,
    /// ATI: the device reboots (stops streaming and falls silent, then waits for a new
    /// start request with its sequences restarted).
    pub reboot: Option<RebootEffect>,
}

/// `[effects.reboot]`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RebootEffect {
    /// When it reboots, s since boot.
    pub at_s: f64,
    /// How long it is silent (answers nothing), s. Default 1.
    #[serde(default = "default_down")]
    pub down_s: f64,
}

fn default_down() -> f64 {
    1.0
}

/// `[effects.gravity]`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GravityEffect {
    /// Mass per length, kg/m. Default: the rod file's.
    pub linear_density: Option<f64>,
    /// Acceleration, m/s², base frame. Default: the rod file's, else `[0, 0, -9.81]`.
    pub acceleration: Option<[f64; 3]>,
}

/// `[base_tilt]`: the base turns relative to the world (a soft arm on a robot's
/// flange), so the rod's weight turns in the base frame: base orientation
/// `R(t) = rotation about axis by amplitude sin(2 pi f t + phase)`, gravity in the
/// base frame `R(t)^T g` with `g` the scene's gravity at `R = I`. The tip load stays in
/// the base frame. The simulator's truth (wrench and shape) includes it.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaseTilt {
    /// Rotation axis, base frame (any length but zero).
    pub axis: [f64; 3],
    /// Amplitude of the angle, degrees.
    pub amplitude_deg: f64,
    /// Frequency, Hz (>= 0; 0 holds the base at `amplitude sin(phase)`).
    pub frequency_hz: f64,
    /// Phase, rad. Default 0.
    #[serde(default)]
    pub phase: f64,
}

impl BaseTilt {
    /// The base orientation at time `t` (s): a rotation, base frame at rest to base now.
    pub fn orientation_at(&self, t: f64) -> glam::DQuat {
        let angle =
            self.amplitude_deg.to_radians() * (std::f64::consts::TAU * self.frequency_hz * t + self.phase).sin();
        glam::DQuat::from_axis_angle(glam::DVec3::from_array(self.axis).normalize(), angle)
    }
}

/// `[base_motion]`: the base translates (an arm carrying the rod): its base point at
/// `p(t) = amplitude sin(2 pi f t + phase)` along `axis` (the base frame at rest), so it
/// accelerates by `a(t) = -(2 pi f)^2 p(t)` and the rod feels the apparent gravity
/// `g - a(t)` (turned by a `[base_tilt]`: `R(t)^T (g - a(t))`; docs/MODEL.md, "Moving
/// rods"). The simulator's truth (wrench and shape, the moving rod's with `[dynamics]`)
/// includes it, and a `[base_pose]` stream carries the acceleration.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BaseMotion {
    /// Direction of the motion, the base frame at rest (any length but zero).
    pub axis: [f64; 3],
    /// Amplitude of the base point's position, m.
    pub amplitude_m: f64,
    /// Frequency, Hz (> 0).
    pub frequency_hz: f64,
    /// Phase, rad. Default 0: the base starts at its middle, at its fastest, unaccelerated.
    #[serde(default)]
    pub phase: f64,
}

impl BaseMotion {
    /// The base point's acceleration at time `t` (s), m/s², the base frame at rest.
    pub fn acceleration_at(&self, t: f64) -> glam::DVec3 {
        let omega = std::f64::consts::TAU * self.frequency_hz;
        let p = self.amplitude_m * (omega * t + self.phase).sin();
        glam::DVec3::from_array(self.axis).normalize() * (-omega * omega * p)
    }

    /// The largest acceleration it reaches, m/s².
    pub fn peak_acceleration(&self) -> f64 {
        let omega = std::f64::consts::TAU * self.frequency_hz;
        omega * omega * self.amplitude_m.abs()
    }
}

/// `[effects.temperature]`: temperature rises linearly; readings drift with it.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TemperatureEffect {
    /// Temperature at start, °C. Default 25.
    #[serde(default = "default_temperature")]
    pub start_c: f64,
    /// Rise rate, °C/s. Default 0.
    #[serde(default)]
    pub rise_c_per_s: f64,
    /// Drift per channel per °C above the start (N/°C, N·m/°C).
    #[serde(default)]
    pub drift_per_c: Channels,
}

fn default_temperature() -> f64 {
    25.0
}

/// A probability per frame.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Probability {
    /// In [0, 1].
    pub probability: f64,
}

/// `[effects.garbage]`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GarbageEffect {
    /// Probability per frame, in [0, 1].
    pub probability: f64,
    /// Longest run of garbage bytes. Default 40.
    #[serde(default = "default_garbage_len")]
    pub max_len: usize,
}

fn default_garbage_len() -> usize {
    40
}

/// `[effects.burst]`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BurstEffect {
    /// Frames are delivered once every this many ms (FTDI default: 16).
    pub period_ms: f64,
}

/// `[effects.link]`: bytes go out at the line's rate, 10 bits a byte (8N1), as on a
/// real UART; a stream the line cannot carry is refused.
#[derive(Clone, Copy, Debug, Default, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LinkEffect {
    /// The line's baud rate. Default: what the host sets (Bota's `c` command), else
    /// the protocol's usual one (Bota 230400, Robotiq 19200).
    #[serde(default)]
    pub baud: Option<u32>,
}

/// Bytes a second a line of `baud` carries (8N1: 10 bits a byte).
pub fn line_bytes_per_second(baud: u32) -> f64 {
    f64::from(baud) / 10.0
}

/// `Err` with what to do when a sensor streaming `frame_len`-byte frames every
/// `period_s` cannot be carried by a line of `baud`.
pub fn check_link(frame_len: usize, period_s: f64, baud: u32) -> Result<(), String> {
    let need = frame_len as f64 / period_s;
    let have = line_bytes_per_second(baud);
    if need > have {
        return Err(format!(
            "{:.0} frames/s of {frame_len} bytes need {need:.0} bytes/s; {baud} baud carries {have:.0} bytes/s              (at most {:.0} frames/s)",
            1.0 / period_s,
            have / frame_len as f64
        ));
    }
    Ok(())
}

/// `[effects.timestamp_wrap]`.
#[derive(Clone, Copy, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TimestampWrap {
    /// First timestamp, µs (e.g. 4294000000, about a second before the wrap at 800 Hz).
    pub start_us: u32,
}

/// What the scene file holds, as written.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneFile {
    rod: PathBuf,
    #[serde(default)]
    seed: u64,
    #[serde(default = "default_scheme")]
    scheme: Scheme,
    #[serde(default = "default_segments")]
    segments: usize,
    #[serde(default)]
    sensor: SensorTable,
    load: LoadProgram,
    #[serde(default)]
    base_tilt: Option<BaseTilt>,
    #[serde(default)]
    base_motion: Option<BaseMotion>,
    #[serde(default)]
    base_pose: Option<pose::BasePoseTable>,
    #[serde(default)]
    dynamics: Option<SceneDynamics>,
    #[serde(default)]
    actuation: Option<actuation::ActuationTable>,
    #[serde(default)]
    effects: Effects,
}

fn default_scheme() -> Scheme {
    Scheme::Rk4
}
fn default_segments() -> usize {
    32
}

/// A validated scene with its rod and mounting loaded.
#[derive(Clone, Debug)]
pub struct Scene {
    /// The rod, weight set as the scene says (none unless `[effects.gravity]`).
    pub rod: Rod,
    /// Seed of the effects' random numbers. Default 0.
    pub seed: u64,
    /// Scheme of the tip-load solve. Default rk4.
    pub scheme: Scheme,
    /// Segments of the tip-load solve. Default 32.
    pub segments: usize,
    /// The device.
    pub sensor: SensorTable,
    /// The mounting the sensor sits in (identity unless `sensor.calibration`).
    pub mounting: Mounting,
    /// The tip-load program.
    pub load: LoadProgram,
    /// The base's tilting program; `None`: the base holds still.
    pub base_tilt: Option<BaseTilt>,
    /// The base's translation program (`[base_motion]`); `None`: the base point holds still.
    pub base_motion: Option<BaseMotion>,
    /// The simulated stream of base orientations (`[base_pose]`); `None`: none is published.
    pub base_pose: Option<pose::BasePoseTable>,
    /// The rod moves (`[dynamics]`): its truth is a discrete Cosserat rod stepped in time
    /// ([`moving::MovingRod`]); `None`: at rest under each sample's load.
    pub dynamics: Option<SceneDynamics>,
    /// The actuators' programs (`[actuation]`): the truth is the rod actuated with the values
    /// held at each sample, and the simulator can stream them ([`actuation`]); `None`: the
    /// passive rod.
    pub actuation: Option<actuation::Actuation>,
    /// The sensor effects.
    pub effects: Effects,
    /// The files it was read from: the scene file, its rod file and its calibration
    /// (none for a scene made in code); an output must be none of them.
    pub files: Vec<PathBuf>,
}

/// The rod of a moving scene: the rod file's `[dynamics]` with the scene's damping where
/// it gives one (a rod file without the table takes it from the scene), its mass from
/// `[gravity]` kept (the scene takes the weight itself off unless `[effects.gravity]`).
fn moving_rod(mut rod: Rod, d: &SceneDynamics, density: Option<f64>) -> Result<Rod, SceneError> {
    let own = rod.dynamics;
    let damping = d
        .damping
        .or(own.map(|o| o.damping))
        .ok_or_else(|| SceneError::Invalid {
            key: "dynamics.damping".into(),
            value: "(absent)".into(),
            expected: "needed when the rod file has no [dynamics] table (1/s)".into(),
        })?;
    rod.dynamics = Some(crate::rod::Dynamics {
        damping,
        linear_density: own.and_then(|o| o.linear_density).or(density).or(rod.linear_density()),
        rotary_inertia: own.and_then(|o| o.rotary_inertia),
    });
    rod.validate().map_err(|source| SceneError::Rod {
        path: "(scene [dynamics])".into(),
        source,
    })?;
    Ok(rod)
}

/// Reads a scene's file (`what`: scene, rod or calibration), bounded by its limit
/// ([`crate::files`]).
fn read(what: &'static str, path: &Path) -> Result<String, SceneError> {
    let limit = if what == "rod file" {
        crate::files::MAX_ROD_FILE
    } else {
        crate::files::MAX_SMALL_FILE
    };
    crate::files::read_to_string_bounded(path, limit).map_err(|e| SceneError::Io {
        what,
        path: path.display().to_string(),
        message: e.to_string(),
    })
}

impl Scene {
    /// Reads a scene file; its paths are relative to the file's folder.
    pub fn from_file(path: &Path) -> Result<Self, SceneError> {
        let text = read("scene file", path)?;
        let mut scene = Self::from_toml_str(&text, path.parent().unwrap_or(Path::new(".")))?;
        scene.files.insert(0, path.to_path_buf());
        Ok(scene)
    }

    /// Parses a scene; paths in it are relative to `dir`.
    pub fn from_toml_str(text: &str, dir: &Path) -> Result<Self, SceneError> {
        let file: SceneFile =
            toml::from_str(text).map_err(|e| SceneError::Syntax(crate::files::toml_error(text, &e)))?;
        let rod_path = dir.join(&file.rod);
        let rod = Rod::from_toml_str(&read("rod file", &rod_path)?).map_err(|source| SceneError::Rod {
            path: rod_path.display().to_string(),
            source,
        })?;
        let mut files = vec![rod_path];
        let mounting = match &file.sensor.calibration {
            None => Mounting::IDENTITY,
            Some(p) => {
                let p = dir.join(p);
                let m = Mounting::from_file(&p).map_err(|source| SceneError::Mounting {
                    path: p.display().to_string(),
                    source,
                })?;
                files.push(p);
                m
            }
        };
        let mut scene = Self::build(file, rod, mounting)?;
        scene.files = files;
        Ok(scene)
    }

    /// A scene in code: a rod, a protocol, a load program, effects.
    pub fn new(rod: Rod, sensor: SensorTable, load: LoadProgram, effects: Effects) -> Result<Self, SceneError> {
        let file = SceneFile {
            rod: PathBuf::new(),
            seed: 0,
            scheme: default_scheme(),
            segments: default_segments(),
            sensor,
            load,
            base_tilt: None,
            base_motion: None,
            base_pose: None,
            dynamics: None,
            actuation: None,
            effects,
        };
        Self::build(file, rod, Mounting::IDENTITY)
    }

    /// The same scene with the base tilting (needs the rod's weight, `[effects.gravity]`).
    pub fn with_base_tilt(mut self, tilt: BaseTilt) -> Result<Self, SceneError> {
        self.base_tilt = Some(tilt);
        self.validate()?;
        Ok(self)
    }

    /// Gravity in the base frame at time `t` (s), m/s²: the rod's acceleration less the
    /// base's (`[base_motion]`), turned by the base tilt (zero when the rod has no weight).
    pub fn gravity_at(&self, t: f64) -> glam::DVec3 {
        let g = self.rod.default_gravity() - self.base_acceleration_at(t);
        match &self.base_tilt {
            Some(tilt) => tilt.orientation_at(t).inverse() * g,
            None => g,
        }
    }

    /// The base point's acceleration at time `t` (s), m/s², the base frame at rest
    /// (`[base_motion]`; zero without).
    pub fn base_acceleration_at(&self, t: f64) -> glam::DVec3 {
        self.base_motion.map_or(glam::DVec3::ZERO, |m| m.acceleration_at(t))
    }

    /// The same scene with its rod moving (`[dynamics]`; the rod file's `[dynamics]`
    /// table, or `dynamics.damping`, and its mass and section).
    pub fn with_dynamics(mut self, dynamics: SceneDynamics) -> Result<Self, SceneError> {
        let density = self.rod.linear_density();
        self.rod = moving_rod(self.rod, &dynamics, density)?;
        self.dynamics = Some(dynamics);
        self.validate()?;
        Ok(self)
    }

    fn build(file: SceneFile, mut rod: Rod, mounting: Mounting) -> Result<Self, SceneError> {
        if file.actuation.is_some() {
            not_moving_and_actuated(file.dynamics.is_some())?;
        }
        if let Some(d) = &file.dynamics {
            rod = moving_rod(rod, d, None)?;
        }
        let gravity = file.effects.gravity.map(|g| {
            let from_rod = rod.gravity;
            (
                g.linear_density.or(from_rod.map(|r| r.linear_density)),
                g.acceleration
                    .or(from_rod.map(|r| r.acceleration))
                    .unwrap_or([0.0, 0.0, -9.81]),
            )
        });
        rod.gravity = None;
        if let Some((density, acceleration)) = gravity {
            let density = density.ok_or_else(|| SceneError::Invalid {
                key: "effects.gravity.linear_density".into(),
                value: "(absent)".into(),
                expected: "needed when the rod file has no [gravity] table (kg/m)".into(),
            })?;
            rod = rod
                .with_gravity(density, glam::DVec3::from_array(acceleration))
                .map_err(|source| SceneError::Rod {
                    path: "(scene effects.gravity)".into(),
                    source,
                })?;
        }
        let actuation = file
            .actuation
            .map(|table| actuation::Actuation::from_table(table, &rod, file.sensor.sample_period()))
            .transpose()?;
        let scene = Scene {
            rod,
            seed: file.seed,
            scheme: file.scheme,
            segments: file.segments,
            sensor: file.sensor,
            mounting,
            load: file.load,
            base_tilt: file.base_tilt,
            base_motion: file.base_motion,
            base_pose: file.base_pose,
            dynamics: file.dynamics,
            actuation,
            effects: file.effects,
            files: Vec::new(),
        };
        scene.validate()?;
        Ok(scene)
    }

    /// Checks every value; the error names the key and the value.
    pub fn validate(&self) -> Result<(), SceneError> {
        if self.segments == 0 {
            return Err(invalid("segments", "0".into(), "must be 1 or more"));
        }
        if let Some(d) = &self.dynamics
            && !(crate::dynamics::MIN_ELEMENTS..=moving::MAX_ELEMENTS).contains(&d.elements)
        {
            return Err(invalid(
                "dynamics.elements",
                d.elements.to_string(),
                &format!("must be {} to {}", crate::dynamics::MIN_ELEMENTS, moving::MAX_ELEMENTS),
            ));
        }
        if self.actuation.is_some() {
            not_moving_and_actuated(self.dynamics.is_some())?;
        }
        self.validate_sensor()?;
        self.load.validate()?;
        self.validate_ati()?;
        if let Some(t) = &self.base_tilt {
            self.validate_base_tilt(t)?;
        }
        if let Some(m) = &self.base_motion {
            self.validate_base_motion(m)?;
        }
        if let Some(t) = self.base_pose {
            pose::PoseSchedule::new(self, t, self.sensor.sample_period())?;
        }
        let e = &self.effects;
        validate_channels(e)?;
        validate_temperature(e)?;
        validate_frame_faults(e)?;
        if let Some(link) = e.link {
            self.validate_link(link)?;
        }
        Ok(())
    }

    /// `[sensor]`'s sinc length and rate.
    fn validate_sensor(&self) -> Result<(), SceneError> {
        let s = &self.sensor;
        if !(crate::sensor::bota::SINC_RANGE.0..=crate::sensor::bota::SINC_RANGE.1).contains(&s.sinc) {
            return Err(invalid(
                "sensor.sinc",
                s.sinc.to_string(),
                "must be a sinc length in 8..=4096 (64: 800 Hz)",
            ));
        }
        if !(s.rate_hz.is_finite() && s.rate_hz > 0.0 && s.rate_hz <= 10_000.0) {
            return Err(invalid(
                "sensor.rate_hz",
                s.rate_hz.to_string(),
                "must be in (0, 10000] Hz",
            ));
        }
        Ok(())
    }

    /// `[base_tilt]`: a finite axis, finite numbers, and the weight on (the tilt turns only it).
    fn validate_base_tilt(&self, t: &BaseTilt) -> Result<(), SceneError> {
        check_axis("base_tilt.axis", t.axis)?;
        for (key, v) in [
            ("base_tilt.amplitude_deg", t.amplitude_deg),
            ("base_tilt.frequency_hz", t.frequency_hz),
            ("base_tilt.phase", t.phase),
        ] {
            if !v.is_finite() || (key == "base_tilt.frequency_hz" && v < 0.0) {
                return Err(invalid(key, v.to_string(), "must be finite (a frequency 0 or more)"));
            }
        }
        if self.rod.active_gravity().is_none() {
            return Err(invalid(
                "base_tilt",
                format!("{t:?}"),
                "a tilting base changes only the weight's direction: turn the weight on with [effects.gravity]",
            ));
        }
        Ok(())
    }

    /// `[base_motion]`: a finite axis, finite numbers, a frequency above 0, an acceleration
    /// a base-pose stream takes (20 g), and the weight on (the rod's mass is what it moves).
    fn validate_base_motion(&self, m: &BaseMotion) -> Result<(), SceneError> {
        check_axis("base_motion.axis", m.axis)?;
        for (key, v) in [
            ("base_motion.amplitude_m", m.amplitude_m),
            ("base_motion.frequency_hz", m.frequency_hz),
            ("base_motion.phase", m.phase),
        ] {
            if !v.is_finite() || (key == "base_motion.frequency_hz" && v <= 0.0) {
                return Err(invalid(key, v.to_string(), "must be finite (a frequency above 0)"));
            }
        }
        let limit = crate::daemon::base_pose::MAX_ACCELERATION;
        if m.peak_acceleration() > limit {
            return Err(invalid(
                "base_motion",
                format!("a peak acceleration of {:.1} m/s²", m.peak_acceleration()),
                &format!("must be at most {limit} m/s² (20 g, what a base-pose stream takes)"),
            ));
        }
        if self.rod.active_gravity().is_none() {
            return Err(invalid(
                "base_motion",
                format!("{m:?}"),
                "an accelerating base loads the rod through its mass: turn the weight on with [effects.gravity]",
            ));
        }
        Ok(())
    }

    /// `[effects.link]`: for a serial sensor only, at a baud rate the protocol has and fast
    /// enough to carry the sensor's frames.
    fn validate_link(&self, link: LinkEffect) -> Result<(), SceneError> {
        let s = &self.sensor;
        let Ok(protocol) = crate::scene::serial_protocol(s.protocol) else {
            return Err(invalid(
                "effects.link",
                format!("{link:?}"),
                "is a serial line's effect: not for protocol = \"ati\" (UDP)",
            ));
        };
        let baud = link.baud.or(protocol.default_baud()).unwrap_or(0);
        if protocol == Protocol::Bota && crate::sensor::bota::baud_code(baud).is_none() {
            return Err(invalid(
                "effects.link.baud",
                baud.to_string(),
                "must be a Bota baud rate: 9600, 57600, 115200, 230400 or 460800",
            ));
        }
        if !(300..=10_000_000).contains(&baud) {
            return Err(invalid(
                "effects.link.baud",
                baud.to_string(),
                "must be in 300..=10000000",
            ));
        }
        let (len, period) = (protocol.frame_len(), s.sample_period());
        if let Err(why) = check_link(len, period, baud) {
            return Err(SceneError::Invalid {
                key: "effects.link".to_owned(),
                value: format!("{baud} baud with this sensor's rate"),
                expected: format!("a rate the line can carry: {why}; a real sensor could not stream this"),
            });
        }
        Ok(())
    }

    /// The ATI keys, and the effects that exist only for one kind of link.
    fn validate_ati(&self) -> Result<(), SceneError> {
        let invalid = |key: &str, value: String, expected: &str| SceneError::Invalid {
            key: key.to_owned(),
            value,
            expected: expected.to_owned(),
        };
        let (s, e) = (&self.sensor, &self.effects);
        if s.protocol != Protocol::Ati {
            return match e.reboot {
                Some(r) => Err(invalid(
                    "effects.reboot",
                    format!("{r:?}"),
                    "is simulated for protocol = \"ati\" only",
                )),
                None => Ok(()),
            };
        }
        if s.rate_hz > crate::sensor::ati::MAX_RATE_HZ {
            return Err(invalid(
                "sensor.rate_hz",
                s.rate_hz.to_string(),
                "must be at most 7000 Hz for an ATI Net F/T",
            ));
        }
        if !(1..=1000).contains(&s.rdt_buffer) {
            return Err(invalid(
                "sensor.rdt_buffer",
                s.rdt_buffer.to_string(),
                "must be 1..=1000 records per datagram",
            ));
        }
        crate::sensor::ati::CountsPerUnit::new(s.counts_per_force, s.counts_per_torque).map_err(|err| {
            let key = err.field().unwrap_or("counts_per_force");
            invalid(
                &format!("sensor.{key}"),
                err.to_string(),
                "counts per N and per N·m, greater than 0",
            )
        })?;
        for (key, present) in [
            ("effects.bit_flips", e.bit_flips.is_some()),
            ("effects.burst", e.burst.is_some()),
        ] {
            if present {
                return Err(invalid(
                    key,
                    "(present)".into(),
                    "is not simulated for protocol = \"ati\": UDP's checksum discards a corrupted \
                     datagram (that is effects.dropped_frames) and there is no serial adapter",
                ));
            }
        }
        if let Some(r) = e.reboot
            && !(r.at_s.is_finite() && r.at_s >= 0.0 && r.down_s.is_finite() && r.down_s > 0.0)
        {
            return Err(invalid(
                "effects.reboot",
                format!("{r:?}"),
                "at_s must be 0 or more and down_s more than 0 (seconds)",
            ));
        }
        Ok(())
    }
}

/// An axis (`key`): three finite numbers, not all zero.
fn check_axis(key: &str, axis: [f64; 3]) -> Result<(), SceneError> {
    let v = glam::DVec3::from_array(axis);
    if v.is_finite() && v.length() > 0.0 {
        return Ok(());
    }
    Err(invalid(
        key,
        format!("{axis:?}"),
        "must be three finite numbers, not all zero",
    ))
}

/// `[actuation]` with `[dynamics]`: refused.
fn not_moving_and_actuated(moving: bool) -> Result<(), SceneError> {
    if moving {
        return Err(invalid(
            "actuation",
            "(with [dynamics])".into(),
            "a moving rod is not actuated in the simulator: [actuation] plays on a rod at rest under each sample",
        ));
    }
    Ok(())
}

/// The error of a scene's value out of its range: the key, the value, what was expected.
fn invalid(key: &str, value: String, expected: &str) -> SceneError {
    SceneError::Invalid {
        key: key.to_owned(),
        value,
        expected: expected.to_owned(),
    }
}

/// The effects on the wrench's channels: finite numbers (0 or more for noise, quantisation
/// and saturation), and no saturation limit of 0.
fn validate_channels(e: &Effects) -> Result<(), SceneError> {
    let channels = [
        ("effects.noise", e.noise, true),
        ("effects.bias", e.bias, false),
        ("effects.bias_drift", e.bias_drift, false),
        ("effects.quantisation", e.quantisation, true),
        ("effects.saturation", e.saturation, true),
    ];
    for (key, c, non_negative) in channels {
        if let Some(c) = c {
            for (sub, v) in [("force", c.force), ("moment", c.moment)] {
                if !v.iter().all(|x| x.is_finite() && (!non_negative || *x >= 0.0)) {
                    return Err(invalid(
                        &format!("{key}.{sub}"),
                        format!("{v:?}"),
                        if non_negative {
                            "must be finite and 0 or more"
                        } else {
                            "must be finite"
                        },
                    ));
                }
            }
        }
    }
    if let Some(sat) = e.saturation
        && sat.force.iter().chain(&sat.moment).any(|x| *x == 0.0)
    {
        return Err(invalid(
            "effects.saturation",
            format!("{sat:?}"),
            "every channel's limit must be greater than 0",
        ));
    }
    Ok(())
}

/// `[effects.temperature]`: every value finite.
fn validate_temperature(e: &Effects) -> Result<(), SceneError> {
    if let Some(t) = e.temperature {
        let d = t.drift_per_c;
        let all_finite = t.start_c.is_finite()
            && t.rise_c_per_s.is_finite()
            && d.force.iter().chain(&d.moment).all(|x| x.is_finite());
        if !all_finite {
            return Err(invalid(
                "effects.temperature",
                format!("{t:?}"),
                "every value must be finite",
            ));
        }
    }
    Ok(())
}

/// The effects on the frames: probabilities in [0, 1], garbage of 1 to 4096 bytes, a
/// burst's period in (0, 1000] ms.
fn validate_frame_faults(e: &Effects) -> Result<(), SceneError> {
    let probability = |key: &str, p: f64| {
        if (0.0..=1.0).contains(&p) {
            Ok(())
        } else {
            Err(invalid(key, p.to_string(), "must be a probability in [0, 1]"))
        }
    };
    if let Some(p) = e.dropped_frames {
        probability("effects.dropped_frames.probability", p.probability)?;
    }
    if let Some(p) = e.bit_flips {
        probability("effects.bit_flips.probability", p.probability)?;
    }
    if let Some(g) = e.garbage {
        probability("effects.garbage.probability", g.probability)?;
        if g.max_len == 0 || g.max_len > 4096 {
            return Err(invalid(
                "effects.garbage.max_len",
                g.max_len.to_string(),
                "must be in 1..=4096 bytes",
            ));
        }
    }
    if let Some(b) = e.burst
        && !(b.period_ms.is_finite() && b.period_ms > 0.0 && b.period_ms <= 1000.0)
    {
        return Err(invalid(
            "effects.burst.period_ms",
            b.period_ms.to_string(),
            "must be in (0, 1000] ms",
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir() -> PathBuf {
        PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("calib/scenes")
    }

    #[test]
    fn the_example_scenes_are_valid() {
        for entry in std::fs::read_dir(dir()).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                Scene::from_file(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
            }
        }
    }

    fn err(text: &str) -> String {
        Scene::from_toml_str(text, &dir()).unwrap_err().to_string()
    }

    #[test]
    fn errors_name_the_key_and_value() {
        let head = "rod = \"../example-rod.toml\"\n";
        let load = "[load]\nkind = \"constant\"\nforce = [0, 1, 0]\n";
        let e = err(&format!("{head}colour = 1\n{load}"));
        assert!(e.contains("unknown field `colour`"), "{e}");
        let e = err(&format!("{head}{load}[effects.noise]\nforce = [0, -1, 0]\n"));
        assert!(e.contains("effects.noise.force") && e.contains("-1"), "{e}");
        let e = err(&format!("{head}{load}[effects.dropped_frames]\nprobability = 2\n"));
        assert!(
            e.contains("effects.dropped_frames.probability") && e.contains('2'),
            "{e}"
        );
        let e = err(&format!("{head}{load}[effects.wind]\nspeed = 2\n"));
        assert!(e.contains("wind"), "{e}");
        let e = err(&format!("{head}{load}[effects.gravity]\n"));
        assert!(e.contains("effects.gravity.linear_density"), "{e}");
        let e = err(&format!("{head}[load]\nkind = \"constant\"\nforce = [0, nan, 0]\n"));
        assert!(e.contains("load.force"), "{e}");
        let e = err("rod = \"nope.toml\"\n[load]\nkind = \"constant\"\n");
        assert!(e.contains("nope.toml"), "{e}");
    }

    #[test]
    fn ati_keys_are_checked() {
        let head = "[load]\nkind = \"constant\"\nforce = [0, 1, 0]\n";
        let ati = "rod = \"../example-rod.toml\"\n[sensor]\nprotocol = \"ati\"\nrate_hz = 7000\n";
        Scene::from_toml_str(&format!("{ati}{head}"), &dir()).unwrap();
        let e = err(&format!("{}{head}", ati.replace("7000", "8000")));
        assert!(
            e.contains("sensor.rate_hz") && e.contains("8000") && e.contains("7000"),
            "{e}"
        );
        let e = err(&format!("{ati}counts_per_torque = 0\n{head}"));
        assert!(e.contains("sensor.counts_per_torque"), "{e}");
        let e = err(&format!("{ati}rdt_buffer = 0\n{head}"));
        assert!(e.contains("sensor.rdt_buffer"), "{e}");
        let e = err(&format!("{ati}{head}[effects.bit_flips]\nprobability = 0.1\n"));
        assert!(e.contains("effects.bit_flips") && e.contains("ati"), "{e}");
        let e = err(&format!(
            "rod = \"../example-rod.toml\"\n{head}[effects.reboot]\nat_s = 1\n"
        ));
        assert!(e.contains("effects.reboot") && e.contains("ati"), "{e}");
        let e = err(&format!("{ati}{head}[effects.reboot]\nat_s = -1\n"));
        assert!(e.contains("effects.reboot"), "{e}");
        let scene = Scene::from_toml_str(&format!("{ati}{head}"), &dir()).unwrap();
        let e = crate::scene::serial_protocol(scene.sensor.protocol)
            .unwrap_err()
            .to_string();
        assert!(e.contains("UDP") && e.contains("firmware-sim --protocol ati"), "{e}");
    }
}
