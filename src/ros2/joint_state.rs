//! `--actuation ros2:/TOPIC`: the actuators' values from a `sensor_msgs/msg/JointState`
//! topic, into the daemon's actuation slot ([`crate::daemon::actuation`]).
//!
//! A tendon robot's controller (or `ros2_control`'s `joint_state_broadcaster`) publishes
//! its joints by name; each of the rod file's `[[actuator]]`s is the joint of its `name`
//! (default `a0`, `a1`, ...) and its value is that joint's `effort` (a tendon's tension in
//! N, a chamber's value in the unit its gain is per), wherever the message lists it.
//! Joints that are no actuator of the rod are ignored (said once: a robot publishes all
//! its joints); a message without one of the rod's actuators, with an `effort` that is not
//! one value per name, a NaN or a negative tension is refused, counted by its reason and
//! said (the first, then at most once a second), never used. The time is the header's
//! stamp, which may not go back, as the UDP stream's `t`. Read on its own thread (DDS
//! deserialises and allocates there), like the IMU's and `/tf`'s readers; the estimating
//! thread reads the same lock-free slot as with `--actuation udp://`.

use std::time::Instant;

use ros2_client::qos::{Durability, History, QosProfile, Reliability};

use super::msg::JointState;
use super::{Network, Ros2Error};
use crate::Rod;
use crate::daemon::actuation::{ActuationInput, ActuationRejection, ActuationStream};

/// Joint states as ROS 2 publishes them: best effort matches reliable publishers too; a
/// deep history so that a burst between two polls is not lost.
const JOINT_STATES: QosProfile = QosProfile::subscription_default()
    .reliability(Reliability::BestEffort)
    .durability(Durability::Volatile)
    .history(History::KeepLast { depth: 256 });

/// Decodes one `sensor_msgs/msg/JointState` from its CDR bytes (little-endian, without
/// the 4-byte encapsulation header), with the decoder the subscription uses: a malformed
/// one is refused saying why ([`ActuationRejection::Syntax`], as the reader counts it).
pub fn decode_joint_state(bytes: &[u8]) -> Result<JointState, ActuationRejection> {
    use ros2_client::dds::rustdds::no_key::DeserializerAdapter;
    use ros2_client::dds::rustdds::{CDRDeserializerAdapter, RepresentationIdentifier};
    <CDRDeserializerAdapter<JointState> as DeserializerAdapter<JointState>>::from_bytes(
        bytes,
        RepresentationIdentifier::CDR_LE,
    )
    .map_err(|e| not_joint_state(&e.to_string()))
}

fn not_joint_state(why: &str) -> ActuationRejection {
    ActuationRejection::Syntax(format!("not a sensor_msgs/msg/JointState: {why}"))
}

/// Subscribes to `topic` on `network` and feeds the values of `rod`'s actuators from its
/// joint states into an actuation stream (refused for a rod without actuators).
pub fn actuation_stream(network: &Network, topic: &str, rod: &Rod) -> Result<ActuationStream, Ros2Error> {
    let (ns, base) = super::split_topic(topic)?;
    let topic = super::topic_name(&ns, &base);
    let (stream, input) = ActuationStream::new(
        rod,
        format!("actuation from ROS 2 {topic} (sensor_msgs/msg/JointState)"),
    )?;
    let subscribed = super::subscribe::<JointState>(
        network,
        "rodshape_actuation",
        (&ns, &base),
        ("sensor_msgs", "JointState"),
        &JOINT_STATES,
    )?;
    let reader = JointStateReader { topic, input };
    let thread = super::spawn_reader("rodshape-ros2-actuation", "joint states", subscribed, reader)?;
    Ok(stream.with_thread(thread))
}

/// The joint-state reader thread's state.
struct JointStateReader {
    topic: String,
    input: ActuationInput,
}

impl super::Reader<JointState> for JointStateReader {
    fn topic(&self) -> &str {
        &self.topic
    }

    fn stopped(&self) -> bool {
        self.input.stopping()
    }

    fn say(&self, message: String) {
        self.input.say(message);
    }

    /// One message: its stamp and the efforts by name.
    fn message(&mut self, m: &JointState, arrival: Instant) {
        let t = m.header.stamp.unix();
        self.input.joint_state(t, &m.name, &m.effort, arrival, &self.topic);
    }

    fn undecodable(&mut self, why: String) {
        self.input.count_received();
        self.input.reject(&not_joint_state(&why));
    }
}

#[cfg(test)]
mod tests {
    use super::super::Reader;
    use super::*;

    /// A JointState's CDR bytes, little-endian, laid out by hand (CDR aligns each
    /// primitive to its size from the start of the payload; a string is a u32 length with
    /// the NUL, then the bytes; a sequence a u32 count, then its elements).
    fn bytes(names: &[&str], position: &[f64], effort: &[f64]) -> Vec<u8> {
        let mut b = Vec::new();
        let align = |b: &mut Vec<u8>, n: usize| {
            while b.len() % n != 0 {
                b.push(0);
            }
        };
        let string = |b: &mut Vec<u8>, s: &str| {
            align(b, 4);
            b.extend((s.len() as u32 + 1).to_le_bytes());
            b.extend(s.as_bytes());
            b.push(0);
        };
        let f64s = |b: &mut Vec<u8>, vs: &[f64]| {
            align(b, 4);
            b.extend((vs.len() as u32).to_le_bytes());
            if !vs.is_empty() {
                align(b, 8);
            }
            for v in vs {
                b.extend(v.to_le_bytes());
            }
        };
        b.extend(1_765_000_000i32.to_le_bytes());
        b.extend(250_000_000u32.to_le_bytes());
        string(&mut b, "base_link");
        align(&mut b, 4);
        b.extend((names.len() as u32).to_le_bytes());
        for n in names {
            string(&mut b, n);
        }
        f64s(&mut b, position);
        f64s(&mut b, &[]);
        f64s(&mut b, effort);
        b
    }

    #[test]
    fn joint_states_decode_field_by_field() {
        let m = decode_joint_state(&bytes(&["elbow", "t_z", "t_y"], &[0.5, -0.25, 1.0], &[7.0, 0.0, 10.0])).unwrap();
        assert_eq!(m.header.stamp.sec, 1_765_000_000);
        assert_eq!(m.header.stamp.nanosec, 250_000_000);
        assert_eq!(m.header.frame_id, "base_link");
        assert_eq!(m.name, ["elbow", "t_z", "t_y"]);
        assert_eq!(m.position, [0.5, -0.25, 1.0]);
        assert!(m.velocity.is_empty());
        assert_eq!(m.effort, [7.0, 0.0, 10.0]);
        // Names of other lengths move the padding: still found.
        let m = decode_joint_state(&bytes(&["a0"], &[], &[2.5])).unwrap();
        assert_eq!(
            (m.name, m.position, m.effort),
            (vec!["a0".to_owned()], vec![], vec![2.5])
        );
    }

    #[test]
    fn malformed_joint_states_are_refused_with_a_message() {
        let good = bytes(&["elbow", "t_z", "t_y"], &[0.5, -0.25, 1.0], &[7.0, 0.0, 10.0]);
        // Cut anywhere: an error, never a panic.
        for n in 0..good.len() {
            let e = decode_joint_state(&good[..n]).unwrap_err().to_string();
            assert!(e.contains("not a sensor_msgs/msg/JointState: "), "{n}: {e}");
        }
        // More names than the message holds (a count no allocation is made for).
        let mut long = good.clone();
        let at = 12 + 10 + 2; // stamp, frame name (4 + 10 bytes), padded to 4
        long[at..at + 4].copy_from_slice(&u32::MAX.to_le_bytes());
        assert!(decode_joint_state(&long).is_err());
        // A name not UTF-8.
        let mut bad = good.clone();
        bad[at + 8] = 0xff;
        let e = decode_joint_state(&bad).unwrap_err().to_string();
        assert!(e.contains("not a sensor_msgs/msg/JointState"), "{e}");
        // Every single byte flipped: decoded or refused, never a panic.
        for i in 0..good.len() {
            let mut b = good.clone();
            b[i] ^= 0xa5;
            let _ = decode_joint_state(&b);
        }
    }

    /// Decoded and fed to the reader: by name, counted by reason.
    #[test]
    fn the_reader_takes_the_efforts_by_name() {
        let rod = Rod::from_toml_str(
            &std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/calib/tendon-rod.toml")).unwrap(),
        )
        .unwrap();
        let (mut stream, input) = ActuationStream::new(&rod, "test".into()).unwrap();
        let mut reader = JointStateReader {
            topic: "/joint_states".into(),
            input,
        };
        let now = Instant::now();
        let names = ["elbow", "tip_chamber", "t_z", "t_y"];
        reader.message(
            &decode_joint_state(&bytes(&names, &[], &[1.0, 0.5, 0.0, 10.0])).unwrap(),
            now,
        );
        reader.message(
            &decode_joint_state(&bytes(&names[..3], &[], &[1.0, 0.5, 0.0])).unwrap(),
            now,
        );
        let n = stream.newest().unwrap();
        assert_eq!(n.values, [10.0, 0.0, 0.5]);
        assert_eq!(n.t, 1_765_000_000.25);
        let c = stream.counts();
        assert_eq!((c.received, c.accepted, c.missing), (2, 1, 1), "{c:?}");
        stream.finish();
    }
}
