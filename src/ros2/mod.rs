//! ROS 2 over DDS, without a ROS install: [`Ros2Sink`] publishes the shape, the tip,
//! the base wrench and the base frame's static transform; [`Ros2Source`] feeds the
//! daemon from a `geometry_msgs/msg/WrenchStamped` topic; [`base_pose_stream`] and
//! [`base_imu_stream`] read the base's orientation (`/tf`) and an IMU on it
//! (`sensor_msgs/msg/Imu`); [`actuation_stream`] the actuators' values
//! (`sensor_msgs/msg/JointState`).
//!
//! The client is `ros2-client` over RustDDS (pure Rust, RTPS on UDP): ROS 2 Jazzy and
//! Kilted default to DDS (Fast DDS), and any DDS speaks RTPS, so `ros2 topic echo` and
//! RViz see these topics with no bridge, router or extra package (docs/ros2-foxglove.md
//! says why not Zenoh).
//!
//! Topic names are ROS names (`/rodshape/shape`); on the DDS wire they are `rt/rodshape/shape`
//! with the type `nav_msgs::msg::dds_::Path_`, as every ROS 2 DDS middleware names them.
//! The domain is `ROS_DOMAIN_ID` ([`domain_id_from_env`]); [`Network::interface`] binds
//! discovery and traffic to one interface (`lo`: unicast to 127.0.0.1 only, no multicast,
//! since Linux's loopback has none).

mod imu;
mod joint_state;
pub use crate::msg;
mod sink;
mod source;
mod tf;

use std::net::IpAddr;
use std::thread::JoinHandle;
use std::time::Instant;

use ros2_client::dds::Subscription;
use ros2_client::dds::rustdds::DomainParticipantBuilder;
use ros2_client::dds::rustdds::mio1::{Events, Interest, Poll, Token};
use ros2_client::qos::QosProfile;
use ros2_client::{Context, MessageTypeName, Name, Node, NodeName, NodeOptions};
use serde::de::DeserializeOwned;

pub use imu::{ImuOptions, base_imu_stream, decode_imu};
pub use joint_state::{actuation_stream, decode_joint_state};
pub use sink::{Ros2Sink, Ros2SinkOptions};
pub use source::Ros2Source;
pub use tf::{TfOptions, base_pose_stream};

/// The frame every shape is in.
pub const BASE_FRAME: &str = "base";

/// The parent of the base frame when the calibration names none.
pub use crate::sensor::mounting::DEFAULT_SENSOR_FRAME;

/// The namespace topics go under when none is given.
pub const DEFAULT_NAMESPACE: &str = "/rodshape";

/// Why ROS 2 could not be set up.
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum Ros2Error {
    /// `ROS_DOMAIN_ID` is not a domain number.
    #[error("ROS_DOMAIN_ID={0:?}: expected a domain number 0..=232 (or unset: domain 0)")]
    DomainId(String),
    /// The interface given does not exist or has no IPv4 address.
    #[error("--ros2-interface {name}: {message}")]
    Interface {
        /// The name given.
        name: String,
        /// What is wrong.
        message: String,
    },
    /// A namespace or topic name that ROS 2 does not accept.
    #[error("ROS 2 name {name:?}: {message}")]
    Name {
        /// The name.
        name: String,
        /// What is wrong.
        message: String,
    },
    /// The DDS participant, node, topic, publisher or subscription could not be created.
    #[error("ROS 2 (DDS): {0}")]
    Dds(String),
    /// The actuation stream cannot be made for this rod.
    #[error(transparent)]
    Actuation(#[from] crate::daemon::actuation::ActuationError),
}

/// The ROS 2 domain: `ROS_DOMAIN_ID`, 0 when unset or empty (as in ROS 2).
pub fn domain_id_from_env() -> Result<u16, Ros2Error> {
    match std::env::var("ROS_DOMAIN_ID") {
        Err(_) => Ok(0),
        Ok(v) if v.trim().is_empty() => Ok(0),
        Ok(v) => match v.trim().parse::<u16>() {
            Ok(d) if d <= 232 => Ok(d),
            _ => Err(Ros2Error::DomainId(v)),
        },
    }
}

/// Where the DDS participant talks.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Network {
    /// The ROS 2 domain (`ROS_DOMAIN_ID`).
    pub domain_id: u16,
    /// Use only this interface (a name such as `lo` or `eth0`, or one of its IPv4
    /// addresses) for discovery and data; `None`: every interface, as DDS does by default.
    pub interface: Option<String>,
}

/// The IPv4 addresses of the interface `name` (or `name` itself when it is an address).
pub fn interface_addresses(name: &str) -> Result<Vec<IpAddr>, Ros2Error> {
    if let Ok(ip) = name.parse::<IpAddr>() {
        return Ok(vec![ip]);
    }
    let err = |message: String| Ros2Error::Interface {
        name: name.to_owned(),
        message,
    };
    let mut found = Vec::new();
    let mut names = Vec::new();
    // SAFETY: getifaddrs fills a linked list we only read and then free with freeifaddrs.
    unsafe {
        let mut list: *mut libc::ifaddrs = std::ptr::null_mut();
        if libc::getifaddrs(&mut list) != 0 {
            return Err(err(format!(
                "cannot list the interfaces: {}",
                std::io::Error::last_os_error()
            )));
        }
        let mut p = list;
        while !p.is_null() {
            let ifa = &*p;
            let ifname = std::ffi::CStr::from_ptr(ifa.ifa_name).to_string_lossy().into_owned();
            if !ifa.ifa_addr.is_null() && i32::from((*ifa.ifa_addr).sa_family) == libc::AF_INET {
                let sin = &*(ifa.ifa_addr as *const libc::sockaddr_in);
                let ip = std::net::Ipv4Addr::from(u32::from_be(sin.sin_addr.s_addr));
                if ifname == name {
                    found.push(IpAddr::V4(ip));
                }
            }
            if !names.contains(&ifname) {
                names.push(ifname);
            }
            p = ifa.ifa_next;
        }
        libc::freeifaddrs(list);
    }
    if found.is_empty() {
        return Err(err(if names.iter().any(|n| n == name) {
            "the interface has no IPv4 address (DDS here speaks IPv4)".to_owned()
        } else {
            format!("no such interface (this machine has: {})", names.join(", "))
        }));
    }
    Ok(found)
}

/// A ROS 2 context (one DDS participant) on `network`.
pub(crate) fn context(network: &Network) -> Result<Context, Ros2Error> {
    let mut builder = DomainParticipantBuilder::new(network.domain_id);
    if let Some(name) = &network.interface {
        // Multicast is joined and sent only on these addresses' interfaces (none on `lo`),
        // only they are announced, and same-host peers are reached at 127.0.0.1.
        builder = builder.with_only_networks(interface_addresses(name)?);
    }
    let participant = builder.build().map_err(|e| Ros2Error::Dds(e.to_string()))?;
    Context::from_domain_participant(participant).map_err(|e| Ros2Error::Dds(e.to_string()))
}

/// A normalised namespace: leading `/`, no trailing `/` (`/` itself is the root).
pub fn normalise_namespace(ns: &str) -> Result<String, Ros2Error> {
    let trimmed = ns.trim_end_matches('/');
    let ns = if trimmed.starts_with('/') {
        trimmed.to_owned()
    } else {
        format!("/{trimmed}")
    };
    let ok = ns == "/"
        || ns[1..].split('/').all(|part| {
            part.chars().next().is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
                && part.chars().all(|c| c.is_ascii_alphanumeric() || c == '_')
        });
    if !ok {
        return Err(Ros2Error::Name {
            name: ns,
            message: "a namespace is /-separated tokens of letters, digits and _, each starting with a letter or _"
                .into(),
        });
    }
    Ok(ns)
}

/// The node every rodshape participant runs (`NAMESPACE/rodshape`).
pub(crate) fn node(context: &Context, namespace: &str, name: &str) -> Result<Node, Ros2Error> {
    let node_name = NodeName::new(namespace, name).map_err(|e| Ros2Error::Name {
        name: format!("{namespace}/{name}"),
        message: format!("{e:?}"),
    })?;
    context
        .new_node(node_name, NodeOptions::new().enable_rosout(false))
        .map_err(|e| Ros2Error::Dds(format!("{e:?}")))
}

/// `namespace` + `base`, as a ROS 2 name.
pub(crate) fn name(namespace: &str, base: &str) -> Result<Name, Ros2Error> {
    Name::new(namespace, base).map_err(|e| Ros2Error::Name {
        name: format!("{namespace}/{base}"),
        message: format!("{e:?}"),
    })
}

/// A ROS 2 topic name split into its namespace and base name (`/a/b/c` → `/a/b`, `c`).
pub fn split_topic(topic: &str) -> Result<(String, String), Ros2Error> {
    let bad = |message: &str| Ros2Error::Name {
        name: topic.to_owned(),
        message: message.to_owned(),
    };
    let t = topic.trim_end_matches('/');
    let t = if t.starts_with('/') {
        t.to_owned()
    } else {
        format!("/{t}")
    };
    let (ns, base) = t.rsplit_once('/').ok_or_else(|| bad("not a topic name"))?;
    if base.is_empty() {
        return Err(bad("the topic name is empty"));
    }
    let ns = if ns.is_empty() {
        "/".to_owned()
    } else {
        normalise_namespace(ns)?
    };
    normalise_namespace(&format!("/{base}")).map_err(|_| bad("a topic name is letters, digits and _"))?;
    Ok((ns, base.to_owned()))
}

pub(crate) fn type_name(package: &str, name: &str) -> MessageTypeName {
    MessageTypeName::new(package, name)
}

/// `namespace` + `base` as one topic name for messages (`/imu`, `/robot/joint_states`).
pub(crate) fn topic_name(namespace: &str, base: &str) -> String {
    if namespace == "/" {
        format!("/{base}")
    } else {
        format!("{namespace}/{base}")
    }
}

/// One topic subscribed by a node of its own, ready to be read on a reader's thread.
pub(crate) struct Subscribed<M> {
    /// The participant and the node, kept alive as long as the subscription.
    pub keep: (Context, Node),
    /// The subscription.
    pub subscription: Subscription<M>,
    /// Its readiness.
    pub poll: Poll,
}

/// Subscribes the node `NAMESPACE/node` on `network` to `namespace`/`base`, of type
/// `package/msg/message`, with `qos`, registered for reading with a poll of its own.
pub(crate) fn subscribe<M: 'static + DeserializeOwned>(
    network: &Network,
    node_name: &str,
    (namespace, base): (&str, &str),
    (package, message): (&str, &str),
    qos: &QosProfile,
) -> Result<Subscribed<M>, Ros2Error> {
    let context = context(network)?;
    let mut node = node(&context, "/rodshape", node_name)?;
    let dds = |e: &dyn std::fmt::Debug| Ros2Error::Dds(format!("{e:?}"));
    let t = node
        .create_topic(&name(namespace, base)?, type_name(package, message), qos)
        .map_err(|e| dds(&e))?;
    let mut subscription: Subscription<M> = node.create_subscription(&t, None).map_err(|e| dds(&e))?;
    let poll = Poll::new().map_err(|e| dds(&e))?;
    poll.registry()
        .register(&mut subscription, Token(0), Interest::READABLE)
        .map_err(|e| dds(&e))?;
    Ok(Subscribed {
        keep: (context, node),
        subscription,
        poll,
    })
}

/// What a subscription's reader thread does with what it reads.
pub(crate) trait Reader<M>: Send + 'static {
    /// The topic read, for messages.
    fn topic(&self) -> &str;
    /// Whether to stop reading (the thread ends).
    fn stopped(&self) -> bool;
    /// Says a message (through the daemon's reporting thread).
    fn say(&self, message: String);
    /// One message, decoded, arrived at `arrival`.
    fn message(&mut self, m: &M, arrival: Instant);
    /// One message that could not be decoded, and why.
    fn undecodable(&mut self, why: String);
}

/// Starts the thread `name` that waits for `subscribed`'s messages (`what`, for a message
/// when waiting fails) and hands every one to `reader`, until it stops.
pub(crate) fn spawn_reader<M: 'static + Send + DeserializeOwned, R: Reader<M>>(
    name: &str,
    what: &'static str,
    subscribed: Subscribed<M>,
    mut reader: R,
) -> Result<JoinHandle<()>, Ros2Error> {
    let run = move || {
        let Subscribed {
            keep: _keep,
            subscription,
            mut poll,
        } = subscribed;
        let mut events = Events::with_capacity(4);
        while !reader.stopped() {
            tf::wait_readable(&mut poll, &mut events, &|m| reader.say(m), reader.topic(), what);
            // Every message there is (the poll is edge-triggered).
            loop {
                match subscription.take() {
                    Ok(Some((m, _))) => reader.message(&m, Instant::now()),
                    Ok(None) => break,
                    Err(e) => reader.undecodable(e.to_string()),
                }
            }
        }
    };
    std::thread::Builder::new()
        .name(name.into())
        .spawn(run)
        .map_err(|e| Ros2Error::Dds(format!("cannot start the ROS 2 reader thread {name}: {e}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn namespaces_and_topics() {
        assert_eq!(normalise_namespace("rodshape/").unwrap(), "/rodshape");
        assert_eq!(normalise_namespace("/").unwrap(), "/");
        assert_eq!(normalise_namespace("/robot_1/arm").unwrap(), "/robot_1/arm");
        assert!(normalise_namespace("/1robot").is_err());
        assert!(normalise_namespace("/a b").is_err());
        assert_eq!(
            split_topic("/bota/wrench").unwrap(),
            ("/bota".to_owned(), "wrench".to_owned())
        );
        assert_eq!(split_topic("wrench").unwrap(), ("/".to_owned(), "wrench".to_owned()));
        assert!(split_topic("/").is_err());
        assert!(split_topic("/ft/w-1").is_err());
    }

    #[test]
    fn loopback_has_an_address_and_a_missing_interface_is_named() {
        assert_eq!(
            interface_addresses("lo").unwrap(),
            vec!["127.0.0.1".parse::<IpAddr>().unwrap()]
        );
        let e = interface_addresses("nosuch0").unwrap_err().to_string();
        assert!(
            e.contains("nosuch0") && e.contains("no such interface") && e.contains("lo"),
            "{e}"
        );
    }
}
