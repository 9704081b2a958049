//! The base's orientation, live (`rodshape run --base-pose`): a stream of base
//! orientations read on its own thread into one lock-free slot, from which the
//! estimating thread takes the newest for every sample, so that the weight of a rod on a
//! turning robot flange is turned with it.
//!
//! - [`parse_datagram`]: the UDP stream's datagrams, `{"t": seconds, "orientation": [w, x, y, z]}`
//!   (the base's orientation in a world with z up, `v_world = R v_base`), optionally with
//!   `"acceleration": [ax, ay, az]` (the base's linear acceleration, world frame, m/s²,
//!   gravity not included), checked: finite numbers, a unit quaternion within
//!   [`UNIT_TOLERANCE`], an acceleration within [`MAX_ACCELERATION`]; anything else is
//!   counted and said, never used.
//! - Only one sender is heard ([`BasePoseSpec::Udp`]): the one named with
//!   `udp://BIND?from=IP:PORT`, else the simulator of the same run, else the first that
//!   sends a good pose (said); a datagram from any other is refused.
//! - A time `t` may not go back (by more than nothing) nor run ahead of the host's clock:
//!   a pose is refused when its `t` is before the last one used, or after it by more than
//!   the host time since then plus [`MAX_AHEAD`]; after [`RESYNC_AFTER`] without a pose
//!   used, the next good one is taken as the new start (a sender that restarted).
//! - Each refusal is counted by its reason ([`PoseCounts`]) for the status line and the summary.
//! - [`PoseInput`]: the reader thread's end (the UDP reader here, the ROS 2 `/tf` reader
//!   in [`crate::ros2`]): checks an orientation, turns it into the apparent gravity in the
//!   base frame (`R^T (g - a)` with `g = (0, 0, -9.81)` m/s²: `R^T g` as
//!   `--base-orientation` without an acceleration), and writes it into the slot, with the
//!   base's angular speed and acceleration estimated from the successive orientations
//!   ([`Spin`]: the `rotating_base` flag, [`rotating_base_limit`]).
//! - [`BasePoseStream`]: the estimating thread's end: [`BasePoseStream::newest`] reads the
//!   slot without waiting and without allocating.
//! - An IMU (`--base-imu`, the ROS 2 `sensor_msgs/msg/Imu` reader in [`crate::ros2`]): its
//!   specific force `f` (what an accelerometer reads, `a - g` in the IMU's frame: +9.81 m/s²
//!   up at rest) gives the apparent gravity in the base frame directly, `-R_base_imu f`
//!   ([`imu_gravity`]), with no orientation; [`PoseInput::offer_imu`] checks it like a pose
//!   (finite, within 20 g, its time, its frame by the reader) and writes it into a slot of
//!   its own ([`BasePoseStream::imu_input`] beside an orientation stream). The IMU's newest
//!   reading wins over the orientation's (it holds the gravity and the base's acceleration
//!   together; the two are never added): the orientation stream's is used only until the
//!   IMU's first reading.
//!
//! The slot is a sequence lock over atomic words (`daemon/slot.rs`): a reader that meets a
//! write in progress does not wait, it keeps the pose it read last.

use std::net::{IpAddr, SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use crossbeam_queue::ArrayQueue;
use glam::{DQuat, DVec3};

pub use crate::rod::{STANDARD_GRAVITY, gravity_in_base};

/// A sample whose newest orientation arrived longer ago than this is flagged
/// `stale_gravity` (`--max-pose-age-ms`).
pub const DEFAULT_MAX_AGE: Duration = Duration::from_millis(100);

/// How far from 1 the norm of a streamed quaternion may be (it is then normalised):
/// wide enough for orientations printed with a few digits or computed in f32, narrow
/// enough to refuse what is not a rotation (a vector, a zero, Euler angles).
pub const UNIT_TOLERANCE: f64 = 1e-3;

/// How far a pose's `t` may run ahead of the host's clock: at most the host time since
/// the last pose used plus this, s.
pub const MAX_AHEAD: f64 = 1.0;

/// After this long without a pose used, the next good one starts the stream's time anew.
pub const RESYNC_AFTER: Duration = Duration::from_secs(5);

/// The largest base acceleration taken, m/s² (20 g): a robot's flange reaches a few g; a
/// larger value is a unit mistake (mm/s²) or a broken sender, refused.
pub const MAX_ACCELERATION: f64 = 20.0 * STANDARD_GRAVITY;

/// The base's angular velocity is the rotation between two orientations at least this far
/// apart in the poses' time, s: a finite difference over a short interval amplifies the
/// orientations' noise (by 1/dt, and 1/dt² for the angular acceleration).
pub const SPIN_INTERVAL: f64 = 0.01;

/// The quasi-static error the base's unmodelled rotation may cause before a sample is
/// flagged `rotating_base`, as a fraction of the rod's length.
pub const ROTATION_ERROR: f64 = 0.01;

/// The acceleration at the rod's far end due to the base's rotation, `(|dω/dt| + |ω|²) L`
/// (m/s²), above which the quasi-static shape is wrong by more than [`ROTATION_ERROR`] x L
/// (the `rotating_base` flag); infinite for a rod without mass.
///
/// A rotating base moves the rod's points (at rest relative to the base) with
/// `dω/dt × r + ω × (ω × r)` on top of the base point's acceleration: a load per length of
/// at most `ρA q s` with `q = |dω/dt| + |ω|²`, growing from zero at the base. The measured
/// base wrench holds it, and the estimate, which does not model it, carries its resultant
/// to the tip instead: in the linear (small deflection) cantilever a triangular load of
/// tip value `ρA a` (`a = q L`) moves the tip by `11 ρA a L⁴ / (120 EI)`, the same load's
/// base wrench put at the tip by `10 ρA a L⁴ / (120 EI)`: the estimate is wrong by
/// `ρA a L⁴ / (120 EI)`, which is `ROTATION_ERROR L` at `a = 120 ROTATION_ERROR EI / (ρA L³)`
/// (with the smallest bending stiffness along the rod).
pub fn rotating_base_limit(rod: &crate::Rod) -> f64 {
    let Some(density) = rod.linear_density().filter(|d| *d > 0.0) else {
        return f64::INFINITY;
    };
    let ei = [0.0, 1.0]
        .into_iter()
        .chain(rod.breakpoints())
        .map(|u| {
            let k = rod.stiffness_at(u * rod.length);
            k.y.min(k.z)
        })
        .fold(f64::INFINITY, f64::min);
    120.0 * ROTATION_ERROR * ei / (density * rod.length.powi(3))
}

/// One base orientation as the estimating thread takes it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BasePose {
    /// The sender's time of the orientation, s (its clock: recorded, not compared).
    pub t: f64,
    /// The base's orientation in the world (unit, w >= 0 not required).
    pub orientation: DQuat,
    /// The apparent gravity in the base frame, `R^T (g - a)`, m/s² (`R^T g` without an
    /// acceleration).
    pub gravity: DVec3,
    /// When it arrived on this host.
    pub arrival: Instant,
    /// The base's angular speed `|ω|`, rad/s, from the successive orientations ([`Spin`]).
    pub angular_speed: f64,
    /// The magnitude of the base's angular acceleration `|dω/dt|`, rad/s² ([`Spin`]).
    pub angular_acceleration: f64,
}

impl BasePose {
    /// The bound of the acceleration, m/s², that the base's rotation gives a point at
    /// distance `reach` m from the base point (at rest relative to the base):
    /// `(|dω/dt| + |ω|²) reach`.
    pub fn rotation_acceleration(&self, reach: f64) -> f64 {
        (self.angular_acceleration + self.angular_speed * self.angular_speed) * reach
    }
}

/// Why a streamed orientation was not used.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PoseRejection {
    /// Not the datagram's JSON object.
    #[error("not {{\"t\": seconds, \"orientation\": [w, x, y, z]}}: {0}")]
    Syntax(String),
    /// An acceleration that is not finite or beyond [`MAX_ACCELERATION`].
    #[error(
        "acceleration {acceleration:?} m/s²: not finite or beyond 20 g ({MAX_ACCELERATION} m/s²; world frame, m/s², gravity not included): refused"
    )]
    Acceleration {
        /// The acceleration given, world frame.
        acceleration: [f64; 3],
    },
    /// A NaN or infinity (JSON has none; some senders write `NaN` anyway).
    #[error("a value is NaN or infinite (t = {t}, orientation {orientation:?}): refused")]
    NonFinite {
        /// The time given.
        t: f64,
        /// The quaternion given, w, x, y, z.
        orientation: [f64; 4],
    },
    /// The quaternion is not a rotation's.
    #[error("|q| = {norm:.6} for orientation {orientation:?}: a rotation's quaternion has norm 1 (within 1e-3)")]
    NotUnit {
        /// Its norm.
        norm: f64,
        /// The quaternion given, w, x, y, z.
        orientation: [f64; 4],
    },
    /// A datagram from another sender than the stream's.
    #[error("a datagram from {from}, not from the stream's sender ({sender}): refused")]
    ForeignSender {
        /// Who sent it.
        from: SocketAddr,
        /// The sender heard, as said.
        sender: String,
    },
    /// An IMU's specific force beyond [`MAX_ACCELERATION`].
    #[error(
        "linear_acceleration {force:?} m/s²: beyond 20 g ({MAX_ACCELERATION} m/s²; the IMU's specific force, m/s², 9.81 up at rest): refused"
    )]
    SpecificForce {
        /// The reading, IMU frame.
        force: [f64; 3],
    },
    /// An IMU reading with a NaN or infinity.
    #[error(
        "a value is NaN or infinite (t = {t}, linear_acceleration {force:?}, angular_velocity {angular_velocity:?}): refused"
    )]
    ImuNonFinite {
        /// The time given.
        t: f64,
        /// The specific force given, IMU frame.
        force: [f64; 3],
        /// The angular velocity given.
        angular_velocity: [f64; 3],
    },
    /// A message on an IMU's topic that does not decode as one (DDS's reason).
    #[error("not a sensor_msgs/msg/Imu: {0}")]
    NotImu(String),
    /// An IMU reading that says it has no linear acceleration.
    #[error("linear_acceleration_covariance[0] = -1: the IMU says it gives no linear acceleration: refused")]
    NoAcceleration,
    /// An IMU reading in another frame than the stream's.
    #[error("frame_id {frame:?}, not the IMU's {expected:?}: refused")]
    Frame {
        /// The frame given.
        frame: String,
        /// The IMU's frame (named, or the first reading's).
        expected: String,
    },
    /// A time before the last one used.
    #[error("t = {t} is before the last pose used (t = {last}): a pose's time never goes back")]
    WentBack {
        /// The time given.
        t: f64,
        /// The last one used.
        last: f64,
    },
    /// A time further ahead of the last one used than the host's clock went.
    #[error(
        "t = {t} is {ahead:.3} s past the last pose used (t = {last}) while the host's clock went {host:.3} s: refused (at most 1 s ahead)"
    )]
    Ahead {
        /// The time given.
        t: f64,
        /// The last one used.
        last: f64,
        /// `t - last`, s.
        ahead: f64,
        /// Host time since the last one used, s.
        host: f64,
    },
}

#[derive(serde::Deserialize)]
struct Datagram {
    t: f64,
    orientation: [f64; 4],
    #[serde(default)]
    acceleration: [f64; 3],
}

/// Parses one datagram of the UDP stream: `{"t": seconds, "orientation": [w, x, y, z]}`,
/// optionally with `"acceleration": [ax, ay, az]` (world frame, m/s², gravity not
/// included; absent: zero); other keys are ignored. Returns the time, the unit quaternion
/// (normalised) and the acceleration.
pub fn parse_datagram(bytes: &[u8]) -> Result<(f64, DQuat, DVec3), PoseRejection> {
    let d: Datagram = serde_json::from_slice(bytes).map_err(|e| {
        let text = String::from_utf8_lossy(bytes);
        if text.contains("NaN") || text.contains("Infinity") {
            PoseRejection::NonFinite {
                t: f64::NAN,
                orientation: [f64::NAN; 4],
            }
        } else {
            PoseRejection::Syntax(e.to_string())
        }
    })?;
    let (t, q) = check(d.t, d.orientation)?;
    Ok((t, q, check_acceleration(d.acceleration)?))
}

/// Checks a base acceleration (world frame, m/s²): finite, within [`MAX_ACCELERATION`].
pub fn check_acceleration(a: [f64; 3]) -> Result<DVec3, PoseRejection> {
    let v = DVec3::from_array(a);
    // (A NaN fails the comparison: refused too.)
    if v.length() <= MAX_ACCELERATION {
        Ok(v)
    } else {
        Err(PoseRejection::Acceleration { acceleration: a })
    }
}

/// The apparent gravity in the base frame of a base at orientation `q` accelerating by `a`
/// (world frame, m/s², gravity not included): `R^T (g - a)`, `g = (0, 0, -9.81)` m/s².
/// A base accelerating up by `a` makes the rod heavier by `a / 9.81` of its weight; in free
/// fall (`a = g`) it weighs nothing.
pub fn apparent_gravity(q: DQuat, a: DVec3) -> DVec3 {
    q.normalize().inverse() * (DVec3::new(0.0, 0.0, -STANDARD_GRAVITY) - a)
}

/// The apparent gravity in the base frame from an IMU's specific force `f` (its
/// `linear_acceleration`, m/s², in its own frame: what an accelerometer reads, `a - g`, so
/// +9.81 up at rest), for an IMU at `imu_in_base` on the base (`v_base = R v_imu`):
/// `-R f`. At rest `f = -R^T g_base` and this is the base's gravity; accelerating up by
/// `a` it reads `a + 9.81` up and the rod weighs `1 + a / 9.81` times its weight.
pub fn imu_gravity(imu_in_base: DQuat, f: DVec3) -> DVec3 {
    -(imu_in_base * f)
}

/// The base's angular velocity and acceleration from its successive orientations: finite
/// differences over the poses' times, the velocity between two orientations at least
/// [`SPIN_INTERVAL`] apart (the rotation between them over their interval, at their middle
/// time), the acceleration between two such velocities. Zero until known (two, three
/// orientations); started anew with the stream's time (a sender that restarted).
#[derive(Clone, Copy, Debug, Default)]
pub struct Spin {
    /// The orientation the next velocity is taken from, and its time.
    anchor: Option<(f64, DQuat)>,
    /// The last velocity (base frame, rad/s) and its (middle) time.
    rate: Option<(f64, DVec3)>,
    speed: f64,
    acceleration: f64,
}

impl Spin {
    /// Takes the orientation `q` at time `t` (not before the last one's); returns the
    /// angular speed (rad/s) and the magnitude of the angular acceleration (rad/s²).
    pub fn update(&mut self, t: f64, q: DQuat) -> (f64, f64) {
        let Some((t0, q0)) = self.anchor else {
            self.anchor = Some((t, q));
            return (self.speed, self.acceleration);
        };
        let dt = t - t0;
        if dt >= SPIN_INTERVAL {
            // The turn from the older orientation to this one, in the base frame, by the
            // shorter way; its angle by atan2 (exact for small turns, unlike acos).
            let mut turn = q0.inverse() * q;
            if turn.w < 0.0 {
                turn = -turn;
            }
            let v = DVec3::new(turn.x, turn.y, turn.z);
            let sin = v.length();
            let rotation = if sin > 0.0 {
                v * (2.0 * sin.atan2(turn.w) / sin)
            } else {
                DVec3::ZERO
            };
            let omega = rotation / dt;
            let middle = 0.5 * (t + t0);
            if let Some((tp, wp)) = self.rate {
                self.acceleration = (omega - wp).length() / (middle - tp);
            }
            self.rate = Some((middle, omega));
            self.speed = omega.length();
            self.anchor = Some((t, q));
        }
        (self.speed, self.acceleration)
    }

    /// Takes the angular velocity `omega` (rad/s, any frame fixed to the base) measured at
    /// `t` (an IMU's gyro): the speed is its norm, the angular acceleration the difference
    /// from the last velocity taken at least [`SPIN_INTERVAL`] before. Returns both.
    pub fn update_rate(&mut self, t: f64, omega: DVec3) -> (f64, f64) {
        self.speed = omega.length();
        match self.rate {
            Some((tp, _)) if t - tp < SPIN_INTERVAL => {}
            Some((tp, wp)) => {
                self.acceleration = (omega - wp).length() / (t - tp);
                self.rate = Some((t, omega));
            }
            None => self.rate = Some((t, omega)),
        }
        (self.speed, self.acceleration)
    }
}

/// Checks a time and a quaternion `[w, x, y, z]`: finite, norm 1 within [`UNIT_TOLERANCE`].
pub fn check(t: f64, wxyz: [f64; 4]) -> Result<(f64, DQuat), PoseRejection> {
    if !t.is_finite() || !wxyz.iter().all(|v| v.is_finite()) {
        return Err(PoseRejection::NonFinite { t, orientation: wxyz });
    }
    let q = DQuat::from_xyzw(wxyz[1], wxyz[2], wxyz[3], wxyz[0]);
    let norm = q.length();
    if (norm - 1.0).abs() > UNIT_TOLERANCE {
        return Err(PoseRejection::NotUnit {
            norm,
            orientation: wxyz,
        });
    }
    Ok((t, q.normalize()))
}

/// Why a base-pose stream could not be set up.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum BasePoseError {
    /// The `--base-pose` text is not a stream this build reads.
    #[error("--base-pose {given:?}: {message}")]
    Spec {
        /// What was given.
        given: String,
        /// What is wrong, and what is expected.
        message: String,
    },
    /// The `--base-imu` text is not a stream this build reads.
    #[error("--base-imu {given:?}: {message}")]
    ImuSpec {
        /// What was given.
        given: String,
        /// What is wrong, and what is expected.
        message: String,
    },
    /// The socket could not be bound or set up.
    #[error("--base-pose udp://{address}: {message}")]
    Socket {
        /// The address.
        address: SocketAddr,
        /// The system's message.
        message: String,
    },
    /// The reader thread could not be started.
    #[error("cannot start the base-pose reader thread: {0}")]
    Thread(String),
}

/// Where the base poses come from (`--base-pose`).
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum BasePoseSpec {
    /// `udp://IP:PORT[?from=IP:PORT]`: JSON datagrams on a loopback address, from the
    /// sender named (else from the first one heard).
    Udp(SocketAddr, Option<SocketAddr>),
    /// `ros2:/TOPIC`: `tf2_msgs/msg/TFMessage` (`/tf`).
    Ros2(String),
}

impl BasePoseSpec {
    /// Parses `udp://127.0.0.1:PORT` (a loopback IP address, no name: nothing is looked
    /// up; port 0 takes a free one) or `ros2:/tf`.
    pub fn parse(text: &str) -> Result<Self, BasePoseError> {
        let err = |message: String| BasePoseError::Spec {
            given: text.to_owned(),
            message,
        };
        if let Some(topic) = text.strip_prefix("ros2:") {
            if topic.is_empty() {
                return Err(err("expected ros2:/TOPIC, e.g. ros2:/tf".into()));
            }
            return Ok(Self::Ros2(topic.to_owned()));
        }
        let Some(rest) = text.strip_prefix("udp://") else {
            return Err(err("expected udp://127.0.0.1:PORT or ros2:/tf".into()));
        };
        let (addr, from) = parse_udp(rest, "base-pose").map_err(err)?;
        Ok(Self::Udp(addr, from))
    }
}

/// Parses what follows `udp://` in a stream's address: `IP:PORT[?from=IP:PORT]`, both
/// loopback IP addresses (no name: nothing is looked up; port 0 takes a free one), the
/// sender with a port. `what` names the stream in the messages ("base-pose").
pub fn parse_udp(rest: &str, what: &str) -> Result<(SocketAddr, Option<SocketAddr>), String> {
    let (rest, from) = match rest.split_once('?') {
        None => (rest, None),
        Some((rest, query)) => {
            let from = query
                .strip_prefix("from=")
                .ok_or_else(|| format!("{query:?}: the one option is ?from=IP:PORT (the sender heard)"))?;
            let from: SocketAddr = from
                .parse()
                .map_err(|_| format!("from={from}: expected the sender's IP:PORT, e.g. from=127.0.0.1:9871"))?;
            if !from.ip().is_loopback() || from.port() == 0 {
                return Err(format!(
                    "from={from}: the sender is on this machine (a loopback address) and has a port"
                ));
            }
            (rest, Some(from))
        }
    };
    let addr: SocketAddr = match rest.parse() {
        Ok(a) => a,
        Err(_) => {
            let host = rest.rsplit_once(':').map_or(rest, |(h, _)| h);
            return Err(if host.parse::<IpAddr>().is_err() && !host.is_empty() {
                format!("{host:?} is a name: give a loopback IP address (udp://127.0.0.1:PORT); nothing is looked up")
            } else {
                "expected udp://IP:PORT with a loopback IP address and a port number".into()
            });
        }
    };
    if !addr.ip().is_loopback() {
        return Err(format!(
            "{} is not a loopback address: the {what} stream is read on this machine only (127.0.0.1 or ::1)",
            addr.ip()
        ));
    }
    Ok((addr, from))
}

/// Reads the datagrams of `socket` (with a read timeout set) on a thread named `name`
/// until `stop`: each to `datagram` with its sender and arrival, a socket error to
/// `error` (then a pause of 50 ms). A datagram longer than 4 KiB is cut (and refused by
/// its parser: none is that long).
pub(crate) fn spawn_udp_reader(
    name: &str,
    socket: UdpSocket,
    stop: Arc<AtomicBool>,
    mut datagram: impl FnMut(&[u8], SocketAddr, Instant) + Send + 'static,
    mut error: impl FnMut(std::io::Error) + Send + 'static,
) -> std::io::Result<JoinHandle<()>> {
    thread::Builder::new().name(name.into()).spawn(move || {
        let mut buf = [0u8; 4096];
        while !stop.load(Ordering::Acquire) {
            match socket.recv_from(&mut buf) {
                Ok((n, from)) => datagram(&buf[..n], from, Instant::now()),
                Err(e)
                    if matches!(
                        e.kind(),
                        std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut | std::io::ErrorKind::Interrupted
                    ) => {}
                Err(e) => {
                    error(e);
                    thread::sleep(Duration::from_millis(50));
                }
            }
        }
    })
}

/// Parses `--base-imu`: `ros2:/TOPIC` (`sensor_msgs/msg/Imu`); returns the topic.
pub fn parse_imu_spec(text: &str) -> Result<String, BasePoseError> {
    match text.strip_prefix("ros2:") {
        Some(topic) if !topic.is_empty() => Ok(topic.to_owned()),
        _ => Err(BasePoseError::ImuSpec {
            given: text.to_owned(),
            message: "expected ros2:/TOPIC, e.g. ros2:/imu (sensor_msgs/msg/Imu)".into(),
        }),
    }
}

/// Whom a UDP stream hears.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Sender {
    /// The first sender of a good pose, from then on.
    First,
    /// This one only (`?from=`).
    Named(SocketAddr),
    /// Nobody until [`BasePoseStream::hear_only`] names the sender (the simulator of the run).
    Later,
}

/// The sender a stream hears, shared by the stream and its reader.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Heard {
    Anyone,
    Only(SocketAddr),
    Nobody,
}

/// Words of the slot: t, w, x, y, z, gx, gy, gz, arrival (ns since the slot's epoch),
/// angular speed, angular acceleration.
const WORDS: usize = 11;

/// The reading end of a slot, with the pose it read last.
struct SlotReader {
    slot: super::slot::SlotReader<WORDS>,
    last: Option<BasePose>,
}

impl SlotReader {
    fn new(slot: super::slot::SlotReader<WORDS>) -> Self {
        Self { slot, last: None }
    }

    /// The newest pose written, or `None` before the first. Never waits, never allocates:
    /// a write in progress leaves the one read before.
    fn newest(&mut self) -> Option<BasePose> {
        let Some(v) = self.slot.take() else {
            return self.last;
        };
        let f = |i: usize| f64::from_bits(v[i]);
        self.last = Some(BasePose {
            t: f(0),
            orientation: DQuat::from_xyzw(f(2), f(3), f(4), f(1)),
            gravity: DVec3::new(f(5), f(6), f(7)),
            arrival: self.slot.instant(v[8]),
            angular_speed: f(9),
            angular_acceleration: f(10),
        });
        self.last
    }
}

/// The writing end of the slot (one thread: not `Clone`).
struct PoseWriter {
    slot: super::slot::SlotWriter<WORDS>,
}

impl PoseWriter {
    fn write(&mut self, pose: &BasePose) {
        let q = pose.orientation;
        self.slot.write(&[
            pose.t.to_bits(),
            q.w.to_bits(),
            q.x.to_bits(),
            q.y.to_bits(),
            q.z.to_bits(),
            pose.gravity.x.to_bits(),
            pose.gravity.y.to_bits(),
            pose.gravity.z.to_bits(),
            self.slot.instant_word(pose.arrival),
            pose.angular_speed.to_bits(),
            pose.angular_acceleration.to_bits(),
        ]);
    }
}

/// What a base-pose reader has counted (atomics: read by the daemon while it runs).
#[derive(Debug, Default)]
pub struct PoseCounters {
    /// Orientations received (datagrams, or transforms of the base frame), and IMU readings.
    pub received: AtomicU64,
    /// Orientations written into the slot.
    pub accepted: AtomicU64,
    /// Orientations refused (see [`PoseRejection`]), all reasons.
    pub rejected: AtomicU64,
    /// Of them: from another sender.
    pub foreign: AtomicU64,
    /// Of them: a time that went back.
    pub went_back: AtomicU64,
    /// Of them: a time ahead of the host's clock.
    pub ahead: AtomicU64,
    /// Of them: not a unit quaternion.
    pub not_unit: AtomicU64,
    /// Of them: malformed, NaN or infinite.
    pub malformed: AtomicU64,
    /// Of them: an acceleration (or an IMU's specific force) not finite or beyond 20 g.
    pub acceleration: AtomicU64,
    /// Of them: an IMU reading in another frame than the IMU's.
    pub frame: AtomicU64,
}

impl PoseCounters {
    /// The counts so far.
    pub fn snapshot(&self) -> PoseCounts {
        let load = |a: &AtomicU64| a.load(Ordering::Relaxed);
        PoseCounts {
            received: load(&self.received),
            accepted: load(&self.accepted),
            rejected: load(&self.rejected),
            foreign: load(&self.foreign),
            went_back: load(&self.went_back),
            ahead: load(&self.ahead),
            not_unit: load(&self.not_unit),
            malformed: load(&self.malformed),
            acceleration: load(&self.acceleration),
            frame: load(&self.frame),
        }
    }
}

/// The counts at the end of a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PoseCounts {
    /// Orientations (and IMU readings) received.
    pub received: u64,
    /// Orientations used (written into the slot).
    pub accepted: u64,
    /// Orientations refused, all reasons (the sum of the seven below).
    pub rejected: u64,
    /// Refused: from another sender than the stream's.
    pub foreign: u64,
    /// Refused: a time before the last one used.
    pub went_back: u64,
    /// Refused: a time ahead of the host's clock.
    pub ahead: u64,
    /// Refused: not a unit quaternion.
    pub not_unit: u64,
    /// Refused: malformed, NaN or infinite.
    pub malformed: u64,
    /// Refused: an acceleration (or an IMU's specific force) not finite or beyond 20 g.
    pub acceleration: u64,
    /// Refused: an IMU reading in another frame than the IMU's.
    pub frame: u64,
}

impl PoseCounts {
    /// The refusals by reason, e.g. "3 from another sender, 1 time went back" ("" for none).
    pub fn reasons(&self) -> String {
        reasons(&[
            (self.foreign, "from another sender"),
            (self.went_back, "time went back"),
            (self.ahead, "time ahead of the host clock"),
            (self.not_unit, "not a unit quaternion"),
            (self.malformed, "malformed"),
            (self.acceleration, "acceleration beyond 20 g"),
            (self.frame, "another frame"),
        ])
    }
}

/// Counts of refusals by reason as said: "3 from another sender, 1 time went back" (the
/// reasons counted, in the order given; "" for none).
pub(crate) fn reasons(counts: &[(u64, &str)]) -> String {
    counts
        .iter()
        .filter(|(n, _)| *n > 0)
        .map(|(n, why)| format!("{n} {why}"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// Messages of the reader thread, printed by the daemon's reporting thread.
pub type PoseMessages = ArrayQueue<String>;

/// The reader thread's end: checks each orientation and writes the good ones into the slot.
pub struct PoseInput {
    writer: PoseWriter,
    counters: Arc<PoseCounters>,
    messages: Arc<PoseMessages>,
    /// Refusals are said the first time, then at most once a second.
    refusals: crate::ratelimit::RateLimited,
    first: bool,
    /// The sender heard (UDP); shared with the stream (which may name it).
    sender: Arc<std::sync::Mutex<Heard>>,
    /// The sender the last pose used came from (a new one starts the time anew).
    heard: Option<SocketAddr>,
    /// The time and arrival of the last pose used.
    last: Option<(f64, Instant)>,
    /// The base's rotation from the poses used.
    spin: Spin,
}

impl PoseInput {
    fn new(
        slot: super::slot::SlotWriter<WORDS>,
        counters: &Arc<PoseCounters>,
        messages: &Arc<PoseMessages>,
        sender: &Arc<std::sync::Mutex<Heard>>,
    ) -> Self {
        Self {
            writer: PoseWriter { slot },
            counters: Arc::clone(counters),
            messages: Arc::clone(messages),
            refusals: crate::ratelimit::RateLimited::new(Duration::from_secs(1)),
            first: true,
            sender: Arc::clone(sender),
            heard: None,
            last: None,
            spin: Spin::default(),
        }
    }

    /// One orientation `[w, x, y, z]` at sender time `t` with the base's acceleration
    /// (world frame, m/s², gravity not included; zero when not known), arrived at
    /// `arrival`: checked, then written into the slot (the newest holds), else counted and
    /// said.
    pub fn offer(&mut self, t: f64, wxyz: [f64; 4], acceleration: [f64; 3], arrival: Instant) {
        self.counters.received.fetch_add(1, Ordering::Relaxed);
        match check(t, wxyz).and_then(|(t, q)| Ok((t, q, check_acceleration(acceleration)?))) {
            Ok((t, q, a)) => self.accept(t, q, a, arrival),
            Err(e) => self.reject(&e),
        }
    }

    /// Whether `t`, arrived at `arrival`, follows the last pose used (see the module).
    fn in_time(&self, t: f64, arrival: Instant) -> Result<(), PoseRejection> {
        let Some((last, at)) = self.last else {
            return Ok(());
        };
        let host = arrival.saturating_duration_since(at);
        if host >= RESYNC_AFTER {
            return Ok(());
        }
        let host = host.as_secs_f64();
        if t < last {
            return Err(PoseRejection::WentBack { t, last });
        }
        if t - last > host + MAX_AHEAD {
            return Err(PoseRejection::Ahead {
                t,
                last,
                ahead: t - last,
                host,
            });
        }
        Ok(())
    }

    /// A checked unit quaternion and acceleration: used if its time follows the last one's.
    fn accept(&mut self, t: f64, q: DQuat, acceleration: DVec3, arrival: Instant) {
        let gravity = apparent_gravity(q, acceleration);
        self.use_reading(
            t,
            arrival,
            q,
            gravity,
            |spin| spin.update(t, q),
            || {
                format!(
                    "first base pose (t = {t}): orientation [{}, {}, {}, {}], acceleration {acceleration} m/s² (world), apparent gravity in the base frame {gravity} m/s²",
                    q.w, q.x, q.y, q.z
                )
            },
        );
    }

    /// One IMU reading at sender time `t`: its specific force `force` (`linear_acceleration`,
    /// m/s², IMU frame, +9.81 up at rest) and its angular velocity (rad/s; `None` when the
    /// IMU gives none), for an IMU at `imu_in_base` on the base, arrived at `arrival`:
    /// checked (finite, within [`MAX_ACCELERATION`], its time as a pose's), then its apparent
    /// gravity [`imu_gravity`] written into the slot (orientation: identity, none is known),
    /// else counted and said. The reader checks the frame ([`PoseRejection::Frame`], through
    /// [`PoseInput::reject_in`]). Returns whether it was used.
    pub fn offer_imu(
        &mut self,
        t: f64,
        force: [f64; 3],
        angular_velocity: Option<[f64; 3]>,
        imu_in_base: DQuat,
        arrival: Instant,
    ) -> bool {
        self.counters.received.fetch_add(1, Ordering::Relaxed);
        let omega = angular_velocity.unwrap_or_default();
        if !t.is_finite() || !force.iter().chain(&omega).all(|v| v.is_finite()) {
            self.reject(&PoseRejection::ImuNonFinite {
                t,
                force,
                angular_velocity: omega,
            });
            return false;
        }
        let f = DVec3::from_array(force);
        if f.length() > MAX_ACCELERATION {
            self.reject(&PoseRejection::SpecificForce { force });
            return false;
        }
        let gravity = imu_gravity(imu_in_base, f);
        let omega = DVec3::from_array(omega);
        self.use_reading(
            t,
            arrival,
            DQuat::IDENTITY,
            gravity,
            |spin| match angular_velocity {
                Some(_) => spin.update_rate(t, omega),
                None => (0.0, 0.0),
            },
            || {
                format!(
                    "first IMU reading (t = {t}): specific force {f} m/s² (IMU frame), apparent gravity in the base frame {gravity} m/s²{}",
                    if angular_velocity.is_some() { "" } else { "; no angular velocity (rotating_base not judged)" }
                )
            },
        )
    }

    /// A checked reading (an orientation's or an IMU's apparent gravity): written into the
    /// slot if its time follows the last one's, with the base's rotation from `spin`;
    /// `first` said for the first one used. Returns whether it was used.
    fn use_reading(
        &mut self,
        t: f64,
        arrival: Instant,
        orientation: DQuat,
        gravity: DVec3,
        spin: impl FnOnce(&mut Spin) -> (f64, f64),
        first: impl FnOnce() -> String,
    ) -> bool {
        if let Err(e) = self.in_time(t, arrival) {
            self.reject(&e);
            return false;
        }
        // A stream that starts (anew: a new sender, a resync) has no rotation known yet.
        if self
            .last
            .is_none_or(|(_, at)| arrival.saturating_duration_since(at) >= RESYNC_AFTER)
        {
            self.spin = Spin::default();
        }
        self.last = Some((t, arrival));
        let (angular_speed, angular_acceleration) = spin(&mut self.spin);
        self.writer.write(&BasePose {
            t,
            orientation,
            gravity,
            arrival,
            angular_speed,
            angular_acceleration,
        });
        if self.first {
            self.first = false;
            self.say(first());
        }
        self.counters.accepted.fetch_add(1, Ordering::Relaxed);
        true
    }

    /// Counts a refused pose by its reason and says why (the first, then at most once a second).
    fn reject(&mut self, why: &PoseRejection) {
        self.count_reason(why);
        self.refuse(why);
    }

    /// Counts one message received that the reader refuses itself (with
    /// [`PoseInput::reject_in`]: its frame, its bytes).
    pub fn count_received(&self) {
        self.counters.received.fetch_add(1, Ordering::Relaxed);
    }

    /// `PoseInput::reject` of a pose described by `context` (e.g. the topic and frame).
    pub fn reject_in(&mut self, context: &str, why: &PoseRejection) {
        self.count_reason(why);
        self.refuse(&format!("{context}: {why}"));
    }

    fn count_reason(&self, why: &PoseRejection) {
        let c = &self.counters;
        let reason = match why {
            PoseRejection::ForeignSender { .. } => &c.foreign,
            PoseRejection::WentBack { .. } => &c.went_back,
            PoseRejection::Ahead { .. } => &c.ahead,
            PoseRejection::NotUnit { .. } => &c.not_unit,
            PoseRejection::Syntax(_)
            | PoseRejection::NonFinite { .. }
            | PoseRejection::ImuNonFinite { .. }
            | PoseRejection::NotImu(_)
            | PoseRejection::NoAcceleration => &c.malformed,
            PoseRejection::Acceleration { .. } | PoseRejection::SpecificForce { .. } => &c.acceleration,
            PoseRejection::Frame { .. } => &c.frame,
        };
        reason.fetch_add(1, Ordering::Relaxed);
    }

    /// Counts a refusal in all and says it (the first, then at most once a second).
    fn refuse(&mut self, why: &dyn std::fmt::Display) {
        let n = self.counters.rejected.fetch_add(1, Ordering::Relaxed) + 1;
        if self.refusals.admit().is_some() {
            let why = crate::ratelimit::cut(why.to_string(), 4 * crate::ratelimit::MAX_ECHO);
            self.say(format!("base pose rejected ({n} so far): {why}"));
        }
    }

    /// Counts a message received and parses it as a datagram of the UDP stream.
    pub fn datagram(&mut self, bytes: &[u8], arrival: Instant) {
        self.counters.received.fetch_add(1, Ordering::Relaxed);
        match parse_datagram(bytes) {
            Ok((t, q, a)) => self.accept(t, q, a, arrival),
            Err(e) => self.reject(&e),
        }
    }

    /// A datagram of the UDP stream from `from`: refused unless `from` is the stream's
    /// sender; with anyone heard yet ([`Sender::First`]), the first whose datagram is a good
    /// pose becomes it.
    pub fn datagram_from(&mut self, bytes: &[u8], from: SocketAddr, arrival: Instant) {
        let heard = self.sender.lock().map_or(Heard::Nobody, |s| *s);
        let foreign = |sender: String| PoseRejection::ForeignSender { from, sender };
        match heard {
            Heard::Only(sender) if sender == from => {
                if self.heard != Some(from) {
                    // Named after the poses of another were used: its time is not this one's.
                    self.heard = Some(from);
                    self.last = None;
                }
                self.datagram(bytes, arrival)
            }
            Heard::Only(sender) => {
                self.counters.received.fetch_add(1, Ordering::Relaxed);
                self.reject(&foreign(sender.to_string()))
            }
            Heard::Nobody => {
                self.counters.received.fetch_add(1, Ordering::Relaxed);
                self.reject(&foreign("none yet".into()))
            }
            Heard::Anyone => {
                let before = self.counters.accepted.load(Ordering::Relaxed);
                self.datagram(bytes, arrival);
                if self.counters.accepted.load(Ordering::Relaxed) > before {
                    self.heard = Some(from);
                    if let Ok(mut s) = self.sender.lock() {
                        if *s == Heard::Anyone {
                            *s = Heard::Only(from);
                        }
                    }
                    self.say(format!(
                        "base poses are heard from {from} only from now on (name the sender with ?from=IP:PORT to fix it beforehand)"
                    ));
                }
            }
        }
    }

    /// A message for the log (the oldest is dropped when nobody reads them).
    pub fn say(&self, message: String) {
        self.messages.force_push(message);
    }
}

/// The estimating thread's end of a base-pose stream (and the reader threads it owns).
pub struct BasePoseStream {
    /// The orientations' slot (or the IMU's, for an IMU alone).
    poses: SlotReader,
    /// An IMU's beside the orientations' ([`BasePoseStream::imu_input`]): its newest wins.
    imu: Option<SlotReader>,
    counters: Arc<PoseCounters>,
    messages: Arc<PoseMessages>,
    stop: Arc<AtomicBool>,
    threads: Vec<JoinHandle<()>>,
    describe: String,
    udp: Option<SocketAddr>,
    sender: Arc<std::sync::Mutex<Heard>>,
    /// Whether the sender was named (`?from=`).
    named: bool,
}

impl BasePoseStream {
    /// A stream with no reader yet, and the input its reader writes to; start the reader
    /// thread with the input, and hand it (and its stop flag, [`BasePoseStream::stop_flag`])
    /// back with [`BasePoseStream::with_thread`].
    pub fn new(describe: impl Into<String>) -> (Self, PoseInput) {
        let (writer, reader) = super::slot::slot();
        let counters = Arc::new(PoseCounters::default());
        let messages = Arc::new(ArrayQueue::new(64));
        let sender = Arc::new(std::sync::Mutex::new(Heard::Anyone));
        let input = PoseInput::new(writer, &counters, &messages, &sender);
        (
            Self {
                poses: SlotReader::new(reader),
                imu: None,
                counters,
                messages,
                stop: Arc::new(AtomicBool::new(false)),
                threads: Vec::new(),
                describe: describe.into(),
                udp: None,
                sender,
                named: false,
            },
            input,
        )
    }

    /// The input of an IMU beside this stream's orientations: its readings go into a slot
    /// of their own, counted and said with the orientations', and its newest reading wins
    /// over the newest orientation ([`BasePoseStream::newest`]); `describe` is added to the
    /// stream's. Start its reader thread with it and hand it back with
    /// [`BasePoseStream::with_thread`]. A second call replaces the first's slot.
    pub fn imu_input(&mut self, describe: &str) -> PoseInput {
        let (writer, reader) = super::slot::slot();
        self.imu = Some(SlotReader::new(reader));
        self.describe = format!("{} and {describe}", self.describe);
        let anyone = Arc::new(std::sync::Mutex::new(Heard::Anyone));
        PoseInput::new(writer, &self.counters, &self.messages, &anyone)
    }

    /// The flag that tells the reader threads to end (set by [`BasePoseStream::finish`]).
    pub fn stop_flag(&self) -> Arc<AtomicBool> {
        Arc::clone(&self.stop)
    }

    /// Keeps a reader thread, to join it at the end.
    pub fn with_thread(mut self, thread: JoinHandle<()>) -> Self {
        self.threads.push(thread);
        self
    }

    /// Binds `address` (a loopback address; port 0: a free one) and reads its datagrams
    /// on a thread of its own, heard from `from` only (see [`Sender`]).
    pub fn udp(address: SocketAddr, from: Sender) -> Result<Self, BasePoseError> {
        if !address.ip().is_loopback() {
            return Err(BasePoseError::Spec {
                given: format!("udp://{address}"),
                message: "not a loopback address: the base-pose stream is read on this machine only".into(),
            });
        }
        let socket_err = |e: std::io::Error| BasePoseError::Socket {
            address,
            message: e.to_string(),
        };
        let socket = UdpSocket::bind(address).map_err(socket_err)?;
        socket
            .set_read_timeout(Some(Duration::from_millis(50)))
            .map_err(socket_err)?;
        let bound = socket.local_addr().map_err(socket_err)?;
        let describe = match from {
            Sender::Named(f) => format!("base poses on udp://{bound} from {f}"),
            _ => format!("base poses on udp://{bound}"),
        };
        let (mut stream, mut input) = Self::new(describe);
        stream.udp = Some(bound);
        stream.named = matches!(from, Sender::Named(_));
        if let Ok(mut s) = stream.sender.lock() {
            *s = match from {
                Sender::First => Heard::Anyone,
                Sender::Named(f) => Heard::Only(f),
                Sender::Later => Heard::Nobody,
            };
        }
        let stop = stream.stop_flag();
        let messages = stream.message_queue();
        let thread = spawn_udp_reader(
            "rodshape-base-pose",
            socket,
            stop,
            move |bytes, from, arrival| input.datagram_from(bytes, from, arrival),
            move |e| {
                messages.force_push(format!("base pose socket: {e}"));
            },
        )
        .map_err(|e| BasePoseError::Thread(e.to_string()))?;
        Ok(stream.with_thread(thread))
    }

    /// What it reads, for messages ("base poses on udp://127.0.0.1:PORT").
    pub fn describe(&self) -> &str {
        &self.describe
    }

    /// The UDP address bound, when the stream is UDP (port 0 given: the one taken).
    pub fn udp_address(&self) -> Option<SocketAddr> {
        self.udp
    }

    /// Hears the UDP stream from `sender` only (the simulator of the same run, which sends
    /// from a port of its own); refused when `?from=` named another.
    pub fn hear_only(&mut self, sender: SocketAddr) -> Result<(), BasePoseError> {
        let mut s = self
            .sender
            .lock()
            .map_err(|_| BasePoseError::Thread("poisoned".into()))?;
        match *s {
            Heard::Only(named) if self.named && named != sender => Err(BasePoseError::Spec {
                given: self.describe.clone(),
                message: format!(
                    "the simulator sends its base poses from {sender}, not from {named}: leave ?from= out with a simulated sensor"
                ),
            }),
            _ => {
                *s = Heard::Only(sender);
                self.describe = format!(
                    "{} from {sender}",
                    self.describe.split(" from ").next().unwrap_or_default()
                );
                Ok(())
            }
        }
    }

    /// The newest orientation (with an IMU beside it, the IMU's newest reading once there
    /// is one: it wins), or `None` before the first. Never waits, never allocates: a write
    /// in progress leaves the one read before.
    pub fn newest(&mut self) -> Option<BasePose> {
        match self.imu.as_mut().and_then(SlotReader::newest) {
            Some(reading) => Some(reading),
            None => self.poses.newest(),
        }
    }

    /// The reader's messages not yet taken (for the log).
    pub fn messages(&self) -> &PoseMessages {
        &self.messages
    }

    /// The reader's message queue, shared (the daemon's reporting thread prints from it).
    pub fn message_queue(&self) -> Arc<PoseMessages> {
        Arc::clone(&self.messages)
    }

    /// The reader's counters, shared (the status line reads them while it runs).
    pub fn counters(&self) -> Arc<PoseCounters> {
        Arc::clone(&self.counters)
    }

    /// The counts so far.
    pub fn counts(&self) -> PoseCounts {
        self.counters.snapshot()
    }

    /// Stops the reader threads and returns the final counts.
    pub fn finish(&mut self) -> PoseCounts {
        self.stop.store(true, Ordering::Release);
        for t in self.threads.drain(..) {
            let _ = t.join();
        }
        self.counts()
    }
}

impl Drop for BasePoseStream {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Release);
    }
}

impl std::fmt::Debug for BasePoseStream {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BasePoseStream")
            .field("describe", &self.describe)
            .field("counts", &self.counts())
            .finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn datagrams_are_checked() {
        let (t, q, a) = parse_datagram(br#"{"t": 1.5, "orientation": [1, 0, 0, 0], "frame": "flange"}"#).unwrap();
        assert_eq!((t, q, a), (1.5, DQuat::IDENTITY, DVec3::ZERO));
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let text = format!(r#"{{"t":0,"orientation":[{h},0,{h},0]}}"#);
        let (_, q, _) = parse_datagram(text.as_bytes()).unwrap();
        // A quarter turn about y: the world's -z is the base's +x.
        assert!((gravity_in_base(q) - DVec3::new(9.81, 0.0, 0.0)).length() < 1e-14);
        for (bad, says) in [
            (&br#"{"t":0,"orientation":[1,0,0]}"#[..], "not {"),
            (br#"{"orientation":[1,0,0,0]}"#, "missing field `t`"),
            (br#"{"t":0,"orientation":[NaN,0,0,0]}"#, "NaN"),
            (br#"{"t":0,"orientation":[1,0,0,0.1]}"#, "|q| = 1.004988"),
            (br#"{"t":0,"orientation":[0,0,0,0]}"#, "|q| = 0.000000"),
            (b"\xff\x00", "not {"),
        ] {
            let e = parse_datagram(bad).unwrap_err().to_string();
            assert!(e.contains(says), "{e}");
        }
        assert!(check(f64::INFINITY, [1.0, 0.0, 0.0, 0.0]).is_err());
        // Within the tolerance: normalised.
        let (_, q) = check(0.0, [1.0005, 0.0, 0.0, 0.0]).unwrap();
        assert!((q.length() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn accelerations_are_checked_and_make_the_apparent_gravity() {
        let (_, q, a) =
            parse_datagram(br#"{"t": 2, "orientation": [1, 0, 0, 0], "acceleration": [0, 0, 9.81]}"#).unwrap();
        // Accelerating up by g: twice the weight, exactly.
        assert_eq!(apparent_gravity(q, a), DVec3::new(0.0, 0.0, -2.0 * STANDARD_GRAVITY));
        // Free fall: none.
        assert_eq!(apparent_gravity(q, DVec3::new(0.0, 0.0, -9.81)), DVec3::ZERO);
        // The acceleration is the world's: after a quarter turn about y the world's +x is the
        // base's +z, and accelerating along it weighs the rod towards the base's -z.
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let quarter = DQuat::from_xyzw(0.0, h, 0.0, h);
        let g = apparent_gravity(quarter, DVec3::new(2.0, 0.0, 0.0));
        assert!((g - DVec3::new(9.81, 0.0, -2.0)).length() < 1e-14, "{g}");
        assert_eq!(apparent_gravity(quarter, DVec3::ZERO), gravity_in_base(quarter));
        assert!(check_acceleration([0.0, 0.0, MAX_ACCELERATION]).is_ok());
        for (bad, says) in [
            (
                &br#"{"t":0,"orientation":[1,0,0,0],"acceleration":[0,0,197]}"#[..],
                "beyond 20 g",
            ),
            (
                br#"{"t":0,"orientation":[1,0,0,0],"acceleration":[1e300,1e300,0]}"#,
                "beyond 20 g",
            ),
            (br#"{"t":0,"orientation":[1,0,0,0],"acceleration":[0,0]}"#, "not {"),
            (br#"{"t":0,"orientation":[1,0,0,0],"acceleration":[0,NaN,0]}"#, "NaN"),
        ] {
            let e = parse_datagram(bad).unwrap_err().to_string();
            assert!(e.contains(says), "{e}");
        }
        // Offered (the ROS 2 path): a NaN is refused as beyond, and counted so.
        let (stream, mut input) = BasePoseStream::new("test");
        let now = Instant::now();
        input.offer(0.0, [1.0, 0.0, 0.0, 0.0], [f64::NAN, 0.0, 0.0], now);
        input.offer(0.0, [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 300.0], now);
        input.offer(0.0, [1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 9.81], now);
        let c = stream.counts();
        assert_eq!((c.accepted, c.rejected, c.acceleration), (1, 2, 2), "{c:?}");
        assert_eq!(c.reasons(), "2 acceleration beyond 20 g");
    }

    #[test]
    fn imu_readings_give_the_apparent_gravity_and_are_checked() {
        let g = DVec3::new(0.0, 0.0, -STANDARD_GRAVITY);
        // At rest with the base's axes: it reads +9.81 up, the rod weighs down.
        assert_eq!(imu_gravity(DQuat::IDENTITY, -g), g);
        // On a tilted base at rest it reads -R^T g: the orientation's gravity, R^T g.
        let tilt = DQuat::from_axis_angle(DVec3::new(0.3, 1.0, 0.2).normalize(), 0.5);
        let f = -(tilt.inverse() * g);
        assert!((imu_gravity(DQuat::IDENTITY, f) - apparent_gravity(tilt, DVec3::ZERO)).length() < 1e-14);
        // Mounted turned on the base (v_base = M v_imu), it reads M^T of that: the same gravity.
        let m = DQuat::from_rotation_z(std::f64::consts::FRAC_PI_2) * DQuat::from_rotation_x(0.3);
        let g_turned = imu_gravity(m, m.inverse() * f);
        assert!(
            (g_turned - apparent_gravity(tilt, DVec3::ZERO)).length() < 1e-14,
            "{g_turned}"
        );
        // Accelerating up by g it reads 2 g up: the orientation path's R^T (g - a), twice the weight.
        let a = DVec3::new(0.0, 0.0, STANDARD_GRAVITY);
        assert_eq!(
            imu_gravity(DQuat::IDENTITY, a - g),
            apparent_gravity(DQuat::IDENTITY, a)
        );
        assert_eq!(imu_gravity(DQuat::IDENTITY, a - g), 2.0 * g);

        let (mut stream, mut input) = BasePoseStream::new("imu");
        let now = Instant::now();
        let id = DQuat::IDENTITY;
        input.offer_imu(1.0, [0.0, 0.0, 9.81], Some([0.0, 0.0, 0.5]), id, now);
        let p = stream.newest().unwrap();
        assert_eq!((p.t, p.gravity, p.orientation), (1.0, g, DQuat::IDENTITY));
        assert_eq!((p.angular_speed, p.angular_acceleration), (0.5, 0.0));
        input.offer_imu(1.001, [f64::NAN, 0.0, 9.81], None, id, now);
        input.offer_imu(1.002, [0.0, 0.0, 197.0], None, id, now);
        input.offer_imu(1.003, [150.0, -150.0, 0.0], None, id, now);
        input.offer_imu(0.5, [0.0, 0.0, 9.81], None, id, now);
        input.offer_imu(f64::INFINITY, [0.0, 0.0, 9.81], None, id, now);
        input.offer_imu(1.004, [0.0, 0.0, 9.81], Some([0.0, f64::NAN, 0.0]), id, now);
        input.offer_imu(1.0 + 2.0 * MAX_AHEAD, [0.0, 0.0, 9.81], None, id, now);
        let c = stream.counts();
        assert_eq!((c.received, c.accepted, c.rejected), (8, 1, 7), "{c:?}");
        assert_eq!(
            (c.malformed, c.acceleration, c.went_back, c.ahead),
            (3, 2, 1, 1),
            "{c:?}"
        );
        assert_eq!(
            c.reasons(),
            "1 time went back, 1 time ahead of the host clock, 3 malformed, 2 acceleration beyond 20 g"
        );
        // The last good one holds.
        assert_eq!(stream.newest().unwrap().t, 1.0);
        let said: Vec<String> = std::iter::from_fn(|| stream.messages().pop()).collect();
        assert!(said[0].contains("first IMU reading (t = 1)"), "{said:?}");
        assert!(said.iter().any(|m| m.contains("NaN or infinite")), "{said:?}");
        // Without a gyro, no rotation is judged.
        input.offer_imu(1.01, [0.0, 0.0, 9.81], None, id, now);
        let p = stream.newest().unwrap();
        assert_eq!((p.angular_speed, p.angular_acceleration), (0.0, 0.0));
        // A frame refused by the reader is counted by its reason.
        input.count_received();
        let why = PoseRejection::Frame {
            frame: "other".into(),
            expected: "imu_link".into(),
        };
        input.reject_in("/imu", &why);
        assert_eq!(stream.counts().frame, 1);
        assert!(stream.counts().reasons().ends_with("1 another frame"));
    }

    #[test]
    fn a_gyro_gives_the_spin() {
        // omega = (0, 0, 3 t): the speed at once, the angular acceleration 3 rad/s² after
        // SPIN_INTERVAL.
        let mut spin = Spin::default();
        let mut last = (0.0, 0.0);
        for k in 0..=20 {
            let t = k as f64 * 1e-3;
            last = spin.update_rate(t, DVec3::new(0.0, 0.0, 3.0 * t));
            if k < 10 {
                assert_eq!(last.1, 0.0, "{k}");
            }
        }
        assert!((last.0 - 0.06).abs() < 1e-12 && (last.1 - 3.0).abs() < 1e-9, "{last:?}");
    }

    #[test]
    fn an_imu_beside_an_orientation_stream_wins_once_it_reads() {
        let (mut stream, mut poses) = BasePoseStream::new("poses");
        let mut imu = stream.imu_input("imu");
        assert_eq!(stream.describe(), "poses and imu");
        assert!(stream.newest().is_none());
        let now = Instant::now();
        let tilt = DQuat::from_rotation_x(0.6);
        let wxyz = [tilt.w, tilt.x, tilt.y, tilt.z];
        // Before the IMU's first reading: the orientation's gravity.
        poses.offer(1.0, wxyz, [0.0; 3], now);
        let p = stream.newest().unwrap();
        assert_eq!((p.t, p.gravity), (1.0, apparent_gravity(tilt, DVec3::ZERO)));
        // The IMU's reading wins, alone: not added to the orientation's gravity.
        imu.offer_imu(50.0, [0.0, 0.0, 2.0 * 9.81], None, DQuat::IDENTITY, now);
        let p = stream.newest().unwrap();
        assert_eq!((p.t, p.gravity), (50.0, DVec3::new(0.0, 0.0, -2.0 * 9.81)));
        // Newer orientations do not replace it; each stream's time is its own.
        poses.offer(2.0, wxyz, [0.0, 0.0, 5.0], now);
        assert_eq!(stream.newest().unwrap().t, 50.0);
        imu.offer_imu(50.5, [0.0, 0.0, 9.81], None, DQuat::IDENTITY, now);
        assert_eq!(stream.newest().unwrap().gravity, DVec3::new(0.0, 0.0, -9.81));
        // Counted together.
        imu.offer_imu(49.0, [0.0, 0.0, 9.81], None, DQuat::IDENTITY, now);
        let c = stream.counts();
        assert_eq!((c.received, c.accepted, c.went_back), (5, 4, 1), "{c:?}");
    }

    #[test]
    fn imu_specs_are_ros2_topics() {
        assert_eq!(parse_imu_spec("ros2:/imu").unwrap(), "/imu");
        for bad in ["ros2:", "udp://127.0.0.1:1", "/imu"] {
            let e = parse_imu_spec(bad).unwrap_err().to_string();
            assert!(e.contains("--base-imu") && e.contains("ros2:/TOPIC"), "{e}");
        }
    }

    #[test]
    fn the_spin_is_the_orientations_finite_differences() {
        // A constant turn rate about an oblique axis, poses every 1 ms: the rate after the
        // first interval, no angular acceleration.
        let axis = DVec3::new(1.0, 2.0, 2.0) / 3.0;
        let mut spin = Spin::default();
        assert_eq!(spin.update(0.0, DQuat::IDENTITY), (0.0, 0.0));
        let mut last = (0.0, 0.0);
        for k in 1..=100 {
            let t = k as f64 * 1e-3;
            last = spin.update(t, DQuat::from_axis_angle(axis, 3.0 * t));
        }
        assert!((last.0 - 3.0).abs() < 1e-9 && last.1 < 1e-6, "{last:?}");
        // A uniformly accelerated turn, angle 2.5 t², from a tilted start: 5 rad/s² (the
        // differences are exact for a quadratic angle: the mean rate over an interval is the
        // rate at its middle).
        let start = DQuat::from_rotation_x(0.7);
        let mut spin = Spin::default();
        for k in 0..=200 {
            let t = k as f64 * 1e-3;
            last = spin.update(t, start * DQuat::from_axis_angle(axis, 2.5 * t * t));
        }
        assert!((last.1 - 5.0).abs() < 1e-6, "{last:?}");
        // The rate at the middle of the last interval (10 to 11 ms: the times' rounding).
        assert!((5.0 * 0.189..=5.0 * 0.195 + 1e-9).contains(&last.0), "{last:?}");
        // A still base: nothing, whatever its orientation.
        let mut spin = Spin::default();
        for k in 0..100 {
            last = spin.update(k as f64 * 1e-3, start);
        }
        assert_eq!(last, (0.0, 0.0));
        // 1 m, 0.2 kg/m, EI = 1 N m²: 1.2 EI / (rho A L³) = 6 m/s²; no mass: never.
        let rod = crate::Rod::uniform(1.0, [0.7, 1.0, 1.0]).unwrap();
        assert_eq!(rotating_base_limit(&rod), f64::INFINITY);
        let rod = rod.with_gravity(0.2, DVec3::new(0.0, 0.0, -9.81)).unwrap();
        assert!((rotating_base_limit(&rod) - 6.0).abs() < 1e-12);
    }

    #[test]
    fn specs_are_loopback_addresses_or_ros2_topics() {
        assert_eq!(
            BasePoseSpec::parse("udp://127.0.0.1:9870").unwrap(),
            BasePoseSpec::Udp("127.0.0.1:9870".parse().unwrap(), None)
        );
        assert_eq!(
            BasePoseSpec::parse("udp://[::1]:9870").unwrap(),
            BasePoseSpec::Udp("[::1]:9870".parse().unwrap(), None)
        );
        assert_eq!(
            BasePoseSpec::parse("udp://127.0.0.1:9870?from=127.0.0.1:9871").unwrap(),
            BasePoseSpec::Udp(
                "127.0.0.1:9870".parse().unwrap(),
                Some("127.0.0.1:9871".parse().unwrap())
            )
        );
        assert_eq!(
            BasePoseSpec::parse("ros2:/tf").unwrap(),
            BasePoseSpec::Ros2("/tf".into())
        );
        for (bad, says) in [
            ("udp://localhost:9870", "is a name"),
            ("udp://robot.local:9870", "is a name"),
            ("udp://192.168.1.4:9870", "not a loopback address"),
            ("udp://0.0.0.0:9870", "not a loopback address"),
            ("udp://127.0.0.1", "a port number"),
            ("tcp://127.0.0.1:1", "expected udp://"),
            ("ros2:", "ros2:/TOPIC"),
            ("udp://127.0.0.1:9870?to=127.0.0.1:1", "?from=IP:PORT"),
            ("udp://127.0.0.1:9870?from=robot:1", "the sender's IP:PORT"),
            ("udp://127.0.0.1:9870?from=10.0.0.1:1", "loopback"),
            ("udp://127.0.0.1:9870?from=127.0.0.1:0", "has a port"),
        ] {
            let e = BasePoseSpec::parse(bad).unwrap_err().to_string();
            assert!(e.contains(says), "{bad}: {e}");
        }
    }

    /// The slot never hands out a torn pose: a writer thread writes poses whose every
    /// word follows from one counter, the reader checks each one it takes.
    #[test]
    fn the_slot_is_never_torn() {
        let (mut stream, mut input) = BasePoseStream::new("test");
        let stop = stream.stop_flag();
        let writer = thread::spawn(move || {
            let mut k = 0u64;
            while !stop.load(Ordering::Acquire) {
                k += 1;
                let c = k as f64;
                input.writer.write(&BasePose {
                    t: c,
                    orientation: DQuat::from_xyzw(c + 1.0, c + 2.0, c + 3.0, c),
                    gravity: DVec3::new(c + 4.0, c + 5.0, c + 6.0),
                    arrival: Instant::now(),
                    angular_speed: c + 7.0,
                    angular_acceleration: c + 8.0,
                });
            }
            k
        });
        let (mut seen, mut last) = (0u64, 0.0);
        let t0 = Instant::now();
        // At least 200 ms and more than 10 poses taken: on a loaded machine the reader may
        // find the writer mid-write for a long while (it then keeps the pose before), and
        // how soon it takes ten is the scheduler's, not the slot's (up to 30 s).
        while t0.elapsed() < Duration::from_millis(200) || (seen <= 10 && t0.elapsed() < Duration::from_secs(30)) {
            if let Some(p) = stream.newest() {
                let c = p.t;
                assert_eq!(
                    [p.orientation.w, p.orientation.x, p.orientation.y, p.orientation.z],
                    [c, c + 1.0, c + 2.0, c + 3.0]
                );
                assert_eq!(p.gravity, DVec3::new(c + 4.0, c + 5.0, c + 6.0));
                assert_eq!((p.angular_speed, p.angular_acceleration), (c + 7.0, c + 8.0));
                assert!(c >= last, "the newest never goes back");
                if c > last {
                    seen += 1;
                }
                last = c;
            }
        }
        stream.stop.store(true, Ordering::Release);
        let written = writer.join().unwrap();
        assert!(seen > 10 && written > seen, "{seen} of {written}");
    }

    #[test]
    fn a_time_that_goes_back_or_runs_ahead_is_refused() {
        let (stream, mut input) = BasePoseStream::new("test");
        let t0 = Instant::now();
        let at = |ms: u64| t0 + Duration::from_millis(ms);
        let id = [1.0, 0.0, 0.0, 0.0];
        input.offer(10.0, id, [0.0; 3], at(0));
        input.offer(10.1, id, [0.0; 3], at(100));
        // Back; ahead of the host's 0.2 s by more than MAX_AHEAD; equal is not back.
        input.offer(10.05, id, [0.0; 3], at(200));
        input.offer(11.5, id, [0.0; 3], at(300));
        input.offer(10.1, id, [0.0; 3], at(300));
        input.offer(10.1 + MAX_AHEAD, id, [0.0; 3], at(400));
        // After RESYNC_AFTER without a pose used, the next good one starts anew.
        input.offer(0.5, id, [0.0; 3], at(400) + RESYNC_AFTER);
        let c = stream.counts();
        assert_eq!((c.received, c.accepted, c.rejected), (7, 5, 2), "{c:?}");
        assert_eq!((c.went_back, c.ahead), (1, 1), "{c:?}");
        assert_eq!(c.reasons(), "1 time went back, 1 time ahead of the host clock");
        let said: Vec<String> = std::iter::from_fn(|| stream.messages().pop()).collect();
        assert!(said.iter().any(|m| m.contains("t = 10.05 is before")), "{said:?}");
    }

    #[test]
    fn a_named_sender_is_the_only_one_heard() {
        let ours = UdpSocket::bind("127.0.0.1:0").unwrap();
        let other = UdpSocket::bind("127.0.0.1:0").unwrap();
        let named = ours.local_addr().unwrap();
        let mut stream = BasePoseStream::udp("127.0.0.1:0".parse().unwrap(), Sender::Named(named)).unwrap();
        let to = stream.udp_address().unwrap();
        other.send_to(br#"{"t":999,"orientation":[0,1,0,0]}"#, to).unwrap();
        ours.send_to(br#"{"t":1,"orientation":[1,0,0,0]}"#, to).unwrap();
        ours.send_to(br#"{"t":2,"orientation":[0.9,0,0,0]}"#, to).unwrap();
        let t0 = Instant::now();
        while stream.counts().received < 3 && t0.elapsed() < Duration::from_secs(5) {
            thread::sleep(Duration::from_millis(1));
        }
        assert_eq!(stream.newest().unwrap().t, 1.0);
        let c = stream.finish();
        assert_eq!((c.accepted, c.foreign, c.not_unit), (1, 1, 1), "{c:?}");
        // A simulator named later: nobody heard before it.
        let mut stream = BasePoseStream::udp("127.0.0.1:0".parse().unwrap(), Sender::Later).unwrap();
        let to = stream.udp_address().unwrap();
        other.send_to(br#"{"t":999,"orientation":[0,1,0,0]}"#, to).unwrap();
        let t0 = Instant::now();
        while stream.counts().received < 1 && t0.elapsed() < Duration::from_secs(5) {
            thread::sleep(Duration::from_millis(1));
        }
        stream.hear_only(named).unwrap();
        ours.send_to(br#"{"t":1,"orientation":[1,0,0,0]}"#, to).unwrap();
        while stream.counts().received < 2 && t0.elapsed() < Duration::from_secs(5) {
            thread::sleep(Duration::from_millis(1));
        }
        assert_eq!(stream.newest().unwrap().t, 1.0);
        let c = stream.finish();
        assert_eq!((c.accepted, c.foreign), (1, 1), "{c:?}");
        // ?from= naming another than the simulator is refused.
        let mut stream = BasePoseStream::udp("127.0.0.1:0".parse().unwrap(), Sender::Named(named)).unwrap();
        let e = stream.hear_only(other.local_addr().unwrap()).unwrap_err().to_string();
        assert!(e.contains("leave ?from= out"), "{e}");
    }

    #[test]
    fn the_udp_reader_takes_good_datagrams_and_counts_the_rest() {
        let mut stream = BasePoseStream::udp("127.0.0.1:0".parse().unwrap(), Sender::First).unwrap();
        let to = stream.udp_address().unwrap();
        assert!(stream.newest().is_none());
        let tx = UdpSocket::bind("127.0.0.1:0").unwrap();
        tx.send_to(br#"{"t":1,"orientation":[1,0,0,0.5]}"#, to).unwrap();
        tx.send_to(b"hello", to).unwrap();
        let before = Instant::now();
        tx.send_to(br#"{"t":2,"orientation":[0,1,0,0]}"#, to).unwrap();
        let t0 = Instant::now();
        while stream.counts().received < 3 && t0.elapsed() < Duration::from_secs(5) {
            thread::sleep(Duration::from_millis(1));
        }
        let p = stream.newest().unwrap();
        assert_eq!(p.t, 2.0);
        // Half a turn about x: gravity points up in the base frame.
        assert!((p.gravity - DVec3::new(0.0, 0.0, 9.81)).length() < 1e-14);
        assert!(p.arrival >= before);
        assert_eq!(
            stream.finish(),
            PoseCounts {
                received: 3,
                accepted: 1,
                rejected: 2,
                not_unit: 1,
                malformed: 1,
                ..PoseCounts::default()
            }
        );
        let said: Vec<String> = std::iter::from_fn(|| stream.messages().pop()).collect();
        assert!(said.iter().any(|m| m.contains("rejected (1 so far)")), "{said:?}");
        assert!(
            BasePoseStream::udp("10.0.0.1:9".parse().unwrap(), Sender::First)
                .unwrap_err()
                .to_string()
                .contains("loopback")
        );
    }
}
