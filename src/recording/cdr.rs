//! The per-sample messages of an MCAP recording, in ROS 2's CDR (message encoding `cdr`,
//! schema encoding `ros2msg`: Foxglove, `mcap` and every ROS 2 tool read them): the raw
//! samples (`rodshape/msg/WrenchSample` on `/wrench`) and the estimates
//! (`rodshape/msg/Shape` on `/shape`). Their definitions are [`WRENCH_SAMPLE_MSG`] and
//! [`SHAPE_MSG`]; the structs below follow them field for field (CDR has no field names:
//! the order is the format).
//!
//! Binary, so every number reads back as the same f64 (NaN and infinities included), at a
//! fraction of JSON's cost to write and to compress (docs/daemon.md, "Recording").
//! An optional field is a sequence of zero or one element.

use std::borrow::Cow;

use byteorder::LittleEndian;
use serde::{Deserialize, Serialize};

use crate::internal::InternalLoad;
use crate::msg::{Header, Point, Pose, Quaternion, Time, Vector3, Wrench};
use crate::output::{ShapeRecord, Uncertainty, flags};
use crate::sensor::WrenchSample;

/// CDR's encapsulation header for little-endian plain CDR, first in every message.
const ENCAPSULATION: [u8; 4] = [0, 1, 0, 0];

const DEPENDENCIES: &str = "================================================================================
MSG: std_msgs/Header
builtin_interfaces/Time stamp
string frame_id
================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
================================================================================
MSG: geometry_msgs/Wrench
geometry_msgs/Vector3 force
geometry_msgs/Vector3 torque
================================================================================
MSG: geometry_msgs/Vector3
float64 x
float64 y
float64 z
================================================================================
MSG: geometry_msgs/Point
float64 x
float64 y
float64 z
================================================================================
MSG: geometry_msgs/Pose
geometry_msgs/Point position
geometry_msgs/Quaternion orientation
================================================================================
MSG: geometry_msgs/Quaternion
float64 x
float64 y
float64 z
float64 w
";

/// The schema name of `/wrench`.
pub const WRENCH_SAMPLE: &str = "rodshape/msg/WrenchSample";
/// The schema name of `/shape`.
pub const SHAPE: &str = "rodshape/msg/Shape";

/// `rodshape/msg/WrenchSample`, with the definitions it uses after it (`ros2msg`).
pub fn wrench_sample_msg() -> String {
    format!("{WRENCH_SAMPLE_MSG}{DEPENDENCIES}")
}

/// `rodshape/msg/Shape`, with the definitions it uses after it (`ros2msg`).
pub fn shape_msg() -> String {
    format!("{SHAPE_MSG}{INTERNAL_LOAD_MSG}{DEPENDENCIES}")
}

/// The definition of `rodshape/msg/WrenchSample`.
pub const WRENCH_SAMPLE_MSG: &str = "# One raw sample of the base wrench as the sensor delivered it, before estimation:
# what the rod applies to its base, base frame, moment about p0, N and N·m.
std_msgs/Header header      # stamp: its host time; frame_id: base
uint64 seq
float64 host_time           # Unix s, to the bit what the estimate used
uint32[] sensor_time        # the sensor's own clock, µs; empty: none
uint16 status               # the sensor's status bits
geometry_msgs/Wrench wrench # NaN where the sample was not finite
bool shed                   # the daemon shed it (overload): not estimated
";

/// The definition of `rodshape/msg/Shape`.
pub const SHAPE_MSG: &str = "# One published estimate: the centreline p_0..p_n (m, base frame) and what it was
# estimated from. A list of [] or [x] is an optional value.
std_msgs/Header header      # stamp: its sample's host time; frame_id: base
uint64 seq                  # its sample's
string scheme
uint32 segments
uint64 compute_ns
string[] flags
geometry_msgs/Point[] positions
float64[6] wrench           # fx, fy, fz, mx, my, mz of its sample
geometry_msgs/Pose tip
geometry_msgs/Point[] true_tip        # a simulated source's
geometry_msgs/Vector3[] gravity       # with --base-pose: the gravity it used, m/s²
float64[] base_pose_t                 # the sender's time of that base pose, s
float64[] error_estimate              # --error-estimate: its tip error, m; inf: no bound
float64[] dynamic_error               # the bound of its quasi-static error, m
float64[] dynamic_correction          # --dynamics: the largest correction along the rod, m
string uncertainty_method             # --uncertainty; empty: none
string[] uncertainty_sources
float64[] position_covariances        # 9 per point, row-major, m²
float64[] tip_rotation_covariance     # 9, row-major, rad²
float64[] tip_sigma                   # m; inf: no bound
rodshape/InternalLoad[] internal     # --internal
geometry_msgs/Vector3[] velocities    # --dynamics: per point, m/s
float64[] actuation                   # --actuation: the actuators' values used, file order
";

const INTERNAL_LOAD_MSG: &str = "================================================================================
MSG: rodshape/InternalLoad
float64 s                   # arc length, m
geometry_msgs/Vector3 force   # N, base frame
geometry_msgs/Vector3 moment  # N·m, base frame
float64 axial_strain
float64 bending_strain      # NaN: none
float64 surface_strain      # NaN: none
";

/// `rodshape/msg/WrenchSample`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WrenchSampleMsg {
    /// Its host time and the base frame.
    pub header: Header,
    /// Sequence number.
    pub seq: u64,
    /// Host time, Unix s.
    pub host_time: f64,
    /// The sensor's time, µs (zero or one).
    pub sensor_time: Vec<u32>,
    /// The sensor's status bits.
    pub status: u16,
    /// The wrench.
    pub wrench: Wrench,
    /// The daemon shed it (overload): not estimated. Last: a sample recorded before it had
    /// none ([`decode_grown`]).
    pub shed: bool,
}

/// `rodshape/msg/InternalLoad`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct InternalLoadMsg {
    /// Arc length, m.
    pub s: f64,
    /// Internal force, N.
    pub force: Vector3,
    /// Internal moment, N·m.
    pub moment: Vector3,
    /// Axial strain.
    pub axial_strain: f64,
    /// Bending strain; NaN: none.
    pub bending_strain: f64,
    /// Surface strain; NaN: none.
    pub surface_strain: f64,
}

/// `rodshape/msg/Shape`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ShapeMsg {
    /// Its sample's host time and the base frame.
    pub header: Header,
    /// Its sample's sequence number.
    pub seq: u64,
    /// The scheme's name.
    pub scheme: String,
    /// Segments.
    pub segments: u32,
    /// Compute time, ns.
    pub compute_ns: u64,
    /// The flags' names.
    pub flags: Vec<Cow<'static, str>>,
    /// The centreline, m, base frame.
    pub positions: Vec<Point>,
    /// Its sample's wrench.
    pub wrench: [f64; 6],
    /// The tip pose.
    pub tip: Pose,
    /// A simulated source's true tip (zero or one).
    pub true_tip: Vec<Point>,
    /// The gravity it used (zero or one).
    pub gravity: Vec<Vector3>,
    /// The base pose's time (zero or one).
    pub base_pose_t: Vec<f64>,
    /// Its own tip error (zero or one).
    pub error_estimate: Vec<f64>,
    /// The bound of its quasi-static error (zero or one).
    pub dynamic_error: Vec<f64>,
    /// The dynamic estimator's tip correction (zero or one).
    pub dynamic_correction: Vec<f64>,
    /// The uncertainty's method; empty: none.
    pub uncertainty_method: Cow<'static, str>,
    /// The uncertainty's sources.
    pub uncertainty_sources: Vec<Cow<'static, str>>,
    /// 9 numbers a point, row-major.
    pub position_covariances: Vec<f64>,
    /// 9 numbers, row-major (or none).
    pub tip_rotation_covariance: Vec<f64>,
    /// The tip's sigma (zero or one).
    pub tip_sigma: Vec<f64>,
    /// Internal loads.
    pub internal: Vec<InternalLoadMsg>,
    /// Velocities per point.
    pub velocities: Vec<Vector3>,
    /// The actuators' values it was estimated with (`--actuation`; else none). Last: a
    /// Shape recorded before it had none ([`decode_shape`]).
    pub actuation: Vec<f64>,
}

fn v3(v: glam::DVec3) -> Vector3 {
    Vector3 { x: v.x, y: v.y, z: v.z }
}

fn point(v: glam::DVec3) -> Point {
    Point { x: v.x, y: v.y, z: v.z }
}

fn set<T>(out: &mut Vec<T>, value: Option<T>) {
    out.clear();
    out.extend(value);
}

impl InternalLoadMsg {
    /// As recorded (a strain that is `None` is NaN).
    pub fn of(l: &InternalLoad) -> Self {
        Self {
            s: l.arc_length,
            force: v3(l.force),
            moment: v3(l.moment),
            axial_strain: l.axial_strain,
            bending_strain: l.bending_strain.unwrap_or(f64::NAN),
            surface_strain: l.surface_strain.unwrap_or(f64::NAN),
        }
    }

    /// Read back (a NaN strain is `None`; the backbone's share is not recorded).
    pub fn load(&self) -> InternalLoad {
        let xyz = |v: &Vector3| glam::DVec3::new(v.x, v.y, v.z);
        InternalLoad {
            arc_length: self.s,
            force: xyz(&self.force),
            moment: xyz(&self.moment),
            axial_strain: self.axial_strain,
            bending_strain: Some(self.bending_strain).filter(|b| !b.is_nan()),
            surface_strain: Some(self.surface_strain).filter(|b| !b.is_nan()),
            backbone: None,
        }
    }
}

impl WrenchSampleMsg {
    /// Fills in `s` (at Unix time `unix`; `shed`: the daemon shed it), keeping the room it has.
    pub fn fill(&mut self, s: &WrenchSample, shed: bool, unix: f64) {
        self.header.stamp = Time::from_unix(unix);
        if self.header.frame_id != super::mcap::FRAME_ID {
            self.header.frame_id = super::mcap::FRAME_ID.to_owned();
        }
        self.seq = s.sequence;
        self.host_time = unix;
        set(&mut self.sensor_time, s.sensor_time_us);
        self.status = s.status.0;
        self.wrench = Wrench {
            force: v3(s.wrench.force),
            torque: v3(s.wrench.moment),
        };
        self.shed = shed;
    }
}

impl ShapeMsg {
    /// Fills in `e` (at Unix time `unix`), keeping the room it has: after the first
    /// estimates of a run, this allocates nothing.
    pub fn fill(&mut self, e: &ShapeRecord, unix: f64) {
        self.header.stamp = Time::from_unix(unix);
        if self.header.frame_id != super::mcap::FRAME_ID {
            self.header.frame_id = super::mcap::FRAME_ID.to_owned();
        }
        self.seq = e.sample.sequence;
        self.scheme.clear();
        self.scheme.push_str(e.scheme.name());
        self.segments = e.segments.min(u32::MAX as usize) as u32;
        self.compute_ns = e.compute_ns;
        self.flags.clear();
        self.flags.extend(
            flags::NAMES
                .iter()
                .filter(|(bit, _)| e.flags & bit != 0)
                .map(|(_, n)| Cow::Borrowed(*n)),
        );
        self.positions.clear();
        self.positions.extend(e.positions.iter().map(|p| point(*p)));
        self.wrench = e.sample.wrench.to_array();
        let [x, y, z, w] = super::mcap::quaternion(e.tip_rotation);
        self.tip = Pose {
            position: point(e.positions.last().copied().unwrap_or_default()),
            orientation: Quaternion { x, y, z, w },
        };
        set(&mut self.true_tip, e.true_tip.map(point));
        set(&mut self.gravity, e.gravity.map(v3));
        set(&mut self.base_pose_t, e.gravity.and(e.base_pose_t));
        set(&mut self.error_estimate, e.error_estimate);
        set(&mut self.dynamic_error, e.dynamic_error);
        set(&mut self.dynamic_correction, e.dynamic_correction);
        self.fill_uncertainty(e);
        self.internal.clear();
        self.internal.extend(e.internal.iter().map(InternalLoadMsg::of));
        self.velocities.clear();
        self.velocities.extend(e.velocities.iter().map(|v| v3(*v)));
        self.actuation.clear();
        self.actuation.extend_from_slice(&e.actuation);
    }

    fn fill_uncertainty(&mut self, e: &ShapeRecord) {
        self.uncertainty_sources.clear();
        self.position_covariances.clear();
        self.tip_rotation_covariance.clear();
        self.tip_sigma.clear();
        let Some(u) = &e.uncertainty else {
            self.uncertainty_method = Cow::Borrowed("");
            return;
        };
        self.uncertainty_method = Cow::Borrowed(u.method);
        self.uncertainty_sources.extend(
            Uncertainty::SOURCES
                .into_iter()
                .filter(|(b, _)| u.sources & b != 0)
                .map(|(_, n)| Cow::Borrowed(n)),
        );
        for c in &e.position_covariances {
            self.position_covariances.extend(crate::uncertainty::rows(c));
        }
        self.tip_rotation_covariance
            .extend(crate::uncertainty::rows(&u.tip_rotation_covariance));
        self.tip_sigma.push(u.tip_sigma);
    }
}

/// Writes `value` as one CDR message into `out` (cleared first).
pub fn encode<T: Serialize>(value: &T, out: &mut Vec<u8>) -> Result<(), String> {
    out.clear();
    out.extend_from_slice(&ENCAPSULATION);
    cdr_encoding::to_writer::<T, LittleEndian, _>(&mut *out, value).map_err(|e| e.to_string())
}

/// Reads one `rodshape/msg/Shape`, also one recorded before its last field (`actuation`)
/// was: such a message ends after `velocities`, and reads as one whose `actuation` is empty
/// (the message padded to 4 bytes, then an empty sequence's length, 0). [`decode_grown`].
pub fn decode_shape(bytes: &[u8]) -> Result<ShapeMsg, String> {
    decode_grown(bytes)
}

/// Reads one message of a schema that grew by a last field (a sequence, or a `bool`), also
/// one recorded before it did: such a message reads as one whose last field is empty or
/// false (the message padded to 4 bytes, then 4 zero bytes).
pub fn decode_grown<T: for<'de> Deserialize<'de>>(bytes: &[u8]) -> Result<T, String> {
    decode(bytes).or_else(|e| {
        let mut older = bytes.to_vec();
        let body = older.len().saturating_sub(ENCAPSULATION.len());
        older.resize(ENCAPSULATION.len() + body.next_multiple_of(4) + 4, 0);
        decode(&older).map_err(|_| e)
    })
}

/// Reads one CDR message: the encapsulation header (little- or big-endian plain CDR),
/// then the fields; an error says what is wrong (bytes are checked against their length:
/// nothing is read past the message, and a message is at most [`super::MAX_LINE_BYTES`]).
pub fn decode<T: for<'de> Deserialize<'de>>(bytes: &[u8]) -> Result<T, String> {
    let Some((head, body)) = bytes.split_first_chunk::<4>() else {
        return Err(format!("{} bytes: shorter than CDR's 4-byte header", bytes.len()));
    };
    let read = match head {
        [0, 1, _, _] => cdr_encoding::from_bytes::<T, LittleEndian>(body),
        [0, 0, _, _] => cdr_encoding::from_bytes::<T, byteorder::BigEndian>(body),
        _ => {
            return Err(format!(
                "CDR header {head:02x?}: this rodshape reads plain CDR (00 00 or 00 01)"
            ));
        }
    };
    let (value, used) = read.map_err(|e| format!("not the CDR of its schema: {e}"))?;
    // ROS 2 pads a message to a multiple of 4 bytes; anything longer is not this schema.
    if body.len() - used > 3 {
        return Err(format!(
            "{} bytes after the message's last field: not the CDR of its schema",
            body.len() - used
        ));
    }
    Ok(value)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_wrench_sample_is_laid_out_as_its_definition_says() {
        let mut m = WrenchSampleMsg::default();
        m.header.stamp = Time { sec: 3, nanosec: 4 };
        m.header.frame_id = "base".into();
        m.seq = 5;
        m.host_time = 0.5;
        m.sensor_time = vec![7];
        m.status = 2;
        m.wrench.force.x = 1.0;
        m.shed = true;
        let mut out = Vec::new();
        encode(&m, &mut out).unwrap();
        let mut expected = vec![0u8, 1, 0, 0];
        expected.extend(3i32.to_le_bytes());
        expected.extend(4u32.to_le_bytes());
        expected.extend(5u32.to_le_bytes()); // "base" and its NUL
        expected.extend(b"base\0");
        expected.extend([0; 7]); // to 24: alignment counts from after the 4-byte header
        expected.extend(5u64.to_le_bytes());
        expected.extend(0.5f64.to_le_bytes());
        expected.extend(1u32.to_le_bytes());
        expected.extend(7u32.to_le_bytes());
        expected.extend(2u16.to_le_bytes());
        expected.extend([0; 6]); // to 8
        expected.extend(1.0f64.to_le_bytes());
        expected.extend([0; 40]);
        expected.push(1); // shed
        assert_eq!(out, expected);
        assert_eq!(decode::<WrenchSampleMsg>(&out).unwrap(), m);
        // Recorded before `shed` was: read as not shed.
        let older = &out[..out.len() - 1];
        assert_eq!(
            decode_grown::<WrenchSampleMsg>(older).unwrap(),
            WrenchSampleMsg { shed: false, ..m }
        );
    }

    #[test]
    fn a_shape_reads_back_to_the_bit_and_garbage_is_refused() {
        let mut m = ShapeMsg {
            scheme: "rk4".into(),
            flags: vec!["inaccurate".into()],
            positions: vec![
                Point {
                    x: 0.1,
                    y: f64::NAN,
                    z: -0.0
                };
                3
            ],
            error_estimate: vec![f64::INFINITY],
            ..Default::default()
        };
        m.internal.push(InternalLoadMsg {
            bending_strain: f64::NAN,
            ..Default::default()
        });
        let mut out = Vec::new();
        encode(&m, &mut out).unwrap();
        let back: ShapeMsg = decode(&out).unwrap();
        assert_eq!(back.positions[0].y.to_bits(), f64::NAN.to_bits());
        assert_eq!(back.positions[0].z.to_bits(), (-0.0f64).to_bits());
        assert_eq!((back.scheme.as_str(), back.error_estimate[0]), ("rk4", f64::INFINITY));
        assert!(decode::<ShapeMsg>(&out[..out.len() - 9]).is_err(), "cut");
        assert!(decode::<ShapeMsg>(&out[..3]).unwrap_err().contains("4-byte header"));
        let mut long = out.clone();
        long.extend([0; 8]);
        assert!(
            decode::<ShapeMsg>(&long)
                .unwrap_err()
                .contains("after the message's last field")
        );
    }

    #[test]
    fn a_shape_from_before_actuation_reads_with_none() {
        let mut m = ShapeMsg {
            scheme: "rk4".into(),
            positions: vec![Point { x: 0.1, y: 0.2, z: 0.3 }; 2],
            velocities: vec![Vector3 { x: 1.0, y: 2.0, z: 3.0 }],
            actuation: vec![10.0, 0.0, 2.5],
            ..Default::default()
        };
        let mut out = Vec::new();
        encode(&m, &mut out).unwrap();
        assert_eq!(decode_shape(&out).unwrap(), m);
        // The same message as an older rodshape wrote it: without the last field (the
        // sequence's length and its 3 numbers; `velocities` ends on 8 bytes).
        m.actuation.clear();
        encode(&m, &mut out).unwrap();
        let older = &out[..out.len() - 4];
        assert!(decode::<ShapeMsg>(older).is_err());
        assert_eq!(decode_shape(older).unwrap(), m);
        // Garbage stays refused, with the newer message's reason.
        assert!(decode_shape(&out[..out.len() - 9]).is_err());
        let mut long = out.clone();
        long.extend([0; 8]);
        assert!(
            decode_shape(&long)
                .unwrap_err()
                .contains("after the message's last field")
        );
    }

    #[test]
    fn a_sequence_claiming_more_than_the_message_holds_is_refused() {
        let mut m = WrenchSampleMsg::default();
        m.header.frame_id = "base".into();
        m.sensor_time = vec![7];
        let mut out = Vec::new();
        encode(&m, &mut out).unwrap();
        // sensor_time's length: after the header (4), the stamp (8), "base" (4 + 5, to 24),
        // seq and host_time.
        assert_eq!(out[44..48], 1u32.to_le_bytes());
        out[44..48].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode::<WrenchSampleMsg>(&out).is_err());
    }
}
