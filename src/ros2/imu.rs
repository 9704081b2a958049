//! `--base-imu ros2:/imu`: the base's apparent gravity from an IMU on it
//! (`sensor_msgs/msg/Imu`), into the daemon's base-pose slot ([`crate::daemon::base_pose`]).
//!
//! An IMU's `linear_acceleration` is its specific force `f = a - g` in its own frame (an
//! IMU at rest reads +9.81 m/s² up), so the rod, fixed to the base with the IMU, sees the
//! apparent gravity `-R_base_imu f` in the base frame ([`crate::daemon::base_pose::imu_gravity`]):
//! gravity and the base's acceleration together, with no orientation needed. Its
//! `angular_velocity` (rad/s) gives the base's rotation for the `rotating_base` flag (none
//! when its covariance's element 0 is -1, the ROS convention for "not given"); its
//! `orientation` is not used. Every reading is checked like a pose (finite, within 20 g, a
//! time that does not go back nor run ahead) and its `frame_id` must be the IMU's: the one
//! named ([`ImuOptions::frame`]), else the first used reading's (said). Read on its own thread
//! (DDS deserialises and allocates there), like the `/tf` reader.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use glam::DQuat;
use ros2_client::qos::{Durability, History, QosProfile, Reliability};

use super::msg::Imu;
use super::{Network, Ros2Error};
use crate::daemon::base_pose::{BasePoseStream, PoseInput, PoseRejection};

/// Sensor data as ROS 2 publishes it: best effort matches reliable publishers too; a
/// deep history so that a burst between two polls is not lost.
const IMU: QosProfile = QosProfile::subscription_default()
    .reliability(Reliability::BestEffort)
    .durability(Durability::Volatile)
    .history(History::KeepLast { depth: 256 });

/// Longest frame name taken, bytes (ROS frame ids are short names).
const MAX_FRAME_NAME: usize = 256;

/// Where the IMU's readings are read from ROS 2.
#[derive(Clone, Debug)]
pub struct ImuOptions {
    /// Domain and interface.
    pub network: Network,
    /// The topic (`/imu`).
    pub topic: String,
    /// The IMU's frame: readings in another are refused; `None`: the first used reading's.
    pub frame: Option<String>,
    /// The IMU's orientation on the base (`v_base = R v_imu`; identity: the base's axes).
    pub imu_in_base: DQuat,
}

/// Decodes one `sensor_msgs/msg/Imu` from its CDR bytes (little-endian, without the
/// 4-byte encapsulation header), with the decoder the subscription uses: a malformed one is
/// refused saying why ([`PoseRejection::NotImu`], as the reader counts it).
pub fn decode_imu(bytes: &[u8]) -> Result<Imu, PoseRejection> {
    use ros2_client::dds::rustdds::no_key::DeserializerAdapter;
    use ros2_client::dds::rustdds::{CDRDeserializerAdapter, RepresentationIdentifier};
    <CDRDeserializerAdapter<Imu> as DeserializerAdapter<Imu>>::from_bytes(bytes, RepresentationIdentifier::CDR_LE)
        .map_err(|e| PoseRejection::NotImu(e.to_string()))
}

/// Subscribes to the IMU's topic and feeds its readings into `beside` (an orientation
/// stream: the IMU's readings win, [`BasePoseStream::imu_input`]) or, without one, into a
/// stream of its own.
pub fn base_imu_stream(options: &ImuOptions, beside: Option<BasePoseStream>) -> Result<BasePoseStream, Ros2Error> {
    let (ns, base) = super::split_topic(&options.topic)?;
    let topic = super::topic_name(&ns, &base);
    let describe = format!(
        "IMU readings from ROS 2 {topic} (frame {})",
        options
            .frame
            .as_ref()
            .map_or_else(|| "the first used reading's".to_owned(), |f| format!("{f:?}"))
    );
    let (stream, input) = match beside {
        Some(mut stream) => {
            let input = stream.imu_input(&describe);
            (stream, input)
        }
        None => BasePoseStream::new(describe),
    };
    let subscribed = super::subscribe::<Imu>(
        &options.network,
        "rodshape_base_imu",
        (&ns, &base),
        ("sensor_msgs", "Imu"),
        &IMU,
    )?;
    let reader = ImuReader {
        stop: stream.stop_flag(),
        frame: options.frame.clone(),
        imu_in_base: options.imu_in_base.normalize(),
        topic,
        input,
    };
    let thread = super::spawn_reader("rodshape-ros2-imu", "IMU readings", subscribed, reader)?;
    Ok(stream.with_thread(thread))
}

/// The IMU reader thread's state.
struct ImuReader {
    stop: Arc<AtomicBool>,
    /// The IMU's frame (named, or the first used reading's once there is one).
    frame: Option<String>,
    imu_in_base: DQuat,
    topic: String,
    input: PoseInput,
}

impl super::Reader<Imu> for ImuReader {
    fn topic(&self) -> &str {
        &self.topic
    }

    fn stopped(&self) -> bool {
        self.stop.load(Ordering::Acquire)
    }

    fn say(&self, message: String) {
        self.input.say(message);
    }

    fn message(&mut self, m: &Imu, arrival: Instant) {
        self.reading(m, arrival);
    }

    fn undecodable(&mut self, why: String) {
        self.input.count_received();
        self.input.reject_in(&self.topic, &PoseRejection::NotImu(why));
    }
}

impl ImuReader {
    /// One reading: its frame checked here (the first used gives the IMU's frame when none
    /// is named), the rest by the input.
    fn reading(&mut self, m: &Imu, arrival: Instant) {
        let frame = &m.header.frame_id;
        let expected = match &self.frame {
            Some(expected) => Some(expected.as_str()),
            None if frame.len() > MAX_FRAME_NAME => Some("a frame name of at most 256 bytes"),
            None => None,
        };
        if let Some(expected) = expected.filter(|e| e != frame) {
            self.input.count_received();
            let why = PoseRejection::Frame {
                frame: crate::ratelimit::cut(frame.clone(), MAX_FRAME_NAME),
                expected: expected.to_owned(),
            };
            return self.input.reject_in(&self.topic, &why);
        }
        if m.linear_acceleration_covariance[0] == -1.0 {
            self.input.count_received();
            return self.input.reject_in(&self.topic, &PoseRejection::NoAcceleration);
        }
        let v = |v: &super::msg::Vector3| [v.x, v.y, v.z];
        let gyro = (m.angular_velocity_covariance[0] != -1.0).then(|| v(&m.angular_velocity));
        let used = self.input.offer_imu(
            m.header.stamp.unix(),
            v(&m.linear_acceleration),
            gyro,
            self.imu_in_base,
            arrival,
        );
        if used && self.frame.is_none() {
            self.input.say(format!(
                "{}: the IMU's frame is {frame:?} (the first reading's used; readings in another are refused: name \
                 it with --imu-frame)",
                self.topic
            ));
            self.frame = Some(frame.clone());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An Imu's CDR bytes, little-endian, laid out by hand (CDR aligns each primitive to
    /// its size from the start of the payload; strings are a u32 length with the NUL, then
    /// the bytes; fixed arrays have no length).
    fn bytes(frame: &str, f: [f64; 3]) -> Vec<u8> {
        let mut b = Vec::new();
        b.extend(1_765_000_000i32.to_le_bytes());
        b.extend(250_000_000u32.to_le_bytes());
        b.extend((frame.len() as u32 + 1).to_le_bytes());
        b.extend(frame.as_bytes());
        b.push(0);
        while b.len() % 8 != 0 {
            b.push(0);
        }
        let mut f64s = |vs: &[f64]| {
            for v in vs {
                b.extend(v.to_le_bytes());
            }
        };
        f64s(&[0.1, 0.2, 0.3, 0.9]);
        f64s(&[1.0; 9]);
        f64s(&[0.5, -0.5, 0.25]);
        f64s(&[2.0; 9]);
        f64s(&f);
        f64s(&[-1.0, 0.0, 0.0, 0.0, 3.0, 0.0, 0.0, 0.0, 4.0]);
        b
    }

    #[test]
    fn imu_messages_decode_field_by_field() {
        let m = decode_imu(&bytes("imu_link", [0.0, 0.0, 9.81])).unwrap();
        assert_eq!(m.header.stamp.sec, 1_765_000_000);
        assert_eq!(m.header.stamp.nanosec, 250_000_000);
        assert_eq!(m.header.frame_id, "imu_link");
        assert_eq!(
            [m.orientation.x, m.orientation.y, m.orientation.z, m.orientation.w],
            [0.1, 0.2, 0.3, 0.9]
        );
        assert_eq!(m.orientation_covariance, [1.0; 9]);
        assert_eq!(
            [m.angular_velocity.x, m.angular_velocity.y, m.angular_velocity.z],
            [0.5, -0.5, 0.25]
        );
        assert_eq!(m.angular_velocity_covariance, [2.0; 9]);
        assert_eq!(
            [
                m.linear_acceleration.x,
                m.linear_acceleration.y,
                m.linear_acceleration.z
            ],
            [0.0, 0.0, 9.81]
        );
        assert_eq!(m.linear_acceleration_covariance[0], -1.0);
        assert_eq!(m.linear_acceleration_covariance[8], 4.0);
        // A frame name of another length moves the padding: still found.
        let m = decode_imu(&bytes("imu", [1.0, 2.0, 3.0])).unwrap();
        assert_eq!(m.header.frame_id, "imu");
        assert_eq!(m.linear_acceleration.z, 3.0);
    }

    /// The reader's own checks: the frame (the first used reading's), no acceleration.
    #[test]
    fn the_first_used_reading_names_the_frame() {
        let (mut stream, input) = BasePoseStream::new("test");
        let mut reader = ImuReader {
            stop: stream.stop_flag(),
            frame: None,
            imu_in_base: DQuat::IDENTITY,
            topic: "/imu".into(),
            input,
        };
        // (The test bytes say they have no acceleration: given one here.)
        let imu = |frame: &str, t: f64, f: [f64; 3]| {
            let mut m = decode_imu(&bytes(frame, f)).unwrap();
            m.header.stamp = super::super::msg::Time::from_unix(t);
            m.linear_acceleration_covariance[0] = 0.0;
            m
        };
        let now = Instant::now();
        // A bad first reading does not choose the frame; a name too long is not taken.
        reader.reading(&imu("wrong", 1.0, [f64::NAN, 0.0, 9.81]), now);
        reader.reading(&imu(&"x".repeat(300), 1.0, [0.0, 0.0, 9.81]), now);
        assert_eq!(reader.frame, None);
        reader.reading(&imu("imu_link", 1.0, [0.0, 0.0, 9.81]), now);
        assert_eq!(reader.frame.as_deref(), Some("imu_link"));
        reader.reading(&imu("wrong", 1.1, [0.0, 0.0, 9.81]), now);
        // No acceleration given: refused.
        let mut none = imu("imu_link", 1.2, [0.0, 0.0, 9.81]);
        none.linear_acceleration_covariance[0] = -1.0;
        reader.reading(&none, now);
        let c = stream.counts();
        assert_eq!((c.received, c.accepted, c.malformed, c.frame), (5, 1, 2, 2), "{c:?}");
        assert_eq!(stream.newest().unwrap().gravity, glam::DVec3::new(0.0, 0.0, -9.81));
        let said: Vec<String> = std::iter::from_fn(|| stream.messages().pop()).collect();
        assert!(
            said.iter().any(|m| m.contains("the IMU's frame is \"imu_link\"")),
            "{said:?}"
        );
        // The first refusal is said (then at most once a second): the NaN.
        assert!(said[0].contains("NaN or infinite"), "{said:?}");
    }

    #[test]
    fn malformed_imu_messages_are_refused_with_a_message() {
        let good = bytes("imu_link", [0.0, 0.0, 9.81]);
        // Cut anywhere: an error, never a panic.
        for n in 0..good.len() {
            let e = decode_imu(&good[..n]).unwrap_err().to_string();
            assert!(e.starts_with("not a sensor_msgs/msg/Imu: "), "{n}: {e}");
        }
        // A frame name longer than the message.
        let mut long = good.clone();
        long[8..12].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode_imu(&long).is_err());
        // Not UTF-8.
        let mut bad = good.clone();
        bad[12] = 0xff;
        let e = decode_imu(&bad).unwrap_err().to_string();
        assert!(e.contains("not a sensor_msgs/msg/Imu"), "{e}");
        // Every single byte flipped: decoded or refused, never a panic.
        for i in 0..good.len() {
            let mut b = good.clone();
            b[i] ^= 0xa5;
            let _ = decode_imu(&b);
        }
    }
}
