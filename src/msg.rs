//! The ROS 2 messages rodshape speaks, laid out field for field as their `.msg`
//! definitions (CDR serialisation follows the field order). Types on the wire are
//! named `PACKAGE::msg::dds_::NAME_`, as every ROS 2 DDS middleware names them.

use glam::{DMat3, DQuat, DVec3};
use serde::{Deserialize, Serialize};

/// `builtin_interfaces/msg/Time`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    /// Seconds since the Unix epoch.
    pub sec: i32,
    /// Nanoseconds past `sec`, 0..1e9.
    pub nanosec: u32,
}

impl Time {
    /// From Unix time in seconds (rounded to the nanosecond; an f64 near today
    /// resolves about 0.24 µs).
    pub fn from_unix(unix: f64) -> Self {
        if !unix.is_finite() {
            return Self::default();
        }
        let mut sec = unix.floor();
        let mut nanosec = ((unix - sec) * 1e9).round();
        if nanosec >= 1e9 {
            sec += 1.0;
            nanosec -= 1e9;
        }
        Self {
            sec: sec.clamp(i32::MIN as f64, i32::MAX as f64) as i32,
            nanosec: nanosec as u32,
        }
    }

    /// As Unix time, s.
    pub fn unix(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }
}

/// `std_msgs/msg/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    /// When.
    pub stamp: Time,
    /// In which frame.
    pub frame_id: String,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

impl From<DVec3> for Vector3 {
    fn from(v: DVec3) -> Self {
        Self { x: v.x, y: v.y, z: v.z }
    }
}

/// `geometry_msgs/msg/Point`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

impl From<DVec3> for Point {
    fn from(v: DVec3) -> Self {
        Self { x: v.x, y: v.y, z: v.z }
    }
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        }
    }
}

impl Quaternion {
    /// The unit quaternion of a rotation matrix (w >= 0).
    pub fn of(m: DMat3) -> Self {
        let mut q = DQuat::from_mat3(&m).normalize();
        if q.w < 0.0 {
            q = -q;
        }
        Self {
            x: q.x,
            y: q.y,
            z: q.z,
            w: q.w,
        }
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position, m.
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    /// Stamp and frame.
    pub header: Header,
    /// The pose.
    pub pose: Pose,
}

/// `nav_msgs/msg/Path`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Path {
    /// Stamp and frame.
    pub header: Header,
    /// The poses, base to tip.
    pub poses: Vec<PoseStamped>,
}

/// `geometry_msgs/msg/Wrench`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Wrench {
    /// Force, N.
    pub force: Vector3,
    /// Torque, N·m.
    pub torque: Vector3,
}

/// `geometry_msgs/msg/WrenchStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct WrenchStamped {
    /// Stamp and frame.
    pub header: Header,
    /// The wrench.
    pub wrench: Wrench,
}

/// `geometry_msgs/msg/Transform`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    /// Translation, m.
    pub translation: Vector3,
    /// Rotation.
    pub rotation: Quaternion,
}

/// `geometry_msgs/msg/TransformStamped`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    /// Stamp and the parent frame.
    pub header: Header,
    /// The child frame.
    pub child_frame_id: String,
    /// The child frame in the parent: `v_parent = rotation v_child + translation`.
    pub transform: Transform,
}

/// `tf2_msgs/msg/TFMessage`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TFMessage {
    /// The transforms.
    pub transforms: Vec<TransformStamped>,
}

/// `sensor_msgs/msg/Imu`. A covariance's element 0 at -1 says that the quantity is not
/// given (the ROS convention).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Imu {
    /// Stamp and the IMU's frame.
    pub header: Header,
    /// The IMU's orientation estimate, if it makes one (not used by rodshape).
    pub orientation: Quaternion,
    /// Its covariance, row-major.
    pub orientation_covariance: [f64; 9],
    /// Angular velocity, rad/s, IMU frame.
    pub angular_velocity: Vector3,
    /// Its covariance, row-major.
    pub angular_velocity_covariance: [f64; 9],
    /// Linear acceleration, m/s², IMU frame: the specific force (+9.81 up at rest).
    pub linear_acceleration: Vector3,
    /// Its covariance, row-major.
    pub linear_acceleration_covariance: [f64; 9],
}

/// `sensor_msgs/msg/JointState`: per joint, by name, its position, velocity and effort
/// (each array empty or one per name). rodshape takes the actuators' values from `effort`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct JointState {
    /// Stamp (and a frame, not used).
    pub header: Header,
    /// The joints' names.
    pub name: Vec<String>,
    /// Positions, rad or m.
    pub position: Vec<f64>,
    /// Velocities, rad/s or m/s.
    pub velocity: Vec<f64>,
    /// Efforts, N·m or N (a tendon's tension in N; a chamber's value in its unit).
    pub effort: Vec<f64>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn time_splits_and_rounds() {
        assert_eq!(
            Time::from_unix(12.5),
            Time {
                sec: 12,
                nanosec: 500_000_000
            }
        );
        assert_eq!(Time::from_unix(0.9999999999), Time { sec: 1, nanosec: 0 });
        assert_eq!(
            Time::from_unix(-0.25),
            Time {
                sec: -1,
                nanosec: 750_000_000
            }
        );
        assert_eq!(Time::from_unix(f64::NAN), Time::default());
        let t = 1_765_000_000.123_456;
        assert!((Time::from_unix(t).unix() - t).abs() < 1e-6);
    }

    #[test]
    fn quaternion_of_a_rotation() {
        let q = Quaternion::of(DMat3::from_rotation_z(std::f64::consts::FRAC_PI_2));
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!((q.z - h).abs() < 1e-15 && (q.w - h).abs() < 1e-15 && q.x == 0.0 && q.y == 0.0);
        assert_eq!(Quaternion::of(DMat3::IDENTITY), Quaternion::default());
    }
}
