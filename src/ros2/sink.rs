//! The ROS 2 publishing sink.

use glam::{DMat3, DVec3};
use ros2_client::dds::Publisher;
use ros2_client::qos::{Durability, History, QosProfile, Reliability, WhenFull};
use ros2_client::{Context, Node};

use super::msg::{self, Header, Pose, PoseStamped, Quaternion, Time, TransformStamped};
use super::{BASE_FRAME, Network, Ros2Error};
use crate::daemon::{Sink, SinkError, SinkReport};
use crate::output::{Clock, ShapeRecord};

/// ROS 2's sensor-data QoS profile (`rmw_qos_profile_sensor_data`): best effort,
/// volatile, keep the last 5.
pub const SENSOR_DATA: QosProfile = QosProfile::subscription_default()
    .reliability(Reliability::BestEffort)
    .durability(Durability::Volatile)
    .history(History::KeepLast { depth: 5 });

/// `/tf_static`'s QoS as tf2's static broadcaster uses it: reliable, transient local
/// (late subscribers get it), keep the last 1.
pub const TF_STATIC: QosProfile = QosProfile::subscription_default()
    .reliability(Reliability::Reliable {
        when_full: WhenFull::Fail,
    })
    .durability(Durability::TransientLocal)
    .history(History::KeepLast { depth: 1 });

/// What the ROS 2 sink publishes, and where.
#[derive(Clone, Debug)]
pub struct Ros2SinkOptions {
    /// Domain and interface.
    pub network: Network,
    /// The topics' namespace, normalised (`/rodshape`).
    pub namespace: String,
    /// The base frame's parent on `/tf_static` (the calibration's sensor frame).
    pub parent_frame: String,
    /// The base frame in the parent: `v_parent = rotation v_base + translation`.
    pub base_in_parent: (DMat3, DVec3),
    /// At most this many messages a second per topic; `None`: every estimate.
    pub max_rate_hz: Option<f64>,
}

/// Publishes every estimate (or `max_rate_hz` of them) on `NAMESPACE/shape`
/// (`nav_msgs/msg/Path`, a pose per point), `NAMESPACE/tip`
/// (`geometry_msgs/msg/PoseStamped`), `NAMESPACE/wrench`
/// (`geometry_msgs/msg/WrenchStamped`, the mounted base wrench), all in frame `base`
/// and stamped with the sample's host time, with the sensor-data QoS; and once the
/// base frame in its parent on `/tf_static`.
pub struct Ros2Sink {
    shape: Publisher<msg::Path>,
    tip: Publisher<PoseStamped>,
    wrench: Publisher<msg::WrenchStamped>,
    // Kept alive: a transient-local writer serves late subscribers as long as it lives.
    _tf_static: Publisher<msg::TFMessage>,
    _node: Node,
    _context: Context,
    clock: Clock,
    max_rate_hz: Option<f64>,
    published: u64,
    errors: u64,
    first_error: Option<String>,
    describe: String,
}

impl Ros2Sink {
    /// Joins the DDS domain, creates the publishers and publishes `/tf_static`.
    pub fn new(options: &Ros2SinkOptions, clock: Clock) -> Result<Self, Ros2Error> {
        let dds = |e: &dyn std::fmt::Debug| Ros2Error::Dds(format!("{e:?}"));
        let context = super::context(&options.network)?;
        let mut node = super::node(&context, &options.namespace, "rodshape")?;
        let ns = options.namespace.as_str();
        let publisher = |base: &str, ns: &str, package: &str, ty: &str, qos: &QosProfile| {
            let topic = node
                .create_topic(&super::name(ns, base)?, super::type_name(package, ty), qos)
                .map_err(|e| dds(&e))?;
            Ok::<_, Ros2Error>(topic)
        };
        let shape_topic = publisher("shape", ns, "nav_msgs", "Path", &SENSOR_DATA)?;
        let tip_topic = publisher("tip", ns, "geometry_msgs", "PoseStamped", &SENSOR_DATA)?;
        let wrench_topic = publisher("wrench", ns, "geometry_msgs", "WrenchStamped", &SENSOR_DATA)?;
        let tf_topic = publisher("tf_static", "/", "tf2_msgs", "TFMessage", &TF_STATIC)?;
        let shape = node.create_publisher(&shape_topic, None).map_err(|e| dds(&e))?;
        let tip = node.create_publisher(&tip_topic, None).map_err(|e| dds(&e))?;
        let wrench = node.create_publisher(&wrench_topic, None).map_err(|e| dds(&e))?;
        let tf_static: Publisher<msg::TFMessage> = node.create_publisher(&tf_topic, None).map_err(|e| dds(&e))?;
        let (rotation, translation) = options.base_in_parent;
        let now = clock.unix(std::time::Instant::now());
        tf_static
            .publish(msg::TFMessage {
                transforms: vec![TransformStamped {
                    header: Header {
                        stamp: Time::from_unix(now),
                        frame_id: options.parent_frame.clone(),
                    },
                    child_frame_id: BASE_FRAME.to_owned(),
                    transform: msg::Transform {
                        translation: translation.into(),
                        rotation: Quaternion::of(rotation),
                    },
                }],
            })
            .map_err(|e| dds(&e))?;
        let describe = format!(
            "ROS 2 on domain {}{}: {ns}/shape, {ns}/tip, {ns}/wrench, /tf_static ({} -> {BASE_FRAME})",
            options.network.domain_id,
            options
                .network
                .interface
                .as_ref()
                .map(|i| format!(" (interface {i})"))
                .unwrap_or_default(),
            options.parent_frame,
            ns = if ns == "/" { "" } else { ns },
        );
        Ok(Self {
            shape,
            tip,
            wrench,
            _tf_static: tf_static,
            _node: node,
            _context: context,
            clock,
            max_rate_hz: options.max_rate_hz,
            published: 0,
            errors: 0,
            first_error: None,
            describe,
        })
    }

    fn count<E: std::fmt::Debug>(&mut self, r: Result<(), E>) {
        if let Err(e) = r {
            self.errors += 1;
            self.first_error.get_or_insert_with(|| format!("{e:?}"));
        }
    }
}

/// The poses of an estimate, base to tip: a point's frame where the estimate has
/// them, else (a record without frames) the tip's frame at the tip and identity elsewhere.
fn poses(e: &ShapeRecord, header: &Header) -> Vec<PoseStamped> {
    let n = e.positions.len();
    e.positions
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let r = match e.rotations.get(i) {
                Some(r) => *r,
                None if i + 1 == n => e.tip_rotation,
                None => DMat3::IDENTITY,
            };
            PoseStamped {
                header: header.clone(),
                pose: Pose {
                    position: (*p).into(),
                    orientation: Quaternion::of(r),
                },
            }
        })
        .collect()
}

impl Sink for Ros2Sink {
    fn name(&self) -> &str {
        "ros2"
    }

    fn max_rate_hz(&self) -> Option<f64> {
        self.max_rate_hz
    }

    fn wants_frames(&self) -> bool {
        true
    }

    fn estimate(&mut self, e: &ShapeRecord) -> Result<(), SinkError> {
        let header = Header {
            stamp: Time::from_unix(self.clock.unix(e.sample.host_time)),
            frame_id: BASE_FRAME.to_owned(),
        };
        let poses = poses(e, &header);
        let tip = poses.last().cloned().unwrap_or_default();
        let w = e.sample.wrench;
        let r = self.wrench.publish(msg::WrenchStamped {
            header: header.clone(),
            wrench: msg::Wrench {
                force: w.force.into(),
                torque: w.moment.into(),
            },
        });
        self.count(r);
        let r = self.tip.publish(tip);
        self.count(r);
        let r = self.shape.publish(msg::Path { header, poses });
        self.count(r);
        self.published += 1;
        Ok(())
    }

    fn finish(&mut self) -> Result<SinkReport, SinkError> {
        let mut lines = vec![format!("{}: {} estimates published", self.describe, self.published)];
        if let Some(e) = &self.first_error {
            lines.push(format!("{} ROS 2 messages could not be sent (first: {e})", self.errors));
        }
        Ok(SinkReport { lines })
    }
}
